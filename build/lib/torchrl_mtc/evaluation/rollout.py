"""Deterministic episodes of a policy, batched through the sub-envs of a batched env."""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import NamedTuple

import numpy as np
import torch
from tensordict.nn import TensorDictModuleBase
from torchrl.envs import EnvBase, ParallelEnv, SerialEnv
from torchrl.envs.utils import ExplorationType, set_exploration_type

from torchrl_mtc.envs.metaworld import SUCCESS_KEY


class Episodes(NamedTuple):
    """What :func:`run_episodes` measured, one entry per episode.

    ``states`` and ``actions`` (``[episodes, max_steps, dim]``, zero after an episode's end)
    are only filled when recorded; ``success`` only when the env logs ``"success"``.
    """

    returns: np.ndarray
    lengths: np.ndarray
    success: np.ndarray | None = None
    states: np.ndarray | None = None
    actions: np.ndarray | None = None


def make_batched_env(
    make_env_fn: Callable[[], EnvBase], workers: int, parallel: bool = False
) -> SerialEnv | ParallelEnv:
    """``workers`` copies of the env made by ``make_env_fn``, stepped as one batch.

    The env's transforms (perturbations included) run inside each copy. ``parallel``
    steps the copies in subprocesses (:class:`~torchrl.envs.ParallelEnv`; ``make_env_fn``
    must then be picklable), otherwise one after the other in this process
    (:class:`~torchrl.envs.SerialEnv`).
    """
    if workers < 1:
        raise ValueError(f"workers must be a positive integer, got {workers!r}.")
    batched = ParallelEnv if parallel else SerialEnv
    return batched(workers, make_env_fn)


@torch.no_grad()
def run_episodes(
    policy: TensorDictModuleBase,
    env: EnvBase,
    episodes: int,
    max_steps: int,
    *,
    record: bool = False,
    observation_key: str = "observation",
    on_episodes: Callable[[int], None] | None = None,
) -> Episodes:
    """Runs ``episodes`` episodes of the deterministic ``policy`` in ``env``.

    The episodes run in rounds of ``env.batch_size.numel()`` (one per sub-env of a batched
    env, one for a plain env): each round resets every sub-env and steps all of them with
    one batched policy call per step until each is done or ``max_steps`` is reached. A
    sub-env that is done keeps being stepped until the round ends, but nothing it does
    counts; the last round drops its surplus episodes.

    Args:
        policy: the actor; run with ``ExplorationType.DETERMINISTIC``.
        env: a plain or a batched env (seed it first with ``env.set_seed``).
        episodes: number of episodes.
        max_steps: the longest episode.
        record: also return the observations and actions of every step.
        observation_key: the observation recorded as the state.
        on_episodes: called with the number of episodes each round completes (progress bars).
    """
    if episodes < 1 or max_steps < 1:
        raise ValueError(
            f"episodes and max_steps must be positive, got {episodes} and {max_steps}."
        )
    workers = max(env.batch_size.numel(), 1)
    returns, lengths, successes, states, actions = [], [], [], [], []
    with set_exploration_type(ExplorationType.DETERMINISTIC):
        for round_index in range(math.ceil(episodes / workers)):
            rounds = _run_round(policy, env, workers, max_steps, record, observation_key)
            keep = min(workers, episodes - round_index * workers)
            returns.append(rounds.returns[:keep])
            lengths.append(rounds.lengths[:keep])
            if rounds.success is not None:
                successes.append(rounds.success[:keep])
            if record:
                states.append(rounds.states[:keep])
                actions.append(rounds.actions[:keep])
            if on_episodes is not None:
                on_episodes(keep)
    return Episodes(
        np.concatenate(returns),
        np.concatenate(lengths),
        np.concatenate(successes) if successes else None,
        np.concatenate(states) if record else None,
        np.concatenate(actions) if record else None,
    )


def _run_round(
    policy: TensorDictModuleBase,
    env: EnvBase,
    workers: int,
    max_steps: int,
    record: bool,
    observation_key: str,
) -> Episodes:
    """One episode in every sub-env of ``env``, stepped together.

    The sums live on the env's device and come to the CPU once, when the round ends.
    """
    tensordict = env.reset()
    device = env.device if env.device is not None else tensordict.device
    returns = torch.zeros(workers, dtype=torch.float64, device=device)
    lengths = torch.zeros(workers, dtype=torch.long, device=device)
    done = torch.zeros(workers, dtype=torch.bool, device=device)
    success = None
    states, actions = [], []
    for _ in range(max_steps):
        tensordict = env.step(policy(tensordict))
        running = ~done
        if record:
            states.append(tensordict[observation_key].reshape(workers, -1) * running[:, None])
            actions.append(tensordict[env.action_key].reshape(workers, -1) * running[:, None])
        returns += tensordict["next", "reward"].reshape(workers).double() * running
        lengths += running
        if ("next", SUCCESS_KEY) in tensordict.keys(True):
            step_success = tensordict["next", SUCCESS_KEY].reshape(workers) & running
            success = step_success if success is None else success | step_success
        done |= tensordict["next", "done"].reshape(workers)
        if done.all():
            break
        tensordict = env.step_mdp(tensordict)
    return Episodes(
        returns.cpu().numpy(),
        lengths.cpu().numpy(),
        None if success is None else success.cpu().numpy().astype(np.float64),
        _padded(states, max_steps) if record else None,
        _padded(actions, max_steps) if record else None,
    )


def _padded(steps: list[torch.Tensor], max_steps: int) -> np.ndarray:
    """``[workers, max_steps, dim]`` from per-step ``[workers, dim]`` values, zero-padded."""
    values = torch.stack(steps, dim=1).float()
    padding = values.new_zeros(values.shape[0], max_steps - values.shape[1], values.shape[2])
    return torch.cat([values, padding], dim=1).cpu().numpy()
