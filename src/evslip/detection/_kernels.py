"""Numba kernels of the detection stage: per-bin event counting and the slip state machines.

Each kernel takes only arrays and numbers; the Python classes in :mod:`windows` and
:mod:`detectors` check the inputs and keep the state between calls. Plain twins live in
``tests/detection/naive_windows.py`` and ``tests/detection/naive_detectors.py``.
"""

from __future__ import annotations

import numpy as np
from numba import njit

#: Row of each count in the bin arrays of :func:`sparse_bins` / :func:`report_windows`.
ROW_RAW, ROW_EDGE, ROW_CORNER, ROW_ON, ROW_OFF = 0, 1, 2, 3, 4
N_ROWS = 5

#: Status codes returned by :func:`sparse_bins` (0 = fine). ``OUT_OF_RANGE``: an event whose
#: window could not be represented in int64 microseconds (see :func:`sparse_bins`).
OK, UNSORTED, BAD_POLARITY, BAD_LABEL = 0, 1, 2, 3
OUT_OF_RANGE, NEED_ROOM = 9, 11

#: Detector modes of :func:`run_detector`.
MODE_BASELINE, MODE_FEATURE, MODE_EDGE, MODE_CORNER = 0, 1, 2, 3


@njit(cache=True, nogil=True)
def n_bins(t, origin_us, bin_us):
    """Number of bins a sorted chunk fills (the room :func:`sparse_bins` needs)."""
    nb = 0
    if t.shape[0] == 0:
        return nb
    bin_end = t[0]
    for i in range(t.shape[0]):
        ti = t[i]
        if ti >= bin_end:
            d = ti - origin_us
            if d < 0:
                return nb + 1  # (sparse_bins refuses the chunk there)
            nb += 1
            bin_end = origin_us + d // bin_us * bin_us + bin_us
    return nb


@njit(cache=True, nogil=True)
def sparse_bins(t, labels, p, has_labels, t_prev, origin_us, bin_us, start_limit, idx, cnt):
    """Count a chunk into its non-empty bins only: memory and time follow the events, never
    the time they span.

    Bin ``b`` (absolute index) covers ``[origin + b*bin_us, origin + (b+1)*bin_us)``. ``t`` must
    be sorted, not before ``t_prev`` (the last time of the previous chunk) nor ``origin_us``.
    A bin must start at or before ``start_limit`` (``INT64_MAX - window_us``: the end of every
    window holding it fits int64), and an event may lie at most ``INT64_MAX`` us after the
    origin.

    Writes the ascending bin indices to ``idx[:nb]`` (int64) and their counts to
    ``cnt[:, :nb]`` (int64, rows raw, edge, corner, on, off) and returns ``(status, i, nb)``:
    ``OK``; ``NEED_ROOM`` when the buffers hold fewer bins (grow them to :func:`n_bins` and
    call again; the buffers are not grown here: an array grown inside the loop costs 10x);
    or a problem with one of the events up to ``i`` (the caller locates it; what was written
    means nothing). Counts of the current bin live in registers until the bin changes (events
    arrive sorted, so that happens once per bin); the tests per event are branch-free.
    """
    n = t.shape[0]
    if n == 0:
        return OK, 0, 0
    cap = min(idx.shape[0], cnt.shape[1])
    prev = t_prev
    unsorted = False
    bad_p = False
    bad_l = False
    j = -1
    bin_end = t[0]  # the first event opens the first bin
    i_bin = 0
    c_on = 0
    c_edge = 0
    c_corner = 0
    for i in range(n):
        ti = t[i]
        if ti >= bin_end:
            if j >= 0:
                cnt[ROW_RAW, j] = i - i_bin
                cnt[ROW_ON, j] = c_on
                cnt[ROW_OFF, j] = i - i_bin - c_on
                cnt[ROW_EDGE, j] = c_edge
                cnt[ROW_CORNER, j] = c_corner
            c_on = 0
            c_edge = 0
            c_corner = 0
            i_bin = i
            d = ti - origin_us
            if d < 0:  # before the origin (unsorted), or more than INT64_MAX after it (wrapped)
                return OUT_OF_RANGE, i, 0
            b = d // bin_us
            start = origin_us + b * bin_us
            if start > start_limit:
                return OUT_OF_RANGE, i, 0
            j += 1
            if j == cap:
                return NEED_ROOM, i, 0
            idx[j] = b
            bin_end = start + bin_us
        unsorted |= ti < prev
        prev = ti
        pi = p[i]
        c_on += pi == 1
        bad_p |= (pi != 0) & (pi != 1)
        if has_labels:
            li = labels[i]
            c_edge += li == 1
            c_corner += li == 2
            bad_l |= (li < 0) | (li > 2)
    cnt[ROW_RAW, j] = n - i_bin
    cnt[ROW_ON, j] = c_on
    cnt[ROW_OFF, j] = n - i_bin - c_on
    cnt[ROW_EDGE, j] = c_edge
    cnt[ROW_CORNER, j] = c_corner
    nb = j + 1
    if unsorted:
        return UNSORTED, n, nb
    if bad_p:
        return BAD_POLARITY, n, nb
    if bad_l:
        return BAD_LABEL, n, nb
    return OK, n, nb


