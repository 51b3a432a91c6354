"""Builders for the MTC actor (encoder + tanh-Gaussian policy on z) and the critic."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import torch
from tensordict.nn import TensorDictModule, TensorDictModuleBase, TensorDictSequential
from tensordict.utils import NestedKey
from torch import nn
from torchrl.data import TensorSpec
from torchrl.modules import ProbabilisticActor, TanhNormal, ValueOperator

from torchrl_mtc._validation import check_positive_int
from torchrl_mtc.modules._layers import LOG_STD_MAX, LOG_STD_MIN, bounded_log_std, mlp
from torchrl_mtc.modules.encoder import DetachedTrunk, GaussianEncoder
from torchrl_mtc.modules.history import LATENT_HISTORY_KEY, HistoryEncoder
from torchrl_mtc.modules.predictors import ActionPredictor, LatentDynamicsPredictor


class BoundedNormalParams(nn.Module):
    """Splits ``2 * d`` features into ``loc`` and ``scale = exp(log_std)``, log_std in [low, high]."""

    def __init__(self, log_std_min: float = LOG_STD_MIN, log_std_max: float = LOG_STD_MAX) -> None:
        super().__init__()
        self.log_std_min = log_std_min
        self.log_std_max = log_std_max

    def forward(self, features: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        loc, raw_log_std = features.chunk(2, dim=-1)
        return loc, bounded_log_std(raw_log_std, self.log_std_min, self.log_std_max).exp()


def action_bounds(action_spec: TensorSpec) -> tuple[torch.Tensor, torch.Tensor]:
    """The low and high bounds of a bounded continuous action spec."""
    space = getattr(action_spec, "space", None)
    if space is None or not hasattr(space, "low"):
        raise TypeError(
            f"the action spec must be a bounded continuous spec (e.g. Bounded), got {type(action_spec).__name__}."
        )
    return space.low, space.high


def make_policy(
    latent_dim: int,
    action_spec: TensorSpec,
    hidden: Sequence[int] = (1024, 1024),
    *,
    z_key: NestedKey = "z",
    action_key: NestedKey = "action",
) -> ProbabilisticActor:
    r"""Tanh-Gaussian policy :math:`\pi_\phi(a \mid z)` acting on the encoder's latent ``z``.

    log-std bounded to [-10, 2]; in deterministic mode the action is ``tanh(loc)`` rescaled to
    the spec's bounds. Writes ``action`` and ``action_log_prob``.
    """
    check_positive_int("latent_dim", latent_dim)
    action_bounds(action_spec)
    action_dim = action_spec.shape[-1]
    head = TensorDictModule(
        nn.Sequential(mlp(latent_dim, 2 * action_dim, hidden), BoundedNormalParams()),
        in_keys=[z_key],
        out_keys=["loc", "scale"],
    )
    return tanh_gaussian_actor(head, action_spec, action_key)


def latent_policy(
    latent_dim: int, action_spec: TensorSpec, hidden: Sequence[int], history: int = 1,
    action_key: NestedKey = "action",
) -> ProbabilisticActor:
    r"""MTC's policy: :math:`\pi_\phi(a_t \mid z_t)` on ``"z"`` for ``history=1``, else
    :math:`\pi_\phi(a_t \mid z_{t-H+1}, \dots, z_t)` on the ``"latent_history"`` of H latents;
    it writes ``action_key``."""
    check_positive_int("policy_history", history)
    if history == 1:
        return make_policy(latent_dim, action_spec, hidden, action_key=action_key)
    return make_policy(history * latent_dim, action_spec, hidden, z_key=LATENT_HISTORY_KEY, action_key=action_key)


class DistributionBounds(nn.Module):
    """Moves the ``low`` and ``high`` of a ``TanhNormal`` actor with the actor.

    The actor reads them from ``distribution_kwargs``, a plain dict that ``.to()`` does not
    reach; this module, a child of the actor, applies each move to them. They are neither
    parameters nor buffers: the actor's state dict, and that of a TorchRL loss holding the
    actor, are unchanged (the action spec gives the bounds).
    """

    def __init__(self, distribution_kwargs: dict, low: torch.Tensor, high: torch.Tensor) -> None:
        super().__init__()
        self.distribution_kwargs = distribution_kwargs
        distribution_kwargs.update(low=low.clone(), high=high.clone())

    def _apply(self, fn, recurse: bool = True) -> DistributionBounds:
        for key in ("low", "high"):
            self.distribution_kwargs[key] = fn(self.distribution_kwargs[key])
        return super()._apply(fn, recurse)


def tanh_gaussian_actor(
    params_module: TensorDictModuleBase, action_spec: TensorSpec, action_key: NestedKey
) -> ProbabilisticActor:
    """A tanh-squashed Gaussian on ``params_module``'s ``loc`` and ``scale``, within the spec's
    bounds (kept by a :class:`DistributionBounds`), writing ``action_key`` and ``action_log_prob``."""
    low, high = action_bounds(action_spec)
    distribution_kwargs = {}
    actor = ProbabilisticActor(
        params_module,
        in_keys=["loc", "scale"],
        out_keys=[action_key],
        spec=action_spec,
        distribution_class=TanhNormal,
        distribution_kwargs=distribution_kwargs,
        return_log_prob=True,
        log_prob_key="action_log_prob",
    )
    actor.distribution_bounds = DistributionBounds(distribution_kwargs, low, high)
    return actor


def make_actor(
    encoder: GaussianEncoder, policy: ProbabilisticActor, *, history: int = 1
) -> ProbabilisticActor:
    """The observation -> action actor used for collection: ``encoder`` then ``policy``.

    It shares its parameters with both; under ``ExplorationType.DETERMINISTIC`` it uses the
    encoder's mean and the policy's mean. With ``history > 1`` it reads the stacked last
    ``history`` observations (``"observation_history"``,
    :func:`~torchrl_mtc.modules.history.with_observation_history`) and the policy the latents of
    each (:class:`~torchrl_mtc.modules.history.HistoryEncoder`; ``policy`` must read
    ``history * latent_dim`` features).
    """
    check_positive_int("history", history)
    head = policy.module[0]
    action_key = policy.dist_sample_keys[0]
    if history > 1:
        encoder = HistoryEncoder(encoder, history, out_key=policy.in_keys[0])
    return tanh_gaussian_actor(TensorDictSequential(encoder, head), policy.spec[action_key], action_key)


def make_sac_actor(
    in_features: int,
    action_spec: TensorSpec,
    hidden: Sequence[int] = (1024, 1024),
    *,
    observation_key: NestedKey = "observation",
    trunk: DetachedTrunk | None = None,
    action_key: NestedKey = "action",
) -> ProbabilisticActor:
    """Plain SAC's actor (SAC-AE / pytorch_sac): a tanh-Gaussian MLP on the observation, no encoder.

    With a ``trunk`` (pixels) the MLP reads the trunk's features (``"features"``), the trunk
    detached: the critic trains it, as in SAC-AE. ``in_features`` is the observation's size, or
    the trunk's ``feature_dim``.

    Examples:
        >>> import torch
        >>> from tensordict import TensorDict
        >>> from torchrl.data import Bounded
        >>> actor = make_sac_actor(9, Bounded(-1.0, 1.0, shape=(2,)), (32,))
        >>> actor(TensorDict({"observation": torch.randn(4, 9)}, [4]))["action"].shape
        torch.Size([4, 2])
    """
    if trunk is None:
        return make_policy(in_features, action_spec, hidden, z_key=observation_key, action_key=action_key)
    action_dim = action_spec.shape[-1]
    features = TensorDictModule(trunk, in_keys=[observation_key], out_keys=["features"])
    head = TensorDictModule(
        nn.Sequential(mlp(in_features, 2 * action_dim, hidden), BoundedNormalParams()),
        in_keys=["features"],
        out_keys=["loc", "scale"],
    )
    return tanh_gaussian_actor(TensorDictSequential(features, head), action_spec, action_key)


def make_critic(
    observation_dim: int,
    action_dim: int,
    hidden: Sequence[int] = (1024, 1024),
    *,
    observation_key: NestedKey = "observation",
    action_key: NestedKey = "action",
) -> ValueOperator:
    """Q(s, a) on the raw observation; ``MTCLoss`` (like ``SACLoss``) makes the twin from it."""
    check_positive_int("observation_dim", observation_dim)
    check_positive_int("action_dim", action_dim)

    class _ConcatMLP(nn.Module):
        def __init__(self) -> None:
            super().__init__()
            self.net = mlp(observation_dim + action_dim, 1, hidden)

        def forward(self, observation: torch.Tensor, action: torch.Tensor) -> torch.Tensor:
            return self.net(torch.cat([observation, action], dim=-1))

    return ValueOperator(
        _ConcatMLP(), in_keys=[observation_key, action_key], out_keys=["state_action_value"]
    )


@dataclass
class MTCNetworks:
    """Every network a run trains, built to match each other.

    ``encoder`` is ``None`` for plain SAC, whose ``policy`` is its ``actor`` (an MLP on the
    observation, :func:`make_sac_actor`).
    """

    encoder: GaussianEncoder | None
    policy: ProbabilisticActor
    actor: ProbabilisticActor
    qvalue: ValueOperator
    dynamics_predictor: LatentDynamicsPredictor | None
    action_predictor: ActionPredictor | None

    @property
    def trunk(self) -> nn.Module | None:
        """The observation trunk the critic trains and the actor reads detached (pixels), else ``None``."""
        return next((m.trunk for m in self.actor.modules() if isinstance(m, DetachedTrunk)), None)

    def to(self, device: torch.device | str) -> MTCNetworks:
        """Moves every network to ``device`` in place (shared parameters stay shared)."""
        for module in vars(self).values():
            if module is not None:
                module.to(device)
        return self
