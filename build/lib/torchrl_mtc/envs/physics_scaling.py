"""Scaling of MuJoCo model parameters: masses, friction, damping, actuator gear."""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from numbers import Real
from typing import Any

import numpy as np
import torch
from tensordict import TensorDictBase
from torchrl.envs import EnvBase, Transform

from torchrl_mtc.envs._mujoco import find_mujoco_model
from torchrl_mtc.envs._seeding import EnvSeededTransform

Factor = float | Sequence[float]
"""A fixed factor, or a ``[low, high]`` range sampled uniformly at every reset."""

Scale = Factor | Mapping[str, Factor]
"""One factor for the selected elements, or one per element name."""

# The first axis of a model array counts these objects; dofs are named after their joint.
_ELEMENT_KINDS = {
    "body": "mjOBJ_BODY",
    "geom": "mjOBJ_GEOM",
    "jnt": "mjOBJ_JOINT",
    "dof": "mjOBJ_JOINT",
    "actuator": "mjOBJ_ACTUATOR",
    "site": "mjOBJ_SITE",
    "tendon": "mjOBJ_TENDON",
}


def _parse_factor(factor: Any, what: str) -> tuple[float, float]:
    """Returns ``(low, high)``; a fixed factor has ``low == high``."""
    if isinstance(factor, Real):
        if not (math.isfinite(factor) and factor > 0):
            raise ValueError(f"{what} must be finite and > 0, got {factor!r}.")
        return float(factor), float(factor)
    if isinstance(factor, Sequence) and not isinstance(factor, str):
        if len(factor) != 2 or not all(isinstance(bound, Real) for bound in factor):
            raise ValueError(f"{what} range must be [low, high], got {list(factor)!r}.")
        low, high = float(factor[0]), float(factor[1])
        if not all(math.isfinite(bound) and bound > 0 for bound in (low, high)):
            raise ValueError(f"{what} range bounds must be finite and > 0, got [{low}, {high}].")
        if not high > low:
            raise ValueError(
                f"{what} range [{low}, {high}] is empty or reversed; it needs low < high "
                "(give a number for a fixed factor)."
            )
        return low, high
    raise TypeError(f"{what} must be a number or a [low, high] range, got {factor!r}.")


def _as_plain(scale: Scale) -> Scale:
    """Copies a validated scale into plain Python values (Hydra passes ListConfig/DictConfig)."""
    if isinstance(scale, Mapping):
        return {name: _as_plain(factor) for name, factor in scale.items()}
    if isinstance(scale, Sequence):
        return [float(bound) for bound in scale]
    return float(scale)


def _format_factor(low: float, high: float) -> str:
    return f"{low:g}" if low == high else f"[{low:g}, {high:g}]"


def element_names(model: Any, attribute: str) -> list[str]:
    """Names of the rows of ``getattr(model, attribute)`` (``""`` for unnamed elements).

    The kind of element is the attribute's prefix (``body_mass``: bodies,
    ``geom_friction``: geoms, ``actuator_gear``: actuators); ``dof_*`` rows
    carry the name of the joint they belong to, so a multi-dof joint names
    several rows.
    """
    import mujoco

    kind = attribute.split("_", 1)[0]
    if kind not in _ELEMENT_KINDS:
        raise ValueError(
            f"Cannot name the rows of {attribute!r}: supported prefixes are "
            f"{sorted(_ELEMENT_KINDS)}."
        )
    object_type = getattr(mujoco.mjtObj, _ELEMENT_KINDS[kind])
    if kind == "dof":
        return [mujoco.mj_id2name(model, object_type, joint) or "" for joint in model.dof_jntid]
    count = getattr(model, attribute).shape[0]
    return [mujoco.mj_id2name(model, object_type, index) or "" for index in range(count)]


