"""``exohil``: the command line. Each subcommand is one module with ``add_subparser`` and ``run``."""
from __future__ import annotations

import argparse
import importlib
import os
import sys

from exohil import __version__
from exohil.bus.connect import BusConfigError
from exohil.tools.cli.processes import delegate
from exohil.tools.rig.errors import RunError, UserError
from exohil.firmware.arith.native import CompilerError
from exohil.firmware.gains import GainsError
from exohil.firmware.qformats import FormatError
from exohil.firmware.registry import ArithError
from exohil.scenario.loader import ScenarioError

SUBCOMMANDS = ("exohil.tools.cli.rehearse", "exohil.tools.cli.processes", "exohil.tools.cli.simulate", "exohil.tools.cli.compare", "exohil.tools.cli.step", "exohil.tools.cli.sweep",
               "exohil.tools.cli.gains", "exohil.tools.cli.fixed_check", "exohil.tools.cli.tune", "exohil.tools.cli.bench", "exohil.tools.cli.view", "exohil.tools.cli.faults",
               "exohil.tools.cli.replay", "exohil.tools.cli.analyse")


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
    except (UserError, ScenarioError, GainsError, FormatError, ArithError, BusConfigError, CompilerError) as err:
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


def console() -> None:
    """The ``exohil`` command: ``main`` and a fast exit (bus/node_process.py, ``exit_fast``)."""
    from exohil.bus.node_process import exit_fast
    exit_fast(main())


if __name__ == "__main__":
    console()
