"""Tables of a sweep of runs: final returns, learning curves, robustness, compressibility and
predictability, each as the rows of its CSV and the per-seed samples that a comparison compares."""

from __future__ import annotations

from collections import defaultdict
from collections.abc import Iterable, Mapping, Sequence, Sized
from typing import NamedTuple

import numpy as np
from numpy.typing import ArrayLike

from torchrl_mtc import metrics
from torchrl_mtc.analysis.runs import Run, note
from torchrl_mtc.envs import SWEEPS

__all__ = [
    "METHOD_ORDER",
    "Cells",
    "Compressibility",
    "RobustnessSweep",
    "SeedSamples",
    "by_task",
    "compressibility_table",
    "final_frames",
    "final_return_rows",
    "final_return_scores",
    "in_paper_order",
    "interval_rows",
    "learning_curves",
    "mean_and_ci",
    "normalised_final_returns",
    "predictability_table",
    "retained_share",
    "robustness_cells",
    "robustness_samples",
    "robustness_sweeps",
    "score_grid",
    "seed_counts",
    "with_two_seeds",
]

#: The paper's column order (Table 1: MTC, RPC, RPC-Orig, LZ-SAC, SPAC, SAC; the pixel table
#: adds CURL and SAC-AE), then the ablations; other method names follow alphabetically.
METHOD_ORDER = (
    "mtc", "rpc", "rpc_orig", "lz_sac", "spac", "sac", "curl", "sac_ae", "mtc_noa", "sac_encoder",
    "mtc_fast_dual", "mtc_noa_fast_dual",
    "mtc_history", "sac_history",
)

# (task, method) -> seed -> samples of that run
Cells = Mapping[tuple[str, str], Mapping[int, Sequence[float]]]
# (task, metric, where on its curve) -> method -> one value per seed: what comparison.csv compares
SeedSamples = dict[tuple[str, str, str], dict[str, np.ndarray]]
# perturbation -> level -> (task, method) -> seed -> episode returns
SweepCells = dict[str, dict[float, dict[tuple[str, str], dict[int, list[float]]]]]


def in_paper_order(methods: Iterable[str]) -> list[str]:
    """``methods`` sorted as the paper's tables lay them out.

    Examples:
        >>> in_paper_order({"sac", "foo", "mtc", "mtc_noa"})
        ['mtc', 'sac', 'mtc_noa', 'foo']
    """
    rank = {name: index for index, name in enumerate(METHOD_ORDER)}
    return sorted(methods, key=lambda name: (rank.get(name, len(rank)), name))


def by_task(runs: Sequence[Run]) -> dict[str, list[Run]]:
    """The runs of each task, tasks in alphabetical order."""
    tasks: dict[str, list[Run]] = defaultdict(list)
    for r in runs:
        tasks[r.task].append(r)
    return dict(sorted(tasks.items()))


def final_frames(runs: Sequence[Run]) -> dict[tuple[str, str], str]:
    """``(task, method) -> frames`` of the final evaluations, ``"a-b"`` where the seeds differ."""
    frames: dict[tuple[str, str], set[int]] = defaultdict(set)
    for r in runs:
        frames[r.task, r.method].add(r.frames)
    for (task, method), values in sorted(frames.items()):
        if len(values) > 1:
            note(
                f"{task} {method}: the seeds' final evaluations are at different frames "
                f"{sorted(values)}; their returns are compared anyway"
            )
    return {
        cell: str(min(values)) if len(values) == 1 else f"{min(values)}-{max(values)}"
        for cell, values in frames.items()
    }


def score_grid(cells: Cells) -> tuple[list[str], dict[str, np.ndarray], dict[str, list[int]]]:
    """``(tasks, {method: [seeds, tasks]}, {method: seeds})`` of the per-run means of ``cells``.

    Only tasks that every method has are kept, and of each method the seeds that have all of
    them: methods may differ in seeds (eight of one, three of an ablation), and none loses a
    seed because another lacks it.

    Examples:
        >>> cells = {("a", "mtc"): {0: [1.0, 3.0], 1: [4.0]}, ("a", "sac"): {1: [5.0], 2: [6.0]}, ("b", "sac"): {2: [1.0]}}
        >>> tasks, scores, seeds = score_grid(cells)
        >>> tasks, scores["mtc"].tolist(), seeds
        (['a'], [[2.0], [4.0]], {'mtc': [0, 1], 'sac': [1, 2]})
    """
    methods = in_paper_order({method for _, method in cells})
    tasks = sorted({task for task, _ in cells})
    complete = [task for task in tasks if all((task, method) in cells for method in methods)]
    for task in set(tasks) - set(complete):
        note(f"leaving out {task}: not every method in {methods} has runs on it")
    seeds = {
        method: sorted(set.intersection(*(set(cells[task, method]) for task in complete))) if complete else []
        for method in methods
    }
    arrays = {
        method: np.array(
            [[np.mean(cells[task, method][seed]) for task in complete] for seed in seeds[method]]
        ).reshape(len(seeds[method]), len(complete))
        for method in methods
    }
    return complete, arrays, seeds


