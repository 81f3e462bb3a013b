"""What the service does to its controller: a tick, the hold command, and each operation.

A :class:`Session` owns the :class:`~wbc.Controller` behind ``wbc serve`` and the YAML text it was
built from. It has no sockets and no clocks: the server calls it in the order messages arrive and
decides *when* (tick boundaries, the watchdog, the time budget); :func:`wbc.service.log.replay`
calls it in the order a log recorded, and so gets the same torques.

Every operation either applies completely or raises :class:`~wbc.errors.ProtocolError` (its
``code`` says why, its ``kind`` names the library error behind it) and changes nothing.
"""

from __future__ import annotations

import math
import time
import warnings
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np
import numpy.typing as npt

from wbc.config import StackError, build_context, dump_stack, load_stack_text, read_contact, resolve_stack
from wbc.controller import Controller, TickProblem, TickResult, TickStatus
from wbc.errors import ConfigurationError, InvalidState, ProtocolError, WbcError
from wbc.service.protocol import MUTATIONS, plain
from wbc.spec import Source
from wbc.wrenches import WrenchReadings

Array = npt.NDArray[np.float64]

#: the ``cmd`` status of each controller status (a deadline is answered as a fallback is: the hold command)
STATUS = {TickStatus.SOLVED: "solved", TickStatus.LEAST_SQUARES: "least_squares", TickStatus.FALLBACK: "fallback",
          TickStatus.DEADLINE: "deadline"}


class TickOutcome(NamedTuple):
    """One served tick: the command ``u`` (nu,) [N m, N], its ``status`` (:data:`STATUS` values), a
    message (empty, or why the hold command was sent) and the controller's time ``solve_us`` [µs]."""

    u: Array
    status: str
    message: str
    solve_us: float


def read_stack_source(stack: str | Path) -> tuple[str, str, Path]:
    """``(yaml text, source name, base folder)`` of a stack file or shipped stack name (as
    :func:`wbc.load_stack` resolves it); :class:`~wbc.config.StackError` if there is none."""
    path = resolve_stack(stack)
    return path.read_text(), str(path), path.parent.resolve()


