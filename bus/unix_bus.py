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

import collections
import os
import select
import selectors
import socket
import struct
import sys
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
#: each node's queue in the hub (its socket's send buffer): as SocketCAN's default socket receive
#: buffer (net.core.rmem_default, 212 992 bytes): about 400 frames before a node that does not
#: read loses frames, as a CAN controller whose receive queue overflows
SEND_BUFFER_BYTES = 212_992
#: the most nodes a hub takes: CANopen addresses 127 nodes, and a tool or two listen besides (an
#: ISO 11898-2 segment carries typically up to 110 transceivers); a connection beyond is closed at
#: once (counted). A node that never reads costs the hub no system call per frame (it is skipped
#: while its queue is full), and its queue at most SEND_BUFFER_BYTES of kernel memory
MAX_NODES = 128
#: how long a node's send may wait for the hub to take a frame before the bus counts as lost (s):
#: a hub that stopped reading (gone, or its thread dead) ends in bus_lost, not in a hang
SEND_TIMEOUT_S = 2.0
WELCOME = b"\x00"                # the hub's first datagram to a node it accepted (shorter than any frame)
CLOSING = b"\x01"                # the hub's last datagram to every node when it closes in order (a lost
                                 # hub sends none: its nodes see the bus lost)
TAKES_BURSTS = b"\x02"           # a node's datagram to the hub: deliver my frames in bursts (``bursts=True``)
ON_HUB_CLOSE = ("exit", "raise")  # what a node does on CLOSING: end the process (python-can's tools), or raise
CONNECT_TIMEOUT_S = 5.0
PEERCRED = struct.Struct("3i")   # struct ucred: pid, uid, gid
FD_LENGTHS = frozenset((*range(9), 12, 16, 20, 24, 32, 48, 64))
KNOWN_FLAGS = (1 << 7) - 1
#: a node may hand the hub several frames in one datagram (``UnixBus.send_burst``: one system call
#: and one hub wake-up instead of one per frame); the hub puts them on the wire one after the other
#: and delivers each to the other nodes as a datagram of its own, so every reader sees ordinary frames
MAX_BURST = 32
MAX_DATAGRAM = MAX_BURST * (HEADER.size + 64)
#: the interpreter's switch interval while a hub serves in this process: the hub thread waits at most
#: this long for the interpreter lock when another thread of the process (the log writer draining
#: the tap, the orchestrator) holds it, instead of Python's default 5 ms (which showed as lock-step
#: cycles of 1.5-3 ms at the 99th percentile)
HUB_SWITCH_INTERVAL_S = 0.0002
TAP_POLL_S = 0.005           # the log tap's reader looks this often when it has read everything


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


def is_can_frame(raw: bytes) -> bool:
    """Could a CAN controller have sent this datagram? An identifier of 11 bits (29 extended),
    a classic length of 0-8 (FD: 0-8, 12, 16, 20, 24, 32, 48, 64) that matches the data, no
    data in a remote frame, no unknown flag."""
    if len(raw) < HEADER.size:
        return False
    _, arbitration_id, flags, length = HEADER.unpack_from(raw)
    data = len(raw) - HEADER.size
    if flags & ~KNOWN_FLAGS or arbitration_id > (0x1FFFFFFF if flags & EXTENDED else 0x7FF):
        return False
    if flags & REMOTE:
        return data == 0 and length <= 8 and not flags & FD
    return data == length and (length in FD_LENGTHS if flags & FD else length <= 8)


def split_burst(raw: bytes) -> list[bytes] | None:
    """The frames of a datagram (one, or a burst of up to ``MAX_BURST`` back to back), or None
    when any part of it is not a frame a CAN controller could send (the whole datagram is then
    malformed)."""
    if len(raw) >= HEADER.size and is_can_frame(raw):
        return [raw]
    frames, i = [], 0
    while i < len(raw):
        if len(raw) - i < HEADER.size or len(frames) == MAX_BURST:
            return None
        _, _, flags, length = HEADER.unpack_from(raw, i)
        end = i + HEADER.size + (0 if flags & REMOTE else length)
        piece = raw[i:end]
        if end > len(raw) or not is_can_frame(piece):
            return None
        frames.append(piece)
        i = end
    return frames or None


