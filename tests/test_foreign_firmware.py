"""``rehearse --firmware-cmd``: a firmware that is not ours in our firmware's place, with our
plant, logger and analysis around it; and ``examples/foreign_firmware.py``, written from the
checklist of docs/bus.md with python-can, canopen and the generated C step only, on every drive
profile (docs/bus.md, "A foreign firmware in rehearse")."""
import ast
import json
import shutil
import subprocess
import sys
from pathlib import Path

import pytest
from conftest import without_progress

from exohil.bus.recorder import find_log, read_log
from exohil.dbc.drive_profiles import PROFILES
from exohil.tools.rig.run_analysis import read_facts, run_document, run_scenario, summary_text

ROOT = Path(__file__).resolve().parents[1]
EXAMPLE = ROOT / "examples" / "foreign_firmware.py"
FOREIGN = f"{{python}} {EXAMPLE} --brief {{brief}}"
NEEDS_GCC = pytest.mark.skipif(shutil.which("gcc") is None, reason="no gcc (bash scripts/setup.sh installs it)")
#: each drive profile and the packaged scenario that runs it
PROFILE_SCENARIOS = {"exohil": None, "minimal": "model/scenarios/drives_minimal.toml",
                     "akd": "model/scenarios/drives_akd.toml"}


def rehearse(out: Path, *args: str, timeout_s: float = 300) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "exohil", "rehearse", "--no-rerun", "--out", str(out), *args],
                          capture_output=True, text=True, timeout=timeout_s, cwd=out.parent)


def explain(out: Path, done) -> str:
    """What a failed run said: the rehearsal's stderr and the foreign firmware's and plant's logs."""
    logs = {name: (out / name).read_text()[-1500:] for name in ("firmware.stderr.txt", "plant.stderr.txt")
            if (out / name).exists()}
    return f"exit {done.returncode}: {done.stderr[-1500:]}\n" + "\n".join(f"{n}: {t}" for n, t in logs.items())


def test_every_profile_has_a_scenario_here():
    assert set(PROFILE_SCENARIOS) == set(PROFILES)


def test_the_example_imports_nothing_of_exohil():
    """python-can, canopen, ctypes and the standard library only (the embedded bus's python-can
    interface is loaded by python-can itself, as a SocketCAN driver would be)."""
    tree = ast.parse(EXAMPLE.read_text())
    imported = {a.name.split(".")[0] for n in ast.walk(tree) if isinstance(n, ast.Import) for a in n.names}
    imported |= {n.module.split(".")[0] for n in ast.walk(tree) if isinstance(n, ast.ImportFrom)}
    assert imported - set(sys.stdlib_module_names) == {"can", "canopen"}


@NEEDS_GCC
@pytest.mark.slow
@pytest.mark.bus
@pytest.mark.parametrize("profile", sorted(PROFILE_SCENARIOS))
def test_the_foreign_example_runs_the_gait_with_verdict_ok_on_every_drive_profile(profile, tmp_path):
    out = tmp_path / "run"
    scenario = ["--scenario", str(ROOT / PROFILE_SCENARIOS[profile])] if PROFILE_SCENARIOS[profile] else []
    checks = tmp_path / "checks.toml"            # --check judges it as it judges ours
    checks.write_text('[tracking]\nknee_mu_deg = 1.4\nverdict = ["ok"]\n[ending]\nkind = "completed"\n')
    done = rehearse(out, *scenario, "--cycles", "1000", "--firmware-cmd", FOREIGN, "--check", str(checks),
                    "--junit", str(tmp_path / "checks.xml"))
    assert done.returncode == 0, explain(out, done)
    assert "3 of 3 checks pass" in done.stdout and 'failures="0"' in (tmp_path / "checks.xml").read_text()
    m = json.loads((out / "metrics.json").read_text())
    assert "timing" not in m["bus"]                       # lock-step: no timing of the bus log; had it run
    facts = read_facts(out)                               # in real time, the bus log's is its timing
    as_realtime = run_document(run_scenario(out, facts)[0], out, {**facts, "realtime": True})
    assert as_realtime["bus"]["timing"]["sync_period_error_us"]["count"] > 1000
    assert "on the bus log: SYNC period error" in summary_text(as_realtime)
    assert m["ending"]["kind"] == "completed" and m["verdict"]["overall"] == "ok"
    assert m["exit_codes"]["firmware"] == 0 and m["foreign_firmware"]["command"] == FOREIGN
    assert not (out / "firmware.json").exists()              # ours did not run
    assert m["plant"]["cycles"] == 1000
    fw_log = (out / "firmware.stderr.txt").read_text()
    assert "1000 cycles, ended in order" in fw_log and "Traceback" not in fw_log
    lacking = PROFILES[profile].absent             # what the profile lacks, the example heard as aborts
    assert ("the drive has none" in fw_log) == bool(lacking & {0x1019, 0x1006, 0x6007, 0x6072})
    frames = [msg for msg in read_log(find_log(out))]
    ids = [msg.arbitration_id for msg in frames]
    assert ids.count(0x201) >= 1000 and ids.count(0x202) >= 1000
    # it ended as the checklist says: NMT pre-operational to each drive, the consumers off (1016h:1 = 0,
    # an SDO download of 4 bytes), the last heartbeat pre-operational
    assert [bytes(m.data) for m in frames if m.arbitration_id == 0][-2:] == [b"\x80\x01", b"\x80\x02"]
    disarm = {n: [bytes(m.data) for m in frames if m.arbitration_id == 0x600 + n][-1] for n in (1, 2)}
    assert all(d[:4] == b"\x23\x16\x10\x01" and d[4:] == b"\0\0\0\0" for d in disarm.values()), disarm
    assert [bytes(m.data) for m in frames if m.arbitration_id == 0x710][-1] == b"\x7f"
    assert ids.count(0x081) == ids.count(0x082) == 0          # no EMCY from either drive, start to end


