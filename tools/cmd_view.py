"""``exohil view DIR|FILE``: open a run's recordings in the Rerun viewer, in a window or, with
``--web``, served to a browser from 127.0.0.1 only (no display needed)."""
from __future__ import annotations

import os
import shutil
import signal
import socket
import urllib.parse
import subprocess
import sys
from pathlib import Path

from exohil.tools.errors import UserError


def add_subparser(sub) -> None:
    p = sub.add_parser("view", help="open a run directory's .rrd files (or one file) in the Rerun viewer")
    p.add_argument("path", metavar="DIR|FILE", help="a run directory (rehearse/compare/step --out) or an .rrd file")
    p.add_argument("--print", action="store_true", dest="print_only", help="print the viewer command, do not run it")
    p.add_argument("--web", action="store_true", help="serve Rerun's web viewer on 127.0.0.1 and print its URL "
                                                     "(no window; open the URL in a browser; Ctrl-C ends it)")
    p.add_argument("--port", type=int, default=0, metavar="P",
                   help="with --web: the web page's port (default: a free one); the data port is chosen freely")
    p.set_defaults(run=run)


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


def run(args) -> int:
    files = recordings(args.path)
    if args.web:
        if not 0 <= args.port <= 65535:
            raise UserError(f"--port {args.port}: expected 0 (any free port) to 65535")
        command, url = web_command(files, args.port or free_port(), free_port())
    else:                                         # its servers on 127.0.0.1 too, not on every interface
        command, url = [viewer_command([])[0], "--bind", "127.0.0.1", *map(str, files)], None
    if args.print_only:
        print(" ".join(command) + (f"\nthen open {url}" if url else ""))
        return 0
    if url is None and not has_display():
        raise UserError("no display (DISPLAY and WAYLAND_DISPLAY are unset): use exohil view --web "
                        f"{args.path} and open the URL it prints in a browser")
    log_path = (Path(args.path) if Path(args.path).is_dir() else Path(args.path).parent) / "viewer.log"
    try:
        with open(log_path, "w") as log:
            # its own process group: the `rerun` entry script starts the viewer binary as a child,
            # and ending this command (Ctrl-C, SIGTERM) must end both
            viewer = subprocess.Popen(command, stdout=log, stderr=subprocess.STDOUT, start_new_session=True)
    except FileNotFoundError:
        raise UserError("the Rerun viewer (rerun, from rerun-sdk) is not installed in this environment") from None
    previous = signal.signal(signal.SIGTERM, _interrupt)
    try:
        if url:
            url = served_url(log_path, viewer) or url
            print(f"Rerun web viewer: {url}  (served from 127.0.0.1; viewer log {log_path}; Ctrl-C ends it)",
                  flush=True)
        return viewer.wait()
    except KeyboardInterrupt:
        return 0
    finally:
        signal.signal(signal.SIGTERM, previous)
        stop_group(viewer)


def _interrupt(*_):
    raise KeyboardInterrupt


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
