"""The object dictionary of the emulated drive (pure data): the CiA 301 communication objects and
the CiA 402 objects the rig uses, with data type, access, default and limits. ``bus/eds.py``
builds a ``canopen`` object dictionary from it and writes ``dbc/drive.eds`` (CiA 306); the PDO
mapping defaults come from the DBC's PDO layout (``PDO_OBJECTS``), so the two cannot disagree.

Sources: CiA 301 and CiA 402 as summarised in ``docs/sources.md, "CANopen (CiA 301 / CiA 402) and the Kollmorgen AKD"`` and the
Kollmorgen AKD CANopen manual (Edition H). Where an AKD's factory value is not published, the
default is what a drive straight out of the box would hold per the profile (e.g. no mode of
operation, 6072h = 1000 ‰), so that a master has to configure it.
"""
from __future__ import annotations

from dataclasses import dataclass

# CiA 301 data types (DataType of an EDS entry)
BOOLEAN, INTEGER8, INTEGER16, INTEGER32, UNSIGNED8, UNSIGNED16, UNSIGNED32 = 0x1, 0x2, 0x3, 0x4, 0x5, 0x6, 0x7
BITS = {INTEGER8: 8, INTEGER16: 16, INTEGER32: 32, UNSIGNED8: 8, UNSIGNED16: 16, UNSIGNED32: 32}

#: DBC signal name (without the joint) -> the object it carries (index, subindex)
PDO_OBJECTS = {"Controlword": (0x6040, 0), "TargetTorque": (0x6071, 0), "Statusword": (0x6041, 0),
               "PositionActual": (0x6064, 0), "TorqueActual": (0x6077, 0), "VelocityActual": (0x606C, 0)}
#: the drive's PDOs: DBC message (without the joint) -> (communication object, mapping object, COB-ID base)
PDOS = {"RPDO1": (0x1400, 0x1600, 0x200), "TPDO1": (0x1800, 0x1A00, 0x180), "TPDO2": (0x1801, 0x1A01, 0x280)}

DEVICE_TYPE = 0x00020192          # CiA 402 (0x192), servo drive (additional information 0x0002)
KOLLMORGEN_VENDOR_ID = 0x0000006A  # CiA vendor ID of Kollmorgen
CST_MODE = 10                     # 6060h: cyclic synchronous torque
#: 6007h abort connection option code (CiA 402): what a drive does on a heartbeat loss or when it
#: leaves NMT operational while its power stage is on
ABORT_OPTIONS = {0: "no action", 1: "fault", 2: "disable voltage", 3: "quick stop"}
COB_ID_INVALID = 1 << 31          # bit 31 of a PDO COB-ID: the PDO does not exist (CiA 301)
MAX_TORQUE_HIGH_PERMILLE = 32767  # 6072h's high limit


@dataclass(frozen=True)
class Entry:
    index: int
    subindex: int
    name: str
    data_type: int
    access: str                   # "ro", "rw", "rww" (rw, PDO-mappable to an RPDO), "rwr" (to a TPDO), "const"
    default: int | str            # a value, or an EDS expression with $NODEID
    low: int | None = None
    high: int | None = None
    unit: str = ""
    pdo: bool = False


@dataclass(frozen=True)
class Obj:
    """A VAR (one entry, subindex 0) or a RECORD/ARRAY (entries 0..n, subindex 0 the count)."""
    index: int
    name: str
    entries: tuple[Entry, ...]
    kind: str = "var"             # "var", "record", "array"


def var(index, name, data_type, access, default, low=None, high=None, unit="", pdo=False) -> Obj:
    return Obj(index, name, (Entry(index, 0, name, data_type, access, default, low, high, unit, pdo),))


def record(index, name, subs, kind="record") -> Obj:
    entries = [Entry(index, 0, "Highest sub-index supported", UNSIGNED8, "const", len(subs))]
    entries += [Entry(index, i + 1, *s) for i, s in enumerate(subs)]
    return Obj(index, name, tuple(entries), kind)


def communication_objects() -> list[Obj]:
    """CiA 301: identity, error register, heartbeats, SYNC counter, cycle period."""
    return [
        var(0x1000, "Device type", UNSIGNED32, "ro", DEVICE_TYPE),
        var(0x1001, "Error register", UNSIGNED8, "ro", 0),
        var(0x1006, "Communication cycle period", UNSIGNED32, "rw", 0, unit="us"),
        record(0x1016, "Consumer heartbeat time", [
            ("Consumer heartbeat time 1", UNSIGNED32, "rw", 0)], kind="array"),   # node id << 16 | ms
        var(0x1017, "Producer heartbeat time", UNSIGNED16, "rw", 0, unit="ms"),
        record(0x1018, "Identity object", [
            ("Vendor-ID", UNSIGNED32, "ro", KOLLMORGEN_VENDOR_ID), ("Product code", UNSIGNED32, "ro", 0),
            ("Revision number", UNSIGNED32, "ro", 0), ("Serial number", UNSIGNED32, "ro", 0)]),
        var(0x1019, "Synchronous counter overflow value", UNSIGNED8, "rw", 0, low=0, high=240),
    ]


