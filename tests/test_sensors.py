import math

import numpy as np
import pytest

from exohil.plant.sensors import Encoders, SensorParams


def test_quantisation_error_is_below_one_count():
    enc = Encoders(SensorParams(encoder_counts_per_rev=2 ** 12))
    for angle in np.linspace(-1.0, 2.0, 101):
        measured = enc.angles_from_counts(*enc.counts(angle, angle))
        assert 0.0 <= angle - measured[0] < enc.rad_per_count


def test_counts_are_the_akd_default_resolution():
    enc = Encoders(SensorParams())
    assert enc.counts(2 * math.pi, math.pi) == (2 ** 20, 2 ** 19)


def test_noise_is_seeded_and_of_the_requested_size():
    def draws(seed):
        enc = Encoders(SensorParams(noise_std_deg=0.1, noise_seed=seed))
        return np.degrees([enc.angles_from_counts(*enc.counts(0.3, 0.3))[0] - 0.3 for _ in range(2000)])
    a, b = draws(1), draws(1)
    assert np.array_equal(a, b)
    assert np.std(a) == pytest.approx(0.1, rel=0.1)
