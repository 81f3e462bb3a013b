"""The closed loop the wbc sides of ``bench_vs_tsid.py`` share, timed as the TSID anchors time theirs."""

from __future__ import annotations

import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt

import wbc

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))
from common import stats

Array = npt.NDArray[np.float64]


def timed_tick(ctrl: Any, q: Array, qd: Array, t: float) -> tuple[Any, Any, float]:
    """One tick timed as the TSID anchors time theirs: the task references at ``t`` and the solve
    (:meth:`wbc.Controller.build` and :meth:`~wbc.Controller.solve_problem`). Returns the problem, the result
    and the time [s]. ``ctrl`` may be another commit's controller (``bench_ab.py``)."""
    start = time.perf_counter()
    problem = ctrl.build(q, qd, t)
    result = ctrl.solve_problem(problem, start)
    return problem, result, time.perf_counter() - start


def timed_loop(ctrl: wbc.Controller, ticks: int, step: Callable[[Array, Array, Array, wbc.TickResult],
                                                               tuple[Array, Array]],
               error_of: str, settle: int = 1000) -> tuple[Array, Array, dict[str, int]]:
    """Run ``ticks`` control ticks of ``dt = 1 / ctrl.rate`` from the robot's standing start at rest.

    Each tick is timed by :func:`timed_tick`; ``step(q, qd, u, result)`` then integrates and returns the next
    state (not timed). Returns the tick times [µs], the error norm of task ``error_of`` [m] after ``settle``
    ticks, and the count of every tick status.
    """
    robot = ctrl.robot
    q = robot.standing_start() if robot.floating_base else robot.q_rest.copy()
    qd = np.zeros(robot.nv)
    dt = 1.0 / ctrl.rate
    times = np.empty(ticks)
    errors: list[float] = []
    statuses: dict[str, int] = {}
    for k in range(ticks):
        t = k * dt
        problem, result, times[k] = timed_tick(ctrl, q, qd, t)
        statuses[result.status.value] = statuses.get(result.status.value, 0) + 1
        if k >= settle:
            errors.append(ctrl.task_errors(problem, result, t)[error_of])
        q, qd = step(q, qd, result.u, result)
    return times * 1e6, np.asarray(errors), statuses


def report(label: str, times_us: Array, errors: Array, statuses: dict[str, int], warmup: int = 100) -> str:
    """The anchors' line: median and p99 of the ticks after ``warmup`` [µs], the RMS error [m], statuses."""
    kept = stats(times_us[warmup:])
    rms = float(np.sqrt(np.mean(np.square(errors)))) if errors.size else float("nan")
    counts = ", ".join(f"{k} {v}" for k, v in sorted(statuses.items()))
    return (f"{label} tick: median {kept['median_us']:.1f} us p99 {kept['p99_us']:.1f} us "
            f"max {kept['max_us']:.1f} us; RMS {rms:.2e} m; {counts}")
