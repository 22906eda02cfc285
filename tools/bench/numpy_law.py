"""The observer + MPC step written with numpy arrays over both joints, for ``exohil bench`` only.

It computes exactly what :class:`firmware.observer_mpc.ObserverMpc` computes (a test checks the
two agree), so the benchmark can put the cost of numpy calls on 2-element arrays next to the
scalar code the firmware uses. Only the ESO variants are covered, without rate limit; with the
delay-aware terms and the start blend of the firmware.
"""
from __future__ import annotations

import numpy as np

from exohil.firmware.gains import ControllerGains
from exohil.firmware.reference_table import blend_from, reference_table
from exohil.model.leg_dynamics import inertia_terms, gravity_terms


class NumpyObserverMpc:
    def __init__(self, gains: ControllerGains, nominal, reference, ts_s, limits_nm, start_blend_s=0.0):
        p = gains.params
        if p.observer != "eso" or p.torque_rate_limit_nm > 0 or p.reference_feedforward:
            raise ValueError("NumpyObserverMpc covers the ESO variants without rate limit or reference feed-forward")
        self.p, self.ts = p, ts_s
        js = (gains.hip, gains.knee)
        self.phi = np.array([np.reshape(j.phi, (3, 3)) for j in js])          # (2, 3, 3)
        self.gamma = np.array([j.gamma for j in js])                         # (2, 3)
        self.l = np.array([j.obs_gain for j in js])                          # (2, 3)
        self.k_ref = np.array([j.k_ref for j in js])                         # (2, Np)
        self.k_x = np.array([j.k_x for j in js])                             # (2, 2)
        self.k_y = np.array([j.k_y for j in js])
        self.k_d = np.array([j.k_d for j in js])
        self.k_u = np.array([j.k_u for j in js])
        self.gamma_late = np.array([j.gamma_late for j in js])               # (2, 3)
        self.start_blend_s = start_blend_s
        self.a, self.b, self.c = inertia_terms(nominal)
        self.g1, self.g2 = gravity_terms(nominal)
        self.limits = np.array(limits_nm)
        theta, phi = reference_table(reference, ts_s, p.horizon_np, p.prefilter_s)
        self.plan = (theta, phi)
        self.refs = np.array([theta, phi])                                   # (2, N)
        self.to_motor = np.array([[1.0, 1.0], [0.0, -1.0]])                  # T = A·τ
        self.from_motor = np.linalg.inv(self.to_motor)

    def reset(self, measured_joint_rad):
        y = np.array([measured_joint_rad[0], measured_joint_rad[0] - measured_joint_rad[1]])
        self.z = np.zeros((2, 3)); self.z[:, 0] = y
        self.x_prev = np.zeros((2, 2)); self.x_prev[:, 0] = y
        self.d_prev = np.zeros(2)
        self.u_prev = np.zeros(2)
        self.du_prev = np.zeros(2)
        self.va_prev = np.zeros(2)
        if self.start_blend_s > 0:
            theta, phi = measured_joint_rad[0], measured_joint_rad[0] - measured_joint_rad[1]
            self.refs = np.array([blend_from(self.plan[0], theta, self.ts, self.start_blend_s),
                                  blend_from(self.plan[1], phi, self.ts, self.start_blend_s)])

    def step(self, k, measured_joint_rad):
        y = np.array([measured_joint_rad[0], measured_joint_rad[0] - measured_joint_rad[1]])
        if self.p.observer_form == "current":
            e = self.z + self.l * (y - self.z[:, 0])[:, None]
        else:
            e = self.z
        dx = e[:, :2] - self.x_prev
        dd = e[:, 2] - self.d_prev if self.p.use_delta_d else np.zeros(2)
        self.x_prev, self.d_prev = e[:, :2].copy(), e[:, 2].copy()
        refs = self.refs[:, k + 1:k + 1 + self.p.horizon_np]
        du = (np.sum(self.k_ref * refs, axis=1) - np.sum(self.k_x * dx, axis=1) - self.k_y * y - self.k_d * dd
              - self.k_u * self.du_prev)
        u = self.u_prev + du
        v = u - e[:, 2] if self.p.compensate_disturbance else u
        cos = np.cos(y[0] - y[1])
        m = np.array([[self.a, self.b * cos], [self.b * cos, self.c]])
        ff = np.zeros(2)
        if self.p.feedforward:
            s = np.sin(y[0] - y[1])
            ff = np.array([self.b * s * e[1, 1] ** 2 + self.g1 * np.sin(y[0]),
                           -self.b * s * e[0, 1] ** 2 + self.g2 * np.sin(y[1])])
        motor = self.to_motor @ (m @ v + ff)
        clamped = np.clip(motor, -self.limits, self.limits)
        if np.any(clamped != motor):
            v = np.linalg.solve(m, self.from_motor @ clamped - ff)
        u_next = v + e[:, 2] if self.p.compensate_disturbance else v
        self.du_prev, self.u_prev = u_next - self.u_prev, u_next
        base = e if self.p.observer_form == "current" else self.z
        new = (np.einsum("jab,jb->ja", self.phi, base) + self.gamma * v[:, None]
               + self.gamma_late * self.va_prev[:, None])
        self.va_prev = v
        if self.p.observer_form != "current":
            new += self.l * (y - self.z[:, 0])[:, None]
        self.z = new
        return float(clamped[0]), float(clamped[1])

    def diagnostics(self):
        return {}
