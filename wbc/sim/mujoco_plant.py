"""MuJoCo as an independent plant, built with ``mujoco.MjSpec`` from the robot's pinocchio model.

The MuJoCo model mirrors pinocchio's kinematic tree: one body per joint,
placed where pinocchio places the joint (``model.jointPlacements``), carrying
the inertia pinocchio lumps on that joint (mass, centre of mass, full
rotational inertia: every body fixed to the joint is already merged in), with
a hinge (revolute) or slide (prismatic) joint on the same axis, the same
armature, no damping, no limits, and a torque motor (gear 1, unbounded) on
every actuated joint. Gravity is pinocchio's ``model.gravity``. So the two
simulators share only the numbers of the model, not the code of the dynamics:
MuJoCo's recursive Newton-Euler and factorisation against pinocchio's ABA.

**Floating base.** A free flyer becomes a MuJoCo free joint on the root body
(no actuator: ``nu = nv - 6``). The conventions differ and are converted
exactly in :meth:`MujocoPlant.reset`, :meth:`MujocoPlant.step` and
:meth:`MujocoPlant.acceleration`; the plant's public ``q``, ``qd`` are always
pinocchio's:

- configuration: pinocchio ``[x, y, z, qx, qy, qz, qw]``, MuJoCo ``[x, y, z, qw, qx, qy, qz]``;
- velocity: pinocchio ``[v, omega]``, both in the BASE frame; MuJoCo
  ``[R v, omega]``, the linear part in WORLD axes, the angular in the base frame;
- acceleration: pinocchio ``[vdot, omegadot]``; MuJoCo ``[R (vdot + omega x v), omegadot]``;

with ``R`` the base orientation. The quaternion's sign is kept as given
(``q`` and ``-q`` are the same orientation; neither simulator flips it).

**Muscles.** A muscle robot (:mod:`wbc.muscles`) gets, instead of the joint motors, one *fixed tendon* per
muscle, whose coefficients are its column of ``D`` (a fixed tendon is MuJoCo's linear combination of joint
coordinates: its moment arms are constant, exactly the controller's ``tau = D f``), and on each tendon a
force actuator (gear 1) with ``ctrlrange = [0, f_max]``, clamped by MuJoCo: the plant's muscles pull only and
saturate, as real ones. MuJoCo's own muscle actuators are not used: their activation dynamics and force-length-
velocity curves are not in the controller's model (eq. 19), and would make the example a test of that model
error instead of eq. (22).

**Contacts.** Without contact boxes (the fixed-base default) there are no
geoms at all and MuJoCo's contact stage is disabled. With contact boxes (the
floating-base default: the boxes the robot file declares, else one under each of the
robot file's ``feet``, half sizes ``(0.1, 0.05, 0.005)`` m) the model gets a floor plane at ``z = 0``
(at ``z = floor_height``: a table for a fixed-base arm's boxes)
and, for each named frame, a box on the body that carries the frame,
placed at the frame with its bottom face on the frame's origin (centre
``hz`` above it along the frame's z). Only floor-box pairs collide (the
boxes' ``contype``/``conaffinity`` bits exclude box-box and everything else
has no geom), so :meth:`MujocoPlant.contact_forces` is exactly the
foot-floor force, and :meth:`MujocoPlant.external_wrenches` the wrench at a frame (its contacts and pushes).

Contact parameters (:data:`CONTACT_SOLREF`, :data:`CONTACT_IMPRATIO`):
``condim = 3`` (the four corners of a box resist yaw), friction ``mu = 1``,
the default ``solimp``, ``solref = (0.005, 1)``: a critically damped contact
with a 5 ms (5 ticks) time constant, 2.5 times MuJoCo's floor of ``2 dt`` at
1 kHz (below it MuJoCo clamps ``timeconst`` to ``2 dt``), and an elliptic
friction cone with ``impratio = 10``: a stiff contact that neither chatters nor lets the soles creep
under the legs' internal forces. ``noslip_iterations`` stays 0 (set ``mj_model.opt.noslip_iterations`` to
use it). What these choices measure against MuJoCo's defaults (sinking, creep, landing peak, cost of a
step) is in ``benchmarks/README.md``, "The MuJoCo contact model".

The default integrator is MuJoCo's ``Euler``, which with no damping is the
same semi-implicit Euler step as :class:`~wbc.sim.plant.PinocchioPlant`
(``qvel += dt qacc``, then ``qpos`` integrated with the new ``qvel``). On a
free joint the two integrate different coordinates (pinocchio ``exp6`` of
the body twist, MuJoCo the world-frame linear velocity and the body-frame
rotation), so there the trajectories agree to ``O(dt)``, not to round-off.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt
import pinocchio as pin

from wbc.errors import (
    BackendNotInstalled,
    ConfigurationError,
    InvalidState,
    UnknownChoiceError,
    check_number,
    check_real,
    check_vector,
)
from wbc.muscles import Muscles
from wbc.robot import FREE_FLYER, Robot
from wbc.sim.plant import Array, check_command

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

SOLE_HALF_SIZES = (0.1, 0.05, 0.005)
"""Default half sizes ``(hx, hy, hz)`` [m] of a foot contact box, in the sole frame's axes."""
CONTACT_SOLREF = (0.005, 1.0)
"""Default contact ``solref = (timeconst [s], dampratio)``: stiff (5 ms = 5 ticks at 1 kHz) and critically damped."""
CONTACT_IMPRATIO = 10.0
"""Ratio of frictional to normal constraint impedance (with the elliptic cone): stiffer friction, no creep."""
_FLOOR_BIT, _BOX_BIT = 1, 2  # contype/conaffinity: floor-box pairs collide, box-box pairs do not

