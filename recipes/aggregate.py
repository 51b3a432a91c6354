"""Tables and figures of a sweep of training runs (paper Table 1, Figures 2 and 3, rliable).

    python recipes/aggregate.py multirun/<time>            # writes multirun/<time>/aggregate/
    python recipes/aggregate.py multirun/<time> --out results --reps 2000
    python recipes/aggregate.py multirun/<time> --paper docs/results/paper_table1.csv
    python recipes/aggregate.py multirun/<time> --frames 50000   # runs still training, at 50k
    python recipes/aggregate.py multirun/<time> --baseline sac mtc   # an ablation against both
    python recipes/aggregate.py runs --preregistered docs/results/walker_stand/preregistered.yaml

Every folder under the sweep holding ``config.yaml`` and ``metrics.csv`` is a run; its
``robustness*.csv`` (the paper's sweeps and any single sweep evaluated beside them),
``compressibility.csv``, ``predictability.csv``, ``trajectory.csv`` and ``episode.mp4``
(``evaluate.py``) are used when present. Runs are grouped by task and method (``algo.name``);
runs trained with distractors count as their own task. Scores are compared over the seeds
every method has on every task; ``comparison.csv`` sets each method against each baseline.
``--preregistered`` adds ``confirmation.csv`` / ``.md``: the hypotheses of that file tested on its
seeds only (:func:`write_confirmation`).
"""

from __future__ import annotations

import argparse
import csv
import re
import sys
from collections import defaultdict
from collections.abc import Collection, Iterator, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from numpy.typing import ArrayLike
from omegaconf import OmegaConf

from torchrl_mtc import metrics
from torchrl_mtc.envs import SWEEPS
from torchrl_mtc.evaluation import read_video_frames

#: The paper's column order (Table 1: MTC, RPC, RPC-Orig, LZ-SAC, SPAC, SAC; the pixel table
#: adds CURL and SAC-AE), then the ablations; other method names follow alphabetically.
METHOD_ORDER = (
    "mtc", "rpc", "rpc_orig", "lz_sac", "spac", "sac", "curl", "sac_ae", "mtc_noa", "sac_encoder",
    "mtc_fast_dual", "mtc_noa_fast_dual",
    "mtc_history", "sac_history",
)


def in_paper_order(methods) -> list[str]:
    """``methods`` sorted as the paper's tables lay them out.

    Examples:
        >>> in_paper_order({"sac", "foo", "mtc", "mtc_noa"})
        ['mtc', 'sac', 'mtc_noa', 'foo']
    """
    rank = {name: index for index, name in enumerate(METHOD_ORDER)}
    return sorted(methods, key=lambda name: (rank.get(name, len(rank)), name))


#: Time steps of each run's episode.mp4 shown side by side (3.5 s of walker, at 40 steps a second).
FRAME_STEPS = (0, 20, 40, 60, 80, 100, 120, 140)

# (task, method) -> seed -> samples of that run
Cells = Mapping[tuple[str, str], Mapping[int, Sequence[float]]]
# (task, metric, where on its curve) -> method -> one value per seed: what comparison.csv compares
SeedSamples = dict[tuple[str, str, str], dict[str, np.ndarray]]

#: The metrics that comparison.csv compares, and which way each is better.
BETTER = {
    "final_return": "higher",
    "robustness": "higher",
    "robustness_retained": "higher",
    "compressed_bytes": "lower",
    "predictability_nll": "lower",
}


@dataclass
class Run:
    """One training run of the sweep, with its final evaluation."""

    folder: Path
    task: str
    method: str
    seed: int
    final_return: float
    final_success: float | None
    #: frames of the final evaluation
    frames: int
    #: ``{frames: eval_return}`` of every evaluation during training
    evaluations: dict[int, float]


def _read_csv(path: Path) -> list[dict[str, str]]:
    with path.open(newline="") as file:
        return list(csv.DictReader(file))


def _write_csv(path: Path, rows: Sequence[Mapping], columns: Sequence[str]) -> None:
    with path.open("w", newline="") as file:
        writer = csv.DictWriter(file, fieldnames=list(columns))
        writer.writeheader()
        writer.writerows(rows)


def _evaluation_rows(runs: Sequence[Run], name: str) -> Iterator[dict[str, str]]:
    """The rows of the ``name`` CSV (``evaluate.py``) of every run that has one, runs in folder order."""
    for folder in sorted({r.folder for r in runs}):
        if (folder / name).exists():
            yield from _read_csv(folder / name)


def _robustness_rows(runs: Sequence[Run]) -> Iterator[dict[str, str]]:
    """The rows of every ``robustness*.csv`` of each run: ``robustness.csv`` and any further sweeps
    saved beside it (say ``robustness_rwrl.csv``), each perturbation in one file only."""
    for folder in sorted({r.folder for r in runs}):
        seen: dict[str, Path] = {}
        for path in sorted(folder.glob("robustness*.csv")):
            rows = _read_csv(path)
            for perturbation in sorted({row["perturbation"] for row in rows}):
                if perturbation in seen:
                    raise ValueError(
                        f"{folder} has the {perturbation} sweep in both {seen[perturbation].name} and "
                        f"{path.name}; keep one, or its episodes would count twice."
                    )
                seen[perturbation] = path
            yield from rows


def _note(message: str) -> None:
    """Tells on stderr what was left out of the aggregate, or why a result may mislead."""
    print(message, file=sys.stderr)


def run_folders(root: Path) -> list[Path]:
    """Every folder under ``root`` with a ``config.yaml`` and a ``metrics.csv``, evaluated or not."""
    return [path.parent for path in sorted(root.rglob("config.yaml")) if (path.parent / "metrics.csv").exists()]


def _task_name(config) -> str:
    """The run's task; runs trained with distractors count as their own task."""
    distractors = OmegaConf.select(config, "perturbation.distractor_dim", default=0) or 0
    return config.env.name + (f" ({distractors} distractors)" if distractors else "")


