"""Warnings when the sampling interval was not quiet (issue 14 item 7).

Before, a motion burst inside the sampling interval silently set a threshold that blinds the
detector; ``detect`` now says so on its result (and the CLI on stderr and in its JSON).
"""

import numpy as np
import pytest

from detection.synthetic import noise_recording
from evslip.detection import detect
from evslip.detection.calibration import QUIET_FACTOR, sampling_warnings
from evslip.detection.windows import WindowCounts


def _recording(burst_at_us=None, seed=0, sampling_rate=4000.0, rest_rate=4000.0):
    return noise_recording(burst_at_us=burst_at_us, seed=seed, rate_per_s=rest_rate,
                           sampling_us=1_000_000, sampling_rate_per_s=sampling_rate,
                           duration_us=3_000_000)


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
