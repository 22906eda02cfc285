"""Output failures are one line with a non-zero exit code, and what can be written is written
(issue 24, item 5): a --out that cannot be written, a second campaign on one --out, lengths
that are not numbers, errors that would echo a huge value, a run over its budget, a signal
to the firmware while it starts."""
import json
import os
import signal
import subprocess
import sys
import time

import pytest
from conftest import without_progress

from exohil.bus.embedded import EmbeddedBus
from exohil.scenario.loader import load_scenario
from exohil.tools.cli.main import main
from exohil.tools.rig.errors import RunError
from exohil.tools.rig.rehearsal import rehearse
from exohil.tools.rig.options import Recording, RehearsalOptions
from exohil.tools.rig.run_directory import run_directory_lock
from exohil.bus.connect import BusConfig

pytestmark = [pytest.mark.slow, pytest.mark.bus]   # docs/architecture.md, "Tests"


def one_line(capsys, argv, code=2) -> str:
    assert main(argv) == code
    err = capsys.readouterr().err
    assert err.startswith("error: ") and err.count("\n") == 1 and "Traceback" not in err, err
    return err


@pytest.mark.parametrize("command", ["rehearse", "faults"])
def test_an_out_that_is_a_file_is_one_line(tmp_path, capsys, command):
    path = tmp_path / "a_file"
    path.write_text("x")
    extra = ["--only", "rtr_on_sync"] if command == "faults" else []
    err = one_line(capsys, [command, *extra, "--out", str(path)])
    assert f"--out {path}: cannot" in err and ("File exists" in err or "Not a directory" in err)


def test_an_out_that_exists_but_takes_no_files_is_one_line(capsys):
    assert "--out /proc/self: cannot" in one_line(capsys, ["rehearse", "--out", "/proc/self"])


def test_a_second_campaign_on_the_same_out_is_refused_and_deletes_nothing(tmp_path, capsys):
    row = tmp_path / "rtr_on_sync"
    row.mkdir()
    (row / "metrics.json").write_text("{}")             # the first campaign's row
    with run_directory_lock(tmp_path):                    # the first campaign runs
        assert "in use by another" in one_line(capsys, ["faults", "--only", "rtr_on_sync", "--out", str(tmp_path)])
    assert (row / "metrics.json").read_text() == "{}"


@pytest.mark.parametrize("value", ["inf", "nan", "-1", "1e12"])
def test_a_duration_that_is_not_a_length_is_one_line(capsys, value):
    assert "--duration" in one_line(capsys, ["simulate", "--duration", value])


def test_a_scenario_error_does_not_echo_a_huge_value(tmp_path, capsys):
    path = tmp_path / "s.toml"
    path.write_text('[gait]\ncycles = "' + "x" * 1_000_000 + '"\n')
    err = one_line(capsys, ["simulate", "--scenario", str(path)])
    assert len(err) < 400 and "1000002 characters" in err


def test_a_run_over_its_budget_still_writes_metrics_with_that_ending(tmp_path):
    scenario = load_scenario(None).with_cycles(2000)
    with pytest.raises(RunError, match="took longer than"):
        rehearse(scenario, RehearsalOptions(BusConfig(None, None, None, "embedded"), tmp_path, budget_s=0.5,
                                            recording=Recording(rerun=False)))
    metrics = json.loads((tmp_path / "metrics.json").read_text())
    assert metrics["ending"]["kind"] == "over budget"
    assert metrics["firmware"]["state"] in ("STOPPED", "BOOT", "ENABLING", "RUNNING", "DONE")


def test_sigterm_while_the_firmware_starts_ends_it_in_order_with_its_outputs(tmp_path):
    scenario = tmp_path / "pid.toml"
    scenario.write_text('[controller]\nname = "pid"\n')          # a law without a gains file
    with EmbeddedBus() as bus:
        proc = subprocess.Popen([sys.executable, "-m", "exohil.firmware.main", "--out", str(tmp_path),
                                 "--scenario", str(scenario), "-i",
                                 bus.client_interface, "-c", bus.client_channel],
                                stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
        time.sleep(0.3)                                   # importing numpy, python-can: before main() runs
        proc.send_signal(signal.SIGTERM)
        out, _ = proc.communicate(timeout=60)
    assert "Traceback" not in out, out
    assert proc.returncode == 130, out
    doc = json.loads((tmp_path / "firmware.json").read_text())
    assert doc["state"] == "STOPPED" and doc["cycles"] == 0


def test_a_reserved_file_takes_its_room_first_and_holds_the_text_exactly(tmp_path):
    from exohil.record.reserved_file import RESERVE_BYTES, reserve, write_reserved
    path = tmp_path / "metrics.json"
    reserve(path)
    assert path.stat().st_size == RESERVE_BYTES
    write_reserved(path, '{"ending": "completed"}')
    assert path.read_text() == '{"ending": "completed"}'
    write_reserved(tmp_path / "new.json", "{}")                 # no reservation: written as a new file
    assert (tmp_path / "new.json").read_text() == "{}"


@pytest.fixture
def small_disk(tmp_path):
    """A 400 kB tmpfs (root only): a rehearsal's recording does not fit in it."""
    where = tmp_path / "disk"
    where.mkdir()
    if os.getuid() != 0 or subprocess.run(["mount", "-t", "tmpfs", "-o", "size=400k", "tmpfs", str(where)],
                                          capture_output=True).returncode != 0:
        pytest.skip("mounting a small tmpfs needs root")
    try:
        yield where
    finally:
        subprocess.run(["umount", "-l", str(where)], capture_output=True)


def test_a_disk_that_fills_during_a_rehearsal_is_one_line_and_metrics_json_is_still_written(small_disk):
    out = small_disk / "run"
    run = subprocess.run([sys.executable, "-m", "exohil.tools.cli.main", "rehearse", "--duration", "1", "--out", str(out)],
                         capture_output=True, text=True, timeout=300)
    assert run.returncode == 1 and "Traceback" not in run.stderr, run.stderr
    said = without_progress(run.stderr)
    assert said.strip().count("\n") == 0 and said.startswith("error: "), said
    for name in ("firmware.stderr.txt", "plant.stderr.txt"):
        assert "Traceback" not in (out / name).read_text()
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["ending"]["kind"] in ("completed, outputs incomplete", "plant died", "firmware failed")
    assert metrics["recording"]["error"].startswith("overview not written")
