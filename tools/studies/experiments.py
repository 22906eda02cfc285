"""The experiments behind ``compare``, ``step`` and ``sweep``: pure functions of a scenario that
return JSON-ready dicts (the subcommands only print and write them)."""
from __future__ import annotations

import dataclasses
import itertools
import math

import numpy as np

from exohil.firmware.registry import COMPARED, CONTROLLERS, FIXED_POINT
from exohil.model.metrics import VERDICTS, classify_run
from exohil.plant.mismatch import MismatchParams
from exohil.plant.sensors import SensorParams
from exohil.tools.rig.closed_loop import make_controller, run_closed_loop, trace_metrics
from exohil.scenario.loader import Scenario, ScenarioError
from exohil.tools.studies.tuning import TUNING_NOISE_DEG
from exohil.design.gains_builder import compute_gains
from exohil.tools.studies.beta_ranges import beta_ranges
from exohil.tools.rig.task_pool import TaskPool, map_tasks

PAPER_CONTROLLERS = ("eso_mpc_paper", "eso_mpc")
BASELINES = ("pid", "fuzzy_pid", "mpc_fd", "mpc_observer")
#: controllers ``compare`` also runs as the fixed-point integer model, next to float
FIXED_ROWS = PAPER_CONTROLLERS
#: targets of the fixed-point rows: μ within this % of float, no saturation
FIXED_MU_TOLERANCE_PCT = 1.0


def fixed_row(name: str) -> str:
    return f"{name}:fixed"


def run_one(scenario: Scenario, name: str, with_trace: bool = False, arith: str = "float"):
    """Metrics, verdict and (for MPC) stability of controller ``name`` on ``scenario`` in
    arithmetic ``arith`` (and the trace, with ``with_trace``); in fixed point also the sticky
    saturation counts by signal."""
    scenario = scenario.with_sensor_for(name)
    gains = None
    if CONTROLLERS[name].needs_gains:
        gains = compute_gains(name, scenario.params_for(name), scenario.run.ts_s,
                              beta_ranges=beta_ranges(scenario), timing=scenario.drives.timing)
    controller = make_controller(scenario, name, gains, arith)
    trace = run_closed_loop(scenario, controller)
    m = trace_metrics(trace, scenario)
    out = {**m, "verdict": classify_run(m), "arith": arith}
    if scenario.torque_sensor.present:
        out["torque_sensor"] = dataclasses.asdict(scenario.torque_sensor)
    if gains is not None:
        out["stability"] = gains.stability
    if arith == "fixed":
        out["saturations"] = controller.run.saturations()
    return (out, trace) if with_trace else out


def fixed_vs_float(controllers: dict) -> dict:
    """Per fixed-point row: μ change against its float row (%), saturations, and whether both
    targets are met (μ within ``FIXED_MU_TOLERANCE_PCT`` %, zero saturations)."""
    out = {}
    for name in FIXED_ROWS:
        fx, fl = controllers.get(fixed_row(name)), controllers.get(name)
        if fx is None or fl is None:
            continue
        diff = {j: 100.0 * (fx[j]["mu_deg"] - fl[j]["mu_deg"]) / fl[j]["mu_deg"] for j in ("hip", "knee")}
        total = sum(fx["saturations"].values())
        out[name] = {"mu_change_pct": diff, "saturations": total,
                     "targets_met": total == 0 and all(abs(v) <= FIXED_MU_TOLERANCE_PCT for v in diff.values())}
    return out


def with_noise(scenario: Scenario, noise_deg: float = TUNING_NOISE_DEG) -> Scenario:
    s = scenario.sensors
    return scenario.with_section(sensors=SensorParams(s.encoder_counts_per_rev, noise_deg, s.noise_seed))


def _parallel(fn, *iterables, progress=None, offset: int = 0, total: int | None = None,
              pool: TaskPool | None = None) -> list:
    """``fn`` over the zipped iterables as tasks on ``pool`` (``tools.rig.task_pool``), results in
    order; ``progress(done, total)`` after each one finishes (``offset``: runs done before)."""
    return map_tasks(fn, zip(*iterables), pool, progress=progress, offset=offset, total=total)


