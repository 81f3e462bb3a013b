"""YAML stacks: ``load_stack(path_or_dict) -> Controller`` and ``dump_stack(controller) -> dict``.

The format is thin: settings, a joint-space command, and ``stack``, a list of
levels (highest priority first), each a list of tasks::

    robot: panda                 # a shipped robot name, or a path (relative to this file)
    metric: M^-1                 # M^-2 | M^-1 | I | torque | a matrix (list of rows)
    solver: proxsuite            # oracle | proxsuite | osqp | qpsolvers:<backend>
    cascade: gauss               # gauss | lexicographic
    rate: 1000                   # control rate [Hz]
    joint_space: {type: rest_posture, kp: 10, kd: 6, compensate: true}
    limits: {torque: true}
    contacts: []                 # floating base: [{type: contact_6d, frame: left_sole_link, lx: 0.1, ly: 0.05}]
    stack:
      - - {name: hand, type: frame_position, frame: panda_hand, kp: 400, kd: 40,
           target: {type: figure_eight, center: initial, width: 0.2, height: 0.1, plane: yz, period: 8.0}}
      - - {name: elbow, type: posture, joints: [panda_joint4], kp: 20, kd: 9, weight: 0.5}

Two words stand for values read off the robot, never for magic numbers:
``initial`` is the task's value at the robot's rest posture ``q_rest`` (the
state a run starts from: a hand position, a rotation, a CoM), and ``rest`` is
``q_rest`` itself on the task's joints. Every key is checked: an unknown key,
type or name is an error naming the file, the key path, the line and the
valid choices (:class:`StackError`).
"""

from __future__ import annotations

import math
import re
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt
import yaml

from wbc.contacts import Contact, Contact6D, PointContact
from wbc.controller import Controller
from wbc.errors import (
    BackendNotInstalled,
    ConfigurationError,
    FrameNotFound,
    JointNotFound,
    MetricError,
    ShapeError,
    TaskError,
    UnknownChoiceError,
    WbcError,
)
from wbc.metrics import METRIC_NAMES
from wbc.robot import Robot, Terms
from wbc.robots import load_robot, robots_dir
from wbc.tasks import (
    CoM,
    ContactForce,
    FrameOrientation,
    FramePose,
    FramePosition,
    JointTrajectory,
    Posture,
    RestPosture,
    Task,
)
from wbc.trajectories import (
    PLANES,
    Constant,
    ConstantRotation,
    FigureEight,
    MinimumJerk,
    Sinusoid,
    Trajectory,
)

Array = npt.NDArray[np.float64]
Path_ = tuple[str | int, ...]

TOP_KEYS = ("robot", "metric", "solver", "cascade", "rate", "joint_space", "limits", "contacts", "stack")
CONTACT_PARAMETERS: dict[str, tuple[str, ...]] = {
    "contact_6d": ("frame", "lx", "ly", "mu", "f_min", "f_max", "kd"),
    "point": ("frame", "mu", "f_min", "f_max", "kd"),
}
ENTRY_KEYS = ("name", "type", "weight", "enabled")
TASK_PARAMETERS: dict[str, tuple[str, ...]] = {
    "frame_position": ("frame", "kp", "kd", "target"),
    "frame_orientation": ("frame", "kp", "kd", "target"),
    "frame_pose": ("frame", "kp", "kd", "target"),
    "com": ("kp", "kd", "target", "axes"),
    "contact_force": ("contact", "target"),
    "posture": ("kp", "kd", "joints", "target"),
    "joint_trajectory": ("kp", "kd", "joints", "target"),
}
TRAJECTORY_PARAMETERS: dict[str, tuple[str, ...]] = {
    "constant": ("value",),
    "sinusoid": ("center", "amplitude", "frequency", "phase", "fade_in"),
    "minimum_jerk": ("start", "goal", "duration", "t0"),
    "figure_eight": ("center", "width", "height", "period", "plane"),
}
#: the ``axes`` a ``com`` task may track
AXES_CHOICES = ("xyz", "xy", "xz", "yz", "x", "y", "z")
JOINT_SPACE_PARAMETERS: dict[str, tuple[str, ...]] = {
    "rest_posture": ("kp", "kd", "compensate", "q_rest"),
    "gravity_compensation": (),
}


