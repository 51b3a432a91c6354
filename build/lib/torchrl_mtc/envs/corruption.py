"""Dropped, stuck and repeated values (the Real-World RL suite's non-Gaussian noise).

Each entry of an observation or action runs its own countdown: an event (dropping,
sticking) starts with probability ``probability`` on an entry where none is running and
lasts ``duration`` values, the one it starts on included; repeated actions count over the
whole action. The draws come from the transform's generator, seeded through the env (see
:class:`~torchrl_mtc.envs._seeding.EnvSeededTransform`), so ``env.set_seed(s)`` fixes
them on an env with one simulator; the countdowns restart at every reset.

The observation transforms take ``in_keys`` and ``out_keys`` as
:class:`~torchrl_mtc.envs._stateful.ObservationStateTransform` does, the action transforms
``action_key`` and ``executed_action_key`` as
:class:`~torchrl_mtc.envs._stateful.ActionStateTransform` does. A probability outside
``[0, 1]`` or a duration that is not an integer >= 1 raises a ``ValueError`` naming the value.
"""

from __future__ import annotations

import abc
from dataclasses import dataclass
from typing import Any

import torch
from tensordict import NestedKey
from torchrl.data import Bounded, TensorSpec

from torchrl_mtc.envs._seeding import EnvSeededTransform
from torchrl_mtc.envs._stateful import (
    ActionStateTransform,
    ObservationStateTransform,
    check_count,
    check_probability,
    expand_mask,
    masked,
)


@dataclass
class _Countdown:
    """Values left in the running event of each entry (0: none) and, where it matters, the
    value each entry showed last (``None`` before the first)."""

    remaining: torch.Tensor
    shown: torch.Tensor | None = None
    # The envs restarted since they last showed a value, where ``shown`` is a stale one.
    restarted: torch.Tensor | None = None

    def where(self, mask: torch.Tensor | None, other: _Countdown | None) -> _Countdown:
        """This state where ``mask`` holds and ``other`` elsewhere (this state without a mask)."""
        if mask is None or other is None:
            return self
        remaining = masked(mask, self.remaining, other.remaining)
        if self.shown is not None:
            return _Countdown(remaining, masked(mask, self.shown, other.shown))
        if other.shown is None:
            return _Countdown(remaining)
        restarted = mask if other.restarted is None else mask | other.restarted
        return _Countdown(remaining, other.shown, restarted)

    def last(self, value: torch.Tensor) -> torch.Tensor:
        """The value each entry showed last; ``value`` where it has shown none this episode."""
        if self.shown is None:
            return value
        if self.restarted is None:
            return self.shown
        return torch.where(expand_mask(self.restarted, value), value, self.shown)

    def show(self, value: torch.Tensor) -> torch.Tensor:
        """Records ``value`` as the value each entry showed last, and returns it."""
        self.shown, self.restarted = value, None
        return value


class _Events(EnvSeededTransform):
    """The probability and duration of the events, their draws, and the two countdowns."""

    def __init__(self, probability: float, duration: int, **kwargs: Any) -> None:
        probability = check_probability(probability)
        duration = check_count(duration, "duration", 1)
        super().__init__(**kwargs)
        self.probability = probability
        self.duration = duration

    def _starts(self, shape: torch.Size, device: torch.device) -> torch.Tensor:
        """Whether an event starts, for each entry of ``shape``, with ``probability``."""
        return torch.rand(shape, generator=self._generator).to(device) < self.probability

    def _running(self, state: _Countdown, value: torch.Tensor) -> torch.Tensor:
        """Whether each entry of ``value`` is in an event; moves the countdowns on.

        An idle entry starts an event with ``probability``: it covers this value and the next
        ``duration - 1`` ones.
        """
        starts = (state.remaining == 0) & self._starts(value.shape, value.device)
        remaining = torch.where(starts, self.duration, state.remaining)
        running = remaining > 0
        state.remaining = torch.where(running, remaining - 1, 0)
        return running

    def _drop(self, state: _Countdown, value: torch.Tensor, zero: torch.Tensor) -> torch.Tensor:
        """``value`` with the dropped entries at ``zero``."""
        return torch.where(self._running(state, value), zero, value)

    def _stick(self, state: _Countdown, value: torch.Tensor) -> torch.Tensor:
        """``value`` with the stuck entries at the value they showed last (an episode's first
        value, which has none, sticks at itself)."""
        last = state.last(value)
        # ``torch.where`` copies: what sticks is not a buffer its owner may overwrite.
        return state.show(torch.where(self._running(state, value), last, value))

    def _fields(self) -> str:
        return f"probability={self.probability:g}, duration={self.duration}"


