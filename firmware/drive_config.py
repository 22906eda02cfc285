"""What the firmware configures on each drive by SDO before NMT start, and reads back (pure: the
steps call an SDO client's ``read``/``write``; ``bus/sdo_master.py``). docs/bus.md, "Boot
configuration" and "What a foreign firmware must do".

Per drive: check that the objects cyclic synchronous torque cannot run without are there
(``REQUIRED``); read 6076h (motor rated torque, mN·m) and 608Fh (encoder increments per motor
revolution), the units the cyclic PDOs are in; write the heartbeat times (1017h, 1016h:1), the
SYNC counter (1019h = 240), the cycle period (1006h, µs) and interpolation period (60C2h), the
communication-loss reaction (6007h), the three PDOs as CiA 301 says a master remaps them
(COB-ID invalid → transmission type → no mapping → the entries → their count → COB-ID valid),
the mode (6060h = 10, cyclic synchronous torque) and the torque clamp (6072h, in ‰ of the rated
torque read back); then read every written value back. The firmware then scales torques and
positions by what the drive reported, not by a scenario value that must match on both sides.

Optional objects are optional (``OPTIONAL``): a drive that answers abort 0x06020000 (no such
object) or 0x06090011 (no such subindex) gets what CiA 301/402 allow instead, and each such
fallback is recorded. A 6072h value the drive refuses as too high is replaced by the highest
value it accepts, found by bisection, if that clamp still covers what the plan needs
(``[supervisor] drive_clamp_must_cover``); the firmware's own torque limit is then lowered to
it. Any other abort, or a missing required object, ends the boot in one line.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

from exohil.bus.eds import pdo_layout
from exohil.bus.sdo_master import SdoError as SdoAbort
from exohil.dbc.cia402 import CONTROLLER_NODE_ID, JOINTS, SYNC_COUNTER_OVERFLOW
from exohil.dbc.drive_objects import (COB_ID_INVALID, CST_MODE, PDOS, interpolation_period, pdo_mappings,
                                      rpdo_transmission_type)
from exohil.dbc.drive_objects import MAX_TORQUE_HIGH_PERMILLE as MAX_TORQUE_PERMILLE
MODE_DISPLAY_READS = 10              # reads of 6061h before a drive that has not switched mode is an error
TPDO_TRANSMISSION_TYPE = 1           # sampled at every SYNC
NO_OBJECT, NO_SUBINDEX = 0x06020000, 0x06090011
MISSING = (NO_OBJECT, NO_SUBINDEX)   # the aborts that say "this drive does not have it"
TOO_HIGH, INVALID_VALUE = 0x06090031, 0x06090030
#: objects this firmware cannot run a drive without (CiA 402 cyclic synchronous torque, and the
#: heartbeat both ways: an exoskeleton's drive must see the controller die), read once at boot
REQUIRED = {0x1016: "consumer heartbeat time", 0x1017: "producer heartbeat time",
            0x6040: "controlword", 0x6041: "statusword", 0x6060: "modes of operation",
            0x6061: "modes of operation display", 0x6064: "position actual value", 0x6071: "target torque",
            0x6077: "torque actual value"}
#: optional objects (CiA 301/402) and what the firmware does on a drive without them
OPTIONAL = {0x1006: "no communication cycle period: the drive does not check the SYNC period by it",
            0x1019: "SYNC without the counter byte, the drives' counter check off",
            0x60C2: "the drive's own interpolation period, not known to be the SYNC period",
            0x6007: "the drive's own reaction to a lost connection (not configurable)",
            0x6072: "no drive-side torque clamp: the firmware's torque limit only",
            0x6076: "torques scaled by [drives] {joint}_rated_torque_nm = {value:g} N·m",
            0x608F: "positions scaled by [sensors] encoder_counts_per_rev = {value}"}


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
    rated_nm: tuple[float, float] = (25.0, 12.5)       # [drives]: the units where a drive has no 6076h (N·m)
    counts_per_rev: int = 2 ** 20                      # [sensors]: where a drive has no 608Fh
    torque_need_nm: tuple[float, float] = (0.0, 0.0)   # the plan's need a lowered clamp must cover (N·m)
    clamp_rule: str = "hold"                           # [supervisor] drive_clamp_must_cover


def settings_for(scenario, db) -> DriveSettings:
    """The settings a scenario asks for (``db``: the DBC, whose PDO layout is the mapping)."""
    from exohil.model.reference import build_reference
    from exohil.model.torque_demand import torque_need_nm
    drives, rule = scenario.drives, scenario.supervisor.drive_clamp_must_cover
    reference = build_reference(scenario)
    times = [k * scenario.run.ts_s for k in range(scenario.run.periods(reference.duration_s))]
    return DriveSettings(scenario.actuators.limits_nm, round(1000 * drives.heartbeat_period_s),
                         round(1000 * drives.controller_timeout_s), scenario.run.ts_s, drives.abort_connection_option,
                         rpdo_transmission_type(drives.rpdo_apply), pdo_mappings(pdo_layout(db)), drives.rated_nm,
                         scenario.sensors.encoder_counts_per_rev, torque_need_nm(scenario.leg, reference, times, rule),
                         rule)


def torque_limit_permille(limit_nm: float, rated_nm: float) -> int:
    """6072h for a torque limit: the ‰ of the rated torque, rounded up so the limit is reachable."""
    return math.ceil(1000.0 * limit_nm / rated_nm - 1e-9)


def writes_for(node: int, s: DriveSettings, permille: int) -> list[tuple[int, int, int]]:
    """Every (index, subindex, value) written to a drive ``node`` that has every object, in order."""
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


def checked_permille(node: int, limit_nm: float, rated_nm: float) -> int:
    """6072h for the firmware's limit, refused in one line when it is beyond what 6072h can hold."""
    want = torque_limit_permille(limit_nm, rated_nm)
    if want > MAX_TORQUE_PERMILLE:
        raise ConfigError(f"node {node}: torque limit {limit_nm:g} N·m is {want} ‰ of the drive's rated "
                          f"{rated_nm:g} N·m: expected at most {MAX_TORQUE_PERMILLE} ‰")
    return want


