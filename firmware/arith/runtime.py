"""Running a compiled program: values in and out of its arithmetic, state and counters.

In ``float`` mode values pass through as floats. In ``fixed`` mode a value enters its Q format
rounded to nearest and saturated to int32 (the boundary of the firmware: encoder angles and
table entries become Q words), and leaves it as raw · LSB. ``c`` has the boundary of ``fixed``
and runs the generated C step instead of the Python integer model (``native.py``: compiled with
the host's compiler, cached, loaded with ctypes; its state and counters are ctypes arrays the
C updates in place). ``m4`` runs that C built for Cortex-M4 on an emulated one, over its serial
link (``cortex_m4.py``): the state lives on the target, the counters come back when they move.
"""
from __future__ import annotations

from exohil.firmware.arith.emit_python import compile_step
from exohil.firmware.arith.program import INT32_MAX, INT32_MIN, Program
from exohil.firmware.qformats import QFormat


class CompiledProgram:
    def __init__(self, program: Program, arith: str):
        self.program, self.arith = program, arith
        self.fixed = arith in ("fixed", "c", "m4")    # integer words at the boundary
        self.counter_names = program.counters()
        self.native = None                            # the C step's build (arith "c", "m4")
        self.target = None                            # the emulated Cortex-M4 (arith "m4")
        if arith == "c":
            from exohil.firmware.arith.native import cached_step
            self.step = cached_step(program)
            self.native = self.step.build
            self.state, self.counters = self.step.new_state(), self.step.new_counters()
        elif arith == "m4":                           # the state on the emulated target (cortex_m4.py)
            from exohil.firmware.arith.cortex_m4 import M4Step
            self.step = self.target = M4Step(program)
            self.native = self.step.build
            self.state, self.counters = [0] * len(program.state), [0] * len(self.counter_names)
        else:
            self.step = compile_step(program, arith)
            self.state = [0.0] * len(program.state)
            self.counters = [0] * len(self.counter_names)
        self.boundary_saturations = 0         # inputs outside their format, saturated on the way in
        fmts = program.formats()
        self._output_lsb = [fmts[n].lsb if self.fixed else 1.0 for n in program.outputs]

    def to_machine(self, value: float, fmt: QFormat):
        if not self.fixed:
            return value
        raw = round(value * (1 << fmt.frac))
        if not INT32_MIN <= raw <= INT32_MAX:
            self.boundary_saturations += 1
            raw = INT32_MAX if raw > INT32_MAX else INT32_MIN
        return raw

    def from_machine(self, raw, fmt: QFormat) -> float:
        return raw * fmt.lsb if self.fixed else raw

    def set_state(self, values: dict[str, float]) -> None:
        """Every state variable from ``values`` (missing ones 0), converted, in place (the list
        may be shared); counters cleared."""
        self.state[:] = [self.to_machine(values.get(n, 0.0), f) for n, f, _ in self.program.state]
        self.counters[:] = [0] * len(self.counter_names)
        if self.target is not None:
            self.target.load_state(self.state)          # the target's own state, its counters cleared

    def state_values(self) -> dict[str, float]:
        return {n: self.from_machine(v, f) for (n, f, _), v in zip(self.program.state, self.state)}

    def run(self, inputs: tuple) -> tuple:
        return self.step(self.state, self.counters, inputs)

    def output_values(self, outputs: tuple) -> dict[str, float]:
        """The outputs of a step by name, in their units."""
        return {n: raw * lsb for n, raw, lsb in zip(self.program.outputs, outputs, self._output_lsb)}

    def saturations(self) -> dict[str, int]:
        """Sticky saturation counts by signal (non-zero only), inputs included."""
        out = {n: c for n, c in zip(self.counter_names, self.counters) if c}
        if self.boundary_saturations:
            out["inputs"] = self.boundary_saturations
        return out

    def total_saturations(self) -> int:
        return sum(self.counters) + self.boundary_saturations

    def counter_table(self) -> list[str]:
        """Names of the counters in index order (DIAG_Arith's DiagArithFirst indexes it); the
        last, "inputs", counts saturations at the boundary (inputs outside their format)."""
        return [*self.counter_names, "inputs"]

    def first_saturated(self) -> int | None:
        """Index into :meth:`counter_table` of the first counter in program order that is
        non-zero, or None."""
        counts = [*self.counters, self.boundary_saturations]
        return next((i for i, c in enumerate(counts) if c), None)
