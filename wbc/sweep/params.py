"""What a sweep can vary, by key path: any key of the base stack, and the run's own parameters.

A key path is dotted. Its first part is a key of the stack file (``metric``, ``cascade``, ``solver``,
``rate``, ``limits``, ``joint_space``, ``contacts``, ``stack``, ``robot``) or one of the run's own
parameters below. In the stack file, each further part is a mapping's key, or, in a list, an item's
index or the ``name`` of the item: ``stack.0.hand.kp`` is key ``kp`` of the task named ``hand`` in
level 0 (levels are lists of tasks, highest priority first), ``contacts.left_foot.mu`` the friction
coefficient of the contact named ``left_foot``, ``stack.1.sway.target.amplitude.1`` the second entry
of that task's target amplitude.

The run's own parameters (:data:`RUN_PARAMETERS`) are not in the stack file:

==================  ==================================================================  ===========
key                 meaning                                                             unit
==================  ==================================================================  ===========
``plant``           the simulator, ``pinocchio`` (ABA, no floor) or ``mujoco``
``duration``        simulated time of one run                                           s
``model_error``     the plant's mass and inertia error, drawn per body (pinocchio)      fraction
``friction``        the plant's viscous joint friction (pinocchio)                      N m s/rad
``seed``            the seed of the model-error draw (nothing else in a run is random)
``armature``        rotor inertia (x gear ratio squared) on every actuated joint, the      kg m^2
                    controller's model and the plant's alike (Talos' SRDF: 0.1)
``fall_drop``       a floating base this far below its start has fallen                 m
``push.impulse``    the impulse of a push on ``push.frame`` (0: no push; mujoco)         N s
``push.direction``  its horizontal direction, from +x (forward) towards +y (left)       deg
``push.at``         when the push begins                                                s
``push.duration``   how long the impulse is spread over (a constant force)              s
``push.frame``      the frame pushed (Talos' pelvis: ``base_link``)
``stop.foot_lift``  a sole (the robot file's ``feet``) this far above its start ends the   m
                    run (``stopped``; 0: never)
``stop.foot_slip``  a sole this far from its start horizontally ends the run (0: never)  m
==================  ==================================================================  ===========
"""

from __future__ import annotations

import copy
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Any

from wbc.config import TOP_KEYS as STACK_KEYS
from wbc.errors import (
    ConfigurationError,
    check_choice,
    check_integer,
    check_number,
    check_range,
    check_real,
)
from wbc.sim import PLANT_NAMES

Part = str | int


@dataclass(frozen=True)
class RunParameter:
    """A run parameter: what it is, its unit, and ``check(value) -> value`` (raises ConfigurationError)."""

    key: str
    meaning: str
    unit: str
    check: Callable[[object], object]


def _string(name: str) -> Callable[[object], object]:
    def check(value: object) -> str:
        if not isinstance(value, str) or not value:
            raise ConfigurationError(f"{name} must be a name (a string), got {value!r}")
        return value
    return check


RUN_PARAMETERS: dict[str, RunParameter] = {p.key: p for p in (
    RunParameter("plant", "the simulator", "", lambda v: check_choice("plant", v, PLANT_NAMES)),
    RunParameter("duration", "simulated time of one run", "s", lambda v: check_number("duration", v)),
    RunParameter("model_error", "the plant's mass and inertia error", "fraction",
                 lambda v: check_range("model_error (a fraction)", v, 0.0, 1.0, high_included=False)),
    RunParameter("friction", "the plant's viscous joint friction", "N m s/rad",
                 lambda v: check_number("friction", v, allow_zero=True)),
    RunParameter("seed", "the seed of the model-error draw", "", lambda v: check_integer("seed", v)),
    RunParameter("armature", "rotor inertia on every actuated joint, controller and plant", "kg m^2",
                 lambda v: check_number("armature", v, allow_zero=True)),
    RunParameter("fall_drop", "a floating base this far below its start has fallen", "m",
                 lambda v: check_number("fall_drop", v)),
    RunParameter("push.impulse", "the impulse of the push", "N s",
                 lambda v: check_number("push.impulse", v, allow_zero=True)),
    RunParameter("push.direction", "the push's direction from +x towards +y", "deg",
                 lambda v: check_real("push.direction", v, "degrees")),
    RunParameter("push.at", "when the push begins", "s", lambda v: check_number("push.at", v, allow_zero=True)),
    RunParameter("push.duration", "how long the push lasts", "s", lambda v: check_number("push.duration", v)),
    RunParameter("push.frame", "the frame pushed", "", _string("push.frame")),
    RunParameter("stop.foot_lift", "a sole this far above its start ends the run", "m",
                 lambda v: check_number("stop.foot_lift", v, allow_zero=True)),
    RunParameter("stop.foot_slip", "a sole this far from its start ends the run", "m",
                 lambda v: check_number("stop.foot_slip", v, allow_zero=True)),
)}
"""the run's own parameters, by key (see the module docstring)"""


