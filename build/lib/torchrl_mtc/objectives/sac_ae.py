r"""SAC-AE (Yarats et al., 2019) as a TorchRL loss, and the pixel SAC base it shares with CURL.

"Improving Sample Efficiency in Model-Free Reinforcement Learning from Images" trains SAC on the
features of a convolutional encoder (:class:`~torchrl_mtc.modules.pixels.SACAEConvTrunk`) that
the critic's TD loss and a deterministic autoencoder train together; the actor reads the
features detached. CURL (Laskin et al., 2020; :mod:`torchrl_mtc.objectives.curl`) keeps that
SAC and replaces the autoencoder by a contrastive loss. Both keep a target copy of the encoder,
an exponential moving average used by the target critic (and by CURL's keys).

This module holds :class:`AuxiliaryPixelSACLoss`, TorchRL's :class:`~torchrl.objectives.SACLoss`
with that target encoder and one auxiliary loss on the encoder, :class:`TrunkSoftUpdate`, which
moves both target networks, and SAC-AE's pieces: :class:`SACAEDecoder`,
:func:`preprocess_pixels` and :class:`SACAELoss`. What was checked against the authors' code
(``denisyarats/pytorch_sac_ae``) is in ``docs/pixel_baselines.md``.
"""

from __future__ import annotations

import abc
from dataclasses import dataclass
from typing import Any

import torch
from tensordict import TensorDict, TensorDictBase, TensorDictParams
from tensordict.nn import TensorDictModule, dispatch
from tensordict.utils import NestedKey
from torch import Tensor, nn
from torchrl.modules import ProbabilisticActor
from torchrl.objectives import SACLoss, SoftUpdate

from torchrl_mtc._validation import check_positive_ints
from torchrl_mtc.modules.pixels import SACAEConvTrunk, conv_output_size
from torchrl_mtc.objectives._common import AbstractLossMeta


