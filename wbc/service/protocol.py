"""The wire protocol of ``wbc serve``, version :data:`PROTOCOL_VERSION`: messages, fields, checks.

A message is a ZeroMQ multipart message: one *header* frame, a msgpack map, then zero or more
*array* frames, each the raw bytes of a little-endian float64 vector (``'<f8'``, ``8 n`` bytes, no
header of its own). Clients are DEALER sockets, the server a ROUTER socket (the ROUTER adds and
strips the client's routing id). Every request is answered with exactly one reply.

Requests (``docs/protocol.md`` gives every field with its units and shape):

- ``step {v, op, seq, t[, wrenches]}`` + frames ``q`` (nq), ``qd`` (nv) [, ``f_ext`` (6 k)] -> ``cmd`` + frame
  ``u`` (nu), or ``error``: ``wrenches`` names k frames, ``f_ext`` holds their measured wrenches, 6 values each
  in that order (:data:`~wbc.wrenches.WRENCH_FORM`: ``f_x, f_y, f_z`` [N], ``tau_x, tau_y, tau_z`` [N m], world
  axes, about the frame's origin);
- ``hello`` -> ``welcome``; every other operation (:data:`OPERATIONS`) -> ``ack``.

This module only encodes and checks messages: which fields, which types, which sizes. What an
operation does to the controller is :mod:`wbc.service.operations`; when it happens is
:mod:`wbc.service.server`. Every check raises :class:`~wbc.errors.ProtocolError` with the code of
the reply (:data:`ERROR_CODES`) and a message naming what is wrong and what is valid.
"""

from __future__ import annotations

import math
from collections.abc import Collection, Mapping, Sequence
from typing import Any, NamedTuple

import msgpack
import numpy as np
import numpy.typing as npt

from wbc.errors import ProtocolError, ShapeError, as_array
from wbc.wrenches import WRENCH_FORM, WrenchReadings

Array = npt.NDArray[np.float64]

PROTOCOL_VERSION = 1
"""The protocol version every message carries as ``v``; a server answers other versions with ``bad_version``."""

WIRE_DTYPE = np.dtype("<f8")
"""The array frames' element type: little-endian IEEE 754 float64."""

MAX_HEADER_BYTES = 1 << 20
"""The largest header frame [bytes] (1 MiB: room for a ``load_stack``'s YAML text)."""

MAX_FRAME_BYTES = 16 << 20
"""The largest frame ZeroMQ accepts from a client [bytes] (``ZMQ_MAXMSGSIZE``; above it the peer is
disconnected, no reply possible). Anything smaller is answered."""

MAX_SEQ = (1 << 63) - 1
"""The largest ``seq`` (an int64)."""

STEP_ARRAYS = ("q", "qd", "f_ext")
"""The array frames of a ``step``, in order (``f_ext`` exactly when the header has ``wrenches``)."""

WRENCH_COMPONENTS = ("f_x", "f_y", "f_z", "tau_x", "tau_y", "tau_z")
"""The 6 values of one frame's wrench in ``f_ext``, in order: force [N], moment about the frame's origin [N m],
world axes (:mod:`wbc.wrenches`)."""

OPERATIONS = (
    "hello", "set_target", "set_gain", "set_weight", "enable", "disable", "add_contact", "remove_contact",
    "load_stack", "get_stack", "list_tasks", "status", "reset", "ping",
)
"""Every request other than ``step``."""

MUTATIONS = ("set_target", "set_gain", "set_weight", "enable", "disable", "add_contact", "remove_contact",
             "load_stack")
"""The operations that change the stack (each raises ``stack_epoch`` by one when it is applied)."""

REQUESTS = ("step", *OPERATIONS)

STATUSES = ("solved", "least_squares", "fallback", "deadline", "idle")
"""The ``status`` of a ``cmd`` (``docs/protocol.md``: ``fallback``, ``deadline`` and ``idle`` carry the
hold command ``G(q) - d M qd``)."""

ERROR_CODES: dict[str, str] = {
    "bad_message": "not a msgpack map, too large, or frames the request does not take",
    "bad_version": "'v' missing or not a protocol version this server speaks",
    "unknown_op": "'op' is not a request of the protocol",
    "bad_field": "a field is missing, unknown, or of the wrong type (wrenches: not a list of distinct strings)",
    "bad_state": "q, qd or f_ext of the wrong size or not finite, t not finite, or a wrench at a frame the robot "
                 "does not have",
    "stale_seq": "a step whose seq is not above the last step's",
    "superseded": "a step another, newer step of the same client had already overtaken",
    "stale": "a step that waited while the server was busy for longer than its budget",
    "not_driver": "a step from a client other than the one driving the robot",
    "unknown_task": "no task of that name in the stack",
    "unknown_contact": "no contact of that name",
    "bad_value": "a value the stack cannot take (gain, weight, target, contact, ...)",
    "bad_stack": "a stack that does not validate, or is for another robot",
    "internal": "the server failed (a bug): it keeps serving",
}

