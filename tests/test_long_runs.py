"""Runs longer than the scenario's reference (a soak): the reference is extended, the gait
keeps repeating, and a length it cannot reach is a one-line error."""
import dataclasses

import numpy as np
import pytest

from exohil.model.reference import build_reference
from exohil.scenario.loader import ScenarioError
from exohil.tools.rig.closed_loop import control_steps, make_controller, run_closed_loop, trace_metrics


def test_a_run_longer_than_the_gait_extends_it_and_keeps_walking(scenario):
    short = scenario.with_section(gait=dataclasses.replace(scenario.gait, cycles=1))
    per_cycle = round(short.gait.period_s / short.run.ts_s)
    s = short.with_cycles(2 * per_cycle + 30)
    assert s.gait.cycles == 3 and control_steps(s) == 2 * per_cycle + 30
    ref = build_reference(s)
    t = np.arange(0, 2 * per_cycle) * s.run.ts_s
    first, second = (np.array([ref.sample(x)[0] for x in t[i * per_cycle:(i + 1) * per_cycle]]) for i in (0, 1))
    assert np.allclose(first, second)                      # the gait repeats
    m = trace_metrics(run_closed_loop(s, make_controller(s)), s)
    assert np.isfinite(m["hip"]["Me_deg"]) and m["hip"]["Me_deg"] < 5.0 and m["knee"]["Me_deg"] < 10.0


def test_a_shorter_run_leaves_the_reference_alone(scenario):
    assert scenario.with_cycles(30).gait == scenario.gait


def test_a_run_longer_than_any_reference_is_one_line(scenario):
    with pytest.raises(ScenarioError, match=r"--cycles 999999999: longer than the reference can be made"):
        scenario.with_cycles(999_999_999)
