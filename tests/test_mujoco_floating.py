"""MuJoCo plant of a floating-base robot: free joint conventions, floor and foot boxes, pushes."""

from __future__ import annotations

import functools

import mujoco
import numpy as np
import pinocchio as pin
import pytest

import wbc
from wbc.errors import ConfigurationError, FrameNotFound, InvalidState
from wbc.sim import MujocoPlant, PinocchioPlant, make_plant

SOLES = ("left_sole_link", "right_sole_link")


@functools.cache
def talos() -> wbc.Robot:
    return wbc.load_robot("talos")


@functools.cache
def talos_plant() -> MujocoPlant:
    """One plant for the tests that only reset and read it (building one takes ~50 ms)."""
    return MujocoPlant(talos())


def test_talos_plant_has_a_free_joint_floor_two_boxes_and_32_motors() -> None:
    robot = talos()
    plant = talos_plant()
    m = plant.mj_model
    assert (m.nq, m.nv, m.nu) == (39, 38, 32) == (robot.nq, robot.nv, robot.nu)
    assert m.jnt_type[0] == mujoco.mjtJoint.mjJNT_FREE and m.joint(0).name == "root_joint"
    assert sorted(m.actuator(i).name for i in range(m.nu)) == sorted(robot.joint_names)
    assert m.ngeom == 3 and plant.contact_boxes == dict.fromkeys(robot.info.feet, (0.1, 0.05, 0.005))
    np.testing.assert_allclose(m.body_mass.sum(), pin.computeTotalMass(robot.model), rtol=1e-12)
    # only floor-box pairs can collide
    floor, left, right = (m.geom(n).id for n in ("floor", *SOLES))
    def collide(a: int, b: int) -> bool:
        return bool(m.geom_contype[a] & m.geom_conaffinity[b] or m.geom_contype[b] & m.geom_conaffinity[a])
    assert collide(floor, left) and collide(floor, right) and not collide(left, right)
    # the boxes' bottom faces lie on the soles: centre 5 mm above each sole along its z, same axes
    data = robot.model.createData()
    pin.framesForwardKinematics(robot.model, data, robot.q_rest)
    for name in SOLES:
        sole = data.oMf[robot.frame_id(name)]
        g = m.geom(name).id
        np.testing.assert_allclose(plant.mj_data.geom_xpos[g], sole.act(np.array([0.0, 0.0, 0.005])), atol=1e-12)
        np.testing.assert_allclose(plant.mj_data.geom_xmat[g].reshape(3, 3), sole.rotation, atol=1e-12)
        assert abs(sole.translation[2]) < 1e-5  # q_rest stands on the floor


def test_state_conversion_round_trip_and_sign_conventions() -> None:
    robot = talos()
    plant = talos_plant()
    rng = np.random.default_rng(3)
    body = plant.mj_model.body("leg_left_6_link").id
    data = robot.model.createData()
    for i in range(6):
        q, qd = robot.random_state(rng, speed=2.0)
        if i % 2:
            q[3:7] = -q[3:7]  # the other sign of the same orientation, kept as given
        plant.reset(q, qd)
        q_back, qd_back = plant._q(plant.mj_data), plant._qd(plant.mj_data)
        np.testing.assert_array_equal(q_back, q)
        np.testing.assert_allclose(qd_back, qd, rtol=0, atol=1e-14)
        # MuJoCo's qpos is [x y z qw qx qy qz], its free-joint qvel [R v (world), omega (local)]
        rot = pin.Quaternion(q[6], q[3], q[4], q[5]).toRotationMatrix()
        np.testing.assert_array_equal(plant.mj_data.qpos[:7], [*q[:3], q[6], q[3], q[4], q[5]])
        np.testing.assert_allclose(plant.mj_data.qvel[:3], rot @ qd[:3], atol=1e-14)
        np.testing.assert_array_equal(plant.mj_data.qvel[3:6], qd[3:6])
        # and both simulators then see the same foot pose and foot velocity (world axes)
        pin.forwardKinematics(robot.model, data, q, qd)
        pin.updateFramePlacements(robot.model, data)
        frame = robot.frame_id("leg_left_6_link")
        np.testing.assert_allclose(plant.mj_data.xpos[body], data.oMf[frame].translation, atol=1e-12)
        np.testing.assert_allclose(plant.mj_data.xmat[body].reshape(3, 3), data.oMf[frame].rotation, atol=1e-12)
        velocity = np.zeros(6)  # MuJoCo: [angular, linear]
        mujoco.mj_objectVelocity(plant.mj_model, plant.mj_data, mujoco.mjtObj.mjOBJ_XBODY, body, velocity, 0)
        expected = pin.getFrameVelocity(robot.model, data, frame, pin.LOCAL_WORLD_ALIGNED).vector
        np.testing.assert_allclose(velocity, np.r_[expected[3:], expected[:3]], atol=1e-10)
    with pytest.raises(InvalidState, match="quaternion"):
        plant.reset(np.r_[robot.q_rest[:3], 0.0, 0.0, 0.0, 0.0, robot.q_rest[7:]], np.zeros(robot.nv))


