"""Observation and action delays (the Real-World RL suite's system delays)."""

from __future__ import annotations

from dataclasses import dataclass

import torch
from tensordict import NestedKey

from torchrl_mtc.envs._stateful import (
    ActionStateTransform,
    ObservationStateTransform,
    check_count,
)


@dataclass
class _Queue:
    """The last ``steps`` values, a ring buffer of shape ``[steps, *value_shape]``."""

    values: torch.Tensor
    head: int = 0
    """Index of the oldest value, the one the next step returns."""

    @classmethod
    def like(cls, value: torch.Tensor, steps: int) -> _Queue:
        """An unfilled queue of ``steps`` values shaped like ``value``."""
        return cls(value.new_empty(steps, *value.shape))

    def push(self, value: torch.Tensor) -> torch.Tensor:
        """Stores ``value`` and returns the oldest value (a copy), which it replaces."""
        oldest = self.values[self.head].clone()
        self.values[self.head] = value
        self.head = (self.head + 1) % self.values.shape[0]
        return oldest

    def fill(self, value: torch.Tensor, mask: torch.Tensor | None) -> None:
        """Sets every stored value of the envs in ``mask`` (all without one) to ``value``."""
        if mask is None:
            self.values[:] = value
        else:
            self.values[:, mask] = value[mask]


def _queue(
    state: dict[NestedKey, _Queue], key: NestedKey, value: torch.Tensor, steps: int
) -> _Queue:
    """The queue of ``key`` in ``state``, made (and filled with ``value``) on first use."""
    queue = state.get(key)
    if queue is None or queue.values.shape[1:] != value.shape:
        queue = state[key] = _Queue.like(value, steps)
        queue.fill(value, None)
    return queue


class ObservationDelay(ObservationStateTransform):
    """Returns the observation of ``steps`` steps ago: ``o'_t = o_{max(t - steps, 0)}``.

    The env runs undelayed; the agent sees each observation ``steps`` steps late. A reset
    returns the episode's first observation ``o_0`` and fills the queue with it, so the
    first ``steps`` steps of an episode return ``o_0`` again (the Real-World RL suite also
    repeats the first observation; it does not refill its queue between episodes, this
    transform does). ``steps=0`` returns the observations untouched.

    The delay is deterministic: there is nothing to seed. The observation spec is
    unchanged, since a delayed observation lies in the same space.

    Args:
        steps: the delay in env steps (an integer >= 0).
        in_keys: observation entries to delay. Defaults to every floating-point and every
            ``uint8`` (image) entry of the observation spec before the transform, resolved
            when it joins the env, except a reward accumulator (``RewardSum``'s
            ``episode_reward``) and a recorded executed action (an action transform's
            ``executed_action_key``).
        out_keys: where to write the delayed values. Defaults to ``in_keys`` (in place);
            other keys keep the current observation beside the delayed one.

    Raises:
        ValueError: for ``steps`` that is not an integer >= 0 (the message names it).

    Examples:
        >>> from torchrl.envs import GymEnv, TransformedEnv
        >>> env = TransformedEnv(
        ...     GymEnv("HalfCheetah-v5"),
        ...     ObservationDelay(2, in_keys=["observation"], out_keys=["delayed"]),
        ... )
        >>> _ = env.set_seed(0)
        >>> rollout = env.rollout(5)
        >>> bool((rollout["next", "delayed"][2:] == rollout["next", "observation"][:3]).all())
        True
        >>> bool((rollout["next", "delayed"][:2] == rollout["observation"][0]).all())
        True
    """

    def __init__(
        self,
        steps: int,
        in_keys: list[NestedKey] | None = None,
        out_keys: list[NestedKey] | None = None,
    ) -> None:
        steps = check_count(steps, "steps", 0)
        super().__init__(in_keys, out_keys)
        self.steps = steps

    def _start(
        self, key: NestedKey, value: torch.Tensor, mask: torch.Tensor | None
    ) -> torch.Tensor:
        if self.steps:
            _queue(self._state, key, value, self.steps).fill(value, mask)
        return value

    def _advance(self, key: NestedKey, value: torch.Tensor) -> torch.Tensor:
        if not self.steps:
            return value
        return self._state[key].push(value)

    def __repr__(self) -> str:
        return (
            f"{type(self).__name__}(steps={self.steps}, in_keys={self.in_keys}, "
            f"out_keys={self.out_keys})"
        )


class ActionDelay(ActionStateTransform):
    """Executes the action of ``steps`` steps ago: ``a'_t = a_{t - steps}``, zeros before ``t = 0``.

    The policy's action reaches the env ``steps`` steps late. A reset fills the queue with
    zeros (clamped into the bounds where 0 is not admissible), so the first ``steps`` steps
    of an episode execute the zero action: no torque in the MuJoCo tasks, whose action
    bounds contain 0. The Real-World RL suite instead repeats the first action of its
    first episode and carries its queue over from one episode to the next; with a zero
    start no action crosses from one episode to the next. ``steps=0`` passes the actions
    through.

    The tensordict keeps the policy's action; pass ``executed_action_key`` to record the
    executed one. The delay is deterministic: there is nothing to seed. The action spec is
    unchanged.

    Args:
        steps: the delay in env steps (an integer >= 0).
        action_key: the action entry to delay.
        executed_action_key: if given, the action the base env executed at step ``t`` is
            written to ``("next", executed_action_key)`` (zeros at reset).

    Raises:
        ValueError: for ``steps`` that is not an integer >= 0 (the message names it).

    Examples:
        >>> import torch
        >>> from torchrl.envs import DMControlEnv, TransformedEnv
        >>> env = TransformedEnv(
        ...     DMControlEnv("cartpole", "swingup"),
        ...     ActionDelay(2, executed_action_key="executed_action"),
        ... )
        >>> actions = iter(torch.tensor([[0.25], [0.5], [0.75], [1.0], [-1.0]]))
        >>> rollout = env.rollout(5, lambda td: td.set("action", next(actions)))
        >>> rollout["action"].squeeze(-1).tolist()
        [0.25, 0.5, 0.75, 1.0, -1.0]
        >>> rollout["next", "executed_action"].squeeze(-1).tolist()
        [0.0, 0.0, 0.25, 0.5, 0.75]
    """

    def __init__(
        self,
        steps: int,
        action_key: NestedKey = "action",
        executed_action_key: NestedKey | None = None,
    ) -> None:
        steps = check_count(steps, "steps", 0)
        super().__init__(action_key, executed_action_key)
        self.steps = steps

    def _start(self, zero_action: torch.Tensor, mask: torch.Tensor | None) -> None:
        if self.steps:
            _queue(self._state, "queue", zero_action, self.steps).fill(zero_action, mask)

    def _execute(self, action: torch.Tensor) -> torch.Tensor:
        if not self.steps:
            return action
        return self._state["queue"].push(action)

    def __repr__(self) -> str:
        return (
            f"{type(self).__name__}(steps={self.steps}, action_key={self.action_key!r}, "
            f"executed_action_key={self.executed_action_key!r})"
        )
