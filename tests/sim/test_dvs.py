"""DVS pixel model: thresholds, crossing times, noise rates, bandwidth, determinism, twin."""

import math
import sys
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from evslip.core import EVENT_DTYPE, SensorGeometry, check_events
from evslip.errors import ConfigError, SimulationError
from evslip.sim.dvs import DVS_PRESETS, DvsParams, DvsPixelModel, get_dvs_params

sys.path.insert(0, str(Path(__file__).resolve().parent))
from naive_dvs import NaiveDvs  # noqa: E402

QUIET = dict(leak_rate_hz=0.0, shot_noise_rate_hz=0.0, hot_pixel_fraction=0.0,
             timestamp_jitter_us=0.0, refractory_period_us=0.0, cutoff_hz=0.0)


def _counts(ev, geometry, polarity=None):
    if polarity is not None:
        ev = ev[ev["p"] == polarity]
    flat = ev["y"].astype(np.int64) * geometry.width + ev["x"]
    return np.bincount(flat, minlength=geometry.num_pixels).reshape(geometry.shape)


def _run(model, frames, times, dirty=None):
    out = [model.process(f, int(t), dirty=dirty) for f, t in zip(frames, times, strict=True)]
    return np.concatenate(out) if out else np.empty(0, EVENT_DTYPE)


@pytest.mark.parametrize("k", [1, 3, 6])
def test_brightness_step_of_k_thresholds_gives_k_events(k):
    g = SensorGeometry(60, 40)
    params = get_dvs_params("clean", **QUIET)  # mismatch sigma 0.02 kept
    m = DvsPixelModel(params, g, seed=11)
    base = np.full(g.shape, 200.0, np.float32)
    step = (k + 0.5) * params.pos_threshold  # half a threshold of margin for the mismatch
    ev = _run(m, [base, base * np.float32(math.exp(step)), base * np.float32(math.exp(step))],
              [0, 10_000, 20_000])
    assert check_events(ev, g) is None and np.all(ev["p"] == 1)
    counts = _counts(ev, g)
    th_on, _ = m.thresholds
    # each pixel gives floor(step / its own threshold): k, spread by the mismatch
    expected = np.floor((np.log(base * np.float32(math.exp(step))) - np.log(base)) / th_on)
    np.testing.assert_array_equal(counts, expected)
    assert abs(counts.mean() - k) < 0.25 and np.bincount(counts.ravel()).argmax() == k
    assert counts.min() < k or counts.max() > k  # the mismatch does spread them
    # and exactly k everywhere without mismatch
    ideal = DvsPixelModel(get_dvs_params(params, threshold_sigma=0.0), g, seed=11)
    up = base * np.float32(math.exp(step))
    assert np.all(_counts(_run(ideal, [base, up], [0, 10_000]), g) == k)
    # going back down by (k + 1/2) thresholds from the memorised level gives k OFF events
    down = _run(ideal, [base * np.float32(math.exp(-0.5 * params.pos_threshold))], [20_000])
    assert np.all(_counts(down, g, polarity=0) == k)


