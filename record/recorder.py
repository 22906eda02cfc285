"""Rerun recordings of a run: the one door to ``rerun-sdk`` (``docs/sources.md, "Rerun SDK 0.41"``).

Signals are buffered in memory and sent in batches with ``send_columns`` (every
``flush_every`` cycles and at close), never one ``log`` call per scalar per cycle; state changes
and events are rare and logged as they happen. Timelines: ``cycle`` (sequence k), ``sim_time``
(duration, s) and, in real-time runs, ``wall`` (timestamp). Every process of a run writes its own
file with the run's recording id, so the viewer shows them as one recording.

Long runs (soaks) are written in segments: every ``segment_cycles`` cycles the stream is closed
and a new one opened on ``NAME.001.rrd``, ``NAME.002.rrd``, … with the same recording id (the
viewer and ``record.reader`` merge them). rerun-sdk 0.41 keeps memory per open stream that
grows with what it has sent (measured: about 0.6 MB per 1000 cycles for the firmware's
signals, without bound; upstream rerun-io/rerun#12623); a new stream starts from zero.

Real-time runs keep rerun-sdk out of the loop's process: ``record/writer_process.py``.
"""
from __future__ import annotations

import time
from collections import defaultdict
from pathlib import Path

import numpy as np
import rerun as rr

APP_ID = "exohil"


#: cycles per recording segment of a long run (200 s at 100 Hz): bounds rerun-sdk's per-stream memory
SEGMENT_CYCLES = 20_000


def segment_files(path: Path) -> list[Path]:
    """The segments of ``path`` that exist on disk, in order."""
    files, n = [], 0
    while segment_path(Path(path), n).exists():
        files.append(segment_path(Path(path), n))
        n += 1
    return files


#: rows per batch of a lock-step run that nobody watches live: each batch costs one
#: ``send_columns`` per entity, so at 25 rows the firmware spent about a quarter of a lock-step
#: cycle recording (py-spy, docs/recording.md); a live viewer keeps the default 25
LOCKSTEP_FLUSH_EVERY = 250
LIVE_FLUSH_EVERY = 25


def lockstep_flush_every(live_url: str | None) -> int:
    """Rows per batch of a node's lock-step recording: fewer, larger batches unless a viewer
    watches it live."""
    return LIVE_FLUSH_EVERY if live_url else LOCKSTEP_FLUSH_EVERY


def segment_path(path: Path, segment: int) -> Path:
    """Segment 0 is ``path`` itself; segment n is ``NAME.nnn.rrd`` beside it."""
    return path if segment == 0 else path.with_name(f"{path.stem}.{segment:03d}{path.suffix}")


