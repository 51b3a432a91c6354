"""Shared machinery of the transforms that carry a per-env state through an episode.

The delays and the corrupted values (dropped, stuck, repeated) remember, for every env of the
batch, something of the previous steps: a queue of observations or actions, or a countdown per
entry. The state starts at every reset (for the reset envs only, on a partial reset) and moves
on at every step. Inside a :class:`~torchrl.envs.ParallelEnv` worker each env has its own
transform and state; on top of a batched env the state has the batch's leading dimensions.
"""

from __future__ import annotations

import abc
import copy
from numbers import Integral, Real
from typing import Any

import torch
from tensordict import NestedKey, TensorDictBase
from torchrl.data import Bounded, Composite, TensorSpec, Unbounded
from torchrl.envs import Transform

from torchrl_mtc.envs._observation_keys import ObservationKeysTransform


def check_count(value: Any, name: str, minimum: int) -> int:
    """Returns ``value`` as an ``int``.

    Raises:
        ValueError: naming the value, unless it is an integer ``>= minimum`` (``bool`` refused).
    """
    if isinstance(value, bool) or not isinstance(value, Integral) or value < minimum:
        raise ValueError(f"{name} must be an integer >= {minimum}, got {value!r}.")
    return int(value)


def check_probability(value: Any, name: str = "probability") -> float:
    """Returns ``value`` as a ``float``.

    Raises:
        ValueError: naming the value, unless it is a number in ``[0, 1]`` (NaN refused).
    """
    if isinstance(value, bool) or not isinstance(value, Real) or not 0.0 <= value <= 1.0:
        raise ValueError(f"{name} must be a number in [0, 1], got {value!r}.")
    return float(value)


def reset_mask(tensordict: TensorDictBase, batch_size: torch.Size) -> torch.Tensor | None:
    """The envs of the batch that a reset concerns, shaped ``batch_size``; ``None`` for all."""
    reset = tensordict.get("_reset", None)
    if reset is None:
        return None
    mask = reset.reshape(batch_size)
    return None if bool(mask.all()) else mask


def expand_mask(mask: torch.Tensor, value: torch.Tensor) -> torch.Tensor:
    """``mask`` (over the leading dimensions of ``value``) with trailing singleton dimensions."""
    return mask.reshape(*mask.shape, *(1,) * (value.ndim - mask.ndim))


def masked(mask: torch.Tensor | None, new: torch.Tensor, old: torch.Tensor | None) -> torch.Tensor:
    """``new`` where ``mask`` holds and ``old`` elsewhere (``new`` everywhere without a mask)."""
    if mask is None or old is None:
        return new
    return torch.where(expand_mask(mask, new), new, old)


class ObservationStateTransform(ObservationKeysTransform, metaclass=abc.ABCMeta):
    """Base class of observation transforms with a per-env state.

    :meth:`_start` gives the observation returned by a reset and starts the state of the
    reset envs; :meth:`_advance` gives the observation returned by a step and moves the
    state on. Subclasses keep their state in ``self._state``, one entry per observation key,
    off the ``nn.Module`` (whose attribute writes are slow).

    Args:
        in_keys: observation entries to transform. Defaults to every floating-point and
            every ``uint8`` (image) entry of the observation spec before the transform,
            resolved when it joins the env, except a reward accumulator (``RewardSum``'s
            ``episode_reward``) and a recorded executed action (see
            :class:`~torchrl_mtc.envs._observation_keys.ObservationKeysTransform`); integer
            counters and boolean flags are left alone.
        out_keys: where to write the transformed values. Defaults to ``in_keys`` (in
            place); other keys keep the env's own values beside the transformed ones.
    """

    def __init__(
        self,
        in_keys: list[NestedKey] | None = None,
        out_keys: list[NestedKey] | None = None,
        **kwargs: Any,
    ) -> None:
        super().__init__(in_keys, out_keys, **kwargs)
        self._state: dict[NestedKey, Any] = {}
        self._keys_checked = False

    @abc.abstractmethod
    def _start(
        self, key: NestedKey, value: torch.Tensor, mask: torch.Tensor | None
    ) -> torch.Tensor:
        """The observation a reset returns for ``key``; starts the state where ``mask`` holds."""

    @abc.abstractmethod
    def _advance(self, key: NestedKey, value: torch.Tensor) -> torch.Tensor:
        """The observation a step returns for ``key``, from the env's ``value``."""

    def _output_spec(self, spec: TensorSpec) -> TensorSpec:
        """The spec of a transformed entry; the values stay in the input's space by default."""
        return spec.clone()

    def _takes_by_default(self, spec: TensorSpec) -> bool:
        return super()._takes_by_default(spec) or spec.dtype == torch.uint8

    def transform_observation_spec(self, observation_spec: Composite) -> Composite:
        self._resolve_in_keys(observation_spec)
        for in_key, out_key in zip(self.in_keys, self.out_keys, strict=True):
            observation_spec[out_key] = self._output_spec(observation_spec[in_key])
        self._keys_checked = True
        return observation_spec

    def _reset(
        self, tensordict: TensorDictBase, tensordict_reset: TensorDictBase
    ) -> TensorDictBase:
        if not self._keys_checked:
            # A reset can come before the env builds its specs: pick the keys now.
            self.transform_observation_spec(self.parent.full_observation_spec.clone())
        mask = reset_mask(tensordict, tensordict_reset.batch_size)
        for in_key, out_key in zip(self.in_keys, self.out_keys, strict=True):
            tensordict_reset.set(out_key, self._start(in_key, tensordict_reset.get(in_key), mask))
        return tensordict_reset

    def _step(self, tensordict: TensorDictBase, next_tensordict: TensorDictBase) -> TensorDictBase:
        for in_key, out_key in zip(self.in_keys, self.out_keys, strict=True):
            next_tensordict.set(out_key, self._advance(in_key, next_tensordict.get(in_key)))
        return next_tensordict

    def clone(self) -> ObservationStateTransform:
        copied = super().clone()
        copied._state = copy.deepcopy(self._state)
        return copied


