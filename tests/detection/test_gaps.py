"""Long silences and clock jumps (issue 15, item 8): memory and time follow the events, never
the time they span; the results are those of every window counted."""

from __future__ import annotations

import json

import numpy as np
import pytest

from evslip.cli.main import main
from evslip.core import DAVIS240C, EventArray, make_events
from evslip.detection import calibrate, detect, find_episodes, make_slip_detector
from evslip.detection.calibration import sampling_warnings
from evslip.detection.detectors import SlipDecisions
from evslip.detection.windows import EMPTY_RUN_LISTED


def _recording(seed: int, silences_us=(40_000, 3_000_000, 10**12)) -> EventArray:
    """Noise, slip bursts, and silences of 80 and 6000 windows and of 11.6 days."""
    rng = np.random.default_rng(seed)
    parts, t = [], 0
    for k, silence in enumerate((0, *silences_us)):
        t += silence
        noise = t + np.sort(rng.integers(0, 60_000, 120))       # ~1 event per window
        burst = t + 30_000 + np.sort(rng.integers(0, 2_000, 400 + 100 * k))  # a slip
        parts += [noise, burst]
        t += 60_000
    tt = np.sort(np.concatenate(parts)).astype(np.int64)
    n = tt.size
    ev = make_events(tt, rng.integers(0, 240, n), rng.integers(0, 180, n),
                     rng.integers(0, 2, n))
    return EventArray(ev, DAVIS240C)


@pytest.mark.parametrize("approach", ["baseline", "feature", "corner"])
@pytest.mark.parametrize("seed", [0, 1])
def test_detection_across_long_silences_equals_every_window_judged(approach, seed):
    ea = _recording(seed)
    labels = np.random.default_rng(seed).integers(0, 3, len(ea)).astype(np.int8)
    res = detect(ea, approach=approach, sampling=(0.0, 0.02), labels=labels)
    w = res.windows
    assert not w.is_dense and len(w) < 2_000 and w.n_windows > 10**9
    # the same, every window listed, over the part before the 11.6 days (8000 windows), with
    # the listing's own decisions compared window by window
    part = w.within(w.first_start_us, 4_000_000)
    cut = len(part)
    head = part.dense()
    assert head.n_windows == part.n_windows == len(head) and cut < len(head)
    th = calibrate(head, t_start_us=res.sampling_us[0], t_end_us=res.sampling_us[1])
    assert th == res.thresholds
    first = int(np.searchsorted(head.start_us, res.sampling_us[1]))
    dec = SlipDecisions.concatenate([SlipDecisions.off(head.select(slice(0, first))),
                                     make_slip_detector(approach, th).update(
                                         head.select(slice(first, None)))])
    listed = np.isin(head.start_us, part.start_us)
    np.testing.assert_array_equal(dec.slip[listed], res.decisions.slip[:cut])
    assert not dec.slip[~listed].any()  # the windows left out are empty: never slip
    for name in ("s_raw", "s_edge", "s_corner"):
        np.testing.assert_array_equal(getattr(dec, name)[listed], getattr(res.decisions,
                                                                           name)[:cut])
    assert find_episodes(dec, final=False) == [e for e in res.episodes if e.start_us < 4_000_000]
    assert len(find_episodes(dec)) >= 3
    first_listed = int(np.searchsorted(part.start_us, res.sampling_us[1]))
    assert sampling_warnings(head.within(*res.sampling_us), head.select(slice(first, None))) \
        == sampling_warnings(w.within(*res.sampling_us), part.select(slice(first_listed, None)))
    doc = res.to_json()
    assert doc["n_windows"] == w.n_windows
    assert doc["n_monitored_windows"] == w.n_windows - 40
    assert doc["sampling"]["n_windows"] == 40


def _write_text(path, t_us):
    path.write_text("".join(f"{t // 10**6}.{t % 10**6:06d} 3 4 1\n" for t in t_us))


@pytest.mark.parametrize("jump_s", [10**6, 10**12])
def test_detect_a_clock_jump(tmp_path, capsys, jump_s):
    # 10**6 s between two events asked for 74.5 GiB (10**12 s: 71 PiB): now a few windows
    t = [k * 100 for k in range(200)] + [jump_s * 10**6, jump_s * 10**6 + 600]
    src, out, win = tmp_path / "jump.txt", tmp_path / "r.json", tmp_path / "w.csv"
    _write_text(src, t)
    code = main(["detect", str(src), "--approach", "baseline", "--sampling-s", "0:0.005",
                 "--out", str(out), "--windows", str(win)])
    assert code == 0, capsys.readouterr().err
    doc = json.loads(out.read_text())
    assert doc["n_windows"] == jump_s * 2_000 + 1 and doc["sampling"]["n_windows"] == 10
    rows = win.read_text().splitlines()
    assert len(rows) == 1 + 40 + EMPTY_RUN_LISTED + 1  # header, events' windows, silence
    assert rows[-1].startswith(f"{jump_s * 10**6},")


def test_run_refuses_a_clock_jump_naming_the_limit(tmp_path, capsys):
    # the online loop closes and keeps every window of a silence (it acts on each): a jump of
    # 10**6 s (2e9 windows, ~200 GB at once) is one error line naming the limit
    src = tmp_path / "jump.txt"
    _write_text(src, [k * 100 for k in range(200)] + [10**12, 10**12 + 600])
    code = main(["run", str(src), "--approach", "baseline"])
    err = capsys.readouterr().err
    assert code == 2, err
    errors = [line for line in err.splitlines() if line.startswith("error:")]
    assert len(errors) == 1 and "max_gap_windows=2097152 windows of 500 us" in errors[0]
    assert "Traceback" not in err
