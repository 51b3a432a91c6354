"""The default ``in_keys`` of the observation perturbations: the observations of the world.

Without ``in_keys``, an observation perturbation takes the entries of the observation spec
of the env before it, resolved as soon as it joins that env, and leaves out the entries
that other transforms derive from the reward or from the executed action: a noisy
``episode_reward`` or ``executed_action`` is no perturbation of what the agent observes.
"""

from __future__ import annotations

from collections.abc import Iterator, Sequence
from typing import Any

from tensordict import NestedKey, unravel_key
from torchrl.data import Composite, TensorSpec
from torchrl.envs import Compose, EnvBase, Transform, TransformedEnv


def _leaf_transforms(transform: Transform) -> Iterator[Transform]:
    if isinstance(transform, Compose):
        for child in transform:
            yield from _leaf_transforms(child)
    else:
        yield transform


def non_observation_entries(env: EnvBase) -> set[NestedKey]:
    """The entries that the transforms of ``env`` derive from its reward or its executed action.

    These are the entries a transform writes from a reward entry (``RewardSum``'s
    ``episode_reward``, ``TargetReturn``'s ``target_return``; a transform with as many
    ``in_keys`` as ``out_keys`` pairs them one to one, so ``DoubleToFloat`` writes
    ``"reward"`` from the reward and ``"observation"`` from the observation) and the
    ``executed_action_key`` where an action transform records the executed action (this
    package's action transforms do), in ``env`` and in the transformed envs it wraps.
    Transforms inside the workers of a batched env are out of reach.
    """
    entries: set[NestedKey] = set()
    while isinstance(env, TransformedEnv):
        reward_keys = {*env.reward_keys, *env.base_env.reward_keys}
        for transform in _leaf_transforms(env.transform):
            executed_action_key = getattr(transform, "executed_action_key", None)
            if executed_action_key is not None:
                entries.add(unravel_key(executed_action_key))
            # Some TorchRL transforms report ``None`` for "every entry of a dtype".
            in_keys, out_keys = transform.in_keys or [], transform.out_keys or []
            if len(in_keys) == len(out_keys):  # entry by entry, as DoubleToFloat and RewardSum
                entries.update(
                    out_key
                    for in_key, out_key in zip(in_keys, out_keys, strict=True)
                    if in_key in reward_keys
                )
            elif reward_keys.intersection(in_keys):
                entries.update(out_keys)
        env = env.base_env
    return entries


class ObservationKeysTransform(Transform):
    """Base class of the transforms of observation entries, by default the env's observations.

    Without ``in_keys``, the transform takes every entry of the observation spec of the env
    before it that :meth:`_takes_by_default` accepts, except those listed by
    :func:`non_observation_entries` (a reward accumulator, a recorded executed action). The
    keys are resolved once, as soon as that spec is known: when the transform joins a
    :class:`~torchrl.envs.TransformedEnv`, directly or through a
    :class:`~torchrl.envs.Compose` attached to one; ``in_keys`` then lists the entries the
    transform will touch. Transforms inserted before it afterwards do not change them.
    Explicit ``in_keys`` are used as given.

    Args:
        in_keys: observation entries to transform; ``None`` (or empty) for the default.
        out_keys: where to write the transformed values. Defaults to ``in_keys`` (in place);
            other keys keep the env's own values beside the transformed ones.
    """

    def __init__(
        self,
        in_keys: Sequence[NestedKey] | None = None,
        out_keys: Sequence[NestedKey] | None = None,
        **kwargs: Any,
    ) -> None:
        if in_keys is None and out_keys is not None:
            raise ValueError("out_keys needs explicit in_keys to pair with.")
        super().__init__(
            in_keys=in_keys, out_keys=in_keys if out_keys is None else out_keys, **kwargs
        )
        if len(self.in_keys) != len(self.out_keys):
            raise ValueError(
                f"in_keys and out_keys must have the same length, got {self.in_keys} "
                f"and {self.out_keys}."
            )
        self._keys_pending = not self.in_keys

    def _takes_by_default(self, spec: TensorSpec) -> bool:
        """Whether the default ``in_keys`` take an entry of this spec: floating-point ones."""
        return spec.dtype is not None and spec.dtype.is_floating_point

    def _resolve_in_keys(self, observation_spec: Composite) -> None:
        """Sets the default ``in_keys`` (and ``out_keys``: in place) from the spec before this
        transform, unless they are set."""
        if not self._keys_pending:
            return
        parent = self.parent
        excluded = set() if parent is None else non_observation_entries(parent)
        self.in_keys = self.out_keys = [
            key
            for key, spec in observation_spec.items(True, True)
            if key not in excluded and self._takes_by_default(spec)
        ]
        self._keys_pending = False

    def set_container(self, container: Transform | EnvBase) -> None:
        super().set_container(container)
        if self._keys_pending:
            parent = self.parent
            if parent is not None:
                self._resolve_in_keys(parent.full_observation_spec)
