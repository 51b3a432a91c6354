"""The paper's algorithm presets: ``mtc``, ``mtc_noa``, ``rpc``, ``rpc_orig``, ``sac``,
``sac_encoder``, ``lz_sac``, ``spac``, ``curl`` and ``sac_ae``."""

from __future__ import annotations

from typing import Any

from torch import nn
from torchrl.objectives import LossModule, SACLoss
from torchrl.objectives.utils import ValueEstimators

from torchrl_mtc.modules.actor_critic import MTCNetworks
from torchrl_mtc.modules.encoder import DetachedTrunk
from torchrl_mtc.modules.rpc import RPCNetworks
from torchrl_mtc.objectives.curl import CURLLoss
from torchrl_mtc.objectives.lz_sac import LZSACLoss
from torchrl_mtc.objectives.mtc import MTCLoss
from torchrl_mtc.objectives.rpc import RPCLoss
from torchrl_mtc.objectives.sac_ae import AuxiliaryPixelSACLoss, SACAELoss
from torchrl_mtc.objectives.sequence_priors import ActionSequenceTransformer, SequencePriorSACLoss
from torchrl_mtc.objectives.spac import SPACLoss

#: The loss arguments each preset fixes on top of the MTC settings (``MTCLoss``'s defaults, or
#: the arguments given to :func:`make_loss`); every other argument is shared.
PRESETS: dict[str, dict[str, Any]] = {
    "mtc": {},
    "mtc_noa": {"bound_weight": 0.0},
    "rpc": {"history_length": 1, "bound_weight": 0.0},
    "sac": {"history_length": 1, "trained_positions": 1},
    "sac_encoder": {"history_length": 1, "trained_positions": 1},
    "lz_sac": {"history_length": 50, "trained_positions": 1},
    "spac": {"history_length": 20, "trained_positions": 1},
    "rpc_orig": {"history_length": 1, "trained_positions": 1},
    "curl": {"history_length": 1, "trained_positions": 1},
    "sac_ae": {"history_length": 1, "trained_positions": 1},
}
#: The presets trained with TorchRL's ``SACLoss`` (no total-correlation regulariser).
SAC_PRESETS = ("sac", "sac_encoder")
#: SAC with a simple sequence prior over actions (Saanum et al., 2023) on plain SAC networks.
SEQUENCE_PRIOR_PRESETS = ("lz_sac", "spac")
#: SAC with an auxiliary loss on the shared pixel trunk (CURL, SAC-AE) on plain SAC networks.
PIXEL_AUXILIARY_PRESETS = ("curl", "sac_ae")
#: RPC-Orig (Eysenbach et al., 2021) on its own networks (``NetworkSpec(architecture="rpc")``).
RPC_ORIG_PRESETS = ("rpc_orig",)
#: The presets without MTC's total-correlation multiplier and history predictors.
UNREGULARISED_PRESETS = (*SAC_PRESETS, *SEQUENCE_PRIOR_PRESETS, *PIXEL_AUXILIARY_PRESETS, *RPC_ORIG_PRESETS)
#: The presets that train a history policy (``policy_history > 1``, the appendix's MTC-history and
#: SAC-history): the ``MTCLoss`` ones, and SAC on a stacked observation.
HISTORY_POLICY_PRESETS = ("mtc", "mtc_noa", "rpc", *SAC_PRESETS)
#: The presets whose loss always learns its temperature: ``RPCLoss``, like the original's SAC, has
#: no fixed alpha, so they refuse ``fixed_alpha=True``.
LEARNED_ALPHA_PRESETS = RPC_ORIG_PRESETS

_SAC_ARGUMENTS = {
    "history_length",
    "gamma",
    "entropy_init",
    "fixed_alpha",
    "target_entropy",
    "loss_function",
    "reduction",
    "action_spec",
}
# MTC's settings the other losses do not have. Their precision is the caller's: run them under
# torch.autocast (UpdateStep(autocast=...)); MTCLoss keeps its densities in fp32 itself.
_SAC_IGNORED_ARGUMENTS = {
    "trained_positions",
    "precision",
    "bound_weight",
    "target_bound",
    "alpha_init",
    "fused_predictor_pass",
    "stored_action_bound",
}


