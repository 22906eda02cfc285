"""The leg as a simulated plant: fixed-step RK4 of the Lagrange equations under a zero-order-hold
motor torque, with optional viscous joint friction and the human-interaction torques.

The equations themselves are in :mod:`model.leg_dynamics`; this module only integrates them.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

from exohil.model.fields import check_ranges, param
from exohil.model.leg_dynamics import (absolute_from_joint, accelerations_of, generalized_from_motor,
                                       joint_from_absolute, leg_terms)
from exohil.model.leg_params import LegParams

HumanTorque = Callable[[float], tuple[float, float]]   # t (s) -> (τ_t, τ_s) in N·m


def _no_human(_t: float) -> tuple[float, float]:
    return 0.0, 0.0


@dataclass(frozen=True)
class FrictionParams:
    hip_nm_s_rad: float = param(0.0, doc="viscous friction of the hip joint (N·m·s/rad)", lo=0, hi=100)
    knee_nm_s_rad: float = param(0.0, doc="viscous friction of the knee joint (N·m·s/rad)", lo=0, hi=100)

    def __post_init__(self):
        check_ranges(self)


class LegPlant:
    """State x = [θ, θ̇, φ, φ̇] (rad, rad/s), absolute link angles as in eq. (1)."""

    def __init__(self, params: LegParams, friction: FrictionParams = FrictionParams(),
                 human: HumanTorque = _no_human):
        self.params = params
        self._terms = leg_terms(params)
        self.friction = friction
        self.human = human
        self.t_s = 0.0
        self.state = [0.0, 0.0, 0.0, 0.0]

    def reset(self, hip_flex_rad: float, knee_flex_rad: float, hip_rate_rad_s: float = 0.0,
              knee_rate_rad_s: float = 0.0, t_s: float = 0.0) -> None:
        theta, phi = absolute_from_joint(hip_flex_rad, knee_flex_rad)
        theta_d, phi_d = absolute_from_joint(hip_rate_rad_s, knee_rate_rad_s)
        self.state = [theta, theta_d, phi, phi_d]
        self.t_s = t_s

    def joint_angles_rad(self) -> tuple[float, float]:
        """True (hip flexion, knee flexion) in rad."""
        return joint_from_absolute(self.state[0], self.state[2])

    def _derivative(self, x: list[float], tau1: float, tau2: float, human: tuple[float, float]) -> list[float]:
        theta, theta_d, phi, phi_d = x
        # viscous friction acts on joint rates: hip q̇_h = θ̇, knee q̇_k = θ̇ − φ̇
        f_hip = -self.friction.hip_nm_s_rad * theta_d
        f_knee = -self.friction.knee_nm_s_rad * (theta_d - phi_d)
        ft1, ft2 = generalized_from_motor(f_hip, f_knee)
        acc_theta, acc_phi = accelerations_of(self._terms, theta, theta_d, phi, phi_d,
                                              tau1 + ft1, tau2 + ft2, human[0], human[1])
        return [theta_d, acc_theta, phi_d, acc_phi]

    def fall(self, dt_s: float, substeps: int) -> None:
        """Advance ``dt_s`` with no motor torque and no human torque, the clock stopped: the leg
        before the drives are enabled (the gait and its human torque start at t = 0)."""
        human, t_s = self.human, self.t_s
        self.human = _no_human
        try:
            self.step(0.0, 0.0, dt_s, substeps)
        finally:
            self.human, self.t_s = human, t_s

    def step(self, hip_motor_nm: float, knee_motor_nm: float, dt_s: float, substeps: int) -> None:
        """Advance ``dt_s`` with the motor torques held constant (ZOH), ``substeps`` RK4 steps
        (k2 and k3 share the human torque at the midpoint; a substep's end and the next one's
        start are taken apart, at times computed as before, so every number stays the same)."""
        tau1, tau2 = generalized_from_motor(hip_motor_nm, knee_motor_nm)
        h = dt_s / substeps
        x, t = self.state, self.t_s
        human = self.human
        for i in range(substeps):
            mid = human(t + h / 2)
            k1 = self._derivative(x, tau1, tau2, human(t))
            k2 = self._derivative([a + h / 2 * b for a, b in zip(x, k1)], tau1, tau2, mid)
            k3 = self._derivative([a + h / 2 * b for a, b in zip(x, k2)], tau1, tau2, mid)
            k4 = self._derivative([a + h * b for a, b in zip(x, k3)], tau1, tau2, human(t + h))
            x = [a + h / 6 * (b1 + 2 * b2 + 2 * b3 + b4) for a, b1, b2, b3, b4 in zip(x, k1, k2, k3, k4)]
            t = self.t_s + (i + 1) * h
        self.state, self.t_s = x, t
