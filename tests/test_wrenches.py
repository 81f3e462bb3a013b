"""External wrenches (eq. 32): the form of ``f_ext``, its checks, its place in the model, the plants' readings
and the runner that passes them to the stacks that read them."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest

import wbc
from wbc.cascade import solve_cascade
from wbc.errors import FrameNotFound, ShapeError
from wbc.sim import Record, make_plant, run_closed_loop
from wbc.tasks import FramePosition, Impedance, RestPosture

HAND = "panda_hand"


def hand_controller() -> wbc.Controller:
    robot = wbc.load_robot("panda")
    ctrl = wbc.Controller(robot, metric="M^-1")
    task = FramePosition(HAND, kp=300.0, kd=30.0)
    task.set_target(np.array([0.4, 0.1, 0.5]))
    ctrl.add_task(task, name="hand")
    ctrl.set_joint_space(RestPosture(robot.q_rest, kp=10.0, kd=6.0), compensate=True)
    return ctrl


@pytest.mark.parametrize("f_ext, error, message", [
    ({HAND: [1.0, 2.0, 3.0]}, ShapeError, r"f_ext\['panda_hand'\] must be 6 numbers .* got shape \(3,\)"),
    ({HAND: [1.0, 2.0, np.nan, 0.0, 0.0, 0.0]}, ShapeError, r"must be finite; entries \[2\] are NaN or inf"),
    ({HAND: [[1.0] * 6]}, ShapeError, r"got shape \(1, 6\)"),
    ({HAND: "push"}, ShapeError, "must be numbers"),
    ({"tool0": np.zeros(6)}, FrameNotFound, "frame 'tool0' not found; the robot has frames"),
    ({3: np.zeros(6)}, ShapeError, "the keys are frame names"),
    ([np.zeros(6)], ShapeError, r"f_ext must be a mapping \{frame name"),
])
def test_bad_f_ext_is_refused_and_changes_nothing(f_ext: object, error: type[Exception], message: str) -> None:
    ctrl, fresh = hand_controller(), hand_controller()
    robot = ctrl.robot
    q, qd = robot.q_rest + 0.05, np.full(robot.nv, 0.1)
    ctrl.tick(q, qd, 0.0)
    fresh.tick(q, qd, 0.0)
    for call in (ctrl.tick, ctrl.solve, ctrl.build, ctrl.oracle):
        with pytest.raises(error, match=message):
            call(q, qd, 0.1, f_ext=f_ext)  # type: ignore[arg-type, operator]
    assert np.array_equal(ctrl.tick(q, qd, 0.2), fresh.tick(q, qd, 0.2))


def test_the_measured_wrench_is_in_the_model_of_every_law() -> None:
    """A push at the hand, in f_ext: the command achieves the task in the forward dynamics WITH that push
    (pinocchio's ABA with the wrench as an external force), and without f_ext it does not."""
    ctrl = hand_controller()
    robot = ctrl.robot
    model, data = robot.model, robot.model.createData()
    rng = np.random.default_rng(4)
    frame = model.frames[robot.frame_id(HAND)]
    for _ in range(10):
        q, qd = robot.random_state(rng)
        wrench = rng.normal(size=6) * 10
        problem = ctrl.build(q, qd, 0.0, f_ext={HAND: wrench})
        A, b = (x.copy() for x in problem.task_levels[0])
        u = ctrl.tick(q, qd, 0.0, f_ext={HAND: wrench})
        pin.framesForwardKinematics(model, data, q)
        # the wrench at the frame's origin in world axes, as a spatial force in the parent joint's frame
        placement = data.oMi[frame.parentJoint]
        origin = data.oMf[robot.frame_id(HAND)].translation
        world = pin.Force(wrench[:3], wrench[3:] + np.cross(origin, wrench[:3]))  # about the world origin
        fext = [pin.Force.Zero() for _ in range(model.njoints)]
        fext[frame.parentJoint] = placement.actInv(world)
        qdd = pin.aba(model, data, q, qd, u, fext)
        assert np.linalg.norm(A @ qdd - b) <= 1e-7 * max(1.0, float(np.linalg.norm(b)))
        blind = pin.aba(model, data, q, qd, ctrl.tick(q, qd, 0.0), fext)
        assert np.linalg.norm(A @ blind - b) > 1e-3


def test_mujoco_reads_a_push_and_a_contact_at_a_frame() -> None:
    """The plant's external_wrenches: a push at the hand's origin reads back as that force (no moment), one step
    late as a sensor; a resting contact sphere on a table reads the table's force at the sphere's bottom."""
    robot = wbc.load_robot("panda")
    plant = make_plant("mujoco", robot)
    plant.reset(robot.q_rest, np.zeros(robot.nv))
    assert np.array_equal(plant.external_wrenches([HAND])[HAND], np.zeros(6))  # type: ignore[attr-defined]
    plant.push(HAND, [5.0, -3.0, 2.0], 0.003)  # type: ignore[attr-defined]
    g = robot.terms(robot.q_rest, np.zeros(robot.nv)).g
    for _ in range(3):
        plant.step(g)
        np.testing.assert_allclose(plant.external_wrenches([HAND])[HAND], [5.0, -3.0, 2.0, 0, 0, 0],  # type: ignore[attr-defined]
                                   atol=1e-12)
    plant.step(g)
    assert np.array_equal(plant.external_wrenches([HAND])[HAND], np.zeros(6))  # type: ignore[attr-defined]
    pad = robot.terms(robot.q_rest, np.zeros(robot.nv)).frame_placement(robot.frame_id("panda_pad")).translation
    table = make_plant("mujoco", robot, contact_spheres={"panda_pad": 0.01}, floor_height=float(pad[2]) + 1e-4,
                       floor_friction=0.0)
    table.reset(robot.q_rest, np.zeros(robot.nv))
    terms = robot.terms(robot.q_rest, np.zeros(robot.nv))
    press = g - terms.frame_jacobian(robot.frame_id("panda_pad"))[:3].T @ np.array([0.0, 0.0, 5.0])
    for _ in range(100):
        table.step(press)
    wrench = table.external_wrenches(["panda_pad", HAND])  # type: ignore[attr-defined]
    assert abs(wrench["panda_pad"][2] - 5.0) < 0.05 and np.allclose(wrench["panda_pad"][:2], 0.0, atol=1e-4)
    assert np.allclose(wrench["panda_pad"][3:], 0.0, atol=1e-3 * wrench["panda_pad"][2])  # at the sphere's bottom
    # the same body, another point: the moment of the same force about the hand's origin
    lever = pad - robot.terms(robot.q_rest, np.zeros(robot.nv)).frame_placement(robot.frame_id(HAND)).translation
    assert np.allclose(wrench[HAND][3:], np.cross(lever, wrench["panda_pad"][:3]), atol=1e-3)
    assert np.allclose(table.contact_forces()["panda_pad"], wrench["panda_pad"][:3])  # type: ignore[attr-defined]


def test_the_runner_passes_the_wrenches_a_stack_reads_and_records_them(tmp_path: Path) -> None:
    robot = wbc.load_robot("panda")
    ctrl = wbc.Controller(robot)
    start = robot.terms(robot.q_rest, np.zeros(robot.nv)).frame_placement(robot.frame_id(HAND))
    task = Impedance(HAND, 2.0, 40.0, 400.0)
    task.set_target(start)
    ctrl.add_task(task, name="hand")
    ctrl.set_joint_space(RestPosture(robot.q_rest, kp=10.0, kd=6.0), compensate=True)
    assert ctrl.sensed_frames == (HAND,)
    seen: list[np.ndarray] = []

    def read(tick: wbc.sim.Tick) -> None:
        seen.append(tick.problem.terms.wrench(robot.frame_id(HAND)).copy())  # type: ignore[union-attr]

    plant = make_plant("mujoco", robot)
    events = [wbc.sim.Event(0.01, lambda c, p: p.push(HAND, [0.0, 10.0, 0.0], 0.02))]  # type: ignore[attr-defined]
    record = run_closed_loop(ctrl, plant, 0.05, events=events, observers=[read], log_path=tmp_path / "run.npz")
    w = record.wrenches[HAND]
    assert w.shape == (50, 6) and np.array_equal(np.array(seen), w)
    pushed = np.flatnonzero(w[:, 1] > 0)
    assert pushed[0] == 11 and pushed[-1] == 30 and np.allclose(w[pushed, 1], 10.0)  # read one step late
    for path in (tmp_path / "run.npz", record.save(tmp_path / "run.csv")):
        again = Record.load(path)
        assert np.array_equal(again.wrenches[HAND], w)
    ctrl.disable("hand")
    assert ctrl.sensed_frames == ()
    assert run_closed_loop(ctrl, make_plant("pinocchio", robot), 0.01).wrenches == {}  # nothing read, nothing kept


def relative_gap(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.max(np.abs(a - b)) / max(1.0, float(np.max(np.abs(b)))))


@pytest.mark.parametrize("name", ["hand", "panda_impedance_M-1", "panda_impedance_M-2", "panda_wipe"])
def test_a_tick_with_f_ext_on_the_direct_path_equals_the_cascade_and_the_oracle(name: str) -> None:
    """The fixed base's direct solve (wbc.qp.direct, ``M qdd + h = u``) is given the tick's model force of eq. (32)
    (the measured wrench; the wipe's modelled reaction to its press) in place of ``C + G``: where it answers a
    tick with ``f_ext``, its ``u`` equals the cascade's on the tick's hierarchy and the closed form (oracle) to
    1e-10, and the wrench changes the command. States about the rest posture, where no bound is active."""
    ctrl = hand_controller() if name == "hand" else wbc.load_stack(name)
    robot = ctrl.robot
    rng = np.random.default_rng(7)
    answered = 0
    for k in range(8):
        q, qd = robot.q_rest + rng.uniform(-0.002, 0.002, robot.nq), rng.normal(size=robot.nv) * 0.05
        t = 0.01 * k
        f_ext = {HAND: rng.normal(size=6) * np.array([20, 20, 20, 2, 2, 2])}
        problem = ctrl.build(q, qd, t, f_ext=f_ext)
        direct = ctrl._direct(problem)
        general = solve_cascade(problem.hierarchy, ctrl.cascade, ctrl.backend)
        assert general.status.value == "solved"
        oracle = ctrl.oracle(q, qd, t, f_ext=f_ext)
        u = ctrl.tick(q, qd, t, f_ext=f_ext)
        assert relative_gap(u, general.x) <= 1e-10 and relative_gap(u, oracle) <= 1e-10
        if direct is not None:
            answered += 1
            assert relative_gap(direct.u, general.x) <= 1e-10
        assert relative_gap(u, ctrl.tick(q, qd, t)) > 1e-6
    assert answered == 8


def test_a_muscle_robot_s_tick_never_takes_the_direct_path() -> None:
    """The direct solve is in joint torques; a muscle robot's decision is its muscle forces, 0 <= f <= f_max."""
    ctrl = wbc.load_stack("muscle_arm_track")
    robot = ctrl.robot
    problem = ctrl.build(robot.q_rest, np.zeros(robot.nv), 0.3)
    assert ctrl._direct(problem) is None
    result = ctrl.solve_problem(problem)
    assert result.u.shape == (robot.nu,) and result.space is wbc.robot.ActuatorSpace.MUSCLE