def tasks_dir() -> Path:
    """The folder of shipped stack YAML files (package data, or the repository's ``tasks/``)."""
    packaged = Path(__file__).parent / "_data" / "tasks"
    return packaged if packaged.is_dir() else Path(__file__).resolve().parents[1] / "tasks"


def shipped_stacks() -> list[str]:
    return sorted(p.stem for p in tasks_dir().glob("*.yaml"))


class StackError(ConfigurationError):
    """A stack definition is not valid; the message names the file, key path, line and fix."""

    def __init__(self, source: str, path: Path_, line: int | None, message: str) -> None:
        self.source, self.path, self.line = source, path, line
        at = f" (line {line})" if line is not None else ""
        where = f"{source}: {_path_text(path)}{at}" if path else f"{source}{at}"
        super().__init__(f"{where}: {message}")


def _path_text(path: Path_) -> str:
    out = ""
    for part in path:
        out += f"[{part}]" if isinstance(part, int) else (f".{part}" if out else str(part))
    return out


# -- reading YAML with line numbers -----------------------------------------------------------


class _Loader(yaml.SafeLoader):
    """PyYAML's safe loader, reading ``1e-4`` as a number as YAML 1.2 does (YAML 1.1 wants ``1.0e-4``)."""


_Loader.add_implicit_resolver(
    "tag:yaml.org,2002:float", re.compile(r"^[-+]?[0-9][0-9_]*(?:\.[0-9_]*)?[eE][-+]?[0-9]+$"), list("-+0123456789")
)


def _line_map(text: str) -> dict[Path_, int]:
    """Line (1-based) of every key and list item, by key path; rejects duplicate keys."""
    lines: dict[Path_, int] = {}

    def walk(node: yaml.Node, path: Path_) -> None:
        lines.setdefault(path, node.start_mark.line + 1)
        if isinstance(node, yaml.MappingNode):
            seen: set[str] = set()
            for key_node, value_node in node.value:
                key = str(key_node.value)
                if key in seen:
                    raise _DuplicateKey((*path, key), key_node.start_mark.line + 1)
                seen.add(key)
                lines[(*path, key)] = key_node.start_mark.line + 1
                walk(value_node, (*path, key))
        elif isinstance(node, yaml.SequenceNode):
            for i, item in enumerate(node.value):
                walk(item, (*path, i))

    root = yaml.compose(text, Loader=_Loader)
    if root is not None:
        walk(root, ())
    return lines


class _DuplicateKey(Exception):
    def __init__(self, path: Path_, line: int) -> None:
        self.path, self.line = path, line


class _Context:
    """Where a stack comes from: for error messages and relative paths."""

    def __init__(self, source: str, base: Path, lines: dict[Path_, int]) -> None:
        self.source, self.base, self.lines = source, base, lines

    def error(self, path: Path_, message: str) -> StackError:
        line = None
        for k in range(len(path), -1, -1):
            line = self.lines.get(path[:k])
            if line is not None:
                break
        return StackError(self.source, path, line, message)


