"""Two real processes over the embedded bus, end to end. Every wait is bounded in time."""
import json
import signal
import subprocess
import sys
import time
from pathlib import Path

import can
import numpy as np
import pytest
from conftest import without_progress

from exohil.bus.codec import Codec
from exohil.bus.connect import BusConfig
from exohil.bus.embedded import EmbeddedBus
from exohil.dbc.cia402 import NO_SATURATED_SIGNAL, ArithMode, ControllerState, DriveState, state_from_statusword
from exohil.firmware.supervisor import Fault
from exohil.design.gains_builder import compute_gains
from exohil.tools.rig.closed_loop import make_controller, run_closed_loop, trace_metrics
from exohil.tools.rig.options import Recording, RehearsalOptions
from exohil.tools.rig.rehearsal import rehearse
from exohil.scenario.loader import load_scenario

pytestmark = [pytest.mark.slow, pytest.mark.bus]   # docs/architecture.md, "Tests"

ROOT = Path(__file__).resolve().parents[1]


# python-can-remote's server threads meet a broken pipe when a test kills a client process
KILLED_CLIENT = pytest.mark.filterwarnings("ignore::pytest.PytestUnhandledThreadExceptionWarning")


def one_cycle_rehearsal(out, **options):
    """A lock-step rehearsal of one gait cycle (1000 periods at 2 ms) on the embedded bus
    (``options``: of :class:`RehearsalOptions`)."""
    path = out / "one.toml"
    path.write_text("[gait]\ncycles = 1\n")
    scenario = load_scenario(path)
    result = rehearse(scenario, RehearsalOptions(BusConfig(None, None, None, "embedded"), out, str(path), **options))
    return scenario, out, result


@pytest.fixture(scope="module")
def lockstep_run(tmp_path_factory):
    """One lock-step rehearsal, shared by the checks below."""
    return one_cycle_rehearsal(tmp_path_factory.mktemp("rehearse"))


def test_lockstep_run_equals_the_in_process_run(lockstep_run):
    scenario, out, result = lockstep_run
    plant = np.load(out / "plant_trace.npz")
    same_wire = run_closed_loop(scenario, permille_torque=True)      # ‰ torque, as the drives apply it
    float_torque = run_closed_loop(scenario)
    assert scenario.drives.rpdo_apply == "next_sync"                 # the rig's default: CiA 301 sync RPDO
    assert len(same_wire.t_s) == 1000
    assert len(plant["k"]) >= 1000                                   # + the periods of the orderly end
    true_rad = plant["true_rad"][:1000]
    # identical arithmetic: the same numbers, to float rounding
    assert np.max(np.abs(true_rad - same_wire.true_rad)) == 0.0
    # against float torque: the ‰ quantisation (1 ‰ = 0.025 N·m hip, 0.0125 N·m knee) is all that differs
    assert np.max(np.abs(true_rad - float_torque.true_rad)) < np.radians(0.05)
    bus_mu = result["controllers"]["eso_mpc"]
    ref_mu = trace_metrics(float_torque, scenario)
    for j in ("hip", "knee"):
        assert abs(bus_mu[j]["mu_deg"] - ref_mu[j]["mu_deg"]) < 0.005
    fw = json.loads((out / "firmware.json").read_text())
    assert fw["state"] == "DONE" and fw["deadline_misses"] == 0


def test_each_node_keeps_its_cycle_budget_and_the_stages_add_up_to_the_cycle(lockstep_run):
    """firmware.json and plant.json carry the per-cycle budget (record/stage_budget.py): one row
    per SYNC (the run's 1000, the enable sequence's and the orderly end's), every stage of the
    node named, the mean of the stages adding up to the mean cycle, and the wait for frames a
    part of it (lock-step: each node waits for the other)."""
    from exohil.firmware.node_constants import STAGES as FIRMWARE_STAGES
    from exohil.plant.node_constants import STAGES as PLANT_STAGES
    _, out, _ = lockstep_run
    for name, stages in (("firmware", FIRMWARE_STAGES), ("plant", PLANT_STAGES)):
        budget = json.loads((out / f"{name}.json").read_text())["budget_us"]
        assert list(budget["stages_us"]) == list(stages)
        assert 1000 <= budget["cycles"] <= 1020
        means = [s["mean"] for s in budget["stages_us"].values()]
        assert abs(sum(means) - budget["cycle_us"]["mean"]) <= 0.01 * len(means) + 1e-6
        assert all(m >= 0 for m in means) and budget["stages_us"]["wait for frames"]["mean"] > 0
        assert min(means[1:]) >= 0 and sum(means[1:]) > 0


