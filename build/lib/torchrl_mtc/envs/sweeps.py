"""The perturbation sweeps of the paper's robustness experiments (section 5, appendix)."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any, get_type_hints

from torchrl_mtc.envs.perturbation import Perturbation

_COUNTS = frozenset(name for name, hint in get_type_hints(Perturbation).items() if hint is int)
"""The :class:`Perturbation` settings that take an integer: their levels are passed as ints."""


@dataclass(frozen=True)
class PerturbationSweep:
    """A perturbation and the levels it is evaluated at.

    The sweeps of each env family are in :data:`torchrl_mtc.envs.ENV_SUITES`
    (``env_suite(family).sweep(name)``).

    Args:
        name: the sweep's name, e.g. ``"obs_noise"``.
        parameter: the :class:`~torchrl_mtc.envs.Perturbation` setting that a level sets,
            e.g. ``"obs_noise_std"``.
        levels: the perturbation strengths, the unperturbed ``reference`` first.
        reference: the level at which the env is left unperturbed.
        label: x-axis label of the sweep's figures.
        settings: further ``Perturbation`` settings of some levels, e.g. the
            duration that goes with a probability of dropped values; a level without an
            entry sets ``parameter`` only.
    """

    name: str
    parameter: str
    levels: tuple[float, ...]
    reference: float
    label: str
    settings: Mapping[float, Mapping[str, Any]] = field(default_factory=dict, hash=False)

    def perturbation(self, level: float, base: Mapping[str, Any] | None = None) -> dict[str, Any]:
        """The ``Perturbation`` settings of ``level``, on top of ``base``.

        The reference level adds nothing, so the env is exactly the unperturbed one.

        Examples:
            >>> PAPER_SWEEPS["mass"].perturbation(0.5)
            {'mass_scale': 0.5}
            >>> PAPER_SWEEPS["mass"].perturbation(1.0, {"distractor_dim": 8})
            {'distractor_dim': 8}
            >>> RWRL_SWEEPS["obs_dropped"].perturbation(0.05)
            {'obs_dropped': 0.05, 'obs_dropped_duration': 5}
        """
        values = dict(base or {})
        if level != self.reference:
            counted = self.parameter in _COUNTS and float(level).is_integer()
            values[self.parameter] = int(level) if counted else float(level)
            values.update(self.settings.get(level, {}))
        return values

    def with_levels(self, levels: Sequence[float]) -> PerturbationSweep:
        """The same sweep at other levels."""
        if not levels:
            raise ValueError(f"sweep {self.name!r} needs at least one level.")
        return PerturbationSweep(
            self.name, self.parameter, tuple(levels), self.reference, self.label, self.settings
        )


PAPER_SWEEPS: dict[str, PerturbationSweep] = {
    "obs_noise": PerturbationSweep(
        "obs_noise",
        "obs_noise_std",
        (0.0, 0.02, 0.04, 0.06, 0.08, 0.1),
        0.0,
        r"observation noise $\sigma$",
    ),
    "action_noise": PerturbationSweep(
        "action_noise",
        "action_noise_std",
        (0.0, 0.1, 0.2, 0.3, 0.4, 0.5),
        0.0,
        r"action noise $\sigma$",
    ),
    "mass": PerturbationSweep(
        "mass", "mass_scale", (0.25, 0.5, 0.75, 1.0, 1.25, 1.5, 1.75), 1.0, "body mass scale"
    ),
    "distractors": PerturbationSweep(
        "distractors", "distractor_dim", (0, 4, 8, 16), 0, "distractor dimensions"
    ),
}
"""The DeepMind Control sweeps: observation noise, clipped action noise, body mass scale and
spurious distractor dimensions, each with its unperturbed reference level."""

METAWORLD_SWEEPS: dict[str, PerturbationSweep] = {
    **PAPER_SWEEPS,
    "action_noise": PAPER_SWEEPS["action_noise"].with_levels((0.0, 0.4, 0.8, 1.2, 1.6, 2.0)),
}
"""The Meta-World sweeps: as :data:`PAPER_SWEEPS`, with action noise up to 2.0 (paper appendix)."""


# The Real-World RL suite's combined challenge (Dulac-Arnold et al., 2020;
# realworldrl_suite/environments/realworld_env.py, get_combined_challenge): easy, medium, hard.
_RWRL_DELAYS = (0, 3, 6, 9)
_RWRL_PROBABILITIES = (0.0, 0.01, 0.05, 0.1)
_RWRL_DURATIONS = {0.01: 1, 0.05: 5, 0.1: 10}


def _rwrl_events(parameter: str, label: str) -> PerturbationSweep:
    """A sweep of dropped or stuck values: each probability level with its duration."""
    durations = {p: {f"{parameter}_duration": d} for p, d in _RWRL_DURATIONS.items()}
    return PerturbationSweep(parameter, parameter, _RWRL_PROBABILITIES, 0.0, label, durations)


RWRL_SWEEPS: dict[str, PerturbationSweep] = {
    "action_delay": PerturbationSweep(
        "action_delay", "action_delay", _RWRL_DELAYS, 0, "action delay (steps)"
    ),
    "obs_delay": PerturbationSweep(
        "obs_delay", "obs_delay", _RWRL_DELAYS, 0, "observation delay (steps)"
    ),
    "obs_dropped": _rwrl_events("obs_dropped", "dropped observation probability"),
    "action_dropped": _rwrl_events("action_dropped", "dropped action probability"),
    "obs_stuck": _rwrl_events("obs_stuck", "stuck observation probability"),
    "action_stuck": _rwrl_events("action_stuck", "stuck action probability"),
    "action_repeated": PerturbationSweep(
        "action_repeated", "action_repeated", (0, 1, 2), 0, "repeated steps per action"
    ),
    "mass_drift": PerturbationSweep(
        "mass_drift",
        "mass_drift",
        (0.0, 0.005, 0.01, 0.02),
        0.0,
        r"body mass random walk $\sigma$",
    ),
}
"""The Real-World RL suite's perturbations, each at its reference and the suite's combined
challenge levels easy, medium and hard: delays of 3, 6, 9 steps; dropped and stuck
observations with probability 0.01, 0.05, 0.1 for 1, 5, 10 steps; every action held 1, 2, 3
steps (``action_repeated`` 0, 1, 2: easy holds each action once, i.e. repeats nothing). The
combined challenge drops and sticks observations only; the action sweeps take the
observations' levels. ``mass_drift``, a random walk of the body mass scale
in [0.25, 1.75] during each episode with a standard deviation of 0.005, 0.01, 0.02 per step,
has levels of this package's choosing: the suite moves its physical parameters between
episodes, not during them, and perturbs lengths rather than masses in its combined
challenge."""

SWEEPS: dict[str, PerturbationSweep] = {**PAPER_SWEEPS, **RWRL_SWEEPS}
"""Every sweep by name, as DeepMind Control and gymnasium run them: the paper's and the
Real-World RL suite's. Meta-World's differ only in action noise's levels, not its reference."""
