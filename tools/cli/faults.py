"""``exohil faults``: the fault-injection campaign over the real two-process rig (docs/faults.md)."""
from __future__ import annotations

import sys
import time
from pathlib import Path

from exohil.bus.connect import BusConfigError, add_bus_arguments, add_transport_argument, resolve_args
from exohil.firmware.supervisor import SupervisorLimits, innovation_gate_deg
from exohil.plant.drive import DriveParams
from exohil.scenario.loader import RunParams
from exohil.tools.rig.errors import UserError
from exohil.tools.rig.fault_campaign import junit, run_row, table
from exohil.tools.rig.fault_matrix import Allowances, build_matrix
from exohil.tools.rig.progress import Progress
from exohil.tools.rig.run_directory import run_directory_lock, writable_directory
from exohil.tools.rig.run_analysis import crash_reaction_s
from exohil.firmware.arith.native import find_compiler
from exohil.tools.rig.rehearsal import check_m4
from exohil.tools.cli.options import add_arith_option, add_json_option, write_json
from exohil.tools.rig.task_pool import TaskPool, map_tasks


def add_subparser(sub) -> None:
    p = sub.add_parser("faults", help="fault-injection campaign: every fault, its reaction, a safe-state table")
    p.add_argument("--only", nargs="+", action="extend", metavar="NAME", help="run these rows only (names: --list)")
    p.add_argument("--ci", action="store_true", help="the fast subset that CI runs")
    p.add_argument("--list", action="store_true", help="list the rows and exit")
    p.add_argument("--out", default="out/faults", metavar="DIR", help="one run directory per row (default out/faults)")
    p.add_argument("--junit", metavar="FILE", help="write a JUnit XML report (one test case per row)")
    p.add_argument("--scenario", metavar="FILE",
                   help="the scenario every row starts from, the row's own sections laid over it key by key "
                        "(default: the packaged default), e.g. model/scenarios/drives_akd.toml for the campaign on "
                        "AKD-profile drives")
    add_arith_option(p, "arithmetic of the firmware's observer + MPC law in every row whose controller has a "
                        "fixed-point form: float64, the Python integer model, the generated C step, or that C on an "
                        "emulated Cortex-M4 (default float)")
    add_json_option(p, "every row's result")
    add_bus_arguments(p)
    add_transport_argument(p)
    p.add_argument("--workers", type=int, default=1, metavar="N",
                   help="rows at once on a local Dask cluster of N worker processes (default 1: serial, without "
                        "Dask; each row is a timed three-process rehearsal, so rows in parallel load each other: "
                        "docs/faults.md)")
    p.add_argument("--scheduler", metavar="ADDRESS",
                   help="run the rows on the workers of an existing Dask scheduler, e.g. tcp://HOST:8786 "
                        "(docs/cli.md, 'Sweeps on several machines')")
    p.set_defaults(run=run)


def select(names: list[str] | None, ci: bool, ts_s: float | None = None, scenario=None):
    """The rows named (all by default; ``ci``: the CI subset), with the detection allowances of
    the default supervisor at control period ``ts_s`` (default: the scenario's, or the default
    scenario's) and the innovation gate of ``scenario``'s leg (default: the default scenario)."""
    from exohil.scenario.loader import load_scenario
    s, d = SupervisorLimits(), DriveParams()
    ts_s = ts_s or (scenario.run.ts_s if scenario is not None else RunParams().ts_s)
    leg = scenario if scenario is not None else load_scenario(None)
    gate = innovation_gate_deg(leg.leg, leg.actuators.limits_nm, s, ts_s)
    crash_s = crash_reaction_s(d, s, realtime=False)
    rows = build_matrix(Allowances(s.missed_cycles_to_safe, s.implausible_to_safe, s.pdo_errors_to_safe,
                                   d.controller_timeout_s, s.drive_heartbeat_timeout_s, s.torque_mismatch_cycles,
                                   s.frozen_samples(ts_s), s.feedback_timeout_s, s.frozen_reference_deg, gate, crash_s))
    if names:
        known = {r.name: r for r in rows}
        bad = [n for n in names if n not in known]
        if bad:
            raise UserError(f"--only {bad[0]}: unknown row; expected one of {', '.join(known)}")
        rows = [known[n] for n in names]
    if ci:
        rows = [r for r in rows if r.ci]
    return rows


def _row_line(r) -> str:
    return (f"    {'pass' if r.passed else 'FAIL'}: {r.ending}" + (f" ({', '.join(r.faults)})" if r.faults else "")
            + f", {r.wall_s:.1f} s" + ("" if r.passed else f"; {'; '.join(r.problems)}"))


def run(args) -> int:
    scenario = None
    if args.scenario:
        from exohil.scenario.loader import ScenarioError, load_scenario
        try:
            scenario = load_scenario(args.scenario)
        except ScenarioError as err:
            raise UserError(str(err)) from None
    rows = select(args.only, args.ci, scenario=scenario)
    if args.list:
        for r in rows:
            print(f"{r.name:<26} {r.how:<6} {r.fault}  →  {r.expected}")
        return 0
    try:
        config = resolve_args(args, args.bus_transport)
    except BusConfigError as err:
        raise UserError(str(err)) from None
    out = Path(args.out)
    base = ""
    if args.scenario:
        from exohil.scenario.loader import ScenarioError, load_scenario
        try:
            load_scenario(args.scenario)
        except ScenarioError as err:
            raise UserError(str(err)) from None
        base = Path(args.scenario).read_text(encoding="utf-8")
    if args.arith == "c":
        find_compiler()                     # one line now, not one per row
    if args.arith == "m4":
        check_m4(realtime=False)
    writable_directory(out)
    with run_directory_lock(out):           # a second campaign on this --out would delete this one's rows
        results = _run_rows(args, rows, config, out, base)
    if args.json:
        write_json(args.json, {"rows": [r.to_dict() for r in results], "passed": sum(r.passed for r in results),
                               "total": len(results)})
    if args.junit:
        try:
            junit(results, Path(args.junit))
        except OSError as err:
            raise UserError(f"--junit {args.junit}: cannot write: {err.strerror}") from None
    return 0 if all(r.passed for r in results) else 1


def _run_rows(args, rows, config, out: Path, base: str) -> list:
    """Every row, serially or on the task pool, with progress lines; prints the table."""
    pool = TaskPool(workers=args.workers, scheduler=args.scheduler)
    started = time.monotonic()
    results = []
    # the rows' own lines on stdout; the ticker says on stderr where a long row is, every 30 s
    with Progress("faults", len(rows), "row", stream=sys.stderr) as progress:
        if pool.serial:
            for i, case in enumerate(rows, 1):
                print(f"[{i}/{len(rows)}] {case.name}: {case.fault} ...", flush=True)
                progress.current_phase = f"row {i}/{len(rows)}, {case.name}"
                results.append(run_row(case, out / case.name, config, base, args.arith))
                print(_row_line(results[-1]), flush=True)
        else:
            print(f"{len(rows)} rows on {pool.describe()}", flush=True)

            def done_rows(done, total):
                print(f"[{done}/{total}] rows done", flush=True)
                progress.current_phase = f"{done}/{total} rows done"
            results = map_tasks(run_row, [(case, (out / case.name).resolve(), config, base, args.arith)
                                          for case in rows], pool,
                                progress=done_rows)
            for case, r in zip(rows, results):
                print(f"{case.name}: {case.fault}\n{_row_line(r)}")
    print(table(results))
    print(f"elapsed {time.monotonic() - started:.0f} s on {pool.describe()}")
    return results
