"""A run made by hand, as docs/cli.md ("A run by hand") lays it out: a persistent bus, a logger
attached with ``exohil attach``, the plant and the firmware started apart; ``exohil analyse``
then gives the run directory the metrics, the verdict and the checks a rehearsal has."""
from __future__ import annotations

import json
import select
import subprocess
import sys
import time

import pytest
import numpy as np

from exohil.bus.embedded import EmbeddedBus
from exohil.scenario.loader import load_scenario
from exohil.tools.rig.closed_loop import run_closed_loop, trace_metrics

pytestmark = [pytest.mark.slow, pytest.mark.bus]   # docs/architecture.md, "Tests"

EXOHIL = [sys.executable, "-u", "-m", "exohil.tools.cli.main"]
CYCLES = 300


def _wait_for_line(proc, text: str, timeout_s: float = 60.0) -> None:
    deadline = time.monotonic() + timeout_s
    seen = ""
    while time.monotonic() < deadline and proc.poll() is None:
        if select.select([proc.stdout], [], [], 0.5)[0]:
            seen += proc.stdout.readline()
            if text in seen:
                return
    raise AssertionError(f"no {text!r} from {proc.args}: {seen!r}")


def test_a_run_by_hand_is_logged_analysed_and_checked_as_a_rehearsal(tmp_path):
    run = tmp_path / "run"
    with EmbeddedBus() as bus:                     # the hub, as python -m exohil.bus.serve holds it
        attach = subprocess.Popen([*EXOHIL, "attach", "-c", bus.channel, "-f", str(run / "bus.log")],
                                  stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        try:
            _wait_for_line(attach, "Connected to")        # on the bus before the nodes boot
            assert subprocess.run([*EXOHIL, "gains", "--out", str(run / "gains.json")], capture_output=True,
                                  timeout=120).returncode == 0
            node = ["-i", "exohil", "-c", bus.channel, "--out", str(run), "--cycles", str(CYCLES)]
            plant = subprocess.Popen([*EXOHIL, "plant", *node], stderr=subprocess.PIPE, text=True)
            firmware = subprocess.run([*EXOHIL, "firmware", *node, "--gains", str(run / "gains.json")],
                                      capture_output=True, text=True, timeout=300)
            plant.terminate()                              # drives serve until stopped
            plant_err = plant.communicate(timeout=60)[1]
        except BaseException:
            attach.kill()
            raise
    # the hub closed in order: the attached logger ended by itself, its log flushed, no traceback
    attach_out, attach_err = attach.communicate(timeout=30)
    assert attach.returncode == 0 and "the hub closed the bus" in attach_err and "Traceback" not in attach_err
    assert firmware.returncode == 0 and plant.returncode == 0, firmware.stderr
    # the plant's own lines only: canopen's SDO server logs every transfer at INFO (off unless -v)
    assert plant_err and all(line.startswith("plant: ") for line in plant_err.splitlines()), plant_err
    assert "Expedited" not in plant_err and "upload" not in plant_err.lower()

    checks = tmp_path / "checks.toml"
    checks.write_text('[tracking]\nhip_mu_deg = 5\n[ending]\nkind = "completed"\n')
    done = subprocess.run([*EXOHIL, "analyse", str(run), "--check", str(checks)], capture_output=True, text=True,
                          timeout=120)
    assert "Traceback" not in done.stderr, done.stderr
    doc = json.loads((run / "metrics.json").read_text())
    # the same numbers as the law run in process on the same wire format (a rehearsal's first test)
    scenario = load_scenario(run / "scenario.toml").with_cycles(CYCLES)
    same = trace_metrics(run_closed_loop(scenario, permille_torque=True), scenario)
    for j in ("hip", "knee"):
        assert np.isclose(doc["controllers"]["eso_mpc"][j]["mu_deg"], same[j]["mu_deg"], rtol=1e-9, atol=0)
    assert doc["bus"]["frames"] > 8 * CYCLES and doc["bus"]["undecodable_frames"] == 0
    assert doc["verdict"]["ending"].startswith("unknown (a run by hand")
    assert (run / "exohil.dbc").exists() and (run / "drive.eds").exists()
    # a by-hand run has no exit codes: the [ending] check cannot pass; the tracking check does
    rows = {line.split()[0]: line.split()[-1] for line in done.stdout.splitlines() if line.startswith(("ending.", "tracking."))}
    assert done.returncode == 1 and rows == {"tracking.eso_mpc.hip_mu_deg": "pass", "ending.kind": "FAIL"}, done.stdout
