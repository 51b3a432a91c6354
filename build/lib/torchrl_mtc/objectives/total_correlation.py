r"""MTC's total-correlation regulariser (You et al., ICML 2025) as modules any actor-critic loss
can use: the bound of each trained transition (:class:`TotalCorrelationBound`) and its dual
(:class:`TotalCorrelationDual`). ``MTCLoss`` is SAC on them; ``docs/composition.md`` adds them to
TorchRL's ``SACLoss``, ``TD3Loss`` and ``CrossQLoss``."""

from __future__ import annotations

import contextlib
import math
from contextlib import AbstractContextManager
from dataclasses import dataclass

import torch
from tensordict import TensorDict, TensorDictBase
from tensordict.utils import NestedKey
from torch import Tensor, nn
from torch.distributions import Distribution
from torchrl.envs.utils import ExplorationType, set_exploration_type
from torchrl.modules import ProbabilisticActor
from torchrl.objectives import LossModule
from torchrl.objectives.sac import compute_rsample_log_prob
from torchrl.objectives.utils import _reduce, hold_out_net

from torchrl_mtc.modules.encoder import GaussianEncoder
from torchrl_mtc.modules.history import window_latents
from torchrl_mtc.modules.predictors import ActionPredictor, LatentDynamicsPredictor
from torchrl_mtc.objectives._common import PolicySamples, next_key, trained_steps
from torchrl_mtc.objectives.argument_error import ArgumentError

_HALF_LOG_2PI = 0.5 * math.log(2 * math.pi)
PRECISIONS = ("fp32", "bf16")


def gaussian_log_prob(value: Tensor, loc: Tensor, scale: Tensor) -> Tensor:
    """Log-density of a diagonal Gaussian, summed over the last dimension."""
    return (-0.5 * ((value - loc) / scale).pow(2) - scale.log() - _HALF_LOG_2PI).sum(-1)


def scale_gradient(value: Tensor, scale: Tensor) -> Tensor:
    """Returns ``value`` unchanged whose backward multiplies the incoming gradient by ``scale``."""
    detached = value.detach()
    return detached + scale * (value - detached)


def float32(value: Tensor) -> Tensor:
    """``value`` in float32 if autocast computed it in bfloat16, else unchanged."""
    return value.float() if value.dtype == torch.bfloat16 else value


@dataclass
class BoundSamples:
    r"""The one encoder call and the one policy call of an update, ``[B, K]`` trained steps.

    Attributes:
        z_history: :math:`z_{1:T}` of each slice, ``[B, T, dz]``.
        z_next: :math:`z_{t+1}` of each trained step, ``[B, K, dz]``.
        log_f_next: :math:`\log f_\theta(z_{t+1} \mid s_{t+1})`, ``[B, K]``.
        policy: the policy's samples at :math:`z_t` and :math:`z_{t+1}`; ``None`` without a policy.
    """

    z_history: Tensor
    z_next: Tensor
    log_f_next: Tensor
    policy: PolicySamples | None


@dataclass
class TotalCorrelation:
    r"""The bound of each trained transition, ``[B, K]`` each.

    Attributes:
        value: :math:`\mathrm{sg}(C)`, the regulariser of the reward and the dual.
        state: :math:`\mathrm{sg}(C_z)`.
        action: :math:`\mathrm{sg}(C_a)`; ``None`` without a policy.
        for_actor: :math:`C` with the gradient the actor's loss carries into encoder and policy
            (:math:`-\alpha C` added to it; see ``fused_predictor_pass``).
        action_log_prob: :math:`\log\pi` at the action :math:`C_a` reads; ``None`` without a policy.
        predictor_loss: :math:`-\log q_\eta(z_{t+1} \mid z_{1:t}, a_{1:t}) - \log q_\chi(\cdot
            \mid z_{1:t}, a_{1:t-1})`, the predictors' negative log-likelihood.
        samples: the latents and policy samples the bound read.
    """

    value: Tensor
    state: Tensor
    action: Tensor | None
    for_actor: Tensor
    action_log_prob: Tensor | None
    predictor_loss: Tensor
    samples: BoundSamples


