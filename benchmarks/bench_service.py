"""Round trips through ``wbc serve`` at 1 kHz over loopback tcp, against the bare ZeroMQ floor.

Usage::

    python benchmarks/bench_service.py [--duration 60] [--only echo --only panda ...] [--json out.json]
                                       [--realtime PRIORITY]

Every case paces its client by absolute deadlines at 1 kHz (tick ``k`` is sent at ``start + k ms``,
sleeping until then, as the floor script does), the server in a process of its own, over
``tcp://127.0.0.1``. The first 100 round trips are warm-up and left out (as the floor does).

``floor``
    ``../shared/anchors/zmq_echo.py`` run as it is, from ``/``: a bare pyzmq ROUTER echoing a msgpack
    header and two 7-vectors to a DEALER (``--anchor PATH`` to point elsewhere).
``echo``
    ``wbc serve``'s own server (decoding, checks, the driver and seq rules, the reply) with the solve
    taken out: its session answers every step with a zero command. The service's transport.
``panda``
    ``wbc serve panda_eight_M-1``, the client closing the loop on pinocchio's ABA (7 DOF).
``talos``
    ``wbc serve talos_balance`` (Example 2), the client closing the loop on MuJoCo (38 DOF).

Columns, in µs: median, p99 and max of the round trip (client send to reply); ``> 1 ms``: round trips
over the period (the deadline misses of a 1 kHz loop); ``behind``: replies that came after their
tick's slot in the absolute schedule had ended (a loop that falls behind, e.g. after one slow tick
or because its ticks take more than 1 ms, stays behind until it has caught up: every tick then
counts); ``srv miss``: the server's own count of replies not ready within its budget. ``overhead`` is the round
trip minus the in-process tick, ``rtt - solve_us`` with ``solve_us`` the server's time for
``Controller.solve`` on that tick, split into the server's part (``server_us - solve_us``) and the
rest (transport, wake-ups, the client's own code: ``rtt - server_us``). This shared 2-core VM moves
medians by 30 %: compare the cases of one run, not runs.
"""

from __future__ import annotations

import argparse
import gc
import multiprocessing as mp
import re
import socket
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np
import pinocchio as pin

import wbc
from wbc.service.commands import set_realtime
from wbc.service.operations import Session, TickOutcome
from wbc.service.server import Server
from wbc.sim import make_plant

sys.path.insert(0, str(Path(__file__).parent))
from common import environment, write_json

ANCHOR = Path(__file__).resolve().parents[2] / "shared" / "anchors" / "zmq_echo.py"
WARMUP = 100
CASES = ("floor", "echo", "panda", "talos")


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def stats(values: np.ndarray) -> dict[str, float]:
    return {"median": float(np.median(values)), "p99": float(np.percentile(values, 99)), "max": float(values.max())}


# -- the floor ---------------------------------------------------------------------------------------------------

def run_floor(anchor: Path, ticks: int, realtime: int | None) -> dict[str, Any]:
    address = f"tcp://127.0.0.1:{free_port()}"
    prefix = [] if realtime is None else ["chrt", "-f", str(realtime)]  # the script as it is, under SCHED_FIFO
    out = subprocess.run([*prefix, sys.executable, str(anchor), str(ticks), "sleep", address], cwd="/",
                         capture_output=True, text=True, timeout=ticks / 100 + 120)
    match = re.search(r"p50 (\d+) us p99 (\d+) us max (\d+) us \(n=(\d+)\)", out.stdout)
    if out.returncode != 0 or match is None:
        raise SystemExit(f"the floor script failed: {out.stdout}{out.stderr}")
    return {"rtt": {"median": float(match[1]), "p99": float(match[2]), "max": float(match[3])}, "n": int(match[4]),
            "line": out.stdout.strip()}


# -- our server ---------------------------------------------------------------------------------------------------

class EchoSession(Session):
    """The service's session with the solve taken out: every step gets a zero command."""

    def tick(self, q: np.ndarray, qd: np.ndarray, t: float, f_ext: Any = None,
             start: float | None = None) -> TickOutcome:
        return TickOutcome(self._zero, "solved", "", 0.0)