@NEEDS_GCC
def test_the_foreign_command_gets_the_bus_in_its_argv_and_environment(tmp_path):
    """A stand-in that only reports what it was given, then exits 0."""
    probe = tmp_path / "probe.py"
    probe.write_text("import json, os, sys\n"
                     "json.dump({'argv': sys.argv[1:], 'env': {k: os.environ.get(k) for k in "
                     "('CAN_INTERFACE', 'CAN_CHANNEL', 'EXOHIL_BRIEF', 'EXOHIL_RUN_DIR')}}, "
                     "open(sys.argv[1], 'w'))\n")
    out = tmp_path / "run"
    report = tmp_path / "report.json"
    done = rehearse(out, "--cycles", "100", "--firmware-cmd",
                    f"{{python}} {probe} {report} {{interface}} {{channel}} {{brief}} {{ts_s}} {{cycles}} {{eds}}")
    assert done.returncode == 0, explain(out, done)
    got = json.loads(report.read_text())
    _, interface, channel, brief_path, ts_s, cycles, eds = got["argv"]
    assert (interface, got["env"]["CAN_INTERFACE"]) == ("exohil", "exohil")
    assert channel == got["env"]["CAN_CHANNEL"] and channel
    assert brief_path == got["env"]["EXOHIL_BRIEF"] == str(out / "firmware_brief.json")
    assert (ts_s, cycles) == ("0.002", "100") and Path(eds) == out / "drive.eds" and Path(eds).exists()
    brief = json.loads(Path(brief_path).read_text())
    assert brief["bus"]["channel"] == channel and brief["cycles"] == 100 and brief["nodes"]["hip"] == 1
    assert Path(brief["c_library"]).exists() and Path(brief["reference"]).exists()
    m = json.loads((out / "metrics.json").read_text())
    assert m["foreign_firmware"]["argv"][:3] == [sys.executable, str(probe), str(report)]



@NEEDS_GCC
def test_a_foreign_firmware_that_fails_is_a_failed_run_with_its_outputs(tmp_path):
    out = tmp_path / "run"
    done = rehearse(out, "--cycles", "100", "--firmware-cmd",
                    "{python} -c \"import sys; print('no drive found', file=sys.stderr); sys.exit(3)\"")
    assert done.returncode == 1
    err = without_progress(done.stderr).strip().splitlines()[-1]
    assert "firmware process exited with code 3" in err and "no drive found" in err
    m = json.loads((out / "metrics.json").read_text())
    assert m["ending"]["kind"] == "firmware failed" and m["verdict"]["overall"] == "firmware failed"
    assert (out / "summary.txt").exists()


@pytest.mark.parametrize("args, expected", [
    (["--firmware-cmd", "{python} fw.py {nope}"], "unknown placeholder {nope}"),
    (["--firmware-cmd", "no-such-firmware --brief {brief}"], "no-such-firmware: no such program"),
    (["--firmware-cmd", "fw \"unclosed"], "No closing quotation"),
    (["--firmware-cmd", "{python} fw.py", "--arith", "fixed"], "--arith fixed: the arithmetic is the foreign"),
])
def test_a_bad_firmware_command_is_one_line_before_anything_starts(args, expected, tmp_path):
    out = tmp_path / "run"
    done = rehearse(out, "--cycles", "100", *args, timeout_s=120)
    err = without_progress(done.stderr).strip()
    assert done.returncode == 2 and err.count("\n") == 0 and expected in err, done.stderr
    assert not (out / "bus.log").exists()
