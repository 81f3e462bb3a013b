"""Example 1 of the paper (Fig. 1): a redundant robot that tracks its task but drifts in joint space.

Two prismatic links slide along the same horizontal axis; the end effector is
at ``x = q1 + q2``. The mass matrix is constant,

    M = diag(m1, 0) + m2 * ones((2, 2)) = [[m1 + m2, m2], [m2, m2]],

and ``F = 0`` (no gravity along the motion, no Coriolis terms). The task
``x -> x_d(t)`` is ``A = [1, 1]``, ``b = xdd_d + kd (xd_d - xd) + kp (x_d - x)``
(eq. 9). Nothing in the task acts on ``q1 - q2``: started with the opposite
velocities ``qd = (0.1, -0.1)`` the two joints run away from each other while
``x`` tracks perfectly. Adding the joint-space command ``u1`` (Prop. 3, a
rest-posture PD towards ``q = 0``) in the task's null space keeps them bounded
and does not disturb the task.

Run:  python examples/example1_prismatic.py [--out out/example1.png] [--duration 8]
"""

from __future__ import annotations

import argparse
import math
from collections.abc import Sequence
from pathlib import Path

import numpy as np
import numpy.typing as npt
import pinocchio as pin

import wbc
from wbc.robot import Terms
from wbc.sim import PinocchioPlant, Record, run_closed_loop
from wbc.tasks import RestPosture, Task, TaskRows
from wbc.trajectories import Sinusoid

Array = npt.NDArray[np.float64]

M1, M2 = 2.0, 1.0  # link masses [kg]
TARGET = Sinusoid(center=[0.0], amplitude=[0.2], frequency=0.25, phase=[math.pi / 2])  # x_d [m], starts at rest
Q0 = np.array([0.1, 0.1])  # q1 + q2 = x_d(0) = 0.2: the task starts satisfied (the paper's initial condition)
QD0 = np.array([0.1, -0.1])  # xd = 0 = xd_d(0), but q1 - q2 moves [m/s]
DURATION = 8.0  # [s], two periods of x_d


def prismatic_robot(m1: float = M1, m2: float = M2) -> wbc.Robot:
    """Two prismatic joints along world x, link masses ``m1`` and ``m2``, frame ``tip`` at link 2's origin."""
    model = pin.Model()
    model.gravity = pin.Motion.Zero()  # horizontal links: gravity does not act along the motion
    small = 1e-3 * np.eye(3)  # rotational inertia, irrelevant for translations
    j1 = model.addJoint(0, pin.JointModelPX(), pin.SE3.Identity(), "q1")
    model.appendBodyToJoint(j1, pin.Inertia(m1, np.zeros(3), small), pin.SE3.Identity())
    j2 = model.addJoint(j1, pin.JointModelPX(), pin.SE3.Identity(), "q2")
    model.appendBodyToJoint(j2, pin.Inertia(m2, np.zeros(3), small), pin.SE3.Identity())
    model.addFrame(pin.Frame("tip", j2, j2, pin.SE3.Identity(), pin.FrameType.OP_FRAME))
    return wbc.Robot.from_pinocchio(model, name="prismatic2", q_rest=np.zeros(2))


class SumOfJoints(Task):
    """The task ``x = q1 + q2 -> x_d(t)``: ``A = [[1, 1]]``, ``b = xdd_d + kd (xd_d - xd) + kp (x_d - x)``."""

    type_name = "sum_of_joints"

    def __init__(self, target: Sinusoid, kp: float, kd: float) -> None:
        super().__init__(kp, kd, 1)
        self.target = target
        self._A = np.ones((1, 2))

    def error(self, terms: Terms, t: float) -> Array:
        """``x_d(t) - (q1 + q2)`` [m]."""
        self._bound(terms)
        return self.target.sample(t).position - self._A @ terms.q

    def compute(self, terms: Terms, t: float) -> TaskRows:
        self._bound(terms)
        ref = self.target.sample(t)
        b = self.attractor(ref.acceleration, ref.velocity, self._A @ terms.qd, self.error(terms, t), np.zeros(1))
        return TaskRows(self._A, b)


def simulate(with_u1: bool, duration: float = DURATION, metric: str = "M^-1") -> Record:
    """Closed loop on pinocchio's ABA at 1 kHz, with or without the joint-space command ``u1``."""
    robot = prismatic_robot()
    ctrl = wbc.Controller(robot, metric=metric)
    ctrl.add_task(SumOfJoints(TARGET, kp=100.0, kd=20.0), name="x")
    if with_u1:
        ctrl.set_joint_space(RestPosture(np.zeros(2), kp=4.0, kd=4.0), compensate=True)
    return run_closed_loop(ctrl, PinocchioPlant(robot, dt=1e-3), duration, q0=Q0, qd0=QD0)


def plot(records: dict[str, Record], out: Path) -> Path:
    """x, q1, q2 against t, one panel per case, as a PNG at ``out``."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, len(records), figsize=(5 * len(records), 4.0), sharey=True)
    for ax, (title, rec) in zip(np.atleast_1d(axes), records.items(), strict=True):
        ax.plot(rec.t, np.array([TARGET.sample(t).position[0] for t in rec.t]), "k:", label="x_d")
        ax.plot(rec.t, rec.q.sum(axis=1), label="x = q1 + q2")
        ax.plot(rec.t, rec.q[:, 0], label="q1")
        ax.plot(rec.t, rec.q[:, 1], label="q2")
        ax.set_title(title)
        ax.set_xlabel("t [s]")
        ax.grid(True, alpha=0.3)
    first = np.atleast_1d(axes)[0]
    first.set_ylabel("position [m]")
    fig.legend(*first.get_legend_handles_labels(), loc="lower center", ncol=4, frameon=False)
    fig.suptitle("Example 1: prismatic 2-link, task x = q1 + q2")
    fig.tight_layout(rect=(0.0, 0.07, 1.0, 1.0))
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=100)
    plt.close(fig)
    return out


def main(argv: Sequence[str] | None = None) -> dict[str, Record]:
    """Simulate both cases, write the plot, print the final ``|q1 - q2|``; returns the records."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0] if __doc__ else None)
    parser.add_argument("--out", type=Path, default=Path("out/example1.png"), help="PNG file to write")
    parser.add_argument("--duration", type=float, default=DURATION, help="simulated time [s]")
    args = parser.parse_args(argv)
    records = {
        "without u1 (no joint-space stabilisation)": simulate(False, args.duration),
        "with u1 = rest-posture PD (Prop. 3)": simulate(True, args.duration),
    }
    for title, rec in records.items():
        gap = abs(rec.q[-1, 0] - rec.q[-1, 1])
        print(f"{title}: final |q1 - q2| = {gap:.4f} m, RMS task error {rec.rms_error('x') * 1e3:.4f} mm")
    print(f"plot written to {plot(records, args.out)}")
    return records


if __name__ == "__main__":
    main()
