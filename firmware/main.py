"""``exohil firmware``: the controller as firmware runs it, one process on the bus.

NMT master and SYNC producer. Boot: wait for a heartbeat (boot-up or later) of both drives,
NMT start. Enable: SYNC,
read both statuswords, send each drive the next controlword of the CiA 402 sequence, until both
report Operation enabled (that SYNC is k = 0). Run: per cycle SYNC → both TPDO1 (the n-th TPDO1 of a drive answers the n-th SYNC; one
that comes after its SYNC's window is dropped as late) → ``cycle`` →
both RPDO1 and the diagnostics. Lock-step by default (the next SYNC follows the commands);
``--realtime``: SYNC every Ts by the wall clock. A cycle without feedback still steps the law,
on its own prediction (``ObserverMpc.step(k, None)``). Faults lead to the safe state (zero
torque, quick stop) and exit code 3. After the last cycle, the orderly end: zero torque while
enabled, CiA 402 Shutdown, NMT enter pre-operational to each drive, then the heartbeat stops.
Writes ``OUT/firmware_trace.npz`` and ``OUT/firmware.json``.
"""
from __future__ import annotations

import signal

EARLY_SIGNALS: list[int] = []      # SIGTERM / SIGINT that came during the imports, before main() ran
if __name__ == "__main__":         # a child of a rehearsal: armed before numpy, python-can and rerun load
    for _sig in (signal.SIGTERM, signal.SIGINT):
        signal.signal(_sig, lambda sig, _frame: EARLY_SIGNALS.append(sig))

import argparse  # noqa: E402 - after the early handler
import sys
import uuid
from pathlib import Path

import numpy as np

from exohil.bus.codec import Codec
from exohil.bus.outbox import Outbox
from exohil.bus.connect import BusConfigError, add_bus_arguments, bus_errors, open_bus, resolve_args, shutdown_quietly
from exohil.bus.node_process import (DEFAULT_RT_PRIORITY, add_verbose_option, configure_logging, apply_realtime_policy, close_recording, cpu_list,
                                     exit_fast, make_out_dir, rt_priority, write_outputs)
from exohil.dbc.cia402 import ControllerState
from exohil.firmware.arith.native import CompilerError
from exohil.firmware.gains import GainsError, load_gains
from exohil.firmware.registry import CONTROLLERS, ArithError, scenario_controller
from exohil.firmware.observer_mpc import ARITH_MODES
from exohil.firmware.qformats import FormatError
from exohil.model import strict_json
from exohil.model.timing_stats import bin_edges_us
from exohil.record.null_recorder import NullRecorder
from exohil.record.stage_budget import CallTimer, StageBudget
from exohil.record.reserved_file import write_reserved

from exohil.firmware.node import FirmwareNode, arith_summary, reference_for
from exohil.firmware.node_constants import SEND, STAGES, WALL_CLOCK_STAMPS, WIRE_ORDER_ECHO, log
from exohil.firmware.loop import Loop, bus_lost


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="exohil firmware", description="the controller firmware on a CAN bus")
    p.add_argument("--scenario", metavar="FILE", help="scenario TOML (default: the packaged default.toml)")
    p.add_argument("--gains", metavar="FILE", help="gains file (exohil gains); needed by the MPC controllers")
    p.add_argument("--out", metavar="DIR", help="write firmware_trace.npz and firmware.json here")
    p.add_argument("--realtime", action="store_true", help="SYNC every Ts by the wall clock (default: lock-step)")
    p.add_argument("--rt-priority", type=rt_priority, default=DEFAULT_RT_PRIORITY, metavar="N",
                   help=f"with --realtime: SCHED_FIFO priority 1-99 of the loop, 0 for the normal scheduler "
                        f"(default {DEFAULT_RT_PRIORITY}; not permitted: one line, normal scheduler)")
    p.add_argument("--cpus", type=cpu_list, metavar="LIST", help="with --realtime: run on these CPUs (e.g. 1 or 0,1; default any)")
    p.add_argument("--cycles", type=int, metavar="N", help="control periods to run (default: [run] cycles)")
    p.add_argument("--rrd", metavar="FILE", help="record the firmware's internals to this Rerun file")
    p.add_argument("--arith", choices=ARITH_MODES, default="float",
                   help="arithmetic of the observer + MPC law: float64, the bit-accurate fixed-point integer "
                        "model, the generated C step compiled with the host's gcc, or that C on an emulated "
                        "Cortex-M4 over a serial link (default float)")
    p.add_argument("--recording-id", help="Rerun recording id shared with the plant's file (default: new)")
    p.add_argument("--rerun-url", metavar="URL", help="with --rrd: also stream to the Rerun viewer at this URL, "
                                                      "with the run's blueprint")
    add_verbose_option(p)
    add_bus_arguments(p)
    return p


def timed(controller):
    """``controller`` with its arithmetic step (the compiled program's one call per cycle) timed
    at every call, where it has one (firmware.json ``arith.step_us``)."""
    run = getattr(controller, "run", None)
    if run is not None:
        run.step = CallTimer(run.step)
    return controller


class StopRequest:
    """SIGTERM / SIGINT from the first line of ``main``: noted until the loop exists, then the
    loop's ``stop`` (it ends in order: zero torque, drives released), so a signal during the
    imports, the gains or the boot still ends with firmware.json."""

    def __init__(self):
        self.requested, self.loop = bool(EARLY_SIGNALS), None
        for sig in (signal.SIGTERM, signal.SIGINT):
            signal.signal(sig, self)

    def __call__(self, *_):
        self.requested = True
        if self.loop is not None:
            self.loop.stop = True

    def attach(self, loop) -> None:
        self.loop = loop
        loop.stop = loop.stop or self.requested


