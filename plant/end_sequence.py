"""What the drives saw of the master's orderly end of a run (pure), reported in ``plant.json``.

An orderly end, per drive, in this order: the target torque is zero while the drive is still in
Operation enabled; a CiA 402 Shutdown or Disable voltage takes it out of Operation enabled
(not a quick stop, not a fault); then NMT enter pre-operational (or stop) reaches it with its
power stage off, before the master's heartbeat stops; and no fault follows.
"""
from __future__ import annotations

from exohil.dbc.cia402 import DriveState, NmtCommand

ENABLED = (DriveState.OPERATION_ENABLED, DriveState.QUICK_STOP_ACTIVE)
DISABLED = (DriveState.SWITCH_ON_DISABLED, DriveState.READY_TO_SWITCH_ON, DriveState.SWITCHED_ON)


class EndSequence:
    def __init__(self, joints):
        self.events: dict[str, list[str]] = {j: [] for j in joints}
        self._last_state = {j: None for j in joints}
        self._enabled_target = {j: None for j in joints}

    def torque(self, joint: str, drive) -> None:
        """At each SYNC: the target in force while the drive is enabled."""
        if drive.state == DriveState.OPERATION_ENABLED:
            self._enabled_target[joint] = drive.target_nm
        self.state(joint, drive)

    def state(self, joint: str, drive) -> None:
        """After a controlword was applied (and at each SYNC): note a way out of Operation enabled."""
        before, now = self._last_state[joint], drive.state
        self._last_state[joint] = now
        if before == DriveState.OPERATION_ENABLED and now in DISABLED:
            torque = self._enabled_target[joint]
            self.events[joint].append("disabled at zero torque" if torque == 0.0 else f"disabled at {torque:.3f} N·m")
        elif before == DriveState.OPERATION_ENABLED and now == DriveState.QUICK_STOP_ACTIVE:
            self.events[joint].append("quick stop")

    def nmt(self, joint: str, command: int, drive) -> None:
        if command in (NmtCommand.ENTER_PRE_OPERATIONAL, NmtCommand.STOP):
            what = "pre-operational" if command == NmtCommand.ENTER_PRE_OPERATIONAL else "stopped"
            self.events[joint].append(f"{what} while {'enabled' if drive.state in ENABLED else 'disabled'}")

    def fault(self, joint: str) -> None:
        self.events[joint].append("fault")

    def orderly(self, joint: str) -> bool:
        ev = self.events[joint]
        try:
            i = ev.index("disabled at zero torque")
        except ValueError:
            return False
        rest = ev[i + 1:]
        released = any(e in ("pre-operational while disabled", "stopped while disabled") for e in rest)
        return released and "fault" not in rest

    def report(self) -> dict:
        return {j: {"events": ev, "orderly": self.orderly(j)} for j, ev in self.events.items()}