@njit(cache=True, nogil=True)
def report_windows(pidx, pcnt, k0, k1, m, run0, keep_run, origin_us, step_us):
    """Windows ``k0 .. k1`` (absolute indices, inclusive) from the non-empty bins ``pidx``
    (ascending, none before ``k0``) and their counts ``pcnt`` (5, nb); window ``k`` sums the
    bins ``k .. k + m - 1``.

    Lists every non-empty window, and of each run of empty windows its first ``keep_run``
    (``run0``: the empty windows just before ``k0``, so a run goes on across calls); the rest
    of a run is left out: a listed window followed by one that is not means the windows in
    between are empty. Time and memory follow the bins, never ``k1 - k0``.

    Returns ``(starts, sums, run)``: the listed windows' starts (int64[L]), their counts
    (int64[5, L]) and the empty windows at the end of the range (for the next call).
    """
    nb = pidx.shape[0]
    total = k1 - k0 + 1
    if total <= 0:
        return np.empty(0, dtype=np.int64), np.zeros((N_ROWS, 0), dtype=np.int64), run0
    bound = nb * m + keep_run * (nb + 1)
    cap = total if total < bound else bound
    starts = np.empty(cap, dtype=np.int64)
    sums = np.zeros((N_ROWS, cap), dtype=np.int64)
    s = np.zeros(N_ROWS, dtype=np.int64)
    lo = 0
    hi = 0
    n_out = 0
    run = run0
    k = k0
    while k <= k1:
        top = k + m - 1
        while hi < nb and pidx[hi] <= top:
            for r in range(N_ROWS):
                s[r] += pcnt[r, hi]
            hi += 1
        while lo < hi and pidx[lo] < k:
            for r in range(N_ROWS):
                s[r] -= pcnt[r, lo]
            lo += 1
        if hi > lo:  # a bin holds at least one event: the window is not empty
            starts[n_out] = origin_us + k * step_us
            for r in range(N_ROWS):
                sums[r, n_out] = s[r]
            n_out += 1
            run = 0
            k += 1
        elif run < keep_run:
            starts[n_out] = origin_us + k * step_us
            n_out += 1
            run += 1
            k += 1
        else:  # the rest of the run is not listed: jump to the next window holding a bin
            nxt = k1 + 1
            if hi < nb and pidx[hi] - m + 1 < nxt:
                nxt = pidx[hi] - m + 1
            k = nxt
    return starts[:n_out], sums[:, :n_out], run


