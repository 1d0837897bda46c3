"""Bag times (issue 15): nanosecond stamps rounded to the nearest microsecond on every path
(fast kernel, rosbags objects, live decoder, twin, F/T, libcaer time_base), as text times are
(item 7); times a bag cannot hold refused by the writer with one clear error (item 8)."""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest

from evslip.cli.main import main
from evslip.core import SensorGeometry, make_events
from evslip.errors import ConfigError
from evslip.io.codecs import make_decoder
from evslip.io.rosbag import (
    DVS_EVENT_ARRAY,
    WRENCH_DTYPE,
    WRENCH_STAMPED,
    decode_dvs_message,
    decode_wrench_message,
    open_bag,
    read_wrench,
    typestore,
)
from evslip.io.rosbag_writer import TIME_RANGE_US, serialize_event_array, write_bag

sys.path.insert(0, str(Path(__file__).resolve().parent))
from naive_codecs import (  # noqa: E402
    naive_dvs_cdr,
    naive_dvs_ros1,
    naive_libcaer,
    naive_libcaer_cmp,
)

GEOM = SensorGeometry(240, 180)
# (sec, nsec) stamps, sorted, and the microseconds each rounds to (halves upward)
STAMPS = [((100, 0), 100_000_000), ((100, 499), 100_000_000), ((100, 500), 100_000_001),
          ((100, 1_499), 100_000_001), ((100, 1_500), 100_000_002),
          ((100, 999_999_499), 100_999_999), ((100, 999_999_500), 101_000_000),
          ((101, 0), 101_000_000), ((101, 999_999_999), 102_000_000), ((102, 250), 102_000_000)]


def _message(store, ros_version, stamps, seq=0):
    Time = store.types["builtin_interfaces/msg/Time"]
    Header = store.types["std_msgs/msg/Header"]
    Event = store.types["dvs_msgs/msg/Event"]
    evs = [Event(x=k % 240, y=k % 180, ts=Time(sec=s, nanosec=ns), polarity=bool(k % 2))
           for k, ((s, ns), _) in enumerate(stamps)]
    (s0, n0), _ = stamps[0]
    stamp = Time(sec=s0, nanosec=n0)
    header = Header(seq=seq, stamp=stamp, frame_id="cam") if ros_version == 1 else \
        Header(stamp=stamp, frame_id="cam")
    msg = store.types[DVS_EVENT_ARRAY](header=header, height=180, width=240, events=evs)
    ser = store.serialize_ros1 if ros_version == 1 else store.serialize_cdr
    return bytes(ser(msg, DVS_EVENT_ARRAY))


def _wrench_message(store, ros_version, sec, nsec):
    Time = store.types["builtin_interfaces/msg/Time"]
    Header = store.types["std_msgs/msg/Header"]
    V = store.types["geometry_msgs/msg/Vector3"]
    W = store.types["geometry_msgs/msg/Wrench"]
    stamp = Time(sec=sec, nanosec=nsec)
    header = Header(seq=0, stamp=stamp, frame_id="ft") if ros_version == 1 else \
        Header(stamp=stamp, frame_id="ft")
    msg = store.types[WRENCH_STAMPED](header=header, wrench=W(force=V(x=1.0, y=2.0, z=3.0),
                                                              torque=V(x=0.0, y=0.0, z=0.0)))
    ser = store.serialize_ros1 if ros_version == 1 else store.serialize_cdr
    return bytes(ser(msg, WRENCH_STAMPED))


def _write_raw_bag(path, ros_version, event_msgs, wrench_msgs=()):
    from rosbags.rosbag1 import Writer as Writer1
    from rosbags.rosbag2 import Writer as Writer2

    store = typestore(ros_version)
    writer = Writer1(path) if ros_version == 1 else Writer2(path, version=8)
    with writer:
        conn = writer.add_connection("/dvs/events", DVS_EVENT_ARRAY, typestore=store)
        wconn = writer.add_connection("/ft", WRENCH_STAMPED, typestore=store)
        for k, raw in enumerate(event_msgs):
            writer.write(conn, 10**12 + k, raw)
        for k, raw in enumerate(wrench_msgs):
            writer.write(wconn, 10**12 + k, raw)