class _Node:
    """A mapping being read: typed getters, and a check that no key is left unread."""

    def __init__(self, ctx: _Context, value: object, path: Path_, allowed: tuple[str, ...]) -> None:
        if not isinstance(value, Mapping):
            raise ctx.error(path, f"must be a mapping with keys {_keys(allowed)}, got {_kind(value)}")
        self.ctx, self.data, self.path, self.allowed = ctx, dict(value), path, allowed
        unknown = [k for k in self.data if k not in allowed]
        if unknown:
            raise ctx.error((*path, str(unknown[0])), f"unknown key {unknown[0]!r}; valid keys are {_keys(allowed)}")

    def has(self, key: str) -> bool:
        return key in self.data

    def raw(self, key: str, default: object = None, required: bool = False) -> Any:
        if key not in self.data:
            if required:
                raise self.ctx.error(self.path, f"missing key {key!r}")
            return default
        return self.data[key]

    def error(self, key: str | int, message: str) -> StackError:
        return self.ctx.error((*self.path, key), message)

    def string(self, key: str, default: str | None = None, required: bool = False) -> str:
        value = self.raw(key, default, required)
        if not isinstance(value, str):
            raise self.error(key, f"must be a string, got {_kind(value)}")
        return value

    def choice(self, key: str, valid: tuple[str, ...], default: str | None = None) -> str:
        value = self.string(key, default, required=default is None)
        if value not in valid:
            raise self.error(key, f"unknown {key} {value!r}; valid choices are {_keys(valid)}")
        return value

    def number(self, key: str, default: float | None = None, positive: bool = False,
               nonnegative: bool = False) -> float:
        value = self.raw(key, default, required=default is None)
        if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
            raise self.error(key, f"must be a finite number, got {_kind(value)}")
        if positive and value <= 0:
            raise self.error(key, f"must be > 0, got {value}")
        if nonnegative and value < 0:
            raise self.error(key, f"must be >= 0, got {value}")
        return float(value)

    def boolean(self, key: str, default: bool) -> bool:
        value = self.raw(key, default)
        if not isinstance(value, bool):
            raise self.error(key, f"must be true or false, got {_kind(value)}")
        return value

    def gain(self, key: str, size: int) -> float | list[float]:
        value = self.raw(key, required=True)
        values = value if isinstance(value, list) else [value]
        if isinstance(value, list) and len(value) != size:
            raise self.error(key, f"must be a number or a list of {size} numbers, got {len(value)} numbers")
        for v in values:
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) or v < 0:
                raise self.error(key, f"gains must be finite numbers >= 0, got {v!r}")
        return [float(v) for v in value] if isinstance(value, list) else float(value)

    def vector(self, key: str, size: int | None, value: object = None) -> Array:
        value = self.raw(key, required=True) if value is None else value
        if not isinstance(value, list) or not all(
            isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v) for v in value
        ):
            raise self.error(key, f"must be a list of finite numbers, got {_kind(value)}")
        if size is not None and len(value) != size:
            raise self.error(key, f"must have {size} values, got {len(value)}")
        return np.array(value, dtype=float)

    def strings(self, key: str) -> list[str] | None:
        value = self.raw(key)
        if value is None:
            return None
        if not isinstance(value, list) or not value or not all(isinstance(v, str) for v in value):
            raise self.error(key, f"must be a non-empty list of names, got {_kind(value)}")
        return value


def _keys(keys: tuple[str, ...] | list[str]) -> str:
    return ", ".join(repr(k) for k in keys)


def _kind(value: object) -> str:
    if isinstance(value, (list, dict)):
        return f"a {type(value).__name__} ({value!r:.60})"
    return f"{value!r}"


# -- loading -----------------------------------------------------------------------------------


def load_stack(source: str | Path | Mapping[str, Any]) -> Controller:
    """Build a :class:`Controller` from a stack: a shipped name (``tasks/*.yaml``), a YAML path, or a dict.

    Raises :class:`StackError` (a :class:`~wbc.errors.ConfigurationError`) naming the file, the
    key path, the line and the valid choices.
    """
    if isinstance(source, Mapping):
        return _build(_Context("<dict>", Path.cwd(), {}), source)
    path = resolve_stack(source)
    return load_stack_text(path.read_text(), str(path), path.parent)


def resolve_stack(source: str | Path) -> Path:
    """The file of a stack: ``source`` itself, or the shipped stack of that name (``tasks/*.yaml``);
    :class:`StackError` listing the shipped stacks if there is none."""
    path = Path(source)
    if not path.suffix and not path.exists():
        shipped = tasks_dir() / f"{path}.yaml"
        if not shipped.is_file():
            raise StackError(str(source), (), None, f"no such file, and not a shipped stack; shipped stacks are: "
                             f"{', '.join(shipped_stacks())}")
        path = shipped
    if not path.is_file():
        raise StackError(str(source), (), None, "no such file")
    return path


def load_stack_text(text: str, source: str = "<text>", base: str | Path | None = None) -> Controller:
    """Build a :class:`Controller` from the YAML text of a stack (as :func:`load_stack` does from a file).

    ``source`` names the text in error messages; relative robot paths are resolved against
    ``base`` (default: the current folder). Raises :class:`StackError` with the key path and line.
    """
    try:
        lines = _line_map(text)
        data = yaml.load(text, Loader=_Loader)  # a SafeLoader
    except _DuplicateKey as dup:
        raise StackError(source, dup.path, dup.line, f"duplicate key {dup.path[-1]!r}") from None
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        line = mark.line + 1 if mark is not None else None
        problem = getattr(exc, "problem", None) or str(exc)
        context, context_mark = getattr(exc, "context", None), getattr(exc, "context_mark", None)
        if context and context_mark is not None:
            problem += f" ({context} that starts on line {context_mark.line + 1})"
        raise StackError(source, (), line, f"not valid YAML: {problem}") from None
    return _build(_Context(source, Path.cwd() if base is None else Path(base), lines), data)


