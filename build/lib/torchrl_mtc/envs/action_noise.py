"""Gaussian noise on the executed action."""

from __future__ import annotations

from collections.abc import Sequence

import torch
from tensordict import NestedKey
from torchrl.data import Bounded

from torchrl_mtc.envs._gaussian import GaussianNoiseTransform
from torchrl_mtc.envs._stateful import ActionStateTransform
from torchrl_mtc.envs._validation import format_values


class ActionNoise(ActionStateTransform, GaussianNoiseTransform):
    """Adds Gaussian noise ``N(0, std^2)`` to the action the base env executes.

    The noisy action is clipped to the bounds of the action spec (the paper's
    protocol: ``a + N(0, sigma^2)`` clipped to ``[-1, 1]``). The action stored in
    the tensordict stays the policy's own, so replay buffers and
    log-probabilities refer to what the policy chose; pass
    ``executed_action_key`` to record the executed action too.

    Args:
        std: noise standard deviation, a scalar or one value per action
            dimension. ``0`` passes the action through untouched (not clipped).
        clip: clip the noisy action to the action spec's bounds; needs a
            bounded action spec.
        action_key: the action entry to perturb.
        executed_action_key: if given, the action the base env executed at step
            ``t`` is written to ``("next", executed_action_key)``, an observation
            entry (zeros at reset, when no action has been executed yet).

    Examples:
        >>> import torch
        >>> from torchrl.envs import DMControlEnv, TransformedEnv
        >>> env = TransformedEnv(
        ...     DMControlEnv("finger", "spin"),
        ...     ActionNoise(0.5, executed_action_key="executed_action"),
        ... )
        >>> _ = env.set_seed(0)
        >>> rollout = env.rollout(4, lambda td: td.set("action", torch.full((2,), 0.9)))
        >>> bool((rollout["action"] == 0.9).all())  # the policy's action
        True
        >>> bool((rollout["next", "executed_action"].abs() <= 1).all())  # clipped
        True
    """

    def __init__(
        self,
        std: float | Sequence[float] | torch.Tensor,
        clip: bool = True,
        action_key: NestedKey = "action",
        executed_action_key: NestedKey | None = None,
    ) -> None:
        super().__init__(
            action_key, executed_action_key, std=std, seed_salt=f"ActionNoise{action_key!r}"
        )
        self.clip = clip
        self._bounds: tuple[torch.Tensor, torch.Tensor] | None = None

    def _read_bounds(self) -> tuple[torch.Tensor, torch.Tensor]:
        spec = self._action_spec()
        if not isinstance(spec, Bounded):
            raise ValueError(
                f"clip=True needs a bounded action spec, but {self.action_key!r} has "
                f"{type(spec).__name__}; pass clip=False."
            )
        return spec.space.low.to(spec.dtype), spec.space.high.to(spec.dtype)

    def _start(self, zero_action: torch.Tensor, mask: torch.Tensor | None) -> None:
        """The noise carries nothing from one step to the next."""

    def _execute(self, action: torch.Tensor) -> torch.Tensor:
        if self._noiseless:
            return action
        noisy = self._add_noise(action)
        if self.clip:
            if self._bounds is None:
                self._bounds = self._read_bounds()
            noisy = noisy.clamp_(*self._bounds)
        return noisy

    def empty_cache(self) -> None:
        self._bounds = None
        super().empty_cache()

    def __repr__(self) -> str:
        return (
            f"{type(self).__name__}(std={format_values(self._std)}, clip={self.clip}, "
            f"action_key={self.action_key!r}, executed_action_key={self.executed_action_key!r})"
        )
