"""A dump format for replay state that is read back without unpickling anything.

A dump is a folder holding ``dump.json`` and ``tensors/<n>.bin``. ``dump.json`` is
``{"format": "torchrl-mtc-replay", "version": 1, "byteorder": "little", "state": ...}``, where
``state`` is a tree of JSON objects, lists, numbers, strings, booleans and nulls in which every
tensor is replaced by ``{"__tensor__": {"file": "tensors/<n>.bin", "dtype": "float32",
"shape": [...]}}``; the file holds the tensor's elements, C-contiguous, in that byte order.

:func:`load_state` checks the format name and version, the byte order, every dtype against a
fixed list, every file name and every file size before it maps a file, and raises
:class:`DumpFormatError` otherwise. Nothing is unpickled: a dump from someone else cannot run
code (TorchRL's own ``ReplayBuffer.dumps`` writes a pickle, ``prefetch.pkl``, and memmap
tensordicts read back with ``allow_pickle=True``).
"""

from __future__ import annotations

import itertools
import json
import re
import sys
from collections.abc import Iterator, Mapping
from pathlib import Path
from typing import Any

import torch

DUMP_FORMAT = "torchrl-mtc-replay"
DUMP_VERSION = 1
INDEX_FILE = "dump.json"
_TENSOR_DIR = "tensors"
_TENSOR_TAG = "__tensor__"
_TENSOR_FILE = re.compile(r"tensors/[0-9]{6,}\.bin")
_DTYPES = {
    str(dtype).removeprefix("torch."): dtype
    for dtype in (
        torch.bool,
        torch.uint8,
        torch.int8,
        torch.int16,
        torch.int32,
        torch.int64,
        torch.float16,
        torch.bfloat16,
        torch.float32,
        torch.float64,
    )
}


class DumpFormatError(ValueError):
    """A folder that is not a replay dump this version of torchrl_mtc reads."""


def save_state(folder: str | Path, state: Mapping[str, Any]) -> None:
    """Writes ``state`` (nested dicts with string keys, lists, tensors, numbers, strings, None).

    Tensors of the dtypes in ``_DTYPES`` are written as raw files; tuples are written as lists.
    The folder is created if needed.
    """
    folder = Path(folder)
    (folder / _TENSOR_DIR).mkdir(parents=True, exist_ok=True)
    names = (f"{_TENSOR_DIR}/{number:06d}.bin" for number in itertools.count())
    index = {
        "format": DUMP_FORMAT,
        "version": DUMP_VERSION,
        "byteorder": sys.byteorder,
        "state": _encode(state, "state", folder, names),
    }
    (folder / INDEX_FILE).write_text(json.dumps(index))


def load_state(folder: str | Path) -> dict[str, Any]:
    """Reads back what :func:`save_state` wrote, after checking the folder's format.

    Tensors come back memory-mapped, copy-on-write: writing to them leaves the files unchanged.
    """
    folder = Path(folder)
    index_path = folder / INDEX_FILE
    if not index_path.is_file():
        raise DumpFormatError(f"{folder} is not a torchrl-mtc replay dump: it has no {INDEX_FILE}.")
    try:
        index = json.loads(index_path.read_text())
    except (UnicodeDecodeError, json.JSONDecodeError) as error:
        raise DumpFormatError(f"{index_path} is not valid JSON: {error}.") from error
    if not isinstance(index, dict) or index.get("format") != DUMP_FORMAT:
        found = index.get("format") if isinstance(index, dict) else type(index).__name__
        raise DumpFormatError(f"{index_path} has format={found!r}, expected {DUMP_FORMAT!r}.")
    if index.get("version") != DUMP_VERSION:
        raise DumpFormatError(
            f"{index_path} has version={index.get('version')!r}; this torchrl_mtc reads "
            f"version {DUMP_VERSION}."
        )
    if index.get("byteorder") != sys.byteorder:
        raise DumpFormatError(
            f"{index_path} was written with byteorder={index.get('byteorder')!r}; this machine "
            f"is {sys.byteorder!r}."
        )
    state = _decode(index.get("state"), "state", folder)
    if not isinstance(state, dict):
        raise DumpFormatError(f"{index_path}: the state is a {type(state).__name__}, not a dict.")
    return state


