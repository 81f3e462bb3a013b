"""The record of a closed-loop run, one row per tick, and its files (CSV or NPZ).

Shapes, with ``n`` ticks: ``t (n,)`` [s], ``q (n, nq)``, ``qd (n, nv)``, ``u (n, nu)`` [N m];
``errors[name] (n,)`` the error norm of stack entry ``name`` [its unit: m, rad, N, ...; NaN where it was
disabled]; ``traces[name] = (values, targets)``, each ``(n, k)``, the task's value and target where it
has a point-like one (a frame's origin, the CoM, joint values); ``forces[contact] (n, dim)`` the
contact's force in its frame [N, N m] (NaN where it was not in force); ``wrenches[frame] (n, 6)`` the
external wrench measured at a frame the stack reads (``f_ext``, :mod:`wbc.wrenches`: on the robot, world
axes, about the frame's origin [N, N m]; NaN where it was not read); ``build_us``, ``solve_us``,
``tick_us (n,)`` the time of ``controller.build``, of ``controller.solve_problem`` and their sum [µs];
``status (n,)`` the :class:`~wbc.TickStatus` values. ``names`` has the joint names and what the columns
of ``q``, ``qd`` and ``u`` are (:func:`coordinate_names`; a muscle robot's ``u`` columns are its muscles'
forces [N]); ``meta`` says what ran (stack, plant, metric, cascade) for titles and reports.

CSV files have one row per tick and a header naming every column: ``t``, ``q:<coordinate>``,
``qd:<coordinate>``, ``u:<joint>``, ``err:<task>``, ``value:<task>:<i>``, ``target:<task>:<i>``,
``force:<contact>:<i>``,
``wrench:<frame>:<i>``, ``build_us``, ``solve_us``, ``tick_us``, ``status``. NPZ files hold the same
arrays by key, and ``meta`` and ``units`` too. :meth:`Record.load` reads both back (and the older
CSV files with ``q0, q1, ...`` columns).
"""

from __future__ import annotations

import csv
import json
import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import numpy.typing as npt

from wbc.errors import ConfigurationError
from wbc.robot import Robot

Array = npt.NDArray[np.float64]

ERROR_PREFIX = "err:"
SAVE_FORMATS = (".csv", ".npz")
_BASE_Q = ("base_x", "base_y", "base_z", "base_qx", "base_qy", "base_qz", "base_qw")
_BASE_V = ("base_vx", "base_vy", "base_vz", "base_wx", "base_wy", "base_wz")


@dataclass(frozen=True)
class Names:
    """Column names: the configuration and velocity coordinates and the command's entries (the actuated
    joints, or a muscle robot's muscles)."""

    q: tuple[str, ...]
    qd: tuple[str, ...]
    joints: tuple[str, ...]


def coordinate_names(robot: Robot) -> Names:
    """``q`` and ``qd`` coordinate names (a free flyer's ``base_x .. base_qw`` and ``base_vx .. base_wz``, then
    each joint; a joint of several coordinates gets ``:<i>``), and the command's entries
    (:attr:`wbc.Robot.actuator_names`)."""
    model = robot.model
    q: list[str] = list(_BASE_Q) if robot.floating_base else []
    v: list[str] = list(_BASE_V) if robot.floating_base else []
    for j in range(2 if robot.floating_base else 1, model.njoints):
        name = str(model.names[j])
        q += [name] if model.nqs[j] == 1 else [f"{name}:{i}" for i in range(model.nqs[j])]
        v += [name] if model.nvs[j] == 1 else [f"{name}:{i}" for i in range(model.nvs[j])]
    return Names(tuple(q), tuple(v), robot.actuator_names)


