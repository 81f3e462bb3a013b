"""YAML stacks: ``load_stack(path_or_dict) -> Controller`` and ``dump_stack(controller) -> dict``.

The format is thin: settings, a joint-space command, and ``stack``, a list of
levels (highest priority first), each a list of tasks::

    robot: panda                 # a shipped robot name, or a path (relative to this file)
    metric: M^-1                 # M^-2 | M^-1 | I | torque | a matrix (list of rows)
    solver: daqp                 # oracle | daqp | proxsuite | osqp | qpsolvers:<backend>
    cascade: gauss               # gauss | lexicographic
    rate: 1000                   # control rate [Hz]
    deadline_us: 900             # optional: a time budget per tick [us] (past it: the fallback, status deadline)
    joint_space: {type: rest_posture, kp: 10, kd: 6, compensate: true}
    limits: {torque: true, joints: true}   # the default (off with solver: oracle)
    contacts: []                 # floating base: [{type: contact_6d, frame: left_sole_link, lx: 0.1, ly: 0.05}]
    tone: 10                     # a muscle robot's co-contraction [N] (one number, or one per muscle)
    simulation: {plant: mujoco}  # how wbc run simulates it: plant, options, pushes (wbc.sim.setup)
    stack:
      - - {name: hand, type: frame_position, frame: panda_hand, kp: 400, kd: 40,
           target: {type: figure_eight, center: initial, width: 0.2, height: 0.1, plane: yz, period: 8.0}}
      - - {name: elbow, type: posture, joints: [panda_joint4], kp: 20, kd: 9, weight: 0.5}

Every ``type`` is looked up in a registry of :mod:`wbc.registry` (tasks, trajectories, contacts, joint
spaces), whose classes read and write their own keys; this module only walks the file. Two words
stand for values read off the robot, never for magic numbers: ``initial`` is the task's value at the
robot's rest posture ``q_rest`` (the state a run starts from: a hand position, a rotation, a CoM), and
``rest`` is ``q_rest`` itself on the task's joints. Every key is checked: an unknown key, type or name
is an error naming the file, the key path, the line and the valid choices (:class:`StackError`).
"""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from wbc.cascade import CASCADE_NAMES
from wbc.contacts import Contact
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
from wbc.qp.backends import SOLVER_NAMES, check_solver
from wbc.registry import CONTACTS, JOINT_SPACES, TASKS, BuildContext, Param, Registry, parameter_names
from wbc.robot import Robot
from wbc.robots import load_robot, robots_dir
from wbc.sim.setup import SIMULATION_KEYS, Simulation, read_simulation
from wbc.spec import KeyPath, Node, Source, SpecError, keys_text, kind_text, read_file, read_text

StackError = SpecError
"""A stack definition is not valid; the message names the file, key path, line and fix."""

LIMIT_KEYS = ("torque", "joints")
"""``limits``: ``torque`` (``|u| <=`` the URDF's effort) and ``joints`` (position and velocity, see
:mod:`wbc.joint_limits`); each on unless the stack says otherwise (off with the closed form; ``torque`` off for a
muscle robot, whose bounds are its muscles' ``0 <= f <= f_max``, always imposed)."""

TOP_KEYS = ("robot", "metric", "solver", "cascade", "rate", "deadline_us", "joint_space", "limits", "contacts", "tone",
            "simulation",
            "stack")
