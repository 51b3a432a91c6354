"""The perturbation of an env: its settings, and the table from setting to transform.

Physics come first (mass, friction, damping, then their drifts), then observation noise,
dropped, stuck and delayed observations, distractors (so that the observation perturbations
fall on the true observation only), then, from the env to the policy, repeated, stuck and
dropped actions, action noise, delayed actions: the Real-World RL suite's order, in which the
policy's action is delayed, then noised, dropped, stuck and repeated.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, fields
from typing import Any

from torchrl.envs import Transform

from torchrl_mtc.envs._validation import as_std
from torchrl_mtc.envs.action_noise import ActionNoise
from torchrl_mtc.envs.corruption import (
    DroppedActions,
    DroppedObservations,
    RepeatedActions,
    StuckActions,
    StuckObservations,
)
from torchrl_mtc.envs.delays import ActionDelay, ObservationDelay
from torchrl_mtc.envs.distractors import SpuriousDistractors
from torchrl_mtc.envs.observation_noise import ObservationNoise
from torchrl_mtc.envs.physics_scaling import DampingScaling, FrictionScaling, MassScaling, Scale
from torchrl_mtc.envs.scheduled_physics import (
    ScheduledDampingScaling,
    ScheduledFrictionScaling,
    ScheduledMassScaling,
)

Drift = float | Mapping[str, Any]
"""A random walk's standard deviation per step, or the keywords of a scheduled scaling
(``{"schedule": "sine", "amplitude": 0.3, "period": 100}``)."""


@dataclass(frozen=True, kw_only=True)
class Perturbation:
    """The perturbations of an env, each one on only where its setting does something.

    A perturbation is on for a std, probability, delay or drift above 0, a scale that is not
    ``None``, a distractor dimension above 0, and with an ``executed_action_key`` to record
    (which a zero :class:`ActionNoise` records when no action perturbation is on). Every value
    may come straight from a Hydra config (lists for ranges, dicts for per-element scales and
    schedules). Building one checks every value: see :data:`PERTURBATION_TABLE` for the
    transforms and their order.

    Args:
        obs_noise_std: :class:`ObservationNoise` std.
        action_noise_std: :class:`ActionNoise` std (clipped to the action bounds).
        mass_scale: :class:`MassScaling` scale: a factor, ``[low, high]`` or
            ``{body: factor}``.
        distractor_dim: number of :class:`SpuriousDistractors` dimensions,
            appended to ``"observation"``.
        friction_scale: :class:`FrictionScaling` scale.
        damping_scale: :class:`DampingScaling` scale.
        mass_drift: a :class:`ScheduledMassScaling` during each episode: a number is the
            ``std`` per step of a random walk in ``[0.25, 1.75]``, a mapping the
            transform's keywords (``{"schedule": "sine", "amplitude": 0.3}``).
        friction_drift: the same with :class:`ScheduledFrictionScaling`.
        damping_drift: the same with :class:`ScheduledDampingScaling`.
        obs_dropped: :class:`DroppedObservations` probability.
        obs_dropped_duration: its duration (steps).
        obs_stuck: :class:`StuckObservations` probability.
        obs_stuck_duration: its duration (steps).
        obs_delay: :class:`ObservationDelay` steps.
        action_repeated: :class:`RepeatedActions` duration, the steps a repeated action
            is applied again: with the default ``action_repeated_probability=1``, every
            action is held ``action_repeated + 1`` steps (the Real-World RL suite's
            repetition ``actions_steps``).
        action_repeated_probability: its probability.
        action_stuck: :class:`StuckActions` probability.
        action_stuck_duration: its duration (steps).
        action_dropped: :class:`DroppedActions` probability.
        action_dropped_duration: its duration (steps).
        action_delay: :class:`ActionDelay` steps.
        observation_keys: entries the observation perturbations fall on; defaults to
            every floating-point observation entry of the env (and, for the dropped,
            stuck and delayed observations, every ``uint8`` image) but a reward
            accumulator (``RewardSum``'s ``episode_reward``) and a recorded executed action.
        executed_action_key: where the action transform closest to the env records the
            executed action.

    Raises:
        ValueError: for a negative or non-finite std, a scale that is not finite and > 0, a
            negative number of distractor dimensions, a probability outside [0, 1], a
            negative delay or number of repeated steps, a duration below 1 (the message names
            the value).
        TypeError: for a value of the wrong kind.

    Examples:
        >>> perturbation = Perturbation(obs_noise_std=0.1, mass_scale=2.0)
        >>> [type(t).__name__ for t in perturbation.transforms()]
        ['MassScaling', 'ObservationNoise']
        >>> Perturbation(**{"obs_delay": 3, "obs_noise_std": 0.0}).to_config()
        {'obs_delay': 3}
    """

    obs_noise_std: float | Sequence[float] = 0.0
    action_noise_std: float | Sequence[float] = 0.0
    mass_scale: Scale | None = None
    distractor_dim: int = 0
    friction_scale: Scale | None = None
    damping_scale: Scale | None = None
    mass_drift: Drift | None = None
    friction_drift: Drift | None = None
    damping_drift: Drift | None = None
    obs_dropped: float = 0.0
    obs_dropped_duration: int = 1
    obs_stuck: float = 0.0
    obs_stuck_duration: int = 1
    obs_delay: int = 0
    action_repeated: int = 0
    action_repeated_probability: float = 1.0
    action_stuck: float = 0.0
    action_stuck_duration: int = 1
    action_dropped: float = 0.0
    action_dropped_duration: int = 1
    action_delay: int = 0
    observation_keys: Sequence[str] | None = None
    executed_action_key: str | None = None

    def __post_init__(self) -> None:
        self.transforms()  # the transforms check their values, with their own messages

    def to_config(self) -> dict[str, Any]:
        """The settings that differ from their defaults, which ``Perturbation(**config)`` takes."""
        return {
            f.name: getattr(self, f.name)
            for f in fields(self)
            if getattr(self, f.name) != f.default
        }

    def transforms(self) -> list[Transform]:
        """New transforms of the perturbations that are on, in the order of the table.

        The first action transform records the executed action at ``executed_action_key``.
        """
        transforms = [
            row.build(self)
            for row in PERTURBATION_TABLE
            if row.is_on(getattr(self, row.setting), row.setting)
        ]
        actions = [t for t in transforms if hasattr(t, "executed_action_key")]
        if self.executed_action_key is not None and not actions:
            actions.append(ActionNoise(self.action_noise_std))
            transforms += actions
        if actions:
            actions[0].executed_action_key = self.executed_action_key
        return transforms


PERTURBATION_SETTINGS: tuple[str, ...] = tuple(f.name for f in fields(Perturbation))
"""The settings of a :class:`Perturbation`, the keys of ``configs/perturbation/*.yaml``."""


def _nonzero(value: Any, setting: str) -> bool:
    return bool(value)


def _given(value: Any, setting: str) -> bool:
    return value is not None


def _noisy(value: Any, setting: str) -> bool:
    return bool(as_std(value, setting).any())


def _drifts(value: Any, setting: str) -> bool:
    return isinstance(value, Mapping) or bool(value)


def _drift(make: Callable[..., Transform], drift: Drift) -> Transform:
    """The scheduled scaling of a random walk's std or of a scaling's keywords."""
    return make(**drift) if isinstance(drift, Mapping) else make(std=drift)


def _keys(perturbation: Perturbation) -> list[str] | None:
    """The observation keys as a list (the dropped, stuck and delayed observations' ``in_keys``)."""
    keys = perturbation.observation_keys
    return None if keys is None else list(keys)


@dataclass(frozen=True)
class PerturbationRow:
    """A perturbation of :data:`PERTURBATION_TABLE`.

    Args:
        setting: the :class:`Perturbation` setting that turns the perturbation on.
        build: its transform, from the perturbation's settings.
        is_on: whether the setting's value (and its name, for error messages) turns it on;
            checking may raise for a bad value.
    """

    setting: str
    build: Callable[[Perturbation], Transform]
    is_on: Callable[[Any, str], bool] = _nonzero


PERTURBATION_TABLE: tuple[PerturbationRow, ...] = (
    PerturbationRow("mass_scale", lambda p: MassScaling(p.mass_scale), _given),
    PerturbationRow("friction_scale", lambda p: FrictionScaling(p.friction_scale), _given),
    PerturbationRow("damping_scale", lambda p: DampingScaling(p.damping_scale), _given),
    PerturbationRow("mass_drift", lambda p: _drift(ScheduledMassScaling, p.mass_drift), _drifts),
    PerturbationRow(
        "friction_drift", lambda p: _drift(ScheduledFrictionScaling, p.friction_drift), _drifts
    ),
    PerturbationRow(
        "damping_drift", lambda p: _drift(ScheduledDampingScaling, p.damping_drift), _drifts
    ),
    PerturbationRow(
        "obs_noise_std",
        lambda p: ObservationNoise(p.obs_noise_std, in_keys=p.observation_keys),
        _noisy,
    ),
    PerturbationRow(
        "obs_dropped",
        lambda p: DroppedObservations(p.obs_dropped, p.obs_dropped_duration, in_keys=_keys(p)),
    ),
    PerturbationRow(
        "obs_stuck",
        lambda p: StuckObservations(p.obs_stuck, p.obs_stuck_duration, in_keys=_keys(p)),
    ),
    PerturbationRow("obs_delay", lambda p: ObservationDelay(p.obs_delay, in_keys=_keys(p))),
    PerturbationRow("distractor_dim", lambda p: SpuriousDistractors(p.distractor_dim)),
    PerturbationRow(
        "action_repeated",
        lambda p: RepeatedActions(p.action_repeated_probability, p.action_repeated),
    ),
    PerturbationRow(
        "action_stuck", lambda p: StuckActions(p.action_stuck, p.action_stuck_duration)
    ),
    PerturbationRow(
        "action_dropped",
        lambda p: DroppedActions(p.action_dropped, p.action_dropped_duration),
    ),
    PerturbationRow("action_noise_std", lambda p: ActionNoise(p.action_noise_std), _noisy),
    PerturbationRow("action_delay", lambda p: ActionDelay(p.action_delay)),
)
"""The perturbations in the order their transforms apply (see the module's description); a
new perturbation is a setting of :class:`Perturbation` and a row here."""
