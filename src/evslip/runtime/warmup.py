"""Warm-up of the online loop: load (or compile) every numba kernel it calls before the first
real window, on throwaway copies, so the stream's first windows do not pay for it (seconds on
a cold JIT cache, milliseconds from the on-disk cache)."""

from __future__ import annotations

import time
from typing import Any

import numpy as np

from evslip.core import EVENT_DTYPE, SensorGeometry
from evslip.detection.calibration import Thresholds
from evslip.detection.fused import JUDGE, SAMPLE, FusedWindowDetector
from evslip.runtime import _kernels as K
from evslip.runtime.latency import LatencyRecorder
from evslip.runtime.stages import TaskScript

_MIN = np.iinfo(np.int64).min


def warm_up_loop(task: TaskScript, geometry: SensorGeometry, features: Any, controller: Any,
                 latency: LatencyRecorder) -> float:
    """Run the loop's kernels once on 64 random events: the gate's checks (also on a strided
    and a read-only chunk, which numba compiles apart), a spare copy of the feature detector
    (its worker thread, if any, is started for the real one), a spare fused window detector,
    the latency recorder (cleared after) and the controller (an error is ignored here: it is
    reported when the controller is really used). Returns the seconds it took."""
    start = time.perf_counter()
    rng = np.random.default_rng(0)
    n = 64
    ev = np.zeros(n, dtype=EVENT_DTYPE)
    ev["t"] = np.sort(rng.integers(0, 4 * task.window_us, n))
    ev["x"] = rng.integers(0, geometry.width, n)
    ev["y"] = rng.integers(0, geometry.height, n)
    ev["p"] = rng.integers(0, 2, n)
    read_only = ev.copy()
    read_only.flags.writeable = False  # (e.g. np.frombuffer chunks: compiled apart)
    for chunk in (ev, ev[::2], read_only):
        K.check_chunk(chunk, _MIN, geometry.width, geometry.height)
    K.accept_mask(ev["t"], ev["x"], ev["y"], ev["p"], _MIN, geometry.width, geometry.height,
                  np.empty(n, dtype=np.bool_))
    labels = None
    if features is not None:
        spare_of = getattr(features, "spare", None)
        spare = spare_of() if spare_of is not None else type(features)(features.config, geometry)
        getattr(spare, "start", lambda: None)()  # (a worker thread, if it has one)
        labels = spare.process(ev)[0]
        spare.process(ev[-1:])  # a small chunk too (may take another path)
        getattr(spare, "close", lambda: None)()
        getattr(features, "start", lambda: None)()  # a worker thread, if it has one
    from evslip.detection.fused import warm_up

    warm_up()
    spare = FusedWindowDetector(task.approach, task.window_us, 0)
    spare.set_thresholds(Thresholds(1, 1, 1))
    spare.push(ev["t"], labels, ev["p"], bound_us=task.window_us, action=SAMPLE)
    spare.close(horizon_us=8 * task.window_us, action=JUDGE)
    latency.record_window(0.0, float("nan"))
    latency.clear()
    try:
        controller.decide(1.0, 1.0)
    except Exception:  # a faulty controller is reported when it is really used
        pass
    return time.perf_counter() - start