class UnixHub:
    """The wire: a context manager serving ``channel`` in a daemon thread until it exits.

    Hardened against what a CAN wire never sees: a connection beyond ``max_nodes`` or from
    another user (``SO_PEERCRED``; ``allow_any_user`` opens it) is closed at once
    (``refused``); an ``accept`` that fails (no file descriptors left) is counted
    (``accept_errors``) and the hub serves on; a datagram no CAN controller could send is
    dropped (``malformed``). A node whose queue is full loses frames (``dropped``) without
    the hub trying each one: it is skipped until its socket takes data again."""

    def __init__(self, channel: str, max_nodes: int = MAX_NODES, allow_any_user: bool = False):
        self.channel = channel
        self.max_nodes, self.allow_any_user = max_nodes, allow_any_user
        self.dropped = 0                 # frames a node did not take in time (its buffer was full)
        self.forwarded = 0
        self.refused = 0                 # connections closed at once: over the limit, or another user
        self.accept_errors = 0
        self.malformed = 0               # datagrams no CAN controller could send
        self._listener = socket.socket(socket.AF_UNIX, socket.SOCK_SEQPACKET)
        self._wake_r, self._wake_w = os.pipe()
        self._spare = os.open(os.devnull, os.O_RDONLY)   # given up to accept (and close) when no fd is left
        self._thread = threading.Thread(target=self._serve, name="exohil-can-hub", daemon=True)
        self._nodes: list[socket.socket] = []
        self._stalled: set[socket.socket] = set()       # nodes whose queue is full: skipped until writable
        self._reading: list[socket.socket] = []         # the others
        self._bursts: set[socket.socket] = set()         # nodes that take several frames per datagram
        self._taps: list[collections.deque] = []
        self.budget = None               # a StageBudget (record/stage_budget.py) of ("wait", "forward"), and the
        self.cycle_id = None             # identifier whose frame ends a cycle of it (the rig: SYNC); set by its owner

    def stats(self) -> dict:
        out = {"nodes": len(self._nodes), "forwarded": self.forwarded, "dropped": self.dropped,
               "refused": self.refused, "accept_errors": self.accept_errors, "malformed": self.malformed}
        if self.budget is not None:
            out["budget_us"] = self.budget.summary()
        return out

    def __enter__(self) -> "UnixHub":
        try:
            self._listener.bind(address(self.channel))
        except OSError as err:
            self._listener.close()
            raise can.CanInitializationError(f"exohil bus {self.channel!r}: {err.strerror or err}") from None
        self._listener.listen(64)
        self._switch_interval = sys.getswitchinterval()
        sys.setswitchinterval(HUB_SWITCH_INTERVAL_S)
        self._thread.start()
        return self

    def __exit__(self, *exc) -> None:
        """Close in order: every node gets CLOSING, then its connection closes."""
        os.write(self._wake_w, b"x")
        self._thread.join(timeout=2.0)
        sys.setswitchinterval(self._switch_interval)
        for s in (self._listener, *self._nodes):
            s.close()
        for fd in (self._wake_r, self._wake_w, self._spare):
            if fd >= 0:
                os.close(fd)

    def _accept(self, sel) -> None:
        """One connection: a node on the bus from its WELCOME on, or closed at once."""
        try:
            node, _ = self._listener.accept()
        except (BlockingIOError, InterruptedError):
            return
        except OSError:                  # EMFILE / ENFILE: free the spare fd, take the connection, close it
            self.accept_errors += 1
            if self._spare >= 0:
                os.close(self._spare)
                try:
                    self._listener.accept()[0].close()
                except OSError:
                    pass
                self._spare = os.open(os.devnull, os.O_RDONLY)
            return
        _, uid, _ = PEERCRED.unpack(node.getsockopt(socket.SOL_SOCKET, socket.SO_PEERCRED, PEERCRED.size))
        if len(self._nodes) >= self.max_nodes or (uid != os.getuid() and not self.allow_any_user):
            self.refused += 1
            node.close()
            return
        node.setblocking(False)
        node.setsockopt(socket.SOL_SOCKET, socket.SO_SNDBUF, SEND_BUFFER_BYTES)
        self._nodes.append(node)
        self._regroup()
        node.send(WELCOME)               # the node is on the bus from here: it sees every later frame
        sel.register(node, selectors.EVENT_READ)

    def _regroup(self) -> None:
        """The nodes frames are sent to: every node whose queue is not full, in connection order."""
        self._reading = [n for n in self._nodes if n not in self._stalled]

    def _serve(self) -> None:
        sel = selectors.DefaultSelector()
        try:
            self._forward(sel)
        finally:                         # also on an error in this thread: every node sees the bus lost
            sel.close()
            for node in self._nodes:
                node.close()
            self._nodes = []

    def _forward(self, sel) -> None:
        sel.register(self._listener, selectors.EVENT_READ)
        sel.register(self._wake_r, selectors.EVENT_READ)
        stalled, budget = self._stalled, self.budget
        while True:
            if budget is not None:
                budget.enter(0)                  # waiting in select
            ready = sel.select()
            if budget is not None:
                budget.enter(1)                  # receiving, stamping, forwarding
            for key, events in ready:
                src = key.fileobj
                if src is self._listener:
                    self._accept(sel)
                    continue
                if src == self._wake_r:          # closing in order: announced to every node
                    for node in self._nodes:
                        try:
                            node.send(CLOSING)
                        except OSError:          # a full queue or a node gone: it sees the bus lost
                            pass
                    return
                if events & selectors.EVENT_WRITE:       # a stalled node read again: frames go to it again
                    stalled.discard(src)
                    sel.modify(src, selectors.EVENT_READ)
                    self._regroup()
                    if not events & selectors.EVENT_READ:
                        continue
                try:
                    raw = src.recv(MAX_DATAGRAM)
                except (BlockingIOError, InterruptedError):
                    continue
                except ConnectionResetError:     # the node closed with frames unread: reported once, and
                    continue                     # what it sent before is still queued (then the end)
                except OSError:
                    raw = b""
                if not raw:                      # the node closed its end
                    sel.unregister(src)
                    self._nodes.remove(src)
                    stalled.discard(src)
                    self._bursts.discard(src)
                    self._regroup()
                    src.close()
                    continue
                if raw == TAKES_BURSTS:
                    self._bursts.add(src)
                    continue
                frames = split_burst(raw)
                if frames is None:               # not a frame a controller could send: not on the wire
                    self.malformed += 1
                    continue
                self._forward_frames(src, frames, sel)

    def _forward_frames(self, src, frames: list[bytes], sel) -> None:
        """A datagram's frames (one, or a burst) on the wire: each stamped in turn and tapped; a
        node that takes bursts gets them in one datagram, any other node one datagram per frame;
        the sender its own frames only if it asked for them. A node whose queue is full loses
        what it did not take and is skipped until it reads again."""
        header, clock, stalled, budget = HEADER, time.time, self._stalled, self.budget
        stamped, echoed = [], []
        for raw in frames:
            _, arbitration_id, flags, length = header.unpack_from(raw)
            if budget is not None and arbitration_id == self.cycle_id:
                budget.cycle_done()
            now = clock()
            stamped.append(header.pack(now, arbitration_id, flags & ~ECHO, length) + raw[header.size:])
            if flags & ECHO:
                echoed.append(header.pack(now, arbitration_id, flags, length) + raw[header.size:])
            for tap in self._taps:
                tap.append(stamped[-1])
        self.forwarded += len(frames)
        if stalled:
            self.dropped += len(frames) * len(stalled) - (len(frames) - len(echoed)) * (src in stalled)
        newly_stalled = False
        for node in self._reading:
            out = echoed if node is src else stamped
            if not out:
                continue
            datagrams = [b"".join(out)] if node in self._bursts else out
            for i, datagram in enumerate(datagrams):
                try:
                    node.send(datagram)
                except (BlockingIOError, InterruptedError):
                    self.dropped += len(out) if len(datagrams) == 1 else len(datagrams) - i
                    stalled.add(node)
                    sel.modify(node, selectors.EVENT_READ | selectors.EVENT_WRITE)
                    newly_stalled = True
                    break
                except OSError:
                    break
        if newly_stalled:
            self._regroup()


