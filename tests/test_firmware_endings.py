"""The firmware's enable, safe-state hold and end against drives that are slower or stricter than
the rig's own plant: answers that come after a period but within the feedback window, a drive
answer that misses an enable window, heartbeats judged on the clock that applies, the firmware's
own NMT state in its heartbeat, and outputs refused up front (docs/bus.md)."""
import dataclasses
import subprocess
import sys
import time

import pytest

from exohil.bus.codec import Codec
from exohil.dbc.cia402 import JOINTS, Controlword, DriveState, NmtState, statusword
from exohil.firmware.cia402_master import enable_words
from exohil.firmware.loop import Loop
from exohil.firmware.node import FirmwareNode
from exohil.firmware.registry import build_controller
from exohil.firmware.supervisor import Fault
from exohil.model.reference import build_reference
from exohil.scenario.loader import load_scenario


def pid_node(scenario, send):
    controller = build_controller("pid", scenario.params_for("pid"), scenario.leg,
                                  build_reference(scenario), scenario.run.ts_s, scenario.actuators.limits_nm)
    return FirmwareNode(scenario, controller, Codec(), send)


class SlowDrives:
    """A bus whose two drives answer every SYNC ``delay_s`` later (wall clock), in Switch on
    disabled (after a quick stop); what the firmware sends is kept."""

    def __init__(self, delay_s: float):
        self.codec, self.delay_s = Codec(), delay_s
        self.pending: list[tuple[float, object]] = []
        self.sent = []

    def send(self, frame):
        self.sent.append(frame)
        decoded = self.codec.decode(frame)
        if decoded and decoded[0] == "SYNC":
            due = time.monotonic() + self.delay_s
            for j in JOINTS:
                self.pending.append((due, self.codec.encode(f"TPDO1_{j}", {
                    f"Statusword_{j}": statusword(DriveState.SWITCH_ON_DISABLED), f"PositionActual_{j}": 0,
                    f"TorqueActual_{j}": 0})))

    def recv(self, timeout=None):
        now = time.monotonic()
        if not self.pending or self.pending[0][0] - now > timeout:
            time.sleep(min(timeout, 0.005))
            return None
        due, frame = self.pending.pop(0)
        time.sleep(max(0.0, due - now))
        return frame


def test_the_safe_state_hold_waits_for_the_answers_it_is_owed_and_declares_no_answering_drive_silent():
    """Answers 3 periods after their SYNC (a busy machine, a slow drive) are still answers: the
    hold waits for them within the feedback window, so no drive that answered is sent NMT
    pre-operational as silent, and every hold cycle has its sample."""
    s = load_scenario()
    s = s.with_section(supervisor=dataclasses.replace(s.supervisor, safe_hold_s=0.05))
    bus = SlowDrives(delay_s=3 * s.run.ts_s)
    node = pid_node(s, bus.send)
    loop = Loop(node, bus, s, realtime=False, reference_rad=[((0.0, 0.0), (0.0, 0.0))] * 20)
    node.state, node.nmt_state = "RUNNING", NmtState.OPERATIONAL
    node.faults = Fault.EMERGENCY
    node.enter_safe_state(10)
    loop.safe_stop(10)
    assert node.escalated == set()                          # both answered every hold SYNC
    rows = node.rows.array()
    hold = round(s.supervisor.safe_hold_s / s.run.ts_s)
    assert len(rows) == hold == 25 and rows[:, 1].all()     # 50 ms of hold at 2 ms, each with its fresh sample
    heartbeats = [bus.codec.decode(f)[1]["NmtState_Controller"] for f in bus.sent
                  if bus.codec.decode(f) and bus.codec.decode(f)[0] == "HB_Controller"]
    assert heartbeats[-1] == NmtState.PRE_OPERATIONAL       # released: no longer operational


def test_a_drive_whose_answer_missed_an_enable_window_keeps_its_last_word_not_disable_voltage():
    last = {"Hip": int(Controlword.SWITCH_ON), "Knee": int(Controlword.SWITCH_ON)}
    words = enable_words({"Hip": DriveState.SWITCHED_ON}, last)           # the knee's answer is late
    assert words == {"Hip": Controlword.ENABLE_OPERATION, "Knee": Controlword.SWITCH_ON}
    assert enable_words({}, {"Hip": 0, "Knee": 0}) == {"Hip": 0, "Knee": 0}   # nothing sent yet: nothing new