HalfSizes = tuple[float, float, float]


@dataclass
class _Push:
    """An external force [N] on MuJoCo body ``body`` at ``point`` (in the body's frame) for ``steps`` more steps."""

    body: int
    point: Array
    force: Array
    steps: int


def _wxyz(rotation: Array) -> Array:
    x, y, z, w = pin.Quaternion(rotation).coeffs()
    return np.array([w, x, y, z])


def _rotation(wxyz: Array) -> Array:
    """Rotation matrix of a (not necessarily unit) quaternion ``[w, x, y, z]``."""
    quat = np.asarray(wxyz, dtype=float)
    quat = quat / np.linalg.norm(quat)
    mat = np.empty(9)
    mujoco.mju_quat2Mat(mat, quat)
    return mat.reshape(3, 3)


def _body_name(model: pin.Model, joint: int) -> str:
    for frame in model.frames:
        if frame.type == pin.FrameType.BODY and frame.parentJoint == joint:
            return str(frame.name)
    return f"{model.names[joint]}_body"


def resolve_contact_boxes(robot: Robot, contact_boxes: Mapping[str, npt.ArrayLike] | None) -> dict[str, HalfSizes]:
    """The contact boxes ``{frame name: (hx, hy, hz)}`` [m] the plant gets for ``contact_boxes``.

    ``None`` means: none for a fixed base; for a floating base, the
    ``contact_boxes`` its robot file declares, else a box of
    :data:`SOLE_HALF_SIZES` under each of its ``feet`` (both in
    :class:`~wbc.robot.RobotInfo`), and :class:`~wbc.errors.ConfigurationError`
    (listing the frames whose name contains ``sole`` or ``foot``) when it has neither. ``{}`` means no
    contacts at all (e.g. a free-floating robot). Unknown frames raise
    :class:`~wbc.errors.FrameNotFound`; half sizes must be 3 finite numbers > 0.
    """
    if contact_boxes is None:
        if not robot.floating_base:
            return {}
        if robot.info.contact_boxes is not None:
            return resolve_contact_boxes(robot, robot.info.contact_boxes)
        if not robot.info.feet:
            candidates = [f for f in robot.frame_names if "sole" in f.lower() or "foot" in f.lower()]
            listed = ", ".join(repr(f) for f in candidates) if candidates else "none"
            raise ConfigurationError(
                f"MujocoPlant: {robot.name} has a floating base but its robot file names no feet (sole frames) "
                f"for the foot contact boxes; frames with 'sole' or 'foot' in their name: {listed}; add "
                f"'feet: [left, right]' to the robot file, or pass contact_boxes={{frame_name: (hx, hy, hz)}}, or "
                f"{{}} for no contacts"
            )
        return dict.fromkeys(robot.info.feet, SOLE_HALF_SIZES)
    if not isinstance(contact_boxes, Mapping):
        raise ConfigurationError(
            f"contact_boxes must be a mapping {{frame_name: (hx, hy, hz)}} or None, got {contact_boxes!r}"
        )
    boxes: dict[str, HalfSizes] = {}
    for name, sizes in contact_boxes.items():
        frame = robot.model.frames[robot.frame_id(str(name))]
        if frame.parentJoint == 0:
            raise ConfigurationError(f"contact_boxes: frame {name!r} is fixed to the world; it cannot carry a box")
        arr = np.asarray(sizes, dtype=float) if _is_numeric(sizes) else np.full(0, math.nan)
        if arr.shape != (3,) or not np.all(np.isfinite(arr)) or np.any(arr <= 0):
            raise ConfigurationError(
                f"contact_boxes[{name!r}] must be 3 half sizes (hx, hy, hz) > 0 [m], got {sizes!r}"
            )
        boxes[str(name)] = (float(arr[0]), float(arr[1]), float(arr[2]))
    return boxes


def _is_numeric(value: object) -> bool:
    try:
        np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        return False
    return True


