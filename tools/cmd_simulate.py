"""``exohil simulate``: one scenario, one controller, in process (no bus)."""
from __future__ import annotations

from tools.closed_loop import control_steps, run_closed_loop, trace_metrics
from tools.output import add_json_option, add_scenario_option, progress_bar, table2, write_json
from tools.scenario_file import load_scenario


def add_subparser(sub) -> None:
    p = sub.add_parser("simulate", help="run the scenario's controller on the simulated leg, in process")
    add_scenario_option(p)
    add_json_option(p, "the metrics")
    p.set_defaults(run=run)


def simulate(scenario) -> dict:
    """Run the scenario and return the JSON document of ``exohil simulate``."""
    trace = run_closed_loop(scenario, progress=progress_bar(control_steps(scenario), "simulate"))
    return {
        "scenario": scenario.source,
        "controller": scenario.controller.name,
        "ts_s": scenario.run.ts_s,
        "steps": int(trace.t_s.size),
        "duration_s": float(trace.t_s.size * scenario.run.ts_s),
        "metrics": trace_metrics(trace, scenario),
    }


def run(args) -> int:
    scenario = load_scenario(args.scenario)
    result = simulate(scenario)
    print(f"scenario {result['scenario']}, controller {result['controller']}, "
          f"{result['steps']} cycles of {1000 * result['ts_s']:g} ms")
    print(table2({result["controller"]: result["metrics"]}))
    if args.json:
        write_json(args.json, result)
    return 0
