"""The firmware's node: frames in (each supervised as it arrives), the control cycle (the law,
the supervisor's rules of ``firmware/supervisor.py``, the command checks), commands and
diagnostics out through an injected ``send``; the trace rows and ``firmware.json``'s summary.
No loop and no bus of its own: ``firmware/loop.py`` drives it, over the bus or in a test.
"""
from __future__ import annotations

import math
import threading
import time

import numpy as np

from exohil.bus.codec import Codec
from exohil.bus.frame_faults import DelayedFrames, FrameFaults, frame_id_sent_by, route
from exohil.bus.units import counts_to_rad, torque_to_permille
from exohil.dbc.cia402 import (JOINTS, NO_SATURATED_SIGNAL, SENSOR_SATURATED, ArithMode, ControllerState, DriveState, NmtState, next_sync_counter,
                       state_from_statusword)
from exohil.firmware.cia402_master import next_controlword
from exohil.firmware.decoupling import disturbance_torque
from exohil.firmware.supervisor import (Fault, describe, joint_acceleration_bounds)
from exohil.firmware.torque_report import TorqueReport
from exohil.model.reference import build_reference
from exohil.record.row_store import RowStore
from exohil.record.stage_budget import CallTimer, NullBudget


from exohil.firmware.node_rules import NodeRules
from exohil.firmware.node_constants import (ROW_WIDTH, log, STAMP_TRUST_S, ENDINGS, CONTROL, ENCODE, ROWS,
                                            SUPERVISION)



