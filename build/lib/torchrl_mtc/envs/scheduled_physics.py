"""Physics that change during an episode: a random walk or a sine in a model array's scale."""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, replace
from numbers import Real
from typing import Any

import numpy as np
import torch
from tensordict import TensorDictBase

from torchrl_mtc.envs.physics_scaling import MassScaling, PhysicsScaling

SCHEDULES: dict[str, tuple[str, ...]] = {
    "random_walk": ("std", "bounds"),
    "sine": ("amplitude", "period"),
}
"""The schedules and the arguments each takes."""


def _is_finite_number(value: Any) -> bool:
    return isinstance(value, Real) and not isinstance(value, bool) and math.isfinite(value)


def _check_number(value: Any, name: str, allowed: str, accept: Callable[[float], bool]) -> float:
    """Returns ``value`` as a float; a ``ValueError`` names it unless it is finite and accepted."""
    if not (_is_finite_number(value) and accept(value)):
        raise ValueError(f"{name} must be {allowed}, got {value!r}.")
    return float(value)


def _check_bounds(bounds: Any) -> tuple[float, float]:
    """Returns the random walk's ``(low, high)``; a ``ValueError`` names bounds that do not fit."""
    allowed = "[low, high] with 0 < low <= 1 <= high (the walk starts at the unscaled model)"
    if isinstance(bounds, str) or not isinstance(bounds, Sequence) or len(bounds) != 2:
        raise ValueError(f"bounds must be {allowed}, got {bounds!r}.")
    low, high = bounds
    if not (_is_finite_number(low) and _is_finite_number(high) and 0 < low <= 1 <= high):
        raise ValueError(f"bounds must be {allowed}, got {list(bounds)!r}.")
    return float(low), float(high)


@dataclass
class _Episode:
    """Where the schedule stands: the steps taken in the episode and the factor applied."""

    step: int = 0
    factor: float = 1.0


