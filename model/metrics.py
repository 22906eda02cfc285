"""Tracking and effort metrics of a run (paper eq. (23)–(25), plus RMS and torque measures).

Errors are reference minus true joint angle (hip flexion, knee flexion), reported in degrees.
"""
from __future__ import annotations

import numpy as np

from exohil.model.lowpass import butter_highpass_sections, sosfiltfilt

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
CHATTER_FRACTION = 0.05      # the earlier measure (reported, no longer the verdict): variance share above the cut-off
CHATTER_RMS_PCT = 5.0        # a torque whose ripple above the cut-off has an RMS over this % of the joint's
                             # torque limit chatters (docs/paper-notes.md, "The chattering measure")
DIVERGED_ERROR_DEG = 20.0    # a tracking error beyond this has lost the reference
SATURATED_PCT = 20.0         # more of the cycles than this at a torque limit: the loop is not in control
FINAL_WINDOW_S = 1.0         # the end of the run that decides whether a loss of the reference recovered
STARTUP_SETTLE_S = 0.5       # after the start blend: the start-up transient left out of the chattering measure
VERDICTS = ("ok", "chattering", "transient", "diverged")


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


def high_frequency_rms_nm(torque_nm: np.ndarray, ts_s: float, cutoff_hz: float = CHATTER_CUTOFF_HZ) -> float:
    """RMS (N·m) of a torque's ripple above ``cutoff_hz``: the torque high-passed (4th-order
    Butterworth, forward and backward, so without phase lag) and its RMS, in physical units. A
    ripple of amplitude A anywhere between about 1.3× the cut-off and the Nyquist frequency
    measures A/√2 at every sample rate, unlike a share of the variance, which grows with the
    band above the cut-off that a faster loop adds (and with it the share of broadband noise);
    filtering rather than a spectrum keeps a short window's trend from leaking into the band."""
    u = np.asarray(torque_nm, dtype=float)
    if not np.all(np.isfinite(u)):
        return float("nan")
    if u.size < 16 or cutoff_hz >= 0.5 / ts_s:
        return 0.0
    sections = butter_highpass_sections(4, cutoff_hz, 1.0 / ts_s)
    ripple = sosfiltfilt(sections, u - u.mean(), padlen=min(u.size - 1, 3 * (2 * len(sections) + 1)))
    return float(np.sqrt(np.mean(ripple ** 2)))


def classify_run(metrics: dict[str, dict[str, float]]) -> str:
    """The verdict of a run (``VERDICTS``), from the per-joint metrics of :func:`run_metrics`:

    * ``"diverged"``: an error or torque not finite, or over the last ``FINAL_WINDOW_S`` an
      error beyond ``DIVERGED_ERROR_DEG`` or more than ``SATURATED_PCT`` % of cycles at a limit;
    * ``"transient"``: the error exceeded ``DIVERGED_ERROR_DEG``, or more than ``SATURATED_PCT`` %
      of all cycles were at a limit, but the run's end is back in control;
    * ``"chattering"``: a joint's torque ripple above ``CHATTER_CUTOFF_HZ`` (after the start-up
      transient) with an RMS over ``CHATTER_RMS_PCT`` % of its torque limit (``hf_rms_pct``);
    * ``"ok"``.
    """
    values = metrics.values()
    if any(not np.isfinite(m["Me_deg"]) or not np.isfinite(m["final_Me_deg"]) or m["final_Me_deg"] > DIVERGED_ERROR_DEG
           or m["final_at_limit_pct"] > SATURATED_PCT for m in values):
        return "diverged"
    if any(m["Me_deg"] > DIVERGED_ERROR_DEG or m["at_limit_pct"] > SATURATED_PCT for m in values):
        return "transient"
    if any(m["hf_rms_pct"] > CHATTER_RMS_PCT for m in values):
        return "chattering"
    return "ok"


def startup_samples(start_blend_s: float, ts_s: float) -> int:
    """Control periods of the start-up transient: the start blend plus ``STARTUP_SETTLE_S``."""
    return int(round((start_blend_s + STARTUP_SETTLE_S) / ts_s))


def run_metrics(error_rad: np.ndarray, torque_nm: np.ndarray, limits_nm: tuple[float, float],
                skip_samples: int = 0, ts_s: float = 0.01, startup: int = 0) -> dict[str, dict[str, float]]:
    """Per-joint metrics: ``{"hip": {...}, "knee": {...}}``.

    ``error_rad`` and ``torque_nm`` are (N, 2) arrays in joint order ``JOINTS``; the first
    ``skip_samples`` rows are left out of the tracking metrics (not of the torque metrics), the
    first ``startup`` rows out of the chattering measure ``hf_fraction`` (all rows are used when
    the run is no longer than that). ``final_Me_deg`` and ``final_at_limit_pct`` cover the last
    ``FINAL_WINDOW_S``.
    """
    out = {}
    n = len(torque_nm)
    final = max(1, min(n, int(round(FINAL_WINDOW_S / ts_s))))
    settled = startup if startup < n - 1 else 0
    for j, name in enumerate(JOINTS):
        end = torque_metrics(torque_nm[n - final:, j], limits_nm[j])
        ripple_nm = high_frequency_rms_nm(torque_nm[settled:, j], ts_s)
        out[name] = {**tracking_metrics_deg(error_rad[skip_samples:, j]),
                     **torque_metrics(torque_nm[:, j], limits_nm[j]),
                     "hf_fraction": high_frequency_fraction(torque_nm[settled:, j], ts_s),
                     "hf_rms_nm": ripple_nm, "hf_rms_pct": 100.0 * ripple_nm / limits_nm[j],
                     "final_Me_deg": tracking_metrics_deg(error_rad[max(skip_samples, n - final):, j])["Me_deg"],
                     "final_at_limit_pct": end["at_limit_pct"]}
    return out
