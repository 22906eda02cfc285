"""Designs per control period: the table, the lookup, the refusal, and `exohil tune --save`."""
import dataclasses

import pytest

from exohil.design import designs
from exohil.design.designs import DesignMissing, horizon_for, period_key
from exohil.design.gains_builder import compute_gains
from exohil.firmware.registry import COMPARED, CONTROLLERS
from exohil.model.drive_timing import DriveTiming
from exohil.scenario.loader import ScenarioError, load_scenario
from exohil.tools.studies import tuning
from exohil.tools.cli.main import main
from exohil.tools.rig.task_pool import TaskPool

SHIPPED = ("2ms next_sync", "2ms ideal", "10ms ideal", "10ms next_sync")


@pytest.fixture(autouse=True)
def own_cache(tmp_path, monkeypatch):
    """Every test here with an empty user designs table of its own."""
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "cache"))


#: what the design rule could not design, and the reason it records
NO_DESIGN = {("10ms next_sync", "mpc_fd"): "no candidate of the grid is stable at β = 1"}


@pytest.mark.parametrize("key", SHIPPED)
def test_every_shipped_period_has_a_stable_design_of_every_compared_controller(key):
    ts_ms, timing = key.split("ms ")
    for name in COMPARED:
        if (key, name) in NO_DESIGN:
            with pytest.raises(DesignMissing, match=NO_DESIGN[key, name]):
                CONTROLLERS[name].default_params(float(ts_ms) / 1000, timing)
            continue
        p = CONTROLLERS[name].default_params(float(ts_ms) / 1000, timing)
        if CONTROLLERS[name].needs_gains:
            assert p.horizon_np == horizon_for(CONTROLLERS[name].horizon, float(ts_ms) / 1000)
            g = compute_gains(name, p, float(ts_ms) / 1000, timing=DriveTiming(timing))
            assert max(g.stability[j]["rho_implemented"] for j in ("hip", "knee")) < 1.0, (key, name)


def test_the_horizon_rule_keeps_50_ms_except_for_the_paper_faithful_design():
    assert horizon_for("scaled", 0.002) == 25 and horizon_for("scaled", 0.01) == 5 and horizon_for("scaled", 0.004) == 12
    assert horizon_for("literal", 0.002) == 5
    assert CONTROLLERS["eso_mpc_paper"].horizon == "literal" and CONTROLLERS["mpc_observer"].horizon == "scaled"


def test_the_default_and_the_paper_scenario_run_different_designs(scenario):
    paper = load_scenario("model/scenarios/paper_10ms.toml")
    assert (scenario.run.ts_s, scenario.drives.rpdo_apply) == (0.002, "next_sync")
    assert (paper.run.ts_s, paper.drives.rpdo_apply) == (0.01, "ideal")
    assert scenario.params_for("eso_mpc").horizon_np == 25 and paper.params_for("eso_mpc").horizon_np == 5
    # a scenario changed in code to another period takes that period's design, not the one it was loaded with
    moved = scenario.with_section(run=dataclasses.replace(scenario.run, ts_s=0.01))
    assert moved.params_for("eso_mpc").horizon_np == 5


