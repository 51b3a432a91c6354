"""``MTCLoss``: Maximum Total Correlation soft actor-critic (You et al., ICML 2025)."""

from __future__ import annotations

import contextlib
import math
from contextlib import AbstractContextManager
from dataclasses import dataclass
from typing import Any

import torch
from tensordict import TensorDict, TensorDictBase, TensorDictParams
from tensordict.nn import TensorDictModule, dispatch
from tensordict.utils import NestedKey
from torch import Tensor, nn
from torch.distributions import Distribution
from torchrl.data import TensorSpec
from torchrl.envs.utils import ExplorationType, set_exploration_type
from torchrl.modules import ProbabilisticActor
from torchrl.objectives.common import LossModule
from torchrl.objectives.sac import compute_rsample_log_prob
from torchrl.objectives.utils import distance_loss, hold_out_net

from torchrl_mtc.modules.encoder import GaussianEncoder
from torchrl_mtc.modules.history import window_latents
from torchrl_mtc.modules.predictors import ActionPredictor, LatentDynamicsPredictor
from torchrl_mtc.objectives._common import (
    OneStepTargetMixin,
    PolicySamples,
    SliceBatchMixin,
    SliceLossKeys,
    TwinCriticMixin,
    next_key,
    resolve_target_entropy,
)

_HALF_LOG_2PI = 0.5 * math.log(2 * math.pi)
_LOSS_FUNCTIONS = ("l1", "l2", "smooth_l1")
_PRECISIONS = ("fp32", "bf16")


def gaussian_log_prob(value: Tensor, loc: Tensor, scale: Tensor) -> Tensor:
    """Log-density of a diagonal Gaussian, summed over the last dimension."""
    return (-0.5 * ((value - loc) / scale).pow(2) - scale.log() - _HALF_LOG_2PI).sum(-1)


def scale_gradient(value: Tensor, scale: Tensor) -> Tensor:
    """Returns ``value`` unchanged whose backward multiplies the incoming gradient by ``scale``."""
    detached = value.detach()
    return detached + scale * (value - detached)


@dataclass
class _Samples(PolicySamples):
    r"""What the one encoder call and the one policy call of an update sample: the policy's
    samples at the latents of each trained step, ``[B, K]`` rows, and these latents.

    ``T`` is the slice length and ``K`` the number of trained steps t of each slice.

    Attributes:
        z_history: :math:`z_{1:T}` of each slice, ``[B, T, dz]``.
        z_next: :math:`z_{t+1}` of each trained step, ``[B, K, dz]``.
        log_f_next: :math:`\log f_\theta(z_{t+1} \mid s_{t+1})`, ``[B, K]``.
    """

    z_history: Tensor
    z_next: Tensor
    log_f_next: Tensor


@dataclass
class _Bound:
    r"""The total-correlation bound of each trained transition, ``[B, K]`` each.

    Attributes:
        value: :math:`\mathrm{sg}(C)`, the regulariser of the reward and the dual.
        state: :math:`\mathrm{sg}(C_z)`.
        action: :math:`\mathrm{sg}(C_a)`.
        for_actor: :math:`C` with the gradient ``loss_actor`` carries into encoder and policy.
        action_log_prob: :math:`\log\pi` at the action :math:`C_a` reads (fresh or stored).
        log_q_eta: :math:`\log q_\eta(z_{t+1} \mid z_{1:t}, a_{1:t})` for ``loss_predictor``.
        log_q_chi: :math:`\log q_\chi(\cdot \mid z_{1:t}, a_{1:t-1})` for ``loss_predictor``.
    """

    value: Tensor
    state: Tensor
    action: Tensor
    for_actor: Tensor
    action_log_prob: Tensor
    log_q_eta: Tensor
    log_q_chi: Tensor


