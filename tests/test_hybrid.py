"""Hybrid position/force: the surfaces' rows against finite differences, the start check, the bad input, the
YAML form, and on MuJoCo the normal force within 10 % of F_d while the pad tracks its circle on the table.

MuJoCo's frictional contact makes a pad that slides under a constant press hop (its convex contact model
needs normal motion to slide; doc/computation "Contact"): shown here without wbc at all, a point mass pressed
with a constant 10 N while it slides. So on the frictional table the per-tick force is that simulator's, and
the steady-state force is its mean; on a frictionless table every tick is checked.
"""

from __future__ import annotations

import functools
import re

import mujoco
import numpy as np
import pytest

import wbc
from wbc.errors import ConfigurationError, ContactNotMade, ShapeError, TaskError
from wbc.sim import Record, make_plant, run_closed_loop
from wbc.spec import SpecError
from wbc.surfaces import Plane, Sphere, Surface, SurfaceFunction, VelocityConstraint
from wbc.tasks import HybridForce, RestPosture
from wbc.trajectories import Sinusoid

PAD = "panda_pad"
H = 1e-4  # [s] the time step of the finite differences along a curve


@functools.cache
def panda() -> wbc.Robot:
    return wbc.load_robot("panda")


def paraboloid() -> SurfaceFunction:
    """``phi = z - 0.5 - x^2 - 2 y^2`` with its gradient and no Hessian (central differences of the gradient)."""
    return SurfaceFunction(lambda x: float(x[2] - 0.5 - x[0] ** 2 - 2 * x[1] ** 2),
                           lambda x: np.array([-2 * x[0], -4 * x[1], 1.0]), name="paraboloid")


SURFACES = {
    "plane": lambda: Plane([0.3, -0.2, 1.0], [0.3, 0.0, 0.45]),
    "sphere": lambda: Sphere([0.3, 0.1, 0.1], 0.4),
    "inside a sphere": lambda: Sphere([0.3, 0.1, 0.1], 0.6, inside=True),
    "paraboloid": paraboloid,
}


@pytest.mark.parametrize("name", SURFACES)
def test_a_surface_s_row_is_the_attractor_of_phi_along_the_motion(name: str) -> None:
    """Along x(s) = x + v s + a s^2 / 2 with g^T a = r, the finite differences of phi(x(s)) meet
    phi_dd + kd phi_d + kp phi = 0 (the row, normalised by |grad phi|, is the attractor of eq. 9)."""
    surface = SURFACES[name]()
    assert isinstance(surface, (Plane, Sphere, SurfaceFunction))
    rng = np.random.default_rng(1)
    kp, kd = 40.0, 7.0
    for _ in range(10):
        x, v = np.array([0.3, 0.0, 0.5]) + rng.uniform(-0.1, 0.1, 3), rng.normal(size=3)
        g, r = surface.row(x, v, 0.0, kp, kd)
        assert abs(np.linalg.norm(g) - 1.0) < 1e-12
        a = rng.normal(size=3)
        a += (r - g @ a) * g  # any acceleration that meets the row
        phi = [surface.value(x + v * s + 0.5 * a * s * s) for s in (-H, 0.0, H)]
        phi_d, phi_dd = (phi[2] - phi[0]) / (2 * H), (phi[2] - 2 * phi[1] + phi[0]) / H**2
        scale = np.linalg.norm(surface.gradient(x))
        assert abs(phi_dd + kd * phi_d + kp * phi[1]) / scale < 1e-4 * (1 + abs(r))
        distance = surface.distance(x)
        assert distance is not None and distance >= 0


def test_the_velocity_form_keeps_a_dot_v_at_its_speed() -> None:
    """The non-holonomic a(x)^T v = beta, a = (-y, x, 1) (no potential: curl a != 0): along the motion,
    d/ds (a^T v) = -kd (a^T v - beta)."""
    field = VelocityConstraint(lambda x: np.array([-x[1], x[0], 1.0]), 0.02,
                               jacobian=lambda x: np.array([[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 0.0]]))
    assert field.distance(np.zeros(3)) is None
    rng = np.random.default_rng(2)
    for _ in range(10):
        x, v = rng.normal(size=3), rng.normal(size=3)
        g, r = field.row(x, v, 0.0, 0.0, 5.0)
        a = rng.normal(size=3)
        a += (r - g @ a) * g
        value = [np.array([-(x + v * s)[1], (x + v * s)[0], 1.0]) @ (v + a * s) for s in (-H, H)]
        rate = (value[1] - value[0]) / (2 * H)
        now = np.array([-x[1], x[0], 1.0]) @ v
        assert abs(rate + 5.0 * (now - 0.02)) < 1e-6 * (1 + abs(rate))
    constant = VelocityConstraint([0.0, 0.0, 2.0])
    assert np.allclose(constant.row(np.zeros(3), np.array([0.0, 0.0, 0.1]), 0.0, 0.0, 4.0)[1], -0.4)


