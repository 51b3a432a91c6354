"""Shared machinery of the additive Gaussian noise transforms."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import torch

from torchrl_mtc.envs._seeding import EnvSeededTransform
from torchrl_mtc.envs._validation import as_std


class GaussianNoiseTransform(EnvSeededTransform):
    """Base class for transforms adding ``N(0, std^2)`` noise, ``std`` a scalar or per dimension."""

    def __init__(self, std: float | Sequence[float] | torch.Tensor, **kwargs: Any) -> None:
        super().__init__(**kwargs)
        self.register_buffer("_std", as_std(std))
        self._cache_std()

    @property
    def std(self) -> torch.Tensor:
        """The noise standard deviation; assign a number or a sequence to change it."""
        return self._std

    @std.setter
    def std(self, value: float | Sequence[float] | torch.Tensor) -> None:
        self._std = as_std(value).to(self._std.device)
        self._cache_std()

    def _cache_std(self) -> None:
        self._noiseless = bool((self._std == 0).all())
        # A Python float lets torch.normal draw and shift in one call, the cheapest path.
        self._scalar_std = self._std.item() if self._std.ndim == 0 else None

    def _add_noise(self, value: torch.Tensor) -> torch.Tensor:
        """Returns ``value`` plus fresh noise (``value`` itself when ``std`` is 0)."""
        if self._noiseless:
            return value
        if self._scalar_std is not None and value.device == self._generator.device:
            return torch.normal(value, self._scalar_std, generator=self._generator)
        noise = torch.randn(value.shape, generator=self._generator, dtype=value.dtype)
        return noise.to(value.device).mul_(self._std).add_(value)
