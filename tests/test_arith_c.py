"""``--arith c``: the generated C step compiled with the host's gcc, loaded with ctypes and called
every cycle by the firmware process, against the Python integer model (``--arith fixed``): the
same frames on the bus, cycle for cycle (docs/fixed-point.md, "The C step in the loop")."""
import dataclasses
import json
import os
import random
import shutil
import subprocess
import sys
from pathlib import Path

import pytest
from conftest import frames_by_id, without_progress

from exohil.bus.connect import BusConfig
from exohil.firmware.arith.native import CStep, CompilerError, cached_step
from exohil.firmware.arith.runtime import CompiledProgram
from exohil.scenario.loader import load_scenario
from exohil.tools.rig.closed_loop import make_controller
from exohil.tools.rig.options import Recording, RehearsalOptions
from exohil.tools.rig.rehearsal import rehearse

NEEDS_GCC = pytest.mark.skipif(shutil.which("gcc") is None, reason="no gcc (bash scripts/setup.sh installs it)")
pytestmark = [NEEDS_GCC]

ROOT = Path(__file__).resolve().parents[1]
RPDO1 = {0x201: "hip", 0x202: "knee"}
TPDO1 = (0x181, 0x182)
DIAG_ARITH = 0x490
#: torque limits far below what the gait needs, and a strong human: the torques sit at their limits,
#: the fixed-point words saturate, and the supervisor ends the run in its safe state
SATURATING = """[gait]
cycles = 1

[human]
thigh_smooth_nm = 12.0
shank_smooth_nm = 8.0
noise_std_nm = 1.0

[actuators]
hip_torque_limit_nm = 28.0
knee_torque_limit_nm = 3.0
"""


@pytest.fixture(scope="module")
def cache(tmp_path_factory):
    """A C-step cache of this module's own (the firmware processes inherit it)."""
    folder = tmp_path_factory.mktemp("c_cache")
    old = os.environ.get("EXOHIL_CACHE_DIR")
    os.environ["EXOHIL_CACHE_DIR"] = str(folder)
    yield folder
    if old is None:
        os.environ.pop("EXOHIL_CACHE_DIR", None)
    else:
        os.environ["EXOHIL_CACHE_DIR"] = old


def lockstep(out: Path, scenario_path: Path | None, arith: str) -> dict:
    scenario = load_scenario(scenario_path)
    rehearse(scenario, RehearsalOptions(BusConfig(None, None, None, "embedded"), out,
                                        str(scenario_path) if scenario_path else None, arith,
                                        recording=Recording(rerun=False), fail_on_ending=False))
    return json.loads((out / "metrics.json").read_text())


