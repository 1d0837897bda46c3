"""Plain-Python twin of ``evslip.sim._dvs_kernels`` (and the readout of ``dvs.py``).

Slow and literal: every pixel is visited at every frame, one at a time, with the same
update rule and the same random draws as the kernel, but without the row skipping, the
two-pass scan or the growing buffers. Used only by tests, on small sensors.
"""

from __future__ import annotations

import math

import numpy as np

from evslip.core.dtype import EVENT_DTYPE

MASK = (1 << 64) - 1


class PixelRng:
    """SplitMix64, one stream per pixel (Python integers)."""

    def __init__(self, seeds: np.ndarray) -> None:
        self.state = [int(s) for s in seeds]

    def u64(self, i: int) -> int:
        z = (self.state[i] + 0x9E3779B97F4A7C15) & MASK
        self.state[i] = z
        z = ((z ^ (z >> 30)) * 0xBF58476D1CE4E5B9) & MASK
        z = ((z ^ (z >> 27)) * 0x94D049BB133111EB) & MASK
        return z ^ (z >> 31)

    def uniform(self, i: int) -> float:
        return (float(self.u64(i) >> 11) + 0.5) * (1.0 / 9007199254740992.0)

    def normal(self, i: int) -> float:
        u1 = self.uniform(i)
        u2 = self.uniform(i)
        return math.sqrt(-2.0 * math.log(u1)) * math.cos(2.0 * math.pi * u2)

    def exponential(self, i: int) -> float:
        return -math.log(self.uniform(i))


def lin_log(v: float, knee: float) -> float:
    return math.log(v) if v >= knee else math.log(knee) + (v - knee) / knee


def inv_lin_log(y: float, knee: float) -> float:
    return math.exp(y) if y >= math.log(knee) else knee * (1.0 + y - math.log(knee))


def intensity01(v: float, knee: float, white: float) -> float:
    return min((v + knee) / (white + knee), 1.0)


class NaivePixel:
    def __init__(self, th_on, th_off, leak0, shot_e, hot_next, hot_pol):
        self.th_on, self.th_off, self.leak0 = th_on, th_off, leak0
        self.shot_e, self.shot_l = shot_e, 0.0
        self.hot_next, self.hot_pol = hot_next, hot_pol


