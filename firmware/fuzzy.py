"""Fuzzy gain scheduling of a PID: the classic self-tuning fuzzy-PID rule base.

Inputs: the error e and its rate ec, each divided by a scale factor to the universe [−3, 3]
and covered by seven triangular sets NB, NM, NS, ZO, PS, PM, PB (peaks at −3 … 3, each one
unit wide at the base on either side, saturating at the ends). Outputs: ΔKp, ΔKi, ΔKd on the
same universe, with singleton consequents at the set peaks; inference by product, weighted-
average defuzzification (zero-order Sugeno, the usual embedded form of Mamdani tables). At
most four rules fire, so an evaluation is a few dozen float operations.

Rule tables (rows e = NB … PB, columns ec = NB … PB), as widely reproduced from J. Liu,
*Advanced PID Control and MATLAB Simulation* (2nd ed., 2004), ch. "Fuzzy PID": written here,
not taken from scikit-fuzzy, because its control API evaluates a rule base in milliseconds and
allocates per call, which cannot run every 10 ms in a firmware loop (see docs/paper-notes.md).
"""
from __future__ import annotations

NB, NM, NS, ZO, PS, PM, PB = -3, -2, -1, 0, 1, 2, 3

DELTA_KP = (
    (PB, PB, PM, PM, PS, ZO, ZO),
    (PB, PB, PM, PS, PS, ZO, NS),
    (PM, PM, PM, PS, ZO, NS, NS),
    (PM, PM, PS, ZO, NS, NM, NM),
    (PS, PS, ZO, NS, NS, NM, NM),
    (PS, ZO, NS, NM, NM, NM, NB),
    (ZO, ZO, NM, NM, NM, NB, NB),
)
DELTA_KI = (
    (NB, NB, NM, NM, NS, ZO, ZO),
    (NB, NB, NM, NS, NS, ZO, ZO),
    (NB, NM, NS, NS, ZO, PS, PS),
    (NM, NM, NS, ZO, PS, PM, PM),
    (NM, NS, ZO, PS, PS, PM, PB),
    (ZO, ZO, PS, PS, PM, PB, PB),
    (ZO, ZO, PS, PM, PM, PB, PB),
)
DELTA_KD = (
    (PS, NS, NB, NB, NB, NM, PS),
    (PS, NS, NB, NM, NM, NS, ZO),
    (ZO, NS, NM, NM, NS, NS, ZO),
    (ZO, NS, NS, NS, NS, NS, ZO),
    (ZO, ZO, ZO, ZO, ZO, ZO, ZO),
    (PB, NS, PS, PS, PS, PS, PB),
    (PB, PM, PM, PM, PS, PS, PB),
)


def _memberships(x: float) -> tuple[int, float, float]:
    """Index of the lower of the two active sets and the two membership degrees."""
    x = -3.0 if x < -3.0 else 3.0 if x > 3.0 else x
    i = min(int(x + 3.0), 5)          # lower set 0 … 5
    upper = x + 3.0 - i
    return i, 1.0 - upper, upper


def infer(e_norm: float, ec_norm: float) -> tuple[float, float, float]:
    """(ΔKp, ΔKi, ΔKd) in [−3, 3] for normalised error and error rate."""
    i, wi0, wi1 = _memberships(e_norm)
    j, wj0, wj1 = _memberships(ec_norm)
    out = [0.0, 0.0, 0.0]
    for di, wi in ((0, wi0), (1, wi1)):
        for dj, wj in ((0, wj0), (1, wj1)):
            w = wi * wj                      # product inference; the weights sum to 1
            out[0] += w * DELTA_KP[i + di][j + dj]
            out[1] += w * DELTA_KI[i + di][j + dj]
            out[2] += w * DELTA_KD[i + di][j + dj]
    return out[0], out[1], out[2]
