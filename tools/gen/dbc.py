"""Generates ``dbc/exohil.dbc`` with cantools (``python -m exohil.tools.gen.dbc``), as ODrive's
``create_can_dbc.py`` does; a test regenerates it and fails when the committed file differs.

The message set follows a Kollmorgen AKD in CiA 402 cyclic synchronous torque mode
(``docs/sources.md, "CANopen (CiA 301 / CiA 402) and the Kollmorgen AKD"``): per drive (hip = node 1, knee = node 2) RPDO1 with
controlword 6040h and target torque 6071h (‰ of rated torque), TPDO1 with statusword 6041h,
position actual 6064h (counts, 2^20 per revolution) and torque actual 6077h (‰), TPDO2 with
velocity actual 606Ch, EMCY and heartbeat; the controller (node 0x10) produces SYNC, NMT, its
heartbeat and four diagnostics messages; the interaction-torque sensor (node 3) answers SYNC with
TPDO1_Sensor and sends its heartbeat. CANopen is little-endian throughout.
"""
from __future__ import annotations

import sys
from collections import OrderedDict

import cantools
from cantools.database.can import Bus, Database, Message, Node, Signal
from cantools.database.can.formats.dbc import DbcAttribute, DbcAttributeDefinition, DbcSpecifics
from cantools.database.conversion import BaseConversion

from exohil.dbc.cia402 import (CONTROLLER_NODE_ID, SENSOR_NODE_ID, SENSOR_SATURATED, NO_SATURATED_SIGNAL, SYNC_COUNTER_OVERFLOW, ArithMode, ControllerState, Controlword, EmcyCode, NmtCommand,
                       NmtState, value_table)
from exohil.tools.gen import ROOT, write_generated

DBC_FILE = "dbc/exohil.dbc"
DBC_PATH = ROOT / DBC_FILE
DRIVES = {"Hip": 1, "Knee": 2}
CONTROLLER_NODE = CONTROLLER_NODE_ID
CYCLE_MS = 2           # SYNC and the PDOs: every SYNC, at the rig's default Ts (the AKD's default 60C2h)
HEARTBEAT_MS = 100
DIAG_MS = 10           # the controller's live diagnostics: 100 Hz, in whole periods (every 5th at 2 ms)
SLOW_DIAG_MS = 100     # sticky counters: no need to spend bus time on them every period

CONTROLWORD = value_table(Controlword)
NMT_COMMAND = value_table(NmtCommand)
NMT_STATE = value_table(NmtState)
EMCY_CODE = value_table(EmcyCode)
CONTROLLER_STATE = value_table(ControllerState)


def sig(name, start, length, *, signed=False, scale=1, offset=0, lo, hi, unit, comment, choices=None,
        receivers=None):
    conv = BaseConversion.factory(scale=scale, offset=offset, choices=choices, is_float=False)
    return Signal(name, start, length, "little_endian", signed, conversion=conv, minimum=lo, maximum=hi,
                  unit=unit, comment=comment, receivers=receivers or [])


SDO_COMMANDS = {0x40: "upload request", 0x43: "upload response 4 bytes", 0x47: "upload response 3 bytes",
                0x4B: "upload response 2 bytes", 0x4F: "upload response 1 byte", 0x23: "download 4 bytes",
                0x27: "download 3 bytes", 0x2B: "download 2 bytes", 0x2F: "download 1 byte",
                0x60: "download response", 0x80: "abort"}


def sdo_signals(joint: str, receiver: str) -> list[Signal]:
    """An expedited SDO frame's fields (segmented transfers decode too, as raw fields)."""
    return [
        sig(f"SdoCommand_{joint}", 0, 8, lo=0, hi=255, unit="", choices=SDO_COMMANDS,
            comment="command specifier byte (ccs/scs, n, e, s)", receivers=[receiver]),
        sig(f"SdoIndex_{joint}", 8, 16, lo=0, hi=65535, unit="", comment="object index", receivers=[receiver]),
        sig(f"SdoSubindex_{joint}", 24, 8, lo=0, hi=255, unit="", comment="object subindex", receivers=[receiver]),
        sig(f"SdoData_{joint}", 32, 32, lo=0, hi=4294967295, unit="",
            comment="expedited data (little-endian) or the SDO abort code", receivers=[receiver]),
    ]


