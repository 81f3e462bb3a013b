"""The one reader of wbc's YAML files (stacks, robots, experiment configurations): line-numbered errors.

:func:`read_file` parses a file (:func:`read_text` a text) with PyYAML's safe loader and records the line
of every key and list item; :class:`Node` is a mapping being read, with typed getters that raise
:class:`SpecError` naming the file, the key path, the line and what would be valid, and a check that no
unknown key is present.
Nothing here knows about robots or tasks: the domain classes declare their keys and read themselves
through a :class:`Node` (see :mod:`wbc.registry`).
"""

from __future__ import annotations

import math
import re
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt
import yaml

from wbc.errors import ConfigurationError, as_real

Array = npt.NDArray[np.float64]
KeyPath = tuple[str | int, ...]


class SpecError(ConfigurationError):
    """A file (or mapping) is not valid; the message names the source, the key path, the line and the fix."""

    def __init__(self, source: str, path: KeyPath, line: int | None, message: str) -> None:
        self.source, self.path, self.line = source, path, line
        at = f" (line {line})" if line is not None else ""
        where = f"{source}: {path_text(path)}{at}" if path else f"{source}{at}"
        super().__init__(f"{where}: {message}")


def path_text(path: KeyPath) -> str:
    """``("stack", 0, 1, "kp")`` as ``stack[0][1].kp``."""
    out = ""
    for part in path:
        out += f"[{part}]" if isinstance(part, int) else (f".{part}" if out else str(part))
    return out


class _Loader(yaml.SafeLoader):
    """PyYAML's safe loader, reading ``1e-4`` as a number as YAML 1.2 does (YAML 1.1 wants ``1.0e-4``)."""


_Loader.add_implicit_resolver(
    "tag:yaml.org,2002:float", re.compile(r"^[-+]?[0-9][0-9_]*(?:\.[0-9_]*)?[eE][-+]?[0-9]+$"), list("-+0123456789")
)


class _DuplicateKey(Exception):
    def __init__(self, path: KeyPath, line: int) -> None:
        self.path, self.line = path, line


def _line_map(text: str) -> dict[KeyPath, int]:
    """Line (1-based) of every key and list item, by key path; rejects duplicate keys."""
    lines: dict[KeyPath, int] = {}

    def walk(node: yaml.Node, path: KeyPath) -> None:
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


@dataclass(frozen=True)
class Source:
    """Where a specification comes from: its name for messages, the folder relative paths start from, and
    the line of every key path."""

    name: str
    base: Path
    lines: dict[KeyPath, int] = field(default_factory=dict)

    def error(self, path: KeyPath, message: str) -> SpecError:
        """A :class:`SpecError` at ``path``, with the line of the deepest part of it that has one."""
        line = None
        for k in range(len(path), -1, -1):
            line = self.lines.get(path[:k])
            if line is not None:
                break
        return SpecError(self.name, path, line, message)

    def root(self, data: object, allowed: Sequence[str]) -> Node:
        """The top-level mapping ``data`` of this source, with its ``allowed`` keys."""
        return Node(self, data, (), allowed)


def read_file(path: str | Path) -> tuple[Source, Any]:
    """Parse the YAML file ``path``: its :class:`Source` and its data. Raises :class:`SpecError` for a missing
    file, invalid YAML (with the line) or a duplicate key."""
    path = Path(path)
    if not path.is_file():
        raise SpecError(str(path), (), None, "no such file")
    try:
        text = path.read_text()
    except (OSError, UnicodeDecodeError) as exc:
        raise SpecError(str(path), (), None, f"cannot be read as text: {exc}") from None
    return read_text(text, str(path), path.parent)


def read_text(text: str, name: str, base: Path) -> tuple[Source, Any]:
    """Parse YAML ``text`` (a file's, or one sent over a socket) as :func:`read_file` does: its :class:`Source`,
    named ``name`` in messages with relative paths resolved against ``base``, and its data."""
    try:
        lines = _line_map(text)
        data = yaml.load(text, Loader=_Loader)  # a SafeLoader
    except _DuplicateKey as dup:
        raise SpecError(name, dup.path, dup.line, f"duplicate key {dup.path[-1]!r}") from None
    except yaml.reader.ReaderError as exc:  # a character YAML does not allow
        line = text[: exc.position].count("\n") + 1
        raise SpecError(name, (), line, f"not valid YAML: character #x{exc.character:04x} is not allowed "
                                        "(a control character)") from None
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        at: int | None = mark.line + 1 if mark is not None else None
        problem = getattr(exc, "problem", None) or " ".join(str(exc).split())
        context, context_mark = getattr(exc, "context", None), getattr(exc, "context_mark", None)
        if context and context_mark is not None:
            problem += f" ({context} that starts on line {context_mark.line + 1})"
        raise SpecError(name, (), at, f"not valid YAML: {problem}") from None
    return Source(name, base, lines), data


def keys_text(keys: Sequence[str]) -> str:
    return ", ".join(repr(k) for k in keys)


def kind_text(value: object) -> str:
    """A short description of ``value`` for messages."""
    if isinstance(value, (list, dict)):
        return f"a {type(value).__name__} ({value!r:.60})"
    return f"{value!r:.80}"


