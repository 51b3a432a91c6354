"""Pieces shared by the library's SAC-family losses."""

from __future__ import annotations

import abc
from dataclasses import dataclass
from typing import Any

from tensordict import TensorDict, TensorDictParams
from tensordict.nn import TensorDictModule
from tensordict.utils import NestedKey, unravel_key
from torch import Tensor, nn
from torchrl.data import Composite, TensorSpec
from torchrl.objectives import LossModule
from torchrl.objectives.utils import ValueEstimators, _vmap_func
from torchrl.objectives.value import TD0Estimator, ValueEstimatorBase


class AbstractLossMeta(type(LossModule), abc.ABCMeta):
    """TorchRL's loss metaclass with ``abc``'s: a loss base class can declare abstract methods."""


def resolve_target_entropy(
    target_entropy: float | str,
    action_spec: TensorSpec | None,
    actor: nn.Module,
    action_key: NestedKey,
) -> float:
    """SAC's target entropy: a number as given, or ``-dim(A)`` for ``"auto"``.

    The action's size comes from ``action_spec``, else from the actor's ``spec``.

    Raises:
        ValueError: for ``"auto"`` when neither spec names the action.
    """
    if target_entropy != "auto":
        return float(target_entropy)
    spec = action_spec if action_spec is not None else getattr(actor, "spec", None)
    if isinstance(spec, Composite):
        spec = spec.get(action_key, None)
    if spec is None:
        raise ValueError(
            "target_entropy='auto' needs the action's size: pass action_spec or a numeric "
            "target_entropy."
        )
    return -float(spec.shape[-1])


class TwinCriticMixin:
    """The vmapped twin critic of the library's losses built on ``convert_to_functional``."""

    def _set_twin_critic(self, qvalue_network: TensorDictModule, num_qvalue_nets: int) -> None:
        """Holds ``num_qvalue_nets`` independent copies of the critic's parameters and their
        targets, evaluated together through one vmapped critic."""
        self.num_qvalue_nets = num_qvalue_nets
        self.convert_to_functional(qvalue_network, "qvalue_network", num_qvalue_nets, create_target_params=True)
        self._make_vmap()
        self._adopt_critic_output_key()

    def _make_vmap(self) -> None:
        """Builds the critic vmapped over its twin parameters (again on ``set_vmap_randomness``)."""
        self._vmap_qvalue = _vmap_func(
            self.qvalue_network, (None, 0), randomness=self.vmap_randomness
        )

    def _adopt_critic_output_key(self) -> None:
        """Reads the Q-value from the critic's own output key when it has one other than
        ``state_action_value``.

        Raises:
            ValueError: when the critic writes several keys, none of them the accepted one.
        """
        critic_keys = list(self.qvalue_network.out_keys)
        if self.tensor_keys.state_action_value not in critic_keys:
            if len(critic_keys) != 1:
                raise ValueError(
                    f"the critic writes {critic_keys}, none of them "
                    f"{self.tensor_keys.state_action_value!r}: give it one output key, or name "
                    "its Q-value output 'state_action_value'."
                )
            self.set_keys(state_action_value=critic_keys[0])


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

    mask: NestedKey = ("collector", "mask")
    traj_ids: NestedKey = ("collector", "traj_ids")


def next_key(key: NestedKey) -> NestedKey:
    """``key`` under ``"next"`` as one flat key: ``("next", "agent", "reward")``, not nested."""
    return unravel_key(("next", key))


def check_discount(gamma: float) -> float:
    if not 0.0 <= gamma <= 1.0:
        raise ValueError(f"gamma must lie in [0, 1], got {gamma!r}.")
    return gamma