def drive_messages(joint: str, node: int) -> list[Message]:
    drive = f"Drive{joint}"
    return [
        Message(0x200 + node, f"RPDO1_{joint}", 4, [
            sig(f"Controlword_{joint}", 0, 16, lo=0, hi=65535, unit="", choices=CONTROLWORD,
                comment="6040h controlword (CiA 402)", receivers=[drive]),
            sig(f"TargetTorque_{joint}", 16, 16, signed=True, lo=-32768, hi=32767, unit="permille",
                comment="6071h target torque, per mille of the rated torque", receivers=[drive]),
        ], senders=["Controller"], cycle_time=CYCLE_MS, comment="RPDO1: controlword 6040h, target torque 6071h"),
        Message(0x180 + node, f"TPDO1_{joint}", 8, [
            sig(f"Statusword_{joint}", 0, 16, lo=0, hi=65535, unit="",
                comment="6041h statusword (CiA 402); states by mask 0x4F/0x6F", receivers=["Controller"]),
            sig(f"PositionActual_{joint}", 16, 32, signed=True, lo=-2147483648, hi=2147483647, unit="counts",
                comment="6064h position actual, 2^20 counts per revolution (FB1.PSCALE 20)",
                receivers=["Controller"]),
            sig(f"TorqueActual_{joint}", 48, 16, signed=True, lo=-32768, hi=32767, unit="permille",
                comment="6077h torque actual, per mille of the rated torque", receivers=["Controller"]),
        ], senders=[drive], cycle_time=CYCLE_MS, comment="TPDO1 on every SYNC: 6041h, 6064h, 6077h"),
        Message(0x280 + node, f"TPDO2_{joint}", 4, [
            sig(f"VelocityActual_{joint}", 0, 32, signed=True, scale=0.001, lo=-2147483.648, hi=2147483.647,
                unit="rpm", comment="606Ch velocity actual, 0.001 rpm per bit", receivers=["Controller"]),
        ], senders=[drive], cycle_time=CYCLE_MS, comment="TPDO2 on every SYNC: 606Ch"),
        Message(0x080 + node, f"EMCY_{joint}", 8, [
            sig(f"EmcyErrorCode_{joint}", 0, 16, lo=0, hi=65535, unit="", choices=EMCY_CODE,
                comment="CiA 301 emergency error code (0 = error cleared)", receivers=["Controller"]),
            sig(f"EmcyErrorRegister_{joint}", 16, 8, lo=0, hi=255, unit="",
                comment="1001h error register", receivers=["Controller"]),
            sig(f"EmcyCategory_{joint}", 24, 8, lo=0, hi=255, unit="", comment="error category",
                receivers=["Controller"]),
            sig(f"EmcyInfo_{joint}", 32, 32, lo=0, hi=4294967295, unit="", comment="additional information",
                receivers=["Controller"]),
        ], senders=[drive], comment="EMCY: sent on a drive fault and when it clears"),
        Message(0x600 + node, f"SDO_Rx_{joint}", 8, sdo_signals(f"{joint}", drive), senders=["Controller"],
                comment="SDO request to the drive (client to server, CiA 301): command specifier, index, "
                        "subindex, expedited data or abort code"),
        Message(0x580 + node, f"SDO_Tx_{joint}", 8, sdo_signals(f"{joint}", "Controller"), senders=[drive],
                comment="SDO response of the drive (server to client, CiA 301)"),
        Message(0x700 + node, f"HB_{joint}", 1, [
            sig(f"NmtState_{joint}", 0, 8, lo=0, hi=127, unit="", choices=NMT_STATE,
                comment="NMT state (CiA 301 heartbeat)", receivers=["Controller"]),
        ], senders=[drive], cycle_time=HEARTBEAT_MS, comment="heartbeat, producer time 1017h"),
    ]


