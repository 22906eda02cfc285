"""The plant's node: the leg, the human, the two emulated CiA 402 drives (and the torque sensor
node) behind one ``on_frame``: NMT, RPDO1, SDO, SYNC (integrate one Ts with the torques in force,
then the TPDOs), the controller's heartbeat; the ground-truth rows and ``plant.json``'s report.
Frames go out through an injected ``send``; ``plant/loop.py`` is its loop on the bus.
"""
from __future__ import annotations

import math
import time

from exohil.bus.codec import Codec
from exohil.bus.units import permille_to_torque, rad_s_to_rpm, torque_to_permille
from exohil.dbc.cia402 import (JOINTS, SYNC_COUNTER_OVERFLOW, NmtCommand, NmtState, next_sync_counter)
from exohil.model.drive_timing import TorqueSchedule, substeps_for
from exohil.plant.drive import Drive
from exohil.plant.end_sequence import EndSequence
from exohil.bus.drive_dictionary import DriveDictionary
from exohil.bus.frame_faults import DelayedFrames, FrameFaults, frame_id_sent_by, route
from exohil.plant.faults import PlantFaults
from exohil.plant.sensor_node import SensorNode
from exohil.plant.setup import build_plant
from exohil.plant.torque_sensor import build_torque_sensor
from exohil.record.null_recorder import NullRecorder
from exohil.record.row_store import RowStore
from exohil.record.stage_budget import NullBudget


from exohil.plant.node_constants import DRIVE_STATE, ENCODE, INTEGRATION, MAX_LOST_SYNCS, ROWS
from exohil.plant.node_dictionary import DriveSetup
from exohil.plant.node_supervision import DriveSupervision


