r"""SAC with a sequence prior on actions (Saanum et al., NeurIPS 2023), shared by LZ-SAC and SPAC.

"Reinforcement learning with simple sequence priors" regularises a SAC policy towards actions
that a *sequence prior* finds likely given the actions taken just before. Both of its agents
replace the entropy term :math:`-\log\pi(a \mid s)` of SAC by
:math:`-(\log\pi(a \mid s) - r(a \mid a_{\text{past}}))`, where :math:`r` is the prior's score:

* LZ-SAC (:class:`~torchrl_mtc.objectives.lz_sac.LZSACLoss`): :math:`r` is
  :func:`lz4_compression_bonus`, minus the number of bytes the action adds to the LZ4 code of
  the past actions;
* SPAC (:class:`~torchrl_mtc.objectives.spac.SPACLoss`): :math:`r` is the log-density of the
  action under :class:`ActionSequenceTransformer`, a causal transformer fitted to the policy.

This module holds the two priors and :class:`SequencePriorSACLoss`, the loss both share. What
was checked against the authors' code (``tankred-saanum/simple_priors``) is in
``docs/baselines.md``.
"""

from __future__ import annotations

import abc
import math
from dataclasses import dataclass, field

import lz4.frame
import numpy as np
import torch
from tensordict import TensorDictBase, TensorDictParams
from tensordict.nn import TensorDictModule, dispatch
from tensordict.utils import NestedKey, unravel_key
from torch import Tensor, nn
from torchrl.data import TensorSpec
from torchrl.envs.utils import ExplorationType, set_exploration_type
from torchrl.modules import ProbabilisticActor
from torchrl.objectives.sac import compute_rsample_log_prob
from torchrl.objectives.utils import (
    distance_loss,
)

from torchrl_mtc._validation import check_positive_int, check_positive_ints
from torchrl_mtc.modules._layers import clamped_log_std, mlp
from torchrl_mtc.objectives._common import (
    AbstractLossMeta,
    PolicySamples,
    SliceLoss,
    SliceLossKeys,
    next_key,
    resolve_target_entropy,
)

_LOSS_FUNCTIONS = ("l1", "l2", "smooth_l1")


# ----------------------------------------------------------------------------- the LZ4 prior
def quantize_actions(actions: Tensor, resolution: float = 100.0) -> np.ndarray:
    r"""The symbols LZ-SAC compresses: :math:`\lfloor \text{resolution} \cdot a \rfloor` in float32.

    Computed as the reference does, ``(a * resolution).floor()`` on a float32 tensor, and
    returned as a float32 NumPy array on the CPU: its raw bytes (4 per action entry) are what
    LZ4 compresses.
    """
    return torch.floor(actions.detach().to(torch.float32) * resolution).cpu().numpy()


