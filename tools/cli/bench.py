"""``exohil bench``: cost of one controller step (and of the plant), medians of repeated runs."""
from __future__ import annotations

import statistics
import time
from pathlib import Path

from exohil.bus.embedded import DEFAULT_TRANSPORT, TRANSPORTS
from exohil.design.gains_builder import compute_gains
from exohil.firmware.arith.native import has_compiler
from exohil.firmware.observer_mpc import ANGLE
from exohil.firmware.registry import COMPARED, FIXED_POINT
from exohil.tools.rig.closed_loop import build_plant, build_reference, make_controller
from exohil.tools.bench.numpy_law import NumpyObserverMpc
from exohil.tools.rig.errors import UserError
from exohil.tools.studies.experiments import fixed_refusal
from exohil.tools.cli.options import add_json_option, add_scenario_option, write_json
from exohil.scenario.loader import load_scenario


FIRMWARE_SIGNALS = 22      # what firmware/node.py records per cycle for an ESO controller


def add_subparser(sub) -> None:
    p = sub.add_parser("bench", help="median µs per controller step: float64 vs fixed point, scalar vs numpy")
    add_scenario_option(p)
    p.add_argument("--repeats", type=int, default=7, help="timed repeats of 500 steps each (default 7)")
    p.add_argument("--sweep-draws", type=int, default=48, metavar="N",
                   help="draws of the sweep timed on 1 and 2 workers (default 48; 0: leave it out)")
    p.add_argument("--soak-cycles", type=int, default=3000, metavar="N",
                   help="a lock-step soak of N cycles: memory at start, middle and end, cycles/s over time "
                        "(default 3000; 0: leave it out)")
    p.add_argument("--lockstep-cycles", type=int, default=2000, metavar="N",
                   help="per transport of the embedded bus: the bare loop and a lock-step rehearsal of N cycles, "
                        "side by side (default 2000; 0: leave it out)")
    p.add_argument("--transport", choices=TRANSPORTS, default=DEFAULT_TRANSPORT,
                   help=f"transport of the embedded bus for the start-up and soak figures (default {DEFAULT_TRANSPORT})")
    p.add_argument("--startup-repeats", type=int, default=3, metavar="N",
                   help="rehearsals of 100 cycles timed phase by phase, in fresh processes (default 3; 0: leave it out)")
    p.add_argument("--lockstep-repeats", type=int, default=3, metavar="N",
                   help="bare loops and rehearsals per transport, alternated; medians (default 3)")
    p.add_argument("--png", metavar="FILE", help="draw the per-cycle budget of the lock-step rehearsal (PNG)")
    add_json_option(p, "the figures")
    p.set_defaults(run=run)


def time_steps(step, steps: int, repeats: int, reset=None) -> dict:
    """Median and spread of µs per call of ``step(k)`` over ``repeats`` runs of ``steps`` calls;
    ``reset()`` (untimed) before each run: a law fed one pose for thousands of steps leaves its
    range (the float one to inf and NaN, whose arithmetic is not what a controller times)."""
    runs = []
    for _ in range(repeats):
        if reset:
            reset()
        t0 = time.perf_counter()
        for k in range(steps):
            step(k)
        runs.append((time.perf_counter() - t0) / steps * 1e6)
    return {"median_us": statistics.median(runs), "min_us": min(runs), "max_us": max(runs)}


