"""The supervisor's rules as the firmware's node applies them to its own state: each sample
checked against the law's prediction and the plausibility bounds, each command before it leaves,
frozen positions, the safe state and its escalation (the pure rules themselves:
``firmware/supervisor.py``)."""
from __future__ import annotations

import dataclasses
import math

from exohil.dbc.cia402 import JOINTS, DriveState, NmtCommand, state_from_statusword
from exohil.firmware.cia402_master import SAFE_STOP
from exohil.firmware.supervisor import (Fault, angle_faults, command_fault, innovation_bound_rad, joint_acceleration_bounds,
                                        plausible_step)
from exohil.firmware.node_constants import log


class NodeRules:
    """The supervisor's rules on the node's own state (feedback, the innovation gate, commands,
    frozen positions, the safe state and its escalation); methods of :class:`FirmwareNode`, tested in
    process (``tests/test_supervisor_rules.py``)."""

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
