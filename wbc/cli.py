"""The ``wbc`` command line.

``wbc run | validate | compare | bench | robots | tasks | experiment | view | sweep | serve | replay``;
``wbc COMMAND --help`` for each.
Exit codes: 0 done, 1 the run failed (diverged, fell, interrupted by Ctrl-C, a tick fell back), 2 bad input, 141
the output's reader left (``wbc robots | head``: no traceback).
Bad input never prints a traceback: one paragraph naming the problem and what would be valid; Ctrl-C ends a
command with one line (a run keeps the ticks done: its ``--log`` and ``--plot`` are written).
"""

from __future__ import annotations

import argparse
import importlib
import json
import math
import os
import sys
import warnings
from collections.abc import Sequence
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np

from wbc import config
from wbc.arguments import positive, whole
from wbc.cascade import CASCADE_NAMES
from wbc.controller import Controller, TickStatus
from wbc.errors import ConfigurationError, EffortLimitWarning, FallbackWarning, UnknownChoiceError, WbcError
from wbc.metrics import METRIC_NAMES
from wbc.qp.backends import SOLVER_NAMES, check_solver
from wbc.registry import CONTACTS, JOINT_SPACES, SURFACES, TASKS, TRAJECTORIES, Param, Registry
from wbc.robots import load_robot, shipped_robots
from wbc.sim.setup import Simulation
from wbc.tolerances import FEASIBILITY, effort_margin

EXIT_OK, EXIT_FAILED, EXIT_BAD_INPUT, EXIT_BROKEN_PIPE = 0, 1, 2, 141  # (141: 128 + SIGPIPE, as the shell's)

EXPERIMENTS = {
    "table1": ("wbc.experiments.table1", "Table 1 and Figs. 3-5: figure-eight, metrics M^-2, M^-1, I, two speeds, "
               "imperfect model, mink baseline; writes table1.md, table1.json and PNGs"),
    "push": ("wbc.experiments.push_recovery", "push recovery on talos_stand (MuJoCo): the largest horizontal "
             "impulse on the pelvis [N s] it survives, by bisection; writes push_<direction>.png"),
}
"""``wbc experiment NAME``: the module (imported only when it runs) and what it does"""

LEAST_SQUARES_NOTE = ("least_squares: at those ticks a level was not met to 1e-9 of its size (levels in conflict, "
                      "a level of weighted tasks such as a posture beside others, a singularity, or a torque, joint "
                      "or contact limit that held the command back); its residual was minimised under the levels "
                      "above it. Expected where a stack has such a level.")


ROTATION_TARGETS = ("the target of frame_orientation, and frame_pose's rotation: initial, {rpy: [r, p, y]} [rad] "
                    "or a 3x3 matrix (in Python a 3x3 matrix or a ConstantRotation)")
"""what ``wbc tasks`` says of rotation targets, which are no trajectory type of their own"""


class RunFailed(Exception):
    """The command ran but did not succeed (exit code 1)."""


def _solver(text: str) -> str:
    try:
        return check_solver(text)
    except UnknownChoiceError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None


def _stack_options(parser: argparse.ArgumentParser) -> None:
    """The options that override a stack file's settings."""
    parser.add_argument("--metric", choices=METRIC_NAMES, help="override the stack's metric")
    parser.add_argument("--cascade", choices=CASCADE_NAMES, help="override the stack's cascade")
    parser.add_argument("--solver", type=_solver, help=f"override the stack's solver ({', '.join(SOLVER_NAMES)})")
    parser.add_argument("--rate", type=positive(), help="override the stack's control rate [Hz]")