class TotalCorrelationBound(nn.Module):
    r"""The total-correlation bound of MTC for each trained step of ``[B, T]`` history slices.

    With :math:`z = \mu_\theta(s) + \sigma_\theta(s)\,\epsilon` sampled from the encoder
    :math:`f_\theta` in one call on the T observations of each slice and the next observation
    :math:`s_{t+1}` of each trained step t, and :math:`\tilde a_t \sim \pi_\phi(\cdot \mid z_t)` a
    fresh reparameterised action (``eq:LB``):

    .. math::

        C_z &= \log q_\eta(z_{t+1} \mid z_{1:t}, a_{1:t}) - \log f_\theta(z_{t+1} \mid s_{t+1}) \\
        C_a &= \log q_\chi(\tilde a_t \mid z_{1:t}, a_{1:t-1}) - \log \pi(\tilde a_t \mid s_t) \\
        C &= (1 - m)\, C_z + m\, C_a

    Each history predictor runs once over the slice and is read after every trained step. A
    loss regularises its reward with :math:`\alpha\,\mathrm{sg}(C)` (``value``), adds
    :math:`\alpha C` (``for_actor``) to its actor's objective and trains the predictors on
    ``predictor_loss``; :class:`TotalCorrelationDual` keeps :math:`\alpha`. With ``m = 0`` the
    bound is the state term alone: it needs no action predictor and, for a deterministic actor
    (TD3), no policy.

    Args:
        encoder: the state encoder :math:`f_\theta` (``GaussianEncoder``).
        dynamics_predictor: :math:`q_\eta` (``LatentDynamicsPredictor``).
        action_predictor: :math:`q_\chi` (``ActionPredictor``); required when ``bound_weight > 0``.
        policy: a ``ProbabilisticActor`` on the encoder's latent; required when ``bound_weight > 0``.

    Keyword Args:
        bound_weight (float): m in [0, 1]. Default 1e-6 (paper, states).
        policy_history (int): :math:`H_\pi`, the latents the policy reads (``MTCLoss``). Default 1.
        fused_predictor_pass (bool): each LSTM runs once: the predictors read the latents (and
            :math:`\tilde a_t`) through a gate whose backward scales the gradient by
            :math:`\alpha(1-m)` (resp. :math:`\alpha m`), so ``predictor_loss`` also carries
            the bound's gradient into encoder and policy and ``for_actor`` holds the predictor
            terms detached; the sum has the unfused gradient. ``False`` runs the predictors
            twice so that each term moves only its own networks. Default True.
        stored_action_bound (bool): read :math:`C_a` at the stored action :math:`a_t`, not
            :math:`\tilde a_t` (it diverges off-policy, see ``MTCLoss``). Default False.
        precision (str): ``"bf16"`` runs the networks under bfloat16 autocast, all else in
            float32. Default ``"fp32"``.
        action_key (NestedKey): the action entry of the slices. Default ``"action"``.

    Examples:
        >>> import torch
        >>> from tensordict import TensorDict
        >>> from torchrl.data import Bounded
        >>> from torchrl_mtc.modules import make_mtc_networks
        >>> nets = make_mtc_networks(9, Bounded(-1.0, 1.0, shape=(2,)), actor_hidden=(64,))
        >>> bound = TotalCorrelationBound(nets.encoder, nets.dynamics_predictor, nets.action_predictor,
        ...                               nets.policy, bound_weight=0.5)
        >>> slices = TensorDict({"observation": torch.randn(16, 4, 9), "action": torch.rand(16, 4, 2),
        ...                      "next": {"observation": torch.randn(16, 4, 9)}}, [16, 4])
        >>> steps = torch.full((16, 1), 3)  # the last step of each slice
        >>> tc = bound(slices, steps, alpha=torch.tensor(0.1))
        >>> tc.value.shape, tc.predictor_loss.shape
        (torch.Size([16, 1]), torch.Size([16, 1]))
    """

    def __init__(
        self, encoder: GaussianEncoder, dynamics_predictor: LatentDynamicsPredictor,
        action_predictor: ActionPredictor | None = None, policy: ProbabilisticActor | None = None, *,
        bound_weight: float = 1e-6, policy_history: int = 1, fused_predictor_pass: bool = True,
        stored_action_bound: bool = False, precision: str = "fp32", action_key: NestedKey = "action",
    ) -> None:
        if not 0.0 <= bound_weight <= 1.0:
            raise ArgumentError("bound_weight", bound_weight, f"{{bound_weight}} (m) must lie in [0, 1], got {bound_weight!r}.")
        if bound_weight > 0 and (action_predictor is None or policy is None):
            raise ValueError(
                f"bound_weight={bound_weight} > 0 weights the action bound, which needs an "
                "action_predictor and a policy; pass them or set bound_weight=0."
            )
        if precision not in PRECISIONS:
            raise ValueError(f"precision must be one of {PRECISIONS}, got {precision!r}.")
        super().__init__()
        self.encoder = encoder
        self.dynamics_predictor = dynamics_predictor
        self.action_predictor = action_predictor if bound_weight > 0 else None
        self.policy = policy
        self.bound_weight = bound_weight
        self.policy_history = policy_history
        self.fused_predictor_pass = fused_predictor_pass
        self.stored_action_bound = stored_action_bound
        self.precision = precision
        self.action_key = action_key

    def autocast(self) -> AbstractContextManager:
        """The context of every network forward: bfloat16 autocast with ``precision="bf16"``."""
        if self.precision == "fp32":
            return contextlib.nullcontext()
        device = next(self.encoder.parameters()).device
        return torch.autocast(device.type, dtype=torch.bfloat16)

    def forward(
        self, slices: TensorDictBase, steps: Tensor, alpha: Tensor, action_key: NestedKey | None = None
    ) -> TotalCorrelation:
        """The bound at the ``steps`` (``[B, K]``, indices into T) of the ``[B, T]`` ``slices``.

        ``slices`` holds the encoder's observation and the action (``action_key``, default
        :attr:`action_key`) at every step and the next observation (under ``"next"``) at least
        at the trained steps. ``alpha`` scales the gradient gates of the fused pass.
        """
        samples = self.sample(slices, steps)
        m = self.bound_weight
        actions = slices.get(self.action_key if action_key is None else action_key)
        policy = samples.policy
        if self.stored_action_bound:
            rows = torch.arange(steps.shape[0], device=steps.device).unsqueeze(-1)
            action = actions[rows, steps]
            action_log_prob = _stored_action_log_prob(policy.distribution, action, steps.shape)
        elif policy is not None:
            action, action_log_prob = policy.fresh_action, policy.fresh_log_prob
        else:
            action = action_log_prob = None
        log_q_eta, log_q_chi, actor_q_eta, actor_q_chi = self._predictor_terms(
            samples, actions, action, steps, alpha
        )
        state = log_q_eta.detach() - samples.log_f_next.detach()
        if action_log_prob is None:
            action_term, value = None, (1 - m) * state
            for_actor = (1 - m) * (actor_q_eta - samples.log_f_next)
        else:
            action_term = log_q_chi.detach() - action_log_prob.detach()
            value = (1 - m) * state + m * action_term
            for_actor = (1 - m) * (actor_q_eta - samples.log_f_next) + m * (actor_q_chi - action_log_prob)
        predictor_loss = -(log_q_eta + log_q_chi)
        return TotalCorrelation(value, state, action_term, for_actor, action_log_prob, predictor_loss, samples)

    def sample(self, slices: TensorDictBase, steps: Tensor) -> BoundSamples:
        r"""One encoder call on :math:`s_{1:T}` and the K :math:`s_{t+1}`, one policy call.

        :math:`s_{t+1}` is ``("next", obs)`` at t (no assumption that it is the slice's next
        step); :math:`\tilde a_t \sim \pi(\cdot \mid z_t)` and :math:`a' \sim \pi(\cdot \mid
        z_{t+1})` (on the windows of :meth:`policy_latents` for a history policy), all
        reparameterised and drawn in full precision from the networks' outputs.
        """
        length = slices.batch_size[1]
        rows = torch.arange(steps.shape[0], device=steps.device).unsqueeze(-1)
        observation_key = self.encoder.in_keys[0]
        observations = torch.cat(
            [slices.get(observation_key), slices.get(next_key(observation_key))[rows, steps]], dim=1
        )
        with self.autocast():
            z_loc, z_scale = self.encoder.distribution_params(observations)
        z_loc, z_scale = float32(z_loc), float32(z_scale)
        z = z_loc + z_scale * torch.randn_like(z_loc)
        z_history, z_next = z[:, :length], z[:, length:]
        policy = None
        if self.policy is not None:
            latents = TensorDict(
                {self.policy.in_keys[0]: self.policy_latents(z_history, z_next, steps, observations)},
                [2, *steps.shape],
            )
            policy = self._policy_samples(latents)
        # after the policy's samples: autograd sums a tensor's gradients in the reverse order of
        # its uses, and this order gives the golden file's gradients bit for bit
        log_f_next = gaussian_log_prob(z_next, z_loc[:, length:], z_scale[:, length:])
        return BoundSamples(z_history, z_next, log_f_next, policy)

    def _policy_samples(self, latents: TensorDictBase) -> PolicySamples:
        with set_exploration_type(ExplorationType.RANDOM):
            with self.autocast():
                parameters = self.policy.get_dist_params(latents)
            distribution = self.policy.build_dist_from_params(parameters.apply(float32))
            actions, log_probs = compute_rsample_log_prob(distribution)
        fresh_action, next_action = actions.unbind(0)
        fresh_log_prob, next_log_prob = log_probs.unbind(0)
        return PolicySamples(fresh_action, fresh_log_prob, next_action, next_log_prob, distribution)

    def policy_latents(self, z_history: Tensor, z_next: Tensor, steps: Tensor, observations: Tensor) -> Tensor:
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
        with self.autocast():
            pad_loc, pad_scale = self.encoder.distribution_params(
                observations.new_zeros(observations.shape[2:])
            )
        pad_loc, pad_scale = float32(pad_loc), float32(pad_scale)
        noise = torch.randn(batch, self.policy_history - 1, pad_loc.shape[-1], device=pad_loc.device)
        now = window_latents(z_history, pad_loc + pad_scale * noise, steps, self.policy_history)
        latent_dim = z_next.shape[-1]
        return torch.stack([now, torch.cat([now[..., latent_dim:], z_next], dim=-1)])

    def _predictor_terms(
        self, samples: BoundSamples, actions: Tensor, bound_action: Tensor | None, steps: Tensor, alpha: Tensor
    ) -> tuple[Tensor, Tensor, Tensor, Tensor]:
        """``(log q_eta, log q_chi)`` for ``predictor_loss``, then for the bound in ``for_actor``.

        Fused: one pass per predictor on inputs whose gradient is scaled by ``alpha (1 - m)``
        (resp. ``alpha m``); the actor's copies are the same values, detached. Unfused: a pass on
        detached inputs for the predictors, a second one with frozen predictors for the actor.
        """
        m = self.bound_weight
        z_history, z_next = samples.z_history, samples.z_next
        if self.fused_predictor_pass:
            state_gate, action_gate = alpha * (1 - m), alpha * m
            log_q_eta = self._dynamics_log_prob(
                scale_gradient(z_history, state_gate), scale_gradient(z_next, state_gate), actions, steps
            )
            gated_action = None if bound_action is None else scale_gradient(bound_action, action_gate)
            log_q_chi = self._action_log_prob(scale_gradient(z_history, action_gate), gated_action, actions, steps)
            return log_q_eta, log_q_chi, log_q_eta.detach(), log_q_chi.detach()
        log_q_eta = self._dynamics_log_prob(z_history.detach(), z_next.detach(), actions, steps)
        detached_action = None if bound_action is None else bound_action.detach()
        log_q_chi = self._action_log_prob(z_history.detach(), detached_action, actions, steps)
        with hold_out_net(self.dynamics_predictor):
            actor_q_eta = self._dynamics_log_prob(z_history, z_next, actions, steps)
        if self.action_predictor is None:
            return log_q_eta, log_q_chi, actor_q_eta, log_q_chi
        with hold_out_net(self.action_predictor):
            actor_q_chi = self._action_log_prob(z_history, bound_action, actions, steps)
        return log_q_eta, log_q_chi, actor_q_eta, actor_q_chi

    def _dynamics_log_prob(self, z_history: Tensor, z_next: Tensor, actions: Tensor, steps: Tensor) -> Tensor:
        loc, scale = self._predict(self.dynamics_predictor, z_history, actions, steps)
        return gaussian_log_prob(z_next, loc, scale)

    def _action_log_prob(self, z_history: Tensor, action: Tensor | None, actions: Tensor, steps: Tensor) -> Tensor:
        """``log q_chi(action)``; zero without an action predictor."""
        if self.action_predictor is None:
            return z_history.new_zeros(steps.shape)
        loc, scale = self._predict(self.action_predictor, z_history, actions, steps)
        return gaussian_log_prob(action, loc, scale)

    def _predict(
        self, predictor: LatentDynamicsPredictor | ActionPredictor, z_history: Tensor, actions: Tensor, steps: Tensor
    ) -> tuple[Tensor, Tensor]:
        """The predictor's ``(loc, scale)`` after each trained step, ``[B, K, d]`` in float32.

        One LSTM pass over the ``[B, T]`` slice: the output after step t has read steps 1..t
        and nothing after. The head runs on the K trained steps' outputs only.
        """
        with self.autocast():
            loc, scale = predictor.predict(z_history, actions, steps)
        return float32(loc), float32(scale)


