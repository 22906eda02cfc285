"""Reading recordings back (tests, tools): entity -> cycles and values, over one or more files."""
from __future__ import annotations

import warnings
from pathlib import Path

import numpy as np
from rerun.chunk import RrdReader


def _chunks(path: str | Path):
    """The file's chunks. A file whose writer was killed has no footer: it is read by a
    whole-file scan instead, up to the last complete message (``is_complete`` tells which)."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")           # rerun's note on footerless (killed) files
        reader = RrdReader(str(path))
        try:
            return reader.store().stream().collect()
        except RuntimeError:
            return reader.stream().collect()


def is_complete(path: str | Path) -> bool:
    """The file was closed by its writer (it has its footer)."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        try:
            RrdReader(str(path)).store()
        except RuntimeError:
            return False
    return True


def read_entities(*paths: str | Path) -> dict[str, dict[str, np.ndarray | list]]:
    """{entity path: {"cycle": int array, "values": list}} sorted by cycle; values are the
    first component column of each row (a scalar, a state, a text)."""
    rows: dict[str, list] = {}
    for path in paths:
        store = _chunks(path)
        for chunk in store.stream():
            batch = chunk.to_record_batch()
            names = batch.schema.names
            if "cycle" not in names:
                continue
            data = [n for n in names if ":" in n and not n.endswith(":level")]
            if not data:
                continue
            cycles = batch.column(names.index("cycle")).to_pylist()
            values = batch.column(names.index(data[0])).to_pylist()
            rows.setdefault(chunk.entity_path, []).extend(zip(cycles, values))
    out = {}
    for entity, pairs in rows.items():
        pairs.sort(key=lambda p: p[0])
        out[entity] = {"cycle": np.array([p[0] for p in pairs]),
                       "values": [p[1][0] if isinstance(p[1], list) and len(p[1]) == 1 else p[1] for p in pairs]}
    return out
