r"""``SPACLoss``: SPAC, SAC towards a learned autoregressive prior on action sequences.

Saanum et al., NeurIPS 2023, "Reinforcement learning with simple sequence priors"; the
reference is ``SPAC`` in ``models/sac.py`` of ``tankred-saanum/simple_priors``.
"""

from __future__ import annotations

from typing import Any

import torch
from tensordict.nn import TensorDictModule
from torch import Tensor, nn
from torchrl.modules import ProbabilisticActor, TanhNormal

from torchrl_mtc.objectives.sequence_priors import (
    ActionSequenceTransformer,
    PolicySamples,
    PriorScores,
    SequencePriorSACLoss,
)


class SPACLoss(SequencePriorSACLoss):
    r"""SPAC: SAC with the KL to a causal-transformer prior on actions in place of the entropy.

    The prior :math:`p_\psi(a \mid a_{1:n})` is a tanh-Gaussian on the policy's action bounds
    whose pre-tanh Gaussian
    :class:`~torchrl_mtc.objectives.sequence_priors.ActionSequenceTransformer` predicts from
    the past actions. With C drawn in ``[min_chunk_length, history_length)`` per call (5 and 20
    in the reference) and the notation of :class:`SequencePriorSACLoss`:

    .. math::

        y &= r_t + \gamma (1 - d_t) \left[\min_i \bar Q_i(s_{t+1}, a')
             - \alpha \left(\log\pi(a' \mid s_{t+1})
             - \log p_\psi(a' \mid a_{t-C+1:t})\right)\right] \\
        \mathcal L_Q &= \textstyle\sum_i \ell(Q_i(s_t, a_t), y) \\
        \mathcal L_\pi &= \alpha \left(\log\pi(\tilde a_t \mid s_t)
             - \log p_{\mathrm{sg}(\psi)}(\tilde a_t \mid a_{t-C+1:t-1})\right)
             - \min_i Q_i(s_t, \tilde a_t) \\
        \mathcal L_p &= -\log p_\psi(\mathrm{sg}(\tilde a_t) \mid a_{t-C+1:t-1}) \\
        \mathcal L_\alpha &= -\log\alpha \left(\mathrm{sg}(\log\pi(\tilde a_t \mid s_t))
             + \bar{\mathcal H}\right)

    ``loss_actor`` carries the prior's gradient into the policy through the reparameterised
    :math:`\tilde a_t` (the prior frozen); ``loss_prior`` fits the prior to the policy's fresh
    actions by maximum likelihood (the policy untouched). The reference minimises one actor loss
    :math:`\alpha(\log\pi - \log p_\psi) - Q` over the policy and the prior with the actor's
    optimiser: its gradient is ``loss_actor``'s for the policy and :math:`\alpha` times
    ``loss_prior``'s for the prior, the same Adam step for a fixed :math:`\alpha` (up to Adam's
    :math:`\epsilon`) when the prior's parameters join the actor's optimiser. The prior sees the
    target's action :math:`a'` without gradient. Output keys: ``loss_qvalue``, ``loss_actor``,
    ``loss_prior``, ``loss_alpha``, ``alpha``, ``entropy``, ``chunk_length`` and
    ``prior_log_prob`` (:math:`\log p_\psi(\tilde a_t \mid a_{t-C+1:t-1})`).

    Args:
        actor_network: the tanh-Gaussian actor on the observation; the prior uses the bounds of
            its distribution (``low`` / ``high``).
        qvalue_network: Q(s, a), twinned.
        prior: the sequence model; its ``max_length`` must be at least ``history_length - 1``.

    Keyword Args:
        history_length (int): H, the slice length; C is drawn in ``[min_chunk_length, H)``.
            Default 20 (the reference's ``chunk_length``).
        min_chunk_length (int): the shortest chunk. Default 5 (the reference's).
        **kwargs: the other keyword arguments of :class:`SequencePriorSACLoss`
            (``num_qvalue_nets``, ``loss_function``, ``alpha_init``, ``fixed_alpha``,
            ``target_entropy``, ``action_spec``, ``reduction``, ``generator``).

    Examples:
        >>> import torch
        >>> from tensordict import TensorDict
        >>> from torchrl.data import Bounded
        >>> from torchrl_mtc.modules import make_critic, make_policy
        >>> spec = Bounded(-1.0, 1.0, shape=(2,))
        >>> actor = make_policy(5, spec, (32, 32), z_key="observation")
        >>> prior = ActionSequenceTransformer(2, embedding_dim=8, num_heads=2, hidden_dim=16,
        ...                                   max_length=9)
        >>> loss = SPACLoss(actor, make_critic(5, 2, (32, 32)), prior, history_length=10)
        >>> B, H = 8, 10
        >>> batch = TensorDict({
        ...     "observation": torch.randn(B, H, 5),
        ...     "action": torch.rand(B, H, 2) * 2 - 1,
        ...     "next": {"observation": torch.randn(B, H, 5), "reward": torch.randn(B, H, 1),
        ...              "done": torch.zeros(B, H, 1, dtype=torch.bool),
        ...              "terminated": torch.zeros(B, H, 1, dtype=torch.bool)},
        ... }, [B, H])
        >>> out = loss(batch)
        >>> sum(out[key] for key in loss.loss_keys).backward()
        >>> sorted(loss.loss_keys)
        ['loss_actor', 'loss_alpha', 'loss_prior', 'loss_qvalue']
    """

    prior_loss_keys = ("loss_prior",)
    prior_diagnostic_keys = ("prior_log_prob",)

    def __init__(
        self,
        actor_network: ProbabilisticActor,
        qvalue_network: TensorDictModule,
        prior: ActionSequenceTransformer,
        *,
        history_length: int = 20,
        min_chunk_length: int = 5,
        **kwargs: Any,
    ) -> None:
        if prior.max_length < history_length - 1:
            raise ValueError(
                f"the prior reads at most max_length={prior.max_length} actions, but chunks of "
                f"history_length - 1 = {history_length - 1} can be drawn; build it with "
                f"max_length >= {history_length - 1}."
            )
        super().__init__(
            actor_network,
            qvalue_network,
            history_length=history_length,
            min_chunk_length=min_chunk_length,
            **kwargs,
        )
        self.prior = prior

    def _prior_parameter_groups(self) -> dict[str, list[nn.Parameter]]:
        return {"loss_prior": list(self.prior.parameters())}

    def _prior_scores(self, chunk: Tensor, lengths: Tensor, samples: PolicySamples) -> PriorScores:
        r""":math:`\log p_\psi` of :math:`a'` and :math:`\tilde a_t`, and the prior's fit.

        One transformer pass over the chunk is read after :math:`a_{t-1}` (the prior of
        :math:`\tilde a_t`) and after :math:`a_t` (that of :math:`a'`).
        """
        loc, scale = self.prior.next_action_params(chunk, torch.stack([lengths - 1, lengths], -1))
        distribution = samples.distribution
        low, high = getattr(distribution, "low", None), getattr(distribution, "high", None)
        if low is None or high is None:
            raise TypeError(
                f"SPACLoss needs a tanh-Gaussian actor whose distribution has low and high "
                f"bounds, got {type(distribution).__name__}."
            )

        def log_prior(index: int, action: Tensor, detach_prior: bool) -> Tensor:
            mean, std = loc[:, index], scale[:, index]
            if detach_prior:
                mean, std = mean.detach(), std.detach()
            return TanhNormal(mean, std, low=low, high=high).log_prob(action)

        fresh_log_prior = log_prior(0, samples.fresh_action, detach_prior=True)
        with torch.no_grad():
            next_log_prior = log_prior(1, samples.next_action, detach_prior=True)
        return PriorScores(
            next_score=next_log_prior,
            fresh_score=fresh_log_prior,
            losses={"loss_prior": -log_prior(0, samples.fresh_action.detach(), detach_prior=False)},
            diagnostics={"prior_log_prob": fresh_log_prior.detach()},
        )