def test_the_task_s_rows_hold_along_the_robot_s_motion() -> None:
    """qdd meeting the task's three rows makes the pad's z (a plane z = const) follow the normal attractor, and
    its motion along the plane the tracking attractor (finite differences of pinocchio's kinematics)."""
    robot = panda()
    model, data = robot.model, robot.model.createData()
    frame = robot.frame_id(PAD)
    start = robot.terms(robot.q_rest, np.zeros(7)).frame_placement(frame).translation.copy()
    task = HybridForce(PAD, Plane([0, 0, 1], start - [0, 0, 0.01]), 10.0, kp=100.0, kd=20.0, kp_normal=50.0,
                       kd_normal=9.0, max_distance=1.0)
    task.set_target(start + np.array([0.02, -0.01, 0.0]))
    ctrl = wbc.Controller(robot)
    ctrl.add_task(task)
    rng = np.random.default_rng(3)
    import pinocchio as pin

    def pad(q: np.ndarray) -> np.ndarray:
        pin.framesForwardKinematics(model, data, q)
        return np.array(data.oMf[frame].translation)

    for _ in range(5):
        q, qd = robot.q_rest + rng.uniform(-0.1, 0.1, 7), rng.uniform(-0.5, 0.5, 7)
        A, b = task.compute(robot.terms(q, qd), 0.0)
        qdd = np.linalg.lstsq(A, b, rcond=None)[0]
        x = [pad(q + qd * s + 0.5 * qdd * s * s) for s in (-H, 0.0, H)]
        xd, xdd = (x[2] - x[0]) / (2 * H), (x[2] - 2 * x[1] + x[0]) / H**2
        phi = x[1][2] - (start[2] - 0.01)
        assert abs(xdd[2] + 9.0 * xd[2] + 50.0 * phi) < 1e-3
        along = xdd[:2] + 20.0 * xd[:2] - 100.0 * (start[:2] + np.array([0.02, -0.01]) - x[1][:2])
        assert np.allclose(along, 0.0, atol=1e-3)


def wipe_controller(**task_options: object) -> tuple[wbc.Controller, HybridForce]:
    robot = panda()
    start = robot.terms(robot.q_rest, np.zeros(7)).frame_placement(robot.frame_id(PAD)).translation.copy()
    task = HybridForce(PAD, Plane([0, 0, 1], start), 10.0, kp=400.0, kd=40.0, **task_options)  # type: ignore[arg-type]
    task.set_target(start)
    ctrl = wbc.Controller(robot)
    ctrl.add_task(task, name="wipe")
    ctrl.set_joint_space(RestPosture(robot.q_rest, kp=10.0, kd=6.0), compensate=True)
    return ctrl, task


def test_force_control_starts_only_near_its_surface_and_says_how_far_it_is() -> None:
    ctrl, _ = wipe_controller(max_distance=0.02)
    robot = ctrl.robot
    lifted = robot.q_rest.copy()
    lifted[3] += 0.3  # the elbow: the pad rises from the table
    height = robot.terms(lifted, np.zeros(7)).frame_placement(robot.frame_id(PAD)).translation[2]
    gap = height - robot.terms(robot.q_rest, np.zeros(7)).frame_placement(robot.frame_id(PAD)).translation[2]
    assert gap > 0.02
    for call in (ctrl.build, ctrl.tick):
        with pytest.raises(ContactNotMade, match=f"the frame is {gap:.4g} m from its surface .*within max_distance "
                                                 "= 0.02 m"):
            call(lifted, np.zeros(7), 0.0)
    assert not ctrl.entries[0].started  # nothing changed: the next build checks again
    ctrl.tick(robot.q_rest, np.zeros(7), 0.0)  # on the surface: force control starts
    assert ctrl.entries[0].started
    ctrl.tick(lifted, np.zeros(7), 0.001)  # started: the check is at the start only
    ctrl.disable("wipe")
    ctrl.enable("wipe")
    with pytest.raises(ContactNotMade):
        ctrl.tick(lifted, np.zeros(7), 0.002)
    record_failure = None
    try:
        run_closed_loop(ctrl, make_plant("pinocchio", robot), 0.01, q0=lifted)
    except wbc.sim.RunFailure as exc:
        record_failure = exc
    assert record_failure is not None and record_failure.reason is wbc.sim.Reason.REJECTED
    assert "m from its surface" in str(record_failure)


