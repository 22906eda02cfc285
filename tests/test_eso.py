"""The observer of firmware/joint_law.py converges to known disturbances."""
import dataclasses
import math

import numpy as np
import pytest

from exohil.design.discretize import delayed_joint_model
from exohil.design.gains_builder import compute_gains
from exohil.firmware.joint_law import JointLaw
from exohil.firmware.registry import CONTROLLERS
from exohil.model.drive_timing import DriveTiming


def run_observer(form, method, disturbance, omega=30.0, steps=400, ts=0.01, timing="next_sync"):
    """Drive an exact ZOH double integrator, with the drives' input delay, by a known d(t) and
    arbitrary inputs; return the disturbance estimates the law forms (rad/s²)."""
    p = dataclasses.replace(CONTROLLERS["eso_mpc"].default_params(0.01, "next_sync"), observer_form=form, discretisation=method,
                            omega_o_rad_s=omega, compensate_disturbance=False)
    g = compute_gains("eso_mpc", p, ts, with_stability=False, timing=DriveTiming(timing))
    law = JointLaw(g.hip, ts, p)
    a, b_now, b_late, e, _ = delayed_joint_model(ts, "zoh", 1.0, g.timing["plant_delay_s"])
    x = np.array([0.3, 0.0])
    law.reset(x[0])
    est, v_before = [], 0.0
    for k in range(steps):
        y = x[0]
        law.command(y, [0.0] * 5)                 # forms the estimate used at step k
        est.append(law.estimate()[2])
        v = 2.0 * math.sin(3.0 * k * ts)          # whatever the plant is driven with
        law.applied(v, y)
        x = a @ x + b_now[:, 0] * v + b_late[:, 0] * v_before + e[:, 0] * disturbance(k * ts)
        v_before = v
    return np.array(est)


@pytest.mark.parametrize("timing", ["ideal", "next_sync"])
@pytest.mark.parametrize("form", ["predictor", "current"])
@pytest.mark.parametrize("method", ["euler", "zoh"])
def test_eso_converges_to_a_constant_disturbance(form, method, timing):
    est = run_observer(form, method, lambda t: 5.0, timing=timing)
    assert est[-100:] == pytest.approx(5.0, abs=0.05 if method == "euler" else 1e-6)


@pytest.mark.parametrize("form", ["predictor", "current"])
def test_eso_tracks_a_sinusoidal_disturbance_as_theory_predicts(form):
    # a third-order LESO estimates d through ω³/(s + ω)³: a sine of Ω rad/s is followed with the
    # error |1 − ω³/(jΩ + ω)³|·A (plus up to one sample of delay for the predictor form)
    omega, big_omega, amp = 40.0, math.pi, 4.0
    d = lambda t: amp * math.sin(big_omega * t)
    est = run_observer(form, "zoh", d, omega=omega)
    truth = np.array([d(k * 0.01) for k in range(est.size)])
    error = np.max(np.abs(est[-200:] - truth[-200:]))
    g = omega ** 3 / (1j * big_omega + omega) ** 3
    theory = abs(1 - g) * amp
    delayed = abs(1 - g * np.exp(-1j * big_omega * 0.01)) * amp
    assert 0.8 * theory < error < 1.2 * max(theory, delayed)
    assert error < 0.3 * amp            # it does follow the sine


def test_plain_observer_never_estimates_a_disturbance():
    p = CONTROLLERS["mpc_observer"].default_params(0.01, "next_sync")
    g = compute_gains("mpc_observer", p, 0.01, with_stability=False)
    law = JointLaw(g.hip, 0.01, p)
    law.reset(0.1)
    for k in range(50):
        law.command(0.1 + 0.01 * k, [0.0] * 5)
        law.applied(1.0, 0.1 + 0.01 * k)
    assert law.estimate()[2] == 0.0