class Session:
    """The served controller, built from YAML ``text`` (``source`` names it, ``base`` resolves its
    relative robot paths), with the per-tick budget ``deadline`` [s] (None: the stack's own ``deadline_us``,
    if any); ``timed=False`` runs it with no budget at all (a replay, whose clock is not the session's).

    ``epoch`` counts the operations applied to the stack (:data:`~wbc.service.protocol.MUTATIONS`):
    a command computed at epoch ``e`` saw exactly the first ``e`` of them.
    """

    def __init__(self, text: str, source: str = "<stack>", base: Path | None = None,
                 deadline: float | None = None, timed: bool = True) -> None:
        self.source, self.base, self.deadline, self.timed = source, base, deadline, timed
        self.ctrl = self._build(text, source)
        self.text = text
        self.epoch = 0
        self.sensed_frames: tuple[str, ...] = self.ctrl.sensed_frames
        """The frames whose measured wrench the enabled tasks read (:attr:`Controller.sensed_frames`), as of the
        last operation (only operations change it)."""
        self._last: tuple[Controller, TickProblem, TickResult, float] | None = None

    @classmethod
    def from_stack(cls, stack: str | Path, deadline: float | None = None) -> Session:
        """A session on a stack file or a shipped stack name."""
        text, source, base = read_stack_source(stack)
        return cls(text, source, base, deadline)

    def _build(self, text: str, source: str) -> Controller:
        ctrl = load_stack_text(text, source, self.base)
        if not self.timed:
            ctrl.deadline = None
        elif self.deadline is not None:
            ctrl.deadline = self.deadline
        return ctrl

    def set_deadline(self, deadline: float | None) -> None:
        """The per-tick budget [s] of this controller and of those ``load_stack`` builds, over their stack
        files' ``deadline_us`` (None: each stack's own)."""
        self.deadline = deadline
        if deadline is not None and self.timed:
            self.ctrl.deadline = deadline

    # -- ticks ------------------------------------------------------------------------------------
    def tick(self, q: Array, qd: Array, t: float, f_ext: WrenchReadings | None = None,
             start: float | None = None) -> TickOutcome:
        """``Controller.solve(q, qd, t, f_ext)`` (as its two steps, build and solve) on a checked state: ``f_ext``
        the measured wrenches ``{frame: (f_x, f_y, f_z [N], tau_x, tau_y, tau_z [N m])}``, world axes, about the
        frame's origin (:mod:`wbc.wrenches`; a frame left out has zero wrench). A state whose dynamics overflow
        raises :class:`ProtocolError` (``bad_state``) before anything changes; a solve that raises (a bug) is
        answered with the hold command and status ``fallback``, never with an exception. ``start``
        (``time.perf_counter()``, default now) is where the controller's budget starts."""
        ctrl = self.ctrl
        begin = time.perf_counter()
        self._last = None
        try:
            problem = ctrl.build(q, qd, t, f_ext)
            result = ctrl.solve_problem(problem, begin if start is None else start)
        except InvalidState as exc:  # raised by the state's dynamics, before the tick changes anything
            raise ProtocolError("bad_state", str(exc), type(exc).__name__) from None
        except Exception as exc:  # the tick must answer; the message says what broke
            solve_us = (time.perf_counter() - begin) * 1e6
            return TickOutcome(self.hold(q, qd), "fallback", f"the solve raised {type(exc).__name__}: {exc}", solve_us)
        solve_us = (time.perf_counter() - begin) * 1e6
        self._last = (ctrl, problem, result, t)
        status = STATUS[result.status]
        return TickOutcome(result.u, status, result.message if status in ("fallback", "deadline") else "", solve_us)

    def hold(self, q: Array, qd: Array) -> Array:
        """The hold command ``G(q) - d M qd`` [N m] (gravity compensation and inertia-scaled joint
        damping, within the torque limits: :meth:`Controller.fallback_command`) for a checked state."""
        return self.ctrl.fallback_command(self.ctrl.robot.terms(q, qd))

    def task_errors(self) -> dict[str, float]:
        """The error norm of every enabled task at the last tick (:meth:`Controller.task_errors`) [task units:
        m, rad, N], NaN where it is not known; empty before a tick. Valid right after the tick only: the tick's
        terms are the robot's data, which the next computation on it (a hold command, a target) overwrites."""
        if self._last is None or self._last[0] is not self.ctrl:
            return {}
        ctrl, problem, result, t = self._last
        return ctrl.task_errors(problem, result, t)

    # -- operations -------------------------------------------------------------------------------
    def apply(self, op: str, args: dict[str, Any]) -> dict[str, Any]:
        """Apply the operation ``op`` (one of :data:`~wbc.service.protocol.MUTATIONS`) with its checked
        fields; the result map of the ack. Raises :class:`ProtocolError` and changes nothing if it
        cannot be applied."""
        if op not in MUTATIONS:
            raise ProtocolError("unknown_op", f"{op!r} is not an operation on the stack; those are: "
                                f"{', '.join(MUTATIONS)}")
        ctrl = self.ctrl
        result: dict[str, Any] = {}
        try:
            with warnings.catch_warnings(record=True) as caught:
                warnings.simplefilter("always")
                if op == "load_stack":
                    result = self._load_stack(args["yaml"])
                elif op in ("add_contact", "remove_contact"):
                    self._contact(op, args)
                else:
                    name = self._task_name(args["task"])
                    if op == "set_target":
                        node = Source(f"set_target {name!r}", Path.cwd()).root({"target": args["target"]}, ["target"])
                        ctrl.task(name).set_target_from_spec(node, build_context(ctrl.robot))
                    elif op == "set_gain":
                        ctrl.set_gains(name, kp=args.get("kp"), kd=args.get("kd"))
                    elif op == "set_weight":
                        ctrl.set_weight(name, args["weight"])
                    elif op == "enable":
                        ctrl.enable(name)
                    else:
                        ctrl.disable(name)
        except ProtocolError:
            raise
        except StackError as exc:
            code = "bad_stack" if op == "load_stack" else "bad_value"
            raise ProtocolError(code, str(exc), type(exc).__name__) from None
        except WbcError as exc:
            raise ProtocolError("bad_value", f"{op}: {exc}", type(exc).__name__) from None
        if caught:
            result["warnings"] = [str(w.message) for w in caught]
        self.epoch += 1
        self.sensed_frames = self.ctrl.sensed_frames
        return result

    def _task_name(self, name: str) -> str:
        names = [e.name for e in self.ctrl.entries]
        if name not in names:
            raise ProtocolError("unknown_task", f"no task named {name!r}; the stack has: {', '.join(names)}",
                                "TaskError")
        return name

    def _contact(self, op: str, args: dict[str, Any]) -> None:
        ctrl = self.ctrl
        t, duration = args.get("t"), float(args.get("duration", 0.0))
        if not (math.isfinite(duration) and duration >= 0):
            raise ProtocolError("bad_field", f"{op}: 'duration' must be a number of seconds >= 0, got {duration}")
        if duration > 0 and t is None:
            raise ProtocolError("bad_field", f"{op}: a ramp (duration > 0) needs its start 't' [s]")
        if op == "add_contact":
            source = Source("add_contact", Path.cwd())
            contact, name = read_contact(source, ("contact",), args["contact"], build_context(ctrl.robot))
            ctrl.add_contact(contact, name=name, t=t, duration=duration)
            return
        name = args["contact"]
        if name not in ctrl.contacts:
            raise ProtocolError("unknown_contact", f"no contact named {name!r}; contacts: "
                                f"{', '.join(ctrl.contacts) or 'none'}", "ConfigurationError")
        ctrl.remove_contact(name, t=t, duration=duration)

    def _load_stack(self, text: str) -> dict[str, Any]:
        start = time.perf_counter()
        new = self._build(text, "load_stack")
        old = self.ctrl.robot
        robot = new.robot
        if (robot.name, robot.joint_names, robot.nq, robot.nv) != (old.name, old.joint_names, old.nq, old.nv):
            raise ProtocolError("bad_stack", f"load_stack: the stack is for robot {robot.name!r} ({robot.nv} DOF); "
                                f"this server serves {old.name!r} ({old.nv} DOF, the joint order its welcome gave): "
                                "start a server for the other robot", "ConfigurationError")
        self.ctrl, self.text = new, text
        return {"build_ms": (time.perf_counter() - start) * 1e3}

    # -- queries ----------------------------------------------------------------------------------
    def tasks(self, t: float | None = None) -> dict[str, Any]:
        """The stack's tasks (name, type, level, weight, enabled, the unit of its error, and those of rows,
        gains, frame, joints, contact and axes it has), contacts (``t`` [s]: with their ramp factor
        ``alpha`` at that time) and ``sensed_frames``, the frames whose measured wrench the enabled tasks read
        (a step's ``wrenches``)."""
        tasks = []
        for entry in self.ctrl.entries:
            task = entry.task
            info: dict[str, Any] = {"name": entry.name, "type": task.type_name, "level": entry.level,
                                    "weight": entry.weight, "enabled": entry.enabled, "unit": task.unit}
            for key in ("dim", "kp", "kd", "frame", "joints", "contact", "axes"):
                value = getattr(task, key, None)
                if value is not None:
                    info["rows" if key == "dim" else key] = plain(value)
            tasks.append(info)
        active = {} if t is None else {name: alpha for name, _, alpha in self.ctrl.active_contacts(t)}
        contacts = [{"name": name, "frame": c.frame, "type": type(c).__name__, "alpha": active.get(name)}
                    for name, c in self.ctrl.contacts.items()]
        return {"tasks": tasks, "contacts": contacts, "sensed_frames": list(self.sensed_frames)}

    def stack(self) -> dict[str, Any]:
        """The stack in the stack-file form (:func:`wbc.dump_stack`), or only the text it was loaded
        from where it has no such form."""
        try:
            return {"stack": plain(dump_stack(self.ctrl)), "yaml": self.text}
        except ConfigurationError as exc:
            return {"stack": None, "yaml": self.text, "note": str(exc)}

    def describe(self) -> dict[str, Any]:
        """The robot and the stack, as ``welcome`` gives them (shapes and units in ``docs/protocol.md``)."""
        ctrl = self.ctrl
        robot = ctrl.robot
        levels: dict[int, list[str]] = {}
        for entry in ctrl.entries:
            levels.setdefault(entry.level, []).append(entry.name)
        return {
            "robot": {"name": robot.name, "nq": robot.nq, "nv": robot.nv, "nu": robot.nu,
                      "floating_base": robot.floating_base, "joints": list(robot.joint_names),
                      "actuator_space": robot.actuator_space.value,
                      "actuators": list(robot.joint_names if robot.muscles is None else robot.muscles.names),
                      "frames": list(robot.frame_names), "q_rest": robot.q_rest.tolist()},
            "limits": {"effort": robot.effort_limit.tolist(), "velocity": robot.velocity_limit.tolist(),
                       "position_lower": robot.lower_position_limit.tolist(),
                       "position_upper": robot.upper_position_limit.tolist()},
            "rate": ctrl.rate, "dt": 1.0 / ctrl.rate,
            "stack": {"source": self.source, "metric": ctrl.metric.name, "solver": ctrl.solver,
                      "cascade": ctrl.cascade, "torque_limits": ctrl.torque_limits,
                      "joint_limits": ctrl.joint_limits, "fallback_damping": ctrl.fallback_damping,
                      "levels": [levels[k] for k in sorted(levels)], **self.tasks()},
        }