TOP_PARAMETERS = (
    Param("robot", "shipped robot name, or a robot .yaml / .urdf path (relative to the stack file)"),
    Param("metric", "one of " + ", ".join(METRIC_NAMES) + ", or a matrix (list of rows)", "",
          "M^-1 (I for a muscle robot)"),
    Param("solver", "one of " + ", ".join(SOLVER_NAMES), "", "daqp"),
    Param("cascade", "one of " + ", ".join(CASCADE_NAMES), "", "gauss"),
    Param("rate", "number > 0", "Hz", 1000.0),
    Param("deadline_us", "number > 0", "us", "none",
          "a time budget per tick: past it the tick returns the fallback, status deadline"),
    Param("joint_space", "mapping with a joint_space type", "", "none (u1 = 0)"),
    Param("limits", "{torque: bool, joints: bool}", "",
          "both on (torque where the URDF has effort limits, joints where it has ranges and velocity limits; "
          "both off with solver 'oracle')"),
    Param("contacts", "list of contacts (floating base)", "", []),
    Param("tone", "a muscle robot's co-contraction: a number or one per muscle, >= 0", "N", 0.0),
    Param("simulation", "{plant, options, pushes}: how wbc run and the examples simulate the stack", "", "none"),
    Param("stack", "list of levels, highest priority first; each a list of tasks"),
)
"""the top-level keys of a stack file, for ``wbc tasks``"""
ENTRY_KEYS = ("name", "type", "weight", "enabled")
"""keys every task of a level takes besides its own"""
CONTACT_KEYS = ("name", "type")
"""keys every contact takes besides its own"""


def tasks_dir() -> Path:
    """The folder of shipped stack YAML files (package data, or the repository's ``tasks/``)."""
    packaged = Path(__file__).parent / "_data" / "tasks"
    return packaged if packaged.is_dir() else Path(__file__).resolve().parents[1] / "tasks"


def shipped_stacks() -> list[str]:
    return sorted(p.stem for p in tasks_dir().glob("*.yaml"))


#: the key of a task or contact that an error of the library is about, to point the message at its line
_BLAME: dict[type[Exception], str] = {
    FrameNotFound: "frame", JointNotFound: "joints", ShapeError: "target", TaskError: "target",
}


def load_stack(source: str | Path | Mapping[str, Any], overrides: Mapping[str, Any] | None = None) -> Controller:
    """Build a :class:`Controller` from a stack: a shipped name (``tasks/*.yaml``), a YAML path, or a dict;
    ``overrides`` replace top-level keys of it (``{"metric": "M^-2"}``, as ``wbc run --metric`` does).

    Raises :class:`StackError` (a :class:`~wbc.errors.ConfigurationError`) naming the file, the
    key path, the line and the valid choices.
    """
    if isinstance(source, Mapping):
        return _build(Source("<dict>", Path.cwd()), {**source, **(overrides or {})})
    origin, data = read_file(resolve_stack(source))
    if overrides and isinstance(data, Mapping):
        data = {**data, **overrides}
    return _build(origin, data)


def resolve_stack(source: str | Path) -> Path:
    """The file of a stack: ``source`` itself, or the shipped stack of that name (``tasks/*.yaml``);
    :class:`StackError` listing the shipped stacks if there is neither."""
    path = Path(source)
    if not path.suffix and not path.exists():
        shipped = tasks_dir() / f"{path}.yaml"
        if not shipped.is_file():
            raise StackError(str(source), (), None, f"no such file, and not a shipped stack; shipped stacks are: "
                             f"{', '.join(shipped_stacks())}")
        path = shipped
    return path


def load_stack_text(text: str, name: str = "<text>", base: str | Path | None = None) -> Controller:
    """Build a :class:`Controller` from the YAML text of a stack, as :func:`load_stack` builds it from a file;
    ``name`` stands for the file in error messages, and relative robot paths start from ``base`` (default:
    the current folder)."""
    return _build(*read_text(text, name, Path.cwd() if base is None else Path(base)))


def build_context(robot: Robot) -> BuildContext:
    """What tasks and contacts read besides their own keys: ``robot`` and its terms at ``q_rest`` at rest (their
    ``initial`` targets). The terms are the robot's data: valid until its next tick."""
    return BuildContext(robot, robot.terms(robot.q_rest, np.zeros(robot.nv)))


