r"""``RPCLoss``: Robust Predictable Control (Eysenbach, Salakhutdinov & Levine, NeurIPS 2021).

A port of the authors' TF-Agents code (``google-research/google-research``, folder ``rpc/``) to a
TorchRL loss module, the paper's "RPC-Orig" baseline, on the original's networks
(:func:`torchrl_mtc.modules.rpc.make_rpc_networks`). ``docs/rpc.md`` lists the source lines each
piece follows and every deviation.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import torch
from tensordict import TensorDict, TensorDictBase, TensorDictParams
from tensordict.nn import TensorDictModule, dispatch
from tensordict.utils import NestedKey
from torch import Tensor, nn
from torchrl.data import TensorSpec
from torchrl.envs.utils import ExplorationType, set_exploration_type
from torchrl.modules import ProbabilisticActor
from torchrl.objectives.sac import compute_rsample_log_prob
from torchrl.objectives.utils import (
    distance_loss,
)

from torchrl_mtc.modules.rpc import RPCEncoder, RPCPredictor, normal_kl
from torchrl_mtc.objectives._common import (
    OneStepLossKeys,
    SliceLoss,
    next_key,
    resolve_target_entropy,
)

__all__ = ["RPCLoss"]

_LOSS_FUNCTIONS = ("l1", "l2", "smooth_l1")


# ------------------------------------------------------------------------------------ loss
@dataclass
class _Samples:
    r"""The draws of one update, batch ``[B]``.

    Attributes:
        next_loc, next_scale: :math:`e_\theta(\cdot \mid s_{t+1})`, with gradient.
        z: :math:`z_t \sim e_\theta(\cdot \mid s_t)`.
        log_prob: :math:`\log \pi(\tilde a_t \mid s_t)`, for the temperature.
        target_action, target_log_prob: :math:`a' \sim \pi(\cdot \mid s_{t+1})` for the TD target.
        actor_action, actor_log_prob: an independent :math:`\tilde a' \sim \pi(\cdot \mid
            s_{t+1})` for the actor loss, reparameterised.
    """

    next_loc: Tensor
    next_scale: Tensor
    z: Tensor
    log_prob: Tensor
    target_action: Tensor
    target_log_prob: Tensor
    actor_action: Tensor
    actor_log_prob: Tensor


class RPCLoss(SliceLoss):
    r"""The RPC loss: SAC on a latent-predictability regularised reward, with a KL budget.

    For a batch of transitions :math:`(s_t, a_t, r_t, s_{t+1})` (``[B]``, or ``[B, 1]`` slices),
    with :math:`z_t \sim e_\theta(\cdot \mid s_t)` and the information cost

    .. math::

        \mathrm{KL}_t = \mathrm{KL}\big(e_\theta(\cdot \mid s_{t+1}) \,\|\,
        m_\phi(\cdot \mid \mathrm{sg}(z_t), a_t)\big)

    (analytic, summed over the latent; :math:`a_t` the stored action), the output keys are:

    * ``loss_qvalue`` (critic): :math:`\tfrac12 \sum_{i=1,2} \ell(Q_i(s_t, a_t), y)` with
      :math:`y = c\,(r_t - \lambda\,\mathrm{sg}(\mathrm{KL}_t)) + \gamma (1 - d_t)
      [\min_i \bar Q_i(s_{t+1}, a') - \alpha \log \pi(a' \mid s_{t+1})]`, :math:`c` the
      ``reward_scale`` and :math:`a' \sim \pi(\cdot \mid s_{t+1})` through the encoder.
    * ``loss_actor`` (encoder + predictor + policy):
      :math:`\alpha \log \pi(\tilde a' \mid s_{t+1}) - \min_i Q_i(s_{t+1}, \tilde a')
      + \lambda\,\mathrm{KL}_t`, critic parameters frozen; :math:`\tilde a'` is reparameterised
      through :math:`z_{t+1} \sim e_\theta(\cdot \mid s_{t+1})`. As in the original, the SAC
      term is evaluated at :math:`s_{t+1}`, where the KL reads the encoder. The encoder learns
      from both terms (through :math:`s_{t+1}` only), the predictor from the KL.
    * ``loss_alpha`` (``log_alpha``): SAC's temperature loss
      :math:`-\log\alpha\,(\log \pi(\tilde a_t \mid s_t) + \bar{\mathcal H})`.
    * ``loss_lambda`` (``log_lambda``): the dual of the KL budget :math:`\epsilon`
      (``kl_constraint``), :math:`-\log\lambda\,(\mathrm{sg}(\mathrm{KL}_t) - \epsilon)`:
      :math:`\lambda` grows while the KL is above the budget. Before each forward
      :meth:`clip_lambda_` projects :math:`\log\lambda` into
      :math:`[\log\lambda_{\min}, \log\lambda_{\max}]`.

    and the diagnostics ``kl`` (:math:`\mathrm{KL}_t`), ``lambda``, ``alpha`` and ``entropy``
    (:math:`-\log \pi(\tilde a_t \mid s_t)`). With ``reduction="none"`` every key is ``[B]``;
    ``"mean"``/``"sum"`` reduce the losses and average the diagnostics. Each loss key trains
    only its group of :meth:`parameter_groups`: build one optimizer per key (original: Adam,
    lr 3e-4 for all four) and a :class:`~torchrl.objectives.SoftUpdate` (original:
    :math:`\tau = 0.005` every update) for the target critic.

    Args:
        encoder: :math:`e_\theta` (:class:`RPCEncoder`).
        predictor: :math:`m_\phi` (:class:`RPCPredictor`).
        policy: a ``ProbabilisticActor`` on the encoder's sample (:func:`make_rpc_policy`).
        qvalue_network: Q(s, a) on the raw observation; twinned as in ``SACLoss``.

    Keyword Args:
        kl_constraint (float): :math:`\epsilon`, the KL budget per step, in nats. Default 1.0.
        lambda_init (float): initial :math:`\lambda`. Default 1e-6.
        min_lambda (float): lower clip of :math:`\lambda`. Default 1e-6.
        max_lambda (float): upper clip of :math:`\lambda`. Default 1e6.
        alpha_init (float): initial temperature :math:`\alpha`. Default 1.0.
        target_entropy (float or "auto"): :math:`\bar{\mathcal H}`; "auto" is -dim(A) / 2, the
            default of TF-Agents' ``SacAgent``. Default "auto".
        action_spec (TensorSpec, optional): the action's spec for "auto", when the policy has
            none.
        reward_scale (float): :math:`c`, TF-Agents' ``reward_scale_factor``. Default 0.1.
        loss_function (str): :math:`\ell`, "l2" (squared error), "l1" or "smooth_l1".
            Default "l2".
        num_qvalue_nets (int): number of critics. Default 2.
        reduction (str): "mean", "sum" or "none" (``None`` reads as "mean", as in TorchRL's losses). Default "mean".

    The discount is the TD(0) estimator's: ``loss.make_value_estimator(gamma=0.99)``.

    Examples:
        >>> from tensordict import TensorDict
        >>> from torchrl.data import Bounded
        >>> from torchrl.objectives import SoftUpdate
        >>> from torchrl_mtc.modules.rpc import make_rpc_networks
        >>> nets = make_rpc_networks(9, Bounded(-1.0, 1.0, shape=(2,)), encoder_hidden=(32,),
        ...                          predictor_hidden=(32,), critic_hidden=(32,))
        >>> loss = RPCLoss(nets.encoder, nets.predictor, nets.policy, nets.qvalue,
        ...                kl_constraint=0.3)
        >>> loss = loss.make_value_estimator(gamma=0.99)
        >>> B = 16
        >>> batch = TensorDict({
        ...     "observation": torch.randn(B, 9),
        ...     "action": torch.rand(B, 2) * 2 - 1,
        ...     "next": {"observation": torch.randn(B, 9), "reward": torch.randn(B, 1),
        ...              "done": torch.zeros(B, 1, dtype=torch.bool),
        ...              "terminated": torch.zeros(B, 1, dtype=torch.bool)},
        ... }, [B])
        >>> optimizers = {key: torch.optim.Adam(params, lr=3e-4)
        ...               for key, params in loss.parameter_groups().items()}
        >>> target_update = SoftUpdate(loss, tau=0.005)
        >>> out = loss(batch)
        >>> sum(out[key] for key in loss.loss_keys).backward()
        >>> for optimizer in optimizers.values():
        ...     optimizer.step()
        >>> target_update.step()
        >>> set(out.keys()) == set(loss.out_keys)
        True
        >>> [key for key in out.keys() if out[key].requires_grad]
        ['loss_qvalue', 'loss_actor', 'loss_alpha', 'loss_lambda']
    """

    _AcceptedKeys = OneStepLossKeys

    tensor_keys: _AcceptedKeys
    default_keys = _AcceptedKeys

    qvalue_network: TensorDictModule
    qvalue_network_params: TensorDictParams
    target_qvalue_network_params: TensorDictParams

    loss_keys = ("loss_qvalue", "loss_actor", "loss_alpha", "loss_lambda")

    def __init__(
        self,
        encoder: RPCEncoder,
        predictor: RPCPredictor,
        policy: ProbabilisticActor,
        qvalue_network: TensorDictModule,
        *,
        kl_constraint: float = 1.0,
        lambda_init: float = 1e-6,
        min_lambda: float = 1e-6,
        max_lambda: float = 1e6,
        alpha_init: float = 1.0,
        target_entropy: float | str = "auto",
        action_spec: TensorSpec | None = None,
        reward_scale: float = 0.1,
        loss_function: str = "l2",
        num_qvalue_nets: int = 2,
        reduction: str | None = "mean",
    ) -> None:
        _check_arguments(kl_constraint=kl_constraint, lambda_init=lambda_init, min_lambda=min_lambda,
                         max_lambda=max_lambda, alpha_init=alpha_init, reward_scale=reward_scale,
                         loss_function=loss_function, num_qvalue_nets=num_qvalue_nets)
        super().__init__()
        self.encoder = encoder
        self.predictor = predictor
        self.policy = policy
        self._set_twin_critic(qvalue_network, num_qvalue_nets)

        self.kl_constraint = float(kl_constraint)
        self.reward_scale = float(reward_scale)
        self.loss_function = loss_function
        self.reduction = reduction
        self.min_log_lambda = math.log(min_lambda)
        self.max_log_lambda = math.log(max_lambda)
        device = next(encoder.parameters()).device
        self.log_alpha = nn.Parameter(torch.tensor(math.log(alpha_init), device=device))
        self.log_lambda = nn.Parameter(torch.tensor(math.log(lambda_init), device=device))
        entropy = resolve_target_entropy(
            target_entropy, action_spec, self.policy, self.tensor_keys.action
        )
        # TF-Agents' SacAgent defaults to -dim(A) / 2, half the shared "auto" (-dim(A)).
        if target_entropy == "auto":
            entropy /= 2
        self.register_buffer("target_entropy", torch.tensor(entropy, device=device))

    # ------------------------------------------------------------------------------ keys
    @property
    def _observation_keys(self) -> list[NestedKey]:
        return [*self.encoder.in_keys, *self._critic_observation_keys]

    @property
    def _output_keys(self) -> list[str]:
        return [*self.loss_keys, "kl", "lambda", "alpha", "entropy"]

    # ------------------------------------------------------------------------ parameters
    @property
    def alpha(self) -> Tensor:
        """The entropy temperature alpha (detached)."""
        return self.log_alpha.detach().exp()

    @property
    def kl_lambda(self) -> Tensor:
        """The KL multiplier lambda (detached), within ``[min_lambda, max_lambda]``."""
        return self.log_lambda.detach().clamp(self.min_log_lambda, self.max_log_lambda).exp()

    @torch.no_grad()
    def clip_lambda_(self) -> None:
        """Projects ``log_lambda`` into its bounds in place; ``forward`` calls it first.

        The original clips the variable right after each dual step; clipping the parameter
        (not only its value in the loss) lets the next step move it back at once.
        """
        self.log_lambda.clamp_(self.min_log_lambda, self.max_log_lambda)

    def parameter_groups(self) -> dict[str, list[nn.Parameter]]:
        """The parameters each loss key trains, for one optimizer per key.

        ``loss_actor`` trains the encoder, the predictor and the policy (in the original they
        are the actor network's variables and share its optimizer).
        """
        actor = {
            id(p): p
            for module in (self.encoder, self.predictor, self.policy)
            for p in module.parameters()
        }
        return {
            "loss_qvalue": list(self.qvalue_network_params.values(True, True)),
            "loss_actor": list(actor.values()),
            "loss_alpha": [self.log_alpha],
            "loss_lambda": [self.log_lambda],
        }

    # ------------------------------------------------------------------------------ loss
    @dispatch
    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        """Computes every loss key and diagnostic of a ``[B]`` (or ``[B, 1]``) batch."""
        batch = self._transitions(tensordict)
        self.clip_lambda_()
        alpha, kl_lambda = self.alpha, self.kl_lambda
        samples = self._sample(batch)
        prior_loc, prior_scale = self.predictor.distribution_params(
            samples.z.detach(), batch.get(self.tensor_keys.action)
        )
        kl = normal_kl(samples.next_loc, samples.next_scale, prior_loc, prior_scale)
        kl_value = kl.detach()
        losses = {
            "loss_qvalue": self._qvalue_loss(batch, samples, kl_value, alpha, kl_lambda),
            "loss_actor": self._actor_loss(batch, samples, kl, alpha, kl_lambda),
            "loss_alpha": -self.log_alpha * (samples.log_prob.detach() + self.target_entropy),
            "loss_lambda": -self.log_lambda * (kl_value - self.kl_constraint),
        }
        diagnostics = {"kl": kl_value, "entropy": -samples.log_prob.detach()}
        return self._reduce_outputs(losses, diagnostics, {"lambda": kl_lambda, "alpha": alpha})

    def _transitions(self, tensordict: TensorDictBase) -> TensorDictBase:
        """The batch as ``[B]`` transitions: a ``[B, 1]`` slice holds one real step, its first."""
        if tensordict.batch_dims == 2 and tensordict.batch_size[-1] == 1:
            tensordict = tensordict[:, 0]
        elif tensordict.batch_dims != 1:
            raise ValueError(
                "RPCLoss trains single transitions: it takes a [B] batch or [B, 1] slices "
                f"(history_length=1), got batch_size={list(tensordict.batch_size)}."
            )
        self._check_keys(tensordict)
        return tensordict

    def _sample(self, batch: TensorDictBase) -> _Samples:
        r"""One encoder call on :math:`[s_t, s_{t+1}]`, one policy call on three latents.

        :math:`z_t` and two independent :math:`z_{t+1}` are reparameterised draws; the policy
        acts on each (the temperature's, the TD target's and the actor's action).
        """
        key = self.encoder.in_keys[0]
        observations = torch.stack([batch.get(key), batch.get(next_key(key))])
        loc, scale = self.encoder.distribution_params(observations)
        loc3, scale3 = torch.cat([loc, loc[1:]]), torch.cat([scale, scale[1:]])
        z = loc3 + scale3 * torch.randn_like(loc3)
        latents = TensorDict({self.policy.in_keys[0]: z}, z.shape[:-1])
        with set_exploration_type(ExplorationType.RANDOM):
            actions, log_probs = compute_rsample_log_prob(self.policy.get_dist(latents))
        return _Samples(
            next_loc=loc[1],
            next_scale=scale[1],
            z=z[0],
            log_prob=log_probs[0],
            target_action=actions[1],
            target_log_prob=log_probs[1],
            actor_action=actions[2],
            actor_log_prob=log_probs[2],
        )

    def _q_values(
        self, observations: TensorDictBase, action: Tensor, params: TensorDictBase
    ) -> Tensor:
        """``[num_qvalue_nets, B]`` Q-values of ``action`` with each critic's ``params``."""
        inputs = observations.select(*self._critic_observation_keys).clone(False)
        inputs.set(self.tensor_keys.action, action)
        values = self._vmap_qvalue(inputs, params).get(self.tensor_keys.state_action_value)
        return values.squeeze(-1)

    def _qvalue_loss(
        self, batch: TensorDictBase, samples: _Samples, kl: Tensor, alpha: Tensor, kl_lambda: Tensor
    ) -> Tensor:
        r""":math:`\tfrac12 \sum_i \ell(Q_i(s_t, a_t), y)`, ``[B]``; ``kl`` is detached."""
        shape = batch.batch_size
        next_batch = batch.get("next")
        with torch.no_grad():
            next_q = self._q_values(
                next_batch, samples.target_action.detach(), self.target_qvalue_network_params
            )
            next_value = next_q.min(0).values - alpha * samples.target_log_prob.detach()
            reward = batch.get(next_key(self.tensor_keys.reward)).reshape(shape)
            regularised = self.reward_scale * (reward - kl_lambda * kl)
            target = self._td0_target(
                regularised,
                next_batch.get(self.tensor_keys.terminated),
                next_value,
                done=next_batch.get(self.tensor_keys.done),
            )
        q_value = self._q_values(
            batch, batch.get(self.tensor_keys.action), self.qvalue_network_params
        )
        loss = distance_loss(q_value, target.expand_as(q_value), loss_function=self.loss_function)
        return 0.5 * loss.sum(0)

    def _actor_loss(
        self, batch: TensorDictBase, samples: _Samples, kl: Tensor, alpha: Tensor, kl_lambda: Tensor
    ) -> Tensor:
        r""":math:`\alpha \log\pi(\tilde a' \mid s_{t+1}) - \min_i Q_i(s_{t+1}, \tilde a')
        + \lambda\,\mathrm{KL}_t`, ``[B]``, the critic's parameters frozen."""
        next_q = self._q_values(
            batch.get("next"), samples.actor_action, self.qvalue_network_params.detach()
        )
        return alpha * samples.actor_log_prob - next_q.min(0).values + kl_lambda * kl


def _check_arguments(
    *,
    kl_constraint: float,
    lambda_init: float,
    min_lambda: float,
    max_lambda: float,
    alpha_init: float,
    reward_scale: float,
    loss_function: str,
    num_qvalue_nets: int,
) -> None:
    if not (math.isfinite(kl_constraint) and kl_constraint >= 0):
        raise ValueError(f"kl_constraint (nats) must be finite and >= 0, got {kl_constraint!r}.")
    if not 0 < min_lambda <= lambda_init <= max_lambda:
        raise ValueError(
            "lambda is learned as log lambda within its clip: it needs "
            f"0 < min_lambda <= lambda_init <= max_lambda, got min_lambda={min_lambda!r}, "
            f"lambda_init={lambda_init!r}, max_lambda={max_lambda!r}."
        )
    if not alpha_init > 0:
        raise ValueError(
            f"alpha_init must be > 0 (alpha is learned as log alpha), got {alpha_init!r}."
        )
    if not reward_scale > 0:
        raise ValueError(f"reward_scale must be > 0, got {reward_scale!r}.")
    if loss_function not in _LOSS_FUNCTIONS:
        raise ValueError(f"loss_function must be one of {_LOSS_FUNCTIONS}, got {loss_function!r}.")
    if (
        isinstance(num_qvalue_nets, bool)
        or not isinstance(num_qvalue_nets, int)
        or num_qvalue_nets < 1
    ):
        raise ValueError(f"num_qvalue_nets must be an integer >= 1, got {num_qvalue_nets!r}.")
