"""The human model's noise filter (model/lowpass.py) against scipy's design and filter."""
import numpy as np
import pytest
from scipy import signal

from exohil.model.lowpass import butter2_lowpass, sosfilt2


@pytest.mark.parametrize("cutoff_hz, fs_hz", [(5.0, 2000.0), (12.0, 2000.0), (0.5, 1000.0), (300.0, 1000.0), (49.0, 100.0)])
def test_the_design_and_the_filter_are_scipys(cutoff_hz, fs_hz):
    sos = signal.butter(2, cutoff_hz, fs=fs_hz, output="sos")
    ours = butter2_lowpass(cutoff_hz, fs_hz)
    np.testing.assert_allclose(ours, [*sos[0, :3], *sos[0, 4:]], rtol=1e-12, atol=1e-15)
    x = np.random.default_rng(3).standard_normal((2, 5000))
    np.testing.assert_allclose(sosfilt2(ours, x), signal.sosfilt(sos, x, axis=1), rtol=1e-10, atol=1e-12)


def test_a_cut_off_outside_the_band_is_refused():
    with pytest.raises(ValueError, match="Nyquist"):
        butter2_lowpass(600.0, 1000.0)


@pytest.mark.parametrize("cutoff_hz, fs_hz, n", [(15.0, 500.0, 5000), (15.0, 100.0, 1000), (40.0, 1000.0, 3000),
                                                  (15.0, 500.0, 17)])
def test_the_ripple_filter_is_scipys_butter_and_sosfiltfilt(cutoff_hz, fs_hz, n):
    from exohil.model.lowpass import butter_highpass_sections, sosfiltfilt
    sos = signal.butter(4, cutoff_hz, "highpass", fs=fs_hz, output="sos")
    ours = butter_highpass_sections(4, cutoff_hz, fs_hz)
    ref = np.array([[*s[:3], 1.0, *s[3:]] for s in ours])
    # the same filter: the cascades' frequency responses agree (scipy orders and scales its sections its own way)
    w = np.linspace(0.01, np.pi, 200)
    np.testing.assert_allclose(np.abs(signal.sosfreqz(ref, w)[1]), np.abs(signal.sosfreqz(sos, w)[1]), rtol=1e-9, atol=1e-12)
    x = np.cumsum(np.random.default_rng(5).standard_normal(n)) + 3 * np.sin(np.arange(n) * 0.9)
    padlen = min(n - 1, 3 * (2 * len(ours) + 1))
    np.testing.assert_allclose(sosfiltfilt(ours, x, padlen), signal.sosfiltfilt(sos, x, padlen=padlen), rtol=1e-8, atol=1e-9)


def test_the_ripple_metric_is_unchanged_by_the_hand_written_filter():
    from exohil.model.metrics import high_frequency_rms_nm
    u = np.sin(np.arange(5000) * 2 * np.pi * 40 * 0.002) + 0.01 * np.random.default_rng(1).standard_normal(5000)
    sos = signal.butter(4, 15.0, "highpass", fs=500.0, output="sos")
    expected = float(np.sqrt(np.mean(signal.sosfiltfilt(sos, u - u.mean(), padlen=15) ** 2)))
    assert abs(high_frequency_rms_nm(u, 0.002) - expected) <= 1e-9 * expected
    assert abs(high_frequency_rms_nm(u, 0.002) - 1 / np.sqrt(2)) < 0.02          # a 40 Hz ripple of amplitude 1
