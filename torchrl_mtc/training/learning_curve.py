"""Learning-curve PNG from a run's ``metrics.csv``."""

from __future__ import annotations

import csv
from pathlib import Path


def plot_learning_curve(metrics_csv: str | Path, png_path: str | Path, title: str | None = None) -> Path:
    """Plots train and eval returns (and eval success, when logged) against frames."""
    import matplotlib

    matplotlib.use("Agg")
    from matplotlib.figure import Figure

    with open(metrics_csv, newline="") as handle:
        rows = list(csv.DictReader(handle))
    figure = Figure(figsize=(7, 4), tight_layout=True)
    axis = figure.add_subplot()
    for column, style in (("train_return", "-"), ("eval_return", "o-")):
        points = [(float(r["frames"]), float(r[column])) for r in rows if r.get(column)]
        if points:
            frames, values = zip(*points, strict=True)
            axis.plot(frames, values, style, label=column.replace("_", " "), markersize=3)
    axis.set_xlabel("environment frames")
    axis.set_ylabel("return")
    success = [(float(r["frames"]), float(r["eval_success"])) for r in rows if r.get("eval_success")]
    if success:
        twin = axis.twinx()
        frames, values = zip(*success, strict=True)
        twin.plot(frames, values, "s--", color="tab:green", label="eval success", markersize=3)
        twin.set_ylabel("success rate")
        twin.set_ylim(-0.05, 1.05)
    axis.legend(loc="upper left")
    axis.grid(alpha=0.3)
    if title:
        axis.set_title(title)
    png_path = Path(png_path)
    figure.savefig(png_path, dpi=110)
    return png_path
