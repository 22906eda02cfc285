"""Files whose room is taken before a run and filled after it: a run directory that fills up
(a small disk, a long recording) still gets the small files that say how the run ended
(``metrics.json``, ``summary.txt``, ``firmware.json``, ``plant.json``).

``reserve`` writes the file full of spaces at the start; ``write_reserved`` later writes the
text over them in place and cuts the rest, which needs no new room as long as the text fits
the reservation. Until then the file reads as empty JSON (not valid: a reader says so).
"""
from __future__ import annotations

from pathlib import Path

#: room taken for each file (bytes): a default rehearsal's metrics.json is about 6 kB, its
#: firmware.json 2 kB, a real-time run's with its histograms some 10 kB
RESERVE_BYTES = 64 * 1024


def reserve(path: Path, size: int = RESERVE_BYTES) -> None:
    """Take ``size`` bytes of room for ``path`` now (OSError if there is none)."""
    with open(path, "wb") as f:
        f.write(b" " * size)
        f.flush()


def write_reserved(path: Path, text: str) -> None:
    """Write ``text`` into ``path``, over its reservation if it has one (OSError if it does
    not fit and the disk is full)."""
    data = text.encode("utf-8")
    try:
        f = open(path, "r+b")
    except FileNotFoundError:
        f = open(path, "wb")
    with f:
        f.write(data)
        f.truncate(len(data))
