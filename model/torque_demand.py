"""The motor torques a planned motion needs on the nominal leg (pure): the inverse dynamics of
eq. (1) (``model/leg_dynamics.py``, ``inverse_dynamics``) along a reference, without the human.

Two needs: ``"gait"`` follows the reference exactly (rates and accelerations included);
``"hold"`` only holds the leg still at each of its poses (gravity). The firmware uses them to
decide whether a drive whose torque clamp (6072h) is below the firmware's torque limit can
still run the plan (``firmware/drive_config.py``, ``[supervisor] drive_clamp_must_cover``).
"""
from __future__ import annotations

from exohil.model.leg_dynamics import absolute_from_joint, inverse_dynamics, motor_from_generalized

NEEDS = ("hold", "gait", "none")


def torque_need_nm(leg, reference, times_s, need: str = "gait") -> tuple[float, float]:
    """Peak |motor torque| (hip, knee) in N·m over ``times_s`` that the nominal ``leg`` needs to
    follow ``reference`` (``need = "gait"``) or to hold each of its poses (``"hold"``); nothing
    for ``"none"``."""
    if need not in NEEDS:
        raise ValueError(f"torque need {need!r}: expected one of {', '.join(NEEDS)}")
    peak = [0.0, 0.0]
    for t in times_s if need != "none" else ():
        q, qd, qdd = reference.sample(float(t))
        if need == "hold":
            qd = qdd = (0.0, 0.0)
        (th, ph), (thd, phd), (thdd, phdd) = absolute_from_joint(*q), absolute_from_joint(*qd), absolute_from_joint(*qdd)
        motor = motor_from_generalized(*inverse_dynamics(leg, th, thd, ph, phd, thdd, phdd))
        peak = [max(peak[i], abs(motor[i])) for i in range(2)]
    return peak[0], peak[1]
