"""Gaussian observation noise."""

from __future__ import annotations

from collections.abc import Sequence

import torch
from tensordict import NestedKey, TensorDictBase
from torchrl.data import Composite, Unbounded

from torchrl_mtc.envs._gaussian import GaussianNoiseTransform
from torchrl_mtc.envs._observation_keys import ObservationKeysTransform
from torchrl_mtc.envs._validation import format_values


def _broadcasts_to(shape: torch.Size, target: torch.Size) -> bool:
    try:
        return torch.broadcast_shapes(shape, target) == target
    except RuntimeError:
        return False


class ObservationNoise(ObservationKeysTransform, GaussianNoiseTransform):
    """Adds Gaussian noise ``N(0, std^2)`` to observations, at reset and at every step.

    The policy sees the noisy observation (the paper's robustness protocol,
    ``std`` in ``{0.02, ..., 0.1}``). Noise is drawn in the observation's dtype
    from the transform's generator, seeded through the env (see
    :class:`~torchrl_mtc.envs._seeding.EnvSeededTransform`).

    Args:
        std: noise standard deviation, a scalar or one value per observation
            dimension (broadcast against the last dimension). ``0`` leaves the
            observations untouched.
        in_keys: observation entries to perturb. Defaults to every
            floating-point entry of the observation spec before the transform,
            resolved when it joins the env, except a reward accumulator
            (``RewardSum``'s ``episode_reward``) and a recorded executed action
            (an action transform's ``executed_action_key``); see
            :class:`~torchrl_mtc.envs._observation_keys.ObservationKeysTransform`.
        out_keys: where to write the noisy values. Defaults to ``in_keys``
            (in place). Give other keys to keep the clean values beside the
            noisy ones; the new keys are added to the observation spec.

    Perturbed entries get an unbounded spec: noise can push a value out of the
    declared bounds.

    Examples:
        >>> from torchrl.envs import GymEnv, TransformedEnv
        >>> env = TransformedEnv(GymEnv("HalfCheetah-v5"), ObservationNoise(0.1))
        >>> _ = env.set_seed(0)
        >>> env.rollout(3)["observation"].shape
        torch.Size([3, 17])
        >>> env = TransformedEnv(
        ...     GymEnv("HalfCheetah-v5"),
        ...     ObservationNoise(0.1, in_keys=["observation"], out_keys=["noisy_observation"]),
        ... )
        >>> sorted(env.observation_spec.keys())
        ['noisy_observation', 'observation']
        >>> from torchrl.envs import DMControlEnv, RewardSum
        >>> env = TransformedEnv(DMControlEnv("cartpole", "swingup"), RewardSum())
        >>> env.append_transform(ObservationNoise(0.1)).transform[-1].in_keys
        ['position', 'velocity']
    """

    def __init__(
        self,
        std: float | Sequence[float] | torch.Tensor,
        in_keys: Sequence[NestedKey] | None = None,
        out_keys: Sequence[NestedKey] | None = None,
    ) -> None:
        super().__init__(
            in_keys, out_keys, std=std, seed_salt=f"ObservationNoise{in_keys!r}{out_keys!r}"
        )

    def _cache_std(self) -> None:
        super()._cache_std()
        self._keys_checked = False

    def _call(self, next_tensordict: TensorDictBase) -> TensorDictBase:
        if not self._keys_checked:
            # A reset can come before the env builds its specs: pick and check the keys now.
            self.transform_observation_spec(self.parent.full_observation_spec.clone())
        return super()._call(next_tensordict)

    def _apply_transform(self, observation: torch.Tensor) -> torch.Tensor:
        return self._add_noise(observation)

    def _reset(
        self, tensordict: TensorDictBase, tensordict_reset: TensorDictBase
    ) -> TensorDictBase:
        return self._call(tensordict_reset)

    def transform_observation_spec(self, observation_spec: Composite) -> Composite:
        self._resolve_in_keys(observation_spec)
        for in_key, out_key in zip(self.in_keys, self.out_keys, strict=True):
            spec = observation_spec[in_key]
            if not _broadcasts_to(self._std.shape, spec.shape):
                raise ValueError(
                    f"std of shape {tuple(self._std.shape)} does not broadcast to "
                    f"{in_key!r} of shape {tuple(spec.shape)}."
                )
            observation_spec[out_key] = Unbounded(
                shape=spec.shape, dtype=spec.dtype, device=spec.device
            )
        self._keys_checked = True
        return observation_spec

    def __repr__(self) -> str:
        return (
            f"{type(self).__name__}(std={format_values(self._std)}, in_keys={self.in_keys}, "
            f"out_keys={self.out_keys})"
        )
