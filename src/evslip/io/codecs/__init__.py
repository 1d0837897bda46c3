"""Stateful decoders of packed event encodings (Prophesee EVT 2.0 / 3.0, iniVation libcaer).

Each decoder keeps its state (time high bits and wrap-arounds, current row / column, vector
base and polarity, last timestamp) between calls, so a stream fed in any pieces - file
chunks or ROS ``event_camera_msgs/EventPacket`` messages - decodes to the same events.
The hot loops are the numba kernels of :mod:`evslip.io.codecs._kernels`.

Encodings (layouts as in ros-event-camera/event_camera_codecs and Prophesee's format docs):

``evt3``
    16-bit words; time is the camera's 24-bit microsecond clock, unwrapped. A ROS packet's
    ``time_base`` is not used (as in event_camera_codecs): ``t`` is sensor time.
``evt2``
    32-bit words (RAW files only).
``libcaer_cmp``
    16-bit words; ``t = (time_base + 500) // 1000 + offset`` (``time_base`` in ns since the
    epoch, rounded to the nearest microsecond as every finer time evslip reads; the offset
    restarting in each packet).
``libcaer``
    8-byte libcaer polarity events; ``t = (time_base + 500) // 1000 + ts``.

Examples
--------
>>> import numpy as np
>>> from evslip.core import SensorGeometry
>>> dec = make_decoder("evt3", SensorGeometry(640, 480))
>>> words = np.array([0x8000, 0x6010, 0x0005, 0x2807], dtype="<u2")  # t=16 us, y=5, x=7 ON
>>> dec.decode(words).tolist()
[(16, 7, 5, 1)]
"""

from __future__ import annotations

from collections.abc import Iterator

import numpy as np

from evslip.core import EVENT_DTYPE, SensorGeometry, empty_events
from evslip.errors import EventFormatError
from evslip.io.codecs import _kernels as K
from evslip.io.common import check_on_unsorted as _check_on_unsorted

#: Encodings :func:`make_decoder` knows.
ENCODINGS = ("evt3", "evt2", "libcaer_cmp", "libcaer")

#: Events decoded per kernel call (the decoders' output buffer; bounds memory).
DEFAULT_BUFFER_EVENTS = 1 << 18

_ERRORS = {
    K.ERR_UNSORTED: "timestamps are not sorted",
    K.ERR_BAD_CODE: "unknown word type (corrupt data)",
    K.ERR_OUTSIDE: "event outside the sensor",
    K.ERR_BAD_FIELD: "field out of range (corrupt data)",
}


def check_on_unsorted(value: str) -> bool:
    """``True`` for ``on_unsorted="drop"``, ``False`` for ``"error"``; anything else is a ConfigError."""
    return _check_on_unsorted(value) == "drop"


