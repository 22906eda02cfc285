"""The plant of a scenario (pure): the leg with its true parameters, human and friction, at the
reference's initial state, and its encoders. Used in process and by the plant process."""
from __future__ import annotations

import math

from model.reference import build_reference
from plant.human import HumanTorque
from plant.leg import LegPlant
from plant.mismatch import true_leg_params
from plant.sensors import Encoders


def build_plant(scenario) -> tuple[LegPlant, Encoders]:
    reference = build_reference(scenario)
    human = HumanTorque(scenario.human, scenario.gait.period_s, reference.duration_s)
    plant = LegPlant(true_leg_params(scenario.leg, scenario.mismatch), scenario.friction, human)
    (qh, qk), (qdh, qdk), _ = reference.sample(0.0)
    plant.reset(qh + math.radians(scenario.run.initial_hip_offset_deg),
                qk + math.radians(scenario.run.initial_knee_offset_deg), qdh, qdk)
    return plant, Encoders(scenario.sensors)
