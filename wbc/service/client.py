"""``wbc.Client``: the Python client of ``wbc serve`` (a DEALER socket; protocol in ``docs/protocol.md``).

::

    with wbc.Client("tcp://127.0.0.1:5555") as client:
        info = client.hello()                       # robot, joint order, dt, limits, stack
        client.reset()                              # this client drives from here
        cmd = client.step(q, qd, t)                 # cmd.u [N m], cmd.status, cmd.seq, ...
        cmd = client.step(q, qd, t, f_ext={"panda_pad": [0, 0, 10.0, 0, 0, 0]})  # measured wrenches [N, N m]
        client.set_target("hand", [0.4, 0.1, 0.5])  # applied before the next step; ack.effective_seq names it

Every call waits at most ``timeout`` [s] for its reply and raises :class:`~wbc.errors.ServiceTimeout`
if none comes. A reply that arrives late, for an earlier ``seq`` or request ``id``, is dropped
(:attr:`Client.dropped` counts them), never taken for the answer to a later request. After
``reconnect_after`` timeouts in a row the socket is replaced (its queued, stale requests thrown
away) with the same routing id, so the server still knows the client as the driver. An ``error``
reply raises :class:`~wbc.errors.RemoteError` with its code.
"""

from __future__ import annotations

import math
import os
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np
import numpy.typing as npt
import zmq

from wbc.errors import ConfigurationError, ProtocolError, RemoteError, ServiceTimeout
from wbc.service.protocol import (
    WIRE_DTYPE,
    plain,
    request_message,
    step_message,
    unpack_header,
)
from wbc.service.security import load_client_keys
from wbc.wrenches import WrenchReadings

Array = npt.NDArray[np.float64]

OK_STATUSES = ("solved", "least_squares")


class Command(NamedTuple):
    """The reply to a step: the command ``u`` (nu,) [N m or N] for the state of step ``seq`` (read
    only: a view of the reply's frame), its
    ``status`` (``solved``, ``least_squares``, or the hold command: ``fallback``, ``deadline``,
    ``idle``), the server's ``solve_us`` and ``server_us`` [µs], the ``stack_epoch`` and server
    ``tick`` it was computed at, a ``message`` (why the hold command, if it is one) and the
    round trip ``rtt_us`` [µs] this client measured."""

    seq: int
    u: Array
    status: str
    solve_us: float
    server_us: float
    stack_epoch: int
    tick: int
    message: str
    rtt_us: float

    @property
    def ok(self) -> bool:
        """True when ``u`` is the stack's command (not the hold command)."""
        return self.status in OK_STATUSES


class Ack(NamedTuple):
    """The reply to an operation: the op, ``effective_seq`` (commands with ``seq >= effective_seq``
    were computed with it applied), the ``stack_epoch`` after it, and its ``result`` map."""

    op: str
    effective_seq: int
    stack_epoch: int
    result: dict[str, Any]