def pdo_objects(layout: dict[str, list[tuple[str, int]]]) -> list[Obj]:
    """1400h/1600h, 1800h/1A00h, 1801h/1A01h from the DBC layout: message -> [(signal, bits)]
    in frame order. Transmission type 1: every SYNC (TPDO: sampled at SYNC; RPDO: acts at the next)."""
    objs = []
    for message, (comm, mapping, base) in PDOS.items():
        kind = "RPDO" if message.startswith("R") else "TPDO"
        number = int(message[-1])
        objs.append(record(comm, f"{kind}{number} communication parameter", [
            ("COB-ID", UNSIGNED32, "rw", f"$NODEID+0x{base:X}"),
            ("Transmission type", UNSIGNED8, "rw", 1)]))
        entries = [(f"Mapped object {i + 1}", UNSIGNED32, "rw", entry)
                   for i, entry in enumerate(pdo_mappings(layout)[message])]
        entries += [(f"Mapped object {i + 1}", UNSIGNED32, "rw", 0) for i in range(len(entries), 8)]
        obj = record(mapping, f"{kind}{number} mapping parameter", entries)
        count = Entry(mapping, 0, "Number of mapped objects", UNSIGNED8, "rw", len(layout[message]), 0, 8)
        objs.append(Obj(obj.index, obj.name, (count, *obj.entries[1:]), obj.kind))
    return objs


def pdo_mappings(layout: dict[str, list[tuple[str, int]]]) -> dict[str, list[int]]:
    """The mapping entries of each PDO (message -> [index << 16 | subindex << 8 | bits])."""
    return {message: [mapping_entry(*PDO_OBJECTS[signal], bits) for signal, bits in layout[message]]
            for message in PDOS}


def rpdo_transmission_type(rpdo_apply: str) -> int:
    """1400h:2 for a ``[drives] rpdo_apply`` mode: 1 (synchronous: acts at the next SYNC; also for
    the comparison-only ``ideal``) or 255 (asynchronous: acts on receipt). CiA 301."""
    return 255 if rpdo_apply == "on_receipt" else 1


def rpdo_apply_accepts(rpdo_apply: str, transmission_type: int) -> bool:
    """Whether an RPDO transmission type is the timing the drive emulates (0–240 synchronous,
    254/255 on receipt; ``ideal`` is a modelling mode and takes either)."""
    synchronous = 0 <= transmission_type <= 240
    return rpdo_apply == "ideal" or synchronous == (rpdo_apply == "next_sync")


def interpolation_period(ts_s: float) -> tuple[int, int]:
    """60C2h (value, index) for a period of ``ts_s`` s: value · 10^index s, the largest index from
    −3 (ms) down to −6 (µs) at which the value is a whole number up to 255 (CiA 402)."""
    for index in (-3, -4, -5, -6):
        value = ts_s / 10.0 ** index
        if abs(value - round(value)) < 1e-6 and 1 <= round(value) <= 255:
            return round(value), index
    raise ValueError(f"period {ts_s!r} s: expected a whole number of µs, at most 255 ms")


def interpolation_period_s(value: int, index: int) -> float:
    """The period 60C2h holds (s)."""
    return value * 10.0 ** index


def mapping_entry(index: int, subindex: int, bits: int) -> int:
    """A PDO mapping entry: index << 16 | subindex << 8 | length in bits (CiA 301)."""
    return index << 16 | subindex << 8 | bits


def profile_objects() -> list[Obj]:
    """CiA 402 objects of cyclic synchronous torque mode."""
    return [
        var(0x6007, "Abort connection option code", INTEGER16, "rw", 1, low=0, high=3),     # 1: fault
        var(0x603F, "Error code", UNSIGNED16, "ro", 0),
        var(0x6040, "Controlword", UNSIGNED16, "rww", 0, pdo=True),
        var(0x6041, "Statusword", UNSIGNED16, "ro", 0, pdo=True),
        var(0x605A, "Quick stop option code", INTEGER16, "rw", 2, low=0, high=8),
        var(0x6060, "Modes of operation", INTEGER8, "rw", 0, low=-128, high=127),       # 0: no mode yet
        var(0x6061, "Modes of operation display", INTEGER8, "ro", 0),
        var(0x6502, "Supported drive modes", UNSIGNED32, "ro", 1 << 9),                     # bit 9: cst
        var(0x6064, "Position actual value", INTEGER32, "ro", 0, unit="counts", pdo=True),
        var(0x606C, "Velocity actual value", INTEGER32, "ro", 0, unit="0.001 rpm", pdo=True),
        var(0x6071, "Target torque", INTEGER16, "rww", 0, low=-32768, high=32767, unit="permille", pdo=True),
        var(0x6072, "Max torque", UNSIGNED16, "rw", 1000, low=0, high=MAX_TORQUE_HIGH_PERMILLE, unit="permille"),
        var(0x6076, "Motor rated torque", UNSIGNED32, "ro", 0, unit="mN·m"),
        var(0x6077, "Torque actual value", INTEGER16, "ro", 0, unit="permille", pdo=True),
        record(0x608F, "Position encoder resolution", [
            ("Encoder increments", UNSIGNED32, "ro", 2 ** 20), ("Motor revolutions", UNSIGNED32, "ro", 1)]),
        record(0x60C2, "Interpolation time period", [
            ("Interpolation time period value", UNSIGNED8, "rw", 2), ("Interpolation time index", INTEGER8, "rw", -3,
                                                                      -128, 63)]),
    ]


def drive_objects(layout: dict[str, list[tuple[str, int]]]) -> list[Obj]:
    """Every object of the drive's dictionary, in index order."""
    return sorted(communication_objects() + pdo_objects(layout) + profile_objects(), key=lambda o: o.index)
