"""Streaming timing statistics of a real-time loop, in bounded memory (an hour-long run keeps the
same few kilobytes as a ten-second one): lateness of each SYNC against its schedule, the period
between SYNCs, and the distribution of missed cycles (isolated or in runs).

Lateness goes into a histogram of logarithmic bins (``BINS_PER_DECADE`` per decade from
``FIRST_EDGE_US`` up; everything below the first edge in bin 0), so a percentile is known to
within one bin (10^(1/100) - 1 = 2.3 %) and the maximum exactly. The period between SYNCs is
kept as its error |period - Ts| (µs), which is what a drive's SYNC monitoring sees. ``docs/timing.md`` says how the
figures are measured.
"""
from __future__ import annotations

import math
from collections import Counter

import numpy as np

FIRST_EDGE_US = 1.0          # bin 0 holds [0, 1 µs)
BINS_PER_DECADE = 100
DECADES = 7                  # up to 10 s; later values go into the last bin (their maximum is exact)
N_BINS = 1 + BINS_PER_DECADE * DECADES


def bin_edges_us() -> np.ndarray:
    """Upper edges of the bins (µs): bin i holds [edge[i-1], edge[i])."""
    return FIRST_EDGE_US * 10.0 ** (np.arange(N_BINS) / BINS_PER_DECADE)


class LogHistogram:
    """Counts of non-negative values (µs) in logarithmic bins, with the exact count, sum and max."""

    def __init__(self):
        self.counts = np.zeros(N_BINS, dtype=np.int64)
        self.n = 0
        self.total = 0.0
        self.max = 0.0

    def add(self, value_us: float) -> None:
        v = max(0.0, value_us)
        i = 0 if v < FIRST_EDGE_US else min(N_BINS - 1, 1 + int(BINS_PER_DECADE * math.log10(v / FIRST_EDGE_US)))
        self.counts[i] += 1
        self.n += 1
        self.total += v
        self.max = max(self.max, v)

    def percentile(self, q: float) -> float:
        """The q-th percentile (0…100), as the upper edge of its bin (never above the maximum)."""
        if not self.n:
            return math.nan
        rank = max(1, math.ceil(q / 100.0 * self.n))
        i = int(np.searchsorted(np.cumsum(self.counts), rank))
        return float(min(bin_edges_us()[i], self.max))

    def nonzero(self) -> dict:
        """The bins that hold anything: their upper edges (µs) and counts (for metrics.json)."""
        idx = np.flatnonzero(self.counts)
        return {"upper_edge_us": [round(float(e), 3) for e in bin_edges_us()[idx]],
                "count": [int(c) for c in self.counts[idx]]}

    def summary(self) -> dict:
        if not self.n:
            return {}
        return {"count": self.n, "median": self.percentile(50), "p50": self.percentile(50), "p99": self.percentile(99),
                "p99.9": self.percentile(99.9), "max": self.max, "mean": self.total / self.n}


class MissRuns:
    """Missed cycles and how they come: isolated or in runs of consecutive misses."""

    def __init__(self):
        self.runs: Counter[int] = Counter()    # run length -> how many runs
        self._current = 0
        self.total = 0

    def add(self, missed: bool) -> None:
        if missed:
            self._current += 1
            self.total += 1
        elif self._current:
            self.runs[self._current] += 1
            self._current = 0

    def summary(self) -> dict:
        runs = self.runs + (Counter({self._current: 1}) if self._current else Counter())
        return {"total": self.total, "isolated": runs.get(1, 0),
                "in_runs": sum(n * c for n, c in runs.items() if n > 1),
                "longest_run": max(runs, default=0), "runs_by_length": {str(n): c for n, c in sorted(runs.items())}}


class LoopTiming:
    """What a real-time loop measured about itself: lateness of each SYNC sent (µs after its
    scheduled instant, overruns with their real lateness), the period between SYNCs (µs), slots
    skipped by an overrun, and missed cycles."""

    def __init__(self, ts_s: float):
        self.ts_s = ts_s
        self.lateness = LogHistogram()
        self.period_error = LogHistogram()    # |period - Ts|, µs
        self.longest_period_us = math.nan
        self.misses = MissRuns()
        self.overruns = 0               # SYNCs later than one period: their slot was skipped
        self.skipped_slots = 0
        self._last_sent = None

    def sync_sent(self, now_s: float, scheduled_s: float) -> float:
        """A SYNC left at ``now_s`` for the slot scheduled at ``scheduled_s``; its lateness (µs)."""
        late_us = 1e6 * (now_s - scheduled_s)
        self.lateness.add(late_us)
        if late_us >= 1e6 * self.ts_s:
            self.overruns += 1
            self.skipped_slots += int(late_us // (1e6 * self.ts_s))
        if self._last_sent is not None:
            period_us = 1e6 * (now_s - self._last_sent)
            self.period_error.add(abs(period_us - 1e6 * self.ts_s))
            self.longest_period_us = period_us if math.isnan(self.longest_period_us) else max(self.longest_period_us, period_us)
        self._last_sent = now_s
        return late_us

    def summary(self) -> dict:
        stall = self.longest_period_us - 1e6 * self.ts_s
        return {"sync_lateness_us": self.lateness.summary(), "sync_period_error_us": self.period_error.summary(),
                "longest_stall_us": stall, "overruns": self.overruns, "skipped_slots": self.skipped_slots,
                "misses": self.misses.summary(), "lateness_histogram": self.lateness.nonzero()}