def _build(ctx: _Context, data: object) -> Controller:
    top = _Node(ctx, data, (), TOP_KEYS)
    robot = _robot(top)
    metric: Any = top.raw("metric", "M^-1")
    if isinstance(metric, str):
        if metric not in METRIC_NAMES:
            raise top.error("metric", f"unknown metric {metric!r}; valid metrics are {_keys(METRIC_NAMES)} "
                            "or a matrix (a list of rows)")
    elif isinstance(metric, list):
        rows = [top.vector("metric", robot.nu, row) for row in metric]
        if len(rows) != robot.nu:
            raise top.error("metric", f"a metric matrix must have {robot.nu} rows, got {len(rows)}")
        metric = np.array(rows)
    else:
        raise top.error("metric", f"must be a metric name or a matrix, got {_kind(metric)}")
    solver = top.string("solver", "proxsuite")
    cascade = top.choice("cascade", ("gauss", "lexicographic"), "gauss")
    rate = top.number("rate", 1000.0, positive=True)
    limits = _Node(ctx, top.raw("limits", {}), ("limits",), ("torque",))
    torque = limits.boolean("torque", False)
    try:
        ctrl = Controller(robot, metric=metric, solver=solver, cascade=cascade, torque_limits=torque, rate=rate)
    except MetricError as exc:
        raise top.error("metric", str(exc)) from None
    except (BackendNotInstalled, UnknownChoiceError) as exc:
        raise top.error("solver", str(exc)) from None
    except ConfigurationError as exc:
        raise top.error("limits" if torque else "robot", str(exc)) from None
    initial = robot.terms(robot.q_rest, np.zeros(robot.nv))
    if top.has("joint_space"):
        _joint_space(_Node(ctx, top.raw("joint_space"), ("joint_space",), ("type", *_all(JOINT_SPACE_PARAMETERS))),
                     ctrl, robot)
    contacts = top.raw("contacts", [])
    if not isinstance(contacts, list):
        raise top.error("contacts", f"must be a list of contacts, got {_kind(contacts)}")
    for i, spec in enumerate(contacts):
        _add_contact(ctx, ("contacts", i), spec, ctrl)
    stack = top.raw("stack", required=True)
    if not isinstance(stack, list) or not stack:
        raise top.error("stack", "must be a non-empty list of levels (each a list of tasks), highest priority first")
    for level, tasks in enumerate(stack):
        if not isinstance(tasks, list) or not tasks:
            raise ctx.error(("stack", level), f"a level must be a non-empty list of tasks, got {_kind(tasks)}")
        for i, spec in enumerate(tasks):
            _add_task(ctx, ("stack", level, i), spec, ctrl, robot, initial, level)
    return ctrl


def _all(table: dict[str, tuple[str, ...]]) -> tuple[str, ...]:
    return tuple(dict.fromkeys(k for keys in table.values() for k in keys))


def _robot(top: _Node) -> Robot:
    name = top.string("robot", required=True)
    candidate = top.ctx.base / name
    target: str | Path = candidate if (name.endswith((".yaml", ".yml", ".urdf")) and candidate.exists()) else name
    try:
        return load_robot(target)
    except WbcError as exc:
        raise top.error("robot", str(exc)) from None


def _joint_space(node: _Node, ctrl: Controller, robot: Robot) -> None:
    kind = node.choice("type", tuple(JOINT_SPACE_PARAMETERS))
    allowed = JOINT_SPACE_PARAMETERS[kind]
    extra = [k for k in node.data if k != "type" and k not in allowed]
    if extra:
        raise node.error(extra[0], f"unknown key {extra[0]!r} for joint_space type {kind!r}; valid keys are "
                         f"{_keys(['type', *allowed])}")
    if kind == "gravity_compensation":
        ctrl.set_joint_space(None, compensate=True)
        return
    q_rest = node.raw("q_rest", "rest")
    q = robot.q_rest if q_rest == "rest" else node.vector("q_rest", robot.nq)
    command = RestPosture(q, kp=node.number("kp", nonnegative=True), kd=node.number("kd", nonnegative=True))
    ctrl.set_joint_space(command, compensate=node.boolean("compensate", True))


