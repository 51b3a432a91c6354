"""PNG figures in the style of the paper's evaluation.

Figures are drawn on :class:`matplotlib.figure.Figure` objects rendered by the Agg
canvas, so no ``pyplot`` state or global backend is touched and no display is needed.
Every function writes one PNG and returns its path.
"""

from __future__ import annotations

import os
import re
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
import torch
from numpy.typing import ArrayLike

from torchrl_mtc.metrics._arrays import as_score_dict, to_numpy
from torchrl_mtc.metrics.statistics import (
    IntervalEstimate,
    PerformanceProfile,
    mean_confidence_interval,
)

if TYPE_CHECKING:
    from torchrl_mtc.envs.sweeps import PerturbationSweep

__all__ = [
    "plot_dual_schedules",
    "plot_frame_strips",
    "plot_interval_curves",
    "plot_interval_estimates",
    "plot_learning_curves",
    "plot_normalised_sizes",
    "plot_performance_profiles",
    "plot_robustness_curves",
    "plot_trajectories",
]


def _figure(width: float, height: float, rows: int = 1):
    from matplotlib.figure import Figure

    figure = Figure(figsize=(width, height), layout="constrained")
    return figure, figure.subplots(rows, 1, sharex=True, squeeze=False)[:, 0]


def _save(figure, path: str | os.PathLike) -> Path:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    figure.savefig(path, format="png", dpi=120)
    return path


def _plot_band(
    axis, x: ArrayLike, center: ArrayLike, lower: ArrayLike, upper: ArrayLike, **line
) -> str:
    """Draws ``center`` against ``x`` and, in its colour, the band from ``lower`` to ``upper``.

    ``line`` are the line's keyword arguments (label, colour, marker); its colour is returned.
    """
    (drawn,) = axis.plot(x, center, **line)
    axis.fill_between(x, lower, upper, color=drawn.get_color(), alpha=0.2)
    return drawn.get_color()


def _check_methods(values: Mapping, name: str) -> None:
    if not values:
        raise ValueError(f"{name} is empty: expected at least one method.")


def plot_trajectories(
    states: Mapping[str, ArrayLike | torch.Tensor],
    actions: Mapping[str, ArrayLike | torch.Tensor],
    path: str | os.PathLike,
    state_dims: Sequence[int] = (0,),
    action_dims: Sequence[int] = (0,),
    num_steps: int | None = None,
) -> Path:
    """State and action trajectories of several methods (paper, Figure 1).

    One subplot per chosen dimension (state dimensions first, then action dimensions),
    time step on the x axis, one line per method.

    Args:
        states: ``{method: [T, obs_dim]}`` states of one trajectory per method.
        actions: ``{method: [T, act_dim]}`` actions, same methods as ``states``.
        path: the PNG file to write.
        state_dims: state dimensions to plot.
        action_dims: action dimensions to plot.
        num_steps: plot only the first ``num_steps`` steps (all when ``None``).

    Returns:
        ``path`` as a :class:`~pathlib.Path`.

    Examples:
        >>> import numpy as np, tempfile, os
        >>> t = np.linspace(0, 20, 200)[:, None]
        >>> out = os.path.join(tempfile.mkdtemp(), "trajectories.png")
        >>> plot_trajectories({"mtc": np.sin(t)}, {"mtc": np.cos(t)}, out).stat().st_size > 0
        True
    """
    _check_methods(states, "states")
    if set(states) != set(actions):
        raise ValueError(
            f"states and actions name different methods: {sorted(states)} != {sorted(actions)}."
        )
    if not state_dims and not action_dims:
        raise ValueError("state_dims and action_dims are both empty: nothing to plot.")
    if num_steps is not None and num_steps <= 0:
        raise ValueError(f"num_steps must be positive, got {num_steps}.")
    panels = [("state", states, dim) for dim in state_dims]
    panels += [("action", actions, dim) for dim in action_dims]
    figure, axes = _figure(8.0, 1.8 * len(panels), rows=len(panels))
    for axis, (kind, values, dim) in zip(axes, panels, strict=True):
        for method in states:
            array = to_numpy(values[method])
            array = array[:, None] if array.ndim == 1 else array
            if array.ndim != 2 or not 0 <= dim < array.shape[1]:
                raise ValueError(
                    f"{kind} dimension {dim} is out of range for {method!r} with "
                    f"{kind}s of shape {array.shape}."
                )
            axis.plot(array[:num_steps, dim], label=method, linewidth=1.0)
        axis.set_ylabel(f"{kind} {dim}")
    axes[-1].set_xlabel("time step")
    axes[0].legend(loc="upper right", fontsize="small", ncols=min(len(states), 6))
    return _save(figure, path)


