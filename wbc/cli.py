"""The ``wbc`` command line.

``wbc run | validate | compare | bench | robots | tasks | experiment | serve | replay``; ``wbc COMMAND --help``
for each.
Exit codes: 0 done, 1 the run failed (the plant diverged, a tick fell back), 2 bad input.
Bad input never prints a traceback: one paragraph naming the problem and what would be valid.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
import warnings
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from wbc import config
from wbc.controller import Controller, TickStatus
from wbc.errors import FallbackWarning, WbcError
from wbc.robots import load_robot, shipped_robots

EXIT_OK, EXIT_FAILED, EXIT_BAD_INPUT = 0, 1, 2

#: units of each task type's error norm
UNITS = {"frame_position": "m", "com": "m", "frame_orientation": "rad", "frame_pose": "(m, rad)",
         "posture": "rad", "joint_trajectory": "rad"}


class RunFailed(Exception):
    """The command ran but did not succeed (exit code 1)."""


def _positive(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be a number, got {text!r}") from None
    if not value > 0:
        raise argparse.ArgumentTypeError(f"must be > 0, got {text}")
    return value


def _count(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be a whole number, got {text!r}") from None
    if value <= 0:
        raise argparse.ArgumentTypeError(f"must be > 0, got {text}")
    return value


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="wbc", description="Whole-body control by Gauss' principle, as a QP. "
                                     "Exit codes: 0 done, 1 the run failed, 2 bad input.")
    sub = parser.add_subparsers(dest="command", required=True)

    run = sub.add_parser("run", help="run a stack in closed loop on a simulator and print a summary")
    run.add_argument("stack", help="a stack YAML file, or the name of a shipped stack (see 'wbc tasks')")
    run.add_argument("--plant", choices=("pinocchio", "mujoco"), default="pinocchio", help="the simulator")
    run.add_argument("--duration", type=_positive, default=4.0, help="simulated time [s] (default 4)")
    run.add_argument("--plot", type=Path, help="write a PNG of the task errors and torques")
    run.add_argument("--log", type=Path, help="write every tick to this CSV (or .npz) file")
    run.add_argument("--json", action="store_true", help="print the summary as JSON")

    validate = sub.add_parser("validate", help="check a stack file and say what it builds")
    validate.add_argument("stack")

    compare = sub.add_parser("compare", help="run QP and closed-form oracle side by side, print the largest gap")
    compare.add_argument("stack")
    compare.add_argument("--duration", type=_positive, default=2.0, help="simulated time [s] (default 2)")
    compare.add_argument("--json", action="store_true")

    bench = sub.add_parser("bench", help="print tick times (median and p99) of a stack")
    bench.add_argument("stack", nargs="?", default="panda_eight_M-1")
    bench.add_argument("--ticks", type=_count, default=2000, help="timed ticks after 200 of warm-up")
    bench.add_argument("--json", action="store_true")

    robots = sub.add_parser("robots", help="list the shipped robots")
    robots.add_argument("--json", action="store_true")
    tasks = sub.add_parser("tasks", help="list task, trajectory and joint-space types with their parameters, "
                           "and the shipped stacks")
    tasks.add_argument("--json", action="store_true")

    from wbc.experiments import push_recovery, table1

    experiment = sub.add_parser("experiment", help="reproduce an experiment of the paper (table1: Sect. 4) or run "
                                "one on a shipped stack (push: Talos push recovery)")
    experiments = experiment.add_subparsers(dest="experiment", required=True)
    table1.add_arguments(experiments.add_parser(
        "table1", help="Table 1 and Figs. 3-5: figure-eight, metrics M^-2, M^-1, I, two speeds, imperfect model, "
        "mink baseline; writes table1.md, table1.json and PNGs"))
    push_recovery.add_arguments(experiments.add_parser(
        "push", help="push recovery on talos_stand (MuJoCo): the largest horizontal impulse on the pelvis "
        "[N s] it survives, by bisection; writes push_<direction>.png"))
    from wbc.service import commands as service

    service.add_serve_arguments(sub.add_parser(
        "serve", help="serve a stack over ZeroMQ at the client's rate (docs/protocol.md): wbc serve STACK "
        "[--bind ADDR] [--telemetry ADDR] [--deadline-us N] [--watchdog-ms N] [--log FILE]"))
    service.add_replay_arguments(sub.add_parser(
        "replay", help="rerun a session logged by wbc serve --log offline and check its torques bit for bit"))
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``wbc`` command; returns the exit code."""
    args = build_parser().parse_args(argv)
    try:
        return int(COMMANDS[args.command](args))
    except WbcError as exc:
        print(f"wbc {args.command}: error: {exc}", file=sys.stderr)
        return EXIT_BAD_INPUT
    except RunFailed as exc:
        print(f"wbc {args.command}: failed: {exc}", file=sys.stderr)
        return EXIT_FAILED


