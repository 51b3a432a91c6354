"""The paper's algorithm presets, one row each in :data:`PRESETS`: the loss a preset builds, the
networks it trains, the loss arguments it fixes and those it accepts."""

from __future__ import annotations

import inspect
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from types import MappingProxyType
from typing import Any, Literal

from torch import nn
from torchrl.objectives import LossModule, SACLoss
from torchrl.objectives.utils import ValueEstimators

from torchrl_mtc.modules.actor_critic import MTCNetworks
from torchrl_mtc.modules.encoder import DetachedTrunk
from torchrl_mtc.modules.rpc import RPCNetworks
from torchrl_mtc.objectives.argument_error import ArgumentError
from torchrl_mtc.objectives.curl import CURLLoss
from torchrl_mtc.objectives.lz_sac import LZSACLoss
from torchrl_mtc.objectives.mtc import MTCLoss
from torchrl_mtc.objectives.rpc import RPCLoss
from torchrl_mtc.objectives.sac_ae import AuxiliaryPixelSACLoss, SACAELoss
from torchrl_mtc.objectives.sequence_priors import ActionSequenceTransformer, SequencePriorSACLoss
from torchrl_mtc.objectives.spac import SPACLoss

Networks = MTCNetworks | RPCNetworks


def _mtc_loss(networks: MTCNetworks, arguments: dict[str, Any]) -> MTCLoss:
    return MTCLoss(
        networks.encoder,
        networks.policy,
        networks.qvalue,
        networks.dynamics_predictor,
        networks.action_predictor,
        **arguments,
    )


def _sac_settings(arguments: Mapping[str, Any], entropy_init: float = 0.1) -> dict[str, Any]:
    """The SAC arguments every SAC-based loss takes, under their loss names (``entropy_init`` is
    the temperature's ``alpha_init``)."""
    return {
        "loss_function": arguments.get("loss_function", "l2"),
        "alpha_init": arguments.get("entropy_init", entropy_init),
        "fixed_alpha": arguments.get("fixed_alpha", False),
        "target_entropy": arguments.get("target_entropy", "auto"),
        "action_spec": arguments.get("action_spec"),
        "reduction": arguments.get("reduction", "mean"),
    }


def _sac_loss(networks: MTCNetworks, arguments: dict[str, Any]) -> SACLoss:
    settings = _sac_settings(arguments)
    scalar_output_mode = "exclude" if settings["reduction"] == "none" else None
    return SACLoss(networks.actor, networks.qvalue, num_qvalue_nets=2, scalar_output_mode=scalar_output_mode, **settings)


# Config names of the SPAC prior's sizes -> ActionSequenceTransformer's arguments.
_PRIOR_ARGUMENTS = {
    "prior_embedding_dim": "embedding_dim",
    "prior_num_heads": "num_heads",
    "prior_num_layers": "num_layers",
    "prior_hidden_dim": "hidden_dim",
    "prior_dropout": "dropout",
}


def _given(arguments: Mapping[str, Any], *names: str) -> dict[str, Any]:
    """The arguments among ``names`` that were given (the loss's defaults stand for the others)."""
    return {name: arguments[name] for name in names if name in arguments}


def _lz_sac_loss(networks: MTCNetworks, arguments: dict[str, Any]) -> LZSACLoss:
    chunks = _given(arguments, "history_length", "min_chunk_length", "resolution")
    return LZSACLoss(networks.actor, networks.qvalue, **chunks, **_sac_settings(arguments))


def _spac_loss(networks: MTCNetworks, arguments: dict[str, Any]) -> SPACLoss:
    action_dim = networks.actor.spec[networks.actor.dist_sample_keys[0]].shape[-1]
    prior = ActionSequenceTransformer(
        action_dim,
        max_length=arguments["history_length"] - 1,
        **{name: arguments[key] for key, name in _PRIOR_ARGUMENTS.items() if key in arguments},
    )
    chunks = _given(arguments, "history_length", "min_chunk_length")
    return SPACLoss(networks.actor, networks.qvalue, prior, **chunks, **_sac_settings(arguments))


def _pixel_auxiliary_loss(loss_class: type[AuxiliaryPixelSACLoss], *names: str) -> Callable[..., AuxiliaryPixelSACLoss]:
    """The builder of CURL or SAC-AE: SAC on the critic-trained pixel trunk with ``loss_class``'s
    auxiliary loss, which takes ``trunk_tau`` and ``names`` beside the SAC arguments."""

    def build(networks: MTCNetworks, arguments: dict[str, Any]) -> AuxiliaryPixelSACLoss:
        if networks.trunk is None:
            raise ValueError(
                f"{loss_class.__name__} trains a pixel trunk, and these networks have none: it "
                "needs an image observation [3 * frames, size, size] (a dmc_pixels task)."
            )
        settings = _sac_settings(arguments)
        return loss_class(
            networks.actor,
            networks.qvalue,
            networks.trunk,
            scalar_output_mode="exclude" if settings["reduction"] == "none" else None,
            **_given(arguments, "trunk_tau", *names),
            **settings,
        )

    return build