def build_spec(
    robot: Robot,
    dt: float,
    integrator: str = "euler",
    contact_boxes: Mapping[str, HalfSizes] | None = None,
    floor_friction: float = 1.0,
    contact_solref: tuple[float, float] = CONTACT_SOLREF,
    floor_height: float = 0.0,
    contact_spheres: Mapping[str, float] | None = None,
    joint_ranges: bool = True,
) -> mujoco.MjSpec:
    """The ``MjSpec`` of ``robot`` (see the module docstring); raises for unsupported joints.

    ``contact_boxes`` are already resolved (:func:`resolve_contact_boxes`), ``contact_spheres`` checked
    (:func:`check_contact_spheres`): both empty or ``None`` means no geoms and MuJoCo's contacts disabled.
    With ``joint_ranges`` every joint with a finite position range in the model is ``limited`` to it (MuJoCo's
    ``jnt_range``).
    """
    model = robot.model
    if integrator not in INTEGRATORS:
        raise UnknownChoiceError("integrator", integrator, INTEGRATORS)
    spec = mujoco.MjSpec()
    spec.modelname = robot.name
    spec.compiler.degree = False
    spec.compiler.inertiafromgeom = mujoco.mjtInertiaFromGeom.mjINERTIAFROMGEOM_FALSE
    spec.option.timestep = dt
    spec.option.integrator = getattr(mujoco.mjtIntegrator, INTEGRATORS[integrator])
    spec.option.gravity = np.array(model.gravity.linear, dtype=float)
    spec.option.disableflags |= int(mujoco.mjtDisableBit.mjDSBL_AUTORESET)
    contacts = bool(contact_boxes) or bool(contact_spheres)
    if contacts:  # elliptic cone, impratio 10: MuJoCo's setting against creeping slip (module docstring)
        spec.option.cone = mujoco.mjtCone.mjCONE_ELLIPTIC
        spec.option.impratio = CONTACT_IMPRATIO
    else:
        spec.option.disableflags |= int(mujoco.mjtDisableBit.mjDSBL_CONTACT)
    bodies = {0: spec.worldbody}
    first = 1
    if robot.floating_base:
        bodies[1] = _add_free_body(spec, model)
        first = 2
    for j in range(first, model.njoints):
        kind = model.joints[j].shortname()
        if kind not in _JOINT_TYPES:
            raise ConfigurationError(
                f"MujocoPlant: joint {model.names[j]!r} is a {kind}; supported joint types are "
                f"{', '.join(sorted(_JOINT_TYPES))} (and {FREE_FLYER} as the first joint)"
            )
        jtype, axis, _ = _JOINT_TYPES[kind]
        axis_vec = np.array(model.joints[j].extract().axis if axis is None else axis, dtype=float)
        placement = model.jointPlacements[j]
        body = bodies[model.parents[j]].add_body(
            name=_body_name(model, j), pos=np.array(placement.translation), quat=_wxyz(placement.rotation)
        )
        _set_inertia(body, model.inertias[j])
        name = str(model.names[j])
        iq = model.idx_qs[j]
        lo, hi = float(model.lowerPositionLimit[iq]), float(model.upperPositionLimit[iq])
        ranged = joint_ranges and model.nqs[j] == 1 and np.isfinite(lo) and np.isfinite(hi) and lo < hi
        body.add_joint(
            name=name,
            type=mujoco.mjtJoint.mjJNT_HINGE if jtype == "hinge" else mujoco.mjtJoint.mjJNT_SLIDE,
            axis=axis_vec,
            armature=float(model.armature[model.idx_vs[j]]),
            damping=0.0,
            frictionloss=0.0,
            limited=mujoco.mjtLimited.mjLIMITED_TRUE if ranged else mujoco.mjtLimited.mjLIMITED_FALSE,
            range=np.array([lo, hi]) if ranged else np.zeros(2),
        )
        bodies[j] = body
        if robot.muscles is None:
            actuator = spec.add_actuator(name=name, target=name, trntype=mujoco.mjtTrn.mjTRN_JOINT)
            actuator.set_to_motor()
            actuator.ctrllimited = mujoco.mjtLimited.mjLIMITED_FALSE
            actuator.forcelimited = mujoco.mjtLimited.mjLIMITED_FALSE
    if robot.muscles is not None:
        _add_muscles(spec, robot.muscles, robot.joint_names)
    if contacts:
        _add_contacts(spec, bodies, model, contact_boxes or {}, floor_friction, contact_solref, floor_height,
                      contact_spheres or {})
    return spec


def check_contact_spheres(robot: Robot, contact_spheres: Mapping[str, object] | None) -> dict[str, float]:
    """``{frame: radius}`` [m] checked: frames of moving bodies, radii finite and > 0 (``{}`` for None)."""
    if contact_spheres is None:
        return {}
    if not isinstance(contact_spheres, Mapping):
        raise ConfigurationError(f"contact_spheres must be a mapping {{frame_name: radius}}, got {contact_spheres!r}")
    out: dict[str, float] = {}
    for name, radius in contact_spheres.items():
        frame = robot.model.frames[robot.frame_id(str(name))]
        if frame.parentJoint == 0:
            raise ConfigurationError(f"contact_spheres: frame {name!r} is fixed to the world; it cannot carry a sphere")
        out[str(name)] = check_number(f"contact_spheres[{name!r}] (a radius [m])", radius)
    return out


