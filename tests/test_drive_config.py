"""The firmware's SDO configuration of the drives: the drive's dictionary and SDO server
(canopen LocalNode from our EDS) against the firmware's SDO client (canopen RemoteNode),
wired frame to frame in process, and the boot over the bus with drives that differ from what
the firmware's scenario says."""
import json

import pytest

from bus.drive_dictionary import DriveDictionary
from bus.sdo_master import SdoError, SdoMaster
from firmware.drive_config import ConfigError, configure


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


def test_the_configuration_lands_in_each_drive_and_is_scaled_by_what_it_reports():
    w = Wire(rated_nm=(25.0, 10.0), counts=2 ** 18)
    result = configure(w.master, (50.0, 25.0), 100, 500)
    assert result["Knee"] == {"rated_nm": 10.0, "counts_per_rev": 2 ** 18, "max_torque_permille": 2500}
    assert result["Hip"]["max_torque_permille"] == 2000
    for n, permille in ((1, 2000), (2, 2500)):
        assert w.drives[n].get(0x6060) == 10 and w.drives[n].get(0x6072) == permille
    assert w.master.transfers == 28 and len(w.frames) == 56
    assert w.drives[1].get(0x1017) == 100 and w.drives[1].get(0x1016, 1) == 0x10 << 16 | 500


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
        configure(w.master, (50.0, 25.0), 100, 500)
    assert w.drives[2].get(0x6060) == 0                 # nothing written to that drive: it stays out of torque mode


def test_the_firmware_configures_a_foreign_drive_canopen_localnode_from_our_eds(tmp_path):
    """exohil's firmware process against two canopen LocalNodes built from dbc/drive.eds, on the
    embedded bus: the whole SDO configuration completes and every value lands in their
    dictionaries (they have no CiA 402 state machine, so the enable then times out, as it must)."""
    import subprocess
    import sys
    import time

    import canopen

    from bus.eds import eds_path
    from bus.embedded import EmbeddedBus
    from design.gains_builder import compute_gains
    from tools.scenario_file import load_scenario

    scenario = tmp_path / "s.toml"
    scenario.write_text("[gait]\ncycles = 1\n[supervisor]\nenable_timeout_s = 0.3\n")
    s = load_scenario(scenario)
    (tmp_path / "gains.json").write_text(compute_gains("eso_mpc", s.controller.params_for("eso_mpc"), 0.01,
                                                       timing=s.drives.timing).to_json())
    with EmbeddedBus() as server:
        network = canopen.Network()
        network.connect(interface="remote", channel=server.url, ignore_config=True)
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
            fw = subprocess.Popen([sys.executable, "-m", "firmware.main", "--scenario", str(scenario),
                                   "--gains", str(tmp_path / "gains.json"), "--out", str(tmp_path),
                                   "-i", "remote", "-c", server.url], stdout=subprocess.DEVNULL,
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
                assert drives[n].sdo[0x6060].raw == 10 and drives[n].sdo[0x6072].raw == 2000
        finally:
            network.disconnect()
    report = json.loads((tmp_path / "firmware.json").read_text())
    assert report["drive_config"]["sdo_transfers"] == 28 and "enable_timeout" in report["fault_list"]
