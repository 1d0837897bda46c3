"""Write events as ROS 1 / ROS 2 bags of ``dvs_msgs/EventArray`` (rpg_dvs_ros), via rosbags.

The messages are serialized with numpy, the exact inverse of the fast reader (ROS 1: packed
13-byte events; ROS 2: little-endian CDR with its alignment padding), and checked against
rosbags' own serializer in the tests. ROS 1 connections carry the full message definition and
its md5sum (``5e8beee5a6c107e504c2e78903c224b8``), so Debian's ``rosbag`` reads the bag without
``dvs_msgs`` installed. An optional ``geometry_msgs/WrenchStamped`` topic is interleaved in time
order.

Messages are cut like a DVS driver publishing at a fixed rate: one message per period of
``message_period_us`` (default 1000 us) on the grid of multiples of the period, holding the
events of that period, with ``events_per_message`` as an upper bound (a busier period is cut into
several messages). Periods without events give no message. Stamps follow rpg_dvs_ros's
davis_ros_driver: ``header.stamp`` is the time of the message's first event; the bag (receive)
time is when the driver would publish it, the end of its period (or its last event's time for
a message cut by the count bound, or in count-only mode), so ``rosbag play`` never delivers an
event before it happened.
"""

from __future__ import annotations

import os
from collections.abc import Iterable, Iterator
from pathlib import Path
from typing import Any

import numpy as np

from evslip.core import SensorGeometry
from evslip.errors import ConfigError
from evslip.io.atomic import Output, is_full
from evslip.io.common import checked_chunks
from evslip.io.rosbag import DVS_EVENT_ARRAY, WRENCH_STAMPED, typestore

#: Default upper bound of events per EventArray message.
DEFAULT_EVENTS_PER_MESSAGE = 10_000
#: Default period of the messages (us): 1 kHz, so an online slip detector with 500 us windows
#: fed by ``rosbag play`` gets every event within 1 ms of its time.
DEFAULT_MESSAGE_PERIOD_US = 1000

_ROS1_EVENT = np.dtype({"names": ["x", "y", "sec", "nsec", "p"],
                        "formats": ["<u2", "<u2", "<u4", "<u4", "u1"],
                        "offsets": [0, 2, 4, 8, 12], "itemsize": 13})
# CDR event that starts 2 bytes off 4-byte alignment (every event but the first): the Time
# is padded to offset 6, and one byte after the polarity realigns the next uint16.
_CDR_EVENT = np.dtype({"names": ["x", "y", "sec", "nsec", "p"],
                       "formats": ["<u2", "<u2", "<i4", "<u4", "u1"],
                       "offsets": [0, 2, 6, 10, 14], "itemsize": 16})


#: Times (us) a bag can hold: ROS 1 stamps are unsigned 32-bit seconds, ROS 2 stamps signed
#: 32-bit seconds (0 .. 2**32 s, about 136 years from 1970; -2**31 .. 2**31 s, 1901 to 2038).
TIME_RANGE_US = {1: (0, (1 << 32) * 1_000_000 - 1),
                 2: (-(1 << 31) * 1_000_000, (1 << 31) * 1_000_000 - 1)}


def check_bag_time(t_us: int, ros_version: int, what: str = "t") -> None:
    """Refuse (:class:`ConfigError`) a time a ROS ``ros_version`` bag cannot hold."""
    lo, hi = TIME_RANGE_US[ros_version]
    if lo <= t_us <= hi:
        return
    if ros_version == 1 and t_us < 0:
        # ROS 1 times are unsigned (ROS 2 stores signed seconds)
        raise ConfigError(f"a ROS 1 bag cannot hold negative times ({what} = {t_us} us); shift "
                          "the events or write a ROS 2 bag, .h5, .npy or text")
    kind = "unsigned" if ros_version == 1 else "signed"
    ros1_fits = ros_version == 2 and 0 <= t_us <= TIME_RANGE_US[1][1]
    raise ConfigError(f"a ROS {ros_version} bag cannot hold {what} = {t_us} us "
                      f"({t_us / 1e6:.6f} s): its stamps are {kind} 32-bit seconds, "
                      f"{lo // 1_000_000} to {hi // 1_000_000}.999999 s; shift the events or "
                      f"write {'a ROS 1 bag, ' if ros1_fits else ''}.h5, .npy or text")


