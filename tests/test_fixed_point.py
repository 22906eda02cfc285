"""The fixed-point controller: the generated C against the Python integer model on golden
vectors, the integer model against float, and the float program against model/leg_dynamics."""
import dataclasses
import json
import random
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from exohil.design.gains_builder import compute_gains
from exohil.firmware.joint_law import JointLaw
from exohil.firmware.registry import CONTROLLERS, FIXED_POINT
from exohil.firmware.step_program import controller_program
from exohil.model.leg_dynamics import bias_torques, mass_matrix, motor_from_generalized
from exohil.model.leg_params import LegParams
from exohil.scenario.loader import load_scenario
from exohil.tools.cli.main import main
from exohil.tools.rig.closed_loop import make_controller, run_closed_loop, trace_metrics
from exohil.firmware.arith.emit_python import compile_step
from exohil.firmware.arith.native import build_host_step
from exohil.firmware.arith.cortex_m4 import M4_FLAGS, m4_step_time_us
from exohil.tools.gen.fixed_check import (cross_compile, nominal_vectors, random_vectors, replay, run_on_cortex_m4,
                                          step_hashes)

ROOT = Path(__file__).resolve().parents[1]


def two_cycles_for(short_gait, name):
    """Two gait cycles for controller ``name``: the default scenario, but ``eso_mpc_paper`` on the
    paper's set-up (10 ms): with its literal Np = 5 no design of it at 2 ms fits the integer
    model's formats (docs/paper-notes.md, "The design rule")."""
    if name != "eso_mpc_paper":
        return short_gait.with_sensor_for(name)
    paper = load_scenario(ROOT / "model" / "scenarios" / "paper_10ms.toml")
    return paper.with_section(gait=dataclasses.replace(paper.gait, cycles=2))
NEEDS_GCC = pytest.mark.skipif(shutil.which("gcc") is None, reason="no host C compiler (scripts/setup.sh installs gcc)")
NEEDS_ARM = pytest.mark.skipif(shutil.which("arm-none-eabi-gcc") is None, reason="gcc-arm-none-eabi not installed")
NEEDS_M4 = pytest.mark.skipif(shutil.which("arm-none-eabi-gcc") is None or shutil.which("qemu-system-arm") is None,
                              reason="needs gcc-arm-none-eabi and qemu-system-arm (bash scripts/setup.sh --cross)")

VARIANTS = {name: {} for name in FIXED_POINT}
VARIANTS["eso_mpc, rate limit + reference feed-forward"] = dict(torque_rate_limit_nm=2.0, reference_feedforward=True)
VARIANTS["eso_mpc, per-joint saturation"] = dict(saturation="per_joint")
VARIANTS["eso_mpc_paper, direction-preserving saturation"] = dict(saturation="direction")
VARIANTS["eso_mpc_paper, current form + compensation"] = dict(observer_form="current", compensate_disturbance=True)


def program_for(label):
    name = label.split(",")[0]
    params = dataclasses.replace(CONTROLLERS[name].default_params(0.01, "ideal"), **VARIANTS[label])
    gains = compute_gains(name, params, 0.01, with_stability=False)
    return controller_program(gains, LegParams(), 0.01, (50.0, 25.0))


@NEEDS_GCC
@pytest.mark.parametrize("name", ["eso_mpc", "eso_mpc_paper", "eso_mpc_sensor"])
def test_generated_c_is_bit_exact_on_the_nominal_gait(short_gait, tmp_path, name):
    s = two_cycles_for(short_gait, name)
    program, initial, inputs = nominal_vectors(s, name)
    result = replay(program, build_host_step(program, tmp_path), initial, inputs)
    assert result["steps"] == round(4.0 / s.run.ts_s) and result["first_mismatch"] is None, result   # two 2 s cycles
    if name == "eso_mpc_sensor":                            # the measured torques are inputs that move
        at = [n for n, _ in program.inputs].index("hip_tau_meas")
        assert len({v[at] for v in inputs}) > 100


@NEEDS_GCC
@pytest.mark.parametrize("label", list(VARIANTS))
def test_generated_c_is_bit_exact_on_a_saturation_heavy_random_run(tmp_path, label):
    program = program_for(label)
    state = [random.Random(7).randint(-2 ** 31, 2 ** 31 - 1) for _ in program.state]
    result = replay(program, build_host_step(program, tmp_path), state, random_vectors(program, 3000, seed=11))
    assert result["first_mismatch"] is None, result
    assert result["saturations"] > 1000 and result["saturated_signals"] >= 8, result


UBSAN_REPLAY = """
import json, sys
from pathlib import Path
from tests.test_fixed_point import program_for
from exohil.firmware.arith.native import build_host_step
from exohil.tools.gen.fixed_check import random_vectors, replay
program = program_for(sys.argv[1])
c_step = build_host_step(program, Path(sys.argv[2]), sanitize=True)
print(json.dumps(replay(program, c_step, [0] * len(program.state), random_vectors(program, 3000, seed=12))))
"""


@NEEDS_GCC
@pytest.mark.parametrize("label", ["eso_mpc", "eso_mpc, rate limit + reference feed-forward",
                                   "eso_mpc, per-joint saturation"])
