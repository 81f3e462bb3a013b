"""``wbc serve``: one thread around the tick, a ZeroMQ ROUTER socket, the client's clock driving it.

The loop waits for the ROUTER socket with a timeout (the telemetry and watchdog deadlines, never a
sleep), takes every waiting message off the socket, answers each, then does its housekeeping
(telemetry, log flush) while the client is busy with its reply.

**Who drives.** The first ``step`` after the server starts or after a ``reset`` makes its client
the *driver*; steps from any other client are refused (``not_driver``) until a ``reset``. Other
clients may send operations (an operator retargeting tasks) at any time.

**Freshness.** A reply is never computed for a stale state:

- a step that a newer step of the same client has overtaken in the queue is refused (``superseded``);
- a step that was waiting while the server was busy for longer than its *budget* (``--deadline-us``,
  else the stack's period ``1 / rate``), e.g. during a ``load_stack`` or a late tick, is refused
  (``stale``): the client sends a fresh state.

**Time budget.** A tick whose reply is not ready within the budget (from the moment the server
took the step off the socket) is a *deadline miss*, counted in ``status`` and telemetry. With
``--deadline-us`` the controller keeps that budget itself (``Controller.deadline``, counted from the
same moment: a tick that runs out of it returns the fallback command with status ``deadline``), and
a reply that is late all the same (the controller checks its clock between the steps of a solve) is
answered with the hold command and status ``deadline`` instead of the late command.

**Watchdog.** With no step from the driver for ``--watchdog-ms`` (the time the server itself spends
on operations does not count) the server goes *idle*: the stack
stops (no task continues on stale commands), ``status`` and telemetry say ``idle`` with the time it
tripped, and every step is answered, until a ``reset``, with status ``idle`` and the hold command
``G(q) - d M qd``: gravity compensation and inertia-scaled joint damping within the torque limits
(:meth:`wbc.Controller.fallback_command`), for the state of that step.

**Operations** are applied between two ticks, in the order they arrive, and their ack carries
``effective_seq``: the commands with ``seq >= effective_seq`` were computed with the operation
applied, those below it without.

A client that vanishes wedges nothing: replies are sent without blocking and ZeroMQ drops those
whose client is gone. Nothing is written to the log before the reply it describes is sent.
"""

from __future__ import annotations

import contextlib
import enum
import math
import select
import signal
import sys
import time
import traceback
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt
import zmq

from wbc.errors import ConfigurationError, ProtocolError
from wbc.qp.backends import proxsuite_build
from wbc.qp.direct import tick_path
from wbc.service.log import LogWriter
from wbc.service.operations import Session
from wbc.service.protocol import (
    ERROR_CODES,
    MAX_FRAME_BYTES,
    OPERATIONS,
    PROTOCOL_VERSION,
    STATUSES,
    Request,
    Step,
    ack_header,
    check_step,
    cmd_header,
    decode_request,
    error_header,
    pack,
    plain,
    wire,
)
from wbc.service.security import CurveServerKeys, ZapHandler, check_bind, make_curve_server

Array = npt.NDArray[np.float64]

DEFAULT_BIND = "tcp://127.0.0.1:5555"
DEFAULT_WATCHDOG_MS = 100.0
DEFAULT_TELEMETRY_HZ = 50.0
TELEMETRY_TOPIC = b"telemetry"
MAX_POLL_S = 0.05
"""The longest poll [s]: how soon :meth:`Server.stop` (or a signal) is noticed."""
MAX_BATCH = 256
"""The most messages taken off the socket at once."""
WINDOW = 1000
"""Ticks over which telemetry and ``status`` give the time percentiles."""
LOG_FLUSH_S = 0.2


class State(enum.Enum):
    """What the server is doing: ``ready`` (no driver: the next step takes the robot), ``running``
    (a driver steps), ``idle`` (the watchdog tripped: hold commands until a ``reset``)."""

    READY = "ready"
    RUNNING = "running"
    IDLE = "idle"