@njit(cache=True, nogil=True)
def run_detector(mode, raw, edge, corner, on_thr, off_thr, state, slip):
    """Algorithm 2's hysteresis over consecutive windows; writes ``slip`` and returns the last state.

    ``on_thr``/``off_thr`` are float64[3] (raw, edge, corner): the biased threshold
    ``Th * (1 + S_bias)`` that turns slip on and the noise threshold ``Th`` below which it turns
    off. Between the two, the previous state is held. Feature mode: on needs edge AND corner at
    or above their on-thresholds, off needs edge AND corner below their off-thresholds.
    """
    s = state
    for k in range(raw.shape[0]):
        if mode == MODE_BASELINE:
            turn_on = raw[k] >= on_thr[0]
            turn_off = raw[k] < off_thr[0]
        elif mode == MODE_FEATURE:
            turn_on = (edge[k] >= on_thr[1]) and (corner[k] >= on_thr[2])
            turn_off = (edge[k] < off_thr[1]) and (corner[k] < off_thr[2])
        elif mode == MODE_EDGE:
            turn_on = edge[k] >= on_thr[1]
            turn_off = edge[k] < off_thr[1]
        else:
            turn_on = corner[k] >= on_thr[2]
            turn_off = corner[k] < off_thr[2]
        if turn_on:
            s = True
        elif turn_off:
            s = False
        slip[k] = s
    return s


def warm_up() -> None:
    """Compile (or load from cache) both kernels on tiny inputs, so timings exclude compilation."""
    t = np.arange(4, dtype=np.int64)
    lab = np.zeros(4, dtype=np.int8)
    p = np.ones(4, dtype=np.int8)
    idx = np.empty(4, dtype=np.int64)
    cnt = np.empty((N_ROWS, 4), dtype=np.int64)
    sparse_bins(t, lab, p, True, 0, 0, 1, 1000, idx, cnt)
    n_bins(t, 0, 1)
    report_windows(idx, cnt, np.int64(0), np.int64(3), np.int64(1), np.int64(0), np.int64(2),
                   np.int64(0), np.int64(1))
    c = np.zeros(2, dtype=np.int64)
    thr = np.ones(3, dtype=np.float64)
    run_detector(0, c, c, c, thr, thr, False, np.zeros(2, dtype=np.bool_))


# -- the fused streaming kernel: counting + slip state machine + episodes, one call per chunk --

#: Slots of the int64 state vector of :func:`fused_windows` (see :mod:`evslip.detection.fused`).
(F_ORIGIN, F_FIRST, F_LAST_T, F_HORIZON, F_APPROACH, F_SLIP, F_MAX_RAW, F_MAX_EDGE, F_MAX_CORNER,
 F_N_SAMPLED, F_EP_OPEN, F_EP_START, F_EP_LAST, F_EP_INC_RAW, F_EP_INC_EDGE, F_EP_INC_CORNER,
 F_EP_PEAK_RAW, F_EP_PEAK_EDGE, F_EP_PEAK_CORNER, F_EP_TOT_RAW, F_EP_TOT_EDGE, F_EP_TOT_CORNER,
 F_EP_N, F_N_SLIP, F_N_ONSET, F_N_EP) = range(26)
F_N_STATE = 26
#: "no value yet" in the state vector (origin, last event, horizon).
F_NONE = np.iinfo(np.int64).min

#: Rows of the output block of :func:`fused_windows` (one column per closed window).
(O_START, O_RAW, O_EDGE, O_CORNER, O_ON, O_OFF, O_TAG, O_SLIP, O_ONSET, O_S_RAW, O_S_EDGE,
 O_S_CORNER) = range(12)
O_N_ROWS = 12
#: Columns of an episode row (complete episodes only; the open one stays in the state).
(E_START, E_END, E_INC_RAW, E_INC_EDGE, E_INC_CORNER, E_PEAK_RAW, E_PEAK_EDGE, E_PEAK_CORNER,
 E_TOT_RAW, E_TOT_EDGE, E_TOT_CORNER, E_N) = range(12)
