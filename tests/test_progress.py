"""Progress where its user looks (tools/rig/progress.py): a tqdm bar on a terminal (a pty here), plain
lines at every 10 % and at least every EVERY_S seconds without one (a pipe, a CI log)."""
from __future__ import annotations

import fcntl
import io
import os
import pty
import re
import select
import struct
import subprocess
import sys
import termios
import time

import pytest

from exohil.tools.rig.progress import Progress


def test_without_a_terminal_a_line_at_every_tenth_and_phases_on_lines_of_their_own():
    out = io.StringIO()
    with Progress("run", 200, stream=out, tty=False) as progress:
        progress.phase("boot: both drives up")
        for done in range(0, 201, 4):
            progress(done, 200)
    lines = out.getvalue().splitlines()
    assert lines[0].startswith("run: boot: both drives up (")
    counted = [line for line in lines[1:] if "cycles (" in line]
    assert [re.search(r"\((\d+) %\)", line).group(1) for line in counted] == [str(p) for p in range(10, 101, 10)]
    assert "\r" not in out.getvalue()


def test_without_a_terminal_a_silent_stretch_still_gets_a_line_every_few_seconds():
    out = io.StringIO()
    with Progress("compare", unit="run", stream=out, tty=False, every_s=0.3) as progress:
        progress(1)
        progress.phase("drawing the figures")
        deadline = time.monotonic() + 20.0           # bounded: the ticker's line, or the test fails
        while "still at drawing the figures" not in out.getvalue() and time.monotonic() < deadline:
            time.sleep(0.05)
    assert "compare: still at drawing the figures" in out.getvalue()
    before = out.getvalue()
    time.sleep(0.8)                                  # closed: the ticker is gone
    assert out.getvalue() == before


def _read_all(fd: int, proc, timeout_s: float = 120.0) -> str:
    chunks, deadline = [], time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if select.select([fd], [], [], 0.2)[0]:
            try:
                data = os.read(fd, 65536)
            except OSError:                          # the child closed the pty
                break
            if not data:
                break
            chunks.append(data)
        elif proc.poll() is not None:
            break
    return b"".join(chunks).decode(errors="replace")


@pytest.mark.slow
@pytest.mark.bus
def test_on_a_terminal_a_bar_that_never_shares_a_line_with_the_lines_before_it(tmp_path):
    # exohil rehearse on a pty: the bar redraws with \r, and nothing printed before it is torn
    master, slave = pty.openpty()
    fcntl.ioctl(slave, termios.TIOCSWINSZ, struct.pack("HHHH", 24, 120, 0, 0))   # a terminal has a width
    proc = subprocess.Popen([sys.executable, "-m", "exohil", "rehearse", "--cycles", "400", "--no-rerun",
                             "--out", str(tmp_path / "run")], stdout=slave, stderr=slave, close_fds=True)
    os.close(slave)
    try:
        text = _read_all(master, proc)
    finally:
        proc.wait(120)
        os.close(master)
    assert proc.returncode == 0, text[-2000:]
    assert re.search(r"\r[^\n]*/400", text), text[-2000:]       # the tqdm bar, redrawn in place
    # every line printed before the bar's first frame ends before it: the phases and the bus line
    first_bar = text.index("rehearse:", text.index("running:"))
    before = text[:first_bar]
    assert "bus: " in before and "drives up:" in before and before.rstrip("\r").endswith("\n")
    assert not re.search(r"cycles \(\d+ %\)", text)             # no plain count lines on a terminal
