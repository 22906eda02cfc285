"""The control period under the drives' timing: ``python -m exohil.tools.timing_study [--json FILE]``.

For each Ts (2, 5, 10 ms; Np scaled to keep the 50 ms prediction horizon of Np = 5 at 10 ms,
Nc = 2) and each drive timing (``ideal``, ``next_sync``), the delay-aware ``eso_mpc`` design is
chosen by one rule from the model, not from random draws: over a grid of q × ω_o, the designs
whose implemented loop is stable (ρ < 1) over the whole input-gain range β of the ±20 %
parameter family (``tools/beta_ranges.py``), lowest μ_hip + μ_knee on the nominal plant with
0.01° encoder noise; if none covers the range, the one with the widest stable β interval. The
chosen design is then run on 20 held-out draws (seeds 1000–1019, never used for a choice).
Prints one table; the figures are in ``docs/paper-notes.md``, "Drive timing".
"""
from __future__ import annotations

import argparse
import dataclasses
import itertools
import json
import math
import sys

from exohil.design.gains_builder import compute_gains
from exohil.design.stability import stable_interval
from exohil.firmware.registry import CONTROLLERS
from exohil.model.metrics import classify_run
from exohil.plant.mismatch import MismatchParams
from exohil.tools.beta_ranges import beta_ranges
from exohil.tools.closed_loop import make_controller, run_closed_loop, trace_metrics
from exohil.tools.experiments import with_noise, with_timing
from exohil.tools.task_pool import add_pool_options, map_tasks, pool_from_args
from exohil.scenario.loader import load_scenario
from exohil.tools.errors import UserError
from exohil.tools.output import add_scenario_option, run_script

PERIODS_S = (0.002, 0.005, 0.01)
HORIZON_S = 0.05
MOVE_WEIGHTS = (1e-4, 3.16e-4, 1e-3, 3.16e-3)
OBSERVER_BANDWIDTHS_RAD_S = (5.0, 8.0, 10.8, 15.8)
HELD_OUT_SEEDS = tuple(range(1000, 1020))
NAME = "eso_mpc"


def scenario_for(base, ts_s: float, mode: str, q: float, omega: float):
    p = dataclasses.replace(CONTROLLERS[NAME].default_params(), horizon_np=round(HORIZON_S / ts_s),
                            q_hip=q, q_knee=q, omega_o_rad_s=omega)
    s = with_timing(base, mode).with_section(run=dataclasses.replace(base.run, ts_s=ts_s))
    return s.with_section(controller=dataclasses.replace(s.controller, name=NAME, params={NAME: p}))


def interval(s) -> list[float] | None:
    p = s.controller.params_for(NAME)
    g = compute_gains(NAME, p, s.run.ts_s, with_stability=False, timing=s.drives.timing)
    iv = [stable_interval(g, j, points=40) for j in (g.hip, g.knee)]
    if None in iv:
        return None
    return [max(a[0] for a in iv), min(a[1] for a in iv)]


def run(s) -> dict:
    m = trace_metrics(run_closed_loop(s, make_controller(s)), s)
    return {"hip_mu_deg": m["hip"]["mu_deg"], "knee_mu_deg": m["knee"]["mu_deg"], "verdict": classify_run(m)}


