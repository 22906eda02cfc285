"""Real time (``--realtime``): the timing figures are honest and the loop holds its period with
the default supervisor on. Every wait is bounded by count and time."""
import dataclasses
import gc
import json
import os
import signal
import time

import numpy as np
import pytest

from exohil.bus.connect import BusConfig, open_bus, shutdown_quietly
from exohil.bus.node_process import IdleCollector, apply_realtime_policy
from exohil.model.timing_stats import LogHistogram, LoopTiming, MissRuns
from exohil.record.reader import read_entities
from exohil.scenario.loader import load_scenario
from exohil.tools.rig.errors import RunError
from exohil.tools.rig.rehearsal import rehearse
from exohil.tools.rig.options import RealTime, RehearsalOptions, RunHooks


EMBEDDED = BusConfig(None, None, None, "embedded")


# -- the figures, in-process --------------------------------------------------------------
def test_an_overrun_counts_with_its_real_lateness_and_the_slots_it_skipped():
    timing = LoopTiming(0.01)
    t = 100.0
    for k in range(1, 50):                       # on time, 20 µs late each
        timing.sync_sent(t + k * 0.01 + 20e-6, t + k * 0.01)
    late = timing.sync_sent(t + 50 * 0.01 + 0.045, t + 50 * 0.01)      # a 45 ms stall before SYNC 50
    assert late == pytest.approx(45_000, abs=1)
    s = timing.summary()
    assert s["overruns"] == 1 and s["skipped_slots"] == 4
    assert s["sync_lateness_us"]["max"] == pytest.approx(45_000, abs=1)
    assert s["longest_stall_us"] == pytest.approx(45_000 - 20, abs=2)
    assert s["sync_lateness_us"]["p50"] == pytest.approx(20, rel=0.025)


def test_percentiles_from_the_histogram_are_within_one_bin_of_the_exact_ones():
    rng = np.random.default_rng(3)
    values = np.concatenate([rng.lognormal(4, 1, 5000), [0.2, 0.0, 3e7]])     # µs, with the extremes
    h = LogHistogram()
    for v in values:
        h.add(v)
    for q in (50, 99, 99.9):
        exact = np.percentile(values, q, method="inverted_cdf")
        assert exact <= h.percentile(q) <= exact * 1.024, q
    assert h.max == values.max() and h.n == values.size


def test_misses_are_told_apart_isolated_or_in_runs():
    misses = MissRuns()
    for missed in [0, 1, 0, 1, 1, 0, 0, 1, 1, 1, 0, 1]:
        misses.add(bool(missed))
    s = misses.summary()
    assert s == {"total": 7, "isolated": 2, "in_runs": 5, "longest_run": 3,
                 "runs_by_length": {"1": 2, "2": 1, "3": 1}}


def test_garbage_is_collected_only_when_the_loop_says_so_and_restored_after():
    collector = IdleCollector()
    enabled = gc.isenabled()
    collector.start()
    try:
        assert not gc.isenabled() and gc.get_freeze_count() > 0
        assert [collector.collect(k) for k in (1, 50, 6000)] == [0, 1, 2]
    finally:
        collector.stop()
    assert gc.isenabled() == enabled and gc.get_freeze_count() == 0


@pytest.mark.slow
@pytest.mark.bus
@pytest.mark.wallclock
def test_a_scheduler_that_is_not_permitted_gives_one_note_and_the_normal_scheduler(monkeypatch):
    def refuse(*_):
        raise PermissionError(1, "Operation not permitted")
    monkeypatch.setattr(os, "sched_setscheduler", refuse)
    notes = apply_realtime_policy(20, lock_memory=False, switch_interval=False)
    assert notes == ["SCHED_FIFO priority 20 not permitted (Operation not permitted): normal scheduler"]


# -- over the bus --------------------------------------------------------------------------
#: real time at the paper's 10 ms: real time at the default 2 ms is measured by `exohil bench` and
#: the soak (docs/timing.md), not held in CI on a shared 2-core runner
REALTIME_RUN = "[run]\nts_s = 0.01\nsubsteps = 10\n"


def _realtime_run(tmp_path, during=None, cycles_toml="[gait]\ncycles = 1\n"):
    # --keep-awake: on a VM whose vCPUs idle, wake-ups come 5-13 ms late (docs/timing.md); the
    # test measures the rig, not how long this host takes to wake an idle vCPU
    path = tmp_path / "rt.toml"
    path.write_text(REALTIME_RUN + cycles_toml)
    out = tmp_path / "rt"
    try:
        rehearse(load_scenario(path), RehearsalOptions(EMBEDDED, out, str(path), realtime=RealTime(True, keep_awake=True)),
                 RunHooks(during=during))
    except RunError:
        pass                                     # judged from firmware.json below
    fw = json.loads((out / "firmware.json").read_text())
    return out, fw, json.loads((out / "metrics.json").read_text())


