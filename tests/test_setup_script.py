"""scripts/setup.sh: only the venv and the project install are fatal; an optional Debian package
that cannot be installed (here: apt-get failing as on a held dpkg lock) costs one warning line."""
from __future__ import annotations

import os
import shutil
import subprocess
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
#: what setup.sh runs besides the faked commands (no gcc, no chromium on this PATH)
TOOLS = ("dirname", "tail", "mktemp", "rm", "mkdir", "cat", "chmod")


def _fake(bin_dir: Path, name: str, body: str) -> None:
    path = bin_dir / name
    path.write_text("#!/bin/bash\n" + body + "\n")
    path.chmod(0o755)


def _setup(tmp_path: Path, pip_rc: int = 0, apt_rc: int = 100, uid: int = 0) -> subprocess.CompletedProcess:
    repo = tmp_path / "clone"
    (repo / "scripts").mkdir(parents=True)
    shutil.copy(ROOT / "scripts" / "setup.sh", repo / "scripts" / "setup.sh")
    fake = tmp_path / "bin"
    fake.mkdir()
    for tool in TOOLS:
        os.symlink(shutil.which(tool), fake / tool)
    # python3 -m venv .venv makes a venv whose pip exits with pip_rc
    _fake(fake, "python3", f'mkdir -p .venv/bin && printf "#!/bin/bash\\nexit {pip_rc}\\n" > .venv/bin/pip '
                           f'&& chmod +x .venv/bin/pip')
    _fake(fake, "id", f"echo {uid}")
    _fake(fake, "apt-get", 'echo "$@" >> "$(dirname "$0")/apt-calls"\n'
                           'echo "E: Could not get lock /var/lib/dpkg/lock-frontend. It is held by process 4242 (apt)"\n'
                           f"exit {apt_rc}")
    return subprocess.run([shutil.which("bash"), "scripts/setup.sh"], cwd=repo, capture_output=True, text=True,
                          env={"PATH": str(fake), "HOME": str(tmp_path)}, timeout=60)


def test_a_failing_apt_get_costs_a_warning_per_optional_package_not_the_setup(tmp_path):
    done = _setup(tmp_path)
    assert done.returncode == 0, done.stderr
    warnings = [line for line in done.stderr.splitlines() if "warning" in line]
    for pkg, skipped in (("gcc", "compile the generated C step"), ("chromium", "headless-browser test")):
        line = next(w for w in warnings if f"warning: {pkg} not installed" in w)
        assert "Could not get lock" in line and skipped in line and "will be skipped" in line
    calls = (tmp_path / "bin" / "apt-calls").read_text().splitlines()
    assert calls[0].endswith("update") and any(c.endswith("install --no-install-recommends gcc") for c in calls)


def test_without_root_nothing_is_tried_and_the_setup_succeeds(tmp_path):
    done = _setup(tmp_path, uid=1000)
    assert done.returncode == 0, done.stderr
    assert "needs root and apt-get" in done.stderr and not (tmp_path / "bin" / "apt-calls").exists()


def test_a_failing_project_install_is_fatal(tmp_path):
    done = _setup(tmp_path, pip_rc=1)
    assert done.returncode == 1 and not (tmp_path / "bin" / "apt-calls").exists()
