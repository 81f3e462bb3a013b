"""Wiping: hybrid position/force control on MuJoCo (tasks/panda_wipe.yaml, the paper's eqs. 39-42).

The panda's pad (a 1 cm sphere at the fingertips) draws a circle of 10 cm diameter on a table (4 s a turn,
faded in over 2 s) while pressing 10 N into it. Three runs of the same stack:

- ``friction 0.5``: the shipped stack, the table's Coulomb friction 0.5 (a felt-like contact, 20 ms);
- ``frictionless``: the same on a frictionless table (MuJoCo's ``floor_friction: 0``);
- ``eq. 42 as printed``: the stack with ``reaction: false`` (the model without the contact): the press is
  projected on the null space of the task's rows, which under ``N = M^-1`` leaves nothing of it.

It prints, after the fade-in and a settling second (t >= 3 s): the RMS of the pad's position error along the
table, and the measured normal force: its mean, its RMS error per tick, and the largest error of its 50 ms
means (a force sensor read at 20 Hz). On friction MuJoCo's contact makes a sliding pad hop (its convex
contact model needs normal motion to slide), which the per-tick force shows; the law itself, on the
frictionless table, presses 10 N to round-off. Writes wiping.png (paths, normal forces) to --out.

    python examples/wiping.py [--duration 10] [--out out]
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

import wbc
from wbc.sim import Record, make_plant, run_closed_loop
from wbc.sim.setup import Simulation

SETTLE = 3.0
"""[s] the fade-in (2 s) and a second to settle: the steady state starts here"""
WINDOW = 50
"""ticks in a sensor reading (50 ms at 1 kHz)"""


def run(label: str, duration: float, friction: float | None = None, reaction: bool = True) -> Record:
    ctrl = wbc.load_stack("panda_wipe")
    ctrl.task("wipe").reaction = reaction  # type: ignore[attr-defined]
    simulation = ctrl.simulation
    if not isinstance(simulation, Simulation):
        raise SystemExit("tasks/panda_wipe.yaml has lost its simulation key (the table)")
    options = dict(simulation.options)
    if friction is not None:
        options["floor_friction"] = friction
    plant = make_plant("mujoco", ctrl.robot, 1.0 / ctrl.rate, **options)
    record = run_closed_loop(ctrl, plant, duration, progress=True)
    record.meta["label"] = label
    return record


def figures(record: Record, force: float) -> dict[str, float]:
    steady = record.t >= SETTLE
    values, targets = record.traces["wipe"]
    along = np.linalg.norm((targets - values)[steady, :2], axis=1)  # the table is the plane z = const
    normal = record.wrenches["panda_pad"][steady, 2]
    means = np.convolve(normal, np.ones(WINDOW) / WINDOW, mode="valid")
    return {"rms_along_mm": 1e3 * float(np.sqrt(np.mean(along**2))), "max_along_mm": 1e3 * float(along.max()),
            "force_mean": float(normal.mean()), "force_rms_error": float(np.sqrt(np.mean((normal - force) ** 2))),
            "force_50ms_worst": float(np.max(np.abs(means - force))), "force_min": float(normal.min()),
            "force_max": float(normal.max())}


def plot(records: list[Record], path: Path, force: float) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(len(records), 2, figsize=(12, 3.2 * len(records)), squeeze=False)
    for (ax_path, ax_force), record in zip(axes, records, strict=True):
        values, targets = record.traces["wipe"]
        ax_path.plot(1e3 * (targets[:, 0] - targets[0, 0]), 1e3 * (targets[:, 1] - targets[0, 1]), "--", lw=0.8,
                     label="target")
        ax_path.plot(1e3 * (values[:, 0] - targets[0, 0]), 1e3 * (values[:, 1] - targets[0, 1]), lw=0.8, label="pad")
        ax_path.set(title=f"{record.meta['label']}: path on the table", xlabel="x [mm]", ylabel="y [mm]")
        ax_path.set_aspect("equal", adjustable="datalim")
        ax_path.legend(fontsize="small")
        normal = record.wrenches["panda_pad"][:, 2]
        means = np.convolve(normal, np.ones(WINDOW) / WINDOW, mode="same")
        ax_force.plot(record.t, normal, lw=0.3, color="0.6", label="per tick")
        ax_force.plot(record.t, means, lw=1.2, label="50 ms means")
        ax_force.axhline(force, color="k", lw=0.6, ls=":", label=f"F_d = {force:g} N")
        ax_force.set(title=f"{record.meta['label']}: measured normal force", xlabel="t [s]", ylabel="f_z [N]",
                     ylim=(-2, 4 * force))
        ax_force.legend(fontsize="small", loc="upper right")
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--duration", type=float, default=10.0, help="simulated time [s] (default 10)")
    parser.add_argument("--out", type=Path, default=Path("out"), help="folder of wiping.png (default out)")
    args = parser.parse_args()
    force = float(wbc.load_stack("panda_wipe").task("wipe").force)  # type: ignore[attr-defined]
    records = [run("friction 0.5", args.duration), run("frictionless", args.duration, friction=0.0),
               run("eq. 42 as printed (reaction: false)", args.duration, reaction=False)]
    print(f"wiping, panda, N = M^-1, a 10 cm circle pressing {force:g} N; steady state t >= {SETTLE:g} s")
    for record in records:
        f = figures(record, force)
        print(f"  {record.meta['label']:<38} along the table RMS {f['rms_along_mm']:.3f} mm "
              f"(max {f['max_along_mm']:.3f}); normal force mean {f['force_mean']:.3f} N, RMS error per tick "
              f"{f['force_rms_error']:.3f} N (range {f['force_min']:.1f} .. {f['force_max']:.1f}), of 50 ms means at "
              f"most {f['force_50ms_worst']:.3f} N")
    args.out.mkdir(parents=True, exist_ok=True)
    plot(records, args.out / "wiping.png", force)
    print(f"  plot: {args.out / 'wiping.png'}")


if __name__ == "__main__":
    main()
