import dataclasses
import re
from pathlib import Path

import pytest

from exohil.model.fields import describe_range
from exohil.scenario.loader import SECTIONS, ControllerChoice, ScenarioError, load_scenario
from exohil.firmware.registry import CONTROLLERS
from exohil.plant.mismatch import MismatchParams, mismatch_factors, true_leg_params

DOCS = Path(__file__).resolve().parents[1] / "docs" / "scenarios.md"


def test_default_scenario_loads(scenario):
    assert scenario.source == "default.toml"
    assert scenario.run.ts_s == pytest.approx(0.002) and scenario.drives.rpdo_apply == "next_sync"
    assert scenario.actuators.limits_nm == (50.0, 25.0)


@pytest.mark.parametrize("text, message", [
    ("[human]\nnoise_std_nm = -1\n", "run.toml: [human] noise_std_nm: expected in [0, 20], got -1"),
    ("[human]\nnoise_sd = 1\n", "run.toml: [human] noise_sd: unknown key; expected one of "),
    ("[run]\nsubsteps = 2.5\n", "run.toml: [run] substeps: expected an integer, got 2.5"),
    ("[run]\nts_s = \"fast\"\n", "run.toml: [run] ts_s: expected a number, got 'fast'"),
    ("[run]\nreference = \"walk\"\n", "run.toml: [run] reference: expected one of 'gait', 'step', got 'walk'"),
    ("[runn]\nts_s = 0.01\n", "run.toml: [runn]: unknown section; expected one of "),
    ("ts_s = 0.01\n", "run.toml: ts_s: unknown top-level key"),
    ("[mismatch.factors]\nthigh_mass = 1.1\n", "run.toml: [mismatch.factors] thigh_mass: unknown leg parameter"),
    ("[mismatch.factors]\nthigh_mass_kg = 0\n", "run.toml: [mismatch.factors] thigh_mass_kg: expected > 0 and <= 10, got 0"),
    ("[controller]\nname = \"lqr\"\n", "run.toml: [controller] name: expected one of "),
    ("[controller.ct_pd]\ndamping = -1\n", "run.toml: [controller.ct_pd] damping: expected > 0 and <= 5, got -1"),
    ("[leg]\nthigh_com_m = 0.5\n", "run.toml: [leg] thigh_com_m: expected <= thigh_length_m (0.394), got 0.5"),
    ("[step]\nstep_time_s = 9\n", "run.toml: [step] step_time_s: expected < duration_s"),
    ("[gait\n", "run.toml: not valid TOML"),
    ("[supervisor]\ndrive_heartbeat_timeout_s = 0.1\n",
     "run.toml: [supervisor] drive_heartbeat_timeout_s = 0.1: expected more than [drives] heartbeat_period_s = 0.1"),
    ("[fault]\nkind = \"drip\"\n", "run.toml: [fault] kind: expected one of 'none', 'drop'"),
    ("[supervisor]\nheartbeat_period_s = 0.5\n",
     "run.toml: [supervisor] heartbeat_period_s = 0.5: expected less than [drives] controller_timeout_s = 0.5"),
])
def test_bad_scenarios_give_one_line_errors(write_toml, text, message):
    with pytest.raises(ScenarioError) as info:
        load_scenario(write_toml(text))
    text = str(info.value)
    assert text.startswith(message), text
    assert "\n" not in text


def test_missing_file_is_a_one_line_error(tmp_path):
    with pytest.raises(ScenarioError, match="no such scenario file"):
        load_scenario(tmp_path / "nope.toml")


def test_sections_and_controller_tables_are_read(write_toml):
    s = load_scenario(write_toml(
        "[gait]\nperiod_s = 3\n[controller]\nname = \"ct_pd\"\n[controller.ct_pd]\nbandwidth_rad_s = 9\n"
        "[mismatch]\npercent = 10\nseed = 4\n[mismatch.factors]\nshank_mass_kg = 1.2\n"))
    assert s.gait.period_s == 3.0 and isinstance(s.gait.period_s, float)
    assert s.params_for().bandwidth_rad_s == 9.0
    assert s.mismatch.factors == {"shank_mass_kg": 1.2}


def test_mismatch_draw_is_seeded_and_bounded(scenario):
    a = mismatch_factors(MismatchParams(percent=20, seed=3))
    b = mismatch_factors(MismatchParams(percent=20, seed=3))
    c = mismatch_factors(MismatchParams(percent=20, seed=4))
    assert a == b and a != c
    assert all(0.8 <= f <= 1.2 for f in a.values())
    leg = true_leg_params(scenario.leg, MismatchParams(factors={"shank_mass_kg": 1.5}))
    assert leg.shank_mass_kg == pytest.approx(1.5 * scenario.leg.shank_mass_kg)
    assert leg.thigh_mass_kg == scenario.leg.thigh_mass_kg


def all_documented_keys():
    sections = dict(SECTIONS)
    sections["mismatch"] = MismatchParams
    sections["controller"] = ControllerChoice
    for name, spec in CONTROLLERS.items():
        sections[f"controller.{name}"] = spec.params_cls
    for section, cls in sections.items():
        for f in dataclasses.fields(cls):
            if "doc" in f.metadata:
                yield section, f


def test_every_scenario_key_is_documented_with_its_range():
    text = DOCS.read_text()
    for section, f in all_documented_keys():
        block = text.split(f"## [{section}]")
        assert len(block) == 2, f"docs/scenarios.md has no section [{section}]"
        body = block[1].split("\n## ")[0]
        row = re.search(rf"^\| `{f.name}` \|.*$", body, re.M)
        assert row, f"[{section}] {f.name} is not documented"
        assert describe_range(f.metadata) in row.group(0), f"[{section}] {f.name}: range out of date"


def test_scenario_docs_are_generated_from_the_declarations():
    from exohil.tools.gen.scenario_docs import render
    assert DOCS.read_text() == render(), "docs/scenarios.md is stale: run python -m exohil.tools.gen.scenario_docs"
