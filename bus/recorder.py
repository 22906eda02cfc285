"""Recording the bus: every frame to a candump ``.log`` (python-can's Logger), and reading it back."""
from __future__ import annotations

import copy
import time
from pathlib import Path
from typing import Iterator

import can

from exohil.dbc.cia402 import SYNC_ID  # noqa: E402 - the SYNC's COB-ID, as this module's users import it
LOG_FORMATS = ("log", "blf", "asc")      # candump, Vector BLF, Vector ASC: python-can's Logger by suffix


def log_path(out: Path, log_format: str = "log") -> Path:
    """The run's bus log in ``out``: ``bus.log``, ``bus.blf`` or ``bus.asc``."""
    return Path(out) / f"bus.{log_format}"


def find_log(out: Path) -> Path | None:
    """The bus log a run wrote into ``out`` (whichever format), or None."""
    return next((log_path(out, f) for f in LOG_FORMATS if log_path(out, f).exists()), None)


class _SyncCounter(can.Listener):
    """Counts SYNC frames; takes the bus's errors so the notifier thread does not die on them."""

    def __init__(self):
        self.count = 0
        self.error: str | None = None

    def on_message_received(self, msg: can.Message) -> None:
        if msg.arbitration_id == SYNC_ID and not msg.is_extended_id:
            self.count += 1

    def on_error(self, exc: Exception) -> None:
        """A lost bus (its server gone): noted, and retried at most every 50 ms until the
        recorder stops, so a dead bus costs no CPU and no traceback."""
        self.error = f"{type(exc).__name__}: {exc}"
        time.sleep(0.05)


class SimulatedTime:
    """Stamps a frame with simulated time instead of the wall clock, for a lock-step run (which
    runs faster than real time): the first frame at its own wall-clock time (the log's date is
    the run's), the boot by the wall clock from there, then SYNC n at boot + n·Ts, and each
    frame of a period at its SYNC plus its wall-clock offset, clipped to 0.9·Ts so the stamps
    stay in order and inside their period. Seconds of simulated time are stamps minus the first."""

    def __init__(self, ts_s: float):
        self.ts_s = ts_s
        self.start = self.boot = self.last_sync_wall = None
        self.syncs = 0

    def stamp(self, msg: can.Message) -> float:
        wall = msg.timestamp
        if self.start is None:
            self.start = wall
        if msg.arbitration_id == SYNC_ID and not msg.is_extended_id:
            if self.boot is None:
                self.boot = wall - self.start
            self.syncs += 1
            self.last_sync_wall = wall
        if self.boot is None:
            return wall
        offset = min(max(wall - self.last_sync_wall, 0.0), 0.9 * self.ts_s)
        return self.start + self.boot + (self.syncs - 1) * self.ts_s + offset


class _Restamped(can.Listener):
    """Hands ``listener`` each frame with its timestamp from ``clock``."""

    def __init__(self, listener: can.Listener, clock: SimulatedTime):
        self.listener, self.clock = listener, clock

    def on_message_received(self, msg: can.Message) -> None:
        restamped = copy.copy(msg)                # every field of the frame, only the time changed
        restamped.timestamp = self.clock.stamp(msg)
        self.listener.on_message_received(restamped)

    def stop(self) -> None:
        self.listener.stop()


class _Watch(can.Listener):
    """Hands each frame (as received) to ``watch``, until it says it is done."""

    def __init__(self, watcher):
        self.watcher = watcher

    def on_message_received(self, msg: can.Message) -> None:
        if not self.watcher.done:
            self.watcher.frame(msg)


class BusRecorder:
    """Context manager: log every frame of ``bus`` to ``path``; ``syncs`` counts SYNC frames.
    ``simulated_ts_s``: stamp the log in simulated time with this period (lock-step runs; the
    default is the wall clock the frames were received at). ``watchers``: objects with
    ``frame(msg)`` and ``done`` (``bus.phases.PhaseWatcher``) that see every frame too."""

    def __init__(self, bus: can.BusABC, path: str | Path, simulated_ts_s: float | None = None, watchers=()):
        self._bus, self._path, self._ts = bus, str(path), simulated_ts_s
        self._watchers = watchers

    def __enter__(self) -> "BusRecorder":
        self._counter = _SyncCounter()
        self._logger = can.Logger(self._path)
        writer = self._logger if self._ts is None else _Restamped(self._logger, SimulatedTime(self._ts))
        self._notifier = can.Notifier(self._bus, [writer, self._counter, *map(_Watch, self._watchers)], timeout=0.05)
        return self

    @property
    def syncs(self) -> int:
        return self._counter.count

    @property
    def error(self) -> str | None:
        """The bus error the logger saw, if any (the log ends there), or the log's write error."""
        return self._counter.error or self.write_error

    write_error: str | None = None

    def __exit__(self, *exc) -> None:
        try:
            self._notifier.stop()    # stops its listeners too: the logger flushes and closes the file
        except OSError as err:       # a full disk: the log ends where it could be written
            self.write_error = f"the bus log could not be written to its end: {err.strerror or err}"


def read_log(path: str | Path) -> Iterator[can.Message]:
    """The frames of a recorded log (any format python-can reads)."""
    yield from can.LogReader(str(path))
