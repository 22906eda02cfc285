import numpy as np
import pytest

from exohil.plant.human import HumanTorque, HumanTorqueParams


def sample(params, duration=6.0, period=2.0):
    h = HumanTorque(params, period, duration)
    t = np.arange(0, duration, 0.001)
    return t, np.array([h(x) for x in t])


def test_same_seed_same_torque_other_seed_other_torque():
    _, a = sample(HumanTorqueParams(seed=1))
    _, b = sample(HumanTorqueParams(seed=1))
    _, c = sample(HumanTorqueParams(seed=2))
    assert np.array_equal(a, b)
    assert not np.allclose(a, c)


def test_smooth_part_has_the_requested_peak_and_is_gait_periodic():
    t, x = sample(HumanTorqueParams(noise_std_nm=0.0, thigh_smooth_nm=4.0, shank_smooth_nm=1.5))
    assert np.max(np.abs(x[:, 0])) == pytest.approx(4.0, rel=0.01)
    assert np.max(np.abs(x[:, 1])) == pytest.approx(1.5, rel=0.01)
    assert np.allclose(x[:2000], x[2000:4000], atol=1e-9)


def test_noise_has_the_requested_standard_deviation_and_band():
    t, x = sample(HumanTorqueParams(thigh_smooth_nm=0, shank_smooth_nm=0, noise_std_nm=0.5,
                                    noise_bandwidth_hz=2.0), duration=60.0)
    assert np.std(x[:, 0]) == pytest.approx(0.5, rel=0.1)
    spectrum = np.abs(np.fft.rfft(x[:, 0])) ** 2
    f = np.fft.rfftfreq(x.shape[0], 0.001)
    assert spectrum[f > 20].sum() < 0.01 * spectrum.sum()   # band-limited


def test_scale_zero_switches_the_human_off():
    _, x = sample(HumanTorqueParams(scale=0.0, spasm_rate_hz=2.0))
    assert np.all(x == 0.0)


def test_spasms_add_pulses_of_the_requested_peak():
    params = HumanTorqueParams(thigh_smooth_nm=0, shank_smooth_nm=0, noise_std_nm=0,
                               spasm_rate_hz=1.0, spasm_thigh_nm=8.0, spasm_duration_s=0.1, seed=5)
    h = HumanTorque(params, 2.0, 20.0)
    assert h.spasm_starts_s.size > 5
    t0 = h.spasm_starts_s[0]
    assert abs(h(t0 + 0.05)[0]) >= 8.0 * 0.99