@dataclass
class Record:
    """A closed-loop run, one row per tick (see the module docstring for every field)."""

    t: Array
    q: Array
    qd: Array
    u: Array
    errors: dict[str, Array] = field(default_factory=dict)
    solve_us: Array = field(default_factory=lambda: np.zeros(0))
    status: npt.NDArray[np.str_] = field(default_factory=lambda: np.zeros(0, dtype="<U16"))
    build_us: Array = field(default_factory=lambda: np.zeros(0))
    traces: dict[str, tuple[Array, Array]] = field(default_factory=dict)
    forces: dict[str, Array] = field(default_factory=dict)
    names: Names | None = None
    wrenches: dict[str, Array] = field(default_factory=dict)
    """the measured external wrench at each frame the stack read, ``(n, 6)`` [N, N m] (module docstring)"""
    units: dict[str, str] = field(default_factory=dict)
    """the unit of each entry's error (``m``, ``rad``, ``N``, ...)"""
    meta: dict[str, str] = field(default_factory=dict)

    def __len__(self) -> int:
        return int(self.t.shape[0])

    @property
    def tick_us(self) -> Array:
        """``build_us + solve_us`` [µs] (``solve_us`` alone for a record without build times)."""
        if self.build_us.shape != self.solve_us.shape or not np.any(np.isfinite(self.build_us)):
            return self.solve_us  # a record without build times: its solve time is the whole tick
        return np.asarray(self.build_us + self.solve_us)

    @property
    def joint_names(self) -> tuple[str, ...]:
        """The actuated joints, the columns of ``u`` (``u0, u1, ...`` without names)."""
        if self.names is not None:
            return self.names.joints
        return tuple(f"u{i}" for i in range(self.u.shape[1]))

    @classmethod
    def empty(cls, n: int, robot: Robot, entries: list[str], contacts: dict[str, int]) -> Record:
        """A record of ``n`` preallocated rows (NaN) for ``robot``, its stack entries and ``{contact: dim}``."""
        nan = math.nan
        return cls(
            t=np.full(n, nan), q=np.full((n, robot.nq), nan), qd=np.full((n, robot.nv), nan),
            u=np.full((n, robot.nu), nan), errors={name: np.full(n, nan) for name in entries},
            solve_us=np.full(n, nan), status=np.full(n, "", dtype="<U16"), build_us=np.full(n, nan),
            forces={name: np.full((n, dim), nan) for name, dim in contacts.items()}, names=coordinate_names(robot),
        )

    def head(self, k: int) -> Record:
        """The first ``k`` rows (copies)."""
        return Record(
            t=self.t[:k].copy(), q=self.q[:k].copy(), qd=self.qd[:k].copy(), u=self.u[:k].copy(),
            errors={name: err[:k].copy() for name, err in self.errors.items()},
            solve_us=self.solve_us[:k].copy(), status=self.status[:k].copy(), build_us=self.build_us[:k].copy(),
            traces={name: (v[:k].copy(), r[:k].copy()) for name, (v, r) in self.traces.items()},
            forces={name: f[:k].copy() for name, f in self.forces.items()}, names=self.names,
            units=dict(self.units), meta=dict(self.meta), wrenches={name: w[:k].copy() for name, w in
                                                                    self.wrenches.items()},
        )

    # -- helpers ---------------------------------------------------------
    def error(self, name: str) -> Array:
        """The error-norm series of stack entry ``name`` (``"err:"`` prefix optional)."""
        key = name[len(ERROR_PREFIX):] if name.startswith(ERROR_PREFIX) and name not in self.errors else name
        try:
            return self.errors[key]
        except KeyError:
            raise ConfigurationError(f"no task {name!r} in this record; recorded tasks are: "
                                     f"{', '.join(repr(n) for n in self.errors) or 'none'}") from None

    def rms_error(self, name: str) -> float:
        """Root mean square of the error norm of ``name`` over the ticks where it was enabled (NaN if never)."""
        err = self.error(name)
        err = err[np.isfinite(err)]
        return float(np.sqrt(np.mean(np.square(err)))) if err.size else math.nan

    def max_error(self, name: str) -> float:
        """Largest error norm of ``name`` (NaN if never enabled)."""
        err = self.error(name)
        err = err[np.isfinite(err)]
        return float(np.max(err)) if err.size else math.nan

    def status_counts(self) -> dict[str, int]:
        """How many ticks ended with each status."""
        values, counts = np.unique(self.status, return_counts=True)
        return {str(v): int(c) for v, c in zip(values, counts, strict=True)}

    def figures(self) -> dict[str, object]:
        """The summary figures of the run (as ``wbc run`` prints them; NaN written as None): ticks, the RMS
        error per task [its unit], the torque peak [N m] and its joint, the tick median and p99 [µs], and the
        ticks per status."""
        out: dict[str, object] = {"ticks": len(self), "status": self.status_counts(),
                                  "rms_error": {name: _finite_or_none(self.rms_error(name)) for name in self.errors}}
        if len(self):
            peak = np.abs(self.u).max(axis=0)
            tick = self.tick_us[np.isfinite(self.tick_us)]
            finite = bool(np.any(np.isfinite(peak)))
            out.update(torque_peak=_finite_or_none(float(np.nanmax(peak))) if finite else None,
                       torque_peak_joint=self.joint_names[int(np.nanargmax(peak))] if finite else None,
                       tick_median_us=_finite_or_none(float(np.median(tick))) if tick.size else None,
                       tick_p99_us=_finite_or_none(float(np.percentile(tick, 99))) if tick.size else None)
        return out

    def summary(self) -> str:
        """A few human-readable lines: duration, per-task RMS / max error, tick time, statuses."""
        n = len(self)
        if n == 0:
            return "empty record (0 ticks)"
        dt = float(self.t[1] - self.t[0]) if n > 1 else math.nan
        lines = [f"{n} ticks, t = {self.t[0]:.4g} .. {self.t[-1]:.4g} s (dt = {dt:.3g} s)"]
        for name in self.errors:
            unit = f" {self.units[name]}" if self.units.get(name) else ""
            lines.append(f"  {name}: RMS error {self.rms_error(name):.4g}{unit}, max {self.max_error(name):.4g}{unit}")
        tick = self.tick_us[np.isfinite(self.tick_us)]
        if tick.size:
            lines.append(f"  tick time: median {np.median(tick):.1f} us, p99 {np.percentile(tick, 99):.1f} us")
        lines.append("  status: " + ", ".join(f"{k} {v}" for k, v in self.status_counts().items()))
        return "\n".join(lines)

    # -- files -----------------------------------------------------------
    def _names(self) -> Names:
        if self.names is not None:
            return self.names
        return Names(tuple(f"q{i}" for i in range(self.q.shape[1])), tuple(f"qd{i}" for i in range(self.qd.shape[1])),
                     tuple(f"u{i}" for i in range(self.u.shape[1])))

    def _blocks(self) -> list[tuple[list[str], Array]]:
        """The numeric columns in file order: their headers and their values ``(n, k)``."""
        names = self._names()
        n = len(self)
        blocks: list[tuple[list[str], Array]] = [
            (["t"], self.t.reshape(n, 1)), ([f"q:{c}" for c in names.q], self.q),
            ([f"qd:{c}" for c in names.qd], self.qd), ([f"u:{c}" for c in names.joints], self.u),
        ]
        blocks += [([ERROR_PREFIX + name], err.reshape(n, 1)) for name, err in self.errors.items()]
        for name, (values, targets) in self.traces.items():
            blocks.append(([f"value:{name}:{i}" for i in range(values.shape[1])], values))
            blocks.append(([f"target:{name}:{i}" for i in range(targets.shape[1])], targets))
        blocks += [([f"force:{name}:{i}" for i in range(f.shape[1])], f) for name, f in self.forces.items()]
        blocks += [([f"wrench:{name}:{i}" for i in range(6)], w) for name, w in self.wrenches.items()]
        build = self.build_us if self.build_us.shape == self.t.shape else np.full(n, math.nan)
        blocks += [(["build_us"], build.reshape(n, 1)), (["solve_us"], self.solve_us.reshape(n, 1)),
                   (["tick_us"], self.tick_us.reshape(n, 1))]
        return blocks

    def columns(self) -> list[str]:
        """The CSV header (see the module docstring)."""
        return [h for headers, _ in self._blocks() for h in headers] + ["status"]

    def save(self, path: str | Path) -> Path:
        """Write the record to ``path``: ``.csv`` (one row per tick, header :meth:`columns`) or ``.npz``."""
        path = Path(path)
        suffix = path.suffix.lower()
        if suffix not in SAVE_FORMATS:
            raise ConfigurationError(f"cannot save a record as {path.name!r}; use a file ending in "
                                     f"{' or '.join(SAVE_FORMATS)}")
        path.parent.mkdir(parents=True, exist_ok=True)
        names = self._names()
        if suffix == ".npz":
            arrays: dict[str, npt.NDArray[np.generic]] = {
                "t": self.t, "q": self.q, "qd": self.qd, "u": self.u, "solve_us": self.solve_us,
                "build_us": self.build_us, "status": self.status.astype(str),
                "q_names": np.array(names.q, dtype=str), "qd_names": np.array(names.qd, dtype=str),
                "joint_names": np.array(names.joints, dtype=str), "meta": np.array(json.dumps(self.meta)),
                "units": np.array(json.dumps(self.units)),
                "error_names": np.array(list(self.errors), dtype=str),
                "errors": (np.column_stack(list(self.errors.values())) if self.errors else np.zeros((len(self), 0))),
                "trace_names": np.array(list(self.traces), dtype=str),
                "force_names": np.array(list(self.forces), dtype=str),
                "wrench_names": np.array(list(self.wrenches), dtype=str),
            }
            for i, wrench in enumerate(self.wrenches.values()):
                arrays[f"wrench_{i}"] = wrench
            for i, (values, targets) in enumerate(self.traces.values()):
                arrays[f"trace_value_{i}"], arrays[f"trace_target_{i}"] = values, targets
            for i, force in enumerate(self.forces.values()):
                arrays[f"force_{i}"] = force
            np.savez(path, **arrays)  # type: ignore[arg-type]
            return path
        blocks = self._blocks()
        numbers = np.column_stack([values for _, values in blocks]) if len(self) else np.zeros((0, 0))
        with path.open("w", newline="") as fh:
            writer = csv.writer(fh)
            writer.writerow(self.columns())
            for row, status in zip(numbers, self.status, strict=True):
                writer.writerow([repr(float(x)) for x in row] + [str(status)])
        return path

    @classmethod
    def load(cls, path: str | Path) -> Record:
        """Read a record written by :meth:`save` (CSV or NPZ)."""
        path = Path(path)
        suffix = path.suffix.lower()
        if suffix == ".npz":
            return _load_npz(path)
        if suffix != ".csv":
            raise ConfigurationError(f"cannot load a record from {path.name!r}; use a .csv or .npz file")
        return _load_csv(path)


