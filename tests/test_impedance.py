"""Impedance: its bad input, its YAML form, and on MuJoCo the stiffness it renders under pushes, for both laws
(eq. 36, N = M^-2; eq. 38, N = M^-1), and the difference the metric makes (the null space under a push)."""

from __future__ import annotations

import functools
from pathlib import Path

import numpy as np
import pytest

import wbc
from wbc.errors import ConfigurationError, ShapeError
from wbc.oracle import pinv
from wbc.sim import make_plant, run_closed_loop
from wbc.sim.setup import Push
from wbc.spec import SpecError
from wbc.tasks import Impedance

HAND = "panda_hand"
GOOD = {"mass": 2.0, "damping": 40.0, "stiffness": [300, 400, 500, 30, 30, 30]}


@functools.cache
def panda() -> wbc.Robot:
    return wbc.load_robot("panda")


@pytest.mark.parametrize("key, value, error, message", [
    ("mass", [2, 2, 0, 0.1, 0.1, 0.1], ConfigurationError, r"mass M_d must be symmetric positive definite .* "
                                                            r"smallest eigenvalue is 0 \(singular\)"),
    ("mass", np.diag([2, 2, -1, 1, 1, 1]), ConfigurationError, "positive definite .* smallest eigenvalue is -1"),
    ("mass", np.triu(np.ones((6, 6))) + np.eye(6), ConfigurationError, "M_d must be symmetric"),
    ("mass", np.ones(5), ShapeError, r"must be a number, 6 numbers \(a diagonal\) or a 6x6 matrix .* shape \(5,\)"),
    ("stiffness", [300, -400, 500, 30, 30, 30], ConfigurationError,
     "stiffness P_d must be symmetric positive semidefinite .* smallest eigenvalue is -400"),
    ("damping", -1.0, ConfigurationError, "damping D_d must be symmetric positive semidefinite"),
    ("stiffness", [1, 2, np.nan, 4, 5, 6], ShapeError, "stiffness P_d must be finite"),
])
def test_bad_impedance_matrices_are_refused_and_change_nothing(key: str, value: object, error: type[Exception],
                                                               message: str) -> None:
    with pytest.raises(error, match=message):
        Impedance(HAND, **{**GOOD, key: value})  # type: ignore[arg-type]
    task = Impedance(HAND, **GOOD)  # type: ignore[arg-type]
    before = (task.mass.copy(), task.damping.copy(), task.stiffness.copy())
    with pytest.raises(error, match=message):
        task.set_impedance(**{key: value})  # type: ignore[arg-type]
    assert all(np.array_equal(a, b) for a, b in zip(before, (task.mass, task.damping, task.stiffness), strict=True))


def test_a_bad_impedance_in_a_stack_file_names_the_key_and_line(tmp_path: Path) -> None:
    path = tmp_path / "stack.yaml"
    path.write_text("robot: panda\nstack:\n  - - {type: impedance, frame: panda_hand, mass: 2,\n"
                    "       damping: 40, stiffness: [300, 400, -500, 30, 30, 30]}\n")
    with pytest.raises(SpecError, match=r"stack\[0\]\[0\].stiffness \(line 4\): .* smallest eigenvalue is -500"):
        wbc.load_stack(path)
    path.write_text("robot: panda\nstack:\n  - - {type: impedance, frame: panda_hand, mass: [[1, 0], [0, 1]],\n"
                    "       damping: 40, stiffness: 300}\n")
    with pytest.raises(SpecError, match=r"stack\[0\]\[0\].mass \(line 3\): .* 6x6 matrix"):
        wbc.load_stack(path)


