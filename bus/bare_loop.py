"""The bare lock-step loop over a bus transport: the rig's topology and frame count without the
rig. A master process sends its frames and the SYNC (one burst where the transport takes bursts,
its own frames echoed back, as the firmware does), a responder process answers every SYNC with
its frames (one burst, as the plant does), the master waits for all of them before the next
cycle, and the process that hosts the embedded bus logs every frame (python-can's Logger, as
``exohil rehearse`` does). Cycles/s of this loop is what the transport allows; ``exohil bench`` prints it next to
the rehearsal's lock-step rate over the same transport.

``python -m exohil.bus.bare_loop [--cycles N] [--transports remote,exohil]``
"""
from __future__ import annotations

import argparse
import multiprocessing
import sys
import tempfile
import time
from pathlib import Path

import can

from exohil.bus.embedded import TRANSPORTS, EmbeddedBus
from exohil.dbc.cia402 import SYNC_ID

#: frames per cycle of a default rehearsal at 2 ms (its bus log: 38 794 frames in 5 000 cycles, 7.8 per
#: cycle) and how they go, as the rig's nodes send them (bus/outbox.py): the firmware's two RPDO1, one
#: diagnostics frame (DIAG_Status, DIAG_Timing and DIAG_Disturbance each go every fifth period) and the
#: SYNC in one burst, with its own frames echoed back (receive_own_messages, as the firmware reads its
#: SYNC's place on the wire); the plant's two TPDO1 and two TPDO2 in one burst answering the SYNC
MASTER_FRAMES = 4
RESPONDER_FRAMES = 4


def _open(interface: str, channel: str, **kwargs):
    options = {"bursts": True} if interface == "exohil" else {}
    return can.Bus(interface=interface, channel=channel, ignore_config=True, **options, **kwargs)


def _send_all(bus, frames) -> None:
    burst = getattr(bus, "send_burst", None)
    if burst is not None:
        burst(frames)
    else:
        for m in frames:
            bus.send(m)


def _master(interface: str, channel: str, cycles: int, answers: int, frames: int, out) -> None:
    bus = _open(interface, channel, receive_own_messages=interface == "exohil")
    sync = can.Message(arbitration_id=SYNC_ID, data=b"\x01", is_extended_id=False)
    burst = [can.Message(arbitration_id=0x200 + i, data=bytes(8), is_extended_id=False) for i in range(frames - 1)]
    burst.append(sync)
    time.sleep(0.2)                                 # the responder is connected
    got = 0
    t0 = time.perf_counter()
    for k in range(cycles):
        _send_all(bus, burst)
        need = answers * (k + 1)
        deadline = time.perf_counter() + 1.0
        while got < need and time.perf_counter() < deadline:
            m = bus.recv(0.5)
            if m is not None and m.is_rx:             # the echoes of our own frames are not answers
                got += 1
        if got < need:
            break
    out.put({"cycles": k + 1 if got >= answers * (k + 1) else k, "seconds": time.perf_counter() - t0})
    bus.shutdown()


def _responder(interface: str, channel: str, frames: int, stop) -> None:
    bus = _open(interface, channel)
    answers = [can.Message(arbitration_id=0x180 + i, data=bytes(8), is_extended_id=False) for i in range(frames)]
    while not stop.is_set():
        m = bus.recv(0.2)
        if m is not None and m.arbitration_id == SYNC_ID:
            _send_all(bus, answers)
    bus.shutdown()


def bare_loop(transport: str, cycles: int = 2000) -> dict:
    """Cycles/s of the bare loop over the embedded bus with ``transport``, logged to a file."""
    ctx = multiprocessing.get_context("spawn")
    with tempfile.TemporaryDirectory() as tmp, EmbeddedBus(transport=transport) as embedded:
        log_bus = embedded.local_bus()
        logger = can.Logger(str(Path(tmp) / "bus.log"))
        notifier = can.Notifier(log_bus, [logger])
        out, stop = ctx.Queue(), ctx.Event()
        interface, channel = embedded.client_interface, embedded.client_channel
        responder = ctx.Process(target=_responder, args=(interface, channel, RESPONDER_FRAMES, stop), daemon=True)
        responder.start()
        time.sleep(0.1)
        master = ctx.Process(target=_master, args=(interface, channel, cycles, RESPONDER_FRAMES, MASTER_FRAMES, out),
                             daemon=True)
        master.start()
        result = out.get(timeout=120)
        master.join(5)
        stop.set()
        responder.join(5)
        notifier.stop()
        log_bus.shutdown()
        logged = sum(1 for _ in can.LogReader(str(Path(tmp) / "bus.log")))
    done = result["cycles"]
    return {"transport": transport, "cycles": done, "cycles_per_s": done / result["seconds"] if done else 0.0,
            "frames_per_cycle": MASTER_FRAMES + RESPONDER_FRAMES, "frames_logged": logged}


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="python -m exohil.bus.bare_loop", description=__doc__.splitlines()[0])
    p.add_argument("--cycles", type=int, default=2000)
    p.add_argument("--transports", default=",".join(TRANSPORTS))
    args = p.parse_args(argv)
    for t in args.transports.split(","):
        r = bare_loop(t, args.cycles)
        print(f"{t:<8} {r['cycles_per_s']:7.0f} cycles/s ({r['cycles']} cycles of {r['frames_per_cycle']} frames, "
              f"{r['frames_logged']} frames logged)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