class MTCLoss(OneStepTargetMixin, TwinCriticMixin, SliceBatchMixin, LossModule):
    r"""The MTC-SAC loss: SAC on the total-correlation regularised reward, with its dual.

    For a batch of ``[B, T]`` history slices, ``T = H + K - 1`` with H = ``history_length`` and
    K = ``trained_positions``, each slice trains the transitions at its last K real steps: with
    L the number of real steps of the row (the ``True`` entries of its mask, which pads on the
    right; T without a mask), the steps :math:`t \in \{L - K, \dots, L - 1\}`, those below 0
    dropped. Each trained t has the history :math:`z_{1:t}, a_{1:t}` of the slice, at least H
    steps long in a full slice (at most T). All latents are sampled from the current encoder
    :math:`f_\theta` in one call on the T observations of the slice and the K next observations
    :math:`s_{t+1}`; each history predictor runs once over the slice and is read after every
    trained step. With :math:`\tilde a_t \sim \pi_\phi(\cdot \mid z_t)` a fresh
    reparameterised action and :math:`a' \sim \pi_\phi(\cdot \mid z_{t+1})`:

    .. math::

        C_z &= \log q_\eta(z_{t+1} \mid z_{1:t}, a_{1:t}) - \log f_\theta(z_{t+1} \mid s_{t+1}) \\
        C_a &= \log q_\chi(\tilde a_t \mid z_{1:t}, a_{1:t-1}) - \log \pi(\tilde a_t \mid s_t) \\
        C &= (1 - m)\, C_z + m\, C_a

    and the output keys (``docs/loss.md`` maps every term to the paper's equations):

    * ``loss_qvalue`` (critic): :math:`\sum_{i=1,2} \ell(Q_i(s_t, a_t), y)` with
      :math:`y = r_t + \alpha\,\mathrm{sg}(C) + \gamma (1 - d_t)
      [\min_i \bar Q_i(s_{t+1}, a') - \beta \log \pi(a' \mid s_{t+1})]`
      (``eq:information-regularized reward`` inside the soft Bellman target).
    * ``loss_actor`` (encoder + policy): the negated ``eq:actor loss``,
      :math:`-[-\beta \log \pi(\tilde a_t \mid s_t) + \alpha C + \gamma (1 - d_t)
      (\min_i Q_i(s_{t+1}, a') - \beta \log \pi(a' \mid s_{t+1}))]`, critic parameters frozen.
    * ``loss_predictor`` (:math:`q_\eta, q_\chi`): negative log-likelihood of
      :math:`z_{t+1}` and :math:`\tilde a_t` under the predictors.
    * ``loss_tc_alpha`` (``log_tc_alpha``): the dual ``eq:dual obj 1``,
      :math:`\alpha\,(\mathrm{sg}(C) - I_p)`; alpha grows while the bound is below ``target_bound``.
    * ``loss_entropy`` (``log_beta``): SAC's temperature loss
      :math:`-\log\beta\,(\log\pi(\tilde a_t \mid s_t) + \bar{\mathcal H})`.

    ``reduction="mean"`` averages every key over the trained (row, step) pairs,
    ``reduction="sum"`` sums over them and ``reduction="none"`` returns them as ``[B, K]``
    (``[B]`` with K = 1), zero at the slots a short row does not train (see
    :meth:`trained_mask`).

    The learned temperature :math:`\beta` is the paper's :math:`\beta'` (appendix "Dual
    multipliers"): the weight of every SAC entropy term; the bound adds its own
    :math:`-\alpha m \log\pi` through :math:`C_a`. The names differ from TorchRL's ``SACLoss``,
    whose ``log_alpha`` / ``loss_alpha`` / ``alpha`` are its temperature, here ``log_beta`` /
    ``loss_entropy`` / ``beta``.

    **Mixed precision.** With ``precision="bf16"`` the network forwards (encoder, policy,
    critics, predictors) run under ``torch.autocast`` in bfloat16; their outputs are cast back
    to float32 before anything else: the encoder's samples, every log-density, the bound, the TD
    target and the reductions are float32. Parameters and their gradients stay float32. On a
    CPU whose oneDNN has no bfloat16 LSTM (one without AVX512) the predictors' LSTMs run in
    float32 inside the bfloat16 update (:func:`~torchrl_mtc.cpu_capabilities.cpu_lstm_supports_bf16`).

    **One predictor pass.** With ``fused_predictor_pass=True`` (default) each LSTM runs once
    per update: the predictors read the latents (and :math:`\tilde a_t`) through a gradient gate
    whose value is the input and whose backward scales the gradient by :math:`\alpha(1-m)`
    (resp. :math:`\alpha m`). ``loss_predictor`` then carries the maximum-likelihood gradient
    of the predictors *and* the bound's gradient into encoder and policy, while ``loss_actor``
    holds the bound's value with its predictor terms detached. The sum of the keys has exactly
    the gradient of the unfused losses; ``fused_predictor_pass=False`` runs the predictors twice
    so that every key moves only its own parameter group.

    **History policy.** With ``policy_history`` :math:`H_\pi > 1` the policy reads the latents
    of the last :math:`H_\pi` steps, :math:`\pi_\phi(\cdot \mid z_{t-H_\pi+1}, \dots, z_t)`
    (the appendix's MTC-history), and every :math:`\pi(\cdot \mid s_t)` above stands for it.
    They are the slice's latents, the samples the bound reads, so the encoder keeps its
    per-state meaning; a step before the slice's first (its episode had not started: with
    :math:`H_\pi \le H` a full slice holds every window) takes a sample of
    :math:`f_\theta(z \mid 0)`, as the actor encodes the zero padding of its stacked
    observations (:class:`~torchrl_mtc.modules.history.HistoryEncoder`).

    Args:
        encoder: the state encoder (``GaussianEncoder``), observation -> z.
        policy: a ``ProbabilisticActor`` acting on the encoder's ``z`` (``make_policy``).
        qvalue_network: Q(s, a) on the raw observation; twinned like in ``SACLoss``. The loss
            reads its output key: the only one it writes, or ``"state_action_value"``.
        dynamics_predictor: :math:`q_\eta` (``LatentDynamicsPredictor``).
        action_predictor: :math:`q_\chi` (``ActionPredictor``); required when ``bound_weight > 0``.

    Keyword Args:
        history_length (int): H, the shortest history of a trained step in a full slice.
            Default 8.
        trained_positions (int): K, the steps each slice trains; the slices have
            ``H + K - 1`` steps. Default 1: the last real step, with ``[B, H]`` slices.
        policy_history (int): :math:`H_\pi`, the latents the policy reads, at most
            ``history_length``; a policy on ``policy_history * dz`` features (``make_mtc_networks(
            policy_history=...)``). Default 1: :math:`\pi(a_t \mid z_t)`, the paper's.
        bound_weight (float): m in [0, 1]. Default 1e-6 (paper, states).
        target_bound (float): :math:`I_p`. Default -7.0.
        alpha_init (float): initial total-correlation multiplier. Default 1e-6.
        fixed_alpha (bool): keep alpha at ``alpha_init`` (may be 0). Default False.
        entropy_init (float): initial temperature :math:`\beta`. Default 0.1.
        target_entropy (float or "auto"): "auto" is -dim(A). Default "auto".
        action_spec (TensorSpec, optional): used for "auto" when the policy has no spec.
        gamma (float): the discount, kept by the value estimator (:attr:`gamma`, :meth:`make_value_estimator`). Default 0.99.
        loss_function (str): "l2" (SAC-AE's MSE), "l1" or "smooth_l1". Default "l2".
        reduction (str): "mean", "sum" or "none" (``None`` reads as "mean", as in TorchRL's losses). Default "mean".
        num_qvalue_nets (int): number of critics. Default 2.
        fused_predictor_pass (bool): see above. Default True.
        stored_action_bound (bool): the literal reading of ``eq:actor loss``: evaluate the first
            actor term and :math:`C_a` at the stored action :math:`a_t` instead of
            :math:`\tilde a_t`. It diverges off-policy: in a prototype on walker_walk the action
            bound reached 1e22 within 400 updates; ``benchmarks/bound_divergence.py``
            reproduces it. Default False.
        precision (str): ``"fp32"`` runs the networks as they are; ``"bf16"`` runs their
            forwards under bfloat16 autocast (see above). Default ``"fp32"``.

    Examples:
        >>> import torch
        >>> from tensordict import TensorDict
        >>> from torchrl.data import Bounded
        >>> from torchrl_mtc.modules import make_mtc_networks
        >>> spec = Bounded(-1.0, 1.0, shape=(2,))
        >>> nets = make_mtc_networks(9, spec, actor_hidden=(64, 64), critic_hidden=(64, 64))
        >>> loss = MTCLoss(nets.encoder, nets.policy, nets.qvalue, nets.dynamics_predictor,
        ...                nets.action_predictor, history_length=4)
        >>> B, H = 16, 4
        >>> batch = TensorDict({
        ...     "observation": torch.randn(B, H, 9),
        ...     "action": torch.rand(B, H, 2) * 2 - 1,
        ...     "next": {"observation": torch.randn(B, H, 9), "reward": torch.randn(B, H, 1),
        ...              "done": torch.zeros(B, H, 1, dtype=torch.bool),
        ...              "terminated": torch.zeros(B, H, 1, dtype=torch.bool)},
        ... }, [B, H])
        >>> out = loss(batch)
        >>> sum(out[k] for k in loss.loss_keys).backward()
        >>> sorted(loss.loss_keys)
        ['loss_actor', 'loss_entropy', 'loss_predictor', 'loss_qvalue', 'loss_tc_alpha']
        >>> eight = MTCLoss(nets.encoder, nets.policy, nets.qvalue, nets.dynamics_predictor,
        ...                 nets.action_predictor, history_length=4, trained_positions=8)
        >>> eight.slice_length  # H + K - 1 steps per slice, 8 trained transitions each
        11
    """

    _AcceptedKeys = SliceLossKeys

    tensor_keys: _AcceptedKeys
    default_keys = _AcceptedKeys

    qvalue_network: TensorDictModule
    qvalue_network_params: TensorDictParams
    target_qvalue_network_params: TensorDictParams

    loss_keys = ("loss_qvalue", "loss_actor", "loss_predictor", "loss_tc_alpha", "loss_entropy")

    def __init__(
        self,
        encoder: GaussianEncoder,
        policy: ProbabilisticActor,
        qvalue_network: TensorDictModule,
        dynamics_predictor: LatentDynamicsPredictor,
        action_predictor: ActionPredictor | None = None,
        *,
        history_length: int = 8,
        trained_positions: int = 1,
        policy_history: int = 1,
        bound_weight: float = 1e-6,
        target_bound: float = -7.0,
        alpha_init: float = 1e-6,
        fixed_alpha: bool = False,
        entropy_init: float = 0.1,
        target_entropy: float | str = "auto",
        action_spec: TensorSpec | None = None,
        gamma: float = 0.99,
        loss_function: str = "l2",
        reduction: str | None = "mean",
        num_qvalue_nets: int = 2,
        fused_predictor_pass: bool = True,
        stored_action_bound: bool = False,
        precision: str = "fp32",
    ) -> None:
        _check_arguments(history_length=history_length, trained_positions=trained_positions,
                         policy_history=policy_history, bound_weight=bound_weight, alpha_init=alpha_init,
                         fixed_alpha=fixed_alpha, entropy_init=entropy_init, loss_function=loss_function,
                         num_qvalue_nets=num_qvalue_nets, precision=precision,
                         dynamics_predictor=dynamics_predictor, action_predictor=action_predictor)
        super().__init__()
        self.encoder = encoder
        self.policy = policy
        self.dynamics_predictor = dynamics_predictor
        self.action_predictor = action_predictor if bound_weight > 0 else None
        self._set_twin_critic(qvalue_network, num_qvalue_nets)

        self.history_length = history_length
        self.trained_positions = trained_positions
        self.policy_history = policy_history
        self.precision = precision
        self.bound_weight = bound_weight
        self.target_bound = target_bound
        self.loss_function = loss_function
        self.reduction = reduction
        self.fused_predictor_pass = fused_predictor_pass
        self.stored_action_bound = stored_action_bound
        self.fixed_alpha = fixed_alpha

        device = next(encoder.parameters()).device
        if fixed_alpha:
            self.register_buffer("tc_alpha", torch.tensor(float(alpha_init), device=device))
        else:
            self.log_tc_alpha = nn.Parameter(torch.tensor(math.log(alpha_init), device=device))
        self.log_beta = nn.Parameter(torch.tensor(math.log(entropy_init), device=device))
        self.register_buffer(
            "target_entropy",
            torch.tensor(
                resolve_target_entropy(target_entropy, action_spec, self.policy, self.tensor_keys.action),
                device=device,
            ),
        )
        self.make_value_estimator(gamma=gamma)

    def _load_from_state_dict(
        self, state_dict: dict[str, Any], prefix: str, *args: Any, **kwargs: Any
    ) -> None:
        # The total-correlation multiplier was saved as "log_alpha" before it was renamed.
        legacy_key, key = prefix + "log_alpha", prefix + "log_tc_alpha"
        if legacy_key in state_dict and key not in state_dict:
            state_dict[key] = state_dict.pop(legacy_key)
        # A state saved before the discount lived in the estimator trained with the one the
        # loss was built with: keep it.
        state_dict.setdefault(prefix + "_value_estimator.gamma", self.value_estimator.gamma.clone())
        super()._load_from_state_dict(state_dict, prefix, *args, **kwargs)

    # ------------------------------------------------------------------ keys
    _reads_done = False

    @property
    def _observation_keys(self) -> list[NestedKey]:
        return [*self.encoder.in_keys, *self._critic_observation_keys]

    @property
    def _output_keys(self) -> list[str]:
        keys = [
            *self.loss_keys,
            "bound",
            "bound_state",
            "bound_action",
            "alpha",
            "beta",
            "entropy",
            "q_value",
            "q_target",
            "predictor_nll",
        ]
        return keys if self.reduction == "none" else [*keys, "q_target_std"]

    # ------------------------------------------------------------ parameters
    @property
    def alpha(self) -> Tensor:
        """The total-correlation multiplier alpha (detached)."""
        if self.fixed_alpha:
            return self.tc_alpha
        return self.log_tc_alpha.detach().exp()

    @property
    def beta(self) -> Tensor:
        """The SAC entropy temperature beta (detached)."""
        return self.log_beta.detach().exp()

    def parameter_groups(self) -> dict[str, list[nn.Parameter]]:
        """The parameters each loss key trains, for one optimizer per key.

        The encoder's ``shared_trunk`` (a pixel trunk it reads detached) is trained by the
        critic's TD loss and listed under ``loss_qvalue``, not ``loss_actor``. Use it as
        ``{key: torch.optim.Adam(params, lr=1e-4) for key, params in
        loss.parameter_groups().items() if params}``.
        """
        trunk = self.encoder.shared_trunk
        shared = [] if trunk is None else list(trunk.parameters())
        shared_ids = {id(p) for p in shared}
        actor = [*self.encoder.parameters(), *self.policy.parameters()]
        predictors = [self.dynamics_predictor] + (
            [self.action_predictor] if self.action_predictor is not None else []
        )
        return {
            "loss_qvalue": [*self.qvalue_network_params.values(True, True), *shared],
            "loss_actor": [p for p in actor if id(p) not in shared_ids],
            "loss_predictor": [p for module in predictors for p in module.parameters()],
            "loss_tc_alpha": [] if self.fixed_alpha else [self.log_tc_alpha],
            "loss_entropy": [self.log_beta],
        }

    # ------------------------------------------------------------ the loss
    @property
    def slice_length(self) -> int:
        """T = ``history_length + trained_positions - 1``, the time dimension of the input."""
        return self.history_length + self.trained_positions - 1

    @dispatch
    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        """Computes every loss key and diagnostic of a ``[B, T]`` batch of history slices.

        Per trained transition (batch ``[B, K]``, ``[B]`` with K = 1) with
        ``reduction="none"``; otherwise reduced over the trained transitions, plus
        ``q_target_std``.
        """
        tensordict = self._check_batch(tensordict)
        steps, trained = self._trained_steps(tensordict)
        rows = torch.arange(steps.shape[0], device=steps.device).unsqueeze(-1)
        transition = tensordict[rows, steps]
        alpha, beta = self.alpha, self.beta
        not_terminated = self._not_terminated(transition)

        samples = self._encode(tensordict, transition, steps)
        bound = self._bound(tensordict, transition, samples, steps, alpha)
        critic_params = self._critic_params(self.qvalue_network_params)
        loss_qvalue, critic = self._critic_loss(transition, samples, bound, alpha, beta, critic_params)
        losses = {
            "loss_qvalue": loss_qvalue,
            "loss_actor": self._actor_loss(
                transition, samples, bound, not_terminated, alpha, beta, critic_params.detach()
            ),
            "loss_predictor": -(bound.log_q_eta + bound.log_q_chi),
            "loss_tc_alpha": self._tc_alpha_loss(bound),
            "loss_entropy": self._entropy_loss(samples),
        }
        diagnostics = {
            "bound": bound.value,
            "bound_state": bound.state,
            "bound_action": bound.action,
            "entropy": -samples.fresh_log_prob.detach(),
            "q_value": critic["q_value"].detach().min(0).values,
            "q_target": critic["q_target"],
            "predictor_nll": losses["loss_predictor"].detach(),
        }
        multipliers = {"alpha": alpha, "beta": beta}
        return self._reduce_outputs(losses, diagnostics, multipliers, trained)

    def _reduce_outputs(
        self,
        losses: dict[str, Tensor],
        diagnostics: dict[str, Tensor],
        multipliers: dict[str, Tensor],
        trained: Tensor | None,
    ) -> TensorDictBase:
        """The output: ``[B, K]`` values zeroed where not ``trained`` (``None``: all trained).

        ``"none"`` returns them (``[B]`` with K = 1); ``"mean"`` and ``"sum"`` reduce the losses
        over the trained pairs, the diagnostics are their mean over the trained pairs. The
        ``multipliers`` (one value per batch) are written at every slot.
        """
        values = self._reduce_values(losses, diagnostics, trained)
        shape = losses["loss_qvalue"].shape
        per_slot = {key: value.expand(shape) for key, value in multipliers.items()}
        if self.reduction == "none":
            values.update(per_slot)
            if self.trained_positions == 1:
                values = {key: value.squeeze(-1) for key, value in values.items()}
            return TensorDict(values, values["loss_qvalue"].shape)
        values.update({key: value.mean() for key, value in per_slot.items()})
        q_target = diagnostics["q_target"]
        values["q_target_std"] = (q_target if trained is None else q_target[trained]).std()
        return TensorDict(values, [])

    def _layout_error(self, batch_size: torch.Size) -> str:
        if len(batch_size) < 2:
            return (
                f"MTCLoss takes a [B, T] batch of history slices with T = history_length + "
                f"trained_positions - 1 = {self.slice_length}; got "
                f"batch_size={list(batch_size)} without a time dimension. Sample "
                "with make_slice_replay_buffer, or view a flat batch with as_slices()."
            )
        return (
            f"the batch's time dimension is {batch_size[-1]} but history_length={self.history_length} "
            f"and trained_positions={self.trained_positions} need slices of "
            f"history_length + trained_positions - 1 = {self.slice_length} steps."
        )

    def _autocast(self) -> AbstractContextManager:
        """The context of every network forward: bfloat16 autocast with ``precision="bf16"``."""
        if self.precision == "fp32":
            return contextlib.nullcontext()
        return torch.autocast(self.log_beta.device.type, dtype=torch.bfloat16)

    def _not_terminated(self, transition: TensorDictBase) -> Tensor:
        """:math:`1 - d_t` as a float ``[B, K]``: bootstrapping stops on termination only."""
        terminated = transition.get(next_key(self.tensor_keys.terminated))
        return 1.0 - terminated.reshape(transition.batch_size).float()

    def _encode(
        self, tensordict: TensorDictBase, transition: TensorDictBase, steps: Tensor
    ) -> _Samples:
        r"""One encoder call on :math:`s_{1:T}` and the K :math:`s_{t+1}`, one policy call.

        :math:`z = \mu_\theta(s) + \sigma_\theta(s)\,\epsilon`, :math:`\epsilon \sim
        \mathcal N(0, I)`, for the T observations of each slice and the next observation
        :math:`s_{t+1}` of each trained step t (``("next", obs)`` at t: no assumption that it
        is the slice's :math:`s_{t+1}`); then :math:`\tilde a_t \sim \pi(\cdot \mid z_t)` and
        :math:`a' \sim \pi(\cdot \mid z_{t+1})` (on the windows of :meth:`_policy_latents`
        for a history policy), all reparameterised and drawn in full precision from the
        networks' (possibly bfloat16) outputs.
        """
        length = tensordict.batch_size[1]
        observation_key = self.encoder.in_keys[0]
        observations = torch.cat(
            [tensordict.get(observation_key), transition.get(next_key(observation_key))], dim=1
        )
        with self._autocast():
            z_loc, z_scale = self.encoder.distribution_params(observations)
        z_loc, z_scale = _float32(z_loc), _float32(z_scale)
        z = z_loc + z_scale * torch.randn_like(z_loc)
        z_history, z_next = z[:, :length], z[:, length:]
        latents = TensorDict(
            {self.policy.in_keys[0]: self._policy_latents(z_history, z_next, steps, observations)},
            [2, *steps.shape],
        )
        with set_exploration_type(ExplorationType.RANDOM):
            with self._autocast():
                parameters = self.policy.get_dist_params(latents)
            distribution = self.policy.build_dist_from_params(parameters.apply(_float32))
            actions, log_probs = compute_rsample_log_prob(distribution)
        fresh_action, next_action = actions.unbind(0)
        fresh_log_prob, next_log_prob = log_probs.unbind(0)
        return _Samples(
            z_history=z_history,
            z_next=z_next,
            log_f_next=gaussian_log_prob(z_next, z_loc[:, length:], z_scale[:, length:]),
            fresh_action=fresh_action,
            fresh_log_prob=fresh_log_prob,
            next_action=next_action,
            next_log_prob=next_log_prob,
            distribution=distribution,
        )

    def _policy_latents(
        self, z_history: Tensor, z_next: Tensor, steps: Tensor, observations: Tensor
    ) -> Tensor:
        r"""The policy's input at :math:`s_t` and at :math:`s_{t+1}`, ``[2, B, K, H_\pi dz]``.

        :math:`z_t` and :math:`z_{t+1}` for ``policy_history=1``; else the windows
        :math:`[z_{t-H_\pi+1}, \dots, z_t]` and :math:`[z_{t-H_\pi+2}, \dots, z_{t+1}]` of the
        slice's latents, a step before the slice's first standing in with a fresh sample
        :math:`\mu_\theta(0) + \sigma_\theta(0)\,\epsilon` of the encoder at the zero
        observation (the actor's zero padding; one encoder call on one zero observation).
        """
        batch = z_history.shape[0]
        if self.policy_history == 1:
            z_now = z_history[torch.arange(batch, device=steps.device).unsqueeze(-1), steps]
            return torch.stack([z_now, z_next])
        with self._autocast():
            pad_loc, pad_scale = self.encoder.distribution_params(
                observations.new_zeros(observations.shape[2:])
            )
        pad_loc, pad_scale = _float32(pad_loc), _float32(pad_scale)
        noise = torch.randn(
            batch, self.policy_history - 1, pad_loc.shape[-1], device=pad_loc.device
        )
        now = window_latents(z_history, pad_loc + pad_scale * noise, steps, self.policy_history)
        latent_dim = z_next.shape[-1]
        return torch.stack([now, torch.cat([now[..., latent_dim:], z_next], dim=-1)])

    def _bound(
        self,
        tensordict: TensorDictBase,
        transition: TensorDictBase,
        samples: _Samples,
        steps: Tensor,
        alpha: Tensor,
    ) -> _Bound:
        r"""The bound :math:`C = (1 - m)\, C_z + m\, C_a` of each trained transition.

        :math:`C_z = \log q_\eta(z_{t+1} \mid z_{1:t}, a_{1:t}) - \log f_\theta(z_{t+1} \mid
        s_{t+1})` and :math:`C_a = \log q_\chi(a \mid z_{1:t}, a_{1:t-1}) - \log\pi(a \mid s_t)`
        at :math:`a = \tilde a_t`, or the stored :math:`a_t` with ``stored_action_bound``.
        """
        m = self.bound_weight
        if self.stored_action_bound:
            action = transition.get(self.tensor_keys.action)
            action_log_prob = _stored_action_log_prob(
                samples.distribution, action, transition.batch_size
            )
        else:
            action, action_log_prob = samples.fresh_action, samples.fresh_log_prob
        log_q_eta, log_q_chi, actor_q_eta, actor_q_chi = self._predictor_terms(
            samples.z_history,
            samples.z_next,
            tensordict.get(self.tensor_keys.action),
            action,
            steps,
            alpha,
        )
        state = log_q_eta.detach() - samples.log_f_next.detach()
        action_term = log_q_chi.detach() - action_log_prob.detach()
        return _Bound(
            value=(1 - m) * state + m * action_term,
            state=state,
            action=action_term,
            for_actor=(1 - m) * (actor_q_eta - samples.log_f_next)
            + m * (actor_q_chi - action_log_prob),
            action_log_prob=action_log_prob,
            log_q_eta=log_q_eta,
            log_q_chi=log_q_chi,
        )

    def _predictor_terms(
        self,
        z_history: Tensor,
        z_next: Tensor,
        actions: Tensor,
        bound_action: Tensor,
        steps: Tensor,
        alpha: Tensor,
    ) -> tuple[Tensor, Tensor, Tensor, Tensor]:
        """``(log q_eta, log q_chi)`` for ``loss_predictor``, then for the bound in ``loss_actor``.

        Fused: one pass per predictor on inputs whose gradient is scaled by ``alpha (1 - m)``
        (resp. ``alpha m``); the actor's copies are the same values, detached. Unfused: a pass on
        detached inputs for the predictors, a second one with frozen predictors for the actor.
        """
        m = self.bound_weight
        if self.fused_predictor_pass:
            state_gate, action_gate = alpha * (1 - m), alpha * m
            log_q_eta = self._dynamics_log_prob(
                scale_gradient(z_history, state_gate),
                scale_gradient(z_next, state_gate),
                actions,
                steps,
            )
            log_q_chi = self._action_log_prob(
                scale_gradient(z_history, action_gate),
                scale_gradient(bound_action, action_gate),
                actions,
                steps,
            )
            return log_q_eta, log_q_chi, log_q_eta.detach(), log_q_chi.detach()
        log_q_eta = self._dynamics_log_prob(z_history.detach(), z_next.detach(), actions, steps)
        log_q_chi = self._action_log_prob(z_history.detach(), bound_action.detach(), actions, steps)
        with hold_out_net(self.dynamics_predictor):
            actor_q_eta = self._dynamics_log_prob(z_history, z_next, actions, steps)
        if self.action_predictor is None:
            return log_q_eta, log_q_chi, actor_q_eta, log_q_chi
        with hold_out_net(self.action_predictor):
            actor_q_chi = self._action_log_prob(z_history, bound_action, actions, steps)
        return log_q_eta, log_q_chi, actor_q_eta, actor_q_chi

    def _dynamics_log_prob(
        self, z_history: Tensor, z_next: Tensor, actions: Tensor, steps: Tensor
    ) -> Tensor:
        loc, scale = self._predict(self.dynamics_predictor, z_history, actions, steps)
        return gaussian_log_prob(z_next, loc, scale)

    def _action_log_prob(
        self, z_history: Tensor, action: Tensor, actions: Tensor, steps: Tensor
    ) -> Tensor:
        if self.action_predictor is None:
            return torch.zeros_like(action[..., 0])
        loc, scale = self._predict(self.action_predictor, z_history, actions, steps)
        return gaussian_log_prob(action, loc, scale)

    def _predict(
        self,
        predictor: LatentDynamicsPredictor | ActionPredictor,
        z_history: Tensor,
        actions: Tensor,
        steps: Tensor,
    ) -> tuple[Tensor, Tensor]:
        """The predictor's ``(loc, scale)`` after each trained step, ``[B, K, d]`` in float32.

        One LSTM pass over the ``[B, T]`` slice: the output after step t has read steps 1..t
        and nothing after. The head runs on the K trained steps' outputs only.
        """
        with self._autocast():
            loc, scale = predictor.predict(z_history, actions, steps)
        return _float32(loc), _float32(scale)

    def _critic_params(self, params: TensorDictBase) -> TensorDictBase:
        """The stacked critic parameters in the precision of the critic's forward.

        With ``precision="bf16"`` they are cast to bfloat16 here, once per update for the online
        critic (its critic and actor terms share the cast): under ``vmap`` autocast would cast
        them again at every operation of the batching rules, in the forward and in the backward.
        """
        if self.precision == "bf16":
            return params.apply(lambda param: param.to(torch.bfloat16))
        return params

    def _q_values(
        self, observations: TensorDictBase, action: Tensor, params: TensorDictBase
    ) -> Tensor:
        """``[num_qvalue_nets, B, K]`` Q-values of ``action`` with each critic's ``params``
        (from :meth:`_critic_params`), in float32."""
        inputs = observations.clone(False)
        inputs.set(self.tensor_keys.action, action)
        with self._autocast():
            values = self._vmap_qvalue(inputs, params).get(self.tensor_keys.state_action_value)
        return _float32(values).squeeze(-1)

    def _critic_loss(
        self,
        transition: TensorDictBase,
        samples: _Samples,
        bound: _Bound,
        alpha: Tensor,
        beta: Tensor,
        critic_params: TensorDictBase,
    ) -> tuple[Tensor, dict[str, Tensor]]:
        r"""Soft Bellman regression on the regularised reward, ``[B, K]``.

        :math:`\sum_i \ell(Q_i(s_t, a_t), y)` with the target (no gradient)
        :math:`y = r_t + \alpha\,\mathrm{sg}(C) + \gamma (1 - d_t)
        [\min_i \bar Q_i(s_{t+1}, a') - \beta \log\pi(a' \mid s_{t+1})]`.

        Returns the loss and ``{"q_value": Q_i(s_t, a_t), "q_target": y}``.
        """
        reward = transition.get(next_key(self.tensor_keys.reward)).reshape(transition.batch_size)
        terminated = transition.get(next_key(self.tensor_keys.terminated))
        with torch.no_grad():
            next_q_target = self._q_values(
                transition.get("next").select(*self._critic_observation_keys),
                samples.next_action.detach(),
                self._critic_params(self.target_qvalue_network_params),
            )
            next_value = (next_q_target - beta * samples.next_log_prob.detach()).min(0).values
            q_target = self._td0_target(reward + alpha * bound.value, terminated, next_value)
        q_value = self._q_values(
            transition.select(*self._critic_observation_keys),
            transition.get(self.tensor_keys.action),
            critic_params,
        )
        loss = distance_loss(
            q_value, q_target.expand_as(q_value), loss_function=self.loss_function
        ).sum(0)
        return loss, {"q_value": q_value, "q_target": q_target}

    def _actor_loss(
        self,
        transition: TensorDictBase,
        samples: _Samples,
        bound: _Bound,
        not_terminated: Tensor,
        alpha: Tensor,
        beta: Tensor,
        frozen_critic_params: TensorDictBase,
    ) -> Tensor:
        r"""The negated ``eq:actor loss``, ``[B, K]``, with the critic's parameters frozen.

        :math:`-[-\beta \log\pi(a \mid s_t) + \alpha C + \gamma (1 - d_t)
        (\min_i Q_i(s_{t+1}, a') - \beta \log\pi(a' \mid s_{t+1}))]`, :math:`a` the action
        :math:`C_a` reads.
        """
        next_q = self._q_values(
            transition.get("next").select(*self._critic_observation_keys),
            samples.next_action,
            frozen_critic_params,
        )
        objective = (
            -beta * bound.action_log_prob
            + alpha * bound.for_actor
            + self.gamma * not_terminated * (next_q.min(0).values - beta * samples.next_log_prob)
        )
        return -objective

    def _tc_alpha_loss(self, bound: _Bound) -> Tensor:
        r"""The dual ``eq:dual obj 1``, :math:`\alpha\,(\mathrm{sg}(C) - I_p)`, ``[B, K]``.

        Its gradient in :math:`\alpha` is :math:`C - I_p`; zero with ``fixed_alpha``.
        """
        if self.fixed_alpha:
            return torch.zeros_like(bound.value)
        return self.log_tc_alpha.exp() * (bound.value - self.target_bound)

    def _entropy_loss(self, samples: _Samples) -> Tensor:
        r"""SAC's temperature loss, ``[B, K]``.

        :math:`-\log\beta\,(\mathrm{sg}(\log\pi(\tilde a_t \mid s_t)) + \bar{\mathcal H})`
        with :math:`\bar{\mathcal H}` the target entropy.
        """
        return -self.log_beta * (samples.fresh_log_prob.detach() + self.target_entropy)


