"""``python -m exohil.bus.serve``: the embedded bus as a process of its own, for runs that need the bus
server apart from the orchestrator (``exohil faults`` kills and stops it to rehearse a bus loss;
a user can attach ``can.logger`` or ``can.viewer`` to it). Prints its URL on the first line of
stdout, then serves until SIGTERM or SIGINT, on which it ends at once: every connection closes
and each client sees the bus lost. Listens on 127.0.0.1 only.
"""
from __future__ import annotations

import os
import signal
import sys
import threading

from exohil.bus.embedded import EmbeddedBus


def main() -> int:
    done = threading.Event()
    for sig in (signal.SIGTERM, signal.SIGINT):
        signal.signal(sig, lambda *_: done.set())
    with EmbeddedBus() as bus:
        print(bus.url, flush=True)
        done.wait()
        sys.stdout.flush()
        os._exit(0)          # now: a server's shutdown would keep its client threads (and the bus) going ~0.5 s
    return 0


if __name__ == "__main__":
    sys.exit(main())