def _build(source: Source, data: object) -> Controller:
    top = source.root(data, TOP_KEYS)
    robot = _robot(top)
    metric = _metric(top, robot)
    solver = top.string("solver", "daqp")
    try:
        check_solver(solver)
    except UnknownChoiceError as exc:
        raise top.error("solver", str(exc)) from None
    cascade = top.choice("cascade", CASCADE_NAMES, "gauss")
    rate = top.number("rate", 1000.0, positive=True)
    deadline = top.number("deadline_us", positive=True) * 1e-6 if top.has("deadline_us") else None
    limits = top.child("limits", LIMIT_KEYS, {})
    qp = solver != "oracle"
    has_effort = bool(np.all(np.isfinite(robot.effort_limit) & (robot.effort_limit > 0)))
    torque = limits.boolean("torque", qp and has_effort and robot.muscles is None)
    joints = limits.boolean("joints", qp)
    tone = _tone(top, robot)
    try:
        ctrl = Controller(robot, metric=metric, solver=solver, cascade=cascade, torque_limits=torque, rate=rate,
                          joint_limits=joints, deadline=deadline, tone=tone)
    except MetricError as exc:
        raise top.error("metric", str(exc)) from None
    except (BackendNotInstalled, UnknownChoiceError) as exc:
        raise top.error("solver", str(exc)) from None
    except ConfigurationError as exc:
        raise top.error("limits" if torque or joints else "tone" if tone is not None else "robot", str(exc)) from None
    if top.has("simulation"):
        ctrl.simulation = read_simulation(top.child("simulation", SIMULATION_KEYS), robot)
    context = build_context(robot)
    if top.has("joint_space"):
        _joint_space(source, top, ctrl, context)
    for path, spec in top.items("contacts", what="list of contacts"):
        contact, name = read_contact(source, path, spec, context)
        try:
            ctrl.add_contact(contact, name=name)
        except WbcError as exc:
            raise source.error(path, str(exc)) from None
    levels = top.items("stack", required=True, non_empty=True,
                       what="list of levels (each a list of tasks), highest priority first")
    for level, (level_path, tasks) in enumerate(levels):
        if not isinstance(tasks, list) or not tasks:
            raise source.error(level_path, f"a level must be a non-empty list of tasks, got {kind_text(tasks)}")
        for i, spec in enumerate(tasks):
            _add_task(source, (*level_path, i), spec, ctrl, context, level)
    return ctrl


def _robot(top: Node) -> Robot:
    name = top.string("robot", required=True)
    candidate = top.source.base / name
    target: str | Path = candidate if (name.endswith((".yaml", ".yml", ".urdf")) and candidate.exists()) else name
    try:
        return load_robot(target)
    except WbcError as exc:
        raise top.error("robot", str(exc)) from None


def _tone(top: Node, robot: Robot) -> Any:
    """The ``tone`` key: a number or a list of one per muscle (checked by the controller); None when absent."""
    if not top.has("tone"):
        return None
    raw = top.raw("tone")
    if isinstance(raw, list):
        return top.vector("tone", len(raw))
    return top.number("tone", nonnegative=True)


def _metric(top: Node, robot: Robot) -> Any:
    metric: Any = top.raw("metric", "M^-1" if robot.muscles is None else "I")
    if isinstance(metric, str):
        if metric not in METRIC_NAMES:
            raise top.error("metric", f"unknown metric {metric!r}; valid metrics are {keys_text(METRIC_NAMES)} "
                            "or a matrix (a list of rows)")
        return metric
    if isinstance(metric, list):
        rows = [top.vector("metric", robot.nu, row) for row in metric]
        if len(rows) != robot.nu:
            raise top.error("metric", f"a metric matrix must have {robot.nu} rows, got {len(rows)}")
        return np.array(rows)
    raise top.error("metric", f"must be a metric name or a matrix, got {kind_text(metric)}")


def _make(registry: Registry, source: Source, path: KeyPath, spec: object, extra_keys: tuple[str, ...],
          context: BuildContext) -> Any:
    """An instance of the registered class ``spec["type"]`` names, read by its ``from_spec``; library errors
    become :class:`StackError` at the key they are about."""
    what = registry.what.removesuffix(" type")
    if not isinstance(spec, Mapping) or "type" not in spec:
        raise source.error(path, f"a {what} must be a mapping with a 'type' (one of {keys_text(registry.names())}), "
                           f"got {kind_text(spec)}")
    kind = spec["type"]
    if kind not in registry:
        raise source.error((*path, "type"), f"unknown {registry.what} {kind_text(kind)}; valid types are "
                           f"{keys_text(registry.names())}")
    cls = registry.get(kind)
    node = Node(source, spec, path, (*extra_keys, *parameter_names(cls)))
    try:
        return cls.from_spec(node, context)
    except SpecError:
        raise
    except WbcError as exc:
        key = _BLAME.get(type(exc))
        raise (node.error(key, str(exc)) if key and node.has(key) else source.error(path, str(exc))) from None


