"""``exohil rehearse``: the firmware and the plant as two processes on one CAN bus.

Starts the embedded bus (unless another is configured), a candump logger, the plant process and
then the firmware process; shows progress by the SYNC frames on the bus; stops everything on
completion, on Ctrl-C and when a child dies; then computes the metrics from the plant's ground
truth, the bus statistics from the log, and writes ``metrics.json`` and ``summary.txt``.
What to do comes in one :class:`~exohil.tools.rig.options.RehearsalOptions`.
"""
from __future__ import annotations

import contextlib
import importlib
import os
import shlex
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
from exohil.bus.node_process import IdleCollector, cpus_kept_awake, realtime_threads
from exohil.bus.phases import PhaseWatcher
from exohil.bus.recorder import LOG_FORMATS, BusRecorder, log_path
from exohil.design.gains_builder import compute_gains
from exohil.firmware.arith.cortex_m4 import require_tools
from exohil.firmware.arith.native import find_compiler
from exohil.firmware.arith.program import check_int64
from exohil.firmware.registry import CONTROLLERS
from exohil.firmware.step_program import controller_program
from exohil.scenario.loader import scenario_text
from exohil.tools.rig.closed_loop import control_steps
from exohil.tools.rig.errors import RunError, UserError
from exohil.tools.rig.foreign_firmware import BRIEF, bus_of, prepare
from exohil.tools.rig.foreign_firmware import plan as plan_foreign
from exohil.tools.rig.hints import command
from exohil.tools.rig.options import RehearsalOptions, RunHooks
from exohil.tools.rig.run_analysis import FIRMWARE_ENDINGS, analyse, crash_linger_s, run_document, summary_text
from exohil.tools.rig.run_directory import (RESERVED, copy_descriptions, run_directory_lock, writable_directory,
                                            write_outputs)

#: the room the overview recording needs beyond twice the processes' recordings (bytes)
OVERVIEW_ROOM_BYTES = 1 << 20


@dataclass
class RunHandle:
    """What a ``during`` hook of :func:`rehearse` gets: the child processes (by role), the bus
    for a client of its own, and the run directory."""
    procs: dict
    bus: BusConfig
    out: Path


@dataclass(frozen=True)
class ChildPlan:
    """What the two processes are started with, made before the bus opens: their common
    arguments, each one's own, the gains (None for a law without), the run's length in periods,
    its wall-clock budget, the scenario's text, the recording's id and, for a foreign firmware,
    its brief."""
    common: list
    firmware: list
    plant: list
    gains: object
    cycles: int
    budget_s: float
    scenario_text: str
    recording_id: str
    foreign_brief: dict | None = None        # a --firmware-cmd's brief (tools/rig/foreign_firmware.py)


def rehearse(scenario, options: RehearsalOptions, hooks: RunHooks | None = None) -> dict:
    """Run the scenario over the bus as ``options`` say; return the result document (also
    written to ``options.out``). Raises ``RunError`` for a run that did not complete (unless
    ``options.fail_on_ending`` is off) and ``KeyboardInterrupt`` after SIGINT or SIGTERM, the
    outputs written either way."""
    hooks = hooks or RunHooks()
    timeline = {"rehearse_called": time.time()}      # wall clock (s) of each phase: where the time goes
    if options.process_started_s is not None and options.process_started_s <= timeline["rehearse_called"]:
        timeline["process_started"] = options.process_started_s
    writable_directory(options.out)
    plan = plan_children(scenario, options, hooks.phase)
    timeline["gains_computed"] = time.time()
    with _interrupts() as signals, run_directory_lock(options.out):
        return Rehearsal(scenario, options, hooks, plan, signals, timeline).run()


#: what the end of a run imports (rerun-sdk, for the overview): about 0.4 s of imports, done by a
#: thread at the lowest CPU priority while the run goes (lock-step), not after it
END_OF_RUN_IMPORTS = ("exohil.tools.rig.run_overview",)


