"""Drive timing (CiA 301 RPDO timing) in the plant, and the delay-aware control law designed for it."""
import dataclasses

import numpy as np
import pytest

from exohil.bus.codec import Codec
from exohil.dbc.cia402 import JOINTS, NmtCommand
from exohil.design.gains_builder import compute_gains
from exohil.design.mpc_gain import mpc_gain, prediction_matrices
from exohil.design.discretize import joint_model
from exohil.firmware.gains import GainsError
from exohil.firmware.registry import CONTROLLERS
from exohil.model.drive_timing import DriveTiming
from exohil.plant.node import PlantNode
from conftest import configure_plant
from exohil.tools.rig.closed_loop import make_controller, run_closed_loop, trace_metrics

STEP_AT = 5          # the cycle whose command carries the torque step
STEP_NM = 4.0


def with_timing(scenario, mode, latency_s=0.0005):
    return scenario.with_section(drives=dataclasses.replace(scenario.drives, rpdo_apply=mode,
                                                            rpdo_latency_s=latency_s))


def drive_the_plant(scenario, cycles=10):
    """The plant process's frame handling, fed as a master would: NMT start, the enable sequence,
    then per cycle SYNC and an RPDO1 per drive whose hip torque steps to STEP_NM at cycle STEP_AT."""
    codec, sent = Codec(), []
    node = PlantNode(scenario, codec, sent.append)
    configure_plant(node, codec)
    counter = iter(range(1, 241))
    sync = lambda: codec.encode("SYNC", {"SyncCounter": next(counter)})
    node.on_frame(codec.encode("NMT", {"NmtCommand": int(NmtCommand.START), "NmtNodeId": 0}), 0.0)

    def rpdo(cw, hip_nm):
        for j in JOINTS:
            torque = node_permille(hip_nm if j == "Hip" else 0.0, j)
            node.on_frame(codec.encode(f"RPDO1_{j}", {f"Controlword_{j}": cw, f"TargetTorque_{j}": torque}), 0.0)

    def node_permille(nm, j):
        return round(1000 * nm / node.rated[j])

    for cw in (0x0006, 0x0007, 0x000F):           # the enable sequence, one word per SYNC
        node.on_frame(sync(), 0.0)
        rpdo(cw, 0.0)
    for k in range(cycles + 1):
        node.on_frame(sync(), 0.0)   # k = 0 is the SYNC that sees both enabled
        rpdo(0x000F, STEP_NM if k >= STEP_AT else 0.0)
    trace = node.trace()
    return trace["applied_nm"][:, 0], trace["true_rad"][:, 0]


@pytest.mark.parametrize("mode, first_cycle", [("ideal", STEP_AT), ("on_receipt", STEP_AT),
                                               ("next_sync", STEP_AT + 1)])
def test_a_torque_step_acts_in_the_period_its_timing_mode_says_and_nowhere_else(scenario, mode, first_cycle):
    applied, _ = drive_the_plant(with_timing(scenario, mode))
    expected = np.where(np.arange(len(applied)) >= first_cycle, STEP_NM, 0.0)
    assert applied == pytest.approx(expected)


def test_on_receipt_splits_the_period_at_the_latency(scenario):
    """The angle after the step's period lies between the zero-delay and the one-period-delay
    responses, in proportion to the latency."""
    _, ideal = drive_the_plant(with_timing(scenario, "ideal"))
    _, sync = drive_the_plant(with_timing(scenario, "next_sync"))
    _, half = drive_the_plant(with_timing(scenario, "on_receipt", latency_s=scenario.run.ts_s / 2))
    k = STEP_AT + 1                                 # the sample after the first period with the step
    assert ideal[k] != sync[k]
    assert min(ideal[k], sync[k]) < half[k] < max(ideal[k], sync[k])
    _, zero = drive_the_plant(with_timing(scenario, "on_receipt", latency_s=0.0))
    assert np.array_equal(zero, ideal)


def test_in_process_loop_applies_the_same_timing_as_the_plant(short_gait):
    """With next_sync the torque applied over period k is the command of period k − 1."""
    s = with_timing(short_gait, "next_sync")
    tr = run_closed_loop(s, make_controller(s, "pid"))
    assert np.all(tr.applied_nm[0] == 0.0)
    assert np.array_equal(tr.applied_nm[1:], tr.command_nm[:-1])
    ideal = with_timing(short_gait, "ideal")
    tr = run_closed_loop(ideal, make_controller(ideal, "pid"))
    assert np.array_equal(tr.applied_nm, tr.command_nm)


def delayed_double_integrator_response(x0, v_prev, moves, n_steps, ts, delay_s, b0=1.0):
    """y(k+1..k+n) of ÿ = b0·v integrated in closed form over each constant piece: v(k−1) acts
    for delay_s, then each move for the rest of its period (moves held after the last)."""
    y, rate = x0
    out, before = [], v_prev
    for i in range(n_steps):
        now = moves[min(i, len(moves) - 1)]
        for v, dt in ((before, delay_s), (now, ts - delay_s)):
            y += rate * dt + 0.5 * b0 * v * dt * dt
            rate += b0 * v * dt
        before = now
        out.append(y)
    return np.array(out)


