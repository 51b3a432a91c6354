"""State-action trajectories of a deterministic policy, for compressibility and predictability."""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from tensordict.nn import TensorDictModuleBase
from torchrl.envs import EnvBase

from torchrl_mtc.evaluation.rollout import run_episodes


class Trajectories(NamedTuple):
    """``states`` ``[episodes, steps, obs_dim]`` and ``actions`` ``[episodes, steps, act_dim]``."""

    states: np.ndarray
    actions: np.ndarray


def collect_trajectories(
    policy: TensorDictModuleBase,
    env: EnvBase,
    episodes: int = 30,
    steps: int = 1000,
    *,
    observation_key: str = "observation",
) -> Trajectories:
    """The first ``steps`` states and actions of ``episodes`` deterministic episodes.

    The paper's protocol is 30 trajectories of 1000 steps, for
    :func:`~torchrl_mtc.metrics.trajectory_compressibility` and
    :func:`~torchrl_mtc.metrics.action_predictability`. Episodes run batched over the
    sub-envs of ``env`` (see :func:`~torchrl_mtc.evaluation.run_episodes`). When an
    episode ends before ``steps``, every trajectory is cut to the shortest episode so that
    all have the same length.

    Args:
        policy: the actor.
        env: a plain or batched env, seeded.
        episodes: number of trajectories.
        steps: steps per trajectory.
        observation_key: the observation recorded as the state.

    Examples:
        >>> from torchrl_mtc.envs import make_env
        >>> env = make_env("dmc", "spin", domain="finger")
        >>> policy = lambda td: td.set("action", env.action_spec.zero())
        >>> trajectories = collect_trajectories(policy, env, episodes=2, steps=10)
        >>> trajectories.states.shape, trajectories.actions.shape
        ((2, 10, 9), (2, 10, 2))
    """
    result = run_episodes(
        policy, env, episodes, steps, record=True, observation_key=observation_key
    )
    length = int(result.lengths.min())
    return Trajectories(result.states[:, :length], result.actions[:, :length])
