"""Loss modules of MTC and of the paper's baselines."""

from torchrl_mtc.objectives.curl import CURLLoss
from torchrl_mtc.objectives.lz_sac import LZSACLoss
from torchrl_mtc.objectives.mtc import MTCLoss
from torchrl_mtc.objectives.presets import (
    PRESETS,
    Preset,
    loss_parameter_groups,
    make_loss,
    preset,
    preset_arguments,
    preset_networks,
    preset_value,
)
from torchrl_mtc.objectives.rpc import RPCLoss
from torchrl_mtc.objectives.sac_ae import (
    AuxiliaryPixelSACLoss,
    SACAEDecoder,
    SACAELoss,
    TrunkSoftUpdate,
    preprocess_pixels,
)
from torchrl_mtc.objectives.sequence_priors import (
    ActionSequenceTransformer,
    SequencePriorSACLoss,
    lz4_compression_bonus,
)
from torchrl_mtc.objectives.spac import SPACLoss
from torchrl_mtc.objectives.total_correlation import (
    TotalCorrelation,
    TotalCorrelationBound,
    TotalCorrelationDual,
    gaussian_log_prob,
    regularized_loss,
    scale_gradient,
)

__all__ = [
    "PRESETS",
    "ActionSequenceTransformer",
    "AuxiliaryPixelSACLoss",
    "CURLLoss",
    "LZSACLoss",
    "MTCLoss",
    "Preset",
    "RPCLoss",
    "SACAEDecoder",
    "SACAELoss",
    "SPACLoss",
    "SequencePriorSACLoss",
    "TotalCorrelation",
    "TotalCorrelationBound",
    "TotalCorrelationDual",
    "TrunkSoftUpdate",
    "gaussian_log_prob",
    "loss_parameter_groups",
    "lz4_compression_bonus",
    "make_loss",
    "preset",
    "preset_arguments",
    "preset_networks",
    "preprocess_pixels",
    "preset_value",
    "regularized_loss",
    "scale_gradient",
]