def study(base, periods=PERIODS_S, modes=("ideal", "next_sync"), draws=len(HELD_OUT_SEEDS), pool=None) -> list[dict]:
    family = beta_ranges(base)["parameters_20pct"]
    rows = []
    for ts, mode in itertools.product(periods, modes):
        grid = [scenario_for(base, ts, mode, q, w) for q, w in itertools.product(MOVE_WEIGHTS,
                                                                                OBSERVER_BANDWIDTHS_RAD_S)]
        ivs = map_tasks(interval, [(g,) for g in grid], pool)
        covering = [s for s, iv in zip(grid, ivs) if iv and iv[0] <= family[0] and iv[1] >= family[1]]
        if covering:
            scores = map_tasks(run, [(with_noise(s),) for s in covering], pool)
            ok = [(r["hip_mu_deg"] + r["knee_mu_deg"], i) for i, r in enumerate(scores) if r["verdict"] == "ok"]
            chosen = covering[min(ok)[1]] if ok else covering[0]
        else:
            width = [math.log(iv[1] / iv[0]) if iv else -1.0 for iv in ivs]
            chosen = grid[max(range(len(grid)), key=width.__getitem__)]
        p = chosen.controller.params_for(NAME)
        nominal = run(with_noise(chosen))
        drawn = map_tasks(run, [(with_noise(chosen).with_section(mismatch=MismatchParams(percent=20.0, seed=seed)),)
                               for seed in HELD_OUT_SEEDS[:draws]], pool)
        rows.append({"ts_s": ts, "rpdo_apply": mode, "horizon_np": p.horizon_np, "q": p.q_hip,
                     "omega_o_rad_s": p.omega_o_rad_s, "covers_family": bool(covering),
                     "family_beta": list(family), "stable_beta_interval": interval(chosen),
                     "nominal": nominal, "diverged_draws": sum(r["verdict"] == "diverged" for r in drawn),
                     "transient_draws": sum(r["verdict"] == "transient" for r in drawn),
                     "chattering_draws": sum(r["verdict"] == "chattering" for r in drawn), "draws": len(drawn)})
        print(format_row(rows[-1]), flush=True)
    return rows


def format_row(r: dict) -> str:
    iv = r["stable_beta_interval"]
    ivs = f"[{iv[0]:.2f}, {iv[1]:.2f}]" if iv else "none"
    n = r["nominal"]
    return (f"Ts {1000 * r['ts_s']:4.0f} ms {r['rpdo_apply']:<9} Np {r['horizon_np']:>2}  q {r['q']:.3g}  "
            f"w_o {r['omega_o_rad_s']:5.1f}  beta {ivs:<14}{'' if r['covers_family'] else ' (does not cover)'}  "
            f"mu {n['hip_mu_deg']:.3f}/{n['knee_mu_deg']:.3f} deg {n['verdict']:<10}  "
            f"diverged {r['diverged_draws']}/{r['draws']}  transient {r['transient_draws']}  "
            f"chattering {r['chattering_draws']}")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m exohil.tools.timing_study", description=__doc__.splitlines()[0])
    ap.add_argument("--json", metavar="FILE", help="write the rows as JSON")
    ap.add_argument("--draws", type=int, default=len(HELD_OUT_SEEDS), help="held-out draws per row (default 20)")
    ap.add_argument("--periods-ms", default=",".join(f"{1000 * t:g}" for t in PERIODS_S), metavar="LIST",
                    help="control periods to study, ms, comma-separated (default %(default)s)")
    add_scenario_option(ap)
    add_pool_options(ap)
    args = ap.parse_args(argv)
    try:
        periods = tuple(float(x) / 1000 for x in args.periods_ms.split(","))
    except ValueError:
        raise UserError(f"--periods-ms {args.periods_ms}: expected comma-separated numbers of ms, e.g. 2,5,10") from None
    if not all(1e-4 <= t <= 0.1 for t in periods):
        raise UserError(f"--periods-ms {args.periods_ms}: expected periods from 0.1 to 100 ms")
    base = load_scenario(args.scenario)
    family = beta_ranges(base)["parameters_20pct"]
    print(f"eso_mpc, scenario {base.source}, 0.01 deg encoder noise; beta range of the ±20 % family "
          f"[{family[0]:.2f}, {family[1]:.2f}]")
    rows = study(base, periods=periods, draws=max(1, min(args.draws, len(HELD_OUT_SEEDS))), pool=pool_from_args(args))
    if args.json:
        with open(args.json, "w") as f:
            json.dump(rows, f, indent=2)
    return 0


if __name__ == "__main__":
    sys.exit(run_script(main))
