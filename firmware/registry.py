"""Every controller the firmware can run: name -> (parameter dataclass, constructor).

The scenario loader validates ``[controller.<name>]`` against the parameter dataclass; the
in-process loop and the firmware process build controllers through :func:`build_controller`.
"""
from __future__ import annotations

from firmware.computed_torque import ComputedTorqueParams, ComputedTorquePD

CONTROLLERS = {
    "ct_pd": (ComputedTorqueParams, ComputedTorquePD),
}


def build_controller(name: str, params, nominal, reference, ts_s: float, limits_nm: tuple[float, float]):
    """A ready controller ``name`` with its parameters, nominal leg model and reference."""
    _, cls = CONTROLLERS[name]
    return cls(params, nominal, reference, ts_s, limits_nm)