def _split_time(t_us: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    sec = np.floor_divide(t_us, 1_000_000)
    nsec = (t_us - sec * 1_000_000) * 1000
    return sec, nsec


def serialize_event_array(events: np.ndarray, geometry: SensorGeometry, *, ros_version: int,
                          frame_id: str = "camera", seq: int = 0,
                          stamp_us: int | None = None) -> tuple[bytes, int]:
    """Serialize one dvs_msgs/EventArray; returns ``(bytes, stamp_ns)``.

    The header stamp is ``stamp_us``, by default the first event's time (rpg_dvs_ros's
    convention; 0 for an empty message).
    """
    n = events.shape[0]
    if ros_version not in TIME_RANGE_US:
        raise ConfigError(f"ros_version must be 1 or 2, got {ros_version!r}")
    if stamp_us is None:
        stamp_us = int(events["t"][0]) if n else 0
    # sorted events: the first and the last bound the message's times (a cast would wrap)
    if n:
        check_bag_time(int(events["t"][0]), ros_version)
        check_bag_time(int(events["t"][-1]), ros_version)
    check_bag_time(int(stamp_us), ros_version, "the header stamp")
    s_sec, s_nsec = divmod(stamp_us, 1_000_000)
    s_nsec *= 1000
    sec, nsec = _split_time(events["t"])
    fid = frame_id.encode()
    if ros_version == 1:
        head = (np.array([seq, s_sec, s_nsec, len(fid)], "<u4").tobytes() + fid
                + np.array([geometry.height, geometry.width, n], "<u4").tobytes())
        body = np.empty(n, dtype=_ROS1_EVENT)
        body["x"], body["y"], body["sec"], body["nsec"] = (events["x"], events["y"], sec, nsec)
        body["p"] = events["p"]
        return head + body.tobytes(), stamp_us * 1000
    head = b"\x00\x01\x00\x00" + np.array([s_sec], "<i4").tobytes()
    head += np.array([s_nsec, len(fid) + 1], "<u4").tobytes() + fid + b"\x00"
    head += b"\x00" * ((-(len(head) - 4)) % 4)
    head += np.array([geometry.height, geometry.width, n], "<u4").tobytes()
    if n == 0:
        return head, stamp_us * 1000
    first = np.zeros(1, dtype=_ROS1_EVENT)  # the first event starts aligned: packed layout
    first["x"], first["y"], first["sec"], first["nsec"] = (events["x"][:1], events["y"][:1],
                                                           sec[:1], nsec[:1])
    first["p"] = events["p"][:1]
    if n == 1:
        return head + first.tobytes(), stamp_us * 1000
    rest = np.zeros(n - 1, dtype=_CDR_EVENT)
    rest["x"], rest["y"], rest["sec"], rest["nsec"] = (events["x"][1:], events["y"][1:],
                                                       sec[1:], nsec[1:])
    rest["p"] = events["p"][1:]
    return head + first.tobytes() + b"\x00" + rest.tobytes()[:-1], stamp_us * 1000


def _serialize_wrench(row: np.void, ros_version: int, frame_id: str, seq: int) -> bytes:
    store = typestore(ros_version)
    Header = store.types["std_msgs/msg/Header"]
    Time = store.types["builtin_interfaces/msg/Time"]
    Vector3 = store.types["geometry_msgs/msg/Vector3"]
    Wrench = store.types["geometry_msgs/msg/Wrench"]
    Stamped = store.types[WRENCH_STAMPED]
    check_bag_time(int(row["t"]), ros_version, "the wrench time")
    sec, usec = divmod(int(row["t"]), 1_000_000)
    stamp = Time(sec=sec, nanosec=usec * 1000)
    header = Header(seq=seq, stamp=stamp, frame_id=frame_id) if ros_version == 1 else \
        Header(stamp=stamp, frame_id=frame_id)
    msg = Stamped(header=header, wrench=Wrench(
        force=Vector3(x=float(row["fx"]), y=float(row["fy"]), z=float(row["fz"])),
        torque=Vector3(x=float(row["tx"]), y=float(row["ty"]), z=float(row["tz"]))))
    if ros_version == 1:
        return bytes(store.serialize_ros1(msg, WRENCH_STAMPED))
    return bytes(store.serialize_cdr(msg, WRENCH_STAMPED))


def _join(parts: list[np.ndarray]) -> np.ndarray:
    return parts[0] if len(parts) == 1 else np.concatenate(parts)


def message_slices(chunks: Iterable[np.ndarray], per_message: int,
                   period_us: int | None) -> Iterator[tuple[np.ndarray, int]]:
    """Cut a sorted event stream into messages; yields ``(events, publish_time_us)``.

    ``period_us=None``: messages of ``per_message`` events, published at their last event.
    Else one message per non-empty period ``[k * period_us, (k + 1) * period_us)``, published
    at the period's end; a period of more than ``per_message`` events is cut, its full parts
    published at their last event. The result does not depend on how the input is chunked.
    """
    pending: list[np.ndarray] = []
    have = 0
    key: int | None = None  # period index of the pending events
    for chunk in chunks:
        if period_us is None:
            segments = [(None, chunk)]
        else:
            keys = np.floor_divide(chunk["t"], period_us)
            cuts = np.flatnonzero(keys[1:] != keys[:-1]) + 1
            bounds = [0, *cuts.tolist(), chunk.shape[0]]
            segments = [(int(keys[a]), chunk[a:b])
                        for a, b in zip(bounds[:-1], bounds[1:], strict=True)]
        for seg_key, seg in segments:
            if seg_key != key and have:
                yield _join(pending), (key + 1) * period_us
                pending, have = [], 0
            key = seg_key
            while seg.shape[0]:
                take = min(per_message - have, seg.shape[0])
                pending.append(seg[:take])
                have += take
                seg = seg[take:]
                if have == per_message:
                    full = _join(pending)
                    pending, have = [], 0
                    if period_us is None or seg.shape[0]:
                        yield full, int(full["t"][-1])
                    else:  # it may be the period's last part: wait for the next event
                        pending, have = [full], per_message
                        break
    if have:
        last = _join(pending)
        yield last, (int(last["t"][-1]) if key is None else (key + 1) * period_us)


def write_bag(path: str | os.PathLike[str], chunks: Iterable[np.ndarray] | np.ndarray,
              geometry: SensorGeometry, *, ros_version: int = 1, topic: str = "/dvs/events",
              frame_id: str = "camera", events_per_message: int = DEFAULT_EVENTS_PER_MESSAGE,
              message_period_us: int | None = DEFAULT_MESSAGE_PERIOD_US,
              wrench: np.ndarray | None = None, wrench_topic: str = "/ft",
              storage: str = "sqlite3", overwrite: bool = False) -> None:
    """Write events as a bag of dvs_msgs/EventArray messages (streaming).

    Parameters
    ----------
    path:
        ``.bag`` file (ROS 1) or a folder to create (ROS 2).
    chunks:
        Event arrays (:data:`evslip.core.EVENT_DTYPE`), globally sorted by ``t``, or one array.
    geometry:
        Sensor size, written in every message's ``width``/``height``.
    ros_version:
        1 or 2.
    topic, frame_id:
        Topic name and header ``frame_id`` of the event messages.
    events_per_message:
        Upper bound of events per message (with ``message_period_us=None``: events per
        message, the last one may hold fewer).
    message_period_us:
        Publishing period (default 1000 us): one message per non-empty period of the grid
        ``[k * period, (k + 1) * period)`` (``t`` in us), as a driver streaming at
        ``1e6 / period`` Hz; no message for a period without events. ``header.stamp`` is the
        message's first event (rpg_dvs_ros); the bag time is the period's end (its last
        event for a message cut by ``events_per_message``). ``None``: cut by count only,
        bag time = the last event.
    wrench, wrench_topic:
        Optional force/torque samples (fields ``t, fx, fy, fz, tx, ty, tz`` as returned by
        :func:`evslip.io.rosbag.read_wrench`) written as geometry_msgs/WrenchStamped.
    storage:
        ROS 2 storage, ``"sqlite3"`` or ``"mcap"``.
    overwrite:
        Replace an existing bag (a ROS 2 folder only if it holds a ``metadata.yaml``).

    Raises
    ------
    ConfigError
        Bad parameters, an existing target, or events breaking the invariants.
    """
    from rosbags.rosbag1 import Writer as Writer1
    from rosbags.rosbag2 import StoragePlugin
    from rosbags.rosbag2 import Writer as Writer2

    target = Path(os.fspath(path))
    if ros_version not in (1, 2):
        raise ConfigError(f"ros_version must be 1 or 2, got {ros_version!r}")
    if storage not in ("sqlite3", "mcap"):
        raise ConfigError(f"storage must be 'sqlite3' or 'mcap', got {storage!r}")
    if not isinstance(geometry, SensorGeometry):
        raise ConfigError("write_bag needs geometry=SensorGeometry(width, height)")
    if not isinstance(events_per_message, (int, np.integer)) or events_per_message <= 0:
        raise ConfigError(f"events_per_message must be a positive integer, got "
                          f"{events_per_message!r}")
    if message_period_us is not None and (
            not isinstance(message_period_us, (int, np.integer)) or message_period_us <= 0):
        raise ConfigError(f"message_period_us must be a positive integer (us) or None, got "
                          f"{message_period_us!r}")
    if os.path.lexists(target) and not target.is_symlink():  # (a link: Output says so)
        if not overwrite:
            raise ConfigError(f"{target} exists already (pass overwrite=True to replace it)")
        if target.is_dir() and not (target / "metadata.yaml").exists():
            raise ConfigError(f"{target} is a folder but not a ROS 2 bag; not replacing it")
    if wrench is not None:
        missing = [f for f in ("t", "fx", "fy", "fz", "tx", "ty", "tz")
                   if wrench.dtype.names is None or f not in wrench.dtype.names]
        if missing:
            raise ConfigError(f"wrench lacks the field(s) {', '.join(missing)}")
        wrench = wrench[np.argsort(wrench["t"], kind="stable")]
    if isinstance(chunks, np.ndarray):
        chunks = [chunks]

    # Written in a private folder and renamed over the target once complete (the old bag
    # stays until then); a symbolic link, a device or a FIFO is refused (evslip.io.atomic).
    out = Output(target, kind="file" if ros_version == 1 else "any")
    try:
        store = typestore(ros_version)
        if ros_version == 1:
            writer: Any = Writer1(Path(out.path))
        else:
            plugin = StoragePlugin.MCAP if storage == "mcap" else StoragePlugin.SQLITE3
            writer = Writer2(Path(out.path), version=8, storage_plugin=plugin)
        slices = message_slices(checked_chunks(chunks, geometry, str(target), caller="write_bag"),
                                int(events_per_message),
                                None if message_period_us is None else int(message_period_us))
        _write_all(writer, store, slices, geometry, ros_version, topic, frame_id, wrench,
                   wrench_topic)
    except BaseException as exc:
        # never leave a half-written bag behind that looks complete
        out.discard()
        if is_full(exc):
            raise out.error(exc) from None
        raise
    out.commit()


def _write_all(writer: Any, store: Any, slices: Iterable[tuple[np.ndarray, int]],
               geometry: SensorGeometry, ros_version: int, topic: str, frame_id: str,
               wrench: np.ndarray | None, wrench_topic: str) -> None:
    with writer:
        conn = writer.add_connection(topic, DVS_EVENT_ARRAY, typestore=store)
        wconn = (writer.add_connection(wrench_topic, WRENCH_STAMPED, typestore=store)
                 if wrench is not None else None)
        wi = 0
        hi = TIME_RANGE_US[ros_version][1]
        for seq, (events, publish_us) in enumerate(slices):
            raw, _ = serialize_event_array(events, geometry, ros_version=ros_version,
                                           frame_id=frame_id, seq=seq)
            if publish_us > hi:  # the period ends past the last time a bag holds: its last
                publish_us = int(events["t"][-1])  # event's time (checked), never earlier
            stamp_ns = publish_us * 1000
            if wconn is not None:
                while wi < wrench.shape[0] and int(wrench["t"][wi]) * 1000 <= stamp_ns:
                    writer.write(wconn, int(wrench["t"][wi]) * 1000,
                                 _serialize_wrench(wrench[wi], ros_version, frame_id, wi))
                    wi += 1
            writer.write(conn, stamp_ns, raw)
        if wconn is not None:
            while wi < wrench.shape[0]:
                writer.write(wconn, int(wrench["t"][wi]) * 1000,
                             _serialize_wrench(wrench[wi], ros_version, frame_id, wi))
                wi += 1


__all__ = ["DEFAULT_EVENTS_PER_MESSAGE", "DEFAULT_MESSAGE_PERIOD_US", "TIME_RANGE_US",
           "check_bag_time", "message_slices", "serialize_event_array", "write_bag"]
