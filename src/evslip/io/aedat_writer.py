"""AEDAT 4.0 writer (iniVation DV): polarity events, streaming, uncompressed.

File layout (DV file format 4.0, the flatbuffers schemas ``IOHeader.fbs``, ``Events.fbs`` and
``FileDataTable.fbs`` of dv-processing)::

    #!AER-DAT4.0\\r\\n
    uint32 header length, IOHE flatbuffer  {compression: int32 = NONE,
                                            dataTablePosition: int64,  (patched at the end)
                                            infoNode: string}          (the DV XML of stream 0)
    packets: uint32 stream id (0), uint32 size, size-prefixed EVTS flatbuffer
             {elements: [struct Event {t: int64; x: int16; y: int16; on: bool}]} (16 B/event)
    at dataTablePosition: size-prefixed FTAB flatbuffer, one FileDataDefinition per packet
             {ByteOffset (of the packet's data), PacketInfo {StreamID, Size}, NumElements,
              TimestampStart, TimestampEnd}

Why uncompressed: an AEDAT4 file declares one compression for all its packets, and NONE is
valid for every reader (dv-processing, the ``aedat`` decoder, DV). LZ4 or zstd would need a
Python compressor as a new dependency of writing (no reader of evslip uses one: the ``aedat``
decoder decompresses in Rust), for files that are about 2x smaller; convert with DV or
dv-processing to compress.

Memory: one packet of ``events_per_packet`` events (16 bytes each) plus one 48-byte table
entry per packet (the table must be written at the end, after the last packet).
"""

from __future__ import annotations

import os
import struct
from collections.abc import Iterable
from xml.sax.saxutils import escape

import numpy as np

from evslip.core import SensorGeometry
from evslip.errors import ConfigError
from evslip.io.common import commit_part, open_part, rechunk, remove_part

MAGIC = b"#!AER-DAT4.0\r\n"
#: Events per packet by default: 160 KiB packets, as many events as a ROS message of
#: :mod:`evslip.io.rosbag_writer` (DV's recorder writes the camera's packets, typically a few
#: thousand events, so readers are used to packets of this order).
DEFAULT_EVENTS_PER_PACKET = 10_000
#: x and y are int16 in the file: the largest sensor side a reader can take.
MAX_SIDE = 32767
#: Stream id of the single event stream.
STREAM_ID = 0
_EVENT = np.dtype({"names": ["t", "x", "y", "on"], "formats": ["<i8", "<i2", "<i2", "u1"],
                   "offsets": [0, 8, 10, 12], "itemsize": 16})
# IOHE flatbuffer (not size-prefixed): root uoffset, "IOHE", vtable at 8 (10 bytes + 2 pad),
# table at 20 (soffset; int64 dataTablePosition at 24, 8-aligned; int32 compression at 32;
# uoffset of the string at 36), string at 40.
_HEADER_TABLE = 20
_HEADER_FDP_AT = 24  # position of dataTablePosition in the header flatbuffer


def _description(geometry: SensorGeometry, source: str) -> bytes:
    """The DV XML of the one event stream (what dv-processing's writer puts in infoNode)."""
    return (
        '<dv version="2.0">\n'
        '    <node name="outInfo" path="/outInfo/">\n'
        '        <node name="0" path="/outInfo/0/">\n'
        '            <attr key="compression" type="string">NONE</attr>\n'
        '            <attr key="originalModuleName" type="string">evslip</attr>\n'
        '            <attr key="originalOutputName" type="string">events</attr>\n'
        '            <attr key="typeDescription" type="string">Array of events (polarity '
        'ON/OFF).</attr>\n'
        '            <attr key="typeIdentifier" type="string">EVTS</attr>\n'
        '            <node name="info" path="/outInfo/0/info/">\n'
        f'                <attr key="sizeX" type="int">{geometry.width}</attr>\n'
        f'                <attr key="sizeY" type="int">{geometry.height}</attr>\n'
        f'                <attr key="source" type="string">{escape(source)}</attr>\n'
        "            </node>\n"
        "        </node>\n"
        "    </node>\n"
        "</dv>\n"
    ).encode()


def ioheader(description: bytes, data_table_position: int) -> bytes:
    """The IOHE flatbuffer with every field present (so the table position can be patched in
    place once the packets are written)."""
    buf = bytearray()
    buf += struct.pack("<I", _HEADER_TABLE)
    buf += b"IOHE"
    buf += struct.pack("<HHHHH", 10, 20, 12, 4, 16) + b"\x00\x00"  # vtable: sizes, field offsets
    buf += struct.pack("<i", _HEADER_TABLE - 8)                     # soffset to the vtable
    buf += struct.pack("<q", data_table_position)
    buf += struct.pack("<i", 0)                                     # compression NONE
    buf += struct.pack("<I", 4)                                     # string at 40
    buf += struct.pack("<I", len(description)) + description + b"\x00"
    while len(buf) % 8:
        buf += b"\x00"
    return bytes(buf)


