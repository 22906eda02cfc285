"""The reference as firmware holds it: a table of the paper's absolute angles (θ_ref, φ_ref) in
rad for every control period of the run plus the prediction horizon, computed once at start-up
(a gait plan in flash), optionally with its steps shaped.

Step shaping ("prefilter"): an increment faster than ``JUMP_RATE_RAD_S`` is a step; it is
replaced by a minimum-jerk transition s(x) = 10x³ − 15x⁴ + 6x⁵ over ``prefilter_s`` starting at
the step, so the closed-form MPC is not asked for an instantaneous 32° move. Smooth references
(the gait) are left untouched. The same transition blends the table from the measured start
pose into the plan (``blend_from``).
"""
from __future__ import annotations

from exohil.model.leg_dynamics import absolute_from_joint
from exohil.model.reference import min_jerk

JUMP_RATE_RAD_S = 20.0   # faster than any gait the scenario accepts (period >= 0.5 s)


def blend_from(values: list[float], start: float, ts_s: float, duration_s: float) -> list[float]:
    """``values`` starting at ``start`` instead: the offset start − values[0] fades out by a
    minimum-jerk transition over ``duration_s`` (the start from the actual pose)."""
    m = int(round(duration_s / ts_s))
    offset = start - values[0]
    out = list(values)
    for k in range(min(m, len(values))):
        out[k] += offset * (1.0 - min_jerk(k / m))
    return out


def shape_steps(values: list[float], ts_s: float, duration_s: float) -> list[float]:
    """``values`` with every step replaced by a minimum-jerk transition of ``duration_s``."""
    m = int(round(duration_s / ts_s))
    out = list(values)
    if m < 1:
        return out
    for k in range(1, len(values)):
        jump = values[k] - values[k - 1]
        if abs(jump) > JUMP_RATE_RAD_S * ts_s:
            for i in range(min(m, len(values) - k)):
                x = i / m
                out[k + i] -= jump * (1.0 - min_jerk(x))
    return out


def midpoint_accelerations(values: list[float], ts_s: float) -> list[float]:
    """Acceleration (rad/s²) over each period [k, k+1] of a table: the mean of the second
    differences at k and k+1, (r[k+2] − r[k+1] − r[k] + r[k−1]) / (2 Ts²); ends held."""
    n = len(values)
    out = [0.0] * n
    for k in range(1, n - 2):
        out[k] = (values[k + 2] - values[k + 1] - values[k] + values[k - 1]) / (2 * ts_s * ts_s)
    if n > 3:
        out[0], out[n - 2], out[n - 1] = out[1], out[n - 3], out[n - 3]
    return out


def rates(values: list[float], ts_s: float) -> list[float]:
    """Central-difference rate (rad/s) of a table; ends one-sided."""
    n = len(values)
    if n < 2:
        return [0.0] * n
    out = [(values[min(k + 1, n - 1)] - values[max(k - 1, 0)]) / (ts_s * (min(k + 1, n - 1) - max(k - 1, 0)))
           for k in range(n)]
    return out


def reference_table(reference, ts_s: float, horizon: int, prefilter_s: float = 0.0):
    """(θ_ref list, φ_ref list) for k = 0 … N + horizon, N the run's control periods."""
    n = int(round(reference.duration_s / ts_s)) + horizon + 1
    theta, phi = [], []
    for k in range(n):
        q, _, _ = reference.sample(k * ts_s)
        t, p = absolute_from_joint(*q)
        theta.append(t)
        phi.append(p)
    if prefilter_s > 0:
        theta, phi = shape_steps(theta, ts_s, prefilter_s), shape_steps(phi, ts_s, prefilter_s)
    return theta, phi
