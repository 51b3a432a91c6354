"""The run folder of ``mtc_sac.py``: a new one, or the one ``resume=`` continues.

A new run writes its resolved ``config.yaml`` and the command line's ``overrides.yaml``. A
resumed run keeps its saved config; the command line may change only ``RESUMABLE_KEYS`` (where
to run, how fast, where to log, how long), and anything else it changes is refused by name.
Either way the folder is locked for this process (:class:`~torchrl_mtc.training.RunLock`), and
each process that trains it appends its record to ``provenance.yaml``
(:mod:`torchrl_mtc.training.provenance`): the code, the libraries, the machine, the precision
``auto`` chose, and for a resume the frame it resumed from and each key it changed.

:class:`RunRecords` is what the run keeps there as it trains: ``metrics.csv`` (and the logger's
copy), the checkpoints a resume continues from, ``policy.pt`` and ``learning_curve.png``.
"""

from __future__ import annotations

import os
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import torch
from hydra.core.hydra_config import HydraConfig
from omegaconf import DictConfig, OmegaConf
from tensordict import NestedKey
from torchrl.data import ReplayBuffer, TensorSpec
from torchrl.modules import ProbabilisticActor
from torchrl.objectives import LossModule

from torchrl_mtc.modules.spec import NetworkSpec
from torchrl_mtc.objectives import preset
from torchrl_mtc.recipes.mtc_sac_utils import make_logger, metric_tag, policy_metadata
from torchrl_mtc.recipes.run_config import (
    flatten,
    resolve_device,
    resolve_precision,
    validate_config,
)
from torchrl_mtc.training import (
    RUN_COLUMNS,
    CheckpointManager,
    MetricsCSV,
    Progress,
    RunLock,
    plot_learning_curve,
    policy_payload,
    restore_checkpoint,
    save_checkpoint,
    save_policy,
)
from torchrl_mtc.training.provenance import append_provenance, provenance_record

CONFIG_FILE = "config.yaml"
OVERRIDES_FILE = "overrides.yaml"
#: What a resume may change: the device, compilation, threads, the logger, the frame budget, when to
#: estimate the run's time.
RESUMABLE_KEYS = (
    "resume", "device", "compile", "compile_mode", "cudagraphs", "precision", "threads", "logger",
    "collector.total_frames", "time_estimate_updates",
)


def _is_resumable(key: str) -> bool:
    """Whether a resume may change the flattened config ``key`` (a ``RESUMABLE_KEYS`` entry or below one)."""
    return any(key == allowed or key.startswith(allowed + ".") for allowed in RESUMABLE_KEYS)


def _flatten(cfg: DictConfig) -> dict[str, Any]:
    return flatten(OmegaConf.to_container(cfg, resolve=True))


def config_differences(saved: DictConfig, current: DictConfig) -> list[str]:
    """Keys whose values differ (``RESUMABLE_KEYS`` excepted), as ``key: saved -> current``.

    Keys the saved config does not have (settings added to the configs since the run started)
    are not differences: the run takes their defaults.
    """
    old, new = _flatten(saved), _flatten(current)
    differences = []
    for key in sorted(old):
        if _is_resumable(key):
            continue
        if old[key] != new.get(key, "<missing>"):
            differences.append(f"{key}: {old[key]!r} -> {new.get(key, '<missing>')!r}")
    return differences


def resumed_config(saved: DictConfig, composed: DictConfig, overrides: list[str]) -> DictConfig:
    """The saved config with the values of the keys (and groups) the command line names.

    Keys the saved config lacks (added to the configs since the run started) get their defaults.
    """
    defaults = OmegaConf.create(OmegaConf.to_container(composed, resolve=True))
    merged = OmegaConf.merge(defaults, saved)
    for override in overrides:
        key = override.partition("=")[0].lstrip("+~")
        OmegaConf.update(merged, key, OmegaConf.select(composed, key), merge=False)
    return merged