class _ObservationEvents(ObservationStateTransform, _Events):
    """Events on observation entries, at reset and at every step."""

    def __init__(
        self,
        probability: float,
        duration: int = 1,
        in_keys: list[NestedKey] | None = None,
        out_keys: list[NestedKey] | None = None,
    ) -> None:
        super().__init__(
            in_keys,
            out_keys,
            probability=probability,
            duration=duration,
            seed_salt=f"{type(self).__name__}{in_keys!r}{out_keys!r}",
        )

    @abc.abstractmethod
    def _emit(self, state: _Countdown, value: torch.Tensor) -> torch.Tensor:
        """The observation shown for the env's ``value``; moves ``state`` on."""

    def _start(
        self, key: NestedKey, value: torch.Tensor, mask: torch.Tensor | None
    ) -> torch.Tensor:
        state = _Countdown(value.new_zeros(value.shape, dtype=torch.int64))
        shown = self._emit(state, value)
        self._state[key] = state.where(mask, self._state.get(key))
        return shown

    def _advance(self, key: NestedKey, value: torch.Tensor) -> torch.Tensor:
        return self._emit(self._state[key], value)

    def __repr__(self) -> str:
        return (
            f"{type(self).__name__}({self._fields()}, in_keys={self.in_keys}, "
            f"out_keys={self.out_keys})"
        )


class _ActionEvents(ActionStateTransform, _Events):
    """Events on the entries of the executed action."""

    def __init__(
        self,
        probability: float,
        duration: int = 1,
        action_key: NestedKey = "action",
        executed_action_key: NestedKey | None = None,
    ) -> None:
        super().__init__(
            action_key,
            executed_action_key,
            probability=probability,
            duration=duration,
            seed_salt=f"{type(self).__name__}({action_key!r})",
        )

    def _start(self, zero_action: torch.Tensor, mask: torch.Tensor | None) -> None:
        state = _Countdown(zero_action.new_zeros(zero_action.shape, dtype=torch.int64))
        self._state["events"] = state.where(mask, self._state.get("events"))

    def __repr__(self) -> str:
        return (
            f"{type(self).__name__}({self._fields()}, action_key={self.action_key!r}, "
            f"executed_action_key={self.executed_action_key!r})"
        )


class DroppedObservations(_ObservationEvents):
    """Replaces observation entries by 0 for ``duration`` steps, each with ``probability``.

    At every observation (the reset's included), each entry that is not being dropped
    starts a drop with probability ``p``: it then reads 0 for this observation and the next
    ``duration - 1`` ones, after which it may be dropped again at once. With
    ``duration=1`` each entry is replaced by 0 independently with probability ``p`` at each
    step; ``p=1`` gives zeros, ``p=0`` the observations untouched. This is the Real-World RL
    suite's ``dropped`` noise (``observations_prob``, ``observations_steps``), whose
    countdowns this transform restarts at every reset. Where a bounded spec excludes 0, its
    bounds are widened to include it; other specs are unchanged.

    Args:
        probability: the probability ``p`` in ``[0, 1]`` that an entry starts a drop.
        duration: observations a drop lasts (an integer >= 1).
        in_keys: observation entries to corrupt; by default the floating-point and ``uint8``
            (image) observations (see the module's description).
        out_keys: where to write the corrupted values. Defaults to ``in_keys`` (in place).

    Examples:
        >>> from torchrl.envs import GymEnv, TransformedEnv
        >>> env = TransformedEnv(
        ...     GymEnv("HalfCheetah-v5"),
        ...     DroppedObservations(0.5, in_keys=["observation"], out_keys=["dropped"]),
        ... )
        >>> _ = env.set_seed(0)
        >>> rollout = env.rollout(100)
        >>> dropped, clean = rollout["next", "dropped"], rollout["next", "observation"]
        >>> 0.4 < (dropped == 0).float().mean().item() < 0.6
        True
        >>> bool((dropped == clean)[dropped != 0].all())
        True
    """

    def _emit(self, state: _Countdown, value: torch.Tensor) -> torch.Tensor:
        return self._drop(state, value, value.new_zeros(()))

    def _output_spec(self, spec: TensorSpec) -> TensorSpec:
        if not isinstance(spec, Bounded):
            return spec.clone()
        low, high = spec.space.low, spec.space.high
        return Bounded(
            low=low.clamp(max=0),
            high=high.clamp(min=0),
            shape=spec.shape,
            dtype=spec.dtype,
            device=spec.device,
        )