class AuxiliaryPixelSACLoss(SACLoss, metaclass=AbstractLossMeta):
    r"""TorchRL's SAC on a shared pixel trunk with a target trunk and an auxiliary trunk loss.

    The networks are plain SAC's on pixels (``NetworkSpec(..., architecture="sac")``): a
    convolutional trunk :math:`\phi` (``networks.trunk``), the critic
    :math:`Q_i(\phi(s), a)`, which holds the trunk unregistered, and the actor
    :math:`\pi(a \mid \mathrm{sg}\,\phi(s))`, which reads it through a ``DetachedTrunk``
    (SAC-AE's ``detach_encoder`` in the actor update). Besides the target critic heads
    :math:`\bar Q_i` of ``SACLoss`` the loss keeps a target trunk :math:`\bar\phi`
    (``target_trunk``, buffers), as SAC-AE's and CURL's target critics own a target encoder.
    With :math:`a' \sim \pi(\cdot \mid s')`, :math:`\tilde a \sim \pi(\cdot \mid s)` and
    :math:`\mathcal A` the subclass's auxiliary loss:

    .. math::

        y &= r + \gamma (1 - d) \left[\min_i \bar Q_i(\bar\phi(s'), a')
             - \alpha \log\pi(a' \mid s')\right] \\
        \mathcal L_Q &= \textstyle\sum_i \ell(Q_i(\phi(s), a), y) \\
        \mathcal L_\pi &= \alpha \log\pi(\tilde a \mid s)
             - \min_i Q_i(\mathrm{sg}\,\phi(s), \tilde a) \\
        \mathcal L_\alpha &= -\log\alpha \left(\mathrm{sg}(\log\pi(\tilde a \mid s))
             + \bar{\mathcal H}\right)

    :math:`\mathcal L_Q`, :math:`\mathcal L_\pi` and :math:`\mathcal L_\alpha` are ``SACLoss``'s
    own ``loss_qvalue``, ``loss_actor`` and ``loss_alpha``; the subclass adds
    :math:`\mathcal A` under :attr:`auxiliary_loss_key`. The trunk's gradient is the sum of
    :math:`\mathcal L_Q`'s and :math:`\mathcal A`'s. The actor draws :math:`a'` with the online
    trunk; only the target critic reads :math:`\bar\phi`.

    Target networks: ``SoftUpdate(loss, tau=0.01)`` moves the critic heads (TorchRL's
    ``target_qvalue_network_params``); :meth:`update_target_trunk` moves the trunk,
    :math:`\bar\phi \leftarrow (1 - \tau_\phi)\bar\phi + \tau_\phi \phi` with
    :math:`\tau_\phi` = ``trunk_tau`` (0.05, SAC-AE's and CURL's ``encoder_tau``).
    :class:`TrunkSoftUpdate` does both in one ``step()``, the drop-in replacement for
    ``SoftUpdate`` in a training loop (SAC-AE and CURL update both every second step).

    Batches are flat ``[B]`` transitions or ``[B, 1]`` slices (a slice replay with
    ``history_length=1``), whose time dim is squeezed; the output of ``reduction="none"`` is
    ``[B]``. ``td_error`` is written back into the input in its own shape.

    Args:
        actor_network: the tanh-Gaussian actor on the pixels (reading the trunk detached).
        qvalue_network: Q(s, a) on the pixels, reading ``trunk`` (``make_pixel_critic``).
        trunk: the shared trunk, with a ``feature_dim`` attribute (``networks.trunk``).

    Keyword Args:
        trunk_tau (float): the target trunk's update rate, in (0, 1]. Default 0.05.
        loss_function (str): the critic's loss; SAC-AE and CURL use the MSE. Default ``"l2"``.
        alpha_init (float): the initial temperature; SAC-AE's and CURL's ``init_temperature``.
            Default 0.1.
        **kwargs: the other keyword arguments of :class:`~torchrl.objectives.SACLoss`
            (``num_qvalue_nets``, ``target_entropy``, ``action_spec``, ``fixed_alpha``,
            ``reduction``, ...).

    Raises:
        ValueError: if the critic does not read ``trunk`` or ``trunk_tau`` is out of range.
    """

    @dataclass
    class _AcceptedKeys(SACLoss._AcceptedKeys):
        """The tensordict keys of ``SACLoss``, and the images the auxiliary loss reads.

        Attributes:
            pixels (NestedKey): the stacked frames the trunk reads. Defaults to the actor's only
                in_key, else ``"pixels"``.
        """

        pixels: NestedKey = "pixels"

    default_keys = _AcceptedKeys
    tensor_keys: _AcceptedKeys
    target_trunk: TensorDictParams
    #: The output key of the auxiliary loss; its optimizer group holds the trunk.
    auxiliary_loss_key: str

    def __init__(
        self,
        actor_network: ProbabilisticActor,
        qvalue_network: TensorDictModule,
        trunk: nn.Module,
        *,
        trunk_tau: float = 0.05,
        loss_function: str = "l2",
        alpha_init: float = 0.1,
        **kwargs: Any,
    ) -> None:
        if not 0.0 < trunk_tau <= 1.0:
            raise ValueError(f"trunk_tau must lie in (0, 1], got {trunk_tau!r}.")
        if not any(vars(module).get("trunk") is trunk for module in qvalue_network.modules()):
            raise ValueError(
                "qvalue_network does not read `trunk`: pass the trunk its critic holds "
                "(networks.trunk, with a critic from make_pixel_critic)."
            )
        super().__init__(
            actor_network,
            qvalue_network,
            loss_function=loss_function,
            alpha_init=alpha_init,
            **kwargs,
        )
        # Unregistered, like the networks of every LossModule: its parameters are those the
        # actor registers (they are in ``actor_network_params``).
        self.__dict__["trunk"] = trunk
        self.trunk_tau = float(trunk_tau)
        self.target_trunk = TensorDictParams(
            TensorDict.from_module(trunk).data.clone(), no_convert=True
        )
        if len(actor_network.in_keys) == 1:
            self.set_keys(pixels=actor_network.in_keys[0])
        self.out_keys = [*self.out_keys, self.auxiliary_loss_key]

    # ------------------------------------------------------------ parameters
    def parameter_groups(self) -> dict[str, list[nn.Parameter]]:
        """The parameters each loss key's optimizer steps: a partition of the loss's parameters.

        The trunk, trained by ``loss_qvalue`` and the auxiliary loss together (one backward of
        their sum), is in the auxiliary key's group only, so that one Adam per key,
        ``{key: torch.optim.Adam(params, lr=1e-3) for key, params in
        loss.parameter_groups().items() if params}``, steps it once.
        """
        trunk = list(self.trunk.parameters())
        trunk_ids = {id(p) for p in trunk}
        actor = self.actor_network_params.values(True, True)
        return {
            "loss_qvalue": list(self.qvalue_network_params.values(True, True)),
            "loss_actor": [p for p in actor if id(p) not in trunk_ids],
            "loss_alpha": [] if self.fixed_alpha else [self.log_alpha],
            self.auxiliary_loss_key: [*trunk, *self._auxiliary_parameters()],
        }

    @abc.abstractmethod
    def _auxiliary_parameters(self) -> list[nn.Parameter]:
        """The auxiliary loss's own parameters, besides the trunk's."""

    @torch.no_grad()
    def update_target_trunk(self) -> None:
        r""":math:`\bar\phi \leftarrow (1 - \tau_\phi)\bar\phi + \tau_\phi \phi`, in place."""
        self.target_trunk.data.lerp_(TensorDict.from_module(self.trunk).data, self.trunk_tau)

    # ------------------------------------------------------------ the loss
    @dispatch
    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        """``SACLoss``'s output on ``[B]`` or ``[B, 1]`` transitions, plus the auxiliary loss."""
        batch = self._flat_batch(tensordict)
        out = super().forward(batch)
        if batch is not tensordict:
            priority = self.tensor_keys.priority
            tensordict.set(priority, batch.get(priority).unsqueeze(1))
        out.set(self.auxiliary_loss_key, self._auxiliary_loss(batch))
        return out

    @abc.abstractmethod
    def _auxiliary_loss(self, batch: TensorDictBase) -> Tensor:
        """The auxiliary loss of ``[B]`` transitions, reduced as ``reduction`` says."""

    def _compute_target_v2(self, tensordict: TensorDictBase) -> Tensor:
        # SACLoss draws a' with ``actor_network_params`` swapped into the actor, which holds the
        # trunk: the actor reads the online trunk, then the target critic reads the target one.
        with self.target_trunk.to_module(self.trunk):
            return super()._compute_target_v2(tensordict)

    def _flat_batch(self, tensordict: TensorDictBase) -> TensorDictBase:
        if tensordict.batch_dims == 2 and tensordict.batch_size[1] == 1:
            return tensordict.squeeze(1)
        if tensordict.batch_dims != 1:
            raise ValueError(
                f"{type(self).__name__} takes [B] transitions or [B, 1] slices (history_length="
                f"1); got batch_size={list(tensordict.batch_size)}."
            )
        return tensordict