def preset_arguments(preset: str) -> dict[str, Any]:
    """The loss arguments a preset fixes (a copy)."""
    if preset not in PRESETS:
        raise ValueError(f"unknown algorithm preset {preset!r}; choose one of {sorted(PRESETS)}.")
    return dict(PRESETS[preset])


def preset_value(preset: str, key: str, default: Any) -> Any:
    """The value ``preset`` fixes for the loss argument ``key``, or ``default`` if it fixes none.

    Configurations read preset-fixed values through it (e.g. a Hydra resolver) instead of
    restating them.

    Examples:
        >>> preset_value("rpc", "history_length", 8), preset_value("mtc", "history_length", 8)
        (1, 8)
    """
    return preset_arguments(preset).get(key, default)


def preset_networks(preset: str, bound_weight: float) -> dict[str, bool]:
    """Which networks a preset trains, as :class:`~torchrl_mtc.modules.spec.NetworkSpec` flags.

    ``sac``, ``lz_sac``, ``spac``, ``curl`` and ``sac_ae`` train plain SAC networks: the actor is
    an MLP on the observation (``architecture="sac"``); ``rpc_orig`` trains RPC's own
    (``architecture="rpc"``);
    ``sac_encoder`` is SAC on MTC's actor (stochastic encoder, policy on its latent); the MTC
    presets add the dynamics predictor, and the action predictor when ``bound_weight > 0``.

    Examples:
        >>> preset_networks("mtc_noa", 0.0)
        {'architecture': 'mtc', 'dynamics_predictor': True, 'action_predictor': False}
    """
    preset_arguments(preset)
    regularised = preset not in UNREGULARISED_PRESETS
    return {
        "architecture": "rpc"
        if preset in RPC_ORIG_PRESETS
        else "sac"
        if preset in ("sac", *SEQUENCE_PRIOR_PRESETS, *PIXEL_AUXILIARY_PRESETS)
        else "mtc",
        "dynamics_predictor": regularised,
        "action_predictor": regularised and bound_weight > 0,
    }


