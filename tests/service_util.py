"""Helpers of the control-service tests: a ``wbc serve`` process, a server in a thread, raw sockets."""

from __future__ import annotations

import contextlib
import os
import re
import selectors
import signal
import subprocess
import sys
import tempfile
import threading
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import msgpack
import numpy as np
import pinocchio as pin
import zmq

import wbc
from wbc.service.operations import Session
from wbc.service.server import Server


def short_dir() -> Path:
    """A fresh folder with a short path (an ipc:// path must stay under ~100 characters)."""
    return Path(tempfile.mkdtemp(prefix="wbc-"))


class ServeProcess:
    """``wbc serve STACK ARGS`` in a process of its own (``env``: variables added to its environment);
    :attr:`endpoint` once it listens."""

    def __init__(self, stack: str, *args: str, bind: str | None = None, env: dict[str, str] | None = None) -> None:
        self.dir = short_dir()
        bind = bind or f"ipc://{self.dir}/wbc.ipc"
        self.proc = subprocess.Popen([sys.executable, "-m", "wbc.cli", "serve", stack, "--bind", bind, *args],
                                     stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                                     env={**os.environ, **(env or {})})
        line = self._readline(120.0)
        match = re.search(r" on (\S+?)(?: \(CURVE\))?; telemetry (\S+);", line)
        if match is None:
            self.proc.kill()
            error = self.proc.stderr.read() if self.proc.stderr else ""
            raise RuntimeError(f"wbc serve did not start: {line!r} {error}")
        self.endpoint = match[1]
        self.telemetry = None if match[2] == "off" else match[2]

    def _readline(self, timeout: float) -> str:
        assert self.proc.stdout is not None
        with selectors.DefaultSelector() as sel:
            sel.register(self.proc.stdout, selectors.EVENT_READ)
            if not sel.select(timeout):
                return ""
        return self.proc.stdout.readline()

    def stop(self) -> tuple[int, str, str]:
        """SIGINT, then the exit code, stdout and stderr."""
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGINT)
        try:
            out, err = self.proc.communicate(timeout=30)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            out, err = self.proc.communicate()
        return self.proc.returncode, out, err


@contextlib.contextmanager
def serve(stack: str, *args: str, bind: str | None = None, env: dict[str, str] | None = None
          ) -> Iterator[ServeProcess]:
    server = ServeProcess(stack, *args, bind=bind, env=env)
    try:
        yield server
    finally:
        code, _, err = server.stop()
        assert code == 0, err


@contextlib.contextmanager
def thread_server(stack: str, **options: Any) -> Iterator[Server]:
    """A :class:`Server` on an ipc endpoint, served by a thread of this process."""
    folder = short_dir()
    server = Server(Session.from_stack(stack), f"ipc://{folder}/wbc.ipc", **options)
    thread = threading.Thread(target=server.serve_forever, kwargs={"handle_signals": False}, daemon=True)
    thread.start()
    try:
        yield server
    finally:
        server.stop()
        thread.join(timeout=10)
        server.close()


class Raw:
    """A bare DEALER socket: send any frames, read the replies in order."""

    def __init__(self, endpoint: str) -> None:
        self.context: zmq.Context[Any] = zmq.Context()
        self.socket: zmq.Socket[Any] = self.context.socket(zmq.DEALER)
        self.socket.setsockopt(zmq.LINGER, 0)
        self.socket.connect(endpoint)

    def send(self, *frames: Any) -> None:
        self.socket.send_multipart(list(frames), copy=False)

    def receive(self, timeout: float = 5.0) -> tuple[dict[str, Any], list[np.ndarray]]:
        if not self.socket.poll(int(timeout * 1e3)):
            raise TimeoutError("no reply")
        frames = self.socket.recv_multipart()
        return msgpack.unpackb(frames[0]), [np.frombuffer(f, dtype="<f8") for f in frames[1:]]

    def nothing_pending(self, wait: float = 0.05) -> bool:
        return not self.socket.poll(int(wait * 1e3))

    def close(self) -> None:
        self.socket.close(linger=0)
        self.context.term()


def header(op: str, **fields: Any) -> bytes:
    data: bytes = msgpack.packb({"v": 1, "op": op, **fields}, use_bin_type=True)
    return data


class Arm:
    """The panda closed loop the tests drive: pinocchio's ABA at 1 kHz from ``q_rest``."""

    def __init__(self, robot: wbc.Robot) -> None:
        self.robot = robot
        self.data = robot.model.createData()
        self.q, self.qd = robot.q_rest.copy(), np.zeros(robot.nv)

    def step(self, u: np.ndarray, dt: float = 1e-3) -> None:
        self.qd = self.qd + dt * pin.aba(self.robot.model, self.data, self.q, self.qd, u)
        self.q = pin.integrate(self.robot.model, self.q, dt * self.qd)
