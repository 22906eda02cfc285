"""Offline gain of the incremental MPC (eq. (12)–(18)), one joint.

Incremental model (eq. (12)): Δx(k+1) = Ã Δx(k) + B̃ Δv(k) + Ẽ Δd̂(k), y(k) = C Δx(k) + y(k−1).
Output prediction over Np steps with Nc moves (eq. (13)–(15), Assumption 2):

    Y(k+1|k) = H_x Δx(k) + H_I y(k) + H_d Δd̂(k) + H_u ΔV(k)

Cost (eq. (16)) J = ‖R (Y − X_r)‖² + ‖Q ΔV‖² with R = r·I, Q = q·I; its minimiser (eq. (17))
and the receding-horizon gain K_mpc = first row of (H_uᵀRᵀRH_u + QᵀQ)⁻¹ H_uᵀRᵀR (eq. (18)).

The firmware applies Δv(k) = K_mpc X_r − k_x Δx(k) − k_y y(k) − k_d Δd̂(k), with the products
k_x = K_mpc H_x, k_y = K_mpc H_I, k_d = K_mpc H_d computed here.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class PredictionMatrices:
    hx: np.ndarray   # (Np, 2)
    hi: np.ndarray   # (Np, 1)
    hd: np.ndarray   # (Np, 1)
    hu: np.ndarray   # (Np, Nc)


def prediction_matrices(a: np.ndarray, b: np.ndarray, e: np.ndarray, c: np.ndarray,
                        np_: int, nc: int) -> PredictionMatrices:
    """H_x, H_I, H_d, H_u of eq. (15) from the discrete model (eq. (13), (14))."""
    if not 1 <= nc <= np_:
        raise ValueError(f"horizons: expected 1 <= Nc <= Np, got Nc={nc}, Np={np_}")
    powers = [np.linalg.matrix_power(a, j) for j in range(np_ + 1)]
    hx = np.vstack([sum(c @ powers[j] for j in range(1, i + 1)) for i in range(1, np_ + 1)])   # eq. (14)
    hi = np.ones((np_, 1))
    hd = np.vstack([sum(c @ powers[j - 1] @ e for j in range(1, i + 1)) for i in range(1, np_ + 1)])
    hu = np.zeros((np_, nc))
    for i in range(1, np_ + 1):
        for m in range(min(nc, i)):
            hu[i - 1, m] = sum((c @ powers[j - 1 - m] @ b).item() for j in range(m + 1, i + 1))
    return PredictionMatrices(hx, hi, hd.reshape(np_, 1), hu)


def mpc_gain(h: PredictionMatrices, r_weight: float, q_weight: float) -> np.ndarray:
    """K_mpc (Np,) of eq. (18) for R = r·I (Np×Np) and Q = q·I (Nc×Nc)."""
    np_, nc = h.hu.shape
    rtr = (r_weight ** 2) * np.eye(np_)
    qtq = (q_weight ** 2) * np.eye(nc)
    full = np.linalg.solve(h.hu.T @ rtr @ h.hu + qtq, h.hu.T @ rtr)   # eq. (17)
    return full[0]                                                    # eq. (18)

