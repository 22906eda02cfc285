"""After a rehearsal: ``overview.rrd``, what needs both processes' traces (tracking error, the
leg with its reference ghost, per-cycle bus traffic, the summary), in the run's recording, with
the default blueprint."""
from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from exohil.bus.load import frame_bits
from exohil.bus.recorder import SYNC_ID, find_log, read_log
from exohil.model.reference import build_reference
from exohil.record.blueprint import run_blueprint
from exohil.record.leg_figure import log_legs
from exohil.record.recorder import RunRecorder

OVERVIEW = "overview.rrd"


def per_cycle_traffic(log_path: Path, bitrate: int) -> tuple[np.ndarray, np.ndarray]:
    """Frames and nominal bits on the bus in each control period (between two SYNCs)."""
    frames, bits = [0], [0]
    for msg in read_log(log_path):
        if msg.arbitration_id == SYNC_ID and not msg.is_extended_id:
            frames.append(0)
            bits.append(0)
        frames[-1] += 1
        bits[-1] += frame_bits(len(msg.data))
    return np.array(frames[1:], dtype=float), np.array(bits[1:], dtype=float)


#: at most this many stick figures per run (every cycle of a 200 s run at 100 Hz; a longer soak is decimated)
STICK_FIGURES_MAX = 20_000


def write_overview(scenario, out: Path, recording_id: str, bitrate: int, summary: str) -> Path:
    path = out / OVERVIEW
    rec = RunRecorder(path, recording_id, blueprint=run_blueprint())
    ts = scenario.run.ts_s
    plant = np.load(out / "plant_trace.npz") if (out / "plant_trace.npz").exists() else None
    fw = np.load(out / "firmware_trace.npz") if (out / "firmware_trace.npz").exists() else None
    ref = build_reference(scenario)
    cycles = 1 + max([-1] + [int(t["k"].max()) for t in (plant, fw) if t is not None and len(t["k"])])
    reference = [ref.sample(k * ts)[0] for k in range(cycles)]        # joint angles (rad) per cycle
    if plant is not None:
        for k, true in zip(plant["k"], plant["true_rad"]):
            r = reference[k]
            rec.scalars(int(k), k * ts, {"/hip/error": math.degrees(r[0] - true[0]),
                                         "/knee/error": math.degrees(r[1] - true[1])})
    if fw is not None:
        leg = scenario.leg
        step = max(1, math.ceil(len(fw["k"]) / STICK_FIGURES_MAX))     # a soak: every step-th cycle
        ks, measured = fw["k"][::step], fw["measured_rad"][::step]
        finite = np.all(np.isfinite(measured), axis=1)
        ks, measured = ks[finite], measured[finite]
        log_legs(rec, ks, ks * ts, leg.thigh_length_m, leg.shank_length_m, measured, np.array([reference[k] for k in ks]))
    log = find_log(out)
    if log is not None:
        frames, bits = per_cycle_traffic(log, bitrate)
        cycles = len(plant["k"]) if plant is not None else len(frames)
        for k in range(min(cycles, len(frames))):
            rec.scalars(k, k * ts, {"/bus/frames_per_s": frames[k] / ts, "/bus/load_pct": 100 * bits[k] / ts / bitrate})
    rec.document("/summary", "```\n" + summary + "\n```")
    rec.close()
    return path
