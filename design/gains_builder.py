"""``ControllerGains`` from ``MpcParams`` and the drives' timing: the offline step behind
``exohil gains``."""
from __future__ import annotations

import numpy as np

from exohil.design.discretize import augmented_model, delayed_extended_model, joint_model
from exohil.design.mpc_gain import mpc_gain, prediction_matrices
from exohil.design.observer_gain import observer_gain, paper_eso_gain
from exohil.firmware.gains import ControllerGains, JointGains
from exohil.firmware.mpc_params import MpcParams
from exohil.model.drive_timing import DriveTiming

#: the rig's default drive timing (CiA 301 synchronous RPDO, ``[drives] rpdo_apply``)
DEFAULT_TIMING = DriveTiming()


def _flat(a) -> tuple:
    return tuple(float(v) for v in np.asarray(a).ravel())


def design_delay_s(p: MpcParams, ts_s: float, timing: DriveTiming) -> float:
    """The input delay the design assumes (s): the drives' when ``delay_aware``, else none."""
    return timing.input_delay_s(ts_s) if p.delay_aware else 0.0


def observer_matrices(p: MpcParams, ts_s: float, delay_s: float = 0.0):
    """(Ã_e, B̃_e0, B̃_e1, gain) of the observer the parameters select (gain zero for ``fd``);
    B̃_e1 drives it with the input of the last period when the design has a delay."""
    a_e, b_e, b_late, _ = delayed_extended_model(ts_s, p.discretisation, p.input_gain, delay_s)
    if p.observer == "fd":
        gain = np.zeros(3)
    elif p.observer == "eso" and p.observer_form == "predictor" and p.discretisation == "euler":
        gain = paper_eso_gain(p.omega_o_rad_s, ts_s)             # eq. (11) literally
    else:
        gain = observer_gain(p.omega_o_rad_s, ts_s, p.discretisation, p.observer_form,
                             disturbance_state=p.observer == "eso")
    return a_e, b_e, b_late, gain


def prediction_model(p: MpcParams, ts_s: float, delay_s: float = 0.0):
    """H matrices of eq. (15) from the joint model, augmented with the delayed input when the
    design has a delay (then H_x has a third column, on Δv(k−1))."""
    if delay_s > 0:
        a, b, e, c = augmented_model(ts_s, p.discretisation, p.input_gain, delay_s)
    else:
        a, b, e, c = joint_model(ts_s, p.discretisation, p.input_gain)
    return prediction_matrices(a, b, e, c, p.horizon_np, p.horizon_nc)


def compute_gains(controller: str, p: MpcParams, ts_s: float, with_stability: bool = True,
                  beta_ranges: dict | None = None, timing: DriveTiming = DEFAULT_TIMING) -> ControllerGains:
    """Gains of ``controller`` for drives with ``timing``; with a stability report of the loop
    under that timing over ``beta_ranges`` (name -> (lo, hi); default: ±20 % inertia)."""
    delay = design_delay_s(p, ts_s, timing)
    h = prediction_model(p, ts_s, delay)
    a_e, b_e, b_late, gain = observer_matrices(p, ts_s, delay)
    joints = []
    for r, q in ((p.r_hip, p.q_hip), (p.r_knee, p.q_knee)):
        k = mpc_gain(h, r, q)
        k_x, k_y, k_d = k @ h.hx, float(k @ h.hi[:, 0]), float(k @ h.hd[:, 0])
        joints.append(JointGains(phi=_flat(a_e), gamma=_flat(b_e), obs_gain=_flat(gain), k_ref=_flat(k),
                                 k_x=_flat(k_x[:2]), k_y=float(k_y), k_d=float(k_d), b0=float(p.input_gain),
                                 gamma_late=_flat(b_late), k_u=float(k_x[2]) if delay > 0 else 0.0))
    record = {**timing.to_dict(), "plant_delay_s": timing.input_delay_s(ts_s), "design_delay_s": delay}
    gains = ControllerGains(controller, ts_s, p, joints[0], joints[1], {}, record)
    if with_stability:
        from exohil.design.stability import stability_report
        gains = ControllerGains(controller, ts_s, p, joints[0], joints[1], stability_report(gains, beta_ranges),
                                record)
    return gains
