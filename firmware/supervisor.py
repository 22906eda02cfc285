"""Supervision of the running loop (pure): faults are data, one flag each with a brief and a
remedy; the cycle ORs them and commands the safe state (zero torque, quick stop).
"""
from __future__ import annotations

import enum
import itertools
import math
from dataclasses import dataclass

from exohil.model.fields import check_ranges, param
from exohil.model.leg_dynamics import absolute_from_joint, accelerations


class Fault(enum.IntFlag):
    NONE = 0
    FEEDBACK_TIMEOUT = 1 << 0
    DRIVE_HEARTBEAT_LOST = 1 << 1
    DRIVE_FAULT = 1 << 2
    DRIVE_NOT_ENABLED = 1 << 3
    HIP_ANGLE_LIMIT = 1 << 4
    KNEE_ANGLE_LIMIT = 1 << 5
    EMERGENCY = 1 << 6
    SYNC_CONFLICT = 1 << 7
    PDO_SEQUENCE = 1 << 8
    IMPLAUSIBLE_FEEDBACK = 1 << 9
    FOREIGN_COMMAND = 1 << 10
    TORQUE_MISMATCH = 1 << 11
    DRIVE_NMT_STATE = 1 << 12
    BUS_LOST = 1 << 13
    ENABLE_TIMEOUT = 1 << 14
    ENCODER_FROZEN = 1 << 15
    COMMAND_INVALID = 1 << 16
    COMMAND_STEP = 1 << 17


BRIEF = {
    Fault.FEEDBACK_TIMEOUT: ("no TPDO1 from a drive for missed_cycles_to_safe cycles in a row",
                             "check that the plant process / drives run and answer SYNC"),
    Fault.DRIVE_HEARTBEAT_LOST: ("a drive's heartbeat stopped", "check the drive's power and bus connection"),
    Fault.DRIVE_FAULT: ("a drive reports Fault in its statusword", "read its EMCY code; fault reset, re-enable"),
    Fault.DRIVE_NOT_ENABLED: ("a drive left Operation enabled while running", "check the drive's EMCY and state"),
    Fault.HIP_ANGLE_LIMIT: ("hip angle outside [hip_min_deg, hip_max_deg]", "check the reference and the gains"),
    Fault.KNEE_ANGLE_LIMIT: ("knee angle outside [knee_min_deg, knee_max_deg]", "check the reference and the gains"),
    Fault.EMERGENCY: ("a drive sent an EMCY with a non-zero error code", "read the EMCY error code"),
    Fault.SYNC_CONFLICT: ("a SYNC from another node: two SYNC producers on the bus",
                          "only the firmware may produce SYNC; find the other producer"),
    Fault.PDO_SEQUENCE: ("a drive answered one SYNC with more than one TPDO1, pdo_errors_to_safe windows "
                         "in a row", "look for a second SYNC producer or a node sending on the TPDO1 IDs"),
    Fault.IMPLAUSIBLE_FEEDBACK: ("implausible_to_safe position samples in a row moved faster than "
                                 "max_joint_rate_deg_s", "check the encoder and the nodes on the TPDO1 IDs"),
    Fault.FOREIGN_COMMAND: ("an RPDO1 or NMT command from another node", "one master per bus; find the other node"),
    Fault.TORQUE_MISMATCH: ("a drive's torque actual differed from the command in force by more than "
                            "torque_tolerance_permille for torque_mismatch_cycles cycles",
                            "check the drive's torque clamp (6072h), its mode and other masters"),
    Fault.DRIVE_NMT_STATE: ("a drive's heartbeat reported a state other than operational (or a boot-up) "
                            "while running", "look for NMT commands from another node, or a drive reset"),
    Fault.BUS_LOST: ("the bus went away (interface error, bus server gone)", "check the bus and its server"),
    Fault.ENCODER_FROZEN: ("a joint's position stayed on the same count for frozen_window_s while "
                           "its reference moved more than frozen_reference_deg", "check the encoder and its cable"),
    Fault.COMMAND_INVALID: ("the control law returned a torque that is not finite or beyond the torque limit",
                            "check the gains file and the controller's arithmetic (--arith)"),
    Fault.COMMAND_STEP: ("the law's output stepped by more than command_step_ratio of the torque limit, "
                         "command_steps_to_safe periods in a row (each such period held the command in force)",
                         "check the encoders and the gains; a law that needs such steps needs a new design"),
    Fault.ENABLE_TIMEOUT: ("the drives did not reach Operation enabled within enable_timeout_s",
                           "read the drives' statuswords and EMCYs"),
}


