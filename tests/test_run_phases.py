"""metrics.json's phase table (tools/rig/run_phases.py): each phase between its two marks of the
run's timeline, the ones whose marks are missing left out; the process's start from /proc."""
import time

from exohil.tools.rig.run_phases import PHASES, phases, process_started


def test_each_phase_is_the_time_between_its_marks_and_one_without_its_marks_is_left_out():
    marks = ["process_started", "rehearse_called", "gains_computed", "bus_open", "children_started", "first_frame",
             "first_sync", "last_sync", "children_stopped", "analysed", "overview_written"]
    timeline = {m: 100.0 + i * i for i, m in enumerate(marks)}
    table = phases(timeline)
    assert list(table) == [name for name, _, _ in PHASES]
    assert table["lock-step cycles"] == timeline["last_sync"] - timeline["first_sync"]
    assert sum(table.values()) == timeline["overview_written"] - timeline["process_started"]
    del timeline["first_frame"], timeline["process_started"]
    left = phases(timeline)
    assert "interpreter and imports" not in left and "boot-up, SDO configuration, enable" not in left
    assert "children's start-up until the firmware's first frame" not in left and "analysis" in left


def test_this_process_started_before_now_and_after_the_machine_booted():
    started = process_started()
    assert started is not None and started <= time.time()
    assert time.time() - started < time.clock_gettime(time.CLOCK_BOOTTIME) + 1
