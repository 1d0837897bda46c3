"""ROS 1 / ROS 2 bags: the real recordings, the writer round trip, fast vs object path, bad input."""

from __future__ import annotations

import json
import re
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from evslip.core import EVENT_DTYPE, SensorGeometry, check_events, make_events
from evslip.errors import ConfigError, EventFormatError
from evslip.io.codecs import make_decoder
from evslip.io.rosbag import (
    DVS_EVENT_ARRAY,
    EVENT_PACKET,
    WRENCH_DTYPE,
    list_topics,
    open_bag,
    read_wrench,
    typestore,
)
from evslip.io.rosbag_writer import message_slices, serialize_event_array, write_bag

sys.path.insert(0, str(Path(__file__).resolve().parent))
from naive_codecs import naive_dvs_cdr, naive_dvs_ros1, naive_libcaer_cmp  # noqa: E402

GEOM = SensorGeometry(240, 180)
T0 = 1_700_000_000_000_000  # us since the epoch


def synthetic_events(n: int, seed: int = 0) -> np.ndarray:
    rng = np.random.default_rng(seed)
    t = T0 + np.sort(rng.integers(0, 5_000_000, n))
    return make_events(t, rng.integers(0, 240, n), rng.integers(0, 180, n), rng.integers(0, 2, n))


def synthetic_wrench(n: int = 20) -> np.ndarray:
    w = np.zeros(n, WRENCH_DTYPE)
    w["t"] = T0 + np.arange(n) * 250_000
    w["fz"] = np.linspace(-2.0, 3.5, n)
    w["tx"] = 0.01 * np.arange(n)
    return w


@pytest.fixture(scope="module")
def events() -> np.ndarray:
    return synthetic_events(20_011)


@pytest.fixture(scope="module")
def bags(tmp_path_factory, events) -> dict[str, Path]:
    root = tmp_path_factory.mktemp("bags")
    out = {}
    for name, kw in (("ros1", dict(ros_version=1)), ("sqlite3", dict(ros_version=2)),
                     ("mcap", dict(ros_version=2, storage="mcap"))):
        path = root / ("events.bag" if name == "ros1" else name)
        write_bag(path, [events[:777], events[777:]], GEOM, events_per_message=1500,
                  message_period_us=None, wrench=synthetic_wrench(), **kw)
        out[name] = path
    return out


# --------------------------------------------------------------------------- real bags
REFERENCE_1 = dict(on=125_183, off=218_291, triggers=4157, rising=2079,
                   sum_t_with_triggers=2_885_601_049_874)  # event_camera_py tests/test_1.py


@pytest.mark.parametrize("rel", ["test_events_1.bag", "test_events_1",
                                 "test_events_1/test_events_1.db3"])
def test_evt3_packet_bags_match_event_camera_py(shared_data, rel):
    with open_bag(shared_data / "ros" / rel) as stream:
        ea = stream.read_all()
        dec = stream.packet_decoder
        assert stream.format_name == ("rosbag1" if rel.endswith(".bag") else "rosbag2")
        assert stream.metadata["topic"] == "/event_camera/events"
        assert stream.metadata["topics"] == [
            {"name": "/event_camera/events", "type": EVENT_PACKET, "count": 517}]
        assert stream.metadata["encoding"] == "evt3"
    assert ea.geometry == SensorGeometry(640, 480)
    assert check_events(ea.events, ea.geometry) is None
    assert (ea.num_on, ea.num_off) == (REFERENCE_1["on"], REFERENCE_1["off"])
    assert (dec.triggers, dec.trigger_rising) == (REFERENCE_1["triggers"], REFERENCE_1["rising"])
    assert int(ea.events["t"].sum()) + dec.trigger_t_sum == REFERENCE_1["sum_t_with_triggers"]
    assert ea.t_start_us == 7_139_845  # first sensor time of event_camera_py's test_1


def test_ros1_and_ros2_copies_give_identical_events(shared_data):
    a = open_bag(shared_data / "ros" / "test_events_1.bag", chunk_size=50_000).read_all()
    b = open_bag(shared_data / "ros" / "test_events_1", chunk_size=7777).read_all()
    assert len(a) == 343_474
    np.testing.assert_array_equal(a.events, b.events)


