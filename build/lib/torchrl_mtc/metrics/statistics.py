"""Aggregation of scores over seeds, tasks and methods.

Two conventions are provided. The paper's: per-task means over seeds with 90% Student-t
confidence intervals, and scores normalised per task by the best method's mean. And the
``rliable`` one (Agarwal et al., 2021, "Deep RL at the Edge of the Statistical
Precipice"): interquartile mean and performance profiles with stratified-bootstrap
confidence intervals.

All functions take ``{method: array}`` mappings with arrays ``[num_seeds, num_tasks]``
(or ``[num_seeds]`` for a single task).
"""

from __future__ import annotations

import contextlib
import itertools
import math
from collections.abc import Iterator, Mapping, Sequence
from typing import Literal, NamedTuple

import numpy as np
from numpy.typing import ArrayLike
from scipy import stats

from torchrl_mtc.metrics._arrays import as_score_dict, to_numpy

__all__ = [
    "IntervalEstimate",
    "MeanComparison",
    "PerformanceProfile",
    "PermutationTest",
    "benjamini_hochberg",
    "compare_means",
    "difference_interval",
    "holm",
    "interquartile_mean",
    "mean_confidence_interval",
    "normalise_by_best_mean",
    "performance_profiles",
    "permutation_test",
    "results_table_markdown",
]


class IntervalEstimate(NamedTuple):
    """A point estimate with the bounds of its confidence interval."""

    point: float
    lower: float
    upper: float


class MeanComparison(NamedTuple):
    """A method's mean against a baseline's, each with its confidence interval, and Welch's test."""

    mean: float
    ci: float
    baseline_mean: float
    baseline_ci: float
    #: Welch's t statistic of ``mean - baseline_mean``, its degrees of freedom and two-sided p-value
    t: float
    dof: float
    p_value: float
    #: whether the two confidence intervals are disjoint
    intervals_separate: bool
    #: whether the intervals separate or Welch's p-value is below the significance level
    separates: bool


class PermutationTest(NamedTuple):
    """The difference of two means and its permutation test."""

    #: ``mean(samples) - mean(baseline)``
    difference: float
    p_value: float
    #: relabellings the p-value counts over: every split when ``exact``, else Monte Carlo draws
    splits: int
    exact: bool


class PerformanceProfile(NamedTuple):
    """Fraction of runs with a score above each threshold, with confidence bands."""

    taus: np.ndarray
    fraction: np.ndarray
    lower: np.ndarray
    upper: np.ndarray


def mean_confidence_interval(
    samples: ArrayLike, confidence: float = 0.9, axis: int = 0
) -> tuple[np.ndarray, np.ndarray]:
    """Mean and half-width of its Student-t confidence interval.

    For ``n`` samples with mean ``m`` and sample standard deviation ``s`` (``ddof=1``),
    the interval is ``m +/- t_{(1 + confidence) / 2, n - 1} * s / sqrt(n)``, where
    ``t_{q, n - 1}`` is the ``q`` quantile of Student's t distribution with ``n - 1``
    degrees of freedom. The paper reports ``confidence=0.9`` over seeds.

    Args:
        samples: the samples, e.g. ``[num_seeds, num_tasks]``.
        confidence: coverage of the interval, in ``(0, 1)``.
        axis: the axis holding the samples.

    Returns:
        ``(mean, half_width)``, each with ``axis`` reduced.

    Examples:
        >>> mean, half_width = mean_confidence_interval([1.0, 2.0, 3.0])
        >>> float(mean), round(float(half_width), 4)
        (2.0, 1.6859)
    """
    samples = to_numpy(samples).astype(np.float64)
    if not 0.0 < confidence < 1.0:
        raise ValueError(f"confidence must be in (0, 1), got {confidence}.")
    num_samples = samples.shape[axis]
    if num_samples < 2:
        raise ValueError(
            f"a confidence interval needs at least 2 samples along axis {axis}, got {num_samples}."
        )
    mean = samples.mean(axis=axis)
    standard_error = samples.std(axis=axis, ddof=1) / np.sqrt(num_samples)
    quantile = stats.t.ppf((1.0 + confidence) / 2.0, df=num_samples - 1)
    return mean, quantile * standard_error


