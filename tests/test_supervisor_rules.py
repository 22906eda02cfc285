"""One test per supervisor rule, on the firmware's own frame handling and cycle (FirmwareNode),
fed frame by frame as the bus would: each rule fires mid-run on the fault it names, and not on
the near miss next to it (docs/bus.md, "Supervision")."""
import math
import time

import can
import pytest

from exohil.bus.codec import Codec
from exohil.bus.units import torque_to_permille
from exohil.dbc.cia402 import JOINTS, Controlword, DriveState, NmtCommand, NmtState, statusword
from exohil.firmware.loop import Loop
from exohil.firmware.node import FirmwareNode
from exohil.firmware.registry import build_controller
from exohil.firmware.supervisor import Fault, innovation_bound_rad
from exohil.firmware.torque_report import TorqueReport
from exohil.model.reference import build_reference
from exohil.scenario.loader import load_scenario

ENABLED = statusword(DriveState.OPERATION_ENABLED)
CPR = 2 ** 20


class Harness:
    """A FirmwareNode in RUNNING, with the drives' answers written by the test."""

    def __init__(self):
        self.s = load_scenario(None)
        self.s = self.s.with_section(controller=self.s.controller.__class__(name="pid"))
        self.codec = Codec()
        self.sent: list[can.Message] = []
        controller = build_controller("pid", self.s.params_for("pid"), self.s.leg, build_reference(self.s),
                                      self.s.run.ts_s, self.s.actuators.limits_nm)
        self.node = FirmwareNode(self.s, controller, Codec(), self.on_sent)
        self.node.state = "RUNNING"
        self.k = 0
        self.angles_deg = {"Hip": 20.0, "Knee": 10.0}
        self.torque_override: dict[str, int] = {}
        # the drives' torques as synchronous RPDOs act (next_sync): latched on receipt, in force
        # from the next SYNC; 6077h at a SYNC reports the torque in force until then (‰)
        self.latched = {j: 0 for j in JOINTS}
        self.in_force = {j: 0 for j in JOINTS}
        self.reported = {j: 0 for j in JOINTS}

    def on_sent(self, frame):
        self.sent.append(frame)
        decoded = self.codec.decode(frame)
        if decoded and decoded[0] == "SYNC":
            self.reported, self.in_force = dict(self.in_force), dict(self.latched)
        elif decoded and decoded[0].startswith("RPDO1_"):
            j = decoded[0][6:]
            self.latched[j] = decoded[1][f"TargetTorque_{j}"]

    def frame(self, name, **signals):
        self.node.on_frame(self.codec.encode(name, signals), 0.0)

    def tpdo1(self, j, sw=ENABLED, angle_deg=None):
        angle = self.angles_deg[j] if angle_deg is None else angle_deg
        torque = self.torque_override.get(j, self.reported[j])
        self.frame(f"TPDO1_{j}", **{f"Statusword_{j}": sw, f"PositionActual_{j}": round(angle / 360 * CPR),
                                    f"TorqueActual_{j}": torque})

    def cycle(self, extra=None, answer=True) -> bool:
        """SYNC, both TPDO1 (unless not ``answer``), ``extra()`` frames, then the control cycle."""
        self.node.send_sync()
        if answer:
            for j in JOINTS:
                self.tpdo1(j)
        if extra:
            extra()
        ok = self.node.cycle(self.k, 0.0)
        self.k += 1
        return ok

    def last_words(self):
        words = {}
        for f in self.sent[-10:]:
            decoded = self.codec.decode(f)
            if decoded and decoded[0].startswith("RPDO1_"):
                j = decoded[0][6:]
                words[j] = (int(decoded[1][f"Controlword_{j}"]), decoded[1][f"TargetTorque_{j}"])
        return words


@pytest.fixture
def rig():
    h = Harness()
    for _ in range(5):
        assert h.cycle()
    return h