class Boot:
    """One configuration pass over the drives: what was armed (to disarm on failure), the
    fallbacks taken and their warnings."""

    def __init__(self, sdo, s: DriveSettings):
        self.sdo, self.s = sdo, s
        self.fallbacks: list[dict] = []
        self.armed: list[int] = []              # nodes whose heartbeat consumer (1016h:1) was written
        self.sync_written: dict[int, int] = {}  # node -> the 1019h it holds (drives that have it)

    def fallback(self, node: int, index: int, code: int | None, what: str) -> None:
        self.fallbacks.append({"node": node, "object": f"{index:04X}h", "abort": None if code is None else f"0x{code:08X}",
                               "fallback": what})

    def optional_read(self, node: int, index: int, sub: int, default: int, what: str) -> int:
        try:
            return self.sdo.read(node, index, sub)
        except SdoAbort as err:
            if err.code not in MISSING:
                raise
            self.fallback(node, index, err.code, what)
            return default

    def write(self, node: int, index: int, sub: int, value: int) -> bool:
        """Write one object; False (fallback recorded) for an optional object the drive lacks."""
        try:
            self.sdo.write(node, index, sub, value)
        except SdoAbort as err:
            if err.code in MISSING and index in OPTIONAL:
                if not any(f["node"] == node and f["object"] == f"{index:04X}h" for f in self.fallbacks):
                    self.fallback(node, index, err.code, OPTIONAL[index])
                return False
            hint = " (required: the drive cannot run without it)" if err.code in MISSING else ""
            raise ConfigError(f"{err}{hint}") from None
        if index == 0x1016:
            self.armed.append(node)
        return True

    def check_required(self, node: int) -> None:
        for index, name in REQUIRED.items():
            sub = 1 if index == 0x1016 else 0
            try:
                self.sdo.read(node, index, sub)
            except SdoAbort as err:
                if err.code in MISSING:
                    raise ConfigError(f"node {node}: {index:04X}h ({name}) is missing (abort 0x{err.code:08X}): "
                                      f"required for cyclic synchronous torque with heartbeat") from None
                raise

    def units(self, joint: str, node: int, rated_default_nm: float) -> tuple[float, int]:
        """Rated torque (N·m) and counts per revolution, as the drive reports or by the scenario."""
        rated_mnm = self.optional_read(node, 0x6076, 0, round(1000 * rated_default_nm),
                                       OPTIONAL[0x6076].format(joint=joint.lower(), value=rated_default_nm))
        if rated_mnm <= 0:
            raise ConfigError(f"node {node}: 6076h motor rated torque reads {rated_mnm} mN·m: expected > 0")
        try:
            increments, revolutions = self.sdo.read(node, 0x608F, 1), self.sdo.read(node, 0x608F, 2)
        except SdoAbort as err:
            if err.code not in MISSING:
                raise
            self.fallback(node, 0x608F, err.code, OPTIONAL[0x608F].format(value=self.s.counts_per_rev))
            increments, revolutions = self.s.counts_per_rev, 1
        if increments <= 0 or revolutions <= 0:
            raise ConfigError(f"node {node}: 608Fh encoder resolution reads {increments}/{revolutions}: "
                              f"expected increments and revolutions > 0")
        return rated_mnm / 1000.0, increments // revolutions

    def sync_counter(self) -> bool:
        """1019h = 240 on every drive (before any 1006h: CiA 301 lets 1019h change only while
        1006h is 0). If one drive has no 1019h, the SYNC goes without the counter, and a drive
        that took 240 gets 0 again (it would expect the counter byte)."""
        took = [node for node in JOINTS.values() if self.write(node, 0x1019, 0, SYNC_COUNTER_OVERFLOW)]
        counter = len(took) == len(JOINTS)
        for node in took:
            if not counter:
                self.write(node, 0x1019, 0, 0)
            self.sync_written[node] = SYNC_COUNTER_OVERFLOW if counter else 0
        return counter

    def torque_clamp(self, joint: str, node: int, limit_nm: float, rated_nm: float, need_nm: float) -> tuple:
        """6072h for the firmware's limit: (‰ written or None, the limit the run can use in N·m)."""
        want = checked_permille(node, limit_nm, rated_nm)
        try:
            self.sdo.write(node, 0x6072, 0, want)
            return want, limit_nm
        except SdoAbort as err:
            if err.code in MISSING:
                self.fallback(node, 0x6072, err.code, OPTIONAL[0x6072])
                return None, limit_nm
            if err.code not in (TOO_HIGH, INVALID_VALUE):
                raise ConfigError(str(err)) from None
            refused = err
        highest = self.highest_accepted(node, 0x6072, self.sdo.read(node, 0x6072), want, refused)
        clamp_nm = highest * rated_nm / 1000.0
        what = {"hold": "hold the leg at every planned pose", "gait": "follow the planned gait",
                "none": "run (no need checked)"}[self.s.clamp_rule]
        if clamp_nm + 1e-9 < need_nm:
            raise ConfigError(f"node {node}: 6072h accepts at most {highest} ‰ = {clamp_nm:g} N·m of the rated "
                              f"{rated_nm:g} N·m: below the {joint.lower()} torque limit {limit_nm:g} N·m and below "
                              f"the {need_nm:.1f} N·m the nominal leg needs to {what} "
                              f"([supervisor] drive_clamp_must_cover = \"{self.s.clamp_rule}\")")
        self.fallback(node, 0x6072, refused.code, f"6072h accepts at most {highest} ‰: the {joint.lower()} torque "
                                                  f"limit lowered from {limit_nm:g} to {clamp_nm:g} N·m (the nominal "
                                                  f"leg needs {need_nm:.1f} N·m to {what})")
        return highest, clamp_nm

    def highest_accepted(self, node: int, index: int, accepted: int, refused: int, err) -> int:
        """The highest value between ``accepted`` (the drive holds it) and ``refused`` that the
        drive takes, by bisection over writes; it is left written."""
        if accepted >= refused:
            raise ConfigError(str(err)) from None
        low, high = accepted, refused
        while high - low > 1:
            mid = (low + high) // 2
            try:
                self.sdo.write(node, index, 0, mid)
                low = mid
            except SdoAbort as again:
                if again.code not in (TOO_HIGH, INVALID_VALUE):
                    raise ConfigError(str(again)) from None
                high = mid
        self.sdo.write(node, index, 0, low)
        return low

    def read_back(self, node: int, checks) -> None:
        for index, sub, expected, tries in checks:
            for _ in range(tries):               # 6061h follows 6060h once the drive has switched
                got = self.sdo.read(node, index, sub)
                if got == expected:
                    break
            else:
                raise ConfigError(f"node {node}: {index:04X}h:{sub:02X} reads back {got}: expected {expected}")


