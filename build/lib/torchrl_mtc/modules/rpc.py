r"""The networks of Robust Predictable Control (RPC-Orig; Eysenbach, Salakhutdinov & Levine, 2021).

Ported from the authors' TF-Agents code (``google-research/google-research``, folder ``rpc/``):
a Gaussian encoder :math:`e_\theta(z \mid s)` (:class:`RPCEncoder`), a residual latent model
:math:`m_\phi(z_{t+1} \mid z_t, a_t)` (:class:`RPCPredictor`), a tanh-Gaussian policy on the
latent and a twin critic on the raw observation (:func:`make_rpc_networks`). The loss is
:class:`torchrl_mtc.objectives.RPCLoss`; ``docs/rpc.md`` lists the source lines each piece
follows and every deviation.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import torch
from tensordict import TensorDictBase
from tensordict.nn import TensorDictModule, TensorDictModuleBase
from tensordict.utils import NestedKey
from torch import Tensor, nn
from torch.nn import functional as F
from torchrl.data import TensorSpec
from torchrl.envs.utils import ExplorationType
from torchrl.modules import ProbabilisticActor, ValueOperator

from torchrl_mtc._validation import check_positive_int
from torchrl_mtc.modules._layers import mlp
from torchrl_mtc.modules.actor_critic import (
    action_bounds,
    make_actor,
    make_critic,
    tanh_gaussian_actor,
)
from torchrl_mtc.modules.encoder import GaussianEncoder

__all__ = [
    "RPCEncoder",
    "RPCNetworks",
    "RPCNormalHead",
    "RPCPredictor",
    "make_rpc_actor",
    "make_rpc_networks",
    "make_rpc_policy",
    "normal_kl",
    "squash_to_range",
]


# --------------------------------------------------------------------------- distributions
def squash_to_range(value: Tensor, low: float, high: float) -> Tensor:
    r"""RPC's smooth clip into ``(low, high)``, ``low < 0 < high`` (``rpc_utils.squash_to_range``).

    :math:`-l \tanh(x / -l)` for :math:`x < 0` and :math:`h \tanh(x / h)` otherwise: slope 1 at
    0 on both sides, each side saturating at its own bound.

    Examples:
        >>> squash_to_range(torch.tensor([-1e3, 0.0, 1e3]), -2.0, 5.0)
        tensor([-2.,  0.,  5.])
    """
    return torch.where(value < 0, -low * torch.tanh(value / -low), high * torch.tanh(value / high))


def normal_kl(loc_p: Tensor, scale_p: Tensor, loc_q: Tensor, scale_q: Tensor) -> Tensor:
    r"""Analytic :math:`\mathrm{KL}(p \,\|\, q)` of diagonal Gaussians, summed over the last dim.

    .. math::

        \mathrm{KL} = \sum_i \log\frac{\sigma_{q,i}}{\sigma_{p,i}}
        + \frac{\sigma_{p,i}^2 + (\mu_{p,i} - \mu_{q,i})^2}{2 \sigma_{q,i}^2} - \frac12

    Examples:
        >>> loc, scale = torch.zeros(3, 4), torch.ones(3, 4)
        >>> normal_kl(loc, scale, loc, scale)
        tensor([0., 0., 0.])
    """
    variance_ratio = (scale_p / scale_q).pow(2)
    mean_term = ((loc_p - loc_q) / scale_q).pow(2)
    return 0.5 * (variance_ratio + mean_term - 1.0 - variance_ratio.log()).sum(-1)


def _inverse_softplus(value: float) -> float:
    return math.log(math.expm1(value))


class RPCNormalHead(nn.Module):
    r"""RPC's Gaussian output layer: ``2 * d`` features -> ``(loc, scale)``.

    The original's ``_activation`` then ``tfp.layers.IndependentNormal``: the mean is squashed
    into ``(-mean_bound, mean_bound)`` and the scale is
    :math:`\mathrm{softplus}(\mathrm{squash}(x))` with the squash bounds at the inverse softplus of
    ``min_scale`` and ``max_scale``, so that the scale lies in ``(min_scale, max_scale)`` and is
    :math:`\log 2` at :math:`x = 0`.

    Args:
        mean_bound: the bound of the mean (original ``clip_mean``). Default 30.
        min_scale: the scale's lower bound (``clip_min_stddev``), below :math:`\log 2`.
            Default 0.1.
        max_scale: the scale's upper bound (``clip_max_stddev``), above :math:`\log 2`.
            Default 10.

    Examples:
        >>> loc, scale = RPCNormalHead()(torch.tensor([[0.0, 1e4, 0.0, -1e4]]))
        >>> loc.tolist(), [round(s, 4) for s in scale.squeeze(0).tolist()]
        ([[0.0, 30.0]], [0.6931, 0.1])
    """

    def __init__(
        self, mean_bound: float = 30.0, min_scale: float = 0.1, max_scale: float = 10.0
    ) -> None:
        super().__init__()
        if not mean_bound > 0:
            raise ValueError(f"mean_bound must be > 0, got {mean_bound!r}.")
        if not 0 < min_scale < math.log(2) < max_scale:
            raise ValueError(
                "the scale squash is centred on softplus(0) = log 2: it needs "
                f"0 < min_scale < log 2 < max_scale, got min_scale={min_scale!r}, "
                f"max_scale={max_scale!r}."
            )
        self.mean_bound = float(mean_bound)
        self.min_scale = float(min_scale)
        self.max_scale = float(max_scale)
        self._low = _inverse_softplus(self.min_scale)
        self._high = _inverse_softplus(self.max_scale)

    def forward(self, features: Tensor) -> tuple[Tensor, Tensor]:
        raw_loc, raw_scale = features.chunk(2, dim=-1)
        loc = squash_to_range(raw_loc, -self.mean_bound, self.mean_bound)
        return loc, F.softplus(squash_to_range(raw_scale, self._low, self._high))

    def extra_repr(self) -> str:
        return (
            f"mean_bound={self.mean_bound}, min_scale={self.min_scale}, max_scale={self.max_scale}"
        )


# --------------------------------------------------------------------------------- modules
class RPCEncoder(GaussianEncoder):
    r"""RPC's encoder :math:`e_\theta(z \mid s) = \mathcal N(\mu_\theta(s), \sigma_\theta(s)^2)`.

    An MLP (original: 256-256, ReLU) on the observation, then :class:`RPCNormalHead`. Reads and
    writes like :class:`~torchrl_mtc.modules.GaussianEncoder` (``z_loc``, ``z_scale`` and ``z``,
    reparameterised under ``ExplorationType.RANDOM``, the mean otherwise); its
    ``log_std_min``/``log_std_max`` are the logs of the head's scale bounds.

    Args:
        in_features: size of the flat observation.
        latent_dim: :math:`d_z` (original: 10).
        hidden: hidden layer sizes.

    Keyword Args:
        in_key: observation key. out_keys: keys for (loc, scale, sample).
        mean_bound, min_scale, max_scale: see :class:`RPCNormalHead`.
        default_interaction_type: the sampling mode outside any ``set_exploration_type``.

    Examples:
        >>> from tensordict import TensorDict
        >>> encoder = RPCEncoder(9, latent_dim=10)
        >>> td = encoder(TensorDict({"observation": torch.randn(4, 9)}, [4]))
        >>> td["z"].shape, bool(((td["z_scale"] > 0.1) & (td["z_scale"] < 10)).all())
        (torch.Size([4, 10]), True)
    """

    def __init__(
        self,
        in_features: int,
        latent_dim: int = 10,
        hidden: Sequence[int] = (256, 256),
        *,
        in_key: NestedKey = "observation",
        out_keys: Sequence[NestedKey] = ("z_loc", "z_scale", "z"),
        mean_bound: float = 30.0,
        min_scale: float = 0.1,
        max_scale: float = 10.0,
        default_interaction_type: ExplorationType = ExplorationType.DETERMINISTIC,
    ) -> None:
        head = RPCNormalHead(mean_bound, min_scale, max_scale)
        super().__init__(
            in_features,
            latent_dim,
            hidden,
            in_keys=[in_key],
            out_keys=out_keys,
            log_std_min=math.log(min_scale),
            log_std_max=math.log(max_scale),
            default_interaction_type=default_interaction_type,
        )
        self.head = head

    def distribution_params(self, observation: Tensor) -> tuple[Tensor, Tensor]:
        """Returns ``(loc, scale)`` of e(z | s) for a batch of observations."""
        return self.head(self.net(observation))


class RPCPredictor(TensorDictModuleBase):
    r"""RPC's latent model :math:`m_\phi(z_{t+1} \mid z_t, a_t)`, residual in the mean.

    An MLP (original: 2 x 256, ReLU) on :math:`[z_t, a_t]` whose last layer starts at zero, then
    :class:`RPCNormalHead`; the mean is :math:`z_t` plus the head's mean. At initialisation it
    predicts :math:`\mathcal N(z_t, (\log 2)^2)`. Reads ``in_keys`` (``z``, ``action``), writes
    ``out_keys`` (``prior_loc``, ``prior_scale``). It does not detach :math:`z_t`: ``RPCLoss``
    does (the original's ``predictor_updates_encoder=False``).

    Args:
        latent_dim: :math:`d_z`.
        action_dim: size of the action.
        hidden: hidden layer sizes.

    Keyword Args:
        in_keys: keys of (z, action). out_keys: keys of (loc, scale).
        mean_bound, min_scale, max_scale: see :class:`RPCNormalHead`.

    Examples:
        >>> predictor = RPCPredictor(10, 2)
        >>> z = torch.randn(4, 10)
        >>> loc, scale = predictor.distribution_params(z, torch.zeros(4, 2))
        >>> torch.equal(loc, z), round(scale[0, 0].item(), 4)
        (True, 0.6931)
    """

    def __init__(
        self,
        latent_dim: int,
        action_dim: int,
        hidden: Sequence[int] = (256, 256),
        *,
        in_keys: Sequence[NestedKey] = ("z", "action"),
        out_keys: Sequence[NestedKey] = ("prior_loc", "prior_scale"),
        mean_bound: float = 30.0,
        min_scale: float = 0.1,
        max_scale: float = 10.0,
    ) -> None:
        super().__init__()
        check_positive_int("latent_dim", latent_dim)
        check_positive_int("action_dim", action_dim)
        if len(in_keys) != 2 or len(out_keys) != 2:
            raise ValueError(
                f"in_keys must name (z, action) and out_keys (loc, scale), got "
                f"in_keys={list(in_keys)}, out_keys={list(out_keys)}."
            )
        self.in_keys = list(in_keys)
        self.out_keys = list(out_keys)
        self.latent_dim = latent_dim
        self.net = mlp(latent_dim + action_dim, 2 * latent_dim, hidden)
        nn.init.zeros_(self.net[-1].weight)
        nn.init.zeros_(self.net[-1].bias)
        self.head = RPCNormalHead(mean_bound, min_scale, max_scale)

    def distribution_params(self, z: Tensor, action: Tensor) -> tuple[Tensor, Tensor]:
        """Returns ``(loc, scale)`` of m(z' | z, a)."""
        loc, scale = self.head(self.net(torch.cat([z, action], dim=-1)))
        return z + loc, scale

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        loc, scale = self.distribution_params(*(tensordict.get(key) for key in self.in_keys))
        tensordict.set(self.out_keys[0], loc)
        tensordict.set(self.out_keys[1], scale)
        return tensordict


class _LocExpScale(nn.Module):
    """``2 * d`` features -> ``(loc, exp(raw))``: TF-Agents' ``TanhNormalProjectionNetwork``."""

    def forward(self, features: Tensor) -> tuple[Tensor, Tensor]:
        loc, log_scale = features.chunk(2, dim=-1)
        return loc, log_scale.exp()


def make_rpc_policy(
    latent_dim: int,
    action_spec: TensorSpec,
    hidden: Sequence[int] = (),
    *,
    z_key: NestedKey = "z",
    action_key: NestedKey = "action",
) -> ProbabilisticActor:
    r"""RPC's policy :math:`\pi(a \mid z)`: an MLP on ``z`` (original: no hidden layer, linear).

    The MLP gives the mean and the log-std of a Gaussian, unbounded (``exp``), squashed by tanh
    to the action spec's bounds. Writes ``action`` and ``action_log_prob``.

    Examples:
        >>> from tensordict import TensorDict
        >>> from torchrl.data import Bounded
        >>> policy = make_rpc_policy(10, Bounded(-1.0, 1.0, shape=(2,)))
        >>> policy(TensorDict({"z": torch.randn(4, 10)}, [4]))["action"].shape
        torch.Size([4, 2])
    """
    check_positive_int("latent_dim", latent_dim)
    action_bounds(action_spec)
    head = TensorDictModule(
        nn.Sequential(mlp(latent_dim, 2 * action_spec.shape[-1], hidden), _LocExpScale()),
        in_keys=[z_key],
        out_keys=["loc", "scale"],
    )
    return tanh_gaussian_actor(head, action_spec, action_key)


@dataclass
class RPCNetworks:
    """The networks of RPC: ``actor`` (observation -> action, for collection) is ``encoder``
    then ``policy`` and shares their parameters."""

    encoder: RPCEncoder
    predictor: RPCPredictor
    policy: ProbabilisticActor
    actor: ProbabilisticActor
    qvalue: ValueOperator

    def to(self, device: torch.device | str) -> RPCNetworks:
        """Moves every network to ``device`` in place (shared parameters stay shared)."""
        for module in vars(self).values():
            module.to(device)
        return self


def _glorot_(module: nn.Module) -> None:
    """Keras' ``Dense`` initialisation in place: Glorot-uniform weights, zero biases."""
    for layer in module.modules():
        if isinstance(layer, nn.Linear):
            nn.init.xavier_uniform_(layer.weight)
            nn.init.zeros_(layer.bias)


def make_rpc_networks(
    observation_dim: int,
    action_spec: TensorSpec,
    latent_dim: int = 10,
    *,
    encoder_hidden: Sequence[int] = (256, 256),
    predictor_hidden: Sequence[int] = (256, 256),
    policy_hidden: Sequence[int] = (),
    critic_hidden: Sequence[int] = (256, 256),
    mean_bound: float = 30.0,
    min_scale: float = 0.1,
    max_scale: float = 10.0,
    observation_key: NestedKey = "observation",
) -> RPCNetworks:
    """RPC-Orig's networks with the original's sizes and Keras' initialisation.

    Every layer is Glorot-uniform with zero bias, except the predictor's last layer (zero). The
    critic is Q(s, a) on the raw observation (:func:`~torchrl_mtc.modules.make_critic`);
    ``RPCLoss`` makes its twin.

    Examples:
        >>> from torchrl.data import Bounded
        >>> nets = make_rpc_networks(9, Bounded(-1.0, 1.0, shape=(2,)))
        >>> sorted(vars(nets))
        ['actor', 'encoder', 'policy', 'predictor', 'qvalue']
        >>> nets.policy.module[0].module[0]  # the original's linear policy on z
        MLP(
          (0): Linear(in_features=10, out_features=4, bias=True)
        )
    """
    action_dim = action_spec.shape[-1]
    bounds = {"mean_bound": mean_bound, "min_scale": min_scale, "max_scale": max_scale}
    encoder, policy = _encoder_and_policy(
        observation_dim, action_spec, latent_dim, encoder_hidden, policy_hidden, observation_key, bounds
    )
    predictor = RPCPredictor(latent_dim, action_dim, predictor_hidden, **bounds)
    critic = make_critic(
        observation_dim, action_dim, critic_hidden, observation_key=observation_key
    )
    for module in (*list(predictor.net)[:-1], critic):  # the last layer starts at zero
        _glorot_(module)
    return RPCNetworks(
        encoder=encoder,
        predictor=predictor,
        policy=policy,
        actor=make_actor(encoder, policy),
        qvalue=critic,
    )


def make_rpc_actor(
    observation_dim: int,
    action_spec: TensorSpec,
    latent_dim: int = 10,
    *,
    encoder_hidden: Sequence[int] = (256, 256),
    policy_hidden: Sequence[int] = (),
    mean_bound: float = 30.0,
    min_scale: float = 0.1,
    max_scale: float = 10.0,
    observation_key: NestedKey = "observation",
) -> ProbabilisticActor:
    """RPC's observation -> action actor alone (encoder, then the policy on its latent).

    Its ``state_dict`` has the keys of ``make_rpc_networks(...).actor``'s, so a saved actor
    loads into it without building the critic and the predictor.
    """
    bounds = {"mean_bound": mean_bound, "min_scale": min_scale, "max_scale": max_scale}
    encoder, policy = _encoder_and_policy(
        observation_dim, action_spec, latent_dim, encoder_hidden, policy_hidden, observation_key, bounds
    )
    return make_actor(encoder, policy)


def _encoder_and_policy(
    observation_dim: int,
    action_spec: TensorSpec,
    latent_dim: int,
    encoder_hidden: Sequence[int],
    policy_hidden: Sequence[int],
    observation_key: NestedKey,
    bounds: dict[str, float],
) -> tuple[RPCEncoder, ProbabilisticActor]:
    encoder = RPCEncoder(observation_dim, latent_dim, encoder_hidden, in_key=observation_key, **bounds)
    policy = make_rpc_policy(latent_dim, action_spec, policy_hidden)
    for module in (encoder, policy):
        _glorot_(module)
    return encoder, policy
