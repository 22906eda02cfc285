"""Physical parameters of the two-link swing leg (paper, Table 1).

Table 1 gives m1, m2, l1, l2, l_c1, J1, J2 but not l_c2, the knee-to-centre-of-mass distance of
the shank. We take Winter's anthropometric ratio for the leg (shank) segment, centre of mass at
0.433 of the segment length from the proximal (knee) end (D. A. Winter, *Biomechanics and Motor
Control of Human Movement*, 4th ed., Wiley 2009, Table 4.1): l_c2 = 0.433 x 0.516 m = 0.2234 m.
It stays a parameter (``shank_com_m``). J1 and J2 are taken about each link's centre of mass,
which is what the paper's Lagrange equations imply (terms m1 l_c1^2 + J1 and m2 l_c2^2 + J2).
"""
from __future__ import annotations

import dataclasses
from dataclasses import dataclass

from exohil.model.fields import check_ranges, param

WINTER_SHANK_COM_RATIO = 0.433  # Winter 2009, Table 4.1, leg segment, from the knee


@dataclass(frozen=True)
class LegParams:
    """Masses (kg), lengths (m) and inertias (kg·m², about the centre of mass) of thigh and shank."""

    thigh_mass_kg: float = param(3.71, doc="thigh link mass m1 (Table 1)", lo=0, lo_open=True)
    shank_mass_kg: float = param(6.40, doc="shank link mass m2 (Table 1)", lo=0, lo_open=True)
    thigh_length_m: float = param(0.394, doc="thigh length l1, hip to knee (Table 1)", lo=0, lo_open=True)
    shank_length_m: float = param(0.516, doc="shank length l2 (Table 1)", lo=0, lo_open=True)
    thigh_com_m: float = param(0.304, doc="hip to thigh centre of mass l_c1 (Table 1)", lo=0, lo_open=True)
    shank_com_m: float = param(round(WINTER_SHANK_COM_RATIO * 0.516, 4),
                               doc="knee to shank centre of mass l_c2 (not in Table 1; Winter 0.433 x l2)",
                               lo=0, lo_open=True)
    thigh_inertia_kg_m2: float = param(0.0590, doc="thigh inertia J1 about its centre of mass (Table 1)",
                                       lo=0)
    shank_inertia_kg_m2: float = param(0.0175, doc="shank inertia J2 about its centre of mass (Table 1)",
                                       lo=0)
    gravity_m_s2: float = param(9.81, doc="gravitational acceleration g", lo=0)

    def __post_init__(self):
        check_ranges(self)
        if self.thigh_com_m > self.thigh_length_m:
            raise ValueError(f"thigh_com_m: expected <= thigh_length_m ({self.thigh_length_m}), "
                             f"got {self.thigh_com_m}")
        if self.shank_com_m > self.shank_length_m:
            raise ValueError(f"shank_com_m: expected <= shank_length_m ({self.shank_length_m}), "
                             f"got {self.shank_com_m}")

    def scaled(self, factors: dict[str, float]) -> "LegParams":
        """A copy with each named parameter multiplied by its factor (model mismatch)."""
        unknown = set(factors) - set(MISMATCH_PARAMETERS)
        if unknown:
            raise ValueError(f"unknown parameter(s) {sorted(unknown)}; expected some of {MISMATCH_PARAMETERS}")
        return dataclasses.replace(self, **{k: getattr(self, k) * f for k, f in factors.items()})


#: parameters that a plant mismatch may scale (gravity is not a leg property)
MISMATCH_PARAMETERS = tuple(f.name for f in dataclasses.fields(LegParams) if f.name != "gravity_m_s2")
