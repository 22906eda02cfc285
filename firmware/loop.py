"""The firmware's sequence on the bus: boot (NMT reset, the drives' boot-up), SDO configuration,
the CiA 402 enable sequence, the run (SYNC, feedback window, cycle; lock-step or by the wall
clock), the safe state and the orderly end, and the end on a lost bus. It drives a
``firmware/node.py`` node; when it reads frames and sends SYNCs is ``firmware/loop_clock.py``.
"""
from __future__ import annotations

import functools
import time

from exohil.bus.node_process import IdleCollector
from exohil.bus.sdo_master import SdoError, SdoMaster
from exohil.dbc.cia402 import (JOINTS, DriveState, NmtCommand, NmtState)
from exohil.firmware.cia402_master import DISABLE, SAFE_STOP, SHUTDOWN, enable_words, next_controlword
from exohil.firmware.drive_config import Boot, ConfigError, configure, disarm, settings_for
from exohil.firmware.qformats import FormatError
from exohil.firmware.supervisor import Fault, angle_faults, describe
from exohil.model.timing_stats import LoopTiming
from exohil.record.null_recorder import NullRecorder

from exohil.firmware.loop_clock import LoopClock
from exohil.firmware.node import FirmwareNode, record_cycle
from exohil.firmware.node_constants import (EXIT_BUS_LOST, EXIT_CONFIG, EXIT_SAFE_STOP, EXIT_STOPPED, IDLE_GC_MARGIN_S,
                                            RESET_REPEAT_S, log)



class Loop(LoopClock):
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
        deferred = None               # lock-step: cycle k is recorded once SYNC k+1 is out, while the
        for k in range(cycles):       # plant works (the same values: no frame is read in between)
            misses_before = node.deadline_misses
            if k > 0:
                if self.realtime:
                    slot = start + k * ts
                    if time.monotonic() > slot + ts:     # overrun: the slot is gone. Re-anchor (no burst
                        start = time.monotonic() - k * ts     # of SYNCs); the lateness counts from the slot
                    t_sync = self.sync_and_wait(start + k * ts, slot=slot)
                else:
                    t_sync = self.sync_and_wait(None, after_sync=deferred)
            if self.stop:
                return self.stopped_by_signal(k)
            running = node.cycle(k, t_sync)
            if self.realtime:
                if node.commands_sent_at > start + (k + 1) * ts:
                    node.deadline_misses += 1                  # the command left after the next slot
            if self.realtime or not running:
                record_cycle(self.rec, node, k, self.reference_rad[k])
                deferred = None
            else:
                deferred = functools.partial(record_cycle, self.rec, node, k, self.reference_rad[k])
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
        self.sync_and_wait(None, after_sync=deferred)      # closing SYNC: the plant integrates the last period
        node.state = "DONE"
        node.send_status()            # at once: the windows of the orderly end are not the run's
        self.rec.state(cycles - 1, (cycles - 1) * ts, "/state/controller", "DONE")
        self.orderly_end()
        node.send_diagnostics(cycles, final=True)
        return 0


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
