"""A recording written by a process of its own, for real-time runs: the loop's process does no
rerun-sdk work at all (rerun-sdk holds the GIL for milliseconds while it converts a batch:
measured, a writer *thread* in the firmware's process delayed its SYNCs by up to 7 ms).

``RecordingClient`` has the calls of ``RunRecorder`` that the firmware and plant use. Each call
is queued (bounded, ``QUEUE_ITEMS``; a full queue drops the call and counts it in ``dropped``,
which must stay 0); a feeder thread pickles the calls and writes them to the writer's stdin
(``os.write`` releases the GIL); the writer process (``python -m exohil.record.writer_process``)
replays them on a ``RunRecorder``. ``close`` waits for the writer to finish its files.
"""
from __future__ import annotations

import os
import pickle
import queue
import struct
import subprocess
import sys
import threading
import time
from pathlib import Path

QUEUE_ITEMS = 4096             # calls waiting for the feeder thread
CLOSE_TIMEOUT_S = 60.0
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
        self._queue: queue.Queue = queue.Queue(maxsize=QUEUE_ITEMS)
        self._feeder = threading.Thread(target=self._feed, name="recording-feeder", daemon=True)
        self._feeder.start()
        self._call("__init__", str(path), recording_id, flush_every=flush_every, wall_time=wall_time,
                   live_url=live_url, run_blueprint=run_blueprint)

    def _feed(self) -> None:
        fd = self._proc.stdin.fileno()
        try:
            while (item := self._queue.get()) is not None:
                data = pickle.dumps(item, protocol=pickle.HIGHEST_PROTOCOL)
                view = memoryview(_HEADER.pack(len(data)) + data)
                while view:
                    view = view[os.write(fd, view):]
        except OSError:             # the writer died: the rest is lost, the run goes on
            pass

    def _call(self, name: str, *args, **kwargs) -> None:
        try:
            self._queue.put_nowait((name, args, kwargs))
        except queue.Full:
            self.dropped += 1

    # -- the RunRecorder calls the loops use --------------------------------------------
    def style(self, path: str, name: str, color: int | None = None) -> None:
        self._call("style", path, name, color)

    def states(self, path: str, values: list[str], colors: list[int] | None = None) -> None:
        self._call("states", path, values, colors)

    def scalars(self, k: int, t_s: float, values: dict[str, float]) -> None:
        self._call("scalars_at", k, t_s, time.time(), values)

    def state(self, k: int, t_s: float, path: str, value: str) -> None:
        # the loops call this every cycle; only a change is worth a queue item (RunRecorder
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

    def close(self) -> None:
        if self.closed:
            return
        self.closed = True
        self._queue.put(None)
        self._feeder.join(CLOSE_TIMEOUT_S)
        try:
            self._proc.stdin.close()
        except OSError:
            pass
        try:
            self._proc.wait(CLOSE_TIMEOUT_S)
        except subprocess.TimeoutExpired:
            self._proc.kill()


def _read_exactly(stream, n: int) -> bytes | None:
    data = stream.read(n)
    return data if len(data) == n else None


def main() -> int:
    from exohil.record.recorder import RunRecorder
    stream = sys.stdin.buffer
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