# the fields of each request besides v, op (and id): name -> (kind, required)
_FIELDS: dict[str, dict[str, tuple[str, bool]]] = {
    "step": {"seq": ("seq", True), "t": ("number", True), "wrenches": ("frames", False)},
    "hello": {"client": ("string", False)},
    "set_target": {"task": ("string", True), "target": ("any", True)},
    "set_gain": {"task": ("string", True), "kp": ("gain", False), "kd": ("gain", False)},
    "set_weight": {"task": ("string", True), "weight": ("number", True)},
    "enable": {"task": ("string", True)},
    "disable": {"task": ("string", True)},
    "add_contact": {"contact": ("mapping", True), "t": ("number", False), "duration": ("number", False)},
    "remove_contact": {"contact": ("string", True), "t": ("number", False), "duration": ("number", False)},
    "load_stack": {"yaml": ("string", True)},
    "get_stack": {},
    "list_tasks": {},
    "status": {},
    "reset": {},
    "ping": {},
}
_COMMON = ("v", "op", "id")
_KINDS = {"seq": f"an integer in [0, {MAX_SEQ}]", "number": "a finite number", "string": "a string",
          "gain": "a number >= 0 or a list of them", "mapping": "a map", "any": "a value", "id": "an integer",
          "frames": "a list of distinct frame names (strings)"}


class Step(NamedTuple):
    """A decoded ``step``: ``seq``, ``t`` [s], ``q`` (nq,), ``qd`` (nv,) [rad/s, m/s], and the measured wrenches:
    ``wrenches`` the k frame names of the header (``()`` without the field) and ``f_ext`` (6 k,) their values
    (:data:`WRENCH_COMPONENTS` per frame: [N], [N m], world axes, about the frame's origin), None without the frame.

    The arrays are views of the received frames (read only), copied only where a frame was not
    8-byte aligned (numpy would take other, unaligned, code paths on them)."""

    seq: int
    t: float
    q: Array
    qd: Array
    wrenches: tuple[str, ...] = ()
    f_ext: Array | None = None

    def wrench_map(self) -> dict[str, Array] | None:
        """The wrenches in the form of ``Controller.build(..., f_ext=...)``: ``{frame: (6,) view of f_ext}``, None
        when the step carries none (a frame the stack reads but the step leaves out has zero wrench)."""
        if not self.wrenches or self.f_ext is None:
            return None
        f_ext = self.f_ext
        return {name: f_ext[6 * i:6 * i + 6] for i, name in enumerate(self.wrenches)}


class Request(NamedTuple):
    """A decoded operation: its name, the client's request ``id`` (echoed in the reply, or None) and its fields."""

    op: str
    id: int | None
    args: dict[str, Any]


class Reply(NamedTuple):
    """A decoded reply (client side): the header map and the array frames."""

    header: dict[str, Any]
    arrays: list[Array]


# -- encoding -------------------------------------------------------------------------------------


def pack(header: Mapping[str, Any]) -> bytes:
    """The header frame of ``header`` (msgpack, ``bin`` for bytes, floats as float64)."""
    data: bytes = msgpack.packb(header, use_bin_type=True)
    return data


def wire(array: npt.ArrayLike) -> Array:
    """``array`` as a contiguous little-endian float64 vector, ready to be sent as a frame (no copy
    when it is one already)."""
    return np.ascontiguousarray(array, dtype=WIRE_DTYPE).reshape(-1)


