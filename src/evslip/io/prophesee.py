"""Prophesee RAW (EVT 3.0, EVT 2.0) and DAT recordings, streaming with bounded memory.

RAW
    A text header of ``%`` lines (ended by ``% end`` in recent files, else by the first line
    that does not start with ``%``), then little-endian words decoded by
    :mod:`evslip.io.codecs` with their state kept across reads. The event format comes from
    ``% evt 3.0`` / ``% evt 2.0`` or ``% format EVT3;height=720;width=1280``; the sensor size
    from the ``format`` keys, ``% geometry 1280x720``, or the sensor generation named by
    ``% plugin_name`` / ``% sensor_generation`` (Gen3: 640x480, Gen4 / IMX636: 1280x720,
    GenX320: 320x320); the ``geometry`` option overrides them all.
DAT
    ``%`` header lines, one byte event type and one byte event size (8), then 8-byte events:
    uint32 ``t`` (us, wrapping at 2**32) and uint32 ``x`` (bits 13..0), ``y`` (27..14),
    ``p`` (31..28). Size from ``% Width`` / ``% Height`` or ``% geometry``.

Time: the camera's clock in microseconds, with the EVT3 24-bit (16.8 s), EVT2 34-bit and DAT
32-bit wrap-arounds unwrapped, plus the header's ``% t0`` (``% T0`` in DAT) when present: faery
writes its files with times relative to that origin (``zero_t0=True``, its default) and adds it
back when reading, so evslip does too (``metadata["t0_us"]``); a file without it starts at 0 as
before (a time-high field that steps back by more than half its range
is a wrap; a smaller step back is not). evslip needs sorted time: an event older than the
one before it is an :class:`EventFormatError` naming its byte offset (``on_unsorted="error"``,
the default), or is dropped and counted (``on_unsorted="drop"``). Events before the first
time-high word of a RAW file (whose time is unknown) and external triggers are skipped and
counted (``stream.decoder.skipped_before_time``, ``stream.decoder.triggers``). In EVT 3.0 the
time is known from the first TIME_HIGH word: a TIME_LOW of 0 may be left out (faery does), as
OpenEB, faery and the ``evt3`` package read it.

EVT 3.0 decoder (option ``decoder``): ``"evslip"`` is evslip's numba kernel; ``"evt3"`` the
MIT ``evt3`` package (Rust, extra ``[evt3]``), streamed through its stateful ``Decoder.feed``
block by block (bounded memory); ``"auto"`` (default) is evslip's kernel: decoding straight
into the chunks it reads the shared Gen4.1 sample about twice as fast as the package path,
whose output still has to pass evslip's checks (docs/benchmarks/io-binary.md); the package
stays the second decoder that tests and users can check against. The package output is held
to evslip's rules: the first ``CHECK_WORDS`` words are decoded by both decoders and compared (on any
difference the file is read by evslip's kernel; the package, unlike evslip, emits events
between the first time-high and time-low words); the package's events go through evslip's
bounds and order checks; a numba scan counts the triggers and finds word types EVT 3.0 does not
define, which the package ignores. Any error is re-located by evslip's decoder, so errors
name the same byte offset whatever the decoder; where evslip's decoder finds no error (the two
disagree, e.g. on a time jump the package does not take for a wrap) the error says so.
"""

from __future__ import annotations

import os
import re
import warnings
from collections.abc import Iterator
from typing import Any

import numpy as np

from evslip.core import EVENT_DTYPE, SensorGeometry
from evslip.core.columns import INT64_MAX, INT64_MIN
from evslip.errors import ConfigError, EventFormatError
from evslip.io.codecs import ChunkFiller, check_on_unsorted, make_decoder, order_and_bounds
from evslip.io.codecs import _kernels as K
from evslip.io.common import geometry_from_options
from evslip.io.stream import DEFAULT_CHUNK_SIZE, EventStream

#: Words read from a RAW file per decoding step (bounds memory with the decoder's buffer).
READ_WORDS = 1 << 20
#: EVT 3.0 words decoded by both evslip and the ``evt3`` package and compared, at the start
#: of a file read with the package.
CHECK_WORDS = 1 << 15
#: Values of the ``decoder`` option of :func:`open_raw`.
RAW_DECODERS = ("auto", "evt3", "evslip")


