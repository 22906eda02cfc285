"""The plant of a scenario (pure): the leg with its true parameters, human and friction, at its
start pose (``[plant]``), and its encoders. Used in process and by the plant process."""
from __future__ import annotations

import math
from dataclasses import dataclass

from exohil.model.fields import check_ranges, param
from exohil.model.reference import build_reference
from exohil.plant.human import HumanTorque
from exohil.plant.leg import LegPlant
from exohil.plant.mismatch import true_leg_params
from exohil.plant.sensors import Encoders


@dataclass(frozen=True)
class StartPose:
    start: str = param("reference", doc="pose of the leg when the drives are enabled: on the reference at t = 0, "
                                        "or hanging (hip and knee flexion 0, at rest); the offsets are added",
                       choices=("reference", "hanging"))
    hip_offset_deg: float = param(0.0, doc="initial hip flexion minus the start pose (deg)", lo=-60, hi=60)
    knee_offset_deg: float = param(0.0, doc="initial knee flexion minus the start pose (deg)", lo=-60, hi=60)
    at_rest: bool = param(False, doc="start with zero joint rates (else the reference's rates at t = 0; "
                                     "hanging is always at rest)")
    hold_until_enabled: bool = param(False, doc="hold the leg still at this pose until both drives are in "
                                                "Operation enabled (the paper's comparisons: the run starts "
                                                "exactly there); else the leg is released at the first SYNC of "
                                                "the enable sequence and falls under gravity, unpowered and "
                                                "without the human, until k = 0, as a real leg does")

    def __post_init__(self):
        check_ranges(self)

    def initial_state(self, reference) -> tuple[float, float, float, float]:
        """(hip, knee) flexion (rad) and their rates (rad/s) at release."""
        (qh, qk), (qdh, qdk), _ = reference.sample(0.0)
        if self.start == "hanging":
            qh = qk = qdh = qdk = 0.0
        if self.at_rest:
            qdh = qdk = 0.0
        return qh + math.radians(self.hip_offset_deg), qk + math.radians(self.knee_offset_deg), qdh, qdk


def build_plant(scenario) -> tuple[LegPlant, Encoders]:
    reference = build_reference(scenario)
    human = HumanTorque(scenario.human, scenario.gait.period_s, reference.duration_s)
    plant = LegPlant(true_leg_params(scenario.leg, scenario.mismatch), scenario.friction, human)
    plant.reset(*scenario.plant.initial_state(reference))
    return plant, Encoders(scenario.sensors)
