"""The second-order Butterworth low-pass that colours the human model's noise
(``plant/human.py``): its coefficients in closed form (the bilinear transform with the cut-off
prewarped, as ``scipy.signal.butter(2, fc, fs=fs, output="sos")`` designs it) and the filter run
as scipy's ``sosfilt`` runs a section (direct form II transposed, zero initial state).

Hand-written, not scipy's, for the plant's start-up alone: ``import scipy.signal`` costs the
plant process 0.85 s (it imports scipy.stats), more than everything else the plant imports
(*measured*, ``python -X importtime``, docs/bus.md "Start-up"). The two agree to the last bits
or so (``tests/test_lowpass.py`` compares them: coefficients to 1e-14, output to 1e-12 relative).
"""
from __future__ import annotations

import math

import numpy as np


def butter2_lowpass(cutoff_hz: float, fs_hz: float) -> tuple[float, float, float, float, float]:
    """(b0, b1, b2, a1, a2) of the second-order Butterworth low-pass (a0 = 1)."""
    if not 0 < cutoff_hz < fs_hz / 2:
        raise ValueError(f"cut-off {cutoff_hz} Hz: expected between 0 and the Nyquist frequency {fs_hz / 2} Hz")
    k = math.tan(math.pi * cutoff_hz / fs_hz)             # the prewarped cut-off
    norm = 1.0 / (1.0 + math.sqrt(2.0) * k + k * k)
    b0 = k * k * norm
    return b0, 2.0 * b0, b0, 2.0 * (k * k - 1.0) * norm, (1.0 - math.sqrt(2.0) * k + k * k) * norm


def sosfilt2(coefficients, x: np.ndarray) -> np.ndarray:
    """``x`` (one row per channel) through one second-order section, from rest."""
    b0, b1, b2, a1, a2 = coefficients
    x = np.atleast_2d(np.asarray(x, dtype=float))
    out = np.empty_like(x)
    for row, (src, dst) in enumerate(zip(x.tolist(), out)):
        z0 = z1 = 0.0
        y = [0.0] * len(src)
        for i, v in enumerate(src):
            w = b0 * v + z0
            z0 = b1 * v - a1 * w + z1
            z1 = b2 * v - a2 * w
            y[i] = w
        out[row] = y
    return out
