"""A live, scrubbable view of the slip loop in Rerun (``evslip run --view``, ``evslip view``).

Rerun (``rerun-sdk``, the ``[view]`` extra, MIT / Apache-2.0) records time-indexed streams and
ships its native and web viewers in the wheel (offline, no account). This module logs one
layout of entities (:data:`ENTITIES`, docs/view.md) from four kinds of input:

- the online loop, live: :class:`RerunView` observes a :class:`~evslip.runtime.pipeline.Pipeline`
  (its ``event_tap`` and every :class:`~evslip.runtime.pipeline.StepResult`), see :func:`watch`;
- a recording (:func:`log_detection` of :func:`evslip.detection.pipeline.detect`'s result);
- a run log (:func:`log_runlog`, ``run.h5`` of ``evslip run --log``);
- a simulator output folder (:func:`log_sim_folder`: events, F/T and the truth).

Viewing never slows the control loop more than its hooks cost (docs/view.md): on the loop's
thread :class:`RerunView` writes each chunk's events and labels into a ring of shared memory
(:mod:`evslip.viz.event_ring`) and keeps the range of window columns each step adds; a
:class:`StepResult` needs no copy: its columns are views of the pipeline's window block, which
is written once per window and replaced, not overwritten, when full (``FusedWindowDetector``),
so they stay valid after the call. Every ``flush_s`` the loop's thread hands a batch to the view
process in small steps after a window's result (the window columns, the ring's new ranges); the
Rerun calls run there, batched (``send_columns``, one call per entity per batch). What finds no
room (the ring full, a queue at its bound) is dropped and counted (:attr:`RerunView.dropped`),
never waited for.

Timelines: ``time``, event time in seconds from the view's origin (the first event, or the
task's origin), and ``window``, the window index, on the per-window series.
"""

from __future__ import annotations

import dataclasses
import itertools
import json
import math
import os
import shutil
import socket
import struct
import subprocess
import sys
import threading
import time
from collections import deque
from collections.abc import Callable, Iterable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from evslip.core import SensorGeometry
from evslip.errors import ConfigError, EventFormatError, MissingDependencyError
from evslip.runtime.runlog import WINDOW_DTYPE
from evslip.runtime.stages import Stage
from evslip.viz.event_ring import (
    DEFAULT_RING_EVENTS,
    MAX_POSITION,
    RingReader,
    RingWriter,
    read_segments,
)

APPLICATION_ID = "evslip"

#: Event classes in the event image (a SegmentationImage: one class id per pixel, coloured by
#: the annotation context). The pixel shows the highest class among the span's events there
#: (corner over edge over flat: the rare features stay visible), with the polarity of its
#: latest event of that class. Without labels (the baseline approach) every event is "flat".
EVENT_CLASSES: tuple[tuple[int, str, tuple[int, int, int]], ...] = (
    (0, "no event", (24, 24, 30)),
    (1, "flat OFF", (40, 90, 170)),
    (2, "flat ON", (120, 190, 255)),
    (3, "edge OFF", (200, 140, 0)),
    (4, "edge ON", (255, 215, 0)),
    (5, "corner OFF", (200, 30, 60)),
    (6, "corner ON", (255, 70, 110)),
)
#: Colours of the three counts (and of their thresholds, drawn thinner).
CHANNEL_COLOURS = {"raw": (200, 200, 200), "edge": (255, 215, 0), "corner": (255, 70, 110)}
STAGE_COLOURS = {"IDLE": (90, 90, 90), "SAMPLING": (80, 140, 220), "GRASPING": (150, 110, 220),
                 "MONITORING": (60, 170, 90), "DONE": (70, 70, 70)}
SLIP_COLOUR = (230, 60, 60)
TRUE_SLIP_COLOUR = (255, 150, 50)
CHANNELS = ("raw", "edge", "corner")

#: The entity paths and what each holds (docs/view.md; the tests read them back).
ENTITIES: dict[str, str] = {
    "events": "event image per span: SegmentationImage of EVENT_CLASSES",
    "events/marker": "the marker's outline, where known (simulation truth): LineStrips2D",
    **{f"counts/{c}/count": f"{c} events per window" for c in CHANNELS},
    **{f"counts/{c}/on": f"{c} threshold Th (1 + S_bias): slip turns on at or above it"
       for c in CHANNELS},
    **{f"counts/{c}/off": f"{c} noise threshold Th (after the floor): slip turns off below it"
       for c in CHANNELS},
    "state/stage": "task stage (StateChange at every change)",
    "state/slip": "detected slip episodes (StateChange 'slip' / reset)",
    "state/true_slip": "true slip (simulation truth)",
    "force/commanded": "grip force in force after each window (% of the gripper's maximum)",
    "force/commands": "grip commands sent (points, %)",
    "force/actual": "actual grip force (simulation truth, %)",
    "ft/fx": "F/T force x (N)", "ft/fy": "F/T force y (N)", "ft/fz": "F/T force z (N)",
    "torque/tx": "F/T torque x (N m)", "torque/ty": "F/T torque y (N m)",
    "torque/tz": "F/T torque z (N m)",
    "truth/displacement_mm": "true slip displacement of the marker since the start (mm)",
    "latency/processing_us": "processing time per window (us)",
    "latency/latency_us": "window end to result latency (us; real-time sources only)",
    "view/dropped": "queue items the live view dropped so far (frames, windows, F/T)",
}


def _rr():
    try:
        import rerun as rr
    except ImportError as exc:  # the optional extra
        raise MissingDependencyError("the Rerun view", "view", "rerun-sdk") from exc
    return rr


# -- the layout ----------------------------------------------------------------------------------
def blueprint(*, truth: bool = False, ft: bool = True, latency: bool = True,
              window_s: tuple[float, float] | None = (2.0, 1.0)) -> Any:
    """The panels, set from code so the story reads on first open.

    Left: the event image (with the marker) above the stage / slip lanes (the whole run, so
    the episodes show at a glance). Right: the three counts against their thresholds, one panel
    each (each keeps its own scale), then the grip force (with the truth's actual force and
    slip displacement) and, in tabs, the F/T and the loop latency. The time series show
    ``window_s`` = (before, after) seconds around the time cursor (the newest data while the
    loop runs; ``None``: the whole run), wide enough for a slip episode and the grip's answer,
    narrow enough to resolve 0.5 ms windows. The time panel is collapsed to its scrub bar, on
    the ``time`` timeline (event seconds)."""
    _rr()
    import rerun.blueprint as rrb

    ranges = None
    if window_s is not None:
        before, after = window_s
        ranges = rrb.VisibleTimeRange("time",
                                      start=rrb.TimeRangeBoundary.cursor_relative(seconds=-before),
                                      end=rrb.TimeRangeBoundary.cursor_relative(seconds=after))
    legend = rrb.PlotLegend(corner="LeftTop")
    counts = [rrb.TimeSeriesView(origin=f"counts/{c}", name=f"{c} events per window vs "
                                 "thresholds", plot_legend=legend, time_ranges=ranges)
              for c in CHANNELS]
    force_contents = ["/force/**"] + (["/truth/**"] if truth else [])
    lower = [rrb.TimeSeriesView(contents=force_contents, name="grip force (%)"
                                + (", true slip (mm)" if truth else ""),
                                plot_legend=legend, time_ranges=ranges)]
    if ft:
        lower.append(rrb.TimeSeriesView(origin="ft", name="F/T force (N)", plot_legend=legend,
                                        time_ranges=ranges))
        lower.append(rrb.TimeSeriesView(origin="torque", name="F/T torque (N m)",
                                        plot_legend=legend, time_ranges=ranges))
    if latency:
        lower.append(rrb.TimeSeriesView(origin="latency", name="loop latency (us)",
                                        plot_legend=legend, time_ranges=ranges))
    right = rrb.Vertical(*counts, rrb.Tabs(*lower, name="force / F/T / torque / latency"),
                         row_shares=[1, 1, 1, 1.4])
    left = rrb.Vertical(
        rrb.Spatial2DView(origin="events", name="events: corner red, edge yellow, flat blue "
                          "(bright ON, dark OFF)",
                          background=EVENT_CLASSES[0][2]),
        rrb.StateTimelineView(origin="state", name="stage and slip (whole run)"),
        row_shares=[2.6, 1])
    return rrb.Blueprint(rrb.Horizontal(left, right, column_shares=[1, 1.25]),
                         rrb.TimePanel(timeline="time", state="collapsed"),
                         collapse_panels=True)