@pytest.mark.parametrize("rel", ["test_events_2", "test_events_2/test_events_2_0.mcap"])
def test_libcaer_cmp_mcap_without_storage_identifier(shared_data, rel):
    """metadata.yaml has storage_identifier "" and its IDL cannot be parsed by rosbags."""
    with open_bag(shared_data / "ros" / rel) as stream:
        ea = stream.read_all()
        assert stream.metadata["encoding"] == "libcaer_cmp"
    assert ea.geometry == SensorGeometry(346, 260)
    assert check_events(ea.events, ea.geometry) is None
    # event_camera_py tests/test_2.py: counts and the first sensor time
    assert (ea.num_on, ea.num_off) == (211_043, 360_223)
    assert ea.t_start_us == 1_744_227_144_732_712


def test_libcaer_cmp_packets_match_twin(shared_data):
    from evslip.io.rosbag import _Bag

    bag = _Bag(shared_data / "ros" / "test_events_2")
    store = typestore(2)
    packets = []
    try:
        conns = bag.find(None, (EVENT_PACKET,), "event")
        for i, (_, _, raw) in enumerate(bag.messages(conns)):
            if i == 12:
                break
            m = store.deserialize_cdr(raw, EVENT_PACKET)
            packets.append((int(m.time_base), np.array(m.events).view("<u2")))
    finally:
        bag.close()
    dec = make_decoder("libcaer_cmp", SensorGeometry(346, 260))
    got = np.concatenate([dec.decode(w, time_base_ns=tb) for tb, w in packets])
    twin = naive_libcaer_cmp(packets)
    assert len(twin) > 50_000
    assert list(zip(got["t"].tolist(), got["x"].tolist(), got["y"].tolist(), got["p"].tolist(),
                    strict=True)) == twin


def test_list_topics_and_wrong_topic(shared_data):
    assert list_topics(shared_data / "ros" / "test_events_1.bag") == [
        {"name": "/event_camera/events", "type": EVENT_PACKET, "count": 517}]
    with pytest.raises(EventFormatError, match="/event_camera/events"):
        open_bag(shared_data / "ros" / "test_events_1.bag", topic="/dvs/events")
    with pytest.raises(EventFormatError, match="WrenchStamped"):
        read_wrench(shared_data / "ros" / "test_events_1.bag")


# --------------------------------------------------------------------------- writer
@pytest.mark.parametrize("kind", ["ros1", "sqlite3", "mcap"])
def test_round_trip_through_write_bag(bags, events, kind):
    with open_bag(bags[kind]) as stream:
        ea = stream.read_all()
        assert stream.metadata["topic"] == "/dvs/events"
        names = {t["name"]: (t["type"], t["count"]) for t in stream.metadata["topics"]}
    assert names == {"/dvs/events": (DVS_EVENT_ARRAY, 14), "/ft": ("geometry_msgs/msg/WrenchStamped", 20)}
    assert ea.geometry == GEOM
    np.testing.assert_array_equal(ea.events, events)
    np.testing.assert_array_equal(read_wrench(bags[kind]), synthetic_wrench())


@pytest.mark.parametrize("kind", ["ros1", "sqlite3"])
def test_fast_path_equals_object_path(bags, kind):
    fast = open_bag(bags[kind], fast=True).read_all().events
    slow = open_bag(bags[kind], fast=False).read_all().events
    assert fast.shape == (20_011,)
    np.testing.assert_array_equal(fast, slow)


