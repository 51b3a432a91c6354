"""Small building blocks shared by the MTC networks."""

from __future__ import annotations

from collections.abc import Sequence

import torch
from torch import nn
from torchrl.modules import MLP

LOG_STD_MIN = -10.0
LOG_STD_MAX = 2.0


def mlp(in_features: int, out_features: int, hidden: Sequence[int]) -> MLP:
    """TorchRL's ReLU :class:`~torchrl.modules.MLP` ``in -> hidden[0] -> ... -> out`` (no output
    activation; its layers are named ``0``, ``1``, ... as in an ``nn.Sequential``)."""
    return MLP(in_features=in_features, out_features=out_features, num_cells=list(hidden), activation_class=nn.ReLU)


def bounded_log_std(raw: torch.Tensor, low: float = LOG_STD_MIN, high: float = LOG_STD_MAX) -> torch.Tensor:
    """Maps an unbounded output to a log-std in ``[low, high]`` with a smooth tanh squashing.

    This is the SAC-AE parameterisation the paper's SAC base uses for the actor. A hard floor
    matters for every Gaussian in MTC: the bound is a difference of log-densities, and a
    collapsing scale makes it explode.
    """
    return low + 0.5 * (high - low) * (torch.tanh(raw) + 1.0)


def clamped_log_std(raw: torch.Tensor, low: float = LOG_STD_MIN, high: float = LOG_STD_MAX) -> torch.Tensor:
    """Clamps a log-std into ``[low, high]``: an explicit floor, identity inside the bounds.

    Used by the encoder and the predictors, whose log-densities enter the bound: their
    initial std stays near 1 (a squashing map centred on the middle of [-10, 2] would start
    them near exp(-4) and make the first bounds explode).
    """
    return raw.clamp(low, high)


def check_log_std_bounds(low: float, high: float) -> None:
    if not low < high:
        raise ValueError(f"log-std bounds must satisfy low < high, got low={low}, high={high}.")

