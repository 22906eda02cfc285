"""The tuning procedure every compared controller goes through (docs/paper-notes.md, "Tuning").

1. Tuning runs use a scenario of their own: the default gait, 2 cycles, with a human-torque
   seed (101) and encoder noise (0.01°, seed 13) that the evaluation (seed 7, no noise) does not
   use; on 23 plants: nominal, every mass and inertia × 0.8 and × 1.2, and 20 draws of every
   leg parameter in ±20 % with seeds 500–519 (``exohil sweep`` evaluates on seeds 1000 on). A
   controller that reads the torque sensor tunes with one (its documented defaults, seed 23).
2. One grid per controller over its main knobs, the same grid for shared knobs:
   PID/fuzzy PID: bandwidth ω_c; MPC: the move weight q (R = 1, so q is the Q/R ratio); and,
   for observer-based MPC, the observer bandwidth ω_o.
3. A candidate is admissible only if on every plant it neither diverges, loses the reference for a while (transient) nor chatters
   (``model.metrics.classify_run``) and no joint spends more than 1 % of the cycles at its
   torque limit; for MPC candidates also the implemented loop must have ρ < 1 over the
   input-gain range β of ±20 % inertia (``design.stability``). (Over the far wider range that
   ±20 % of every parameter produces, β in about [0.34, 3.1] over random draws and [0.27, 4.4]
   at the box's corners, only designs with ω_o of a few rad/s are stable at 10 ms, at a large
   loss of tracking; the two corner plants and the random ones stand in, in simulation.)
4. Every admissible candidate also runs on two stress plants: the corners of the ±20 % box of
   every leg parameter where the input gain β is smallest and largest
   (``tools.beta_ranges.beta_extremes``; β from 0.27 to 4.4 on the default leg, wider than any
   random draw). The admissible candidate that diverges or loses the reference on the fewest
   corners wins, and among those the lowest mean (μ_hip + μ_knee) over the 23 plants
   (``cheapest`` reports the lowest cost regardless of the corners).
5. If no candidate is admissible, the one with ρ < 1 that fails (diverges or loses the
   reference) on the fewest plants is taken, then the one with the fewest kinds of fault
   (chattering, time at the limit), then the cheapest; the result says so
   (``best_admissible: false``, ``best_failed_plants``, ``best_reason``): the controller
   cannot meet the constraints.
"""
from __future__ import annotations

import dataclasses
import itertools
import math

from exohil.design.gains_builder import compute_gains
from exohil.design.stability import worst_rho
from exohil.tools.beta_ranges import beta_extremes, beta_ranges
from exohil.firmware.registry import CONTROLLERS, uses_torque_sensor
from exohil.model.metrics import classify_run
from exohil.plant.mismatch import MismatchParams
from exohil.plant.sensors import SensorParams
from exohil.tools.closed_loop import make_controller, run_closed_loop, trace_metrics
from exohil.scenario.loader import Scenario
from exohil.tools.task_pool import TaskPool, map_tasks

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
TUNING_SENSOR_SEED = 23
MAX_AT_LIMIT_PCT = 1.0
FAILED = ("diverged", "transient")      # verdicts of a plant the candidate failed on
INERTIAL = ("thigh_mass_kg", "shank_mass_kg", "thigh_inertia_kg_m2", "shank_inertia_kg_m2")


def tuning_scenarios(base: Scenario, torque_sensor: bool = False) -> list[Scenario]:
    """The 23 plants of step 1 (with a torque sensor of its own seed for a controller that reads one)."""
    if torque_sensor:
        base = base.with_section(torque_sensor=dataclasses.replace(base.torque_sensor, present=True,
                                                                   seed=TUNING_SENSOR_SEED))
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


def corner_scenarios(plant: Scenario) -> list[Scenario]:
    """The stress plants of step 4: the tuning scenario ``plant`` (any of :func:`tuning_scenarios`)
    on the two corners of the ±20 % box of every leg parameter where β is smallest and largest."""
    return [plant.with_section(mismatch=MismatchParams(factors=factors))
            for _, factors in beta_extremes(plant.leg, plant.gait).values()]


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


