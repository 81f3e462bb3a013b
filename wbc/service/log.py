"""The session log of ``wbc serve --log FILE`` and its replay, ``wbc replay FILE``.

The log is a stream of msgpack maps. The first, ``{"log": "wbc-service", ...}``, holds the format,
the protocol version and the YAML text of the stack the server started with (and the folder its
relative paths resolve against), proxsuite's build and the path of the fixed base's direct tick (``"numba
<version>"`` or ``"numpy"``, :func:`wbc.qp.direct.tick_path`): a replay of a fixed base's session on another
says its answers may differ in the last bits (a floating base or a muscle robot has no direct tick). Then one
record per message the server acted on, in the order it acted, each with ``"k"`` its kind:

- ``step``: ``seq``, ``t``, ``q``, ``qd`` (raw float64 bytes), ``wrenches`` (the frame names of the measured
  wrenches, or None when the step carried none) and ``f_ext`` (their raw float64 bytes, 6 per name: [N], [N m]),
  the client, and ``action``:
  ``tick`` (the stack computed the reply: ``u`` as sent, ``status``, ``ctrl_status`` the
  controller's own, ``late`` when the server replaced a command that missed its budget by the hold
  command, ``solve_us``, ``server_us``, ``stack_epoch``, ``tick``), ``hold`` (idle: the hold command
  ``u``) or ``refused`` (``error``: no controller state was touched);
- ``op``: the operation as applied (its fields, and the ``t`` the server filled in), ``outcome``
  ``applied`` / ``rejected`` / ``query``, the ``error`` if any, ``effective_seq``, ``stack_epoch``;
- ``event``: ``watchdog`` (idle), ``reset``, ``bad`` (an unreadable message: its size and error), ``stop``.

:func:`replay` rebuilds the controller from the logged text and feeds it the logged states and
operations in the same order: every logged command must come out equal bit for bit. Timing
decisions (a late tick, a tick the controller's budget cut short, the watchdog) are inputs, read from
the log: such a tick is replayed as the hold command it was answered with, without a solve.
"""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO, Any

import msgpack
import numpy as np
import numpy.typing as npt

from wbc.errors import ConfigurationError, ProtocolError, WbcError
from wbc.qp.backends import proxsuite_build
from wbc.qp.direct import tick_path
from wbc.service.operations import Session
from wbc.service.protocol import MUTATIONS, PROTOCOL_VERSION, WIRE_DTYPE

Array = npt.NDArray[np.float64]

LOG_MAGIC = "wbc-service"
LOG_FORMAT = 1


class LogWriter:
    """Append records to a session log (buffered; :meth:`flush` writes them out). Write a record
    after the reply it describes has been sent: the log never delays a reply."""

    def __init__(self, path: str | Path, session: Session, options: dict[str, Any]) -> None:
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._file: IO[bytes] = open(self.path, "wb", buffering=1 << 16)  # noqa: SIM115 -- closed by close()
        self._packer = msgpack.Packer(use_bin_type=True)
        from wbc import __version__

        self.write({"log": LOG_MAGIC, "format": LOG_FORMAT, "protocol": PROTOCOL_VERSION, "wbc": __version__,
                    "proxsuite": proxsuite_build(), "direct_tick": tick_path(),
                    "stack": {"yaml": session.text, "source": session.source,
                              "base": None if session.base is None else str(session.base)},
                    "options": options})
        self.flush()

    def write(self, record: dict[str, Any]) -> None:
        self._file.write(self._packer.pack(record))

    def flush(self) -> None:
        self._file.flush()

    def close(self) -> None:
        if not self._file.closed:
            self._file.flush()
            self._file.close()


