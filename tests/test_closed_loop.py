import dataclasses

import numpy as np

from exohil.tools.rig.closed_loop import make_controller, reference_torque_demand_nm, run_closed_loop, trace_metrics


def test_the_loop_is_deterministic(short_gait):
    a = run_closed_loop(short_gait)
    b = run_closed_loop(short_gait)
    assert np.array_equal(a.true_rad, b.true_rad)
    assert np.array_equal(a.applied_nm, b.applied_nm)


def test_computed_torque_pd_tracks_the_default_gait(short_gait):
    m = trace_metrics(run_closed_loop(short_gait, make_controller(short_gait, "ct_pd")), short_gait)
    # a 15 rad/s computed-torque loop against a few N·m of human torque: degrees, not tens
    assert m["hip"]["mu_deg"] < 2.0 and m["knee"]["mu_deg"] < 5.0
    assert m["hip"]["at_limit_pct"] == 0.0


def test_without_control_the_leg_does_not_track(short_gait):
    class Zero:
        name = "zero"
        def reset(self, measured): pass
        def step(self, k, measured): return 0.0, 0.0
        def diagnostics(self): return {}
    m = trace_metrics(run_closed_loop(short_gait, Zero()), short_gait)
    assert m["hip"]["mu_deg"] > 5.0


def test_applied_torque_never_exceeds_the_drive_limits(short_gait):
    class Huge:
        name = "huge"
        def reset(self, measured): pass
        def step(self, k, measured): return (1e3, -1e3) if k % 2 else (-1e3, 1e3)
        def diagnostics(self): return {}
    tr = run_closed_loop(short_gait.with_section(gait=dataclasses.replace(short_gait.gait, cycles=1)), Huge())
    assert np.max(np.abs(tr.applied_nm[:, 0])) == 50.0 and np.max(np.abs(tr.applied_nm[:, 1])) == 25.0


def test_default_gait_period_is_within_the_torque_limits(scenario):
    hip, knee = reference_torque_demand_nm(scenario)
    assert hip < 0.7 * scenario.actuators.hip_torque_limit_nm
    assert knee < 0.7 * scenario.actuators.knee_torque_limit_nm