class PacketDecoder:
    """Base class: decode buffers of one encoding into event chunks, keeping state.

    Parameters
    ----------
    geometry:
        Sensor size; events outside it are an :class:`EventFormatError`.
    on_unsorted:
        ``"error"`` (default): an event older than the one before is an
        :class:`EventFormatError`; ``"drop"``: such events are dropped and counted in
        :attr:`dropped`.
    path:
        Named in errors.
    buffer_events:
        Size of the output buffer of one kernel call.
    """

    encoding = "?"
    word_dtype = np.dtype("<u2")
    #: Bytes per word (the unit of ``offset`` in errors).
    word_size = 2
    resets_time_per_packet = False

    def __init__(self, geometry: SensorGeometry, *, on_unsorted: str = "error",
                 path: str | None = None, buffer_events: int = DEFAULT_BUFFER_EVENTS) -> None:
        self.geometry = geometry
        self.drop = check_on_unsorted(on_unsorted)
        self.path = path
        self.state = K.new_state()
        self._cap = max(int(buffer_events), 64)
        self._buf = np.empty(self._cap, dtype=EVENT_DTYPE)

    # ---- statistics
    @property
    def triggers(self) -> int:
        """External trigger events skipped so far."""
        return int(self.state[K.S_TRIGGERS])

    @property
    def trigger_rising(self) -> int:
        return int(self.state[K.S_TRIG_RISE])

    @property
    def trigger_t_sum(self) -> int:
        """Sum of the skipped triggers' timestamps (us), for cross-checks."""
        return int(self.state[K.S_TRIG_T_SUM])

    @property
    def dropped(self) -> int:
        """Events dropped by ``on_unsorted="drop"``."""
        return int(self.state[K.S_DROPPED])

    @property
    def skipped_before_time(self) -> int:
        """Events seen before the stream's time was known (skipped)."""
        return int(self.state[K.S_NO_TIME])

    @property
    def words(self) -> int:
        """Words consumed so far."""
        return int(self.state[K.S_WORDS])

    # ---- decoding
    def _as_words(self, data: bytes | bytearray | memoryview | np.ndarray, offset: int | None,
                  message_index: int | None) -> np.ndarray:
        arr = np.frombuffer(data, dtype=np.uint8) if not isinstance(data, np.ndarray) else data
        if arr.dtype == self.word_dtype:
            return arr
        arr = arr.view(np.uint8) if arr.dtype != np.uint8 else arr
        usable = arr.shape[0] - arr.shape[0] % self.word_size
        if usable != arr.shape[0]:
            raise EventFormatError(
                f"{self.encoding}: {arr.shape[0]} bytes is not a whole number of "
                f"{self.word_size}-byte words (truncated)", path=self.path,
                offset=None if offset is None else offset + usable, message_index=message_index)
        return arr.view(self.word_dtype)

    def _call(self, words: np.ndarray, i: int, cols: tuple, n0: int, time_base_us: int) -> tuple:
        """One kernel call: decode ``words[i:]`` into ``cols`` from slot ``n0``."""
        raise NotImplementedError

    def _error(self, err: int, err_i: int, words: np.ndarray, offset: int | None,
               message_index: int | None) -> EventFormatError:
        at = None if offset is None else offset + err_i * self.word_size
        return EventFormatError(
            f"{self.encoding}: {_ERRORS.get(err, 'corrupt data')} at word {err_i} "
            f"(0x{int(np.asarray(words[err_i]).ravel()[0]):x})"
            + (" (open with on_unsorted='drop' to drop such events; CLI: --on-unsorted drop)"
               if err == K.ERR_UNSORTED else "")
            + (f"; sensor is {self.geometry}" if err == K.ERR_OUTSIDE else ""),
            path=self.path, offset=at, message_index=message_index)

    def start_packet(self) -> None:
        """Called before each packet's words (the libcaer encodings restart their time)."""
        if self.resets_time_per_packet:
            self.state[K.S_TIME_HIGH] = 0
            self.state[K.S_TIME_LOW] = 0

    def iter_decode(self, data, *, time_base_ns: int = 0, offset: int | None = None,
                    message_index: int | None = None) -> Iterator[np.ndarray]:
        """Decode one buffer, yielding event arrays of at most ``buffer_events`` (copies).

        ``offset`` is the byte offset of ``data`` in its file and ``message_index`` the bag
        message it came from; both only serve error messages.
        """
        words = self._as_words(data, offset, message_index)
        self.start_packet()
        time_base_us = (int(time_base_ns) + 500) // 1000  # rounded, halves upward
        buf = self._buf
        cols = (buf["t"], buf["x"], buf["y"], buf["p"])
        i = 0
        n_words = words.shape[0]
        while i < n_words:
            i, n, err, err_i = self._call(words, i, cols, 0, time_base_us)
            if err != K.ERR_NONE:
                raise self._error(err, err_i, words, offset, message_index)
            if n:
                yield buf[:n].copy()

    def decode(self, data, *, time_base_ns: int = 0, offset: int | None = None,
               message_index: int | None = None) -> np.ndarray:
        """Decode one buffer into one event array."""
        parts = list(self.iter_decode(data, time_base_ns=time_base_ns, offset=offset,
                                      message_index=message_index))
        if not parts:
            return empty_events(0)
        return parts[0] if len(parts) == 1 else np.concatenate(parts)


