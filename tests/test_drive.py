"""The emulated CiA 402 drive and the controller's enable sequence."""
import pytest

from exohil.dbc.cia402 import Controlword, DriveState, NmtCommand, NmtState, state_from_statusword
from exohil.firmware.cia402_master import next_controlword
from exohil.dbc.drive_objects import CST_MODE
from exohil.plant.drive import Drive


def operational():
    d = Drive(1, 50.0)
    d.mode = CST_MODE                                # as a master configures it by SDO
    d.nmt_command(NmtCommand.START, 0)
    return d


def test_enable_sequence_and_torque_only_in_operation_enabled():
    d = operational()
    seen = [state_from_statusword(d.statusword())]
    d.set_target(10.0)
    for cw in (Controlword.SHUTDOWN, Controlword.SWITCH_ON):
        d.controlword(cw)
        seen.append(state_from_statusword(d.statusword()))
        assert d.torque_nm() == 0.0
    d.controlword(Controlword.ENABLE_OPERATION)
    seen.append(state_from_statusword(d.statusword()))
    assert seen == [DriveState.SWITCH_ON_DISABLED, DriveState.READY_TO_SWITCH_ON, DriveState.SWITCHED_ON,
                    DriveState.OPERATION_ENABLED]
    assert d.torque_nm() == 10.0
    d.set_target(80.0)
    assert d.torque_nm() == 50.0                      # clamped to the drive's peak


def test_enable_operation_from_switch_on_disabled_is_refused():
    d = operational()
    d.controlword(Controlword.ENABLE_OPERATION)
    assert d.state == DriveState.SWITCH_ON_DISABLED


def test_quick_stop_zeroes_torque_and_fault_needs_a_reset_edge():
    d = operational()
    for cw in (6, 7, 15):
        d.controlword(cw)
    d.set_target(5.0)
    d.controlword(Controlword.QUICK_STOP)
    assert d.state == DriveState.QUICK_STOP_ACTIVE and d.torque_nm() == 0.0
    assert d.fault(0x5530)
    d.controlword(Controlword.FAULT_RESET | 0)        # first word with bit 7: rising edge from 0x0002
    assert d.state == DriveState.SWITCH_ON_DISABLED
    assert d.fault(0x5530)
    d.controlword(Controlword.FAULT_RESET)            # bit 7 still high: no edge, stays in Fault
    assert d.state == DriveState.FAULT
    d.controlword(Controlword.DISABLE_VOLTAGE)
    d.controlword(Controlword.FAULT_RESET)
    assert d.state == DriveState.SWITCH_ON_DISABLED


def test_heartbeat_loss_faults_the_drive_in_any_state_even_one_released_to_pre_operational():
    d = operational()                                # NMT operational, switch on disabled
    assert d.heartbeat_lost() and d.state == DriveState.FAULT and d.fault_code == 0x8130
    d = operational()
    for cw in (6, 7, 15):
        d.controlword(cw)
    assert d.heartbeat_lost() and d.state == DriveState.FAULT
    released = operational()
    for cw in (6, 7, 15, 6):                         # enabled, then Shutdown
        released.controlword(cw)
    released.nmt_command(NmtCommand.ENTER_PRE_OPERATIONAL, 0)
    assert released.state == DriveState.READY_TO_SWITCH_ON      # released in order: no fault yet
    assert released.heartbeat_lost() and released.state == DriveState.FAULT   # CiA 301: the consumer
    assert not released.heartbeat_lost()                        # runs in pre-operational; once per loss
    enabled_in_pre_op = operational()
    for cw in (6, 7, 15):
        enabled_in_pre_op.controlword(cw)
    enabled_in_pre_op.nmt_command(NmtCommand.ENTER_PRE_OPERATIONAL, 0)
    assert enabled_in_pre_op.state == DriveState.FAULT          # leaving operational while powered faults
    switched_on = operational()
    for cw in (6, 7):
        switched_on.controlword(cw)
    switched_on.nmt = NmtState.PRE_OPERATIONAL        # (as if it had never been started)
    assert switched_on.heartbeat_lost()               # a powered stage faults in any NMT state


@pytest.mark.parametrize("command", [NmtCommand.STOP, NmtCommand.ENTER_PRE_OPERATIONAL])
def test_nmt_stop_or_pre_operational_while_enabled_faults_the_drive_with_no_torque(command):
    d = operational()
    for cw in (6, 7, 15):
        d.controlword(cw)
    d.set_target(10.0)
    assert d.torque_nm() == 10.0
    d.nmt_command(command, 0)
    assert d.state == DriveState.FAULT and d.torque_nm() == 0.0 and d.take_emcy() == 0x8100
    assert d.take_emcy() is None                      # one EMCY per fault
    d.nmt_command(NmtCommand.START, 0)
    d.controlword(15)
    assert d.torque_nm() == 0.0                       # only a fault reset and the sequence bring it back