class FirmwareNode(NodeRules):
    """Frame handling and the control cycle; ``send`` is injected, the loop lives in ``run``."""

    def __init__(self, scenario, controller, codec: Codec, send):
        self.s, self.controller, self.codec, self.bus_send = scenario, controller, codec, send
        self.budget = NullBudget()                # the cycle's stages (the process sets a StageBudget)
        self.cork = self.flush = lambda: None     # frames gathered into one burst (bus/outbox.py)
        self.frame_faults = FrameFaults(scenario.fault, frame_id_sent_by(codec, scenario.fault, "Controller"))
        self.delayed = DelayedFrames()
        self.k_now = -1                           # the cycle being run (-1: booting, enabling)
        self.fault_wall_s = None
        self.cpr = {j: scenario.sensors.encoder_counts_per_rev for j in JOINTS}   # until a drive reports 608Fh
        self.sdo = None                           # the SDO client while the drives are configured
        self.drive_config: dict = {}
        self.config_error: str | None = None
        self.boot_ms: dict = {}                   # wall time of boot-up wait, and configuration + enable
        self.send_lock = threading.Lock()         # the SDO worker sends too
        self.rated = dict(zip(JOINTS, scenario.drives.rated_nm))
        self.feedback: dict[str, dict] = {}
        self.sync_count = 0                       # SYNCs sent
        self.window_open = False                  # between a SYNC and the cycle that uses its answers
        self.late_frames = 0
        self.drive_hb = {j: None for j in JOINTS}         # wall time (monotonic s) of each drive's last heartbeat
        self.drive_hb_sync = {j: 0 for j in JOINTS}       # SYNCs sent by then (lock-step: simulated time)
        self.realtime = False                             # set by the loop: heartbeats judged on the wall clock only
        self.nmt_state = NmtState.PRE_OPERATIONAL         # the firmware's own NMT state, in its heartbeat
        self.sync_with_counter = True                     # 1019h on every drive (else SYNC without the counter)
        self.reads_sensor = getattr(controller, "uses_torque_sensor", False)
        self.sensor_sample = None                 # this window's TPDO1_Sensor (a SensorReading)
        self.sensor_hb = None                     # wall time of the sensor's last heartbeat
        self.sensor_nmt = None
        self.sensor_late = 0                      # TPDO1_Sensor frames after their window
        self.sensor_state_sent = None             # DIAG_Sensor: the state last reported
        self.drive_nmt = {j: None for j in JOINTS}
        self.booted = set()
        self.emcy = Fault.NONE
        self.alarms = Fault.NONE                  # faults seen in frames; they end the feedback wait
        self.surplus_frames = 0
        self.window_surplus = False               # this SYNC window had a surplus TPDO1
        self.window_stale = False                 # this SYNC window had a TPDO1 on the wire before its SYNC
        self.stale_frames = 0                     # TPDO1 frames on the wire before the SYNC of their window
        self.sync_wall = None                     # time.time() just before the last SYNC went out
        self.out_of_step: list[bool] = []         # per recent SYNC window: an answer out of step with it
                                                  # (surplus, before its SYNC, or after its cycle)
        self.wire_echo = False                    # the bus loops our frames back in wire order (receive own)
        self.wall_stamps = False                  # a live bus stamping on this machine's wall clock, no loop-back
        self.sync_echo_pending = False            # our SYNC sent, its loop-back not read yet
        self.sync_id = codec.db.get_message_by_name("SYNC").frame_id
        self.rejected_samples = 0                 # implausible position samples, counted as missed
        self.gated_samples = 0                    # of those, rejected by the innovation gate
        self.held_commands = 0                    # periods whose law stepped too far: the command in force held
        self.command_step_run = 0
        self.implausible_run = 0
        self.mismatch_run = 0
        self.sent_permille = {j: 0 for j in JOINTS}     # the command of the last cycle (in force now)
        self.torque_reports = {j: TorqueReport(scenario.drives.rpdo_apply, scenario.supervisor.torque_tolerance_permille)
                               for j in JOINTS}        # what each drive's 6077h reports (firmware/torque_report.py)
        self.limits_nm = scenario.actuators.limits_nm   # the firmware's torque limits (lowered to a drive's clamp)
        self.controller_for = None                      # scenario -> the controller (to rebuild it at new limits)
        self.armed_consumers: list[int] = []            # drives whose heartbeat consumer the boot armed
        self.disarmed: dict = {}                        # the end's disarming of those consumers
        self.commands_sent_at = 0.0               # monotonic s: when the last RPDO1 pair left
        self.sync_lateness_us = math.nan          # real time: this cycle's SYNC after its slot (µs)
        self.accepted_at = -1                     # cycle of the last accepted position sample
        self.accepted_rate = (None, None)         # joint rates between the last two accepted samples (rad/s)
        self.accel_bounds = joint_acceleration_bounds(scenario.leg, scenario.actuators.limits_nm,
                                                      scenario.supervisor)      # rad/s², hip and knee
        self.last_counts: tuple | None = None
        self.frozen_run = [0, 0]                  # samples in a row on the same count, per joint
        self.reference_rad: list = []             # the planned reference per cycle (the frozen-encoder rule)
        self.sync_counter = 0
        self.last_cw = {j: 0 for j in JOINTS}
        self.state = "BOOT"
        self.faults = Fault.NONE
        self.deadline_misses = 0
        self.consecutive_misses = 0
        # per cycle, in flat memory (record/row_store.py): a soak does not grow with its length
        self.rows = RowStore(ROW_WIDTH)
        self.compute_us = RowStore(1)             # supervisor + control law, µs, every computed cycle
        self.last_compute_us = 0.0
        self.max_compute_us = 0.0
        self.latency_us = RowStore(1)             # SYNC → last TPDO1 of the window, µs, fresh cycles
        self.last_latency_us = 0.0
        self.counter = 0
        self.last_measurement = None
        self.last_sample_fresh = False
        self.safe_since = None                    # cycle of the safe state's first quick stop
        self.entry_faults = Fault.NONE            # the faults that caused the safe state
        self.escalated: set[str] = set()          # drives sent NMT pre-operational in the safe state
        self.started = False                      # the controller was reset at its first sample
        self.last_command = (0.0, 0.0)
        self.law_command = None                   # the law's output of the last period (the step rule compares)
        self.saturation = 0
        self.was_saturated = 0          # for the recording's saturation-onset events
        self.arith_signals_seen = 0     # for the recording's fixed-point saturation events
        self.arith_total_seen = 0.0
        # each diagnostics message at its DBC cycle time (GenMsgCycleTime), in periods: at
        # Ts = 10 ms DIAG_Status/Timing/Disturbance go every period, at 1 kHz every tenth
        self.every = {name: max(1, round(codec.db.get_message_by_name(name).cycle_time / (1000 * scenario.run.ts_s)))
                      for name in ("DIAG_Status", "DIAG_Timing", "DIAG_Disturbance", "DIAG_Arith")}

    # -- frames in ---------------------------------------------------------------------
    def on_frame(self, frame, now: float) -> None:
        """Attribute a frame: a TPDO1 answers the SYNC whose window is open (from the SYNC to the
        cycle that uses it); one after the cycle is late and dropped, a second one of a drive in
        a window is surplus and the window's sample is rejected (a late answer that slipped into
        the next window shows up so, and costs that sample, never a shift of every later one).
        Frames only the firmware may send (SYNC, RPDO1, NMT) seen from another node are faults."""
        if not frame.is_rx:                 # our own frame, looped back by the bus in wire order
            if frame.arbitration_id == self.sync_id:
                self.sync_echo_pending = False        # answers from here on come after our SYNC
            return
        if self.sdo is not None and self.sdo.on_frame(frame):
            return
        decoded = self.codec.decode(frame)
        if decoded is None:
            return
        name, v = decoded
        if name.startswith("TPDO1_") and name != "TPDO1_Sensor":
            j = name[6:]
            if not self.window_open:                      # after this period's cycle ran: too late, drop
                self.late_frames += 1
                if self.out_of_step:                      # the window it came too late for
                    self.out_of_step[-1] = True
                return
            if self.sync_echo_pending or self.stamped_before_sync(frame):   # on the wire before our SYNC:
                self.stale_frames += 1                    # an answer to the last SYNC that came after its
                self.window_stale = True                  # cycle ran, so that window is out of step too
                if self.out_of_step:
                    self.out_of_step[-1] = True
                return
            if j in self.feedback:                        # a second answer in one window: reject the window
                self.surplus_frames += 1
                self.window_surplus = True
                return
            self.feedback[j] = {"statusword": int(v[f"Statusword_{j}"]), "counts": int(v[f"PositionActual_{j}"]),
                                "torque_permille": v[f"TorqueActual_{j}"], "t": now}
        elif name == "TPDO1_Sensor":
            if not self.window_open:
                self.sensor_late += 1
            else:            # a second one in a window: the first was a late answer to the last SYNC
                self.sensor_sample = SensorReading(v["InteractionTorqueHip"], v["InteractionTorqueKnee"],
                                                   bool(int(v["SensorStatus"]) & SENSOR_SATURATED))
        elif name == "HB_Sensor":
            self.sensor_hb, self.sensor_nmt = now, int(v["NmtState_Sensor"])
        elif name.startswith("HB_") and name != "HB_Controller":
            j = name[3:]
            self.drive_hb[j] = now
            self.drive_hb_sync[j] = self.sync_count
            self.drive_nmt[j] = int(v[f"NmtState_{j}"])
            self.booted.add(j)          # boot-up or any later heartbeat: the node is present
            if self.state == "RUNNING" and self.drive_nmt[j] != NmtState.OPERATIONAL:
                self.alarms |= Fault.DRIVE_NMT_STATE
        elif name.startswith("EMCY_"):
            j = name[5:]
            if int(v[f"EmcyErrorCode_{j}"]) != 0:
                self.emcy |= Fault.EMERGENCY
                self.alarms |= Fault.EMERGENCY
        elif name == "SYNC":                 # our own SYNC is never received back: another producer
            self.alarms |= Fault.SYNC_CONFLICT
        elif name.startswith("RPDO1_") or name == "NMT":
            self.alarms |= Fault.FOREIGN_COMMAND

    def stamped_before_sync(self, frame) -> bool:
        """The bus stamped the frame before this window's SYNC was sent, so it cannot answer it
        (it answers an earlier SYNC, or it is a copy). Only on a live bus whose stamps are this
        machine's wall clock and that gives no loop-back (``wall_stamps``: python-can-remote's
        relay, which stamps as it forwards), and only for a stamp within ``STAMP_TRUST_S`` of
        now; a stamp taken late errs towards accepting, never rejecting. Never in a replay of a
        log, whose stamps are the recorded run's."""
        t = frame.timestamp
        return (self.wall_stamps and self.sync_wall is not None and bool(t) and abs(t - time.time()) < STAMP_TRUST_S
                and t < self.sync_wall)

    def feedback_rad(self) -> tuple[float, float]:
        """This window's joint angles (rad), in the counts per revolution each drive reported."""
        return tuple(counts_to_rad(self.feedback[j]["counts"], self.cpr[j]) for j in JOINTS)

    def have_feedback(self) -> bool:
        return all(j in self.feedback for j in JOINTS)

    def drive_states(self) -> dict:
        return {j: state_from_statusword(self.feedback[j]["statusword"]) for j in JOINTS if j in self.feedback}

    # -- frames out --------------------------------------------------------------------
    def send(self, frame) -> None:
        """A frame to the bus, through the scenario's ``[fault]`` frame faults on the messages
        the firmware sends (SYNC, RPDO1, its heartbeat)."""
        with self.send_lock:
            route(self.frame_faults, frame, self.k_now, self.bus_send, self.delayed, time.monotonic())
        if self.fault_wall_s is None and self.frame_faults.log.hits:
            self.fault_wall_s = time.time()

    def send_sync(self) -> None:
        self.budget.cycle_done()                  # a cycle of the budget is SYNC to SYNC
        self.budget.enter(ENCODE)
        self.feedback = {}
        self.sensor_sample = None
        self.window_surplus = False
        self.window_stale = False
        self.window_open = True
        self.sync_count += 1
        if self.sync_with_counter:
            self.sync_counter = next_sync_counter(self.sync_counter)
        self.sync_wall = time.time()
        self.sync_echo_pending = self.wire_echo
        self.send(self.codec.sync(self.sync_counter if self.sync_with_counter else None))   # no 1019h: no data
        self.flush()                              # with the diagnostics gathered since the last cycle

    def send_commands(self, words: dict, torques_nm: tuple[float, float]) -> None:
        self.budget.enter(ENCODE)
        self.cork()                               # the pair leaves in one burst: in real time at once,
        for (j, cw), torque in zip(words.items(), torques_nm):     # in lock-step with the next SYNC
            self.last_cw[j] = int(cw)
            self.sent_permille[j] = torque_to_permille(torque, self.rated[j])
            self.torque_reports[j].sent(self.sent_permille[j])
            self.send(self.codec.encode(f"RPDO1_{j}", {f"Controlword_{j}": int(cw),
                                                        f"TargetTorque_{j}": self.sent_permille[j]}))
        if self.realtime or self.state != "RUNNING":     # lock-step: they act at the next SYNC, whenever
            self.flush()                                  # it goes; so they go with it, one system call
        self.commands_sent_at = time.monotonic()

    def send_heartbeat(self) -> None:
        """The firmware's heartbeat with its own NMT state: pre-operational until it starts the
        drives, operational while it runs them (the safe state's hold included), pre-operational
        again once it has released them."""
        self.send(self.codec.encode("HB_Controller", {"NmtState_Controller": int(self.nmt_state)}))

    def send_diagnostics(self, k: int, final: bool = False) -> None:
        """Each diagnostics message at its DBC cycle time (DIAG_Status, DIAG_Timing,
        DIAG_Disturbance every 10 ms: every fifth period at the default 2 ms, every period at
        10 ms; DIAG_Arith, sticky counters, every 100 ms), and all of them when the loop stops.
        DIAG_Status also goes at once when the state leaves RUNNING."""
        due = lambda name: final or k % self.every[name] == 0
        self.budget.enter(ENCODE)
        self.cork()                               # they go with the next SYNC (or before any wait)
        d = self.controller.diagnostics()
        last = self.last_compute_us
        if due("DIAG_Status"):
            self.send_status()
        if due("DIAG_Timing"):
            self.send(self.codec.encode("DIAG_Timing", {
                "DiagLastCycle": min(round(last), 65535), "DiagMaxCycle": min(round(self.max_compute_us), 65535),
                "DiagFeedbackLatency": min(round(self.last_latency_us), 65535),
                "DiagTimingCounter": k % 256}))
        clip = lambda x: max(-327.68, min(327.67, round(float(x), 2)))
        if due("DIAG_Disturbance"):
            self.send(self.codec.encode("DIAG_Disturbance", {
                "DiagDHatHip": clip(d.get("d_hat_theta", 0.0)), "DiagDHatKnee": clip(d.get("d_hat_phi", 0.0)),
                "DiagCycle": k}))
        if due("DIAG_Arith"):
            self.send(self.codec.encode("DIAG_Arith", arith_diagnostics(self.controller)))
        self.send_sensor_diagnostics(d, due("DIAG_Arith"))

    def send_status(self) -> None:
        self.counter = (self.counter + 1) % 16
        self.send(self.codec.encode("DIAG_Status", {
            "DiagState": int(ControllerState[self.state]), "DiagCounter": self.counter, "DiagFaultBits": int(self.faults),
            "DiagSaturation": self.saturation, "DiagDeadlineMisses": min(self.deadline_misses, 65535),
            "DiagBadFrames": min(self.codec.ignored_total, 65535)}))

    def send_sensor_diagnostics(self, d: dict, due: bool) -> None:
        """DIAG_Sensor: at DIAG_Arith's rate, and whenever the sensor's state changes."""
        if self.reads_sensor:
            status = self.controller.sensor.status
            if due or status.state != self.sensor_state_sent:
                self.sensor_state_sent = status.state
                hip, knee = (max(-32.768, min(32.767, round(x, 3))) for x in (d.get("hip_sensor_ff_nm", 0.0),
                                                                              d.get("knee_sensor_ff_nm", 0.0)))
                self.send(self.codec.encode("DIAG_Sensor", {
                    "DiagSensorState": int(status.state != "active"), "DiagSensorWeight": round(1000 * status.weight),
                    "DiagSensorFfHip": hip, "DiagSensorFfKnee": knee, "DiagSensorLosses": min(status.losses, 255)}))

    # -- the control cycle -----------------------------------------------------------------
    def cycle(self, k: int, now: float) -> bool:
        """One control period: freshness → supervisor → controller → words → frames.
        Returns False when the loop must go to the safe state."""
        t0 = time.perf_counter()
        budget = self.budget
        budget.enter(SUPERVISION)
        self.k_now = k
        self.window_open = False
        faults = self.check_feedback(k, now)
        self.faults |= faults
        if self.faults:
            self.enter_safe_state(k)
            return False
        fresh = self.last_sample_fresh
        if fresh and not self.started:
            self.controller.reset(self.last_measurement)
            self.started = True
        if self.started:       # a missing sample: the law advances on its own prediction
            measured = self.last_measurement if fresh else None
            budget.enter(CONTROL)
            try:
                if self.reads_sensor:
                    command = self.controller.step(k, measured, self.sensor_reading(now))
                else:
                    command = self.controller.step(k, measured)
            except (ArithmeticError, ValueError) as err:      # float overflow, a domain error
                log.error("cycle %d: the control law failed: %s", k, err)
                command = (math.nan, math.nan)
            budget.enter(SUPERVISION)
            command, fault = self.checked_command(command)
            if fault:
                self.faults |= fault
                self.enter_safe_state(k)
                return False
            self.last_command = command
            limits = self.s.actuators.limits_nm
            self.saturation = sum(1 << i for i, c in enumerate(command) if abs(c) >= limits[i] - 1e-9)
        self.last_compute_us = 1e6 * (time.perf_counter() - t0)      # supervisor + control law
        self.compute_us.append((self.last_compute_us,))
        self.max_compute_us = max(self.max_compute_us, self.last_compute_us)
        self.send_commands({j: next_controlword(DriveState.OPERATION_ENABLED, 0) for j in JOINTS}, self.last_command)
        budget.enter(ROWS)
        self.append_row(k, fresh)
        self.send_diagnostics(k)
        return True

    def sensor_reading(self, now: float):
        """This window's torque sensor sample, or None: none came, or the sensor's heartbeat is
        older than ``drive_heartbeat_timeout_s`` or reports it stopped
        (``firmware/torque_feedforward.py`` decides what that costs: a hold, then ESO-only)."""
        hb_ok = (self.sensor_hb is not None and now - self.sensor_hb <= self.s.supervisor.drive_heartbeat_timeout_s
                 and self.sensor_nmt != NmtState.STOPPED)
        return self.sensor_sample if hb_ok else None

    def expects_sensor_sample(self) -> bool:
        """The window waits a little for the sensor: the controller reads it, it is not lost,
        and this window's sample has not come yet (the drives' have)."""
        return (self.reads_sensor and self.state in ("ENABLING", "RUNNING") and self.sensor_sample is None
                and self.have_feedback() and self.controller.sensor.status.state == "active")










    def append_row(self, k: int, fresh: bool) -> None:
        d = self.controller.diagnostics()
        self.rows.append((k, fresh, *(self.last_measurement or (math.nan, math.nan)), *self.last_command,
                          d.get("d_hat_theta", 0.0), d.get("d_hat_phi", 0.0),
                          self.last_compute_us if len(self.compute_us) and self.state != "SAFE_STOP" else math.nan,
                          self.last_latency_us if fresh and len(self.latency_us) else math.nan,
                          self.sync_lateness_us))

    def sensor_summary(self) -> dict | None:
        """The torque sensor's feed-forward over the run (for firmware.json), or None."""
        if not self.reads_sensor:
            return None
        s = self.controller.sensor.status
        return {"state": s.state, "weight": s.weight, "losses": s.losses, "rejected_samples": s.rejected,
                "missing_samples": s.missing, "late_frames": self.sensor_late}

    def trace(self) -> dict:
        a = self.rows.array()
        return {"k": a[:, 0].astype(int), "fresh": a[:, 1].astype(bool), "measured_rad": a[:, 2:4],
                "command_nm": a[:, 4:6], "d_hat": a[:, 6:8], "compute_us": a[:, 8], "latency_us": a[:, 9],
                "sync_lateness_us": a[:, 10]}

    def summary(self, timing: dict) -> dict:
        """firmware.json. ``timing``: the loop's own timing figures (``LoopTiming.summary``, real
        time; empty in lock-step)."""
        def stats(values):
            values = np.asarray(values, dtype=float).ravel()
            v = np.sort(values[np.isfinite(values)])
            if not v.size:
                return {}
            return {"median": float(np.median(v)), "p99": float(v[min(v.size - 1, int(0.99 * v.size))]),
                    "max": float(v[-1])}
        return {"state": self.state, "ending": ENDINGS.get(self.state, "did not start"),
                "faults": describe(self.faults) if self.faults else "", "fault_list": [
                    f.name.lower() for f in Fault if f and f in self.faults],
                "entry_fault_list": [f.name.lower() for f in Fault if f and f in self.entry_faults],
                "fault_bits": int(self.faults), "safe_since_cycle": self.safe_since,
                "cycles": len(self.rows), "deadline_misses": self.deadline_misses,
                "drive_config": self.drive_config, "config_error": self.config_error, "boot_ms": self.boot_ms,
                "limits_nm": list(self.limits_nm), "consumers_disarmed": self.disarmed,
                "torque_report_lag": {j: r.lag for j, r in self.torque_reports.items()},
                "rejected_samples": self.rejected_samples, "innovation_gated_samples": self.gated_samples,
                "held_commands": self.held_commands, "surplus_feedback_frames": self.surplus_frames,
                "stale_feedback_frames": self.stale_frames,
                "fault": {"kind": self.s.fault.kind, "hits": self.frame_faults.log.hits,
                          "hit_cycles": self.frame_faults.log.cycles, "first_hit_wall_s": self.fault_wall_s},
                "late_feedback_frames": self.late_frames,
                "torque_sensor": self.sensor_summary(), "ignored_frames": dict(self.codec.ignored), "compute_us": stats(self.compute_us.array()),
                "feedback_latency_us": stats(self.latency_us.array()),
                "sync_jitter_us": timing.get("sync_lateness_us", {}), "timing": timing}


