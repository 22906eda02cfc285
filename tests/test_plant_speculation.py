"""The plant integrates a ``next_sync`` period ahead, right after its TPDOs (so the next SYNC's
answer does not wait for the RK4 steps), and uses that only when nothing changed meanwhile."""
from exohil.bus.codec import Codec
from exohil.dbc.cia402 import DriveState
from exohil.dbc.drive_objects import CST_MODE
from exohil.plant.node import PlantNode
from exohil.scenario.loader import load_scenario


def enabled_node():
    node = PlantNode(load_scenario(None), Codec(), lambda frame: None)
    for d in node.drives.values():
        d.state, d.mode = DriveState.OPERATION_ENABLED, CST_MODE
    node.k = 0
    node.schedule.in_force = node.schedule.latest = (4.0, -2.5)         # N·m in force for [k, k+1]
    return node


def test_a_period_integrated_ahead_gives_the_same_state_to_the_last_bit():
    ahead, plain = enabled_node(), enabled_node()
    for _ in range(3):
        ahead.speculate()
        for node in (ahead, plain):
            node.integrate(node.schedule.period(node.s.run.ts_s))
    assert ahead.speculated_periods == 3 and plain.speculated_periods == 0
    assert ahead.plant.state == plain.plant.state and ahead.plant.t_s == plain.plant.t_s
    assert ahead.plant.state != enabled_node().plant.state                  # it moved


def test_a_drive_that_faults_meanwhile_makes_the_plant_integrate_again():
    ahead, plain = enabled_node(), enabled_node()
    ahead.speculate()
    for node in (ahead, plain):
        node.drives["Knee"].state = DriveState.FAULT                      # torque off before the next SYNC
        node.integrate(node.schedule.period(node.s.run.ts_s))
    assert ahead.speculated_periods == 0
    assert ahead.plant.state == plain.plant.state
