"""The input-gain ranges (β) the stability check sweeps, computed from a scenario's nominal leg.

* ``inertia_20pct``: the whole inertia off by ±20 %, β in [1/1.2, 1/0.8];
* ``parameters_20pct``: every leg parameter drawn in ±20 % (the draws of ``exohil sweep``),
  β = eigenvalues of M⁻¹M̂ over those plants and the postures of the gait reference.
"""
from __future__ import annotations

import functools

import numpy as np

from exohil.design.stability import INERTIA_20PCT, input_gain_range
from exohil.model.leg_dynamics import absolute_from_joint
from exohil.model.leg_params import LegParams
from exohil.model.reference import GaitParams, GaitReference
from exohil.plant.mismatch import MismatchParams, true_leg_params

PARAMETER_DRAWS = 200
POSTURES = 40


@functools.lru_cache(maxsize=16)
def parameter_range(nominal: LegParams, gait: GaitParams, percent: float = 20.0) -> tuple[float, float]:
    ref = GaitReference(gait)
    postures = [absolute_from_joint(*ref.sample(float(t))[0])
                for t in np.linspace(0.0, gait.period_s, POSTURES, endpoint=False)]
    legs = [true_leg_params(nominal, MismatchParams(percent=percent, seed=s)) for s in range(PARAMETER_DRAWS)]
    return input_gain_range(nominal, legs, postures)


def beta_ranges(scenario) -> dict[str, tuple[float, float]]:
    return {"inertia_20pct": INERTIA_20PCT, "parameters_20pct": parameter_range(scenario.leg, scenario.gait)}
