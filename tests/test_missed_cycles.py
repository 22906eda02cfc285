"""Missed feedback: the law advances on its own prediction and re-joins without a kick."""
import dataclasses

import numpy as np
import pytest

from exohil.tools.rig.closed_loop import make_controller, run_closed_loop
from exohil.scenario.loader import load_scenario

SKIP_AT = 600        # mid-swing of the first gait cycle (1.2 s at the default 2 ms)


def replay(scenario, measured, skipped=(), step_on_miss=True):
    """The firmware's law re-run on recorded measurements; at the cycles in ``skipped`` the
    sample is missing (the firmware's ``step(k, None)``), or, with ``step_on_miss=False``, the
    law is not stepped at all (what the firmware did before)."""
    c = make_controller(scenario)
    out, last = [], (0.0, 0.0)
    for k, y in enumerate(measured):
        if k == 0:
            c.reset(tuple(y))
        if k in skipped:
            if step_on_miss:
                last = c.step(k, None)
        else:
            last = c.step(k, tuple(y))
        out.append(last)
    return np.array(out)


@pytest.fixture(scope="module", params=[0.0, 0.01], ids=["no-noise", "noise-0.01deg"])
def recorded(request):
    """One gait cycle of the default rig (eso_mpc, next_sync), with and without encoder noise."""
    s = load_scenario(None)
    s = s.with_section(gait=dataclasses.replace(s.gait, cycles=1),
                       sensors=dataclasses.replace(s.sensors, noise_std_deg=request.param))
    return s, run_closed_loop(s)


@pytest.mark.parametrize("missing", [1, 2])
def test_a_missed_sample_changes_the_following_commands_by_less_than_a_normal_cycle_step(recorded, missing):
    s, tr = recorded
    normal = replay(s, tr.measured_rad)
    assert np.array_equal(normal, tr.command_nm)                 # the replay reproduces the run
    # the bound: the largest cycle-to-cycle change of the normal run after its start-up (k >= 50)
    largest_step = np.max(np.abs(np.diff(tr.command_nm[50:], axis=0)), axis=0)  # per joint, N·m
    skipped = set(range(SKIP_AT, SKIP_AT + missing))
    with_miss = replay(s, tr.measured_rad, skipped)
    after = np.abs(with_miss[SKIP_AT:] - normal[SKIP_AT:])
    assert np.all(after.max(axis=0) <= largest_step), (after.max(axis=0), largest_step)
    print(f"missing {missing}: largest change after the gap {after.max(axis=0)} N·m, "
          f"largest normal cycle step {largest_step} N·m")
    # not stepping the law through the gap (the old firmware) kicks far beyond what stepping does
    # (at 2 ms with 0.01° noise the normal cycle step is noise-driven and larger than the kick)
    held = replay(s, tr.measured_rad, skipped, step_on_miss=False)
    assert np.all(np.abs(held[SKIP_AT:] - normal[SKIP_AT:]).max(axis=0) > 3 * after.max(axis=0))


def test_a_missed_sample_in_fixed_point_steps_on_the_integer_prediction(recorded):
    s, tr = recorded
    c = make_controller(s, arith="fixed")
    c.reset(tuple(tr.measured_rad[0]))
    c.step(0, tuple(tr.measured_rad[0]))
    predicted = c._predicted
    hip, knee = c.step(1, None)
    assert np.isfinite(hip) and np.isfinite(knee) and c._predicted != predicted
