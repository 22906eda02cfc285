"""The start-up phases of a run as the bus shows them (pure: frames in, events out).

Read off the wire, not from either process, so that they hold for any firmware on the bus: the
NMT master's reset communication (boot), the drives' boot-up messages (CiA 301 heartbeat with
state 0), the first SDO request to a drive (configuration), NMT start (the CiA 402 enable
sequence), and the first SYNC answered by both drives in Operation enabled (control runs).
"""
from __future__ import annotations

from dataclasses import dataclass

from exohil.dbc.cia402 import JOINTS, SYNC_ID, DriveState, NmtCommand, state_from_statusword

NMT_ID = 0x000
SDO_REQUEST_BASE, HEARTBEAT_BASE, TPDO1_BASE = 0x600, 0x700, 0x180
PHASES = ("boot", "drives up", "configuration", "enable", "running")


@dataclass(frozen=True)
class PhaseEvent:
    phase: str          # one of PHASES
    text: str           # what happened, for a phase line
    at: float           # the frame's timestamp (s)


class PhaseWatcher:
    """Feed it every frame (``frame(msg)``); ``events`` lists each phase once, in order of
    arrival. ``done`` once control runs: from then on a frame costs one comparison."""

    def __init__(self, nodes: dict[str, int] = JOINTS):
        self.nodes = {node: name.lower() for name, node in nodes.items()}
        self.events: list[PhaseEvent] = []
        self._seen: set[str] = set()
        self._booted: set[int] = set()
        self._sdo_requests = 0
        self._enabled: set[int] = set()
        self._after_sync = False
        self.done = False

    def _event(self, phase: str, text: str, at: float) -> None:
        if phase not in self._seen:
            self._seen.add(phase)
            self.events.append(PhaseEvent(phase, text, at))

    def _drives_up(self, at: float) -> None:
        self._event("drives up", "boot-up of " + ", ".join(self.nodes[n] for n in sorted(self.nodes)), at)

    def frame(self, msg) -> None:
        if self.done or msg.is_extended_id:
            return
        cob, data, at = msg.arbitration_id, msg.data, msg.timestamp
        if cob == NMT_ID and data:
            if data[0] in (NmtCommand.RESET_COMMUNICATION, NmtCommand.RESET_NODE):
                if "boot" not in self._seen:
                    self._booted = set()      # drives up before the master: they answer its reset again
                self._event("boot", "NMT reset communication: waiting for the drives' boot-up", at)
            elif data[0] == NmtCommand.START:
                self._event("enable", f"NMT start after {self._sdo_requests} SDO requests: CiA 402 enable sequence", at)
        elif cob - HEARTBEAT_BASE in self.nodes and data[:1] == b"\x00":       # a boot-up message
            self._booted.add(cob - HEARTBEAT_BASE)
            if self._booted == set(self.nodes) and "boot" in self._seen:
                self._drives_up(at)
        elif cob - SDO_REQUEST_BASE in self.nodes:
            if self._booted == set(self.nodes):       # a master that sent no reset: up all the same
                self._drives_up(at)
            self._sdo_requests += 1
            self._event("configuration", "SDO configuration of the drives", at)
        elif cob == SYNC_ID:
            self._enabled, self._after_sync = set(), "enable" in self._seen
        elif self._after_sync and cob - TPDO1_BASE in self.nodes and len(data) >= 2:
            if state_from_statusword(data[0] | data[1] << 8) is DriveState.OPERATION_ENABLED:
                self._enabled.add(cob - TPDO1_BASE)
                if self._enabled == set(self.nodes):
                    self._event("running", "both drives in Operation enabled: control runs", at)
                    self.done = True
