"""ARC*: the kernel against the literal twin, and the refractory filter's rules."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from evslip.core import SensorGeometry, make_events
from evslip.errors import ConfigError
from evslip.features import ARCSTAR_PRESETS, CORNER, make_detector
from evslip.features._kernels import circle_arc_valid

from .helpers import SEQUENCES, load_sequence, mixed_stream, random_stream
from .naive_arcstar import NaiveArcStar, arc_valid
from .naive_fast import CIRCLE3, CIRCLE4


@settings(max_examples=1500, deadline=None)
@given(st.sampled_from([(CIRCLE3, 3, 6), (CIRCLE4, 4, 8), (CIRCLE3, 2, 5), (CIRCLE4, 1, 9),
                        # min + max > n: sizes up to max are accepted beyond n - min
                        (CIRCLE3, 3, 14), (CIRCLE3, 2, 15), (CIRCLE4, 4, 17), (CIRCLE4, 1, 19)]),
       st.data())
def test_circle_test_equals_reference_loop(circle, data):
    # the kernel's arc growth (doubled buffer, early stop) against the literal twin's, on
    # values with few distinct levels (ties decide the growth direction)
    points, lo, hi = circle
    vals = data.draw(st.lists(st.integers(0, data.draw(st.integers(1, 30))),
                              min_size=len(points), max_size=len(points)))
    grid = [[-1] * 9 for _ in range(9)]
    for (dx, dy), v in zip(points, vals, strict=True):
        grid[4 + dy][4 + dx] = v
    expected = arc_valid(grid, 4, 4, points, lo, hi)
    assert circle_arc_valid(np.array(vals, dtype=np.int64), lo, hi) == expected


@pytest.mark.parametrize("filter_us", [50_000, 3, 0])
def test_random_stream_matches_twin(filter_us):
    geometry = SensorGeometry(24, 20)
    noise = random_stream(np.random.default_rng(21), 6000, 24, 20, max_dt=40)
    squares = mixed_stream(np.random.default_rng(23), 24, 20)
    squares["t"] += noise["t"][-1]
    events = np.concatenate([noise, squares])
    labels, scores = make_detector("arcstar", geometry=geometry,
                                   filter_us=filter_us).process(events)
    np.testing.assert_array_equal(labels, NaiveArcStar(24, 20, filter_us=filter_us).run(events))
    assert np.all(np.isnan(scores)) and (labels == CORNER).sum() > 0


def test_wide_arc_ranges_match_twin():
    # min + max > n: the reference accepts sizes up to max even beyond n - min
    geometry = SensorGeometry(30, 24)
    events = random_stream(np.random.default_rng(5), 8000, 30, 24, max_dt=40)
    labels, _ = make_detector("arcstar", geometry=geometry, filter_us=0, small_arc_min=3,
                              small_arc_max=14, large_arc_min=4, large_arc_max=17).process(events)
    expected = NaiveArcStar(30, 24, filter_us=0, small=(3, 14), large=(4, 17)).run(events)
    np.testing.assert_array_equal(labels, expected)
    assert (labels == CORNER).sum() > 20


@pytest.mark.parametrize("sequence", SEQUENCES)
def test_real_sequence_matches_twin(shared_data, sequence):
    events = load_sequence(shared_data, sequence, 30000)  # the twin is fast enough for all
    labels, _ = make_detector("arcstar").process(events)
    np.testing.assert_array_equal(labels, NaiveArcStar(240, 180).run(events))


def _filtered(events):
    """The two SAEs after the events: filtered events update only ``sae_latest``."""
    det = make_detector("arcstar", geometry=SensorGeometry(20, 20))
    det.process(events)
    return det.state["sae"], det.state["sae_latest"]


def test_refractory_filter_rules():
    # same pixel, same polarity: 10 ms later is filtered, exactly 50 ms after the *latest*
    # (filtered) event is still filtered (strict >), more than 50 ms is kept
    ev = make_events([0, 10_000, 60_000, 110_001], [5] * 4, [5] * 4, [1] * 4)
    sae, latest = _filtered(ev)
    assert sae[1, 5, 5] == 110_001 and latest[1, 5, 5] == 110_001
    sae, _ = _filtered(ev[:3])
    assert sae[1, 5, 5] == 0
    # an opposite-polarity event in between lifts the filter
    ev = make_events([0, 5_000, 10_000], [5] * 3, [5] * 3, [1, 0, 1])
    sae, _ = _filtered(ev)
    assert sae[1, 5, 5] == 10_000 and sae[0, 5, 5] == 5_000


def test_border_and_presets():
    det = make_detector("arcstar", geometry=SensorGeometry(30, 30), filter_us=0)
    events = random_stream(np.random.default_rng(22), 4000, 30, 30)
    labels, _ = det.process(events)
    x, y = events["x"].astype(int), events["y"].astype(int)
    assert np.all(labels[(x < 4) | (x >= 26) | (y < 4) | (y >= 26)] == 0)
    assert ARCSTAR_PRESETS["paper"] == ARCSTAR_PRESETS["reference"]
    with pytest.raises(ConfigError):
        make_detector("arcstar", filter_us=-1)
    with pytest.raises(ConfigError):
        make_detector("arcstar", preset="rpg")