class _Window:
    """The last :data:`WINDOW` values of a time [µs], in a preallocated ring."""

    def __init__(self) -> None:
        self.values = np.zeros(WINDOW)
        self.count = 0

    def add(self, value: float) -> None:
        self.values[self.count % WINDOW] = value
        self.count += 1

    def summary(self) -> dict[str, float | None]:
        """``{p50, p99, max}`` [µs] over the window (``None`` before the first value)."""
        n = min(self.count, WINDOW)
        if n == 0:
            return {"p50": None, "p99": None, "max": None}
        p50, p99 = np.percentile(self.values[:n], (50, 99))
        return {"p50": float(p50), "p99": float(p99), "max": float(np.max(self.values[:n]))}


class Server:
    """The control service around ``session``.

    Parameters
    ----------
    session:
        The controller and its stack (:class:`~wbc.service.operations.Session`).
    bind:
        The endpoint of the ROUTER socket: ``tcp://127.0.0.1:PORT`` (``*`` for any free port: see
        :attr:`endpoint`) or ``ipc://PATH``; others need ``allow_remote`` and ``curve``.
    telemetry:
        The endpoint of a PUB socket for telemetry at ``telemetry_hz`` [Hz, 1-100], or None.
    deadline_us:
        The per-tick budget [µs]: a reply not ready within it is answered with the hold command and
        status ``deadline``. None: the stack file's ``deadline_us`` if it has one, else the budget for
        counting misses and stale steps is the stack's period, and late commands are sent (and counted).
    watchdog_ms:
        Idle after this long [ms] without a step from the driver.
    log:
        A file to log every state in and every command and operation out (:mod:`wbc.service.log`).
    allow_remote, curve:
        Allow a non-loopback bind; it needs CURVE keys (:class:`~wbc.service.security.CurveServerKeys`).
    """

    def __init__(
        self,
        session: Session,
        bind: str = DEFAULT_BIND,
        *,
        telemetry: str | None = None,
        telemetry_hz: float = DEFAULT_TELEMETRY_HZ,
        deadline_us: float | None = None,
        watchdog_ms: float = DEFAULT_WATCHDOG_MS,
        log: str | Path | None = None,
        allow_remote: bool = False,
        curve: CurveServerKeys | None = None,
    ) -> None:
        if deadline_us is not None and not (math.isfinite(deadline_us) and deadline_us > 0):
            raise ConfigurationError(f"--deadline-us must be a number of microseconds > 0, got {deadline_us}")
        if not (math.isfinite(watchdog_ms) and watchdog_ms > 0):
            raise ConfigurationError(f"--watchdog-ms must be a number of milliseconds > 0, got {watchdog_ms}")
        if not (math.isfinite(telemetry_hz) and 1.0 <= telemetry_hz <= 100.0):
            raise ConfigurationError(f"--telemetry-hz must be between 1 and 100 Hz, got {telemetry_hz}")
        check_bind(bind, allow_remote, curve, "--bind")
        if telemetry is not None:
            check_bind(telemetry, allow_remote, curve, "--telemetry")
        self.session = session
        session.set_deadline(None if deadline_us is None else deadline_us * 1e-6)
        self.watchdog = watchdog_ms * 1e-3
        self.telemetry_period = 1.0 / telemetry_hz
        self._context: zmq.Context[Any] = zmq.Context()
        self._zap = ZapHandler(self._context, curve) if curve is not None else None
        self._router = self._socket(zmq.ROUTER, curve)
        self._router.setsockopt(zmq.ROUTER_HANDOVER, 1)  # a client reconnecting with its id keeps its role
        self._router.setsockopt(zmq.MAXMSGSIZE, MAX_FRAME_BYTES)
        self._router.setsockopt(zmq.SNDHWM, 1000)
        self._router.setsockopt(zmq.RCVHWM, 1000)
        self._pub: zmq.Socket[Any] | None = None
        try:
            self._router.bind(bind)
            self.endpoint = self._router.getsockopt_string(zmq.LAST_ENDPOINT)
            self.telemetry_endpoint: str | None = None
            if telemetry is not None:
                self._pub = self._socket(zmq.PUB, curve)
                self._pub.setsockopt(zmq.SNDHWM, 16)
                self._pub.bind(telemetry)
                self.telemetry_endpoint = self._pub.getsockopt_string(zmq.LAST_ENDPOINT)
        except zmq.ZMQError as exc:
            self._close_sockets()
            raise ConfigurationError(f"cannot bind {telemetry if self._pub is not None else bind}: {exc}") from None
        self._sockets = [self._router] if self._zap is None else [self._router, self._zap.socket]
        self._fds = [int(socket.getsockopt(zmq.FD)) for socket in self._sockets]
        self.options = {"bind": self.endpoint, "telemetry": self.telemetry_endpoint, "telemetry_hz": telemetry_hz,
                        "deadline_us": deadline_us, "watchdog_ms": watchdog_ms, "curve": curve is not None}
        self._log = LogWriter(log, session, self.options) if log is not None else None
        self.log_path = None if log is None else str(log)
        # the session state machine
        self.state = State.READY
        self.driver: bytes | None = None
        self.last_seq = -1
        self.last_t: float | None = None
        self.last_step_at: float | None = None
        self._silent_since: float | None = None  # the watchdog's start: the last step, plus time spent on operations
        self.idle_since: float | None = None
        self.idle_after: float | None = None
        # counts
        self.ticks = 0
        self.deadline_misses = 0
        self.fallbacks = 0
        self.holds = 0
        self.errors = 0
        self.refused: dict[str, int] = {}
        self.last_error: str | None = None
        self.dropped_replies = 0
        self.last_wrenches: tuple[str, ...] = ()  # the frames of the last tick's measured wrenches
        self.unsensed_ticks = 0  # ticks whose step left out a frame the stack reads (its wrench taken as zero)
        self._task_errors: dict[str, float] = {}  # at the last tick before a telemetry message
        self._solve = _Window()
        self._server = _Window()
        self.started = time.perf_counter()
        self._next_telemetry = self.started + self.telemetry_period
        self._next_flush = self.started + LOG_FLUSH_S
        self._stopping = False
        self._handling_since = self.started
        self._arrived_late: list[list[bytes]] = []

    def _socket(self, kind: int, curve: CurveServerKeys | None) -> zmq.Socket[Any]:
        socket: zmq.Socket[Any] = self._context.socket(kind)
        socket.setsockopt(zmq.LINGER, 0)
        if curve is not None:
            make_curve_server(socket, curve)
        return socket

    @property
    def deadline(self) -> float | None:
        """The per-tick budget [s] the controller keeps: ``--deadline-us``, else the stack's ``deadline_us``."""
        return self.session.ctrl.deadline

    @property
    def budget(self) -> float:
        """The time a reply may take [s]: the deadline, else the stack's period."""
        return self.deadline if self.deadline is not None else 1.0 / self.session.ctrl.rate

    # -- the loop ---------------------------------------------------------------------------------
    def serve_forever(self, handle_signals: bool = True) -> None:
        """Serve until :meth:`stop`, or SIGINT / SIGTERM when ``handle_signals`` (main thread only)."""
        if handle_signals:
            for sig in (signal.SIGINT, signal.SIGTERM):
                signal.signal(sig, lambda *_: self.stop())
        while not self._stopping:
            self.serve_once()

    def stop(self) -> None:
        """Make :meth:`serve_forever` return (within :data:`MAX_POLL_S`); safe from a signal handler or
        another thread."""
        self._stopping = True

    def serve_once(self) -> None:
        """One turn of the loop: wait for messages or the next deadline, answer, housekeeping."""
        ready = self._wait(self._timeout())
        self._check_watchdog(time.perf_counter())
        if self._zap is not None and self._zap.socket in ready:
            self._zap.handle()
        if self._router in ready:
            self._answer(self._drain())
        self._housekeeping(time.perf_counter())

    def _timeout(self) -> float:
        """How long the loop may wait [s]: until the watchdog's time, the next telemetry message, or
        at most :data:`MAX_POLL_S`."""
        wake = time.perf_counter() + MAX_POLL_S
        if self._pub is not None:
            wake = min(wake, self._next_telemetry)
        if self.state is State.RUNNING and self._silent_since is not None:
            wake = min(wake, self._silent_since + self.watchdog)
        return max(0.0, wake - time.perf_counter())

    def _wait(self, timeout: float) -> list[zmq.Socket[Any]]:
        """The sockets with a message waiting, after waiting at most ``timeout`` [s] for one.

        ``zmq.Poller.poll`` counts in whole milliseconds, which would let the watchdog trip up to 1 ms
        late; so the loop waits with ``select`` (microseconds) on the sockets' ZeroMQ file descriptors,
        which signal that the sockets' events may have changed: they are read, as ZeroMQ requires,
        before every wait and after it."""
        ready = [socket for socket in self._sockets if int(socket.getsockopt(zmq.EVENTS)) & zmq.POLLIN]
        if ready or timeout <= 0:
            return ready
        select.select(self._fds, [], [], timeout)
        return [socket for socket in self._sockets if int(socket.getsockopt(zmq.EVENTS)) & zmq.POLLIN]

    def _drain(self) -> list[list[bytes]]:
        """Every message waiting (at most :data:`MAX_BATCH`). Frames are received as bytes: for frames of
        this size ZeroMQ's copy is cheaper than a zero-copy ``zmq.Frame``; the arrays are then read in
        place with ``np.frombuffer``."""
        router = self._router
        batch: list[list[bytes]] = []
        while len(batch) < MAX_BATCH and int(router.getsockopt(zmq.EVENTS)) & zmq.POLLIN:
            batch.append(router.recv_multipart(zmq.NOBLOCK))
        return batch

    def _answer(self, batch: list[list[bytes]]) -> None:
        """Answer a batch, then what arrived while a reply of it was over budget (its steps refused as
        stale: they waited while the server was busy; see :meth:`_send`)."""
        stale: str | None = None
        while batch:
            self._arrived_late = []
            self._answer_batch(batch, time.perf_counter(), stale)
            batch = self._arrived_late
            stale = (f"this step arrived while the server was busy past its budget of {self.budget * 1e6:.0f} us "
                     "(a slow tick or operation): send a fresh state")

    def _answer_batch(self, batch: list[list[bytes]], drained: float, stale: str | None) -> None:
        decoded: list[tuple[bytes, Step | Request | ProtocolError, int]] = []
        for frames in batch:
            try:
                decoded.append((frames[0], decode_request(frames[1:]), 0))
            except ProtocolError as exc:
                decoded.append((frames[0], exc, sum(len(f) for f in frames[1:])))
        newest = {identity: i for i, (identity, msg, _) in enumerate(decoded) if isinstance(msg, Step)}
        decoded_at = time.perf_counter()  # from here a message waits only for the ones before it
        for i, (identity, msg, size) in enumerate(decoded):
            self._handling_since = time.perf_counter()
            if isinstance(msg, ProtocolError):
                self._refuse(identity, msg, "step" if msg.seq is not None else None, size)
            elif isinstance(msg, Request):
                self._request(identity, msg)
            elif stale is not None:
                self._refuse(identity, ProtocolError("stale", stale, seq=msg.seq), "step", size)
            elif newest[identity] != i:
                self._refuse(identity, ProtocolError("superseded", f"step {msg.seq} was overtaken by a newer step "
                                                     "of the same client waiting behind it", seq=msg.seq), "step", size)
            elif i > 0 and (waited := self._handling_since - decoded_at) > self.budget:  # behind messages ahead
                self._refuse(identity, ProtocolError("stale", f"this step waited {waited * 1e3:.2f} ms behind other "
                                                     f"messages, over the budget of {self.budget * 1e6:.0f} us: send "
                                                     "a fresh state", seq=msg.seq), "step", size)
            else:
                self._step(identity, msg, drained)

    # -- steps ------------------------------------------------------------------------------------
    def _step(self, identity: bytes, step: Step, received: float) -> None:
        session = self.session
        robot = session.ctrl.robot
        try:
            check_step(step, robot.nq, robot.nv, robot.frame_names, session.sensed_frames)
        except ProtocolError as exc:
            self._refuse(identity, exc, "step", 0)
            return
        if self.state is State.IDLE:
            self._hold(identity, step, received)
            return
        if self.state is State.RUNNING and identity != self.driver:
            age = (received - self.last_step_at) * 1e3 if self.last_step_at is not None else math.nan
            self._refuse(identity, ProtocolError(
                "not_driver", f"another client drives the robot (its last step {age:.1f} ms ago); the watchdog "
                f"({self.watchdog * 1e3:g} ms) or a reset frees it", seq=step.seq), "step", 0)
            return
        if step.seq <= self.last_seq:
            self._refuse(identity, ProtocolError(
                "stale_seq", f"seq {step.seq} is not above the last step's {self.last_seq}: a step's seq must "
                "increase (a reset starts it over)", seq=step.seq), "step", 0)
            return
        try:
            outcome = session.tick(step.q, step.qd, step.t, step.wrench_map(), received)
        except ProtocolError as exc:  # a state whose dynamics overflow: refused, nothing changed
            exc.seq = step.seq
            self._refuse(identity, exc, "step", 0)
            return
        if self.state is State.READY:
            self.state, self.driver = State.RUNNING, identity
        self.last_seq, self.last_t, self.last_step_at = step.seq, step.t, received
        self._silent_since = received
        self.ticks += 1
        u, status, message = outcome.u, outcome.status, outcome.message
        server_s = time.perf_counter() - received
        late = server_s > self.budget
        if late or status == "deadline":
            self.deadline_misses += 1
        overridden = late and self.deadline is not None and status != "deadline"
        if overridden:
            u, status = session.hold(step.q, step.qd), "deadline"
            message = (f"the tick took {server_s * 1e6:.0f} us, over its budget of {self.budget * 1e6:.0f} us: "
                       "the hold command G(q) - d M qd")
        if not np.isfinite(u).all():  # the controller promises finite commands; a reply never carries NaN
            u, status, message = session.hold(step.q, step.qd), "fallback", "the solve gave a non-finite command"
        if status in ("fallback", "deadline"):
            self.fallbacks += 1
            self.last_error = f"step {step.seq}: {status}: {message}"
        server_us = (time.perf_counter() - received) * 1e6
        self._send(identity, cmd_header(step.seq, status, outcome.solve_us, server_us, session.epoch, self.ticks,
                                        message), wire(u))
        if self._pub is not None and time.perf_counter() >= self._next_telemetry:
            self._task_errors = session.task_errors()  # now, while the tick's terms are the robot's
        self._solve.add(outcome.solve_us)
        self._server.add(server_us)
        self.last_wrenches = step.wrenches
        if session.sensed_frames and not all(frame in step.wrenches for frame in session.sensed_frames):
            self.unsensed_ticks += 1
        if self._log is not None:
            self._log.write({"k": "step", "action": "tick", "seq": step.seq, "t": step.t, "q": step.q.tobytes(),
                             "qd": step.qd.tobytes(), "wrenches": None if step.f_ext is None else list(step.wrenches),
                             "f_ext": None if step.f_ext is None else step.f_ext.tobytes(),
                             "client": identity, "u": wire(u).tobytes(), "status": status,
                             "ctrl_status": outcome.status, "late": overridden, "solve_us": outcome.solve_us,
                             "server_us": server_us, "stack_epoch": session.epoch, "tick": self.ticks})

    def _hold(self, identity: bytes, step: Step, received: float) -> None:
        u = self.session.hold(step.q, step.qd)
        self.holds += 1
        idle = "" if self.idle_after is None else f" after {self.idle_after * 1e3:.1f} ms without a step"
        message = f"idle: the watchdog tripped{idle}; this is the hold command G(q) - d M qd; send reset, then steps"
        server_us = (time.perf_counter() - received) * 1e6
        self._send(identity, cmd_header(step.seq, "idle", 0.0, server_us, self.session.epoch, self.ticks, message),
                   wire(u))
        if self._log is not None:
            self._log.write({"k": "step", "action": "hold", "seq": step.seq, "t": step.t, "q": step.q.tobytes(),
                             "qd": step.qd.tobytes(), "wrenches": None if step.f_ext is None else list(step.wrenches),
                             "f_ext": None if step.f_ext is None else step.f_ext.tobytes(),
                             "client": identity, "u": wire(u).tobytes(), "status": "idle", "server_us": server_us})

    def _refuse(self, identity: bytes, error: ProtocolError, re: str | None, size: int) -> None:
        """Answer a message that could not be read, or a refused step, with an ``error`` reply."""
        self.errors += 1
        self.refused[error.code] = self.refused.get(error.code, 0) + 1
        self.last_error = f"{error.code}: {error}"
        self._send(identity, error_header(error, re))
        if self._log is not None:
            if re == "step":
                self._log.write({"k": "step", "action": "refused", "seq": error.seq, "client": identity,
                                 "error": error.code, "message": str(error)})
            else:
                self._log.write({"k": "event", "event": "bad", "client": identity, "bytes": size,
                                 "error": error.code, "message": str(error)})

    def _send(self, identity: bytes, header: bytes, *arrays: Array) -> None:
        """Send a reply without blocking. If this message kept the server busy past its budget, first
        take off the socket what arrived meanwhile: it cannot be an answer to this reply, so it waited
        (:meth:`_answer` answers it next, refusing its steps as stale)."""
        if time.perf_counter() - self._handling_since > self.budget:
            self._arrived_late.extend(self._drain())
        try:
            frames: list[Any] = [identity, header, *arrays]
            self._router.send_multipart(frames, flags=zmq.NOBLOCK)
        except zmq.Again:  # the client's queue is full (it stopped reading): its reply is dropped
            self.dropped_replies += 1

    # -- operations -------------------------------------------------------------------------------
    def _request(self, identity: bytes, request: Request) -> None:
        start = time.perf_counter()
        try:
            self._operation(identity, request)
        finally:
            if self._silent_since is not None:  # the server's own time on operations is no silence of the driver
                self._silent_since += time.perf_counter() - start

    def _operation(self, identity: bytes, request: Request) -> None:
        op = request.op
        result: dict[str, Any] = {}
        error: ProtocolError | None = None
        outcome = "query"
        try:
            if op == "hello":
                self._welcome(identity, request)
                return
            if op == "status":
                result = self.status()
            elif op == "ping":
                result = {"server_time": time.perf_counter() - self.started}
            elif op == "list_tasks":
                result = self.session.tasks(self.last_t)
            elif op == "get_stack":
                result = self.session.stack()
            elif op == "reset":
                self._reset(identity)
            else:
                outcome = "rejected"
                result = self.session.apply(op, request.args)
                outcome = "applied"
        except ProtocolError as exc:
            error = exc
        except Exception as exc:  # a bug: the server answers and keeps serving
            traceback.print_exc(file=sys.stderr)
            error = ProtocolError("internal", f"{op} failed in the server: {type(exc).__name__}: {exc}",
                                  type(exc).__name__)
        if error is not None:
            error.request_id = request.id
            self.errors += 1
            self.refused[error.code] = self.refused.get(error.code, 0) + 1
            self.last_error = f"{op}: {error.code}: {error}"
        effective = self.last_seq + 1
        self._send(identity, ack_header(op, request.id, error, effective, self.session.epoch, plain(result)))
        if self._log is not None and op != "ping":
            self._log.write({"k": "op", "op": op, "id": request.id, "client": identity, "args": request.args,
                             "outcome": outcome, "error": None if error is None else error.code,
                             "message": None if error is None else str(error), "effective_seq": effective,
                             "stack_epoch": self.session.epoch})
            self._log.flush()

    def _welcome(self, identity: bytes, request: Request) -> None:
        header = {"v": PROTOCOL_VERSION, "op": "welcome", "id": request.id, "protocol": PROTOCOL_VERSION,
                  **self.session.describe(),
                  "server": {"state": self.state.value, "watchdog_ms": self.watchdog * 1e3,
                             "deadline_us": None if self.deadline is None else self.deadline * 1e6,
                             "budget_us": self.budget * 1e6, "telemetry": self.telemetry_endpoint,
                             "telemetry_hz": 1.0 / self.telemetry_period, "last_seq": self.last_seq,
                             "stack_epoch": self.session.epoch, "log": self.log_path is not None,
                             "proxsuite": proxsuite_build(), "direct_tick": tick_path()},
                  "ops": ["step", *OPERATIONS], "statuses": list(STATUSES), "errors": list(ERROR_CODES)}
        from wbc import __version__

        header["wbc"] = __version__
        self._send(identity, pack(plain(header)))

    def _reset(self, identity: bytes) -> None:
        self.state, self.driver, self.last_seq = State.READY, None, -1
        self.last_step_at, self.idle_since, self.idle_after = None, None, None
        self._silent_since = None
        if self._log is not None:
            self._log.write({"k": "event", "event": "reset", "client": identity})

    def _check_watchdog(self, now: float) -> None:
        silent = self._silent_since
        if self.state is State.RUNNING and silent is not None and now - silent >= self.watchdog:
            self.state, self.idle_since, self.idle_after = State.IDLE, now, now - silent
            self.last_error = (f"watchdog: no step for {self.idle_after * 1e3:.1f} ms (watchdog "
                               f"{self.watchdog * 1e3:g} ms): idle until a reset")
            if self._log is not None:
                self._log.write({"k": "event", "event": "watchdog", "after_ms": self.idle_after * 1e3,
                                 "last_seq": self.last_seq})
                self._log.flush()

    def status(self) -> dict[str, Any]:
        """What ``status`` answers: the state (checked against the watchdog now), counts and times."""
        now = time.perf_counter()
        self._check_watchdog(now)
        return {
            "state": self.state.value,
            "driver": None if self.driver is None else self.driver.hex(),
            "last_seq": self.last_seq, "last_t": self.last_t,
            "last_step_age_ms": None if self.last_step_at is None else (now - self.last_step_at) * 1e3,
            "idle_since_s": None if self.idle_since is None else self.idle_since - self.started,
            "idle_after_ms": None if self.idle_after is None else self.idle_after * 1e3,
            "watchdog_ms": self.watchdog * 1e3, "budget_us": self.budget * 1e6,
            "deadline_us": None if self.deadline is None else self.deadline * 1e6,
            "ticks": self.ticks, "deadline_misses": self.deadline_misses, "fallbacks": self.fallbacks,
            "holds": self.holds, "errors": self.errors, "refused": dict(self.refused),
            "dropped_replies": self.dropped_replies, "last_error": self.last_error,
            "sensed_frames": list(self.session.sensed_frames), "last_wrenches": list(self.last_wrenches),
            "unsensed_ticks": self.unsensed_ticks,
            "stack_epoch": self.session.epoch, "uptime_s": now - self.started,
            "solve_us": self._solve.summary(), "server_us": self._server.summary(),
        }

    # -- housekeeping -----------------------------------------------------------------------------
    def _housekeeping(self, now: float) -> None:
        if self._pub is not None and now >= self._next_telemetry:
            self._publish(now)
            self._next_telemetry = max(self._next_telemetry + self.telemetry_period, now)
        if self._log is not None and now >= self._next_flush:
            self._log.flush()
            self._next_flush = now + LOG_FLUSH_S

    def _publish(self, now: float) -> None:
        if self._pub is None:
            return
        task_errors: dict[str, float] = {}
        contacts: list[dict[str, Any]] = []
        if self.last_t is not None and self.state is State.RUNNING:
            task_errors = self._task_errors
            contacts = [{"name": n, "alpha": a} for n, _, a in self.session.ctrl.active_contacts(self.last_t)]
        message = {"v": PROTOCOL_VERSION, "op": "telemetry", "time": now - self.started, "state": self.state.value,
                   "ticks": self.ticks, "deadline_misses": self.deadline_misses, "fallbacks": self.fallbacks,
                   "holds": self.holds, "errors": self.errors, "solve_us": self._solve.summary(),
                   "server_us": self._server.summary(), "task_errors": task_errors, "active_contacts": contacts,
                   "last_seq": self.last_seq, "last_error": self.last_error, "stack_epoch": self.session.epoch}
        with contextlib.suppress(zmq.Again):  # a PUB socket drops for slow subscribers; never wait for them
            self._pub.send_multipart([TELEMETRY_TOPIC, pack(message)], flags=zmq.NOBLOCK)

    def close(self) -> None:
        """Close the sockets and the log (with a ``stop`` record)."""
        if self._log is not None:
            self._log.write({"k": "event", "event": "stop", "ticks": self.ticks})
            self._log.close()
            self._log = None
        self._close_sockets()

    def _close_sockets(self) -> None:
        for socket in (self._router, self._pub, None if self._zap is None else self._zap.socket):
            if socket is not None and not socket.closed:
                socket.close(linger=0)
        if not self._context.closed:
            self._context.term()

    def __enter__(self) -> Server:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
