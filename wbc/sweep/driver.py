"""Running a sweep: the runs not yet in its table, on an engine, into the table, with a progress bar.

:func:`run_sweep` writes into ``out``:

- ``results.parquet`` and ``results.csv``: the table (:mod:`wbc.sweep.table`), written as runs finish;
- ``sweep.json``: what the columns are (parameters, units, the timing columns) for ``wbc sweep report``,
  and ``sweep.yaml``, a copy of the sweep file;
- ``logs/<index>_<run_id>.npz`` (or ``.csv``): each run's full record, when the file asks for it.

A table already in ``out`` is continued only with ``resume``: the runs already in it are skipped, but for
``crashed`` ones (a worker died: nothing the run itself decided), which run again. A table with a row
that is not a run of this sweep (its file changed since) is refused, so that no table mixes two sweeps.
Ctrl-C stops the engine, writes the table and returns (``interrupted``); ``resume`` continues it.
"""

from __future__ import annotations

import json
import shutil
import sys
import time
from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from wbc.errors import ConfigurationError
from wbc.sim.progress import Progress
from wbc.sim.record import Record
from wbc.sweep.engines import Engine, make_engine
from wbc.sweep.file import Sweep
from wbc.sweep.params import RUN_PARAMETERS
from wbc.sweep.runs import CRASHED, TIMING_COLUMNS, columns, expand
from wbc.sweep.table import ResultTable, read_rows

META, COPY, LOGS = "sweep.json", "sweep.yaml", "logs"


@dataclass
class SweepResult:
    """What a call of :func:`run_sweep` did: the sweep's ``total`` runs, ``skipped`` (already in the table),
    ``ran`` now; over the whole table, ``ok`` and ``failures`` by kind; ``wall_s`` [s] of the engine
    (from its start to its last run), and whether Ctrl-C ended it."""

    out: Path
    total: int
    skipped: int
    ran: int = 0
    ok: int = 0
    failures: dict[str, int] = field(default_factory=dict)
    interrupted: bool = False
    wall_s: float = 0.0
    engine: str = ""
    workers: int = 0

    @property
    def complete(self) -> bool:
        return self.ok + sum(self.failures.values()) == self.total


def describe(sweep: Sweep) -> dict[str, Any]:
    """The sweep's ``sweep.json``: parameters, axes, units and the timing columns."""
    units = {f"rms:{task}": unit for task, unit in sweep.base.units.items()}
    units.update({k: RUN_PARAMETERS[k].unit for k in sweep.columns if k in RUN_PARAMETERS})
    units.update(torque_peak="N m", tick_median_us="µs", tick_p99_us="µs", wall_s="s", t_end="s")
    settings = {**sweep.base.settings, **{k: v for k, v in sweep.fixed.items() if k in RUN_PARAMETERS}}
    return {"sweep": sweep.name, "file": str(sweep.path.resolve()), "description": sweep.description,
            "base": sweep.base.name, "stack_file": sweep.base.stack_file, "parameters": sweep.columns,
            "axes": [{"name": a.name, "keys": list(a.keys), "size": len(a.points)} for a in sweep.axes],
            "fixed": sweep.fixed, "settings": settings, "tasks": list(sweep.base.units), "units": units,
            "runs": sweep.size, "timing_columns": list(TIMING_COLUMNS), "log": sweep.log}


def _save_log(out: Path, row: dict[str, Any], record: Record, fmt: str) -> str:
    name = f"{LOGS}/{int(row['index']):05d}_{row['run_id']}.{fmt}"
    record.save(out / name)
    return name


def _label(row: dict[str, Any], parameters: list[str]) -> str:
    values = ", ".join(f"{k}={row[k]}" for k in parameters)
    return f"run {row['index']} ({values})"


def run_sweep(sweep: Sweep, out: Path, engine: str | None = None, workers: int | None = None,
              address: str | None = None, resume: bool = False, progress: bool = True) -> SweepResult:
    """Run the runs of ``sweep`` that are not in ``out``'s table yet (see the module docstring).

    ``engine``, ``workers`` and ``address`` default to the sweep file's (``local``, the machine's cores).
    Bad settings, or a table in ``out`` that cannot be continued, raise
    :class:`~wbc.errors.ConfigurationError` before anything runs.
    """
    specs = expand(sweep)
    rows = read_rows(out)
    if rows and not resume:
        raise ConfigurationError(f"{out} already holds a sweep table ({len(rows)} rows): pass --resume to continue "
                                 "it, or choose another --out")
    ids = {spec.run_id for spec in specs}
    foreign = [r for r in rows if r["run_id"] not in ids]
    if foreign:
        raise ConfigurationError(f"{out}: {len(foreign)} of the table's {len(rows)} rows are not runs of "
                                 f"{sweep.path} (the file or its base changed since?); choose another --out")
    table = ResultTable(out, columns(sweep.columns, tuple(sweep.base.units)),
                        [r for r in rows if r["failure"] != CRASHED])
    todo = [spec for spec in specs if spec.run_id not in table]
    result = SweepResult(out, len(specs), len(table))
    out.mkdir(parents=True, exist_ok=True)
    (out / META).write_text(json.dumps(describe(sweep), indent=2, default=str) + "\n")
    if sweep.path.resolve() != (out / COPY).resolve():
        shutil.copyfile(sweep.path, out / COPY)
    chosen: Engine | None = None
    try:
        if todo:
            chosen = make_engine(engine or sweep.engine, workers or sweep.workers, address or sweep.address)
            result.engine, result.workers = chosen.name, chosen.workers
            if progress:
                print(f"wbc sweep {sweep.name}: {len(specs)} runs, {len(table)} already in {out}, {len(todo)} to run "
                      f"on {chosen.name} ({chosen.workers} worker{'s' if chosen.workers != 1 else ''})",
                      file=sys.stderr, flush=True)
            bar = Progress(progress, len(todo), f"wbc sweep {sweep.name}", "runs")
            began = time.perf_counter()
            try:
                for outcome in chosen.results(todo):
                    row = outcome.row
                    if outcome.record is not None and sweep.log is not None:
                        row["log"] = _save_log(out, row, outcome.record, sweep.log)
                    table.add(row)
                    result.ran += 1
                    bar.advance()
                    if not row["ok"]:
                        bar.note(f"{_label(row, sweep.columns)}: {row['failure']}: {str(row['reason'])[:240]}")
                    table.write_due()
            finally:
                result.wall_s = time.perf_counter() - began
                bar.close()
    except KeyboardInterrupt:
        result.interrupted = True
    finally:
        if chosen is not None:
            chosen.close()
        table.write()
    counts = Counter(str(r["failure"]) for r in table.rows.values())
    result.ok = counts.pop("", 0)
    result.failures = dict(counts)
    return result
