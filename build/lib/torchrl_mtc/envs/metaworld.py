"""Meta-World v3 tasks as TorchRL envs."""

from __future__ import annotations

from typing import Any

import torch
from tensordict import TensorDictBase
from torchrl.data import Categorical, Unbounded
from torchrl.envs import DoubleToFloat, GymWrapper, TransformedEnv
from torchrl.envs.gym_like import BaseInfoDictReader

#: The boolean entry (under ``"next"`` in a rollout) of the suites that score success.
SUCCESS_KEY = "success"


def metaworld_task_names() -> list[str]:
    """The Meta-World v3 task names, e.g. ``"door-lock-v3"``."""
    import metaworld

    return sorted(metaworld.ALL_V3_ENVIRONMENTS)


class MetaWorldSuccessReader(BaseInfoDictReader):
    """Reads Meta-World's ``info["success"]`` (a Python float) into a boolean ``"success"`` entry."""

    def __call__(self, info_dict: dict[str, Any], tensordict: TensorDictBase) -> TensorDictBase:
        tensordict.set(SUCCESS_KEY, torch.tensor([bool(info_dict.get(SUCCESS_KEY, 0.0))]))
        return tensordict

    @property
    def info_spec(self) -> dict[str, Categorical]:
        return {SUCCESS_KEY: Categorical(2, shape=(1,), dtype=torch.bool)}


class MetaWorldEnv(GymWrapper):
    """:class:`~torchrl.envs.GymWrapper` for a Meta-World v3 env, with two fixes.

    - ``set_seed`` reseeds the task: Meta-World ignores ``reset(seed=...)``,
      which is how ``GymWrapper`` seeds, and only honours ``env.seed(...)``.
    - The ``"observation"`` spec is unbounded: Meta-World observations leave
      the ``Box`` the env declares, so the bounded spec made
      :func:`~torchrl.envs.utils.check_env_specs` fail.

    Examples:
        >>> import gymnasium as gym
        >>> import metaworld  # registers the Meta-World gymnasium ids
        >>> env = MetaWorldEnv(gym.make("Meta-World/MT1", env_name="door-lock-v3", seed=0))
        >>> _ = env.set_seed(1)
        >>> env.rollout(3)["observation"].shape
        torch.Size([3, 39])
    """

    def _make_specs(self, env: Any, batch_size: torch.Size | None = None) -> None:
        super()._make_specs(env, batch_size=batch_size)
        bounded = self.observation_spec["observation"]
        self.observation_spec["observation"] = Unbounded(
            shape=bounded.shape, dtype=bounded.dtype, device=bounded.device
        )

    def _set_seed(self, seed: int | None) -> None:
        if seed is None:
            return
        self._env.unwrapped.seed(seed)
        self.reset()


def make_metaworld_env(
    task: str, seed: int = 0, device: torch.device | str = "cpu"
) -> TransformedEnv:
    """Builds a Meta-World v3 task (``Meta-World/MT1``) with a float32 ``"observation"``.

    Episodes last 500 steps (truncated). Each reset draws one of the task's
    50 goal variations from the env's RNG. Every step writes a boolean ``"success"``
    (:class:`MetaWorldSuccessReader`).

    Args:
        task: a Meta-World v3 task name, e.g. ``"door-lock-v3"``.
        seed: seed of the task's RNG (goal variations and initial states).
        device: device of the TorchRL env.

    Raises:
        ValueError: for an unknown task name (the message lists the valid ones).

    Examples:
        >>> env = make_metaworld_env("door-lock-v3", seed=0)
        >>> env.observation_spec["observation"].dtype
        torch.float32
    """
    import gymnasium as gym

    valid = metaworld_task_names()
    if task not in valid:
        raise ValueError(f"Unknown Meta-World v3 task {task!r}; valid tasks: {valid}.")
    # The checker only repeats that observations leave the declared Box (see MetaWorldEnv).
    gym_env = gym.make("Meta-World/MT1", env_name=task, seed=seed, disable_env_checker=True)
    env = MetaWorldEnv(gym_env, device=device)
    env.set_info_dict_reader(MetaWorldSuccessReader())
    env.set_seed(seed)
    return TransformedEnv(env, DoubleToFloat())