class TotalCorrelationDual(nn.Module):
    r"""The multiplier :math:`\alpha` of the bound and its dual loss ``eq:dual obj 1``.

    The loss :math:`\alpha\,(\mathrm{sg}(C) - I_p)`, per element of the bound, has the gradient
    :math:`C - I_p` in :math:`\alpha` (learned as :math:`\log\alpha`): alpha grows while the bound
    is below ``target_bound`` :math:`I_p`. With ``fixed_alpha`` alpha stays at ``alpha_init``
    (which may then be 0) and the loss is zero.

    Args:
        alpha_init (float): the initial alpha. Default 1e-6.
        target_bound (float): :math:`I_p`. Default -7.0.

    Keyword Args:
        fixed_alpha (bool): keep alpha at ``alpha_init``, untrained. Default False.
        device (torch.device, optional): where alpha lives.

    Examples:
        >>> import torch
        >>> dual = TotalCorrelationDual(alpha_init=0.1, target_bound=-7.0)
        >>> loss = dual(torch.tensor([-10.0, -9.0])).mean()
        >>> loss.backward()
        >>> bool(dual.log_alpha.grad < 0)  # the bound is below I_p: a descent step raises alpha
        True
    """

    def __init__(
        self, alpha_init: float = 1e-6, target_bound: float = -7.0, *, fixed_alpha: bool = False,
        device: torch.device | str | None = None,
    ) -> None:
        if fixed_alpha and alpha_init < 0:
            raise ValueError(f"alpha_init must be >= 0 with fixed_alpha=True, got {alpha_init!r}.")
        if not fixed_alpha and alpha_init <= 0:
            raise ValueError(f"alpha_init must be > 0 (alpha is learned as log alpha), got {alpha_init!r}.")
        super().__init__()
        self.target_bound = target_bound
        self.fixed_alpha = fixed_alpha
        if fixed_alpha:
            # a frozen parameter rather than a buffer: a loss holding this module shares it, and
            # `.to()` moves parameters in place, buffers not
            self.fixed_value = nn.Parameter(torch.tensor(float(alpha_init), device=device), requires_grad=False)
        else:
            self.log_alpha = nn.Parameter(torch.tensor(math.log(alpha_init), device=device))

    @property
    def alpha(self) -> Tensor:
        """The multiplier alpha (detached)."""
        if self.fixed_alpha:
            return self.fixed_value
        return self.log_alpha.detach().exp()

    def forward(self, bound: Tensor) -> Tensor:
        r""":math:`\alpha\,(\mathrm{sg}(C) - I_p)` for each element of ``bound``; zero with ``fixed_alpha``."""
        if self.fixed_alpha:
            return torch.zeros_like(bound)
        return self.log_alpha.exp() * (bound.detach() - self.target_bound)


