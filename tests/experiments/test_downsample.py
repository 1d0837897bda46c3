"""The figure series merge the same spans of time whether the windows are listed densely or
sparsely (``evslip detect`` lists no empty window)."""

from __future__ import annotations

import numpy as np

from evslip.experiments.trials import SERIES_POINTS, _downsample


def _dense(n, seed=0):
    rng = np.random.default_rng(seed)
    start = 1_000 + 500 * np.arange(n, dtype=np.int64)
    raw = rng.poisson(0.3, n).astype(np.int64)  # mostly empty windows
    slip = rng.random(n) < 0.01
    return start, raw, slip


def test_a_dense_listing_merges_k_consecutive_windows():
    n = 3 * SERIES_POINTS + 7
    start, raw, slip = _dense(n)
    out = _downsample(start, {"raw": raw, "slip": slip}, 500)
    k = out["merge"]
    assert k == 4 and len(out["raw"]) == n // k
    assert out["raw"] == raw[: n // k * k].reshape(-1, k).sum(axis=1).tolist()
    assert out["slip"] == slip[: n // k * k].reshape(-1, k).any(axis=1).astype(int).tolist()
    assert out["t_s"][1] == round((1_000 + k * 500) * 1e-6, 6)


def test_a_sparse_listing_gives_what_the_dense_one_gives():
    n = 3 * SERIES_POINTS + 7
    start, raw, slip = _dense(n, seed=1)
    dense = _downsample(start, {"raw": raw, "slip": slip}, 500)
    listed = (raw > 0) | slip
    assert listed.sum() < n // 2  # the test has gaps to get wrong
    sparse = _downsample(start[listed], {"raw": raw[listed], "slip": slip[listed]}, 500,
                         first_us=1_000, n_windows=n)
    assert sparse == dense


def test_no_window():
    out = _downsample(np.zeros(0, dtype=np.int64), {"raw": np.zeros(0)}, 500)
    assert out["t_s"] == [] and out["raw"] == []
