"""``exohil rehearse``: the firmware and the plant as two processes on one CAN bus.

Starts the embedded bus (unless another is configured), a candump logger, the plant process and
then the firmware process; shows progress by the SYNC frames on the bus; stops everything on
completion, on Ctrl-C and when a child dies; then computes the metrics from the plant's ground
truth, the bus statistics from the log, and writes ``metrics.json`` and ``summary.txt``.
"""
from __future__ import annotations

import contextlib
from collections import Counter
import json
import os
import shutil
import signal
import subprocess
import sys
import threading
import time
import uuid
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from exohil.bus.codec import Codec
from exohil.bus.connect import DEFAULT_BITRATE, BusConfig, child_args, open_bus, shutdown_quietly
from exohil.bus.embedded import EmbeddedBus
from exohil.bus.node_process import DEFAULT_RT_PRIORITY, cpus_kept_awake, make_out_dir, realtime_threads
from exohil.model.timing_stats import LogHistogram
from exohil.record.reserved_file import write_reserved
from exohil.bus.load import SENSOR_MESSAGES, load_at_period, load_from_counts, load_from_dbc
from exohil.bus.recorder import LOG_FORMATS, SYNC_ID, BusRecorder, find_log, log_path, read_log
from exohil.dbc.cia402 import JOINTS
from exohil.design.gains_builder import compute_gains
from exohil.firmware.arith.program import check_int64
from exohil.firmware.registry import CONTROLLERS
from exohil.firmware.step_program import controller_program
from exohil.model import strict_json
from exohil.model.metrics import classify_run, run_metrics, startup_samples
from exohil.model.reference import build_reference
from exohil.tools.closed_loop import control_steps
from exohil.tools.errors import RunError, UserError
from exohil.scenario.loader import default_scenario_text
from exohil.tools.run_overview import write_overview



def _child_bus_args(config: BusConfig, embedded: EmbeddedBus | None) -> list[str]:
    if embedded is not None:
        return ["-i", embedded.client_interface, "-c", embedded.client_channel]
    return child_args(config)


def _stop(proc: subprocess.Popen, timeout_s: float = 5.0) -> None:
    if proc.poll() is None:
        proc.terminate()
        try:
            proc.wait(timeout_s)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()


def _last_line(path: Path) -> str:
    lines = [l for l in path.read_text().splitlines() if l.strip()] if path.exists() else []
    return lines[-1] if lines else "(no output)"