def is_number(value: object) -> bool:
    """A finite real number (not a bool, not a string, not an integer too large for a float)."""
    return math.isfinite(as_real(value)) and not isinstance(value, np.ndarray)


class Node:
    """A mapping being read at ``path`` of ``source``: typed getters, and no key outside ``allowed``."""

    def __init__(self, source: Source, value: object, path: KeyPath, allowed: Sequence[str]) -> None:
        if not isinstance(value, Mapping):
            raise source.error(path, f"must be a mapping with keys {keys_text(allowed)}, got {kind_text(value)}")
        self.source, self.data, self.path, self.allowed = source, dict(value), path, tuple(allowed)
        unknown = [k for k in self.data if k not in self.allowed]
        if unknown:
            raise source.error((*path, str(unknown[0])),
                               f"unknown key {unknown[0]!r}; valid keys are {keys_text(self.allowed)}")

    def has(self, key: str) -> bool:
        return key in self.data

    def raw(self, key: str, default: object = None, required: bool = False) -> Any:
        if key not in self.data:
            if required:
                raise self.source.error(self.path, f"missing key {key!r}")
            return default
        return self.data[key]

    def error(self, key: str | int, message: str) -> SpecError:
        return self.source.error((*self.path, key), message)

    def child(self, key: str, allowed: Sequence[str], default: object = None) -> Node:
        """The mapping under ``key`` (``default`` when absent), as a :class:`Node` with ``allowed`` keys."""
        return Node(self.source, self.raw(key, default, required=default is None), (*self.path, key), allowed)

    def items(self, key: str, required: bool = False, non_empty: bool = False,
              what: str = "list") -> list[tuple[KeyPath, Any]]:
        """The list under ``key`` as ``(key path, item)`` pairs (``[]`` when absent and not ``required``);
        ``what`` describes the list in the error."""
        value = self.raw(key, [], required)
        if not isinstance(value, list) or (non_empty and not value):
            raise self.error(key, f"must be a{' non-empty' if non_empty else ''} {what}, got {kind_text(value)}")
        return [((*self.path, key, i), item) for i, item in enumerate(value)]

    def string(self, key: str, default: str | None = None, required: bool = False) -> str:
        value = self.raw(key, default, required or default is None)
        if not isinstance(value, str):
            raise self.error(key, f"must be a string, got {kind_text(value)}")
        return value

    def choice(self, key: str, valid: Sequence[str], default: str | None = None, what: str | None = None) -> str:
        value = self.raw(key, default, required=default is None)
        if not isinstance(value, str) or value not in valid:
            raise self.error(key, f"unknown {what or key} {kind_text(value)}; valid choices are {keys_text(valid)}")
        return value

    def number(self, key: str, default: float | None = None, positive: bool = False,
               nonnegative: bool = False) -> float:
        value = self.raw(key, default, required=default is None)
        if not is_number(value):
            raise self.error(key, f"must be a finite number, got {kind_text(value)}")
        number = float(value)
        if positive and number <= 0:
            raise self.error(key, f"must be > 0, got {value}")
        if nonnegative and number < 0:
            raise self.error(key, f"must be >= 0, got {value}")
        return number

    def integer(self, key: str, default: int | None = None, minimum: int = 0) -> int:
        value = self.raw(key, default, required=default is None)
        if isinstance(value, bool) or not isinstance(value, int) or value < minimum:
            raise self.error(key, f"must be a whole number >= {minimum}, got {kind_text(value)}")
        return value

    def boolean(self, key: str, default: bool) -> bool:
        value = self.raw(key, default)
        if not isinstance(value, bool):
            raise self.error(key, f"must be true or false, got {kind_text(value)}")
        return value

    def gain(self, key: str, size: int) -> float | list[float]:
        """A gain: one number, or a list of ``size`` numbers, each finite and ``>= 0``."""
        value = self.raw(key, required=True)
        values = value if isinstance(value, list) else [value]
        if isinstance(value, list) and len(value) != size:
            raise self.error(key, f"must be a number or a list of {size} numbers, got {len(value)} numbers")
        for v in values:
            if not is_number(v) or float(v) < 0:
                raise self.error(key, f"gains must be finite numbers >= 0, got {kind_text(v)}")
        return [float(v) for v in values] if isinstance(value, list) else float(value)

    def vector(self, key: str, size: int | None, value: object = None) -> Array:
        """A list of finite numbers (``size`` of them unless None); ``value`` in place of the key's own."""
        value = self.raw(key, required=True) if value is None else value
        if not isinstance(value, list) or not all(is_number(v) for v in value):
            raise self.error(key, f"must be a list of finite numbers, got {kind_text(value)}")
        if size is not None and len(value) != size:
            raise self.error(key, f"must have {size} values, got {len(value)}")
        return np.array([float(v) for v in value], dtype=float)

    def strings(self, key: str, unique: bool = True) -> list[str] | None:
        """A non-empty list of names (None when absent); with ``unique``, no name twice."""
        value = self.raw(key)
        if value is None:
            return None
        if not isinstance(value, list) or not value or not all(isinstance(v, str) for v in value):
            raise self.error(key, f"must be a non-empty list of names, got {kind_text(value)}")
        if unique:
            twice = sorted({v for v in value if value.count(v) > 1})
            if twice:
                raise self.error(key, f"lists {keys_text(twice)} more than once; name each once")
        return list(value)