@pytest.mark.slow
@pytest.mark.bus
@pytest.mark.wallclock
def test_realtime_with_the_default_supervisor_holds_its_period(tmp_path):
    # the supervisor as shipped (3 misses in a row stop the run). Measured on this 2-core VM
    # (docs/timing.md), with --keep-awake: 6 misses in 24 000 cycles, runs of 2 at most, SYNC
    # lateness p99.9 0.11 ms; under two busy loops the same. Bounds with margin for a CI box:
    out, fw, doc = _realtime_run(tmp_path)
    t = fw["timing"]
    summary = {k: t[k] for k in ("sync_lateness_us", "misses", "overruns", "os_policy")}
    assert fw["state"] == "DONE" and fw["cycles"] == 200, (fw["entry_fault_list"], summary)
    assert t["misses"]["total"] <= 4 and t["misses"]["longest_run"] <= 2, summary     # ≤ 2 %
    assert t["sync_lateness_us"]["count"] == 199 and t["sync_lateness_us"]["p99"] <= 3000, summary   # Ts 10 ms
    assert t["recording_dropped"] == 0 and fw["rejected_samples"] == 0, summary
    bus = doc["bus"]["timing"]                  # the same run seen from the bus log's stamps
    assert bus["sync_period_error_us"]["count"] >= 199 and bus["periods_over_1_5_ts"] <= 2, bus
    trace = np.load(out / "firmware_trace.npz")["sync_lateness_us"]
    assert np.isnan(trace[0]) and np.nanmax(trace) == pytest.approx(t["sync_lateness_us"]["max"])
    e = read_entities(out / "firmware.rrd")
    assert len(e["/timing/sync_jitter_us"]["cycle"]) == 199
    assert "/timing/sync_lateness_histogram" in e


def _stop_firmware_once(after_syncs: int, stop_s: float, report: dict):
    """A ``during`` hook: SIGSTOP the firmware for ``stop_s`` after it sent ``after_syncs`` SYNCs."""
    def hook(handle):
        bus = open_bus(handle.bus)
        try:
            seen, end = 0, time.monotonic() + 30.0
            while seen < after_syncs and time.monotonic() < end:
                frame = bus.recv(timeout=0.1)
                seen += frame is not None and frame.arbitration_id == 0x080
        finally:
            shutdown_quietly(bus)
        if seen < after_syncs:
            return
        pid = handle.procs["firmware"].pid
        os.kill(pid, signal.SIGSTOP)
        time.sleep(stop_s)
        os.kill(pid, signal.SIGCONT)
        report["stopped"] = True
    return hook


@pytest.mark.slow
@pytest.mark.bus
@pytest.mark.wallclock
def test_a_stall_of_the_firmware_shows_with_its_real_length(tmp_path):
    # 60 ms without the firmware (SIGSTOP) in the middle of a 100 Hz run: the SYNC after it is an
    # overrun, counted with its real lateness (the schedule re-anchors, the figure does not)
    # The figure is under test here, not the supervisor (the test above keeps it as shipped): a
    # miss run of this VM before the stall must not end the run before the stall is injected
    # (seen once in CI: a safe state at cycle 50, the stall then fell into the safe-state hold),
    # nor a run of held command steps (a late start-up catching the falling leg: seen twice, the
    # run in its safe-state hold from cycle ~60 and the stall counted as no overrun)
    report = {}
    out, fw, doc = _realtime_run(tmp_path, _stop_firmware_once(100, 0.06, report),
                                 cycles_toml="[gait]\ncycles = 1\n[supervisor]\nmissed_cycles_to_safe = 20\n"
                                             "command_steps_to_safe = 1000\n")
    assert report.get("stopped")
    t = fw["timing"]
    assert t["overruns"] >= 1 and t["skipped_slots"] >= 4, t["sync_lateness_us"]
    assert t["sync_lateness_us"]["max"] >= 50_000 and t["longest_stall_us"] >= 50_000
    assert doc["bus"]["timing"]["sync_period_error_us"]["max"] >= 50_000     # the bus saw the gap too
    assert fw["state"] == "DONE" or set(fw["entry_fault_list"]) <= {"feedback_timeout"}, fw["entry_fault_list"]


def test_at_1_khz_the_diagnostics_keep_their_dbc_cycle_time():
    # DIAG_Status/Timing/Disturbance are 10 ms messages: every period at Ts = 10 ms, every fifth at
    # the default 2 ms, every tenth at 1 kHz (the process data go every period); DIAG_Arith stays
    # at 100 ms (the computed-torque demo: a controller with no design to look up per period)
    from exohil.bus.codec import Codec
    from exohil.firmware.node import FirmwareNode
    from exohil.firmware.registry import scenario_controller
    counts = {}
    for ts in (0.01, 0.002, 0.001):
        base = load_scenario(None)
        scenario = base.with_section(run=dataclasses.replace(base.run, ts_s=ts),
                                     controller=dataclasses.replace(base.controller, name="ct_pd"))
        codec, sent = Codec(), []
        node = FirmwareNode(scenario, scenario_controller(scenario, None, "float"), codec, sent.append)
        for k in range(1, 201):
            node.send_diagnostics(k)
        names = [codec.decode(f)[0] for f in sent]
        counts[ts] = {n: names.count(n) for n in ("DIAG_Status", "DIAG_Timing", "DIAG_Disturbance", "DIAG_Arith")}
    assert counts[0.01] == {"DIAG_Status": 200, "DIAG_Timing": 200, "DIAG_Disturbance": 200, "DIAG_Arith": 20}
    assert counts[0.002] == {"DIAG_Status": 40, "DIAG_Timing": 40, "DIAG_Disturbance": 40, "DIAG_Arith": 4}
    assert counts[0.001] == {"DIAG_Status": 20, "DIAG_Timing": 20, "DIAG_Disturbance": 20, "DIAG_Arith": 2}
