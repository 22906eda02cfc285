"""The per-cycle budget of a process, as firmware teams keep one: every moment of a lock-step
cycle is charged to one stage (waiting for frames, decoding them, supervision, the control
step, encoding, the send system calls, rows and recording, ...) on the monotonic clock, so the
stages of a cycle add up to the cycle's wall time. A cycle ends at a boundary the process
chooses (the firmware: its SYNC going out; the plant: a SYNC coming in; the hub: a SYNC
forwarded). ``summary()`` gives µs per cycle per stage (median, p99, mean) for the run's JSON;
``exohil bench`` prints them side by side with the bare loop (``docs/bus.md``, "Budget").

Cost: one ``perf_counter_ns`` call and a list update per stage change (about 0.1 µs).
"""
from __future__ import annotations

import array
import time

import numpy as np

from exohil.record.row_store import RowStore


class StageBudget:
    """Nanoseconds charged to ``stages`` (their names, in order) per cycle."""

    def __init__(self, stages: tuple[str, ...], clock=time.perf_counter_ns):
        self.stages = tuple(stages)
        self._clock = clock
        self._open = [0] * len(self.stages)
        self._current = 0
        self._mark = clock()
        self.rows = RowStore(len(self.stages))

    def enter(self, stage: int) -> int:
        """Charge the time since the last change to the current stage and make ``stage``
        current; returns the stage that was current (to go back to it)."""
        now = self._clock()
        self._open[self._current] += now - self._mark
        self._mark = now
        was, self._current = self._current, stage
        return was

    def cycle_done(self) -> None:
        """Close the cycle: its row (ns per stage) is kept, the next one starts now."""
        self.enter(self._current)
        self.rows.append(self._open)
        self._open = [0] * len(self.stages)

    def summary(self, skip: int = 1) -> dict:
        """µs per cycle of each stage and of the whole cycle: median, p99, mean over the closed
        cycles (the first ``skip`` left out: the start-up's time before the first boundary)."""
        a = self.rows.array()[skip:] / 1000.0
        if not len(a):
            return {"cycles": 0, "stages_us": {}}
        def stats(v):
            return {"median": round(float(np.median(v)), 2), "p99": round(float(np.percentile(v, 99)), 2),
                    "mean": round(float(np.mean(v)), 2)}
        out = {name: stats(a[:, i]) for i, name in enumerate(self.stages)}
        return {"cycles": int(len(a)), "stages_us": out, "cycle_us": stats(a.sum(axis=1))}


class NullBudget:
    """A budget that keeps nothing (a node driven by a test or a replay)."""

    def enter(self, stage: int) -> int:
        return 0

    def cycle_done(self) -> None:
        pass

    def summary(self, skip: int = 1) -> dict:
        return {"cycles": 0, "stages_us": {}}


class CallTimer:
    """A function timed at every call on the monotonic clock (ns, kept as 8 bytes a call): the
    control law's arithmetic step, whose µs per call ``firmware.json`` reports beside the
    stages (``arith.step_us``), so the Python integer model and the compiled C step of two
    runs compare call for call."""

    def __init__(self, fn, clock=time.perf_counter_ns):
        self.fn, self._clock = fn, clock
        self.ns = array.array("q")

    def __call__(self, *args):
        clock = self._clock
        started = clock()
        out = self.fn(*args)
        self.ns.append(clock() - started)
        return out

    def summary(self) -> dict:
        """µs per call: median, p99, mean, min over every call (none: {})."""
        if not self.ns:
            return {}
        a = np.frombuffer(self.ns, dtype=np.int64) / 1000.0
        return {"calls": int(len(a)), "median": round(float(np.median(a)), 3),
                "p99": round(float(np.percentile(a, 99)), 3), "mean": round(float(np.mean(a)), 3),
                "min": round(float(np.min(a)), 3)}
