"""Shared memory through which the live view's events reach its view process.

The loop's thread writes each chunk's events and labels into a ring both processes map (one
``mmap.write`` each: a memcpy, no allocation); the view process is told, once per batch, which
ranges of it hold the new events, copies them out and acknowledges how far it has read
(an 8-byte count on a pipe, cumulative). Nothing else of the events crosses the socket.

Why: over a socket the event bytes were copied twice more on the loop's thread (``tobytes``
per chunk, then the kernel's copy in ``sendmsg`` steps of a batch), and a replay as fast as
possible met a full socket in a fifth of its windows, each such window paying a failed
system call (docs/benchmarks/view.md). The ring's pages are written in advance, so a chunk's
write never faults a page in.

Layout of the shared file: ``capacity`` event records (:data:`~evslip.core.EVENT_DTYPE`,
13 bytes each), then ``capacity`` label bytes; event ``i`` and its label sit at index ``i``.
Positions the view acknowledges are *linear* (they count every slot ever passed, a lap is
``capacity``), so a wrapped ring never makes an old acknowledgement look new.
"""

from __future__ import annotations

import mmap
import os
import struct
import tempfile
from typing import Any

from evslip.core import EVENT_DTYPE
from evslip.errors import ConfigError

__all__ = ["RingWriter", "RingReader", "DEFAULT_RING_EVENTS", "MAX_POSITION",
           "read_segments"]

#: Events the ring holds (2 Mi: 27 MiB of events and 2 MiB of labels): ~10 s at 200 k ev/s, so
#: a view process that stalls for seconds loses nothing; a replay as fast as possible
#: (~2.5 M ev/s with e-Harris) fills it in ~0.8 s, three of the view's flush periods.
DEFAULT_RING_EVENTS = 1 << 21

_ACK = struct.Struct("<Q")
_ZEROS = bytes(1 << 20)