def lz4_compression_bonus(
    history: Tensor, lengths: Tensor, action: Tensor, *, resolution: float = 100.0
) -> Tensor:
    r"""LZ-SAC's prior score: the bytes LZ4 saves on ``action`` given the past actions.

    With :math:`q(x) = \lfloor \text{resolution} \cdot x \rfloor` (:func:`quantize_actions`),
    :math:`\oplus` the concatenation of the float32 bytes and :math:`|C(\cdot)|` the length in
    bytes of an ``lz4.frame`` code (default settings):

    .. math::

        b(a \mid a_{1:n}) = |C(q(a_{1:n}))| - |C(q(a_{1:n}) \oplus q(a))|

    It is usually negative (appending an action lengthens the code) and the higher, the more
    an action repeats patterns of the history. It carries no gradient.

    Args:
        history: ``[B, C, A]`` past actions; the first ``lengths[b]`` of row ``b`` are read, in
            order, oldest first.
        lengths: ``[B]`` integer number of past actions of each row, in ``[0, C]``; with 0 the
            code of the empty history is compared with the code of ``action`` alone.
        action: ``[B, A]`` the action scored.

    Keyword Args:
        resolution (float): the quantisation, 100 in the paper.

    Returns:
        ``[B]`` float32 bonuses, on ``action``'s device.

    Examples:
        >>> import torch
        >>> history = torch.full((2, 8, 2), 0.5)
        >>> action = torch.tensor([[0.5, 0.5], [-0.93, 0.2]])
        >>> bonus = lz4_compression_bonus(history, torch.tensor([8, 8]), action)
        >>> bool(bonus[0] > bonus[1])  # repeating the history compresses better
        True
    """
    if history.ndim != 3 or lengths.shape != history.shape[:1] or action.ndim != 2:
        raise ValueError(
            f"expected history [B, C, A], lengths [B] and action [B, A]; got history "
            f"{list(history.shape)}, lengths {list(lengths.shape)}, action {list(action.shape)}."
        )
    past, new = quantize_actions(history, resolution), quantize_actions(action, resolution)
    bonuses = []
    for row, length in enumerate(lengths.tolist()):
        code = past[row, :length].tobytes()
        extended = code + new[row].tobytes()
        bonuses.append(len(lz4.frame.compress(code)) - len(lz4.frame.compress(extended)))
    return torch.tensor(bonuses, dtype=torch.float32, device=action.device)