def assert_safe(rig, fault):
    assert rig.node.faults & fault, rig.node.faults
    assert rig.node.state == "SAFE_STOP"
    assert rig.last_words() == {j: (Controlword.QUICK_STOP, 0) for j in JOINTS}


def test_a_good_run_raises_nothing(rig):
    for _ in range(50):
        assert rig.cycle()
    assert rig.node.faults == Fault.NONE and rig.node.deadline_misses == 0


def test_a_sync_from_another_node_is_a_sync_conflict_in_that_cycle(rig):
    assert not rig.cycle(extra=lambda: rig.frame("SYNC", SyncCounter=7))
    assert_safe(rig, Fault.SYNC_CONFLICT)


def test_an_rtr_frame_on_the_sync_id_is_ignored_not_taken_for_a_sync(rig):
    rtr = can.Message(arbitration_id=0x080, is_remote_frame=True, dlc=0, is_extended_id=False)
    assert rig.cycle(extra=lambda: rig.node.on_frame(rtr, 0.0))
    assert rig.node.codec.ignored["rtr"] == 1 and rig.node.faults == Fault.NONE


def test_a_surplus_tpdo1_rejects_the_sample_and_a_run_of_them_is_a_pdo_sequence_fault(rig):
    misses = rig.node.deadline_misses
    assert rig.cycle(extra=lambda: rig.tpdo1("Knee", angle_deg=11.0))      # one surplus: sample rejected
    assert rig.node.deadline_misses == misses + 1 and rig.node.surplus_frames == 1
    assert rig.cycle()                                                     # a clean window resets the run
    for i in range(rig.s.supervisor.pdo_errors_to_safe):
        ok = rig.cycle(extra=lambda: rig.tpdo1("Knee"))
        assert ok == (i < rig.s.supervisor.pdo_errors_to_safe - 1)
    assert_safe(rig, Fault.PDO_SEQUENCE)


def test_a_late_tpdo1_is_dropped_or_costs_one_sample_never_a_shift_of_the_later_ones(rig):
    assert rig.cycle(answer=False)                          # a cycle whose answers did not come in time
    late = rig.node.late_frames
    for j in JOINTS:                                        # they come after the cycle ran: dropped
        rig.tpdo1(j, angle_deg=0.0)
    assert rig.node.late_frames == late + 2
    misses = rig.node.deadline_misses
    assert rig.cycle(extra=lambda: rig.tpdo1("Hip"))        # one slipped into the next window: rejected
    assert rig.node.deadline_misses == misses + 1
    for _ in range(20):                                     # and every later sample is used again
        assert rig.cycle()
    assert rig.node.deadline_misses == misses + 1 and rig.node.faults == Fault.NONE


def test_a_dropped_tpdo1_costs_one_sample_only(rig):
    rig.node.send_sync()
    rig.tpdo1("Hip")                                        # the knee's answer is lost
    assert rig.node.cycle(rig.k, 0.0)
    rig.k += 1
    misses = rig.node.deadline_misses
    for _ in range(20):
        assert rig.cycle()
    assert rig.node.deadline_misses == misses and rig.node.faults == Fault.NONE


def test_fast_smooth_motion_is_plausible(rig):
    rate = 0.0
    for _ in range(20):                                                  # up to 600 deg/s at 10^4 deg/s²
        rate = min(rate + 1e4 * rig.s.run.ts_s, 600.0)
        rig.angles_deg["Knee"] += rate * rig.s.run.ts_s
        assert rig.cycle()
    assert rig.node.rejected_samples == 0


