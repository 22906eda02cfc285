"""The input-gain ranges (β) the stability check sweeps, computed from a scenario's nominal leg.

* ``inertia_20pct``: the whole inertia off by ±20 %, β in [1/1.2, 1/0.8];
* ``parameters_20pct``: every leg parameter drawn in ±20 % (the draws of ``exohil sweep``),
  β = eigenvalues of M⁻¹M̂ over those plants and the postures of the gait reference;
* ``parameters_20pct_extremes``: the same over the 2⁸ corners of the ±20 % box, which hold the
  extremes of β (``beta_extreme_factors``: the two corners where they lie, tuning plants too).
"""
from __future__ import annotations

import functools
import itertools

import numpy as np

from exohil.design.stability import INERTIA_20PCT, input_gain_range
from exohil.model.leg_dynamics import absolute_from_joint
from exohil.model.leg_params import MISMATCH_PARAMETERS, LegParams
from exohil.model.reference import GaitParams, GaitReference
from exohil.plant.mismatch import MismatchParams, true_leg_params

PARAMETER_DRAWS = 200
POSTURES = 40


@functools.lru_cache(maxsize=16)
def parameter_range(nominal: LegParams, gait: GaitParams, percent: float = 20.0) -> tuple[float, float]:
    postures = _postures(gait)
    legs = [true_leg_params(nominal, MismatchParams(percent=percent, seed=s)) for s in range(PARAMETER_DRAWS)]
    return input_gain_range(nominal, legs, postures)


def _postures(gait: GaitParams) -> list[tuple[float, float]]:
    ref = GaitReference(gait)
    return [absolute_from_joint(*ref.sample(float(t))[0])
            for t in np.linspace(0.0, gait.period_s, POSTURES, endpoint=False)]


@functools.lru_cache(maxsize=16)
def beta_extremes(nominal: LegParams, gait: GaitParams, percent: float = 20.0) -> dict[str, tuple]:
    """The corners of the ±``percent`` % box of every leg parameter where β is smallest and
    largest over the gait: ``{"beta_min": (β, factors), "beta_max": (β, factors)}``."""
    postures = _postures(gait)
    lo, hi = (np.inf, None), (-np.inf, None)
    for corner in itertools.product((1 - percent / 100, 1 + percent / 100), repeat=len(MISMATCH_PARAMETERS)):
        factors = dict(zip(MISMATCH_PARAMETERS, corner))
        b_lo, b_hi = input_gain_range(nominal, [true_leg_params(nominal, MismatchParams(factors=factors))], postures)
        if b_lo < lo[0]:
            lo = (b_lo, factors)
        if b_hi > hi[0]:
            hi = (b_hi, factors)
    return {"beta_min": lo, "beta_max": hi}


def beta_ranges(scenario) -> dict[str, tuple[float, float]]:
    ext = beta_extremes(scenario.leg, scenario.gait)
    return {"inertia_20pct": INERTIA_20PCT, "parameters_20pct": parameter_range(scenario.leg, scenario.gait),
            "parameters_20pct_extremes": (float(ext["beta_min"][0]), float(ext["beta_max"][0]))}
