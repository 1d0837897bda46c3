"""Numba kernels decoding packed event words and serialized event messages.

Every kernel works on one buffer and an explicit ``state`` array (int64) that carries what
must survive buffer boundaries (time high bits, current row / column, vector base, the last
timestamp emitted...), so decoding a stream in pieces gives the same events as decoding it
whole. Kernels write into caller-provided column arrays ``out_t, out_x, out_y, out_p`` from
index ``n0`` and stop early, without consuming the word, when fewer than ``VECTOR_ROOM`` slots
are left, so the output buffer never overflows. They return
``(next_index, n_out, error_code, error_index)``; ``error_code`` is one of the ``ERR_*``
constants and ``error_index`` the word (or event) where decoding stopped on an error.

The plain-Python twins live in ``tests/io/naive_codecs.py``.
"""

from __future__ import annotations

import numpy as np
from numba import njit

#: Free output slots a kernel needs before decoding one more word (a 12-bit vector).
VECTOR_ROOM = 12

ERR_NONE = 0
ERR_UNSORTED = 1  # a timestamp older than the last emitted one (policy "error")
ERR_BAD_CODE = 2  # a word type the format does not define: corrupt data
ERR_OUTSIDE = 3  # an event outside the sensor geometry
ERR_BAD_FIELD = 4  # a field out of its range (polarity byte, nanoseconds...)

# ---- state layout shared by the word decoders (indices into the int64 state array)
S_TIME_HIGH = 0  # high time bits already shifted in place, including wrap-around loops
S_TIME_LOW = 1  # low time bits
S_HIGH_RAW = 2  # last raw time-high field (to detect the wrap-around)
S_LOOPS = 3  # number of wrap-arounds of the time-high counter
S_HAS_HIGH = 4  # a time-high word was seen
S_VALID = 5  # time is known (EVT3: once a time high is seen; the time low starts at 0)
S_ROW = 6  # EVT3: current y; libcaer_cmp: current x
S_BASE = 7  # vector base (EVT3: x, libcaer_cmp: y)
S_POL = 8  # vector polarity
S_LAST_T = 9  # last emitted timestamp (us); -2**63 before the first
S_DROPPED = 10  # events dropped because older than the last kept one (policy "drop")
S_TRIGGERS = 11  # external trigger events seen (skipped)
S_TRIG_RISE = 12  # of which rising edges
S_TRIG_T_SUM = 13  # sum of trigger timestamps (us), for cross-checks with other decoders
S_NO_TIME = 14  # events seen before the time was known (skipped, as other decoders do)
S_OTHERS = 15  # OTHERS / CONTINUED / padding words skipped
S_WORDS = 16  # words consumed so far
STATE_SIZE = 17

T_UNSET = np.int64(-(2**63))


def new_state() -> np.ndarray:
    """A fresh decoder state."""
    st = np.zeros(STATE_SIZE, dtype=np.int64)
    st[S_LAST_T] = T_UNSET
    return st


@njit(cache=True, inline="always")
def _order(t, last_t, drop):
    """0 keep, 1 drop, 2 error."""
    if t >= last_t:
        return 0
    if drop:
        return 1
    return 2


@njit(cache=True, inline="always")
def _emit(t, x, y, p, width, height, drop, out_t, out_x, out_y, out_p, n, last_t, dropped):
    """Check one event (sensor bounds, then order) and write it at ``n``.

    Returns ``(err, n, last_t, dropped)`` updated; ``err`` is ``ERR_OUTSIDE``,
    ``ERR_UNSORTED`` or 0 (kept, or dropped and counted).
    """
    if x >= width or y >= height:
        return ERR_OUTSIDE, n, last_t, dropped
    o = _order(t, last_t, drop)
    if o == 2:
        return ERR_UNSORTED, n, last_t, dropped
    if o == 1:
        return 0, n, last_t, dropped + 1
    out_t[n] = t
    out_x[n] = x
    out_y[n] = y
    out_p[n] = p
    return 0, n + 1, t, dropped