def test_a_period_without_a_design_is_refused_in_one_line(write_toml, capsys):
    path = write_toml("[run]\nts_s = 0.003\n")
    s = load_scenario(path)
    with pytest.raises(ScenarioError, match=r"run.toml: controller eso_mpc has no design for Ts = 3 ms under "
                                            r"rpdo_apply = next_sync \(designs: .*2ms next_sync.*\); make one with: "
                                            r"exohil tune --controller eso_mpc"):
        s.params_for()
    assert main(["simulate", "--scenario", str(path)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "no design for Ts = 3 ms" in err and "Traceback" not in err


def test_a_scenario_that_sets_every_design_knob_needs_no_table_entry(write_toml):
    path = write_toml("[run]\nts_s = 0.003\n[controller.eso_mpc]\nhorizon_np = 17\nq_hip = 1e-3\nq_knee = 1e-3\n"
                      "omega_o_rad_s = 12.0\n")
    p = load_scenario(path).params_for("eso_mpc")
    assert (p.horizon_np, p.q_hip, p.omega_o_rad_s) == (17, 1e-3, 12.0)
    with pytest.raises(DesignMissing):
        CONTROLLERS["eso_mpc"].default_params(0.003, "next_sync", {"q_hip": 1e-3})


def test_a_scenario_key_overrides_the_period_s_design(write_toml):
    base = load_scenario().params_for("eso_mpc")
    p = load_scenario(write_toml("[run]\nts_s = 0.002\nsubsteps = 2\n[controller.eso_mpc]\nq_hip = 0.5\n")).params_for("eso_mpc")
    assert p.q_hip == 0.5 and p.q_knee == base.q_knee and p.horizon_np == base.horizon_np == 25


def test_tune_save_makes_a_period_runnable(write_toml, tmp_path, monkeypatch, capsys):
    """`exohil tune --save` at a period without a design stores the rule's choice; the same
    scenario then runs (the grid is cut to two candidates to keep the test short)."""
    path = write_toml("[run]\nts_s = 0.004\nsubsteps = 4\n[gait]\ncycles = 1\n[controller]\nname = \"pid\"\n")
    monkeypatch.setattr(tuning, "candidates", lambda name: [{"bandwidth_rad_s": 5.0}, {"bandwidth_rad_s": 12.6}])
    monkeypatch.setattr(tuning, "tuning_scenarios", lambda base, sensor=False: [
        base.with_section(gait=dataclasses.replace(base.gait, cycles=1))])
    assert main(["simulate", "--scenario", str(path)]) == 2
    capsys.readouterr()
    assert main(["tune", "--scenario", str(path), "--controller", "pid", "--save"]) == 0
    out = capsys.readouterr().out
    assert "saved 1 design(s) for 4ms next_sync" in out
    table = designs.user_table_path().read_text()
    assert '["4ms next_sync".pid]' in table and "exohil tune on run.toml" in table
    assert load_scenario(path).params_for("pid").bandwidth_rad_s in (5.0, 12.6)
    assert main(["simulate", "--scenario", str(path), "--json", str(tmp_path / "s.json")]) == 0


def test_the_rule_screens_mpc_candidates_by_the_family_s_beta_range_then_takes_the_cheapest_ok(scenario, monkeypatch):
    grid = [{"q_hip": 1e-2, "q_knee": 1e-2, "omega_o_rad_s": 100.0}, {"q_hip": 3.16e-4, "q_knee": 3.16e-4, "omega_o_rad_s": 10.8},
            {"q_hip": 1e-4, "q_knee": 1e-4, "omega_o_rad_s": 8.0}]
    monkeypatch.setattr(tuning, "candidates", lambda name: grid)
    monkeypatch.setattr(tuning, "tuning_scenarios", lambda base, sensor=False: [
        base.with_section(gait=dataclasses.replace(base.gait, cycles=1))])
    result = tuning.design_rule("eso_mpc", scenario, TaskPool(workers=1))
    family = result["family_beta"]
    covering = [c for c in result["candidates"]
                if c["stable_beta_interval"] and c["stable_beta_interval"][0] <= family[0]
                and c["stable_beta_interval"][1] >= family[1]]
    assert result["screen"] == "parameters_20pct" and result["screened"]["parameters_20pct"] == len(covering) >= 1
    assert result["design"]["q_hip"] in [c["params"]["q_hip"] for c in covering]
    assert result["design"]["horizon_np"] == 25 and result["period"] == period_key(0.002, "next_sync")


def test_the_pid_screen_keeps_the_candidates_ok_on_every_tuning_plant(scenario, monkeypatch):
    runs = iter([{"verdict": "ok", "cost_deg": 1.0, "at_limit_pct": 0.0}, {"verdict": "diverged", "cost_deg": 9.0, "at_limit_pct": 0.0},
                 {"verdict": "ok", "cost_deg": 2.0, "at_limit_pct": 0.0}, {"verdict": "ok", "cost_deg": 2.0, "at_limit_pct": 0.0}])
    monkeypatch.setattr(tuning, "score", lambda *a: next(runs))
    levels, failed = tuning.screen_pid("pid", [scenario, scenario], [{"bandwidth_rad_s": 5.0}, {"bandwidth_rad_s": 9.0}],
                                       TaskPool(workers=1))
    assert levels == [("tuning_plants", [1]), ("any", [0, 1])] and failed == [1, 0]


def test_the_rule_falls_back_to_the_most_coverage_when_no_robust_candidate_runs_ok_then_to_the_least_bad(
        scenario, monkeypatch):
    family = tuning.beta_ranges(scenario)["parameters_20pct"]
    grid = [{"q_hip": q, "q_knee": q, "omega_o_rad_s": 10.0} for q in (1e-4, 1e-3, 1e-2)]
    intervals = {1e-4: [family[0] / 2, family[1] * 2], 1e-3: [0.8, 1.3], 1e-2: [0.5, 2.0]}
    monkeypatch.setattr(tuning, "candidates", lambda name: grid)
    monkeypatch.setattr(tuning, "stable_range", lambda name, base, c: intervals[c["q_hip"]])
    verdicts = {1e-4: "chattering", 1e-3: "ok", 1e-2: "ok"}
    costs = {1e-4: 0.1, 1e-3: 0.3, 1e-2: 0.5}
    monkeypatch.setattr(tuning, "score", lambda name, plant, c: {"verdict": verdicts[c["q_hip"]], "cost_deg": costs[c["q_hip"]],
                                                                  "at_limit_pct": 0.0})
    r = tuning.design_rule("eso_mpc", scenario, TaskPool(workers=1))
    # the only candidate that covers the family chatters; of the two that cover part of it, the one
    # that covers more wins although the other tracks better
    assert r["screen"] == "parameters_20pct_partial" and r["admissible"] and r["design"]["q_hip"] == 1e-2
    assert tuning.coverage(intervals[1e-2], family) > tuning.coverage(intervals[1e-3], family) > 0
    # the other reading: the best tracking among those that cover ±20 % inertia
    r = tuning.design_rule("eso_mpc", scenario, TaskPool(workers=1), fallback="tracking")
    assert r["screen"] == "inertia_20pct" and r["design"]["q_hip"] == 1e-3
    verdicts.update({1e-3: "diverged", 1e-2: "transient"})
    r = tuning.design_rule("eso_mpc", scenario, TaskPool(workers=1))
    assert r["screen"] == "none" and not r["admissible"] and r["design"]["q_hip"] == 1e-4      # chattering < transient
