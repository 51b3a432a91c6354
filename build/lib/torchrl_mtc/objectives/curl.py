r"""``CURLLoss``: CURL (Laskin, Srinivas and Abbeel, 2020), SAC with a contrastive trunk loss.

"CURL: Contrastive Unsupervised Representations for Reinforcement Learning" trains SAC-AE's SAC
on pixels (:class:`~torchrl_mtc.objectives.sac_ae.AuxiliaryPixelSACLoss`) and, in place of the
autoencoder, an InfoNCE loss between two random augmentations of each observation: queries
from the online encoder, keys from its moving average (the target critic's encoder), compared
through a learned bilinear form. What was checked against the authors' code
(``MishaLaskin/curl``) is in ``docs/pixel_baselines.md``.
"""

from __future__ import annotations

from typing import Any

import torch
import torch.nn.functional as F
from tensordict import TensorDictBase
from tensordict.nn import TensorDictModule
from torch import Tensor, nn
from torchrl.modules import ProbabilisticActor

from torchrl_mtc.data.augmentation import RandomShift
from torchrl_mtc.objectives.sac_ae import AuxiliaryPixelSACLoss


class CURLLoss(AuxiliaryPixelSACLoss):
    r"""CURL: SAC whose trunk a contrastive (InfoNCE) loss trains alongside the critic.

    Each call draws two independent augmentations of the batch's images, the anchors
    :math:`x^q_i` and the positives :math:`x^k_i` (``augmentation``, by default
    ``RandomShift(4)``, applied twice). With the online trunk :math:`\phi`, the target trunk
    :math:`\bar\phi` (the EMA of :class:`AuxiliaryPixelSACLoss`, CURL's momentum key encoder)
    and a learned :math:`W \in \mathbb R^{d \times d}` (``bilinear``, initialised uniform in
    [0, 1) as in CURL):

    .. math::

        q_i = \phi(x^q_i), \qquad k_j = \mathrm{sg}\,\bar\phi(x^k_j), \qquad
        \ell_{ij} = q_i^\top W k_j, \qquad
        \mathcal L_{curl} = \frac1B \sum_i \Big(\log \sum_j e^{\ell_{ij}} - \ell_{ii}\Big)

    the cross-entropy of the ``[B, B]`` logits with the diagonal as labels: the positive of an
    anchor is the other view of its own observation, the negatives the other observations of
    the batch. ``loss_curl`` trains the trunk and :math:`W` (:meth:`parameter_groups`); the keys
    carry no gradient, the key encoder moves only by :meth:`update_target_trunk` (or
    :class:`~torchrl_mtc.objectives.sac_ae.TrunkSoftUpdate`). The SAC losses read the batch's
    images unchanged.

    The two views are two further augmentations of the images the batch holds. With a replay
    that already shifts them (``RandomShiftTransform``), the SAC losses see one shift (as CURL's
    see one random crop) and the views differ from each other by the difference of two
    independent shifts, as CURL's two independent crops do.

    Output keys: those of ``SACLoss`` and ``loss_curl``.

    Args:
        actor_network, qvalue_network, trunk: as in :class:`AuxiliaryPixelSACLoss`.

    Keyword Args:
        augmentation (nn.Module, optional): maps ``[B, C, H, W]`` images to augmented images of
            the same shape, with fresh randomness per call. Default ``RandomShift(4)``.
        **kwargs: the keyword arguments of :class:`AuxiliaryPixelSACLoss` (``trunk_tau``,
            ``alpha_init``, ...) and :class:`~torchrl.objectives.SACLoss`.

    Examples:
        >>> import torch
        >>> from tensordict import TensorDict
        >>> from torchrl.data import Bounded
        >>> from torchrl_mtc.modules import NetworkSpec
        >>> from torchrl_mtc.objectives.sac_ae import TrunkSoftUpdate
        >>> spec = NetworkSpec("pixels", (9, 84, 84), actor_hidden=(32,), critic_hidden=(32,),
        ...                    architecture="sac", dynamics_predictor=False,
        ...                    action_predictor=False, pixel_trunk={"num_filters": 8})
        >>> nets = spec.build(Bounded(-1.0, 1.0, shape=(2,)))
        >>> loss = CURLLoss(nets.actor, nets.qvalue, nets.trunk)
        >>> loss.make_value_estimator(gamma=0.99)
        >>> optimizers = {key: torch.optim.Adam(params, lr=1e-3)
        ...               for key, params in loss.parameter_groups().items() if params}
        >>> target_update = TrunkSoftUpdate(loss, tau=0.01)
        >>> B = 4
        >>> batch = TensorDict({
        ...     "pixels": torch.randint(0, 256, (B, 1, 9, 84, 84), dtype=torch.uint8),
        ...     "action": torch.rand(B, 1, 2) * 2 - 1,
        ...     "next": {"pixels": torch.randint(0, 256, (B, 1, 9, 84, 84), dtype=torch.uint8),
        ...              "reward": torch.randn(B, 1, 1),
        ...              "done": torch.zeros(B, 1, 1, dtype=torch.bool),
        ...              "terminated": torch.zeros(B, 1, 1, dtype=torch.bool)},
        ... }, [B, 1])  # [B, 1] slices, as a replay with history_length=1 gives them
        >>> out = loss(batch)
        >>> sum(out[key] for key in loss.out_keys if key.startswith("loss_")).backward()
        >>> for optimizer in optimizers.values():
        ...     optimizer.step()
        >>> target_update.step()
        >>> sorted(key for key in out.keys() if key.startswith("loss_"))
        ['loss_actor', 'loss_alpha', 'loss_curl', 'loss_qvalue']
    """

    auxiliary_loss_key = "loss_curl"

    def __init__(
        self,
        actor_network: ProbabilisticActor,
        qvalue_network: TensorDictModule,
        trunk: nn.Module,
        *,
        augmentation: nn.Module | None = None,
        **kwargs: Any,
    ) -> None:
        super().__init__(actor_network, qvalue_network, trunk, **kwargs)
        self.augmentation = augmentation if augmentation is not None else RandomShift(4)
        device = next(trunk.parameters()).device
        self.bilinear = nn.Parameter(
            torch.rand(trunk.feature_dim, trunk.feature_dim, device=device)
        )

    def _auxiliary_parameters(self) -> list[nn.Parameter]:
        return [self.bilinear]

    def contrastive_logits(self, anchors: Tensor, positives: Tensor) -> Tensor:
        r"""``[B, B]`` logits :math:`\ell_{ij} = \phi(x^q_i)^\top W\, \mathrm{sg}\,\bar\phi(x^k_j)`.

        Args:
            anchors: ``[B, C, H, W]`` images for the queries (online trunk, with gradient).
            positives: ``[B, C, H, W]`` images for the keys (target trunk, no gradient).
        """
        queries = self.trunk(anchors)
        with torch.no_grad(), self.target_trunk.to_module(self.trunk):
            keys = self.trunk(positives)
        return queries @ self.bilinear @ keys.T

    def _auxiliary_loss(self, batch: TensorDictBase) -> Tensor:
        pixels = batch.get(self.tensor_keys.pixels)
        logits = self.contrastive_logits(self.augmentation(pixels), self.augmentation(pixels))
        labels = torch.arange(logits.shape[0], device=logits.device)
        return self._reduce_loss(F.cross_entropy(logits, labels, reduction="none"), batch)
