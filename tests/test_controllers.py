"""Every compared controller on the default gait, anti-windup, the gains file, fuzzy rules."""
import dataclasses
import json

import numpy as np
import pytest

from exohil.design.gains_builder import compute_gains
from exohil.firmware import fuzzy
from exohil.firmware.gains import GainsError, load_gains
from exohil.firmware.registry import COMPARED, CONTROLLERS
from exohil.firmware.reference_table import shape_steps
from exohil.plant.sensors import ActuatorParams
from exohil.tools.rig.closed_loop import build_reference, make_controller, run_closed_loop, trace_metrics
from exohil.tools.bench.numpy_law import NumpyObserverMpc

# μ bounds (deg) on two cycles of the default gait: an order of magnitude above what each
# controller measures (docs/paper-notes.md), far below what an untracked gait gives (> 5°)
BOUNDS = {"pid": (2.0, 4.0), "fuzzy_pid": (2.0, 4.0), "mpc_fd": (0.5, 1.0), "mpc_observer": (2.0, 4.0),
          "eso_mpc_paper": (2.0, 4.0), "eso_mpc": (0.5, 1.5), "mpc_ff": (1.0, 3.0),
          "eso_mpc_sensor": (0.25, 0.75)}


@pytest.mark.parametrize("timing", ["ideal", "next_sync"])
@pytest.mark.parametrize("name", COMPARED)
def test_each_controller_tracks_the_default_gait(short_gait, name, timing):
    """Each on its design for 2 ms and that timing (the default scenario's period)."""
    s = short_gait.with_section(drives=dataclasses.replace(short_gait.drives, rpdo_apply=timing)).with_sensor_for(name)
    m = trace_metrics(run_closed_loop(s, make_controller(s, name)), s)
    hip, knee = BOUNDS[name]
    assert m["hip"]["mu_deg"] < hip and m["knee"]["mu_deg"] < knee, m
    assert m["hip"]["at_limit_pct"] < 5.0


def tight_step(scenario, name, hip_limit_nm=40.0):
    """The Fig. 4 step with a hip limit that the move saturates but the end point does not need,
    under the paper's zero-delay timing: what anti-windup alone does. (Under next_sync the same
    unshaped, saturated step does not recover: docs/paper-notes.md, "Drive timing".)"""
    scenario = scenario.with_section(drives=dataclasses.replace(scenario.drives, rpdo_apply="ideal"))
    s = scenario.with_section(run=dataclasses.replace(scenario.run, reference="step"),
                              step=dataclasses.replace(scenario.step, duration_s=5.0),
                              actuators=ActuatorParams(hip_torque_limit_nm=hip_limit_nm, knee_torque_limit_nm=25.0),
                              controller=dataclasses.replace(scenario.controller, name=name, params={
                                  name: dataclasses.replace(scenario.params_for(name), prefilter_s=0.0)}))
    return s, run_closed_loop(s, make_controller(s, name))


def paper_setup():
    """The paper's set-up (10 ms): where the paper-faithful design has a usable design (its
    literal Np = 5 at 2 ms only chatters; docs/paper-notes.md, "The design rule")."""
    from pathlib import Path
    from exohil.scenario.loader import load_scenario
    return load_scenario(Path(__file__).resolve().parents[1] / "model" / "scenarios" / "paper_10ms.toml")


@pytest.mark.parametrize("name", ["eso_mpc_paper", "eso_mpc"])
def test_anti_windup_keeps_torque_bounded_and_recovers(scenario, name):
    base = paper_setup() if name == "eso_mpc_paper" else scenario
    s, tr = tight_step(base, name)
    hip = tr.applied_nm[:, 0]
    assert np.max(np.abs(hip)) <= 40.0
    assert np.mean(np.abs(hip) >= 40.0 - 1e-9) > 0.01            # the step did saturate
    last = round(2.0 / s.run.ts_s)                                # the last 2 s
    end = np.abs(np.degrees(tr.error_rad[-last:, 0]))
    # and the loop came back to where the same design is when nothing saturates (a limit the
    # step never reaches): the human-torque level of its own tracking
    _, free = tight_step(base, name, hip_limit_nm=500.0)
    free_end = np.abs(np.degrees(free.error_rad[-last:, 0])).mean()
    assert np.all(np.isfinite(end)) and end.mean() < 1.5 * free_end + 0.1, (end.mean(), free_end)