def plot_interval_curves(
    x: ArrayLike,
    scores: Mapping[str, ArrayLike],
    path: str | os.PathLike,
    confidence: float = 0.9,
    xlabel: str = "x",
    ylabel: str = "score",
    title: str | None = None,
    marker: str | None = "o",
) -> Path:
    """One line per method against ``x``: the mean over seeds, with its Student-t band.

    Args:
        x: ``[num_points]`` positions (noise levels, frames, prediction horizons, ...).
        scores: ``{method: [num_seeds, num_points]}``.
        path: the PNG file to write.
        confidence: coverage of the bands
            (:func:`~torchrl_mtc.metrics.mean_confidence_interval`).
        xlabel, ylabel, title: axis labels and figure title.
        marker: matplotlib marker of the points (``None``: a plain line).

    Returns:
        ``path`` as a :class:`~pathlib.Path`.

    Examples:
        >>> import tempfile, os
        >>> out = os.path.join(tempfile.mkdtemp(), "nll.png")
        >>> plot_interval_curves([3, 5], {"mtc": [[1.0, 1.5], [1.2, 1.4]]}, out, xlabel="t").exists()
        True
    """
    x = to_numpy(x).astype(np.float64)
    arrays = as_score_dict(scores, "scores")
    for method, array in arrays.items():
        if x.ndim != 1 or array.shape[1] != x.size:
            raise ValueError(
                f"scores[{method!r}] has {array.shape[1]} points but x has shape {x.shape}."
            )
    figure, (axis,) = _figure(5.0, 3.5)
    for method, array in arrays.items():
        mean, half_width = mean_confidence_interval(array, confidence=confidence)
        _plot_band(axis, x, mean, mean - half_width, mean + half_width, marker=marker, label=method)
    axis.set_xlabel(xlabel)
    axis.set_ylabel(ylabel)
    if title is not None:
        axis.set_title(title)
    axis.legend(fontsize="small")
    return _save(figure, path)


def plot_dual_schedules(
    curves: Mapping[str, Mapping[str, ArrayLike]],
    path: str | os.PathLike,
    confidence: float = 0.9,
    title: str | None = None,
) -> Path:
    """The total-correlation dual over training: the bound's gap to I_p, and alpha with its ceiling.

    Runs of tasks with different I_p share the figure through the gap C - I_p (0: the
    constraint binds).

    Args:
        curves: ``{label: {"frames": [P], "gap": [S, P], "alpha": [S, P], "ceiling": [P]}}``
            with S seeds: the bound's gap C - I_p and the multiplier alpha of every seed at each
            of the P frames, and the alpha the dual's optimiser reaches by then when it moves
            log alpha by its learning rate at every update (``alpha_init * exp(alpha_lr * t)``).
        path: the PNG file to write.
        confidence: coverage of the bands around the means over seeds.
        title: figure title.

    Returns:
        ``path`` as a :class:`~pathlib.Path`.

    Examples:
        >>> import tempfile, os
        >>> out = os.path.join(tempfile.mkdtemp(), "dual.png")
        >>> curve = {"frames": [1, 2], "gap": [[-2.0, 0.0], [-1.0, -0.1]],
        ...          "alpha": [[1e-6, 2e-6], [1e-6, 3e-6]], "ceiling": [1e-6, 4e-6]}
        >>> plot_dual_schedules({"walker_walk mtc": curve}, out).exists()
        True
    """
    _check_methods(curves, "curves")
    figure, (gap_axis, alpha_axis) = _figure(6.5, 6.0, rows=2)
    for label, curve in curves.items():
        frames = to_numpy(curve["frames"]).astype(np.float64)
        gap = to_numpy(curve["gap"]).astype(np.float64)
        log_alpha = np.log10(to_numpy(curve["alpha"]).astype(np.float64))
        for name, values in (("gap", gap), ("alpha", log_alpha)):
            if values.ndim != 2 or values.shape[1] != frames.size:
                raise ValueError(
                    f"curves[{label!r}][{name!r}] must be [seeds, {frames.size}], got {values.shape}."
                )
        mean, half = mean_confidence_interval(gap, confidence=confidence)
        color = _plot_band(gap_axis, frames, mean, mean - half, mean + half, label=label)
        mean, half = mean_confidence_interval(log_alpha, confidence=confidence)
        lower, upper = 10 ** (mean - half), 10 ** (mean + half)
        _plot_band(alpha_axis, frames, 10**mean, lower, upper, color=color, label=label)
        alpha_axis.plot(frames, to_numpy(curve["ceiling"]), color=color, linestyle="--")
    gap_axis.axhline(0.0, color="black", linestyle=":", label="C = I_p")
    gap_axis.set_ylabel("bound C - I_p (nats)")
    gap_axis.legend(fontsize="small")
    alpha_axis.set_yscale("log")
    alpha_axis.set_ylabel("alpha (dashed: alpha_init exp(lr t))")
    alpha_axis.set_xlabel("frames")
    if title is not None:
        gap_axis.set_title(title)
    return _save(figure, path)


