"""The fixed-point formats of the firmware's ESO + MPC: one table, used by the code and shown in
``docs/fixed-point.md`` (generated from it, test-checked).

Signed 32-bit words with ``frac`` fraction bits (Q``frac``): LSB = 2^−frac, range
[−2^(31−frac), 2^(31−frac) − LSB]. Ranges follow ``docs/sources.md, "Fixed point on a microcontroller"``: one
global Q cannot hold ω_o³·Ts and keep angle resolution, so every signal and constant has its
own. Constant ranges cover every design of the tuning grid (ω_o up to 108 rad/s, q from 1e-5)
with headroom; a design outside them is refused when its gains are generated.
"""
from __future__ import annotations

import math
from dataclasses import dataclass


class FormatError(ValueError):
    """A value that does not fit its fixed-point format (one line)."""


@dataclass(frozen=True)
class QFormat:
    name: str
    unit: str
    frac: int
    why: str
    word: int = 32

    @property
    def lsb(self) -> float:
        return 2.0 ** -self.frac

    @property
    def max_value(self) -> float:
        return 2.0 ** (self.word - 1 - self.frac) - self.lsb

    @property
    def min_value(self) -> float:
        return -(2.0 ** (self.word - 1 - self.frac))

    def to_int(self, value: float) -> int:
        """Round to nearest (ties away from zero); refuse a value outside the range."""
        if not self.min_value <= value <= self.max_value:
            raise FormatError(f"{self.name} = {value:.6g} {self.unit}: does not fit Q{self.frac} "
                              f"(range [{self.min_value:g}, {self.max_value:g}])")
        return int(math.copysign(math.floor(abs(value) * 2 ** self.frac + 0.5), value))

    def to_float(self, raw: int) -> float:
        return raw * self.lsb


SIGNALS = {f.name: f for f in (
    QFormat("angle", "rad", 28, "joint angles, references, innovations, Δx1: ±8 rad covers the joint range"),
    QFormat("rate", "rad/s", 23, "estimated rates, Δx2: ±256 rad/s, far above the gait's ≈ 6 rad/s"),
    QFormat("acceleration", "rad/s^2", 18, "disturbance estimate d̂, virtual control v, u, Δu, a_ff: ±8192 "
                                          "covers the observer's start-up peaking"),
    QFormat("torque", "N·m", 24, "motor and generalised torques, gravity/Coriolis terms: ±128 N·m over the "
                                 "±50 / ±25 N·m limits"),
    QFormat("trig", "-", 30, "sin and cos from the lookup table: ±2 holds ±1 exactly"),
    QFormat("rate_sq", "rad^2/s^2", 16, "squared rates of the Coriolis terms: ±32 768, rates up to 181 rad/s"),
    QFormat("coupling", "kg·m^2", 29, "b·cos(θ−φ), b·sin(θ−φ) of the nominal mass matrix: ±4 kg·m²"),
    QFormat("inv_det", "1/(kg·m^2)^2", 27, "1/det M̂ = −γ of eq. (1), from its lookup table: 2.1–6.5 on the "
                                            "nominal leg; ±16"),
    QFormat("scale", "-", 30, "the common factor in [0, 1] of a direction-preserving torque saturation"),
    QFormat("adjugate_torque", "kg·m^2·N·m", 20, "adj(M̂)·τ of the anti-windup inverse: ±2048"),
)}

CONSTANTS = {f.name: f for f in (
    QFormat("phi", "-", 30, "observer transition Ã_e entries: 1, Ts, Ts²/2 (exactly 1.0 needs ±2)"),
    QFormat("gamma", "rad/s^2 per input", 31, "observer input B̃_e: Ts²/2·b0, Ts·b0 (b0 ≤ 10)"),
    QFormat("l1", "-", 29, "observer gain on the angle: ≤ 3.2 on the tuning grid"),
    QFormat("l2", "1/s", 22, "observer gain on the rate: ≤ 350 1/s on the tuning grid"),
    QFormat("l3", "1/s^2", 17, "observer gain on d̂: ≤ 12 600 1/s² (ω_o³·Ts at 108 rad/s)"),
    QFormat("k_ref", "1/s^2", 19, "K_mpc on the reference: ≤ 3 640 1/s²"),
    QFormat("k_x1", "1/s^2", 16, "K_mpc·H_x on Δx1: ≤ 16 950 1/s²"),
    QFormat("k_x2", "1/s", 22, "K_mpc·H_x on Δx2: ≤ 270 1/s"),
    QFormat("k_y", "1/s^2", 18, "K_mpc·H_I on y: ≤ 7 030 1/s²"),
    QFormat("k_d", "-", 30, "K_mpc·H_d on Δd̂: ≤ 1"),
    QFormat("k_u", "-", 28, "K_mpc·H_x on Δu(k−1) of a delay-aware design: ±8"),
    QFormat("leg_inertia", "kg·m^2", 29, "a, b, c of the nominal mass matrix: ±4 kg·m² (Table 1 leg: 1.40, 0.56, 0.34)"),
    QFormat("gravity_moment", "N·m", 24, "(m1 l_c1 + m2 l1)·g and m2 l_c2·g: ±128 N·m (Table 1 leg: 35.8, 14.0)"),
    QFormat("inv_b0", "-", 27, "1/b0 of the design input gain: ±16 (b0 ≥ 0.1)"),
    QFormat("inv_ts", "1/s", 22, "1/Ts of the finite-difference rate: ±512 (Ts ≥ 2 ms)"),
    QFormat("torque_limit", "N·m", 24, "torque limits and the rate limit per period: ±128 N·m"),
)}

#: the accumulation rule of every statement of the fixed-point program (``firmware/arith/``):
#: products exact in int64 (int32 × int32 < 2^62); a single term is rounded straight to the
#: target; in a sum where a term has more fraction bits than the target, every term is rounded to the target's format plus this many guard bits, the terms are
#: summed in int64 and the sum is rounded to the target and saturated to int32
GUARD_BITS = 8


def lookup(name: str) -> QFormat:
    """The format ``name`` from either table; a one-line error for an unknown name."""
    fmt = SIGNALS.get(name) or CONSTANTS.get(name)
    if fmt is None:
        raise FormatError(f"unknown Q format {name!r}: expected one of {', '.join([*SIGNALS, *CONSTANTS])}")
    return fmt