class DecoderFallbackWarning(UserWarning):
    """``decoder="evt3"`` was asked for, and evslip's own kernel read the file instead (the
    package's first events differ from evslip's: the reason is in the message and in
    ``stream.decoder_fallback``)."""


def header_t0(entries: list[tuple[str, str]], path: str) -> int:
    """The ``% t0`` (DAT: ``% T0``) header value in microseconds, 0 when absent. faery writes
    its EVT 2.0 / 3.0 and DAT files with times relative to it (and its reader adds it)."""
    values = [v for k, v in entries if k == "t0"]
    if not values:
        return 0
    text = values[-1].strip()
    if not re.fullmatch(r"[+-]?\d+", text) or not INT64_MIN <= int(text) <= INT64_MAX:
        raise EventFormatError(f"header line '% t0 {text}' is not an integer number of "
                               "microseconds", path=path)
    return int(text)


def _shifted(chunks: Iterator[np.ndarray], t0_us: int, path: str) -> Iterator[np.ndarray]:
    """The chunks with ``t0_us`` added to every time (the reader's own arrays, shifted in
    place); a time that would leave int64 is an EventFormatError."""
    for chunk in chunks:
        if t0_us and chunk.shape[0]:
            t = chunk["t"]
            bad = t > INT64_MAX - t0_us if t0_us > 0 else t < INT64_MIN - t0_us
            if bad.any():
                k = int(np.flatnonzero(bad)[0])
                raise EventFormatError(f"t={int(t[k])} us plus the header's t0={t0_us} us does "
                                       "not fit int64 microseconds", path=path)
            t += t0_us
        yield chunk


def evt3_package():
    """The ``evt3`` module, or ``None`` when the optional package is not installed."""
    try:
        import evt3
    except ImportError:
        return None
    return evt3 if hasattr(evt3, "Decoder") else None

#: Sensor sizes by generation, for RAW headers that name the sensor but not its size.
SENSOR_SIZES = (
    (re.compile(r"imx636|imx646|gen4|gen 4|gen41|evk4|4\.[012]"), SensorGeometry(1280, 720)),
    (re.compile(r"genx320|gen x320|x320"), SensorGeometry(320, 320)),
    (re.compile(r"imx8|gen31|gen3|gen 3|3\.[01]"), SensorGeometry(640, 480)),
)


def read_header(f, path: str) -> tuple[list[tuple[str, str]], int]:
    """Read the ``%`` lines at the start of an open binary file.

    Returns ``([(key, value), ...], data_offset)``.
    """
    entries: list[tuple[str, str]] = []
    offset = 0
    f.seek(0)
    while True:
        peek = f.read(1)
        if peek != b"%":
            break
        line = f.readline()
        if not line.endswith(b"\n"):
            raise EventFormatError("truncated header: the last '%' line has no end",
                                   path=path, offset=offset)
        offset += 1 + len(line)
        text = line.decode("latin-1").strip()
        key, _, value = text.partition(" ")
        entries.append((key.lower(), value.strip()))
        if key.lower() == "end":
            break
    f.seek(offset)
    return entries, offset


def _format_and_geometry(entries: list[tuple[str, str]], path: str
                         ) -> tuple[str, SensorGeometry | None]:
    fmt: str | None = None
    geometry: SensorGeometry | None = None
    sensor_text = []
    for key, value in entries:
        if key == "evt":
            fmt = {"3.0": "evt3", "2.0": "evt2"}.get(value, f"evt {value}")
        elif key == "format":
            name, *params = value.split(";")
            fmt = {"evt3": "evt3", "evt2": "evt2", "evt3.0": "evt3", "evt2.0": "evt2"}.get(
                name.strip().lower(), name.strip())
            kv = dict(p.split("=", 1) for p in params if "=" in p)
            if "width" in kv and "height" in kv:
                geometry = _geometry(kv["width"], kv["height"], path)
        elif key == "geometry" and geometry is None:
            m = re.fullmatch(r"(\d+)\s*x\s*(\d+)", value)
            if m:
                geometry = _geometry(m.group(1), m.group(2), path)
        elif key in ("plugin_name", "sensor_generation", "camera_integrator_name", "system_id"):
            sensor_text.append(f"{key} {value}".lower())
    if fmt is None:
        raise EventFormatError("the RAW header names no event format ('% evt 3.0' or "
                               "'% format EVT3;...')", path=path)
    if fmt not in ("evt3", "evt2"):
        raise EventFormatError(f"RAW event format {fmt!r} is not supported (EVT 3.0 and 2.0 are)",
                               path=path)
    if geometry is None:
        text = " ".join(t for t in sensor_text if not t.startswith("system_id"))
        for pattern, size in SENSOR_SIZES:
            if pattern.search(text):
                geometry = size
                break
    return fmt, geometry


