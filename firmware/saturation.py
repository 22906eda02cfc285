"""Torque limits applied by the firmware before a command leaves the controller."""
from __future__ import annotations

from model.limits import clamp


def clamp_rate(value: float, previous: float, max_step: float) -> float:
    """``value`` limited to within ``max_step`` of ``previous`` (``max_step <= 0``: no limit)."""
    if max_step <= 0:
        return value
    return clamp(value - previous, max_step) + previous