def evaluate(name: str, overrides: dict, plants: list[Scenario], corners: list[Scenario] = ()) -> dict:
    """Cost, verdicts and admissibility of one candidate (steps 3 to 5): every plant is run;
    ``failed_plants`` counts those it diverges or loses the reference on, ``cost_deg`` is the
    mean (μ_hip + μ_knee) over the others. An admissible one also runs on the ``corners`` and
    counts the corners where it diverges or loses the reference (``corner_failures``)."""
    params = dataclasses.replace(CONTROLLERS[name].default_params(), **overrides)
    result = {"params": overrides, "admissible": False, "reason": "", "cost_deg": float("inf"),
              "verdicts": [], "failed_plants": len(plants), "corner_verdicts": [], "corner_failures": len(corners)}
    gains = None
    if CONTROLLERS[name].needs_gains:
        gains = compute_gains(name, params, plants[0].run.ts_s, beta_ranges=beta_ranges(plants[0]),
                              timing=plants[0].drives.timing)
        worst = worst_rho(gains.stability, "inertia_20pct")
        result["rho_worst"] = worst
        result["stable_beta_interval"] = gains.stability["hip"]["stable_beta_interval"]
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
        if verdict != "ok":
            reasons.append(verdict)
        if verdict in FAILED:
            continue
        if at_limit > MAX_AT_LIMIT_PCT:
            reasons.append(f"{at_limit:.1f} % of cycles at the limit")
        costs.append(m["hip"]["mu_deg"] + m["knee"]["mu_deg"])
    result["failed_plants"] = sum(v in FAILED for v in result["verdicts"])
    if not reasons:
        for plant in corners:
            s = plant.with_section(controller=dataclasses.replace(plant.controller, name=name, params={name: params}))
            result["corner_verdicts"].append(classify_run(trace_metrics(run_closed_loop(s, make_controller(s, name, gains)), s)))
        result["corner_failures"] = sum(v in FAILED for v in result["corner_verdicts"])
    return {**result, "admissible": not reasons, "reason": ", ".join(dict.fromkeys(reasons)),
            "cost_deg": sum(costs) / len(costs) if costs else float("inf")}


def tune(name: str, base: Scenario, progress=None, pool: TaskPool | None = None) -> dict:
    """All candidates of ``name`` evaluated, one task per candidate on ``pool``; ``best`` is the
    winner's overrides (or None)."""
    plants = tuning_scenarios(base, uses_torque_sensor(CONTROLLERS[name].default_params()))
    corners = corner_scenarios(plants[0])
    grid = candidates(name)
    results = map_tasks(evaluate, [(name, params, plants, corners) for params in grid], pool, progress=progress)
    admissible = [r for r in results if r["admissible"]]
    fallback = [r for r in results if not r["reason"].startswith("rho") and r["cost_deg"] < float("inf")]
    pool_ = admissible or fallback
    rank = ((lambda r: (r["corner_failures"], r["cost_deg"])) if admissible else
            (lambda r: (r["failed_plants"], len(r["reason"].split(", ")), r["cost_deg"])))
    best = min(pool_, key=rank) if pool_ else None
    cheapest = min(pool_, key=lambda r: r["cost_deg"]) if pool_ else None
    return {"controller": name, "best": best["params"] if best else None,
            "best_cost_deg": best["cost_deg"] if best else None, "best_admissible": bool(admissible),
            "best_corner_failures": best["corner_failures"] if best else None,
            "best_failed_plants": best["failed_plants"] if best else None,
            "best_reason": best["reason"] if best else None,
            "best_stable_beta_interval": best.get("stable_beta_interval") if best else None,
            "cheapest": cheapest["params"] if cheapest else None,
            "cheapest_cost_deg": cheapest["cost_deg"] if cheapest else None,
            "cheapest_corner_failures": cheapest["corner_failures"] if cheapest else None,
            "candidates": results}