def test_accelerations_match_pinocchio_aba() -> None:
    """Same state and torques, free in the air: MuJoCo's qacc, converted, is pinocchio's ABA to ~1e-14 relative."""
    robot = talos()
    mj, ref = talos_plant(), PinocchioPlant(robot)
    rng = np.random.default_rng(4)
    for _ in range(3):
        q, qd = robot.random_state(rng, speed=2.0)
        q[2] += 10.0  # far above the floor
        u = rng.normal(size=robot.nu) * 20.0
        expected = ref.acceleration(q, qd, u)
        np.testing.assert_allclose(mj.acceleration(q, qd, u), expected, rtol=0, atol=1e-10 * np.abs(expected).max())


def free_flight_error(dt: float, duration: float = 0.1) -> tuple[float, float, float]:
    """Talos 5 m above the floor, gravity on, random base twist and joint velocities, a small torque:
    (max |q_mj (-) q_pin| on the manifold, max |qd_mj - qd_pin|, how far it moved), both plants at ``dt``."""
    robot = talos()
    rng = np.random.default_rng(1)
    q0 = robot.q_rest.copy()
    q0[2] += 5.0
    q0[3:7] = pin.Quaternion(pin.exp3(rng.uniform(-1.0, 1.0, 3))).coeffs()  # tilted: R != I
    qd0 = np.r_[rng.uniform(-1.0, 1.0, 6), rng.uniform(-0.5, 0.5, robot.nu)]
    plants = (MujocoPlant(robot, dt=dt, joint_ranges=False), PinocchioPlant(robot, dt=dt))
    for plant in plants:
        plant.reset(q0, qd0)
    err_q = err_v = 0.0
    for k in range(round(duration / dt)):
        u = 2.0 * np.sin(10.0 * k * dt + np.arange(robot.nu))
        (qm, vm), (qp, vp) = (plant.step(u) for plant in plants)
        err_q = max(err_q, float(np.abs(pin.difference(robot.model, qp, qm)).max()))
        err_v = max(err_v, float(np.abs(vm - vp).max()))
    assert plants[0].mj_data.ncon == 0  # really in the air
    return err_q, err_v, float(np.abs(pin.difference(robot.model, q0, qp)).max())


def test_free_flight_agrees_with_pinocchio_to_first_order_in_dt() -> None:
    """Measured over 0.1 s: 2.6e-5 (q) and 9.8e-4 (qd) at 1 ms, half that at 0.5 ms. The two plants integrate
    the free joint in different coordinates (exp6 of the local twist against world-frame linear velocity),
    so they differ by O(dt); a wrong convention (local/world, quaternion order) would be O(1)."""
    err_q, err_v, moved = free_flight_error(1e-3)
    assert moved > 0.1
    assert err_q < 1e-4 and err_v < 2e-3, (err_q, err_v)
    half_q, half_v, _ = free_flight_error(5e-4)
    assert 1.6 < err_q / half_q < 2.4 and 1.6 < err_v / half_v < 2.4, (err_q / half_q, err_v / half_v)


def standing_torque(robot: wbc.Robot) -> np.ndarray:
    """Static torques of q_rest on both soles: ``S^T tau + Jc^T f = G(q_rest)``, minimum norm."""
    data = robot.model.createData()
    g = pin.computeGeneralizedGravity(robot.model, data, robot.q_rest).copy()
    pin.computeJointJacobians(robot.model, data, robot.q_rest)
    pin.updateFramePlacements(robot.model, data)
    jc = np.vstack([pin.getFrameJacobian(robot.model, data, robot.frame_id(n), pin.LOCAL_WORLD_ALIGNED)
                    for n in SOLES])
    x = np.linalg.lstsq(np.hstack([robot.S.T, jc.T]), g, rcond=None)[0]
    return np.asarray(x[: robot.nu])


def joint_pd(robot: wbc.Robot) -> tuple[np.ndarray, np.ndarray]:
    """kp 2000 N m/rad on legs and torso, 100 on arms, 5 on grippers and head; kd for damping ratio 1
    against the fixed-base joint inertia (stable at 1 kHz, stiff enough to stand)."""
    kp = np.array([2000.0 if n.startswith(("leg", "torso")) else 100.0 if n.startswith("arm") else 5.0
                   for n in robot.joint_names])
    inertia = np.diag(pin.crba(robot.model, robot.model.createData(), robot.q_rest))[6:]
    return kp, 2.0 * np.sqrt(kp * inertia)


