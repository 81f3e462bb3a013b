"""Floating base with contacts: every tick is dynamically consistent, keeps the contacts, respects the
force cones and the torque limits; with no inequality active it is the equality-constrained closed form."""

from __future__ import annotations

import functools

import numpy as np
import pytest

import wbc
from wbc import errors
from wbc.contacts import Contact6D, PointContact
from wbc.qp.backends import ProxsuiteBackend
from wbc.tasks import CoM, FrameOrientation, Posture, RestPosture

FEET = ("left_sole_link", "right_sole_link")


@functools.cache
def talos() -> wbc.Robot:
    return wbc.load_robot("talos")


def balance(metric: str = "M^-1", cascade: str = "gauss", limits: bool = True, com_offset: float = 0.0,
            posture: bool = True, rest_kp: float = 5.0) -> wbc.Controller:
    """Example 2's stack: level 0 CoM + upright torso, level 1 posture; both feet in 6D contact."""
    robot = talos()
    ctrl = wbc.Controller(robot, metric=metric, cascade=cascade, torque_limits=limits)
    for foot in FEET:
        ctrl.add_contact(Contact6D(foot, lx=0.1, ly=0.05, mu=0.7, f_min=5.0))
    start = robot.terms(robot.q_rest, np.zeros(robot.nv))
    com = CoM(kp=50.0, kd=14.0)
    com.set_target(start.com() + np.array([0.0, com_offset, 0.0]))
    ctrl.add_task(com, level=0, name="com")
    torso = FrameOrientation("torso_2_link", kp=50.0, kd=14.0)
    torso.set_target(start.frame_placement(robot.frame_id("torso_2_link")).rotation.copy())
    ctrl.add_task(torso, level=0, name="upright")
    if posture:
        ctrl.add_task(Posture(robot.q_rest[7:], kp=10.0, kd=6.0), level=1, name="posture")
    ctrl.set_joint_space(RestPosture(robot.q_rest, kp=rest_kp, kd=2.0 * rest_kp**0.5), compensate=True)
    return ctrl


def near_standing(rng: np.random.Generator, joint_noise: float = 0.05, speed: float = 0.2) -> tuple:
    robot = talos()
    q = robot.q_rest.copy()
    q[7:] += rng.uniform(-joint_noise, joint_noise, robot.nu)
    return q, rng.normal(size=robot.nv) * speed


def check_tick(ctrl: wbc.Controller, q: np.ndarray, qd: np.ndarray) -> wbc.TickResult:
    problem = ctrl.build(q, qd, 0.0)
    result = ctrl.solve_problem(problem)
    assert result.status is not wbc.TickStatus.FALLBACK, result.message
    terms, robot = problem.terms, ctrl.robot
    contacts = list(ctrl.contacts.values())
    Jc = np.vstack([c.jacobian(terms) for c in contacts])
    f = np.concatenate([result.forces[name] for name in ctrl.contacts])
    dyn = terms.M @ result.qdd + terms.h - robot.S.T @ result.u - Jc.T @ f
    scale = max(1.0, float(np.max(np.abs(terms.h))))
    assert np.max(np.abs(dyn)) <= 1e-8 * scale  # M qdd + h = S^T tau + Jc^T f
    acc = Jc @ result.qdd + np.concatenate([c.drift(terms) for c in contacts])
    assert np.max(np.abs(acc)) <= 1e-8 * max(1.0, float(np.max(np.abs(result.qdd))))  # feet do not accelerate
    for name, contact in ctrl.contacts.items():
        C, lo, hi = contact.force_bounds(1.0)
        cf = C @ result.forces[name]
        assert np.all(cf >= lo - 1e-6) and np.all(cf <= hi + 1e-6)  # cone, unilateral, centre of pressure
    if ctrl.torque_limits:
        assert np.all(np.abs(result.u) <= robot.effort_limit * (1 + 1e-9))
    return result


@pytest.mark.parametrize("metric", ["M^-2", "M^-1", "I", "torque"])
@pytest.mark.parametrize("cascade, posture", [("gauss", True), ("lexicographic", False)])
def test_every_tick_is_dynamically_consistent(metric: str, cascade: str, posture: bool) -> None:
    rng = np.random.default_rng(0)
    ctrl = balance(metric, cascade, posture=posture)
    for _ in range(8):
        check_tick(ctrl, *near_standing(rng))