def test_one_implausible_jump_is_rejected_as_a_missed_sample_and_three_are_a_fault(rig):
    sup, ts = rig.s.supervisor, rig.s.run.ts_s
    hip_accel = math.degrees(rig.node.accel_bounds[0])                      # deg/s², from the leg model
    allowance = 0.5 * hip_accel * ts ** 2 + sup.plausibility_margin_deg    # deg, one period
    rig.angles_deg["Hip"] += 0.9 * allowance                             # just inside: accepted
    assert rig.cycle() and rig.node.rejected_samples == 0
    for _ in range(3):
        assert rig.cycle()                                               # stopped again: accepted
    assert rig.node.rejected_samples == 0
    rig.angles_deg["Hip"] += 40.0                                        # a spoofed in-range jump
    assert rig.cycle() and rig.node.rejected_samples == 1
    assert rig.node.last_measurement[0] < math.radians(rig.angles_deg["Hip"] - 30)   # the jump was not used
    rig.angles_deg["Hip"] -= 40.0
    assert rig.cycle() and rig.node.implausible_run == 0                 # back: accepted again
    rig.angles_deg["Hip"] += 20.0                                        # a jump that stays (slipped encoder)
    results = [rig.cycle() for _ in range(sup.implausible_to_safe)]
    assert results == [True] * (len(results) - 1) + [False]              # not accepted however long it lasts
    assert_safe(rig, Fault.IMPLAUSIBLE_FEEDBACK)


@pytest.mark.parametrize("frame", ["RPDO1_Knee", "NMT"])
def test_a_command_from_another_node_is_a_foreign_command_fault(rig, frame):
    signals = ({"Controlword_Knee": 0x000F, "TargetTorque_Knee": 500} if frame == "RPDO1_Knee"
               else {"NmtCommand": int(NmtCommand.STOP), "NmtNodeId": 2})
    assert not rig.cycle(extra=lambda: rig.frame(frame, **signals))
    assert_safe(rig, Fault.FOREIGN_COMMAND)


def test_torque_actual_away_from_the_command_for_three_cycles_is_a_mismatch(rig):
    tol = rig.s.supervisor.torque_tolerance_permille
    for _ in range(5):           # at the tolerance from the torque that acted before the SYNC: fine
        rig.node.send_sync()
        rig.torque_override["Hip"] = rig.reported["Hip"] + tol
        for j in JOINTS:
            rig.tpdo1(j)
        assert rig.node.cycle(rig.k, 0.0)
        rig.k += 1
    n = rig.s.supervisor.torque_mismatch_cycles
    results = []
    for _ in range(n):
        rig.node.send_sync()
        rig.torque_override["Hip"] = rig.reported["Hip"] + tol + 200
        for j in JOINTS:
            rig.tpdo1(j)
        results.append(rig.node.cycle(rig.k, 0.0))
        rig.k += 1
    assert results == [True] * (n - 1) + [False]
    assert_safe(rig, Fault.TORQUE_MISMATCH)


@pytest.mark.parametrize("rpdo_apply, accepted, refused", [
    ("next_sync", (100, 400, 450, 60), (700, 40, 250)),   # acted: sent after k−2 (400), or k−3 (100);
    ("on_receipt", (400, 700, 750), (100, 300, 550)),      # not the span between two distant commands
    ("ideal", (400, 700), (100, 550))])
def test_the_torque_a_drive_reports_is_compared_with_the_command_that_acted_before_its_sync(rpdo_apply, accepted,
                                                                                           refused):
    """6077h at SYNC k is the torque of the interval before SYNC k. Under next_sync that is the
    command sent after SYNC k−2: a drive reporting the one just sent (700 ‰, as the rig's own
    plant once did) reports a torque that has not acted yet."""
    for actual in accepted + refused:
        report = TorqueReport(rpdo_apply, 50)
        for command in (100, 400, 700):                   # sent after SYNC k−3, k−2, k−1 (‰)
            report.sent(command)
        assert report.matches(actual) == (actual in accepted), actual