class SensorReading:
    """A TPDO1_Sensor as the firmware read it (N·m; the sensor's saturated flag)."""
    __slots__ = ("hip_nm", "knee_nm", "saturated")

    def __init__(self, hip_nm: float, knee_nm: float, saturated: bool):
        self.hip_nm, self.knee_nm, self.saturated = float(hip_nm), float(knee_nm), saturated


def arith_diagnostics(controller) -> dict:
    """DIAG_Arith's signals: the arithmetic and the sticky saturation counters (float: none)."""
    run = getattr(controller, "run", None)
    if run is None or not run.fixed:
        return {"DiagArithMode": int(ArithMode.FLOAT), "DiagArithSignals": 0,
                "DiagArithFirst": NO_SATURATED_SIGNAL, "DiagArithSaturations": 0}
    first = run.first_saturated()
    mode = ArithMode.M4 if run.target else ArithMode.C if run.native else ArithMode.FIXED
    return {"DiagArithMode": int(mode),
            "DiagArithSignals": min(len(run.saturations()), 255),
            "DiagArithFirst": NO_SATURATED_SIGNAL if first is None else min(first, NO_SATURATED_SIGNAL - 1),
            "DiagArithSaturations": min(run.total_saturations(), 2 ** 32 - 1)}


def arith_summary(controller) -> dict:
    """The arithmetic (float, fixed, c, m4) for firmware.json; in fixed point, C and on the
    Cortex-M4 the saturation counts by signal, where the C's build came from and the emulated
    instruction counts; the step's µs per call where it was timed (``step_us``)."""
    run = getattr(controller, "run", None)
    if run is None:
        return {"mode": "float"}
    out = {"mode": run.arith}
    if run.fixed:
        out.update(saturations=run.saturations(), counters=run.counter_table())
    if run.native is not None:
        out["c_build"] = run.native.summary()
    if run.target is not None:
        out["m4"] = run.target.summary()
    if isinstance(run.step, CallTimer):             # the Cortex-M4's step has a summary of its own
        out["step_us"] = run.step.summary()
    return out


