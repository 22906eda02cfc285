"""The emulated drive acts on its dictionary as a strict drive does: it refuses NMT start with
PDOs or an interpolation period it does not support (EMCY 0x6320, stays pre-operational), its
PDOs follow their COB-IDs, and a lost connection gets 6007h's reaction. PlantNode fed frame by
frame, configured by the firmware's own list of writes."""
import time

import pytest

from exohil.bus.codec import Codec
from conftest import configure_plant
from exohil.dbc.cia402 import DriveState, EmcyCode, NmtCommand, NmtState
from exohil.plant.node import PlantNode
from exohil.scenario.loader import load_scenario


class Rig:
    def __init__(self):
        self.codec = Codec()
        self.sent = []
        self.node = PlantNode(load_scenario(None), self.codec, self.sent.append)
        self.counter = 0

    def sdo_write(self, joint, index, sub, value, size=4):
        command = 0x23 | (4 - size) << 2
        self.node.on_frame(self.codec.encode(f"SDO_Rx_{joint}", {
            f"SdoCommand_{joint}": command, f"SdoIndex_{joint}": index, f"SdoSubindex_{joint}": sub,
            f"SdoData_{joint}": value & (1 << 8 * size) - 1}), 0.0)

    def nmt_start(self):
        self.node.on_frame(self.codec.encode("NMT", {"NmtCommand": int(NmtCommand.START), "NmtNodeId": 0}), 0.0)

    def sync(self):
        self.counter = self.counter % 240 + 1
        self.node.on_frame(self.codec.encode("SYNC", {"SyncCounter": self.counter}), 0.0)

    def rpdo(self, cw, permille=0):
        for j in ("Hip", "Knee"):
            self.node.on_frame(self.codec.encode(f"RPDO1_{j}", {f"Controlword_{j}": cw,
                                                               f"TargetTorque_{j}": permille}), 0.0)

    def enable(self):
        for cw in (0x6, 0x7, 0xF):
            self.rpdo(cw)
            self.sync()
        assert [d.state for d in self.node.drives.values()] == [DriveState.OPERATION_ENABLED] * 2

    def emcy_codes(self, joint):
        return [int(self.codec.decode(f)[1][f"EmcyErrorCode_{joint}"]) for f in self.sent
                if self.codec.decode(f) and self.codec.decode(f)[0] == f"EMCY_{joint}"]

    def sent_names(self):
        return [self.codec.decode(f)[0] for f in self.sent if self.codec.decode(f)]


def test_a_configured_drive_starts_and_a_drive_out_of_the_box_refuses_with_emcy_0x6320():
    rig = Rig()
    configure_plant(rig.node, rig.codec)
    rig.sdo_write("Knee", 0x60C2, 1, 10, size=1)                 # the knee set to 10 ms, the SYNC is 2 ms
    rig.nmt_start()
    assert rig.node.drives["Hip"].nmt == NmtState.OPERATIONAL
    assert rig.node.drives["Knee"].nmt == NmtState.PRE_OPERATIONAL
    assert rig.emcy_codes("Knee") == [EmcyCode.PARAMETER_ERROR] and rig.emcy_codes("Hip") == []
    assert "60C2h interpolation period 10 ms is not the SYNC period 2 ms" in rig.node.start_refused[0]["why"]
    rig.sync()
    assert "TPDO1_Hip" in rig.sent_names() and "TPDO1_Knee" not in rig.sent_names()


@pytest.mark.parametrize("writes, why", [
    ([(0x1A01, 0, 0, 1)], "TPDO2 mapping 1A01h is []"),                            # mapping emptied
    ([(0x1A00, 0, 0, 1), (0x1A00, 3, 0, 4), (0x1A00, 0, 2, 1)], "TPDO1 mapping 1A00h is [0x60410010, 0x60640020]"),
    ([(0x1800, 2, 5, 1)], "TPDO1 1800h:02 transmission type 5 is not supported"),     # every 5th SYNC
    ([(0x1400, 2, 255, 1)], "RPDO1 1400h:02 transmission type 255 is not supported"),  # asynchronous
])
def test_nmt_start_is_refused_when_the_pdos_are_not_the_layout_the_drive_supports(writes, why):
    rig = Rig()
    configure_plant(rig.node, rig.codec)
    comm = {0x1A00: 0x1800, 0x1A01: 0x1801}
    for index, sub, value, size in writes:
        if index in comm:
            rig.sdo_write("Hip", comm[index], 1, 0x80000000 | rig.node.dictionaries["Hip"].get(comm[index], 1))
        rig.sdo_write("Hip", index, sub, value, size)
    for index in comm.values():                                   # valid again
        rig.sdo_write("Hip", index, 1, rig.node.dictionaries["Hip"].get(index, 1) & 0x7FF)
    assert not [f for f in rig.sent if f.data[0] == 0x80]            # no SDO abort: every write was legal
    rig.nmt_start()
    assert rig.node.drives["Hip"].nmt == NmtState.PRE_OPERATIONAL
    assert rig.node.start_refused[0]["why"].startswith(why)
    assert rig.emcy_codes("Hip") == [EmcyCode.PARAMETER_ERROR]


def test_an_invalidated_tpdo_is_no_longer_sent_in_operational():
    rig = Rig()
    configure_plant(rig.node, rig.codec)
    rig.nmt_start()
    rig.sync()
    assert rig.sent_names().count("TPDO2_Hip") == 1
    rig.sdo_write("Hip", 0x1801, 1, 0x80000281)
    rig.sent.clear()
    rig.sync()
    assert "TPDO2_Hip" not in rig.sent_names() and "TPDO1_Hip" in rig.sent_names()


@pytest.mark.parametrize("option, state, torque_stays", [
    (1, DriveState.FAULT, False), (2, DriveState.SWITCH_ON_DISABLED, False),
    (3, DriveState.QUICK_STOP_ACTIVE, False), (0, DriveState.OPERATION_ENABLED, True)])
def test_a_lost_controller_heartbeat_gets_the_reaction_6007h_asks_for(option, state, torque_stays):
    rig = Rig()
    configure_plant(rig.node, rig.codec)
    for j in ("Hip", "Knee"):
        rig.sdo_write(j, 0x6007, 0, option, size=2)
    rig.nmt_start()
    rig.node.on_frame(rig.codec.encode("HB_Controller", {"NmtState_Controller": 5}), time.monotonic())
    rig.enable()
    rig.rpdo(0xF, 400)
    rig.sync()
    hip = rig.node.drives["Hip"]
    assert hip.torque_nm() == pytest.approx(0.4 * 25.0)
    for _ in range(3):                                            # the consumer looks every loop
        rig.node.check_controller(time.monotonic() + 1.0)
    assert hip.state == state
    assert (hip.torque_nm() != 0.0) == torque_stays
    assert rig.emcy_codes("Hip") == [EmcyCode.HEARTBEAT_ERROR]      # reported once, whatever the reaction