def compare_means(
    samples: ArrayLike, baseline: ArrayLike, confidence: float = 0.9, significance: float = 0.1
) -> MeanComparison:
    """Whether the mean of ``samples`` differs from the mean of ``baseline`` (independent runs).

    Two criteria, either of which separates the means: the Student-t confidence intervals of
    :func:`mean_confidence_interval` are disjoint, or Welch's unequal-variance t-test,
    ``t = (m_a - m_b) / sqrt(s_a^2 / n_a + s_b^2 / n_b)`` with Welch-Satterthwaite degrees of
    freedom, gives a two-sided p-value below ``significance``. With 3 seeds a method the test
    separates smaller differences than the intervals do. Where both samples are constant the
    test is undefined (NaN: no spread beyond rounding) and only the intervals (then points) decide.

    Args:
        samples: the method's per-run values (e.g. one final return per seed), at least 2.
        baseline: the baseline's per-run values, at least 2; the counts may differ.
        confidence: coverage of both intervals, in ``(0, 1)``.
        significance: level of the test, in ``(0, 1)``.

    Returns:
        The :class:`MeanComparison`.

    Examples:
        >>> result = compare_means([820.0, 620.0, 700.0], [570.0, 460.0, 765.0])
        >>> result.intervals_separate, result.separates, round(result.p_value, 2)
        (False, False, 0.35)
        >>> compare_means([10.0, 11.0, 12.0], [1.0, 2.0, 3.0]).separates
        True
    """
    if not 0.0 < significance < 1.0:
        raise ValueError(f"significance must be in (0, 1), got {significance}.")
    samples = to_numpy(samples).astype(np.float64).ravel()
    baseline = to_numpy(baseline).astype(np.float64).ravel()
    mean, ci = mean_confidence_interval(samples, confidence)
    baseline_mean, baseline_ci = mean_confidence_interval(baseline, confidence)
    spread = [not np.allclose(x, x.mean(), rtol=1e-9, atol=0.0) for x in (samples, baseline)]
    if any(spread):
        test = stats.ttest_ind(samples, baseline, equal_var=False)
        t, dof, p_value = float(test.statistic), float(test.df), float(test.pvalue)
    else:
        t = dof = p_value = float("nan")
    intervals_separate = bool(
        mean - ci > baseline_mean + baseline_ci or baseline_mean - baseline_ci > mean + ci
    )
    return MeanComparison(
        float(mean), float(ci), float(baseline_mean), float(baseline_ci), t, dof, p_value,
        intervals_separate, intervals_separate or bool(p_value < significance),
    )


def difference_interval(samples: ArrayLike, baseline: ArrayLike, confidence: float = 0.9) -> IntervalEstimate:
    """The difference of two means, ``m_a - m_b``, with its Welch confidence interval.

    The interval is ``m_a - m_b +/- t_{(1 + confidence) / 2, nu} * sqrt(s_a^2 / n_a + s_b^2 / n_b)``
    with the Welch-Satterthwaite degrees of freedom ``nu``, the interval of Welch's test in
    :func:`compare_means`: it excludes 0 exactly where that two-sided test rejects at
    ``1 - confidence``. Where both samples are constant the interval is the point.

    Examples:
        >>> interval = difference_interval([10.0, 11.0, 12.0], [1.0, 2.0, 3.0])
        >>> interval.point, round(interval.lower, 3), round(interval.upper, 3)
        (9.0, 7.259, 10.741)
    """
    if not 0.0 < confidence < 1.0:
        raise ValueError(f"confidence must be in (0, 1), got {confidence}.")
    a, b = (_two_or_more(x, name) for x, name in ((samples, "samples"), (baseline, "baseline")))
    difference = float(a.mean() - b.mean())
    variances = np.array([a.var(ddof=1) / a.size, b.var(ddof=1) / b.size])
    if variances.sum() == 0.0:
        return IntervalEstimate(difference, difference, difference)
    dof = variances.sum() ** 2 / np.sum(variances**2 / np.array([a.size - 1, b.size - 1]))
    half_width = float(stats.t.ppf((1.0 + confidence) / 2.0, df=dof) * np.sqrt(variances.sum()))
    return IntervalEstimate(difference, difference - half_width, difference + half_width)