def plot_robustness_curves(
    levels: ArrayLike,
    scores: Mapping[str, ArrayLike],
    path: str | os.PathLike,
    confidence: float = 0.9,
    xlabel: str | None = None,
    ylabel: str = "normalised score",
    title: str | None = None,
    *,
    sweep: PerturbationSweep | None = None,
) -> Path:
    """Score against perturbation level with a confidence band (paper, Figure 2).

    Each line is the mean over seeds, the band its Student-t interval
    (:func:`~torchrl_mtc.metrics.mean_confidence_interval`).

    Args:
        levels: ``[num_levels]`` perturbation strengths (noise std, mass scale, ...).
        scores: ``{method: [num_seeds, num_levels]}``, e.g. per-seed normalised scores
            averaged over tasks.
        path: the PNG file to write.
        confidence: coverage of the bands.
        xlabel: x axis label; ``None``: the sweep's own label, with its unit (e.g.
            ``"action delay (steps)"``), else ``"perturbation level"``.
        ylabel: y axis label.
        title: figure title.
        sweep: the :class:`~torchrl_mtc.envs.PerturbationSweep` whose levels these are.

    Returns:
        ``path`` as a :class:`~pathlib.Path`.

    Examples:
        >>> import numpy as np, tempfile, os
        >>> from torchrl_mtc.envs import RWRL_SWEEPS
        >>> out = os.path.join(tempfile.mkdtemp(), "robustness.png")
        >>> scores = {"mtc": [[1.0, 0.8], [0.9, 0.7]]}
        >>> plot_robustness_curves([0, 2], scores, out, sweep=RWRL_SWEEPS["action_delay"]).exists()
        True
    """
    if xlabel is None:
        xlabel = sweep.label if sweep is not None else "perturbation level"
    return plot_interval_curves(levels, scores, path, confidence, xlabel, ylabel, title)


def plot_learning_curves(
    frames: ArrayLike,
    returns: Mapping[str, ArrayLike],
    path: str | os.PathLike,
    confidence: float = 0.9,
    ylabel: str = "evaluation return",
    title: str | None = None,
) -> Path:
    """Evaluation return against training frames, mean over seeds with a confidence band.

    Args:
        frames: ``[num_evaluations]`` frames at which every seed was evaluated.
        returns: ``{method: [num_seeds, num_evaluations]}`` evaluation returns.
        path: the PNG file to write.
        confidence: coverage of the Student-t bands.
        ylabel: y axis label.
        title: figure title.

    Returns:
        ``path`` as a :class:`~pathlib.Path`.

    Examples:
        >>> import tempfile, os
        >>> out = os.path.join(tempfile.mkdtemp(), "learning_curves.png")
        >>> returns = {"mtc": [[10.0, 300.0], [20.0, 250.0]], "sac": [[5.0, 200.0], [8.0, 260.0]]}
        >>> plot_learning_curves([10_000, 20_000], returns, out).exists()
        True
    """
    return plot_interval_curves(frames, returns, path, confidence, "frames", ylabel, title)


