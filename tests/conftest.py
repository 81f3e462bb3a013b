"""Shared fixtures: the shipped robots, random chains, and the standard test stacks."""

from __future__ import annotations

import functools
import os

import numpy as np
import pinocchio as pin
import pytest
from hypothesis import settings

import wbc
from wbc.tasks import FrameOrientation, FramePosition, Posture, RestPosture

SHIPPED = ("panda", "talos_arm")


@functools.cache
def shipped_robot(name: str) -> wbc.Robot:
    return wbc.load_robot(name)


def random_chain(seed: int, n: int | None = None) -> wbc.Robot:
    """A random serial chain of ``n`` revolute joints (random axes, lengths, inertias), frame ``tip``."""
    rng = np.random.default_rng(seed)
    n = int(rng.integers(3, 10)) if n is None else n
    pin.seed(int(rng.integers(0, 2**31 - 1)))
    model = pin.Model()
    parent = 0
    for i in range(n):
        axis = rng.normal(size=3)
        axis /= np.linalg.norm(axis)
        placement = pin.SE3(pin.exp3(rng.normal(size=3) * 0.5), rng.uniform(-0.3, 0.3, 3) + np.array([0, 0, 0.2]))
        parent = model.addJoint(parent, pin.JointModelRevoluteUnaligned(axis), placement, f"joint{i}")
        mass = float(rng.uniform(0.5, 3.0))
        com = rng.uniform(-0.1, 0.1, 3) + np.array([0, 0, 0.1])
        inertia = pin.Inertia(mass, com, np.diag(rng.uniform(0.01, 0.1, 3)))
        model.appendBodyToJoint(parent, inertia, pin.SE3.Identity())
        model.effortLimit[i] = float(rng.uniform(20, 200))
    tip = pin.SE3(np.eye(3), np.array([0.0, 0.0, 0.25]))
    model.addFrame(pin.Frame("tip", parent, parent, tip, pin.FrameType.OP_FRAME))
    model.lowerPositionLimit[:] = -np.pi
    model.upperPositionLimit[:] = np.pi
    return wbc.Robot.from_pinocchio(model, name=f"chain{n}_{seed}")


def end_effector(robot: wbc.Robot) -> str:
    return robot.info.end_effector or "tip"


def build_stack(
    robot: wbc.Robot, n_levels: int, rng: np.random.Generator, **controller_args: object
) -> wbc.Controller:
    """The standard stacks: 1 = hand position; 2 = + posture of every joint; 3 = hand position,
    hand orientation, posture. Random targets; rest-posture joint space with C + G compensation."""
    ctrl = wbc.Controller(robot, **controller_args)  # type: ignore[arg-type]
    frame = end_effector(robot)
    q_ref, _ = robot.random_state(rng)
    pos = FramePosition(frame, kp=rng.uniform(50, 500), kd=rng.uniform(5, 40))
    pos.set_target(rng.uniform(-0.5, 0.5, 3) + np.array([0.3, 0.0, 0.5]))
    ctrl.add_task(pos, level=0)
    if n_levels == 3:
        ori = FrameOrientation(frame, kp=rng.uniform(50, 500), kd=rng.uniform(5, 40))
        ori.set_target(pin.exp3(rng.normal(size=3)))
        ctrl.add_task(ori, level=1)
    if n_levels >= 2:
        ctrl.add_task(Posture(q_ref, kp=rng.uniform(1, 50), kd=rng.uniform(1, 10)), level=n_levels - 1)
    ctrl.set_joint_space(RestPosture(robot.q_rest, kp=10.0, kd=6.0), compensate=True)
    return ctrl


@pytest.fixture(params=SHIPPED)
def arm(request: pytest.FixtureRequest) -> wbc.Robot:
    return shipped_robot(request.param)


# reproducible property tests in CI; locally hypothesis explores new examples each run
settings.register_profile("ci", derandomize=True, deadline=None, print_blob=True)
if os.environ.get("CI"):
    settings.load_profile("ci")
