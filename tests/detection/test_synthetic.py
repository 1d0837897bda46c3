"""End to end on a synthetic recording: noise-only sampling, then a marker slipping at a known time.

Bound for the feature-based approach (e-Harris, paper preset): an event gets a Harris score only
once the patch of L x L pixels around it holds the N most recent distinct pixels of its polarity
(N = 20, L = 9). The marker's edge crossing the patch lights at most L pixels per row it sweeps,
so scores (hence edge / corner labels) start after the edge has moved ceil(N / L) = 3 rows, i.e.
3 / v after the onset for a speed of v px/us; the window holding that moment then still has to
collect enough labelled events, which takes at most one more window. The first feature-based slip
window must therefore start no later than ``onset + ceil(N/L) / v + window_us``: for 4 px/ms and
500 us windows, 1.25 ms after the onset (the third window when the onset starts a window). The
baseline needs no scores and flags in the window holding the onset.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from detection.synthetic import MarkerRecording, make_recording
from evslip.detection import OnlineDetector, detect
from evslip.features import make_detector

WINDOW_US = 500
SAMPLING_S = (0.0, 0.1)  # the marker is still for the first 120 ms


@pytest.fixture(scope="module", params=[120_000, 120_250], ids=["aligned", "mid-window"])
def recording(request):
    cfg = MarkerRecording(onset_us=request.param)
    return cfg, make_recording(cfg)


@pytest.fixture(scope="module")
def labels(recording):
    _, ea = recording
    return make_detector("harris", preset="paper", geometry=ea.geometry).process(ea)[0]


def _first_slip_window(result) -> int:
    slip = np.flatnonzero(result.decisions.slip)
    assert slip.size, "no slip detected at all"
    return int(result.windows.start_us[slip[0]])


def _onset_window(cfg) -> int:
    """Start of the window holding the onset (windows start at the first event, t0_us)."""
    return cfg.t0_us + (cfg.onset_us // WINDOW_US) * WINDOW_US


def test_baseline_flags_in_the_window_of_the_onset_and_not_before(recording):
    cfg, ea = recording
    res = detect(ea, approach="baseline", sampling=SAMPLING_S, window_us=WINDOW_US)
    assert _first_slip_window(res) == _onset_window(cfg)
    assert len(res.episodes) == 1
    ep = res.episodes[0]
    # The slip ends with the motion: the first window after it is back in the noise.
    stop = cfg.t0_us + cfg.stop_us
    assert stop <= ep.end_us <= stop + WINDOW_US
    assert ep.incipient_raw > res.thresholds.on("raw")


def test_feature_approach_flags_within_the_stated_bound_and_not_before(recording, labels):
    cfg, ea = recording
    harris = make_detector("harris", preset="paper").config
    res = detect(ea, approach="feature", sampling=SAMPLING_S, window_us=WINDOW_US, labels=labels)
    rows_needed = math.ceil(harris.queue_size / harris.patch_size)
    onset = cfg.t0_us + cfg.onset_us
    bound = onset + rows_needed / (cfg.speed_px_ms / 1000.0) + WINDOW_US
    assert bound - onset == 1_250
    first = _first_slip_window(res)
    assert _onset_window(cfg) <= first <= bound
    assert len(res.episodes) == 1
    ep = res.episodes[0]
    assert ep.incipient_edge >= res.thresholds.on("edge")
    assert ep.incipient_corner >= res.thresholds.on("corner")
    assert ep.end_us <= cfg.t0_us + cfg.stop_us + WINDOW_US


def test_single_feature_variants_also_see_the_slip(recording, labels):
    cfg, ea = recording
    for approach in ("edge", "corner"):
        res = detect(ea, approach=approach, sampling=SAMPLING_S, labels=labels)
        assert _onset_window(cfg) <= _first_slip_window(res) <= _onset_window(cfg) + 2 * WINDOW_US


def test_online_detector_in_chunks_equals_the_offline_pipeline(recording, labels):
    cfg, ea = recording
    offline = detect(ea, approach="feature", sampling=SAMPLING_S, labels=labels)
    ev = ea.events
    t0 = int(ev["t"][0])
    online = OnlineDetector("feature", window_us=WINDOW_US, origin_us=t0)
    online.begin_sampling(t0)
    rng = np.random.default_rng(3)
    cuts = np.sort(rng.integers(0, len(ev), 25))
    bounds = [0, *cuts.tolist(), len(ev)]
    steps, sampled = [], False
    for a, b in zip(bounds[:-1], bounds[1:], strict=True):
        chunk = ev[a:b]
        if not sampled and b and int(ev["t"][b - 1]) >= t0 + 100_000:
            # The grasp-planning stage ends at 100 ms: calibrate before feeding later events.
            i = int(np.searchsorted(chunk["t"], t0 + 100_000))
            steps.append(online.push(chunk["t"][:i], labels[a:a + i], chunk["p"][:i]))
            th, step = online.end_sampling(t0 + 100_000)
            steps.append(step)
            sampled = True
            chunk, a = chunk[i:], a + i
        steps.append(online.push(chunk["t"], labels[a:b], chunk["p"]))
    steps.append(online.advance_to(int(ev["t"][-1]) + 1))
    assert th == offline.thresholds
    slip = np.concatenate([s.decisions.slip for s in steps])
    starts = np.concatenate([s.decisions.start_us for s in steps])
    np.testing.assert_array_equal(starts, offline.windows.start_us)
    np.testing.assert_array_equal(slip, offline.decisions.slip)
    incipient = [i for s in steps for i in s.incipient]
    assert [(i.start_us, i.edge, i.corner) for i in incipient] == \
        [(e.start_us, e.incipient_edge, e.incipient_corner) for e in offline.episodes]


def test_recalibration_online_raises_the_thresholds(recording):
    cfg, ea = recording
    ev = ea.events
    t0 = int(ev["t"][0])
    online = OnlineDetector("baseline", origin_us=t0)
    online.begin_sampling(t0)
    i_onset = int(np.searchsorted(ev["t"], t0 + cfg.onset_us))
    online.push(ev["t"][:i_onset], None, ev["p"][:i_onset])
    th_quiet, _ = online.end_sampling(t0 + cfg.onset_us - cfg.onset_us % WINDOW_US)
    # Recalibrating while the marker moves makes its motion the "noise": no more slip after.
    # (The events before the new sampling start come first: begin_sampling(t) closes the
    # windows up to t, and an event in a closed window is refused.)
    i_resample = int(np.searchsorted(ev["t"], t0 + cfg.onset_us + 2_000))
    online.push(ev["t"][i_onset:i_resample], None, ev["p"][i_onset:i_resample])
    online.begin_sampling(t0 + cfg.onset_us + 2_000)
    i_mid = int(np.searchsorted(ev["t"], t0 + cfg.onset_us + 12_000))
    online.push(ev["t"][i_resample:i_mid], None, ev["p"][i_resample:i_mid])
    th_moving, _ = online.end_sampling(t0 + cfg.onset_us + 12_000)
    assert th_moving.raw > 10 * th_quiet.raw
    step = online.push(ev["t"][i_mid:], None, ev["p"][i_mid:])
    assert not step.decisions.slip.any() and not step.incipient


def test_sampling_interval_is_relative_to_the_first_event(recording):
    cfg, ea = recording
    res = detect(ea, approach="baseline", sampling=(0.1, cfg.onset_us * 1e-6 + 0.005))
    assert res.sampling_us == (cfg.t0_us + 100_000, cfg.t0_us + cfg.onset_us + 5_000)
    assert res.thresholds.raw > 200  # the motion was sampled as noise