def _rpc_orig_loss(networks: RPCNetworks, arguments: dict[str, Any]) -> RPCLoss:
    if not isinstance(networks, RPCNetworks):
        raise TypeError(
            "preset 'rpc_orig' trains RPC's own networks (NetworkSpec(architecture='rpc'), "
            f"make_rpc_networks), got {type(networks).__name__}."
        )
    return RPCLoss(
        networks.encoder,
        networks.predictor,
        networks.policy,
        networks.qvalue,
        alpha_init=arguments.get("entropy_init", 1.0),
        **_given(arguments, *_RPC_ORIG_ARGUMENTS, "target_entropy", "loss_function", "reduction", "action_spec"),
    )


# What every SAC-based preset takes: the slices, the policy's history, SAC's settings (the MTC
# presets take every keyword argument of MTCLoss, these among them).
_SAC_ARGUMENTS = frozenset({
    "history_length", "trained_positions", "policy_history", "gamma", "entropy_init", "fixed_alpha",
    "target_entropy", "loss_function", "reduction", "action_spec",
})
_RPC_ORIG_ARGUMENTS = ("kl_constraint", "lambda_init", "min_lambda", "max_lambda", "reward_scale")
_MTC_ARGUMENTS = frozenset(
    name for name, parameter in inspect.signature(MTCLoss).parameters.items()
    if parameter.kind is inspect.Parameter.KEYWORD_ONLY
)


@dataclass(frozen=True)
class Preset:
    """One algorithm preset: a row of :data:`PRESETS`."""

    #: builds the loss from the networks and the arguments (the fixed values among them)
    build: Callable[[Networks, dict[str, Any]], LossModule]
    #: the networks' ``NetworkSpec.architecture``: ``"mtc"`` (stochastic encoder and the policy on
    #: its latent), ``"sac"`` (an MLP actor on the observation) or ``"rpc"`` (RPC's own)
    architecture: Literal["mtc", "sac", "rpc"]
    #: the loss arguments ``make_loss`` takes, the fixed ones included
    accepts: frozenset[str] = _SAC_ARGUMENTS
    #: the loss arguments the preset fixes, on top of the MTC settings
    fixes: Mapping[str, Any] = field(default_factory=dict)
    #: MTC's total-correlation multiplier and history predictors (``MTCLoss``)
    regularised: bool = False
    #: may train a policy on the last ``policy_history > 1`` observations
    history_policy: bool = False
    #: its loss always learns the temperature and refuses ``fixed_alpha=True``
    learned_alpha: bool = False
    #: the observations it trains on
    observation: Literal["any", "states", "pixels"] = "any"
    #: the ``metrics.csv`` names of the loss's output keys that a run logs under another name
    metric_names: Mapping[str, str] = field(default_factory=dict)

    def __post_init__(self) -> None:
        object.__setattr__(self, "fixes", MappingProxyType(dict(self.fixes)))
        object.__setattr__(self, "metric_names", MappingProxyType(dict(self.metric_names)))

    def metric_columns(self, loss: LossModule) -> tuple[str, ...]:
        """The ``metrics.csv`` columns of ``loss`` (this preset's): its ``out_keys``, renamed by
        :attr:`metric_names`.

        Examples:
            >>> from torchrl.data import Bounded
            >>> from torchrl_mtc.modules import make_mtc_networks
            >>> nets = make_mtc_networks(9, Bounded(-1.0, 1.0, shape=(2,)), actor_hidden=(32,),
            ...                          critic_hidden=(32,))
            >>> PRESETS["sac"].metric_columns(make_loss("sac", nets))
            ('loss_actor', 'loss_qvalue', 'loss_entropy', 'beta', 'entropy')
        """
        return tuple(self.metric_names.get(key, key) for key in loss.out_keys)


_ONE_STEP = {"history_length": 1, "trained_positions": 1}
# SAC-style losses name their entropy temperature "alpha"; runs log it as MTC's "beta".
_SAC_METRIC_NAMES = {"loss_alpha": "loss_entropy", "alpha": "beta"}

