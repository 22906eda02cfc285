"""The protocol every controller implements, in-process and in the firmware process alike.

A controller owns its reference trajectory and its nominal model. Each control period k
(time k·Ts) it receives the measured joint angles (hip flexion, knee flexion) in rad and returns
the motor torques (hip, knee) in N·m, already limited to the torque limits it was given.
"""
from __future__ import annotations

from typing import Protocol


class Controller(Protocol):
    name: str

    def reset(self, measured_joint_rad: tuple[float, float]) -> None:
        """Start from rest at the first measurement (k = 0)."""

    def step(self, k: int, measured_joint_rad: tuple[float, float]) -> tuple[float, float]:
        """Motor torques (hip, knee) in N·m to apply over [k·Ts, (k+1)·Ts)."""

    def diagnostics(self) -> dict[str, float]:
        """Internal signals of the last step (estimates, flags), for traces."""

    # optional: ``predicted_rad() -> (hip, knee) | None``, the joint angles (rad) the law
    # predicted for this period's sample; the supervisor gates each sample's innovation on it