def with_two_seeds(seeds: Mapping[str, Sequence[int]], what: str) -> list[str]:
    """The methods of ``seeds`` with 2 seeds or more (an interval needs them); a note names the others."""
    for method, its_seeds in seeds.items():
        if len(its_seeds) < 2:
            note(f"{method} is left out of {what}: an interval needs 2 seeds, it has {list(its_seeds)}")
    return [method for method, its_seeds in seeds.items() if len(its_seeds) >= 2]


def seed_counts(samples: Mapping[str, Sized]) -> str:
    """How many seeds ``samples`` (``{method: seeds or [seeds, ...] array}``) hold, for a figure's title.

    Examples:
        >>> seed_counts({"mtc": [0, 1, 2], "sac": [4, 5, 6]}), seed_counts({"mtc": [0, 1, 2], "sac": [0, 1]})
        ('3 seeds', 'seeds: mtc 3, sac 2')
    """
    counts = {method: len(values) for method, values in samples.items()}
    if len(set(counts.values())) == 1:
        return f"{next(iter(counts.values()))} seeds"
    return "seeds: " + ", ".join(f"{method} {count}" for method, count in counts.items())


def mean_and_ci(samples: ArrayLike, confidence: float) -> tuple[np.ndarray, np.ndarray]:
    """The mean over the first axis of ``samples`` and the half-width of its CI (NaN for one sample)."""
    samples = np.asarray(samples, dtype=np.float64)
    if len(samples) < 2:
        return samples.mean(axis=0), np.full(samples.shape[1:], np.nan)
    return metrics.mean_confidence_interval(samples, confidence=confidence)


def interval_rows(
    values: Mapping[str, np.ndarray], axis: str, positions: Sequence, confidence: float, **columns
) -> list[dict]:
    """One ``method, <axis>, mean, ci`` row, with ``columns``, per method and position of ``values``.

    ``values`` maps each method to its samples at ``positions``, ``[samples, len(positions)]``.
    """
    rows = []
    for method, array in values.items():
        mean, half_width = mean_and_ci(array, confidence)
        rows += [
            {**columns, "method": method, axis: position, "mean": mean[j], "ci": half_width[j]}
            for j, position in enumerate(positions)
        ]
    return rows


def final_return_scores(runs: Sequence[Run]) -> tuple[list[str], dict[str, np.ndarray], dict[str, list[int]]]:
    """:func:`score_grid` of the runs' final returns: the tasks every method has, each method's seeds on them."""
    cells: dict[tuple[str, str], dict[int, list[float]]] = defaultdict(dict)
    for r in runs:
        cells[r.task, r.method][r.seed] = [r.final_return]
    return score_grid(cells)


def final_return_rows(
    scores: Mapping[str, np.ndarray],
    tasks: Sequence[str],
    confidence: float,
    frames: Mapping[tuple[str, str], str],
) -> list[dict]:
    """A ``task, method, mean, ci, seeds, frames`` row per task and method of the final returns."""
    rows = []
    for method, array in scores.items():
        rows += interval_rows({method: array}, "task", tasks, confidence, seeds=len(array))
    return [{**row, "frames": frames[row["task"], row["method"]]} for row in rows]


def normalised_final_returns(scores: Mapping[str, np.ndarray], tasks: Sequence[str]) -> dict[str, np.ndarray]:
    """The final returns of the tasks with a positive best mean, each divided by that best mean
    (the IQM's and performance profiles' scale); empty where no task has one."""
    best = np.max([array.mean(axis=0) for array in scores.values()], axis=0)
    keep = best > 0
    if not keep.any():
        note("no IQM: no task has a positive best mean return to normalise by")
        return {}
    for task in np.asarray(tasks)[~keep]:
        note(f"IQM leaves out {task}: its best mean return is not positive")
    return metrics.normalise_by_best_mean({method: array[:, keep] for method, array in scores.items()})


