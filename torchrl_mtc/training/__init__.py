"""Training building blocks used by the recipes: envs, collector, optimizers, checkpoints, logs."""

from torchrl_mtc.training.builders import (
    ENV_FAMILIES,
    evaluate,
    make_collector,
    make_env,
    make_optimizers,
    observation_dim,
)
from torchrl_mtc.training.checkpoint import CheckpointManager, rng_state, safe_load, set_rng_state
from torchrl_mtc.training.learning_curve import plot_learning_curve
from torchrl_mtc.training.metrics_log import MetricsCSV
from torchrl_mtc.training.policy_file import load_policy, save_policy

__all__ = [
    "ENV_FAMILIES",
    "CheckpointManager",
    "MetricsCSV",
    "evaluate",
    "load_policy",
    "make_collector",
    "make_env",
    "make_optimizers",
    "observation_dim",
    "plot_learning_curve",
    "rng_state",
    "safe_load",
    "save_policy",
    "set_rng_state",
]
