"""Shared output helpers of the subcommands: the Table 2 layout, JSON files, progress bars."""
from __future__ import annotations

import json
import sys
from pathlib import Path

from model.reference import JOINTS
from tools.errors import UserError


def write_json(path: str | Path, data: dict) -> None:
    """Write ``data`` as indented JSON; a path that cannot be written is a one-line user error."""
    try:
        Path(path).write_text(json.dumps(data, indent=2, sort_keys=False) + "\n")
    except OSError as err:
        raise UserError(f"--json {path}: cannot write: {err.strerror}") from None


def table2(rows: dict[str, dict]) -> str:
    """Per-controller Me, μ, σ (deg) of hip and knee in the layout of the paper's Table 2."""
    head = f"{'controller':<20}" + "".join(f"| {j:^26} " for j in JOINTS)
    sub = f"{'':<20}" + "".join(f"| {'Me':>8}{'mu':>9}{'sigma':>9} " for _ in JOINTS)
    lines = [head, sub, "-" * len(sub)]
    for name, m in rows.items():
        lines.append(f"{name:<20}" + "".join(
            f"| {m[j]['Me_deg']:8.4f}{m[j]['mu_deg']:9.4f}{m[j]['sigma_deg']:9.4f} " for j in JOINTS))
    return "\n".join(lines) + "\n(degrees; Me = max |e| eq. 23, mu = mean |e| eq. 24, sigma eq. 25)"


def add_arith_option(p, help: str = "arithmetic of the observer + MPC law: float64 or the bit-accurate "
                                      "fixed-point integer model (default float)") -> None:
    from firmware.observer_mpc import ARITH_MODES
    p.add_argument("--arith", choices=ARITH_MODES, default="float", help=help)


def progress_bar(total: int, description: str):
    """A tqdm progress bar on stderr (silent when stderr is not a terminal), as a callback."""
    from tqdm import tqdm
    bar = tqdm(total=total, desc=description, unit="cycle", file=sys.stderr, leave=False,
               disable=not sys.stderr.isatty(), mininterval=0.2)

    def update(done: int, _total: int) -> None:
        bar.n = done
        if done >= _total:
            bar.close()
        else:
            bar.refresh() if done % 50 == 0 else None
    return update


def add_scenario_option(parser) -> None:
    """``--scenario FILE``, the same on every subcommand."""
    parser.add_argument("--scenario", metavar="FILE", help="scenario TOML (default: the packaged default.toml)")


def add_json_option(parser, what: str = "the results") -> None:
    """``--json OUT``, the same on every subcommand."""
    parser.add_argument("--json", metavar="OUT", help=f"write {what} as JSON (layout: docs/cli.md)")


def add_record_options(parser, default_out: str) -> None:
    """``--out DIR``, ``--no-rerun`` and ``--plot`` of the commands that record runs."""
    parser.add_argument("--out", default=default_out, metavar="DIR", help=f"output directory (default {default_out})")
    parser.add_argument("--no-rerun", action="store_true", help="do not write the Rerun recording")
    parser.add_argument("--plot", action="store_true", help="also draw PNG figures into --out")


def output_dir(path: str) -> "Path":
    """``path`` created; a path that cannot be created is a one-line user error."""
    out = Path(path)
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as err:
        raise UserError(f"--out {path}: cannot create: {err.strerror}") from None
    return out
