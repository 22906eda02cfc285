"""Parameters of the observer + incremental-MPC controllers (scenario ``[controller.<name>]``).

One dataclass serves the four MPC controllers; each controller name has its own defaults
(``firmware/registry.py``), which select the paper's literal design, the two conventional-MPC
baselines or the improved design.
"""
from __future__ import annotations

from dataclasses import dataclass

from exohil.model.fields import check_ranges, param


@dataclass(frozen=True)
class MpcParams:
    horizon_np: int = param(5, doc="prediction horizon Np (paper: 5)", lo=1, hi=50)
    horizon_nc: int = param(2, doc="control horizon Nc <= Np (paper: 2)", lo=1, hi=50)
    r_hip: float = param(1.0, doc="tracking weight R of the hip (eq. 16)", lo=0, lo_open=True, hi=1e6)
    r_knee: float = param(1.0, doc="tracking weight R of the knee (eq. 16)", lo=0, lo_open=True, hi=1e6)
    q_hip: float = param(1e-3, doc="move weight Q of the hip (eq. 16), per rad/s² of Δv", lo=0, lo_open=True,
                         hi=1e6)
    q_knee: float = param(1e-3, doc="move weight Q of the knee (eq. 16), per rad/s² of Δv", lo=0,
                          lo_open=True, hi=1e6)
    input_gain: float = param(1.0, doc="b0 the observer and the MPC are designed for: ÿ = b0·v + d (1 = the "
                                       "nominal decoupled leg; ADRC's design b0)", lo=0.1, hi=10)
    omega_o_rad_s: float = param(20.0, doc="observer bandwidth ω_o (rad/s), eq. (7)", lo=0, lo_open=True,
                                 hi=1000)
    discretisation: str = param("euler", doc="model discretisation of the MPC and observer",
                                choices=("euler", "zoh"))
    observer: str = param("eso", doc="state source: eso (eq. 7), plain observer without the disturbance "
                                     "state, or fd (finite differences of the encoder)",
                          choices=("eso", "plain", "fd"))
    observer_form: str = param("predictor", doc="predictor (eq. 11: estimate from step k-1) or current "
                                                "(corrected with y(k) first)",
                               choices=("predictor", "current"))
    use_delta_d: bool = param(True, doc="include the H_d·Δd̂ term of eq. (15)/(17)")
    compensate_disturbance: bool = param(False, doc="subtract the full disturbance estimate d̂ from the "
                                                    "virtual control (beyond the paper)")
    feedforward: bool = param(False, doc="add gravity and Coriolis torques of the nominal model (beyond the "
                                         "paper)")
    reference_feedforward: bool = param(False, doc="feed the reference acceleration forward and let the MPC "
                                                   "regulate the error to the reference (beyond the paper)")
    delay_aware: bool = param(True, doc="design for the drives' RPDO timing ([drives] rpdo_apply): the MPC "
                                        "predicts with the delayed input as a state and the observer is driven "
                                        "by the input in force (beyond the paper)")
    torque_sensor_ff: bool = param(False, doc="feed the interaction torque measured by the torque sensor node "
                                              "forward at the joints; the ESO then estimates what it does not "
                                              "see (needs [torque_sensor] present; beyond the paper)")
    saturation: str = param("per_joint", doc="torque saturation: per_joint clamps each motor torque to its "
                                             "limit; direction scales both motor torques by one factor so that "
                                             "the larger excess meets its limit and the torque vector keeps its "
                                             "direction (beyond the paper)",
                            choices=("per_joint", "direction"))
    prefilter_s: float = param(0.0, doc="duration of the minimum-jerk shaping of reference steps (s), 0 = off",
                               lo=0, hi=5)
    torque_rate_limit_nm: float = param(0.0, doc="largest motor-torque change per control period (N·m), "
                                                 "0 = off", lo=0, hi=1000)

    def __post_init__(self):
        check_ranges(self)
        if self.horizon_nc > self.horizon_np:
            raise ValueError(f"horizon_nc: expected <= horizon_np ({self.horizon_np}), got {self.horizon_nc}")
