"""The start from the leg's actual pose, and the orderly end of a run."""
import dataclasses
import json

import can
import numpy as np
import pytest

from exohil.bus.codec import Codec
from exohil.bus.connect import BusConfig
from exohil.dbc.cia402 import NmtCommand
from exohil.model.reference import build_reference
from exohil.tools.rig.closed_loop import make_controller, run_closed_loop
from exohil.tools.rig.rehearsal import rehearse
from exohil.tools.rig.options import Recording, RehearsalOptions
from exohil.scenario.loader import load_scenario

pytestmark = [pytest.mark.slow, pytest.mark.bus]   # docs/architecture.md, "Tests"

# held still until enabled: the start pose is the one the firmware finds at k = 0
POSES = {"30deg-off": dict(hip_offset_deg=-30.0, knee_offset_deg=30.0, hold_until_enabled=True),
         "hanging": dict(start="hanging", hold_until_enabled=True)}


def at_limit_cycles(scenario, trace):
    return (np.abs(trace.applied_nm) >= np.array(scenario.actuators.limits_nm) - 1e-9).sum(axis=0)


@pytest.mark.parametrize("pose", POSES)
@pytest.mark.parametrize("name", ["eso_mpc", "pid"])
def test_a_start_away_from_the_reference_reaches_it_without_touching_a_torque_limit(short_gait, pose, name):
    s = short_gait.with_section(plant=dataclasses.replace(short_gait.plant, **POSES[pose]))
    assert s.run.start_blend_s == 1.0
    tr = run_closed_loop(s, make_controller(s, name))
    assert list(at_limit_cycles(s, tr)) == [0, 0]
    after = tr.t_s >= 1.5                       # the blend is over: tracked as from the reference pose
    normal = run_closed_loop(short_gait, make_controller(short_gait, name))
    worst = np.max(np.abs(np.degrees(normal.error_rad[after])))
    assert np.max(np.abs(np.degrees(tr.error_rad[after]))) < 1.2 * worst + 0.5
    # without the blend the same start commands a torque limit within the first cycles
    cold = s.with_section(run=dataclasses.replace(s.run, start_blend_s=0.0))
    tr = run_closed_loop(cold, make_controller(cold, name))
    assert np.any(np.abs(tr.applied_nm[:5]) >= np.array(s.actuators.limits_nm) - 1e-9)


@pytest.fixture(scope="module")
def offset_rehearsal(tmp_path_factory):
    """Over the bus: the leg released 30° from the reference (hip −30°, knee +30°), one gait
    cycle, the plant kept running past the drives' heartbeat consumer time after the end."""
    out = tmp_path_factory.mktemp("offset")
    path = out / "offset.toml"
    path.write_text("[gait]\ncycles = 1\n[plant]\nhip_offset_deg = -30.0\nknee_offset_deg = 30.0\n"
                    "hold_until_enabled = true\n")
    scenario = load_scenario(path)
    result = rehearse(scenario, RehearsalOptions(BusConfig(None, None, None, "embedded"), out, str(path),
                                                 recording=Recording(rerun=False),
                                                 linger_s=scenario.drives.controller_timeout_s + 0.4))
    return scenario, out, result


def test_a_rehearsal_from_30_degrees_off_runs_to_the_end_without_a_trip_or_a_saturated_torque(offset_rehearsal):
    scenario, out, result = offset_rehearsal
    fw = json.loads((out / "firmware.json").read_text())
    assert fw["state"] == "DONE" and fw["faults"] == "" and result["exit_codes"]["firmware"] == 0
    plant = np.load(out / "plant_trace.npz")
    reference = build_reference(scenario).sample(0.0)[0]
    assert np.degrees(plant["true_rad"][0] - reference) == pytest.approx([-30.0, 30.0], abs=0.01)
    applied = plant["applied_nm"][:1000]
    assert np.all(np.abs(applied) < np.array(scenario.actuators.limits_nm) - 1e-9)


def test_the_run_ends_with_zero_torque_shutdown_and_pre_operational_and_no_drive_faults(offset_rehearsal):
    _, out, result = offset_rehearsal
    codec = Codec()
    events = []                     # (what, ...) in bus order after the last cycle's commands
    for f in can.LogReader(str(out / "bus.log")):
        name, v = codec.decode(f)
        if name == "RPDO1_Hip":
            events.append(("rpdo", int(v["Controlword_Hip"]), v["TargetTorque_Hip"]))
        elif name == "NMT":
            events.append(("nmt", int(v["NmtCommand"]), int(v["NmtNodeId"])))
        elif name == "HB_Controller":
            events.append(("hb", int(v["NmtState_Controller"])))
        elif name.startswith("EMCY_"):
            events.append(("emcy", name))
    rpdo = [i for i, e in enumerate(events) if e[0] == "rpdo"]
    last_two = [events[i] for i in rpdo[-2:]]
    assert last_two == [("rpdo", 0x000F, 0), ("rpdo", 0x0006, 0)]     # zero torque enabled, then Shutdown
    nmt = [i for i, e in enumerate(events) if e[0] == "nmt" and e[1] == NmtCommand.ENTER_PRE_OPERATIONAL]
    assert [events[i][2] for i in nmt] == [1, 2] and nmt[0] > rpdo[-1]
    assert not [e for e in events[nmt[0]:] if e[0] == "hb" and e[1] == 0x05]   # no operational heartbeat after
    assert not [e for e in events if e[0] == "emcy"]                 # no drive faulted, 0.9 s after the end
    end = result["plant"]["end_sequence"]
    assert all(end[j]["orderly"] for j in ("Hip", "Knee")), end
    assert result["plant"]["emcy_sent"] == 0
    assert result["plant"]["cycles"] == 1000 < result["plant"]["recorded_cycles"]   # metrics over the run only


def test_a_leg_left_free_falls_during_the_enable_sequence_as_in_process(short_gait):
    """Until the drives are enabled the leg falls under gravity, unpowered, for the enable
    sequence's SYNC periods: the firmware finds it moved at k = 0, and the in-process loop
    models the same periods. Held (the paper's set-up), it starts exactly at its pose."""
    from exohil.firmware.cia402_master import ENABLE_PERIODS
    s = short_gait.with_section(plant=dataclasses.replace(short_gait.plant, at_rest=True))
    held = s.with_section(plant=dataclasses.replace(s.plant, hold_until_enabled=True))
    free_tr, held_tr = run_closed_loop(s), run_closed_loop(held)
    start = np.array(build_reference(s).sample(0.0)[0])
    assert np.max(np.abs(held_tr.true_rad[0] - start)) < 1e-12
    moved = np.degrees(free_tr.true_rad[0] - start)
    assert ENABLE_PERIODS == 3 and 0.01 < np.max(np.abs(moved)) < 5.0, moved     # 30 ms of fall, at rest