def test_the_c_step_has_no_undefined_behaviour_when_everything_saturates(tmp_path, label):
    # UBSan aborts the process on signed overflow or a bad shift: run the replay in a child
    done = subprocess.run([sys.executable, "-c", UBSAN_REPLAY, label, str(tmp_path)], capture_output=True,
                          text=True, timeout=120, cwd=ROOT)
    assert done.returncode == 0 and "runtime error" not in done.stderr, done.stderr[-2000:]
    result = json.loads(done.stdout)
    assert result["first_mismatch"] is None and result["saturations"] > 1000


def test_the_integer_model_tracks_like_float_without_saturating(short_gait):
    runs = {}
    for arith in ("float", "fixed"):
        controller = make_controller(short_gait, "eso_mpc", arith=arith)
        runs[arith] = (trace_metrics(run_closed_loop(short_gait, controller), short_gait), controller)
    (fl, _), (fx, fixed) = runs["float"], runs["fixed"]
    for j in ("hip", "knee"):
        assert abs(fx[j]["mu_deg"] - fl[j]["mu_deg"]) <= 0.01 * fl[j]["mu_deg"]
        assert fx[j]["mu_deg"] != fl[j]["mu_deg"]              # it is a different arithmetic
    assert fixed.run.saturations() == {}


def test_the_counters_see_saturation_of_a_design_too_fast_for_its_formats():
    # an observer far too fast for its Q formats: l3 still fits, but d̂ leaves ±8192 rad/s²
    params = dataclasses.replace(CONTROLLERS["eso_mpc"].default_params(0.01, "ideal"), omega_o_rad_s=100.0)
    gains = compute_gains("eso_mpc", params, 0.01, with_stability=False)
    controller = make_controller_for(gains, LegParams(), "fixed")
    controller.reset((0.5, 0.0))
    for k in range(50):
        controller.step(k, (0.5 + (0.3 if k % 2 else -0.3), 0.0))    # a chattering encoder
    sat = controller.run.saturations()
    assert sat and controller.diagnostics()["arith_saturations"] == sum(sat.values())


def test_the_float_program_computes_the_model_equations():
    # one step from a random state: the torques must be M̂·v + h of model/leg_dynamics, mapped to
    # the motors, with v from the joint statements alone
    name = "eso_mpc"
    params = CONTROLLERS[name].default_params(0.01, "ideal")
    gains = compute_gains(name, params, 0.01, with_stability=False)
    leg = LegParams()
    ctrl = make_controller_for(gains, leg)
    rng = random.Random(5)
    state = {n: rng.uniform(-0.5, 0.5) for n, _, _ in ctrl.program.state}
    ctrl.run.set_state(state)
    y_hip, y_knee = 0.4, 0.9
    theta, phi = y_hip, y_hip - y_knee
    refs = ctrl.rows[3]
    out = dict(zip(ctrl.program.outputs, ctrl.run.run((y_hip, y_knee) + refs)))
    v, rates = [], []
    for j, y, r in (("hip", theta, refs[:5]), ("knee", phi, refs[5:])):
        law = JointLaw(getattr(gains, j), 0.01, params)
        law.set_state({n[len(j) + 1:]: x for n, x in state.items() if n.startswith(j + "_")})
        v.append(law.command(y, r))
        rates.append(law.estimate()[1])
    m11, m12, m22 = mass_matrix(leg, theta, phi)
    h1, h2 = bias_torques(leg, theta, rates[0], phi, rates[1])
    hip, knee = motor_from_generalized(m11 * v[0] + m12 * v[1] + h1, m12 * v[0] + m22 * v[1] + h2)
    assert out["hip_cmd"] == pytest.approx(hip, rel=1e-12) and out["knee_cmd"] == pytest.approx(knee, rel=1e-12)


def make_controller_for(gains, leg, arith="float"):
    from exohil.firmware.observer_mpc import ObserverMpc
    from exohil.model.reference import build_reference
    from exohil.scenario.loader import load_scenario
    s = load_scenario()
    s = s.with_section(run=dataclasses.replace(s.run, ts_s=gains.ts_s))       # the reference at the gains' period
    return ObserverMpc(gains, leg, build_reference(s), gains.ts_s, (50.0, 25.0), arith)


@pytest.mark.cross
@NEEDS_ARM
def test_cortex_m4_build_calls_no_soft_helper_and_m0_would(tmp_path):
    program = program_for("eso_mpc")
    m4 = cross_compile(program, tmp_path / "m4")
    assert m4["soft_helpers"] == [] and 1000 < m4["text_bytes"] < 64 * 1024
    m0 = cross_compile(program, tmp_path / "m0", flags=["-mcpu=cortex-m0", "-mthumb"])
    assert "__aeabi_lmul" in m0["soft_helpers"]        # the check sees a soft 64-bit multiply
    assert M4_FLAGS[0] == "-mcpu=cortex-m4"


