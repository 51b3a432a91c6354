"""Networks for image observations: the SAC-AE convolutional trunk and its sharing rule.

The trunk is shared by the critic and the actor as in SAC-AE and CURL: the critic's TD loss
trains it, the actor side (MTC's encoder) reads its output detached. Two details make that rule
hold inside :class:`~torchrl_mtc.objectives.MTCLoss` (and TorchRL's ``SACLoss``):

* The critic holds the trunk *unregistered*. A loss twins its critic with
  ``LossModule.convert_to_functional(..., expand_dim=2)``, which gives every registered critic
  parameter an independent, re-sampled copy per Q-network; a registered trunk would become two
  private trunks that the encoder never sees. Unregistered, one live trunk feeds both Q heads
  and the target heads (as in DrQ-v2, whose target critic has no encoder of its own).
* The trunk's gradient passes only while the critic's own parameters are differentiated. The
  actor's term :math:`\\min_i Q_i(s_{t+1}, a')` calls the critic with detached parameters; the
  trunk is then frozen too (SAC-AE's ``detach_encoder=True`` in the actor update).

The trunk is registered in the encoder (through :class:`DetachedTrunk`), so moving or saving the
encoder moves or saves it; the encoder names it as its ``shared_trunk``, and the losses'
``parameter_groups`` hand its parameters to the critic's optimizer.
"""

from __future__ import annotations

from collections.abc import Sequence

import torch
from tensordict.utils import NestedKey
from torch import nn
from torchrl.modules import ValueOperator

from torchrl_mtc._validation import check_positive_int, check_positive_ints
from torchrl_mtc.modules._layers import mlp


def conv_output_size(image_size: int, num_layers: int) -> int:
    """Side of the trunk's last feature map: one 3x3 stride-2 conv, then 3x3 stride-1 convs."""
    side = (image_size - 3) // 2 + 1 - 2 * (num_layers - 1)
    if side < 1:
        raise ValueError(
            f"{num_layers} conv layers leave no output on {image_size}x{image_size} images."
        )
    return side


class SACAEConvTrunk(nn.Module):
    """The convolutional encoder of SAC-AE (Yarats et al., 2019), used by CURL, RPC and MTC.

    Pixels (uint8 or float, on the 0..255 scale) are divided by 255, then, with the defaults
    (9 = 3 stacked RGB frames, 84x84):

    ======================================  ==================
    layer                                   output
    ======================================  ==================
    x / 255                                 ``[*, 9, 84, 84]``
    Conv2d(9, 32, 3, stride=2), ReLU        ``[*, 32, 41, 41]``
    Conv2d(32, 32, 3, stride=1), ReLU       ``[*, 32, 39, 39]``
    Conv2d(32, 32, 3, stride=1), ReLU       ``[*, 32, 37, 37]``
    Conv2d(32, 32, 3, stride=1), ReLU       ``[*, 32, 35, 35]``
    Flatten                                 ``[*, 39200]``
    Linear(39200, 50)                       ``[*, 50]``
    LayerNorm(50), Tanh                     ``[*, 50]``
    ======================================  ==================

    No padding; any number of leading batch dims.

    Args:
        in_channels: channels of the input (3 per stacked RGB frame).
        feature_dim: size of the output features.
        num_layers: number of conv layers (the first has stride 2).
        num_filters: channels of every conv layer.
        image_size: height and width of the input images.

    Examples:
        >>> import torch
        >>> trunk = SACAEConvTrunk()
        >>> trunk(torch.zeros(4, 2, 9, 84, 84, dtype=torch.uint8)).shape
        torch.Size([4, 2, 50])
    """

    def __init__(
        self,
        in_channels: int = 9,
        feature_dim: int = 50,
        num_layers: int = 4,
        num_filters: int = 32,
        image_size: int = 84,
    ) -> None:
        super().__init__()
        check_positive_ints(in_channels=in_channels, feature_dim=feature_dim, num_layers=num_layers,
                            num_filters=num_filters, image_size=image_size)
        self.in_channels = in_channels
        self.feature_dim = feature_dim
        self.image_size = image_size
        side = conv_output_size(image_size, num_layers)
        layers: list[nn.Module] = [nn.Conv2d(in_channels, num_filters, 3, stride=2), nn.ReLU()]
        for _ in range(num_layers - 1):
            layers += [nn.Conv2d(num_filters, num_filters, 3, stride=1), nn.ReLU()]
        self.convs = nn.Sequential(*layers, nn.Flatten())
        self.head = nn.Sequential(
            nn.Linear(num_filters * side * side, feature_dim), nn.LayerNorm(feature_dim), nn.Tanh()
        )

    def forward(self, pixels: torch.Tensor) -> torch.Tensor:
        expected = (self.in_channels, self.image_size, self.image_size)
        if tuple(pixels.shape[-3:]) != expected:
            raise ValueError(
                f"expected pixels of shape [*, {', '.join(map(str, expected))}], got {tuple(pixels.shape)}."
            )
        batch_shape = pixels.shape[:-3]
        images = pixels.reshape(-1, *expected).float().div(255.0)
        return self.head(self.convs(images)).reshape(*batch_shape, self.feature_dim)


