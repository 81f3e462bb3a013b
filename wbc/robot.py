"""The robot model and the per-tick terms every task reads.

A :class:`Robot` wraps a pinocchio model and its (preallocated) data. Once per
control tick :meth:`Robot.terms` runs ONE pinocchio pass and returns a
:class:`Terms` object holding the rigid-body dynamics

.. math:: M(q)\\,\\ddot q + h(q, \\dot q) = u, \\qquad F = -h = -(C + G),

and lazily, per frame, the placement, the Jacobian and the drift
:math:`\\dot J \\dot q` that tasks read. Units: SI (m, rad, kg, N, N m, s).
"""

from __future__ import annotations

import contextlib
import enum
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
import numpy.typing as npt
import pinocchio as pin
from scipy.linalg.blas import ddot

from wbc.errors import ConfigurationError, FrameNotFound, InvalidState, JointNotFound, StateOverflow, as_array
from wbc.qp.kernels import floating_kernels
from wbc.tolerances import UNIT_QUATERNION

if TYPE_CHECKING:
    from wbc.muscles import Muscles

Array = npt.NDArray[np.float64]

FREE_FLYER = "JointModelFreeFlyer"

HalfSizes = tuple[float, float, float]
"""half sizes ``(hx, hy, hz)`` of a box [m]"""


def is_floating_base(model: pin.Model) -> bool:
    """True when the first joint of ``model`` is a free flyer (a 6-DOF unactuated base).

    Decided by the joint's type, never by its name.
    """
    return bool(model.njoints > 1 and model.joints[1].shortname() == FREE_FLYER)


class ActuatorSpace(enum.Enum):
    """What a robot's motor command ``u`` is (:attr:`Robot.actuator_space`, :attr:`wbc.TickResult.space`)."""

    JOINT = "joint"
    """``u`` is the actuated joints' torques [N m] (forces [N] on prismatic joints), shape ``(nv - n_unactuated,)``"""
    MUSCLE = "muscle"
    """``u`` is the muscles' forces [N], shape ``(nm,)``, ``0 <= u <= f_max``; the joints feel ``D u``
    (:mod:`wbc.muscles`)"""


@dataclass(frozen=True)
class RobotInfo:
    """What a robot file says beyond the model: a description, the usual end-effector frame, the sole frames
    a floating base stands on (``feet``), the simulator's contact boxes under frames (None: not
    declared), the URDF the model was built from (its meshes are the replay's, :mod:`wbc.replay`), and the
    joints' braking acceleration; and what :func:`wbc.robots.dump_robot` needs to write the file back: the joints
    kept (None: all), the SRDF and its reference configuration, the added frames
    (``{name: {parent, translation, rpy}}``)."""

    description: str = ""
    end_effector: str | None = None
    source: Path | None = None
    feet: tuple[str, ...] = ()
    contact_boxes: dict[str, HalfSizes] | None = None
    urdf: Path | None = None
    joints: tuple[str, ...] | None = None
    srdf: Path | None = None
    reference: str | None = None
    frames: dict[str, dict[str, object]] = field(default_factory=dict)
    acceleration_limit: npt.NDArray[np.float64] | None = None
    """per actuated joint, the braking ``a_max`` [rad/s^2] of its position limits (:mod:`wbc.joint_limits`);
    None: the default"""


