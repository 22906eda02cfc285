"""The exohil hub against hostile clients (issue 24, item 3): a connection flood that exhausts
its file descriptors, more nodes than a bus carries, another user, datagrams no CAN controller
could send, idle nodes that never read, and a hub that stops reading (a node's send ends in
a bus error, not a hang)."""
import os
import resource
import socket
import struct
import subprocess
import sys
import threading
import time
import uuid

import can
import pytest

from exohil.bus.unix_bus import ADDRESS_PREFIX, HEADER, WELCOME, UnixBus, UnixHub, is_can_frame


@pytest.fixture
def channel():
    return f"hostile-{uuid.uuid4().hex[:8]}-bus"


def exchange(channel, n=20) -> int:
    """Frames one fresh node sends that another fresh node receives."""
    a, b = UnixBus(channel), UnixBus(channel)
    try:
        for i in range(n):
            a.send(can.Message(arbitration_id=0x181, data=bytes([i]), is_extended_id=False))
        got, end = 0, time.monotonic() + 10
        while got < n and time.monotonic() < end:
            got += b.recv(0.2) is not None
        return got
    finally:
        a.shutdown()
        b.shutdown()


def raw_client(channel) -> socket.socket:
    s = socket.socket(socket.AF_UNIX, socket.SOCK_SEQPACKET)
    s.connect(ADDRESS_PREFIX + channel)
    return s


def test_a_connection_flood_past_the_hubs_file_descriptors_is_survived(channel):
    def few_fds():                                   # the hub's process runs out of descriptors
        resource.setrlimit(resource.RLIMIT_NOFILE, (40, resource.getrlimit(resource.RLIMIT_NOFILE)[1]))
    server = subprocess.Popen([sys.executable, "-m", "exohil.bus.serve", "--transport", "exohil"], text=True,
                              stdout=subprocess.PIPE, stderr=subprocess.PIPE, preexec_fn=few_fds)
    clients = []
    try:
        hub = server.stdout.readline().strip()
        for _ in range(1000):                        # 1 000 connections, held open
            clients.append(raw_client(hub))
        time.sleep(0.5)
        for c in clients:
            c.close()
        clients = []
        time.sleep(0.2)
        assert server.poll() is None and exchange(hub) == 20      # it still serves
    finally:
        for c in clients:
            c.close()
        server.terminate()
        _, err = server.communicate(timeout=30)
    stats = dict(part.rsplit(" ", 1) for part in err.strip().splitlines()[-1][len("hub: "):].split(", "))
    assert int(stats["accept_errors"]) > 0 and "Traceback" not in err, err


def test_a_node_beyond_the_limit_is_refused_at_once(channel):
    with UnixHub(channel, max_nodes=3) as hub:
        nodes = [UnixBus(channel) for _ in range(3)]
        try:
            with pytest.raises(can.CanInitializationError, match="refused"):   # closed at once, not
                UnixBus(channel)                                                # the accept wait's end
            assert hub.refused == 1
        finally:
            for n in nodes:
                n.shutdown()


@pytest.mark.skipif(os.getuid() != 0, reason="needs root to connect as another user")
@pytest.mark.parametrize("allow", [False, True])
def test_another_users_node_is_refused_unless_allowed(channel, allow):
    with UnixHub(channel, allow_any_user=allow) as hub:
        code = ("import os, sys, socket; os.setuid(65534); s = socket.socket(socket.AF_UNIX, socket.SOCK_SEQPACKET); "
                f"s.connect({ADDRESS_PREFIX + channel!r}); s.settimeout(5); "
                f"sys.exit(0 if s.recv(128) == {WELCOME!r} else 3)")
        result = subprocess.run([sys.executable, "-c", code], timeout=60)
        assert result.returncode == (0 if allow else 3)
        assert hub.refused == (0 if allow else 1)


def frame(arbitration_id=0x181, flags=0, length=None, data=b"\x01\x02"):
    return HEADER.pack(0.0, arbitration_id, flags, len(data) if length is None else length) + data


@pytest.mark.parametrize("raw", [
    frame(arbitration_id=0x800),                              # 12 bits in a standard frame
    frame(arbitration_id=0x20000000, flags=1),                # 30 bits in an extended one
    frame(length=255, data=b"\x00" * 8),                      # DLC 255
    frame(data=b"\x00" * 114),                                # a 114-byte classic frame
    frame(length=5, data=b"\x00" * 2),                        # a length that is not the data's
    frame(flags=1 << 3, data=b"\x00" * 10),                   # an FD length FD does not have
    frame(flags=1 << 7),                                      # an unknown flag
    frame(flags=1 << 1, data=b"\x00"),                        # a remote frame with data
    b"\x01\x02\x03"])                                         # not even a header
def test_a_datagram_no_can_controller_could_send_is_dropped_and_counted(channel, raw):
    assert not is_can_frame(raw)
    with UnixHub(channel) as hub:
        listener, bad = UnixBus(channel), raw_client(channel)
        try:
            assert bad.recv(128) == WELCOME
            bad.send(raw)
            bad.send(frame())                                 # a good one after it
            got = listener.recv(5.0)
            assert got is not None and got.arbitration_id == 0x181 and bytes(got.data) == b"\x01\x02"
            assert listener.recv(0.2) is None and hub.malformed == 1
        finally:
            listener.shutdown()
            bad.close()


def test_idle_nodes_cost_their_frames_not_the_others(channel):
    with UnixHub(channel) as hub:
        idle = [raw_client(channel) for _ in range(40)]       # connected, never read
        try:
            a, b = UnixBus(channel), UnixBus(channel)
            sent = 5000                                        # more than an idle node's queue holds
            received = 0
            for i in range(sent):
                a.send(can.Message(arbitration_id=0x181, data=struct.pack("<I", i), is_extended_id=False))
                while (m := b.recv(0)) is not None:
                    received += 1
            end = time.monotonic() + 10
            while received < sent and time.monotonic() < end:
                received += b.recv(0.2) is not None
            assert received == sent                           # the reading node lost nothing
            assert hub.dropped >= 40 * (sent - 1000)           # the idle ones lost theirs
            a.shutdown()
            b.shutdown()
        finally:
            for c in idle:
                c.close()


def test_a_send_to_a_hub_that_stopped_reading_ends_in_a_bus_error(channel):
    listener = socket.socket(socket.AF_UNIX, socket.SOCK_SEQPACKET)
    listener.bind(ADDRESS_PREFIX + channel)
    listener.listen(1)
    accepted = []

    def accept_and_never_read():
        peer, _ = listener.accept()
        accepted.append(peer)                                 # kept open
        peer.send(WELCOME)
    threading.Thread(target=accept_and_never_read, daemon=True).start()
    node = UnixBus(channel)                                   # a "hub" that accepts and never reads
    errors = []

    def flood():
        try:
            for _ in range(100_000):
                node.send(can.Message(arbitration_id=0x181, data=b"\x00" * 8, is_extended_id=False))
        except can.CanOperationError as err:
            errors.append(str(err))
    sender = threading.Thread(target=flood, daemon=True)
    sender.start()
    sender.join(60)
    try:
        assert not sender.is_alive() and errors and "took no frame" in errors[0]
    finally:
        node.shutdown()
        listener.close()