def test_the_force_feedback_needs_a_measurement_and_uses_it() -> None:
    ctrl, task = wipe_controller(force_gain=0.5)
    robot = ctrl.robot
    with pytest.raises(TaskError, match=re.escape("force_gain 0.5 > 0: it needs the measured wrench at 'panda_pad'")):
        ctrl.tick(robot.q_rest, np.zeros(7), 0.0)
    terms = robot.terms(robot.q_rest, np.zeros(7), {robot.frame_id(PAD): np.array([1.0, 2.0, 6.0, 0.0, 0.0, 0.0])})
    assert task.pressed(terms, np.array([0.0, 0.0, 1.0])) == pytest.approx(12.0)  # 10 + 0.5 (10 - 6)
    w = task.reaction_wrench(terms, np.array([0.0, 0.0, 1.0]))  # friction as measured, the normal as asked
    assert np.allclose(w, [1.0, 2.0, 12.0, 0.0, 0.0, 0.0])


@pytest.mark.parametrize("change, error, message", [
    ({"force": -1.0}, ConfigurationError, "force .N, pressed into the surface. must be a finite number >= 0"),
    ({"max_distance": 0.0}, ConfigurationError, "max_distance .m. must be a finite number > 0"),
    ({"surface": "table"}, TaskError, "surface must be a wbc.surfaces.Surface"),
])
def test_bad_hybrid_input_is_refused(change: dict[str, object], error: type[Exception], message: str) -> None:
    args: dict[str, object] = {"frame": PAD, "surface": Plane([0, 0, 1], [0, 0, 0]), "force": 10.0, "kp": 1.0,
                               "kd": 1.0, **change}
    with pytest.raises(error, match=message):
        HybridForce(**args)  # type: ignore[arg-type]
    with pytest.raises((ShapeError, ConfigurationError), match=r"non-zero 3-vector|must be 3 finite numbers"):
        Plane([0, 0, 0], [0, 0, 0])
    with pytest.raises(ConfigurationError, match="radius"):
        Sphere([0, 0, 0], -1.0)
    _, task = wipe_controller()
    with pytest.raises(ConfigurationError, match=">= 0"):
        task.set_force(-2.0)
    assert task.force == 10.0


@pytest.mark.parametrize("surface", [
    "{type: sphere, center: [0.3, 0.0, 0.0], radius: 0.49, inside: false}",
    "{type: velocity, normal: [0, 0, 1], speed: 0.0}",
    "{type: plane, normal: [0, 0, 1], point: initial}",
])
def test_the_yaml_round_trip_of_a_hybrid_task(surface: str, tmp_path: object) -> None:
    text = ("robot: panda\nmetric: M^-2\nstack:\n  - - {name: wipe, type: hybrid_force, frame: panda_pad, force: 8, "
            f"kp: 200, kd: 30, kp_normal: 4, force_gain: 0.0, max_distance: 0.5, reaction: false,\n"
            f"       surface: {surface},\n"
            "       target: {type: sinusoid, center: initial, amplitude: 0.03, frequency: 0.5}}\n")
    first = wbc.load_stack(__import__("yaml").safe_load(text))
    again = wbc.load_stack(wbc.dump_stack(first))
    fresh = wbc.load_stack(__import__("yaml").safe_load(text))
    q, qd = panda().q_rest + 0.01, np.full(7, 0.05)
    assert np.array_equal(again.tick(q, qd, 0.2), fresh.tick(q, qd, 0.2))
    assert wbc.dump_stack(again) == wbc.dump_stack(first)


def test_a_bad_surface_in_a_stack_file_and_a_python_only_surface() -> None:
    base = {"robot": "panda", "stack": [[{"type": "hybrid_force", "frame": PAD, "force": 5, "kp": 1, "kd": 1,
                                          "surface": {"type": "cylinder"}}]]}
    with pytest.raises(SpecError, match="a surface must be a mapping with a type in 'plane', 'sphere', 'velocity'"):
        wbc.load_stack(base)
    base["stack"][0][0]["surface"] = {"type": "sphere", "center": [0, 0, 0], "radius": -1}  # type: ignore[index]
    with pytest.raises(SpecError, match=r"surface.radius.*must be > 0"):
        wbc.load_stack(base)
    ctrl, _ = wipe_controller()
    ctrl.task("wipe").surface = paraboloid()  # type: ignore[attr-defined]
    with pytest.raises(ConfigurationError, match="has no stack-file form; it is defined in Python"):
        wbc.dump_stack(ctrl)
    assert isinstance(paraboloid(), Surface)


def wipe_on_mujoco(friction: float, duration: float = 2.5) -> tuple[wbc.Controller, Record]:
    """tasks/panda_wipe.yaml with its table (friction as given), the circle at 2 s a turn, faded in over 0.5 s."""
    ctrl = wbc.load_stack("panda_wipe")
    task = ctrl.task("wipe")
    assert isinstance(task, HybridForce)
    center = task.target.sample(0.0).position  # type: ignore[union-attr]
    task.set_target(Sinusoid(center, [0.05, 0.05, 0.0], 0.5, [np.pi / 2, 0.0, 0.0], fade_in=0.5))
    options = {**ctrl.simulation.options, "floor_friction": friction}  # type: ignore[union-attr]
    return ctrl, run_closed_loop(ctrl, make_plant("mujoco", ctrl.robot, **options), duration)