def learning_curves(
    runs: Sequence[Run], confidence: float
) -> tuple[list[dict], dict[str, tuple[list[int], dict[str, np.ndarray]]]]:
    """Evaluation return against frames, at the frames every run of a task evaluated.

    Returns ``learning_curves.csv``'s rows (mean and CI over seeds) and, per task,
    ``(frames, {method: [seeds, frames]})`` of the methods with 2 seeds or more.
    """
    rows, figures = [], {}
    for task, task_runs in by_task(runs).items():
        frames = sorted(set.intersection(*(set(r.evaluations) for r in task_runs)))
        curves = {}
        for method in in_paper_order({r.method for r in task_runs}):
            seeds = sorted((r.seed, r) for r in task_runs if r.method == method)
            array = np.array([[r.evaluations[f] for f in frames] for _, r in seeds])
            if len(seeds) > 1:
                curves[method] = array
            rows += interval_rows({method: array}, "frames", frames, confidence, task=task, seeds=len(seeds))
        if curves and frames:
            figures[task] = (frames, curves)
        else:
            note(f"no learning curves for {task}: they need a method with 2 seeds")
    return rows, figures


def robustness_cells(rows: Iterable[Mapping[str, str]]) -> SweepCells:
    """``perturbation -> level -> (task, method) -> seed -> episode returns`` of ``robustness*.csv`` rows."""
    returns: SweepCells = defaultdict(
        lambda: defaultdict(lambda: defaultdict(lambda: defaultdict(list)))
    )
    for row in rows:
        cell = returns[row["perturbation"]][float(row["level"])][row["task"], row["method"]]
        cell[int(row["seed"])].append(float(row["return"]))
    return returns


def retained_share(returns: Mapping[float, np.ndarray], reference: float) -> np.ndarray:
    """The share of its own clean return (at level ``reference``) each seed keeps under
    perturbation, mean over the perturbed levels and the tasks: ``robustness_retained``.

    ``returns`` maps each level, in increasing order, to the mean returns ``[seeds, tasks]``.

    Examples:
        >>> retained_share({0.0: np.array([[100.0]]), 0.1: np.array([[80.0]]), 0.3: np.array([[60.0]])}, 0.0)
        array([0.7])
    """
    perturbed = [level for level in returns if level != reference]
    return np.mean([returns[level] / returns[reference] for level in perturbed], axis=(0, 2))


class RobustnessSweep(NamedTuple):
    """One perturbation's sweep over the tasks that every method has at every level, each
    method's seeds with every level of them."""

    perturbation: str
    levels: list[float]
    tasks: list[str]
    #: ``{method: seeds}``
    seeds: dict[str, list[int]]
    #: ``{level: {method: [seeds, tasks]}}`` mean returns
    curves: dict[float, dict[str, np.ndarray]]
    #: ``{method: [seeds, levels]}`` returns normalised per task by the best method's mean at ``references``
    scores: dict[str, np.ndarray]
    #: the sweep's clean level, or every level for a sweep without one
    references: list[float]


def robustness_sweeps(rows: Iterable[Mapping[str, str]]) -> list[RobustnessSweep]:
    """Per perturbation, the returns normalised per task by the best method's unperturbed mean and
    averaged over tasks (Figure 2). Methods without 2 seeds on the common tasks, and perturbations
    with no such method or a task whose best mean return is not positive, are left out with a note."""
    sweeps = []
    for perturbation, by_level in sorted(robustness_cells(rows).items()):
        levels = sorted(by_level)
        grids = {level: score_grid(by_level[level]) for level in levels}
        tasks = sorted(set.intersection(*(set(grid[0]) for grid in grids.values())))
        methods = in_paper_order(set.intersection(*(set(grid[1]) for grid in grids.values())))
        seeds = {
            method: sorted(set.intersection(*(set(grid[2][method]) for grid in grids.values())))
            for method in methods
        }
        methods = with_two_seeds(seeds, f"the {perturbation} curves") if tasks else []
        if not methods:
            note(f"no {perturbation} curves: they need a method with 2 seeds on a common task")
            continue
        seeds = {method: seeds[method] for method in methods}
        curves = {}
        for level in levels:
            grid_tasks, arrays, grid_seeds = grids[level]
            columns = [grid_tasks.index(task) for task in tasks]
            curves[level] = {
                method: arrays[method][np.ix_([grid_seeds[method].index(seed) for seed in seeds[method]], columns)]
                for method in methods
            }
        sweep = SWEEPS.get(perturbation)
        references = [sweep.reference] if sweep is not None and sweep.reference in curves else levels
        best = np.max(
            [curves[level][method].mean(axis=0) for level in references for method in methods],
            axis=0,
        )
        if np.any(best <= 0):
            note(f"no {perturbation} curves: a task's best mean return is not positive")
            continue
        scores = {
            method: np.stack(
                [(curves[level][method] / best).mean(axis=1) for level in levels], axis=1
            )
            for method in methods
        }
        sweeps.append(RobustnessSweep(perturbation, levels, tasks, seeds, curves, scores, references))
    return sweeps