@pytest.fixture(scope="module")
def fixed_lockstep_run(tmp_path_factory):
    """The same rehearsal with the firmware process running the fixed-point integer model."""
    return one_cycle_rehearsal(tmp_path_factory.mktemp("rehearse_fixed"), recording=Recording(rerun=False),
                               arith="fixed")


def test_fixed_point_firmware_on_the_bus_equals_the_in_process_integer_model(fixed_lockstep_run):
    scenario, out, result = fixed_lockstep_run
    plant = np.load(out / "plant_trace.npz")
    same = run_closed_loop(scenario, make_controller(scenario, arith="fixed"), permille_torque=True)
    assert len(same.t_s) == 1000 <= len(plant["k"])
    assert np.max(np.abs(plant["true_rad"][:1000] - same.true_rad)) == 0.0
    fw = json.loads((out / "firmware.json").read_text())
    assert fw["arith"]["mode"] == "fixed" and fw["arith"]["saturations"] == {}
    last = result["bus"]["last_diag_arith"]                      # what DIAG_Arith said on the wire
    assert last["DiagArithMode"] == ArithMode.FIXED and last["DiagArithSaturations"] == 0
    assert last["DiagArithFirst"] == NO_SATURATED_SIGNAL
    assert "arithmetic: fixed point" in (out / "summary.txt").read_text()


def test_every_logged_frame_decodes_and_cantools_reads_the_log(lockstep_run):
    _, out, result = lockstep_run
    codec = Codec()
    frames = list(can.LogReader(str(out / "bus.log")))
    assert len(frames) == result["bus"]["frames"] > 2000
    assert all(codec.decode(f) is not None for f in frames)
    text = (out / "bus.log").read_text()
    decoded = subprocess.run([sys.executable, "-m", "cantools", "decode", str(ROOT / "dbc" / "exohil.dbc")],
                             input=text, capture_output=True, text=True, timeout=120)
    assert decoded.returncode == 0
    assert "TPDO1_Hip(" in decoded.stdout and "TargetTorque_Knee:" in decoded.stdout
    assert result["bus"]["frames_per_message"]["SYNC"] >= 201


def test_enable_sequence_follows_cia402(lockstep_run):
    _, out, _ = lockstep_run
    codec = Codec()
    words, states = {"Hip": [], "Knee": []}, {"Hip": [], "Knee": []}
    for f in can.LogReader(str(out / "bus.log")):
        name, v = codec.decode(f)
        for j in words:
            if name == f"RPDO1_{j}":
                cw = int(v[f"Controlword_{j}"])
                if not words[j] or words[j][-1] != cw:
                    words[j].append(cw)
            if name == f"TPDO1_{j}":
                s = state_from_statusword(int(v[f"Statusword_{j}"]))
                if not states[j] or states[j][-1] != s:
                    states[j].append(s)
    for j in words:
        assert words[j][:3] == [0x0006, 0x0007, 0x000F]
        assert words[j][-1] == 0x0006                                   # shutdown at the end
        assert states[j][:4] == [DriveState.SWITCH_ON_DISABLED, DriveState.READY_TO_SWITCH_ON,
                                 DriveState.SWITCHED_ON, DriveState.OPERATION_ENABLED]


