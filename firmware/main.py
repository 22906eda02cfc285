"""``exohil firmware``: the controller as firmware runs it, one process on the bus.

NMT master and SYNC producer. Boot: wait for a heartbeat (boot-up or later) of both drives,
NMT start. Enable: SYNC,
read both statuswords, send each drive the next controlword of the CiA 402 sequence, until both
report Operation enabled (that SYNC is k = 0). Run: per cycle SYNC → both TPDO1 (the n-th TPDO1 of a drive answers the n-th SYNC; one
that comes after its SYNC's window is dropped as late) → ``cycle`` →
both RPDO1 and the diagnostics. Lock-step by default (the next SYNC follows the commands);
``--realtime``: SYNC every Ts by the wall clock. A cycle without feedback still steps the law,
on its own prediction (``ObserverMpc.step(k, None)``). Faults lead to the safe state (zero
torque, quick stop) and exit code 3. After the last cycle, the orderly end: zero torque while
enabled, CiA 402 Shutdown, NMT enter pre-operational to each drive, then the heartbeat stops.
Writes ``OUT/firmware_trace.npz`` and ``OUT/firmware.json``.
"""
from __future__ import annotations

import signal

EARLY_SIGNALS: list[int] = []      # SIGTERM / SIGINT that came during the imports, before main() ran
if __name__ == "__main__":         # a child of a rehearsal: armed before numpy, python-can and rerun load
    for _sig in (signal.SIGTERM, signal.SIGINT):
        signal.signal(_sig, lambda sig, _frame: EARLY_SIGNALS.append(sig))

import argparse  # noqa: E402 - after the early handler
import dataclasses
import json
import logging
import math
import sys
import threading
import time
import uuid
from pathlib import Path

import numpy as np

from exohil.bus.codec import Codec
from exohil.bus.connect import BusConfigError, add_bus_arguments, bus_errors, open_bus, resolve_args, shutdown_quietly
from exohil.bus.frame_faults import DelayedFrames, FrameFaults, frame_id_sent_by, route
from exohil.bus.node_process import (DEFAULT_RT_PRIORITY, add_verbose_option, configure_logging, IdleCollector, apply_realtime_policy, close_recording,
                                     cpu_list, make_out_dir, rt_priority, write_outputs)
from exohil.bus.sdo_master import SdoError, SdoMaster
from exohil.bus.units import counts_to_rad, torque_to_permille
from exohil.dbc.cia402 import (JOINTS, NO_SATURATED_SIGNAL, SENSOR_SATURATED, ArithMode, ControllerState, DriveState, NmtCommand, NmtState,
                       next_sync_counter, state_from_statusword)
from exohil.firmware.cia402_master import DISABLE, SAFE_STOP, SHUTDOWN, enable_words, next_controlword
from exohil.firmware.decoupling import disturbance_torque
from exohil.firmware.drive_config import Boot, ConfigError, configure, disarm, settings_for
from exohil.firmware.gains import GainsError, load_gains
from exohil.firmware.registry import CONTROLLERS, ArithError, scenario_controller
from exohil.firmware.observer_mpc import ARITH_MODES
from exohil.firmware.qformats import FormatError
from exohil.firmware.supervisor import (Fault, angle_faults, command_fault, describe, innovation_bound_rad,
                                        joint_acceleration_bounds, plausible_step)
from exohil.firmware.torque_report import TorqueReport
from exohil.model import strict_json
from exohil.model.reference import build_reference
from exohil.model.timing_stats import LoopTiming, bin_edges_us
from exohil.record.recorder import NullRecorder
from exohil.record.reserved_file import write_reserved
from exohil.record.row_store import RowStore

ROW_WIDTH = 11      # k, fresh, measured hip/knee (rad), command hip/knee (N·m), d̂ θ/φ, compute µs, latency µs,
                    # SYNC lateness µs (real time)
log = logging.getLogger("exohil.firmware")
EXIT_SAFE_STOP = 3
EXIT_BUS_LOST = 4
EXIT_CONFIG = 5
SENSOR_GRACE_S = 0.05       # lock-step: after both TPDO1, wait at most this much longer (wall clock, s) for
                            # the torque sensor's TPDO1; real time: until the feedback window's end
RESET_REPEAT_S = 1.0        # boot: NMT reset communication again after this long without both boot-ups
SPIN_S = 0.0003             # real time: the last 0.3 ms before a SYNC instant spin on the clock instead of
                            # sleeping in select (its wake-up comes 50-100 µs late, more under load)
IDLE_GC_MARGIN_S = 0.002    # real time: collect garbage only when this much of the period is left
EXIT_STOPPED = 130
#: python-can interfaces that loop a node's own frames back in wire order with receive_own_messages
#: (our hub: in its forwarding order; SocketCAN: the kernel's loop-back of a sent frame)
WIRE_ORDER_ECHO = ("exohil", "socketcan")
WALL_CLOCK_STAMPS = ("remote",)     # python-can-remote: its relay stamps with time.time() as it forwards
STAMP_TRUST_S = 5.0         # a frame stamp this close to time.time() is on this machine's wall clock
DRAIN_MAX = 1000            # frames read before a SYNC at most (a babbling node must not hold the SYNC)
ENDINGS = {"DONE": "completed", "SAFE_STOP": "safe state after a fault", "STOPPED": "stopped by a signal",
           "BUS_LOST": "bus lost", "RUNNING": "ended while running", "ENABLING": "ended while enabling",
           "BOOT": "ended before the drives booted", "CONFIG_FAILED": "a drive's configuration failed"}