# ------------------------------------------------------------------------ the transformer prior
class ActionSequenceTransformer(nn.Module):
    r"""SPAC's sequence prior :math:`p_\psi(a_{k+1} \mid a_{1:k})`, a causal transformer on actions.

    The architecture of the reference's ``ContinuousActionTransformer``
    (``models/SequenceModel.py``, ``models/Transformer.py``): each action is embedded by an MLP
    :math:`A \to` ``hidden_dim`` :math:`\to` ``embedding_dim`` (ReLU), scaled by
    :math:`\sqrt{\text{embedding\_dim}}` and added to sinusoidal position encodings (position 0
    is the oldest action); ``num_layers`` post-norm ``nn.TransformerEncoderLayer`` s
    (``num_heads`` heads, feed-forward width ``hidden_dim``, ReLU, ``dropout``) run under a
    causal mask; two linear heads read the output at position k and give the ``loc`` and
    log-std of a Gaussian over the *pre-tanh* action :math:`a_{k+1}`. The log-std is clamped to
    [-10, 2] (the reference leaves it unbounded). With no past action the prediction is the
    learned ``initial_loc`` / ``initial_log_std`` (the reference's ``prior_mu`` /
    ``prior_logstd``, initialised at 0 here).

    Args:
        action_dim: the size of an action.

    Keyword Args:
        embedding_dim (int): the transformer width. Default 30.
        num_heads (int): attention heads; must divide ``embedding_dim``. Default 5.
        num_layers (int): encoder layers. Default 2.
        hidden_dim (int): the action MLP's hidden width and the feed-forward width. Default 256.
        max_length (int): the longest history it reads. Default 20.
        dropout (float): dropout of the encoder layers (PyTorch's default, as in the reference).
            Default 0.1.

    Examples:
        >>> import torch
        >>> prior = ActionSequenceTransformer(2, embedding_dim=8, num_heads=2, hidden_dim=16)
        >>> history = torch.rand(4, 5, 2) * 2 - 1
        >>> loc, scale = prior.next_action_params(history, torch.tensor([5, 3, 1, 0]))
        >>> loc.shape, bool((scale > 0).all())
        (torch.Size([4, 2]), True)
    """

    def __init__(
        self,
        action_dim: int,
        *,
        embedding_dim: int = 30,
        num_heads: int = 5,
        num_layers: int = 2,
        hidden_dim: int = 256,
        max_length: int = 20,
        dropout: float = 0.1,
    ) -> None:
        check_positive_ints(action_dim=action_dim, embedding_dim=embedding_dim, num_heads=num_heads,
                            num_layers=num_layers, hidden_dim=hidden_dim, max_length=max_length)
        if embedding_dim % num_heads:
            raise ValueError(
                f"num_heads={num_heads} must divide embedding_dim={embedding_dim} (the "
                "reference's default, 6 heads on 10 features, cannot be built)."
            )
        if not 0.0 <= dropout < 1.0:
            raise ValueError(f"dropout must lie in [0, 1), got {dropout!r}.")
        super().__init__()
        self.action_dim = action_dim
        self.embedding_dim = embedding_dim
        self.max_length = max_length
        self.embed = mlp(action_dim, embedding_dim, (hidden_dim,))
        self.register_buffer("position", _sinusoidal_positions(max_length, embedding_dim))
        layer = nn.TransformerEncoderLayer(
            embedding_dim, num_heads, hidden_dim, dropout=dropout, batch_first=True
        )
        self.encoder = nn.TransformerEncoder(layer, num_layers, enable_nested_tensor=False)
        self.loc = nn.Linear(embedding_dim, action_dim)
        self.log_std = nn.Linear(embedding_dim, action_dim)
        self.initial_loc = nn.Parameter(torch.zeros(action_dim))
        self.initial_log_std = nn.Parameter(torch.zeros(action_dim))

    def forward(self, actions: Tensor) -> tuple[Tensor, Tensor]:
        """``(loc, scale)`` ``[B, C, A]`` of the next action after each prefix of ``actions``.

        Output k has read ``actions[:, : k + 1]`` and nothing after (causal mask): entries after
        the prefix a caller reads need not be real actions, but must be finite.
        """
        if actions.ndim != 3 or actions.shape[-1] != self.action_dim:
            raise ValueError(
                f"expected actions [B, C, {self.action_dim}], got {list(actions.shape)}."
            )
        length = actions.shape[1]
        if not 1 <= length <= self.max_length:
            raise ValueError(
                f"the prior reads 1 to max_length={self.max_length} actions, got {length}."
            )
        features = self.embed(actions) * math.sqrt(self.embedding_dim) + self.position[:length]
        causal = nn.Transformer.generate_square_subsequent_mask(
            length, device=actions.device, dtype=features.dtype
        )
        hidden = self.encoder(features, mask=causal, is_causal=True)
        return self.loc(hidden), clamped_log_std(self.log_std(hidden)).exp()

    def next_action_params(self, history: Tensor, lengths: Tensor) -> tuple[Tensor, Tensor]:
        """``(loc, scale)`` of the action that follows the first ``lengths`` actions of each row.

        One pass over ``history`` (``[B, C, A]``, oldest first) serves every read position:
        ``lengths`` is ``[B]`` or ``[B, K]`` (integers in ``[0, C]``) and the outputs are
        ``[B, A]`` or ``[B, K, A]``; a length of 0 reads the initial parameters.
        """
        loc, scale = self(history)
        index = (lengths - 1).clamp_min(0)
        rows = torch.arange(history.shape[0], device=history.device)
        rows = rows.reshape(-1, *(1,) * (lengths.ndim - 1))
        empty = (lengths == 0).unsqueeze(-1)
        initial_scale = clamped_log_std(self.initial_log_std).exp()
        return (
            torch.where(empty, self.initial_loc, loc[rows, index]),
            torch.where(empty, initial_scale, scale[rows, index]),
        )