def find_runs(root: Path, frames: int | None = None) -> list[Run]:
    """The runs under ``root``: folders with ``config.yaml`` and an evaluated ``metrics.csv``.

    With ``frames``, a run's final evaluation is the one at ``frames`` (runs not evaluated there
    are left out, with a note) and its learning curve stops there.
    """
    runs = []
    for folder in run_folders(root):
        config = OmegaConf.load(folder / "config.yaml")
        evaluated = [row for row in _read_csv(folder / "metrics.csv") if row.get("eval_return")]
        if frames is not None:
            evaluated = [row for row in evaluated if int(row["frames"]) <= frames]
            if not evaluated or int(evaluated[-1]["frames"]) != frames:
                _note(f"skipping {folder}: no evaluation at {frames} frames yet")
                continue
        if not evaluated:
            _note(f"skipping {folder}: metrics.csv has no evaluation yet")
            continue
        task = _task_name(config)
        success = evaluated[-1].get("eval_success")
        runs.append(
            Run(
                folder,
                task,
                config.algo.name,
                int(config.seed),
                float(evaluated[-1]["eval_return"]),
                float(success) if success else None,
                int(evaluated[-1]["frames"]),
                {int(row["frames"]): float(row["eval_return"]) for row in evaluated},
            )
        )
    return runs


def _slug(task: str) -> str:
    """A file-name form of a task name: ``walker_stand (8 distractors)`` -> ``walker_stand_8_distractors``."""
    return re.sub(r"[^A-Za-z0-9]+", "_", task).strip("_")


def _by_task(runs: Sequence[Run]) -> dict[str, list[Run]]:
    """The runs of each task, tasks in alphabetical order."""
    by_task: dict[str, list[Run]] = defaultdict(list)
    for r in runs:
        by_task[r.task].append(r)
    return dict(sorted(by_task.items()))


def _frames_of(runs: Sequence[Run]) -> dict[tuple[str, str], str]:
    """``(task, method) -> frames`` of the final evaluations, ``"a-b"`` where the seeds differ."""
    frames: dict[tuple[str, str], set[int]] = defaultdict(set)
    for r in runs:
        frames[r.task, r.method].add(r.frames)
    for (task, method), values in sorted(frames.items()):
        if len(values) > 1:
            _note(
                f"{task} {method}: the seeds' final evaluations are at different frames "
                f"{sorted(values)}; their returns are compared anyway"
            )
    return {
        cell: str(min(values)) if len(values) == 1 else f"{min(values)}-{max(values)}"
        for cell, values in frames.items()
    }


def score_grid(cells: Cells) -> tuple[list[str], dict[str, np.ndarray], list[int]]:
    """``(tasks, {method: [seeds, tasks]}, seeds)`` of the per-run means of ``cells``.

    Only tasks that every method has, and seeds that every remaining cell has, are kept.
    """
    methods = in_paper_order({method for _, method in cells})
    tasks = sorted({task for task, _ in cells})
    complete = [task for task in tasks if all((task, method) in cells for method in methods)]
    for task in set(tasks) - set(complete):
        _note(f"leaving out {task}: not every method in {methods} has runs on it")
    seed_sets = [set(cells[task, method]) for task in complete for method in methods]
    seeds = sorted(set.intersection(*seed_sets)) if seed_sets else []
    arrays = {
        method: np.array(
            [[np.mean(cells[task, method][seed]) for task in complete] for seed in seeds]
        )
        for method in methods
    }
    return complete, arrays, seeds


def write_results_table(
    runs: Sequence[Run], out: Path, confidence: float, frames: Mapping[tuple[str, str], str]
) -> tuple[list[str], dict[str, np.ndarray]]:
    """``final_returns.csv`` (one row per run) and ``results_table.md`` / ``.csv`` (Table 1)."""
    _write_csv(
        out / "final_returns.csv",
        [
            {
                "task": r.task,
                "method": r.method,
                "seed": r.seed,
                "final_return": r.final_return,
                "final_success": "" if r.final_success is None else r.final_success,
                "frames": r.frames,
                "run": str(r.folder),
            }
            for r in runs
        ],
        ("task", "method", "seed", "final_return", "final_success", "frames", "run"),
    )
    cells: dict[tuple[str, str], dict[int, list[float]]] = defaultdict(dict)
    for r in runs:
        cells[r.task, r.method][r.seed] = [r.final_return]
    tasks, scores, seeds = score_grid(cells)
    if len(seeds) < 2:
        _note(f"no results table: confidence intervals need 2 seeds shared by all runs, got {seeds}")
        return tasks, {}
    (out / "results_table.md").write_text(
        metrics.results_table_markdown(scores, tasks, confidence=confidence)
    )
    rows = _final_return_rows(scores, tasks, confidence, frames)
    _write_csv(out / "results_table.csv", rows, ("task", "method", "mean", "ci", "seeds", "frames"))
    return tasks, scores


def _mean_and_ci(samples: ArrayLike, confidence: float) -> tuple[np.ndarray, np.ndarray]:
    """The mean over the first axis of ``samples`` and the half-width of its CI (NaN for one sample)."""
    samples = np.asarray(samples, dtype=np.float64)
    if len(samples) < 2:
        return samples.mean(axis=0), np.full(samples.shape[1:], np.nan)
    return metrics.mean_confidence_interval(samples, confidence=confidence)


def _interval_rows(
    values: Mapping[str, np.ndarray], axis: str, positions: Sequence, confidence: float, **columns
) -> list[dict]:
    """One ``method, <axis>, mean, ci`` row, with ``columns``, per method and position of ``values``.

    ``values`` maps each method to its samples at ``positions``, ``[samples, len(positions)]``.
    """
    rows = []
    for method, array in values.items():
        mean, half_width = _mean_and_ci(array, confidence)
        rows += [
            {**columns, "method": method, axis: position, "mean": mean[j], "ci": half_width[j]}
            for j, position in enumerate(positions)
        ]
    return rows


def _final_return_rows(
    scores: Mapping[str, np.ndarray],
    tasks: Sequence[str],
    confidence: float,
    frames: Mapping[tuple[str, str], str],
) -> list[dict]:
    """A ``task, method, mean, ci, seeds, frames`` row per task and method of the final returns."""
    seeds = len(next(iter(scores.values())))
    rows = _interval_rows(scores, "task", tasks, confidence, seeds=seeds)
    return [{**row, "frames": frames[row["task"], row["method"]]} for row in rows]