class FirmwareNode:
    """Frame handling and the control cycle; ``send`` is injected, the loop lives in ``run``."""

    def __init__(self, scenario, controller, codec: Codec, send):
        self.s, self.controller, self.codec, self.bus_send = scenario, controller, codec, send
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

    def send_commands(self, words: dict, torques_nm: tuple[float, float]) -> None:
        for (j, cw), torque in zip(words.items(), torques_nm):
            self.last_cw[j] = int(cw)
            self.sent_permille[j] = torque_to_permille(torque, self.rated[j])
            self.torque_reports[j].sent(self.sent_permille[j])
            self.send(self.codec.encode(f"RPDO1_{j}", {f"Controlword_{j}": int(cw),
                                                        f"TargetTorque_{j}": self.sent_permille[j]}))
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
            try:
                if self.reads_sensor:
                    command = self.controller.step(k, measured, self.sensor_reading(now))
                else:
                    command = self.controller.step(k, measured)
            except (ArithmeticError, ValueError) as err:      # float overflow, a domain error
                log.error("cycle %d: the control law failed: %s", k, err)
                command = (math.nan, math.nan)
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

    def check_feedback(self, k: int, now: float) -> Fault:
        """The supervisor's rules on this period's frames (``docs/bus.md``, "Supervision"). Sets
        ``last_sample_fresh`` and, for an accepted sample, ``last_measurement``."""
        sup, ts = self.s.supervisor, self.s.run.ts_s
        faults = self.alarms
        fresh = self.have_feedback() and not self.window_surplus
        # a window whose answers are not in step with it: a surplus one, one stamped before its SYNC,
        # or (known once the next SYNC is out: the drain reads them) one after its cycle ran
        n = sup.pdo_errors_to_safe
        done, now_too = self.out_of_step, self.out_of_step + [self.window_surplus or self.window_stale]
        self.out_of_step = now_too[-n:]
        if (len(done) >= n and all(done[-n:])) or (len(now_too) >= n and all(now_too[-n:])):
            faults |= Fault.PDO_SEQUENCE
        if fresh:
            sample = self.feedback_rad()
            if self.last_measurement is not None and self.accepted_at >= 0 and not (all(
                    plausible_step(a, v, b, k - self.accepted_at, ts, acc, sup)
                    for a, v, b, acc in zip(self.last_measurement, self.accepted_rate, sample, self.accel_bounds))
                    and self.innovation_ok(sample, k - self.accepted_at)):
                fresh = False                              # rejected: stepped on the law's own prediction
                self.rejected_samples += 1
                self.implausible_run += 1
                if self.implausible_run >= sup.implausible_to_safe:
                    faults |= Fault.IMPLAUSIBLE_FEEDBACK
            else:
                self.implausible_run = 0
                if self.last_measurement is not None and self.accepted_at >= 0:
                    dt = (k - self.accepted_at) * ts
                    self.accepted_rate = tuple((b - a) / dt for a, b in zip(self.last_measurement, sample))
                self.last_measurement, self.accepted_at = sample, k
        if fresh:
            self.consecutive_misses = 0
            self.last_latency_us = 1e6 * (max(f["t"] for f in self.feedback.values()) - now)
            self.latency_us.append((self.last_latency_us,))
        else:
            self.deadline_misses += 1
            self.consecutive_misses += 1
        if self.consecutive_misses >= sup.missed_cycles_to_safe:
            faults |= Fault.FEEDBACK_TIMEOUT
        for j, seen in self.drive_hb.items():
            if seen is not None and self.heartbeat_age_s(j, now) > sup.drive_heartbeat_timeout_s:
                faults |= Fault.DRIVE_HEARTBEAT_LOST
        if self.have_feedback():
            for state in self.drive_states().values():
                if state in (DriveState.FAULT, DriveState.FAULT_REACTION_ACTIVE):
                    faults |= Fault.DRIVE_FAULT
                elif state != DriveState.OPERATION_ENABLED:
                    faults |= Fault.DRIVE_NOT_ENABLED
            mismatch = not all([self.torque_reports[j].matches(self.feedback[j]["torque_permille"]) for j in JOINTS])
            self.mismatch_run = self.mismatch_run + 1 if mismatch else 0
            if self.mismatch_run >= sup.torque_mismatch_cycles:
                faults |= Fault.TORQUE_MISMATCH
        if fresh:
            faults |= angle_faults(sup, *self.last_measurement)
            faults |= self.check_frozen(k)
        self.last_sample_fresh = fresh
        return faults

    def innovation_ok(self, sample: tuple[float, float], periods: int) -> bool:
        """The innovation gate: the sample within :func:`innovation_bound_rad` of the position the
        law predicted for it, on both joints (a law without a prediction passes; counted in
        ``gated_samples`` when it fails)."""
        predict = getattr(self.controller, "predicted_rad", None)
        predicted = predict() if predict is not None and self.started else None
        if predicted is None:
            return True
        ok = all(abs(b - p) <= innovation_bound_rad(acc, periods, self.s.run.ts_s, self.s.supervisor)
                 for b, p, acc in zip(sample, predicted, self.accel_bounds))
        self.gated_samples += not ok
        return ok

    def checked_command(self, command: tuple[float, float]) -> tuple[tuple[float, float], Fault]:
        """The law's command as it may leave: one that is not finite or beyond the limits is a
        fault. A step of the law's output beyond ``command_step_ratio`` (from its output of the
        period before) holds the command in force for this period (counted): a one-period spike
        never reaches the drives, a step the law keeps goes out one period later (the start-up
        catching a falling leg steps so: 25 → 50 N·m at 10 ms). ``command_steps_to_safe`` such
        steps in a row (a law swinging between its limits) are a fault. The first command is not
        compared (the drives held no torque before it)."""
        sup = self.s.supervisor
        fault = command_fault(command, self.law_command, self.limits_nm, sup)
        if fault == Fault.COMMAND_INVALID:
            return (0.0, 0.0), fault
        self.law_command = command
        if fault != Fault.COMMAND_STEP:
            self.command_step_run = 0
            return command, Fault.NONE
        self.held_commands += 1
        self.command_step_run += 1
        if self.command_step_run == 1 or self.command_step_run >= sup.command_steps_to_safe:
            log.warning("cycle %d: command step %s N·m from %s N·m beyond %.0f %% of the limits: held (%d in a row)",
                        self.k_now, tuple(round(c, 2) for c in command), tuple(round(c, 2) for c in self.last_command),
                        100 * sup.command_step_ratio, self.command_step_run)
        return self.last_command, Fault.COMMAND_STEP if self.command_step_run >= sup.command_steps_to_safe else Fault.NONE

    def heartbeat_age_s(self, j: str, now: float) -> float:
        """How old drive ``j``'s last heartbeat is (s). Real time: on the wall clock. Lock-step:
        the younger of the wall clock's age and the simulated one (SYNC periods since, × Ts), so
        neither a drive that beats on simulated time while the rig runs slower than real time
        (or waits in a boot) nor a drive that beats on the wall clock while it runs faster is
        declared lost; a silent drive grows old on both clocks."""
        wall = now - self.drive_hb[j]
        if self.realtime:
            return wall
        return min(wall, (self.sync_count - self.drive_hb_sync[j]) * self.s.run.ts_s)

    def check_frozen(self, k: int) -> Fault:
        """A joint on the same count for ``frozen_window_s`` (``frozen_samples`` at this period)
        while its planned reference moved more than ``frozen_reference_deg``: the encoder is frozen."""
        sup = self.s.supervisor
        counts = tuple(self.feedback[j]["counts"] for j in JOINTS)
        same = [c == p for c, p in zip(counts, self.last_counts)] if self.last_counts else [False, False]
        self.frozen_run = [r + 1 if s else 0 for r, s in zip(self.frozen_run, same)]
        self.last_counts = counts
        n = sup.frozen_samples(self.s.run.ts_s) - 1
        if not self.reference_rad or k - n < 0 or k >= len(self.reference_rad):
            return Fault.NONE
        for i, run in enumerate(self.frozen_run):
            moved = abs(self.reference_rad[k][0][i] - self.reference_rad[k - n][0][i])
            if run >= n and math.degrees(moved) > sup.frozen_reference_deg:
                return Fault.ENCODER_FROZEN
        return Fault.NONE

    def lower_limits(self, limits_nm: tuple[float, float]) -> None:
        """A drive's 6072h cannot hold the firmware's torque limits: run the law at the drive's
        clamp, so that its saturation, anti-windup and the plausibility bounds act at what the
        drive delivers (``firmware/drive_config.py``, ``Boot.torque_clamp``)."""
        actuators = dataclasses.replace(self.s.actuators, hip_torque_limit_nm=limits_nm[0],
                                        knee_torque_limit_nm=limits_nm[1])
        self.s = self.s.with_section(actuators=actuators)
        self.limits_nm = tuple(limits_nm)
        if self.controller_for is not None:
            self.controller = self.controller_for(self.s)
        self.accel_bounds = joint_acceleration_bounds(self.s.leg, self.limits_nm, self.s.supervisor)

    def enter_safe_state(self, k: int) -> None:
        """Quick stop with zero torque to both drives, in the cycle the fault is seen."""
        if self.state != "SAFE_STOP":
            self.state = "SAFE_STOP"
            self.safe_since = k
            self.entry_faults = self.faults        # what caused it (later ones are its aftermath)
        self.last_command = (0.0, 0.0)
        self.send_commands({j: SAFE_STOP for j in JOINTS}, (0.0, 0.0))
        self.send_diagnostics(k, final=True)

    def hold_cycle(self, k: int) -> None:
        """A period of the safe state: quick stop held, the aftermath recorded."""
        self.k_now = k
        self.window_open = False
        fresh = self.have_feedback() and not self.window_surplus
        if fresh:
            self.last_measurement = self.feedback_rad()
        self.faults |= self.alarms
        self.send_commands({j: SAFE_STOP for j in JOINTS}, (0.0, 0.0))
        self.escalate(k)
        self.append_row(k, fresh)
        self.send_diagnostics(k)

    def escalate(self, k: int) -> None:
        """The second channel of the safe state: a drive still in Operation enabled one SYNC
        after its quick stop (the RPDO lost), or not heard from two SYNCs after it, is sent NMT
        enter pre-operational; a drive whose power stage is on then faults (torque off)."""
        for j, node_id in JOINTS.items():
            if j in self.escalated:
                continue
            seen = self.feedback.get(j)
            state = state_from_statusword(seen["statusword"]) if seen else None
            if state == DriveState.OPERATION_ENABLED or (state is None and k - self.safe_since >= 2):
                self.escalated.add(j)
                self.send(self.codec.encode("NMT", {"NmtCommand": int(NmtCommand.ENTER_PRE_OPERATIONAL),
                                                    "NmtNodeId": node_id}))
                log.warning("%s drive %s after its quick stop: NMT enter pre-operational",
                            j, "still enabled" if state else "silent")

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
    return {"DiagArithMode": int(ArithMode.FIXED), "DiagArithSignals": min(len(run.saturations()), 255),
            "DiagArithFirst": NO_SATURATED_SIGNAL if first is None else min(first, NO_SATURATED_SIGNAL - 1),
            "DiagArithSaturations": min(run.total_saturations(), 2 ** 32 - 1)}


