"""MuJoCo as an independent plant, built with ``mujoco.MjSpec`` from the robot's pinocchio model.

The MuJoCo model mirrors pinocchio's kinematic tree: one body per joint,
placed where pinocchio places the joint (``model.jointPlacements``), carrying
the inertia pinocchio lumps on that joint (mass, centre of mass, full
rotational inertia: every body fixed to the joint is already merged in), with
a hinge (revolute) or slide (prismatic) joint on the same axis, the same
armature, no damping, no limits, and a torque motor (gear 1, unbounded) on
every joint. There are no geoms, hence no meshes and no contacts; gravity is
pinocchio's ``model.gravity``. So the two simulators share only the numbers
of the model, not the code of the dynamics: MuJoCo's recursive Newton-Euler
and factorisation against pinocchio's ABA.

The default integrator is MuJoCo's ``Euler``, which with no damping is the
same semi-implicit Euler step as :class:`~wbc.sim.plant.PinocchioPlant`
(``qvel += dt qacc``, then ``qpos`` integrated with the new ``qvel``).

Fixed base only: floating-base robots (free flyer, contacts) are not supported yet.
"""

from __future__ import annotations

import math

import numpy as np
import numpy.typing as npt
import pinocchio as pin

from wbc.errors import BackendNotInstalled, ConfigurationError, InvalidState, UnknownChoiceError
from wbc.robot import Robot
from wbc.sim.plant import Array, check_command, check_period

try:
    import mujoco
except ImportError as exc:  # pragma: no cover - mujoco is a dependency
    raise BackendNotInstalled("the MuJoCo plant needs the mujoco package; install it with: pip install mujoco") from exc

INTEGRATORS = {
    "euler": "mjINT_EULER",
    "implicitfast": "mjINT_IMPLICITFAST",
    "implicit": "mjINT_IMPLICIT",
    "rk4": "mjINT_RK4",
}

# pinocchio joint type -> (MuJoCo joint type, axis or None for "read it from the joint", nq)
_JOINT_TYPES: dict[str, tuple[str, tuple[float, float, float] | None, int]] = {
    "JointModelRX": ("hinge", (1.0, 0.0, 0.0), 1),
    "JointModelRY": ("hinge", (0.0, 1.0, 0.0), 1),
    "JointModelRZ": ("hinge", (0.0, 0.0, 1.0), 1),
    "JointModelRevoluteUnaligned": ("hinge", None, 1),
    "JointModelRUBX": ("hinge", (1.0, 0.0, 0.0), 2),
    "JointModelRUBY": ("hinge", (0.0, 1.0, 0.0), 2),
    "JointModelRUBZ": ("hinge", (0.0, 0.0, 1.0), 2),
    "JointModelRevoluteUnboundedUnaligned": ("hinge", None, 2),
    "JointModelPX": ("slide", (1.0, 0.0, 0.0), 1),
    "JointModelPY": ("slide", (0.0, 1.0, 0.0), 1),
    "JointModelPZ": ("slide", (0.0, 0.0, 1.0), 1),
    "JointModelPrismaticUnaligned": ("slide", None, 1),
}

_MAXVAL = 1e10  # MuJoCo's mjMAXVAL: larger positions, velocities, accelerations or controls are "bad"


def _wxyz(rotation: Array) -> Array:
    x, y, z, w = pin.Quaternion(rotation).coeffs()
    return np.array([w, x, y, z])


def _body_name(model: pin.Model, joint: int) -> str:
    for frame in model.frames:
        if frame.type == pin.FrameType.BODY and frame.parentJoint == joint:
            return str(frame.name)
    return f"{model.names[joint]}_body"


