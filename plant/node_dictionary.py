"""The drives as a master configures them: their object dictionaries served over SDO, what a
written value changes (mode, clamp, heartbeat times, PDO mapping, SYNC counter), and the NMT
start a drive refuses while its configuration does not hold (strict, as CiA 301/402 allow)."""
from __future__ import annotations

import math

from exohil.dbc.cia402 import CONTROLLER_NODE_ID, JOINTS, EmcyCode, NmtState
from exohil.dbc.drive_objects import COB_ID_INVALID, PDOS, interpolation_period_s
from exohil.dbc.drive_profiles import PROFILES
from exohil.bus.drive_dictionary import DriveDictionary


from exohil.plant.node_constants import log


class DriveSetup:
    """The drives' configuration side of :class:`PlantNode` (SDO, the dictionary, NMT start refused)."""

    def reset_dictionary(self, j: str) -> None:
        """A drive's dictionary at power-up / NMT reset: the EDS defaults, plus what this drive
        is (rated torque, encoder resolution)."""
        od = DriveDictionary(self.drives[j].node_id, self.send,
                             highest={(0x6072, 0): self.s.drives.max_torque_limit_permille},
                             profile=PROFILES[self.s.drives.profile])
        if od.has(0x6076):
            od.set(0x6076, 0, round(1000 * self.rated[j]))                   # mN·m
        if od.has(0x608F):
            od.set(0x608F, 1, self.s.sensors.encoder_counts_per_rev)
        self.dictionaries[j] = od
        self.apply_dictionary(j)

    def apply_dictionary(self, j: str) -> None:
        """What the drive does by its dictionary, read once per change rather than per cycle:
        the mode (and its display 6061h), the 6072h clamp, the heartbeat producer (1017h) and
        consumer (1016h:1) times, whether SYNC carries the counter (1019h). A drive without
        6072h clamps at its peak only, one without 1019h takes SYNC without the counter, one
        without 6007h faults on a lost connection (its own fixed reaction)."""
        d, od = self.drives[j], self.dictionaries[j]
        d.mode = od.get(0x6060)
        od.set(0x6061, 0, d.mode)                                            # mode display follows
        d.max_torque_nm = od.get_or(0x6072, 0, math.inf) / 1000.0 * self.rated[j]
        self.producer_s[j] = od.get(0x1017) / 1000.0                         # 0: no heartbeat
        entry = od.get(0x1016, 1)
        node, ms = entry >> 16 & 0x7F, entry & 0xFFFF
        self.consumer_s[j] = ms / 1000.0 if node == CONTROLLER_NODE_ID and ms else None
        self.sync_with_counter[j] = od.get_or(0x1019, 0, 0) > 0
        d.abort_option = od.get_or(0x6007, 0, 1)
        self.pdo_valid[j] = {message: not od.get(comm, 1) & COB_ID_INVALID for message, (comm, _, _) in PDOS.items()}

    def refuse_start(self, j: str) -> bool:
        """NMT start of a drive whose PDOs or interpolation period it does not support: EMCY
        0x6320 (parameter error) and the drive stays pre-operational (docs/bus.md)."""
        why = self.start_error(j)
        if why:
            self.start_refused.append({"joint": j, "why": why})
            log.warning("drive %s refuses NMT start: %s", j, why)
            self.emcy(j, EmcyCode.PARAMETER_ERROR, f"NMT start refused: {why}")
        return why is not None

    def start_error(self, j: str) -> str | None:
        od, ts = self.dictionaries[j], self.s.run.ts_s
        period = interpolation_period_s(od.get(0x60C2, 1), od.get(0x60C2, 2))
        if abs(period - ts) > 1e-9:
            return f"60C2h interpolation period {1000 * period:g} ms is not the SYNC period {1000 * ts:g} ms"
        cycle_us = od.get_or(0x1006, 0, 0)
        if cycle_us and cycle_us != round(ts * 1e6):
            return f"1006h communication cycle period {cycle_us} µs is not the SYNC period {round(ts * 1e6)} µs"
        return od.pdo_error(self.timing.mode)

    def check_sync_length(self, has_counter: bool) -> None:
        """CiA 301: a SYNC carries the counter exactly when 1019h > 0. A drive that gets the other
        kind sends EMCY 0x8240 (unexpected SYNC data length), once until it matches again."""
        for j in JOINTS:
            wrong = has_counter != self.sync_with_counter[j]
            if wrong and not self.sync_length_reported[j] and self.drives[j].nmt != NmtState.STOPPED:
                self.emcy(j, EmcyCode.SYNC_LENGTH, "unexpected SYNC data length (1019h)")
            self.sync_length_reported[j] = wrong

    def on_sdo(self, j: str, frame) -> None:
        """An SDO request to a drive (served in pre-operational and operational, not in stopped);
        the values that drive the drive take effect at once."""
        if self.drives[j].nmt == NmtState.STOPPED:
            return
        self.dictionaries[j].on_sdo_request(frame)
        self.apply_dictionary(j)