def steady(record: Record) -> tuple[np.ndarray, np.ndarray]:
    """The normal force [N] and the pad's distance to its target along the table [m], from t = 1 s."""
    after = record.t >= 1.0
    values, targets = record.traces["wipe"]
    return record.wrenches[PAD][after, 2], np.linalg.norm((targets - values)[after, :2], axis=1)


def test_on_a_frictionless_table_the_normal_force_is_f_d_on_every_tick_and_the_pad_tracks() -> None:
    """Every tick of the steady state within 10 % of F_d (within 0.1 %: the soft contact's lag as the pad moves),
    the pad within 0.1 mm RMS of its circle."""
    _, record = wipe_on_mujoco(0.0)
    assert set(record.status_counts()) == {"solved"}
    force, along = steady(record)
    assert np.all(np.abs(force - 10.0) < 0.10 * 10.0)
    assert np.max(np.abs(force - 10.0)) < 1e-3 * 10.0
    assert np.sqrt(np.mean(along**2)) < 1e-4 and along.max() < 5e-4


def test_on_a_frictional_table_the_steady_normal_force_is_f_d_and_the_pad_tracks() -> None:
    """Friction 0.5: the mean normal force within 10 % of F_d (within 2 %), the pad along its circle within
    0.5 mm RMS; per tick, the force hops between 0 and a few F_d (MuJoCo's sliding contact, next test)."""
    _, record = wipe_on_mujoco(0.5)
    assert set(record.status_counts()) == {"solved"}
    force, along = steady(record)
    assert abs(force.mean() - 10.0) < 0.10 * 10.0
    assert abs(force.mean() - 10.0) < 0.02 * 10.0
    assert np.sqrt(np.mean(along**2)) < 5e-4
    assert force.min() == 0.0 and force.max() > 20.0  # the hop, as MuJoCo makes it without any controller


def test_mujoco_makes_a_point_pressed_with_a_constant_force_hop_when_it_slides() -> None:
    """No wbc here: a 3 kg point (three slides) on MuJoCo's plane, pressed with a constant 10 N and servoed
    along a circle at 5 cm/s. With friction its contact force hops between 0 and 3 F_d though its mean is F_d;
    without friction it is F_d on every step."""
    def contact_forces(condim: int) -> np.ndarray:
        xml = f"""<mujoco><option timestep="0.001" cone="elliptic" impratio="10"/><worldbody>
            <geom type="plane" size="0 0 1" friction="0.5 0.005 0.0001" solref="0.005 1" condim="{condim}"/>
            <body pos="0 0 0.01"><joint type="slide" axis="1 0 0"/><joint type="slide" axis="0 1 0"/>
            <joint type="slide" axis="0 0 1"/><geom type="sphere" size="0.01" mass="3" condim="{condim}"
            friction="0.5 0.005 0.0001" solref="0.005 1"/></body></worldbody></mujoco>"""
        model = mujoco.MjModel.from_xml_string(xml)
        data = mujoco.MjData(model)
        out, wrench = [], np.zeros(6)
        for k in range(2000):
            w = 2 * np.pi / 4
            v = 0.05 * np.array([-np.sin(w * k * 1e-3), np.cos(w * k * 1e-3)])
            data.qfrc_applied[:2] = 300.0 * (v - data.qvel[:2])
            data.qfrc_applied[2] = 3 * 9.81 - 10.0
            mujoco.mj_step(model, data)
            total = 0.0
            for i in range(data.ncon):
                mujoco.mj_contactForce(model, data, i, wrench)
                total += wrench[0]
            out.append(total)
        return np.array(out[500:])

    sliding = contact_forces(3)
    assert abs(sliding.mean() - 10.0) < 0.2 and sliding.min() == 0.0 and sliding.max() > 25.0
    assert np.allclose(contact_forces(1), 10.0, atol=1e-6)


def test_wbc_tasks_and_validate_know_the_new_types(capsys: pytest.CaptureFixture[str]) -> None:
    from wbc.cli import main

    assert main(["tasks"]) == 0
    listing = capsys.readouterr().out
    for name in ("impedance", "hybrid_force", "surface types", "plane", "sphere", "velocity", "tone", "simulation"):
        assert name in listing
    assert "stiffness (P_d: a number, 6 numbers (a diagonal) or a 6x6 matrix" in listing
    for stack, expected in (("panda_wipe", "reads the external wrench (f_ext) at: panda_pad"),
                            ("panda_impedance_M-1", "3 push(es)"), ("muscle_arm_track", "6 muscles")):
        assert main(["validate", stack]) == 0
        assert expected in capsys.readouterr().out
