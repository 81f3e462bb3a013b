"""A MuJoCo plant driven at 1 kHz through the control service, in a process apart from the controller.

For each case this script starts ``wbc serve STACK`` in a process of its own (ipc://, telemetry on,
a session log), simulates the robot in MuJoCo in *this* process, and closes the loop through a
``wbc.Client``: every tick it sends the plant's state and steps the plant with the command it gets
back, paced by absolute deadlines (tick ``k`` starts at ``start + k dt``, so a late tick does not
shift the ones after it). Midway it retargets a task with ``set_target``:

- ``panda``: ``panda_eight_M-1``, the hand on the figure eight; at half time the hand leaves the
  eight for a point 5 cm lower, by a minimum-jerk move of 1 s from where the eight was;
- ``talos``: ``talos_balance`` (Example 2: balance > 5 cm CoM sway > posture); at half time the CoM
  height target comes down 3 cm by a minimum-jerk move of 1 s, while the sway goes on.

It prints what happened: the tick and wall times, the statuses, the round trips and late replies,
the retarget's ack (the seq from which it applied), the tracking before and after, telemetry seen.

Run:  python examples/serve_mujoco.py [--duration 8] [--only panda|talos] [--replay]
"""

from __future__ import annotations

import argparse
import os
import re
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np

import wbc
from wbc.service import TelemetrySubscriber
from wbc.sim import make_plant
from wbc.trajectories import FigureEight, MinimumJerk

CASES = {"panda": "panda_eight_M-1", "talos": "talos_balance"}


def start_server(stack: str, folder: Path, log: Path) -> tuple[subprocess.Popen[str], str, str]:
    """``wbc serve STACK`` in its own process; its endpoints once it listens."""
    proc = subprocess.Popen([sys.executable, "-m", "wbc.cli", "serve", stack, "--bind", f"ipc://{folder}/wbc.ipc",
                             "--telemetry", f"ipc://{folder}/telemetry.ipc", "--log", str(log)],
                            stdout=subprocess.PIPE, text=True)
    assert proc.stdout is not None
    line = proc.stdout.readline()
    match = re.search(r" on (\S+); telemetry (\S+);", line)
    if match is None:
        proc.kill()
        raise SystemExit(f"wbc serve did not start: {line!r}")
    return proc, match[1], match[2]


class Retarget:
    """The midway retarget of a case: which task, the new target at ``t`` [s], and what to watch."""

    def __init__(self, case: str, client: wbc.Client, robot: wbc.Robot, t: float) -> None:
        self.case, self.robot, self.t = case, robot, t
        stack = client.get_stack()["stack"]
        spec = stack["stack"][0][0]
        if case == "panda":  # the hand leaves the eight where it is at t, for a point 5 cm lower
            self.task, self.frame = "hand", robot.frame_id(spec["frame"])
            eight = spec["target"]
            self.before = FigureEight(eight["center"], eight["width"], eight["height"], eight["period"], eight["plane"])
            self.goal = np.asarray(eight["center"]) - np.array([0.0, 0.0, 0.05])
        else:  # the CoM height target comes down 3 cm
            self.task = "com_height"
            start = np.asarray(spec["target"])
            self.before_height = float(start[2])
            self.goal = start - np.array([0.0, 0.0, 0.03])
        start_point = self.before.sample(t).position if case == "panda" else self.goal + np.array([0.0, 0.0, 0.03])
        self.after = MinimumJerk(start_point, self.goal, 1.0, t0=t)
        self.spec = {"type": "minimum_jerk", "start": start_point.tolist(), "goal": self.goal.tolist(),
                     "duration": 1.0, "t0": t}

    def error(self, q: np.ndarray, qd: np.ndarray, t: float) -> float:
        """Panda: the hand's distance to its reference [m]; Talos: the CoM height error [m]."""
        terms = self.robot.terms(q, qd)
        if self.case == "panda":
            reference = (self.before if t < self.t else self.after).sample(t).position
            return float(np.linalg.norm(terms.frame_placement(self.frame).translation - reference))
        reference = self.before_height if t < self.t else float(self.after.sample(t).position[2])
        return abs(float(terms.com()[2]) - reference)


