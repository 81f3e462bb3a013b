"""The wbc side of the panda work (``bench_vs_tsid.py``; TSID's side: ``tsid_panda.py``).

The hand position tracks a figure eight in the ``yz`` plane, 0.2 m wide (``y = 0.1 sin(w t)``) and 0.1 m
high (``z = 0.05 sin(2 w t)``), period 4 s, from the hand at ``q_rest``, with kp 400 / kd 40; the
joint-space command is the rest posture (kp 10 / kd 6, compensated), metric ``M^-1``. TSID's posture is a
1e-3-weighted task on the same level instead. Torque and joint limits are on (TSID's anchor has none).
The loop closes on pinocchio's ABA (semi-implicit, as the anchor, 1 kHz).

``--levels 3`` stacks three strict levels (lexicographic): the hand position, the hand orientation held,
the shoulder yaw ``panda_joint1`` at its rest angle; the joint space as above.

``--tasks 3`` with one level puts those three tasks in one level (weight 1 each: seven rows on seven joints),
to tell what the levels cost from what the tasks cost.

Usage: ``python benchmarks/vs_tsid/wbc_panda.py [TICKS] [--levels 1|3] [--tasks 1|3]``; prints one line.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Any

import pinocchio as pin

import wbc

sys.path.insert(0, str(Path(__file__).parent))
from loop import Array, report, timed_loop

HAND = {"name": "hand", "type": "frame_position", "frame": "panda_hand", "kp": 400, "kd": 40,
        "target": {"type": "figure_eight", "center": "initial", "width": 0.1, "height": 0.2, "plane": "zy",
                   "period": 4.0}}


def stack(levels: int, tasks: int | None = None) -> dict[str, Any]:
    """The work with ``levels`` strict levels (1 or 3) of ``tasks`` tasks (default: one a level; the three tasks of
    the 3-level stack in one level with ``levels=1, tasks=3``, to tell the cost of the levels from the tasks')."""
    spec: dict[str, Any] = {"robot": "panda", "metric": "M^-1", "solver": "daqp", "rate": 1000,
                            "joint_space": {"type": "rest_posture", "kp": 10, "kd": 6, "compensate": True},
                            "limits": {"torque": True, "joints": True}}
    tasks = levels if tasks is None else tasks
    if tasks == 1:
        return {**spec, "cascade": "gauss", "stack": [[HAND]]}
    orientation = {"name": "point_down", "type": "frame_orientation", "frame": "panda_hand", "kp": 100, "kd": 20,
                   "target": "initial"}
    swivel = {"name": "swivel", "type": "posture", "joints": ["panda_joint1"], "kp": 20, "kd": 9, "target": "rest"}
    if levels == 1:
        return {**spec, "cascade": "gauss", "stack": [[HAND, orientation, swivel]]}
    return {**spec, "cascade": "lexicographic", "stack": [[HAND], [orientation], [swivel]]}


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("ticks", nargs="?", type=int, default=8000)
    parser.add_argument("--levels", type=int, choices=(1, 3), default=1)
    parser.add_argument("--tasks", type=int, choices=(1, 3), default=None,
                        help="the tasks (default: one a level; 3 with --levels 1: the 3-level stack's in one level)")
    args = parser.parse_args(argv)
    if args.levels == 3 and args.tasks == 1:
        parser.error("three levels need their three tasks")
    ctrl = wbc.load_stack(stack(args.levels, args.tasks))
    model, data, dt = ctrl.robot.model, ctrl.robot.model.createData(), 1.0 / ctrl.rate

    def step(q: Array, qd: Array, u: Array, result: wbc.TickResult) -> tuple[Array, Array]:
        qdd = pin.aba(model, data, q, qd, u)
        qd_next = qd + dt * qdd
        return pin.integrate(model, q, dt * 0.5 * (qd + qd_next)), qd_next

    times, errors, statuses = timed_loop(ctrl, args.ticks, step, "hand")
    tasks = args.levels if args.tasks is None else args.tasks
    print(report(f"wbc panda {args.levels}-level, {tasks} task{'s' if tasks > 1 else ''}", times, errors, statuses))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
