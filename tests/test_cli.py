import json

import pytest
from conftest import without_progress

from exohil.tools.cli.main import main


def test_simulate_writes_the_documented_json(tmp_path, write_toml, capsys):
    scenario = write_toml("[gait]\ncycles = 1\n")
    out = tmp_path / "m.json"
    assert main(["simulate", "--scenario", str(scenario), "--json", str(out)]) == 0
    doc = json.loads(out.read_text())
    assert set(doc) >= {"scenario", "controller", "ts_s", "steps", "duration_s", "metrics"}
    assert doc["steps"] == 1000 and doc["ts_s"] == 0.002          # one 2 s gait cycle at the default 2 ms
    for joint in ("hip", "knee"):
        assert set(doc["metrics"][joint]) >= {"Me_deg", "mu_deg", "sigma_deg", "rms_deg",
                                              "at_limit_pct", "total_variation_nm"}
    assert f"controller {doc['controller']}" in capsys.readouterr().out


def test_bad_scenario_is_one_line_and_exit_2(write_toml, capsys):
    scenario = write_toml("[sensors]\nnoise_std_deg = 99\n")
    assert main(["simulate", "--scenario", str(scenario)]) == 2
    err = capsys.readouterr().err
    assert err == "error: run.toml: [sensors] noise_std_deg: expected in [0, 5], got 99\n"


def test_unwritable_json_is_one_line_and_exit_2(tmp_path, write_toml, capsys):
    scenario = write_toml("[gait]\ncycles = 1\n")
    assert main(["simulate", "--scenario", str(scenario), "--json", str(tmp_path / "no" / "m.json")]) == 2
    err = without_progress(capsys.readouterr().err)
    assert err.startswith("error: --json ") and err.count("\n") == 1


def test_unknown_option_is_an_argparse_error():
    with pytest.raises(SystemExit) as info:
        main(["simulate", "--bogus"])
    assert info.value.code == 2
