"""The decoupling statements (eq. (1)-(3) in firmware/step_program.py) against the mass matrix
of model/leg_dynamics.py."""
import numpy as np
import pytest

from exohil.firmware.decoupling import generalized_from_virtual, virtual_from_generalized
from exohil.model.leg_dynamics import mass_matrix
from exohil.model.leg_params import LegParams

P = LegParams()
POSTURES = [(0.0, 0.0), (0.6, -0.4), (-0.3, 1.1), (0.2, -1.9)]


def m_of(theta, phi):
    m11, m12, m22 = mass_matrix(P, theta, phi)
    return np.array([[m11, m12], [m12, m22]])


@pytest.mark.parametrize("theta, phi", POSTURES)
def test_eq3_is_the_nominal_mass_matrix_times_v(theta, phi):
    v = np.array([3.0, -7.0])
    assert generalized_from_virtual(P, theta, phi, *v) == pytest.approx(m_of(theta, phi) @ v, rel=1e-12)


@pytest.mark.parametrize("theta, phi", POSTURES)
def test_gamma_times_d_is_the_inverse_mass_matrix(theta, phi):
    # eq. (1)'s B0 = γ·D must be M⁻¹: the anti-windup's way back from torques rests on it
    tau = np.array([12.0, -4.0])
    assert virtual_from_generalized(P, theta, phi, *tau) == pytest.approx(np.linalg.solve(m_of(theta, phi), tau),
                                                                           rel=1e-12)