class PhysicsScaling(EnvSeededTransform):
    """Scales an array of the MuJoCo model behind an env, e.g. ``body_mass`` or ``geom_friction``.

    Right before each reset of the base env the transform divides its factor
    out of the array, and right after it multiplies the array by a new one, so
    it never compounds with itself (a scale of 1.5 stays 1.5 over any number of
    resets), while several transforms of one array compose as a product,
    whatever the order of appends and resets: ``MassScaling(2.0)`` and
    ``MassScaling(3.0)`` give 6 times the masses. The base env resets on the
    model without the factors and the scaled values are written right after,
    so initial states are those of the unperturbed env, and a task that sets
    the parameter in its own reset (dm_control's finger sets the hinge damping)
    cannot undo the scaling.

    A ``[low, high]`` range is resampled uniformly at every reset from the
    transform's generator, seeded through the env (see
    :class:`~torchrl_mtc.envs._seeding.EnvSeededTransform`); one factor is drawn
    per range and shared by the elements it covers. The factor is taken out of
    the model when the scale is changed (``transform.scale = ...``, the new one
    applies from the next reset) and when the transform closes, with the env
    or on its own (``env.transform.pop().close()`` takes one transform out).
    Values nobody changed since the transform wrote them get back their exact
    previous value; the others, which another transform scaled on top, are
    divided by the factor, which keeps the other scaling up to rounding.

    The model lives with the simulator, so inside a
    :class:`~torchrl.envs.ParallelEnv` put the transform in each worker's env:
    every worker then scales its own model from its own seed.

    Args:
        attribute: name of a :class:`mujoco.MjModel` array whose first axis
            counts bodies, geoms, joints, dofs, actuators, sites or tendons
            (``body_mass``, ``geom_friction``, ``dof_damping``,
            ``actuator_gear``, ...). Every column of a row is scaled.
        scale: a factor (finite, > 0), a ``[low, high]`` range, or a mapping
            from element name to factor or range.
        elements: ``"all"`` or a list of element names (``dof_*`` rows are
            selected by joint name). Must be ``"all"`` when ``scale`` is a
            mapping. ``"all"`` means every row, the world body included (its
            mass is 0, so scaling it changes nothing).

    Raises:
        ValueError: for a scale that is not finite and > 0, a malformed, empty
            or reversed range, an unknown attribute or an unknown element name
            (the message lists the valid ones).
        TypeError: when the env is not simulated by MuJoCo.

    Examples:
        >>> from torchrl.envs import GymEnv, TransformedEnv
        >>> env = TransformedEnv(
        ...     GymEnv("HalfCheetah-v5"),
        ...     PhysicsScaling("geom_friction", scale=[0.5, 1.5]),
        ... )
        >>> _ = env.set_seed(0)
        >>> _ = env.reset()  # a new friction factor at every reset
    """

    def __init__(
        self,
        attribute: str,
        scale: Scale,
        elements: str | Sequence[str] = "all",
    ) -> None:
        import mujoco

        if not isinstance(getattr(mujoco.MjModel, attribute, None), property):
            raise ValueError(f"{attribute!r} is not an array of mujoco.MjModel.")
        super().__init__(seed_salt=f"PhysicsScaling({attribute!r})")
        self.attribute = attribute
        self._elements = self._parse_elements(elements)
        self._groups = self._parse_scale(scale)
        self._scale = _as_plain(scale)
        self._model: Any = None
        self._rows: list[np.ndarray] = []
        # What the array held before the transform scaled it, and the factors (one per row,
        # broadcast over the columns) it multiplied it by; None while no factor is applied.
        self._unscaled: np.ndarray | None = None
        self._factors: np.ndarray | None = None

    _element_label = "elements"
    """What ``elements`` are called in messages and in the ``repr``."""

    def _parse_elements(self, elements: str | Sequence[str]) -> str | tuple[str, ...]:
        if isinstance(elements, str):
            if elements != "all":
                raise ValueError(
                    f'{self._element_label} must be "all" or a list of names, got {elements!r}.'
                )
            return elements
        if not elements:
            raise ValueError(f"{self._element_label} must not be empty.")
        return tuple(elements)

    def _parse_scale(self, scale: Scale) -> list[tuple[str | tuple[str, ...], float, float]]:
        """Returns ``(selection, low, high)`` groups; the selection is "all" or names."""
        if isinstance(scale, Mapping):
            if self._elements != "all":
                raise ValueError(
                    f"Give either a per-element scale mapping or {self._element_label}, not both."
                )
            if not scale:
                raise ValueError("The scale mapping must not be empty.")
            return [
                ((name,), *_parse_factor(factor, f"scale of {name!r}"))
                for name, factor in scale.items()
            ]
        return [(self._elements, *_parse_factor(scale, "scale"))]

    @property
    def scale(self) -> Scale:
        """The scale as given; assigning a new one takes the current factor out of the model."""
        return self._scale

    @scale.setter
    def scale(self, value: Scale) -> None:
        groups = self._parse_scale(value)
        self._remove_factors()
        self._groups, self._scale = groups, _as_plain(value)
        self._rows = []

    def set_container(self, container: Transform | EnvBase) -> None:
        super().set_container(container)
        if self._attached_env() is not None:
            self._bind()

    def _bind(self) -> Any:
        """Finds the model and resolves element names."""
        model = find_mujoco_model(self._attached_env())
        if model is not self._model:
            self._model = model
            self._rows = []
            self._unscaled = self._factors = None
        if not self._rows:
            self._rows = self._resolve_rows(model)
        return model

    def _resolve_rows(self, model: Any) -> list[np.ndarray]:
        names = element_names(model, self.attribute)
        rows = []
        for selection, _, _ in self._groups:
            if selection == "all":
                rows.append(np.arange(len(names)))
                continue
            unknown = [name for name in selection if not name or name not in names]
            if unknown:
                valid = sorted({name for name in names if name})
                raise ValueError(
                    f"Unknown {self._element_label} {unknown} for {self.attribute}; "
                    f"valid names: {valid}."
                )
            rows.append(np.flatnonzero(np.isin(names, selection)))
        return rows

    def _sample_factors(self, values: np.ndarray) -> np.ndarray:
        """One factor per row of ``values``, shaped to broadcast over its columns."""
        factors = np.ones((values.shape[0],) + (1,) * (values.ndim - 1))
        for rows, (_, low, high) in zip(self._rows, self._groups, strict=True):
            if low == high:
                factors[rows] = low
            else:
                uniform = torch.rand((), generator=self._generator, dtype=torch.float64).item()
                factors[rows] = low + (high - low) * uniform
        return factors

    def _apply_factors(self) -> None:
        """Multiplies the model's array by newly sampled factors, in place of the applied ones."""
        model = self._bind()
        self._remove_factors()
        values = getattr(model, self.attribute)
        factors = self._sample_factors(values)
        self._unscaled = values.copy()
        values[...] = self._unscaled * factors
        self._factors = factors
        self._refresh_derived(model)

    def _remove_factors(self) -> None:
        """Divides the applied factors out of the model's array."""
        if self._factors is None:
            return
        values = getattr(self._model, self.attribute)
        # Exact where the array still holds what _apply_factors wrote: before a reset, the
        # transforms of an env remove their factors in the reverse order of application.
        # Elsewhere another writer scaled on top of this transform (e.g. at close, which runs
        # in the order of application); dividing keeps that scaling, up to rounding.
        untouched = values == self._unscaled * self._factors
        values[...] = np.where(untouched, self._unscaled, values / self._factors)
        self._unscaled = self._factors = None
        self._refresh_derived(self._model)

    def _refresh_derived(self, model: Any) -> None:
        """Updates model constants computed from ``attribute`` at compile time."""

    def _reset_env_preprocess(self, tensordict: TensorDictBase | None) -> TensorDictBase | None:
        tensordict = super()._reset_env_preprocess(tensordict)
        self._remove_factors()
        return tensordict

    def _reset(
        self, tensordict: TensorDictBase, tensordict_reset: TensorDictBase
    ) -> TensorDictBase:
        self._apply_factors()
        return tensordict_reset

    def _step(self, tensordict: TensorDictBase, next_tensordict: TensorDictBase) -> TensorDictBase:
        return next_tensordict

    def close(self) -> None:
        self._remove_factors()
        super().close()

    def __getstate__(self) -> dict[str, Any]:
        # A copy in another process scales that process's model, from the values it finds there.
        state = super().__getstate__()
        state.update(_model=None, _rows=[], _unscaled=None, _factors=None)
        return state

    def _format_scale(self) -> str:
        if isinstance(self._scale, Mapping):
            items = ", ".join(
                f"{names[0]!r}: {_format_factor(low, high)}" for names, low, high in self._groups
            )
            return "{" + items + "}"
        _, low, high = self._groups[0]
        return _format_factor(low, high)

    def __repr__(self) -> str:
        fields = f"scale={self._format_scale()}"
        if not isinstance(self._scale, Mapping):
            elements = self._elements if self._elements == "all" else list(self._elements)
            fields += f", {self._element_label}={elements!r}"
        if type(self) is PhysicsScaling:
            fields = f"attribute={self.attribute!r}, {fields}"
        return f"{type(self).__name__}({fields})"