def _geometry(width: str, height: str, path: str) -> SensorGeometry:
    try:
        return SensorGeometry(int(width), int(height))
    except ValueError as exc:
        raise EventFormatError(f"bad sensor size in the header: {exc}", path=path) from None


class RawEventStream(EventStream):
    """Prophesee RAW EVT 3.0 / 2.0 file (see the module docstring).

    Parameters
    ----------
    path:
        The ``.raw`` file.
    chunk_size:
        Events per chunk.
    geometry, width, height:
        Sensor size, overriding the header.
    on_unsorted:
        ``"error"`` (default) or ``"drop"``.
    decoder:
        EVT 3.0 only: ``"auto"`` (default), ``"evt3"`` (the MIT package) or ``"evslip"``
        (see the module docstring). After a pass, :attr:`decoder_used` says which one ran.
    """

    def __init__(self, path: str | os.PathLike[str], *, chunk_size: int = DEFAULT_CHUNK_SIZE,
                 geometry: SensorGeometry | None = None, width: int | None = None,
                 height: int | None = None, on_unsorted: str = "error",
                 decoder: str = "auto") -> None:
        super().__init__(path, chunk_size=chunk_size)
        forced = geometry_from_options(geometry, width, height)
        self._on_unsorted = on_unsorted
        check_on_unsorted(on_unsorted)
        if decoder not in RAW_DECODERS:
            raise ConfigError(f"decoder must be one of {', '.join(RAW_DECODERS)}, got "
                              f"{decoder!r}")
        with open(self.path, "rb") as f:
            entries, self.data_offset = read_header(f, self.path)
        if not entries:
            raise EventFormatError("not a Prophesee RAW file: no '%' header", path=self.path,
                                   offset=0)
        self.header = entries
        #: ``% t0`` of the header (us), added to every time (0 when absent).
        self.t0_us = header_t0(entries, self.path)
        self.encoding, found = _format_and_geometry(entries, self.path)
        self.format_name = self.encoding
        self._geometry = forced or found
        if self._geometry is None:
            raise EventFormatError("the RAW header gives no sensor size; pass geometry= (or "
                                   "width=, height=)", path=self.path)
        self.decoder = make_decoder(self.encoding, self._geometry, on_unsorted=on_unsorted,
                                    path=self.path)
        if decoder == "evt3":
            if self.encoding != "evt3":
                raise ConfigError(f"decoder='evt3' reads EVT 3.0 files; {self.path} is "
                                  f"{self.encoding}")
            if evt3_package() is None:
                raise ConfigError("decoder='evt3' needs the optional 'evt3' package "
                                  "(pip install 'evslip[evt3]')")
        # "auto" is evslip's kernel: faster than the package once both apply evslip's checks
        self.use_package = self.encoding == "evt3" and decoder == "evt3"
        #: ``"evt3"`` or ``"evslip"``: the decoder of the last pass.
        self.decoder_used = "evt3" if self.use_package else "evslip"
        #: Why evslip's kernel read the file although ``decoder="evt3"`` was asked (else None).
        self.decoder_fallback: str | None = None

    @property
    def geometry(self) -> SensorGeometry:
        return self._geometry

    @property
    def metadata(self) -> dict[str, Any]:
        md = super().metadata
        md["header"] = {k: v for k, v in self.header}
        md["t0_us"] = self.t0_us
        md["decoder"] = self.decoder_used
        if self.decoder_fallback is not None:
            md["decoder_fallback"] = self.decoder_fallback
        return md

    def _new_decoder(self):
        self.decoder = make_decoder(self.encoding, self._geometry, on_unsorted=self._on_unsorted,
                                    path=self.path)
        return self.decoder

    def _blocks(self, f, offset: int) -> Iterator[tuple[int, bytes]]:
        block = READ_WORDS * self.decoder.word_size
        while True:
            data = f.read(block)
            if not data:
                return
            yield offset, data
            offset += len(data)

    def _chunks(self) -> Iterator[np.ndarray]:
        chunks = self._package_chunks() if self.use_package else self._evslip_chunks()
        return _shifted(_at_least_one(chunks, self.path, lambda: self.decoder), self.t0_us,
                        self.path)

    def _evslip_chunks(self) -> Iterator[np.ndarray]:
        """evslip's kernel, decoding straight into the chunks."""
        self.decoder_used = "evslip"
        filler = ChunkFiller(self._new_decoder(), self.chunk_size)
        with open(self.path, "rb") as f:
            f.seek(self.data_offset)
            for at, data in self._blocks(f, self.data_offset):
                yield from filler.feed(data, offset=at)
        last = filler.flush()
        if last is not None:
            yield last

    # ---- the MIT evt3 package
    def _package_chunks(self) -> Iterator[np.ndarray]:
        evt3 = evt3_package()
        g = self._geometry
        ours = self._new_decoder()
        filler = ChunkFiller(ours, self.chunk_size)
        pkg = evt3.Decoder(sensor_width=g.width, sensor_height=g.height)
        f = open(self.path, "rb")
        try:
            f.seek(self.data_offset)
            head = f.read(2 * CHECK_WORDS)
            head_words = head[:len(head) - len(head) % 2]
            mine = ours.decode(head_words, offset=self.data_offset)  # errors are exact here
            try:
                theirs = pkg.feed(head_words)
                why = None if _same_events(mine, theirs) else (
                    f"its first {len(theirs.x)} events differ from evslip's {len(mine)}")
            except Exception as exc:  # noqa: BLE001 - any failure: read with evslip's decoder
                why = f"it failed on the first words ({type(exc).__name__}: {exc})"
            if why is not None:
                # the package differs from evslip: evslip's decoder reads the whole file, and
                # the caller, who asked for the package, is told
                f.close()
                f = None
                self.decoder_fallback = (f"decoder='evt3': the evt3 package was not used for "
                                         f"{self.path}, {why}; evslip's EVT3 kernel read it")
                warnings.warn(self.decoder_fallback, DecoderFallbackWarning, stacklevel=2)
                yield from self._evslip_chunks()
                return
            self.decoder_used = "evt3"
            state = ours.state  # evslip's counters and order state go on from here
            yield from filler.push(mine)  # checked by evslip's decoder already
            rest = head[len(head_words):]
            tail_at = self.data_offset + len(head_words)  # where `rest` starts
            for at, data in self._blocks(f, self.data_offset + len(head)):
                data = rest + data
                at = tail_at
                usable = len(data) - len(data) % 2
                rest, data = data[usable:], data[:usable]
                tail_at = at + usable
                words = np.frombuffer(data, dtype="<u2")
                if K.evt3_scan(words, state) >= 0:
                    self._relocate_error(tail_at, "a word type EVT 3.0 does not define")
                try:
                    ev = pkg.feed(data)
                except Exception as exc:  # noqa: BLE001
                    self._relocate_error(tail_at, f"the evt3 package failed: {exc}")
                yield from self._columns(filler, ev.timestamp, ev.x, ev.y, ev.polarity, state,
                                         tail_at)
            if rest:
                raise EventFormatError(f"{self.encoding}: {len(rest)} trailing byte is not a "
                                       "whole 2-byte word (truncated)", path=self.path,
                                       offset=tail_at)
        finally:
            if f is not None:
                f.close()
        last = filler.flush()
        if last is not None:
            yield last

    def _columns(self, filler: ChunkFiller, t, x, y, p, state, end_offset: int
                 ) -> Iterator[np.ndarray]:
        """Decoded columns through evslip's checks, straight into the chunks."""
        g = self._geometry
        drop = self._on_unsorted == "drop"
        k, count = 0, len(t)
        while k < count:
            k, filler.n, err, _ = K.columns_decode(t, x, y, p, k, count, *filler.cols, filler.n,
                                                   g.width, g.height, drop, state)
            if err:
                self._relocate_error(end_offset, {K.ERR_UNSORTED: "timestamps are not sorted",
                                                  K.ERR_OUTSIDE: "an event outside the sensor"}
                                     .get(err, "a corrupt event"))
            while filler.n >= filler.size:
                yield filler.chunk[:filler.size]
                filler._new(filler.n - filler.size)

    def _relocate_error(self, end_offset: int, what: str) -> None:
        """Raise evslip's own error for the bytes up to ``end_offset`` (the exact offset)."""
        dec = make_decoder(self.encoding, self._geometry, on_unsorted=self._on_unsorted,
                           path=self.path)
        with open(self.path, "rb") as f:
            f.seek(self.data_offset)
            offset = self.data_offset
            while offset < end_offset:
                data = f.read(min(READ_WORDS * 2, end_offset - offset))
                if not data:
                    break
                for _ in dec.iter_decode(data, offset=offset):
                    pass
                offset += len(data)
        raise EventFormatError(
            f"evt3: {what} before byte {end_offset}, where evslip's EVT3 decoder finds no error: "
            "the evt3 package and evslip disagree on this file; open it with "
            "decoder='evslip'", path=self.path, offset=end_offset)


