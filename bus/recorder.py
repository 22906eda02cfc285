"""Recording the bus: every frame to a candump ``.log`` (python-can's Logger), and reading it back."""
from __future__ import annotations

import time
from pathlib import Path
from typing import Iterator

import can

SYNC_ID = 0x080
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


class BusRecorder:
    """Context manager: log every frame of ``bus`` to ``path``; ``syncs`` counts SYNC frames."""

    def __init__(self, bus: can.BusABC, path: str | Path):
        self._bus, self._path = bus, str(path)

    def __enter__(self) -> "BusRecorder":
        self._counter = _SyncCounter()
        self._logger = can.Logger(self._path)
        self._notifier = can.Notifier(self._bus, [self._logger, self._counter], timeout=0.05)
        return self

    @property
    def syncs(self) -> int:
        return self._counter.count

    @property
    def error(self) -> str | None:
        """The bus error the logger saw, if any (the log ends there)."""
        return self._counter.error

    def __exit__(self, *exc) -> None:
        self._notifier.stop()        # stops its listeners too: the logger flushes and closes the file


def read_log(path: str | Path) -> Iterator[can.Message]:
    """The frames of a recorded log (any format python-can reads)."""
    yield from can.LogReader(str(path))
