"""Plants (pinocchio ABA, MuJoCo from MjSpec), the closed-loop runner and its Record."""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np
import pinocchio as pin
import pytest
from conftest import shipped_robot

import wbc
from wbc.controller import TickResult, TickStatus
from wbc.errors import ConfigurationError, InvalidState, ShapeError, UnknownChoiceError, WbcError
from wbc.sim import MujocoPlant, PinocchioPlant, PlantDiverged, Record, make_plant, run_closed_loop
from wbc.tasks import FramePosition, RestPosture
from wbc.trajectories import FigureEight


def energy(model: pin.Model, data: pin.Data, q: np.ndarray, qd: np.ndarray) -> tuple[float, float]:
    """Kinetic and total (kinetic + potential) energy [J]."""
    kinetic = float(pin.computeKineticEnergy(model, data, q, qd))
    return kinetic, kinetic + float(pin.computePotentialEnergy(model, data, q))


def free_fall_energy_drift(dt: float, duration: float = 1.0, friction: float = 0.0) -> tuple[float, float, float]:
    """Panda, u = 0, gravity on, from q_rest at rest: (max |E - E0|, max kinetic energy, E_end - E0)."""
    robot = shipped_robot("panda")
    plant = PinocchioPlant(robot, dt=dt, friction=friction)
    data = plant.model.createData()
    plant.reset(robot.q_rest, np.zeros(robot.nv))
    _, e0 = energy(plant.model, data, robot.q_rest, np.zeros(robot.nv))
    u = np.zeros(robot.nu)
    drift, t_max, e = 0.0, 0.0, e0
    for _ in range(round(duration / dt)):
        q, qd = plant.step(u)
        kinetic, e = energy(plant.model, data, q, qd)
        drift, t_max = max(drift, abs(e - e0)), max(t_max, kinetic)
    return drift, t_max, e - e0


def test_semi_implicit_euler_conserves_energy() -> None:
    """Measured on panda over 1 s of free fall: max |dE| = 0.19 J (0.24 % of the peak kinetic energy,
    79 J) at dt = 1e-4, 3.2 J (3.9 %) at dt = 1e-3, i.e. first order in dt, as expected of the method."""
    drift, t_max, _ = free_fall_energy_drift(1e-4)
    assert t_max > 20.0  # the arm really falls and swings
    assert drift < 0.005 * t_max, (drift, t_max)
    coarse, _, _ = free_fall_energy_drift(1e-3)
    assert coarse > 5 * drift  # the error shrinks with dt: consistent integration, not a lucky cancellation


def test_viscous_friction_dissipates_energy() -> None:
    _, _, change = free_fall_energy_drift(1e-3, duration=0.5, friction=2.0)
    drift, _, _ = free_fall_energy_drift(1e-3, duration=0.5)
    assert change < -5.0 and change < -5 * drift


@pytest.mark.parametrize("name", ["panda", "talos_arm"])
def test_pinocchio_and_mujoco_agree_on_a_free_motion(name: str) -> None:
    """Same state, u = G(q) + a small torque, 0.2 s at 1 ms: the two simulators agree to ~1e-14."""
    robot = shipped_robot(name)
    rng = np.random.default_rng(7)
    q0 = robot.q_rest + rng.uniform(-0.3, 0.3, robot.nq)
    qd0 = rng.uniform(-0.5, 0.5, robot.nv)
    plants = [make_plant("pinocchio", robot), make_plant("mujoco", robot)]
    data = robot.model.createData()
    states = []
    for plant in plants:
        plant.reset(q0, qd0)
        q, qd = q0, qd0
        for k in range(200):
            u = pin.computeGeneralizedGravity(robot.model, data, q) + 0.5 * np.sin(0.01 * k + np.arange(robot.nu))
            q, qd = plant.step(u)
        states.append((q, qd, plant.t))
    (qp, vp, tp), (qm, vm, tm) = states
    assert np.max(np.abs(qp - q0)) > 0.05  # it moved
    assert np.max(np.abs(qp - qm)) < 1e-9
    assert np.max(np.abs(vp - vm)) < 1e-8
    assert tp == pytest.approx(0.2) and tm == pytest.approx(0.2)


