"""Bad input, each defect found by trying the rig as a new user would: a one-line error naming
the bad value and what was expected, exit code 2, no traceback, nothing of the last run lost."""
import json
import math

import pytest
from conftest import without_progress

from exohil.firmware.gains import GainsError, load_gains
from exohil.tools.cli.main import main


def one_line_error(capsys, argv, code=2) -> str:
    """The command's error: one line (after any progress lines of work it began), no traceback."""
    assert main(argv) == code
    err = without_progress(capsys.readouterr().err)
    assert err.startswith("error: ") and err.count("\n") == 1 and "Traceback" not in err, err
    return err


@pytest.fixture
def earlier_run(tmp_path):
    """A run directory holding the recording of an earlier run."""
    out = tmp_path / "run"
    out.mkdir()
    (out / "firmware.rrd").write_bytes(b"earlier recording")
    return out


@pytest.mark.parametrize("bus, message", [
    (["-i", "socketcan", "-c", "vcan0"], "cannot open socketcan vcan0: "),
    (["-i", "remote"], "expected -c/--channel"),
    (["-i", "remote", "-c", "ws://127.0.0.1:9/"], "cannot open remote ws://127.0.0.1:9/: "),
])
def test_a_bus_that_cannot_be_opened_is_one_line_and_the_last_run_is_kept(capsys, earlier_run, bus, message):
    err = one_line_error(capsys, ["rehearse", *bus, "--out", str(earlier_run), "--no-rerun"])
    assert message in err
    assert (earlier_run / "firmware.rrd").read_bytes() == b"earlier recording"
    assert not (earlier_run / "gains.json").exists()


def test_python_can_configuration_gives_an_integer_bitrate(monkeypatch):
    from exohil.bus.connect import resolve
    monkeypatch.setenv("CAN_INTERFACE", "remote")
    monkeypatch.setenv("CAN_CHANNEL", "ws://127.0.0.1:1/")
    monkeypatch.setenv("CAN_BITRATE", "500000")
    config = resolve(None, None, None)
    assert config.bitrate == 500000 and config.source == "python-can config"


def test_a_bitrate_the_configuration_cannot_use_is_one_line(monkeypatch, capsys, tmp_path):
    monkeypatch.setenv("CAN_INTERFACE", "remote")
    monkeypatch.setenv("CAN_CHANNEL", "ws://127.0.0.1:1/")
    monkeypatch.setenv("CAN_BITRATE", "fast")
    err = one_line_error(capsys, ["rehearse", "--out", str(tmp_path / "run")])
    assert "bitrate 'fast' from the python-can configuration: expected 10000 to 8000000 bit/s" in err


def test_the_children_get_the_bitrate_too():
    from exohil.bus.connect import BusConfig
    from exohil.bus.connect import child_args
    assert child_args(BusConfig("socketcan", "can0", 500000, "flags")) == [
        "-i", "socketcan", "-c", "can0", "-b", "500000"]


def test_a_second_rehearsal_on_the_same_out_is_refused(capsys, earlier_run):
    from exohil.tools.rig.run_directory import run_directory_lock
    with run_directory_lock(earlier_run):
        err = one_line_error(capsys, ["rehearse", "--out", str(earlier_run), "--no-rerun"])
    assert f"--out {earlier_run}: in use by another rehearsal" in err
    assert (earlier_run / "firmware.rrd").read_bytes() == b"earlier recording"


@pytest.mark.parametrize("process", ["firmware", "plant"])
def test_the_processes_take_their_own_options(capsys, process):
    with pytest.raises(SystemExit) as info:
        main([process, "-h"])
    assert info.value.code == 0 and f"usage: exohil {process}" in capsys.readouterr().out
    assert main([process, "--scenario", "/no/such.toml"]) == 2
    assert "no such scenario file" in capsys.readouterr().err


def gains_doc(tmp_path):
    from exohil.design.gains_builder import compute_gains
    from exohil.scenario.loader import load_scenario
    s = load_scenario(None)
    return json.loads(compute_gains("eso_mpc", s.params_for("eso_mpc"), s.run.ts_s,
                                    timing=s.drives.timing).to_json())


def corrupt(doc, kind):
    if kind == "truncated":
        return json.dumps(doc)[:300].encode()
    if kind == "binary":
        return b"\xff\xfe\x00 not text"
    if kind == "list":
        return b"[1, 2]"
    if kind == "joint not an object":
        doc["hip"] = 5
    elif kind == "NaN gain":
        doc["knee"]["k_ref"][2] = math.nan
    elif kind == "short vector":
        doc["knee"]["k_ref"] = [1.0]
    elif kind == "string gain":
        doc["hip"]["k_d"] = "0.5"
    elif kind == "huge phi":
        doc["knee"]["phi"][0] = 1e300
    elif kind == "unstable observer":
        doc["hip"]["obs_gain"][0] = 2.5
    elif kind == "absurd gain":
        doc["hip"]["k_ref"][3] = 1e12
    return json.dumps(doc).encode()


@pytest.mark.parametrize("kind, message", [
    ("truncated", "not a valid gains file"), ("binary", "not UTF-8 text"), ("list", "format: expected"),
    ("joint not an object", "hip: expected an object of gains"), ("NaN gain", "knee: k_ref = "),
    ("short vector", "expected a list of 25 numbers"), ("string gain", "hip: k_d = '0.5': expected a finite number"),
    ("huge phi", "knee: phi = [1e+300"), ("unstable observer", "expected a stable observer"),
    ("absurd gain", "hip: k_ref = ")])