class Client:
    """A client of ``wbc serve`` at ``address`` (``tcp://127.0.0.1:5555``, ``ipc:///tmp/wbc.ipc``).

    Parameters
    ----------
    timeout:
        The longest wait for a reply [s].
    server_key, client_key:
        For a CURVE server: its public key file (``server.key``) and this client's secret key file
        (``*.key_secret``), made with ``zmq.auth.create_certificates``.
    reconnect_after:
        Replace the socket after this many timeouts in a row.
    """

    def __init__(self, address: str, timeout: float = 1.0, *, server_key: str | Path | None = None,
                 client_key: str | Path | None = None, reconnect_after: int = 3) -> None:
        if not (math.isfinite(timeout) and timeout > 0):
            raise ConfigurationError(f"timeout must be a number of seconds > 0, got {timeout}")
        if (server_key is None) != (client_key is None):
            raise ConfigurationError("CURVE needs both server_key (the server's public key file) and client_key "
                                     "(this client's secret key file)")
        self.address = address
        self.timeout = float(timeout)
        self.reconnect_after = int(reconnect_after)
        self._curve = None if server_key is None or client_key is None else load_client_keys(server_key, client_key)
        self.identity = b"wbc-" + os.urandom(12)
        self._context: zmq.Context[Any] = zmq.Context()
        self._socket = self._connect()
        self.seq = 0
        self._request_id = 0
        self.dropped = 0
        """replies dropped as stale (for an earlier seq or request id)"""
        self.timeouts = 0
        self.reconnects = 0
        self._timeouts_in_a_row = 0
        self.welcome: dict[str, Any] | None = None

    def _connect(self) -> zmq.Socket[Any]:
        socket: zmq.Socket[Any] = self._context.socket(zmq.DEALER)
        socket.setsockopt(zmq.LINGER, 0)
        socket.setsockopt(zmq.ROUTING_ID, self.identity)
        socket.setsockopt(zmq.IMMEDIATE, 1)  # queue nothing for a connection that is not up
        socket.setsockopt(zmq.RCVTIMEO, max(1, math.ceil(self.timeout * 1e3)))
        if self._curve is not None:
            server_public, public, secret = self._curve
            socket.curve_serverkey = server_public
            socket.curve_publickey = public
            socket.curve_secretkey = secret
        socket.connect(self.address)
        return socket

    def reconnect(self) -> None:
        """Replace the socket (dropping its queued requests), keeping this client's routing id."""
        self._socket.close(linger=0)
        self._socket = self._connect()
        self.reconnects += 1
        self._timeouts_in_a_row = 0

    def close(self) -> None:
        if not self._socket.closed:
            self._socket.close(linger=0)
        if not self._context.closed:
            self._context.term()

    def __enter__(self) -> Client:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # -- the two kinds of request -----------------------------------------------------------------
    def step(self, q: npt.ArrayLike, qd: npt.ArrayLike, t: float, f_ext: WrenchReadings | None = None,
             seq: int | None = None) -> Command:
        """Send the state ``q`` (nq,), ``qd`` (nv,) at robot time ``t`` [s], and the measured external wrenches
        ``f_ext`` in the form of :meth:`Controller.tick <wbc.Controller.tick>`: ``{frame name: (f_x, f_y, f_z [N],
        tau_x, tau_y, tau_z [N m])}``, the wrench the environment exerts on the robot, world axes, about the
        frame's origin (:mod:`wbc.wrenches`); the frames the stack reads are the welcome's
        ``stack.sensed_frames``, and one left out has zero wrench. Return the command for it.

        ``seq`` defaults to one above the last one this client used. Raises :class:`~wbc.errors.ShapeError`
        (nothing sent) if ``f_ext`` is not such a mapping, :class:`RemoteError` if the step is refused (an
        unknown frame, NaN or inf: ``bad_state``), :class:`ServiceTimeout` if no reply comes in time."""
        seq = self.seq + 1 if seq is None else int(seq)
        frames = step_message(seq, t, q, qd, f_ext)
        self.seq = seq
        start = time.perf_counter()
        self._send(frames)
        header: dict[str, Any] | None = None
        arrays: list[bytes] = []
        try:  # the usual case first: the next reply is this step's (one blocking receive, no poll)
            frames = self._socket.recv_multipart()
            header, arrays = unpack_header(frames[0]), frames[1:]
        except zmq.Again:  # nothing within the timeout: _receive below raises ServiceTimeout
            pass
        except ProtocolError:
            self.dropped += 1

        def mine(h: dict[str, Any]) -> bool:
            return bool(h.get("seq") == seq and h.get("op") in ("cmd", "error"))

        if header is not None and mine(header):
            self._timeouts_in_a_row = 0
        else:
            self.dropped += header is not None
            header, arrays = self._receive(mine, f"step {seq}", self.timeout - (time.perf_counter() - start))
        rtt_us = (time.perf_counter() - start) * 1e6
        if header["op"] == "error":
            raise _remote(header)
        if len(arrays) != 1 or len(arrays[0]) % 8:
            raise ProtocolError("bad_message", "a cmd reply carries one array frame of float64 values (u)")
        return Command(seq, np.frombuffer(arrays[0], dtype=WIRE_DTYPE), str(header["status"]),
                       float(header["solve_us"]), float(header["server_us"]), int(header["stack_epoch"]),
                       int(header["tick"]), str(header.get("message", "")), rtt_us)

    def request(self, op: str, **fields: Any) -> Ack:
        """Send the operation ``op`` with ``fields`` and return its ack (:class:`RemoteError` if it
        was refused)."""
        self._request_id += 1
        request_id = self._request_id
        self._send(request_message(op, request_id, **fields))
        header, _ = self._receive(lambda h: h.get("id") == request_id and h.get("op") in ("ack", "welcome", "error"),
                                  f"{op} (id {request_id})")
        if header["op"] == "welcome":
            return Ack(op, int(header["server"]["last_seq"]) + 1, int(header["server"]["stack_epoch"]), header)
        if header["op"] == "error" or not header.get("ok"):
            raise _remote(header)
        return Ack(op, int(header["effective_seq"]), int(header["stack_epoch"]), dict(header.get("result") or {}))

    # -- operations -------------------------------------------------------------------------------
    def hello(self) -> dict[str, Any]:
        """The server's welcome: protocol version, robot (joint order, sizes, ``q_rest``), ``dt``,
        limits, stack summary and server settings (see ``docs/protocol.md``)."""
        self.welcome = self.request("hello", client=f"wbc.Client pid {os.getpid()}").result
        return self.welcome

    def set_target(self, task: str, target: Any) -> Ack:
        """Retarget ``task``: a vector, a trajectory or rotation in the stack-file form of its type."""
        return self.request("set_target", task=task, target=plain(target))

    def set_gain(self, task: str, kp: Any = None, kd: Any = None) -> Ack:
        """Set ``kp`` [1/s^2] and/or ``kd`` [1/s] of ``task`` (a number, or one per task row)."""
        return self.request("set_gain", task=task, kp=plain(kp), kd=plain(kd))

    def set_weight(self, task: str, weight: float) -> Ack:
        return self.request("set_weight", task=task, weight=float(weight))

    def enable(self, task: str) -> Ack:
        return self.request("enable", task=task)

    def disable(self, task: str) -> Ack:
        return self.request("disable", task=task)

    def add_contact(self, contact: dict[str, Any], t: float | None = None, duration: float | None = None) -> Ack:
        """Add a contact (its stack-file mapping); with ``t`` and ``duration`` [s] its force bounds ramp up."""
        return self.request("add_contact", contact=plain(contact), t=t, duration=duration)

    def remove_contact(self, name: str, t: float | None = None, duration: float | None = None) -> Ack:
        """Remove contact ``name`` now, or ramp its force bounds down over ``[t, t + duration]`` [s]."""
        return self.request("remove_contact", contact=name, t=t, duration=duration)

    def load_stack(self, yaml_text: str) -> Ack:
        """Replace the stack by the one in ``yaml_text`` (the same robot)."""
        return self.request("load_stack", yaml=yaml_text)

    def get_stack(self) -> dict[str, Any]:
        """``{"stack": the stack-file form, "yaml": the text it was loaded from}``."""
        return self.request("get_stack").result

    def list_tasks(self) -> dict[str, Any]:
        """``{"tasks": [...], "contacts": [...]}``."""
        return self.request("list_tasks").result

    def status(self) -> dict[str, Any]:
        """The server's state (``ready``, ``running``, ``idle``), counts and times."""
        return self.request("status").result

    def reset(self) -> Ack:
        """Leave idle and free the robot: the next step (any ``seq``) makes its client the driver."""
        return self.request("reset")

    def ping(self) -> float:
        """The round trip of a ``ping`` [µs]."""
        start = time.perf_counter()
        self.request("ping")
        return (time.perf_counter() - start) * 1e6

    # -- transport --------------------------------------------------------------------------------
    def _send(self, frames: list[Any]) -> None:
        """Send once the connection is up (within the timeout): nothing is queued for a server that is not there."""
        try:
            self._socket.send_multipart(frames, flags=zmq.NOBLOCK)
            return
        except zmq.Again:
            pass
        if self._socket.poll(max(1, math.ceil(self.timeout * 1e3)), zmq.POLLOUT):
            try:
                self._socket.send_multipart(frames, flags=zmq.NOBLOCK)
                return
            except zmq.Again:
                pass
        self._timed_out(f"no connection to the server within {self.timeout * 1e3:g} ms")

    def _receive(self, match: Callable[[dict[str, Any]], bool], what: str,
                 timeout: float | None = None) -> tuple[dict[str, Any], list[bytes]]:
        """The header and array frames of the first reply that ``match`` accepts; the others are
        dropped (counted in :attr:`dropped`). :class:`ServiceTimeout` after ``timeout`` [s]."""
        deadline = time.perf_counter() + (self.timeout if timeout is None else timeout)
        while True:
            remaining = deadline - time.perf_counter()
            if remaining <= 0 or not self._socket.poll(max(1, math.ceil(remaining * 1e3)), zmq.POLLIN):
                if time.perf_counter() >= deadline:
                    self._timed_out(f"no reply to {what} within {self.timeout * 1e3:g} ms")
                continue
            frames = self._socket.recv_multipart()
            try:
                header = unpack_header(frames[0])
            except ProtocolError:
                self.dropped += 1
                continue
            if match(header):
                self._timeouts_in_a_row = 0
                return header, frames[1:]
            self.dropped += 1

    def _timed_out(self, message: str) -> None:
        self.timeouts += 1
        self._timeouts_in_a_row += 1
        if self._timeouts_in_a_row >= self.reconnect_after:
            self.reconnect()
        raise ServiceTimeout(f"{self.address}: {message}")


