"""The leg as a 2-D (sagittal) stick figure: hip at the origin, y up, forward to the right."""
from __future__ import annotations

import math

import rerun as rr

from exohil.model.leg_dynamics import absolute_from_joint


def leg_points(thigh_m: float, shank_m: float, hip_flex_rad: float, knee_flex_rad: float):
    """Hip, knee and ankle in metres for joint angles (hip flexion, knee flexion)."""
    theta, phi = absolute_from_joint(hip_flex_rad, knee_flex_rad)
    knee = (thigh_m * math.sin(theta), -thigh_m * math.cos(theta))
    ankle = (knee[0] + shank_m * math.sin(phi), knee[1] - shank_m * math.cos(phi))
    return [(0.0, 0.0), knee, ankle]


def log_leg(rec, k: int, t_s: float, thigh_m: float, shank_m: float, measured, reference, root: str = "/leg") -> None:
    """The measured pose and the reference pose (a grey ghost) at cycle k."""
    rec.log_at(k, t_s, f"{root}/reference", rr.LineStrips2D([leg_points(thigh_m, shank_m, *reference)],
                                                             colors=[0x9E9E9E80], radii=0.012))
    pts = leg_points(thigh_m, shank_m, *measured)
    rec.log_at(k, t_s, f"{root}/measured", rr.LineStrips2D([pts], colors=[0x1E88E5FF], radii=0.015))
    rec.log_at(k, t_s, f"{root}/joints", rr.Points2D(pts, colors=[0x263238FF], radii=0.025))
