"""Example 2 on Talos in MuJoCo (wbc.experiments.balance): a robot at rest is commanded no acceleration,
the sway stack runs 10 s without falling, lower levels never degrade balance, and a foot is lifted
after its contact is ramped out without a torque jump."""

from __future__ import annotations

import functools

import numpy as np
import pinocchio as pin
import pytest

import wbc
from wbc.experiments.balance import balance_controller, run_foot_lift, run_sway, standing_start


@functools.cache
def talos() -> wbc.Robot:
    return wbc.load_robot("talos")


@pytest.mark.parametrize("metric", ["M^-2", "M^-1", "I", "torque"])
def test_a_robot_at_rest_on_its_targets_is_commanded_no_acceleration(metric: str) -> None:
    """With the contacts carrying the static share in the joint-space reference, x = (0, f_0) is feasible
    at zero cost, so qdd = 0 for every metric (without it, M^-1 commanded up to 5.8 rad/s^2 at rest)."""
    robot = talos()
    ctrl = balance_controller(robot, metric)
    problem = ctrl.build(standing_start(robot), np.zeros(robot.nv), 0.0)
    result = ctrl.solve_problem(problem)
    assert result.status is wbc.TickStatus.SOLVED
    # in joint-force units (a light wrist's acceleration is large for a tiny torque error): M qdd [N m]
    assert np.max(np.abs(problem.terms.M @ result.qdd)) < 1e-6
    weight = sum(f[2] for f in result.forces.values())
    assert weight == pytest.approx(pin.computeTotalMass(robot.model) * 9.81, rel=1e-6)


def test_the_sway_stack_runs_10_s_on_mujoco() -> None:
    """tasks/talos_balance.yaml (lexicographic): balance > 5 cm, 0.5 Hz CoM sway > rest posture."""
    ctrl = wbc.load_stack("talos_balance")
    run = run_sway(ctrl, 10.0)
    assert not run.fell and len(run.t) == 10000
    assert run.count(wbc.TickStatus.FALLBACK) == 0
    assert run.rms("com_height") < 1e-4 and run.rms("upright") < 1e-3  # level 0 [m], [rad]
    assert run.rms("sway") < 1e-3  # level 1 [m]: the CoM follows the 5 cm sway
    assert max(run.foot_motion.values()) < 1e-3  # the soles neither slip nor lift


def test_the_sway_stack_under_gauss_keeps_its_balance_for_10_s() -> None:
    """The same stack by Prop. 4: level 0 is met; the levels below are disturbed by it (the sway error is
    ~1.5 cm RMS against 4e-5 m lexicographic, the posture drifts), as gauss semantics allow. The soles creep
    0.12-0.15 mm over the 10 s (0.14-0.15 mm lexicographic; four runs from starts 1e-9 rad apart): checked
    below 1 mm. Before the sole's exact wrench cone and the cascade's tie-break QP (which fixes the internal
    force between the feet), a sole slid 1.3-5.0 mm here, and machines differed."""
    ctrl = wbc.load_stack("talos_balance")
    ctrl.cascade = "gauss"
    run = run_sway(ctrl, 10.0)
    assert not run.fell and len(run.t) == 10000
    assert run.count(wbc.TickStatus.FALLBACK) == 0
    assert run.rms("com_height") < 1e-3 and run.rms("upright") < 1e-3
    assert run.rms("sway") < 0.05
    assert max(run.foot_motion.values()) < 1e-3


def test_lower_levels_never_degrade_balance_in_the_sway_stack() -> None:
    """Lexicographic: level 0's residual is the same with the gait and posture levels as without them."""
    full = wbc.load_stack("talos_balance")
    alone = wbc.load_stack("talos_balance")
    alone.disable("sway")
    alone.disable("posture")
    robot = full.robot
    rng = np.random.default_rng(4)
    for _ in range(6):
        q = standing_start(robot)
        q[7:] += rng.uniform(-0.02, 0.02, robot.nu)
        qd, t = rng.normal(size=robot.nv) * 0.02, float(rng.uniform(0.0, 6.0))
        with_lower, without = full.solve(q, qd, t), alone.solve(q, qd, t)
        assert with_lower.status is not wbc.TickStatus.FALLBACK
        assert with_lower.residuals[0] <= without.residuals[0] + 1e-7 * (1.0 + without.residuals[0])


def test_a_foot_is_lifted_after_its_contact_is_ramped_out() -> None:
    """CoM over the right foot, left contact ramped out over 0.2 s, then the left sole lifted 5 cm: no tick
    changes any torque by more than 5 N m around the switch (removing the contact at once jumps by ~69 N m),
    and the robot stands on its right foot."""
    robot = talos()
    ramped = run_foot_lift(robot, ramp=0.2)
    assert not ramped.run.fell and ramped.run.count(wbc.TickStatus.FALLBACK) == 0
    assert ramped.lift_height == pytest.approx(0.05, abs=5e-3)
    assert ramped.run.foot_motion["right_sole_link"] < 1e-3
    switch = ramped.steps_between(ramped.ramp[0], ramped.ramp[1] + 0.01)
    assert switch.max() < 5.0
    instant = run_foot_lift(robot, ramp=0.0)
    jump = instant.steps_between(instant.ramp[0], instant.ramp[0] + 0.01).max()
    assert not instant.run.fell
    assert jump > 10.0 * switch.max()


