"""Pieces shared by the library's SAC-family losses."""

from __future__ import annotations

import abc
from dataclasses import dataclass
from typing import Any

import torch
from tensordict import TensorDict, TensorDictBase, TensorDictParams
from tensordict.nn import TensorDictModule
from tensordict.utils import NestedKey, unravel_key
from torch import Tensor, nn
from torch.distributions import Distribution
from torchrl.data import Composite, TensorSpec
from torchrl.objectives import LossModule
from torchrl.objectives.utils import ValueEstimators, _reduce, _vmap_func
from torchrl.objectives.value import TD0Estimator, ValueEstimatorBase

from torchrl_mtc._slices import MASK_KEY, TRAJECTORY_KEY, check_slice_rows


class AbstractLossMeta(type(LossModule), abc.ABCMeta):
    """TorchRL's loss metaclass with ``abc``'s: a loss base class can declare abstract methods."""


def resolve_target_entropy(
    target_entropy: float | str,
    action_spec: TensorSpec | None,
    actor: nn.Module,
    action_key: NestedKey,
) -> float:
    """SAC's target entropy: a number as given, or ``-dim(A)`` for ``"auto"``.

    The action's size comes from ``action_spec``, else from the actor's ``spec`` at
    ``action_key`` or, the loss's keys being set after it is built, at the key the actor samples.

    Raises:
        ValueError: for ``"auto"`` when neither spec names the action.
    """
    if target_entropy != "auto":
        return float(target_entropy)
    spec = action_spec if action_spec is not None else getattr(actor, "spec", None)
    if isinstance(spec, Composite):
        keys = [key for key in (action_key, *getattr(actor, "dist_sample_keys", ())) if key in spec.keys(True)]
        spec = spec[keys[0]] if keys else None
    if spec is None:
        raise ValueError(
            "target_entropy='auto' needs the action's size: pass action_spec or a numeric "
            "target_entropy."
        )
    return -float(spec.shape[-1])


@dataclass
class PolicySamples:
    r"""The policy's reparameterised samples at :math:`s_t` and :math:`s_{t+1}` of each trained
    transition, ``[*]`` rows: ``[B]`` (one per row) or ``[B, K]`` (MTC's K per slice).

    Attributes:
        fresh_action: :math:`\tilde a_t \sim \pi(\cdot \mid s_t)`, ``[*, A]``.
        fresh_log_prob: :math:`\log\pi(\tilde a_t \mid s_t)`, ``[*]``.
        next_action: :math:`a' \sim \pi(\cdot \mid s_{t+1})`, ``[*, A]``.
        next_log_prob: :math:`\log\pi(a' \mid s_{t+1})`, ``[*]``.
        distribution: the policy at ``[s_t, s_{t+1}]``, batch ``[2, *]``.
    """

    fresh_action: Tensor
    fresh_log_prob: Tensor
    next_action: Tensor
    next_log_prob: Tensor
    distribution: Distribution


def trained_steps(
    slices: TensorDictBase, trained_positions: int = 1, mask_key: NestedKey = MASK_KEY
) -> tuple[Tensor, Tensor | None]:
    """The steps t each ``[B, T]`` slice trains, ``[B, K]``, and which of them are real.

    Slot k of a row is step ``L - K + k``, L the row's number of real steps (the ``True``
    entries of its ``mask_key``, which pads on the right; T without a mask); slots below step
    0 are not trained and read step 0. The second output is ``None`` when every slot is
    trained (no mask).
    """
    mask = slices.get(mask_key, None)
    batch, steps = slices.batch_size
    if mask is None:
        device = slices.device or next(iter(slices.values(True, True))).device
        length = torch.full((batch, 1), steps, dtype=torch.long, device=device)
    else:
        if mask.shape != (batch, steps):
            mask = mask.reshape(batch, steps, -1).all(-1)
        length = mask.long().sum(-1, keepdim=True)
    offsets = torch.arange(trained_positions, device=length.device)
    steps_trained = length - trained_positions + offsets
    trained = None if mask is None else steps_trained >= 0
    return steps_trained.clamp_min(0), trained


REDUCTIONS = ("mean", "sum", "none")


@dataclass
class OneStepLossKeys:
    """Tensordict keys a one-step loss reads; change them with ``loss.set_keys(name=key)``.

    Attributes:
        action: the stored action. Defaults to ``"action"``.
        state_action_value: the critic's output. Defaults to ``"state_action_value"``, or the
            critic's only output key.
        reward: the reward, under ``"next"``. Defaults to ``"reward"``.
        done: the done flag, under ``"next"``. Defaults to ``"done"``.
        terminated: the termination flag, under ``"next"``; bootstrapping stops only on it.
            Defaults to ``"terminated"``.
    """

    action: NestedKey = "action"
    state_action_value: NestedKey = "state_action_value"
    reward: NestedKey = "reward"
    done: NestedKey = "done"
    terminated: NestedKey = "terminated"


