"""ROS 1 and ROS 2 bags of event messages, read through ``rosbags`` (no ROS install).

Message types read:

``dvs_msgs/msg/EventArray`` (rpg_dvs_ros)
    ``Header header, uint32 height, uint32 width, Event[] events`` with ``Event`` =
    ``uint16 x, uint16 y, time ts, bool polarity``. By default (``fast=True``) the events are
    decoded straight from the serialized bytes (ROS 1: packed 13-byte events; ROS 2: the CDR
    layout with its alignment padding) by a numba kernel; ``fast=False`` uses rosbags'
    deserializer, one Python object per event (the baseline; also used to cross-check).
    ``t = ts.sec * 10**6 + (ts.nsec + 500) // 1000``: rounded to the nearest microsecond,
    halves upward, the one rule of every reader that converts a finer time unit (text files,
    arrays, the libcaer ``time_base``, the F/T stamps). A real DAVIS stamps integer
    microseconds (``nsec`` a multiple of 1000), so rounding and flooring agree there; for other
    stamps rounding gives the nearest microsecond, and the order of the events is kept.
``event_camera_msgs/msg/EventPacket`` (ros-event-camera)
    ``header, height, width, seq, time_base, encoding, is_bigendian, uint8[] events``; the
    packed events are decoded by :mod:`evslip.io.codecs` (``evt3``, ``libcaer_cmp``,
    ``libcaer``), the decoder state carried from message to message.
``geometry_msgs/msg/WrenchStamped``
    read as a time series by :func:`read_wrench`.

A ROS 2 bag folder whose ``metadata.yaml`` does not name its storage (``storage_identifier:
""``) is read from the ``.db3`` / ``.mcap`` files it holds. Message definitions
embedded in a bag are not needed: evslip registers the definitions above itself (some bags'
embedded IDL cannot be parsed by rosbags).
"""

from __future__ import annotations

import heapq
import os
import re
import struct
import weakref
from collections.abc import Iterator
from contextlib import ExitStack
from pathlib import Path
from typing import Any

import numpy as np

from evslip.core import EVENT_DTYPE, MAX_SENSOR_SIZE, SensorGeometry
from evslip.errors import EventFormatError, EvslipError
from evslip.io.codecs import ChunkFiller, check_on_unsorted, make_decoder, order_and_bounds
from evslip.io.codecs import _kernels as K
from evslip.io.common import geometry_from_options, rechunk
from evslip.io.stream import DEFAULT_CHUNK_SIZE, EventStream


# Views of serialized dvs_msgs/Event read by the fast kernel with three loads per event:
# x | y << 16 (uint32), sec | nsec << 32 (uint64), polarity (uint8).
def _event_view(sec_at: int, itemsize: int) -> np.dtype:
    return np.dtype({"names": ["xy", "sec_nsec", "p"], "formats": ["<u4", "<u8", "u1"],
                     "offsets": [0, sec_at, sec_at + 8], "itemsize": itemsize})


_ROS1_EVENT = _event_view(4, 13)  # ROS 1: packed 13-byte events
# CDR: every event but a message's first starts 2 bytes off 4-byte alignment, its Time padded
# to offset 6 (16 bytes; the last has no tail padding). Batches are re-joined in this layout.
_CDR_EVENT = _event_view(6, 16)

DVS_EVENT = "dvs_msgs/msg/Event"
DVS_EVENT_ARRAY = "dvs_msgs/msg/EventArray"
EVENT_PACKET = "event_camera_msgs/msg/EventPacket"
WRENCH_STAMPED = "geometry_msgs/msg/WrenchStamped"
#: Message types :func:`open_bag` reads events from.
EVENT_TYPES = (DVS_EVENT_ARRAY, EVENT_PACKET)

#: Structured dtype returned by :func:`read_wrench`: ``t`` int64 us, forces (N), torques (N m).
WRENCH_DTYPE = np.dtype([("t", "<i8"), ("fx", "<f8"), ("fy", "<f8"), ("fz", "<f8"),
                         ("tx", "<f8"), ("ty", "<f8"), ("tz", "<f8")])

MSG_DEFINITIONS = {
    DVS_EVENT: "uint16 x\nuint16 y\ntime ts\nbool polarity\n",
    DVS_EVENT_ARRAY: "std_msgs/Header header\nuint32 height\nuint32 width\ndvs_msgs/Event[] events\n",
    EVENT_PACKET: ("std_msgs/Header header\nuint32 height\nuint32 width\nuint64 seq\n"
                   "uint64 time_base\nstring encoding\nbool is_bigendian\nuint8[] events\n"),
}

_TYPESTORES: dict[int, Any] = {}


def typestore(ros_version: int):
    """The rosbags typestore of evslip: ROS 1 Noetic / ROS 2 Humble plus the event messages."""
    if ros_version not in _TYPESTORES:
        from rosbags.typesys import Stores, get_types_from_msg, get_typestore

        store = get_typestore(Stores.ROS1_NOETIC if ros_version == 1 else Stores.ROS2_HUMBLE)
        types: dict[str, Any] = {}
        for name, text in MSG_DEFINITIONS.items():
            types.update(get_types_from_msg(text, name))
        store.register(types)
        _TYPESTORES[ros_version] = store
    return _TYPESTORES[ros_version]


# --------------------------------------------------------------------------- bag access
def _bag_error(path: str, exc: BaseException, what: str = "cannot read the bag") -> EventFormatError:
    return EventFormatError(f"{what}: {type(exc).__name__}: {exc}", path=path)