def describe(faults: Fault) -> str:
    """One line naming every fault with its brief."""
    return "; ".join(f"{f.name.lower()}: {BRIEF[f][0]}" for f in Fault if f and f in faults)


#: lock-step: the least time one SDO answer may take (s, wall clock), whatever sdo_timeout_s says
LOCKSTEP_SDO_FLOOR_S = 5.0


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
    boot_timeout_s: float = param(10.0, doc="wait for both drives' boot-up before giving up (s)",
                                  lo=0.1, hi=600)
    lockstep_startup_s: float = param(60.0, doc="lock-step: the wall-clock bound of the start-up (boot-up and SDO "
                                                "configuration) in place of boot_timeout_s, and each SDO answer may "
                                                "take up to max(sdo_timeout_s, 5 s): before the first SYNC nothing is "
                                                "time-critical in lock-step, and a busy machine starts processes "
                                                "slowly (s); real time keeps boot_timeout_s and sdo_timeout_s",
                                   lo=0.1, hi=3600)
    sdo_timeout_s: float = param(0.5, doc="wait this long for a drive's answer to one SDO request (s, wall clock)",
                                 lo=0.01, hi=10)
    enable_timeout_s: float = param(2.0, doc="from NMT start, wait this long for both drives in Operation "
                                             "enabled before the safe state (s; real time: wall clock; lock-step: "
                                             "simulated, in SYNC periods)", lo=0.05, hi=60)
    max_joint_rate_deg_s: float = param(1000.0, doc="feedback plausibility: a joint position sample that moved "
                                                    "faster than this since the last accepted one is rejected "
                                                    "as a missed sample (deg/s; gait peaks near 400)",
                                        lo=10, hi=100000)
    human_torque_bound_nm: float = param(15.0, doc="feedback plausibility: the largest human torque on each "
                                                   "link assumed when bounding the joint accelerations (N·m)",
                                         lo=0, hi=200)
    plausibility_margin_deg: float = param(1.0, doc="feedback plausibility: noise and quantisation allowance on "
                                                    "top of the acceleration bound (deg)", lo=0, hi=90)
    frozen_window_s: float = param(0.04, doc="how long a joint may stay on the same encoder count while the "
                                             "reference moves before the safe state (s; in whole periods, at "
                                             "least two samples: 5 samples at Ts = 10 ms, 21 at 2 ms)",
                                   lo=0.001, hi=100)
    frozen_reference_deg: float = param(0.5, doc="how far the reference must move over that window for a "
                                                 "frozen encoder to count (deg)", lo=0.001, hi=90)
    innovation_margin_deg: float = param(0.05, doc="feedback plausibility: noise and quantisation allowance of the "
                                                   "innovation gate, on top of a·(n·Ts)² (deg; at 2 ms the gate is "
                                                   "then 0.128° hip / 0.282° knee against a largest nominal innovation "
                                                   "of 0.072° / 0.138° with 0.01° encoder noise)", lo=0, hi=90)
    command_step_ratio: float = param(0.4, doc="the largest step of the law's output in one period, as a fraction "
                                               "of the joint's torque limit; a larger one holds the command in "
                                               "force for that period (a one-period spike never leaves, a step the "
                                               "law keeps leaves a period late; nominal runs step at most 0.25 of "
                                               "it, the start-up catching a falling leg 0.5)", lo=0.01, hi=2)
    command_steps_to_safe: int = param(3, doc="consecutive periods with such a step (a law swinging between its "
                                              "limits) before the safe state", lo=1, hi=1000)
    implausible_to_safe: int = param(3, doc="consecutive implausible position samples before the safe state",
                                     lo=1, hi=1000)
    pdo_errors_to_safe: int = param(3, doc="consecutive SYNC windows with a surplus TPDO1 before the safe "
                                           "state (each such sample is rejected)", lo=1, hi=1000)
    torque_tolerance_permille: int = param(50, doc="largest |torque actual − command in force| a drive may "
                                                   "report (‰ of rated torque)", lo=1, hi=2000)
    torque_mismatch_cycles: int = param(3, doc="consecutive cycles beyond torque_tolerance_permille before the "
                                               "safe state", lo=1, hi=1000)
    sensor_timeout_cycles: int = param(3, doc="torque sensor: consecutive SYNC periods without a sample before its "
                                              "feed-forward is withdrawn (ESO-only control, no stop)", lo=1, hi=1000)
    sensor_max_rate_nm_s: float = param(1000.0, doc="torque sensor plausibility: a reading that changed faster "
                                                    "than this since the last accepted one is rejected (N·m/s)",
                                        lo=1, hi=1e6)
    sensor_fade_s: float = param(0.3, doc="torque sensor: its feed-forward fades out (on loss) or in (on "
                                          "return) linearly over this long (s)", lo=0, hi=10)
    sensor_recover_cycles: int = param(20, doc="torque sensor: good samples in a row before a lost sensor's "
                                               "feed-forward fades back in", lo=1, hi=100000)
    drive_clamp_must_cover: str = param("hold", doc="boot: a drive whose 6072h max torque cannot hold the "
                                                    "firmware's torque limit is run with the firmware's limit "
                                                    "lowered to the drive's clamp if that clamp still covers the "
                                                    "plan's need on the nominal leg, else refused: hold (gravity at "
                                                    "every planned pose), gait (the plan's inverse-dynamics peak) or "
                                                    "none (any clamp, with a warning)",
                                         choices=("hold", "gait", "none"))
    safe_hold_s: float = param(0.5, doc="in the safe state, keep SYNC and the heartbeat going with quick stop "
                                        "(zero torque) this long before releasing the drives (s)", lo=0, hi=60)

    def __post_init__(self):
        check_ranges(self)
        if self.hip_min_deg >= self.hip_max_deg:
            raise ValueError(f"hip_min_deg: expected < hip_max_deg ({self.hip_max_deg}), got {self.hip_min_deg}")
        if self.knee_min_deg >= self.knee_max_deg:
            raise ValueError(f"knee_min_deg: expected < knee_max_deg ({self.knee_max_deg}), got {self.knee_min_deg}")

    def startup_s(self, realtime: bool) -> float:
        """The wall-clock bound of boot-up and configuration (s)."""
        return self.boot_timeout_s if realtime else max(self.boot_timeout_s, self.lockstep_startup_s)

    def sdo_answer_s(self, realtime: bool) -> float:
        """How long one SDO answer may take (s, wall clock)."""
        return self.sdo_timeout_s if realtime else max(self.sdo_timeout_s, LOCKSTEP_SDO_FLOOR_S)

    def frozen_samples(self, ts_s: float) -> int:
        """Samples on one count in a row that make a frozen encoder at period ``ts_s``: the
        window in whole periods, plus the sample it starts from (at least 2)."""
        return max(2, round(self.frozen_window_s / ts_s) + 1)


