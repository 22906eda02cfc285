"""Observer gains: the paper's ESO (eq. (7), (8), (11)) and the plain state observer of the
conventional-MPC baseline, for both discretisations and both estimator forms.

* ``"predictor"`` (the paper, eq. (11)): z(k+1) = Ã_e z(k) + B̃_e v(k) + L̃ (y(k) − C_e z(k)); the
  estimate used at step k was formed at step k−1, before y(k) was read.
* ``"current"``: z̄ predicted as above, then corrected with y(k) before v(k) is computed:
  ẑ(k) = z̄(k) + L_c (y(k) − C_e z̄(k)); z̄(k+1) = Ã_e ẑ(k) + B̃_e v(k).

Gains place the discrete error poles at the image of the continuous triple pole −ω_o of eq. (8):
1 − ω_o·Ts for Euler (which is exactly the paper's L̃ = Ts·L, L = [3ω_o, 3ω_o², ω_o³]) and
e^{−ω_o Ts} for ZOH. The poles are those of Ã_e − L C_e (predictor) or Ã_e − L_c C_e Ã_e
(current), placed with Ackermann's formula (single output, repeated poles allowed).
"""
from __future__ import annotations

import math

import numpy as np

from exohil.design.discretize import extended_model

FORMS = ("predictor", "current")


def paper_eso_gain(omega_o_rad_s: float, ts_s: float) -> np.ndarray:
    """L̃ = Ts·[3ω_o, 3ω_o², ω_o³] of eq. (7) and (11), as a (3,) array."""
    w = omega_o_rad_s
    return ts_s * np.array([3 * w, 3 * w ** 2, w ** 3])   # eq. (7), (11)


def ackermann_observer(a: np.ndarray, c: np.ndarray, poles: np.ndarray) -> np.ndarray:
    """Gain L with eig(A − L·C) = poles, for one output row ``c``."""
    n = a.shape[0]
    coeffs = np.real(np.poly(poles))                     # characteristic polynomial
    phi = sum(coef * np.linalg.matrix_power(a, n - i) for i, coef in enumerate(coeffs))
    obs = np.vstack([c @ np.linalg.matrix_power(a, i) for i in range(n)])
    return (phi @ np.linalg.solve(obs, np.eye(n)[:, -1])).ravel()


def discrete_pole(omega_rad_s: float, ts_s: float, method: str) -> float:
    """The discrete image of the continuous pole −ω."""
    return 1.0 - omega_rad_s * ts_s if method == "euler" else math.exp(-omega_rad_s * ts_s)


def observer_gain(omega_o_rad_s: float, ts_s: float, method: str, form: str,
                  disturbance_state: bool = True) -> np.ndarray:
    """(3,) gain of the per-joint observer on [y, ẏ, d].

    ``disturbance_state=False`` gives the plain observer of the conventional MPC: the same
    model with the disturbance state switched off (its gain 0, its state stays 0) and the two
    remaining poles at the image of (s + ω_o)².
    """
    if form not in FORMS:
        raise ValueError(f"observer form: expected one of {FORMS}, got {form!r}")
    a, _, c = extended_model(ts_s, method)
    n = 3 if disturbance_state else 2
    a, c = a[:n, :n], c[:, :n]
    poles = np.full(n, discrete_pole(omega_o_rad_s, ts_s, method))
    gain = ackermann_observer(a, c @ a if form == "current" else c, poles)
    return np.concatenate([gain, np.zeros(3 - n)])
