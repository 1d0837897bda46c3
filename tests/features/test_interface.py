"""What every detector shares: chunk invariance, validation, locality, the factory."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from evslip.core import EVENT_DTYPE, EventArray, SensorGeometry, make_events
from evslip.errors import ConfigError, EventFormatError
from evslip.features import DETECTORS, make_detector

from .helpers import random_stream

GEOMETRY = SensorGeometry(28, 22)
STREAM = random_stream(np.random.default_rng(31), 3000, 28, 22, max_dt=20)


@pytest.mark.parametrize("name", sorted(DETECTORS))
@settings(max_examples=25, deadline=None)
@given(cuts=st.lists(st.integers(0, len(STREAM)), max_size=8))
def test_chunk_invariance(name, cuts):
    det = make_detector(name, geometry=GEOMETRY, **({"filter_us": 200} if name == "arcstar" else {}))
    whole = det.process(STREAM)
    det.reset()
    parts = [det.process(chunk) for chunk in np.split(STREAM, sorted(cuts))]
    np.testing.assert_array_equal(np.concatenate([p[0] for p in parts]), whole[0])
    np.testing.assert_array_equal(np.concatenate([p[1] for p in parts]), whole[1])


@pytest.mark.parametrize("name", sorted(DETECTORS))
def test_bad_input_is_refused_and_state_kept(name):
    det = make_detector(name, geometry=GEOMETRY)
    good = det.process(STREAM[:1000])
    before = {k: v.copy() for k, v in det.state.items()}
    outside = STREAM[1000:1010].copy()
    outside["x"][3] = 28
    badpol = STREAM[1000:1010].copy()
    badpol["p"][2] = 3
    older = STREAM[:10]
    for bad in (outside, badpol, older, STREAM[1000:1010][::-1].copy(),
                np.zeros(3, dtype=[("t", "<i8"), ("x", "<u2")]), [1, 2, 3]):
        with pytest.raises(EventFormatError):
            det.process(bad)
    for key, value in before.items():
        np.testing.assert_array_equal(det.state[key], value)
    # the refused chunks left no trace: the stream goes on as if they had never been sent
    fresh = make_detector(name, geometry=GEOMETRY)
    fresh.process(STREAM[:1000])
    for mine, theirs in zip(det.process(STREAM[1000:]), fresh.process(STREAM[1000:]), strict=True):
        np.testing.assert_array_equal(mine, theirs)
    with pytest.raises(EventFormatError):
        det.process(EventArray(make_events([1], [0], [0], [1]), SensorGeometry(10, 10)))
    det.reset()
    again = det.process(EventArray(STREAM[:1000], GEOMETRY))
    np.testing.assert_array_equal(again[0], good[0])


LONG = random_stream(np.random.default_rng(37), 80_000, 28, 22, max_dt=20)


@pytest.mark.parametrize("name", sorted(DETECTORS))
def test_chunks_across_the_kept_buffer_sizes(name):
    # chunks below, at and above the field buffers' first size (4096) and the largest size
    # kept between calls (65536): the buffers grow, are reused, then bypassed
    det = make_detector(name, geometry=GEOMETRY)
    whole = det.process(LONG)
    det.reset()
    cuts = np.cumsum([10, 4096, 1, 4990, 3, 65536, 7])
    parts = [det.process(chunk) for chunk in np.split(LONG, cuts)]
    for k in (0, 1):
        np.testing.assert_array_equal(np.concatenate([p[k] for p in parts]), whole[k])


@pytest.mark.parametrize("name", sorted(DETECTORS))
def test_copies_and_pickles_have_their_own_state(name):
    import copy
    import pickle

    det = make_detector(name, geometry=GEOMETRY)
    det.process(STREAM[:1500])
    for twin in (copy.deepcopy(det), pickle.loads(pickle.dumps(det))):
        before = {k: v.copy() for k, v in det.state.items()}
        got = twin.process(STREAM[1500:])
        for key, value in before.items():  # the original did not move
            np.testing.assert_array_equal(det.state[key], value)
        ref = make_detector(name, geometry=GEOMETRY)
        ref.process(STREAM[:1500])
        np.testing.assert_array_equal(got[0], ref.process(STREAM[1500:])[0])


def test_a_subclass_run_is_used_and_a_detector_needs_one():
    from evslip.features.base import FeatureDetector
    from evslip.features.fast import FastDetector

    class EveryOther(FastDetector):
        def _run(self, t, x, y, p, labels, scores):
            labels[::2] = 1

    assert EveryOther().process(STREAM[:5])[0].tolist() == [1, 0, 1, 0, 1]

    class Nothing(FeatureDetector):
        def _new_state(self):
            return {}

    with pytest.raises(TypeError, match="neither"):
        Nothing(None, GEOMETRY)


@pytest.mark.parametrize("name", sorted(DETECTORS))
def test_labels_are_local(name):
    # an event's label depends only on its neighbourhood: far-away activity changes nothing
    local = random_stream(np.random.default_rng(32), 2000, 20, 20, max_dt=3)
    far = random_stream(np.random.default_rng(33), 2000, 20, 20, max_dt=3)
    far["x"] += 30
    far["y"] += 25
    far["t"] += 1
    both = np.concatenate([local, far])
    order = np.argsort(both["t"], kind="stable")
    geometry = SensorGeometry(60, 60)
    det = make_detector(name, geometry=geometry, **({"filter_us": 5} if name == "arcstar" else {}))
    alone = det.process(local)
    det.reset()
    mixed = det.process(both[order])
    back = np.argsort(order)[: len(local)]
    np.testing.assert_array_equal(mixed[0][back], alone[0])
    np.testing.assert_array_equal(mixed[1][back], alone[1])


def test_factory():
    assert sorted(DETECTORS) == ["arcstar", "fast", "harris"]
    for name in DETECTORS:
        det = make_detector(name, preset="paper")
        assert det.geometry == SensorGeometry(240, 180) and det.name == name
        labels, scores = det.process(np.zeros(0, dtype=EVENT_DTYPE))
        assert labels.dtype == np.int8 and scores.dtype == np.float64
    with pytest.raises(ConfigError):
        make_detector("sift")
    with pytest.raises(ConfigError):
        make_detector("harris", preset="fancy")
    with pytest.raises(ConfigError):
        make_detector("harris", window=3)
    with pytest.raises(ConfigError):
        make_detector("fast", geometry=(240, 180))


@pytest.mark.parametrize("name", sorted(DETECTORS))
def test_strided_and_read_only_chunks_label_like_plain_ones(name):
    events = np.repeat(STREAM[:1200], 2)  # every event twice: [::2] is the stream again
    want = make_detector(name, geometry=GEOMETRY).process(STREAM[:1200])
    strided = make_detector(name, geometry=GEOMETRY).process(events[::2])
    frozen = STREAM[:1200].copy()
    frozen.flags.writeable = False
    read_only = make_detector(name, geometry=GEOMETRY).process(frozen)
    for got in (strided, read_only):
        np.testing.assert_array_equal(got[0], want[0])
        np.testing.assert_array_equal(got[1], want[1])


# -- issue 15 item 9: the state's memory is checked before it is made ----------------------

@pytest.mark.parametrize("name", sorted(DETECTORS))
@pytest.mark.parametrize("size", [(240, 180), (346, 260), (333, 77), (1280, 720)])
def test_state_nbytes_is_the_state_made(name, size):
    det = make_detector(name, geometry=SensorGeometry(*size))
    made = sum(a.nbytes for a in det.state.values())
    assert abs(det.state_nbytes() - made) <= 16 * (sum(size) // 8 + 2)  # e-Harris: 8 x 8 cells


@pytest.mark.parametrize("name", sorted(DETECTORS))
def test_a_huge_sensor_is_refused_before_its_state_is_made(name):
    # 65535 x 65535 asked numpy for 64 GiB (ARC*: 128 GiB): a MemoryError traceback
    with pytest.raises(ConfigError) as err:
        make_detector(name, geometry=SensorGeometry(65535, 65535))
    text = str(err.value)
    assert "65535 x 65535" in text and "2147483648 bytes" in text
    assert "EVSLIP_MAX_STATE_BYTES" in text
    need = int(text.split(" needs ")[1].split(" bytes")[0])
    assert need >= 65535 * 65535 * 16


def test_the_state_limit_is_overridable(monkeypatch):
    g = SensorGeometry(300, 200)
    need = make_detector("fast", geometry=g).state_nbytes()
    monkeypatch.setenv("EVSLIP_MAX_STATE_BYTES", str(need - 1))
    with pytest.raises(ConfigError, match=f"needs {need} bytes .*limit of {need - 1} bytes"):
        make_detector("fast", geometry=g)
    monkeypatch.setenv("EVSLIP_MAX_STATE_BYTES", str(need))
    assert make_detector("fast", geometry=g).state["sae"].nbytes == need
    monkeypatch.setenv("EVSLIP_MAX_STATE_BYTES", "lots")
    with pytest.raises(ConfigError, match="EVSLIP_MAX_STATE_BYTES='lots' is not a positive"):
        make_detector("fast", geometry=g)


@pytest.mark.parametrize("argv", [
    ["features", "{src}", "--width", "65535", "--height", "65535"],
    ["detect", "{src}", "--approach", "feature", "--sampling-s", "0:0.001", "--width", "65535",
     "--height", "65535"],
])
def test_cli_names_the_sensor_size_and_the_limit(tmp_path, capsys, argv):
    from evslip.cli.main import main

    src = tmp_path / "ev.txt"
    src.write_text("".join(f"0.{k:06d} {k % 50} 3 1\n" for k in range(0, 3000, 10)))
    assert main([a.format(src=src) for a in argv]) == 2
    err = capsys.readouterr().err
    lines = [line for line in err.splitlines() if line.startswith("error:")]
    assert len(lines) == 1 and "65535 x 65535 sensor needs" in lines[0]
    assert "Traceback" not in err
