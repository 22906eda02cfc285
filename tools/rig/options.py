"""What a rehearsal is asked to do: one frozen options object, built once (by ``exohil rehearse``
from its command line, by the fault campaign per row, by a test) and passed down whole, and the
callbacks through which it reports as it goes."""
from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable

from exohil.bus.connect import BusConfig
from exohil.bus.node_process import DEFAULT_RT_PRIORITY


@dataclass(frozen=True)
class RealTime:
    """``--realtime`` and the OS policy of its loops (``docs/timing.md``)."""
    enabled: bool = False
    rt_priority: int = DEFAULT_RT_PRIORITY     # SCHED_FIFO of the loops and the bus relay; 0 the normal scheduler
    pin_cpus: bool = False                     # the firmware on the last CPU, the plant on the first
    keep_awake: bool = False                   # SCHED_IDLE spinners keep every CPU from idling

    @property
    def relay_priority(self) -> int:
        """This process's relay and logger priority: only in real time."""
        return self.rt_priority if self.enabled else 0


@dataclass(frozen=True)
class Recording:
    """What the run writes besides its metrics: Rerun recordings and the bus log."""
    rerun: bool = True                         # both processes record into out/*.rrd under one id
    live_url: str | None = None                # ... and stream to the Rerun viewer there
    log_format: str = "log"                    # bus.log (candump), bus.blf or bus.asc (python-can's Logger)
    log_time: str = "wall"                     # the log's stamps: wall clock as received, or simulated time


@dataclass(frozen=True)
class RehearsalOptions:
    """One rehearsal: its bus, run directory, scenario file, the firmware's arithmetic, real
    time, recording, and how it may end. ``budget_s``: the wall-clock budget (default from the
    run's length); ``linger_s``: the plant runs on this long after the firmware ended (past the
    drives' consumer time, to see that they do not fault after an orderly end);
    ``fail_on_ending``: a run that did not complete raises ``RunError`` (off when ``--check``
    judges the ending); ``process_started_s``: the wall-clock start of the process whose job
    this run is (``exohil rehearse``'s), so that ``metrics.json`` ``phases_s`` counts its
    interpreter and imports too (None for a run inside a longer process: a test, a campaign);
    ``firmware_cmd``: start this command (placeholders filled in) instead of our firmware."""
    bus: BusConfig
    out: Path
    scenario_path: str | None = None
    arith: str = "float"
    realtime: RealTime = field(default_factory=RealTime)
    recording: Recording = field(default_factory=Recording)
    budget_s: float | None = None
    linger_s: float = 0.0
    fail_on_ending: bool = True
    process_started_s: float | None = None
    #: a foreign firmware's command in our firmware's place (tools/rig/foreign_firmware.py), or None
    firmware_cmd: str | None = None


@dataclass(frozen=True)
class RunHooks:
    """How a rehearsal reports while it runs. ``progress(done, total)`` by the SYNCs on the bus;
    ``phase(text)`` a line per start-up phase (read off the bus, ``bus/phases.py``) and for the
    analysis; ``announce(line)`` the bus in use and how to attach to it; ``during(handle)`` in a
    thread once both processes started (``exohil faults`` injects its faults from there)."""
    progress: Callable | None = None
    phase: Callable[[str], None] = lambda text: None
    announce: Callable[[str], None] = lambda line: None
    during: Callable | None = None
