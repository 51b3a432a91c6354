"""Builders of ``mtc_sac.py``: the config translated into envs, networks, loss, replay and logger."""

from __future__ import annotations

import functools
import os
import random
from pathlib import Path
from typing import Any

import numpy as np
import torch
from omegaconf import DictConfig, OmegaConf
from tensordict.utils import NestedKey
from torchrl.data import TensorDictReplayBuffer
from torchrl.envs import EnvBase, ExcludeTransform, ParallelEnv, SerialEnv
from torchrl.objectives import LossModule
from torchrl.record.loggers import Logger, get_logger

from torchrl_mtc.data import make_history_replay_buffer
from torchrl_mtc.envs import env_suite, make_env
from torchrl_mtc.modules import MTCNetworks, with_observation_history
from torchrl_mtc.modules.spec import NetworkSpec
from torchrl_mtc.objectives import make_loss, preset, preset_networks

# Launchers such as submitit run each job in a fresh interpreter that unpickles it and imports
# the recipes' helper modules; it inherits this environment, so their folder goes on its path.
os.environ["PYTHONPATH"] = os.pathsep.join(
    path for path in (str(Path(__file__).resolve().parent), os.environ.get("PYTHONPATH")) if path
)



def seed_everything(seed: int) -> None:
    torch.manual_seed(seed)
    np.random.seed(seed)
    random.seed(seed)


def make_task_env(cfg: DictConfig, seed: int, *, train: bool, device: torch.device | str = "cpu") -> EnvBase:
    """The training env (with the configured perturbations) or the clean evaluation env.

    With ``collector.num_envs > 1`` the training env is a ``ParallelEnv`` of that many copies
    (``SerialEnv`` with ``collector.parallel_envs=false``), each with its own perturbation
    transforms; worker ``i`` is seeded with ``seed + i``. With ``algo.policy_history`` H > 1
    either env also stacks the last H observations of each episode for the actor
    (:func:`~torchrl_mtc.modules.with_observation_history`).
    """
    make_one = functools.partial(
        make_env,
        cfg.env.family,
        cfg.env.task,
        seed,
        domain=cfg.env.domain,
        episode_length=cfg.env.episode_length,
        perturbation=OmegaConf.to_container(cfg.perturbation, resolve=True) if train else None,
        device=device,
        **OmegaConf.to_container(cfg.env.options, resolve=True),
    )
    if not train or cfg.collector.num_envs == 1:
        env = make_one()
    else:
        batched = ParallelEnv if cfg.collector.parallel_envs else SerialEnv
        env = batched(cfg.collector.num_envs, make_one)
        env.set_seed(seed)
    return with_observation_history(
        env, cfg.algo.policy_history, env_suite(cfg.env.family).observation_key
    )


def make_network_spec(cfg: DictConfig, env: EnvBase) -> NetworkSpec:
    """The networks of the config for the observation of ``env``."""
    key = env_suite(cfg.env.family).observation_key
    return NetworkSpec(
        key,
        tuple(env.observation_spec_unbatched[key].shape),
        **OmegaConf.to_container(cfg.network, resolve=True),
        **preset_networks(cfg.algo.preset, cfg.algo.get("bound_weight", 0.0)),
        policy_history=cfg.algo.policy_history,
    )


def make_loss_module(cfg: DictConfig, networks: MTCNetworks, env: EnvBase) -> LossModule:
    """The loss of the algo's preset from the ``algo`` keys it takes; the others (``name``,
    ``alpha_lr``, ``fixes``, and the MTC settings that a SAC run folder of an earlier release
    holds) are not loss arguments."""
    accepts = preset(cfg.algo.preset).accepts
    given = {**OmegaConf.to_container(cfg.algo, resolve=True), "precision": cfg.precision}
    arguments = {key: value for key, value in given.items() if key in accepts}
    return make_loss(cfg.algo.preset, networks, action_spec=env.action_spec_unbatched, **arguments)


def loss_autocast(cfg: DictConfig) -> torch.dtype | None:
    """bfloat16 autocast around the losses that have no precision setting of their own."""
    if cfg.precision == "bf16" and not preset(cfg.algo.preset).regularised:
        return torch.bfloat16
    return None


def make_replay(cfg: DictConfig, spec: NetworkSpec, device: torch.device, unstored: list[NestedKey]) -> TensorDictReplayBuffer:
    """The run's replay; the collected entries ``unstored`` are left out when writing (and when
    an older run folder's replay dump is loaded)."""
    replay = make_history_replay_buffer(
        cfg.replay.capacity,
        cfg.algo.history_length,
        cfg.env.batch_size // cfg.algo.trained_positions,
        observation_key=spec.observation_key,
        trained_positions=cfg.algo.trained_positions,
        frame_stack=spec.frame_stack,
        random_shift=cfg.env.random_shift,
        scratch_dir=cfg.replay.scratch_dir,
        device=device,
        pin_memory=cfg.replay.pin_memory,
        prefetch=cfg.replay.prefetch,
    )
    if unstored:
        replay.append_transform(ExcludeTransform(*unstored, inverse=True))
    return replay


def make_logger(cfg: DictConfig, run_dir: Path) -> Logger | None:
    """TorchRL's logger of ``logger.backend`` (``metrics.csv`` is written either way)."""
    if cfg.logger.backend == "csv":
        return None
    extra: dict[str, Any] = {}
    if cfg.logger.backend == "wandb":
        # TorchRL 0.15's WandbLogger reads the project from wandb_kwargs only.
        extra = {"wandb_kwargs": {"project": cfg.logger.project}}
    return get_logger(cfg.logger.backend, logger_name=str(run_dir), experiment_name=cfg.run_name, **extra)


#: The constraints' multipliers and what they bound: MTC's alpha and bound, RPC's lambda and kl, the
#: entropy temperature beta.
DUAL_COLUMNS = frozenset({"alpha", "beta", "lambda", "bound", "bound_state", "bound_action", "kl"})


def metric_tag(column: str) -> str:
    """The logger's name of a ``metrics.csv`` column, in its dashboard group (TensorBoard, W&B
    and MLflow show one section per prefix): ``eval/return``, ``loss/qvalue``, ``dual/alpha``,
    ``train/fps``, ..."""
    for group in ("eval", "loss"):
        if column.startswith(f"{group}_"):
            return f"{group}/{column.removeprefix(f'{group}_')}"
    if column in DUAL_COLUMNS:
        return f"dual/{column}"
    return f"train/{column.removeprefix('train_')}"


def policy_metadata(cfg: DictConfig) -> dict[str, Any]:
    """What a policy file says about the run that trained it (its env settings included)."""
    return {
        "task": cfg.env.name,
        "family": cfg.env.family,
        "algo": cfg.algo.name,
        "seed": cfg.seed,
        "env": OmegaConf.to_container(cfg.env, resolve=True),
    }