class TelemetrySubscriber:
    """Telemetry of ``wbc serve --telemetry ADDRESS``: :meth:`receive` the latest message map."""

    def __init__(self, address: str, *, server_key: str | Path | None = None,
                 client_key: str | Path | None = None) -> None:
        self._context: zmq.Context[Any] = zmq.Context()
        self._socket: zmq.Socket[Any] = self._context.socket(zmq.SUB)
        self._socket.setsockopt(zmq.LINGER, 0)
        if server_key is not None and client_key is not None:
            server_public, public, secret = load_client_keys(server_key, client_key)
            self._socket.curve_serverkey = server_public
            self._socket.curve_publickey = public
            self._socket.curve_secretkey = secret
        self._socket.setsockopt(zmq.SUBSCRIBE, b"telemetry")
        self._socket.connect(address)

    def receive(self, timeout: float = 1.0) -> dict[str, Any] | None:
        """The next telemetry map, or None after ``timeout`` [s] (0: only what has arrived)."""
        if not self._socket.poll(0 if timeout <= 0 else max(1, math.ceil(timeout * 1e3)), zmq.POLLIN):
            return None
        _topic, payload = self._socket.recv_multipart()
        return unpack_header(payload)

    def close(self) -> None:
        self._socket.close(linger=0)
        self._context.term()


def _remote(header: dict[str, Any]) -> RemoteError:
    error = header.get("error") or {}
    return RemoteError(str(error.get("code", "unknown")), str(error.get("message", "")), str(error.get("kind", "")))
