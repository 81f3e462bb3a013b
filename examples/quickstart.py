"""Quickstart: the panda tracks a figure-eight with the QP controller, checked against the closed form.

Runs 4 s of closed loop on pinocchio's forward dynamics (ABA, 1 kHz, semi-implicit Euler) through
``wbc.sim.run_closed_loop``, then prints the tracking error (over the whole run, and after the first
second: the robot starts at rest while the hand's target already moves, so the first second holds the
start-up transient), the largest QP-vs-oracle difference and the tick time.
"""

from __future__ import annotations

import numpy as np

import wbc
from wbc.sim import Tick, make_plant, run_closed_loop
from wbc.tasks import FramePosition, RestPosture
from wbc.trajectories import FigureEight

TRANSIENT = 1.0
"""[s] the start-up transient the second RMS leaves out"""


def main() -> None:
    robot = wbc.load_robot("panda")
    ctrl = wbc.Controller(robot, metric="M^-1", solver="proxsuite", cascade="gauss")
    hand = FramePosition("panda_hand", kp=400.0, kd=40.0)
    start = robot.terms(robot.q_rest, np.zeros(robot.nv)).frame_placement(robot.frame_id("panda_hand")).translation
    hand.set_target(FigureEight(start.copy(), width=0.2, height=0.1, period=4.0, plane="yz"))
    ctrl.add_task(hand, level=0, name="hand")
    ctrl.set_joint_space(RestPosture(robot.q_rest, kp=10.0, kd=6.0), compensate=True)  # u1 = u0 + C + G

    gaps: list[float] = []

    def against_oracle(tick: Tick) -> None:  # every 100th tick, the closed form on the same state
        if tick.k % 100 == 0:
            u, u_ref = tick.result.u, ctrl.oracle(tick.q, tick.qd, tick.t)
            gaps.append(float(np.max(np.abs(u - u_ref)) / max(1.0, float(np.max(np.abs(u_ref))))))
        if tick.k % 1000 == 999:
            error = ctrl.task_errors(tick.problem, tick.result, tick.t)["hand"]
            print(f"  t = {tick.t + 1e-3:.0f} s   hand error {error * 1e3:.3f} mm")

    record = run_closed_loop(ctrl, make_plant("pinocchio", robot), 4.0, observers=[against_oracle])
    error = record.error("hand")
    us = record.tick_us[100:]
    print(f"panda, figure-eight 0.2 x 0.1 m in 4 s, metric M^-1, proxsuite, {len(record)} ticks at 1 kHz")
    print(f"  RMS hand error        {np.sqrt(np.mean(np.square(error))) * 1e3:.4f} mm over the whole run, "
          f"{np.sqrt(np.mean(np.square(error[record.t >= TRANSIENT]))) * 1e3:.4f} mm after the first "
          f"{TRANSIENT:g} s (the start from rest)")
    print(f"  max |QP - oracle|/|u| {max(gaps):.2e}")
    print(f"  tick time             median {np.median(us):.1f} us, p99 {np.percentile(us, 99):.1f} us")


if __name__ == "__main__":
    main()
