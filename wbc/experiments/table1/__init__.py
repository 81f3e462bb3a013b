"""Table 1 of the paper (Sect. 4): one figure-eight, three metrics, two speeds, an imperfect model.

The end effector of a 7-DOF arm (``talos_arm`` by default: 3 shoulder, 1
elbow, 3 wrist joints, like the paper's Sarcos Master Arm) tracks a planar
figure-eight (:class:`~wbc.trajectories.FigureEight`, centred at the
end-effector position at ``robot.q_rest``, in the ``yz`` plane) at a slow and a
fast pace (8 s and 4 s per cycle). Every controller gets the same gains:

- the task :class:`~wbc.tasks.FramePosition` with ``kp`` (default 400 1/s^2)
  and ``kd = 2 sqrt(kp)`` (critically damped, 40 1/s);
- the joint space ``u1 = u0 + C + G`` with ``u0 = M (Kp0 (q_rest - q) - Kd0 qd)``,
  :class:`~wbc.tasks.RestPosture` with ``Kp0 = 10``, ``Kd0 = 6`` and ``compensate=True``.

The three laws differ only in the metric: ``N = M^-2`` (eq. 29, resolved
acceleration), ``N = M^-1`` (eq. 30, Khatib) and ``N = I`` (eq. 31). A fourth
row is the kinematic baseline of :mod:`wbc.experiments.mink_baseline` (mink
differential IK, then joint-space inverse dynamics, eq. 18, with the same
``kp``, ``kd`` per joint).

**The imperfect model.** The controllers use the nominal robot; the plant
(``pinocchio`` ABA or ``mujoco``) has every body's mass and rotational inertia
scaled by a factor drawn uniformly in ``[1 - e, 1 + e]`` (``model_error`` ``e``,
default 0.2, seed 0; see :func:`wbc.sim.perturbed_model`) and viscous joint
friction ``-f qd`` that no controller knows of (``friction`` ``f``, default
0.5 N m s/rad on every joint). A second section repeats every run with a
perfect model (``e = 0``, ``f = 0``): all laws must then track to near zero.

**Armature.** ``armature`` (default 0.1 kg m^2) is set on every joint of the
model, for the controllers and the plant alike: it is part of the robot, not of
the model error. 0.1 kg m^2 is the reflected rotor inertia that Talos' SRDF
gives (``rotor_params``: rotor inertia 1e-5 kg m^2, gear ratio 100), which
:func:`wbc.load_robot` does not load. Without it (``armature=0``, the bare
URDF) the arm's joint-space inertia spans three decades (eigenvalues 0.004 to
1.5 kg m^2 at ``q_rest``) and the ``N = I`` law diverges within a second, with
the oracle as with the QP: it drives the task mostly with the light wrist.

**Start and RMS window.** Every run starts at ``q_rest`` with the joint
velocity ``J^+ xd_d(0)`` (the minimal-norm velocity that matches the path's
initial velocity), so no run starts with a velocity error. The table's RMS is
over cycles 2 .. n (the first cycle is the start-up transient and is reported
in its own columns); a run shorter than two cycles (``quick``) is reported over
its whole duration. The error is ``|x_d(t_k) - x(q_k)|`` at every tick.

The package is split by concern: :mod:`.config` (:class:`Table1Config`, from the command line or a YAML
file), :mod:`.runs` (:func:`run_table1` returns a :class:`Table1Result`), :mod:`.report`
(:func:`write_outputs` writes ``table1.md``, ``table1.json`` and the figures) and :mod:`.plots`
(:data:`FIGURES`: Figs. 3, 4 and 5 of the paper). ``wbc experiment table1`` is :func:`main`.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from wbc.experiments.table1.config import (
    LABELS,
    METRICS,
    MINK,
    PAPER_RMS,
    QUICK_DURATION,
    Table1Config,
    add_arguments,
    config_from_args,
    quick,
)
from wbc.experiments.table1.plots import FIGURES
from wbc.experiments.table1.report import format_markdown, to_json, write_outputs
from wbc.experiments.table1.runs import (
    Run,
    Section,
    Table1Result,
    end_effector,
    figure_eight,
    initial_velocity,
    make_controller,
    make_experiment_plant,
    prepare_robot,
    run_table1,
)

__all__ = [
    "FIGURES",
    "LABELS",
    "METRICS",
    "MINK",
    "PAPER_RMS",
    "QUICK_DURATION",
    "Run",
    "Section",
    "Table1Config",
    "Table1Result",
    "add_arguments",
    "config_from_args",
    "end_effector",
    "figure_eight",
    "format_markdown",
    "initial_velocity",
    "main",
    "make_controller",
    "make_experiment_plant",
    "prepare_robot",
    "quick",
    "run_table1",
    "to_json",
    "write_outputs",
    "write_replays",
]


def write_replays(result: Table1Result, out: Path) -> list[Path]:
    """``out/replay_<period>s.html`` per speed: every run of the main section at that speed (the three metrics,
    and mink), the first drawn solid and the others as ghosts (:func:`wbc.replay.write_replay`)."""
    from wbc.replay import write_replay

    section, robot = result.main, prepare_robot(result.config)
    paths = []
    for period in result.config.periods:
        runs = {LABELS[key]: run.record for (key, p), run in section.runs.items()
                if p == period and run.record is not None and len(run.record)}
        if not runs:
            continue
        (label, first), *ghosts = runs.items()
        paths.append(write_replay(first, robot, out / f"replay_{period:g}s.html", label=label, ghosts=dict(ghosts),
                                  title=f"Table 1, {section.name} model, {period:g} s per cycle"))
    return paths


def main(argv: list[str]) -> int:
    """Run ``wbc experiment table1 ARGS``: 0 done, 1 some run diverged (the files are still written); bad
    options exit 2 (argparse) or raise :class:`~wbc.errors.ConfigurationError`."""
    parser = argparse.ArgumentParser(prog="wbc experiment table1", description=__doc__.split("\n\n")[0])
    add_arguments(parser)
    parser.add_argument("--html", action="store_true", help="also write replay_<period>s.html per speed: the "
                        "runs of the first section overlaid (the first solid, the others as ghosts)")
    args = parser.parse_args(argv)
    config = config_from_args(args, argv)
    result = run_table1(config, progress=not args.quiet)
    files = write_outputs(result, args.out)
    if args.html:
        files += write_replays(result, args.out)
    print(format_markdown(result))
    print("wrote: " + ", ".join(str(f) for f in files))
    if result.failed:
        print("wbc experiment table1: failed: " + "; ".join(result.failed), file=sys.stderr)
        return 1
    return 0

