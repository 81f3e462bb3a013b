"""One exception hierarchy for wbc.

Every error says what was wrong and what would be valid. Each class also
derives from the closest built-in exception (``ValueError``, ``KeyError``,
``ImportError``) so that generic handlers keep working.
"""

from __future__ import annotations

import math
from collections.abc import Iterable

import numpy as np
import numpy.typing as npt


def _choices(valid: Iterable[str]) -> str:
    return ", ".join(repr(v) for v in valid)


class WbcError(Exception):
    """Base class of every error raised by wbc."""


class ConfigurationError(WbcError, ValueError):
    """A setting (metric, solver, cascade, gain, level, ...) is not valid."""


class UnknownChoiceError(ConfigurationError):
    """A name is not among the valid choices; the message lists them."""

    def __init__(self, what: str, name: object, valid: Iterable[str]) -> None:
        self.what = what
        self.name = name
        self.valid = tuple(valid)
        super().__init__(f"unknown {what} {name!r}; valid {what}s are: {_choices(self.valid)}")


class FrameNotFound(WbcError, KeyError):
    """A frame name does not exist in the robot model; the message lists the frames."""

    def __init__(self, name: str, frames: Iterable[str]) -> None:
        self.name = name
        self.frames = tuple(frames)
        super().__init__(f"frame {name!r} not found; the robot has frames: {_choices(self.frames)}")

    def __str__(self) -> str:  # KeyError would quote the message otherwise
        return str(self.args[0])


class JointNotFound(WbcError, KeyError):
    """A joint name does not exist in the robot model; the message lists the joints."""

    def __init__(self, name: str, joints: Iterable[str]) -> None:
        self.name = name
        self.joints = tuple(joints)
        super().__init__(f"joint {name!r} not found; the robot has joints: {_choices(self.joints)}")

    def __str__(self) -> str:
        return str(self.args[0])


class RobotNotFound(WbcError, FileNotFoundError):
    """A robot name or path could not be resolved; the message lists the known robots."""


class ShapeError(ConfigurationError):
    """An array has the wrong shape (or holds NaN); the message gives the expected one."""


class RecordError(ConfigurationError):
    """A record (a run's log) cannot be used as asked: it is empty, of another robot, or has NaN rows."""


class InvalidState(WbcError, ValueError):
    """The state ``(q, qd, t)`` holds NaN or inf, or has the wrong size."""


class StateOverflow(InvalidState):
    """The state is finite but so far outside any physical range that its dynamics overflow (a diverged
    simulation, in a closed loop)."""


class MetricError(WbcError, ValueError):
    """A custom metric is not a symmetric positive-definite matrix of the right size."""


class BackendNotInstalled(WbcError, ImportError):
    """A QP backend was requested whose Python package is not installed."""


class TaskError(WbcError, ValueError):
    """A task is misconfigured (no target, wrong target shape, ...)."""


class ContactNotMade(TaskError):
    """Force control was asked to start with its frame farther from its surface than allowed; the message
    gives the distance, the bound and what to do."""


class FallbackWarning(UserWarning):
    """A tick could not be solved and the documented fallback command was returned."""


class EffortLimitWarning(UserWarning):
    """A closed loop with torque limits off commanded a joint past its URDF effort limit (once per run:
    :func:`wbc.sim.run_closed_loop`); ``torque_limits=True`` (a stack file's default) keeps ``|u|`` within it."""


class ContactGoneWarning(UserWarning):
    """A contact left the controller while contact-force tasks act on it: they are left out of the
    solve (kept in the stack) until a contact of that name is added again."""


def as_real(value: object) -> float:
    """``value`` as a float, or NaN when it is not a real number (a bool, a string, an array, an integer
    too large for a float, ...)."""
    if type(value) is float:  # the common case, first
        return value
    if isinstance(value, np.ndarray) and value.ndim == 0 and value.dtype.kind in "iuf":
        value = value.item()
    if isinstance(value, (bool, str, bytes)) or not isinstance(value, (int, float, np.integer, np.floating)):
        return math.nan
    try:
        return float(value)
    except OverflowError:
        return math.nan


def check_number(name: str, value: object, allow_zero: bool = False) -> float:
    """Return ``value`` as a finite float ``> 0`` (``>= 0`` with ``allow_zero``) or raise
    :class:`ConfigurationError` naming ``name`` and what is valid."""
    number = as_real(value)
    if not (math.isfinite(number) and (number >= 0 if allow_zero else number > 0)):
        raise ConfigurationError(f"{name} must be a finite number {'>=' if allow_zero else '>'} 0, got {value!r}")
    return number


