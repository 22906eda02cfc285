"""The paper's two-link swing-leg dynamics (section "Dynamic models", Lagrange equations).

This module is the one place where the paper's Lagrange equations live; the plant integrates
them with the *true* parameters and the firmware evaluates them with the *nominal* ones.

Coordinates (see ``docs/model.md``): the paper's equations couple the links through
cos(θ − φ), which makes them a double pendulum in *absolute* link angles:

* θ (``theta_rad``): thigh angle from the downward vertical, positive forward (flexion);
* φ (``phi_rad``): shank angle from the downward vertical, positive forward.

The joint angles that encoders and the gait data measure are hip flexion q_h = θ (pelvis fixed)
and knee flexion q_k = θ − φ (0 = straight leg, positive = shank folded back).

The paper's τ1, τ2 are the generalised forces conjugate to θ and φ. A hip motor between pelvis
and thigh (T_h, positive in flexion) and a knee motor between thigh and shank (T_k, positive in
knee flexion) do the virtual work T_h·δq_h + T_k·δq_k = (T_h + T_k)·δθ − T_k·δφ, so
τ1 = T_h + T_k and τ2 = −T_k.

All functions work on Python floats (the firmware calls them every 10 ms; numpy on 2-element
arrays costs more than the arithmetic).
"""
from __future__ import annotations

import math
from typing import NamedTuple

from exohil.model.leg_params import LegParams


def inertia_terms(p: LegParams) -> tuple[float, float, float]:
    """Constant parts of the mass matrix: a = m1 l_c1² + m2 l1² + J1, b = m2 l1 l_c2,
    c = m2 l_c2² + J2 (kg·m²), as in the Lagrange equations."""
    a = p.thigh_mass_kg * p.thigh_com_m ** 2 + p.shank_mass_kg * p.thigh_length_m ** 2 + p.thigh_inertia_kg_m2
    b = p.shank_mass_kg * p.thigh_length_m * p.shank_com_m
    c = p.shank_mass_kg * p.shank_com_m ** 2 + p.shank_inertia_kg_m2
    return a, b, c


def gravity_terms(p: LegParams) -> tuple[float, float]:
    """Gravity moment amplitudes (N·m): (m1 l_c1 + m2 l1)·g and m2 l_c2·g."""
    g = p.gravity_m_s2
    return ((p.thigh_mass_kg * p.thigh_com_m + p.shank_mass_kg * p.thigh_length_m) * g,
            p.shank_mass_kg * p.shank_com_m * g)


class LegTerms(NamedTuple):
    """The constants of the Lagrange equations for one leg: a, b, c (kg·m²) and the gravity
    moments g1, g2 (N·m), computed once (:func:`leg_terms`) for the inner loops."""
    a: float
    b: float
    c: float
    g1: float
    g2: float


def leg_terms(p: LegParams) -> LegTerms:
    return LegTerms(*inertia_terms(p), *gravity_terms(p))


def mass_matrix(p: LegParams, theta_rad: float, phi_rad: float) -> tuple[float, float, float]:
    """Mass matrix entries (m11, m12, m22) in kg·m² (Lagrange equations; M of eq. (1))."""
    return mass_matrix_of(leg_terms(p), theta_rad, phi_rad)


def mass_matrix_of(t: LegTerms, theta_rad: float, phi_rad: float) -> tuple[float, float, float]:
    """:func:`mass_matrix` from precomputed :class:`LegTerms`."""
    return t.a, t.b * math.cos(theta_rad - phi_rad), t.c


def bias_torques(p: LegParams, theta_rad: float, theta_rate_rad_s: float,
                 phi_rad: float, phi_rate_rad_s: float) -> tuple[float, float]:
    """Coriolis/centrifugal plus gravity generalised torques (h1, h2) in N·m (Lagrange equations)."""
    return bias_torques_of(leg_terms(p), theta_rad, theta_rate_rad_s, phi_rad, phi_rate_rad_s)


def bias_torques_of(t: LegTerms, theta_rad: float, theta_rate_rad_s: float,
                    phi_rad: float, phi_rate_rad_s: float) -> tuple[float, float]:
    """:func:`bias_torques` from precomputed :class:`LegTerms`."""
    s = math.sin(theta_rad - phi_rad)
    h1 = t.b * s * phi_rate_rad_s ** 2 + t.g1 * math.sin(theta_rad)
    h2 = -t.b * s * theta_rate_rad_s ** 2 + t.g2 * math.sin(phi_rad)
    return h1, h2