def joint_acceleration_bounds(leg, limits_nm: tuple[float, float], limits: SupervisorLimits) -> tuple[float, float]:
    """The largest hip and knee accelerations (rad/s²) the leg can reach: the Lagrange model
    (model/leg_dynamics.py) over the supervised angle range and joint rates up to half of
    ``max_joint_rate_deg_s``, with every sign of both torque limits and of
    ``human_torque_bound_nm`` on each link."""
    rate = 0.5 * math.radians(limits.max_joint_rate_deg_s)
    human = limits.human_torque_bound_nm
    best_hip = best_knee = 0.0
    hips = _grid(limits.hip_min_deg, limits.hip_max_deg)
    knees = _grid(limits.knee_min_deg, limits.knee_max_deg)
    for hip, knee in itertools.product(hips, knees):
        theta, phi = absolute_from_joint(math.radians(hip), math.radians(knee))
        for rt, rp, t1, t2, ht, hs in itertools.product((-rate, 0.0, rate), (-rate, 0.0, rate),
                                                        (-limits_nm[0], limits_nm[0]), (-limits_nm[1], limits_nm[1]),
                                                        (-human, human), (-human, human)):
            a_theta, a_phi = accelerations(leg, theta, rt, phi, rp, t1, t2, ht, hs)
            best_hip, best_knee = max(best_hip, abs(a_theta)), max(best_knee, abs(a_theta - a_phi))
    return best_hip, best_knee


