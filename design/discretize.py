"""Discrete per-joint models of the decoupled leg (eq. (4), (5), (6), (11)).

After decoupling (``firmware/decoupling.py``) each joint is ÿ = b0·v + d with v the commanded
virtual acceleration (rad/s²) and b0 = 1 nominally. State x = [y, ẏ] (rad, rad/s); extended
state x_e = [y, ẏ, d] (rad, rad/s, rad/s²).

Two discretisations with period Ts:

* ``"euler"``: forward Euler, as the paper (eq. (5) and (11)): Ã = I + Ts·A, B̃ = Ts·B.
* ``"zoh"``: exact zero-order hold of the same continuous model: Ã = e^{A Ts},
  B̃ = ∫₀^Ts e^{A s} ds · B (the input and the disturbance held over the period).

Input delay τ (0 ≤ τ ≤ Ts, the drives' RPDO timing, ``model/drive_timing.py``): over a period
the input of the last period acts for τ and the new one for Ts − τ, so
x(k+1) = Ã x(k) + B̃₀ v(k) + B̃₁ v(k−1) with B̃₀ = ∫₀^{Ts−τ} e^{As} ds B and
B̃₁ = e^{A(Ts−τ)} ∫₀^τ e^{As} ds B (ZOH); Euler splits B̃ = Ts·B in proportion, (Ts − τ)·B and
τ·B. τ = 0 is the model above (B̃₁ = 0), τ = Ts the one-period delay of ``next_sync``.
This is beyond the paper, whose eq. (5) has no delay.
"""
from __future__ import annotations

import numpy as np
from scipy.linalg import expm

DISCRETISATIONS = ("euler", "zoh")


def _discretise(a: np.ndarray, b: np.ndarray, ts_s: float, method: str) -> tuple[np.ndarray, np.ndarray]:
    if method == "euler":
        return np.eye(a.shape[0]) + ts_s * a, ts_s * b
    if method == "zoh":
        n, m = a.shape[0], b.shape[1]
        block = np.zeros((n + m, n + m))
        block[:n, :n], block[:n, n:] = a, b
        e = expm(block * ts_s)
        return e[:n, :n], e[:n, n:]
    raise ValueError(f"discretisation: expected one of {DISCRETISATIONS}, got {method!r}")


def _discretise_delayed(a: np.ndarray, b: np.ndarray, ts_s: float, delay_s: float, method: str):
    """(Ã, B̃₀, B̃₁) of ẋ = A x + B v with the input delayed by ``delay_s`` within the period."""
    ad, bd = _discretise(a, b, ts_s, method)
    if delay_s <= 0.0:
        return ad, bd, np.zeros_like(bd)
    if not delay_s <= ts_s * (1 + 1e-12):
        raise ValueError(f"input delay: expected in [0, Ts = {ts_s}] s, got {delay_s}")
    delay_s = min(delay_s, ts_s)
    if method == "euler":
        return ad, (ts_s - delay_s) * b, delay_s * b
    rest = ts_s - delay_s
    a_rest, b_now = _discretise(a, b, rest, "zoh") if rest > 0 else (np.eye(a.shape[0]), np.zeros_like(b))
    _, b_tau = _discretise(a, b, delay_s, "zoh")
    return ad, b_now, a_rest @ b_tau


def delayed_joint_model(ts_s: float, method: str, b0: float = 1.0, delay_s: float = 0.0):
    """(Ã, B̃₀, B̃₁, Ẽ, C) of one joint with the input delayed by ``delay_s``:
    x(k+1) = Ã x(k) + B̃₀ v(k) + B̃₁ v(k−1) + Ẽ d(k)."""
    a = np.array([[0.0, 1.0], [0.0, 0.0]])             # eq. (4), one joint
    b = np.array([[0.0], [b0]])
    ad, b_now, b_late = _discretise_delayed(a, b, ts_s, delay_s, method)
    _, ed, _, _ = joint_model(ts_s, method, b0)
    return ad, b_now, b_late, ed, np.array([[1.0, 0.0]])


def augmented_model(ts_s: float, method: str, b0: float = 1.0, delay_s: float = 0.0):
    """(A_a, B_a, E_a, C_a) of one joint with the delayed input as a state, [x(k), v(k−1)]:
    the incremental MPC's prediction model when τ > 0 (beyond eq. (5); with τ = 0 the extra
    state has no effect and K_mpc is that of eq. (18))."""
    ad, b_now, b_late, ed, c = delayed_joint_model(ts_s, method, b0, delay_s)
    a_a = np.block([[ad, b_late], [np.zeros((1, 2)), np.zeros((1, 1))]])
    b_a = np.vstack([b_now, [[1.0]]])
    e_a = np.vstack([ed, [[0.0]]])
    return a_a, b_a, e_a, np.hstack([c, [[0.0]]])


def joint_model(ts_s: float, method: str, b0: float = 1.0):
    """(Ã, B̃, Ẽ, C) of one joint, eq. (5): x(k+1) = Ã x(k) + B̃ v(k) + Ẽ d(k), y = C x.

    ``Ẽ`` is the disturbance input: the paper's I_Ts (= Ts on the velocity row) for Euler, the
    same held-input column as B̃/b0 for ZOH.
    """
    a = np.array([[0.0, 1.0], [0.0, 0.0]])             # eq. (4), one joint
    b = np.array([[0.0], [b0]])
    e = np.array([[0.0], [1.0]])                       # d enters the velocity row
    ad, bd = _discretise(a, b, ts_s, method)           # eq. (5)
    _, ed = _discretise(a, e, ts_s, method)
    return ad, bd, ed, np.array([[1.0, 0.0]])


def extended_model(ts_s: float, method: str, b0: float = 1.0):
    """(Ã_e, B̃_e, C_e) of one joint's extended state [y, ẏ, d], eq. (6) discretised as eq. (11)."""
    ad, bd, _, c = delayed_extended_model(ts_s, method, b0)
    return ad, bd, c


def delayed_extended_model(ts_s: float, method: str, b0: float = 1.0, delay_s: float = 0.0):
    """(Ã_e, B̃_e0, B̃_e1, C_e) of the extended state [y, ẏ, d] with the input delayed by
    ``delay_s``: the observer is driven by the input in force, z(k+1) = Ã_e ẑ(k) + B̃_e0 v(k) +
    B̃_e1 v(k−1) (eq. (11) when τ = 0)."""
    a = np.array([[0.0, 1.0, 0.0], [0.0, 0.0, 1.0], [0.0, 0.0, 0.0]])   # eq. (6), one joint
    b = np.array([[0.0], [b0], [0.0]])
    ad, b_now, b_late = _discretise_delayed(a, b, ts_s, delay_s, method)   # eq. (11)
    return ad, b_now, b_late, np.array([[1.0, 0.0, 0.0]])
