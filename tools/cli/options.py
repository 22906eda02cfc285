"""The command line's shared options and outputs: argparse helpers every subcommand uses (scenario,
length, checks, records), JSON files, the checks' table and JUnit at the end of a command."""
from __future__ import annotations

from pathlib import Path

from exohil.model import strict_json
from exohil.tools.rig.errors import UserError


def write_json(path: str | Path, data: dict) -> None:
    """Write ``data`` as indented JSON; a path that cannot be written is a one-line user error."""
    try:
        Path(path).write_text(strict_json.dumps(data))
    except OSError as err:
        raise UserError(f"--json {path}: cannot write: {err.strerror}") from None


def add_arith_option(p, help: str = "arithmetic of the observer + MPC law: float64, the bit-accurate "
                                      "fixed-point integer model, the generated C step of that model compiled "
                                      "with the host's gcc, or that C on an emulated Cortex-M4 (m4, "
                                      "lock-step) (default float)", modes=None) -> None:
    """``--arith`` of ``modes`` (default every mode of the firmware: float, fixed, c, m4)."""
    from exohil.firmware.observer_mpc import ARITH_MODES
    p.add_argument("--arith", choices=modes or ARITH_MODES, default="float", help=help)


def add_scenario_option(parser) -> None:
    """``--scenario FILE``, the same on every subcommand."""
    parser.add_argument("--scenario", metavar="FILE", help="scenario TOML (default: the packaged default.toml)")


def add_json_option(parser, what: str = "the results") -> None:
    """``--json OUT``, the same on every subcommand."""
    parser.add_argument("--json", metavar="OUT", help=f"write {what} as JSON (layout: docs/cli.md)")


def add_record_options(parser, default_out: str) -> None:
    """``--out DIR``, ``--no-rerun`` and ``--plot`` of the commands that record runs."""
    parser.add_argument("--out", default=default_out, metavar="DIR", help=f"output directory (default {default_out})")
    parser.add_argument("--no-rerun", action="store_true", help="do not write the Rerun recording")
    parser.add_argument("--plot", action="store_true", help="also draw PNG figures into --out")


def output_dir(path: str) -> "Path":
    """``path`` created; a path that cannot be created is a one-line user error."""
    out = Path(path)
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as err:
        raise UserError(f"--out {path}: cannot create: {err.strerror}") from None
    return out


#: the longest run a length option may ask for (periods: 5.6 h at 2 ms)
MAX_CYCLES = 10_000_000


def add_length_options(parser) -> None:
    """``--cycles N`` / ``--duration S``: a run of that length instead of the scenario's."""
    group = parser.add_mutually_exclusive_group()
    group.add_argument("--cycles", type=int, metavar="N", help="control periods to run (default: the scenario's)")
    group.add_argument("--duration", type=float, metavar="S", help="seconds of simulated time to run")


def with_length(args, scenario):
    """The scenario with ``--cycles``/``--duration`` applied."""
    if args.duration is not None:
        longest = MAX_CYCLES * scenario.run.ts_s
        if not 0 < args.duration <= longest:          # NaN and inf fail here too
            raise UserError(f"--duration {args.duration:g}: expected a number of seconds > 0 and at most "
                            f"{longest:g} ({MAX_CYCLES} periods)")
        return scenario.with_cycles(max(1, round(args.duration / scenario.run.ts_s)))
    if args.cycles is not None and args.cycles > MAX_CYCLES:        # below 1: the scenario says so
        raise UserError(f"--cycles {args.cycles}: expected at most {MAX_CYCLES} control periods")
    return scenario if args.cycles is None else scenario.with_cycles(args.cycles)


def add_check_options(parser) -> None:
    """``--check FILE`` (thresholds, ``tools/rig/checks.py``) and ``--junit FILE``."""
    parser.add_argument("--check", metavar="FILE", help="TOML thresholds to judge the result by: a table of "
                                                         "checks, exit 1 if any fails (docs/cli.md, Checks in CI)")
    parser.add_argument("--junit", metavar="FILE", help="with --check: write the checks as a JUnit XML report")


def load_check_file(args, command: str):
    """The checks of ``--check`` (validated before anything runs), or None."""
    if args.junit and not args.check:
        raise UserError("--junit: expected --check FILE too (the report lists the checks)")
    if not args.check:
        return None
    from exohil.tools.rig.checks import load_checks
    return load_checks(args.check, command)


def finish_checks(args, command: str, checks, result: dict) -> int:
    """Evaluate, print the table, write ``--junit``; the exit code (0 all pass, 1 any fails)."""
    if checks is None:
        return 0
    from exohil.tools.rig.checks import evaluate, table
    from exohil.tools.rig.junit import Case, write_junit
    outcomes = evaluate(checks, command, result)
    print(table(outcomes))
    if args.junit:
        write_junit(args.junit, f"exohil {command}", [
            Case(f"exohil.{command}.{o.name.split('.')[0]}", o.name,
                 failure=None if o.passed or o.error else f"{o.value} is not {o.relation} {o.bound}",
                 error=o.error or None, details=f"value {o.value}; bound: {o.relation} {o.bound}")
            for o in outcomes])
    return 0 if all(o.passed for o in outcomes) else 1
