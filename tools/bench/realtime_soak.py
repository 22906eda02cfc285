"""``python -m exohil.tools.bench.realtime_soak``: the real-time soak benchmark of issue 16. Real-time
rehearsals over the embedded bus (recording on, default supervisor), each with a number of busy
loops (processes spinning at the normal priority, started and ended here), printed side by side:
SYNC lateness p50/p99/p99.9/max, longest stall, overruns, missed cycles isolated and in runs,
the bus log's SYNC period error and SYNC → feedback latency, recording drops, the ending.
Also drawn: ``OUT/timing_histogram.png`` (the lateness histogram of every run).

    python -m exohil.tools.bench.realtime_soak --minutes 10 --loads 0,2
    python -m exohil.tools.bench.realtime_soak --seconds 60 --loads 0 --scenario 1khz.toml
"""
from __future__ import annotations

import argparse
import contextlib
import json
import subprocess
import sys
import time
from pathlib import Path

from exohil.bus.connect import BusConfig
from exohil.bus.node_process import DEFAULT_RT_PRIORITY, rt_priority
from exohil.scenario.loader import load_scenario
from exohil.tools.rig.errors import RunError, UserError
from exohil.tools.rig.progress import Progress
from exohil.tools.rig.options import RealTime, Recording, RehearsalOptions, RunHooks
from exohil.tools.rig.rehearsal import rehearse

BUSY_LOOP = "while True: pass"


@contextlib.contextmanager
def busy_loops(n: int):
    """``n`` processes that spin at the normal priority for as long as the block runs."""
    procs = [subprocess.Popen([sys.executable, "-c", BUSY_LOOP]) for _ in range(n)]
    try:
        yield
    finally:
        for p in procs:
            p.kill()
            p.wait(5)


def one_run(scenario_path: str | None, seconds: float, load: int, out: Path, rt: int, rerun: bool,
            keep_awake: bool = False) -> dict:
    """A real-time rehearsal of ``seconds`` under ``load`` busy loops; its figures."""
    scenario = load_scenario(scenario_path)
    cycles = max(1, int(round(seconds / scenario.run.ts_s)))
    scenario = scenario.with_cycles(cycles)
    with busy_loops(load), Progress(f"load {load}", cycles) as progress:
        try:
            rehearse(scenario, RehearsalOptions(BusConfig(None, None, None, "embedded"), out, scenario_path,
                                                realtime=RealTime(True, rt_priority=rt, keep_awake=keep_awake),
                                                recording=Recording(rerun=rerun), budget_s=120.0 + 2 * seconds),
                     RunHooks(progress=progress))
        except RunError:
            pass                                   # a safe stop is a figure of this benchmark
    doc = json.loads((out / "metrics.json").read_text())
    fw = doc.get("firmware", {})
    timing, bus = fw.get("timing") or {}, doc.get("bus", {}).get("timing") or {}
    return {"load": load, "ts_s": scenario.run.ts_s, "cycles_planned": cycles, "cycles": fw.get("cycles"),
            "ending": doc.get("ending", {}).get("kind"), "entry_faults": fw.get("entry_fault_list"),
            "lateness_us": timing.get("sync_lateness_us", {}), "longest_stall_us": timing.get("longest_stall_us"),
            "overruns": timing.get("overruns"), "misses": timing.get("misses", {}),
            "recording_dropped": timing.get("recording_dropped"), "os_policy": timing.get("os_policy"),
            "bus_period_error_us": bus.get("sync_period_error_us", {}), "bus_feedback_us": bus.get("sync_to_feedback_us", {}),
            "histogram": timing.get("lateness_histogram", {}), "out": str(out)}


