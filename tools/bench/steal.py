"""How much of the CPUs the hypervisor took while a figure was measured: the ``steal`` column of
``/proc/stat`` (time a virtual CPU was ready but the host ran something else), as a share of
all CPU time over the interval. Timings on a virtual machine are only comparable at a similar
steal; ``exohil bench`` prints it beside its lock-step and start-up figures."""
from __future__ import annotations

from pathlib import Path


def cpu_times() -> tuple[int, int] | None:
    """(all CPU ticks, steal ticks) since boot, or None where /proc/stat has no such line."""
    try:
        fields = Path("/proc/stat").read_text().splitlines()[0].split()
    except (OSError, IndexError):
        return None
    if fields[0] != "cpu" or len(fields) < 9:
        return None
    ticks = [int(x) for x in fields[1:]]
    return sum(ticks[:8]), ticks[7]            # user nice system idle iowait irq softirq steal


class Steal:
    """``with Steal() as s: ...`` then ``s.pct``: the steal share (%) over the block, or None."""

    def __enter__(self) -> "Steal":
        self._start = cpu_times()
        self.pct = None
        return self

    def __exit__(self, *exc) -> None:
        end = cpu_times()
        if self._start is not None and end is not None and end[0] > self._start[0]:
            self.pct = 100.0 * (end[1] - self._start[1]) / (end[0] - self._start[0])