def sensor_messages() -> list[Message]:
    """The interaction-torque sensor: a CiA 301 node with a fixed TPDO1 answering SYNC
    (transmission type 1) and its heartbeat; it takes no SDO configuration."""
    n, me = SENSOR_NODE_ID, "TorqueSensor"
    return [
        Message(0x180 + n, "TPDO1_Sensor", 6, [
            sig("InteractionTorqueHip", 0, 16, signed=True, scale=0.001, lo=-32.768, hi=32.767, unit="N.m",
                comment="measured human torque at the hip: the motor torque that cancels it",
                receivers=["Controller"]),
            sig("InteractionTorqueKnee", 16, 16, signed=True, scale=0.001, lo=-32.768, hi=32.767, unit="N.m",
                comment="measured human torque at the knee: the motor torque that cancels it",
                receivers=["Controller"]),
            sig("SensorStatus", 32, 8, lo=0, hi=255, unit="",
                comment=f"bit 0 (0x{SENSOR_SATURATED:02X}): a reading is at the end of the measuring range",
                receivers=["Controller"]),
            sig("SensorCounter", 40, 8, lo=0, hi=255, unit="", comment="rolling sample counter",
                receivers=["Controller"]),
        ], senders=[me], cycle_time=CYCLE_MS, comment="TPDO1 on every SYNC: the interaction torques sampled at it"),
        Message(0x700 + n, "HB_Sensor", 1, [
            sig("NmtState_Sensor", 0, 8, lo=0, hi=127, unit="", choices=NMT_STATE,
                comment="NMT state (CiA 301 heartbeat)", receivers=["Controller"]),
        ], senders=[me], cycle_time=HEARTBEAT_MS, comment="torque sensor heartbeat"),
    ]