class RunRecorder:
    def __init__(self, path: str | Path, recording_id: str, blueprint=None, flush_every: int = LIVE_FLUSH_EVERY,
                 wall_time: bool = False, live_url: str | None = None, segment_cycles: int | None = SEGMENT_CYCLES):
        """``live_url``: also stream to the viewer at this gRPC URL (``rerun+http://…/proxy``)
        while the run goes on (``exohil rehearse --live``; a live stream is not segmented).
        ``segment_cycles``: start a new file every so many cycles (None: one file)."""
        self.path, self.recording_id, self.live_url = Path(path), recording_id, live_url
        self.segment, self.segment_cycles = 0, (None if live_url else segment_cycles)
        self._segment_start = None            # first cycle of the open segment
        self._open(blueprint)
        if blueprint is not None and not live_url:   # the viewer applies a blueprint file opened with the recordings,
            blueprint.save(APP_ID, str(self.path.with_suffix(".rbl")))    # not one inside one of several .rrd
        self.flush_every, self.wall_time = flush_every, wall_time
        self._rows: dict[tuple, list] = defaultdict(list)     # paths -> [(k, t, wall, *values)]
        self._pending = 0
        self._states: dict[str, str] = {}
        self.closed = False
        self.dropped = 0                    # nothing is dropped in-process (see writer_process.py)

    def _open(self, blueprint=None) -> None:
        self.rec = rr.RecordingStream(APP_ID, recording_id=self.recording_id)
        rr.set_log_time_enabled(False, recording=self.rec)
        path = str(segment_path(self.path, self.segment))
        if self.live_url:
            self.rec.set_sinks(rr.FileSink(path), rr.GrpcSink(self.live_url), default_blueprint=blueprint)
            if blueprint is not None:       # a default one is not applied over the viewer's own layout
                rr.send_blueprint(blueprint, make_active=True, make_default=True, recording=self.rec)
        else:
            self.rec.save(path, default_blueprint=blueprint)

    def _next_segment(self) -> None:
        self.rec.flush()
        self.rec.disconnect()
        self.segment += 1
        self._open()

    @property
    def files(self) -> list[Path]:
        """Every file written so far, in order."""
        return [segment_path(self.path, n) for n in range(self.segment + 1)]

    # -- set-up ------------------------------------------------------------------------
    def style(self, path: str, name: str, color: int | None = None) -> None:
        """A series' display name and colour (static)."""
        kwargs = {"names": [name]}
        if color is not None:
            kwargs["colors"] = [color]
        self.rec.log(path, rr.SeriesLines(**kwargs), static=True)

    def states(self, path: str, values: list[str], colors: list[int] | None = None) -> None:
        """The values a state lane takes, with their colours (static)."""
        kwargs = {"values": values, "labels": values}
        if colors:
            kwargs["colors"] = colors
        self.rec.log(path, rr.StateConfiguration(**kwargs), static=True)

    def document(self, path: str, text: str) -> None:
        self.rec.log(path, rr.TextDocument(text, media_type="text/markdown"), static=True)

    # -- per cycle ---------------------------------------------------------------------
    def scalars(self, k: int, t_s: float, values: dict[str, float]) -> None:
        """Buffer one cycle's scalars (path -> value): one row per call, split into columns
        only when the batch is sent."""
        self.scalars_at(k, t_s, time.time() if self.wall_time else 0.0, values)

    def scalars_at(self, k: int, t_s: float, wall: float, values: dict[str, float]) -> None:
        """``scalars`` with the wall-clock time (s) it was taken at."""
        self._rows[tuple(values)].append((k, t_s, wall, *values.values()))
        self._pending += 1
        if self._pending >= self.flush_every:
            self.flush()

    def _log(self, k: int, t_s: float, wall: float, path: str, make) -> None:
        """``make()`` builds the archetype."""
        self.rec.set_time("cycle", sequence=k)
        self.rec.set_time("sim_time", duration=t_s)
        if self.wall_time:
            self.rec.set_time("wall", timestamp=wall)
        self.rec.log(path, make())

    def state(self, k: int, t_s: float, path: str, value: str) -> None:
        """A state-timeline transition (logged only when the value changes)."""
        if self._states.get(path) == value:
            return
        self._states[path] = value
        self._log(k, t_s, time.time(), path, lambda: rr.StateChange(state=value))

    def event(self, k: int, t_s: float, text: str, level: str = "INFO", path: str = "events") -> None:
        self._log(k, t_s, time.time(), path, lambda: rr.TextLog(text, level=level))

    def static(self, path: str, archetype) -> None:
        """An archetype that holds at every time (styles: colours, radii)."""
        self.rec.log(path, archetype, static=True)

    def columns_at(self, ks, t_s, path: str, columns) -> None:
        """Component columns (``Archetype.columns(...)``) at many cycles ``ks`` (simulated
        times ``t_s``, s) in one ``send_columns``."""
        self.flush()                          # what is buffered goes first, in order
        self.rec.send_columns(path, indexes=[rr.TimeColumn("cycle", sequence=np.asarray(ks, dtype=np.int64)),
                                             rr.TimeColumn("sim_time", duration=np.asarray(t_s, dtype=float))],
                              columns=columns)

    def log_at(self, k: int, t_s: float, path: str, archetype) -> None:
        """Any archetype at one cycle (for the few things that are not scalars)."""
        self._log(k, t_s, time.time(), path, lambda: archetype)

    def histogram(self, k: int, t_s: float, path: str, upper_edges, counts) -> None:
        """A histogram as a bar chart over its bins' upper edges (only the bins from the first
        to the last non-empty one)."""
        counts = np.asarray(counts)
        idx = np.flatnonzero(counts)
        if not idx.size:
            return
        lo, hi = idx[0], idx[-1] + 1
        edges = np.asarray(upper_edges, dtype=float)[lo:hi]
        values = counts[lo:hi].astype(float)
        self._log(k, t_s, time.time(), path, lambda: rr.BarChart(values, abscissa=edges))

    # -- batches -----------------------------------------------------------------------
    def flush(self) -> None:
        """Send the buffered rows."""
        if not self._pending:
            return
        batch, self._rows, self._pending = self._rows, defaultdict(list), 0
        self._send_batch(batch)

    def _send_batch(self, batch: dict) -> None:
        if self.segment_cycles:
            first = min(rows[0][0] for rows in batch.values() if rows)
            if self._segment_start is None:
                self._segment_start = first
            elif first - self._segment_start >= self.segment_cycles:
                self._next_segment()
                self._segment_start = first
        for paths, rows in batch.items():
            if not rows:
                continue
            a = np.array(rows, dtype=float)
            indexes = [rr.TimeColumn("cycle", sequence=a[:, 0].astype(np.int64)),
                       rr.TimeColumn("sim_time", duration=a[:, 1])]
            if self.wall_time:
                indexes.append(rr.TimeColumn("wall", timestamp=a[:, 2]))
            for i, path in enumerate(paths):
                self.rec.send_columns(path, indexes=indexes, columns=rr.Scalars.columns(scalars=a[:, 3 + i]))

    def close(self) -> None:
        if self.closed:
            return
        self.flush()
        self.rec.flush()
        self.rec.disconnect()
        self.closed = True


from exohil.record.null_recorder import NullRecorder  # noqa: E402,F401 - where it was imported from

