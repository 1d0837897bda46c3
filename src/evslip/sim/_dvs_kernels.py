"""Numba kernels of the DVS pixel model (see :mod:`evslip.sim.dvs` for the model).

Plain twin: ``tests/sim/naive_dvs.py`` (same algorithm, same random draws, one pixel at a
time, no skipping).

Randomness: every pixel owns a SplitMix64 stream (``rng[i]``), seeded from the model's
``np.random.Generator``; draws happen only when that pixel needs one, so a pixel's noise does
not depend on what other pixels do or on how often ``process`` is called for a static scene.

Times are float64 microseconds inside the kernel; events are reported as integers by the
caller (after jitter and the readout-bandwidth model).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

SRC_SIGNAL = 0  # threshold crossing of the (leaky) change detector: signal and leak events
SRC_SHOT = 1
SRC_HOT = 2

_GOLDEN = np.uint64(0x9E3779B97F4A7C15)
_M1 = np.uint64(0xBF58476D1CE4E5B9)
_M2 = np.uint64(0x94D049BB133111EB)
_S30 = np.uint64(30)
_S27 = np.uint64(27)
_S31 = np.uint64(31)
_S11 = np.uint64(11)
_INV53 = 1.0 / 9007199254740992.0  # 2**-53


@njit(cache=True)
def next_u64(rng, i):
    """SplitMix64 step of pixel ``i``'s stream (Steele, Lea, Flood 2014)."""
    z = rng[i] + _GOLDEN
    rng[i] = z
    z = (z ^ (z >> _S30)) * _M1
    z = (z ^ (z >> _S27)) * _M2
    return z ^ (z >> _S31)


@njit(cache=True)
def uniform(rng, i):
    """Uniform in the open interval (0, 1)."""
    return (float(next_u64(rng, i) >> _S11) + 0.5) * _INV53


@njit(cache=True)
def normal(rng, i):
    """Standard normal (Box-Muller, one of the pair)."""
    u1 = uniform(rng, i)
    u2 = uniform(rng, i)
    return math.sqrt(-2.0 * math.log(u1)) * math.cos(2.0 * math.pi * u2)


@njit(cache=True)
def exponential(rng, i):
    """Unit-mean exponential."""
    return -math.log(uniform(rng, i))


@njit(cache=True)
def lin_log(lum, knee):
    """Log intensity with a linear segment below ``knee`` (its tangent, so C1 and unit-free)."""
    if lum >= knee:
        return math.log(lum)
    return math.log(knee) + (lum - knee) / knee


@njit(cache=True)
def inv_lin_log(value, knee):
    """Inverse of :func:`lin_log`."""
    lk = math.log(knee)
    if value >= lk:
        return math.exp(value)
    return knee * (1.0 + value - lk)


@njit(cache=True)
def intensity01(lum, knee, white):
    """v2e's normalised intensity ``(I + knee) / (white + knee)``, at most 1."""
    v = (lum + knee) / (white + knee)
    return v if v < 1.0 else 1.0


@njit(cache=True)
def grow_events(out_t, out_i, out_p, out_s, n, need):
    """Copies of the event buffers with room for ``need`` events (the first ``n`` kept)."""
    cap = max(2 * out_t.shape[0], need)
    nt = np.empty(cap, np.float64)
    ni = np.empty(cap, np.int64)
    npol = np.empty(cap, np.int8)
    ns = np.empty(cap, np.int8)
    nt[:n] = out_t[:n]
    ni[:n] = out_i[:n]
    npol[:n] = out_p[:n]
    ns[:n] = out_s[:n]
    return nt, ni, npol, ns