def echo_server(address: str, ready: Any, realtime: int | None) -> None:
    if realtime is not None:
        set_realtime(realtime)
    session = EchoSession.from_stack("panda_eight_M-1")
    session._zero = np.zeros(session.ctrl.robot.nu)  # type: ignore[attr-defined]
    server = Server(session, address, watchdog_ms=10_000.0)
    gc.collect()
    gc.freeze()  # as wbc serve does
    ready.set()
    try:
        server.serve_forever()
    finally:
        server.close()


def start_echo(realtime: int | None) -> tuple[Any, str]:
    address = f"tcp://127.0.0.1:{free_port()}"
    ready = mp.Event()
    proc = mp.Process(target=echo_server, args=(address, ready, realtime), daemon=True)
    proc.start()
    if not ready.wait(120):
        raise SystemExit("the echo server did not start")
    return proc, address


def start_serve(stack: str, realtime: int | None) -> tuple[subprocess.Popen[str], str]:
    extra = [] if realtime is None else ["--realtime", str(realtime)]
    proc = subprocess.Popen([sys.executable, "-m", "wbc.cli", "serve", stack, "--bind", "tcp://127.0.0.1:*",
                             "--watchdog-ms", "10000", *extra], stdout=subprocess.PIPE, text=True)
    assert proc.stdout is not None
    match = re.search(r" on (\S+);", proc.stdout.readline())
    if match is None:
        proc.kill()
        raise SystemExit(f"wbc serve {stack} did not start")
    return proc, match[1]


