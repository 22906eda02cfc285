"""The observer + incremental-MPC controller of the paper and its variants, on precomputed gains.

Per control period (the whole cycle, top to bottom):
measured joint angles → paper coordinates (θ, φ) → per-joint observer and MPC
(``firmware/joint_law.py``) → virtual accelerations v → torques by decoupling (eq. (3)), plus the
nominal gravity/Coriolis torques if ``feedforward`` → motor torques → rate limit and clamp →
the virtual accelerations the clamped torques actually give go back to each joint law
(anti-windup) and into its observer.
"""
from __future__ import annotations

from firmware.decoupling import generalized_from_virtual, virtual_from_generalized
from firmware.gains import ControllerGains
from firmware.joint_law import JointLaw
from firmware.reference_table import midpoint_accelerations, rates, reference_table
from firmware.saturation import clamp, clamp_rate
from model.leg_dynamics import (absolute_from_joint, bias_torques, generalized_from_motor,
                                motor_from_generalized)


class ObserverMpc:
    def __init__(self, gains: ControllerGains, nominal, reference, ts_s: float, limits_nm):
        self.name = gains.controller
        self.gains, self.nominal, self.ts, self.limits = gains, nominal, ts_s, limits_nm
        p = gains.params
        self.np_ = p.horizon_np
        self.ff = p.feedforward
        self.rate_limit = p.torque_rate_limit_nm
        self.laws = tuple(JointLaw(g, ts_s, p.observer, p.observer_form, p.use_delta_d,
                                   p.compensate_disturbance) for g in (gains.hip, gains.knee))
        self.theta_ref, self.phi_ref = reference_table(reference, ts_s, p.horizon_np, p.prefilter_s)
        self.ref_ff = p.reference_feedforward
        if self.ref_ff:
            self.theta_rate, self.phi_rate = rates(self.theta_ref, ts_s), rates(self.phi_ref, ts_s)
            self.theta_acc = midpoint_accelerations(self.theta_ref, ts_s)
            self.phi_acc = midpoint_accelerations(self.phi_ref, ts_s)
        self._diag = {}

    def reset(self, measured_joint_rad):
        theta, phi = absolute_from_joint(*measured_joint_rad)
        self.laws[0].reset(theta, self.theta_ref[0] if self.ref_ff else 0.0)
        self.laws[1].reset(phi, self.phi_ref[0] if self.ref_ff else 0.0)
        self.last = (0.0, 0.0)

    def step(self, k, measured_joint_rad):
        theta, phi = absolute_from_joint(*measured_joint_rad)
        if self.ref_ff:
            v1 = self.laws[0].command_tracking_error(theta, self.theta_ref[k], self.theta_rate[k], self.theta_acc[k])
            v2 = self.laws[1].command_tracking_error(phi, self.phi_ref[k], self.phi_rate[k], self.phi_acc[k])
        else:
            lo, hi = k + 1, k + 1 + self.np_                          # X_r(k+1), eq. (16)
            v1 = self.laws[0].command(theta, self.theta_ref[lo:hi])
            v2 = self.laws[1].command(phi, self.phi_ref[lo:hi])
        tau1, tau2 = generalized_from_virtual(self.nominal, theta, phi, v1, v2)
        ff1 = ff2 = 0.0
        if self.ff:
            ff1, ff2 = bias_torques(self.nominal, theta, self.laws[0].e2, phi, self.laws[1].e2)
        hip, knee = motor_from_generalized(tau1 + ff1, tau2 + ff2)
        hip_c = clamp(clamp_rate(hip, self.last[0], self.rate_limit), self.limits[0])
        knee_c = clamp(clamp_rate(knee, self.last[1], self.rate_limit), self.limits[1])
        if hip_c != hip or knee_c != knee:                            # anti-windup
            t1, t2 = generalized_from_motor(hip_c, knee_c)
            v1, v2 = virtual_from_generalized(self.nominal, theta, phi, t1 - ff1, t2 - ff2)
        self.laws[0].applied(v1, theta)
        self.laws[1].applied(v2, phi)
        self.last = (hip_c, knee_c)
        self._diag = {"d_hat_theta": self.laws[0].e3, "d_hat_phi": self.laws[1].e3,
                      "theta_hat": self.laws[0].e1, "phi_hat": self.laws[1].e1,
                      "theta_rate_hat": self.laws[0].e2, "phi_rate_hat": self.laws[1].e2,
                      "hip_unclamped_nm": hip, "knee_unclamped_nm": knee,
                      "saturated": float(hip_c != hip or knee_c != knee)}
        return hip_c, knee_c

    def diagnostics(self):
        return self._diag