def test_quick_stop_ends_in_switch_on_disabled_and_a_flood_of_enable_words_does_not_re_enable():
    d = operational()
    for cw in (6, 7, 15):
        d.controlword(cw)
    d.controlword(Controlword.QUICK_STOP)
    assert d.state == DriveState.QUICK_STOP_ACTIVE
    d.controlword(Controlword.ENABLE_OPERATION)        # transition 16 is not allowed (605Ah = 2)
    d.on_sync()
    assert d.state == DriveState.SWITCH_ON_DISABLED
    for _ in range(100):
        d.controlword(Controlword.ENABLE_OPERATION)
        d.on_sync()
    assert d.state == DriveState.SWITCH_ON_DISABLED and d.torque_nm() == 0.0


def test_nmt_states_and_addressing():
    d = Drive(2, 25.0)
    assert d.nmt == NmtState.PRE_OPERATIONAL and not d.pdo_active
    d.nmt_command(NmtCommand.START, 1)               # addressed to the other node
    assert not d.pdo_active
    d.nmt_command(NmtCommand.START, 2)
    assert d.pdo_active
    assert d.nmt_command(NmtCommand.RESET_NODE, 0) and d.nmt == NmtState.PRE_OPERATIONAL


@pytest.mark.parametrize("start", ["fresh", "fault"])
def test_master_sequence_brings_a_drive_to_operation_enabled(start):
    d = operational()
    if start == "fault":
        d.fault(0x6100)
    last = 0
    for _ in range(8):
        state = state_from_statusword(d.statusword())
        if state == DriveState.OPERATION_ENABLED:
            break
        last = next_controlword(state, last)
        d.controlword(last)
    assert d.state == DriveState.OPERATION_ENABLED


def test_heartbeats_queued_during_a_plant_stall_are_counted_before_the_consumer_looks():
    """A plant that stalled 0.6 s finds the controller's heartbeats waiting in its receive queue:
    they are handled before the consumer checks the clock, so the drives do not fault."""
    import time
    from exohil.bus.codec import Codec
    from conftest import configure_plant
    from exohil.plant.loop import serve
    from exohil.plant.node import PlantNode
    from exohil.scenario.loader import load_scenario
    codec = Codec()
    s = load_scenario(None)
    node = PlantNode(s, codec, lambda f: None)
    configure_plant(node, codec)                                # as the firmware does at boot
    node.on_frame(codec.encode("NMT", {"NmtCommand": int(NmtCommand.START), "NmtNodeId": 0}), 0.0)
    assert all(d.nmt == NmtState.OPERATIONAL for d in node.drives.values())
    node.last_controller_hb = time.monotonic() - 0.6          # the last one handled before the stall
    hb = codec.encode("HB_Controller", {"NmtState_Controller": int(NmtState.OPERATIONAL)})
    other = codec.encode("HB_Hip", {"NmtState_Hip": int(NmtState.OPERATIONAL)})    # any frame first
    stop = {"now": False}

    class StalledBus:
        def __init__(self):
            self.queue, self.calls = [other, hb, hb], 0

        def recv(self, timeout=None):
            self.calls += 1
            if self.calls > 3 + 3:
                stop["now"] = True
            return self.queue.pop(0) if self.queue else None

        def send(self, frame):
            pass

    serve(node, StalledBus(), s, stop)
    assert all(d.state != DriveState.FAULT for d in node.drives.values())
    assert node.emcy_sent == 0


def test_lockstep_consumer_spares_a_stalled_firmware_but_not_a_dead_one():
    """[drives] lockstep_silence_s: in lock-step the controller's heartbeat is lost when old on
    the wall clock and on the simulated one, or with the SYNCs silent that long (a firmware
    that died); real time judges the wall clock alone."""
    from types import SimpleNamespace
    from exohil.plant.node import PlantNode
    from exohil.scenario.loader import load_scenario
    s = load_scenario(None)
    node = SimpleNamespace(s=s, realtime=False, last_controller_hb=100.0, controller_hb_sync=50, syncs_seen=50,
                           last_sync_seen=100.0)
    age = lambda now: PlantNode.controller_hb_lost(node, now, 0.5)   # noqa: E731
    assert not age(100.4)                                   # young on the wall clock
    assert not age(101.0)                                   # 1 s stalled, no SYNC since: a busy machine
    assert age(100.0 + s.drives.lockstep_silence_s)         # SYNCs silent that long: it died
    node.syncs_seen = 50 + round(0.5 / s.run.ts_s)          # SYNCs came, heartbeats did not: 0.5 s simulated
    assert age(100.6)
    node.syncs_seen, node.realtime = 50, True
    assert age(100.6)                                       # real time: the wall clock alone
