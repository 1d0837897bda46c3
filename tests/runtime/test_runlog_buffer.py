"""The run log keeps every row in order whatever the mix of appends (one row, a block, more
than a block) and whenever it flushes; rows wait in preallocated blocks (no per-flush
concatenation on the loop's thread)."""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from evslip.runtime.runlog import TABLES, RunLogWriter, read_runlog


def _rows(start: int, n: int) -> np.ndarray:
    rows = np.zeros(n, dtype=TABLES["windows"])
    rows["start_us"] = 500 * np.arange(start, start + n)
    rows["raw"] = np.arange(start, start + n) % 97
    return rows


@settings(max_examples=25, deadline=None)
@given(sizes=st.lists(st.integers(1, 40), min_size=1, max_size=30),
       buffer_rows=st.integers(1, 32), flush_at=st.sets(st.integers(0, 29)))
def test_every_row_in_order(tmp_path_factory, sizes, buffer_rows, flush_at):
    path = tmp_path_factory.mktemp("log") / "run.h5"
    log = RunLogWriter(path, window_us=500, buffer_rows=buffer_rows, flush_every_s=1e9)
    n = 0
    for i, k in enumerate(sizes):
        log.append("windows", _rows(n, k) if k > 1 else tuple(_rows(n, 1)[0]))
        log.fault(None, "test", f"after {i}")
        n += k
        if i in flush_at:
            log.flush()
    log.close()
    back = read_runlog(path)
    assert back.windows["start_us"].tolist() == (500 * np.arange(n)).tolist()
    assert back.windows["raw"].tolist() == (np.arange(n) % 97).tolist()
    assert [m for _, _, m in back.fault_list()] == [f"after {i}" for i in range(len(sizes))]


def test_a_flush_writes_the_blocks_without_holding_the_rows_appended(tmp_path):
    log = RunLogWriter(tmp_path / "run.h5", window_us=500, buffer_rows=64, flush_every_s=1e9)
    row = _rows(0, 1)
    log.append("windows", row)
    row["raw"] = 55  # the caller reuses its array: the log copied the row
    log.append("windows", row)
    log.close()
    assert read_runlog(tmp_path / "run.h5").windows["raw"].tolist() == [0, 55]


def test_a_writer_that_never_flushes_by_count_holds_rows_in_bounded_blocks(tmp_path):
    """``buffer_rows`` beyond a block (the ROS nodes' writer thread asks for 2**62) allocates
    one block per table and writes each block out as it fills, never calling the overridable
    :meth:`flush` from inside ``append`` (a subclass may lock it)."""

    class Locked(RunLogWriter):
        def flush(self):
            raise AssertionError("append called flush()")

    log = Locked(tmp_path / "run.h5", window_us=500, buffer_rows=1 << 62, flush_every_s=1e9)
    n = 0
    for k in (5000, 5000, 20_000, 1):
        log.append("windows", _rows(n, k))
        n += k
    log.close()
    assert read_runlog(tmp_path / "run.h5").windows["start_us"].tolist() == \
        (500 * np.arange(n)).tolist()
