"""A run directory's analysis (what ``exohil rehearse`` writes at its end and ``exohil analyse``
recomputes for any run directory): the metrics from the plant's ground truth, the bus
statistics from the log, how the run ended, and the summary.

The rehearsal's own facts, which no file of the processes holds (exit codes, signals, the
hub's counters, the wall-clock timeline, the recording), are kept in ``run.json``; a run made
by hand has none, and its ending is then unknown (the firmware's state still says a lot).
"""
from __future__ import annotations

import copy
import dataclasses
import json
from collections import Counter
from pathlib import Path

import numpy as np

from exohil.bus.codec import Codec
from exohil.bus.connect import DEFAULT_BITRATE
from exohil.bus.load import SENSOR_MESSAGES, load_at_period, load_from_counts, load_from_dbc
from exohil.bus.recorder import SYNC_ID, find_log, read_log
from exohil.dbc.cia402 import JOINTS
from exohil.model.metrics import classify_run, run_metrics, startup_samples
from exohil.model.reference import build_reference
from exohil.model.timing_stats import LogHistogram
from exohil.tools.rig.closed_loop import control_steps
from exohil.tools.rig.run_phases import phases
from exohil.tools.rig.run_verdict import BY_HAND, run_verdict, verdict_lines

#: the firmware's own exit codes (DONE, a user's mistake before the bus, SAFE_STOP, BUS_LOST,
#: configuration failed, STOPPED); any other is a crash (a signal, an uncaught error)
FIRMWARE_ENDINGS = (0, 2, 3, 4, 5, 130)


def crash_reaction_s(drives, supervisor, realtime: bool) -> float:
    """When the drives (``[drives]``) must react to a dead firmware (``[supervisor]``), after
    its last heartbeat (s): their consumer time (1016h) in real time; in lock-step the SYNCs'
    silence they allow first (``lockstep_silence_s``) plus a heartbeat period (the last
    heartbeat can precede the last SYNC by one)."""
    if realtime:
        return drives.controller_timeout_s
    return max(drives.controller_timeout_s, drives.lockstep_silence_s + supervisor.heartbeat_period_s)


def crash_linger_s(scenario, realtime: bool = False) -> float:
    """How long the plant and the bus run on after a firmware crash: the drives' reaction
    time, their consumer time again and half a second, so that their reaction is seen."""
    return (crash_reaction_s(scenario.drives, scenario.supervisor, realtime)
            + scenario.drives.controller_timeout_s + 0.5)


def crash_reaction(result: dict, exited_wall_s: float, scenario) -> dict:
    """What the drives did after the firmware died (metrics.json ``crash``): per drive, the EMCY
    it sent and when its torque went off, from the firmware's last heartbeat on the bus (what
    the consumer counts from) and from the moment the rig saw the firmware gone."""
    plant = result.get("plant", {})
    last_hb = plant.get("last_controller_heartbeat_wall_s")
    drives = {}
    for j in ("hip", "knee"):
        off = next((e for e in plant.get("torque_off", []) if e["joint"].lower() == j
                    and e["wall_s"] >= (last_hb or exited_wall_s)), None)
        drives[j] = None if off is None else {
            "emcy": None if off.get("emcy") is None else f"0x{off['emcy']:04X}", "reason": off["reason"],
            "state": off["state"], "cycle": off["k"],
            "ms_after_last_heartbeat": None if last_hb is None else round(1000 * (off["wall_s"] - last_hb), 1),
            "ms_after_exit": round(1000 * (off["wall_s"] - exited_wall_s), 1)}
    realtime = bool(result.get("firmware", {}).get("realtime"))
    return {"firmware_exit_code": result["exit_codes"]["firmware"],
            "consumer_ms": 1000 * scenario.drives.controller_timeout_s,
            "expected_ms": round(1000 * crash_reaction_s(scenario.drives, scenario.supervisor, realtime), 1),
            "realtime": realtime,
            "linger_s": crash_linger_s(scenario, realtime), "drives": drives,
            "torque_off": all(d is not None for d in drives.values())}