def read_log(path: str | Path) -> tuple[dict[str, Any], Iterator[dict[str, Any]]]:
    """The header and an iterator over the records of a session log; :class:`ConfigurationError` if
    the file is not one."""
    file = Path(path)
    if not file.is_file():
        raise ConfigurationError(f"{file}: no such log file (wbc serve --log FILE writes one)")
    handle = open(file, "rb")  # noqa: SIM115 -- closed when the iterator ends
    unpacker = msgpack.Unpacker(handle, raw=False, max_buffer_size=64 << 20)
    try:
        header = next(unpacker)
    except (StopIteration, ValueError, msgpack.UnpackException) as exc:
        handle.close()
        raise ConfigurationError(f"{file}: not a wbc service log ({type(exc).__name__})") from None
    if not isinstance(header, dict) or header.get("log") != LOG_MAGIC:
        handle.close()
        raise ConfigurationError(f"{file}: not a wbc service log (its first record is not a {LOG_MAGIC!r} header)")
    if header.get("format") != LOG_FORMAT:
        handle.close()
        raise ConfigurationError(f"{file}: log format {header.get('format')!r}; this wbc reads format {LOG_FORMAT}")

    def records() -> Iterator[dict[str, Any]]:
        try:
            yield from unpacker
        except (ValueError, msgpack.UnpackException):
            yield {"k": "truncated"}  # a server killed mid-write: the rest is lost
        finally:
            handle.close()

    return header, records()


def vector(data: bytes | None) -> Array | None:
    """A logged float64 vector."""
    return None if data is None else np.frombuffer(data, dtype=WIRE_DTYPE)


def logged_wrenches(record: dict[str, Any]) -> dict[str, Array] | None:
    """The measured wrenches of a logged step, ``{frame: (f_x, f_y, f_z [N], tau_x, tau_y, tau_z [N m])}`` (as the
    server passed them to the controller), None if it carried none; :class:`ConfigurationError` if the names and
    values do not match (a damaged log, or one of a draft protocol whose ``f_ext`` was a generalized force)."""
    names, f_ext = record.get("wrenches"), vector(record.get("f_ext"))
    if f_ext is None and names is None:
        return None
    if f_ext is None or not isinstance(names, list) or f_ext.size != 6 * len(names):
        raise ConfigurationError(f"the log's step {record.get('seq')} has wrenches {names!r} and "
                                 f"{None if f_ext is None else f_ext.size} f_ext values; a logged step has 6 values "
                                 "per frame name: the log is damaged, or from a draft of the protocol")
    return {str(name): f_ext[6 * i:6 * i + 6] for i, name in enumerate(names)} or None


@dataclass
class Mismatch:
    """A logged reply the replay did not reproduce: where, and how far apart [N m]."""

    seq: int | None
    what: str
    detail: str


@dataclass
class ReplayReport:
    """What a replay compared: ticks, hold commands and operations, and every mismatch."""

    ticks: int = 0
    holds: int = 0
    operations: int = 0
    refused: int = 0
    late: int = 0
    truncated: bool = False
    mismatches: list[Mismatch] = field(default_factory=list)
    largest_difference: float = 0.0
    """the largest ``|u_replayed - u_logged|`` over every compared command [N m]"""
    note: str = ""

    @property
    def equal(self) -> bool:
        return not self.mismatches

    def summary(self) -> str:
        lines = [f"{self.ticks} ticks, {self.holds} hold commands, {self.operations} operations replayed "
                 f"({self.refused} refused steps, {self.late} late ticks answered by the hold command)"]
        if self.truncated:
            lines.append("the log ends in a truncated record (the server was killed): replayed up to it")
        if self.note:
            lines.append(self.note)
        if self.equal:
            lines.append("every command equal bit for bit")
        else:
            lines.append(f"{len(self.mismatches)} mismatch(es); largest |du| {self.largest_difference:.3g} N m:")
            lines += [f"  seq {m.seq}: {m.what}: {m.detail}" for m in self.mismatches[:20]]
        return "\n".join(lines)


