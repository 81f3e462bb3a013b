"""Compliance: impedance control on MuJoCo under pushes (tasks/panda_impedance_M-*.yaml, eqs. 33-38).

The panda holds its hand's pose as a mass-spring-damper, ``M_d (xdd - xdd_d) + D_d (xd - xd_d) +
P_d (x - x_d) = f``, with the wrench ``f`` measured at the hand (MuJoCo's pushes, read back by the plant) in
the task and in the model (eq. 32). The stacks push 20 N for 1 s along x, then y, then z (stiffness 300, 400,
500 N/m). For both laws, eq. (36) (``N = M^-2``) and eq. (38) (``N = M^-1``), it prints per pushed axis the
measured stiffness (the mean push over the mean displacement in the last 0.4 s of the push) against
``P_d``, the hand's offset 1 s after the release, and what the metric changes: how far the push moves the
arm's redundancy, the joint motion that does not move the hand, ``|(I - J^+ J)(q - q_rest)|`` at the hand's
Jacobian at ``q_rest``. Under ``M^-1`` the push is handed to the task entirely (the null space is dynamically
consistent); under ``M^-2`` part of it moves the null space. Writes compliance.png to --out.

    python examples/compliance.py [--out out]
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

import wbc
from wbc.oracle import pinv
from wbc.sim import Record, run_closed_loop
from wbc.sim.setup import Push, Simulation

STACKS = {"eq. (36), N = M^-2": "panda_impedance_M-2", "eq. (38), N = M^-1": "panda_impedance_M-1"}
HOLD = 0.4
"""[s] the last part of each push, where the displacement is read (the hand has settled)"""


def run(stack: str) -> tuple[wbc.Controller, Record, tuple[Push, ...]]:
    ctrl = wbc.load_stack(stack)
    simulation = ctrl.simulation
    if not isinstance(simulation, Simulation):
        raise SystemExit(f"tasks/{stack}.yaml has lost its simulation key (the pushes)")
    plant = simulation.make_plant(ctrl.robot, 1.0 / ctrl.rate)
    duration = max(p.t + p.duration for p in simulation.pushes) + 1.0
    record = run_closed_loop(ctrl, plant, duration, progress=True, events=simulation.events())
    return ctrl, record, simulation.pushes


def figures(ctrl: wbc.Controller, record: Record, pushes: tuple[Push, ...]) -> list[dict[str, float]]:
    """Per push: the axis, the mean force and displacement, the stiffness and its ratio to P_d, the offset
    after the release [m] and the largest null-space motion [rad]."""
    robot = ctrl.robot
    task = ctrl.task("hand")
    values, targets = record.traces["hand"]
    offset = values - targets
    wrench = record.wrenches["panda_hand"]
    J = robot.terms(robot.q_rest, np.zeros(robot.nv)).frame_jacobian(robot.frame_id("panda_hand"))
    null = np.eye(robot.nv) - pinv(J) @ J
    drift = np.linalg.norm((record.q - robot.q_rest) @ null.T, axis=1)
    out = []
    for push in pushes:
        axis = int(np.argmax(np.abs(push.force)))
        end = push.t + push.duration
        held = (record.t >= end - HOLD) & (record.t < end)
        during = (record.t >= push.t) & (record.t < end)
        after = (record.t >= end + 0.8) & (record.t < end + 1.0)
        force, displacement = float(wrench[held, axis].mean()), float(offset[held, axis].mean())
        stiffness = force / displacement
        out.append({"axis": axis, "force": force, "displacement": displacement, "stiffness": stiffness,
                    "ratio": stiffness / float(task.stiffness[axis, axis]),  # type: ignore[attr-defined]
                    "after": float(np.abs(offset[after]).max()), "null_motion": float(drift[during].max())})
    return out


def plot(runs: list[tuple[str, wbc.Controller, Record]], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (ax_x, ax_f, ax_n) = plt.subplots(3, 1, figsize=(10, 8.5), sharex=True)
    for label, ctrl, record in runs:
        values, targets = record.traces["hand"]
        for axis, style in zip(range(3), ("-", "--", ":"), strict=True):
            ax_x.plot(record.t, 1e3 * (values - targets)[:, axis], style, lw=1.0, label=f"{label}: {'xyz'[axis]}")
        robot = ctrl.robot
        J = robot.terms(robot.q_rest, np.zeros(robot.nv)).frame_jacobian(robot.frame_id("panda_hand"))
        null = np.eye(robot.nv) - pinv(J) @ J
        ax_n.plot(record.t, np.linalg.norm((record.q - robot.q_rest) @ null.T, axis=1), lw=1.0, label=label)
    wrench = runs[0][2].wrenches["panda_hand"]
    for axis in range(3):
        ax_f.plot(runs[0][2].t, wrench[:, axis], lw=1.0, label=f"f_{'xyz'[axis]}")
    ax_x.set(title="hand offset from its equilibrium (P_d = 300, 400, 500 N/m; 20 N gives 66.7, 50, 40 mm)",
             ylabel="[mm]")
    ax_f.set(title="measured push at the hand (the wrench in the task and the model)", ylabel="[N]")
    ax_n.set(title="null-space motion |(I - J^+ J)(q - q_rest)|: the arm's redundancy moved by the push",
             xlabel="t [s]", ylabel="[rad]")
    for ax in (ax_x, ax_f, ax_n):
        ax.legend(fontsize="x-small", ncol=2, loc="upper right")
        ax.grid(True, lw=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--out", type=Path, default=Path("out"), help="folder of compliance.png (default out)")
    args = parser.parse_args()
    runs = []
    print("compliance, panda, impedance at the hand, pushes of 20 N for 1 s along x, y, z")
    for label, stack in STACKS.items():
        ctrl, record, pushes = run(stack)
        runs.append((label, ctrl, record))
        for f in figures(ctrl, record, pushes):
            print(f"  {label}: push along {'xyz'[int(f['axis'])]}: {f['force']:.3f} N, displacement "
                  f"{1e3 * f['displacement']:.3f} mm, stiffness {f['stiffness']:.1f} N/m = {f['ratio']:.4f} P_d; "
                  f"1 s after the release {1e3 * f['after']:.3f} mm; null-space motion up to "
                  f"{f['null_motion']:.4f} rad")
    args.out.mkdir(parents=True, exist_ok=True)
    plot(runs, args.out / "compliance.png")
    print(f"  plot: {args.out / 'compliance.png'}")


if __name__ == "__main__":
    main()
