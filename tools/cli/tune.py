"""``exohil tune``: the design rule of docs/paper-notes.md for one or all compared controllers at
the scenario's Ts and drive timing; ``--save`` stores the designs for later runs."""
from __future__ import annotations

from pathlib import Path

from exohil.design.designs import period_key, save, user_table_path
from exohil.firmware.registry import COMPARED, CONTROLLERS
from exohil.tools.rig.errors import UserError
from exohil.tools.cli.options import add_json_option, add_scenario_option, write_json
from exohil.tools.rig.progress import Progress
from exohil.scenario.loader import load_scenario
from exohil.tools.rig.task_pool import add_pool_options, pool_from_args
from exohil.tools.studies.tuning import FALLBACKS, NoDesign, candidates, design_rule, source_line

TABLE_HEADER = ("# exohil designs: per control period and drive timing, each controller's knobs as the design\n"
                "# rule chose them (docs/paper-notes.md, \"The design rule\"). Written by `exohil tune --save`.")


def add_subparser(sub) -> None:
    p = sub.add_parser("tune", help="design the compared controllers for the scenario's period by the one documented rule")
    add_scenario_option(p)
    p.add_argument("--controller", action="append", metavar="NAME",
                   help=f"controller to design (repeatable; default: all of {', '.join(COMPARED)})")
    p.add_argument("--save", action="store_true",
                   help=f"store the designs in the user's designs table ({user_table_path()}), where every "
                        f"run at this period and timing finds them")
    p.add_argument("--save-to", metavar="FILE", help="store the designs in this designs table instead "
                                                     "(the packaged one is design/designs.toml)")
    p.add_argument("--fallback", choices=FALLBACKS, default="coverage",
                   help="an MPC when no candidate covers the ±20 %% family and runs ok: coverage (the most of "
                        "the family's β range covered, then tracking; default) or tracking (the best tracking "
                        "among those covering ±20 %% inertia, then among the stable)")
    add_pool_options(p)
    add_json_option(p, "every candidate's screen and score")
    p.set_defaults(run=run)


def format_result(r: dict) -> str:
    iv = r["stable_beta_interval"]
    beta = f"; stable beta {iv[0]:.2f}…{iv[1]:.2f} (family {r['family_beta'][0]:.2f}…{r['family_beta'][1]:.2f})" if iv else ""
    knobs = ", ".join(f"{k} {v:g}" for k, v in r["design"].items())
    n = r["nominal"]
    note = "" if r["admissible"] else " (NOT admissible: no candidate ran ok on the nominal tuning plant)"
    passes = ", ".join(f"{label} {n}" for label, n in r["screened"].items())
    return (f"{r['controller']:<14} {knobs}: screen {r['screen']} (of {r['grid']}: {passes}); nominal "
            f"mu sum {n['cost_deg']:.4f} deg, {n['verdict']}{beta}{note}")


def run(args) -> int:
    names = args.controller or list(COMPARED)
    for name in names:
        if name not in COMPARED:
            raise UserError(f"--controller {name}: expected one of {', '.join(COMPARED)}")
    pool = pool_from_args(args)
    base = load_scenario(args.scenario)
    target = Path(args.save_to) if args.save_to else (user_table_path() if args.save else None)
    key = period_key(base.run.ts_s, base.drives.rpdo_apply)
    print(f"design rule at {key} (scenario {base.source}; fallback {args.fallback})")
    report = {}
    for name in names:
        counted = not CONTROLLERS[name].needs_gains     # the PID screen counts its runs; the MPC's does not
        try:
            with Progress(f"tune {name}", len(candidates(name)) * 23 if counted else None, "run") as progress:
                progress.phase(f"design rule over {len(candidates(name))} candidates")
                result = design_rule(name, base, pool, progress if counted else None, args.fallback)
        except NoDesign as err:
            print(f"{name:<14} {err}", flush=True)
            report[name] = {"controller": name, "design": None, "reason": str(err)}
            if target is not None:
                save(target, key, name, {"no_design": str(err).split(": ", 1)[1]}, f"exohil tune on {base.source}",
                     TABLE_HEADER)
            continue
        report[name] = result
        print(format_result(result), flush=True)
        if target is not None:
            try:
                save(target, key, name, result["design"], source_line(result, base.source), TABLE_HEADER)
            except OSError as err:
                raise UserError(f"{target}: cannot write the designs table: {err.strerror}") from None
    if target is not None:
        print(f"saved {sum(r['design'] is not None for r in report.values())} design(s) for {key} in {target}"
              + "".join(f"; {n}: none" for n, r in report.items() if r["design"] is None))
    if args.json:
        write_json(args.json, report)
    return 0