def step_message(seq: int, t: float, q: npt.ArrayLike, qd: npt.ArrayLike,
                 f_ext: WrenchReadings | None = None) -> list[Any]:
    """The frames of a ``step`` request; ``f_ext`` the measured wrenches in the form of ``Controller.tick``
    (:data:`~wbc.wrenches.WRENCH_FORM`: ``{frame: (f_x, f_y, f_z [N], tau_x, tau_y, tau_z [N m])}``, world axes,
    about the frame's origin), sent as the header field ``wrenches`` (the names, in the mapping's order) and the
    frame ``f_ext`` (their 6 values each). None or ``{}``: no wrench field and no frame.

    Raises :class:`~wbc.errors.ShapeError` if ``f_ext`` is not such a mapping (a key not a string, a wrench not 6
    numbers): the values could not be told apart on the wire. Their finiteness and the frames are the server's
    checks (``bad_state``)."""
    header: dict[str, Any] = {"v": PROTOCOL_VERSION, "op": "step", "seq": seq, "t": float(t)}
    if f_ext is not None and not isinstance(f_ext, Mapping):
        raise ShapeError(f"f_ext must be {WRENCH_FORM}; got {type(f_ext).__name__} {f_ext!r:.80} (a generalized "
                         "force (nv,) is not sent: give the wrench at the frame it was measured)")
    if not f_ext:
        return [pack(header), wire(q), wire(qd)]
    names, values = [], []
    for name, value in f_ext.items():
        if not isinstance(name, str):
            raise ShapeError(f"f_ext: the keys are frame names (strings), got {name!r}; f_ext must be {WRENCH_FORM}")
        wrench = as_array(f"f_ext[{name!r}]", value, ShapeError)
        if wrench.shape != (6,):
            raise ShapeError(f"f_ext[{name!r}] must be 6 numbers (f_x, f_y, f_z [N], tau_x, tau_y, tau_z [N m], world "
                             f"axes, about the frame's origin), got shape {wrench.shape}")
        names.append(name)
        values.append(wrench)
    header["wrenches"] = names
    return [pack(header), wire(q), wire(qd), wire(np.concatenate(values))]


def request_message(op: str, request_id: int, **fields: Any) -> list[Any]:
    """The frames of an operation ``op`` (``None`` fields are left out)."""
    header = {"v": PROTOCOL_VERSION, "op": op, "id": request_id}
    header.update({k: v for k, v in fields.items() if v is not None})
    return [pack(header)]


def cmd_header(seq: int, status: str, solve_us: float, server_us: float, stack_epoch: int, tick: int,
               message: str = "") -> bytes:
    """The header of a ``cmd`` reply (the frame ``u`` follows)."""
    header: dict[str, Any] = {"v": PROTOCOL_VERSION, "op": "cmd", "seq": seq, "status": status,
                              "solve_us": solve_us, "server_us": server_us, "stack_epoch": stack_epoch, "tick": tick}
    if message:
        header["message"] = message
    return pack(header)


def error_header(error: ProtocolError, re: str | None = None) -> bytes:
    """The header of an ``error`` reply to a message that could not be read or a refused ``step``."""
    return pack({"v": PROTOCOL_VERSION, "op": "error", "re": re, "seq": error.seq, "id": error.request_id,
                 "error": error_map(error)})


def error_map(error: ProtocolError) -> dict[str, str]:
    """``{code, kind, message}`` of an error, as replies carry it."""
    return {"code": error.code, "kind": error.kind, "message": str(error)}


def ack_header(op: str, request_id: int | None, error: ProtocolError | None, effective_seq: int, stack_epoch: int,
               result: Mapping[str, Any] | None = None) -> bytes:
    """The header of an ``ack`` (``ok`` is ``error is None``)."""
    return pack({"v": PROTOCOL_VERSION, "op": "ack", "re": op, "id": request_id, "ok": error is None,
                 "error": None if error is None else error_map(error), "effective_seq": effective_seq,
                 "stack_epoch": stack_epoch, "result": {} if result is None else dict(result)})


# -- decoding -------------------------------------------------------------------------------------


def unpack_header(frame: Any) -> dict[str, Any]:
    """The header map of a frame; ``bad_message`` if it is not one msgpack map of at most
    :data:`MAX_HEADER_BYTES` bytes."""
    size = len(frame) if isinstance(frame, bytes) else memoryview(frame).nbytes
    if size > MAX_HEADER_BYTES:
        raise ProtocolError("bad_message", f"the header frame has {size} bytes; at most {MAX_HEADER_BYTES} are read")
    try:
        header = msgpack.unpackb(frame, raw=False, strict_map_key=True)
    except Exception as exc:  # msgpack raises several kinds (ExtraData, FormatError, ValueError, ...)
        raise ProtocolError("bad_message", f"the header frame is not valid msgpack ({type(exc).__name__}: "
                            f"{str(exc)[:80]}); a request is a msgpack map then raw float64 frames "
                            "(docs/protocol.md)") from None
    if not isinstance(header, dict):
        raise ProtocolError("bad_message", f"the header must be a msgpack map, got a {type(header).__name__}")
    return header


