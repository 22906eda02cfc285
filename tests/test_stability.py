"""The stability check: the implemented loop versus eq. (22), checked against simulation."""
import dataclasses

import numpy as np
import pytest

from exohil.design.discretize import delayed_joint_model
from exohil.design.gains_builder import compute_gains
from exohil.design.stability import implemented_matrix, loop_states, paper_matrix, spectral_radius
from exohil.firmware.joint_law import JointLaw
from exohil.firmware.registry import CONTROLLERS
from exohil.model.drive_timing import DriveTiming
from exohil.tools.rig.closed_loop import make_controller, run_closed_loop, trace_metrics


def gains_for(name, timing="next_sync", **changes):
    """Gains at 10 ms under ``timing`` of the 10 ms ``ideal`` design (the paper's set-up; mpc_fd
    has no design under next_sync at 10 ms), changed by ``changes``."""
    p = dataclasses.replace(CONTROLLERS[name].default_params(0.01, "ideal"), **changes)
    return compute_gains(name, p, 0.01, timing=DriveTiming(timing))


def simulate_linear_loop(gains, beta, steps=300, x0=0.01):
    """The joint law against an exact ZOH double integrator with input gain β and the drives'
    input delay of the gains' timing, from an offset."""
    p = gains.params
    law = JointLaw(gains.hip, 0.01, p)
    a, b_now, b_late, _, _ = delayed_joint_model(0.01, "zoh", beta, gains.timing["plant_delay_s"])
    x = np.array([x0, 0.0])
    law.reset(0.0)
    peak, v_before = [], 0.0
    for _ in range(steps):
        v = law.command(x[0], [0.0] * p.horizon_np)
        law.applied(v, x[0])
        x = a @ x + b_now[:, 0] * v + b_late[:, 0] * v_before
        v_before = v
        peak.append(abs(x[0]))
    return np.array(peak)


@pytest.mark.parametrize("timing", ["ideal", "next_sync"])
@pytest.mark.parametrize("name", ["mpc_fd", "mpc_observer", "eso_mpc_paper", "eso_mpc"])
def test_probed_matrix_predicts_the_simulated_loop(name, timing):
    g = gains_for(name, timing)
    m = implemented_matrix(g, g.hip, 1.0)
    names = loop_states(g)
    v = np.zeros(len(names))
    v[names.index("y")] = 0.01
    predicted = []
    for _ in range(50):
        v = m @ v
        predicted.append(abs(v[0]))
    assert np.array(predicted) == pytest.approx(simulate_linear_loop(g, 1.0, 50), abs=1e-12)


def test_a_design_eq22_calls_stable_is_flagged_and_diverges():
    # the conventional MPC with a heavy move weight: eq. (22) says ρ < 1, the loop is unstable
    g = gains_for("mpc_fd", q_hip=1e-2, q_knee=1e-2)
    assert spectral_radius(paper_matrix(g, g.hip)) < 1.0
    assert g.stability["hip"]["rho_implemented"] > 1.0
    assert simulate_linear_loop(g, 1.0)[-1] > 10 * 0.01          # the offset grows
    s = run_and_measure("mpc_fd", q_hip=1e-2, q_knee=1e-2)
    assert s["hip"]["Me_deg"] > 20.0                            # and the leg loses the gait


def test_the_tuned_default_design_is_stable_and_converges():
    g = gains_for("eso_mpc", "ideal")
    assert g.stability["hip"]["rho_implemented"] < 1.0
    assert g.stability["hip"]["rho_worst_inertia_20pct"] < 1.0
    assert simulate_linear_loop(g, 1.0)[-1] < 1e-6
    ideal_lo, ideal_hi = g.stability["hip"]["stable_beta_interval"]
    # under next_sync at Ts = 10 ms the delay-aware design is stable at β = 1 and converges, and
    # covers ±20 % inertia's [0.83, 1.25], but the delay narrows its stable β interval (about
    # [0.37, 2.37] → [0.37, 1.39]) far inside the ±20 % parameter family's [0.34, 3.08]
    # (docs/paper-notes.md, "Drive timing": Ts = 2 ms covers it)
    g = gains_for("eso_mpc", "next_sync")
    assert g.stability["hip"]["rho_implemented"] < 1.0
    assert simulate_linear_loop(g, 1.0)[-1] < 1e-6
    lo, hi = g.stability["hip"]["stable_beta_interval"]
    assert lo < 0.83 and 1.25 < hi < 0.8 * ideal_hi and hi < 2.0


def test_high_observer_bandwidth_breaks_the_papers_one_sample_late_loop():
    # raising ω_o with the Euler model and the predictor ESO: eq. (22) stays below 1
    # (1 − ω_o·Ts = −0.5), the implemented loop does not
    g = gains_for("eso_mpc_paper", omega_o_rad_s=150.0)
    assert spectral_radius(paper_matrix(g, g.hip)) < 1.0
    assert g.stability["hip"]["rho_implemented"] > 1.0


def run_and_measure(name, **changes):
    """Two gait cycles at 10 ms under next_sync (as ``gains_for``) with the changed design."""
    from exohil.scenario.loader import load_scenario
    s = load_scenario()
    s = s.with_section(gait=dataclasses.replace(s.gait, cycles=2), run=dataclasses.replace(s.run, ts_s=0.01, substeps=10),
                       controller=dataclasses.replace(s.controller, name=name, params={
                           name: dataclasses.replace(CONTROLLERS[name].default_params(0.01, "ideal"), **changes)}))
    return trace_metrics(run_closed_loop(s, make_controller(s)), s)


def test_stable_interval_matches_rho_and_moves_with_the_design_input_gain():
    g1 = gains_for("eso_mpc")
    lo, hi = g1.stability["hip"]["stable_beta_interval"]
    assert lo < 1.0 < hi
    assert spectral_radius(implemented_matrix(g1, g1.hip, lo * 1.01)) < 1.0
    assert spectral_radius(implemented_matrix(g1, g1.hip, lo * 0.8)) >= 1.0
    # designing for b0 = 1.5 (ADRC's design gain) shifts the interval towards larger true gains
    g15 = gains_for("eso_mpc", input_gain=1.5)
    lo15, hi15 = g15.stability["hip"]["stable_beta_interval"]
    assert lo15 > 1.2 * lo and hi15 > 1.2 * hi
