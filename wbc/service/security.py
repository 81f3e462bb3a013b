"""Who may reach the service: loopback binds by default, CURVE keys for anything else.

A control service commands motors, so :func:`check_bind` refuses, unless told otherwise, any
endpoint another machine could reach. ``ipc://`` and ``tcp://`` on a loopback address
(``127.0.0.0/8``, ``::1``, ``localhost``) are always allowed. Any other endpoint (``tcp://*``,
``0.0.0.0``, a host name, an interface, another transport) needs ``allow_remote`` *and* CURVE:
the server's secret key and a folder of the public keys of the clients it accepts. The keys are
ZeroMQ certificate files, made with :func:`zmq.auth.create_certificates`
(``docs/protocol.md``, "Remote access", shows how)::

    python -c "import zmq.auth; zmq.auth.create_certificates('keys', 'server')"   # server.key, server.key_secret
    python -c "import zmq.auth; zmq.auth.create_certificates('clients', 'alice')" # alice.key, alice.key_secret

Authentication runs in the server's own thread: :class:`ZapHandler` answers ZeroMQ's ZAP requests
(one per connection handshake) from the server's poll loop.
"""

from __future__ import annotations

import ipaddress
import re
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import zmq
import zmq.auth

from wbc.errors import ConfigurationError

LOCAL_TRANSPORTS = ("ipc", "inproc")
_TCP = re.compile(r"^tcp://(?P<host>\[[^\]]*\]|[^:/\[\]]*):(?P<port>\*|\d+)$")
MAKE_KEYS = ("python -c \"import zmq.auth; zmq.auth.create_certificates('keys', 'server')\" (the server's "
             "keys/server.key_secret; each client's public .key file goes in the --curve-clients folder)")


@dataclass(frozen=True)
class CurveServerKeys:
    """The server's CURVE key pair (Z85 bytes) and the public keys of the clients it accepts."""

    public: bytes
    secret: bytes
    clients: frozenset[bytes]

    @classmethod
    def load(cls, secret_file: str | Path, clients_dir: str | Path) -> CurveServerKeys:
        """Read ``secret_file`` (``*.key_secret``) and every public key in ``clients_dir``;
        :class:`ConfigurationError` naming the file if one cannot be read."""
        public, secret = _certificate(secret_file, secret=True)
        folder = Path(clients_dir)
        if not folder.is_dir():
            raise ConfigurationError(f"--curve-clients {folder}: not a folder; it holds the clients' public key files "
                                     f"(*.key), made by {MAKE_KEYS}")
        clients = frozenset(key for key in zmq.auth.load_certificates(str(folder)))
        if not clients:
            raise ConfigurationError(f"--curve-clients {folder}: no public key files (*.key) in it; make them with "
                                     f"{MAKE_KEYS}")
        return cls(public, secret, clients)


def load_client_keys(server_key: str | Path, client_key: str | Path) -> tuple[bytes, bytes, bytes]:
    """``(server public, client public, client secret)`` for a CURVE client: ``server_key`` a public
    key file (``server.key``), ``client_key`` the client's secret key file (``*.key_secret``)."""
    server_public, _ = _certificate(server_key, secret=False)
    client_public, client_secret = _certificate(client_key, secret=True)
    return server_public, client_public, client_secret


def _certificate(path: str | Path, secret: bool) -> tuple[bytes, bytes]:
    try:
        public, secret_key = zmq.auth.load_certificate(str(path))
    except (OSError, ValueError) as exc:
        raise ConfigurationError(f"cannot read the CURVE key file {path}: {exc}; make keys with {MAKE_KEYS}") from None
    if secret and secret_key is None:
        raise ConfigurationError(f"{path} holds no secret key: give the *.key_secret file")
    return public, secret_key or b""


