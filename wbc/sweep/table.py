"""The result table of a sweep: one row per run, kept on disk as the runs finish.

``DIR/results.parquet`` is the table (the one ``--resume`` reads); ``DIR/results.csv`` holds the same
rows for a spreadsheet. Both are rewritten whole, rows in run order, at most every ``every`` seconds
while a sweep runs, and at its end or when it is interrupted. Each write goes to a temporary file that
then replaces the old one, so the table on disk is always a whole table: a sweep killed at any moment
leaves the rows it had written (a hard kill loses at most the last ``every`` seconds of rows).

Columns (:func:`wbc.sweep.runs.columns`) keep one type each: a column of numbers is float if any of them
is, a column of mixed kinds is text.
"""

from __future__ import annotations

import math
import os
import time
from collections.abc import Iterable, Sequence
from pathlib import Path
from typing import Any, TypeGuard

from wbc.errors import ConfigurationError

PARQUET, CSV = "results.parquet", "results.csv"
WRITE_EVERY = 1.0
"""[s] the shortest time between two writes while a sweep runs"""


def _number(value: object) -> TypeGuard[int | float]:
    return isinstance(value, (int, float)) and not isinstance(value, bool)


def to_arrow(rows: Sequence[dict[str, Any]], columns: Sequence[str]) -> Any:
    """The rows as a ``pyarrow.Table``: ``columns`` first, then any other key in order of appearance."""
    import pyarrow as pa

    names = list(dict.fromkeys([*columns, *(k for row in rows for k in row)]))
    arrays = []
    for name in names:
        values = [row.get(name) for row in rows]
        present = [v for v in values if v is not None]
        if present and all(_number(v) for v in present) and any(isinstance(v, float) for v in present):
            values = [None if v is None else float(v) for v in values]
        try:
            arrays.append(pa.array(values))
        except (pa.ArrowInvalid, pa.ArrowTypeError):
            arrays.append(pa.array([None if v is None else str(v) for v in values], type=pa.string()))
    return pa.Table.from_arrays(arrays, names=names)


def read_rows(folder: Path) -> list[dict[str, Any]]:
    """The rows of the table in ``folder`` (``[]`` when there is none), in run order."""
    path = folder / PARQUET
    if not path.is_file():
        return []
    import pyarrow.parquet as pq

    try:
        rows: list[dict[str, Any]] = pq.read_table(path).to_pylist()
    except Exception as exc:  # pyarrow's errors are not one class
        raise ConfigurationError(f"{path} is not a readable sweep table: {exc}") from None
    return sorted(rows, key=lambda r: int(r["index"]))


class ResultTable:
    """The rows of a sweep by ``run_id``, written to ``folder`` (see the module docstring)."""

    def __init__(self, folder: Path, columns: Sequence[str], rows: Iterable[dict[str, Any]] = ()) -> None:
        self.folder = folder
        self.columns = list(columns)
        self.rows: dict[str, dict[str, Any]] = {str(r["run_id"]): r for r in rows}
        self._written = -math.inf
        self._dirty = False

    def __len__(self) -> int:
        return len(self.rows)

    def __contains__(self, run_id: object) -> bool:
        return run_id in self.rows

    def add(self, row: dict[str, Any]) -> None:
        self.rows[str(row["run_id"])] = row
        self._dirty = True

    def write(self) -> None:
        """Write both files now (atomically: each replaces the old one whole)."""
        import pyarrow.csv
        import pyarrow.parquet as pq

        self.folder.mkdir(parents=True, exist_ok=True)
        table = to_arrow(sorted(self.rows.values(), key=lambda r: int(r["index"])), self.columns)
        for name, write in ((PARQUET, pq.write_table), (CSV, pyarrow.csv.write_csv)):
            temporary = self.folder / f".{name}.partial"
            write(table, temporary)
            os.replace(temporary, self.folder / name)
        self._written, self._dirty = time.monotonic(), False

    def write_due(self, every: float = WRITE_EVERY) -> None:
        """Write if rows were added and the last write is ``every`` seconds old."""
        if self._dirty and time.monotonic() - self._written >= every:
            self.write()


def _figure(column: str) -> bool:
    """A summary figure of a run's ticks (``rms:``, ``status:``, the torque peak)."""
    return column.startswith(("rms:", "status:", "torque_peak"))


def differences(a: Sequence[dict[str, Any]], b: Sequence[dict[str, Any]], ignore: Iterable[str] = (),
                rtol: float = 1e-9, strict: bool = False) -> list[str]:
    """Where two tables' rows (matched by ``run_id``) differ, leaving out the ``ignore`` columns; numbers
    equal to ``rtol`` (relative). ``[]``: the same results.

    Unless ``strict``, of a run that diverged in both tables the figures of its ticks are left out too (it
    is compared on its parameters, how and when it ended): a state that blows up grows any difference of
    the last bit without bound, and two runs of one spec can differ in the last bit (proxsuite's solves,
    see tests/test_sweep.py), even on one engine.
    """
    skip = set(ignore)
    left, right = {r["run_id"]: r for r in a}, {r["run_id"]: r for r in b}
    out = [f"run {k} is only in the {'first' if k in left else 'second'} table" for k in sorted(set(left) ^ set(right))]
    for key in sorted(set(left) & set(right)):
        x, y = left[key], right[key]
        blown_up = not strict and bool(x.get("diverged")) and bool(y.get("diverged"))
        for column in sorted((set(x) | set(y)) - skip):
            if blown_up and _figure(column):
                continue
            u, v = x.get(column), y.get(column)
            close = _number(u) and _number(v) and math.isclose(u, v, rel_tol=rtol, abs_tol=0.0)
            if u != v and not close:
                out.append(f"run {key} (index {x.get('index')}): {column} = {u!r} and {v!r}")
    return out
