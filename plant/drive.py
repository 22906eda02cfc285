"""One emulated Kollmorgen-style drive: NMT slave and CiA 402 state machine (pure).

Torque is produced only in Operation enabled and is clamped to the drive's peak. A
controller-heartbeat timeout (consumer, 1016h; EMCY 0x8130) and an NMT stop or pre-operational
while the power stage is on (EMCY 0x8100: no PDOs any more) trigger 6007h's reaction: fault
(1, the default), disable voltage (2), quick stop (3), or none (0: the last target torque
stays in force, as on a real drive left so). A fault is cleared by the rising edge of
controlword bit 7, then the enable sequence again. Quick stop follows 605Ah = 2: Switch on
disabled once stopped (at the next SYNC). Torque flows only in cyclic synchronous torque mode
(6060h = 10), clamped to 6072h: a drive out of the box (mode 0) produces none until a master
configures it by SDO (the dictionary and its SDO server: ``bus/drive_dictionary.py``).
"""
from __future__ import annotations

from dataclasses import dataclass

from exohil.dbc.drive_objects import CST_MODE
from exohil.dbc.drive_profiles import PROFILE_NAMES
from exohil.dbc.cia402 import (CW_FAULT_RESET, Command, DriveState, EmcyCode, NmtCommand, NmtState,
                        command_from_controlword, statusword)
from exohil.model.drive_timing import RPDO_MODES, DriveTiming
from exohil.model.fields import check_ranges, param
from exohil.model.limits import clamp


@dataclass(frozen=True)
class DriveParams:
    hip_rated_torque_nm: float = param(25.0, doc="hip drive's rated torque = 1000 ‰ (N·m); C043A figures "
                                                 "not published, half the ±50 N·m limit", lo=0, lo_open=True,
                                       hi=1000)
    knee_rated_torque_nm: float = param(12.5, doc="knee drive's rated torque = 1000 ‰ (N·m); C053A figures "
                                                  "not published, half the ±25 N·m limit", lo=0, lo_open=True,
                                        hi=1000)
    rpdo_apply: str = param("next_sync", doc="when a drive applies RPDO1 (controlword, target torque): at the "
                                             "next SYNC (CiA 301 synchronous RPDO, the AKD in cyclic synchronous "
                                             "torque mode), on receipt (asynchronous RPDO), or ideal (the paper's "
                                             "zero-delay hold; comparison only)", choices=RPDO_MODES)
    rpdo_latency_s: float = param(0.0005, doc="on_receipt: arrival of RPDO1 after its SYNC, where the lock-step "
                                              "period is split (s); about the bus time of SYNC + 2 TPDO1 + 2 RPDO1 "
                                              "at 1 Mbit/s", lo=0, hi=0.1)
    max_torque_limit_permille: int = param(32767, doc="the highest 6072h max torque the drives accept by SDO "
                                                      "(‰; a drive that allows only its rated torque: 1000); the "
                                                      "firmware's write of its torque limit is refused above it",
                                           lo=1, hi=32767)
    profile: str = param("exohil", doc="the drives' object dictionary (dbc/drive_profiles.py): exohil (every "
                                       "object of dbc/drive.eds), minimal (only what CiA 301/402 make mandatory for "
                                       "cyclic synchronous torque: no 1006h, 1019h, 6007h, 605Ah, 608Fh; 6072h up to "
                                       "1000 ‰; 60C2h whole ms) or akd (the Kollmorgen AKD's published list: no "
                                       "1019h, 6007h, 605Ah, 6072h, 6076h, 608Fh; 60C2h whole ms)",
                         choices=PROFILE_NAMES)
    torque_report_lag_periods: int = param(0, doc="extra SYNC periods by which 6077h torque actual lags the torque "
                                                  "that acted (0: the torque of the interval before the SYNC, as a "
                                                  "drive that samples at SYNC reports it; 1: a slower current loop "
                                                  "or sampling)", lo=0, hi=3)
    abort_connection_option: int = param(1, doc="6007h the firmware writes: the drives' reaction to a lost "
                                                "controller heartbeat or to leaving NMT operational while powered "
                                                "(1 fault, 2 disable voltage, 3 quick stop; 0, no action, would "
                                                "leave the last torque applied and is not accepted)", lo=1, hi=3)
    heartbeat_period_s: float = param(0.1, doc="drive heartbeat producer time 1017h (s, wall clock)",
                                      lo=0.01, hi=10)
    controller_timeout_s: float = param(0.5, doc="heartbeat consumer time 1016h: no controller heartbeat "
                                                 "for this long faults the drives (s; real time: wall clock; "
                                                 "lock-step: see lockstep_silence_s)", lo=0.05, hi=60)
    lockstep_silence_s: float = param(2.0, doc="lock-step: a heartbeat is lost when it is controller_timeout_s old on "
                                               "the wall clock and either as old on the simulated one (SYNC periods "
                                               "since it) or the SYNCs stopped this long (s, wall clock): a firmware "
                                               "that stalls on a busy machine (the longest stall measured: 614 ms) "
                                               "is not faulted, one that died is, this long after its last SYNC",
                                      lo=0.05, hi=600)

    def __post_init__(self):
        check_ranges(self)

    @property
    def timing(self) -> DriveTiming:
        return DriveTiming(self.rpdo_apply, self.rpdo_latency_s)

    @property
    def rated_nm(self) -> tuple[float, float]:
        return self.hip_rated_torque_nm, self.knee_rated_torque_nm