def replay(path: str | Path) -> ReplayReport:
    """Rerun a logged session offline and compare every command with the logged one, bit for bit."""
    header, records = read_log(path)
    stack = header["stack"]
    base = None if stack.get("base") is None else Path(stack["base"])
    try:
        session = Session(stack["yaml"], stack.get("source", "<log>"), base, timed=False)
    except WbcError as exc:
        raise ConfigurationError(f"{path}: the logged stack does not build here: {exc}") from None
    report = ReplayReport()
    logged_build = header.get("proxsuite") or ""
    for record in records:
        kind = record.get("k")
        if kind == "truncated":
            report.truncated = True
        elif kind == "step":
            _replay_step(session, record, report)
        elif kind == "op":
            _replay_op(session, record, report)
    notes = []
    if logged_build and proxsuite_build() and logged_build != proxsuite_build():
        notes.append(f"the session ran with {logged_build}, this replay with {proxsuite_build()}: their answers "
                     "differ in the last bits (wbc.qp.backends.use_portable_proxsuite)")
    logged_path = header.get("direct_tick")
    # (a session's robot does not change, load_stack keeps it: so does whether it has a direct tick)
    if session.ctrl.has_direct_tick and logged_path is not None and logged_path != tick_path():
        notes.append(f"the session's fixed-base direct tick ran on {logged_path}, this replay's on {tick_path()}: "
                     "a fixed base's commands may differ in the last bits (WBC_NUMBA=0 replays on numpy; numba "
                     "compiles it, wbc.qp.compiled)")
    report.note = "\n".join(notes)
    return report


def _replay_step(session: Session, record: dict[str, Any], report: ReplayReport) -> None:
    action, seq = record.get("action"), record.get("seq")
    if action == "refused":
        report.refused += 1
        return
    q, qd = vector(record.get("q")), vector(record.get("qd"))
    if q is None or qd is None:
        raise ConfigurationError(f"the log's step {seq} has no state: the log is damaged")
    logged = vector(record.get("u"))
    if action == "hold":
        report.holds += 1
        u = session.hold(q, qd)
    elif record.get("ctrl_status") == "deadline":  # the controller's budget ran out: a timing input, as late is
        report.ticks += 1
        report.late += 1
        u = session.hold(q, qd)
    else:
        report.ticks += 1
        outcome = session.tick(q, qd, float(record["t"]), logged_wrenches(record))
        if outcome.status != record.get("ctrl_status"):
            report.mismatches.append(Mismatch(seq, "status", f"replayed {outcome.status}, logged "
                                              f"{record.get('ctrl_status')}"))
        u = outcome.u
        if record.get("late"):
            report.late += 1
            u = session.hold(q, qd)
    _compare(report, seq, u, logged)


def _compare(report: ReplayReport, seq: int | None, u: Array, logged: Array | None) -> None:
    if logged is None or logged.shape != u.shape:
        report.mismatches.append(Mismatch(seq, "u", f"logged shape {None if logged is None else logged.shape}, "
                                          f"replayed {u.shape}"))
        return
    if u.tobytes() != logged.tobytes():
        gap = float(np.max(np.abs(u - logged)))
        report.largest_difference = max(report.largest_difference, gap)
        report.mismatches.append(Mismatch(seq, "u", f"max |du| = {gap:.3g} N m"))


def _replay_op(session: Session, record: dict[str, Any], report: ReplayReport) -> None:
    op, outcome = record.get("op"), record.get("outcome")
    if op not in MUTATIONS or outcome not in ("applied", "rejected"):
        return
    report.operations += 1
    args = record.get("args", {})
    try:
        session.apply(str(op), dict(args))
        replayed, error = "applied", ""
    except ProtocolError as exc:
        replayed, error = "rejected", str(exc)
    if replayed != outcome:
        report.mismatches.append(Mismatch(record.get("effective_seq"), f"operation {op}",
                                          f"logged {outcome}, replayed {replayed} {error}".strip()))
    elif session.epoch != record.get("stack_epoch"):
        report.mismatches.append(Mismatch(record.get("effective_seq"), f"operation {op}",
                                          f"stack epoch {session.epoch}, logged {record.get('stack_epoch')}"))