def test_drive_heartbeats_are_judged_on_simulated_time_in_lock_step_and_on_the_wall_clock_in_real_time():
    s = load_scenario()
    node = pid_node(s, lambda frame: None)
    timeout = s.supervisor.drive_heartbeat_timeout_s
    node.drive_hb = {j: 0.0 for j in JOINTS}
    node.drive_hb_sync = {j: 0 for j in JOINTS}
    per_s = round(1.0 / s.run.ts_s)
    node.sync_count = per_s // 10                            # 0.1 s of simulated time since the heartbeat
    assert node.heartbeat_age_s("Hip", now=100.0) <= timeout   # a boot or a stall of 100 s wall: not lost
    node.sync_count = per_s                                  # 1 s simulated: a drive that stopped beating
    assert node.heartbeat_age_s("Hip", now=100.0) > timeout
    assert node.heartbeat_age_s("Hip", now=0.2) <= timeout     # the rig faster than real time: not lost
    node.realtime = True
    node.sync_count = per_s // 10
    assert node.heartbeat_age_s("Hip", now=100.0) > timeout    # real time: the wall clock


@pytest.mark.slow
@pytest.mark.bus
def test_a_firmware_or_plant_output_directory_that_cannot_be_made_is_refused_up_front(tmp_path):
    blocker = tmp_path / "file"
    blocker.write_text("")
    for module in ("exohil.firmware.main", "exohil.plant.main"):
        done = subprocess.run([sys.executable, "-m", module, "--out", str(blocker / "run"), "-i", "exohil",
                               "-c", "exohil-nobody-here"], capture_output=True, text=True, timeout=60)
        assert done.returncode == 2, done.stderr
        assert done.stderr.strip().count("\n") == 0 and f"--out {blocker / 'run'}" in done.stderr, done.stderr
        assert "Traceback" not in done.stderr
    made = tmp_path / "new" / "deeper"
    subprocess.run([sys.executable, "-m", "exohil.plant.main", "--out", str(made), "-i", "exohil",
                    "-c", "exohil-nobody-here"], capture_output=True, text=True, timeout=60)
    assert made.is_dir()                          # a missing directory is made (the bus then fails: rc 2)


class QueuedBus:
    """A bus whose receive queue the test fills; the drives answer each SYNC at once."""

    def __init__(self):
        self.codec, self.queue, self.sent = Codec(), [], []
        self.counts = {"Hip": 1000, "Knee": 2000}

    def tpdo1(self, j, counts):
        return self.codec.encode(f"TPDO1_{j}", {f"Statusword_{j}": statusword(DriveState.OPERATION_ENABLED),
                                                f"PositionActual_{j}": counts, f"TorqueActual_{j}": 0})

    def send(self, frame):
        self.sent.append(frame)
        decoded = self.codec.decode(frame)
        if decoded and decoded[0] == "SYNC":
            self.queue += [self.tpdo1(j, c) for j, c in self.counts.items()]

    def recv(self, timeout=None):
        return self.queue.pop(0) if self.queue else None


def test_an_answer_queued_before_its_sync_is_never_taken_for_that_sync_s_answer():
    """A TPDO1 pair copied onto the bus just before the SYNC (a stalled drive's answer to the last
    SYNC, or a replay) waits in the firmware's receive queue: the SYNC's window must not take it
    for its answer (it would shift the sample by a period), and it is counted late."""
    s = load_scenario()
    bus = QueuedBus()
    node = pid_node(s, bus.send)
    loop = Loop(node, bus, s, realtime=False)
    bus.queue += [bus.tpdo1("Hip", 999_999), bus.tpdo1("Knee", 999_999)]      # before the SYNC
    loop.sync_and_wait(None)
    assert {j: node.feedback[j]["counts"] for j in JOINTS} == {"Hip": 1000, "Knee": 2000}   # the real answers
    assert node.late_frames == 2 and node.surplus_frames == 0
