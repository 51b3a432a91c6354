"""Builders of ``mtc_sac.py``: the config translated into envs, networks, loss, target update,
replay, logger and evaluation."""

from __future__ import annotations

import functools
import random
from pathlib import Path
from typing import Any

import numpy as np
import torch
from omegaconf import DictConfig, OmegaConf
from tensordict.nn import TensorDictModuleBase
from tensordict.utils import NestedKey
from torchrl.data import TensorDictReplayBuffer
from torchrl.envs import EnvBase, ExcludeTransform, ParallelEnv, SerialEnv
from torchrl.objectives import LossModule, SoftUpdate
from torchrl.record.loggers import Logger, get_logger

from torchrl_mtc._compat import without_former_sac_settings
from torchrl_mtc.data import make_history_replay_buffer
from torchrl_mtc.envs import env_suite, make_env
from torchrl_mtc.evaluation import run_episodes
from torchrl_mtc.modules import MTCNetworks, with_observation_history
from torchrl_mtc.modules.spec import NetworkSpec
from torchrl_mtc.objectives import (
    AuxiliaryPixelSACLoss,
    TrunkSoftUpdate,
    make_loss,
    preset,
    preset_networks,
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


#: The ``algo`` keys that are the recipe's, not loss arguments (``alpha_lr``: the multiplier's optimizer).
RECIPE_ALGO_KEYS = ("name", "preset", "alpha_lr", "fixes")


def make_loss_module(cfg: DictConfig, networks: MTCNetworks, env: EnvBase) -> LossModule:
    """The loss of the algo's preset from its ``algo`` keys (``RECIPE_ALGO_KEYS`` aside) and, for
    the losses that take it, ``precision``; :func:`~torchrl_mtc.objectives.make_loss` refuses a
    key that is not its argument."""
    accepts = preset(cfg.algo.preset).accepts
    algo = without_former_sac_settings(OmegaConf.to_container(cfg.algo, resolve=True), accepts)
    arguments = {key: value for key, value in algo.items() if key not in RECIPE_ALGO_KEYS}
    if "precision" in accepts:
        arguments["precision"] = cfg.precision
    return make_loss(cfg.algo.preset, networks, action_spec=env.action_spec_unbatched, **arguments)


def make_target_update(loss: LossModule, tau: float) -> SoftUpdate:
    """The soft update of the loss's target networks (of a pixel loss's critic trunk too)."""
    return (TrunkSoftUpdate if isinstance(loss, AuxiliaryPixelSACLoss) else SoftUpdate)(loss, tau=tau)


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
    # TorchRL 0.15's WandbLogger reads the project from wandb_kwargs only.
    extra = {"wandb_kwargs": {"project": cfg.logger.project}} if cfg.logger.backend == "wandb" else {}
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


def evaluate(actor: TensorDictModuleBase, env: EnvBase, cfg: DictConfig) -> dict[str, float]:
    """``eval_return`` and ``eval_return_std`` of ``eval.episodes`` deterministic episodes (and
    ``eval_success`` where the task tells success)."""
    episodes = run_episodes(actor, env, cfg.eval.episodes, cfg.env.episode_length)
    row = {"eval_return": float(np.mean(episodes.returns)), "eval_return_std": float(np.std(episodes.returns))}
    if episodes.success is not None:
        row["eval_success"] = float(np.mean(episodes.success))
    return row


def policy_metadata(cfg: DictConfig) -> dict[str, Any]:
    """What a policy file says about the run that trained it (its env settings included)."""
    return {
        "task": cfg.env.name,
        "family": cfg.env.family,
        "algo": cfg.algo.name,
        "seed": cfg.seed,
        "env": OmegaConf.to_container(cfg.env, resolve=True),
    }