def _plant_option(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--plant", choices=("pinocchio", "mujoco"),
                        help="the simulator: default mujoco for a floating base (it has a floor and contacts), "
                        "pinocchio (ABA, no floor) for a fixed base")


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="wbc", description="Whole-body control by Gauss' principle, as a QP. "
                                     "Exit codes: 0 done, 1 the run failed (diverged, fell, a tick fell back, "
                                     "Ctrl-C), 2 bad input.")
    sub = parser.add_subparsers(dest="command", required=True)

    run = sub.add_parser("run", help="run a stack in closed loop on a simulator and print a summary")
    run.add_argument("stack", help="a stack YAML file, or the name of a shipped stack (see 'wbc tasks')")
    _plant_option(run)
    run.add_argument("--duration", type=positive(), default=4.0, help="simulated time [s] (default 4)")
    run.add_argument("--plot", type=Path, help="write a PNG of the task errors, paths, forces and torques")
    run.add_argument("--log", type=Path, help="write every tick to this CSV (or .npz) file")
    run.add_argument("--html", type=Path, help="write the run's 3D replay to this self-contained HTML file")
    run.add_argument("--json", action="store_true", help="print the summary as JSON")
    _stack_options(run)

    validate = sub.add_parser("validate", help="check a stack file and say what it builds")
    validate.add_argument("stack")

    compare = sub.add_parser("compare", help="run QP and closed-form oracle side by side, print the largest gap")
    compare.add_argument("stack")
    _plant_option(compare)
    compare.add_argument("--duration", type=positive(), default=2.0, help="simulated time [s] (default 2)")
    compare.add_argument("--json", action="store_true")
    _stack_options(compare)

    bench = sub.add_parser("bench", help="print tick times (median and p99, over rounds) of a stack in closed loop")
    bench.add_argument("stack", nargs="?", default="panda_eight_M-1")
    _plant_option(bench)
    bench.add_argument("--ticks", type=whole(), default=2000, help="timed ticks per round after 200 of warm-up")
    bench.add_argument("--rounds", type=whole(), default=3, help="rounds, each with a fresh controller (default 3)")
    bench.add_argument("--json", action="store_true")
    _stack_options(bench)

    robots = sub.add_parser("robots", help="list the shipped robots")
    robots.add_argument("--json", action="store_true")
    tasks = sub.add_parser("tasks", help="list the stack file's keys and types (tasks, trajectories, contacts, "
                           "joint spaces) with their parameters, units and defaults, and the shipped stacks")
    tasks.add_argument("--json", action="store_true")

    experiment = sub.add_parser("experiment", help="reproduce an experiment of the paper or run one on a shipped "
                                "stack: " + "; ".join(f"{k}: {v[1]}" for k, v in EXPERIMENTS.items()),
                                add_help=False)
    experiment.add_argument("name", choices=EXPERIMENTS, help="the experiment ('wbc experiment NAME --help')")
    experiment.add_argument("args", nargs=argparse.REMAINDER, help="its options")

    view = sub.add_parser("view", help="serve the 3D replay of saved logs (CSV or NPZ; the first drawn solid, the "
                          "others as ghosts) on loopback, until Ctrl-C")
    view.add_argument("logs", nargs="+", type=Path, metavar="LOG", help="a log of 'wbc run --log' (.csv or .npz)")
    view.add_argument("--port", type=int, default=8000, help="the port (default 8000; 0: any free port)")
    view.add_argument("--host", default="127.0.0.1", help="the address to listen on (default 127.0.0.1, loopback)")
    view.add_argument("--robot", help="the robot (default: the log's own, which a CSV log does not keep)")
    # wbc.sweep.cli parses its own options: '+' as the prefix lets '--resume', '--help', ... through to it
    sweep = sub.add_parser("sweep", help="run a sweep file's grid of closed-loop runs (local processes or Ray) into "
                           "one table; 'wbc sweep report DIR' plots it ('wbc sweep --help')", add_help=False,
                           prefix_chars="+")
    sweep.add_argument("args", nargs=argparse.REMAINDER, help="a sweep file and options, or 'report DIR'")
    from wbc.service import commands as service

    service.add_serve_arguments(sub.add_parser(
        "serve", help="serve a stack over ZeroMQ at the client's rate (docs/protocol.md): wbc serve STACK "
        "[--bind ADDR] [--telemetry ADDR] [--deadline-us N] [--watchdog-ms N] [--log FILE]"))
    service.add_replay_arguments(sub.add_parser(
        "replay", help="rerun a session logged by wbc serve --log offline and check its torques bit for bit (the "
        "3D replay of a run is 'wbc view')"))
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
    except BrokenPipeError:  # the reader left (wbc robots | head): no traceback, and none at exit either
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return EXIT_BROKEN_PIPE
    except KeyboardInterrupt:  # Ctrl-C outside a closed loop (a run's own turns into RunFailed, its ticks kept)
        print(f"wbc {args.command}: interrupted (Ctrl-C)", file=sys.stderr)
        return EXIT_FAILED


