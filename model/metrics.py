"""Tracking and effort metrics of a run (paper eq. (23)–(25), plus RMS and torque measures).

Errors are reference minus true joint angle (hip flexion, knee flexion), reported in degrees.
"""
from __future__ import annotations

import numpy as np

from exohil.model.reference import JOINTS


def tracking_metrics_deg(error_rad: np.ndarray) -> dict[str, float]:
    """Me, μ, σ and RMS of one joint's tracking error, in degrees.

    Parameters
    ----------
    error_rad : (N,) array, tracking error samples in rad.
    """
    e = np.abs(np.rad2deg(np.asarray(error_rad, dtype=float)))
    if e.size == 0:
        raise ValueError("tracking_metrics_deg: expected at least one error sample, got 0")
    if not np.all(np.isfinite(e)):
        nan = float("nan")
        return {"Me_deg": float("inf"), "mu_deg": nan, "sigma_deg": nan, "rms_deg": nan}
    mu = float(np.mean(e))                                   # eq. (24)
    return {
        "Me_deg": float(np.max(e)),                           # eq. (23)
        "mu_deg": mu,
        "sigma_deg": float(np.sqrt(np.mean((e - mu) ** 2))),  # eq. (25)
        "rms_deg": float(np.sqrt(np.mean(e ** 2))),
    }


def torque_metrics(torque_nm: np.ndarray, limit_nm: float, at_limit_tol_nm: float = 1e-6) -> dict[str, float]:
    """Effort measures of one joint's applied motor torque.

    ``at_limit_pct``: percentage of control cycles with |u| within ``at_limit_tol_nm`` of the limit.
    ``total_variation_nm``: Σ|u(k) − u(k−1)| (N·m).
    """
    u = np.asarray(torque_nm, dtype=float)
    u = u[np.isfinite(u)]
    return {
        "max_abs_nm": float(np.max(np.abs(u))) if u.size else 0.0,
        "at_limit_pct": float(100.0 * np.mean(np.abs(u) >= limit_nm - at_limit_tol_nm)) if u.size else 0.0,
        "total_variation_nm": float(np.sum(np.abs(np.diff(u)))),
    }


CHATTER_CUTOFF_HZ = 15.0     # above the gait harmonics that carry torque and the human's band
CHATTER_FRACTION = 0.05      # a torque with more of its variation above the cut-off chatters
DIVERGED_ERROR_DEG = 20.0    # a run whose tracking error exceeds this has lost the reference


def high_frequency_fraction(torque_nm: np.ndarray, ts_s: float, cutoff_hz: float = CHATTER_CUTOFF_HZ) -> float:
    """Fraction of a torque's variance (mean removed) at frequencies >= ``cutoff_hz``."""
    u = np.asarray(torque_nm, dtype=float)
    if not np.all(np.isfinite(u)):
        return float("nan")
    spectrum = np.abs(np.fft.rfft(u - u.mean())) ** 2
    total = spectrum[1:].sum()
    if total <= 0:
        return 0.0
    f = np.fft.rfftfreq(u.size, ts_s)
    return float(spectrum[f >= cutoff_hz].sum() / total)


def classify_run(metrics: dict[str, dict[str, float]]) -> str:
    """``"unstable"`` (error beyond DIVERGED_ERROR_DEG, not finite, or > 20 % of cycles at a torque
    limit), ``"chattering"`` (a joint's hf_fraction above CHATTER_FRACTION) or ``"ok"``."""
    for m in metrics.values():
        if not np.isfinite(m["Me_deg"]) or m["Me_deg"] > DIVERGED_ERROR_DEG or m["at_limit_pct"] > 20.0:
            return "unstable"
    if any(m["hf_fraction"] > CHATTER_FRACTION for m in metrics.values()):
        return "chattering"
    return "ok"


def run_metrics(error_rad: np.ndarray, torque_nm: np.ndarray, limits_nm: tuple[float, float],
                skip_samples: int = 0, ts_s: float = 0.01) -> dict[str, dict[str, float]]:
    """Per-joint metrics: ``{"hip": {...}, "knee": {...}}``.

    ``error_rad`` and ``torque_nm`` are (N, 2) arrays in joint order ``JOINTS``; the first
    ``skip_samples`` rows are left out of the tracking metrics (not of the torque metrics).
    """
    out = {}
    for j, name in enumerate(JOINTS):
        out[name] = {**tracking_metrics_deg(error_rad[skip_samples:, j]),
                     **torque_metrics(torque_nm[:, j], limits_nm[j]),
                     "hf_fraction": high_frequency_fraction(torque_nm[:, j], ts_s)}
    return out
