"""Computed-torque PD: the simple controller that shows the loop works before the paper's ones.

τ = M̂(q)·(q̈_ref + Kd·ė + Kp·e) + ĥ(q, q̇) in the paper's absolute coordinates (θ, φ), with
q̇ from low-pass-filtered finite differences of the encoder angles and the nominal model M̂, ĥ.
Gains from a bandwidth ω_n and damping ζ: Kp = ω_n², Kd = 2ζω_n.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

from exohil.model.fields import check_ranges, param
from exohil.model.leg_dynamics import absolute_from_joint, inverse_dynamics, motor_from_generalized
from exohil.model.leg_params import LegParams
from exohil.model.limits import clamp


@dataclass(frozen=True)
class ComputedTorqueParams:
    bandwidth_rad_s: float = param(15.0, doc="closed-loop natural frequency ω_n (rad/s)", lo=0, lo_open=True,
                                   hi=500)
    damping: float = param(1.0, doc="closed-loop damping ratio ζ", lo=0, lo_open=True, hi=5)
    velocity_filter_hz: float = param(20.0, doc="cut-off of the finite-difference velocity filter (Hz)",
                                      lo=0.1, hi=1000)

    def __post_init__(self):
        check_ranges(self)


class ComputedTorquePD:
    name = "ct_pd"

    def __init__(self, params: ComputedTorqueParams, nominal: LegParams, reference, ts_s: float,
                 limits_nm: tuple[float, float]):
        self.p, self.nominal, self.reference, self.ts_s, self.limits_nm = params, nominal, reference, ts_s, limits_nm
        self._alpha = 1.0 - math.exp(-2 * math.pi * params.velocity_filter_hz * ts_s)
        self._diag: dict[str, float] = {}

    def reset(self, measured_joint_rad):
        self._q_prev = absolute_from_joint(*measured_joint_rad)
        self._qd = [0.0, 0.0]
        self._last = (0.0, 0.0)

    def step(self, k, measured_joint_rad):
        if measured_joint_rad is None:           # a missing sample: hold the last command
            return self._last
        q = absolute_from_joint(*measured_joint_rad)
        for i in range(2):
            raw = (q[i] - self._q_prev[i]) / self.ts_s
            self._qd[i] += self._alpha * (raw - self._qd[i])
        self._q_prev = q
        ref_q, ref_qd, ref_qdd = self.reference.sample(k * self.ts_s)
        rq, rqd, rqdd = absolute_from_joint(*ref_q), absolute_from_joint(*ref_qd), absolute_from_joint(*ref_qdd)
        kp, kd = self.p.bandwidth_rad_s ** 2, 2 * self.p.damping * self.p.bandwidth_rad_s
        acc = [rqdd[i] + kd * (rqd[i] - self._qd[i]) + kp * (rq[i] - q[i]) for i in range(2)]
        tau1, tau2 = inverse_dynamics(self.nominal, q[0], self._qd[0], q[1], self._qd[1], acc[0], acc[1])
        hip, knee = motor_from_generalized(tau1, tau2)
        self._last = (clamp(hip, self.limits_nm[0]), clamp(knee, self.limits_nm[1]))
        return self._last

    def diagnostics(self):
        return self._diag
