"""The start-up phases read off the wire (bus/phases.py), in the order a user can follow."""
import can

from exohil.bus.phases import PhaseWatcher


def nmt(command):
    return can.Message(arbitration_id=0x000, data=bytes([command, 0]), is_extended_id=False)


def boot_up(node):
    return can.Message(arbitration_id=0x700 + node, data=b"\x00", is_extended_id=False)


def sdo_request(node):
    return can.Message(arbitration_id=0x600 + node, data=bytes(8), is_extended_id=False)


def phases(frames):
    w = PhaseWatcher()
    for f in frames:
        w.frame(f)
    return [e.phase for e in w.events]


def test_drives_that_booted_before_the_master_are_up_once_they_answer_its_reset():
    assert phases([boot_up(1), boot_up(2), nmt(0x82)]) == ["boot"]
    assert phases([boot_up(1), boot_up(2), nmt(0x82), boot_up(1), boot_up(2), sdo_request(1)]) == [
        "boot", "drives up", "configuration"]


def test_a_master_that_sends_no_reset_still_shows_the_drives_up_before_configuring_them():
    assert phases([boot_up(1), boot_up(2), sdo_request(1), nmt(0x01)]) == ["drives up", "configuration", "enable"]


def test_one_drive_missing_is_not_up():
    assert phases([nmt(0x82), boot_up(1), sdo_request(1)]) == ["boot", "configuration"]