def _at_least_one(chunks: Iterator[np.ndarray], path: str, decoder) -> Iterator[np.ndarray]:
    """A recording without events is an error, as an empty file is for every reader (it would
    be 0 events, and ``convert`` would write a file no reader takes)."""
    n = 0
    for chunk in chunks:
        n += chunk.shape[0]
        yield chunk
    if n == 0:
        dec = decoder()
        extra = ""
        if dec is not None and (dec.triggers or dec.skipped_before_time):
            extra = (f" (the data holds {dec.triggers} trigger(s) and {dec.skipped_before_time} "
                     "event(s) before the first time)")
        raise EventFormatError(f"no events{extra}", path=path)


class DatEventStream(EventStream):
    """Prophesee DAT file of CD events (see the module docstring)."""

    format_name = "dat"

    def __init__(self, path: str | os.PathLike[str], *, chunk_size: int = DEFAULT_CHUNK_SIZE,
                 geometry: SensorGeometry | None = None, width: int | None = None,
                 height: int | None = None, on_unsorted: str = "error") -> None:
        super().__init__(path, chunk_size=chunk_size)
        forced = geometry_from_options(geometry, width, height)
        self._drop = check_on_unsorted(on_unsorted)
        with open(self.path, "rb") as f:
            entries, offset = read_header(f, self.path)
            type_size = f.read(2)
        if not entries:
            raise EventFormatError("not a Prophesee DAT file: no '%' header", path=self.path,
                                   offset=0)
        if len(type_size) < 2:
            raise EventFormatError("truncated DAT file: no event type/size bytes after the "
                                   "header", path=self.path, offset=offset)
        self.event_type, self.event_size = type_size[0], type_size[1]
        if self.event_size != 8:
            raise EventFormatError(f"DAT event size {self.event_size} is not 8 (only CD events "
                                   "of 8 bytes are supported)", path=self.path, offset=offset + 1)
        self.data_offset = offset + 2
        self.header = entries
        #: ``% T0`` of the header (us), added to every time (0 when absent).
        self.t0_us = header_t0(entries, self.path)
        values = {k: v for k, v in entries}
        found = None
        if "width" in values and "height" in values:
            found = _geometry(values["width"], values["height"], self.path)
        elif "geometry" in values:
            m = re.fullmatch(r"(\d+)\s*x\s*(\d+)", values["geometry"])
            if m:
                found = _geometry(m.group(1), m.group(2), self.path)
        self._geometry = forced or found
        if self._geometry is None:
            raise EventFormatError("the DAT header gives no sensor size; pass geometry= (or "
                                   "width=, height=)", path=self.path)
        size = os.path.getsize(self.path) - self.data_offset
        if size % 8:
            raise EventFormatError(f"truncated DAT file: {size} bytes of events is not a "
                                   "multiple of 8", path=self.path,
                                   offset=self.data_offset + size - size % 8)
        self.num_records = size // 8
        self._state = K.new_state()

    @property
    def geometry(self) -> SensorGeometry:
        return self._geometry

    @property
    def metadata(self) -> dict[str, Any]:
        md = super().metadata
        md["t0_us"] = self.t0_us
        return md

    def _chunks(self) -> Iterator[np.ndarray]:
        return _shifted(_at_least_one(self._dat_chunks(), self.path, lambda: None), self.t0_us,
                        self.path)

    def _dat_chunks(self) -> Iterator[np.ndarray]:
        self._state = state = K.new_state()  # S_HIGH_RAW: last raw t, S_LOOPS: 32-bit wraps
        g = self._geometry
        index = 0
        with open(self.path, "rb") as f:
            f.seek(self.data_offset)
            while True:
                raw = np.fromfile(f, dtype="<u4", count=2 * self.chunk_size)
                if raw.size == 0:
                    break
                raw = raw.reshape(-1, 2)
                t32 = raw[:, 0].astype(np.int64)
                data = raw[:, 1]
                prev = np.empty_like(t32)
                prev[0] = state[K.S_HIGH_RAW] if index else t32[0]
                prev[1:] = t32[:-1]
                loops = state[K.S_LOOPS] + np.cumsum(prev - t32 > (1 << 31))
                state[K.S_HIGH_RAW] = t32[-1]
                state[K.S_LOOPS] = loops[-1]
                p = (data >> 28) & 0xF
                bad_p = np.flatnonzero(p > 1)
                if bad_p.size:
                    raise EventFormatError(f"event {index + int(bad_p[0])} has polarity "
                                           f"{int(p[bad_p[0]])} (corrupt data)", path=self.path,
                                           offset=self.data_offset + 8 * (index + int(bad_p[0])))
                ev = np.empty(raw.shape[0], dtype=EVENT_DTYPE)
                ev["t"] = t32 + (loops << 32)
                ev["x"] = data & 0x3FFF
                ev["y"] = (data >> 14) & 0x3FFF
                ev["p"] = p
                kept, err, k = order_and_bounds(ev, g, self._drop, state)
                if err:
                    what = ("timestamps are not sorted (open with on_unsorted='drop' to drop "
                            "such events; CLI: --on-unsorted drop)" if err == K.ERR_UNSORTED
                            else f"event outside the {g} sensor")
                    raise EventFormatError(f"event {index + k}: {what}", path=self.path,
                                           offset=self.data_offset + 8 * (index + k))
                index += raw.shape[0]
                if kept.shape[0]:
                    yield kept

    @property
    def dropped(self) -> int:
        """Events dropped by ``on_unsorted="drop"`` in the last pass."""
        return int(self._state[K.S_DROPPED])


