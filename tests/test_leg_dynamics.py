import math

import numpy as np
import pytest

from exohil.model import leg_dynamics as ld
from exohil.model.leg_params import LegParams
from exohil.plant.leg import FrictionParams, LegPlant

P = LegParams()


def free_swing(dt_s, substeps, duration_s=2.0, start=(0.6, 0.0)):
    plant = LegPlant(P)
    plant.reset(*start)
    states = []
    for _ in range(int(round(duration_s / dt_s))):
        plant.step(0.0, 0.0, dt_s, substeps)
        states.append(list(plant.state))
    return np.array(states)


def test_energy_is_conserved_in_a_free_swing():
    plant = LegPlant(P)
    plant.reset(0.8, 0.5)   # 46° hip, 29° knee: a large, chaotic-ish swing
    e0 = ld.energy_j(P, *plant.state)
    drift = 0.0
    for _ in range(500):  # 5 s
        plant.step(0.0, 0.0, 0.01, 10)
        drift = max(drift, abs(ld.energy_j(P, *plant.state) - e0))
    assert drift < 1e-6 * abs(e0), f"energy drifted by {drift} J of {e0} J"


def linearised_eigenvalues(friction):
    plant = LegPlant(P, friction)
    x0, h = [0.0, 0.0, 0.0, 0.0], 1e-6
    jac = np.zeros((4, 4))
    for i in range(4):
        xp = list(x0); xp[i] += h
        xm = list(x0); xm[i] -= h
        jac[:, i] = (np.array(plant._derivative(xp, 0.0, 0.0, (0.0, 0.0)))
                     - np.array(plant._derivative(xm, 0.0, 0.0, (0.0, 0.0)))) / (2 * h)
    return np.linalg.eigvals(jac)


def test_hanging_equilibrium_is_stable():
    # without friction: a centre (two undamped pendulum modes); with friction: asymptotically stable
    undamped = linearised_eigenvalues(FrictionParams())
    assert np.max(np.abs(undamped.real)) < 1e-6 and np.min(np.abs(undamped.imag)) > 1.0
    damped = linearised_eigenvalues(FrictionParams(hip_nm_s_rad=2.0, knee_nm_s_rad=2.0))
    assert np.max(damped.real) < 0

    plant = LegPlant(P, FrictionParams(hip_nm_s_rad=2.0, knee_nm_s_rad=2.0))
    plant.reset(0.05, 0.05)
    peak = 0.0
    for _ in range(1000):  # 10 s
        plant.step(0.0, 0.0, 0.01, 10)
        peak = max(peak, max(abs(v) for v in plant.joint_angles_rad()))
    assert peak < 0.2                                   # never leaves the neighbourhood
    assert max(abs(v) for v in plant.joint_angles_rad()) < 0.005   # and friction brings it back


def test_mass_matrix_is_symmetric_positive_definite_over_the_joint_range():
    for hip in np.radians(np.linspace(-30, 120, 31)):
        for knee in np.radians(np.linspace(0, 120, 25)):
            theta, phi = ld.absolute_from_joint(hip, knee)
            m11, m12, m22 = ld.mass_matrix(P, theta, phi)
            eig = np.linalg.eigvalsh(np.array([[m11, m12], [m12, m22]]))
            assert eig.min() > 0, (hip, knee, eig)


def test_halving_the_rk4_step_changes_the_trajectory_by_less_than_1e_8_rad():
    coarse = free_swing(0.01, 10)   # 1 ms
    fine = free_swing(0.01, 20)     # 0.5 ms
    diff = np.max(np.abs(coarse[:, [0, 2]] - fine[:, [0, 2]]))
    assert diff < 1e-8, diff


def test_forward_and_inverse_dynamics_agree():
    rng = np.random.default_rng(0)
    for _ in range(50):
        th, thd, ph, phd, a1, a2 = rng.uniform(-1.5, 1.5, 6)
        tau = ld.inverse_dynamics(P, th, thd, ph, phd, a1, a2)
        acc = ld.accelerations(P, th, thd, ph, phd, *tau)
        assert acc == pytest.approx((a1, a2), abs=1e-9)


def test_motor_torque_map_is_the_virtual_work_of_the_two_motors():
    rng = np.random.default_rng(1)
    th_hip, t_knee, dq_h, dq_k = rng.normal(size=4)
    tau1, tau2 = ld.generalized_from_motor(th_hip, t_knee)
    dtheta, dphi = ld.absolute_from_joint(dq_h, dq_k)
    assert tau1 * dtheta + tau2 * dphi == pytest.approx(th_hip * dq_h + t_knee * dq_k)
    assert ld.motor_from_generalized(tau1, tau2) == pytest.approx((th_hip, t_knee))


def test_gravity_pulls_a_raised_thigh_back():
    theta, phi = ld.absolute_from_joint(math.radians(30), 0.0)
    acc = ld.accelerations(P, theta, 0.0, phi, 0.0, 0.0, 0.0)
    assert acc[0] < 0
