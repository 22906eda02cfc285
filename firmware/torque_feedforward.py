"""Supervision of the torque sensor's feed-forward (pure, in process and in the firmware alike):
which interaction torque the control step adds at the joints this period.

Per period the step gets the sensor's sample (hip, knee N·m and its saturated flag) or None
(no TPDO this SYNC, or its heartbeat lost). A sample is *accepted* when it is present, not
saturated and no faster than ``sensor_max_rate_nm_s`` from the last accepted one. States:

* ``active``: the accepted sample is fed forward; a rejected or missing one holds the last
  accepted value; ``sensor_timeout_cycles`` periods in a row without an accepted sample →
* ``lost``: the held value fades linearly to zero over ``sensor_fade_s`` (no kick: the ESO,
  which estimates what the feed-forward leaves, takes the human torque over at its bandwidth
  while the fade lasts); control goes on ESO-only, without a stop;
  ``sensor_recover_cycles`` accepted samples in a row →
* ``active`` again, the feed-forward fading back in from its present weight over ``sensor_fade_s``.
"""
from __future__ import annotations

from dataclasses import dataclass

ACTIVE, LOST = "active", "lost"


@dataclass
class FeedForwardStatus:
    state: str = ACTIVE
    weight: float = 0.0           # 0 … 1: the share of the (held) reading fed forward
    losses: int = 0               # transitions active → lost
    rejected: int = 0             # samples present but implausible or saturated
    missing: int = 0              # periods without a sample


class SensorFeedForward:
    def __init__(self, limits, ts_s: float):
        self.limits, self.ts_s = limits, ts_s
        fade = limits.sensor_fade_s
        self._fade_step = 1.0 if fade <= 0 else min(1.0, ts_s / fade)
        self.reset()

    def reset(self) -> None:
        """Before the first period: no reading yet; the first accepted sample starts the
        feed-forward fading in (it is not applied as a step at start)."""
        self.status = FeedForwardStatus()
        self._held = (0.0, 0.0)
        self._last_good: tuple[float, float] | None = None
        self._since_good = 0            # periods since the last accepted sample
        self._good_run = 0              # accepted samples in a row

    def _plausible(self, sample) -> bool:
        if sample is None:
            return False
        if sample.saturated:
            return False
        if self._last_good is None:
            return True
        allowed = self.limits.sensor_max_rate_nm_s * self.ts_s * (self._since_good + 1)
        return abs(sample.hip_nm - self._last_good[0]) <= allowed and abs(sample.knee_nm - self._last_good[1]) <= allowed

    def update(self, sample) -> tuple[float, float]:
        """The joint torques (N·m) to feed forward this period, from this period's ``sample``
        (a :class:`plant.torque_sensor.TorqueSample`-like object, or None)."""
        s, lim = self.status, self.limits
        good = self._plausible(sample)
        if sample is None:
            s.missing += 1
        elif not good:
            s.rejected += 1
        if good:
            self._last_good = self._held = (sample.hip_nm, sample.knee_nm)
            self._since_good, self._good_run = 0, self._good_run + 1
        else:
            self._since_good, self._good_run = self._since_good + 1, 0
        if s.state == ACTIVE and self._since_good >= lim.sensor_timeout_cycles:
            s.state, s.losses = LOST, s.losses + 1
        elif s.state == LOST and self._good_run >= lim.sensor_recover_cycles:
            s.state = ACTIVE
        target = 1.0 if s.state == ACTIVE and self._last_good is not None else 0.0
        if s.weight < target:
            s.weight = min(target, s.weight + self._fade_step)
        elif s.weight > target:
            s.weight = max(target, s.weight - self._fade_step)
        return s.weight * self._held[0], s.weight * self._held[1]
