"""An append-only CSV of training metrics that survives being killed at any point."""

from __future__ import annotations

import csv
import io
import math
import os
from collections.abc import Mapping, Sequence
from pathlib import Path


class MetricsCSV:
    """Writes one row per call to ``append``, flushed and fsynced, under the file's header.

    A new file gets ``columns`` as its header. An existing one keeps its header, grown by the
    ``columns`` it lacks (its rows leave them empty), so that a run resumes after its code logs
    a new column; columns the file has and ``columns`` lacks stay, empty in new rows.
    ``truncate_after(frames)`` (used on resume) drops rows logged after the checkpoint that the
    run resumes from and a torn last line left by a crash, so that the file never holds a
    duplicated or partial row. Missing values are written as empty fields.

    Examples:
        >>> import tempfile, pathlib
        >>> path = pathlib.Path(tempfile.mkdtemp()) / "metrics.csv"
        >>> log = MetricsCSV(path, ["frames", "loss"])
        >>> log.append({"frames": 10, "loss": 0.5}); log.append({"frames": 20})
        >>> MetricsCSV(path, ["frames", "loss", "kl"]).columns
        ['frames', 'loss', 'kl']
        >>> path.read_text().splitlines()
        ['frames,loss,kl', '10,0.5,', '20,,']
    """

    def __init__(self, path: str | Path, columns: Sequence[str], frames_column: str = "frames") -> None:
        if frames_column not in columns:
            raise ValueError(f"columns must include {frames_column!r}, got {list(columns)}.")
        self.path = Path(path)
        self.frames_column = frames_column
        if not self.path.exists() or self.path.stat().st_size == 0:
            self.columns = list(columns)
            self._write_text(self._format(self.columns))
            return
        header, rows = self._read()
        if frames_column not in header:
            raise ValueError(f"{self.path} has columns {header}, without {frames_column!r}: it is no metrics file.")
        self.columns = [*header, *(column for column in columns if column not in header)]
        if len(self.columns) > len(header):
            self._replace(rows)

    def _format(self, values: Sequence[object]) -> str:
        buffer = io.StringIO()
        csv.writer(buffer, lineterminator="\n").writerow(values)
        return buffer.getvalue()

    def _write_text(self, text: str, mode: str = "w") -> None:
        with open(self.path, mode, newline="") as handle:
            handle.write(text)
            handle.flush()
            os.fsync(handle.fileno())

    def _read(self) -> tuple[list[str], list[list[str]]]:
        """The header and the complete rows (the part after the last newline is empty or torn)."""
        header, *lines = self.path.read_text().split("\n")[:-1]
        columns = next(csv.reader([header]))
        rows = [row for row in csv.reader(line for line in lines if line) if len(row) == len(columns)]
        return columns, rows

    def _replace(self, rows: Sequence[Sequence[str]]) -> None:
        """Writes the header and ``rows``, padded to its width, in place of the file, atomically."""
        padded = [[*row, *[""] * (len(self.columns) - len(row))] for row in rows]
        tmp = self.path.with_name(f".{self.path.name}.tmp")
        tmp.write_text("".join(self._format(values) for values in [self.columns, *padded]))
        os.replace(tmp, self.path)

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
        _, rows = self._read()
        index = self.columns.index(self.frames_column)
        self._replace([row for row in rows if int(row[index]) <= frames])


def _cell(value: object) -> object:
    if value is None or (isinstance(value, float) and math.isnan(value)):
        return ""
    if hasattr(value, "item"):
        return value.item()
    return value
