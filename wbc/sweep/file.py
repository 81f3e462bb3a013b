"""The sweep file: a base, parameters set for every run, and axes whose every combination is one run.

::

    description: Example 2 pushed, under both cascades   # optional
    base: {experiment: push, stack: talos_balance}        # or {stack: NAME_OR_FILE}, {experiment: table1}
    set:                                                  # optional: parameters of every run
      duration: 3.0
    axes:                                                 # the grid: the last axis varies fastest
      cascade: [gauss, lexicographic]                     # a list of values
      push.direction: {from: 0, to: 315, step: 45}        # a range, 'to' included: step ...
      push.impulse: {from: 5, to: 30, num: 6}             # ... or num values (evenly spaced)
      speed:                                              # a linked axis: each value sets several parameters
        - {stack.0.hand.target.period: 8, duration: 16}
        - {stack.0.hand.target.period: 4, duration: 8}
    record: {log: false, format: npz}                     # optional: each run's full log, DIR/logs/
    engine: local                                         # optional: local | ray (the command line wins)
    workers: 2                                            # optional
    address: auto                                         # optional: a Ray cluster (engine ray)

Parameters are key paths (:mod:`wbc.sweep.params`): ``stack.0.hand.kp``, ``metric``, ``model_error``,
``seed``, ... An axis is named by its parameter, or, for a linked axis, by a name of its own. Each value
is checked here, at its line: a run parameter by its own rule; a stack value by building the base stack
with it (a value the stack refuses is an error, unless a value of another axis makes it build: such a
combination is not a mistake of the file, and the runs that make it become rows with the reason).
Errors are :class:`~wbc.spec.SpecError`\\ s naming the file, the key path and the line.
"""

from __future__ import annotations

import json
import math
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from wbc.config import load_stack
from wbc.errors import ConfigurationError
from wbc.spec import KeyPath, Node, Source, kind_text, read_file
from wbc.sweep.bases import BASE_KEYS, Base, read_base
from wbc.sweep.params import RUN_PARAMETERS, apply, check_key, locate

TOP_KEYS = ("description", "base", "set", "axes", "record", "engine", "workers", "address")
ENGINES = ("local", "ray")
LOG_FORMATS = ("npz", "csv")
RANGE_KEYS = ("from", "to", "step", "num")
MAX_AXIS_VALUES = 100_000
"""the most values one range may give (a guard against a step typo)"""


@dataclass(frozen=True)
class Axis:
    """One axis: the parameters it sets (one, or several for a linked axis), its points (one tuple of
    values per point, in the order of ``keys``) and where each point is in the file."""

    name: str
    keys: tuple[str, ...]
    points: tuple[tuple[Any, ...], ...]
    paths: tuple[KeyPath, ...]


@dataclass(frozen=True)
class Sweep:
    """A sweep file, read and checked: its base, the parameters set for every run (``fixed``, with their
    places in the file), the axes, whether to keep each run's log, and the engine settings it asks for."""

    path: Path
    source: Source
    description: str
    base: Base
    fixed: dict[str, Any]
    fixed_paths: dict[str, KeyPath]
    axes: tuple[Axis, ...]
    log: str | None
    engine: str
    workers: int | None
    address: str | None

    @property
    def name(self) -> str:
        return self.path.stem

    @property
    def columns(self) -> list[str]:
        """The parameters the axes set: the table's parameter columns, in file order."""
        return [key for axis in self.axes for key in axis.keys]

    @property
    def size(self) -> int:
        """The number of runs: the product of the axes' lengths."""
        return math.prod(len(axis.points) for axis in self.axes)


def sweeps_dir() -> Path:
    """The folder of the shipped sweep files (package data, or the repository's ``sweeps/``)."""
    packaged = Path(__file__).parents[1] / "_data" / "sweeps"
    return packaged if packaged.is_dir() else Path(__file__).resolve().parents[2] / "sweeps"


def shipped_sweeps() -> list[str]:
    return sorted(p.stem for p in sweeps_dir().glob("*.yaml"))


def sweep_path(name: str | Path) -> Path:
    """The sweep file ``name``: a path, or the name of a shipped sweep (``push_map``), also where a folder of that
    name is here (the sweep's own results, ``--out`` by default: ``wbc sweep push_map --resume`` reads it)."""
    path = Path(name)
    if not path.is_file() and not path.suffix and (sweeps_dir() / f"{path}.yaml").is_file():
        return sweeps_dir() / f"{path}.yaml"
    return path