def write_rliable(
    scores: Mapping[str, np.ndarray], tasks: Sequence[str], out: Path, reps: int
) -> None:
    """IQM of the normalised final returns with stratified-bootstrap CIs, and performance profiles."""
    best = np.max([array.mean(axis=0) for array in scores.values()], axis=0)
    keep = best > 0
    if not keep.any():
        _note("no IQM: no task has a positive best mean return to normalise by")
        return
    for task in np.asarray(tasks)[~keep]:
        _note(f"IQM leaves out {task}: its best mean return is not positive")
    normalised = metrics.normalise_by_best_mean(
        {method: array[:, keep] for method, array in scores.items()}
    )
    estimates = metrics.interquartile_mean(normalised, reps=reps)
    _write_csv(
        out / "iqm.csv",
        [
            {"method": m, "iqm": e.point, "lower": e.lower, "upper": e.upper}
            for m, e in estimates.items()
        ],
        ("method", "iqm", "lower", "upper"),
    )
    metrics.plot_interval_estimates(estimates, out / "iqm.png")
    top = max(float(array.max()) for array in normalised.values())
    taus = np.linspace(0.0, max(top, 1.0) * 1.05, 81)
    metrics.plot_performance_profiles(
        metrics.performance_profiles(normalised, taus, reps=min(reps, 2_000)),
        out / "performance_profiles.png",
    )


def write_robustness(runs: Sequence[Run], out: Path, confidence: float) -> SeedSamples:
    """Per perturbation, returns normalised per task by the best method's unperturbed mean and
    averaged over tasks (Figure 2): ``robustness_<perturbation>.png`` and ``robustness.csv``.

    Returns each seed's normalised return at every level and its mean over the levels."""
    returns: dict[str, dict[float, dict[tuple[str, str], dict[int, list[float]]]]] = defaultdict(
        lambda: defaultdict(lambda: defaultdict(lambda: defaultdict(list)))
    )
    for row in _robustness_rows(runs):
        cell = returns[row["perturbation"]][float(row["level"])][row["task"], row["method"]]
        cell[int(row["seed"])].append(float(row["return"]))
    summary, samples = [], {}
    for perturbation, by_level in sorted(returns.items()):
        levels = sorted(by_level)
        grids = {level: score_grid(by_level[level]) for level in levels}
        tasks = sorted(set.intersection(*(set(grid[0]) for grid in grids.values())))
        seeds = sorted(set.intersection(*(set(grid[2]) for grid in grids.values())))
        if len(seeds) < 2 or not tasks:
            _note(f"no {perturbation} curves: they need 2 seeds on a common task, got {seeds}")
            continue
        methods = in_paper_order(set.intersection(*(set(grid[1]) for grid in grids.values())))
        curves = {}
        for level in levels:
            grid_tasks, arrays, grid_seeds = grids[level]
            rows = [grid_seeds.index(seed) for seed in seeds]
            columns = [grid_tasks.index(task) for task in tasks]
            curves[level] = {method: arrays[method][np.ix_(rows, columns)] for method in methods}
        sweep = SWEEPS.get(perturbation)
        references = [sweep.reference] if sweep is not None and sweep.reference in curves else levels
        best = np.max(
            [curves[level][method].mean(axis=0) for level in references for method in methods],
            axis=0,
        )
        if np.any(best <= 0):
            _note(f"no {perturbation} curves: a task's best mean return is not positive")
            continue
        scores = {
            method: np.stack(
                [(curves[level][method] / best).mean(axis=1) for level in levels], axis=1
            )
            for method in methods
        }
        task_label = tasks[0] if len(tasks) == 1 else f"{len(tasks)} tasks"
        metrics.plot_robustness_curves(
            levels, scores, out / f"robustness_{perturbation}.png", confidence=confidence,
            xlabel=sweep.label if sweep is not None else perturbation,
            title=f"{task_label}, {len(seeds)} seeds",
        )
        summary += _interval_rows(
            scores, "level", levels, confidence, perturbation=perturbation, tasks=len(tasks), seeds=len(seeds)
        )
        if len(levels) > 1:  # a sweep of one level (distractors, for runs trained without them) compares nothing
            samples |= _robustness_samples(", ".join(tasks), perturbation, curves, scores, references)
    if summary:
        columns = ("perturbation", "level", "method", "mean", "ci", "tasks", "seeds")
        _write_csv(out / "robustness.csv", summary, columns)
    return samples


def _robustness_samples(
    label: str,
    perturbation: str,
    curves: Mapping[float, Mapping[str, np.ndarray]],
    scores: Mapping[str, np.ndarray],
    references: Sequence[float],
) -> SeedSamples:
    """Per seed: the normalised return at each level and its mean over the levels; and, where the
    sweep has one clean level, the share of its own clean return a seed keeps under perturbation
    (``robustness_retained``), which does not favour the method that starts higher.

    ``curves`` maps each level, in increasing order, to ``{method: [seeds, tasks]}`` returns;
    ``scores`` maps each method to its normalised ``[seeds, levels]``.
    """
    levels = list(curves)
    samples = {
        (label, "robustness", f"{perturbation} {level:g}"): {m: a[:, index] for m, a in scores.items()}
        for index, level in enumerate(levels)
    }
    samples[label, "robustness", f"{perturbation}, mean of levels"] = {m: a.mean(axis=1) for m, a in scores.items()}
    if len(references) != 1:
        return samples
    clean = {method: curves[references[0]][method] for method in scores}
    if any(np.any(returns <= 0) for returns in clean.values()):
        _note(f"no {perturbation} robustness_retained: a seed's clean return is not positive")
        return samples
    perturbed = [level for level in levels if level != references[0]]
    samples[label, "robustness_retained", f"{perturbation}, mean of perturbed levels"] = {
        method: np.mean([curves[level][method] / clean[method] for level in perturbed], axis=(0, 2))
        for method in scores
    }
    return samples


