"""Saturation, shared by the firmware (command limits) and the plant (drive torque clamp)."""
from __future__ import annotations


def clamp(value: float, limit: float) -> float:
    """``value`` limited to ``[-limit, +limit]``."""
    return -limit if value < -limit else limit if value > limit else value
