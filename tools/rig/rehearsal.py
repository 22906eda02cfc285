"""``exohil rehearse``: the firmware and the plant as two processes on one CAN bus.

Starts the embedded bus (unless another is configured), a candump logger, the plant process and
then the firmware process; shows progress by the SYNC frames on the bus; stops everything on
completion, on Ctrl-C and when a child dies; then computes the metrics from the plant's ground
truth, the bus statistics from the log, and writes ``metrics.json`` and ``summary.txt``.
"""
from __future__ import annotations

import contextlib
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

from exohil.bus.connect import DEFAULT_BITRATE, BusConfig, child_args, open_bus, shutdown_quietly
from exohil.bus.embedded import EmbeddedBus
from exohil.bus.node_process import DEFAULT_RT_PRIORITY, cpus_kept_awake, make_out_dir, realtime_threads
from exohil.record.reserved_file import write_reserved
from exohil.bus.phases import PhaseWatcher
from exohil.bus.recorder import LOG_FORMATS, BusRecorder, log_path
from exohil.design.gains_builder import compute_gains
from exohil.firmware.arith.program import check_int64
from exohil.firmware.registry import CONTROLLERS
from exohil.firmware.step_program import controller_program
from exohil.model import strict_json
from exohil.tools.rig.closed_loop import control_steps
from exohil.tools.rig.errors import RunError, UserError
from exohil.scenario.loader import default_scenario_text
from exohil.tools.rig.hints import command
from exohil.tools.rig.run_overview import write_overview
from exohil.tools.rig.run_analysis import (FACTS_FILE, FIRMWARE_ENDINGS, analyse, crash_linger_s, run_document,
                                       summary_text)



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
             rt_priority: int = DEFAULT_RT_PRIORITY, pin_cpus: bool = False, keep_awake: bool = False,
             phase=None) -> dict:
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
    their recordings to the Rerun viewer there (``tools/rig/viewer.py``). ``rt_priority`` (real
    time): SCHED_FIFO priority of the firmware's and plant's loops and the embedded bus's relay (0:
    the normal scheduler); ``pin_cpus``: the firmware on the last CPU, the plant on the first;
    ``keep_awake``: SCHED_IDLE spinners keep every CPU from idling (``docs/timing.md``).
    ``phase``: called with a line for each start-up phase (gains, boot, SDO configuration,
    enable: read off the bus, ``bus/phases.py``) and for the analysis after the run."""
    phase = phase or (lambda text: None)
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
        phase(f"gains: {name}'s observer and MPC gains for Ts = {1000 * scenario.run.ts_s:g} ms, "
              f"drives {scenario.drives.rpdo_apply}")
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
                         rt_priority if realtime else 0, keep_awake and realtime, phase)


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


#: the bus's descriptions, copied beside every run's bus log: the run directory decodes alone
DESCRIPTIONS = ("exohil.dbc", "drive.eds")


def copy_descriptions(out: Path) -> None:
    """``exohil.dbc`` (cantools, CANoe, SavvyCAN) and ``drive.eds`` (the drives' object
    dictionary, canopen) into ``out``, as the packaged ones."""
    from importlib import resources
    for name in DESCRIPTIONS:
        (out / name).write_bytes(resources.files("exohil.dbc").joinpath(name).read_bytes())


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
              scenario_text, log_time, live_url, timeline: dict, relay_priority: int, keep_awake: bool,
              phase) -> dict:
    status = {"plant": None, "firmware": None, "interrupted": False, "over_budget": False}
    writable_directory(out, ("metrics.json", "summary.txt", FACTS_FILE))   # their room first: a run that fills the
                                                                # disk still ends with them
    with contextlib.ExitStack() as stack:
        embedded = stack.enter_context(EmbeddedBus(transport=config.transport)) if config.is_embedded else None
        log_bus = embedded.local_bus() if embedded else open_bus(config)
        stack.callback(shutdown_quietly, log_bus)
        if announce:
            announce(f"bus: {config.describe()} at {embedded.url} (attach: "
                     f"{command('attach', '-c', embedded.client_channel)})" if embedded and embedded.transport == "exohil"
                     else f"bus: {config.describe()} at {embedded.url}" if embedded
                     else f"bus: {config.describe()}")
        for old in [*out.glob("*.rrd"), *out.glob("*.rbl")]:    # the bus is open: this run replaces the last
            old.unlink()
        if gains is not None:
            (out / "gains.json").write_text(gains.to_json())
        (out / "scenario.toml").write_text(scenario_text)      # what ran, for exohil replay
        copy_descriptions(out)                                 # the run directory stands alone
        for fmt in LOG_FORMATS:                  # this run's log, in the format asked for
            log_path(out, fmt).unlink(missing_ok=True)
        phases = PhaseWatcher()
        recorder = stack.enter_context(BusRecorder(log_bus, log_path(out, log_format),
                                                   scenario.run.ts_s if log_time == "sim" else None, [phases]))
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
            phase("boot: plant and firmware processes started")
            told = 0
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
                for event in phases.events[told:]:
                    phase(f"{event.phase}: {event.text}")
                told = len(phases.events)
                if progress and recorder.syncs:        # the bar from the first SYNC on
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
    phase("analysis: metrics from the plant's ground truth, bus statistics from the log")
    facts = {"scenario_source": scenario.source, "cycles": scenario.run.cycles,
             "bus_interface": config.describe(), "bitrate": config.bitrate, "log_time": log_time,
             "status": status, "logger_error": recorder.error,
             "hub": embedded.hub_stats if embedded is not None and embedded.transport == "exohil" else None,
             "recording": {"id": recording_id, "files": []} if rerun else None, "timeline": timeline}
    analysed = analyse(scenario, out, facts["bus_interface"], config.bitrate or DEFAULT_BITRATE)
    timeline["analysed"] = time.time()
    result = run_document(scenario, out, facts, analysed)
    hist = (result.get("firmware", {}).get("timing") or {}).get("lateness_histogram")
    if hist and hist.get("count"):                    # real time: the lateness histogram, drawn
        from exohil.tools.rig.figures import lateness_histogram_figure
        lateness_histogram_figure({"firmware's SYNCs": hist}, scenario.run.ts_s, out / "timing.png")
    write_error = _write_outputs(out, result, facts)      # first: the small files that say how it ended
    room = shutil.disk_usage(out).free
    need = 2 * sum(p.stat().st_size for p in out.glob("*.rrd")) + OVERVIEW_ROOM_BYTES
    if rerun and not write_error and room < need:       # rerun-sdk can hang on a disk that fills as it saves
        facts["recording"]["error"] = f"overview not written: {room} bytes free, about {need} needed"
    elif rerun and not write_error:
        phase("recording: the overview (figures of the run for the Rerun viewer)")
        try:
            write_overview(scenario, out, recording_id, config.bitrate or DEFAULT_BITRATE, summary_text(result))
        except (OSError, RuntimeError, ValueError) as err:   # rerun-sdk says a full disk as a RuntimeError,
                                                             # a log cut mid-line reads as a ValueError
            facts["recording"]["error"] = f"overview not written: {err}"
        facts["recording"]["files"] = sorted(p.name for p in [*out.glob("*.rrd"), *out.glob("*.rbl")])
        timeline["overview_written"] = time.time()
    if rerun and not write_error:
        result = run_document(scenario, out, facts, analysed)
        write_error = _write_outputs(out, result, facts)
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

def _write_outputs(out: Path, result: dict, facts: dict) -> str | None:
    """metrics.json, summary.txt and run.json (into the room reserved for them at the start);
    the line that says what could not be written, or None."""
    for name, text in (("metrics.json", lambda: strict_json.dumps(result)),
                       ("summary.txt", lambda: summary_text(result) + "\n"),
                       (FACTS_FILE, lambda: strict_json.dumps(facts))):
        try:
            write_reserved(out / name, text())
        except OSError as err:
            return f"cannot write {out / name}: {err.strerror or err} (the run's other outputs are in {out})"
    return None


