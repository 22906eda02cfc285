"""When a target torque sent by the controller acts in the drive (CiA 301 RPDO timing), shared by
the plant process, the in-process loop and the offline design (``docs/bus.md``, "Timing").

Per control period k (SYNC k at t_k = k·Ts): the drive samples the position for TPDO1 at SYNC k,
the controller computes u(k) from it and sends it in RPDO1 before SYNC k+1. Then u(k) acts

* ``next_sync`` (synchronous RPDO, transmission type 1 to 240; the AKD's cyclic synchronous
  torque mode, the default): latched and applied from SYNC k+1, i.e. over [t_{k+1}, t_{k+2}):
  one full period of actuation delay;
* ``on_receipt`` (asynchronous RPDO, 254/255): from its arrival, t_k + latency, until the next
  command arrives: a fraction latency/Ts of the period still runs on u(k−1);
* ``ideal``: over [t_k, t_{k+1}) (no delay: the zero-order hold the paper's discrete model
  assumes), kept for the comparison with the paper.
"""
from __future__ import annotations

from dataclasses import dataclass

RPDO_MODES = ("next_sync", "on_receipt", "ideal")


@dataclass(frozen=True)
class DriveTiming:
    """The drives' RPDO timing: ``mode`` one of :data:`RPDO_MODES`; ``latency_s`` the arrival of
    the command after SYNC in ``on_receipt`` (s, ignored by the other modes)."""
    mode: str = "next_sync"
    latency_s: float = 0.0

    def __post_init__(self):
        if self.mode not in RPDO_MODES:
            raise ValueError(f"rpdo_apply: expected one of {', '.join(RPDO_MODES)}, got {self.mode!r}")
        if self.latency_s < 0:
            raise ValueError(f"rpdo_latency_s: expected >= 0, got {self.latency_s!r}")

    def input_delay_s(self, ts_s: float) -> float:
        """Delay from the SYNC whose sample a command was computed from to the command acting (s)."""
        if self.mode == "next_sync":
            return ts_s
        if self.mode == "on_receipt":
            return min(self.latency_s, ts_s)
        return 0.0

    def to_dict(self) -> dict:
        return {"rpdo_apply": self.mode, "rpdo_latency_s": self.latency_s}


class TorqueSchedule:
    """The torques in force during each control period, from the commands received in it.

    ``received(targets)`` when a command arrives (at most once a period in lock-step);
    ``period(ts_s)`` at the end of the period: the (duration s, targets) segments to integrate
    it with, in order. The targets are whatever the caller holds (N·m, or drive targets that a
    drive then clamps)."""

    def __init__(self, timing: DriveTiming, initial=(0.0, 0.0)):
        self.timing = timing
        self.in_force = tuple(initial)     # acting at the start of the period
        self.latest = tuple(initial)       # the last command received

    def received(self, targets) -> None:
        self.latest = tuple(targets)

    def period(self, ts_s: float) -> list[tuple[float, tuple]]:
        mode = self.timing.mode
        if mode == "ideal":
            segments = [(ts_s, self.latest)]
        elif mode == "next_sync":
            segments = [(ts_s, self.in_force)]
        else:
            split = min(self.timing.latency_s, ts_s)
            segments = [(d, t) for d, t in ((split, self.in_force), (ts_s - split, self.latest)) if d > 0]
        self.in_force = self.latest
        return segments


def substeps_for(duration_s: float, ts_s: float, substeps: int) -> int:
    """RK4 substeps for a segment of a period: in proportion to its length, at least one."""
    return max(1, round(substeps * duration_s / ts_s))
