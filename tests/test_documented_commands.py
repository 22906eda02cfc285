"""Every command the README and docs/ show, run as a user would (a short variant where the full
one takes minutes), in one working directory in the order documented: each ends with exit 0,
or, where it needs what this machine has not (SocketCAN, a display), with a one-line error and
exit 2; never a traceback. And every option docs/cli.md lists exists on its command."""
import contextlib
import functools
import io
import os
import re
import shlex
import subprocess
import sys
from pathlib import Path

import pytest
from conftest import without_progress

ROOT = Path(__file__).resolve().parents[1]
DOCS = [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md"))]
SHORT = "short.toml"                      # 500 periods (1 s at the default 2 ms)
#: extra arguments that make a documented command short, by subcommand
SHORTER = {"rehearse": ["--cycles", "30"], "simulate": ["--cycles", "30"], "compare": ["--scenario", SHORT],
           "step": ["--scenario", SHORT], "sweep": ["--scenario", SHORT], "bench": ["--repeats", "1", "--sweep-draws", "0", "--startup-repeats", "0", "--soak-cycles", "0",
                     "--lockstep-cycles", "0"],
           "fixed-check": ["--random-steps", "200"], "faults": ["--only", "emcy_over_current"],
           "ablation": ["--scenario", SHORT], "timing_study": ["--scenario", SHORT, "--draws", "1", "--periods-ms", "10", "--timing", "next_sync"]}
REPLACE = {("sweep", "--draws"): "1", ("timing_study", "--draws"): "1",
           ("realtime_soak", "--minutes"): "0.05", ("realtime_soak", "--loads"): "0",
           ("realtime_soak", "--seconds"): "3"}
#: documented commands this test does not run in full, and why
NOT_RUN = {"tune": "about 8 minutes of design runs at 2 ms; the rule is tested in tests/test_designs.py"}
#: what this machine lacks for a command: the one-line error it must give instead
NEEDS = [("socketcan", "cannot open socketcan"), ("can0", "cannot open socketcan"), ("view", "no display"),
         ("firmware", "no bus configured"), ("c", "C compiler"), ("--firmware-cmd", "C compiler"),   # c: --arith c
         ("m4", "--arith m4 needs")]


def documented_commands() -> list[tuple[str, str]]:
    """(document, command line) of every indented code line that runs exohil or python -m exohil."""
    found = []
    for doc in DOCS:
        for line in doc.read_text().splitlines():
            m = re.match(r"^    (?:bash scripts/setup.sh && )?(?:\.venv/bin/)?(exohil .*|python -m exohil\.\S+.*)$", line)
            if m:
                found.append((doc.name, m.group(1).split("  #")[0].split(" # ")[0].strip()))
    return found


def argv_for(command: str) -> tuple[list[str], str]:
    words = shlex.split(re.sub(r"\[[^\]]*\]", "", command))     # optional parts left out
    if words[0] == "exohil":
        sub = words[1]
        argv = [sys.executable, "-m", "exohil", *words[1:]]
    else:
        sub = words[2].rsplit(".", 1)[-1]
        argv = [sys.executable, *words[1:]]
    argv = [str(ROOT / a) if a.startswith("model/scenarios/") else a for a in argv]
    argv = [re.sub(r"(?<![\w/.])examples/", f"{ROOT}/examples/", a) for a in argv]   # also inside a --firmware-cmd
    for i, a in enumerate(argv[:-1]):
        if (sub, a) in REPLACE:
            argv[i + 1] = REPLACE[(sub, a)]
    lengths = {"--duration"} if SHORTER.get(sub, [None])[0] == "--cycles" else set()   # the other length option
    if sub in SHORTER and not (set(SHORTER[sub][::2]) | lengths) & set(argv):
        argv += SHORTER[sub]
    return argv, sub


def test_the_docs_show_the_main_commands():
    subs = {argv_for(c)[1] for _, c in documented_commands()}
    assert {"rehearse", "compare", "view", "step", "sweep", "faults", "gains", "firmware", "ablation"} <= subs


def documented_check_file() -> str:
    """The checks file of docs/cli.md's CI example (the block that starts ``# ci.toml``)."""
    block = (ROOT / "docs" / "cli.md").read_text().split("    # ci.toml\n")[1].split("\n\n")[0]
    return "\n".join(line[4:] for line in block.splitlines()) + "\n"


@pytest.mark.slow
@pytest.mark.bus
def test_every_documented_command_runs_without_a_traceback(tmp_path):
    (tmp_path / SHORT).write_text("[run]\ncycles = 500\n[gait]\ncycles = 1\n")     # 1 s at the default 2 ms
    (tmp_path / "ci.toml").write_text(documented_check_file())
    ran = set()
    env = {k: v for k, v in os.environ.items() if k not in ("DISPLAY", "WAYLAND_DISPLAY")}
    problems = []
    for doc, command in documented_commands():
        argv, sub = argv_for(command)
        if sub in NOT_RUN or any(set(argv) <= set(earlier) for earlier in ran):
            continue                # the same command (or one with fewer options) ran already
        ran.add(tuple(argv))
        if "--web" in argv:                           # a server: it must say where it serves, then is stopped
            problems += serves(argv, tmp_path, env, f"{doc}: {command}")
            continue
        run = subprocess.run(argv, cwd=tmp_path, capture_output=True, text=True, timeout=600, env=env)
        lacking = next((why for need, why in NEEDS if need in command.split() or need == sub), None)
        if "Traceback" in run.stderr:
            problems.append(f"{doc}: {command}: traceback:\n{run.stderr[-2000:]}")
        elif stray_lines(run.stderr):
            problems.append(f"{doc}: {command}: a library's logging on stderr: {stray_lines(run.stderr)[:3]}")
        elif run.returncode != 0 and not (lacking and run.returncode == 2 and lacking in run.stderr
                                          and without_progress(run.stderr).count("\n") == 1):
            problems.append(f"{doc}: {command}: exit {run.returncode}: {run.stderr.strip()[-500:]}")
    for log in tmp_path.rglob("*.stderr.txt"):           # the processes' own logs in every run directory
        if stray_lines(log.read_text()):
            problems.append(f"{log.relative_to(tmp_path)}: a library's logging: {stray_lines(log.read_text())[:3]}")
    assert not problems, "\n".join(problems)


#: what a library prints when its logging or warnings reach a user's terminal: Python's default
#: logging format, a warning, python-can's complaint about a bus left open, canopen's SDO lines
STRAY = re.compile(r"^(DEBUG|INFO|WARNING|CRITICAL):|Warning: |was not properly shut down|Expedited (upload|download)")


def stray_lines(stderr: str) -> list[str]:
    return [line for line in stderr.splitlines() if STRAY.search(line)]


def test_stray_lines_are_recognised():
    assert stray_lines("INFO:canopen.sdo.client:Expedited upload for 0x1018:1\nrehearse: boot (1 s)\n") == [
        "INFO:canopen.sdo.client:Expedited upload for 0x1018:1"]
    assert stray_lines("x.py:3: RuntimeWarning: overflow encountered in multiply\n")
    assert not stray_lines("warning: rho reaches 1.0131 within the beta range parameters_20pct_extremes\n")


def serves(argv, cwd, env, what: str, timeout_s: float = 60.0) -> list[str]:
    """Start a serving command; it must print a 127.0.0.1 URL within ``timeout_s``."""
    import time
    out = Path(cwd) / "served.txt"
    with open(out, "w") as sink:
        server = subprocess.Popen(argv, cwd=cwd, stdout=sink, stderr=subprocess.PIPE, text=True, env=env)
        try:
            end = time.monotonic() + timeout_s
            while time.monotonic() < end and server.poll() is None and "http://127.0.0.1:" not in out.read_text():
                time.sleep(0.2)
        finally:
            server.terminate()
            _, err = server.communicate(timeout=30)
    text = out.read_text()
    if "http://127.0.0.1:" not in text or "Traceback" in err:
        return [f"{what}: no URL served on 127.0.0.1 within {timeout_s:g} s: {text.strip()} {err.strip()[-500:]}"]
    return []


def cli_table_rows() -> list[tuple[str, set[str]]]:
    text = (ROOT / "docs" / "cli.md").read_text()
    rows = []
    for cells in re.findall(r"^\| `([^|]*?(?:\\\|[^|]*?)*)` \|", text, re.M):
        for part in cells.split("`, `"):
            words = part.split()
            if re.fullmatch(r"[a-z][\w-]*", words[0]):         # a command's row (not the checks' table)
                rows.append((words[0], set(re.findall(r"(?<![\w-])(--?[a-zA-Z][\w-]*)", part))))
    return rows


@functools.lru_cache(maxsize=None)
def help_of(command: str) -> str:
    """``exohil COMMAND -h`` as a user sees it (in process: argparse prints it and exits 0)."""
    from exohil.tools.cli.main import main
    shown = io.StringIO()
    with contextlib.redirect_stdout(shown), pytest.raises(SystemExit) as done:
        main([command, "-h"])
    assert done.value.code == 0, command
    return shown.getvalue()


@pytest.mark.parametrize("command, options", cli_table_rows())
def test_every_option_in_the_cli_table_exists(command, options):
    helptext = help_of(command)
    missing = {o for o in options if not re.search(rf"(?<![\w-]){re.escape(o)}(?![\w-])", helptext)}
    assert not missing, f"docs/cli.md lists {sorted(missing)} for {command}; exohil {command} -h has no such option"


def test_the_commands_take_scenario_and_the_bus_options_as_docs_cli_says():
    text = (ROOT / "docs" / "cli.md").read_text()
    said = re.search(r"Every command but ((?:`[\w-]+`(?:, | and )?)+) takes `--scenario FILE`", text)
    assert said, "docs/cli.md no longer says which commands take --scenario"
    without = set(re.findall(r"`([\w-]+)`", said.group(1)))
    commands = {command for command, _ in cli_table_rows()}
    wrong = {c for c in commands if ("--scenario" in help_of(c)) == (c in without)}
    assert commands and not wrong, f"--scenario is not as docs/cli.md says for {sorted(wrong)}"
    # python-can's bus options on every command that opens a bus
    for command in ("rehearse", "plant", "firmware", "faults", "attach"):
        assert all(o in help_of(command) for o in ("--fd", "--data-bitrate", "--timing", "--bus-kwargs")), command