class Robot:
    """A rigid-body robot: pinocchio model, its data, limits and rest posture.

    Parameters
    ----------
    model:
        A pinocchio model. Fixed base, or floating base with a free flyer as
        its first joint.
    name:
        A name for messages and reports.
    q_rest:
        Rest configuration, shape ``(nq,)``; defaults to ``pin.neutral(model)``.
    info:
        Description and end-effector frame, as read from a robot file.
    muscles:
        A fixed-base robot actuated by muscles (:class:`wbc.muscles.Muscles`): its command is then the
        muscle forces (``nu = nm``, :attr:`actuator_space` ``MUSCLE``, :attr:`effort_limit` their ``f_max``).
    """

    def __init__(
        self,
        model: pin.Model,
        name: str = "robot",
        q_rest: npt.ArrayLike | None = None,
        info: RobotInfo | None = None,
        muscles: Muscles | None = None,
    ) -> None:
        self.model = model
        self.info = info if info is not None else RobotInfo()
        self.data = model.createData()
        self._minv_data = model.createData()
        self.name = name
        self.floating_base = is_floating_base(model)
        self.nq = model.nq
        self.nv = model.nv
        # a free flyer has 6 velocity coordinates, none actuated
        self.n_unactuated = 6 if self.floating_base else 0
        self.nj = self.nv - self.n_unactuated
        """the number of actuated joint coordinates: the size of a joint-space command ``u1``"""
        first = 2 if self.floating_base else 1
        self.joint_names: tuple[str, ...] = tuple(model.names[i] for i in range(first, model.njoints))
        self.frame_names: tuple[str, ...] = tuple(f.name for f in model.frames)
        self._frame_ids = {name_: i for i, name_ in enumerate(self.frame_names)}
        self.S: Array = np.hstack([np.zeros((self.nj, self.n_unactuated)), np.eye(self.nj)])
        """Actuation selection matrix, shape ``(nv - n_unactuated, nv)``: ``qd_actuated = S qd``."""
        if muscles is not None and (self.floating_base or muscles.D.shape[0] != self.nv):
            raise ConfigurationError(f"muscles act on a fixed-base robot's nv = {self.nv} joints; {name} has a "
                                     f"{'floating' if self.floating_base else 'fixed'} base and D has "
                                     f"{muscles.D.shape[0]} rows")
        self.muscles: Muscles | None = muscles
        """the muscles of a muscle robot (None: the joints are its actuators)"""
        self.actuator_space = ActuatorSpace.JOINT if muscles is None else ActuatorSpace.MUSCLE
        self.nu = self.nj if muscles is None else muscles.count
        """the size of the motor command ``u``: the actuated joints, or the muscles"""
        self.effort_limit: Array = (np.array(model.effortLimit[self.n_unactuated :], dtype=float) if muscles is None
                                    else muscles.f_max.copy())
        """Limits of the command [N m or N], shape ``(nu,)``: the actuated joints' torque limits, or the muscles'
        ``f_max``."""
        self.weight = float(pin.computeTotalMass(model) * np.linalg.norm(model.gravity.linear))
        """The robot's weight ``m |g|`` [N]."""
        self.velocity_limit: Array = np.array(model.velocityLimit[self.n_unactuated :], dtype=float)
        self.lower_position_limit: Array = np.array(model.lowerPositionLimit, dtype=float)
        self.upper_position_limit: Array = np.array(model.upperPositionLimit, dtype=float)
        self.q_neutral: Array = pin.neutral(model)
        self.q_rest: Array = self.q_neutral.copy() if q_rest is None else self.check_q(q_rest, "q_rest")
        self._zero_v = np.zeros(self.nv)
        self._ones_v = np.ones(self.nv)
        self._placements = self.data.oMf  # (pinocchio's vector of frame placements, read in place)
        # pinocchio's M, C + G, G and the CoM Jacobian as numpy views of the data's own memory, made once (each read of
        # data.M makes a new view; the data's matrices are never reallocated, and the views follow every pass)
        self._M, self._nle, self._g, self._Jcom = self.data.M, self.data.nle, self.data.g, self.data.Jcom
        self._com, self._acom = self.data.com[0], self.data.acom[0]  # (the whole body's CoM and its acceleration)
        self._frame_views: dict[int, tuple[Array, Array]] = {}
        """each frame's position and rotation as views of the data's placement (:meth:`Terms.live_frame`)"""
        self._quaternion = 3 if self.floating_base else -1  # (where the base quaternion sits in q)

    @classmethod
    def from_pinocchio(cls, model: pin.Model, name: str = "robot", q_rest: npt.ArrayLike | None = None,
                       muscles: Muscles | None = None) -> Robot:
        """Wrap a pinocchio model built in code (e.g. ``pin.buildSampleModelManipulator()``)."""
        return cls(model, name=name, q_rest=q_rest, muscles=muscles)

    @property
    def actuator_names(self) -> tuple[str, ...]:
        """The names of the command's entries: the actuated velocity coordinates, or the muscles."""
        if self.muscles is not None:
            return self.muscles.names
        names: list[str] = []
        for j in range(2 if self.floating_base else 1, self.model.njoints):
            joint = str(self.model.names[j])
            nv = int(self.model.nvs[j])
            names += [joint] if nv == 1 else [f"{joint}:{i}" for i in range(nv)]
        return tuple(names)

    def joint_torques(self, u: Array) -> Array:
        """The actuated joints' torques [N m] of a command ``u``: ``u`` itself, or ``D u`` for muscles."""
        return u if self.muscles is None else self.muscles.torques(u)

    def __repr__(self) -> str:
        base = "floating" if self.floating_base else "fixed"
        muscles = "" if self.muscles is None else f", muscles={self.muscles.count}"
        return f"Robot({self.name!r}, nq={self.nq}, nv={self.nv}, nu={self.nu}, base={base}{muscles})"

    # -- names -----------------------------------------------------------
    def frame_id(self, name: str) -> int:
        """Index of frame ``name``; raises :class:`FrameNotFound` listing the frames."""
        try:
            return self._frame_ids[name]
        except KeyError:
            raise FrameNotFound(name, self.frame_names) from None

    def velocity_indices(self, joints: list[str] | tuple[str, ...]) -> npt.NDArray[np.intp]:
        """Velocity-vector indices of the named joints (each of one DOF or more)."""
        out: list[int] = []
        for joint in joints:
            if joint not in self.joint_names:
                raise JointNotFound(joint, self.joint_names)
            j = self.model.getJointId(joint)
            out.extend(range(self.model.idx_vs[j], self.model.idx_vs[j] + self.model.nvs[j]))
        return np.array(out, dtype=np.intp)

    def configuration_indices(self, joints: list[str] | tuple[str, ...]) -> npt.NDArray[np.intp]:
        """Configuration-vector indices of the named joints."""
        out: list[int] = []
        for joint in joints:
            if joint not in self.joint_names:
                raise JointNotFound(joint, self.joint_names)
            j = self.model.getJointId(joint)
            out.extend(range(self.model.idx_qs[j], self.model.idx_qs[j] + self.model.nqs[j]))
        return np.array(out, dtype=np.intp)

    # -- validation ------------------------------------------------------
    def check_q(self, q: npt.ArrayLike, name: str = "q", own: bool = False) -> Array:
        """``q`` as a float vector of ``nq`` finite numbers; on a floating base its quaternion ``q[3:7]`` must
        have unit norm to :data:`~wbc.tolerances.UNIT_QUATERNION` (a state estimator's round-off passes; a
        quaternion of norm 0 or 2 is a bug upstream, not a rotation), and is normalised to 1 (a copy).
        ``own``: always an array of its own (the caller's is copied where it is not normalised).
        Raises :class:`~wbc.errors.InvalidState`."""
        arr = _check_state_vector(name, q, self.nq)
        if self.floating_base:
            quaternion = arr[3:7]
            norm = math.sqrt(quaternion.dot(quaternion))  # np.linalg.norm's own sum
            if not abs(norm - 1.0) <= UNIT_QUATERNION:
                raise InvalidState(f"{name}[3:7], the base quaternion (x, y, z, w), must have unit norm (to "
                                   f"{UNIT_QUATERNION:g}); its norm is {norm:.6g}")
            if norm != 1.0:
                arr = arr.copy()
                arr[3:7] /= norm
                return arr
        return arr.copy() if own else arr

    def check_v(self, v: npt.ArrayLike, name: str = "qd") -> Array:
        return _check_state_vector(name, v, self.nv)

    def standing_start(self) -> Array:
        """``q_rest`` with a floating base moved up or down so that the lowest of its ``feet`` (the robot file's
        sole frames) is at ``z = 0``, on the floor; ``q_rest`` itself otherwise (computed on a pinocchio data of
        its own)."""
        q = self.q_rest.copy()
        if not (self.floating_base and self.info.feet):
            return q
        data = self.model.createData()
        pin.framesForwardKinematics(self.model, data, q)
        q[2] -= min(float(data.oMf[self.frame_id(f)].translation[2]) for f in self.info.feet)
        return q

    def random_state(self, rng: np.random.Generator, speed: float = 1.0) -> tuple[Array, Array]:
        """A random configuration within the joint limits and a random velocity [rad/s]."""
        lo = np.where(np.isfinite(self.lower_position_limit), self.lower_position_limit, -np.pi)
        hi = np.where(np.isfinite(self.upper_position_limit), self.upper_position_limit, np.pi)
        lo, hi = np.maximum(lo, -np.pi), np.minimum(hi, np.pi)
        if self.nq == self.nv and not self.floating_base:
            q = rng.uniform(lo, hi)
        else:  # non-Euclidean joints: pinocchio's sampler, seeded from rng
            pin.seed(int(rng.integers(0, 2**31 - 1)))
            q = pin.randomConfiguration(self.model, lo, hi)
        if self.floating_base:  # keep the base near the origin, unit quaternion
            q[:3] = rng.uniform(-0.5, 0.5, 3)
            quat = rng.normal(size=4)
            q[3:7] = quat / np.linalg.norm(quat)
        return q, speed * rng.uniform(-1.0, 1.0, self.nv)

    # -- the tick --------------------------------------------------------
    def terms(self, q: npt.ArrayLike, qd: npt.ArrayLike, wrenches: dict[int, Array] | None = None) -> Terms:
        """Run the one pinocchio pass of a tick and return its :class:`Terms` (with the tick's measured
        ``wrenches``, ``{frame index: wrench}`` as :func:`wbc.wrenches.check_wrenches` makes them).

        ``computeAllTerms`` gives ``M``, ``h = C + G``, ``G``, the joint
        Jacobians, the CoM and its Jacobian, and the joints' bias accelerations (``qdd = 0``, the same
        recursion as ``forwardKinematics(q, qd, 0)``) from which every drift ``Jdot qd`` is read;
        ``updateFramePlacements`` the frames. ``M^-1`` is computed on first use
        (:attr:`Terms.Minv`). ``q``, ``qd``, ``M``, ``h`` and ``g`` are the tick's own copies (a problem
        built from them can be solved after a later tick); the frame quantities read through it come from
        this robot's data and are valid until the next call.
        """
        compiled = floating_kernels()
        checked = False
        if compiled is not None:  # (the same checks and copies in one compiled call; what it refuses, a state that
            q_own, qd_own = np.empty(self.nq), np.empty(self.nv)  # is not two float vectors of the state's sizes
            with contextlib.suppress(TypeError):  # or fails a check, is told by check_q, check_v)
                checked = compiled.checked_state(q, qd, self._quaternion, UNIT_QUATERNION, q_own,
                                                 qd_own) == compiled.STATE_OK
        if checked:
            q, qd = q_own, qd_own
        else:
            q = self.check_q(q, own=True)  # Terms keeps q (the lazy M^-1 reads it): not the caller's array
            qd = self.check_v(qd).copy()
        model, data = self.model, self.data
        pin.computeAllTerms(model, data, q, qd)
        M = np.empty_like(self._M, order="K")  # (the tick's own M, C + G and G: the next pass writes the data's)
        h, g = np.empty(self.nv), np.empty(self.nv)
        ones = self._ones_v  # (a NaN or an infinity, or an overflow, makes the sum one; scipy's ddot warns of none)
        if compiled is not None:
            finite = compiled.copied_dynamics(self._M, self._nle, self._g, ones, M, h, g)
        else:
            M[:], h[:], g[:] = self._M, self._nle, self._g
            finite = math.isfinite(ddot(h, h) + ones.dot(M.dot(ones)))
        if not finite:
            raise StateOverflow("the dynamics of this state overflow (M or C + G is not finite): q or qd is far "
                               "outside any physical range")
        pin.updateFramePlacements(model, data)
        return Terms(self, q, qd, M, h, g, wrenches)

    def inverse_inertia(self, q: Array) -> Array:
        """``M(q)^-1`` by pinocchio's recursive ABA-like algorithm (no dense inversion), on a data of
        its own (the tick's data is left as it is); a fresh array."""
        return np.array(pin.computeMinverse(self.model, self._minv_data, q))


