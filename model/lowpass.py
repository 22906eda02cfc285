"""Butterworth filters as cascades of second-order sections: their coefficients in closed form
(the bilinear transform with the cut-off prewarped, as ``scipy.signal.butter(..., output="sos")``
designs them), a section run as scipy's ``sosfilt`` runs it (direct form II transposed), and
the zero-phase forward-backward filter of ``scipy.signal.sosfiltfilt`` (odd extension at both
ends, each pass started in its steady state). Used for the human model's coloured noise
(``plant/human.py``: the 2nd-order low-pass) and the torque-ripple metric (``model/metrics.py``:
the 4th-order high-pass, forward and backward).

Hand-written, not scipy's, for the start-up: ``import scipy.signal`` costs a process 0.85 s (it
imports scipy.stats), more than everything else the plant imports and than the rest of a run's
analysis (*measured*, ``python -X importtime``, docs/bus.md "Start-up"). They agree with scipy's
to the last bits or so (``tests/test_lowpass.py``: coefficients to 1e-12, outputs to 1e-10).
"""
from __future__ import annotations

import math

import numpy as np


def _check(cutoff_hz: float, fs_hz: float) -> None:
    if not 0 < cutoff_hz < fs_hz / 2:
        raise ValueError(f"cut-off {cutoff_hz} Hz: expected between 0 and the Nyquist frequency {fs_hz / 2} Hz")


def butter2_lowpass(cutoff_hz: float, fs_hz: float) -> tuple[float, float, float, float, float]:
    """(b0, b1, b2, a1, a2) of the second-order Butterworth low-pass (a0 = 1)."""
    _check(cutoff_hz, fs_hz)
    k = math.tan(math.pi * cutoff_hz / fs_hz)             # the prewarped cut-off
    norm = 1.0 / (1.0 + math.sqrt(2.0) * k + k * k)
    b0 = k * k * norm
    return b0, 2.0 * b0, b0, 2.0 * (k * k - 1.0) * norm, (1.0 - math.sqrt(2.0) * k + k * k) * norm


def butter_highpass_sections(order: int, cutoff_hz: float, fs_hz: float) -> list[tuple[float, ...]]:
    """The Butterworth high-pass of even ``order`` as ``order/2`` sections (b0, b1, b2, a1, a2):
    section k has the pole pair of quality 1 / (2 cos((2k+1)π / (2·order)))."""
    _check(cutoff_hz, fs_hz)
    if order < 2 or order % 2:
        raise ValueError(f"order {order}: expected an even order of 2 or more")
    k = math.tan(math.pi * cutoff_hz / fs_hz)
    sections = []
    for i in range(order // 2):
        q = 1.0 / (2.0 * math.cos((2 * i + 1) * math.pi / (2 * order)))
        norm = 1.0 / (1.0 + k / q + k * k)
        sections.append((norm, -2.0 * norm, norm, 2.0 * (k * k - 1.0) * norm, (1.0 - k / q + k * k) * norm))
    return sections


def _run(section, x: list, z0: float, z1: float) -> list:
    b0, b1, b2, a1, a2 = section
    y = [0.0] * len(x)
    for i, v in enumerate(x):
        w = b0 * v + z0
        z0 = b1 * v - a1 * w + z1
        z1 = b2 * v - a2 * w
        y[i] = w
    return y


def sosfilt2(coefficients, x: np.ndarray) -> np.ndarray:
    """``x`` (one row per channel) through one second-order section, from rest."""
    x = np.atleast_2d(np.asarray(x, dtype=float))
    out = np.empty_like(x)
    for row, src in enumerate(x.tolist()):
        out[row] = _run(coefficients, src, 0.0, 0.0)
    return out


def _steady_state(sections) -> list[tuple[float, float]]:
    """Each section's state (z0, z1) for a unit step that has settled (scipy's ``sosfilt_zi``:
    a section's state scaled by the gain of the sections before it)."""
    states, scale = [], 1.0
    for b0, b1, b2, a1, a2 in sections:
        gain = (b0 + b1 + b2) / (1.0 + a1 + a2)
        z1 = b2 - a2 * gain
        states.append((scale * (b1 - a1 * gain + z1), scale * z1))
        scale *= gain
    return states


def sosfiltfilt(sections, x, padlen: int) -> np.ndarray:
    """Zero-phase filtering of the 1-D signal ``x`` through ``sections``, as
    ``scipy.signal.sosfiltfilt(sos, x, padlen=padlen)`` (padtype "odd")."""
    x = np.asarray(x, dtype=float)
    if not 0 <= padlen < x.size:
        raise ValueError(f"padlen {padlen}: expected 0 to {x.size - 1} for a signal of {x.size} samples")
    if padlen:
        ext = np.concatenate((2 * x[0] - x[padlen:0:-1], x, 2 * x[-1] - x[-2:-(padlen + 2):-1]))
    else:
        ext = x.copy()
    zi = _steady_state(sections)
    y = ext.tolist()
    x0 = y[0]
    for section, (z0, z1) in zip(sections, zi):
        y = _run(section, y, z0 * x0, z1 * x0)
    y.reverse()
    y0 = y[0]
    for section, (z0, z1) in zip(sections, zi):
        y = _run(section, y, z0 * y0, z1 * y0)
    y.reverse()
    out = np.array(y)
    return out[padlen:out.size - padlen] if padlen else out