class Evt3Decoder(PacketDecoder):
    """Prophesee EVT 3.0 (see :func:`evslip.io.codecs._kernels.evt3_decode`)."""

    encoding = "evt3"

    def _call(self, words, i, cols, n0, time_base_us):
        g = self.geometry
        return K.evt3_decode(words, i, *cols, n0, g.width, g.height, self.drop, self.state)


class Evt2Decoder(PacketDecoder):
    """Prophesee EVT 2.0 (see :func:`evslip.io.codecs._kernels.evt2_decode`)."""

    encoding = "evt2"
    word_dtype = np.dtype("<u4")
    word_size = 4

    def _call(self, words, i, cols, n0, time_base_us):
        g = self.geometry
        return K.evt2_decode(words, i, *cols, n0, g.width, g.height, self.drop, self.state)


class LibcaerCmpDecoder(PacketDecoder):
    """iniVation ``libcaer_cmp`` packets (see :func:`evslip.io.codecs._kernels.libcaer_cmp_decode`)."""

    encoding = "libcaer_cmp"
    resets_time_per_packet = True

    def _call(self, words, i, cols, n0, time_base_us):
        g = self.geometry
        return K.libcaer_cmp_decode(words, i, *cols, n0, g.width, g.height, self.drop,
                                    time_base_us, self.state)


class LibcaerDecoder(PacketDecoder):
    """iniVation ``libcaer`` packets of 8-byte polarity events."""

    encoding = "libcaer"
    word_dtype = np.dtype("<u4")
    word_size = 8
    resets_time_per_packet = True

    def _as_words(self, data, offset, message_index):
        arr = np.frombuffer(data, dtype=np.uint8) if not isinstance(data, np.ndarray) else data
        arr = arr.view(np.uint8)
        if arr.shape[0] % 8:
            raise EventFormatError(
                f"libcaer: {arr.shape[0]} bytes is not a whole number of 8-byte events "
                "(truncated)", path=self.path, message_index=message_index,
                offset=None if offset is None else offset + arr.shape[0] - arr.shape[0] % 8)
        return arr.view("<u4").reshape(-1, 2)

    def _call(self, words, i, cols, n0, time_base_us):
        g = self.geometry
        return K.libcaer_decode(words, i, *cols, n0, g.width, g.height, self.drop,
                                time_base_us, self.state)


class ChunkFiller:
    """Decode straight into event chunks of exactly ``chunk_size`` events (the last: fewer).

    The kernels write into the chunk being filled, so there is no per-call copy and no
    re-cutting; a chunk has ``VECTOR_ROOM - 1`` spare slots, whose overflow starts the next
    chunk. ``feed`` returns the chunks completed by one buffer, ``flush`` the rest.

    Parameters
    ----------
    decoder:
        A :class:`PacketDecoder` (its state carries over, as with ``iter_decode``).
    chunk_size:
        Events per chunk.
    """

    def __init__(self, decoder: PacketDecoder, chunk_size: int) -> None:
        self.decoder = decoder
        self.size = max(int(chunk_size), 1)
        self._new(0)

    def _new(self, carry: int) -> None:
        old = getattr(self, "chunk", None)
        self.chunk = np.empty(self.size + K.VECTOR_ROOM - 1, dtype=EVENT_DTYPE)
        self.cols = (self.chunk["t"], self.chunk["x"], self.chunk["y"], self.chunk["p"])
        if carry:
            self.chunk[:carry] = old[self.size:self.size + carry]
        self.n = carry

    def feed(self, data, *, time_base_ns: int = 0, offset: int | None = None,
             message_index: int | None = None, starts: np.ndarray | None = None,
             new_packet: bool = True) -> list[np.ndarray]:
        """Decode one buffer; returns the chunks it completed.

        ``starts``: word index where each of several concatenated messages begins (the
        first message being ``message_index``), to name the right message in errors.
        """
        dec = self.decoder
        words = dec._as_words(data, offset, message_index)
        if new_packet:
            dec.start_packet()
        time_base_us = (int(time_base_ns) + 500) // 1000  # rounded, halves upward
        done = []
        i, nw = 0, words.shape[0]
        while i < nw:
            i, self.n, err, err_i = dec._call(words, i, self.cols, self.n, time_base_us)
            if err != K.ERR_NONE:
                index = message_index
                if starts is not None and message_index is not None:
                    k = int(np.searchsorted(starts, err_i, side="right")) - 1
                    index, err_i = message_index + k, err_i - int(starts[k])
                    words = words[int(starts[k]):]
                raise dec._error(err, err_i, words, offset, index)
            while self.n >= self.size:  # (tiny chunk sizes: a vector can fill several)
                done.append(self.chunk[:self.size])
                self._new(self.n - self.size)
        return done

    def push(self, events: np.ndarray) -> list[np.ndarray]:
        """Append already decoded and checked events; returns the chunks they completed."""
        done = []
        k = 0
        while k < events.shape[0]:
            take = min(self.size - self.n, events.shape[0] - k)
            self.chunk[self.n:self.n + take] = events[k:k + take]
            self.n += take
            k += take
            if self.n == self.size:
                done.append(self.chunk[:self.size])
                self._new(0)
        return done

    def flush(self) -> np.ndarray | None:
        """The last, partial chunk (``None`` when empty)."""
        if not self.n:
            return None
        out = self.chunk[:self.n]
        self._new(0)
        return out


