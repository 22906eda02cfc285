"""The interaction-torque sensor (scenario ``[torque_sensor]``): per joint, a cuff torque sensor
measuring what the human applies, as a node of its own on the bus (``docs/bus.md``).

What it measures: the human torques τ_t, τ_s of the Lagrange equations (``plant/human.py``)
mapped to the joints as the motors' torques are (virtual work, ``model/leg_dynamics.py``):
hip = τ_t + τ_s, knee = −τ_s, in N·m — the motor torques that would cancel the human. Its
model, in order: a first-order low-pass of ``bandwidth_hz`` (the sensor's electronics), a pure
delay ``latency_s`` (its sampling and processing before the TPDO), plus ``bias_nm`` and a drift
of ``drift_nm_per_s``, seeded white noise of ``noise_std_nm``, and saturation at ±``range_nm``.
Each SYNC the sensor samples; with probability ``dropout_rate`` it sends nothing that period.

The human torque is a function of time only, so the whole filtered signal is computed on the
human model's own grid at construction, and a sample is pure: the same value in process and
in the plant process, however the plant is stepped.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from exohil.model.fields import check_ranges, param
from exohil.model.leg_dynamics import motor_from_generalized
from exohil.plant.human import GRID_S

#: the wire's resolution (the DBC's TPDO1_Sensor): 1 mN·m in int16, so at most ±32.767 N·m
WIRE_NM_PER_BIT = 0.001
WIRE_MAX_NM = 32.767


@dataclass(frozen=True)
class TorqueSensorParams:
    present: bool = param(False, doc="a torque sensor node on the bus (needed by controllers that use it)")
    noise_std_nm: float = param(0.1, doc="standard deviation of the white measurement noise (N·m)", lo=0, hi=5)
    bias_nm: float = param(0.0, doc="constant offset of both joints' readings (N·m)", lo=-10, hi=10)
    drift_nm_per_s: float = param(0.0, doc="offset growing with time, both joints (N·m/s; thermal drift)",
                                  lo=-1, hi=1)
    bandwidth_hz: float = param(100.0, doc="cut-off of the sensor's first-order low-pass (Hz)", lo=1, hi=500)
    latency_s: float = param(0.0, doc="delay from the torque to the sample sent at SYNC (s)", lo=0, hi=0.1)
    range_nm: float = param(30.0, doc="measuring range: readings saturate at ± this (N·m)", lo=0.1,
                            hi=WIRE_MAX_NM)
    dropout_rate: float = param(0.0, doc="probability that the sensor sends no sample at a SYNC", lo=0, hi=1)
    heartbeat_period_s: float = param(0.1, doc="its heartbeat producer time 1017h (s)", lo=0.01, hi=10)
    seed: int = param(17, doc="seed of the noise and the dropouts", lo=0)

    def __post_init__(self):
        check_ranges(self)


@dataclass(frozen=True)
class TorqueSample:
    """One reading: joint torques (N·m) and whether the sensor reports itself saturated."""
    hip_nm: float
    knee_nm: float
    saturated: bool


class TorqueSensor:
    """``sample(k, t_s)`` → :class:`TorqueSample` or None (a dropout), for the SYNC of period k."""

    def __init__(self, params: TorqueSensorParams, human, duration_s: float):
        self.params = params
        grid = np.arange(0.0, duration_s + 1.0, GRID_S)
        joint = np.array([motor_from_generalized(*human(float(t))) for t in grid]).T      # (2, N)
        from scipy import signal            # here, not at import: scipy.signal costs ~1 s to import
        b, a = signal.butter(1, params.bandwidth_hz, fs=1.0 / GRID_S)
        zi = signal.lfilter_zi(b, a)
        self._filtered = np.vstack([signal.lfilter(b, a, x, zi=zi * x[0])[0] for x in joint])
        self._grid_n = grid.size
        self._rng = np.random.default_rng(params.seed)
        self._k = -1

    def true_joint_nm(self, t_s: float) -> tuple[float, float]:
        """The filtered, delayed joint torques (N·m) before offsets, noise and saturation."""
        i = max(0.0, t_s - self.params.latency_s) / GRID_S
        i0 = min(int(i), self._grid_n - 2)
        f = i - i0
        x = self._filtered
        return (float(x[0, i0] * (1 - f) + x[0, i0 + 1] * f), float(x[1, i0] * (1 - f) + x[1, i0 + 1] * f))

    def sample(self, k: int, t_s: float) -> TorqueSample | None:
        """The reading at the SYNC of period k (time ``t_s``); periods must come in order, each
        once (the noise and the dropouts are drawn per period)."""
        if k <= self._k:
            raise ValueError(f"torque sensor: period {k} after period {self._k}: expected increasing periods")
        p = self.params
        while self._k < k:                       # one draw per period, skipped periods included
            self._k += 1
            noise = self._rng.normal(0.0, 1.0, 2) * p.noise_std_nm
            dropped = self._rng.random() < p.dropout_rate
        if dropped:
            return None
        offset = p.bias_nm + p.drift_nm_per_s * t_s
        hip, knee = (v + offset + n for v, n in zip(self.true_joint_nm(t_s), noise))
        lim = p.range_nm
        saturated = abs(hip) > lim or abs(knee) > lim
        return TorqueSample(quantise(max(-lim, min(lim, hip))), quantise(max(-lim, min(lim, knee))), saturated)


def quantise(torque_nm: float) -> float:
    """The value the wire carries (1 mN·m, rounded to nearest)."""
    return round(torque_nm / WIRE_NM_PER_BIT) * WIRE_NM_PER_BIT


def build_torque_sensor(scenario, human, duration_s: float) -> TorqueSensor | None:
    """The scenario's sensor (None when ``[torque_sensor] present`` is false)."""
    p = scenario.torque_sensor
    return TorqueSensor(p, human, duration_s) if p.present else None
