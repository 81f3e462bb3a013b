"""Example 2 of the paper on Talos in MuJoCo: swaying on both feet, and lifting one foot.

:func:`run_sway` runs a stack such as ``tasks/talos_balance.yaml`` (balance > gait > rest posture)
and reports how well each level is met. :func:`run_foot_lift` is a contact switch: the CoM moves
over the right foot (minimum jerk), the left contact is ramped out
(:meth:`~wbc.Controller.remove_contact` with a duration), and once it is gone a pose task lifts
the left sole; it reports the largest tick-to-tick torque change in each phase, the number to
compare with removing the contact at once. While a contact is ramped out its normal force is
bounded by ``alpha min(f_max, m g)`` (:meth:`wbc.contacts.Contact.force_bounds`), so the load
leaves the foot over the whole ramp.

Both start from :func:`standing_start` (``q_rest`` with the soles on the floor) at 1 kHz.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
import numpy.typing as npt
import pinocchio as pin

from wbc.contacts import Contact6D
from wbc.controller import Controller, TickStatus
from wbc.robot import Robot
from wbc.sim import make_plant
from wbc.tasks import CoM, FrameOrientation, FramePose, RestPosture
from wbc.trajectories import MinimumJerk

Array = npt.NDArray[np.float64]

FEET = ("left_sole_link", "right_sole_link")
#: a run counts as fallen when the pelvis drops this far below its start [m]
FALL_DROP = 0.1


def standing_start(robot: Robot) -> Array:
    """``q_rest`` with the base lowered (or raised) so that the lower sole's origin is at ``z = 0``
    (computed on its own pinocchio data: the robot's is left as it is)."""
    q = robot.q_rest.copy()
    data = robot.model.createData()
    pin.framesForwardKinematics(robot.model, data, q)
    q[2] -= min(float(data.oMf[robot.frame_id(f)].translation[2]) for f in FEET)
    return q


@dataclass
class BalanceRun:
    """A closed-loop run: ``t (n,)``, ``u (n, nu)``, per-entry task error norms, statuses, solve times [µs]."""

    t: Array
    u: Array
    errors: dict[str, Array]
    status: list[str]
    solve_us: Array
    pelvis_drop: float
    """largest drop of the pelvis below its start [m]"""
    q_final: Array
    foot_motion: dict[str, float] = field(default_factory=dict)
    """largest displacement of each sole while it is a contact [m]"""

    @property
    def fell(self) -> bool:
        """The pelvis dropped by :data:`FALL_DROP`, or the simulation diverged."""
        finite = np.all(np.isfinite(self.u)) and np.all(np.isfinite(self.q_final))
        return self.pelvis_drop > FALL_DROP or len(self.t) == 0 or not finite

    def rms(self, name: str) -> float:
        err = self.errors[name]
        err = err[np.isfinite(err)]
        return float(np.sqrt(np.mean(err**2))) if err.size else math.nan

    def count(self, status: TickStatus) -> int:
        return sum(s == status.value for s in self.status)

    def torque_steps(self) -> Array:
        """``max_j |u_j(k+1) - u_j(k)|`` for every tick ``k`` [N m]."""
        return np.asarray(np.max(np.abs(np.diff(self.u, axis=0)), axis=1))


def _run(ctrl: Controller, duration: float, events: dict[int, list[Callable[[], None]]] | None = None) -> BalanceRun:
    """Run ``ctrl`` on MuJoCo from :func:`standing_start`; ``events[k]`` are callables run before tick ``k``."""
    robot = ctrl.robot
    dt = 1.0 / ctrl.rate
    q0 = standing_start(robot)
    plant = make_plant("mujoco", robot, dt=dt)
    q, qd = q0.copy(), np.zeros(robot.nv)
    plant.reset(q, qd)
    start = robot.terms(q, qd)
    soles = {f: start.frame_placement(robot.frame_id(f)).translation.copy() for f in FEET}
    n = round(duration / dt)
    names = [e.name for e in ctrl.entries]
    u = np.full((n, robot.nu), math.nan)
    errors = {name: np.full(n, math.nan) for name in names}
    status: list[str] = []
    solve_us = np.full(n, math.nan)
    drop, motion = 0.0, dict.fromkeys(FEET, 0.0)
    for k in range(n):
        for event in (events or {}).get(k, []):
            event()
        t = k * dt
        begin = time.perf_counter()
        problem = ctrl.build(q, qd, t)
        result = ctrl.solve_problem(problem)
        solve_us[k] = (time.perf_counter() - begin) * 1e6
        terms = problem.terms  # the tick's pinocchio pass, still current: read the errors from it
        for entry in ctrl.entries:
            if entry.enabled:
                errors.setdefault(entry.name, np.full(n, math.nan))[k] = np.linalg.norm(entry.task.error(terms, t))
        for _, contact, _ in ctrl.active_contacts(t):
            if contact.frame in soles:
                moved = terms.frame_placement(contact.frame_index).translation - soles[contact.frame]
                motion[contact.frame] = max(motion[contact.frame], float(np.linalg.norm(moved)))
        u[k] = result.u
        status.append(result.status.value)
        q, qd = plant.step(result.u)
        drop = max(drop, float(q0[2] - q[2]))
        if drop > FALL_DROP or not np.all(np.isfinite(q)):
            u, solve_us = u[: k + 1], solve_us[: k + 1]
            errors = {name: err[: k + 1] for name, err in errors.items()}
            break
    return BalanceRun(np.arange(len(u), dtype=float) * dt, u, errors, status, solve_us, drop, q, motion)


def run_sway(ctrl: Controller, duration: float = 10.0) -> BalanceRun:
    """Run a sway stack (e.g. ``wbc.load_stack("talos_balance")``) for ``duration`` s on MuJoCo."""
    return _run(ctrl, duration)


@dataclass
class FootLift:
    """The contact switch of :func:`run_foot_lift` and its torque steps [N m] per phase."""

    run: BalanceRun
    shift_end: float
    ramp: tuple[float, float]
    lift_height: float
    """the left sole's height at the end of the run [m]"""

    def steps_between(self, start: float, end: float) -> Array:
        t = self.run.t[1:]
        return self.run.torque_steps()[(t >= start) & (t < end)]


def balance_controller(robot: Robot, metric: str = "torque", cascade: str = "gauss") -> Controller:
    """Level 0 holds the CoM and the pelvis upright; the joint space pulls to the rest posture with C + G
    (the contacts carrying the static share); both soles in 6D contact; torque limits."""
    ctrl = Controller(robot, metric=metric, cascade=cascade, torque_limits=True)
    for foot in FEET:
        ctrl.add_contact(Contact6D(foot, lx=0.08, ly=0.04, mu=0.7, f_min=5.0), name=foot)
    q0 = standing_start(robot)
    start = robot.terms(q0, np.zeros(robot.nv))
    com = CoM(kp=50.0, kd=14.0)
    com.set_target(start.com().copy())
    ctrl.add_task(com, level=0, name="com")
    upright = FrameOrientation("base_link", kp=50.0, kd=14.0)
    upright.set_target(start.frame_placement(robot.frame_id("base_link")).rotation.copy())
    ctrl.add_task(upright, level=0, name="upright")
    ctrl.set_joint_space(RestPosture(q0, kp=100.0, kd=20.0), compensate=True)
    return ctrl


def run_foot_lift(robot: Robot, ramp: float = 0.3, shift: float = 1.5, lift: float = 0.05,
                  duration: float = 3.5, metric: str = "torque") -> FootLift:
    """Shift the CoM over the right foot in ``shift`` s, ramp the left contact out over ``ramp`` s
    (``ramp = 0``: removed at once), then lift the left sole by ``lift`` m in 0.5 s (minimum jerk)."""
    ctrl = balance_controller(robot, metric)
    dt = 1.0 / ctrl.rate
    q0 = standing_start(robot)
    start = robot.terms(q0, np.zeros(robot.nv))
    com = start.com().copy()
    right = start.frame_placement(robot.frame_id("right_sole_link")).translation
    over_right = np.array([com[0], right[1], com[2]])
    com_task = ctrl.task("com")
    assert isinstance(com_task, CoM)
    com_task.set_target(MinimumJerk(com, over_right, shift))
    t_off = shift + 0.1
    left = start.frame_placement(robot.frame_id("left_sole_link"))  # a copy: it stays the start placement

    def ramp_out() -> None:
        if ramp > 0:
            ctrl.remove_contact("left_sole_link", t=t_off, duration=ramp)
        else:
            ctrl.remove_contact("left_sole_link")

    def lift_foot() -> None:
        foot = FramePose("left_sole_link", kp=100.0, kd=20.0)
        goal = left.translation + np.array([0.0, 0.0, lift])
        foot.set_target((MinimumJerk(left.translation.copy(), goal, 0.5, t0=t_off + ramp), left.rotation.copy()))
        ctrl.add_task(foot, level=0, name="left_foot")

    k_off, k_lift = round(t_off / dt), round((t_off + ramp) / dt)
    events: dict[int, list[Callable[[], None]]] = {k_off: [ramp_out]}
    events.setdefault(k_lift, []).append(lift_foot)
    run = _run(ctrl, duration, events)
    height = math.nan
    if np.all(np.isfinite(run.q_final)):
        sole = robot.terms(run.q_final, np.zeros(robot.nv)).frame_placement(robot.frame_id("left_sole_link"))
        height = float(sole.translation[2] - left.translation[2])
    return FootLift(run, shift, (t_off, t_off + ramp), height)
