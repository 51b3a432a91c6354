"""Builders of the training pieces, from plain arguments (the recipes translate configs)."""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import torch
from tensordict import TensorDictBase
from torchrl.collectors import Collector
from torchrl.data import Categorical
from torchrl.envs import EnvBase, RewardSum, StepCounter, TransformedEnv
from torchrl.envs.gym_like import BaseInfoDictReader
from torchrl.envs.utils import ExplorationType, set_exploration_type

from torchrl_mtc.envs import apply_perturbations, make_dmc_env, make_gym_env, make_metaworld_env
from torchrl_mtc.envs.pixels import make_dmc_pixel_env

ENV_FAMILIES = ("dmc", "dmc_pixels", "metaworld", "gym")
SUCCESS_KEY = "success"


class _MetaWorldSuccessReader(BaseInfoDictReader):
    """Reads Meta-World's ``info["success"]`` (a Python float) into a boolean ``"success"`` entry."""

    def __call__(self, info_dict: dict[str, Any], tensordict: TensorDictBase) -> TensorDictBase:
        tensordict.set(SUCCESS_KEY, torch.tensor([bool(info_dict.get(SUCCESS_KEY, 0.0))]))
        return tensordict

    @property
    def info_spec(self) -> dict[str, Categorical]:
        return {SUCCESS_KEY: Categorical(2, shape=(1,), dtype=torch.bool)}


def make_env(
    family: str,
    task: str,
    seed: int = 0,
    *,
    domain: str | None = None,
    episode_length: int | None = None,
    perturbation: Mapping[str, Any] | None = None,
    frame_stack: int = 3,
    action_repeat: int | None = None,
    device: torch.device | str = "cpu",
) -> TransformedEnv:
    """One env of a family, with episode returns (``RewardSum``) and step counts.

    State families observe a flat float32 ``"observation"``; ``"dmc_pixels"`` observes uint8
    ``"pixels"``.

    Args:
        family: ``"dmc"`` (``domain`` and ``task``), ``"dmc_pixels"`` (the same, observed as
            ``frame_stack`` stacked uint8 frames under ``"pixels"``, with the PlaNet action repeat
            unless ``action_repeat`` is given), ``"metaworld"`` (a v3 task name, which also
            logs ``"success"``) or ``"gym"`` (a gymnasium id).
        task: the task.
        seed: env seed (initial states, perturbation draws).
        domain: dm_control domain, for ``family="dmc"``.
        episode_length: truncates episodes after this many steps (``StepCounter``); the task's
            own limit applies when larger or ``None``.
        perturbation: keyword arguments of :func:`torchrl_mtc.envs.apply_perturbations`
            (for domain randomisation or robustness tests).
        device: env device.
    """
    if family in ("dmc", "dmc_pixels") and domain is None:
        raise ValueError(f"family={family!r} needs a domain, e.g. domain='finger', task='spin'.")
    if family == "dmc":
        env = make_dmc_env(domain, task, seed=seed, device=device)
    elif family == "dmc_pixels":
        env = make_dmc_pixel_env(domain, task, seed=seed, frame_stack=frame_stack, action_repeat=action_repeat)
        env = env.to(device)
    elif family == "metaworld":
        env = make_metaworld_env(task, seed=seed, device=device)
        env.base_env.set_info_dict_reader(_MetaWorldSuccessReader())
    elif family == "gym":
        env = make_gym_env(task, seed=seed, device=device)
    else:
        raise ValueError(f"unknown env family {family!r}; choose one of {list(ENV_FAMILIES)}.")
    if perturbation:
        env = apply_perturbations(env, **perturbation)
    env.append_transform(StepCounter(max_steps=episode_length))
    env.append_transform(RewardSum())
    env.set_seed(seed)
    return env


def observation_dim(env: EnvBase, key: str = "observation") -> int:
    """Size of the flat observation entry."""
    return int(env.observation_spec[key].shape[-1])


def make_collector(
    env: EnvBase,
    policy: torch.nn.Module,
    *,
    total_frames: int,
    frames_per_batch: int,
    init_random_frames: int,
    policy_device: torch.device | str = "cpu",
) -> Collector:
    """A single-process TorchRL collector; the first ``init_random_frames`` use random actions."""
    return Collector(
        env,
        policy,
        frames_per_batch=frames_per_batch,
        total_frames=total_frames,
        init_random_frames=init_random_frames,
        policy_device=policy_device,
        env_device="cpu",
        storing_device="cpu",
        exploration_type=ExplorationType.RANDOM,
        auto_register_policy_transforms=False,
    )


def make_optimizers(
    groups: Mapping[str, list[torch.nn.Parameter]], lr: float, alpha_lr: float | None = None
) -> dict[str, torch.optim.Adam]:
    """One Adam per loss key over the parameters that key trains (``loss_parameter_groups``).

    ``alpha_lr`` is the learning rate of the total-correlation multiplier (``loss_tc_alpha``).
    """
    optimizers = {}
    for key, params in groups.items():
        if params:
            rate = alpha_lr if key == "loss_tc_alpha" and alpha_lr is not None else lr
            optimizers[key] = torch.optim.Adam(params, lr=rate)
    return optimizers


@torch.no_grad()
def evaluate(env: EnvBase, actor: torch.nn.Module, episodes: int, max_steps: int) -> dict[str, list[float]]:
    """Runs ``episodes`` deterministic episodes; returns their returns (and success, if logged)."""
    returns, successes = [], []
    with set_exploration_type(ExplorationType.DETERMINISTIC):
        for _ in range(episodes):
            rollout = env.rollout(max_steps, actor, break_when_any_done=True)
            returns.append(rollout["next", "reward"].sum().item())
            if ("next", SUCCESS_KEY) in rollout.keys(True):
                successes.append(float(rollout["next", SUCCESS_KEY].any()))
    result = {"returns": returns}
    if successes:
        result["success"] = successes
    return result
