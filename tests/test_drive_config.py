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
    result = configure(w.master, (50.0, 25.0))
    assert result["Knee"] == {"rated_nm": 10.0, "counts_per_rev": 2 ** 18, "max_torque_permille": 2500}
    assert result["Hip"]["max_torque_permille"] == 2000
    for n, permille in ((1, 2000), (2, 2500)):
        assert w.drives[n].get(0x6060) == 10 and w.drives[n].get(0x6072) == permille
    assert w.master.transfers == 16 and len(w.frames) == 32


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
        configure(w.master, (50.0, 25.0))
    assert w.drives[2].get(0x6060) == 0                 # nothing written to that drive: it stays out of torque mode