class StuckObservations(_ObservationEvents):
    """Holds observation entries at the value they showed last for ``duration`` steps, each
    with probability ``probability``.

    At every observation (the reset's included), each entry that is not stuck sticks with
    probability ``p``: it then shows the value it showed last for this observation and the
    next ``duration - 1`` ones, after which it may stick again at once (at the same value).
    The reset's observation has no earlier value and sticks at itself: it is always the
    env's, but a stick that starts there holds it for the next ``duration - 1``
    observations. So an entry of an episode's second observation shows the reset value with
    probability ``p + (1 - p) p`` for ``duration >= 2`` (``p`` for ``duration=1``), and in
    the long run a share ``p d / (1 - p + p d)`` of the values is stuck (``d`` the
    duration). ``p=1`` freezes every entry at its reset value; ``p=0`` returns the
    observations untouched. This is the Real-World RL suite's ``stuck`` noise
    (``observations_prob``, ``observations_steps``) with its timing, except that the suite
    carries the countdowns and the last values over from one episode to the next (its first
    episode goes as here), and this transform restarts them at every reset. The observation
    spec is unchanged: a stuck value is a past value of the same entry.

    Args:
        probability: the probability ``p`` in ``[0, 1]`` that an entry sticks.
        duration: observations a stuck entry holds its value (an integer >= 1).
        in_keys: observation entries to corrupt; by default the floating-point and ``uint8``
            (image) observations (see the module's description).
        out_keys: where to write the corrupted values. Defaults to ``in_keys`` (in place).

    Examples:
        >>> from torchrl.envs import GymEnv, TransformedEnv
        >>> env = TransformedEnv(GymEnv("HalfCheetah-v5"), StuckObservations(1.0, duration=3))
        >>> rollout = env.rollout(4)
        >>> bool((rollout["next", "observation"] == rollout["observation"][0]).all())
        True
    """

    def _emit(self, state: _Countdown, value: torch.Tensor) -> torch.Tensor:
        return self._stick(state, value)


class DroppedActions(_ActionEvents):
    """Executes 0 instead of action entries for ``duration`` steps, each with probability
    ``probability``.

    At every step, each entry that is not being dropped starts a drop with probability
    ``p``: the base env then executes 0 for it at this step and the next ``duration - 1``
    ones (0 clamped into the bounds where it is not admissible). ``p=1`` executes the zero
    action, ``p=0`` the policy's. This is the Real-World RL suite's ``dropped`` action
    noise (``actions_prob``, ``actions_steps``). The tensordict keeps the policy's action;
    ``executed_action_key`` records the executed one. The action spec is unchanged.

    Args:
        probability: the probability ``p`` in ``[0, 1]`` that an entry starts a drop.
        duration: steps a drop lasts (an integer >= 1).
        action_key: the action entry to corrupt.
        executed_action_key: if given, where to record the executed action.

    Examples:
        >>> import torch
        >>> from torchrl.envs import DMControlEnv, TransformedEnv
        >>> env = TransformedEnv(
        ...     DMControlEnv("walker", "walk"),
        ...     DroppedActions(1.0, executed_action_key="executed_action"),
        ... )
        >>> rollout = env.rollout(3, lambda td: td.set("action", torch.full((6,), 0.5)))
        >>> bool((rollout["next", "executed_action"] == 0).all())
        True
    """

    def _start(self, zero_action: torch.Tensor, mask: torch.Tensor | None) -> None:
        super()._start(zero_action, mask)
        self._state["zero"] = zero_action

    def _execute(self, action: torch.Tensor) -> torch.Tensor:
        return self._drop(self._state["events"], action, self._state["zero"])


