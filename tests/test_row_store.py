"""Per-cycle rows in flat memory (record/row_store.py)."""
import math
import tracemalloc

import numpy as np

from exohil.record.row_store import RowStore


def test_rows_come_back_in_order_across_spilled_blocks():
    store = RowStore(3, block_rows=4)
    rows = [(k, k * 0.5, math.nan if k % 3 == 0 else -k) for k in range(11)]
    for r in rows:
        store.append(r)
    assert len(store) == 11 and store.last().tolist()[:2] == [10, 5.0]
    a = store.array()
    assert a.shape == (11, 3)
    np.testing.assert_array_equal(a, np.array(rows, dtype=float))
    store.append((11, 5.5, 0.0))                       # still usable after reading
    assert store.array().shape == (12, 3) and store.array()[-1, 0] == 11
    store.close()


def test_a_long_run_keeps_one_block_in_memory():
    store = RowStore(10, block_rows=1024)
    row = tuple(float(i) for i in range(10))
    for _ in range(2048):                               # the file and one block exist
        store.append(row)
    tracemalloc.start()
    before = tracemalloc.get_traced_memory()[0]
    for _ in range(100_000):
        store.append(row)
    grown = tracemalloc.get_traced_memory()[0] - before
    tracemalloc.stop()
    assert len(store) == 102_048
    assert grown < 200_000          # bytes; a list of 100 000 tuples of 10 floats is about 40 MB
    assert store.array().shape == (102_048, 10)
    store.close()