class ScheduledPhysicsScaling(PhysicsScaling):
    """Scales an array of the MuJoCo model by a factor that changes at every step of an episode.

    Every reset starts the episode from the unscaled model, ``f_0 = 1``; after step ``t``
    (``t = 1, 2, ...``) the factor moves to

    - ``"random_walk"``: ``f_t = clip(f_(t-1) + std * z_t, low, high)``, ``z_t ~ N(0, 1)``
      from the transform's generator, seeded through the env (see
      :class:`~torchrl_mtc.envs._seeding.EnvSeededTransform`): the Real-World RL suite's
      ``random_walk`` scheduler, which moves its parameters between episodes, here moving
      within the episode and restarting at each;
    - ``"sine"``: ``f_t = 1 + amplitude * sin(2 pi t / period)``, the same in every episode,

    so that step ``t + 1`` simulates with ``f_t`` times the array's values. It builds on
    :class:`~torchrl_mtc.envs.PhysicsScaling`: the factor of the previous step is divided out
    before the next is applied (the same array, never compounded), the base env resets on
    the unscaled model, several scalings of one array compose as a product, and closing the
    transform (with the env or alone) restores the model's values, exactly when no other
    scaling wrote them since. One factor is shared by the selected elements. The specs are
    unchanged.

    Args:
        attribute: a :class:`mujoco.MjModel` array whose first axis counts bodies, geoms,
            joints, dofs, actuators, sites or tendons (``body_mass``, ``geom_friction``,
            ``dof_damping``, ...).
        schedule: ``"random_walk"`` or ``"sine"``.
        std: the random walk's standard deviation per step (finite, >= 0; default 0.01).
        bounds: the random walk's ``[low, high]``, with ``0 < low <= 1 <= high``
            (default ``[0.25, 1.75]``, the range of the paper's mass sweep).
        amplitude: the sine's amplitude, in ``[0, 1)`` so that the factor stays above 0
            (default 0.25).
        period: the sine's period in steps (finite, > 0; default 200).
        elements: ``"all"`` or a list of element names (``dof_*`` rows by joint name).

    Raises:
        ValueError: for an unknown schedule, an argument of the other schedule, a negative
            ``std``, bounds that do not contain 1 or reach 0, an amplitude outside
            ``[0, 1)``, a period <= 0 (each message names the value), an unknown attribute
            or element name.
        TypeError: when the env is not simulated by MuJoCo.

    Examples:
        >>> from torchrl.envs import GymEnv, TransformedEnv
        >>> from torchrl_mtc.envs import find_mujoco_model
        >>> env = TransformedEnv(
        ...     GymEnv("HalfCheetah-v5"),
        ...     ScheduledPhysicsScaling("geom_friction", "sine", amplitude=0.5, period=4),
        ... )
        >>> friction = find_mujoco_model(env).geom_friction
        >>> original = friction.copy()
        >>> _ = env.rollout(1)
        >>> env.transform.scale  # 1 + 0.5 sin(2 pi / 4), for the second step
        1.5
        >>> bool((friction == original * 1.5).all())
        True
        >>> env.close()
        >>> bool((friction == original).all())
        True
    """

    def __init__(
        self,
        attribute: str,
        schedule: str = "random_walk",
        *,
        std: float | None = None,
        bounds: Sequence[float] | None = None,
        amplitude: float | None = None,
        period: float | None = None,
        elements: str | Sequence[str] = "all",
    ) -> None:
        parameters = self._check_schedule(schedule, std, bounds, amplitude, period)
        super().__init__(attribute, 1.0, elements=elements)
        self._seed_salt = f"ScheduledPhysicsScaling({attribute!r})"
        self._set_seed(torch.initial_seed())
        self.schedule = schedule
        self.std, self.bounds = parameters["std"], parameters["bounds"]
        self.amplitude, self.period = parameters["amplitude"], parameters["period"]
        self._episode = _Episode()

    @staticmethod
    def _check_schedule(
        schedule: str,
        std: float | None,
        bounds: Sequence[float] | None,
        amplitude: float | None,
        period: float | None,
    ) -> dict[str, Any]:
        """The schedule's checked arguments, defaults filled in; ``None`` for the other's."""
        if schedule not in SCHEDULES:
            raise ValueError(f"schedule must be one of {list(SCHEDULES)}, got {schedule!r}.")
        given = {"std": std, "bounds": bounds, "amplitude": amplitude, "period": period}
        misplaced = [
            name
            for name, value in given.items()
            if value is not None and name not in SCHEDULES[schedule]
        ]
        if misplaced:
            raise ValueError(
                f"{misplaced} do not apply to schedule={schedule!r}, which takes "
                f"{list(SCHEDULES[schedule])}."
            )
        if schedule == "random_walk":
            return {
                "std": _check_number(
                    0.01 if std is None else std, "std", "finite and >= 0", lambda v: v >= 0
                ),
                "bounds": _check_bounds((0.25, 1.75) if bounds is None else bounds),
                "amplitude": None,
                "period": None,
            }
        return {
            "std": None,
            "bounds": None,
            "amplitude": _check_number(
                0.25 if amplitude is None else amplitude,
                "amplitude",
                "in [0, 1) (the factor 1 + amplitude sin(.) must stay > 0)",
                lambda v: 0 <= v < 1,
            ),
            "period": _check_number(
                200 if period is None else period,
                "period",
                "finite and > 0 (steps)",
                lambda v: v > 0,
            ),
        }

    @property
    def scale(self) -> float:
        """The factor the model holds now (1 at every reset); the schedule sets it."""
        return self._episode.factor

    def _sample_factors(self, values: np.ndarray) -> np.ndarray:
        factors = np.ones((values.shape[0],) + (1,) * (values.ndim - 1))
        for rows in self._rows:
            factors[rows] = self._episode.factor
        return factors

    def _next_factor(self, step: int, factor: float) -> float:
        if self.schedule == "random_walk":
            increment = torch.randn((), generator=self._generator, dtype=torch.float64).item()
            low, high = self.bounds
            return min(max(factor + self.std * increment, low), high)
        return 1.0 + self.amplitude * math.sin(2 * math.pi * step / self.period)

    def _reset(
        self, tensordict: TensorDictBase, tensordict_reset: TensorDictBase
    ) -> TensorDictBase:
        self._episode.step, self._episode.factor = 0, 1.0
        return super()._reset(tensordict, tensordict_reset)

    def _step(self, tensordict: TensorDictBase, next_tensordict: TensorDictBase) -> TensorDictBase:
        episode = self._episode
        episode.step += 1
        episode.factor = self._next_factor(episode.step, episode.factor)
        self._apply_factors()
        return next_tensordict

    def clone(self) -> ScheduledPhysicsScaling:
        copied = super().clone()
        copied._episode = replace(self._episode)
        return copied

    def _format_scale(self) -> str:
        if self.schedule == "random_walk":
            low, high = self.bounds
            return f"schedule='random_walk', std={self.std:g}, bounds=[{low:g}, {high:g}]"
        return f"schedule='sine', amplitude={self.amplitude:g}, period={self.period:g}"

    def __repr__(self) -> str:
        elements = self._elements if self._elements == "all" else list(self._elements)
        fields = f"{self._format_scale()}, {self._element_label}={elements!r}"
        if type(self) is ScheduledPhysicsScaling:
            fields = f"attribute={self.attribute!r}, {fields}"
        return f"{type(self).__name__}({fields})"