# Not inline="always": numba's IR inlining of this helper's loops made evt3_decode 4x slower
# (numba 0.68); as a plain call LLVM inlines it, and the kernels keep their speed.
@njit(cache=True)
def _emit_vector(t, mask, nbits, x0, y0, along_y, p, width, height, drop, out_t, out_x,
                 out_y, out_p, n, last_t, dropped):
    """Check and write the events of a vector word: one at ``base + k`` for each set bit
    ``k < nbits`` of ``mask``, the base being ``y0`` (``along_y``) or ``x0``, at time ``t``.

    The order is checked before the bounds (as for one event, an error writes nothing).
    Returns ``(err, n, last_t, dropped)`` like :func:`_emit`.
    """
    o = _order(t, last_t, drop)
    if o == 2:
        return ERR_UNSORTED, n, last_t, dropped
    if along_y:
        fixed, base, fixed_lim, base_lim = x0, y0, width, height
    else:
        fixed, base, fixed_lim, base_lim = y0, x0, height, width
    if fixed >= fixed_lim:
        return ERR_OUTSIDE, n, last_t, dropped
    if base + nbits > base_lim:  # rare: only then can a set bit be outside
        bad = False
        for k in range(nbits):
            if (mask >> k) & 1 and base + k >= base_lim:
                bad = True
        if bad:
            return ERR_OUTSIDE, n, last_t, dropped
    for k in range(nbits):
        if (mask >> k) & 1:
            if o == 1:
                dropped += 1
            else:
                out_t[n] = t
                out_x[n] = x0 if along_y else x0 + k
                out_y[n] = y0 + k if along_y else y0
                out_p[n] = p
                n += 1
    if o == 0:
        last_t = t
    return 0, n, last_t, dropped


@njit(cache=True, inline="always")
def _finish(st, i, n, err, last_t, dropped):
    """Save the order state and build a kernel's ``(next_index, n_out, err, err_index)``."""
    st[S_LAST_T] = last_t
    st[S_DROPPED] = dropped
    return i, n, err, i if err != 0 else -1


@njit(cache=True, inline="always")
def _finish_words(st, i0, i, n, err, last_t, dropped):
    """:func:`_finish` for the word decoders, which also count the words consumed."""
    st[S_WORDS] += i - i0
    return _finish(st, i, n, err, last_t, dropped)


@njit(cache=True, inline="always")
def _load_clock(st):
    """The wrap-around time-high counter: ``(time_high, high_raw, loops, has_high)``."""
    return st[S_TIME_HIGH], st[S_HIGH_RAW], st[S_LOOPS], st[S_HAS_HIGH]


@njit(cache=True, inline="always")
def _save_clock(st, th, high_raw, loops, has_high):
    """Save the wrap-around time-high counter of EVT 3.0 / EVT 2.0."""
    st[S_TIME_HIGH] = th
    st[S_HIGH_RAW] = high_raw
    st[S_LOOPS] = loops
    st[S_HAS_HIGH] = has_high


@njit(cache=True, inline="always")
def _load_vector(st):
    """The address state of the vector formats: ``(row, base, pol)``."""
    return st[S_ROW], st[S_BASE], st[S_POL]


@njit(cache=True, inline="always")
def _save_vector(st, row, base, pol):
    """Save the address state of the vector formats (EVT 3.0, libcaer_cmp)."""
    st[S_ROW] = row
    st[S_BASE] = base
    st[S_POL] = pol


