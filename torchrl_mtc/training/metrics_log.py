"""An append-only CSV of training metrics that survives being killed at any point."""

from __future__ import annotations

import csv
import io
import math
import os
from collections.abc import Mapping, Sequence
from pathlib import Path


class MetricsCSV:
    """Writes one row per call to ``append``, flushed and fsynced, with a fixed header.

    ``truncate_after(frames)`` (used on resume) drops rows logged after the checkpoint that the
    run resumes from and a torn last line left by a crash, so that the file never holds a
    duplicated or partial row. Missing values are written as empty fields.

    Examples:
        >>> import tempfile, pathlib
        >>> path = pathlib.Path(tempfile.mkdtemp()) / "metrics.csv"
        >>> log = MetricsCSV(path, ["frames", "loss"])
        >>> log.append({"frames": 10, "loss": 0.5}); log.append({"frames": 20})
        >>> path.read_text().splitlines()
        ['frames,loss', '10,0.5', '20,']
    """

    def __init__(self, path: str | Path, columns: Sequence[str], frames_column: str = "frames") -> None:
        if frames_column not in columns:
            raise ValueError(f"columns must include {frames_column!r}, got {list(columns)}.")
        self.path = Path(path)
        self.columns = list(columns)
        self.frames_column = frames_column
        if not self.path.exists() or self.path.stat().st_size == 0:
            self._write_text(self._format(self.columns))

    def _format(self, values: Sequence[object]) -> str:
        buffer = io.StringIO()
        csv.writer(buffer, lineterminator="\n").writerow(values)
        return buffer.getvalue()

    def _write_text(self, text: str, mode: str = "w") -> None:
        with open(self.path, mode, newline="") as handle:
            handle.write(text)
            handle.flush()
            os.fsync(handle.fileno())

    def append(self, row: Mapping[str, object]) -> None:
        unknown = set(row) - set(self.columns)
        if unknown:
            raise KeyError(f"unknown metric columns {sorted(unknown)}; known: {self.columns}.")
        values = [_cell(row.get(column)) for column in self.columns]
        self._write_text(self._format(values), mode="a")

    def rows(self) -> list[dict[str, str]]:
        with open(self.path, newline="") as handle:
            return list(csv.DictReader(handle))

    def truncate_after(self, frames: int) -> None:
        """Keeps the header and the complete rows with ``frames <= frames``."""
        text = self.path.read_text()
        lines = text.split("\n")
        complete = lines[:-1]  # the part after the last newline is empty or torn
        header, body = complete[0], complete[1:]
        if header.split(",") != self.columns:
            raise ValueError(
                f"{self.path} has columns {header.split(',')}, expected {self.columns}: "
                "it belongs to a run with another configuration."
            )
        index = self.columns.index(self.frames_column)
        kept = [line for line in body if _is_row(line, len(self.columns)) and int(line.split(",")[index]) <= frames]
        tmp = self.path.with_name(f".{self.path.name}.tmp")
        tmp.write_text("\n".join([header, *kept]) + "\n")
        os.replace(tmp, self.path)


def _cell(value: object) -> object:
    if value is None or (isinstance(value, float) and math.isnan(value)):
        return ""
    if hasattr(value, "item"):
        return value.item()
    return value


def _is_row(line: str, width: int) -> bool:
    return bool(line) and len(next(csv.reader([line]))) == width
