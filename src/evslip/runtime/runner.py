"""Run a source through a pipeline to the end: the loop behind ``evslip run``.

:func:`run` feeds every packet of a source to a :class:`~evslip.runtime.pipeline.Pipeline`,
calls ``progress`` about ten times a second, and always ends cleanly: at the end of the source
(status ``complete``), on Ctrl-C (``KeyboardInterrupt``: status ``interrupted``, the windows
processed so far are in the log), or on an error (status ``failed``, then the error is raised
again). In every case the pipeline is closed, which flushes and closes the run log and the sink,
and the source is closed.

:class:`LiveSession` is the transport-agnostic core of the ROS node (and of any other push
transport, e.g. a ROS 2 adapter): producers push events from their threads, a worker thread runs
the pipeline, callbacks publish the per-window results and commands, and triggers are plain
method calls.
"""

from __future__ import annotations

import gc
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from evslip.runtime.pipeline import Pipeline, StepResult
from evslip.runtime.sources import QueueSource


def realtime_gc() -> None:
    """Keep the garbage collector out of the loop's way.

    A full collection walks every object of the process (numba, h5py, the simulator...: tens of
    milliseconds here), which would land in the middle of some window. ``gc.freeze()`` moves the
    objects that exist now (the imports, the warmed-up pipeline) out of the collector's sight, so
    the collections during the run only see what the run allocates.
    """
    gc.collect()
    gc.freeze()


@dataclass(frozen=True)
class RunReport:
    """How a run ended, and the pipeline's summary (see :meth:`Pipeline.summary`)."""

    status: str
    summary: dict[str, Any]
    wall_s: float


def run(source: Any, pipeline: Pipeline, *,
        progress: Callable[[Pipeline, StepResult], None] | None = None,
        progress_every_s: float = 0.1, max_windows: int | None = None) -> RunReport:
    """Feed ``source`` to ``pipeline`` until the source ends (see the module docstring).

    Parameters
    ----------
    source:
        Iterable of :class:`~evslip.runtime.sources.Packet` (with an optional ``close``).
    pipeline:
        The pipeline; its clock is taken from the source's ``clock`` when it has none.
    progress:
        Called as ``progress(pipeline, last_step)`` at most every ``progress_every_s`` and once
        at the end.
    max_windows:
        Stop (status ``complete``) after this many windows.
    """
    status = "failed"
    start = time.perf_counter()
    last_progress = 0.0
    step = None
    try:
        # inside the try: a Ctrl-C during the warm-up (seconds on a cold JIT cache) also
        # closes the log, the sink and the source
        pipeline.warmup()
        realtime_gc()
        start = time.perf_counter()
        for packet in source:
            if pipeline.clock is None and getattr(source, "clock", None) is not None:
                pipeline.clock = source.clock
            step = pipeline.feed(packet.events, until_us=packet.until_us, wrench=packet.wrench)
            now = time.perf_counter()
            if progress is not None and now - last_progress >= progress_every_s:
                progress(pipeline, step)
                last_progress = now
            if max_windows is not None and pipeline.n_windows >= max_windows:
                break
        step = pipeline.finish()
        status = "complete"
    except KeyboardInterrupt:
        status = "interrupted"
    finally:
        summary = pipeline.close(status)
        close = getattr(source, "close", None)
        if close is not None:
            close()
    if progress is not None and step is not None:
        progress(pipeline, step)
    return RunReport(status, summary, time.perf_counter() - start)


def _worth_telling(step: StepResult) -> bool:
    return bool(len(step) or step.commands or step.stage_changes or step.episodes
                or step.thresholds)


class LiveSession:
    """A pipeline run by a worker thread on pushed events (the core of the ROS node).

    Parameters
    ----------
    pipeline:
        The pipeline (its sink receives the commands).
    source:
        The :class:`~evslip.runtime.sources.QueueSource` producers push into (its stall timeout
        keeps windows closing when the stream stops).
    on_step:
        Called from the worker thread with every :class:`StepResult` that completed windows or
        holds a command, a stage change, an ended episode or new thresholds (a transition can
        be applied by a call that closes no window). An exception it raises is counted
        (:attr:`callback_errors`) and does not stop the loop.
    on_error:
        Called with an exception that stopped the worker (the session is then stopped).
    """

    def __init__(self, pipeline: Pipeline, source: QueueSource, *,
                 on_step: Callable[[StepResult], None] | None = None,
                 on_error: Callable[[BaseException], None] | None = None) -> None:
        self.pipeline = pipeline
        self.source = source
        self.on_step = on_step
        self.on_error = on_error
        self.lock = threading.Lock()
        self.error: BaseException | None = None
        #: Exceptions raised by ``on_step`` (the loop goes on): their count and the first one.
        self.callback_errors = 0
        self.callback_error: Exception | None = None
        self.status = "running"
        self._thread = threading.Thread(target=self._work, name="evslip-pipeline", daemon=True)

    def start(self) -> LiveSession:
        self._thread.start()
        return self

    def _work(self) -> None:
        try:
            for packet in self.source:
                with self.lock:
                    if self.pipeline.finished:
                        break
                    step = self.pipeline.feed(packet.events, until_us=packet.until_us,
                                              wrench=packet.wrench)
                if self.on_step is not None and _worth_telling(step):
                    self._tell(step)
        except BaseException as exc:  # report, then stop: the node must not die silently
            self.error = exc
            self.status = "failed"
            if self.on_error is not None:
                self.on_error(exc)

    def _tell(self, step: StepResult) -> None:
        # A failing callback (a publisher at shutdown, a bug in it) must not stop slip control:
        # it is counted and the first one kept, and the loop goes on.
        try:
            self.on_step(step)
        except Exception as exc:
            self.callback_errors += 1
            if self.callback_error is None:
                self.callback_error = exc

    def trigger(self, stage: str) -> int | None:
        """Thread-safe :meth:`Pipeline.trigger` (raises ConfigError when refused)."""
        with self.lock:
            return self.pipeline.trigger(stage)

    def recalibrate(self, duration_us: int | None = None) -> int | None:
        with self.lock:
            return self.pipeline.recalibrate(duration_us)

    def stop(self, *, timeout_s: float = 5.0) -> dict[str, Any]:
        """End the stream, finish the task, close the log and the sink; returns the summary."""
        self.source.close()
        if self._thread.is_alive():
            self._thread.join(timeout_s)
        with self.lock:
            if not self.pipeline.finished and not self.pipeline.closed:
                step = self.pipeline.finish()
                if self.on_step is not None and _worth_telling(step):
                    self._tell(step)
            if self.status == "running":
                self.status = "complete"
            return self.pipeline.close(self.status)
