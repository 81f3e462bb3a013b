"""How a stack file says to simulate it: its plant, the plant's options, and the pushes of a run.

A stack's ``simulation`` key (optional) is what ``wbc run`` and the examples build the run from, so that a
scenario that needs a table or a push is one file::

    simulation:
      plant: mujoco                       # pinocchio | mujoco (default: mujoco for a floating base)
      options: {contact_spheres: {panda_pad: 0.01}, floor_height: 0.4869, floor_friction: 0.5}
      pushes:                             # world-frame forces [N] at a frame's origin (MuJoCo)
        - {frame: panda_hand, force: [20, 0, 0], t: 1.0, duration: 1.0}

``options`` are the plant's constructor keywords (:func:`wbc.sim.make_plant`; their names are checked when
the file is read, their values when the plant is made). The controller never reads any of it: it is kept on
the controller (:attr:`wbc.Controller.simulation`) only so that :func:`wbc.dump_stack` writes it back.
"""

from __future__ import annotations

import inspect
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np

from wbc.errors import ConfigurationError, UnknownChoiceError
from wbc.robot import Robot
from wbc.sim.plant import PinocchioPlant, Plant
from wbc.sim.runner import Event
from wbc.spec import Node

if TYPE_CHECKING:
    from wbc.controller import Controller

PLANTS = ("pinocchio", "mujoco")
SIMULATION_KEYS = ("plant", "options", "pushes")
PUSH_KEYS = ("frame", "force", "t", "duration")


@dataclass(frozen=True)
class Push:
    """A world-frame ``force`` [N] at the origin of ``frame`` from time ``t`` for ``duration`` [s]."""

    frame: str
    force: tuple[float, float, float]
    t: float
    duration: float

    def event(self) -> Event:
        """The run's :class:`~wbc.sim.Event` that starts it (the plant keeps it up for ``duration``)."""
        force = np.array(self.force)

        def start(controller: Controller, plant: Plant) -> None:
            push = getattr(plant, "push", None)
            if push is None:
                raise ConfigurationError(f"the stack pushes {self.frame!r} at t = {self.t:g} s, but the plant "
                                         f"{type(plant).__name__} cannot push; use the mujoco plant")
            push(self.frame, force, self.duration)

        return Event(self.t, start, f"push {self.frame} {list(self.force)} N for {self.duration:g} s")


@dataclass(frozen=True)
class Simulation:
    """A stack's ``simulation`` key (see the module docstring)."""

    plant: str | None = None
    options: dict[str, Any] = field(default_factory=dict)
    pushes: tuple[Push, ...] = ()

    def plant_name(self, robot: Robot, override: str | None = None) -> str:
        """``override``, else the file's plant, else mujoco for a floating base and pinocchio otherwise."""
        return override or self.plant or ("mujoco" if robot.floating_base else "pinocchio")

    def make_plant(self, robot: Robot, dt: float, override: str | None = None) -> Plant:
        """The plant (the file's options apply to the file's plant only, not to another one asked for)."""
        from wbc.sim import make_plant

        name = self.plant_name(robot, override)
        options = self.options if name == (self.plant or name) else {}
        return make_plant(name, robot, dt, **options)

    def events(self) -> list[Event]:
        return [push.event() for push in self.pushes]

    def to_spec(self) -> dict[str, object]:
        out: dict[str, object] = {}
        if self.plant is not None:
            out["plant"] = self.plant
        if self.options:
            out["options"] = _plain(self.options)
        if self.pushes:
            out["pushes"] = [{"frame": p.frame, "force": list(p.force), "t": p.t, "duration": p.duration}
                             for p in self.pushes]
        return out


def _plain(value: Any) -> Any:
    """``value`` with tuples and arrays as lists (for YAML)."""
    if isinstance(value, Mapping):
        return {str(k): _plain(v) for k, v in value.items()}
    if isinstance(value, (list, tuple, np.ndarray)):
        return [_plain(v) for v in value]
    return value


def plant_parameters(name: str) -> list[str]:
    """The option names of plant ``name`` (its constructor's keywords but ``robot`` and ``dt``)."""
    if name == "pinocchio":
        cls: type[Any] = PinocchioPlant
    else:
        from wbc.sim.mujoco_plant import MujocoPlant

        cls = MujocoPlant
    return [p for p in inspect.signature(cls).parameters if p not in ("robot", "dt")]


def read_simulation(node: Node, robot: Robot) -> Simulation:
    """A stack's ``simulation`` mapping (keys of the module docstring); errors name the key and the line."""
    plant = node.choice("plant", PLANTS, what="plant") if node.has("plant") else None
    options: dict[str, Any] = {}
    if node.has("options"):
        raw = node.raw("options")
        if not isinstance(raw, Mapping):
            raise node.error("options", f"must be a mapping of the plant's options, got {raw!r:.60}")
        valid = plant_parameters(plant or ("mujoco" if robot.floating_base else "pinocchio"))
        for key in raw:
            if key not in valid:
                raise node.error("options", str(UnknownChoiceError("plant option", key, valid)))
        options = dict(raw)
    pushes = []
    for path, spec in node.items("pushes", what="list of pushes {frame, force, t, duration}"):
        push = Node(node.source, spec, path, PUSH_KEYS)
        frame = push.string("frame", required=True)
        if frame not in robot.frame_names:
            raise push.error("frame", f"unknown frame {frame!r}; the robot's frames are {list(robot.frame_names)}")
        force = push.vector("force", 3)
        pushes.append(Push(frame, (float(force[0]), float(force[1]), float(force[2])), push.number("t"),
                           push.number("duration", positive=True)))
    return Simulation(plant, options, tuple(pushes))