def is_loopback(endpoint: str) -> bool:
    """True for ``ipc://``, ``inproc://`` and ``tcp://`` on a loopback address or ``localhost``."""
    transport = endpoint.split("://", 1)[0] if "://" in endpoint else ""
    if transport in LOCAL_TRANSPORTS:
        return True
    match = _TCP.match(endpoint)
    if match is None:
        return False
    host = match["host"].strip("[]")
    if host == "localhost":
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:  # '*', a host name or an interface name: not known to be loopback
        return False


def check_bind(endpoint: str, allow_remote: bool, curve: CurveServerKeys | None, what: str = "--bind") -> None:
    """Refuse an endpoint other machines could reach unless ``allow_remote`` and CURVE keys are given;
    :class:`ConfigurationError` saying what is valid."""
    transport = endpoint.split("://", 1)[0] if "://" in endpoint else ""
    if transport not in (*LOCAL_TRANSPORTS, "tcp"):
        raise ConfigurationError(f"{what} {endpoint!r}: the service binds tcp://HOST:PORT or ipc://PATH "
                                 "(e.g. tcp://127.0.0.1:5555, ipc:///tmp/wbc.ipc)")
    if transport == "tcp" and _TCP.match(endpoint) is None:
        raise ConfigurationError(f"{what} {endpoint!r}: a tcp endpoint is tcp://HOST:PORT (PORT a number, or * for "
                                 "any free port), e.g. tcp://127.0.0.1:5555")
    if is_loopback(endpoint):
        return
    if not allow_remote:
        raise ConfigurationError(
            f"{what} {endpoint!r} is not a loopback address: any machine that reaches it could command the robot. "
            "Bind tcp://127.0.0.1:PORT or ipc://PATH, or give --allow-remote with CURVE keys "
            "(--curve-secret FILE --curve-clients DIR; see docs/protocol.md, 'Remote access')")
    if curve is None:
        raise ConfigurationError(
            f"{what} {endpoint!r} with --allow-remote needs CURVE keys: --curve-secret SERVER.key_secret and "
            f"--curve-clients DIR (the accepted clients' public keys); make them with {MAKE_KEYS}")


def make_curve_server(socket: zmq.Socket[Any], keys: CurveServerKeys) -> None:
    """Make ``socket`` a CURVE server with ``keys`` (before it binds)."""
    socket.curve_secretkey = keys.secret
    socket.curve_publickey = keys.public
    socket.curve_server = True


class ZapHandler:
    """ZeroMQ's authentication handler (ZAP, RFC 27) in the caller's thread: a REP socket on
    ``inproc://zeromq.zap.01`` that accepts a CURVE handshake if the client's public key is one of
    ``keys.clients``. Poll :attr:`socket` and call :meth:`handle` when it is readable."""

    ENDPOINT = "inproc://zeromq.zap.01"

    def __init__(self, context: zmq.Context[Any], keys: CurveServerKeys) -> None:
        self.allowed = {zmq.utils.z85.decode(key) for key in keys.clients}
        self.socket: zmq.Socket[Any] = context.socket(zmq.REP)
        self.socket.linger = 0
        self.socket.bind(self.ENDPOINT)
        self.accepted = 0
        self.refused = 0

    def handle(self) -> None:
        """Answer one ZAP request."""
        frames = self.socket.recv_multipart()
        if len(frames) < 6:
            return self._reply(frames[1] if len(frames) > 1 else b"", b"400", b"not enough frames")
        version, request_id, _domain, _address, _identity, mechanism = frames[:6]
        if version != b"1.0":
            return self._reply(request_id, b"400", b"unknown ZAP version")
        if mechanism == b"CURVE" and len(frames) > 6 and frames[6] in self.allowed:
            self.accepted += 1
            return self._reply(request_id, b"200", b"OK", zmq.utils.z85.encode(frames[6]))
        self.refused += 1
        return self._reply(request_id, b"400", b"client key not accepted")

    def _reply(self, request_id: bytes, code: bytes, text: bytes, user: bytes = b"") -> None:
        self.socket.send_multipart([b"1.0", request_id, code, text, user, b""])

    def close(self) -> None:
        self.socket.close(linger=0)