@pytest.mark.parametrize("discretisation", ["zoh"])
def test_delay_aware_gains_equal_a_direct_least_squares_solution_of_the_augmented_problem(discretisation):
    p = dataclasses.replace(CONTROLLERS["eso_mpc"].default_params(0.01, "next_sync"), discretisation=discretisation)
    ts, n, nc = 0.01, p.horizon_np, p.horizon_nc
    g = compute_gains("eso_mpc", p, ts, with_stability=False, timing=DriveTiming("next_sync"))
    # the increments [Δy, Δẏ, Δv(k−1)] follow the same dynamics as [y, ẏ, v(k−1)], driven by
    # Δv; y(k+i) = y(k) + Δy(k+1) + … + Δy(k+i). Predictions by direct simulation:
    def predict(state, dv):
        moves = list(dv) + [0.0] * (n - nc)
        return np.cumsum(delayed_double_integrator_response(state[:2], state[2], moves, n, ts, ts))
    hu = np.column_stack([predict(np.zeros(3), np.eye(nc)[m]) for m in range(nc)])
    hx = np.column_stack([predict(unit, np.zeros(nc)) for unit in np.eye(3)])
    r, q = p.r_hip, p.q_hip
    # min ‖r(Y − X_r)‖² + ‖q ΔV‖² as one stacked least-squares problem per unit right-hand side
    a = np.vstack([r * hu, q * np.eye(nc)])
    k_mpc = np.linalg.lstsq(a, np.vstack([r * np.eye(n), np.zeros((nc, n))]), rcond=None)[0][0]
    assert np.array(g.hip.k_ref) == pytest.approx(k_mpc, rel=1e-8)
    assert np.array(g.hip.k_x) == pytest.approx(k_mpc @ hx[:, :2], rel=1e-8)
    assert g.hip.k_u == pytest.approx(k_mpc @ hx[:, 2], rel=1e-8)
    assert g.hip.k_y == pytest.approx(k_mpc.sum(), rel=1e-8)
    assert g.hip.k_u > 0.1                      # the delayed input matters (0 without delay)


def test_with_zero_delay_the_delay_aware_design_reproduces_the_undelayed_gains():
    p = CONTROLLERS["eso_mpc"].default_params(0.01, "next_sync")
    a = compute_gains("eso_mpc", p, 0.01, with_stability=False, timing=DriveTiming("ideal"))
    b = compute_gains("eso_mpc", dataclasses.replace(p, delay_aware=False), 0.01, with_stability=False,
                      timing=DriveTiming("ideal"))
    assert a.hip == b.hip and a.knee == b.knee and not a.hip.delayed
    h = prediction_matrices(*joint_model(0.01, p.discretisation), p.horizon_np, p.horizon_nc)
    assert np.array(a.hip.k_ref) == pytest.approx(mpc_gain(h, p.r_hip, p.q_hip), abs=0)


def test_the_undelayed_design_is_flagged_unstable_under_next_sync_and_the_leg_diverges(short_gait):
    # the earlier tuned design (q = 1e-3, ω_o = 15.8 rad/s): stable under ideal, not when the
    # drives apply it a period late (the retuned default, ω_o = 10.8, happens to stay below 1)
    name = "eso_mpc"
    earlier = dataclasses.replace(CONTROLLERS[name].default_params(0.01, "next_sync"), q_hip=1e-3, q_knee=1e-3, omega_o_rad_s=15.8)
    undelayed = dataclasses.replace(earlier, delay_aware=False)
    aware_params = dataclasses.replace(earlier, delay_aware=True)
    ideal = compute_gains(name, undelayed, 0.01, timing=DriveTiming("ideal"))
    sync = compute_gains(name, undelayed, 0.01, timing=DriveTiming("next_sync"))
    aware = compute_gains(name, aware_params, 0.01, timing=DriveTiming("next_sync"))
    assert ideal.stability["hip"]["rho_implemented"] < 1.0
    assert sync.stability["hip"]["rho_implemented"] > 1.0            # measured: 1.019
    assert aware.stability["hip"]["rho_implemented"] < 1.0
    s = with_timing(short_gait, "next_sync")
    s = s.with_section(run=dataclasses.replace(s.run, ts_s=0.01, substeps=10))      # the earlier design's 10 ms
    bad = s.with_section(controller=dataclasses.replace(s.controller, params={name: undelayed}))
    m = trace_metrics(run_closed_loop(bad, make_controller(bad, name, sync)), bad)
    assert not m["hip"]["Me_deg"] < 5.0                              # diverges (or NaN)
    fine = s.with_section(controller=dataclasses.replace(s.controller, params={name: aware_params}))
    good = trace_metrics(run_closed_loop(fine, make_controller(fine, name, aware)), fine)
    assert good["hip"]["Me_deg"] < 2.0 and good["knee"]["Me_deg"] < 5.0


