"""Sources: file replay (pace, packets), the simulator, push sources, missing cameras."""

from __future__ import annotations

import time

import numpy as np
import pytest

from evslip.core import DAVIS240C
from evslip.errors import ConfigError, EventFormatError, MissingDependencyError, SourceError
from evslip.io import write_events
from evslip.io.rosbag import decode_dvs_message
from evslip.io.rosbag_writer import serialize_event_array
from evslip.runtime.sources import (
    DvCameraSource,
    NeuromorphicDriversSource,
    QueueSource,
    ReplaySource,
    make_source,
)
from runtime.synthetic import slip_recording


@pytest.fixture(scope="module")
def short():
    return slip_recording(seed=1, duration_us=60_000, slip_start_us=30_000, slip_us=10_000)


def test_replay_packets_are_windows_and_lose_nothing(short):
    packets = list(ReplaySource(short, window_us=500, chunk_size=333))
    events = np.concatenate([p.events for p in packets])
    assert np.array_equal(events, short.events)
    origin = int(short.events["t"][0])
    untils = [p.until_us for p in packets[:-1]]
    assert packets[-1].until_us is None
    assert all((u - origin) % 500 == 0 for u in untils) and untils == sorted(untils)
    for p, until in zip(packets[1:], untils, strict=False):
        assert p.events.size == 0 or p.events["t"][0] >= until   # nothing late
    for p in packets[:-1]:
        assert p.events.size == 0 or p.events["t"][-1] < p.until_us


def test_replay_of_a_file_in_real_time(short, tmp_path):
    path = tmp_path / "rec.npy"
    write_events(path, short)
    src = ReplaySource(path, speed=4.0, window_us=500)
    assert src.geometry == DAVIS240C and src.metadata["replay_speed"] == 4.0
    start = time.perf_counter()
    n = sum(p.events.size for p in src)
    wall = time.perf_counter() - start
    assert n == len(short)
    assert wall >= 0.9 * short.duration_us * 1e-6 / 4.0   # paced, not as fast as possible
    assert src.clock is not None
    assert src.clock(src.clock.origin_us + 4000) - src.clock.start_ns == 1_000_000  # 4 ms / 4


def test_replay_rejects_bad_arguments(short):
    with pytest.raises(ConfigError):
        ReplaySource(short, speed=0)
    with pytest.raises(ConfigError, match="geometry"):
        ReplaySource(short.events)


def test_queue_source_delivers_in_order_and_ends():
    src = QueueSource(DAVIS240C, stall_timeout_s=None)
    ev = slip_recording(seed=2, duration_us=5_000).events
    src.put(ev[:10])
    src.put(ev[10:])
    src.close()
    got = list(src)
    assert np.array_equal(np.concatenate([p.events for p in got]), ev)
    src.put(ev)  # after close: ignored
    assert src.closed


def test_a_full_bounded_queue_never_blocks_close():
    import threading

    ev = slip_recording(seed=2, duration_us=5_000).events
    src = QueueSource(DAVIS240C, stall_timeout_s=None, maxsize=1)
    src.put(ev[:10])  # full, nobody iterating yet
    producer = threading.Thread(target=src.put, args=(ev[10:20],), daemon=True)
    producer.start()  # blocked on the full queue
    closer = threading.Thread(target=src.close, daemon=True)
    closer.start()
    closer.join(60.0)  # (bounds that only catch a hang: the threads may wait for a core)
    producer.join(60.0)
    assert not closer.is_alive() and not producer.is_alive()
    got = list(src)  # the queued packet, then the end (no end marker fitted)
    assert [len(p.events) for p in got] == [10]
    for bad in (0, -1.0):
        with pytest.raises(ConfigError, match="stall_timeout_s"):
            QueueSource(DAVIS240C, stall_timeout_s=bad)


def test_ros1_event_array_codec_round_trip(short):
    for ros_version in (1, 2):
        buff, _ = serialize_event_array(short.events[:100], DAVIS240C, ros_version=ros_version,
                                        seq=7)
        events, width, height = decode_dvs_message(buff, ros_version=ros_version)
        assert (width, height) == (240, 180) and np.array_equal(events, short.events[:100])
        with pytest.raises(EventFormatError, match="corrupt dvs_msgs/EventArray"):
            decode_dvs_message(buff[:-5], ros_version=ros_version)


def test_missing_camera_drivers_say_what_to_install():
    for cls, package in ((DvCameraSource, "dv-processing"),
                         (NeuromorphicDriversSource, "neuromorphic-drivers")):
        try:
            cls()
        except MissingDependencyError as exc:
            assert package in str(exc) and "pip install" in str(exc)
        except SourceError as exc:   # the package is there but no camera is plugged in
            assert "camera" in str(exc)
        else:  # pragma: no cover - a camera is attached
            pytest.skip("a live camera is attached")


def test_make_source_dispatch(short, tmp_path):
    path = tmp_path / "rec.npy"
    write_events(path, short)
    assert isinstance(make_source(path), ReplaySource)
    with pytest.raises((MissingDependencyError, SourceError)):
        make_source("dv:")