def run_case(case: str, duration: float, out: Path, replay: bool) -> bool:
    stack = CASES[case]
    folder = Path(tempfile.mkdtemp(prefix="wbc-"))
    log = out / f"serve_{case}.wbclog"
    server, endpoint, telemetry_address = start_server(stack, folder, log)
    telemetry = TelemetrySubscriber(telemetry_address)
    try:
        with wbc.Client(endpoint, timeout=2.0) as client:
            info = client.hello()
            dt = float(info["dt"])
            robot = wbc.load_robot(info["robot"]["name"])
            plant = make_plant("mujoco", robot, dt=dt)
            q0 = robot.standing_start()
            plant.reset(q0, np.zeros(robot.nv))
            q, qd = q0, np.zeros(robot.nv)
            n = round(duration / dt)
            k_retarget = n // 2
            retarget = Retarget(case, client, robot, k_retarget * dt)
            print(f"{case}: {stack} served by process {server.pid} on {endpoint}; MuJoCo here (process "
                  f"{os.getpid()}), {n} ticks at {1 / dt:g} Hz")
            client.reset()
            rtt, statuses, messages = np.empty(n), {}, []
            states = np.empty((n, robot.nq + robot.nv))  # the tracking is computed after the run
            late = 0
            ack: Any = None
            fell_at = None
            start = time.perf_counter()
            for k in range(n):
                tick_start = start + k * dt
                wait = tick_start - time.perf_counter()
                if wait > 0:
                    time.sleep(wait)
                if k == k_retarget:
                    ack = client.set_target(retarget.task, retarget.spec)
                cmd = client.step(q, qd, k * dt)
                if time.perf_counter() > tick_start + dt:
                    late += 1  # the command came after this tick's period was over
                rtt[k] = cmd.rtt_us
                statuses[cmd.status] = statuses.get(cmd.status, 0) + 1
                states[k, : robot.nq], states[k, robot.nq :] = q, qd
                q, qd = plant.step(cmd.u)
                while (message := telemetry.receive(0.0)) is not None:
                    messages.append(message)
                if robot.floating_base and q0[2] - q[2] > 0.1:
                    fell_at = k * dt
                    n = k + 1
                    break
            wall = time.perf_counter() - start
            status = client.status()
    finally:
        telemetry.close()
        server.send_signal(2)
        server.wait(timeout=30)
    rtt = rtt[:n]
    errors = np.array([retarget.error(x[: robot.nq], x[robot.nq :], k * dt) for k, x in enumerate(states[:n])])
    half = min(k_retarget, n)
    settle = min(n, k_retarget + round(1.5 / dt))  # after the 1 s move and 0.5 s more
    unit = "hand distance to its reference" if case == "panda" else "CoM height error"
    print(f"  {n} ticks in {wall:.2f} s wall ({n * dt / wall:.2f} x real time); statuses: "
          + ", ".join(f"{s} {c}" for s, c in sorted(statuses.items())))
    print(f"  round trip median {np.median(rtt):.0f} us, p99 {np.percentile(rtt, 99):.0f} us, max {rtt.max():.0f} us; "
          f"{late} replies after their tick's 1 ms; server: {status['deadline_misses']} deadline misses, solve "
          f"median {status['solve_us']['p50']:.0f} us (last {min(n, 1000)} ticks)")
    if ack is not None:
        print(f"  retarget {retarget.task} at t = {retarget.t:.3f} s: ack effective_seq {ack.effective_seq}, "
              f"stack epoch {ack.stack_epoch} (minimum jerk to {np.round(retarget.goal, 3).tolist()} in 1 s)")
    print(f"  {unit}: RMS {np.sqrt(np.mean(errors[:half] ** 2)) * 1e3:.2f} mm before the retarget, "
          f"{np.sqrt(np.mean(errors[half:settle] ** 2)) * 1e3:.2f} mm during the move, "
          f"{errors[-1] * 1e3:.2f} mm at the end")
    if messages:
        last = messages[-1]
        task_errors = ", ".join(f"{k} {v:.2e}" for k, v in last["task_errors"].items())
        print(f"  telemetry: {len(messages)} messages ({len(messages) / wall:.0f} Hz); the last: state "
              f"{last['state']}, {last['ticks']} ticks, task errors {task_errors}")
    if fell_at is not None:
        print(f"  FELL at t = {fell_at:.2f} s")
    print(f"  log: {log} (wbc replay {log})")
    if replay:
        out_replay = subprocess.run([sys.executable, "-m", "wbc.cli", "replay", str(log)], capture_output=True,
                                    text=True)
        print("  " + out_replay.stdout.strip().replace("\n", "\n  "))
    return fell_at is None and not statuses.get("fallback")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--duration", type=float, default=8.0, help="simulated time per case [s] (default 8)")
    parser.add_argument("--only", choices=sorted(CASES), help="run one case")
    parser.add_argument("--out", type=Path, default=Path("out"), help="folder of the session logs")
    parser.add_argument("--replay", action="store_true", help="check each log with wbc replay afterwards")
    args = parser.parse_args()
    args.out.mkdir(parents=True, exist_ok=True)
    ok = all([run_case(case, args.duration, args.out, args.replay) for case in ([args.only] if args.only else CASES)])
    raise SystemExit(0 if ok else 1)


if __name__ == "__main__":
    main()
