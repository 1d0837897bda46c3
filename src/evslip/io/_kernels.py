"""Numba kernels of the file readers and writers (text parsing and formatting).

Each kernel takes only arrays and numbers; the Python wrappers in :mod:`evslip.io.text` own
the files, the carried-over bytes and the error messages. Their slow, plain twins are in
``tests/io/naive_text.py``.
"""

from __future__ import annotations

import numpy as np
from numba import njit

#: Kernel status codes.
NEED_MORE = 0   # stopped at an incomplete line (or at the end of the input when final)
FULL = 1        # the output arrays are full
ERROR = 2       # see the ERR_* code
LINE_DONE = 4   # one line done (``one_line=True``)

ERR_NUMBER = 1       # a field is not a decimal number
ERR_FIELDS = 2       # not exactly four fields on the line
ERR_LONG_LINE = 3    # a line longer than max_line bytes (binary data read as text?)
ERR_UNSORTED = 4     # t smaller than the previous event's (on_unsorted="error")
ERR_OUTSIDE = 5      # x or y outside the sensor
ERR_COORD = 6        # x or y not an integer in 0..65535
ERR_POLARITY = 7     # p not one of -1, 0, 1
ERR_OVERFLOW = 8     # t does not fit int64 microseconds
ERR_FRACTION = 9     # a fractional time in a file whose unit was taken as integer microseconds

#: ``check_mode`` values.
CHECK_ERROR = 0   # unsorted -> ERR_UNSORTED
CHECK_DROP = 1    # unsorted events are dropped and counted
CHECK_NONE = 2    # no order check (the geometry scan)

_POW10 = np.array([10 ** k for k in range(19)], dtype=np.int64)
_INT64_MAX = np.int64(9223372036854775807)


@njit(cache=True, inline="always")
def _is_blank(c):
    return c == 32 or c == 9


@njit(cache=True, inline="always")
def _is_fast_sep(c):
    """The separators :func:`parse_text_fast` takes between fields: space, tab, comma."""
    return c == 32 or c == 9 or c == 44


#: :func:`_check_event` result for an event dropped as out of order (``CHECK_DROP``).
_DROP = -1


# Only numbers in and out: a helper taking the arrays costs reference counting per line
# in the hot loop (numba 0.68), which made the fast kernel 5-40 % slower.
@njit(cache=True, inline="always")
def _check_event(check_mode, has_last, last_t, width, height, t, x, y):
    """Order, then bounds, of one parsed event: 0 (keep it), ``_DROP``, ``ERR_UNSORTED`` or
    ``ERR_OUTSIDE``; the one check both kernels make before writing an event."""
    if check_mode != CHECK_NONE and has_last and t < last_t:
        return ERR_UNSORTED if check_mode == CHECK_ERROR else _DROP
    if width > 0 and (x >= width or y >= height):
        return ERR_OUTSIDE
    return 0


@njit(cache=True, inline="always")
def _emit(out_t, out_x, out_y, out_p, n_out, t, x, y, p):
    """Write one event at ``out[n_out]``; return the new count."""
    out_t[n_out] = t
    out_x[n_out] = x
    out_y[n_out] = y
    out_p[n_out] = p
    return n_out + 1


