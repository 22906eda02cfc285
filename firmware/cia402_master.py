"""The controller's side of CiA 402 (pure): the controlword that moves a drive one step towards
Operation enabled, and the words of the safe state and the shutdown."""
from __future__ import annotations

from exohil.dbc.cia402 import Controlword, DriveState

ENABLE_SEQUENCE = {
    DriveState.NOT_READY_TO_SWITCH_ON: Controlword.DISABLE_VOLTAGE,   # wait: it passes on its own
    DriveState.SWITCH_ON_DISABLED: Controlword.SHUTDOWN,
    DriveState.READY_TO_SWITCH_ON: Controlword.SWITCH_ON,
    DriveState.SWITCHED_ON: Controlword.ENABLE_OPERATION,
    DriveState.OPERATION_ENABLED: Controlword.ENABLE_OPERATION,
    DriveState.QUICK_STOP_ACTIVE: Controlword.DISABLE_VOLTAGE,
    DriveState.FAULT_REACTION_ACTIVE: Controlword.DISABLE_VOLTAGE,
    DriveState.FAULT: Controlword.FAULT_RESET,                        # the rising edge of bit 7
}


def next_controlword(state: DriveState | None, last: int) -> int:
    """Controlword for a drive in ``state``: switch on disabled → 0x0006 → ready → 0x0007 →
    switched on → 0x000F → operation enabled; from Fault 0x0000 then the 0x0080 edge."""
    if state is None:
        return Controlword.DISABLE_VOLTAGE
    if state == DriveState.FAULT and last == Controlword.FAULT_RESET:
        return Controlword.DISABLE_VOLTAGE          # release bit 7, the next reset is an edge again
    return ENABLE_SEQUENCE[state]


#: SYNC periods from the first SYNC of the enable sequence to k = 0 when every drive answers in
#: time: Shutdown, Switch on and Enable operation each act at one SYNC (on receipt: each is
#: sent after one), and the SYNC that finds both enabled is k = 0
ENABLE_PERIODS = 3


def enable_words(states: dict, last: dict) -> dict:
    """The controlword of each drive at one SYNC of the enable sequence: the next step for a drive
    that answered (``states``: joint -> its CiA 402 state), the last word again for one whose
    answer missed this window (not Disable voltage, which would send an enabling drive back)."""
    return {j: next_controlword(states[j], word) if j in states else word for j, word in last.items()}


SAFE_STOP = Controlword.QUICK_STOP
SHUTDOWN = Controlword.SHUTDOWN
DISABLE = Controlword.DISABLE_VOLTAGE     # from quick stop active or fault: to switch on disabled