def _add_contact(ctx: _Context, path: Path_, spec: object, ctrl: Controller) -> None:
    """A contact: ``{type: contact_6d | point, frame, [name], mu, f_min, f_max, kd, (lx, ly for 6D)}``."""
    contact, name, node = _contact(ctx, path, spec)
    try:
        ctrl.add_contact(contact, name=name)
    except WbcError as exc:
        raise node.error("frame" if isinstance(exc, FrameNotFound) else "type", str(exc)) from None


def contact_from_spec(spec: object, source: str = "<contact>") -> tuple[Contact, str | None]:
    """A contact and its name (``None``: the frame's) from a mapping in the form of a stack file's
    ``contacts`` entries; raises :class:`StackError` naming the key. The frame is checked when the
    contact is added to a controller."""
    contact, name, _ = _contact(_Context(source, Path.cwd(), {}), (), spec)
    return contact, name


def _contact(ctx: _Context, path: Path_, spec: object) -> tuple[Contact, str | None, _Node]:
    if not isinstance(spec, Mapping) or spec.get("type") not in CONTACT_PARAMETERS:
        raise ctx.error(path, f"a contact must be a mapping with a type in {_keys(list(CONTACT_PARAMETERS))}, "
                        f"got {_kind(spec)}")
    kind = str(spec["type"])
    node = _Node(ctx, spec, path, ("type", "name", *CONTACT_PARAMETERS[kind]))
    options = {k: node.number(k, positive=k in ("mu", "f_max", "lx", "ly"), nonnegative=k in ("f_min", "kd"))
               for k in CONTACT_PARAMETERS[kind] if k != "frame" and node.has(k)}
    try:
        frame = node.string("frame", required=True)
        if kind == "contact_6d":
            if "lx" not in options or "ly" not in options:
                raise node.error("lx" if "lx" not in options else "ly", "a 6D contact needs the sole's half "
                                 "sizes lx and ly [m]")
            contact: Contact = Contact6D(frame, **options)
        else:
            contact = PointContact(frame, **options)
        name = node.string("name") if node.has("name") else None
    except StackError:
        raise
    except WbcError as exc:
        raise node.error("type", str(exc)) from None
    return contact, name, node


def _add_task(ctx: _Context, path: Path_, spec: object, ctrl: Controller, robot: Robot, initial: Terms,
              level: int) -> None:
    if not isinstance(spec, Mapping):
        raise ctx.error(path, f"a task must be a mapping with a 'type', got {_kind(spec)}")
    kind = spec.get("type")
    if kind not in TASK_PARAMETERS:
        raise ctx.error((*path, "type"), f"unknown task type {kind!r}; valid types are {_keys(list(TASK_PARAMETERS))}")
    node = _Node(ctx, spec, path, ENTRY_KEYS + TASK_PARAMETERS[str(kind)])
    try:
        task = _make_task(node, str(kind), robot, initial)
        name = node.string("name") if node.has("name") else None
        ctrl.add_task(task, level=level, weight=node.number("weight", 1.0, positive=True), name=name)
        if not node.boolean("enabled", True):
            ctrl.disable(name or ctrl.entries[-1].name)
    except StackError:
        raise
    except WbcError as exc:
        key = _BLAME.get(type(exc))
        raise (node.error(key, str(exc)) if key else ctx.error(path, str(exc))) from None


#: the task key an error of the library is about, to point the message at its line
_BLAME: dict[type[Exception], str] = {
    FrameNotFound: "frame", JointNotFound: "joints", ShapeError: "target", TaskError: "target",
}