def load_sweep(path: str | Path) -> Sweep:
    """Read and check the sweep file ``path`` (or a shipped sweep's name); raises :class:`~wbc.spec.SpecError`
    naming the line."""
    path = sweep_path(path)
    source, data = read_file(path)
    top = source.root(data, TOP_KEYS)
    description = top.string("description", "")
    base = read_base(top.child("base", BASE_KEYS))
    seen: dict[str, KeyPath] = {}
    fixed: dict[str, Any] = {}
    set_node = top.raw("set", {})
    if not isinstance(set_node, Mapping):
        raise top.error("set", f"must be a mapping of parameters (key path: value), got {kind_text(set_node)}")
    for key, value in set_node.items():
        where = ("set", str(key))
        _claim(source, seen, key, where, base)
        fixed[str(key)] = _value(source, where, str(key), value)
    axes = _axes(top, source, seen, base)
    for axis in axes:
        shown: dict[str, int] = {}
        for i, point in enumerate(axis.points):
            text = json.dumps(point, sort_keys=True, default=str)
            if text in shown:
                raise source.error(axis.paths[i], f"axis {axis.name!r} has this value twice (values {shown[text]} "
                                   f"and {i}, counting from 0): each run would be done twice")
            shown[text] = i
    _check_stack_values(source, base, fixed, {k: seen[k] for k in fixed}, axes)
    record = top.child("record", ("log", "format"), {})
    log = record.choice("format", LOG_FORMATS, "npz") if record.boolean("log", False) else None
    engine = top.choice("engine", ENGINES, "local", what="engine")
    workers = top.integer("workers", minimum=1) if top.has("workers") else None
    address = top.string("address") if top.has("address") else None
    return Sweep(Path(path), source, description, base, fixed, {k: seen[k] for k in fixed}, axes, log, engine,
                 workers, address)


def _claim(source: Source, seen: dict[str, KeyPath], key: object, where: KeyPath, base: Base) -> None:
    """Check that ``key`` is a parameter (and, for a stack key, that its path exists in the base stack) that
    nothing else in the file sets."""
    try:
        name = check_key(key)
        if name not in RUN_PARAMETERS:
            locate(base.stack, name)
    except ConfigurationError as exc:
        raise source.error(where, str(exc)) from None
    if name in seen:
        raise source.error(where, f"{name!r} is set twice: here and at line {source.lines.get(seen[name], '?')}")
    seen[name] = where


def _value(source: Source, where: KeyPath, key: str, value: object) -> Any:
    """``value`` checked for run parameter ``key`` (stack values are checked by building the stack)."""
    parameter = RUN_PARAMETERS.get(key)
    if parameter is None:
        return value
    try:
        return parameter.check(value)
    except ConfigurationError as exc:
        raise source.error(where, str(exc)) from None


def _axes(top: Node, source: Source, seen: dict[str, KeyPath], base: Base) -> tuple[Axis, ...]:
    spec = top.raw("axes", required=True)
    if not isinstance(spec, Mapping) or not spec:
        raise top.error("axes", "must be a non-empty mapping: each axis a parameter and its values (a list or a "
                        f"range {{from, to, step | num}}), got {kind_text(spec)}")
    axes = []
    for name, values in spec.items():
        where: KeyPath = ("axes", str(name))
        if isinstance(values, Mapping):
            _claim(source, seen, name, where, base)
            numbers = _range(source, where, values)
            axes.append(Axis(str(name), (str(name),), tuple((_value(source, where, str(name), v),)
                                                              for v in numbers), tuple(where for _ in numbers)))
            continue
        if not isinstance(values, list) or not values:
            raise source.error(where, "an axis must be a non-empty list of values or a range {from, to, step | num}, "
                               f"got {kind_text(values)}")
        try:
            check_key(name)
            linked = False
        except ConfigurationError:
            linked = all(isinstance(v, Mapping) for v in values)
        if not linked:
            _claim(source, seen, name, where, base)
            axes.append(Axis(str(name), (str(name),),
                             tuple((_value(source, (*where, i), str(name), v),) for i, v in enumerate(values)),
                             tuple((*where, i) for i in range(len(values)))))
            continue
        keys = [str(k) for k in values[0]]
        if not keys:
            raise source.error((*where, 0), "a linked axis' value must set at least one parameter")
        for i, value in enumerate(values):
            if [str(k) for k in value] != keys:
                raise source.error((*where, i), f"every value of linked axis {name!r} must set the same parameters, "
                                   f"in the same order: {', '.join(keys)}")
        for key in keys:
            _claim(source, seen, key, (*where, 0, key), base)
        points = tuple(tuple(_value(source, (*where, i, k), k, v[k]) for k in keys) for i, v in enumerate(values))
        axes.append(Axis(str(name), tuple(keys), points, tuple((*where, i) for i in range(len(values)))))
    return tuple(axes)