# --------------------------------------------------------------------------- EVT 3.0
@njit(cache=True)
def evt3_decode(words, i0, out_t, out_x, out_y, out_p, n0, width, height, drop, st):
    """Decode Prophesee EVT 3.0 16-bit words ``words[i0:]``.

    Word types (bits 15..12): 0 ADDR_Y (y: bits 10..0), 2 ADDR_X (x, polarity bit 11: one
    event), 3 VECT_BASE_X (x base, polarity bit 11), 4 VECT_12 / 5 VECT_8 (valid masks of
    12 / 8 pixels from the base, which then advances by 12 / 8), 6 TIME_LOW (bits 11..0 of
    t), 8 TIME_HIGH (bits 23..12 of t), 10 EXT_TRIGGER (edge bit 0, id bits 11..8), 7 / 15
    CONTINUED, 9 padding, 14 OTHERS (skipped). Others are corrupt data. The 24-bit time wraps
    every 16.8 s: a time-high field smaller than the previous one by more than half its range
    counts as a wrap (a small step back is the sensor's jitter, not a wrap).
    """
    cap = out_t.shape[0]
    th, high_raw, loops, has_high = _load_clock(st)
    tl = st[S_TIME_LOW]
    valid = st[S_VALID]
    y, bx, pol = _load_vector(st)
    last_t, dropped = st[S_LAST_T], st[S_DROPPED]
    n = n0
    err = 0
    nw = words.shape[0]
    i = i0
    while i < nw:
        if n + 12 > cap:
            break
        w = np.int64(words[i])
        code = w >> 12
        if code == 2:  # the most frequent types first (ADDR_X, ADDR_Y, TIME_LOW)
            if valid:
                err, n, last_t, dropped = _emit(th | tl, w & 0x7FF, y, (w >> 11) & 1, width,
                                                height, drop, out_t, out_x, out_y, out_p, n,
                                                last_t, dropped)
                if err != 0:
                    break
            else:
                st[S_NO_TIME] += 1
        elif code == 0:
            y = w & 0x7FF
        elif code == 6:
            tl = w & 0xFFF
            if has_high:
                valid = 1
        elif code == 3:
            bx = w & 0x7FF
            pol = (w >> 11) & 1
        elif code == 4 or code == 5:
            nbits = 12 if code == 4 else 8
            mask = w & 0xFFF if code == 4 else w & 0xFF
            if mask != 0:
                if not valid:
                    for k in range(nbits):
                        if (mask >> k) & 1:
                            st[S_NO_TIME] += 1
                else:
                    err, n, last_t, dropped = _emit_vector(th | tl, mask, nbits, bx, y, False,
                                                           pol, width, height, drop, out_t,
                                                           out_x, out_y, out_p, n, last_t,
                                                           dropped)
                    if err != 0:
                        break
            bx += nbits
        elif code == 8:
            v = w & 0xFFF
            if has_high and v < high_raw and high_raw - v > 2048:
                loops += 1
            high_raw = v
            has_high = 1
            # the time is known from the first TIME_HIGH: its TIME_LOW may be left out when it
            # is 0 (faery writes so), and OpenEB, faery and the evt3 package keep those events
            valid = 1
            th = (loops << 24) | (v << 12)
        elif code == 10:
            if valid:
                st[S_TRIGGERS] += 1
                st[S_TRIG_RISE] += w & 1
                st[S_TRIG_T_SUM] += th | tl
        elif code == 7 or code == 9 or code == 14 or code == 15:
            st[S_OTHERS] += 1
        else:
            err = 2
            break
        i += 1
    _save_clock(st, th, high_raw, loops, has_high)
    st[S_TIME_LOW] = tl
    st[S_VALID] = valid
    _save_vector(st, y, bx, pol)
    return _finish_words(st, i0, i, n, err, last_t, dropped)


# --------------------------------------------------------------------------- EVT 2.0
@njit(cache=True)
def evt2_decode(words, i0, out_t, out_x, out_y, out_p, n0, width, height, drop, st):
    """Decode Prophesee EVT 2.0 32-bit words ``words[i0:]``.

    Word types (bits 31..28): 0 CD_OFF / 1 CD_ON (t low 6 bits: 27..22, x: 21..11, y:
    10..0), 8 EVT_TIME_HIGH (bits 33..6 of t in bits 27..0), 10 EXT_TRIGGER, 14 OTHERS,
    15 CONTINUED. The 34-bit time wraps after 4.8 h (same rule as EVT3: a time-high field
    smaller by more than half its range is a wrap). Events before the first time high are
    skipped and counted.
    """
    cap = out_t.shape[0]
    th, high_raw, loops, has_high = _load_clock(st)
    last_t, dropped = st[S_LAST_T], st[S_DROPPED]
    n = n0
    err = 0
    nw = words.shape[0]
    i = i0
    while i < nw:
        if n + 1 > cap:
            break
        w = np.int64(words[i])
        code = w >> 28
        if code == 0 or code == 1:
            if has_high:
                err, n, last_t, dropped = _emit(th | ((w >> 22) & 0x3F), (w >> 11) & 0x7FF,
                                                w & 0x7FF, code, width, height, drop, out_t,
                                                out_x, out_y, out_p, n, last_t, dropped)
                if err != 0:
                    break
            else:
                st[S_NO_TIME] += 1
        elif code == 8:
            v = w & 0xFFFFFFF
            if has_high and v < high_raw and high_raw - v > (1 << 27):
                loops += 1
            high_raw = v
            has_high = 1
            th = (loops << 34) | (v << 6)
        elif code == 10:
            if has_high:
                st[S_TRIGGERS] += 1
                st[S_TRIG_RISE] += w & 1
                st[S_TRIG_T_SUM] += th | ((w >> 22) & 0x3F)
        elif code == 14 or code == 15:
            st[S_OTHERS] += 1
        else:
            err = 2
            break
        i += 1
    _save_clock(st, th, high_raw, loops, has_high)
    return _finish_words(st, i0, i, n, err, last_t, dropped)