@dataclass
class RunFolder:
    """A run folder this process holds: where it is, its lock, and what this process changed."""

    path: Path
    lock: RunLock
    #: the precision the command line asked for (``auto`` resolves into the config's)
    requested_precision: str
    #: ``None`` for a new run; for a resume, ``{key: {"old", "new"}}`` of each resumable key it changed
    changed: dict[str, dict[str, Any]] | None = None

    def record_start(self, cfg: DictConfig, frame: int) -> None:
        """Appends this process's record (code, libraries, machine, what it changed) to ``provenance.yaml``."""
        record = provenance_record(
            "start" if self.changed is None else "resume",
            frame,
            resolve_device(cfg.device),
            {"requested": self.requested_precision, "chosen": cfg.precision},
            self.changed,
        )
        append_provenance(self.path, record)


def prepare_run(cfg: DictConfig) -> tuple[DictConfig, RunFolder]:
    """Validates the config; returns it with the run folder, whose lock this process now holds.

    A resume that changes a resumable key rewrites ``config.yaml`` with the new value, so that the
    next resume continues with it; the old value stays in ``provenance.yaml``.

    Raises:
        ValueError: for an invalid value, a ``resume=`` folder that is not a run, or a resume
            that changes what a resume may not.
        RunFolderInUseError: when another process is writing the folder.
    """
    overrides = list(HydraConfig.get().overrides.task)
    requested_precision = cfg.precision
    saved = None
    if cfg.resume:
        run_dir = Path(cfg.resume)
        if not (run_dir / CONFIG_FILE).exists():
            raise ValueError(f"resume={cfg.resume!r} is not a training run folder: {run_dir / CONFIG_FILE} does not exist.")
        saved = OmegaConf.load(run_dir / CONFIG_FILE)
        cfg = resumed_config(saved, cfg, overrides)
        differences = config_differences(saved, cfg)
        if differences:
            raise ValueError(
                f"resume={cfg.resume!r}: a resumed run keeps its configuration; only "
                f"{', '.join(RESUMABLE_KEYS[1:])} may change. Refused: {'; '.join(differences)}. "
                f"Resume it with its own settings: python recipes/mtc_sac.py resume={cfg.resume}"
            )
    else:
        run_dir = Path(HydraConfig.get().runtime.output_dir)
    try:
        validate_config(cfg)
    except ValueError:
        if saved is None:
            _remove_if_unused(run_dir)
        raise
    # the run's config records what auto chose on this machine
    cfg.precision = resolve_precision(cfg.precision, resolve_device(cfg.device))
    lock = RunLock(run_dir).acquire()
    if saved is None:
        OmegaConf.save(cfg, run_dir / CONFIG_FILE, resolve=True)
        OmegaConf.save(OmegaConf.create(overrides), run_dir / OVERRIDES_FILE)
        return cfg, RunFolder(run_dir, lock, requested_precision)
    changed = resumed_changes(saved, cfg)
    if changed:
        updated = OmegaConf.create(OmegaConf.to_container(cfg, resolve=True))
        updated.resume = saved.get("resume")
        _save_atomically(updated, run_dir / CONFIG_FILE)
    return cfg, RunFolder(run_dir, lock, requested_precision, changed)


def resumed_changes(saved: DictConfig, current: DictConfig) -> dict[str, dict[str, Any]]:
    """``{key: {"old", "new"}}`` of each resumable key (``resume`` itself aside) whose value a resume changed."""
    old, new = _flatten(saved), _flatten(current)
    changed = {}
    for key in sorted(set(old) | set(new)):
        if key == "resume" or not _is_resumable(key):
            continue
        if old.get(key) != new.get(key):
            changed[key] = {"old": old.get(key), "new": new.get(key)}
    return changed


def _save_atomically(cfg: DictConfig, path: Path) -> None:
    partial = path.with_name(path.name + ".partial")
    OmegaConf.save(cfg, partial, resolve=True)
    os.replace(partial, path)


def _remove_if_unused(run_dir: Path) -> None:
    """Deletes the new run folder Hydra made when the run never started (it is empty)."""
    if run_dir.is_dir() and not any(run_dir.iterdir()):
        run_dir.rmdir()


