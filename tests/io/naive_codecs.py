"""Plain-Python twins of the kernels in ``evslip.io.codecs._kernels`` (slow, obviously correct).

Each twin decodes a whole stream with ordinary Python integers and returns events *as the
camera produced them* (no sort-order policy), as a list of ``(t, x, y, p)`` tuples, plus the
external triggers as ``(t, edge)``. ``naive_drop`` applies the ``on_unsorted="drop"`` policy,
so the kernels can be compared with the twins on streams whose time steps back.
"""

from __future__ import annotations

import struct


def naive_drop(events):
    """Keep events not older than the newest event kept before them."""
    kept, newest = [], None
    for ev in events:
        if newest is None or ev[0] >= newest:
            kept.append(ev)
            newest = ev[0]
    return kept


def naive_evt3(words, width, height):
    """Prophesee EVT 3.0 (16-bit words)."""
    events, triggers = [], []
    time_high = time_low = loops = 0
    last_high = None
    have_time = False
    y = base_x = pol = 0
    for w in (int(v) for v in words):
        code, payload = w >> 12, w & 0xFFF
        if code == 0x8:  # TIME_HIGH
            if last_high is not None and last_high - payload > 2048:
                loops += 1
            last_high = payload
            time_high = loops * (1 << 24) + payload * (1 << 12)
            have_time = True  # the time low starts at 0 (as OpenEB, faery, evt3)
        elif code == 0x6:  # TIME_LOW
            time_low = payload
            if last_high is not None:
                have_time = True
        elif code == 0x0:  # ADDR_Y
            y = payload & 0x7FF
        elif code == 0x2:  # ADDR_X: one event
            if have_time:
                x = payload & 0x7FF
                events.append((time_high + time_low, x, y, payload >> 11))
        elif code == 0x3:  # VECT_BASE_X
            base_x, pol = payload & 0x7FF, payload >> 11
        elif code in (0x4, 0x5):  # VECT_12 / VECT_8
            nbits = 12 if code == 0x4 else 8
            for k in range(nbits):
                if have_time and payload & (1 << k):
                    events.append((time_high + time_low, base_x + k, y, pol))
            base_x += nbits
        elif code == 0xA:  # EXT_TRIGGER
            if have_time:
                triggers.append((time_high + time_low, payload & 1))
        elif code in (0x7, 0x9, 0xE, 0xF):
            pass
        else:
            raise ValueError(f"bad code {code}")
    return events, triggers


def naive_evt2(words, width, height):
    """Prophesee EVT 2.0 (32-bit words)."""
    events, triggers = [], []
    high = loops = 0
    last_high = None
    for w in (int(v) for v in words):
        code = w >> 28
        if code in (0, 1):
            if last_high is not None:
                t = high + ((w >> 22) & 0x3F)
                events.append((t, (w >> 11) & 0x7FF, w & 0x7FF, code))
        elif code == 0x8:
            v = w & 0xFFFFFFF
            if last_high is not None and last_high - v > (1 << 27):
                loops += 1
            last_high = v
            high = loops * (1 << 34) + v * 64
        elif code == 0xA:
            if last_high is not None:
                triggers.append((high + ((w >> 22) & 0x3F), w & 1))
        elif code in (0xE, 0xF):
            pass
        else:
            raise ValueError(f"bad code {code}")
    return events, triggers


def naive_libcaer_cmp(packets):
    """``libcaer_cmp``: ``packets`` is a list of ``(time_base_ns, words)``."""
    events = []
    x = base_y = pol = 0
    for time_base_ns, words in packets:
        high = low = 0
        base_us = (time_base_ns + 500) // 1000  # rounded to the nearest us, halves up
        for w in (int(v) for v in words):
            code, payload = w >> 12, w & 0xFFF
            if code == 0:
                high = payload << 12
            elif code == 1:
                low = payload
            elif code == 2:
                x = payload & 0x7FF
            elif code == 3:
                events.append((base_us + (high | low), x, payload & 0x7FF, payload >> 11))
            elif code == 4:
                base_y, pol = payload & 0x7FF, payload >> 11
            elif code in (5, 6):
                nbits = 8 if code == 5 else 12
                for k in range(nbits):
                    if payload & (1 << k):
                        events.append((base_us + (high | low), x, base_y + k, pol))
                base_y += nbits
            else:
                raise ValueError(f"bad code {code}")
    return events