def _emit(args: argparse.Namespace, data: dict[str, Any], text: list[str]) -> None:
    if getattr(args, "json", False):
        print(json.dumps(data, indent=2, default=float))
    else:
        print("\n".join(text))


def cmd_validate(args: argparse.Namespace) -> int:
    ctrl = config.load_stack(args.stack)
    levels = sorted({e.level for e in ctrl.entries})
    print(f"ok: {args.stack}: robot {ctrl.robot.name} ({ctrl.robot.nv} DOF), metric {ctrl.metric.name}, "
          f"solver {ctrl.solver}, cascade {ctrl.cascade}, {len(levels)} level(s), {len(ctrl.entries)} task(s)")
    for entry in ctrl.entries:
        state = "" if entry.enabled else " (disabled)"
        print(f"  level {levels.index(entry.level)}: {entry.name} ({entry.task.type_name}, {entry.task.dim} rows, "
              f"weight {entry.weight:g}){state}")
    return EXIT_OK


def cmd_robots(args: argparse.Namespace) -> int:
    rows = []
    for name in shipped_robots():
        robot = load_robot(name)
        rows.append({"name": name, "nq": robot.nq, "nv": robot.nv, "nu": robot.nu,
                     "base": "floating" if robot.floating_base else "fixed",
                     "end_effector": robot.info.end_effector, "description": robot.info.description})
    text = [f"{'name':<12} {'nq':>3} {'nv':>3} {'nu':>3}  {'base':<8}  {'end effector':<24} description"]
    text += [f"{r['name']:<12} {r['nq']:>3} {r['nv']:>3} {r['nu']:>3}  {r['base']:<8}  {r['end_effector'] or '-':<24} "
             f"{r['description']}" for r in rows]
    _emit(args, {"robots": rows}, text)
    return EXIT_OK


def cmd_tasks(args: argparse.Namespace) -> int:
    data = {
        "entry keys": list(config.ENTRY_KEYS),
        "tasks": {k: list(v) for k, v in config.TASK_PARAMETERS.items()},
        "trajectories": {k: list(v) for k, v in config.TRAJECTORY_PARAMETERS.items()},
        "joint_space": {k: list(v) for k, v in config.JOINT_SPACE_PARAMETERS.items()},
        "stacks": config.shipped_stacks(),
    }
    text = ["task types (every task also takes: " + ", ".join(config.ENTRY_KEYS) + "):"]
    text += [f"  {k:<18} {', '.join(v)}" for k, v in config.TASK_PARAMETERS.items()]
    text += ["trajectory types (a target may also be a plain vector, or 'initial' / 'rest'):"]
    text += [f"  {k:<18} {', '.join(v)}" for k, v in config.TRAJECTORY_PARAMETERS.items()]
    text += ["joint_space types:"]
    text += [f"  {k:<18} {', '.join(v) or '-'}" for k, v in config.JOINT_SPACE_PARAMETERS.items()]
    text += ["shipped stacks (wbc run NAME):", "  " + ", ".join(config.shipped_stacks())]
    _emit(args, data, text)
    return EXIT_OK


