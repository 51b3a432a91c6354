"""TensorDict modules of MTC: encoder, history predictors, actor and critic builders, and the
history-based policies' observation stacking."""

from torchrl_mtc.modules.actor_critic import (
    BoundedNormalParams,
    MTCNetworks,
    make_actor,
    make_critic,
    make_policy,
    make_sac_actor,
)
from torchrl_mtc.modules.encoder import GaussianEncoder
from torchrl_mtc.modules.history import (
    HistoryEncoder,
    history_key,
    observation_history,
    with_observation_history,
)
from torchrl_mtc.modules.predictors import (
    ActionPredictor,
    HistoryGaussianPredictor,
    LatentDynamicsPredictor,
)
from torchrl_mtc.modules.spec import (
    NetworkSpec,
    PixelTrunkSizes,
    make_mtc_networks,
    make_pixel_mtc_networks,
)

__all__ = [
    "ActionPredictor",
    "BoundedNormalParams",
    "GaussianEncoder",
    "HistoryEncoder",
    "HistoryGaussianPredictor",
    "LatentDynamicsPredictor",
    "MTCNetworks",
    "NetworkSpec",
    "PixelTrunkSizes",
    "history_key",
    "make_actor",
    "make_critic",
    "make_mtc_networks",
    "make_pixel_mtc_networks",
    "make_policy",
    "make_sac_actor",
    "observation_history",
    "with_observation_history",
]