@dataclass
class SliceLossKeys(OneStepLossKeys):
    """The keys of :class:`OneStepLossKeys`, and those of a ``[B, T]`` batch of slices.

    Attributes:
        mask: the sampler's mask of real (not padded) slice steps; absent means every step is
            real. Defaults to ``("collector", "mask")``.
        traj_ids: the trajectory id of each step. A row whose id changes at a real step mixes
            two trajectories and is refused; absent, rows are not checked. Defaults to
            ``("collector", "traj_ids")``.
    """

    mask: NestedKey = MASK_KEY
    traj_ids: NestedKey = TRAJECTORY_KEY


def next_key(key: NestedKey) -> NestedKey:
    """``key`` under ``"next"`` as one flat key: ``("next", "agent", "reward")``, not nested."""
    return unravel_key(("next", key))


def check_discount(gamma: float) -> float:
    if not 0.0 <= gamma <= 1.0:
        raise ValueError(f"gamma must lie in [0, 1], got {gamma!r}.")
    return gamma


class SliceLoss(LossModule):
    r"""The base of ``MTCLoss``, ``RPCLoss`` and the sequence-prior losses: SAC-family losses
    with a twin critic whose target bootstraps one step, on ``[B, T]`` batches of history slices
    (``RPCLoss``: ``[B]`` transitions).

    Each regularises a single transition (its reward or its next value), so each bootstraps one
    step: :math:`y = r + \gamma (1 - d)\, V'`, with the loss's own :math:`r` and :math:`V'`, by
    TorchRL's :class:`~torchrl.objectives.value.TD0Estimator` without value network (the loss
    passes :math:`V'`, as ``SACLoss`` does), which :meth:`make_value_estimator` sets and the
    state dict carries. :attr:`out_keys` lists what ``forward`` writes and takes a subset
    (``loss.select_out_keys(...)``); ``reduction=None`` reads as ``"mean"``;
    :meth:`reset_parameters_recursive` resets every network of the loss.

    A subclass names its observation inputs (``_observation_keys``, at ``t`` and under
    ``"next"``), every entry its ``forward`` writes (``_output_keys``), whether its target reads
    the done flag (``_reads_done``) and, for slices, ``slice_length`` T, the K
    ``trained_positions`` each slice trains and how T follows from its arguments
    (``slice_length_formula``).
    """

    default_value_estimator = ValueEstimators.TD0
    trained_positions: int = 1
    slice_length_formula = "slice_length"
    _reads_done = True
    _in_keys: list[NestedKey] | None = None

    # ------------------------------------------------------------------ keys
    @property
    def in_keys(self) -> list[NestedKey]:
        if self._in_keys is None:
            observations = [unravel_key(key) for key in dict.fromkeys(self._observation_keys)]
            flags = [self.tensor_keys.done] if self._reads_done else []
            self._in_keys = [
                *observations,
                unravel_key(self.tensor_keys.action),
                *[next_key(key) for key in observations],
                next_key(self.tensor_keys.reward),
                *[next_key(key) for key in [*flags, self.tensor_keys.terminated]],
            ]
        return self._in_keys

    @in_keys.setter
    def in_keys(self, values: list[NestedKey]) -> None:
        self._in_keys = values

    @property
    def out_keys(self) -> list[str]:
        """The entries of the output: every one ``forward`` writes, or those selected."""
        selected = self.__dict__.get("_selected_out_keys")
        return self._output_keys if selected is None else list(selected)

    @out_keys.setter
    def out_keys(self, values: list[str]) -> None:
        unknown = [key for key in values if key not in self._output_keys]
        if unknown:
            raise ValueError(f"{type(self).__name__} writes {self._output_keys}; it cannot write {unknown}.")
        self._selected_out_keys = None if list(values) == self._output_keys else list(values)

    def _forward_value_estimator_keys(self, **kwargs: Any) -> None:
        if self._value_estimator is not None:
            self._value_estimator.set_keys(
                reward=self.tensor_keys.reward, done=self.tensor_keys.done, terminated=self.tensor_keys.terminated
            )
        self._in_keys = None

    # ------------------------------------------------------------ the critic
    def _set_twin_critic(self, qvalue_network: TensorDictModule, num_qvalue_nets: int) -> None:
        """Holds ``num_qvalue_nets`` independent copies of the critic's parameters and their
        targets, evaluated together through one vmapped critic, which reads its Q-value from
        the critic's only output key if that is not ``state_action_value``.

        Raises:
            ValueError: when the critic writes several keys, none of them the accepted one.
        """
        self.num_qvalue_nets = num_qvalue_nets
        self.convert_to_functional(qvalue_network, "qvalue_network", num_qvalue_nets, create_target_params=True)
        self._make_vmap()
        critic_keys = list(self.qvalue_network.out_keys)
        if self.tensor_keys.state_action_value not in critic_keys:
            if len(critic_keys) != 1:
                raise ValueError(
                    f"the critic writes {critic_keys}, none of them {self.tensor_keys.state_action_value!r}: "
                    "give it one output key, or name its Q-value output 'state_action_value'."
                )
            self.set_keys(state_action_value=critic_keys[0])

    def _make_vmap(self) -> None:
        """Builds the critic vmapped over its twin parameters (again on ``set_vmap_randomness``)."""
        self._vmap_qvalue = _vmap_func(self.qvalue_network, (None, 0), randomness=self.vmap_randomness)

    @property
    def _critic_observation_keys(self) -> list[NestedKey]:
        """The critic's inputs other than the action."""
        return [key for key in self.qvalue_network.in_keys if key != self.tensor_keys.action]

    # ------------------------------------------------------------ the batch
    def _check_batch(self, tensordict: TensorDictBase) -> TensorDictBase:
        """The batch as ``[B, T]`` rows of one trajectory each, with every key the loss reads."""
        batch_size = tensordict.batch_size
        if tensordict.batch_dims < 2 or batch_size[-1] != self.slice_length:
            got = "without a time dimension" if tensordict.batch_dims < 2 else f"whose time dimension is {batch_size[-1]}"
            raise ValueError(
                f"{type(self).__name__} takes a [B, T] batch of history slices with T = "
                f"{self.slice_length_formula} = {self.slice_length}; got batch_size={list(batch_size)}, {got}. "
                "Sample with make_slice_replay_buffer(capacity, slice_length=loss.slice_length, num_slices), "
                "or view a flat batch with as_slices()."
            )
        if self.tensor_keys.state_action_value not in self.qvalue_network.out_keys:
            raise ValueError(
                f"state_action_value={self.tensor_keys.state_action_value!r} is not written by "
                f"the critic, whose out_keys are {list(self.qvalue_network.out_keys)}."
            )
        self._check_keys(tensordict)
        if tensordict.batch_dims > 2:
            tensordict = tensordict.reshape(-1, self.slice_length)
        check_slice_rows(tensordict, traj_key=self.tensor_keys.traj_ids, mask_key=self.tensor_keys.mask)
        return tensordict

    def _check_keys(self, tensordict: TensorDictBase) -> None:
        present = set(tensordict.keys(True, True))
        missing = [key for key in self.in_keys if key not in present]
        if missing:
            raise ValueError(f"{type(self).__name__} input is missing the keys {missing} (it needs {self.in_keys}).")

    def _trained_steps(self, tensordict: TensorDictBase) -> tuple[Tensor, Tensor | None]:
        """:func:`trained_steps` of the batch."""
        return trained_steps(tensordict, self.trained_positions, self.tensor_keys.mask)

    def trained_mask(self, tensordict: TensorDictBase) -> Tensor:
        """Which entries of the ``reduction="none"`` output are trained transitions.

        ``[B, K]`` (``[B]`` with K = 1) booleans: slot k of row b is step ``L - K + k`` of the
        row, with L its number of real steps; it is trained when that step is >= 0. Entries
        that are not trained are zero in every output key.
        """
        steps, trained = self._trained_steps(self._check_batch(tensordict))
        if trained is None:
            trained = torch.ones_like(steps, dtype=torch.bool)
        return trained.squeeze(-1) if self.trained_positions == 1 else trained

    # ------------------------------------------------------------ the target
    def make_value_estimator(
        self,
        value_type: ValueEstimators | type[ValueEstimatorBase] | ValueEstimatorBase | None = None,
        **hyperparams: Any,
    ):
        """Sets the estimator of the target; these losses bootstrap one step (TD(0)) only.

        Args:
            value_type: ``ValueEstimators.TD0`` (or ``None``), the
                :class:`~torchrl.objectives.value.TD0Estimator` class or an instance of it.

        Keyword Args:
            gamma (float): the discount, in [0, 1]. Defaults to the current one (0.99 for a
                loss without an estimator yet).
            **hyperparams: the other arguments of ``TD0Estimator`` (``device`` defaults to the
                loss's, ``value_network`` to ``None``: the loss passes the next value).

        Raises:
            ValueError: for another estimator (the target of each transition is regularised on
                its own: a multi-step return would mix them) or a discount outside [0, 1].
        """
        if value_type in (None, ValueEstimators.TD0):
            value_type = TD0Estimator
        if isinstance(value_type, type) and issubclass(value_type, TD0Estimator):
            hyperparams.setdefault("gamma", self.gamma if self._value_estimator is not None else 0.99)
            hyperparams.setdefault("device", self._default_device)
            hyperparams.setdefault("value_network", None)
            value_type = value_type(**hyperparams)
        elif not isinstance(value_type, TD0Estimator):
            raise ValueError(
                f"{type(self).__name__} bootstraps one step: it takes a TD0Estimator "
                f"(ValueEstimators.TD0, the class or an instance), got {value_type!r}."
            )
        elif hyperparams:
            raise TypeError(f"an estimator instance takes no arguments; got {sorted(hyperparams)}.")
        check_discount(float(value_type.gamma))
        self._value_estimator = value_type
        self.value_type = ValueEstimators.TD0
        self._forward_value_estimator_keys()
        return self

    @property
    def gamma(self) -> float:
        """The discount of the target: the value estimator's."""
        return float(self.value_estimator.gamma)

    @gamma.setter
    def gamma(self, value: float) -> None:
        self.make_value_estimator(gamma=value)

    def _td0_target(self, reward: Tensor, terminated: Tensor, next_value: Tensor, done: Tensor | None = None) -> Tensor:
        r""":math:`r + \gamma (1 - d) V'` by the value estimator, shaped like ``reward``."""
        keys = self.value_estimator.tensor_keys
        shape = reward.shape
        terminated = terminated.reshape(*shape, 1)
        flags = {keys.terminated: terminated, keys.done: terminated if done is None else done.reshape(*shape, 1)}
        inputs = TensorDict({"next": {keys.reward: reward.unsqueeze(-1), **flags}}, shape)
        return self.value_estimator.value_estimate(inputs, next_value=next_value.unsqueeze(-1)).reshape(shape)

    # ------------------------------------------------------------ the output
    @property
    def reduction(self) -> str:
        """``"mean"``, ``"sum"`` or ``"none"`` (set ``None`` for ``"mean"``, as in ``SACLoss``)."""
        return self._reduction

    @reduction.setter
    def reduction(self, value: str | None) -> None:
        value = "mean" if value is None else value
        if value not in REDUCTIONS:
            raise ValueError(f"reduction must be one of {REDUCTIONS}, got {value!r}.")
        self._reduction = value

    def _reduce_outputs(
        self,
        losses: dict[str, Tensor],
        diagnostics: dict[str, Tensor],
        constants: dict[str, Tensor],
        trained: Tensor | None = None,
    ) -> TensorDictBase:
        """The output, zero where not ``trained`` (``None``: all trained).

        ``reduction="none"`` gives every value per transition (``[B, K]``, ``[B]`` with K = 1),
        the ``constants`` (one value per batch) at every entry; ``"mean"`` and ``"sum"`` reduce
        the losses over the trained transitions, and give the diagnostics' mean over them and
        the constants.
        """
        values = {**losses, **diagnostics}
        if trained is not None:
            values = {key: torch.where(trained, value, 0.0) for key, value in values.items()}
        if self.reduction != "none":
            out = {key: _reduce(values[key], self.reduction, mask=trained) for key in losses}
            out.update({key: _reduce(values[key], "mean", mask=trained) for key in diagnostics})
            return TensorDict({**out, **constants}, [])
        shape = losses["loss_qvalue"].shape
        values.update({key: value.expand(shape) for key, value in constants.items()})
        if self.trained_positions == 1 and len(shape) == 2:
            values, shape = {key: value.squeeze(-1) for key, value in values.items()}, shape[:-1]
        return TensorDict(values, shape)

    def reset_parameters_recursive(self) -> None:
        """Resets the parameters of every network: the functional critic and its target, as
        ``LossModule`` does, and the networks held as submodules (encoder, policy, predictors,
        prior)."""
        super().reset_parameters_recursive()
        for network in self.children():
            if not isinstance(network, (TensorDictParams, ValueEstimatorBase)):
                for layer in network.modules():
                    if callable(getattr(layer, "reset_parameters", None)):
                        layer.reset_parameters()
