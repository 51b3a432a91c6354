"""Checks that two losses, or two update steps, compute the same thing from the same seeds."""

from __future__ import annotations

from collections.abc import Callable, Iterable

import torch
from torch import nn

from tests._factories import slice_batch


def assert_same_losses(
    reference: Callable,
    candidate: Callable,
    seeds: Iterable[int],
    rtol: float,
    atol: float,
    device: str | None = None,
) -> None:
    """For each seed, from that torch seed and on ``slice_batch(seed=seed)`` (moved to
    ``device`` if given), ``candidate`` returns every loss of ``reference.loss_keys`` that
    ``reference`` does."""
    for seed in seeds:
        batch = slice_batch(seed=seed)
        if device is not None:
            batch = batch.to(device)
        torch.manual_seed(seed)
        expected = reference(batch.clone())
        torch.manual_seed(seed)
        out = candidate(batch.clone())
        for key in reference.loss_keys:
            torch.testing.assert_close(out[key], expected[key], rtol=rtol, atol=atol, msg=key)


def assert_same_parameters(reference: nn.Module, candidate: nn.Module, atol: float) -> None:
    """The two modules' parameters match, one by one, within ``atol``."""
    for (name, a), b in zip(reference.named_parameters(), candidate.parameters(), strict=True):
        torch.testing.assert_close(a, b, rtol=0, atol=atol, msg=name)
