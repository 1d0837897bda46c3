"""The view process's messages: a strict-JSON header and raw buffers, never a pickle.

A real view process (``python -m evslip.viz.view_process``) on a real socket pair is sent a
pickle that would create a file if it were unpickled, and malformed batches: it refuses each
with an error naming the message, runs nothing (the file is never created) and exits 1. A
well-formed batch round-trips exactly (the encoder against the decoder, no process)."""

from __future__ import annotations

import json
import pathlib
import pickle
import socket
import subprocess
import sys

import numpy as np
import pytest

from evslip.core import EVENT_DTYPE, SensorGeometry
from evslip.errors import EventFormatError

pytest.importorskip("rerun")

from evslip.viz import rerun_view as rv  # noqa: E402

GEOM = SensorGeometry(24, 18)


class _Touch:
    """Unpickling this creates ``path`` (what a pickle-reading view process would run)."""

    def __init__(self, path: pathlib.Path) -> None:
        self.path = path

    def __reduce__(self):
        return (pathlib.Path.touch, (self.path,))


def _start():
    ours, theirs = socket.socketpair()
    process = subprocess.Popen([sys.executable, "-m", "evslip.viz.view_process",
                                str(theirs.fileno()), "--normal-priority"],
                               pass_fds=[theirs.fileno()], stdin=subprocess.DEVNULL,
                               stderr=subprocess.PIPE)
    theirs.close()
    ours.settimeout(60)
    return process, ours


def _answer(sock: socket.socket) -> dict:
    header, _ = rv._recv_message(sock, 0)
    return header


def _frame(data: bytes) -> bytes:
    """``data`` as one frame of the wire (its 8-byte length first)."""
    return rv._LENGTH.pack(len(data)) + data


def _exchange(*messages: bytes | dict) -> list[dict]:
    """Start a view process, send it ``messages`` (bytes as they are, a dict as a header
    without buffers), one answer read after each dict and after the last; it must exit 1."""
    process, conn = _start()
    answers = []
    try:
        for m in messages:
            if isinstance(m, dict):
                rv._send_message(conn, m)
                answers.append(_answer(conn))
            else:
                conn.sendall(_frame(m))
        answers.append(_answer(conn))
        assert process.wait(60) == 1
    finally:
        conn.close()
        if process.poll() is None:
            process.kill()
            process.wait()
    return answers


def test_a_pickle_is_refused_not_run(tmp_path):
    marker = tmp_path / "ran"
    (answer,) = _exchange(pickle.dumps(_Touch(marker)))
    assert answer["type"] == "ready"
    assert answer["error"].startswith("message 0: malformed view message: not a JSON header")
    assert not marker.exists()


def _init(tmp_path) -> dict:
    kwargs = dict(geometry=GEOM, window_us=500, span_us=20_000, origin_us=None, gripper=None,
                  camera=None, marker_size_mm=None)
    return rv._init_header(rv.Destination(save=str(tmp_path / "v.rrd")), kwargs)


@pytest.mark.parametrize("bad,reason", [
    (lambda marker: pickle.dumps(_Touch(marker)), "not a JSON header"),
    (lambda marker: b'{"type": "batch", "buffers": [NaN]}', "not a JSON header"),
    (lambda marker: b'{"type": "exec", "buffers": []}', "not an object with a type"),
    (lambda marker: b'{"type": "batch", "buffers": [4]}', "buffer 0 holds 3 bytes"),
    (lambda marker: json.dumps({
        "type": "batch", "buffers": [3], "finish": False, "dropped": 0, "blocks": [],
        "thresholds": [], "commands": [],
        "ft": {"buffer": 0, "dtype": "|O", "shape": [3]}}).encode(), "not one of plain numbers"),
], ids=["pickle", "nan", "type", "length", "object-dtype"])
def test_a_malformed_batch_ends_the_view_with_a_clear_error(tmp_path, bad, reason):
    marker = tmp_path / "ran"
    # (b"abc": a buffer, for the headers that announce one)
    ready, answer = _exchange(_init(tmp_path), bad(marker), b"abc")
    assert ready == {"type": "ready", "error": None, "priority": "normal", "buffers": []}
    assert answer["type"] == "done"
    assert answer["error"].startswith("message 1: malformed view message: ")
    assert reason in answer["error"]
    assert not marker.exists()


def test_read_answer_refuses_a_pickled_answer():
    ours, theirs = socket.socketpair()
    theirs.sendall(_frame(pickle.dumps(("done", None))))
    with pytest.raises(EventFormatError, match="not a JSON header"):
        rv._read_answer(ours, "done")
    ours.close()
    theirs.close()


def test_a_length_beyond_the_limits_is_refused_before_it_is_read():
    """A corrupt length never makes the reader allocate it: a header over MAX_HEADER_BYTES
    and a buffer over MAX_BUFFER_BYTES are refused from their length alone."""
    ours, theirs = socket.socketpair()
    theirs.sendall(rv._LENGTH.pack(rv.MAX_HEADER_BYTES + 1))
    with pytest.raises(EventFormatError, match="a header longer than"):
        rv._recv_message(ours, 3)
    header = json.dumps({"type": "batch", "buffers": [rv.MAX_BUFFER_BYTES + 1]}).encode()
    theirs.sendall(_frame(header))
    with pytest.raises(EventFormatError, match="'buffers' must be a list of byte lengths"):
        rv._recv_message(ours, 4)
    ours.close()
    theirs.close()