class PlantNode(DriveSetup, DriveSupervision):
    """Frame handling of the two drives and the leg (no I/O of its own: ``send`` is injected).

    RPDO timing (``[drives] rpdo_apply``, ``model/drive_timing.py``): with ``next_sync`` the
    controlword and the target torque of an RPDO1 are latched and take effect at the next SYNC;
    otherwise the controlword acts on receipt and the torque per :class:`TorqueSchedule`. At
    each SYNC: integrate the period that ended with the torques that were in force, apply the
    latched RPDOs, then sample TPDO1/TPDO2 (position, statusword, the torque now in force)."""

    def __init__(self, scenario, codec: Codec, send, recorder=None):
        self.s, self.codec, self.bus_send = scenario, codec, send
        self.budget = NullBudget()         # the cycle's stages (the process sets a StageBudget)
        self.cork = self.flush = lambda: None     # frames gathered into one burst (bus/outbox.py)
        self.rec = recorder or NullRecorder()
        self.plant, self.encoders = build_plant(scenario)
        limits = scenario.actuators.limits_nm
        self.drives = {j: Drive(n, limits[i]) for i, (j, n) in enumerate(JOINTS.items())}
        self.rated = dict(zip(JOINTS, scenario.drives.rated_nm))
        self.timing = scenario.drives.timing
        self.targets = {j: 0.0 for j in JOINTS}          # the last target torque received (N·m)
        self.schedule = TorqueSchedule(self.timing)
        self.latched_cw: dict[str, int] = {}             # next_sync: controlwords acting at the next SYNC
        self.end = EndSequence(JOINTS)
        self.k = -1                        # -1: before the drives are enabled
        self.enable_syncs = 0              # SYNCs seen before k = 0 (the leg falls between them)
        self.rows = RowStore(7)            # k, true hip/knee (rad), applied hip/knee (N·m), human hip/knee (N·m)
        self.last_controller_hb = None
        self.last_controller_hb_wall_s = None        # time.time() of it (the crash rehearsal's reference)
        self.controller_hb_sync = 0                  # SYNCs seen by then (lock-step: its simulated age)
        self.last_sync_seen = None                   # monotonic s of the last SYNC
        self.realtime = False                        # set by main: the consumer judged on the wall clock only
        self.emcy_sent = 0
        self.syncs_seen = 0
        self.speculation = None            # next_sync: the next period integrated ahead (see speculate)
        self.speculated_periods = 0
        self.os_policy: list[str] = []      # real time: what the OS granted (bus/node_process.py)
        self.dictionaries: dict[str, DriveDictionary] = {}
        self.producer_s: dict[str, float] = {}          # 1017h, s (0: no heartbeat)
        self.consumer_s: dict[str, float | None] = {}   # 1016h:1, s (None: not watching)
        self.sync_with_counter: dict[str, bool] = {}    # 1019h > 0
        self.pdo_valid: dict[str, dict[str, bool]] = {}  # PDO -> its COB-ID is valid (bit 31 clear)
        self.start_refused: list[dict] = []             # NMT starts refused, and why
        for j in JOINTS:
            self.reset_dictionary(j)
        self.sync_length_reported = {j: False for j in JOINTS}
        self.frame_faults = FrameFaults(scenario.fault, frame_id_sent_by(codec, scenario.fault, ("Drive", "TorqueSensor")))
        sensor = build_torque_sensor(scenario, self.plant.human, self.plant_duration_s())
        self.sensor = SensorNode(sensor, codec, self.send) if sensor is not None else None
        self.faults = PlantFaults(scenario.fault)
        self.delayed = DelayedFrames()
        self.fault_wall_s = None
        self.sync_counter = 0
        self.sync_counter_errors = 0        # SYNCs whose counter is not the one after the last
        self.torque_off: list[dict] = []    # when each drive stopped producing torque, and why
        self._enabled = {j: False for j in JOINTS}
        self.torque_reports: dict[str, list[int]] = {j: [] for j in JOINTS}   # 6077h, the last few SYNCs (‰)

    def plant_duration_s(self) -> float:
        from exohil.model.reference import build_reference
        return build_reference(self.s).duration_s

    # -- frames in ---------------------------------------------------------------------
    def on_frame(self, frame, now: float) -> None:
        decoded = self.codec.decode(frame)
        if decoded is None:
            return
        name, v = decoded
        if name == "NMT" and self.sensor is not None:
            self.sensor.nmt_command(int(v["NmtCommand"]), int(v["NmtNodeId"]))
        if name == "NMT":
            for j, d in self.drives.items():
                command, node = int(v["NmtCommand"]), int(v["NmtNodeId"])
                if node in (0, d.node_id):
                    self.end.nmt(j, command, d)
                    if command == NmtCommand.START and self.refuse_start(j):
                        continue
                if d.nmt_command(command, node):
                    self.reset_dictionary(j)                                     # reset: defaults again
                    self.send_heartbeat(j, NmtState.BOOT_UP)
            self.after_state_change("NMT command")
        elif name == "SYNC":
            self.check_sync_length("SyncCounter" in v)
            counter, lost = int(v.get("SyncCounter", 0)), 0
            if self.sync_counter and counter and counter != next_sync_counter(self.sync_counter):
                self.sync_counter_errors += 1
                lost = (counter - next_sync_counter(self.sync_counter)) % SYNC_COUNTER_OVERFLOW
                lost = lost if lost <= MAX_LOST_SYNCS else 0       # a counter reset, not lost SYNCs
            self.sync_counter = counter
            self.syncs_seen += 1
            self.last_sync_seen = now
            self.budget.cycle_done()                      # a cycle of the budget is SYNC to SYNC
            self.on_sync(lost)
        elif name == "HB_Controller":
            self.last_controller_hb = now
            self.last_controller_hb_wall_s = time.time()
            self.controller_hb_sync = self.syncs_seen
            for d in self.drives.values():
                d.heartbeat_seen()
        elif name.startswith("SDO_Rx_"):
            self.on_sdo(name[len("SDO_Rx_"):], frame)
        elif name.startswith("RPDO1_"):
            j = name[len("RPDO1_"):]
            d = self.drives[j]
            if not d.pdo_active or not self.pdo_valid[j]["RPDO1"]:
                return
            cw = int(v[f"Controlword_{j}"])
            if self.timing.mode == "next_sync":
                self.latched_cw[j] = cw
            else:
                self.apply_controlword(j, cw)
            self.targets[j] = permille_to_torque(v[f"TargetTorque_{j}"], self.rated[j])
            self.schedule.received(tuple(self.targets.values()))

    # -- the object dictionaries ---------------------------------------------------------


    def apply_controlword(self, j: str, cw: int) -> None:
        d = self.drives[j]
        d.controlword(cw)
        self.end.state(j, d)

    # -- frames out ----------------------------------------------------------------------
    def send(self, frame) -> None:
        """A frame of the drives to the bus, through the ``[fault]`` frame faults."""
        route(self.frame_faults, frame, self.k, self.bus_send, self.delayed, time.monotonic())
        self.stamp_fault()

    def stamp_fault(self) -> None:
        """The wall time of the injected fault's first effect (for ``exohil faults``)."""
        if self.fault_wall_s is None and (self.frame_faults.log.hits or self.faults.log.hits):
            self.fault_wall_s = time.time()

    def release_delayed(self, now: float) -> None:
        """Send the delayed frames that are due (the delay fault)."""
        for f in self.delayed.due(now):
            self.bus_send(f)


    def on_sync(self, lost: int = 0) -> None:
        """A SYNC: integrate the period(s) that ended, apply the latched RPDOs, sample the
        TPDOs. ``lost``: SYNCs missed before this one (from the SYNC counter). The leg does not
        wait for a lost SYNC: each of those periods is integrated too, with the torques that
        stayed in force (a synchronous RPDO waits for a SYNC it can act at), so the plant's k
        stays the firmware's.

        6077h in TPDO1 is the torque that acted over the interval before this SYNC, as a drive
        that samples at the SYNC reports it: under ``next_sync`` the target in force until now
        (the command sent after SYNC k−2), before the latched RPDOs act; otherwise the torque in
        force after this SYNC's update (on receipt: the last command received; ideal: the
        paper's zero-delay hold). ``[drives] torque_report_lag_periods`` delays it further."""
        budget = self.budget
        budget.enter(DRIVE_STATE)
        acted_nm = {j: d.torque_nm() for j, d in self.drives.items()}      # over [k−1, k)
        for d in self.drives.values():
            d.on_sync()                                       # quick stop active → switch on disabled
        ts = self.s.run.ts_s
        if self.k >= 0:
            held = self.schedule.in_force if self.timing.mode == "next_sync" else self.schedule.latest
            for _ in range(lost):
                self.integrate([(ts, held)])
        segments = self.schedule.period(ts)                   # the period that just ended
        if self.k >= 0:
            self.integrate(segments)
        else:
            if self.enable_syncs and not self.s.plant.hold_until_enabled:
                self.plant.fall(ts, self.s.run.substeps)       # unpowered, since the last SYNC
            self.enable_syncs += 1
        for j, cw in self.latched_cw.items():                   # synchronous RPDOs act now
            self.apply_controlword(j, cw)
        self.latched_cw = {}
        for (j, d), target in zip(self.drives.items(), self.schedule.in_force):
            d.set_target(target)
            self.end.torque(j, d)
        injected = self.faults.drive_fault(self.k)
        if injected:
            j, code, with_emcy = injected
            j = j.capitalize()
            self.drives[j].fault(code)
            if not with_emcy:
                self.drives[j].take_emcy()                    # the fault without its EMCY
                self.end.fault(j)
        self.stamp_fault()
        self.after_state_change("SYNC")
        running = all(d.state.name == "OPERATION_ENABLED" for d in self.drives.values())
        if self.k < 0 and running:
            self.k = 0
            self.rec.event(0, 0.0, "plant: both drives enabled, the leg is released")
        at = max(self.k, 0)
        budget.enter(ROWS)
        for j, d in self.drives.items():
            self.rec.state(at, at * ts, f"/state/drive_{j.lower()}", d.state.value)
        budget.enter(DRIVE_STATE)
        true = self.plant.joint_angles_rad()
        counts = self.encoders.counts(*true) if self.k >= 0 else self.encoders.quantise(*true)
        per_deg = self.s.sensors.encoder_counts_per_rev / 360.0
        counts = [self.faults.encoder(j.lower(), c, self.k, per_deg) for j, c in zip(JOINTS, counts)]
        rates = (self.plant.state[1], self.plant.state[1] - self.plant.state[3])
        self.cork()                        # this SYNC's TPDOs leave in one burst
        if self.sensor is not None:        # first: the firmware's window closes on the drives' TPDO1s
            self.sensor.on_sync(self.k, self.plant.t_s, self.faults.sensor_saturated(self.k))
        for i, (j, d) in enumerate(self.drives.items()):
            budget.enter(DRIVE_STATE)
            torque_permille = self.torque_actual_permille(
                j, acted_nm[j] if self.timing.mode == "next_sync" else d.torque_nm())
            od = self.dictionaries[j]                          # what an SDO read of them returns
            od.set_process(0x6041, 0, d.statusword())
            od.set_process(0x6064, 0, counts[i])
            od.set_process(0x6077, 0, torque_permille)
            if not d.pdo_active:
                continue
            budget.enter(ENCODE)
            if self.pdo_valid[j]["TPDO1"]:
                self.send(self.codec.encode(f"TPDO1_{j}", {
                    f"Statusword_{j}": d.statusword(), f"PositionActual_{j}": counts[i],
                    f"TorqueActual_{j}": torque_permille}))
            if self.pdo_valid[j]["TPDO2"]:
                self.send(self.codec.encode(f"TPDO2_{j}", {f"VelocityActual_{j}": round(rad_s_to_rpm(rates[i]), 3)}))
        self.flush()
        self.speculate()

    def torque_actual_permille(self, j: str, acted_nm: float) -> int:
        """6077h of drive ``j`` at this SYNC (‰), ``torque_report_lag_periods`` SYNCs late."""
        history = self.torque_reports[j]
        history.append(torque_to_permille(acted_nm, self.rated[j]))
        del history[:-(self.s.drives.torque_report_lag_periods + 1)]
        return history[0]

    def pieces(self, segments) -> list[tuple[float, float, float]]:
        """(duration s, hip N·m, knee N·m) the motors produce over ``segments`` (drive states now)."""
        hip_drive, knee_drive = self.drives.values()
        return [(dt, hip_drive.output_nm(t_hip), knee_drive.output_nm(t_knee)) for dt, (t_hip, t_knee) in segments]

    def speculate(self) -> None:
        """Under ``next_sync`` the torques of the period that starts now are known now (an RPDO
        that arrives during it acts at the next SYNC): integrate it now, after the TPDOs are out,
        so the next SYNC's answer does not wait for the integration (2-3 ms of RK4 in Python,
        measured). ``integrate`` uses the result only if the next SYNC integrates exactly this
        (same start state, same torques: no lost SYNC, no drive state change meanwhile);
        otherwise it integrates again. Same arithmetic either way: the trace is bit for bit."""
        self.speculation = None
        if self.timing.mode != "next_sync" or self.k < 0:
            return
        self.budget.enter(INTEGRATION)
        pieces = self.pieces([(self.s.run.ts_s, self.schedule.in_force)])
        start = (list(self.plant.state), self.plant.t_s)
        self.step_pieces(pieces)
        self.speculation = (start, pieces, (self.plant.state, self.plant.t_s))
        self.plant.state, self.plant.t_s = start

    def step_pieces(self, pieces) -> None:
        ts = self.s.run.ts_s
        for dt, t_hip, t_knee in pieces:
            self.plant.step(t_hip, t_knee, dt, substeps_for(dt, ts, self.s.run.substeps))


    def integrate(self, segments) -> None:
        """Integrate [k, k+1] with the torques in force (``segments``: (s, targets)), record row k."""
        pieces = self.pieces(segments)
        _, hip, knee = pieces[-1]
        self.budget.enter(ROWS)
        human = self.plant.human(self.plant.t_s)
        self.rows.append((self.k, *self.plant.joint_angles_rad(), hip, knee, *human))
        self.record(hip, knee, human)
        self.budget.enter(INTEGRATION)
        spec, self.speculation = self.speculation, None
        if spec is not None and spec[0] == (self.plant.state, self.plant.t_s) and spec[1] == pieces:
            self.plant.state, self.plant.t_s = spec[2]
            self.speculated_periods += 1
        else:
            self.step_pieces(pieces)
        self.k += 1
        self.budget.enter(DRIVE_STATE)

    def record(self, hip_nm: float, knee_nm: float, human) -> None:
        """Ground truth of cycle k (before integrating it) into the recording."""
        x = self.plant.state
        q = self.plant.joint_angles_rad()
        self.rec.scalars(self.k, self.k * self.s.run.ts_s, {
            "/hip/angle/true": math.degrees(q[0]), "/knee/angle/true": math.degrees(q[1]),
            "/hip/velocity/true": math.degrees(x[1]), "/knee/velocity/true": math.degrees(x[1] - x[3]),
            "/hip/torque/applied": hip_nm, "/knee/torque/applied": knee_nm,
            "/hip/disturbance/human": human[0], "/knee/disturbance/human": human[1]})

    # -- timers ------------------------------------------------------------------------
    def send_heartbeat(self, joint: str, state: int) -> None:
        self.send(self.codec.encode(f"HB_{joint}", {f"NmtState_{joint}": int(state)}))


    def report(self) -> dict:
        return {"cycles": len(self.rows), "run_cycles": self.s.run.cycles, "ignored_frames": dict(self.codec.ignored), "emcy_sent": self.emcy_sent,
                "timing": self.timing.to_dict(), "end_sequence": self.end.report(),
                "sync_counter_errors": self.sync_counter_errors, "torque_off": self.torque_off,
                "last_controller_heartbeat_wall_s": self.last_controller_hb_wall_s,
                "start_refused": self.start_refused, "os_policy": self.os_policy,
                "speculated_periods": self.speculated_periods, "budget_us": self.budget.summary(),
                "recording_dropped": getattr(self.rec, "dropped", 0),
                "torque_sensor": self.sensor.report() if self.sensor is not None else None,
                "fault": {"kind": self.s.fault.kind, "at_cycle": self.s.fault.at_cycle,
                          "hits": self.frame_faults.log.hits + self.faults.log.hits,
                          "hit_cycles": sorted(set(self.frame_faults.log.cycles + self.faults.log.cycles)),
                          "first_hit_wall_s": self.fault_wall_s}}

    def trace(self) -> dict:
        a = self.rows.array()
        return {"k": a[:, 0].astype(int), "true_rad": a[:, 1:3], "applied_nm": a[:, 3:5], "human_nm": a[:, 5:7]}
