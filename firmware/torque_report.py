"""The torque-mismatch rule's view of one drive (pure): which commands a drive's torque actual
(6077h) can report, and which of them this drive does report.

6077h is sampled at the SYNC, so the TPDO1 of SYNC k reports the torque that acted over
[k−1, k): under ``next_sync`` the command sent after SYNC k−2, otherwise the one sent after
SYNC k−1. A drive whose report lags a period more (a slower current loop, or sampling) reports
the command before that. Both are accepted until the drive has shown which one it reports:
after ``LAG_EVIDENCE`` windows in which exactly one of the two matched, always the same one,
and none in which the other did, only that one is. A drive that once lagged and once did not
(a low-pass report between two commands) keeps both. Knowing the lag matters: a drive's
answers that turn stale by one SYNC (a shifted window) then stop matching at once, where
"either of the two" would take them for a lagging report.
"""
from __future__ import annotations

LAG_EVIDENCE = 10          # discriminating windows, all agreeing, before a drive's report lag is known


class TorqueReport:
    def __init__(self, rpdo_apply: str, tolerance_permille: float):
        self.next_sync = rpdo_apply == "next_sync"
        self.tolerance = tolerance_permille
        self.history = [0, 0, 0]            # the last three commands sent, one per SYNC window (‰)
        self.votes = [0, 0]                 # windows in which only lag 0 / only lag 1 matched
        self.lag: int | None = None         # the report lag this drive has shown (None: not yet)

    def sent(self, permille: int) -> None:
        self.history = self.history[1:] + [permille]

    def candidates(self) -> tuple[int, int]:
        """(the command that acted over the reported interval, the one before it), ‰."""
        h = self.history
        return (h[-2], h[-3]) if self.next_sync else (h[-1], h[-2])

    def matches(self, actual_permille: float) -> bool:
        """Whether the report is the torque of a command that acted (± the tolerance)."""
        hits = [abs(actual_permille - c) <= self.tolerance for c in self.candidates()]
        if self.lag is not None:
            return hits[self.lag]
        if hits[0] != hits[1]:
            self.votes[hits.index(True)] += 1
            for lag in (0, 1):
                if self.votes[lag] >= LAG_EVIDENCE and self.votes[1 - lag] == 0:
                    self.lag = lag
        return any(hits)