def _wrap_label(label: str, width: int) -> str:
    """``label`` in lines of at most ``width`` characters where its pieces allow, broken at spaces
    and after underscores, so that a method name is split between its words rather than inside one.

    Examples:
        >>> print(_wrap_label("mtc_noa_fast_dual seed 0", 14))
        mtc_noa_fast_
        dual seed 0
    """
    lines, line = [], ""
    for word in label.split():
        for index, piece in enumerate(re.findall(r"[^_]*_|[^_]+", word)):
            joined = f"{line} {piece}" if index == 0 and line else line + piece
            if line and len(joined) > width:
                lines.append(line)
                joined = piece
            line = joined
    return "\n".join(lines + [line])


def plot_frame_strips(
    frames: Mapping[str, ArrayLike],
    path: str | os.PathLike,
    steps: Sequence[int] | None = None,
) -> Path:
    """Rendered frames of several methods side by side: one row per method, one column per step.

    Args:
        frames: ``{method: [num_frames, height, width, 3]}`` uint8 frames, the same number
            for every method.
        path: the PNG file to write.
        steps: the time step of each column, written above it (default ``0, 1, ...``).

    Returns:
        ``path`` as a :class:`~pathlib.Path`.

    Examples:
        >>> import numpy as np, tempfile, os
        >>> out = os.path.join(tempfile.mkdtemp(), "frames.png")
        >>> strips = {"mtc": np.zeros((3, 24, 32, 3), np.uint8), "sac": np.ones((3, 24, 32, 3), np.uint8)}
        >>> plot_frame_strips(strips, out, steps=[0, 50, 100]).exists()
        True
    """
    _check_methods(frames, "frames")
    arrays = {method: np.asarray(strip) for method, strip in frames.items()}
    counts = {method: strip.shape[0] for method, strip in arrays.items()}
    for method, strip in arrays.items():
        if strip.ndim != 4 or strip.shape[-1] != 3:
            raise ValueError(f"frames[{method!r}] has shape {strip.shape}; expected [n, height, width, 3].")
    if len(set(counts.values())) != 1:
        raise ValueError(f"every method needs the same number of frames, got {counts}.")
    columns = next(iter(counts.values()))
    steps = list(range(columns)) if steps is None else list(steps)
    if len(steps) != columns:
        raise ValueError(f"got {len(steps)} steps for {columns} frames per method.")
    from matplotlib.figure import Figure

    height, width = next(iter(arrays.values())).shape[1:3]
    scale = 1.6 / width
    figure = Figure(figsize=(columns * width * scale, len(arrays) * (height * scale + 0.25)), layout="constrained")
    axes = figure.subplots(len(arrays), columns, squeeze=False)
    for row, (method, strip) in enumerate(arrays.items()):
        for column in range(columns):
            axis = axes[row, column]
            axis.imshow(strip[column])
            axis.set_xticks([])
            axis.set_yticks([])
            if row == 0:
                axis.set_title(f"step {steps[column]}", fontsize="small")
        # a row is about 1.5 inches tall: a long label would run past it
        axes[row, 0].set_ylabel(_wrap_label(method, 14), fontsize="small")
    return _save(figure, path)


