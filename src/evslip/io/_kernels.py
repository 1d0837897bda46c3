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
ERR_LONG_LINE = 3    # a line of more than max_line bytes before its '\n' (binary data?)
ERR_UNSORTED = 4     # t smaller than the previous event's (on_unsorted="error")
ERR_OUTSIDE = 5      # x or y outside the sensor
ERR_COORD = 6        # x or y not an integer in 0..65535 (evslip.core.MAX_COORD)
ERR_POLARITY = 7     # p not one of -1, 0, 1
ERR_OVERFLOW = 8     # t (rounded to the microsecond) does not fit int64
ERR_FRACTION = 9     # a fractional time in a file whose unit was taken as integer microseconds

#: ``check_mode`` values.
CHECK_ERROR = 0   # unsorted -> ERR_UNSORTED
CHECK_DROP = 1    # unsorted events are dropped and counted
CHECK_NONE = 2    # no order check (the geometry scan)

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


@njit(cache=True, inline="always")
def _digit(buf, k, n_int, int_start, frac_start):
    """Digit ``k`` of the digit string made of ``buf[int_start:]`` (``n_int`` digits) then
    ``buf[frac_start:]``."""
    return np.int64(buf[int_start + k] - 48) if k < n_int else np.int64(
        buf[frac_start + k - n_int] - 48)


_POW10 = np.array([10 ** k for k in range(19)], dtype=np.int64)


@njit(cache=True, inline="always")
def _split_small(mant, scale):
    """:func:`_split_digits` of the number ``mant * 10**scale``, ``0 <= mant < 10**18``."""
    if mant == 0:
        return np.int64(0), False, -1, True
    if scale >= 0:
        if scale > 18 or mant > _INT64_MAX // _POW10[scale]:
            return np.int64(0), True, -1, True
        return mant * _POW10[scale], False, -1, True
    if scale < -18:  # below 10**18 / 10**19 < 1/10
        return np.int64(0), False, -1, False
    d = _POW10[-scale]
    q = mant // d
    r = mant - q * d
    half = 0 if 2 * r == d else (1 if 2 * r > d else -1)
    return q, False, half, r == 0


