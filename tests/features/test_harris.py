"""e-Harris: the kernel against the literal twin (random, real, structured streams)."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from evslip.core import SensorGeometry, make_events
from evslip.errors import ConfigError, EventFormatError
from evslip.features import CORNER, EDGE, FLAT, HARRIS_PRESETS, HarrisConfig, make_detector
from evslip.features._kernels import NEVER_AGE, _age_threshold, _age_threshold_from

from .helpers import SEQUENCES, load_sequence, moving_square, random_stream
from .naive_harris import NaiveHarris

TWIN_ARGS = {
    "rpg": dict(queue_size=25, corner_threshold=8.0, edge_threshold=None),
    "paper": dict(queue_size=20, corner_threshold=10.0, edge_threshold=-0.01),
}


def assert_same(fast, naive):
    labels, scores = fast
    nlabels, nscores = naive
    np.testing.assert_array_equal(labels, nlabels)
    np.testing.assert_array_equal(np.isnan(scores), np.isnan(nscores))
    ok = ~np.isnan(scores)
    np.testing.assert_allclose(scores[ok], nscores[ok], rtol=1e-9, atol=1e-9)


@pytest.mark.parametrize("preset", ["rpg", "paper"])
def test_random_stream_matches_twin(preset):
    geometry = SensorGeometry(26, 21)
    events = random_stream(np.random.default_rng(3), 2500, 26, 21)
    fast = make_detector("harris", preset=preset, geometry=geometry).process(events)
    naive = NaiveHarris(26, 21, **TWIN_ARGS[preset]).run(events)
    assert_same(fast, naive)
    assert (~np.isnan(fast[1])).sum() > 1000  # the comparison covers many scored events
    assert set(np.unique(fast[0])) >= ({0, 1, 2} if preset == "paper" else {0, 2})


def test_other_parameters_match_twin():
    geometry = SensorGeometry(19, 23)
    events = random_stream(np.random.default_rng(4), 2000, 19, 23)
    det = make_detector("harris", preset="paper", geometry=geometry, queue_size=11,
                        patch_size=7, harris_k=0.06, gaussian_sigma=1.3, corner_threshold=2.0,
                        edge_threshold=-0.5)
    naive = NaiveHarris(19, 23, queue_size=11, patch_size=7, k=0.06, sigma=1.3,
                        corner_threshold=2.0, edge_threshold=-0.5).run(events)
    assert_same(det.process(events), naive)


@pytest.mark.parametrize("sequence", SEQUENCES)
def test_real_sequence_prefix_matches_twin(shared_data, sequence):
    # the full 30k-event sequences are checked by verify_reference.py (docs/features.md)
    events = load_sequence(shared_data, sequence, 1500)
    preset = "rpg" if SEQUENCES.index(sequence) % 2 else "paper"
    fast = make_detector("harris", preset=preset).process(events)
    assert_same(fast, NaiveHarris(240, 180, **TWIN_ARGS[preset]).run(events))


def test_moving_square_corners_and_edges():
    side, x0, y0 = 20, 30, 30
    events = moving_square(side=side, steps=30, x0=x0, y0=y0)
    labels, scores = make_detector("harris", preset="paper").process(events)
    step = events["t"] // 10 // (2 * side - 1) + 1
    steady = step >= 10
    k = step
    right, bottom = x0 + k + side - 1, y0 + k + side - 1
    ex, ey = events["x"].astype(int), events["y"].astype(int)
    lead_corner = np.maximum(np.abs(ex - right), np.abs(ey - bottom)) <= 1
    mid_side = ((ex == right) & (np.abs(ey - (y0 + k + side // 2)) <= 3)) | \
               ((ey == bottom) & (np.abs(ex - (x0 + k + side // 2)) <= 3))
    # the square's four corners at that step (two of them are ends of the leading lines)
    near_any_corner = np.zeros(len(events), bool)
    for cx, cy in ((x0 + k, y0 + k), (right, y0 + k), (x0 + k, bottom), (right, bottom)):
        near_any_corner |= np.maximum(np.abs(ex - cx), np.abs(ey - cy)) <= 2
    mids = labels[steady & mid_side]
    corners = labels[steady & lead_corner]
    assert np.mean(mids == EDGE) > 0.6 and not np.any(mids == CORNER)
    assert np.mean(corners == CORNER) > 0.3
    assert np.nanmean(scores[steady & lead_corner]) > 4 * np.nanmean(np.abs(scores[steady & mid_side]))
    assert np.all(near_any_corner[steady & (labels == CORNER)])


def test_isolated_noise_is_flat():
    rng = np.random.default_rng(5)
    # events far apart (a coarse grid, shuffled): no window ever holds N distinct pixels
    gx, gy = np.meshgrid(np.arange(5, 235, 10), np.arange(5, 175, 10))
    order = rng.permutation(gx.size)
    xs, ys = np.repeat(gx.ravel()[order], 5), np.repeat(gy.ravel()[order], 5)
    events = make_events(np.arange(xs.size), xs, ys, rng.integers(0, 2, xs.size))
    labels, scores = make_detector("harris", preset="paper").process(events)
    assert np.all(labels == FLAT) and np.all(np.isnan(scores))


def test_border_has_no_score():
    width, height = 40, 30
    rng = np.random.default_rng(6)
    n = 6000
    events = make_events(np.arange(n), rng.integers(0, width, n), rng.integers(0, height, n),
                         np.ones(n))
    labels, scores = make_detector("harris", preset="rpg",
                                   geometry=SensorGeometry(width, height)).process(events)
    x, y = events["x"].astype(int), events["y"].astype(int)
    border = (x < 4) | (x > width - 4) | (y < 4) | (y > height - 4)
    assert np.all(np.isnan(scores[border])) and np.all(labels[border] == FLAT)
    # the reference's border is asymmetric: x = width - 4 still gets a score
    assert not np.all(np.isnan(scores[(x == width - 4) & (y > 5) & (y < 20)]))
    late = np.arange(n) > n // 2
    assert not np.any(np.isnan(scores[~border & late]))  # by then queues are full everywhere


def test_empty_input():
    det = make_detector("harris")
    labels, scores = det.process(make_events([], [], [], []))
    assert labels.shape == (0,) and labels.dtype == np.int8
    assert scores.shape == (0,) and scores.dtype == np.float64
    assert det.events_seen == 0


def test_polarities_kept_apart():
    rng = np.random.default_rng(7)
    events = random_stream(rng, 3000, 30, 25)
    det = make_detector("harris", preset="paper", geometry=SensorGeometry(30, 25))
    labels, scores = det.process(events)
    for pol in (0, 1):
        det.reset()
        alone = det.process(events[events["p"] == pol])
        np.testing.assert_array_equal(labels[events["p"] == pol], alone[0])
        np.testing.assert_array_equal(scores[events["p"] == pol], alone[1])


def test_reset_forgets():
    events = random_stream(np.random.default_rng(8), 1500, 20, 20)
    det = make_detector("harris", geometry=SensorGeometry(20, 20))
    first = det.process(events)
    later = events.copy()
    later["t"] += events["t"][-1]
    det.process(later)
    with pytest.raises(EventFormatError):
        det.process(events)  # older than what was seen: refused, state untouched
    det.reset()
    again = det.process(events)
    np.testing.assert_array_equal(first[0], again[0])
    np.testing.assert_array_equal(first[1], again[1])


@pytest.mark.parametrize("geometry", [SensorGeometry(346, 260), SensorGeometry(9, 9),
                                      SensorGeometry(5, 40)])
def test_any_sensor_size(geometry):
    rng = np.random.default_rng(9)
    events = random_stream(rng, 1500, geometry.width, geometry.height)
    fast = make_detector("harris", preset="rpg", geometry=geometry).process(events)
    assert_same(fast, NaiveHarris(geometry.width, geometry.height, **TWIN_ARGS["rpg"]).run(events))


@settings(max_examples=300, deadline=None)
@given(st.lists(st.integers(0, 10**6), min_size=1, max_size=81, unique=True), st.data())
def test_age_threshold_selects_exactly(ages, data):
    n_never = data.draw(st.integers(0, 81 - len(ages)))
    need = data.draw(st.integers(1, len(ages)))
    guess = data.draw(st.integers(0, 2 * 10**6))
    arr = np.array(ages + [int(NEVER_AGE)] * n_never, dtype=np.int64)
    a = _age_threshold(arr, arr.size, need, len(ages), guess)
    assert int(np.sum(arr <= a)) == need


def test_age_threshold_from_every_start():
    # every start probe, so that every distance of its count from need is taken (the exact
    # age-by-age finish near the answer and the probing far from it)
    rng = np.random.default_rng(4)
    ages = rng.choice(10**5, size=60, replace=False)
    arr = np.concatenate([ages, np.full(21, NEVER_AGE)]).astype(np.int64)
    starts = np.unique(np.concatenate([ages - 1, ages, ages + 1, [0, 10**6]]))
    for need in (1, 2, 3, 20, 25, 59, 60):
        for q in starts[starts >= 0]:
            a = _age_threshold_from(arr, arr.size, need, 60, np.int64(q),
                                    int(np.sum(arr <= q)))
            assert int(np.sum(arr <= a)) == need, (need, q)


def test_presets_and_validation():
    assert HARRIS_PRESETS["rpg"] == HarrisConfig(queue_size=25, corner_threshold=8.0,
                                                 edge_threshold=None)
    assert make_detector("harris").config == HARRIS_PRESETS["paper"]
    for bad in (dict(patch_size=8), dict(patch_size=13), dict(queue_size=0),
                dict(queue_size=82), dict(gaussian_sigma=0.0), dict(edge_threshold=20.0),
                dict(harris_k=float("nan"))):
        with pytest.raises(ConfigError):
            make_detector("harris", **bad)