def main(argv=None) -> int:
    stop = StopRequest()
    from exohil.scenario.loader import ScenarioError, load_scenario
    args = build_parser().parse_args(argv)
    configure_logging("firmware", args.verbose)
    out_error = make_out_dir(args.out, reserved=("firmware.json",))
    if out_error:
        print(f"error: {out_error}", file=sys.stderr)
        return 2
    try:
        scenario = load_scenario(args.scenario)
        if args.cycles is not None:
            scenario = scenario.with_cycles(args.cycles)
        name = scenario.controller.name
        gains = load_gains(args.gains) if args.gains else None
        if gains is None and CONTROLLERS[name].needs_gains:
            raise GainsError(f"controller {name!r} runs on a gains file: pass --gains FILE (exohil gains)")
        controller = timed(scenario_controller(scenario, gains, args.arith))
        config = resolve_args(args)
        echo = config.interface in WIRE_ORDER_ECHO         # our frames back in wire order
        bus = open_bus(config, **({"receive_own_messages": True} if echo else {}))
    except (ScenarioError, GainsError, BusConfigError, FormatError, ArithError, CompilerError) as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    log.info("bus %s, scenario %s, controller %s (%s), %s", config.describe(), scenario.source, name, args.arith,
             "real time" if args.realtime else "lock-step")
    budget = StageBudget(STAGES)
    outbox = Outbox(bus, budget, SEND)       # the system calls charged to their own stage of the budget
    node = FirmwareNode(scenario, controller, Codec(), outbox.send)
    node.budget, node.cork, node.flush = budget, outbox.cork, outbox.flush
    node.wire_echo = echo
    node.wall_stamps = not echo and config.interface in WALL_CLOCK_STAMPS
    node.controller_for = lambda lowered: timed(scenario_controller(lowered, gains, args.arith))
    reference_rad = reference_for(scenario)
    cycles = len(reference_rad)
    node.reference_rad = reference_rad
    recorder, recording_error = NullRecorder(), None
    if args.rrd:
        try:
            from exohil.record.styles import apply_styles
            if args.realtime:        # rerun-sdk in a process of its own: none of its work in the loop's
                from exohil.record.writer_process import RecordingClient
                recorder = RecordingClient(args.rrd, args.recording_id or uuid.uuid4().hex, wall_time=True,
                                           live_url=args.rerun_url, run_blueprint=bool(args.rerun_url))
            else:                    # lock-step: in process (a writer process costs the start-up a second
                from exohil.record.recorder import RunRecorder, lockstep_flush_every     # interpreter)
                from exohil.record.blueprint import run_blueprint
                recorder = RunRecorder(args.rrd, args.recording_id or uuid.uuid4().hex, live_url=args.rerun_url,
                                       blueprint=run_blueprint() if args.rerun_url else None,
                                       flush_every=lockstep_flush_every(args.rerun_url))
            recorder.states("/state/controller", [s.name for s in ControllerState])
            apply_styles(recorder, [f"/{j}/{kind}/{part}" for j in ("hip", "knee") for kind, part in (
                ("angle", "reference"), ("velocity", "reference"), ("angle", "measured"), ("angle", "estimated"),
                ("velocity", "estimated"), ("torque", "commanded"),
                ("torque", "saturated"), ("disturbance", "eso_estimate"))])
            recorder.state(0, 0.0, "/state/controller", "BOOT")
        except (OSError, RuntimeError) as err:      # a full disk: the run goes on without its recording
            log.error("error: recording off: %s", err)
            recorder, recording_error = NullRecorder(), str(err)
    loop = Loop(node, bus, scenario, args.realtime, recorder, reference_rad)
    os_policy = []
    if args.realtime:       # after the recorder's writer thread started: it stays on the normal scheduler
        os_policy = apply_realtime_policy(args.rt_priority, args.cpus)
        log.info("real time: %s", "; ".join(os_policy) or "normal scheduler (--rt-priority 0)")
    stop.attach(loop)                                 # SIGTERM / SIGINT end in order: zero torque, drives released
    code = 1
    try:
        code = loop.run(cycles)
        outbox.flush()                                # the last diagnostics
        if loop.timing is not None and loop.timing.lateness.n:
            h = loop.timing.lateness
            recorder.histogram(max(0, len(node.rows) - 1), (len(node.rows) - 1) * scenario.run.ts_s,
                               "/timing/sync_lateness_histogram", bin_edges_us(), h.counts)
    except bus_errors() as err:
        code = bus_lost(node, err)
    finally:
        code = code or (1 if recording_error else 0)
        if args.out:
            summary = {"exit_code": code, "controller": name, "realtime": args.realtime,
                       "arith": arith_summary(node.controller), **node.summary(loop.timing_summary(os_policy)),
                       "budget_us": budget.summary()}
            code = write_outputs(Path(args.out), (
                ("firmware.json", lambda p: write_reserved(p, strict_json.dumps(summary, indent=2))),
                ("firmware_trace.npz", lambda p: np.savez(p, **node.trace()))), code, log)
        code = close_recording(recorder, code, log)
        shutdown_quietly(bus)
    return code


if __name__ == "__main__":
    exit_fast(main())