def branched_robot() -> wbc.Robot:
    """A tree whose pinocchio joint order (1, 2, 3, 4) is not MuJoCo's depth-first order (1, 2, 4, 3),
    with every supported joint kind: aligned and unaligned revolute, prismatic, unbounded revolute."""
    rng = np.random.default_rng(3)
    model = pin.Model()

    def add(parent: int, joint: Any, name: str) -> int:
        placement = pin.SE3(pin.exp3(rng.normal(size=3) * 0.4), rng.uniform(-0.2, 0.2, 3))
        j = int(model.addJoint(parent, joint, placement, name))
        box = pin.Inertia.FromBox(float(rng.uniform(0.5, 2)), *rng.uniform(0.05, 0.3, 3))  # a physical inertia
        model.appendBodyToJoint(j, box, pin.SE3(pin.exp3(rng.normal(size=3)), rng.uniform(-0.1, 0.1, 3)))
        return j

    a = add(0, pin.JointModelRY(), "a")
    b = add(a, pin.JointModelRevoluteUnaligned(np.array([0.6, 0.0, -0.8])), "b")
    add(0, pin.JointModelPrismaticUnaligned(np.array([0.0, 0.6, 0.8])), "c")
    add(b, pin.JointModelRUBZ(), "d")
    model.armature[:] = [0.01, 0.0, 0.02, 0.0]
    return wbc.Robot.from_pinocchio(model, name="branched")


def test_mujoco_maps_joint_order_and_joint_kinds() -> None:
    robot = branched_robot()
    mujoco_plant = MujocoPlant(robot)
    assert [mujoco_plant.mj_model.joint(i).name for i in range(4)] == ["a", "b", "d", "c"]  # MuJoCo's own order
    pin_plant = PinocchioPlant(robot)
    rng = np.random.default_rng(0)
    for _ in range(3):
        q, qd = robot.random_state(rng)
        u = rng.normal(size=robot.nu)
        np.testing.assert_allclose(mujoco_plant.acceleration(q, qd, u), pin_plant.acceleration(q, qd, u),
                                   rtol=1e-9, atol=1e-9)
    q0, qd0 = robot.random_state(rng)
    ends = []
    for plant in (mujoco_plant, pin_plant):
        plant.reset(q0, qd0)
        for _ in range(100):
            q, _ = plant.step(np.zeros(robot.nu))
        ends.append(q)
    assert robot.nq == 5  # the unbounded joint has (cos, sin) in pinocchio, an angle in MuJoCo
    np.testing.assert_allclose(ends[0], ends[1], atol=1e-9)


@pytest.mark.parametrize("integrator", ["euler", "implicitfast", "rk4"])
def test_mujoco_plant_step_is_mj_step(integrator: str) -> None:
    """The plant's step (own state checks, then MuJoCo's integrator) is bit for bit ``mj_step``."""
    import mujoco

    robot = shipped_robot("talos_arm")
    plant = MujocoPlant(robot, integrator=integrator)
    data = mujoco.MjData(plant.mj_model)
    q0, qd0 = robot.q_rest + 0.2, np.linspace(-1, 1, robot.nv)
    plant.reset(q0, qd0)
    data.qpos[:], data.qvel[:] = q0, qd0  # one chain: MuJoCo's order is pinocchio's
    for k in range(50):
        u = np.sin(0.1 * k + np.arange(robot.nu))
        q, qd = plant.step(u)
        data.ctrl[:] = u
        mujoco.mj_step(plant.mj_model, data)
    np.testing.assert_array_equal(q, data.qpos)
    np.testing.assert_array_equal(qd, data.qvel)


def test_mujoco_floating_base_needs_its_contact_frames() -> None:
    """A floating base without sole frames (and no contact_boxes) is refused, naming the fix."""
    model = pin.Model()
    j = model.addJoint(0, pin.JointModelFreeFlyer(), pin.SE3.Identity(), "root")
    model.appendBodyToJoint(j, pin.Inertia.Random(), pin.SE3.Identity())
    robot = wbc.Robot.from_pinocchio(model)
    with pytest.raises(ConfigurationError, match=r"names no feet .*pass contact_boxes="):
        make_plant("mujoco", robot)


