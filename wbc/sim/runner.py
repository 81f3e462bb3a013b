"""Closing the loop: controller -> plant -> controller, recorded tick by tick.

:func:`run_closed_loop` runs ``n = round(duration / dt)`` ticks. At tick ``k``
(time ``t_k``, the plant's clock) it reads the plant state ``(q_k, qd_k)``,
solves ``u_k`` by ``controller.build`` then ``controller.solve_problem`` (timed with
``perf_counter``), records ``t_k, q_k, qd_k, u_k``, the norm of the error
``task.error(terms, t_k)`` of every enabled stack entry (NaN for a disabled
one), the solve time and the tick status, then steps the plant with ``u_k``.

A :class:`Record` holds the arrays; :meth:`Record.save` writes CSV (one row
per tick) or NPZ by suffix and :meth:`Record.load` reads either back.
"""

from __future__ import annotations

import csv
import math
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import numpy.typing as npt

from wbc.controller import Controller
from wbc.errors import ConfigurationError, InvalidState, WbcError
from wbc.sim.plant import Array, Plant

ProgressCallback = Callable[[int, int], object]

ERROR_PREFIX = "err:"
SAVE_FORMATS = (".csv", ".npz")
DIVERGED = 1e150
"""a state entry this large (or NaN, inf) means the plant diverged (its square would overflow)"""


class PlantDiverged(WbcError, RuntimeError):
    """The closed loop blew up: the plant's state became non-finite (or the controller rejected it).

    ``record`` holds every tick recorded before the divergence; ``tick`` is the
    index of the tick at which the loop stopped.
    """

    def __init__(self, message: str, record: Record, tick: int) -> None:
        super().__init__(message)
        self.record = record
        self.tick = tick


