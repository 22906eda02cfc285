"""The control period under the drives' timing: ``python -m exohil.tools.studies.timing_study [--json FILE]``.

For each Ts (2, 4, 5, 10 ms) and each drive timing (``ideal``, ``next_sync``), the ``eso_mpc``
design is made by the one design rule (``tools/studies/tuning.py``: Np for a 50 ms horizon, the
robustness screen over the ±20 % family by the model, the lowest μ on the nominal tuning plant
with 0.01° encoder noise), then run on the nominal default plant with 0.01° noise and on 20
held-out draws (seeds 1000–1019, never used for a choice). Prints one row per period and
timing; the figures are in ``docs/paper-notes.md``, "The control period".
"""
from __future__ import annotations

import argparse
import dataclasses
import itertools
import json
import sys

from exohil.model.metrics import classify_run
from exohil.plant.mismatch import MismatchParams
from exohil.scenario.loader import load_scenario
from exohil.tools.rig.closed_loop import make_controller, run_closed_loop, trace_metrics
from exohil.tools.rig.errors import UserError
from exohil.tools.studies.experiments import with_noise, with_timing
from exohil.tools.rig.errors import run_script
from exohil.tools.rig.task_pool import add_pool_options, map_tasks, pool_from_args
from exohil.tools.studies.tuning import NoDesign, candidate_params, design_rule

PERIODS_S = (0.002, 0.004, 0.005, 0.01)
HELD_OUT_SEEDS = tuple(range(1000, 1020))
NAME = "eso_mpc"
MODES = ("ideal", "next_sync")     # [drives] rpdo_apply: the paper's zero-delay torque, CiA 301 sync RPDO


def at_period(base, ts_s: float, mode: str):
    """``base`` at control period ``ts_s`` under drive timing ``mode`` (1 ms plant substeps), as
    long in simulated time as ``base`` (a ``[run] cycles`` count is converted)."""
    run = dataclasses.replace(base.run, ts_s=ts_s, substeps=max(1, round(ts_s / 0.001)), cycles=0)
    s = with_timing(base, mode).with_section(run=run)
    return s.with_cycles(max(1, round(base.run.cycles * base.run.ts_s / ts_s))) if base.run.cycles else s


def run(s) -> dict:
    m = trace_metrics(run_closed_loop(s, make_controller(s)), s)
    return {"hip_mu_deg": m["hip"]["mu_deg"], "knee_mu_deg": m["knee"]["mu_deg"], "verdict": classify_run(m),
            "hf_rms_pct": max(m[j]["hf_rms_pct"] for j in ("hip", "knee"))}


def study(base, periods=PERIODS_S, modes=MODES, draws=len(HELD_OUT_SEEDS), pool=None) -> list[dict]:
    rows = []
    for ts, mode in itertools.product(periods, modes):
        s = at_period(base, ts, mode)
        try:
            r = design_rule(NAME, s, pool)
        except NoDesign as err:
            rows.append({"ts_s": ts, "rpdo_apply": mode, "no_design": str(err)})
            print(f"Ts {1000 * ts:4g} ms {mode:<9} {err}", flush=True)
            continue
        chosen = s.with_params(NAME, candidate_params(NAME, s, r["design"]))
        nominal = run(with_noise(chosen))
        drawn = map_tasks(run, [(with_noise(chosen).with_section(mismatch=MismatchParams(percent=20.0, seed=seed)),)
                               for seed in HELD_OUT_SEEDS[:draws]], pool)
        rows.append({"ts_s": ts, "rpdo_apply": mode, **r["design"], "screen": r["screen"],
                     "family_beta": r["family_beta"], "stable_beta_interval": r["stable_beta_interval"],
                     "nominal": nominal, "diverged_draws": sum(d["verdict"] == "diverged" for d in drawn),
                     "transient_draws": sum(d["verdict"] == "transient" for d in drawn),
                     "chattering_draws": sum(d["verdict"] == "chattering" for d in drawn), "draws": len(drawn)})
        print(format_row(rows[-1]), flush=True)
    return rows


def format_row(r: dict) -> str:
    iv = r["stable_beta_interval"]
    ivs = f"[{iv[0]:.2f}, {iv[1]:.2f}]" if iv else "none"
    n = r["nominal"]
    return (f"Ts {1000 * r['ts_s']:4g} ms {r['rpdo_apply']:<9} Np {r['horizon_np']:>2}  q {r['q_hip']:.3g}  "
            f"w_o {r['omega_o_rad_s']:5.1f}  beta {ivs:<14} screen {r['screen']:<16}  "
            f"mu {n['hip_mu_deg']:.3f}/{n['knee_mu_deg']:.3f} deg {n['verdict']:<10}  "
            f"diverged {r['diverged_draws']}/{r['draws']}  transient {r['transient_draws']}  "
            f"chattering {r['chattering_draws']}")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m exohil.tools.studies.timing_study", description=__doc__.splitlines()[0])
    ap.add_argument("--json", metavar="FILE", help="write the rows as JSON")
    ap.add_argument("--draws", type=int, default=len(HELD_OUT_SEEDS), help="held-out draws per row (default 20)")
    ap.add_argument("--periods-ms", default=",".join(f"{1000 * t:g}" for t in PERIODS_S), metavar="LIST",
                    help="control periods to study, ms, comma-separated (default %(default)s)")
    ap.add_argument("--scenario", metavar="FILE", help="scenario TOML (default: the packaged default.toml)")
    ap.add_argument("--timing", default=",".join(MODES), metavar="LIST",
                    help="drive timings to study, comma-separated, of " + ", ".join(MODES) + " (default %(default)s)")
    add_pool_options(ap)
    args = ap.parse_args(argv)
    modes = tuple(args.timing.split(","))
    if not modes or not set(modes) <= set(MODES):
        raise UserError(f"--timing {args.timing}: expected a comma-separated list of {', '.join(MODES)}")
    try:
        periods = tuple(float(x) / 1000 for x in args.periods_ms.split(","))
    except ValueError:
        raise UserError(f"--periods-ms {args.periods_ms}: expected comma-separated numbers of ms, e.g. 2,5,10") from None
    if not all(1e-4 <= t <= 0.1 for t in periods):
        raise UserError(f"--periods-ms {args.periods_ms}: expected periods from 0.1 to 100 ms")
    base = load_scenario(args.scenario)
    print(f"eso_mpc by the design rule, scenario {base.source}, 0.01 deg encoder noise")
    rows = study(base, periods=periods, modes=modes, draws=max(1, min(args.draws, len(HELD_OUT_SEEDS))), pool=pool_from_args(args))
    if args.json:
        with open(args.json, "w") as f:
            json.dump(rows, f, indent=2)
    return 0


if __name__ == "__main__":
    sys.exit(run_script(main))