def test_moving_edge_gives_events_at_its_crossing_times():
    g = SensorGeometry(30, 4)
    params = get_dvs_params("clean", **QUIET)
    m = DvsPixelModel(params, g, seed=2)
    _, th_off = m.thresholds
    light, dark, lux = 0.9, 0.05, 1000.0
    v_px_per_us, e0, frame_us = 500e-6, 5.0, 100  # 500 px/s edge, frames at 10 kHz
    xs = np.arange(g.width, dtype=np.float64)

    def frame(t):
        cov = np.clip(e0 + v_px_per_us * t - xs, 0.0, 1.0)  # dark fraction of each column
        row = lux * (light + (dark - light) * cov)
        return np.repeat(row[None, :], g.height, axis=0).astype(np.float32)

    times = np.arange(0, 40_001, frame_us)
    frames = [frame(t) for t in times]
    ev = _run(m, frames, times)
    assert len(ev) > 0 and np.all(ev["p"] == 0)  # light to dark: OFF
    log_l = np.log(np.array([f[0] for f in frames], dtype=np.float64))  # (frames, columns)
    err_true, err_interp = [], []
    for (y, x), n in np.ndenumerate(_counts(ev, g)):
        mine = ev["t"][(ev["x"] == x) & (ev["y"] == y)]
        j = np.arange(1, n + 1)
        # the j-th OFF event fires when ln L has fallen by j thresholds: analytic time ...
        cov = light * (1 - np.exp(-j * th_off[y, x])) / (light - dark)
        err_true.extend(mine - (x + cov - e0) / v_px_per_us)
        # ... and time on the frames' linearly interpolated ln L
        levels = log_l[0, x] - j * th_off[y, x]
        for t_ev, level in zip(mine, levels, strict=True):
            kk = int(np.argmax(log_l[:, x] <= level))
            f0, f1 = log_l[kk - 1, x], log_l[kk, x]
            err_interp.append(t_ev - (times[kk - 1] + (level - f0) / (f1 - f0) * frame_us))
        expected_n = int(np.floor(math.log(light / dark) / th_off[y, x]))
        if e0 <= x and x + 1 <= e0 + v_px_per_us * times[-1]:
            assert n == expected_n
    # exact on the interpolated input, up to the 1 us timestamp rounding
    assert np.abs(err_interp).max() <= 1.0 + 1e-6
    # stated resolution against the true edge: the linear-interpolation error of ln L over a
    # frame, (dc^2 / 8) |f''| / |f'| / v with f(c) = ln(light - (light - dark) c), plus 1 us
    dc = v_px_per_us * frame_us
    bound = dc ** 2 / 8 * (light - dark) / dark / v_px_per_us + 1.0
    assert np.abs(err_true).max() <= bound, (np.abs(err_true).max(), bound)


def _static_rate(params, g, seed, seconds, lux=200.0, step_us=20_000):
    m = DvsPixelModel(params, g, seed=seed)
    frame = np.full(g.shape, lux, np.float32)
    times = np.arange(0, int(seconds * 1e6) + 1, step_us)
    ev = _run(m, [frame] * len(times), times)
    return m, ev, len(ev) / (g.num_pixels * seconds)


def test_leak_events_have_the_configured_rate():
    g = SensorGeometry(40, 30)
    p = get_dvs_params("davis240c", leak_rate_hz=5.0, shot_noise_rate_hz=0.0,
                       hot_pixel_fraction=0.0)
    m, ev, rate = _static_rate(p, g, seed=4, seconds=4.0)
    assert np.all(ev["p"] == 1)  # leak events are ON
    assert rate == pytest.approx(5.0, rel=0.1)


def test_shot_noise_has_the_configured_rate_and_grows_in_the_dark():
    g = SensorGeometry(40, 30)
    p = get_dvs_params("davis240c", leak_rate_hz=0.0, shot_noise_rate_hz=4.0,
                       hot_pixel_fraction=0.0)
    rates = {}
    for lux in (250.0, 2.0):
        m, ev, rates[lux] = _static_rate(p, g, seed=5, seconds=4.0, lux=lux)
        knee = p.knee_lux
        inten = min((lux + knee) / (p.white_lux + knee), 1.0)
        th_on, th_off = m.thresholds
        mismatch = np.mean(0.5 * (p.pos_threshold / th_on + p.neg_threshold / th_off))
        expected = 4.0 * (1 + (p.shot_noise_bright_factor - 1) * inten) * mismatch
        assert rates[lux] == pytest.approx(expected, rel=0.1)
        on = np.mean(ev["p"] == 1)
        assert on == pytest.approx(0.5, abs=0.05)
    assert rates[2.0] > 2.5 * rates[250.0]


def test_hot_pixels_have_the_configured_rate():
    g = SensorGeometry(100, 100)
    p = get_dvs_params("davis240c", leak_rate_hz=0.0, shot_noise_rate_hz=0.0,
                       hot_pixel_fraction=0.01, hot_pixel_rate_hz=50.0)
    m, ev, _ = _static_rate(p, g, seed=6, seconds=3.0)
    hot = set(m.hot_pixels.tolist())
    flat = ev["y"].astype(np.int64) * g.width + ev["x"]
    assert set(np.unique(flat).tolist()) <= hot and len(hot) == 100
    assert len(ev) / (len(hot) * 3.0) == pytest.approx(50.0, rel=0.1)
    for i in list(hot)[:10]:  # one polarity per hot pixel
        assert len(np.unique(ev["p"][flat == i])) <= 1


