"""``MTCLoss``: Maximum Total Correlation soft actor-critic (You et al., ICML 2025)."""

from __future__ import annotations

import math

import torch
from tensordict import TensorDictBase, TensorDictParams
from tensordict.nn import TensorDictModule, dispatch
from tensordict.utils import NestedKey
from torch import Tensor, nn
from torchrl.data import TensorSpec
from torchrl.modules import ProbabilisticActor
from torchrl.objectives.utils import distance_loss

from torchrl_mtc._compat import keep_discount_of_older_loss_state
from torchrl_mtc.modules.encoder import GaussianEncoder
from torchrl_mtc.modules.predictors import ActionPredictor, LatentDynamicsPredictor
from torchrl_mtc.objectives._common import (
    PolicySamples,
    SliceLoss,
    SliceLossKeys,
    next_key,
    resolve_target_entropy,
)
from torchrl_mtc.objectives.argument_error import ArgumentError
from torchrl_mtc.objectives.total_correlation import (
    TotalCorrelation,
    TotalCorrelationBound,
    TotalCorrelationDual,
    float32,
)

_LOSS_FUNCTIONS = ("l1", "l2", "smooth_l1")


class MTCLoss(SliceLoss):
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

    computed by :class:`~torchrl_mtc.objectives.TotalCorrelationBound` (:attr:`total_correlation`),
    with alpha kept by :class:`~torchrl_mtc.objectives.TotalCorrelationDual` (:attr:`tc_dual`),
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
                         policy_history=policy_history, entropy_init=entropy_init, loss_function=loss_function,
                         num_qvalue_nets=num_qvalue_nets, dynamics_predictor=dynamics_predictor)
        super().__init__()
        device = next(encoder.parameters()).device
        bound = TotalCorrelationBound(
            encoder, dynamics_predictor, action_predictor, policy, bound_weight=bound_weight,
            policy_history=policy_history, fused_predictor_pass=fused_predictor_pass,
            stored_action_bound=stored_action_bound, precision=precision,
        )
        dual = TotalCorrelationDual(alpha_init, target_bound, fixed_alpha=fixed_alpha, device=device)
        # Held outside the module tree: their networks and multiplier are registered here, under
        # the names the state dicts saved before these modules existed hold.
        self._regulariser = (bound, dual)
        self.encoder = encoder
        self.policy = policy
        self.dynamics_predictor = dynamics_predictor
        self.action_predictor = bound.action_predictor
        self._set_twin_critic(qvalue_network, num_qvalue_nets)
        self.history_length = history_length
        self.trained_positions = trained_positions
        self.policy_history = policy_history
        self.loss_function = loss_function
        self.reduction = reduction
        self.fixed_alpha = fixed_alpha
        if fixed_alpha:
            self.tc_alpha = dual.fixed_value
        else:
            self.log_tc_alpha = dual.log_alpha
        self.log_beta = nn.Parameter(torch.tensor(math.log(entropy_init), device=device))
        entropy = resolve_target_entropy(target_entropy, action_spec, self.policy, self.tensor_keys.action)
        self.register_buffer("target_entropy", torch.tensor(entropy, device=device))
        self.make_value_estimator(gamma=gamma)
        self.register_load_state_dict_pre_hook(keep_discount_of_older_loss_state)

    # ------------------------------------------------------------------ keys
    _reads_done = False
    slice_length_formula = "history_length + trained_positions - 1"

    @property
    def _observation_keys(self) -> list[NestedKey]:
        return [*self.encoder.in_keys, *self._critic_observation_keys]

    @property
    def _output_keys(self) -> list[str]:
        diagnostics = ["bound", "bound_state", "bound_action", "alpha", "beta", "entropy", "q_value", "q_target"]
        keys = [*self.loss_keys, *diagnostics, "predictor_nll"]
        return keys if self.reduction == "none" else [*keys, "q_target_std"]

    # ------------------------------------------------------------ parameters
    @property
    def total_correlation(self) -> TotalCorrelationBound:
        """The bound this loss computes, on its encoder, policy and predictors."""
        return self._regulariser[0]

    @property
    def tc_dual(self) -> TotalCorrelationDual:
        """alpha, :math:`I_p` and the dual loss ``loss_tc_alpha``."""
        return self._regulariser[1]

    @property
    def alpha(self) -> Tensor:
        """The total-correlation multiplier alpha (detached): :attr:`tc_dual`'s."""
        return self.tc_dual.alpha

    def _apply(self, fn, *args, **kwargs):
        # .to() gives a parameter a new object where the tensor type changes (meta, or
        # torch.__future__.set_swap_module_params_on_conversion): the dual, outside the module
        # tree, must keep reading the loss's multiplier
        super()._apply(fn, *args, **kwargs)
        if self.fixed_alpha:
            self.tc_dual.fixed_value = self.tc_alpha
        else:
            self.tc_dual.log_alpha = self.log_tc_alpha
        return self

    @property
    def bound_weight(self) -> float:
        """m, the weight of the action term: :attr:`total_correlation`'s."""
        return self.total_correlation.bound_weight

    @property
    def precision(self) -> str:
        """``"fp32"`` or ``"bf16"``: :attr:`total_correlation`'s, which the critics' forwards follow."""
        return self.total_correlation.precision

    @property
    def target_bound(self) -> float:
        """:math:`I_p`: :attr:`tc_dual`'s."""
        return self.tc_dual.target_bound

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

        bound = self.total_correlation(tensordict, steps, alpha, action_key=self.tensor_keys.action)
        samples = bound.samples.policy
        critic_params = self._critic_params(self.qvalue_network_params)
        loss_qvalue, critic = self._critic_loss(transition, samples, bound, alpha, beta, critic_params)
        losses = {
            "loss_qvalue": loss_qvalue,
            "loss_actor": self._actor_loss(
                transition, samples, bound, not_terminated, alpha, beta, critic_params.detach()
            ),
            "loss_predictor": bound.predictor_loss,
            "loss_tc_alpha": self.tc_dual(bound.value),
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
        constants = {"alpha": alpha, "beta": beta}
        if self.reduction != "none":
            q_target = critic["q_target"]
            constants["q_target_std"] = q_target.std() if trained is None else _masked_std(q_target, trained)
        return self._reduce_outputs(losses, diagnostics, constants, trained)

    def _not_terminated(self, transition: TensorDictBase) -> Tensor:
        """:math:`1 - d_t` as a float ``[B, K]``: bootstrapping stops on termination only."""
        terminated = transition.get(next_key(self.tensor_keys.terminated))
        return 1.0 - terminated.reshape(transition.batch_size).float()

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
        with self.total_correlation.autocast():
            values = self._vmap_qvalue(inputs, params).get(self.tensor_keys.state_action_value)
        return float32(values).squeeze(-1)

    def _critic_loss(
        self,
        transition: TensorDictBase,
        samples: PolicySamples,
        bound: TotalCorrelation,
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
        samples: PolicySamples,
        bound: TotalCorrelation,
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
            + self.value_estimator.gamma * not_terminated * (next_q.min(0).values - beta * samples.next_log_prob)
        )
        return -objective

    def _entropy_loss(self, samples: PolicySamples) -> Tensor:
        r"""SAC's temperature loss, ``[B, K]``.

        :math:`-\log\beta\,(\mathrm{sg}(\log\pi(\tilde a_t \mid s_t)) + \bar{\mathcal H})`
        with :math:`\bar{\mathcal H}` the target entropy.
        """
        return -self.log_beta * (samples.fresh_log_prob.detach() + self.target_entropy)


def _masked_std(values: Tensor, mask: Tensor) -> Tensor:
    """The standard deviation (Bessel-corrected) of ``values`` where ``mask``, without the host
    sync of ``values[mask]``; in float64 like ``Tensor.std`` on a CPU, so of the same float32 value."""
    weights = mask.double()
    count = weights.sum()
    mean = (values.double() * weights).sum() / count
    return ((((values.double() - mean) * weights) ** 2).sum() / (count - 1)).sqrt().to(values.dtype)


def _check_arguments(
    *, history_length: int, trained_positions: int, policy_history: int, entropy_init: float,
    loss_function: str, num_qvalue_nets: int, dynamics_predictor: LatentDynamicsPredictor | None,
) -> None:
    if dynamics_predictor is None:
        raise ValueError(
            "MTCLoss needs a dynamics_predictor; for SAC without the regulariser use "
            "torchrl.objectives.SACLoss (or make_loss('sac', ...))."
        )
    positions = {"history_length": history_length, "trained_positions": trained_positions, "policy_history": policy_history}
    for name, value in positions.items():
        if not isinstance(value, int) or isinstance(value, bool) or value < 1:
            raise ValueError(f"{name} must be an integer >= 1, got {value!r}.")
    if policy_history > history_length:
        raise ArgumentError(
            "policy_history",
            policy_history,
            f"{{policy_history}}={policy_history} is larger than {{history_length}}={history_length}: MTC's "
            "policy reads its history from the replay slices, which hold {history_length} steps up to a "
            f"trained step. Use {{policy_history}} <= {history_length}.",
        )
    if entropy_init <= 0:
        raise ValueError(f"entropy_init must be > 0 (beta is learned as log beta), got {entropy_init!r}.")
    if loss_function not in _LOSS_FUNCTIONS:
        raise ValueError(f"loss_function must be one of {_LOSS_FUNCTIONS}, got {loss_function!r}.")
    if num_qvalue_nets < 1:
        raise ValueError(f"num_qvalue_nets must be >= 1, got {num_qvalue_nets!r}.")