def _tick_times(ctrl: Controller, ticks: int) -> np.ndarray:
    """Tick times [µs] along a closed loop on pinocchio's ABA (the robot's own model), after warm-up."""
    import pinocchio as pin

    robot = ctrl.robot
    data = robot.model.createData()
    q, qd = robot.q_rest.copy(), np.zeros(robot.nv)
    dt = 1.0 / ctrl.rate
    out = np.empty(ticks)
    for k in range(200 + ticks):
        t0 = time.perf_counter_ns()
        u = ctrl.tick(q, qd, k * dt)
        if k >= 200:
            out[k - 200] = (time.perf_counter_ns() - t0) * 1e-3
        qd = qd + dt * pin.aba(robot.model, data, q, qd, u)
        q = pin.integrate(robot.model, q, dt * qd)
    return out


def cmd_bench(args: argparse.Namespace) -> int:
    ctrl = config.load_stack(args.stack)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", FallbackWarning)
        us = _tick_times(ctrl, args.ticks)
    data = {"stack": args.stack, "solver": ctrl.solver, "ticks": args.ticks,
            "median_us": float(np.median(us)), "p99_us": float(np.percentile(us, 99))}
    _emit(args, data, [f"{args.stack}: {ctrl.solver}, {args.ticks} ticks after 200 of warm-up: "
                       f"median {data['median_us']:.1f} µs, p99 {data['p99_us']:.1f} µs"])
    return EXIT_OK


def cmd_run(args: argparse.Namespace) -> int:
    from wbc.sim import PlantDiverged, make_plant, run_closed_loop

    ctrl = config.load_stack(args.stack)
    plant = make_plant(args.plant, ctrl.robot, dt=1.0 / ctrl.rate)
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", FallbackWarning)
            record = run_closed_loop(ctrl, plant, args.duration, progress=not args.json, log_path=args.log)
    except PlantDiverged as exc:
        raise RunFailed(str(exc) + ("" if args.log else " (use --log to save them)")) from None
    summary = _summary(ctrl, record)
    if args.plot:
        _plot(record, args.plot, args.stack, ctrl.robot.joint_names)
    text = [f"{args.stack} on {args.plant}: {summary['ticks']} ticks, {args.duration:g} s"]
    units = {e.name: UNITS.get(e.task.type_name, "") for e in ctrl.entries}
    text += [f"  {name:<24} RMS error {rms:.4g} {units.get(name, '')}" for name, rms in summary["rms_error"].items()]
    text += [f"  torque peak |u| {summary['torque_peak']:.4g} N m (joint {summary['torque_peak_joint']})",
             f"  tick time median {summary['tick_median_us']:.1f} µs, p99 {summary['tick_p99_us']:.1f} µs",
             "  status: " + ", ".join(f"{k}={v}" for k, v in summary["status"].items())]
    if args.plot:
        text.append(f"  plot: {args.plot}")
    if args.log:
        text.append(f"  log: {args.log}")
    _emit(args, summary, text)
    if summary["status"].get(TickStatus.FALLBACK.value):
        raise RunFailed(f"{summary['status'][TickStatus.FALLBACK.value]} tick(s) fell back to the safety command")
    return EXIT_OK


def _summary(ctrl: Controller, record: Any) -> dict[str, Any]:
    u = np.asarray(record.u)
    peak = np.abs(u).max(axis=0)
    statuses: dict[str, int] = {}
    for s in record.status:
        key = s.value if isinstance(s, TickStatus) else str(s)
        statuses[key] = statuses.get(key, 0) + 1
    solve_us = np.asarray(record.solve_us)
    return {
        "ticks": len(record.t),
        "rms_error": {name: float(record.rms_error(name)) for name in record.errors},
        "torque_peak": float(peak.max()),
        "torque_peak_joint": ctrl.robot.joint_names[int(np.argmax(peak))],
        "tick_median_us": float(np.median(solve_us)),
        "tick_p99_us": float(np.percentile(solve_us, 99)),
        "status": statuses,
    }


