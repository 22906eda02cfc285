"""The design rule every controller goes through, at every control period and drive timing
(docs/paper-notes.md, "The design rule"); ``exohil tune`` runs it, ``design/designs.toml``
holds its results.

1. *Horizon.* Np = round(50 ms / Ts): the paper's Np = 5 at 10 ms kept as a 50 ms prediction
   horizon, for every MPC but the paper-faithful ``eso_mpc_paper``, which keeps Np = 5 at every
   period (``ControllerSpec.horizon``). Nc = 2.
2. *Grid.* One grid per kind of controller over its main knobs, the same grid for shared knobs
   and at every period: PID / fuzzy PID the bandwidth ω_c; MPC the move weight q (R = 1, so q
   is the Q/R ratio) and, with an observer, its bandwidth ω_o.
3. *Robustness screen*, against the ±20 % family of every leg parameter, in levels:
   - MPC, by the model: the implemented loop of ``design.stability`` (plant, drive delay,
     observer, MPC memory) has ρ < 1 over the whole input-gain range β the family produces
     (``parameters_20pct``, ``tools/studies/beta_ranges.py``); else it is stable at β = 1 and its
     stable interval covers part of that range (``parameters_20pct_partial``). The other
     reading, ``--fallback tracking``: else over ±20 % inertia (``inertia_20pct``), else stable
     at β = 1 (``stable_at_nominal``), the lowest μ at each.
   - PID / fuzzy PID (no loop model), by simulation on the 23 tuning plants (nominal, every
     mass and inertia × 0.8 and × 1.2, 20 draws of ±20 % with seeds 500–519): ok on every one
     (no divergence, lost reference or chattering, ``model.metrics.classify_run``, and no joint
     more than 1 % of the cycles at its torque limit: ``tuning_plants``); else any (``any``).
4. *Choice.* At the strictest level that has one, among the candidates whose run on the
   nominal tuning plant (the default gait, 2 cycles, human-torque seed 101, encoder noise 0.01°
   seed 13; a torque-sensor controller with its sensor, seed 23) is ok, at most 1 % at the
   limit, and whose constants fit the integer model's formats (an observer + MPC controller:
   the firmware must be able to run it in fixed point): the lowest μ_hip + μ_knee there; at
   the partial level the largest share of the family's β range covered (in log β, to 1 %),
   then the lowest μ. The level is reported (``screen``). If no candidate at any level runs
   ok: one that fits the formats, then the least bad verdict (chattering before transient
   before diverged), then the least time at the limit, then the lowest μ (``admissible: false``).

The tuning seeds are never those of evaluations (human seed 7, held-out draws 1000 on).
"""
from __future__ import annotations

import dataclasses
import datetime
import itertools
import math

from exohil.design.designs import period_key
from exohil.design.gains_builder import compute_gains
from exohil.design.stability import stable_interval
from exohil.design.fixed_gains import check
from exohil.firmware.qformats import FormatError
from exohil.firmware.registry import CONTROLLERS, FIXED_POINT, uses_torque_sensor
from exohil.firmware.step_program import controller_program
from exohil.model.metrics import classify_run
from exohil.plant.mismatch import MismatchParams
from exohil.plant.sensors import SensorParams
from exohil.scenario.loader import Scenario
from exohil.tools.studies.beta_ranges import beta_ranges
from exohil.tools.rig.closed_loop import make_controller, run_closed_loop, trace_metrics
from exohil.tools.rig.task_pool import TaskPool, map_tasks


class NoDesign(ValueError):
    """The rule finds no usable candidate (one line)."""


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
INERTIAL = ("thigh_mass_kg", "shank_mass_kg", "thigh_inertia_kg_m2", "shank_inertia_kg_m2")


def tuning_scenarios(base: Scenario, torque_sensor: bool = False) -> list[Scenario]:
    """The 23 tuning plants, nominal first (with a torque sensor of its own seed for a controller
    that reads one)."""
    if torque_sensor:
        base = base.with_section(torque_sensor=dataclasses.replace(base.torque_sensor, present=True,
                                                                   seed=TUNING_SENSOR_SEED))
    s = base.with_section(
        run=dataclasses.replace(base.run, reference="gait", cycles=0),
        gait=dataclasses.replace(base.gait, cycles=2),
        human=dataclasses.replace(base.human, seed=TUNING_HUMAN_SEED),
        sensors=SensorParams(base.sensors.encoder_counts_per_rev, TUNING_NOISE_DEG, 13))
    scaled = [s.with_section(mismatch=MismatchParams(factors={k: f for k in INERTIAL}) if f != 1.0 else MismatchParams())
              for f in INERTIA_FACTORS]
    drawn = [s.with_section(mismatch=MismatchParams(percent=TRAINING_DRAW_PERCENT, seed=seed))
             for seed in TRAINING_DRAW_SEEDS]
    return scaled + drawn


