"""``rehearse --log-format``: the bus log in python-can's other formats, read back by python-can
and analysed as the candump log is."""
import json
import time

import can
import pytest

from exohil.bus.codec import Codec
from exohil.tools.cli.main import main

pytestmark = [pytest.mark.slow, pytest.mark.bus]   # docs/architecture.md, "Tests"


@pytest.mark.parametrize("fmt", ["blf", "asc"])
def test_the_bus_log_in_another_format_is_read_back_and_analysed(tmp_path, capsys, fmt):
    out = tmp_path / "run"
    (out).mkdir()
    (out / "bus.log").write_text("(0.0) vcan0 080#\n")                    # an earlier run's log
    assert main(["rehearse", "--cycles", "30", "--no-rerun", "--log-format", fmt, "--out", str(out)]) == 0
    assert not (out / "bus.log").exists()
    doc = json.loads((out / "metrics.json").read_text())
    frames = list(can.LogReader(str(out / f"bus.{fmt}")))
    why = {"size_bytes": (out / f"bus.{fmt}").stat().st_size, "logger_error": doc["bus"].get("logger_error"),
           "firmware": doc["firmware"].get("state"), "plant_cycles": doc.get("plant", {}).get("cycles")}
    assert doc["bus"]["log"] == f"bus.{fmt}" and doc["bus"]["frames"] == len(frames) > 30 * 5, why
    assert doc["bus"]["undecodable_frames"] == 0
    codec = Codec()
    assert all(codec.decode(f) is not None for f in frames)


def test_a_lock_step_log_in_simulated_time_spans_the_run_s_own_seconds(tmp_path, capsys):
    out = tmp_path / "run"
    started = time.time()
    assert main(["rehearse", "--cycles", "200", "--no-rerun", "--log-time", "sim", "--out", str(out)]) == 0
    frames = list(can.LogReader(str(out / "bus.log")))
    # dated by the run's own start (not the Unix epoch): the log's first frame came after it
    assert started <= frames[0].timestamp <= time.time()
    syncs = [f.timestamp for f in frames if f.arbitration_id == 0x080]
    stamps = [f.timestamp for f in frames]
    assert stamps == sorted(stamps)                                   # in order, as cantools plot needs
    gaps = [b - a for a, b in zip(syncs, syncs[1:])]
    # the candump log keeps µs: each SYNC period Ts to within its rounding
    assert min(gaps) == pytest.approx(0.002, abs=2e-6) and max(gaps) == pytest.approx(0.002, abs=2e-6)
    assert syncs[-1] - syncs[0] == pytest.approx(0.002 * (len(syncs) - 1), abs=2e-6)   # 0.4 s of run, not wall
    doc = json.loads((out / "metrics.json").read_text())
    assert doc["bus"]["log_time"] == "sim" and "wall_frames_per_s" not in doc["bus"]


def test_the_embedded_bus_channel_gives_the_blf_and_asc_writers_no_channel_number():
    # python-can's BLF/ASC writers take a trailing number of the channel name as its channel
    # number (16 bits in BLF): a random suffix that ended in 5 digits broke the log
    from can.util import channel2int
    from exohil.bus.embedded import EmbeddedBus
    assert all(channel2int(EmbeddedBus().channel) is None for _ in range(200))