class StuckActions(_ActionEvents):
    """Holds executed action entries at the value they executed last for ``duration`` steps,
    each with probability ``probability``.

    At every step, each entry that is not stuck sticks with probability ``p``: the base env
    executes the value it executed last for this step and the next ``duration - 1`` ones
    instead of the policy's, after which the entry may stick again at once. The first step
    of an episode has no earlier value and sticks at itself: it executes the policy's
    action, but a stick that starts there holds it for the next ``duration - 1`` steps. So
    an entry of an episode's second executed action is the first one with probability
    ``p + (1 - p) p`` for ``duration >= 2`` (``p`` for ``duration=1``). ``p=1`` executes the
    episode's first action throughout; ``p=0`` the policy's. This is the Real-World RL
    suite's ``stuck`` action noise (``actions_prob``, ``actions_steps``) with its timing,
    except that the suite carries the countdowns and the last action over from one episode
    to the next (its first episode goes as here), and this transform restarts them at every
    reset. The tensordict keeps the policy's action; ``executed_action_key`` records the
    executed one. The action spec is unchanged.

    Args:
        probability: the probability ``p`` in ``[0, 1]`` that an entry sticks.
        duration: steps a stuck entry holds its value (an integer >= 1).
        action_key: the action entry to corrupt.
        executed_action_key: if given, where to record the executed action.

    Examples:
        >>> from torchrl.envs import GymEnv, TransformedEnv
        >>> env = TransformedEnv(
        ...     GymEnv("HalfCheetah-v5"),
        ...     StuckActions(1.0, executed_action_key="executed_action"),
        ... )
        >>> rollout = env.rollout(4)
        >>> bool((rollout["next", "executed_action"] == rollout["action"][0]).all())
        True
    """

    def _execute(self, action: torch.Tensor) -> torch.Tensor:
        return self._stick(self._state["events"], action)


class RepeatedActions(_ActionEvents):
    """Applies the previous action again for ``duration`` steps, with probability ``probability``.

    After every freshly executed action, with probability ``p`` the base env executes that
    same action again for the next ``duration`` steps instead of the policy's; then the
    policy's action is executed again, so a fresh action follows every repetition. With
    ``p=1`` every action is held for ``duration + 1`` steps: the Real-World RL suite's
    ``repetition`` noise, whose ``actions_steps`` counts the fresh step too
    (``actions_steps = duration + 1``). ``p=0`` executes the policy's actions. The whole
    action repeats (entries are not drawn separately). The tensordict keeps the policy's
    action; ``executed_action_key`` records the executed one. The action spec is unchanged.

    Args:
        probability: the probability ``p`` in ``[0, 1]`` that a fresh action is repeated.
        duration: steps a repetition lasts (an integer >= 1).
        action_key: the action entry to repeat.
        executed_action_key: if given, where to record the executed action.

    Examples:
        >>> import torch
        >>> from torchrl.envs import DMControlEnv, TransformedEnv
        >>> env = TransformedEnv(
        ...     DMControlEnv("cartpole", "swingup"),
        ...     RepeatedActions(1.0, duration=1, executed_action_key="executed_action"),
        ... )
        >>> actions = iter(torch.tensor([[0.25], [0.5], [0.75], [1.0], [-1.0]]))
        >>> rollout = env.rollout(5, lambda td: td.set("action", next(actions)))
        >>> rollout["next", "executed_action"].squeeze(-1).tolist()
        [0.25, 0.25, 0.75, 0.75, -1.0]
    """

    def _start(self, zero_action: torch.Tensor, mask: torch.Tensor | None) -> None:
        # One countdown per env of the batch, over the whole action.
        batch_shape = zero_action.shape[: self.parent.batch_dims]
        state = _Countdown(zero_action.new_zeros(batch_shape, dtype=torch.int64))
        self._state["events"] = state.where(mask, self._state.get("events"))

    def _execute(self, action: torch.Tensor) -> torch.Tensor:
        state = self._state["events"]
        repeating = state.remaining > 0
        if state.shown is not None:
            action = torch.where(expand_mask(repeating, action), state.shown, action)
        starts = self._starts(repeating.shape, repeating.device)
        state.remaining = torch.where(
            repeating, state.remaining - 1, torch.where(starts, self.duration, 0)
        )
        # A copy: ``action`` may be a buffer that its owner overwrites (shared memory).
        state.show(action.clone() if state.shown is None else action)
        return action