#: The presets: ``mtc``, its ablations and RPC on ``MTCLoss``; SAC on TorchRL's ``SACLoss`` (plain
#: SAC networks, or MTC's actor for ``sac_encoder``); the sequence priors LZ-SAC and SPAC
#: (``docs/baselines.md``); the pixel baselines CURL and SAC-AE (``docs/pixel_baselines.md``);
#: RPC-Orig on RPC's networks (``docs/rpc.md``).
PRESETS: Mapping[str, Preset] = MappingProxyType({
    "mtc": Preset(_mtc_loss, "mtc", _MTC_ARGUMENTS, regularised=True, history_policy=True),
    "mtc_noa": Preset(_mtc_loss, "mtc", _MTC_ARGUMENTS, {"bound_weight": 0.0}, regularised=True, history_policy=True),
    "rpc": Preset(_mtc_loss, "mtc", _MTC_ARGUMENTS, {"history_length": 1, "bound_weight": 0.0}, regularised=True,
                  history_policy=True),
    "sac": Preset(_sac_loss, "sac", fixes=_ONE_STEP, history_policy=True, metric_names=_SAC_METRIC_NAMES),
    "sac_encoder": Preset(_sac_loss, "mtc", fixes=_ONE_STEP, history_policy=True, metric_names=_SAC_METRIC_NAMES),
    "lz_sac": Preset(_lz_sac_loss, "sac", _SAC_ARGUMENTS | {"min_chunk_length", "resolution"},
                     {"history_length": 50, "trained_positions": 1}, metric_names=_SAC_METRIC_NAMES),
    "spac": Preset(_spac_loss, "sac", _SAC_ARGUMENTS | {"min_chunk_length", *_PRIOR_ARGUMENTS},
                   {"history_length": 20, "trained_positions": 1}, metric_names=_SAC_METRIC_NAMES),
    "curl": Preset(_pixel_auxiliary_loss(CURLLoss), "sac", _SAC_ARGUMENTS | {"trunk_tau"}, _ONE_STEP,
                   observation="pixels", metric_names=_SAC_METRIC_NAMES),
    "sac_ae": Preset(_pixel_auxiliary_loss(SACAELoss, "latent_penalty", "decoder_weight_decay"), "sac",
                     _SAC_ARGUMENTS | {"trunk_tau", "latent_penalty", "decoder_weight_decay"}, _ONE_STEP,
                     observation="pixels", metric_names=_SAC_METRIC_NAMES),
    "rpc_orig": Preset(_rpc_orig_loss, "rpc", _SAC_ARGUMENTS | set(_RPC_ORIG_ARGUMENTS), _ONE_STEP,
                       learned_alpha=True, observation="states", metric_names=_SAC_METRIC_NAMES),
})


def preset(name: str) -> Preset:
    """The row of ``name`` in :data:`PRESETS`."""
    if name not in PRESETS:
        raise ValueError(f"unknown algorithm preset {name!r}; choose one of {sorted(PRESETS)}.")
    return PRESETS[name]


def preset_arguments(name: str) -> dict[str, Any]:
    """The loss arguments a preset fixes (a copy)."""
    return dict(preset(name).fixes)


def preset_value(name: str, key: str, default: Any) -> Any:
    """The value preset ``name`` fixes for the loss argument ``key``, or ``default`` if it fixes none.

    Configurations read preset-fixed values through it (e.g. a Hydra resolver) instead of
    restating them.

    Examples:
        >>> preset_value("rpc", "history_length", 8), preset_value("mtc", "history_length", 8)
        (1, 8)
    """
    return preset(name).fixes.get(key, default)


def preset_networks(name: str, bound_weight: float) -> dict[str, bool | str]:
    """Which networks a preset trains, as :class:`~torchrl_mtc.modules.spec.NetworkSpec` flags:
    its architecture, and for the MTC presets the dynamics predictor and, when
    ``bound_weight > 0``, the action predictor.

    Examples:
        >>> preset_networks("mtc_noa", 0.0)
        {'architecture': 'mtc', 'dynamics_predictor': True, 'action_predictor': False}
    """
    row = preset(name)
    return {
        "architecture": row.architecture,
        "dynamics_predictor": row.regularised,
        "action_predictor": row.regularised and bound_weight > 0,
    }