def permutation_test(
    samples: ArrayLike,
    baseline: ArrayLike,
    alternative: Literal["two-sided", "greater", "less"] = "two-sided",
    max_splits: int = 1_000_000,
    seed: int = 0,
) -> PermutationTest:
    """Permutation test of ``mean(samples) - mean(baseline)`` (independent runs).

    The statistic is the difference of means. Under the null hypothesis every split of the pooled
    ``n_a + n_b`` values into groups of ``n_a`` and ``n_b`` is as likely; the p-value is the
    fraction of splits whose difference is at least as extreme as the observed one: ``>=`` for
    ``alternative="greater"``, ``<=`` for ``"less"``, ``|d| >= |d_obs|`` for ``"two-sided"``. When
    there are at most ``max_splits`` splits (``C(n_a + n_b, n_a)``: 252 for 5 against 5, whose
    smallest p is 1/252) all are counted and the test is exact; otherwise ``max_splits`` random
    splits from a generator seeded with ``seed`` are drawn and ``p = (1 + k) / (1 + max_splits)``.

    Examples:
        >>> result = permutation_test([10.0, 11.0, 12.0], [1.0, 2.0, 3.0], alternative="greater")
        >>> result.difference, result.p_value, result.splits, result.exact
        (9.0, 0.05, 20, True)
        >>> permutation_test([10.0, 11.0, 12.0], [1.0, 2.0, 3.0]).p_value
        0.1
    """
    if alternative not in ("two-sided", "greater", "less"):
        raise ValueError(f"alternative must be 'two-sided', 'greater' or 'less', got {alternative!r}.")
    if max_splits < 1:
        raise ValueError(f"max_splits must be a positive integer, got {max_splits}.")
    a, b = (_two_or_more(x, name) for x, name in ((samples, "samples"), (baseline, "baseline")))
    pooled = np.concatenate([a, b])
    total = math.comb(pooled.size, a.size)
    exact = total <= max_splits
    if exact:
        chosen = np.zeros((total, pooled.size), dtype=bool)
        for row, indices in enumerate(itertools.combinations(range(pooled.size), a.size)):
            chosen[row, list(indices)] = True
    else:
        ranks = np.random.default_rng(seed).random((max_splits, pooled.size)).argsort(axis=1)
        chosen = ranks < a.size
    sums = chosen.astype(np.float64) @ pooled
    differences = sums / a.size - (pooled.sum() - sums) / b.size
    observed = float(a.mean() - b.mean())
    # the observed split recomputed through the matrix product may differ in its last bits
    tolerance = 1e-9 * max(1.0, float(np.abs(pooled).max()))
    if alternative == "greater":
        extreme = differences >= observed - tolerance
    elif alternative == "less":
        extreme = differences <= observed + tolerance
    else:
        extreme = np.abs(differences) >= abs(observed) - tolerance
    count = int(extreme.sum())
    p_value = count / total if exact else (1 + count) / (1 + max_splits)
    return PermutationTest(observed, float(p_value), total if exact else max_splits, exact)


def holm(p_values: ArrayLike) -> np.ndarray:
    """Holm's step-down adjustment of a family of p-values (family-wise error control).

    With the ``m`` p-values sorted, ``p_(1) <= ... <= p_(m)``, the adjusted ``p_(i)`` is
    ``max_{j <= i} min(1, (m - j + 1) p_(j))``; returned in the input's order. NaN p-values are
    left out of the family and stay NaN.

    Examples:
        >>> holm([0.01, 0.04, 0.03]).tolist()
        [0.03, 0.06, 0.06]
    """
    return _adjust(p_values, lambda p, m: np.maximum.accumulate(np.minimum(1.0, (m - np.arange(m)) * p)))


def benjamini_hochberg(p_values: ArrayLike) -> np.ndarray:
    """The Benjamini-Hochberg adjustment of a family of p-values (false-discovery-rate control).

    With the ``m`` p-values sorted, the adjusted ``p_(i)`` is ``min_{j >= i} min(1, m p_(j) / j)``;
    returned in the input's order. NaN p-values are left out of the family and stay NaN.

    Examples:
        >>> benjamini_hochberg([0.01, 0.04, 0.03]).tolist()
        [0.03, 0.04, 0.04]
    """
    def step_up(p: np.ndarray, m: int) -> np.ndarray:
        return np.minimum.accumulate(np.minimum(1.0, m * p / np.arange(1, m + 1))[::-1])[::-1]

    return _adjust(p_values, step_up)


def _adjust(p_values: ArrayLike, adjust_sorted) -> np.ndarray:
    """Applies ``adjust_sorted(sorted_p, m)`` to the non-NaN p-values, in the input's order."""
    p_values = to_numpy(p_values).astype(np.float64).ravel()
    valid = ~np.isnan(p_values)
    if np.any((p_values[valid] < 0.0) | (p_values[valid] > 1.0)):
        raise ValueError(f"p-values must be in [0, 1], got {p_values.tolist()}.")
    adjusted = np.full_like(p_values, np.nan)
    order = np.argsort(p_values[valid], kind="stable")
    family = np.empty(order.size)
    family[order] = adjust_sorted(p_values[valid][order], order.size)
    adjusted[valid] = family
    return adjusted


