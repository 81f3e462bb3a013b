"""One registry per kind of thing a stack file names by ``type``: tasks, trajectories, contacts, joint spaces,
surfaces.

A registered class declares, in its own body, everything the YAML layer, the command line and the docs
need (the recipe is in ``CONTRIBUTING.md``):

- ``type_name``: its ``type:`` in a file;
- ``summary``: one line for ``wbc tasks`` and the docs;
- ``parameters``: a tuple of :class:`Param` (name, what it is, unit, default);
- ``from_spec(node, context)``: build an instance from a :class:`~wbc.spec.Node` of those keys;
- ``to_spec()``: the mapping that ``from_spec`` reads back (``type`` included).

:mod:`wbc.config`, ``wbc tasks`` and ``wbc validate`` are loops over these registries; a new type is one
class and one ``@REGISTRY.register`` line, in wbc or in a user's own module.
"""

from __future__ import annotations

from collections.abc import Iterator, Mapping
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np
import numpy.typing as npt

from wbc.errors import ConfigurationError, UnknownChoiceError, WbcError
from wbc.spec import Node, SpecError

if TYPE_CHECKING:
    from wbc.robot import Robot, Terms

Array = npt.NDArray[np.float64]
Registered = type[Any]
"""a registered class (it declares the members of the module docstring)"""


class _Required:
    def __repr__(self) -> str:
        return "required"


REQUIRED: Any = _Required()
"""the default of a parameter that must be given"""


@dataclass(frozen=True)
class Param:
    """One key of a type's YAML form: ``name``, what its value is (``kind``, for people), its ``unit``, its
    ``default`` (:data:`REQUIRED` when it must be given) and a short ``doc``."""

    name: str
    kind: str
    unit: str = ""
    default: Any = REQUIRED
    doc: str = ""

    @property
    def required(self) -> bool:
        return self.default is REQUIRED

    def describe(self) -> str:
        """``kp (gain, 1/s^2, required)`` style text."""
        extra = ", ".join(x for x in (self.kind, self.unit, "required" if self.required else
                                      f"default {self.default!r}") if x)
        return f"{self.name} ({extra})"


@dataclass(frozen=True)
class BuildContext:
    """What a task or contact reads besides its own keys: the robot, and its terms at ``q_rest`` at rest
    (``initial`` targets are the task's value there)."""

    robot: Robot
    initial: Terms


@dataclass(frozen=True)
class TargetContext:
    """What a trajectory reads besides its own keys: its size, the ``initial`` value, and the word that
    stands for it (``"initial"`` for task-space targets, ``"rest"`` for joint targets)."""

    size: int
    initial: Array
    word: str = "initial"


class Registry:
    """Classes by ``type_name``, in registration order; ``what`` names the kind in messages."""

    def __init__(self, what: str) -> None:
        self.what = what
        self._classes: dict[str, Registered] = {}

    def register(self, cls: Registered) -> Registered:
        """Add ``cls`` (usable as a class decorator); it must declare the members of the module docstring."""
        name = getattr(cls, "type_name", "")
        missing = [m for m in ("summary", "parameters", "from_spec", "to_spec") if not hasattr(cls, m)]
        if not isinstance(name, str) or not name or missing:
            raise ConfigurationError(f"a {self.what} needs a type_name and {', '.join(missing) or 'all members'}; "
                                     f"{cls.__name__} lacks them")
        if name in self._classes and self._classes[name] is not cls:
            raise ConfigurationError(f"{self.what} {name!r} is registered already (by "
                                     f"{self._classes[name].__name__})")
        self._classes[name] = cls
        return cls

    def get(self, name: object) -> Registered:
        """The class of ``name``; :class:`~wbc.errors.UnknownChoiceError` listing the valid names otherwise."""
        if isinstance(name, str) and name in self._classes:
            return self._classes[name]
        raise UnknownChoiceError(self.what, name, self._classes)

    def __contains__(self, name: object) -> bool:
        return isinstance(name, str) and name in self._classes

    def __iter__(self) -> Iterator[str]:
        return iter(self._classes)

    def names(self) -> tuple[str, ...]:
        return tuple(self._classes)

    def items(self) -> list[tuple[str, Registered]]:
        return list(self._classes.items())

    def describe(self) -> list[dict[str, Any]]:
        """Every type with its Python class (and module), summary and parameters (name, kind, unit, default),
        for ``wbc tasks``."""
        return [{"type": name, "class": cls.__name__, "module": cls.__module__, "summary": cls.summary,
                 "parameters": [{"name": p.name, "kind": p.kind, "unit": p.unit,
                                 "default": None if p.required else p.default, "required": p.required}
                                for p in cls.parameters]}
                for name, cls in self._classes.items()]


TASKS = Registry("task type")
"""motion tasks (:class:`~wbc.tasks.Task`) and force tasks (:class:`~wbc.tasks.ForceTask`): a stack level's entries"""
TRAJECTORIES = Registry("trajectory type")
CONTACTS = Registry("contact type")
JOINT_SPACES = Registry("joint_space type")
SURFACES = Registry("surface type")
"""the constraints a hybrid position/force task moves on (:mod:`wbc.surfaces`)"""


def parameter_names(cls: Registered) -> tuple[str, ...]:
    """The keys ``cls`` declares (``type`` not included)."""
    return tuple(p.name for p in cls.parameters)


def read_registered(cls: Registered, node: Node, key: str, raw: Mapping[str, object], context: object) -> Any:
    """``cls.from_spec`` on the mapping ``raw`` found under ``key`` of ``node`` (keys: ``type`` and those ``cls``
    declares); a library error it raises becomes a :class:`~wbc.spec.SpecError` at ``key``."""
    sub = Node(node.source, raw, (*node.path, key), ("type", *parameter_names(cls)))
    try:
        return cls.from_spec(sub, context)
    except SpecError:
        raise
    except WbcError as exc:
        raise node.error(key, str(exc)) from None