@pytest.mark.parametrize("ros_version", [1, 2])
@pytest.mark.parametrize("n", [0, 1, 2, 3, 17])
def test_serializer_matches_rosbags_and_twin(ros_version, n):
    ev = synthetic_events(n, seed=n)
    raw, stamp_ns = serialize_event_array(ev, GEOM, ros_version=ros_version, frame_id="cam", seq=4)
    store = typestore(ros_version)
    Time = store.types["builtin_interfaces/msg/Time"]
    Header = store.types["std_msgs/msg/Header"]
    Event = store.types["dvs_msgs/msg/Event"]
    msg_events = [Event(x=int(e["x"]), y=int(e["y"]),
                        ts=Time(sec=int(e["t"]) // 10**6, nanosec=int(e["t"]) % 10**6 * 1000),
                        polarity=bool(e["p"])) for e in ev]
    stamp = Time(sec=stamp_ns // 10**9, nanosec=stamp_ns % 10**9)
    header = Header(seq=4, stamp=stamp, frame_id="cam") if ros_version == 1 else \
        Header(stamp=stamp, frame_id="cam")
    msg = store.types[DVS_EVENT_ARRAY](header=header, height=180, width=240, events=msg_events)
    ref = (store.serialize_ros1 if ros_version == 1 else store.serialize_cdr)(msg, DVS_EVENT_ARRAY)
    assert raw == bytes(ref)
    width, height, twin = (naive_dvs_ros1 if ros_version == 1 else naive_dvs_cdr)(raw)
    assert (width, height) == (240, 180)
    assert twin == [(int(a), int(b), int(c), int(d)) for a, b, c, d in ev[["t", "x", "y", "p"]]]


@settings(max_examples=12, deadline=None, suppress_health_check=[HealthCheck.too_slow,
                                                                 HealthCheck.function_scoped_fixture])
@given(chunk_size=st.integers(1, 30_000), kind=st.sampled_from(["ros1", "sqlite3", "mcap"]))
def test_any_chunk_size_gives_the_same_events(bags, events, chunk_size, kind):
    chunks = list(open_bag(bags[kind], chunk_size=chunk_size))
    assert all(0 < len(c) <= chunk_size for c in chunks)
    assert all(len(c) == chunk_size for c in chunks[:-1])
    np.testing.assert_array_equal(np.concatenate(chunks), events)


@settings(max_examples=4, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(chunk_size=st.integers(500, 200_000))
def test_any_chunk_size_evt3_packets(shared_data, chunk_size):
    whole = _whole_evt3_bag(shared_data)
    got = np.concatenate(list(open_bag(shared_data / "ros" / "test_events_1", chunk_size=chunk_size)))
    np.testing.assert_array_equal(got, whole)


_CACHE: dict[str, np.ndarray] = {}


def _whole_evt3_bag(shared_data: Path) -> np.ndarray:
    if "evt3" not in _CACHE:
        _CACHE["evt3"] = open_bag(shared_data / "ros" / "test_events_1").read_all().events
    return _CACHE["evt3"]


def test_write_bag_rejects_bad_input(tmp_path, events):
    with pytest.raises(ConfigError, match="exists"):
        write_bag(tmp_path, events, GEOM, ros_version=2)
    unsorted = events[::-1].copy()
    with pytest.raises(ConfigError, match="sorted"):
        write_bag(tmp_path / "u.bag", unsorted, GEOM)
    assert not (tmp_path / "u.bag").exists()
    with pytest.raises(ConfigError, match="outside"):
        write_bag(tmp_path / "o.bag", events, SensorGeometry(10, 10))
    with pytest.raises(ConfigError):
        write_bag(tmp_path / "s", events, GEOM, ros_version=2, storage="zip")
    write_bag(tmp_path / "e.bag", events[:5], GEOM)
    write_bag(tmp_path / "e.bag", events[:7], GEOM, overwrite=True)
    assert len(open_bag(tmp_path / "e.bag").read_all()) == 7


# --------------------------------------------------------------------------- bad input
def _rewrite_messages(src: Path, dst: Path, ros_version: int, mangle) -> None:
    """Copy a bag, passing each event message's bytes through ``mangle(index, raw)``."""
    from rosbags.rosbag1 import Reader as R1
    from rosbags.rosbag1 import Writer as W1
    from rosbags.rosbag2 import Reader as R2
    from rosbags.rosbag2 import Writer as W2

    store = typestore(ros_version)
    reader = R1(src) if ros_version == 1 else R2(src)
    writer = W1(dst) if ros_version == 1 else W2(dst, version=8)
    with reader, writer:
        conn = writer.add_connection("/dvs/events", DVS_EVENT_ARRAY, typestore=store)
        conns = [c for c in reader.connections if c.topic == "/dvs/events"]
        for i, (_, ts, raw) in enumerate(reader.messages(connections=conns)):
            writer.write(conn, ts, mangle(i, bytes(raw)))


@pytest.mark.parametrize("ros_version", [1, 2])
@pytest.mark.parametrize("fast", [True, False])
def test_truncated_message_payload_names_the_message(tmp_path, bags, ros_version, fast):
    src = bags["ros1" if ros_version == 1 else "sqlite3"]
    dst = tmp_path / ("bad.bag" if ros_version == 1 else "bad")
    _rewrite_messages(src, dst, ros_version, lambda i, raw: raw[:-20] if i == 3 else raw)
    with pytest.raises(EventFormatError) as info:
        open_bag(dst, fast=fast).read_all()
    assert info.value.message_index == 3


@settings(max_examples=15, deadline=None, suppress_health_check=[HealthCheck.too_slow,
                                                                 HealthCheck.function_scoped_fixture])
@given(data=st.data())
def test_corrupt_payload_bytes_give_format_error_or_valid_events(tmp_path_factory, bags, data):
    ros_version = data.draw(st.sampled_from([1, 2]))
    src = bags["ros1" if ros_version == 1 else "sqlite3"]
    victim = data.draw(st.integers(0, 13))
    flips = data.draw(st.lists(st.tuples(st.integers(0, 30_000), st.integers(1, 255)),
                               min_size=1, max_size=4))
    cut = data.draw(st.none() | st.integers(0, 30_000))

    def mangle(i: int, raw: bytes) -> bytes:
        if i != victim:
            return raw
        b = bytearray(raw)
        for pos, xor in flips:
            b[pos % len(b)] ^= xor
        return bytes(b[:cut]) if cut is not None else bytes(b)

    dst = tmp_path_factory.mktemp("corrupt") / ("c.bag" if ros_version == 1 else "c")
    _rewrite_messages(src, dst, ros_version, mangle)
    for fast in (True, False):
        try:
            ea = open_bag(dst, fast=fast, on_unsorted="error").read_all()
        except EventFormatError:
            continue
        assert check_events(ea.events, ea.geometry) is None


@pytest.mark.parametrize("kind", ["ros1", "sqlite3"])
def test_truncated_bag_files_give_format_error(tmp_path, bags, kind):
    src = bags[kind]
    file = src if kind == "ros1" else next(src.glob("*.db3"))
    data = file.read_bytes()
    for frac in (0.02, 0.3, 0.7, 0.97):
        if kind == "ros1":
            dst = tmp_path / f"t{frac}.bag"
            dst.write_bytes(data[: int(len(data) * frac)])
        else:
            dst = tmp_path / f"t{frac}"
            shutil.copytree(src, dst)
            (dst / file.name).write_bytes(data[: int(len(data) * frac)])
        with pytest.raises(EventFormatError):
            open_bag(dst).read_all()


def test_not_a_bag_and_missing(tmp_path):
    p = tmp_path / "x.bag"
    p.write_bytes(b"#ROSBAG V2.0\n" + b"\x07" * 100)
    with pytest.raises(EventFormatError):
        open_bag(p)
    with pytest.raises(FileNotFoundError):
        open_bag(tmp_path / "nope.bag")
    (tmp_path / "empty_ros2").mkdir()
    with pytest.raises(EventFormatError):
        open_bag(tmp_path / "empty_ros2")


def test_unsorted_messages_error_or_drop(tmp_path):
    ev = synthetic_events(3000, seed=5)
    late = ev.copy()
    late["t"][2000:] -= 10_000_000  # the last message is 10 s in the past
    # written message by message, so the writer's own check does not see the disorder
    path = tmp_path / "u.bag"
    from rosbags.rosbag1 import Writer

    with Writer(path) as w:
        conn = w.add_connection("/dvs/events", DVS_EVENT_ARRAY, typestore=typestore(1))
        for i, part in enumerate((late[:1000], late[1000:2000], late[2000:])):
            raw, stamp = serialize_event_array(part, GEOM, ros_version=1, seq=i)
            w.write(conn, T0 * 1000 + i, raw)
    with pytest.raises(EventFormatError, match="not sorted") as info:
        open_bag(path).read_all()
    assert info.value.message_index == 2
    for fast in (True, False):
        got = open_bag(path, on_unsorted="drop", fast=fast).read_all().events
        np.testing.assert_array_equal(got, late[:2000])


# --------------------------------------------------------------------------- Debian rosbag
DEBIAN_SCRIPT = r"""
import json, sys
import rosbag
counts = {}
events = 0
first = None
with rosbag.Bag(sys.argv[1]) as bag:
    for topic, msg, t in bag.read_messages():
        counts[topic] = counts.get(topic, 0) + 1
        if msg._type == "dvs_msgs/EventArray":
            events += len(msg.events)
            if first is None:
                e = msg.events[0]
                first = [e.x, e.y, e.ts.secs, e.ts.nsecs, int(e.polarity), msg.width, msg.height]
        else:
            fz = msg.wrench.force.z
print(json.dumps({"counts": counts, "events": events, "first": first, "last_fz": fz}))
"""


def _debian_rosbag_available() -> bool:
    try:
        done = subprocess.run(["/usr/bin/python3", "-c", "import rosbag"], capture_output=True,
                              timeout=60)
    except (OSError, subprocess.TimeoutExpired):
        return False
    return done.returncode == 0


@pytest.mark.skipif(not _debian_rosbag_available(),
                    reason="Debian's python3-rosbag is not installed (/usr/bin/python3 -c "
                           "'import rosbag' fails)")
def test_debian_rosbag_reads_our_bag(tmp_path, bags, events):
    script = tmp_path / "count.py"
    script.write_text(DEBIAN_SCRIPT)
    done = subprocess.run(["/usr/bin/python3", str(script), str(bags["ros1"])],
                          capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr
    out = json.loads(done.stdout)
    assert out["counts"] == {"/dvs/events": 14, "/ft": 20}
    assert out["events"] == len(events)
    e = events[0]
    assert out["first"] == [int(e["x"]), int(e["y"]), int(e["t"]) // 10**6,
                            int(e["t"]) % 10**6 * 1000, int(e["p"]), 240, 180]
    assert out["last_fz"] == pytest.approx(3.5)


def test_event_dtype_of_chunks(bags):
    for chunk in open_bag(bags["mcap"], chunk_size=4096):
        assert chunk.dtype == EVENT_DTYPE


# --------------------------------------------------------------------------- timed messages
def _bag_messages(path: Path) -> list[tuple[int, int, list[int]]]:
    """``(bag_time_us, header_stamp_us, event_times)`` of every event message, via rosbags."""
    from evslip.io.rosbag import _Bag

    bag = _Bag(path)
    store = typestore(bag.ros_version)
    out = []
    try:
        conns = bag.find(None, (DVS_EVENT_ARRAY,), "event")
        for _, bag_ns, raw in bag.messages(conns):
            msg = (store.deserialize_ros1 if bag.ros_version == 1 else store.deserialize_cdr)(
                raw, DVS_EVENT_ARRAY)
            s = msg.header.stamp
            out.append((bag_ns // 1000, s.sec * 10**6 + s.nanosec // 1000,
                        [e.ts.sec * 10**6 + e.ts.nanosec // 1000 for e in msg.events]))
    finally:
        bag.close()
    return out


@pytest.mark.parametrize("kw", [dict(ros_version=1), dict(ros_version=2, storage="mcap")])
def test_messages_cut_by_period_with_count_bound(tmp_path, kw):
    # sparse events with gaps (empty periods) and a burst of 40 events in one period
    rng = np.random.default_rng(11)
    t = np.sort(np.concatenate([T0 + rng.integers(0, 20_000, 300), T0 + 30_000 + np.zeros(40, int),
                                T0 + 50_000 + rng.integers(0, 999, 5)]))
    ev = make_events(t, rng.integers(0, 240, t.size), rng.integers(0, 180, t.size),
                     rng.integers(0, 2, t.size))
    path = tmp_path / ("p.bag" if kw["ros_version"] == 1 else "p")
    write_bag(path, [ev[:123], ev[123:]], GEOM, message_period_us=1000, events_per_message=16,
              wrench=synthetic_wrench(3), **kw)
    msgs = _bag_messages(path)
    np.testing.assert_array_equal(open_bag(path).read_all().events, ev)
    assert [x for m in msgs for x in m[2]] == t.tolist()
    periods = [m[2][0] // 1000 for m in msgs]
    for _, stamp_us, times in msgs:
        assert 0 < len(times) <= 16  # no empty message, the count bound holds
        assert stamp_us == times[0]  # header stamp: first event (rpg_dvs_ros)
        assert len({x // 1000 for x in times}) == 1  # one period per message
    for i, (bag_us, _, times) in enumerate(msgs):
        last_of_period = i + 1 == len(msgs) or periods[i + 1] != periods[i]
        # bag time: the period's end, or the last event for a part cut by the count bound
        assert bag_us == ((periods[i] + 1) * 1000 if last_of_period else times[-1])
    burst = [m for m in msgs if m[2][0] == T0 + 30_000]
    assert [len(m[2]) for m in burst] == [16, 16, 8]
    assert len({p for p in periods}) == len(set((t // 1000).tolist()))
    assert len(read_wrench(path)) == 3


@settings(max_examples=25, deadline=None)
@given(seed=st.integers(0, 10_000), period=st.integers(1, 5000), per=st.integers(1, 50),
       cuts=st.lists(st.integers(0, 400), max_size=6))
def test_message_slices_do_not_depend_on_chunking(seed, period, per, cuts):
    rng = np.random.default_rng(seed)
    n = 400
    t = np.sort(rng.integers(-20_000, 20_000, n))
    ev = make_events(t, rng.integers(0, 240, n), rng.integers(0, 180, n), rng.integers(0, 2, n))
    bounds = [0, *sorted(cuts), n]
    chunks = [ev[a:b] for a, b in zip(bounds[:-1], bounds[1:], strict=False) if b > a]
    whole = [(m["t"].tolist(), pub) for m, pub in message_slices([ev], per, period)]
    parts = [(m["t"].tolist(), pub) for m, pub in message_slices(chunks, per, period)]
    assert parts == whole
    # the plain definition: group by period, cut each group into runs of `per`
    expect = []
    for k in sorted(set((t // period).tolist())):
        group = t[t // period == k].tolist()
        runs = [group[i:i + per] for i in range(0, len(group), per)]
        expect += [(r, r[-1]) for r in runs[:-1]] + [(runs[-1], (k + 1) * period)]
    assert whole == expect
    counted = [(m["t"].tolist(), pub) for m, pub in message_slices(chunks, per, None)]
    assert counted == [(t[i:i + per].tolist(), int(t[min(i + per, n) - 1]))
                       for i in range(0, n, per)]


def test_bad_message_period(tmp_path, events):
    for bad in (0, -5, 2.5, "1ms"):
        with pytest.raises(ConfigError, match="message_period_us"):
            write_bag(tmp_path / "b.bag", events[:10], GEOM, message_period_us=bad)


# --------------------------------------------------------------------------- EventPacket fast path
@pytest.mark.parametrize("rel", ["test_events_1.bag", "test_events_1", "test_events_2"])
def test_packet_fields_match_rosbags(shared_data, rel):
    from evslip.io.rosbag import _Bag, packet_fields

    bag = _Bag(shared_data / "ros" / rel)
    store = typestore(bag.ros_version)
    try:
        conns = bag.find(None, (EVENT_PACKET,), "event")
        for i, (_, _, raw) in enumerate(bag.messages(conns)):
            if i == 60:
                break
            m = (store.deserialize_ros1 if bag.ros_version == 1 else store.deserialize_cdr)(
                raw, EVENT_PACKET)
            got = packet_fields(raw, bag.ros_version)
            assert got is not None
            assert got[:5] == (m.width, m.height, m.time_base, m.encoding, m.is_bigendian)
            assert bytes(got[5]) == bytes(np.asarray(m.events))
            # a cut or padded message does not fit the layout: rosbags then reports it
            assert packet_fields(raw[:-1], bag.ros_version) is None or bag.ros_version == 2
            assert packet_fields(raw + b"\0" * 9, bag.ros_version) is None
    finally:
        bag.close()


def _packet_bag(path: Path, packets: list[bytes], ros_version: int = 2) -> None:
    from rosbags.rosbag1 import Writer as Writer1
    from rosbags.rosbag2 import Writer as Writer2

    store = typestore(ros_version)
    Header = store.types["std_msgs/msg/Header"]
    Time = store.types["builtin_interfaces/msg/Time"]
    Packet = store.types[EVENT_PACKET]
    writer = Writer1(path) if ros_version == 1 else Writer2(path, version=8)
    with writer:
        conn = writer.add_connection("/ev", EVENT_PACKET, typestore=store)
        for i, data in enumerate(packets):
            stamp = Time(sec=1 + i, nanosec=0)
            header = (Header(seq=i, stamp=stamp, frame_id="cam") if ros_version == 1
                      else Header(stamp=stamp, frame_id="cam"))
            msg = Packet(header=header, height=720, width=1280, seq=i, time_base=0,
                         encoding="evt3", is_bigendian=False,
                         events=np.frombuffer(data, np.uint8))
            ser = store.serialize_ros1 if ros_version == 1 else store.serialize_cdr
            writer.write(conn, (1 + i) * 10**9, bytes(ser(msg, EVENT_PACKET)))


@pytest.fixture(scope="module")
def evt3_words(shared_data) -> np.ndarray:
    from evslip.io.prophesee import open_raw

    path = shared_data / "prophesee" / "evt3_sample.raw"
    offset = open_raw(path).data_offset
    return np.frombuffer(path.read_bytes()[offset:], "<u2")[:60_000]


@pytest.mark.parametrize("ros_version", [1, 2])
def test_evt3_packet_batches_and_errors_name_the_message(tmp_path, monkeypatch, evt3_words,
                                                         ros_version):
    import evslip.io.rosbag as rb

    monkeypatch.setattr(rb, "PACKET_BATCH_BYTES", 9000)  # several batches of several packets
    cuts = list(range(0, evt3_words.size, 1777)) + [evt3_words.size]
    packets = [evt3_words[a:b].tobytes() for a, b in zip(cuts[:-1], cuts[1:], strict=False)]
    ref = make_decoder("evt3", SensorGeometry(1280, 720)).decode(evt3_words)
    ext = ".bag" if ros_version == 1 else ""
    _packet_bag(tmp_path / f"ok{ext}", packets, ros_version)
    for size in (1000, 10**6):
        chunks = list(open_bag(tmp_path / f"ok{ext}", chunk_size=size))
        assert all(len(c) == size for c in chunks[:-1])
        np.testing.assert_array_equal(np.concatenate(chunks), ref)
    bad = list(packets)
    word = bytearray(bad[7])
    word[2 * 100 + 1] = 0xB0  # word 100 of packet 7 gets an undefined type
    bad[7] = bytes(word)
    _packet_bag(tmp_path / f"bad{ext}", bad, ros_version)
    with pytest.raises(EventFormatError,
                       match=r"unknown word type \(corrupt data\) at word 100") as info:
        open_bag(tmp_path / f"bad{ext}").read_all()
    assert info.value.message_index == 7
    odd = list(packets)
    odd[3] = odd[3][:-1]
    _packet_bag(tmp_path / f"odd{ext}", odd, ros_version)
    with pytest.raises(EventFormatError, match="truncated") as info:
        open_bag(tmp_path / f"odd{ext}").read_all()
    assert info.value.message_index == 3


def test_big_endian_cdr_message_between_little_endian_ones(tmp_path):
    from rosbags.rosbag2 import Writer

    ev = synthetic_events(900, seed=9)
    store = typestore(2)
    Time = store.types["builtin_interfaces/msg/Time"]
    Header = store.types["std_msgs/msg/Header"]
    Event = store.types["dvs_msgs/msg/Event"]
    with Writer(tmp_path / "be", version=8) as w:
        conn = w.add_connection("/dvs/events", DVS_EVENT_ARRAY, typestore=store)
        for i, part in enumerate((ev[:300], ev[300:600], ev[600:])):
            if i == 1:  # big endian: read through rosbags' objects, in order, same chunks
                msg = store.types[DVS_EVENT_ARRAY](
                    header=Header(stamp=Time(sec=1, nanosec=0), frame_id="c"), height=180,
                    width=240, events=[Event(x=int(e["x"]), y=int(e["y"]), ts=Time(
                        sec=int(e["t"]) // 10**6, nanosec=int(e["t"]) % 10**6 * 1000),
                        polarity=bool(e["p"])) for e in part])
                raw = bytes(store.serialize_cdr(msg, DVS_EVENT_ARRAY, little_endian=False))
            else:
                raw, _ = serialize_event_array(part, GEOM, ros_version=2)
            w.write(conn, i + 1, raw)
    for size in (7, 250, 5000):
        chunks = list(open_bag(tmp_path / "be", chunk_size=size))
        assert all(len(c) == size for c in chunks[:-1])
        np.testing.assert_array_equal(np.concatenate(chunks), ev)


@pytest.mark.parametrize("kind", ["ros1", "sqlite3"])
def test_batches_of_messages_cut_anywhere(bags, events, monkeypatch, kind):
    import evslip.io.rosbag as rb

    monkeypatch.setattr(rb, "DVS_BATCH_EVENTS", 2000)  # batches end inside chunks and vice versa
    for size in (777, 4099):
        chunks = list(open_bag(bags[kind], chunk_size=size))
        assert all(len(c) == size for c in chunks[:-1])
        np.testing.assert_array_equal(np.concatenate(chunks), events)


# --------------------------------------------------------------------------- issue 15, item 10
def _db3_variant(src: Path, dst: Path, sql: str) -> Path:
    import sqlite3

    shutil.copytree(src, dst)
    con = sqlite3.connect(next(dst.glob("*.db3")))
    con.executescript(sql)
    con.commit()
    con.close()
    return dst


@pytest.mark.parametrize("cell,shown", [("'not bytes'", "str ('not bytes')"), ("5", "int ('5')")])
@pytest.mark.parametrize("fast", [True, False])
def test_a_db3_message_cell_that_is_not_a_blob_names_the_message(tmp_path, bags, cell, shown,
                                                                 fast):
    """Was: TypeError: memoryview: a bytes-like object is required, not 'str'."""
    dst = _db3_variant(bags["sqlite3"], tmp_path / "bad",
                       f"UPDATE messages SET data = {cell} WHERE id = (SELECT id FROM messages "
                       "WHERE topic_id = (SELECT id FROM topics WHERE name = '/dvs/events') "
                       "ORDER BY timestamp LIMIT 1 OFFSET 2);")
    for target in (dst, next(dst.glob("*.db3"))):
        with pytest.raises(EventFormatError, match=f"stored as {re.escape(shown)}, not as bytes"
                           ) as info:
            open_bag(target, fast=fast).read_all()
        assert info.value.message_index == 2  # the third message of the topic


def test_a_db3_message_whose_topic_id_names_no_topic_is_an_error(tmp_path, bags, events):
    """Was: the message (1500 events here) was skipped without a word."""
    dst = _db3_variant(bags["sqlite3"], tmp_path / "orphan",
                       "UPDATE messages SET topic_id = 99 WHERE id = 2;")
    for target in (dst, next(dst.glob("*.db3"))):
        with pytest.raises(EventFormatError, match=r"1 message\(s\) of .*\.db3 have a topic_id "
                                                   r"\(99\) that names no topic"):
            open_bag(target)
        with pytest.raises(EventFormatError, match="names no topic"):
            read_wrench(target)
    assert len(open_bag(bags["sqlite3"]).read_all()) == len(events)  # the intact bag reads


@pytest.mark.parametrize("kw", [dict(ros_version=1), dict(ros_version=2),
                                dict(ros_version=2, storage="mcap")])
def test_a_bag_without_events_is_an_error_like_every_empty_recording(tmp_path, kw, capsys):
    """Was: 0 events, and `evslip convert` wrote a file that evslip then refused."""
    from evslip.cli.main import main

    path = tmp_path / ("e.bag" if kw["ros_version"] == 1 else "e")
    write_bag(path, [np.zeros(0, EVENT_DTYPE)], GEOM, **kw)
    with pytest.raises(EventFormatError, match="no events: topic '/dvs/events' has no messages"):
        open_bag(path)
    with pytest.raises(EventFormatError, match="no events: topic '/dvs/events' has 0 message"):
        open_bag(path, geometry=GEOM).read_all()
    with pytest.raises(EventFormatError, match="no events"):
        list(open_bag(path, geometry=GEOM))
    out = tmp_path / "out.h5"
    assert main(["convert", str(path), str(out), "--width", "240", "--height", "180"]) == 2
    err = capsys.readouterr().err
    assert err.startswith("error: ") and "no events" in err and "Traceback" not in err
    assert not out.exists()


def test_an_event_packet_topic_of_triggers_only_is_an_error(tmp_path):
    """EventPacket messages whose EVT3 words hold no CD event: 'no events', with the count."""
    from rosbags.rosbag1 import Writer

    words = np.array([0x8000 | 1, 0x6000 | 5, 0xA000 | 1, 0xA000 | 0], dtype="<u2").tobytes()
    store = typestore(1)
    Msg = store.types[EVENT_PACKET]
    Header = store.types["std_msgs/msg/Header"]
    Time = store.types["builtin_interfaces/msg/Time"]
    path = tmp_path / "trig.bag"
    with Writer(path) as w:
        conn = w.add_connection("/ev", EVENT_PACKET, typestore=store)
        msg = Msg(header=Header(seq=0, stamp=Time(sec=1, nanosec=0), frame_id="c"), height=480,
                  width=640, seq=0, time_base=0, encoding="evt3", is_bigendian=False,
                  events=np.frombuffer(words, np.uint8))
        w.write(conn, 1, store.serialize_ros1(msg, EVENT_PACKET))
    with pytest.raises(EventFormatError, match=r"no events: .*1 message.*2 trigger\(s\)"):
        open_bag(path).read_all()


@pytest.mark.parametrize("ros_version", [1, 2])
def test_decode_dvs_message_checks_what_the_bag_reader_checks(ros_version):
    """The live decoder (ROS node, ROS 1 source) read a polarity byte 2 as ON and took
    nanoseconds >= 1e9; the bag reader refuses both."""
    from evslip.io.rosbag import decode_dvs_message

    ev = synthetic_events(5, seed=2)
    raw, _ = serialize_event_array(ev, GEOM, ros_version=ros_version)
    back, _, _ = decode_dvs_message(raw, ros_version=ros_version)
    np.testing.assert_array_equal(back, ev)
    _, _, count, pos = (_cdr_layout(raw) if ros_version == 2 else _ros1_layout(raw))
    assert count == 5
    # event 3: the polarity byte (CDR: later events are 16 bytes apart, 2 bytes off alignment)
    p_at = pos + (14 + 16 * 2 + 14 if ros_version == 2 else 13 * 3 + 12)
    nsec_at = p_at - 4
    for at, value, what in ((p_at, b"\x02", "polarity byte 2"),
                            (nsec_at, (10**9).to_bytes(4, "little"), "nanoseconds 1000000000")):
        bad = bytearray(raw)
        bad[at:at + len(value)] = value
        with pytest.raises(EventFormatError, match=f"event 3 has .*{what}|{what}"):
            decode_dvs_message(bytes(bad), ros_version=ros_version)


def _ros1_layout(raw):
    from evslip.io.rosbag import _ros1_events_layout

    return _ros1_events_layout(memoryview(raw), len(raw))


def _cdr_layout(raw):
    from evslip.io.rosbag import _cdr_events_layout

    return _cdr_events_layout(memoryview(raw), len(raw))
