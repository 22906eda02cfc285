"""``exohil plant`` and ``exohil firmware``: the two processes, for running them by hand
(for example on SocketCAN: ``exohil plant -i socketcan -c vcan0``)."""
from __future__ import annotations

import argparse


def add_subparser(sub) -> None:
    for name, module in (("plant", "plant.main"), ("firmware", "firmware.main")):
        p = sub.add_parser(name, help=f"run the {name} process (options: exohil {name} -h)", add_help=False)
        p.add_argument("args", nargs=argparse.REMAINDER)
        p.set_defaults(run=lambda a, m=module: __import__(m, fromlist=["main"]).main(a.args))
