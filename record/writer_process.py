"""A recording written by a process of its own, for real-time runs: the loop's process does no
rerun-sdk work at all (rerun-sdk holds the GIL for milliseconds while it converts a batch:
measured, a writer *thread* in the firmware's process delayed its SYNCs by up to 7 ms).

``RecordingClient`` has the calls of ``RunRecorder`` that the firmware and plant use. Each call
is pickled where it is made and written to the writer's stdin without blocking (the pipe is
widened to ``PIPE_BYTES``); what the pipe does not take at once waits in the client's buffer
and goes with the next call, and beyond ``PENDING_BYTES_MAX`` a call is dropped and counted in
``dropped``, which must stay 0. No thread: a feeder thread in the loop's process took the
interpreter lock from the loop at every call (at 2 ms, with the recording on, 337 missed cycles
in 9 128 against 30 in 14 929 without it; *measured*, docs/timing.md). The writer process
(``python -m exohil.record.writer_process``) replays the calls on a ``RunRecorder``. ``close``
waits for the writer to finish its files.
"""
from __future__ import annotations

import fcntl
import os
import pickle
import struct
import subprocess
import sys
import time
from pathlib import Path

PIPE_BYTES = 1 << 20           # the pipe to the writer (F_SETPIPE_SZ; Linux caps it at pipe-max-size)
PENDING_BYTES_MAX = 64 << 20   # the client's own buffer when the pipe is full; beyond it calls are dropped
#: the writer runs SCHED_IDLE; once this much waits for it (it got no CPU: other work keeps the
#: CPUs busy, e.g. the soak's busy loops) it is moved, every thread of it, to the normal scheduler
#: at nice 0 so that it catches up (the loops, SCHED_FIFO, still come first), and so at ``close``
PROMOTE_BYTES = 4 << 20
CLOSE_TIMEOUT_S = 60.0
F_SETPIPE_SZ = 1031
_HEADER = struct.Struct(">I")


