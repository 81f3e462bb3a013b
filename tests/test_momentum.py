"""AngularMomentum: A and b against finite differences of L(q, qd) = A_g(q) qd along a motion."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest

import wbc
from wbc.tasks import AngularMomentum


def angular_momentum(robot: wbc.Robot, q: np.ndarray, qd: np.ndarray) -> np.ndarray:
    """Independent reference: pinocchio's centroidal momentum in a fresh data."""
    data = robot.model.createData()
    return np.array(pin.computeCentroidalMomentum(robot.model, data, q, qd).angular)


def along(robot: wbc.Robot, q: np.ndarray, qd: np.ndarray, qdd: np.ndarray, s: float) -> np.ndarray:
    """L at time s on the motion with acceleration qdd from (q, qd)."""
    qs = pin.integrate(robot.model, q, qd * s + 0.5 * qdd * s * s)
    return angular_momentum(robot, qs, qd + qdd * s)


@pytest.mark.parametrize("name", ["talos", "panda"])
def test_momentum_rate_matches_finite_differences(name: str) -> None:
    robot = wbc.load_robot(name)
    task = AngularMomentum(kd=5.0)
    task.bind(robot)
    rng = np.random.default_rng(0)
    for _ in range(10):
        q, qd = robot.random_state(rng, speed=0.5)
        qdd = rng.normal(size=robot.nv)
        terms = robot.terms(q, qd)
        A, b = task.compute(terms, 0.0)
        L = A @ qd
        assert np.allclose(L, angular_momentum(robot, q, qd), atol=1e-10)
        # Ldot = A qdd + drift, by central differences along q(s) = q + qd s + qdd s^2 / 2
        eps = 1e-6
        rate = (along(robot, q, qd, qdd, eps) - along(robot, q, qd, qdd, -eps)) / (2 * eps)
        drift = -(b - 5.0 * (0.0 - L))  # b = kd (0 - L) - drift with a zero target
        assert np.allclose(A @ qdd + drift, rate, rtol=1e-5, atol=1e-5 * (1 + np.abs(rate).max()))
        assert np.allclose(task.error(terms, 0.0), -L)