class TrunkSoftUpdate(SoftUpdate):
    """``SoftUpdate`` of the target critic heads, then of the loss's target trunk.

    ``step()`` moves TorchRL's target parameters at ``tau`` (SAC-AE's and CURL's
    ``critic_tau``, 0.01), then calls the loss's
    :meth:`AuxiliaryPixelSACLoss.update_target_trunk` (at its ``trunk_tau``, 0.05). Use it where a
    training loop builds ``SoftUpdate(loss, tau=...)``.

    Args:
        loss_module: the loss.

    Keyword Args:
        tau (float): the update rate of the critic heads.
    """

    def __init__(self, loss_module: AuxiliaryPixelSACLoss, *, tau: float) -> None:
        if not isinstance(loss_module, AuxiliaryPixelSACLoss):
            raise TypeError(
                "TrunkSoftUpdate moves the target trunk of an AuxiliaryPixelSACLoss (CURLLoss, "
                f"SACAELoss); got {type(loss_module).__name__}. Use SoftUpdate."
            )
        super().__init__(loss_module, tau=tau)

    def step(self) -> None:
        super().step()
        self.loss_module.update_target_trunk()


# ----------------------------------------------------------------------------------- SAC-AE
class SACAEDecoder(nn.Module):
    """SAC-AE's deconvolutional decoder (``PixelDecoder``), the mirror of ``SACAEConvTrunk``.

    With the defaults (50 features, 4 layers, 32 filters, 9 x 84 x 84 images):

    ==================================================  ==================
    layer                                               output
    ==================================================  ==================
    Linear(50, 32 * 35 * 35), ReLU                      ``[*, 39200]``
    view                                                ``[*, 32, 35, 35]``
    ConvTranspose2d(32, 32, 3, stride=1), ReLU          ``[*, 32, 37, 37]``
    ConvTranspose2d(32, 32, 3, stride=1), ReLU          ``[*, 32, 39, 39]``
    ConvTranspose2d(32, 32, 3, stride=1), ReLU          ``[*, 32, 41, 41]``
    ConvTranspose2d(32, 9, 3, stride=2,
    output_padding=1)                                   ``[*, 9, 84, 84]``
    ==================================================  ==================

    No output activation: the output is compared with :func:`preprocess_pixels`'s images in
    [-0.5, 0.5). The last layer's ``output_padding`` is 1 for even image sizes (SAC-AE's, for
    84 and 64) and 0 for odd ones, so that the output has the trunk's input size. Any leading
    batch dims.

    Args:
        out_channels: channels of the images (the trunk's ``in_channels``).
        feature_dim: size of the features decoded (the trunk's ``feature_dim``).
        num_layers: number of transposed conv layers (the trunk's conv layers).
        num_filters: channels of every hidden layer.
        image_size: height and width of the images.

    Examples:
        >>> import torch
        >>> from torchrl_mtc.modules.pixels import SACAEConvTrunk
        >>> trunk = SACAEConvTrunk(num_filters=8)
        >>> decoder = SACAEDecoder.mirror(trunk)
        >>> decoder(trunk(torch.zeros(4, 2, 9, 84, 84))).shape
        torch.Size([4, 2, 9, 84, 84])
    """

    def __init__(
        self,
        out_channels: int = 9,
        feature_dim: int = 50,
        num_layers: int = 4,
        num_filters: int = 32,
        image_size: int = 84,
    ) -> None:
        super().__init__()
        check_positive_ints(out_channels=out_channels, feature_dim=feature_dim, num_layers=num_layers,
                            num_filters=num_filters, image_size=image_size)
        self.feature_dim = feature_dim
        self.num_filters = num_filters
        self.side = conv_output_size(image_size, num_layers)
        self.fc = nn.Linear(feature_dim, num_filters * self.side * self.side)
        layers: list[nn.Module] = []
        for _ in range(num_layers - 1):
            layers += [nn.ConvTranspose2d(num_filters, num_filters, 3, stride=1), nn.ReLU()]
        layers.append(
            nn.ConvTranspose2d(
                num_filters, out_channels, 3, stride=2, output_padding=(image_size - 1) % 2
            )
        )
        self.deconvs = nn.Sequential(*layers)

    @classmethod
    def mirror(cls, trunk: SACAEConvTrunk) -> SACAEDecoder:
        """The decoder of ``trunk``'s sizes (channels, features, layers, filters, image size)."""
        if not isinstance(trunk, SACAEConvTrunk):
            raise TypeError(
                f"mirror reads the sizes of a SACAEConvTrunk, got {type(trunk).__name__}; "
                "build the decoder with explicit sizes."
            )
        convs = [layer for layer in trunk.convs if isinstance(layer, nn.Conv2d)]
        return cls(
            trunk.in_channels,
            trunk.feature_dim,
            len(convs),
            convs[0].out_channels,
            trunk.image_size,
        )

    def forward(self, features: Tensor) -> Tensor:
        batch_shape = features.shape[:-1]
        hidden = torch.relu(self.fc(features.reshape(-1, self.feature_dim)))
        images = self.deconvs(hidden.view(-1, self.num_filters, self.side, self.side))
        return images.reshape(*batch_shape, *images.shape[-3:])