def ending(status: dict, firmware: dict) -> dict:
    """How the run ended and why, for metrics.json: completed, interrupted, safe state, bus
    lost, configuration failed, plant died, firmware failed."""
    fw_code, plant_code = status["firmware"], status["plant"]
    if status["interrupted"]:
        if firmware.get("state") == "STOPPED":
            return {"kind": "interrupted", "cause": "SIGINT or SIGTERM to exohil rehearse; the firmware released "
                                                    "the drives (STOPPED)"}
        return {"kind": "interrupted", "cause": "SIGINT or SIGTERM to exohil rehearse; the firmware's state: "
                                                f"{firmware.get('state', 'no firmware.json')}"}
    if status.get("over_budget"):
        state = firmware.get("state", "no firmware.json")
        return {"kind": "over budget", "cause": f"the run took longer than {status['over_budget']:.0f} s of wall "
                                                f"time; the firmware was stopped ({state})"}
    if fw_code == 0:
        return {"kind": "completed", "cause": ""}
    if fw_code == 1 and firmware.get("state") == "DONE":      # it ran to its end, then could not write
        return {"kind": "completed, outputs incomplete",
                "cause": "the firmware (and the plant: exit code " f"{plant_code}) could not write every output; "
                         "their stderr says which"}
    if firmware.get("state") == "SAFE_STOP":
        kind = "safe state"
    elif firmware.get("state") == "BUS_LOST":
        kind = "bus lost"
    elif firmware.get("state") == "CONFIG_FAILED":
        kind = "configuration failed"
    elif plant_code not in (None, 0, -15):
        kind = "plant died"
    else:
        kind = "firmware failed"
    cause = firmware.get("faults") or firmware.get("config_error") or f"firmware exit code {fw_code}"
    if plant_code not in (None, 0, -15):
        cause += f"; plant exit code {plant_code}"
    return {"kind": kind, "cause": cause}


class BusSideTiming:
    """A real-time run's timing as the bus stamped it (the embedded bus stamps each frame as it
    relays it; SocketCAN as the kernel receives it): SYNC period, and SYNC to the last of the
    drives' TPDO1 (the feedback latency on the bus), in bounded memory."""

    def __init__(self, ts_s: float, codec: Codec):
        self.ts_s = ts_s
        self.feedback_ids = {codec.db.get_message_by_name(f"TPDO1_{j}").frame_id for j in JOINTS}
        self.period_error, self.latency = LogHistogram(), LogHistogram()     # |period - Ts|, µs
        self.gaps = 0                  # SYNC periods longer than 1.5·Ts
        self.last_sync = None
        self.waiting: set[int] = set()

    def frame(self, msg) -> None:
        t = msg.timestamp
        if msg.arbitration_id == SYNC_ID:
            if self.last_sync is not None:
                period = t - self.last_sync
                self.period_error.add(1e6 * abs(period - self.ts_s))
                self.gaps += period > 1.5 * self.ts_s
            self.last_sync, self.waiting = t, set(self.feedback_ids)
        elif msg.arbitration_id in self.waiting:
            self.waiting.discard(msg.arbitration_id)
            if not self.waiting:
                self.latency.add(1e6 * (t - self.last_sync))

    def summary(self) -> dict:
        return {"sync_period_error_us": self.period_error.summary(), "sync_to_feedback_us": self.latency.summary(),
                "periods_over_1_5_ts": self.gaps}