def test_talos_dropped_on_the_floor_lands_on_its_feet() -> None:
    """Dropped from 2 cm above q_rest under joint PD + the standing torques. Measured after 1 s: total normal
    force 0.9997 m g (0.49 / 0.51 per foot), base 0.06 mm above q_rest's height, soles 0.08 mm in the floor,
    feet creeping 0.013 mm/s."""
    robot = talos()
    plant = make_plant("mujoco", robot)
    assert isinstance(plant, MujocoPlant)
    kp, kd = joint_pd(robot)
    tau = standing_torque(robot)
    q0 = robot.q_rest.copy()
    q0[2] += 0.02
    plant.reset(q0, np.zeros(robot.nv))
    assert plant.mj_data.ncon == 0 and not np.any(np.r_[*plant.contact_forces().values()])
    q, qd = q0, np.zeros(robot.nv)
    weight = pin.computeTotalMass(robot.model) * 9.81
    normal = []
    data = robot.model.createData()
    for k in range(1000):
        q, qd = plant.step(kp * (robot.q_rest[7:] - q[7:]) - kd * qd[6:] + tau)
        forces = plant.contact_forces()
        normal.append([forces[n][2] for n in SOLES])
        if k == 499:
            pin.framesForwardKinematics(robot.model, data, q)
            soles_half = [data.oMf[robot.frame_id(n)].translation.copy() for n in SOLES]
    assert plant.t == pytest.approx(1.0)
    last = np.array(normal[-100:])
    total = last.sum(axis=1)
    assert np.all(np.abs(total / weight - 1.0) < 0.2), total / weight
    assert abs(total.mean() / weight - 1.0) < 0.01 and total.std() < 0.01 * weight  # settled, no chatter
    assert np.all(last > 0.3 * weight)  # both feet carry load
    forces = plant.contact_forces()
    for name in SOLES:  # mostly vertical, inside the friction cone
        assert np.linalg.norm(forces[name][:2]) < 0.2 * forces[name][2]
    assert abs(q[2] - q0[2]) < 0.03 and abs(q[2] - robot.q_rest[2]) < 0.005, q[2]
    pin.framesForwardKinematics(robot.model, data, q)
    for name, before in zip(SOLES, soles_half, strict=True):
        sole = data.oMf[robot.frame_id(name)].translation
        assert -1e-3 < sole[2] < 2e-4  # on the floor: stiff contact, boxes under the soles (not 5 mm off)
        assert np.linalg.norm(sole[:2] - before[:2]) < 3e-5  # no creep (a pyramidal cone creeps 8e-5 here)
    rpy = pin.rpy.matrixToRpy(data.oMf[robot.frame_id("base_link")].rotation)
    assert np.all(np.abs(rpy) < 0.05)  # upright