def _stored_action_log_prob(
    distribution: Distribution, stored_action: Tensor, shape: torch.Size
) -> Tensor:
    """log pi(a_t | s_t) of the stored action under the first half of a [2, *shape] policy.

    The action is moved inside the open interval (low, high) by 1e-6 of its width: a tanh
    policy gives actions on the bounds (uniform random ones may be there) no finite density.
    """
    low, high = distribution.low, distribution.high
    margin = 1e-6 * (high - low)
    action = torch.maximum(torch.minimum(stored_action, high - margin), low + margin)
    return distribution.log_prob(torch.stack([action, action]))[0].reshape(shape)


def _float32(value: Tensor) -> Tensor:
    """``value`` in float32 if autocast computed it in bfloat16, else unchanged."""
    return value.float() if value.dtype == torch.bfloat16 else value


def _check_arguments(
    *,
    history_length: int,
    trained_positions: int,
    policy_history: int,
    bound_weight: float,
    alpha_init: float,
    fixed_alpha: bool,
    entropy_init: float,
    loss_function: str,
    num_qvalue_nets: int,
    precision: str,
    dynamics_predictor: LatentDynamicsPredictor | None,
    action_predictor: ActionPredictor | None,
) -> None:
    if dynamics_predictor is None:
        raise ValueError(
            "MTCLoss needs a dynamics_predictor; for SAC without the regulariser use "
            "torchrl.objectives.SACLoss (or make_loss('sac', ...))."
        )
    if bound_weight > 0 and action_predictor is None:
        raise ValueError(
            f"bound_weight={bound_weight} > 0 weights the action bound, which needs an "
            "action_predictor; pass one or set bound_weight=0."
        )
    for name, value in (
        ("history_length", history_length),
        ("trained_positions", trained_positions),
        ("policy_history", policy_history),
    ):
        if not isinstance(value, int) or isinstance(value, bool) or value < 1:
            raise ValueError(f"{name} must be an integer >= 1, got {value!r}.")
    if policy_history > history_length:
        raise ValueError(
            f"policy_history={policy_history} is larger than history_length={history_length}: "
            "the policy reads the latents of the last policy_history steps of each replay slice, "
            f"which holds history_length steps up to a trained step. Use policy_history <= "
            f"{history_length}."
        )
    if not 0.0 <= bound_weight <= 1.0:
        raise ValueError(f"bound_weight (m) must lie in [0, 1], got {bound_weight!r}.")
    if fixed_alpha and alpha_init < 0:
        raise ValueError(f"alpha_init must be >= 0 with fixed_alpha=True, got {alpha_init!r}.")
    if not fixed_alpha and alpha_init <= 0:
        raise ValueError(
            f"alpha_init must be > 0 (alpha is learned as log alpha), got {alpha_init!r}."
        )
    if entropy_init <= 0:
        raise ValueError(
            f"entropy_init must be > 0 (beta is learned as log beta), got {entropy_init!r}."
        )
    if loss_function not in _LOSS_FUNCTIONS:
        raise ValueError(f"loss_function must be one of {_LOSS_FUNCTIONS}, got {loss_function!r}.")
    if num_qvalue_nets < 1:
        raise ValueError(f"num_qvalue_nets must be >= 1, got {num_qvalue_nets!r}.")
    if precision not in _PRECISIONS:
        raise ValueError(f"precision must be one of {_PRECISIONS}, got {precision!r}.")
