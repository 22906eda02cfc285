"""The CI subset of ``exohil faults``: each row a test, over the real two-process rig (plant and
firmware processes, the embedded bus, a third node injecting). A row fails when its reaction is
not one it allows, torque is not zero within 3 cycles of the fault becoming observable, a
process printed a traceback, or an output is missing or does not read back."""
import pytest

from exohil.bus.connect import BusConfig
from exohil.tools.cli.faults import select
from exohil.tools.rig.fault_campaign import observable_cycle, run_row
from exohil.tools.rig.fault_matrix import FaultCase

CI_ROWS = select(None, ci=True)
# python-can-remote's server thread raises when a SIGKILLed client's socket goes away (the
# library's, in this process; the run is unaffected): not a finding of these rows
pytestmark = [pytest.mark.slow, pytest.mark.bus,
              pytest.mark.filterwarnings("ignore::pytest.PytestUnhandledThreadExceptionWarning")]


def _marked(case):
    """A row whose rule runs on the wall clock (a signal to a process, a heartbeat timeout) is
    ``wallclock``: on a loaded runner its budget can be missed by the machine, not the rig."""
    wall = case.how == "signal" or case.detect_s
    return pytest.param(case, id=case.name, marks=[pytest.mark.wallclock] if wall else [])


@pytest.mark.parametrize("case", [_marked(c) for c in CI_ROWS])
def test_fault_row(case, tmp_path):
    r = run_row(case, tmp_path / case.name, BusConfig(None, None, None, "embedded"))
    assert r.passed, f"{case.name}: {'; '.join(r.problems)} ({r.to_dict()})"
    assert r.tracebacks == 0 and r.outputs_complete


def test_the_ci_subset_covers_every_way_in():
    assert {c.how for c in CI_ROWS} == {"plant", "node", "signal"} and len(CI_ROWS) >= 10


def test_a_random_drop_is_observable_when_enough_drops_come_in_a_row():
    case = FaultCase("d", "drop", "plant", "", ("safe state",), detect_cycles=2)
    assert observable_cycle(case, 150, [150, 152, 153, 160, 161, 162, 170]) == 162
    assert observable_cycle(case, 150, [150, 152, 154]) is None


def test_rows_on_two_dask_workers_give_the_serial_verdicts_in_row_order(tmp_path, capsys):
    # rows the plant injects at a cycle of its scenario: two timed rehearsals at once on two
    # cores load each other, and these do not depend on an observer keeping up
    import json
    from exohil.tools.cli.main import main
    rows = ["drop_tpdo2_1pct", "encoder_freeze"]
    assert main(["faults", "--only", *rows, "--workers", "2", "--out", str(tmp_path / "rows"),
                 "--json", str(tmp_path / "r.json")]) == 0
    out = capsys.readouterr().out
    assert "2 rows on 2 workers (local Dask cluster)" in out
    doc = json.loads((tmp_path / "r.json").read_text())
    assert [r["name"] for r in doc["rows"]] == rows and doc["passed"] == 2
    assert doc["rows"][0]["ending"] == "completed" and doc["rows"][1]["ending"] == "safe state"
    assert all((tmp_path / "rows" / name / "metrics.json").exists() for name in rows)


def test_a_node_row_is_timed_from_the_cycle_its_frame_was_on_the_wire(tmp_path):
    # an injector that read DIAG_Disturbance of cycle 750 but whose frame reached the wire only
    # after two more SYNCs: the fault is in cycle 752, not the 751 it believed; a frame like the
    # injected one sent before it (here: the same NMT earlier) is not it
    import can
    from exohil.bus.codec import Codec
    from exohil.tools.rig.fault_campaign import wire_cycle
    codec = Codec()
    nmt = codec.encode("NMT", {"NmtCommand": 2, "NmtNodeId": 2})
    frames = [(1.0, nmt), (2.0, codec.encode("DIAG_Disturbance", {"DiagDHatHip": 0, "DiagDHatKnee": 0,
                                                     "DiagCycle": 750})),
              (2.1, codec.sync(1)), (2.2, codec.sync(2)), (2.3, nmt)]
    with can.Logger(str(tmp_path / "bus.log")) as log:
        for t, frame in frames:
            frame.timestamp = t
            log(frame)
    first = [nmt.arbitration_id, bytes(nmt.data).hex(), False, 2.25]
    assert wire_cycle(tmp_path, first) == 752
    assert wire_cycle(tmp_path, [*first[:3], 0.0]) == 752          # the earlier one has no DIAG before it
    assert wire_cycle(tmp_path, None) is None and wire_cycle(tmp_path / "none", first) is None


def test_a_killed_processs_recording_cut_mid_message_counts_as_complete_when_the_rest_reads(tmp_path):
    """SIGKILL while the file sink writes leaves the last message cut (the file ends on a page):
    everything before it must read back; a file damaged before its end is still unreadable."""
    from exohil.record.reader import read_entities
    from exohil.record.recorder import RunRecorder
    from exohil.tools.rig.fault_campaign import readable_before_cut
    path = tmp_path / "firmware.rrd"
    rec = RunRecorder(path, "cut", flush_every=50)
    for k in range(600):
        rec.scalars(k, k * 0.002, {"/hip/error": float(k), "/knee/error": -float(k)})
    rec.close()
    whole = path.read_bytes()
    assert len(read_entities(path)["/hip/error"]["cycle"]) == 600
    path.write_bytes(whole[:len(whole) - 100])                     # the last message cut
    with pytest.raises(RuntimeError) as cut:
        read_entities(path)
    assert readable_before_cut(path, cut.value, read_entities)
    path.write_bytes(whole[:200] + bytes(len(whole) - 300))          # damaged well before the end
    with pytest.raises(RuntimeError) as damaged:
        read_entities(path)
    assert not readable_before_cut(path, damaged.value, read_entities)
