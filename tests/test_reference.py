import math

import numpy as np
import pytest

from exohil.model.reference import GaitParams, GaitReference, StepParams, StepReference, load_normal_gait_deg


@pytest.fixture(params=[1.0, 2.0, 3.3])
def gait(request):
    return GaitReference(GaitParams(period_s=request.param))


def test_gait_is_periodic(gait):
    T = gait.params.period_s
    for t in np.linspace(0, T, 17):
        a, b = gait.sample(t), gait.sample(t + 3 * T)
        for x, y in zip(a, b):
            assert x == pytest.approx(y, abs=1e-9)


def test_gait_derivatives_match_finite_differences(gait):
    h = 1e-5
    for t in np.linspace(0, gait.params.period_s, 23):
        q_m, qd_m, _ = gait.sample(t - h)
        q_p, qd_p, _ = gait.sample(t + h)
        _, qd, qdd = gait.sample(t)
        for j in range(2):
            assert qd[j] == pytest.approx((q_p[j] - q_m[j]) / (2 * h), rel=1e-5, abs=1e-6)
            assert qdd[j] == pytest.approx((qd_p[j] - qd_m[j]) / (2 * h), rel=1e-5, abs=1e-5)


def test_gait_fit_follows_the_normative_table():
    frac, hip, knee = load_normal_gait_deg()
    ref = GaitReference(GaitParams(period_s=2.0))
    got = np.array([np.degrees(ref.sample(f * 2.0)[0]) for f in frac])
    assert np.max(np.abs(got[:, 0] - hip)) < 0.5
    assert np.max(np.abs(got[:, 1] - knee)) < 1.0
    assert got[:, 1].max() > 55  # the knee's swing peak is kept


def test_step_reference_is_the_fig4_step():
    ref = StepReference(StepParams())
    assert math.degrees(ref.sample(0.49)[0][0]) == pytest.approx(5.0)
    assert math.degrees(ref.sample(0.5)[0][0]) == pytest.approx(37.0)


def test_step_time_after_the_end_is_refused():
    with pytest.raises(ValueError, match="step_time_s"):
        StepParams(step_time_s=5.0, duration_s=3.0)
