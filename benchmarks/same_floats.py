"""Whether this checkout's ticks are another commit's, bit for bit, in one process.

Usage::

    python benchmarks/same_floats.py REV [--work talos example2 ... | --all] [--ticks 1500] [--json out.json]
    WBC_NUMBA=0 python benchmarks/same_floats.py REV --all    # the numpy paths of both

A change meant to make the tick faster, not other, should leave every float where it was: this is the check.
Commit ``REV``'s package is imported beside this checkout's as ``bench_ab.py`` imports it (``wbc_ab``), and the
two controllers of each work are fed the same state at every tick: this checkout's closed loop (its own ``qdd``
integrated, semi-implicit, 1 ms), so that one differing tick does not carry its difference into the next states.
Every tick's torques ``u``, ``qdd``, residuals and status are compared as bytes (NaN included: a fallback's
``qdd``); the table gives, for each work, the ticks that differ, the first of them, the largest difference of
``u`` relative to ``1 + |u|`` and the ticks whose status differs. Exit status 1 where any tick differs.

Works: the seven of ``bench_ab.py`` (``panda``, ``panda3``, ``talos``, ``talos-lex``, ``example2``,
``example2-gauss``, ``talos-stand``) and ``talos-stand-gauss`` (``tasks/talos_stand.yaml`` under gauss),
and with ``--all`` every shipped stack of ``tasks/`` besides. ``WBC_NUMBA=0`` compares the numpy paths (both
packages read it). A check, not a test: the tests hold the behaviour to its tolerances; this holds a refactoring
to none.
"""

from __future__ import annotations

import argparse
import sys
import tempfile
from pathlib import Path
from typing import Any

import numpy as np
import pinocchio as pin
from rich.progress import track

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))
from bench_ab import WORKS, _shipped, snapshot  # noqa: E402
from common import describe_environment, environment, print_table, write_json  # noqa: E402

import wbc  # noqa: E402
from wbc.config import shipped_stacks  # noqa: E402

CHECKS = {**WORKS, "talos-stand-gauss": lambda: _shipped("talos_stand", cascade="gauss")}


def _works(names: list[str] | None, every: bool) -> dict[str, Any]:
    works = dict(CHECKS) if names is None else {name: CHECKS[name] for name in names}
    if every:
        for stack in shipped_stacks():
            works.setdefault(stack, lambda stack=stack: _shipped(stack))
    return works


def _record(result: Any) -> tuple[bytes, bytes, bytes, str]:
    """A tick's floats and status as bytes."""
    return (np.asarray(result.u, dtype=float).tobytes(), np.asarray(result.qdd, dtype=float).tobytes(),
            np.asarray(result.residuals, dtype=float).tobytes(), result.status.value)


def check(other: Any, spec: dict[str, Any], ticks: int, label: str) -> dict[str, Any]:
    """``ticks`` ticks of ``spec`` on both packages from this checkout's closed loop: the ticks that differ, the
    first one and the largest ``|u - u_other| / (1 + |u|)``."""
    mine, theirs = wbc.load_stack(spec), other.load_stack(spec)
    robot = mine.robot
    model = robot.model
    q = robot.standing_start() if robot.floating_base else robot.q_rest.copy()
    qd = np.zeros(robot.nv)
    dt = 1.0 / mine.rate
    differing, first, largest, statuses, other_status = 0, -1, 0.0, {}, 0
    for k in track(range(ticks), description=f"{label:18s}", transient=True):
        t = k * dt
        a = mine.solve_problem(mine.build(q, qd, t))
        b = theirs.solve_problem(theirs.build(q, qd, t))
        statuses[a.status.value] = statuses.get(a.status.value, 0) + 1
        if _record(a) != _record(b):
            differing += 1
            other_status += a.status.value != b.status.value
            first = k if first < 0 else first
            if np.shape(a.u) == np.shape(b.u):
                u = np.asarray(a.u, dtype=float)
                largest = max(largest, float(np.max(np.abs(u - b.u) / (1.0 + np.abs(u)), initial=0.0)))
            else:
                largest = float("inf")
        qdd = np.asarray(a.qdd, dtype=float)
        if not np.all(np.isfinite(qdd)):  # (a fallback's qdd is not known: the state is held, at rest)
            qdd = -qd / dt
        qd_next = qd + dt * qdd
        q, qd = pin.integrate(model, q, dt * 0.5 * (qd + qd_next)), qd_next
    return {"ticks": ticks, "differing": differing, "first": first, "largest_u": largest, "statuses": statuses,
            "other_status": other_status}


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("rev", help="the commit to compare with (any git revision: HEAD~1, a sha, a tag)")
    parser.add_argument("--work", nargs="+", choices=sorted(CHECKS), help="default: every work of CHECKS")
    parser.add_argument("--all", action="store_true", help="every shipped stack of tasks/ too")
    parser.add_argument("--ticks", type=int, default=1500)
    parser.add_argument("--json", help="write every figure to this file")
    args = parser.parse_args(argv)
    env = environment()
    print(describe_environment(env))
    rows, figures = [], {}
    with tempfile.TemporaryDirectory(prefix="wbc-same-") as folder:
        other = snapshot(args.rev, Path(folder))
        for name, make in _works(args.work, args.all).items():
            found = check(other, make(), args.ticks, name)
            figures[name] = found
            statuses = ", ".join(f"{k} {v}" for k, v in sorted(found["statuses"].items()))
            rows.append([name, found["ticks"], found["differing"], "-" if found["first"] < 0 else found["first"],
                         f"{found['largest_u']:.1e}", found["other_status"], statuses])
    print_table(f"this checkout against {args.rev}, the same states, bytes compared", ["work", "ticks", "differing",
                "first", "largest |du| / (1 + |u|)", "other status", "statuses (this checkout)"], rows)
    write_json(args.json, env, rev=args.rev, works=figures)
    same = all(found["differing"] == 0 for found in figures.values())
    print("the same floats on every tick" if same else "SOME TICKS DIFFER")
    return 0 if same else 1


if __name__ == "__main__":
    raise SystemExit(main())
