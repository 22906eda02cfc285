"""``exohil tune``: the tuning procedure of docs/paper-notes.md for one or all compared controllers."""
from __future__ import annotations

from exohil.firmware.registry import COMPARED
from exohil.tools.errors import UserError
from exohil.tools.output import add_json_option, add_scenario_option, progress_bar, write_json
from exohil.scenario.loader import load_scenario
from exohil.tools.task_pool import add_pool_options, pool_from_args
from exohil.tools.tuning import candidates, tune


def add_subparser(sub) -> None:
    p = sub.add_parser("tune", help="tune the compared controllers by the one documented procedure")
    add_scenario_option(p)
    p.add_argument("--controller", action="append", metavar="NAME",
                   help=f"controller to tune (repeatable; default: all of {', '.join(COMPARED)})")
    add_pool_options(p)
    add_json_option(p, "every candidate's cost and verdict")
    p.set_defaults(run=run)


def run(args) -> int:
    names = args.controller or list(COMPARED)
    for name in names:
        if name not in COMPARED:
            raise UserError(f"--controller {name}: expected one of {', '.join(COMPARED)}")
    pool = pool_from_args(args)
    base = load_scenario(args.scenario)
    report = {}
    for name in names:
        result = tune(name, base, progress_bar(len(candidates(name)), f"tune {name}", "design"), pool)
        report[name] = result
        rejected = sum(not c["admissible"] for c in result["candidates"])
        best = result["best"]
        note = "" if result["best_admissible"] else (f" (NOT admissible: {result['best_reason']}, fails on "
                                                      f"{result['best_failed_plants']} plants; no candidate met "
                                                      f"the constraints)")
        interval = result["best_stable_beta_interval"]
        beta = f"; stable beta {interval[0]:.2f}…{interval[1]:.2f}" if interval else ""
        print(f"{name:<14} best {best} mean(mu_hip + mu_knee) = "
              f"{result['best_cost_deg']:.4f} deg; fails on {result['best_corner_failures']}/2 corner plants"
              f"{beta}; {rejected}/{len(result['candidates'])} rejected{note}"
              if best else f"{name:<14} no usable candidate ({len(result['candidates'])} rejected)")
    if args.json:
        write_json(args.json, report)
    return 0
