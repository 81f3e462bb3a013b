"""Quickstart: the panda tracks a figure-eight with the QP controller, checked against the closed form.

Runs 4 s of closed loop on pinocchio's forward dynamics (ABA, 1 kHz, semi-implicit Euler),
then prints the tracking error, the largest QP-vs-oracle difference and the tick time.
"""

from __future__ import annotations

import time

import numpy as np
import pinocchio as pin

import wbc
from wbc.tasks import FramePosition, RestPosture
from wbc.trajectories import FigureEight


def main() -> None:
    robot = wbc.load_robot("panda")
    ctrl = wbc.Controller(robot, metric="M^-1", solver="proxsuite", cascade="gauss")
    hand = FramePosition("panda_hand", kp=400.0, kd=40.0)
    q, qd = robot.q_rest.copy(), np.zeros(robot.nv)
    start = robot.terms(q, qd).frame_placement(robot.frame_id("panda_hand")).translation.copy()
    hand.set_target(FigureEight(start, width=0.2, height=0.1, period=4.0, plane="yz"))
    ctrl.add_task(hand, level=0)
    ctrl.set_joint_space(RestPosture(robot.q_rest, kp=10.0, kd=6.0), compensate=True)  # u1 = u0 + C + G

    plant = robot.model.createData()
    dt, steps = 1e-3, 4000
    errors, gaps, ticks = [], [], []
    for k in range(steps):
        t = k * dt
        t0 = time.perf_counter()
        u = ctrl.tick(q, qd, t)
        ticks.append(time.perf_counter() - t0)
        if k % 100 == 0:
            u_ref = ctrl.oracle(q, qd, t)
            gaps.append(float(np.max(np.abs(u - u_ref)) / max(1.0, float(np.max(np.abs(u_ref))))))
        x = robot.terms(q, qd).frame_placement(hand.frame_index).translation
        errors.append(float(np.linalg.norm(x - hand.target.sample(t).position)))  # type: ignore[union-attr]
        qd = qd + dt * pin.aba(robot.model, plant, q, qd, u)
        q = pin.integrate(robot.model, q, dt * qd)
        if k % 1000 == 999:
            print(f"  t = {t + dt:.0f} s   hand error {errors[-1] * 1e3:.3f} mm")
    us = np.array(ticks[100:]) * 1e6
    print(f"panda, figure-eight 0.2 x 0.1 m in 4 s, metric M^-1, proxsuite, {steps} ticks at 1 kHz")
    print(f"  RMS hand error        {np.sqrt(np.mean(np.square(errors))) * 1e3:.4f} mm")
    print(f"  max |QP - oracle|/|u| {max(gaps):.2e}")
    print(f"  tick time             median {np.median(us):.1f} us, p99 {np.percentile(us, 99):.1f} us")


if __name__ == "__main__":
    main()
