"""Rollouts of real envs under fixed, seeded actions, shared by the perturbation tests."""

from __future__ import annotations

import torch
from tensordict import TensorDictBase
from torchrl.envs import EnvBase


class ReplayActions:
    """A policy replaying fixed actions, so that two rollouts can be compared step by step."""

    def __init__(self, actions: torch.Tensor) -> None:
        self.actions = actions
        self.step = 0

    def __call__(self, tensordict: TensorDictBase) -> TensorDictBase:
        tensordict.set("action", self.actions[self.step])
        self.step += 1
        return tensordict


def random_actions(env: EnvBase, steps: int, seed: int = 0) -> torch.Tensor:
    """``steps`` actions uniform in [-1, 1] (inside the bounds of every env here)."""
    generator = torch.Generator().manual_seed(seed)
    return torch.rand(steps, *env.action_spec.shape, generator=generator) * 2 - 1


def replay(env: EnvBase, seed: int, actions: torch.Tensor) -> TensorDictBase:
    """Seeds ``env`` and rolls it out with the given actions (until they run out or it ends)."""
    env.set_seed(seed)
    return env.rollout(len(actions), ReplayActions(actions.to(env.action_spec.dtype)))
