"""The stochastic state encoder f_theta(z | s)."""

from __future__ import annotations

from collections.abc import Sequence

import torch
from tensordict import TensorDictBase
from tensordict.nn import TensorDictModuleBase
from tensordict.utils import NestedKey
from torch import nn
from torchrl.envs.utils import ExplorationType, exploration_type

from torchrl_mtc._validation import check_positive_int
from torchrl_mtc.modules._layers import (
    LOG_STD_MAX,
    LOG_STD_MIN,
    check_log_std_bounds,
    clamped_log_std,
    mlp,
)


class DetachedTrunk(nn.Module):
    """Runs ``trunk`` without gradient: the encoder's view of a trunk trained by the critic.

    Registers ``trunk`` as a submodule (moving, saving or loading the wrapper does the same to the
    trunk) and exposes its ``feature_dim``.

    Examples:
        >>> import torch
        >>> from torchrl_mtc.modules.pixels import SACAEConvTrunk
        >>> trunk = SACAEConvTrunk()
        >>> features = DetachedTrunk(trunk)(torch.zeros(2, 9, 84, 84))
        >>> features.shape, features.requires_grad
        (torch.Size([2, 50]), False)
    """

    def __init__(self, trunk: nn.Module) -> None:
        super().__init__()
        self.trunk = trunk
        self.feature_dim: int = trunk.feature_dim

    def forward(self, pixels: torch.Tensor) -> torch.Tensor:
        with torch.no_grad():
            return self.trunk(pixels)


class GaussianEncoder(TensorDictModuleBase):
    r"""Diagonal Gaussian encoder :math:`f_\theta(z \mid s) = \mathcal{N}(\mu_\theta(s), \mathrm{diag}\,\sigma_\theta(s)^2)`.

    An MLP (paper: 256-256-2*dz, ReLU, dz = 30 for states) maps the observation to
    ``2 * latent_dim`` numbers, split into the mean and a log-std clamped to
    ``[log_std_min, log_std_max]`` (default [-10, 2]). It writes ``z_loc``, ``z_scale`` and ``z``, a
    reparameterised sample ``z = mu + sigma * eps`` under
    ``set_exploration_type(ExplorationType.RANDOM)`` (as collectors and ``MTCLoss`` set it), and
    the mean otherwise. Like TorchRL's probabilistic modules, the mode used outside any
    ``set_exploration_type`` context is ``default_interaction_type`` (deterministic).

    Works on any leading batch dims (``[B]``, ``[B, H]``, ...). An optional ``trunk`` (e.g. a
    convolutional network for pixels) runs first and maps the observation to ``in_features``.

    Args:
        in_features: size of the (flat) observation, or of the trunk's output.
        latent_dim: dz.
        hidden: hidden layer sizes of the MLP.
        in_keys: the observation key, as a one-element list (as the predictors take theirs).
        out_keys: keys for (loc, scale, sample).
        trunk: optional module applied to the observation before the MLP.

    Examples:
        >>> import torch
        >>> from tensordict import TensorDict
        >>> from torchrl.envs.utils import ExplorationType, set_exploration_type
        >>> encoder = GaussianEncoder(in_features=9, latent_dim=30)
        >>> with set_exploration_type(ExplorationType.RANDOM):
        ...     td = encoder(TensorDict({"observation": torch.randn(4, 8, 9)}, [4, 8]))
        >>> td["z"].shape, bool((td["z_scale"] > 0).all())
        (torch.Size([4, 8, 30]), True)
    """

    def __init__(
        self,
        in_features: int,
        latent_dim: int = 30,
        hidden: Sequence[int] = (256, 256),
        *,
        in_keys: Sequence[NestedKey] = ("observation",),
        out_keys: Sequence[NestedKey] = ("z_loc", "z_scale", "z"),
        trunk: nn.Module | None = None,
        log_std_min: float = LOG_STD_MIN,
        log_std_max: float = LOG_STD_MAX,
        default_interaction_type: ExplorationType = ExplorationType.DETERMINISTIC,
    ) -> None:
        super().__init__()
        check_positive_int("in_features", in_features)
        check_positive_int("latent_dim", latent_dim)
        check_log_std_bounds(log_std_min, log_std_max)
        if len(in_keys) != 1:
            raise ValueError(f"in_keys must name the one observation the encoder reads, got {list(in_keys)}.")
        if len(out_keys) != 3:
            raise ValueError(f"out_keys must name (loc, scale, sample), got {list(out_keys)}.")
        self.in_keys = list(in_keys)
        self.out_keys = list(out_keys)
        self.latent_dim = latent_dim
        self.log_std_min = log_std_min
        self.log_std_max = log_std_max
        self.default_interaction_type = default_interaction_type
        self.trunk = trunk
        self.net = mlp(in_features, 2 * latent_dim, hidden)

    def distribution_params(self, observation: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Returns ``(loc, scale)`` of f(z | s) for a batch of observations."""
        features = observation if self.trunk is None else self.trunk(observation)
        loc, raw_log_std = self.net(features).chunk(2, dim=-1)
        scale = clamped_log_std(raw_log_std, self.log_std_min, self.log_std_max).exp()
        return loc, scale

    @property
    def shared_trunk(self) -> nn.Module | None:
        """The trunk this encoder reads but does not train (a :class:`DetachedTrunk`'s), else ``None``.

        Its parameters belong to whoever trains it (the critic, for SAC-AE's pixel trunk), not to
        the encoder's optimizer group.
        """
        return self.trunk.trunk if isinstance(self.trunk, DetachedTrunk) else None

    def encode(self, observation: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """Returns ``(loc, scale, z)``; ``z`` is reparameterised, or the mean in deterministic mode."""
        loc, scale = self.distribution_params(observation)
        mode = exploration_type() or self.default_interaction_type
        if mode == ExplorationType.RANDOM:
            return loc, scale, loc + scale * torch.randn_like(loc)
        return loc, scale, loc

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        loc, scale, z = self.encode(tensordict.get(self.in_keys[0]))
        for key, value in zip(self.out_keys, (loc, scale, z), strict=True):
            tensordict.set(key, value)
        return tensordict