class UnixBus(can.BusABC):
    """A node on the hub of ``channel`` (python-can interface ``exohil``).

    ``on_hub_close``: when the hub closes in order (the end of a rehearsal, ``exohil.bus.serve``
    stopped), ``"exit"`` (the default, for python-can's tools attached to a run: ``can.logger``,
    ``can.viewer`` end as on Ctrl-C, their files flushed) says so in one line on stderr and raises
    ``SystemExit(0)``; ``"raise"`` (the rig's own nodes) raises ``CanOperationError`` as for a
    lost bus. A hub that dies without closing is always a ``CanOperationError``.

    ``bursts``: the hub may deliver several frames in one datagram (a burst a node sent with
    ``send_burst``): fewer system calls and wake-ups per cycle; ``recv`` still returns them one
    by one, but ``fileno()`` is then not readable for the rest of a burst already read, so a
    caller that selects on it must drain ``recv(0)`` first. Off by default (python-can's asyncio
    users select on ``fileno``); the rig's own nodes turn it on (``bus/connect.py``)."""

    def __init__(self, channel: str, receive_own_messages: bool = False, on_hub_close: str = "exit",
                 bursts: bool = False, **kwargs):
        if on_hub_close not in ON_HUB_CLOSE:
            raise ValueError(f"on_hub_close {on_hub_close!r}: expected one of {', '.join(ON_HUB_CLOSE)}")
        self.channel_info = f"exohil hub {channel}"
        self._channel = channel
        self._on_hub_close = on_hub_close
        self._echo = receive_own_messages      # own frames come back from the hub, in its order
        self._queued: collections.deque = collections.deque()   # the rest of a burst the hub delivered
        self._sock = socket.socket(socket.AF_UNIX, socket.SOCK_SEQPACKET)
        try:
            self._sock.connect(address(channel))
        except OSError as err:
            self._sock.close()
            self._is_shutdown = True           # never opened: nothing for python-can to warn about at collection
            raise can.CanInitializationError(f"no exohil bus {channel!r} on this machine "
                                             f"({err.strerror or err}): start it with python -m exohil.bus.serve "
                                             f"--transport exohil, or let exohil rehearse start it") from None
        # connected once the hub has accepted: from then on this node receives every frame
        ready = select.select([self._sock], [], [], CONNECT_TIMEOUT_S)[0]
        first = self._sock.recv(128) if ready else None
        if first != WELCOME:
            self._sock.close()
            self._is_shutdown = True
            raise can.CanInitializationError(
                f"exohil bus {channel!r}: " + (f"the hub did not accept within {CONNECT_TIMEOUT_S:g} s" if first is None
                                               else f"the hub refused this node (more than {MAX_NODES} nodes, or "
                                                    f"another user's hub)"))
        if bursts:            # the hub may hand this node several frames per datagram (fewer wake-ups);
            self._sock.send(TAKES_BURSTS)      # recv still returns them one by one
        super().__init__(channel=channel, **kwargs)

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        """Hand the frame to the hub; waits while the hub's receive buffer is full (a CAN
        controller's transmit queue), up to ``timeout`` s (default ``SEND_TIMEOUT_S``), then
        the bus counts as lost (``CanOperationError``)."""
        self._send_datagram(encode(msg, msg.timestamp or time.time(), self._echo),
                            SEND_TIMEOUT_S if timeout is None else timeout)

    def _send_datagram(self, raw: bytes, timeout: float) -> None:
        """One datagram to the hub, waiting up to ``timeout`` s while its buffer is full."""
        try:
            try:
                self._sock.send(raw, socket.MSG_DONTWAIT)
                return
            except BlockingIOError:
                pass
            if not select.select([], [self._sock], [], timeout)[1]:
                raise can.CanOperationError(f"exohil bus {self._channel!r}: the hub took no frame for {timeout:g} s")
            self._sock.send(raw)
        except OSError as err:
            raise can.CanOperationError(f"exohil bus {self._channel!r}: {err.strerror or err}") from None

    def send_burst(self, msgs) -> None:
        """Several frames in one datagram, in order (at most ``MAX_BURST``; more go as several
        bursts): the hub puts them on the wire back to back and every other node receives them
        as ordinary frames. Errors as ``send``."""
        msgs = list(msgs)
        for i in range(0, len(msgs), MAX_BURST):
            part = msgs[i:i + MAX_BURST]
            if len(part) == 1:
                self.send(part[0])
                continue
            self._send_datagram(b"".join(encode(m, m.timestamp or time.time(), self._echo) for m in part),
                                SEND_TIMEOUT_S)

    def _recv_internal(self, timeout: float | None):
        if self._queued:                        # the rest of a burst
            return decode(self._queued.popleft(), self._channel), False
        try:
            # the socket stays blocking (for send): a poll (timeout 0, the drain after each frame)
            # is one non-blocking recv; a wait is a select, to the µs
            if timeout == 0:
                raw = self._sock.recv(MAX_DATAGRAM, socket.MSG_DONTWAIT)
            elif timeout is not None and not select.select([self._sock], [], [], timeout)[0]:
                return None, False
            else:
                raw = self._sock.recv(MAX_DATAGRAM)
        except BlockingIOError:
            return None, False
        except OSError as err:
            raise can.CanOperationError(f"exohil bus {self._channel!r}: {err.strerror or err}") from None
        if not raw:
            raise can.CanOperationError(f"exohil bus {self._channel!r}: the hub closed the bus")
        if raw == CLOSING:
            self._hub_closed()
        _, _, flags, length = HEADER.unpack_from(raw)
        if len(raw) > HEADER.size + (0 if flags & REMOTE else length):   # a burst (to a node that asked)
            frames = split_burst(raw) or [raw]
            self._queued.extend(frames[1:])
            raw = frames[0]
        return decode(raw, self._channel), False

    def _hub_closed(self):
        what = f"exohil bus {self._channel!r}: the hub closed the bus (its run ended)"
        if self._on_hub_close == "raise":
            raise can.CanOperationError(what)
        print(what, file=sys.stderr, flush=True)
        raise SystemExit(0)

    def fileno(self) -> int:
        return self._sock.fileno()

    def shutdown(self) -> None:
        super().shutdown()
        self._sock.close()