def make_loss(preset: str, networks: MTCNetworks | RPCNetworks, **arguments: Any) -> LossModule:
    """Builds the loss of a preset from networks made by ``make_mtc_networks``.

    ``mtc``, ``mtc_noa`` and ``rpc`` return an :class:`MTCLoss` with ``arguments`` as its keyword
    arguments, plus what the preset fixes (:data:`PRESETS`); ``mtc`` fixes nothing, so without
    arguments it is the paper's MTC (H = 8, m = 1e-6). ``sac`` and ``sac_encoder`` return
    TorchRL's own :class:`~torchrl.objectives.SACLoss` on ``networks.actor`` and the critic (plain
    SAC's MLP actor, or MTC's encoder + policy: build the networks with
    :func:`preset_networks`), with the same temperature init, target entropy, loss function and
    TD(0) discount, so the baseline is the library users already know; they ignore the arguments
    only MTC has. ``lz_sac`` and ``spac`` return :class:`LZSACLoss` and :class:`SPACLoss` on the
    plain SAC actor and critic (``docs/baselines.md``); ``curl`` and ``sac_ae`` :class:`CURLLoss`
    and :class:`SACAELoss` on plain SAC pixel networks (``docs/pixel_baselines.md``); ``rpc_orig``
    :class:`RPCLoss` on RPC's networks (``docs/rpc.md``).

    ``fixed_alpha=True`` keeps the loss's alpha at its initial value, untrained (no parameter
    group): MTC's total-correlation multiplier at ``alpha_init`` for the ``MTCLoss`` presets, the
    temperature at ``entropy_init`` for the SAC-based ones; ``rpc_orig`` learns its temperature
    and refuses it (:data:`LEARNED_ALPHA_PRESETS`).

    ``policy_history`` (default 1) is the number of observations the networks' policy reads
    (``NetworkSpec(policy_history=...)``): ``MTCLoss`` builds the policy's latent windows from
    its slices with it; SAC's actor reads the stacked observations the replay stores, so
    ``sac`` and ``sac_encoder`` need nothing more. The other presets take 1
    (:data:`HISTORY_POLICY_PRESETS`).

    Raises:
        ValueError: if an argument contradicts a value the preset fixes, ``rpc_orig`` is asked
            for a fixed temperature, or a preset outside :data:`HISTORY_POLICY_PRESETS` for
            ``policy_history > 1``.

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
    fixed = preset_arguments(preset)
    for key, value in fixed.items():
        if key in arguments and arguments[key] != value:
            raise ValueError(
                f"preset {preset!r} fixes {key}={value!r}; got {key}={arguments[key]!r}."
            )
    if preset in LEARNED_ALPHA_PRESETS and arguments.get("fixed_alpha"):
        raise ValueError(
            f"preset {preset!r} learns its temperature (its loss has no fixed alpha); got "
            "fixed_alpha=True. Use fixed_alpha=False."
        )
    policy_history = arguments.pop("policy_history", 1)
    if policy_history != 1 and preset not in HISTORY_POLICY_PRESETS:
        raise ValueError(
            f"preset {preset!r} trains a policy on the current observation; got "
            f"policy_history={policy_history!r}. History policies: {list(HISTORY_POLICY_PRESETS)}."
        )
    arguments = {**arguments, **fixed}
    if preset in RPC_ORIG_PRESETS:
        return _rpc_orig_loss(networks, arguments)
    if preset in PIXEL_AUXILIARY_PRESETS:
        return _pixel_auxiliary_loss(preset, networks, arguments)
    if preset in SEQUENCE_PRIOR_PRESETS:
        return _sequence_prior_loss(preset, networks, arguments)
    if preset in SAC_PRESETS:
        return _sac_loss(networks, arguments)
    return MTCLoss(
        networks.encoder,
        networks.policy,
        networks.qvalue,
        networks.dynamics_predictor,
        networks.action_predictor,
        policy_history=policy_history,
        **arguments,
    )


def _sac_loss(networks: MTCNetworks, arguments: dict[str, Any]) -> SACLoss:
    unknown = set(arguments) - _SAC_ARGUMENTS - _SAC_IGNORED_ARGUMENTS
    if unknown:
        raise TypeError(f"unknown loss arguments for preset 'sac': {sorted(unknown)}.")
    loss = SACLoss(
        networks.actor,
        networks.qvalue,
        num_qvalue_nets=2,
        loss_function=arguments.get("loss_function", "l2"),
        alpha_init=arguments.get("entropy_init", 0.1),
        fixed_alpha=arguments.get("fixed_alpha", False),
        target_entropy=arguments.get("target_entropy", "auto"),
        action_spec=arguments.get("action_spec"),
        reduction=arguments.get("reduction", "mean"),
        scalar_output_mode="exclude" if arguments.get("reduction") == "none" else None,
    )
    loss.make_value_estimator(ValueEstimators.TD0, gamma=arguments.get("gamma", 0.99))
    return loss


_SEQUENCE_PRIOR_ARGUMENTS = {
    "history_length",
    "min_chunk_length",
    "resolution",
    "gamma",
    "entropy_init",
    "fixed_alpha",
    "target_entropy",
    "loss_function",
    "reduction",
    "action_spec",
    "prior_embedding_dim",
    "prior_num_heads",
    "prior_num_layers",
    "prior_hidden_dim",
    "prior_dropout",
}
# Config names of the SPAC prior's sizes -> ActionSequenceTransformer's arguments.
_PRIOR_ARGUMENTS = {
    "prior_embedding_dim": "embedding_dim",
    "prior_num_heads": "num_heads",
    "prior_num_layers": "num_layers",
    "prior_hidden_dim": "hidden_dim",
    "prior_dropout": "dropout",
}


def _sequence_prior_loss(
    preset: str, networks: MTCNetworks, arguments: dict[str, Any]
) -> SequencePriorSACLoss:
    unknown = set(arguments) - _SEQUENCE_PRIOR_ARGUMENTS - _SAC_IGNORED_ARGUMENTS
    if unknown:
        raise TypeError(f"unknown loss arguments for preset {preset!r}: {sorted(unknown)}.")
    common = {
        "history_length": arguments["history_length"],
        "alpha_init": arguments.get("entropy_init", 0.1),
        "fixed_alpha": arguments.get("fixed_alpha", False),
        "target_entropy": arguments.get("target_entropy", "auto"),
        "action_spec": arguments.get("action_spec"),
        "loss_function": arguments.get("loss_function", "l2"),
        "reduction": arguments.get("reduction", "mean"),
    }
    if "min_chunk_length" in arguments:
        common["min_chunk_length"] = arguments["min_chunk_length"]
    if preset == "lz_sac":
        loss = LZSACLoss(
            networks.actor, networks.qvalue, resolution=arguments.get("resolution", 100.0), **common
        )
    else:
        action_dim = networks.actor.spec[networks.actor.dist_sample_keys[0]].shape[-1]
        prior = ActionSequenceTransformer(
            action_dim,
            max_length=arguments["history_length"] - 1,
            **{name: arguments[key] for key, name in _PRIOR_ARGUMENTS.items() if key in arguments},
        )
        loss = SPACLoss(networks.actor, networks.qvalue, prior, **common)
    return loss.make_value_estimator(ValueEstimators.TD0, gamma=arguments.get("gamma", 0.99))


_PIXEL_AUXILIARY_ARGUMENTS = {
    "curl": {*_SAC_ARGUMENTS, "trunk_tau"},
    "sac_ae": {*_SAC_ARGUMENTS, "trunk_tau", "latent_penalty", "decoder_weight_decay"},
}


def _pixel_auxiliary_loss(
    preset: str, networks: MTCNetworks, arguments: dict[str, Any]
) -> AuxiliaryPixelSACLoss:
    unknown = set(arguments) - _PIXEL_AUXILIARY_ARGUMENTS[preset] - _SAC_IGNORED_ARGUMENTS
    if unknown:
        raise TypeError(f"unknown loss arguments for preset {preset!r}: {sorted(unknown)}.")
    if networks.trunk is None:
        raise ValueError(
            f"preset {preset!r} trains a pixel trunk, and these networks have none: it needs "
            "an image observation [3 * frames, size, size] (a dmc_pixels task)."
        )
    reduction = arguments.get("reduction", "mean")
    common = {
        "trunk_tau": arguments.get("trunk_tau", 0.05),
        "loss_function": arguments.get("loss_function", "l2"),
        "alpha_init": arguments.get("entropy_init", 0.1),
        "fixed_alpha": arguments.get("fixed_alpha", False),
        "target_entropy": arguments.get("target_entropy", "auto"),
        "action_spec": arguments.get("action_spec"),
        "reduction": reduction,
        "scalar_output_mode": "exclude" if reduction == "none" else None,
    }
    if preset == "curl":
        loss = CURLLoss(networks.actor, networks.qvalue, networks.trunk, **common)
    else:
        loss = SACAELoss(
            networks.actor,
            networks.qvalue,
            networks.trunk,
            latent_penalty=arguments.get("latent_penalty", 1e-6),
            decoder_weight_decay=arguments.get("decoder_weight_decay", 1e-7),
            **common,
        )
    loss.make_value_estimator(ValueEstimators.TD0, gamma=arguments.get("gamma", 0.99))
    return loss


_RPC_ORIG_ARGUMENTS = {
    "history_length",
    "kl_constraint",
    "lambda_init",
    "min_lambda",
    "max_lambda",
    "entropy_init",
    "fixed_alpha",
    "target_entropy",
    "reward_scale",
    "gamma",
    "loss_function",
    "reduction",
    "action_spec",
}


def _rpc_orig_loss(networks: RPCNetworks, arguments: dict[str, Any]) -> RPCLoss:
    unknown = set(arguments) - _RPC_ORIG_ARGUMENTS - _SAC_IGNORED_ARGUMENTS
    if unknown:
        raise TypeError(f"unknown loss arguments for preset 'rpc_orig': {sorted(unknown)}.")
    if not isinstance(networks, RPCNetworks):
        raise TypeError(
            "preset 'rpc_orig' trains RPC's own networks (NetworkSpec(architecture='rpc'), "
            f"make_rpc_networks), got {type(networks).__name__}."
        )
    keys = ("kl_constraint", "lambda_init", "min_lambda", "max_lambda", "target_entropy",
            "reward_scale", "loss_function", "reduction", "action_spec")
    loss = RPCLoss(
        networks.encoder,
        networks.predictor,
        networks.policy,
        networks.qvalue,
        alpha_init=arguments.get("entropy_init", 1.0),
        **{key: arguments[key] for key in keys if key in arguments},
    )
    return loss.make_value_estimator(ValueEstimators.TD0, gamma=arguments.get("gamma", 0.99))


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