def improvement_pct(controllers: dict) -> dict:
    """(μ_baseline − μ_x)/μ_baseline in % for each of the paper's ESO-MPCs x against each baseline;
    None where either run diverged (a percentage against a diverged run means nothing)."""
    out = {}
    for x in PAPER_CONTROLLERS:
        if x not in controllers:
            continue
        out[x] = {}
        for b in COMPARED:
            if b == x or b not in controllers:
                continue
            if "diverged" in (controllers[b]["verdict"], controllers[x]["verdict"]):
                out[x][b] = None
                continue
            out[x][b] = {j: 100.0 * (controllers[b][j]["mu_deg"] - controllers[x][j]["mu_deg"])
                         / controllers[b][j]["mu_deg"] for j in ("hip", "knee")}
    return out


def timing_row(name: str, mode: str) -> str:
    return f"{name}@{mode}"


def with_timing(scenario: Scenario, mode: str) -> Scenario:
    return scenario.with_section(drives=dataclasses.replace(scenario.drives, rpdo_apply=mode))


def fixed_refusal(scenario: Scenario, name: str) -> str | None:
    """Why controller ``name``'s design for this scenario cannot run as the integer model (its
    constants do not fit their Q formats), or None."""
    from exohil.design.fixed_gains import check
    from exohil.firmware.qformats import FormatError
    from exohil.firmware.step_program import controller_program
    gains = compute_gains(name, scenario.params_for(name), scenario.run.ts_s, with_stability=False,
                          timing=scenario.drives.timing)
    try:
        check(controller_program(gains, scenario.leg, scenario.run.ts_s, scenario.actuators.limits_nm))
    except FormatError as err:
        return f"its design does not fit the fixed-point formats: {err}"
    return None


def with_design(scenario: Scenario, names) -> tuple[list[str], dict]:
    """The controllers of ``names`` that have a design for the scenario's period and timing, and
    for the others the one-line reason (``design/designs.py``)."""
    have, skipped = [], {}
    for n in names:
        try:
            scenario.params_for(n)
            have.append(n)
        except ScenarioError as err:
            skipped[n] = str(err)
    return have, skipped


def compare(scenario: Scenario, names=COMPARED, progress=None, pool: TaskPool | None = None) -> tuple[dict, dict]:
    """Every controller on the same scenario and seed, plus its verdict under encoder noise;
    unless the scenario's drives already are ``ideal``, every controller also under the paper's
    zero-delay timing (rows ``name@ideal``), so the cost of the real drive timing shows; each
    on its design for that period and timing, a controller without one left out (``skipped``).
    Returns the JSON document and the traces (name -> Trace)."""
    requested = list(names)
    names, skipped = with_design(scenario, requested)
    fixed = []
    for n in (n for n in FIXED_ROWS if n in names):
        why = fixed_refusal(scenario, n)
        if why:
            skipped[fixed_row(n)] = why
        else:
            fixed.append(n)
    jobs = [(n, "float", scenario) for n in names] + [(n, "fixed", scenario) for n in fixed]
    labels = [n if a == "float" else fixed_row(n) for n, a, _ in jobs]
    if scenario.drives.rpdo_apply != "ideal":
        ideal = with_timing(scenario, "ideal")
        ideal_names, ideal_skipped = with_design(ideal, requested)
        jobs += [(n, "float", ideal) for n in ideal_names]
        labels += [timing_row(n, "ideal") for n in ideal_names]
        skipped.update({timing_row(n, "ideal"): why for n, why in ideal_skipped.items()})
    job_names, ariths, scenarios = zip(*jobs)
    total = 2 * len(jobs)
    clean_and_traces = _parallel(run_one, scenarios, job_names, itertools.repeat(True), ariths,
                                 progress=progress, total=total, pool=pool)
    clean = [c for c, _ in clean_and_traces]
    traces = {n: t for n, (_, t) in zip(labels, clean_and_traces)}
    noisy = _parallel(run_one, [with_noise(s) for s in scenarios], job_names, itertools.repeat(False), ariths,
                      progress=progress, offset=len(jobs), total=total, pool=pool)
    controllers = {}
    for label, c, n in zip(labels, clean, noisy):
        controllers[label] = {**c, "noise_check": {"noise_std_deg": TUNING_NOISE_DEG, "verdict": n["verdict"],
                                                   "hip_mu_deg": n["hip"]["mu_deg"], "knee_mu_deg": n["knee"]["mu_deg"]}}
    return ({"scenario": scenario.source, "ts_s": scenario.run.ts_s, "rpdo_apply": scenario.drives.rpdo_apply,
             "controllers": controllers, "skipped": skipped,
             "improvement_pct": improvement_pct(controllers), "fixed_vs_float": fixed_vs_float(controllers)}, traces)