def _stored_action_log_prob(distribution: Distribution, stored_action: Tensor, shape: torch.Size) -> Tensor:
    """log pi(a_t | s_t) of the stored action under the first half of a [2, *shape] policy.

    The action is moved inside the open interval (low, high) by 1e-6 of its width: a tanh
    policy gives actions on the bounds (uniform random ones may be there) no finite density.
    """
    low, high = distribution.low, distribution.high
    margin = 1e-6 * (high - low)
    action = torch.maximum(torch.minimum(stored_action, high - margin), low + margin)
    return distribution.log_prob(torch.stack([action, action]))[0].reshape(shape)


def regularized_loss(
    loss: LossModule,
    bound: TotalCorrelationBound,
    dual: TotalCorrelationDual,
    slices: TensorDictBase,
    *,
    mask_key: NestedKey = ("collector", "mask"),
) -> TensorDictBase:
    r"""A TorchRL actor-critic ``loss`` (``SACLoss``, ``TD3Loss``, ``CrossQLoss``) with MTC's
    regulariser, on the last real step of each ``[B, T]`` history slice.

    ``loss`` runs on those transitions with the reward :math:`r + \alpha\,\mathrm{sg}(C)`
    (``eq:information-regularized reward``); its ``loss_actor`` gains :math:`-\alpha C`, the
    bound's gradient into the encoder and policy the actor shares with ``bound``. The output
    adds ``loss_predictor`` and ``loss_tc_alpha`` (``dual``'s), reduced as ``loss.reduction``,
    and the mean ``bound`` and ``tc_alpha``. With alpha fixed at 0 the outputs of ``loss`` are
    those it gives on the transitions alone.
    """
    steps, _ = trained_steps(slices, 1, mask_key)
    transition = slices[torch.arange(steps.shape[0], device=steps.device).unsqueeze(-1), steps].squeeze(1)
    alpha = dual.alpha
    tc = bound(slices, steps, alpha)
    reward_key = next_key(loss.tensor_keys.reward)
    reward = transition.get(reward_key)
    transition.set(reward_key, reward + alpha * tc.value.reshape(reward.shape))
    out = loss(transition)

    def reduce(value: Tensor) -> Tensor:
        return _reduce(value.squeeze(-1), loss.reduction)

    out.set("loss_actor", out.get("loss_actor") + reduce(-alpha * tc.for_actor))
    out.set("loss_predictor", reduce(tc.predictor_loss))
    out.set("loss_tc_alpha", reduce(dual(tc.value)))
    out.set("bound", tc.value.mean())
    out.set("tc_alpha", alpha.detach().clone())
    return out