def configure(sdo, s: DriveSettings, boot: Boot | None = None) -> dict:
    """Configure both drives: {joint: {"rated_nm", "counts_per_rev", "max_torque_permille",
    "limit_nm"}, "sync_counter": bool, "fallbacks": [...]}. ``boot`` (made here if not given)
    keeps what was armed, so that a failed boot can disarm it (:func:`disarm`)."""
    boot = boot or Boot(sdo, s)
    units = {}
    for (joint, node), rated in zip(JOINTS.items(), s.rated_nm):
        boot.check_required(node)
        units[joint] = boot.units(joint, node, rated)
    for (joint, node), limit_nm in zip(JOINTS.items(), s.limits_nm):
        checked_permille(node, limit_nm, units[joint][0])       # before anything is written to a drive
    counter = boot.sync_counter()
    out = {}
    for (joint, node), limit_nm, need_nm in zip(JOINTS.items(), s.limits_nm, s.torque_need_nm):
        rated_nm, counts = units[joint]
        writes = [w for w in writes_for(node, s, 0) if w[0] not in (0x1019, 0x6072)]
        written = [w for w in writes if boot.write(node, *w)]
        if node in boot.sync_written:
            written.insert(2, (0x1019, 0, boot.sync_written[node]))
        permille, usable_nm = boot.torque_clamp(joint, node, limit_nm, rated_nm, need_nm)
        if permille is not None:
            written.append((0x6072, 0, permille))
        checks = [(index, sub, value, 1) for (index, sub), value in expected_after(written).items()]
        checks.insert(len(checks) - (permille is not None), (0x6061, 0, CST_MODE, MODE_DISPLAY_READS))
        boot.read_back(node, checks)
        out[joint] = {"rated_nm": rated_nm, "counts_per_rev": counts, "max_torque_permille": permille,
                      "limit_nm": usable_nm}
    return {**out, "sync_counter": counter, "fallbacks": boot.fallbacks}


def disarm(sdo, nodes) -> list[str]:
    """Write 1016h:1 = 0 (heartbeat consumer off) to ``nodes``: CiA 301 keeps a consumer running
    in pre-operational, so a drive whose master stops beating would fault after every run.
    Returns one line per drive that could not be disarmed."""
    problems = []
    for node in nodes:
        try:
            sdo.write(node, 0x1016, 1, 0)
        except SdoAbort as err:
            problems.append(str(err))
    return problems