def bus_statistics(out: Path, bitrate: int, simulated_s: float, sensor: bool = False,
                   realtime_ts_s: float | None = None, scenario=None) -> dict:
    """Frames per message and load: from the DBC at the scenario's period and heartbeat times
    (``bus.load.load_at_period``; the torque sensor's messages only with ``sensor``), and from
    the log over the simulated time it covers (lock-step runs faster than real time: the
    wall-clock rate is reported apart). ``realtime_ts_s``: a real-time run's period; adds its
    timing from the log's stamps (``BusSideTiming``)."""
    codec = Codec()
    counts, per_message, last_arith = Counter(), {}, None     # one pass, nothing kept per frame
    first = last = first_sync = last_sync = None
    bus_timing = BusSideTiming(realtime_ts_s, codec) if realtime_ts_s else None
    log = find_log(out)
    for msg in read_log(log):
        t = msg.timestamp
        if bus_timing:
            bus_timing.frame(msg)
        first = t if first is None else min(first, t)
        last = t if last is None else max(last, t)
        counts[(msg.arbitration_id, len(msg.data))] += 1
        if msg.arbitration_id == SYNC_ID:
            first_sync = t if first_sync is None else first_sync
            last_sync = t
        decoded = codec.decode(msg)
        key = decoded[0] if decoded else "(not in the DBC)"
        per_message[key] = per_message.get(key, 0) + 1
        if key == "DIAG_Arith":
            last_arith = decoded[1]
    span = (last - first) if counts else 0.0                 # of the log's own stamps
    wall = load_from_counts(counts, span, bitrate)
    timeline = {"first_frame": first, "first_sync": first_sync, "last_sync": last_sync} if first_sync else {}
    frames = sum(counts.values())
    return {"timeline": timeline, "log": log.name, "frames": frames, "frames_per_message": dict(sorted(per_message.items())),
            "undecodable_frames": codec.ignored_total,
            "from_log": {k: v for k, v in load_from_counts(counts, span if simulated_s is None else simulated_s,
                                                           bitrate).items() if k != "frames_by_id"},
            "from_dbc": dbc_load(codec.db, bitrate, scenario, sensor),
            "last_diag_arith": {k: (v if isinstance(v, (int, float)) else str(v)) for k, v in last_arith.items()}
            if last_arith else None,
            "wall_frames_per_s": wall["frames_per_s"], "wall_duration_s": wall["duration_s"],
            **({"timing": bus_timing.summary()} if bus_timing else {})}


def dbc_load(db, bitrate: int, scenario, sensor: bool) -> dict:
    """The DBC's load at the scenario's SYNC period and heartbeat times (the DBC's own cycle
    times, made for Ts = 10 ms, without a scenario)."""
    exclude = () if sensor else SENSOR_MESSAGES
    if scenario is None:
        return load_from_dbc(db, bitrate, exclude=exclude)
    heartbeats = {"HB_Controller": scenario.supervisor.heartbeat_period_s,
                  "HB_Sensor": scenario.torque_sensor.heartbeat_period_s,
                  **{f"HB_{j}": scenario.drives.heartbeat_period_s for j in JOINTS}}
    return {**load_at_period(db, bitrate, scenario.run.ts_s, heartbeats, exclude), "ts_s": scenario.run.ts_s}


def _read_json(path: Path, unreadable: list) -> dict:
    """A process's JSON output, {} if it is missing; one that does not read back is noted."""
    if not path.exists():
        return {}
    try:
        return json.loads(path.read_text())
    except (OSError, ValueError):
        unreadable.append(path.name)
        return {}


#: the rehearsal's own facts about a run, beside its outputs
FACTS_FILE = "run.json"


def read_facts(out: Path) -> dict:
    """``run.json`` of a run directory; {} for a run made by hand (or one that did not write it)."""
    return _read_json(Path(out) / FACTS_FILE, [])


def run_scenario(out: Path, facts: dict, scenario_path: str | None = None):
    """The scenario a run ran, as its directory says: ``scenario_path``, else ``OUT/scenario.toml``
    (written by rehearse and by the plant), else the packaged default; at the length it ran
    (``run.json``'s ``cycles``, else the plant's ``run_cycles``) and named as it was. Returns the
    scenario and a note when the default had to stand in (None otherwise)."""
    from exohil.scenario.loader import load_scenario
    path = scenario_path or (str(out / "scenario.toml") if (out / "scenario.toml").exists() else None)
    scenario = load_scenario(path)
    cycles = facts.get("cycles", _read_json(out / "plant.json", []).get("run_cycles"))
    if cycles:
        scenario = scenario.with_cycles(cycles)
    if facts.get("scenario_source") and not scenario_path:
        scenario = dataclasses.replace(scenario, source=facts["scenario_source"])
    note = None if path else f"no scenario.toml in {out}: the packaged default scenario (--scenario FILE says which ran)"
    return scenario, note


