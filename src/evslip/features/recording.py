"""A feature detector run over a whole recording, chunk by chunk: the counts of each label and
the speed, with memory one chunk's whatever the recording's length (``evslip features``)."""

from __future__ import annotations

import time
from collections.abc import Callable, Mapping
from typing import Any

import numpy as np

from evslip.features.factory import DETECTORS, make_detector
from evslip.features.labels import LABEL_NAMES, count_labels
from evslip.io import open_events
from evslip.io.atomic import check_interrupt


def label_recording(path: str, *, detector: str, preset: str | None, chunk_size: int,
                    reader_options: Mapping[str, Any] | None = None,
                    on_labels: Callable[[np.ndarray], None] | None = None) -> dict[str, Any]:
    """Run a detector over a recording chunk by chunk; a summary dict.

    Only the counts are kept: each chunk's labels go to ``on_labels`` (e.g.
    :meth:`evslip.io.labels.LabelsFile.append`) and are let go, so memory is one chunk's
    whatever the recording's length. A Ctrl-C inside
    :func:`~evslip.io.atomic.deferred_interrupts` is taken between chunks. ``reader_options``
    go to :func:`evslip.io.open_events` (``topic``, ``columns``, ``geometry``,
    ``on_unsorted``...); with ``on_unsorted="drop"`` the labels are those of the events kept
    and the summary counts the dropped ones in ``dropped``.
    """
    options = dict(reader_options or {})
    on_unsorted = options.get("on_unsorted", "error")
    counts = dict.fromkeys(LABEL_NAMES, 0)
    n = 0
    with open_events(path, chunk_size=chunk_size, **options) as stream:
        det = make_detector(detector, preset=preset, geometry=stream.geometry)
        busy = 0.0
        t0 = t1 = None
        for chunk in stream:
            check_interrupt()
            if chunk.shape[0] == 0:
                continue
            start = time.perf_counter()
            labels, _ = det.process(chunk)
            busy += time.perf_counter() - start
            for name, k in count_labels(labels).items():
                counts[name] += k
            n += int(labels.shape[0])
            if on_labels is not None:
                on_labels(labels)
            t0 = int(chunk["t"][0]) if t0 is None else t0
            t1 = int(chunk["t"][-1])
        # (a reader that drops unsorted events counts them; None: it does not say)
        dropped = getattr(stream, "dropped", None) if on_unsorted == "drop" else None
    duration_us = 0 if t0 is None else t1 - t0
    summary: dict[str, Any] = {
        "events": n,
        **counts,
        "detector": detector,
        "preset": preset if preset is not None else DETECTORS[detector][2],
        "duration_us": duration_us,
        "processing_s": busy,
        "events_per_s": n / busy if busy > 0 else None,
        "ns_per_event": busy * 1e9 / n if n else None,
        "realtime_factor": (duration_us * 1e-6) / busy if busy > 0 and duration_us > 0 else None,
    }
    if on_unsorted == "drop":
        summary["dropped"] = dropped
    return summary
