"""The third node of ``exohil faults``: a python-can client of its own on the rig's bus that
watches the firmware's diagnostics for the cycle and, at the row's cycle, sends what a second
SYNC producer, a second master, a babbling node or a spoofing node would, or signals a process.

Runs in a thread of the campaign (a ``during`` hook of :func:`tools.rig.rehearsal.rehearse`);
every wait is bounded in time. What it did, and when (cycle, wall clock), goes to ``report``.
"""
from __future__ import annotations

import os
import signal
import time

from exohil.bus.codec import Codec
from exohil.bus.connect import bus_errors, open_bus, shutdown_quietly
from exohil.bus.frames import raw_frame, remote_frame
from exohil.dbc.cia402 import DriveState, NmtCommand, statusword

NMT = {"stop": NmtCommand.STOP, "pre_operational": NmtCommand.ENTER_PRE_OPERATIONAL,
       "reset": NmtCommand.RESET_NODE}
WAIT_S = 60.0          # longest wait for the fault's cycle


def diag_cycle(codec: Codec, frame) -> int | None:
    """The firmware's cycle k a DIAG_Disturbance frame reports (sent at the end of cycle k), or
    None for any other frame."""
    if frame is None or frame.is_remote_frame or frame.arbitration_id != codec.message("DIAG_Disturbance").frame_id:
        return None
    decoded = codec.decode(frame)
    return int(decoded[1]["DiagCycle"]) if decoded else None


class Injector:
    def __init__(self, case, at_cycle: int, bus_server_pid: int | None = None):
        self.case, self.at_cycle, self.bus_server_pid = case, at_cycle, bus_server_pid
        self.codec = Codec()
        self.report: dict = {"injected": False}

    def __call__(self, run) -> None:
        """The hook: ``run`` is a :class:`tools.rig.rehearsal.RunHandle`."""
        try:
            bus = open_bus(run.bus)
        except Exception as err:                     # noqa: BLE001 - reported in the row, not raised
            self.report["error"] = f"injector bus: {err}"
            return
        try:
            cycle = self.wait_for_cycle(bus, run.procs)
            if cycle is None:
                self.report["error"] = f"the run never reached cycle {self.at_cycle}"
                return
            self.report.update(injected=True, cycle=cycle + 1, wall_s=time.time())
            self.act(bus, run.procs)
        except bus_errors() as err:
            self.report.setdefault("bus_error", f"{type(err).__name__}: {err}")
        finally:
            shutdown_quietly(bus)

    def wait_for_cycle(self, bus, procs) -> int | None:
        """The firmware's cycle k from DIAG_Disturbance, once k ≥ at_cycle − 1 (the fault then
        acts in cycle k + 1). A lock-step run goes at ~1000 cycles/s: only DIAG_Disturbance is
        decoded, and once the cycle is reached the frames already queued are read too, so that
        k is the run's latest cycle, not one of a backlog that an injector on a loaded machine
        fell behind on (``report["behind_cycles"]``: how far behind it was)."""
        end = time.monotonic() + WAIT_S

        def cycle_of(frame):
            return diag_cycle(self.codec, frame)

        while time.monotonic() < end and procs["firmware"].poll() is None:
            k = cycle_of(bus.recv(timeout=0.05))
            if k is None or k < self.at_cycle - 1:
                continue
            first = k
            for _ in range(100_000):                     # the backlog, bounded
                frame = bus.recv(timeout=0.0)
                if frame is None:
                    break
                k = max(k, cycle_of(frame) or k)
            self.report["behind_cycles"] = k - first
            return k
        return None

    def act(self, bus, procs) -> None:
        kind, *args = self.case.action
        enc = self.codec.encode
        if kind == "frames":
            frame = enc("SYNC", {"SyncCounter": 1}) if args[0] == "sync" else remote_frame(0x080)
            self.sent(bus, frame)
        elif kind == "babble":
            self.repeat(bus, raw_frame(0x001, bytes(8)), args[0], rate_hz=None)
        elif kind == "foreign_rpdo":
            self.repeat(bus, enc("RPDO1_Knee", {"Controlword_Knee": 0x000F, "TargetTorque_Knee": 500}), args[0],
                        rate_hz=100.0)
        elif kind == "nmt":
            self.sent(bus, enc("NMT", {"NmtCommand": int(NMT[args[0]]), "NmtNodeId": args[1]}))
        elif kind == "spoof":
            self.spoof_after_sync(bus, args[0])
        elif kind == "signal":
            self.signal(procs, *args)
        self.report["done_wall_s"] = time.time()

    def sent(self, bus, frame) -> None:
        """Send ``frame``; the first frame of the fault is noted (id, data, remote) so that the
        row finds it on the wire, in the bus log's order (``fault_campaign.wire_cycle``)."""
        sent_wall_s = time.time()
        bus.send(frame)
        self.report.setdefault("first_frame", [frame.arbitration_id, bytes(frame.data).hex(), frame.is_remote_frame,
                                               sent_wall_s])

    def repeat(self, bus, frame, duration_s: float, rate_hz: float | None) -> None:
        """``frame`` for ``duration_s``, at ``rate_hz`` or as fast as the bus takes it."""
        end, sent = time.monotonic() + duration_s, 0
        while time.monotonic() < end:
            self.sent(bus, frame)
            sent += 1
            if rate_hz:
                time.sleep(1.0 / rate_hz)
        self.report["frames_sent"] = sent

    def spoof_after_sync(self, bus, hip_deg: float) -> None:
        """A TPDO1 of the hip right after the next SYNC: in range, enabled, at ``hip_deg``."""
        end = time.monotonic() + 5.0
        while time.monotonic() < end:
            frame = bus.recv(timeout=0.05)
            decoded = self.codec.decode(frame) if frame is not None else None
            if decoded and decoded[0] == "SYNC":
                counts = round(hip_deg / 360.0 * 2 ** 20)
                self.sent(bus, self.codec.encode("TPDO1_Hip", {
                    "Statusword_Hip": statusword(DriveState.OPERATION_ENABLED), "PositionActual_Hip": counts,
                    "TorqueActual_Hip": 0}))
                return

    def signal(self, procs, target: str, sig: int, resume_s: float) -> None:
        pid = self.bus_server_pid if target == "bus" else procs[target].pid
        os.kill(pid, sig)
        if sig == signal.SIGSTOP:
            time.sleep(resume_s)
            os.kill(pid, signal.SIGCONT)