def run_document(scenario, out: Path, facts: dict, analysed: dict | None = None) -> dict:
    """The run's ``metrics.json``: :func:`analyse` of its files with the rehearsal's ``facts``
    (``run.json``: ``bus_interface``, ``bitrate``, ``log_time``, ``status`` with the exit codes,
    ``logger_error``, ``hub``, ``recording``, ``timeline``); the same document from the same
    files and facts, whoever computes it (``exohil rehearse`` at its end, ``exohil analyse``).
    ``analysed``: :func:`analyse`'s document of these files, if already made (it is copied)."""
    result = copy.deepcopy(analysed) if analysed is not None else analyse(
        scenario, out, facts.get("bus_interface", "a bus of its own (a run by hand)"), facts.get("bitrate") or DEFAULT_BITRATE,
        facts.get("realtime"))
    bus, status = result.setdefault("bus", {}), facts.get("status")
    log_time = facts.get("log_time", "wall")
    if log_time == "sim" and "wall_frames_per_s" in bus:
        del bus["wall_frames_per_s"], bus["wall_duration_s"]      # the log has no wall clock
    bus["log_time"] = log_time
    if status is not None:
        result["exit_codes"] = {"plant": status["plant"], "firmware": status["firmware"]}
        result["ending"] = ending(status, result.get("firmware", {}))
        if status.get("crashed"):
            result["crash"] = crash_reaction(result, facts["timeline"]["firmware_exited"], scenario)
    if facts.get("logger_error"):
        bus["logger_error"] = facts["logger_error"]              # bus.log ends where the bus was lost
    if facts.get("hub") is not None:
        bus["frames_dropped_by_hub"] = facts["hub"].get("dropped", 0)   # for nodes that did not read in time
        bus["hub"] = facts["hub"]            # and what else it met: refused, malformed, accept errors
    if "recording" in facts:
        result["recording"] = facts["recording"]
    if facts.get("foreign_firmware"):
        result["foreign_firmware"] = facts["foreign_firmware"]
    from_log = bus.pop("timeline", {})                 # the log's stamps: wall clock only with --log-time wall
    result["timeline"] = {**facts.get("timeline", {}), **(from_log if log_time == "wall" else {})}
    result["phases_s"] = phases(result["timeline"])
    result["verdict"] = run_verdict(result)
    return result


def analyse(scenario, out: Path, bus_interface: str, bitrate: int = DEFAULT_BITRATE,
            realtime: bool | None = None) -> dict:
    """Metrics (same layout as ``compare``) from the plant's ground truth, plus bus statistics;
    a real-time run's timing on the bus log where ``firmware.json`` says so or, for a firmware
    that writes none (a foreign one), ``realtime``."""
    name = scenario.controller.name
    doc = {"scenario": scenario.source, "ts_s": scenario.run.ts_s, "bus": {"interface": bus_interface}}
    unreadable = doc["unreadable_outputs"] = []       # written only in part (a full disk, a killed process)
    doc["firmware"] = _read_json(out / "firmware.json", unreadable)
    plant_doc = _read_json(out / "plant.json", unreadable)
    if "cycles" in plant_doc:              # rows the plant recorded, the orderly end included
        plant_doc["recorded_cycles"] = plant_doc.pop("cycles")
    trace_file = out / "plant_trace.npz"
    try:
        t = np.load(trace_file) if trace_file.exists() else None
        t = t if t is None else {key: t[key] for key in ("k", "true_rad", "applied_nm")}
    except (OSError, ValueError, KeyError, EOFError):
        unreadable.append(trace_file.name)
        t = None
    if t is not None:
        ref = build_reference(scenario)
        k = t["k"]
        reference = np.array([ref.sample(i * scenario.run.ts_s)[0] for i in k]).reshape(-1, 2)
        cycles = min(len(k), control_steps(scenario))
        if cycles:
            m = run_metrics(reference[:cycles] - t["true_rad"][:cycles], t["applied_nm"][:cycles],
                            scenario.actuators.limits_nm, ts_s=scenario.run.ts_s,
                            startup=startup_samples(scenario.run.start_blend_s, scenario.run.ts_s))
            doc["controllers"] = {name: {**m, "verdict": classify_run(m)}}
        doc["plant"] = {**plant_doc, "cycles": int(cycles)}
    simulated_s = doc.get("plant", {}).get("cycles", 0) * scenario.run.ts_s or None
    realtime = doc["firmware"].get("realtime", realtime)
    log = find_log(out)
    try:
        doc["bus"].update(bus_statistics(out, bitrate, simulated_s, scenario.torque_sensor.present,
                                         scenario.run.ts_s if realtime else None, scenario) if log else {})
    except (ValueError, OSError, EOFError):            # a log cut mid-line (a full disk)
        unreadable.append(log.name)
    return doc


