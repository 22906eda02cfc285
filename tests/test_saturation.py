"""Torque saturation of the observer + MPC step: per joint, or one factor for both joints so the
torque vector keeps its direction (``[controller.*] saturation``), in float and in integers, and
what it does for the incremental law under saturation stress (docs/paper-notes.md)."""
import dataclasses
import random

import pytest

from exohil.design.gains_builder import compute_gains
from exohil.firmware.arith.runtime import CompiledProgram
from exohil.firmware.registry import CONTROLLERS
from exohil.firmware.step_program import controller_program
from exohil.model.leg_params import LegParams
from exohil.plant.mismatch import MismatchParams
from exohil.tools.studies.experiments import run_one, stressed, with_timing

LIMITS_NM = (50.0, 25.0)


def saturated_steps(saturation: str, arith: str, steps: int = 400):
    """(hip_cmd, knee_cmd, hip_out, knee_out) of steps from random states where a limit was hit."""
    params = dataclasses.replace(CONTROLLERS["eso_mpc"].default_params(0.01, "next_sync"), saturation=saturation)
    program = controller_program(compute_gains("eso_mpc", params, 0.01, with_stability=False), LegParams(), 0.01,
                                 LIMITS_NM)
    run = CompiledProgram(program, arith)
    rng, fmts, out = random.Random(3), program.formats(), []
    for _ in range(steps):
        run.set_state({n: rng.uniform(-2.0, 2.0) for n, _, _ in program.state})
        inputs = tuple(run.to_machine(rng.uniform(-1.0, 1.0), f) for _, f in program.inputs)
        o = run.output_values(run.run(inputs))
        if o["hip_out"] != o["hip_cmd"] or o["knee_out"] != o["knee_cmd"]:
            out.append((o["hip_cmd"], o["knee_cmd"], o["hip_out"], o["knee_out"]))
    assert len(out) > steps // 4, "the random states should saturate often"
    return out, fmts["hip_out"].lsb if arith == "fixed" else 0.0


@pytest.mark.parametrize("arith", ["float", "fixed"])
def test_direction_saturation_scales_both_torques_by_one_factor_within_the_limits(arith):
    rows, lsb = saturated_steps("direction", arith)
    for hip_cmd, knee_cmd, hip_out, knee_out in rows:
        assert abs(hip_out) <= LIMITS_NM[0] and abs(knee_out) <= LIMITS_NM[1]
        # the joint that exceeds its limit most meets it; the other is scaled by the same factor
        scale = min(LIMITS_NM[0] / abs(hip_cmd) if abs(hip_cmd) > LIMITS_NM[0] else 1.0,
                    LIMITS_NM[1] / abs(knee_cmd) if abs(knee_cmd) > LIMITS_NM[1] else 1.0)
        tol = 1e-9 if arith == "float" else 2e-8 * max(abs(hip_cmd), abs(knee_cmd)) + lsb
        assert hip_out == pytest.approx(scale * hip_cmd, abs=tol)
        assert knee_out == pytest.approx(scale * knee_cmd, abs=tol)


def test_per_joint_saturation_clamps_each_torque_and_turns_the_vector():
    rows, _ = saturated_steps("per_joint", "float")
    turned = 0
    for hip_cmd, knee_cmd, hip_out, knee_out in rows:
        assert hip_out == max(-LIMITS_NM[0], min(LIMITS_NM[0], hip_cmd))
        assert knee_out == max(-LIMITS_NM[1], min(LIMITS_NM[1], knee_cmd))
        turned += abs(hip_out * knee_cmd - knee_out * hip_cmd) > 1e-6 * abs(hip_cmd * knee_cmd)
    assert turned > len(rows) // 2


def stressed_draw(seed: int, saturation: str):
    """Draw ``seed`` of ±20 % under saturation stress (human ×2, spasms), two gait cycles, the
    paper's zero-delay timing: the runs of docs/paper-notes.md where per-joint clamping diverged."""
    from exohil.scenario.loader import load_scenario
    s = with_timing(load_scenario(), "ideal")
    s = s.with_section(gait=dataclasses.replace(s.gait, cycles=2))
    own = s.params_for("eso_mpc")
    s = s.with_section(controller=dataclasses.replace(s.controller, params={
        **s.controller.params, "eso_mpc": dataclasses.replace(own, saturation=saturation)}))
    return run_one(stressed(s.with_section(mismatch=MismatchParams(percent=20.0, seed=seed))), "eso_mpc")


@pytest.mark.parametrize("seed", [1005, 1008])
def test_direction_saturation_recovers_where_per_joint_clamping_locks_into_the_limits(seed):
    locked = stressed_draw(seed, "per_joint")
    assert locked["verdict"] == "diverged" and locked["knee"]["at_limit_pct"] > 50, locked["knee"]
    kept = stressed_draw(seed, "direction")
    assert kept["verdict"] == "ok", kept["verdict"]
    for j in ("hip", "knee"):
        assert kept[j]["mu_deg"] < 5.0 and kept[j]["at_limit_pct"] < 10, kept[j]