def arith_summary(controller) -> dict:
    """The arithmetic and, in fixed point, the saturation counts by signal (for firmware.json)."""
    run = getattr(controller, "run", None)
    if run is None or not run.fixed:
        return {"mode": "float"}
    return {"mode": "fixed", "saturations": run.saturations(), "counters": run.counter_table()}


def record_cycle(rec, node: FirmwareNode, k: int, reference) -> None:
    """The firmware's internals of cycle k into the recording (buffered, sent in batches).
    ``reference`` is ((hip, knee) rad, (hip, knee) rad/s) of cycle k."""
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


class Loop:
    """The firmware's timing: receive with timeouts, produce SYNC and heartbeats."""

    def __init__(self, node: FirmwareNode, bus, scenario, realtime: bool, recorder=None, reference_rad=()):
        self.node, self.bus, self.s, self.realtime = node, bus, scenario, realtime
        self.rec = recorder or NullRecorder()
        self.reference_rad = reference_rad
        self.next_hb = 0.0
        self.last_sync = time.monotonic()
        self.timing = LoopTiming(scenario.run.ts_s) if realtime else None
        node.realtime = realtime
        # both clocks: the start-up's heap frozen (a gen-2 pass over it paused lock-step for 329-614 ms)
        self.gc = IdleCollector(automatic=not realtime)
        self.gc_skipped = 0            # periods without the time left to collect garbage
        self.stop = False

    def pump(self, until: float, done=lambda: False) -> None:
        """Receive frames until ``until`` (monotonic s) or ``done()``; keep the heartbeat going."""
        while not self.stop:
            now = time.monotonic()
            for frame in self.node.delayed.due(now):       # the delay fault's frames
                self.node.bus_send(frame)
            if now >= self.next_hb:
                self.node.send_heartbeat()
                self.next_hb = now + self.s.supervisor.heartbeat_period_s
            if done() or now >= until:
                return
            frame = self.bus.recv(timeout=max(0.0, min(until - now, 0.005)))
            if frame is not None:
                self.node.on_frame(frame, time.monotonic())

    def drain(self) -> None:
        """Read every frame already queued, with the SYNC window closed: a TPDO1 among them came
        before the SYNC about to go out, so it is counted late (``late_feedback_frames``) and can
        never be taken for that SYNC's answer (a stalled drive's answer to the last SYNC would
        otherwise shift every later sample by one period). Bounded by ``DRAIN_MAX`` frames."""
        self.node.window_open = False
        for _ in range(DRAIN_MAX):
            frame = self.bus.recv(timeout=0.0)
            if frame is None:
                return
            self.node.on_frame(frame, time.monotonic())

    def heartbeat_now(self) -> None:
        """Send the heartbeat at once (our NMT state changed) and restart its period. The drives'
        heartbeat consumers start monitoring at the first heartbeat they receive (CiA 301), so
        one must reach them before they are operational."""
        self.node.send_heartbeat()
        self.next_hb = time.monotonic() + self.s.supervisor.heartbeat_period_s

    def wait_until(self, instant: float) -> None:
        """Receive until ``SPIN_S`` before ``instant``, then spin on the clock to it."""
        while time.monotonic() < instant - SPIN_S and not self.stop:
            self.pump(instant - SPIN_S)
        while time.monotonic() < instant:
            pass

    def sync_and_wait(self, scheduled: float | None, wait_s: float | None = None, slot: float | None = None,
                      owed=None) -> float:
        """SYNC (at ``scheduled`` in real time), then receive until both TPDO1 are in, an alarm
        (EMCY, a foreign frame) ends the wait, or ``wait_s`` (default: the feedback window).
        ``slot``: the instant this SYNC was due (its lateness is measured against it).
        ``owed``: the joints whose answer is owed (the safe state's hold: the drives still
        NMT-operational); the wait then ends when those are in, whatever the alarms."""
        if scheduled is not None:
            self.wait_until(scheduled)
        now = time.monotonic()
        if slot is not None:
            self.node.sync_lateness_us = self.timing.sync_sent(now, slot)
        self.drain()                 # what is queued now came before this SYNC: never its answer
        self.node.send_sync()
        wait = self.s.supervisor.feedback_timeout_s if wait_s is None else wait_s
        if self.realtime:
            wait = min(wait, 0.8 * self.s.run.ts_s)
        if owed is None:
            self.pump(now + wait, lambda: self.node.have_feedback() or bool(self.node.alarms))
        else:
            self.pump(now + wait, lambda: all(j in self.node.feedback for j in owed))
        if self.node.expects_sensor_sample():      # it may queue behind the drives' frames
            until = now + wait if self.realtime else min(now + wait, time.monotonic() + SENSOR_GRACE_S)
            self.pump(until, lambda: self.node.sensor_sample is not None)
        return now

    def run(self, cycles: int) -> int:
        node, sup = self.node, self.s.supervisor
        boot_started = time.monotonic()
        deadline = boot_started + sup.startup_s(self.realtime)
        while not self.stop and len(node.booted) < len(JOINTS) and time.monotonic() < deadline:
            # NMT reset communication: every node answers with its boot-up (a drive that joins
            # the bus later gets the next one, every RESET_REPEAT_S)
            node.send(node.codec.encode("NMT", {"NmtCommand": int(NmtCommand.RESET_COMMUNICATION), "NmtNodeId": 0}))
            self.pump(min(deadline, time.monotonic() + RESET_REPEAT_S), lambda: len(node.booted) == len(JOINTS))
        booted = time.monotonic()
        if self.stop:
            return self.stopped_by_signal(-1)
        if len(node.booted) < len(JOINTS):
            log.error("drives %s did not boot within %g s", sorted(set(JOINTS) - node.booted),
                      sup.startup_s(self.realtime))
            return 1
        if not self.configure_drives(deadline):
            return EXIT_CONFIG
        node.send(node.codec.encode("NMT", {"NmtCommand": int(NmtCommand.START), "NmtNodeId": 0}))
        node.state = "ENABLING"
        node.nmt_state = NmtState.OPERATIONAL
        self.heartbeat_now()     # a drive that came up after our last heartbeat arms its consumer now
        self.gc.start()          # start-up is over: what exists now is never scanned again (before the
                                 # enable sequence: that first full collection takes tens of ms); real
                                 # time: collected only in the idle part of a period
        if not self.enable(time.monotonic() + sup.enable_timeout_s):
            return self.safe_stop(0) if node.faults else self.stopped_by_signal(-1)
        node.state = "RUNNING"
        node.boot_ms = {"wait_for_boot_up": round(1000 * (booted - boot_started), 1),
                        "configure_and_enable": round(1000 * (time.monotonic() - booted), 1)}
        self.rec.event(0, 0.0, "both drives in Operation enabled: control starts")
        log.info("both drives in Operation enabled; running %d cycles", cycles)
        ts = self.s.run.ts_s
        start = self.last_sync        # real time: SYNC k is due at start + k·Ts (k = 0 opened the run)
        t_sync = self.last_sync
        for k in range(cycles):
            misses_before = node.deadline_misses
            if k > 0:
                if self.realtime:
                    slot = start + k * ts
                    if time.monotonic() > slot + ts:     # overrun: the slot is gone. Re-anchor (no burst
                        start = time.monotonic() - k * ts     # of SYNCs); the lateness counts from the slot
                    t_sync = self.sync_and_wait(start + k * ts, slot=slot)
                else:
                    t_sync = self.sync_and_wait(None)
            if self.stop:
                return self.stopped_by_signal(k)
            running = node.cycle(k, t_sync)
            if self.realtime:
                if node.commands_sent_at > start + (k + 1) * ts:
                    node.deadline_misses += 1                  # the command left after the next slot
            record_cycle(self.rec, node, k, self.reference_rad[k])
            if self.realtime and k > 0:
                self.rec.scalars(k, k * ts, {"/timing/sync_jitter_us": node.sync_lateness_us})
            if not running:
                return self.safe_stop(k)
            if self.realtime:
                self.timing.misses.add(node.deadline_misses > misses_before)
                if time.monotonic() < start + (k + 1) * ts - IDLE_GC_MARGIN_S:
                    self.gc.collect(k)
                else:
                    self.gc_skipped += 1
        self.gc.stop()
        self.sync_and_wait(None)      # closing SYNC: the plant integrates the last period
        node.state = "DONE"
        node.send_status()            # at once: the windows of the orderly end are not the run's
        self.rec.state(cycles - 1, (cycles - 1) * ts, "/state/controller", "DONE")
        self.orderly_end()
        node.send_diagnostics(cycles, final=True)
        return 0

    def timing_summary(self, os_policy: list[str]) -> dict:
        """The real-time loop's own figures for firmware.json (empty in lock-step)."""
        if not self.realtime:
            return {}
        return {**self.timing.summary(), "os_policy": os_policy, "spin_s": SPIN_S,
                "gc": {"collections_by_generation": self.gc.runs, "periods_without_time_to_collect": self.gc_skipped},
                "recording_dropped": getattr(self.rec, "dropped", 0)}

    def configure_drives(self, deadline: float) -> bool:
        """SDO configuration of both drives in pre-operational (``firmware/drive_config.py``),
        in the SDO worker while this loop keeps reading the bus and sending the heartbeat; then
        torques and positions are scaled by what the drives reported. False: one line logged,
        no enable."""
        node = self.node
        node.sdo = SdoMaster(node.send, list(JOINTS.values()), self.s.supervisor.sdo_answer_s(self.realtime))
        settings = settings_for(self.s, node.codec.db)

        def job(sdo):
            boot = Boot(sdo, settings)
            try:
                return configure(sdo, settings, boot)
            except (ConfigError, SdoError):
                for problem in disarm(sdo, boot.armed):      # a failed boot disarms what it armed
                    log.warning("heartbeat consumer left armed: %s", problem)
                raise
        node.sdo.start(job, errors=(ConfigError,))
        started = time.monotonic()
        self.pump(deadline, lambda: not node.sdo.busy)
        sdo, node.sdo = node.sdo, None
        if sdo.busy:
            node.config_error = (f"drive configuration did not finish within "
                                 f"{self.s.supervisor.startup_s(self.realtime):g} s")
        elif sdo.error:
            node.config_error = sdo.error
        if node.config_error:
            log.error("drive configuration: %s", node.config_error)
            node.state = "CONFIG_FAILED"
            return False
        results = sdo.results
        node.drive_config = {**results, "sdo_transfers": sdo.transfers,
                             "wall_ms": round(1000 * (time.monotonic() - started), 1)}
        node.armed_consumers = list(JOINTS.values())
        for j in JOINTS:
            node.rated[j] = results[j]["rated_nm"]
            node.cpr[j] = results[j]["counts_per_rev"]
        node.sync_with_counter = results["sync_counter"]
        for fallback in results["fallbacks"]:
            log.warning("node %d: %s %s: %s", fallback["node"], fallback["object"],
                        f"abort {fallback['abort']}" if fallback["abort"] else "", fallback["fallback"])
        limits = tuple(results[j]["limit_nm"] for j in JOINTS)
        if limits != tuple(node.limits_nm):
            try:
                node.lower_limits(limits)
            except (FormatError, ValueError) as err:
                node.config_error = f"the law at the drives' torque clamp {limits} N·m: {err}"
                log.error("drive configuration: %s", node.config_error)
                node.state = "CONFIG_FAILED"
                return False
        log.info("drives configured by %d SDO transfers: %s", sdo.transfers,
                 ", ".join(f"{j} rated {results[j]['rated_nm']:g} N·m, 6072h "
                           f"{'absent' if results[j]['max_torque_permille'] is None else results[j]['max_torque_permille']}"
                           f"{'' if results[j]['max_torque_permille'] is None else ' ‰'}" for j in JOINTS))
        return True

    def disarm_consumers(self) -> None:
        """Write 1016h:1 = 0 to every drive whose heartbeat consumer the boot armed, before the
        last heartbeat: CiA 301 keeps a consumer running in pre-operational, so a strict drive
        faults (EMCY 0x8130) when the master's heartbeat stops. Runs whatever ended the run
        (a signal included), bounded by the SDO timeout."""
        node = self.node
        armed, node.armed_consumers = node.armed_consumers, []
        if not armed:
            return
        node.sdo = SdoMaster(node.send, armed, self.s.supervisor.sdo_timeout_s)
        node.sdo.start(lambda sdo: {"problems": disarm(sdo, armed)})
        until = time.monotonic() + 2 * len(armed) * self.s.supervisor.sdo_timeout_s + 0.1
        while node.sdo.busy and time.monotonic() < until:            # a stop signal does not cut it short
            frame = self.bus.recv(timeout=0.005)
            if frame is not None:
                node.on_frame(frame, time.monotonic())
        sdo, node.sdo = node.sdo, None
        problems = list(sdo.results.get("problems", [])) + ([sdo.error] if sdo.error else [])
        if sdo.busy:
            problems.append("no answer within the SDO timeout")
        for problem in problems:
            log.warning("heartbeat consumer left armed: %s", problem)
        node.disarmed = {"nodes": armed, "problems": problems}

    def enable(self, deadline: float) -> bool:
        """The CiA 402 enable sequence, one controlword per SYNC, supervised: angle limits, drive
        faults, EMCY and foreign frames, and ``enable_timeout_s``. True when both are enabled."""
        node, sup = self.node, self.s.supervisor
        syncs = 0                  # lock-step: the timeout in simulated time, SYNC periods since NMT start
        while not self.stop:
            self.last_sync = self.sync_and_wait(None, min(sup.feedback_timeout_s, sup.enable_timeout_s))
            syncs += 1
            states = node.drive_states()
            faults = node.alarms
            if node.have_feedback():
                faults |= angle_faults(sup, *node.feedback_rad())
            if (time.monotonic() > deadline if self.realtime else syncs * self.s.run.ts_s > sup.enable_timeout_s):
                faults |= Fault.ENABLE_TIMEOUT
                log.error("drives not in Operation enabled within %g s: %s", sup.enable_timeout_s, states)
            if faults:
                node.faults |= faults
                node.enter_safe_state(0)
                return False
            if len(states) == len(JOINTS) and all(s == DriveState.OPERATION_ENABLED for s in states.values()):
                return True
            node.send_commands(enable_words(states, node.last_cw), (0.0, 0.0))
        return False

    def safe_stop(self, k: int) -> int:
        """The safe state is a state: quick stop (zero torque) held for ``safe_hold_s`` with SYNC
        and the heartbeat going and the aftermath recorded, then the drives released in order."""
        node, ts = self.node, self.s.run.ts_s
        log.error("safe state: %s", describe(node.faults))
        self.rec.event(max(k, 0), max(k, 0) * ts, f"safe state: {describe(node.faults)}", "ERROR")
        hold = int(round(self.s.supervisor.safe_hold_s / ts))
        for i in range(1, hold + 1):
            if self.stop:
                break
            owed = [j for j in JOINTS if j not in node.escalated]     # the others are pre-operational
            self.sync_and_wait(None, None, owed=owed)
            node.hold_cycle(k + i)
            record_cycle(self.rec, node, k + i, self.reference_rad[min(k + i, len(self.reference_rad) - 1)])
        self.release(DISABLE)         # out of quick stop active / fault: Disable voltage, then pre-op
        node.send_diagnostics(k + hold, final=True)
        return EXIT_SAFE_STOP

    def stopped_by_signal(self, k: int) -> int:
        """SIGINT / SIGTERM: zero torque, the drives released in order, state STOPPED."""
        node = self.node
        log.warning("stopped by a signal at cycle %d: releasing the drives", k)
        was_enabled = node.state in ("RUNNING", "ENABLING")
        node.state = "STOPPED"
        node.send_status()
        self.rec.event(max(k, 0), max(k, 0) * self.s.run.ts_s, "stopped by a signal", "WARN")
        if was_enabled:
            self.orderly_end()
        node.send_diagnostics(max(k, 0), final=True)
        return EXIT_STOPPED

    def orderly_end(self) -> None:
        """Release the drives in order, each step taking effect at a SYNC (synchronous RPDOs):
        zero torque while still enabled, then CiA 402 Shutdown (to Ready to switch on), then
        NMT enter pre-operational to each drive; the heartbeat stops when the process ends."""
        node = self.node
        enable = next_controlword(DriveState.OPERATION_ENABLED, 0)
        for words in ({j: enable for j in JOINTS}, {j: SHUTDOWN for j in JOINTS}):
            node.send_commands(words, (0.0, 0.0))
            self.sync_and_wait(None, self.s.run.ts_s if node.state == "STOPPED" else None)
        states = node.drive_states()
        if any(s == DriveState.OPERATION_ENABLED for s in states.values()):
            log.warning("a drive is still enabled after Shutdown: %s", states)
        self.release(None)

    def release(self, word: int | None) -> None:
        """``word`` (if any) to both drives at one more SYNC, then NMT enter pre-operational to
        each, and a last heartbeat."""
        node = self.node
        if word is not None:
            node.send_commands({j: word for j in JOINTS}, (0.0, 0.0))
            self.sync_and_wait(None, self.s.run.ts_s)
        for j, node_id in JOINTS.items():
            node.send(node.codec.encode("NMT", {"NmtCommand": int(NmtCommand.ENTER_PRE_OPERATIONAL),
                                                "NmtNodeId": node_id}))
        self.disarm_consumers()
        node.nmt_state = NmtState.PRE_OPERATIONAL
        node.send_heartbeat()


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="exohil firmware", description="the controller firmware on a CAN bus")
    p.add_argument("--scenario", metavar="FILE", help="scenario TOML (default: the packaged default.toml)")
    p.add_argument("--gains", metavar="FILE", help="gains file (exohil gains); needed by the MPC controllers")
    p.add_argument("--out", metavar="DIR", help="write firmware_trace.npz and firmware.json here")
    p.add_argument("--realtime", action="store_true", help="SYNC every Ts by the wall clock (default: lock-step)")
    p.add_argument("--rt-priority", type=rt_priority, default=DEFAULT_RT_PRIORITY, metavar="N",
                   help=f"with --realtime: SCHED_FIFO priority 1-99 of the loop, 0 for the normal scheduler "
                        f"(default {DEFAULT_RT_PRIORITY}; not permitted: one line, normal scheduler)")
    p.add_argument("--cpus", type=cpu_list, metavar="LIST", help="with --realtime: run on these CPUs (e.g. 1 or 0,1; default any)")
    p.add_argument("--cycles", type=int, metavar="N", help="control periods to run (default: [run] cycles)")
    p.add_argument("--rrd", metavar="FILE", help="record the firmware's internals to this Rerun file")
    p.add_argument("--arith", choices=ARITH_MODES, default="float",
                   help="arithmetic of the observer + MPC law: float64 or the bit-accurate fixed-point "
                        "integer model (default float)")
    p.add_argument("--recording-id", help="Rerun recording id shared with the plant's file (default: new)")
    p.add_argument("--rerun-url", metavar="URL", help="with --rrd: also stream to the Rerun viewer at this URL, "
                                                      "with the run's blueprint")
    add_verbose_option(p)
    add_bus_arguments(p)
    return p