def make_loss(name: str, networks: Networks, **arguments: Any) -> LossModule:
    """Builds the loss of preset ``name`` (a row of :data:`PRESETS`) from networks made by
    ``make_mtc_networks`` (``make_rpc_networks`` for ``rpc_orig``; :func:`preset_networks` says
    which).

    ``mtc``, ``mtc_noa`` and ``rpc`` return an :class:`MTCLoss` with ``arguments`` as its keyword
    arguments, plus what the preset fixes; ``mtc`` fixes nothing, so without arguments it is the
    paper's MTC (H = 8, m = 1e-6). ``sac`` and ``sac_encoder`` return TorchRL's own
    :class:`~torchrl.objectives.SACLoss` on ``networks.actor`` and the critic, so the baseline is
    the library users already know; the other SAC-based presets their own losses. They take the
    SAC settings under MTC's names (``entropy_init`` is their temperature's initial value) and
    learn with a TD(0) target of discount ``gamma``.

    ``fixed_alpha=True`` keeps the loss's alpha at its initial value, untrained (no parameter
    group): MTC's total-correlation multiplier at ``alpha_init`` for the ``MTCLoss`` presets, the
    temperature at ``entropy_init`` for the SAC-based ones; ``rpc_orig`` learns its temperature
    and refuses it. ``policy_history`` (default 1) is the number of observations the networks'
    policy reads (``NetworkSpec(policy_history=...)``); SAC's actor reads the stacked
    observations the replay stores. Only the presets with ``history_policy`` take more than 1.

    Raises:
        ValueError: if an argument contradicts a value the preset fixes, ``rpc_orig`` is asked
            for a fixed temperature, or a preset without a history policy for
            ``policy_history > 1``.
        TypeError: for an argument the preset does not take (its ``accepts``).

    Examples:
        >>> from torchrl.data import Bounded
        >>> from torchrl_mtc.modules import make_mtc_networks
        >>> nets = make_mtc_networks(9, Bounded(-1.0, 1.0, shape=(2,)), actor_hidden=(32,),
        ...                          critic_hidden=(32,))
        >>> type(make_loss("rpc", nets)).__name__, make_loss("rpc", nets).history_length
        ('MTCLoss', 1)
        >>> make_loss("rpc", nets, history_length=8)
        Traceback (most recent call last):
        ...
        ValueError: preset 'rpc' fixes history_length=1; got history_length=8.
    """
    row = preset(name)
    unknown = set(arguments) - row.accepts
    if unknown:
        raise TypeError(f"unknown loss arguments for preset {name!r}: {sorted(unknown)}; it takes {sorted(row.accepts)}.")
    for key, value in row.fixes.items():
        if key in arguments and arguments[key] != value:
            raise ValueError(f"preset {name!r} fixes {key}={value!r}; got {key}={arguments[key]!r}.")
    if row.learned_alpha and arguments.get("fixed_alpha"):
        raise ArgumentError(
            "fixed_alpha", arguments["fixed_alpha"], "{fixed_alpha} must be false: {preset} learns its temperature.",
            preset=f"preset {name!r}",
        )
    policy_history = arguments.get("policy_history", 1)
    if policy_history != 1 and not row.history_policy:
        histories = [key for key, other in PRESETS.items() if other.history_policy]
        raise ArgumentError(
            "policy_history", policy_history,
            f"{{policy_history}}={policy_history!r}: {{preset}} trains a policy on the current observation; "
            f"history policies are trained by the presets {histories}. Use {{policy_history}}=1.",
            preset=f"preset {name!r}",
        )
    loss = row.build(networks, {**arguments, **row.fixes})
    if not row.regularised:
        loss.make_value_estimator(ValueEstimators.TD0, gamma=arguments.get("gamma", 0.99))
    return loss


def loss_parameter_groups(loss: LossModule) -> dict[str, list[nn.Parameter]]:
    """The parameters each loss key trains, for ``MTCLoss`` and TorchRL's ``SACLoss``.

    A trunk the actor reads but does not train (a :class:`DetachedTrunk`'s, e.g. the pixel trunk) is
    trained by the critic's TD loss: its parameters are in ``loss_qvalue``, not ``loss_actor``.
    """
    if isinstance(loss, (MTCLoss, SequencePriorSACLoss, AuxiliaryPixelSACLoss, RPCLoss)):
        return loss.parameter_groups()
    if isinstance(loss, SACLoss):
        shared = _shared_trunk_parameters(loss.actor_network)
        shared_ids = {id(p) for p in shared}
        actor = loss.actor_network_params.values(True, True)
        return {
            "loss_qvalue": [*loss.qvalue_network_params.values(True, True), *shared],
            "loss_actor": [p for p in actor if id(p) not in shared_ids],
            "loss_alpha": [] if loss.fixed_alpha else [loss.log_alpha],
        }
    raise TypeError(
        f"no parameter grouping known for {type(loss).__name__}; use MTCLoss, SACLoss, "
        "LZSACLoss, SPACLoss, CURLLoss, SACAELoss or RPCLoss."
    )


def _shared_trunk_parameters(actor: nn.Module) -> list[nn.Parameter]:
    """The parameters of every trunk the actor reads detached (:class:`DetachedTrunk`)."""
    trunks = {id(m.trunk): m.trunk for m in actor.modules() if isinstance(m, DetachedTrunk)}
    return [p for trunk in trunks.values() for p in trunk.parameters()]