def test_the_yaml_round_trip_of_an_impedance_with_full_matrices() -> None:
    rng = np.random.default_rng(0)
    A = rng.normal(size=(6, 6))
    stiffness = (A @ A.T * 50 + 100 * np.eye(6)).tolist()
    spec = {"robot": "panda", "metric": "M^-2",
            "stack": [[{"name": "hand", "type": "impedance", "frame": HAND, "mass": [1, 2, 3, 0.1, 0.2, 0.3],
                        "damping": 30.0, "stiffness": stiffness,
                        "target": {"position": {"type": "sinusoid", "center": "initial", "amplitude": 0.02,
                                                "frequency": 0.5}, "rotation": {"rpy": [3.1, 0.1, 0.0]}}}]]}
    first = wbc.load_stack(spec)
    again = wbc.load_stack(wbc.dump_stack(first))
    task = again.task("hand")
    assert isinstance(task, Impedance) and np.allclose(task.stiffness, stiffness, rtol=1e-15, atol=1e-12)
    fresh = wbc.load_stack(spec)
    for _ in range(5):
        q, qd = panda().random_state(rng)
        f_ext = {HAND: rng.normal(size=6)}
        assert np.array_equal(again.tick(q, qd, 0.3, f_ext=f_ext), fresh.tick(q, qd, 0.3, f_ext=f_ext))


PUSHES = (Push(HAND, (20.0, 0.0, 0.0), 0.2, 0.8), Push(HAND, (0.0, 20.0, 0.0), 1.6, 0.8),
          Push(HAND, (0.0, 0.0, 20.0), 3.0, 0.8))


@functools.cache
def pushed(stack: str) -> tuple[wbc.Controller, wbc.sim.Record]:
    """The shipped stack on MuJoCo under three 20 N pushes of 0.8 s (a shorter schedule than the stack's)."""
    ctrl = wbc.load_stack(stack)
    record = run_closed_loop(ctrl, make_plant("mujoco", ctrl.robot), 4.4, events=[p.event() for p in PUSHES])
    return ctrl, record


@pytest.mark.parametrize("stack", ["panda_impedance_M-2", "panda_impedance_M-1"])
def test_on_mujoco_the_measured_stiffness_is_p_d_along_each_pushed_axis(stack: str) -> None:
    """The push read back at the hand over the displacement, in the last 0.3 s of each push, is within 10 % of
    P_d's diagonal (it is within 2 %); 0.6 s after the release the hand is back within 1 mm."""
    ctrl, record = pushed(stack)
    assert set(record.status_counts()) == {"solved"}
    stiffness = ctrl.task("hand").stiffness  # type: ignore[attr-defined]
    values, targets = record.traces["hand"]
    wrench = record.wrenches[HAND]
    for push in PUSHES:
        axis = int(np.argmax(np.abs(push.force)))
        end = push.t + push.duration
        held = (record.t >= end - 0.3) & (record.t < end)
        measured = wrench[held, axis].mean() / (values - targets)[held, axis].mean()
        assert abs(measured / stiffness[axis, axis] - 1.0) < 0.10
        assert abs(measured / stiffness[axis, axis] - 1.0) < 0.02
        back = (record.t >= end + 0.55) & (record.t < end + 0.6)
        assert np.max(np.abs(values - targets)[back]) < 1e-3


def test_the_metric_decides_whether_a_push_moves_the_null_space() -> None:
    """Eq. (38) hands the push to the task entirely (its null space is dynamically consistent), eq. (36) lets
    part of it move the arm's redundancy: |(I - J^+ J)(q - q_rest)| during the pushes, 5x larger and more."""
    robot = panda()
    J = robot.terms(robot.q_rest, np.zeros(robot.nv)).frame_jacobian(robot.frame_id(HAND))
    null = np.eye(robot.nv) - pinv(J) @ J
    motion = {}
    for stack in ("panda_impedance_M-2", "panda_impedance_M-1"):
        _, record = pushed(stack)
        motion[stack] = float(np.max(np.linalg.norm((record.q - robot.q_rest) @ null.T, axis=1)))
    assert motion["panda_impedance_M-2"] > 0.2
    assert motion["panda_impedance_M-2"] > 5 * motion["panda_impedance_M-1"]
