"""Per-cycle rows of a long run with flat memory: fixed-width float64 rows fill a numpy block;
a full block is appended to an unnamed temporary file and the block reused, so an hour-long
soak holds one block in memory, not a Python tuple per cycle (``docs/recording.md``, "Soaks").
``array()`` reads every row back (once, at the end of the run)."""
from __future__ import annotations

import tempfile

import numpy as np

BLOCK_ROWS = 4096


class RowStore:
    def __init__(self, width: int, block_rows: int = BLOCK_ROWS):
        self.width = width
        self._block = np.empty((block_rows, width))
        self._in_block = 0
        self._spilled = 0
        self._file = None                  # opened at the first full block

    def append(self, row) -> None:
        self._block[self._in_block] = row
        self._in_block += 1
        if self._in_block == len(self._block):
            if self._file is None:
                self._file = tempfile.TemporaryFile(prefix="exohil-rows-")
            self._file.write(self._block.tobytes())
            self._spilled += self._in_block
            self._in_block = 0

    def __len__(self) -> int:
        return self._spilled + self._in_block

    def last(self):
        """The last row appended (a copy), or None."""
        if self._in_block:
            return self._block[self._in_block - 1].copy()
        return None if not self._spilled else self._block[-1].copy()   # the spilled block is still there

    def array(self) -> np.ndarray:
        """Every row, in order: an (N, width) array."""
        parts = []
        if self._file is not None:
            self._file.flush()
            self._file.seek(0)
            parts.append(np.frombuffer(self._file.read(), dtype=float).reshape(-1, self.width))   # leaves it at the end
        parts.append(self._block[:self._in_block])
        return np.concatenate(parts) if len(parts) > 1 else parts[0].copy()

    def close(self) -> None:
        if self._file is not None:
            self._file.close()
            self._file = None
