"""The experiment commands write the JSON they document; bad values are one-line errors."""
import json
import re

import pytest

from exohil.firmware.registry import COMPARED, FIXED_POINT
from exohil.model.metrics import VERDICTS
from exohil.tools.studies.experiments import fixed_row, timing_row
from exohil.tools.cli.main import main

JOINT_KEYS = {"Me_deg", "mu_deg", "sigma_deg"}


@pytest.fixture
def one_cycle(write_toml):
    return str(write_toml("[gait]\ncycles = 1\n[step]\nduration_s = 1.5\n"))


@pytest.mark.slow
def test_compare_writes_table2_json(write_toml, tmp_path, capsys):
    # eso_mpc_paper with a move weight whose gains do not fit the integer model's formats: its
    # fixed-point row is left out, with the reason
    one_cycle = str(write_toml("[gait]\ncycles = 1\n[controller.eso_mpc_paper]\nq_hip = 1e-6\nq_knee = 1e-6\n"))
    out, run = tmp_path / "c.json", tmp_path / "cmp"
    assert main(["compare", "--scenario", one_cycle, "--json", str(out), "--out", str(run), "--plot"]) == 0
    # the recording and the figures of the same run (one compare for both: it is the slow part)
    for name in ("compare.rrd", "fig5_hip_tracking.png", "fig6_knee_tracking.png", "fig7_torques.png", "table2.png"):
        assert (run / name).stat().st_size > 1000, name
    doc = json.loads(out.read_text())
    assert doc["rpdo_apply"] == "next_sync" and doc["ts_s"] == 0.002
    assert set(doc["controllers"]) == (set(COMPARED) | {fixed_row("eso_mpc")} | {timing_row(n, "ideal") for n in COMPARED})
    assert set(doc["skipped"]) == {fixed_row("eso_mpc_paper")}
    assert "does not fit the fixed-point formats: hip_k_ref" in doc["skipped"][fixed_row("eso_mpc_paper")]
    ideal = doc["controllers"][timing_row("eso_mpc", "ideal")]["hip"]["mu_deg"]
    assert ideal != doc["controllers"]["eso_mpc"]["hip"]["mu_deg"]      # the drive timing shows
    for name, c in doc["controllers"].items():
        assert JOINT_KEYS <= set(c["hip"]) and JOINT_KEYS <= set(c["knee"])
        assert c["verdict"] in VERDICTS
        assert c["noise_check"]["verdict"] in VERDICTS
    ratio = doc["improvement_pct"]["eso_mpc"]["pid"]["hip"]
    mu = {n: doc["controllers"][n]["hip"]["mu_deg"] for n in ("pid", "eso_mpc")}
    assert ratio == pytest.approx(100 * (mu["pid"] - mu["eso_mpc"]) / mu["pid"])
    for name in ("eso_mpc",):                # the integer model next to float, same metrics
        fx, fl = doc["controllers"][fixed_row(name)], doc["controllers"][name]
        change = doc["fixed_vs_float"][name]["mu_change_pct"]["knee"]
        assert change == pytest.approx(100 * (fx["knee"]["mu_deg"] - fl["knee"]["mu_deg"]) / fl["knee"]["mu_deg"])
        assert doc["fixed_vs_float"][name]["saturations"] == sum(fx["saturations"].values())
    text = capsys.readouterr().out
    assert "eso_mpc@ideal" in text and "eso_mpc_paper" in text and "improvement of mu" in text and "fixed point (integer model)" in text
    assert "not run: eso_mpc_paper:fixed: its design does not fit" in text


@pytest.mark.slow
def test_step_writes_its_json(one_cycle, tmp_path):
    out, run = tmp_path / "s.json", tmp_path / "stp"
    assert main(["step", "--scenario", one_cycle, "--json", str(out), "--out", str(run), "--plot"]) == 0
    assert (run / "step.rrd").exists() and (run / "fig4_step.png").stat().st_size > 1000
    doc = json.loads(out.read_text())
    for r in doc["controllers"].values():
        assert set(r) >= {"rise_time_s", "overshoot_pct", "settling_time_s", "terminal_error_deg"}
        assert 0 < r["rise_time_s"] < 1.0
    assert doc["step"]["hip_to_deg"] == 37.0


def test_step_response_measures_a_known_curve():
    import numpy as np
    from exohil.tools.studies.experiments import step_response
    t = np.arange(0, 3, 0.01)
    y = np.where(t < 0.5, 0.0, 10.0 * (1 - np.exp(-(t - 0.5) / 0.1)))    # first order, τ = 0.1 s
    r = step_response(t, y, 0.0, 10.0, 0.5)
    assert r["rise_time_s"] == pytest.approx(0.1 * np.log(9), abs=0.011)   # 10 → 90 %: τ ln 9
    assert r["overshoot_pct"] == 0.0
    assert r["settling_time_s"] == pytest.approx(0.1 * np.log(50), abs=0.011)  # into ±2 %


