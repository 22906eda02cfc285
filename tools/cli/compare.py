"""``exohil compare``: every controller on one scenario and seed, in the layout of Table 2."""
from __future__ import annotations

from exohil.tools.studies.experiments import FIXED_MU_TOLERANCE_PCT, compare
from exohil.tools.rig.report import table2
from exohil.tools.cli.options import (add_check_options, add_json_option, add_record_options, add_scenario_option,
                                 finish_checks, load_check_file, output_dir, write_json)
from exohil.tools.rig.progress import Progress
from exohil.scenario.loader import load_scenario
from exohil.tools.rig.task_pool import add_pool_options, pool_from_args


def add_subparser(sub) -> None:
    p = sub.add_parser("compare", help="run every controller on the same scenario; print Table 2")
    add_scenario_option(p)
    add_pool_options(p)
    add_json_option(p, "the comparison")
    add_record_options(p, "out/compare")
    add_check_options(p)
    p.set_defaults(run=run)


def format_comparison(result: dict) -> str:
    c = result["controllers"]
    lines = [f"scenario {result['scenario']}", table2(c), "",
             f"{'controller':<22}| verdict    | with {c[next(iter(c))]['noise_check']['noise_std_deg']}° encoder noise"
             f"{'':<28}| stable beta (implemented loop, its drive timing)"]
    for name, m in c.items():
        n = m["noise_check"]
        interval = (m.get("stability") or {}).get("hip", {}).get("stable_beta_interval")
        beta = f"[{interval[0]:.2f}, {interval[1]:.2f}]" if interval else "-"
        lines.append(f"{name:<22}| {m['verdict']:<10} | {n['verdict']:<10} mu hip {n['hip_mu_deg']:.4f} "
                     f"knee {n['knee_mu_deg']:.4f} | {beta}")
    if result.get("fixed_vs_float"):
        lines.append("")
        lines.append(f"fixed point (integer model) vs float: targets mu within {FIXED_MU_TOLERANCE_PCT:g} %, "
                     f"no saturation")
        for name, r in result["fixed_vs_float"].items():
            d = r["mu_change_pct"]
            lines.append(f"  {name:<16} mu hip {d['hip']:+.4f} %  knee {d['knee']:+.4f} %   saturations "
                         f"{r['saturations']}   {'met' if r['targets_met'] else 'NOT met'}")
    for name, why in result.get("skipped", {}).items():
        lines.append(f"not run: {name}: {why}")
    for x, rows in result["improvement_pct"].items():
        lines.append("")
        lines.append(f"improvement of mu by {x} over each baseline (%, positive = {x} better):")
        for b, v in rows.items():
            lines.append(f"  vs {b:<14} " + (f"hip {v['hip']:+7.1f}   knee {v['knee']:+7.1f}" if v is not None else
                                             "none: one of the two runs diverged"))
    return "\n".join(lines)


def run(args) -> int:
    checks = load_check_file(args, "compare")
    scenario = load_scenario(args.scenario)
    out = output_dir(args.out)
    with Progress("compare", unit="run") as progress:     # its ticker covers the recording and figures too
        result, traces = compare(scenario, progress=progress, pool=pool_from_args(args))
        print(format_comparison(result), flush=True)
        if args.json:
            write_json(args.json, result)
        if not args.no_rerun:
            from exohil.tools.rig.comparison_record import record_traces
            progress.phase(f"recording {len(traces)} runs into {out / 'compare.rrd'}")
            print(f"recording: {record_traces(out / 'compare.rrd', scenario, traces)} (exohil view {out})", flush=True)
        if args.plot:
            progress.phase("drawing the figures")
            _figures(scenario, result, traces, out)
    return finish_checks(args, "compare", checks, result)


def _figures(scenario, result: dict, traces: dict, out) -> None:
    """--plot: the tracking figures, Table 2 and fixed point vs float (PNG)."""
    from exohil.tools.studies.experiments import FIXED_ROWS, fixed_row
    from exohil.tools.rig.figures import fixed_vs_float_figure, table2_figure, tracking_figures
    fixed = {fixed_row(n) for n in FIXED_ROWS}
    paper = {n: t for n, t in traces.items() if n not in fixed}          # the paper's figures: float runs
    paths = tracking_figures(paper, out) + [
        table2_figure({n: m for n, m in result["controllers"].items() if n not in fixed}, out / "table2.png",
                      f"{scenario.source} (Ts = {1000 * scenario.run.ts_s:g} ms, {scenario.drives.rpdo_apply})"),
        fixed_vs_float_figure(traces, {n: fixed_row(n) for n in FIXED_ROWS if fixed_row(n) in traces},
                              out / "fixed_vs_float.png")]
    print("figures: " + ", ".join(str(p) for p in paths), flush=True)
