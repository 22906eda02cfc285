"""Offline gains: eq. (13)–(18) against direct computations."""
import numpy as np
import pytest

from exohil.design.discretize import extended_model, joint_model
from exohil.design.mpc_gain import mpc_gain, prediction_matrices
from exohil.design.observer_gain import ackermann_observer, discrete_pole, observer_gain, paper_eso_gain


@pytest.mark.parametrize("method", ["euler", "zoh"])
@pytest.mark.parametrize("np_, nc", [(5, 2), (8, 3), (3, 3)])
def test_prediction_matches_simulating_the_incremental_model(method, np_, nc):
    a, b, e, c = joint_model(0.01, method)
    h = prediction_matrices(a, b, e, c, np_, nc)
    rng = np.random.default_rng(3)
    dx, y0, dd = rng.normal(size=2), rng.normal(), rng.normal()
    du = rng.normal(size=nc)
    predicted = h.hx @ dx + h.hi[:, 0] * y0 + h.hd[:, 0] * dd + h.hu @ du
    # eq. (12) stepped forward with Δu = 0 after Nc and Δd = 0 after the first step (Assumption 2)
    y, x = y0, dx.copy()
    simulated = []
    for i in range(np_):
        x = a @ x + b[:, 0] * (du[i] if i < nc else 0.0) + e[:, 0] * (dd if i == 0 else 0.0)
        y = y + (c @ x).item()
        simulated.append(y)
    assert predicted == pytest.approx(np.array(simulated), abs=1e-12)


@pytest.mark.parametrize("r, q", [(1.0, 1e-3), (2.0, 0.5), (0.3, 1e-5)])
def test_k_mpc_is_the_least_squares_minimiser_of_eq_16(r, q):
    a, b, e, c = joint_model(0.01, "zoh")
    h = prediction_matrices(a, b, e, c, 5, 2)
    k = mpc_gain(h, r, q)
    rng = np.random.default_rng(7)
    for _ in range(20):
        xr = rng.normal(size=5)
        dx, y, dd = rng.normal(size=2), rng.normal(), rng.normal()
        ep = xr - h.hx @ dx - h.hi[:, 0] * y - h.hd[:, 0] * dd           # E_p of eq. (17)
        stacked = np.vstack([r * h.hu, q * np.eye(2)])                  # ‖R(H_u ΔU − E_p)‖² + ‖QΔU‖²
        rhs = np.concatenate([r * ep, np.zeros(2)])
        du, *_ = np.linalg.lstsq(stacked, rhs, rcond=None)
        assert k @ ep == pytest.approx(du[0], rel=1e-9, abs=1e-9)


def test_nc_larger_than_np_is_refused():
    a, b, e, c = joint_model(0.01, "euler")
    with pytest.raises(ValueError, match="Nc"):
        prediction_matrices(a, b, e, c, 2, 3)


def test_paper_eso_gain_places_the_euler_poles_at_one_minus_omega_ts():
    w, ts = 30.0, 0.01
    a_e, _, c_e = extended_model(ts, "euler")
    l = paper_eso_gain(w, ts)
    assert l == pytest.approx(ackermann_observer(a_e, c_e, np.full(3, 1 - w * ts)))
    assert observer_gain(w, ts, "euler", "predictor") == pytest.approx(l)


@pytest.mark.parametrize("form", ["predictor", "current"])
@pytest.mark.parametrize("disturbance_state", [True, False])
def test_zoh_observer_poles_are_at_exp_minus_omega_ts(form, disturbance_state):
    w, ts = 40.0, 0.01
    a_e, _, c_e = extended_model(ts, "zoh")
    n = 3 if disturbance_state else 2
    l = observer_gain(w, ts, "zoh", form, disturbance_state)[:n].reshape(n, 1)
    a, c = a_e[:n, :n], c_e[:, :n]
    err = a - l @ (c @ a if form == "current" else c)
    assert np.sort(np.abs(np.linalg.eigvals(err))) == pytest.approx(np.full(n, discrete_pole(w, ts, "zoh")), abs=1e-4)
