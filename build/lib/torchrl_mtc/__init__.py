"""torchrl-mtc: Maximum Total Correlation reinforcement learning (You et al., ICML 2025) for TorchRL."""

from torchrl_mtc._version import __version__ as __version__
from torchrl_mtc.data import as_slices, make_slice_replay_buffer, unread_policy_entries
from torchrl_mtc.modules import (
    ActionPredictor,
    GaussianEncoder,
    LatentDynamicsPredictor,
    MTCNetworks,
    make_mtc_networks,
)
from torchrl_mtc.objectives import MTCLoss, loss_parameter_groups, make_loss

__all__ = [
    "ActionPredictor",
    "GaussianEncoder",
    "LatentDynamicsPredictor",
    "MTCLoss",
    "MTCNetworks",
    "as_slices",
    "loss_parameter_groups",
    "make_loss",
    "make_mtc_networks",
    "make_slice_replay_buffer",
    "unread_policy_entries",
]