def write_compressibility(runs: Sequence[Run], out: Path, confidence: float) -> SeedSamples:
    """Compressed trajectory sizes normalised per task by the largest one (Figure 3):
    ``compressibility.png`` and ``compressibility.csv``; the CIs are over all trajectories.

    Returns each seed's mean compressed size in bytes, the unit a comparison of methods needs."""
    sizes: dict[tuple[str, str], dict[int, list[float]]] = defaultdict(lambda: defaultdict(list))
    for row in _evaluation_rows(runs, "compressibility.csv"):
        sizes[row["task"], row["method"]][int(row["seed"])].append(float(row["compressed_bytes"]))
    if not sizes:
        return {}
    tasks, per_seed, seeds = score_grid(sizes)
    pooled = {
        method: [np.concatenate([sizes[task, method][seed] for seed in seeds]) for task in tasks]
        for method in in_paper_order({method for _, method in sizes})
    }
    count = min(len(values) for per_task in pooled.values() for values in per_task)
    if count < 2 or not tasks:
        _note("no compressibility figure: it needs 2 trajectories per task and method")
        return {}
    arrays = {
        method: np.stack([values[:count] for values in per_task], axis=1)
        for method, per_task in pooled.items()
    }
    normalised = metrics.normalise_by_largest(arrays)
    metrics.plot_normalised_sizes(normalised, tasks, out / "compressibility.png", confidence=confidence)
    rows = _interval_rows(normalised, "task", tasks, confidence, trajectories=count)
    _write_csv(out / "compressibility.csv", rows, ("task", "method", "mean", "ci", "trajectories"))
    return {
        (task, "compressed_bytes", "mean of a seed's trajectories"): {m: a[:, j] for m, a in per_seed.items()}
        for j, task in enumerate(tasks)
    }


def write_predictability(runs: Sequence[Run], out: Path, confidence: float) -> SeedSamples:
    """Held-out NLL of the t-step action predictors, per seed: ``predictability.csv`` (mean, CI)
    and one ``predictability_<task>.png`` per task (NLL against horizon, 90% CI over seeds).

    Returns each seed's NLL at every horizon."""
    nll: dict[tuple[str, str, int], list[float]] = defaultdict(list)
    for row in _evaluation_rows(runs, "predictability.csv"):
        nll[row["task"], row["method"], int(row["horizon"])].append(float(row["nll"]))
    if not nll:
        return {}
    rows, samples = [], defaultdict(dict)
    for (task, method, horizon), values in sorted(nll.items()):
        samples[task, "predictability_nll", f"horizon {horizon}"][method] = np.array(values)
        mean, ci = _mean_and_ci(values, confidence)
        rows.append(
            {"task": task, "method": method, "horizon": horizon, "mean_nll": mean, "ci": ci, "seeds": len(values)}
        )
    _write_csv(out / "predictability.csv", rows, ("task", "method", "horizon", "mean_nll", "ci", "seeds"))
    for task in sorted({task for task, _, _ in nll}):
        methods = in_paper_order({method for t, method, _ in nll if t == task})
        horizons = sorted({h for t, _, h in nll if t == task})
        seeds = min(len(nll[task, m, h]) for m in methods for h in horizons if (task, m, h) in nll)
        if seeds < 2 or any((task, m, h) not in nll for m in methods for h in horizons):
            _note(f"no predictability figure for {task}: it needs 2 seeds at every horizon")
            continue
        curves = {m: np.array([nll[task, m, h][:seeds] for h in horizons]).T for m in methods}
        metrics.plot_interval_curves(
            horizons, curves, out / f"predictability_{_slug(task)}.png", confidence=confidence,
            xlabel="prediction horizon t (steps)", ylabel="held-out NLL of a_{i+t} given a_i",
            title=f"{task}, {seeds} seeds",
        )
    return dict(samples)


def write_learning_curves(runs: Sequence[Run], out: Path, confidence: float) -> None:
    """Evaluation return against frames, mean and 90% CI over seeds: ``learning_curves.csv`` and
    one ``learning_curves_<task>.png`` per task, at the frames every run of the task evaluated."""
    rows = []
    for task, task_runs in _by_task(runs).items():
        frames = sorted(set.intersection(*(set(r.evaluations) for r in task_runs)))
        curves = {}
        for method in in_paper_order({r.method for r in task_runs}):
            seeds = sorted((r.seed, r) for r in task_runs if r.method == method)
            array = np.array([[r.evaluations[f] for f in frames] for _, r in seeds])
            if len(seeds) > 1:
                curves[method] = array
            rows += _interval_rows({method: array}, "frames", frames, confidence, task=task, seeds=len(seeds))
        if curves and frames:
            metrics.plot_learning_curves(
                frames, curves, out / f"learning_curves_{_slug(task)}.png", confidence=confidence,
                title=f"{task}: mean and {confidence:.0%} CI over seeds",
            )
        else:
            _note(f"no learning curves for {task}: they need a method with 2 seeds")
    _write_csv(out / "learning_curves.csv", rows, ("task", "method", "frames", "mean", "ci", "seeds"))


