"""``python -m exohil.tools.studies.ablation``: the paper's ambiguities measured one option at a time.

Starting from the paper's literal ESO-MPC (its design for the scenario's period), each row
changes one reading or adds one improvement; every row runs the scenario (default: the paper's
set-up, ``paper_10ms.toml``) and the same with 0.01° encoder noise, and reports μ, the verdicts
and ρ of the implemented loop and of eq. (22). Prints a Markdown table (used in
docs/paper-notes.md).
"""
from __future__ import annotations

import argparse

import dataclasses
import sys
from importlib import resources

from exohil.design.gains_builder import compute_gains
from exohil.tools.studies.experiments import run_one, with_noise
from exohil.scenario.loader import load_scenario
from exohil.tools.rig.errors import run_script

ROWS = (
    ("paper literal: Euler, predictor ESO (eq. 11), with Δd̂", {}),
    ("without the Δd̂ term of eq. (15)", dict(use_delta_d=False)),
    ("ZOH model instead of Euler", dict(discretisation="zoh")),
    ("current-estimate ESO instead of eq. (11)", dict(observer_form="current")),
    ("ZOH + current ESO", dict(discretisation="zoh", observer_form="current")),
    ("ZOH + current + full d̂ compensation", dict(discretisation="zoh", observer_form="current",
                                                 use_delta_d=False, compensate_disturbance=True)),
    ("… + gravity/Coriolis feed-forward (= eso_mpc, its own tuning aside)",
     dict(discretisation="zoh", observer_form="current", use_delta_d=False, compensate_disturbance=True,
          feedforward=True)),
    ("… + reference feed-forward (error MPC + a_ref)",
     dict(discretisation="zoh", observer_form="current", use_delta_d=False, compensate_disturbance=True,
          feedforward=True, reference_feedforward=True)),
    ("paper literal with ω_o = 60 rad/s", dict(omega_o_rad_s=60.0)),
    ("paper literal with ω_o = 150 rad/s", dict(omega_o_rad_s=150.0)),
)


def row(scenario, changes: dict) -> dict:
    params = dataclasses.replace(scenario.params_for("eso_mpc_paper"), **changes)
    s = scenario.with_section(controller=dataclasses.replace(scenario.controller, name="eso_mpc_paper",
                                                             params={"eso_mpc_paper": params}))
    clean, noisy = run_one(s, "eso_mpc_paper"), run_one(with_noise(s), "eso_mpc_paper")
    st = compute_gains("eso_mpc_paper", params, s.run.ts_s, timing=s.drives.timing).stability
    return {"hip": clean["hip"]["mu_deg"], "knee": clean["knee"]["mu_deg"], "verdict": clean["verdict"],
            "noisy": noisy["verdict"], "rho": st["hip"]["rho_implemented"], "rho22": st["hip"]["rho_eq22"]}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m exohil.tools.studies.ablation", description=__doc__.splitlines()[0])
    ap.add_argument("--scenario", metavar="FILE", help="scenario TOML (default: the paper's set-up, paper_10ms.toml)")
    args = ap.parse_args(argv)
    scenario = load_scenario(args.scenario or resources.files("exohil.model.scenarios").joinpath("paper_10ms.toml"))
    paper = scenario.params_for("eso_mpc_paper")
    print(f"Scenario {scenario.source}; weights q = {paper.q_hip:g}, ω_o = {paper.omega_o_rad_s:g} rad/s, "
          f"Np = {paper.horizon_np} unless the row says otherwise.\n")
    print("| variant | μ hip (°) | μ knee (°) | verdict | with 0.01° noise | ρ implemented | ρ eq. (22) |")
    print("|---|---|---|---|---|---|---|")
    for label, changes in ROWS:
        r = row(scenario, changes)
        print(f"| {label} | {r['hip']:.4f} | {r['knee']:.4f} | {r['verdict']} | {r['noisy']} | "
              f"{r['rho']:.4f} | {r['rho22']:.4f} |")
    return 0


if __name__ == "__main__":
    sys.exit(run_script(main))
