"""The in-process closed loop: plant, encoders and any controller stepped through the
:class:`firmware.controller.Controller` protocol. Deterministic for a given scenario (every
random draw is seeded from it); it is the reference the two-process runs over CAN are checked
against.

Timing per control period k (t = k·Ts): read the encoders → controller step → the drives clamp
the torque → the plant integrates [k·Ts, (k+1)·Ts) under the torques in force, which the drives'
RPDO timing decides (``[drives] rpdo_apply``, ``model/drive_timing.py``: with ``next_sync`` the
torque computed at k acts over [k+1, k+2)), exactly as the plant process does.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Callable

import numpy as np

from exohil.bus.units import permille_to_torque, torque_to_permille
from exohil.design.gains_builder import compute_gains
from exohil.firmware.cia402_master import ENABLE_PERIODS
from exohil.firmware.registry import CONTROLLERS, scenario_controller
from exohil.model.drive_timing import TorqueSchedule, substeps_for
from exohil.model.limits import clamp
from exohil.model.metrics import run_metrics, startup_samples
from exohil.model.reference import GaitReference, build_reference
from exohil.model.torque_demand import torque_need_nm
from exohil.plant.setup import build_plant
from exohil.plant.torque_sensor import build_torque_sensor
from exohil.scenario.loader import Scenario


def control_steps(scenario: Scenario) -> int:
    """Number of control periods of the run."""
    return scenario.run.periods(build_reference(scenario).duration_s)


def make_controller(scenario: Scenario, name: str | None = None, gains=None, arith: str = "float"):
    """Controller ``name`` (default: the scenario's) in arithmetic ``arith``. Observer + MPC
    controllers run on ``gains``; when none are given they are computed here, offline, as
    ``exohil gains`` would."""
    name = name or scenario.controller.name
    params = scenario.params_for(name)
    if gains is None and CONTROLLERS[name].needs_gains:
        gains = compute_gains(name, params, scenario.run.ts_s, with_stability=False,
                              timing=scenario.drives.timing)
    return scenario_controller(scenario, gains, arith, name)


@dataclass
class Trace:
    """Per control period k: time (s), reference, true and measured joint angles (rad), commanded
    and applied motor torques (N·m), each (N, 2) in joint order (hip, knee), the controller's
    diagnostics (name -> (N,) array) and the true human torques τ_t, τ_s (N·m)."""
    t_s: np.ndarray
    reference_rad: np.ndarray
    true_rad: np.ndarray
    measured_rad: np.ndarray
    command_nm: np.ndarray
    applied_nm: np.ndarray
    diagnostics: dict[str, np.ndarray]
    human_nm: np.ndarray

    @property
    def error_rad(self) -> np.ndarray:
        return self.reference_rad - self.true_rad


DIVERGED_STATE = 1e4   # |angle| (rad) or |rate| (rad/s) beyond which a run has diverged


def run_closed_loop(scenario: Scenario, controller=None,
                    progress: Callable[[int, int], None] | None = None, permille_torque: bool = False) -> Trace:
    """Run ``controller`` (default: the scenario's) on the scenario's plant; return the trace.

    ``permille_torque``: apply each command as the drives do over CAN, rounded to ‰ of the
    rated torque ([drives]) before the clamp, so a bus run can be compared like for like."""
    controller = controller or make_controller(scenario)
    reference = build_reference(scenario)
    plant, encoders = build_plant(scenario)
    sensor = build_torque_sensor(scenario, plant.human, reference.duration_s)
    reads_sensor = getattr(controller, "uses_torque_sensor", False)
    if reads_sensor and sensor is None:
        raise ValueError(f"controller {controller.name} reads the torque sensor: expected [torque_sensor] present")
    ts, n = scenario.run.ts_s, control_steps(scenario)
    limits = scenario.actuators.limits_nm
    schedule = TorqueSchedule(scenario.drives.timing)
    arrays = {k: np.zeros((n, 2)) for k in ("reference", "true", "measured", "command", "applied", "human")}
    diag: dict[str, np.ndarray] = {}
    diverged_at = None
    if not scenario.plant.hold_until_enabled:     # the enable sequence's SYNCs, as over the bus
        for _ in range(ENABLE_PERIODS):
            plant.fall(ts, scenario.run.substeps)
    for k in range(n):
        try:
            counts = encoders.counts(*plant.joint_angles_rad())
            measured = encoders.angles_from_counts(*counts)
            if k == 0:
                controller.reset(measured)
            if reads_sensor:
                command = controller.step(k, measured, sensor.sample(k, plant.t_s))
            else:
                command = controller.step(k, measured)
            wire = command
            if permille_torque:
                wire = tuple(permille_to_torque(torque_to_permille(c, r), r)
                             for c, r in zip(command, scenario.drives.rated_nm))
            schedule.received(wire)
            pieces = [(dt, clamp(t_hip, limits[0]), clamp(t_knee, limits[1]))
                      for dt, (t_hip, t_knee) in schedule.period(ts)]
            applied = pieces[-1][1:]
            arrays["reference"][k] = reference.sample(k * ts)[0]
            arrays["true"][k] = plant.joint_angles_rad()
            arrays["measured"][k] = measured
            arrays["command"][k] = command
            arrays["applied"][k] = applied
            arrays["human"][k] = plant.human(plant.t_s)
            for key, value in controller.diagnostics().items():
                diag.setdefault(key, np.zeros(n))[k] = value
            for dt, t_hip, t_knee in pieces:
                plant.step(t_hip, t_knee, dt, substeps_for(dt, ts, scenario.run.substeps))
            if not all(math.isfinite(v) and abs(v) < DIVERGED_STATE for v in plant.state):
                raise OverflowError("plant state left the numeric range")
        except (OverflowError, ValueError, ZeroDivisionError):
            diverged_at = k          # the loop blew up: the rest of the trace is NaN
            break
        if progress is not None:
            progress(k + 1, n)
    if diverged_at is not None:
        for a in arrays.values():
            a[diverged_at + 1:] = np.nan
        if progress is not None:
            progress(n, n)
    return Trace(np.arange(n) * ts, arrays["reference"], arrays["true"], arrays["measured"],
                 arrays["command"], arrays["applied"], diag, arrays["human"])


def trace_metrics(trace: Trace, scenario: Scenario) -> dict:
    """Per-joint metrics of a trace (``model.metrics.run_metrics``; chattering after the start-up)."""
    return run_metrics(trace.error_rad, trace.applied_nm, scenario.actuators.limits_nm, ts_s=scenario.run.ts_s,
                       startup=startup_samples(scenario.run.start_blend_s, scenario.run.ts_s))


def reference_torque_demand_nm(scenario: Scenario, samples: int = 400) -> tuple[float, float]:
    """Peak motor torques (hip, knee) in N·m that the nominal leg needs to follow the gait reference
    exactly, without the human (inverse dynamics over one cycle)."""
    times = np.linspace(0.0, scenario.gait.period_s, samples, endpoint=False)
    return torque_need_nm(scenario.leg, GaitReference(scenario.gait), times, "gait")