E_N_COLS = 12

#: What :func:`fused_windows` does with the windows it closes.
WIN_COUNT, WIN_SAMPLE, WIN_JUDGE = 0, 1, 2
#: Its status codes (``OK``, ``UNSORTED``... and ``OUT_OF_RANGE`` as above; after an error
#: nothing was changed). ``F_GAP``: a silence longer than ``max_gap_us``.
F_STOPPED, F_NEED_BINS, F_NEED_OUT, F_BEFORE_ORIGIN, F_LATE, F_GAP = 4, 5, 6, 7, 8, 10


@njit(cache=True, nogil=True)
def fused_windows(t, labels, p, has_labels, horizon, bound, action, tag, window_us, max_gap_us,
                  state, thr, bins, out, col, ep_out):  # pragma: no cover - compiled
    """Count a chunk, close the windows it completes and judge them, in one call.

    Tiling windows ``[origin + k*window_us, origin + (k+1)*window_us)``; ``state`` (int64, slots
    ``F_*``) carries everything across calls, so any chunking gives the same result. ``bins``
    (5, n) holds the counts of the open windows (column 0 = window ``state[F_FIRST]``).

    1. Check the chunk (sorted, not before the previous event nor the origin, its first event
       in no window closed already; polarity 0/1; labels 0-2 when ``has_labels``; no event
       nor ``horizon`` more than ``max_gap_us`` after the newest time known before it, the
       event, horizon or first open window: every window of a silence is closed and kept at
       once; every window must end within int64, so an event's window starts at or before
       ``INT64_MAX - window_us``) and the room in ``bins``/``out``/``ep_out``; on a problem
       return ``(status, index (-1: the horizon) or room needed, 0)`` having changed nothing.
    2. Count the events; the horizon (every event before it has been seen) becomes
       ``max(horizon, last event)``.
    3. Close the complete windows (end <= horizon) in order, stopping before the first one that
       starts at or after ``bound`` (status ``F_STOPPED``: the caller changes ``action`` there and
       calls again with no events). Each closed window fills a column of ``out`` from ``col``:
       counts, ``tag``, and per ``action``: ``WIN_SAMPLE`` keeps the running maxima of the windows
       ending by ``bound`` (:class:`~evslip.detection.calibration.NoiseSampler`), ``WIN_JUDGE``
       runs :func:`run_detector`'s hysteresis (``thr`` = on[3], off[3]), writes slip, onset (the
       first slip window of an episode) and the slip measures, and tracks the episodes as
       :class:`~evslip.detection.episodes.EpisodeTracker` does (ended ones go to ``ep_out``,
       ``state[F_N_EP]`` of them).

    Returns ``(status, info, n_closed)``.
    """
    n = t.shape[0]
    w = window_us
    origin = state[F_ORIGIN]
    last_t = state[F_LAST_T]
    hz = state[F_HORIZON]
    first = state[F_FIRST]
    start_limit = 9223372036854775807 - w
    if n > 0:
        if origin == F_NONE:
            origin = t[0]
        if t[0] < origin:
            return F_BEFORE_ORIGIN, 0, 0
        if t[0] < origin + first * w:
            return F_LATE, 0, 0  # its window is closed already
        prev = t[0] if last_t == F_NONE else last_t
        # the newest time known: the first open window, the newest event, the horizon
        front = origin + first * w
        if hz != F_NONE and hz > front:
            front = hz
        for i in range(n):
            ti = t[i]
            if ti < prev:
                return UNSORTED, i, 0
            ref = front if i == 0 else prev
            gap = ti - ref  # (wraps negative beyond int64)
            if ti > ref and (gap > max_gap_us or gap < 0):
                return F_GAP, i, 0
            if ti - origin < 0:  # more than INT64_MAX after the origin (wrapped)
                return OUT_OF_RANGE, i, 0
            if ti > start_limit and origin + (ti - origin) // w * w > start_limit:
                return OUT_OF_RANGE, i, 0  # its window would end past int64
            prev = ti
            if p[i] != 0 and p[i] != 1:
                return BAD_POLARITY, i, 0
            if has_labels and (labels[i] < 0 or labels[i] > 2):
                return BAD_LABEL, i, 0
        need = (t[n - 1] - origin) // w - first + 1
        if need > bins.shape[1]:
            return F_NEED_BINS, need, 0
        last_t = t[n - 1]
        if hz == F_NONE or last_t > hz:
            hz = last_t
    if horizon != F_NONE:
        if origin == F_NONE:
            origin = horizon
        front = origin + first * w
        if hz != F_NONE and hz > front:
            front = hz
        gap = horizon - front
        if horizon > front and (gap > max_gap_us or gap < 0 or horizon - origin < 0):
            return F_GAP, -1, 0
        if hz == F_NONE or horizon > hz:
            hz = horizon
    if origin == F_NONE or hz == F_NONE:
        state[F_N_ONSET] = 0
        state[F_N_EP] = 0
        return OK, 0, 0
    n_complete = 0 if hz < origin else (hz - origin) // w - first
    if n_complete < 0:
        n_complete = 0
    if n_complete > out.shape[1] - col or n_complete // 2 + 1 > ep_out.shape[0]:
        return F_NEED_OUT, n_complete, 0
    # (checked: from here on the call succeeds)
    state[F_N_ONSET] = 0
    state[F_N_EP] = 0
    # 2. count (events sorted: the column changes once per window, not per event)
    if n > 0:
        j = (t[0] - origin) // w - first
        bin_end = origin + (first + j + 1) * w
        for i in range(n):
            ti = t[i]
            if ti >= bin_end:
                j = (ti - origin) // w - first
                bin_end = origin + (first + j + 1) * w
            bins[ROW_RAW, j] += 1
            if p[i] == 1:
                bins[ROW_ON, j] += 1
            else:
                bins[ROW_OFF, j] += 1
            if has_labels:
                if labels[i] == 1:
                    bins[ROW_EDGE, j] += 1
                elif labels[i] == 2:
                    bins[ROW_CORNER, j] += 1
    state[F_ORIGIN] = origin
    state[F_LAST_T] = last_t
    state[F_HORIZON] = hz
    # 3. close
    mode = state[F_APPROACH]
    s = state[F_SLIP] != 0
    status = OK
    k = 0
    n_ep = 0
    # windows past the bins (a horizon far beyond the newest event) saw no event
    n_bins = bins.shape[1]
    while k < n_complete:
        ws = origin + (first + k) * w
        if ws >= bound:
            status = F_STOPPED
            break
        if k < n_bins:
            raw = bins[ROW_RAW, k]
            edge = bins[ROW_EDGE, k]
            corner = bins[ROW_CORNER, k]
            on = bins[ROW_ON, k]
            off = bins[ROW_OFF, k]
        else:
            raw = edge = corner = on = off = 0
        c = col + k
        out[O_START, c] = ws
        out[O_RAW, c] = raw
        out[O_EDGE, c] = edge
        out[O_CORNER, c] = corner
        out[O_ON, c] = on
        out[O_OFF, c] = off
        out[O_TAG, c] = tag
        slip = False
        onset = False
        if action == WIN_SAMPLE:
            if ws + w <= bound:
                state[F_MAX_RAW] = max(state[F_MAX_RAW], raw)
                state[F_MAX_EDGE] = max(state[F_MAX_EDGE], edge)
                state[F_MAX_CORNER] = max(state[F_MAX_CORNER], corner)
                state[F_N_SAMPLED] += 1
        elif action == WIN_JUDGE:
            if mode == MODE_BASELINE:
                turn_on = raw >= thr[0]
                turn_off = raw < thr[3]
            elif mode == MODE_FEATURE:
                turn_on = (edge >= thr[1]) and (corner >= thr[2])
                turn_off = (edge < thr[4]) and (corner < thr[5])
            elif mode == MODE_EDGE:
                turn_on = edge >= thr[1]
                turn_off = edge < thr[4]
            else:
                turn_on = corner >= thr[2]
                turn_off = corner < thr[5]
            was = s
            if turn_on:
                s = True
            elif turn_off:
                s = False
            slip = s
            onset = s and not was
            if s:
                state[F_N_SLIP] += 1
                if onset:
                    state[F_N_ONSET] += 1
                if state[F_EP_OPEN] == 0:
                    state[F_EP_OPEN] = 1
                    state[F_EP_START] = ws
                    state[F_EP_INC_RAW] = raw
                    state[F_EP_INC_EDGE] = edge
                    state[F_EP_INC_CORNER] = corner
                    state[F_EP_PEAK_RAW] = raw
                    state[F_EP_PEAK_EDGE] = edge
                    state[F_EP_PEAK_CORNER] = corner
                    state[F_EP_TOT_RAW] = raw
                    state[F_EP_TOT_EDGE] = edge
                    state[F_EP_TOT_CORNER] = corner
                    state[F_EP_N] = 1
                else:
                    state[F_EP_PEAK_RAW] = max(state[F_EP_PEAK_RAW], raw)
                    state[F_EP_PEAK_EDGE] = max(state[F_EP_PEAK_EDGE], edge)
                    state[F_EP_PEAK_CORNER] = max(state[F_EP_PEAK_CORNER], corner)
                    state[F_EP_TOT_RAW] += raw
                    state[F_EP_TOT_EDGE] += edge
                    state[F_EP_TOT_CORNER] += corner
                    state[F_EP_N] += 1
                state[F_EP_LAST] = ws
            elif state[F_EP_OPEN] != 0:
                close_episode(state, ep_out, n_ep, w)
                n_ep += 1
        out[O_SLIP, c] = slip
        out[O_ONSET, c] = onset
        out[O_S_RAW, c] = raw if slip else 0
        out[O_S_EDGE, c] = edge if slip else 0
        out[O_S_CORNER, c] = corner if slip else 0
        k += 1
    state[F_SLIP] = s
    state[F_N_EP] = n_ep
    # drop the closed windows' bins: only the columns up to the newest event can be non-zero
    if k > 0:
        used = 0 if last_t == F_NONE else (last_t - origin) // w - first + 1
        for r in range(N_ROWS):
            for cc in range(k, used):
                bins[r, cc - k] = bins[r, cc]
            for cc in range(max(0, used - k), used):
                bins[r, cc] = 0
        state[F_FIRST] = first + k
    return status, 0, k


@njit(cache=True, nogil=True)
def close_episode(state, ep_out, row, window_us):  # pragma: no cover - compiled
    """Write the running episode of a :func:`fused_windows` state to ``ep_out[row]`` and end it."""
    ep_out[row, E_START] = state[F_EP_START]
    ep_out[row, E_END] = state[F_EP_LAST] + window_us
    ep_out[row, E_INC_RAW] = state[F_EP_INC_RAW]
    ep_out[row, E_INC_EDGE] = state[F_EP_INC_EDGE]
    ep_out[row, E_INC_CORNER] = state[F_EP_INC_CORNER]
    ep_out[row, E_PEAK_RAW] = state[F_EP_PEAK_RAW]
    ep_out[row, E_PEAK_EDGE] = state[F_EP_PEAK_EDGE]
    ep_out[row, E_PEAK_CORNER] = state[F_EP_PEAK_CORNER]
    ep_out[row, E_TOT_RAW] = state[F_EP_TOT_RAW]
    ep_out[row, E_TOT_EDGE] = state[F_EP_TOT_EDGE]
    ep_out[row, E_TOT_CORNER] = state[F_EP_TOT_CORNER]
    ep_out[row, E_N] = state[F_EP_N]
    state[F_EP_OPEN] = 0