def rehearse(scenario, scenario_path: str | None, config: BusConfig, out: Path, realtime: bool = False,
             progress=None, budget_s: float | None = None, rerun: bool = True, arith: str = "float",
             linger_s: float = 0.0, during=None, announce=None, fail_on_ending: bool = True,
             log_format: str = "log", log_time: str = "wall", live_url: str | None = None,
             rt_priority: int = DEFAULT_RT_PRIORITY, pin_cpus: bool = False, keep_awake: bool = False) -> dict:
    """Run the scenario over the bus with the firmware in arithmetic ``arith``; return the
    result document (also written to ``out``). With ``rerun`` both processes record into
    ``out/*.rrd`` under one recording id. ``linger_s``: keep the plant running this long after
    the firmware ended (e.g. past the drives' heartbeat consumer time, to see that they do not
    fault after an orderly end). ``during``: called in a thread with a :class:`RunHandle` once
    both processes are started (``exohil faults`` injects its faults from there). ``announce``:
    called with a line saying which bus is in use, once it is open (with the embedded bus's URL
    and a python-can logger command to attach to it). ``fail_on_ending``: raise :class:`RunError`
    when the run did not complete (off when ``--check`` judges the ending). ``log_format``: the
    bus log's format (``bus.log`` candump, ``bus.blf``, ``bus.asc``; python-can's Logger).
    ``log_time``: the log's timestamps, ``wall`` (as received) or ``sim`` (simulated time, for
    plotting a lock-step run with ``cantools plot``). ``live_url``: both processes also stream
    their recordings to the Rerun viewer there (``tools/live_viewer.py``). ``rt_priority`` (real
    time): SCHED_FIFO priority of the firmware's and plant's loops and the embedded bus's relay (0:
    the normal scheduler); ``pin_cpus``: the firmware on the last CPU, the plant on the first;
    ``keep_awake``: SCHED_IDLE spinners keep every CPU from idling (``docs/timing.md``)."""
    timeline = {"rehearse_called": time.time()}      # wall clock (s) of each phase: where the time goes
    writable_directory(out)
    recording_id = uuid.uuid4().hex
    name = scenario.controller.name
    child = ["--out", str(out)] + (["--scenario", str(Path(scenario_path).resolve())] if scenario_path else [])
    fw_extra = ["--arith", arith]
    plant_extra = []
    if realtime:
        fw_extra += ["--realtime", "--rt-priority", str(rt_priority)]
        plant_extra += ["--realtime", "--rt-priority", str(rt_priority)]
        if pin_cpus:
            cpus = sorted(os.sched_getaffinity(0))
            fw_extra += ["--cpus", str(cpus[-1])]
            plant_extra += ["--cpus", str(cpus[0])]
    if scenario.run.cycles:                  # both: a run longer than the reference extends it
        child += ["--cycles", str(scenario.run.cycles)]
    if CONTROLLERS[name].needs_gains:
        gains = compute_gains(name, scenario.params_for(name), scenario.run.ts_s,
                              timing=scenario.drives.timing)
        if max(gains.stability[j]["rho_implemented"] for j in ("hip", "knee")) >= 1.0:
            raise UserError(f"refused: controller {name}'s implemented loop is unstable (exohil gains shows why)")
        if arith == "fixed":                 # refuse here, in one line, what the firmware would refuse
            check_int64(controller_program(gains, scenario.leg, scenario.run.ts_s, scenario.actuators.limits_nm))
        fw_extra += ["--gains", str(out / "gains.json")]
    else:
        gains = None
    timeline["gains_computed"] = time.time()
    cycles = control_steps(scenario)
    budget_s = budget_s or 60.0 + cycles * (0.05 + (scenario.run.ts_s if realtime else 0.0))
    scenario_text = (Path(scenario_path).read_text(encoding="utf-8") if scenario_path else default_scenario_text())
    with _interrupts() as signals, run_directory_lock(out):
        return _rehearse(scenario, config, out, progress, budget_s, rerun, cycles, recording_id, child,
                         fw_extra, plant_extra, linger_s, signals, during, gains, announce, fail_on_ending,
                         log_format, scenario_text, log_time, live_url, timeline,
                         rt_priority if realtime else 0, keep_awake and realtime)


class _Signals:
    """SIGINT and SIGTERM during a rehearsal: while the children run they interrupt it (the
    children are then stopped in order); afterwards they are noted and the outputs still
    written, then the run reports the interruption."""

    def __init__(self):
        self.interrupting, self.received = True, False

    def __call__(self, *_):
        self.received = True
        if self.interrupting:
            raise KeyboardInterrupt


@contextlib.contextmanager
def _interrupts():
    handler = _Signals()
    try:
        previous = {sig: signal.signal(sig, handler) for sig in (signal.SIGINT, signal.SIGTERM)}
    except ValueError:                   # not the main thread: leave signals alone
        handler.interrupting = False
        yield handler
        return
    try:
        yield handler
    finally:
        for sig, old in previous.items():
            signal.signal(sig, old)


@dataclass
class RunHandle:
    """What a ``during`` hook of :func:`rehearse` gets: the child processes (by role), the bus
    for a client of its own, and the run directory."""
    procs: dict
    bus: BusConfig
    out: Path


def writable_directory(out: Path, reserved: tuple[str, ...] = ()) -> None:
    """Make ``out`` (and its parents), check that files can be made in it and take the room of
    the ``reserved`` files (``bus.node_process.make_out_dir``): one line if not."""
    error = make_out_dir(str(out), reserved)
    if error:
        raise UserError(error)


