"""The Rerun viewer a live rehearsal streams to (``exohil rehearse --live``): a native window
when there is a display, else the web viewer served to a browser; either way its data server
listens on 127.0.0.1 only. It keeps running after the rehearsal, for the user to look at."""
from __future__ import annotations

import subprocess
from pathlib import Path

from exohil.tools.cmd_view import free_port, has_display, served_url, viewer_command
from exohil.tools.errors import UserError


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