def test_model_error_changes_the_plant_and_only_the_plant() -> None:
    robot = shipped_robot("panda")
    before = [(float(i.mass), np.array(i.lever), np.array(i.inertia)) for i in robot.model.inertias]
    rng = np.random.default_rng(1)
    q, qd = robot.random_state(rng)
    u = rng.normal(size=robot.nu) * 5
    exact = pin.aba(robot.model, robot.model.createData(), q, qd, u)

    wrong = PinocchioPlant(robot, model_error=0.2, seed=3)
    assert wrong.model is not robot.model
    qdd = wrong.acceleration(q, qd, u)
    assert np.linalg.norm(qdd - exact) > 1e-2 * np.linalg.norm(exact)
    ratios = [wrong.model.inertias[j].mass / robot.model.inertias[j].mass for j in range(1, robot.model.njoints)]
    assert all(0.8 <= r <= 1.2 for r in ratios) and len(set(ratios)) == len(ratios)
    # the controller's model is untouched
    after = [(float(i.mass), np.array(i.lever), np.array(i.inertia)) for i in robot.model.inertias]
    for (m0, c0, i0), (m1, c1, i1) in zip(before, after, strict=True):
        assert m0 == m1 and np.array_equal(c0, c1) and np.array_equal(i0, i1)
    np.testing.assert_array_equal(pin.aba(robot.model, robot.model.createData(), q, qd, u), exact)
    # seeded: same seed, same plant; another seed, another plant; no error, the exact model
    np.testing.assert_array_equal(PinocchioPlant(robot, model_error=0.2, seed=3).acceleration(q, qd, u), qdd)
    assert not np.allclose(PinocchioPlant(robot, model_error=0.2, seed=4).acceleration(q, qd, u), qdd)
    np.testing.assert_allclose(PinocchioPlant(robot).acceleration(q, qd, u), exact, rtol=1e-12, atol=1e-12)


def test_friction_is_viscous_on_the_joints() -> None:
    robot = shipped_robot("panda")
    q, qd = robot.q_rest, np.linspace(-1, 1, robot.nv)
    u = np.zeros(robot.nu)
    terms = robot.terms(q, qd)
    delta = PinocchioPlant(robot, friction=3.0).acceleration(q, qd, u) - PinocchioPlant(robot).acceleration(q, qd, u)
    np.testing.assert_allclose(delta, terms.Minv @ (-3.0 * qd), rtol=1e-9, atol=1e-9)


def figure_eight_controller(robot: wbc.Robot, metric: str) -> wbc.Controller:
    hand = FramePosition("panda_hand", kp=400.0, kd=40.0)
    center = robot.terms(robot.q_rest, np.zeros(robot.nv)).frame_placement(robot.frame_id("panda_hand")).translation
    hand.set_target(FigureEight(center=np.array(center), width=0.1, height=0.1, period=4.0))
    ctrl = wbc.Controller(robot, metric=metric)
    ctrl.add_task(hand, name="hand")
    ctrl.set_joint_space(RestPosture(robot.q_rest, 10.0, 6.0), compensate=True)
    return ctrl


@pytest.mark.parametrize("metric", ["M^-2", "M^-1", "I"])
def test_runner_tracks_a_figure_eight_with_a_perfect_model(metric: str) -> None:
    """RMS 0.94 mm over 1 s, all of it the start-up transient: the robot starts at rest while the
    reference moves at 0.18 m/s; after 0.5 s the error is below 0.03 mm."""
    robot = shipped_robot("panda")
    rec = run_closed_loop(figure_eight_controller(robot, metric), make_plant("pinocchio", robot), 1.0)
    assert len(rec) == 1000 and rec.q.shape == (1000, 7) and rec.u.shape == (1000, 7)
    np.testing.assert_allclose(rec.t, np.arange(1000) * 1e-3)
    assert rec.rms_error("hand") < 1e-3
    assert rec.rms_error("err:hand") == rec.rms_error("hand")
    assert np.max(rec.error("hand")[rec.t >= 0.5]) < 1e-4
    assert set(rec.status) == {TickStatus.SOLVED.value}
    assert np.all(rec.solve_us > 0)
    assert "hand: RMS error" in rec.summary()


