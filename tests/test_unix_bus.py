"""The project's own python-can interface (bus/unix_bus.py): frames, order, stamps, a node that
does not read, a hub that goes away, the entry point, a foreign CANopen stack on it, and a
rehearsal over it."""
import time
import uuid

import can
import pytest
from conftest import recv_all

from exohil.bus.connect import bus_errors
from exohil.bus.embedded import EmbeddedBus
from exohil.bus.unix_bus import SEND_BUFFER_BYTES, UnixBus, UnixHub


@pytest.fixture
def channel():
    return f"test-{uuid.uuid4().hex[:8]}-bus"


def test_every_field_of_a_frame_crosses_in_order_and_not_back_to_its_sender(channel):
    frames = [can.Message(arbitration_id=0x080, data=b"", is_extended_id=False),
              can.Message(arbitration_id=0x1ABCDE01, data=bytes(range(8)), is_extended_id=True),
              can.Message(arbitration_id=0x601, is_remote_frame=True, dlc=8, is_extended_id=False),
              can.Message(arbitration_id=0x123, data=bytes(range(64)), is_fd=True, bitrate_switch=True,
                          is_extended_id=False)]
    with UnixHub(channel) as hub:
        a, b = UnixBus(channel), UnixBus(channel)
        c = can.Bus(interface="exohil", channel=channel)        # through the can.interface entry point
        try:
            before = time.time()
            for m in frames * 50:
                a.send(m)
            for node in (b, c):
                got = recv_all(node, len(frames) * 50)
                assert len(got) == len(frames) * 50
                for sent, m in zip(frames * 50, got):
                    assert m.equals(sent, timestamp_delta=None, check_channel=False), (sent, m)
                stamps = [m.timestamp for m in got]
                assert stamps == sorted(stamps) and before <= stamps[0] <= stamps[-1] <= time.time()
            assert a.recv(0.05) is None                          # no echo by default
            assert hub.forwarded == len(frames) * 50 and hub.dropped == 0
        finally:
            for n in (a, b, c):
                n.shutdown()


def test_receive_own_messages(channel):
    with UnixHub(channel):
        a = UnixBus(channel, receive_own_messages=True)
        try:
            a.send(can.Message(arbitration_id=0x77, data=b"\x01", is_extended_id=False))
            m = a.recv(0.5)
            assert m is not None and m.arbitration_id == 0x77 and not m.is_rx
        finally:
            a.shutdown()


def test_a_node_that_does_not_read_loses_frames_and_stalls_nobody(channel):
    with UnixHub(channel) as hub:
        sender, reader, asleep = UnixBus(channel), UnixBus(channel), UnixBus(channel)
        try:
            n = 3 * SEND_BUFFER_BYTES // 64            # well past what the sleeping node's buffer holds
            got = 0
            start = time.monotonic()
            for k in range(n):
                sender.send(can.Message(arbitration_id=0x100, data=k.to_bytes(4, "little"), is_extended_id=False))
                while reader.recv(0) is not None:
                    got += 1
            got += len(recv_all(reader, n - got))
            assert got == n                                   # the reading node lost nothing
            assert time.monotonic() - start < 60
            assert hub.dropped > 0                            # the sleeping one lost frames
            first = asleep.recv(0.5)
            assert first is not None and int.from_bytes(first.data, "little") == 0    # kept the oldest
        finally:
            for b in (sender, reader, asleep):
                b.shutdown()


def test_a_hub_that_closes_is_a_bus_error_for_the_rigs_nodes_and_a_missing_hub_is_one_line(channel):
    hub = UnixHub(channel).__enter__()
    node = UnixBus(channel, on_hub_close="raise")
    hub.__exit__(None, None, None)
    with pytest.raises(bus_errors(), match="the hub closed the bus \\(its run ended\\)"):
        for _ in range(20):
            node.recv(0.1)
    node.shutdown()
    with pytest.raises(can.CanInitializationError, match=f"no exohil bus '{channel}' on this machine"):
        UnixBus(channel)


def test_an_attached_tool_ends_cleanly_when_the_hub_closes_in_order(channel, capsys):
    with UnixHub(channel):
        node = UnixBus(channel)                  # the default: python-can's tools attached to a run
    with pytest.raises(SystemExit) as info:
        for _ in range(20):
            node.recv(0.1)
    node.shutdown()
    assert info.value.code == 0 and "the hub closed the bus (its run ended)" in capsys.readouterr().err


