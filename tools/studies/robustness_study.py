"""The targets of the torque-sensor and robustness issue, side by side in one run:
``python -m exohil.tools.studies.robustness_study [--json FILE] [--draws N]``.

For each configuration (the default scenario, Ts = 2 ms under ``next_sync``; the paper's set-up
``paper_10ms.toml``, 10 ms ``ideal``; the same at 10 ms under ``next_sync``) and each controller
(``eso_mpc`` encoder only, ``mpc_ff`` without the disturbance state, ``eso_mpc_sensor`` with the
torque sensor), every one on its own design for that period (``design/designs.toml``), with
0.01° encoder noise and the sensor's documented 0.1 N·m noise:

* the nominal plant: μ hip / knee, verdict and the chattering measure;
* the stable input-gain interval β of the design (the implemented loop under that timing);
* ``draws`` held-out draws of every leg parameter in ±20 % (seeds 1000 on; the tuning uses
  500–519): diverged, transient and chattering counts and the worst μ;
* the same draws under stress (``exohil sweep --stress``: human ×2 with spasms at 0.5 Hz).

Every run is one of ``tools/studies/experiments.py`` (``run_one``), so ``exohil sweep`` gives the same
numbers row by row.
"""
from __future__ import annotations

import argparse
import itertools
import sys
from importlib import resources

from exohil.model import strict_json
from exohil.plant.mismatch import MismatchParams
from exohil.scenario.loader import load_scenario
from exohil.tools.studies.experiments import run_one, stressed, with_noise, with_timing
from exohil.tools.rig.errors import run_script
from exohil.tools.rig.progress import Progress
from exohil.tools.rig.task_pool import add_pool_options, map_tasks, pool_from_args

CONTROLLER_NAMES = ("eso_mpc", "mpc_ff", "eso_mpc_sensor")
FIRST_SEED = 1000


def configurations() -> list[tuple[str, object]]:
    paper = load_scenario(resources.files("exohil.model.scenarios").joinpath("paper_10ms.toml"))
    return [("2 ms next_sync", load_scenario()), ("10 ms ideal", paper),
            ("10 ms next_sync", with_timing(paper, "next_sync"))]


def _one(scenario, name: str) -> dict:
    r = run_one(with_noise(scenario).with_sensor_for(name), name)
    return {"verdict": r["verdict"], "hip_mu_deg": r["hip"]["mu_deg"], "knee_mu_deg": r["knee"]["mu_deg"],
            "hf_fraction": max(r["hip"]["hf_fraction"], r["knee"]["hf_fraction"]),
            "hf_rms_pct": max(r["hip"]["hf_rms_pct"], r["knee"]["hf_rms_pct"]),
            "hf_rms_nm": {j: r[j]["hf_rms_nm"] for j in ("hip", "knee")},
            "stable_beta_interval": (r.get("stability") or {}).get("hip", {}).get("stable_beta_interval")}


def summary(rows: list[dict]) -> dict:
    finite = [r for r in rows if r["verdict"] != "diverged"]
    out = {v: sum(r["verdict"] == v for r in rows) for v in ("diverged", "transient", "chattering")}
    out["chattering_by_variance_share"] = sum(r["verdict"] in ("ok", "chattering") and r["hf_fraction"] > 0.05
                                              for r in rows)           # the earlier measure, for comparison
    ripple = [r["hf_rms_pct"] for r in rows if r["verdict"] != "diverged"]
    out["hf_rms_pct_worst"] = max(ripple, default=float("nan"))
    for j in ("hip", "knee"):
        out[f"{j}_mu_worst_deg"] = max((r[f"{j}_mu_deg"] for r in finite), default=float("nan"))
    return {**out, "draws": len(rows)}


def study(draws: int, progress=None, pool=None) -> list[dict]:
    jobs = []
    for (label, s), name in itertools.product(configurations(), CONTROLLER_NAMES):
        drawn = [s.with_section(mismatch=MismatchParams(percent=20.0, seed=FIRST_SEED + i)) for i in range(draws)]
        jobs.append((label, name, [s] + drawn + [stressed(d) for d in drawn]))
    flat = [(s, name) for _, name, group in jobs for s in group]
    results = map_tasks(_one, flat, pool, progress=progress)
    rows, at = [], 0
    for label, name, group in jobs:
        chunk = results[at:at + len(group)]
        at += len(group)
        rows.append({"config": label, "controller": name, "nominal": chunk[0],
                     "draws": summary(chunk[1:1 + draws]), "stress": summary(chunk[1 + draws:])})
    return rows


def format_row(r: dict) -> str:
    n, d, st = r["nominal"], r["draws"], r["stress"]
    iv = n["stable_beta_interval"]
    beta = f"[{iv[0]:.2f}, {iv[1]:.2f}]" if iv else "none"
    return (f"{r['config']:<16}{r['controller']:<16}{n['hip_mu_deg']:>7.3f}{n['knee_mu_deg']:>7.3f} "
            f"{n['verdict']:<11}{n['hf_rms_pct']:>6.2f}{n['hf_fraction']:>7.3f} {beta:<14}"
            f"{d['diverged']:>4}{d['transient']:>4}{d['chattering']:>4}{d['chattering_by_variance_share']:>4}"
            f"{d['hf_rms_pct_worst']:>6.2f}  {d['hip_mu_worst_deg']:>6.3f}/"
            f"{d['knee_mu_worst_deg']:<6.3f}{st['diverged']:>5}{st['transient']:>4}{st['chattering']:>4}")


HEADER = (f"{'config':<16}{'controller':<16}{'mu hip':>7}{' knee':>7} {'verdict':<11}{'rip%':>6}{'hf':>7} "
          f"{'stable beta':<14}{'div':>4}{'tr':>4}{'ch':>4}{'chV':>4}{'rip%':>6}  {'worst mu h/k':<13}{'S:div':>5}{'tr':>4}"
          f"{'ch':>4}")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m exohil.tools.studies.robustness_study", description=__doc__.splitlines()[0])
    ap.add_argument("--json", metavar="FILE", help="write the rows as JSON")
    ap.add_argument("--draws", type=int, default=20, help="held-out draws per row (default 20)")
    add_pool_options(ap)
    args = ap.parse_args(argv)
    with Progress("study", unit="run") as progress:
        rows = study(max(1, args.draws), progress, pool_from_args(args))
    print("default scenario, 0.01 deg encoder noise, sensor noise 0.1 N.m; draws: seeds "
          f"{FIRST_SEED}..{FIRST_SEED + args.draws - 1} (div diverged, tr transient, ch chattering: torque ripple "
          "above 15 Hz, RMS over 5 % of the limit; chV: the earlier measure, > 5 % of the variance above 15 Hz; "
          "rip%: the nominal's / the worst draw's ripple in % of the limit); S: the same draws with human x2 and "
          "spasms")
    print(HEADER)
    for r in rows:
        print(format_row(r))
    if args.json:
        with open(args.json, "w") as f:
            f.write(strict_json.dumps({"rows": rows}))
    return 0


if __name__ == "__main__":
    sys.exit(run_script(main))
