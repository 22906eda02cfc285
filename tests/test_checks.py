"""Verdicts for CI: ``--check`` thresholds, the table, exit codes, ``--junit`` read back by
junitparser, strict JSON."""
import json
import math

import pytest
from junitparser import Error, Failure, JUnitXml

from exohil.model import strict_json
from exohil.tools.rig.checks import evaluate, load_checks
from exohil.tools.cli.main import main
from exohil.tools.rig.errors import UserError

RESULT = {"controllers": {"eso_mpc": {"hip": {"mu_deg": 0.2, "Me_deg": 1.0, "sigma_deg": 0.1, "at_limit_pct": 0.0},
                                      "knee": {"mu_deg": 0.7, "Me_deg": 3.0, "sigma_deg": 0.5, "at_limit_pct": 2.0},
                                      "verdict": "ok"}},
          "firmware": {"deadline_misses": 0, "compute_us": {"p99": 300.0}, "fault_list": ["angle_limit"]},
          "bus": {"from_log": {"load_worst_pct": 11.8}, "undecodable_frames": 0},
          "ending": {"kind": "safe state"}}


def checks_file(tmp_path, text):
    path = tmp_path / "ci.toml"
    path.write_text(text)
    return str(path)


def test_each_check_passes_fails_or_is_an_error_by_the_value(tmp_path):
    checks = load_checks(checks_file(tmp_path, """
[tracking]
hip_mu_deg = 0.25
knee_mu_deg = 0.5
verdict = ["ok", "chattering"]
[tracking.eso_mpc]
knee_at_limit_pct = 1
[timing]
compute_p99_us = 300
sync_jitter_p99_us = 500
[bus]
load_worst_pct = 20
[ending]
kind = "safe state"
faults = ["angle_limit"]
"""), "rehearse")
    got = {o.name: o.status for o in evaluate(checks, "rehearse", RESULT)}
    assert got == {"tracking.eso_mpc.hip_mu_deg": "pass", "tracking.eso_mpc.knee_mu_deg": "FAIL",
                   "tracking.eso_mpc.verdict": "pass", "tracking.eso_mpc.knee_at_limit_pct": "FAIL",
                   "timing.compute_p99_us": "pass",                        # at most: equal passes
                   "timing.sync_jitter_p99_us": "ERROR",                   # not measured in lock-step
                   "bus.load_worst_pct": "pass", "ending.kind": "pass", "ending.faults": "pass"}


@pytest.mark.parametrize("text, message", [
    ("[tracking]\nhip_mu = 1\n", "[tracking] hip_mu: unknown check; expected one of hip_mu_deg"),
    ("[timing]\ndeadline_misses = 0\n", None),
    ("[tracking]\nhip_mu_deg = \"small\"\n", "[tracking] hip_mu_deg = 'small': expected a finite number"),
    ("[tracking]\nhip_mu_deg = nan\n", "expected a finite number"),
    ("[ending]\nkind = 3\n", "[ending] kind = 3: expected a string"),
    ("tracking = 1\n", "tracking = 1: expected a table [tracking]"),
    ("[tracking\n", "not valid TOML"),
])
def test_a_checks_file_is_validated_before_the_run(tmp_path, text, message):
    path = checks_file(tmp_path, text)
    if message is None:                                   # [timing] is not a check of simulate
        with pytest.raises(UserError, match=r"\[timing\]: not a check of exohil simulate; expected \[tracking\]"):
            load_checks(path, "simulate")
        return
    with pytest.raises(UserError) as info:
        load_checks(path, "rehearse")
    assert message in str(info.value)


def test_simulate_check_exit_code_and_junit_report(tmp_path, capsys):
    scenario = checks_file(tmp_path, "[gait]\ncycles = 1\n")
    bounds = tmp_path / "bounds.toml"
    bounds.write_text("[tracking]\nhip_mu_deg = 5.0\nknee_mu_deg = 0.0001\nverdict = [\"ok\"]\n")
    report = tmp_path / "checks.xml"
    code = main(["simulate", "--scenario", scenario, "--check", str(bounds), "--junit", str(report),
                 "--json", str(tmp_path / "r.json")])
    out = capsys.readouterr().out
    assert code == 1 and "2 of 3 checks pass" in out and "FAIL" in out
    suite = next(iter(JUnitXml.fromfile(str(report))))
    cases = {c.name: c for c in suite}
    assert suite.tests == 3 and suite.failures == 1 and suite.errors == 0
    assert cases["tracking.eso_mpc.hip_mu_deg"].is_passed
    assert isinstance(cases["tracking.eso_mpc.knee_mu_deg"].result[0], Failure)
    bounds.write_text("[tracking]\nhip_mu_deg = 5.0\n")
    assert main(["simulate", "--scenario", scenario, "--check", str(bounds)]) == 0


def test_a_check_the_run_cannot_measure_is_an_error_in_junit(tmp_path, capsys):
    from exohil.tools.rig.junit import Case, write_junit
    write_junit(tmp_path / "r.xml", "exohil rehearse", [Case("exohil.rehearse.timing", "timing.sync_jitter_p99_us",
                                                             error="not measured in this run")])
    suite = next(iter(JUnitXml.fromfile(str(tmp_path / "r.xml"))))
    assert suite.errors == 1 and isinstance(next(iter(suite)).result[0], Error)


def test_strict_json_has_no_nan_and_says_why_a_value_is_null():
    text = strict_json.dumps({"sweep": {"eso_mpc": {"hip_mu_mean_deg": math.nan, "runs": [1.0, math.inf]}}})
    doc = json.loads(text, parse_constant=lambda c: pytest.fail(f"non-standard JSON constant {c}"))
    assert doc["sweep"]["eso_mpc"]["hip_mu_mean_deg"] is None and doc["sweep"]["eso_mpc"]["runs"] == [1.0, None]
    assert set(doc["null_reasons"]) == {"sweep.eso_mpc.hip_mu_mean_deg", "sweep.eso_mpc.runs[1]"}


def test_a_sweep_where_every_draw_diverges_fails_its_check(tmp_path, capsys, monkeypatch):
    import exohil.tools.cli.sweep as cmd
    rows = {"eso_mpc": {"draws": 2, "diverged": 2, "transient": 0, "chattering": 0, "hip_mu_mean_deg": math.nan,
                        "hip_mu_worst_deg": math.nan, "knee_mu_mean_deg": math.nan, "knee_mu_worst_deg": math.nan,
                        "runs": []}}
    monkeypatch.setattr(cmd, "sweep", lambda *a, **k: {"first_seed": 1000, "controllers": rows, "skipped": {}})
    bounds = checks_file(tmp_path, "[sweep]\ndiverged_draws = 0\nhip_mu_worst_deg = 1\n")
    assert main(["sweep", "--draws", "2", "--check", bounds, "--json", str(tmp_path / "s.json")]) == 1
    out = capsys.readouterr().out
    assert "sweep.eso_mpc.diverged_draws" in out and "ERROR (not measured in this run)" in out
    assert json.loads((tmp_path / "s.json").read_text())["controllers"]["eso_mpc"]["hip_mu_worst_deg"] is None
