"""Model mismatch: the plant's true leg parameters versus the nominal ones the controller uses.

Either explicit per-parameter factors, or a seeded uniform draw of every factor in ±``percent``,
or both (the factors multiply the draw). A centre-of-mass factor scales the centre of mass as a
fraction of its link's *true* length (l_c = f·(l_c/l)_nominal·l_true), capped at the link end,
so independent draws of length and centre of mass keep the centre of mass on the link.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from exohil.model.fields import check_ranges, check_value, param
from exohil.model.leg_params import MISMATCH_PARAMETERS, LegParams

FACTOR_META = {"doc": "factor on a nominal leg parameter", "lo": 0.0, "lo_open": True, "hi": 10.0}


@dataclass(frozen=True)
class MismatchParams:
    percent: float = param(0.0, doc="random mismatch: every leg parameter drawn uniformly in ±percent (%)",
                           lo=0, hi=90)
    seed: int = param(0, doc="seed of the random mismatch draw", lo=0)
    factors: dict = field(default_factory=dict)   # parameter name -> factor (FACTOR_META)

    def __post_init__(self):
        check_ranges(self)
        for name, value in self.factors.items():
            if name not in MISMATCH_PARAMETERS:
                raise ValueError(f"factors.{name}: unknown leg parameter; expected one of "
                                 f"{', '.join(MISMATCH_PARAMETERS)}")
            check_value(f"factors.{name}", value, FACTOR_META)


def mismatch_factors(params: MismatchParams) -> dict[str, float]:
    """The factor applied to each leg parameter (1.0 where nothing is mismatched)."""
    rng = np.random.default_rng(params.seed)
    draw = rng.uniform(-params.percent / 100, params.percent / 100, len(MISMATCH_PARAMETERS))
    return {name: float((1.0 + d) * params.factors.get(name, 1.0))
            for name, d in zip(MISMATCH_PARAMETERS, draw)}


COM_OF_LINK = {"thigh_com_m": "thigh_length_m", "shank_com_m": "shank_length_m"}


def true_leg_params(nominal: LegParams, params: MismatchParams) -> LegParams:
    """The plant's true parameters: nominal × factors (centres of mass relative to their link)."""
    factors = mismatch_factors(params)
    for com, length in COM_OF_LINK.items():
        ratio = factors[com] * getattr(nominal, com) / getattr(nominal, length)
        factors[com] = min(ratio, 1.0) * getattr(nominal, length) * factors[length] / getattr(nominal, com)
        scaled_length = getattr(nominal, length) * factors[length]
        while getattr(nominal, com) * factors[com] > scaled_length:     # a rounding ulp over the link's end
            factors[com] = float(np.nextafter(factors[com], 0.0))
    return nominal.scaled(factors)
