"""PID and fuzzy PID baselines, per joint on the decoupled model (the paper's fuzzy-PID baseline).

Each joint (absolute angle, as the MPC) gets v = Kp·e + Ki·∫e + Kd·ė as a virtual acceleration
(rad/s²), mapped to torques by the same decoupling as the MPC (eq. (3), ``firmware/decoupling``)
so the comparison differs only in the control law. Base gains from one bandwidth ω_c: the triple
pole (s + ω_c)³ on the double integrator, Kp = 3ω_c², Ki = ω_c³, Kd = 3ω_c. ė from a first-order
low-pass on the finite difference of e. Anti-windup: the integrator does not integrate in a
step whose torque was clamped (conditional integration).

Fuzzy PID (``fuzzy = true``): each step the rule base of ``firmware/fuzzy.py`` maps (e, ė)
normalised by ``fuzzy_error_scale_deg`` and ``fuzzy_rate_scale_deg_s`` to ΔKp, ΔKi, ΔKd in
[−3, 3], and K = K0·(1 + α·ΔK/3) with α the ``fuzzy_*_range`` fraction.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

from exohil.firmware.decoupling import generalized_from_virtual
from exohil.firmware.fuzzy import infer
from exohil.firmware.reference_table import blend_from, reference_table
from exohil.model.fields import check_ranges, param
from exohil.model.leg_dynamics import absolute_from_joint, motor_from_generalized
from exohil.model.limits import clamp


@dataclass(frozen=True)
class PidParams:
    bandwidth_rad_s: float = param(15.0, doc="ω_c of the base gains Kp = 3ω², Ki = ω³, Kd = 3ω (rad/s)",
                                   lo=0, lo_open=True, hi=500)
    derivative_filter_hz: float = param(15.0, doc="cut-off of the low-pass on ė (Hz)", lo=0.1, hi=1000)
    fuzzy: bool = param(False, doc="adapt the gains with the fuzzy rule base")
    fuzzy_error_scale_deg: float = param(2.0, doc="|e| that maps to the edge of the fuzzy universe (deg)",
                                         lo=0, lo_open=True, hi=90)
    fuzzy_rate_scale_deg_s: float = param(40.0, doc="|ė| that maps to the edge of the fuzzy universe (deg/s)",
                                          lo=0, lo_open=True, hi=5000)
    fuzzy_kp_range: float = param(0.3, doc="largest relative change of Kp by the fuzzy rules", lo=0, hi=0.95)
    fuzzy_ki_range: float = param(0.3, doc="largest relative change of Ki by the fuzzy rules", lo=0, hi=0.95)
    fuzzy_kd_range: float = param(0.3, doc="largest relative change of Kd by the fuzzy rules", lo=0, hi=0.95)

    def __post_init__(self):
        check_ranges(self)


class PidController:
    def __init__(self, params: PidParams, nominal, reference, ts_s, limits_nm, name="pid", start_blend_s=0.0):
        self.name = name
        self.p, self.nominal, self.ts, self.limits = params, nominal, ts_s, limits_nm
        w = params.bandwidth_rad_s
        self.kp0, self.ki0, self.kd0 = 3 * w * w, w ** 3, 3 * w
        self.alpha = 1.0 - math.exp(-2 * math.pi * params.derivative_filter_hz * ts_s)
        self.e_scale = 3.0 / math.radians(params.fuzzy_error_scale_deg)
        self.ec_scale = 3.0 / math.radians(params.fuzzy_rate_scale_deg_s)
        self.plan = self.table = reference_table(reference, ts_s, 0)
        self.start_blend_s = start_blend_s
        self._diag = {}
        self._last = (0.0, 0.0)

    def reset(self, measured_joint_rad):
        """Start at the measured pose (the reference blends into the plan) with no memory."""
        if self.start_blend_s > 0:
            y = absolute_from_joint(*measured_joint_rad)
            self.table = tuple(blend_from(self.plan[j], y[j], self.ts, self.start_blend_s) for j in range(2))
        self.integral = [0.0, 0.0]
        self.e_prev = None
        self.e_rate = [0.0, 0.0]

    def step(self, k, measured_joint_rad):
        if measured_joint_rad is None:           # a missing sample: hold the last command
            return self._last
        y = absolute_from_joint(*measured_joint_rad)
        e = (self.table[0][k] - y[0], self.table[1][k] - y[1])
        if self.e_prev is None:
            self.e_prev = e
        v, trial = [0.0, 0.0], [0.0, 0.0]
        for j in range(2):
            raw = (e[j] - self.e_prev[j]) / self.ts
            self.e_rate[j] += self.alpha * (raw - self.e_rate[j])
            kp, ki, kd = self.kp0, self.ki0, self.kd0
            if self.p.fuzzy:
                dkp, dki, dkd = infer(e[j] * self.e_scale, self.e_rate[j] * self.ec_scale)
                kp *= 1 + self.p.fuzzy_kp_range * dkp / 3
                ki *= 1 + self.p.fuzzy_ki_range * dki / 3
                kd *= 1 + self.p.fuzzy_kd_range * dkd / 3
            trial[j] = self.integral[j] + e[j] * self.ts
            v[j] = kp * e[j] + ki * trial[j] + kd * self.e_rate[j]
        self.e_prev = e
        tau = generalized_from_virtual(self.nominal, y[0], y[1], v[0], v[1])
        hip, knee = motor_from_generalized(*tau)
        hip_c, knee_c = clamp(hip, self.limits[0]), clamp(knee, self.limits[1])
        if hip_c == hip and knee_c == knee:      # conditional integration (anti-windup)
            self.integral = trial
        self._diag = {"hip_unclamped_nm": hip, "knee_unclamped_nm": knee,
                      "saturated": float(hip_c != hip or knee_c != knee)}
        self._last = (hip_c, knee_c)
        return hip_c, knee_c

    def diagnostics(self):
        return self._diag
