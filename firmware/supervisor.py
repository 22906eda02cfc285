"""Supervision of the running loop (pure): faults are data, one flag each with a brief and a
remedy; the cycle ORs them and commands the safe state (zero torque, quick stop).
"""
from __future__ import annotations

import enum
import math
from dataclasses import dataclass

from model.fields import check_ranges, param


class Fault(enum.IntFlag):
    NONE = 0
    FEEDBACK_TIMEOUT = 1 << 0
    DRIVE_HEARTBEAT_LOST = 1 << 1
    DRIVE_FAULT = 1 << 2
    DRIVE_NOT_ENABLED = 1 << 3
    HIP_ANGLE_LIMIT = 1 << 4
    KNEE_ANGLE_LIMIT = 1 << 5
    EMERGENCY = 1 << 6


BRIEF = {
    Fault.FEEDBACK_TIMEOUT: ("no TPDO1 from a drive for missed_cycles_to_safe cycles in a row",
                             "check that the plant process / drives run and answer SYNC"),
    Fault.DRIVE_HEARTBEAT_LOST: ("a drive's heartbeat stopped", "check the drive's power and bus connection"),
    Fault.DRIVE_FAULT: ("a drive reports Fault in its statusword", "read its EMCY code; fault reset, re-enable"),
    Fault.DRIVE_NOT_ENABLED: ("a drive left Operation enabled while running", "check the drive's EMCY and state"),
    Fault.HIP_ANGLE_LIMIT: ("hip angle outside [hip_min_deg, hip_max_deg]", "check the reference and the gains"),
    Fault.KNEE_ANGLE_LIMIT: ("knee angle outside [knee_min_deg, knee_max_deg]", "check the reference and the gains"),
    Fault.EMERGENCY: ("a drive sent an EMCY with a non-zero error code", "read the EMCY error code"),
}


def describe(faults: Fault) -> str:
    """One line naming every fault with its brief."""
    return "; ".join(f"{f.name.lower()}: {BRIEF[f][0]}" for f in Fault if f and f in faults)


@dataclass(frozen=True)
class SupervisorLimits:
    hip_min_deg: float = param(-40.0, doc="lowest hip flexion before the safe state (deg)", lo=-180, hi=180)
    hip_max_deg: float = param(120.0, doc="highest hip flexion before the safe state (deg)", lo=-180, hi=180)
    knee_min_deg: float = param(-10.0, doc="lowest knee flexion before the safe state (deg)", lo=-180, hi=180)
    knee_max_deg: float = param(130.0, doc="highest knee flexion before the safe state (deg)", lo=-180, hi=180)
    feedback_timeout_s: float = param(0.5, doc="lock-step: wait this long for both TPDO1 after a SYNC before "
                                               "the cycle counts as missed (s, wall clock); real time waits at "
                                               "most 0.8·Ts", lo=0.001, hi=10)
    missed_cycles_to_safe: int = param(3, doc="consecutive cycles without feedback before the safe state",
                                       lo=1, hi=1000)
    drive_heartbeat_timeout_s: float = param(0.5, doc="a drive heartbeat older than this is lost (s, wall)",
                                             lo=0.05, hi=60)
    heartbeat_period_s: float = param(0.1, doc="the controller's own heartbeat period (s, wall clock)",
                                      lo=0.01, hi=10)
    boot_timeout_s: float = param(10.0, doc="wait for both drives' boot-up and enable before giving up (s)",
                                  lo=0.1, hi=600)

    def __post_init__(self):
        check_ranges(self)
        if self.hip_min_deg >= self.hip_max_deg:
            raise ValueError(f"hip_min_deg: expected < hip_max_deg ({self.hip_max_deg}), got {self.hip_min_deg}")
        if self.knee_min_deg >= self.knee_max_deg:
            raise ValueError(f"knee_min_deg: expected < knee_max_deg ({self.knee_max_deg}), got {self.knee_min_deg}")


def angle_faults(limits: SupervisorLimits, hip_rad: float, knee_rad: float) -> Fault:
    """Joint-angle faults of one measurement."""
    f = Fault.NONE
    if not limits.hip_min_deg <= math.degrees(hip_rad) <= limits.hip_max_deg:
        f |= Fault.HIP_ANGLE_LIMIT
    if not limits.knee_min_deg <= math.degrees(knee_rad) <= limits.knee_max_deg:
        f |= Fault.KNEE_ANGLE_LIMIT
    return f