def record_cycle(rec, node: FirmwareNode, k: int, reference) -> None:
    """The firmware's internals of cycle k into the recording (buffered, sent in batches).
    ``reference`` is ((hip, knee) rad, (hip, knee) rad/s) of cycle k."""
    node.budget.enter(ROWS)
    t = k * node.s.run.ts_s
    d = node.controller.diagnostics()
    (ref_h, ref_k), (rate_h, rate_k) = reference
    values = {"/timing/compute_us": node.last_compute_us,
              "/timing/deadline_misses": float(node.deadline_misses),
              "/hip/angle/reference": math.degrees(ref_h), "/knee/angle/reference": math.degrees(ref_k),
              "/hip/velocity/reference": math.degrees(rate_h), "/knee/velocity/reference": math.degrees(rate_k)}
    if len(node.latency_us):
        values["/timing/feedback_latency_us"] = node.last_latency_us
    if node.last_measurement:
        values["/hip/angle/measured"] = math.degrees(node.last_measurement[0])
        values["/knee/angle/measured"] = math.degrees(node.last_measurement[1])
    values["/hip/torque/saturated"], values["/knee/torque/saturated"] = node.last_command
    if "hip_unclamped_nm" in d:
        values["/hip/torque/commanded"], values["/knee/torque/commanded"] = d["hip_unclamped_nm"], d["knee_unclamped_nm"]
    if "theta_hat" in d:
        values["/hip/angle/estimated"] = math.degrees(d["theta_hat"])
        values["/knee/angle/estimated"] = math.degrees(d["theta_hat"] - d["phi_hat"])
        values["/hip/velocity/estimated"] = math.degrees(d["theta_rate_hat"])
        values["/knee/velocity/estimated"] = math.degrees(d["theta_rate_hat"] - d["phi_rate_hat"])
        tau = disturbance_torque(node.s.leg, d["theta_hat"], d["phi_hat"], d["d_hat_theta"], d["d_hat_phi"])
        values["/hip/disturbance/eso_estimate"], values["/knee/disturbance/eso_estimate"] = tau
    if "arith_saturations" in d:
        values["/diagnostics/arith_saturations"] = d["arith_saturations"]
        if d["arith_saturations"] > node.arith_total_seen:     # only then can a new signal have saturated
            node.arith_total_seen = d["arith_saturations"]
            saturated = node.controller.run.saturations()
            if len(saturated) > node.arith_signals_seen:      # a signal saturates for the first time
                rec.event(k, t, f"fixed point: saturation of {', '.join(saturated)} "
                                f"({int(d['arith_saturations'])} so far)", "WARN")
                node.arith_signals_seen = len(saturated)
    rec.scalars(k, t, values)
    rec.state(k, t, "/state/controller", node.state)
    if node.saturation and not node.was_saturated:
        joints = [j for i, j in enumerate(("hip", "knee")) if node.saturation & (1 << i)]
        rec.event(k, t, f"saturation: {', '.join(joints)} torque at its limit", "WARN")
    node.was_saturated = node.saturation
    last = node.rows.last()
    if last is not None and not last[1]:               # column 1: the cycle's feedback was fresh
        rec.event(k, t, f"deadline miss: feedback incomplete ({node.deadline_misses} so far)", "WARN")


def reference_for(scenario) -> list:
    """The planned joint angles (rad) of every cycle of the run."""
    reference = build_reference(scenario)
    return [reference.sample(k * scenario.run.ts_s)[:2] for k in range(scenario.run.periods(reference.duration_s))]
