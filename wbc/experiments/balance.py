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
from dataclasses import dataclass, field

import numpy as np
import numpy.typing as npt

from wbc.contacts import Contact6D
from wbc.controller import Controller, TickStatus
from wbc.errors import ConfigurationError
from wbc.robot import Robot
from wbc.sim import Event, RobotFell, Tick, make_plant, run_closed_loop
from wbc.sim.failure import FALL_DROP
from wbc.tasks import CoM, FrameOrientation, FramePose, RestPosture
from wbc.trajectories import MinimumJerk

Array = npt.NDArray[np.float64]


def feet(robot: Robot) -> tuple[str, str]:
    """The robot's two sole frames (its robot file's ``feet``: left, then right)."""
    if len(robot.info.feet) != 2:
        raise ConfigurationError(f"{robot.name}: these experiments stand on two feet; its robot file names "
                                 f"{list(robot.info.feet) or 'none'} (add 'feet: [left_sole, right_sole]')")
    return robot.info.feet[0], robot.info.feet[1]


def standing_start(robot: Robot) -> Array:
    """``q_rest`` with the soles on the floor (:meth:`wbc.Robot.standing_start`; the robot needs two feet)."""
    feet(robot)
    return robot.standing_start()


@dataclass
class BalanceRun:
    """A closed-loop run: ``t (n,)``, ``u (n, nu)``, per-entry task error norms, statuses, tick times [µs]."""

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
        """The pelvis dropped by :data:`~wbc.sim.failure.FALL_DROP`, or the simulation diverged."""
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


class _SoleWatch:
    """The largest displacement of each sole from its start while it is a contact, the pelvis drop, and the
    last state."""

    def __init__(self, robot: Robot, q0: Array) -> None:
        start = robot.terms(q0, np.zeros(robot.nv))
        self.soles = {f: start.frame_placement(robot.frame_id(f)).translation.copy() for f in feet(robot)}
        self.motion = dict.fromkeys(self.soles, 0.0)
        self.base0 = float(q0[2])
        self.drop = 0.0
        self.q = q0

    def __call__(self, tick: Tick) -> None:
        terms = tick.problem.terms
        for _, contact, _ in tick.controller.active_contacts(tick.t):
            if contact.frame in self.soles:
                moved = terms.frame_placement(contact.frame_index).translation - self.soles[contact.frame]
                self.motion[contact.frame] = max(self.motion[contact.frame], float(np.linalg.norm(moved)))
        self.drop = max(self.drop, self.base0 - float(tick.q_next[2]))
        self.q = tick.q_next


def _run(ctrl: Controller, duration: float, events: tuple[Event, ...] = ()) -> BalanceRun:
    """Run ``ctrl`` on MuJoCo from :func:`standing_start` (``events`` on the way); a fall ends it early."""
    robot = ctrl.robot
    q0 = standing_start(robot)
    plant = make_plant("mujoco", robot, dt=1.0 / ctrl.rate)
    watch = _SoleWatch(robot, q0)
    try:
        record = run_closed_loop(ctrl, plant, duration, q0, events=events, observers=[watch])
    except RobotFell as exc:  # the tick that fell is not observed: its drop is past the limit
        record, watch.drop = exc.record, max(watch.drop, FALL_DROP + 1e-9)
    return BalanceRun(np.asarray(record.t), np.asarray(record.u), dict(record.errors), [str(s) for s in record.status],
                      record.tick_us, watch.drop, watch.q, watch.motion)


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
    for foot in feet(robot):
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
    left_sole, right_sole = feet(robot)
    q0 = standing_start(robot)
    start = robot.terms(q0, np.zeros(robot.nv))
    com = start.com().copy()
    right = start.frame_placement(robot.frame_id(right_sole)).translation
    over_right = np.array([com[0], right[1], com[2]])
    com_task = ctrl.task("com")
    if not isinstance(com_task, CoM):
        raise ConfigurationError("the balance controller's 'com' entry must be a CoM task")
    com_task.set_target(MinimumJerk(com, over_right, shift))
    t_off = shift + 0.1
    left = start.frame_placement(robot.frame_id(left_sole))  # a copy: it stays the start placement

    def ramp_out(controller: Controller, _: object) -> None:
        if ramp > 0:
            controller.remove_contact(left_sole, t=t_off, duration=ramp)
        else:
            controller.remove_contact(left_sole)

    def lift_foot(controller: Controller, _: object) -> None:
        foot = FramePose(left_sole, kp=100.0, kd=20.0)
        goal = left.translation + np.array([0.0, 0.0, lift])
        foot.set_target((MinimumJerk(left.translation.copy(), goal, 0.5, t0=t_off + ramp), left.rotation.copy()))
        controller.add_task(foot, level=0, name="left_foot")

    run = _run(ctrl, duration, (Event(t_off, ramp_out, "ramp the left contact out"),
                                Event(t_off + ramp, lift_foot, "lift the left sole")))
    height = math.nan
    if np.all(np.isfinite(run.q_final)):
        sole = robot.terms(run.q_final, np.zeros(robot.nv)).frame_placement(robot.frame_id(left_sole))
        height = float(sole.translation[2] - left.translation[2])
    return FootLift(run, shift, (t_off, t_off + ramp), height)