@dataclass
class Record:
    """A closed-loop run, one row per tick.

    Shapes, with ``n`` ticks: ``t (n,)`` [s], ``q (n, nq)``, ``qd (n, nv)``,
    ``u (n, nu)`` [N m], ``errors[name] (n,)`` the error norm of the stack
    entry ``name`` [task units: m, rad], ``solve_us (n,)`` the time of
    ``controller.solve`` [µs], ``status (n,)`` the :class:`~wbc.TickStatus` values as strings.
    """

    t: Array
    q: Array
    qd: Array
    u: Array
    errors: dict[str, Array] = field(default_factory=dict)
    solve_us: Array = field(default_factory=lambda: np.zeros(0))
    status: npt.NDArray[np.str_] = field(default_factory=lambda: np.zeros(0, dtype="<U16"))

    def __len__(self) -> int:
        return int(self.t.shape[0])

    @classmethod
    def empty(cls, n: int, nq: int, nv: int, nu: int, names: list[str]) -> Record:
        """A record of ``n`` preallocated rows (NaN), for a run to fill."""
        nan = math.nan
        return cls(
            t=np.full(n, nan), q=np.full((n, nq), nan), qd=np.full((n, nv), nan), u=np.full((n, nu), nan),
            errors={name: np.full(n, nan) for name in names}, solve_us=np.full(n, nan),
            status=np.full(n, "", dtype="<U16"),
        )

    def head(self, k: int) -> Record:
        """The first ``k`` rows (copies)."""
        return Record(
            t=self.t[:k].copy(), q=self.q[:k].copy(), qd=self.qd[:k].copy(), u=self.u[:k].copy(),
            errors={name: err[:k].copy() for name, err in self.errors.items()},
            solve_us=self.solve_us[:k].copy(), status=self.status[:k].copy(),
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
        """Root mean square of the error norm of ``name`` over the ticks where it was enabled."""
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

    def summary(self) -> str:
        """A few human-readable lines: duration, per-task RMS / max error, solve time, statuses."""
        n = len(self)
        if n == 0:
            return "empty record (0 ticks)"
        dt = float(self.t[1] - self.t[0]) if n > 1 else math.nan
        lines = [f"{n} ticks, t = {self.t[0]:.4g} .. {self.t[-1]:.4g} s (dt = {dt:.3g} s)"]
        for name in self.errors:
            lines.append(f"  {name}: RMS error {self.rms_error(name):.4g}, max {self.max_error(name):.4g}")
        solve = self.solve_us[np.isfinite(self.solve_us)]
        if solve.size:
            lines.append(f"  solve time: median {np.median(solve):.1f} us, p99 {np.percentile(solve, 99):.1f} us")
        lines.append("  status: " + ", ".join(f"{k} {v}" for k, v in self.status_counts().items()))
        return "\n".join(lines)

    # -- files -----------------------------------------------------------
    def columns(self) -> list[str]:
        """The CSV header: ``t, q0.., qd0.., u0.., err:<name>.., solve_us, status``."""
        return [
            "t", *(f"q{i}" for i in range(self.q.shape[1])), *(f"qd{i}" for i in range(self.qd.shape[1])),
            *(f"u{i}" for i in range(self.u.shape[1])), *(ERROR_PREFIX + name for name in self.errors),
            "solve_us", "status",
        ]

    def save(self, path: str | Path) -> Path:
        """Write the record to ``path``: ``.csv`` (one row per tick, header :meth:`columns`) or ``.npz``."""
        path = Path(path)
        suffix = path.suffix.lower()
        if suffix not in SAVE_FORMATS:
            raise ConfigurationError(f"cannot save a record as {path.name!r}; use a file ending in "
                                     f"{' or '.join(SAVE_FORMATS)}")
        path.parent.mkdir(parents=True, exist_ok=True)
        if suffix == ".npz":
            names = list(self.errors)
            err = np.column_stack([self.errors[k] for k in names]) if names else np.zeros((len(self), 0))
            np.savez(path, t=self.t, q=self.q, qd=self.qd, u=self.u, error_names=np.array(names, dtype=str),
                     errors=err, solve_us=self.solve_us, status=self.status.astype(str))
            return path
        numbers = np.column_stack([
            self.t, self.q, self.qd, self.u, *(self.errors[k] for k in self.errors), self.solve_us,
        ]) if len(self) else np.zeros((0, len(self.columns()) - 1))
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
            with np.load(path, allow_pickle=False) as f:
                names = [str(n) for n in f["error_names"]]
                return cls(t=f["t"], q=f["q"], qd=f["qd"], u=f["u"],
                           errors={n: f["errors"][:, i].copy() for i, n in enumerate(names)},
                           solve_us=f["solve_us"], status=f["status"].astype("<U16"))
        if suffix != ".csv":
            raise ConfigurationError(f"cannot load a record from {path.name!r}; use a .csv or .npz file")
        with path.open(newline="") as fh:
            rows = list(csv.reader(fh))
        if not rows or rows[0][:1] != ["t"] or rows[0][-2:] != ["solve_us", "status"]:
            raise ConfigurationError(f"{path}: not a wbc record (header must start with 't' and end with "
                                     "'solve_us', 'status')")
        header = rows[0]
        data = np.array([[float(x) for x in r[:-1]] for r in rows[1:]], dtype=float).reshape(-1, len(header) - 1)

        def block(prefix: str) -> Array:
            idx = [i for i, h in enumerate(header[:-1]) if h.startswith(prefix) and h[len(prefix):].isdigit()]
            return data[:, idx]

        errors = {h[len(ERROR_PREFIX):]: data[:, i] for i, h in enumerate(header[:-1]) if h.startswith(ERROR_PREFIX)}
        return cls(t=data[:, 0], q=block("q"), qd=block("qd"), u=block("u"), errors=errors,
                   solve_us=data[:, header.index("solve_us")], status=np.array([r[-1] for r in rows[1:]], dtype="<U16"))


class _Progress:
    """Reports progress every ~10 % (``True``: a line on stderr) or ~1 % (a callable ``(k, n)``)."""

    def __init__(self, progress: bool | ProgressCallback | None, n: int) -> None:
        self.n = n
        self.callback: ProgressCallback | None = None
        self.every = n + 1
        self.start = time.perf_counter()
        if callable(progress):
            self.callback, self.every = progress, max(1, n // 100)
        elif progress:
            self.every = max(1, math.ceil(n / 10))
        elif progress is not None and progress is not False:
            raise ConfigurationError(f"progress must be True, False, None or a callable (k, n), got {progress!r}")

    def __call__(self, k: int, t: float) -> None:
        """Called after tick ``k`` (1-based count of finished ticks) at plant time ``t``."""
        if k % self.every and k != self.n:
            return
        if self.callback is not None:
            self.callback(k, self.n)
        elif self.every <= self.n:
            elapsed = time.perf_counter() - self.start
            print(f"wbc.sim: {100 * k // self.n:3d}% ({k}/{self.n} ticks, t = {t:.3f} s, {elapsed:.1f} s elapsed)",
                  file=sys.stderr, flush=True)


def run_closed_loop(
    controller: Controller,
    plant: Plant,
    duration: float,
    q0: npt.ArrayLike | None = None,
    qd0: npt.ArrayLike | None = None,
    progress: bool | ProgressCallback | None = None,
    log_path: str | Path | None = None,
) -> Record:
    """Run ``controller`` on ``plant`` for ``duration`` seconds and return the :class:`Record`.

    Parameters
    ----------
    controller, plant:
        The controller and the plant; their robots must have the same sizes.
        The plant is reset to ``(q0, qd0)`` at ``t = 0``.
    duration:
        Simulated time [s], > 0; the run has ``max(1, round(duration / plant.dt))`` ticks.
    q0, qd0:
        Initial state; default ``controller.robot.q_rest`` and zero velocity.
    progress:
        ``True`` prints a line to stderr every ~10 % of the run; a callable
        ``progress(k, n)`` is called every ~1 % with ``k`` ticks done out of ``n``.
    log_path:
        If given, the record is saved there (``.csv`` or ``.npz``) at the end,
        also when the run diverges.

    Raises
    ------
    PlantDiverged
        When the plant's state becomes non-finite (or beyond ``1e150``) after a step, or the
        controller rejects the state (:class:`~wbc.errors.InvalidState`). The
        error's ``record`` holds the ticks done so far (saved to ``log_path``).
    ConfigurationError
        For a non-positive duration or mismatched robot sizes.
    """
    robot = controller.robot
    try:
        seconds = float(duration)
    except (TypeError, ValueError):
        seconds = math.nan
    if not (math.isfinite(seconds) and seconds > 0):
        raise ConfigurationError(f"duration must be a finite number of seconds > 0, got {duration!r}")
    probot = plant.robot
    if (probot.nq, probot.nv, probot.nu) != (robot.nq, robot.nv, robot.nu):
        raise ConfigurationError(
            f"the plant's robot {probot.name!r} (nq={probot.nq}, nv={probot.nv}, nu={probot.nu}) does not match "
            f"the controller's robot {robot.name!r} (nq={robot.nq}, nv={robot.nv}, nu={robot.nu})"
        )
    if log_path is not None and Path(log_path).suffix.lower() not in SAVE_FORMATS:
        raise ConfigurationError(f"log_path must end in {' or '.join(SAVE_FORMATS)}, got {str(log_path)!r}")
    q = robot.check_q(robot.q_rest if q0 is None else q0, "q0").copy()
    qd = robot.check_v(np.zeros(robot.nv) if qd0 is None else qd0, "qd0").copy()
    n = max(1, round(seconds / plant.dt))
    entries = controller.entries
    record = Record.empty(n, robot.nq, robot.nv, robot.nu, [e.name for e in entries])
    err_cols = [record.errors[e.name] for e in entries]
    report = _Progress(progress, n)
    plant.reset(q, qd)
    perf = time.perf_counter

    def stop(k: int, t: float, reason: str) -> PlantDiverged:
        partial = record.head(k)
        if log_path is not None:
            partial.save(log_path)
        return PlantDiverged(f"the closed loop diverged at tick {k} (t = {t:.6g} s): {reason}; "
                             f"{k} of {n} ticks recorded" + (f", saved to {log_path}" if log_path else ""), partial, k)

    for k in range(n):
        t = plant.t
        start = perf()
        try:
            problem = controller.build(q, qd, t)
            result = controller.solve_problem(problem)
        except InvalidState as exc:
            raise stop(k, t, f"the controller rejected the state: {exc}") from exc
        solve_us = (perf() - start) * 1e6
        if entries:  # the tick's own terms, still valid: nothing has run pinocchio since the build
            terms = problem.terms
            for entry, col in zip(entries, err_cols, strict=True):
                if entry.enabled:
                    e = entry.task.error(terms, t)
                    col[k] = math.sqrt(float(e @ e))
        record.t[k] = t
        record.q[k] = q
        record.qd[k] = qd
        record.u[k] = result.u
        record.solve_us[k] = solve_us
        record.status[k] = result.status.value
        q, qd = plant.step(result.u)
        if not (np.max(np.abs(q)) < DIVERGED and np.max(np.abs(qd)) < DIVERGED):  # False for NaN too
            raise stop(k + 1, plant.t, f"the plant state is not finite (or beyond {DIVERGED:g}) after the step")
        report(k + 1, plant.t)
    if log_path is not None:
        record.save(log_path)
    return record
