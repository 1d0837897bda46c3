"""``evslip features`` streams (issue 17 item 6): the labels go to ``--out`` as they are
produced (the same bytes as ``np.save`` of the one-shot labels, whatever the chunk size),
without ``--out`` only the counts are kept, and an error or a Ctrl-C leaves no file."""

from __future__ import annotations

import io
import json
import os
import signal
import subprocess
import sys
import time

import numpy as np
import pytest

from evslip.cli.main import main
from evslip.core import DAVIS240C, EventArray, make_events
from evslip.features import make_detector
from evslip.features.recording import label_recording
from evslip.io import write_events
from evslip.io.labels import LabelsFile

from .helpers import load_sequence


@pytest.fixture(scope="module")
def recording(tmp_path_factory, shared_data):
    events = load_sequence(shared_data, "shapes_rotation", 8000)
    path = tmp_path_factory.mktemp("rec") / "events.h5"
    write_events(path, EventArray(events, DAVIS240C))
    return path, events


def npy_bytes(array: np.ndarray) -> bytes:
    buf = io.BytesIO()
    np.save(buf, array, allow_pickle=False)
    return buf.getvalue()


@pytest.mark.parametrize("n", [0, 1, 127, 128, 5000])
def test_labels_file_writes_what_np_save_writes(n):
    labels = np.random.default_rng(n).integers(0, 3, n).astype(np.int8)
    buf = io.BytesIO()
    writer = LabelsFile(buf)
    for part in np.array_split(labels, 3):
        writer.append(part)
    writer.finish()
    assert buf.getvalue() == npy_bytes(labels) and writer.n_labels == n


@pytest.mark.parametrize("detector", ["harris", "arcstar"])
@pytest.mark.parametrize("chunk_size", ["1", "999", "1048576"])
def test_out_is_the_one_shot_labels_at_every_chunk_size(recording, tmp_path, capsys, detector,
                                                        chunk_size):
    path, events = recording
    out = tmp_path / "labels.npy"
    assert main(["features", str(path), "--detector", detector, "--out", str(out), "--json",
                 "--chunk-size", chunk_size]) == 0
    summary = json.loads(capsys.readouterr().out)
    expected, _ = make_detector(detector).process(events)
    assert out.read_bytes() == npy_bytes(expected)
    assert summary["events"] == len(events) and summary["out"] == str(out)
    assert [summary[k] for k in ("flat", "edge", "corner")] == \
        np.bincount(expected, minlength=3).tolist()
    assert sorted(os.listdir(tmp_path)) == ["labels.npy"]  # no temporary left


def test_without_out_only_the_counts(recording, capsys):
    path, events = recording
    seen = []
    summary = label_recording(str(path), detector="harris", preset=None, chunk_size=1000,
                              on_labels=lambda labels: seen.append(labels.shape[0]))
    assert isinstance(summary, dict) and seen == [1000] * 8
    expected, _ = make_detector("harris").process(events)
    assert [summary[k] for k in ("flat", "edge", "corner")] == \
        np.bincount(expected, minlength=3).tolist()
    assert main(["features", str(path), "--json", "--chunk-size", "3001"]) == 0
    doc = json.loads(capsys.readouterr().out)
    assert "out" not in doc and doc["events"] == len(events)
    assert doc["corner"] == int(np.count_nonzero(expected == 2))


def test_an_error_mid_stream_leaves_no_file(recording, tmp_path, capsys):
    _, events = recording
    broken = events.copy()
    broken["t"][6000] = broken["t"][10]  # older than the events before it: found at chunk 7
    src = tmp_path / "broken.npy"
    np.save(src, broken, allow_pickle=False)
    out = tmp_path / "out" / "labels.npy"
    out.parent.mkdir()
    old = npy_bytes(np.zeros(3, dtype=np.int8))
    keep = tmp_path / "out" / "kept.npy"
    keep.write_bytes(old)
    assert main(["features", str(src), "--out", str(out), "--chunk-size", "1000"]) == 2
    err = capsys.readouterr().err
    assert err.startswith("error: ") and "Traceback" not in err
    assert sorted(os.listdir(out.parent)) == ["kept.npy"]
    # an existing target is left as it was (replaced only by a complete file)
    assert main(["features", str(src), "--out", str(keep), "--overwrite",
                 "--chunk-size", "1000"]) == 2
    capsys.readouterr()
    assert keep.read_bytes() == old and sorted(os.listdir(out.parent)) == ["kept.npy"]


READY = ("import sys\nfrom evslip.cli.main import main\n"
         "sys.stderr.write('ready\\n'); sys.stderr.flush()\nsys.exit(main(sys.argv[1:]))")


def test_ctrl_c_while_labels_are_written_leaves_no_file(tmp_path):
    """SIGINT once the labels file is being written (its private folder exists): 'aborted',
    exit 130, no output and no temporary; or, if the signal came after the work was done, a
    complete file. Never a partial one."""
    n = 3_000_000
    t = np.arange(n, dtype=np.int64) * 2
    src = tmp_path / "big.npy"
    np.save(src, make_events(t, t % 240, (t // 240) % 180, t % 2), allow_pickle=False)
    folder = tmp_path / "out"
    folder.mkdir()
    out = folder / "labels.npy"
    proc = subprocess.Popen([sys.executable, "-c", READY, "features", str(src), "--out",
                             str(out), "--chunk-size", "20000", "--json"],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            start_new_session=True)
    try:
        assert proc.stderr.readline() == b"ready\n"
        deadline = time.monotonic() + 120
        while not any(name.startswith(".labels.npy.part") for name in os.listdir(folder)):
            assert proc.poll() is None, proc.communicate()
            assert time.monotonic() < deadline, "the labels file never started"
            time.sleep(0.002)
        proc.send_signal(signal.SIGINT)
        stdout, err = proc.communicate(timeout=120)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    err = err.decode()
    assert "Traceback" not in err, err
    if proc.returncode == 0:  # too late: the file is whole
        assert len(np.load(out)) == n and json.loads(stdout)["events"] == n
        assert os.listdir(folder) == ["labels.npy"]
    else:
        assert proc.returncode == 130 and err.strip().splitlines()[-1] == "aborted", err
        assert os.listdir(folder) == []
