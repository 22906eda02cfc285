"""A long run's recording in segments (record/recorder.py): new files with the same recording
id every segment_cycles cycles, read back together as one recording."""
import numpy as np

from exohil.record.reader import read_entities
from exohil.record.recorder import RunRecorder


def test_a_long_recording_is_split_into_segments_that_read_back_as_one(tmp_path):
    rec = RunRecorder(tmp_path / "firmware.rrd", "run-1", segment_cycles=100)
    for k in range(350):
        rec.scalars(k, k * 0.01, {"/hip/angle/measured": float(k), "/knee/angle/measured": -float(k)})
        if k in (5, 205):
            rec.state(k, k * 0.01, "/state/controller", "RUNNING" if k == 5 else "SAFE_STOP")
    rec.close()
    assert [p.name for p in rec.files] == ["firmware.rrd", "firmware.001.rrd", "firmware.002.rrd", "firmware.003.rrd"]
    assert all(p.exists() and p.stat().st_size > 0 for p in rec.files)
    e = read_entities(*rec.files)
    hip = e["/hip/angle/measured"]
    assert list(hip["cycle"]) == list(range(350))
    np.testing.assert_array_equal(np.asarray(hip["values"], dtype=float), np.arange(350.0))
    assert list(e["/state/controller"]["cycle"]) == [5, 205]
    only_first = read_entities(rec.files[0])["/hip/angle/measured"]["cycle"]
    assert 100 <= len(only_first) < 350                    # the first file holds the first segment only


def test_a_short_recording_stays_one_file(tmp_path):
    rec = RunRecorder(tmp_path / "plant.rrd", "run-2")
    for k in range(500):
        rec.scalars(k, k * 0.01, {"/hip/angle/true": 0.1})
    rec.close()
    assert rec.files == [tmp_path / "plant.rrd"] and not list(tmp_path.glob("plant.0*.rrd"))
