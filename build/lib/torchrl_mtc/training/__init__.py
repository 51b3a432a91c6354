"""Training building blocks used by the recipes: collector, optimizers, run state, checkpoints, logs."""

from torchrl_mtc.cpu_capabilities import cpu_has_native_bf16, cpu_lstm_supports_bf16
from torchrl_mtc.training.builders import make_collector, make_optimizers
from torchrl_mtc.training.checkpoint import (
    CheckpointManager,
    UnreadableFileError,
    rng_state,
    safe_load,
    set_rng_state,
)
from torchrl_mtc.training.learning_curve import plot_learning_curve
from torchrl_mtc.training.metrics_log import MetricsCSV
from torchrl_mtc.training.policy_file import (
    actor_from_payload,
    load_policy,
    network_spec,
    policy_payload,
    save_policy,
)
from torchrl_mtc.training.run_lock import RunFolderInUseError, RunLock
from torchrl_mtc.training.run_state import (
    CHECKPOINT_FORMAT,
    RUN_COLUMNS,
    Progress,
    load_optimizer_state,
    loss_stats,
    restore_checkpoint,
    save_checkpoint,
)
from torchrl_mtc.training.time_estimate import RunTimeEstimate
from torchrl_mtc.training.update import UpdateStep, use_compilable_lstms

__all__ = [
    "CHECKPOINT_FORMAT",
    "CheckpointManager",
    "MetricsCSV",
    "Progress",
    "RUN_COLUMNS",
    "RunFolderInUseError",
    "RunLock",
    "RunTimeEstimate",
    "UnreadableFileError",
    "UpdateStep",
    "actor_from_payload",
    "cpu_has_native_bf16",
    "cpu_lstm_supports_bf16",
    "load_policy",
    "load_optimizer_state",
    "loss_stats",
    "make_collector",
    "make_optimizers",
    "network_spec",
    "plot_learning_curve",
    "policy_payload",
    "restore_checkpoint",
    "rng_state",
    "safe_load",
    "save_checkpoint",
    "save_policy",
    "set_rng_state",
    "use_compilable_lstms",
]
