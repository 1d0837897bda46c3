"""iniVation sources against the installed dv-processing 2.x: DV network streams on loopback
(a real ``dv.io.NetworkWriter`` in another process, fed from recordings, read by evslip), the
calls the camera and network sources make, and the camera-less open.

Run as a script, this file is that writer: ``python test_dv_sources.py PORT EVENTS.npy WIDTH
HEIGHT MODE [COMPRESSION]`` (see :func:`_writer_main`).
"""

from __future__ import annotations

import json
import os
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

dv = pytest.importorskip("dv_processing") if __name__ != "__main__" else None

#: Bound that only catches a hang (the machine may be loaded): nothing here is timed.
HANG_S = 120
REPO = Path(__file__).resolve().parents[2]
#: Events per packet the writer sends (a DAVIS sends ~1-10 ms packets; this is ~2 ms of the
#: recordings used here)
PACKET_EVENTS = 500
#: How long the ``linger`` writer stays connected after its last packet (seconds): a margin
#: for a reader held up after the run's warm-up (no result depends on it being short).
LINGER_S = 3.0


# --------------------------------------------------------------------------- the writer process

def _writer_main(argv: list[str]) -> None:
    """A DV network output: a ``dv.io.NetworkWriter`` on 127.0.0.1:PORT declaring a
    WIDTH x HEIGHT event stream (COMPRESSION: a ``dv.CompressionType`` name), sending the events of EVENTS.npy (evslip's dtype) in packets of
    :data:`PACKET_EVENTS`, each once the previous one has left its queue (so nothing is
    dropped for a slow client). It prints ``ready`` and waits for a line on stdin before sending
    (the reader is connected then). MODE ``end``: sends all, then exits (the connection
    closes) on a second line. MODE ``linger``: sends all, then exits :data:`LINGER_S` later.
    MODE ``pause``: sends the first half, then stays connected and silent until killed.
    MODE ``frames``: a frame stream instead (no events), connected until killed.

    Why the writer waits before closing: dv-processing's reader drops the packets it has
    received but not yet handed out when the connection closes, and the reader thread may be
    kept from taking them for a while (a test machine under load, a numba compilation holding
    the interpreter lock)."""
    import dv_processing as dvp

    port, path, width, height, mode = int(argv[0]), argv[1], int(argv[2]), int(argv[3]), argv[4]
    compression = argv[5] if len(argv) > 5 else "NONE"
    events = np.load(path)
    if mode == "frames":
        stream = dvp.io.Stream.FrameStream(0, "frames", "DAVIS_evslip_test", (width, height))
    else:
        stream = dvp.io.Stream.EventStream(0, "events", "DAVIS_evslip_test", (width, height))
    stream.setCompression(getattr(dvp.CompressionType, compression))
    try:
        writer = dvp.io.NetworkWriter("127.0.0.1", port, stream)
    except RuntimeError:  # the port was taken since the test found it free
        print("busy", flush=True)
        return
    print("ready", flush=True)
    if mode == "frames":
        time.sleep(HANG_S)
    sys.stdin.readline()
    stop = events.shape[0] // 2 if mode == "pause" else events.shape[0]
    for i in range(0, stop, PACKET_EVENTS):
        store = dvp.EventStore()
        for t, x, y, p in events[i:min(i + PACKET_EVENTS, stop)].tolist():
            store.push_back(t, x, y, bool(p))
        writer.writeEvents(store)
        while writer.getQueuedPacketCount():
            time.sleep(0.001)
    if mode == "pause":
        time.sleep(HANG_S)
    elif mode == "linger":
        time.sleep(LINGER_S)
    else:
        sys.stdin.readline()
    os._exit(0)


if __name__ == "__main__":
    _writer_main(sys.argv[1:])
    sys.exit(0)


# --------------------------------------------------------------------------- the tests

from evslip.core import DAVIS240C, SensorGeometry  # noqa: E402
from evslip.errors import ConfigError, SourceError  # noqa: E402
from evslip.io import read_events, write_events  # noqa: E402
from evslip.runtime import dv_sources  # noqa: E402
from evslip.runtime.dv_sources import (  # noqa: E402
    dv_events,
    dv_message,
    parse_dv_address,
    pick_dv_camera,
)
from evslip.runtime.pipeline import Pipeline  # noqa: E402
from evslip.runtime.runlog import RunLogWriter, read_runlog  # noqa: E402
from evslip.runtime.runner import run  # noqa: E402
from evslip.runtime.sources import DvCameraSource, DvNetworkSource, make_source  # noqa: E402
from evslip.runtime.stages import TaskScript  # noqa: E402
from runtime.helpers import commands_of, offline_reference, run_replay, windows_of  # noqa: E402
from runtime.synthetic import slip_recording  # noqa: E402