def robustness_samples(sweep: RobustnessSweep) -> SeedSamples:
    """Per seed: the normalised return at each level and its mean over the levels; and, where the
    sweep has one clean level, :func:`retained_share`, which does not favour the method that
    starts higher. A sweep of one level (distractors, for runs trained without them) compares nothing."""
    if len(sweep.levels) < 2:
        return {}
    label, perturbation = ", ".join(sweep.tasks), sweep.perturbation
    samples = {
        (label, "robustness", f"{perturbation} {level:g}"): {m: a[:, index] for m, a in sweep.scores.items()}
        for index, level in enumerate(sweep.levels)
    }
    samples[label, "robustness", f"{perturbation}, mean of levels"] = {m: a.mean(axis=1) for m, a in sweep.scores.items()}
    if len(sweep.references) != 1:
        return samples
    (reference,) = sweep.references
    if any(np.any(sweep.curves[reference][method] <= 0) for method in sweep.scores):
        note(f"no {perturbation} robustness_retained: a seed's clean return is not positive")
        return samples
    samples[label, "robustness_retained", f"{perturbation}, mean of perturbed levels"] = {
        method: retained_share({level: sweep.curves[level][method] for level in sweep.levels}, reference)
        for method in sweep.scores
    }
    return samples


class Compressibility(NamedTuple):
    """Compressed trajectory sizes over the tasks every method has, each method's seeds on them."""

    tasks: list[str]
    #: ``{method: trajectories per task}`` (the fewest of its tasks)
    trajectories: dict[str, int]
    #: ``{method: [trajectories, tasks]}`` sizes divided per task by the largest one (Figure 3)
    normalised: dict[str, np.ndarray]
    #: each seed's mean compressed size in bytes, the unit a comparison of methods needs
    samples: SeedSamples


def compressibility_table(rows: Iterable[Mapping[str, str]]) -> Compressibility | None:
    """Compressed sizes of ``compressibility.csv`` rows, or None without 2 trajectories per task and method."""
    sizes: dict[tuple[str, str], dict[int, list[float]]] = defaultdict(lambda: defaultdict(list))
    for row in rows:
        sizes[row["task"], row["method"]][int(row["seed"])].append(float(row["compressed_bytes"]))
    if not sizes:
        return None
    tasks, per_seed, seeds = score_grid(sizes)
    pooled = {
        method: [np.concatenate([sizes[task, method][seed] for seed in its_seeds]) for task in tasks]
        for method, its_seeds in seeds.items() if its_seeds and tasks
    }
    counts = {method: min(len(values) for values in per_task) for method, per_task in pooled.items()}
    if not counts or min(counts.values()) < 2 or len(counts) < len(seeds):
        note("no compressibility figure: it needs 2 trajectories per task and method")
        return None
    arrays = {
        method: np.stack([values[:counts[method]] for values in per_task], axis=1)
        for method, per_task in pooled.items()
    }
    samples = {
        (task, "compressed_bytes", "mean of a seed's trajectories"): {m: a[:, j] for m, a in per_seed.items()}
        for j, task in enumerate(tasks)
    }
    return Compressibility(tasks, counts, metrics.normalise_by_largest(arrays), samples)


def predictability_table(
    rows: Iterable[Mapping[str, str]], confidence: float
) -> tuple[list[dict], dict[str, tuple[list[int], dict[str, np.ndarray]]], SeedSamples]:
    """Held-out NLL of the t-step action predictors of ``predictability.csv`` rows.

    Returns ``predictability.csv``'s rows (mean and CI over seeds per task, method and horizon);
    per task with 2 seeds at every horizon, ``(horizons, {method: [seeds, horizons]})``; and each
    seed's NLL at every horizon.
    """
    nll: dict[tuple[str, str, int], list[float]] = defaultdict(list)
    for row in rows:
        nll[row["task"], row["method"], int(row["horizon"])].append(float(row["nll"]))
    table, figures, samples = [], {}, defaultdict(dict)
    for (task, method, horizon), values in sorted(nll.items()):
        samples[task, "predictability_nll", f"horizon {horizon}"][method] = np.array(values)
        mean, ci = mean_and_ci(values, confidence)
        table.append(
            {"task": task, "method": method, "horizon": horizon, "mean_nll": mean, "ci": ci, "seeds": len(values)}
        )
    for task in sorted({task for task, _, _ in nll}):
        methods = in_paper_order({method for t, method, _ in nll if t == task})
        horizons = sorted({h for t, _, h in nll if t == task})
        if any((task, m, h) not in nll for m in methods for h in horizons):
            note(f"no predictability figure for {task}: not every method has every horizon")
            continue
        seeds = {m: min(len(nll[task, m, h]) for h in horizons) for m in methods}
        if min(seeds.values()) < 2:
            note(f"no predictability figure for {task}: it needs 2 seeds at every horizon")
            continue
        figures[task] = (horizons, {m: np.array([nll[task, m, h][:seeds[m]] for h in horizons]).T for m in methods})
    return table, figures, dict(samples)