class MassScaling(PhysicsScaling):
    """Scales body masses (``body_mass``) of the MuJoCo model behind an env.

    The paper's dynamics-mismatch protocol scales every body mass by a factor in
    ``{0.25, ..., 1.75}``. Inertias are left as they are (scale
    ``body_inertia`` with :class:`PhysicsScaling` for a uniform density
    change). The model's ``body_subtreemass``, which MuJoCo computes once at
    compile time, is updated with the masses: dm_control and gymnasium read
    centre-of-mass positions and velocities (``subtree_com``,
    ``subtree_linvel``, the speed in ``cheetah_run``'s reward) through it, and
    a stale value would scale those readings by the mass factor.

    Args:
        scale: a factor (finite, > 0), a ``[low, high]`` range resampled at
            every reset, or a mapping from body name to factor or range.
        bodies: ``"all"`` (every body, the massless world body included) or a
            list of body names.

    Examples:
        >>> from torchrl.envs import DMControlEnv, TransformedEnv
        >>> env = TransformedEnv(DMControlEnv("finger", "spin"), MassScaling(1.5))
        >>> _ = env.reset()
        >>> env.transform
        MassScaling(scale=1.5, bodies='all')
        >>> env = TransformedEnv(
        ...     DMControlEnv("finger", "spin"), MassScaling({"spinner": [0.5, 2.0]})
        ... )
    """

    def __init__(self, scale: Scale, bodies: str | Sequence[str] = "all") -> None:
        super().__init__("body_mass", scale, elements=bodies)

    _element_label = "bodies"

    def _refresh_derived(self, model: Any) -> None:
        subtree_mass = model.body_mass.copy()
        # Children come after their parent in MuJoCo's body order.
        for body in range(model.nbody - 1, 0, -1):
            subtree_mass[model.body_parentid[body]] += subtree_mass[body]
        model.body_subtreemass[:] = subtree_mass


