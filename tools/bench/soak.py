"""The soak figure of ``exohil bench``: one lock-step ``exohil rehearse --cycles N`` in a fresh
process (embedded bus over a given transport, recording on), the resident memory of the rehearsal and its two
children sampled while it runs, and the cycle rate over time from the bus log's SYNC stamps.
The slope (MB per 1000 cycles, over the lock-step part) extrapolates to an hour at 100 Hz."""
from __future__ import annotations

import json
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from exohil.bus.embedded import DEFAULT_TRANSPORT
from exohil.bus.recorder import SYNC_ID, read_log
from exohil.tools.rig.errors import RunError

SAMPLE_S = 0.05     # a 600-cycle soak runs about 1 s of lock-step: enough samples to fit a slope
HOUR_CYCLES_100HZ = 360_000


def rss_mb(pid: int) -> float:
    """Resident memory of a process (MB), 0 once it is gone (Linux /proc)."""
    try:
        for line in Path(f"/proc/{pid}/status").read_text().splitlines():
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) / 1024
    except (OSError, ValueError):
        pass
    return 0.0


def children(pid: int) -> dict[str, int]:
    """The rehearsal's child processes by role ("plant", "firmware"), from their command lines."""
    out = {}
    try:
        kids = [int(c) for c in Path(f"/proc/{pid}/task/{pid}/children").read_text().split()]
    except OSError:
        return out
    for kid in kids:
        try:
            cmd = Path(f"/proc/{kid}/cmdline").read_bytes().split(b"\0")
        except OSError:
            continue
        for role in ("plant", "firmware"):
            if f"exohil.{role}.main".encode() in cmd:
                out[role] = kid
    return out


def sample_memory(proc, deadline: float) -> list[tuple[float, dict[str, float]]]:
    """(wall s, {process: MB}) every ``SAMPLE_S`` until ``proc`` ends; killed at ``deadline`` (monotonic s)."""
    samples = []
    while proc.poll() is None and time.monotonic() < deadline:
        kids = children(proc.pid)
        samples.append((time.time(), {"rehearse": rss_mb(proc.pid), **{role: rss_mb(c) for role, c in kids.items()}}))
        time.sleep(SAMPLE_S)
    if proc.poll() is None:
        proc.kill()
        proc.wait()
        raise RunError("bench: the soak did not end in time")
    return samples


def run_budgets(out: Path) -> dict:
    """The per-cycle budgets of a run directory (record/stage_budget.py): firmware, plant, hub."""
    found = {}
    for role, name, key in (("firmware", "firmware.json", ("budget_us",)), ("plant", "plant.json", ("budget_us",)),
                            ("hub", "run.json", ("hub", "budget_us"))):
        try:
            doc = json.loads((out / name).read_text())
        except (OSError, ValueError):
            continue
        for k in key:
            doc = (doc or {}).get(k)
        if doc and doc.get("cycles"):
            found[role] = doc
    return found


def bench_soak(cycles: int = 3000, buckets: int = 5, recording: bool = True, transport: str = DEFAULT_TRANSPORT) -> dict:
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "run"
        started = time.time()
        with open(Path(tmp) / "stderr.txt", "w+") as err:   # a file: a pipe read only at the end could fill up
            proc = subprocess.Popen([sys.executable, "-m", "exohil", "rehearse", "--cycles", str(cycles), "--out",
                                     str(out), "--bus-transport", transport, *([] if recording else ["--no-rerun"])],
                                    stdout=subprocess.DEVNULL, stderr=err)
            samples = sample_memory(proc, time.monotonic() + 120 + cycles * 0.05)
            ended = time.time()
            err.seek(0)
            if proc.returncode != 0:
                raise RunError(f"bench: the soak failed: {err.read().strip().splitlines()[-1:]}")
        timeline = json.loads((out / "metrics.json").read_text())["timeline"]
        syncs = np.array([m.timestamp for m in read_log(out / "bus.log") if m.arbitration_id == SYNC_ID])
        budgets = run_budgets(out)
    first, last = timeline["first_sync"], timeline["last_sync"]
    running = [(t, sum(mb.values()), mb) for t, mb in samples if first <= t <= last]
    warm = [r for r in running if r[0] >= timeline.get("warm_up_done", first)]
    if len(warm) >= 3:              # the rehearsal's end-of-run imports are not the run's growth
        running = warm
    if len(running) < 3:
        raise RunError(f"bench: the soak of {cycles} cycles ran too briefly to sample; give more cycles")
    t = np.array([r[0] for r in running])
    total = np.array([r[1] for r in running])
    done = np.interp(t, syncs, np.arange(syncs.size))           # cycles done at each sample
    slope_mb_per_kcycle = float(np.polyfit(done, total, 1)[0] * 1000)
    roles = running[-1][2].keys()
    by_process = {role: float(np.polyfit(done, [r[2].get(role, 0.0) for r in running], 1)[0] * 1000) for role in roles}
    edges = np.linspace(first, last, buckets + 1)
    rates = [float(np.sum((syncs >= a) & (syncs < b)) / (b - a)) for a, b in zip(edges[:-1], edges[1:])]
    middle = running[len(running) // 2]
    memory_over_time = [float(np.interp(b, t, total)) for b in edges[1:]]        # at the end of each bucket
    return {"cycles": cycles, "recording": recording, "transport": transport, "budget_us": budgets,
            "lock_step_s": last - first,
            "start_up_s": first - started, "end_of_run_s": ended - last, "cycles_per_s": (syncs.size - 1) / (last - first),
            "cycles_per_s_over_time": rates, "memory_mb_over_time": memory_over_time,
            "memory_mb": {"start": running[0][1], "middle": middle[1], "end": running[-1][1]},
            "memory_mb_by_process_at_end": running[-1][2],
            "slope_mb_per_1000_cycles": slope_mb_per_kcycle, "slope_mb_per_1000_cycles_by_process": by_process,
            "hour_at_100hz_growth_mb": slope_mb_per_kcycle * HOUR_CYCLES_100HZ / 1000}