def _plot(record: Any, path: Path, title: str, joints: Sequence[str]) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (ax_err, ax_u) = plt.subplots(2, 1, figsize=(8, 6), sharex=True)
    for name, err in record.errors.items():
        ax_err.plot(record.t, err, label=name)
    ax_err.set_ylabel("task error norm")
    ax_err.legend(loc="upper right")
    ax_err.set_title(title)
    for j, name in enumerate(joints):
        ax_u.plot(record.t, record.u[:, j], label=name)
    ax_u.legend(loc="upper right", fontsize="x-small", ncol=2)
    ax_u.set_ylabel("u [N m]")
    ax_u.set_xlabel("t [s]")
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=100)
    plt.close(fig)


def cmd_compare(args: argparse.Namespace) -> int:
    """Closed loop on the QP; at every tick also the oracle, on the same state."""
    import pinocchio as pin

    ctrl = config.load_stack(args.stack)
    if ctrl.solver == "oracle":
        raise RunFailed("the stack's solver is already 'oracle'; set a QP solver to compare")
    robot = ctrl.robot
    data = robot.model.createData()
    dt = 1.0 / ctrl.rate
    q, qd = robot.q_rest.copy(), np.zeros(robot.nv)
    steps = round(args.duration / dt)
    worst, worst_t, limited = 0.0, 0.0, 0
    for k in range(steps):
        t = k * dt
        u = ctrl.tick(q, qd, t)
        u_ref = ctrl.oracle(q, qd, t)
        if ctrl.torque_limits and np.any(np.abs(u_ref) > robot.effort_limit):
            limited += 1  # the oracle cannot honour the limits: not a like-for-like tick
        else:
            gap = float(np.max(np.abs(u - u_ref)) / max(1.0, float(np.max(np.abs(u_ref)))))
            if gap > worst:
                worst, worst_t = gap, t
        qd = qd + dt * pin.aba(robot.model, data, q, qd, u)
        q = pin.integrate(robot.model, q, dt * qd)
        if not np.all(np.isfinite(q)):
            raise RunFailed(f"the plant diverged at t = {t:.3f} s")
    data_out = {"stack": args.stack, "ticks": steps, "max_relative_gap": worst, "at_t": worst_t,
                "ticks_with_active_limits": limited}
    _emit(args, data_out, [
        f"{args.stack}: {ctrl.solver} vs oracle over {steps} ticks: largest |u_qp - u_oracle| / max(1, |u_oracle|) = "
        f"{worst:.3e} at t = {worst_t:.3f} s" + (f" ({limited} ticks with active torque limits left out)"
                                                 if limited else "")])
    return EXIT_OK


def cmd_serve(args: argparse.Namespace) -> int:
    """``wbc serve``: see :mod:`wbc.service.server`."""
    from wbc.service import commands

    return commands.serve(args)


def cmd_replay(args: argparse.Namespace) -> int:
    """``wbc replay``: see :mod:`wbc.service.log` (exit 1 if a command differs from the log)."""
    from wbc.service import commands

    return commands.replay(args)


def cmd_experiment(args: argparse.Namespace) -> int:
    """``wbc experiment table1``: see :mod:`wbc.experiments.table1` (exit 1 if a run diverged);
    ``wbc experiment push``: see :mod:`wbc.experiments.push_recovery` (exit 1 if no push was survived)."""
    from wbc.experiments import push_recovery, table1

    if args.experiment == "push":
        return push_recovery.main(args)
    return table1.main(args)


COMMANDS = {"run": cmd_run, "validate": cmd_validate, "compare": cmd_compare, "bench": cmd_bench,
            "robots": cmd_robots, "tasks": cmd_tasks, "experiment": cmd_experiment, "serve": cmd_serve,
            "replay": cmd_replay}


if __name__ == "__main__":
    raise SystemExit(main())