def write_dual(folders: Sequence[Path], out: Path, confidence: float, frames: int | None = None) -> None:
    """The total-correlation dual of every regularised run: ``dual.csv``, ``dual_rates.csv``, ``dual.png``.

    Adam moves log alpha by about its learning rate per update while the sign of its gradient
    holds (the bound below I_p), so ``alpha_t ~ alpha_init * exp(kappa * alpha_lr * t)`` with
    ``kappa`` about 1 (at most (1 - beta1) / sqrt(1 - beta2), 3.2 with Adam's defaults, for
    gradients that jump). ``dual_rates.csv`` gives each run's measured ``kappa``, the largest
    ``ln(alpha_t / alpha_init) / (alpha_lr * t)`` over its logged rows, and the first frame at
    which its bound reached I_p; ``dual.csv`` the mean bound and alpha over seeds at each logged
    frame, with the ceiling ``alpha_init * exp(alpha_lr * t)``; ``dual.png`` draws every task and
    method, the bound as its gap to I_p. It reads the training logs only, so a run counts before
    its first evaluation; ``frames`` stops each log there.
    """
    logs: dict[tuple[str, str], dict[int, dict[int, tuple[float, float, float]]]] = defaultdict(dict)
    settings: dict[tuple[str, str], tuple[float, float, float]] = {}
    rates = []
    for folder in folders:
        config = OmegaConf.load(folder / "config.yaml")
        rows = [
            row for row in _read_csv(folder / "metrics.csv")
            if row.get("alpha") and row.get("bound") and 0 < int(row["updates"])
            and (frames is None or int(row["frames"]) <= frames)
        ]
        if not rows or "alpha_lr" not in config.algo:
            continue
        task, method, seed = _task_name(config), config.algo.name, int(config.seed)
        alpha_init, alpha_lr = float(config.algo.alpha_init), float(config.algo.alpha_lr)
        target = float(config.algo.target_bound)
        settings[task, method] = (alpha_init, alpha_lr, target)
        logs[task, method][seed] = {
            int(row["frames"]): (int(row["updates"]), float(row["alpha"]), float(row["bound"]))
            for row in rows
        }
        kappa = max(
            np.log(float(row["alpha"]) / alpha_init) / (alpha_lr * int(row["updates"])) for row in rows
        )
        reached = [int(row["frames"]) for row in rows if float(row["bound"]) >= target]
        rates.append({
            "task": task, "method": method, "seed": seed, "alpha_init": alpha_init,
            "alpha_lr": alpha_lr, "target_bound": target, "kappa": f"{kappa:.3f}",
            "first_frames_at_target": reached[0] if reached else "",
            "frames": max(int(row["frames"]) for row in rows), "final_alpha": rows[-1]["alpha"],
            "final_bound": rows[-1]["bound"],
        })
    if not rates:
        return
    _write_csv(out / "dual_rates.csv", rates, list(rates[0]))
    rows, curves = [], {}
    for task in sorted({task for task, _ in logs}):
        for method in in_paper_order({method for t, method in logs if t == task}):
            seeds = logs[task, method]
            if len(seeds) < 2:
                _note(f"{task} {method} is in dual_rates.csv only: dual.csv's intervals need 2 seeds")
                continue
            frames = sorted(set.intersection(*(set(log) for log in seeds.values())))
            alpha_init, alpha_lr, target = settings[task, method]
            values = np.array([[seeds[seed][f] for f in frames] for seed in sorted(seeds)])
            updates, alpha, bound = values[..., 0].mean(0), values[..., 1], values[..., 2]
            ceiling = alpha_init * np.exp(alpha_lr * updates)
            curves[f"{task} {method}"] = {
                "frames": frames, "gap": bound - target, "alpha": alpha, "ceiling": ceiling
            }
            bound_mean, bound_ci = metrics.mean_confidence_interval(bound, confidence=confidence)
            alpha_mean, alpha_ci = metrics.mean_confidence_interval(alpha, confidence=confidence)
            for index, frame in enumerate(frames):
                rows.append({
                    "task": task, "method": method, "frames": frame, "updates": int(updates[index]),
                    "bound_mean": bound_mean[index], "bound_ci": bound_ci[index],
                    "alpha_mean": alpha_mean[index], "alpha_ci": alpha_ci[index],
                    "alpha_ceiling": ceiling[index], "target_bound": target, "seeds": len(seeds),
                })
    if not rows:
        return
    _write_csv(out / "dual.csv", rows, list(rows[0]))
    metrics.plot_dual_schedules(curves, out / "dual.png", confidence, title="the total-correlation dual")


def write_paper_comparison(
    scores: Mapping[str, np.ndarray],
    tasks: Sequence[str],
    frames: Mapping[tuple[str, str], str],
    paper: Path,
    out: Path,
    confidence: float,
) -> None:
    """These runs' final returns beside the paper's (``paper_comparison.md``/``.csv``).

    ``paper`` is a CSV with the columns ``task, method, mean, ci, seeds, steps`` (the paper's
    Table 1 is ``docs/results/paper_table1.csv``); methods or tasks it lacks show ``-``.
    """
    reference = {(row["task"], row["method"]): row for row in _read_csv(paper)}
    missing = {"task", "method", "mean", "ci", "seeds", "steps"} - set(next(iter(reference.values()), {}))
    if not reference or missing:
        raise ValueError(f"{paper} needs the columns task, method, mean, ci, seeds, steps; missing {sorted(missing)}.")
    rows = _final_return_rows(scores, tasks, confidence, frames)
    lines = [
        "| Task | Method | this run: mean ± CI | frames | seeds | paper: mean ± CI | steps | seeds |",
        "| --- | --- | --- | --- | --- | --- | --- | --- |",
    ]
    for row in rows:
        theirs = reference.get((row["task"], row["method"]), {})
        for key in ("mean", "ci", "steps", "seeds"):
            row[f"paper_{key}"] = theirs.get(key, "")
        paper_cell = f"{float(theirs['mean']):.0f} ± {float(theirs['ci']):.0f}" if theirs else "-"
        lines.append(
            f"| {row['task']} | {row['method']} | {row['mean']:.1f} ± {row['ci']:.1f} | {row['frames']} | "
            f"{row['seeds']} | {paper_cell} | {theirs.get('steps', '-')} | {theirs.get('seeds', '-')} |"
        )
    columns = ("task", "method", "mean", "ci", "seeds", "frames", "paper_mean", "paper_ci", "paper_steps", "paper_seeds")
    _write_csv(out / "paper_comparison.csv", rows, columns)
    (out / "paper_comparison.md").write_text("\n".join(lines) + "\n")


def _comparison_pairs(methods: Collection[str], baselines: Sequence[str]) -> list[tuple[str, str]]:
    """``(method, baseline)`` for each of ``baselines`` among ``methods`` and every other method,
    in the paper's order, each pair once: the first baseline named takes it.

    Examples:
        >>> _comparison_pairs({"sac", "mtc", "mtc_noa"}, ["sac", "mtc"])
        [('mtc', 'sac'), ('mtc_noa', 'sac'), ('mtc_noa', 'mtc')]
    """
    pairs: list[tuple[str, str]] = []
    for baseline in (name for name in baselines if name in methods):
        for method in in_paper_order(set(methods) - {baseline}):
            if (method, baseline) not in pairs and (baseline, method) not in pairs:
                pairs.append((method, baseline))
    return pairs


