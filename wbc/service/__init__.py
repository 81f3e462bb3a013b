"""The control service: ``wbc serve`` puts a stack behind a ZeroMQ socket (``docs/protocol.md``).

============================  ===========================================================
:mod:`wbc.service.protocol`   messages, fields, encoding and checks (version 1)
:mod:`wbc.service.operations` what a tick and each operation do to the controller
:mod:`wbc.service.server`     the one-thread ROUTER loop: drivers, freshness, budget, watchdog
:mod:`wbc.service.client`     :class:`Client` (DEALER) and :class:`TelemetrySubscriber`
:mod:`wbc.service.log`        the session log and its bit-for-bit replay
:mod:`wbc.service.security`   loopback by default, CURVE keys for remote clients
============================  ===========================================================
"""

from wbc.service.client import Ack, Client, Command, TelemetrySubscriber
from wbc.service.protocol import PROTOCOL_VERSION

__all__ = ["PROTOCOL_VERSION", "Ack", "Client", "Command", "TelemetrySubscriber"]