@njit(cache=True)
def parse_text(buf, pos, end, final, roles, unit_exp, int_time_only, check_mode, has_last,
               last_t, width, height, out_t, out_x, out_y, out_p, n_out, max_line, one_line):
    """Parse complete ``t x y p`` lines of ``buf[pos:end]`` into the output arrays.

    Parameters
    ----------
    buf : uint8 array
        Bytes of the file; ``buf[pos:end]`` is still to be parsed.
    final : bool
        True when ``end`` is the end of the file (a last line without newline is complete).
    roles : int64 array of shape (4,)
        ``roles[k]`` is the field index (0..3, left to right) of t, x, y, p.
    unit_exp : int
        Decimal exponent turning the time unit into microseconds (6 for s, 0 for us, -3 ns).
    int_time_only : bool
        Refuse a time with a decimal point or exponent (unit was inferred as integer us).
    check_mode : int
        ``CHECK_ERROR``, ``CHECK_DROP`` or ``CHECK_NONE``.
    has_last, last_t :
        Whether an event was already emitted, and its time (state across calls).
    width, height : int
        Sensor size to check against; 0 disables the check.
    out_t, out_x, out_y, out_p : arrays
        Output (may be strided field views of a structured array); filled from ``n_out``.
    max_line : int
        Longest accepted line in bytes.
    one_line : bool
        Return ``LINE_DONE`` after one line (event, comment or blank): the fast path
        :func:`parse_text_fast` hands single lines over this way.

    Returns
    -------
    tuple
        ``(status, pos, n_out, has_last, last_t, dropped, err_code, err_pos)``: ``pos`` is
        where parsing stopped (start of the first unparsed line), ``err_pos`` the byte of
        the problem (relative to ``buf``).
    """
    cap = out_t.shape[0]
    dropped = 0
    vals = np.zeros(4, dtype=np.int64)
    frac_seen = np.zeros(4, dtype=np.bool_)
    start = pos
    while True:
        if one_line and pos > start:
            return LINE_DONE, pos, n_out, has_last, last_t, dropped, 0, 0
        if n_out >= cap:
            return FULL, pos, n_out, has_last, last_t, dropped, 0, 0
        line_start = pos
        j = pos
        while j < end and _is_blank(buf[j]):
            j += 1
        if j >= end:
            if final:
                return NEED_MORE, end, n_out, has_last, last_t, dropped, 0, 0
            if end - line_start > max_line:
                return ERROR, line_start, n_out, has_last, last_t, dropped, ERR_LONG_LINE, line_start
            return NEED_MORE, line_start, n_out, has_last, last_t, dropped, 0, 0
        c = buf[j]
        if c == 10 or c == 13:
            pos = j + 1
            continue
        if c == 35 or c == 37:  # '#' or '%': a comment line
            k = j
            while k < end and buf[k] != 10:
                k += 1
            if k >= end and not final:
                if end - line_start > max_line:
                    return (ERROR, line_start, n_out, has_last, last_t, dropped, ERR_LONG_LINE,
                            line_start)
                return NEED_MORE, line_start, n_out, has_last, last_t, dropped, 0, 0
            pos = k + 1 if k < end else end
            continue
        # ---- four numeric fields
        err = 0
        err_at = j
        incomplete = False
        for f in range(4):
            if f > 0:
                k = j
                while k < end and _is_blank(buf[k]):
                    k += 1
                if k < end and (buf[k] == 44 or buf[k] == 59):  # ',' or ';'
                    k += 1
                    while k < end and _is_blank(buf[k]):
                        k += 1
                if k >= end and not final:
                    incomplete = True
                    break
                if k == j or k >= end:
                    err = ERR_FIELDS
                    err_at = k
                    break
                j = k
            neg = False
            if buf[j] == 45:  # '-'
                neg = True
                j += 1
            elif buf[j] == 43:  # '+'
                j += 1
            mant = np.int64(0)
            ndig = 0
            exp10 = 0
            any_digit = False
            lost = False  # nonzero digits beyond 18 significant ones were dropped
            frac = False
            while j < end and 48 <= buf[j] <= 57:
                d = buf[j] - 48
                any_digit = True
                if ndig < 18:
                    mant = mant * 10 + d
                    if mant > 0:
                        ndig += 1
                else:
                    exp10 += 1
                    if d != 0:
                        lost = True
                j += 1
            if j < end and buf[j] == 46:  # '.'
                frac = True
                j += 1
                while j < end and 48 <= buf[j] <= 57:
                    d = buf[j] - 48
                    any_digit = True
                    if ndig < 18:
                        mant = mant * 10 + d
                        if mant > 0:
                            ndig += 1
                        exp10 -= 1
                    elif d != 0:
                        lost = True
                    j += 1
            if any_digit and j < end and (buf[j] == 101 or buf[j] == 69):  # 'e' / 'E'
                frac = True
                j += 1
                eneg = False
                if j < end and (buf[j] == 45 or buf[j] == 43):
                    eneg = buf[j] == 45
                    j += 1
                e = 0
                edig = 0
                while j < end and 48 <= buf[j] <= 57:
                    if e < 10000:
                        e = e * 10 + (buf[j] - 48)
                    edig += 1
                    j += 1
                if edig == 0:
                    any_digit = False
                exp10 += -e if eneg else e
            if j >= end and not final:
                incomplete = True
                break
            if not any_digit:
                err = ERR_NUMBER
                err_at = j
                break
            if j < end and not (_is_blank(buf[j]) or buf[j] == 44 or buf[j] == 59
                                or buf[j] == 10 or buf[j] == 13):
                err = ERR_NUMBER
                err_at = j
                break
            frac_seen[f] = frac
            if f == roles[0]:
                # time: value * 10**(exp10 + unit_exp) microseconds, floored
                scale = exp10 + unit_exp
                v = np.int64(0)
                if mant == 0:
                    if lost and neg:
                        v = np.int64(-1)
                elif scale >= 0:
                    if scale > 18 or mant > _INT64_MAX // _POW10[scale]:
                        err = ERR_OVERFLOW
                        err_at = line_start
                        break
                    v = mant * _POW10[scale]
                    if neg:
                        v = -v
                        if lost:
                            v -= 1
                else:
                    rem = np.int64(0)
                    if -scale > 18:
                        v = np.int64(0)
                        rem = mant
                    else:
                        v = mant // _POW10[-scale]
                        rem = mant - v * _POW10[-scale]
                    if neg:
                        v = -v
                        if rem != 0 or lost:
                            v -= 1
                vals[f] = v
            else:
                # an integer field: x, y or p
                if lost:
                    err = ERR_COORD if f != roles[3] else ERR_POLARITY
                    err_at = line_start
                    break
                v = np.int64(0)
                if mant != 0:
                    if exp10 >= 0:
                        if exp10 > 5 or mant > 100000:
                            v = np.int64(1 << 20)  # too large for any field: caught below
                        else:
                            v = mant * _POW10[exp10]
                    else:
                        if -exp10 > 18:
                            v = np.int64(-(1 << 40))  # a nonzero fraction: not an integer
                        else:
                            q = mant // _POW10[-exp10]
                            if q * _POW10[-exp10] != mant:
                                v = np.int64(-(1 << 40))
                            else:
                                v = q
                    if neg and v != -(1 << 40):
                        v = -v
                vals[f] = v
        if incomplete:
            if end - line_start > max_line:
                return ERROR, line_start, n_out, has_last, last_t, dropped, ERR_LONG_LINE, line_start
            return NEED_MORE, line_start, n_out, has_last, last_t, dropped, 0, 0
        if err == 0:
            # end of line: optional blanks / a trailing separator, then newline or end of input
            k = j
            while k < end and (_is_blank(buf[k]) or buf[k] == 44 or buf[k] == 59):
                k += 1
            if k >= end:
                if not final:
                    return NEED_MORE, line_start, n_out, has_last, last_t, dropped, 0, 0
                j = end
            elif buf[k] == 10 or buf[k] == 13:
                j = k + 1
            else:
                err = ERR_FIELDS
                err_at = k
        if err != 0:
            return ERROR, line_start, n_out, has_last, last_t, dropped, err, err_at
        t = vals[roles[0]]
        x = vals[roles[1]]
        y = vals[roles[2]]
        p = vals[roles[3]]
        if int_time_only and frac_seen[roles[0]]:
            return ERROR, line_start, n_out, has_last, last_t, dropped, ERR_FRACTION, line_start
        if x < 0 or x > 65535 or y < 0 or y > 65535:
            return ERROR, line_start, n_out, has_last, last_t, dropped, ERR_COORD, line_start
        if p != 0 and p != 1 and p != -1:
            return ERROR, line_start, n_out, has_last, last_t, dropped, ERR_POLARITY, line_start
        pos = j
        err = _check_event(check_mode, has_last, last_t, width, height, t, x, y)
        if err == _DROP:
            dropped += 1
            continue
        if err != 0:
            return ERROR, line_start, n_out, has_last, last_t, dropped, err, line_start
        n_out = _emit(out_t, out_x, out_y, out_p, n_out, t, x, y, 1 if p == 1 else 0)
        has_last = True
        last_t = t


