"""The observer + incremental-MPC controllers as the firmware runs them: the step of
``firmware/step_program.py`` compiled for one arithmetic, ``float`` (float64), ``fixed``
(the bit-accurate integer model), ``c`` (the generated C step, compiled and loaded with
ctypes) or ``m4`` (that C on an emulated Cortex-M4, over a serial link), on precomputed gains and
a reference table.

Per control period: measured joint angles → the program's inputs (with the reference values it
needs at k) → one call of the compiled step → motor torques (N·m) and estimates.

A missing sample (``step(k, None)``): the step runs on the measurement the last step
predicted for k (the observer's ŷ(k|k−1) plus the last innovation, or the finite-difference
extrapolation), so the observer and the MPC advance one period on prediction only, keeping the
last correction, and the command continues smoothly; the next real sample re-joins without a
kick (``docs/bus.md``, "Missed cycles").

With ``torque_sensor_ff``, each step also takes the torque sensor's sample (or None); what
it adds at the joints is decided by :class:`firmware.torque_feedforward.SensorFeedForward`
(held through a short loss, faded out on a long one, faded back in on return).

Start (``reset``): the reference table starts at the measured pose and joins the planned one
by a minimum-jerk blend of ``start_blend_s`` (``firmware/reference_table.py``).
"""
from __future__ import annotations

from exohil.firmware.arith.runtime import CompiledProgram
from exohil.firmware.gains import ControllerGains
from exohil.firmware.qformats import SIGNALS, FormatError
from exohil.firmware.reference_table import blend_from, midpoint_accelerations, rates, reference_table
from exohil.firmware.step_program import JOINTS, controller_program
from exohil.firmware.supervisor import SupervisorLimits
from exohil.firmware.torque_feedforward import SensorFeedForward
from exohil.model.leg_dynamics import absolute_from_joint

ANGLE, RATE, ACC, TORQUE = (SIGNALS[n] for n in ("angle", "rate", "acceleration", "torque"))
ARITH_MODES = ("float", "fixed", "c", "m4")
#: what diagnostics() reports of the program's estimates (0 for those a variant does not have)
DIAGNOSTIC_ROLES = ("theta_hat", "theta_rate_hat", "d_hat_theta", "phi_hat", "phi_rate_hat", "d_hat_phi")


