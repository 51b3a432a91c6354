r"""``LZSACLoss``: LZ-SAC, SAC with an LZ4 compression prior on action sequences.

Saanum et al., NeurIPS 2023, "Reinforcement learning with simple sequence priors"; the
reference is ``LZSAC`` in ``models/sac.py`` of ``tankred-saanum/simple_priors``.
"""

from __future__ import annotations

from typing import Any

import torch
from tensordict.nn import TensorDictModule
from torch import Tensor
from torchrl.modules import ProbabilisticActor

from torchrl_mtc.objectives.sequence_priors import (
    PolicySamples,
    PriorScores,
    SequencePriorSACLoss,
    lz4_compression_bonus,
)


class LZSACLoss(SequencePriorSACLoss):
    r"""LZ-SAC: SAC whose entropy term also rewards actions that LZ4 compresses with the past.

    The prior's score is the compression bonus (:func:`lz4_compression_bonus`)

    .. math::

        b(a \mid a_{1:n}) = |C(q(a_{1:n}))| - |C(q(a_{1:n}) \oplus q(a))|,
        \qquad q(x) = \lfloor 100\, x \rfloor \text{ (float32 bytes)},

    :math:`|C(\cdot)|` the length in bytes of the ``lz4.frame`` code. With C drawn in
    ``[min_chunk_length, history_length)`` per call (3 and 50 in the reference) and the
    notation of :class:`SequencePriorSACLoss`:

    .. math::

        y &= r_t + \gamma (1 - d_t) \left[\min_i \bar Q_i(s_{t+1}, a')
             - \alpha \log\pi(a' \mid s_{t+1}) + \alpha\, b(a' \mid a_{t-C+1:t})\right] \\
        \mathcal L_Q &= \textstyle\sum_i \ell(Q_i(s_t, a_t), y) \\
        \mathcal L_\pi &= \alpha \log\pi(\tilde a_t \mid s_t)
             - \alpha\, b(\tilde a_t \mid a_{t-C+1:t-1}) - \min_i Q_i(s_t, \tilde a_t) \\
        \mathcal L_\alpha &= -\log\alpha \left(\mathrm{sg}(\log\pi(\tilde a_t \mid s_t))
             + \bar{\mathcal H}\right)

    The bonus is computed on the CPU from quantised actions and has no gradient: in
    ``loss_actor`` it shifts the value, not the gradient (as in the reference, whose
    ``get_encoding_cost`` detaches the actions). The policy is drawn to compressible actions
    through the critic, which learns the bonus-augmented soft value. One :math:`\alpha` weighs
    the entropy and the bonus; ``loss_alpha`` tunes it on the entropy alone (see
    ``docs/baselines.md``). Output keys: ``loss_qvalue``, ``loss_actor``, ``loss_alpha``,
    ``alpha``, ``entropy``, ``chunk_length`` and ``lz_bonus``
    (:math:`b(\tilde a_t \mid a_{t-C+1:t-1})`).

    Args:
        actor_network: the tanh-Gaussian actor on the observation.
        qvalue_network: Q(s, a), twinned.

    Keyword Args:
        history_length (int): H, the slice length; C is drawn in ``[min_chunk_length, H)``.
            Default 50 (the reference's ``chunk_length``).
        min_chunk_length (int): the shortest chunk. Default 3 (the reference's).
        resolution (float): the quantisation of the actions. Default 100 (the reference's).
        **kwargs: the other keyword arguments of :class:`SequencePriorSACLoss`
            (``num_qvalue_nets``, ``loss_function``, ``alpha_init``, ``fixed_alpha``,
            ``target_entropy``, ``action_spec``, ``reduction``, ``generator``).

    Examples:
        >>> import torch
        >>> from tensordict import TensorDict
        >>> from torchrl.data import Bounded
        >>> from torchrl.objectives import SoftUpdate
        >>> from torchrl_mtc.modules import make_critic, make_policy
        >>> spec = Bounded(-1.0, 1.0, shape=(2,))
        >>> actor = make_policy(5, spec, (32, 32), z_key="observation")
        >>> loss = LZSACLoss(actor, make_critic(5, 2, (32, 32)), history_length=10)
        >>> loss = loss.make_value_estimator(gamma=0.99)
        >>> B, H = 8, 10
        >>> batch = TensorDict({
        ...     "observation": torch.randn(B, H, 5),
        ...     "action": torch.rand(B, H, 2) * 2 - 1,
        ...     "next": {"observation": torch.randn(B, H, 5), "reward": torch.randn(B, H, 1),
        ...              "done": torch.zeros(B, H, 1, dtype=torch.bool),
        ...              "terminated": torch.zeros(B, H, 1, dtype=torch.bool)},
        ...     # row b has b + 1 real steps, right-padded
        ...     "collector": {"mask": torch.arange(H) < torch.arange(1, B + 1)[:, None]},
        ... }, [B, H])
        >>> out = loss(batch)
        >>> sum(out[key] for key in loss.loss_keys).backward()
        >>> SoftUpdate(loss, tau=0.01).step()
        >>> sorted(loss.loss_keys)
        ['loss_actor', 'loss_alpha', 'loss_qvalue']
        >>> bool(out["lz_bonus"] <= 0)
        True
    """

    prior_diagnostic_keys = ("lz_bonus",)

    def __init__(
        self,
        actor_network: ProbabilisticActor,
        qvalue_network: TensorDictModule,
        *,
        history_length: int = 50,
        min_chunk_length: int = 3,
        resolution: float = 100.0,
        **kwargs: Any,
    ) -> None:
        if not resolution > 0:
            raise ValueError(f"resolution must be > 0, got {resolution!r}.")
        super().__init__(
            actor_network,
            qvalue_network,
            history_length=history_length,
            min_chunk_length=min_chunk_length,
            **kwargs,
        )
        self.resolution = float(resolution)

    def _prior_scores(self, chunk: Tensor, lengths: Tensor, samples: PolicySamples) -> PriorScores:
        r""":math:`b(a' \mid a_{t-C+1:t})` and :math:`b(\tilde a_t \mid a_{t-C+1:t-1})`."""
        with torch.no_grad():
            next_bonus = lz4_compression_bonus(
                chunk, lengths, samples.next_action, resolution=self.resolution
            )
            fresh_bonus = lz4_compression_bonus(
                chunk, lengths - 1, samples.fresh_action, resolution=self.resolution
            )
        return PriorScores(
            next_score=next_bonus, fresh_score=fresh_bonus, diagnostics={"lz_bonus": fresh_bonus}
        )
