"""TensorDict modules of MTC: encoder, history predictors, actor and critic builders."""

from torchrl_mtc.modules.actor_critic import (
    BoundedNormalParams,
    MTCNetworks,
    make_actor,
    make_critic,
    make_mtc_networks,
    make_policy,
)
from torchrl_mtc.modules.encoder import GaussianEncoder
from torchrl_mtc.modules.predictors import (
    ActionPredictor,
    HistoryGaussianPredictor,
    LatentDynamicsPredictor,
)

__all__ = [
    "ActionPredictor",
    "BoundedNormalParams",
    "GaussianEncoder",
    "HistoryGaussianPredictor",
    "LatentDynamicsPredictor",
    "MTCNetworks",
    "make_actor",
    "make_critic",
    "make_mtc_networks",
    "make_policy",
]