def test_static_share_is_the_weighted_least_norm_support() -> None:
    """f_0 = argmin sum f_j^2 / w_j s.t. J_b^T f = h_b, against the KKT system of that problem; a contact at
    weight 0 carries nothing; one point contact (rank 3) gets the least-squares share."""
    from wbc.floating import static_share

    rng = np.random.default_rng(5)
    for _ in range(20):
        Jb, h = rng.normal(size=(12, 6)), rng.normal(size=6) * 100
        w = rng.uniform(0.1, 1.0, 12)
        kkt = np.block([[np.diag(2.0 / w), Jb], [Jb.T, np.zeros((6, 6))]])
        expected = np.linalg.solve(kkt, np.concatenate([np.zeros(12), h]))[:12]
        np.testing.assert_allclose(static_share(Jb, h, w), expected, rtol=1e-9, atol=1e-9)
        w[6:] = 0.0
        half = static_share(Jb, h, w)
        assert np.all(half[6:] == 0.0) and np.allclose(Jb.T @ half, h)
    Jp, h = rng.normal(size=(3, 6)), rng.normal(size=6)
    np.testing.assert_allclose(static_share(Jp, h, np.ones(3)), np.linalg.lstsq(Jp.T, h, rcond=None)[0])


def test_contact_force_tasks_set_the_force_distribution() -> None:
    """Lexicographic, level 1: both feet's forces set to a feasible distribution other than the static share
    (the static share weighted 0.6 / 0.4 towards the left foot); the QP's forces are those targets, and without
    the tasks they differ."""
    from wbc.floating import static_share
    from wbc.tasks import ContactForce

    robot = talos()
    q = standing_start(robot)
    terms = robot.terms(q, np.zeros(robot.nv))
    feet = ("left_sole_link", "right_sole_link")
    ctrl = balance_controller(robot, "M^-1", cascade="lexicographic")
    Jb = np.vstack([c.jacobian(terms) for c in ctrl.contacts.values()])[:, :6]
    share = static_share(Jb, terms.h[:6], np.concatenate([np.full(6, 0.6), np.full(6, 0.4)]))
    plain = ctrl.solve(q, np.zeros(robot.nv), 0.0)
    for i, foot in enumerate(feet):
        ctrl.add_task(ContactForce(foot, share[6 * i: 6 * i + 6]), level=1, name=f"force:{foot}")
    result = ctrl.solve(q, np.zeros(robot.nv), 0.0)
    # the forces fix the CoM's acceleration (Newton), so level 1 is dependent on level 0; every level is met,
    # which is what "solved" says (a dependent level that is met is not a least-squares one)
    assert result.status is wbc.TickStatus.SOLVED
    assert np.all(result.residuals < 1e-6)
    for i, foot in enumerate(feet):
        np.testing.assert_allclose(result.forces[foot], share[6 * i: 6 * i + 6], atol=1e-6 * share[2])
        assert np.max(np.abs(plain.forces[foot] - share[6 * i: 6 * i + 6])) > 10.0
    assert result.forces[feet[0]][2] > 1.3 * result.forces[feet[1]][2]  # more weight on the left foot


def test_contact_force_tasks_reject_bad_input() -> None:
    from wbc.tasks import ContactForce

    ctrl = balance_controller(talos())
    with pytest.raises(wbc.errors.ConfigurationError, match=r"no contact named 'hand'.*left_sole_link"):
        ctrl.add_task(ContactForce("hand"))
    with pytest.raises(wbc.errors.ShapeError, match=r"3 .* or 6"):
        ContactForce("left_sole_link", [1.0, 2.0])
    with pytest.raises(wbc.errors.TaskError, match="fixed base"):
        wbc.Controller(wbc.load_robot("panda")).add_task(ContactForce("panda_hand"))


def test_a_contact_gone_leaves_its_force_tasks_out_with_a_warning() -> None:
    """A contact ramped out is gone once its ramp ends (a contact of that name can be added again); the
    contact-force task on it is left out of the solve with a ContactGoneWarning, and acts again when the
    contact is back."""
    from wbc.contacts import Contact6D
    from wbc.tasks import ContactForce

    robot = talos()
    q, qd = standing_start(robot), np.zeros(robot.nv)
    ctrl = balance_controller(robot, "M^-1", cascade="lexicographic")
    ctrl.add_task(ContactForce("left_sole_link"), level=1, weight=1e-4, name="left_force")
    with_task = ctrl.build(q, qd, 0.0).hierarchy.levels[1].E.shape[0]
    ctrl.remove_contact("left_sole_link", t=0.0, duration=0.1)
    assert "left_sole_link" in ctrl.contacts
    ctrl.solve(q, qd, 0.05)  # ramping: still a contact
    with pytest.warns(wbc.errors.ContactGoneWarning, match=r"'left_sole_link' ramped out.*\['left_force'\]"):
        problem = ctrl.build(q, qd, 0.1)
    assert "left_sole_link" not in ctrl.contacts and problem.layout is not None
    assert [name for name, _ in problem.layout.forces] == ["right_sole_link"]
    assert problem.hierarchy.levels[1].E.shape[0] == with_task - 6  # the force task's 6 rows are gone
    ctrl.add_contact(Contact6D("left_sole_link", lx=0.08, ly=0.04, mu=0.7, f_min=5.0), name="left_sole_link")
    assert ctrl.build(q, qd, 0.2).hierarchy.levels[1].E.shape[0] == with_task
    with pytest.warns(wbc.errors.ContactGoneWarning, match="removed"):
        ctrl.remove_contact("left_sole_link")


def test_the_sway_stack_with_the_inverse_inertia_metric_runs_10_s() -> None:
    """tasks/talos_balance_M-1.yaml: M^-1 with a 1e-4-weighted contact-force regularisation in the posture level."""
    run = run_sway(wbc.load_stack("talos_balance_M-1"), 10.0)
    assert not run.fell and len(run.t) == 10000
    assert run.count(wbc.TickStatus.FALLBACK) == 0
    assert run.rms("sway") < 1e-3 and run.rms("com_height") < 1e-4
    assert max(run.foot_motion.values()) < 1e-3
