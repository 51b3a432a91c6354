"""Writing a sweep's tables and figures: the CSVs, markdown tables and PNGs that
``recipes/aggregate.py`` makes, one function each, and :func:`aggregate`, which makes them all."""

from __future__ import annotations

import re
from collections.abc import Mapping, Sequence
from pathlib import Path

import numpy as np

from torchrl_mtc import metrics
from torchrl_mtc.analysis.comparison import (
    comparison_rows,
    confirmation_rows,
    paper_comparison_rows,
)
from torchrl_mtc.analysis.dual import dual_curves, dual_rates
from torchrl_mtc.analysis.runs import (
    Run,
    evaluation_rows,
    find_runs,
    note,
    read_dual_logs,
    read_paper_table,
    read_preregistration,
    read_trajectory,
    robustness_rows,
    run_folders,
)
from torchrl_mtc.analysis.tables import (
    SeedSamples,
    by_task,
    compressibility_table,
    final_frames,
    final_return_rows,
    final_return_scores,
    in_paper_order,
    interval_rows,
    learning_curves,
    normalised_final_returns,
    predictability_table,
    robustness_samples,
    robustness_sweeps,
    seed_counts,
    with_two_seeds,
)
from torchrl_mtc.envs import SWEEPS
from torchrl_mtc.evaluation import read_video_frames
from torchrl_mtc.evaluation.evaluate import write_csv

__all__ = [
    "FRAME_STEPS",
    "aggregate",
    "format_interval",
    "format_mean",
    "write_comparison",
    "write_compressibility",
    "write_confirmation",
    "write_dual",
    "write_episodes",
    "write_learning_curves",
    "write_paper_comparison",
    "write_predictability",
    "write_results_table",
    "write_rliable",
    "write_robustness",
]

#: Time steps of each run's episode.mp4 shown side by side (3.5 s of walker, at 40 steps a second).
FRAME_STEPS = (0, 20, 40, 60, 80, 100, 120, 140)


def _slug(task: str) -> str:
    """A file-name form of a task name: ``walker_stand (8 distractors)`` -> ``walker_stand_8_distractors``."""
    return re.sub(r"[^A-Za-z0-9]+", "_", task).strip("_")


def _decimals(value: float) -> int:
    """The decimals that show ``value`` to its third significant digit."""
    return max(0, 2 - int(np.floor(np.log10(abs(value))))) if value else 3


def format_mean(mean: float, ci: float) -> str:
    """``mean ± ci``, both to the decimal of the mean's third significant digit.

    Examples:
        >>> format_mean(812.34, 25.1)
        '812 ± 25'
    """
    decimals = _decimals(mean)
    return f"{mean:.{decimals}f} ± {ci:.{decimals}f}"


def format_interval(point: float, lower: float, upper: float) -> str:
    """``point [lower, upper]``, all to the decimal of the widest bound's third significant digit.

    Examples:
        >>> format_interval(-0.5, -1.25, 0.25)
        '-0.50 [-1.25, 0.25]'
    """
    decimals = _decimals(max(abs(lower), abs(upper)))
    return f"{point:.{decimals}f} [{lower:.{decimals}f}, {upper:.{decimals}f}]"


def write_results_table(
    runs: Sequence[Run], out: Path, confidence: float, frames: Mapping[tuple[str, str], str]
) -> tuple[list[str], dict[str, np.ndarray]]:
    """``final_returns.csv`` (one row per run) and ``results_table.md`` / ``.csv`` (Table 1).

    Returns the tasks and ``{method: [seeds, tasks]}`` final returns of the table (none without 2 seeds).
    """
    write_csv(
        out / "final_returns.csv",
        [
            {
                "task": r.task, "method": r.method, "seed": r.seed, "final_return": r.final_return,
                "final_success": "" if r.final_success is None else r.final_success,
                "frames": r.frames, "run": str(r.folder),
            }
            for r in runs
        ],
        ("task", "method", "seed", "final_return", "final_success", "frames", "run"),
    )
    tasks, scores, seeds = final_return_scores(runs)
    scores = {method: scores[method] for method in with_two_seeds(seeds, "the results table")}
    if not scores or not tasks:
        note("no results table: it needs a method with 2 seeds on every task of the runs")
        return tasks, {}
    (out / "results_table.md").write_text(metrics.results_table_markdown(scores, tasks, confidence=confidence))
    rows = final_return_rows(scores, tasks, confidence, frames)
    write_csv(out / "results_table.csv", rows, ("task", "method", "mean", "ci", "seeds", "frames"))
    return tasks, scores


