"""Learning-curve PNG from a run's ``metrics.csv``: returns, and what MTC's regulariser does."""

from __future__ import annotations

import csv
from collections.abc import Sequence
from pathlib import Path


def _series(rows: Sequence[dict[str, str]], column: str) -> tuple[list[float], list[float]]:
    points = [(float(r["frames"]), float(r[column])) for r in rows if r.get(column)]
    return ([p[0] for p in points], [p[1] for p in points]) if points else ([], [])


def plot_learning_curve(
    metrics_csv: str | Path,
    png_path: str | Path,
    title: str | None = None,
    target_bound: float | None = None,
) -> Path:
    """Plots returns (and eval success) against frames; for MTC runs also the regulariser.

    A run that logs the bound gets a second panel: the total-correlation bound C against its
    target ``target_bound`` (I_p), and the multipliers alpha (total correlation) and beta
    (entropy temperature) on a log scale, so that one sees the dual at work: alpha grows while
    the bound is below I_p. Runs without a bound (SAC) show beta alone.
    """
    import matplotlib

    matplotlib.use("Agg")
    from matplotlib.figure import Figure

    with open(metrics_csv, newline="") as handle:
        rows = list(csv.DictReader(handle))
    has_bound = bool(_series(rows, "bound")[0])
    has_beta = bool(_series(rows, "beta")[0])
    panels = 1 + (has_bound or has_beta)
    figure = Figure(figsize=(7, 3.6 * panels), tight_layout=True)
    axis = figure.add_subplot(panels, 1, 1)
    for column, style in (("train_return", "-"), ("eval_return", "o-")):
        frames, values = _series(rows, column)
        if frames:
            axis.plot(frames, values, style, label=column.replace("_", " "), markersize=3)
    axis.set_xlabel("environment frames")
    axis.set_ylabel("return")
    frames, values = _series(rows, "eval_success")
    if frames:
        twin = axis.twinx()
        twin.plot(frames, values, "s--", color="tab:green", label="eval success", markersize=3)
        twin.set_ylabel("success rate")
        twin.set_ylim(-0.05, 1.05)
    axis.legend(loc="upper left")
    axis.grid(alpha=0.3)
    if title:
        axis.set_title(title)
    if panels == 2:
        lower = figure.add_subplot(panels, 1, 2, sharex=axis)
        if has_bound:
            lower.plot(*_series(rows, "bound"), color="tab:purple", label="bound C")
            if target_bound is not None:
                lower.axhline(target_bound, color="tab:purple", linestyle=":", label=f"I_p = {target_bound:g}")
            lower.set_ylabel("bound C (nats)")
        lower.set_xlabel("environment frames")
        lower.grid(alpha=0.3)
        # Without a bound the multipliers take the panel's own axis, not an empty one beside it.
        multipliers = lower.twinx() if has_bound else lower
        for column, color in (("alpha", "tab:red"), ("beta", "tab:orange")):
            frames, values = _series(rows, column)
            if frames and all(v > 0 for v in values):
                multipliers.plot(frames, values, "--", color=color, label=column)
        multipliers.set_yscale("log")
        multipliers.set_ylabel("alpha (TC), beta (entropy)" if has_bound else "beta (entropy)")
        axes = (lower, multipliers) if has_bound else (lower,)
        handles = [handle for each in axes for handle in each.get_legend_handles_labels()[0]]
        labels = [label for each in axes for label in each.get_legend_handles_labels()[1]]
        lower.legend(handles, labels, loc="upper left", fontsize=8)
    png_path = Path(png_path)
    figure.savefig(png_path, dpi=110)
    return png_path
