"""``python -m exohil.bus.serve [--transport remote|exohil]``: the embedded bus as a process of its
own, the persistent bus: for runs by hand (plant and firmware started apart, or a foreign
firmware), for tools attached before a run and after it (``exohil attach``, ``can.viewer``),
and for ``exohil faults``, which kills and stops it to rehearse a bus loss.
Prints where clients connect on the first line of stdout (``remote``: the server's URL, for
``-i remote -c URL``; ``exohil``: the hub's channel, for ``-i exohil -c CHANNEL``), then serves
until SIGTERM or SIGINT, on which it ends at once: the exohil hub announces its closing to every
node (python-can's tools then end as on Ctrl-C; the rig's nodes see the bus lost), every
connection closes (the hub's counters on stderr). Listens on 127.0.0.1 (``remote``) or an
abstract Unix socket (``exohil``) only.
"""
from __future__ import annotations

import argparse
import os
import signal
import sys
import threading

from exohil.bus.embedded import DEFAULT_TRANSPORT, TRANSPORTS, EmbeddedBus


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="python -m exohil.bus.serve", description="the embedded bus as a process")
    p.add_argument("--transport", choices=TRANSPORTS, default=DEFAULT_TRANSPORT)
    p.add_argument("--allow-any-user", action="store_true",
                   help="exohil hub: take nodes of every local user (default: only this user's, by SO_PEERCRED)")
    args = p.parse_args(argv)
    done = threading.Event()
    for sig in (signal.SIGTERM, signal.SIGINT):
        signal.signal(sig, lambda *_: done.set())
    with EmbeddedBus(transport=args.transport, allow_any_user=args.allow_any_user) as bus:
        print(bus.url, flush=True)
        done.wait()
        stats = bus.hub_stats
        if bus.transport == "exohil":
            bus.__exit__(None, None, None)      # CLOSING to every node, then their connections close
        if stats:                       # what the hub met, for whoever started it
            print("hub: " + ", ".join(f"{k} {v}" for k, v in stats.items()), file=sys.stderr, flush=True)
        sys.stdout.flush()
        os._exit(0)          # now: a server's shutdown would keep its client threads (and the bus) going ~0.5 s
    return 0


if __name__ == "__main__":
    sys.exit(main())