@pytest.mark.slow
def test_sweep_counts_draws(one_cycle, tmp_path):
    out = tmp_path / "w.json"
    assert main(["sweep", "--draws", "2", "--scenario", one_cycle, "--json", str(out)]) == 0
    doc = json.loads(out.read_text())
    for r in doc["controllers"].values():
        assert r["draws"] == 2 and len(r["runs"]) == 2
        assert r["diverged"] + r["transient"] + r["chattering"] <= 2


@pytest.mark.slow
def test_sweep_in_fixed_point_counts_the_draws_that_saturate(one_cycle, tmp_path):
    out = tmp_path / "w.json"
    assert main(["sweep", "--draws", "1", "--arith", "fixed", "--scenario", one_cycle, "--json", str(out)]) == 0
    doc = json.loads(out.read_text())
    # eso_mpc_paper keeps Np = 5 at 2 ms: no design of it there fits the formats (it is named, not run)
    assert doc["arith"] == "fixed" and set(doc["controllers"]) | set(doc["skipped"]) == set(FIXED_POINT)
    assert set(doc["skipped"]) <= {"eso_mpc_paper"} and "eso_mpc" in doc["controllers"]
    for r in doc["controllers"].values():
        assert r["saturating_draws"] == sum(run["saturations"] > 0 for run in r["runs"])


def test_sweep_rejects_bad_draws(capsys):
    assert main(["sweep", "--draws", "0"]) == 2
    assert capsys.readouterr().err == "error: --draws: expected an integer in [1, 10000], got 0\n"


def test_gains_writes_a_loadable_file_and_refuses_unstable_designs(tmp_path, write_toml, capsys):
    out = tmp_path / "g.json"
    assert main(["gains", "--controller", "eso_mpc", "--out", str(out)]) == 0
    from exohil.firmware.gains import load_gains
    assert load_gains(out).controller == "eso_mpc"
    assert "rho eq. (22)" in capsys.readouterr().out
    # the finite-difference MPC at 10 ms under next_sync: no move weight is stable (the design rule
    # found none); one set in the scenario is refused
    bad = write_toml("[run]\nts_s = 0.01\nsubsteps = 10\n[controller.mpc_fd]\nhorizon_np = 5\nq_hip = 0.01\nq_knee = 0.01\n",
                     "bad.toml")
    out2 = tmp_path / "g2.json"
    assert main(["gains", "--scenario", str(bad), "--controller", "mpc_fd", "--out", str(out2)]) == 2
    err = capsys.readouterr().err
    assert err.startswith("error: refused: the implemented closed loop is unstable (rho = 1.0")
    assert not out2.exists()


def test_gains_rejects_a_controller_without_gains(tmp_path, capsys):
    assert main(["gains", "--controller", "pid", "--out", str(tmp_path / "g.json")]) == 2
    assert "expected a controller that runs on gains" in capsys.readouterr().err


@pytest.mark.slow
def test_bench_prints_scalar_and_numpy_figures(capsys):
    assert main(["bench", "--repeats", "1", "--sweep-draws", "1", "--startup-repeats", "1", "--soak-cycles", "600",
                 "--lockstep-cycles", "500", "--lockstep-repeats", "1"]) == 0
    out = capsys.readouterr().out
    assert "eso_mpc (numpy)" in out and "numpy / scalar for eso_mpc:" in out
    assert "sweep of 1 draw (eso_mpc)" in out and "2 workers" in out and "results identical" in out
    assert "rehearse --cycles 100" in out and "lock-step cycles" in out and "SDO configuration" in out
    assert "soak of 600 lock-step cycles" in out and "MB per 1000 cycles" in out
    for transport in ("remote", "exohil"):        # each transport: the rehearsal next to its bare loop
        assert re.search(rf"{transport} +rehearse +\d+ cycles/s, bare loop +\d+ cycles/s \(8 frames per cycle\): "
                         r"\d\.\d\d of the bare loop", out), out
    # the per-cycle budget of the exohil rehearsal: a column per process, a row per stage, the whole cycle
    table = out.split("budget of the exohil rehearsal")[1].splitlines()
    assert table[1].split() == ["stage", "firmware", "plant", "hub"]
    rows = {line[:28].strip(): line[28:].split() for line in table[2:] if line.startswith("    ")}
    for stage in ("wait for frames", "supervision", "control step", "integration (RK4)", "forward", "whole cycle"):
        assert stage in rows, (stage, table)
    whole = [float(v) for v in rows["whole cycle"] if v != "/"]
    assert len(whole) == 6 and all(w > 0 for w in whole)
