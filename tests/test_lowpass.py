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
