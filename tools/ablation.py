"""``python -m exohil.tools.ablation``: the paper's ambiguities measured one option at a time.

Starting from the paper's literal ESO-MPC (tuned weights), each row changes one reading or
adds one improvement; every row runs the default scenario (and the same with 0.01° encoder
noise) and reports μ, the verdicts and ρ of the implemented loop and of eq. (22). Prints a
Markdown table (used in docs/paper-notes.md).
"""
from __future__ import annotations

import argparse

import dataclasses
import sys

from exohil.design.gains_builder import compute_gains
from exohil.firmware.registry import CONTROLLERS
from exohil.tools.experiments import run_one, with_noise
from exohil.scenario.loader import load_scenario
from exohil.tools.output import add_scenario_option, run_script

PAPER = CONTROLLERS["eso_mpc_paper"].default_params()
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
    params = dataclasses.replace(PAPER, **changes)
    s = scenario.with_section(controller=dataclasses.replace(scenario.controller, name="eso_mpc_paper",
                                                             params={"eso_mpc_paper": params}))
    clean, noisy = run_one(s, "eso_mpc_paper"), run_one(with_noise(s), "eso_mpc_paper")
    st = compute_gains("eso_mpc_paper", params, s.run.ts_s, timing=s.drives.timing).stability
    return {"hip": clean["hip"]["mu_deg"], "knee": clean["knee"]["mu_deg"], "verdict": clean["verdict"],
            "noisy": noisy["verdict"], "rho": st["hip"]["rho_implemented"], "rho22": st["hip"]["rho_eq22"]}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m exohil.tools.ablation", description=__doc__.splitlines()[0])
    add_scenario_option(ap)
    scenario = load_scenario(ap.parse_args(argv).scenario)
    print(f"Weights q = {PAPER.q_hip:g}, ω_o = {PAPER.omega_o_rad_s:g} rad/s unless the row says otherwise.\n")
    print("| variant | μ hip (°) | μ knee (°) | verdict | with 0.01° noise | ρ implemented | ρ eq. (22) |")
    print("|---|---|---|---|---|---|---|")
    for label, changes in ROWS:
        r = row(scenario, changes)
        print(f"| {label} | {r['hip']:.4f} | {r['knee']:.4f} | {r['verdict']} | {r['noisy']} | "
              f"{r['rho']:.4f} | {r['rho22']:.4f} |")
    return 0


if __name__ == "__main__":
    sys.exit(run_script(main))
