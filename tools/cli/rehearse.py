"""``exohil rehearse``: firmware and plant as two processes over (virtual) CAN, the main job."""
from __future__ import annotations

from pathlib import Path

from exohil.bus.connect import BusConfigError, add_bus_arguments, add_transport_argument, resolve_args
from exohil.bus.recorder import LOG_FORMATS
from exohil.firmware.registry import check_arith
from exohil.tools.rig.closed_loop import control_steps
from exohil.tools.rig.errors import UserError
from exohil.tools.rig.hints import command
from exohil.tools.cli.options import (add_arith_option, add_check_options, add_length_options,
                                 add_scenario_option, finish_checks, load_check_file, with_length)
from exohil.tools.rig.progress import Progress
from exohil.tools.rig.options import RealTime, Recording, RehearsalOptions, RunHooks
from exohil.tools.rig.rehearsal import rehearse
from exohil.tools.rig.run_phases import process_started
from exohil.tools.rig.run_analysis import summary_text
from exohil.scenario.loader import load_scenario
from exohil.bus.node_process import DEFAULT_RT_PRIORITY, rt_priority


def add_subparser(sub) -> None:
    p = sub.add_parser("rehearse", help="run the firmware and the plant as two processes on a CAN bus")
    add_scenario_option(p)
    add_bus_arguments(p)
    add_transport_argument(p)
    p.add_argument("--realtime", action="store_true", help="SYNC every Ts by the wall clock (default: lock-step)")
    p.add_argument("--rt-priority", type=rt_priority, default=DEFAULT_RT_PRIORITY, metavar="N",
                   help=f"with --realtime: SCHED_FIFO priority 1-99 of the firmware's and plant's loops and the "
                        f"embedded bus's relay; 0 for the normal scheduler (default {DEFAULT_RT_PRIORITY}; where "
                        f"not permitted, one line and the normal scheduler; docs/timing.md)")
    p.add_argument("--pin-cpus", action="store_true",
                   help="with --realtime: the firmware on the last CPU, the plant on the first")
    p.add_argument("--keep-awake", action="store_true",
                   help="with --realtime: a SCHED_IDLE spinner per CPU keeps the CPUs from idling (a VM's idle vCPU "
                        "wakes late); costs every idle cycle (docs/timing.md)")
    add_arith_option(p)
    p.add_argument("--firmware-cmd", metavar="CMD",
                   help="run this command in place of exohil's firmware (a firmware that is not ours), with the "
                        "plant, logger and analysis around it; placeholders such as {interface}, {channel}, {brief}, "
                        "{c_library}, {python} are filled in, python-can's CAN_INTERFACE/CAN_CHANNEL are set "
                        "(docs/bus.md, 'A foreign firmware in rehearse')")
    p.add_argument("--no-rerun", action="store_true", help="do not record the run for the Rerun viewer")
    p.add_argument("--live", action="store_true", help="stream the recording to a Rerun viewer while the run goes "
                                                       "on (a window, or without a display the web viewer on "
                                                       "127.0.0.1, whose URL is printed); it keeps running after")
    p.add_argument("--out", default="out/rehearse", metavar="DIR",
                   help="run directory: bus.log, metrics.json, summary.txt, traces (default out/rehearse)")
    p.add_argument("--log-format", choices=LOG_FORMATS, default="log",
                   help="bus log format: candump .log (default), Vector .blf or .asc (python-can's Logger)")
    p.add_argument("--log-time", choices=("wall", "sim"), default="wall",
                   help="bus log timestamps: wall clock as received (default), or simulated time (lock-step "
                        "runs faster than real time; sim makes cantools plot show the run's own seconds)")
    add_length_options(p)
    add_check_options(p)
    p.set_defaults(run=run)


def run(args) -> int:
    checks = load_check_file(args, "rehearse")
    if args.log_time == "sim" and args.realtime:
        raise UserError("--log-time sim: a real-time run's wall clock is its simulated time; expected --log-time wall")
    scenario = with_length(args, load_scenario(args.scenario))
    if args.firmware_cmd is not None and args.arith != "float":
        raise UserError(f"--arith {args.arith}: the arithmetic is the foreign firmware's own; expected no --arith "
                        "with --firmware-cmd")
    check_arith(scenario.controller.name, args.arith)
    try:
        config = resolve_args(args, args.bus_transport)
    except BusConfigError as err:
        raise UserError(str(err)) from None
    out = Path(args.out)
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as err:
        raise UserError(f"--out {args.out}: cannot create: {err.strerror}") from None
    live_url = None
    if args.live:
        if args.no_rerun:
            raise UserError("--live: expected a recording (leave out --no-rerun)")
        from exohil.tools.rig.viewer import start_live_viewer
        live_url, where, pid = start_live_viewer(out)
        print(f"live: streaming to {where} (viewer pid {pid}; it keeps running after the run: "
              f"stop it with kill -- -{pid})", flush=True)
    options = RehearsalOptions(
        config, out, args.scenario, args.arith,
        RealTime(args.realtime, args.rt_priority, args.pin_cpus, args.keep_awake),
        Recording(not args.no_rerun, live_url, args.log_format, args.log_time),
        fail_on_ending=checks is None, process_started_s=process_started(), firmware_cmd=args.firmware_cmd)
    with Progress("rehearse", control_steps(scenario)) as progress:
        result = rehearse(scenario, options, RunHooks(progress, progress.phase, progress.write))
    print(summary_text(result))
    log = f"{out}/bus.{args.log_format}"
    print(f"wrote {out}/metrics.json, {out}/summary.txt, {log}, beside the bus's descriptions exohil.dbc and "
          f"drive.eds")
    if args.log_format == "log":
        print(f"decode the log: {command('decode', f'{out}/exohil.dbc', tool='cantools')} < {log}")
    if result.get("recording"):
        print(f"recording: {', '.join(result['recording']['files'])} in {out}; open with: {command('view', out)}")
    return finish_checks(args, "rehearse", checks, result)