def _add_muscles(spec: mujoco.MjSpec, muscles: Muscles, joints: Sequence[str]) -> None:
    """A fixed tendon per muscle (coefficients: its moment arms, a column of ``D``) and a force actuator on it
    clamped to ``[0, f_max]`` (module docstring)."""
    for i, name in enumerate(muscles.names):
        tendon = spec.add_tendon(name=name)
        for j, joint in enumerate(joints):
            if muscles.D[j, i] != 0.0:
                tendon.wrap_joint(joint, float(muscles.D[j, i]))
        actuator = spec.add_actuator(name=name, target=name, trntype=mujoco.mjtTrn.mjTRN_TENDON)
        actuator.set_to_motor()
        actuator.ctrllimited = mujoco.mjtLimited.mjLIMITED_TRUE
        actuator.ctrlrange = np.array([0.0, float(muscles.f_max[i])])
        actuator.forcelimited = mujoco.mjtLimited.mjLIMITED_FALSE


def _set_inertia(body: mujoco.MjsBody, inertia: pin.Inertia) -> None:
    rot = np.array(inertia.inertia)
    body.explicitinertial = True
    body.mass = float(inertia.mass)
    body.ipos = np.array(inertia.lever)
    body.fullinertia = np.array([rot[0, 0], rot[1, 1], rot[2, 2], rot[0, 1], rot[0, 2], rot[1, 2]])


def _add_free_body(spec: mujoco.MjSpec, model: pin.Model) -> mujoco.MjsBody:
    """The root body of a floating base: a MuJoCo free joint named like pinocchio's free flyer."""
    if not model.jointPlacements[1].isIdentity():
        raise ConfigurationError(
            f"MujocoPlant: the free flyer {model.names[1]!r} has a non-identity joint placement; "
            "only an identity placement (what pinocchio's URDF parser builds) is supported"
        )
    if np.any(np.asarray(model.armature[:6]) != 0):
        raise ConfigurationError(
            f"MujocoPlant: the free flyer {model.names[1]!r} has armature {np.asarray(model.armature[:6])}; "
            "a free joint must have zero armature"
        )
    body = spec.worldbody.add_body(name=_body_name(model, 1))
    _set_inertia(body, model.inertias[1])
    body.add_freejoint(name=str(model.names[1]))
    return body


def _add_contacts(
    spec: mujoco.MjSpec,
    bodies: Mapping[int, mujoco.MjsBody],
    model: pin.Model,
    contact_boxes: Mapping[str, HalfSizes],
    floor_friction: float,
    solref: tuple[float, float],
    floor_height: float = 0.0,
    contact_spheres: Mapping[str, float] | None = None,
) -> None:
    """The floor plane at ``z = floor_height``, one box per frame of ``contact_boxes``, bottom face on the frame's
    origin, and one sphere per frame of ``contact_spheres``, its lowest point (along the frame's ``-z``) there."""
    friction = np.array([floor_friction, 0.005, 0.0001])  # sliding, torsional, rolling (MuJoCo's defaults)
    common = {"condim": 3, "friction": friction, "solref": np.array(solref, dtype=float)}
    spec.worldbody.add_geom(
        name="floor", type=mujoco.mjtGeom.mjGEOM_PLANE, size=np.array([0.0, 0.0, 1.0]),
        pos=np.array([0.0, 0.0, floor_height]), contype=_FLOOR_BIT, conaffinity=_FLOOR_BIT, **common,
    )
    for name, (hx, hy, hz) in contact_boxes.items():
        frame = model.frames[model.getFrameId(name)]
        placement = frame.placement
        center = np.array(placement.translation) + np.array(placement.rotation) @ np.array([0.0, 0.0, hz])
        bodies[frame.parentJoint].add_geom(
            name=name, type=mujoco.mjtGeom.mjGEOM_BOX, size=np.array([hx, hy, hz]),
            pos=center, quat=_wxyz(placement.rotation),
            contype=_BOX_BIT, conaffinity=_FLOOR_BIT, **common,
        )
    for name, radius in (contact_spheres or {}).items():
        frame = model.frames[model.getFrameId(name)]
        placement = frame.placement
        center = np.array(placement.translation) + np.array(placement.rotation) @ np.array([0.0, 0.0, radius])
        bodies[frame.parentJoint].add_geom(
            name=name, type=mujoco.mjtGeom.mjGEOM_SPHERE, size=np.array([radius, 0.0, 0.0]), pos=center,
            contype=_BOX_BIT, conaffinity=_FLOOR_BIT, **common,
        )


