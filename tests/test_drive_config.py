"""The firmware's SDO configuration of the drives: the drive's dictionary and SDO server
(canopen LocalNode from our EDS) against the firmware's SDO client (canopen RemoteNode),
wired frame to frame in process, and the boot over the bus with drives that differ from what
the firmware's scenario says."""
import json

import pytest

from exohil.bus.drive_dictionary import DriveDictionary
from exohil.bus.sdo_master import SdoError, SdoMaster
from exohil.bus.eds import pdo_layout
from exohil.bus.codec import load_database
from exohil.dbc.drive_objects import interpolation_period, interpolation_period_s, pdo_mappings
from exohil.firmware.drive_config import ConfigError, DriveSettings, configure


class Wire:
    """Master and two drives' dictionaries, each frame delivered at once."""

    def __init__(self, rated_nm=(25.0, 12.5), counts=2 ** 20):
        self.frames = []
        self.master = SdoMaster(self.to_drives, [1, 2], timeout_s=0.2)
        self.drives = {n: DriveDictionary(n, self.to_master) for n in (1, 2)}
        for n, rated in zip((1, 2), rated_nm):
            self.drives[n].set(0x6076, 0, round(1000 * rated))
            self.drives[n].set(0x608F, 1, counts)

    def to_drives(self, frame):
        self.frames.append(frame)
        node = frame.arbitration_id - 0x600
        if node in self.drives:
            self.drives[node].on_sdo_request(frame)
            d = self.drives[node]
            d.set(0x6061, 0, d.get(0x6060))             # the plant's mode display follows 6060h

    def to_master(self, frame):
        self.frames.append(frame)
        self.master.on_frame(frame)


def settings(limits_nm=(50.0, 25.0), ts_s=0.01, abort_option=1):
    return DriveSettings(limits_nm, 100, 500, ts_s, abort_option, 1, pdo_mappings(pdo_layout(load_database())))


def test_the_configuration_lands_in_each_drive_and_is_scaled_by_what_it_reports():
    w = Wire(rated_nm=(25.0, 10.0), counts=2 ** 18)
    result = configure(w.master, settings())
    assert result["Knee"] == {"rated_nm": 10.0, "counts_per_rev": 2 ** 18, "max_torque_permille": 2500,
                              "limit_nm": 25.0}
    assert result["sync_counter"] and result["fallbacks"] == []
    assert result["Hip"]["max_torque_permille"] == 2000
    for n, permille in ((1, 2000), (2, 2500)):
        assert w.drives[n].get(0x6060) == 10 and w.drives[n].get(0x6072) == permille
        assert w.drives[n].get(0x60C2, 1) == 10 and w.drives[n].get(0x60C2, 2) == -3     # 10 ms
        assert w.drives[n].get(0x1006) == 10000 and w.drives[n].get(0x6007) == 1
        assert w.drives[n].pdo_error("next_sync") is None          # remapped to the layout it supports
        assert w.drives[n].get(0x1A00, 0) == 3 and w.drives[n].get(0x1800, 1) == 0x180 + n
    # per drive: 9 required objects and 3 units read, 30 writes (11 of them the CiA 301 remapping of
    # each PDO), 25 read back
    assert w.master.transfers == 2 * (9 + 3 + 30 + 25) and len(w.frames) == 2 * w.master.transfers
    assert w.drives[1].get(0x1017) == 100 and w.drives[1].get(0x1016, 1) == 0x10 << 16 | 500
    remap = [(i, s, v) for i, s, v in w.drives[1].writes if i in (0x1800, 0x1A00)]
    assert remap == [(0x1800, 1, 0x80000181), (0x1800, 2, 1), (0x1A00, 0, 0), (0x1A00, 1, 0x60410010),
                     (0x1A00, 2, 0x60640020), (0x1A00, 3, 0x60770010), (0x1A00, 0, 3), (0x1800, 1, 0x181)]


@pytest.mark.parametrize("ts_s, value, index", [(0.01, 10, -3), (0.002, 2, -3), (0.001, 1, -3), (0.0005, 5, -4),
                                                (0.00025, 25, -5)])
def test_the_interpolation_period_is_the_sync_period(ts_s, value, index):
    assert interpolation_period(ts_s) == (value, index)
    assert interpolation_period_s(value, index) == pytest.approx(ts_s, rel=1e-12)


@pytest.mark.parametrize("writes, abort", [
    ([(0x1A00, 0, 0)], "abort 0x06090030"),                                           # PDO still valid
    ([(0x1800, 1, 0x80000181), (0x1A00, 1, 0x60410010)], "abort 0x06090030"),         # count not 0 yet
    ([(0x1800, 1, 0x80000181), (0x1A00, 0, 0), (0x1A00, 1, 0x60720010)], "abort 0x06040041"),  # 6072h: SDO only
    ([(0x1800, 1, 0x80000181), (0x1A00, 0, 0), (0x1A00, 1, 0x60640010)], "abort 0x06040041"),  # 6064h is 32 bits
    ([(0x1400, 1, 0x80000201), (0x1600, 0, 0), (0x1600, 1, 0x60640020)], "abort 0x06040041"),  # not an RPDO object
    ([(0x1801, 1, 0x80000281), (0x1A01, 0, 0), (0x1A01, 2, 0x60640020), (0x1A01, 3, 0x60640020),
      (0x1A01, 0, 3)], "abort 0x06040042"),                                           # 96 bits in 8 bytes
    ([(0x1800, 1, 0x185)], "abort 0x06090030"),                                       # valid to another valid ID
    ([(0x1800, 2, 245)], "abort 0x06090030"),                                         # reserved type
])
def test_pdo_remapping_follows_cia_301_or_is_refused(writes, abort):
    w = Wire()
    with pytest.raises(SdoError) as info:
        for index, sub, value in writes:
            w.master.write(1, index, sub, value)
    assert abort in str(info.value) and f"{writes[-1][0]:04X}h:{writes[-1][1]:02X}" in str(info.value)


