"""Recordings read back with rerun's RrdReader: entities, sample counts, events, metrics."""
import dataclasses

import numpy as np
import pytest

from exohil.model.metrics import tracking_metrics_deg
from exohil.record.reader import read_entities
from exohil.record.recorder import RunRecorder
from exohil.tools.cli.main import main
from exohil.tools.rig.closed_loop import make_controller, run_closed_loop
from exohil.tools.rig.comparison_record import record_traces

RUN_ENTITIES = [f"/{j}/{kind}" for j in ("hip", "knee") for kind in (
    "angle/reference", "angle/measured", "angle/true", "angle/estimated", "velocity/reference",
    "velocity/estimated", "velocity/true",
    "error", "torque/commanded", "torque/saturated", "torque/applied", "disturbance/human",
    "disturbance/eso_estimate")] + [
    "/timing/compute_us", "/timing/feedback_latency_us", "/timing/deadline_misses", "/bus/frames_per_s",
    "/bus/load_pct", "/state/controller", "/state/drive_hip", "/state/drive_knee", "/events",
    "/leg/measured", "/leg/reference"]


def test_recorder_batches_and_reads_back(tmp_path):
    rec = RunRecorder(tmp_path / "t.rrd", "rid", flush_every=7)
    for k in range(50):
        rec.scalars(k, k * 0.01, {"/a": float(k), "/b": 2.0 * k})
    rec.state(0, 0.0, "/s", "ONE")
    rec.state(1, 0.01, "/s", "ONE")          # unchanged: not logged again
    rec.state(2, 0.02, "/s", "TWO")
    rec.close()
    e = read_entities(tmp_path / "t.rrd")
    assert list(e["/a"]["cycle"]) == list(range(50)) and e["/b"]["values"][-1] == 98.0
    assert e["/s"]["values"] == ["ONE", "TWO"]


@pytest.mark.slow
@pytest.mark.bus
def test_a_rehearsal_records_every_entity_once_per_cycle(tmp_path):
    scenario = tmp_path / "one.toml"
    scenario.write_text("[gait]\ncycles = 1\n")
    out = tmp_path / "run"
    assert main(["rehearse", "--scenario", str(scenario), "--out", str(out)]) == 0
    files = sorted(out.glob("*.rrd"))
    assert [f.name for f in files] == ["firmware.rrd", "overview.rrd", "plant.rrd"]
    e = read_entities(*files)
    missing = [p for p in RUN_ENTITIES if p not in e]
    assert not missing, missing
    n = 1000                                             # one 2 s gait cycle at 2 ms
    for path in ("/knee/torque/saturated", "/timing/compute_us", "/leg/measured"):
        assert list(e[path]["cycle"]) == list(range(n)), path
    # the plant goes on recording the periods of the orderly end (zero torque, Shutdown)
    for path in ("/hip/angle/true", "/hip/error"):
        assert list(e[path]["cycle"][:n]) == list(range(n)), path
        assert n <= len(e[path]["cycle"]) <= n + 3, path
    assert e["/state/controller"]["values"] == ["BOOT", "RUNNING", "DONE"]
    assert "operation enabled" in e["/state/drive_hip"]["values"]
    # the logged errors reproduce the metrics JSON
    import json
    metrics = json.loads((out / "metrics.json").read_text())["controllers"]["eso_mpc"]
    for j in ("hip", "knee"):
        m = tracking_metrics_deg(np.radians(e[f"/{j}/error"]["values"][:n]))
        assert m["mu_deg"] == pytest.approx(metrics[j]["mu_deg"], rel=1e-9)
        assert m["Me_deg"] == pytest.approx(metrics[j]["Me_deg"], rel=1e-9)


@pytest.mark.slow
@pytest.mark.bus
def test_no_rerun_writes_no_recording(tmp_path):
    scenario = tmp_path / "one.toml"
    scenario.write_text("[gait]\ncycles = 1\n")
    out = tmp_path / "run"
    assert main(["rehearse", "--scenario", str(scenario), "--out", str(out), "--no-rerun"]) == 0
    assert not list(out.glob("*.rrd"))


def test_saturation_is_an_event_in_the_recording(scenario, tmp_path):
    s = scenario.with_section(run=dataclasses.replace(scenario.run, reference="step"),
                              step=dataclasses.replace(scenario.step, duration_s=1.5))
    traces = {name: run_closed_loop(s, make_controller(s, name)) for name in ("pid", "eso_mpc")}
    assert np.max(np.abs(traces["pid"].applied_nm[:, 0])) == 50.0          # the step hits the limit
    e = read_entities(record_traces(tmp_path / "step.rrd", s, traces))
    texts = e["/events"]["values"]
    assert any(t.startswith("pid: saturation") for t in texts)
    assert len(e["/pid/hip/angle/true"]["cycle"]) == traces["pid"].t_s.size
    assert "/eso_mpc/hip/disturbance/eso_estimate" in e and "/pid/leg/measured" in e


def test_view_lists_a_run_directory_and_refuses_bad_paths(tmp_path, capsys):
    (tmp_path / "a.rrd").write_bytes(b"")
    (tmp_path / "b.rrd").write_bytes(b"")
    assert main(["view", str(tmp_path), "--print"]) == 0
    out = capsys.readouterr().out
    assert out.rstrip().endswith(f"{tmp_path}/a.rrd {tmp_path}/b.rrd")
    empty = tmp_path / "empty"
    empty.mkdir()
    assert main(["view", str(empty)]) == 2
    assert "no .rrd files" in capsys.readouterr().err
    assert main(["view", str(tmp_path / "x.txt")]) == 2
    assert "expected a run directory or an .rrd file" in capsys.readouterr().err