@njit(cache=True)
def _put_uint(buf, k, v):
    """Write the decimal digits of ``v >= 0`` at ``buf[k]``; return the new end."""
    if v == 0:
        buf[k] = 48
        return k + 1
    n = 0
    w = v
    while w > 0:
        w //= 10
        n += 1
    for i in range(n - 1, -1, -1):
        buf[k + i] = 48 + v % 10
        v //= 10
    return k + n


@njit(cache=True)
def format_text(t, x, y, p, seconds, sep, out):
    """Format events as ``t x y p`` lines into ``out`` (uint8, >= 48 bytes per event).

    ``seconds``: write ``t`` as seconds with exactly six decimals (exact, no float), else as
    integer microseconds. ``sep`` is the separator byte. Returns the number of bytes written.
    """
    k = 0
    for i in range(t.shape[0]):
        v = np.int64(t[i])
        if v < 0:
            out[k] = 45
            k += 1
            v = -v
        if seconds:
            k = _put_uint(out, k, v // 1000000)
            out[k] = 46
            k += 1
            frac = v % 1000000
            for d in range(5, -1, -1):
                out[k + d] = 48 + frac % 10
                frac //= 10
            k += 6
        else:
            k = _put_uint(out, k, v)
        out[k] = sep
        k = _put_uint(out, k + 1, np.int64(x[i]))
        out[k] = sep
        k = _put_uint(out, k + 1, np.int64(y[i]))
        out[k] = sep
        out[k + 1] = 49 if p[i] == 1 else 48
        out[k + 2] = 10
        k += 3
    return k


#: Status of :func:`parse_text_fast`: the line at ``pos`` needs the general kernel.
SLOW_LINE = 3


@njit(cache=True)
def parse_text_fast(buf, pos, end, seconds, check_mode, has_last, last_t, width, height,
                    out_t, out_x, out_y, out_p, n_out):
    """Fast path of :func:`parse_text` for the common shape of line, ``t x y p`` in that order.

    Handles lines made of: the time as unsigned digits with (``seconds``) an optional
    fraction, or (not ``seconds``) integer microseconds; one space, tab or comma; ``x``; one
    separator; ``y``; one separator; ``p`` as ``0`` or ``1``; ``\\n`` or ``\\r\\n``. It stops with
    ``SLOW_LINE`` at the first line of any other shape (comment, exponent, sign, blank...)
    or with an error (unsorted, outside the sensor), so that :func:`parse_text` handles that
    one line, with its error message; the results of the two are identical.

    Returns ``(status, pos, n_out, has_last, last_t, dropped)``.
    """
    cap = out_t.shape[0]
    dropped = 0
    while True:
        if n_out >= cap:
            return FULL, pos, n_out, has_last, last_t, dropped
        j = pos
        # ---- t, x, y: digits (t up to 12, and its fraction when ``seconds``; x, y up to 5),
        # each followed by one separator (after y, p must follow)
        t = np.int64(0)
        x = 0
        y = 0
        for f in range(3):
            v = np.int64(0)
            nd = 0
            while j < end:
                c = buf[j]
                if c < 48 or c > 57:
                    break
                v = v * 10 + (c - 48)
                nd += 1
                j += 1
            if f == 0 and seconds:
                frac = np.int64(0)
                fd = 0
                if j < end and buf[j] == 46:
                    j += 1
                    while j < end:
                        c = buf[j]
                        if c < 48 or c > 57:
                            break
                        if fd < 6:
                            frac = frac * 10 + (c - 48)
                            fd += 1
                        j += 1
                while fd < 6:
                    frac *= 10
                    fd += 1
                v = v * 1000000 + frac
            if j >= end or (f == 2 and j + 1 >= end):
                return NEED_MORE, pos, n_out, has_last, last_t, dropped
            if nd == 0 or nd > (12 if f == 0 else 5) or not _is_fast_sep(buf[j]):
                return SLOW_LINE, pos, n_out, has_last, last_t, dropped
            j += 1
            if f == 0:
                t = v
            elif f == 1:
                x = v
            else:
                y = v
        # ---- p and the end of line
        p = buf[j] - 48
        j += 1
        if j >= end:
            return NEED_MORE, pos, n_out, has_last, last_t, dropped
        c = buf[j]
        if c == 13:
            j += 1
            if j >= end:
                return NEED_MORE, pos, n_out, has_last, last_t, dropped
            c = buf[j]
        if (p != 0 and p != 1) or c != 10 or x > 65535 or y > 65535:
            return SLOW_LINE, pos, n_out, has_last, last_t, dropped
        err = _check_event(check_mode, has_last, last_t, width, height, t, x, y)
        if err == _DROP:
            dropped += 1
            pos = j + 1
            continue
        if err != 0:  # parse_text raises it, with its message
            return SLOW_LINE, pos, n_out, has_last, last_t, dropped
        n_out = _emit(out_t, out_x, out_y, out_p, n_out, t, x, y, p)
        has_last = True
        last_t = t
        pos = j + 1
