"""The one border between SI units and the drives' fieldbus units (pure).

Torque on the wire is ‰ of a drive's rated torque (6071h, 6077h); position is encoder counts
(6064h); velocity 606Ch is rpm (the DBC scales 0.001 rpm per bit).
"""
from __future__ import annotations

import math

RAD_S_PER_RPM = 2 * math.pi / 60


def torque_to_permille(torque_nm: float, rated_nm: float) -> int:
    """N·m → ‰ of ``rated_nm`` (rounded to nearest, int16-saturated)."""
    value = round(1000.0 * torque_nm / rated_nm)
    return max(-32768, min(32767, value))


def permille_to_torque(permille: float, rated_nm: float) -> float:
    """‰ of ``rated_nm`` → N·m."""
    return permille * rated_nm / 1000.0


def counts_to_rad(counts: int, counts_per_rev: int) -> float:
    return counts * 2 * math.pi / counts_per_rev


def rad_s_to_rpm(rate_rad_s: float) -> float:
    return rate_rad_s / RAD_S_PER_RPM


def rpm_to_rad_s(rpm: float) -> float:
    return rpm * RAD_S_PER_RPM