def _emit(args: argparse.Namespace, data: dict[str, Any], text: list[str]) -> None:
    if getattr(args, "json", False):
        print(json.dumps(data, indent=2, default=float))
    else:
        print("\n".join(text))


def _load(args: argparse.Namespace) -> Controller:
    """The stack of ``args.stack`` with the command line's overrides."""
    overrides = {key: getattr(args, key) for key in ("metric", "cascade", "solver", "rate")
                 if getattr(args, key, None) is not None}
    return config.load_stack(args.stack, overrides=overrides)


def _simulation(ctrl: Controller) -> Simulation:
    """The stack file's ``simulation`` key (the defaults when it has none)."""
    return ctrl.simulation if isinstance(ctrl.simulation, Simulation) else Simulation()


def _plant_name(args: argparse.Namespace, ctrl: Controller) -> str:
    """``--plant``, or the stack file's plant (its ``simulation`` key), or the default for the robot
    (:func:`wbc.sim.default_plant`); a floating base on pinocchio is refused (it has no floor)."""
    name: str | None = getattr(args, "plant", None)
    if ctrl.robot.floating_base and name == "pinocchio":
        raise ConfigurationError(f"plant 'pinocchio' cannot carry the floating-base robot {ctrl.robot.name} (its "
                                 "ABA has no floor: the robot would free-fall); valid plants for it are: 'mujoco'")
    return _simulation(ctrl).plant_name(ctrl.robot, name)


def _limits_text(ctrl: Controller) -> list[str]:
    """What ``limits`` does for this controller: the torque bound and the joints whose range and speed are kept."""
    from wbc.joint_limits import JointLimits

    robot = ctrl.robot
    torque = ("on: |u| <= the URDF effort limit (" + _span(robot.effort_limit, "N m") + ")" if ctrl.torque_limits
              else "off (a command past the URDF effort limit is warned of once per run)")
    lines = [f"  torque limits {torque}" if robot.muscles is None else
             f"  muscle forces 0 <= f <= f_max ({_span(robot.effort_limit, 'N')}), always"]
    bounded = JointLimits.of(robot) if ctrl.joint_limits else None
    if not ctrl.joint_limits:
        lines.append("  joint limits off (the joints may leave their URDF ranges)")
    elif bounded is None:
        lines.append("  joint limits on, but no joint of the URDF has both a range and a velocity limit")
    else:
        lines.append(f"  joint limits on: position and velocity of {bounded.v.size} of {robot.nj} joints, as bounds "
                     f"on each tick's qdd (velocity {_span(bounded.v_max, 'rad/s')}, braking a_max "
                     f"{_span(bounded.a_max, 'rad/s^2')}; wbc.joint_limits)")
    return lines


def _span(values: np.ndarray[Any, Any], unit: str) -> str:
    """``10 rad/s^2`` or ``2.6-3.0 rad/s`` of the finite values."""
    finite = values[np.isfinite(values)]
    if not finite.size:
        return "none"
    low, high = float(finite.min()), float(finite.max())
    return f"{low:.3g} {unit}" if math.isclose(low, high) else f"{low:.3g}-{high:.3g} {unit}"


def _joint_space_text(ctrl: Controller) -> str:
    """The joint-space command and its settings (a vector shown by its size, or as ``rest``)."""
    command = ctrl.joint_space
    if command is None:
        return "  joint space: none (u1 = 0" + (", plus C + G compensation)" if ctrl.compensate else ")")
    settings = []
    for key, value in command.to_spec().items():
        if key == "type":
            continue
        if isinstance(value, list):
            rest = np.asarray(value, dtype=float)
            q_rest = ctrl.robot.q_rest
            value = "rest" if rest.shape == q_rest.shape and np.allclose(rest, q_rest) else f"{rest.size} numbers"
        settings.append(f"{key} {value:g}" if isinstance(value, float) else f"{key} {value}")
    text = ", ".join(settings)
    return (f"  joint space: {command.type_name}{f' ({text})' if text else ''} on the {ctrl.robot.nj} actuated joints"
            f"{', with C + G compensation' if ctrl.compensate else ''}")