def naive_libcaer(packets):
    """``libcaer``: ``packets`` is a list of ``(time_base_ns, bytes)`` of 8-byte events."""
    events = []
    for time_base_ns, data in packets:
        rollover = 0
        last_ts = 0
        for off in range(0, len(data), 8):
            word, ts = struct.unpack_from("<Ii", data, off)
            if ts < last_ts:
                rollover += 1 << 31
            last_ts = ts
            events.append(((time_base_ns + 500) // 1000 + rollover + ts, (word >> 17) & 0x7FFF,
                           (word >> 2) & 0x7FFF, (word >> 1) & 1))
    return events


class _CdrReader:
    """Minimal little-endian CDR reader: alignment is relative to the end of the 4-byte
    encapsulation header."""

    def __init__(self, raw: bytes) -> None:
        assert raw[:2] == b"\x00\x01", "only CDR little endian"
        self.raw = raw
        self.pos = 4

    def _take(self, fmt: str, size: int):
        self.pos += (-(self.pos - 4)) % size
        (value,) = struct.unpack_from("<" + fmt, self.raw, self.pos)
        self.pos += size
        return value

    def u8(self):
        return self._take("B", 1)

    def u16(self):
        return self._take("H", 2)

    def u32(self):
        return self._take("I", 4)

    def i32(self):
        return self._take("i", 4)

    def string(self):
        n = self.u32()
        s = self.raw[self.pos:self.pos + n - 1].decode()
        self.pos += n
        return s


def naive_dvs_cdr(raw: bytes):
    """A ROS 2 dvs_msgs/EventArray: ``(width, height, events)``."""
    r = _CdrReader(raw)
    r.i32()
    r.u32()
    r.string()
    height, width, n = r.u32(), r.u32(), r.u32()
    events = []
    for _ in range(n):
        x, y = r.u16(), r.u16()
        sec, nsec = r.i32(), r.u32()
        p = r.u8()
        events.append((sec * 1_000_000 + (nsec + 500) // 1000, x, y, p))  # rounded
    return width, height, events


def naive_dvs_ros1(raw: bytes):
    """A ROS 1 dvs_msgs/EventArray: ``(width, height, events)``."""
    _seq, _sec, _nsec, slen = struct.unpack_from("<IIII", raw, 0)
    pos = 16 + slen
    height, width, n = struct.unpack_from("<III", raw, pos)
    pos += 12
    events = []
    for _ in range(n):
        x, y, sec, nsec, p = struct.unpack_from("<HHIIB", raw, pos)
        pos += 13
        events.append((sec * 1_000_000 + (nsec + 500) // 1000, x, y, p))  # rounded
    return width, height, events


def naive_evt3_scan(words):
    """``(triggers, rising, first_undefined_index or -1)`` of EVT 3.0 words (``evt3_scan``)."""
    triggers = rising = 0
    for i, w in enumerate(int(v) for v in words):
        code = w >> 12
        if code == 0xA:
            triggers += 1
            rising += w & 1
        elif code in (0x1, 0xB, 0xC, 0xD):
            return triggers, rising, i
    return triggers, rising, -1


def naive_columns(events, width, height):
    """``columns_decode`` with the drop policy: the events inside the sensor, in order, or
    ``"error"`` at the first one outside it or with a bad polarity."""
    for t, x, y, p in events:
        if t < 0 or p > 1 or x >= width or y >= height:
            return "error"
    return naive_drop(events)