def warm_up(modules=END_OF_RUN_IMPORTS, timeline: dict | None = None) -> threading.Thread:
    """Import ``modules`` in a daemon thread at nice 19 (a thread has a nice value of its own on
    Linux): the children, which are starting up or running, keep the CPUs; an import the main
    thread needs before the thread finished waits for it (Python's per-module import lock).
    ``timeline`` gets ``warm_up_done`` (a soak's memory slope starts there)."""
    def run():
        try:
            os.setpriority(os.PRIO_PROCESS, threading.get_native_id(), 19)
        except OSError:
            pass
        for name in modules:
            try:
                importlib.import_module(name)
            except ImportError:              # the main thread's own import reports it
                pass
        if timeline is not None:
            timeline["warm_up_done"] = time.time()     # its imports' memory is not the run's growth
    thread = threading.Thread(target=run, name="warm-up imports", daemon=True)
    thread.start()
    return thread


def plan_children(scenario, options: RehearsalOptions, phase) -> ChildPlan:
    """The processes' arguments and the gains (computed and checked here, so that a design the
    firmware would refuse is refused in one line before anything starts)."""
    out, rt, name = options.out, options.realtime, scenario.controller.name
    common = ["--out", str(out)] + (["--scenario", str(Path(options.scenario_path).resolve())]
                                    if options.scenario_path else [])
    if scenario.run.cycles:                  # both: a run longer than the reference extends it
        common += ["--cycles", str(scenario.run.cycles)]
    firmware, plant = ["--arith", options.arith], []
    if rt.enabled:
        firmware += ["--realtime", "--rt-priority", str(rt.rt_priority)]
        plant += ["--realtime", "--rt-priority", str(rt.rt_priority)]
        if rt.pin_cpus:
            cpus = sorted(os.sched_getaffinity(0))
            firmware += ["--cpus", str(cpus[-1])]
            plant += ["--cpus", str(cpus[0])]
    gains = None
    if CONTROLLERS[name].needs_gains:
        phase(f"gains: {name}'s observer and MPC gains for Ts = {1000 * scenario.run.ts_s:g} ms, "
              f"drives {scenario.drives.rpdo_apply}")
        gains = compute_gains(name, scenario.params_for(name), scenario.run.ts_s, timing=scenario.drives.timing)
        if max(gains.stability[j]["rho_implemented"] for j in ("hip", "knee")) >= 1.0:
            raise UserError(f"refused: controller {name}'s implemented loop is unstable (exohil gains shows why)")
        if options.arith in ("fixed", "c", "m4"):   # refuse here, in one line, what the firmware would refuse
            check_int64(controller_program(gains, scenario.leg, scenario.run.ts_s, scenario.actuators.limits_nm))
        if options.arith == "c":
            find_compiler()
        if options.arith == "m4":
            check_m4(rt.enabled)
        firmware += ["--gains", str(out / "gains.json")]
    foreign = None
    if options.firmware_cmd:                 # its command checked, its brief's reference table and C step made
        phase("firmware: a foreign one; its brief, the reference table and the generated C step")
        foreign = plan_foreign(options.firmware_cmd, scenario, gains, out, rt.enabled)
    cycles = control_steps(scenario)
    budget_s = options.budget_s or 60.0 + cycles * (0.05 + (scenario.run.ts_s if rt.enabled else 0.0))
    return ChildPlan(common, firmware, plant, gains, cycles, budget_s, scenario_text(options.scenario_path),
                     uuid.uuid4().hex, foreign)


def check_m4(realtime: bool) -> None:
    """``--arith m4`` needs the cross compiler and QEMU, and runs in lock-step only."""
    require_tools()
    if realtime:
        raise UserError("--arith m4 --realtime: a step over the emulated Cortex-M4's serial link takes 5-50 ms, "
                        "far over the period; expected lock-step (leave out --realtime)")