@pytest.mark.cross
@NEEDS_M4
def test_on_an_emulated_cortex_m4_the_c_step_is_bit_exact(short_gait, tmp_path):
    program, initial, inputs = nominal_vectors(short_gait, "eso_mpc")
    run = run_on_cortex_m4(program, initial, inputs, tmp_path / "nominal")
    assert run["steps_run"] == len(inputs) == 2000 and run["first_mismatch_step"] is None, run
    # SysTick under -icount counts the emulated instructions inside the step: a step of this size
    # is some thousands, far below what one 2 ms period holds even at 1.5 cycles each
    lo, hi = m4_step_time_us(run["instructions_per_step"])
    assert 500 < run["instructions_per_step"] < 20_000 and hi < 0.1 * 1e6 * short_gait.run.ts_s
    randoms = random_vectors(program, 2000, seed=13)
    run = run_on_cortex_m4(program, [0] * len(program.state), randoms, tmp_path / "random")
    assert run["steps_run"] == 2000 and run["first_mismatch_step"] is None, run
    # the comparison can fail: the board's hashes against the model started one LSB elsewhere
    other = [1] + [0] * (len(program.state) - 1)
    assert step_hashes(program, other, randoms)[0] != run["hashes"][0]


@pytest.mark.slow
@NEEDS_GCC
def test_fixed_check_command_reports_bit_exact(tmp_path, capsys):
    assert main(["fixed-check", "--random-steps", "500", "--out", str(tmp_path), "--json", str(tmp_path / "r.json")]) == 0
    text = capsys.readouterr().out
    on_m4 = shutil.which("arm-none-eabi-gcc") and shutil.which("qemu-system-arm")
    assert text.count("bit-exact") == (4 if on_m4 else 2) and "DIFFERS" not in text
    assert (tmp_path / "golden_vectors.json").exists() and (tmp_path / "eso_mpc_step.c").exists()


def test_fixed_check_refuses_an_unusable_out_dir_in_one_line(tmp_path, capsys):
    blocker = tmp_path / "file"
    blocker.write_text("")
    assert main(["fixed-check", "--out", str(blocker / "sub"), "--random-steps", "10"]) == 2
    err = capsys.readouterr().err
    assert err.startswith(f"error: --out {blocker / 'sub'}: cannot create") and err.count("\n") == 1


def test_fixed_check_refuses_a_float_only_controller_in_one_line(capsys):
    assert main(["fixed-check", "--controller", "pid"]) == 2
    err = capsys.readouterr().err
    assert err.startswith("error: --controller pid: expected a controller with a fixed-point form") and err.count("\n") == 1


def test_a_design_that_does_not_fit_is_refused_for_fixed_point_in_one_line(write_toml, capsys):
    # the paper's ESO at ω_o = 125 rad/s and 10 ms: l3 = ω_o³·Ts = 19 531 1/s² leaves its Q17 format
    path = write_toml('[run]\nts_s = 0.01\nsubsteps = 10\n[gait]\ncycles = 1\n[controller]\nname = "eso_mpc_paper"\n'
                      '[controller.eso_mpc_paper]\nomega_o_rad_s = 125.0\n')
    assert main(["simulate", "--scenario", str(path), "--arith", "fixed"]) == 2
    err = capsys.readouterr().err
    assert err.startswith("error: --arith fixed refused for eso_mpc_paper: hip_l3: l3 = 19531.2") and err.count("\n") == 1
    assert main(["simulate", "--scenario", str(path)]) == 0          # float takes the same design


def test_float_only_controllers_refuse_fixed_point_in_one_line(write_toml, capsys):
    path = write_toml('[gait]\ncycles = 1\n[controller]\nname = "pid"\n')
    assert main(["simulate", "--scenario", str(path), "--arith", "fixed"]) == 2
    err = capsys.readouterr().err
    assert err.startswith("error: --arith fixed: controller 'pid' runs in float only") and err.count("\n") == 1


@pytest.mark.parametrize("name", ["eso_mpc", "eso_mpc_paper", "eso_mpc_sensor"])
def test_on_identical_inputs_the_integer_model_stays_below_one_permille_of_torque(short_gait, name):
    # the arithmetic's own error, without the closed loop's encoder-count flips: every torque of
    # the integer model within the drives' 1 ‰ command step of the float model's
    program, initial, inputs = nominal_vectors(two_cycles_for(short_gait, name), name)
    fmts = program.formats()
    fixed, floating = compile_step(program, "fixed"), compile_step(program, "float")
    s_fixed = list(initial)
    s_float = [raw * f.lsb for (_, f, _), raw in zip(program.state, initial)]
    counters = [0] * len(program.counters())
    permille = (short_gait.drives.hip_rated_torque_nm / 1000, short_gait.drives.knee_rated_torque_nm / 1000)
    worst = [0.0, 0.0]
    for values in inputs:
        a = fixed(s_fixed, counters, values)
        b = floating(s_float, [], tuple(v * f.lsb for v, (_, f) in zip(values, program.inputs)))
        for i in range(2):
            worst[i] = max(worst[i], abs(a[i] * fmts[program.outputs[i]].lsb - b[i]))
    assert worst[0] < permille[0] and worst[1] < permille[1], worst
    assert worst[0] > 0.0                                   # the two arithmetics do differ