class MujocoPlant:
    """MuJoCo simulation of a fixed- or floating-base robot, states in pinocchio's order and conventions.

    Parameters
    ----------
    robot:
        The robot: fixed base, or floating base (a free flyer as its first joint).
    dt:
        MuJoCo's timestep [s] (default 1 ms).
    integrator:
        ``"euler"`` (default, semi-implicit), ``"implicitfast"``, ``"implicit"`` or ``"rk4"``.
    contact_boxes:
        ``{frame name: (hx, hy, hz)}``: a collision box of these half sizes [m]
        under each frame, plus a floor plane at ``z = 0``. ``None`` (default):
        none for a fixed base; the two sole frames for a floating base
        (:func:`resolve_contact_boxes`). ``{}``: no contacts.
    floor_friction:
        Coulomb friction coefficient of the floor-box contacts (default 1).
    floor_height:
        The floor's height [m] (default 0): with a fixed-base arm's ``contact_boxes``, a table top.
    contact_spheres:
        ``{frame name: radius}`` [m]: a collision sphere on the frame's body, its lowest point (along the
        frame's ``-z``) on the frame's origin: a point contact (a rounded tool tip: a box sliding on a
        plane rocks between its corners in MuJoCo and bounces, a sphere slides). A frame has a box or a
        sphere, not both.
    contact_solref:
        MuJoCo's ``solref = (timeconst [s], dampratio)`` of the contacts
        (default :data:`CONTACT_SOLREF`); keep ``timeconst >= 2 dt``.
    joint_ranges:
        Limit each joint to the model's (URDF's) position range, as MuJoCo's ``jnt_range`` (default on).

    ``mj_model`` and ``mj_data`` are MuJoCo's model and data. A bad (NaN or
    huge, by MuJoCo's own bound) state makes :meth:`step` return a NaN state,
    as a diverged simulation, instead of MuJoCo's auto-reset. A floating base
    is converted to and from pinocchio's free-flyer conventions (module
    docstring). :meth:`push` and :meth:`apply_impulse` apply external
    world-frame forces for some steps; :meth:`contact_forces` reads the
    foot-floor forces, :meth:`external_wrenches` the wrench at a frame (a force-torque sensor's reading).
    A muscle robot's command is its muscle forces (module docstring).
    """

    def __init__(
        self,
        robot: Robot,
        dt: float = 1e-3,
        integrator: str = "euler",
        contact_boxes: Mapping[str, npt.ArrayLike] | None = None,
        floor_friction: float = 1.0,
        contact_solref: tuple[float, float] = CONTACT_SOLREF,
        floor_height: float = 0.0,
        contact_spheres: Mapping[str, float] | None = None,
        joint_ranges: bool = True,
    ) -> None:
        self.robot = robot
        self.dt = check_number("dt (seconds)", dt)
        self.integrator = integrator
        self.floor_height = check_real("floor_height", floor_height, "m")
        self.contact_boxes: dict[str, HalfSizes] = resolve_contact_boxes(robot, contact_boxes)
        """the collision boxes ``{frame name: (hx, hy, hz)}`` [m]; empty: no contacts"""
        self.floor_friction = check_number("floor_friction", floor_friction, allow_zero=True)
        self.contact_solref = _check_solref(contact_solref)
        self.contact_spheres: dict[str, float] = check_contact_spheres(robot, contact_spheres)
        """the collision spheres ``{frame name: radius}`` [m]"""
        both = sorted(set(self.contact_spheres) & set(self.contact_boxes))
        if both:
            raise ConfigurationError(f"frames {both} have both a contact box and a contact sphere; give each one")
        self.joint_ranges = bool(joint_ranges)
        self.spec = build_spec(robot, self.dt, integrator, self.contact_boxes, self.floor_friction,
                               self.contact_solref, self.floor_height, self.contact_spheres, self.joint_ranges)
        try:
            self.mj_model = self.spec.compile()
        except ValueError as exc:
            raise ConfigurationError(f"MujocoPlant: MuJoCo cannot compile the model of {robot.name}: {exc}") from None
        self.mj_data = mujoco.MjData(self.mj_model)
        self._scratch = mujoco.MjData(self.mj_model)
        model = robot.model
        self._floating = robot.floating_base
        first = 2 if self._floating else 1
        # pinocchio joint index -> MuJoCo body id (the body that carries the joint and its frames)
        self._body_of_joint = {0: 0}
        for j in range(1, model.njoints):
            self._body_of_joint[j] = int(self.mj_model.body(_body_name(model, j)).id)
        if self._floating:
            free = self.mj_model.joint(str(model.names[1]))
            self._free_qpos, self._free_dof = int(free.qposadr[0]), int(free.dofadr[0])
        # index maps: pinocchio's q / qd entries <-> MuJoCo's qpos / qvel / ctrl entries, by joint name
        q_scalar, qpos_scalar, q_unbounded, qpos_unbounded, v_idx, dof_idx, act_idx = [], [], [], [], [], [], []
        for j in range(first, model.njoints):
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
            if robot.muscles is None:
                act_idx.append(int(self.mj_model.actuator(name).id))
        self._q_scalar = np.array(q_scalar, dtype=np.intp)
        self._qpos_scalar = np.array(qpos_scalar, dtype=np.intp)
        self._q_unbounded = np.array(q_unbounded, dtype=np.intp)
        self._qpos_unbounded = np.array(qpos_unbounded, dtype=np.intp)
        # pinocchio velocity index n0 + i <-> MuJoCo dof self._dof[i]; actuated joint i <-> ctrl self._ctrl[i]
        order = np.argsort(v_idx)
        self._v_joints = np.array(v_idx, dtype=np.intp)[order]
        self._dof = np.array(dof_idx, dtype=np.intp)[order]
        self._ctrl = (np.array(act_idx, dtype=np.intp)[order] if robot.muscles is None else
                      np.array([int(self.mj_model.actuator(m).id) for m in robot.muscles.names], dtype=np.intp))
        self._box_geoms = {int(self.mj_model.geom(name).id): name for name in [*self.contact_boxes,
                                                                                *self.contact_spheres]}
        self._pushes: list[_Push] = []
        self._pushed: list[tuple[int, Array, Array]] = []  # (body, world point, force) of the last step's pushes
        self._diverged = False
        self.reset(robot.q_rest, np.zeros(robot.nv))

    def __repr__(self) -> str:
        boxes = f", contact_boxes={list(self.contact_boxes)}" if self.contact_boxes else ""
        return f"MujocoPlant({self.robot.name!r}, dt={self.dt}, integrator={self.integrator!r}{boxes})"

    @property
    def t(self) -> float:
        """Time since :meth:`reset` [s], ``k * dt`` after ``k`` steps (no accumulated rounding, as
        :class:`~wbc.sim.PinocchioPlant`; MuJoCo's own ``data.time`` sums ``dt`` step by step)."""
        return self._k * self.dt

    # -- state conversion ------------------------------------------------
    def _set_state(self, data: mujoco.MjData, q: Array, qd: Array) -> None:
        data.qpos[self._qpos_scalar] = q[self._q_scalar]
        if self._q_unbounded.size:  # pinocchio (cos, sin) -> MuJoCo angle
            data.qpos[self._qpos_unbounded] = np.arctan2(q[self._q_unbounded + 1], q[self._q_unbounded])
        data.qvel[self._dof] = qd[self._v_joints]
        if self._floating:  # [x y z qx qy qz qw], [v omega] local -> [x y z qw qx qy qz], [R v, omega]
            a, d = self._free_qpos, self._free_dof
            wxyz = np.array([q[6], q[3], q[4], q[5]])
            data.qpos[a : a + 3] = q[:3]
            data.qpos[a + 3 : a + 7] = wxyz
            data.qvel[d : d + 3] = _rotation(wxyz) @ qd[:3]
            data.qvel[d + 3 : d + 6] = qd[3:6]

    def _q(self, data: mujoco.MjData) -> Array:
        q = np.empty(self.robot.nq)
        qpos = data.qpos
        q[self._q_scalar] = qpos[self._qpos_scalar]
        if self._q_unbounded.size:
            angle = qpos[self._qpos_unbounded]
            q[self._q_unbounded], q[self._q_unbounded + 1] = np.cos(angle), np.sin(angle)
        if self._floating:
            a = self._free_qpos
            q[:3] = qpos[a : a + 3]
            q[3:6] = qpos[a + 4 : a + 7]
            q[6] = qpos[a + 3]
        return q

    def _qd(self, data: mujoco.MjData) -> Array:
        qd = np.empty(self.robot.nv)
        qd[self._v_joints] = data.qvel[self._dof]
        if self._floating:  # the rotation of qpos, not data.xmat: after integration xmat is one step old
            a, d = self._free_qpos, self._free_dof
            qd[:3] = _rotation(data.qpos[a + 3 : a + 7]).T @ data.qvel[d : d + 3]
            qd[3:6] = data.qvel[d + 3 : d + 6]
        return qd

    def _checked(self, q: npt.ArrayLike, qd: npt.ArrayLike) -> tuple[Array, Array]:
        q_ = self.robot.check_q(q)
        qd_ = self.robot.check_v(qd)
        if self._floating and not np.linalg.norm(q_[3:7]) > 1e-9:
            raise InvalidState(f"q[3:7] is the base quaternion (x, y, z, w) and must not be zero, got {q_[3:7]}")
        return q_, qd_

    def reset(self, q: npt.ArrayLike, qd: npt.ArrayLike) -> None:
        """Put the plant in state ``(q, qd)`` (pinocchio's conventions) at ``t = 0``; cancels any push."""
        try:
            q_, qd_ = self._checked(q, qd)
        except InvalidState as exc:
            raise InvalidState(f"plant reset: {exc}") from None
        mujoco.mj_resetData(self.mj_model, self.mj_data)
        self._set_state(self.mj_data, q_, qd_)
        mujoco.mj_forward(self.mj_model, self.mj_data)
        self._pushes = []
        self._pushed = []
        self._diverged = False
        self._k = 0

    def acceleration(self, q: npt.ArrayLike, qd: npt.ArrayLike, u: npt.ArrayLike) -> Array:
        """MuJoCo's ``qacc`` in pinocchio's order and convention for state ``(q, qd)`` and command ``u``.

        Contacts included, pushes not, the state untouched. For a free joint,
        MuJoCo's world-frame linear acceleration ``a`` becomes pinocchio's
        ``vdot = R^T a - omega x v`` (``v``, ``omega`` in the base frame).
        """
        data = self._scratch
        mujoco.mj_resetData(self.mj_model, data)
        q_, qd_ = self._checked(q, qd)
        self._set_state(data, q_, qd_)
        data.ctrl[self._ctrl] = check_command(u, self.robot.nu)
        mujoco.mj_forward(self.mj_model, data)
        qdd = np.empty(self.robot.nv)
        qdd[self._v_joints] = data.qacc[self._dof]
        if self._floating:
            d = self._free_dof
            rot = _rotation(data.qpos[self._free_qpos + 3 : self._free_qpos + 7])
            qdd[:3] = rot.T @ data.qacc[d : d + 3] - np.cross(qd_[3:6], qd_[:3])
            qdd[3:6] = data.qacc[d + 3 : d + 6]
        return qdd

    # -- stepping --------------------------------------------------------
    def step(self, u: npt.ArrayLike) -> tuple[Array, Array]:
        """``mj_step`` with the state checks done here: a command, acceleration, position or velocity
        entry beyond MuJoCo's ``mjMAXVAL`` (1e10), or NaN, marks the plant diverged (NaN state from then
        on, until :meth:`reset`) instead of MuJoCo's warning, log file and auto-reset."""
        u_ = check_command(u, self.robot.nu)
        model, data = self.mj_model, self.mj_data
        if not self._diverged and np.max(np.abs(u_), initial=0.0) < _MAXVAL:
            data.ctrl[self._ctrl] = u_
            if self._pushes:
                self._forward_with_pushes(model, data)
            else:
                self._pushed = []
                mujoco.mj_forward(model, data)
            if np.max(np.abs(data.qacc), initial=0.0) < _MAXVAL:
                self._integrate(model, data)
                self._diverged = not (np.max(np.abs(data.qpos), initial=0.0) < _MAXVAL
                                      and np.max(np.abs(data.qvel), initial=0.0) < _MAXVAL)
            else:
                self._diverged = True
        else:
            self._diverged = True
        self._k += 1
        if self._diverged:
            return np.full(self.robot.nq, math.nan), np.full(self.robot.nv, math.nan)
        return self._q(data), self._qd(data)

    def _integrate(self, model: mujoco.MjModel, data: mujoco.MjData) -> None:
        """The integration half of ``mj_step`` (after ``mj_forward``), as MuJoCo dispatches it."""
        if self.integrator == "euler":
            mujoco.mj_Euler(model, data)
        elif self.integrator == "rk4":
            mujoco.mj_RungeKutta(model, data, 4)
        else:
            mujoco.mj_implicit(model, data)

    def _forward_with_pushes(self, model: mujoco.MjModel, data: mujoco.MjData) -> None:
        """``mj_forward`` with ``xfrc_applied`` set from this step's kinematics (the point of
        application moves with the body): the position stage, the pushes, then the rest."""
        mujoco.mj_fwdPosition(model, data)
        data.xfrc_applied[:] = 0.0
        self._pushed = []
        for push in self._pushes:
            b = push.body
            point = data.xpos[b] + data.xmat[b].reshape(3, 3) @ push.point
            data.xfrc_applied[b, :3] += push.force
            data.xfrc_applied[b, 3:] += np.cross(point - data.xipos[b], push.force)
            self._pushed.append((b, point, push.force.copy()))
        mujoco.mj_forwardSkip(model, data, int(mujoco.mjtStage.mjSTAGE_POS), 0)
        data.xfrc_applied[:] = 0.0  # mj_forward recomputes nothing from it until the next push step
        for push in self._pushes:
            push.steps -= 1
        self._pushes = [p for p in self._pushes if p.steps > 0]

    # -- external forces ---------------------------------------------------
    def push(self, frame: str, force: npt.ArrayLike, duration: float = 0.01) -> int:
        """Apply the world-frame ``force`` [N] at the origin of ``frame`` for the next
        ``n = max(1, round(duration / dt))`` steps; returns ``n``.

        The force acts on the MuJoCo body that carries the frame (MuJoCo's
        ``xfrc_applied``: the force at the body's centre of mass plus the
        moment of the lever from there to the frame, recomputed every step).
        Pushes add up; :meth:`reset` cancels them.
        """
        frame_id = self.robot.frame_id(frame)
        joint = int(self.robot.model.frames[frame_id].parentJoint)
        if joint == 0:
            raise ConfigurationError(f"push: frame {frame!r} is fixed to the world; push a frame of a moving body")
        force_ = check_vector("push: force (world axes)", force, 3, "N")
        seconds = check_number("push: duration (seconds)", duration)
        steps = max(1, round(seconds / self.dt))
        point = np.array(self.robot.model.frames[frame_id].placement.translation, dtype=float)
        self._pushes.append(_Push(self._body_of_joint[joint], point, force_, steps))
        return steps

    def apply_impulse(self, frame: str, impulse: npt.ArrayLike, duration: float = 0.01) -> int:
        """Apply the world-frame ``impulse`` [N s] at the origin of ``frame``, spread as a constant
        force ``impulse / (n dt)`` over the next ``n = max(1, round(duration / dt))`` steps
        (so the impulse given is exactly ``impulse``); returns ``n``. See :meth:`push`."""
        impulse_ = check_vector("apply_impulse: impulse (world axes)", impulse, 3, "N s")
        seconds = check_number("apply_impulse: duration (seconds)", duration)
        steps = max(1, round(seconds / self.dt))
        return self.push(frame, impulse_ / (steps * self.dt), steps * self.dt)

    # -- contacts ------------------------------------------------------------
    def contact_forces(self) -> dict[str, Array]:
        """Total world-frame contact force [N] on each contact box or sphere, by frame name.

        Summed over MuJoCo's active contacts (``mj_contactForce``) of the last
        ``mj_forward``: after :meth:`step`, the force that acted during that
        step; after :meth:`reset`, the force in the reset state. A box not in
        contact gets zeros; ``{}`` when the plant has no contact boxes.
        """
        model, data = self.mj_model, self.mj_data
        totals = {name: np.zeros(3) for name in [*self.contact_boxes, *self.contact_spheres]}
        wrench = np.zeros(6)
        for i in range(data.ncon):
            contact = data.contact[i]
            if contact.efc_address < 0:  # beyond the margin: not a constraint, no force
                continue
            mujoco.mj_contactForce(model, data, i, wrench)
            # the contact frame's rows are the normal (from geom1 to geom2) and two tangents, in world axes;
            # the force is the one geom1 applies to geom2
            force = contact.frame.reshape(3, 3).T @ wrench[:3]
            geom1, geom2 = int(contact.geom[0]), int(contact.geom[1])
            if geom2 in self._box_geoms:
                totals[self._box_geoms[geom2]] += force
            if geom1 in self._box_geoms:
                totals[self._box_geoms[geom1]] -= force
        return totals


    def external_wrenches(self, frames: Sequence[str]) -> dict[str, Array]:
        """The wrench the environment exerted on each frame's body during the last step, as a force-torque
        sensor there reads it: every contact force on the body's boxes and every push on the body, summed as
        ``(f [N], tau [N m])`` about the frame's ORIGIN, world axes (the form of :mod:`wbc.wrenches`). After
        :meth:`reset`: the contacts of the reset state. Raises :class:`~wbc.errors.FrameNotFound`."""
        data, robot = self.mj_data, self.robot
        out: dict[str, Array] = {}
        for frame in frames:
            placement = robot.model.frames[robot.frame_id(frame)]
            body = self._body_of_joint[int(placement.parentJoint)]
            origin = data.xpos[body] + data.xmat[body].reshape(3, 3) @ np.array(placement.placement.translation)
            wrench = np.zeros(6)
            for point, force in self._body_forces(body):
                wrench[:3] += force
                wrench[3:] += np.cross(point - origin, force)
            out[frame] = wrench
        return out

    def _body_forces(self, body: int) -> list[tuple[Array, Array]]:
        """``(world point, force)`` of every contact on MuJoCo body ``body`` and every push on it, last step."""
        model, data = self.mj_model, self.mj_data
        out = [(point.copy(), force) for b, point, force in self._pushed if b == body]
        wrench = np.zeros(6)
        for i in range(data.ncon):
            contact = data.contact[i]
            if contact.efc_address < 0:
                continue
            geom1, geom2 = int(contact.geom[0]), int(contact.geom[1])
            on1, on2 = int(model.geom_bodyid[geom1]) == body, int(model.geom_bodyid[geom2]) == body
            if not (on1 or on2):
                continue
            mujoco.mj_contactForce(model, data, i, wrench)
            force = contact.frame.reshape(3, 3).T @ wrench[:3]  # what geom1 applies to geom2, world axes
            if on2:
                out.append((np.array(contact.pos), force))
            if on1:
                out.append((np.array(contact.pos), -force))
        return out


def _check_solref(solref: object) -> tuple[float, float]:
    arr = np.asarray(solref, dtype=float) if _is_numeric(solref) else np.full(0, math.nan)
    if arr.shape != (2,) or not np.all(np.isfinite(arr)) or np.any(arr <= 0):
        raise ConfigurationError(f"contact_solref must be (timeconst [s], dampratio), both > 0, got {solref!r}")
    return float(arr[0]), float(arr[1])