@pytest.mark.parametrize("metric", ["M^-2", "M^-1", "I", "torque"])
def test_lexicographic_with_a_conflicting_posture_level_is_consistent(metric: str) -> None:
    """The 32-row posture level conflicts with the contacts; where the levels kept exact turn out to be
    incompatible with the contact bounds, every level is met in least squares instead of falling back."""
    rng = np.random.default_rng(0)
    ctrl = balance(metric, "lexicographic")
    for _ in range(8):
        check_tick(ctrl, *near_standing(rng))


def assert_qp_equals_closed_form(ctrl: wbc.Controller, cascade: str, check_oracle: bool) -> None:
    """On 10 near-standing states where no inequality is active at the closed form's own answer
    (wbc.oracle.hierarchy_closed_form), the QP's torques are the closed form's to 1e-8; at least 5 compared."""
    rng = np.random.default_rng(1)
    compared = 0
    for _ in range(10):
        q, qd = near_standing(rng, joint_noise=0.02, speed=0.05)
        problem = ctrl.build(q, qd, 0.0)
        h = problem.hierarchy
        x_ref = wbc.oracle.hierarchy_closed_form(h.cost, h.reference, (h.equality.E, h.equality.e), h.levels,
                                                 cascade)
        C, lo, hi = h.inequality
        if np.any(C @ x_ref < lo + 1e-6) or np.any(C @ x_ref > hi - 1e-6):
            continue
        compared += 1
        u = ctrl.solve_problem(problem).u
        tau_ref = problem.layout.tau(x_ref)
        assert np.max(np.abs(u - tau_ref)) <= 1e-8 * max(1.0, float(np.max(np.abs(tau_ref))))
        if check_oracle:
            assert np.allclose(ctrl.oracle(q, qd, 0.0), tau_ref, rtol=1e-9, atol=1e-9)
    assert compared >= 5


@pytest.mark.parametrize("metric", ["M^-2", "M^-1", "I", "torque"])
@pytest.mark.parametrize("cascade", ["gauss", "lexicographic"])
def test_qp_equals_the_equality_constrained_closed_form(metric: str, cascade: str) -> None:
    """Contacts fixed, no inequality active (checked on the closed form's own answer): the QP's torques are
    the closed form's (wbc.oracle.hierarchy_closed_form: elimination of the dynamics and contact equalities,
    then the metric-weighted laws), for every metric ``N`` on the actuated torques. The default solver: the
    first tick by proxsuite, the next ones by the previous tick's active set where the KKT conditions allow."""
    assert_qp_equals_closed_form(balance(metric, cascade, limits=False, posture=False), cascade, check_oracle=True)


@pytest.mark.parametrize("cascade", ["gauss", "lexicographic"])
def test_the_squared_inverse_inertia_is_exact_whatever_the_backend(cascade: str) -> None:
    """N = M^-2 on Talos, the worst-conditioned metric: with proxsuite as the backend too, the torques are the
    equality-constrained closed form's to 1e-8 (no QP runs where no inequality binds: the exact solve does; with
    proxsuite's iterations alone this was ~1.1e-8)."""
    ctrl = balance("M^-2", cascade, limits=False, posture=False)
    ctrl.backend = ProxsuiteBackend()
    assert_qp_equals_closed_form(ctrl, cascade, check_oracle=False)


def test_the_metrics_distribute_the_torques_differently() -> None:
    """Same tasks and state, different N: different torques, each the N-closest to u1 (closed form above)."""
    rng = np.random.default_rng(2)
    q, qd = near_standing(rng, 0.02, 0.05)
    torques = [balance(m, limits=False, posture=False).tick(q, qd, 0.0) for m in ("M^-2", "M^-1", "I", "torque")]
    for i in range(4):
        for j in range(i):
            assert np.max(np.abs(torques[i] - torques[j])) > 1e-3


def test_lower_levels_never_degrade_balance_lexicographic() -> None:
    rng = np.random.default_rng(3)
    with_posture, without = balance(cascade="lexicographic"), balance(cascade="lexicographic", posture=False)
    for _ in range(5):
        q, qd = near_standing(rng)
        r1, r2 = with_posture.solve(q, qd, 0.0), without.solve(q, qd, 0.0)
        assert r1.residuals[0] <= r2.residuals[0] + 1e-7 * (1.0 + r2.residuals[0])


