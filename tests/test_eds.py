"""The emulated drive's EDS: generated, read by a foreign stack (``canopen``), and in agreement
with the DBC's PDO layout."""
import pytest

from exohil.bus.codec import load_database
from exohil.bus.eds import eds_path, load_od, pdo_layout, render
from exohil.dbc.drive_objects import BITS, PDO_OBJECTS, PDOS

USED = (0x1000, 0x1001, 0x1016, 0x1017, 0x1018, 0x1400, 0x1600, 0x1800, 0x1A00, 0x1801, 0x1A01, 0x6007, 0x603F,
        0x6040, 0x6041, 0x605A, 0x6060, 0x6061, 0x6064, 0x606C, 0x6071, 0x6072, 0x6076, 0x6077, 0x608F, 0x60C2)


def test_the_committed_eds_is_the_generated_one():
    assert eds_path().read_text() == render(load_database()), "dbc/drive.eds is stale: run python -m exohil.tools.gen.eds"


def test_canopen_reads_every_object_the_rig_uses_with_access_and_limits():
    od = load_od(2)
    for index in USED:
        assert index in od, f"{index:04X}h missing"
    assert od[0x6041].access_type == "ro" and od[0x6040].access_type == "rww" and od[0x6072].access_type == "rw"
    assert od[0x6072].default == 1000 and od[0x6072].max == 32767        # a drive out of the box: rated torque
    assert od[0x6060].default == 0                                        # and no mode of operation
    assert od[0x1019].max == 240
    assert od[0x1800][1].default == 0x182                                 # $NODEID resolved for node 2
    assert od[0x6064].pdo_mappable and not od[0x6072].pdo_mappable


@pytest.mark.parametrize("joint, node", [("Hip", 1), ("Knee", 2)])
def test_the_eds_default_mapping_is_the_dbc_layout(joint, node):
    db = load_database()
    od = load_od(node)
    for message, (comm, mapping, base) in PDOS.items():
        m = db.get_message_by_name(f"{message}_{joint}")
        assert od[comm][1].default == m.frame_id == base + node                     # COB-ID
        signals = sorted(m.signals, key=lambda s: s.start)
        assert od[mapping][0].default == len(signals)
        start = 0
        for i, s in enumerate(signals, 1):
            index, sub = PDO_OBJECTS[s.name.rsplit("_", 1)[0]]
            entry = od[mapping][i].default
            assert (entry >> 16, entry >> 8 & 0xFF, entry & 0xFF) == (index, sub, s.length)
            assert BITS[od[index].data_type] == s.length and s.start == start        # packed in order, no gaps
            assert s.comment.startswith(f"{index:04X}h")                             # the DBC names the object
            start += s.length
        assert start == 8 * m.length
    assert pdo_layout(db, "Hip") == pdo_layout(db, "Knee")


def test_sdo_frames_of_a_foreign_stack_decode_with_the_dbc_and_reach_the_dictionary():
    """canopen on both sides (its SDO client and a LocalNode built from our EDS) over an
    in-process python-can bus; a third node records the frames."""
    import uuid

    import can
    import canopen

    from exohil.bus.codec import Codec
    channel = f"eds-{uuid.uuid4().hex[:8]}"
    server, client = canopen.Network(), canopen.Network()
    server.connect(interface="virtual", channel=channel)
    client.connect(interface="virtual", channel=channel)
    spy = can.Bus(interface="virtual", channel=channel)
    try:
        drive = server.create_node(2, str(eds_path()))
        master = client.add_node(2, str(eds_path()))
        assert master.sdo[0x6072].raw == 1000                       # read: the default
        master.sdo[0x6072].raw = 2000                               # write
        assert drive.sdo[0x6072].raw == 2000                        # landed in the drive's dictionary
        assert master.sdo[0x1A00][1].raw == 0x60410010
        frames = []
        while (f := spy.recv(timeout=0.1)) is not None and len(frames) < 100:
            frames.append(f)
    finally:
        client.disconnect()
        server.disconnect()
        spy.shutdown()
    codec = Codec()
    decoded = [codec.decode(f) for f in frames]
    assert frames and all(d is not None for d in decoded), codec.ignored
    requests = [v for name, v in decoded if name == "SDO_Rx_Knee"]
    assert [r["SdoIndex_Knee"] for r in requests] == [0x6072, 0x6072, 0x1A00]
    assert requests[1]["SdoData_Knee"] == 2000 and requests[1]["SdoCommand_Knee"] == 0x2B   # download 2 bytes