def step_response(t_s: np.ndarray, y_deg: np.ndarray, start_deg: float, target_deg: float, step_time_s: float,
                  band_pct: float = 2.0, terminal_window_s: float = 0.5) -> dict:
    """Rise time (10 → 90 %), overshoot (% of the step), settling time into ±``band_pct`` % of the
    step (s after the step) and terminal error (mean |e| over the last ``terminal_window_s``, deg)."""
    after = t_s >= step_time_s
    t, y = t_s[after] - step_time_s, y_deg[after]
    size = target_deg - start_deg
    frac = (y - start_deg) / size
    def first(cond):
        idx = np.flatnonzero(cond)
        return float(t[idx[0]]) if idx.size else math.nan
    rise = first(frac >= 0.9) - first(frac >= 0.1)
    overshoot = max(0.0, float(np.max(frac) - 1.0) * 100.0)
    outside = np.flatnonzero(np.abs(y - target_deg) > abs(size) * band_pct / 100.0)
    if not outside.size:
        settling = 0.0
    elif outside[-1] + 1 < t.size:
        settling = float(t[outside[-1] + 1])
    else:
        settling = math.nan          # never settled within the run
    window = t >= t[-1] - terminal_window_s
    return {"rise_time_s": rise, "overshoot_pct": overshoot, "settling_time_s": settling,
            "terminal_error_deg": float(np.mean(np.abs(y[window] - target_deg)))}


def _step_one(scenario: Scenario, name: str) -> dict:
    _, trace = run_one(scenario, name, with_trace=True)
    p = scenario.step
    result = step_response(trace.t_s, np.degrees(trace.true_rad[:, 0]), p.hip_from_deg, p.hip_to_deg, p.step_time_s)
    result["max_abs_torque_nm"] = float(np.max(np.abs(trace.applied_nm[:, 0])))
    return result, trace


#: the reference shaping ``step`` gives every controller alike: the step prefilter of eso_mpc's design
SAME_SHAPING_S = CONTROLLERS["eso_mpc"].defaults["prefilter_s"]


def same_shaping_row(name: str) -> str:
    return f"{name}:shaped"


def without_prefilter(scenario: Scenario, name: str) -> Scenario:
    """Controller ``name`` with its own step prefilter off (the controllers that have one)."""
    params = scenario.params_for(name)
    if not hasattr(params, "prefilter_s"):
        return scenario
    return scenario.with_section(controller=dataclasses.replace(
        scenario.controller, params={**scenario.controller.params, name: dataclasses.replace(params, prefilter_s=0.0)}))