def reference_for(scenario) -> list:
    """The planned joint angles (rad) of every cycle of the run."""
    reference = build_reference(scenario)
    return [reference.sample(k * scenario.run.ts_s)[:2] for k in range(scenario.run.periods(reference.duration_s))]


class StopRequest:
    """SIGTERM / SIGINT from the first line of ``main``: noted until the loop exists, then the
    loop's ``stop`` (it ends in order: zero torque, drives released), so a signal during the
    imports, the gains or the boot still ends with firmware.json."""

    def __init__(self):
        self.requested, self.loop = bool(EARLY_SIGNALS), None
        for sig in (signal.SIGTERM, signal.SIGINT):
            signal.signal(sig, self)

    def __call__(self, *_):
        self.requested = True
        if self.loop is not None:
            self.loop.stop = True

    def attach(self, loop) -> None:
        self.loop = loop
        loop.stop = loop.stop or self.requested


def main(argv=None) -> int:
    stop = StopRequest()
    from exohil.scenario.loader import ScenarioError, load_scenario
    args = build_parser().parse_args(argv)
    configure_logging("firmware", args.verbose)
    out_error = make_out_dir(args.out, reserved=("firmware.json",))
    if out_error:
        print(f"error: {out_error}", file=sys.stderr)
        return 2
    try:
        scenario = load_scenario(args.scenario)
        if args.cycles is not None:
            scenario = scenario.with_cycles(args.cycles)
        name = scenario.controller.name
        gains = load_gains(args.gains) if args.gains else None
        if gains is None and CONTROLLERS[name].needs_gains:
            raise GainsError(f"controller {name!r} runs on a gains file: pass --gains FILE (exohil gains)")
        controller = scenario_controller(scenario, gains, args.arith)
        config = resolve_args(args)
        echo = config.interface in WIRE_ORDER_ECHO         # our frames back in wire order
        bus = open_bus(config, **({"receive_own_messages": True} if echo else {}))
    except (ScenarioError, GainsError, BusConfigError, FormatError, ArithError) as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    log.info("bus %s, scenario %s, controller %s (%s), %s", config.describe(), scenario.source, name, args.arith,
             "real time" if args.realtime else "lock-step")
    node = FirmwareNode(scenario, controller, Codec(), bus.send)
    node.wire_echo = echo
    node.wall_stamps = not echo and config.interface in WALL_CLOCK_STAMPS
    node.controller_for = lambda lowered: scenario_controller(lowered, gains, args.arith)
    reference_rad = reference_for(scenario)
    cycles = len(reference_rad)
    node.reference_rad = reference_rad
    recorder, recording_error = NullRecorder(), None
    if args.rrd:
        try:
            from exohil.record.blueprint import apply_styles
            from exohil.record.recorder import RunRecorder, lockstep_flush_every
            from exohil.record.blueprint import run_blueprint
            if args.realtime:        # rerun-sdk in a process of its own: none of its work in the loop's
                from exohil.record.writer_process import RecordingClient
                recorder = RecordingClient(args.rrd, args.recording_id or uuid.uuid4().hex, wall_time=True,
                                           live_url=args.rerun_url, run_blueprint=bool(args.rerun_url))
            else:
                recorder = RunRecorder(args.rrd, args.recording_id or uuid.uuid4().hex, live_url=args.rerun_url,
                                       blueprint=run_blueprint() if args.rerun_url else None,
                                       flush_every=lockstep_flush_every(args.rerun_url))
            recorder.states("/state/controller", [s.name for s in ControllerState])
            apply_styles(recorder, [f"/{j}/{kind}/{part}" for j in ("hip", "knee") for kind, part in (
                ("angle", "reference"), ("velocity", "reference"), ("angle", "measured"), ("angle", "estimated"),
                ("velocity", "estimated"), ("torque", "commanded"),
                ("torque", "saturated"), ("disturbance", "eso_estimate"))])
            recorder.state(0, 0.0, "/state/controller", "BOOT")
        except (OSError, RuntimeError) as err:      # a full disk: the run goes on without its recording
            log.error("error: recording off: %s", err)
            recorder, recording_error = NullRecorder(), str(err)
    loop = Loop(node, bus, scenario, args.realtime, recorder, reference_rad)
    os_policy = []
    if args.realtime:       # after the recorder's writer thread started: it stays on the normal scheduler
        os_policy = apply_realtime_policy(args.rt_priority, args.cpus)
        log.info("real time: %s", "; ".join(os_policy) or "normal scheduler (--rt-priority 0)")
    stop.attach(loop)                                 # SIGTERM / SIGINT end in order: zero torque, drives released
    code = 1
    try:
        code = loop.run(cycles)
        if loop.timing is not None and loop.timing.lateness.n:
            h = loop.timing.lateness
            recorder.histogram(max(0, len(node.rows) - 1), (len(node.rows) - 1) * scenario.run.ts_s,
                               "/timing/sync_lateness_histogram", bin_edges_us(), h.counts)
    except bus_errors() as err:
        code = bus_lost(node, err)
    finally:
        code = code or (1 if recording_error else 0)
        if args.out:
            summary = {"exit_code": code, "controller": name, "realtime": args.realtime,
                       "arith": arith_summary(controller), **node.summary(loop.timing_summary(os_policy))}
            code = write_outputs(Path(args.out), (
                ("firmware.json", lambda p: write_reserved(p, strict_json.dumps(summary, indent=2))),
                ("firmware_trace.npz", lambda p: np.savez(p, **node.trace()))), code, log)
        code = close_recording(recorder, code, log)
        shutdown_quietly(bus)
    return code


def bus_lost(node: FirmwareNode, err: BaseException) -> int:
    """The bus went away: try the safe state's quick stop once (it may not get out), report."""
    log.error("bus lost: %s: %s", type(err).__name__, err)
    node.faults |= Fault.BUS_LOST
    node.state = "BUS_LOST"
    try:
        node.send_commands({j: SAFE_STOP for j in JOINTS}, (0.0, 0.0))
    except Exception as again:           # noqa: BLE001 - the bus is gone; nothing more to do on it
        log.error("quick stop not sent: %s", type(again).__name__)
    return EXIT_BUS_LOST


if __name__ == "__main__":
    sys.exit(main())
