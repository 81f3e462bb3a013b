"""``wbc serve`` and ``wbc replay``: their arguments and what they run (registered by :mod:`wbc.cli`)."""

from __future__ import annotations

import argparse
import gc
import json
import os
import sys
from pathlib import Path

from wbc.arguments import positive, whole
from wbc.errors import ConfigurationError


def set_realtime(priority: int) -> None:
    """Run this process under ``SCHED_FIFO`` at ``priority`` (threads made afterwards, as ZeroMQ's I/O
    thread, inherit it); :class:`ConfigurationError` saying why if the system refuses."""
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))
    except (PermissionError, OSError) as exc:
        raise ConfigurationError(f"--realtime {priority}: the system refused SCHED_FIFO ({exc.strerror}); it needs "
                                 "root, CAP_SYS_NICE or an rtprio limit (ulimit -r); run without --realtime") from None


def add_serve_arguments(parser: argparse.ArgumentParser) -> None:
    from wbc.service.server import DEFAULT_BIND, DEFAULT_TELEMETRY_HZ, DEFAULT_WATCHDOG_MS

    parser.add_argument("stack", help="a stack YAML file, or the name of a shipped stack (see 'wbc tasks')")
    parser.add_argument("--bind", default=DEFAULT_BIND, help=f"the ROUTER endpoint (default {DEFAULT_BIND}; "
                        "tcp://127.0.0.1:* picks a free port; ipc://PATH); non-loopback needs --allow-remote")
    parser.add_argument("--telemetry", metavar="ADDR", help="a PUB endpoint for telemetry (e.g. tcp://127.0.0.1:5556)")
    parser.add_argument("--telemetry-hz", type=positive("Hz"), default=DEFAULT_TELEMETRY_HZ,
                        help=f"telemetry rate, 1-100 Hz (default {DEFAULT_TELEMETRY_HZ:g})")
    parser.add_argument("--deadline-us", type=positive("microseconds"), metavar="N",
                        help="per-tick budget: a reply not ready within N us is the hold command, status 'deadline' "
                        "(default: the stack file's deadline_us, else none: misses are then counted against the "
                        "stack's period)")
    parser.add_argument("--watchdog-ms", type=positive("milliseconds"), default=DEFAULT_WATCHDOG_MS,
                        metavar="N", help=f"idle after N ms without a step, until a reset (default "
                        f"{DEFAULT_WATCHDOG_MS:g})")
    parser.add_argument("--log", type=Path, metavar="FILE", help="log every state in and every command and "
                        "operation out (wbc replay FILE reruns it)")
    parser.add_argument("--realtime", type=whole(1, 99, "a SCHED_FIFO priority"), metavar="PRIORITY",
                        help="run the server under SCHED_FIFO at this priority (1-99; needs root, CAP_SYS_NICE or "
                        "an rtprio limit): woken at once, not after other processes' time slices")
    parser.add_argument("--allow-remote", action="store_true", help="allow a non-loopback --bind (needs CURVE keys)")
    parser.add_argument("--curve-secret", type=Path, metavar="FILE", help="the server's CURVE secret key file "
                        "(*.key_secret, made by zmq.auth.create_certificates)")
    parser.add_argument("--curve-clients", type=Path, metavar="DIR", help="a folder of the accepted clients' public "
                        "key files (*.key)")


def add_replay_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("log", type=Path, help="a log written by wbc serve --log FILE")
    parser.add_argument("--json", action="store_true", help="print the report as JSON")


def serve(args: argparse.Namespace) -> int:
    """Run the service until SIGINT or SIGTERM; exit 0 (2 for bad input, before anything is bound)."""
    from wbc.qp.backends import proxsuite_build, use_portable_proxsuite
    from wbc.service.operations import Session
    from wbc.service.security import CurveServerKeys, check_bind
    from wbc.service.server import Server

    if not use_portable_proxsuite():  # a replay must solve as the server did, bit for bit
        print(f"wbc serve: warning: proxsuite's {proxsuite_build()} is loaded, not its portable build: a replay "
              "may differ in the last bits", file=sys.stderr)

    curve = None
    if args.realtime is not None:
        set_realtime(args.realtime)  # before ZeroMQ starts its I/O thread, which inherits it
    if (args.curve_secret is None) != (args.curve_clients is None):
        raise ConfigurationError("CURVE needs both --curve-secret FILE and --curve-clients DIR")
    if args.curve_secret is not None:
        curve = CurveServerKeys.load(args.curve_secret, args.curve_clients)
    check_bind(args.bind, args.allow_remote, curve, "--bind")  # before the stack is built: fail fast
    if args.telemetry is not None:
        check_bind(args.telemetry, args.allow_remote, curve, "--telemetry")
    deadline_us = args.deadline_us
    session = Session.from_stack(args.stack, None if deadline_us is None else deadline_us * 1e-6)
    server = Server(session, args.bind, telemetry=args.telemetry, telemetry_hz=args.telemetry_hz,
                    deadline_us=deadline_us, watchdog_ms=args.watchdog_ms, log=args.log,
                    allow_remote=args.allow_remote, curve=curve)
    robot = session.ctrl.robot
    budget = "none" if server.deadline is None else f"{server.deadline * 1e6:g} us"
    print(f"wbc serve: {args.stack} ({robot.name}, {robot.nv} DOF, {session.ctrl.rate:g} Hz) on {server.endpoint}"
          f"{' (CURVE)' if curve else ''}; telemetry {server.telemetry_endpoint or 'off'}; watchdog "
          f"{args.watchdog_ms:g} ms; deadline {budget}; log {args.log or 'off'}"
          f"{f'; SCHED_FIFO {args.realtime}' if args.realtime else ''}"
          f"{f'; reads the wrench (f_ext) at {sensed}' if (sensed := ', '.join(session.sensed_frames)) else ''}",
          flush=True)
    gc.collect()
    gc.freeze()  # the stack's objects, built once, are left out of every garbage collection from here on
    try:
        server.serve_forever()
    finally:
        status = server.status()
        server.close()
    print(f"wbc serve: stopped after {status['ticks']} ticks: {status['deadline_misses']} deadline misses and "
          f"{status['fallbacks']} fallbacks (each answered with the hold command), {status['holds']} idle replies "
          f"(the watchdog's hold command), {status['errors']} error replies"
          f"{f', {n} ticks without a wrench the stack reads (zero)' if (n := status['unsensed_ticks']) else ''}",
          flush=True)
    return 0


def replay(args: argparse.Namespace) -> int:
    """Rerun a logged session; exit 0 if every command is equal bit for bit, 1 if not, 2 if no log."""
    from wbc.qp.backends import use_portable_proxsuite
    from wbc.service.log import replay as run

    use_portable_proxsuite()  # the build wbc serve uses (the report notes any difference)
    report = run(args.log)
    if args.json:
        print(json.dumps({"ticks": report.ticks, "holds": report.holds, "operations": report.operations,
                          "refused": report.refused, "late": report.late, "truncated": report.truncated,
                          "equal": report.equal, "largest_difference": report.largest_difference, "note": report.note,
                          "mismatches": [m.__dict__ for m in report.mismatches]}, indent=2))
    else:
        print(f"wbc replay {args.log}: {report.summary()}")
    if not report.equal:
        print(f"wbc replay: failed: {len(report.mismatches)} command(s) differ from the log", file=sys.stderr)
        return 1
    return 0
