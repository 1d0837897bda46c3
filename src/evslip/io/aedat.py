"""AEDAT 4 files (iniVation DV) through the optional MIT ``aedat`` decoder (``evslip[aedat4]``).

The decoder yields packets per stream; this reader keeps the polarity events of one event
stream (the first, or ``stream_id=``), converts them to :data:`~evslip.core.EVENT_DTYPE` and
re-cuts them into chunks of ``chunk_size``. The sensor size comes from the file's stream
description (``sizeX``, ``sizeY``).
"""

from __future__ import annotations

import os
import struct
from collections.abc import Iterator
from typing import Any
from xml.etree import ElementTree

import numpy as np

from evslip.core import (
    EVENT_DTYPE,
    ColumnError,
    SensorGeometry,
    coordinate_column,
    polarity_column,
    time_column_us,
)
from evslip.errors import ConfigError, EventFormatError, MissingDependencyError
from evslip.io.common import OrderGuard, check_on_unsorted, geometry_from_options, rechunk
from evslip.io.stream import DEFAULT_CHUNK_SIZE, EventStream

# The Rust decoder reports bad bytes as RuntimeError / OSError, but a corrupt flatbuffer can
# make it panic, and pyo3's PanicException derives from BaseException: catch everything
# except what must stop the program.
_PASS_THROUGH = (KeyboardInterrupt, SystemExit, GeneratorExit)


_MAGIC = b"#!AER-DAT4.0\r\n"
_STREAM_TYPES = {"EVTS": "events", "FRME": "frame", "IMUS": "imus", "TRIG": "triggers"}
_EVENT_BYTES = 16  # flatbuffers struct Event {t: int64; x: int16; y: int16; on: bool} + padding
_EVENT = np.dtype({"names": ["t", "x", "y", "on"], "formats": ["<i8", "<i2", "<i2", "u1"],
                   "offsets": [0, 8, 10, 12], "itemsize": _EVENT_BYTES})
#: The decoder returns the int16 coordinates as uint16: a larger value was negative in the file.
_INT16_MAX = 32767


class _Reader:
    """Bounds-checked little-endian reads from a flatbuffer, raising EventFormatError."""

    def __init__(self, data: bytes, path: str, base: int, what: str) -> None:
        self.data, self.path, self.base, self.what = data, path, base, what

    def fail(self, why: str, at: int = 0):
        raise EventFormatError(f"corrupt AEDAT4 {self.what}: {why}", path=self.path,
                               offset=self.base + max(0, at))

    def unpack(self, fmt: str, at: int) -> int:
        size = struct.calcsize(fmt)
        if at < 0 or at + size > len(self.data):
            self.fail(f"offset {at} outside its {len(self.data)} bytes", at)
        return struct.unpack_from(fmt, self.data, at)[0]

    def table(self, root: int, n_fields: int) -> list[int]:
        """Absolute positions of the fields of the table at ``root`` (0 = absent)."""
        vtable = root - self.unpack("<i", root)
        vt_size = self.unpack("<H", vtable)
        tbl_size = self.unpack("<H", vtable + 2)
        if vt_size < 4 or vt_size % 2 or root + tbl_size > len(self.data):
            self.fail("bad vtable", vtable)
        out = []
        for k in range(n_fields):
            off = self.unpack("<H", vtable + 4 + 2 * k) if 4 + 2 * k + 2 <= vt_size else 0
            if off and off >= max(tbl_size, 4):
                self.fail("field outside its table", vtable)
            out.append(root + off if off else 0)
        return out


def _parse_description(text: str, path: str, offset: int) -> dict[int, dict[str, Any]]:
    """The streams of the DV XML description, checked as the decoder expects them."""
    try:
        root = ElementTree.fromstring(text)
    except ElementTree.ParseError as exc:
        raise EventFormatError(f"corrupt AEDAT4 stream description ({exc})", path=path,
                               offset=offset) from None
    out_info = next((n for n in root.findall("node") if n.get("name") == "outInfo"), None)
    if root.tag != "dv" or out_info is None:
        raise EventFormatError("AEDAT4 stream description without dv/outInfo", path=path,
                               offset=offset)
    streams: dict[int, dict[str, Any]] = {}
    for node in out_info.findall("node"):
        attrs = {a.get("key"): (a.text or "") for a in node.findall("attr")}
        name = node.get("name", "")
        kind = _STREAM_TYPES.get(attrs.get("typeIdentifier", ""))
        if not name.isdigit() or int(name) >= 2**32 or kind is None or int(name) in streams:
            raise EventFormatError(f"AEDAT4 stream {name!r} with type "
                                   f"{attrs.get('typeIdentifier')!r} is not readable",
                                   path=path, offset=offset)
        info = {"type": kind, "identifier": attrs["typeIdentifier"]}
        if kind in ("events", "frame"):
            size = next((n for n in node.findall("node") if n.get("name") == "info"), None)
            sizes = {} if size is None else {a.get("key"): (a.text or "") for a in size.findall("attr")}
            try:
                info["width"], info["height"] = int(sizes["sizeX"]), int(sizes["sizeY"])
                # DV stores the size as uint16 (the decoder refuses more); x, y are int16
                if not (0 < info["width"] < 2**16 and 0 < info["height"] < 2**16):
                    raise ValueError
            except (KeyError, ValueError):
                raise EventFormatError(f"AEDAT4 stream {name} has no valid sizeX/sizeY",
                                       path=path, offset=offset) from None
        streams[int(name)] = info
    if not streams:
        raise EventFormatError("AEDAT4 file without streams", path=path, offset=offset)
    return streams


