"""What made a run: the code, the libraries and the machine, one record per process that trained it.

A run folder's ``provenance.yaml`` is a YAML list that only grows: the run's start appends the
first record and every resume one more, so a run trained on two machines with two commits says
so. :func:`read_provenance` reads it back.
"""

from __future__ import annotations

import datetime
import importlib.metadata
import platform
import subprocess
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import torch
import yaml

from torchrl_mtc._version import __version__
from torchrl_mtc.cpu_capabilities import cpu_has_native_bf16, cpu_lstm_supports_bf16

PROVENANCE_FILE = "provenance.yaml"
_LIBRARIES = ("torch", "torchrl", "tensordict", "numpy", "mujoco", "dm_control")


def code_version() -> dict[str, Any]:
    """``{"version", "commit", "dirty"}`` of the installed ``torchrl_mtc``.

    ``commit`` and ``dirty`` (tracked files changed since it) come from git when the package is
    imported from a git checkout, and are ``None`` otherwise (an installed wheel).
    """
    version: dict[str, Any] = {"version": __version__, "commit": None, "dirty": None}
    source = Path(__file__).resolve().parents[2]

    def git(*args: str) -> str:
        return subprocess.run(
            ["git", "-C", str(source), *args], capture_output=True, text=True, check=True, timeout=30
        ).stdout.strip()

    try:
        # a checkout of its own, not a site-packages folder inside someone else's repository
        if Path(git("rev-parse", "--show-toplevel")).resolve() != source:
            return version
        version["commit"] = git("rev-parse", "HEAD")
        version["dirty"] = bool(git("status", "--porcelain", "--untracked-files=no"))
    except (OSError, subprocess.SubprocessError):
        pass
    return version


def library_versions() -> dict[str, str | None]:
    """Python's and the installed version of each library a run's numbers depend on."""
    versions: dict[str, str | None] = {"python": platform.python_version()}
    for name in _LIBRARIES:
        try:
            versions[name] = importlib.metadata.version(name.replace("_", "-"))
        except importlib.metadata.PackageNotFoundError:
            versions[name] = None
    return versions


def _cpu_model() -> str:
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.partition(":")[2].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine()


def hardware(device: torch.device) -> dict[str, Any]:
    """The CPU (model, torch's vector ISA, the bfloat16 probes) and the GPU a run used, if any."""
    return {
        "cpu": _cpu_model(),
        "cpu_capability": torch.backends.cpu.get_cpu_capability(),
        "cpu_native_bf16": cpu_has_native_bf16(),
        "cpu_bf16_lstm": cpu_lstm_supports_bf16(),
        "gpu": torch.cuda.get_device_name(device) if device.type == "cuda" else None,
    }


def provenance_record(
    event: str,
    frame: int,
    device: torch.device,
    precision: Mapping[str, str],
    changed: Mapping[str, Mapping[str, Any]] | None = None,
) -> dict[str, Any]:
    """One record: ``event`` (``"start"`` or ``"resume"``) at ``frame``, with the code, libraries
    and machine of this process; ``precision`` is ``{"requested", "chosen"}``; ``changed`` maps each
    key a resume changed to ``{"old", "new"}``."""
    if event not in ("start", "resume"):
        raise ValueError(f"event must be 'start' or 'resume', got {event!r}.")
    record: dict[str, Any] = {
        "event": event,
        "time": datetime.datetime.now(datetime.timezone.utc).isoformat(timespec="seconds"),
        "frame": int(frame),
        "code": code_version(),
        "libraries": library_versions(),
        "device": str(device),
        "hardware": hardware(device),
        "precision": dict(precision),
    }
    if event == "resume":
        record["changed"] = {key: dict(change) for key, change in (changed or {}).items()}
    return record


def append_provenance(run_dir: Path, record: Mapping[str, Any]) -> None:
    """Appends ``record`` to ``run_dir/provenance.yaml``; earlier records are never rewritten."""
    with (Path(run_dir) / PROVENANCE_FILE).open("a") as file:
        file.write(yaml.safe_dump([dict(record)], sort_keys=False))


def read_provenance(run_dir: Path) -> list[dict[str, Any]]:
    """The records of ``run_dir/provenance.yaml``, oldest first; ``[]`` for a run without one."""
    path = Path(run_dir) / PROVENANCE_FILE
    if not path.exists():
        return []
    return yaml.safe_load(path.read_text()) or []
