"""``detect`` streams (issue 17 item 6): an EventArray, a structured array, a path read in
chunks, an open reader or an iterable of chunks give the same DetectionResult, whatever the
chunk size (1, one that cuts windows, the default); only per-window state is kept."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from detection.synthetic import MarkerRecording, make_recording
from evslip.cli.main import main
from evslip.core import EventArray, SensorGeometry
from evslip.detection.pipeline import DetectionResult, detect
from evslip.errors import DetectionError
from evslip.io import open_events, read_events, write_events

DATA = Path(__file__).resolve().parents[2] / ".." / "shared" / "data" / "davis240c"


@pytest.fixture(scope="module")
def shapes() -> Path:
    path = DATA / "shapes_translation" / "events.txt"
    if not path.is_file():
        pytest.skip(f"real recordings not available: {path} is absent")
    return path


@pytest.fixture(scope="module")
def marker(tmp_path_factory):
    """The synthetic sliding marker (sampling 0:0.1 s, slip from 0.12 s) as an evslip .h5."""
    path = tmp_path_factory.mktemp("marker") / "marker.h5"
    write_events(path, make_recording(MarkerRecording()))
    return read_events(path), path


def assert_same(a: DetectionResult, b: DetectionResult, *, source: bool = True) -> None:
    """Every result field equal: the JSON, the windows, the decisions, the episodes."""
    ja, jb = a.to_json(), b.to_json()
    if not source:
        ja.pop("source"), jb.pop("source")
    assert ja == jb
    for name in ("start_us", "raw", "edge", "corner", "on", "off"):
        np.testing.assert_array_equal(getattr(a.windows, name), getattr(b.windows, name))
    assert (a.windows.first_start_us, a.windows.next_start_us) == \
        (b.windows.first_start_us, b.windows.next_start_us)
    for name in ("slip", "s_raw", "s_edge", "s_corner"):
        np.testing.assert_array_equal(getattr(a.decisions, name), getattr(b.decisions, name))
    assert a.episodes == b.episodes and a.thresholds == b.thresholds
    assert a.warnings == b.warnings


def chunks_of(events: np.ndarray, size: int):
    return (events[i:i + size] for i in range(0, events.shape[0], size))


def cuts_a_window(events: np.ndarray, size: int, window_us: int) -> bool:
    """Some chunk boundary falls between two events of one window."""
    t = events["t"]
    k = np.arange(size, t.size, size)
    return bool(np.any((t[k - 1] - t[0]) // window_us == (t[k] - t[0]) // window_us))


@pytest.mark.parametrize("approach,detector", [("baseline", "harris"), ("feature", "harris"),
                                               ("corner", "arcstar"), ("edge", "harris")])
def test_every_input_form_and_chunk_size_gives_the_same_result(shapes, approach, detector):
    ea = read_events(shapes)
    kw = dict(approach=approach, detector=detector, sampling=(0.0, 0.005))
    whole = detect(ea, **kw)
    assert whole.labels is not None or approach == "baseline"  # in memory: kept, as before
    assert cuts_a_window(ea.events, 777, whole.window_us)
    for size in (1, 777, 1 << 20):
        if size == 1 and approach in ("edge", "corner"):
            continue  # size 1 once per detector is enough (30 000 single-event chunks)
        from_path = detect(shapes, chunk_size=size, **kw)
        assert_same(whole, from_path)
        assert from_path.labels is None  # read from a file: no per-event memory
    assert_same(whole, detect(chunks_of(ea.events, 777), **kw), source=False)
    assert_same(whole, detect([ea.slice_time(None, ea.t_start_us + 2_000),
                               ea.slice_time(ea.t_start_us + 2_000, None)], **kw))
    with open_events(shapes, chunk_size=4096) as stream:
        assert_same(whole, detect(stream, **kw))
    assert_same(whole, detect(ea.events, **kw), source=False)


def test_sliding_windows_labels_given_and_kept(marker):
    ea, path = marker
    kw = dict(approach="feature", window_us=1_000, step_us=250, sampling=(0.0, 0.1))
    whole = detect(ea, **kw)
    assert whole.episodes  # the marker slides from 0.12 s
    streamed = detect(path, chunk_size=333, keep_labels=True, **kw)
    assert_same(whole, streamed)
    np.testing.assert_array_equal(streamed.labels, whole.labels)
    given = detect(path, chunk_size=1000, labels=whole.labels, **kw)
    assert_same(given, detect(ea, labels=whole.labels, **kw))
    assert given.detector == "given" and given.preset is None
    assert given.episodes == whole.episodes and given.thresholds == whole.thresholds
    assert detect(ea, keep_labels=False, **kw).labels is None


def test_force_ground_truth_is_the_same_from_a_path(marker):
    ea, path = marker
    cfg = MarkerRecording()
    rng = np.random.default_rng(5)
    t = np.arange(cfg.t0_us, cfg.t0_us + cfg.duration_us, 1_000, dtype=np.int64)
    wrench = np.zeros(t.size, dtype=[("t", "i8"), ("fx", "f8"), ("fy", "f8"), ("fz", "f8"),
                                     ("tx", "f8"), ("ty", "f8"), ("tz", "f8")])
    wrench["t"] = t
    wrench["fy"] = 0.8 + 0.005 * rng.standard_normal(t.size)
    wrench["fy"][t >= cfg.t0_us + cfg.onset_us + 2_000] += 0.4
    wrench["fz"] = 5.0
    kw = dict(approach="baseline", sampling=(0.0, 0.1), wrench=wrench)
    whole = detect(ea, **kw)
    streamed = detect(path, chunk_size=1 << 12, **kw)
    assert_same(whole, streamed)
    assert streamed.trial.label == "TP" and streamed.to_json()["ft"] == whole.to_json()["ft"]


def test_bad_streams_are_typed_errors(shapes, tmp_path):
    ea = read_events(shapes)
    kw = dict(approach="baseline", sampling=(0.0, 0.005))
    with pytest.raises(DetectionError, match="holds no event"):
        detect(iter([]), **kw)
    with pytest.raises(DetectionError, match="holds no event"):
        detect([ea.events[:0]], **kw)
    late, early = ea.events[1000:2000], ea.events[:1000]
    with pytest.raises(DetectionError, match="chunk 1 starts at .* before the previous"):
        detect([late, early], **kw)
    outside = ea.events[:100].copy()
    outside["x"][7] = 300
    with pytest.raises(DetectionError, match=r"chunk 1: event 7 .* outside"):
        detect([ea.events[:50], outside], **kw)
    with pytest.raises(DetectionError, match="chunk 1 is of a 346x260 sensor"):
        detect([ea, EventArray(ea.events[-10:], SensorGeometry(346, 260))], **kw)
    with pytest.raises(DetectionError, match="ends after the recording"):
        detect(shapes, approach="baseline", sampling=(0.0, 1.0), chunk_size=5000)
    with pytest.raises(DetectionError, match="not an interval"):
        detect(shapes, approach="baseline", sampling=(0.3, 0.1))
    with pytest.raises(DetectionError, match="labels for"):
        detect(shapes, approach="baseline", sampling=(0.0, 0.005),
               labels=np.zeros(len(ea) - 1, dtype=np.int8), chunk_size=4096)
    with pytest.raises(DetectionError, match="labels for"):
        detect(shapes, approach="baseline", sampling=(0.0, 0.005),
               labels=np.zeros(len(ea) + 1, dtype=np.int8), chunk_size=4096)
    with pytest.raises(DetectionError, match="geometry"):
        detect(shapes, geometry=SensorGeometry(346, 260), **kw)
    with pytest.raises(DetectionError, match="an iterable of event chunks"):
        detect(42, **kw)
    # a reader option reaches the reader
    shuffled = ea.events.copy()
    shuffled[[100, 101]] = shuffled[[101, 100]]
    src = tmp_path / "unsorted.npy"
    np.save(src, shuffled, allow_pickle=False)
    kept = detect(src, reader_options={"on_unsorted": "drop"}, **kw)
    assert kept.n_events == len(ea) - 1


def test_summary_plot_and_the_stage_boundary(shapes, tmp_path):
    res = detect(shapes, approach="feature", sampling=(0.0, 0.005))
    text = res.summary("rec")
    assert text.splitlines()[0] == (f"rec: {res.n_events} events, {res.windows.n_windows} "
                                    "windows of 500 us, approach feature (harris)")
    assert f"t0 = {res.origin_us} us" in text and f"{len(res.episodes)} slip episode(s)" in text
    csv_path = tmp_path / "w.csv"
    res.write_windows(csv_path)
    rows = csv_path.read_text().splitlines()
    assert rows[0] == "start_us,end_us,raw,edge,corner,on,off,slip,s_raw,s_edge,s_corner"
    assert len(rows) == 1 + len(res.windows)
    fig = tmp_path / "f.png"
    res.plot(fig)
    assert fig.read_bytes()[:4] == b"\x89PNG"
    # detection itself never imports the plotting stage nor matplotlib
    code = ("import sys, evslip.detection; "
            "assert not [m for m in sys.modules if m.startswith(('evslip.viz', 'matplotlib'))]")
    subprocess.run([sys.executable, "-c", code], check=True)


def test_cli_detect_streams_and_matches_the_library(shapes, capsys):
    assert main(["detect", str(shapes), "--approach", "feature", "--sampling-s", "0:0.005",
                 "--json"]) == 0
    doc = json.loads(capsys.readouterr().out)
    assert doc == detect(read_events(shapes), approach="feature", sampling=(0, 0.005)).to_json()
    assert main(["detect", str(shapes), "--approach", "feature", "--sampling-s", "0:0.005"]) == 0
    out = capsys.readouterr().out
    assert out.strip() == detect(shapes, approach="feature",
                                 sampling=(0, 0.005)).summary(str(shapes))


def test_cli_detect_refuses_a_bad_output_before_reading(tmp_path, capsys):
    bad = tmp_path / "broken.txt"
    bad.write_text("0.1 1 1 1\nnot an event line\n")  # reading it would be an error
    for option in ("--out", "--windows"):
        assert main(["detect", str(bad), "--approach", "baseline", "--sampling-s", "0:1",
                     option, str(tmp_path / "missing" / "r.json")]) == 2
        err = capsys.readouterr().err
        assert err.startswith("error: ") and "missing" in err and "line" not in err
    assert main(["detect", str(bad), "--approach", "baseline", "--sampling-s", "0:1"]) == 2
    assert "line 2" in capsys.readouterr().err  # the input's own error, once outputs are fine