def test_bad_contacts() -> None:
    ctrl = wbc.Controller(talos())
    with pytest.raises(errors.FrameNotFound, match="left_sole_link"):
        ctrl.add_contact(Contact6D("left_foot_sole", lx=0.1, ly=0.05))
    with pytest.raises(errors.ConfigurationError, match="mu"):
        Contact6D("left_sole_link", lx=0.1, ly=0.05, mu=0.0)
    with pytest.raises(errors.ConfigurationError, match="mu"):
        PointContact("left_sole_link", mu=-1.0)
    with pytest.raises(errors.ConfigurationError, match="f_max"):
        PointContact("left_sole_link", f_min=10.0, f_max=5.0)
    ctrl.add_contact(PointContact("left_sole_link"))
    with pytest.raises(errors.ConfigurationError, match="exists already"):
        ctrl.add_contact(PointContact("left_sole_link"))
    with pytest.raises(errors.ConfigurationError, match="no contact named 'hand'"):
        ctrl.remove_contact("hand")


def test_contacts_that_cannot_carry_the_robot_never_give_nan() -> None:
    """Feet allowed at most 10 N each: the 90 kg robot cannot be supported; the tick says so, finitely."""
    robot = talos()
    ctrl = wbc.Controller(robot, torque_limits=True)
    for foot in FEET:
        ctrl.add_contact(Contact6D(foot, lx=0.1, ly=0.05, f_max=10.0))
    com = CoM(kp=50.0, kd=14.0)
    com.set_target(robot.terms(robot.q_rest, np.zeros(robot.nv)).com().copy())
    ctrl.add_task(com)
    result = ctrl.solve(robot.q_rest, np.zeros(robot.nv), 0.0)
    assert result.status in (wbc.TickStatus.LEAST_SQUARES, wbc.TickStatus.FALLBACK)
    assert np.all(np.isfinite(result.u))
    if result.status is wbc.TickStatus.LEAST_SQUARES:
        assert result.residuals[0] > 1.0  # the CoM cannot be held: it falls
        assert all(f[2] <= 10.0 + 1e-6 for f in result.forces.values())


def flat_standing_start(robot: wbc.Robot) -> np.ndarray:
    """q_rest with the ankle rolls zeroed (half-sitting rolls the soles by 1.7 mrad) and the soles at z = 0."""
    q = robot.q_rest.copy()
    for joint in ("leg_left_6_joint", "leg_right_6_joint"):
        q[robot.configuration_indices([joint])] = 0.0
    terms = robot.terms(q, np.zeros(robot.nv))
    q[2] -= min(float(terms.frame_placement(robot.frame_id(f)).translation[2]) for f in FEET)
    return q


def test_standing_on_mujoco_for_5_s() -> None:
    """Level 0: CoM and pelvis pose held; joint space: rest posture; both soles in 6D contact; torque limits;
    metric 'torque' (the coupled M^-1 metric lets the upper body run away, see the issue note). On MuJoCo at
    1 kHz for 5 s: the base stays within 1 cm of its start and the feet neither slip nor lift by 1 mm."""
    from wbc.sim import make_plant
    from wbc.tasks import FramePose

    robot = wbc.load_robot("talos")
    q0 = flat_standing_start(robot)
    start = robot.terms(q0, np.zeros(robot.nv))
    feet0 = [start.frame_placement(robot.frame_id(f)).translation.copy() for f in FEET]
    ctrl = wbc.Controller(robot, metric="torque", torque_limits=True)
    for foot in FEET:
        ctrl.add_contact(Contact6D(foot, lx=0.1, ly=0.05, mu=0.7, f_min=5.0))
    com = CoM(kp=50.0, kd=14.0)
    com.set_target(start.com().copy())
    ctrl.add_task(com, level=0)
    pelvis = FramePose("base_link", kp=50.0, kd=14.0)
    pelvis.set_target(start.frame_placement(robot.frame_id("base_link")))
    ctrl.add_task(pelvis, level=0)
    ctrl.set_joint_space(RestPosture(q0, kp=100.0, kd=20.0), compensate=True)
    plant = make_plant("mujoco", robot, dt=1e-3)
    q, qd = q0.copy(), np.zeros(robot.nv)
    plant.reset(q, qd)
    worst_base = worst_foot = 0.0
    statuses: dict[str, int] = {}
    for k in range(5000):
        result = ctrl.solve(q, qd, k * 1e-3)
        statuses[result.status.value] = statuses.get(result.status.value, 0) + 1
        q, qd = plant.step(result.u)
        if k % 50 == 0:
            terms = robot.terms(q, qd)
            worst_base = max(worst_base, float(np.linalg.norm(q[:3] - q0[:3])))
            for f, p0 in zip(FEET, feet0, strict=True):
                worst_foot = max(worst_foot, float(np.linalg.norm(terms.frame_placement(robot.frame_id(f)).translation
                                                                   - p0)))
    assert statuses.get("fallback", 0) == 0, statuses
    assert worst_base < 0.01, worst_base
    assert worst_foot < 0.001, worst_foot
    assert all(force[2] > 100.0 for force in plant.contact_forces().values())  # both feet carry load


