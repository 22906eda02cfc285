"""``exohil replay DIR``: the firmware's control law run again on the feedback a rehearsal
recorded in its bus log, and its commands compared with the recorded ones, bit for bit."""
from __future__ import annotations

import json
from pathlib import Path

from exohil.bus.recorder import LOG_FORMATS, find_log, read_log
from exohil.firmware.gains import load_gains
from exohil.firmware.observer_mpc import ARITH_MODES
from exohil.firmware.registry import CONTROLLERS, check_arith
from exohil.tools.rig.errors import UserError
from exohil.tools.cli.options import add_json_option, write_json
from exohil.tools.rig.replay import replay
from exohil.scenario.loader import load_scenario


def add_subparser(sub) -> None:
    p = sub.add_parser("replay", help="run the firmware's law again on a recorded bus log; compare its commands")
    p.add_argument("directory", metavar="DIR", help="a rehearse run directory (its bus log, scenario.toml, gains.json)")
    p.add_argument("--log", metavar="FILE", help="the bus log (.log, .blf, .asc; default: the run's)")
    p.add_argument("--scenario", metavar="FILE", help="scenario (default: the run's scenario.toml)")
    p.add_argument("--gains", metavar="FILE", help="gains file of the firmware under test (default: the run's)")
    p.add_argument("--arith", choices=ARITH_MODES, help="arithmetic (default: the run's)")
    add_json_option(p, "the replay's result")
    p.set_defaults(run=run)


def run(args) -> int:
    out = Path(args.directory)
    if not out.is_dir():
        raise UserError(f"{args.directory}: not a run directory (exohil rehearse --out DIR)")
    log = Path(args.log) if args.log else find_log(out)
    if log is None or not log.exists():
        raise UserError(f"{args.log or args.directory}: no bus log (expected bus.{'/'.join(LOG_FORMATS)})")
    scenario_file = args.scenario or out / "scenario.toml"
    if not Path(scenario_file).exists():
        raise UserError(f"{scenario_file}: no scenario; pass --scenario FILE (the run's scenario)")
    scenario = load_scenario(scenario_file)
    name = scenario.controller.name
    fw_file = out / "firmware.json"
    recorded_arith = json.loads(fw_file.read_text()).get("arith", {}).get("mode") if fw_file.exists() else None
    arith = args.arith or {"float64": "float", "fixed": "fixed"}.get(recorded_arith, recorded_arith) or "float"
    check_arith(name, arith)
    gains_file = args.gains or (out / "gains.json" if CONTROLLERS[name].needs_gains else None)
    gains = load_gains(gains_file) if gains_file else None
    try:
        frames = list(read_log(log))
    except (OSError, ValueError) as err:
        raise UserError(f"{log}: cannot read the bus log: {err}") from None
    result = replay(frames, scenario, gains, arith)
    if result.cycles == 0:
        raise UserError(f"{log}: no control cycle in this log (no DIAG_Status in RUNNING)")
    print(f"replayed {result.cycles} control cycles of {log} ({name}, {arith})")
    d = result.first_difference
    if d is None:
        print("commands identical to the recorded ones, bit for bit")
    else:
        print(f"{result.differences} cycles differ; first at cycle {d['cycle']}, {d['joint'].lower()}: recorded "
              f"{d['recorded_permille']} ‰ ({d['recorded_nm']} N·m), replayed {d['replayed_permille']} ‰ "
              f"({d['replayed_nm']} N·m)")
    if args.json:
        write_json(args.json, {"log": str(log), "controller": name, "arith": arith, "cycles": result.cycles,
                               "identical": result.identical, "differences": result.differences,
                               "first_difference": d, "drive_units": result.drive_units})
    return 0 if result.identical else 1
