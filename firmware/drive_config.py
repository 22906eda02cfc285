"""What the firmware configures on each drive by SDO before NMT start, and reads back (pure: the
steps call an SDO client's ``read``/``write``; ``bus/sdo_master.py``). docs/bus.md, "Boot".

Per drive: read 6076h (motor rated torque, mN·m) and 608Fh (encoder increments per motor
revolution), the units the cyclic PDOs are in; write 1017h and 1016h:1 (the drive's heartbeat
period, and the firmware's heartbeat it watches with its timeout), 1019h = 240 (the SYNC carries the counter),
6060h = 10 (cyclic synchronous torque) and 6072h = the firmware's torque limit in ‰ of that
rated torque; read 1017h, 1016h:1, 1019h, 6060h, 6061h and 6072h back. The firmware then scales torques and positions by what the drive reported, not by a
scenario value that must match on both sides.
"""
from __future__ import annotations

import math

from dbc.cia402 import CONTROLLER_NODE_ID, JOINTS, SYNC_COUNTER_OVERFLOW
from dbc.drive_objects import CST_MODE
from dbc.drive_objects import MAX_TORQUE_HIGH_PERMILLE as MAX_TORQUE_PERMILLE
MODE_DISPLAY_READS = 10              # reads of 6061h before a drive that has not switched mode is an error


class ConfigError(Exception):
    """A drive whose configuration cannot be used (one line: node, object, value, what was expected)."""


def configure(sdo, limits_nm: tuple[float, float], producer_ms: int, consumer_ms: int) -> dict:
    """Configure both drives; {joint: {"rated_nm", "counts_per_rev", "max_torque_permille"}}.
    ``producer_ms``: the drives' heartbeat period (1017h); ``consumer_ms``: how long they wait
    for the firmware's heartbeat before their fault reaction (1016h:1)."""
    consumer = CONTROLLER_NODE_ID << 16 | consumer_ms
    out = {}
    for (joint, node), limit_nm in zip(JOINTS.items(), limits_nm):
        rated_mnm = sdo.read(node, 0x6076)
        if rated_mnm <= 0:
            raise ConfigError(f"node {node}: 6076h motor rated torque reads {rated_mnm} mN·m: expected > 0")
        increments, revolutions = sdo.read(node, 0x608F, 1), sdo.read(node, 0x608F, 2)
        if increments <= 0 or revolutions <= 0:
            raise ConfigError(f"node {node}: 608Fh encoder resolution reads {increments}/{revolutions}: "
                              f"expected increments and revolutions > 0")
        permille = math.ceil(1000.0 * limit_nm / (rated_mnm / 1000.0) - 1e-9)
        if permille > MAX_TORQUE_PERMILLE:
            raise ConfigError(f"node {node}: torque limit {limit_nm:g} N·m is {permille} ‰ of the drive's rated "
                              f"{rated_mnm / 1000:g} N·m: expected at most {MAX_TORQUE_PERMILLE} ‰")
        sdo.write(node, 0x1017, 0, producer_ms)
        sdo.write(node, 0x1016, 1, consumer)
        sdo.write(node, 0x1019, 0, SYNC_COUNTER_OVERFLOW)       # our SYNC carries the counter
        sdo.write(node, 0x6060, 0, CST_MODE)
        sdo.write(node, 0x6072, 0, permille)
        for index, sub, expected, tries in ((0x1017, 0, producer_ms, 1), (0x1016, 1, consumer, 1),
                                            (0x1019, 0, SYNC_COUNTER_OVERFLOW, 1), (0x6060, 0, CST_MODE, 1),
                                            (0x6061, 0, CST_MODE, MODE_DISPLAY_READS), (0x6072, 0, permille, 1)):
            for _ in range(tries):               # 6061h follows 6060h once the drive has switched
                got = sdo.read(node, index, sub)
                if got == expected:
                    break
            else:
                raise ConfigError(f"node {node}: {index:04X}h reads back {got}: expected {expected}")
        out[joint] = {"rated_nm": rated_mnm / 1000.0, "counts_per_rev": increments // revolutions,
                      "max_torque_permille": permille}
    return out