def _grid(lo_deg: float, hi_deg: float, step_deg: float = 10.0) -> list[float]:
    n = max(1, math.ceil((hi_deg - lo_deg) / step_deg))
    return [lo_deg + (hi_deg - lo_deg) * i / n for i in range(n + 1)]


def plausible_step(previous_rad: float, rate_rad_s: float | None, sample_rad: float, periods: int, ts_s: float,
                   accel_rad_s2: float, limits: SupervisorLimits) -> bool:
    """Could the joint have moved from ``previous_rad`` (the last accepted sample, ``periods``
    periods of ``ts_s`` ago, moving at ``rate_rad_s``; ``None`` if not known yet) to
    ``sample_rad``? No faster than ``max_joint_rate_deg_s``, and within
    periods·½·a·Ts² + ``plausibility_margin_deg`` of where that rate leads (a: the joint's
    bound, :func:`joint_acceleration_bounds`). The allowance grows linearly with the periods
    since the last accepted sample, not as ½·a·(periods·Ts)²: a jump that persists stays
    rejected until it is a fault, at the price of a stricter test after a rejection."""
    dt = periods * ts_s
    if abs(sample_rad - previous_rad) > math.radians(limits.max_joint_rate_deg_s) * dt:
        return False
    if rate_rad_s is None:
        return True
    allowance = periods * 0.5 * accel_rad_s2 * ts_s ** 2 + math.radians(limits.plausibility_margin_deg)
    return abs(sample_rad - (previous_rad + rate_rad_s * dt)) <= allowance


def innovation_bound_rad(accel_rad_s2: float, periods: int, ts_s: float, limits: SupervisorLimits) -> float:
    """The innovation gate (rad): how far a sample may lie from the position the law predicted
    for it ``periods`` periods of ``ts_s`` after the last accepted sample. The true and the
    predicted motion both accelerate by at most ``accel_rad_s2`` (the joint's bound,
    :func:`joint_acceleration_bounds`), so they part by at most ½·2a·(n·Ts)² = a·(n·Ts)²; on top,
    ``innovation_margin_deg`` for noise, quantisation and the observer's own error."""
    return accel_rad_s2 * (periods * ts_s) ** 2 + math.radians(limits.innovation_margin_deg)


def innovation_gate_deg(leg, limits_nm: tuple[float, float], limits: SupervisorLimits, ts_s: float) -> tuple:
    """The innovation gate (deg, hip and knee) one period after an accepted sample."""
    return tuple(math.degrees(innovation_bound_rad(a, 1, ts_s, limits))
                 for a in joint_acceleration_bounds(leg, limits_nm, limits))


def command_fault(command_nm: tuple[float, float], last_nm: tuple[float, float] | None,
                  limits_nm: tuple[float, float], limits: SupervisorLimits) -> Fault:
    """What is wrong with the law's command (N·m, hip and knee) before it leaves the firmware:
    ``COMMAND_INVALID`` if a value is not finite or beyond its torque limit, ``COMMAND_STEP`` if
    it moved from ``last_nm`` (the command in force; None at the first) by more than
    ``command_step_ratio`` of a limit in one period."""
    if not all(math.isfinite(c) and abs(c) <= lim * (1 + 1e-9) for c, lim in zip(command_nm, limits_nm)):
        return Fault.COMMAND_INVALID
    if last_nm is not None and any(abs(c - p) > limits.command_step_ratio * lim
                                   for c, p, lim in zip(command_nm, last_nm, limits_nm)):
        return Fault.COMMAND_STEP
    return Fault.NONE


def angle_faults(limits: SupervisorLimits, hip_rad: float, knee_rad: float) -> Fault:
    """Joint-angle faults of one measurement."""
    f = Fault.NONE
    if not limits.hip_min_deg <= math.degrees(hip_rad) <= limits.hip_max_deg:
        f |= Fault.HIP_ANGLE_LIMIT
    if not limits.knee_min_deg <= math.degrees(knee_rad) <= limits.knee_max_deg:
        f |= Fault.KNEE_ANGLE_LIMIT
    return f
