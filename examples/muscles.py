"""Muscles: an over-actuated arm tracks a joint trajectory on MuJoCo (tasks/muscle_arm_track.yaml, eqs. 19-22).

The planar two-joint arm of robots/muscle_arm.yaml is moved by six muscles (two antagonistic pairs and a
biarticular pair) pulling on constant moment arms, ``M qdd + C + G = D f``. Two runs of the same trajectory:

- the QP (the shipped stack): its decision is the muscle forces, bounded ``0 <= f <= f_max``, metric ``I``,
  a tone of 5 N (co-contraction in the null space of ``D``);
- eq. (22), the closed form ``f = D^+ (M b + C + G)`` (solver ``oracle``, tone 0): for antagonistic pairs it
  asks one muscle of each pair to push. The plant's muscles, like real ones, cannot (MuJoCo's actuators are
  clamped to ``[0, f_max]``), so what the arm gets is not what the law needs.

It prints the joint RMS error after the 1 s fade-in, each muscle's force range, and the ticks on which a
muscle was commanded to push; writes muscles.png (joints, muscle forces) to --out.

    python examples/muscles.py [--duration 6] [--out out]
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

import wbc
from wbc.sim import Record, run_closed_loop
from wbc.sim.setup import Simulation

FADE = 1.0
"""[s] the trajectory's fade-in, left out of the RMS"""


def run(label: str, duration: float, overrides: dict[str, object] | None = None) -> tuple[wbc.Controller, Record]:
    ctrl = wbc.load_stack("muscle_arm_track", overrides=overrides)
    simulation = ctrl.simulation
    if not isinstance(simulation, Simulation):
        raise SystemExit("tasks/muscle_arm_track.yaml has lost its simulation key")
    record = run_closed_loop(ctrl, simulation.make_plant(ctrl.robot, 1.0 / ctrl.rate), duration, progress=True)
    record.meta["label"] = label
    return ctrl, record


def plot(runs: list[tuple[wbc.Controller, Record]], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(2, len(runs), figsize=(7 * len(runs), 7), squeeze=False, sharex=True)
    for column, (ctrl, record) in enumerate(runs):
        values, targets = record.traces["joints"]
        ax_q, ax_f = axes[0, column], axes[1, column]
        for j, name in enumerate(ctrl.robot.joint_names):
            line = ax_q.plot(record.t, values[:, j], lw=1.0, label=name)[0]
            ax_q.plot(record.t, targets[:, j], "--", lw=0.8, color=line.get_color())
        ax_q.set(title=f"{record.meta['label']}: joints (dashed: targets)", ylabel="[rad]")
        ax_q.legend(fontsize="small")
        for i, name in enumerate(ctrl.robot.actuator_names):
            ax_f.plot(record.t, record.u[:, i], lw=0.9, label=name)
        ax_f.axhline(0.0, color="k", lw=0.6)
        ax_f.set(title=f"{record.meta['label']}: commanded muscle forces (< 0: a push)", xlabel="t [s]",
                 ylabel="f [N]")
        ax_f.legend(fontsize="x-small", ncol=2)
        for ax in (ax_q, ax_f):
            ax.grid(True, lw=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--duration", type=float, default=6.0, help="simulated time [s] (default 6)")
    parser.add_argument("--out", type=Path, default=Path("out"), help="folder of muscles.png (default out)")
    args = parser.parse_args()
    runs = [run("QP, 0 <= f <= f_max", args.duration),
            run("eq. (22), the closed form", args.duration,
                {"solver": "oracle", "tone": 0.0, "limits": {"joints": False}})]
    print("muscle arm, 2 joints, 6 muscles, a joint trajectory (0.5 Hz, 0.6 and 0.8 rad) on MuJoCo")
    for ctrl, record in runs:
        after = record.t >= FADE
        values, targets = record.traces["joints"]
        rms = float(np.sqrt(np.mean(np.sum((targets - values)[after] ** 2, axis=1))))
        u = record.u
        print(f"  {record.meta['label']}: joint RMS {rms:.5f} rad after t = {FADE:g} s; ticks with a muscle commanded "
              f"to push {int(np.sum(np.any(u < 0, axis=1)))} of {len(record)}, above f_max "
              f"{int(np.sum(np.any(u > ctrl.robot.effort_limit, axis=1)))}")
        for i, name in enumerate(ctrl.robot.actuator_names):
            print(f"      {name:<22} {u[:, i].min():9.3f} .. {u[:, i].max():8.3f} N "
                  f"(f_max {ctrl.robot.effort_limit[i]:g})")
    args.out.mkdir(parents=True, exist_ok=True)
    plot(runs, args.out / "muscles.png")
    print(f"  plot: {args.out / 'muscles.png'}")


if __name__ == "__main__":
    main()
