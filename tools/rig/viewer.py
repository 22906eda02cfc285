"""The Rerun viewer a live rehearsal streams to (``exohil rehearse --live``): a native window
when there is a display, else the web viewer served to a browser; either way its data server
listens on 127.0.0.1 only. It keeps running after the rehearsal, for the user to look at. And
what ``exohil view`` starts the viewer with: the files of a run, the commands, free ports."""
from __future__ import annotations

import os
import shutil
import signal
import socket
import subprocess
import sys
import urllib.parse
from pathlib import Path

from exohil.tools.rig.errors import UserError


def start_live_viewer(out: Path, timeout_s: float = 30.0) -> tuple[str, str, int]:
    """Start the viewer; (gRPC URL for the recorders, what to open, pid)."""
    port = free_port()
    exe = viewer_command([])[0]
    command = [exe, "--bind", "127.0.0.1", "--port", str(port)]
    if not has_display():
        command += ["--serve-web", "--web-viewer-port", str(free_port())]
    log_path = out / "viewer.log"
    try:
        log = open(log_path, "w")
        viewer = subprocess.Popen(command, stdout=log, stderr=subprocess.STDOUT, start_new_session=True)
    except FileNotFoundError:
        raise UserError("--live: the Rerun viewer (rerun, from rerun-sdk) is not installed") from None
    grpc = f"rerun+http://127.0.0.1:{port}/proxy"
    if "--serve-web" not in command:                       # a window: nothing to open
        return grpc, "the Rerun viewer window", viewer.pid
    url = served_url(log_path, viewer, timeout_s)
    if url:
        return grpc, url, viewer.pid
    raise UserError(f"--live: the Rerun viewer did not start within {timeout_s:g} s (see {log_path})")


def recordings(path: str) -> list[Path]:
    """The files to open: every .rrd in a directory (one recording) and its blueprint (.rbl), or
    the file itself (with the blueprint saved beside it, if any)."""
    p = Path(path)
    if p.is_dir():
        files = sorted(p.glob("*.rrd"))
        if not files:
            raise UserError(f"{path}: no .rrd files in this directory (was the run made with --no-rerun?)")
        return files + sorted(p.glob("*.rbl"))        # the run's blueprint: its layout applies
    if p.suffix != ".rrd":
        raise UserError(f"{path}: expected a run directory or an .rrd file")
    if not p.exists():
        raise UserError(f"{path}: no such file")
    return [p] + ([p.with_suffix(".rbl")] if p.with_suffix(".rbl").exists() else [])


def viewer_command(files: list[Path]) -> list[str]:
    exe = shutil.which("rerun") or str(Path(sys.executable).with_name("rerun"))
    return [exe, *map(str, files)]


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def web_command(files: list[Path], web_port: int, data_port: int) -> tuple[list[str], str]:
    """The viewer serving ``files`` over HTTP and gRPC, both bound to 127.0.0.1, and the page's URL."""
    exe = viewer_command([])[0]
    command = [exe, "--bind", "127.0.0.1", "--port", str(data_port), "--serve-web",
               "--web-viewer-port", str(web_port), *map(str, files)]
    data = urllib.parse.quote(f"rerun+http://127.0.0.1:{data_port}/proxy", safe="")
    return command, f"http://127.0.0.1:{web_port}/?url={data}"


def served_url(log_path: Path, viewer, timeout_s: float = 30.0) -> str | None:
    """The page URL the viewer itself reports once it serves (its data server's port is its own
    choice when it serves files), with ``localhost`` written as 127.0.0.1."""
    import re
    import time
    end = time.monotonic() + timeout_s
    while time.monotonic() < end and viewer.poll() is None:
        text = re.sub(r"\x1b\[[0-9;]*m", "", log_path.read_text(errors="replace"))
        found = re.search(r"connect at (http://\S+)", text)
        if found:
            return found.group(1).replace("localhost", "127.0.0.1")
        time.sleep(0.1)
    return None


def has_display() -> bool:
    return sys.platform != "linux" or bool(os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY"))


def stop_group(proc, timeout_s: float = 10.0) -> None:
    """End a process started with ``start_new_session`` and everything it started."""
    try:
        os.killpg(proc.pid, signal.SIGTERM)
    except ProcessLookupError:
        return
    try:
        proc.wait(timeout_s)
    except subprocess.TimeoutExpired:
        os.killpg(proc.pid, signal.SIGKILL)
        proc.wait()