SYN_TASK = TaskScript(sampling_us=300_000, grasp_us=0, min_force_pct=5.0, max_force_pct=90.0,
                      edge_range=(0.0, 60.0), corner_range=(0.0, 10.0))
REAL_TASK = TaskScript(sampling_us=10_000, grasp_us=0, min_force_pct=5.0, max_force_pct=90.0)


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class Writer:
    """The writer process (see :func:`_writer_main`); killed after :data:`HANG_S` whatever
    happens, which closes its connection, so a reader waiting on it cannot hang the test."""

    def __init__(self, events: np.ndarray, tmp_path: Path, *, mode: str = "end",
                 geometry: SensorGeometry = DAVIS240C, compression: str = "NONE") -> None:
        path = tmp_path / f"writer-{mode}.npy"
        np.save(path, events)
        for _attempt in range(5):  # another process may take the free port first
            self.port = free_port()
            self.proc = subprocess.Popen(
                [sys.executable, "-u", __file__, str(self.port), str(path), str(geometry.width),
                 str(geometry.height), mode, compression],
                stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True, cwd=REPO)
            self.watchdog = threading.Timer(HANG_S, self.proc.kill)
            self.watchdog.daemon = True
            self.watchdog.start()
            answer = self.proc.stdout.readline().strip()
            if answer != "busy":
                break
            self.stop()
        assert answer == "ready", answer
        self.url = f"dv+tcp://127.0.0.1:{self.port}"

    def go(self) -> None:
        """Start sending (the first line); in mode ``end``, :meth:`close_when` ends it."""
        self.proc.stdin.write("go\n")
        self.proc.stdin.flush()

    def close_when(self, source, n_events: int) -> None:
        """Close the stream (mode ``end``) once ``source`` has taken ``n_events`` events from
        dv-processing (a thread; gives up after :data:`HANG_S`, and the test fails on it)."""
        def wait():
            deadline = time.monotonic() + HANG_S
            while source.n_received < n_events and time.monotonic() < deadline:
                time.sleep(0.01)
            self.proc.stdin.write("exit\n")
            self.proc.stdin.flush()

        threading.Thread(target=wait, daemon=True).start()

    def stop(self) -> None:
        self.watchdog.cancel()
        if self.proc.poll() is None:
            self.proc.kill()
        self.proc.wait(HANG_S)


@pytest.fixture
def writers():
    started = []

    def start(*args, **kwargs) -> Writer:
        w = Writer(*args, **kwargs)
        started.append(w)
        return w

    yield start
    for w in started:
        w.stop()


@pytest.fixture(scope="module")
def synthetic():
    return slip_recording(seed=3)


def _live_run(source, task, log_path):
    """``evslip run``'s loop on ``source``; also returns the events the pipeline accepted."""
    accepted = []
    pipeline = Pipeline(task, geometry=source.geometry,
                        log=RunLogWriter(log_path, window_us=task.window_us),
                        event_tap=lambda events, _labels: accepted.append(events.copy()))
    report = run(source, pipeline)
    pipeline.accepted = np.concatenate(accepted)
    return pipeline, report


def _same_runs(live, live_log, reference, reference_log):
    got, want = windows_of(read_runlog(live_log)), windows_of(read_runlog(reference_log))
    for name in want:
        assert got[name].tolist() == want[name].tolist(), name
    assert live.episodes == reference.episodes
    assert commands_of(live) == commands_of(reference)


# --- the network stream on loopback: same windows, episodes and commands as the replay

def test_network_stream_of_a_synthetic_slip_same_as_replay(synthetic, tmp_path, writers):
    res, commands = offline_reference(synthetic, SYN_TASK)
    assert len(res.episodes) == 1 and len(commands) == 2  # a slip and a command are there
    w = writers(synthetic.events, tmp_path)
    # no stall clock: a loaded machine pausing the writer must not close windows early
    source = DvNetworkSource("127.0.0.1", w.port, stall_timeout_s=None)
    assert source.geometry == synthetic.geometry
    assert source.metadata == {"format": "dv-network", "address": f"127.0.0.1:{w.port}",
                               "camera": "DAVIS_evslip_test"}
    w.go()
    w.close_when(source, synthetic.events.shape[0])
    live, report = _live_run(source, SYN_TASK, tmp_path / "live.h5")
    assert report.status == "complete"
    assert source.n_received == synthetic.events.shape[0]
    # every event, its time (DV's clock: no origin moved), place and polarity as written
    assert np.array_equal(live.accepted, synthetic.events)
    assert "writer closed the connection" in source.end_reason
    reference = run_replay(synthetic, SYN_TASK, log=RunLogWriter(tmp_path / "ref.h5"))
    reference.close()
    _same_runs(live, tmp_path / "live.h5", reference, tmp_path / "ref.h5")
    assert commands_of(live) == commands and live.episodes == res.episodes