class Rig:
    """The embedded bus, a test client on it, and the two processes, all ended by ``close``."""

    def __init__(self, out: Path, cycles: int = 6):          # 12 s of gait at 2 ms: longer than any test here
        self.out = out
        self.scenario = out / "long.toml"
        self.scenario.write_text(f"[gait]\ncycles = {cycles}\n")
        s = load_scenario(self.scenario)
        (out / "gains.json").write_text(compute_gains("eso_mpc", s.params_for("eso_mpc"), s.run.ts_s,
                                                       timing=s.drives.timing).to_json())
        self.bus_server = EmbeddedBus().__enter__()
        self.client = can.Bus(interface=self.bus_server.client_interface, channel=self.bus_server.client_channel,
                             ignore_config=True)
        self.codec = Codec()
        self.procs = {}

    def start(self, role: str, *extra: str) -> None:
        module = {"plant": "exohil.plant.main", "firmware": "exohil.firmware.main"}[role]
        args = [sys.executable, "-m", module, "--scenario", str(self.scenario), "--out", str(self.out),
                "-i", self.bus_server.client_interface, "-c", self.bus_server.client_channel, *extra]
        if role == "firmware":
            args += ["--gains", str(self.out / "gains.json")]
        self.procs[role] = subprocess.Popen(args, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)

    def frames(self, seconds: float):
        """Decoded frames seen by the test client for at most ``seconds``."""
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            f = self.client.recv(timeout=0.05)
            if f is not None:
                d = self.codec.decode(f)
                if d is not None:
                    yield d

    def kill_firmware_and_wait_for_emcy(self, seconds: float = 10.0) -> dict:
        """SIGKILL the firmware; {EMCY message: (signals, s after the kill)} of both drives."""
        self.procs["firmware"].send_signal(signal.SIGKILL)
        killed = time.monotonic()
        emcy = {}
        for name, v in self.frames(seconds):
            if name.startswith("EMCY_"):
                emcy[name] = (v, time.monotonic() - killed)
            if len(emcy) == 2:
                break
        return emcy

    def wait_running(self, seconds: float = 30.0) -> None:
        for name, v in self.frames(seconds):
            if name == "DIAG_Status" and v["DiagState"] == ControllerState.RUNNING:
                return
        raise AssertionError("the firmware never reached RUNNING")

    def close(self) -> None:
        for p in self.procs.values():
            if p.poll() is None:
                p.kill()
                p.wait(10)
        self.client.shutdown()
        self.bus_server.__exit__(None, None, None)


@pytest.fixture
def rig(tmp_path):
    r = Rig(tmp_path)
    yield r
    r.close()


@KILLED_CLIENT
def test_killing_the_plant_puts_the_firmware_in_its_safe_state_within_3_cycles(rig):
    rig.start("plant")
    rig.start("firmware")
    rig.wait_running()
    rig.procs["plant"].send_signal(signal.SIGKILL)
    syncs_after_kill, safe = 0, False
    for name, v in rig.frames(15.0):
        if name == "SYNC":
            syncs_after_kill += 1
        if name == "DIAG_Status" and v["DiagState"] == ControllerState.SAFE_STOP:
            safe = v
            break
    assert safe, "no SAFE_STOP diagnostics after the plant died"
    # the SYNC already in flight, then at most missed_cycles_to_safe = 3 cycles without feedback
    assert syncs_after_kill <= 4
    # whichever comes first: three cycles without feedback, or the drives' heartbeats (0.5 s)
    assert safe["DiagFaultBits"] & (Fault.FEEDBACK_TIMEOUT | Fault.DRIVE_HEARTBEAT_LOST)
    assert rig.procs["firmware"].wait(15) == 3
    fw = json.loads((rig.out / "firmware.json").read_text())
    assert fw["state"] == "SAFE_STOP" and ("feedback_timeout" in fw["faults"] or "drive_heartbeat_lost" in fw["faults"])


@KILLED_CLIENT
def test_killing_the_firmware_disables_the_drives_after_their_heartbeat_timeout(rig):
    rig.start("plant")
    rig.start("firmware")
    rig.wait_running()
    emcy = rig.kill_firmware_and_wait_for_emcy()
    assert set(emcy) == {"EMCY_Hip", "EMCY_Knee"}
    for name, (v, after) in emcy.items():
        joint = name[5:]
        assert v[f"EmcyErrorCode_{joint}"] == 0x8130
        assert 0.3 < after < 3.0                                        # controller_timeout_s = 0.5 s
    rig.client.send(rig.codec.encode("SYNC", {"SyncCounter": 1}))      # ask the drives for their state
    states = {}
    for name, v in rig.frames(5.0):
        if name.startswith("TPDO1_"):
            states[name] = state_from_statusword(int(v[f"Statusword_{name[6:]}"]))
        if len(states) == 2:
            break
    assert set(states.values()) == {DriveState.FAULT}


@KILLED_CLIENT
def test_drives_that_boot_after_the_first_heartbeat_still_watch_the_firmware(rig):
    # a slow heartbeat (2 s) so that the firmware's first one goes out before the plant is on
    # the bus and the next one comes only after RUNNING: the heartbeat sent at NMT start arms them
    rig.scenario.write_text("[gait]\ncycles = 6\n[supervisor]\nheartbeat_period_s = 2.0\n"
                            "[drives]\ncontroller_timeout_s = 2.5\n")
    rig.start("firmware")
    assert any(name == "HB_Controller" for name, _ in rig.frames(30.0)), "no heartbeat from the firmware"
    rig.start("plant")
    rig.wait_running()
    emcy = rig.kill_firmware_and_wait_for_emcy()
    assert set(emcy) == {"EMCY_Hip", "EMCY_Knee"}
    assert all(after < 6.0 for _, after in emcy.values())


