"""The run folder of ``mtc_sac.py``: a new one, or the one ``resume=`` continues.

A new run writes its resolved ``config.yaml`` and the command line's ``overrides.yaml``. A
resumed run keeps its saved config; the command line may change only ``RESUMABLE_KEYS`` (where
to run, how fast, where to log, how long), and anything else it changes is refused by name.
Either way the folder is locked for this process (:class:`~torchrl_mtc.training.RunLock`), and
each process that trains it appends its record to ``provenance.yaml``
(:mod:`torchrl_mtc.training.provenance`): the code, the libraries, the machine, the precision
``auto`` chose, and for a resume the frame it resumed from and each key it changed.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from hydra.core.hydra_config import HydraConfig
from omegaconf import DictConfig, OmegaConf

from torchrl_mtc.recipes.run_config import resolve_device, resolve_precision, validate_config
from torchrl_mtc.training import RunLock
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
    flat: dict[str, Any] = {}

    def walk(node: Any, prefix: str) -> None:
        if isinstance(node, dict) and node:
            for key, value in node.items():
                walk(value, f"{prefix}.{key}" if prefix else str(key))
        else:
            flat[prefix] = node

    walk(OmegaConf.to_container(cfg, resolve=True), "")
    return flat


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
    if cfg.resume:
        run_dir = Path(cfg.resume)
        saved_path = run_dir / CONFIG_FILE
        if not saved_path.exists():
            raise ValueError(f"resume={cfg.resume!r} is not a training run folder: {saved_path} does not exist.")
        saved = OmegaConf.load(saved_path)
        cfg = resumed_config(saved, cfg, overrides)
        differences = config_differences(saved, cfg)
        if differences:
            raise ValueError(
                f"resume={cfg.resume!r}: a resumed run keeps its configuration; only "
                f"{', '.join(RESUMABLE_KEYS[1:])} may change. Refused: {'; '.join(differences)}. "
                f"Resume it with its own settings: python recipes/mtc_sac.py resume={cfg.resume}"
            )
        validate_config(cfg)
        cfg.precision = resolve_precision(cfg.precision, resolve_device(cfg.device))
        lock = RunLock(run_dir).acquire()
        changed = resumed_changes(saved, cfg)
        if changed:
            updated = OmegaConf.create(OmegaConf.to_container(cfg, resolve=True))
            updated.resume = saved.get("resume")
            _save_atomically(updated, saved_path)
        return cfg, RunFolder(run_dir, lock, requested_precision, changed)
    run_dir = Path(HydraConfig.get().runtime.output_dir)
    try:
        validate_config(cfg)
    except ValueError:
        _remove_if_unused(run_dir)
        raise
    # the run's config records what auto chose on this machine
    cfg.precision = resolve_precision(cfg.precision, resolve_device(cfg.device))
    lock = RunLock(run_dir).acquire()
    OmegaConf.save(cfg, run_dir / CONFIG_FILE, resolve=True)
    OmegaConf.save(OmegaConf.create(overrides), run_dir / OVERRIDES_FILE)
    return cfg, RunFolder(run_dir, lock, requested_precision)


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
