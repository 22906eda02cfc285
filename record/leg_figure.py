"""The leg as a 2-D (sagittal) stick figure: hip at the origin, y up, forward to the right."""
from __future__ import annotations

import numpy as np
import rerun as rr

from exohil.model.leg_dynamics import absolute_from_joint


REFERENCE_STYLE = {"colors": [0x9E9E9E80], "radii": 0.012}
MEASURED_STYLE = {"colors": [0x1E88E5FF], "radii": 0.015}
JOINTS_STYLE = {"colors": [0x263238FF], "radii": 0.025}


def leg_points(thigh_m: float, shank_m: float, joint_rad: np.ndarray) -> np.ndarray:
    """Hip, knee and ankle (m) of each pose: (N, 2) joint angles (rad, hip and knee flexion) ->
    (N, 3, 2)."""
    q = np.asarray(joint_rad, dtype=float).reshape(-1, 2)
    theta, phi = absolute_from_joint(q[:, 0], q[:, 1])
    knee = np.stack([thigh_m * np.sin(theta), -thigh_m * np.cos(theta)], axis=1)
    ankle = knee + np.stack([shank_m * np.sin(phi), -shank_m * np.cos(phi)], axis=1)
    return np.stack([np.zeros_like(knee), knee, ankle], axis=1)


def log_legs(rec, ks, t_s, thigh_m: float, shank_m: float, measured, reference, root: str = "/leg") -> None:
    """The measured pose and the reference pose (a grey ghost) at cycles ``ks`` (simulated times
    ``t_s``, s), in one columnar send per entity (rerun's ``send_columns``: 5000 figures in about
    0.1 s where one ``log`` per figure took 4 s); the colours and radii once, static."""
    ks = np.asarray(ks, dtype=np.int64)
    if not ks.size:
        return
    n = ks.size
    for name, poses, style in (("reference", reference, REFERENCE_STYLE), ("measured", measured, MEASURED_STYLE)):
        rec.static(f"{root}/{name}", rr.LineStrips2D.from_fields(**style))
        rec.columns_at(ks, t_s, f"{root}/{name}",
                       rr.LineStrips2D.columns(strips=leg_points(thigh_m, shank_m, poses)).partition([1] * n))
    rec.static(f"{root}/joints", rr.Points2D.from_fields(**JOINTS_STYLE))
    points = leg_points(thigh_m, shank_m, measured).reshape(-1, 2)
    rec.columns_at(ks, t_s, f"{root}/joints", rr.Points2D.columns(positions=points).partition([3] * n))