def test_a_drive_that_has_shown_its_report_lag_is_held_to_it():
    """Both lags are accepted until a drive has shown which one it reports; then a report that
    turns stale by a period (a shifted answer) no longer passes as a lagging one."""
    prompt, lagging, mixed = (TorqueReport("next_sync", 50) for _ in range(3))
    commands = [100 * (i % 7) for i in range(40)]          # far apart from period to period
    for i, c in enumerate(commands):
        for r in (prompt, lagging, mixed):
            r.sent(c)
        if i >= 3:
            assert prompt.matches(prompt.candidates()[0]) and lagging.matches(lagging.candidates()[1])
            assert mixed.matches(mixed.candidates()[i % 2])
    assert (prompt.lag, lagging.lag, mixed.lag) == (0, 1, None)
    assert not prompt.matches(prompt.candidates()[1])       # one period stale: a mismatch now
    assert mixed.matches(mixed.candidates()[1]) and mixed.matches(mixed.candidates()[0])


def test_a_torque_actual_that_lags_one_period_more_is_not_a_mismatch(rig):
    """A low-pass current loop: 6077h at SYNC k reports the torque of [k−2, k−1), between the two
    last commands in force: the rule accepts the span of those two."""
    lagged = dict(rig.reported)
    for i in range(30):
        rig.node.send_sync()
        rig.torque_override, lagged = lagged, dict(rig.reported)
        for j in JOINTS:
            rig.tpdo1(j)
        assert rig.node.cycle(rig.k, 0.0), rig.node.faults
        rig.k += 1


@pytest.mark.parametrize("nmt", [NmtState.PRE_OPERATIONAL, NmtState.STOPPED, NmtState.BOOT_UP])
def test_a_drive_heartbeat_that_is_not_operational_while_running_is_a_fault(rig, nmt):
    assert rig.cycle(extra=lambda: rig.frame("HB_Hip", NmtState_Hip=int(NmtState.OPERATIONAL)))
    assert not rig.cycle(extra=lambda: rig.frame("HB_Hip", NmtState_Hip=int(nmt)))
    assert_safe(rig, Fault.DRIVE_NMT_STATE)


def test_a_drive_leaving_operation_enabled_is_drive_not_enabled(rig):
    rig.node.send_sync()
    rig.tpdo1("Hip")
    rig.tpdo1("Knee", sw=statusword(DriveState.SWITCHED_ON))
    assert not rig.node.cycle(rig.k, 0.0)
    assert_safe(rig, Fault.DRIVE_NOT_ENABLED)


def test_an_emcy_is_acted_on_in_the_cycle_it_arrives(rig):
    assert not rig.cycle(extra=lambda: rig.frame("EMCY_Knee", EmcyErrorCode_Knee=0x2310, EmcyErrorRegister_Knee=1,
                                                 EmcyCategory_Knee=0, EmcyInfo_Knee=0))
    assert_safe(rig, Fault.EMERGENCY)


def test_three_cycles_without_feedback_are_a_feedback_timeout_two_are_not(rig):
    n = rig.s.supervisor.missed_cycles_to_safe
    assert all(rig.cycle(answer=False) for _ in range(n - 1))
    assert rig.cycle()
    results = [rig.cycle(answer=False) for _ in range(n)]
    assert results == [True] * (n - 1) + [False]
    assert_safe(rig, Fault.FEEDBACK_TIMEOUT)


class ScriptedBus:
    """recv() hands out the scripted frames, then nothing; counts the calls."""

    def __init__(self, frames):
        self.frames, self.calls, self.sent = list(frames), 0, []

    def recv(self, timeout=None):
        self.calls += 1
        return self.frames.pop(0) if self.frames else None

    def send(self, frame):
        self.sent.append(frame)


def test_an_emcy_ends_the_feedback_wait_at_once():
    h = Harness()
    emcy = h.codec.encode("EMCY_Hip", {"EmcyErrorCode_Hip": 0x2310, "EmcyErrorRegister_Hip": 1,
                                       "EmcyCategory_Hip": 0, "EmcyInfo_Hip": 0})
    bus = ScriptedBus([emcy])
    h.node.send = bus.send
    loop = Loop(h.node, bus, h.s, realtime=False)
    loop.sync_and_wait(None, wait_s=30.0)        # would wait 30 s for the TPDO1s without the rule
    assert bus.calls <= 2 and h.node.alarms & Fault.EMERGENCY      # (the first read: the drain before the SYNC)


