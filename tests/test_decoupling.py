import numpy as np
import pytest

from firmware.decoupling import decoupling_matrix, gamma, generalized_from_virtual, virtual_from_generalized
from model.leg_dynamics import mass_matrix
from model.leg_params import LegParams

P = LegParams()


@pytest.mark.parametrize("theta, phi", [(0.0, 0.0), (0.6, -0.4), (-0.3, 1.1)])
def test_gamma_times_d_is_the_inverse_mass_matrix(theta, phi):
    # eq. (1)'s B0 = γ·D must be M⁻¹: the decoupling of eq. (2)-(3) rests on it
    m11, m12, m22 = mass_matrix(P, theta, phi)
    m = np.array([[m11, m12], [m12, m22]])
    assert gamma(P, theta, phi) * np.array(decoupling_matrix(P, theta, phi)) == pytest.approx(np.linalg.inv(m))


def test_virtual_control_round_trip():
    tau = generalized_from_virtual(P, 0.4, -0.2, 3.0, -7.0)
    assert virtual_from_generalized(P, 0.4, -0.2, *tau) == pytest.approx((3.0, -7.0))