def split(key: str) -> tuple[Part, ...]:
    """``"stack.0.hand.kp"`` as ``("stack", 0, "hand", "kp")``: parts of digits are list indices."""
    return tuple(int(p) if p.isdigit() else p for p in key.split("."))


def is_run_parameter(key: str) -> bool:
    return key in RUN_PARAMETERS


def check_key(key: object) -> str:
    """``key`` if it names a run parameter or starts with a key of the stack file; raises ConfigurationError."""
    if not isinstance(key, str) or not key or any(not p for p in key.split(".")):
        raise ConfigurationError(f"a parameter is a dotted key path such as 'stack.0.hand.kp', got {key!r}")
    if key in RUN_PARAMETERS or key.split(".")[0] in STACK_KEYS:
        return key
    group = key.split(".")[0]
    if group in ("push", "stop"):
        valid = [k for k in RUN_PARAMETERS if k.startswith(f"{group}.")]
        raise ConfigurationError(f"unknown {group} parameter {key!r}; valid ones are {', '.join(valid)}")
    raise ConfigurationError(f"unknown parameter {key!r}: a parameter is a key path into the base stack (starting "
                             f"with one of {', '.join(STACK_KEYS)}) or one of the run's own: "
                             f"{', '.join(RUN_PARAMETERS)}")


def _names(items: list[Any]) -> list[str]:
    return [str(i["name"]) for i in items if isinstance(i, Mapping) and "name" in i]


def locate(stack: Mapping[str, Any], key: str) -> tuple[Part, ...]:
    """The index path of stack key ``key`` in ``stack`` (names of list items replaced by their indices).

    Every part but the last must exist; the last may be a mapping key the file leaves at its default
    (``stack.0.hand.weight``). Raises :class:`ConfigurationError` naming the part that is missing and
    what is there instead.
    """
    parts = split(key)
    node: Any = stack
    out: list[Part] = []
    for i, part in enumerate(parts):
        last = i == len(parts) - 1
        where = ".".join(str(p) for p in parts[:i]) or "the stack file"
        if isinstance(node, Mapping):
            if part not in node and not (last and isinstance(part, str)):
                raise ConfigurationError(f"{key!r}: {where} has no key {part!r}; it has "
                                         f"{', '.join(repr(k) for k in node)}")
            out.append(part)
            node = node.get(part)
        elif isinstance(node, list):
            if isinstance(part, int):
                if part >= len(node):
                    raise ConfigurationError(f"{key!r}: {where} has {len(node)} item(s), so no item {part}")
                index = part
            else:
                names = _names(node)
                if part not in names:
                    raise ConfigurationError(f"{key!r}: {where} has no item named {part!r}; its items are "
                                             f"{', '.join(repr(n) for n in names) or 'unnamed (use an index)'}")
                index = names.index(part)
            out.append(index)
            node = node[index]
        else:
            raise ConfigurationError(f"{key!r}: {where} is a value ({node!r:.40}), not a mapping or a list")
    return tuple(out)


def apply(stack: Mapping[str, Any], values: Mapping[str, Any]) -> dict[str, Any]:
    """A deep copy of ``stack`` with each stack key path of ``values`` set (run parameters are skipped)."""
    out = copy.deepcopy(dict(stack))
    for key, value in values.items():
        if key in RUN_PARAMETERS:
            continue
        path = locate(out, key)
        node: Any = out
        for part in path[:-1]:
            node = node[part]
        node[path[-1]] = copy.deepcopy(value)
    return out
