"""Where a rehearsal's wall time went: its phases, each between two consecutive marks of the
run's ``timeline`` (wall-clock s, ``metrics.json``); ``metrics.json`` carries the table as
``phases_s`` and ``exohil bench`` prints it (``docs/bus.md``, "Start-up")."""
from __future__ import annotations

import os
import time
from pathlib import Path

#: (phase, from mark, to mark); "process_started" is when the rehearsing process was started
PHASES = (("interpreter and imports", "process_started", "rehearse_called"),
          ("gains", "rehearse_called", "gains_computed"),
          ("bus server and log", "gains_computed", "bus_open"),
          ("children started", "bus_open", "children_started"),
          ("children's start-up until the firmware's first frame", "children_started", "first_frame"),
          ("boot-up, SDO configuration, enable", "first_frame", "first_sync"),
          ("lock-step cycles", "first_sync", "last_sync"),
          ("firmware end and children stopped", "last_sync", "children_stopped"),
          ("analysis", "children_stopped", "analysed"),
          ("overview recording", "analysed", "overview_written"))


def process_started() -> float | None:
    """Wall-clock time (s) this process was started, to a clock tick (Linux: /proc/self/stat's
    start time and the boot-time clock it counts on), or None."""
    try:
        ticks = int(Path("/proc/self/stat").read_text().rsplit(")", 1)[1].split()[19])
        age_s = time.clock_gettime(time.CLOCK_BOOTTIME) - ticks / os.sysconf("SC_CLK_TCK")
        return time.time() - age_s
    except (OSError, ValueError, IndexError, AttributeError):
        return None


def phases(timeline: dict) -> dict:
    """{phase: seconds} for each phase whose two marks the timeline has."""
    return {name: round(timeline[b] - timeline[a], 3) for name, a, b in PHASES
            if isinstance(timeline.get(a), (int, float)) and isinstance(timeline.get(b), (int, float))}
