"""``exohil``: the command line. Each subcommand is one module with ``add_subparser`` and ``run``."""
from __future__ import annotations

import argparse
import importlib
import os
import sys

from exohil import __version__
from exohil.bus.connect import BusConfigError
from exohil.tools.cmd_processes import delegate
from exohil.tools.errors import RunError, UserError
from exohil.firmware.gains import GainsError
from exohil.firmware.qformats import FormatError
from exohil.firmware.registry import ArithError
from exohil.scenario.loader import ScenarioError

SUBCOMMANDS = ("exohil.tools.cmd_rehearse", "exohil.tools.cmd_processes", "exohil.tools.cmd_simulate", "exohil.tools.cmd_compare", "exohil.tools.cmd_step", "exohil.tools.cmd_sweep",
               "exohil.tools.cmd_gains", "exohil.tools.cmd_fixed_check", "exohil.tools.cmd_tune", "exohil.tools.cmd_bench", "exohil.tools.cmd_view", "exohil.tools.cmd_faults",
               "exohil.tools.cmd_replay", "exohil.tools.cmd_analyse")


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="exohil", description="exohil: hardware-in-the-loop rehearsal of "
                                     "exoskeleton firmware over (virtual) CAN")
    parser.add_argument("--debug", action="store_true", help="show tracebacks of errors")
    parser.add_argument("--version", action="version", version=f"exohil {__version__}")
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
    except OSError as err:                      # a full disk, a file that cannot be written
        if args.debug:
            raise
        where = f"{err.filename}: " if err.filename else ""
        print(f"error: {where}{err.strerror or err}", file=sys.stderr)
        return 1


if __name__ == "__main__":
    sys.exit(main())
