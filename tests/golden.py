"""The golden cases: a preset's loss on a batch of a real finger_spin replay, built the way the
training recipe builds it (``tests/fixtures/write_golden_losses.py`` records them)."""

from __future__ import annotations

from pathlib import Path

import torch
from hydra import compose, initialize_config_dir
from omegaconf import DictConfig
from tensordict import TensorDictBase
from torchrl.envs import EnvBase
from torchrl.objectives import LossModule

from torchrl_mtc.data import unread_policy_entries
from torchrl_mtc.recipes.mtc_sac_utils import (
    make_loss_module,
    make_network_spec,
    make_replay,
    make_task_env,
    seed_everything,
)
from torchrl_mtc.recipes.run_config import register_resolvers
from torchrl_mtc.training import make_collector

ROOT = Path(__file__).resolve().parents[1]
register_resolvers()

GOLDEN_PATH = Path(__file__).resolve().parent / "fixtures" / "golden_losses.pt"

_COMMON = ["network=tiny", "env=dmc/finger_spin", "env.batch_size=8", "env.episode_length=60", "precision=fp32", "seed=0"]
# case name -> the overrides of its run, all with tiny networks (rpc_orig's own sizes, which its
# runs are held to, would make the file megabytes; its loss computes the same at any size)
GOLDEN_CASES: dict[str, list[str]] = {
    "mtc": ["algo=mtc", "algo.trained_positions=2"],
    "mtc_noa": ["algo=mtc_noa"],
    "mtc_history": ["algo=mtc_history", "algo.history_length=3"],
    "rpc": ["algo=rpc"],
    "rpc_orig": ["algo=rpc_orig", "network.latent_dim=10", "network.actor_hidden=[]"],
    "lz_sac": ["algo=lz_sac"],
    "spac": ["algo=spac", "algo.prior_embedding_dim=10", "algo.prior_hidden_dim=16"],
    "sac": ["algo=sac"],
    "sac_encoder": ["algo=sac_encoder"],
    "sac_history": ["algo=sac_history", "algo.policy_history=3"],
}


def case_config(name: str) -> DictConfig:
    with initialize_config_dir(config_dir=str(ROOT / "configs"), version_base="1.3"):
        return compose("config", overrides=[*_COMMON, *GOLDEN_CASES[name]])


def build_case(name: str) -> tuple[DictConfig, EnvBase, LossModule, torch.nn.Module]:
    """The config, training env, loss and collection actor of a case, seeded as a run is."""
    cfg = case_config(name)
    seed_everything(cfg.seed)
    env = make_task_env(cfg, cfg.seed, train=True)
    spec = make_network_spec(cfg, env)
    networks = spec.build(env.action_spec_unbatched)
    return cfg, env, make_loss_module(cfg, networks, env), networks.actor


def collected_batch(cfg: DictConfig, env: EnvBase, loss: LossModule, actor: torch.nn.Module) -> TensorDictBase:
    """One replay sample after 120 random and 60 policy frames, stored as the recipe stores them."""
    spec = make_network_spec(cfg, env)
    replay = make_replay(cfg, spec, torch.device("cpu"), unread_policy_entries(actor, loss))
    replay.set_rng(torch.Generator().manual_seed(0))
    collector = make_collector(env, actor, total_frames=180, frames_per_batch=60, init_random_frames=120)
    for batch in collector:
        replay.extend(batch.reshape(-1))
    collector.shutdown()
    return replay.sample().exclude("index")


def loss_and_gradients(loss: LossModule, batch: TensorDictBase) -> tuple[dict, dict]:
    """The loss outputs and the gradients of their ``loss_*`` sum, with a fixed sampling seed."""
    torch.manual_seed(1)
    loss.zero_grad(set_to_none=True)
    out = loss(batch.clone())
    sum(value for key, value in out.items() if key.startswith("loss_")).backward()
    outputs = {key: value.detach().clone() for key, value in out.items() if isinstance(value, torch.Tensor)}
    gradients = {name: p.grad.clone() for name, p in loss.named_parameters() if p.grad is not None}
    loss.zero_grad(set_to_none=True)
    return outputs, gradients
