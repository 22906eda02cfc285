"""The package as a user installs it: every subpackage in the wheel, one top-level import
package, and the wheel installed into a fresh venv runs a short rehearsal."""
import subprocess
import sys
import sysconfig
import tomllib
import zipfile
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


def listed_packages() -> set[str]:
    return set(tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["setuptools"]["packages"])


def test_every_folder_with_an_init_is_a_listed_subpackage():
    folders = {"exohil." + ".".join(p.parent.relative_to(ROOT).parts) for p in ROOT.rglob("__init__.py")
               if p.parent != ROOT and not {".venv", "tests", "out", "build"} & set(p.relative_to(ROOT).parts)}
    assert folders | {"exohil"} == listed_packages()


@pytest.mark.slow
@pytest.mark.bus
def test_the_wheel_installed_in_a_fresh_venv_runs_a_rehearsal(tmp_path):
    built = subprocess.run([sys.executable, "-m", "pip", "wheel", str(ROOT), "--no-deps", "-q", "-w",
                            str(tmp_path / "dist")], capture_output=True, text=True, timeout=300)
    assert built.returncode == 0, built.stderr
    wheel = next((tmp_path / "dist").glob("exohil-*.whl"))
    tops = {name.split("/")[0] for name in zipfile.ZipFile(wheel).namelist()}
    assert tops == {"exohil", wheel.name.split("-")[0] + "-" + wheel.name.split("-")[1] + ".dist-info"}
    venv = tmp_path / "venv"
    subprocess.run([sys.executable, "-m", "venv", "--without-pip", str(venv)], check=True, timeout=120)
    site = Path(subprocess.run([str(venv / "bin" / "python"), "-c", "import sysconfig; print(sysconfig.get_path('purelib'))"],
                               capture_output=True, text=True, check=True).stdout.strip())
    # the dependencies come from this environment's site-packages (a path, not a site dir: its
    # .pth files, among them the editable install of this checkout, are not processed)
    (site / "deps.pth").write_text(sysconfig.get_path("purelib") + "\n")
    installed = subprocess.run([sys.executable, "-m", "pip", "--python", str(venv / "bin" / "python"), "install",
                                "--no-deps", "-q", str(wheel)], capture_output=True, text=True, timeout=300)
    assert installed.returncode == 0, installed.stderr
    where = subprocess.run([str(venv / "bin" / "python"), "-c", "import exohil; print(exohil.__file__)"],
                           capture_output=True, text=True, cwd=tmp_path, check=True).stdout
    assert where.startswith(str(site)), where                     # the wheel's copy, not this checkout
    assert subprocess.run([str(venv / "bin" / "exohil"), "--help"], capture_output=True, cwd=tmp_path,
                          timeout=60).returncode == 0
    run = subprocess.run([str(venv / "bin" / "exohil"), "rehearse", "--cycles", "100", "--no-rerun", "--out", "run"],
                         capture_output=True, text=True, cwd=tmp_path, timeout=300)
    assert run.returncode == 0 and "Traceback" not in run.stderr, run.stderr
    assert (tmp_path / "run" / "metrics.json").exists() and "ending: completed" in run.stdout
    # the run directory stands alone: the bus's descriptions beside its log, also from the wheel
    assert (tmp_path / "run" / "exohil.dbc").read_bytes() == (ROOT / "dbc" / "exohil.dbc").read_bytes()
    assert (tmp_path / "run" / "drive.eds").exists()


def tracked_files() -> list[Path]:
    listed = subprocess.run(["git", "ls-files"], cwd=ROOT, capture_output=True, text=True, timeout=60)
    return [ROOT / name for name in listed.stdout.splitlines()] if listed.returncode == 0 else []


def test_nothing_in_the_repository_points_outside_it():
    # a clone has no ../shared: every fact the code and docs cite is carried into docs/sources.md
    outside = [str(p.relative_to(ROOT)) for p in tracked_files() if p.suffix in (".py", ".md", ".toml", ".txt")
               and p.exists() and p != Path(__file__) and "../" + "shared" in p.read_text(encoding="utf-8")]
    assert tracked_files() and outside == []


def test_the_license_is_the_one_the_metadata_names():
    license_text = (ROOT / "LICENSE").read_text()
    project = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]
    named = project.get("license")
    named = named if isinstance(named, str) else (named or {}).get("text", "")
    assert "MIT" in named and license_text.startswith("MIT License") and "exohil" in license_text