def solve_mass(m11: float, m12: float, m22: float, r1: float, r2: float) -> tuple[float, float]:
    """Solve M·x = r for the 2x2 symmetric mass matrix (Cramer's rule)."""
    det = m11 * m22 - m12 * m12
    return (m22 * r1 - m12 * r2) / det, (m11 * r2 - m12 * r1) / det


def accelerations(p: LegParams, theta_rad: float, theta_rate_rad_s: float, phi_rad: float,
                  phi_rate_rad_s: float, tau1_nm: float, tau2_nm: float,
                  tau_thigh_nm: float = 0.0, tau_shank_nm: float = 0.0) -> tuple[float, float]:
    """Absolute angular accelerations (θ̈, φ̈) in rad/s² from the Lagrange equations:

    τ1 = M11 θ̈ + M12 φ̈ + h1 + τ_t,   τ2 = M12 θ̈ + M22 φ̈ + h2 + τ_s

    with τ_t, τ_s the human-interaction torques on thigh and shank (the paper's sign).
    """
    return accelerations_of(leg_terms(p), theta_rad, theta_rate_rad_s, phi_rad, phi_rate_rad_s, tau1_nm, tau2_nm,
                            tau_thigh_nm, tau_shank_nm)


def accelerations_of(t: LegTerms, theta_rad: float, theta_rate_rad_s: float, phi_rad: float,
                     phi_rate_rad_s: float, tau1_nm: float, tau2_nm: float,
                     tau_thigh_nm: float = 0.0, tau_shank_nm: float = 0.0) -> tuple[float, float]:
    """:func:`accelerations` from precomputed :class:`LegTerms` (the plant's inner loop)."""
    m11, m12, m22 = mass_matrix_of(t, theta_rad, phi_rad)
    h1, h2 = bias_torques_of(t, theta_rad, theta_rate_rad_s, phi_rad, phi_rate_rad_s)
    return solve_mass(m11, m12, m22, tau1_nm - h1 - tau_thigh_nm, tau2_nm - h2 - tau_shank_nm)


def inverse_dynamics(p: LegParams, theta_rad: float, theta_rate_rad_s: float, phi_rad: float,
                     phi_rate_rad_s: float, theta_acc_rad_s2: float,
                     phi_acc_rad_s2: float) -> tuple[float, float]:
    """Generalised torques (τ1, τ2) in N·m that produce the given accelerations, no human torque."""
    m11, m12, m22 = mass_matrix(p, theta_rad, phi_rad)
    h1, h2 = bias_torques(p, theta_rad, theta_rate_rad_s, phi_rad, phi_rate_rad_s)
    return (m11 * theta_acc_rad_s2 + m12 * phi_acc_rad_s2 + h1,
            m12 * theta_acc_rad_s2 + m22 * phi_acc_rad_s2 + h2)


def energy_j(p: LegParams, theta_rad: float, theta_rate_rad_s: float, phi_rad: float,
             phi_rate_rad_s: float) -> float:
    """Total mechanical energy (J), zero potential at the pivot height: T + V."""
    m11, m12, m22 = mass_matrix(p, theta_rad, phi_rad)
    g1, g2 = gravity_terms(p)
    kinetic = 0.5 * (m11 * theta_rate_rad_s ** 2 + 2 * m12 * theta_rate_rad_s * phi_rate_rad_s
                     + m22 * phi_rate_rad_s ** 2)
    potential = -g1 * math.cos(theta_rad) - g2 * math.cos(phi_rad)
    return kinetic + potential


# --- coordinate and torque maps (docs/model.md) ------------------------------------------

def absolute_from_joint(hip_flex_rad: float, knee_flex_rad: float) -> tuple[float, float]:
    """(θ, φ) from hip flexion and knee flexion: θ = q_h, φ = q_h − q_k."""
    return hip_flex_rad, hip_flex_rad - knee_flex_rad


def joint_from_absolute(theta_rad: float, phi_rad: float) -> tuple[float, float]:
    """(hip flexion, knee flexion) from (θ, φ): q_h = θ, q_k = θ − φ."""
    return theta_rad, theta_rad - phi_rad


def generalized_from_motor(hip_motor_nm: float, knee_motor_nm: float) -> tuple[float, float]:
    """The paper's (τ1, τ2) from the motor torques: τ1 = T_h + T_k, τ2 = −T_k."""
    return hip_motor_nm + knee_motor_nm, -knee_motor_nm


def motor_from_generalized(tau1_nm: float, tau2_nm: float) -> tuple[float, float]:
    """Motor torques (T_h, T_k) from the paper's (τ1, τ2): T_h = τ1 + τ2, T_k = −τ2."""
    return tau1_nm + tau2_nm, -tau2_nm