def _two_or_more(values: ArrayLike, name: str) -> np.ndarray:
    values = to_numpy(values).astype(np.float64).ravel()
    if values.size < 2:
        raise ValueError(f"{name} needs at least 2 values, got {values.size}.")
    return values


def normalise_by_best_mean(scores: Mapping[str, ArrayLike]) -> dict[str, np.ndarray]:
    """Divides every score by the best method's mean score on the same task.

    For task ``j``: ``normalised[m][i, j] = scores[m][i, j] / max_{m'} mean_i scores[m'][i, j]``,
    so the best method has mean 1 on every task (paper, Figure 2).

    Args:
        scores: ``{method: [num_seeds, num_tasks]}`` (or ``[num_seeds]``) returns.

    Returns:
        ``{method: normalised scores}`` with the shapes of the inputs.

    Examples:
        >>> normalise_by_best_mean({"mtc": [[8.0], [12.0]], "sac": [[4.0], [6.0]]})["sac"]
        array([[0.4],
               [0.6]])
    """
    arrays = as_score_dict(scores)
    best = np.max([array.mean(axis=0) for array in arrays.values()], axis=0)
    if np.any(best <= 0):
        raise ValueError(
            f"the best mean score of every task must be positive to normalise by it, got {best}."
        )
    return {
        method: (array / best).reshape(np.shape(to_numpy(scores[method])))
        for method, array in arrays.items()
    }


@contextlib.contextmanager
def _seeded_global_numpy(seed: int) -> Iterator[None]:
    """Seeds NumPy's global generator and restores its state afterwards.

    ``rliable`` 1.2.0 draws its bootstrap indices from ``np.random`` directly (its
    ``random_state`` argument does not reach them), so reproducibility needs this.
    """
    state = np.random.get_state()
    np.random.seed(seed)
    try:
        yield
    finally:
        np.random.set_state(state)


def _rliable_library():
    try:
        from rliable import library
    except ImportError as error:
        raise ImportError(
            "rliable is required for bootstrap statistics: pip install 'torchrl-mtc[recipes]'"
        ) from error
    return library


def _iqm(scores: np.ndarray) -> np.ndarray:
    from rliable import metrics

    return np.array([metrics.aggregate_iqm(scores)])


def interquartile_mean(
    scores: Mapping[str, ArrayLike],
    confidence: float = 0.95,
    reps: int = 50_000,
    seed: int = 0,
    task_bootstrap: bool = False,
) -> dict[str, IntervalEstimate]:
    """Interquartile mean with a stratified-bootstrap confidence interval, per method.

    The IQM is the mean of the middle 50% of all ``num_seeds * num_tasks`` scores
    (``rliable.metrics.aggregate_iqm``, i.e. ``scipy.stats.trim_mean(scores, 0.25)`` over
    the flattened array). The percentile interval comes
    from ``rliable.library.get_interval_estimates``: each replicate resamples seeds with
    replacement independently within every task (and tasks too if ``task_bootstrap``).
    Normalise scores across tasks first, e.g. with :func:`normalise_by_best_mean`.
    ``reps=50_000`` follows rliable and costs about 0.15 ms per replicate and method.

    Args:
        scores: ``{method: [num_seeds, num_tasks]}`` scores.
        confidence: coverage of the interval (rliable's default, 0.95).
        reps: number of bootstrap replicates.
        seed: seed of the bootstrap; NumPy's global random state is restored afterwards.
        task_bootstrap: whether tasks are resampled as well as seeds.

    Returns:
        ``{method: IntervalEstimate(point, lower, upper)}``.

    Examples:
        >>> import numpy as np
        >>> scores = {"mtc": np.tile(np.arange(1.0, 101.0)[:, None], (1, 3))}
        >>> interquartile_mean(scores, reps=100)["mtc"].point
        50.5
    """
    library = _rliable_library()
    arrays = as_score_dict(scores)
    if not 0.0 < confidence < 1.0:
        raise ValueError(f"confidence must be in (0, 1), got {confidence}.")

    with _seeded_global_numpy(seed):
        points, intervals = library.get_interval_estimates(
            arrays,
            _iqm,
            reps=reps,
            confidence_interval_size=confidence,
            task_bootstrap=task_bootstrap,
        )
    return {
        method: IntervalEstimate(
            float(points[method][0]),
            float(intervals[method][0, 0]),
            float(intervals[method][1, 0]),
        )
        for method in arrays
    }


