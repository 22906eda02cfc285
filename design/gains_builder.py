"""``ControllerGains`` from ``MpcParams``: the offline step behind ``exohil gains``."""
from __future__ import annotations

import numpy as np

from design.discretize import extended_model, joint_model
from design.mpc_gain import mpc_gain, prediction_matrices
from design.observer_gain import observer_gain, paper_eso_gain
from firmware.gains import ControllerGains, JointGains
from firmware.mpc_params import MpcParams


def _flat(a) -> tuple:
    return tuple(float(v) for v in np.asarray(a).ravel())


def observer_matrices(p: MpcParams, ts_s: float):
    """(Ã_e, B̃_e, gain) of the observer the parameters select (gain zero for ``fd``)."""
    a_e, b_e, _ = extended_model(ts_s, p.discretisation, p.input_gain)
    if p.observer == "fd":
        gain = np.zeros(3)
    elif p.observer == "eso" and p.observer_form == "predictor" and p.discretisation == "euler":
        gain = paper_eso_gain(p.omega_o_rad_s, ts_s)             # eq. (11) literally
    else:
        gain = observer_gain(p.omega_o_rad_s, ts_s, p.discretisation, p.observer_form,
                             disturbance_state=p.observer == "eso")
    return a_e, b_e, gain


def compute_gains(controller: str, p: MpcParams, ts_s: float, with_stability: bool = True,
                  beta_ranges: dict | None = None) -> ControllerGains:
    """Gains of ``controller``; with a stability report over ``beta_ranges`` (name -> (lo, hi);
    default: ±20 % inertia)."""
    a, b, e, c = joint_model(ts_s, p.discretisation, p.input_gain)
    h = prediction_matrices(a, b, e, c, p.horizon_np, p.horizon_nc)
    a_e, b_e, gain = observer_matrices(p, ts_s)
    joints = []
    for r, q in ((p.r_hip, p.q_hip), (p.r_knee, p.q_knee)):
        k = mpc_gain(h, r, q)
        k_x, k_y, k_d = k @ h.hx, float(k @ h.hi[:, 0]), float(k @ h.hd[:, 0])
        joints.append(JointGains(phi=_flat(a_e), gamma=_flat(b_e), obs_gain=_flat(gain), k_ref=_flat(k),
                                 k_x=_flat(k_x), k_y=float(k_y), k_d=float(k_d), b0=float(p.input_gain)))
    gains = ControllerGains(controller, ts_s, p, joints[0], joints[1], {})
    if with_stability:
        from design.stability import stability_report
        gains = ControllerGains(controller, ts_s, p, joints[0], joints[1], stability_report(gains, beta_ranges))
    return gains
