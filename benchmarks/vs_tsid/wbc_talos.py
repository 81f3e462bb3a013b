"""The wbc side of the Talos work (``bench_vs_tsid.py``; TSID's side: ``tsid_talos.py``).

Both soles in 6D contact (friction 0.3, a 0.15 x 0.13 m sole as the anchor's), one level: the CoM on a
5 cm lateral sinusoid at 0.5 Hz (weight 1, kp 20, kd 2 sqrt(20)) and the posture (weight 1e-3, kp 10,
kd 2 sqrt(10)); the actuation (torque) bounds, as TSID's anchor (which bounds nothing else); metric ``torque``
and gravity compensation in the joint space. ``--joint-limits`` adds wbc's joint limits (the bounds on ``qdd``
that keep each joint within its position and velocity limits, :mod:`wbc.joint_limits`): more work than TSID's,
run beside it for what they cost. The level cannot be met exactly (the posture and the CoM compete), as in TSID: every
tick is a least-squares tick. The loop integrates the tick's own ``qdd``, as the anchor does (no contact
physics: the soles stay where the contacts hold them).

Usage: ``python benchmarks/vs_tsid/wbc_talos.py [TICKS] [--cascade gauss|lexicographic] [--joint-limits]``; prints
one line.
"""

from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path
from typing import Any

import pinocchio as pin

import wbc

sys.path.insert(0, str(Path(__file__).parent))
from loop import Array, report, timed_loop


def stack(cascade: str, joint_limits: bool = False) -> dict[str, Any]:
    """The work's stack under ``cascade``; with wbc's joint limits where ``joint_limits`` (TSID's has none)."""
    sole = {"type": "contact_6d", "lx": 0.075, "ly": 0.065, "mu": 0.3, "f_min": 1.0}
    com = {"name": "com", "type": "com", "kp": 20, "kd": 2 * math.sqrt(20), "weight": 1.0,
           "target": {"type": "sinusoid", "center": "initial", "amplitude": [0.0, 0.05, 0.0], "frequency": 0.5}}
    posture = {"name": "posture", "type": "posture", "kp": 10, "kd": 2 * math.sqrt(10), "weight": 1e-3,
               "target": "rest"}
    return {"robot": "talos", "metric": "torque", "solver": "daqp", "cascade": cascade, "rate": 1000,
            "joint_space": {"type": "gravity_compensation"}, "limits": {"torque": True, "joints": joint_limits},
            "contacts": [{"name": "left_foot", "frame": "left_sole_link", **sole},
                         {"name": "right_foot", "frame": "right_sole_link", **sole}],
            "stack": [[com, posture]]}


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("ticks", nargs="?", type=int, default=3000)
    parser.add_argument("--cascade", choices=("gauss", "lexicographic"), default="gauss")
    parser.add_argument("--joint-limits", action="store_true", help="wbc's joint limits too (TSID's work has none)")
    args = parser.parse_args(argv)
    ctrl = wbc.load_stack(stack(args.cascade, args.joint_limits))
    model, dt = ctrl.robot.model, 1.0 / ctrl.rate

    def step(q: Array, qd: Array, u: Array, result: wbc.TickResult) -> tuple[Array, Array]:
        qd_next = qd + dt * result.qdd
        return pin.integrate(model, q, dt * 0.5 * (qd + qd_next)), qd_next

    times, errors, statuses = timed_loop(ctrl, args.ticks, step, "com", settle=0)
    label = f"wbc talos {args.cascade}" + (", joint limits" if args.joint_limits else "")
    print(report(label, times, errors, statuses))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
