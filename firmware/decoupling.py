"""Decoupling by virtual control (paper eq. (1)–(3)), evaluated with the *nominal* leg model.

The paper writes ẍ_i = γ·u^D_i + d_i (eq. (2)) with u^D = D·u and γ of eq. (1). γ depends on the
state (cos(θ − φ)), so an MPC designed on γ·u^D would need a state-dependent gain. We let the
MPC command the virtual *acceleration* v_i = γ·u^D_i (rad/s²) instead, so each joint is
ÿ_i = v_i + d_i with a constant unit input gain, and map back with eq. (3):

    u = D⁻¹·u^D = D⁻¹·(v/γ) = M̂(q)·v,

because γ·D = M⁻¹ (the B0 of eq. (1)). With the true leg, ÿ = M⁻¹M̂·v + d: an inertia error
becomes an input-gain error (β) that the stability check sweeps.
"""
from __future__ import annotations

from model.leg_dynamics import inertia_terms, mass_matrix, solve_mass
from model.leg_params import LegParams
import math


def gamma(p: LegParams, theta_rad: float, phi_rad: float) -> float:
    """γ of eq. (1), 1/(kg·m²)²·kg·m² = 1/(b² cos²(θ−φ) − a c)."""
    a, b, c = inertia_terms(p)
    cos = math.cos(theta_rad - phi_rad)
    return 1.0 / (b * b * cos * cos - a * c)     # eq. (1)


def decoupling_matrix(p: LegParams, theta_rad: float, phi_rad: float) -> tuple[tuple[float, float], tuple[float, float]]:
    """D of eq. (2): u^D = D·u."""
    a, b, c = inertia_terms(p)
    m12 = b * math.cos(theta_rad - phi_rad)
    return (-c, m12), (m12, -a)                  # eq. (2)


def generalized_from_virtual(p: LegParams, theta_rad: float, phi_rad: float, v1_rad_s2: float,
                             v2_rad_s2: float) -> tuple[float, float]:
    """Generalised torques (τ1, τ2) in N·m for virtual accelerations v (rad/s²): eq. (3), u = M̂·v."""
    m11, m12, m22 = mass_matrix(p, theta_rad, phi_rad)
    return m11 * v1_rad_s2 + m12 * v2_rad_s2, m12 * v1_rad_s2 + m22 * v2_rad_s2   # eq. (3)


def virtual_from_generalized(p: LegParams, theta_rad: float, phi_rad: float, tau1_nm: float,
                             tau2_nm: float) -> tuple[float, float]:
    """Inverse of :func:`generalized_from_virtual`: the virtual accelerations a torque produces."""
    m11, m12, m22 = mass_matrix(p, theta_rad, phi_rad)
    return solve_mass(m11, m12, m22, tau1_nm, tau2_nm)


def disturbance_torque(p: LegParams, theta_rad: float, phi_rad: float, d_theta_rad_s2: float,
                       d_phi_rad_s2: float) -> tuple[float, float]:
    """The ESO's total-disturbance estimate as generalised torques (N·m), −M̂(q)·d̂: with the
    nominal model's gravity and Coriolis fed forward, this estimates the human torques τ_t, τ_s
    of the Lagrange equations plus the model error (for plotting next to the true human torque)."""
    t1, t2 = generalized_from_virtual(p, theta_rad, phi_rad, d_theta_rad_s2, d_phi_rad_s2)
    return -t1, -t2
