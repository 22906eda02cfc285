"""A real-time process records through a writer process of its own (record/writer_process.py)."""
from exohil.record.reader import read_entities
from exohil.record.writer_process import RecordingClient


def test_the_writer_process_writes_what_the_loop_sent_and_drops_nothing(tmp_path):
    path = tmp_path / "fw.rrd"
    rec = RecordingClient(path, "rid", wall_time=True)
    rec.style("/hip/angle/measured", "measured")
    for k in range(120):
        rec.scalars(k, k * 0.01, {"/hip/angle/measured": float(k), "/timing/sync_jitter_us": 2.0 * k})
        if k == 50:
            rec.event(k, k * 0.01, "deadline miss", "WARN")
        rec.state(k, k * 0.01, "/state/controller", "RUNNING" if k < 100 else "DONE")
    rec.histogram(119, 1.19, "/timing/sync_lateness_histogram", [1.0, 2.0, 4.0], [3, 0, 7])
    rec.close()
    assert rec.dropped == 0 and rec.files == [path]
    e = read_entities(path)
    assert list(e["/hip/angle/measured"]["cycle"]) == list(range(120))
    assert e["/timing/sync_jitter_us"]["values"][-1] == 238.0
    assert "/timing/sync_lateness_histogram" in e and "/state/controller" in e and "/events" in e


def test_calls_the_pipe_did_not_take_are_written_at_close_and_a_starved_writer_is_promoted(tmp_path):
    """The writer stopped (as a SCHED_IDLE writer starves under busy loops): the pipe fills, the
    rest waits in the client, the writer is moved to the normal scheduler, and close hands it
    everything: the recording is complete."""
    import os
    import signal
    path = tmp_path / "fw.rrd"
    rec = RecordingClient(path, "rid")
    os.kill(rec._proc.pid, signal.SIGSTOP)
    try:
        values = {f"/signal/{i}": 0.5 for i in range(20)}
        for k in range(12_000):                  # about 7 MB of calls: beyond the pipe and PROMOTE_BYTES
            rec.scalars(k, k * 0.002, values)
        assert len(rec._pending) > 0 and rec._promoted
    finally:
        os.kill(rec._proc.pid, signal.SIGCONT)
    rec.close()
    assert rec.dropped == 0
    e = read_entities(path)
    assert list(e["/signal/0"]["cycle"]) == list(range(12_000))