class FrictionScaling(PhysicsScaling):
    """Scales geom friction coefficients (``geom_friction``: sliding, torsional, rolling).

    Args:
        scale: a factor (finite, > 0), a ``[low, high]`` range resampled at
            every reset, or a mapping from geom name to factor or range.
        geoms: ``"all"`` or a list of geom names.

    Examples:
        >>> from torchrl.envs import GymEnv, TransformedEnv
        >>> env = TransformedEnv(GymEnv("HalfCheetah-v5"), FrictionScaling(0.5))
    """

    def __init__(self, scale: Scale, geoms: str | Sequence[str] = "all") -> None:
        super().__init__("geom_friction", scale, elements=geoms)

    _element_label = "geoms"


class DampingScaling(PhysicsScaling):
    """Scales joint damping (``dof_damping``); a joint name selects all of its dofs.

    Args:
        scale: a factor (finite, > 0), a ``[low, high]`` range resampled at
            every reset, or a mapping from joint name to factor or range.
        joints: ``"all"`` or a list of joint names.

    Examples:
        >>> from torchrl.envs import DMControlEnv, TransformedEnv
        >>> env = TransformedEnv(DMControlEnv("finger", "spin"), DampingScaling({"hinge": 2.0}))
    """

    def __init__(self, scale: Scale, joints: str | Sequence[str] = "all") -> None:
        super().__init__("dof_damping", scale, elements=joints)

    _element_label = "joints"


class ActuatorGearScaling(PhysicsScaling):
    """Scales actuator gear (``actuator_gear``), i.e. the force an action produces.

    Args:
        scale: a factor (finite, > 0), a ``[low, high]`` range resampled at
            every reset, or a mapping from actuator name to factor or range.
        actuators: ``"all"`` or a list of actuator names.

    Examples:
        >>> from torchrl.envs import GymEnv, TransformedEnv
        >>> env = TransformedEnv(GymEnv("HalfCheetah-v5"), ActuatorGearScaling(0.8))
    """

    def __init__(self, scale: Scale, actuators: str | Sequence[str] = "all") -> None:
        super().__init__("actuator_gear", scale, elements=actuators)

    _element_label = "actuators"
