"""Periodic lookup tables of the integer model: an angle (Q28 rad) becomes a phase of one turn
in 32 bits (wrapping modulo one turn is the intended range reduction, not an overflow), the top
``INDEX_BITS`` select an entry, the next 16 bits interpolate linearly to the next entry.

phase = ((x · PHASE_GAIN) >> PHASE_SHIFT) mod 2^32, PHASE_GAIN = round(2^(PHASE_SHIFT + 32 − 28) / 2π)
value = T[i] + ((T[i+1] − T[i]) · f + 2^15) >> 16,  i = phase >> (32 − INDEX_BITS),
f = (phase >> (32 − INDEX_BITS − 16)) & 0xFFFF

With 1024 entries per turn the interpolation error is at most (2π/1024)²/8 · max|f''|
(4.7e-6 for sin and cos). The emitters (``emit_python``, ``emit_c``) render exactly this; the
float model evaluates the exact function instead.
"""
from __future__ import annotations

import math

INDEX_BITS = 10
ENTRIES = 2 ** INDEX_BITS
PHASE_SHIFT = 29
FRACTION_SHIFT = 32 - INDEX_BITS - 16
ANGLE_FRAC = 28
PHASE_GAIN = round(2 ** (PHASE_SHIFT + 32 - ANGLE_FRAC) / (2 * math.pi))
assert PHASE_GAIN < 2 ** 31


def table_values(func, frac: int) -> list[int]:
    """ENTRIES + 1 integers: func at i/ENTRIES of a turn, in Q``frac`` (the last repeats the first)."""
    values = [round(func(2 * math.pi * i / ENTRIES) * 2 ** frac) for i in range(ENTRIES)]
    return values + values[:1]