def _sinusoidal_positions(length: int, width: int) -> Tensor:
    """``[length, width]`` sine (even features) and cosine (odd features) position encodings."""
    position = torch.arange(length, dtype=torch.float32).unsqueeze(-1)
    frequency = torch.exp(torch.arange(0, width, 2) * (-math.log(10000.0) / width))
    encoding = torch.zeros(length, width)
    encoding[:, 0::2] = torch.sin(position * frequency)
    encoding[:, 1::2] = torch.cos(position * frequency[: width // 2])
    return encoding


# ------------------------------------------------------------------------------ the loss
@dataclass
class PriorScores:
    r"""A sequence prior's score :math:`r` of the two sampled actions, and its own losses.

    Attributes:
        next_score: :math:`r(a' \mid a_{t-C+1:t})`, no gradient, ``[B]``.
        fresh_score: :math:`r(\tilde a_t \mid a_{t-C+1:t-1})`, ``[B]``, with the gradient
            ``loss_actor`` may carry into :math:`\tilde a_t` (none into the prior).
        losses: the loss keys that train the prior, ``[B]`` each.
        diagnostics: detached per-row values to report, ``[B]`` each.
    """

    next_score: Tensor
    fresh_score: Tensor
    losses: dict[str, Tensor] = field(default_factory=dict)
    diagnostics: dict[str, Tensor] = field(default_factory=dict)


class SequencePriorSACLoss(SliceLoss, metaclass=AbstractLossMeta):
    r"""SAC on ``[B, H]`` history slices, with a sequence prior in place of the entropy term.

    Each row of the batch trains one transition, its last real step t (the last ``True`` of
    ``("collector", "mask")``, or step H - 1 without a mask); the actions stored before it in
    the row are its past actions. Every call draws one chunk length
    :math:`C \sim \mathcal U\{c_{\min}, \dots, H - 1\}` (``torch.randint(min_chunk_length,
    history_length)`` with ``generator``) and gives the prior, for each row, the last C stored
    actions up to and including :math:`a_t` (fewer at the start of an episode). With
    :math:`\tilde a_t \sim \pi(\cdot \mid s_t)` and :math:`a' \sim \pi(\cdot \mid s_{t+1})`
    fresh reparameterised samples and :math:`r` the prior's score (:meth:`_prior_scores`):

    .. math::

        y &= r_t + \gamma (1 - d_t) \left[\min_i \bar Q_i(s_{t+1}, a')
             - \alpha \left(\log\pi(a' \mid s_{t+1}) - r(a' \mid a_{t-C+1:t})\right)\right] \\
        \mathcal L_Q &= \textstyle\sum_i \ell(Q_i(s_t, a_t), y) \\
        \mathcal L_\pi &= \alpha \left(\log\pi(\tilde a_t \mid s_t)
             - r(\tilde a_t \mid a_{t-C+1:t-1})\right) - \min_i Q_i(s_t, \tilde a_t) \\
        \mathcal L_\alpha &= -\log\alpha \left(\mathrm{sg}(\log\pi(\tilde a_t \mid s_t))
             + \bar{\mathcal H}\right)

    :math:`\bar Q_i` are the target critics (``target_qvalue_network_params``, updated by
    ``SoftUpdate``); the target has no gradient and :math:`\mathcal L_\pi` does not train the
    critics (nor the prior). The fresh action's history holds the C - 1 actions before
    :math:`a_t`; the next action's history ends with :math:`a_t`, as in the reference.

    The output keys are ``loss_qvalue`` (critics), ``loss_actor`` (policy), ``loss_alpha``
    (temperature) and the prior's own keys, plus ``alpha``, ``entropy``
    (:math:`-\log\pi(\tilde a_t \mid s_t)`), ``chunk_length`` (C) and the prior's diagnostics.
    ``reduction="mean"`` / ``"sum"`` reduce the losses over the trained rows (diagnostics are
    means); ``"none"`` returns ``[B]`` values, zero on rows without a real step.

    The discount is the TD(0) value estimator's: ``loss.make_value_estimator(gamma=0.99)``.

    Args:
        actor_network: a tanh-Gaussian ``ProbabilisticActor`` on the observation (e.g.
            ``make_policy(obs_dim, spec, hidden, z_key="observation")``).
        qvalue_network: Q(s, a), twinned like in ``SACLoss``; it must write
            ``state_action_value``.

    Keyword Args:
        history_length (int): H, the time dimension of the batch; C is at most H - 1.
        min_chunk_length (int): :math:`c_{\min}`, the shortest chunk, in ``[1, H - 1]``.
        num_qvalue_nets (int): the number of critics. Default 2.
        loss_function (str): the critic's ``"l2"`` (the reference's MSE), ``"l1"`` or
            ``"smooth_l1"``. Default ``"l2"``.
        alpha_init (float): the initial temperature. Default 0.1 (the reference's).
        fixed_alpha (bool): keep alpha at ``alpha_init`` (the reference never steps it).
            Default ``False``.
        target_entropy (float or "auto"): :math:`\bar{\mathcal H}`; "auto" is -dim(A).
        action_spec (TensorSpec, optional): for "auto" when the actor has no spec.
        reduction (str): ``"mean"``, ``"sum"`` or ``"none"``. Default ``"mean"``.
        generator (torch.Generator, optional): draws C; the global torch RNG by default.
    """

    _AcceptedKeys = SliceLossKeys

    default_keys = _AcceptedKeys
    tensor_keys: _AcceptedKeys

    actor_network: ProbabilisticActor
    actor_network_params: TensorDictParams
    target_actor_network_params: TensorDictParams
    qvalue_network: TensorDictModule
    qvalue_network_params: TensorDictParams
    target_qvalue_network_params: TensorDictParams

    #: the loss keys every sequence-prior loss writes; subclasses add ``prior_loss_keys``.
    sac_loss_keys = ("loss_qvalue", "loss_actor", "loss_alpha")
    prior_loss_keys: tuple[str, ...] = ()
    prior_diagnostic_keys: tuple[str, ...] = ()

    def __init__(
        self,
        actor_network: ProbabilisticActor,
        qvalue_network: TensorDictModule,
        *,
        history_length: int,
        min_chunk_length: int,
        num_qvalue_nets: int = 2,
        loss_function: str = "l2",
        alpha_init: float = 0.1,
        fixed_alpha: bool = False,
        target_entropy: float | str = "auto",
        action_spec: TensorSpec | None = None,
        reduction: str | None = "mean",
        generator: torch.Generator | None = None,
    ) -> None:
        check_positive_int("history_length", history_length)
        check_positive_int("min_chunk_length", min_chunk_length)
        if min_chunk_length >= history_length:
            raise ValueError(
                f"min_chunk_length={min_chunk_length} must be below history_length="
                f"{history_length}: the chunk length is drawn from [min_chunk_length, "
                "history_length)."
            )
        check_positive_int("num_qvalue_nets", num_qvalue_nets)
        if loss_function not in _LOSS_FUNCTIONS:
            raise ValueError(
                f"loss_function must be one of {_LOSS_FUNCTIONS}, got {loss_function!r}."
            )
        if alpha_init <= 0:
            raise ValueError(
                f"alpha_init must be > 0 (alpha is kept as log alpha), got {alpha_init!r}."
            )
        super().__init__()
        self.history_length = history_length
        self.min_chunk_length = min_chunk_length
        self.loss_function = loss_function
        self.reduction = reduction
        self.fixed_alpha = fixed_alpha
        self.generator = generator
        self.convert_to_functional(actor_network, "actor_network")
        self._set_twin_critic(qvalue_network, num_qvalue_nets)

        device = next(actor_network.parameters()).device
        log_alpha = torch.tensor(math.log(alpha_init), device=device)
        if fixed_alpha:
            self.register_buffer("log_alpha", log_alpha)
        else:
            self.log_alpha = nn.Parameter(log_alpha)
        entropy = resolve_target_entropy(
            target_entropy, action_spec, self.actor_network, self.tensor_keys.action
        )
        self.register_buffer("target_entropy", torch.tensor(entropy, device=device))

    # ------------------------------------------------------------------ keys
    @property
    def _observation_keys(self) -> list[NestedKey]:
        keys = [*self.actor_network.in_keys, *self.qvalue_network.in_keys]
        return [unravel_key(k) for k in dict.fromkeys(keys) if k != self.tensor_keys.action]

    @property
    def loss_keys(self) -> tuple[str, ...]:
        """The loss entries of the output; each trains the group of :meth:`parameter_groups`."""
        return (*self.sac_loss_keys, *self.prior_loss_keys)

    @property
    def _output_keys(self) -> list[str]:
        return [*self.loss_keys, "alpha", "entropy", "chunk_length", *self.prior_diagnostic_keys]

    # ------------------------------------------------------------ parameters
    @property
    def alpha(self) -> Tensor:
        r"""The temperature :math:`\alpha` (detached)."""
        return self.log_alpha.detach().exp()

    def parameter_groups(self) -> dict[str, list[nn.Parameter]]:
        """The parameters each loss key trains: one optimizer per key, or merge groups.

        ``{key: torch.optim.Adam(params, lr=1e-3) for key, params in
        loss.parameter_groups().items() if params}``.
        """
        return {
            "loss_qvalue": list(self.qvalue_network_params.values(True, True)),
            "loss_actor": list(self.actor_network_params.values(True, True)),
            "loss_alpha": [] if self.fixed_alpha else [self.log_alpha],
            **self._prior_parameter_groups(),
        }

    def _prior_parameter_groups(self) -> dict[str, list[nn.Parameter]]:
        """The parameters of each of ``prior_loss_keys``; none by default."""
        return {}

    # ------------------------------------------------------------ the loss
    slice_length_formula = "history_length"

    @property
    def slice_length(self) -> int:
        """T = H: each slice trains its last real step."""
        return self.history_length

    def draw_chunk_length(self) -> int:
        """C, uniform in ``[min_chunk_length, history_length)``, from ``generator``."""
        draw = torch.randint(
            self.min_chunk_length,
            self.history_length,
            (1,),
            generator=self.generator,
            device=self.generator.device if self.generator is not None else "cpu",
        )
        return int(draw.item())

    @dispatch
    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        """The loss keys and diagnostics of a ``[B, H]`` batch of history slices."""
        tensordict = self._check_batch(tensordict)
        steps, trained = self._trained_steps(tensordict)
        steps, trained = steps.squeeze(-1), None if trained is None else trained.squeeze(-1)
        transition = tensordict[torch.arange(steps.shape[0], device=steps.device), steps]
        chunk_length = self.draw_chunk_length()
        chunk, lengths = _action_chunks(
            tensordict.get(self.tensor_keys.action), steps, chunk_length
        )
        samples = self._sample_actions(transition)
        prior = self._prior_scores(chunk, lengths, samples)
        alpha = self.alpha
        losses = {
            "loss_qvalue": self._qvalue_loss(transition, samples, prior, alpha),
            "loss_actor": self._actor_loss(transition, samples, prior, alpha),
            "loss_alpha": -self.log_alpha * (samples.fresh_log_prob.detach() + self.target_entropy),
            **prior.losses,
        }
        diagnostics = {"entropy": -samples.fresh_log_prob.detach(), **prior.diagnostics}
        constants = {
            "alpha": alpha,
            "chunk_length": torch.tensor(float(chunk_length), device=alpha.device),
        }
        return self._reduce_outputs(losses, diagnostics, constants, trained)

    @abc.abstractmethod
    def _prior_scores(self, chunk: Tensor, lengths: Tensor, samples: PolicySamples) -> PriorScores:
        r"""The prior's :math:`r` of :math:`a'` and :math:`\tilde a_t`; subclasses define it.

        Args:
            chunk: ``[B, C, A]`` the last ``lengths[b]`` stored actions of each row up to and
                including :math:`a_t`, oldest first, zero after them.
            lengths: ``[B]``, in ``[1, C]``: the history of :math:`a'` is
                ``chunk[b, :lengths[b]]``, that of :math:`\tilde a_t` ``chunk[b, :lengths[b] - 1]``.
            samples: the policy's samples.
        """

    def _sample_actions(self, transition: TensorDictBase) -> PolicySamples:
        r""":math:`\tilde a_t \sim \pi(\cdot \mid s_t)` and :math:`a' \sim \pi(\cdot \mid s_{t+1})`.

        One actor call on the stacked observations, both samples reparameterised.
        """
        keys = self.actor_network.in_keys
        observations = torch.stack(
            [transition.select(*keys), transition.get("next").select(*keys)], dim=0
        )
        with (
            set_exploration_type(ExplorationType.RANDOM),
            self.actor_network_params.to_module(self.actor_network),
        ):
            distribution = self.actor_network.get_dist(observations)
            actions, log_probs = compute_rsample_log_prob(distribution)
        fresh_action, next_action = actions.unbind(0)
        fresh_log_prob, next_log_prob = log_probs.unbind(0)
        return PolicySamples(fresh_action, fresh_log_prob, next_action, next_log_prob, distribution)

    def _q_values(
        self, observations: TensorDictBase, action: Tensor, params: TensorDictBase
    ) -> Tensor:
        """``[num_qvalue_nets, B]`` Q-values of ``action`` under each critic's ``params``."""
        inputs = observations.select(*self.qvalue_network.in_keys, strict=False)
        inputs.set(self.tensor_keys.action, action)
        values = self._vmap_qvalue(inputs, params).get(self.tensor_keys.state_action_value)
        return values.squeeze(-1)

    def _qvalue_loss(
        self, transition: TensorDictBase, samples: PolicySamples, prior: PriorScores, alpha: Tensor
    ) -> Tensor:
        r""":math:`\sum_i \ell(Q_i(s_t, a_t), y)`, ``[B]``; the target :math:`y` has no gradient."""
        with torch.no_grad():
            next_q = self._q_values(
                transition.get("next"),
                samples.next_action.detach(),
                self.target_qvalue_network_params,
            )
            regulariser = samples.next_log_prob.detach() - prior.next_score.detach()
            next_value = next_q.min(0).values - alpha * regulariser
            target = self._td0_target(
                transition.get(next_key(self.tensor_keys.reward)).reshape(next_value.shape),
                transition.get(next_key(self.tensor_keys.terminated)),
                next_value,
                done=transition.get(next_key(self.tensor_keys.done)),
            )
        q_value = self._q_values(
            transition, transition.get(self.tensor_keys.action), self.qvalue_network_params
        )
        return distance_loss(q_value, target.expand_as(q_value), self.loss_function).sum(0)

    def _actor_loss(
        self, transition: TensorDictBase, samples: PolicySamples, prior: PriorScores, alpha: Tensor
    ) -> Tensor:
        r""":math:`\alpha(\log\pi(\tilde a_t \mid s_t) - r(\tilde a_t \mid \cdot)) - \min_i Q_i`,
        ``[B]``, with the critics' parameters detached."""
        q_value = self._q_values(
            transition, samples.fresh_action, self.qvalue_network_params.detach()
        )
        return alpha * (samples.fresh_log_prob - prior.fresh_score) - q_value.min(0).values

def _action_chunks(actions: Tensor, steps: Tensor, chunk_length: int) -> tuple[Tensor, Tensor]:
    """The last ``chunk_length`` stored actions up to step ``steps[b]`` of each row.

    Returns ``[B, C, A]`` actions, oldest first and zero after the row's ``lengths[b] =
    min(C, steps[b] + 1)`` real ones, and ``lengths``.
    """
    lengths = (steps + 1).clamp_max(chunk_length)
    offsets = torch.arange(chunk_length, device=steps.device)
    real = offsets < lengths.unsqueeze(-1)
    index = torch.where(real, (steps + 1 - lengths).unsqueeze(-1) + offsets, steps.unsqueeze(-1))
    rows = torch.arange(actions.shape[0], device=steps.device).unsqueeze(-1)
    chunk = torch.where(real.unsqueeze(-1), actions[rows, index], 0.0)
    return chunk, lengths