class _CriticGradientGate(torch.autograd.Function):
    """Identity on ``features`` whose backward passes the gradient only if ``reference`` needs one.

    ``reference`` is a parameter of the critic's head. Called with detached critic parameters,
    the gate blocks the gradient into the trunk. ``needs_input_grad`` is read by autograd on the
    real tensors, so the test also holds under ``vmap`` over twinned critics, where the
    parameters seen by the module are batched wrappers without a ``requires_grad`` flag.
    """

    generate_vmap_rule = True

    @staticmethod
    def forward(features: torch.Tensor, reference: torch.Tensor) -> torch.Tensor:
        return features.clone()

    @staticmethod
    def setup_context(ctx, inputs, output) -> None:
        pass

    @staticmethod
    def backward(ctx, grad: torch.Tensor) -> tuple[torch.Tensor | None, None]:
        return (grad if ctx.needs_input_grad[1] else None), None


class _PixelQNetwork(nn.Module):
    """Q(s, a) = MLP(cat(trunk(pixels), a)) with an unregistered, shared trunk."""

    def __init__(self, trunk: nn.Module, action_dim: int, hidden: Sequence[int]) -> None:
        super().__init__()
        # Kept out of the registered submodules on purpose: see the module docstring.
        self.__dict__["trunk"] = trunk
        self.net = mlp(trunk.feature_dim + action_dim, 1, hidden)

    def forward(self, pixels: torch.Tensor, action: torch.Tensor) -> torch.Tensor:
        features = _CriticGradientGate.apply(self.trunk(pixels), self.net[0].weight)
        return self.net(torch.cat([features, action], dim=-1))


def make_pixel_critic(
    trunk: nn.Module,
    action_dim: int,
    hidden: Sequence[int] = (1024, 1024),
    *,
    observation_key: NestedKey,
    action_key: NestedKey = "action",
) -> ValueOperator:
    """Q(s, a) on pixels: ``trunk -> cat(action) -> MLP``, writing ``state_action_value``.

    ``trunk`` (any module with a ``feature_dim`` attribute, e.g. :class:`SACAEConvTrunk`) is
    shared, not owned: it is not among the critic's parameters, so a loss's twin critics and
    target critics all read the one live trunk, and its gradient flows only when the critic's
    parameters are differentiated. Register and optimise it elsewhere (:class:`DetachedTrunk`
    in the encoder, whose ``shared_trunk`` the losses give to the critic's optimizer group).

    Examples:
        >>> import torch
        >>> from tensordict import TensorDict
        >>> critic = make_pixel_critic(SACAEConvTrunk(), 2, (32, 32), observation_key="pixels")
        >>> td = TensorDict({"pixels": torch.zeros(5, 9, 84, 84, dtype=torch.uint8),
        ...                  "action": torch.zeros(5, 2)}, [5])
        >>> critic(td)["state_action_value"].shape
        torch.Size([5, 1])
        >>> len(list(critic.parameters()))  # the head only: 3 Linear layers
        6
    """
    check_positive_int("action_dim", action_dim)
    return ValueOperator(
        _PixelQNetwork(trunk, action_dim, hidden),
        in_keys=[observation_key, action_key],
        out_keys=["state_action_value"],
    )