def event_packet(events: np.ndarray) -> bytes:
    """A size-prefixed EVTS flatbuffer of ``events`` (EVENT_DTYPE): size, root uoffset,
    "EVTS", vtable at 12, table at 20, vector length at 28, events from 32 (8-aligned)."""
    body = np.zeros(events.shape[0], dtype=_EVENT)
    body["t"], body["x"], body["y"], body["on"] = events["t"], events["x"], events["y"], events["p"]
    head = struct.pack("<IIIHHHxxiII", 0, 16, int.from_bytes(b"EVTS", "little"), 6, 8, 4, 8, 4,
                       events.shape[0])
    data = head + body.tobytes()
    return struct.pack("<I", len(data) - 4) + data[4:]


def data_table(entries: np.ndarray) -> bytes:
    """The size-prefixed FTAB flatbuffer of the packets (``entries``: one row of
    ``(byte_offset, size, n, t_start, t_end)`` per packet)."""
    n = entries.shape[0]
    # 0 size, 4 root uoffset, 8 "FTAB", 12 vtable (6 + 2 pad), 20 table, 28 vector of n
    # uoffsets, then the element vtable (14 bytes) and the 48-byte element tables, each at
    # 4 mod 8 so that its int64 fields (from +4) are 8-aligned.
    vec = 28
    vt = vec + 4 + 4 * n
    first = vt + 14
    first += (4 - first) % 8
    buf = bytearray(first + 48 * n)
    struct.pack_into("<IIIHHHxxiII", buf, 0, len(buf) - 4, 16, int.from_bytes(b"FTAB", "little"),
                     6, 8, 4, 8, 4, n)
    struct.pack_into("<HHHHHHH", buf, vt, 14, 44, 4, 12, 20, 28, 36)
    for i in range(n):
        at = first + 48 * i
        struct.pack_into("<I", buf, vec + 4 + 4 * i, at - (vec + 4 + 4 * i))
        offset, size, count, t0, t1 = (int(v) for v in entries[i])
        struct.pack_into("<iqiiqqq", buf, at, at - vt, offset, STREAM_ID, size, count, t0, t1)
    return bytes(buf)


def write_aedat4(path: str | os.PathLike[str], chunks: Iterable[np.ndarray], *,
                 geometry: SensorGeometry,
                 events_per_packet: int = DEFAULT_EVENTS_PER_PACKET) -> None:
    """Write event chunks (EVENT_DTYPE, sorted) as an uncompressed AEDAT 4.0 file, streaming.

    The file is written aside and renamed to ``path`` once complete (:func:`open_part`); an
    error leaves no ``path``. dv-processing (``dv.io.MonoCameraRecording``), the ``aedat``
    decoder and :class:`evslip.io.aedat.Aedat4Reader` read it back event for event.

    Raises
    ------
    ConfigError
        A sensor side above 32767 (x, y are int16 in the file), a negative time (readers take
        AEDAT4 times as unsigned), a bad ``events_per_packet``, or an unwritable target.
    """
    if geometry is None:
        raise ConfigError("writing AEDAT4 needs the sensor geometry: pass "
                          "geometry=SensorGeometry(w, h)")
    if geometry.width > MAX_SIDE or geometry.height > MAX_SIDE:
        raise ConfigError(f"AEDAT4 stores x and y as int16: a {geometry} sensor does not fit "
                          f"(at most {MAX_SIDE} per side)")
    if not isinstance(events_per_packet, (int, np.integer)) or isinstance(events_per_packet, bool) \
            or events_per_packet < 1:
        raise ConfigError(f"events_per_packet must be an integer >= 1, got {events_per_packet!r}")
    target = os.fspath(path)
    header = ioheader(_description(geometry, f"evslip ({os.path.basename(target)})"), -1)
    f = open_part(target)  # (before the try: a temporary it could not open is not ours)
    try:
        rows: list[tuple[int, int, int, int, int]] = []
        index = 0
        with f:
            f.write(MAGIC)
            f.write(struct.pack("<I", len(header)))
            f.write(header)
            pos = len(MAGIC) + 4 + len(header)
            for packet in rechunk(chunks, int(events_per_packet)):
                if int(packet["t"][0]) < 0:
                    k = int(np.flatnonzero(packet["t"] < 0)[0])
                    raise ConfigError(f"cannot write {target}: event {index + k} has t="
                                      f"{int(packet['t'][k])} us; AEDAT4 times are not "
                                      "negative (its readers take them as unsigned)")
                data = event_packet(packet)
                f.write(struct.pack("<II", STREAM_ID, len(data)))
                f.write(data)
                rows.append((pos + 8, len(data), packet.shape[0], int(packet["t"][0]),
                             int(packet["t"][-1])))
                pos += 8 + len(data)
                index += packet.shape[0]
            f.write(data_table(np.array(rows, dtype=np.int64).reshape(-1, 5)))
            f.seek(len(MAGIC) + 4 + _HEADER_FDP_AT)
            f.write(struct.pack("<q", pos))
        commit_part(f)
    finally:
        remove_part(f)