class RunRecords:
    """The records of the run in ``folder`` that trains ``loss`` with ``optimizers`` on ``replay``.

    Checkpoints and ``policy.pt`` hold the ``actor`` of the networks ``spec`` describes, for the
    actions of ``action_spec`` and the observation entries ``observation_keys``. :meth:`restore`
    continues from the folder's last checkpoint (the config was checked against the folder's
    once, by :func:`~torchrl_mtc.recipes.run_folder.prepare_run`).
    """

    def __init__(
        self,
        cfg: DictConfig,
        folder: RunFolder,
        *,
        loss: LossModule,
        optimizers: Mapping[str, torch.optim.Optimizer],
        replay: ReplayBuffer,
        spec: NetworkSpec,
        actor: ProbabilisticActor,
        action_spec: TensorSpec,
        observation_keys: Sequence[NestedKey] | None,
    ) -> None:
        self.cfg, self.folder, self.path = cfg, folder, folder.path
        self.loss, self.optimizers, self.replay = loss, optimizers, replay
        self.policy, self.observation_keys = (spec, actor, action_spec, policy_metadata(cfg)), observation_keys
        self.checkpoints = CheckpointManager(self.path / "checkpoints", cfg.checkpoint.keep_last)
        self.metrics = MetricsCSV(self.path / "metrics.csv", (*RUN_COLUMNS, *preset(cfg.algo.preset).metric_columns(loss)))
        self.logger = make_logger(cfg, self.path)
        # resolved once, as every checkpoint saves it
        self.config_yaml = OmegaConf.to_yaml(cfg, resolve=True)
        self.progress = Progress()

    def restore(self) -> Progress:
        """Loads the last checkpoint (if any) and appends this process's record to ``provenance.yaml``."""
        self.progress = restore_checkpoint(
            self.checkpoints, loss=self.loss, optimizers=self.optimizers, replay=self.replay, metrics=self.metrics
        )
        self.folder.record_start(self.cfg, self.progress.frames)
        return self.progress

    def log(self, row: Mapping[str, float]) -> None:
        """Appends ``row`` to ``metrics.csv`` and gives it to the logger, each value in its tag group."""
        self.metrics.append(row)
        if self.logger is not None:
            for key, value in row.items():
                if key != "frames":  # the step of every value
                    self.logger.log_scalar(metric_tag(key), value, step=self.progress.frames)

    def checkpoint(self) -> None:
        save_checkpoint(
            self.checkpoints,
            self.progress,
            config=self.config_yaml,
            loss=self.loss,
            optimizers=self.optimizers,
            replay=self.replay if self.cfg.checkpoint.save_replay else None,
            policy=policy_payload(*self.policy, observation_keys=self.observation_keys),
        )

    def stop(self) -> str:
        """Checkpoints the frames trained since the last checkpoint, releases the folder and says
        how to resume."""
        if self.checkpoints.latest_frames() < self.progress.frames:
            self.checkpoint()
        self.folder.lock.release()
        return self.resume_line()

    def resume_line(self, *, interrupted_again: bool = False) -> str:
        """What an interrupted run says: the frame it stopped at and how to resume it (and, when
        a second signal cut the checkpoint short, the frame the resume continues from)."""
        line = (
            f"interrupted at frame {self.progress.frames}; resume with: python recipes/mtc_sac.py "
            f"resume={self.path}"
        )
        resumed_from = self.checkpoints.latest_frames()
        if interrupted_again and resumed_from < self.progress.frames:
            line += f" (it continues from frame {resumed_from}, the last checkpoint)"
        return line

    def finish(self) -> None:
        """Writes ``policy.pt`` and ``learning_curve.png`` and releases the run folder."""
        save_policy(self.path / "policy.pt", *self.policy, observation_keys=self.observation_keys)
        plot_learning_curve(
            self.path / "metrics.csv",
            self.path / "learning_curve.png",
            title=self.cfg.run_name,
            target_bound=self.cfg.algo.target_bound if preset(self.cfg.algo.preset).regularised else None,
        )
        self.folder.lock.release()