def momenta(robot: wbc.Robot, q: np.ndarray, qd: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Linear momentum [N s], angular momentum about the CoM [N m s] (world axes), CoM [m]."""
    data = robot.model.createData()
    pin.computeCentroidalMomentum(robot.model, data, q, qd)
    return np.array(data.hg.linear), np.array(data.hg.angular), np.array(data.com[0])


def test_apply_impulse_changes_the_momentum_by_the_impulse() -> None:
    """Free in the air (joints held by the PD), 10 ms push on the torso: linear momentum changes by the impulse
    (measured: to 0.03 %), the angular momentum about the CoM by (point - CoM) x impulse (0.2 %); then the push
    stops. The base itself moves faster than J / m at first (2.0x, 1.4x, 1.2x in x, y, z: it is lighter than the
    robot and the push also turns it), so the check is on the momentum, i.e. the CoM velocity."""
    robot = talos()
    plant = talos_plant()
    kp, kd = joint_pd(robot)
    mass = pin.computeTotalMass(robot.model)
    q0 = robot.q_rest.copy()
    q0[2] += 5.0
    plant.reset(q0, np.zeros(robot.nv))
    impulse = np.array([30.0, -20.0, 10.0])
    data = robot.model.createData()
    pin.framesForwardKinematics(robot.model, data, q0)
    point = data.oMf[robot.frame_id("torso_2_link")].translation.copy()
    p0, l0, c0 = momenta(robot, q0, np.zeros(robot.nv))
    steps = plant.apply_impulse("torso_2_link", impulse, duration=0.01)
    assert steps == 10
    q, qd = q0, np.zeros(robot.nv)

    def run(n: int) -> None:
        nonlocal q, qd
        for _ in range(n):
            q, qd = plant.step(kp * (robot.q_rest[7:] - q[7:]) - kd * qd[6:])

    run(steps)
    gravity = np.array([0.0, 0.0, -9.81]) * mass * steps * plant.dt
    p1, l1, _ = momenta(robot, q, qd)
    np.testing.assert_allclose(p1 - p0 - gravity, impulse, atol=0.01 * float(np.linalg.norm(impulse)))
    lever = np.cross(point - c0, impulse)
    np.testing.assert_allclose(l1 - l0, lever, atol=0.02 * float(np.linalg.norm(lever)))
    com_velocity = (p1 - gravity) / mass
    np.testing.assert_allclose(com_velocity, impulse / mass, rtol=0.1)  # the brief's 10 % momentum check
    run(50)  # the push is over: only gravity acts
    p2, _, _ = momenta(robot, q, qd)
    tolerance = 0.01 * float(np.linalg.norm(impulse))
    np.testing.assert_allclose(p2 - p1, [0.0, 0.0, -9.81 * mass * 50 * plant.dt], atol=tolerance)
    # reset cancels a pending push
    plant.reset(q0, np.zeros(robot.nv))
    plant.push("torso_2_link", [100.0, 0.0, 0.0], duration=0.05)
    plant.reset(q0, np.zeros(robot.nv))
    _, qd = plant.step(np.zeros(robot.nu))
    assert abs(qd[0]) < 1e-12


def test_push_errors() -> None:
    plant = talos_plant()
    with pytest.raises(FrameNotFound, match="torso_2_link"):
        plant.push("torso_3_link", [1.0, 0.0, 0.0])
    with pytest.raises(ConfigurationError, match="fixed to the world"):
        plant.push("universe", [1.0, 0.0, 0.0])
    with pytest.raises(ConfigurationError, match="3 finite numbers"):
        plant.apply_impulse("torso_2_link", [1.0, 0.0])
    with pytest.raises(ConfigurationError, match="duration"):
        plant.apply_impulse("torso_2_link", [1.0, 0.0, 0.0], duration=0.0)


def floating_robot(frames: tuple[str, ...]) -> wbc.Robot:
    """A free flyer with one leg (a revolute joint) and extra frames on the leg."""
    model = pin.Model()
    base = model.addJoint(0, pin.JointModelFreeFlyer(), pin.SE3.Identity(), "root")
    model.appendBodyToJoint(base, pin.Inertia.FromBox(10.0, 0.3, 0.3, 0.3), pin.SE3.Identity())
    leg = model.addJoint(base, pin.JointModelRY(), pin.SE3(np.eye(3), np.array([0.0, 0.0, -0.2])), "hip")
    model.appendBodyToJoint(leg, pin.Inertia.FromBox(2.0, 0.1, 0.1, 0.4), pin.SE3.Identity())
    for name in frames:
        model.addFrame(pin.Frame(name, leg, 0, pin.SE3(np.eye(3), np.array([0.0, 0.0, -0.4])), pin.FrameType.OP_FRAME))
    return wbc.Robot.from_pinocchio(model, name="hopper")


def test_floating_base_without_sole_frames_raises_listing_candidates() -> None:
    robot = floating_robot(("l_foot", "hopper_sole_plate", "knee"))
    with pytest.raises(ConfigurationError, match=r"'l_foot', 'hopper_sole_plate'") as info:
        MujocoPlant(robot)
    assert "knee" not in str(info.value) and "contact_boxes" in str(info.value)
    with pytest.raises(ConfigurationError, match="frames with 'sole' or 'foot' in their name: none"):
        MujocoPlant(floating_robot(()))
    # naming the frames works; {} means no contacts at all
    plant = MujocoPlant(robot, contact_boxes={"l_foot": (0.05, 0.05, 0.01)})
    assert plant.mj_model.ngeom == 2 and plant.mj_model.nu == 1
    assert MujocoPlant(robot, contact_boxes={}).mj_model.ngeom == 0
    with pytest.raises(FrameNotFound, match="l_foot"):
        MujocoPlant(robot, contact_boxes={"r_foot": (0.05, 0.05, 0.01)})
    for bad in ((0.05, 0.05), (0.05, -0.05, 0.01), "box"):
        with pytest.raises(ConfigurationError, match="half sizes"):
            MujocoPlant(robot, contact_boxes={"l_foot": bad})  # type: ignore[dict-item]
    with pytest.raises(ConfigurationError, match="contact_solref"):
        MujocoPlant(robot, contact_boxes={}, contact_solref=(0.0, 1.0))


def test_fixed_base_default_has_no_geoms_and_no_contacts() -> None:
    plant = MujocoPlant(wbc.load_robot("talos_arm"))
    assert plant.mj_model.ngeom == 0 and plant.contact_forces() == {}
    assert plant.mj_model.opt.disableflags & mujoco.mjtDisableBit.mjDSBL_CONTACT
