import math

import numpy as np
import pytest

from exohil.model.metrics import classify_run, run_metrics, startup_samples, torque_metrics, tracking_metrics_deg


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


TS = 0.01


def verdict_of(error_deg: np.ndarray, torque_nm: np.ndarray, startup: int = 0) -> str:
    e = np.radians(np.column_stack([error_deg, np.zeros_like(error_deg)]))
    u = np.column_stack([torque_nm, np.zeros_like(torque_nm)])
    return classify_run(run_metrics(e, u, (50.0, 25.0), ts_s=TS, startup=startup))


def test_a_loss_of_the_reference_that_recovers_is_a_transient_and_one_that_does_not_diverged():
    n = 500                                            # 5 s; the verdict's final window is the last 1 s
    error = np.full(n, 0.5)
    error[100:130] = 25.0                              # 0.3 s beyond 20° at t = 1 s, then back
    assert verdict_of(error, np.zeros(n)) == "transient"
    error[-50:] = 25.0                                 # beyond 20° in the last second
    assert verdict_of(error, np.zeros(n)) == "diverged"
    assert verdict_of(np.full(n, 0.5), np.zeros(n)) == "ok"
    nan = np.full(n, 0.5)
    nan[300:] = np.nan
    assert verdict_of(nan, np.zeros(n)) == "diverged"


def test_saturation_at_the_end_diverges_and_early_saturation_is_a_transient():
    n = 500
    torque = np.zeros(n)
    torque[:150] = 50.0                                # 30 % of the cycles at the hip limit, early
    assert verdict_of(np.full(n, 0.5), torque) == "transient"
    torque[:] = 0.0
    torque[-30:] = 50.0                                # 30 % of the last second at the limit
    assert verdict_of(np.full(n, 0.5), torque) == "diverged"


def test_chattering_is_measured_after_the_start_up_transient():
    n = 500
    t = np.arange(n) * TS
    torque = 5.0 * np.sin(2 * np.pi * 0.5 * t)         # the gait band
    torque[:50] += 10.0 * (-1.0) ** np.arange(50)      # 50 Hz ringing in the first 0.5 s only
    start = startup_samples(0.0, TS)
    assert start == 50
    assert verdict_of(np.full(n, 0.5), torque) == "chattering"
    assert verdict_of(np.full(n, 0.5), torque, startup=start) == "ok"
    torque[300:] += 4.0 * (-1.0) ** np.arange(200)     # ringing after the start-up still counts: 2.7 N·m
    assert verdict_of(np.full(n, 0.5), torque, startup=start) == "chattering"      # RMS, over 5 % of 50 N·m


@pytest.mark.parametrize("ripple_nm, verdict", [(0.0, "ok"), (3.0, "ok"), (4.0, "chattering")])
def test_the_same_torque_signal_has_the_same_chattering_verdict_at_2_ms_and_10_ms(ripple_nm, verdict):
    """A gait-band torque with a 25 Hz ripple, sampled at 10 ms and at 2 ms (the continuous-time
    signal is the same): the ripple's RMS is its amplitude / √2 at both rates (within the
    filter's 1.6 % at 25 Hz), and so is the verdict (5 % of the 50 N·m hip limit: 2.5 N·m RMS);
    the gait band, 20 N·m at 0.5 Hz and 5 N·m at 3 Hz, adds nothing."""
    from exohil.model.metrics import high_frequency_rms_nm
    verdicts, rms = [], []
    for ts in (0.01, 0.002):
        t = np.arange(int(round(4.0 / ts))) * ts
        torque = 20.0 * np.sin(2 * np.pi * 0.5 * t) + 5.0 * np.sin(2 * np.pi * 3.0 * t) \
            + ripple_nm * np.sin(2 * np.pi * 25.0 * t + 0.3)
        rms.append(high_frequency_rms_nm(torque, ts))
        m = run_metrics(np.zeros((t.size, 2)), np.column_stack([torque, np.zeros(t.size)]), (50.0, 25.0), ts_s=ts)
        verdicts.append(classify_run(m))
    assert rms == pytest.approx([ripple_nm / np.sqrt(2)] * 2, abs=0.01 + 0.03 * ripple_nm)
    assert verdicts == [verdict, verdict]