def _finite_or_none(value: float) -> float | None:
    return value if math.isfinite(value) else None


def _load_npz(path: Path) -> Record:
    with np.load(path, allow_pickle=False) as f:
        keys = set(f.files)
        errors = {str(n): f["errors"][:, i].copy() for i, n in enumerate(f["error_names"])}
        t = np.array(f["t"])
        record = Record(t=t, q=f["q"], qd=f["qd"], u=f["u"], errors=errors, solve_us=f["solve_us"],
                        status=f["status"].astype("<U16"),
                        build_us=f["build_us"] if "build_us" in keys else np.full(t.shape, math.nan))
        if "q_names" in keys:
            record.names = Names(tuple(str(x) for x in f["q_names"]), tuple(str(x) for x in f["qd_names"]),
                                 tuple(str(x) for x in f["joint_names"]))
            record.meta = json.loads(str(f["meta"]))
            record.units = json.loads(str(f["units"]))
            record.traces = {str(n): (f[f"trace_value_{i}"], f[f"trace_target_{i}"])
                             for i, n in enumerate(f["trace_names"])}
            record.forces = {str(n): f[f"force_{i}"] for i, n in enumerate(f["force_names"])}
        if "wrench_names" in keys:
            record.wrenches = {str(n): f[f"wrench_{i}"] for i, n in enumerate(f["wrench_names"])}
        return record


