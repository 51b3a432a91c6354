"""The env suites: one table from an env family to its maker, observation, success and sweeps.

A new suite is one :class:`EnvSuite` row in :data:`ENV_SUITES` (and its task configs under
``configs/env/<family>/``): training, evaluation and the recipes read everything else from here.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import torch
from torchrl.envs import RewardSum, StepCounter, TransformedEnv

from torchrl_mtc.envs.factory import apply_perturbations, make_dmc_env, make_gym_env
from torchrl_mtc.envs.metaworld import SUCCESS_KEY, make_metaworld_env
from torchrl_mtc.envs.sweeps import (
    METAWORLD_SWEEPS,
    RWRL_SWEEPS,
    SWEEPS,
    PerturbationSweep,
)

__all__ = ["ENV_SUITES", "SUCCESS_KEY", "EnvSuite", "env_suite", "make_env"]


@dataclass(frozen=True)
class EnvSuite:
    """One env family.

    Args:
        family: the family's name, e.g. ``"dmc"``.
        make: ``make(task, seed, *, domain, device, **options) -> TransformedEnv``.
        observation_key: the entry the policy observes.
        pixels: whether that entry is stacked RGB frames (else a flat float vector).
        needs_domain: whether a task is named by ``domain`` and ``task`` (dm_control).
        logs_success: whether every step writes ``SUCCESS_KEY``.
        sweeps: the robustness sweeps for this family: the paper's, then the Real-World RL
            suite's.
        orders_observation: whether the observation concatenates named entries, in an order
            that ``make(..., observation_keys=...)`` sets.
    """

    family: str
    make: Callable[..., TransformedEnv]
    observation_key: str
    pixels: bool
    needs_domain: bool
    logs_success: bool
    sweeps: Mapping[str, PerturbationSweep]
    orders_observation: bool = False

    def sweep(self, name: str) -> PerturbationSweep:
        """The sweep ``name`` for this family.

        Raises:
            ValueError: for an unknown sweep name (the message lists the known ones).
        """
        if name not in self.sweeps:
            raise ValueError(f"unknown sweep {name!r}; choose one of {list(self.sweeps)}.")
        return self.sweeps[name]


def _dmc(
    task: str,
    seed: int,
    *,
    domain: str,
    device: torch.device | str,
    observation_keys: Sequence[str] | None = None,
) -> TransformedEnv:
    return make_dmc_env(domain, task, seed=seed, device=device, observation_keys=observation_keys)


def _dmc_pixels(
    task: str,
    seed: int,
    *,
    domain: str,
    device: torch.device | str,
    frame_stack: int = 3,
    action_repeat: int | None = None,
    image_size: int = 84,
) -> TransformedEnv:
    from torchrl_mtc.envs.pixels import make_dmc_pixel_env  # imports dm_control's renderer

    env = make_dmc_pixel_env(
        domain, task, seed, frame_stack=frame_stack, action_repeat=action_repeat, image_size=image_size
    )
    return env.to(device)


def _metaworld(task: str, seed: int, *, domain: None, device: torch.device | str) -> TransformedEnv:
    return make_metaworld_env(task, seed=seed, device=device)


def _gym(task: str, seed: int, *, domain: None, device: torch.device | str) -> TransformedEnv:
    return make_gym_env(task, seed=seed, device=device)


ENV_SUITES: dict[str, EnvSuite] = {
    "dmc": EnvSuite("dmc", _dmc, "observation", False, True, False, SWEEPS, orders_observation=True),
    "dmc_pixels": EnvSuite("dmc_pixels", _dmc_pixels, "pixels", True, True, False, SWEEPS),
    "metaworld": EnvSuite(
        "metaworld",
        _metaworld,
        "observation",
        False,
        False,
        True,
        {**METAWORLD_SWEEPS, **RWRL_SWEEPS},
    ),
    "gym": EnvSuite("gym", _gym, "observation", False, False, False, SWEEPS),
}
"""DeepMind Control from states (flat float32 ``"observation"``) and from pixels (uint8 stacked
frames under ``"pixels"``, PlaNet action repeat), Meta-World v3 (logs ``success``) and gymnasium
MuJoCo."""


def env_suite(family: str) -> EnvSuite:
    """The suite of ``family``; an unknown family raises a ``ValueError`` listing the known ones."""
    if family not in ENV_SUITES:
        raise ValueError(f"unknown env family {family!r}; choose one of {list(ENV_SUITES)}.")
    return ENV_SUITES[family]


def make_env(
    family: str,
    task: str,
    seed: int = 0,
    *,
    domain: str | None = None,
    episode_length: int | None = None,
    perturbation: Mapping[str, Any] | None = None,
    device: torch.device | str = "cpu",
    observation_keys: Sequence[str] | None = None,
    **options: Any,
) -> TransformedEnv:
    """One env of a suite, with episode returns (``RewardSum``) and step counts.

    Args:
        family: a key of :data:`ENV_SUITES`.
        task: the task: a dm_control task of ``domain``, a Meta-World v3 task name or a
            gymnasium id.
        seed: env seed (initial states, perturbation draws).
        domain: dm_control domain, for the ``dmc`` families.
        episode_length: truncates episodes after this many steps (``StepCounter``); the task's
            own limit applies when larger or ``None``.
        perturbation: :class:`~torchrl_mtc.envs.Perturbation` settings (for domain
            randomisation or robustness tests).
        device: env device.
        observation_keys: the order in which the observation concatenates the task's entries
            (``dmc``; ``None``: dm_control's order). A policy trained behind TorchRL's
            ``CatTensors``, which sorts its keys by default, takes ``sorted(...)`` of them.
        **options: keyword arguments of the suite's maker (``dmc_pixels``: ``frame_stack``,
            ``action_repeat``, ``image_size``).

    Examples:
        >>> env = make_env("dmc", "spin", domain="finger", episode_length=10)
        >>> env.rollout(20)["next", "step_count"].max().item()
        10
        >>> from torchrl_mtc.envs import concatenated_observation_keys
        >>> env = make_env("dmc", "stand", domain="walker",
        ...                observation_keys=["height", "orientations", "velocity"])
        >>> concatenated_observation_keys(env)
        ('height', 'orientations', 'velocity')
    """
    suite = env_suite(family)
    if suite.needs_domain and domain is None:
        raise ValueError(f"family={family!r} needs a domain, e.g. domain='finger', task='spin'.")
    if not suite.needs_domain and domain is not None:
        raise ValueError(f"family={family!r} names tasks without a domain; got domain={domain!r}.")
    if observation_keys is not None:
        if not suite.orders_observation:
            raise ValueError(
                f"observation_keys={list(observation_keys)} orders the entries of a concatenated "
                f"observation; family={family!r} observes {suite.observation_key!r} as it comes."
            )
        options["observation_keys"] = observation_keys
    env = suite.make(task, seed, domain=domain, device=device, **options)
    if perturbation:
        env = apply_perturbations(env, **perturbation)
    env.append_transform(StepCounter(max_steps=episode_length))
    env.append_transform(RewardSum())
    env.set_seed(seed)
    return env