def _same_events(mine: np.ndarray, theirs: Any) -> bool:
    if len(mine) != len(theirs.x):
        return False
    return bool(np.array_equal(mine["t"], np.asarray(theirs.timestamp).astype(np.int64))
                and np.array_equal(mine["x"], theirs.x) and np.array_equal(mine["y"], theirs.y)
                and np.array_equal(mine["p"], theirs.polarity))


def open_raw(path: str | os.PathLike[str], *, chunk_size: int = DEFAULT_CHUNK_SIZE,
             **options: Any) -> RawEventStream:
    """Open a Prophesee RAW (EVT 3.0 / 2.0) file as an :class:`~evslip.io.stream.EventStream`.

    Options: ``geometry`` (or ``width`` + ``height``), ``on_unsorted`` ("error" / "drop"),
    ``decoder`` ("auto" / "evt3" / "evslip", EVT 3.0 only: the MIT ``evt3`` package or
    evslip's kernel; "auto" is evslip's kernel, the faster of the two here).

    Raises
    ------
    EventFormatError
        No header or event format, unsupported format, unknown size, corrupt or truncated
        words (with the byte offset), unsorted events, events outside the sensor.

    Examples
    --------
    >>> ea = open_raw("recording.raw").read_all()      # doctest: +SKIP
    >>> ea.geometry                                     # doctest: +SKIP
    SensorGeometry(width=1280, height=720)
    """
    return RawEventStream(path, chunk_size=chunk_size, **options)


def open_dat(path: str | os.PathLike[str], *, chunk_size: int = DEFAULT_CHUNK_SIZE,
             **options: Any) -> DatEventStream:
    """Open a Prophesee DAT file of CD events (options as :func:`open_raw`)."""
    return DatEventStream(path, chunk_size=chunk_size, **options)


__all__ = ["CHECK_WORDS", "RAW_DECODERS", "DatEventStream", "DecoderFallbackWarning",
           "RawEventStream", "evt3_package", "header_t0", "open_dat", "open_raw", "read_header"]
