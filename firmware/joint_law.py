"""One joint's observer + incremental MPC, as the firmware runs it every control period.

Scalar Python on precomputed gains (``firmware/gains.py``); no matrices are built at run time.
A control period is two calls:

1. :meth:`JointLaw.command` with the measurement y(k) (rad, the paper's absolute angle) and
   the reference X_r(k+1..k+Np): returns the virtual acceleration v(k) (rad/s²) before limits;
2. :meth:`JointLaw.applied` with the virtual acceleration the saturated torque actually
   produces, which the incremental law continues from (anti-windup, item 4 of the issue) and
   which drives the observer's prediction.

State source (``observer``): ``eso`` the extended state observer [y, ẏ, d] (eq. (7), (11));
``plain`` the same observer with the disturbance state off; ``fd`` finite differences
x(k) = [y(k), (y(k) − y(k−1))/Ts].

Reference feed-forward (``reference_feedforward``, beyond the paper): the MPC regulates the
error to the reference, y − r(k) and ẏ − ṙ(k), towards zero (X_r = 0), and the reference's
acceleration over the period, a(k), is added to v. Without it the MPC tracks X_r directly as
the paper writes it.
"""
from __future__ import annotations

from firmware.gains import JointGains


class JointLaw:
    __slots__ = ("phi", "gamma", "l1", "l2", "l3", "k_ref", "kx1", "kx2", "ky", "kd", "ts",
                 "current", "fd", "use_dd", "compensate", "z1", "z2", "z3", "x1_prev", "x2_prev",
                 "d_prev", "y_prev", "u_prev", "v_cmd", "e1", "e2", "e3", "a_ff", "zero_refs", "inv_b0")

    def __init__(self, gains: JointGains, ts_s: float, observer: str, form: str, use_delta_d: bool,
                 compensate: bool):
        self.phi = tuple(float(v) for v in gains.phi)
        self.gamma = tuple(float(v) for v in gains.gamma)
        self.l1, self.l2, self.l3 = (float(v) for v in gains.obs_gain)
        self.k_ref = tuple(float(v) for v in gains.k_ref)
        self.kx1, self.kx2 = (float(v) for v in gains.k_x)
        self.ky, self.kd = float(gains.k_y), float(gains.k_d)
        self.ts = ts_s
        self.current = form == "current"
        self.fd = observer == "fd"
        self.use_dd = use_delta_d
        self.compensate = compensate
        self.inv_b0 = 1.0 / float(gains.b0)

    def reset(self, y0: float, r0: float = 0.0) -> None:
        """Start at rest at the first measurement y0 (rad); disturbance and control zero.
        ``r0`` (rad) is the reference at k = 0 when the law regulates the tracking error."""
        self.z1, self.z2, self.z3 = y0, 0.0, 0.0        # observer (predicted) state
        self.e1, self.e2, self.e3 = y0, 0.0, 0.0        # estimate used at this step
        self.x1_prev, self.x2_prev, self.d_prev = y0 - r0, 0.0, 0.0
        self.y_prev = y0
        self.u_prev = 0.0     # MPC output of the last step as applied (rad/s²)
        self.v_cmd = 0.0
        self.a_ff = 0.0
        self.zero_refs = (0.0,) * len(self.k_ref)

    def estimate(self) -> tuple[float, float, float]:
        """(angle rad, rate rad/s, disturbance rad/s²) used by the last command."""
        return self.e1, self.e2, self.e3

    def command_tracking_error(self, y: float, r: float, r_rate: float, a_ff: float) -> float:
        """Virtual acceleration v(k) in rad/s² with reference feed-forward: the MPC acts on the
        error to the reference r(k) (rad), ṙ(k) (rad/s); a_ff (rad/s²) is added to its output."""
        return self._mpc(y, self.zero_refs, r, r_rate, a_ff)

    def command(self, y: float, refs) -> float:
        """Virtual acceleration v(k) in rad/s² from y(k) and X_r(k+1..k+Np)."""
        return self._mpc(y, refs, 0.0, 0.0, 0.0)

    def _mpc(self, y: float, refs, r: float, r_rate: float, a_ff: float) -> float:
        if self.fd:
            e1, e2, e3 = y, (y - self.y_prev) / self.ts, 0.0
        elif self.current:
            innovation = y - self.z1
            e1 = self.z1 + self.l1 * innovation
            e2 = self.z2 + self.l2 * innovation
            e3 = self.z3 + self.l3 * innovation
        else:                                   # eq. (11): the estimate formed at step k−1
            e1, e2, e3 = self.z1, self.z2, self.z3
        self.e1, self.e2, self.e3 = e1, e2, e3
        x1, x2 = e1 - r, e2 - r_rate                             # state (or its error to r)
        dx1, dx2 = x1 - self.x1_prev, x2 - self.x2_prev          # Δx(k), eq. (12)
        dd = e3 - self.d_prev if self.use_dd else 0.0            # Δd̂(k), eq. (12)
        self.x1_prev, self.x2_prev, self.d_prev = x1, x2, e3
        acc = 0.0
        for k, ref in zip(self.k_ref, refs):
            acc += k * ref
        du = acc - self.kx1 * dx1 - self.kx2 * dx2 - self.ky * (y - r) - self.kd * dd   # eq. (17)–(18)
        u = self.u_prev + du                                                          # eq. (18)
        self.a_ff = a_ff * self.inv_b0                    # acceleration → input units
        self.v_cmd = u + self.a_ff - e3 * self.inv_b0 if self.compensate else u + self.a_ff
        return self.v_cmd

    def applied(self, v_applied: float, y: float) -> None:
        """Continue from the applied virtual acceleration (rad/s²) and advance the observer."""
        u = v_applied - self.a_ff
        self.u_prev = u + self.e3 * self.inv_b0 if self.compensate else u
        self.y_prev = y
        if self.fd:
            return
        p, g = self.phi, self.gamma
        if self.current:
            z1, z2, z3 = self.e1, self.e2, self.e3
            self.z1 = p[0] * z1 + p[1] * z2 + p[2] * z3 + g[0] * v_applied
            self.z2 = p[3] * z1 + p[4] * z2 + p[5] * z3 + g[1] * v_applied
            self.z3 = p[6] * z1 + p[7] * z2 + p[8] * z3 + g[2] * v_applied
        else:                                                    # eq. (11)
            z1, z2, z3 = self.z1, self.z2, self.z3
            innovation = y - z1
            self.z1 = p[0] * z1 + p[1] * z2 + p[2] * z3 + g[0] * v_applied + self.l1 * innovation
            self.z2 = p[3] * z1 + p[4] * z2 + p[5] * z3 + g[1] * v_applied + self.l2 * innovation
            self.z3 = p[6] * z1 + p[7] * z2 + p[8] * z3 + g[2] * v_applied + self.l3 * innovation
