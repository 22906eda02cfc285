"""Encoders and actuators as the drives see them: quantised joint angles, optional measurement
noise, and the torque clamp of each drive.

The Kollmorgen AKD's fieldbus default FB1.PSCALE = 20 gives 2^20 counts per revolution
(``docs/sources.md, "CANopen (CiA 301 / CiA 402) and the Kollmorgen AKD"``). An incremental count is the floor of the angle in
counts; the noise is added to the angle before quantisation.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from exohil.model.fields import check_ranges, param


@dataclass(frozen=True)
class SensorParams:
    encoder_counts_per_rev: int = param(2 ** 20, doc="encoder resolution (counts per revolution)",
                                        lo=16, hi=2 ** 31)
    noise_std_deg: float = param(0.0, doc="standard deviation of the angle measurement noise (deg)",
                                 lo=0, hi=5)
    noise_seed: int = param(11, doc="seed of the measurement noise", lo=0)

    def __post_init__(self):
        check_ranges(self)


@dataclass(frozen=True)
class ActuatorParams:
    hip_torque_limit_nm: float = param(50.0, doc="hip motor torque limit (N·m), paper: ±50", lo=0, lo_open=True,
                                       hi=500)
    knee_torque_limit_nm: float = param(25.0, doc="knee motor torque limit (N·m), paper: ±25", lo=0,
                                        lo_open=True, hi=500)

    def __post_init__(self):
        check_ranges(self)

    @property
    def limits_nm(self) -> tuple[float, float]:
        return self.hip_torque_limit_nm, self.knee_torque_limit_nm


class Encoders:
    """Joint angle (rad) → count (int) → measured angle (rad), with seeded noise."""

    def __init__(self, params: SensorParams):
        self.params = params
        self._rng = np.random.default_rng(params.noise_seed)
        self.rad_per_count = 2 * math.pi / params.encoder_counts_per_rev

    def counts(self, hip_flex_rad: float, knee_flex_rad: float) -> tuple[int, int]:
        sd = math.radians(self.params.noise_std_deg)
        if sd > 0:
            nh, nk = self._rng.normal(0.0, sd, 2)
            hip_flex_rad, knee_flex_rad = hip_flex_rad + nh, knee_flex_rad + nk
        return (math.floor(hip_flex_rad / self.rad_per_count),
                math.floor(knee_flex_rad / self.rad_per_count))

    def quantise(self, hip_flex_rad: float, knee_flex_rad: float) -> tuple[int, int]:
        """Counts without measurement noise (and without drawing from the noise generator)."""
        return (math.floor(hip_flex_rad / self.rad_per_count), math.floor(knee_flex_rad / self.rad_per_count))

    def angles_from_counts(self, hip_counts: int, knee_counts: int) -> tuple[float, float]:
        return hip_counts * self.rad_per_count, knee_counts * self.rad_per_count