def moving_reference(cycles=200, deg_per_cycle=0.5):
    return [((math.radians(20 + deg_per_cycle * k), math.radians(10.0)), (0.0, 0.0)) for k in range(cycles)]


def test_a_frozen_encoder_while_the_reference_moves_is_a_fault():
    h = Harness()
    h.node.reference_rad = moving_reference()
    for _ in range(5):                                       # moving with the reference: fine
        h.angles_deg["Hip"] += 0.5
        assert h.cycle()
    n = h.s.supervisor.frozen_samples(h.s.run.ts_s)
    results = [h.cycle() for _ in range(n - 1)]             # the hip count stops changing: with the
    assert results == [True] * (n - 2) + [False]            # last moving one, n samples on one count
    assert_safe(h, Fault.ENCODER_FROZEN)


def test_a_still_encoder_under_a_still_reference_is_not_frozen():
    h = Harness()
    h.node.reference_rad = moving_reference(deg_per_cycle=0.0)
    assert all(h.cycle() for _ in range(50)) and h.node.faults == Fault.NONE


def test_the_acceleration_bounds_come_from_the_leg_and_the_torque_limits():
    from exohil.firmware.supervisor import joint_acceleration_bounds
    h = Harness()
    hip, knee = h.node.accel_bounds
    assert 100 < hip < knee                                  # the shank is the lighter link
    weaker = joint_acceleration_bounds(h.s.leg, (25.0, 12.5), h.s.supervisor)
    assert weaker[0] < hip and weaker[1] < knee              # half the torque, less acceleration


class AnsweringBus:
    """Answers every SYNC with both TPDO1 in a fixed drive state (a drive that will not enable)."""

    def __init__(self, codec, state, hip_deg=20.0):
        self.codec, self.state, self.hip_deg = codec, state, hip_deg
        self.queue, self.sent = [], []

    def send(self, frame):
        self.sent.append(frame)
        decoded = self.codec.decode(frame)
        if decoded and decoded[0] == "SYNC":
            for j, deg in (("Hip", self.hip_deg), ("Knee", 10.0)):
                self.queue.append(self.codec.encode(f"TPDO1_{j}", {
                    f"Statusword_{j}": statusword(self.state), f"PositionActual_{j}": round(deg / 360 * CPR),
                    f"TorqueActual_{j}": 0}))

    def recv(self, timeout=None):
        return self.queue.pop(0) if self.queue else None


def enabling_loop(state, **supervisor):
    import dataclasses
    h = Harness()
    h.s = h.s.with_section(supervisor=dataclasses.replace(h.s.supervisor, **supervisor))
    h.node.s = h.s
    bus = AnsweringBus(h.codec, state)
    h.node.send = bus.send
    h.sent = bus.sent                                        # last_words() reads what went on this bus
    h.node.state = "ENABLING"
    return h, bus, Loop(h.node, bus, h.s, realtime=False)


def test_drives_that_never_enable_end_in_the_safe_state_at_the_enable_timeout_in_simulated_time():
    h, bus, loop = enabling_loop(DriveState.SWITCH_ON_DISABLED, enable_timeout_s=0.2, feedback_timeout_s=0.05)
    assert not loop.enable(time.monotonic() + 1e-3)          # lock-step: the wall clock's deadline does not count
    syncs = sum(1 for f in bus.sent if h.codec.decode(f) and h.codec.decode(f)[0] == "SYNC")
    assert syncs == math.floor(round(0.2 / h.s.run.ts_s, 6)) + 1        # the first SYNC period past 0.2 s
    assert_safe(h, Fault.ENABLE_TIMEOUT)