@contextlib.contextmanager
def run_directory_lock(out: Path):
    """One rehearsal per run directory: a second one on the same ``--out`` is refused in one
    line (``fcntl.flock`` on ``out/.lock``, released by the OS if this process dies)."""
    import fcntl
    lock = open(out / ".lock", "a+")
    try:
        fcntl.flock(lock, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except OSError:
        lock.seek(0)
        holder = lock.read().strip() or "another process"
        lock.close()
        raise UserError(f"--out {out}: in use by another rehearsal (pid {holder}); expected a directory of its own")
    try:
        lock.seek(0)
        lock.truncate()
        lock.write(str(os.getpid()))
        lock.flush()
        yield
    finally:
        lock.close()


def _rehearse(scenario, config, out, progress, budget_s, rerun, cycles, recording_id, child, fw_extra,
              plant_extra, linger_s, signals: _Signals, during, gains, announce, fail_on_ending, log_format,
              scenario_text, log_time, live_url, timeline: dict, relay_priority: int, keep_awake: bool) -> dict:
    status = {"plant": None, "firmware": None, "interrupted": False, "over_budget": False}
    writable_directory(out, ("metrics.json", "summary.txt"))   # their room first: a run that fills the
                                                                # disk still ends with them
    with contextlib.ExitStack() as stack:
        embedded = stack.enter_context(EmbeddedBus(transport=config.transport)) if config.is_embedded else None
        log_bus = embedded.local_bus() if embedded else open_bus(config)
        stack.callback(shutdown_quietly, log_bus)
        if announce:
            announce(f"bus: {config.describe()} at {embedded.url} (attach: python -m can.logger "
                     f"-i {embedded.client_interface} -c {embedded.client_channel})" if embedded
                     else f"bus: {config.describe()}")
        for old in [*out.glob("*.rrd"), *out.glob("*.rbl")]:    # the bus is open: this run replaces the last
            old.unlink()
        if gains is not None:
            (out / "gains.json").write_text(gains.to_json())
        (out / "scenario.toml").write_text(scenario_text)      # what ran, for exohil replay
        for fmt in LOG_FORMATS:                  # this run's log, in the format asked for
            log_path(out, fmt).unlink(missing_ok=True)
        recorder = stack.enter_context(BusRecorder(log_bus, log_path(out, log_format),
                                                   scenario.run.ts_s if log_time == "sim" else None))
        if relay_priority:           # real time: this process relays (embedded bus) and logs the bus
            timeline["os_policy"] = stack.enter_context(realtime_threads(relay_priority))
        if keep_awake:
            timeline["keep_awake"] = stack.enter_context(cpus_kept_awake())
        bus_args = _child_bus_args(config, embedded)
        timeline["bus_open"] = time.time()
        procs = {}
        try:
            for role, module, extra in (("plant", "exohil.plant.main", plant_extra),
                                        ("firmware", "exohil.firmware.main", fw_extra)):
                if rerun:
                    extra = [*extra, "--rrd", str(out / f"{role}.rrd"), "--recording-id", recording_id]
                    if live_url:
                        extra += ["--rerun-url", live_url]
                err = open(out / f"{role}.stderr.txt", "w")
                stack.callback(err.close)
                procs[role] = subprocess.Popen([sys.executable, "-m", module, *child, *bus_args, *extra],
                                               stdout=err, stderr=subprocess.STDOUT)
                stack.callback(_stop, procs[role])
            timeline["children_started"] = time.time()
            if during:                         # e.g. a fault injector: a node of its own on the same bus
                client = config if embedded is None else BusConfig(embedded.client_interface, embedded.client_channel,
                                                                    None, "flags")
                hook = threading.Thread(target=during, args=(RunHandle(procs, client, out),), daemon=True)
                hook.start()
                stack.callback(hook.join, 10.0)
            start = time.monotonic()
            while procs["firmware"].poll() is None:
                if procs["plant"].poll() is not None and status["plant"] is None:
                    status["plant"] = procs["plant"].returncode          # the firmware will safe-stop
                if time.monotonic() - start > budget_s:     # stopped below; the outputs still written
                    status["over_budget"] = budget_s
                    break
                if progress:
                    progress(min(max(recorder.syncs - 1, 0), cycles), cycles)
                time.sleep(0.05)
            status["firmware"] = procs["firmware"].returncode if not status["over_budget"] else None
            timeline["firmware_exited"] = time.time()
            if status["firmware"] not in FIRMWARE_ENDINGS and not status["over_budget"]:
                # a crash: the drives' heartbeat consumers must get their time to react, which is
                # what rehearsing a crash is for
                linger_s = max(linger_s, crash_linger_s(scenario, "--realtime" in fw_extra))
                status["crashed"] = True
            end_linger = time.monotonic() + linger_s
            while time.monotonic() < end_linger and procs["plant"].poll() is None:
                time.sleep(0.02)
            if progress:
                progress(cycles, cycles)
        except KeyboardInterrupt:
            status["interrupted"] = True
        finally:
            signals.interrupting = False       # from here on a signal is noted, the outputs still written
            if "firmware" in procs:            # first: it releases the drives while the plant still runs
                _stop(procs["firmware"], 10.0)
                if status["firmware"] is None:
                    status["firmware"] = procs["firmware"].returncode
            if "plant" in procs:
                _stop(procs["plant"])
                if status["plant"] is None:
                    status["plant"] = procs["plant"].returncode
    status["interrupted"] |= signals.received
    timeline["children_stopped"] = time.time()
    result = analyse(scenario, out, config)
    timeline["analysed"] = time.time()
    hist = (result.get("firmware", {}).get("timing") or {}).get("lateness_histogram")
    if hist and hist.get("count"):                    # real time: the lateness histogram, drawn
        from exohil.tools.figures import lateness_histogram_figure
        lateness_histogram_figure({"firmware's SYNCs": hist}, scenario.run.ts_s, out / "timing.png")
    if log_time == "sim" and "wall_frames_per_s" in result.get("bus", {}):
        del result["bus"]["wall_frames_per_s"], result["bus"]["wall_duration_s"]   # the log has no wall clock
    result.setdefault("bus", {})["log_time"] = log_time
    result["exit_codes"] = {"plant": status["plant"], "firmware": status["firmware"]}
    result["ending"] = ending(status, result.get("firmware", {}))
    if status.get("crashed"):
        result["crash"] = crash_reaction(result, timeline["firmware_exited"], scenario)
    if recorder.error:
        result["bus"]["logger_error"] = recorder.error      # bus.log ends where the bus was lost
    if embedded is not None and embedded.transport == "exohil":
        result["bus"]["frames_dropped_by_hub"] = embedded.dropped_frames   # for nodes that did not read in time
        result["bus"]["hub"] = embedded.hub_stats        # and what else it met: refused, malformed, accept errors
    result["recording"] = {"id": recording_id, "files": []} if rerun else None
    from_log = result.get("bus", {}).pop("timeline", {})            # the log's stamps: wall clock only with
    result["timeline"] = {**timeline, **(from_log if log_time == "wall" else {})}    # --log-time wall
    write_error = _write_outputs(out, result)            # first: the small files that say how it ended
    room = shutil.disk_usage(out).free
    need = 2 * sum(p.stat().st_size for p in out.glob("*.rrd")) + OVERVIEW_ROOM_BYTES
    if rerun and not write_error and room < need:       # rerun-sdk can hang on a disk that fills as it saves
        result["recording"]["error"] = f"overview not written: {room} bytes free, about {need} needed"
        write_error = _write_outputs(out, result)
    elif rerun and not write_error:
        try:
            write_overview(scenario, out, recording_id, config.bitrate or DEFAULT_BITRATE, summary_text(result))
        except (OSError, RuntimeError, ValueError) as err:   # rerun-sdk says a full disk as a RuntimeError,
                                                             # a log cut mid-line reads as a ValueError
            result["recording"]["error"] = f"overview not written: {err}"
        result["recording"]["files"] = sorted(p.name for p in [*out.glob("*.rrd"), *out.glob("*.rbl")])
        result["timeline"]["overview_written"] = time.time()
        write_error = _write_outputs(out, result)
    if write_error:
        raise RunError(write_error)
    if status["interrupted"] or signals.received:
        raise KeyboardInterrupt
    if status["over_budget"]:
        raise RunError(f"the run took longer than {budget_s:.0f} s (stopped; metrics.json says where it was); "
                       f"see {out}/firmware.stderr.txt")
    if not fail_on_ending:
        return result
    if status["firmware"] != 0:
        fw = result.get("firmware", {})
        why = fw.get("faults") or _last_line(out / "firmware.stderr.txt")
        raise RunError(f"firmware process exited with code {status['firmware']}: {why} (logs in {out})")
    if status["plant"] not in (0, -15, None):
        raise RunError(f"plant process exited with code {status['plant']}: "
                        f"{_last_line(out / 'plant.stderr.txt')} (logs in {out})")
    return result


#: the room the overview recording needs beyond twice the processes' recordings (bytes)
OVERVIEW_ROOM_BYTES = 1 << 20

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


def _write_outputs(out: Path, result: dict) -> str | None:
    """metrics.json and summary.txt (into the room reserved for them at the start); the line
    that says what could not be written, or None."""
    for name, text in (("metrics.json", lambda: strict_json.dumps(result)),
                       ("summary.txt", lambda: summary_text(result) + "\n")):
        try:
            write_reserved(out / name, text())
        except OSError as err:
            return f"cannot write {out / name}: {err.strerror or err} (the run's other outputs are in {out})"
    return None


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


def analyse(scenario, out: Path, config: BusConfig) -> dict:
    """Metrics (same layout as ``compare``) from the plant's ground truth, plus bus statistics."""
    name = scenario.controller.name
    doc = {"scenario": scenario.source, "ts_s": scenario.run.ts_s, "bus": {"interface": config.describe()}}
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
    bitrate = config.bitrate or DEFAULT_BITRATE
    simulated_s = doc.get("plant", {}).get("cycles", 0) * scenario.run.ts_s or None
    realtime = doc["firmware"].get("realtime")
    log = find_log(out)
    try:
        doc["bus"].update(bus_statistics(out, bitrate, simulated_s, scenario.torque_sensor.present,
                                         scenario.run.ts_s if realtime else None, scenario) if log else {})
    except (ValueError, OSError, EOFError):            # a log cut mid-line (a full disk)
        unreadable.append(log.name)
    return doc


def timing_lines(timing: dict, bus_timing: dict | None) -> list[str]:
    """A real-time run's timing figures (docs/timing.md), for the summary."""
    if not timing.get("sync_lateness_us"):
        return []
    fmt = lambda h: (f"p50 {h['p50']:.0f}, p99 {h['p99']:.0f}, p99.9 {h['p99.9']:.0f}, max {h['max']:.0f} µs"
                     if h else "none")
    m = timing["misses"]
    stall = timing.get("longest_stall_us")
    lines = [f"SYNC lateness (firmware): {fmt(timing['sync_lateness_us'])}; {timing['overruns']} overruns, "
             f"longest stall {'-' if stall is None else f'{stall / 1000:.1f}'} ms",
             f"missed cycles: {m['total']} ({m['isolated']} isolated, {m['in_runs']} in runs, longest run "
             f"{m['longest_run']}); recording dropped {timing.get('recording_dropped', 0)}"]
    if bus_timing:
        lines.append(f"on the bus log: SYNC period error {fmt(bus_timing['sync_period_error_us'])}; SYNC to both TPDO1 "
                     f"{fmt(bus_timing['sync_to_feedback_us'])}")
    lines.append(f"real time: {'; '.join(timing.get('os_policy') or ['normal scheduler (--rt-priority 0)'])}")
    return lines


def summary_text(result: dict) -> str:
    from exohil.tools.output import table2
    lines = [f"scenario {result['scenario']} over {result['bus']['interface']}"]
    if result.get("ending"):
        e = result["ending"]
        lines.append(f"ending: {e['kind']}" + (f" ({e['cause']})" if e.get("cause") else ""))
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
        arith = fw.get("arith", {})
        if arith.get("mode") == "fixed":
            sat = arith.get("saturations", {})
            lines.append(f"arithmetic: fixed point (integer model), {sum(sat.values())} saturations"
                         + (f" ({', '.join(f'{n} {c}' for n, c in sat.items())})" if sat else ""))
        elif arith:
            lines.append("arithmetic: float64")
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
    return "\n".join(lines)