def _make_task(node: _Node, kind: str, robot: Robot, initial: Terms) -> Task:
    if kind == "contact_force":
        target = node.raw("target", "static")
        if target == "static":
            return ContactForce(node.string("contact", required=True))
        if not isinstance(target, list):
            raise node.error("target", f"a contact force target is 'static' (the contact's share of the weight) "
                             f"or a list of 3 or 6 numbers, got {_kind(target)}")
        return ContactForce(node.string("contact", required=True), node.vector("target", len(target)))
    if kind in ("frame_position", "frame_orientation", "frame_pose"):
        frame = node.string("frame", required=True)
        frame_index = robot.frame_id(frame)
        dim = {"frame_position": 3, "frame_orientation": 3, "frame_pose": 6}[kind]
        kp, kd = node.gain("kp", dim), node.gain("kd", dim)
        placement = initial.frame_placement(frame_index)
        if kind == "frame_position":
            position = FramePosition(frame, kp, kd)
            position.set_target(_trajectory(node, "target", 3, np.array(placement.translation)))
            return position
        if kind == "frame_orientation":
            orientation = FrameOrientation(frame, kp, kd)
            orientation.set_target(_rotation(node, "target", np.array(placement.rotation)))
            return orientation
        pose = FramePose(frame, kp, kd)
        target = _Node(node.ctx, node.raw("target", {"position": "initial", "rotation": "initial"}),
                       (*node.path, "target"), ("position", "rotation"))
        pose.set_target((_trajectory(target, "position", 3, np.array(placement.translation)),
                         _rotation(target, "rotation", np.array(placement.rotation)).rotation))
        return pose
    if kind == "com":
        axes = node.choice("axes", AXES_CHOICES, "xyz")
        com = CoM(node.gain("kp", len(axes)), node.gain("kd", len(axes)), axes)
        com.set_target(_trajectory(node, "target", 3, initial.com().copy()))
        return com
    joints = node.strings("joints")
    names = joints if joints is not None else list(robot.joint_names)
    try:
        rest = robot.q_rest[robot.configuration_indices(names)]
    except WbcError as exc:
        raise node.error("joints", str(exc)) from None
    kp, kd = node.gain("kp", rest.size), node.gain("kd", rest.size)
    if kind == "posture":
        target = node.raw("target", "rest")
        value = rest if target == "rest" else node.vector("target", rest.size)
        return Posture(value, kp, kd, joints)
    return JointTrajectory(_trajectory(node, "target", rest.size, rest, "rest", required=True), kp, kd, joints)


def _value(node: _Node, key: str, size: int, initial: Array, word: str = "initial") -> Array:
    raw = node.raw(key, required=True)
    if raw == word:
        return initial.copy()
    return node.vector(key, size)


def _trajectory(
    node: _Node, key: str, size: int, initial: Array, word: str = "initial", required: bool = False
) -> Trajectory:
    """A trajectory spec: ``word`` (the value ``initial``), a vector (a constant), or a mapping with a ``type``.

    ``word`` is ``"initial"`` for task-space targets, ``"rest"`` for joint targets."""
    raw = node.raw(key, None, required)
    if raw is None or raw in ("initial", "rest"):
        if raw is not None and raw != word:
            raise node.error(key, f"the word for this target is {word!r}, not {raw!r}")
        return Constant(initial)
    if isinstance(raw, list):
        return Constant(node.vector(key, size))
    spec = raw if isinstance(raw, Mapping) else None
    if spec is None or spec.get("type") not in TRAJECTORY_PARAMETERS:
        raise node.error(key, f"a target must be {word!r}, a list of {size} numbers, or a mapping with a type in "
                         f"{_keys(list(TRAJECTORY_PARAMETERS))}; got {_kind(raw)}")
    kind = str(spec["type"])
    sub = _Node(node.ctx, spec, (*node.path, key), ("type", *TRAJECTORY_PARAMETERS[kind]))
    makers: dict[str, Callable[[], Trajectory]] = {
        "constant": lambda: Constant(_value(sub, "value", size, initial, word)),
        "sinusoid": lambda: Sinusoid(
            _value(sub, "center", size, initial, word),
            _broadcast(sub, "amplitude", size),
            sub.number("frequency", positive=True),
            _broadcast(sub, "phase", size, 0.0),
            sub.number("fade_in", 0.0, nonnegative=True),
        ),
        "minimum_jerk": lambda: MinimumJerk(
            _value(sub, "start", size, initial, word), _value(sub, "goal", size, initial, word),
            sub.number("duration", positive=True), sub.number("t0", 0.0),
        ),
        "figure_eight": lambda: FigureEight(
            _value(sub, "center", 3, initial, word), sub.number("width", positive=True),
            sub.number("height", positive=True), sub.number("period", positive=True),
            sub.choice("plane", tuple(PLANES), "yz"),
        ),
    }
    if kind == "figure_eight" and size != 3:
        raise node.error(key, f"a figure_eight is a 3D path; this target has {size} values")
    return makers[kind]()


