"""Checks of user-supplied values (perturbation strengths, task names), shared by the envs."""

from __future__ import annotations

from collections.abc import Sequence
from numbers import Real

import numpy as np
import torch


def as_std(
    value: float | Sequence[float] | torch.Tensor | np.ndarray, name: str = "std"
) -> torch.Tensor:
    """Returns ``value`` as a float tensor of standard deviations (a scalar or one per dimension).

    Raises:
        ValueError: if a value is negative or not finite, or ``value`` is empty.
        TypeError: if ``value`` is neither a number, a sequence of numbers nor an array.
    """
    if isinstance(value, (torch.Tensor, np.ndarray)):
        std = torch.as_tensor(value).detach().to(torch.get_default_dtype()).clone()
    elif isinstance(value, Real):
        std = torch.tensor(float(value))
    elif isinstance(value, Sequence) and not isinstance(value, str):
        std = torch.tensor([float(v) for v in value])
    else:
        raise TypeError(f"{name} must be a number or a sequence of numbers, got {value!r}.")
    if std.numel() == 0:
        raise ValueError(f"{name} must not be empty, got {value!r}.")
    if not torch.isfinite(std).all() or (std < 0).any():
        raise ValueError(f"{name} must be finite and >= 0, got {value!r}.")
    return std


def format_values(values: torch.Tensor) -> str:
    """Formats a scalar or 1-d tensor for a ``repr``, with float32 noise rounded away."""
    if values.ndim == 0:
        return f"{values.item():g}"
    return "[" + ", ".join(f"{value:g}" for value in values.tolist()) + "]"


def check_dmc_task(domain: str, task: str) -> None:
    """Raises ``ValueError`` listing the valid tasks when ``domain/task`` is not a dm_control task."""
    from dm_control import suite

    if (domain, task) not in suite.ALL_TASKS:
        valid = [f"{name[0]}/{name[1]}" for name in suite.ALL_TASKS]
        raise ValueError(f"Unknown dm_control task {domain}/{task}; valid tasks: {valid}.")
