"""The project's own python-can interface, ``exohil``: a CAN bus over Unix-domain sockets.

One hub (:class:`UnixHub`, a thread of the process that starts it) stands for the wire: every
node connects to it with a ``SOCK_SEQPACKET`` socket (one datagram per frame, message
boundaries kept), sends its frames to it, and the hub forwards each frame to every other node
in the order it received them, stamped with the time it did (``time.time()``: the hub's order is
the bus's order, and its stamp the time the frame was on the bus). A node that does not read
loses frames, as a CAN controller whose receive buffer overflows does; it never stalls the
hub or the other nodes (``UnixHub.dropped`` counts them). In the hub's own process a
:class:`TapBus` sees every frame through an unbounded queue (the rehearsal's bus log).

Nodes open it as any python-can interface (registered through the ``can.interface`` entry
point in ``pyproject.toml``)::

    bus = can.Bus(interface="exohil", channel="exohil-1a2b3c4d-bus")

The channel names the hub: an abstract Unix socket address (Linux; no file is created, and
nothing outside this machine's network namespace can reach it). Why a project-owned
interface: python-can-remote relays every frame through a websocket server thread and a
client thread per node (four thread wake-ups and JSON-free but framed websocket hops per frame),
which bounds the lock-step rate and the 1 kHz cycle (docs/bus.md, "Transports"). python-can's
own ``virtual`` interface is in-process only and ``udp_multicast`` uses IP multicast, which this
project does not send outside a private namespace.
"""
from __future__ import annotations

import os
import queue
import select
import selectors
import socket
import struct
import threading
import time

import can

#: timestamp (s), arbitration id, flags, data length; then the data bytes
HEADER = struct.Struct("<dIBB")
EXTENDED, REMOTE, ERROR, FD, BRS, ESI, ECHO = (1 << i for i in range(7))
# ECHO: the sender asks the hub for its own frame back, in the hub's order (as SocketCAN loops a
# node's frames back in wire order): with receive_own_messages a node knows where its frame sat on
# the wire among the others
ADDRESS_PREFIX = "\0exohil-can/"
SEND_BUFFER_BYTES = 1 << 20      # asked per node; Linux caps it at net.core.wmem_max (about 200 KiB by
                                 # default: some 400 queued frames) before frames are dropped
WELCOME = b"\x00"                # the hub's first datagram to a node it accepted (shorter than any frame)
CONNECT_TIMEOUT_S = 5.0


def address(channel: str) -> str:
    if not channel or "\0" in channel or len(channel) > 80:
        raise ValueError(f"channel {channel!r}: expected a name of 1 to 80 characters")
    return ADDRESS_PREFIX + channel


def encode(msg: can.Message, timestamp: float, echo: bool = False) -> bytes:
    flags = ((EXTENDED if msg.is_extended_id else 0) | (REMOTE if msg.is_remote_frame else 0) | (ECHO if echo else 0)
             | (ERROR if msg.is_error_frame else 0) | (FD if msg.is_fd else 0)
             | (BRS if msg.bitrate_switch else 0) | (ESI if msg.error_state_indicator else 0))
    data = bytes(msg.data)
    return HEADER.pack(timestamp, msg.arbitration_id, flags, msg.dlc if msg.is_remote_frame else len(data)) + data


def decode(raw: bytes, channel: str) -> can.Message:
    timestamp, arbitration_id, flags, length = HEADER.unpack_from(raw)
    remote = bool(flags & REMOTE)
    return can.Message(timestamp=timestamp, arbitration_id=arbitration_id, is_extended_id=bool(flags & EXTENDED),
                       is_remote_frame=remote, is_error_frame=bool(flags & ERROR), is_fd=bool(flags & FD),
                       bitrate_switch=bool(flags & BRS), error_state_indicator=bool(flags & ESI),
                       dlc=length, data=None if remote else raw[HEADER.size:], channel=channel,
                       is_rx=not flags & ECHO,
                       check=False)