def test_network_stream_of_a_real_recording_same_as_replay(shared_data, tmp_path, writers):
    ea = read_events(shared_data / "davis240c" / "shapes_rotation" / "events.txt")
    w = writers(ea.events, tmp_path)
    source = make_source(f"{w.url}?stall_timeout_s=none")
    assert isinstance(source, DvNetworkSource) and source.stall_timeout_s is None
    assert source.geometry == ea.geometry
    w.go()
    w.close_when(source, ea.events.shape[0])
    live, report = _live_run(source, REAL_TASK, tmp_path / "live.h5")
    assert report.status == "complete" and source.n_received == ea.events.shape[0]
    assert np.array_equal(live.accepted, ea.events)
    reference = run_replay(ea, REAL_TASK, log=RunLogWriter(tmp_path / "ref.h5"))
    reference.close()
    assert len(reference.episodes) >= 2
    _same_runs(live, tmp_path / "live.h5", reference, tmp_path / "ref.h5")


def test_the_ros_nodes_live_session_runs_on_a_network_stream(synthetic, tmp_path, writers):
    # LiveSession is the transport-agnostic core of the ROS nodes: a DvNetworkSource is a
    # QueueSource, so a node can run the loop on a DV stream and publish what it decides
    from evslip.runtime.runner import LiveSession

    w = writers(synthetic.events, tmp_path)
    source = DvNetworkSource("127.0.0.1", w.port, stall_timeout_s=None)
    told = []
    session = LiveSession(Pipeline(SYN_TASK, geometry=source.geometry), source,
                          on_step=lambda step: told.extend(step.commands)).start()
    w.go()
    w.close_when(source, synthetic.events.shape[0])
    session._thread.join(HANG_S)  # the worker ends with the stream
    summary = session.stop()
    reference = run_replay(synthetic, SYN_TASK)
    assert session.status == "complete" and summary["episodes"] == 1
    assert session.pipeline.episodes == reference.episodes
    assert commands_of(session.pipeline) == commands_of(reference)
    assert [(c.t_us, c.force_pct) for c in told] == commands_of(reference)


@pytest.mark.parametrize("compression", ["LZ4", "ZSTD"])
def test_compressed_streams_are_read(synthetic, tmp_path, writers, compression):
    events = synthetic.events[:3000]
    w = writers(events, tmp_path, compression=compression)
    source = DvNetworkSource("127.0.0.1", w.port, stall_timeout_s=None)
    w.go()
    w.close_when(source, events.shape[0])
    got = [p.events for p in source if p.events.size]
    assert np.array_equal(np.concatenate(got), events)
    source.close()


def test_evslip_run_on_a_network_stream_same_as_on_the_file(synthetic, tmp_path, writers,
                                                            capsys):
    from evslip.cli.main import main

    path = tmp_path / "slip.npy"
    write_events(path, synthetic)
    options = ["--sampling-s", "0.3", "--grasp-s", "0", "--min-force", "5", "--json"]
    assert main(["run", str(path), *options, "--quiet", "--log", str(tmp_path / "ref.h5")]) == 0
    want = json.loads(capsys.readouterr().out)
    w = writers(synthetic.events, tmp_path, mode="linger")
    proc = subprocess.Popen(
        [sys.executable, "-m", "evslip", "run", f"{w.url}?stall_timeout_s=none", *options,
         "--log", str(tmp_path / "live.h5")],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=REPO,
        env=dict(os.environ, PYTHONUNBUFFERED="1"))
    try:
        # the banner comes once the source is built (connected): then the writer may send
        lines = []
        while not (lines and lines[-1].startswith("evslip run: dv+tcp://")):
            lines.append(proc.stderr.readline())
            assert lines[-1], "".join(lines)  # the run ended before its banner
        w.go()
        out, err = proc.communicate(timeout=HANG_S)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert proc.returncode == 0, err
    got = json.loads(out)
    assert got["status"] == "complete" and got["episodes"] == 1 and got["commands"] == 2
    for key in ("windows", "slip_windows", "episodes", "commands", "force_pct"):
        assert got[key] == want[key], key
    live_log, ref_log = read_runlog(tmp_path / "live.h5"), read_runlog(tmp_path / "ref.h5")
    for name, values in windows_of(ref_log).items():
        assert windows_of(live_log)[name].tolist() == values.tolist(), name
    assert live_log.episode_list() == ref_log.episode_list()
    assert live_log.commands["force_pct"].tolist() == ref_log.commands["force_pct"].tolist()
    assert live_log.source["format"] == "dv-network"