def test_the_start_up_is_bounded_by_the_lockstep_allowance_not_the_boot_timeout():
    sup = load_scenario(None).supervisor
    assert sup.startup_s(realtime=True) == sup.boot_timeout_s
    assert sup.startup_s(realtime=False) == max(sup.boot_timeout_s, sup.lockstep_startup_s) > sup.boot_timeout_s
    assert sup.sdo_answer_s(realtime=True) == sup.sdo_timeout_s < sup.sdo_answer_s(realtime=False)


def test_an_emcy_while_enabling_is_acted_on_at_once():
    h, bus, loop = enabling_loop(DriveState.SWITCH_ON_DISABLED, enable_timeout_s=30.0)
    bus.queue.append(h.codec.encode("EMCY_Knee", {"EmcyErrorCode_Knee": 0x2310, "EmcyErrorRegister_Knee": 1,
                                                  "EmcyCategory_Knee": 0, "EmcyInfo_Knee": 0}))
    started = time.monotonic()
    assert not loop.enable(time.monotonic() + 30.0)
    assert time.monotonic() - started < 5.0
    assert_safe(h, Fault.EMERGENCY)


def nmt_frames(rig):
    out = []
    for f in rig.sent:
        decoded = rig.codec.decode(f)
        if decoded and decoded[0] == "NMT":
            out.append((int(decoded[1]["NmtCommand"]), int(decoded[1]["NmtNodeId"])))
    return out


def hold(rig, knee_state):
    rig.node.send_sync()
    rig.tpdo1("Hip", sw=statusword(DriveState.QUICK_STOP_ACTIVE))
    rig.tpdo1("Knee", sw=statusword(knee_state))
    rig.node.hold_cycle(rig.k)
    rig.k += 1


@pytest.mark.parametrize("knee_state, escalated", [(DriveState.OPERATION_ENABLED, True),
                                                   (DriveState.QUICK_STOP_ACTIVE, False)])
def test_a_drive_still_enabled_after_its_quick_stop_is_sent_nmt_pre_operational(rig, knee_state, escalated):
    assert not rig.cycle(extra=lambda: rig.frame("SYNC", SyncCounter=7))     # any fault: the safe state
    hold(rig, knee_state)                                                     # one SYNC after the quick stop
    expected = [(int(NmtCommand.ENTER_PRE_OPERATIONAL), 2)] if escalated else []
    assert nmt_frames(rig) == expected
    hold(rig, knee_state)
    assert nmt_frames(rig) == expected                                        # once


class Scripted:
    """A law whose commands and predictions the test writes (the rest: the PID's)."""

    def __init__(self, inner):
        self.inner, self.name = inner, inner.name
        self.command = None          # (hip, knee) N·m to return instead of the PID's
        self.prediction = None       # (hip, knee) rad the law predicts for the next sample

    def reset(self, measured):
        self.inner.reset(measured)

    def step(self, k, measured):
        out = self.inner.step(k, measured)
        return out if self.command is None else self.command

    def predicted_rad(self):
        return self.prediction

    def diagnostics(self):
        return self.inner.diagnostics()


@pytest.fixture
def scripted(rig):
    rig.node.controller = Scripted(rig.node.controller)
    return rig


@pytest.mark.parametrize("bad", [(math.nan, 0.0), (0.0, math.inf), (50.5, 0.0), (0.0, -25.5)])
def test_a_command_that_is_not_finite_or_beyond_the_limit_is_a_fault_in_that_cycle(scripted, bad):
    assert scripted.cycle()
    scripted.node.controller.command = bad
    assert not scripted.cycle()
    assert_safe(scripted, Fault.COMMAND_INVALID)


def test_a_law_that_raises_is_a_command_fault_not_a_crash(scripted):
    def overflow(k, measured):
        raise OverflowError("math range error")
    scripted.node.controller.step = overflow
    assert not scripted.cycle()
    assert_safe(scripted, Fault.COMMAND_INVALID)


