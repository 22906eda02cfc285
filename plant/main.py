"""``exohil plant``: the leg, the human and two emulated CiA 402 drives (and, with ``[torque_sensor]
present``, the interaction-torque sensor node), as one process on the bus.

The only loop of the plant side. Each frame in: NMT → drives; RPDO1 → controlword and target
torque; SYNC → (lock-step) integrate one Ts with the torques in force, then TPDO1/TPDO2 of both
drives; the controller's heartbeat → consumer timer. Until both drives are in Operation enabled
the leg falls under gravity from its initial pose, unpowered (``[plant] hold_until_enabled``
holds it still instead); the first SYNC that finds both enabled is k = 0. Writes its ground
truth to ``OUT/plant_trace.npz`` when it stops (SIGTERM, SIGINT, or the bus going away).
"""
from __future__ import annotations

import argparse
import signal
import sys
import uuid
from pathlib import Path

import numpy as np

from exohil.bus.codec import Codec
from exohil.bus.outbox import Outbox
from exohil.bus.connect import BusConfigError, add_bus_arguments, bus_errors, open_bus, resolve_args, shutdown_quietly
from exohil.dbc.cia402 import (JOINTS, DriveState)
from exohil.model import strict_json
from exohil.bus.node_process import (DEFAULT_RT_PRIORITY, add_verbose_option, configure_logging, IdleCollector, apply_realtime_policy, close_recording,
                                     cpu_list, exit_fast, make_out_dir, rt_priority, write_outputs)
from exohil.record.null_recorder import NullRecorder
from exohil.record.reserved_file import write_reserved
from exohil.record.stage_budget import StageBudget

from exohil.plant.node import PlantNode
from exohil.plant.node_constants import SEND, STAGES, log
from exohil.plant.loop import serve, write_scenario_text


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="exohil plant", description=(
        "the leg and two CiA 402 drives on a CAN bus. It serves as drives do, until SIGTERM or SIGINT "
        "(Ctrl-C), whatever --cycles says: the firmware ends a run, the drives stay on the bus; then it "
        "writes its outputs (--out). exohil rehearse starts and stops it"))
    p.add_argument("--scenario", metavar="FILE", help="scenario TOML (default: the packaged default.toml)")
    p.add_argument("--cycles", type=int, metavar="N", help="control periods the run lasts (default: [run] cycles): "
                                                           "the length of the human's and the reference's tables, a "
                                                           "run longer than the reference extends it; the plant "
                                                           "serves on after it (until SIGTERM)")
    p.add_argument("--out", metavar="DIR", help="write plant_trace.npz and plant.json here when stopping")
    p.add_argument("--rrd", metavar="FILE", help="record the plant's ground truth to this Rerun file")
    p.add_argument("--recording-id", help="Rerun recording id shared with the firmware's file (default: new)")
    p.add_argument("--rerun-url", metavar="URL", help="with --rrd: also stream to the Rerun viewer at this URL")
    p.add_argument("--realtime", action="store_true",
                   help="the firmware runs in real time: the loop asks for the real-time policy (--rt-priority, "
                        "--cpus), garbage is collected after each SYNC's answers, the recording is written by a "
                        "process of its own")
    p.add_argument("--rt-priority", type=rt_priority, default=DEFAULT_RT_PRIORITY, metavar="N",
                   help=f"with --realtime: SCHED_FIFO priority 1-99, 0 for the normal scheduler (default "
                        f"{DEFAULT_RT_PRIORITY})")
    p.add_argument("--cpus", type=cpu_list, metavar="LIST", help="with --realtime: run on these CPUs (default any)")
    add_verbose_option(p)
    add_bus_arguments(p)
    return p


def main(argv=None) -> int:
    from exohil.scenario.loader import ScenarioError, load_scenario
    args = build_parser().parse_args(argv)
    configure_logging("plant", args.verbose)
    out_error = make_out_dir(args.out, reserved=("plant.json",))
    if out_error:
        print(f"error: {out_error}", file=sys.stderr)
        return 2
    try:
        scenario = load_scenario(args.scenario)
        if args.cycles is not None:
            scenario = scenario.with_cycles(args.cycles)
        config = resolve_args(args)
    except (ScenarioError, BusConfigError) as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    if args.out:
        write_scenario_text(Path(args.out), args.scenario)
    stop = {"now": False}
    signal.signal(signal.SIGTERM, lambda *_: stop.update(now=True))
    recorder, recording_error = NullRecorder(), None
    if args.rrd:
        try:
            from exohil.record.styles import apply_styles
            if args.realtime:        # rerun-sdk in a process of its own: none of its work in the loop's
                from exohil.record.writer_process import RecordingClient
                recorder = RecordingClient(args.rrd, args.recording_id or uuid.uuid4().hex, live_url=args.rerun_url)
            else:                    # lock-step: in process (a writer process costs the start-up a second
                from exohil.record.recorder import RunRecorder, lockstep_flush_every     # interpreter)
                recorder = RunRecorder(args.rrd, args.recording_id or uuid.uuid4().hex, live_url=args.rerun_url,
                                       flush_every=lockstep_flush_every(args.rerun_url))
            for j in JOINTS:
                recorder.states(f"/state/drive_{j.lower()}", [s.value for s in DriveState])
            apply_styles(recorder, [f"/{j}/{kind}/{part}" for j in ("hip", "knee") for kind, part in (
                ("angle", "true"), ("torque", "applied"), ("disturbance", "human"))])
        except (OSError, RuntimeError) as err:      # a full disk: the run goes on without its recording
            log.error("error: recording off: %s", err)
            recorder, recording_error = NullRecorder(), str(err)
    # the node is built before it joins the bus (as a drive boots before it listens): frames sent
    # while it builds (its human-torque tables take a second) are not queued for it
    budget = StageBudget(STAGES)
    outbox = Outbox(None, budget, SEND)      # the system calls charged to their own stage of the budget
    node = PlantNode(scenario, Codec(), outbox.send, recorder)
    node.budget, node.cork, node.flush = budget, outbox.cork, outbox.flush
    try:
        bus = open_bus(config)
        outbox.attach(bus)
    except BusConfigError as err:
        recorder.close()
        print(f"error: {err}", file=sys.stderr)
        return 2
    log.info("bus %s, scenario %s", config.describe(), scenario.source)
    collector = IdleCollector(automatic=not args.realtime)     # the start-up's heap frozen on both clocks
    node.realtime = args.realtime
    if args.realtime:
        node.os_policy = apply_realtime_policy(args.rt_priority, args.cpus)
        log.info("real time: %s", "; ".join(node.os_policy) or "normal scheduler (--rt-priority 0)")
    code = 0
    try:
        serve(node, bus, scenario, stop, collector)
    except KeyboardInterrupt:
        pass
    except bus_errors() as err:             # the bus server went away, or the interface failed
        log.info("bus lost: %s: %s", type(err).__name__, err)
        node.bus_lost()
        code = 1
    finally:
        code = code or (1 if recording_error else 0)
        if args.out:
            code = write_outputs(Path(args.out), (
                ("plant.json", lambda p: write_reserved(p, strict_json.dumps(node.report()))),
                ("plant_trace.npz", lambda p: np.savez(p, **node.trace()))), code, log)
        code = close_recording(recorder, code, log)
        shutdown_quietly(bus)
    return code


if __name__ == "__main__":
    exit_fast(main())
