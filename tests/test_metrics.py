import math

import numpy as np
import pytest

from exohil.model.metrics import run_metrics, torque_metrics, tracking_metrics_deg


def test_tracking_metrics_match_hand_computed_values():
    e_deg = np.array([1.0, -3.0, 2.0, 0.0])
    m = tracking_metrics_deg(np.radians(e_deg))
    # |e| = 1, 3, 2, 0: max 3, mean 1.5, var = (0.25 + 2.25 + 0.25 + 2.25) / 4 = 1.25
    assert m["Me_deg"] == pytest.approx(3.0)
    assert m["mu_deg"] == pytest.approx(1.5)
    assert m["sigma_deg"] == pytest.approx(math.sqrt(1.25))
    assert m["rms_deg"] == pytest.approx(math.sqrt(14 / 4))


def test_torque_metrics_count_cycles_at_the_limit_and_total_variation():
    m = torque_metrics(np.array([0.0, 50.0, -50.0, 10.0]), 50.0)
    assert m["at_limit_pct"] == pytest.approx(50.0)
    assert m["total_variation_nm"] == pytest.approx(50 + 100 + 60)
    assert m["max_abs_nm"] == pytest.approx(50.0)


def test_run_metrics_skips_samples_per_joint():
    err = np.radians(np.array([[10.0, 0.0], [1.0, 2.0], [1.0, 2.0]]))
    m = run_metrics(err, np.zeros((3, 2)), (50, 25), skip_samples=1)
    assert m["hip"]["Me_deg"] == pytest.approx(1.0)
    assert m["knee"]["mu_deg"] == pytest.approx(2.0)


def test_empty_error_is_refused():
    with pytest.raises(ValueError, match="at least one"):
        tracking_metrics_deg(np.array([]))
