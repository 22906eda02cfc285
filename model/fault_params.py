"""The scenario's ``[fault]`` section (pure): one fault injected into a run, shared by the two
processes. Frame faults act in the process that sends the message (the plant for the drives'
frames, the firmware for SYNC, RPDO1 and its heartbeat: ``bus/frame_faults.py``); encoder and
drive faults act in the plant (``plant/faults.py``). ``docs/faults.md``."""
from __future__ import annotations

from dataclasses import dataclass

from exohil.model.fields import check_ranges, param

FRAME_FAULTS = ("drop", "delay", "duplicate", "corrupt", "wrong_dlc")
PLANT_FAULTS = ("encoder_freeze", "encoder_jump", "drive_emcy", "drive_fault", "sensor_saturated")
FAULT_KINDS = ("none", *FRAME_FAULTS, *PLANT_FAULTS)
JOINT_MESSAGES = ("TPDO1", "TPDO2", "HB", "EMCY", "RPDO1")      # per joint: the joint's name is appended
SENSOR_MESSAGES = ("TPDO1_Sensor", "HB_Sensor")                 # the torque sensor's, by their DBC names
MESSAGES = (*JOINT_MESSAGES, "SYNC", "HB_Controller", *SENSOR_MESSAGES)


@dataclass(frozen=True)
class FaultParams:
    kind: str = param("none", doc="the fault injected into the run (none = a good run; docs/faults.md)",
                      choices=FAULT_KINDS)
    at_cycle: int = param(100, doc="first control cycle k of the fault", lo=0, hi=10_000_000)
    cycles: int = param(0, doc="how many cycles it lasts (0: to the end of the run)", lo=0, hi=10_000_000)
    joint: str = param("knee", doc="the joint whose drive, encoder or frames are hit", choices=("hip", "knee"))
    message: str = param("TPDO1", doc="frame faults: the message that is hit (TPDO1, TPDO2, HB, EMCY, RPDO1 "
                                      "of the joint; SYNC, HB_Controller; TPDO1_Sensor, HB_Sensor)",
                      choices=MESSAGES)
    probability: float = param(1.0, doc="drop: probability that one frame is lost", lo=0, hi=1)
    delay_s: float = param(0.02, doc="delay: how much later each frame is sent (s, wall clock)", lo=0, hi=10)
    jump_deg: float = param(20.0, doc="encoder_jump: offset of the position from at_cycle on (deg)",
                            lo=-360, hi=360)
    emcy_code: int = param(0x2310, doc="drive_emcy / drive_fault: the error code (0x2310 over-current, "
                                       "0x8611 following error)", lo=1, hi=0xFFFF)
    seed: int = param(1, doc="seed of the drop and corrupt draws", lo=0, hi=2**31 - 1)

    def __post_init__(self):
        check_ranges(self)

    @property
    def message_name(self) -> str:
        """The DBC name of the message a frame fault hits."""
        return f"{self.message}_{self.joint.capitalize()}" if self.message in JOINT_MESSAGES else self.message

    def active(self, k: int) -> bool:
        return self.kind != "none" and k >= self.at_cycle and (self.cycles == 0 or k < self.at_cycle + self.cycles)


class HitLog:
    """How often and in which cycles a fault acted (the first ``KEPT`` cycles)."""
    KEPT = 10_000

    def __init__(self):
        self.hits, self.cycles = 0, []

    def hit(self, k: int) -> None:
        self.hits += 1
        if (not self.cycles or self.cycles[-1] != k) and len(self.cycles) < self.KEPT:
            self.cycles.append(k)
