"""``StepResult.columns()``, the accessor the live view reads: the block and the call's column
range, no copy, valid after later feeds (a full block is replaced, never overwritten)."""

from __future__ import annotations

import numpy as np

from evslip.core import EVENT_DTYPE, SensorGeometry
from evslip.runtime.pipeline import Pipeline
from evslip.runtime.stages import TaskScript

GEOM = SensorGeometry(24, 18)


def _chunks(seed: int, n_chunks: int, per_chunk_us: int):
    rng = np.random.default_rng(seed)
    for k in range(n_chunks):
        ev = np.zeros(200, dtype=EVENT_DTYPE)
        ev["t"] = np.sort(rng.integers(k * per_chunk_us, (k + 1) * per_chunk_us, ev.size))
        ev["x"], ev["y"] = rng.integers(0, GEOM.width, ev.size), rng.integers(0, GEOM.height,
                                                                              ev.size)
        ev["p"] = rng.integers(0, 2, ev.size)
        yield ev


def test_columns_are_the_steps_windows_and_stay_valid_across_full_blocks():
    pipe = Pipeline(TaskScript(approach="baseline", sampling_us=50_000, grasp_us=0),
                    geometry=GEOM)
    kept = []  # (step, its rows as first read, its columns)
    blocks = set()
    for ev in _chunks(1, 400, 25_000):  # 50 windows a call, 20 000 windows in all
        step = pipe.feed(ev)
        block, floats, a, b = step.columns()
        assert b - a == len(step) and floats.shape[1] == block.shape[1]
        assert np.shares_memory(block, step.counts.raw)  # (a view, no copy)
        blocks.add(id(block))
        kept.append((step, step.rows(), (block, floats, a, b)))
    assert len(blocks) > 1, "the run must fill a block for this test to mean anything"
    total = 0
    for step, rows, (block, floats, a, b) in kept:
        # what the columns hold now, after every later feed, is what the step held then
        again = type(step)(block, floats, a, b, step.window_us, [], [], [], []).rows()
        assert again.tobytes() == rows.tobytes()
        total += b - a
    assert total == pipe.n_windows
