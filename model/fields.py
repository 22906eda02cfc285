"""Declared parameters: one place for each parameter's doc, unit and accepted range.

Every parameter dataclass of the project declares its fields with :func:`param`. The range
metadata is used twice, from the same declaration: by ``__post_init__`` (through
:func:`check_ranges`) and by the scenario loader, which also uses it to reject wrong types and
to document every key (``docs/scenarios.md`` is checked against it by a test).
"""
from __future__ import annotations

import dataclasses
import math
from typing import Any


class ParamError(ValueError):
    """A parameter value outside its declared range. ``key`` names the field."""

    def __init__(self, key: str, message: str):
        super().__init__(f"{key}: {message}")
        self.key = key
        self.detail = message



def shown(value, limit: int = 80, raw: bool = False) -> str:
    """``repr(value)`` (``raw``: a string as it is) for an error message, cut to ``limit``
    characters (a 6 MB value is not echoed)."""
    text = value if raw and isinstance(value, str) else repr(value)
    return text if len(text) <= limit else f"{text[:limit - 1]}… ({len(text)} characters)"

def param(default: Any = dataclasses.MISSING, *, doc: str, lo: float | None = None,
          hi: float | None = None, lo_open: bool = False, choices: tuple | None = None):
    """A dataclass field with documentation and an accepted range.

    ``lo``/``hi`` are inclusive bounds unless ``lo_open`` (then ``> lo``).
    """
    meta = {"doc": doc, "lo": lo, "hi": hi, "lo_open": lo_open, "choices": choices}
    return dataclasses.field(default=default, metadata=meta)


def describe_range(meta: dict) -> str:
    """The accepted range of a field as the error messages and the docs write it."""
    if meta.get("choices"):
        return "one of " + ", ".join(repr(c) for c in meta["choices"])
    lo, hi = meta.get("lo"), meta.get("hi")
    op = ">" if meta.get("lo_open") else ">="
    if lo is not None and hi is not None:
        return f"{op} {lo:g} and <= {hi:g}" if meta.get("lo_open") else f"in [{lo:g}, {hi:g}]"
    if lo is not None:
        return f"{op} {lo:g}"
    if hi is not None:
        return f"<= {hi:g}"
    return "any value"


def check_value(name: str, value: Any, meta: dict) -> None:
    """Raise :class:`ParamError` when ``value`` is outside the range declared in ``meta``."""
    if meta.get("choices"):
        if value not in meta["choices"]:
            raise ParamError(name, f"expected {describe_range(meta)}, got {shown(value)}")
        return
    if isinstance(value, (int, float)) and not isinstance(value, bool):
        lo, hi = meta.get("lo"), meta.get("hi")
        bad = not math.isfinite(value)
        if lo is not None:
            bad |= value <= lo if meta.get("lo_open") else value < lo
        if hi is not None:
            bad |= value > hi
        if bad:
            raise ParamError(name, f"expected {describe_range(meta)}, got {shown(value)}")


def check_ranges(obj: Any) -> None:
    """Check every declared field of a dataclass instance (call from ``__post_init__``)."""
    for f in dataclasses.fields(obj):
        if "doc" in f.metadata:
            check_value(f.name, getattr(obj, f.name), f.metadata)
