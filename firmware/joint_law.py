"""One joint's observer + incremental MPC on its own, for the observer and stability analyses:
the joint statements of ``firmware/step_program.py`` compiled as two calls per period.

1. :meth:`JointLaw.command` with the measurement y(k) (rad, the paper's absolute angle) and
   X_r(k+1..k+Np): the virtual acceleration v(k) (rad/s²) before limits;
2. :meth:`JointLaw.applied` with the virtual acceleration actually applied, which the
   incremental law continues from (anti-windup) and which drives the observer's prediction.
"""
from __future__ import annotations

from exohil.firmware.arith.runtime import CompiledProgram
from exohil.firmware.gains import JointGains
from exohil.firmware.mpc_params import MpcParams
from exohil.firmware.qformats import SIGNALS
from exohil.firmware.step_program import Options, carried_values, joint_programs

ANGLE, RATE, ACC = SIGNALS["angle"], SIGNALS["rate"], SIGNALS["acceleration"]


class JointLaw:
    def __init__(self, gains: JointGains, ts_s: float, params: MpcParams, arith: str = "float"):
        command, applied = joint_programs(gains, params, ts_s)
        self._command = CompiledProgram(command, arith)
        self._applied = CompiledProgram(applied, arith)
        self._applied.state = self._command.state      # one state list, two calls (updated in place)
        self.state_names = [n for n, _, _ in command.state]
        self._carry_keys = [k for k, _ in carried_values(Options.of(params, gains), keys=True)]
        self._carry = ()
        self._estimate = (0.0, 0.0, 0.0)

    def reset(self, y0: float, r0: float = 0.0) -> None:
        """Start at rest at the first measurement y0 (rad); ``r0`` (rad) is the reference at k = 0
        when the law regulates the tracking error."""
        self.set_state({"z1": y0, "y_prev": y0, "x1_prev": y0 - r0})

    def set_state(self, values: dict[str, float]) -> None:
        self._command.set_state(values)

    def state(self) -> dict[str, float]:
        return self._command.state_values()

    def estimate(self) -> tuple[float, float, float]:
        """(angle rad, rate rad/s, disturbance rad/s²) used by the last command."""
        return self._estimate

    def command(self, y: float, refs) -> float:
        m = self._command.to_machine
        return self._run_command((m(y, ANGLE),) + tuple(m(r, ANGLE) for r in refs))

    def command_tracking_error(self, y: float, r: float, r_rate: float, a_ff: float) -> float:
        m = self._command.to_machine
        return self._run_command((m(y, ANGLE), m(r, ANGLE), m(r_rate, RATE), m(a_ff, ACC)))

    def _run_command(self, inputs) -> float:
        out = self._command.run(inputs)
        values, roles = self._command.output_values(out), self._command.program.roles
        self._estimate = tuple(values[roles[r]] if r in roles else 0.0 for r in ("hat", "rate_hat", "d_hat"))
        self._carry = tuple(out[1:1 + len(self._carry_keys)])
        return values[self._command.program.outputs[0]]

    def applied(self, v_applied: float, y: float) -> None:
        m = self._applied.to_machine
        self._applied.run((m(y, ANGLE), m(v_applied, ACC)) + self._carry)