@pytest.mark.parametrize("ros_version", [1, 2])
def test_nanoseconds_round_alike_on_every_path(tmp_path, ros_version):
    store = typestore(ros_version)
    msgs = [_message(store, ros_version, STAMPS[:4], 0), _message(store, ros_version,
                                                                  STAMPS[4:], 1)]
    wrench = [_wrench_message(store, ros_version, 7, 1_499),
              _wrench_message(store, ros_version, 7, 1_500)]
    path = tmp_path / ("b.bag" if ros_version == 1 else "b2")
    _write_raw_bag(path, ros_version, msgs, wrench)
    expect = [us for _, us in STAMPS]
    fast = open_bag(path, fast=True).read_all().events
    slow = open_bag(path, fast=False).read_all().events
    assert fast["t"].tolist() == expect  # was floored: 100_000_000 for 500 ns, ...
    np.testing.assert_array_equal(fast, slow)
    twin = naive_dvs_ros1 if ros_version == 1 else naive_dvs_cdr
    live = np.concatenate([decode_dvs_message(raw, ros_version=ros_version)[0]
                           for raw in msgs])
    np.testing.assert_array_equal(live, fast)
    assert [e[0] for raw in msgs for e in twin(raw)[2]] == expect
    assert read_wrench(path)["t"].tolist() == [7_000_001, 7_000_002]
    if ros_version == 1:
        assert decode_wrench_message(wrench[1])["t"].tolist() == [7_000_002]


@pytest.mark.parametrize("encoding", ["libcaer_cmp", "libcaer"])
def test_the_libcaer_time_base_rounds(encoding):
    g = SensorGeometry(346, 260)
    if encoding == "libcaer":  # one 8-byte polarity event at ts = 5: x = 3, y = 4, ON (valid)
        data = np.array([(3 << 17) | (4 << 2) | (1 << 1) | 1, 5], dtype="<u4").tobytes()
        twin = naive_libcaer
    else:  # time low = 5, x = 3, then the event y = 4, ON
        data = np.array([0x1005, 0x2003, 0x3004 | 0x800], dtype="<u2")
        twin = naive_libcaer_cmp
    for base_ns, base_us in ((1_000_499, 1_000), (1_000_500, 1_001), (1_000_999, 1_001),
                             (-1_500, -1)):
        got = make_decoder(encoding, g).decode(data, time_base_ns=base_ns)
        assert [tuple(int(v) for v in e) for e in got[["t", "x", "y", "p"]]] == \
            [(base_us + 5, 3, 4, 1)] == twin([(base_ns, data)])


# -- item 8: times a bag cannot hold ------------------------------------------------------

@pytest.mark.parametrize("ros_version,t_s,ok", [
    (1, 2**31, True), (1, 2**32 - 1, True), (1, 2**32, False), (1, -1, False),
    (2, 2**31 - 1, True), (2, 2**31, False), (2, -(2**31), True), (2, -(2**31) - 1, False),
])
def test_write_bag_refuses_times_it_cannot_hold(tmp_path, ros_version, t_s, ok):
    t = np.array([t_s * 10**6, t_s * 10**6 + 999_999], dtype=np.int64)
    ev = make_events(t, [1, 2], [3, 4], [1, 0])
    path = tmp_path / ("b.bag" if ros_version == 1 else "b2")
    if ok:
        # the second event is the last microsecond of its second: its period ends past the
        # range for t_s = 2**32 - 1 (ROS 1): the bag time is then the event's own
        write_bag(path, ev, GEOM, ros_version=ros_version)
        np.testing.assert_array_equal(open_bag(path).read_all().events, ev)
        return
    with pytest.raises(ConfigError, match=f"ROS {ros_version} bag cannot hold"):
        write_bag(path, ev, GEOM, ros_version=ros_version)
    assert not path.exists()


def test_the_ranges_are_the_stamp_fields(tmp_path):
    assert TIME_RANGE_US[1] == (0, 4_294_967_295_999_999)
    assert TIME_RANGE_US[2] == (-2_147_483_648_000_000, 2_147_483_647_999_999)
    with pytest.raises(ConfigError, match="ROS 2 bag cannot hold t = 2147483648000000 us"):
        serialize_event_array(make_events([2**31 * 10**6], [1], [1], [1]), GEOM, ros_version=2)
    w = np.zeros(1, WRENCH_DTYPE)
    w["t"] = 2**32 * 10**6
    with pytest.raises(ConfigError, match="the wrench time"):
        write_bag(tmp_path / "x.bag", make_events([1], [1], [1], [1]), GEOM, wrench=w)
    assert not (tmp_path / "x.bag").exists()


@pytest.mark.parametrize("dst", ["big.bag", "big2/"])
def test_convert_to_a_bag_past_its_times_is_one_error_line(tmp_path, capsys, dst):
    src = tmp_path / "big.txt"
    src.write_text(f"0.000001 1 1 1\n{2**32}.5 2 2 0\n")
    code = main(["convert", str(src), f"{tmp_path}/{dst}", "--width", "10", "--height", "10"])
    err = capsys.readouterr().err
    assert code == 2 and "Traceback" not in err
    lines = [line for line in err.splitlines() if line.startswith("error:")]
    assert len(lines) == 1 and "bag cannot hold t = 4294967296500000 us" in lines[0]
    assert not (tmp_path / dst.rstrip("/")).exists()