def test_a_spike_of_the_law_is_held_a_step_it_keeps_goes_out_a_period_later(scripted):
    law, node, limit = scripted.node.controller, scripted.node, scripted.s.actuators.limits_nm[0]
    bound = scripted.s.supervisor.command_step_ratio * limit
    hip, knee = node.last_command                            # the PID's command in force (N·m)
    start = hip - 0.5 * bound * (1 if hip > 0 else -1)
    away = 1.05 * bound * (1 if start < 0 else -1)
    law.command = (start, knee)                              # a step inside the bound: sent
    assert scripted.cycle() and node.held_commands == 0
    sent = lambda: scripted.last_words()["Hip"][1]           # noqa: E731
    permille = lambda nm: torque_to_permille(nm, node.rated["Hip"])   # noqa: E731
    assert sent() == permille(start)
    law.command = (start + away, knee)                       # a spike: held
    assert scripted.cycle() and node.held_commands == 1 and sent() == permille(start)
    law.command = (start, knee)                              # and gone (a step back): it never reached the drive
    assert scripted.cycle() and node.held_commands == 2 and sent() == permille(start)
    assert scripted.cycle() and node.command_step_run == 0   # the law holds still: the run is over
    law.command = (start + away, knee)                       # a step the law keeps (the start-up's 25 -> 50)
    assert scripted.cycle() and sent() == permille(start)
    assert scripted.cycle() and sent() == permille(start + away) and node.command_step_run == 0


def test_a_law_swinging_between_its_limits_is_a_command_step_fault(scripted):
    law, limit = scripted.node.controller, scripted.s.actuators.limits_nm[0]
    results, knee = [], scripted.node.last_command[1]
    law.command = (limit, knee)
    assert scripted.cycle() and scripted.node.command_step_run == 0
    for i in range(scripted.s.supervisor.command_steps_to_safe):    # each period a step of twice the limit
        law.command = (limit if i % 2 else -limit, knee)
        results.append(scripted.cycle())
    assert results == [True] * (len(results) - 1) + [False]
    assert_safe(scripted, Fault.COMMAND_STEP)


def test_a_sample_outside_the_innovation_gate_is_rejected_and_three_are_a_fault(scripted):
    law, node, sup, ts = scripted.node.controller, scripted.node, scripted.s.supervisor, scripted.s.run.ts_s
    gate_deg = math.degrees(innovation_bound_rad(node.accel_bounds[0], 1, ts, sup))
    hip = scripted.angles_deg["Hip"]
    law.prediction = (math.radians(hip), math.radians(scripted.angles_deg["Knee"]))
    scripted.angles_deg["Hip"] = hip + 0.9 * gate_deg        # inside the gate: used
    assert scripted.cycle() and node.rejected_samples == 0
    assert node.last_measurement[0] == pytest.approx(math.radians(hip + 0.9 * gate_deg), abs=1e-5)
    scripted.angles_deg["Hip"] = hip + 1.2 * gate_deg        # inside the plausibility bound, outside the gate
    assert scripted.cycle() and node.rejected_samples == 1 and node.gated_samples == 1
    scripted.angles_deg["Hip"] = hip                         # back on the prediction: accepted
    assert scripted.cycle() and node.implausible_run == 0
    scripted.angles_deg["Hip"] = hip + 1.2 * gate_deg * 3 ** 2   # stays off: the gate grows as a·(n·Ts)²
    results = [scripted.cycle() for _ in range(sup.implausible_to_safe)]
    assert results == [True] * (len(results) - 1) + [False]
    assert_safe(scripted, Fault.IMPLAUSIBLE_FEEDBACK)


def test_the_innovation_gate_grows_with_the_periods_since_the_last_sample():
    sup = load_scenario(None).supervisor
    one, three = (innovation_bound_rad(300.0, n, 0.002, sup) for n in (1, 3))
    margin = math.radians(sup.innovation_margin_deg)
    assert one == pytest.approx(300.0 * 0.002 ** 2 + margin)
    assert three - margin == pytest.approx(9 * (one - margin))
