"""Evaluation metrics, aggregation statistics and figures for MTC experiments.

``interquartile_mean`` and ``performance_profiles`` need ``rliable`` and the plotting
functions need ``matplotlib`` (both in the ``recipes`` extra); they are imported when
called, so the rest of this package works without them.
"""

from torchrl_mtc.metrics.compressibility import (
    compressed_size,
    normalise_by_largest,
    trajectory_compressibility,
)
from torchrl_mtc.metrics.plots import (
    plot_dual_schedules,
    plot_frame_strips,
    plot_interval_curves,
    plot_interval_estimates,
    plot_learning_curves,
    plot_normalised_sizes,
    plot_performance_profiles,
    plot_robustness_curves,
    plot_trajectories,
)
from torchrl_mtc.metrics.predictability import action_predictability
from torchrl_mtc.metrics.statistics import (
    IntervalEstimate,
    PerformanceProfile,
    interquartile_mean,
    mean_confidence_interval,
    normalise_by_best_mean,
    performance_profiles,
    results_table_markdown,
)

__all__ = [
    "IntervalEstimate",
    "PerformanceProfile",
    "action_predictability",
    "compressed_size",
    "interquartile_mean",
    "mean_confidence_interval",
    "normalise_by_best_mean",
    "normalise_by_largest",
    "performance_profiles",
    "plot_frame_strips",
    "plot_dual_schedules",
    "plot_interval_curves",
    "plot_interval_estimates",
    "plot_learning_curves",
    "plot_normalised_sizes",
    "plot_performance_profiles",
    "plot_robustness_curves",
    "plot_trajectories",
    "results_table_markdown",
    "trajectory_compressibility",
]