def _encode(value: Any, where: str, folder: Path, names: Iterator[str]) -> Any:
    if isinstance(value, torch.Tensor):
        dtype = str(value.dtype).removeprefix("torch.")
        if dtype not in _DTYPES:
            raise TypeError(
                f"cannot dump {where}: dtype {value.dtype} is not one of {list(_DTYPES)}."
            )
        name = next(names)
        flat = value.detach().to("cpu").contiguous().reshape(-1)
        flat.view(torch.uint8).numpy().tofile(folder / name)
        return {_TENSOR_TAG: {"file": name, "dtype": dtype, "shape": list(value.shape)}}
    if isinstance(value, Mapping):
        encoded = {}
        for key, item in value.items():
            if not isinstance(key, str) or key.startswith("__"):
                raise TypeError(
                    f"cannot dump the key {key!r} of {where}: keys must be strings that do not "
                    "start with '__'."
                )
            encoded[key] = _encode(item, f"{where}.{key}", folder, names)
        return encoded
    if isinstance(value, (list, tuple)):
        return [_encode(item, f"{where}[{i}]", folder, names) for i, item in enumerate(value)]
    if value is None or isinstance(value, (bool, int, float, str)):
        return value
    raise TypeError(
        f"cannot dump {where}: a {type(value).__name__} is not a tensor, number, string, list "
        "or dict."
    )


def _decode(value: Any, where: str, folder: Path) -> Any:
    if isinstance(value, dict):
        if _TENSOR_TAG in value:
            if len(value) != 1:
                raise DumpFormatError(
                    f"{where}: a tensor entry has the extra keys {sorted(value)}."
                )
            return _read_tensor(value[_TENSOR_TAG], where, folder)
        if any(key.startswith("__") for key in value):
            raise DumpFormatError(f"{where}: unknown tagged entry {sorted(value)}.")
        return {key: _decode(item, f"{where}.{key}", folder) for key, item in value.items()}
    if isinstance(value, list):
        return [_decode(item, f"{where}[{i}]", folder) for i, item in enumerate(value)]
    return value


def _read_tensor(spec: Any, where: str, folder: Path) -> torch.Tensor:
    if not isinstance(spec, dict) or set(spec) != {"file", "dtype", "shape"}:
        raise DumpFormatError(
            f"{where}: a tensor entry needs 'file', 'dtype' and 'shape', got {spec!r}."
        )
    name, dtype_name, shape = spec["file"], spec["dtype"], spec["shape"]
    if not isinstance(name, str) or not _TENSOR_FILE.fullmatch(name):
        raise DumpFormatError(f"{where}: {name!r} is not a tensor file name (tensors/<n>.bin).")
    dtype = _DTYPES.get(dtype_name) if isinstance(dtype_name, str) else None
    if dtype is None:
        raise DumpFormatError(f"{where}: dtype {dtype_name!r} is not one of {list(_DTYPES)}.")
    if not isinstance(shape, list) or not all(
        isinstance(size, int) and not isinstance(size, bool) and size >= 0 for size in shape
    ):
        raise DumpFormatError(f"{where}: shape {shape!r} is not a list of sizes.")
    path = folder / name
    expected = torch.Size(shape).numel() * dtype.itemsize
    found = path.stat().st_size if path.is_file() else None
    if found != expected:
        raise DumpFormatError(
            f"{where}: {path} holds {found} bytes; a {dtype_name} tensor of shape {shape} needs "
            f"{expected}."
        )
    if not expected:
        return torch.empty(shape, dtype=dtype)
    raw = torch.from_file(str(path), shared=False, size=expected, dtype=torch.uint8)
    return raw.view(dtype).reshape(shape)