@KILLED_CLIENT
def test_bad_frames_are_counted_and_ignored(rig):
    rig.start("plant")
    rig.start("firmware")
    rig.wait_running()
    bad = [can.Message(arbitration_id=0x555, data=b"\x01\x02", is_extended_id=False),
           can.Message(arbitration_id=0x201, data=b"\x0f", is_extended_id=False),           # RPDO1_Hip, DLC 1
           can.Message(arbitration_id=0x181, data=b"\x00" * 3, is_extended_id=False)]       # TPDO1_Hip, DLC 3
    for _ in range(5):
        for f in bad:
            rig.client.send(f)
        time.sleep(0.02)
    for name, v in rig.frames(20.0):
        if name == "DIAG_Status" and v["DiagBadFrames"] >= 15:
            break
    else:
        raise AssertionError("the firmware did not count the bad frames")
    rig.procs["plant"].send_signal(signal.SIGTERM)
    rig.procs["plant"].wait(15)
    plant = json.loads((rig.out / "plant.json").read_text())
    assert sum(plant["ignored_frames"].values()) >= 15


def test_rehearse_command_writes_its_run_directory(tmp_path, capsys):
    from exohil.tools.cli.main import main
    scenario = tmp_path / "one.toml"
    scenario.write_text("[gait]\ncycles = 1\n")
    out = tmp_path / "run"
    assert main(["rehearse", "--scenario", str(scenario), "--out", str(out)]) == 0
    for name in ("bus.log", "metrics.json", "summary.txt", "gains.json", "plant_trace.npz", "firmware.json",
                 "exohil.dbc", "drive.eds", "run.json", "scenario.toml"):
        assert (out / name).exists(), name
    doc = json.loads((out / "metrics.json").read_text())
    assert {"Me_deg", "mu_deg", "sigma_deg"} <= set(doc["controllers"]["eso_mpc"]["hip"])
    assert doc["bus"]["from_dbc"]["load_nominal_pct"] > 0
    # the log's traffic over simulated time is the DBC's periodic traffic, plus start-up frames
    assert doc["bus"]["from_log"]["load_nominal_pct"] >= doc["bus"]["from_dbc"]["load_nominal_pct"] * 0.95
    assert doc["exit_codes"]["firmware"] == 0 and doc["exit_codes"]["plant"] in (0, -15)   # -15: SIGTERM
    said = capsys.readouterr()
    text = said.out
    assert "deadline misses" in text and "frames logged" in text
    # the verdict against its yardsticks, at the end
    assert f"verdict: {doc['verdict']['overall']}" in text and "of the 2 ms period" in text
    # every start-up phase on stderr, in order, before the count
    phases = [line.split(": ")[1] for line in said.err.splitlines() if line.startswith("rehearse: ")]
    assert [p for p in phases if p in ("gains", "boot", "drives up", "configuration", "enable", "running")] == [
        "gains", "boot", "boot", "drives up", "configuration", "enable", "running"]
    # the decode hint works as printed, from the run directory's own DBC
    hint = next(line for line in text.splitlines() if line.startswith("decode the log: "))
    decoded = subprocess.run(hint.split(": ", 1)[1], shell=True, capture_output=True, text=True, timeout=120)
    assert decoded.returncode == 0 and "TPDO1_Hip(" in decoded.stdout, decoded.stderr
    # exohil analyse gives the same metrics.json from the run directory alone
    written = (out / "metrics.json").read_bytes()
    assert main(["analyse", str(out)]) == 0 and (out / "metrics.json").read_bytes() == written


def test_a_failing_firmware_ends_the_run_with_exit_1_and_a_reason(tmp_path, capsys):
    from exohil.tools.cli.main import main
    scenario = tmp_path / "tight.toml"
    scenario.write_text("[gait]\ncycles = 1\n[supervisor]\nhip_min_deg = -5.0\nhip_max_deg = 1.0\n")
    out = tmp_path / "run"
    assert main(["rehearse", "--scenario", str(scenario), "--out", str(out)]) == 1
    err = without_progress(capsys.readouterr().err)
    assert err.startswith("error: firmware process exited with code 3: hip_angle_limit") and err.count("\n") == 1
    assert (out / "bus.log").stat().st_size > 0                         # the log was flushed


