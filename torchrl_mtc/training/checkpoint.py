"""Crash-safe checkpoints that load with ``torch.load(..., weights_only=True)``.

A checkpoint holds only tensors, numbers, strings and containers of them, so loading one
from someone else cannot run code. Files are written to a temporary name and renamed into
place, so a run killed mid-write leaves the previous checkpoint intact.
"""

from __future__ import annotations

import os
import random
import re
from pathlib import Path
from typing import Any

import numpy as np
import torch

CHECKPOINT_PATTERN = re.compile(r"^checkpoint_(\d{12})\.pt$")


def atomic_torch_save(obj: Any, path: str | Path) -> None:
    """``torch.save`` to a temporary file in the same folder, fsync, then rename over ``path``."""
    path = Path(path)
    tmp = path.with_name(f".{path.name}.tmp")
    with open(tmp, "wb") as handle:
        torch.save(obj, handle)
        handle.flush()
        os.fsync(handle.fileno())
    os.replace(tmp, path)


def safe_load(path: str | Path) -> Any:
    """Loads a file written by this library with ``weights_only=True`` (no code execution)."""
    return torch.load(path, map_location="cpu", weights_only=True)


def rng_state() -> dict[str, Any]:
    """The torch, numpy and Python RNG states as plain tensors and numbers."""
    kind, keys, position, has_gauss, cached = np.random.get_state()
    version, python_state, gauss = random.getstate()
    return {
        "torch": torch.get_rng_state(),
        "numpy": {
            "kind": kind,
            "keys": torch.from_numpy(keys.astype(np.int64)),
            "position": int(position),
            "has_gauss": int(has_gauss),
            "cached_gaussian": float(cached),
        },
        "python": {"version": version, "state": list(python_state), "gauss": gauss},
    }


def set_rng_state(state: dict[str, Any]) -> None:
    """Restores what :func:`rng_state` returned."""
    torch.set_rng_state(state["torch"])
    numpy_state = state["numpy"]
    np.random.set_state(
        (
            numpy_state["kind"],
            numpy_state["keys"].numpy().astype(np.uint32),
            numpy_state["position"],
            numpy_state["has_gauss"],
            numpy_state["cached_gaussian"],
        )
    )
    python_state = state["python"]
    random.setstate((python_state["version"], tuple(python_state["state"]), python_state["gauss"]))


class CheckpointManager:
    """Saves ``checkpoint_<frames>.pt`` files in ``directory`` and keeps the last ``keep_last``.

    Examples:
        >>> import tempfile
        >>> manager = CheckpointManager(tempfile.mkdtemp(), keep_last=2)
        >>> for frames in (100, 200, 300):
        ...     _ = manager.save({"frames": frames}, frames)
        >>> [p.name for p in manager.checkpoints()]
        ['checkpoint_000000000200.pt', 'checkpoint_000000000300.pt']
        >>> manager.load_latest()["frames"]
        300
    """

    def __init__(self, directory: str | Path, keep_last: int = 3) -> None:
        if keep_last < 1:
            raise ValueError(f"keep_last must be >= 1, got {keep_last}.")
        self.directory = Path(directory)
        self.keep_last = keep_last

    def checkpoints(self) -> list[Path]:
        """Complete checkpoint files, oldest first."""
        if not self.directory.is_dir():
            return []
        found = [p for p in self.directory.iterdir() if CHECKPOINT_PATTERN.match(p.name)]
        return sorted(found, key=lambda p: int(CHECKPOINT_PATTERN.match(p.name).group(1)))

    def save(self, state: dict[str, Any], frames: int) -> Path:
        self.directory.mkdir(parents=True, exist_ok=True)
        path = self.directory / f"checkpoint_{frames:012d}.pt"
        atomic_torch_save(state, path)
        for old in self.checkpoints()[: -self.keep_last]:
            old.unlink()
        return path

    def latest(self) -> Path | None:
        checkpoints = self.checkpoints()
        return checkpoints[-1] if checkpoints else None

    def load_latest(self) -> dict[str, Any] | None:
        path = self.latest()
        return None if path is None else safe_load(path)
