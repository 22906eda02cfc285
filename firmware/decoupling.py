"""Decoupling by virtual control (paper eq. (1)–(3)) with the *nominal* leg model, for the
controllers outside the step program (PID, fuzzy PID) and for plotting d̂ as torques.

The statements are those of ``firmware/step_program.py`` (:func:`decouple`, :func:`recouple`),
compiled here as two small float64 programs, so eq. (1)–(3) live in one place.

The paper writes ẍ_i = γ·u^D_i + d_i (eq. (2)) with u^D = D·u and γ of eq. (1). γ depends on the
state (cos(θ − φ)), so an MPC designed on γ·u^D would need a state-dependent gain. We let the
controllers command the virtual *acceleration* v_i = γ·u^D_i (rad/s²) instead, so each joint is
ÿ_i = v_i + d_i with a constant unit input gain, and map back with eq. (3):

    u = D⁻¹·(v/γ) = M̂(q)·v,

because γ·D = M⁻¹ (the B0 of eq. (1)). With the true leg, ÿ = M⁻¹M̂·v + d: an inertia error
becomes an input-gain error (β) that the stability check sweeps.
"""
from __future__ import annotations

from functools import lru_cache

from exohil.firmware.arith.emit_python import compile_step
from exohil.firmware.arith.program import Builder
from exohil.firmware.step_program import coupling, decouple, leg_constants, recouple
from exohil.model.leg_params import LegParams


@lru_cache(maxsize=16)
def _programs(p: LegParams):
    forward = Builder("decouple")
    leg_constants(forward, p)
    for name, fmt in (("theta", "angle"), ("phi", "angle"), ("v1", "acceleration"), ("v2", "acceleration")):
        forward.input(name, fmt)
    forward.let("rel", "angle", "theta - phi")
    tau1, tau2, _ = decouple(forward, "rel", "v1", "v2")
    forward.output(tau1, tau2)
    inverse = Builder("recouple")
    leg_constants(inverse, p)
    for name, fmt in (("theta", "angle"), ("phi", "angle"), ("tau1", "torque"), ("tau2", "torque")):
        inverse.input(name, fmt)
    inverse.let("rel", "angle", "theta - phi")
    recouple(inverse, "rel", coupling(inverse, "rel"), "tau1", "tau2", "v1", "v2")
    inverse.output("v1", "v2")
    return compile_step(forward.build(), "float"), compile_step(inverse.build(), "float")


def generalized_from_virtual(p: LegParams, theta_rad: float, phi_rad: float, v1_rad_s2: float,
                             v2_rad_s2: float) -> tuple[float, float]:
    """Generalised torques (τ1, τ2) in N·m for virtual accelerations v (rad/s²): eq. (3), u = M̂·v."""
    return _programs(p)[0]([], [], (theta_rad, phi_rad, v1_rad_s2, v2_rad_s2))


def virtual_from_generalized(p: LegParams, theta_rad: float, phi_rad: float, tau1_nm: float,
                             tau2_nm: float) -> tuple[float, float]:
    """The virtual accelerations (rad/s²) a generalised torque produces: eq. (1)–(2), v = γ·D·τ."""
    return _programs(p)[1]([], [], (theta_rad, phi_rad, tau1_nm, tau2_nm))


def disturbance_torque(p: LegParams, theta_rad: float, phi_rad: float, d_theta_rad_s2: float,
                       d_phi_rad_s2: float) -> tuple[float, float]:
    """The ESO's total-disturbance estimate as generalised torques (N·m), −M̂(q)·d̂: with the
    nominal model's gravity and Coriolis fed forward, this estimates the human torques τ_t, τ_s
    of the Lagrange equations plus the model error (for plotting next to the true human torque)."""
    t1, t2 = generalized_from_virtual(p, theta_rad, phi_rad, d_theta_rad_s2, d_phi_rad_s2)
    return -t1, -t2