_STORAGE_ID = re.compile(r"^\s*storage_identifier:\s*['\"]?([A-Za-z0-9_]*)", re.MULTILINE)
_COMPRESSION = re.compile(r"^\s*compression_mode:\s*['\"]?([A-Za-z]*)", re.MULTILINE)
_FILE_LIST = re.compile(r"^\s*relative_file_paths:[ \t]*\n((?:[ \t]*-[ \t]*\S.*\n?)+)", re.MULTILINE)


def _storage_files(folder: Path) -> list[Path] | None:
    """The storage files of a ROS 2 folder to open one by one, or ``None`` for rosbags'
    folder reader.

    A metadata.yaml whose ``storage_identifier`` is empty or missing (as written by some
    tools) is not readable by rosbags as a folder; its ``.db3`` / ``.mcap`` files are. An
    uncompressed bag is opened from its listed files too: its metadata adds nothing evslip
    needs, and parsing it with ruamel costs more than reading a few million events.
    """
    meta = folder / "metadata.yaml"
    text = ""
    if meta.is_file():
        try:
            text = meta.read_text(errors="replace")
        except OSError as exc:
            raise _bag_error(str(folder), exc, "unreadable metadata.yaml") from None
    storage = _STORAGE_ID.search(text)
    compression = _COMPRESSION.search(text)
    listed = _FILE_LIST.search(text)
    if storage and storage.group(1) in ("sqlite3", "mcap"):
        if (compression and compression.group(1).lower() not in ("", "none")) or not listed:
            return None
        names = [line.split("-", 1)[1].strip().strip("'\"") for line in
                 listed.group(1).splitlines() if line.strip()]
        files = [folder / Path(n).name for n in names]
        if files and all(f.is_file() for f in files):
            return files
        return None  # let rosbags report what is missing
    files = sorted([*folder.glob("*.mcap"), *folder.glob("*.db3")])
    if not files:
        raise EventFormatError("ROS 2 bag folder without a .db3 or .mcap file", path=folder)
    return files


class _Bag:
    """Open rosbags readers of one bag (several for a folder read file by file)."""

    def __init__(self, path: str | os.PathLike[str]) -> None:
        from rosbags.rosbag1 import Reader as Reader1
        from rosbags.rosbag2 import Reader as Reader2

        self.path = os.fspath(path)
        p = Path(self.path)
        if not p.exists():
            raise FileNotFoundError(2, "No such file or directory", self.path)
        self.stack = ExitStack()
        try:
            if p.is_dir():
                files = _storage_files(p)
                self.readers = [Reader2(p)] if files is None else [Reader2(f) for f in files]
                self.ros_version = 2
                self.db3_files = [f for f in (files or sorted(p.glob("*.db3")))
                                  if f.suffix.lower() == ".db3"]
            elif p.suffix.lower() in (".db3", ".mcap"):
                self.readers = [Reader2(p)]
                self.ros_version = 2
                self.db3_files = [p] if p.suffix.lower() == ".db3" else []
            else:
                self.readers = [Reader1(p)]
                self.ros_version = 1
            for reader in self.readers:
                self.stack.enter_context(reader)
        except EvslipError:
            self.stack.close()
            raise
        except Exception as exc:  # noqa: BLE001 - rosbags raises many kinds on corrupt bags
            self.stack.close()
            raise _bag_error(self.path, exc) from None
        self.connections = [c for r in self.readers for c in r.connections]
        self.format_name = f"rosbag{self.ros_version}"
        if self.ros_version == 1:
            self.db3_files = []

    def topics(self) -> list[dict[str, Any]]:
        out: dict[str, dict[str, Any]] = {}
        for c in self.connections:
            entry = out.setdefault(c.topic, {"name": c.topic, "type": c.msgtype, "count": 0})
            entry["count"] += int(c.msgcount)
        return sorted(out.values(), key=lambda d: d["name"])

    def find(self, topic: str | None, types: tuple[str, ...], what: str) -> list[Any]:
        """Connections of ``topic`` (or of the one topic of one of ``types``)."""
        listing = ", ".join(f"{d['name']} ({d['type']})" for d in self.topics()) or "none"
        if topic is not None:
            conns = [c for c in self.connections if c.topic == topic]
            if not conns:
                raise EventFormatError(f"no topic {topic!r} in the bag; topics: {listing}",
                                       path=self.path)
            if conns[0].msgtype not in types:
                raise EventFormatError(f"topic {topic!r} has type {conns[0].msgtype}, not "
                                       f"{' or '.join(types)}; topics: {listing}", path=self.path)
            return conns
        names = sorted({c.topic for c in self.connections if c.msgtype in types})
        if not names:
            raise EventFormatError(f"no {what} topic ({' or '.join(types)}) in the bag; "
                                   f"topics: {listing}", path=self.path)
        if len(names) > 1:
            raise EventFormatError(f"several {what} topics ({', '.join(names)}): choose one "
                                   "with topic=...", path=self.path)
        return [c for c in self.connections if c.topic == names[0]]

    def messages(self, conns: list[Any]) -> Iterator[tuple[Any, int, bytes]]:
        """``(connection, bag time ns, serialized bytes)`` of the messages of ``conns``, in
        bag-time order; the index of a message in the errors counts these messages."""
        gens = []
        for reader in self.readers:
            mine = [c for c in conns if c.owner is reader] if len(self.readers) > 1 else conns
            if mine:
                gens.append(reader.messages(connections=mine))
        try:
            merged = gens[0] if len(gens) == 1 else heapq.merge(*gens, key=lambda m: m[1])
            for index, item in enumerate(merged):
                if not isinstance(item[2], (bytes, bytearray, memoryview)):
                    # a sqlite3 cell of another type (TEXT, INTEGER): rosbags passes it on
                    raise EventFormatError(
                        f"corrupt bag: the message is stored as {type(item[2]).__name__} "
                        f"({str(item[2])[:40]!r}), not as bytes (a ROS 2 .db3 cell must be a "
                        "BLOB)", path=self.path, message_index=index)
                yield item
        except EvslipError:
            raise
        except Exception as exc:  # noqa: BLE001 - truncated chunks, bad compression, sqlite...
            raise _bag_error(self.path, exc, "corrupt bag") from None

    def check_topic_ids(self) -> None:
        """Refuse a ROS 2 .db3 with messages whose ``topic_id`` names no topic: rosbags reads
        messages by topic and would skip them without a word. (One indexed query per file.)"""
        import sqlite3

        for db in self.db3_files:
            try:
                con = sqlite3.connect(f"{Path(db).resolve().as_uri()}?mode=ro", uri=True)
                try:
                    count, first = con.execute(
                        "SELECT COUNT(*), MIN(topic_id) FROM messages WHERE topic_id NOT IN "
                        "(SELECT id FROM topics)").fetchone()
                finally:
                    con.close()
            except sqlite3.Error as exc:
                raise _bag_error(self.path, exc, "corrupt bag") from None
            if count:
                raise EventFormatError(
                    f"corrupt bag: {count} message(s) of {Path(db).name} have a topic_id "
                    f"({first}{', ...' if count > 1 else ''}) that names no topic; they would "
                    "be skipped", path=self.path)

    def close(self) -> None:
        self.stack.close()


