"""Example 2 of the paper on Talos in MuJoCo: balance > gait > rest posture, and a foot lift.

1. ``tasks/talos_balance.yaml``: both soles in 6D contact; level 0 holds the pelvis upright and
   the CoM height, level 1 sways the CoM 5 cm to either side at 0.5 Hz, level 2 pulls to the
   rest posture; run with both cascades (``lexicographic``, the stack's, and ``gauss``).
2. A contact switch: the CoM moves over the right foot, the left contact is ramped out over
   0.2 s, and the left sole is lifted 5 cm; the same with the contact removed at once.

Prints a table (RMS error per level, fallbacks, whether it fell, tick median / p99) and writes a
figure: the CoM sway for each cascade, and the largest torque change per tick around the switch.

Run:  python examples/example2_balance.py [--out out/example2.png] [--duration 10]
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

import wbc
from wbc.experiments.balance import BalanceRun, run_foot_lift, run_sway


def describe(name: str, run: BalanceRun) -> str:
    levels = ", ".join(f"{k} {run.rms(k):.2e}" for k in run.errors)
    outcome = f"FELL at {run.t[-1]:.2f} s" if run.fell else "stood"
    return (f"{name:<26} {outcome:<16} "
            f"fallbacks {run.count(wbc.TickStatus.FALLBACK):>4}  tick {np.median(run.solve_us):5.0f} / "
            f"{np.percentile(run.solve_us, 99):6.0f} us  RMS: {levels}")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--out", type=Path, default=Path("out/example2.png"))
    parser.add_argument("--duration", type=float, default=10.0)
    args = parser.parse_args()
    runs = {}
    for cascade in ("lexicographic", "gauss"):
        ctrl = wbc.load_stack("talos_balance")
        ctrl.cascade = cascade
        print(f"sway, {cascade} ...", flush=True)
        runs[cascade] = run_sway(ctrl, args.duration)
        print(describe(f"sway, {cascade}", runs[cascade]))
    robot = wbc.load_robot("talos")
    lifts = {"ramp 0.2 s": run_foot_lift(robot, ramp=0.2), "at once": run_foot_lift(robot, ramp=0.0)}
    for name, lift in lifts.items():
        switch = lift.steps_between(lift.ramp[0], lift.ramp[1] + 0.01)
        print(describe(f"foot lift, {name}", lift.run) +
              f"  lift {lift.lift_height * 100:.1f} cm, largest torque step at the switch {switch.max():.1f} N m")

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (ax1, ax2) = plt.subplots(2, 1, figsize=(9, 7))
    for cascade, run in runs.items():
        ax1.semilogy(run.t, np.maximum(run.errors["sway"], 1e-9), label=f"{cascade}")
    ax1.set(xlabel="t [s]", ylabel="CoM sway error [m]", title="Level 1: 5 cm CoM sway at 0.5 Hz on MuJoCo")
    ax1.legend()
    for name, lift in lifts.items():
        ax2.semilogy(lift.run.t[1:], np.maximum(lift.run.torque_steps(), 1e-6), label=name)
    ax2.axvline(lifts["ramp 0.2 s"].ramp[0], color="k", lw=0.5)
    ax2.set(xlabel="t [s]", ylabel="max |u(k+1) - u(k)| [N m]", xlim=(1.0, 2.5),
            title="Left contact switched off at t = 1.6 s, then the sole lifted 5 cm")
    ax2.legend()
    fig.tight_layout()
    args.out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(args.out, dpi=120)
    print(f"figure: {args.out}")


if __name__ == "__main__":
    main()