def write_rliable(scores: Mapping[str, np.ndarray], tasks: Sequence[str], out: Path, reps: int) -> None:
    """IQM of the normalised final returns with stratified-bootstrap CIs (``iqm.csv``, ``iqm.png``),
    and performance profiles (``performance_profiles.png``)."""
    normalised = normalised_final_returns(scores, tasks)
    if not normalised:
        return
    estimates = metrics.interquartile_mean(normalised, reps=reps)
    write_csv(
        out / "iqm.csv",
        [{"method": m, "iqm": e.point, "lower": e.lower, "upper": e.upper} for m, e in estimates.items()],
        ("method", "iqm", "lower", "upper"),
    )
    metrics.plot_interval_estimates(estimates, out / "iqm.png")
    top = max(float(array.max()) for array in normalised.values())
    taus = np.linspace(0.0, max(top, 1.0) * 1.05, 81)
    metrics.plot_performance_profiles(
        metrics.performance_profiles(normalised, taus, reps=min(reps, 2_000)),
        out / "performance_profiles.png",
    )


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
    reference = read_paper_table(paper)
    rows = paper_comparison_rows(scores, tasks, frames, reference, confidence)
    lines = [
        "| Task | Method | this run: mean ± CI | frames | seeds | paper: mean ± CI | steps | seeds |",
        "| --- | --- | --- | --- | --- | --- | --- | --- |",
    ]
    for row in rows:
        theirs = reference.get((row["task"], row["method"]), {})
        paper_cell = f"{float(theirs['mean']):.0f} ± {float(theirs['ci']):.0f}" if theirs else "-"
        lines.append(
            f"| {row['task']} | {row['method']} | {row['mean']:.1f} ± {row['ci']:.1f} | {row['frames']} | "
            f"{row['seeds']} | {paper_cell} | {theirs.get('steps', '-')} | {theirs.get('seeds', '-')} |"
        )
    columns = ("task", "method", "mean", "ci", "seeds", "frames", "paper_mean", "paper_ci", "paper_steps", "paper_seeds")
    write_csv(out / "paper_comparison.csv", rows, columns)
    (out / "paper_comparison.md").write_text("\n".join(lines) + "\n")


def write_learning_curves(runs: Sequence[Run], out: Path, confidence: float) -> None:
    """Evaluation return against frames, mean and CI over seeds (:func:`~torchrl_mtc.analysis.learning_curves`):
    ``learning_curves.csv`` and one ``learning_curves_<task>.png`` per task."""
    rows, figures = learning_curves(runs, confidence)
    for task, (frames, curves) in figures.items():
        metrics.plot_learning_curves(
            frames, curves, out / f"learning_curves_{_slug(task)}.png", confidence=confidence,
            title=f"{task}: mean and {confidence:.0%} CI over seeds",
        )
    write_csv(out / "learning_curves.csv", rows, ("task", "method", "frames", "mean", "ci", "seeds"))


