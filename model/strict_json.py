"""Strict JSON (RFC 8259) for every document the rig writes: no ``NaN`` or ``Infinity``, which
strict parsers reject. A non-finite number becomes ``null`` and its path is listed, with the
value it had, under ``"null_reasons"`` at the top of the document."""
from __future__ import annotations

import json
import math


def _clean(value, path: str, reasons: dict):
    if isinstance(value, float) and not math.isfinite(value):
        reasons[path] = f"not a finite number ({value}): not measurable in this run"
        return None
    if isinstance(value, dict):
        return {k: _clean(v, f"{path}.{k}" if path else str(k), reasons) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_clean(v, f"{path}[{i}]", reasons) for i, v in enumerate(value)]
    if hasattr(value, "item") and callable(value.item):        # numpy scalars
        return _clean(value.item(), path, reasons)
    return value


def dumps(data: dict, indent: int | None = 2) -> str:
    """``data`` as strict JSON text (ending with a newline)."""
    reasons: dict = {}
    clean = _clean(data, "", reasons)
    if reasons and isinstance(clean, dict):
        clean = {**clean, "null_reasons": {**clean.get("null_reasons", {}), **reasons}}
    return json.dumps(clean, indent=indent, allow_nan=False) + "\n"
