"""``exohil plant`` and ``exohil firmware``: the two processes, for running them by hand
(for example on SocketCAN: ``exohil plant -i socketcan -c vcan0``). Every option after the
command is the process's own (``exohil firmware -h``): :func:`delegate` hands them over before
the top-level parser could take any of them."""
from __future__ import annotations

import argparse
import importlib

PROCESSES = {"plant": "exohil.plant.main", "firmware": "exohil.firmware.main"}


def add_subparser(sub) -> None:
    for name, module in PROCESSES.items():
        p = sub.add_parser(name, help=f"run the {name} process (options: exohil {name} -h)", add_help=False)
        p.add_argument("args", nargs=argparse.REMAINDER)
        p.set_defaults(run=lambda a, m=module: importlib.import_module(m).main(a.args))


def delegate(argv: list[str]) -> int | None:
    """``exohil [--debug] plant|firmware ARGS``: the process's exit code; None for other commands."""
    rest = [a for a in argv if a != "--debug"]
    if rest and rest[0] in PROCESSES and argv.index(rest[0]) == len(argv) - len(rest):
        return importlib.import_module(PROCESSES[rest[0]]).main(rest[1:])
    return None
