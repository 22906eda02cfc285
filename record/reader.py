"""Reading recordings back (tests, tools): entity -> cycles and values, over one or more files."""
from __future__ import annotations

from pathlib import Path

import numpy as np
from rerun.chunk import RrdReader


def read_entities(*paths: str | Path) -> dict[str, dict[str, np.ndarray | list]]:
    """{entity path: {"cycle": int array, "values": list}} sorted by cycle; values are the
    first component column of each row (a scalar, a state, a text)."""
    rows: dict[str, list] = {}
    for path in paths:
        store = RrdReader(str(path)).store().stream().collect()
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