def read_contact(source: Source, path: KeyPath, spec: object, context: BuildContext) -> tuple[Contact, str | None]:
    """The contact of a ``contacts`` entry ``spec`` (at ``path`` of ``source``), by the class its ``type`` names in
    :data:`~wbc.registry.CONTACTS`, and its ``name`` (None: the frame's); its frame is checked where it is added."""
    contact: Contact = _make(CONTACTS, source, path, spec, CONTACT_KEYS, context)
    node = Node(source, spec, path, (*CONTACT_KEYS, *parameter_names(type(contact))))
    return contact, node.string("name") if node.has("name") else None


def _joint_space(source: Source, top: Node, ctrl: Controller, context: BuildContext) -> None:
    spec = top.raw("joint_space")
    command = _make(JOINT_SPACES, source, ("joint_space",), spec, ("type", "compensate"), context)
    node = Node(source, spec, ("joint_space",), ("type", "compensate", *parameter_names(type(command))))
    ctrl.set_joint_space(command, compensate=node.boolean("compensate", True))


def _add_task(source: Source, path: KeyPath, spec: object, ctrl: Controller, context: BuildContext,
              level: int) -> None:
    task = _make(TASKS, source, path, spec, ENTRY_KEYS, context)
    node = Node(source, spec, path, (*ENTRY_KEYS, *parameter_names(type(task))))
    name = node.string("name") if node.has("name") else None
    weight, enabled = node.number("weight", 1.0, positive=True), node.boolean("enabled", True)
    try:
        ctrl.add_task(task, level=level, weight=weight, name=name)
    except WbcError as exc:
        key = _BLAME.get(type(exc))
        raise (node.error(key, str(exc)) if key and node.has(key) else source.error(path, str(exc))) from None
    if not enabled:
        ctrl.disable(name or ctrl.entries[-1].name)


# -- dumping -----------------------------------------------------------------------------------


def dump_stack(ctrl: Controller) -> dict[str, Any]:
    """The stack of ``ctrl`` as a dict in the YAML format; :func:`load_stack` of it builds the same controller."""
    robot = ctrl.robot
    source = robot.info.source
    if source is None:
        raise ConfigurationError(f"robot {robot.name!r} was built in code; only robots loaded from a file can be "
                                 "written to a stack file")
    shipped = source.parent.resolve() == robots_dir().resolve()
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
    if ctrl.deadline is not None:
        out["deadline_us"] = ctrl.deadline * 1e6
    if ctrl.joint_space is not None:
        out["joint_space"] = {**ctrl.joint_space.to_spec(), "compensate": ctrl.compensate}
    elif ctrl.compensate:
        out["joint_space"] = {"type": "gravity_compensation"}
    out["limits"] = {"torque": ctrl.torque_limits, "joints": ctrl.joint_limits}
    if robot.muscles is not None:
        out["tone"] = ctrl.tone.tolist() if np.any(ctrl.tone != ctrl.tone[0]) else float(ctrl.tone[0])
    if isinstance(ctrl.simulation, Simulation):
        out["simulation"] = ctrl.simulation.to_spec()
    if ctrl.contacts:
        out["contacts"] = [{"name": name, **contact.to_spec()} for name, contact in ctrl.contacts.items()]
    levels: dict[int, list[dict[str, Any]]] = {}
    for entry in ctrl.entries:
        spec = {"name": entry.name, **entry.task.to_spec(), "weight": entry.weight}
        if not entry.enabled:
            spec["enabled"] = False
        levels.setdefault(entry.level, []).append(spec)
    out["stack"] = [levels[k] for k in sorted(levels)]
    return out


def write_stack(ctrl: Controller, path: str | Path) -> None:
    """Write ``dump_stack(ctrl)`` to a YAML file."""
    Path(path).write_text(yaml.safe_dump(dump_stack(ctrl), sort_keys=False, default_flow_style=None))
