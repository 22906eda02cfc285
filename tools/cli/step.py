"""``exohil step``: the paper's Fig. 4 step test (hip 5° → 37°) for every controller."""
from __future__ import annotations

from exohil.tools.studies.experiments import step_test
from exohil.tools.cli.options import (add_json_option, add_record_options, add_scenario_option, output_dir,
                                 write_json)
from exohil.tools.rig.progress import Progress
from exohil.scenario.loader import load_scenario
from exohil.tools.rig.task_pool import add_pool_options, pool_from_args


def add_subparser(sub) -> None:
    p = sub.add_parser("step", help="hip step 5° → 37° (Fig. 4): rise, overshoot, settling, terminal error")
    add_scenario_option(p)
    add_pool_options(p)
    add_json_option(p, "the results")
    add_record_options(p, "out/step")
    p.set_defaults(run=run)


def run(args) -> int:
    scenario = load_scenario(args.scenario)
    out = output_dir(args.out)
    with Progress("step", unit="run") as progress:
        result, traces = step_test(scenario, progress=progress, pool=pool_from_args(args))
    st = result["step"]
    print(f"hip step {st['hip_from_deg']:g}° → {st['hip_to_deg']:g}° at {st['step_time_s']:g} s "
          f"(settling band ±2 % of the step); rows ':shaped': every controller on the same reference, the step "
          f"shaped over {result['same_shaping_s']:g} s, no prefilter of its own")
    print(f"{'controller':<22}{'rise (s)':>10}{'overshoot (%)':>15}{'settling (s)':>14}"
          f"{'terminal |e| (deg)':>20}{'max |T_hip| (N·m)':>19}")
    for name, r in result["controllers"].items():
        print(f"{name:<22}{r['rise_time_s']:>10.3f}{r['overshoot_pct']:>15.1f}{r['settling_time_s']:>14.3f}"
              f"{r['terminal_error_deg']:>20.4f}{r['max_abs_torque_nm']:>19.1f}")
    if args.json:
        write_json(args.json, result)
    if not args.no_rerun:
        import dataclasses
        from exohil.tools.rig.comparison_record import record_traces
        step_scenario = scenario.with_section(run=dataclasses.replace(scenario.run, reference="step"))
        print(f"recording: {record_traces(out / 'step.rrd', step_scenario, traces)} (exohil view {out})")
    if args.plot:
        from exohil.tools.rig.figures import step_figure
        print(f"figure: {step_figure(traces, out / 'fig4_step.png')}")
    return 0