def order_and_bounds(events: np.ndarray, geometry: SensorGeometry, drop: bool,
                     state: np.ndarray) -> tuple[np.ndarray, int, int]:
    """The kernels' order and bounds policy, for events built with numpy.

    Returns ``(kept_events, error_code, error_index)``: error ``ERR_UNSORTED`` (policy
    "error") or ``ERR_OUTSIDE`` at the first offending event (index into ``events``), else
    ``ERR_NONE``. ``state[S_LAST_T]`` and ``state[S_DROPPED]`` are updated.
    """
    if events.shape[0] == 0:
        return events, K.ERR_NONE, -1
    t = events["t"]
    last = state[K.S_LAST_T]
    running = np.maximum.accumulate(np.maximum(t, last))
    prev = np.empty_like(running)
    prev[0] = last
    prev[1:] = running[:-1]
    older = t < prev
    outside = (events["x"] >= geometry.width) | (events["y"] >= geometry.height)
    if drop:
        outside &= ~older
    else:
        bad = np.flatnonzero(older | outside)
        if bad.size:
            i = int(bad[0])
            return events[:0], (K.ERR_UNSORTED if older[i] else K.ERR_OUTSIDE), i
    bad_out = np.flatnonzero(outside)
    if bad_out.size:
        return events[:0], K.ERR_OUTSIDE, int(bad_out[0])
    n_old = int(np.count_nonzero(older))
    if n_old:
        state[K.S_DROPPED] += n_old
        events = events[~older]
    if events.shape[0]:
        state[K.S_LAST_T] = int(events["t"][-1])
    return events, K.ERR_NONE, -1


_DECODERS: dict[str, type[PacketDecoder]] = {
    "evt3": Evt3Decoder,
    "evt2": Evt2Decoder,
    "libcaer_cmp": LibcaerCmpDecoder,
    "libcaer": LibcaerDecoder,
}


def make_decoder(encoding: str, geometry: SensorGeometry, *, on_unsorted: str = "error",
                 path: str | None = None, buffer_events: int = DEFAULT_BUFFER_EVENTS
                 ) -> PacketDecoder:
    """A fresh decoder for ``encoding`` (one of :data:`ENCODINGS`).

    Raises
    ------
    EventFormatError
        The encoding is not supported.
    """
    cls = _DECODERS.get(encoding)
    if cls is None:
        raise EventFormatError(f"event encoding {encoding!r} is not supported; supported: "
                               f"{', '.join(ENCODINGS)}", path=path)
    return cls(geometry, on_unsorted=on_unsorted, path=path, buffer_events=buffer_events)


__all__ = [
    "ChunkFiller",
    "DEFAULT_BUFFER_EVENTS",
    "ENCODINGS",
    "Evt2Decoder",
    "Evt3Decoder",
    "LibcaerCmpDecoder",
    "LibcaerDecoder",
    "PacketDecoder",
    "make_decoder",
    "order_and_bounds",
]