def check_aedat4(path: str) -> tuple[dict[int, dict[str, Any]], int]:
    """Check the structure of an AEDAT4 file before the decoder sees it.

    The Rust decoder trusts lengths and offsets (flatbuffers are read unchecked) and aborts
    the whole process on some defects, which no ``except`` can catch. So the header, the
    stream description, the framing of every packet and, in uncompressed files, the event
    vector of every event packet are checked here first; anything wrong is an
    :class:`EventFormatError` with its byte offset. Returns the streams and the compression.
    (Frames, IMU and trigger packets are checked for framing and identifier only.)
    """
    size = os.path.getsize(path)
    with open(path, "rb") as f:
        if f.read(len(_MAGIC)) != _MAGIC:
            raise EventFormatError("not an AEDAT 4.0 file (bad magic)", path=path, offset=0)
        raw = f.read(4)
        if len(raw) < 4:
            raise EventFormatError("truncated AEDAT4 header", path=path, offset=len(_MAGIC))
        hlen = struct.unpack("<I", raw)[0]
        base = len(_MAGIC) + 4
        if base + hlen > size:
            raise EventFormatError(f"AEDAT4 header of {hlen} bytes runs past the end of the file",
                                   path=path, offset=len(_MAGIC))
        hdr = _Reader(f.read(hlen), path, base, "header")
        root = hdr.unpack("<I", 0)
        comp_at, fdp_at, desc_at = hdr.table(root, 3)
        compression = hdr.unpack("<i", comp_at) if comp_at else 0
        data_end = hdr.unpack("<q", fdp_at) if fdp_at else -1
        if not 0 <= compression <= 4:
            hdr.fail(f"unknown compression {compression}", comp_at)
        if not desc_at:
            hdr.fail("no stream description")
        spos = desc_at + hdr.unpack("<I", desc_at)
        slen = hdr.unpack("<I", spos)
        if spos + 4 + slen > hlen:
            hdr.fail("description outside the header", spos)
        try:
            text = hdr.data[spos + 4:spos + 4 + slen].decode("utf-8")
        except UnicodeDecodeError as exc:
            hdr.fail(f"description is not UTF-8 ({exc.reason})", spos)
        streams = _parse_description(text, path, base + spos)
        end = size if data_end < 0 else data_end
        if end > size or end < base + hlen:
            hdr.fail(f"file data position {data_end} outside the file", fdp_at)
        pos = base + hlen
        f.seek(pos)
        index = 0
        while pos < end:
            head = f.read(8)
            if len(head) < 8 or pos + 8 > end:
                raise EventFormatError(f"truncated AEDAT4 packet header (packet {index})",
                                       path=path, offset=pos)
            sid, plen = struct.unpack("<II", head)
            if sid not in streams:
                raise EventFormatError(f"AEDAT4 packet {index} names unknown stream {sid}",
                                       path=path, offset=pos)
            if pos + 8 + plen > end:
                raise EventFormatError(f"AEDAT4 packet {index} of {plen} bytes runs past the end "
                                       "(truncated file)", path=path, offset=pos)
            if compression == 0:
                pkt = _Reader(f.read(plen), path, pos + 8, f"packet {index}")
                if pkt.unpack("<I", 0) > plen - 4:
                    pkt.fail("size prefix larger than the packet")
                ident = streams[sid]["identifier"].encode()
                if pkt.data[8:12] != ident:
                    pkt.fail(f"identifier {pkt.data[8:12]!r}, expected {ident!r}", 8)
                if ident == b"EVTS":
                    body = _Reader(pkt.data[4:], path, pos + 12, f"packet {index}")
                    (elements,) = body.table(body.unpack("<I", 0), 1)
                    if not elements:
                        body.fail("event packet without events")
                    vec = elements + body.unpack("<I", elements)
                    n = body.unpack("<I", vec)
                    if vec + 4 + n * _EVENT_BYTES > len(body.data):
                        body.fail(f"{n} events do not fit in the packet", vec)
                    _check_event_bytes(body, vec + 4, n)
            else:
                f.seek(plen, os.SEEK_CUR)
            pos += 8 + plen
            index += 1
    return streams, compression


def _check_event_bytes(body: _Reader, at: int, n: int) -> None:
    """The bytes the decoder does not check: ``on`` must be 0 or 1 (it reads any other byte as
    ON), ``x`` and ``y`` non-negative (it returns the int16 as uint16)."""
    ev = np.frombuffer(body.data, dtype=_EVENT, count=n, offset=at)
    for name, bad in (("on", ev["on"] > 1), ("x", ev["x"] < 0), ("y", ev["y"] < 0)):
        if bad.any():
            k = int(np.flatnonzero(bad)[0])
            body.fail(f"event {k} has {name}={int(ev[name][k])}"
                      + (" (a bool must be 0 or 1)" if name == "on" else ""),
                      at + k * _EVENT_BYTES + _EVENT.fields[name][1])