def candidates(name: str) -> list[dict]:
    """The grid of step 2 for controller ``name`` (knob overrides)."""
    spec = CONTROLLERS[name]
    keys = spec.design_keys()
    if "bandwidth_rad_s" in keys:
        return [{"bandwidth_rad_s": w} for w in BANDWIDTHS_RAD_S]
    if "omega_o_rad_s" not in keys:
        return [{"q_hip": q, "q_knee": q} for q in MOVE_WEIGHTS]
    return [{"q_hip": q, "q_knee": q, "omega_o_rad_s": w}
            for q, w in itertools.product(MOVE_WEIGHTS, OBSERVER_BANDWIDTHS_RAD_S)]


def candidate_params(name: str, base: Scenario, overrides: dict):
    return CONTROLLERS[name].rule_params(base.run.ts_s, **overrides)


def stable_range(name: str, base: Scenario, overrides: dict) -> list[float] | None:
    """The β interval over which both joints' implemented loops are stable (None: unstable at β = 1)."""
    g = compute_gains(name, candidate_params(name, base, overrides), base.run.ts_s, with_stability=False,
                      timing=base.drives.timing)
    iv = [stable_interval(g, j, points=40) for j in (g.hip, g.knee)]
    if None in iv:
        return None
    return [max(a[0] for a in iv), min(a[1] for a in iv)]


def fits_fixed_point(name: str, plant: Scenario, gains) -> bool:
    """Whether the design's constants and sums fit the integer model's formats (True for a
    controller without a fixed-point form): the firmware must be able to run it either way."""
    if name not in FIXED_POINT:
        return True
    try:
        check(controller_program(gains, plant.leg, plant.run.ts_s, plant.actuators.limits_nm))
    except FormatError:
        return False
    return True


def score(name: str, plant: Scenario, overrides: dict) -> dict:
    """Verdict, μ sum (deg), time at the limit (%) and fixed-point fit of one candidate on one plant."""
    s = plant.with_params(name, candidate_params(name, plant, overrides))
    gains = (compute_gains(name, s.params_for(name), s.run.ts_s, with_stability=False, timing=s.drives.timing)
             if CONTROLLERS[name].needs_gains else None)
    m = trace_metrics(run_closed_loop(s, make_controller(s, name, gains)), s)
    return {"verdict": classify_run(m), "cost_deg": m["hip"]["mu_deg"] + m["knee"]["mu_deg"],
            "at_limit_pct": max(m[j]["at_limit_pct"] for j in ("hip", "knee")),
            "fits_fixed_point": gains is None or fits_fixed_point(name, s, gains)}


def _ok(r: dict) -> bool:
    return r["verdict"] == "ok" and r["at_limit_pct"] <= MAX_AT_LIMIT_PCT and r.get("fits_fixed_point", True)


def _covers(iv, lo_hi) -> bool:
    return bool(iv) and iv[0] <= lo_hi[0] and iv[1] >= lo_hi[1]


def coverage(iv, lo_hi) -> float:
    """The share of the β range ``lo_hi`` (in log β) inside the stable interval ``iv``."""
    if not iv:
        return 0.0
    inside = math.log(min(iv[1], lo_hi[1])) - math.log(max(iv[0], lo_hi[0]))
    return max(0.0, inside) / math.log(lo_hi[1] / lo_hi[0])


#: how bad a verdict is, for the rule's last fallback (lower is better)
SEVERITY = {"ok": 0, "chattering": 1, "transient": 2, "diverged": 3}


#: where the rule goes when no candidate covers the family and runs ok (``exohil tune --fallback``)
FALLBACKS = ("coverage", "tracking")