class ActionStateTransform(Transform, metaclass=abc.ABCMeta):
    """Base class of transforms that change the executed action with a per-env state.

    :meth:`_start` starts the state of the reset envs; :meth:`_execute` maps the policy's
    action to the one the base env executes, and moves the state on. The tensordict keeps the
    policy's action under ``action_key``, so replay buffers and log-probabilities refer to what
    the policy chose; the action spec is unchanged (the policy acts in the same space, and
    the executed action stays in it).

    Args:
        action_key: the action entry.
        executed_action_key: if given, the action the base env executed at step ``t`` is
            written to ``("next", executed_action_key)``, an observation entry (zeros at
            reset, when no action has been executed yet).
    """

    def __init__(
        self,
        action_key: NestedKey = "action",
        executed_action_key: NestedKey | None = None,
        **kwargs: Any,
    ) -> None:
        super().__init__(in_keys_inv=[action_key], out_keys_inv=[action_key], **kwargs)
        self.action_key = action_key
        self.executed_action_key = executed_action_key
        self._state: dict[str, Any] = {}

    @abc.abstractmethod
    def _start(self, zero_action: torch.Tensor, mask: torch.Tensor | None) -> None:
        """Starts the state where ``mask`` holds; ``zero_action`` has the batch's shape."""

    @abc.abstractmethod
    def _execute(self, action: torch.Tensor) -> torch.Tensor:
        """The action the base env executes instead of the policy's ``action``."""

    def _action_spec(self) -> TensorSpec:
        return self.parent.full_action_spec[self.action_key]

    def _zero_action(self) -> torch.Tensor:
        """Zeros in the action's shape, clamped into the bounds where 0 is not admissible."""
        spec = self._action_spec()
        zero = spec.zero()
        if isinstance(spec, Bounded):
            zero = zero.clamp(spec.space.low.to(spec.dtype), spec.space.high.to(spec.dtype))
        return zero

    def _inv_call(self, tensordict: TensorDictBase) -> TensorDictBase:
        # ``tensordict`` is a copy of the caller's: the policy's action stays in the caller's.
        action = tensordict.get(self.action_key, None)
        if action is None:
            if self.missing_tolerance:
                return tensordict
            raise KeyError(f"{self}: {self.action_key!r} not found in {tensordict}.")
        executed = self._execute(action)
        tensordict.set(self.action_key, executed)
        if self.executed_action_key is not None:
            tensordict.set(self.executed_action_key, executed)
        return tensordict

    def _step(self, tensordict: TensorDictBase, next_tensordict: TensorDictBase) -> TensorDictBase:
        if self.executed_action_key is not None:
            next_tensordict.set(self.executed_action_key, tensordict.get(self.executed_action_key))
        return next_tensordict

    def _reset(
        self, tensordict: TensorDictBase, tensordict_reset: TensorDictBase
    ) -> TensorDictBase:
        self._start(self._zero_action(), reset_mask(tensordict, tensordict_reset.batch_size))
        if self.executed_action_key is not None:
            tensordict_reset.set(self.executed_action_key, self._action_spec().zero())
        return tensordict_reset

    def transform_observation_spec(self, observation_spec: Composite) -> Composite:
        if self.executed_action_key is not None:
            spec = self._action_spec()
            observation_spec[self.executed_action_key] = Unbounded(
                shape=spec.shape, dtype=spec.dtype, device=spec.device
            )
        return observation_spec

    def clone(self) -> ActionStateTransform:
        copied = super().clone()
        copied._state = copy.deepcopy(self._state)
        return copied