# float state, one row of NF per pixel (pixel-major: an update touches two cache lines)
F_X = 0          # lin-log input at the last update
F_LP = 1         # photoreceptor output at the last update
F_INTEN = 2      # normalised intensity at the last update
F_BASE = 3       # memorised level at time F_T_BASE
F_T_BASE = 4
F_SLOPE = 5      # leak drift of the memorised level (log units / us), current interval
F_LEAK0 = 6      # nominal leak drift of this pixel (mismatch included)
F_TH_ON = 7
F_TH_OFF = 8
F_T_UPD = 9      # time of the last update (us)
F_SHOT_E = 10    # exponential target of the shot-noise hazard
F_SHOT_L = 11    # accumulated shot-noise hazard
F_HOT_NEXT = 12  # next hot-pixel event (inf if not hot)
F_REFR_END = 13  # end of the refractory period
NF = 14
# what the per-frame scan reads, one row per field (field-major: read as streams)
S_LO = 0         # luminance below which the input counts as changed
S_HI = 1         # luminance above which the input counts as changed
S_WAKE = 2       # earliest possible event while the input stays in its band (lower bound)
S_DV = 3         # drift of the band (lux / us): S_LO, S_HI hold its values at t = 0
NS = 4
# int8 state rows
I_ACTIVE = 0     # photoreceptor not yet settled on its input
I_HOT_POL = 1
NI = 2
# parameters
P_KNEE = 0
P_WHITE = 1
P_CUTOFF_HZ = 2
P_TH_NOM_ON = 3
P_TH_NOM_OFF = 4
P_SHOT_PER_US = 5
P_SHOT_BRIGHT = 6
P_HOT_PER_US = 7
P_REFRACTORY_US = 8
P_JITTER_US = 9
P_LEAK_JITTER = 10
P_TOL = 11
P_SETTLE = 12
NP = 13


@njit(cache=True)
def init_pixels(lum, t0, st_f, scan, st_i, par, leak_phase):
    """Start every pixel at rest on the first frame (``leak_phase`` in [0, 1) of ``th_on``)."""
    height, width = lum.shape
    knee = par[P_KNEE]
    white = par[P_WHITE]
    for y in range(height):
        for x in range(width):
            i = y * width + x
            v = float(lum[y, x])
            xv = lin_log(v, knee)
            st_f[i, F_X] = xv
            st_f[i, F_LP] = xv
            st_f[i, F_INTEN] = intensity01(v, knee, white)
            # a leaky pixel is found at a random point of its leak cycle (stationary state)
            st_f[i, F_BASE] = xv - leak_phase[i] * st_f[i, F_TH_ON]
            st_f[i, F_T_BASE] = t0
            st_f[i, F_SLOPE] = st_f[i, F_LEAK0]
            st_f[i, F_T_UPD] = t0
            st_f[i, F_SHOT_L] = 0.0
            st_f[i, F_HOT_NEXT] += t0
            st_f[i, F_REFR_END] = -math.inf
            scan[S_LO, i] = inv_lin_log(xv - par[P_TOL], knee)
            scan[S_HI, i] = inv_lin_log(xv + par[P_TOL], knee)
            st_i[I_ACTIVE, i] = 0
            # every pixel gets one full update at the next frame, which computes its wake time
            scan[S_WAKE, i] = -math.inf
            scan[S_DV, i] = 0.0


