"""CiA 402 and CiA 301 definitions both processes share (pure): the drive state machine's
states and statusword masks, named controlwords, NMT commands and states.

Values from ``docs/sources.md, "CANopen (CiA 301 / CiA 402) and the Kollmorgen AKD"`` (CiA 402 summary, Kollmorgen AKD manual).
"""
from __future__ import annotations

import enum


class DriveState(enum.Enum):
    NOT_READY_TO_SWITCH_ON = "not ready to switch on"
    SWITCH_ON_DISABLED = "switch on disabled"
    READY_TO_SWITCH_ON = "ready to switch on"
    SWITCHED_ON = "switched on"
    OPERATION_ENABLED = "operation enabled"
    QUICK_STOP_ACTIVE = "quick stop active"
    FAULT_REACTION_ACTIVE = "fault reaction active"
    FAULT = "fault"


#: state -> (mask, value) of the statusword 6041h
STATUSWORD_PATTERN = {
    DriveState.NOT_READY_TO_SWITCH_ON: (0x4F, 0x00),
    DriveState.SWITCH_ON_DISABLED: (0x4F, 0x40),
    DriveState.READY_TO_SWITCH_ON: (0x6F, 0x21),
    DriveState.SWITCHED_ON: (0x6F, 0x23),
    DriveState.OPERATION_ENABLED: (0x6F, 0x27),
    DriveState.QUICK_STOP_ACTIVE: (0x6F, 0x07),
    DriveState.FAULT_REACTION_ACTIVE: (0x4F, 0x0F),
    DriveState.FAULT: (0x4F, 0x08),
}
STATUS_VOLTAGE_ENABLED = 0x0010
STATUS_REMOTE = 0x0200
STATUS_INTERNAL_LIMIT = 0x0800


def state_from_statusword(statusword: int) -> DriveState | None:
    """The CiA 402 state a statusword reports (``None`` if it matches none)."""
    for state, (mask, value) in STATUSWORD_PATTERN.items():
        if statusword & mask == value:
            return state
    return None


def statusword(state: DriveState, internal_limit: bool = False) -> int:
    """The statusword a drive in ``state`` reports (remote bit set; voltage bit when switched on)."""
    word = STATUSWORD_PATTERN[state][1] | STATUS_REMOTE
    if state in (DriveState.READY_TO_SWITCH_ON, DriveState.SWITCHED_ON, DriveState.OPERATION_ENABLED,
                 DriveState.QUICK_STOP_ACTIVE):
        word |= STATUS_VOLTAGE_ENABLED
    if internal_limit:
        word |= STATUS_INTERNAL_LIMIT
    return word


class Controlword(enum.IntEnum):
    DISABLE_VOLTAGE = 0x0000
    QUICK_STOP = 0x0002
    SHUTDOWN = 0x0006
    SWITCH_ON = 0x0007
    ENABLE_OPERATION = 0x000F
    FAULT_RESET = 0x0080


CW_SWITCH_ON, CW_ENABLE_VOLTAGE, CW_QUICK_STOP, CW_ENABLE_OPERATION, CW_FAULT_RESET = 0x01, 0x02, 0x04, 0x08, 0x80


class Command(enum.Enum):
    """A controlword's device-control command (bits 0–3, 7; CiA 402 table)."""
    SHUTDOWN = "shutdown"
    SWITCH_ON = "switch on"
    ENABLE_OPERATION = "enable operation"
    DISABLE_VOLTAGE = "disable voltage"
    QUICK_STOP = "quick stop"
    DISABLE_OPERATION = "disable operation"
    NONE = "none"


def command_from_controlword(cw: int) -> Command:
    if not cw & CW_ENABLE_VOLTAGE:
        return Command.DISABLE_VOLTAGE
    if not cw & CW_QUICK_STOP:
        return Command.QUICK_STOP
    low = cw & 0x0F
    if low == 0x06:
        return Command.SHUTDOWN
    if low == 0x07:
        return Command.SWITCH_ON
    if low == 0x0F:
        return Command.ENABLE_OPERATION
    return Command.NONE


class NmtCommand(enum.IntEnum):
    START = 0x01
    STOP = 0x02
    ENTER_PRE_OPERATIONAL = 0x80
    RESET_NODE = 0x81
    RESET_COMMUNICATION = 0x82


class NmtState(enum.IntEnum):
    BOOT_UP = 0x00
    STOPPED = 0x04
    OPERATIONAL = 0x05
    PRE_OPERATIONAL = 0x7F


class EmcyCode(enum.IntEnum):
    """CiA 301 emergency error codes the drives send."""
    NO_ERROR = 0x0000
    OVER_CURRENT = 0x2310             # continuous over-current (output side)
    COMMUNICATION = 0x8100            # communication, generic: left NMT operational while powered
    SYNC_LENGTH = 0x8240              # unexpected SYNC data length (counter vs 1019h)
    HEARTBEAT_ERROR = 0x8130          # life guard or heartbeat error
    FOLLOWING_ERROR = 0x8611
    TORQUE_LIMIT = 0x5530
    INTERNAL_SOFTWARE = 0x6100
    PARAMETER_ERROR = 0x6320          # NMT start refused: PDOs or interpolation period not supported


SYNC_COUNTER_OVERFLOW = 240     # 1019h synchronous counter overflow value (CiA 301: 2..240)
CONTROLLER_NODE_ID = 0x10       # the firmware's node id (its heartbeat is 0x700 + this)
SENSOR_NODE_ID = 3               # the interaction-torque sensor (plant/torque_sensor.py)
SENSOR_SATURATED = 0x01          # TPDO1_Sensor SensorStatus bit: a reading at the end of its range


def next_sync_counter(counter: int) -> int:
    """The SYNC counter after ``counter`` (1 … 1019h, then 1 again; 0 = none sent yet)."""
    return counter % SYNC_COUNTER_OVERFLOW + 1


class ControllerState(enum.IntEnum):
    """The firmware's state, reported in DIAG_Status."""
    BOOT = 0
    ENABLING = 1
    RUNNING = 2
    SAFE_STOP = 3
    DONE = 4
    STOPPED = 5          # ended from outside (SIGINT, SIGTERM): drives released in order
    BUS_LOST = 6         # the bus went away; nothing more could be sent
    CONFIG_FAILED = 7    # a drive's SDO configuration failed: never enabled


class ArithMode(enum.IntEnum):
    """The firmware's arithmetic, reported in DIAG_Arith."""
    FLOAT = 0
    FIXED = 1            # the Python integer model
    C = 2                # the generated C step (the same integer semantics), compiled for the host
    M4 = 3               # that C built for Cortex-M4, on an emulated one (processor in the loop)


#: DIAG_Arith's "no signal has saturated"
NO_SATURATED_SIGNAL = 255


def value_table(enum_cls) -> dict[int, str]:
    """An enum as a DBC value table (value -> name)."""
    return {int(m): m.name for m in enum_cls}
JOINTS = {"Hip": 1, "Knee": 2}   # DBC joint name -> node-ID
SYNC_ID = 0x080                  # CiA 301 predefined connection set: the SYNC's COB-ID