def step_test(scenario: Scenario, names=COMPARED, progress=None, pool: TaskPool | None = None) -> tuple[dict, dict]:
    """The Fig. 4 test: hip 5° → 37°, every controller, same scenario and seed; twice: each
    controller as designed (``eso_mpc`` shapes the step by its own prefilter, the others see the
    true step), and every controller on the same reference, the step shaped by a minimum-jerk
    transition of ``SAME_SHAPING_S`` with every controller's own prefilter off (rows
    ``name:shaped``). Returns the JSON document and the traces."""
    s = scenario.with_section(run=dataclasses.replace(scenario.run, reference="step"))
    shaped = s.with_section(step=dataclasses.replace(s.step, shaping_s=SAME_SHAPING_S))
    names = list(names)
    jobs = [(s.with_sensor_for(n), n, n) for n in names]
    jobs += [(without_prefilter(shaped, n).with_sensor_for(n), n, same_shaping_row(n)) for n in names]
    results = _parallel(_step_one, [j[0] for j in jobs], [j[1] for j in jobs], progress=progress, pool=pool)
    return ({"scenario": scenario.source, "step": dataclasses.asdict(s.step), "same_shaping_s": SAME_SHAPING_S,
             "controllers": {label: r for (_, _, label), (r, _) in zip(jobs, results)}},
            {label: t for (_, _, label), (_, t) in zip(jobs, results)})


STRESS_HUMAN_SCALE = 2.0        # sweep --stress: the human torques doubled …
STRESS_SPASM_RATE_HZ = 0.5      # … with spasm pulses at this mean rate (plant/human.py)


def stressed(scenario: Scenario) -> Scenario:
    """The scenario under saturation stress: human torques × ``STRESS_HUMAN_SCALE`` and spasms at
    ``STRESS_SPASM_RATE_HZ`` (when the scenario has none)."""
    h = scenario.human
    return scenario.with_section(human=dataclasses.replace(
        h, scale=h.scale * STRESS_HUMAN_SCALE, spasm_rate_hz=h.spasm_rate_hz or STRESS_SPASM_RATE_HZ))


def _sweep_one(scenario: Scenario, name: str, seed: int, percent: float, arith: str = "float") -> dict:
    s = scenario.with_section(mismatch=MismatchParams(percent=percent, seed=seed))
    m = run_one(s, name, arith=arith)
    row = {"seed": seed, "verdict": m["verdict"], "hip_mu_deg": m["hip"]["mu_deg"], "knee_mu_deg": m["knee"]["mu_deg"]}
    if arith == "fixed":
        row["saturations"] = sum(m["saturations"].values())
    return row


def sweep(scenario: Scenario, draws: int, percent: float = 20.0, names=None, first_seed: int = 1000,
          progress=None, arith: str = "float", pool: TaskPool | None = None) -> dict:
    """``draws`` seeded ±``percent`` % parameter draws for every controller (in fixed point:
    every controller that has a fixed-point form, with its saturation count per draw); the runs
    are tasks on ``pool``, draw i seeded ``first_seed + i`` whatever worker runs it."""
    names, skipped = with_design(scenario, names or (COMPARED if arith == "float" else FIXED_POINT))
    if arith == "fixed":
        refused = {n: fixed_refusal(scenario, n) for n in names}
        skipped.update({n: why for n, why in refused.items() if why})
        names = [n for n in names if not refused[n]]
    jobs = [(name, first_seed + i) for name in names for i in range(draws)]
    results = map_tasks(_sweep_one, [(scenario, name, seed, percent, arith) for name, seed in jobs], pool,
                        progress=progress)
    out = {}
    for name in names:
        rows = [r for (n, _), r in zip(jobs, results) if n == name]
        finite = [r for r in rows if r["verdict"] != "diverged"]
        summary = {"draws": len(rows), **{v: sum(r["verdict"] == v for r in rows) for v in VERDICTS if v != "ok"}}
        for j in ("hip", "knee"):
            values = [r[f"{j}_mu_deg"] for r in finite]
            summary[f"{j}_mu_mean_deg"] = float(np.mean(values)) if values else math.nan
            summary[f"{j}_mu_worst_deg"] = float(np.max(values)) if values else math.nan
        if arith == "fixed":
            summary["saturating_draws"] = sum(r["saturations"] > 0 for r in rows)
        out[name] = {**summary, "runs": rows}
    return {"scenario": scenario.source, "percent": percent, "first_seed": first_seed, "arith": arith,
            "controllers": out, "skipped": skipped}