@njit(cache=True)
def step_frame(lum, t0, t1, y0, y1, x0, x1, read_due, use_runs, row_ptr, run_x0, run_x1, st_f,
               scan, st_i, rng, par, row_wake, todo, out_t, out_i, out_p, out_s):
    """Advance the whole array from the previous frame time ``t0`` to ``t1`` (new frame ``lum``).

    Only pixels inside ``[y0, y1) x [x0, x1)`` read ``lum`` - with ``use_runs``, only those in
    the runs ``[run_x0[j], run_x1[j])`` of row ``y`` for ``j`` in ``row_ptr[y]:row_ptr[y+1]``
    (sorted, disjoint) -; the others keep their input,
    except, with ``read_due``, those due for an update (``lum`` must then be valid there).
    A pixel is updated when its input left its tolerance band or when an event may be due
    (``wake <= t1``: noise, the end of a refractory period, or its photoreceptor's hull
    reaching a threshold; see :func:`update_listed`). Rows with no pixel due, outside the
    dirty box, are skipped via ``row_wake``.
    ``todo`` (int64, (N,)) is scratch space. A negative count ``-1 - i`` means pixel ``i``
    holds a negative or non-finite luminance; nothing was changed then.
    """
    height, width = lum.shape
    # pass 1: find the pixels to update (a tight loop without calls); the wake bound of a
    # scanned row starts from its pixels that stay untouched
    count = 0
    wake_row = scan[S_WAKE]
    lo_row = scan[S_LO]
    hi_row = scan[S_HI]
    dv_row = scan[S_DV]
    for y in range(height):
        # the row's read segments: the box's columns, or its runs
        if use_runs:
            r0 = row_ptr[y]
            r1 = row_ptr[y + 1]
        else:
            r0 = 0
            r1 = 1 if (y >= y0 and y < y1 and x1 > x0) else 0
        due_row = row_wake[y] <= t1
        if r1 <= r0 and not due_row:
            continue
        base_i = y * width
        # due: something outside the read segments may be due, so scan the whole row and
        # recompute its bound; else only the segments, and the pixels outside keep
        # contributing the old bound
        rw = math.inf if due_row else row_wake[y]
        xo = 0
        for r in range(r0, r1 + 1):
            if r < r1:
                if use_runs:
                    ca = run_x0[r]
                    cb = run_x1[r]
                else:
                    ca = x0
                    cb = x1
            else:
                ca = width  # after the last segment: the rest of the row
                cb = width
            if due_row:
                for x in range(xo, ca):
                    i = base_i + x
                    wake = wake_row[i]
                    if wake <= t1:
                        # negative: input unchanged (held), unless due pixels read the frame
                        todo[count] = i if read_due else -1 - i
                        count += 1
                    elif wake < rw:
                        rw = wake
            for x in range(ca, cb):
                # branch-free: always write the candidate, advance the count if it is due
                i = base_i + x
                v = float(lum[y, x])
                wake = wake_row[i]
                dv = dv_row[i] * t1
                keep = (v >= lo_row[i] + dv) & (v <= hi_row[i] + dv) & (v >= 0.0) & (wake > t1)
                todo[count] = i
                if keep:
                    rw = min(rw, wake)
                else:
                    if not (v >= 0.0 and v < math.inf):
                        # invalid input: report before any state changed
                        return out_t, out_i, out_p, out_s, -1 - i
                    count += 1
            xo = cb
        row_wake[y] = rw
    if read_due:
        for j in range(count):
            i = todo[j]
            v = float(lum[i // width, i % width])
            if not (v >= 0.0 and v < math.inf):
                return out_t, out_i, out_p, out_s, -1 - i
    # pass 2: update them, folding their new wake times into their row's bound. The loop
    # lives in its own function that never rebinds an array, so numba does no reference
    # counting per pixel; it returns early when the event buffers must grow.
    n = 0
    j = 0
    while True:
        j, n, need = update_listed(lum, todo, j, count, t0, t1, st_f, scan, st_i, rng, par,
                                   row_wake, out_t, out_i, out_p, out_s, n)
        if j >= count:
            break
        out_t, out_i, out_p, out_s = grow_events(out_t, out_i, out_p, out_s, n, need + 1024)
    return out_t, out_i, out_p, out_s, n


@njit(cache=True)
def update_listed(lum, todo, j0, count, t_from, t1, st_f, scan, st_i, rng, par, row_wake,
                  out_t, out_i, out_p, out_s, n):
    """Advance the pixels ``todo[j0:count]`` (see :func:`step_frame`) to ``t1``.

    Returns ``(j, n, need)``: ``j == count`` when all are done (``n`` events in the
    buffers); otherwise the buffers, holding ``n`` events, cannot take pixel ``todo[j]``'s
    (its state and noise stream are left untouched; ``need`` is the count it needs).

    For each pixel (the model of :mod:`evslip.sim.dvs`): the input log intensity ramps
    linearly from its last value to ``x_new``; the photoreceptor output is integrated
    exactly for that ramp at the step's end and interpolated linearly inside the step; the
    change detector fires at the interpolated crossing times of ``base +- threshold``, with
    the leak drifting ``base`` down and shot / hot-pixel events drawn as Poisson processes.
    Any event resets the detector to the current photoreceptor value; during the refractory
    period the detector follows the photoreceptor and cannot fire. Events are reported no
    earlier than ``t_from`` (the previous frame time).

    ``st_f`` (float64, (N, NF)), ``scan`` (float64, (NS, N)) and ``st_i`` (int8, (NI, N))
    hold the pixel state, ``par`` (float64) the parameters; see the ``F_*``, ``S_*``,
    ``I_*`` and ``P_*`` indices. The per-pixel
    update is written inline, not as a function: numba reference-counts the arrays passed
    to every call (atomic operations), which cost more than the update itself.
    """
    width = lum.shape[1]
    knee = par[P_KNEE]
    white = par[P_WHITE]
    cap = out_t.shape[0]
    tol = par[P_TOL]
    # above v_log the whole band lies on the logarithmic branch: lo, hi = v exp(-+tol)
    g_lo = math.exp(-tol)
    g_hi = math.exp(tol)
    v_log = knee * g_hi
    horizon = math.sqrt(tol)  # (drift * t)^2 / 2 <= tol / 2
    v = 0.0
    for j in range(j0, count):
        code = todo[j]
        if code >= 0:
            i = code
            v = float(lum[i // width, i % width])
            x_new = lin_log(v, knee)
            in_new = intensity01(v, knee, white)
        else:
            i = -1 - code
            x_new = st_f[i, F_X]
            in_new = st_f[i, F_INTEN]
        ta = st_f[i, F_T_UPD]
        if t1 <= ta:
            continue
        # Events go into the buffers while they have room; the count goes on. On overflow
        # the pixel's state and stream are left as they were (the state is stored at the
        # end), so the caller can grow the buffers and repeat this pixel.
        rng0 = rng[i]
        n0 = n
        x0 = st_f[i, F_X]
        lp0 = st_f[i, F_LP]
        inten0 = st_f[i, F_INTEN]
        th_on = st_f[i, F_TH_ON]
        th_off = st_f[i, F_TH_OFF]
        r_on = par[P_TH_NOM_ON] / th_on
        r_off = par[P_TH_NOM_OFF] / th_off
        slope = st_f[i, F_SLOPE]
        b_c = st_f[i, F_BASE] - slope * (ta - st_f[i, F_T_BASE])
        shot_l = st_f[i, F_SHOT_L]
        refr_end = st_f[i, F_REFR_END]
        cutoff = par[P_CUTOFF_HZ]
        dt = t1 - ta
        if cutoff > 0.0:
            im = 0.5 * (inten0 + in_new)
            tau = 1e6 / (2.0 * math.pi * cutoff * im)
            b = (x_new - x0) / dt
            a = math.exp(-dt / tau)
            lp1 = x_new - b * tau + (lp0 - x0 + b * tau) * a
        else:
            lp1 = x_new
        m = (lp1 - lp0) / dt
        lam = 0.5 * par[P_SHOT_PER_US] * (1.0 + (par[P_SHOT_BRIGHT] - 1.0) * in_new) * (r_on + r_off)
        p_on = r_on / (r_on + r_off)
        refr_us = par[P_REFRACTORY_US]
        jitter_us = par[P_JITTER_US]

        tc = ta
        lp_c = lp0
        shot_e = st_f[i, F_SHOT_E]
        hot_next = st_f[i, F_HOT_NEXT]
        while True:
            t_shot = tc + (shot_e - shot_l) / lam if lam > 0.0 else math.inf
            t_noise = min(t_shot, hot_next)
            seg_end = min(t1, t_noise)
            if refr_end > tc:
                # refractory: the detector is held in reset and follows the photoreceptor
                stop = min(refr_end, seg_end)
                if lam > 0.0:
                    shot_l += lam * (stop - tc)
                tc = stop
                lp_c = lp0 + m * (tc - ta)
                b_c = lp_c
                if stop < refr_end:
                    if t_noise <= t1:
                        # a noise event falls in the refractory period: suppressed
                        if t_shot <= hot_next:
                            shot_e = exponential(rng, i)
                            shot_l = 0.0
                        else:
                            hot_next += exponential(rng, i) / par[P_HOT_PER_US]
                        continue
                    break
                continue
            d = lp_c - b_c
            rate = m + slope
            t_cross = math.inf
            pol = 0
            if d >= th_on:
                t_cross = tc
                pol = 1
            elif d <= -th_off:
                t_cross = tc
                pol = 0
            elif rate > 0.0:
                t_cross = tc + (th_on - d) / rate
                pol = 1
            elif rate < 0.0:
                t_cross = tc + (-th_off - d) / rate
                pol = 0
            if t_cross <= seg_end:
                if lam > 0.0:
                    shot_l += lam * (t_cross - tc)
                tc = t_cross
                lp_c = lp0 + m * (tc - ta)
                src = SRC_SIGNAL
            else:
                if lam > 0.0:
                    shot_l += lam * (seg_end - tc)
                b_c -= slope * (seg_end - tc)
                tc = seg_end
                lp_c = lp0 + m * (tc - ta)
                if t_noise > t1:
                    break
                if t_shot <= hot_next:
                    pol = 1 if uniform(rng, i) < p_on else 0
                    shot_e = exponential(rng, i)
                    shot_l = 0.0
                    src = SRC_SHOT
                else:
                    pol = st_i[I_HOT_POL, i]
                    hot_next += exponential(rng, i) / par[P_HOT_PER_US]
                    src = SRC_HOT
            # an event at tc: report it, reset the detector, start the refractory period.
            # A pixel skipped over earlier frames (input within tolerance) interpolates over
            # them; its event cannot be reported before the current frame interval.
            t_rep = tc if tc > t_from else t_from
            if jitter_us > 0.0:
                t_rep += abs(normal(rng, i)) * jitter_us
            if n < cap:
                out_t[n] = t_rep
                out_i[n] = i
                out_p[n] = pol
                out_s[n] = src
            n += 1
            b_c = lp_c
            refr_end = tc + refr_us
            if par[P_LEAK_JITTER] > 0.0 and st_f[i, F_LEAK0] > 0.0:
                slope = st_f[i, F_LEAK0] * max(0.0, 1.0 + par[P_LEAK_JITTER] * normal(rng, i))

        if n > cap:
            rng[i] = rng0
            return j, n0, n
        # store the state at t1
        if abs(lp1 - x_new) <= par[P_SETTLE]:
            lp1 = x_new
            st_i[I_ACTIVE, i] = 0
        else:
            st_i[I_ACTIVE, i] = 1
        st_f[i, F_X] = x_new
        st_f[i, F_LP] = lp1
        st_f[i, F_INTEN] = in_new
        st_f[i, F_BASE] = b_c
        st_f[i, F_T_BASE] = t1
        st_f[i, F_SLOPE] = slope
        st_f[i, F_T_UPD] = t1
        st_f[i, F_SHOT_E] = shot_e
        st_f[i, F_SHOT_L] = shot_l
        st_f[i, F_HOT_NEXT] = hot_next
        st_f[i, F_REFR_END] = refr_end
        # The tolerance band: the luminances within +-tol (lin-log units) of the line this
        # pixel's input is expected to follow. On the log branch the line extrapolates the
        # ramp just integrated (a steady drift, e.g. a moving light, then needs no update
        # until the pixel nears a threshold); the kernel integrates any skipped stretch as
        # one ramp, which such a drift follows to within the band. A held input (not read)
        # keeps its band; dark inputs (linear branch) get a fixed band.
        drift = 0.0  # ln units per us
        if code >= 0:
            if v >= v_log:
                drift = (x_new - x0) / dt if dt > 0.0 else 0.0
                dv = v * drift
                scan[S_LO, i] = v * g_lo - dv * t1
                scan[S_HI, i] = v * g_hi - dv * t1
                scan[S_DV, i] = dv
            else:
                scan[S_LO, i] = inv_lin_log(x_new - tol, knee)
                scan[S_HI, i] = inv_lin_log(x_new + tol, knee)
                scan[S_DV, i] = 0.0
        # earliest time this pixel can fire while its input stays in its band (a lower
        # bound): a noise event, the end of the refractory period, a threshold crossing.
        # A first-order low-pass never leaves the hull of its start value and its input,
        # so a settling photoreceptor or a drifting input needs no update before the hull
        # can reach a threshold (or the drift's horizon, where the band's straight line in
        # luminance departs from the ramp in log units by tol / 2).
        wake = hot_next
        if lam > 0.0:
            wake = min(wake, t1 + (shot_e - shot_l) / lam)
        if refr_end > t1:
            wake = min(wake, refr_end)
        elif st_i[I_ACTIVE, i] != 0 or drift != 0.0:
            margin = tol if drift == 0.0 else 1.5 * tol
            hi_lp = max(lp1, x_new + margin) - b_c
            lo_lp = min(lp1, x_new - margin) - b_c
            if hi_lp >= th_on or lo_lp <= -th_off:
                wake = -math.inf
            else:
                up = max(drift, 0.0) + slope
                if up > 0.0:
                    wake = min(wake, t1 + (th_on - hi_lp) / up)
                if drift < 0.0:
                    wake = min(wake, t1 + (lo_lp + th_off) / -drift)
                if drift != 0.0:
                    wake = min(wake, t1 + horizon / abs(drift))
        elif slope > 0.0:
            wake = min(wake, t1 + (th_on - (lp1 - b_c)) / slope)
        scan[S_WAKE, i] = wake
        y = i // width
        if wake < row_wake[y]:
            row_wake[y] = wake
    return count, n, n


@njit(cache=True)
def runs_valid(row_ptr, run_x0, run_x1, width):
    """Whether the CSR runs are well formed: ``row_ptr`` non-decreasing from 0 up to at most
    ``len(run_x0)``, every run inside ``[0, width]`` and sorted, disjoint within its row."""
    if row_ptr[0] != 0 or row_ptr[row_ptr.shape[0] - 1] > run_x0.shape[0]:
        return False
    for y in range(row_ptr.shape[0] - 1):
        if row_ptr[y + 1] < row_ptr[y]:
            return False
        prev = 0
        for j in range(row_ptr[y], row_ptr[y + 1]):
            if run_x0[j] < prev or run_x1[j] < run_x0[j] or run_x1[j] > width:
                return False
            prev = run_x1[j]
    return True


@njit(cache=True)
def serve_readout(t_arr, t_free, period_us, max_delay_us, t_out, keep):
    """Serve time-sorted events through a readout of one event per ``period_us``.

    An event leaves at ``max(t, t_free)``; one that would wait longer than ``max_delay_us``
    is dropped (``keep`` False) and does not occupy the readout. Returns the new ``t_free``.
    """
    for k in range(t_arr.shape[0]):
        t = t_arr[k]
        start = t if t > t_free else t_free
        if start - t > max_delay_us:
            keep[k] = False
            t_out[k] = t
            continue
        keep[k] = True
        t_out[k] = start
        t_free = start + period_us
    return t_free
