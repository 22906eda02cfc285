"""The embedded default bus, started and stopped by the orchestrator (no setup, no kernel CAN
support), over one of two transports (``TRANSPORTS``; ``docs/bus.md``, "Transports"):

* ``remote``: a python-can-remote server on 127.0.0.1, ephemeral port, with the ``virtual``
  backend. Clients connect with ``interface="remote"``, ``channel=server.url`` and
  ``ignore_config=True`` (without it python-can forwards the user's CAN_* settings to the
  server's bus). Pitfalls measured on this kind of machine
  (``docs/sources.md, "Virtual CAN where the kernel has no SocketCAN"``): the server must be told 127.0.0.1 (it
  listens on 0.0.0.0 otherwise); ``shutdown`` waits for the server's poll interval (0.5 s
  unless told otherwise: ``SHUTDOWN_POLL_S``).
* ``exohil``: the project's own interface (``bus/unix_bus.py``), a hub on an abstract Unix
  socket; clients connect with ``interface="exohil"``, ``channel=<the hub's channel>``.
"""
from __future__ import annotations

import threading
import uuid

import can

from exohil.bus.unix_bus import TapBus, UnixHub
from exohil.dbc.cia402 import SYNC_ID
from exohil.record.stage_budget import StageBudget

SHUTDOWN_POLL_S = 0.02
TRANSPORTS = ("remote", "exohil")        # also the python-can interface names their clients open
DEFAULT_TRANSPORT = "exohil"
HUB_STAGES = ("wait for frames", "forward")     # the hub thread's cycle budget, SYNC to SYNC


class EmbeddedBus:
    """Context manager running the server in a daemon thread."""

    def __init__(self, channel: str | None = None, transport: str = DEFAULT_TRANSPORT, allow_any_user: bool = False):
        if transport not in TRANSPORTS:
            raise ValueError(f"bus transport {transport!r}: expected one of {', '.join(TRANSPORTS)}")
        self.transport = transport
        # the name must not end in digits: python-can's BLF and ASC writers read a trailing
        # number as the channel number (can.util.channel2int), and BLF stores it in 16 bits, so
        # "exohil-a1234567" failed the log (seen in CI as a bus.blf with 0 frames)
        self.channel = channel or f"exohil-{uuid.uuid4().hex[:8]}-bus"
        self._server = None
        self._thread = None
        self._hub = None
        self._stats: dict = {}                   # the hub's counters once it ended
        self.allow_any_user = allow_any_user     # the hub takes nodes of every local user (default: its own)

    def __enter__(self) -> "EmbeddedBus":
        if self.transport == "exohil":
            hub = UnixHub(self.channel, allow_any_user=self.allow_any_user)
            hub.budget, hub.cycle_id = StageBudget(HUB_STAGES), SYNC_ID      # the hub's cycle budget
            self._hub = hub.__enter__()
            return self
        from can_remote.server import RemoteServer
        self._server = RemoteServer("127.0.0.1", 0, interface="virtual", channel=self.channel)
        # socketserver polls for shutdown every poll_interval (0.5 s by default: half a second
        # added to every rehearsal's end)
        self._thread = threading.Thread(target=self._server.serve_forever, kwargs={"poll_interval": SHUTDOWN_POLL_S},
                                        name="can-remote", daemon=True)
        self._thread.start()
        return self

    @property
    def url(self) -> str:
        """Where a client connects: the server's websocket URL, or the hub's channel."""
        return self.channel if self._hub is not None else f"ws://127.0.0.1:{self._server.server_port}/"

    @property
    def client_interface(self) -> str:
        """The python-can interface of the clients: the transport's own name."""
        return self.transport

    @property
    def client_channel(self) -> str:
        return self.url

    def local_bus(self) -> can.BusABC:
        """A bus in this process that sees every frame: a ``virtual`` bus on the remote server's
        own channel (without another websocket: the cheap way to log), or the hub's tap."""
        if self._hub is not None:
            return TapBus(self._hub)
        return can.Bus(interface="virtual", channel=self.channel, ignore_config=True)

    @property
    def dropped_frames(self) -> int:
        """Frames the hub could not hand to a node that did not read (0 for ``remote``, which
        queues without bound); also after the bus ended."""
        return self.hub_stats.get("dropped", 0)

    @property
    def hub_stats(self) -> dict:
        """The hub's counters (``UnixHub.stats``: frames forwarded and dropped, connections
        refused, accept errors, malformed datagrams); {} for ``remote``; also after the end."""
        return self._hub.stats() if self._hub is not None else dict(self._stats)

    def __exit__(self, *exc) -> None:
        if self._hub is not None:
            self._stats = self._hub.stats()
            self._hub.__exit__(*exc)
            self._hub = None
        if self._server is not None:
            self._server.shutdown()
            self._server.server_close()
            self._server = None
