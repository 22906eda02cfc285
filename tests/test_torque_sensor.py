"""The interaction-torque sensor's measurement model (plant/torque_sensor.py) and the firmware's
supervision of its feed-forward (firmware/torque_feedforward.py)."""
import math

import numpy as np
import pytest

from exohil.firmware.supervisor import SupervisorLimits
from exohil.firmware.torque_feedforward import LOST, SensorFeedForward
from exohil.model.leg_dynamics import motor_from_generalized
from exohil.plant.torque_sensor import TorqueSample, TorqueSensor, TorqueSensorParams

TS = 0.01


def sine_human(t):
    """τ_t, τ_s (N·m): a 1 Hz torque on the thigh, a 2 Hz one on the shank."""
    return 3.0 * math.sin(2 * math.pi * t), 2.0 * math.sin(4 * math.pi * t)


def readings(params, n=300, human=sine_human):
    sensor = TorqueSensor(params, human, n * TS)
    return [sensor.sample(k, k * TS) for k in range(n)]


def test_a_clean_sensor_reads_the_joint_torques_that_cancel_the_human():
    r = readings(TorqueSensorParams(present=True, noise_std_nm=0.0, bandwidth_hz=500.0))
    for k in (50, 123, 250):
        hip, knee = motor_from_generalized(*sine_human(k * TS))      # hip = τ_t + τ_s, knee = −τ_s
        assert r[k].hip_nm == pytest.approx(hip, abs=0.03) and r[k].knee_nm == pytest.approx(knee, abs=0.03)
        assert not r[k].saturated


def test_noise_bias_and_drift_show_in_the_readings():
    clean = readings(TorqueSensorParams(present=True, noise_std_nm=0.0))
    noisy = readings(TorqueSensorParams(present=True, noise_std_nm=0.2, bias_nm=0.5, drift_nm_per_s=0.1))
    err = np.array([n.hip_nm - c.hip_nm for n, c in zip(noisy, clean)])
    t = np.arange(len(err)) * TS
    offset = 0.5 + 0.1 * t
    assert np.std(err - offset) == pytest.approx(0.2, rel=0.15)
    assert np.mean(err - offset) == pytest.approx(0.0, abs=0.05)


def test_latency_delays_the_reading_and_the_bandwidth_lags_it():
    params = TorqueSensorParams(present=True, noise_std_nm=0.0, bandwidth_hz=500.0)
    now = readings(params)
    late = readings(TorqueSensorParams(present=True, noise_std_nm=0.0, bandwidth_hz=500.0, latency_s=0.03))
    assert late[200].hip_nm == pytest.approx(now[197].hip_nm, abs=0.01)
    slow = readings(TorqueSensorParams(present=True, noise_std_nm=0.0, bandwidth_hz=2.0))
    amplitude = max(abs(s.knee_nm) for s in slow[100:])          # 2 Hz through a 2 Hz first-order low-pass
    assert amplitude == pytest.approx(2.0 / math.sqrt(2.0), rel=0.1)


def test_readings_saturate_at_the_range_and_say_so():
    r = readings(TorqueSensorParams(present=True, noise_std_nm=0.0, range_nm=2.5))
    hips = [s.hip_nm for s in r]
    assert max(hips) == pytest.approx(2.5) and min(hips) == pytest.approx(-2.5)
    assert any(s.saturated for s in r) and not all(s.saturated for s in r)


def test_dropouts_come_at_the_configured_rate_and_repeat_with_the_seed():
    params = TorqueSensorParams(present=True, dropout_rate=0.2, seed=5)
    r = readings(params, n=2000)
    lost = [s is None for s in r]
    assert sum(lost) / len(lost) == pytest.approx(0.2, abs=0.03)
    assert lost == [s is None for s in readings(params, n=2000)]


def test_periods_must_come_in_order():
    sensor = TorqueSensor(TorqueSensorParams(present=True), sine_human, 1.0)
    sensor.sample(3, 0.03)
    with pytest.raises(ValueError, match="period 3 after period 3"):
        sensor.sample(3, 0.03)


LIMITS = SupervisorLimits(sensor_timeout_cycles=3, sensor_fade_s=0.3, sensor_recover_cycles=20,
                          sensor_max_rate_nm_s=1000.0)


def run_ff(samples):
    ff = SensorFeedForward(LIMITS, TS)
    return ff, [ff.update(s) for s in samples]


def test_the_feed_forward_fades_in_at_start_and_follows_the_sensor():
    ff, out = run_ff([TorqueSample(2.0, -1.0, False)] * 60)
    assert out[0] == pytest.approx((2.0 * TS / 0.3, -1.0 * TS / 0.3))          # no step at start
    assert out[-1] == (2.0, -1.0) and ff.status.state == "active"


def test_a_short_gap_holds_the_last_reading_and_a_long_one_fades_it_out_without_a_kick():
    good = [TorqueSample(4.0, 2.0, False)] * 60
    ff, out = run_ff(good + [None, None] + good[:5])
    assert out[60] == out[61] == (4.0, 2.0) and ff.status.state == "active" and ff.status.losses == 0
    ff, out = run_ff(good + [None] * 80)
    assert ff.status.state == LOST and ff.status.losses == 1
    steps = np.abs(np.diff(np.array(out)[:, 0]))
    assert steps.max() <= 4.0 * TS / 0.3 + 1e-12                   # at most the fade's slope per period
    assert out[-1] == (0.0, 0.0)


def test_a_lost_sensor_returns_after_enough_good_samples():
    good = [TorqueSample(1.0, 1.0, False)] * 60
    ff, out = run_ff(good + [None] * 10 + good[:19])
    assert ff.status.state == LOST
    ff.update(good[0])
    assert ff.status.state == "active"                              # the 20th good sample in a row


def test_implausible_and_saturated_readings_are_rejected():
    good = [TorqueSample(1.0, 1.0, False)] * 60
    ff, out = run_ff(good + [TorqueSample(30.0, 1.0, False)])     # 29 N·m in 10 ms > 1000 N·m/s
    assert out[-1] == (1.0, 1.0) and ff.status.rejected == 1
    ff, out = run_ff(good + [TorqueSample(1.5, 1.0, True)] * 3)
    assert ff.status.state == LOST and ff.status.rejected == 3
