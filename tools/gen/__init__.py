"""Generators of committed files (``python -m exohil.tools.gen.X``) and the fixed-point C check."""
from __future__ import annotations

from pathlib import Path

#: the repository's root (tools/gen/ is two folders below it)
ROOT = Path(__file__).resolve().parents[2]


def write_generated(relative: str, text: str) -> Path:
    """Write a generated file of the repository (``docs/scenarios.md``, ``dbc/exohil.dbc``) and say so."""
    path = ROOT / relative
    path.write_text(text)
    print(f"wrote {path}")
    return path
