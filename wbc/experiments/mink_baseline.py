"""The kinematic baseline of Table 1: mink differential IK, then joint-space inverse dynamics.

Two stages, both on the same grid ``t_k = k dt`` as the control loop:

1. **IK** (:func:`ik_reference`). mink (``mink.Configuration`` on a MuJoCo
   model built from the robot's pinocchio model by
   :func:`wbc.sim.mujoco_plant.build_spec`, plus a site at the end-effector
   frame) solves, at each step, ``mink.solve_ik`` with ``solver="daqp"`` for a
   ``mink.FrameTask`` on that site (position cost 1 [1/m], orientation cost 0:
   the figure-eight constrains the position only, as :class:`~wbc.tasks.FramePosition`
   does for the whole-body laws; the target's rotation is the site's current one,
   so the task error is the pure position error) and a ``mink.PostureTask``
   towards ``q_rest`` with a small cost (``posture_cost`` [1/rad], default 1e-3) and
   gain 0.01 (1 % of the posture error per 1 ms step, a pull of about 10 1/s like the
   whole-body laws' rest posture; with mink's default gain 1 the IK oscillates
   between two wrist configurations near the arm's weak direction on talos_arm).
   The target of step ``k`` is ``x_d(t_{k+1})``; the step's velocity is
   integrated over ``dt``. Joint limits are not imposed (the MuJoCo model has
   none, see :mod:`wbc.sim.mujoco_plant`).
2. **Inverse dynamics** (:func:`inverse_dynamics_controller`). The sampled
   ``q_ref`` is differenced at ``dt`` (central differences inside, one-sided
   second-order at the ends) into ``qd_ref`` and ``qdd_ref``; a
   :class:`SampledTrajectory` interpolates them, and a wbc
   :class:`~wbc.Controller` with one :class:`~wbc.tasks.JointTrajectory` task
   on every joint is eq. (18) of the paper,

   .. math:: u = M (\\ddot q_{ref} + K_d (\\dot q_{ref} - \\dot q) + K_p (q_{ref} - q)) + C + G ,

   whatever the metric (``A = I`` leaves no freedom).

The IK does not read the plant's state (it is an open-loop kinematic plan), so
it runs ahead of the loop; its per-step time is kept so that a tick's cost,
IK step plus control, can be reported (:attr:`IKReference.step_us`).
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np
import numpy.typing as npt
import pinocchio as pin

from wbc.controller import Controller
from wbc.errors import BackendNotInstalled, ConfigurationError, ShapeError
from wbc.robot import Robot
from wbc.tasks import JointTrajectory
from wbc.trajectories import Trajectory, TrajectoryPoint

Array = npt.NDArray[np.float64]

SITE_NAME = "wbc_end_effector"
"""the name of the site added to the MuJoCo model at the end-effector frame"""


def _mujoco() -> Any:
    try:
        import mujoco
    except ImportError:  # pragma: no cover - a dependency
        raise BackendNotInstalled("the mink baseline needs mujoco; install it with: pip install mujoco") from None
    return mujoco


def _mink() -> Any:
    try:
        import mink
    except ImportError:  # pragma: no cover - a dependency
        raise BackendNotInstalled("the mink baseline needs mink; install it with: pip install mink") from None
    return mink


class SampledTrajectory(Trajectory):
    """A vector trajectory given by samples on the grid ``t_k = t0 + k dt``, linearly interpolated.

    ``positions``, ``velocities`` and ``accelerations`` have shape ``(n, dim)``
    (n >= 2); outside ``[t0, t0 + (n - 1) dt]`` the first or last sample is held.
    On the grid itself (where a runner at the same ``dt`` samples it) the
    samples are returned as given.
    """

    def __init__(
        self, t0: float, dt: float, positions: npt.ArrayLike, velocities: npt.ArrayLike,
        accelerations: npt.ArrayLike,
    ) -> None:
        if not (math.isfinite(dt) and dt > 0):
            raise ConfigurationError(f"dt must be a finite number of seconds > 0, got {dt!r}")
        if not math.isfinite(t0):
            raise ConfigurationError(f"t0 must be finite, got {t0!r}")
        arrays = [np.array(a, dtype=float) for a in (positions, velocities, accelerations)]
        shape = arrays[0].shape
        if len(shape) != 2 or shape[0] < 2:
            raise ShapeError(f"positions must have shape (n >= 2, dim), got {shape}")
        for name, arr in zip(("velocities", "accelerations"), arrays[1:], strict=True):
            if arr.shape != shape:
                raise ShapeError(f"{name} must have the shape of positions {shape}, got {arr.shape}")
        if not all(np.all(np.isfinite(a)) for a in arrays):
            raise ShapeError("the samples must be finite")
        self.t0, self.dt = float(t0), float(dt)
        self.positions, self.velocities, self.accelerations = arrays
        self.n, self.dim = shape

    def sample(self, t: float) -> TrajectoryPoint:
        s = (t - self.t0) / self.dt
        if s <= 0.0:
            k, w = 0, 0.0
        elif s >= self.n - 1:
            k, w = self.n - 2, 1.0
        else:
            k = math.floor(s)
            w = s - k
            if w < 1e-9:  # on the grid up to rounding: the sample itself
                w = 0.0
            elif w > 1.0 - 1e-9:
                k, w = k + 1, 0.0
                if k == self.n - 1:
                    k, w = self.n - 2, 1.0

        def at(a: Array) -> Array:
            value: Array = a[k] if w == 0.0 else (1.0 - w) * a[k] + w * a[k + 1]
            return value

        return TrajectoryPoint(at(self.positions), at(self.velocities), at(self.accelerations))


def differentiate(samples: npt.ArrayLike, dt: float) -> tuple[Array, Array]:
    """First and second time derivatives of ``samples`` (shape ``(n >= 4, dim)``) on a grid of step ``dt``.

    Central differences inside, second-order one-sided differences at both ends.
    """
    x = np.asarray(samples, dtype=float)
    if x.ndim != 2 or x.shape[0] < 4:
        raise ShapeError(f"samples must have shape (n >= 4, dim), got {x.shape}")
    v = np.empty_like(x)
    a = np.empty_like(x)
    v[1:-1] = (x[2:] - x[:-2]) / (2 * dt)
    v[0] = (-3 * x[0] + 4 * x[1] - x[2]) / (2 * dt)
    v[-1] = (3 * x[-1] - 4 * x[-2] + x[-3]) / (2 * dt)
    a[1:-1] = (x[2:] - 2 * x[1:-1] + x[:-2]) / dt**2
    a[0] = (2 * x[0] - 5 * x[1] + 4 * x[2] - x[3]) / dt**2
    a[-1] = (2 * x[-1] - 5 * x[-2] + 4 * x[-3] - x[-4]) / dt**2
    return v, a


def _wxyz(rotation: Array) -> Array:
    x, y, z, w = pin.Quaternion(rotation).coeffs()
    return np.array([w, x, y, z])


@dataclass
class MinkModel:
    """A MuJoCo model of ``robot`` for mink, with a site at the end-effector frame.

    ``qpos_index[i]`` is the MuJoCo ``qpos`` entry of pinocchio's ``q[i]``.
    """

    mj_model: Any
    site: str
    qpos_index: npt.NDArray[np.intp]

    def to_qpos(self, q: Array) -> Array:
        qpos = np.zeros(self.mj_model.nq)
        qpos[self.qpos_index] = q
        return qpos

    def to_q(self, qpos: Array) -> Array:
        return np.asarray(qpos[self.qpos_index], dtype=float)


def build_mink_model(robot: Robot, frame: str, dt: float) -> MinkModel:
    """The MuJoCo model of ``robot`` (:func:`wbc.sim.mujoco_plant.build_spec`) with a site named
    :data:`SITE_NAME` at ``frame``'s placement on the body of its parent joint.

    Only robots whose joints all have one configuration value (revolute or
    prismatic with bounds, ``nq == nv``) are supported.
    """
    _mujoco()
    from wbc.sim.mujoco_plant import build_spec

    model = robot.model
    if robot.nq != robot.nv:
        raise ConfigurationError(f"the mink baseline needs nq == nv (revolute or prismatic joints); {robot.name} has "
                                 f"nq={robot.nq}, nv={robot.nv}")
    fid = robot.frame_id(frame)
    pin_frame = model.frames[fid]
    parent = int(pin_frame.parentJoint)
    if parent == 0:
        raise ConfigurationError(f"frame {frame!r} is fixed to the world; the IK baseline needs a frame on a "
                                 "moving body")
    spec = build_spec(robot, dt)
    compiled = spec.compile()
    body_name = compiled.body(int(compiled.joint(str(model.names[parent])).bodyid[0])).name
    placement = pin_frame.placement
    spec.body(body_name).add_site(name=SITE_NAME, pos=np.array(placement.translation, dtype=float),
                                  quat=_wxyz(np.array(placement.rotation)))
    mj_model = spec.compile()
    index = np.empty(robot.nq, dtype=np.intp)
    for j in range(1, model.njoints):
        index[int(model.idx_qs[j])] = int(mj_model.joint(str(model.names[j])).qposadr[0])
    return MinkModel(mj_model, SITE_NAME, index)


@dataclass
class IKReference:
    """The IK's joint reference on the grid ``t_k = k dt``, ``k = 0 .. n - 1``.

    ``q``, ``qd``, ``qdd`` have shape ``(n, nv)``; ``x`` is the site position
    reached by the IK at each sample, ``x_desired`` the figure-eight there
    (both ``(n, 3)`` [m]); ``step_us`` the time of each IK step [µs].
    """

    dt: float
    q: Array
    qd: Array
    qdd: Array
    x: Array
    x_desired: Array
    step_us: Array

    @property
    def kinematic_rms(self) -> float:
        """RMS of ``|x - x_desired|`` [m]: how well the plan itself follows the path (reach, posture cost)."""
        return float(np.sqrt(np.mean(np.sum((self.x - self.x_desired) ** 2, axis=1))))

    def trajectory(self) -> SampledTrajectory:
        return SampledTrajectory(0.0, self.dt, self.q, self.qd, self.qdd)


def ik_reference(
    robot: Robot,
    frame: str,
    target: Trajectory,
    duration: float,
    dt: float,
    q0: npt.ArrayLike | None = None,
    posture_cost: float = 1e-3,
    posture_gain: float = 0.01,
    solver: str = "daqp",
    progress: Callable[[int, int], object] | None = None,
) -> IKReference:
    """Run mink's differential IK along ``target`` (positions [m] of ``frame``) for ``duration`` s at ``dt``.

    Starts at ``q0`` (default ``robot.q_rest``). ``progress(k, n)`` is called now and then.
    See the module docstring for the tasks.
    """
    mink = _mink()
    if not (math.isfinite(duration) and duration > 0):
        raise ConfigurationError(f"duration must be a finite number of seconds > 0, got {duration!r}")
    if not (math.isfinite(posture_cost) and posture_cost >= 0):
        raise ConfigurationError(f"posture_cost must be finite and >= 0, got {posture_cost!r}")
    if not (math.isfinite(posture_gain) and 0 <= posture_gain <= 1):
        raise ConfigurationError(f"posture_gain must be in [0, 1] (the fraction of the error removed per step), "
                                 f"got {posture_gain!r}")
    if target.dim != 3:
        raise ShapeError(f"the IK target must be a 3D position trajectory, got dim {target.dim}")
    n = max(1, round(duration / dt))
    samples = n + 2  # one more on each side for the differences at the last tick
    mm = build_mink_model(robot, frame, dt)
    q_start = robot.check_q(robot.q_rest if q0 is None else q0, "q0")
    configuration = mink.Configuration(mm.mj_model, mm.to_qpos(q_start))
    frame_task = mink.FrameTask(frame_name=mm.site, frame_type="site", position_cost=1.0, orientation_cost=0.0)
    posture = mink.PostureTask(mm.mj_model, cost=posture_cost, gain=posture_gain)
    posture.set_target(mm.to_qpos(robot.q_rest))
    tasks = [frame_task, posture]
    Q = np.empty((samples, robot.nq))
    X = np.empty((samples, 3))
    step_us = np.empty(samples - 1)
    se3 = mink.SE3
    perf = time.perf_counter
    every = max(1, samples // 10)
    for k in range(samples):
        Q[k] = mm.to_q(configuration.q)
        pose = configuration.get_transform_frame_to_world(mm.site, "site")
        X[k] = pose.translation()
        if k == samples - 1:
            break
        start = perf()
        goal = np.asarray(target.sample((k + 1) * dt).position, dtype=float)
        frame_task.set_target(se3.from_rotation_and_translation(pose.rotation(), goal))
        v = mink.solve_ik(configuration, tasks, dt, solver=solver, limits=[])
        configuration.integrate_inplace(v, dt)
        step_us[k] = (perf() - start) * 1e6
        if progress is not None and (k + 1) % every == 0:
            progress(k + 1, samples - 1)
    qd, qdd = differentiate(Q, dt)
    desired = np.array([target.sample(k * dt).position for k in range(n)])
    return IKReference(dt, Q[:n], qd[:n], qdd[:n], X[:n], desired, step_us[:n])


def inverse_dynamics_controller(
    robot: Robot, reference: Trajectory, kp: float, kd: float, solver: str = "proxsuite", rate: float = 1000.0,
) -> Controller:
    """Eq. (18): a :class:`~wbc.Controller` with one :class:`~wbc.tasks.JointTrajectory` on every joint,
    tracking ``reference`` (joint positions, velocities, accelerations) with gains ``kp`` [1/s^2], ``kd`` [1/s]."""
    ctrl = Controller(robot, metric="M^-1", solver=solver, rate=rate)
    ctrl.add_task(JointTrajectory(reference, kp=kp, kd=kd), name="joints")
    return ctrl
