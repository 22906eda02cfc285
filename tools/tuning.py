"""The tuning procedure every compared controller goes through (docs/paper-notes.md, "Tuning").

1. Tuning runs use a scenario of their own: the default gait, 2 cycles, with a human-torque
   seed (101) and encoder noise (0.01°, seed 13) that the evaluation (seed 7, no noise) does not
   use; on 23 plants: nominal, every mass and inertia × 0.8 and × 1.2, and 20 draws of every
   leg parameter in ±20 % with seeds 500–519 (``exohil sweep`` evaluates on seeds 1000 on).
2. One grid per controller over its main knobs, the same grid for shared knobs:
   PID/fuzzy PID: bandwidth ω_c; MPC: the move weight q (R = 1, so q is the Q/R ratio); and,
   for observer-based MPC, the observer bandwidth ω_o.
3. A candidate is admissible only if on all three plants it is neither unstable nor chattering
   (``model.metrics.classify_run``) and no joint spends more than 1 % of the cycles at its
   torque limit; for MPC candidates also the implemented loop must have ρ < 1 over the
   input-gain range β of ±20 % inertia (``design.stability``). (Over the far wider range that
   ±20 % draws of every parameter produce, β in about [0.34, 3.1], only designs with ω_o of a
   few rad/s are stable, at a large loss of tracking; the random training plants stand in.)
4. The admissible candidate with the lowest mean (μ_hip + μ_knee) over the 23 plants wins.
   If no candidate is admissible, the best one whose only fault is chattering is taken and the
   result says so (``best_admissible: false``): the controller cannot meet the constraints.
"""
from __future__ import annotations

import dataclasses
import itertools
import math
import os
from concurrent.futures import ProcessPoolExecutor

from exohil.design.gains_builder import compute_gains
from exohil.design.stability import worst_rho
from exohil.tools.beta_ranges import beta_ranges
from exohil.firmware.registry import CONTROLLERS
from exohil.model.metrics import classify_run
from exohil.plant.mismatch import MismatchParams
from exohil.plant.sensors import SensorParams
from exohil.tools.closed_loop import make_controller, run_closed_loop, trace_metrics
from exohil.scenario.loader import Scenario

def _log_grid(lo: float, hi: float, per_decade: int) -> tuple[float, ...]:
    n = int(round(math.log10(hi / lo) * per_decade))
    return tuple(float(f"{lo * 10 ** (i / per_decade):.3g}") for i in range(n + 1))


BANDWIDTHS_RAD_S = _log_grid(4.0, 40.0, 10)            # 4 … 40 rad/s, 10 per decade
MOVE_WEIGHTS = _log_grid(1e-5, 1e-2, 4)                # 1e-5 … 1e-2, 4 per decade
OBSERVER_BANDWIDTHS_RAD_S = _log_grid(5.0, 100.0, 6)   # 5 … 100 rad/s, 6 per decade
INERTIA_FACTORS = (1.0, 0.8, 1.2)
TRAINING_DRAW_SEEDS = tuple(range(500, 520))
TRAINING_DRAW_PERCENT = 20.0
TUNING_HUMAN_SEED = 101
TUNING_NOISE_DEG = 0.01
MAX_AT_LIMIT_PCT = 1.0
INERTIAL = ("thigh_mass_kg", "shank_mass_kg", "thigh_inertia_kg_m2", "shank_inertia_kg_m2")


def tuning_scenarios(base: Scenario) -> list[Scenario]:
    """The 23 plants of step 1."""
    s = base.with_section(
        run=dataclasses.replace(base.run, reference="gait"),
        gait=dataclasses.replace(base.gait, cycles=2),
        human=dataclasses.replace(base.human, seed=TUNING_HUMAN_SEED),
        sensors=SensorParams(base.sensors.encoder_counts_per_rev, TUNING_NOISE_DEG, 13))
    scaled = [s.with_section(mismatch=MismatchParams(factors={k: f for k in INERTIAL}) if f != 1.0 else MismatchParams())
              for f in INERTIA_FACTORS]
    drawn = [s.with_section(mismatch=MismatchParams(percent=TRAINING_DRAW_PERCENT, seed=seed))
             for seed in TRAINING_DRAW_SEEDS]
    return scaled + drawn


def candidates(name: str):
    """Parameter overrides of step 2 for controller ``name``."""
    spec = CONTROLLERS[name]
    base = spec.default_params()
    if spec.params_cls.__name__ == "PidParams":
        return [{"bandwidth_rad_s": w} for w in BANDWIDTHS_RAD_S]
    if base.observer == "fd":
        return [{"q_hip": q, "q_knee": q} for q in MOVE_WEIGHTS]
    return [{"q_hip": q, "q_knee": q, "omega_o_rad_s": w}
            for q, w in itertools.product(MOVE_WEIGHTS, OBSERVER_BANDWIDTHS_RAD_S)]


def evaluate(name: str, overrides: dict, plants: list[Scenario]) -> dict:
    """Cost, verdicts and admissibility of one candidate (steps 3 and 4)."""
    params = dataclasses.replace(CONTROLLERS[name].default_params(), **overrides)
    result = {"params": overrides, "admissible": False, "reason": "", "cost_deg": float("inf"),
              "verdicts": []}
    gains = None
    if CONTROLLERS[name].needs_gains:
        gains = compute_gains(name, params, plants[0].run.ts_s, beta_ranges=beta_ranges(plants[0]),
                              timing=plants[0].drives.timing)
        worst = worst_rho(gains.stability, "inertia_20pct")
        result["rho_worst"] = worst
        if worst >= 1.0:
            return {**result, "reason": f"rho {worst:.3f} >= 1 over the beta range"}
    costs, reasons = [], []
    for plant in plants:
        s = plant.with_section(controller=dataclasses.replace(plant.controller, name=name,
                                                              params={name: params}))
        m = trace_metrics(run_closed_loop(s, make_controller(s, name, gains)), s)
        verdict = classify_run(m)
        at_limit = max(m[j]["at_limit_pct"] for j in m)
        result["verdicts"].append(verdict)
        if verdict == "unstable":
            return {**result, "reason": "unstable"}
        if verdict != "ok":
            reasons.append(verdict)
        if at_limit > MAX_AT_LIMIT_PCT:
            reasons.append(f"{at_limit:.1f} % of cycles at the limit")
        costs.append(m["hip"]["mu_deg"] + m["knee"]["mu_deg"])
    return {**result, "admissible": not reasons, "reason": ", ".join(dict.fromkeys(reasons)),
            "cost_deg": sum(costs) / len(costs)}


def tune(name: str, base: Scenario, progress=None) -> dict:
    """All candidates of ``name`` evaluated; ``best`` is the winner's overrides (or None)."""
    plants = tuning_scenarios(base)
    grid = candidates(name)
    results = []
    with ProcessPoolExecutor(max_workers=os.cpu_count() or 1) as pool:
        for i, result in enumerate(pool.map(evaluate, itertools.repeat(name), grid, itertools.repeat(plants))):
            results.append(result)
            if progress:
                progress(i + 1, len(grid))
    admissible = [r for r in results if r["admissible"]]
    fallback = [r for r in results if r["reason"] == "chattering"]
    pool_ = admissible or fallback
    best = min(pool_, key=lambda r: r["cost_deg"]) if pool_ else None
    return {"controller": name, "best": best["params"] if best else None,
            "best_cost_deg": best["cost_deg"] if best else None, "best_admissible": bool(admissible),
            "candidates": results}