def decode_request(frames: Sequence[Any]) -> Step | Request:
    """Check and decode a request (the frames after the routing id): a :class:`Step` or a :class:`Request`."""
    if not frames:
        raise ProtocolError("bad_message", "an empty message; a request is a msgpack header frame then arrays")
    header = unpack_header(frames[0])
    size = len(header)
    if (size == 4 or (size == 5 and "wrenches" in header)) and header.get("op") == "step" \
            and header.get("v") == PROTOCOL_VERSION:
        # the per-tick message: its checks without the general path's loops (the same rules)
        seq, t = header.get("seq"), header.get("t")
        if type(seq) is int and 0 <= seq <= MAX_SEQ and type(t) is float and math.isfinite(t):
            try:
                return _step(header, frames[1:])
            except ProtocolError as exc:
                exc.seq = seq
                raise
    seq = _int_or_none(header.get("seq"))
    request_id = _int_or_none(header.get("id"))
    op = header.get("op")
    try:
        version = header.get("v")
        if version != PROTOCOL_VERSION or isinstance(version, bool):
            raise ProtocolError("bad_version", f"'v' must be {PROTOCOL_VERSION} (the protocol version this server "
                                f"speaks), got {version!r}")
        if not isinstance(op, str) or op not in _FIELDS:
            raise ProtocolError("unknown_op", f"unknown op {op!r}; valid ops are: {', '.join(REQUESTS)}")
        fields = _FIELDS[op]
        unknown = [k for k in header if k not in fields and k not in _COMMON]
        if unknown:
            raise ProtocolError("bad_field", f"unknown field {unknown[0]!r} for {op}; valid fields are: "
                                f"{', '.join((*_COMMON, *fields))}")
        for name, (kind, required) in fields.items():
            if name not in header:
                if required:
                    raise ProtocolError("bad_field", f"{op} needs the field {name!r} ({_KINDS[kind]})")
                continue
            _check_field(op, name, kind, header[name])
        if op == "step":
            if "id" in header:
                raise ProtocolError("bad_field", "a step has no 'id': its 'seq' names it")
            return _step(header, frames[1:])
        if "id" in header and request_id is None:
            raise ProtocolError("bad_field", f"'id' must be {_KINDS['id']} in [0, {MAX_SEQ}], got {header['id']!r}")
        if len(frames) > 1:
            raise ProtocolError("bad_message", f"{op} takes no array frames, got {len(frames) - 1}")
        args = {k: v for k, v in header.items() if k not in _COMMON}
        return Request(op, request_id, args)
    except ProtocolError as exc:
        exc.seq = seq if op == "step" else None
        exc.request_id = request_id if op != "step" else None
        raise


def _int_or_none(value: object) -> int | None:
    if isinstance(value, int) and not isinstance(value, bool) and 0 <= value <= MAX_SEQ:
        return value
    return None


def _check_field(op: str, name: str, kind: str, value: object) -> None:
    ok = True
    if kind == "seq":
        ok = _int_or_none(value) is not None
    elif kind == "number":
        ok = isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value)
    elif kind == "string":
        ok = isinstance(value, str)
    elif kind == "mapping":
        ok = isinstance(value, dict)
    elif kind == "frames":
        _wrench_names(value)  # its own messages (a duplicate, a name not a string)
    elif kind == "gain":
        values = value if isinstance(value, list) else [value]
        ok = bool(values) and all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in values)
    if not ok:
        code = "bad_state" if (op, name) == ("step", "t") and isinstance(value, float) else "bad_field"
        raise ProtocolError(code, f"{op}: {name!r} must be {_KINDS[kind]}, got {_describe(value)}")


def _describe(value: object) -> str:
    text = repr(value)
    return f"{type(value).__name__} {text[:60]}{'...' if len(text) > 60 else ''}"


def _wrench_names(value: object) -> tuple[str, ...]:
    """The frame names of a step's ``wrenches`` field; ``bad_field`` unless a list of distinct strings."""
    if not isinstance(value, list):
        raise ProtocolError("bad_field", f"step: 'wrenches' must be {_KINDS['frames']}, one per 6 values of the "
                            f"f_ext frame, got {_describe(value)}")
    for i, name in enumerate(value):
        if not isinstance(name, str):
            raise ProtocolError("bad_field", f"step: 'wrenches' must be {_KINDS['frames']}; entry {i} is "
                                f"{_describe(name)}")
    if len(set(value)) != len(value):
        twice = next(name for i, name in enumerate(value) if name in value[:i])
        raise ProtocolError("bad_field", f"step: 'wrenches' names the frame {twice!r} more than once; each frame at "
                            "most once (the sum of its wrenches, if several are measured there)")
    return tuple(value)


