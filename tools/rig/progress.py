"""Progress of a long command, on stderr, where its user looks.

On a terminal: a tqdm bar, made at the first count so that lines printed before it keep a line
of their own; phase lines and other output are written above it (``tqdm.write``). Without a
terminal (a CI log, a pipe): a plain line at each ``EVERY_PCT`` % of the total and, from a
ticker thread, at least every ``EVERY_S`` seconds (``still at ...``), so that a log never goes
silent longer than that while the command works.
"""
from __future__ import annotations

import sys
import threading
import time

EVERY_PCT = 10          # without a terminal: a line at each 10 % of the total
EVERY_S = 30.0          # ... and at least this often (s)


class Progress:
    """``progress(done, total)`` as the work goes on; ``phase(text)`` for a step that has no
    count (start-up, figures); ``write(line)`` for a line of output that must not tear the bar;
    ``close()`` (or use it as a context manager) at the end of the command: the ticker runs
    until then, past the end of the count (the analysis and figures after it)."""

    def __init__(self, description: str, total: int | None = None, unit: str = "cycle", stream=None,
                 tty: bool | None = None, every_s: float = EVERY_S):
        self.description, self.total, self.unit = description, total, unit
        self.stream = stream or sys.stderr
        self.tty = self.stream.isatty() if tty is None else tty
        self.every_s = every_s
        self.done, self.current_phase = 0, None
        self.started = self.last_line = time.monotonic()
        self._last_decile = 0
        self._bar = None
        self._complete = False
        self._lock = threading.Lock()
        self._closed = threading.Event()
        if not self.tty:
            threading.Thread(target=self._tick, name=f"progress {description}", daemon=True).start()

    def __enter__(self) -> "Progress":
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def _counted(self) -> str:
        units = f"{self.unit}s"
        if self.total:
            return f"{self.done}/{self.total} {units} ({100 * self.done / self.total:.0f} %)"
        return f"{self.done} {units} done"

    def _line(self, text: str) -> None:
        with self._lock:
            self.last_line = time.monotonic()
            self.write(text, self.stream)

    def _elapsed(self) -> str:
        return f"{time.monotonic() - self.started:.0f} s"

    def phase(self, text: str) -> None:
        """A phase line: ``description: text (elapsed)``."""
        self.current_phase = text
        self._line(f"{self.description}: {text} ({self._elapsed()})")

    def write(self, line: str, stream=None) -> None:
        """A line of the command's own output (stdout by default), above the bar."""
        stream = stream or sys.stdout
        if self._bar is not None:
            self._bar.write(line, file=stream)
        else:
            print(line, file=stream, flush=True)

    def __call__(self, done: int, total: int | None = None) -> None:
        if self._closed.is_set() or self._complete:
            return
        self.done, self.total = done, total if total is not None else self.total
        self.current_phase = None
        if self.tty:
            self._draw()
        elif self.total:
            decile = int(100 * done / self.total) // EVERY_PCT
            if decile > self._last_decile:
                self._last_decile = decile
                self._line(f"{self.description}: {self._counted()}, {self._elapsed()}")
        else:
            self._line(f"{self.description}: {self._counted()}, {self._elapsed()}")
        if self.total and done >= self.total:      # the count is complete; the ticker goes on until close()
            self._complete = True
            if self._bar is not None:
                self._bar.close()
                self._bar = None

    def _draw(self) -> None:
        from tqdm import tqdm
        if self._bar is None:
            self._bar = tqdm(total=self.total, desc=self.description, unit=self.unit, file=self.stream,
                             leave=False, mininterval=0.2)
        self._bar.total = self.total
        self._bar.update(self.done - self._bar.n)

    def _tick(self) -> None:
        step = min(1.0, self.every_s / 4)          # a line comes at most every_s after the last one
        while not self._closed.wait(step):
            if time.monotonic() - self.last_line >= self.every_s - step:
                what = self.current_phase or self._counted()
                self._line(f"{self.description}: still at {what}, {self._elapsed()}")

    def close(self) -> None:
        self._closed.set()
        if self._bar is not None:
            self._bar.close()
