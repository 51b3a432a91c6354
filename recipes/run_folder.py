"""The run folder of ``mtc_sac.py``: a new one, or the one ``resume=`` continues.

A new run writes its resolved ``config.yaml`` and the command line's ``overrides.yaml``. A
resumed run keeps its saved config; the command line may change only ``RESUMABLE_KEYS`` (where
to run, how fast, where to log, how long), and anything else it changes is refused by name.
Either way the folder is locked for this process (:class:`~torchrl_mtc.training.RunLock`).
"""

from __future__ import annotations

import shutil
from pathlib import Path
from typing import Any

from hydra.core.hydra_config import HydraConfig
from omegaconf import DictConfig, OmegaConf
from run_config import resolve_device, resolve_precision, validate_config

from torchrl_mtc.training import RunLock

CONFIG_FILE = "config.yaml"
OVERRIDES_FILE = "overrides.yaml"
#: What a resume may change: the device, compilation, threads, the logger, the frame budget.
RESUMABLE_KEYS = (
    "resume", "device", "compile", "compile_mode", "cudagraphs", "precision", "threads", "logger",
    "collector.total_frames",
)
# What Hydra writes into a new run folder before the recipe runs (the job's log).
_HYDRA_FILES = {"mtc_sac.log"}

OmegaConf.register_new_resolver("run_dir", lambda resume, default: resume or default, replace=True)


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
        if any(key == allowed or key.startswith(allowed + ".") for allowed in RESUMABLE_KEYS):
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


def prepare_run(cfg: DictConfig) -> tuple[DictConfig, Path, RunLock]:
    """Validates the config; returns ``(config, run folder, its held lock)``.

    Raises:
        ValueError: for an invalid value, a ``resume=`` folder that is not a run, or a resume
            that changes what a resume may not.
        RunFolderInUseError: when another process is writing the folder.
    """
    overrides = list(HydraConfig.get().overrides.task)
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
        return cfg, run_dir, RunLock(run_dir).acquire()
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
    return cfg, run_dir, lock


def _remove_if_unused(run_dir: Path) -> None:
    """Deletes a new run folder that holds nothing but Hydra's log (the run never started)."""
    if run_dir.is_dir() and {p.name for p in run_dir.iterdir()} <= _HYDRA_FILES:
        shutil.rmtree(run_dir)