def test_readout_bandwidth_limit_holds_and_excess_is_dropped():
    g = SensorGeometry(100, 100)
    p = get_dvs_params("clean", **QUIET)
    m = DvsPixelModel(p, g, seed=1)
    base = np.full(g.shape, 100.0, np.float32)
    bright = base * np.float32(math.exp(2.0))  # about 10 events per pixel within 100 us
    ev = _run(m, [base, bright] + [bright] * 30, np.arange(0, 3_200, 100))
    assert check_events(ev, g) is None
    generated = m.stats["signal"]
    assert generated > 90_000
    assert m.stats["emitted"] + m.stats["dropped_readout"] + m.pending() == generated
    assert m.stats["dropped_readout"] > 0 and m.pending() == 0
    per_us = p.max_event_rate_eps * 1e-6
    for window in (1, 10, 100):
        counts = np.bincount((ev["t"] // window).astype(np.int64))
        assert counts.max() <= per_us * window + 1
    assert m.stats["max_readout_delay_us"] <= p.readout_max_delay_us
    assert ev["t"].max() - 100 <= p.readout_max_delay_us + 100


def test_refractory_period_separates_events_of_a_pixel():
    g = SensorGeometry(20, 10)
    p = get_dvs_params("clean", **dict(QUIET, refractory_period_us=300.0))
    m = DvsPixelModel(p, g, seed=3)
    base = np.full(g.shape, 100.0, np.float32)
    frames = [base * np.float32(math.exp(0.1 * s)) for s in range(100)]  # +1 ln per ms
    ev = _run(m, frames, np.arange(0, 10_000, 100))
    flat = ev["y"].astype(np.int64) * g.width + ev["x"]
    for i in np.unique(flat):
        assert np.diff(ev["t"][flat == i]).min() >= 299  # 1 us rounding
    # without the refractory period the same ramp fires more often
    free = _run(DvsPixelModel(get_dvs_params("clean", **QUIET), g, seed=3), frames,
                np.arange(0, 10_000, 100))
    assert len(free) > len(ev)


def _moving_scene(g, n_frames=120, frame_us=100):
    yy, xx = np.mgrid[0:g.height, 0:g.width] + 0.5
    frames, times = [], []
    for s in range(n_frames):
        edge = 2.0 + 0.05 * s
        glow = 1.0 + 0.3 * math.sin(s / 15.0)
        frames.append((300.0 * glow * np.where(xx < edge, 0.06, 0.9)
                       * (1 + 0.1 * (yy > g.height / 2))).astype(np.float32))
        times.append(s * frame_us + 3)
    return frames, times


def test_same_seed_gives_byte_identical_events():
    g = SensorGeometry(48, 36)
    p = get_dvs_params("noisy", leak_rate_hz=2.0, shot_noise_rate_hz=20.0)
    frames, times = _moving_scene(g)
    a = _run(DvsPixelModel(p, g, seed=9), frames, times)
    b = _run(DvsPixelModel(p, g, seed=9), frames, times)
    c = _run(DvsPixelModel(p, g, seed=10), frames, times)
    assert len(a) > 100 and a.tobytes() == b.tobytes() and a.tobytes() != c.tobytes()
    m = DvsPixelModel(p, g, seed=9)
    _run(m, frames[:50], times[:50])
    m.reset()
    assert _run(m, frames, times).tobytes() == a.tobytes()


@pytest.mark.parametrize("preset,overrides,read_due", [
    ("clean", {}, False),
    ("davis240c", dict(leak_rate_hz=20.0, shot_noise_rate_hz=30.0, hot_pixel_fraction=0.1),
     False),
    ("davis240c", dict(leak_rate_hz=20.0, shot_noise_rate_hz=30.0, hot_pixel_fraction=0.1),
     True),
    ("noisy", dict(leak_rate_hz=5.0, max_event_rate_eps=2e5, readout_max_delay_us=300.0),
     False),
])
def test_kernel_matches_the_plain_twin(preset, overrides, read_due):
    g = SensorGeometry(12, 8)
    p = get_dvs_params(preset, **overrides)
    model, twin = DvsPixelModel(p, g, seed=3), NaiveDvs(DvsPixelModel(p, g, seed=3))
    frames, times = _moving_scene(g, n_frames=150)
    a_all, b_all = [], []
    for s, (f, t) in enumerate(zip(frames, times, strict=True)):
        dirty = (0, 8, 0, 6) if s % 7 == 3 or (read_due and s % 2) else None
        a_all.append(model.process(f, t, dirty=dirty, read_due=read_due))
        b_all.append(twin.process(f, t, dirty=dirty, read_due=read_due))
    a, b = np.concatenate(a_all), np.concatenate(b_all)
    assert len(a) > 50 and len(a) == len(b)
    for name in ("x", "y", "p"):
        np.testing.assert_array_equal(a[name], b[name])
    # libm/LLVM rounding may move a report across an integer microsecond
    assert np.abs(a["t"] - b["t"]).max() <= 1


def _random_runs(rng, g):
    """Sorted, disjoint runs per row (CSR), some rows empty."""
    row_ptr, x0, x1 = [0], [], []
    for _ in range(g.height):
        cuts = np.sort(rng.choice(g.width + 1, size=2 * int(rng.integers(0, 3)), replace=False))
        for a, b in cuts.reshape(-1, 2):
            x0.append(a)
            x1.append(b)
        row_ptr.append(len(x0))
    return (np.array(row_ptr, np.int64), np.array(x0, np.int64), np.array(x1, np.int64))


@pytest.mark.parametrize("preset,overrides,read_due", [
    ("clean", {}, False),
    ("davis240c", dict(leak_rate_hz=20.0, shot_noise_rate_hz=30.0, hot_pixel_fraction=0.1),
     True),
    ("noisy", dict(leak_rate_hz=5.0), False),
])
def test_kernel_matches_the_plain_twin_with_dirty_runs(preset, overrides, read_due):
    """Frames read only in runs (pixels outside keep their input, or with read_due read it
    when due), mixed with box and full frames."""
    g = SensorGeometry(12, 8)
    p = get_dvs_params(preset, **overrides)
    model, twin = DvsPixelModel(p, g, seed=3), NaiveDvs(DvsPixelModel(p, g, seed=3))
    frames, times = _moving_scene(g, n_frames=150)
    rng = np.random.default_rng(4)
    a_all, b_all = [], []
    for s, (f, t) in enumerate(zip(frames, times, strict=True)):
        kw = {}
        if s and s % 5:
            kw = dict(dirty_runs=_random_runs(rng, g), read_due=read_due)
        elif s and s % 10 == 5:
            kw = dict(dirty=(0, 8, 0, 6), read_due=read_due)
        a_all.append(model.process(f, t, **kw))
        b_all.append(twin.process(f, t, **kw))
    a, b = np.concatenate(a_all), np.concatenate(b_all)
    assert len(a) > 50 and len(a) == len(b)
    for name in ("x", "y", "p"):
        np.testing.assert_array_equal(a[name], b[name])
    assert np.abs(a["t"] - b["t"]).max() <= 1


def test_runs_covering_the_box_give_the_box_events():
    g = SensorGeometry(16, 12)
    p = get_dvs_params("davis240c", leak_rate_hz=20.0, shot_noise_rate_hz=30.0)
    frames, times = _moving_scene(g, n_frames=100)
    y0, y1, x0, x1 = 2, 11, 0, 9  # the edge moves from x = 2 to 7
    row_ptr = np.array([0] * (y0 + 1) + list(range(1, y1 - y0 + 1)) + [y1 - y0] * (g.height - y1),
                       np.int64)
    runs = (row_ptr, np.full(y1 - y0, x0, np.int64), np.full(y1 - y0, x1, np.int64))
    box, run = DvsPixelModel(p, g, seed=5), DvsPixelModel(p, g, seed=5)
    a = [box.process(frames[0], times[0])]
    b = [run.process(frames[0], times[0])]
    for f, t in zip(frames[1:], times[1:], strict=True):
        a.append(box.process(f, t, dirty=(y0, y1, x0, x1)))
        b.append(run.process(f, t, dirty_runs=runs))
    assert np.concatenate(a).tobytes() == np.concatenate(b).tobytes()
    with pytest.raises(SimulationError):
        run.process(frames[0], times[-1] + 1, dirty_runs=(row_ptr[:-1], runs[1], runs[2]))
    with pytest.raises(SimulationError):
        run.process(frames[0], times[-1] + 2, dirty_runs=(row_ptr, runs[1], runs[2] + 20))


@settings(max_examples=15, deadline=None)
@given(st.lists(st.integers(1, 40_000), min_size=1, max_size=25, unique=True))
def test_static_scene_noise_does_not_depend_on_frame_times(cuts):
    g = SensorGeometry(16, 12)
    p = get_dvs_params("davis240c", leak_rate_hz=30.0, shot_noise_rate_hz=40.0,
                       hot_pixel_fraction=0.05, timestamp_jitter_us=50.0)
    frame = np.full(g.shape, 150.0, np.float32)
    reference = _run(DvsPixelModel(p, g, seed=8), [frame] * 2, [0, 40_000])
    times = [0] + sorted(cuts) + ([] if 40_000 in cuts else [40_000])
    chunked = _run(DvsPixelModel(p, g, seed=8), [frame] * len(times), times)
    assert len(reference) > 20
    np.testing.assert_array_equal(chunked, reference)


def test_events_lie_in_the_frame_interval_and_are_sorted():
    g = SensorGeometry(48, 36)
    m = DvsPixelModel("noisy", g, seed=1)
    frames, times = _moving_scene(g)
    prev = None
    for f, t in zip(frames, times, strict=True):
        ev = m.process(f, t)
        assert check_events(ev, g) is None
        if prev is not None and len(ev):
            assert ev["t"].min() > prev and ev["t"].max() <= t
        prev = t


def test_presets_and_parameter_errors():
    assert set(DVS_PRESETS) == {"clean", "davis240c", "noisy"}
    assert DVS_PRESETS["davis240c"] == DvsParams()
    assert DVS_PRESETS["clean"].shot_noise_rate_hz == 0 and DVS_PRESETS["noisy"].cutoff_hz == 30
    with pytest.raises(ConfigError):
        get_dvs_params("dirty")
    with pytest.raises(ConfigError):
        DvsParams(pos_threshold=0.0)
    with pytest.raises(ConfigError):
        DvsParams(leak_rate_hz=float("nan"))
    with pytest.raises(ConfigError):
        DvsPixelModel("clean", seed=-1)


def test_bad_frames_raise_simulation_error():
    g = SensorGeometry(8, 6)
    m = DvsPixelModel("clean", g)
    frame = np.full(g.shape, 10.0, np.float32)
    with pytest.raises(SimulationError):
        m.process(np.zeros((6, 9), np.float32), 0)
    with pytest.raises(SimulationError):
        m.process(frame, 0, dirty=(0, 2, 0, 2))  # first frame must be complete
    m.process(frame, 0)
    with pytest.raises(SimulationError):
        m.process(frame, 0)
    bad = frame.copy()
    bad[2, 3] = np.nan
    with pytest.raises(SimulationError):
        m.process(bad, 10)
    with pytest.raises(SimulationError):
        m.process(-frame, 20)


def test_drifting_light_events_match_a_tight_tolerance_run():
    """Under a smoothly drifting light (the moving LED) the extrapolated tolerance band
    loses no threshold crossing: same events as with a 1e-7 tolerance (every change
    integrated), timestamps within a few microseconds."""
    from evslip.sim.camera import PinholeCamera
    from evslip.sim.illumination import Illumination, IlluminationConfig, LedConfig

    cam = PinholeCamera(geometry=SensorGeometry(60, 45))
    light = Illumination(IlluminationConfig(led=LedConfig(speed_mm_s=300.0)), camera=cam)
    refl = np.full(cam.geometry.shape, 0.9, np.float32)
    refl[15:30, 20:40] = 0.05
    runs = []
    for tol in (0.002, 1e-7):
        p = get_dvs_params("davis240c", input_tolerance_log=tol, timestamp_jitter_us=0.0)
        m = DvsPixelModel(p, cam.geometry, seed=4)
        out = [m.process(refl * light.at(1.0), 1_000_000)]
        for j in range(1, 1200):
            t = 1_000_000 + 500 * j
            out.append(m.process(refl * light.at(t * 1e-6), t))
        ev = np.concatenate(out)
        runs.append(ev[np.lexsort((ev["t"], ev["p"], ev["y"], ev["x"]))])
    a, b = runs
    assert len(b) > 100 and len(a) == len(b)
    for name in ("x", "y", "p"):
        np.testing.assert_array_equal(a[name], b[name])
    dt = np.abs(a["t"].astype(np.int64) - b["t"].astype(np.int64))
    assert dt.max() <= 50 and dt.mean() < 5
