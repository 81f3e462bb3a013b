"""Live weights and gains: ``Controller.set_weight`` and ``Controller.set_gains`` change the command,
and a rejected call (unknown task, a gain the task has not, a bad value) raises a wbc error and changes
nothing."""

from __future__ import annotations

import numpy as np
import pytest
from conftest import shipped_robot

import wbc
from wbc.errors import ConfigurationError, TaskError
from wbc.registry import TASKS
from wbc.tasks import AngularMomentum, FramePosition, Posture, RestPosture


@pytest.fixture
def ctrl() -> wbc.Controller:
    panda = shipped_robot("panda")
    ctrl = wbc.Controller(panda, solver="oracle")
    hand = FramePosition("panda_hand", 100.0, 20.0)
    hand.set_target([0.4, 0.1, 0.5])
    ctrl.add_task(hand, name="hand")
    ctrl.add_task(Posture(panda.q_rest + 0.3, 10.0, 5.0), level=0, name="posture", weight=0.5)  # conflicts: 7 + 3 rows
    ctrl.set_joint_space(RestPosture(panda.q_rest, 10.0, 6.0))
    return ctrl


def _state(ctrl: wbc.Controller) -> tuple[np.ndarray, np.ndarray]:
    return ctrl.robot.q_rest + 0.05, np.full(ctrl.robot.nv, 0.1)


def test_set_weight_changes_the_least_squares_balance(ctrl: wbc.Controller) -> None:
    q, qd = _state(ctrl)
    before = ctrl.tick(q, qd, 0.0)
    ctrl.set_weight("posture", 5.0)
    assert ctrl._entry("posture").weight == 5.0
    after = ctrl.tick(q, qd, 0.0)
    assert np.max(np.abs(after - before)) > 1e-3
    ctrl.set_weight("posture", 0.5)
    np.testing.assert_array_equal(ctrl.tick(q, qd, 0.0), before)


@pytest.mark.parametrize("weight", [0.0, -1.0, float("nan"), float("inf"), "heavy", None])
def test_a_bad_weight_is_rejected_and_changes_nothing(ctrl: wbc.Controller, weight: object) -> None:
    with pytest.raises(ConfigurationError, match="weight of task 'posture' must be a finite number > 0"):
        ctrl.set_weight("posture", weight)  # type: ignore[arg-type]
    assert ctrl._entry("posture").weight == 0.5


def test_unknown_task_names_the_tasks(ctrl: wbc.Controller) -> None:
    with pytest.raises(TaskError, match=r"no task named 'elbow'; the stack has: \['hand', 'posture'\]"):
        ctrl.set_weight("elbow", 1.0)
    with pytest.raises(TaskError, match="no task named 'elbow'"):
        ctrl.set_gains("elbow", kp=1.0)


def test_set_gains_scalar_vector_and_one_of_them(ctrl: wbc.Controller) -> None:
    q, qd = _state(ctrl)
    before = ctrl.tick(q, qd, 0.0)
    ctrl.set_gains("hand", kp=[100.0, 200.0, 300.0])
    hand = ctrl.task("hand")
    np.testing.assert_array_equal(hand.kp, [100.0, 200.0, 300.0])
    np.testing.assert_array_equal(hand.kd, [20.0, 20.0, 20.0])
    assert np.max(np.abs(ctrl.tick(q, qd, 0.0) - before)) > 1e-3
    ctrl.set_gains("hand", kp=100.0, kd=20.0)
    np.testing.assert_array_equal(ctrl.tick(q, qd, 0.0), before)


@pytest.mark.parametrize(("kp", "kd", "match"), [
    (-1.0, None, "gain kp must be finite and >= 0"),
    (None, float("nan"), "gain kd must be finite and >= 0"),
    ([1.0, 2.0], None, r"gain kp must be a scalar or have shape \(3,\)"),
    (50.0, [1.0, 2.0, 3.0, 4.0], r"gain kd must be a scalar or have shape \(3,\)"),  # kp valid, kd not: neither set
    (None, None, "give kp, kd or both"),
])
def test_bad_gains_are_rejected_and_change_nothing(ctrl: wbc.Controller, kp: object, kd: object, match: str) -> None:
    hand = ctrl.task("hand")
    kp0, kd0 = hand.kp.copy(), hand.kd.copy()
    with pytest.raises(ConfigurationError, match=match):
        ctrl.set_gains("hand", kp=kp, kd=kd)  # type: ignore[arg-type]
    np.testing.assert_array_equal(hand.kp, kp0)
    np.testing.assert_array_equal(hand.kd, kd0)


def test_gains_through_the_task_interface_on_every_shipped_task_type() -> None:
    """``set_gains`` asks the task (StackTask.set_gains): motion tasks take the gains their attractor uses,
    a force task has none, and a refused call leaves both gains as they were."""
    seen = set()
    for stack in ("panda_three_levels", "panda_joint_trajectory", "talos_balance_M-1", "g1_balance", "talos_stand",
                  "panda_wipe", "panda_impedance_M-1"):
        ctrl = wbc.load_stack(stack)
        if stack == "talos_stand":
            ctrl.add_task(AngularMomentum(kd=5.0), level=1, name="spin")
        for entry in ctrl.entries:
            task, name = entry.task, entry.name
            seen.add(task.type_name)
            if task.type_name == "contact_force":
                with pytest.raises(ConfigurationError, match="ContactForce has no gains"):
                    ctrl.set_gains(name, kp=1.0)
                continue
            if task.type_name == "impedance":  # its law is M_d, D_d, P_d: set_impedance
                with pytest.raises(ConfigurationError, match="Impedance has no gains kp, kd"):
                    ctrl.set_gains(name, kp=1.0)
                continue
            kp0, kd0 = np.copy(task.kp), np.copy(task.kd)  # hybrid_force's are numbers
            with pytest.raises(ConfigurationError, match="gain kd must be finite and >= 0"):
                ctrl.set_gains(name, kd=-1.0)
            if "kp" in task.gains:
                ctrl.set_gains(name, kp=kp0 + 1.0)
                np.testing.assert_array_equal(task.kp, kp0 + 1.0)
            else:
                with pytest.raises(ConfigurationError, match=r"AngularMomentum has no gain kp; its gains: kd"):
                    ctrl.set_gains(name, kp=1.0, kd=2.0)
                np.testing.assert_array_equal(task.kp, kp0)
            np.testing.assert_array_equal(task.kd, kd0)
    assert seen == set(TASKS.names())