class NaiveDvs:
    """Twin of :class:`evslip.sim.dvs.DvsPixelModel`; build it from a *fresh* model."""

    def __init__(self, model) -> None:
        from evslip.sim import _dvs_kernels as k

        p = model.params
        self.p = p
        self.width = model.geometry.width
        self.height = model.geometry.height
        st = model._st_f
        n = self.width * self.height
        self.px = [NaivePixel(st[k.F_TH_ON, i], st[k.F_TH_OFF, i], st[k.F_LEAK0, i],
                              st[k.F_SHOT_E, i], st[k.F_HOT_NEXT, i],
                              int(model._st_i[k.I_HOT_POL, i])) for i in range(n)]
        self.leak_phase = model._leak_phase.copy()
        self.rng = PixelRng(model._rng)
        self.knee = p.knee_lux
        self.t_prev = None
        self.held = []      # (t_report, order, i, p) not yet arrived
        self.queued = []    # (t_out, i, p) served, not yet reported
        self.t_free = -math.inf
        self.order = 0
        self.dropped = 0

    def _init(self, lum, t0):
        for i, px in enumerate(self.px):
            v = float(lum.flat[i])
            x = lin_log(v, self.knee)
            px.x = px.lp = x
            px.inten = intensity01(v, self.knee, self.p.white_lux)
            px.base = x - self.leak_phase[i] * px.th_on
            px.t_base = t0
            px.slope = px.leak0
            px.t_upd = t0
            px.hot_next += t0
            px.refr_end = -math.inf
            px.lo = inv_lin_log(x - self.p.input_tolerance_log, self.knee)
            px.hi = inv_lin_log(x + self.p.input_tolerance_log, self.knee)
            px.dv = 0.0  # the band drifts: lo + dv * t, hi + dv * t
            px.active = False
            px.wake = -math.inf

    def _update(self, i, x_new, in_new, t_from, t1, fired, v=None):
        p, px, rng = self.p, self.px[i], self.rng
        ta = px.t_upd
        dt = t1 - ta
        px_x0 = px.x
        if p.cutoff_hz > 0:
            tau = 1e6 / (2.0 * math.pi * p.cutoff_hz * 0.5 * (px.inten + in_new))
            b = (x_new - px.x) / dt
            lp1 = x_new - b * tau + (px.lp - px.x + b * tau) * math.exp(-dt / tau)
        else:
            lp1 = x_new
        m = (lp1 - px.lp) / dt
        r_on = p.pos_threshold / px.th_on
        r_off = p.neg_threshold / px.th_off
        lam = (0.5 * p.shot_noise_rate_hz * 1e-6
               * (1.0 + (p.shot_noise_bright_factor - 1.0) * in_new) * (r_on + r_off))
        hot_per_us = p.hot_pixel_rate_hz * 1e-6
        lp_at = lambda t: px.lp + m * (t - ta)  # noqa: E731 - the linear interpolation
        tc = ta
        base = px.base - px.slope * (ta - px.t_base)  # memorised level at tc
        slope = px.slope
        while True:
            t_shot = tc + (px.shot_e - px.shot_l) / lam if lam > 0 else math.inf
            t_noise = min(t_shot, px.hot_next)
            seg_end = min(t1, t_noise)
            if px.refr_end > tc:
                stop = min(px.refr_end, seg_end)
                if lam > 0:
                    px.shot_l += lam * (stop - tc)
                tc = stop
                base = lp_at(tc)
                if stop < px.refr_end:
                    if t_noise <= t1:  # suppressed noise event
                        if t_shot <= px.hot_next:
                            px.shot_e = rng.exponential(i)
                            px.shot_l = 0.0
                        else:
                            px.hot_next += rng.exponential(i) / hot_per_us
                        continue
                    break
                continue
            d = lp_at(tc) - base
            rate = m + slope
            if d >= px.th_on:
                t_cross, pol = tc, 1
            elif d <= -px.th_off:
                t_cross, pol = tc, 0
            elif rate > 0:
                t_cross, pol = tc + (px.th_on - d) / rate, 1
            elif rate < 0:
                t_cross, pol = tc + (-px.th_off - d) / rate, 0
            else:
                t_cross, pol = math.inf, 0
            if t_cross <= seg_end:
                if lam > 0:
                    px.shot_l += lam * (t_cross - tc)
                tc = t_cross
                src = 0
            else:
                if lam > 0:
                    px.shot_l += lam * (seg_end - tc)
                base -= slope * (seg_end - tc)
                tc = seg_end
                if t_noise > t1:
                    break
                if t_shot <= px.hot_next:
                    pol = 1 if rng.uniform(i) < r_on / (r_on + r_off) else 0
                    px.shot_e = rng.exponential(i)
                    px.shot_l = 0.0
                    src = 1
                else:
                    pol = px.hot_pol
                    px.hot_next += rng.exponential(i) / hot_per_us
                    src = 2
            t_rep = max(tc, t_from)  # skipped frames: not before this frame interval
            if p.timestamp_jitter_us > 0:
                t_rep += abs(rng.normal(i)) * p.timestamp_jitter_us
            fired.append((t_rep, i, pol, src))
            base = lp_at(tc)
            px.refr_end = tc + p.refractory_period_us
            if p.leak_jitter_fraction > 0 and px.leak0 > 0:
                slope = px.leak0 * max(0.0, 1.0 + p.leak_jitter_fraction * rng.normal(i))
        px.active = abs(lp1 - x_new) > p.settle_tolerance_log
        if not px.active:
            lp1 = x_new
        px.x, px.lp, px.inten = x_new, lp1, in_new
        px.base, px.t_base, px.slope, px.t_upd = base, t1, slope, t1
        tol = p.input_tolerance_log
        # the band follows the line the input is expected to follow: on the log branch the
        # ramp just integrated, extrapolated; a held input (v None) keeps its band
        drift = 0.0
        if v is not None:
            if v >= self.knee * math.exp(tol):
                drift = (x_new - px_x0) / dt if dt > 0 else 0.0
                px.dv = v * drift
                px.lo = v * math.exp(-tol) - px.dv * t1
                px.hi = v * math.exp(tol) - px.dv * t1
            else:
                px.lo = inv_lin_log(x_new - tol, self.knee)
                px.hi = inv_lin_log(x_new + tol, self.knee)
                px.dv = 0.0
        wake = px.hot_next
        if lam > 0:
            wake = min(wake, t1 + (px.shot_e - px.shot_l) / lam)
        if px.refr_end > t1:
            wake = min(wake, px.refr_end)
        elif px.active or drift != 0.0:
            # the photoreceptor stays between lp1 and the band, which moves with the drift
            margin = tol if drift == 0.0 else 1.5 * tol
            hi = max(lp1, x_new + margin) - base
            lo = min(lp1, x_new - margin) - base
            if hi >= px.th_on or lo <= -px.th_off:
                wake = -math.inf
            else:
                if max(drift, 0.0) + slope > 0:
                    wake = min(wake, t1 + (px.th_on - hi) / (max(drift, 0.0) + slope))
                if drift < 0:
                    wake = min(wake, t1 + (lo + px.th_off) / -drift)
                if drift != 0:
                    wake = min(wake, t1 + math.sqrt(tol) / abs(drift))
        elif slope > 0:
            wake = min(wake, t1 + (px.th_on - (lp1 - base)) / slope)
        px.wake = wake

    def process(self, lum, t_us, dirty=None, read_due=False, dirty_runs=None):
        lum = np.asarray(lum, dtype=np.float32)
        if self.t_prev is None:
            self._init(lum, float(t_us))
            self.t_prev = t_us
            return np.empty(0, dtype=EVENT_DTYPE)
        y0, y1, x0, x1 = (0, self.height, 0, self.width) if dirty is None else dirty
        inside = np.zeros((self.height, self.width), dtype=bool)
        if dirty_runs is None:
            inside[max(y0, 0):max(y1, 0), max(x0, 0):max(x1, 0)] = True
        else:
            row_ptr, rx0, rx1 = dirty_runs
            for y in range(self.height):
                for j in range(row_ptr[y], row_ptr[y + 1]):
                    inside[y, rx0[j]:rx1[j]] = True
        fired = []
        for y in range(self.height):
            for x in range(self.width):
                i = y * self.width + x
                px = self.px[i]
                due = px.wake <= t_us
                if inside[y, x]:
                    v = float(lum[y, x])
                    if (due or not v >= px.lo + px.dv * t_us
                            or not v <= px.hi + px.dv * t_us):
                        self._update(i, lin_log(v, self.knee),
                                     intensity01(v, self.knee, self.p.white_lux),
                                     float(self.t_prev), float(t_us), fired, v)
                elif due and read_due:  # due pixels outside the box read the frame
                    v = float(lum[y, x])
                    self._update(i, lin_log(v, self.knee),
                                 intensity01(v, self.knee, self.p.white_lux),
                                 float(self.t_prev), float(t_us), fired, v)
                elif due:
                    self._update(i, px.x, px.inten, float(self.t_prev), float(t_us), fired)
        # readout: arrivals in time order (held ones first on ties), one per period
        for t_rep, i, pol, _src in fired:
            self.held.append((t_rep, self.order, i, pol))
            self.order += 1
        arrived = sorted(e for e in self.held if e[0] <= t_us)
        self.held = [e for e in self.held if e[0] > t_us]
        period = 1e6 / self.p.max_event_rate_eps
        for t_rep, _order, i, pol in arrived:
            start = max(t_rep, self.t_free)
            if start - t_rep > self.p.readout_max_delay_us:
                self.dropped += 1
                continue
            self.queued.append((start, i, pol))
            self.t_free = start + period
        out = [e for e in self.queued if math.ceil(e[0]) <= t_us]
        self.queued = [e for e in self.queued if math.ceil(e[0]) > t_us]
        events = np.empty(len(out), dtype=EVENT_DTYPE)
        for j, (t_out, i, pol) in enumerate(out):
            events[j] = (max(math.ceil(t_out), self.t_prev + 1), i % self.width,
                         i // self.width, pol)
        self.t_prev = t_us
        return events