def write_comparison(
    samples: SeedSamples, out: Path, confidence: float, significance: float, baselines: Sequence[str]
) -> None:
    """Every method against each of ``baselines``, metric by metric: ``comparison.csv`` and ``comparison.md``.

    For each task, metric (:data:`BETTER`) and point of its curve, the seeds' mean and CI of
    both methods, Welch's t-test and a verdict (:func:`torchrl_mtc.metrics.compare_means`):
    ``better`` or ``worse`` where the intervals separate or the test's p-value is below
    ``significance``, ``nothing separates`` otherwise. Methods need 2 seeds to be compared. A pair
    is compared once (:func:`_comparison_pairs`): with baselines ``("sac", "mtc")``, ``mtc`` is set
    against ``sac`` and an ablation against both, but ``sac`` is not set against ``mtc`` again.
    """
    rows = []
    for (task, metric, where), by_method in samples.items():
        with_seeds = [name for name in baselines if len(by_method.get(name, ())) >= 2]
        for method, baseline in _comparison_pairs(by_method, with_seeds):
            if len(by_method[method]) < 2:
                _note(f"{method} is not compared on {task} {metric} ({where}): it has one seed")
                continue
            result = metrics.compare_means(by_method[method], by_method[baseline], confidence, significance)
            difference = metrics.difference_interval(by_method[method], by_method[baseline], confidence)
            permutation = metrics.permutation_test(by_method[method], by_method[baseline])
            higher = result.mean > result.baseline_mean
            verdict = (
                ("better" if higher == (BETTER[metric] == "higher") else "worse")
                if result.separates else "nothing separates"
            )
            rows.append({
                "task": task, "metric": metric, "at": where, "better": BETTER[metric], "method": method,
                "mean": result.mean, "ci": result.ci, "seeds": len(by_method[method]), "baseline": baseline,
                "baseline_mean": result.baseline_mean, "baseline_ci": result.baseline_ci,
                "baseline_seeds": len(by_method[baseline]), "welch_t": result.t, "welch_dof": result.dof,
                "welch_p": result.p_value, "intervals_separate": result.intervals_separate,
                "difference": difference.point, "difference_lower": difference.lower,
                "difference_upper": difference.upper, "permutation_p": permutation.p_value,
                "permutation_splits": permutation.splits, "verdict": verdict,
            })
    if not rows:
        _note(f"no comparison.csv: it needs one of {list(baselines)} and another method with 2 seeds each on a metric")
        return
    families = defaultdict(list)
    for index, row in enumerate(rows):
        families[row["task"], row["method"], row["baseline"]].append(index)
    for family in families.values():
        for index, adjusted in zip(family, metrics.benjamini_hochberg([rows[i]["permutation_p"] for i in family]), strict=True):
            rows[index]["bh_p"] = adjusted
    _write_csv(out / "comparison.csv", rows, list(rows[0]))
    lines = [
        f"Mean ± {confidence:.0%} CI over seeds (n); the difference of means with its {confidence:.0%} "
        f"Welch interval; Welch's two-sided p, the exact two-sided permutation p, and that p adjusted by "
        f"Benjamini-Hochberg over the rows of one task and pair of methods. A verdict only where the "
        f"intervals separate or Welch's p < {significance:g}, each row its own test: all rows are "
        f"exploratory, and among many of them some separate by chance.",
        "",
        "| task | metric | at | better | method (n) | baseline (n) | difference | p | perm. p | BH p | verdict |",
        "| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |",
    ]
    for row in rows:
        lines.append(
            f"| {row['task']} | {row['metric']} | {row['at']} | {row['better']} | {row['method']}: "
            f"{_format(row['mean'], row['ci'])} ({row['seeds']}) | {row['baseline']}: "
            f"{_format(row['baseline_mean'], row['baseline_ci'])} ({row['baseline_seeds']}) | "
            f"{_format_interval(row['difference'], row['difference_lower'], row['difference_upper'])} | "
            f"{row['welch_p']:.2g} | {row['permutation_p']:.2g} | {row['bh_p']:.2g} | {row['verdict']} |"
        )
    (out / "comparison.md").write_text("\n".join(lines) + "\n")


def _decimals(value: float) -> int:
    """The decimals that show ``value`` to its third significant digit."""
    return max(0, 2 - int(np.floor(np.log10(abs(value))))) if value else 3


def _format(mean: float, ci: float) -> str:
    """``mean ± ci``, both to the decimal of the mean's third significant digit."""
    decimals = _decimals(mean)
    return f"{mean:.{decimals}f} ± {ci:.{decimals}f}"


def _format_interval(point: float, lower: float, upper: float) -> str:
    """``point [lower, upper]``, all to the decimal of the widest bound's third significant digit."""
    decimals = _decimals(max(abs(lower), abs(upper)))
    return f"{point:.{decimals}f} [{lower:.{decimals}f}, {upper:.{decimals}f}]"


def write_episodes(runs: Sequence[Run], out: Path, frame_steps: Sequence[int], trajectory_steps: int) -> None:
    """Per task, the lowest-seed run of each method side by side (paper, Figure 1):
    ``trajectories_<task>.png`` from their ``trajectory.csv`` and ``frames_<task>.png`` from
    their ``episode.mp4`` at ``frame_steps``."""
    for task, task_runs in _by_task(runs).items():
        first: dict[str, Run] = {}
        for r in sorted(task_runs, key=lambda r: r.seed):
            first.setdefault(r.method, r)
        methods = in_paper_order(first)
        traced = [m for m in methods if (first[m].folder / "trajectory.csv").exists()]
        if traced:
            states, actions = {}, {}
            for method in traced:
                rows = _read_csv(first[method].folder / "trajectory.csv")
                columns = list(rows[0])
                states[method] = np.array([[float(row[c]) for c in columns if c.startswith("state_")] for row in rows])
                actions[method] = np.array([[float(row[c]) for c in columns if c.startswith("action_")] for row in rows])
            metrics.plot_trajectories(
                states, actions, out / f"trajectories_{_slug(task)}.png",
                state_dims=tuple(range(min(2, min(a.shape[1] for a in states.values())))),
                action_dims=tuple(range(min(2, min(a.shape[1] for a in actions.values())))),
                num_steps=trajectory_steps,
            )
        filmed = [m for m in methods if (first[m].folder / "episode.mp4").exists()]
        if filmed:
            metrics.plot_frame_strips(
                {f"{m} seed {first[m].seed}": read_video_frames(first[m].folder / "episode.mp4", frame_steps)
                 for m in filmed},
                out / f"frames_{_slug(task)}.png",
                steps=frame_steps,
            )