def _decoder_class():
    try:
        import aedat
    except ImportError:
        raise MissingDependencyError("reading AEDAT4 files", "aedat4", "aedat") from None
    return aedat.Decoder


class Aedat4Reader(EventStream):
    """Streaming reader of AEDAT 4 polarity events.

    Parameters
    ----------
    path:
        The ``.aedat4`` file.
    chunk_size:
        Events per chunk.
    stream_id:
        Which event stream to read (default: the lowest-numbered one).
    geometry, width, height:
        Override the sensor size written in the file.
    on_unsorted:
        ``"error"`` (default) or ``"drop"`` (see :class:`evslip.io.common.OrderGuard`).
    """

    format_name = "aedat4"

    def __init__(self, path: str | os.PathLike[str], *, chunk_size: int = DEFAULT_CHUNK_SIZE,
                 stream_id: int | None = None, geometry: SensorGeometry | None = None,
                 width: int | None = None, height: int | None = None,
                 on_unsorted: str = "error") -> None:
        super().__init__(path, chunk_size=chunk_size)
        self._decoder_class = _decoder_class()
        self.on_unsorted = check_on_unsorted(on_unsorted)
        self.dropped = 0
        self.streams, self.compression = check_aedat4(self.path)
        decoded = {int(k): v.get("type") for k, v in self._open().id_to_stream().items()}
        if decoded != {k: v["type"] for k, v in self.streams.items()}:
            raise EventFormatError(f"the decoder sees streams {decoded}, the header says "
                                   f"{self.streams}", path=self.path)
        events = sorted(k for k, v in self.streams.items() if v.get("type") == "events")
        if stream_id is None:
            if not events:
                raise EventFormatError(f"no event stream in the file (streams: {self.streams})",
                                       path=self.path)
            stream_id = events[0]
        elif stream_id not in events:
            raise ConfigError(f"stream_id={stream_id} is not an event stream of {self.path} "
                              f"(event streams: {events})")
        self.stream_id = int(stream_id)
        self._geometry = geometry_from_options(geometry, width, height)
        if self._geometry is None:
            info = self.streams[self.stream_id]
            try:
                self._geometry = SensorGeometry(int(info["width"]), int(info["height"]))
            except (KeyError, ValueError, TypeError):
                raise EventFormatError(f"the event stream has no valid size ({info})",
                                       path=self.path) from None

    def _open(self):
        try:
            return self._decoder_class(self.path)
        except _PASS_THROUGH:
            raise
        except BaseException as exc:  # noqa: B036 - see _PASS_THROUGH
            raise EventFormatError(f"cannot read as AEDAT4 ({type(exc).__name__}: {exc})",
                                   path=self.path) from None

    @property
    def geometry(self) -> SensorGeometry:
        return self._geometry

    @property
    def metadata(self) -> dict[str, Any]:
        meta = super().metadata
        meta["stream_id"] = self.stream_id
        return meta

    def _packets(self) -> Iterator[np.ndarray]:
        decoder = self._open()
        index = 0
        while True:
            try:
                packet = next(decoder)
            except StopIteration:
                return
            except _PASS_THROUGH:
                raise
            except BaseException as exc:  # noqa: B036 - see _PASS_THROUGH
                raise EventFormatError(f"corrupt AEDAT4 packet ({type(exc).__name__}: {exc})",
                                       path=self.path, message_index=index) from None
            index += 1
            if packet.get("stream_id") != self.stream_id or "events" not in packet:
                continue
            raw = packet["events"]
            out = np.empty(raw.shape[0], dtype=EVENT_DTYPE)
            role = "t"
            try:  # the decoder's columns, checked as every reader's (evslip.core.columns)
                out["t"] = time_column_us(raw["t"])
                for role in ("x", "y"):
                    col = raw[role]
                    if col.dtype.kind == "u" and col.size and int(col.max()) > _INT16_MAX:
                        k = int(np.flatnonzero(col > _INT16_MAX)[0])
                        raise ColumnError(f"{role} is negative in the file (int16 "
                                          f"{int(col[k]) - 65536})", k)
                    out[role] = coordinate_column(col, role)
                role = "p"
                out["p"] = polarity_column(raw["on"])
            except ColumnError as exc:
                where = "" if exc.index is None else f"event {exc.index} of the packet: "
                raise EventFormatError(f"{where}{role}: {exc.reason}", path=self.path,
                                       message_index=index - 1) from None
            yield out

    def _chunks(self) -> Iterator[np.ndarray]:
        guard = OrderGuard(self.path, self._geometry, self.on_unsorted)
        n = 0
        for chunk in rechunk(self._packets(), self.chunk_size):
            chunk = guard(chunk)
            self.dropped = guard.dropped
            n += chunk.shape[0]
            if chunk.shape[0]:
                yield chunk
        if n == 0 and guard.index == 0:
            raise EventFormatError("no events", path=self.path)