def list_topics(path: str | os.PathLike[str]) -> list[dict[str, Any]]:
    """Topics of a bag: ``[{"name": str, "type": str, "count": int}, ...]`` sorted by name.

    Types are spelt the ROS 2 way (``dvs_msgs/msg/EventArray``) for ROS 1 bags too.
    """
    bag = _Bag(path)
    try:
        return bag.topics()
    finally:
        bag.close()


# --------------------------------------------------------------------------- dvs_msgs layout
def _cdr_events_layout(raw: memoryview, n_bytes: int) -> tuple[int, int, int, int] | None:
    """``(height, width, count, first_event_offset)`` of a CDR little-endian EventArray."""
    if n_bytes < 16 or raw[0] != 0 or raw[1] != 1:
        return None  # not CDR little endian: the caller uses the object path or errors
    (slen,) = struct.unpack_from("<I", raw, 12)
    pos = 16 + slen
    pos += (-pos) % 4
    if pos + 12 > n_bytes:
        raise ValueError(f"message of {n_bytes} bytes ends inside the header")
    height, width, count = struct.unpack_from("<III", raw, pos)
    return height, width, count, pos + 12


def _ros1_events_layout(raw: memoryview, n_bytes: int) -> tuple[int, int, int, int]:
    if n_bytes < 24:
        raise ValueError(f"message of {n_bytes} bytes is shorter than its header")
    (slen,) = struct.unpack_from("<I", raw, 12)
    pos = 16 + slen
    if pos + 12 > n_bytes:
        raise ValueError(f"message of {n_bytes} bytes ends inside the header")
    height, width, count = struct.unpack_from("<III", raw, pos)
    return height, width, count, pos + 12


def dvs_event_bytes(count: int, cdr: bool) -> int:
    """Serialized size of ``count`` dvs_msgs/Event (CDR: from a 4-aligned start, no tail pad)."""
    if not cdr:
        return 13 * count
    return 0 if count == 0 else 13 if count == 1 else 16 * count - 3


def _dvs_geometry(raw: bytes, ros_version: int) -> tuple[int, int]:
    mv = memoryview(raw)
    lay = (_ros1_events_layout(mv, len(raw)) if ros_version == 1
           else _cdr_events_layout(mv, len(raw)))
    if lay is None:
        raise ValueError("not little-endian CDR")
    return lay[1], lay[0]


# Field views of one serialized dvs_msgs/Event (ROS 1 packed; CDR after the first event).
_ROS1_WIRE = np.dtype({"names": ["x", "y", "sec", "nsec", "p"],
                       "formats": ["<u2", "<u2", "<u4", "<u4", "u1"],
                       "offsets": [0, 2, 4, 8, 12], "itemsize": 13})
_CDR_WIRE = np.dtype({"names": ["x", "y", "sec", "nsec", "p"],
                      "formats": ["<u2", "<u2", "<i4", "<u4", "u1"],
                      "offsets": [0, 2, 6, 10, 14], "itemsize": 16})