def test_the_firmware_scales_by_what_the_drives_report_not_by_its_own_scenario(rig):
    # the drives (plant) differ from what the firmware's scenario says: knee rated 10 N·m instead
    # of 12.5, encoders of 2^18 counts instead of 2^20. The firmware reads 6076h and 608Fh.
    other = rig.out / "drives.toml"
    other.write_text("[gait]\ncycles = 1\n[drives]\nknee_rated_torque_nm = 10.0\n[sensors]\nencoder_counts_per_rev = 262144\n")
    rig.scenario.write_text("[gait]\ncycles = 1\n")
    rig.start("plant", "--scenario", str(other))
    rig.start("firmware")
    assert rig.procs["firmware"].wait(60) == 0
    rig.procs["plant"].send_signal(signal.SIGTERM)
    rig.procs["plant"].wait(30)
    fw = json.loads((rig.out / "firmware.json").read_text())
    assert fw["state"] == "DONE", fw.get("faults")
    assert fw["drive_config"]["Knee"] == {"rated_nm": 10.0, "counts_per_rev": 262144, "max_torque_permille": 2500,
                                          "limit_nm": 25.0}
    assert fw["drive_config"]["sdo_transfers"] == 134
    plant, firmware = np.load(rig.out / "plant_trace.npz"), np.load(rig.out / "firmware_trace.npz")
    n = min(len(plant["k"]), len(firmware["k"]))
    # what the firmware measured at k is the leg's true angle at k, to within one 2^18 count
    assert np.max(np.abs(firmware["measured_rad"][:n] - plant["true_rad"][:n])) < 2 * np.pi / 262144 * 1.01
    # and the commanded torque in N·m is what the knee drive applied one period later (next_sync)
    assert np.max(np.abs(firmware["command_nm"][:n - 1, 1] - plant["applied_nm"][1:n, 1])) < 10.0 / 1000 + 1e-9


def refused_rehearsal(tmp_path, capsys, sections: str):
    """``exohil rehearse`` of one gait cycle with ``sections`` added, which must exit 1;
    (stderr, run directory)."""
    from exohil.tools.cli.main import main
    scenario = tmp_path / "refused.toml"
    scenario.write_text("[gait]\ncycles = 1\n" + sections)
    out = tmp_path / "run"
    assert main(["rehearse", "--scenario", str(scenario), "--out", str(out), "--no-rerun"]) == 1
    return without_progress(capsys.readouterr().err), out


def test_a_drive_that_cannot_hold_the_torque_limit_is_refused_before_enable(tmp_path, capsys):
    err, out = refused_rehearsal(tmp_path, capsys, "[drives]\nknee_rated_torque_nm = 0.5\n")
    assert "node 2: torque limit 25 N·m is 50000 ‰ of the drive's rated 0.5 N·m" in err and err.count("\n") == 1
    fw = json.loads((out / "firmware.json").read_text())
    assert fw["state"] == "CONFIG_FAILED" and fw["exit_code"] == 5 and fw["cycles"] == 0
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["ending"]["kind"] == "configuration failed" and "node 2" in metrics["ending"]["cause"]


def test_a_drive_whose_clamp_cannot_hold_the_leg_is_refused_in_one_line_naming_the_limit(tmp_path, capsys):
    # a drive whose 6072h may not exceed 1000 ‰ (its rated torque): the firmware needs 2000 ‰ for
    # its ±50 / ±25 N·m, the SDO write is refused (0x06090031); the highest value the drive takes,
    # 1000 ‰ = 25 N·m, cannot hold the leg at the plan's highest hip flexion (27.5 N·m of gravity
    # on the nominal leg), so the firmware never enables and says so in one line
    err, out = refused_rehearsal(tmp_path, capsys, "[drives]\nmax_torque_limit_permille = 1000\n")
    assert ("node 1: 6072h accepts at most 1000 ‰ = 25 N·m of the rated 25 N·m: below the hip torque limit 50 N·m "
            "and below the 27.") in err and err.count("\n") == 1
    plant = np.load(out / "plant_trace.npz")
    assert len(plant["k"]) == 0                       # never enabled: no torque, no limit trip
    fw = json.loads((out / "firmware.json").read_text())
    assert fw["state"] == "CONFIG_FAILED" and fw["consumers_disarmed"] == {}
    plant_report = json.loads((out / "plant.json").read_text())
    assert plant_report["emcy_sent"] == 0


