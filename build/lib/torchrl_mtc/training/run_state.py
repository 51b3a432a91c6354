"""The state of a training run: its counters, the columns every run logs, and what a checkpoint holds.

A checkpoint is ``checkpoint_<frames>.pt`` (tensors, numbers and strings; loads with
``weights_only=True``) and, optionally, the replay buffer's dump ``replay_<frames>/`` beside it.
They are committed in this order, so that a run killed at any moment resumes:

1. the dump is written to a temporary folder and renamed to ``replay_<frames>`` (a stale folder
   of that name, left by an earlier crash, is replaced);
2. the checkpoint, which names the dump, is written to a temporary file, fsynced and renamed;
3. checkpoints beyond ``keep_last`` are deleted, then every dump that no kept checkpoint names.

A resume loads the newest checkpoint that reads (a damaged one is skipped with a warning) and
the dump it names; temporary leftovers and dumps no checkpoint names are deleted first.
"""

from __future__ import annotations

import os
import shutil
import time
import warnings
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from types import MappingProxyType
from typing import Any

import numpy as np
import torch
from tensordict import TensorDictBase
from torchrl.data import ReplayBuffer
from torchrl.objectives import LossModule

from torchrl_mtc.data import TRAJECTORY_KEY
from torchrl_mtc.training.checkpoint import (
    CHECKPOINT_PATTERN,
    CheckpointManager,
    require_free_space,
    rng_state,
    set_rng_state,
)
from torchrl_mtc.training.metrics_log import MetricsCSV

CHECKPOINT_FORMAT = "torchrl-mtc-checkpoint"
#: The columns of every run's ``metrics.csv``; its loss's columns follow them
#: (:meth:`~torchrl_mtc.objectives.presets.Preset.metric_columns`).
RUN_COLUMNS = (
    "frames",
    "updates",
    "time_s",
    "fps",
    "train_return",
    "eval_return",
    "eval_return_std",
    "eval_success",
)
_REPLAY_PREFIX = "replay_"


def loss_stats(out: TensorDictBase, metric_names: Mapping[str, str] = MappingProxyType({})) -> dict[str, float]:
    """The scalar entries of a loss output, renamed by ``metric_names`` (a preset's, see
    :attr:`~torchrl_mtc.objectives.presets.Preset.metric_names`).

    They reach the host in one copy (one stacked float64 tensor), not one synchronising
    ``.item()`` each.
    """
    scalars = {metric_names.get(key, key): value for key, value in out.items() if value.numel() == 1}
    if not scalars:
        return {}
    values = torch.stack([value.detach().reshape(()).double() for value in scalars.values()])
    return dict(zip(scalars, values.cpu().tolist(), strict=True))


@dataclass
class Progress:
    """Counters of a run and the statistics gathered since the last metrics row."""

    frames: int = 0
    updates: int = 0
    traj_offset: int = 0
    last_traj_id: int = -1
    last_eval_return: float | None = None
    elapsed_before: float = 0.0
    started: float = field(default_factory=time.perf_counter)
    frames_at_start: int = 0
    train_returns: list[float] = field(default_factory=list)
    stat_sums: dict[str, float] = field(default_factory=dict)
    stat_count: int = 0

    def add_stats(self, stats: Mapping[str, float]) -> None:
        for key, value in stats.items():
            self.stat_sums[key] = self.stat_sums.get(key, 0.0) + value
        self.stat_count += 1

    def elapsed(self) -> float:
        """Training seconds of the run, resumed sessions included."""
        return self.elapsed_before + time.perf_counter() - self.started

    def pop_row(self) -> dict[str, Any]:
        """The averaged statistics since the previous row, then resets them."""
        session = time.perf_counter() - self.started
        row: dict[str, Any] = {
            "frames": self.frames,
            "updates": self.updates,
            "time_s": round(self.elapsed_before + session, 3),
            "fps": round((self.frames - self.frames_at_start) / max(session, 1e-9), 2),
        }
        if self.train_returns:
            row["train_return"] = float(np.mean(self.train_returns))
        row.update({k: v / self.stat_count for k, v in self.stat_sums.items()})
        self.train_returns, self.stat_sums, self.stat_count = [], {}, 0
        return row

    def label_trajectories(self, batch: TensorDictBase) -> TensorDictBase:
        """Flattens a collector batch and offsets its trajectory ids past every earlier session's."""
        batch = batch.reshape(-1)
        batch.set(TRAJECTORY_KEY, batch.get(TRAJECTORY_KEY) + self.traj_offset)
        self.last_traj_id = max(self.last_traj_id, int(batch.get(TRAJECTORY_KEY).max()))
        return batch

    def record_episodes(self, batch: TensorDictBase) -> None:
        """Keeps the returns of the episodes that end in ``batch`` for the next row."""
        done = batch["next", "done"].squeeze(-1)
        if done.any():
            self.train_returns.extend(batch["next", "episode_reward"][done].squeeze(-1).tolist())
        self.frames += batch.numel()


def _replay_name(frames: int) -> str:
    return f"{_REPLAY_PREFIX}{frames:012d}"