def bench(scenario, repeats: int = 7, steps: int = 500) -> dict:
    measured = (0.55, 0.25)
    rows = {}
    for name in COMPARED:
        c = make_controller(scenario, name)
        rows[name] = time_steps(lambda k: c.step(k, measured), steps, repeats, lambda: c.reset(measured))
    for name in FIXED_POINT:                        # the integer model, same controller and inputs
        if fixed_refusal(scenario, name):           # its design for this period does not fit the formats
            continue
        c = make_controller(scenario, name, arith="fixed")
        rows[f"{name} (fixed)"] = time_steps(lambda k: c.step(k, measured), steps, repeats, lambda: c.reset(measured))
    for arith in ("float", "fixed", "c"):           # the generated step alone, no conversions
        if arith == "c" and not has_compiler():     # no compiler: no C row (the others stand)
            continue
        c = make_controller(scenario, "eso_mpc", arith=arith)
        c.reset(measured)
        inputs = (c.run.to_machine(measured[0], ANGLE), c.run.to_machine(measured[1], ANGLE)) + c.rows[0]
        rows[f"eso_mpc step program ({arith})"] = time_steps(lambda k: c.run.run(inputs), steps, repeats)
    for name in ("eso_mpc_paper", "eso_mpc"):
        gains = compute_gains(name, scenario.params_for(name), scenario.run.ts_s, with_stability=False,
                              timing=scenario.drives.timing)
        c = NumpyObserverMpc(gains, scenario.leg, build_reference(scenario), scenario.run.ts_s,
                             scenario.actuators.limits_nm, scenario.run.start_blend_s)
        rows[f"{name} (numpy)"] = time_steps(lambda k: c.step(k, measured), steps, repeats, lambda: c.reset(measured))
    import tempfile
    from exohil.record.recorder import LOCKSTEP_FLUSH_EVERY, RunRecorder
    with tempfile.TemporaryDirectory() as tmp:              # batched as a lock-step firmware records
        rec = RunRecorder(f"{tmp}/bench.rrd", "bench", flush_every=LOCKSTEP_FLUSH_EVERY)
        names = [f"/signal/{i}" for i in range(FIRMWARE_SIGNALS)]
        rows[f"recording ({FIRMWARE_SIGNALS} scalars, batches of {LOCKSTEP_FLUSH_EVERY})"] = time_steps(
            lambda k: rec.scalars(k, k * 0.01, {n: 0.5 for n in names}), steps, repeats)
        rec.close()
    plant, _ = build_plant(scenario)
    rows["plant step (RK4, one Ts)"] = time_steps(
        lambda k: plant.step(0.0, 0.0, scenario.run.ts_s, scenario.run.substeps), steps // 5, repeats)
    return {"steps_per_repeat": steps, "repeats": repeats, "ts_s": scenario.run.ts_s, "rows": rows}


def run(args) -> int:
    if not 1 <= args.repeats <= 1000:
        raise UserError(f"--repeats: expected an integer in [1, 1000], got {args.repeats}")
    if not 0 <= args.sweep_draws <= 1000:
        raise UserError(f"--sweep-draws: expected an integer in [0, 1000], got {args.sweep_draws}")
    if not 0 <= args.startup_repeats <= 100:
        raise UserError(f"--startup-repeats: expected an integer in [0, 100], got {args.startup_repeats}")
    if args.lockstep_cycles and not 500 <= args.lockstep_cycles <= 1_000_000:
        raise UserError(f"--lockstep-cycles: expected 0 or an integer in [500, 1000000], got {args.lockstep_cycles}")
    if args.png and not Path(args.png).resolve().parent.is_dir():
        raise UserError(f"--png {args.png}: its directory {Path(args.png).resolve().parent} does not exist; "
                        "expected a file in an existing directory")
    if not 1 <= args.lockstep_repeats <= 50:
        raise UserError(f"--lockstep-repeats: expected an integer in [1, 50], got {args.lockstep_repeats}")
    if args.soak_cycles and not 500 <= args.soak_cycles <= 10_000_000:
        raise UserError(f"--soak-cycles: expected 0 or an integer in [500, 10000000], got {args.soak_cycles}")
    scenario = load_scenario(args.scenario)
    result = bench(scenario, args.repeats)
    ts_us = result["ts_s"] * 1e6
    print(f"µs per call, median of {args.repeats} runs (min … max); control period {ts_us:g} µs")
    for name, r in result["rows"].items():
        print(f"  {name:<36}{r['median_us']:9.2f}   ({r['min_us']:.2f} … {r['max_us']:.2f})")
    rows = result["rows"]
    for name in ("eso_mpc_paper", "eso_mpc"):
        print(f"  numpy / scalar for {name}: {rows[f'{name} (numpy)']['median_us'] / rows[name]['median_us']:.1f}×")
    for name in FIXED_POINT:
        if f"{name} (fixed)" not in rows:
            print(f"  fixed / float for {name}: not run: {fixed_refusal(scenario, name)}")
            continue
        print(f"  fixed / float for {name}: {rows[f'{name} (fixed)']['median_us'] / rows[name]['median_us']:.1f}×")
    if args.sweep_draws:
        from exohil.tools.bench.sweep import bench_sweep
        sw = result["sweep"] = bench_sweep(scenario, args.sweep_draws)
        print(f"sweep of {sw['draws']} draw{'s' if sw['draws'] != 1 else ''} ({sw['controller']}), wall time with the "
              "worker start-up: "
              + ", ".join(f"{n} worker{'s' if n != '1' else ''} {t:.1f} s ({sw['speedup'][n]:.2f}×)"
                          for n, t in sw["wall_s"].items())
              + f"; results {'identical' if sw['identical'] else 'DIFFERENT'}")
    if args.lockstep_cycles:
        print_lock_step(result, args)
    if args.startup_repeats:
        from exohil.tools.bench.startup import bench_startup
        st = result["startup"] = bench_startup(100, args.startup_repeats, transport=args.transport)
        print(f"rehearse --cycles {st['cycles']} (default scenario, embedded bus over {st['transport']}, recording on), median of "
              f"{st['repeats']}: {st['total_s']:.2f} s wall (min {st['total_min_s']:.2f} s)")
        for phase, t in st["phases_s"].items():
            print(f"  {phase:<56}{t:6.2f} s")
        print(f"  (of which the firmware waited for the plant's boot-up   {st['firmware_waited_for_the_plant_s']:6.2f} s)")
    if args.soak_cycles:
        from exohil.tools.bench.soak import bench_soak
        sk = result["soak"] = bench_soak(args.soak_cycles, transport=args.transport)
        m = sk["memory_mb"]
        print(f"soak of {sk['cycles']} lock-step cycles: {sk['cycles_per_s']:.0f} cycles/s ("
              + ", ".join(f"{r:.0f}" for r in sk["cycles_per_s_over_time"]) + " over time); resident memory of "
              f"the three processes {m['start']:.1f} / {m['middle']:.1f} / {m['end']:.1f} MB at start / middle / end; "
              f"slope {sk['slope_mb_per_1000_cycles']:.3f} MB per 1000 cycles ("
              + ", ".join(f"{k} {v:.3f}" for k, v in sk["slope_mb_per_1000_cycles_by_process"].items())
              + f"), {sk['hour_at_100hz_growth_mb']:.0f} MB over an hour at 100 Hz if it stayed linear")
    if args.json:
        write_json(args.json, result)
    if args.png and result.get("lock_step", {}).get("budget_us"):
        from exohil.tools.rig.figures import budget_figure
        ls = result["lock_step"]
        bare = ls.get(DEFAULT_TRANSPORT, {}).get("bare_loop_cycles_per_s")
        print(f"wrote {budget_figure(ls['budget_us'], 1e6 / bare if bare else None, Path(args.png))}")
    elif args.png:
        print(f"--png {args.png}: not drawn, the budget comes from the lock-step part (--lockstep-cycles 0 left it out)")
    return 0


def print_lock_step(result: dict, args) -> None:
    """The bare loop and a lock-step rehearsal per transport, side by side (alternated, the
    median of ``--lockstep-repeats`` each), the steal share, and the per-cycle budget of the
    default transport's rehearsal: µs per cycle per stage, median and p99, per process."""
    from exohil.bus.bare_loop import bare_loop
    from exohil.tools.bench.soak import bench_soak
    from exohil.tools.bench.steal import Steal
    ls = result["lock_step"] = {}
    print(f"lock-step over the embedded bus, {args.lockstep_cycles} cycles (full logging, recording on), "
          f"bare loop and rehearsal alternated, median of {args.lockstep_repeats}:")
    for transport in TRANSPORTS:
        bares, runs = [], []
        with Steal() as steal:
            for _ in range(args.lockstep_repeats):
                bares.append(bare_loop(transport, args.lockstep_cycles))
                runs.append(bench_soak(args.lockstep_cycles, transport=transport))
        bare = statistics.median(b["cycles_per_s"] for b in bares)
        rate = statistics.median(r["cycles_per_s"] for r in runs)
        ls[transport] = {"bare_loop_cycles_per_s": bare, "rehearse_cycles_per_s": rate, "ratio_to_bare_loop": rate / bare,
                         "bare_loop_runs": [b["cycles_per_s"] for b in bares],
                         "rehearse_runs": [r["cycles_per_s"] for r in runs],
                         "frames_per_cycle_bare_loop": bares[0]["frames_per_cycle"], "steal_pct": steal.pct}
        print(f"  {transport:<8} rehearse {rate:6.0f} cycles/s, bare loop {bare:6.0f} cycles/s "
              f"({bares[0]['frames_per_cycle']} frames per cycle): {rate / bare:.2f} of the bare loop"
              + ("" if steal.pct is None else f"; CPU steal {steal.pct:.1f} %"))
        if transport == DEFAULT_TRANSPORT:
            middle = sorted(runs, key=lambda r: r["cycles_per_s"])[len(runs) // 2]
            ls["budget_us"] = middle["budget_us"]
    budgets = ls.get("budget_us") or {}
    if budgets:
        print(f"  budget of the {DEFAULT_TRANSPORT} rehearsal (its median run), µs per cycle, median / p99 "
              "(a cycle: SYNC to SYNC):")
        roles = list(budgets)
        print("    " + f"{'stage':<24}" + "".join(f"{role:>22}" for role in roles))
        stages = list(dict.fromkeys(st for b in budgets.values() for st in b["stages_us"]))
        for stage in stages + ["whole cycle"]:
            cells = []
            for role in roles:
                f = budgets[role]["cycle_us"] if stage == "whole cycle" else budgets[role]["stages_us"].get(stage)
                cells.append(f"{f['median']:9.1f} / {f['p99']:8.1f}" if f else f"{'-':>20}")
            print("    " + f"{stage:<24}" + "".join(f"{c:>22}" for c in cells))