def _seed_value(run: Run, metric: str, where: str) -> float | None:
    """One run's value of ``metric`` at ``where``, as ``comparison.csv`` computes it per seed, or
    None where the run lacks that evaluation. Only metrics that need no other run are offered."""
    if metric == "final_return":
        return run.final_return
    if metric == "predictability_nll":
        horizon = where.removeprefix("horizon ")
        values = [float(row["nll"]) for row in _evaluation_rows([run], "predictability.csv") if row["horizon"] == horizon]
        return values[0] if values else None
    if metric == "compressed_bytes":
        values = [float(row["compressed_bytes"]) for row in _evaluation_rows([run], "compressibility.csv")]
        return float(np.mean(values)) if values else None
    if metric == "robustness_retained":
        perturbation = where.removesuffix(", mean of perturbed levels")
        returns: dict[float, list[float]] = defaultdict(list)
        for row in _robustness_rows([run]):
            if row["perturbation"] == perturbation:
                returns[float(row["level"])].append(float(row["return"]))
        if not returns:
            return None
        clean = float(np.mean(returns[SWEEPS[perturbation].reference]))
        return float(np.mean([np.mean(values) / clean for level, values in returns.items()
                              if level != SWEEPS[perturbation].reference]))
    raise ValueError(
        f"a preregistered metric must be one a seed has alone: final_return, predictability_nll, "
        f"compressed_bytes or robustness_retained; got {metric!r}."
    )


def _preregistration(path: Path):
    """The hypotheses file, checked: ``method``, ``baseline``, ``seeds``, ``test.alpha``,
    ``test.adjustment: holm`` and ``hypotheses`` of ``id``, ``metric``, ``at``, ``better``."""
    plan = OmegaConf.load(path)
    for key in ("task", "method", "baseline", "seeds", "test.alpha", "test.adjustment", "hypotheses"):
        if OmegaConf.select(plan, key) is None:
            raise ValueError(f"{path} has no {key!r}; a preregistration needs task, method, baseline, seeds, "
                             f"test.alpha, test.adjustment and hypotheses.")
    if plan.test.adjustment != "holm":
        raise ValueError(f"{path}: test.adjustment is {plan.test.adjustment!r}; only 'holm' is offered.")
    for hypothesis in plan.hypotheses:
        if hypothesis.get("better") not in ("higher", "lower"):
            raise ValueError(f"{path}: hypothesis {hypothesis.get('id')} has better={hypothesis.get('better')!r}; "
                             f"it must be 'higher' or 'lower'.")
    return plan


def write_confirmation(runs: Sequence[Run], preregistered: Path, out: Path, confidence: float) -> None:
    """The preregistered hypotheses tested on their own seeds: ``confirmation.csv`` and ``.md``.

    Each hypothesis says that ``method`` is ``better`` than ``baseline`` on ``metric`` at ``at``. Its
    test is the one-sided exact permutation test of the difference of means over the preregistered
    seeds only (:func:`torchrl_mtc.metrics.permutation_test`), Holm-adjusted over the hypotheses; a
    hypothesis is ``confirmed`` where the adjusted p is below ``test.alpha``, ``reversed`` where the
    opposite one-sided test, adjusted alike, is, and ``pending`` while a preregistered seed has no
    evaluation. The difference comes with its ``confidence`` Welch interval."""
    plan = _preregistration(preregistered)
    seeds = [int(seed) for seed in plan.seeds]
    rows = []
    for hypothesis in plan.hypotheses:
        values = {}
        for method in (plan.method, plan.baseline):
            by_seed = {r.seed: _seed_value(r, hypothesis.metric, hypothesis.at)
                       for r in runs if r.task == plan.task and r.method == method and r.seed in seeds}
            values[method] = {seed: value for seed, value in sorted(by_seed.items()) if value is not None}
        a, b = (np.array(list(values[m].values())) for m in (plan.method, plan.baseline))
        row = {
            "hypothesis": hypothesis.id, "task": plan.task, "metric": hypothesis.metric, "at": hypothesis.at,
            "better": hypothesis.better, "method": plan.method, "baseline": plan.baseline,
            "method_seeds": " ".join(map(str, values[plan.method])),
            "method_values": " ".join(f"{v:.6g}" for v in a),
            "baseline_seeds": " ".join(map(str, values[plan.baseline])),
            "baseline_values": " ".join(f"{v:.6g}" for v in b),
        }
        if min(a.size, b.size) >= 2:
            interval = metrics.difference_interval(a, b, confidence)
            toward, away = ("greater", "less") if hypothesis.better == "higher" else ("less", "greater")
            test, opposite = (metrics.permutation_test(a, b, alternative=side) for side in (toward, away))
            row |= {
                "method_mean": a.mean(), "baseline_mean": b.mean(), "difference": interval.point,
                "difference_lower": interval.lower, "difference_upper": interval.upper,
                "alternative": toward, "splits": test.splits, "exact": test.exact,
                "p_value": test.p_value, "opposite_p_value": opposite.p_value,
            }
        complete = all(set(values[m]) == set(seeds) for m in values)
        row["status"] = "complete" if complete else (
            f"pending: {len(values[plan.method])} and {len(values[plan.baseline])} of {len(seeds)} seeds evaluated")
        rows.append(row)
    tested = [row for row in rows if "p_value" in row]
    for key in ("p_value", "opposite_p_value"):
        for row, adjusted in zip(tested, metrics.holm([row[key] for row in tested]), strict=True):
            row[f"holm_{key}"] = adjusted
    alpha = float(plan.test.alpha)
    for row in rows:
        if row["status"] != "complete":
            row["verdict"] = "pending"
        elif row["holm_p_value"] < alpha:
            row["verdict"] = "confirmed"
        else:
            row["verdict"] = "reversed" if row["holm_opposite_p_value"] < alpha else "not confirmed"
    columns = list(dict.fromkeys(key for row in rows for key in row))
    _write_csv(out / "confirmation.csv", rows, columns)
    lines = [
        f"Preregistered in `{preregistered.name}`: {plan.method} against {plan.baseline} on {plan.task}, "
        f"seeds {', '.join(map(str, seeds))} of each only; the exact one-sided permutation test of the "
        f"difference of means, Holm-adjusted over {len(rows)} hypotheses at {alpha:g}. Difference: "
        f"{plan.method} minus {plan.baseline}, with its {confidence:.0%} Welch interval.",
        "",
        "| hypothesis | metric | at | better | method mean | baseline mean | difference | p | Holm p | verdict |",
        "| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |",
    ]
    for row in rows:
        if "p_value" not in row:
            lines.append(f"| {row['hypothesis']} | {row['metric']} | {row['at']} | {row['better']} | | | | | | {row['status']} |")
            continue
        lines.append(
            f"| {row['hypothesis']} | {row['metric']} | {row['at']} | {row['better']} | {row['method_mean']:.4g} "
            f"({len(row['method_seeds'].split())}) | {row['baseline_mean']:.4g} ({len(row['baseline_seeds'].split())}) | "
            f"{_format_interval(row['difference'], row['difference_lower'], row['difference_upper'])} | "
            f"{row['p_value']:.3g} | {row['holm_p_value']:.3g} | "
            f"{row['verdict'] if row['status'] == 'complete' else row['status']} |"
        )
    (out / "confirmation.md").write_text("\n".join(lines) + "\n")


