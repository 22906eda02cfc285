"""``exohil``: the command line. Each subcommand is one module with ``add_subparser`` and ``run``."""
from __future__ import annotations

import argparse
import importlib
import os
import sys

from bus.connect import BusConfigError
from tools.cmd_processes import delegate
from tools.errors import RunError, UserError
from firmware.gains import GainsError
from firmware.qformats import FormatError
from firmware.registry import ArithError
from tools.scenario_file import ScenarioError

SUBCOMMANDS = ("tools.cmd_rehearse", "tools.cmd_processes", "tools.cmd_simulate", "tools.cmd_compare", "tools.cmd_step", "tools.cmd_sweep",
               "tools.cmd_gains", "tools.cmd_fixed_check", "tools.cmd_tune", "tools.cmd_bench", "tools.cmd_view", "tools.cmd_faults")


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="exohil", description=__doc__.splitlines()[0].strip("`: "))
    parser.add_argument("--debug", action="store_true", help="show tracebacks of errors")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)
    for module_name in SUBCOMMANDS:
        importlib.import_module(module_name).add_subparser(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else list(argv)
    code = delegate(argv)
    if code is not None:
        return code
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return args.run(args)
    except (UserError, ScenarioError, GainsError, FormatError, ArithError, BusConfigError) as err:
        if args.debug:
            raise
        print(f"error: {err}", file=sys.stderr)
        return 2
    except RunError as err:
        if args.debug:
            raise
        print(f"error: {err}", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        print("error: interrupted", file=sys.stderr)
        return 130
    except BrokenPipeError:                     # e.g. `exohil compare | head`
        sys.stdout = open(os.devnull, "w")
        return 0


if __name__ == "__main__":
    sys.exit(main())
