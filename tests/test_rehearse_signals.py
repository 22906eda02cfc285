"""SIGTERM to ``exohil rehearse`` while it runs, on the embedded bus and on an external one:
both child processes end, the firmware released the drives, metrics.json says "interrupted",
exit code 130."""
import json
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

pytestmark = [pytest.mark.slow, pytest.mark.bus]   # docs/architecture.md, "Tests"


def alive_children(out: Path) -> list[str]:
    """Command lines of the live processes started for this run directory."""
    found = []
    for proc in Path("/proc").iterdir():
        if not proc.name.isdigit():
            continue
        try:
            cmd = (proc / "cmdline").read_bytes().replace(b"\0", b" ").decode()
            state = next(l for l in (proc / "status").read_text().splitlines() if l.startswith("State:"))
        except (OSError, StopIteration):
            continue
        if str(out) in cmd and ("exohil.plant.main" in cmd or "exohil.firmware.main" in cmd) and "zombie" not in state:
            found.append(cmd)
    return found


@pytest.fixture
def bus_server():
    server = subprocess.Popen([sys.executable, "-m", "exohil.bus.serve", "--transport", "remote"], stdout=subprocess.PIPE,
                              text=True)
    try:
        yield server.stdout.readline().strip()
    finally:
        server.terminate()
        server.wait(10)


@pytest.mark.parametrize("external", [False, True], ids=["embedded bus", "external bus"])
def test_sigterm_ends_the_run_and_both_children(tmp_path, request, external):
    out = tmp_path / "run"
    bus = ["-i", "remote", "-c", request.getfixturevalue("bus_server")] if external else []
    run = subprocess.Popen([sys.executable, "-m", "exohil.tools.cli.main", "rehearse", *bus, "--out", str(out), "--no-rerun"],
                           stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        end = time.monotonic() + 60
        while time.monotonic() < end and run.poll() is None:            # running: cycles on the bus
            log = out / "bus.log"
            if log.exists() and log.stat().st_size > 200_000:
                break
            time.sleep(0.1)
        assert run.poll() is None and alive_children(out), "the rehearsal did not get to its cycles"
        run.send_signal(signal.SIGTERM)
        _, err = run.communicate(timeout=60)
    finally:
        if run.poll() is None:
            run.kill()
    assert run.returncode == 130 and "error: interrupted" in err and "Traceback" not in err
    assert alive_children(out) == []
    doc = json.loads((out / "metrics.json").read_text())
    assert doc["ending"]["kind"] == "interrupted"
    assert doc["firmware"]["state"] == "STOPPED"            # it released the drives in order