def _check_state_vector(name: str, value: npt.ArrayLike, size: int) -> Array:
    if (type(value) is np.ndarray and value.dtype == np.float64 and value.shape == (size,)
            and _all_finite(value)):
        return value
    arr = as_array(name, value, InvalidState)
    if arr.shape != (size,):
        raise InvalidState(f"{name} must have shape ({size},), got shape {arr.shape}")
    if not _all_finite(arr):
        bad = np.flatnonzero(~np.isfinite(arr)).tolist()
        raise InvalidState(f"{name} must be finite; entries {bad} are NaN or inf")
    return arr


def _all_finite(value: Array) -> bool:
    """Whether every entry of the float vector ``value`` is finite. Where the sum of its squares (BLAS's ``ddot``,
    scipy's: it warns of nothing) is finite, every entry is (a NaN or an infinity would make the sum one); where
    it is not, ``np.isfinite`` decides (finite entries can square past 1.8e308; an empty vector is finite, and
    ``ddot`` takes none). For a state vector, a tenth of the time of numpy's two calls."""
    return not value.size or math.isfinite(ddot(value, value)) or bool(np.logical_and.reduce(np.isfinite(value)))


class Terms:
    """Everything a task may read at one tick; computed by :meth:`Robot.terms`.

    ``M`` [kg m^2] is the joint-space inertia, ``Minv`` its inverse, ``h`` the
    nonlinear effects ``C qd + G`` [N m] and ``g`` the gravity torque ``G``.
    ``Minv`` and the frame quantities are computed on first use and cached for this tick only
    (a floating base with a diagonal metric never needs ``Minv``).
    """

    __slots__ = ("M", "_Minv", "_centroidal", "_centroidal_drift", "_com", "_com_drift", "_com_jacobian", "_drifts",
                 "_jacobians", "g", "h", "q", "qd", "robot", "wrenches")

    def __init__(self, robot: Robot, q: Array, qd: Array, M: Array, h: Array, g: Array,
                 wrenches: dict[int, Array] | None = None) -> None:
        self.robot = robot
        self.wrenches: dict[int, Array] = {} if wrenches is None else wrenches
        """the measured external wrenches of this tick, ``{frame index: (f, tau)}`` (see :mod:`wbc.wrenches`)"""
        self.q = q
        self.qd = qd
        self.M = M
        self._Minv: Array | None = None
        self.h = h
        self.g = g
        self._jacobians: dict[int, Array] = {}
        self._drifts: dict[int, Array] = {}
        self._com: Array | None = None
        self._com_drift: Array | None = None
        self._com_jacobian: Array | None = None
        self._centroidal: Array | None = None
        self._centroidal_drift: Array | None = None

    def wrench(self, frame: int) -> Array | None:
        """The measured wrench the environment exerts on the robot at frame ``frame`` (by index): ``(f [N],
        tau [N m])`` about its origin, world axes (:mod:`wbc.wrenches`); None when none was measured there."""
        return self.wrenches.get(frame)

    @property
    def Minv(self) -> Array:  # noqa: N802 (the maths name, as M and h)
        """``M^-1`` [1/(kg m^2)], shape ``(nv, nv)`` (see :meth:`Robot.inverse_inertia`)."""
        if self._Minv is None:
            self._Minv = self.robot.inverse_inertia(self.q)
        return self._Minv

    def frame_placement(self, frame: int) -> pin.SE3:
        """World placement of frame ``frame`` (by index): a copy, so that it stays this tick's placement
        after the robot's next :meth:`Robot.terms` (pinocchio's ``data.oMf`` entries are overwritten)."""
        return pin.SE3(self.robot._placements[frame])

    def live_placement(self, frame: int) -> pin.SE3:
        """World placement of frame ``frame`` (by index) as the robot's data holds it: no copy, so valid until the
        robot's next :meth:`Robot.terms` (a task reads it within its tick; :meth:`frame_placement` is the copy to
        keep)."""
        return self.robot._placements[frame]

    def live_frame(self, frame: int) -> tuple[Array, Array]:
        """World position [m] and rotation of frame ``frame`` (by index) as :meth:`live_placement`'s ``translation``
        and ``rotation``: views of the robot's data, made once for the robot (only read them; valid until its
        next :meth:`Robot.terms`, which writes them anew)."""
        views = self.robot._frame_views.get(frame)
        if views is None:
            placement = self.robot._placements[frame]
            views = self.robot._frame_views[frame] = (placement.translation, placement.rotation)
        return views

    def frame_position(self, frame: int) -> Array:
        """World position of frame ``frame``'s origin [m], shape ``(3,)``: a copy, as :meth:`frame_placement`."""
        return np.array(self.robot._placements[frame].translation)

    def frame_rotation(self, frame: int) -> Array:
        """World rotation of frame ``frame`` (its axes in world coordinates), shape ``(3, 3)``: a copy, as
        :meth:`frame_placement`."""
        return np.array(self.robot._placements[frame].rotation)

    def frame_jacobian(self, frame: int) -> Array:
        """Frame Jacobian in the LOCAL_WORLD_ALIGNED convention, shape ``(6, nv)``.

        Rows 0-2 map ``qd`` to the frame origin's linear velocity in world
        axes [m/s], rows 3-5 to its angular velocity in world axes [rad/s].
        """
        jac = self._jacobians.get(frame)
        if jac is None:
            robot = self.robot
            jac = pin.getFrameJacobian(robot.model, robot.data, frame, pin.LOCAL_WORLD_ALIGNED)
            self._jacobians[frame] = jac
        return jac

    def frame_drift(self, frame: int) -> Array:
        """``Jdot qd`` of the frame (classical acceleration at ``qdd = 0``), shape ``(6,)``.

        The linear part includes the ``omega x v`` term, so that
        ``xdd = J qdd + Jdot qd`` holds for the frame origin [m/s^2, rad/s^2]. Computed once a tick (a frame's
        position and orientation tasks read the same).
        """
        drift = self._drifts.get(frame)
        if drift is None:
            robot = self.robot
            acc = pin.getFrameClassicalAcceleration(robot.model, robot.data, frame, pin.LOCAL_WORLD_ALIGNED)
            drift = self._drifts[frame] = np.asarray(acc.vector)
        return drift

    def com(self) -> Array:
        """Centre of mass in world coordinates [m]: ``computeAllTerms``', the tick's own copy, made on first use (a
        later pinocchio pass of the tick, as :meth:`com_drift`'s, writes the robot's CoM again, in other round-off:
        every task of the tick reads the same)."""
        if self._com is None:
            self._com = np.array(self.robot._com)
        return self._com

    def com_jacobian(self) -> Array:
        """CoM Jacobian, shape ``(3, nv)``: the tick's own copy (a task's rows, which a problem keeps after the
        robot's next :meth:`Robot.terms`), made on first use."""
        if self._com_jacobian is None:
            self._com_jacobian = np.array(self.robot._Jcom)
        return self._com_jacobian

    def centroidal_matrix(self) -> Array:
        """The centroidal momentum matrix ``A_g`` (6, nv): ``A_g qd`` is the momentum about the CoM,
        linear [kg m/s] then angular [kg m^2/s], world axes; the tick's own copy, as :meth:`com_jacobian`."""
        if self._centroidal is None:
            self._centroidal = np.array(self.robot.data.Ag)
        return self._centroidal

    def centroidal_drift(self) -> Array:
        """``Adot_g qd`` (6,): the momentum rate at ``qdd = 0`` [N, N m] (computed on first use)."""
        if self._centroidal_drift is None:
            self.com()  # (read before this pass writes it again)
            robot = self.robot
            pin.computeCentroidalMomentumTimeVariation(robot.model, robot.data, self.q, self.qd, robot._zero_v)
            self._centroidal_drift = np.array(robot.data.dhg.vector)
        return self._centroidal_drift

    def com_drift(self) -> Array:
        """``Jcom_dot qd`` [m/s^2], from the bias accelerations of this tick."""
        if self._com_drift is None:
            self.com()  # (read before this pass writes it again)
            robot = self.robot
            pin.centerOfMass(robot.model, robot.data, pin.KinematicLevel.ACCELERATION, False)
            self._com_drift = np.array(robot._acom)
        return self._com_drift