def screen_mpc(name: str, base: Scenario, grid: list[dict], pool,
               fallback: str = "coverage") -> tuple[list[tuple[str, list[int]]], list]:
    """Step 3 for an MPC: the screen levels, strictest first, each with the indices of the
    candidates that pass it, and every candidate's stable β interval. Below the full cover of
    the family: ``coverage``, every candidate stable at β = 1 (ranked by how much of the family
    it covers); ``tracking``, those covering ±20 % inertia, then every stable one (ranked by μ)."""
    ivs = map_tasks(stable_range, [(name, base, c) for c in grid], pool)
    ranges = beta_ranges(base)
    stable = [i for i, iv in enumerate(ivs) if iv]
    levels = [("parameters_20pct", [i for i, iv in enumerate(ivs) if _covers(iv, ranges["parameters_20pct"])])]
    if fallback == "coverage":
        levels.append(("parameters_20pct_partial", stable))
    else:
        levels += [("inertia_20pct", [i for i, iv in enumerate(ivs) if _covers(iv, ranges["inertia_20pct"])]),
                   ("stable_at_nominal", stable)]
    if not levels[-1][1]:
        raise NoDesign(f"{name}: no candidate of the grid is stable at β = 1 at {period_key(base.run.ts_s, base.drives.rpdo_apply)} "
                       f"(Np = {CONTROLLERS[name].rule_params(base.run.ts_s).horizon_np}); no design")
    return levels, ivs


def screen_pid(name: str, plants: list[Scenario], grid: list[dict], pool, progress=None) -> tuple[list[tuple[str, list[int]]], list]:
    """Step 3 for a PID: the candidates ok on every tuning plant, then every candidate; and
    the number of plants each fails on."""
    runs = map_tasks(score, [(name, p, c) for c in grid for p in plants], pool, progress=progress)
    failed = [sum(not _ok(r) for r in runs[i * len(plants):(i + 1) * len(plants)]) for i in range(len(grid))]
    return [("tuning_plants", [i for i, f in enumerate(failed) if f == 0]), ("any", list(range(len(grid))))], failed


def design_rule(name: str, base: Scenario, pool: TaskPool | None = None, progress=None,
                fallback: str = "coverage") -> dict:
    """The design of ``name`` for ``base``'s Ts and drive timing by steps 1–4: ``design`` (the
    knobs to store), ``screen`` (the strictest robustness level with a candidate that runs ok
    on the nominal tuning plant), ``admissible`` (whether any level has one), the chosen run's
    ``nominal`` score and every candidate's record."""
    spec = CONTROLLERS[name]
    plants = tuning_scenarios(base, uses_torque_sensor(spec.rule_params(base.run.ts_s)))
    grid = candidates(name)
    family = beta_ranges(base)["parameters_20pct"]
    if spec.needs_gains:
        levels, evidence = screen_mpc(name, base, grid, pool, fallback)
    else:
        levels, evidence = screen_pid(name, plants, grid, pool, progress)
    scored: dict[int, dict] = {}
    pick = level = None
    for label, passed in levels:
        new = [i for i in passed if i not in scored]
        scored.update(zip(new, map_tasks(score, [(name, plants[0], grid[i]) for i in new], pool)))
        ok = [i for i in passed if _ok(scored[i])]
        if ok:
            # full cover: the best tracking; partial: the most of the family covered, then tracking
            rank = ((lambda i: scored[i]["cost_deg"]) if label != "parameters_20pct_partial" else
                    (lambda i: (-round(coverage(evidence[i], family), 2), scored[i]["cost_deg"])))
            pick, level = min(ok, key=rank), label
            break
    admissible = pick is not None
    if not admissible:          # nothing runs ok anywhere: the least bad verdict, then the least time at the limit
        pick = min(scored, key=lambda i: (not scored[i].get("fits_fixed_point", True), SEVERITY[scored[i]["verdict"]],
                                          scored[i]["at_limit_pct"] > MAX_AT_LIMIT_PCT, scored[i]["cost_deg"]))
        level = "none"
    p = candidate_params(name, base, grid[pick])
    design = {k: getattr(p, k) for k in spec.design_keys()}
    return {"controller": name, "period": period_key(base.run.ts_s, base.drives.rpdo_apply), "design": design,
            "screen": level, "admissible": admissible, "nominal": scored[pick],
            "screened": {label: len(passed) for label, passed in levels}, "grid": len(grid),
            "stable_beta_interval": (evidence[pick] if spec.needs_gains else None),
            "family_beta": list(family),
            "candidates": [{"params": c, ("stable_beta_interval" if spec.needs_gains else "failed_plants"): e,
                            "nominal": scored.get(i)} for i, (c, e) in enumerate(zip(grid, evidence))]}


def source_line(result: dict, scenario_source: str) -> str:
    """How a stored design was made, for the designs table."""
    day = datetime.date.today().isoformat()
    return (f"exohil tune on {scenario_source}, {day}: screen {result['screen']}, "
            f"{'admissible' if result['admissible'] else 'NOT admissible'}, nominal mu sum "
            f"{result['nominal']['cost_deg']:.4f} deg")