def _histogram_text(h: dict) -> str:
    return f"p50 {h['p50']:.0f}, p99 {h['p99']:.0f}, p99.9 {h['p99.9']:.0f}, max {h['max']:.0f} µs" if h else "none"


def bus_timing_line(bus_timing: dict) -> str:
    """A real-time run's timing as the bus log has it (any firmware's, ours or a foreign one)."""
    return (f"on the bus log: SYNC period error {_histogram_text(bus_timing['sync_period_error_us'])}; SYNC to both "
            f"TPDO1 {_histogram_text(bus_timing['sync_to_feedback_us'])}")


def timing_lines(timing: dict, bus_timing: dict | None) -> list[str]:
    """A real-time run's timing figures (docs/timing.md), for the summary."""
    if not timing.get("sync_lateness_us"):
        return []
    m = timing["misses"]
    stall = timing.get("longest_stall_us")
    lines = [f"SYNC lateness (firmware): {_histogram_text(timing['sync_lateness_us'])}; {timing['overruns']} overruns, "
             f"longest stall {'-' if stall is None else f'{stall / 1000:.1f}'} ms",
             f"missed cycles: {m['total']} ({m['isolated']} isolated, {m['in_runs']} in runs, longest run "
             f"{m['longest_run']}); recording dropped {timing.get('recording_dropped', 0)}"]
    if bus_timing:
        lines.append(bus_timing_line(bus_timing))
    lines.append(f"real time: {'; '.join(timing.get('os_policy') or ['normal scheduler (--rt-priority 0)'])}")
    return lines


ARITH_NAMES = {"float": "float64", "fixed": "fixed point (the Python integer model)",
               "c": "fixed point (the generated C step)",
               "m4": "fixed point (the generated C step on an emulated Cortex-M4, over its serial link)"}


def arith_lines(arith: dict) -> list[str]:
    """The firmware's arithmetic, its saturations, the C step's build and the step's µs per call."""
    if not arith:
        return []
    line = f"arithmetic: {ARITH_NAMES.get(arith['mode'], arith['mode'])}"
    if "saturations" in arith:
        sat = arith["saturations"]
        line += f", {sum(sat.values())} saturations" + (f" ({', '.join(f'{n} {c}' for n, c in sat.items())})"
                                                        if sat else "")
    step = arith.get("step_us")
    if step:
        line += f"; step {step['median']:.1f} µs per call (median, p99 {step['p99']:.1f}, {step['calls']} calls)"
    lines = [line]
    build = arith.get("c_build")
    if build:
        how = f"compiled in {build['compile_ms']:.0f} ms" if build["compiled"] else "from the cache"
        lines.append(f"  C step: {build['library']} ({build['compiler_version']}, {build['flags']}; {how})")
    m4 = arith.get("m4")
    if m4:
        lo, hi = m4["estimated_us_at_168_mhz"]
        lines.append(f"  on {m4['machine']}: {m4['instructions_median']} instructions per step (median, "
                     f"{m4['instructions_min']}-{m4['instructions_max']}), about {lo:.0f}-{hi:.0f} µs on a 168 MHz "
                     f"Cortex-M4 (an estimate, not a board measurement)")
    return lines


