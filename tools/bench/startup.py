"""The start-up figure of ``exohil bench``: wall time of ``exohil rehearse --cycles N`` as a user
runs it (a fresh interpreter, the embedded bus), split into phases from the rehearsal's
``timeline`` (``metrics.json``) and the bus log's stamps."""
from __future__ import annotations

import json
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from exohil.bus.embedded import DEFAULT_TRANSPORT
from exohil.tools.rig.errors import RunError
from exohil.tools.rig.run_phases import PHASES as RUN_PHASES

#: the run's phases (tools/rig/run_phases.py) and the exit after them, measured from outside
PHASES = RUN_PHASES + (("exit", "overview_written", "process_ended"),)


def one_rehearsal(cycles: int, transport: str = DEFAULT_TRANSPORT) -> dict:
    """Marks (wall s) of one ``exohil rehearse --cycles`` run in a fresh process."""
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "run"
        started = time.time()
        done = subprocess.run([sys.executable, "-m", "exohil", "rehearse", "--cycles", str(cycles), "--out", str(out),
                               "--bus-transport", transport],
                              capture_output=True, text=True, timeout=300)
        ended = time.time()
        if done.returncode != 0:
            raise RunError(f"bench: the rehearsal failed: {done.stderr.strip().splitlines()[-1:]}")
        metrics = json.loads((out / "metrics.json").read_text())
        firmware = json.loads((out / "firmware.json").read_text())
    marks = {**metrics["timeline"], "process_started": started, "process_ended": ended}   # the bench's clock
    marks["plant_wait_s"] = firmware.get("boot_ms", {}).get("wait_for_boot_up", float("nan")) / 1000
    return marks


def bench_startup(cycles: int = 100, repeats: int = 3, transport: str = DEFAULT_TRANSPORT) -> dict:
    """Median seconds of each phase and of the whole run over ``repeats`` rehearsals."""
    runs = [one_rehearsal(cycles, transport) for _ in range(repeats)]
    phases = {name: statistics.median(r[b] - r[a] for r in runs) for name, a, b in PHASES}
    return {"cycles": cycles, "repeats": repeats, "transport": transport, "phases_s": phases,
            "firmware_waited_for_the_plant_s": statistics.median(r["plant_wait_s"] for r in runs),
            "total_s": statistics.median(r["process_ended"] - r["process_started"] for r in runs),
            "total_min_s": min(r["process_ended"] - r["process_started"] for r in runs)}
