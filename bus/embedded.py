"""The embedded default bus: a python-can-remote server on 127.0.0.1, ephemeral port, with the
``virtual`` backend, started and stopped by the orchestrator (no setup, no kernel CAN support).

Clients connect with ``interface="remote"``, ``channel=server.url`` and ``ignore_config=True``
(without it python-can forwards the user's CAN_* settings to the server's bus).
Pitfalls measured on this kind of machine (``../shared/reference/virtual-can-options.md``): the
server must be told 127.0.0.1 (it listens on 0.0.0.0 otherwise); ``shutdown`` waits for the
server's poll interval (0.5 s unless told otherwise: ``SHUTDOWN_POLL_S``).
"""
from __future__ import annotations

import threading
import uuid

import can
from can_remote.server import RemoteServer

SHUTDOWN_POLL_S = 0.02


class EmbeddedBus:
    """Context manager running the server in a daemon thread."""

    def __init__(self, channel: str | None = None):
        # the name must not end in digits: python-can's BLF and ASC writers read a trailing
        # number as the channel number (can.util.channel2int), and BLF stores it in 16 bits, so
        # "exohil-a1234567" failed the log (seen in CI as a bus.blf with 0 frames)
        self.channel = channel or f"exohil-{uuid.uuid4().hex[:8]}-bus"
        self._server = None
        self._thread = None

    def __enter__(self) -> "EmbeddedBus":
        self._server = RemoteServer("127.0.0.1", 0, interface="virtual", channel=self.channel)
        # socketserver polls for shutdown every poll_interval (0.5 s by default: half a second
        # added to every rehearsal's end)
        self._thread = threading.Thread(target=self._server.serve_forever, kwargs={"poll_interval": SHUTDOWN_POLL_S},
                                        name="can-remote", daemon=True)
        self._thread.start()
        return self

    @property
    def url(self) -> str:
        return f"ws://127.0.0.1:{self._server.server_port}/"

    def local_bus(self) -> can.BusABC:
        """A ``virtual`` bus on the server's own channel, in this process: it sees every frame
        without another websocket (the cheap way to log)."""
        return can.Bus(interface="virtual", channel=self.channel, ignore_config=True)

    def __exit__(self, *exc) -> None:
        if self._server is not None:
            self._server.shutdown()
            self._server.server_close()
            self._server = None