def test_the_outbox_never_waits_and_its_frames_arrive_whole_and_in_order():
    """The loop's side of the wire: with nobody reading, pump() writes what the socket takes
    (at most its limit per call) and returns False, never blocking; once the reader reads, a
    message with an 8 MiB buffer and a buffer gathered from pieces (never joined on the way
    out), then a second message, arrive whole and in order."""
    import threading

    ours, theirs = socket.socketpair()
    ours.settimeout(0.0)
    outbox = rv._Outbox(ours)
    big = np.arange(1 << 20, dtype=np.int64)  # 8 MiB: more than any socket buffer takes
    pieces = [b"ab", b"", b"cde", bytes(range(200))]
    outbox.put(rv._frames({"type": "batch", "n": 1}, [big, rv._Gathered(pieces)]))
    outbox.put(rv._frames({"type": "end"}))
    total = sum(len(f) for f in outbox.pending)
    assert outbox.pump(1000) is False  # (its limit)
    assert total - sum(len(f) for f in outbox.pending) == 1000
    assert outbox.pump() is False and outbox.pending  # (the socket's buffer is full)
    got: list = []

    def read() -> None:
        theirs.settimeout(60)
        got.append(rv._recv_message(theirs, 0))
        got.append(rv._recv_message(theirs, 1))

    reader = threading.Thread(target=read)
    reader.start()
    outbox.drain(60)
    reader.join(60)
    (h1, (b1, b2)), (h2, none) = got
    assert h1["n"] == 1 and h1["buffers"] == [big.nbytes, 205]
    assert h2["type"] == "end" and none == []
    assert np.array_equal(np.frombuffer(b1, dtype=np.int64), big)
    assert bytes(b2) == b"".join(pieces)
    assert not outbox.pending and outbox.pump() is True
    ours.close()
    theirs.close()


def test_a_batch_round_trips_through_its_header_and_buffers():
    """What the sender encodes, the view process decodes to the same batch: events and labels
    (through the shared ring), F/T rows (a structured dtype), window blocks, thresholds (NaN
    as null) and commands."""
    import os

    from evslip.io.rosbag import WRENCH_DTYPE
    from evslip.viz.event_ring import RingReader, RingWriter

    rng = np.random.default_rng(7)
    ev = np.zeros(50, dtype=EVENT_DTYPE)
    ev["t"] = np.sort(rng.integers(0, 10_000, 50))
    ev["x"], ev["y"] = rng.integers(0, 24, 50), rng.integers(0, 18, 50)
    lab = rng.integers(0, 3, 50).astype(np.int8)
    ft = np.zeros(4, dtype=WRENCH_DTYPE)
    ft["t"] = [1, 2, 3, 4]
    ft["fx"] = rng.normal(size=4)
    out = rng.integers(0, 1000, (12, 5)).astype(np.int64)
    floats = rng.normal(size=(3, 5))
    writer = RingWriter(4096)
    reader = RingReader(os.dup(writer.fd), os.dup(writer.ack_w), writer.capacity)
    writer.p = 100  # (the chunks start anywhere in the ring)
    writer.events.seek(100 * EVENT_DTYPE.itemsize)
    writer.labels.seek(100)
    writer.take()
    for part in (slice(0, 30), slice(30, 50)):  # (two chunks, as the tap writes them)
        writer.write_events(ev[part])
        writer.write_labels(lab[part])
        writer.p += len(ev[part])
    segments, end = writer.take()
    payload = {"truth": ([], None), "ft": ([ft[:2].tobytes(), ft[2:].tobytes()], ft.dtype),
               "events": ([], None), "ring": (segments, end, True),
               "blocks": [(out, floats, 500)],
               "thresholds": [rv.ThresholdRow(1000, 3.0, 1.0, float("nan"), 0.1, 1.0)],
               "commands": [(1500, 42.5)], "finish": True, "dropped": 3}
    header, buffers = rv._encode_batch(payload)
    ours, theirs = socket.socketpair()
    rv._send_message(ours, header, buffers)  # (a few kB: the socket's buffer takes it)
    theirs.settimeout(60)
    wire, received = rv._recv_message(theirs, 1)
    ours.close()
    theirs.close()
    raw = rv._decode_batch(wire, received, 1, reader)
    assert wire["ring"] == {"segments": [[100, 150]], "end": 150, "labelled": True}
    reader.close()
    writer.close()
    cooked = rv._cook(raw)
    assert np.array_equal(cooked["events"][0], ev) and np.array_equal(cooked["events"][1], lab)
    assert np.array_equal(cooked["ft"], ft)
    (o, f, w), = raw["blocks"]
    assert np.array_equal(o, out) and np.array_equal(f, floats) and w == 500
    (th,) = raw["thresholds"]
    assert (th.t_us, th.raw, th.edge, th.sbias, th.floor) == (1000, 3.0, 1.0, 0.1, 1.0)
    assert np.isnan(th.corner)
    assert raw["commands"] == [(1500, 42.5)] and raw["finish"] and raw["dropped"] == 3
