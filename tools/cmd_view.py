"""``exohil view DIR|FILE``: open a run's recordings in the Rerun viewer."""
from __future__ import annotations

import shutil
import subprocess
import sys
from pathlib import Path

from tools.errors import UserError


def add_subparser(sub) -> None:
    p = sub.add_parser("view", help="open a run directory's .rrd files (or one file) in the Rerun viewer")
    p.add_argument("path", metavar="DIR|FILE", help="a run directory (rehearse/compare/step --out) or an .rrd file")
    p.add_argument("--print", action="store_true", dest="print_only", help="print the viewer command, do not run it")
    p.set_defaults(run=run)


def recordings(path: str) -> list[Path]:
    """The .rrd files to open: every one in a directory (one recording), or the file itself."""
    p = Path(path)
    if p.is_dir():
        files = sorted(p.glob("*.rrd"))
        if not files:
            raise UserError(f"{path}: no .rrd files in this directory (was the run made with --no-rerun?)")
        return files
    if p.suffix != ".rrd":
        raise UserError(f"{path}: expected a run directory or an .rrd file")
    if not p.exists():
        raise UserError(f"{path}: no such file")
    return [p]


def viewer_command(files: list[Path]) -> list[str]:
    exe = shutil.which("rerun") or str(Path(sys.executable).with_name("rerun"))
    return [exe, *map(str, files)]


def run(args) -> int:
    command = viewer_command(recordings(args.path))
    if args.print_only:
        print(" ".join(command))
        return 0
    try:
        return subprocess.call(command)
    except FileNotFoundError:
        raise UserError("the Rerun viewer (rerun, from rerun-sdk) is not installed in this environment") from None