def test_a_bad_gains_file_is_one_line(tmp_path, capsys, kind, message):
    path = tmp_path / "gains.json"
    path.write_bytes(corrupt(gains_doc(tmp_path), kind))
    with pytest.raises(GainsError) as info:
        load_gains(path)
    assert message in str(info.value) and "\n" not in str(info.value)
    assert main(["firmware", "--gains", str(path), "--out", str(tmp_path)]) == 2   # the process says it too
    assert message in capsys.readouterr().err


def test_a_scenario_that_is_not_utf8_is_one_line(capsys, tmp_path):
    path = tmp_path / "s.toml"
    path.write_bytes(b"[gait]\ncycles = 1\n# \xff\xfe\n")
    assert "not UTF-8 text" in one_line_error(capsys, ["simulate", "--scenario", str(path)])


def test_large_random_mismatch_keeps_every_centre_of_mass_on_its_link():
    from exohil.model.leg_params import LegParams
    from exohil.plant.mismatch import COM_OF_LINK, MismatchParams, true_leg_params
    for percent in (30, 45, 60, 90):
        for seed in range(60):                       # seeds 8 and 38 at 45 % overshot by an ulp before
            leg = true_leg_params(LegParams(), MismatchParams(percent=percent, seed=seed))
            for com, length in COM_OF_LINK.items():
                assert getattr(leg, com) <= getattr(leg, length)


def test_reference_feedforward_gains_are_computed_and_checked(tmp_path, capsys):
    scenario = tmp_path / "s.toml"
    scenario.write_text("[controller.eso_mpc]\nreference_feedforward = true\n")
    assert main(["gains", "--scenario", str(scenario), "--out", str(tmp_path / "g.json")]) == 0
    doc = json.loads((tmp_path / "g.json").read_text())
    assert doc["params"]["reference_feedforward"] is True and doc["stability"]["hip"]["rho_implemented"] < 1


@pytest.mark.parametrize("argv, message", [
    (["rehearse", "--junit", "x.xml"], "--junit: expected --check FILE too"),
    (["rehearse", "--cycles", "0"], "--cycles 0: expected at least 1 control period"),
    (["simulate", "--duration", "-1"], "--duration -1: expected a number of seconds > 0"),
    (["sweep", "--first-seed", "-3"], "--first-seed: expected an integer >= 0, got -3"),
    (["sweep", "--workers", "0"], "--workers: expected an integer in [1, 256], got 0"),
    (["tune", "--scheduler", "localhost:8786"], "--scheduler: expected a Dask scheduler address such as tcp://HOST:8786"),
    (["view", "--port", "70000", "--web", "."], None),
])
def test_bad_options_are_one_line(capsys, tmp_path, monkeypatch, argv, message):
    monkeypatch.chdir(tmp_path)
    if argv[0] == "view":
        (tmp_path / "a.rrd").write_bytes(b"")
        message = "--port 70000: expected 0 (any free port) to 65535"
    assert message in one_line_error(capsys, argv)


def test_view_without_a_display_points_to_the_web_viewer(capsys, tmp_path, monkeypatch):
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    (tmp_path / "a.rrd").write_bytes(b"")
    assert "use exohil view --web" in one_line_error(capsys, ["view", str(tmp_path)])


def test_simulate_warns_when_the_design_is_unstable_and_runs_it_anyway(tmp_path, capsys):
    # mpc_fd at Ts = 10 ms under next_sync: its Euler model and finite-difference rate with a
    # period of input delay give rho > 1 at beta = 1 (docs/paper-notes.md, drive timing); the
    # design rule has no design there, so the scenario gives one
    scenario = tmp_path / "s.toml"
    scenario.write_text('[run]\nts_s = 0.01\nsubsteps = 10\n[gait]\ncycles = 1\n[controller]\nname = "mpc_fd"\n'
                        '[controller.mpc_fd]\nhorizon_np = 5\nq_hip = 1.78e-3\nq_knee = 1.78e-3\n')
    assert main(["simulate", "--scenario", str(scenario), "--json", str(tmp_path / "r.json")]) == 0
    err = capsys.readouterr().err
    assert "warning: controller mpc_fd's implemented loop is unstable on the nominal plant (" in err
    doc = json.loads((tmp_path / "r.json").read_text())
    assert len(doc["warnings"]) == 1 and doc["metrics"]["verdict"] == "diverged"
    assert main(["simulate", "--cycles", "30", "--json", str(tmp_path / "ok.json")]) == 0    # eso_mpc: stable
    assert "warning" not in capsys.readouterr().err
    assert json.loads((tmp_path / "ok.json").read_text())["warnings"] == []


def test_a_kernel_without_socketcan_is_named_as_such_with_what_to_do(monkeypatch):
    import errno
    import can
    from exohil.bus.connect import BusConfig, BusConfigError, open_bus

    def no_can_family(**_):                     # what SocketCAN's socket() raises on such a kernel
        raise OSError(errno.EAFNOSUPPORT, "Address family not supported by protocol")
    monkeypatch.setattr(can, "Bus", no_can_family)
    with pytest.raises(BusConfigError) as info:
        open_bus(BusConfig("socketcan", "vcan0", None, "flags"))
    said = str(info.value)
    assert "this kernel has no SocketCAN" in said and "sudo modprobe vcan" in said and "\n" not in said


@pytest.mark.parametrize("argv, message", [
    (["bench", "--png", "/no/such/dir/budget.png"], "--png /no/such/dir/budget.png: its directory /no/such/dir"),
    (["bench", "--lockstep-repeats", "0"], "--lockstep-repeats: expected an integer in [1, 50], got 0"),
])
def test_a_bench_option_that_cannot_work_is_refused_before_anything_is_measured(capsys, argv, message):
    assert message in one_line_error(capsys, argv)
