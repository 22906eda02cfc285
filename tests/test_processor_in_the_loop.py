"""``--arith m4``: processor in the loop. The generated C step built for Cortex-M4 runs on an
emulated Cortex-M4 (QEMU's mps2-an386) and is fed each cycle's inputs over its serial link by
the firmware process; its commands must be the integer model's, bit for bit (docs/arithmetic.md,
"Processor in the loop"). Where arm-none-eabi-gcc or qemu-system-arm is missing (CI's plain
setup), the tests are skipped and the option says so in one line."""
import json
import random
import shutil
import subprocess
import sys

import pytest
from conftest import frames_by_id, without_progress

from exohil.firmware.arith.runtime import CompiledProgram
from exohil.scenario.loader import load_scenario
from exohil.tools.gen.fixed_check import random_vectors
from exohil.tools.rig.closed_loop import make_controller

HAS_M4 = shutil.which("arm-none-eabi-gcc") is not None and shutil.which("qemu-system-arm") is not None
NEEDS_M4 = pytest.mark.skipif(not HAS_M4, reason="needs gcc-arm-none-eabi and qemu-system-arm "
                                                 "(bash scripts/setup.sh --cross)")
#: a short run; the feedback wait in wall-clock seconds raised: an emulated step over a serial link
#: takes milliseconds, and a loaded machine must not turn that into missed cycles
SHORT = "[run]\ncycles = 200\n[gait]\ncycles = 1\n[supervisor]\nfeedback_timeout_s = 5.0\n"


@NEEDS_M4
def test_the_emulated_cortex_m4_computes_the_integer_models_outputs_and_counters():
    """From random states, saturation-heavy inputs: outputs and counters after every call equal
    the Python integer model's (the counters travel back only when they move)."""
    program = make_controller(load_scenario(None), arith="fixed").program
    target, python = CompiledProgram(program, "m4"), CompiledProgram(program, "fixed")
    rng = random.Random(3)
    try:
        for trial in range(4):
            state = {n: rng.uniform(-0.5, 0.5) for n, _, _ in program.state}
            target.set_state(state)
            python.set_state(state)
            for inputs in random_vectors(program, 40, seed=trial):
                assert target.run(inputs) == python.run(inputs)
                assert list(target.counters) == list(python.counters)
        assert python.total_saturations() > 0                      # the counters' path was exercised
        report = target.target.summary()
        assert report["calls"] == 160 and 500 < report["instructions_median"] < 20000
    finally:
        target.target.close()


@NEEDS_M4
@pytest.mark.slow
@pytest.mark.bus
def test_processor_in_the_loop_over_the_bus_sends_the_integer_models_commands(tmp_path):
    scenario = tmp_path / "short.toml"
    scenario.write_text(SHORT)
    logs, fw = {}, {}
    for arith in ("fixed", "m4"):
        out = tmp_path / arith
        done = subprocess.run([sys.executable, "-m", "exohil", "rehearse", "--no-rerun", "--scenario", str(scenario),
                               "--arith", arith, "--out", str(out)], capture_output=True, text=True, timeout=600)
        assert done.returncode == 0, done.stderr[-2000:]
        logs[arith] = frames_by_id(out)
        fw[arith] = json.loads((out / "metrics.json").read_text())["firmware"]
    for cob_id in (0x201, 0x202, 0x181, 0x182):
        assert len(logs["m4"][cob_id]) >= 200 and logs["m4"][cob_id] == logs["fixed"][cob_id], hex(cob_id)
    assert fw["m4"]["deadline_misses"] == fw["fixed"]["deadline_misses"] == 0
    m4 = fw["m4"]["arith"]["m4"]
    assert fw["m4"]["arith"]["mode"] == "m4" and m4["calls"] >= 200 and m4["instructions_median"] > 500
    lo, hi = m4["estimated_us_at_168_mhz"]
    assert 0 < lo < hi


def test_processor_in_the_loop_is_lock_step_only_or_says_what_is_missing(tmp_path):
    done = subprocess.run([sys.executable, "-m", "exohil", "rehearse", "--arith", "m4", "--realtime", "--cycles", "10",
                           "--out", str(tmp_path / "r")], capture_output=True, text=True, timeout=120, cwd=tmp_path)
    err = without_progress(done.stderr).strip()
    assert done.returncode == 2 and err.count("\n") == 0 and "Traceback" not in done.stderr
    expected = "expected lock-step" if HAS_M4 else "--arith m4 needs"
    assert expected in err, err