def controller_messages() -> list[Message]:
    drives = [f"Drive{j}" for j in DRIVES]
    n = CONTROLLER_NODE
    return [
        Message(0x000, "NMT", 2, [
            sig("NmtCommand", 0, 8, lo=0, hi=255, unit="", choices=NMT_COMMAND, comment="NMT command specifier",
                receivers=drives),
            sig("NmtNodeId", 8, 8, lo=0, hi=127, unit="", comment="addressed node (0 = all)", receivers=drives),
        ], senders=["Controller"], comment="NMT module control"),
        Message(0x080, "SYNC", 1, [
            sig("SyncCounter", 0, 8, lo=1, hi=SYNC_COUNTER_OVERFLOW, unit="",
                comment=f"CiA 301 SYNC counter: 1, 2, ... {SYNC_COUNTER_OVERFLOW}, 1, ... "
                        f"(1019h synchronous counter overflow value {SYNC_COUNTER_OVERFLOW})", receivers=drives),
        ], senders=["Controller"], cycle_time=CYCLE_MS,
                comment="SYNC: one control period; the drives answer with TPDO1 and TPDO2"),
        Message(0x700 + n, "HB_Controller", 1, [
            sig("NmtState_Controller", 0, 8, lo=0, hi=127, unit="", choices=NMT_STATE,
                comment="controller heartbeat; the drives consume it (1016h)", receivers=drives),
        ], senders=["Controller"], cycle_time=HEARTBEAT_MS, comment="controller heartbeat"),
        Message(0x180 + n, "DIAG_Status", 8, [
            sig("DiagState", 0, 4, lo=0, hi=15, unit="", choices=CONTROLLER_STATE, comment="controller state"),
            sig("DiagCounter", 4, 4, lo=0, hi=15, unit="", comment="rolling counter"),
            sig("DiagFaultBits", 8, 20, lo=0, hi=2 ** 20 - 1, unit="", comment="firmware.supervisor.Fault bits"),
            sig("DiagSaturation", 28, 4, lo=0, hi=15, unit="", comment="bit 0 hip, bit 1 knee torque clamped"),
            sig("DiagDeadlineMisses", 32, 16, lo=0, hi=65535, unit="", comment="cycles with late, missing or rejected feedback"),
            sig("DiagBadFrames", 48, 16, lo=0, hi=65535, unit="", comment="frames ignored: unknown ID, wrong DLC, RTR, error or extended frame"),
        ], senders=["Controller"], cycle_time=DIAG_MS, comment="controller diagnostics: state and faults"),
        Message(0x280 + n, "DIAG_Timing", 8, [
            sig("DiagLastCycle", 0, 16, lo=0, hi=65535, unit="us", comment="compute time of the last cycle"),
            sig("DiagMaxCycle", 16, 16, lo=0, hi=65535, unit="us", comment="largest compute time so far"),
            sig("DiagFeedbackLatency", 32, 16, lo=0, hi=65535, unit="us", comment="SYNC to last feedback frame"),
            sig("DiagTimingCounter", 48, 8, lo=0, hi=255, unit="", comment="rolling counter"),
        ], senders=["Controller"], cycle_time=DIAG_MS, comment="controller diagnostics: timing"),
        Message(0x380 + n, "DIAG_Disturbance", 8, [
            sig("DiagDHatHip", 0, 16, signed=True, scale=0.01, lo=-327.68, hi=327.67, unit="rad/s^2",
                comment="ESO total-disturbance estimate, hip (paper's theta)"),
            sig("DiagDHatKnee", 16, 16, signed=True, scale=0.01, lo=-327.68, hi=327.67, unit="rad/s^2",
                comment="ESO total-disturbance estimate, shank (paper's phi)"),
            sig("DiagCycle", 32, 32, lo=0, hi=4294967295, unit="", comment="control period index k"),
        ], senders=["Controller"], cycle_time=DIAG_MS, comment="controller diagnostics: ESO estimates"),
        Message(0x480 + n, "DIAG_Arith", 8, [
            sig("DiagArithMode", 0, 2, lo=0, hi=3, unit="", choices=value_table(ArithMode),
                comment="arithmetic of the control law: float64, the fixed-point integer model, the "
                        "generated C step of that model, or that C on an emulated Cortex-M4"),
            sig("DiagArithSignals", 8, 8, lo=0, hi=255, unit="",
                comment="signals whose sticky saturation counter is non-zero"),
            sig("DiagArithFirst", 16, 8, lo=0, hi=255, unit="",
                comment=f"counter index of the first signal in program order that saturated "
                        f"({NO_SATURATED_SIGNAL} = none; names: exohil fixed-check)"),
            sig("DiagArithSaturations", 32, 32, lo=0, hi=4294967295, unit="",
                comment="sum of the sticky saturation counters since start"),
        ], senders=["Controller"], cycle_time=SLOW_DIAG_MS,
            comment="controller diagnostics: fixed-point saturations (every 100 ms and on stopping)"),
        Message(0x4A0, "DIAG_Sensor", 8, [
            sig("DiagSensorState", 0, 2, lo=0, hi=3, unit="", choices={0: "active", 1: "lost"},
                comment="torque sensor feed-forward: active, or withdrawn (ESO-only control)"),
            sig("DiagSensorWeight", 8, 16, lo=0, hi=1000, unit="permille",
                comment="share of the (held) reading fed forward"),
            sig("DiagSensorFfHip", 24, 16, signed=True, scale=0.001, lo=-32.768, hi=32.767, unit="N.m",
                comment="hip torque fed forward this period"),
            sig("DiagSensorFfKnee", 40, 16, signed=True, scale=0.001, lo=-32.768, hi=32.767, unit="N.m",
                comment="knee torque fed forward this period"),
            sig("DiagSensorLosses", 56, 8, lo=0, hi=255, unit="", comment="times the sensor was lost"),
        ], senders=["Controller"], cycle_time=SLOW_DIAG_MS,
            comment="controller diagnostics: the torque sensor's feed-forward (only with a controller that "
                    "reads it; every 100 ms, on a change of state and on stopping; ID 0x4A0, "
                    "TPDO4 of the absent node 0x20)"),
    ]