class OneStepTargetMixin:
    r"""The keys and the one-step soft Bellman target of ``MTCLoss``, ``RPCLoss`` and the
    sequence-prior losses, whose value estimator computes the target.

    Each regularises a single transition (its reward or its next value), so each bootstraps one
    step: :math:`y = r + \gamma (1 - d)\, V'`, with the loss's own :math:`r` and :math:`V'`, by
    TorchRL's :class:`~torchrl.objectives.value.TD0Estimator` without value network (the loss
    passes :math:`V'`, as ``SACLoss`` does). :meth:`make_value_estimator` takes it as
    ``ValueEstimators.TD0``, the class or an instance, and refuses any other estimator;
    ``loss.value_estimator = estimator`` does the same (``nn.Module`` would otherwise register
    the estimator as a submodule that the property hides). :attr:`gamma` is the estimator's
    discount, which ``state_dict`` carries.

    The rest of what a TorchRL user composes: :attr:`out_keys` lists what ``forward`` writes
    and takes a subset (``loss.select_out_keys(...)``); ``reduction=None`` reads as ``"mean"``;
    :meth:`reset_parameters_recursive` resets every network of the loss.

    A class using it names its observation inputs in ``_observation_keys``, whether its target
    reads the done flag (``_reads_done``) and the entries of its output (``_output_keys``).
    """

    default_value_estimator = ValueEstimators.TD0
    _reads_done = True
    _in_keys: list[NestedKey] | None = None

    @property
    @abc.abstractmethod
    def _observation_keys(self) -> list[NestedKey]:
        """The observation entries the loss reads, at ``t`` and under ``"next"``."""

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
    @abc.abstractmethod
    def _output_keys(self) -> list[str]:
        """Every entry ``forward`` writes."""

    @property
    def out_keys(self) -> list[str]:
        """The entries of the output: every one ``forward`` writes, or those selected."""
        selected = self.__dict__.get("_selected_out_keys")
        return self._output_keys if selected is None else list(selected)

    @out_keys.setter
    def out_keys(self, values: list[str]) -> None:
        unknown = [key for key in values if key not in self._output_keys]
        if unknown:
            raise ValueError(
                f"{type(self).__name__} writes {self._output_keys}; it cannot write {unknown}."
            )
        self._selected_out_keys = None if list(values) == self._output_keys else list(values)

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

    def _forward_value_estimator_keys(self, **kwargs: Any) -> None:
        if self._value_estimator is not None:
            self._value_estimator.set_keys(
                reward=self.tensor_keys.reward,
                done=self.tensor_keys.done,
                terminated=self.tensor_keys.terminated,
            )
        self._in_keys = None

    def make_value_estimator(
        self,
        value_type: ValueEstimators | type[ValueEstimatorBase] | ValueEstimatorBase | None = None,
        **hyperparams: Any,
    ):
        """Sets the TD(0) estimator of the target: ``ValueEstimators.TD0`` (or ``None``), the
        :class:`~torchrl.objectives.value.TD0Estimator` class or an instance of it.

        Keyword Args:
            gamma (float): the discount, in [0, 1]. Defaults to the current one (0.99 for a
                loss without an estimator yet).
            **hyperparams: the other arguments of ``TD0Estimator`` (``device`` defaults to the
                loss's).

        Raises:
            ValueError: for another estimator (the target of each transition is regularised on
                its own: a multi-step return would mix them) or a discount outside [0, 1].
        """
        estimator = value_type if isinstance(value_type, ValueEstimatorBase) else None
        if estimator is not None and hyperparams:
            raise TypeError(f"an estimator instance takes no arguments; got {sorted(hyperparams)}.")
        if estimator is None:
            estimator_class = TD0Estimator if value_type in (None, ValueEstimators.TD0) else value_type
            if isinstance(estimator_class, type) and issubclass(estimator_class, TD0Estimator):
                hyperparams.setdefault("gamma", self.gamma if self._value_estimator is not None else 0.99)
                hyperparams.setdefault("device", self._default_device)
                estimator = estimator_class(value_network=None, **hyperparams)
        if not isinstance(estimator, TD0Estimator):
            raise ValueError(
                f"{type(self).__name__} bootstraps one step: it takes a TD0Estimator "
                f"(ValueEstimators.TD0, the class or an instance), got {value_type!r}."
            )
        check_discount(float(estimator.gamma))
        self._value_estimator = estimator
        self.value_type = ValueEstimators.TD0
        self._forward_value_estimator_keys()
        return self

    def __setattr__(self, name: str, value: Any) -> None:
        if name == "value_estimator" and isinstance(value, ValueEstimatorBase):
            self.make_value_estimator(value)
        else:
            super().__setattr__(name, value)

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
