"""Methods set against each other: ``comparison.csv``'s exploratory tests, the preregistered
confirmation and the paper's published scores beside these runs'."""

from __future__ import annotations

from collections import defaultdict
from collections.abc import Collection, Mapping, Sequence

import numpy as np
from omegaconf import DictConfig

from torchrl_mtc import metrics
from torchrl_mtc.analysis.runs import Run, evaluation_rows, note, robustness_rows
from torchrl_mtc.analysis.tables import (
    SeedSamples,
    final_return_rows,
    in_paper_order,
    retained_share,
)
from torchrl_mtc.envs import SWEEPS

__all__ = [
    "BETTER",
    "comparison_pairs",
    "comparison_rows",
    "confirmation_rows",
    "paper_comparison_rows",
    "seed_value",
]

#: The metrics that comparison.csv compares, and which way each is better.
BETTER = {
    "final_return": "higher",
    "robustness": "higher",
    "robustness_retained": "higher",
    "compressed_bytes": "lower",
    "predictability_nll": "lower",
}


def comparison_pairs(methods: Collection[str], baselines: Sequence[str]) -> list[tuple[str, str]]:
    """``(method, baseline)`` for each of ``baselines`` among ``methods`` and every other method,
    in the paper's order, each pair once: the first baseline named takes it.

    Examples:
        >>> comparison_pairs({"sac", "mtc", "mtc_noa"}, ["sac", "mtc"])
        [('mtc', 'sac'), ('mtc_noa', 'sac'), ('mtc_noa', 'mtc')]
    """
    pairs: list[tuple[str, str]] = []
    for baseline in (name for name in baselines if name in methods):
        for method in in_paper_order(set(methods) - {baseline}):
            if (method, baseline) not in pairs and (baseline, method) not in pairs:
                pairs.append((method, baseline))
    return pairs


def comparison_rows(
    samples: SeedSamples, confidence: float, significance: float, baselines: Sequence[str]
) -> list[dict]:
    """Every method against each of ``baselines``, metric by metric: ``comparison.csv``'s rows.

    For each task, metric (:data:`BETTER`) and point of its curve, the seeds' mean and CI of
    both methods, Welch's t-test and a verdict (:func:`torchrl_mtc.metrics.compare_means`):
    ``better`` or ``worse`` where the intervals separate or the test's p-value is below
    ``significance``, ``nothing separates`` otherwise; the difference of means with its Welch
    interval, the exact two-sided permutation p and that p adjusted by Benjamini-Hochberg over the
    rows of one task and pair (``bh_p``). Methods need 2 seeds to be compared. A pair is compared
    once (:func:`comparison_pairs`): with baselines ``("sac", "mtc")``, ``mtc`` is set against
    ``sac`` and an ablation against both, but ``sac`` is not set against ``mtc`` again.
    """
    rows = []
    for (task, metric, where), by_method in samples.items():
        with_seeds = [name for name in baselines if len(by_method.get(name, ())) >= 2]
        for method, baseline in comparison_pairs(by_method, with_seeds):
            if len(by_method[method]) < 2:
                note(f"{method} is not compared on {task} {metric} ({where}): it has one seed")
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
    families = defaultdict(list)
    for index, row in enumerate(rows):
        families[row["task"], row["method"], row["baseline"]].append(index)
    for family in families.values():
        for index, adjusted in zip(family, metrics.benjamini_hochberg([rows[i]["permutation_p"] for i in family]), strict=True):
            rows[index]["bh_p"] = adjusted
    return rows


def seed_value(run: Run, metric: str, where: str) -> float | None:
    """One run's value of ``metric`` at ``where``, as ``comparison.csv`` computes it per seed, or
    None where the run lacks that evaluation. Only metrics that need no other run are offered.

    Raises:
        ValueError: for a metric that needs other runs (``robustness`` is normalised by the best method).
    """
    if metric == "final_return":
        return run.final_return
    if metric == "predictability_nll":
        horizon = where.removeprefix("horizon ")
        values = [float(row["nll"]) for row in evaluation_rows([run], "predictability.csv") if row["horizon"] == horizon]
        return values[0] if values else None
    if metric == "compressed_bytes":
        values = [float(row["compressed_bytes"]) for row in evaluation_rows([run], "compressibility.csv")]
        return float(np.mean(values)) if values else None
    if metric == "robustness_retained":
        perturbation = where.removesuffix(", mean of perturbed levels")
        returns: dict[float, list[float]] = defaultdict(list)
        for row in robustness_rows([run]):
            if row["perturbation"] == perturbation:
                returns[float(row["level"])].append(float(row["return"]))
        reference = SWEEPS[perturbation].reference
        if reference not in returns:
            return None
        means = {level: np.array([[np.mean(returns[level])]]) for level in sorted(returns)}
        return float(retained_share(means, reference)[0])
    raise ValueError(
        f"a preregistered metric must be one a seed has alone: final_return, predictability_nll, "
        f"compressed_bytes or robustness_retained; got {metric!r}."
    )


def confirmation_rows(runs: Sequence[Run], plan: DictConfig, confidence: float) -> list[dict]:
    """The preregistered hypotheses of ``plan`` (:func:`~torchrl_mtc.analysis.read_preregistration`)
    tested on their own seeds: ``confirmation.csv``'s rows.

    Each hypothesis says that ``method`` is ``better`` than ``baseline`` on ``metric`` at ``at``. Its
    test is the one-sided exact permutation test of the difference of means over the preregistered
    seeds only (:func:`torchrl_mtc.metrics.permutation_test`), Holm-adjusted over the hypotheses; a
    hypothesis is ``confirmed`` where the adjusted p is below ``test.alpha``, ``reversed`` where the
    opposite one-sided test, adjusted alike, is, and ``pending`` while a preregistered seed has no
    evaluation. The difference comes with its ``confidence`` Welch interval.
    """
    seeds = [int(seed) for seed in plan.seeds]
    rows = []
    for hypothesis in plan.hypotheses:
        values = {}
        for method in (plan.method, plan.baseline):
            by_seed = {r.seed: seed_value(r, hypothesis.metric, hypothesis.at)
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
    return rows


def paper_comparison_rows(
    scores: Mapping[str, np.ndarray],
    tasks: Sequence[str],
    frames: Mapping[tuple[str, str], str],
    reference: Mapping[tuple[str, str], Mapping[str, str]],
    confidence: float,
) -> list[dict]:
    """These runs' final returns (:func:`~torchrl_mtc.analysis.final_return_rows`) with the
    published ``paper_mean``, ``paper_ci``, ``paper_steps`` and ``paper_seeds`` of ``reference``
    (:func:`~torchrl_mtc.analysis.read_paper_table`), empty where it lacks the task or method."""
    rows = final_return_rows(scores, tasks, confidence, frames)
    for row in rows:
        theirs = reference.get((row["task"], row["method"]), {})
        for key in ("mean", "ci", "steps", "seeds"):
            row[f"paper_{key}"] = theirs.get(key, "")
    return rows