# --------------------------------------------------------------------------- libcaer_cmp
@njit(cache=True)
def libcaer_cmp_decode(words, i0, out_t, out_x, out_y, out_p, n0, width, height, drop,
                       time_base_us, st):
    """Decode the ``libcaer_cmp`` 16-bit words of one EventPacket (iniVation ROS 2 driver).

    Word types (bits 15..12): 0 TIME_HIGH (bits 23..12 of the offset), 1 TIME_LOW (bits
    11..0), 2 ADDR_X (x, kept), 3 ADDR_Y (y, polarity bit 11: one event at the kept x),
    4 VECT_BASE_Y (y base, polarity), 5 VECT_8 / 6 VECT_12 (valid masks along y from the
    base, which advances). Time is ``time_base_us`` + the offset in us; the offset restarts
    at 0 in every packet (the caller resets ``S_TIME_HIGH``/``S_TIME_LOW``), while x, the
    vector base and polarity carry over.
    """
    cap = out_t.shape[0]
    th = st[S_TIME_HIGH]
    tl = st[S_TIME_LOW]
    ex, by, pol = _load_vector(st)
    last_t, dropped = st[S_LAST_T], st[S_DROPPED]
    n = n0
    err = 0
    nw = words.shape[0]
    i = i0
    while i < nw:
        if n + 12 > cap:
            break
        w = np.int64(words[i])
        code = w >> 12
        if code == 0:
            th = (w & 0xFFF) << 12
        elif code == 1:
            tl = w & 0xFFF
        elif code == 2:
            ex = w & 0x7FF
        elif code == 3:
            err, n, last_t, dropped = _emit(time_base_us + (th | tl), ex, w & 0x7FF,
                                            (w >> 11) & 1, width, height, drop, out_t, out_x,
                                            out_y, out_p, n, last_t, dropped)
            if err != 0:
                break
        elif code == 4:
            by = w & 0x7FF
            pol = (w >> 11) & 1
        elif code == 5 or code == 6:
            nbits = 8 if code == 5 else 12
            mask = w & 0xFF if code == 5 else w & 0xFFF
            if mask != 0:
                err, n, last_t, dropped = _emit_vector(time_base_us + (th | tl), mask, nbits, ex,
                                                       by, True, pol, width, height, drop, out_t,
                                                       out_x, out_y, out_p, n, last_t, dropped)
                if err != 0:
                    break
            by += nbits
        else:
            err = 2
            break
        i += 1
    st[S_TIME_HIGH] = th
    st[S_TIME_LOW] = tl
    _save_vector(st, ex, by, pol)
    return _finish_words(st, i0, i, n, err, last_t, dropped)


# --------------------------------------------------------------------------- libcaer
@njit(cache=True)
def libcaer_decode(pairs, i0, out_t, out_x, out_y, out_p, n0, width, height, drop,
                   time_base_us, st):
    """Decode ``libcaer`` polarity events: ``pairs`` is uint32 of shape (N, 2), (data, ts).

    ``data``: x in bits 31..17, y in bits 16..2, polarity bit 1 (bit 0 is libcaer's valid
    mark, ignored as the reference decoder does); ``ts`` a signed 32-bit microsecond counter
    relative to ``time_base_us``, that adds 2**31 us when it steps back inside the packet.
    ``S_TIME_HIGH`` holds that rollover and ``S_TIME_LOW`` the last ts; the caller resets both
    at each packet.
    """
    cap = out_t.shape[0]
    high = st[S_TIME_HIGH]
    ts_last = st[S_TIME_LOW]
    last_t, dropped = st[S_LAST_T], st[S_DROPPED]
    n = n0
    err = 0
    ne = pairs.shape[0]
    i = i0
    while i < ne:
        if n + 1 > cap:
            break
        d = np.int64(pairs[i, 0])
        ts = np.int64(pairs[i, 1])
        if ts >= 2**31:  # a negative int32: never produced by a camera
            err = 4
            break
        if ts < ts_last:
            high += np.int64(1) << 31
        ts_last = ts
        err, n, last_t, dropped = _emit(time_base_us + high + ts, (d >> 17) & 0x7FFF,
                                        (d >> 2) & 0x7FFF, (d >> 1) & 1, width, height, drop,
                                        out_t, out_x, out_y, out_p, n, last_t, dropped)
        if err != 0:
            break
        i += 1
    st[S_TIME_HIGH] = high
    st[S_TIME_LOW] = ts_last
    return _finish_words(st, i0, i, n, err, last_t, dropped)


