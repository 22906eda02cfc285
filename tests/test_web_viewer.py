"""``exohil view --web`` in headless Chromium (Debian's, driven by Playwright): the page loads
the run from 127.0.0.1 only, the project's blueprint applies (its view names, not the viewer's
own layout), the recording's entities are in the viewer's state, and the viewer has not
panicked. Every request that is not to 127.0.0.1 is blocked and the viewer's analytics are
off. The screenshot is kept in the run directory (``web_viewer.png``)."""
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
pytestmark = pytest.mark.skipif(CHROMIUM is None, reason="Debian's chromium is not installed (scripts/setup.sh "
                                                         "installs it where apt is usable)")
LOCAL = re.compile(r"^(https?|wss?)://127\.0\.0\.1[:/]")
FLAGS = ["--headless=new", "--no-sandbox", "--use-angle=swiftshader", "--enable-unsafe-swiftshader"]
VIEWS = ("hip: angle (deg)", "knee: motor torque (N", "leg (sagittal)", "controller and drive states")
ENTITIES = ("/hip/angle", "/knee/torque", "/leg", "/state")


def viewer_state(page) -> str:
    """The viewer's own account of what it shows (its state, as printable text)."""
    return page.evaluate("(() => { const h = window._handle; if (!h) return ''; try { const a = h.viewer_state();"
                         " return Array.from(a, c => (c >= 32 && c < 127) ? String.fromCharCode(c) : '|').join('');"
                         " } catch (e) { return ''; } })()")


def test_the_web_viewer_shows_the_run_with_its_blueprint(tmp_path):
    env = {**os.environ, "XDG_CONFIG_HOME": str(tmp_path / "config"), "XDG_DATA_HOME": str(tmp_path / "data")}
    rerun = Path(sys.executable).with_name("rerun")
    subprocess.run([str(rerun), "analytics", "disable"], env=env, capture_output=True, check=True, timeout=60)
    out = tmp_path / "run"
    subprocess.run([sys.executable, "-m", "exohil", "rehearse", "--cycles", "150", "--out", str(out)], env=env,
                   capture_output=True, check=True, timeout=300)
    served = open(tmp_path / "served.txt", "w")
    server = subprocess.Popen([sys.executable, "-m", "exohil", "view", "--web", str(out)], stdout=served,
                              stderr=subprocess.STDOUT, env=env)
    blocked: list[str] = []
    try:
        end = time.monotonic() + 60
        while time.monotonic() < end and "Rerun web viewer: " not in (tmp_path / "served.txt").read_text():
            time.sleep(0.2)
        url = (tmp_path / "served.txt").read_text().split("Rerun web viewer: ")[1].split()[0]
        assert LOCAL.match(url), url
        with playwright.sync_playwright() as p:
            browser = p.chromium.launch(executable_path=CHROMIUM, headless=True, args=FLAGS)
            page = browser.new_page(viewport={"width": 1600, "height": 1000})
            page.route("**/*", lambda r: r.continue_() if LOCAL.match(r.request.url)
                       else (blocked.append(r.request.url), r.abort()))
            page.goto(url)
            state, end = "", time.monotonic() + 180                   # the 43 MB .wasm, then the data
            while time.monotonic() < end and not all(v in state for v in VIEWS):
                time.sleep(1)
                state = viewer_state(page)
            time.sleep(3)                                              # let the plots draw
            page.screenshot(path=str(out / "web_viewer.png"))
            panicked = page.evaluate("window._handle ? window._handle.has_panicked() : null")
            browser.close()
    finally:
        server.terminate()
        server.wait(30)
        served.close()
    missing_views = [v for v in VIEWS if v not in state]
    assert not missing_views, f"the run's blueprint did not apply: {missing_views} not in the viewer's state"
    assert all(e in state for e in ENTITIES), state[:2000]
    assert panicked is False
    assert (out / "web_viewer.png").stat().st_size > 50_000
    assert all(not LOCAL.match(u) for u in blocked)                  # only foreign hosts were blocked