class RecordingClient:
    """The recorder of a real-time process: same calls as ``RunRecorder``, written elsewhere."""

    def __init__(self, path: str | Path, recording_id: str, *, flush_every: int = 25, wall_time: bool = False,
                 live_url: str | None = None, run_blueprint: bool = False):
        self.path = Path(path)
        self.flush_every = flush_every
        self.dropped = 0
        self.closed = False
        self._rows: list = []
        self._states: dict[str, str] = {}
        self._proc = subprocess.Popen([sys.executable, "-m", "exohil.record.writer_process"],
                                      stdin=subprocess.PIPE, stdout=subprocess.DEVNULL)
        self._fd = self._proc.stdin.fileno()
        try:
            fcntl.fcntl(self._fd, F_SETPIPE_SZ, PIPE_BYTES)
        except OSError:                  # a smaller pipe: the client's buffer takes the rest
            pass
        os.set_blocking(self._fd, False)
        self._pending = bytearray()      # bytes the pipe has not taken yet
        self._writer_gone = False
        self._promoted = False
        self._call("__init__", str(path), recording_id, flush_every=flush_every, wall_time=wall_time,
                   live_url=live_url, run_blueprint=run_blueprint)

    def _call(self, name: str, *args, **kwargs) -> None:
        if self._writer_gone:
            return
        data = pickle.dumps((name, args, kwargs), protocol=pickle.HIGHEST_PROTOCOL)
        if len(self._pending) > PROMOTE_BYTES and not self._promoted:
            self._promote()
        if len(self._pending) + len(data) > PENDING_BYTES_MAX:
            self.dropped += 1
            return
        self._pending += _HEADER.pack(len(data)) + data
        self._write()

    def _write(self) -> None:
        """Hand the pipe what it takes now (never waits)."""
        try:
            taken = os.write(self._fd, self._pending)
        except BlockingIOError:
            return
        except OSError:                 # the writer died: the rest is lost, the run goes on
            self._writer_gone = True
            self._pending.clear()
            return
        del self._pending[:taken]

    # -- the RunRecorder calls the loops use --------------------------------------------
    def style(self, path: str, name: str, color: int | None = None) -> None:
        self._call("style", path, name, color)

    def states(self, path: str, values: list[str], colors: list[int] | None = None) -> None:
        self._call("states", path, values, colors)

    def scalars(self, k: int, t_s: float, values: dict[str, float]) -> None:
        self._call("scalars_at", k, t_s, time.time(), values)

    def state(self, k: int, t_s: float, path: str, value: str) -> None:
        # the loops call this every cycle; only a change is worth a message (RunRecorder
        # would drop the repeats too, after the pickling)
        if self._states.get(path) == value:
            return
        self._states[path] = value
        self._call("state", k, t_s, path, value)

    def event(self, k: int, t_s: float, text: str, level: str = "INFO", path: str = "events") -> None:
        self._call("event", k, t_s, text, level, path)

    def histogram(self, k: int, t_s: float, path: str, upper_edges, counts) -> None:
        self._call("histogram", k, t_s, path, list(map(float, upper_edges)), list(map(int, counts)))

    def flush(self) -> None:
        pass                        # the writer sends its batches every flush_every cycles

    @property
    def files(self) -> list[Path]:
        from exohil.record.recorder import segment_files
        return segment_files(self.path)

    def _promote(self) -> None:
        """The writer, every thread of it, on the normal scheduler at nice 0 (best effort: an
        unprivileged process may not lower a nice value)."""
        self._promoted = True
        try:
            tasks = [int(t) for t in os.listdir(f"/proc/{self._proc.pid}/task")]    # rerun-sdk's threads too
        except OSError:
            tasks = [self._proc.pid]
        for task in tasks:
            try:
                os.sched_setscheduler(task, os.SCHED_OTHER, os.sched_param(0))
                os.setpriority(os.PRIO_PROCESS, task, 0)
            except (OSError, AttributeError):
                pass

    def close(self) -> None:
        if self.closed:
            return
        self.closed = True
        self._promote()                  # the loop is over: the writer need not wait for idle CPUs
        if self._pending and not self._writer_gone:
            data, self._pending = bytes(self._pending), bytearray()     # no view left on the buffer
            os.set_blocking(self._fd, True)
            try:
                view = memoryview(data)
                while view:
                    view = view[os.write(self._fd, view):]
            except OSError:
                pass
        try:
            self._proc.stdin.close()
        except OSError:
            pass
        try:
            code = self._proc.wait(CLOSE_TIMEOUT_S)
        except subprocess.TimeoutExpired:
            self._proc.kill()
            raise RuntimeError(f"the recording's writer did not finish {self.path.name} within "
                               f"{CLOSE_TIMEOUT_S:g} s") from None
        if code != 0:                   # its own line is on this process's stderr (it inherits it)
            raise RuntimeError(f"the recording's writer failed (exit {code}): {self.path.name} is incomplete")


def _read_exactly(stream, n: int) -> bytes | None:
    data = stream.read(n)
    return data if len(data) == n else None


def yield_the_cpus() -> None:
    """The writer takes the CPUs only when the loops leave them idle: SCHED_IDLE (its threads,
    rerun-sdk's included, inherit it), else the lowest nice. With the writers on the normal
    scheduler, a 2 ms run missed 176 cycles in 15 000 (*measured*, docs/timing.md)."""
    try:
        os.sched_setscheduler(0, os.SCHED_IDLE, os.sched_param(0))
    except (OSError, AttributeError):
        try:
            os.nice(19)
        except OSError:
            pass


def main() -> int:
    yield_the_cpus()
    try:
        return replay_calls(sys.stdin.buffer)
    except (OSError, RuntimeError) as err:          # a full disk, a viewer that cannot be reached
        print(f"error: recording writer: {err}", file=sys.stderr, flush=True)
        return 1


def replay_calls(stream) -> int:
    """The client's calls, one message each, on a ``RunRecorder``; closed at the end of input."""
    from exohil.record.recorder import RunRecorder
    recorder = None
    while (header := _read_exactly(stream, _HEADER.size)) is not None:
        body = _read_exactly(stream, _HEADER.unpack(header)[0])
        if body is None:
            break
        name, args, kwargs = pickle.loads(body)
        if name == "__init__":
            if kwargs.pop("run_blueprint"):
                from exohil.record.blueprint import run_blueprint
                kwargs["blueprint"] = run_blueprint()
            recorder = RunRecorder(*args, wall_time=kwargs.pop("wall_time"), **kwargs)
        else:
            getattr(recorder, name)(*args, **kwargs)
    if recorder is not None:
        recorder.close()
    return 0


if __name__ == "__main__":
    sys.exit(main())
