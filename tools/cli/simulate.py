"""``exohil simulate``: one scenario, one controller, in process (no bus)."""
from __future__ import annotations

import sys

from exohil.design.gains_builder import compute_gains
from exohil.design.stability import implemented_matrix, spectral_radius
from exohil.firmware.registry import CONTROLLERS, check_arith
from exohil.model.metrics import classify_run
from exohil.tools.rig.closed_loop import control_steps, make_controller, run_closed_loop, trace_metrics
from exohil.tools.rig.report import table2
from exohil.tools.rig.run_analysis import arith_lines
from exohil.tools.cli.options import (add_arith_option, add_check_options, add_json_option, add_length_options,
                                 add_scenario_option, finish_checks, load_check_file,
                                 with_length, write_json)
from exohil.scenario.loader import load_scenario
from exohil.tools.rig.progress import Progress


def add_subparser(sub) -> None:
    p = sub.add_parser("simulate", help="run the scenario's controller on the simulated leg, in process")
    add_scenario_option(p)
    add_arith_option(p)
    add_json_option(p, "the metrics")
    add_length_options(p)
    add_check_options(p)
    p.set_defaults(run=run)


def simulate(scenario, arith: str = "float") -> dict:
    """Run the scenario in arithmetic ``arith``; return the JSON document of ``exohil simulate``
    (in fixed point with the sticky saturation counts by signal)."""
    name = scenario.controller.name
    gains, warnings = None, []
    if CONTROLLERS[name].needs_gains:
        gains = compute_gains(name, scenario.params_for(name), scenario.run.ts_s, with_stability=False,
                              timing=scenario.drives.timing)
        rho = {j: spectral_radius(implemented_matrix(gains, getattr(gains, j))) for j in ("hip", "knee")}
        unstable = [f"{j} ρ = {r:.4f}" for j, r in rho.items() if r >= 1.0]
        if unstable:        # the run still goes: it shows how the design fails (exohil gains shows why)
            warnings.append(f"controller {name}'s implemented loop is unstable on the nominal plant "
                            f"({', '.join(unstable)}): expect the run to diverge")
    controller = make_controller(scenario, gains=gains, arith=arith)      # may refuse it (one line) first
    for warning in warnings:
        print(f"warning: {warning}", file=sys.stderr, flush=True)
    with Progress("simulate", control_steps(scenario)) as progress:
        trace = run_closed_loop(scenario, controller, progress=progress)
    doc = {
        "scenario": scenario.source,
        "controller": scenario.controller.name,
        "arith": arith,
        "ts_s": scenario.run.ts_s,
        "steps": int(trace.t_s.size),
        "duration_s": float(trace.t_s.size * scenario.run.ts_s),
        "metrics": trace_metrics(trace, scenario),
    }
    doc["metrics"]["verdict"] = classify_run({j: doc["metrics"][j] for j in ("hip", "knee")})
    doc["warnings"] = warnings
    if arith in ("fixed", "c", "m4"):
        doc["saturations"] = controller.run.saturations()
    if arith in ("c", "m4"):
        doc["c_build"] = controller.run.native.summary()
    if arith == "m4":
        doc["m4"] = controller.run.target.summary()
    return doc


def run(args) -> int:
    checks = load_check_file(args, "simulate")
    scenario = with_length(args, load_scenario(args.scenario))
    check_arith(scenario.controller.name, args.arith)
    result = simulate(scenario, args.arith)
    print(f"scenario {result['scenario']}, controller {result['controller']} ({result['arith']}), "
          f"{result['steps']} cycles of {1000 * result['ts_s']:g} ms")
    print(table2({result["controller"]: result["metrics"]}))
    if "saturations" in result:
        print(arith_lines({"mode": result["arith"], "saturations": result["saturations"]})[0])
    if args.json:
        write_json(args.json, result)
    return finish_checks(args, "simulate", checks, result)