BITRATE = 1_000_000        # the rig's default (bus.connect.DEFAULT_BITRATE): the DBC's Baudrate
#: the attributes Vector CANoe/CANalyzer read from a DBC: the network's BusType and name, each
#: message's send type (Vector's interaction-layer value list; the PDOs, heartbeats and
#: diagnostics are cyclic, NMT, EMCY and SDO spontaneous) and each node's node layer (the
#: interaction layer, so CANoe can simulate any node of the set)
SEND_TYPES = ["Cyclic", "Spontaneous", "CyclicIfActive", "SpontanWithDelay", "CyclicAndSpontan",
              "CyclicAndSpontanWithDelay", "SpontanWithRepitition", "CyclicIfActiveAndSpontanWD", "CyclicIfActiveFast",
              "CyclicWithRepeatOnDemand", "none"]
NODE_LAYER = "CANoeILNLVector.dll"
BUS_TYPE = DbcAttributeDefinition("BusType", default_value="CAN", type_name="STRING")
DB_NAME = DbcAttributeDefinition("DBName", default_value="", type_name="STRING")
SEND_TYPE = DbcAttributeDefinition("GenMsgSendType", default_value="none", kind="BO_", type_name="ENUM",
                                   choices=SEND_TYPES)
NODE_LAYER_MODULES = DbcAttributeDefinition("NodeLayerModules", default_value="", kind="BU_", type_name="STRING")


def _attributes(**values) -> DbcSpecifics:
    """DBC attributes: name=(definition, value)."""
    return DbcSpecifics(attributes=OrderedDict((d.name, DbcAttribute(v, d)) for d, v in values.values()))


def build() -> Database:
    messages = controller_messages()
    for joint, node in DRIVES.items():
        messages += drive_messages(joint, node)
    messages += sensor_messages()
    for m in messages:                   # an enum attribute holds the index of its value
        m.dbc = _attributes(send=(SEND_TYPE, SEND_TYPES.index("Cyclic" if m.cycle_time else "Spontaneous")))
    layer = _attributes(layer=(NODE_LAYER_MODULES, NODE_LAYER))
    nodes = [Node("Controller", comment=f"exohil firmware, NMT master and SYNC producer, node 0x{CONTROLLER_NODE:02X}",
                  dbc_specifics=layer)]
    nodes += [Node(f"Drive{j}", comment=f"Kollmorgen-style CiA 402 drive, {j.lower()} joint, node {n}",
                   dbc_specifics=layer) for j, n in DRIVES.items()]
    nodes.append(Node("TorqueSensor", comment=f"interaction-torque sensor (cuffs), node {SENSOR_NODE_ID}",
                      dbc_specifics=layer))
    network = _attributes(bus=(BUS_TYPE, "CAN"), name=(DB_NAME, "exohil"))
    network.attribute_definitions.update((d.name, d) for d in (BUS_TYPE, DB_NAME, SEND_TYPE, NODE_LAYER_MODULES))
    return Database(messages=sorted(messages, key=lambda m: m.frame_id), nodes=nodes, version="1.0",
                    buses=[Bus("exohil", baudrate=BITRATE)], dbc_specifics=network)


def render() -> str:
    return build().as_dbc_string()


def main() -> int:
    path = write_generated(DBC_FILE, render())
    cantools.database.load_file(str(path), strict=True)   # refuses overlaps and bad ranges
    return 0


if __name__ == "__main__":
    sys.exit(main())
