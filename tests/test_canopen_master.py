"""A foreign CANopen master against exohil's plant: ``canopen``'s BaseNode402 with our EDS over
the embedded bus drives the emulated drive through SDO, NMT, SYNC and PDOs with its own CiA 402
logic."""
import threading
import time

import canopen
import pytest

from exohil.bus.eds import eds_path

pytestmark = [pytest.mark.slow]   # docs/architecture.md, "Tests"

TS = 0.01          # the master's SYNC period (a Python thread keeps 10 ms better than the rig's 2 ms)


@pytest.fixture(params=["exohil", "minimal", "akd"])
def drive(request, tmp_path, canopen_plant):
    scenario = tmp_path / "s.toml"
    scenario.write_text(f"[run]\nts_s = {TS}\nsubsteps = 10\n[gait]\ncycles = 1\n[drives]\nprofile = \"{request.param}\"\n")
    with canopen_plant(scenario) as network:
        nodes = [canopen.BaseNode402(n, str(eds_path())) for n in (1, 2)]
        for node in nodes:
            network.add_node(node)
        end = time.monotonic() + 30
        while time.monotonic() < end:                        # the plant is up when it answers SDO
            try:
                nodes[0].sdo[0x1000].raw
                break
            except canopen.SdoCommunicationError:
                time.sleep(0.2)
        yield network, nodes


class Ticker:
    """SYNC and RPDO1 every period from the master's side (python-can-remote's periodic sends
    do not work with python-can 4, so a thread does it), bounded by count."""

    def __init__(self, network, nodes, periods=2000):
        self.network, self.nodes, self.periods = network, nodes, periods
        self.stop = threading.Event()
        self.thread = threading.Thread(target=self.run, daemon=True)
        self.sent = 0                      # SYNCs sent: the drives' time (a loaded runner sends them late)

    def run(self):
        for _ in range(self.periods):
            if self.stop.is_set():
                return
            for node in self.nodes:
                node.rpdo[1].transmit()
            self.network.sync.transmit()
            self.sent += 1
            time.sleep(TS)

    def wait_periods(self, n: int, timeout_s: float = 60.0) -> None:
        """Until ``n`` more SYNC periods went out (the drives' time, not the wall clock's)."""
        target, end = self.sent + n, time.monotonic() + timeout_s
        while self.sent < target and time.monotonic() < end and self.thread.is_alive():
            time.sleep(0.01)
        assert self.sent >= target, f"{self.sent - target + n} of {n} SYNC periods in {timeout_s:g} s"

    def __enter__(self):
        self.thread.start()
        return self

    def __exit__(self, *exc):
        self.stop.set()
        self.thread.join(5)


def test_canopen_base_node_402_enables_the_drives_and_a_torque_moves_the_leg(drive):
    network, nodes = drive
    hip = nodes[0]
    assert hip.sdo[0x1000].raw == 0x00020192
    try:
        rated_mnm = hip.sdo[0x6076].raw
    except canopen.SdoAbortedError as err:                        # the akd profile has no 6076h
        assert err.code == 0x06020000
        rated_mnm = 25000                                          # the scenario's, as our firmware falls back
    assert rated_mnm == 25000
    assert hip.sdo[0x6061].raw == 0                               # out of the box: no mode
    for node in nodes:
        node.setup_402_state_machine()                            # reads the PDO mapping by SDO
        node.op_mode = "CYCLIC SYNCHRONOUS TORQUE"
        assert node.sdo[0x6061].raw == 10
        try:
            node.sdo[0x6072].raw = 2000
        except canopen.SdoAbortedError as err:                    # minimal: at most 1000 ‰; akd: none
            assert err.code in (0x06090031, 0x06020000)
            if err.code == 0x06090031:
                node.sdo[0x6072].raw = 1000
        node.sdo[0x60C2][1].raw = round(TS * 1000)                 # the SYNC period, in ms (index −3)
        node.rpdo[1]["Target torque"].raw = 0
    network.nmt.state = "OPERATIONAL"                             # canopen's SYNC has no counter: 1019h = 0
    with Ticker(network, nodes) as ticker:
        for node in nodes:
            node.state = "OPERATION ENABLED"                      # canopen's own 402 sequence
        assert [n.state for n in nodes] == ["OPERATION ENABLED"] * 2
        before = hip.sdo[0x6064].raw
        hip.rpdo[1]["Target torque"].raw = 1000                   # 25 N·m of hip flexion torque
        ticker.wait_periods(50)                                   # 0.5 s of the drives' time
        assert hip.sdo[0x6064].raw - before > 2 ** 20 * 5 / 360   # more than 5° of hip flexion
        assert hip.sdo[0x6077].raw == 1000                        # the torque actual is the set-point
        hip.controlword = 0x0002                                  # quick stop
        ticker.wait_periods(20)
        assert hip.state in ("QUICK STOP ACTIVE", "SWITCH ON DISABLED")
        assert hip.sdo[0x6077].raw == 0


def test_a_drive_remapped_by_canopen_to_a_layout_it_does_not_support_refuses_nmt_start(drive):
    """canopen's own CiA 301 remapping (PdoMap.save: COB-ID invalid, count 0, entries, count,
    COB-ID valid) is accepted SDO by SDO; the drive then refuses NMT start with EMCY 0x6320 and
    stays pre-operational, while the drive left at its layout starts."""
    network, nodes = drive
    hip, knee = nodes
    for node in nodes:
        node.sdo[0x60C2][1].raw = round(TS * 1000)
        node.tpdo.read()
    hip.tpdo[2].clear()
    hip.tpdo[2].add_variable(0x6077)                              # torque actual instead of velocity
    hip.tpdo[2].enabled = True
    hip.tpdo[2].save()
    assert [hip.sdo[0x1A01][i].raw for i in range(2)] == [1, 0x60770010]
    states = {}
    for node in nodes:
        node.nmt.add_heartbeat_callback(lambda state, n=node.id: states.__setitem__(n, state))
        node.sdo[0x1017].raw = 50                                 # heartbeats, to see the NMT states
    network.nmt.state = "OPERATIONAL"
    end = time.monotonic() + 5
    while (states.get(1) is None or states.get(2) != 5 or not hip.emcy.active) and time.monotonic() < end:
        time.sleep(0.05)
    assert states == {1: 0x7F, 2: 0x05}                           # hip stays pre-operational
    assert [e.code for e in hip.emcy.active] == [0x6320] and knee.emcy.active == []