def test_without_anti_windup_the_incremental_law_runs_away(scenario):
    # the same step, but the law continues from its own command instead of the applied torque
    from exohil.firmware import observer_mpc
    s, good = tight_step(scenario, "eso_mpc_paper")

    p, ts = s.params_for("eso_mpc_paper"), s.run.ts_s
    bad_ctrl = observer_mpc.ObserverMpc(compute_gains("eso_mpc_paper", p, ts, with_stability=False, timing=s.drives.timing),
                                        s.leg, build_reference(s), ts, s.actuators.limits_nm, anti_windup=False)
    bad = run_closed_loop(s, bad_ctrl)
    last = round(2.0 / ts)                                            # the last 2 s
    good_err = np.mean(np.abs(np.degrees(good.error_rad[-last:, 0])))
    bad_err = np.mean(np.abs(np.degrees(bad.error_rad[-last:, 0])))
    assert not np.isfinite(bad_err) or bad_err > 5 * good_err, (good_err, bad_err)


def test_step_shaping_leaves_smooth_references_alone_and_shapes_steps():
    smooth = list(np.sin(np.linspace(0, 3, 300)))
    assert shape_steps(smooth, 0.01, 0.5) == smooth
    step = [0.0] * 10 + [1.0] * 100
    shaped = shape_steps(step, 0.01, 0.5)
    assert shaped[10] == 0.0 and shaped[60] == 1.0 and 0.0 < shaped[35] < 1.0
    assert max(abs(b - a) for a, b in zip(shaped, shaped[1:])) < 0.05


def test_gains_file_round_trip_and_refusals(tmp_path):
    p = CONTROLLERS["eso_mpc"].default_params(0.01, "next_sync")
    g = compute_gains("eso_mpc", p, 0.01)
    path = tmp_path / "g.json"
    path.write_text(g.to_json())
    loaded = load_gains(path)
    assert loaded == g
    loaded.check_matches("eso_mpc", 0.01, p)
    with pytest.raises(GainsError, match="Ts = 0.01 s, the scenario has Ts = 0.005 s"):
        loaded.check_matches("eso_mpc", 0.005, p)
    with pytest.raises(GainsError, match="omega_o_rad_s"):
        loaded.check_matches("eso_mpc", 0.01, dataclasses.replace(p, omega_o_rad_s=99.0))
    with pytest.raises(GainsError, match="controller 'eso_mpc'"):
        loaded.check_matches("mpc_fd", 0.01, p)
    doc = json.loads(path.read_text())
    doc["format"] = "other"
    path.write_text(json.dumps(doc))
    with pytest.raises(GainsError, match="format"):
        load_gains(path)


def test_a_controller_from_a_gains_file_runs_like_one_from_memory(short_gait, tmp_path):
    p = short_gait.params_for("eso_mpc")
    path = tmp_path / "g.json"
    path.write_text(compute_gains("eso_mpc", p, short_gait.run.ts_s, timing=short_gait.drives.timing).to_json())
    a = run_closed_loop(short_gait, make_controller(short_gait, "eso_mpc", load_gains(path)))
    b = run_closed_loop(short_gait, make_controller(short_gait, "eso_mpc"))
    assert np.array_equal(a.applied_nm, b.applied_nm)


@pytest.mark.parametrize("name", ["eso_mpc_paper", "eso_mpc"])
def test_numpy_benchmark_variant_computes_the_same_law(short_gait, name):
    p = short_gait.params_for(name)
    ts = short_gait.run.ts_s
    g = compute_gains(name, p, ts, with_stability=False, timing=short_gait.drives.timing)
    ref = build_reference(short_gait)
    a = run_closed_loop(short_gait, make_controller(short_gait, name, g))
    b = run_closed_loop(short_gait, NumpyObserverMpc(g, short_gait.leg, ref, ts, short_gait.actuators.limits_nm,
                                                     short_gait.run.start_blend_s))
    assert np.max(np.abs(a.applied_nm - b.applied_nm)) < 1e-6


def test_fuzzy_rules_hit_the_table_at_set_peaks_and_blend_between():
    assert fuzzy.infer(0.0, 0.0) == (fuzzy.DELTA_KP[3][3], fuzzy.DELTA_KI[3][3], fuzzy.DELTA_KD[3][3])
    assert fuzzy.infer(-3.0, 3.0)[0] == fuzzy.DELTA_KP[0][6]
    assert fuzzy.infer(9.0, -9.0) == fuzzy.infer(3.0, -3.0)                # saturating universe
    mid = fuzzy.infer(0.5, 0.0)[0]
    assert mid == pytest.approx(0.5 * fuzzy.DELTA_KP[3][3] + 0.5 * fuzzy.DELTA_KP[4][3])