def _load_csv(path: Path) -> Record:
    with path.open(newline="") as fh:
        rows = list(csv.reader(fh))
    if not rows or rows[0][:1] != ["t"] or rows[0][-1] != "status" or "solve_us" not in rows[0]:
        raise ConfigurationError(f"{path}: not a wbc record (header must start with 't' and end with 'status', "
                                 "with a 'solve_us' column)")
    header = rows[0][:-1]
    data = np.array([[float(x) for x in r[:-1]] for r in rows[1:]], dtype=float).reshape(-1, len(header))

    def columns(prefix: str) -> tuple[list[str], Array]:
        idx = [i for i, h in enumerate(header) if h.startswith(prefix)]
        return [header[i][len(prefix):] for i in idx], data[:, idx]

    def numbered(prefix: str) -> Array:  # the older q0, q1, ... columns
        return data[:, [i for i, h in enumerate(header) if h.startswith(prefix) and h[len(prefix):].isdigit()]]

    if "q:" in "".join(h[:2] for h in header):
        q_names, q = columns("q:")
        qd_names, qd = columns("qd:")
        joints, u = columns("u:")
        names: Names | None = Names(tuple(q_names), tuple(qd_names), tuple(joints))
    else:
        q, qd, u, names = numbered("q"), numbered("qd"), numbered("u"), None
    errors = {h[len(ERROR_PREFIX):]: data[:, i] for i, h in enumerate(header) if h.startswith(ERROR_PREFIX)}
    traces: dict[str, tuple[Array, Array]] = {}
    for kind in ("value", "target"):
        for label, values in _grouped(header, data, f"{kind}:").items():
            current = traces.get(label, (values, values))
            traces[label] = (values, current[1]) if kind == "value" else (current[0], values)
    t = data[:, 0]
    build = data[:, header.index("build_us")] if "build_us" in header else np.full(t.shape, math.nan)
    return Record(t=t, q=q, qd=qd, u=u, errors=errors, solve_us=data[:, header.index("solve_us")],
                  status=np.array([r[-1] for r in rows[1:]], dtype="<U16"), build_us=build, traces=traces,
                  forces=_grouped(header, data, "force:"), names=names, wrenches=_grouped(header, data, "wrench:"))


def _grouped(header: list[str], data: Array, prefix: str) -> dict[str, Array]:
    """Columns ``<prefix><name>:<i>`` gathered into one ``(n, k)`` array per name."""
    groups: dict[str, list[int]] = {}
    for i, h in enumerate(header):
        if h.startswith(prefix):
            groups.setdefault(h[len(prefix):].rsplit(":", 1)[0], []).append(i)
    return {name: data[:, idx] for name, idx in groups.items()}