def target_from_spec(task: Task, spec: object, source: str = "<target>") -> Any:
    """The argument of ``task.set_target`` for ``spec``, a target in the form a stack file gives the
    ``target`` key of the task's type: a vector, a trajectory mapping, ``initial`` (the task's value at
    ``q_rest``) or ``rest``, a rotation (``{rpy: [...]}`` or 3 rows), ``{position, rotation}`` for a
    pose, ``static`` or a wrench for a contact force.

    ``task`` must be in a controller (bound). Everything is checked, sizes included, before this
    returns, so that ``task.set_target(target_from_spec(task, spec))`` either raises
    :class:`StackError` (naming ``source`` and the key) or sets the target.
    """
    robot = task.robot
    if robot is None:
        raise TaskError(f"{type(task).__name__} is not bound to a robot; add it to a Controller first")
    node = _Node(_Context(source, Path.cwd(), {}), {"target": spec}, (), ("target",))
    if isinstance(task, ContactForce):
        if spec == "static":
            return None
        if not isinstance(spec, list):
            raise node.error("target", f"a contact force target is 'static' or a list of {task.dim} numbers, got "
                             f"{_kind(spec)}")
        return node.vector("target", task.dim)
    initial = robot.terms(robot.q_rest, np.zeros(robot.nv))
    if isinstance(task, (FramePosition, FrameOrientation, FramePose)):
        placement = initial.frame_placement(task.frame_index)
        if isinstance(task, FramePosition):
            return _trajectory(node, "target", 3, np.array(placement.translation))
        if isinstance(task, FrameOrientation):
            return _rotation(node, "target", np.array(placement.rotation))
        pose = _Node(node.ctx, spec, ("target",), ("position", "rotation"))
        return (_trajectory(pose, "position", 3, np.array(placement.translation)),
                _rotation(pose, "rotation", np.array(placement.rotation)).rotation)
    if isinstance(task, CoM):
        return _trajectory(node, "target", 3, initial.com().copy())
    if isinstance(task, JointTrajectory):
        rest = robot.q_rest[robot.configuration_indices(task.joints or robot.joint_names)]
        if isinstance(task, Posture):
            return Constant(rest if spec == "rest" else node.vector("target", rest.size))
        return _trajectory(node, "target", rest.size, rest, "rest", required=True)
    raise TaskError(f"task {type(task).__name__} has no target of a stack-file form")


def _broadcast(node: _Node, key: str, size: int, default: float | None = None) -> Array:
    raw = node.raw(key, default, required=default is None)
    if isinstance(raw, list):
        return node.vector(key, size)
    return np.full(size, node.number(key, default))


def _rotation(node: _Node, key: str, initial: Array) -> ConstantRotation:
    raw = node.raw(key, "initial")
    if raw == "initial":
        return ConstantRotation(initial)
    if isinstance(raw, Mapping) and set(raw) == {"rpy"}:
        import pinocchio as pin

        rpy = _Node(node.ctx, raw, (*node.path, key), ("rpy",)).vector("rpy", 3)
        return ConstantRotation(pin.rpy.rpyToMatrix(*rpy))
    if isinstance(raw, list) and len(raw) == 3:
        rows = [node.vector(key, 3, row) for row in raw]
        try:
            return ConstantRotation(np.array(rows))
        except WbcError as exc:
            raise node.error(key, str(exc)) from None
    raise node.error(key, f"a rotation must be 'initial', {{rpy: [roll, pitch, yaw]}} [rad] or a 3x3 matrix "
                     f"(a list of 3 rows); got {_kind(raw)}")


# -- dumping -----------------------------------------------------------------------------------


