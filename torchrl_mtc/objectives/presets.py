"""The paper's algorithm presets: ``mtc``, ``mtc_noa``, ``rpc`` and ``sac``."""

from __future__ import annotations

from typing import Any

from torch import nn
from torchrl.objectives import LossModule, SACLoss
from torchrl.objectives.utils import ValueEstimators

from torchrl_mtc.modules.actor_critic import MTCNetworks
from torchrl_mtc.objectives.mtc import MTCLoss

#: Loss arguments that define each preset; everything else is shared.
PRESETS: dict[str, dict[str, Any]] = {
    "mtc": {"history_length": 8, "bound_weight": 1e-6},
    "mtc_noa": {"history_length": 8, "bound_weight": 0.0},
    "rpc": {"history_length": 1, "bound_weight": 0.0},
    "sac": {"history_length": 1},
}


def preset_arguments(preset: str) -> dict[str, Any]:
    """The loss arguments a preset fixes (a copy)."""
    if preset not in PRESETS:
        raise ValueError(f"unknown algorithm preset {preset!r}; choose one of {sorted(PRESETS)}.")
    return dict(PRESETS[preset])


def make_loss(preset: str, networks: MTCNetworks, **overrides: Any) -> LossModule:
    """Builds the loss of a preset from networks made by ``make_mtc_networks``.

    ``mtc``, ``mtc_noa`` and ``rpc`` return an :class:`MTCLoss` (``overrides`` are its keyword
    arguments). ``sac`` returns TorchRL's own :class:`~torchrl.objectives.SACLoss` on the same
    actor (encoder + policy) and critic, with the same temperature init, target entropy, loss
    function and TD(0) discount, so the baseline is the library users already know.

    Examples:
        >>> from torchrl.data import Bounded
        >>> from torchrl_mtc.modules import make_mtc_networks
        >>> nets = make_mtc_networks(9, Bounded(-1.0, 1.0, shape=(2,)), actor_hidden=(32,), critic_hidden=(32,))
        >>> type(make_loss("rpc", nets)).__name__, make_loss("rpc", nets).history_length
        ('MTCLoss', 1)
    """
    arguments = {**preset_arguments(preset), **overrides}
    if preset == "sac":
        return _sac_loss(networks, arguments)
    return MTCLoss(
        networks.encoder,
        networks.policy,
        networks.qvalue,
        networks.dynamics_predictor,
        networks.action_predictor,
        **arguments,
    )


_SAC_ARGUMENTS = {"history_length", "gamma", "entropy_init", "target_entropy", "loss_function", "reduction", "action_spec"}


def _sac_loss(networks: MTCNetworks, arguments: dict[str, Any]) -> SACLoss:
    ignored = {"bound_weight", "target_bound", "alpha_init", "fixed_alpha", "fused_predictor_pass", "stored_action_bound"}
    unknown = set(arguments) - _SAC_ARGUMENTS - ignored
    if unknown:
        raise TypeError(f"unknown loss arguments for preset 'sac': {sorted(unknown)}.")
    loss = SACLoss(
        networks.actor,
        networks.qvalue,
        num_qvalue_nets=2,
        loss_function=arguments.get("loss_function", "l2"),
        alpha_init=arguments.get("entropy_init", 0.1),
        target_entropy=arguments.get("target_entropy", "auto"),
        action_spec=arguments.get("action_spec"),
        reduction=arguments.get("reduction", "mean"),
        scalar_output_mode="exclude" if arguments.get("reduction") == "none" else None,
    )
    loss.make_value_estimator(ValueEstimators.TD0, gamma=arguments.get("gamma", 0.99))
    return loss


def loss_parameter_groups(loss: LossModule) -> dict[str, list[nn.Parameter]]:
    """The parameters each loss key trains, for ``MTCLoss`` and TorchRL's ``SACLoss``."""
    if isinstance(loss, MTCLoss):
        return loss.parameter_groups()
    if isinstance(loss, SACLoss):
        return {
            "loss_qvalue": list(loss.qvalue_network_params.values(True, True)),
            "loss_actor": list(loss.actor_network_params.values(True, True)),
            "loss_alpha": [loss.log_alpha],
        }
    raise TypeError(f"no parameter grouping known for {type(loss).__name__}; use MTCLoss or SACLoss.")
