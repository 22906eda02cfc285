"""``exohil sweep``: seeded ±20 % parameter draws; mean and worst μ, unstable and chattering counts."""
from __future__ import annotations

from exohil.firmware.registry import COMPARED, FIXED_POINT
from exohil.tools.rig.errors import UserError
from exohil.tools.studies.experiments import STRESS_HUMAN_SCALE, STRESS_SPASM_RATE_HZ, stressed, sweep
from exohil.tools.cli.options import (add_arith_option, add_check_options, add_json_option, add_scenario_option,
                          finish_checks, load_check_file, write_json)
from exohil.tools.rig.progress import Progress
from exohil.scenario.loader import load_scenario
from exohil.tools.rig.task_pool import add_pool_options, pool_from_args


def add_subparser(sub) -> None:
    p = sub.add_parser("sweep", help="robustness over seeded random parameter draws")
    p.add_argument("--draws", type=int, default=20, metavar="N", help="number of draws (default 20)")
    p.add_argument("--percent", type=float, default=20.0, help="draw every leg parameter in ±PERCENT %% (default 20)")
    add_arith_option(p, "fixed: the controllers with a fixed-point form as the integer model, with the draws "
                        "in which a signal saturated (default float)", modes=("float", "fixed"))
    add_scenario_option(p)
    p.add_argument("--first-seed", type=int, default=1000, metavar="SEED",
                   help="seed of the first draw; draw i uses SEED + i (default 1000)")
    p.add_argument("--stress", action="store_true",
                   help=f"saturation recovery: the human torques ×{STRESS_HUMAN_SCALE:g} with spasms at "
                        f"{STRESS_SPASM_RATE_HZ:g} Hz on top of the scenario's")
    p.add_argument("--controller", action="append", metavar="NAME",
                   help="sweep this controller only (repeatable; default: every compared one)")
    add_pool_options(p)
    add_json_option(p, "every draw's result")
    add_check_options(p)
    p.set_defaults(run=run)


def run(args) -> int:
    if not 1 <= args.draws <= 10000:
        raise UserError(f"--draws: expected an integer in [1, 10000], got {args.draws}")
    if not 0 <= args.percent <= 90:
        raise UserError(f"--percent: expected a number in [0, 90], got {args.percent:g}")
    if args.first_seed < 0:
        raise UserError(f"--first-seed: expected an integer >= 0, got {args.first_seed}")
    pool = pool_from_args(args)
    checks = load_check_file(args, "sweep")
    scenario = load_scenario(args.scenario)
    if args.stress:
        scenario = stressed(scenario)
    names = COMPARED if args.arith == "float" else FIXED_POINT
    for name in args.controller or ():
        if name not in names:
            raise UserError(f"--controller {name}: expected one of {', '.join(names)}")
    names = tuple(args.controller or names)
    with Progress("sweep", args.draws * len(names), "run") as progress:
        result = sweep(scenario, args.draws, args.percent, names, first_seed=args.first_seed,
                       progress=progress, arith=args.arith, pool=pool)
    print(f"{args.draws} draws of every leg parameter in ±{args.percent:g} % (seeds {result['first_seed']}…), "
          f"{args.arith}, drives {scenario.drives.rpdo_apply}, Ts {1000 * scenario.run.ts_s:g} ms"
          + (f"; stress: human ×{STRESS_HUMAN_SCALE:g}, spasms {STRESS_SPASM_RATE_HZ:g} Hz" if args.stress else "")
          + f"; ran on {pool.describe()}")
    fixed = args.arith == "fixed"
    print(f"{'controller':<16}{'hip mu mean':>12}{'worst':>9}{'knee mu mean':>14}{'worst':>9}"
          f"{'diverged':>10}{'transient':>11}{'chattering':>12}" + (f"{'saturating':>12}" if fixed else ""))
    for name, r in result["controllers"].items():
        print(f"{name:<16}{r['hip_mu_mean_deg']:>12.4f}{r['hip_mu_worst_deg']:>9.4f}{r['knee_mu_mean_deg']:>14.4f}"
              f"{r['knee_mu_worst_deg']:>9.4f}{r['diverged']:>10d}{r['transient']:>11d}{r['chattering']:>12d}"
              + (f"{r['saturating_draws']:>12d}" if fixed else ""))
    for name, why in result["skipped"].items():
        print(f"not run: {name}: {why}")
    result["stress"] = ({"human_scale": STRESS_HUMAN_SCALE, "spasm_rate_hz": STRESS_SPASM_RATE_HZ}
                        if args.stress else None)
    if args.json:
        write_json(args.json, result)
    return finish_checks(args, "sweep", checks, result)