class Drive:
    def __init__(self, node_id: int, peak_torque_nm: float):
        self.node_id = node_id
        self.peak_torque_nm = peak_torque_nm
        self.mode = 0                          # 6060h modes of operation: none until configured
        self.max_torque_nm = peak_torque_nm    # 6072h in N·m (set from the dictionary)
        self.abort_option = 1                  # 6007h (set from the dictionary)
        self.reset()

    def reset(self) -> None:
        """Power-on / NMT reset: boot-up, pre-operational, switch on disabled, no torque."""
        self.nmt = NmtState.PRE_OPERATIONAL
        self.state = DriveState.SWITCH_ON_DISABLED      # not-ready passes on its own at boot
        self.fault_code = EmcyCode.NO_ERROR
        self._last_cw = 0
        self.target_nm = 0.0
        self._new_emcy = None
        self._heartbeat_reacted = False

    # --- NMT ---------------------------------------------------------------------------
    def nmt_command(self, command: int, node_id: int) -> bool:
        """Apply an NMT command addressed to ``node_id`` (0 = all). True if it reset the node
        (the caller then sends a boot-up heartbeat)."""
        if node_id not in (0, self.node_id):
            return False
        if command == NmtCommand.START:
            self.nmt = NmtState.OPERATIONAL
        elif command in (NmtCommand.STOP, NmtCommand.ENTER_PRE_OPERATIONAL):
            if self.nmt == NmtState.OPERATIONAL and self.powered:
                self.connection_lost(EmcyCode.COMMUNICATION)     # no PDOs any more: 6007h's reaction
            self.nmt = NmtState.STOPPED if command == NmtCommand.STOP else NmtState.PRE_OPERATIONAL
        elif command in (NmtCommand.RESET_NODE, NmtCommand.RESET_COMMUNICATION):
            self.reset()
            return True
        return False

    @property
    def pdo_active(self) -> bool:
        return self.nmt == NmtState.OPERATIONAL

    # --- CiA 402 -----------------------------------------------------------------------
    def controlword(self, cw: int) -> None:
        """Apply controlword 6040h (transitions of the CiA 402 state machine)."""
        rising_reset = bool(cw & CW_FAULT_RESET) and not self._last_cw & CW_FAULT_RESET
        self._last_cw = cw
        s, cmd = self.state, command_from_controlword(cw)
        if s == DriveState.FAULT:
            if rising_reset:
                self.state, self.fault_code = DriveState.SWITCH_ON_DISABLED, EmcyCode.NO_ERROR
            return
        if cmd == Command.DISABLE_VOLTAGE:
            self.state = DriveState.SWITCH_ON_DISABLED
        elif cmd == Command.QUICK_STOP:
            self.state = (DriveState.QUICK_STOP_ACTIVE if s == DriveState.OPERATION_ENABLED
                          else DriveState.SWITCH_ON_DISABLED)
        elif cmd == Command.SHUTDOWN and s in (DriveState.SWITCH_ON_DISABLED, DriveState.SWITCHED_ON,
                                               DriveState.OPERATION_ENABLED):
            self.state = DriveState.READY_TO_SWITCH_ON
        elif cmd == Command.SWITCH_ON and s in (DriveState.READY_TO_SWITCH_ON, DriveState.OPERATION_ENABLED):
            self.state = DriveState.SWITCHED_ON
        elif cmd == Command.ENABLE_OPERATION and s == DriveState.SWITCHED_ON:
            self.state = DriveState.OPERATION_ENABLED

    def on_sync(self) -> None:
        """Quick stop option code 605Ah = 2 (CiA 402's default): stop, then Switch on disabled. In
        torque mode the stop is immediate, so quick stop active lasts until the next SYNC; only
        the whole enable sequence leaves it (no single enable-operation word re-enables)."""
        if self.state == DriveState.QUICK_STOP_ACTIVE:
            self.state = DriveState.SWITCH_ON_DISABLED

    @property
    def powered(self) -> bool:
        """The power stage is on (a torque can flow, or will at the next enable-operation)."""
        return self.state in (DriveState.OPERATION_ENABLED, DriveState.QUICK_STOP_ACTIVE, DriveState.SWITCHED_ON)

    def take_emcy(self) -> int | None:
        """The EMCY code of a fault entered since the last call (send it), else ``None``."""
        code, self._new_emcy = self._new_emcy, None
        return code

    def fault(self, code: int) -> bool:
        """Enter Fault with EMCY ``code``; True if this is a new fault (send the EMCY)."""
        if self.state == DriveState.FAULT:
            return False
        self.state, self.fault_code, self.target_nm = DriveState.FAULT, code, 0.0
        self._new_emcy = code
        return True

    def heartbeat_lost(self) -> bool:
        """The controller's heartbeat stopped (CiA 301 heartbeat event, 0x8130) while the
        consumer (1016h:1) is armed. CiA 301 keeps the consumer running in every NMT state a
        node has after initialisation, pre-operational included, so a strict drive reacts in
        every NMT and CiA 402 state: a master that ends a run must disarm the consumer (write
        1016h:1 = 0) before its heartbeat stops. True if there is an EMCY to send."""
        if self._heartbeat_reacted:
            return False
        self._heartbeat_reacted = True                 # once per loss: until a heartbeat comes again
        return self.connection_lost(EmcyCode.HEARTBEAT_ERROR)

    def heartbeat_seen(self) -> None:
        """A controller heartbeat arrived: the consumer watches again."""
        self._heartbeat_reacted = False

    def connection_lost(self, code: int) -> bool:
        """6007h's reaction (CiA 402) to a lost connection, reported with EMCY ``code``:
        0 none (the last target torque stays in force), 1 fault, 2 disable voltage (switch on
        disabled), 3 quick stop. True if there is an EMCY to send."""
        if self.abort_option == 1:
            return self.fault(code)
        if self.state == DriveState.FAULT:
            return False
        if self.abort_option == 2:
            self.state = DriveState.SWITCH_ON_DISABLED
        elif self.abort_option == 3 and self.state == DriveState.OPERATION_ENABLED:
            self.state = DriveState.QUICK_STOP_ACTIVE
        elif self.abort_option == 3:
            self.state = DriveState.SWITCH_ON_DISABLED
        self._new_emcy = code
        return True

    def statusword(self) -> int:
        limited = self.state == DriveState.OPERATION_ENABLED and abs(self.target_nm) > self.peak_torque_nm
        return statusword(self.state, internal_limit=limited)

    def set_target(self, torque_nm: float) -> None:
        self.target_nm = torque_nm

    def output_nm(self, target_nm: float) -> float:
        """Torque the motor produces for ``target_nm`` (N·m): only in Operation enabled and in
        cyclic synchronous torque mode (6060h = 10), clamped to 6072h and to the drive's peak."""
        if self.state != DriveState.OPERATION_ENABLED or self.mode != CST_MODE:
            return 0.0
        return clamp(target_nm, min(self.peak_torque_nm, self.max_torque_nm))

    def torque_nm(self) -> float:
        """Torque the motor produces now for the target in force (N·m)."""
        return self.output_nm(self.target_nm)