class TapBus(can.BusABC):
    """Every frame of a hub, in the hub's process, without a socket: the rehearsal's log tap.
    Its queue is unbounded, so the log never loses a frame to a reader that fell behind (a
    socket node would, like a CAN controller); receive only.

    The hub appends to a deque and wakes no one: the reader polls it every ``TAP_POLL_S`` when
    it is empty and then takes everything queued. A queue that signalled each frame woke the
    logging thread up to ten times a cycle, each time taking the interpreter lock from the
    hub's thread in the same process (lock-step measured 10-15 % faster without)."""

    def __init__(self, hub: UnixHub, **kwargs):
        self.channel_info = f"exohil hub {hub.channel} (tap)"
        self._hub, self._channel = hub, hub.channel
        self._queue: collections.deque = collections.deque()
        hub._taps.append(self._queue)
        super().__init__(channel=hub.channel, **kwargs)

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        raise can.CanOperationError("the exohil hub's tap is receive only")

    def _recv_internal(self, timeout: float | None):
        q = self._queue
        if not q and timeout != 0:
            deadline = None if timeout is None else time.monotonic() + timeout
            while not q:
                left = TAP_POLL_S if deadline is None else min(TAP_POLL_S, deadline - time.monotonic())
                if left <= 0:
                    return None, False
                time.sleep(left)
        try:
            raw = q.popleft()
        except IndexError:
            return None, False
        return decode(raw, self._channel), False

    def shutdown(self) -> None:
        if self._queue in self._hub._taps:
            self._hub._taps.remove(self._queue)
        super().shutdown()