def cmd_validate(args: argparse.Namespace) -> int:
    ctrl = config.load_stack(args.stack)
    levels = sorted({e.level for e in ctrl.entries})
    robot = ctrl.robot
    base = (f"floating base: {robot.nv} DOF = 6 of the base + {robot.nu} joints" if robot.floating_base
            else f"fixed base, {robot.nv} DOF")
    print(f"ok: {args.stack}: robot {robot.name} ({base}), metric {ctrl.metric.name}, "
          f"solver {ctrl.solver}, cascade {ctrl.cascade}, {ctrl.rate:g} Hz, {len(levels)} level(s), "
          f"{len(ctrl.entries)} task(s)")
    print("\n".join(_limits_text(ctrl)))
    print(_joint_space_text(ctrl))
    if robot.muscles is not None:
        print(f"  actuation: {robot.muscles.count} muscles ({', '.join(robot.muscles.names)}), command = muscle forces "
              f"[N], 0 <= f <= f_max, tone {ctrl.tone.tolist()} N")
    simulation = _simulation(ctrl)
    if ctrl.simulation is not None:
        print(f"  simulation: plant {simulation.plant_name(robot)}, options {simulation.options or 'none'}, "
              f"{len(simulation.pushes)} push(es)")
    if ctrl.sensed_frames:
        print(f"  reads the external wrench (f_ext) at: {', '.join(ctrl.sensed_frames)}")
    for name, contact in ctrl.contacts.items():
        print(f"  contact {name}: {contact.type_name} on {contact.frame}, mu {contact.mu:g}, "
              f"f_z in [{contact.f_min:g}, {contact.f_max:g}] N")
    for entry in ctrl.entries:
        state = "" if entry.enabled else " (disabled)"
        rows = getattr(entry.task, "dim", None)
        size = f"{rows} row{'' if rows == 1 else 's'}, " if rows is not None else ""
        print(f"  level {levels.index(entry.level)}: {entry.name} ({entry.task.type_name}, {size}"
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


def _parameters_text(parameters: Sequence[Param]) -> str:
    return ", ".join(p.describe() for p in parameters) or "-"


def cmd_tasks(args: argparse.Namespace) -> int:
    registries: list[tuple[str, Registry, str]] = [
        ("tasks", TASKS, "task types (each also takes: " + ", ".join(config.ENTRY_KEYS) + ")"),
        ("trajectories", TRAJECTORIES, "trajectory types (a target may also be a plain vector, or 'initial' / 'rest')"),
        ("contacts", CONTACTS, "contact types (each also takes: name)"),
        ("joint_space", JOINT_SPACES, "joint_space types (each also takes: compensate, default true)"),
        ("surfaces", SURFACES, "surface types (a hybrid_force task's surface)"),
    ]
    data: dict[str, Any] = {"top-level keys": [{"name": p.name, "kind": p.kind, "unit": p.unit,
                                                "default": None if p.required else p.default}
                                               for p in config.TOP_PARAMETERS],
                            "entry keys": list(config.ENTRY_KEYS)}
    text = ["top-level keys of a stack file:"]
    text += [f"  {p.describe()}" for p in config.TOP_PARAMETERS]
    for key, registry, title in registries:
        data[key] = registry.describe()
        text.append(title + ":")
        for name, cls in registry.items():
            unit = getattr(cls, "unit", "")
            text.append(f"  {name:<20} {cls.__name__}: {cls.summary}" + (f" (error in {unit})" if unit else ""))
            text.append(f"  {'':<20}   {_parameters_text(cls.parameters)}")
        if registry is TRAJECTORIES:
            data["rotation targets"] = ROTATION_TARGETS
            text.append(f"  {'(rotations)':<20} ConstantRotation: {ROTATION_TARGETS}")
    data["stacks"] = config.shipped_stacks()
    text += ["shipped stacks (wbc run NAME):", "  " + ", ".join(config.shipped_stacks())]
    _emit(args, data, text)
    return EXIT_OK


class Run(NamedTuple):
    """A closed loop as the commands see it: its record, why it ended early (None: it ran to the end), and the
    warnings it gave (:class:`~wbc.errors.EffortLimitWarning`), one line each."""

    record: Any
    failure: str | None
    warnings: list[str]
    ended: str | None = None
    """a run that ended early: why and when, in a few words (``diverged at t = 0.3 s``)"""


def _run(ctrl: Controller, plant_name: str, duration: float, log: Path | None, progress: bool, **options: Any) -> Run:
    """A closed loop of ``ctrl`` on a fresh plant, from ``q_rest`` (a floating base on its feet). A run that ends
    early (diverged, fell, Ctrl-C) keeps the ticks done: its record, saved to ``log``."""
    from wbc.sim import RunFailure, run_closed_loop

    simulation = _simulation(ctrl)  # the stack file's plant options (for its own plant) and pushes
    plant = simulation.make_plant(ctrl.robot, 1.0 / ctrl.rate, plant_name)
    options.setdefault("events", simulation.events())
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("ignore", FallbackWarning)  # counted in the statuses instead
        warnings.simplefilter("always", EffortLimitWarning)
        ended = None
        try:
            record, failure = run_closed_loop(ctrl, plant, duration, ctrl.robot.standing_start(), progress=progress,
                                              log_path=log, **options), None
        except RunFailure as exc:
            record, failure, ended = exc.record, str(exc), f"ended early: {exc.reason.value} at t = {exc.t:.4g} s"
    notes = [str(w.message).removeprefix("wbc: ") for w in caught if issubclass(w.category, EffortLimitWarning)]
    for w in caught:  # anything else, as Python would have shown it
        if not issubclass(w.category, EffortLimitWarning):
            warnings.showwarning(w.message, w.category, w.filename, w.lineno)
    return Run(record, failure, notes, ended)


def cmd_run(args: argparse.Namespace) -> int:
    ctrl = _load(args)
    plant = _plant_name(args, ctrl)
    meta = {"stack": str(args.stack), "plant": plant}
    record, failure, notes, ended = _run(ctrl, plant, args.duration, args.log, not args.json, meta=meta)
    summary: dict[str, Any] = record.figures()
    summary.update(plant=plant, metric=ctrl.metric.name, cascade=ctrl.cascade, solver=ctrl.solver, rate=ctrl.rate,
                   failure=failure, warnings=notes)
    if args.plot and len(record):
        from wbc.plots import plot_record

        plot_record(record, args.plot, ctrl.robot, note=ended)
    text = [f"{args.stack} on {plant}: {summary['ticks']} ticks, {summary['ticks'] / ctrl.rate:g} s of "
            f"{args.duration:g} s (metric {ctrl.metric.name}, cascade {ctrl.cascade}, solver {ctrl.solver}, "
            f"{ctrl.rate:g} Hz)"]
    for name, rms in summary["rms_error"].items():
        unit = record.units.get(name, "")
        text.append(f"  {name:<24} RMS error " + ("n/a (never measured: disabled, or its contact was never in force)"
                                                  if rms is None else f"{rms:.4g} {unit}"))
    if summary["ticks"] and summary["torque_peak"] is not None:
        joint = summary["torque_peak_joint"]
        if ctrl.robot.muscles is not None:  # the command is muscle forces [N], within [0, f_max] by the QP
            text.append(f"  muscle force peak |u| {summary['torque_peak']:.4g} N ({joint})")
        else:
            limit = float(ctrl.robot.effort_limit[record.joint_names.index(joint)])
            beyond = summary["torque_peak"] > effort_margin(limit)
            past = f", past its effort limit {limit:.4g} N m" if beyond else ""
            text.append(f"  torque peak |u| {summary['torque_peak']:.4g} N m (joint {joint}{past})")
    if summary["ticks"]:
        text += [f"  tick time median {summary['tick_median_us']:.1f} µs, p99 {summary['tick_p99_us']:.1f} µs",
                 "  status: " + ", ".join(f"{k}={v}" for k, v in summary["status"].items())]
    if summary["status"].get(TickStatus.LEAST_SQUARES.value):
        text.append("  " + LEAST_SQUARES_NOTE)
    text += [f"  warning: {note}" for note in notes]
    if args.plot and len(record):
        text.append(f"  plot: {args.plot}")
    if args.html and len(record):
        from wbc.replay import write_replay

        write_replay(record, ctrl.robot, args.html, label=str(args.stack))
        text.append(f"  replay: {args.html} ({args.html.stat().st_size / 1e6:.1f} MB)")
    if args.log:
        text.append(f"  log: {args.log}")
    _emit(args, summary, text)
    if failure:
        raise RunFailed(failure)
    if summary["status"].get(TickStatus.FALLBACK.value):
        raise RunFailed(f"{summary['status'][TickStatus.FALLBACK.value]} tick(s) fell back to the safety command")
    return EXIT_OK


def cmd_bench(args: argparse.Namespace) -> int:
    """``rounds`` closed loops of ``200 + ticks`` ticks, each with a fresh controller; the tick times after the
    warm-up, per round, and their spread."""
    rounds = []
    for _ in range(args.rounds):
        ctrl = _load(args)
        record, failure, *_ = _run(ctrl, _plant_name(args, ctrl), (200 + args.ticks) / ctrl.rate, None, False)
        if failure:
            raise RunFailed(f"the benchmark's closed loop ended early: {failure}")
        us = record.tick_us[200:]
        rounds.append({"median_us": float(np.median(us)), "p99_us": float(np.percentile(us, 99)),
                       "max_us": float(np.max(us)), "status": record.status_counts()})
    medians, p99s = [r["median_us"] for r in rounds], [r["p99_us"] for r in rounds]
    data = {"stack": args.stack, "solver": ctrl.solver, "ticks": args.ticks, "rounds": rounds,
            "median_us": float(np.median(medians)), "p99_us": float(np.median(p99s))}
    text = [f"{args.stack}: {ctrl.solver}, {args.rounds} round(s) of {args.ticks} ticks after 200 of warm-up "
            f"(closed loop; this machine's speed can drift between runs)"]
    text += [f"  round {i + 1}: median {r['median_us']:.1f} µs, p99 {r['p99_us']:.1f} µs, max {r['max_us']:.0f} µs"
             for i, r in enumerate(rounds)]
    text.append(f"  median {data['median_us']:.1f} µs (rounds {min(medians):.1f}-{max(medians):.1f}), "
                f"p99 {data['p99_us']:.1f} µs (rounds {min(p99s):.1f}-{max(p99s):.1f})")
    _emit(args, data, text)
    return EXIT_OK


def _breaks_a_bound(problem: Any, cascade: str) -> bool:
    """The closed form of the tick's hierarchy breaks one of its inequalities (torque, joint or contact limits)
    by more than :data:`~wbc.tolerances.FEASIBILITY` of ``1 + |C_i| |x|``: the QP had to differ from it."""
    from wbc.oracle import hierarchy_closed_form

    h = problem.hierarchy
    if h.inequality is None:
        return False
    eq = None if h.equality is None else (h.equality.E, h.equality.e)
    x = hierarchy_closed_form(h.cost, h.reference, eq, h.levels, cascade)
    C, lo, hi = h.inequality
    slack = FEASIBILITY * (1.0 + np.linalg.norm(C, axis=1) * float(np.linalg.norm(x)))
    cx = C @ x
    return bool(np.any(cx < lo - slack) or np.any(cx > hi + slack))


def cmd_compare(args: argparse.Namespace) -> int:
    """Closed loop on the QP; at every tick also the oracle, on the same state. The ticks where the closed form
    breaks a bound of the tick (which it cannot express) are counted apart: there the QP must differ."""
    from wbc.sim import Tick

    ctrl = _load(args)
    if ctrl.solver == "oracle":
        raise RunFailed("the stack's solver is already 'oracle'; set a QP solver to compare")
    gaps: dict[str, list[float]] = {"free": [0.0, 0.0, 0], "bound": [0.0, 0.0, 0]}  # largest gap, its t, ticks

    def against_oracle(tick: Tick) -> None:
        if tick.result.status in (TickStatus.FALLBACK, TickStatus.DEADLINE):
            return
        robot = ctrl.robot
        f_ext = {frame: tick.problem.terms.wrenches[robot.frame_id(frame)] for frame in ctrl.sensed_frames
                 if robot.frame_id(frame) in tick.problem.terms.wrenches}  # what the tick measured
        u, u_ref = tick.result.u, ctrl.oracle(tick.q, tick.qd, tick.t, f_ext)
        gap = float(np.max(np.abs(u - u_ref)) / max(1.0, float(np.max(np.abs(u_ref)))))
        kind = gaps["bound" if _breaks_a_bound(tick.problem, ctrl.cascade) else "free"]
        kind[2] += 1
        if gap > kind[0]:
            kind[0], kind[1] = gap, tick.t

    record, failure, *_ = _run(ctrl, _plant_name(args, ctrl), args.duration, None, False, observers=[against_oracle])
    if failure:
        raise RunFailed(failure)
    (gap, at, free), (bound_gap, bound_at, bound) = gaps["free"], gaps["bound"]
    data_out = {"stack": args.stack, "ticks": len(record), "max_relative_gap": gap, "at_t": at,
                "ticks_compared": int(free), "ticks_with_active_limits": int(bound),
                "max_relative_gap_at_limits": bound_gap if bound else None}
    text = [f"{args.stack}: {ctrl.solver} vs oracle over {int(free)} of {len(record)} ticks: largest "
            f"|u_qp - u_oracle| / max(1, |u_oracle|) = {gap:.3e} at t = {at:.3f} s"]
    if bound:
        limits = ("a muscle's 0 <= f <= f_max or a joint limit" if ctrl.robot.muscles is not None
                  else "a torque, joint or contact limit")
        text.append(f"  {int(bound)} tick(s) left out, where the closed form breaks {limits} "
                    f"that the QP keeps (largest gap there {bound_gap:.3e}, at t = {bound_at:.3f} s)")
    _emit(args, data_out, text)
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
    """``wbc experiment NAME ARGS``: the experiment's module (imported now, not before) parses its own options."""
    module = importlib.import_module(EXPERIMENTS[args.name][0])
    return int(module.main(list(args.args)))


def cmd_view(args: argparse.Namespace) -> int:
    """``wbc view LOG ...``: the replay of the logs, served at ``http://HOST:PORT/`` until Ctrl-C."""
    from wbc.errors import ConfigurationError
    from wbc.replay import replay_html, run_label
    from wbc.replay.serve import log_robot, make_server, serve_until_interrupted
    from wbc.sim import Record

    if not 0 <= args.port <= 65535:
        raise ConfigurationError(f"--port must be in 0 .. 65535, got {args.port}")
    missing = [str(p) for p in args.logs if not p.is_file()]
    if missing:
        raise ConfigurationError(f"no such log file: {', '.join(missing)}")
    records = [Record.load(p) for p in args.logs]
    robot = log_robot(records[0], args.robot)
    runs = [(f"{run_label(r)} ({p.name})", r) for p, r in zip(args.logs, records, strict=True)]
    page = replay_html(runs, robot, title=f"{args.logs[0].name} on {robot.name}")
    try:
        server = make_server(page, args.host, args.port)
    except OSError as exc:
        raise ConfigurationError(f"cannot listen on {args.host}:{args.port}: {exc}") from None
    host, port = str(server.server_address[0]), int(server.server_address[1])
    print(f"wbc view: the replay of {', '.join(str(p) for p in args.logs)} is at http://{host}:{port}/ "
          "(Ctrl-C to stop)", flush=True)
    serve_until_interrupted(server)
    return EXIT_OK


def cmd_sweep(args: argparse.Namespace) -> int:
    """``wbc sweep ARGS``: wbc.sweep.cli (imported now, not before) parses its own options."""
    from wbc.sweep.cli import main as sweep_main

    return sweep_main(args.args)


COMMANDS = {"run": cmd_run, "validate": cmd_validate, "compare": cmd_compare, "bench": cmd_bench,
            "robots": cmd_robots, "tasks": cmd_tasks, "experiment": cmd_experiment, "view": cmd_view,
            "sweep": cmd_sweep, "serve": cmd_serve, "replay": cmd_replay}


if __name__ == "__main__":
    raise SystemExit(main())