def performance_profiles(
    scores: Mapping[str, ArrayLike],
    taus: ArrayLike,
    confidence: float = 0.95,
    reps: int = 2_000,
    seed: int = 0,
) -> dict[str, PerformanceProfile]:
    """Score distributions ``P(score > tau)`` with stratified-bootstrap bands, per method.

    For each threshold ``tau``, the profile is the fraction of all
    ``num_seeds * num_tasks`` scores strictly greater than ``tau``
    (``rliable.library.create_performance_profile`` with score distributions).

    Args:
        scores: ``{method: [num_seeds, num_tasks]}`` normalised scores.
        taus: 1-D increasing thresholds.
        confidence: coverage of the bands.
        reps: number of bootstrap replicates (rliable's default for profiles).
        seed: seed of the bootstrap; NumPy's global random state is restored afterwards.

    Returns:
        ``{method: PerformanceProfile(taus, fraction, lower, upper)}``.

    Examples:
        >>> import numpy as np
        >>> profile = performance_profiles({"mtc": np.eye(4)}, [-0.5, 0.5], reps=50)["mtc"]
        >>> profile.fraction
        array([1.  , 0.25])
    """
    library = _rliable_library()
    arrays = as_score_dict(scores)
    taus = to_numpy(taus).astype(np.float64)
    if taus.ndim != 1 or taus.size == 0:
        raise ValueError(f"taus must be a non-empty 1-D array, got shape {taus.shape}.")
    if not 0.0 < confidence < 1.0:
        raise ValueError(f"confidence must be in (0, 1), got {confidence}.")
    with _seeded_global_numpy(seed):
        fractions, bands = library.create_performance_profile(
            arrays, taus, reps=reps, confidence_interval_size=confidence
        )
    return {
        method: PerformanceProfile(taus, fractions[method], bands[method][0], bands[method][1])
        for method in arrays
    }


def results_table_markdown(
    scores: Mapping[str, ArrayLike],
    task_names: Sequence[str],
    confidence: float = 0.9,
    decimals: int = 0,
    bold_overlapping: bool = True,
) -> str:
    """A Markdown table in the format of the paper's Table 1: "mean ± ci" per task and method.

    Rows are tasks, columns are methods in the order of ``scores``. Each cell is the mean
    over seeds and the half-width of its confidence interval (see
    :func:`mean_confidence_interval`). With ``bold_overlapping``, a cell is bold when its
    interval overlaps the interval of the task's best mean, i.e. when
    ``mean + ci >= best_mean - best_ci`` (the paper's convention).

    Args:
        scores: ``{method: [num_seeds, num_tasks]}`` scores.
        task_names: one name per task, in column order of the score arrays.
        confidence: coverage of the intervals.
        decimals: number of decimals printed.
        bold_overlapping: whether to bold cells overlapping the best method.

    Returns:
        The Markdown table, one line per row, ending with a newline.

    Examples:
        >>> print(results_table_markdown({"MTC": [[980.0], [990.0]], "SAC": [[950.0], [960.0]]},
        ...                              ["Finger Spin"]), end="")
        | Task | MTC | SAC |
        | --- | --- | --- |
        | Finger Spin | **985 ± 32** | **955 ± 32** |
    """
    arrays = as_score_dict(scores)
    num_tasks = next(iter(arrays.values())).shape[1]
    if len(task_names) != num_tasks:
        raise ValueError(
            f"got {len(task_names)} task names for {num_tasks} tasks: {list(task_names)}."
        )
    summaries = {
        method: mean_confidence_interval(array, confidence=confidence)
        for method, array in arrays.items()
    }
    lines = [
        "| Task | " + " | ".join(arrays) + " |",
        "| --- |" + " --- |" * len(arrays),
    ]
    for task, task_name in enumerate(task_names):
        best_mean, best_ci = max(
            ((mean[task], ci[task]) for mean, ci in summaries.values()), key=lambda s: s[0]
        )
        cells = []
        for mean, ci in summaries.values():
            cell = f"{mean[task]:.{decimals}f} ± {ci[task]:.{decimals}f}"
            if bold_overlapping and mean[task] + ci[task] >= best_mean - best_ci:
                cell = f"**{cell}**"
            cells.append(cell)
        lines.append(f"| {task_name} | " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"
