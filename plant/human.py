"""Seeded model of the human-interaction torques τ_t (thigh) and τ_s (shank), N·m.

The paper measured these (Fig. 3) but did not publish the data, so we synthesise them from
three parts, each scalable from the scenario:

1. a smooth part locked to the gait phase: a random (seeded) sum of the first few harmonics of
   the gait frequency, normalised so that its peak over a cycle is the given amplitude;
2. band-limited noise: seeded white noise through a 2nd-order Butterworth low-pass
   (``scipy.signal``), normalised to the given standard deviation;
3. optional short "spasm" pulses: a seeded Poisson train of raised-cosine pulses of random sign.

The torques enter the Lagrange equations as the paper writes them (``model.leg_dynamics``).
Noise and spasms are precomputed on a fixed grid for the whole run and linearly interpolated,
so a given seed gives the same torque at the same time however the plant is stepped.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from exohil.model.lowpass import butter2_lowpass, sosfilt2

from exohil.model.fields import check_ranges, param

GRID_S = 0.5e-3   # resolution of the precomputed noise and spasm samples (s)


@dataclass(frozen=True)
class HumanTorqueParams:
    scale: float = param(1.0, doc="overall factor on every human torque (0 switches the human off)", lo=0, hi=10)
    thigh_smooth_nm: float = param(3.0, doc="peak of the gait-locked thigh torque τ_t (N·m)", lo=0, hi=50)
    shank_smooth_nm: float = param(2.0, doc="peak of the gait-locked shank torque τ_s (N·m)", lo=0, hi=50)
    harmonics: int = param(3, doc="gait harmonics in the smooth part", lo=1, hi=10)
    noise_std_nm: float = param(0.3, doc="standard deviation of the band-limited noise, each link (N·m)",
                                lo=0, hi=20)
    noise_bandwidth_hz: float = param(4.0, doc="cut-off of the noise low-pass (Hz)", lo=0.1, hi=40)
    spasm_rate_hz: float = param(0.0, doc="mean number of spasm pulses per second (0 = none)", lo=0, hi=5)
    spasm_thigh_nm: float = param(8.0, doc="peak of a spasm pulse on the thigh (N·m)", lo=0, hi=50)
    spasm_shank_nm: float = param(5.0, doc="peak of a spasm pulse on the shank (N·m)", lo=0, hi=50)
    spasm_duration_s: float = param(0.15, doc="length of one spasm pulse (s)", lo=0.01, hi=2)
    seed: int = param(7, doc="seed of every random draw of the human model", lo=0)

    def __post_init__(self):
        check_ranges(self)


class HumanTorque:
    """Callable ``t_s -> (τ_t, τ_s)`` in N·m for ``0 <= t_s <= duration_s``."""

    def __init__(self, params: HumanTorqueParams, gait_period_s: float, duration_s: float):
        self.params = params
        rng = np.random.default_rng(params.seed)
        n = np.arange(1, params.harmonics + 1)
        self._omega = 2 * np.pi * n / gait_period_s
        # smooth part: random amplitudes decaying as 1/n, random phases, one set per link
        self._amp = rng.uniform(0.5, 1.0, (2, n.size)) / n
        self._phase = rng.uniform(0, 2 * np.pi, (2, n.size))
        cycle = np.linspace(0, gait_period_s, 400, endpoint=False)
        peak = np.max(np.abs(self._smooth_raw(cycle)), axis=1)
        self._amp *= (np.array([params.thigh_smooth_nm, params.shank_smooth_nm]) / peak)[:, None]

        self._grid = np.arange(0.0, duration_s + 1.0, GRID_S)
        extra = np.zeros((2, self._grid.size))
        if params.noise_std_nm > 0:
            coefficients = butter2_lowpass(params.noise_bandwidth_hz, 1.0 / GRID_S)
            white = rng.standard_normal((2, self._grid.size + 2000))
            coloured = sosfilt2(coefficients, white)[:, 2000:]      # drop the filter's start-up
            extra += params.noise_std_nm * coloured / coloured.std(axis=1, keepdims=True)
        if params.spasm_rate_hz > 0:
            count = rng.poisson(params.spasm_rate_hz * duration_s)
            starts = np.sort(rng.uniform(0, duration_s, count))
            peaks = np.array([params.spasm_thigh_nm, params.spasm_shank_nm])
            for t0 in starts:
                sign = rng.choice([-1.0, 1.0])
                u = (self._grid - t0) / params.spasm_duration_s
                inside = (u >= 0) & (u <= 1)
                extra[:, inside] += sign * peaks[:, None] * 0.5 * (1 - np.cos(2 * np.pi * u[inside]))
            self.spasm_starts_s = starts
        else:
            self.spasm_starts_s = np.array([])
        self._extra = extra * params.scale
        self._scale = params.scale
        # the per-call path on Python floats (numpy scalars make every operation several times
        # slower; the values are the same doubles)
        self._terms = list(zip(self._omega.tolist(), self._amp[0].tolist(), self._amp[1].tolist(),
                               self._phase[0].tolist(), self._phase[1].tolist()))
        self._extra_thigh, self._extra_shank = self._extra[0].tolist(), self._extra[1].tolist()
        self._last_index = self._grid.size - 2

    def _smooth_raw(self, t: np.ndarray) -> np.ndarray:
        arg = np.multiply.outer(self._omega, np.atleast_1d(t))             # (H, N)
        return np.einsum("jh,jhn->jn", self._amp, np.sin(arg[None] + self._phase[:, :, None]))

    def __call__(self, t_s: float) -> tuple[float, float]:
        th, sh = 0.0, 0.0
        for w, a0, a1, p0, p1 in self._terms:
            s = w * t_s
            th += a0 * math.sin(s + p0)
            sh += a1 * math.sin(s + p1)
        i = t_s / GRID_S
        i0 = min(int(i), self._last_index)
        f = i - i0
        xt, xs = self._extra_thigh, self._extra_shank
        th = th * self._scale + xt[i0] * (1 - f) + xt[i0 + 1] * f
        sh = sh * self._scale + xs[i0] * (1 - f) + xs[i0 + 1] * f
        return th, sh