@njit(cache=True)
def _split_digits(buf, int_start, int_end, frac_start, frac_end, scale):
    """The number written ``buf[int_start:int_end]`` ``.`` ``buf[frac_start:frac_end]``, times
    ``10**scale``, split exactly (any number of digits, no float): ``(integer part, overflow,
    half, exact)``. ``overflow``: the integer part does not fit int64 (it is then
    meaningless); ``half``: -1, 0 or 1 as the fraction is below, at or above one half;
    ``exact``: the fraction is zero."""
    n_int = int_end - int_start
    n = n_int + frac_end - frac_start
    shift = n_int + scale  # how many of the digits make the integer part
    v = np.int64(0)
    overflow = False
    top = min(shift, n)
    for k in range(max(top, 0)):
        d = _digit(buf, k, n_int, int_start, frac_start)
        if v > (_INT64_MAX - d) // 10:
            overflow = True
            break
        v = v * 10 + d
    if not overflow and v != 0:
        for _ in range(max(shift - n, 0)):
            if v > _INT64_MAX // 10:
                overflow = True
                break
            v *= 10
    rdig = np.int64(0)  # the first digit of the fraction
    sticky = False      # any nonzero digit after it
    first_after = shift if shift >= 0 else 0
    if 0 <= shift < n:
        rdig = _digit(buf, shift, n_int, int_start, frac_start)
        first_after = shift + 1
    for k in range(first_after, n):
        if _digit(buf, k, n_int, int_start, frac_start) != 0:
            sticky = True
            break
    half = 1 if rdig > 5 or (rdig == 5 and sticky) else (0 if rdig == 5 else -1)
    return v, overflow, half, rdig == 0 and not sticky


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
        Longest accepted line: its bytes before the ``\n``.
    one_line : bool
        Return ``LINE_DONE`` after one line (event, comment or blank): the fast path
        :func:`parse_text_fast` hands single lines over this way.

    Times are computed from their decimal digits, exactly whatever their number (a value that
    does not fit int64 microseconds is ``ERR_OVERFLOW``, never wrapped or shortened), and
    rounded to the nearest microsecond, halves upward (``floor(t + 1/2)``, monotonic).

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
        # a line's length is its bytes before the '\n' (a '\r' counts): the same measure as
        # the carried-over part of a line at the end of a block, so chunking never matters
        if c == 10 or c == 13:
            if (j + 1 if c == 13 else j) - line_start > max_line:
                return ERROR, line_start, n_out, has_last, last_t, dropped, ERR_LONG_LINE, line_start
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
            if k - line_start > max_line:
                return ERROR, line_start, n_out, has_last, last_t, dropped, ERR_LONG_LINE, line_start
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
            # the digits before and after the point, kept as positions in buf: the value is
            # computed from them exactly (any number of digits), not through a float
            # (the usual numbers, up to 18 significant digits, are also summed up on the way)
            mant = np.int64(0)
            nsig = 0
            int_start = j
            while j < end and 48 <= buf[j] <= 57:
                if nsig < 18:
                    mant = mant * 10 + (buf[j] - 48)
                    if mant != 0:
                        nsig += 1
                else:
                    nsig = 19
                j += 1
            int_end = j
            frac_start = j
            frac_end = j
            frac = False
            if j < end and buf[j] == 46:  # '.'
                frac = True
                j += 1
                frac_start = j
                while j < end and 48 <= buf[j] <= 57:
                    if nsig < 18:
                        mant = mant * 10 + (buf[j] - 48)
                        if mant != 0:
                            nsig += 1
                    else:
                        nsig = 19
                    j += 1
                frac_end = j
            any_digit = int_end > int_start or frac_end > frac_start
            exp10 = 0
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
                exp10 = -e if eneg else e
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
            is_time = f == roles[0]
            scale = exp10 + (unit_exp if is_time else 0)
            if nsig <= 18:
                mag, overflow, half, exact = _split_small(mant, scale - (frac_end - frac_start))
            else:
                mag, overflow, half, exact = _split_digits(buf, int_start, int_end, frac_start,
                                                           frac_end, scale)
            if is_time:
                # time: the digits * 10**(exp10 + unit_exp) microseconds, rounded to the nearest
                # microsecond, halves upward: floor(value + 1/2)
                v = mag
                if not neg:
                    if half >= 0:
                        if v == _INT64_MAX:
                            overflow = True
                        v += 1
                elif half > 0:
                    v = -v - 1
                else:
                    v = -v
                if overflow:
                    err = ERR_OVERFLOW
                    err_at = line_start
                    break
                vals[f] = v
            else:
                # an integer field: x, y or p (no fraction; too large ones are caught below)
                if overflow or mag > (1 << 20):
                    v = np.int64(1 << 20)
                elif not exact:
                    v = np.int64(-(1 << 40))  # a nonzero fraction: not an integer
                else:
                    v = -mag if neg else mag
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
            if err == 0:
                stop = end if k >= end else (k + 1 if buf[k] == 13 else k)
                if stop - line_start > max_line:
                    err = ERR_LONG_LINE
                    err_at = line_start
        if err != 0 and err != ERR_LONG_LINE:
            # a long line is reported as such whatever else is wrong in it (and wherever the
            # block ends): find its end first
            k = j
            while k < end and buf[k] != 10:
                k += 1
            if k >= end and not final:
                if end - line_start > max_line:
                    return (ERROR, line_start, n_out, has_last, last_t, dropped, ERR_LONG_LINE,
                            line_start)
                return NEED_MORE, line_start, n_out, has_last, last_t, dropped, 0, 0
            if k - line_start > max_line:
                err = ERR_LONG_LINE
                err_at = line_start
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
                # six digits of microseconds, rounded by the seventh: floor(t + 1/2) for t >= 0
                frac = np.int64(0)
                fd = 0
                up = 0
                if j < end and buf[j] == 46:
                    j += 1
                    while j < end:
                        c = buf[j]
                        if c < 48 or c > 57:
                            break
                        if fd < 6:
                            frac = frac * 10 + (c - 48)
                        elif fd == 6:
                            up = 1 if c >= 53 else 0
                        elif fd > 40:
                            return SLOW_LINE, pos, n_out, has_last, last_t, dropped  # long lines
                        fd += 1
                        j += 1
                while fd < 6:
                    frac *= 10
                    fd += 1
                v = v * 1000000 + frac + up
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