class ObserverMpc:
    def __init__(self, gains: ControllerGains, nominal, reference, ts_s: float, limits_nm,
                 arith: str = "float", anti_windup: bool = True, start_blend_s: float = 0.0,
                 limits: SupervisorLimits | None = None):
        if arith not in ARITH_MODES:
            raise ValueError(f"arith: expected one of {', '.join(ARITH_MODES)}, got {arith!r}")
        self.name = gains.controller
        p = gains.params
        self.ref_ff = p.reference_feedforward
        self.program = controller_program(gains, nominal, ts_s, limits_nm, anti_windup)
        try:
            self.run = CompiledProgram(self.program, arith)
        except FormatError as err:
            raise FormatError(f"--arith {arith} refused for {gains.controller}: {err}") from None
        self.ts_s, self.horizon, self.start_blend_s = ts_s, p.horizon_np, start_blend_s
        outputs = self.program.outputs
        self._pred_index = (outputs.index(self.program.roles["pred_y_hip"]),
                            outputs.index(self.program.roles["pred_y_knee"]))
        self.plan = reference_table(reference, ts_s, p.horizon_np, p.prefilter_s)
        self._set_reference(*self.plan)
        self.uses_torque_sensor = p.torque_sensor_ff
        self.sensor = SensorFeedForward(limits or SupervisorLimits(), ts_s) if p.torque_sensor_ff else None
        self._sensor_in = ()
        self._out = self._diag = self._predicted = None

    def _reference_rows(self, theta, phi) -> list[tuple]:
        """The program's reference inputs for every k of the tables (rad)."""
        ts_s = self.ts_s
        m = self.run.to_machine
        if self.ref_ff:
            per_joint = [[(m(r[k], ANGLE), m(v[k], RATE), m(a[k], ACC)) for k in range(len(r))]
                         for r, v, a in ((theta, rates(theta, ts_s), midpoint_accelerations(theta, ts_s)),
                                         (phi, rates(phi, ts_s), midpoint_accelerations(phi, ts_s)))]
            return [h + k for h, k in zip(*per_joint)]
        n = self.horizon                                        # X_r(k+1 .. k+Np), eq. (16)
        qt, qp = [m(x, ANGLE) for x in theta], [m(x, ANGLE) for x in phi]
        return [tuple(qt[k + 1:k + 1 + n]) + tuple(qp[k + 1:k + 1 + n]) for k in range(len(theta) - n)]

    def _set_reference(self, theta, phi, changed_before: int | None = None) -> None:
        """The reference inputs from the tables (rad). ``changed_before``: the tables differ from
        the current ones only before this index (the start blend), so only the rows whose
        stencil (rate and acceleration k-1 … k+2, or the horizon) reaches it are computed again:
        the same arithmetic per row, in a cycle's time instead of the whole table's (33 ms for a
        5 000-cycle run at 1 kHz, inside cycle 0)."""
        self.r0 = (theta[0], phi[0]) if self.ref_ff else (0.0, 0.0)   # the error regulated from k = 0
        prefix = None if changed_before is None else changed_before + self.horizon + 5
        if prefix is None or prefix >= len(theta):
            self.rows = self._reference_rows(theta, phi)
            return
        self.rows[:changed_before + 1] = self._reference_rows(theta[:prefix], phi[:prefix])[:changed_before + 1]

    def reset(self, measured_joint_rad):
        theta, phi = absolute_from_joint(*measured_joint_rad)
        if self.start_blend_s > 0:
            self._set_reference(blend_from(self.plan[0], theta, self.ts_s, self.start_blend_s),
                                blend_from(self.plan[1], phi, self.ts_s, self.start_blend_s),
                                changed_before=int(round(self.start_blend_s / self.ts_s)))
        start = {}
        for j, y0, r in zip(JOINTS, (theta, phi), self.r0):
            start.update({f"{j}_z1": y0, f"{j}_y_prev": y0, f"{j}_x1_prev": y0 - r})
        self.run.set_state(start)
        if self.sensor is not None:
            self.sensor.reset()
        self._out = self._diag = self._predicted = None

    def step(self, k, measured_joint_rad, torque_sample=None):
        """Torques (N·m) for period k from the measured joint angles (rad), or, with ``None``
        (a missing sample), from the angles the last step predicted; ``torque_sample``: the
        torque sensor's reading this period (None: none), used with ``torque_sensor_ff``."""
        m = self.run.to_machine
        if measured_joint_rad is None:
            y = self._predicted
        else:
            y = (m(measured_joint_rad[0], ANGLE), m(measured_joint_rad[1], ANGLE))
        if self.sensor is not None:
            self._sensor_in = self.sensor.update(torque_sample)
            y = y + (m(self._sensor_in[0], TORQUE), m(self._sensor_in[1], TORQUE))
        out = self.run.run(y + self.rows[k])
        self._out, self._diag = out, None
        self._predicted = (out[self._pred_index[0]], out[self._pred_index[1]])
        f = self.run.from_machine
        return f(out[0], TORQUE), f(out[1], TORQUE)

    def predicted_rad(self) -> tuple[float, float] | None:
        """The joint angles (rad, hip and knee) the last step predicted for this period's sample,
        the one a missing sample is replaced by (None before the first step): the supervisor's
        innovation gate compares the sample with it."""
        if self._predicted is None:
            return None
        f = self.run.from_machine
        return f(self._predicted[0], ANGLE), f(self._predicted[1], ANGLE)

    def diagnostics(self):
        """Estimates (rad, rad/s, rad/s²), unclamped torques (N·m), whether the torque limit
        acted and, in fixed point, the total of the sticky saturation counters (computed once
        per step)."""
        if self._out is None:
            return {}
        if self._diag is None:
            values = self.run.output_values(self._out)
            d = {role: 0.0 for role in DIAGNOSTIC_ROLES}
            d.update({role: values[name] for role, name in self.program.roles.items()})
            d["hip_unclamped_nm"], d["knee_unclamped_nm"] = values["hip_cmd"], values["knee_cmd"]
            d["saturated"] = float(values["hip_out"] != values["hip_cmd"] or values["knee_out"] != values["knee_cmd"])
            if self.run.fixed:
                d["arith_saturations"] = float(self.run.total_saturations())
            if self.sensor is not None:
                s = self.sensor.status
                d["sensor_weight"], d["sensor_lost"] = s.weight, float(s.state != "active")
                d["hip_sensor_ff_nm"], d["knee_sensor_ff_nm"] = self._sensor_in
            self._diag = d
        return self._diag
