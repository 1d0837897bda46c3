"""Warnings when the sampling interval was not quiet (issue 14 item 7).

Before, a motion burst inside the sampling interval silently set a threshold that blinds the
detector; ``detect`` now says so on its result (and the CLI on stderr and in its JSON).
"""

import numpy as np
import pytest

from evslip.core import DAVIS240C, EventArray, make_events
from evslip.detection import detect
from evslip.detection.calibration import QUIET_FACTOR, sampling_warnings
from evslip.detection.windows import WindowCounts


def _noise(rng, t0, t1, rate_per_s):
    n = rng.poisson(rate_per_s * (t1 - t0) * 1e-6)
    return rng.integers(t0, t1, n)


def _recording(burst_at_us=None, burst_n=300, seed=0, sampling_rate=4000.0, rest_rate=4000.0):
    rng = np.random.default_rng(seed)
    t = [_noise(rng, 0, 1_000_000, sampling_rate), _noise(rng, 1_000_000, 3_000_000, rest_rate)]
    if burst_at_us is not None:
        t.append(np.full(burst_n, burst_at_us))
    t = np.sort(np.concatenate(t))
    ev = make_events(t, rng.integers(0, 240, t.size), rng.integers(0, 180, t.size),
                     rng.integers(0, 2, t.size))
    return EventArray(ev, DAVIS240C)


@pytest.mark.parametrize("seed", range(5))
def test_poisson_noise_is_quiet(seed):
    res = detect(_recording(seed=seed), approach="baseline", sampling=(0.0, 1.0))
    assert res.warnings == ()
    assert res.to_json()["sampling"]["quiet"] is True


def test_a_burst_inside_sampling_is_reported_with_its_time():
    res = detect(_recording(burst_at_us=400_100), approach="baseline", sampling=(0.0, 1.0))
    assert res.thresholds.raw >= 300
    assert len(res.warnings) == 2
    assert "burst" in res.warnings[0]
    t_us = int(res.warnings[0].split(" at ")[1].split(" us")[0])
    assert t_us <= 400_100 < t_us + 500  # the window holding the burst (windows start at t0)
    assert "windows after sampling" in res.warnings[1]
    js = res.to_json()
    assert js["sampling"]["quiet"] is False and js["warnings"] == list(res.warnings)


def test_a_burst_after_sampling_is_not_a_sampling_problem():
    res = detect(_recording(burst_at_us=2_000_100), approach="baseline", sampling=(0.0, 1.0))
    assert res.warnings == ()


def test_sustained_motion_during_sampling_is_reported_against_the_rest():
    # ten times the noise rate over the whole sampling interval: no single burst, but the
    # thresholds are far above what the rest of the recording holds
    res = detect(_recording(sampling_rate=200_000.0, rest_rate=2_000.0), approach="baseline",
                 sampling=(0.0, 1.0))
    assert len(res.warnings) == 1 and "windows after sampling" in res.warnings[0]


def test_the_factor_is_where_the_docs_put_it():
    zeros = np.zeros(1000, np.int64)
    start = np.arange(1000, dtype=np.int64) * 500
    for peak, warned in ((int(QUIET_FACTOR), False), (int(QUIET_FACTOR) + 1, True)):
        raw = zeros.copy()
        raw[10] = peak  # p99 of the rest is 0: the limit is QUIET_FACTOR * (0 + 1)
        w = WindowCounts(start, raw, zeros, zeros, raw, zeros, 500)
        assert bool(sampling_warnings(w)) is warned