class ArmPlant:
    """Pinocchio's ABA, semi-implicit Euler: the client's plant for the arm cases."""

    def __init__(self, robot: wbc.Robot) -> None:
        self.robot, self.data = robot, robot.model.createData()
        self.q, self.qd = robot.q_rest.copy(), np.zeros(robot.nv)

    def step(self, u: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        self.qd = self.qd + 1e-3 * pin.aba(self.robot.model, self.data, self.q, self.qd, u)
        self.q = pin.integrate(self.robot.model, self.q, 1e-3 * self.qd)
        return self.q, self.qd


def drive(address: str, robot: wbc.Robot, ticks: int, plant: Any, q: np.ndarray, qd: np.ndarray) -> dict[str, Any]:
    """The client at 1 kHz by absolute deadlines: round trips, server times, misses."""
    rtt, solve, server = np.empty(ticks), np.empty(ticks), np.empty(ticks)
    behind = 0
    statuses: dict[str, int] = {}
    with wbc.Client(address, timeout=5.0) as client:
        client.hello()
        client.reset()
        start = time.perf_counter()
        for k in range(ticks):
            due = start + k * 1e-3
            wait = due - time.perf_counter()
            if wait > 0:
                time.sleep(wait)
            cmd = client.step(q, qd, k * 1e-3)
            if time.perf_counter() > due + 1e-3:
                behind += k >= WARMUP
            rtt[k], solve[k], server[k] = cmd.rtt_us, cmd.solve_us, cmd.server_us
            statuses[cmd.status] = statuses.get(cmd.status, 0) + 1
            q, qd = plant.step(cmd.u)
        wall = time.perf_counter() - start
        status = client.status()
    rtt, solve, server = rtt[WARMUP:], solve[WARMUP:], server[WARMUP:]
    return {"n": int(rtt.size), "rtt": stats(rtt), "over_1ms": int(np.sum(rtt > 1000.0)), "behind": behind,
            "server_deadline_misses": status["deadline_misses"], "statuses": statuses,
            "solve": stats(solve), "overhead": stats(rtt - solve), "server_part": stats(server - solve),
            "transport_part": stats(rtt - server), "real_time_factor": ticks * 1e-3 / wall}


def run_case(case: str, ticks: int, realtime: int | None) -> dict[str, Any]:
    if case == "echo":
        proc, address = start_echo(realtime)
        robot = wbc.load_robot("panda")
        try:
            return drive(address, robot, ticks, _Still(robot), robot.q_rest.copy(), np.zeros(robot.nv))
        finally:
            proc.terminate()
            proc.join(30)
    stack = {"panda": "panda_eight_M-1", "talos": "talos_balance"}[case]
    serve, address = start_serve(stack, realtime)
    try:
        robot = wbc.load_robot("panda" if case == "panda" else "talos")
        if case == "panda":
            arm = ArmPlant(robot)
            return drive(address, robot, ticks, arm, arm.q, arm.qd)
        plant = make_plant("mujoco", robot, dt=1e-3)
        q0 = robot.standing_start()
        plant.reset(q0, np.zeros(robot.nv))
        return drive(address, robot, ticks, plant, q0, np.zeros(robot.nv))
    finally:
        serve.send_signal(2)
        serve.wait(30)


class _Still:
    """The echo case's plant: the state does not move (the echo's command is zero anyway)."""

    def __init__(self, robot: wbc.Robot) -> None:
        self.state = (robot.q_rest.copy(), np.zeros(robot.nv))

    def step(self, u: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        return self.state


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--duration", type=float, default=60.0, help="seconds per case at 1 kHz (default 60)")
    parser.add_argument("--only", action="append", choices=CASES, help="run these cases (repeatable)")
    parser.add_argument("--anchor", type=Path, default=ANCHOR, help=f"the floor script (default {ANCHOR})")
    parser.add_argument("--json", type=Path, help="also write every figure to this JSON file")
    parser.add_argument("--realtime", type=int, metavar="PRIORITY", help="run every process under SCHED_FIFO: "
                        "the client, the service's servers (wbc serve --realtime), the floor script (chrt -f)")
    args = parser.parse_args()
    ticks = round(args.duration * 1000) + WARMUP
    if args.realtime is not None:
        set_realtime(args.realtime)  # the client too (the servers set it themselves; the floor runs under chrt)
    results: dict[str, dict[str, Any]] = {}
    for case in args.only or CASES:
        print(f"{case} ...", file=sys.stderr, flush=True)
        if case == "floor":
            if not args.anchor.is_file():
                print(f"  no floor script at {args.anchor}: skipped", file=sys.stderr)
                continue
            results[case] = run_floor(args.anchor, ticks, args.realtime)
        else:
            results[case] = run_case(case, ticks, args.realtime)
    rt = "" if args.realtime is None else f"; every process under SCHED_FIFO {args.realtime}"
    print(f"1 kHz over tcp://127.0.0.1, {args.duration:g} s per case, round trips in us (first {WARMUP} left out){rt}")
    print(f"{'case':<8} {'n':>6} {'median':>7} {'p99':>7} {'max':>7} {'> 1 ms':>7} {'behind':>7} {'srv miss':>8}  "
          "statuses")
    for case, r in results.items():
        rtt = r["rtt"]
        extra = ("" if case == "floor" else
                 f"{r['over_1ms']:>7} {r['behind']:>7} {r['server_deadline_misses']:>8}  "
                 + ", ".join(f"{k} {v}" for k, v in r["statuses"].items())
                 + f"  ({r['real_time_factor']:.2f} x real time)")
        print(f"{case:<8} {r['n']:>6} {rtt['median']:>7.0f} {rtt['p99']:>7.0f} {rtt['max']:>7.0f} {extra}")
    floor = results.get("floor", {}).get("rtt")
    rows = [c for c in ("echo", "panda", "talos") if c in results]
    if rows:
        print("\nservice overhead = round trip - the server's Controller.solve time, per tick (us)")
        print(f"{'case':<8} {'solve med':>9} {'overhead med':>12} {'p99':>7} {'max':>7} {'server part':>11} "
              f"{'rest':>6}" + ("   overhead / floor median" if floor else ""))
        for case in rows:
            r = results[case]
            over = r["overhead"]
            ratio = ""
            if floor:
                ratio = f"   {over['median'] / floor['median']:.2f} (+{over['median'] - floor['median']:.0f} us)"
            parts = f"{r['server_part']['median']:>11.0f} {r['transport_part']['median']:>6.0f}"
            print(f"{case:<8} {r['solve']['median']:>9.0f} {over['median']:>12.0f} {over['p99']:>7.0f} "
                  f"{over['max']:>7.0f} {parts}{ratio}")
    if floor:
        print(f"\nfloor: {results['floor']['line']}")
    write_json(args.json, environment(), **results)


if __name__ == "__main__":
    main()
