"""Reference trajectories in joint coordinates (hip flexion, knee flexion), rad.

* :class:`GaitReference`: the normative gait of ``model/data/normal_gait_hip_knee.csv``
  (gaitutils 0.13.9 ``normal.gcd``, see ``model/data/README.md``) as a truncated Fourier series,
  least-squares fitted to the 51 samples of one cycle (the 100 % row is a second sample of phase
  0, so the fit averages the two).
  The series is periodic by construction and its first and second derivatives are exact.
* :class:`StepReference`: the step test of the paper's Fig. 4, hip 5° → 37°, knee held; with
  ``shaping_s`` the step itself is a minimum-jerk transition (the same for every controller).

Both return ``(angles, rates, accelerations)``, each a ``(hip, knee)`` tuple in rad, rad/s, rad/s².
"""
from __future__ import annotations

import csv
import math
from dataclasses import dataclass
from importlib import resources

import numpy as np

from exohil.model.fields import check_ranges, param

JOINTS = ("hip", "knee")


def load_normal_gait_deg() -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(cycle fraction in [0, 1], hip flexion deg, knee flexion deg) of the shipped table."""
    text = resources.files("exohil.model.data").joinpath("normal_gait_hip_knee.csv").read_text()
    rows = [r for r in csv.reader(line for line in text.splitlines() if not line.startswith("#"))]
    data = np.array([[float(v) for v in r] for r in rows if r])
    return data[:, 0] / 100.0, data[:, 1], data[:, 3]


@dataclass(frozen=True)
class GaitParams:
    period_s: float = param(2.0, doc="gait cycle period (s); slow treadmill rehabilitation walking",
                            lo=0.5, hi=10.0)
    cycles: int = param(5, doc="number of gait cycles to run", lo=1, hi=100_000)
    harmonics: int = param(8, doc="Fourier harmonics kept in the fit of the normative curve", lo=1, hi=24)
    phase_offset: float = param(0.0, doc="gait phase at t = 0 (fraction of a cycle)", lo=0.0, hi=1.0)

    def __post_init__(self):
        check_ranges(self)


class GaitReference:
    """Periodic hip/knee flexion reference from a Fourier fit of the normative curve."""

    def __init__(self, params: GaitParams):
        self.params = params
        frac, hip_deg, knee_deg = load_normal_gait_deg()
        frac = frac % 1.0  # the 100 % row is phase 0 again
        k = np.arange(1, params.harmonics + 1)
        basis = np.hstack([np.ones((frac.size, 1)), np.cos(2 * np.pi * np.outer(frac, k)),
                           np.sin(2 * np.pi * np.outer(frac, k))])
        coef, *_ = np.linalg.lstsq(basis, np.deg2rad(np.column_stack([hip_deg, knee_deg])), rcond=None)
        self._mean = coef[0]                        # (2,)
        self._cos = coef[1:1 + k.size].T            # (2, K)
        self._sin = coef[1 + k.size:].T             # (2, K)
        self._omega = 2 * np.pi * k / params.period_s   # rad/s per harmonic
        self.fit_residual_deg = float(np.max(np.abs(np.rad2deg(basis @ coef) - np.column_stack([hip_deg, knee_deg]))))

    @property
    def duration_s(self) -> float:
        return self.params.period_s * self.params.cycles

    def sample(self, t_s: float):
        """Angles (rad), rates (rad/s) and accelerations (rad/s²) at time ``t_s``."""
        arg = self._omega * (t_s + self.params.phase_offset * self.params.period_s)
        c, s = np.cos(arg), np.sin(arg)
        q = self._mean + self._cos @ c + self._sin @ s
        qd = (-self._cos * self._omega) @ s + (self._sin * self._omega) @ c
        qdd = -(self._cos * self._omega ** 2) @ c - (self._sin * self._omega ** 2) @ s
        return (float(q[0]), float(q[1])), (float(qd[0]), float(qd[1])), (float(qdd[0]), float(qdd[1]))


@dataclass(frozen=True)
class StepParams:
    hip_from_deg: float = param(5.0, doc="hip flexion before the step (deg), Fig. 4", lo=-30, hi=120)
    hip_to_deg: float = param(37.0, doc="hip flexion after the step (deg), Fig. 4", lo=-30, hi=120)
    knee_deg: float = param(10.0, doc="knee flexion held during the step test (deg)", lo=0, hi=120)
    step_time_s: float = param(0.5, doc="time of the step (s)", lo=0.0, hi=60.0)
    duration_s: float = param(3.0, doc="length of the step test (s)", lo=0.1, hi=600.0)
    shaping_s: float = param(0.0, doc="the step as a minimum-jerk transition of this length, the same reference "
                                      "for every controller (s); 0 = a true step (exohil step shows both)",
                             lo=0.0, hi=5.0)

    def __post_init__(self):
        check_ranges(self)
        if self.step_time_s >= self.duration_s:
            raise ValueError(f"step_time_s: expected < duration_s ({self.duration_s}), got {self.step_time_s}")


class StepReference:
    """Hip step from ``hip_from_deg`` to ``hip_to_deg`` at ``step_time_s``; knee constant."""

    def __init__(self, params: StepParams):
        self.params = params

    @property
    def duration_s(self) -> float:
        return self.params.duration_s

    def sample(self, t_s: float):
        p = self.params
        knee = math.radians(p.knee_deg)
        if p.shaping_s <= 0 or not p.step_time_s <= t_s <= p.step_time_s + p.shaping_s:
            hip = p.hip_to_deg if t_s >= p.step_time_s else p.hip_from_deg
            return (math.radians(hip), knee), (0.0, 0.0), (0.0, 0.0)
        size, d = math.radians(p.hip_to_deg - p.hip_from_deg), p.shaping_s
        x = (t_s - p.step_time_s) / d
        hip = math.radians(p.hip_from_deg) + size * min_jerk(x)
        rate = size * (30 * x ** 2 - 60 * x ** 3 + 30 * x ** 4) / d
        acc = size * (60 * x - 180 * x ** 2 + 120 * x ** 3) / d ** 2
        return (hip, knee), (rate, 0.0), (acc, 0.0)


def min_jerk(x: float) -> float:
    """s(x) = 10x³ − 15x⁴ + 6x⁵: 0 → 1 over x in [0, 1] with zero rate and acceleration at both ends."""
    return 10 * x ** 3 - 15 * x ** 4 + 6 * x ** 5


def build_reference(scenario):
    """The reference a scenario asks for (``[run] reference``)."""
    if scenario.run.reference == "gait":
        return GaitReference(scenario.gait)
    return StepReference(scenario.step)