@pytest.mark.slow
@pytest.mark.bus
@pytest.mark.parametrize("case", ["default", "saturating"])
def test_the_c_step_over_the_bus_sends_the_integer_models_commands_on_every_cycle(case, cache, tmp_path):
    path = None
    if case == "saturating":
        path = tmp_path / "saturating.toml"
        path.write_text(SATURATING)
    runs = {arith: lockstep(tmp_path / arith, path, arith) for arith in ("fixed", "c")}
    logs = {arith: frames_by_id(tmp_path / arith) for arith in runs}
    fw = {arith: runs[arith]["firmware"] for arith in runs}
    assert fw["c"]["arith"]["mode"] == "c" and fw["fixed"]["arith"]["mode"] == "fixed"
    assert fw["c"]["arith"]["c_build"]["library"].startswith(str(cache))
    for cob_id, joint in RPDO1.items():            # the commands, frame by frame
        fixed, c = logs["fixed"][cob_id], logs["c"][cob_id]
        assert len(fixed) >= fw["fixed"]["cycles"] > 300, joint
        first = next((i for i, (a, b) in enumerate(zip(fixed, c)) if a != b), None)
        assert first is None and len(fixed) == len(c), f"{joint}: RPDO1 differs from frame {first}"
    for cob_id in TPDO1:                           # and so what the leg did
        assert logs["fixed"][cob_id] == logs["c"][cob_id]
    # DIAG_Arith: the saturation counters the same, only the mode (its low 2 bits) says which ran
    masked = {arith: [bytes([d[0] & ~3]) + d[1:] for d in logs[arith][DIAG_ARITH]] for arith in logs}
    assert masked["fixed"] == masked["c"] and {d[0] & 3 for d in logs["c"][DIAG_ARITH]} == {2}
    assert fw["c"]["arith"]["saturations"] == fw["fixed"]["arith"]["saturations"]
    calls = {arith: fw[arith]["arith"]["step_us"]["calls"] for arith in runs}   # timed at every call
    assert calls["c"] == calls["fixed"] > 100
    if case == "saturating":                       # the law runs until the fault, the safe state after it
        assert fw["c"]["state"] == "SAFE_STOP" and sum(fw["c"]["arith"]["saturations"].values()) > 0
        assert runs["c"]["controllers"]["eso_mpc"]["knee"]["at_limit_pct"] > 20.0
    else:
        assert fw["c"]["state"] == "DONE" and runs["c"]["verdict"]["overall"] == "ok"
        assert fw["c"]["cycles"] == 5000 and calls["c"] >= 5000


def test_the_cache_builds_a_step_once_and_anew_for_other_gains(cache):
    scenario = load_scenario(None)
    first = make_controller(scenario, arith="c").run.native
    again = make_controller(scenario, arith="c").run.native
    assert again.key == first.key and not again.compiled and again.library == first.library
    lowered = scenario.with_section(actuators=dataclasses.replace(
        scenario.actuators, hip_torque_limit_nm=45.0, knee_torque_limit_nm=20.0))   # the limits are constants of it
    other = make_controller(lowered, arith="c").run.native
    assert other.key != first.key and other.compiled and Path(other.library).exists()


def test_the_c_step_takes_lists_and_its_own_arrays_alike(cache):
    """The replays' path (lists, copied in and out) and the loop's (its own ctypes arrays, updated
    in place) give the integer model's outputs, state and counters from random states."""
    controller = make_controller(load_scenario(None), arith="fixed")
    program = controller.program
    step: CStep = cached_step(program)
    python = CompiledProgram(program, "fixed")
    rng = random.Random(5)
    for trial in range(20):
        state = [rng.randint(-2 ** 27, 2 ** 27) for _ in program.state]
        lists, arrays = (list(state), [0] * len(program.counters())), (step.new_state(), step.new_counters())
        arrays[0][:] = state
        python.state[:], python.counters[:] = state, [0] * len(program.counters())
        for k in range(20):
            inputs = tuple(rng.randint(-2 ** 28, 2 ** 28) for _ in program.inputs)
            assert step(*lists, inputs) == step(*arrays, inputs) == python.run(inputs)
            assert lists[0] == list(arrays[0]) == python.state and lists[1] == list(arrays[1]) == python.counters


def test_a_missing_compiler_is_one_line_naming_it(tmp_path, cache):
    env = {**os.environ, "EXOHIL_CC": "no-such-cc"}
    for args in (["rehearse", "--arith", "c", "--cycles", "100", "--out", str(tmp_path / "r")],
                 ["simulate", "--arith", "c", "--cycles", "100"]):
        done = subprocess.run([sys.executable, "-m", "exohil", *args], capture_output=True, text=True,
                              timeout=120, env=env, cwd=tmp_path)
        err = without_progress(done.stderr).strip()
        assert done.returncode == 2 and err.count("\n") == 0, (args, done.stderr)
        assert "no-such-cc" in err and "not found" in err and "Traceback" not in done.stderr
    with pytest.raises(CompilerError, match="no-such-cc"):
        cached_step(make_controller(load_scenario(None), arith="fixed").program, compiler="no-such-cc")