# --------------------------------------------------------------------------- dvs_msgs
@njit(cache=True)
def dvs_events_decode(xy, sec_nsec, pol, signed_sec, k0, k1, out_t, out_x, out_y, out_p, n0,
                      width, height, drop, st):
    """Decode serialized ``dvs_msgs/Event`` ``k0..k1-1`` given as views of the bytes.

    The views (strided, possibly unaligned, over one message's event bytes) read each event
    with three loads: ``xy`` (uint32: ``x | y << 16``), ``sec_nsec`` (uint64: ``sec | nsec <<
    32``) and ``pol`` (uint8). ROS 1 packs events in 13 bytes (``x@0 y@2 sec@4 nsec@8
    pol@12``); in ROS 2 CDR the Time needs 4-byte alignment, so after the first event (packed
    like ROS 1) every event is 16 bytes, ``x@0 y@2 sec@6 nsec@10 pol@14``; the caller builds
    the views. ``signed_sec``: the seconds are int32 (ROS 2) rather than uint32 (ROS 1).
    Checks ``nsec < 1e9``, polarity 0/1, the sensor bounds and the order policy;
    ``t = sec * 10**6 + (nsec + 500) // 1000`` (rounded to the nearest microsecond, halves
    upward, as every reader converting a finer unit).
    """
    last_t, dropped = st[S_LAST_T], st[S_DROPPED]
    n = n0
    err = 0
    k = k0
    while k < k1:
        a = np.int64(xy[k])
        b = sec_nsec[k]
        xx = a & 0xFFFF
        yy = a >> 16
        sec = np.int64(b & np.uint64(0xFFFFFFFF))
        ns = np.int64(b >> np.uint64(32))
        p = np.int64(pol[k])
        if ns >= 1_000_000_000 or p > 1:
            err = 4
            break
        if signed_sec and sec >= 2**31:
            sec -= 2**32
        err, n, last_t, dropped = _emit(sec * 1_000_000 + (ns + 500) // 1000, xx, yy, p,
                                        width, height,
                                        drop, out_t, out_x, out_y, out_p, n, last_t, dropped)
        if err != 0:
            break
        k += 1
    return _finish(st, k, n, err, last_t, dropped)


# --------------------------------------------------------------------------- decoded columns
@njit(cache=True)
def columns_decode(t, x, y, p, k0, k1, out_t, out_x, out_y, out_p, n0, width, height, drop,
                   st):
    """Copy events ``k0..k1-1`` given as columns (another decoder's output: ``t`` uint64 or
    int64 us, ``x``, ``y``, ``p``) into the output columns from ``n0``, with the kernels'
    checks: polarity 0/1, the sensor bounds and the order policy. Stops when the output is
    full; returns ``(k, n, err, err_i)`` like the word decoders.
    """
    cap = out_t.shape[0]
    last_t, dropped = st[S_LAST_T], st[S_DROPPED]
    n = n0
    err = 0
    k = k0
    while k < k1 and n < cap:
        tt = np.int64(t[k])
        xx = np.int64(x[k])
        yy = np.int64(y[k])
        pp = np.int64(p[k])
        if tt < 0 or pp > 1:
            err = 4
            break
        err, n, last_t, dropped = _emit(tt, xx, yy, pp, width, height, drop, out_t, out_x,
                                        out_y, out_p, n, last_t, dropped)
        if err != 0:
            break
        k += 1
    return _finish(st, k, n, err, last_t, dropped)


@njit(cache=True)
def evt3_scan(words, st):
    """Scan EVT 3.0 words that another decoder turns into events: count the external
    triggers (``S_TRIGGERS``, ``S_TRIG_RISE``) and the words (``S_WORDS``); return the index
    of the first word of a type EVT 3.0 does not define (1, 11, 12, 13: corrupt data), or -1.
    """
    trig = 0
    rise = 0
    bad = -1
    nw = words.shape[0]
    for i in range(nw):
        code = words[i] >> 12
        if code == 10:
            trig += 1
            rise += words[i] & 1
        elif code == 1 or code == 11 or code == 12 or code == 13:
            bad = i
            break
    st[S_TRIGGERS] += trig
    st[S_TRIG_RISE] += rise
    st[S_WORDS] += nw if bad < 0 else bad
    return bad