def summary_text(result: dict) -> str:
    from exohil.tools.rig.report import table2
    lines = [f"scenario {result['scenario']} over {result['bus']['interface']}"]
    if result.get("ending"):
        e = result["ending"]
        lines.append(f"ending: {e['kind']}" + (f" ({e['cause']})" if e.get("cause") else ""))
    else:
        lines.append(f"ending: {BY_HAND}; the firmware's state: "
                     f"{result.get('firmware', {}).get('state', 'no firmware.json')}")
    if result.get("crash"):
        c = result["crash"]
        lines.append(f"crash rehearsal: the firmware exited with {c['firmware_exit_code']}; " + "; ".join(
            f"{j} drive: " + ("torque still on" if d is None else
                              f"EMCY {d['emcy']}, torque off {d['ms_after_last_heartbeat']} ms after the last "
                              f"heartbeat (due by {c['expected_ms']:g} ms"
                              + ("" if c["realtime"] else ", lock-step") + ")") for j, d in c["drives"].items()))
    if result.get("unreadable_outputs"):
        lines.append(f"outputs that did not read back: {', '.join(result['unreadable_outputs'])}")
    if "controllers" in result:
        lines.append(table2({n: m for n, m in result["controllers"].items()}))
    if result.get("foreign_firmware"):
        f = result["foreign_firmware"]
        lines.append(f"firmware: a foreign one, {f['command']!r} (exit code "
                     f"{(result.get('exit_codes') or {}).get('firmware')}; its output in firmware.stderr.txt)")
        if result.get("bus", {}).get("timing"):
            lines.append(bus_timing_line(result["bus"]["timing"]))
    fw = result.get("firmware", {})
    if fw:
        ct = fw.get("compute_us", {})
        lines.append(f"firmware: {fw.get('state')}, {fw.get('cycles')} cycles, {fw.get('deadline_misses')} deadline "
                     f"misses, compute median {ct.get('median', float('nan')):.1f} µs, p99 {ct.get('p99', float('nan')):.1f}"
                     f" µs, max {ct.get('max', float('nan')):.1f} µs")
        lines += timing_lines(fw.get("timing") or {}, result.get("bus", {}).get("timing"))
        lines += [f"drive fallback: node {f['node']} {f['object']}"
                  + (f" (abort {f['abort']})" if f.get("abort") else "") + f": {f['fallback']}"
                  for f in (fw.get("drive_config") or {}).get("fallbacks", [])]
        if fw.get("faults"):
            lines.append(f"faults: {fw['faults']}")
        lines += arith_lines(fw.get("arith", {}))
    b = result.get("bus", {})
    if "frames" in b:
        lg = b["from_log"]
        lines.append(f"bus: {b['frames']} frames logged ({b['log']}), {b['undecodable_frames']} not in the DBC")
        if b.get("logger_error"):
            lines.append(f"  the log ends early: its bus reported {b['logger_error']}")
        if b.get("frames_dropped_by_hub"):
            lines.append(f"  {b['frames_dropped_by_hub']} frames dropped by the exohil hub for nodes that did not "
                         "read in time (their receive buffers were full)")
        lines.append("  " + ", ".join(f"{n} {c}" for n, c in b["frames_per_message"].items()))
        d = b["from_dbc"]
        at = f" at Ts = {1000 * d['ts_s']:g} ms" if "ts_s" in d else ""
        lines.append(f"  load at {d['bitrate']} bit/s: {d['load_nominal_pct']:.1f} % nominal, {d['load_worst_pct']:.1f} % "
                     f"worst case (bit stuffing) from the DBC{at}; {lg['load_nominal_pct']:.1f} % / "
                     f"{lg['load_worst_pct']:.1f} % from the log over {lg['duration_s']:.2f} s of simulated time")
        if "wall_frames_per_s" in b:
            lines.append(f"  wall clock: {b['wall_frames_per_s']:.0f} frames/s over {b['wall_duration_s']:.2f} s")
        else:
            lines.append("  log stamped in simulated time (--log-time sim)")
    return "\n".join(lines + verdict_lines(result))
