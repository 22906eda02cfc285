"""Discrete per-joint models of the decoupled leg (eq. (4), (5), (6), (11)).

After decoupling (``firmware/decoupling.py``) each joint is ÿ = b0·v + d with v the commanded
virtual acceleration (rad/s²) and b0 = 1 nominally. State x = [y, ẏ] (rad, rad/s); extended
state x_e = [y, ẏ, d] (rad, rad/s, rad/s²).

Two discretisations with period Ts:

* ``"euler"``: forward Euler, as the paper (eq. (5) and (11)): Ã = I + Ts·A, B̃ = Ts·B.
* ``"zoh"``: exact zero-order hold of the same continuous model: Ã = e^{A Ts},
  B̃ = ∫₀^Ts e^{A s} ds · B (the input and the disturbance held over the period).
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
    a = np.array([[0.0, 1.0, 0.0], [0.0, 0.0, 1.0], [0.0, 0.0, 0.0]])   # eq. (6), one joint
    b = np.array([[0.0], [b0], [0.0]])
    ad, bd = _discretise(a, b, ts_s, method)                            # eq. (11)
    return ad, bd, np.array([[1.0, 0.0, 0.0]])