class UnixHub:
    """The wire: a context manager serving ``channel`` in a daemon thread until it exits."""

    def __init__(self, channel: str):
        self.channel = channel
        self.dropped = 0                 # frames a node did not take in time (its buffer was full)
        self.forwarded = 0
        self._listener = socket.socket(socket.AF_UNIX, socket.SOCK_SEQPACKET)
        self._wake_r, self._wake_w = os.pipe()
        self._thread = threading.Thread(target=self._serve, name="exohil-can-hub", daemon=True)
        self._nodes: list[socket.socket] = []
        self._taps: list[queue.SimpleQueue] = []

    def __enter__(self) -> "UnixHub":
        try:
            self._listener.bind(address(self.channel))
        except OSError as err:
            self._listener.close()
            raise can.CanInitializationError(f"exohil bus {self.channel!r}: {err.strerror or err}") from None
        self._listener.listen(64)
        self._thread.start()
        return self

    def __exit__(self, *exc) -> None:
        os.write(self._wake_w, b"x")
        self._thread.join(timeout=2.0)
        for s in (self._listener, *self._nodes):
            s.close()
        os.close(self._wake_r)
        os.close(self._wake_w)

    def _serve(self) -> None:
        sel = selectors.DefaultSelector()
        sel.register(self._listener, selectors.EVENT_READ)
        sel.register(self._wake_r, selectors.EVENT_READ)
        header, clock = HEADER, time.time
        while True:
            for key, _ in sel.select():
                src = key.fileobj
                if src is self._listener:
                    node, _ = self._listener.accept()
                    node.setblocking(False)
                    node.setsockopt(socket.SOL_SOCKET, socket.SO_SNDBUF, SEND_BUFFER_BYTES)
                    self._nodes.append(node)
                    node.send(WELCOME)           # the node is on the bus from here: it sees every later frame
                    sel.register(node, selectors.EVENT_READ)
                    continue
                if src == self._wake_r:
                    sel.close()
                    return
                try:
                    raw = src.recv(128)
                except (BlockingIOError, InterruptedError):
                    continue
                except ConnectionResetError:     # the node closed with frames unread: reported once, and
                    continue                     # what it sent before is still queued (then the end)
                except OSError:
                    raw = b""
                if not raw:                      # the node closed its end
                    sel.unregister(src)
                    self._nodes.remove(src)
                    src.close()
                    continue
                if len(raw) < header.size:       # not a frame (a foreign client's datagram): not on the wire
                    continue
                _, arbitration_id, flags, length = header.unpack_from(raw)
                now = clock()
                stamped = header.pack(now, arbitration_id, flags & ~ECHO, length) + raw[header.size:]
                echo = header.pack(now, arbitration_id, flags, length) + raw[header.size:] if flags & ECHO else None
                self.forwarded += 1
                for tap in self._taps:
                    tap.put(stamped)
                for node in self._nodes:
                    out = echo if node is src else stamped     # the sender: its own frame only if it asked
                    if out is None:
                        continue
                    try:
                        node.send(out)
                    except (BlockingIOError, InterruptedError):
                        self.dropped += 1
                    except OSError:              # a node going away: its read end reports it
                        pass


class UnixBus(can.BusABC):
    """A node on the hub of ``channel`` (python-can interface ``exohil``)."""

    def __init__(self, channel: str, receive_own_messages: bool = False, **kwargs):
        self.channel_info = f"exohil hub {channel}"
        self._channel = channel
        self._echo = receive_own_messages      # own frames come back from the hub, in its order
        self._sock = socket.socket(socket.AF_UNIX, socket.SOCK_SEQPACKET)
        try:
            self._sock.connect(address(channel))
        except OSError as err:
            self._sock.close()
            raise can.CanInitializationError(f"no exohil bus {channel!r} on this machine "
                                             f"({err.strerror or err}): start it with python -m exohil.bus.serve "
                                             f"--transport exohil, or let exohil rehearse start it") from None
        # connected once the hub has accepted: from then on this node receives every frame
        if not select.select([self._sock], [], [], CONNECT_TIMEOUT_S)[0] or self._sock.recv(128) != WELCOME:
            self._sock.close()
            raise can.CanInitializationError(f"exohil bus {channel!r}: the hub did not accept within "
                                             f"{CONNECT_TIMEOUT_S:g} s")
        super().__init__(channel=channel, **kwargs)

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        """Hand the frame to the hub; blocks while the hub's receive buffer is full (a CAN
        controller's transmit queue), up to ``timeout`` s if given."""
        raw = encode(msg, msg.timestamp or time.time(), self._echo)
        try:
            if timeout is not None and not select.select([], [self._sock], [], timeout)[1]:
                raise can.CanOperationError(f"exohil bus {self._channel!r}: transmit buffer full for {timeout} s")
            self._sock.send(raw)
        except OSError as err:
            raise can.CanOperationError(f"exohil bus {self._channel!r}: {err.strerror or err}") from None

    def _recv_internal(self, timeout: float | None):
        try:
            # the socket stays blocking (for send): a poll (timeout 0, the drain after each frame)
            # is one non-blocking recv; a wait is a select, to the µs
            if timeout == 0:
                raw = self._sock.recv(128, socket.MSG_DONTWAIT)
            elif timeout is not None and not select.select([self._sock], [], [], timeout)[0]:
                return None, False
            else:
                raw = self._sock.recv(128)
        except BlockingIOError:
            return None, False
        except OSError as err:
            raise can.CanOperationError(f"exohil bus {self._channel!r}: {err.strerror or err}") from None
        if not raw:
            raise can.CanOperationError(f"exohil bus {self._channel!r}: the hub closed the bus")
        return decode(raw, self._channel), False

    def fileno(self) -> int:
        return self._sock.fileno()

    def shutdown(self) -> None:
        super().shutdown()
        self._sock.close()


class TapBus(can.BusABC):
    """Every frame of a hub, in the hub's process, without a socket: the rehearsal's log tap.
    Its queue is unbounded, so the log never loses a frame to a reader that fell behind (a
    socket node would, like a CAN controller); receive only."""

    def __init__(self, hub: UnixHub, **kwargs):
        self.channel_info = f"exohil hub {hub.channel} (tap)"
        self._hub, self._channel = hub, hub.channel
        self._queue: queue.SimpleQueue = queue.SimpleQueue()
        hub._taps.append(self._queue)
        super().__init__(channel=hub.channel, **kwargs)

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        raise can.CanOperationError("the exohil hub's tap is receive only")

    def _recv_internal(self, timeout: float | None):
        try:
            raw = self._queue.get(timeout=timeout) if timeout != 0 else self._queue.get_nowait()
        except queue.Empty:
            return None, False
        return decode(raw, self._channel), False

    def shutdown(self) -> None:
        if self._queue in self._hub._taps:
            self._hub._taps.remove(self._queue)
        super().shutdown()
