"""The DBC is the contract: generated, strict, CiA 402 IDs, units on the right signals."""
import cantools
import pytest

from exohil.bus.codec import Codec, load_database
from exohil.bus.load import frame_bits, load_from_dbc, load_from_rates
from exohil.dbc.cia402 import JOINTS, SENSOR_NODE_ID
from exohil.tools.gen.dbc import DBC_PATH, render


def test_committed_dbc_is_the_generated_one():
    assert DBC_PATH.read_bytes() == render().encode(), "dbc/exohil.dbc is stale: run python -m exohil.tools.gen.dbc"


def test_dbc_loads_strict_and_has_the_canopen_ids():
    db = cantools.database.load_file(str(DBC_PATH), strict=True)
    ids = {m.name: m.frame_id for m in db.messages}
    assert ids["NMT"] == 0x000 and ids["SYNC"] == 0x080
    for joint, node in JOINTS.items():
        assert ids[f"RPDO1_{joint}"] == 0x200 + node
        assert ids[f"TPDO1_{joint}"] == 0x180 + node
        assert ids[f"TPDO2_{joint}"] == 0x280 + node
        assert ids[f"EMCY_{joint}"] == 0x080 + node
        assert ids[f"HB_{joint}"] == 0x700 + node
    assert ids["TPDO1_Sensor"] == 0x180 + SENSOR_NODE_ID and ids["HB_Sensor"] == 0x700 + SENSOR_NODE_ID
    assert {n.name for n in db.nodes} == {"Controller", "DriveHip", "DriveKnee", "TorqueSensor"}


def test_units_match_the_cia_objects():
    db = load_database()
    unit = {s.name: s.unit for m in db.messages for s in m.signals}
    for joint in JOINTS:
        assert unit[f"TargetTorque_{joint}"] == "permille"
        assert unit[f"TorqueActual_{joint}"] == "permille"
        assert unit[f"PositionActual_{joint}"] == "counts"
        assert unit[f"VelocityActual_{joint}"] == "rpm"
    for m in db.messages:
        for s in m.signals:
            assert s.comment, f"{m.name}.{s.name} has no comment"
            assert s.minimum is not None and s.maximum is not None and s.minimum < s.maximum


def test_cycle_times_and_value_tables():
    db = load_database()
    for name in ("SYNC", "RPDO1_Hip", "TPDO1_Knee"):          # every SYNC, at the default Ts = 2 ms
        assert db.get_message_by_name(name).cycle_time == 2
    assert db.get_message_by_name("DIAG_Status").cycle_time == 10      # the diagnostics at 100 Hz
    cw = db.get_message_by_name("RPDO1_Hip").get_signal_by_name("Controlword_Hip").choices
    assert {int(k): str(v) for k, v in cw.items()}[0x000F] == "ENABLE_OPERATION"


def test_codec_round_trip_and_strict_ranges():
    c = Codec()
    frame = c.encode("TPDO1_Knee", {"Statusword_Knee": 0x0237, "PositionActual_Knee": -123456,
                                    "TorqueActual_Knee": 731})
    assert c.decode(frame) == ("TPDO1_Knee", {"Statusword_Knee": 0x0237, "PositionActual_Knee": -123456,
                                              "TorqueActual_Knee": 731})
    with pytest.raises(Exception):
        c.encode("RPDO1_Hip", {"Controlword_Hip": 15, "TargetTorque_Hip": 40000})


def test_unknown_ids_wrong_dlc_rtr_and_error_frames_are_counted_not_fatal():
    import can
    c = Codec()
    assert c.decode(can.Message(arbitration_id=0x555, data=b"\x00", is_extended_id=False)) is None
    assert c.decode(can.Message(arbitration_id=0x201, data=b"\x00\x01", is_extended_id=False)) is None
    assert c.decode(can.Message(arbitration_id=0x201, data=b"\x00" * 4, is_extended_id=True)) is None
    assert c.decode(can.Message(arbitration_id=0x080, is_remote_frame=True, dlc=1)) is None   # not a SYNC
    assert c.decode(can.Message(arbitration_id=0x181, is_error_frame=True, data=b"\x00" * 8)) is None
    assert c.ignored == {"unknown_id": 1, "extended_id": 1, "wrong_dlc": 1, "rtr": 1, "error_frame": 1}


def test_frame_lengths_and_the_reference_example():
    assert frame_bits(8) == 111 and frame_bits(8, worst_case=True) == 135
    # SYNC + 2 × 8-byte feedback + 2 × 4-byte commands at 1 kHz: 427 / 515 bits per cycle
    load = load_from_rates([("SYNC", 0, 1000), ("FB", 8, 2000), ("CMD", 4, 2000)], 1_000_000)
    assert load["bits_per_s_nominal"] == 427_000 and load["bits_per_s_worst"] == 515_000


def test_dbc_load_is_the_sum_of_its_periodic_messages():
    db = load_database()
    load = load_from_dbc(db, 500_000)
    expected = sum(1000 / m.cycle_time * frame_bits(m.length) for m in db.messages if m.cycle_time)
    assert load["bits_per_s_nominal"] == pytest.approx(expected)


def test_the_attributes_canoe_reads_are_in_the_dbc():
    from exohil.bus.connect import DEFAULT_BITRATE
    db = cantools.database.load_file(str(DBC_PATH), strict=True)
    assert db.dbc.attributes["BusType"].value == "CAN" and db.dbc.attributes["DBName"].value == "exohil"
    assert db.buses[0].baudrate == DEFAULT_BITRATE
    choices = db.dbc.attribute_definitions["GenMsgSendType"].choices
    for m in db.messages:          # periodic: cyclic; NMT, EMCY, SDO: spontaneous (sent on an event)
        sent = choices[m.dbc.attributes["GenMsgSendType"].value]
        assert sent == ("Cyclic" if m.cycle_time else "Spontaneous"), m.name
        assert bool(m.cycle_time) != (m.name == "NMT" or m.name.startswith(("EMCY_", "SDO_"))), m.name
    assert all(n.dbc.attributes["NodeLayerModules"].value for n in db.nodes)