# --- a writer that disappears, a silent writer, bad addresses

def test_a_silent_then_vanished_writer_stalls_then_ends(synthetic, tmp_path, writers):
    events = synthetic.events[:4000]
    w = writers(events, tmp_path, mode="pause", geometry=SensorGeometry(346, 260))
    source = DvNetworkSource("127.0.0.1", w.port, stall_timeout_s=0.02)
    # the stream's own resolution, not the recording's nor 240 x 180
    assert source.geometry == SensorGeometry(346, 260)
    w.go()
    half = events[:events.shape[0] // 2]
    got, advances, n = [], [], 0
    for packet in source:
        if packet.events.size:
            assert not advances, "events after the writer fell silent"
            got.append(packet.events)
            n += packet.events.size
        elif packet.until_us is not None and n == half.size:  # all sent: the writer is silent
            advances.append(packet.until_us)
            if len(advances) == 3:
                w.proc.kill()  # the writer disappears mid-stream: the iteration must end
    assert np.array_equal(np.concatenate(got), half)
    # the stall clock advanced time past the last event while the writer was silent
    assert len(advances) >= 3 and advances == sorted(advances)
    assert advances[0] > int(half["t"][-1]) and source.stalls >= len(advances)
    assert "writer closed the connection after 2000 events" in source.end_reason
    source.close()


def test_a_stream_without_events_is_refused(synthetic, tmp_path, writers):
    w = writers(synthetic.events[:10], tmp_path, mode="frames")
    with pytest.raises(SourceError, match=rf"127\.0\.0\.1:{w.port} carries no events"):
        make_source(w.url)


def test_refused_connection_names_the_address():
    port = free_port()  # nothing listens there
    with pytest.raises(SourceError, match=rf"127\.0\.0\.1:{port}: connection refused"):
        make_source(f"dv+tcp://127.0.0.1:{port}")


def test_unknown_host_is_a_clear_error():
    with pytest.raises(SourceError, match="unknown host 'no-such-host.invalid'"):
        make_source("dv+tcp://no-such-host.invalid:7777")


def test_a_host_name_is_resolved_for_the_reader(synthetic, tmp_path, writers):
    # dv.io.NetworkReader itself fails on a name ('Invalid argument'); the source resolves it
    w = writers(synthetic.events[:1000], tmp_path)
    with pytest.raises(RuntimeError):
        dv.io.NetworkReader("localhost", w.port)
    source = make_source(f"dv+tcp://localhost:{w.port}?stall_timeout_s=none")
    assert source.metadata["address"] == f"localhost:{w.port}"
    w.go()
    w.close_when(source, 1000)
    assert sum(p.events.size for p in source) == 1000
    source.close()


def test_a_server_that_never_answers_times_out():
    with socket.socket() as server:  # listens (the kernel accepts), never says anything
        server.bind(("127.0.0.1", 0))
        server.listen()
        port = server.getsockname()[1]
        with pytest.raises(SourceError, match=rf"127\.0\.0\.1:{port}: no answer within 0.3 s"):
            DvNetworkSource("127.0.0.1", port, connect_timeout_s=0.3)


@pytest.mark.parametrize("reply, message", [
    (b"HTTP/1.1 400 Bad Request\r\n\r\n", "does not speak DV's protocol"),
    (b"", "closed the connection without a stream header"),  # e.g. a writer's client limit
])
def test_a_server_that_is_not_a_dv_writer_is_refused(reply, message):
    server = socket.socket()
    server.bind(("127.0.0.1", 0))
    server.listen()
    port = server.getsockname()[1]

    def answer():
        conn, _ = server.accept()
        conn.sendall(reply)
        conn.close()

    t = threading.Thread(target=answer, daemon=True)
    t.start()
    try:
        with pytest.raises(SourceError, match=message):
            DvNetworkSource("127.0.0.1", port, connect_timeout_s=5.0)
    finally:
        t.join(HANG_S)
        server.close()


@pytest.mark.parametrize("spec, message", [
    ("dv+tcp://127.0.0.1", "HOST:PORT"),
    ("dv+tcp://:7777", "HOST:PORT"),
    ("dv+tcp://127.0.0.1:70000", "bad port"),
    ("dv+tcp://127.0.0.1:7777/events", "no path"),
    ("dv+tcp://127.0.0.1:7777?speed=2", "unknown option 'speed'"),
    ("dv+tcp://127.0.0.1:7777?stall_timeout_s=soon", "seconds or 'none'"),
    ("dv+tcp://127.0.0.1:7777?stall_timeout_s=0", "stall_timeout_s must be positive"),
])
def test_bad_stream_addresses_are_config_errors(spec, message):
    with pytest.raises(ConfigError, match=message):
        make_source(spec)


def test_address_parsing():
    assert parse_dv_address("dv+tcp://10.0.0.2:7777") == ("10.0.0.2", 7777, {})
    assert parse_dv_address("dv+tcp://[::1]:4040?stall_timeout_s=none") == \
        ("::1", 4040, {"stall_timeout_s": "none"})
    assert parse_dv_address("dv+tcp://dv-host.lan:7001/") == ("dv-host.lan", 7001, {})


# --- the calls the sources make, against the installed dv-processing

def test_dv_processing_has_the_calls_the_sources_make():
    assert "list[dv_processing.io.camera.USBDevice.DeviceDescriptor]" in \
        dv.io.camera.discover.__doc__
    assert "open(descriptor: dv_processing.io.camera.USBDevice.DeviceDescriptor" in \
        dv.io.camera.open.__doc__
    for attr in ("serialNumber", "cameraModel"):
        assert hasattr(dv.io.camera.USBDevice.DeviceDescriptor, attr)
    assert "NetworkReader, ipAddress: str, port:" in dv.io.NetworkReader.__init__.__doc__
    for cls in (dv.io.camera.CameraInputBase, dv.io.NetworkReader):
        for name in ("getEventResolution", "isEventStreamAvailable", "isRunning",
                     "getCameraName"):
            assert callable(getattr(cls, name)), (cls, name)
        assert "-> dv_processing.EventStore | None" in cls.getNextEventBatch.__doc__
    store = dv.EventStore()
    store.push_back(1_700_000_000_000_001, 3, 4, True)
    store.push_back(1_700_000_000_000_005, 345, 259, False)
    assert store.size() == 2
    raw = store.numpy()
    assert raw.dtype.names == ("timestamp", "x", "y", "polarity")
    events = dv_events(raw)
    assert events["t"].tolist() == [1_700_000_000_000_001, 1_700_000_000_000_005]
    assert events["x"].tolist() == [3, 345] and events["y"].tolist() == [4, 259]
    assert events["p"].tolist() == [1, 0]


def test_dv_errors_are_reduced_to_their_message():
    try:
        dv.io.camera.open("no-such-serial-number")
    except RuntimeError as exc:
        assert "Stacktrace" in str(exc)  # what the library says: location, message, trace
        assert dv_message(exc) == "Could not find device with given serial number"
    else:  # pragma: no cover
        pytest.fail("dv-processing opened a camera with a made-up serial number")
    with pytest.raises(RuntimeError) as info:
        dv.io.NetworkReader("127.0.0.1", free_port())
    assert dv_message(info.value) == "connect: Connection refused"


def test_no_camera_says_no_inivation_camera_was_found():
    if dv.io.camera.discover():  # pragma: no cover - a camera is attached
        pytest.skip("an iniVation camera is attached")
    with pytest.raises(Exception):  # noqa: B017 - the library's own, varying by version
        dv.io.camera.open()          # (2.1: an IndexError): why the source discovers first
    for make in (DvCameraSource, lambda: make_source("dv:"),
                 lambda: make_source("dv:DAVIS346_00000499")):
        with pytest.raises(SourceError, match="no iniVation camera found"):
            make()


def test_camera_choice_by_serial_or_dv_name():
    # discover()'s descriptors cannot be built without a camera: plain records with the two
    # attributes the choice reads (checked on the real class above)
    cams = [SimpleNamespace(serialNumber="00000499", cameraModel="CameraModel.DAVIS"),
            SimpleNamespace(serialNumber="DXA00093", cameraModel="CameraModel.DVXPLORER")]
    assert pick_dv_camera(cams) is cams[0]
    assert pick_dv_camera(cams, "DXA00093") is cams[1]
    assert pick_dv_camera(cams, "DAVIS346_00000499") is cams[0]
    with pytest.raises(SourceError, match=r"'123'.*DAVIS_00000499, DVXPLORER_DXA00093"):
        pick_dv_camera(cams, "123")
    with pytest.raises(SourceError, match="no iniVation camera found"):
        pick_dv_camera([], "")


def test_the_dv_package_is_imported_on_use():
    assert dv_sources.import_dv() is dv
