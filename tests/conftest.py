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


def bounded_least_squares(E: np.ndarray, e: np.ndarray, C: np.ndarray, lo: np.ndarray, hi: np.ndarray,
                          equality: tuple[np.ndarray, np.ndarray] | None = None, tol: float = 1e-12,
                          regularization: float = 0.0, **options: object) -> tuple[np.ndarray, bool]:
    """``argmin |E x - e|`` subject to ``lo <= C x <= hi`` (and ``A x = b`` for ``equality = (A, b)``) by Clarabel,
    an interior-point solver independent of the active-set path the tests check, at gap and feasibility
    tolerance ``tol``; ``regularization`` adds ``regularization * I`` to the Hessian ``E^T E``, ``options`` are
    more of Clarabel's settings. Returns its last ``x`` and whether it reports the problem solved. (Bounds past
    1e19 are infinite: left out.)"""
    import clarabel
    import scipy.sparse as sp

    upper, lower = hi < 1e19, lo > -1e19
    rows, values = [C[upper], -C[lower]], [hi[upper], -lo[lower]]
    cones = [clarabel.NonnegativeConeT(int(upper.sum() + lower.sum()))]
    if equality is not None:
        rows.insert(0, equality[0])
        values.insert(0, equality[1])
        cones.insert(0, clarabel.ZeroConeT(equality[1].shape[0]))
    settings = clarabel.DefaultSettings()
    settings.verbose = False
    settings.tol_gap_abs = settings.tol_gap_rel = settings.tol_feas = tol
    settings.max_iter = 500
    for key, value in options.items():
        setattr(settings, key, value)
    P = sp.csc_matrix(np.triu(E.T @ E + regularization * np.eye(E.shape[1])))
    solution = clarabel.DefaultSolver(P, -E.T @ e, sp.csc_matrix(np.vstack(rows)), np.concatenate(values), cones,
                                      settings).solve()
    return np.array(solution.x), solution.status == clarabel.SolverStatus.Solved