@pytest.mark.parametrize("index, value, abort", [(0x6072, 40000, "abort 0x06090031 (value too high)"),
                                                 (0x6041, 1, "abort 0x06010002 (read-only object)"),
                                                 (0x6099, 1, "not in dbc/drive.eds")])
def test_a_refused_write_is_one_line_naming_node_object_and_abort_code(index, value, abort):
    w = Wire()
    with pytest.raises(SdoError) as info:
        w.master.write(2, index, 0, value) if index != 0x6099 else w.master.read(2, index)
    text = str(info.value)
    assert text.startswith(f"node 2: SDO ") and f"{index:04X}h:00" in text and text.endswith(abort)
    assert "\n" not in text


def test_a_silent_drive_is_a_timeout_not_a_hang():
    master = SdoMaster(lambda frame: None, [1], timeout_s=0.05)
    with pytest.raises(SdoError, match=r"node 1: SDO read 6076h:00 failed: no response"):
        master.read(1, 0x6076)


def test_a_torque_limit_the_drive_cannot_hold_is_refused():
    w = Wire(rated_nm=(25.0, 0.5))
    with pytest.raises(ConfigError, match=r"node 2: torque limit 25 N·m is 50000 ‰ of the drive's rated 0.5 N·m"):
        configure(w.master, settings())
    assert w.drives[2].get(0x6060) == 0                 # nothing written to that drive: it stays out of torque mode


@pytest.mark.slow
@pytest.mark.bus
def test_the_firmware_configures_a_foreign_drive_canopen_localnode_from_our_eds(tmp_path):
    """exohil's firmware process against two canopen LocalNodes built from dbc/drive.eds, on the
    embedded bus: the whole SDO configuration completes and every value lands in their
    dictionaries (they have no CiA 402 state machine, so the enable then times out, as it must)."""
    import subprocess
    import sys
    import time

    import canopen

    from exohil.bus.eds import eds_path
    from exohil.bus.embedded import EmbeddedBus
    from exohil.design.gains_builder import compute_gains
    from exohil.scenario.loader import load_scenario

    scenario = tmp_path / "s.toml"
    # the LocalNodes answer no SYNC: each of the enable sequence's SYNCs waits its window out, so the
    # timeout (in SYNC periods, lock-step) is the shortest it may be: 25 windows of 0.05 s, not 150 of 0.3 s
    scenario.write_text("[gait]\ncycles = 1\n[supervisor]\nenable_timeout_s = 0.05\n")
    s = load_scenario(scenario)
    (tmp_path / "gains.json").write_text(compute_gains("eso_mpc", s.params_for("eso_mpc"), s.run.ts_s,
                                                       timing=s.drives.timing).to_json())
    with EmbeddedBus() as server:
        network = canopen.Network()
        network.connect(interface=server.client_interface, channel=server.client_channel, ignore_config=True)
        try:
            drives = {n: network.create_node(n, str(eds_path())) for n in (1, 2)}
            for d in drives.values():      # its own heartbeat producer needs send_periodic, which
                d.nmt.start_heartbeat = lambda ms: None       # python-can-remote lacks: the loop below sends them
            for n, rated in ((1, 25000), (2, 12500)):
                drives[n].sdo[0x6076].raw = rated

                def mode_display(index, subindex, od, data, node=drives[n]):   # what a drive does on 6060h
                    if index == 0x6060:
                        node.set_data(0x6061, 0, data)
                drives[n].add_write_callback(mode_display)
            fw = subprocess.Popen([sys.executable, "-m", "exohil.firmware.main", "--scenario", str(scenario),
                                   "--gains", str(tmp_path / "gains.json"), "--out", str(tmp_path),
                                   "-i", server.client_interface, "-c", server.client_channel], stdout=subprocess.DEVNULL,
                                  stderr=open(tmp_path / "firmware.stderr.txt", "w"))
            try:
                end = time.monotonic() + 30
                while fw.poll() is None and time.monotonic() < end:
                    for n in drives:                               # boot-up / pre-operational heartbeats
                        network.send_message(0x700 + n, bytes([0x7F]))
                    time.sleep(0.1)
                assert fw.wait(30) == 3, (tmp_path / "firmware.stderr.txt").read_text()   # enable timed out
            finally:
                if fw.poll() is None:
                    fw.kill()
            for n in drives:
                sdo = drives[n].sdo
                assert sdo[0x6060].raw == 10 and sdo[0x6072].raw == 2000 and sdo[0x6007].raw == 1
                assert (sdo[0x60C2][1].raw, sdo[0x60C2][2].raw, sdo[0x1006].raw) == (2, -3, 2000)   # Ts = 2 ms
                assert sdo[0x1801][1].raw == 0x280 + n and sdo[0x1801][2].raw == 1
                assert [sdo[0x1600][i].raw for i in range(3)] == [2, 0x60400010, 0x60710010]
        finally:
            network.disconnect()
    report = json.loads((tmp_path / "firmware.json").read_text())
    assert report["drive_config"]["sdo_transfers"] == 134 and "enable_timeout" in report["fault_list"]
    assert report["consumers_disarmed"] == {"nodes": [1, 2], "problems": []}      # 1016h:1 = 0 at the end
    assert all(drives[n].sdo[0x1016][1].raw == 0 for n in drives)
