"""``exohil view DIR|FILE``: open a run's recordings in the Rerun viewer, in a window or, with
``--web``, served to a browser from 127.0.0.1 only (no display needed)."""
from __future__ import annotations

import signal
import subprocess
from pathlib import Path

from exohil.tools.rig.errors import UserError
from exohil.tools.rig.viewer import (free_port, has_display, recordings, served_url, stop_group, viewer_command,
                                     web_command)


def add_subparser(sub) -> None:
    p = sub.add_parser("view", help="open a run directory's .rrd files (or one file) in the Rerun viewer")
    p.add_argument("path", metavar="DIR|FILE", help="a run directory (rehearse/compare/step --out) or an .rrd file")
    p.add_argument("--print", action="store_true", dest="print_only", help="print the viewer command, do not run it")
    p.add_argument("--web", action="store_true", help="serve Rerun's web viewer on 127.0.0.1 and print its URL "
                                                     "(no window; open the URL in a browser; Ctrl-C ends it)")
    p.add_argument("--port", type=int, default=0, metavar="P",
                   help="with --web: the web page's port (default: a free one); the data port is chosen freely")
    p.set_defaults(run=run)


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


