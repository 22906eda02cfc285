"""Bursts: a node hands the hub several frames in one datagram (``UnixBus.send_burst``, what
``bus/outbox.py`` does with a node's per-cycle frames); every other node, the log tap and an
echo see ordinary frames in order; a burst with one bad frame in it is malformed as a whole."""
import time
import uuid

import can
import pytest
from conftest import recv_all

from exohil.bus.outbox import Outbox
from exohil.bus.unix_bus import HEADER, MAX_BURST, TapBus, UnixBus, UnixHub, split_burst
from exohil.record.stage_budget import StageBudget


@pytest.fixture
def channel():
    return f"test-{uuid.uuid4().hex[:8]}-bus"


def frames(n, base=0x181):
    return [can.Message(arbitration_id=base + i, data=bytes([i] * (i % 9)), is_extended_id=False) for i in range(n)]


def test_a_burst_arrives_as_ordinary_frames_in_order_at_every_node_the_tap_and_the_echo(channel):
    sent = frames(MAX_BURST + 5)                    # more than one datagram's worth
    with UnixHub(channel) as hub:
        a, b = UnixBus(channel, receive_own_messages=True), UnixBus(channel)
        tap = TapBus(hub)
        try:
            a.send_burst(sent)
            for node in (b, tap, a):
                got = recv_all(node, len(sent))
                assert [(m.arbitration_id, bytes(m.data)) for m in got] == [(m.arbitration_id, bytes(m.data)) for m in sent]
            assert all(m.is_rx for m in recv_all(b, 0)) and hub.forwarded == len(sent) and hub.malformed == 0
        finally:
            for n in (a, b, tap):
                n.shutdown()


def test_a_burst_with_one_bad_frame_is_malformed_and_none_of_it_is_on_the_wire(channel):
    good = HEADER.pack(0.0, 0x181, 0, 2) + b"\x01\x02"
    bad = HEADER.pack(0.0, 0x800, 0, 2) + b"\x01\x02"         # 12 bits in a standard identifier
    assert split_burst(good + good) == [good, good]
    assert split_burst(good + bad) is None and split_burst(good + good[:-1]) is None
    assert split_burst(good * (MAX_BURST + 1)) is None
    import socket
    from exohil.bus.unix_bus import WELCOME, address
    with UnixHub(channel) as hub:
        listener = UnixBus(channel)
        raw = socket.socket(socket.AF_UNIX, socket.SOCK_SEQPACKET)
        raw.connect(address(channel))
        try:
            assert raw.recv(128) == WELCOME
            raw.send(good + bad)
            raw.send(good)
            got = recv_all(listener, 2, timeout_s=1.0)
            assert len(got) == 1 and hub.malformed == 1
        finally:
            listener.shutdown()
            raw.close()


class Recorder:
    """A bus that takes bursts and says how the frames came."""

    def __init__(self, bursts=True):
        self.calls = []
        if bursts:
            self.send_burst = lambda msgs: self.calls.append(("burst", [m.arbitration_id for m in msgs]))

    def send(self, msg):
        self.calls.append(("one", [msg.arbitration_id]))


def test_the_outbox_keeps_the_order_and_gathers_only_what_is_corked():
    bus = Recorder()
    out = Outbox(bus)
    a, b, c, d = frames(4)
    out.send(a)
    out.cork()
    out.send(b)
    out.send(c)
    assert bus.calls == [("one", [a.arbitration_id])]
    out.flush()
    out.flush()                                    # nothing pending: nothing sent
    assert bus.calls[1:] == [("burst", [b.arbitration_id, c.arbitration_id])]
    out.cork()
    out.send(b)
    out.flush()                                    # a burst of one is a plain send
    out.cork()
    out.send(c)
    out.corked = False                             # pending, uncorked: the next send takes it along first
    out.send(d)
    assert bus.calls[2:] == [("one", [b.arbitration_id]), ("burst", [c.arbitration_id, d.arbitration_id])]


def test_without_bursts_the_outbox_sends_one_by_one_and_charges_the_send_stage():
    ticks = iter(range(0, 10 ** 6, 10))
    budget = StageBudget(("work", "send"), clock=lambda: next(ticks))
    bus = Recorder(bursts=False)
    out = Outbox(bus, budget, send_stage=1)
    out.cork()
    for f in frames(3):
        out.send(f)
    out.flush()
    assert [k for k, _ in bus.calls] == ["one"] * 3
    budget.cycle_done()
    row = budget.rows.array()[0]
    assert row[1] > 0 and row[0] > 0 and budget._current == 0


def test_a_node_that_takes_bursts_gets_one_datagram_and_reads_the_frames_one_by_one(channel):
    sent = frames(6)
    with UnixHub(channel) as hub:
        a = UnixBus(channel, receive_own_messages=True, bursts=True)
        b, plain = UnixBus(channel, bursts=True), UnixBus(channel)
        try:
            time.sleep(0.05)                               # the hub has read the nodes' wish
            a.send_burst(sent)
            b_raw = b._sock.recv(65536)                    # one datagram holds the whole burst
            assert len(b_raw) == sum(HEADER.size + len(m.data) for m in sent)
            b._queued.clear()
            for node in (a, plain):
                got = recv_all(node, len(sent))
                assert [(m.arbitration_id, bytes(m.data)) for m in got] == [(m.arbitration_id, bytes(m.data)) for m in sent]
            assert [m.is_rx for m in got] == [True] * len(sent)
            assert hub.forwarded == len(sent) and hub.dropped == 0
            a.send(sent[0])                                # a single frame stays a single frame
            m = b.recv(1.0)
            assert m is not None and m.arbitration_id == sent[0].arbitration_id and b.recv(0.05) is None
        finally:
            for n in (a, b, plain):
                n.shutdown()