def preprocess_pixels(
    pixels: Tensor, bits: int = 5, *, generator: torch.Generator | None = None
) -> Tensor:
    r"""SAC-AE's reconstruction target (``utils.preprocess_obs``): quantised, dequantised images.

    For pixels :math:`x` on the 0..255 scale and :math:`b` bits (Glow's preprocessing,
    Kingma and Dhariwal, 2018):

    .. math::

        \tilde x = \frac{\lfloor x / 2^{8 - b} \rfloor + u}{2^b} - \frac12,
        \qquad u \sim \mathcal U[0, 1) \text{ per entry}

    (no floor when :math:`b = 8`), float32 in [-0.5, 0.5).

    Args:
        pixels: images of any shape, uint8 or float on the 0..255 scale.
        bits: the bits kept, 1 to 8. Default 5 (SAC-AE's).

    Keyword Args:
        generator (torch.Generator, optional): the source of :math:`u`.

    Examples:
        >>> import torch
        >>> target = preprocess_pixels(torch.tensor([0, 7, 8, 255], dtype=torch.uint8))
        >>> bool(((target + 0.5) * 32).floor().eq(torch.tensor([0.0, 0.0, 1.0, 31.0])).all())
        True
    """
    if not isinstance(bits, int) or not 1 <= bits <= 8:
        raise ValueError(f"bits must be an integer in [1, 8], got {bits!r}.")
    bins = 2**bits
    images = pixels.float()
    if bits < 8:
        images = torch.floor(images / 2 ** (8 - bits))
    noise = torch.rand(images.shape, generator=generator, device=images.device)
    return (images + noise) / bins - 0.5