def write_robustness(runs: Sequence[Run], out: Path, confidence: float) -> SeedSamples:
    """Per perturbation (:func:`~torchrl_mtc.analysis.robustness_sweeps`), ``robustness_<perturbation>.png``
    and its rows of ``robustness.csv`` (Figure 2).

    Returns :func:`~torchrl_mtc.analysis.robustness_samples` of every sweep."""
    summary, samples = [], {}
    for sweep in robustness_sweeps(robustness_rows(runs)):
        perturbation, tasks = sweep.perturbation, sweep.tasks
        task_label = tasks[0] if len(tasks) == 1 else f"{len(tasks)} tasks"
        metrics.plot_robustness_curves(
            sweep.levels, sweep.scores, out / f"robustness_{perturbation}.png", confidence=confidence,
            xlabel=SWEEPS[perturbation].label if perturbation in SWEEPS else perturbation,
            title=f"{task_label}, {seed_counts(sweep.seeds)}",
        )
        for method, scores in sweep.scores.items():
            summary += interval_rows(
                {method: scores}, "level", sweep.levels, confidence,
                perturbation=perturbation, tasks=len(tasks), seeds=len(sweep.seeds[method]),
            )
        samples |= robustness_samples(sweep)
    if summary:
        write_csv(out / "robustness.csv", summary, ("perturbation", "level", "method", "mean", "ci", "tasks", "seeds"))
    return samples


def write_compressibility(runs: Sequence[Run], out: Path, confidence: float) -> SeedSamples:
    """Compressed trajectory sizes normalised per task by the largest one (Figure 3):
    ``compressibility.png`` and ``compressibility.csv``; the CIs are over all trajectories.

    Returns each seed's mean compressed size in bytes."""
    table = compressibility_table(evaluation_rows(runs, "compressibility.csv"))
    if table is None:
        return {}
    metrics.plot_normalised_sizes(table.normalised, table.tasks, out / "compressibility.png", confidence=confidence)
    rows = []
    for method, sizes in table.normalised.items():
        rows += interval_rows({method: sizes}, "task", table.tasks, confidence, trajectories=table.trajectories[method])
    write_csv(out / "compressibility.csv", rows, ("task", "method", "mean", "ci", "trajectories"))
    return table.samples


def write_predictability(runs: Sequence[Run], out: Path, confidence: float) -> SeedSamples:
    """Held-out NLL of the t-step action predictors, per seed: ``predictability.csv`` (mean, CI)
    and one ``predictability_<task>.png`` per task (NLL against horizon, CI over seeds).

    Returns each seed's NLL at every horizon."""
    rows, figures, samples = predictability_table(evaluation_rows(runs, "predictability.csv"), confidence)
    if not rows:
        return {}
    write_csv(out / "predictability.csv", rows, ("task", "method", "horizon", "mean_nll", "ci", "seeds"))
    for task, (horizons, curves) in figures.items():
        metrics.plot_interval_curves(
            horizons, curves, out / f"predictability_{_slug(task)}.png", confidence=confidence,
            xlabel="prediction horizon t (steps)", ylabel="held-out NLL of a_{i+t} given a_i",
            title=f"{task}, {seed_counts(curves)}",
        )
    return samples


def write_dual(folders: Sequence[Path], out: Path, confidence: float, frames: int | None = None) -> None:
    """The total-correlation dual of every regularised run among ``folders``
    (:mod:`torchrl_mtc.analysis.dual`): ``dual_rates.csv`` (each run's measured ``kappa``),
    ``dual.csv`` (mean bound and alpha over seeds with the ceiling) and ``dual.png`` (every task
    and method, the bound as its gap to I_p). ``frames`` stops each log there."""
    logs = read_dual_logs(folders, frames)
    if not logs:
        return
    rates = dual_rates(logs)
    write_csv(out / "dual_rates.csv", rates, list(rates[0]))
    rows, curves = dual_curves(logs, confidence)
    if not rows:
        return
    write_csv(out / "dual.csv", rows, list(rows[0]))
    metrics.plot_dual_schedules(curves, out / "dual.png", confidence, title="the total-correlation dual")