def _range(source: Source, where: KeyPath, spec: Mapping[str, Any]) -> list[float | int]:
    """The values of ``{from, to, step}`` (``to`` included when the steps land on it) or ``{from, to, num}``
    (``num`` evenly spaced values); integers for integer ``from`` and ``step`` (``step`` 1 when both ends
    are integers and neither ``step`` nor ``num`` is given)."""
    node = Node(source, spec, where, RANGE_KEYS)
    low, high = node.number("from"), node.number("to")
    if high < low:
        raise node.error("to", f"a range must have to >= from, got from {low:g}, to {high:g}")
    integers = all(isinstance(node.raw(k), int) and not isinstance(node.raw(k), bool) for k in ("from", "to"))
    if node.has("step") == node.has("num") and not (integers and not node.has("num")):
        raise source.error(where, "a range needs exactly one of 'step' (the spacing) and 'num' (how many values)")
    if node.has("num"):
        num = node.integer("num", minimum=1)
        if num == 1 and high != low:
            raise node.error("num", "a range of 1 value needs from == to; use a list for a single value")
        if num > MAX_AXIS_VALUES:
            raise node.error("num", f"a range may have at most {MAX_AXIS_VALUES} values, got {num}")
        return [_tidy(float(v)) for v in np.linspace(low, high, num)]
    step = node.number("step", positive=True) if node.has("step") else 1
    count = math.floor((high - low) / step * (1 + 1e-12) + 1e-9) + 1
    if count > MAX_AXIS_VALUES:
        raise node.error("step", f"this range has {count} values; at most {MAX_AXIS_VALUES} are allowed")
    if integers and float(step).is_integer():
        return [int(low) + i * int(step) for i in range(count)]
    return [_tidy(low + i * step) for i in range(count)]


def _tidy(value: float) -> float:
    """``value`` rounded to 12 significant digits (``0.1 * 3`` is ``0.3``, not ``0.30000000000000004``)."""
    return float(f"{value:.12g}")


def _check_stack_values(source: Source, base: Base, fixed: dict[str, Any], fixed_paths: dict[str, KeyPath],
                        axes: tuple[Axis, ...]) -> None:
    """Build the base stack with the fixed stack values, and with each axis point on top of them. A value
    that does not build is an error at its line, unless a value of another axis makes it build: then it
    is a combination that fails (its runs will say why), not a mistake in the file."""
    stack_fixed = {k: v for k, v in fixed.items() if k not in RUN_PARAMETERS}
    choices = [[({k: v for k, v in zip(axis.keys, point, strict=True) if k not in RUN_PARAMETERS}, where)
                for point, where in zip(axis.points, axis.paths, strict=True)] for axis in axes]
    choices = [axis for axis in choices if axis[0][0]]  # the axes that set stack keys
    tried: dict[str, str | None] = {}

    def problem(values: dict[str, Any]) -> str | None:
        """Why the base stack with ``values`` does not build (None: it builds)."""
        signature = json.dumps(values, sort_keys=True, default=str)
        if signature not in tried:
            try:
                load_stack(apply(base.stack, values))
                tried[signature] = None
            except ConfigurationError as exc:
                tried[signature] = str(exc).removeprefix("<dict>: ")
        return tried[signature]

    def rescued(values: dict[str, Any], skip: int | None = None) -> bool:
        return any(problem({**values, **other}) is None for i, axis in enumerate(choices) if i != skip
                   for other, _ in axis)

    if stack_fixed and problem(stack_fixed) and not rescued(stack_fixed):
        culprit = next((k for k in stack_fixed if problem({k: stack_fixed[k]})), None)
        where = fixed_paths[culprit] if culprit else ("set",)
        raise source.error(where, f"the base stack with these values does not build: {problem(stack_fixed)}")
    for i, axis in enumerate(choices):
        for values, where in axis:
            reason = problem({**stack_fixed, **values})
            if reason and not rescued({**stack_fixed, **values}, skip=i):
                shown = ", ".join(f"{k} = {v!r}" for k, v in values.items())
                raise source.error(where, f"the base stack with {shown} does not build: {reason}")