def save_checkpoint(
    checkpoints: CheckpointManager,
    progress: Progress,
    *,
    config: str,
    loss: LossModule,
    optimizers: Mapping[str, torch.optim.Optimizer],
    replay: ReplayBuffer | None,
    policy: Mapping[str, Any],
) -> Path:
    """Commits a checkpoint (and the replay dump, unless ``replay`` is ``None``); see the module doc.

    ``config`` is the run's resolved config (YAML), ``policy`` the actor's
    :func:`~torchrl_mtc.training.policy_file.policy_payload`.
    """
    directory = checkpoints.directory
    directory.mkdir(parents=True, exist_ok=True)
    replay_name = None
    if replay is not None:
        replay_name = _replay_name(progress.frames)
        tmp = directory / f".{replay_name}.tmp"
        shutil.rmtree(tmp, ignore_errors=True)
        require_free_space(directory, _dump_size(replay), f"the replay dump {replay_name}")
        replay.dumps(tmp)
        shutil.rmtree(directory / replay_name, ignore_errors=True)
        os.replace(tmp, directory / replay_name)
    state = {
        "format": CHECKPOINT_FORMAT,
        "config": config,
        "frames": progress.frames,
        "updates": progress.updates,
        "traj_offset": progress.last_traj_id + 1,
        "last_eval_return": progress.last_eval_return,
        "elapsed_s": progress.elapsed(),
        "loss": loss.state_dict(),
        "optimizers": {key: optimizer.state_dict() for key, optimizer in optimizers.items()},
        "rng": rng_state(),
        "replay": replay_name,
        "policy": dict(policy),
    }
    path = checkpoints.save(state, progress.frames)
    _delete_unnamed_dumps(checkpoints)
    return path


def _dump_size(replay: ReplayBuffer) -> int:
    """Bytes of a replay dump: the stored part of the storage's tensors and the tensors of its
    transforms' state (a pixel buffer's frame pool), plus a margin for the metadata."""
    storage = replay.storage
    size = 0
    if getattr(storage, "initialized", False):
        size = int(storage._storage.bytes()) * len(storage) // storage.max_size
    for transform in replay.transform:
        size += sum(
            value.numel() * value.element_size()
            for value in transform.state_dict().values()
            if isinstance(value, torch.Tensor)
        )
    return size + (1 << 20)


def _delete_unnamed_dumps(checkpoints: CheckpointManager) -> None:
    """Deletes the replay dumps that no kept checkpoint names (``replay_F`` for ``checkpoint_F``)."""
    named = {_replay_name(int(CHECKPOINT_PATTERN.match(p.name).group(1))) for p in checkpoints.checkpoints()}
    for dump in checkpoints.directory.glob(f"{_REPLAY_PREFIX}*"):
        if dump.name not in named:
            shutil.rmtree(dump, ignore_errors=True)


# How an optimizer computes its step, not what it computes: these belong to the optimizer as this
# run built it. ``Optimizer.load_state_dict`` takes every option from the saved groups, so a
# checkpoint of an unfused Adam would silently turn a fused one back into the slow loop.
_OPTIMIZER_IMPLEMENTATION = ("fused", "foreach", "capturable", "differentiable")


def load_optimizer_state(optimizer: torch.optim.Optimizer, state: dict[str, Any]) -> None:
    """``optimizer.load_state_dict(state)``, keeping the optimizer's own implementation options.

    Hyperparameters (learning rates, betas) and moments come from ``state``; ``fused``,
    ``foreach``, ``capturable`` and ``differentiable`` stay as the optimizer was built, with the
    step counters moved to where a fused or capturable step needs them (the parameter's device,
    float32).
    """
    implementation = [
        {option: group[option] for option in _OPTIMIZER_IMPLEMENTATION if option in group}
        for group in optimizer.param_groups
    ]
    optimizer.load_state_dict(state)
    for group, options in zip(optimizer.param_groups, implementation, strict=True):
        group.update(options)
        if group.get("fused") or group.get("capturable"):
            for param in group["params"]:
                param_state = optimizer.state.get(param, {})
                if "step" in param_state:
                    param_state["step"] = param_state["step"].to(param.device, torch.float32)


def restore_checkpoint(
    checkpoints: CheckpointManager,
    *,
    loss: LossModule,
    optimizers: Mapping[str, torch.optim.Optimizer],
    replay: ReplayBuffer,
    metrics: MetricsCSV,
) -> Progress:
    """Loads the newest readable checkpoint of a run (if any) into the given objects.

    The caller has checked that the run's config is the one the checkpoints were trained with
    (the recipe compares it with the run folder's ``config.yaml``). Without a checkpoint the run
    starts afresh (and ``metrics.csv`` keeps its header only).
    """
    if checkpoints.directory.is_dir():
        for leftover in checkpoints.directory.glob(".*.tmp"):
            shutil.rmtree(leftover, ignore_errors=True) if leftover.is_dir() else leftover.unlink()
        _delete_unnamed_dumps(checkpoints)
    found = checkpoints.load_latest_readable()
    if found is None:
        metrics.truncate_after(0)
        return Progress()
    path, state = found
    if not isinstance(state, dict) or state.get("format") != CHECKPOINT_FORMAT:
        raise ValueError(f"{path} is not a torchrl-mtc training checkpoint.")
    loss.load_state_dict(state["loss"])
    for key, optimizer in optimizers.items():
        load_optimizer_state(optimizer, state["optimizers"][key])
    set_rng_state(state["rng"])
    if state["replay"] is not None:
        dump = checkpoints.directory / state["replay"]
        if dump.is_dir():
            replay.loads(dump)
        else:
            warnings.warn(
                f"{path} names the replay dump {dump}, which is missing: the run resumes with an "
                "empty buffer and refills it before updating again.",
                stacklevel=2,
            )
    metrics.truncate_after(state["frames"])
    return Progress(
        frames=state["frames"],
        updates=state["updates"],
        traj_offset=state["traj_offset"],
        last_traj_id=state["traj_offset"] - 1,
        last_eval_return=state["last_eval_return"],
        elapsed_before=state["elapsed_s"],
        frames_at_start=state["frames"],
    )