def aggregate(
    root: Path,
    out: Path | None = None,
    confidence: float = 0.9,
    reps: int = 50_000,
    paper: Path | None = None,
    frame_steps: Sequence[int] = FRAME_STEPS,
    trajectory_steps: int = 250,
    frames: int | None = None,
    dual_only: bool = False,
    baselines: Sequence[str] | None = None,
    significance: float = 0.1,
    preregistered: Path | None = None,
) -> Path:
    """Writes every table and figure of the runs under ``root`` into ``out`` (``root/aggregate``).

    ``dual_only`` writes the dual's files alone (:func:`write_dual`), from the training logs of
    every run under ``root``: runs of several tasks, schedules and budgets in one figure.

    ``frames`` compares the runs at that budget, from their training evaluations only: the
    robustness, compressibility, predictability and video files of ``evaluate.py`` belong to each
    run's latest policy, so they are left out then.

    ``comparison.csv`` sets every method against each of ``baselines`` on each metric
    (:func:`write_comparison`, Welch's test at ``significance``); by default against ``sac``,
    where the runs have it. ``preregistered`` names a hypotheses file: ``confirmation.csv`` tests
    them on their seeds alone (:func:`write_confirmation`).

    Raises:
        ValueError: when ``root`` holds no run, ``baselines`` names a method no run has, or
            ``paper`` lacks a column.
    """
    out = out or root / "aggregate"
    if dual_only:
        out.mkdir(parents=True, exist_ok=True)
        write_dual(run_folders(root), out, confidence, frames)
        return out
    runs = find_runs(root, frames)
    if not runs:
        evaluated = "" if frames is None else f" evaluated at {frames} frames"
        raise ValueError(
            f"{root} holds no training run{evaluated} (a folder with config.yaml and metrics.csv)."
        )
    methods = {r.method for r in runs}
    unknown = [name for name in baselines or () if name not in methods]
    if unknown:
        raise ValueError(
            f"--baseline {unknown}: no run under {root} has that method; their methods are {in_paper_order(methods)}."
        )
    out.mkdir(parents=True, exist_ok=True)
    final_frames = _frames_of(runs)
    tasks, scores = write_results_table(runs, out, confidence, final_frames)
    samples: SeedSamples = {
        (task, "final_return", "last evaluation"): {m: a[:, j] for m, a in scores.items()}
        for j, task in enumerate(tasks)
    }
    if scores:
        write_rliable(scores, tasks, out, reps)
        if paper is not None:
            write_paper_comparison(scores, tasks, final_frames, paper, out, confidence)
    write_learning_curves(runs, out, confidence)
    write_dual(run_folders(root), out, confidence, frames)
    if frames is None:
        samples |= write_robustness(runs, out, confidence)
        samples |= write_compressibility(runs, out, confidence)
        samples |= write_predictability(runs, out, confidence)
        write_episodes(runs, out, frame_steps, trajectory_steps)
        if preregistered is not None:
            write_confirmation(runs, preregistered, out, confidence)
    else:
        _note(f"at {frames} frames: robustness, compressibility and videos left out")
    write_comparison(samples, out, confidence, significance, baselines or ("sac",))
    return out


def main(argv: Sequence[str] | None = None) -> None:
    # Options left out are left out of the namespace too, so that aggregate() gives their defaults.
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0], argument_default=argparse.SUPPRESS)
    parser.add_argument("root", type=Path, help="a multirun folder (or any folder holding run folders)")
    parser.add_argument("--out", type=Path, help="output folder (default: <root>/aggregate)")
    parser.add_argument("--confidence", type=float, help="coverage of the paper's intervals")
    parser.add_argument("--reps", type=int, help="bootstrap replicates of the IQM intervals")
    parser.add_argument(
        "--paper", type=Path,
        help="a CSV of published scores (task, method, mean, ci, seeds, steps) to set beside these",
    )
    parser.add_argument(
        "--frame-steps", type=int, nargs="+", help="time steps of the episode.mp4 frames shown side by side"
    )
    parser.add_argument("--trajectory-steps", type=int, help="steps of trajectory.csv plotted")
    parser.add_argument(
        "--frames", type=int,
        help="compare the runs' training evaluations at this many frames (runs still training)",
    )
    parser.add_argument(
        "--dual-only", action="store_true",
        help="only the dual's files (dual.csv, dual_rates.csv, dual.png) of every run's training log",
    )
    parser.add_argument(
        "--baseline", dest="baselines", nargs="+",
        help="the methods comparison.csv sets the others against, each pair once (sac)",
    )
    parser.add_argument("--significance", type=float, help="level of comparison.csv's Welch tests (0.1)")
    parser.add_argument(
        "--preregistered", type=Path,
        help="a hypotheses file (docs/results/walker_stand/preregistered.yaml): confirmation.csv tests it",
    )
    out = aggregate(**vars(parser.parse_args(argv)))
    print(f"aggregate written to {out}")
    for name in sorted(path.name for path in out.iterdir()):
        print(f"  {name}")


if __name__ == "__main__":
    main()