def check_real(name: str, value: object, unit: str = "") -> float:
    """Return ``value`` as a finite float (any sign) or raise :class:`ConfigurationError` naming ``name``."""
    number = as_real(value)
    if not math.isfinite(number):
        raise ConfigurationError(f"{name} must be finite (a real number{f' of {unit}' if unit else ''}), got {value!r}")
    return number


def check_range(name: str, value: object, low: float, high: float, high_included: bool = True) -> float:
    """Return ``value`` as a float in ``[low, high]`` (``[low, high)`` without ``high_included``) or raise
    :class:`ConfigurationError`."""
    number = as_real(value)
    inside = low <= number <= high if high_included else low <= number < high
    if not (math.isfinite(number) and inside):
        bracket = "]" if high_included else ")"
        raise ConfigurationError(f"{name} must be a number in [{low:g}, {high:g}{bracket}, got {value!r}")
    return number


def check_integer(name: str, value: object, minimum: int = 0, hint: str = "") -> int:
    """Return ``value`` as an int ``>= minimum`` (not a bool) or raise :class:`ConfigurationError` (``hint``
    added to the message)."""
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < minimum:
        raise ConfigurationError(f"{name} must be an integer >= {minimum}{f' ({hint})' if hint else ''}, "
                                 f"got {value!r}")
    return int(value)


def check_choice(what: str, value: object, valid: Iterable[str]) -> str:
    """Return ``value`` when it is one of ``valid``, else raise :class:`UnknownChoiceError` listing them."""
    choices = tuple(valid)
    if not isinstance(value, str) or value not in choices:
        raise UnknownChoiceError(what, value, choices)
    return value


def as_array(name: str, value: object, error: type[WbcError]) -> npt.NDArray[np.float64]:
    """``value`` as a float array, or ``error`` naming ``name`` when it is not numbers (strings, ragged lists,
    mappings, objects)."""
    if isinstance(value, (str, bytes, dict)):
        raise error(f"{name} must be numbers, got {value!r:.80}")
    try:
        arr = np.asarray(value, dtype=float)
    except (TypeError, ValueError, OverflowError):
        raise error(f"{name} must be numbers, got {value!r:.80}") from None
    return arr


def check_vector(name: str, value: object, size: int, unit: str = "") -> npt.NDArray[np.float64]:
    """Return ``value`` as a finite float vector of length ``size`` (a copy) or raise :class:`ShapeError`."""
    arr = as_array(name, value, ShapeError)
    if arr.ndim == 0 and size == 1:
        arr = arr.reshape(1)
    what = f"{size} finite number{'s' if size != 1 else ''}{f' [{unit}]' if unit else ''}"
    if arr.shape != (size,):
        raise ShapeError(f"{name} must be {what}, got shape {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ShapeError(f"{name} must be {what}, got {arr}")
    return np.array(arr)


def check_gain(name: str, value: object, size: int) -> npt.NDArray[np.float64]:
    """Return a non-negative gain broadcast to length ``size`` (a scalar or a vector), or raise
    :class:`ConfigurationError`."""
    arr = as_array(f"gain {name}", value, ConfigurationError)
    if arr.ndim == 0:
        arr = np.full(size, float(arr))
    if arr.shape != (size,):
        raise ConfigurationError(f"gain {name} must be a scalar or have shape ({size},), got shape {arr.shape}")
    if not np.all(np.isfinite(arr)) or np.any(arr < 0):
        raise ConfigurationError(f"gain {name} must be finite and >= 0, got {arr}")
    return arr


class ServiceError(WbcError):
    """Base class of the control service's errors (:mod:`wbc.service`, ``docs/protocol.md``)."""


class ProtocolError(ServiceError, ValueError):
    """A message to the control service is not valid; ``code`` is the error code of the reply
    (``bad_message``, ``bad_field``, ``bad_state``, ...: see ``docs/protocol.md``), ``kind`` the
    name of the library error behind it, if any; ``seq`` and ``request_id`` are the message's own
    when it carried them."""

    def __init__(self, code: str, message: str, kind: str = "", seq: int | None = None,
                 request_id: int | None = None) -> None:
        self.code, self.kind, self.seq, self.request_id = code, kind or type(self).__name__, seq, request_id
        super().__init__(message)


class RemoteError(ServiceError, RuntimeError):
    """The control service answered a request with an error: ``code`` (see ``docs/protocol.md``),
    ``kind`` (the server's error class) and the server's message."""

    def __init__(self, code: str, message: str, kind: str = "") -> None:
        self.code, self.kind = code, kind
        super().__init__(f"{code}: {message}")


class ServiceTimeout(ServiceError, TimeoutError):
    """The control service did not answer in time."""