def test_a_drive_whose_clamp_still_holds_the_leg_runs_with_the_firmware_limit_lowered_to_it(tmp_path):
    # 6072h up to 1500 ‰: 37.5 N·m hip, 18.75 N·m knee, above what the leg needs to hold every
    # planned pose: the firmware clamps with a warning, lowers its own limits and runs
    from exohil.tools.cli.main import main
    scenario = tmp_path / "clamp.toml"
    scenario.write_text("[gait]\ncycles = 1\n[drives]\nmax_torque_limit_permille = 1500\n")
    out = tmp_path / "run"
    assert main(["rehearse", "--scenario", str(scenario), "--out", str(out), "--no-rerun"]) == 0
    fw = json.loads((out / "firmware.json").read_text())
    assert fw["state"] == "DONE" and fw["limits_nm"] == [37.5, 18.75]
    clamps = [f for f in fw["drive_config"]["fallbacks"] if f["object"] == "6072h"]
    assert [(f["node"], f["abort"]) for f in clamps] == [(1, "0x06090031"), (2, "0x06090031")]
    assert "lowered from 50 to 37.5 N·m" in clamps[0]["fallback"]
    assert fw["drive_config"]["Hip"]["max_torque_permille"] == 1500
    assert "6072h" in (out / "summary.txt").read_text()


def documented_boot(node: int):
    """docs/bus.md's boot table for drive ``node``: ({(index, sub): the frame's data of the last
    value written}, {(index, sub) read})."""
    import re
    from exohil.bus.eds import load_od, od_entry
    od = load_od(node)
    text = (Path(__file__).resolve().parents[1] / "docs" / "bus.md").read_text()
    table = text.split("## Boot configuration (SDO)")[1].split("\n\n")[2]
    writes, reads, read_back = {}, set(), set()
    for row in table.splitlines()[2:]:
        step, obj, _, default = [c.strip() for c in row.strip("|").split("|")][:4]
        objects = [(int(i, 16), int(sub or 0)) for i, sub in re.findall(r"\b([0-9A-F]{4})h(?::(\d+))?", obj)]
        if step == "write":
            values = [v.strip() for v in default.split(",")]
            assert len(values) == len(objects), row
            for key, v in zip(objects, values):
                value = int(v.replace("+n", ""), 0) + (node if v.endswith("+n") else 0)
                writes[key] = int.from_bytes(od_entry(od, *key).encode_raw(value), "little")
        elif step == "read":
            reads |= set(objects)
        else:
            read_back |= set(objects)
    return writes, reads | read_back | set(writes)


def test_the_boot_configuration_table_in_the_docs_is_what_the_bus_log_shows(lockstep_run):
    _, out, _ = lockstep_run
    codec = Codec()
    writes, reads = {1: {}, 2: {}}, {1: set(), 2: set()}
    started = False                      # the boot's transfers: until NMT start (the end disarms 1016h:1)
    end_writes = {1: {}, 2: {}}
    for frame in can.LogReader(str(out / "bus.log")):
        decoded = codec.decode(frame)
        assert decoded is not None, frame                                 # every frame decodes with the DBC
        name, v = decoded
        started |= name == "NMT" and int(v["NmtCommand"]) == 1
        if name.startswith("SDO_Rx_") and started:
            j = name[7:]
            end_writes[1 if j == "Hip" else 2][int(v[f"SdoIndex_{j}"]), int(v[f"SdoSubindex_{j}"])] = int(v[f"SdoData_{j}"])
        elif name.startswith("SDO_Rx_"):
            j = name[7:]
            node, command = (1 if j == "Hip" else 2), int(v[f"SdoCommand_{j}"])
            key = int(v[f"SdoIndex_{j}"]), int(v[f"SdoSubindex_{j}"])
            if command & 0xE0 == 0x20:                                     # download (write)
                writes[node][key] = int(v[f"SdoData_{j}"])
            elif command == 0x40:                                          # upload (read)
                reads[node].add(key)
    for node in (1, 2):
        documented_writes, documented_reads = documented_boot(node)
        assert writes[node] == documented_writes, node
        assert reads[node] == documented_reads, node
        assert end_writes[node] == {(0x1016, 1): 0}, node                # the consumer disarmed at the end