"""Spurious observation dimensions driven by a fixed linear-Gaussian process."""

from __future__ import annotations

from dataclasses import dataclass, replace

import torch
from tensordict import NestedKey, TensorDictBase
from torchrl.data import Composite, Unbounded

from torchrl_mtc.envs._seeding import EnvSeededTransform

_BLOCK = 64
"""Steps of the process simulated at once: a per-step row lookup replaces three small ops."""


@dataclass
class _ProcessState:
    """The distractors' running state, kept off the module: module attribute writes are slow."""

    current: torch.Tensor | None = None
    """``x_t``, of shape ``[*batch, dim]``."""
    ahead: torch.Tensor | None = None
    """``x_{t+1}, ..., x_{t+_BLOCK}``, simulated from ``current``; dropped at reset."""
    cursor: int = 0
    """Index in ``ahead`` of the next state."""


class SpuriousDistractors(EnvSeededTransform):
    """Appends ``dim`` distractor dimensions that follow ``x_{t+1} = A x_t + eps_t``.

    The distractors are independent of the state, the action and the reward,
    yet autocorrelated, so a learner can pick up spurious correlations with
    them (the paper's appendix on spurious correlations). ``A`` is fixed by
    ``matrix_seed``: a Gaussian matrix rescaled to the largest singular value
    ``spectral_norm < 1``, which bounds its spectral radius below 1. With
    ``eps_t ~ N(0, scale^2 (I - A A^T))`` and ``x_0 ~ N(0, scale^2 I)`` the
    process starts in, and keeps, its stationary law: every distractor has
    standard deviation ``scale`` at every step.

    ``x_0`` and ``eps_t`` come from the transform's generator, seeded through
    the env (see :class:`~torchrl_mtc.envs._seeding.EnvSeededTransform`); the
    state is redrawn at every reset.

    Args:
        dim: number of distractor dimensions (>= 1).
        in_key: observation the distractors are concatenated to (last dimension).
        out_key: if given, the distractors are written to this new entry and
            ``in_key`` is left as it is.
        spectral_norm: largest singular value of ``A``, in ``[0, 1)``; the
            closer to 1, the slower the distractors move.
        scale: stationary standard deviation of each distractor (> 0).
        matrix_seed: seed of ``A``, independent of the env seed, so that
            training and evaluation see the same process.
        dtype: dtype of the ``out_key`` entry, a ``torch.dtype`` or its name
            (``"float64"``); a concatenation takes the dtype of ``in_key``.

    Examples:
        >>> from torchrl.envs import GymEnv, TransformedEnv
        >>> env = TransformedEnv(GymEnv("HalfCheetah-v5"), SpuriousDistractors(8))
        >>> env.observation_spec["observation"].shape
        torch.Size([25])
        >>> env = TransformedEnv(
        ...     GymEnv("HalfCheetah-v5"), SpuriousDistractors(8, out_key="distractors")
        ... )
        >>> env.rollout(5)["distractors"].shape
        torch.Size([5, 8])
    """

    def __init__(
        self,
        dim: int,
        in_key: NestedKey = "observation",
        out_key: NestedKey | None = None,
        *,
        spectral_norm: float = 0.9,
        scale: float = 1.0,
        matrix_seed: int = 0,
        dtype: torch.dtype | str = torch.float32,
    ) -> None:
        if isinstance(dim, bool) or not isinstance(dim, int) or dim < 1:
            raise ValueError(f"dim must be a positive integer, got {dim!r}.")
        if not 0 <= spectral_norm < 1:
            raise ValueError(f"spectral_norm must lie in [0, 1), got {spectral_norm!r}.")
        if not scale > 0:
            raise ValueError(f"scale must be > 0, got {scale!r}.")
        self.concatenate = out_key is None
        super().__init__(
            in_keys=[in_key] if self.concatenate else [],
            out_keys=[in_key if self.concatenate else out_key],
            seed_salt=f"SpuriousDistractors({in_key!r}, {out_key!r})",
        )
        self.dim = dim
        self.spectral_norm = float(spectral_norm)
        self.scale = float(scale)
        self.matrix_seed = matrix_seed
        self.dtype = getattr(torch, dtype) if isinstance(dtype, str) else dtype
        transition = torch.randn(
            dim, dim, generator=torch.Generator().manual_seed(matrix_seed), dtype=torch.float64
        )
        transition *= self.spectral_norm / torch.linalg.matrix_norm(transition, ord=2)
        innovation_cov = torch.eye(dim, dtype=torch.float64) - transition @ transition.T
        # Row-vector convention: states are rows, so x_{t+1} = x_t A^T + z L^T.
        self.register_buffer("_transition_t", transition.T.to(torch.float32).contiguous())
        self.register_buffer(
            "_innovation_factor_t",
            (self.scale * torch.linalg.cholesky(innovation_cov)).T.to(torch.float32).contiguous(),
        )
        self._process = _ProcessState()

    @property
    def transition_matrix(self) -> torch.Tensor:
        """The fixed matrix ``A`` of ``x_{t+1} = A x_t + eps_t``."""
        return self._transition_t.T

    def _set_seed(self, seed: int) -> None:
        super()._set_seed(seed)
        process = self.__dict__.get("_process")  # absent while the base class seeds in __init__
        if process is not None:
            process.ahead = None  # states drawn ahead from the previous seed

    def _simulate(self, current: torch.Tensor) -> torch.Tensor:
        """Returns the next ``_BLOCK`` states of the process started at ``current``."""
        rows = current.shape[:-1].numel()
        innovations = torch.randn(_BLOCK, rows, self.dim, generator=self._generator)
        innovations = innovations @ self._innovation_factor_t
        states = torch.empty_like(innovations)
        previous = current.reshape(rows, self.dim)
        for step in range(_BLOCK):
            previous = torch.addmm(innovations[step], previous, self._transition_t, out=states[step])
        return states.view(_BLOCK, *current.shape)

    def _write(self, tensordict: TensorDictBase) -> TensorDictBase:
        (out_key,) = self.out_keys
        distractors = self._process.current
        if self.concatenate:
            observation = tensordict.get(out_key)
            if distractors.dtype != observation.dtype or distractors.device != observation.device:
                distractors = distractors.to(observation.device, observation.dtype)
            return tensordict.set(out_key, torch.cat([observation, distractors], -1))
        return tensordict.set(out_key, distractors.to(self.dtype))

    def _reset(
        self, tensordict: TensorDictBase, tensordict_reset: TensorDictBase
    ) -> TensorDictBase:
        process = self._process
        shape = (*tensordict_reset.batch_size, self.dim)
        fresh = self.scale * torch.randn(shape, generator=self._generator)
        reset_mask = tensordict.get("_reset", None)
        if process.current is None or reset_mask is None or process.current.shape != shape:
            process.current = fresh
        else:
            mask = reset_mask.reshape(*tensordict_reset.batch_size, 1)
            process.current = torch.where(mask, fresh, process.current)
        process.ahead = None
        return self._write(tensordict_reset)

    def _step(
        self, tensordict: TensorDictBase, next_tensordict: TensorDictBase
    ) -> TensorDictBase:
        process = self._process
        if process.ahead is None or process.cursor == _BLOCK:
            process.ahead = self._simulate(process.current)
            process.cursor = 0
        process.current = process.ahead[process.cursor]
        process.cursor += 1
        return self._write(next_tensordict)

    def transform_observation_spec(self, observation_spec: Composite) -> Composite:
        (out_key,) = self.out_keys
        if self.concatenate:
            spec = observation_spec[out_key]
            shape = (*spec.shape[:-1], spec.shape[-1] + self.dim)
            observation_spec[out_key] = Unbounded(shape=shape, dtype=spec.dtype, device=spec.device)
        else:
            observation_spec[out_key] = Unbounded(
                shape=(*observation_spec.shape, self.dim),
                dtype=self.dtype,
                device=observation_spec.device,
            )
        return observation_spec

    def clone(self) -> SpuriousDistractors:
        copy = super().clone()
        copy._process = replace(self._process)
        return copy

    def __getstate__(self) -> dict:
        state = super().__getstate__()
        state["_process"] = _ProcessState()
        return state

    def __repr__(self) -> str:
        (out_key,) = self.out_keys
        where = f"in_key={out_key!r}" if self.concatenate else f"out_key={out_key!r}"
        return (
            f"{type(self).__name__}(dim={self.dim}, {where}, spectral_norm={self.spectral_norm:g}, "
            f"scale={self.scale:g}, matrix_seed={self.matrix_seed})"
        )