def decode_dvs_message(raw: bytes | memoryview, *, ros_version: int = 1
                       ) -> tuple[np.ndarray, int, int]:
    """``(events, width, height)`` of ONE serialized ``dvs_msgs/EventArray``, viewed with numpy.

    For live transports (the ROS 1 node's ``rospy.AnyMsg`` buffers) where no bag is involved.
    Times are the events' own stamps in microseconds, rounded as in bags (``sec * 10**6 +
    (nsec + 500) // 1000``); the
    events are returned as sent (the caller's pipeline applies its time-order policy).

    Raises
    ------
    EventFormatError
        The bytes are shorter or longer than the message they announce, or not little-endian;
        an event has nanoseconds >= 1e9 or a polarity byte other than 0 / 1 (as in bags).

    Examples
    --------
    >>> from evslip.core import DAVIS240C, make_events
    >>> from evslip.io.rosbag_writer import serialize_event_array
    >>> raw, _ = serialize_event_array(make_events([5, 7], [1, 2], [3, 4], [1, 0]), DAVIS240C,
    ...                                ros_version=1)
    >>> ev, w, h = decode_dvs_message(raw)
    >>> ev["t"].tolist(), (w, h)
    ([5, 7], (240, 180))
    """
    if ros_version not in (1, 2):
        raise ValueError(f"ros_version must be 1 or 2, got {ros_version!r}")
    mv = memoryview(raw).cast("B")
    n_bytes = len(mv)
    cdr = ros_version == 2
    try:
        lay = _cdr_events_layout(mv, n_bytes) if cdr else _ros1_events_layout(mv, n_bytes)
    except (ValueError, struct.error) as exc:
        raise EventFormatError(f"corrupt dvs_msgs/EventArray: {exc}") from None
    if lay is None:
        raise EventFormatError("dvs_msgs/EventArray is not little-endian CDR")
    height, width, count, pos = lay
    need = dvs_event_bytes(count, cdr)
    slack = n_bytes - pos - need
    if slack < 0 or slack > (7 if cdr else 0):
        raise EventFormatError(f"corrupt dvs_msgs/EventArray: {count} events need {need} bytes "
                               f"after the header, the message has {n_bytes - pos}")
    events = np.empty(count, dtype=EVENT_DTYPE)
    if count:
        if cdr:
            # the first event starts aligned (packed layout); each later one starts at an odd
            # offset, so its x is padded to pos + 14 + 16 k and its Time to + 6 (16 bytes apart,
            # the last without tail padding: one byte is appended for the view)
            first = np.frombuffer(mv, dtype=_ROS1_WIRE, count=1, offset=pos)
            rest = (np.frombuffer(mv[pos + 14:].tobytes() + b"\0", dtype=_CDR_WIRE,
                                  count=count - 1) if count > 1 else first[:0])
            parts = (first, rest)
        else:
            parts = (np.frombuffer(mv, dtype=_ROS1_WIRE, count=count, offset=pos),)
        i = 0
        for part in parts:
            j = i + part.shape[0]
            # the checks of the bag reader's kernels: a polarity byte 2 is not ON
            bad = np.flatnonzero((part["nsec"] >= 1_000_000_000) | (part["p"] > 1))
            if bad.size:
                k = int(bad[0])
                raise EventFormatError(
                    f"corrupt dvs_msgs/EventArray: event {i + k} has nanoseconds "
                    f"{int(part['nsec'][k])} and polarity byte {int(part['p'][k])} (nanoseconds "
                    "must be < 1e9, the polarity 0 or 1)")
            events["t"][i:j] = (part["sec"].astype(np.int64) * 1_000_000
                                + (part["nsec"].astype(np.int64) + 500) // 1000)
            events["x"][i:j] = part["x"]
            events["y"][i:j] = part["y"]
            events["p"][i:j] = part["p"]
            i = j
    return events, int(width), int(height)


def stamp_us(sec: int, nanosec: int) -> int:
    """A ROS ``header.stamp`` in microseconds, rounded to the nearest one as every stamp evslip
    reads (bags, topics, F/T rows alike).

    >>> stamp_us(7, 999_999_499), stamp_us(7, 999_999_500)
    (7999999, 8000000)
    """
    return int(sec) * 1_000_000 + (int(nanosec) + 500) // 1000


def decode_wrench_message(raw: bytes | memoryview) -> np.ndarray:
    """One serialized ROS 1 ``geometry_msgs/WrenchStamped`` as a row of :data:`WRENCH_DTYPE`
    (time from the header stamp)."""
    mv = memoryview(raw).cast("B")
    try:
        (slen,) = struct.unpack_from("<I", mv, 12)
        _seq, sec, nsec = struct.unpack_from("<III", mv, 0)
        values = struct.unpack_from("<6d", mv, 16 + slen)
    except struct.error:
        raise EventFormatError("geometry_msgs/WrenchStamped truncated") from None
    row = np.zeros(1, dtype=WRENCH_DTYPE)
    row[0] = (sec * 1_000_000 + (nsec + 500) // 1000, *values)  # rounded, as every stamp
    return row


# --------------------------------------------------------------------------- EventPacket layout
def packet_fields(raw: bytes, ros_version: int
                  ) -> tuple[int, int, int, str, bool, memoryview] | None:
    """``(width, height, time_base, encoding, is_bigendian, events)`` of a serialized
    event_camera_msgs/EventPacket, read in place (``events`` is a view of ``raw``).

    ROS 1: ``uint32 seq, time stamp, string frame_id``, then the fields packed; ROS 2 CDR (little
    endian, alignment counted after the 4-byte encapsulation header): ``int32 sec, uint32
    nanosec, string frame_id`` (length with the NUL), ``height, width`` 4-aligned, ``seq,
    time_base`` 8-aligned, ``string encoding, bool is_bigendian``, the 4-aligned ``uint8[]``
    length and bytes. ``None`` when the bytes do not fit this layout exactly (the caller then
    uses rosbags' deserializer, which reports the problem) or for big-endian CDR.
    """
    n = len(raw)
    mv = memoryview(raw)
    try:
        if ros_version == 1:
            (flen,) = struct.unpack_from("<I", raw, 12)
            pos = 16 + flen
            height, width, _, time_base, elen = struct.unpack_from("<IIQQI", raw, pos)
            pos += 28
            encoding = bytes(mv[pos:pos + elen]).decode("ascii")
            pos += elen
            big = raw[pos]
            (count,) = struct.unpack_from("<I", raw, pos + 1)
            pos += 5
            if big > 1 or pos + count != n or len(encoding) != elen:
                return None
            return width, height, time_base, encoding, bool(big), mv[pos:pos + count]
        if n < 8 or raw[0] != 0 or raw[1] != 1:
            return None
        (flen,) = struct.unpack_from("<I", raw, 12)
        pos = 16 + flen
        pos += (-(pos - 4)) % 4
        height, width = struct.unpack_from("<II", raw, pos)
        pos += 8
        pos += (-(pos - 4)) % 8
        _, time_base, elen = struct.unpack_from("<QQI", raw, pos)
        pos += 20
        if elen < 1 or raw[pos + elen - 1] != 0:
            return None
        encoding = bytes(mv[pos:pos + elen - 1]).decode("ascii")
        pos += elen
        big = raw[pos]
        pos += 1
        pos += (-(pos - 4)) % 4
        (count,) = struct.unpack_from("<I", raw, pos)
        pos += 4
        if big > 1 or not 0 <= n - (pos + count) <= 7:
            return None
        return width, height, time_base, encoding, bool(big), mv[pos:pos + count]
    except (struct.error, IndexError, UnicodeDecodeError):
        return None


#: Events of consecutive dvs_msgs/EventArray messages decoded by one kernel call.
DVS_BATCH_EVENTS = 1 << 16
#: Bytes of consecutive EVT3 packets decoded by one kernel call (their state carries over).
PACKET_BATCH_BYTES = 1 << 20


# --------------------------------------------------------------------------- the reader
class BagEventStream(EventStream):
    """Events of one topic of a ROS 1 / ROS 2 bag (see the module docstring).

    Parameters
    ----------
    path:
        ``.bag`` file, ROS 2 bag folder, or a bare ``.db3`` / ``.mcap`` file.
    topic:
        The event topic; by default the one topic of type dvs_msgs/EventArray or
        event_camera_msgs/EventPacket.
    chunk_size:
        Events per chunk.
    geometry, width, height:
        Sensor size, overriding the messages' ``width``/``height`` (needed when those are 0).
    on_unsorted:
        ``"error"`` (default) or ``"drop"`` (drop events older than the newest kept one).
    fast:
        dvs_msgs/EventArray only: decode the bytes with numba (default) or, with ``False``,
        through rosbags' per-event objects.
    """

    def __init__(self, path: str | os.PathLike[str], *, topic: str | None = None,
                 chunk_size: int = DEFAULT_CHUNK_SIZE, geometry: SensorGeometry | None = None,
                 width: int | None = None, height: int | None = None,
                 on_unsorted: str = "error", fast: bool = True) -> None:
        super().__init__(path, chunk_size=chunk_size)
        self._forced_geometry = geometry_from_options(geometry, width, height)
        self._on_unsorted = on_unsorted
        self._drop = check_on_unsorted(on_unsorted)
        self.fast = bool(fast)
        bag = _Bag(path)
        try:
            bag.check_topic_ids()
            self._topics = bag.topics()
            conns = bag.find(topic, EVENT_TYPES, "event")
            self.topic = conns[0].topic
            self.msgtype = conns[0].msgtype
            self.ros_version = bag.ros_version
            self.format_name = bag.format_name
            self._encoding: str | None = None
            self._geometry = self._forced_geometry or self._first_geometry(bag, conns)
        except BaseException:
            bag.close()
            raise
        # kept open for the first pass (opening a ROS 2 folder parses its YAML again)
        self._bag: _Bag | None = bag
        self._finalizer = weakref.finalize(self, bag.close)
        self.packet_decoder = None

    def close(self) -> None:
        if self._bag is not None:
            self._finalizer()
            self._bag = None

    def _first_geometry(self, bag: _Bag, conns: list[Any]) -> SensorGeometry:
        for index, (_, _, raw) in enumerate(bag.messages(conns)):
            try:
                if self.msgtype == DVS_EVENT_ARRAY:
                    width, height = _dvs_geometry(raw, self.ros_version)
                else:
                    fields = packet_fields(raw, self.ros_version)
                    if fields is None:
                        msg = self._deserialize(raw, index)
                        fields = (int(msg.width), int(msg.height), 0, str(msg.encoding))
                    width, height, _, self._encoding = fields[:4]
            except EvslipError:
                raise
            except Exception as exc:  # noqa: BLE001
                raise EventFormatError(f"corrupt {self.msgtype} message: {exc}", path=self.path,
                                       message_index=index) from None
            if not (0 < width <= MAX_SENSOR_SIZE and 0 < height <= MAX_SENSOR_SIZE):
                raise EventFormatError(
                    f"the messages give the sensor size {width}x{height}; pass geometry= (or "
                    "width=, height=) to read them", path=self.path, message_index=index)
            return SensorGeometry(width, height)
        raise EventFormatError(f"no events: topic {self.topic!r} has no messages",
                               path=self.path)

    @property
    def geometry(self) -> SensorGeometry:
        return self._geometry

    @property
    def metadata(self) -> dict[str, Any]:
        md = super().metadata
        md.update(topic=self.topic, topics=[dict(t) for t in self._topics], msgtype=self.msgtype)
        if self._encoding is not None:
            md["encoding"] = self._encoding
        return md

    def _deserialize(self, raw: bytes, index: int) -> Any:
        store = typestore(self.ros_version)
        try:
            if self.ros_version == 1:
                return store.deserialize_ros1(raw, self.msgtype)
            return store.deserialize_cdr(raw, self.msgtype)
        except Exception as exc:  # noqa: BLE001 - SerdeError, struct.error, IndexError...
            raise EventFormatError(f"corrupt {self.msgtype} message: {type(exc).__name__}: {exc}",
                                   path=self.path, message_index=index) from None

    def _chunks(self) -> Iterator[np.ndarray]:
        if self.msgtype == DVS_EVENT_ARRAY and self.fast:
            chunks = self._dvs_fast_chunks()
        elif self.msgtype == EVENT_PACKET:
            chunks = self._packet_chunks()
        else:
            chunks = rechunk(self._messages_events(), self.chunk_size)
        return self._at_least_one(chunks)

    def _at_least_one(self, chunks: Iterator[np.ndarray]) -> Iterator[np.ndarray]:
        """A topic without events is an error, as an empty file is for every reader (it would
        be 0 events, and ``convert`` would write a file no reader takes)."""
        n = 0
        for chunk in chunks:
            n += chunk.shape[0]
            yield chunk
        if n == 0:
            count = next((d["count"] for d in self._topics if d["name"] == self.topic), 0)
            extra = ""
            dec = self.packet_decoder
            if dec is not None and (dec.triggers or dec.skipped_before_time):
                extra = (f"; its packets hold {dec.triggers} trigger(s) and "
                         f"{dec.skipped_before_time} event(s) before the first time")
            raise EventFormatError(f"no events: topic {self.topic!r} has {count} message(s) "
                                   f"and no event in them{extra}", path=self.path)

    def _open_messages(self) -> tuple[_Bag, bool, Iterator[tuple[Any, int, bytes]]]:
        # the bag opened by __init__ serves the first pass only: two passes running at
        # once must not share one file position
        bag, self._bag = (self._bag or _Bag(self.path)), None
        own = True
        try:
            conns = bag.find(self.topic, EVENT_TYPES, "event")
        except BaseException:
            if own:
                bag.close()
            raise
        return bag, own, bag.messages(conns)

    def _messages_events(self) -> Iterator[np.ndarray]:
        bag, own, messages = self._open_messages()
        try:
            state = K.new_state()
            for index, (_, _, raw) in enumerate(messages):
                ev = self._dvs_objects(raw, index, state)
                if ev.shape[0]:
                    yield ev
        finally:
            messages.close()
            if own:
                bag.close()

    # ---- dvs_msgs/EventArray, fast path: numba over the serialized bytes
    def _dvs_layout(self, raw: bytes, index: int) -> tuple[int, int] | None:
        """``(first_event_offset, count)`` of a message, checked against its size, or
        ``None`` for big-endian CDR."""
        n_bytes = len(raw)
        cdr = self.ros_version == 2
        try:
            mv = memoryview(raw)
            lay = _cdr_events_layout(mv, n_bytes) if cdr else _ros1_events_layout(mv, n_bytes)
        except (ValueError, struct.error) as exc:
            raise EventFormatError(f"corrupt dvs_msgs/EventArray: {exc}", path=self.path,
                                   message_index=index) from None
        if lay is None:
            return None
        _, _, count, pos = lay
        need = dvs_event_bytes(count, cdr)
        slack = n_bytes - pos - need
        if slack < 0 or slack > (7 if cdr else 0):
            raise EventFormatError(
                f"corrupt dvs_msgs/EventArray: {count} events need {need} bytes after the "
                f"header, the message has {n_bytes - pos}", path=self.path, message_index=index)
        return pos, count

    def _dvs_fast_chunks(self) -> Iterator[np.ndarray]:
        """Decode straight into chunk buffers of ``chunk_size`` events (no re-cutting copy).

        The events of consecutive messages are joined into batches of about
        :data:`DVS_BATCH_EVENTS` events in one layout, decoded by one kernel call: with 1 ms
        messages of a few hundred events, one call per message would cost more than the
        decoding. The join copies the event bytes once.
        """
        bag, own, messages = self._open_messages()
        g = self._geometry
        size = self.chunk_size
        state = K.new_state()
        cdr = int(self.ros_version == 2)
        raws: list[bytes] = []
        starts: list[int] = []
        counts: list[int] = []
        indices: list[int] = []
        events = 0
        chunk = np.empty(size, dtype=EVENT_DTYPE)
        cols = (chunk["t"], chunk["x"], chunk["y"], chunk["p"])
        filled = 0

        def decode_batch() -> Iterator[np.ndarray]:
            nonlocal chunk, cols, filled, raws, starts, counts, indices, events
            if not raws:
                return
            # one array of uniform events: ROS 1 events are packed already; a CDR message's
            # first event is re-padded to the 16-byte layout of the others
            pieces: list[Any] = []
            for raw, pos, count in zip(raws, starts, counts, strict=True):
                mv = memoryview(raw)
                if not cdr:
                    pieces.append(mv[pos:pos + 13 * count])
                    continue
                pieces += [mv[pos:pos + 4], b"\0\0", mv[pos + 4:pos + 13], b"\0"]
                if count > 1:
                    pieces += [mv[pos + 14:pos + 14 + 16 * (count - 1) - 1], b"\0"]
            view = np.frombuffer(b"".join(pieces), dtype=_CDR_EVENT if cdr else _ROS1_EVENT)
            xy, sec_nsec, pol = view["xy"], view["sec_nsec"], view["p"]
            first = np.cumsum([0, *counts[:-1]])
            k, total = 0, view.shape[0]
            while k < total:
                stop = min(total, k + size - filled)
                k, filled, err, err_i = K.dvs_events_decode(
                    xy, sec_nsec, pol, cdr, k, stop, *cols, filled, g.width, g.height,
                    self._drop, state)
                if err:
                    m = int(np.searchsorted(first, err_i, side="right")) - 1
                    raise self._event_error(err, err_i - int(first[m]), indices[m])
                if filled == size:
                    yield chunk
                    chunk = np.empty(size, dtype=EVENT_DTYPE)
                    cols = (chunk["t"], chunk["x"], chunk["y"], chunk["p"])
                    filled = 0
            raws, starts, counts, indices = [], [], [], []
            events = 0

        try:
            for index, (_, _, raw) in enumerate(messages):
                lay = self._dvs_layout(raw, index)
                if lay is None:  # big-endian CDR: rare enough for the object path
                    yield from decode_batch()
                    ev = self._dvs_objects(raw, index, state)  # ordered and checked
                    k = 0
                    while k < ev.shape[0]:
                        take = min(size - filled, ev.shape[0] - k)
                        chunk[filled:filled + take] = ev[k:k + take]
                        filled += take
                        k += take
                        if filled == size:
                            yield chunk
                            chunk = np.empty(size, dtype=EVENT_DTYPE)
                            cols = (chunk["t"], chunk["x"], chunk["y"], chunk["p"])
                            filled = 0
                    continue
                pos, count = lay
                if count == 0:
                    continue
                raws.append(raw)
                starts.append(pos)
                counts.append(count)
                indices.append(index)
                events += count
                if events >= DVS_BATCH_EVENTS:
                    yield from decode_batch()
            yield from decode_batch()
            if filled:
                yield chunk[:filled]
        finally:
            messages.close()  # finish the storage's cursor before any close of the bag
            if own:
                bag.close()

    def _event_error(self, err: int, k: int, index: int, *_: Any) -> EventFormatError:
        reason = {
            K.ERR_UNSORTED: "timestamps are not sorted (open with on_unsorted='drop' to drop "
                            "events older than the newest one kept; CLI: --on-unsorted drop)",
            K.ERR_OUTSIDE: f"an event is outside the {self._geometry} sensor",
            K.ERR_BAD_FIELD: "an event has nanoseconds >= 1e9 or a polarity byte other than 0/1",
        }.get(err, "corrupt event")
        return EventFormatError(f"event {k} of the message: {reason}", path=self.path,
                                message_index=index)

    # ---- dvs_msgs/EventArray, object path: rosbags' deserializer (the baseline)
    def _dvs_objects(self, raw: bytes, index: int, state: np.ndarray) -> np.ndarray:
        msg = self._deserialize(raw, index)
        evs = msg.events
        n = len(evs)
        out = np.empty(n, dtype=EVENT_DTYPE)
        sec = np.fromiter((e.ts.sec for e in evs), dtype=np.int64, count=n)
        nsec = np.fromiter((e.ts.nanosec for e in evs), dtype=np.int64, count=n)
        pol = np.fromiter((int(e.polarity) for e in evs), dtype=np.int64, count=n)
        out["x"] = np.fromiter((e.x for e in evs), dtype=np.uint16, count=n)
        out["y"] = np.fromiter((e.y for e in evs), dtype=np.uint16, count=n)
        out["t"] = sec * 1_000_000 + (nsec + 500) // 1000  # rounded, as the fast path
        out["p"] = pol
        bad = np.flatnonzero((nsec >= 1_000_000_000) | (pol > 1))
        if bad.size:
            raise self._event_error(K.ERR_BAD_FIELD, int(bad[0]), index)
        return self._guard(out, index, state)

    def _guard(self, ev: np.ndarray, index: int, state: np.ndarray) -> np.ndarray:
        """Order and bounds policy of the kernels, for events built in Python."""
        ev, err, k = order_and_bounds(ev, self._geometry, self._drop, state)
        if err:
            raise self._event_error(err, k, index)
        return ev

    # ---- event_camera_msgs/EventPacket
    def _packet(self, raw: bytes, index: int) -> tuple[int, str, bool, Any]:
        """``(time_base, encoding, is_bigendian, events bytes)`` of one message."""
        fields = packet_fields(raw, self.ros_version)
        if fields is not None:
            return fields[2], fields[3], fields[4], fields[5]
        msg = self._deserialize(raw, index)  # odd layouts, big-endian CDR, corrupt bytes
        data = msg.events
        data = data if isinstance(data, np.ndarray) else np.frombuffer(bytes(data), np.uint8)
        return int(msg.time_base), str(msg.encoding), bool(msg.is_bigendian), data

    def _packet_chunks(self) -> Iterator[np.ndarray]:
        """Decode the packets straight into chunks. EVT3 packets are concatenated into
        batches of about :data:`PACKET_BATCH_BYTES` per kernel call (EVT3 ignores the packet
        boundaries and ``time_base``); the libcaer encodings restart their time in each packet
        and are decoded packet by packet."""
        bag, own, messages = self._open_messages()
        filler: ChunkFiller | None = None
        batch: list[Any] = []
        starts: list[int] = []
        batch_bytes, first = 0, 0

        def flush_batch() -> list[np.ndarray]:
            nonlocal batch, starts, batch_bytes
            if not batch:
                return []
            data = batch[0] if len(batch) == 1 else b"".join(batch)
            done = filler.feed(data, message_index=first,
                               starts=np.asarray(starts, dtype=np.int64))
            batch, starts, batch_bytes = [], [], 0
            return done

        try:
            decoder = None
            for index, (_, _, raw) in enumerate(messages):
                time_base, encoding, big, data = self._packet(raw, index)
                if decoder is None:
                    decoder = make_decoder(encoding, self._geometry,
                                           on_unsorted=self._on_unsorted, path=self.path)
                    filler = ChunkFiller(decoder, self.chunk_size)
                    self._encoding = encoding
                    self.packet_decoder = decoder
                elif encoding != decoder.encoding:
                    raise EventFormatError(f"the encoding changes from {decoder.encoding!r} to "
                                           f"{encoding!r}", path=self.path, message_index=index)
                if big:
                    raise EventFormatError("big-endian event packets are not supported",
                                           path=self.path, message_index=index)
                if decoder.resets_time_per_packet:
                    yield from filler.feed(data, time_base_ns=time_base, message_index=index)
                    continue
                nbytes = len(data)
                if nbytes % decoder.word_size:
                    decoder._as_words(data, None, index)  # raises: truncated, with its index
                if not batch:
                    first = index
                starts.append(batch_bytes // decoder.word_size)
                batch.append(data)
                batch_bytes += nbytes
                if batch_bytes >= PACKET_BATCH_BYTES:
                    yield from flush_batch()
            if filler is not None:
                yield from flush_batch()
                last = filler.flush()
                if last is not None:
                    yield last
        finally:
            messages.close()
            if own:
                bag.close()


def open_bag(path: str | os.PathLike[str], *, topic: str | None = None,
             chunk_size: int = DEFAULT_CHUNK_SIZE, **options: Any) -> BagEventStream:
    """Open the event topic of a ROS 1 / ROS 2 bag as an :class:`~evslip.io.stream.EventStream`.

    Parameters
    ----------
    path:
        ``.bag``, ROS 2 bag folder (sqlite3 or MCAP), or a bare ``.db3`` / ``.mcap`` file.
    topic:
        Event topic; found by message type when not given.
    chunk_size:
        Events per chunk.
    **options:
        ``geometry`` / ``width`` + ``height``, ``on_unsorted`` ("error" or "drop"), ``fast``
        (see :class:`BagEventStream`).

    Raises
    ------
    EventFormatError
        Unreadable or corrupt bag, missing or wrong topic (the message lists the topics),
        corrupt message (with its index), unsorted events, events outside the sensor.

    Examples
    --------
    >>> with open_bag("recording.bag", topic="/dvs/events") as stream:  # doctest: +SKIP
    ...     for chunk in stream:
    ...         ...
    """
    return BagEventStream(path, topic=topic, chunk_size=chunk_size, **options)


def read_wrench(path: str | os.PathLike[str], topic: str | None = None) -> np.ndarray:
    """The geometry_msgs/WrenchStamped topic of a bag as a :data:`WRENCH_DTYPE` array.

    ``t`` is the header stamp in microseconds (the bag time when the stamp is zero). Samples
    are returned in bag order.

    Raises
    ------
    EventFormatError
        No (or an ambiguous) wrench topic, a corrupt message or bag.
    """
    bag = _Bag(path)
    try:
        bag.check_topic_ids()
        conns = bag.find(topic, (WRENCH_STAMPED,), "WrenchStamped")
        store = typestore(bag.ros_version)
        rows = []
        for index, (_, stamp_ns, raw) in enumerate(bag.messages(conns)):
            try:
                m = (store.deserialize_ros1(raw, WRENCH_STAMPED) if bag.ros_version == 1
                     else store.deserialize_cdr(raw, WRENCH_STAMPED))
                s = m.header.stamp
                t_us = stamp_us(s.sec, s.nanosec)
                if t_us == 0:
                    t_us = (int(stamp_ns) + 500) // 1000
                f, q = m.wrench.force, m.wrench.torque
                rows.append((t_us, f.x, f.y, f.z, q.x, q.y, q.z))
            except Exception as exc:  # noqa: BLE001
                raise EventFormatError(f"corrupt WrenchStamped message: {exc}", path=bag.path,
                                       message_index=index) from None
        return np.array(rows, dtype=WRENCH_DTYPE) if rows else np.zeros(0, WRENCH_DTYPE)
    finally:
        bag.close()


__all__ = [
    "DVS_EVENT_ARRAY",
    "EVENT_PACKET",
    "EVENT_TYPES",
    "WRENCH_DTYPE",
    "WRENCH_STAMPED",
    "BagEventStream",
    "list_topics",
    "open_bag",
    "packet_fields",
    "read_wrench",
    "stamp_us",
    "typestore",
]