# -- where the data goes ---------------------------------------------------------------------------
def free_port() -> int:
    """A TCP port free on 127.0.0.1 now (for the web viewer and its gRPC proxy)."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


class WebViewer:
    """``rerun --serve-web`` bound to 127.0.0.1 only (the CLI's default binds every interface):
    the web viewer over HTTP on ``web_port`` and the gRPC proxy the SDK logs to on
    ``grpc_port``. Stop it with :meth:`stop` (or use it as a context manager)."""

    def __init__(self, *, web_port: int | None = None, grpc_port: int | None = None,
                 memory_limit: str = "25%") -> None:
        _rr()
        exe = rerun_executable()
        self.web_port = int(web_port) if web_port else free_port()
        self.grpc_port = int(grpc_port) if grpc_port else free_port()
        # memory_limit: the proxy keeps the data for late viewers; a bound keeps a long run
        # from eating the machine (the oldest data goes first). A session of its own: stop()
        # ends the whole group (the 'rerun' script runs the viewer binary as its child).
        self.process = subprocess.Popen(
            [exe, "--serve-web", "--bind", "127.0.0.1", "--port", str(self.grpc_port),
             "--web-viewer-port", str(self.web_port), "--server-memory-limit", memory_limit],
            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, stdin=subprocess.DEVNULL,
            start_new_session=True,
            preexec_fn=_die_with_parent if sys.platform.startswith("linux") else None)

    @property
    def grpc_url(self) -> str:
        return f"rerun+http://127.0.0.1:{self.grpc_port}/proxy"

    @property
    def url(self) -> str:
        from urllib.parse import quote

        return f"http://127.0.0.1:{self.web_port}/?url={quote(self.grpc_url, safe='')}"

    def wait_ready(self, timeout_s: float = 20.0) -> None:
        """Wait until both ports accept connections (:class:`ConfigError` if it exits)."""
        deadline = time.monotonic() + timeout_s
        pending = {self.web_port, self.grpc_port}
        while pending:
            if self.process.poll() is not None:
                raise ConfigError(f"the Rerun web viewer exited with code {self.process.returncode}"
                                  f" (ports {self.web_port}, {self.grpc_port} taken?)")
            for port in list(pending):
                with socket.socket() as s:
                    s.settimeout(0.2)
                    if s.connect_ex(("127.0.0.1", port)) == 0:
                        pending.discard(port)
            if pending and time.monotonic() > deadline:
                raise ConfigError(f"the Rerun web viewer did not open port(s) {sorted(pending)} "
                                  f"within {timeout_s:g} s")
            if pending:
                time.sleep(0.1)

    def stop(self) -> None:
        """End the server (its process group), idempotent."""
        if self.process.poll() is None:
            import signal

            try:
                os.killpg(self.process.pid, signal.SIGTERM)
                self.process.wait(5)
            except subprocess.TimeoutExpired:
                os.killpg(self.process.pid, signal.SIGKILL)
                self.process.wait()
            except ProcessLookupError:
                pass

    def __enter__(self) -> WebViewer:
        return self

    def __exit__(self, *exc) -> None:
        self.stop()


def _die_with_parent() -> None:
    """(In the server's child process, Linux) SIGTERM it when evslip dies, however it dies:
    a server left behind would hold its ports and the data. The signal comes when the
    *thread* that started the server ends: start it from one that lives as long as it should
    (the main thread; a ROS node's :class:`evslip.ros.common.NodeView` does)."""
    import ctypes
    import signal

    ctypes.CDLL(None, use_errno=True).prctl(1, signal.SIGTERM)  # PR_SET_PDEATHSIG


def rerun_executable() -> str:
    """The viewer binary of the installed rerun-sdk (``rerun_cli/rerun``), else the ``rerun``
    command beside this Python or on PATH."""
    try:
        import rerun_cli

        exe = os.path.join(os.path.dirname(rerun_cli.__file__), "rerun")
        if os.path.isfile(exe) and os.access(exe, os.X_OK):
            return exe
    except ImportError:
        pass
    exe = shutil.which("rerun", path=os.path.dirname(sys.executable)) or shutil.which("rerun")
    if exe is None:
        raise MissingDependencyError("the Rerun viewer (the 'rerun' command)", "view",
                                     "rerun-sdk")
    return exe


def _has_display() -> bool:
    if sys.platform.startswith("linux"):
        return bool(os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY"))
    return True


def open_recording(*, save: str | os.PathLike[str] | None = None,
                   web: WebViewer | str | None = None,
                   spawn: bool = False, name: str = "evslip", truth: bool = False,
                   ft: bool = True, latency: bool = True) -> Any:
    """A Rerun recording stream that writes to ``save`` (an .rrd file), a :class:`WebViewer`
    (or its gRPC URL), and / or a native viewer it spawns (``spawn``: needs a display), with
    the blueprint.

    At least one destination is needed (:class:`ConfigError`)."""
    rr = _rr()
    if save is None and web is None and not spawn:
        raise ConfigError("the view needs somewhere to go: a file (--save / --view-save), the "
                          "web viewer (--web) or the native viewer")
    if spawn and not _has_display():
        raise ConfigError("no display for the native Rerun viewer ($DISPLAY is unset): use the "
                          "web viewer (--web / --view-web) or write a file (--save out.rrd) and "
                          "open it elsewhere with 'rerun out.rrd'")
    rec = rr.RecordingStream(APPLICATION_ID, recording_id=None)
    bp = blueprint(truth=truth, ft=ft, latency=latency)
    sinks = []
    if save is not None:
        sinks.append(rr.FileSink(os.fspath(save)))
    if web is not None:
        sinks.append(rr.GrpcSink(web if isinstance(web, str) else web.grpc_url))
    if spawn:
        port = free_port()  # (its own port: another viewer may hold Rerun's default 9876)
        rr.spawn(port=port, connect=False, hide_welcome_screen=True)
        sinks.append(rr.GrpcSink(f"rerun+http://127.0.0.1:{port}/proxy"))
    rec.set_sinks(*sinks, default_blueprint=bp)
    rec.send_recording_name(name)
    rec.send_blueprint(bp)
    return rec


# -- the event image -----------------------------------------------------------------------------
class EventImager:
    """Accumulates events into one class image per ``span_us`` of event time.

    :meth:`push` takes a time-sorted chunk (any length, any number of spans) and returns the
    images of the spans it completed, as ``(span_end_us, image)``; :meth:`flush` the last,
    incomplete one. ``image`` is (height, width) uint8 of :data:`EVENT_CLASSES` ids.
    """

    def __init__(self, geometry: SensorGeometry, span_us: int, origin_us: int) -> None:
        if span_us <= 0:
            raise ConfigError(f"the image span must be positive, got {span_us} us")
        self.shape = (geometry.height, geometry.width)
        self.span_us = int(span_us)
        self.origin_us = int(origin_us)
        self._index: int | None = None  # span being filled
        self._image = np.zeros(self.shape, dtype=np.uint8)

    def _paint(self, x: np.ndarray, y: np.ndarray, p: np.ndarray, lab: np.ndarray | None) -> None:
        img = self._image
        if lab is None:  # no labels: every event is flat
            img[y, x] = 1 + p
            return
        for cls in (0, 1, 2):  # higher classes last: they win
            sel = lab == cls
            if not sel.any():
                continue
            ys, xs = y[sel], x[sel]
            keep = img[ys, xs] <= 2 * cls + 2  # not above this class already
            img[ys[keep], xs[keep]] = 2 * cls + 1 + p[sel][keep]

    def push(self, t: np.ndarray, x: np.ndarray, y: np.ndarray, p: np.ndarray,
             lab: np.ndarray | None) -> list[tuple[int, np.ndarray]]:
        done: list[tuple[int, np.ndarray]] = []
        if t.size == 0:
            return done
        span = (t - self.origin_us) // self.span_us
        first, last = int(span[0]), int(span[-1])
        if self._index is None:
            self._index = first
        cuts = np.searchsorted(span, np.arange(max(first, self._index) + 1, last + 1))
        bounds = [0, *cuts.tolist(), t.size]
        xs, ys = x.astype(np.intp), y.astype(np.intp)
        ps = p.astype(np.uint8)
        for a, b in zip(bounds[:-1], bounds[1:], strict=True):
            if b <= a:
                continue
            k = int(span[a])
            if k > self._index:
                done.append(self._emit())
                self._index = k
            self._paint(xs[a:b], ys[a:b], ps[a:b], None if lab is None else lab[a:b])
        return done

    def _emit(self) -> tuple[int, np.ndarray]:
        end = self.origin_us + (self._index + 1) * self.span_us
        image, self._image = self._image, np.zeros(self.shape, dtype=np.uint8)
        return end, image

    def flush(self) -> list[tuple[int, np.ndarray]]:
        if self._index is None:
            return []
        out = [self._emit()]
        self._index = None
        return out


# -- the logger ----------------------------------------------------------------------------------
@dataclass(frozen=True)
class ThresholdRow:
    """Thresholds in force for the windows starting at or after ``t_us``."""

    t_us: int
    raw: float
    edge: float
    corner: float
    sbias: float
    floor: float

    def on(self, channel: str) -> float:
        return max(getattr(self, channel), self.floor) * (1.0 + self.sbias)

    def off(self, channel: str) -> float:
        return max(getattr(self, channel), self.floor)


def _marker_outline(x_mm: float, y_mm: float, theta: float, size_mm: float,
                    camera: Any) -> np.ndarray:
    half = size_mm / 2.0
    corners = np.array([[-half, -half], [half, -half], [half, half], [-half, half],
                        [-half, -half]])
    c, s = math.cos(theta), math.sin(theta)
    rot = corners @ np.array([[c, s], [-s, c]])
    u, v = camera.project(x_mm + rot[:, 0], y_mm + rot[:, 1])
    return np.column_stack([u, v])


class _Logger:
    """Turns evslip's arrays into Rerun calls (on whichever thread calls it)."""

    def __init__(self, rec: Any, geometry: SensorGeometry, *, window_us: int, span_us: int,
                 origin_us: int | None, gripper: Any = None, camera: Any = None,
                 marker_size_mm: float | None = None) -> None:
        self.rr = _rr()
        self.rec = rec
        self.geometry = geometry
        self.window_us = int(window_us)
        self.span_us = int(span_us)
        self.origin_us = origin_us
        self.imager: EventImager | None = None
        self.thresholds: list[ThresholdRow] = []
        self.gripper = gripper
        self.camera = camera
        self.marker_size_mm = marker_size_mm
        self._stage: int | None = None
        self._slip: bool | None = None
        self._true_slip: bool | None = None
        self._truth_pose: np.ndarray | None = None  # (t, x_mm, y_mm, theta) of the last rows
        self._xy0: tuple[float, float] | None = None
        self._t_latest = 0
        #: Called between Rerun calls (the threaded view yields the interpreter there).
        self.pause = _no_pause
        self._static()

    # static: colours and names
    def _static(self) -> None:
        rr, rec = self.rr, self.rec
        rec.log("events", rr.AnnotationContext([rr.AnnotationInfo(id=i, label=name, color=c)
                                                for i, name, c in EVENT_CLASSES]), static=True)
        for ch in CHANNELS:
            col = CHANNEL_COLOURS[ch]
            rec.log(f"counts/{ch}/count", rr.SeriesLines(colors=[col], names=f"{ch} count",
                                                         widths=[1.5]), static=True)
            rec.log(f"counts/{ch}/on", rr.SeriesLines(colors=[SLIP_COLOUR], widths=[1.0],
                                                      names="on: Th (1 + S_bias)"), static=True)
            rec.log(f"counts/{ch}/off", rr.SeriesLines(colors=[(120, 120, 140)], widths=[1.0],
                                                       names="off: Th"), static=True)
        rec.log("force/commanded", rr.SeriesLines(colors=[(60, 170, 90)], widths=[2.0],
                                                  names="commanded (%)"), static=True)
        rec.log("force/commands", rr.SeriesPoints(colors=[(60, 220, 110)], marker_sizes=[4.0],
                                                  names="command sent (%)"), static=True)
        rec.log("force/actual", rr.SeriesLines(colors=[(200, 120, 255)], widths=[1.5],
                                               names="actual (truth, %)"), static=True)
        rec.log("truth/displacement_mm", rr.SeriesLines(colors=[TRUE_SLIP_COLOUR], widths=[1.5],
                                                        names="true slip displacement (mm)"),
                static=True)
        for axis, col in (("x", (230, 80, 80)), ("y", (80, 200, 80)), ("z", (90, 140, 255))):
            rec.log(f"ft/f{axis}", rr.SeriesLines(colors=[col], names=f"F{axis} (N)"),
                    static=True)
            rec.log(f"torque/t{axis}", rr.SeriesLines(colors=[col], names=f"T{axis} (N m)"),
                    static=True)
        rec.log("latency/processing_us", rr.SeriesLines(colors=[(180, 180, 180)],
                                                        names="processing (us)"), static=True)
        rec.log("latency/latency_us", rr.SeriesLines(colors=[(255, 160, 60)],
                                                     names="window end -> result (us)"),
                static=True)
        rec.log("state/stage", rr.StateConfiguration(
            values=list(STAGE_COLOURS), colors=list(STAGE_COLOURS.values())), static=True)
        rec.log("state/slip", rr.StateConfiguration(values=["slip"], labels=["slip (detected)"],
                                                    colors=[SLIP_COLOUR]), static=True)
        rec.log("state/true_slip", rr.StateConfiguration(values=["true slip"],
                                                         colors=[TRUE_SLIP_COLOUR]), static=True)

    def _origin(self, t_us: int) -> int:
        if self.origin_us is None:
            self.origin_us = int(t_us)
        return self.origin_us

    def _seconds(self, t_us: np.ndarray) -> np.ndarray:
        return (np.asarray(t_us, dtype=np.int64) - self.origin_us) * 1e-6

    def _send(self, entity: str, t_us: np.ndarray, values: np.ndarray,
              window: np.ndarray | None = None) -> None:
        values = np.asarray(values, dtype=np.float64)
        keep = np.isfinite(values)
        if not keep.all():
            t_us, values = t_us[keep], values[keep]
            window = None if window is None else window[keep]
        if values.size == 0:
            return
        rr = self.rr
        indexes = [rr.TimeColumn("time", duration=self._seconds(t_us))]
        if window is not None:
            indexes.append(rr.TimeColumn("window", sequence=window))
        self.rec.send_columns(entity, indexes=indexes, columns=rr.Scalars.columns(scalars=values))
        self.pause()

    def _state(self, entity: str, t_us: Iterable[int], states: Iterable[str]) -> None:
        rr = self.rr
        for t, state in zip(t_us, states, strict=True):
            self.rec.set_time("time", duration=(int(t) - self.origin_us) * 1e-6)
            self.rec.log(entity, rr.StateChange(state=[state]))

    # -- inputs --------------------------------------------------------------------------------
    def events(self, events: np.ndarray, labels: np.ndarray | None) -> None:
        if events.size == 0:
            return
        t = events["t"]
        origin = self._origin(int(t[0]))
        if self.imager is None:
            self.imager = EventImager(self.geometry, self.span_us, origin)
        self._images(self.imager.push(t, events["x"], events["y"], events["p"], labels))
        self._t_latest = max(self._t_latest, int(t[-1]))

    def _images(self, frames: list[tuple[int, np.ndarray]]) -> None:
        """The event images (and the marker's outlines) of ``frames``, each kind in one
        ``send_columns`` call (one ``log`` per image costs ~0.45 ms of Python)."""
        if not frames:
            return
        rr, rec = self.rr, self.rec
        ends = np.array([t for t, _ in frames], dtype=np.int64)
        h, w = frames[0][1].shape
        fmt = rr.components.ImageFormat(width=w, height=h, channel_datatype="U8")
        rec.send_columns(
            "events", indexes=[rr.TimeColumn("time", duration=self._seconds(ends))],
            columns=rr.SegmentationImage.columns(buffer=[img.reshape(-1) for _, img in frames],
                                                 format=[fmt] * len(frames),
                                                 opacity=np.ones(len(frames), np.float32)))
        self.pause()
        outlines = [(t, self._marker_at(int(t))) for t in ends]
        outlines = [(t, o) for t, o in outlines if o is not None]
        if outlines:
            n = len(outlines)
            rec.send_columns(
                "events/marker",
                indexes=[rr.TimeColumn("time", duration=self._seconds(
                    np.array([t for t, _ in outlines], dtype=np.int64)))],
                columns=rr.LineStrips2D.columns(strips=[o for _, o in outlines],
                                                colors=[(255, 255, 255)] * n,
                                                radii=np.full(n, 0.6, np.float32),
                                                labels=["marker (truth)"] * n))
            self.pause()

    def _marker_at(self, t_us: int) -> np.ndarray | None:
        pose = self._truth_pose
        if pose is None or self.camera is None or self.marker_size_mm is None or not len(pose):
            return None
        k = min(int(np.searchsorted(pose[:, 0], t_us, side="right")) - 1, len(pose) - 1)
        if k < 0:
            return None
        _, x, y, theta = pose[k]
        return _marker_outline(float(x), float(y), float(theta), self.marker_size_mm,
                               self.camera)

    def thresholds_from(self, rows: Iterable[ThresholdRow]) -> None:
        for row in rows:
            self.thresholds.append(row)
        self.thresholds.sort(key=lambda r: r.t_us)

    def windows(self, rows: np.ndarray) -> None:
        """Rows of :data:`~evslip.runtime.runlog.WINDOW_DTYPE`."""
        if rows.size == 0:
            return
        start = rows["start_us"].astype(np.int64)
        self._origin(int(start[0]))
        t_end = start + self.window_us  # a window's values are known at its end
        index = (start - self.origin_us) // self.window_us
        for ch in CHANNELS:
            self._send(f"counts/{ch}/count", t_end, rows[ch], index)
        judged = rows["stage"] == int(Stage.MONITORING)
        if self.thresholds and judged.any():
            th_t = np.array([r.t_us for r in self.thresholds], dtype=np.int64)
            which = np.searchsorted(th_t, start, side="right") - 1
            sel = judged & (which >= 0)
            if sel.any():
                for ch in CHANNELS:
                    on = np.array([r.on(ch) for r in self.thresholds])[which[sel]]
                    off = np.array([r.off(ch) for r in self.thresholds])[which[sel]]
                    self._send(f"counts/{ch}/on", t_end[sel], on, index[sel])
                    self._send(f"counts/{ch}/off", t_end[sel], off, index[sel])
        self._send("force/commanded", t_end, rows["force_pct"], index)
        self._send("latency/processing_us", t_end, rows["processing_us"], index)
        self._send("latency/latency_us", t_end, rows["latency_us"], index)
        # stage and slip lanes: a StateChange where the value changes
        stage = rows["stage"].astype(np.int64)
        prev = np.concatenate([[-1 if self._stage is None else self._stage], stage[:-1]])
        change = np.flatnonzero(stage != prev)
        self._state("state/stage", start[change], [Stage(int(s)).name for s in stage[change]])
        self._stage = int(stage[-1])
        slip = rows["slip"].astype(bool)
        prev = np.concatenate([[False if self._slip is None else self._slip], slip[:-1]])
        change = np.flatnonzero(slip != prev)
        self._state("state/slip", start[change], ["slip" if slip[k] else "" for k in change])
        self._slip = bool(slip[-1])
        self._t_latest = max(self._t_latest, int(t_end[-1]))

    def commands(self, t_us: np.ndarray, force_pct: np.ndarray) -> None:
        if len(t_us):
            self._origin(int(t_us[0]))
            self._send("force/commands", np.asarray(t_us, dtype=np.int64), force_pct)

    def wrench(self, rows: np.ndarray) -> None:
        if rows is None or len(rows) == 0:
            return
        t = rows["t"].astype(np.int64)
        self._origin(int(t[0]))
        for axis in ("fx", "fy", "fz"):
            self._send(f"ft/{axis}", t, rows[axis])
        for axis in ("tx", "ty", "tz"):  # (N m: a panel of their own, ~100x smaller)
            self._send(f"torque/{axis}", t, rows[axis])

    def truth(self, rows: np.ndarray, episodes: list[Mapping[str, Any]] | None = None) -> None:
        """Rows of :data:`evslip.sim.truth.TRUTH_DTYPE`. The true-slip lane follows their
        ``slipping`` flag (live: what the simulator knows at each step, a few ms after the
        onset, which is dated back once the box has moved 10 um), or ``episodes``
        (``truth.json``'s ``slip_episodes``: ``onset_us``, ``end_us``) when given."""
        if rows is None or len(rows) == 0:
            return
        t = rows["t"].astype(np.int64)
        self._origin(int(t[0]))
        if self._xy0 is None:
            self._xy0 = (float(rows["x_mm"][0]), float(rows["y_mm"][0]))
        disp = np.hypot(rows["x_mm"] - self._xy0[0], rows["y_mm"] - self._xy0[1])
        self._send("truth/displacement_mm", t, disp)
        if self.gripper is not None:
            g = self.gripper  # (GripperParams.percent_from_force, for arrays)
            span_n = g.max_force_n - g.min_force_n
            actual = np.clip((rows["grip_actual_n"] - g.min_force_n) / span_n * 100.0, 0, 100)
            self._send("force/actual", t, actual)
        if episodes is not None:
            times, states = [], []
            for ep in episodes:
                times.append(int(ep["onset_us"]))
                states.append("true slip")
                if ep.get("end_us") is not None:
                    times.append(int(ep["end_us"]))
                    states.append("")
            self._state("state/true_slip", times, states)
        else:
            slip = rows["slipping"].astype(bool)
            prev = np.concatenate([[False if self._true_slip is None else self._true_slip],
                                   slip[:-1]])
            change = np.flatnonzero(slip != prev)
            self._state("state/true_slip", t[change],
                        ["true slip" if slip[k] else "" for k in change])
            self._true_slip = bool(slip[-1])
        pose = np.column_stack([t, rows["x_mm"], rows["y_mm"], rows["theta_rad"]])
        self._truth_pose = pose if self._truth_pose is None else np.concatenate(
            [self._truth_pose[-1:], pose])

    def dropped(self, count: int) -> None:
        if self.origin_us is not None:
            self._send("view/dropped", np.array([self._t_latest]), np.array([float(count)]))

    def finish(self) -> None:
        if self.imager is not None:
            self._images(self.imager.flush())


# -- live: the off-thread view -----------------------------------------------------------------
@dataclass(frozen=True)
class Destination:
    """Where a view goes, as plain values (a view process opens it, :func:`open_recording`):
    an .rrd file, a :class:`WebViewer`'s gRPC URL, and / or a spawned native viewer."""

    save: str | None = None
    web_url: str | None = None
    spawn: bool = False
    name: str = "evslip"
    truth: bool = False

    def open(self) -> Any:
        return open_recording(save=self.save, web=self.web_url, spawn=self.spawn,
                              name=self.name, truth=self.truth)


def _new_round() -> tuple[dict[str, deque], deque, list[int]]:
    """Fresh queues: one per stream, one for the event chunks' labels, and the number of
    windows queued (the window queue holds ranges of them)."""
    return {k: deque() for k in ("events", "windows", "ft", "truth")}, deque(), [0]


def _cook(raw: Mapping[str, Any]) -> dict[str, Any]:
    """A raw batch (:meth:`RerunView._payload`, or :func:`_decode_batch` of one the view
    process was sent) as arrays."""
    from evslip.core import EVENT_DTYPE

    out: dict[str, Any] = {"thresholds": raw.get("thresholds"), "finish": raw.get("finish"),
                           "dropped": raw.get("dropped", 0)}
    for kind in ("truth", "ft"):
        pieces, dtype = raw.get(kind) or ([], None)
        if pieces:
            out[kind] = np.frombuffer(b"".join(pieces), dtype=dtype)
    pieces, labels = raw.get("events") or ([], None)
    if pieces:
        out["events"] = (np.frombuffer(b"".join(pieces), dtype=EVENT_DTYPE),
                         None if labels is None else
                         np.frombuffer(b"".join(labels), dtype=np.int8))
    if raw.get("blocks"):
        from evslip.runtime.pipeline import StepResult

        out["rows"] = _concat([StepResult(o, f, 0, o.shape[1], w, [], [], [], []).rows()
                               for o, f, w in raw["blocks"]])
    if raw.get("commands"):
        out["commands"] = (np.array([t for t, _ in raw["commands"]], dtype=np.int64),
                           np.array([f for _, f in raw["commands"]], dtype=np.float64))
    return out


def _apply(raw: Mapping[str, Any], lg: _Logger) -> None:
    """One batch (:meth:`RerunView._payload`) into the logger, in the order the images need:
    the truth (the marker's pose) before the events."""
    payload = _cook(raw)
    if payload.get("truth") is not None:
        lg.truth(payload["truth"])
    if payload.get("thresholds"):
        lg.thresholds_from(payload["thresholds"])
    if payload.get("events") is not None:
        lg.events(*payload["events"])
    if payload.get("rows") is not None:
        lg.windows(payload["rows"])
    if payload.get("commands") is not None:
        lg.commands(*payload["commands"])
    if payload.get("ft") is not None:
        lg.wrench(payload["ft"])
    if payload.get("finish"):
        lg.finish()
    if "dropped" in payload:
        lg.dropped(payload["dropped"])


# -- the view process's messages: a JSON header, then raw buffers (no pickle) -----------------
# A message is frames on a stream socket, each an 8-byte big-endian length and that many
# bytes: first the header (strict JSON, UTF-8: an object with ``type`` and ``buffers``, the
# byte lengths of the raw buffers that follow, a frame each), then those buffers. Types:
# ``init`` (the destination, the logger's settings and the shared event ring's descriptors),
# ``batch`` (arrays as ``{"buffer": i, "dtype": ..., "shape": [...]}`` specs into the buffers,
# the events as ``"ring": {"segments": [[a, b], ...], "end": n, "labelled": bool}``, index
# ranges of the ring and the position to acknowledge; numbers, strings and lists otherwise),
# ``end``; the view process answers ``ready`` and ``done`` (``error``: null or its text). The
# view process never unpickles or evaluates anything: a message that is not such a header, or
# names ranges outside the ring, is refused (:class:`EventFormatError`) and the process ends.

#: Largest header the view process reads (a batch's header is a few kB; 16 MiB is far beyond
#: any, and bounds what a corrupt length could make it allocate).
MAX_HEADER_BYTES = 1 << 24
#: Largest buffer it reads (a batch's window columns, F/T or truth rows: a few MB at most;
#: the events go through the shared ring, :mod:`evslip.viz.event_ring`).
MAX_BUFFER_BYTES = 1 << 30
_MESSAGE_TYPES = ("init", "batch", "end", "ready", "done")
_LENGTH = struct.Struct("!Q")


class _Gathered:
    """Byte strings that go as one buffer, written one after the other (a gathered write):
    the sender never joins them (a join of 0.7 MB took 0.3-0.9 ms on the loop's thread,
    mostly the fresh pages of its result)."""

    __slots__ = ("pieces", "nbytes")

    def __init__(self, pieces: list[bytes]) -> None:
        self.pieces = pieces
        self.nbytes = sum(map(len, pieces))


def _frames(header: Mapping[str, Any], buffers: Iterable[Any] = ()) -> list[Any]:
    """One message as the byte strings to write, in order (the buffers not copied; each a
    ``bytes`` or a byte-format ``memoryview``, so ``len`` is its size)."""
    views = [b if isinstance(b, _Gathered) else memoryview(b).cast("B") for b in buffers]
    data = json.dumps({**header, "buffers": [v.nbytes for v in views]}, allow_nan=False,
                      separators=(",", ":")).encode("utf-8")
    frames: list[Any] = [_LENGTH.pack(len(data)) + data]
    for v in views:
        frames.append(_LENGTH.pack(v.nbytes))
        if isinstance(v, _Gathered):
            frames += v.pieces
        else:
            frames.append(v)
    return frames


def _send_message(sock: socket.socket, header: Mapping[str, Any],
                  buffers: Iterable[Any] = ()) -> None:
    """Write one message (blocking, or within the socket's timeout)."""
    for frame in _frames(header, buffers):
        sock.sendall(frame)


class _Outbox:
    """Frames on their way to a non-blocking socket: :meth:`pump` writes what the socket
    takes now and returns, so the loop's thread that calls it never waits for the reader."""

    def __init__(self, sock: socket.socket) -> None:
        self.sock = sock
        self.pending: deque = deque()

    def put(self, frames: list[Any]) -> None:
        self.pending.extend(frames)

    def pump(self, limit_bytes: float = math.inf) -> bool:
        """Write what the socket takes without waiting, at most ``limit_bytes`` (gathered
        writes: one system call for up to 512 pieces); ``True`` once nothing is pending.
        Raises the socket's :class:`OSError` (the reader is gone)."""
        pending = self.pending
        budget = limit_bytes
        while pending and budget > 0:
            batch, size = [], 0
            for piece in itertools.islice(pending, 0, 512):
                batch.append(piece)
                size += len(piece)
                if size >= budget:
                    break
            if size > budget:  # (the last piece in part)
                last = batch[-1]
                batch[-1] = memoryview(last)[:len(last) - int(size - budget)]
            try:
                n = self.sock.sendmsg(batch)
            except BlockingIOError:
                return False
            budget -= n
            while n:
                head = pending[0]
                if n >= len(head):
                    n -= len(head)
                    pending.popleft()
                else:
                    pending[0] = memoryview(head)[n:]
                    n = 0
        return not pending

    def drain(self, timeout_s: float) -> None:
        """Write everything pending, waiting at most ``timeout_s`` (:class:`TimeoutError`)."""
        self.sock.settimeout(timeout_s)
        try:
            while self.pending:
                self.sock.sendall(self.pending.popleft())
        finally:
            self.sock.settimeout(0.0)


def _recv_exact(sock: socket.socket, n: int) -> bytearray:
    buf = bytearray(n)
    view = memoryview(buf)
    got = 0
    while got < n:
        k = sock.recv_into(view[got:])
        if k == 0:
            raise EOFError(f"the socket closed {got} bytes into a {n}-byte frame")
        got += k
    return buf


def _recv_length(sock: socket.socket) -> int:
    return _LENGTH.unpack(bytes(_recv_exact(sock, _LENGTH.size)))[0]


def _refuse(index: int, what: str) -> EventFormatError:
    return EventFormatError(f"malformed view message: {what}", message_index=index)


def _recv_message(sock: socket.socket, index: int) -> tuple[dict[str, Any], list[Any]]:
    """Read one message: ``(header, buffers)``; :class:`EventFormatError` (naming message
    ``index``) when it is not a strict-JSON header of a known type with its buffers."""
    n = _recv_length(sock)
    if n > MAX_HEADER_BYTES:
        raise _refuse(index, f"a header longer than {MAX_HEADER_BYTES} bytes ({n})")
    data = _recv_exact(sock, n)

    def no_constant(name: str) -> None:  # NaN / Infinity: not strict JSON
        raise ValueError(f"{name} is not strict JSON")

    try:
        header = json.loads(data.decode("utf-8"), parse_constant=no_constant)
    except (UnicodeDecodeError, ValueError) as exc:
        raise _refuse(index, f"not a JSON header ({type(exc).__name__}: {exc}; first bytes "
                             f"{bytes(data[:16])!r})") from None
    if not isinstance(header, dict) or header.get("type") not in _MESSAGE_TYPES:
        raise _refuse(index, f"not an object with a type of {', '.join(_MESSAGE_TYPES)}")
    lengths = header.get("buffers")
    if not (isinstance(lengths, list) and all(_is_int(n) and 0 <= n <= MAX_BUFFER_BYTES
                                              for n in lengths)):
        raise _refuse(index, f"'buffers' must be a list of byte lengths up to "
                             f"{MAX_BUFFER_BYTES}")
    buffers = []
    for k, n in enumerate(lengths):
        size = _recv_length(sock)
        if size != n:
            raise _refuse(index, f"buffer {k} holds {size} bytes, its header says {n}")
        buffers.append(_recv_exact(sock, n))
    return header, buffers


def _is_int(value: Any) -> bool:
    return isinstance(value, int) and not isinstance(value, bool)


def _is_number(value: Any) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool)


def _number_or_none(value: float) -> float | None:
    """A float for strict JSON: ``None`` for NaN / infinity (read back as NaN)."""
    value = float(value)
    return value if math.isfinite(value) else None


def _float(value: Any, index: int, what: str) -> float:
    if value is None:
        return math.nan
    if not _is_number(value):
        raise _refuse(index, f"{what} must be a number, got {value!r}")
    return float(value)


def _get(header: Mapping[str, Any], key: str, kinds: Any, index: int, *,
         optional: bool = False) -> Any:
    value = header.get(key)
    if value is None and optional:
        return None
    ok = (_is_int(value) if kinds is int else _is_number(value) if kinds is float
          else isinstance(value, kinds))
    if not ok:
        raise _refuse(index, f"{key!r} must be {getattr(kinds, '__name__', kinds)}"
                             f"{' or null' if optional else ''}, got {value!r}")
    return value


def _dtype_json(dtype: np.dtype) -> Any:
    """A dtype as JSON: its ``str`` for a plain one, its field list for a structured one."""
    if dtype.names is None:
        return dtype.str
    return [[name, dtype.fields[name][0].str, dtype.fields[name][1]] for name in dtype.names] \
        + [dtype.itemsize]


def _dtype_from(spec: Any, index: int) -> np.dtype:
    """The dtype of :func:`_dtype_json` (plain numbers and bytes only: no object fields)."""
    try:
        if isinstance(spec, str):
            dtype = np.dtype(spec)
        elif (isinstance(spec, list) and spec and _is_int(spec[-1])
              and all(isinstance(f, list) and len(f) == 3 and isinstance(f[0], str)
                      and isinstance(f[1], str) and _is_int(f[2]) for f in spec[:-1])):
            dtype = np.dtype({"names": [f[0] for f in spec[:-1]],
                              "formats": [np.dtype(f[1]) for f in spec[:-1]],
                              "offsets": [f[2] for f in spec[:-1]], "itemsize": spec[-1]})
        else:
            raise TypeError(f"{spec!r}")
    except (TypeError, ValueError) as exc:
        raise _refuse(index, f"not a dtype: {exc}") from None
    plain = [dtype] if dtype.names is None else [dtype.fields[n][0] for n in dtype.names]
    if dtype.hasobject or any(d.kind not in "biufV" or d.subdtype for d in plain):
        raise _refuse(index, f"dtype {dtype} is not one of plain numbers")
    return dtype


def _array_spec(array: np.ndarray, buffers: list[Any]) -> dict[str, Any]:
    """``array`` (C-contiguous) as a spec into ``buffers`` (appended to them, no copy)."""
    buffers.append(array)
    return {"buffer": len(buffers) - 1, "dtype": _dtype_json(array.dtype),
            "shape": list(array.shape)}


def _pieces_spec(pieces: list[bytes], dtype: np.dtype, buffers: list[Any]) -> dict[str, Any]:
    """Byte pieces of whole ``dtype`` records as one 1-d array's spec (a :class:`_Gathered`
    buffer: not joined here)."""
    gathered = _Gathered(pieces)
    n, rest = divmod(gathered.nbytes, dtype.itemsize)
    if rest:
        raise ValueError(f"{gathered.nbytes} bytes are not whole {dtype} records")
    buffers.append(gathered)
    return {"buffer": len(buffers) - 1, "dtype": _dtype_json(dtype), "shape": [n]}


def _array_from(spec: Any, buffers: list[bytes], index: int) -> np.ndarray:
    if not isinstance(spec, dict):
        raise _refuse(index, f"an array spec must be an object, got {spec!r}")
    k = _get(spec, "buffer", int, index)
    if not 0 <= k < len(buffers):
        raise _refuse(index, f"buffer {k} was not sent ({len(buffers)} were)")
    dtype = _dtype_from(spec.get("dtype"), index)
    shape = spec.get("shape")
    if not (isinstance(shape, list) and all(_is_int(n) and n >= 0 for n in shape)):
        raise _refuse(index, f"'shape' must be a list of sizes, got {shape!r}")
    if math.prod(shape) * dtype.itemsize != len(buffers[k]):
        raise _refuse(index, f"buffer {k} holds {len(buffers[k])} bytes, not shape {shape} of "
                             f"{dtype}")
    return np.frombuffer(buffers[k], dtype=dtype).reshape(shape)


def _encode_batch(payload: Mapping[str, Any]) -> tuple[dict[str, Any], list[Any]]:
    """A raw batch (:meth:`RerunView._payload`) as a header and its buffers (each stream's
    bytes joined: one memcpy; the window blocks as they are)."""
    buffers: list[Any] = []
    header: dict[str, Any] = {"type": "batch", "finish": bool(payload["finish"]),
                              "dropped": int(payload["dropped"])}
    for kind in ("truth", "ft"):
        pieces, dtype = payload[kind]
        if pieces:
            header[kind] = _pieces_spec(pieces, dtype, buffers)
    if payload.get("ring") is not None:
        segments, end, labelled = payload["ring"]
        header["ring"] = {"segments": [[int(a), int(b)] for a, b in segments],
                          "end": int(end), "labelled": bool(labelled)}
    if payload["events"][0]:  # (a view process's events are in the ring, never here)
        raise ValueError("a view process's batch names its events' ranges in the ring")
    header["blocks"] = [{"out": _array_spec(o, buffers), "floats": _array_spec(f, buffers),
                         "window_us": int(w)} for o, f, w in payload["blocks"]]
    header["thresholds"] = [[int(r.t_us), *(_number_or_none(getattr(r, name)) for name in
                                            ("raw", "edge", "corner", "sbias", "floor"))]
                            for r in payload["thresholds"]]
    header["commands"] = [[int(t), _number_or_none(f)] for t, f in payload["commands"]]
    return header, buffers


def _ring_end(header: Mapping[str, Any]) -> int | None:
    """The position a batch's ring ranges end at, or ``None`` if it names none (or not a
    position: checked before a batch is decoded, and where it is not decoded)."""
    spec = header.get("ring")
    end = spec.get("end") if isinstance(spec, dict) else None
    return end if _is_int(end) and 0 <= end <= MAX_POSITION else None


def _decode_batch(header: Mapping[str, Any], buffers: list[bytes], index: int,
                  ring: RingReader | None = None) -> dict[str, Any]:
    """The raw batch (as :meth:`RerunView._payload` makes it) of a ``batch`` message; its
    events read from ``ring`` where it names ranges of it."""
    raw: dict[str, Any] = {"finish": bool(_get(header, "finish", bool, index)),
                           "dropped": _get(header, "dropped", int, index)}
    for kind in ("truth", "ft"):
        if header.get(kind) is not None:
            a = _array_from(header[kind], buffers, index)
            raw[kind] = ([a.tobytes()], a.dtype)
    if header.get("ring") is not None:
        spec = _get(header, "ring", dict, index)
        if ring is None:
            raise _refuse(index, "a batch names ranges of a ring that was not shared")
        segments = read_segments(spec.get("segments"), ring.capacity)
        if segments is None:
            raise _refuse(index, f"'segments' must be disjoint [a, b] ranges inside the "
                                 f"ring's {ring.capacity} events")
        if _ring_end(header) is None:
            raise _refuse(index, f"the ring's 'end' must be a position from 0 to "
                                 f"{MAX_POSITION}, got {spec.get('end')!r}")
        ev, lab = ring.read(segments, bool(_get(spec, "labelled", bool, index)))
        raw["events"] = ([ev], None if lab is None else [lab])
    blocks = []
    for block in _get(header, "blocks", list, index):
        if not isinstance(block, dict):
            raise _refuse(index, f"a block must be an object, got {block!r}")
        o = _array_from(block.get("out"), buffers, index)
        f = _array_from(block.get("floats"), buffers, index)
        if o.ndim != 2 or f.ndim != 2 or o.shape[1] != f.shape[1] or o.dtype != np.int64 \
                or f.dtype != np.float64:
            raise _refuse(index, "a block is an int64 and a float64 2-d array of as many "
                                 "columns")
        blocks.append((o, f, _get(block, "window_us", int, index)))
    raw["blocks"] = blocks
    thresholds = []
    for row in _get(header, "thresholds", list, index):
        if not (isinstance(row, list) and len(row) == 6 and _is_int(row[0])):
            raise _refuse(index, f"a threshold row is [t_us, raw, edge, corner, sbias, floor], "
                                 f"got {row!r}")
        thresholds.append(ThresholdRow(row[0], *(_float(v, index, "a threshold")
                                                 for v in row[1:])))
    raw["thresholds"] = thresholds
    commands = []
    for row in _get(header, "commands", list, index):
        if not (isinstance(row, list) and len(row) == 2 and _is_int(row[0])):
            raise _refuse(index, f"a command is [t_us, force_pct], got {row!r}")
        commands.append((row[0], _float(row[1], index, "a command's force")))
    raw["commands"] = commands
    return raw


def _plane_camera(camera: Any) -> PlaneCamera | None:
    """The simulator's camera (:class:`evslip.sim.camera.PinholeCamera`) or a
    :class:`PlaneCamera` as a :class:`PlaneCamera` (all the marker's outline needs)."""
    if camera is None or isinstance(camera, PlaneCamera):
        return camera
    cx, cy = camera.principal_point
    return PlaneCamera(float(camera.mm_per_pixel), float(cx), float(cy))


def _init_header(destination: Destination, logger_kwargs: Mapping[str, Any],
                 ring: Mapping[str, int] | None = None) -> dict[str, Any]:
    """The ``init`` message: the destination and the logger's settings, field by field, and
    the shared event ring (:meth:`RingWriter.spec`: descriptors the view process inherits)."""
    kw = logger_kwargs
    g, gripper, camera = kw["geometry"], kw.get("gripper"), _plane_camera(kw.get("camera"))
    return {"type": "init", "ring": None if ring is None else dict(ring),
            "destination": {"save": destination.save, "web_url": destination.web_url,
                            "spawn": bool(destination.spawn), "name": str(destination.name),
                            "truth": bool(destination.truth)},
            "logger": {"width": int(g.width), "height": int(g.height),
                       "window_us": int(kw["window_us"]), "span_us": int(kw["span_us"]),
                       "origin_us": None if kw.get("origin_us") is None else int(kw["origin_us"]),
                       "gripper": None if gripper is None else
                       {f.name: float(getattr(gripper, f.name))
                        for f in dataclasses.fields(gripper)},
                       "camera": None if camera is None else
                       {"mm_per_pixel": camera.mm_per_pixel, "cx": camera.cx, "cy": camera.cy},
                       "marker_size_mm": None if kw.get("marker_size_mm") is None
                       else float(kw["marker_size_mm"])}}


def _read_ring(header: Mapping[str, Any], index: int = 0) -> dict[str, int] | None:
    """The ``init`` message's ring (``fd``, ``ack_fd``, ``capacity``) or ``None``."""
    ring = _get(header, "ring", dict, index, optional=True)
    if ring is None:
        return None
    out = {k: _get(ring, k, int, index) for k in ("fd", "ack_fd", "capacity")}
    if out["capacity"] < 1 or out["fd"] < 0 or out["ack_fd"] < 0:
        raise _refuse(index, f"not a ring: {ring!r}")
    return out


def _read_init(header: Mapping[str, Any], index: int = 0) -> tuple[Destination, dict]:
    """The destination and the logger's keyword arguments of an ``init`` message."""
    if header.get("type") != "init":
        raise _refuse(index, f"the first message must be 'init', got {header.get('type')!r}")
    d = _get(header, "destination", dict, index)
    lg = _get(header, "logger", dict, index)
    destination = Destination(save=_get(d, "save", str, index, optional=True),
                              web_url=_get(d, "web_url", str, index, optional=True),
                              spawn=_get(d, "spawn", bool, index),
                              name=_get(d, "name", str, index), truth=_get(d, "truth", bool, index))
    gripper = _get(lg, "gripper", dict, index, optional=True)
    if gripper is not None:
        from evslip.sim.gripper import GripperParams

        try:
            gripper = GripperParams(**{str(k): _float(v, index, k) for k, v in gripper.items()})
        except (TypeError, ConfigError) as exc:
            raise _refuse(index, f"gripper: {exc}") from None
    camera = _get(lg, "camera", dict, index, optional=True)
    if camera is not None:
        camera = PlaneCamera(*(_get(camera, k, float, index) for k in ("mm_per_pixel", "cx", "cy")))
    width, height = _get(lg, "width", int, index), _get(lg, "height", int, index)
    try:
        geometry = SensorGeometry(width, height)
    except ValueError as exc:
        raise _refuse(index, str(exc)) from None
    marker = _get(lg, "marker_size_mm", float, index, optional=True)
    return destination, dict(geometry=geometry, window_us=_get(lg, "window_us", int, index),
                             span_us=_get(lg, "span_us", int, index),
                             origin_us=_get(lg, "origin_us", int, index, optional=True),
                             gripper=gripper, camera=camera,
                             marker_size_mm=None if marker is None else float(marker))


def _view_process(sock: socket.socket, on_open: Callable[[], Any] | None = None) -> int:
    """The view process (``python -m evslip.viz.view_process``): reads the ``init`` message,
    opens the destination (then calls ``on_open``: the priority is lowered there; it returns
    the priority taken) and answers ``ready`` (its error or null, and ``priority``), then
    applies every
    ``batch`` until ``end`` and answers ``done``. After an error in applying a batch it keeps
    reading (and discards) so the sender never blocks on a full pipe; a malformed message
    ends it (answered ``done`` with the refusal: the stream cannot be trusted past it).
    Returns the exit code (0: no error)."""
    error = None
    rec = lg = reader = None
    index = 0
    try:
        header, _ = _recv_message(sock, index)
        destination, logger_kwargs = _read_init(header, index)
        ring = _read_ring(header, index)
    except EventFormatError as exc:
        _answer(sock, "ready", str(exc))
        return 1
    except (EOFError, OSError):
        return 1
    priority = "normal"
    try:
        if ring is not None:
            reader = RingReader(**ring)
        rec = destination.open()
        lg = _Logger(rec, **logger_kwargs)
        if on_open is not None:
            priority = on_open()
    except BaseException as exc:
        error = repr(exc)
    _answer(sock, "ready", error, priority=priority)
    if error is not None:
        return 1
    while True:
        index += 1
        try:
            header, buffers = _recv_message(sock, index)
            kind = header["type"]
            if kind == "end":
                break
            if kind != "batch":
                raise _refuse(index, f"a {kind!r} message where a batch or the end was due")
            raw = _decode_batch(header, buffers, index, reader) if error is None else None
            end = _ring_end(header)  # (read or not: that part of the ring is free again)
            if reader is not None and end is not None:
                reader.ack(end)
        except EventFormatError as exc:
            error = error or str(exc)
            break
        except (EOFError, OSError):  # the loop's process is gone: end
            break
        if raw is not None:
            try:
                _apply(raw, lg)
            except BaseException as exc:
                error = repr(exc)
    try:
        rec.flush()
        rec.disconnect()
    except BaseException as exc:
        error = error or repr(exc)
    if reader is not None:
        reader.close()
    _answer(sock, "done", error)
    return 0 if error is None else 1


def _answer(sock: Any, kind: str, error: str | None, **extra: Any) -> None:
    try:
        _send_message(sock, {"type": kind, "error": error, **extra})
    except (EOFError, OSError):
        pass


def _read_answer(sock: Any, kind: str) -> dict[str, Any]:
    """The view process's ``kind`` answer (its ``error``: ``None`` or a text)."""
    header, _ = _recv_message(sock, 0)
    if header.get("type") != kind:
        raise _refuse(0, f"the view process answered {header.get('type')!r}, not {kind!r}")
    error = header.get("error")
    return {**header, "error": None if error is None else str(error)}


#: Bytes the loop's thread writes to the view process in one window's step at most: the
#: kernel's copy, ~0.2-0.25 ms for 256 KiB here (cold), under the ~0.4 ms a window leaves
#: after its result at 200 k ev/s. A batch is its window columns (~70 kB for 0.25 s of 0.5 ms
#: windows), F/T and truth rows: one step in real time; the events are in the shared ring.
PUMP_BYTES = 256 << 10

#: The interpreter's switch interval while a threaded view runs (CPython's default: 5 ms), the
#: same as the ROS nodes' (``evslip.ros.common.SWITCH_INTERVAL_S``): see :meth:`RerunView.start`.
VIEW_SWITCH_INTERVAL_S = 0.0002


class RerunView:
    """The live view of a pipeline: loop-thread hooks that never wait; Rerun elsewhere.

    Parameters
    ----------
    target:
        A :class:`Destination`: the Rerun calls then run in a view process of their own (the
        default for a live run: the loop's interpreter never waits for them). The chunks'
        events and labels reach it through a ring of shared memory (:mod:`evslip.viz.
        event_ring`: the tap writes them there); the loop's own thread hands it a batch once
        per ``flush_s``, right after a window's result: a JSON header (the ring's new ranges)
        and raw buffers (window columns, F/T, truth; no pickle) written to a non-blocking
        socket, as much as it takes at once, the rest at the next windows. No second thread
        of the loop's process competes for its interpreter while the loop runs (a sender
        thread did: it added ~70 us to the loop's real-time p99, docs/benchmarks/view.md); a
        thread that sleeps flushes only when no window has come for two flush periods (a
        paused stream).
        Or a Rerun recording stream (:func:`open_recording`): the calls run in a thread of
        this process.
    geometry:
        Sensor size (the event image).
    window_us:
        The task's window (window index timeline, window ends).
    span_ms:
        Event time accumulated into one event image (default 20 ms: 50 images per second of
        event time, smooth to scrub through, and enough events per image at slip rates to show
        the marker's outline; 0.5 ms windows would give 2000 sparse images per second).
    queue_size:
        Items (steps, F/T or truth packets; event chunks when the view logs in this process)
        each stream's queue takes per flush period before it drops (default 8192: 16 times
        the 512 windows of 0.25 s, so a view that stalls for up to ~4 s loses nothing).
    ring_events:
        (View process) events the shared ring holds (:mod:`evslip.viz.event_ring`; default
        2 Mi, ~10 s at 200 k ev/s): a chunk that finds no room in it (the view process has
        not read that far yet) is dropped and counted.
    flush_s:
        Wall time between batched sends (default 0.25 s: four updates per second in the
        viewer; each send is one Rerun call per entity, ~0.3 ms of fixed cost, so batching
        keeps the view at a few % of a core).
    threaded:
        ``False`` handles every item at once on the caller's thread (nothing dropped; for
        offline logging and tests).
    low_priority:
        Run the view process at ``SCHED_IDLE`` once it is open, while the run lasts (every
        thread; ``nice 19`` where the process could not leave the idle policy again: see
        :func:`evslip.viz.priority.lowest_priority`): the kernel preempts it whenever the
        loop wakes, and on a busy machine the view falls behind and drops, the loop does not.
        ``False``: normal priority (a test that needs every item in time on a shared
        machine).
    """

    def __init__(self, target: Any, geometry: SensorGeometry, *, window_us: int,
                 span_ms: float = 20.0, queue_size: int = 8192, flush_s: float = 0.25,
                 threaded: bool = True, origin_us: int | None = None, gripper: Any = None,
                 camera: Any = None, marker_size_mm: float | None = None,
                 start: bool = True, low_priority: bool = True,
                 ring_events: int = DEFAULT_RING_EVENTS) -> None:
        if not (isinstance(span_ms, (int, float)) and math.isfinite(span_ms) and span_ms > 0):
            raise ConfigError(f"the view's span must be a positive number of ms, got {span_ms!r}")
        if not isinstance(queue_size, int) or queue_size < 1:
            raise ConfigError(f"queue_size must be a positive integer, got {queue_size!r}")
        self.threaded = bool(threaded)
        self.flush_s = float(flush_s)
        self.low_priority = bool(low_priority)
        self._logger_kwargs = dict(geometry=geometry, window_us=window_us,
                                   span_us=max(1, round(span_ms * 1000)), origin_us=origin_us,
                                   gripper=gripper, camera=camera, marker_size_mm=marker_size_mm)
        self.destination = target if isinstance(target, Destination) else None
        # (the view process needs a POSIX socket pair; elsewhere a thread of this process)
        self.in_process = (self.destination is not None and self.threaded
                           and os.name == "posix")
        self.recording = None
        self.logger: _Logger | None = None
        if not self.in_process:
            self.recording = (target.open() if isinstance(target, Destination) else target)
            self.logger = _Logger(self.recording, **self._logger_kwargs)
            if self.threaded:
                self.logger.pause = _yield
        self._process: Any = None
        #: The view process's priority once open: ``"idle"`` (``SCHED_IDLE`` until the run
        #: ends), ``"nice 19"`` or ``"normal"`` (:func:`evslip.viz.priority.lowest_priority`).
        self.priority: str | None = None
        self._sock: socket.socket | None = None
        # (in_process) The loop's thread prepares each batch and writes it, a step per window.
        self._outbox: _Outbox | None = None
        # One step at a time: the loop's, or the idle thread's (for a paused stream).
        self._flush_lock = threading.Lock()
        self._prepared: dict[str, Any] | None = None  # (a batch taken, not yet encoded)
        self._next_flush = 0.0
        self._last_step = 0.0
        # One deque per stream, each bounded by a length check: append and popleft are atomic
        # in CPython, and a loop-thread append costs ~0.15 us (queue.Queue's put_nowait, with
        # its lock and condition: ~1.8 us). What the loop appends is not tracked by the
        # garbage collector (bytes, ints), so the view adds no collections to the loop: an
        # event chunk is its events' bytes followed by its labels' bytes; a step is the int
        # ``a << 32 | b`` (its column range in the current window block, which is announced
        # by a ``(block, floats, window_us)`` tuple when it changes); only a step with
        # thresholds, commands or stage changes (a few per run) is kept as the StepResult.
        self.queue_size = queue_size
        if not isinstance(ring_events, int) or ring_events < 1:
            raise ConfigError(f"ring_events must be a positive integer, got {ring_events!r}")
        self.ring_events = ring_events
        # (view process) the chunks' events and labels go through shared memory: the tap
        # writes them there, a batch names the ranges (see evslip.viz.event_ring)
        self._ring: RingWriter | None = None
        if self.in_process:
            try:
                self._ring = RingWriter(ring_events)
            except (OSError, ValueError) as exc:
                raise ConfigError(f"the view could not map {ring_events} events of shared "
                                  f"memory: {exc}") from None
        # The queues of the current round (one attribute, read once per hook call, so a hook
        # never mixes two rounds): the sender swaps in fresh ones every flush and handles the
        # round it retired the time before (by then no hook can still be appending to it),
        # with C-level joins instead of a Python loop over the items.
        self._round = _new_round()
        self._retired: tuple | None = None
        self._block: Any = None  # the window block the loop announced last
        # (view process) the steps' columns since the last take: [_lo, _hi) of _block; the
        # loop's step only moves _hi (a step's range follows the one before it in a block)
        self._lo = self._hi = 0
        self._busy = False  # (a batch is prepared or being written: step on every window)
        if self.in_process:
            self.step = self._step_range  # type: ignore[method-assign]
        self._sender_block: Any = None  # ... and the one the sender has read to
        self._labelled: bool | None = None
        self._dtypes: dict[str, np.dtype] = {}
        #: Items dropped because their queue was full, by stream (``events``, ``windows``,
        #: ``ft``, ``truth``): the view lost them, the loop did not wait.
        self.dropped: dict[str, int] = {"events": 0, "windows": 0, "ft": 0, "truth": 0}
        self.error: BaseException | str | None = None
        self.closed = False
        self._stop = False
        self._wake = threading.Event()
        self._thread = threading.Thread(
            target=self._idle_flusher if self.in_process else self._work, name="evslip-view",
            daemon=True)
        self._started = False
        if self.threaded and start:
            self.start()

    def start(self, *, timeout_s: float = 60.0) -> RerunView:
        """Start the view process (waiting until it has opened its destination, so the first
        windows are not dropped while it imports Rerun) and the thread that flushes a paused
        stream; or, logging in this process, the sender thread."""
        if self.threaded and not self._started:
            self._started = True
            if self.in_process:
                self._start_process(timeout_s)
            # The loop's thread and the view's thread share the interpreter: with CPython's
            # default 5 ms switch interval a window that becomes due while that thread works
            # waits up to 5 ms for it; with VIEW_SWITCH_INTERVAL_S (as the ROS nodes ask for,
            # for their transport threads) at most that. Restored at close.
            self._switch_before = sys.getswitchinterval()
            if self._switch_before > VIEW_SWITCH_INTERVAL_S:
                sys.setswitchinterval(VIEW_SWITCH_INTERVAL_S)
            self._thread.start()
        return self

    def _start_process(self, timeout_s: float) -> None:
        """``python -m evslip.viz.view_process`` on a socket pair (see that module for why not
        :mod:`multiprocessing`); returns once it has opened its destination."""
        ours, theirs = socket.socketpair()
        # blocking on their side, whatever socket.setdefaulttimeout says (rospy sets one);
        # ours has explicit timeouts: the start's and the close's, none (non-blocking) between
        theirs.setblocking(True)
        ours.settimeout(timeout_s)
        try:  # room for a whole batch where the system allows it (capped at wmem_max)
            ours.setsockopt(socket.SOL_SOCKET, socket.SO_SNDBUF, 4 << 20)
        except OSError:
            pass
        ring = self._ring
        try:
            self._process = subprocess.Popen(
                [sys.executable, "-m", "evslip.viz.view_process", str(theirs.fileno())]
                + ([] if self.low_priority else ["--normal-priority"]),
                pass_fds=[theirs.fileno(), ring.fd, ring.ack_w], stdin=subprocess.DEVNULL)
            # (no PR_SET_PDEATHSIG: it fires when the *thread* that started the child ends,
            # e.g. the ROS 1 callback thread of a connection that closes; the view process
            # ends when its socket closes, however this process ends)
        except BaseException:
            self._ring = None
            ring.close()
            ours.close()
            raise
        finally:
            theirs.close()
        spec = ring.spec()
        ring.close_child_ends()
        self._sock = ours
        try:
            _send_message(ours, _init_header(self.destination, self._logger_kwargs, spec))
            try:
                ready = _read_answer(ours, "ready")
                error, self.priority = ready["error"], str(ready.get("priority"))
            except TimeoutError:
                raise ConfigError(f"the view process did not start within {timeout_s:g} s"
                                  ) from None
        except (EOFError, OSError, EventFormatError) as exc:
            self._abandon()
            raise ConfigError(f"the view process ended at its start ({exc!r}); its errors are "
                              "on stderr") from None
        except ConfigError:
            self._abandon()
            raise
        if error is not None:
            self._abandon(wait_s=5)
            raise ConfigError(f"the view could not open its destination: {error}")
        ours.settimeout(0.0)  # (non-blocking: the loop's thread writes what it takes)
        self._outbox = _Outbox(ours)
        self._next_flush = self._last_step = time.monotonic()

    def _abandon(self, wait_s: float | None = None) -> None:
        """(A start that failed) end the view process, free the ring and the socket."""
        if wait_s is None:
            self._process.kill()
        try:
            self._process.wait(wait_s)
        except subprocess.TimeoutExpired:
            self._process.kill()
            self._process.wait()
        if self._ring is not None:
            self._ring.close()
            self._ring = None
        if self._sock is not None:
            self._sock.close()

    @property
    def n_dropped(self) -> int:
        return sum(self.dropped.values())

    # -- loop-thread hooks (never block) -------------------------------------------------------
    def tap(self, events: np.ndarray, labels: np.ndarray | None) -> None:
        """The pipeline's ``event_tap``: copies the chunk (its arrays live only during the
        call). With a view process, into the shared ring (two memcpys, nothing allocated;
        no room: dropped, counted); else as ``tobytes`` into the queue (0.1 us for 100
        events; ``ndarray.copy`` of the 13-byte unaligned event record takes ~4 us)."""
        ring = self._ring
        if ring is not None:
            n = len(events)
            if ring.p + n > ring.end and not self._room(ring, n):
                self.dropped["events"] += 1
                return
            try:
                ring.write_events(events)
            except (BufferError, ValueError):  # (a strided view: made contiguous)
                ring.write_events(np.ascontiguousarray(events))
            labelled = self._labelled
            if labelled is None:  # (a pipeline labels every chunk or none)
                labelled = self._labelled = labels is not None
            if labelled:
                if labels is None:  # (flat, if one chunk lacks them)
                    ring.write_labels(bytes(n))
                else:
                    try:
                        ring.write_labels(labels)
                    except (BufferError, ValueError):
                        ring.write_labels(np.ascontiguousarray(labels))
            ring.p += n
            return
        qs, labels_q, _ = self._round  # (read once: a hook never mixes two rounds)
        q = qs["events"]
        if len(q) >= self.queue_size:
            self.dropped["events"] += 1
            return
        if self._labelled is None:
            self._labelled = labels is not None
        # (two appends: a concatenation would copy again, p99 3.3 us against 0.6 us; the
        # labels go after the events, so the sender takes as many of each as there are labels)
        q.append(events.tobytes())
        if self._labelled:  # (a pipeline labels every chunk or none; flat if one lacks them)
            labels_q.append(labels.tobytes() if labels is not None else bytes(len(events)))
        if not self.threaded:
            self._now()

    def _room(self, ring: RingWriter, n: int) -> bool:
        """(Tap, rare) room for ``n`` events: a wrap to the ring's start, which the idle
        thread must not see half done; if it is flushing just now, the chunk is dropped
        rather than waited for."""
        if not self._flush_lock.acquire(blocking=False):
            return False
        try:
            return ring.room(n)
        finally:
            self._flush_lock.release()

    def step(self, result: Any) -> None:
        """A :class:`~evslip.runtime.pipeline.StepResult` (see the module docstring: its
        columns stay valid, so only their range is queued)."""
        block, floats, a, b = result.columns()
        special = result.thresholds or result.commands or result.stage_changes
        if a != b or special:
            qs, _, n_windows = self._round
            if n_windows[0] >= self.queue_size:
                self.dropped["windows"] += 1
            else:
                n_windows[0] += 1
                q = qs["windows"]
                if block is not self._block:
                    self._block = block
                    q.append((block, floats, result.window_us))
                    q.append(result if special else (a << 32) | b)
                elif special:
                    q.append(result)
                elif q and type(last := q[-1]) is int and last & 0xFFFFFFFF == a:
                    q[-1] = last + (b - a)  # (extends the range ending where this starts)
                else:
                    q.append((a << 32) | b)
                if not self.threaded:
                    self._now()
        if self._outbox is not None:
            self._tick()

    def _step_range(self, result: Any) -> None:
        """(View process) :meth:`step` as the loop's thread runs it per window: the step's
        columns extend the range since the last take (one store); a new block, thresholds,
        commands or stage changes (a few per run) go to the window queue as before. Then the
        hand-over's next step, if one is due: the clock is read, nothing more, on the other
        windows."""
        block, floats, a, b = result.columns()
        if block is not self._block or result.thresholds or result.commands \
                or result.stage_changes or a != self._hi:
            self._mark(result, block, floats, a, b)
        else:
            self._hi = b
        now = self._last_step = time.monotonic()
        if self._busy or now >= self._next_flush:
            self._tick(now)

    def _mark(self, result: Any, block: Any, floats: Any, a: int, b: int) -> None:
        """(Loop's thread, rare) close the range so far into the window queue, then queue
        what this step brings: a new block's announcement, the step itself if it carries
        thresholds, commands or stage changes, or the start of a new range. Waits for the
        idle thread's flush step if it is in one (at most one step: it releases the lock
        between them)."""
        with self._flush_lock:
            special = result.thresholds or result.commands or result.stage_changes
            if a == b and not special:
                return
            self._close_range()
            q = self._round[0]["windows"]
            if block is not self._block:
                self._block = block
                if q and isinstance(q[-1], tuple):  # (a block none of whose columns went)
                    q.pop()
                q.append((block, floats, result.window_us))
            if special:  # (its columns go with it: kept, never dropped)
                q.append(result)
                self._lo = self._hi = b
            else:
                self._lo, self._hi = a, b

    def _close_range(self) -> None:
        """(Under the flush lock) the columns ``[_lo, _hi)`` into the current round's window
        queue, as many as it still takes (``queue_size`` windows a round; the rest dropped,
        counted: the view is behind)."""
        lo, hi = self._lo, self._hi
        self._lo = hi
        if hi <= lo:
            return
        qs, _, n_windows = self._round
        room = max(0, self.queue_size - n_windows[0])
        if hi - lo > room:
            self.dropped["windows"] += hi - lo - room
            hi = lo + room
            if hi == lo:
                return
        n_windows[0] += hi - lo
        qs["windows"].append((lo << 32) | hi)

    def _tick(self, now: float | None = None) -> None:
        """(Loop's thread, after a window's result: the next window is not due yet unless the
        loop is behind.) Write on what is pending, or hand over a batch when one is due.
        ``now``: the clock the caller has just read (it is read here otherwise)."""
        if now is None:
            now = self._last_step = time.monotonic()
        outbox = self._outbox  # (read once: a failing write elsewhere sets it to None)
        if outbox is None or (not outbox.pending and self._prepared is None
                              and now < self._next_flush):
            return
        if not self._flush_lock.acquire(blocking=False):
            return  # (the idle thread is flushing)
        try:
            self._flush(now)
        finally:
            self._flush_lock.release()

    def _flush(self, now: float) -> None:
        """One step of handing over a batch, after a window's result: take the queued round
        (due once per ``flush_s``), or encode it, or write up to :data:`PUMP_BYTES` of it.
        Each step stays well under the 0.5 ms between windows, so in real time no window
        waits for it (the whole at once, ~0.3-0.6 ms of cold-cache Python at 200 k ev/s,
        delayed the next windows), and few windows carry one, so replays as fast as possible
        keep their p99 (what counts is the share of windows that do the view's work, not its
        total: that is the kernel's copy of the bytes, wherever it runs). No second thread
        of this process takes the interpreter from the loop (a sender thread did, and the
        switches added ~70 us to the real-time p99). A batch waits while the previous one is
        still being written (the view is behind): the queues then fill and drop, counted;
        the loop does not wait."""
        outbox = self._outbox
        if outbox is None:  # (it failed: nothing more is handed over)
            return
        try:
            if outbox.pending:
                outbox.pump(PUMP_BYTES)
            elif self._prepared is not None:
                outbox.put(_frames(*_encode_batch(self._prepared)))
                self._prepared = None
            elif now >= self._next_flush:
                self._next_flush = now + self.flush_s
                if self._ring is not None:  # (what the view has read is free again)
                    self._ring.poll()
                self._prepared = self._payload()
            self._busy = bool(outbox.pending) or self._prepared is not None
        except Exception as exc:  # the view process is gone (OSError), or the view's own code
            # failed: the loop goes on, the view stops (reported at close)
            self.error = self.error or exc
            self._outbox = None
            self._busy = False
            self._round, self._retired = _new_round(), None

    def _rows(self, kind: str, rows: np.ndarray | None) -> None:
        if rows is None or not len(rows):
            return
        q = self._round[0][kind]
        if len(q) >= self.queue_size:
            self.dropped[kind] += 1
            return
        if kind not in self._dtypes:
            self._dtypes[kind] = rows.dtype
        q.append(rows.tobytes())
        if not self.threaded:
            self._now()

    def wrench(self, rows: np.ndarray | None) -> None:
        """F/T rows (:data:`~evslip.io.rosbag.WRENCH_DTYPE`)."""
        self._rows("ft", rows)

    def truth(self, rows: np.ndarray | None) -> None:
        """Simulator truth rows (:data:`evslip.sim.truth.TRUTH_DTYPE`)."""
        self._rows("truth", rows)

    # -- the sender ------------------------------------------------------------------------------
    def _now(self) -> None:
        """(Not threaded) send what was just queued."""
        _apply(self._payload(now=True), self.logger)

    def _payload(self, *, finish: bool = False, now: bool = False) -> dict[str, Any]:
        """What was queued, as raw pieces: here only the window ranges are sliced (a copy per
        contiguous range), the byte pieces go as they are (gathered writes, no join), the
        view process (:func:`_cook`) builds the arrays, so the loop's interpreter is busy for
        the view as briefly as can be. A threaded view sends the
        round it retired at its previous flush (0.25 s later than it was queued); ``finish``
        and ``now`` (not threaded) take the current round too."""
        if self.in_process:  # (the steps' range so far, into the round it belongs to)
            self._close_range()
        current, self._round = self._round, _new_round()
        rounds = [r for r in (self._retired,) if r is not None]
        if finish or now or not self.threaded:
            rounds.append(current)
            self._retired = None
        else:
            self._retired = current
        parts: dict[str, list] = {"events": [], "labels": [], "windows": [], "ft": [],
                                  "truth": []}
        for qs, labels, _ in rounds:  # (the pieces as they are: joined in the view process)
            for kind, q in qs.items():
                parts[kind] += q
            parts["labels"] += labels
        blocks, thresholds, commands = self._window_pieces(parts["windows"])
        ring = None
        if self._ring is not None:  # (events up to now: their bytes are in the ring already)
            segments, end = self._ring.take()
            ring = (segments, end, bool(self._labelled))
        return {"truth": (parts["truth"], self._dtypes.get("truth")), "ring": ring,
                "ft": (parts["ft"], self._dtypes.get("ft")),
                "events": (parts["events"], parts["labels"] if self._labelled else None),
                "blocks": blocks, "thresholds": thresholds, "commands": commands,
                "finish": finish, "dropped": self.n_dropped}

    def _window_pieces(self, items: list[Any]) -> tuple[list, list, list]:
        """The window queue's items as column blocks (contiguous ranges merged: one copy for
        many windows), thresholds and sent commands."""
        blocks: list[tuple[np.ndarray, np.ndarray, int]] = []
        thresholds: list[ThresholdRow] = []
        commands: list[tuple[int, float]] = []
        cur = self._sender_block
        lo = hi = -1

        def close_range() -> None:
            if hi > lo >= 0:
                out, floats, w = cur
                blocks.append((out[:, lo:hi].copy(), floats[:, lo:hi].copy(), w))

        for item in items:
            if isinstance(item, tuple):  # a new window block
                close_range()
                cur, lo, hi = item, -1, -1
                continue
            if isinstance(item, int):
                a, b = item >> 32, item & 0xFFFFFFFF
            else:  # a StepResult with thresholds / commands / stage changes
                a, b = item.columns()[2:]
                if item.thresholds:
                    ends = [c.t_us for c in item.stage_changes if c.previous == Stage.SAMPLING]
                    thresholds += _threshold_rows(item.thresholds, int(ends[-1]) if ends
                                                  else None, item)
                commands += [(c.t_us, c.force_pct) for c in item.commands if c.sent]
            if b == a:
                continue
            if a != hi:
                close_range()
                lo = a
            hi = b
        close_range()
        self._sender_block = cur
        return blocks, thresholds, commands

    def _work(self) -> None:
        """(Logging in this process) the sender thread: the Rerun calls every ``flush_s``."""
        try:
            while True:
                self._wake.wait(self.flush_s)  # (waiting: the interpreter is the loop's)
                stop = self._stop
                _apply(self._payload(finish=stop), self.logger)
                if stop:
                    break
        except BaseException as exc:  # the view dies, the loop goes on (reported at close)
            self.error = exc
            self._round, self._retired = _new_round(), None

    def _idle_flusher(self) -> None:
        """(View process) flushes while no window comes for two flush periods (a paused or
        ended stream), so the view shows the last windows; it sleeps otherwise: the loop's
        thread flushes."""
        while not self._stop:
            self._wake.wait(self.flush_s)
            if self._stop or self._outbox is None:
                continue
            for _ in range(64):  # (a few steps a period while the loop is idle)
                now = time.monotonic()
                if now - self._last_step <= 2 * self.flush_s:
                    break
                with self._flush_lock:  # (a step at a time: a window that comes waits
                    # for one at most, in the loop's rare path, :meth:`_mark`)
                    if self._outbox is None:
                        break
                    self._next_flush = min(self._next_flush, now)
                    self._flush(now)
                    if (self._outbox is not None and not self._outbox.pending
                            and self._prepared is None):
                        break

    def close(self, *, timeout_s: float = 60.0) -> dict[str, Any]:
        """Send what is queued, flush the recording (end the view process); returns
        ``{"dropped": {...}, "error": None or its text}``."""
        if not self.closed:
            self.closed = True
            if self.threaded and self._started:
                self._stop = True
                self._wake.set()
                self._thread.join(timeout_s)
                if sys.getswitchinterval() == VIEW_SWITCH_INTERVAL_S:  # (still ours)
                    sys.setswitchinterval(self._switch_before)
            else:  # not threaded, or never started: what is queued is handled here
                if self.logger is not None:
                    self.logger.pause = _no_pause
                if self.error is None and not self.in_process:
                    _apply(self._payload(finish=True), self.logger)
            if self._process is not None:
                sock = self._sock
                if self.priority == "idle":  # (else closing could wait for a CPU it never gets)
                    from evslip.viz.priority import lift

                    lift(self._process.pid)
                try:
                    with self._flush_lock:
                        outbox, self._outbox = self._outbox, None
                        if outbox is not None:  # what is pending, the rest, the end
                            if self._prepared is not None:
                                outbox.put(_frames(*_encode_batch(self._prepared)))
                                self._prepared = None
                            outbox.put(_frames(*_encode_batch(self._payload(finish=True))))
                            outbox.put(_frames({"type": "end"}))
                            outbox.drain(timeout_s)
                        else:  # (it failed earlier: just the end)
                            sock.settimeout(timeout_s)
                            _send_message(sock, {"type": "end"})
                except TimeoutError:
                    self.error = self.error or (f"the view process did not take the last "
                                                f"batch within {timeout_s:g} s")
                except (OSError, EOFError) as exc:  # it ended: its answer may still be there
                    self.error = self.error or exc
                except Exception as exc:  # (the view's own code failed: end it all the same)
                    self.error = self.error or exc
                    try:
                        sock.settimeout(timeout_s)
                        _send_message(sock, {"type": "end"})
                    except OSError:
                        pass
                try:
                    sock.settimeout(timeout_s)
                    error = _read_answer(sock, "done")["error"]
                    # (its error is the cause of a broken pipe on this side)
                    if error is not None and (self.error is None
                                              or isinstance(self.error, OSError)):
                        self.error = error
                except TimeoutError:
                    if self.error is None:
                        self.error = f"the view process did not finish within {timeout_s:g} s"
                except (OSError, EOFError, EventFormatError) as exc:
                    self.error = self.error or exc
                try:
                    self._process.wait(timeout_s)
                except subprocess.TimeoutExpired:
                    self._process.kill()
                    self._process.wait()
                sock.close()
            elif self.recording is not None:
                self.recording.flush()
            if self._ring is not None:  # (after the view process: it read the last ranges)
                ring, self._ring = self._ring, None
                ring.close()
        error = self.error
        return {"dropped": dict(self.dropped),
                "error": None if error is None else (error if isinstance(error, str)
                                                     else repr(error))}

    # -- wiring --------------------------------------------------------------------------------
    def attach_simulation(self, simulation: Any) -> None:
        """Forward the simulator's truth rows (actual force, true slip, marker) to the view:
        wraps this simulation's ``advance_to`` (an instance attribute; the class is not
        touched)."""
        inner = simulation.advance_to

        def advance_to(t_us: int):
            step = inner(t_us)
            self.truth(getattr(step, "truth_rows", None))
            return step

        simulation.advance_to = advance_to


def _yield() -> None:
    """Let the loop's thread have the interpreter if it waits for it (between the view's
    Rerun calls): otherwise it could wait up to the switch interval, 5 ms."""
    time.sleep(0)


def _no_pause() -> None:
    pass


def _concat(arrays: list[np.ndarray]) -> np.ndarray:
    return arrays[0] if len(arrays) == 1 else np.concatenate(arrays)


def _threshold_rows(thresholds: Iterable[Any], t_us: int | None, step: Any) -> list[ThresholdRow]:
    """Thresholds of a step: in force from the window after the calibration (the first window
    the step closed after the sampling stage; its end if none)."""
    rows = []
    for th in thresholds:
        t = t_us
        if t is None:
            t = int(step.counts.start_us[0]) if len(step) else 0
        rows.append(ThresholdRow(int(t), float(th.raw), float(th.edge), float(th.corner),
                                 float(th.sbias), float(th.floor)))
    return rows


class ViewedPipeline:
    """A :class:`~evslip.runtime.pipeline.Pipeline` whose steps also go to a :class:`RerunView`.

    It behaves as the pipeline (attributes are read from and written to it) but its
    :meth:`feed`, :meth:`advance_to` and :meth:`finish` hand every result to the view, and
    :meth:`close` closes the view after the pipeline (so a Ctrl-C in
    :func:`evslip.runtime.runner.run` still flushes the view). See :func:`watch`.
    """

    __slots__ = ("_pipeline", "_view", "view_report", "_feed", "_step")

    def __init__(self, pipeline: Any, view: RerunView) -> None:
        object.__setattr__(self, "_pipeline", pipeline)
        object.__setattr__(self, "_view", view)
        object.__setattr__(self, "view_report", None)
        # (looked up once: this runs every window)
        object.__setattr__(self, "_feed", pipeline.feed)
        object.__setattr__(self, "_step", view.step)

    def __getattr__(self, name: str) -> Any:
        return getattr(self._pipeline, name)

    def __setattr__(self, name: str, value: Any) -> None:
        setattr(self._pipeline, name, value)

    @property
    def pipeline(self) -> Any:
        return self._pipeline

    @property
    def view(self) -> RerunView:
        return self._view

    def feed(self, events: np.ndarray, *, until_us: int | None = None,
             wrench: np.ndarray | None = None) -> Any:
        step = self._feed(events, until_us=until_us, wrench=wrench)
        if wrench is not None:
            self._view.wrench(wrench)
        self._step(step)
        return step

    def advance_to(self, t_us: int) -> Any:
        from evslip.core import EVENT_DTYPE

        return self.feed(np.zeros(0, dtype=EVENT_DTYPE), until_us=int(t_us))

    def finish(self) -> Any:
        step = self._pipeline.finish()
        self._view.step(step)
        return step

    def close(self, status: str = "complete") -> dict[str, Any]:
        summary = self._pipeline.close(status)
        if self.view_report is None:
            object.__setattr__(self, "view_report", self._view.close())
        return summary


def watch(pipeline: Any, view: RerunView) -> ViewedPipeline:
    """Attach ``view`` to ``pipeline``: its ``event_tap`` (which must be free) and its steps.

    Returns the :class:`ViewedPipeline` to run instead of the pipeline (e.g. with
    :func:`evslip.runtime.runner.run`)."""
    if pipeline.event_tap is not None:
        raise ConfigError("the pipeline already has an event_tap; the view needs it")
    pipeline.event_tap = view.tap
    return ViewedPipeline(pipeline, view)


def view_run(pipeline: Any, source: Any, target: Any, *, span_ms: float = 20.0,
             queue_size: int = 8192, low_priority: bool = True) -> ViewedPipeline:
    """The live view of ``pipeline`` run on ``source`` (``evslip run --view``): a threaded
    :class:`RerunView` on ``target`` (a :class:`Destination`: a view process; or a recording
    stream: a thread), with the simulator's truth when the source is the simulator (its camera
    for the marker, its gripper for the actual force). Returns the :class:`ViewedPipeline` to
    run; its ``close`` closes the view."""
    sim = getattr(source, "simulation", None)
    scenario = getattr(sim, "scenario", None)
    view = RerunView(target, source.geometry, window_us=pipeline.task.window_us,
                     span_ms=span_ms, queue_size=queue_size,
                     origin_us=getattr(source, "start_us", 0) if sim is not None else None,
                     gripper=getattr(scenario, "gripper", None),
                     camera=getattr(sim, "camera", None) if sim is not None else None,
                     marker_size_mm=getattr(scenario, "marker_size_mm", None),
                     low_priority=low_priority)
    if sim is not None:
        view.attach_simulation(sim)
    return watch(pipeline, view)


def open_destination(*, save: str | os.PathLike[str] | None = None, web: bool = False,
                     name: str = "evslip", truth: bool = False
                     ) -> tuple[Destination, WebViewer | None]:
    """The :class:`Destination` of a live view and the :class:`WebViewer` it needs (started
    and ready; ``None`` without ``web``): an .rrd file (``save``), the web viewer, or, with
    neither, the native viewer (spawned by the view process; needs a display)."""
    viewer = None
    if web:
        viewer = WebViewer()
        try:
            viewer.wait_ready()
        except BaseException:
            viewer.stop()
            raise
    destination = Destination(save=None if save is None else os.fspath(save),
                              web_url=None if viewer is None else viewer.grpc_url,
                              spawn=not (save or web), name=name, truth=truth)
    return destination, viewer


def start_view(pipeline: Any, source: Any, *, save: str | os.PathLike[str] | None = None,
               web: bool = False, name: str = "evslip", span_ms: float = 20.0
               ) -> tuple[ViewedPipeline, WebViewer | None]:
    """:func:`open_destination` then :func:`view_run` (``evslip run --view``, the ROS nodes'
    ``view`` parameter): the :class:`ViewedPipeline` to run and the web viewer (``None``
    unless ``web``; the caller stops it). The view process has opened its destination when
    this returns; if it cannot, the web viewer is stopped and the error raised."""
    truth = getattr(source, "simulation", None) is not None
    destination, viewer = open_destination(save=save, web=web, name=name, truth=truth)
    try:
        watched = view_run(pipeline, source, destination, span_ms=span_ms)
    except BaseException:
        if viewer is not None:
            viewer.stop()
        raise
    return watched, viewer


def web_viewer_message(viewer: WebViewer) -> str:
    """Where the web viewer is, and the ``ssh -L`` line to reach it from another machine."""
    return (f"web viewer: {viewer.url}\n(served on 127.0.0.1 only; from another machine use "
            f"'ssh -L {viewer.web_port}:127.0.0.1:{viewer.web_port} -L {viewer.grpc_port}:"
            f"127.0.0.1:{viewer.grpc_port} HOST')")


def view_report_text(report: Mapping[str, Any] | None,
                     save: str | os.PathLike[str] | None = None) -> str:
    """One line on a closed view (:attr:`ViewedPipeline.view_report`): items dropped, its
    error, the file it saved."""
    report = report or {}
    dropped = report.get("dropped") or {}
    n = sum(dropped.values())
    return (f"view: {n} item(s) dropped" + (f" ({dict(dropped)})" if n else "")
            + (f"; the view failed: {report['error']}" if report.get("error") else "")
            + (f"; saved to {os.fspath(save)}" if save else ""))


# -- offline: recordings, run logs, simulator folders ------------------------------------------
def detection_rows(result: Any) -> np.ndarray:
    """:func:`evslip.detection.pipeline.detect`'s windows as run-log window rows: stage
    SAMPLING inside the sampling interval, MONITORING from its end (the judged windows), IDLE
    before; force, processing and latency unknown (NaN)."""
    w, d = result.windows, result.decisions
    n = w.n_windows
    rows = np.zeros(n, dtype=WINDOW_DTYPE)
    rows["start_us"] = w.start_us
    rows["end_us"] = w.start_us + result.window_us
    for name in ("raw", "edge", "corner", "on", "off"):
        rows[name] = getattr(w, name)
    s0, s1 = result.sampling_us
    end = w.start_us + result.window_us
    stage = np.full(n, int(Stage.IDLE), dtype=np.uint8)
    stage[(w.start_us >= s0) & (end <= s1)] = int(Stage.SAMPLING)
    stage[w.start_us >= s1] = int(Stage.MONITORING)
    rows["stage"] = stage
    rows["slip"] = d.slip
    rows["s_raw"], rows["s_edge"], rows["s_corner"] = d.s_raw, d.s_edge, d.s_corner
    rows["force_pct"] = np.nan
    rows["processing_us"] = np.nan
    rows["latency_us"] = np.nan
    return rows


def _log_events(logger: _Logger, chunks: Iterable[np.ndarray], labels: np.ndarray | None
                ) -> None:
    """Log consecutive event chunks, each with its slice of ``labels`` (one per event of all
    the chunks, or ``None``; a recording read twice must give the same events both times)."""
    start = 0
    for chunk in chunks:
        n = len(chunk)
        logger.events(chunk, None if labels is None else labels[start:start + n])
        start += n
    if labels is not None and start != len(labels):
        raise EventFormatError(f"{len(labels)} labels for {start} events (a recording read "
                               "again must give the events it gave the first time)")


def _array_chunks(events: np.ndarray, chunk: int = 1 << 20) -> Iterable[np.ndarray]:
    return (events[a:a + chunk] for a in range(0, len(events), chunk))


def log_detection(recording: Any, events: Any, result: Any, *, span_ms: float = 20.0,
                  wrench: np.ndarray | None = None) -> None:
    """Log a recording and its detection (events with their labels, counts, thresholds,
    slip, F/T). ``events``: the recording's events (an :class:`~evslip.core.EventArray` or
    an array), or an open reader, read chunk by chunk (``result`` must then hold the labels
    of an approach that uses them: ``detect(..., keep_labels=True)``)."""
    chunks = None
    if hasattr(events, "read_all") and hasattr(events, "__iter__"):  # a reader: streamed
        chunks = events
    else:
        ev = events.events if hasattr(events, "events") else np.asarray(events)
    geometry = getattr(events, "geometry", None)
    if geometry is None:
        from evslip.core import DAVIS240C

        geometry = DAVIS240C
    logger = _Logger(recording, geometry, window_us=result.window_us,
                     span_us=max(1, round(span_ms * 1000)), origin_us=int(result.origin_us))
    th = result.thresholds
    logger.thresholds_from([ThresholdRow(int(result.sampling_us[1]), th.raw, th.edge, th.corner,
                                         th.sbias, th.floor)])
    _log_events(logger, _array_chunks(ev) if chunks is None else chunks, result.labels)
    logger.windows(detection_rows(result))
    if wrench is not None:
        logger.wrench(wrench)
    logger.finish()
    recording.flush()


def log_runlog(recording: Any, log: Any, *, events: Any = None, labels: np.ndarray | None = None,
               span_ms: float = 20.0) -> None:
    """Log a run log (:class:`~evslip.runtime.runlog.RunLog`): windows, thresholds, stages,
    slip, commands, F/T; the events only if given (a run log holds none)."""
    if log.windows.size == 0 and log.wrench.size == 0:
        raise EventFormatError("the run log holds no window and no F/T sample", path=log.path)
    geometry = SensorGeometry(log.width or 240, log.height or 180)
    # the origin of the live view: the simulator's time 0, else the first window (which starts
    # at the first event)
    if (log.source or {}).get("format") == "simulation":
        origin = 0
    else:
        origin = (int(log.windows["start_us"][0]) if log.windows.size
                  else int(log.wrench["t"][0]))
    logger = _Logger(recording, geometry, window_us=log.window_us or 500,
                     span_us=max(1, round(span_ms * 1000)), origin_us=origin)
    logger.thresholds_from(ThresholdRow(int(r["t_us"]), float(r["raw"]), float(r["edge"]),
                                        float(r["corner"]), float(r["sbias"]), float(r["floor"]))
                           for r in log.thresholds)
    if events is not None:
        ev = events.events if hasattr(events, "events") else events
        _log_events(logger, _array_chunks(ev), labels)
    logger.windows(log.windows)
    sent = log.commands[log.commands["status"] != 1] if log.commands.size else log.commands
    logger.commands(sent["t_us"], sent["force_pct"])
    logger.wrench(log.wrench)
    logger.finish()
    recording.flush()


@dataclass(frozen=True)
class SimFolder:
    """What :func:`read_sim_folder` found in an ``evslip simulate`` output folder."""

    path: str
    events: Any  # EventArray
    truth: dict
    truth_rows: np.ndarray
    wrench: np.ndarray
    sampling_s: float
    gripper: Any
    marker_size_mm: float | None
    camera: Any  # (PlaneCamera: the marker's outline) or None


@dataclass(frozen=True)
class PlaneCamera:
    """The simulated camera as ``truth.json`` describes it: the marker plane seen at
    ``mm_per_pixel``, the optical axis at the sensor centre (:class:`evslip.sim.camera.
    PinholeCamera`'s default)."""

    mm_per_pixel: float
    cx: float
    cy: float

    def project(self, x_mm, y_mm):
        return (self.cx + np.asarray(x_mm) / self.mm_per_pixel,
                self.cy + np.asarray(y_mm) / self.mm_per_pixel)


def is_sim_folder(path: str | os.PathLike[str]) -> bool:
    p = Path(os.fspath(path))
    return p.is_dir() and (p / "events.h5").is_file() and (p / "truth.npz").is_file()


def read_sim_folder(path: str | os.PathLike[str]) -> SimFolder:
    """Read ``events.h5``, ``truth.json`` and ``truth.npz`` of a simulator output folder."""
    from evslip.io import read_events
    from evslip.sim.gripper import GripperParams

    p = Path(os.fspath(path))
    if not is_sim_folder(p):
        raise ConfigError(f"{p} is not an 'evslip simulate' output folder (events.h5 and "
                          "truth.npz expected)")
    events = read_events(p / "events.h5")
    truth: dict = {}
    if (p / "truth.json").is_file():
        with open(p / "truth.json", encoding="utf-8") as fh:
            truth = json.load(fh)
    with np.load(p / "truth.npz", allow_pickle=False) as z:
        truth_rows, wrench = z["truth"], z["wrench"]
    scenario = truth.get("scenario_config") or {}
    sampling_s = (float(truth["sampling_us"][1]) * 1e-6
                  if isinstance(truth.get("sampling_us"), list) and len(truth["sampling_us"]) == 2
                  else float(scenario.get("sampling_s", 1.0)))
    gripper = None
    params = scenario.get("gripper")
    if isinstance(params, Mapping):
        try:
            gripper = GripperParams(**params)
        except (TypeError, ConfigError):
            gripper = None
    size = scenario.get("marker_size_mm")
    cam = truth.get("camera") or {}
    camera = None
    if isinstance(cam.get("mm_per_pixel"), (int, float)) and cam["mm_per_pixel"] > 0:
        g = events.geometry
        camera = PlaneCamera(float(cam["mm_per_pixel"]), g.width / 2.0, g.height / 2.0)
    return SimFolder(str(p), events, truth, truth_rows, wrench, sampling_s, gripper,
                     None if size is None else float(size), camera)


def log_sim_folder(recording: Any, folder: SimFolder, result: Any, *,
                   span_ms: float = 20.0) -> None:
    """Log a simulator output folder: its detection (as :func:`log_detection`) plus the truth
    (true slip, displacement, actual force, the marker's outline)."""
    events = folder.events
    logger = _Logger(recording, events.geometry, window_us=result.window_us,
                     span_us=max(1, round(span_ms * 1000)), origin_us=0,
                     gripper=folder.gripper, camera=folder.camera,
                     marker_size_mm=folder.marker_size_mm)
    th = result.thresholds
    logger.thresholds_from([ThresholdRow(int(result.sampling_us[1]), th.raw, th.edge, th.corner,
                                         th.sbias, th.floor)])
    episodes = folder.truth.get("slip_episodes")
    logger.truth(folder.truth_rows, episodes if isinstance(episodes, list) else None)
    _log_events(logger, _array_chunks(events.events), result.labels)
    logger.windows(detection_rows(result))
    logger.wrench(folder.wrench)
    logger.finish()
    recording.flush()


def screenshot(rrd: str | os.PathLike[str], png: str | os.PathLike[str], *, time_s: float,
               size: tuple[int, int] = (1600, 900), load_s: float = 15.0) -> None:
    """A PNG of ``rrd`` in the native viewer, headless (no display; a Vulkan driver is needed,
    e.g. Mesa's lavapipe: ``apt-get install mesa-vulkan-drivers``), with the time cursor at
    ``time_s`` (seconds on the ``time`` timeline), paused. ``load_s``: time given to the
    viewer to load the file (a software rasterizer is slow). Used for docs/view_lift_slip.png;
    not by the tests."""
    rr = _rr()
    exe = rerun_executable()  # (the venv's, also when it is not on PATH)
    viewer = rr.Viewer.spawn(headless=True, port=free_port(), hide_welcome_screen=True,
                             executable_path=exe,
                             extra_args=["--window-size", f"{size[0]}x{size[1]}"])
    try:
        viewer.open(os.fspath(rrd))
        time.sleep(load_s)
        viewer.set_time(timeline="time", duration=float(time_s), play_state="paused")
        time.sleep(min(5.0, load_s))
        viewer.save_screenshot(os.fspath(png))
    finally:
        viewer.quit()


# -- reading a view back (tests, checks) ---------------------------------------------------------
def read_rrd_scalars(path: str | os.PathLike[str]) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """The scalar series of an .rrd file, read with Rerun's own reader:
    ``{entity: (time_us, values)}`` (``time`` timeline, microseconds from the origin), sorted
    by time."""
    _rr()
    from rerun.chunk import RrdReader

    parts: dict[str, list[tuple[np.ndarray, np.ndarray]]] = {}
    for chunk in RrdReader(os.fspath(path)).stream():
        if chunk.is_static or "time" not in chunk.timeline_names:
            continue
        batch = chunk.to_record_batch()
        if "Scalars:scalars" not in batch.schema.names:
            continue
        t = batch.column("time").cast("int64").to_numpy()  # duration[ns]
        values = batch.column("Scalars:scalars").flatten().to_numpy()
        parts.setdefault(chunk.entity_path.lstrip("/"), []).append((t // 1000, values))
    out = {}
    for entity, items in parts.items():
        t = np.concatenate([a for a, _ in items])
        v = np.concatenate([b for _, b in items])
        order = np.argsort(t, kind="stable")
        out[entity] = (t[order], v[order])
    return out


def read_rrd_states(path: str | os.PathLike[str]) -> dict[str, list[tuple[int, str]]]:
    """The StateChange lanes of an .rrd file: ``{entity: [(time_us, state), ...]}``."""
    _rr()
    from rerun.chunk import RrdReader

    out: dict[str, list[tuple[int, str]]] = {}
    for chunk in RrdReader(os.fspath(path)).stream():
        if chunk.is_static or "time" not in chunk.timeline_names:
            continue
        batch = chunk.to_record_batch()
        name = "StateChange:state"
        if name not in batch.schema.names:
            continue
        t = batch.column("time").cast("int64").to_numpy() // 1000
        states = batch.column(name).to_pylist()
        lane = out.setdefault(chunk.entity_path.lstrip("/"), [])
        lane.extend((int(a), (s[0] if s else "")) for a, s in zip(t, states, strict=True))
    for lane in out.values():
        lane.sort(key=lambda item: item[0])
    return out


def read_rrd_images(path: str | os.PathLike[str], entity: str = "events"
                    ) -> list[tuple[int, np.ndarray]]:
    """The event images of an .rrd file: ``[(time_us, class-id image), ...]``."""
    _rr()
    from rerun.chunk import RrdReader

    out = []
    for chunk in RrdReader(os.fspath(path)).stream():
        if chunk.is_static or chunk.entity_path.lstrip("/") != entity:
            continue
        batch = chunk.to_record_batch()
        if "SegmentationImage:buffer" not in batch.schema.names:
            continue
        t = batch.column("time").cast("int64").to_numpy() // 1000
        buffers = batch.column("SegmentationImage:buffer").to_pylist()
        formats = batch.column("SegmentationImage:format").to_pylist()
        for a, buf, fmt in zip(t, buffers, formats, strict=True):
            f = fmt[0]
            img = np.frombuffer(bytes(buf[0]), dtype=np.uint8).reshape(f["height"], f["width"])
            out.append((int(a), img))
    out.sort(key=lambda item: item[0])
    return out


# -- evslip view PATH ----------------------------------------------------------------------------
@dataclass(frozen=True)
class DetectSettings:
    """The detection of ``evslip view`` for a recording or a simulator folder (as ``evslip
    detect``): approach, feature detector and preset, window, the sampling interval in seconds
    from the first event (``None``: the simulator's truth, else 0-1 s), bias and floor."""

    approach: str = "feature"
    detector: str = "harris"
    preset: str | None = "paper"
    window_us: int = 500
    sampling: tuple[float, float] | None = None
    sbias: float = 0.1
    floor: float = 1.0


def view_path(path: str | os.PathLike[str], recording: Any, *,
              settings: DetectSettings = DetectSettings(), span_ms: float = 20.0,
              reader_options: Mapping[str, Any] | None = None) -> dict[str, Any]:
    """Log what ``path`` holds into ``recording``: a simulator output folder, a run log, or any
    recording evslip reads (detected with ``settings``). Returns a summary
    (``kind``, and windows / episodes / thresholds where computed)."""
    from evslip.detection.pipeline import detect

    p = os.fspath(path)

    def run_detect(events, sampling, wrench=None, **kwargs):
        return detect(events, approach=settings.approach, detector=settings.detector,
                      preset=settings.preset, window_us=settings.window_us, sampling=sampling,
                      sbias=settings.sbias, floor=settings.floor, wrench=wrench, **kwargs)

    if os.path.isdir(p):
        folder = read_sim_folder(p)
        sampling = settings.sampling or (0.0, folder.sampling_s)
        result = run_detect(folder.events, sampling)
        log_sim_folder(recording, folder, result, span_ms=span_ms)
        return {"kind": "simulation", **_result_summary(result),
                "true_slip_onsets_us": list(folder.truth.get("slip_onsets_us") or [])}
    from evslip.runtime.runlog import is_runlog, read_runlog

    if is_runlog(p):
        log = read_runlog(p)
        log_runlog(recording, log, span_ms=span_ms)
        return {"kind": "runlog", "windows": int(log.windows.size),
                "episodes": int(log.episodes.size), "commands": int(log.commands.size),
                "status": log.status}
    from evslip.io import detect_format, open_events

    options = dict(reader_options or {})
    wrench = None
    if detect_format(p).startswith("rosbag"):
        from evslip.io.rosbag import read_wrench

        try:
            wrench = read_wrench(p)
        except EventFormatError:  # no (single) F/T topic: the view goes without
            wrench = None
        if wrench is not None and not len(wrench):
            wrench = None
    # Two passes, chunk by chunk (a recording need not fit in memory): the detection as
    # `evslip detect` streams it (keeping the labels, 1 byte per event), then the events again,
    # each chunk logged with its labels.
    with open_events(p, **options) as stream:
        result = run_detect(stream, settings.sampling or (0.0, 1.0), wrench, keep_labels=True)
    with open_events(p, **options) as stream:
        log_detection(recording, stream, result, span_ms=span_ms, wrench=wrench)
    return {"kind": "recording", **_result_summary(result)}


def _result_summary(result: Any) -> dict[str, Any]:
    th = result.thresholds
    return {"windows": int(result.windows.n_windows), "episodes": len(result.episodes),
            "slip_windows": int(np.count_nonzero(result.decisions.slip)),
            "thresholds": th.to_json(), "origin_us": int(result.origin_us)}
