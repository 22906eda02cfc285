"""The torque sensor's feed-forward in the control step: what it adds, what the ESO is left with,
and the fall-back to ESO-only control when the sensor is lost (in process; the bus version is
tests/test_rehearse_sensor.py)."""
import dataclasses

import numpy as np
import pytest

from exohil.design.gains_builder import compute_gains
from exohil.firmware.registry import CONTROLLERS
from exohil.firmware.step_program import controller_program
from exohil.firmware.arith.runtime import CompiledProgram
from exohil.model.leg_params import LegParams
from exohil.plant.torque_sensor import TorqueSensorParams
from exohil.scenario.loader import ScenarioError, parse_scenario
from exohil.tools.rig.closed_loop import make_controller, run_closed_loop, trace_metrics


def with_sensor(scenario, **sensor):
    return scenario.with_section(torque_sensor=TorqueSensorParams(present=True, **sensor))


def test_the_measured_torque_is_added_at_the_joints_and_taken_out_of_the_law():
    # two programs of the same gains, with and without the sensor input: the motor torques
    # differ by exactly the measured torques, and the law's state evolves the same
    params = CONTROLLERS["eso_mpc_sensor"].default_params(0.01, "next_sync")
    plain = dataclasses.replace(params, torque_sensor_ff=False)
    g_sensor, g_plain = (compute_gains("eso_mpc", p, 0.01, with_stability=False) for p in (params, plain))
    runs = [CompiledProgram(controller_program(g, LegParams(), 0.01, (50.0, 25.0)), "float")
            for g in (g_sensor, g_plain)]
    refs = (0.3, 0.301, 0.302, 0.303, 0.304, 0.1, 0.1, 0.1, 0.1, 0.1)
    y = (0.3, 0.2)                              # θ = 0.3 rad, φ = θ − knee flexion = 0.1 rad
    for run in runs:                            # at rest on the reference, as ObserverMpc.reset starts
        run.set_state({"hip_z1": 0.3, "hip_x1_prev": 0.3, "knee_z1": 0.1, "knee_x1_prev": 0.1})
    with_ff = runs[0].run(y + (1.5, -0.75) + refs)
    without = runs[1].run(y + refs)
    out0, out1 = runs[0].output_values(with_ff), runs[1].output_values(without)
    assert abs(out1["hip_out"]) < 40 and abs(out1["knee_out"]) < 20            # not at a limit
    assert out0["hip_out"] - out1["hip_out"] == pytest.approx(1.5, abs=1e-12)
    assert out0["knee_out"] - out1["knee_out"] == pytest.approx(-0.75, abs=1e-12)
    assert runs[0].state_values() == pytest.approx(runs[1].state_values(), abs=1e-12)


def test_a_controller_that_reads_the_sensor_needs_one_on_the_bus():
    with pytest.raises(ScenarioError, match=r"reads the torque sensor: expected \[torque_sensor\] present = true"):
        parse_scenario({"controller": {"name": "eso_mpc_sensor"}}, "s.toml")


def test_the_sensor_feed_forward_tracks_better_than_the_eso_alone(short_gait):
    s = with_sensor(short_gait)
    sensor = trace_metrics(run_closed_loop(s, make_controller(s, "eso_mpc_sensor")), s)
    eso = trace_metrics(run_closed_loop(s, make_controller(s, "eso_mpc")), s)
    for j in ("hip", "knee"):
        assert sensor[j]["mu_deg"] < 0.7 * eso[j]["mu_deg"], (sensor[j]["mu_deg"], eso[j]["mu_deg"])


class SensorCut:
    """The scenario's controller, with the sensor's samples withheld over periods [start, end)."""

    def __init__(self, controller, start, end):
        self.c, self.start, self.end = controller, start, end
        self.name, self.uses_torque_sensor = controller.name, True

    def reset(self, measured):
        self.c.reset(measured)

    def step(self, k, measured, sample=None):
        return self.c.step(k, measured, None if self.start <= k < self.end else sample)

    def diagnostics(self):
        return self.c.diagnostics()


LOSS_AT = 236              # the largest interaction torque at the joints in [100, 300) of the default gait


def test_losing_the_sensor_mid_run_falls_back_to_eso_only_without_a_kick_or_a_stop(short_gait):
    s = with_sensor(short_gait.with_section(gait=dataclasses.replace(short_gait.gait, cycles=3)), noise_std_nm=0.0)
    full = run_closed_loop(s, make_controller(s, "eso_mpc_sensor"))
    cut = run_closed_loop(s, SensorCut(make_controller(s, "eso_mpc_sensor"), LOSS_AT, LOSS_AT + 150))
    lost = cut.diagnostics["sensor_lost"]
    assert lost[LOSS_AT + 1] == 0 and lost[LOSS_AT + 2] == 1    # held through 2 missing samples, lost at the 3rd
    # the withdrawal fades: torque steps after the loss as small as the uncut run's there (withdrawn
    # at once, the 1.0 / 1.8 N·m fed forward would step the torques by more)
    window = slice(LOSS_AT, LOSS_AT + 50)
    step_cut = np.abs(np.diff(cut.applied_nm[window], axis=0)).max(axis=0)
    step_full = np.abs(np.diff(full.applied_nm[window], axis=0)).max(axis=0)
    assert np.all(step_cut <= 1.1 * step_full + 0.1), (step_cut, step_full)
    # ESO-only while it is lost: still tracking as eso_mpc does (no stop), worse than with the sensor
    err = np.degrees(np.abs(cut.error_rad))
    eso = run_closed_loop(s, make_controller(s, "eso_mpc"))
    during = slice(LOSS_AT + 50, LOSS_AT + 150)
    assert np.all(err[during].max(axis=0) < 1.5 * np.degrees(np.abs(eso.error_rad))[during].max(axis=0))
    assert err[during].mean() > np.degrees(np.abs(full.error_rad))[during].mean()
    assert np.all(np.isfinite(cut.applied_nm))
    assert cut.diagnostics["sensor_weight"][-1] == 1.0                # it came back and faded in
