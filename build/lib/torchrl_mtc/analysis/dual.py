r"""The total-correlation dual's schedule, measured from the training logs.

Adam moves :math:`\log\alpha` by about its learning rate per update while the sign of its gradient
holds (the bound below :math:`I_p`), so

.. math::

    \alpha_t \approx \alpha_0 \exp(\kappa\, \eta_\alpha\, t)

with :math:`\kappa` about 1 (at most :math:`(1 - \beta_1) / \sqrt{1 - \beta_2}`, 3.2 with Adam's
defaults, for gradients that jump).
"""

from __future__ import annotations

from collections import defaultdict
from collections.abc import Sequence

import numpy as np

from torchrl_mtc import metrics
from torchrl_mtc.analysis.runs import DualLog, note
from torchrl_mtc.analysis.tables import in_paper_order

__all__ = ["dual_curves", "dual_rate", "dual_rates"]


def dual_rate(log: DualLog) -> float:
    r"""The run's measured :math:`\kappa`: the largest :math:`\ln(\alpha_t / \alpha_0) / (\eta_\alpha t)`
    over its logged rows, ``t`` its updates."""
    return max(np.log(float(row["alpha"]) / log.alpha_init) / (log.alpha_lr * int(row["updates"])) for row in log.rows)


def dual_rates(logs: Sequence[DualLog]) -> list[dict]:
    """``dual_rates.csv``'s rows: per run its settings, :func:`dual_rate`, the first frame at which
    its bound reached I_p (empty if never) and its last logged alpha and bound."""
    rates = []
    for log in logs:
        reached = [int(row["frames"]) for row in log.rows if float(row["bound"]) >= log.target_bound]
        rates.append({
            "task": log.task, "method": log.method, "seed": log.seed, "alpha_init": log.alpha_init,
            "alpha_lr": log.alpha_lr, "target_bound": log.target_bound, "kappa": f"{dual_rate(log):.3f}",
            "first_frames_at_target": reached[0] if reached else "",
            "frames": max(int(row["frames"]) for row in log.rows), "final_alpha": log.rows[-1]["alpha"],
            "final_bound": log.rows[-1]["bound"],
        })
    return rates


def dual_curves(logs: Sequence[DualLog], confidence: float) -> tuple[list[dict], dict[str, dict[str, np.ndarray]]]:
    """The mean bound and alpha over seeds of each task and method with 2 seeds, at the frames
    every seed logged, beside the ceiling ``alpha_init * exp(alpha_lr * t)``.

    Returns ``dual.csv``'s rows and, per ``"<task> <method>"``, the ``frames``, the bound's
    ``gap`` to I_p, ``alpha`` (``[seeds, frames]`` each) and the ``ceiling`` that
    :func:`torchrl_mtc.metrics.plot_dual_schedules` draws.
    """
    cells: dict[tuple[str, str], dict[int, DualLog]] = defaultdict(dict)
    settings: dict[tuple[str, str], DualLog] = {}  # the last run read of each cell: its seeds share them
    for log in logs:
        cells[log.task, log.method][log.seed] = log
        settings[log.task, log.method] = log
    rows, curves = [], {}
    for task in sorted({task for task, _ in cells}):
        for method in in_paper_order({method for t, method in cells if t == task}):
            seeds = cells[task, method]
            if len(seeds) < 2:
                note(f"{task} {method} is in dual_rates.csv only: dual.csv's intervals need 2 seeds")
                continue
            by_frames = {
                seed: {int(row["frames"]): (int(row["updates"]), float(row["alpha"]), float(row["bound"]))
                       for row in log.rows}
                for seed, log in seeds.items()
            }
            frames = sorted(set.intersection(*(set(values) for values in by_frames.values())))
            last = settings[task, method]
            values = np.array([[by_frames[seed][f] for f in frames] for seed in sorted(seeds)])
            updates, alpha, bound = values[..., 0].mean(0), values[..., 1], values[..., 2]
            ceiling = last.alpha_init * np.exp(last.alpha_lr * updates)
            curves[f"{task} {method}"] = {
                "frames": frames, "gap": bound - last.target_bound, "alpha": alpha, "ceiling": ceiling
            }
            bound_mean, bound_ci = metrics.mean_confidence_interval(bound, confidence=confidence)
            alpha_mean, alpha_ci = metrics.mean_confidence_interval(alpha, confidence=confidence)
            for index, frame in enumerate(frames):
                rows.append({
                    "task": task, "method": method, "frames": frame, "updates": int(updates[index]),
                    "bound_mean": bound_mean[index], "bound_ci": bound_ci[index],
                    "alpha_mean": alpha_mean[index], "alpha_ci": alpha_ci[index],
                    "alpha_ceiling": ceiling[index], "target_bound": last.target_bound, "seeds": len(seeds),
                })
    return rows, curves