def build_spec(robot: Robot, dt: float, integrator: str = "euler") -> mujoco.MjSpec:
    """The ``MjSpec`` of ``robot`` (see the module docstring); raises for unsupported joints."""
    model = robot.model
    if robot.floating_base:
        raise ConfigurationError(
            f"MujocoPlant: {robot.name} has a floating base (free flyer); floating-base robots are not "
            "supported by the MuJoCo plant yet; use a fixed-base robot such as 'panda' or 'talos_arm'"
        )
    if integrator not in INTEGRATORS:
        raise UnknownChoiceError("integrator", integrator, INTEGRATORS)
    spec = mujoco.MjSpec()
    spec.modelname = robot.name
    spec.compiler.degree = False
    spec.compiler.inertiafromgeom = mujoco.mjtInertiaFromGeom.mjINERTIAFROMGEOM_FALSE
    spec.option.timestep = dt
    spec.option.integrator = getattr(mujoco.mjtIntegrator, INTEGRATORS[integrator])
    spec.option.gravity = np.array(model.gravity.linear, dtype=float)
    spec.option.disableflags |= int(mujoco.mjtDisableBit.mjDSBL_CONTACT) | int(mujoco.mjtDisableBit.mjDSBL_AUTORESET)
    bodies = {0: spec.worldbody}
    for j in range(1, model.njoints):
        kind = model.joints[j].shortname()
        if kind not in _JOINT_TYPES:
            raise ConfigurationError(
                f"MujocoPlant: joint {model.names[j]!r} is a {kind}; supported joint types are "
                f"{', '.join(sorted(_JOINT_TYPES))}"
            )
        jtype, axis, _ = _JOINT_TYPES[kind]
        axis_vec = np.array(model.joints[j].extract().axis if axis is None else axis, dtype=float)
        placement = model.jointPlacements[j]
        body = bodies[model.parents[j]].add_body(
            name=_body_name(model, j), pos=np.array(placement.translation), quat=_wxyz(placement.rotation)
        )
        inertia = model.inertias[j]
        rot = np.array(inertia.inertia)
        body.explicitinertial = True
        body.mass = float(inertia.mass)
        body.ipos = np.array(inertia.lever)
        body.fullinertia = np.array([rot[0, 0], rot[1, 1], rot[2, 2], rot[0, 1], rot[0, 2], rot[1, 2]])
        name = str(model.names[j])
        body.add_joint(
            name=name,
            type=mujoco.mjtJoint.mjJNT_HINGE if jtype == "hinge" else mujoco.mjtJoint.mjJNT_SLIDE,
            axis=axis_vec,
            armature=float(model.armature[model.idx_vs[j]]),
            damping=0.0,
            frictionloss=0.0,
            limited=mujoco.mjtLimited.mjLIMITED_FALSE,
        )
        bodies[j] = body
        actuator = spec.add_actuator(name=name, target=name, trntype=mujoco.mjtTrn.mjTRN_JOINT)
        actuator.set_to_motor()
        actuator.ctrllimited = mujoco.mjtLimited.mjLIMITED_FALSE
        actuator.forcelimited = mujoco.mjtLimited.mjLIMITED_FALSE
    return spec