class ScheduledMassScaling(ScheduledPhysicsScaling):
    """Scales body masses (``body_mass``) by a factor that changes at every step of an episode.

    See :class:`ScheduledPhysicsScaling` for the schedules. As with
    :class:`~torchrl_mtc.envs.MassScaling`, ``body_subtreemass`` follows the masses, and
    inertias are left unchanged.

    Args:
        schedule: ``"random_walk"`` or ``"sine"``.
        bodies: ``"all"`` or a list of body names.
        **parameters: the schedule's ``std`` and ``bounds``, or ``amplitude`` and ``period``.

    Examples:
        >>> from torchrl.envs import DMControlEnv, TransformedEnv
        >>> from torchrl_mtc.envs import find_mujoco_model
        >>> env = TransformedEnv(DMControlEnv("walker", "walk"), ScheduledMassScaling(std=0.05))
        >>> masses = find_mujoco_model(env).body_mass
        >>> original = masses.copy()
        >>> _ = env.set_seed(0)
        >>> rollout = env.rollout(10)
        >>> 0.25 <= env.transform.scale <= 1.75 and env.transform.scale != 1.0
        True
        >>> env.close()
        >>> bool((masses == original).all())
        True
    """

    def __init__(
        self,
        schedule: str = "random_walk",
        *,
        bodies: str | Sequence[str] = "all",
        **parameters: float | Sequence[float] | None,
    ) -> None:
        super().__init__("body_mass", schedule, elements=bodies, **parameters)

    _element_label = "bodies"
    _refresh_derived = MassScaling._refresh_derived


class ScheduledFrictionScaling(ScheduledPhysicsScaling):
    """Scales geom friction (``geom_friction``) by a factor that changes at every step.

    See :class:`ScheduledPhysicsScaling` for the schedules.

    Args:
        schedule: ``"random_walk"`` or ``"sine"``.
        geoms: ``"all"`` or a list of geom names.
        **parameters: the schedule's ``std`` and ``bounds``, or ``amplitude`` and ``period``.

    Examples:
        >>> from torchrl.envs import GymEnv, TransformedEnv
        >>> env = TransformedEnv(GymEnv("HalfCheetah-v5"), ScheduledFrictionScaling("sine"))
    """

    def __init__(
        self,
        schedule: str = "random_walk",
        *,
        geoms: str | Sequence[str] = "all",
        **parameters: float | Sequence[float] | None,
    ) -> None:
        super().__init__("geom_friction", schedule, elements=geoms, **parameters)

    _element_label = "geoms"


class ScheduledDampingScaling(ScheduledPhysicsScaling):
    """Scales joint damping (``dof_damping``) by a factor that changes at every step.

    See :class:`ScheduledPhysicsScaling` for the schedules.

    Args:
        schedule: ``"random_walk"`` or ``"sine"``.
        joints: ``"all"`` or a list of joint names.
        **parameters: the schedule's ``std`` and ``bounds``, or ``amplitude`` and ``period``.

    Examples:
        >>> from torchrl.envs import DMControlEnv, TransformedEnv
        >>> env = TransformedEnv(DMControlEnv("finger", "spin"), ScheduledDampingScaling(std=0.02))
    """

    def __init__(
        self,
        schedule: str = "random_walk",
        *,
        joints: str | Sequence[str] = "all",
        **parameters: float | Sequence[float] | None,
    ) -> None:
        super().__init__("dof_damping", schedule, elements=joints, **parameters)

    _element_label = "joints"