def write_comparison(
    samples: SeedSamples, out: Path, confidence: float, significance: float, baselines: Sequence[str]
) -> None:
    """Every method against each of ``baselines``, metric by metric
    (:func:`~torchrl_mtc.analysis.comparison_rows`): ``comparison.csv`` and ``comparison.md``."""
    rows = comparison_rows(samples, confidence, significance, baselines)
    if not rows:
        note(f"no comparison.csv: it needs one of {list(baselines)} and another method with 2 seeds each on a metric")
        return
    write_csv(out / "comparison.csv", rows, list(rows[0]))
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
            f"{format_mean(row['mean'], row['ci'])} ({row['seeds']}) | {row['baseline']}: "
            f"{format_mean(row['baseline_mean'], row['baseline_ci'])} ({row['baseline_seeds']}) | "
            f"{format_interval(row['difference'], row['difference_lower'], row['difference_upper'])} | "
            f"{row['welch_p']:.2g} | {row['permutation_p']:.2g} | {row['bh_p']:.2g} | {row['verdict']} |"
        )
    (out / "comparison.md").write_text("\n".join(lines) + "\n")


def write_confirmation(runs: Sequence[Run], preregistered: Path, out: Path, confidence: float) -> None:
    """The hypotheses of the file ``preregistered`` tested on their own seeds
    (:func:`~torchrl_mtc.analysis.confirmation_rows`): ``confirmation.csv`` and ``.md``."""
    plan = read_preregistration(preregistered)
    rows = confirmation_rows(runs, plan, confidence)
    write_csv(out / "confirmation.csv", rows, list(dict.fromkeys(key for row in rows for key in row)))
    lines = [
        f"Preregistered in `{preregistered.name}`: {plan.method} against {plan.baseline} on {plan.task}, "
        f"seeds {', '.join(str(int(seed)) for seed in plan.seeds)} of each only; the exact one-sided permutation "
        f"test of the difference of means, Holm-adjusted over {len(rows)} hypotheses at {float(plan.test.alpha):g}. "
        f"Difference: {plan.method} minus {plan.baseline}, with its {confidence:.0%} Welch interval.",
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
            f"{format_interval(row['difference'], row['difference_lower'], row['difference_upper'])} | "
            f"{row['p_value']:.3g} | {row['holm_p_value']:.3g} | "
            f"{row['verdict'] if row['status'] == 'complete' else row['status']} |"
        )
    (out / "confirmation.md").write_text("\n".join(lines) + "\n")


def write_episodes(runs: Sequence[Run], out: Path, frame_steps: Sequence[int], trajectory_steps: int) -> None:
    """Per task, the lowest-seed run of each method side by side (paper, Figure 1):
    ``trajectories_<task>.png`` from their ``trajectory.csv`` and ``frames_<task>.png`` from
    their ``episode.mp4`` at ``frame_steps``."""
    for task, task_runs in by_task(runs).items():
        first: dict[str, Run] = {}
        for r in sorted(task_runs, key=lambda r: r.seed):
            first.setdefault(r.method, r)
        methods = in_paper_order(first)
        traced = [m for m in methods if (first[m].folder / "trajectory.csv").exists()]
        if traced:
            states, actions = {}, {}
            for method in traced:
                states[method], actions[method] = read_trajectory(first[method].folder)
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
        raise ValueError(f"{root} holds no training run{evaluated} (a folder with config.yaml and metrics.csv).")
    methods = {r.method for r in runs}
    unknown = [name for name in baselines or () if name not in methods]
    if unknown:
        raise ValueError(
            f"--baseline {unknown}: no run under {root} has that method; their methods are {in_paper_order(methods)}."
        )
    out.mkdir(parents=True, exist_ok=True)
    frames_of = final_frames(runs)
    tasks, scores = write_results_table(runs, out, confidence, frames_of)
    samples: SeedSamples = {
        (task, "final_return", "last evaluation"): {m: a[:, j] for m, a in scores.items()}
        for j, task in enumerate(tasks)
    }
    if scores:
        write_rliable(scores, tasks, out, reps)
        if paper is not None:
            write_paper_comparison(scores, tasks, frames_of, paper, out, confidence)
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
        note(f"at {frames} frames: robustness, compressibility and videos left out")
    write_comparison(samples, out, confidence, significance, baselines or ("sac",))
    return out
