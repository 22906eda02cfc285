"""The observer + incremental-MPC controllers as the firmware runs them: the step of
``firmware/step_program.py`` compiled for one arithmetic, ``float`` (float64) or ``fixed``
(the bit-accurate integer model), on precomputed gains and a reference table.

Per control period: measured joint angles → the program's inputs (with the reference values it
needs at k) → one call of the compiled step → motor torques (N·m) and estimates.
"""
from __future__ import annotations

from firmware.arith.runtime import CompiledProgram
from firmware.gains import ControllerGains
from firmware.qformats import SIGNALS, FormatError
from firmware.reference_table import midpoint_accelerations, rates, reference_table
from firmware.step_program import JOINTS, controller_program
from model.leg_dynamics import absolute_from_joint

ANGLE, RATE, ACC, TORQUE = (SIGNALS[n] for n in ("angle", "rate", "acceleration", "torque"))
ARITH_MODES = ("float", "fixed")
DIAGNOSTIC_ROLES = ("theta_hat", "theta_rate_hat", "theta_d_hat", "phi_hat", "phi_rate_hat", "phi_d_hat")


class ObserverMpc:
    def __init__(self, gains: ControllerGains, nominal, reference, ts_s: float, limits_nm,
                 arith: str = "float", anti_windup: bool = True):
        if arith not in ARITH_MODES:
            raise ValueError(f"arith: expected one of {', '.join(ARITH_MODES)}, got {arith!r}")
        self.name = gains.controller
        self.arith = arith
        self.gains, self.ts = gains, ts_s
        p = gains.params
        self.ref_ff = p.reference_feedforward
        self.program = controller_program(gains, nominal, ts_s, limits_nm, anti_windup)
        try:
            self.run = CompiledProgram(self.program, arith)
        except FormatError as err:
            raise FormatError(f"--arith fixed refused for {gains.controller}: {err}") from None
        theta, phi = reference_table(reference, ts_s, p.horizon_np, p.prefilter_s)
        self.theta_ref, self.phi_ref = theta, phi
        m = self.run.to_machine
        if self.ref_ff:
            per_joint = [[(m(r[k], ANGLE), m(v[k], RATE), m(a[k], ACC)) for k in range(len(r))]
                         for r, v, a in ((theta, rates(theta, ts_s), midpoint_accelerations(theta, ts_s)),
                                         (phi, rates(phi, ts_s), midpoint_accelerations(phi, ts_s)))]
            self.rows = [h + k for h, k in zip(*per_joint)]
        else:                                                   # X_r(k+1 .. k+Np), eq. (16)
            n = p.horizon_np
            qt, qp = [m(x, ANGLE) for x in theta], [m(x, ANGLE) for x in phi]
            self.rows = [tuple(qt[k + 1:k + 1 + n]) + tuple(qp[k + 1:k + 1 + n]) for k in range(len(theta) - n)]
        self._out = None

    def reset(self, measured_joint_rad):
        theta, phi = absolute_from_joint(*measured_joint_rad)
        r0 = (self.theta_ref[0], self.phi_ref[0]) if self.ref_ff else (0.0, 0.0)
        start = {}
        for j, y0, r in zip(JOINTS, (theta, phi), r0):
            start.update({f"{j}_z1": y0, f"{j}_y_prev": y0, f"{j}_x1_prev": y0 - r})
        self.run.set_state(start)
        self._out = None

    def step(self, k, measured_joint_rad):
        m = self.run.to_machine
        inputs = (m(measured_joint_rad[0], ANGLE), m(measured_joint_rad[1], ANGLE)) + self.rows[k]
        out = self.run.run(inputs)
        self._out = out
        f = self.run.from_machine
        return f(out[0], TORQUE), f(out[1], TORQUE)

    def diagnostics(self):
        """Estimates (rad, rad/s, rad/s²), unclamped torques (N·m), whether the torque limit
        acted and, in fixed point, the total of the sticky saturation counters."""
        if self._out is None:
            return {}
        f = self.run.from_machine
        values = dict(zip(self.program.outputs, self._out))
        fmts = self.program.formats()
        d = {role: 0.0 for role in DIAGNOSTIC_ROLES}
        for role, name in self.program.roles.items():
            d[role] = f(values[name], fmts[name])
        d["d_hat_theta"], d["d_hat_phi"] = d.pop("theta_d_hat"), d.pop("phi_d_hat")
        d["hip_unclamped_nm"] = f(values["hip_cmd"], TORQUE)
        d["knee_unclamped_nm"] = f(values["knee_cmd"], TORQUE)
        d["saturated"] = float(values["hip_out"] != values["hip_cmd"] or values["knee_out"] != values["knee_cmd"])
        if self.run.fixed:
            d["arith_saturations"] = float(self.run.total_saturations())
        return d
