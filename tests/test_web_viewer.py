"""``exohil view --web`` in headless Chromium (Debian's, driven by Playwright): the page loads
the run from 127.0.0.1 only, the project's blueprint applies (its view names, not the viewer's
own layout), the recording's entities are in the viewer's state, and the viewer has not
panicked. Every request that is not to 127.0.0.1 is blocked and the viewer's analytics are
off. The screenshot is kept in the run directory (``web_viewer.png``)."""
import json
import os
import re
import shutil
import subprocess
import sys
import time
from pathlib import Path

import pytest

CHROMIUM = shutil.which("chromium") or shutil.which("chromium-browser")
playwright = pytest.importorskip("playwright.sync_api", reason="playwright is not installed (pip install -e '.[dev]')")
pytestmark = [pytest.mark.slow, pytest.mark.bus, pytest.mark.browser,
              pytest.mark.skipif(CHROMIUM is None, reason="Debian's chromium is not installed (scripts/setup.sh "
                                                         "installs it where apt is usable)")]
LOCAL = re.compile(r"^(https?|wss?)://127\.0\.0\.1[:/]")
FLAGS = ["--headless=new", "--no-sandbox", "--use-angle=swiftshader", "--enable-unsafe-swiftshader"]
VIEWS = ("hip: angle (deg)", "knee: motor torque (N", "leg (sagittal)", "controller and drive states")
ENTITIES = ("/hip/angle", "/knee/torque", "/leg", "/state")


def viewer_state(page) -> str:
    """The viewer's own account of what it shows (its state, as printable text)."""
    return page.evaluate("(() => { const h = window._handle; if (!h) return ''; try { const a = h.viewer_state();"
                         " return Array.from(a, c => (c >= 32 && c < 127) ? String.fromCharCode(c) : '|').join('');"
                         " } catch (e) { return ''; } })()")


def private_env(tmp_path) -> dict:
    """The environment of the viewer processes: their own config directory, analytics off."""
    env = {**os.environ, "XDG_CONFIG_HOME": str(tmp_path / "config"), "XDG_DATA_HOME": str(tmp_path / "data")}
    env.pop("DISPLAY", None)
    env.pop("WAYLAND_DISPLAY", None)
    rerun = Path(sys.executable).with_name("rerun")
    subprocess.run([str(rerun), "analytics", "disable"], env=env, capture_output=True, check=True, timeout=60)
    return env


def look(url: str, screenshot: Path, want: tuple, timeout_s: float = 180) -> tuple[str, object, list]:
    """Open ``url`` in headless Chromium (foreign hosts blocked) until the viewer's state has
    every string of ``want``; (state, has_panicked, blocked URLs)."""
    assert LOCAL.match(url), url
    blocked: list[str] = []
    with playwright.sync_playwright() as p:
        browser = p.chromium.launch(executable_path=CHROMIUM, headless=True, args=FLAGS)
        page = browser.new_page(viewport={"width": 1600, "height": 1000})
        page.route("**/*", lambda r: r.continue_() if LOCAL.match(r.request.url)
                   else (blocked.append(r.request.url), r.abort()))
        page.goto(url)
        state, end = "", time.monotonic() + timeout_s                # the 43 MB .wasm, then the data
        while time.monotonic() < end and not all(v in state for v in want):
            time.sleep(1)
            state = viewer_state(page)
        time.sleep(3)                                                  # let the plots draw
        page.screenshot(path=str(screenshot))
        panicked = page.evaluate("window._handle ? window._handle.has_panicked() : null")
        browser.close()
    return state, panicked, blocked


def wait_for_line(path: Path, marker: str, timeout_s: float = 60) -> str:
    end = time.monotonic() + timeout_s
    while time.monotonic() < end:
        text = path.read_text() if path.exists() else ""
        if marker in text:
            return text.split(marker)[1].split()[0]
        time.sleep(0.2)
    raise AssertionError(f"no {marker!r} in {path}: {path.read_text() if path.exists() else ''}")


def viewers_of(out: Path, timeout_s: float = 10.0) -> list[str]:
    """Command lines of live viewer processes serving files of ``out`` (after ``timeout_s``)."""
    end = time.monotonic() + timeout_s
    while True:
        found = []
        for proc in Path("/proc").iterdir():
            try:
                cmd = (proc / "cmdline").read_bytes().replace(b"\0", b" ").decode()
                state = next(l for l in (proc / "status").read_text().splitlines() if l.startswith("State:"))
            except (OSError, StopIteration):
                continue
            if "rerun" in cmd and str(out) in cmd and "zombie" not in state:
                found.append(cmd)
        if not found or time.monotonic() > end:
            return found
        time.sleep(0.2)


def test_the_web_viewer_shows_the_run_with_its_blueprint(tmp_path):
    env = private_env(tmp_path)
    out = tmp_path / "run"
    subprocess.run([sys.executable, "-m", "exohil", "rehearse", "--cycles", "150", "--out", str(out)], env=env,
                   capture_output=True, check=True, timeout=300)
    served = open(tmp_path / "served.txt", "w")
    server = subprocess.Popen([sys.executable, "-m", "exohil", "view", "--web", str(out)], stdout=served,
                              stderr=subprocess.STDOUT, env=env)
    try:
        url = wait_for_line(tmp_path / "served.txt", "Rerun web viewer: ")
        state, panicked, blocked = look(url, out / "web_viewer.png", VIEWS)
    finally:
        server.terminate()
        server.wait(30)
        served.close()
    assert viewers_of(out) == []                      # ending exohil view ends the viewer it started
    missing_views = [v for v in VIEWS if v not in state]
    assert not missing_views, f"the run's blueprint did not apply: {missing_views} not in the viewer's state"
    assert all(e in state for e in ENTITIES), state[:2000]
    assert panicked is False
    assert (out / "web_viewer.png").stat().st_size > 50_000
    assert all(not LOCAL.match(u) for u in blocked)                  # only foreign hosts were blocked


def test_a_live_rehearsal_streams_both_processes_to_the_viewer(tmp_path):
    env = private_env(tmp_path)
    out = tmp_path / "live"
    printed = open(tmp_path / "rehearse.txt", "w")
    run = subprocess.Popen([sys.executable, "-m", "exohil", "rehearse", "--live", "--cycles", "300", "--out", str(out)],
                           stdout=printed, stderr=subprocess.STDOUT, env=env)
    viewer_pid = None
    try:
        url = wait_for_line(tmp_path / "rehearse.txt", "live: streaming to ")
        viewer_pid = int(wait_for_line(tmp_path / "rehearse.txt", "(viewer pid ").rstrip(";"))
        # the browser after the run: its software rendering takes both cores of this machine, enough
        # to starve the lock-step processes past the drives' heartbeat timeout (docs/recording.md)
        assert run.wait(120) == 0, (tmp_path / "rehearse.txt").read_text()[-2000:]
        state, panicked, _ = look(url, out / "live_viewer.png", VIEWS)    # the firmware's stream sends them
    finally:
        if run.poll() is None:
            run.kill()
        printed.close()
        if viewer_pid:
            os.killpg(viewer_pid, 15)                     # the viewer and the binary its entry script started
    recording_id = json.loads((out / "metrics.json").read_text())["recording"]["id"]
    assert all(v in state for v in VIEWS) and f"Recording:exohil:{recording_id}" in state and panicked is False
    assert (out / "firmware.rrd").stat().st_size > 10_000                     # and the files as without --live
