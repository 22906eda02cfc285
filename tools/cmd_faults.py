"""``exohil faults``: the fault-injection campaign over the real two-process rig (docs/faults.md)."""
from __future__ import annotations

from pathlib import Path

from exohil.bus.connect import BusConfigError, add_bus_arguments, resolve
from exohil.firmware.supervisor import SupervisorLimits
from exohil.plant.drive import DriveParams
from exohil.tools.errors import UserError
from exohil.tools.fault_campaign import junit, run_row, table
from exohil.tools.fault_matrix import build_matrix
from exohil.tools.output import add_json_option, write_json


def add_subparser(sub) -> None:
    p = sub.add_parser("faults", help="fault-injection campaign: every fault, its reaction, a safe-state table")
    p.add_argument("--only", nargs="+", action="extend", metavar="NAME", help="run these rows only (names: --list)")
    p.add_argument("--ci", action="store_true", help="the fast subset that CI runs")
    p.add_argument("--list", action="store_true", help="list the rows and exit")
    p.add_argument("--out", default="out/faults", metavar="DIR", help="one run directory per row (default out/faults)")
    p.add_argument("--junit", metavar="FILE", help="write a JUnit XML report (one test case per row)")
    add_json_option(p, "every row's result")
    add_bus_arguments(p)
    p.set_defaults(run=run)


def select(names: list[str] | None, ci: bool):
    s, d = SupervisorLimits(), DriveParams()
    rows = build_matrix(s.missed_cycles_to_safe, s.implausible_to_safe, s.pdo_errors_to_safe,
                        d.controller_timeout_s, s.drive_heartbeat_timeout_s, s.torque_mismatch_cycles,
                        s.frozen_cycles_to_safe, s.feedback_timeout_s)
    if names:
        known = {r.name: r for r in rows}
        bad = [n for n in names if n not in known]
        if bad:
            raise UserError(f"--only {bad[0]}: unknown row; expected one of {', '.join(known)}")
        rows = [known[n] for n in names]
    if ci:
        rows = [r for r in rows if r.ci]
    return rows


def run(args) -> int:
    rows = select(args.only, args.ci)
    if args.list:
        for r in rows:
            print(f"{r.name:<26} {r.how:<6} {r.fault}  →  {r.expected}")
        return 0
    try:
        config = resolve(args.interface, args.channel, args.bitrate)
    except BusConfigError as err:
        raise UserError(str(err)) from None
    out = Path(args.out)
    results = []
    for i, case in enumerate(rows, 1):
        print(f"[{i}/{len(rows)}] {case.name}: {case.fault} ...", flush=True)
        r = run_row(case, out / case.name, config)
        print(f"    {'pass' if r.passed else 'FAIL'}: {r.ending}" + (f" ({', '.join(r.faults)})" if r.faults else "")
              + f", {r.wall_s:.1f} s" + ("" if r.passed else f"; {'; '.join(r.problems)}"), flush=True)
        results.append(r)
    print(table(results))
    if args.json:
        write_json(args.json, {"rows": [r.to_dict() for r in results], "passed": sum(r.passed for r in results),
                               "total": len(results)})
    if args.junit:
        try:
            junit(results, Path(args.junit))
        except OSError as err:
            raise UserError(f"--junit {args.junit}: cannot write: {err.strerror}") from None
    return 0 if all(r.passed for r in results) else 1