def test_a_hub_that_dies_without_closing_is_a_bus_error_even_for_an_attached_tool(channel):
    import socket
    import threading
    from exohil.bus.unix_bus import WELCOME, address
    hub = socket.socket(socket.AF_UNIX, socket.SOCK_SEQPACKET)     # a hub that dies: no CLOSING
    hub.bind(address(channel))
    hub.listen(1)
    accepted = []

    def accept():
        conn = hub.accept()[0]
        conn.send(WELCOME)
        accepted.append(conn)
    t = threading.Thread(target=accept, daemon=True)
    t.start()
    try:
        node = UnixBus(channel)
        t.join(5)
        accepted[0].close()
        with pytest.raises(can.CanOperationError, match="the hub closed the bus$"):
            for _ in range(20):
                node.recv(0.1)
        node.shutdown()
    finally:
        hub.close()


def test_a_second_hub_on_the_same_channel_is_refused(channel):
    with UnixHub(channel):
        with pytest.raises(can.CanInitializationError, match=channel):
            UnixHub(channel).__enter__()


def test_canopen_sdo_client_and_server_talk_over_it(channel):
    # a foreign CANopen stack on both ends: canopen's SDO client (RemoteNode) reads and writes a
    # canopen LocalNode's dictionary through the hub
    import canopen
    from importlib import resources
    eds = str(resources.files("exohil.dbc").joinpath("drive.eds"))
    with EmbeddedBus(channel, transport="exohil") as embedded:
        server_net, client_net = canopen.Network(), canopen.Network()
        server_net.connect(interface=embedded.client_interface, channel=embedded.client_channel)
        client_net.connect(interface=embedded.client_interface, channel=embedded.client_channel)
        try:
            local = server_net.create_node(5, eds)
            remote = client_net.add_node(5, eds)
            remote.sdo.download(0x6072, 0, (1234).to_bytes(2, "little"))
            assert local.sdo[0x6072].raw == 1234
            assert int.from_bytes(remote.sdo.upload(0x6072, 0), "little") == 1234
        finally:
            server_net.disconnect()
            client_net.disconnect()


@pytest.mark.slow
@pytest.mark.bus
def test_a_lockstep_rehearsal_over_it_equals_the_in_process_run(tmp_path):
    import numpy as np
    from exohil.bus.connect import BusConfig
    from exohil.scenario.loader import load_scenario
    from exohil.tools.rig.closed_loop import run_closed_loop
    from exohil.tools.rig.options import Recording, RehearsalOptions, RunHooks
    from exohil.tools.rig.rehearsal import rehearse
    path = tmp_path / "one.toml"
    path.write_text("[gait]\ncycles = 1\n")
    scenario = load_scenario(path)
    lines = []
    result = rehearse(scenario, RehearsalOptions(BusConfig(None, None, None, "embedded", "exohil"), tmp_path, str(path),
                                                 recording=Recording(rerun=False)), RunHooks(announce=lines.append))
    assert "exohil hub" in lines[0] and "exohil attach -c exohil-" in lines[0]      # how to attach, as printed
    assert result["ending"]["kind"] == "completed"
    plant = np.load(tmp_path / "plant_trace.npz")
    same_wire = run_closed_loop(scenario, permille_torque=True)
    assert np.max(np.abs(plant["true_rad"][:len(same_wire.t_s)] - same_wire.true_rad)) == 0.0
    frames = list(can.LogReader(str(tmp_path / "bus.log")))
    assert sum(f.arbitration_id == 0x080 for f in frames) >= len(same_wire.t_s)
    stamps = [f.timestamp for f in frames]
    assert stamps == sorted(stamps)                    # the hub's order is the log's order


def test_a_datagram_that_is_not_a_frame_is_not_forwarded_and_the_hub_goes_on(channel):
    import socket
    from exohil.bus.unix_bus import address
    with UnixHub(channel) as hub:
        a, b = UnixBus(channel), UnixBus(channel)
        raw = socket.socket(socket.AF_UNIX, socket.SOCK_SEQPACKET)
        raw.connect(address(channel))
        try:
            raw.send(b"junk")
            a.send(can.Message(arbitration_id=0x55, data=b"\x01", is_extended_id=False))
            got = recv_all(b, 1)
            assert [m.arbitration_id for m in got] == [0x55] and hub.forwarded == 1
            assert b.recv(0.1) is None
        finally:
            raw.close()
            a.shutdown()
            b.shutdown()


def test_a_node_that_sends_and_closes_with_frames_unread_still_gets_its_frame_on_the_wire(channel):
    # closing with unread frames makes the kernel report ECONNRESET to the hub before the frames
    # the node sent last (an injector that sends one frame and leaves): they must still go out
    with UnixHub(channel) as hub:
        listener, sender = UnixBus(channel), UnixBus(channel)
        try:
            for _ in range(20):
                listener.send(can.Message(arbitration_id=0x10, data=b"", is_extended_id=False))
            time.sleep(0.2)                                   # queued, unread, at the sender
            sender.send(can.Message(arbitration_id=0x80, data=b"\x01", is_extended_id=False))
            sender.shutdown()
            got = recv_all(listener, 1)
            assert [m.arbitration_id for m in got] == [0x80]
        finally:
            listener.shutdown()
