"""Plain-Python twin of the fused kernel (tests only): every event and window, one at a time."""

from __future__ import annotations

INF = 2**63 - 1


class Refused(ValueError):
    """A push the kernel refuses: ``kind`` is ``"gap"`` or ``"range"``, ``index`` the event
    (-1: the horizon)."""

    def __init__(self, kind, index):
        super().__init__(f"{kind} at {index}")
        self.kind, self.index = kind, index


class NaiveFused:
    """Same contract as :class:`evslip.detection.fused.FusedWindowDetector` (tiling windows)."""

    def __init__(self, approach, window_us, origin_us=None, on=(0, 0, 0), off=(0, 0, 0),
                 max_gap_windows=2**21):
        self.approach, self.w, self.origin = approach, window_us, origin_us
        self.max_gap = max_gap_windows * window_us
        self.on, self.off = on, off
        self.events = []           # every event pushed: (t, label, p)
        self.next = 0              # index of the next window to close
        self.horizon = None
        self.slip = False
        self.maxima, self.n_sampled = [0, 0, 0], 0
        self.episode = None        # the running one, as a dict
        self.ended = []

    def check(self, t, horizon=None):
        """Raise :class:`Refused` for a silence longer than the limit (from the newest time
        known: the first open window, the newest event or horizon) or a window past int64."""
        origin = self.origin
        if origin is None:
            origin = int(t[0]) if len(t) else horizon
        if origin is None:
            return
        front = origin + self.next * self.w
        if self.horizon is not None:
            front = max(front, self.horizon)
        for i, ti in enumerate(int(v) for v in t):
            if ti - front > self.max_gap:
                raise Refused("gap", i)
            if ti - origin > INF or (ti - origin) // self.w * self.w + origin + self.w > INF:
                raise Refused("range", i)
            front = max(front, ti)
        if horizon is not None and horizon - front > self.max_gap:
            raise Refused("gap", -1)

    def push(self, t, labels, p, horizon=None, bound=INF, action="count"):
        self.check(t, horizon)
        for i in range(len(t)):
            self.events.append((int(t[i]), 0 if labels is None else int(labels[i]), int(p[i])))
        if len(t):
            if self.origin is None:
                self.origin = int(t[0])
            self.horizon = max(int(t[-1]), self.horizon if self.horizon is not None else int(t[-1]))
        if horizon is not None:
            if self.origin is None:
                self.origin = horizon
            self.horizon = horizon if self.horizon is None else max(self.horizon, horizon)
        closed, self.ended = [], []
        if self.origin is None or self.horizon is None:
            return closed, False
        while True:
            ws = self.origin + self.next * self.w
            if ws + self.w > self.horizon:
                return closed, False
            if ws >= bound:
                return closed, True
            inside = [e for e in self.events if ws <= e[0] < ws + self.w]
            self.events = [e for e in self.events if e[0] >= ws + self.w]  # done with them
            raw = len(inside)
            edge = sum(e[1] == 1 for e in inside)
            corner = sum(e[1] == 2 for e in inside)
            on = sum(e[2] == 1 for e in inside)
            row = {"start": ws, "raw": raw, "edge": edge, "corner": corner, "on": on,
                   "off": raw - on, "slip": False, "onset": False}
            if action == "sample" and ws + self.w <= bound:
                self.maxima = [max(a, b) for a, b in zip(self.maxima, (raw, edge, corner), strict=True)]
                self.n_sampled += 1
            elif action == "judge":
                c = {"baseline": (raw,), "edge": (edge,), "corner": (corner,),
                     "feature": (edge, corner)}[self.approach]
                k = {"baseline": (0,), "edge": (1,), "corner": (2,), "feature": (1, 2)}
                ks = k[self.approach]
                turn_on = all(v >= self.on[j] for v, j in zip(c, ks, strict=True))
                turn_off = all(v < self.off[j] for v, j in zip(c, ks, strict=True))
                was = self.slip
                self.slip = True if turn_on else False if turn_off else self.slip
                row["slip"], row["onset"] = self.slip, self.slip and not was
                if self.slip:
                    if self.episode is None:
                        self.episode = {"start": ws, "inc": (raw, edge, corner), "rows": []}
                    self.episode["rows"].append((ws, raw, edge, corner))
                elif self.episode is not None:
                    self.ended.append(self._episode())
                    self.episode = None
            closed.append(row)
            self.next += 1

    def _episode(self):
        rows = self.episode["rows"]
        return (self.episode["start"], rows[-1][0] + self.w, *self.episode["inc"],
                max(r[1] for r in rows), max(r[2] for r in rows), max(r[3] for r in rows),
                sum(r[1] for r in rows), sum(r[2] for r in rows), sum(r[3] for r in rows),
                len(rows))
