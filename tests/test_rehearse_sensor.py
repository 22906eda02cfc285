"""The torque sensor node over the bus, end to end: the firmware reads it as the in-process loop
does, rides through its loss on ESO-only control, and a foreign CANopen master (``canopen``)
manages it by NMT and sees its heartbeat. Every wait is bounded in time."""
import json
import time

import canopen
import can
import numpy as np
import pytest

from exohil.bus.codec import Codec
from exohil.bus.connect import BusConfig
from exohil.dbc.cia402 import SENSOR_NODE_ID
from exohil.scenario.loader import load_scenario
from exohil.tools.rig.closed_loop import make_controller, run_closed_loop
from exohil.tools.cli.main import main
from exohil.tools.rig.rehearsal import rehearse
from exohil.tools.rig.options import Recording, RehearsalOptions

pytestmark = [pytest.mark.slow, pytest.mark.bus]   # docs/architecture.md, "Tests"

SENSOR_SCENARIO = '[gait]\ncycles = 1\n[controller]\nname = "eso_mpc_sensor"\n[torque_sensor]\npresent = true\n'


def sensor_rehearsal(out, extra=""):
    path = out / "sensor.toml"
    path.write_text(SENSOR_SCENARIO + extra)
    scenario = load_scenario(path)
    rehearse(scenario, RehearsalOptions(BusConfig(None, None, None, "embedded"), out, str(path),
                                        recording=Recording(rerun=False)))
    return scenario


def test_the_firmware_reads_the_sensor_on_the_bus_as_the_in_process_loop_does(tmp_path):
    scenario = sensor_rehearsal(tmp_path)
    plant = np.load(tmp_path / "plant_trace.npz")
    same_wire = run_closed_loop(scenario, make_controller(scenario), permille_torque=True)
    assert np.max(np.abs(plant["true_rad"][:1000] - same_wire.true_rad)) == 0.0
    fw = json.loads((tmp_path / "firmware.json").read_text())
    assert fw["state"] == "DONE"
    assert fw["torque_sensor"] == {"state": "active", "weight": 1.0, "losses": 0, "rejected_samples": 0,
                                   "missing_samples": 0, "late_frames": 0}
    codec = Codec()
    names = [d[0] for d in (codec.decode(m) for m in can.LogReader(str(tmp_path / "bus.log"))) if d]
    assert names.count("TPDO1_Sensor") >= 1000 and "HB_Sensor" in names and "DIAG_Sensor" in names
    assert main(["replay", str(tmp_path)]) == 0                      # the sensor's frames replay bit for bit


def test_a_sensor_that_goes_silent_mid_run_costs_its_feed_forward_not_the_run(tmp_path):
    sensor_rehearsal(tmp_path, '[fault]\nkind = "drop"\nmessage = "TPDO1_Sensor"\nat_cycle = 80\ncycles = 40\n')
    fw = json.loads((tmp_path / "firmware.json").read_text())
    assert fw["state"] == "DONE" and fw["fault_list"] == []
    assert fw["torque_sensor"]["losses"] == 1 and fw["torque_sensor"]["missing_samples"] == 40
    assert fw["torque_sensor"]["state"] == "active"                 # back after the fault ended


def test_a_foreign_nmt_master_starts_the_sensor_and_reads_its_heartbeat(tmp_path, canopen_plant):
    scenario = tmp_path / "s.toml"
    scenario.write_text(SENSOR_SCENARIO)
    with canopen_plant(scenario) as network:
        node = canopen.RemoteNode(SENSOR_NODE_ID, canopen.ObjectDictionary())
        network.add_node(node)
        node.nmt.state = "RESET COMMUNICATION"
        node.nmt.wait_for_bootup(timeout=30)
        node.nmt.wait_for_heartbeat(timeout=2)
        assert node.nmt.state == "PRE-OPERATIONAL"
        for state in ("OPERATIONAL", "STOPPED"):
            node.nmt.state = state
            end = time.monotonic() + 5
            while node.nmt.state != state and time.monotonic() < end:
                node.nmt.wait_for_heartbeat(timeout=2)
            assert node.nmt.state == state
