"""``wbc view LOG``: a saved log's replay, served over HTTP on loopback.

:func:`log_robot` finds the robot a log was recorded with, :func:`make_server` serves one page (the same HTML
that :func:`~wbc.replay.write_replay` writes) at ``/`` until it is shut down.
"""

from __future__ import annotations

from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer

from wbc.errors import RecordError
from wbc.robot import Robot
from wbc.robots import load_robot, shipped_robots
from wbc.sim.record import Record, coordinate_names

LOOPBACK = "127.0.0.1"


def log_robot(record: Record, robot: str | None = None) -> Robot:
    """The robot of a log: ``robot`` (a shipped name or a robot file) when given, else the log's
    ``meta["robot"]``, else (a CSV log keeps no meta) the one shipped robot whose coordinate names are the
    log's. Raises :class:`~wbc.errors.RecordError` when none is found."""
    name = robot or record.meta.get("robot")
    if name:
        return load_robot(name)
    if record.names is not None:
        matches = [r for r in (load_robot(n) for n in shipped_robots()) if coordinate_names(r).q == record.names.q]
        if len(matches) == 1:
            return matches[0]
    raise RecordError("the log does not say which robot it is of (a CSV log keeps no meta) and its coordinates "
                      f"match no single shipped robot ({', '.join(shipped_robots())}); name it (wbc view LOG "
                      "--robot NAME_OR_FILE)")


class _Page(BaseHTTPRequestHandler):
    """``GET /`` (or ``/index.html``): the page; anything else: 404."""

    page: bytes = b""

    def do_GET(self) -> None:
        if self.path.split("?", 1)[0] not in ("/", "/index.html"):
            self.send_error(404, "the replay is at /")
            return
        self.send_response(200)
        self.send_header("Content-Type", "text/html; charset=utf-8")
        self.send_header("Content-Length", str(len(self.page)))
        self.send_header("Cache-Control", "no-store")
        self.end_headers()
        self.wfile.write(self.page)

    def log_message(self, format: str, *args: object) -> None:
        pass  # quiet: the command prints its address once


def make_server(page: str, host: str = LOOPBACK, port: int = 8000) -> ThreadingHTTPServer:
    """A server of ``page`` (HTML) at ``http://host:port/``, bound and not yet serving (``port`` 0: a free one,
    see ``server.server_address``); ``server.serve_forever()`` serves it (in a thread of its own in tests)."""
    handler = type("ReplayPage", (_Page,), {"page": page.encode("utf-8")})
    return ThreadingHTTPServer((host, port), handler)


def serve_until_interrupted(server: ThreadingHTTPServer) -> None:
    """Serve until Ctrl-C, then close the server."""
    try:
        server.serve_forever()
    except KeyboardInterrupt:
        pass
    finally:
        server.server_close()