def _granule(n: int) -> int:
    """``n`` rounded up to the mapping granularity (the labels' mapping starts at an offset
    that must be a multiple of it: ``13 * capacity`` is when ``capacity`` is)."""
    g = mmap.ALLOCATIONGRANULARITY
    return -(-n // g) * g


def _shared_file(size: int) -> int:
    """A file descriptor of ``size`` bytes of memory: ``memfd_create`` (Linux: not in
    ``/dev/shm``, whose 64 MiB a container may cap), else an unlinked temporary file."""
    if hasattr(os, "memfd_create"):
        fd = os.memfd_create("evslip-view-events", os.MFD_CLOEXEC)
    else:  # (other POSIX systems: a file in the temporary directory, gone at close)
        handle = tempfile.TemporaryFile()
        fd = os.dup(handle.fileno())
        handle.close()
    try:
        os.ftruncate(fd, size)
    except OSError:
        os.close(fd)
        raise
    return fd


class RingWriter:
    """The loop's side: :meth:`room` before a write, the two ``write`` calls, the position.

    Not thread-safe by itself: :class:`~evslip.viz.rerun_view.RerunView` writes from the
    loop's thread only and takes its flush lock where the idle thread could read the same
    fields (a wrap, a snapshot)."""

    def __init__(self, capacity: int = DEFAULT_RING_EVENTS) -> None:
        if not isinstance(capacity, int) or capacity < 1:
            raise ConfigError(f"the view's ring must hold a positive number of events, "
                              f"got {capacity!r}")
        self.capacity = _granule(capacity)
        ev_bytes = self.capacity * EVENT_DTYPE.itemsize
        self.fd = _shared_file(ev_bytes + self.capacity)
        maps: list[mmap.mmap] = []
        try:
            maps.append(mmap.mmap(self.fd, ev_bytes))
            maps.append(mmap.mmap(self.fd, self.capacity, offset=ev_bytes))
            ack_r, self.ack_w = os.pipe()
        except (OSError, ValueError):
            for mm in maps:
                mm.close()
            os.close(self.fd)
            raise
        self.events, self.labels = maps
        for mm in maps:  # (every page in now, not in a window)
            while mm.tell() < len(mm):
                mm.write(_ZEROS[:len(mm) - mm.tell()])
            mm.seek(0)
        #: The loop's two copies (bound once: they run every chunk).
        self.write_events, self.write_labels = self.events.write, self.labels.write
        os.set_blocking(ack_r, False)
        self._ack = ack_r
        #: Index of the next write in the ring, and the linear position of index 0 (the lap).
        self.p = 0
        self.lap = 0
        #: Linear position the view process has acknowledged (read everything before it).
        self.consumed = 0
        #: Writes end before this index (the ring's end, or what the view has not read yet).
        self.end = self.capacity
        #: Index ranges written since the last :meth:`take` (a wrap closes one).
        self.segments: list[tuple[int, int]] = []
        self.start = 0

    @property
    def written(self) -> int:
        """Linear position after the last write."""
        return self.lap + self.p

    def poll(self) -> None:
        """Read the view process's acknowledgements (without waiting): frees what it read."""
        try:
            data = os.read(self._ack, 1 << 12)
        except BlockingIOError:
            return
        except OSError:  # (closed: nothing more will be freed)
            return
        if len(data) >= _ACK.size:  # (writes of 8 bytes are atomic: whole records only)
            self.consumed = max(self.consumed, _ACK.unpack_from(data, len(data) - _ACK.size)[0])
        self._set_end()

    def _set_end(self) -> None:
        self.end = min(self.capacity, self.consumed + self.capacity - self.lap)

    def room(self, n: int) -> bool:
        """Make room for ``n`` events at :attr:`p` (wrapping to the ring's start when its end
        is near and the start has been read); ``False``: no room (the view is behind, or a
        chunk larger than the ring), the chunk is dropped."""
        if self.p + n <= self.end:
            return True
        if n > self.capacity or self.p + n <= self.capacity:
            return False  # (the view has not read what follows yet)
        if self.consumed < self.lap + n:  # the start of the next lap is not read yet
            return False
        if self.p > self.start:
            self.segments.append((self.start, self.p))
        self.lap += self.capacity  # (the tail after p stays unused this lap)
        self.p = self.start = 0
        self.events.seek(0)
        self.labels.seek(0)
        self._set_end()
        return self.p + n <= self.end

    def take(self) -> tuple[list[tuple[int, int]], int]:
        """The index ranges written since the last take, and the linear position they end at
        (what the view process acknowledges once it has read them)."""
        p = self.p  # (read once: the loop's tap may move it meanwhile, when the idle thread
        # takes; what is before any value it reads is written)
        segments = self.segments
        if p > self.start:
            segments.append((self.start, p))
        self.segments, self.start = [], p
        return segments, self.lap + p

    def spec(self) -> dict[str, int]:
        """What the view process needs to map the ring (the descriptors it inherits)."""
        return {"fd": self.fd, "ack_fd": self.ack_w, "capacity": self.capacity}

    def close(self) -> None:
        for mm in (self.events, self.labels):
            mm.close()
        for fd in (self.fd, self._ack, self.ack_w):
            try:
                os.close(fd)
            except OSError:
                pass

    def close_child_ends(self) -> None:
        """(After the view process started with them) the descriptors only it needs."""
        try:
            os.close(self.ack_w)
        except OSError:
            pass
        self.ack_w = -1


class RingReader:
    """The view process's side: copies ranges out, acknowledges them."""

    def __init__(self, fd: int, ack_fd: int, capacity: int) -> None:
        self.capacity = capacity
        ev_bytes = capacity * EVENT_DTYPE.itemsize
        self.events = mmap.mmap(fd, ev_bytes, access=mmap.ACCESS_READ)
        self.labels = mmap.mmap(fd, capacity, offset=ev_bytes, access=mmap.ACCESS_READ)
        os.close(fd)
        self.ack_fd = ack_fd
        os.set_blocking(ack_fd, False)

    def read(self, segments: list[tuple[int, int]], labelled: bool
             ) -> tuple[bytes, bytes | None]:
        """The events (and labels) of ``segments`` as bytes (copies: the ring is reused once
        they are acknowledged)."""
        size = EVENT_DTYPE.itemsize
        ev = b"".join(self.events[a * size:b * size] for a, b in segments)
        lab = b"".join(self.labels[a:b] for a, b in segments) if labelled else None
        return ev, lab

    def ack(self, position: int) -> None:
        """Tell the writer everything before linear ``position`` has been read (a full pipe:
        skipped, the next acknowledgement covers this one)."""
        try:
            os.write(self.ack_fd, _ACK.pack(position))
        except (BlockingIOError, BrokenPipeError, OSError):
            pass

    def close(self) -> None:
        self.events.close()
        self.labels.close()
        try:
            os.close(self.ack_fd)
        except OSError:
            pass


def read_segments(spec: Any, capacity: int) -> list[tuple[int, int]] | None:
    """``spec`` as a list of ``(a, b)`` index ranges inside a ring of ``capacity``, disjoint
    and ``capacity`` events in all at most (what a writer names between two takes: one wrap
    at most), or ``None`` when it is not one (a malformed message: overlapping ranges could
    make the reader copy the ring over and over)."""
    if not isinstance(spec, list) or len(spec) > 8:
        return None
    out = []
    for item in spec:
        if not (isinstance(item, list) and len(item) == 2
                and all(isinstance(v, int) and not isinstance(v, bool) for v in item)):
            return None
        a, b = item
        if not 0 <= a <= b <= capacity:
            return None
        out.append((a, b))
    ordered = sorted(out)
    if any(b0 > a1 for (_, b0), (a1, _) in zip(ordered, ordered[1:], strict=False)):
        return None
    return out


#: Largest linear position an acknowledgement carries (an unsigned 64-bit count).
MAX_POSITION = (1 << 64) - 1
