"""Crash-safe checkpoints that load with ``torch.load(..., weights_only=True)``.

A checkpoint holds only tensors, numbers, strings and containers of them, so loading one
from someone else cannot run code. Files are written to a temporary name and renamed into
place, so a run killed mid-write leaves the previous checkpoint intact.
"""

from __future__ import annotations

import errno
import io
import os
import pickle
import random
import re
import shutil
import warnings
import zipfile
from pathlib import Path
from typing import Any

import numpy as np
import torch

CHECKPOINT_PATTERN = re.compile(r"^checkpoint_(\d{12})\.pt$")


def require_free_space(directory: str | Path, needed: int, what: str) -> None:
    """Raises ``OSError(ENOSPC)`` with a clear message when ``directory`` has less than ``needed`` bytes free.

    Checked before writes that would otherwise fail obscurely (``torch.save``'s "enforce fail at
    inline_container.cc") or kill the process (a memory-mapped write to a full disk is a SIGBUS).
    """
    free = shutil.disk_usage(directory).free
    if free < needed:
        raise OSError(
            errno.ENOSPC,
            f"no space left in {directory}: writing {what} needs {needed / 1e6:.1f} MB, "
            f"{free / 1e6:.1f} MB are free. Free some space and resume the run: it continues "
            "from its last complete checkpoint",
        )


def atomic_torch_save(obj: Any, path: str | Path) -> None:
    """``torch.save`` to a temporary file in the same folder, fsync, then rename over ``path``.

    The bytes are made in memory first, so a full disk is reported (``OSError`` ENOSPC, naming
    the file) before anything is written, and never leaves a partial file behind.
    """
    path = Path(path)
    buffer = io.BytesIO()
    torch.save(obj, buffer)
    data = buffer.getbuffer()
    require_free_space(path.parent, len(data), str(path))
    tmp = path.with_name(f".{path.name}.tmp")
    try:
        with open(tmp, "wb") as handle:
            handle.write(data)
            handle.flush()
            os.fsync(handle.fileno())
    except OSError:
        tmp.unlink(missing_ok=True)
        raise
    os.replace(tmp, path)


class UnreadableFileError(ValueError):
    """A checkpoint or policy file that is truncated, damaged, or holds more than plain data."""


def safe_load(path: str | Path) -> Any:
    """Loads a file written by this library with ``weights_only=True`` (no code execution).

    Raises:
        UnreadableFileError: naming the file, when it is truncated, damaged or not a torch file,
            or when it holds objects other than tensors, numbers, strings and containers.
    """
    try:
        return torch.load(path, map_location="cpu", weights_only=True)
    except (RuntimeError, EOFError, KeyError, zipfile.BadZipFile, pickle.UnpicklingError, ValueError) as error:
        raise UnreadableFileError(
            f"{path} cannot be read as a torchrl-mtc file (truncated, damaged, or not plain "
            f"tensors and numbers): {type(error).__name__}: {str(error).splitlines()[0] if str(error) else ''}"
        ) from error


def rng_state() -> dict[str, Any]:
    """The torch (CPU and every CUDA device), numpy and Python RNG states as plain tensors and numbers."""
    kind, keys, position, has_gauss, cached = np.random.get_state()
    version, python_state, gauss = random.getstate()
    return {
        "torch": torch.get_rng_state(),
        "cuda": torch.cuda.get_rng_state_all() if torch.cuda.is_available() else [],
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
    """Restores what :func:`rng_state` returned (CUDA states when this machine has as many devices)."""
    torch.set_rng_state(state["torch"])
    cuda_states = state.get("cuda", [])
    if cuda_states and torch.cuda.is_available() and torch.cuda.device_count() == len(cuda_states):
        torch.cuda.set_rng_state_all(cuda_states)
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

    def latest_frames(self) -> int:
        """The frames of the newest checkpoint, where a resume continues (0 without one)."""
        latest = self.latest()
        return 0 if latest is None else int(CHECKPOINT_PATTERN.match(latest.name).group(1))

    def load_latest(self) -> dict[str, Any] | None:
        """The newest checkpoint that loads; a damaged newer one is skipped with a warning."""
        found = self.load_latest_readable()
        return None if found is None else found[1]

    def load_latest_readable(self) -> tuple[Path, dict[str, Any]] | None:
        """``(path, state)`` of the newest checkpoint that loads, or ``None`` when none does.

        Each damaged checkpoint on the way (truncated by a full disk, say) is named in a
        ``UserWarning`` and left in place.
        """
        for path in reversed(self.checkpoints()):
            try:
                return path, safe_load(path)
            except UnreadableFileError as error:
                warnings.warn(f"skipping damaged checkpoint: {error}", stacklevel=2)
        return None