def test_a_saved_tick_replays_with_its_semantics_and_its_torques(tmp_path) -> None:
    """Hierarchy.save / load keep bound_every_level and the metric's factor; a built problem is not changed by a
    later build (the torque map's offset is a copy, not pinocchio's data.nle)."""
    rng = np.random.default_rng(6)
    ctrl = balance("M^-1", "gauss", posture=False)
    q, qd = near_standing(rng, joint_noise=0.02, speed=0.05)
    problem = ctrl.build(q, qd, 0.0)
    result = ctrl.solve_problem(problem)
    assert result.status is wbc.TickStatus.SOLVED  # a least-squares tick is defined to ~1e-4 only (known)
    first = result.u
    ctrl.build(*near_standing(rng), 0.0)  # overwrites the robot's pinocchio data
    np.testing.assert_allclose(ctrl.solve_problem(problem).u, first, rtol=1e-9, atol=1e-9)
    path = tmp_path / "tick.npz"
    problem.hierarchy.save(path)
    again = wbc.cascade.Hierarchy.load(path)
    assert again.bound_every_level and again.cost_factor is None is problem.hierarchy.cost_factor
    replayed = wbc.solve_cascade(again, "gauss", ctrl.backend)
    np.testing.assert_allclose(problem.layout.tau(replayed.x), first, rtol=1e-9, atol=1e-9)


def test_cached_contact_bounds_are_read_only_and_follow_the_parameters() -> None:
    contact = Contact6D("left_sole_link", lx=0.1, ly=0.05, mu=0.7)
    C, _, hi = contact.force_bounds(1.0)
    with pytest.raises(ValueError):
        hi[0] = -1.0
    contact.mu = 0.1
    C2, _, _ = contact.force_bounds(1.0)
    assert not np.array_equal(C, C2)


def test_a_kept_support_follows_every_change_of_the_contacts() -> None:
    """The inequality rows a controller keeps from tick to tick (wbc.floating.Support) are those a fresh
    controller builds, after a friction change, a ramp, a removal and a change of the torque limits."""
    ctrl = balance()
    q, qd = near_standing(np.random.default_rng(3))

    def same_as_fresh(t: float, changes) -> None:
        fresh = balance()
        changes(fresh)
        kept, new = ctrl.build(q, qd, t).hierarchy, fresh.build(q, qd, t).hierarchy
        assert kept.inequality is not None and new.inequality is not None
        for a, b in zip(kept.inequality, new.inequality, strict=True):
            assert a.flags.writeable and np.array_equal(a, b)  # the tick's own copy, the same rows
        assert np.array_equal(kept.equality.E, new.equality.E)

    def friction(c: wbc.Controller) -> None:
        c.contacts["left_sole_link"].mu = 0.3

    def ramp_out(c: wbc.Controller) -> None:
        friction(c)
        c.remove_contact("right_sole_link", t=0.0, duration=1.0)

    def without_torque_limits(c: wbc.Controller) -> None:
        ramp_out(c)
        c.torque_limits = False

    same_as_fresh(0.0, lambda c: None)
    ctrl.build(q, qd, 0.0).hierarchy.inequality[0][0, 0] = 1e9  # a tick's copy written: the next is unharmed
    same_as_fresh(0.0, lambda c: None)
    friction(ctrl)
    same_as_fresh(0.0, friction)
    ctrl.remove_contact("right_sole_link", t=0.0, duration=1.0)
    for t in (0.25, 0.5):
        same_as_fresh(t, ramp_out)
    ctrl.torque_limits = False
    same_as_fresh(0.5, without_torque_limits)
    kept = ctrl.build(q, qd, 2.0).hierarchy  # the ramp is over: one foot left
    assert kept.equality.E.shape[0] == 6 + 6
