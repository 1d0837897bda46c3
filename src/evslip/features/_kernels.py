"""Numba kernels of the three event-by-event feature detectors.

Every kernel takes plain arrays and numbers, processes the events of one chunk in order and
updates the state arrays in place, so feeding a stream in one call or in many gives the same
labels. Each has a slow, literal Python twin in ``tests/features/naive_*.py`` that the tests
compare against, event for event. See ``docs/features.md`` for the semantics and the proofs of
the shortcuts taken here.

Label codes: 0 flat / no feature, 1 edge, 2 corner (:mod:`evslip.features.labels`).

The kernels sit at the bottom of the stage: they import only ``_sync`` (atomics) and
``layout`` (the constants they share with the detectors), never a detector module.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from evslip.features._sync import atomic_cas, atomic_load, atomic_store, cpu_relax
from evslip.features.layout import FIELD_BIAS, GUESS_CELL_SHIFT


# --------------------------------------------------------------------------------------------
# input checking (cheap enough to run on every chunk)
# --------------------------------------------------------------------------------------------
@njit(cache=True, inline="always")
def _first_invalid(events, width, height, t_prev):
    """``(index, reason, last)``: the first event of the record array ``events`` out of the
    sensor (reason 1), with a polarity other than 0/1 (2) or older than its predecessor (3;
    ``t_prev`` is the last time of the previous chunk); ``(-1, 0, last)`` if all are valid, with
    ``last`` the newest time. Every kernel runs it before touching any state, so a chunk with
    an invalid event changes nothing."""
    last = t_prev
    for i in range(events.shape[0]):
        e = events[i]
        if e.x >= width or e.y >= height:
            return i, 1, last
        if e.p != 0 and e.p != 1:
            return i, 2, last
        if e.t < last:
            return i, 3, last
        last = e.t
    return -1, 0, last


@njit(cache=True)
def split_checked(events, width, height, t_prev, t, x, y, p):
    """:func:`_first_invalid`, then the fields of the record array ``events`` copied into the
    contiguous ``t, x, y, p`` (for detectors written as plain ``_run`` methods). Returns the
    same triple; on an invalid event nothing is copied."""
    bad, reason, last = _first_invalid(events, width, height, t_prev)
    if bad >= 0:
        return bad, reason, last
    for i in range(events.shape[0]):
        e = events[i]
        t[i] = e.t
        x[i] = e.x
        y[i] = e.y
        p[i] = e.p
    return bad, reason, last


# --------------------------------------------------------------------------------------------
# e-Harris
# --------------------------------------------------------------------------------------------
#: Age of a pixel that never fired (larger than any real age, small enough not to overflow).
NEVER_AGE = np.int64(1) << np.int64(62)



@njit(cache=True)
def _count_le(ages, n, a):
    c = 0
    for i in range(n):
        c += ages[i] <= a
    return c


@njit(cache=True, inline="always")
def _max_below(ages, n, b):
    """The largest of ``ages[:n]`` below ``b`` (-1 if none): one branch-free pass."""
    m = np.int64(-1)
    for i in range(n):
        a = ages[i]
        m = max(m, a if a < b else np.int64(-1))
    return m


@njit(cache=True, inline="always")
def _min_above(ages, n, b):
    """The smallest of ``ages[:n]`` above ``b`` (``NEVER_AGE`` if none): one branch-free pass."""
    m = NEVER_AGE
    for i in range(n):
        a = ages[i]
        m = min(m, a if a > b else NEVER_AGE)
    return m


#: Within this many ages of the answer, :func:`_age_threshold_from` steps to it exactly, one
#: age per pass (D = 1..3 measured: 2 is best, 1.05-1.2x over probing alone).
_STEP_WITHIN = 2


@njit(cache=True)
def _age_threshold(ages, n, need, fired, guess):
    """An age ``A`` such that exactly ``need`` of ``ages[:n]`` are ``<= A``.

    The ages of fired pixels are distinct, so such an ``A`` exists whenever ``need <= fired``
    (the ages below ``NEVER_AGE``). Starts from ``guess`` (a search start only; see
    :func:`_age_threshold_from`)."""
    q = guess if guess >= need - 1 else np.int64(need - 1)
    if q >= NEVER_AGE:
        q = NEVER_AGE - 1
    return _age_threshold_from(ages, n, need, fired, q, _count_le(ages, n, q))


@njit(cache=True)
def _age_threshold_from(ages, n, need, fired, q, cq):
    """:func:`_age_threshold` given a first probe: ``cq`` ages of ``ages[:n]`` are ``<= q``
    (the kernel counts them while it computes the ages, saving one pass).

    Search: bracket [lo, hi] with count(<= lo) < need <= count(<= hi), probing alternately by
    interpolation and by bisection (doubling while there is no upper bound); each probe is one
    branch-free pass over the window. Once a probe counts within ``_STEP_WITHIN`` of ``need``
    the answer is reached exactly by stepping from age to age (one min / max pass each: no
    division, a known number of passes), instead of more probes.
    """
    if fired == need:
        return NEVER_AGE - 1
    lo = np.int64(-1)
    cl = 0
    hi = NEVER_AGE
    ch = fired
    step = 0
    while cq != need:
        d = cq - need
        if 0 < d <= _STEP_WITHIN:
            # need + d ages are <= q: drop the d largest of them (the first pass lands on
            # the largest age <= q, each further one on the next smaller age)
            b = q + 1
            for _ in range(d + 1):
                b = _max_below(ages, n, b)
            return b
        if -_STEP_WITHIN <= d < 0:
            # -d more ages are needed: the next -d ages above q (there are: need <= fired)
            b = q
            for _ in range(-d):
                b = _min_above(ages, n, b)
            return b
        if cq < need:
            lo = q
            cl = cq
        else:
            hi = q
            ch = cq
        if hi == NEVER_AGE:
            q = 2 * lo + 1 if lo < NEVER_AGE // 4 else NEVER_AGE - 1
        elif step & 1:
            q = lo + (hi - lo) // 2
        else:
            q = lo + ((hi - lo) * (need - cl)) // (ch - cl)
            if q <= lo:
                q = lo + 1
            if q >= hi:
                q = hi - 1
        step += 1
        cq = _count_le(ages, n, q)
    return q


@njit(cache=True, inline="always")
def _harris_events(events, first, n_events, arrival, counter, guess, queue_size, radius, width,
                   height, packed_smooth, packed_deriv, gauss, harris_k, corner_threshold,
                   edge_threshold, has_edge, labels, scores, lo, hi):
    """The loop of :func:`harris_kernel` over ``events[first:n_events]`` (already checked).

    Every event updates the SAE; the events ``lo <= i < hi`` are labelled and scored (the
    others' ``labels`` / ``scores`` are not written). So two threads, each with its own copy of
    the state and all the events, label the chunk between them exactly as one thread does
    (:mod:`evslip.features.threads`); the single thread labels ``0..n``.
    """
    side = 2 * radius + 1
    nout = side - 4
    n = side * side
    ages = np.empty(n, dtype=np.int64)
    ps = np.empty(side, dtype=np.int64)
    pd = np.empty(side, dtype=np.int64)
    offset = np.int64(0)
    for v in range(nout):
        offset |= np.int64(FIELD_BIAS) << (8 * v)
    scale = 1.0 / (12.0 ** 4)
    for i in range(first, n_events):
        e = events[i]
        ex = np.int64(e.x)
        ey = np.int64(e.y)
        pol = np.int64(e.p)
        sae = arrival[pol]
        c = counter[pol]
        counter[pol] = c + 1
        # the queue update precedes the test: the event is part of its own patch
        sae[ey + radius, ex + radius] = c
        if i < lo or i >= hi:
            continue  # the other thread's event: only the SAE update above
        labels[i] = 0
        scores[i] = np.nan
        # reference border: x < r or x > W - r (and the same in y) has no score
        if ex < radius or ex > width - radius or ey < radius or ey > height - radius:
            continue
        # the search starts from the last threshold found in this 8 x 8 cell, and its first
        # probe is counted while the ages are computed
        cell_y = ey >> GUESS_CELL_SHIFT
        cell_x = ex >> GUESS_CELL_SHIFT
        q0 = guess[pol, cell_y, cell_x]
        if q0 < queue_size - 1:
            q0 = np.int64(queue_size - 1)
        fired = 0
        c0 = 0
        uex = np.uint64(ex)  # unsigned: no negative-index fix-up per read (see ARC*)
        for r in range(side):
            row = sae[np.uint64(ey + r)]
            for q in range(side):
                v = row[uex + np.uint64(q)]
                f = v >= 0
                fired += f
                age = c - v if f else NEVER_AGE
                c0 += age <= q0
                ages[r * side + q] = age
        if fired < queue_size:
            continue  # the queue is not full yet: no score
        age_max = _age_threshold_from(ages, n, queue_size, fired, q0, c0)
        if fired > queue_size:  # (a full window's answer, NEVER_AGE - 1, is no start point)
            guess[pol, cell_y, cell_x] = age_max
        for r in range(side):
            bits = 0
            for q in range(side):
                bits |= np.int64(ages[r * side + q] <= age_max) << q
            ps[r] = packed_smooth[np.uint64(bits)]
            pd[r] = packed_deriv[np.uint64(bits)]
        a = 0.0
        b = 0.0
        d = 0.0
        for u in range(nout):
            gxs = pd[u] + 4 * pd[u + 1] + 6 * pd[u + 2] + 4 * pd[u + 3] + pd[u + 4]
            gys = ps[u] + 2 * ps[u + 1] - 2 * ps[u + 3] - ps[u + 4] + offset
            for v in range(nout):
                gx = ((gxs >> (8 * v)) & 255) - FIELD_BIAS
                gy = ((gys >> (8 * v)) & 255) - FIELD_BIAS
                w = gauss[u, v]
                a += w * (gx * gx)
                b += w * (gx * gy)
                d += w * (gy * gy)
        score = (a * d - b * b - harris_k * (a + d) * (a + d)) * scale
        scores[i] = score
        if score > corner_threshold:
            labels[i] = 2
        elif has_edge and score < edge_threshold:
            labels[i] = 1


@njit(cache=True)
def harris_kernel(events, t_prev, arrival, counter, guess, queue_size, radius, width, height,
                  packed_smooth, packed_deriv, gauss, harris_k, corner_threshold,
                  edge_threshold, has_edge, labels, scores):
    """e-Harris on one chunk (a record array of ``EVENT_DTYPE``), after checking it
    (:func:`_first_invalid`, whose triple it returns; ``t_prev``: the previous chunk's last time).

    ``arrival[p]`` is the polarity's SAE of arrival counters (``counter[p]`` is the next one),
    padded by ``radius`` on every side (the padding never fires); ``guess[p, cy, cx]`` is the
    last age threshold found in the event's cell (``GUESS_CELL_SHIFT``), a search start only.
    The reference's queue (the ``queue_size`` most recent distinct pixels of the window) is the
    set of the ``queue_size`` smallest ages ``counter - arrival`` of the window, found by
    :func:`_age_threshold_from`. The binary patch is
    differentiated through row tables: ``packed_smooth[mask]`` / ``packed_deriv[mask]`` hold, in
    8-bit fields, the 5-tap [1,4,6,4,1] / [1,2,0,-2,-1] correlations of a row whose set pixels
    are the bits of ``mask`` (the derivative biased by +8), so the vertical 5-tap pass works on
    all output columns of a row at once. Gradients stay integers (12x the reference's
    normalised Sobel), so the score is ``(a d - b^2 - k (a + d)^2) / 12^4``.
    """
    bad, reason, last = _first_invalid(events, width, height, t_prev)
    if bad >= 0:
        return bad, reason, last
    _harris_events(events, 0, events.shape[0], arrival, counter, guess, queue_size, radius,
                   width, height, packed_smooth, packed_deriv, gauss, harris_k, corner_threshold,
                   edge_threshold, has_edge, labels, scores, 0, events.shape[0])
    return bad, reason, last


# --------------------------------------------------------------------------------------------
# e-Harris on two threads (evslip.features.threads): a chunk is posted to a worker thread that
# labels its tail with its own copy of the state while the caller labels the head. The worker
# claims a chunk before it touches anything; a chunk it has not claimed by the time the caller
# reaches the tail (it was parked, or descheduled) is taken back and labelled by the caller.
# --------------------------------------------------------------------------------------------
#: Slots of the hand-shake array ``ctrl``: the number of the last chunk posted, its size, the
#: number of the last chunk the worker finished, whether the worker is spinning (1) or parked
#: (0), a stop request, where the chunk is split (the caller labels ``[0, split)``, the worker
#: ``[split, size)``), the caller's share of a chunk in 1/1024, the claim: the posted
#: chunk's number until the worker claims it (its negative) or the caller takes it back (0),
#: and how many times a worker entered its loop. Every kernel here releases the GIL: a worker
#: waking from its park needs it for a moment, and the caller holds it almost all the time
#: otherwise (holding it in these kernels too left a woken worker waiting up to the 5 ms
#: switch interval, with the chunks of that time labelled alone: p99 at 500 k ev/s 106-109 ->
#: 131-147 us). So copy, pickle or fork a two-thread detector between its calls, from the
#: thread that feeds it.
(CTRL_POSTED, CTRL_SIZE, CTRL_DONE, CTRL_AWAKE, CTRL_STOP, CTRL_SPLIT, CTRL_SHARE,
 CTRL_CLAIM, CTRL_ENTERED) = range(9)
CTRL_SLOTS = 16
#: Bounds and step of the caller's share (1/1024): it moves one step per shared chunk towards
#: the thread that finishes first, so that neither waits long for the other.
SHARE_MIN, SHARE_MAX, SHARE_STEP = 128, 896, 4
#: :func:`harris_two` outcomes: both shares done; done, but the worker is parked (wake it for
#: the next chunks); the worker claimed the chunk but did not finish in time (check that it
#: is alive, then :func:`harris_wait`).
TWO_DONE, TWO_PARKED, TWO_LATE = 0, 1, 2


@njit(cache=True, nogil=True)
def harris_two(events, t_prev, arrival, counter, guess, queue_size, radius, width, height,
               packed_smooth, packed_deriv, gauss, harris_k, corner_threshold, edge_threshold,
               has_edge, labels, scores, ctrl, buf, out_labels, out_scores, other_arrival,
               other_counter, max_spins):
    """A chunk on two threads. Checks it (:func:`_first_invalid`, whose triple it returns with
    a ``TWO_*`` outcome), copies it into the worker's ``buf`` and posts it, labels the head
    with the caller's state, then either the worker has claimed the chunk (the caller applies
    the tail's SAE updates, waits for the worker and copies its labels) or the caller takes it
    back and labels the tail too, then applies the chunk's SAE updates to the worker's copy
    (``other_*``: untouched by a worker that did not claim)."""
    bad, reason, last = _first_invalid(events, width, height, t_prev)
    if bad >= 0:
        return bad, reason, last, TWO_DONE
    n = events.shape[0]
    for i in range(n):
        buf[i] = events[i]
    split = (n * ctrl[CTRL_SHARE] + 512) >> 10
    posted = ctrl[CTRL_POSTED] + 1
    ctrl[CTRL_SIZE] = n
    ctrl[CTRL_SPLIT] = split
    ctrl[CTRL_CLAIM] = posted
    atomic_store(ctrl, CTRL_POSTED, posted)
    _harris_events(events, 0, split, arrival, counter, guess, queue_size, radius, width, height,
                   packed_smooth, packed_deriv, gauss, harris_k, corner_threshold,
                   edge_threshold, has_edge, labels, scores, 0, split)
    if atomic_cas(ctrl, CTRL_CLAIM, posted, 0):
        # not claimed: the caller labels the tail as well, and updates the worker's copy
        _harris_events(events, split, n, arrival, counter, guess, queue_size, radius, width,
                       height, packed_smooth, packed_deriv, gauss, harris_k, corner_threshold,
                       edge_threshold, has_edge, labels, scores, split, n)
        _sae_updates(events, other_arrival, other_counter, radius)
        return bad, reason, last, TWO_DONE if atomic_load(ctrl, CTRL_AWAKE) == 1 else TWO_PARKED
    _sae_updates(events[split:], arrival, counter, radius)  # (the worker labels the tail)
    share = ctrl[CTRL_SHARE]
    if atomic_load(ctrl, CTRL_DONE) == posted:
        share = max(SHARE_MIN, share - SHARE_STEP)  # the worker was first: give it more
    else:
        share = min(SHARE_MAX, share + SHARE_STEP)
    ctrl[CTRL_SHARE] = share
    if harris_wait(ctrl, labels, scores, out_labels, out_scores, max_spins):
        return bad, reason, last, TWO_DONE
    return bad, reason, last, TWO_LATE


@njit(cache=True, inline="always")
def _sae_updates(events, arrival, counter, radius):
    """The SAE updates of a chunk alone (a copy of the state that labels none of it)."""
    for i in range(events.shape[0]):
        e = events[i]
        pol = np.int64(e.p)
        c = counter[pol]
        counter[pol] = c + 1
        arrival[pol, np.int64(e.y) + radius, np.int64(e.x) + radius] = c


@njit(cache=True, nogil=True)
def harris_wait(ctrl, labels, scores, out_labels, out_scores, max_spins):
    """Wait (spinning) until the worker finished the chunk it claimed, then copy its labels
    and scores (``[split, size)``) into ``labels`` / ``scores``. False if it did not finish
    within ``max_spins``."""
    posted = ctrl[CTRL_POSTED]
    k = 0
    while atomic_load(ctrl, CTRL_DONE) != posted:
        k += 1
        if k > max_spins:
            return False
        cpu_relax()
    for i in range(ctrl[CTRL_SPLIT], ctrl[CTRL_SIZE]):
        labels[i] = out_labels[i]
        scores[i] = out_scores[i]
    return True


@njit(cache=True, nogil=True)
def harris_solo(events, t_prev, arrival, counter, guess, queue_size, radius, width, height,
                packed_smooth, packed_deriv, gauss, harris_k, corner_threshold, edge_threshold,
                has_edge, labels, scores, other_arrival, other_counter):
    """:func:`harris_kernel` on the caller's copy of the state, then the chunk's SAE updates on
    the worker's copy (a few ns an event). For a chunk too small to share, or while the worker
    is parked: between chunks the worker does not touch its copy."""
    bad, reason, last = harris_kernel(events, t_prev, arrival, counter, guess, queue_size,
                                      radius, width, height, packed_smooth, packed_deriv, gauss,
                                      harris_k, corner_threshold, edge_threshold, has_edge,
                                      labels, scores)
    if bad < 0:
        _sae_updates(events, other_arrival, other_counter, radius)
    return bad, reason, last


@njit(cache=True, nogil=True)
def harris_worker(ctrl, buf, out_labels, out_scores, arrival, counter, guess, queue_size,
                  radius, width, height, packed_smooth, packed_deriv, gauss, harris_k,
                  corner_threshold, edge_threshold, has_edge, spin_limit):
    """The worker thread's loop: claim every posted chunk and label its tail (its own state),
    spinning between chunks; a chunk the caller took back is skipped. Returns 0 after
    ``spin_limit`` idle spins (parked: the thread sleeps until woken) or 1 when asked to
    stop."""
    atomic_store(ctrl, CTRL_AWAKE, 1)
    atomic_store(ctrl, CTRL_ENTERED, ctrl[CTRL_ENTERED] + 1)
    done = atomic_load(ctrl, CTRL_POSTED)  # (anything posted before was taken back)
    idle = 0
    while True:
        posted = atomic_load(ctrl, CTRL_POSTED)
        if posted == done:
            if atomic_load(ctrl, CTRL_STOP) != 0:
                atomic_store(ctrl, CTRL_AWAKE, 0)  # (later chunks: the caller alone)
                return 1
            idle += 1
            if idle > spin_limit:
                atomic_store(ctrl, CTRL_AWAKE, 0)
                if atomic_load(ctrl, CTRL_POSTED) == done:
                    return 0
                atomic_store(ctrl, CTRL_AWAKE, 1)  # a chunk came in meanwhile
                idle = 0
            cpu_relax()
            continue
        idle = 0
        done = posted
        if not atomic_cas(ctrl, CTRL_CLAIM, posted, -posted):
            continue  # taken back by the caller (or a newer chunk is posted: claim that)
        n = ctrl[CTRL_SIZE]
        _harris_events(buf, 0, n, arrival, counter, guess, queue_size, radius, width, height,
                       packed_smooth, packed_deriv, gauss, harris_k, corner_threshold,
                       edge_threshold, has_edge, out_labels, out_scores, ctrl[CTRL_SPLIT], n)
        atomic_store(ctrl, CTRL_DONE, posted)


@njit(cache=True, nogil=True)
def spin_rate(ctrl, spins):
    """``spins`` idle spins of :func:`harris_worker` (for its calibration in time)."""
    s = 0
    for _ in range(spins):
        s += atomic_load(ctrl, CTRL_POSTED) == -1
        cpu_relax()
    return s


# --------------------------------------------------------------------------------------------
# circles (e-FAST and ARC*)
# --------------------------------------------------------------------------------------------
# Both detectors read a circle through a flat SAE: ``sae[k + off[j]]`` with ``k`` the flat index
# of the event's pixel in its polarity's plane and ``off`` = dy * width + dx (no border check is
# needed: events nearer the border than the circle's radius never read it). The values go into
# ``buf`` twice (``buf[j] = buf[j + n]``) so that an arc growing both ways from any start never
# wraps: its right end walks up from ``start + 1`` and its left end down from ``start + n - 1``.
# Indices are unsigned in both: numba adds a negative-index fix-up (sign test and add) to every
# access through a signed index, which was a fifth of ARC*'s time. The circle offsets, viewed
# as uint64, wrap modulo 2**64, so ``k + off[j]`` is still the right (non-negative) index.
_U1 = np.uint64(1)
#: Sizes of the two circles, as constants in ARC*: LLVM then knows every loop's trip count
#: (-5 %).
_N_SMALL = 16
_N_LARGE = 20


@njit(cache=True, inline="always")
def _load_circle(sae, k, off, n, buf):
    """Copy the circle into ``buf[:n]`` and ``buf[n:2n]`` (``off`` uint64, ``n`` uint64);
    return ``(newest, low)``: the index of its first maximum (uint64) and its minimum value."""
    best = sae[k + off[0]]
    low = best
    newest = np.uint64(0)
    buf[0] = best
    buf[n] = best
    for jj in range(1, n):
        j = np.uint64(jj)
        v = sae[k + off[j]]
        buf[j] = v
        buf[j + n] = v
        newer = v > best
        newest = j if newer else newest
        best = v if newer else best
        low = min(low, v)
    return newest, low


# --------------------------------------------------------------------------------------------
# e-FAST
# --------------------------------------------------------------------------------------------
@njit(cache=True, inline="always")
def _fast_streak(buf, newest, n, smin, smax):
    """e-FAST's test on one circle (values in ``buf``, doubled; ``newest`` an index of a maximum):
    is there an arc of ``smin..smax`` contiguous pixels whose oldest timestamp is strictly newer
    than every pixel outside it?

    The reference tries every start and length. Such an arc A of length s contains every maximum,
    and growing an arc from a maximum, always by the newer of its two outer neighbours, builds
    exactly A after s steps (while G is a strict sub-arc of A, one neighbour is in A, and any
    element of A is newer than any outside it). So only that greedy arc G_s is tested, for s =
    smin..smax: it qualifies iff exactly s circle values are >= min(G_s) (``docs/features.md``).
    The counts grow with s, so a count above ``smax`` ends the search.
    """
    right = newest + _U1
    left = newest + np.uint64(n) - _U1
    arc_min = buf[newest]
    for s in range(2, smax + 1):
        rv = buf[right]
        lv = buf[left]
        if rv > lv:
            arc_min = min(arc_min, rv)
            right += _U1
        else:
            arc_min = min(arc_min, lv)
            left -= _U1
        if s >= smin:
            count = 0
            for j in range(n):  # branch-free, vectorised
                count += buf[j] >= arc_min
            if count == s:
                return True
            if count > smax:
                return False
    return False


@njit(cache=True)
def circle_has_streak(vals, smin, smax):
    """:func:`_fast_streak` on a plain array of circle values (for the tests)."""
    n = vals.shape[0]
    buf = np.empty(2 * n, dtype=np.int64)
    newest, _ = _load_circle(vals, np.uint64(0), np.arange(n).astype(np.uint64), np.uint64(n),
                             buf)
    return _fast_streak(buf, newest, n, smin, smax)


@njit(cache=True)
def fast_kernel(events, t_prev, sae, width, height, border, off_small, off_large, small_min,
                small_max, large_min, large_max, labels):
    """e-FAST on one chunk (checked first, as :func:`harris_kernel`); ``sae`` is the flat
    (2, height, width) SAE of timestamps; ``off_*`` the flat circle offsets
    (:func:`evslip.features.layout.circle_offsets`). ``labels`` must be zero on entry (only
    corners are written)."""
    plane = np.uint64(width * height)
    uw = np.uint64(width)
    n_small = off_small.shape[0]
    n_large = off_large.shape[0]
    us_off = off_small.view(np.uint64)
    ul_off = off_large.view(np.uint64)
    buf = np.empty(2 * max(n_small, n_large), dtype=np.int64)
    bad, reason, last = _first_invalid(events, width, height, t_prev)
    if bad >= 0:
        return bad, reason, last
    for i in range(events.shape[0]):
        e = events[i]
        ex = np.int64(e.x)
        ey = np.int64(e.y)
        k = np.uint64(e.p) * plane + np.uint64(e.y) * uw + np.uint64(e.x)
        sae[k] = e.t  # the SAE update precedes the test
        if ex < border or ex >= width - border or ey < border or ey >= height - border:
            continue
        newest, _ = _load_circle(sae, k, us_off, np.uint64(n_small), buf)
        if not _fast_streak(buf, newest, n_small, small_min, small_max):
            continue
        newest, _ = _load_circle(sae, k, ul_off, np.uint64(n_large), buf)
        if _fast_streak(buf, newest, n_large, large_min, large_max):
            labels[i] = 2
    return bad, reason, last


# --------------------------------------------------------------------------------------------
# ARC*
# --------------------------------------------------------------------------------------------
@njit(cache=True, inline="always")
def _arc_valid(buf, newest, low, n, min_thr, max_thr):
    """ARC*'s test on one circle (values in ``buf``, doubled; ``newest`` its first maximum as
    uint64, ``low`` its minimum): grow the arc of newest elements from the newest pixel, one
    side at a time (the side whose next pixel is newer; the left one on ties), and accept if its
    final length is a minority (``<= max_thr``) or a majority (``n - max_thr .. n - min_thr``)
    of the circle.

    Same steps and comparisons as the reference, with four shortcuts that change no result
    (``docs/features.md``): the doubled buffer replaces its modulo; the reference's
    ``if side_min < seg_min: seg_min = side_min`` is a plain assignment, because the running
    minimum of the side being extended never exceeds the arc's minimum (the running minima of
    the extensions never increase); the loop stops as soon as the length exceeds both
    ``n - min_thr`` and ``max_thr`` (it never shrinks, and such a length is rejected); and it
    stops, rejecting, as soon as the arc's minimum is the circle's minimum ``low``: from then on
    every extension is ``>= seg_min`` (and ``seg_min`` stays ``low``), so the arc grows to all
    ``n`` pixels, more than both ``n - min_thr`` and ``max_thr`` (``1 <= min_thr <= max_thr <
    n``). That last one ends ~80 % of the small-circle tests on the
    first 30k events of poster_translation / boxes_rotation (60-70 % right after the
    unconditional extensions), but only 4 % on the 3 M-event synthetic stream. (Branch-free
    selects, with or without look-ahead loads, measured 1.2-1.5x slower: the serial
    select/load chain costs more than the branch mispredictions.)"""
    seg_min = buf[newest]
    right = newest + _U1
    left = newest + np.uint64(n) - _U1
    lv = buf[left]
    rv = buf[right]
    lmin = lv
    rmin = rv
    it = 1
    # the first min_thr - 1 extensions are taken unconditionally
    while it < min_thr:
        if rv > lv:
            seg_min = rmin
            right += _U1
            rv = buf[right]
            rmin = min(rmin, rv)
        else:
            seg_min = lmin
            left -= _U1
            lv = buf[left]
            lmin = min(lmin, lv)
        it += 1
    if seg_min == low:
        return False
    size = min_thr
    # a size above both accepted ranges stays rejected (sizes never shrink)
    too_long = max(n - min_thr, max_thr)
    while it < n:
        if rv > lv:
            if rv >= seg_min:
                size = it + 1
                if size > too_long:
                    return False
                seg_min = rmin
                if seg_min == low:
                    return False
            right += _U1
            rv = buf[right]
            rmin = min(rmin, rv)
        else:
            if lv >= seg_min:
                size = it + 1
                if size > too_long:
                    return False
                seg_min = lmin
                if seg_min == low:
                    return False
            left -= _U1
            lv = buf[left]
            lmin = min(lmin, lv)
        it += 1
    return size <= max_thr or size >= n - max_thr


@njit(cache=True)
def circle_arc_valid(vals, min_thr, max_thr):
    """:func:`_arc_valid` on a plain array of circle values (for the tests)."""
    n = vals.shape[0]
    buf = np.empty(2 * n, dtype=np.int64)
    newest, low = _load_circle(vals, np.uint64(0), np.arange(n).astype(np.uint64),
                                   np.uint64(n), buf)
    return _arc_valid(buf, newest, low, n, min_thr, max_thr)


@njit(cache=True)
def arcstar_kernel(events, t_prev, sae, sae_latest, width, height, filter_us, border,
                   off_small, off_large, small_min, small_max, large_min, large_max, labels):
    """ARC* on one chunk (checked first, as :func:`harris_kernel`). ``sae_latest`` (flat (2, height, width)) is the newest timestamp of
    every event, filtered or not, ``sae`` the newest of the events that passed the filter.
    ``off_small`` / ``off_large`` must be the offsets of ``CIRCLE3`` / ``CIRCLE4`` (their sizes
    are compiled in). ``labels`` must be zero on entry (only corners are written)."""
    plane = np.uint64(width * height)
    uw = np.uint64(width)
    n_small = np.uint64(_N_SMALL)
    n_large = np.uint64(_N_LARGE)
    us_off = off_small.view(np.uint64)
    ul_off = off_large.view(np.uint64)
    buf = np.empty(2 * max(_N_SMALL, _N_LARGE), dtype=np.int64)
    bad, reason, last = _first_invalid(events, width, height, t_prev)
    if bad >= 0:
        return bad, reason, last
    for i in range(events.shape[0]):
        e = events[i]
        ex = np.int64(e.x)
        ey = np.int64(e.y)
        pol = np.uint64(e.p)
        et = e.t
        pixel = np.uint64(e.y) * uw + np.uint64(e.x)
        k = pol * plane + pixel
        t_last = sae_latest[k]
        t_last_inv = sae_latest[(_U1 - pol) * plane + pixel]
        sae_latest[k] = et
        # same-polarity refractory filter; an opposite-polarity event in between lifts it
        # (NEVER + filter_us cannot overflow and is older than any timestamp)
        if not (et > t_last + filter_us or t_last_inv > t_last):
            continue
        sae[k] = et
        if ex < border or ex >= width - border or ey < border or ey >= height - border:
            continue
        newest, low = _load_circle(sae, k, us_off, n_small, buf)
        if not _arc_valid(buf, newest, low, _N_SMALL, small_min, small_max):
            continue
        newest, low = _load_circle(sae, k, ul_off, n_large, buf)
        if _arc_valid(buf, newest, low, _N_LARGE, large_min, large_max):
            labels[i] = 2
    return bad, reason, last


@njit(cache=True)
def first_invalid(events, width, height, t_prev):
    """:func:`_first_invalid` as a kernel of its own (a chunk labelled in pieces is checked
    whole first)."""
    return _first_invalid(events, width, height, t_prev)
