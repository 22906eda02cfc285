"""What the drives watch: the firmware's heartbeat (their consumer, 1016h), the EMCY they send
when a state changes for a fault, and the bus going away."""
from __future__ import annotations

import time

from exohil.dbc.cia402 import DriveState, EmcyCode, NmtState


class DriveSupervision:
    """The drives' own supervision in :class:`PlantNode`: heartbeat consumer, EMCY, a lost bus."""

    def after_state_change(self, reason: str) -> None:
        """Send the EMCY of every new drive fault (not in NMT stopped: CiA 301 allows no EMCY
        there) and note each drive that stopped producing torque."""
        for j, d in self.drives.items():
            code = d.take_emcy()
            if code is not None:
                self.emcy(j, code, reason)
            enabled = d.state == DriveState.OPERATION_ENABLED
            if self._enabled[j] and not enabled:
                self.torque_off.append({"joint": j, "k": self.k, "wall_s": time.time(), "state": d.state.value,
                                        "reason": reason, "emcy": code})
            self._enabled[j] = enabled

    def emcy(self, j: str, code: int, reason: str, send: bool = True) -> None:
        self.emcy_sent += 1
        at = max(self.k, 0)
        self.rec.event(at, at * self.s.run.ts_s, f"EMCY {j}: 0x{code:04X} {reason}", "ERROR")
        self.end.fault(j)
        if send and self.drives[j].nmt != NmtState.STOPPED:
            self.send(self.codec.encode(f"EMCY_{j}", {f"EmcyErrorCode_{j}": code, f"EmcyErrorRegister_{j}": 0x11,
                                                      f"EmcyCategory_{j}": 0, f"EmcyInfo_{j}": 0}))

    def check_controller(self, now: float) -> None:
        """Heartbeat consumer: fault the drives when the controller's heartbeat stopped. Called
        with the receive queue drained, so heartbeats that waited in it during a stall count."""
        if self.last_controller_hb is None:
            return
        lost = False
        for j, d in self.drives.items():
            timeout = self.consumer_s[j]
            if timeout and self.controller_hb_lost(now, timeout):
                lost |= d.heartbeat_lost()
        if lost:
            self.after_state_change("controller heartbeat lost")

    def controller_hb_lost(self, now: float, timeout_s: float) -> bool:
        """Is the controller's heartbeat ``timeout_s`` old? Real time: on the wall clock. Lock-step
        (``[drives] lockstep_silence_s``): old on the wall clock and either on the simulated one
        too (SYNC periods since it, × Ts) or with the SYNCs stopped for ``lockstep_silence_s``:
        a firmware stalled by a busy machine sends neither, but comes back."""
        wall = now - self.last_controller_hb
        if self.realtime or wall < timeout_s:
            return wall >= timeout_s
        simulated = (self.syncs_seen - self.controller_hb_sync) * self.s.run.ts_s
        silent = now - (self.last_sync_seen if self.last_sync_seen is not None else self.last_controller_hb)
        return simulated >= timeout_s or silent >= self.s.drives.lockstep_silence_s

    def bus_lost(self) -> None:
        """No bus: the drives hear no heartbeat any more and fault, as their consumers would."""
        for d in self.drives.values():
            d.connection_lost(EmcyCode.HEARTBEAT_ERROR)          # bus-off: 6007h's reaction
        for j, d in self.drives.items():
            if d.take_emcy() is not None:
                self.emcy(j, EmcyCode.HEARTBEAT_ERROR, "bus lost", send=False)
        self.after_state_change("bus lost")