class Rehearsal:
    """One rehearsal from its bus to its outputs (:func:`rehearse` makes and runs it)."""

    def __init__(self, scenario, options: RehearsalOptions, hooks: RunHooks, plan: ChildPlan, signals, timeline):
        self.scenario, self.options, self.hooks, self.plan = scenario, options, hooks, plan
        self.signals, self.timeline = signals, timeline
        self.out = options.out
        self.status = {"plant": None, "firmware": None, "interrupted": False, "over_budget": False}
        self.procs: dict = {}
        self.embedded = self.recorder = None
        self.foreign = None            # what a --firmware-cmd was started as
        #: the exit codes that are an ending, not a crash: ours, or a foreign firmware's 0 alone
        self.endings = (0,) if options.firmware_cmd else FIRMWARE_ENDINGS

    def run(self) -> dict:
        writable_directory(self.out, RESERVED)    # their room first: a run that fills the disk still ends with them
        with contextlib.ExitStack() as stack:
            log_bus = self._open_bus(stack)
            self._prepare_directory()
            phases = PhaseWatcher()
            rec = self.options.recording
            self.recorder = stack.enter_context(BusRecorder(
                log_bus, log_path(self.out, rec.log_format),
                self.scenario.run.ts_s if rec.log_time == "sim" else None, [phases]))
            rt = self.options.realtime
            if rt.relay_priority:    # real time: this process relays (embedded bus) and logs the bus
                self.timeline["os_policy"] = stack.enter_context(realtime_threads(rt.relay_priority))
            if rt.keep_awake and rt.enabled:
                self.timeline["keep_awake"] = stack.enter_context(cpus_kept_awake())
            self.timeline["bus_open"] = time.time()
            try:
                self._start_children(stack)
                self._watch(phases)
            except KeyboardInterrupt:
                self.status["interrupted"] = True
            finally:
                self._stop_children()
        self.status["interrupted"] |= self.signals.received
        self.timeline["children_stopped"] = time.time()
        return self._judge(self._write())

    def _open_bus(self, stack) -> object:
        """The embedded bus (started here) or the configured one; the logger's own bus on it."""
        config = self.options.bus
        self.embedded = stack.enter_context(EmbeddedBus(transport=config.transport)) if config.is_embedded else None
        log_bus = self.embedded.local_bus() if self.embedded else open_bus(config)
        stack.callback(shutdown_quietly, log_bus)
        e = self.embedded
        self.hooks.announce(
            f"bus: {config.describe()} at {e.url} (attach: {command('attach', '-c', e.client_channel)})"
            if e and e.transport == "exohil" else f"bus: {config.describe()} at {e.url}" if e
            else f"bus: {config.describe()}")
        return log_bus

    def _prepare_directory(self) -> None:
        """The bus is open: this run replaces the last one's recordings and log."""
        out = self.out
        for old in [*out.glob("*.rrd"), *out.glob("*.rbl")]:
            old.unlink()
        if self.plan.gains is not None:
            (out / "gains.json").write_text(self.plan.gains.to_json())
        (out / "scenario.toml").write_text(self.plan.scenario_text)      # what ran, for exohil replay
        copy_descriptions(out)                                         # the run directory stands alone
        for fmt in LOG_FORMATS:
            log_path(out, fmt).unlink(missing_ok=True)

    def _start_children(self, stack) -> None:
        """The plant, then the firmware (each with its stderr in the run directory), then the
        ``during`` hook."""
        e, rec, plan = self.embedded, self.options.recording, self.plan
        bus_args = ["-i", e.client_interface, "-c", e.client_channel] if e else child_args(self.options.bus)
        for role, module, extra in (("plant", "exohil.plant.main", plan.plant),
                                    ("firmware", "exohil.firmware.main", plan.firmware)):
            if rec.rerun and not (role == "firmware" and self.options.firmware_cmd):
                extra = [*extra, "--rrd", str(self.out / f"{role}.rrd"), "--recording-id", plan.recording_id]
                if rec.live_url:
                    extra += ["--rerun-url", rec.live_url]
            argv, env = [sys.executable, "-m", module, *plan.common, *bus_args, *extra], None
            if role == "firmware" and self.options.firmware_cmd:
                argv, env = self._foreign_firmware()
            err = open(self.out / f"{role}.stderr.txt", "w")
            stack.callback(err.close)
            self.procs[role] = subprocess.Popen(argv, stdout=err, stderr=subprocess.STDOUT, env=env)
            stack.callback(_stop, self.procs[role])
        self.timeline["children_started"] = time.time()
        collector = IdleCollector(automatic=True)      # this process relays and logs every frame: a full
        collector.start()                              # collection of its start-up heap paused the relay for
        stack.callback(collector.stop)                 # milliseconds; frozen, it is never scanned again
        if not self.options.realtime.enabled:        # real time: nothing but the relay in this process
            warm_up(timeline=self.timeline)
        self.hooks.phase("boot: plant and firmware processes started")
        if self.hooks.during:          # e.g. a fault injector: a node of its own on the same bus
            client = self.options.bus if e is None else BusConfig(e.client_interface, e.client_channel, None, "flags")
            hook = threading.Thread(target=self.hooks.during, args=(RunHandle(self.procs, client, self.out),),
                                    daemon=True)
            hook.start()
            stack.callback(hook.join, 10.0)

    def _foreign_firmware(self) -> tuple[list[str], dict]:
        """The foreign firmware's argv and environment (its brief written), noted in run.json."""
        o = self.options
        argv, extra_env = prepare(o.firmware_cmd, self.plan.foreign_brief, self.out, bus_of(self.embedded, o.bus))
        self.foreign = {"command": o.firmware_cmd, "argv": argv, "environment": extra_env}
        self.hooks.announce(f"firmware: {shlex.join(argv)} (not exohil's; brief {self.out / BRIEF})")
        return argv, {**os.environ, **extra_env}

    def _watch(self, phases: PhaseWatcher) -> None:
        """Until the firmware ends (or the budget does): the phases and the count; then the
        plant's linger (a crash: past the drives' reaction time)."""
        procs, status, plan, progress = self.procs, self.status, self.plan, self.hooks.progress
        start, told = time.monotonic(), 0
        while procs["firmware"].poll() is None:
            if procs["plant"].poll() is not None and status["plant"] is None:
                status["plant"] = procs["plant"].returncode          # the firmware will safe-stop
            if time.monotonic() - start > plan.budget_s:            # stopped below; the outputs still written
                status["over_budget"] = plan.budget_s
                break
            for event in phases.events[told:]:
                self.hooks.phase(f"{event.phase}: {event.text}")
            told = len(phases.events)
            if progress and self.recorder.syncs:                    # the count from the first SYNC on
                progress(min(max(self.recorder.syncs - 1, 0), plan.cycles), plan.cycles)
            time.sleep(0.05)
        status["firmware"] = procs["firmware"].returncode if not status["over_budget"] else None
        self.timeline["firmware_exited"] = time.time()
        linger_s = self.options.linger_s
        if status["firmware"] not in self.endings and not status["over_budget"]:
            # a crash: the drives' heartbeat consumers must get their time to react, which is
            # what rehearsing a crash is for
            linger_s = max(linger_s, crash_linger_s(self.scenario, self.options.realtime.enabled))
            status["crashed"] = True
        end_linger = time.monotonic() + linger_s
        while time.monotonic() < end_linger and procs["plant"].poll() is None:
            time.sleep(0.02)
        if progress:
            progress(plan.cycles, plan.cycles)

    def _stop_children(self) -> None:
        """The firmware first (it releases the drives while the plant still runs), then the plant;
        from here on a signal is noted and the outputs still written."""
        self.signals.interrupting = False
        for role, timeout_s in (("firmware", 10.0), ("plant", 5.0)):
            if role in self.procs:
                _stop(self.procs[role], timeout_s)
                if self.status[role] is None:
                    self.status[role] = self.procs[role].returncode

    def _write(self) -> dict:
        """The analysis and the outputs: metrics.json, summary.txt and run.json first, then the
        overview recording when the disk has room for it."""
        scenario, out, config, rec, e = self.scenario, self.out, self.options.bus, self.options.recording, self.embedded
        self.hooks.phase("analysis: metrics from the plant's ground truth, bus statistics from the log")
        facts = {"scenario_source": scenario.source, "cycles": scenario.run.cycles,
                 "bus_interface": config.describe(), "bitrate": config.bitrate, "log_time": rec.log_time,
                 "status": self.status, "logger_error": self.recorder.error,
                 "hub": e.hub_stats if e is not None and e.transport == "exohil" else None,
                 "recording": {"id": self.plan.recording_id, "files": []} if rec.rerun else None,
                 "timeline": self.timeline, "foreign_firmware": self.foreign,
                 "realtime": self.options.realtime.enabled}
        analysed = analyse(scenario, out, facts["bus_interface"], config.bitrate or DEFAULT_BITRATE, facts["realtime"])
        self.timeline["analysed"] = time.time()
        result = run_document(scenario, out, facts, analysed)
        hist = (result.get("firmware", {}).get("timing") or {}).get("lateness_histogram")
        if hist and hist.get("count"):                    # real time: the lateness histogram, drawn
            from exohil.tools.rig.figures import lateness_histogram_figure
            lateness_histogram_figure({"firmware's SYNCs": hist}, scenario.run.ts_s, out / "timing.png")
        write_error = write_outputs(out, result, facts)      # first: the small files that say how it ended
        room = shutil.disk_usage(out).free
        need = 2 * sum(p.stat().st_size for p in out.glob("*.rrd")) + OVERVIEW_ROOM_BYTES
        if rec.rerun and not write_error and room < need:    # rerun-sdk can hang on a disk that fills as it saves
            facts["recording"]["error"] = f"overview not written: {room} bytes free, about {need} needed"
        elif rec.rerun and not write_error:
            self.hooks.phase("recording: the overview (figures of the run for the Rerun viewer)")
            from exohil.tools.rig.run_overview import write_overview
            try:
                write_overview(scenario, out, self.plan.recording_id, config.bitrate or DEFAULT_BITRATE,
                               summary_text(result))
            except (OSError, RuntimeError, ValueError) as err:   # rerun-sdk says a full disk as a RuntimeError,
                                                                 # a log cut mid-line reads as a ValueError
                facts["recording"]["error"] = f"overview not written: {err}"
            facts["recording"]["files"] = sorted(p.name for p in [*out.glob("*.rrd"), *out.glob("*.rbl")])
            self.timeline["overview_written"] = time.time()
        if rec.rerun and not write_error:
            result = run_document(scenario, out, facts, analysed)
            write_error = write_outputs(out, result, facts)
        if write_error:
            raise RunError(write_error)
        return result

    def _judge(self, result: dict) -> dict:
        """The result, or the error its ending makes (interrupted, over budget, a child failed)."""
        status, out = self.status, self.out
        if status["interrupted"] or self.signals.received:
            raise KeyboardInterrupt
        if status["over_budget"]:
            raise RunError(f"the run took longer than {self.plan.budget_s:.0f} s (stopped; metrics.json says where "
                           f"it was); see {out}/firmware.stderr.txt")
        if not self.options.fail_on_ending:
            return result
        if status["firmware"] != 0:
            fw = result.get("firmware", {})
            why = fw.get("faults") or _last_line(out / "firmware.stderr.txt")
            raise RunError(f"firmware process exited with code {status['firmware']}: {why} (logs in {out})")
        if status["plant"] not in (0, -15, None):
            raise RunError(f"plant process exited with code {status['plant']}: "
                           f"{_last_line(out / 'plant.stderr.txt')} (logs in {out})")
        return result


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