def test_runner_on_mujoco_matches_the_pinocchio_run() -> None:
    robot = shipped_robot("panda")
    runs = [run_closed_loop(figure_eight_controller(robot, "M^-1"), make_plant(name, robot), 0.3)
            for name in ("pinocchio", "mujoco")]
    np.testing.assert_allclose(runs[0].q, runs[1].q, atol=1e-9)
    np.testing.assert_allclose(runs[0].errors["hand"], runs[1].errors["hand"], atol=1e-9)


@pytest.mark.parametrize("suffix", [".csv", ".npz"])
def test_record_save_load_round_trip(tmp_path: Path, suffix: str) -> None:
    robot = shipped_robot("panda")
    ctrl = figure_eight_controller(robot, "M^-1")
    path = tmp_path / "logs" / f"run{suffix}"
    rec = run_closed_loop(ctrl, make_plant("pinocchio", robot), 0.02, log_path=path)
    assert path.is_file()
    back = Record.load(path)
    assert len(back) == len(rec) == 20
    for name in ("t", "q", "qd", "u", "solve_us"):
        np.testing.assert_array_equal(getattr(back, name), getattr(rec, name))
    assert list(back.errors) == ["hand"]
    np.testing.assert_array_equal(back.errors["hand"], rec.errors["hand"])
    np.testing.assert_array_equal(back.status, rec.status)
    np.testing.assert_array_equal(back.build_us, rec.build_us)
    assert back.joint_names == robot.joint_names
    if suffix == ".npz":
        assert back.meta == rec.meta and back.units == {"hand": "m"}
    for kind in range(2):  # the hand's position and its target on the figure eight
        np.testing.assert_array_equal(back.traces["hand"][kind], rec.traces["hand"][kind])
    target = ctrl.task("hand").target  # type: ignore[attr-defined]
    np.testing.assert_allclose(rec.traces["hand"][1], [target.sample(t).position for t in rec.t], atol=1e-15)
    if suffix == ".csv":  # the joints by name, the task values and targets, the three times
        lines = path.read_text().splitlines()
        joints = [f"panda_joint{i}" for i in range(1, 8)]
        assert lines[0].split(",") == ["t", *(f"q:{j}" for j in joints), *(f"qd:{j}" for j in joints),
                                       *(f"u:{j}" for j in joints), "err:hand", *(f"value:hand:{i}" for i in range(3)),
                                       *(f"target:hand:{i}" for i in range(3)), "build_us", "solve_us", "tick_us",
                                       "status"]
    with pytest.raises(ConfigurationError, match=r"\.csv or \.npz"):
        rec.save(tmp_path / "run.txt")
    with pytest.raises(ConfigurationError, match="recorded tasks are: 'hand'"):
        rec.rms_error("elbow")


def test_disabled_task_errors_are_nan(tmp_path: Path) -> None:
    robot = shipped_robot("panda")
    ctrl = figure_eight_controller(robot, "M^-1")
    ctrl.disable("hand")
    rec = run_closed_loop(ctrl, make_plant("pinocchio", robot), 0.01)
    assert np.all(np.isnan(rec.errors["hand"])) and math.isnan(rec.rms_error("hand"))


def test_bad_input_raises() -> None:
    robot = shipped_robot("panda")
    ctrl = figure_eight_controller(robot, "M^-1")
    plant = make_plant("pinocchio", robot)
    for duration in (0.0, -1.0, math.nan, math.inf, "long"):
        with pytest.raises(ConfigurationError, match="duration"):
            run_closed_loop(ctrl, plant, duration)  # type: ignore[arg-type]
    with pytest.raises(UnknownChoiceError, match="'pinocchio', 'mujoco'") as info:
        make_plant("bullet", robot)
    assert info.value.valid == ("pinocchio", "mujoco")
    with pytest.raises(ConfigurationError, match="valid options are: model_error, friction, seed"):
        make_plant("pinocchio", robot, integrator="rk4")
    with pytest.raises(UnknownChoiceError, match="integrator"):
        make_plant("mujoco", robot, integrator="verlet")
    for kwargs in ({"dt": 0.0}, {"dt": -1e-3}, {"model_error": 1.5}, {"model_error": -0.1}, {"friction": -1.0}):
        with pytest.raises(ConfigurationError):
            make_plant("pinocchio", robot, **kwargs)  # type: ignore[arg-type]
    with pytest.raises(ShapeError, match=r"shape \(7,\)"):
        plant.step(np.zeros(6))
    with pytest.raises(InvalidState, match="q0"):
        run_closed_loop(ctrl, plant, 0.1, q0=np.zeros(6))
    with pytest.raises(ConfigurationError, match="does not match"):
        run_closed_loop(ctrl, make_plant("pinocchio", branched_robot()), 0.1)
    with pytest.raises(ConfigurationError, match="log_path"):
        run_closed_loop(ctrl, plant, 0.1, log_path="run.json")