class MujocoPlant:
    """MuJoCo simulation of a fixed-base robot, states in pinocchio's order.

    Parameters
    ----------
    robot:
        A fixed-base robot; a floating base raises :class:`~wbc.errors.ConfigurationError`.
    dt:
        MuJoCo's timestep [s] (default 1 ms).
    integrator:
        ``"euler"`` (default, semi-implicit), ``"implicitfast"``, ``"implicit"`` or ``"rk4"``.

    ``mj_model`` and ``mj_data`` are MuJoCo's model and data. A bad (NaN or
    huge, by MuJoCo's own bound) state makes :meth:`step` return a NaN state,
    as a diverged simulation, instead of MuJoCo's auto-reset.
    """

    def __init__(self, robot: Robot, dt: float = 1e-3, integrator: str = "euler") -> None:
        self.robot = robot
        self.dt = check_period(dt)
        self.integrator = integrator
        self.spec = build_spec(robot, self.dt, integrator)
        try:
            self.mj_model = self.spec.compile()
        except ValueError as exc:
            raise ConfigurationError(f"MujocoPlant: MuJoCo cannot compile the model of {robot.name}: {exc}") from None
        self.mj_data = mujoco.MjData(self.mj_model)
        self._scratch = mujoco.MjData(self.mj_model)
        model = robot.model
        # index maps: pinocchio's q / qd entries <-> MuJoCo's qpos / qvel / ctrl entries, by joint name
        q_scalar, qpos_scalar, q_unbounded, qpos_unbounded, v_idx, dof_idx, act_idx = [], [], [], [], [], [], []
        for j in range(1, model.njoints):
            name = str(model.names[j])
            mj_joint = self.mj_model.joint(name)
            qadr = int(mj_joint.qposadr[0])
            if _JOINT_TYPES[model.joints[j].shortname()][2] == 2:
                q_unbounded.append(int(model.idx_qs[j]))
                qpos_unbounded.append(qadr)
            else:
                q_scalar.append(int(model.idx_qs[j]))
                qpos_scalar.append(qadr)
            v_idx.append(int(model.idx_vs[j]))
            dof_idx.append(int(mj_joint.dofadr[0]))
            act_idx.append(int(self.mj_model.actuator(name).id))
        self._q_scalar = np.array(q_scalar, dtype=np.intp)
        self._qpos_scalar = np.array(qpos_scalar, dtype=np.intp)
        self._q_unbounded = np.array(q_unbounded, dtype=np.intp)
        self._qpos_unbounded = np.array(qpos_unbounded, dtype=np.intp)
        # pinocchio velocity index i <-> MuJoCo dof self._dof[i]; actuated joint i <-> ctrl self._ctrl[i]
        order = np.argsort(v_idx)
        self._dof = np.array(dof_idx, dtype=np.intp)[order]
        self._ctrl = np.array(act_idx, dtype=np.intp)[order]
        self._diverged = False
        self.reset(robot.q_rest, np.zeros(robot.nv))

    def __repr__(self) -> str:
        return f"MujocoPlant({self.robot.name!r}, dt={self.dt}, integrator={self.integrator!r})"

    @property
    def t(self) -> float:
        """MuJoCo's ``data.time`` [s], 0 after :meth:`reset`."""
        return float(self.mj_data.time)

    def _set_state(self, data: mujoco.MjData, q: Array, qd: Array) -> None:
        data.qpos[self._qpos_scalar] = q[self._q_scalar]
        if self._q_unbounded.size:  # pinocchio (cos, sin) -> MuJoCo angle
            data.qpos[self._qpos_unbounded] = np.arctan2(q[self._q_unbounded + 1], q[self._q_unbounded])
        data.qvel[self._dof] = qd

    def _q(self) -> Array:
        q = np.empty(self.robot.nq)
        qpos = self.mj_data.qpos
        q[self._q_scalar] = qpos[self._qpos_scalar]
        if self._q_unbounded.size:
            angle = qpos[self._qpos_unbounded]
            q[self._q_unbounded], q[self._q_unbounded + 1] = np.cos(angle), np.sin(angle)
        return q

    def reset(self, q: npt.ArrayLike, qd: npt.ArrayLike) -> None:
        try:
            q_ = self.robot.check_q(q)
            qd_ = self.robot.check_v(qd)
        except InvalidState as exc:
            raise InvalidState(f"plant reset: {exc}") from None
        mujoco.mj_resetData(self.mj_model, self.mj_data)
        self._set_state(self.mj_data, q_, qd_)
        mujoco.mj_forward(self.mj_model, self.mj_data)
        self._diverged = False

    def acceleration(self, q: npt.ArrayLike, qd: npt.ArrayLike, u: npt.ArrayLike) -> Array:
        """MuJoCo's ``qacc`` in pinocchio's order for state ``(q, qd)`` and command ``u`` (state untouched)."""
        data = self._scratch
        mujoco.mj_resetData(self.mj_model, data)
        self._set_state(data, self.robot.check_q(q), self.robot.check_v(qd))
        data.ctrl[self._ctrl] = check_command(u, self.robot.nu)
        mujoco.mj_forward(self.mj_model, data)
        return np.array(data.qacc[self._dof])

    def step(self, u: npt.ArrayLike) -> tuple[Array, Array]:
        """``mj_step`` with the state checks done here: a command, acceleration, position or velocity
        entry beyond MuJoCo's ``mjMAXVAL`` (1e10), or NaN, marks the plant diverged (NaN state from then
        on, until :meth:`reset`) instead of MuJoCo's warning, log file and auto-reset."""
        u_ = check_command(u, self.robot.nu)
        model, data = self.mj_model, self.mj_data
        if not self._diverged and np.max(np.abs(u_), initial=0.0) < _MAXVAL:
            data.ctrl[self._ctrl] = u_
            mujoco.mj_forward(model, data)
            if np.max(np.abs(data.qacc), initial=0.0) < _MAXVAL:
                self._integrate(model, data)
                self._diverged = not (np.max(np.abs(data.qpos), initial=0.0) < _MAXVAL
                                      and np.max(np.abs(data.qvel), initial=0.0) < _MAXVAL)
            else:
                self._diverged = True
        else:
            self._diverged = True
        if self._diverged:
            return np.full(self.robot.nq, math.nan), np.full(self.robot.nv, math.nan)
        return self._q(), np.array(data.qvel[self._dof])

    def _integrate(self, model: mujoco.MjModel, data: mujoco.MjData) -> None:
        """The integration half of ``mj_step`` (after ``mj_forward``), as MuJoCo dispatches it."""
        if self.integrator == "euler":
            mujoco.mj_Euler(model, data)
        elif self.integrator == "rk4":
            mujoco.mj_RungeKutta(model, data, 4)
        else:
            mujoco.mj_implicit(model, data)