def dump_stack(ctrl: Controller) -> dict[str, Any]:
    """The stack of ``ctrl`` as a dict in the YAML format; :func:`load_stack` of it builds the same controller."""
    robot = ctrl.robot
    source = robot.info.source
    shipped = source is not None and source.parent.resolve() == robots_dir().resolve()
    if source is None:
        raise ConfigurationError(f"robot {robot.name!r} was built in code; only robots loaded from a file can be "
                                 "written to a stack file")
    metric: Any = ctrl.metric.spec
    if callable(metric):
        raise ConfigurationError("a callable metric cannot be written to a stack file; use a name or a matrix")
    if not isinstance(metric, str):
        metric = np.asarray(metric).tolist()
    out: dict[str, Any] = {
        "robot": robot.name if shipped else str(source),
        "metric": metric,
        "solver": ctrl.solver,
        "cascade": ctrl.cascade,
        "rate": ctrl.rate,
    }
    command = ctrl.joint_space
    if isinstance(command, RestPosture):
        out["joint_space"] = {"type": "rest_posture", "kp": command.kp, "kd": command.kd,
                              "compensate": ctrl.compensate, "q_rest": command.q_rest.tolist()}
    elif command is None and ctrl.compensate:
        out["joint_space"] = {"type": "gravity_compensation"}
    elif command is not None:
        raise ConfigurationError(f"joint-space command {type(command).__name__} has no stack-file form")
    out["limits"] = {"torque": ctrl.torque_limits}
    if ctrl.contacts:
        out["contacts"] = [_contact_dict(name, c) for name, c in ctrl.contacts.items()]
    levels: dict[int, list[dict[str, Any]]] = {}
    for entry in ctrl.entries:
        spec = {"name": entry.name, **_task_dict(entry.task), "weight": entry.weight}
        if not entry.enabled:
            spec["enabled"] = False
        levels.setdefault(entry.level, []).append(spec)
    out["stack"] = [levels[k] for k in sorted(levels)]
    return out


def _contact_dict(name: str, contact: Contact) -> dict[str, Any]:
    spec: dict[str, Any] = {"name": name, "frame": contact.frame}
    if isinstance(contact, Contact6D):
        spec.update(type="contact_6d", lx=contact.lx, ly=contact.ly)
    else:
        spec["type"] = "point"
    spec.update(mu=contact.mu, f_min=contact.f_min, f_max=contact.f_max, kd=contact.kd)
    return spec


def _gain(values: Array) -> float | list[float]:
    return float(values[0]) if np.all(values == values[0]) else values.tolist()


def _task_dict(task: Task) -> dict[str, Any]:
    if isinstance(task, ContactForce):
        return {"type": task.type_name, "contact": task.contact,
                "target": "static" if task.target is None else task.target.tolist()}
    base: dict[str, Any] = {"type": task.type_name, "kp": _gain(task.kp), "kd": _gain(task.kd)}
    if isinstance(task, FramePose):
        position, rotation = task.target
        base["frame"] = task.frame
        base["target"] = {"position": _trajectory_dict(position), "rotation": _rotation_dict(rotation)}
    elif isinstance(task, FrameOrientation):
        base["frame"] = task.frame
        base["target"] = _rotation_dict(task.target)
    elif isinstance(task, (FramePosition, CoM)):
        if isinstance(task, FramePosition):
            base["frame"] = task.frame
        else:
            base["axes"] = task.axes
        base["target"] = _trajectory_dict(task.target)
    elif isinstance(task, JointTrajectory):
        if task.joints is not None:
            base["joints"] = list(task.joints)
        traj = task.trajectory
        if isinstance(task, Posture) and isinstance(traj, Constant):
            base["target"] = traj.value.tolist()
        else:
            base["target"] = _trajectory_dict(traj)
    else:
        raise ConfigurationError(f"task {type(task).__name__} has no stack-file form")
    return base


def _trajectory_dict(traj: Trajectory | None) -> Any:
    if traj is None:
        raise ConfigurationError("a task without a target cannot be written to a stack file")
    if isinstance(traj, Constant):
        return traj.value.tolist()
    if isinstance(traj, Sinusoid):
        return {"type": "sinusoid", "center": traj.center.tolist(), "amplitude": traj.amplitude.tolist(),
                "frequency": traj.frequency, "phase": traj.phase.tolist(), "fade_in": traj.fade_in}
    if isinstance(traj, MinimumJerk):
        return {"type": "minimum_jerk", "start": traj.start.tolist(), "goal": traj.goal.tolist(),
                "duration": traj.duration, "t0": traj.t0}
    if isinstance(traj, FigureEight):
        return {"type": "figure_eight", "center": traj.center.tolist(), "width": traj.width, "height": traj.height,
                "period": traj.period, "plane": traj.plane}
    raise ConfigurationError(f"trajectory {type(traj).__name__} has no stack-file form")


def _rotation_dict(target: ConstantRotation | None) -> Any:
    if target is None:
        raise ConfigurationError("a task without a target cannot be written to a stack file")
    return target.rotation.tolist()


def write_stack(ctrl: Controller, path: str | Path) -> None:
    """Write ``dump_stack(ctrl)`` to a YAML file."""
    Path(path).write_text(yaml.safe_dump(dump_stack(ctrl), sort_keys=False, default_flow_style=None))