def table(runs: list[dict]) -> str:
    def h(d, key):
        v = d.get(key)
        return "-" if v is None else f"{v / 1000:.2f}"
    rows = [("busy loops", lambda r: str(r["load"])), ("cycles (planned)", lambda r: f"{r['cycles']} ({r['cycles_planned']})"),
            ("ending", lambda r: r["ending"] + (f" ({', '.join(r['entry_faults'])})" if r["entry_faults"] else "")),
            ("SYNC lateness p50 ms", lambda r: h(r["lateness_us"], "p50")),
            ("SYNC lateness p99 ms", lambda r: h(r["lateness_us"], "p99")),
            ("SYNC lateness p99.9 ms", lambda r: h(r["lateness_us"], "p99.9")),
            ("SYNC lateness max ms", lambda r: h(r["lateness_us"], "max")),
            ("longest stall ms", lambda r: "-" if r["longest_stall_us"] is None else f"{r['longest_stall_us'] / 1000:.2f}"),
            ("overruns", lambda r: str(r["overruns"])),
            ("missed cycles", lambda r: str(r["misses"].get("total"))),
            ("  isolated / in runs", lambda r: f"{r['misses'].get('isolated')} / {r['misses'].get('in_runs')}"),
            ("  longest run", lambda r: str(r["misses"].get("longest_run"))),
            ("bus: SYNC period error p99.9 ms", lambda r: h(r["bus_period_error_us"], "p99.9")),
            ("bus: SYNC period error max ms", lambda r: h(r["bus_period_error_us"], "max")),
            ("bus: SYNC to feedback p50 ms", lambda r: h(r["bus_feedback_us"], "p50")),
            ("bus: SYNC to feedback p99.9 ms", lambda r: h(r["bus_feedback_us"], "p99.9")),
            ("recording dropped", lambda r: str(r["recording_dropped"]))]
    width = max(len(name) for name, _ in rows)
    lines = [f"{name:<{width}} | " + " | ".join(f"{f(r):>22}" for r in runs) for name, f in rows]
    return "\n".join(lines)


def draw(runs: list[dict], path: Path) -> None:
    from exohil.tools.rig.figures import lateness_histogram_figure
    lateness_histogram_figure({f"{r['load']} busy loops ({r['cycles']} cycles)": r["histogram"] for r in runs},
                              runs[0]["ts_s"], path)


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="python -m exohil.tools.bench.realtime_soak", description=__doc__.split("\n\n")[0])
    length = p.add_mutually_exclusive_group()
    length.add_argument("--minutes", type=float, help="length of each run (default 10)")
    length.add_argument("--seconds", type=float, help="length of each run in seconds")
    p.add_argument("--loads", default="0,2", help="busy loops per run, e.g. 0,2 (default)")
    p.add_argument("--scenario", metavar="FILE", help="scenario TOML (e.g. [run] ts_s = 0.001)")
    p.add_argument("--rt-priority", type=rt_priority, default=DEFAULT_RT_PRIORITY, metavar="N")
    p.add_argument("--no-rerun", action="store_true", help="runs without their recording")
    p.add_argument("--keep-awake", action="store_true", help="SCHED_IDLE spinners keep the CPUs from idling")
    p.add_argument("--out", default="out/realtime_soak", metavar="DIR")
    args = p.parse_args(argv)
    seconds = args.seconds if args.seconds is not None else 60.0 * (args.minutes or 10.0)
    try:
        loads = [int(x) for x in args.loads.split(",")]
        if not loads or min(loads) < 0 or max(loads) > 16:
            raise ValueError
        if not 1.0 <= seconds <= 24 * 3600:
            raise UserError(f"--minutes/--seconds: expected 1 s to 24 h, got {seconds:g} s")
    except ValueError:
        print(f"error: --loads {args.loads!r}: expected busy-loop counts 0-16 separated by commas, e.g. 0,2",
              file=sys.stderr)
        return 2
    except UserError as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    out = Path(args.out)
    runs = []
    started = time.monotonic()
    for load in loads:
        runs.append(one_run(args.scenario, seconds, load, out / f"load{load}", args.rt_priority, not args.no_rerun,
                            args.keep_awake))
    print(table(runs))
    print(f"real time: {'; '.join(runs[0]['os_policy'] or ['normal scheduler'])}; {time.monotonic() - started:.0f} s")
    draw(runs, out / "timing_histogram.png")
    (out / "realtime_soak.json").write_text(json.dumps(runs, indent=1))
    print(f"wrote {out}/realtime_soak.json, {out}/timing_histogram.png")
    return 0


if __name__ == "__main__":
    sys.exit(main())