def test_gains_designed_for_another_drive_timing_are_refused(short_gait):
    p = short_gait.params_for("eso_mpc")
    ideal_gains = compute_gains("eso_mpc", p, short_gait.run.ts_s, with_stability=False, timing=DriveTiming("ideal"))
    assert ideal_gains.timing["rpdo_apply"] == "ideal"
    same = short_gait.with_params("eso_mpc", p)              # the same parameters under both timings
    with pytest.raises(GainsError, match="rpdo_apply = 'ideal'.*'next_sync'"):
        make_controller(with_timing(same, "next_sync"), "eso_mpc", ideal_gains)
    make_controller(with_timing(same, "ideal"), "eso_mpc", ideal_gains)


def test_a_lost_sync_does_not_stop_the_leg_the_plant_keeps_the_firmwares_k(scenario):
    """The SYNC counter shows a lost SYNC: the plant integrates that period too, with the torque
    that stayed in force (a synchronous RPDO waits for a SYNC to act at)."""
    codec = Codec()
    node = PlantNode(scenario, codec, lambda f: None)
    configure_plant(node, codec)
    node.on_frame(codec.encode("NMT", {"NmtCommand": int(NmtCommand.START), "NmtNodeId": 0}), 0.0)
    counters = iter([1, 2, 3, 4, 5, 6, 8, 9])          # 7 is lost on the bus

    def cycle(cw, hip_nm):
        node.on_frame(codec.encode("SYNC", {"SyncCounter": next(counters)}), 0.0)
        for j in JOINTS:
            permille = round(1000 * (hip_nm if j == "Hip" else 0.0) / node.rated[j])
            node.on_frame(codec.encode(f"RPDO1_{j}", {f"Controlword_{j}": cw, f"TargetTorque_{j}": permille}), 0.0)

    for cw in (0x0006, 0x0007, 0x000F):
        cycle(cw, 0.0)
    for k in range(4):                                 # counters 4, 5, 6 and (after the lost 7) 8
        cycle(0x000F, STEP_NM)
    trace = node.trace()
    assert list(trace["k"]) == [0, 1, 2, 3]            # k = 0 at counter 4; counter 8 ends k = 2 and 3
    assert node.k == 4 and node.plant.t_s == pytest.approx(4 * scenario.run.ts_s)
    assert trace["applied_nm"][2, 0] == trace["applied_nm"][1, 0]          # the lost period: torque held
    assert node.sync_counter_errors == 1


def torque_actual_reports(scenario, commands_permille):
    """The plant fed as a master would (enable, then per cycle SYNC and RPDO1 hip = the next of
    ``commands_permille``); the hip's 6077h in the TPDO1 of each SYNC from k = 0 on (‰)."""
    codec, sent = Codec(), []
    node = PlantNode(scenario, codec, sent.append)
    configure_plant(node, codec)
    counter = iter(range(1, 241))
    node.on_frame(codec.encode("NMT", {"NmtCommand": int(NmtCommand.START), "NmtNodeId": 0}), 0.0)

    def cycle(cw, hip_permille):
        node.on_frame(codec.encode("SYNC", {"SyncCounter": next(counter)}), 0.0)
        for j in JOINTS:
            node.on_frame(codec.encode(f"RPDO1_{j}", {f"Controlword_{j}": cw,
                                                      f"TargetTorque_{j}": hip_permille if j == "Hip" else 0}), 0.0)

    for cw in (0x0006, 0x0007, 0x000F):
        cycle(cw, 0)
    start = len(sent)
    for permille in commands_permille:
        cycle(0x000F, permille)
    reports = [codec.decode(f)[1]["TorqueActual_Hip"] for f in sent[start:] if codec.decode(f)[0] == "TPDO1_Hip"]
    return [int(r) for r in reports]


@pytest.mark.parametrize("mode, lag, shift", [("next_sync", 0, 2), ("on_receipt", 0, 1), ("ideal", 0, 1),
                                              ("next_sync", 1, 3)])
def test_torque_actual_is_the_torque_that_acted_before_the_sync(scenario, mode, lag, shift):
    """TPDO1 at SYNC k reports 6077h sampled at the SYNC: the torque over [k−1, k). Under
    next_sync that is the command sent after SYNC k−2 (it acts from SYNC k−1); on receipt and
    in the ideal hold the command sent after SYNC k−1; a drive whose report lags one period
    more (``torque_report_lag_periods``) one more."""
    s = with_timing(scenario, mode).with_section(
        drives=dataclasses.replace(with_timing(scenario, mode).drives, torque_report_lag_periods=lag))
    commands = [100 * (i + 1) for i in range(8)]              # sent after SYNC k = 0, 1, 2, …
    reports = torque_actual_reports(s, commands)              # at SYNC k = 0, 1, 2, …
    assert reports[shift:len(commands)] == commands[:len(commands) - shift]
    assert reports[:shift] == [0] * shift
