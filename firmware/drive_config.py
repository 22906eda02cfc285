"""What the firmware configures on each drive by SDO before NMT start, and reads back (pure: the
steps call an SDO client's ``read``/``write``; ``bus/sdo_master.py``). docs/bus.md, "Boot".

Per drive: read 6076h (motor rated torque, mN·m) and 608Fh (encoder increments per motor
revolution), the units the cyclic PDOs are in; write the heartbeat times (1017h, 1016h:1), the
SYNC counter (1019h = 240), the cycle period (1006h, µs) and interpolation period (60C2h), the
communication-loss reaction (6007h), the three PDOs as CiA 301 says a master remaps them
(COB-ID invalid → transmission type → no mapping → the entries → their count → COB-ID valid),
the mode (6060h = 10, cyclic synchronous torque) and the torque clamp (6072h, in ‰ of the rated
torque read back); then read every written value back. The firmware then scales torques and
positions by what the drive reported, not by a scenario value that must match on both sides.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

from exohil.dbc.cia402 import CONTROLLER_NODE_ID, JOINTS, SYNC_COUNTER_OVERFLOW
from exohil.bus.eds import pdo_layout
from exohil.dbc.drive_objects import (COB_ID_INVALID, CST_MODE, PDOS, interpolation_period, pdo_mappings,
                               rpdo_transmission_type)
from exohil.dbc.drive_objects import MAX_TORQUE_HIGH_PERMILLE as MAX_TORQUE_PERMILLE
MODE_DISPLAY_READS = 10              # reads of 6061h before a drive that has not switched mode is an error
TPDO_TRANSMISSION_TYPE = 1           # sampled at every SYNC


class ConfigError(Exception):
    """A drive whose configuration cannot be used (one line: node, object, value, what was expected)."""


@dataclass(frozen=True)
class DriveSettings:
    """What the firmware writes, from its scenario and gains."""
    limits_nm: tuple[float, float]   # the firmware's torque limits, hip and knee (N·m)
    producer_ms: int                 # 1017h: the drives' heartbeat period (ms)
    consumer_ms: int                 # 1016h:1: how long they wait for the firmware's heartbeat (ms)
    ts_s: float                      # the SYNC period (s): 1006h and 60C2h
    abort_option: int                # 6007h: 1 fault, 2 disable voltage, 3 quick stop
    rpdo_type: int                   # 1400h:2: 1 (acts at the next SYNC) or 255 (on receipt)
    mappings: dict[str, list[int]]   # PDO message -> its mapping entries (the DBC layout)


def settings_for(scenario, db) -> DriveSettings:
    """The settings a scenario asks for (``db``: the DBC, whose PDO layout is the mapping)."""
    drives = scenario.drives
    return DriveSettings(scenario.actuators.limits_nm, round(1000 * drives.heartbeat_period_s),
                         round(1000 * drives.controller_timeout_s), scenario.run.ts_s, drives.abort_connection_option,
                         rpdo_transmission_type(drives.rpdo_apply), pdo_mappings(pdo_layout(db)))


def torque_limit_permille(limit_nm: float, rated_nm: float) -> int:
    """6072h for a torque limit: the ‰ of the rated torque, rounded up so the limit is reachable."""
    return math.ceil(1000.0 * limit_nm / rated_nm - 1e-9)


def writes_for(node: int, s: DriveSettings, permille: int) -> list[tuple[int, int, int]]:
    """Every (index, subindex, value) written to drive ``node``, in order."""
    value, index = interpolation_period(s.ts_s)
    out = [(0x1017, 0, s.producer_ms), (0x1016, 1, CONTROLLER_NODE_ID << 16 | s.consumer_ms),
           (0x1019, 0, SYNC_COUNTER_OVERFLOW),                        # our SYNC carries the counter
           (0x1006, 0, round(s.ts_s * 1e6)), (0x60C2, 1, value), (0x60C2, 2, index),
           (0x6007, 0, s.abort_option)]
    for message, (comm, mapping, base) in PDOS.items():
        cob_id = base + node
        entries = s.mappings[message]
        ttype = s.rpdo_type if message.startswith("R") else TPDO_TRANSMISSION_TYPE
        out += [(comm, 1, cob_id | COB_ID_INVALID), (comm, 2, ttype), (mapping, 0, 0)]
        out += [(mapping, i + 1, e) for i, e in enumerate(entries)]
        out += [(mapping, 0, len(entries)), (comm, 1, cob_id)]
    return out + [(0x6060, 0, CST_MODE), (0x6072, 0, permille)]


def expected_after(writes: list[tuple[int, int, int]]) -> dict[tuple[int, int], int]:
    """What each written object must read back: its last value written."""
    return {(index, sub): value for index, sub, value in writes}


def configure(sdo, s: DriveSettings) -> dict:
    """Configure both drives; {joint: {"rated_nm", "counts_per_rev", "max_torque_permille"}}."""
    out = {}
    for (joint, node), limit_nm in zip(JOINTS.items(), s.limits_nm):
        rated_mnm = sdo.read(node, 0x6076)
        if rated_mnm <= 0:
            raise ConfigError(f"node {node}: 6076h motor rated torque reads {rated_mnm} mN·m: expected > 0")
        increments, revolutions = sdo.read(node, 0x608F, 1), sdo.read(node, 0x608F, 2)
        if increments <= 0 or revolutions <= 0:
            raise ConfigError(f"node {node}: 608Fh encoder resolution reads {increments}/{revolutions}: "
                              f"expected increments and revolutions > 0")
        permille = torque_limit_permille(limit_nm, rated_mnm / 1000.0)
        if permille > MAX_TORQUE_PERMILLE:
            raise ConfigError(f"node {node}: torque limit {limit_nm:g} N·m is {permille} ‰ of the drive's rated "
                              f"{rated_mnm / 1000:g} N·m: expected at most {MAX_TORQUE_PERMILLE} ‰")
        writes = writes_for(node, s, permille)
        for index, sub, value in writes:
            sdo.write(node, index, sub, value)
        checks = [(index, sub, value, 1) for (index, sub), value in expected_after(writes).items()]
        checks.insert(len(checks) - 1, (0x6061, 0, CST_MODE, MODE_DISPLAY_READS))   # before 6072h
        for index, sub, expected, tries in checks:
            for _ in range(tries):               # 6061h follows 6060h once the drive has switched
                got = sdo.read(node, index, sub)
                if got == expected:
                    break
            else:
                raise ConfigError(f"node {node}: {index:04X}h:{sub:02X} reads back {got}: expected {expected}")
        out[joint] = {"rated_nm": rated_mnm / 1000.0, "counts_per_rev": increments // revolutions,
                      "max_torque_permille": permille}
    return out
