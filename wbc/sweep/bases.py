"""What a sweep's runs start from: a stack file, or one of the paper's experiments, with its run settings.

``base: {stack: NAME_OR_FILE}`` is a shipped stack (``tasks/*.yaml``, see ``wbc tasks``) or a stack file
(relative to the sweep file), run as ``wbc run`` runs it: from ``robot.standing_start()`` at rest, for 4 s,
on MuJoCo for a floating base and pinocchio's ABA for a fixed one. ``base: {experiment: NAME}`` is one
of :data:`EXPERIMENTS`, which brings its own stack and run settings; ``stack`` beside it replaces the
experiment's stack and keeps the rest (``{experiment: push, stack: talos_balance}`` pushes Example 2).

- ``table1`` is Sect. 4 / Table 1 as ``wbc experiment table1`` runs its three laws: the Talos arm's
  hand on the 0.1 x 0.1 m figure eight (``tasks/talos_arm_eight_M-1.yaml``, no torque or joint limits), 0.1
  kg m^2 of armature on every joint, 2 cycles of the slow 8 s period (16 s), the plant pinocchio with
  20 % mass and inertia error (seed 0) and 0.5 N m s/rad of friction, each run starting on the path
  (``qd0 = J^+ xd_d(0)``). Unlike the experiment's, a run's RMS is over the whole run (the
  experiment's skips the first cycle).
- ``push`` is ``wbc experiment push``'s run: ``talos_stand`` on MuJoCo, an impulse on the pelvis
  (``base_link``) spread over 10 ms, 0.5 s after the start, then 2.5 s more (3 s in all). As in the
  experiment, a run stops when a sole lifts or slides 5 mm (``stop.foot_lift``, ``stop.foot_slip``:
  ``stopped``) or the base drops 10 cm (``fell``), and survives when it runs to the end; unlike it, a
  CoM still moving at the end is not a failure. Stopping early also spares the ticks of a robot on
  its way down, which cost 10 to 50 times a standing one's (their QPs run to proxsuite's limits).

The base stack is read once (:class:`Base` holds its data); each run builds its controller from a copy.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from wbc.config import load_stack, shipped_stacks, tasks_dir
from wbc.errors import ConfigurationError
from wbc.sim.failure import FALL_DROP
from wbc.spec import Node, SpecError, read_file
from wbc.sweep.params import apply

BASE_KEYS = ("stack", "experiment")

DEFAULTS: dict[str, Any] = {
    "duration": 4.0, "model_error": 0.0, "friction": 0.0, "seed": 0, "armature": None, "fall_drop": FALL_DROP,
    "push.impulse": 0.0, "push.direction": 0.0, "push.at": 0.5, "push.duration": 0.01, "push.frame": None,
    "stop.foot_lift": 0.0, "stop.foot_slip": 0.0,
}
"""the run parameters of a stack base (``plant``: mujoco for a floating base, pinocchio otherwise;
``armature`` None: the robot file's)"""


@dataclass(frozen=True)
class Experiment:
    """A shipped experiment as a base: its stack, the changes to it, the run settings and how runs start."""

    stack: str
    summary: str
    settings: dict[str, Any]
    stack_values: dict[str, Any] = field(default_factory=dict)
    """key paths set in the experiment's own stack (not in a stack that replaces it)"""
    start_on_path: str | None = None
    """the task whose path the start velocity follows (``qd0 = J^+ xd_d(0)``); None: at rest"""


EXPERIMENTS: dict[str, Experiment] = {
    "table1": Experiment(
        "talos_arm_eight_M-1", "Table 1: the Talos arm's figure eight, imperfect model (wbc experiment table1)",
        {"plant": "pinocchio", "duration": 16.0, "model_error": 0.2, "friction": 0.5, "seed": 0, "armature": 0.1},
        {"limits.torque": False, "limits.joints": False}, "hand"),
    "push": Experiment(
        "talos_stand", "a push on the standing Talos' pelvis (wbc experiment push)",
        {"plant": "mujoco", "duration": 3.0, "push.frame": "base_link", "push.at": 0.5, "push.duration": 0.01,
         "stop.foot_lift": 0.005, "stop.foot_slip": 0.005}),
}
"""the experiments a sweep can start from (see the module docstring)"""


@dataclass(frozen=True)
class Base:
    """The base of a sweep: the stack's data (robot path made absolute), the run settings, and what the
    base controller told: whether the robot has a floating base, its frames, the unit of each task's
    error (by task name, in stack order), and its robot file's ``feet``."""

    name: str
    stack_file: str
    stack: dict[str, Any]
    settings: dict[str, Any]
    floating: bool
    frames: tuple[str, ...]
    feet: tuple[str, ...]
    units: dict[str, str]
    start_on_path: str | None = None


def stack_path(name: str, folder: Path) -> Path:
    """The stack file ``name``: a path (relative to ``folder``) or a shipped stack's name."""
    path = folder / name
    if path.is_file():
        return path
    shipped = tasks_dir() / f"{name}.yaml"
    if not Path(name).suffix and shipped.is_file():
        return shipped
    raise ConfigurationError(f"no stack file {name!r} (relative to {folder}), and not a shipped stack; shipped "
                             f"stacks are: {', '.join(shipped_stacks())}")


def read_stack(path: Path) -> dict[str, Any]:
    """The data of stack file ``path``, its ``robot`` made absolute when it is a file beside the stack (a run
    builds the stack from a dict, which has no folder of its own)."""
    _, data = read_file(path)
    if not isinstance(data, Mapping):
        raise SpecError(str(path), (), None, "a stack file must be a mapping")
    out = dict(data)
    robot = out.get("robot")
    if isinstance(robot, str) and robot.endswith((".yaml", ".yml", ".urdf")) and (path.parent / robot).is_file():
        out["robot"] = str((path.parent / robot).resolve())
    return out


def read_base(node: Node) -> Base:
    """The base of a sweep file's ``base`` mapping (its stack built once, to check it and learn its tasks).

    Errors name the line of ``base``: an unknown experiment or stack, a stack that does not build.
    """
    if not (node.has("stack") or node.has("experiment")):
        raise node.source.error(node.path, "give a stack (a shipped name or a file) or an experiment "
                                f"({', '.join(EXPERIMENTS)})")
    experiment = EXPERIMENTS[node.choice("experiment", tuple(EXPERIMENTS))] if node.has("experiment") else None
    name = node.string("stack") if node.has("stack") else None
    key = "stack" if name is not None else "experiment"
    try:
        path = stack_path(name or (experiment.stack if experiment else ""), node.source.base)
        stack = read_stack(path)
        if experiment is not None and name is None:
            stack = apply(stack, experiment.stack_values)
        ctrl = load_stack(stack)
    except ConfigurationError as exc:
        raise node.error(key, str(exc)) from None
    task_names = [e.name for e in ctrl.entries]
    start = experiment.start_on_path if experiment else None
    if start is not None and start not in task_names:
        raise node.error(key, f"the experiment starts each run on the path of task {start!r}, and this stack has no "
                         f"such task (it has {', '.join(task_names)})")
    settings = {**DEFAULTS, "plant": "mujoco" if ctrl.robot.floating_base else "pinocchio",
                **(experiment.settings if experiment else {})}
    label = " ".join(f"{k} {node.raw(k)}" for k in BASE_KEYS if node.has(k))
    units = {e.name: e.task.unit for e in ctrl.entries}
    frames = tuple(str(f.name) for f in ctrl.robot.model.frames)
    return Base(label, str(path), stack, settings, ctrl.robot.floating_base, frames, ctrl.robot.info.feet, units,
                start)