def _step(header: dict[str, Any], frames: Sequence[Any]) -> Step:
    sensed = "wrenches" in header
    names = _wrench_names(header["wrenches"]) if sensed else ()
    if len(frames) != 2 + sensed:
        if sensed:
            raise ProtocolError("bad_message", f"a step with 'wrenches' carries 3 array frames (q, qd, f_ext), got "
                                f"{len(frames)}")
        raise ProtocolError("bad_message", f"a step carries 2 array frames (q, qd), got {len(frames)}" + (
            "; a third, f_ext, needs the header field 'wrenches' naming its frames" if len(frames) == 3 else ""))
    arrays: list[Array] = []
    for name, frame in zip(STEP_ARRAYS, frames, strict=False):
        size = len(frame) if isinstance(frame, bytes) else memoryview(frame).nbytes
        if size % 8:
            raise ProtocolError("bad_state", f"{name}: a frame of {size} bytes is not float64 values "
                                "(8 bytes each, little-endian)")
        array = np.frombuffer(frame, dtype=WIRE_DTYPE)
        arrays.append(array if array.flags.aligned else array.copy())
    return Step(int(header["seq"]), float(header["t"]), arrays[0], arrays[1], names,
                arrays[2] if sensed else None)


def check_step(step: Step, nq: int, nv: int, frames: Collection[str], sensed: Sequence[str] = ()) -> None:
    """``bad_state`` unless ``q`` has ``nq`` values and ``qd`` ``nv``, every name of ``wrenches`` is one of the
    robot's ``frames`` (the message lists them, and ``sensed``, the frames the stack reads), ``f_ext`` has 6 values
    per name, and all are finite."""
    for name, array, size in (("q", step.q, nq), ("qd", step.qd, nv)):
        if array.size != size:
            raise ProtocolError("bad_state", f"{name} must have {size} float64 values ({8 * size} bytes), got "
                                f"{array.size}", seq=step.seq)
        if not np.isfinite(array).all():
            bad = np.flatnonzero(~np.isfinite(array))[:10].tolist()
            raise ProtocolError("bad_state", f"{name} must be finite; entries {bad} are NaN or inf", seq=step.seq)
    f_ext = step.f_ext
    if f_ext is None:
        return
    for frame in step.wrenches:
        if frame not in frames:
            reads = ", ".join(repr(f) for f in sensed) or "no frame"
            raise ProtocolError("bad_state", f"wrenches: frame {frame!r} not found; this stack reads the wrench at "
                                f"{reads} (the welcome's stack.sensed_frames), and a step may give one at any frame of "
                                f"the robot (robot.frames): {', '.join(repr(f) for f in frames)}", "FrameNotFound",
                                seq=step.seq)
    k = len(step.wrenches)
    if f_ext.size != 6 * k:
        raise ProtocolError("bad_state", f"f_ext must have 6 float64 values per frame of 'wrenches' ({k} frames: "
                            f"{6 * k} values, {48 * k} bytes), got {f_ext.size}", seq=step.seq)
    if not np.isfinite(f_ext).all():
        bad = [f"{step.wrenches[i // 6]!r} {WRENCH_COMPONENTS[i % 6]}"
               for i in np.flatnonzero(~np.isfinite(f_ext))[:10].tolist()]
        raise ProtocolError("bad_state", f"f_ext must be finite; NaN or inf at {', '.join(bad)}", seq=step.seq)


def decode_reply(frames: Sequence[Any]) -> Reply:
    """A reply (client side): its header map and array frames (read-only float64 views)."""
    header = unpack_header(frames[0])
    arrays = []
    for frame in frames[1:]:
        data = memoryview(frame)
        if data.nbytes % WIRE_DTYPE.itemsize:
            raise ProtocolError("bad_message", f"a reply array frame of {data.nbytes} bytes is not float64 values")
        arrays.append(np.frombuffer(data, dtype=WIRE_DTYPE))
    return Reply(header, arrays)


def plain(value: Any) -> Any:
    """``value`` with numpy scalars and arrays made plain Python (for a msgpack header)."""
    if isinstance(value, dict):
        return {str(k): plain(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [plain(v) for v in value]
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, np.generic):
        return value.item()
    return value
