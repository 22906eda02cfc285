"""``python -m bus.serve``: the embedded bus as a process of its own, for runs that need the bus
server apart from the orchestrator (``exohil faults`` kills it to rehearse a bus loss; a user can
attach ``can.logger`` or ``can.viewer`` to it). Prints its URL on the first line of stdout, then
serves until SIGTERM or SIGINT. Listens on 127.0.0.1 only.
"""
from __future__ import annotations

import signal
import sys
import threading

from bus.embedded import EmbeddedBus


def main() -> int:
    done = threading.Event()
    for sig in (signal.SIGTERM, signal.SIGINT):
        signal.signal(sig, lambda *_: done.set())
    with EmbeddedBus() as bus:
        print(bus.url, flush=True)
        done.wait()
    return 0


if __name__ == "__main__":
    sys.exit(main())
