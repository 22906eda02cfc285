"""``exohil plant`` and ``exohil firmware``: the two processes, for running them by hand
(for example on SocketCAN: ``exohil plant -i socketcan -c vcan0``), and ``exohil attach``
(python-can's logger on a run's bus). Every option after the command is the command's own
(``exohil firmware -h``): :func:`delegate` hands them over before the top-level parser could
take any of them."""
from __future__ import annotations

import argparse
import importlib

PROCESSES = {"plant": "exohil.plant.main", "firmware": "exohil.firmware.main", "attach": "exohil.tools.cli.attach"}
HELP = {"plant": "run the plant process (options: exohil plant -h)",
        "firmware": "run the firmware process (options: exohil firmware -h)",
        "attach": "python-can's logger on a run's bus, from this installation (options: exohil attach -h)"}


def add_subparser(sub) -> None:
    for name, module in PROCESSES.items():
        p = sub.add_parser(name, help=HELP[name], add_help=False)
        p.add_argument("args", nargs=argparse.REMAINDER)
        p.set_defaults(run=lambda a, m=module: importlib.import_module(m).main(a.args))


def delegate(argv: list[str]) -> int | None:
    """``exohil [--debug] plant|firmware|attach ARGS``: the command's exit code; None for other commands."""
    rest = [a for a in argv if a != "--debug"]
    if rest and rest[0] in PROCESSES and argv.index(rest[0]) == len(argv) - len(rest):
        return importlib.import_module(PROCESSES[rest[0]]).main(rest[1:])
    return None