class SACAELoss(AuxiliaryPixelSACLoss):
    r"""SAC-AE: SAC whose trunk a deterministic autoencoder trains alongside the critic.

    The decoder :math:`g_\psi` (:class:`SACAEDecoder`, by default the mirror of the trunk)
    reconstructs the observation from the online trunk's features :math:`h = \phi(s)`; with
    :math:`\tilde x` = :func:`preprocess_pixels` (s) (5 bits) and the notation of
    :class:`AuxiliaryPixelSACLoss`:

    .. math::

        \mathcal L_{rec} = \frac{1}{CHW} \lVert g_\psi(h) - \tilde x \rVert^2
             + \lambda_z \tfrac12 \lVert h \rVert^2
             + \lambda_\psi \tfrac12 \lVert \psi \rVert^2

    averaged over the batch, :math:`\lambda_z` = ``latent_penalty`` (1e-6) and
    :math:`\lambda_\psi` = ``decoder_weight_decay`` (1e-7). ``loss_reconstruction`` trains the
    trunk and the decoder (:meth:`parameter_groups`). The last term is SAC-AE's
    ``weight_decay`` of the decoder's Adam written into the loss: its gradient
    :math:`\lambda_\psi \psi` is what Adam's (coupled) weight decay adds, so any optimizer
    of the decoder group applies it; it enters once for ``reduction="mean"`` or ``"sum"``, and
    into every row for ``"none"`` (the rows' mean is the ``"mean"`` loss). The autoencoder
    reconstructs the current observation :math:`s` as the batch holds it (randomly shifted when
    the replay shifts it).

    Output keys: those of ``SACLoss`` and ``loss_reconstruction``.

    Args:
        actor_network, qvalue_network, trunk: as in :class:`AuxiliaryPixelSACLoss`.
        decoder: the decoder from the trunk's features to its input's shape. Default:
            ``SACAEDecoder.mirror(trunk)``.

    Keyword Args:
        latent_penalty (float): :math:`\lambda_z`, >= 0. Default 1e-6.
        decoder_weight_decay (float): :math:`\lambda_\psi`, >= 0. Default 1e-7.
        bits (int): the bits of the reconstruction target. Default 5.
        generator (torch.Generator, optional): the source of the target's dequantisation noise.
        **kwargs: the keyword arguments of :class:`AuxiliaryPixelSACLoss` (``trunk_tau``,
            ``alpha_init``, ...) and :class:`~torchrl.objectives.SACLoss`.

    Examples:
        >>> import torch
        >>> from tensordict import TensorDict
        >>> from torchrl.data import Bounded
        >>> from torchrl_mtc.modules import NetworkSpec
        >>> spec = NetworkSpec("pixels", (9, 84, 84), actor_hidden=(32,), critic_hidden=(32,),
        ...                    architecture="sac", dynamics_predictor=False,
        ...                    action_predictor=False, pixel_trunk={"num_filters": 8})
        >>> nets = spec.build(Bounded(-1.0, 1.0, shape=(2,)))
        >>> loss = SACAELoss(nets.actor, nets.qvalue, nets.trunk)
        >>> loss.make_value_estimator(gamma=0.99)
        >>> optimizers = {key: torch.optim.Adam(params, lr=1e-3)
        ...               for key, params in loss.parameter_groups().items() if params}
        >>> target_update = TrunkSoftUpdate(loss, tau=0.01)
        >>> B = 4
        >>> batch = TensorDict({
        ...     "pixels": torch.randint(0, 256, (B, 9, 84, 84), dtype=torch.uint8),
        ...     "action": torch.rand(B, 2) * 2 - 1,
        ...     "next": {"pixels": torch.randint(0, 256, (B, 9, 84, 84), dtype=torch.uint8),
        ...              "reward": torch.randn(B, 1),
        ...              "done": torch.zeros(B, 1, dtype=torch.bool),
        ...              "terminated": torch.zeros(B, 1, dtype=torch.bool)},
        ... }, [B])
        >>> out = loss(batch)
        >>> sum(out[key] for key in loss.out_keys if key.startswith("loss_")).backward()
        >>> for optimizer in optimizers.values():
        ...     optimizer.step()
        >>> target_update.step()
        >>> sorted(key for key in out.keys() if key.startswith("loss_"))
        ['loss_actor', 'loss_alpha', 'loss_qvalue', 'loss_reconstruction']
    """

    auxiliary_loss_key = "loss_reconstruction"

    def __init__(
        self,
        actor_network: ProbabilisticActor,
        qvalue_network: TensorDictModule,
        trunk: nn.Module,
        decoder: nn.Module | None = None,
        *,
        latent_penalty: float = 1e-6,
        decoder_weight_decay: float = 1e-7,
        bits: int = 5,
        generator: torch.Generator | None = None,
        **kwargs: Any,
    ) -> None:
        for name, value in [
            ("latent_penalty", latent_penalty),
            ("decoder_weight_decay", decoder_weight_decay),
        ]:
            if not value >= 0:
                raise ValueError(f"{name} must be >= 0, got {value!r}.")
        if not isinstance(bits, int) or not 1 <= bits <= 8:
            raise ValueError(f"bits must be an integer in [1, 8], got {bits!r}.")
        super().__init__(actor_network, qvalue_network, trunk, **kwargs)
        if decoder is None:
            device = next(trunk.parameters()).device
            decoder = SACAEDecoder.mirror(trunk).to(device)
        self.decoder = decoder
        self.latent_penalty = float(latent_penalty)
        self.decoder_weight_decay = float(decoder_weight_decay)
        self.bits = bits
        self.generator = generator

    def _auxiliary_parameters(self) -> list[nn.Parameter]:
        return list(self.decoder.parameters())

    def decoder_weight_penalty(self) -> Tensor:
        r""":math:`\lambda_\psi \frac12 \lVert \psi \rVert^2` over every decoder parameter."""
        squares = sum(p.pow(2).sum() for p in self.decoder.parameters())
        return 0.5 * self.decoder_weight_decay * squares

    def _auxiliary_loss(self, batch: TensorDictBase) -> Tensor:
        pixels = batch.get(self.tensor_keys.pixels)
        features = self.trunk(pixels)
        target = preprocess_pixels(pixels, self.bits, generator=self.generator)
        error = (self.decoder(features) - target).pow(2).flatten(-3).mean(-1)
        latent = 0.5 * features.pow(2).sum(-1)
        loss = self._reduce_loss(error + self.latent_penalty * latent, batch)
        return loss + self.decoder_weight_penalty()
