"""``exohil replay``: the firmware's law run again on a rehearsal's recorded bus log gives the
recorded commands bit for bit (float and fixed point); a firmware change (other gains) shows
as the first cycle that differs."""
import json

import pytest

from exohil.design.gains_builder import compute_gains
from exohil.tools.cli.main import main
from exohil.scenario.loader import load_scenario

pytestmark = [pytest.mark.slow, pytest.mark.bus]   # docs/architecture.md, "Tests"


@pytest.fixture(scope="module", params=["float", "fixed"])
def recorded_run(request, tmp_path_factory):
    out = tmp_path_factory.mktemp(f"replay_{request.param}") / "run"
    assert main(["rehearse", "--cycles", "120", "--no-rerun", "--arith", request.param, "--out", str(out)]) == 0
    return out, request.param


def test_replaying_a_run_gives_its_commands_bit_for_bit(recorded_run, capsys):
    out, arith = recorded_run
    assert main(["replay", str(out), "--json", str(out / "replay.json")]) == 0
    doc = json.loads((out / "replay.json").read_text())
    assert doc["identical"] and doc["cycles"] == 120 and doc["arith"] == arith
    assert doc["drive_units"]["Hip"] == {"rated_nm": 25.0, "counts_per_rev": 2 ** 20}
    assert "commands identical to the recorded ones, bit for bit" in capsys.readouterr().out


def test_a_firmware_with_other_gains_differs_and_the_first_difference_is_reported(recorded_run, tmp_path, capsys):
    out, arith = recorded_run
    s = load_scenario(out / "scenario.toml")
    params = s.params_for("eso_mpc")
    import dataclasses
    other = dataclasses.replace(params, q_knee=params.q_knee * 4)      # a changed tuning
    (tmp_path / "other.json").write_text(compute_gains("eso_mpc", other, s.run.ts_s, timing=s.drives.timing).to_json())
    (tmp_path / "other.toml").write_text((out / "scenario.toml").read_text()
                                         + f"\n[controller.eso_mpc]\nq_knee = {other.q_knee!r}\n")
    code = main(["replay", str(out), "--gains", str(tmp_path / "other.json"), "--scenario", str(tmp_path / "other.toml"),
                 "--json", str(tmp_path / "r.json")])
    doc = json.loads((tmp_path / "r.json").read_text())
    assert code == 1 and not doc["identical"] and doc["differences"] > 0
    first = doc["first_difference"]
    assert first["recorded_permille"] != first["replayed_permille"]       # (the feed-forward couples the joints)
    assert f"first at cycle {first['cycle']}, {first['joint'].lower()}: recorded" in capsys.readouterr().out


def test_replay_of_a_directory_without_a_log_is_one_line(tmp_path, capsys):
    assert main(["replay", str(tmp_path)]) == 2
    assert "no bus log" in capsys.readouterr().err