def plot_normalised_sizes(
    sizes: Mapping[str, ArrayLike],
    task_names: Sequence[str],
    path: str | os.PathLike,
    confidence: float = 0.9,
) -> Path:
    """Grouped bars of normalised compressed sizes per task (paper, Figure 3).

    One group per task, one bar per method: the mean over trajectories with its
    Student-t interval as error bar.

    Args:
        sizes: ``{method: [num_trajectories, num_tasks]}`` sizes, e.g. from
            :func:`~torchrl_mtc.metrics.normalise_by_largest`.
        task_names: one name per task.
        path: the PNG file to write.
        confidence: coverage of the error bars.

    Returns:
        ``path`` as a :class:`~pathlib.Path`.

    Examples:
        >>> import tempfile, os
        >>> out = os.path.join(tempfile.mkdtemp(), "sizes.png")
        >>> plot_normalised_sizes({"mtc": [0.5, 0.6], "sac": [0.9, 1.0]}, ["walker"], out).exists()
        True
    """
    arrays = as_score_dict(sizes, "sizes")
    num_tasks = next(iter(arrays.values())).shape[1]
    if len(task_names) != num_tasks:
        raise ValueError(
            f"got {len(task_names)} task names for {num_tasks} tasks: {list(task_names)}."
        )
    width = 0.8 / len(arrays)
    positions = np.arange(num_tasks)
    figure, (axis,) = _figure(max(4.0, 1.2 * num_tasks), 3.5)
    for index, (method, array) in enumerate(arrays.items()):
        mean, half_width = mean_confidence_interval(array, confidence=confidence)
        offset = (index - (len(arrays) - 1) / 2) * width
        axis.bar(positions + offset, mean, width, yerr=half_width, capsize=3, label=method)
    axis.set_xticks(positions, list(task_names), rotation=30, ha="right")
    axis.set_ylabel("normalised compressed size")
    axis.legend(fontsize="small")
    return _save(figure, path)


def plot_interval_estimates(
    estimates: Mapping[str, IntervalEstimate],
    path: str | os.PathLike,
    xlabel: str = "IQM of normalised score",
) -> Path:
    """Horizontal bars of point estimates with their confidence intervals.

    Args:
        estimates: ``{method: IntervalEstimate}``, e.g. from
            :func:`~torchrl_mtc.metrics.interquartile_mean`.
        path: the PNG file to write.
        xlabel: x axis label.

    Returns:
        ``path`` as a :class:`~pathlib.Path`.

    Examples:
        >>> import tempfile, os
        >>> out = os.path.join(tempfile.mkdtemp(), "iqm.png")
        >>> plot_interval_estimates({"mtc": IntervalEstimate(0.9, 0.8, 0.95)}, out).exists()
        True
    """
    _check_methods(estimates, "estimates")
    methods = list(estimates)
    points = np.array([estimates[m].point for m in methods])
    errors = np.array(
        [
            [estimates[m].point - estimates[m].lower, estimates[m].upper - estimates[m].point]
            for m in methods
        ]
    ).T
    if np.any(errors < 0):
        raise ValueError(f"every interval must contain its point estimate, got {dict(estimates)}.")
    figure, (axis,) = _figure(5.0, 0.5 * len(methods) + 1.2)
    axis.barh(np.arange(len(methods)), points, xerr=errors, capsize=4, color="C0", alpha=0.7)
    axis.set_yticks(np.arange(len(methods)), methods)
    axis.invert_yaxis()
    axis.set_xlabel(xlabel)
    return _save(figure, path)


def plot_performance_profiles(
    profiles: Mapping[str, PerformanceProfile],
    path: str | os.PathLike,
    xlabel: str = r"normalised score $\tau$",
) -> Path:
    """Performance profiles ``P(score > tau)`` with their confidence bands.

    Args:
        profiles: ``{method: PerformanceProfile}``, e.g. from
            :func:`~torchrl_mtc.metrics.performance_profiles`.
        path: the PNG file to write.
        xlabel: x axis label.

    Returns:
        ``path`` as a :class:`~pathlib.Path`.

    Examples:
        >>> import numpy as np, tempfile, os
        >>> out = os.path.join(tempfile.mkdtemp(), "profiles.png")
        >>> taus = np.array([0.0, 1.0])
        >>> profile = PerformanceProfile(taus, np.array([1.0, 0.2]), taus * 0, taus * 0 + 1)
        >>> plot_performance_profiles({"mtc": profile}, out).exists()
        True
    """
    _check_methods(profiles, "profiles")
    figure, (axis,) = _figure(5.0, 3.5)
    for method, profile in profiles.items():
        _plot_band(axis, profile.taus, profile.fraction, profile.lower, profile.upper, label=method)
    axis.set_xlabel(xlabel)
    axis.set_ylabel(r"fraction of runs with score $> \tau$")
    axis.set_ylim(0.0, 1.02)
    axis.legend(fontsize="small")
    return _save(figure, path)