def test_progress_reports(capsys: pytest.CaptureFixture[str]) -> None:
    robot = shipped_robot("panda")
    ctrl = figure_eight_controller(robot, "M^-1")
    calls: list[tuple[int, int]] = []
    run_closed_loop(ctrl, make_plant("pinocchio", robot), 0.2, progress=lambda k, n: calls.append((k, n)))
    assert calls[-1] == (200, 200) and all(n == 200 for _, n in calls) and len(calls) >= 10
    assert [k for k, _ in calls] == sorted(k for k, _ in calls)
    run_closed_loop(ctrl, make_plant("pinocchio", robot), 0.2, progress=True)
    lines = capsys.readouterr().err.strip().splitlines()  # not a terminal: the bar's final state, once
    assert len(lines) == 1 and "200/200 ticks" in lines[0]


def huge_after(ctrl: wbc.Controller, ticks: int, monkeypatch: pytest.MonkeyPatch) -> None:
    """Make ``ctrl.solve_problem`` (what the runner calls after ``build``) return 1e200 N m torques
    from tick ``ticks`` on."""
    real = ctrl.solve_problem
    count = [0]

    def solve_problem(problem: Any) -> TickResult:
        count[0] += 1
        result = real(problem)
        return result if count[0] <= ticks else result._replace(u=np.full(ctrl.robot.nu, 1e200))

    monkeypatch.setattr(ctrl, "solve_problem", solve_problem)


@pytest.mark.parametrize("plant_name", ["pinocchio", "mujoco"])
def test_diverging_plant_stops_cleanly(plant_name: str, tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.chdir(tmp_path)
    robot = shipped_robot("panda")
    ctrl = figure_eight_controller(robot, "M^-1")
    huge_after(ctrl, 30, monkeypatch)
    log = tmp_path / "diverged.csv"
    with pytest.raises(PlantDiverged, match="diverged at tick") as info:
        run_closed_loop(ctrl, make_plant(plant_name, robot), 1.0, log_path=log)
    err = info.value
    assert isinstance(err, WbcError)
    rec = err.record
    assert 30 < len(rec) < 40 and err.tick == len(rec)
    assert np.all(np.isfinite(rec.q)) and np.all(np.isfinite(rec.qd)) and np.all(np.isfinite(rec.t))
    saved = Record.load(log)
    assert len(saved) == len(rec)
    np.testing.assert_array_equal(saved.q, rec.q)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["diverged.csv"]  # e.g. no MUJOCO_LOG.TXT


def test_a_too_coarse_plant_diverges() -> None:
    """dt = 1 s with kp = 400: the discrete loop is unstable and blows up within a few dozen ticks."""
    robot = shipped_robot("panda")
    with pytest.raises(PlantDiverged) as info:
        run_closed_loop(figure_eight_controller(robot, "M^-1"), PinocchioPlant(robot, dt=1.0), 1000.0)
    assert 0 < len(info.value.record) < 1000


def test_a_joint_whose_effort_limit_is_the_largest_float_is_watched_without_a_warning() -> None:
    """pinocchio's default effort limit of a model made by hand is the largest float (finite): watching it made
    its margin overflow, with numpy's warning on every such run (examples/example1_prismatic.py); the margin is
    inf, and a command past nothing is never flagged."""
    import warnings

    from wbc.sim.runner import _EffortWatch

    robot = wbc.load_robot("panda")  # (its own: the shipped one of conftest is shared by the tests)
    robot.effort_limit = np.full(robot.nu, np.finfo(float).max)
    ctrl = wbc.Controller(robot, torque_limits=False)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        watch = _EffortWatch(ctrl)
        watch.check(np.full(robot.nu, 1e300), 0.0)
    assert watch.armed and np.all(np.isinf(watch.margin))
