"""Joint position and velocity limits (issue #15): the bounds of wbc.joint_limits against their definition, the
closed loop that keeps every joint in its range where the task asks for more, MuJoCo's jnt_range, and the
stack-file defaults."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import wbc
from wbc.joint_limits import JointLimits
from wbc.sim import make_plant, run_closed_loop
from wbc.tasks import FramePosition, Posture, RestPosture
from wbc.trajectories import Constant

PANDA = wbc.load_robot("panda")
LIMITS = JointLimits.of(PANDA)
DT = 1e-3


@settings(max_examples=300, deadline=None)
@given(st.integers(0, 6), st.floats(0.0, 1.0), st.floats(-1.0, 1.0))
def test_the_bounds_keep_the_next_state_viable(joint: int, where: float, speed: float) -> None:
    """From a state inside the range with a speed within the limit, any qdd within the bounds gives a next state
    within the velocity limit from which braking at a_max stops inside the range (the definition of the bounds);
    the largest qdd reaches one of the two (it is not needlessly tight)."""
    assert LIMITS is not None
    q, qd = PANDA.q_rest.copy(), np.zeros(PANDA.nv)
    lo_q, hi_q, vmax = LIMITS.q_min[joint], LIMITS.q_max[joint], LIMITS.v_max[joint]
    q[LIMITS.q[joint]] = lo_q + where * (hi_q - lo_q)
    qd[LIMITS.v[joint]] = speed * vmax
    x, v, a = q[LIMITS.q[joint]], qd[LIMITS.v[joint]], LIMITS.a_max[joint]
    if (v > 0 and v * v > 2 * a * (hi_q - x)) or (v < 0 and v * v > 2 * a * (x - lo_q)):
        return  # not viable now: the bounds brake at a_max (another test)
    lo, hi = LIMITS.bounds(q, qd, DT)
    assert lo[joint] <= hi[joint]
    for qdd in (lo[joint], hi[joint], 0.5 * (lo[joint] + hi[joint])):
        v1 = v + DT * qdd
        x1 = x + DT * v + 0.5 * DT * DT * qdd
        assert abs(v1) <= vmax * (1 + 1e-9) + 1e-9
        stop = x1 + (v1 * abs(v1)) / (2 * a)  # where braking at a_max ends
        assert lo_q - 1e-9 <= stop <= hi_q + 1e-9
    v1 = v + DT * hi[joint]
    x1 = x + DT * v + 0.5 * DT * DT * hi[joint]
    tight = min(abs(v1 - vmax), abs(x1 + v1 * abs(v1) / (2 * a) - hi_q))
    assert tight <= 1e-6 * (1 + vmax)


def test_a_state_past_saving_brakes_at_a_max_and_the_bounds_are_never_empty() -> None:
    assert LIMITS is not None
    q, qd = PANDA.q_rest.copy(), np.zeros(PANDA.nv)
    q[3] = -0.05  # past the upper limit -0.07 of panda_joint4
    qd[3] = 3.0  # past its velocity limit 2.175, moving further out
    lo, hi = LIMITS.bounds(q, qd, DT)
    assert np.all(lo <= hi)
    assert hi[3] == -LIMITS.a_max[3]
    assert np.all(np.isfinite(lo)) and np.all(np.isfinite(hi))


def readme_controller(cascade: str, joint_limits: bool) -> wbc.Controller:
    """The README's "Use" example (its elbow target 0.3 rad is outside panda_joint4's range [-3.07, -0.07])."""
    ctrl = wbc.Controller(PANDA, metric="M^-1", cascade=cascade, torque_limits=True, joint_limits=joint_limits)
    hand = FramePosition("panda_hand", kp=400.0, kd=40.0)
    hand.set_target(Constant(np.array([0.4, 0.0, 0.5])))
    ctrl.add_task(hand, level=0)
    ctrl.add_task(Posture([0.3], kp=20, kd=9, joints=["panda_joint4"]), level=1, name="elbow")
    ctrl.set_joint_space(RestPosture(PANDA.q_rest, kp=10.0, kd=6.0), compensate=True)
    return ctrl


def within_range(record: wbc.sim.Record, tolerance: float) -> bool:
    lo, hi = PANDA.lower_position_limit, PANDA.upper_position_limit
    return bool(np.all(record.q >= lo - tolerance) and np.all(record.q <= hi + tolerance))


@pytest.mark.parametrize("plant", ["pinocchio", "mujoco"])
def test_the_readme_example_keeps_every_joint_in_its_range(plant: str) -> None:
    """Under lexicographic the example winds its joints tens of radians past their ranges without limits (#15);
    with them every joint stays within its range (to 1 mrad) and the hand still reaches its target."""
    runs = {}
    for limited in (False, True):
        ctrl = readme_controller("lexicographic", limited)
        sim = make_plant(plant, PANDA, DT, joint_ranges=False) if plant == "mujoco" else make_plant(plant, PANDA, DT)
        runs[limited] = run_closed_loop(ctrl, sim, 3.0, PANDA.q_rest, np.zeros(PANDA.nv), progress=None)
    assert not within_range(runs[False], 0.1)
    assert within_range(runs[True], 1e-3)
    hand = runs[True].errors["frame_position:panda_hand"]
    assert float(np.abs(hand[-1])) < 1e-3


def test_an_out_of_range_posture_target_stops_at_the_limit() -> None:
    """panda_joint4 asked for 0.3 rad at the highest priority: it settles at its limit -0.07, least squares."""
    ctrl = wbc.Controller(PANDA, metric="M^-1", torque_limits=True, joint_limits=True)
    ctrl.add_task(Posture([0.3], kp=20, kd=9, joints=["panda_joint4"]), level=0, name="elbow")
    ctrl.set_joint_space(RestPosture(PANDA.q_rest, kp=10.0, kd=6.0), compensate=True)
    record = run_closed_loop(ctrl, make_plant("pinocchio", PANDA, DT), 4.0, PANDA.q_rest, np.zeros(PANDA.nv),
                             progress=None)
    q4 = record.q[:, 3]
    assert q4.max() <= -0.07 + 1e-3
    assert abs(q4[-1] - (-0.07)) < 5e-3
    assert record.status[-1] == "least_squares"


def test_mujoco_joints_get_their_ranges() -> None:
    plant = make_plant("mujoco", PANDA, DT)
    assert np.all(plant.mj_model.jnt_limited == 1)
    np.testing.assert_allclose(plant.mj_model.jnt_range[:, 0], PANDA.lower_position_limit)
    np.testing.assert_allclose(plant.mj_model.jnt_range[:, 1], PANDA.upper_position_limit)
    assert not np.any(make_plant("mujoco", PANDA, DT, joint_ranges=False).mj_model.jnt_limited)


def test_a_stack_file_has_both_limits_on_unless_it_says_otherwise() -> None:
    base = {"robot": "panda", "stack": [[{"name": "hand", "type": "frame_position", "frame": "panda_hand",
                                          "kp": 100, "kd": 20, "target": "initial"}]]}
    ctrl = wbc.load_stack(base)
    assert ctrl.torque_limits and ctrl.joint_limits
    assert wbc.dump_stack(ctrl)["limits"] == {"torque": True, "joints": True}
    off = wbc.load_stack({**base, "limits": {"joints": False}})
    assert off.torque_limits and not off.joint_limits
    oracle = wbc.load_stack({**base, "solver": "oracle"})
    assert not oracle.torque_limits and not oracle.joint_limits
    with pytest.raises(wbc.StackError, match="cannot express joint limits"):
        wbc.load_stack({**base, "solver": "oracle", "limits": {"torque": False, "joints": True}})
    with pytest.raises(wbc.StackError, match="speed"):
        wbc.load_stack({**base, "limits": {"speed": True}})
