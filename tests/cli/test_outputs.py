"""Every output of every command: checked before any work, written aside, renamed when complete
(issue 15: items 1-3, data loss; item 13, one spelling per concept).

The commands run in a worker process (:mod:`cli_worker`) with a timeout, so that a command
blocking on a FIFO fails the test instead of hanging it.
"""

from __future__ import annotations

import hashlib
import os
import shutil
import signal
import stat
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from evslip.io import read_events, write_events

from .cli_worker import CliWorker

N_EVENTS = 13_333  # 40 ms at 3 us steps
#: Seconds a command may take before it counts as hung (a FIFO opened for writing blocks).
TIMEOUT = float(os.environ.get("EVSLIP_TEST_TIMEOUT", "60"))


def _text(n: int = N_EVENTS, step: int = 3) -> str:
    return "".join(f"{t} {t % 200} {t % 150} {t % 2}\n" for t in range(1, n * step, step))


@pytest.fixture(scope="module")
def worker():
    w = CliWorker()
    yield w
    w.close()


@pytest.fixture(scope="module")
def inputs(tmp_path_factory):
    """The inputs the commands read (never to be changed by any of them)."""
    from evslip.control.config import paper_controller_path

    d = tmp_path_factory.mktemp("inputs")
    (d / "rec.txt").write_text(_text())
    ev = read_events(d / "rec.txt")
    write_events(d / "rec.npy", ev)
    write_events(d / "rec.h5", ev)
    shutil.copy(paper_controller_path(), d / "ctl.toml")
    (d / "task.toml").write_text('[task]\nname = "t"\n[stages]\nsampling_us = 2500\n'
                                 "grasp_us = 0\n")
    return d


def digest(path: Path) -> str:
    """sha256 of a file's bytes, or of a folder tree (names and bytes)."""
    h = hashlib.sha256()
    if path.is_dir():
        for p in sorted(path.rglob("*")):
            h.update(str(p.relative_to(path)).encode())
            if p.is_file() and not p.is_symlink():
                h.update(p.read_bytes())
    else:
        h.update(path.read_bytes())
    return h.hexdigest()


def snapshot(d: Path) -> dict[str, str]:
    return {p.name: digest(p) for p in d.iterdir()}


def leftovers(d: Path) -> list[str]:
    """Temporaries a writer left (``.NAME.part-XXXX`` folders, old-style ``*.part`` files)."""
    return sorted(p.name for p in d.iterdir() if ".part" in p.name)


def one_error_line(result) -> str:
    err = result.err
    assert result.rc is not None, f"the command hung: {err}"
    assert "Traceback" not in err and "Exception ignored" not in err, err
    lines = [line for line in err.strip().splitlines() if not line.startswith("warning: ")]
    assert len(lines) == 1 and lines[0].startswith("error: "), err
    assert result.rc == 2, (result.rc, err)
    return lines[0]


# --------------------------------------------------------------------------- the options
def _file_options(i: Path) -> dict[str, tuple[str, list[str], list[Path]]]:
    """option id -> (suffix the target needs, argv with {T} for the target, the inputs read)."""
    rec = str(i / "rec.txt")
    det = ["detect", rec, "--approach", "baseline", "--sampling-s", "0:0.01"]
    run = ["run", rec, "--quiet", "--sampling-s", "0.0025", "--grasp-s", "0"]
    return {
        "convert text": (".txt", ["convert", rec, "{T}", "--format", "text"], [i / "rec.txt"]),
        "convert npy": (".npy", ["convert", str(i / "rec.h5"), "{T}", "--format", "npy"],
                        [i / "rec.h5"]),
        "convert npz": (".npz", ["convert", rec, "{T}", "--format", "npz"], [i / "rec.txt"]),
        "convert hdf5": (".h5", ["convert", str(i / "rec.npy"), "{T}", "--format", "hdf5"],
                         [i / "rec.npy"]),
        "convert rosbag1": (".bag", ["convert", rec, "{T}", "--format", "rosbag1"],
                            [i / "rec.txt"]),
        "detect --out": (".json", [*det, "--out", "{T}"], [i / "rec.txt"]),
        "detect --windows": (".csv", [*det, "--windows", "{T}"], [i / "rec.txt"]),
        "detect --plot": (".png", [*det, "--plot", "{T}"], [i / "rec.txt"]),
        "features --out": (".npy", ["features", rec, "--out", "{T}"], [i / "rec.txt"]),
        "control --surface": (".png", ["control", "--config", str(i / "ctl.toml"), "--surface",
                                       "{T}"], [i / "ctl.toml"]),
        "run --log": (".h5", [*run, "--log", "{T}"], [i / "rec.txt"]),
        "run --log (task)": (".h5", [*run, "--task", str(i / "task.toml"), "--log", "{T}"],
                             [i / "rec.txt", i / "task.toml"]),
    }


def _folder_options(i: Path) -> dict[str, tuple[list[str], list[str], list[Path]]]:
    """option id -> (files it writes in the folder, argv with {T}, the inputs read)."""
    rec = str(i / "rec.txt")
    return {
        "simulate --out": (["truth.json", "events.h5"],
                           ["simulate", "noise", "--duration", "0.05", "--quiet", "--out", "{T}"],
                           []),
        "experiment --out": (["accuracy/results.json"],
                             ["experiment", "accuracy", "--trials", "1", "--quick", "--out",
                              "{T}"], []),
        "demo --out": (["summary.json", "report.html", "task.png"],
                       ["demo", "--input", rec, "--sampling-s", "0.01", "--out", "{T}"],
                       [i / "rec.txt"]),
    }


FILE_OPTIONS = sorted(_file_options(Path("x")))
FOLDER_OPTIONS = sorted(_folder_options(Path("x")))
KINDS = ["input", "hard link to the input", "symlink", "symlink to the input", "/dev/null",
         "/dev/full", "fifo"]


def _target(kind: str, d: Path, suffix: str, the_input: Path) -> str:
    """Make (in the fresh folder ``d``) a target of ``kind``, named with ``suffix``."""
    name = d / f"target{suffix}"
    if kind == "input":
        return str(the_input)
    if kind == "hard link to the input":
        os.link(the_input, name)
    elif kind == "symlink":
        name.symlink_to(d / "outside.bin")
    elif kind == "symlink to the input":
        name.symlink_to(the_input)
    elif kind in ("/dev/null", "/dev/full"):
        return kind
    elif kind == "fifo":
        os.mkfifo(name)
    return str(name)


def _check_refused(worker, argv_tmpl, target, inputs_read, d: Path, inputs_dir: Path):
    before_in = snapshot(inputs_dir)
    before_d = {p.name: (p.is_symlink(), stat.S_IFMT(p.lstat().st_mode)) for p in d.iterdir()}
    outside = (d / "outside.bin").read_bytes()
    argv = [a.replace("{T}", target) for a in argv_tmpl]
    result = worker.run(argv, timeout=TIMEOUT)
    line = one_error_line(result)
    assert snapshot(inputs_dir) == before_in, f"an input changed: {argv}"
    assert (d / "outside.bin").read_bytes() == outside, "the symlink's target was written"
    after_d = {p.name: (p.is_symlink(), stat.S_IFMT(p.lstat().st_mode)) for p in d.iterdir()}
    assert after_d == before_d, (before_d, after_d)  # nothing created, replaced or removed
    assert not leftovers(d) and not leftovers(inputs_dir)
    assert os.path.exists("/dev/null") and stat.S_ISCHR(os.stat("/dev/null").st_mode)
    return line


def _fresh(tmp_path: Path, name: str) -> Path:
    d = tmp_path / name
    d.mkdir()
    (d / "outside.bin").write_bytes(b"the symlink's target: keep me\n")
    return d


# --------------------------------------------------------------------------- item 1
@pytest.mark.parametrize("src_name,make,dst_name", [
    ("x.txt.part", "text", "x.txt"),    # was: input deleted
    ("x.npy.part", "npy", "x.npy"),     # was: Bus error, input truncated to 0 bytes
    ("x.h5.part", "text", "x.h5"),      # was: input gone (h5py truncated it)
    ("x.h5.part", "hdf5", "x.h5"),
    ("x.npz.part", "npz", "x.npz"),
    ("x.csv.part", "text", "x.csv"),
])
def test_convert_never_touches_an_input_named_like_a_temporary(worker, inputs, tmp_path,
                                                               src_name, make, dst_name):
    src = tmp_path / src_name
    if make == "text":
        shutil.copy(inputs / "rec.txt", src)
    else:
        write_events(tmp_path / f"tmp.{ {'npy': 'npy', 'hdf5': 'h5', 'npz': 'npz'}[make]}",
                     read_events(inputs / "rec.txt"))
        next(tmp_path.glob("tmp.*")).rename(src)
    before = digest(src)
    result = worker.run(["convert", src, tmp_path / dst_name])
    assert result.rc == 0, result.err
    assert digest(src) == before
    np.testing.assert_array_equal(read_events(tmp_path / dst_name).events,
                                  read_events(src).events)
    assert sorted(p.name for p in tmp_path.iterdir()) == sorted([src_name, dst_name])


def test_an_output_is_compared_with_the_inputs_by_inode_not_by_spelling(worker, inputs,
                                                                        tmp_path):
    src = tmp_path / "in.txt"
    shutil.copy(inputs / "rec.txt", src)
    os.link(src, tmp_path / "hard.txt")
    (tmp_path / "alias").symlink_to(tmp_path)
    before = digest(src)
    for dst in (tmp_path / "hard.txt", tmp_path / "alias" / "in.txt",
                f"{tmp_path}/./sub/../in.txt"):
        line = one_error_line(worker.run(["convert", src, dst, "--overwrite"]))
        assert "is the input file" in line, line
    # a ROS 2 bag folder that holds the input: replacing it would delete the input
    bag = tmp_path / "bag2"
    bag.mkdir()
    (bag / "metadata.yaml").write_text("x")
    inner = bag / "in.txt"
    shutil.copy(src, inner)
    line = one_error_line(worker.run(["convert", inner, f"{bag}/", "--overwrite"]))
    assert "holds the input" in line, line
    assert digest(src) == before and digest(inner) == before and not leftovers(tmp_path)


# --------------------------------------------------------------------------- item 2
@pytest.mark.parametrize("kind", KINDS)
@pytest.mark.parametrize("option", FILE_OPTIONS)
def test_a_file_output_never_writes_through_a_link_a_device_a_fifo_or_an_input(
        worker, inputs, tmp_path, option, kind):
    suffix, argv, read = _file_options(inputs)[option]
    d = _fresh(tmp_path, "out")
    target = _target(kind, d, suffix, read[-1])
    _check_refused(worker, argv, target, read, d, inputs)


@pytest.mark.parametrize("kind", ["file", "symlink", "/dev/null", "fifo", "planted symlink",
                                  "planted fifo", "existing file"])
@pytest.mark.parametrize("option", FOLDER_OPTIONS)
def test_a_folder_output_never_writes_through_a_link_a_device_or_a_fifo(
        worker, inputs, tmp_path, option, kind):
    names, argv, _ = _folder_options(inputs)[option]
    d = _fresh(tmp_path, "out")
    if kind == "file":
        target = str(inputs / "rec.txt")
    elif kind == "symlink":
        (d / "link").symlink_to(d / "outside.bin")
        target = str(d / "link")
    elif kind == "/dev/null":
        target = "/dev/null"
    elif kind == "fifo":
        os.mkfifo(d / "fifo")
        target = str(d / "fifo")
    else:  # a folder holding, at the name of a file it writes, a link, a FIFO or a file
        target = str(d / "folder")
        planted = d / "folder" / names[0]
        planted.parent.mkdir(parents=True)
        if kind == "planted symlink":
            planted.symlink_to(d / "outside.bin")
        elif kind == "planted fifo":
            os.mkfifo(planted)
        else:
            planted.write_text("an older result")
    before = digest(d / "folder") if (d / "folder").exists() else None
    _check_refused(worker, argv, target, [], d, inputs)
    if before is not None:
        assert digest(d / "folder") == before


def test_a_full_disk_is_one_error_line_and_leaves_no_file(worker, inputs, tmp_path):
    """Writes past 256 bytes fail (RLIMIT_FSIZE: EFBIG, as ENOSPC would): one ``error:`` line
    naming the output, no output, no temporary; the command ran once before unlimited (so
    that numba's and matplotlib's caches are written then, not under the limit)."""
    for n, (option, (suffix, argv, _read)) in enumerate(sorted(_file_options(inputs).items())):
        d = _fresh(tmp_path, f"out{n}")
        ok = d / f"ok{suffix}"
        result = worker.run([a.replace("{T}", str(ok)) for a in argv])
        assert result.rc == 0 and ok.is_file(), (option, result.err)
        full = d / f"full{suffix}"
        before = snapshot(inputs)
        result = worker.run([a.replace("{T}", str(full)) for a in argv], fsize=256)
        line = one_error_line(result)
        assert f"cannot write {full}: " in line, (option, line)
        assert "File too large" in line or "requested and" in line, (option, line)  # numpy
        assert not full.exists() and not leftovers(d), (option, list(d.iterdir()))
        assert snapshot(inputs) == before


def test_a_real_full_disk(worker, inputs, tmp_path):
    """ENOSPC on a small tmpfs (needs the right to mount one: root)."""
    mnt = tmp_path / "small"
    mnt.mkdir()
    if os.geteuid() != 0 or subprocess.run(["mount", "-t", "tmpfs", "-o", "size=16k", "tmpfs",
                                            str(mnt)], capture_output=True).returncode != 0:
        pytest.skip("cannot mount a small tmpfs (not root)")
    try:
        options = _file_options(inputs)
        for option in ("convert hdf5", "convert text", "detect --plot", "control --surface",
                       "run --log"):
            suffix, argv, _ = options[option]
            target = mnt / f"t{suffix}"
            line = one_error_line(worker.run([a.replace("{T}", str(target)) for a in argv]))
            assert f"cannot write {target}" in line and "No space left on device" in line, line
            assert list(mnt.iterdir()) == [], (option, list(mnt.iterdir()))
    finally:
        subprocess.run(["umount", str(mnt)], check=False)


# The property: any output option, pointed at any input (spelled any way), a symbolic link
# (to a file outside, or to an input), a device or a FIFO, changes no input byte, does not
# write through the link, never hangs and is one error line.
_SPELLINGS = ["plain", "dot", "updown", "linked folder"]


def _spell(path: str, how: str, d: Path) -> str:
    if path.startswith("/dev/") or how == "plain":
        return path
    p = Path(path)
    if how == "dot":
        return f"{p.parent}/./{p.name}"
    if how == "updown":
        return f"{p.parent}/../{p.parent.name}/{p.name}"
    alias = d / "alias"
    if not alias.exists():
        alias.symlink_to(p.parent, target_is_directory=True)
    return str(alias / p.name)


@settings(max_examples=60, deadline=None, derandomize=True,
          suppress_health_check=[HealthCheck.function_scoped_fixture,
                                 HealthCheck.too_slow])
@given(option=st.sampled_from(FILE_OPTIONS + FOLDER_OPTIONS), kind=st.sampled_from(KINDS),
       which=st.integers(0, 3), spelling=st.sampled_from(_SPELLINGS))
def test_no_output_option_ever_harms_an_input_or_a_link_target(worker, inputs, tmp_path_factory,
                                                               option, kind, which, spelling):
    d = _fresh(tmp_path_factory.mktemp("prop"), "out")
    if option in FOLDER_OPTIONS:
        _, argv, read = _folder_options(inputs)[option]
        suffix = ""
    else:
        suffix, argv, read = _file_options(inputs)[option]
    candidates = read or [inputs / "rec.txt"]
    the_input = candidates[which % len(candidates)]
    target = _spell(_target(kind, d, suffix, the_input), spelling, d)
    _check_refused(worker, argv, target, read, d, inputs)


# --------------------------------------------------------------------------- item 3
BIG = 500_000  # events of the recording converted under Ctrl-C
_READY = ("import sys\nfrom evslip.cli.main import main\n"
          "sys.stderr.write('ready\\n'); sys.stderr.flush()\nsys.exit(main(sys.argv[1:]))")


@pytest.fixture(scope="module")
def big_text(tmp_path_factory):
    from evslip.core import make_events

    path = tmp_path_factory.mktemp("big") / "big.txt"
    t = np.arange(1, 3 * BIG, 3)
    write_events(path, make_events(t, t % 240, t % 180, t % 2), format="text", time_unit="us",
                 header=False)
    return path


# (delays from 10 ms on: the wrapper's own two lines between "ready" and main() are not
# the CLI's; a Ctrl-C there is Python's traceback)
@pytest.mark.parametrize("suffix,delays", [(".h5", [0.01, 0.1, 0.3, 0.6, 1.0, 1.5]),
                                           (".npy", [0.01, 0.4])])
def test_ctrl_c_always_stops_convert_cleanly(big_text, tmp_path, suffix, delays):
    """SIGINT at several points of a conversion (reading, writing, closing): every time either
    ``aborted`` with exit code 130, no output and no temporary, or (too late) exit code 0 and
    a complete output; never a traceback, never a Ctrl-C swallowed (h5py's weakref callbacks
    used to print it and carry on), the input never changed."""
    before = digest(big_text)
    aborted = 0
    for i, delay in enumerate(delays):
        d = tmp_path / f"run{i}"
        d.mkdir()
        dst = d / f"out{suffix}"
        proc = subprocess.Popen([sys.executable, "-c", _READY, "convert", str(big_text),
                                 str(dst)], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                                start_new_session=True)
        try:
            assert proc.stderr.readline() == b"ready\n"
            time.sleep(delay)
            proc.send_signal(signal.SIGINT)
            _, err = proc.communicate(timeout=120)
        finally:
            if proc.poll() is None:
                proc.kill()
                proc.wait()
        err = err.decode()
        assert "Traceback" not in err and "Exception ignored" not in err, (delay, err)
        late = proc.returncode == 0 or (proc.returncode == -signal.SIGINT
                                        and f"wrote {BIG:,} events" in err)
        if late:  # the signal came after the work was done (exit 0, or during the interpreter's
            # shutdown, when Python's default handler is back: killed by SIGINT, output complete)
            assert f"wrote {BIG:,} events" in err
            assert len(read_events(dst)) == BIG
            assert sorted(os.listdir(d)) == [dst.name]
        else:
            assert proc.returncode == 130, (delay, proc.returncode, err)
            assert err.strip().splitlines()[-1] == "aborted", err
            if dst.exists():  # Ctrl-C after the rename: the output is complete
                assert len(read_events(dst)) == BIG
            else:
                aborted += 1
            assert os.listdir(d) in ([], [dst.name]), os.listdir(d)
        assert digest(big_text) == before
    assert aborted >= 2  # the early signals did stop the conversion


# --------------------------------------------------------------------------- item 13
def test_an_existing_output_needs_overwrite_in_every_command(worker, inputs, tmp_path):
    for n, (option, (suffix, argv, _)) in enumerate(sorted(_file_options(inputs).items())):
        target = tmp_path / f"old{n}{suffix}"
        target.write_bytes(b"an older result")
        line = one_error_line(worker.run([a.replace("{T}", str(target)) for a in argv]))
        assert f"{target} exists already (use --overwrite to replace it)" in line, line
        assert "overwrite=True" not in line
        assert target.read_bytes() == b"an older result"
        result = worker.run([a.replace("{T}", str(target)) for a in argv] + ["--overwrite"])
        assert result.rc == 0, (option, result.err)
        assert target.read_bytes() != b"an older result"
    assert not leftovers(tmp_path)


def test_convert_overwrites_a_ros2_bag_only_with_overwrite(worker, inputs, tmp_path):
    bag = f"{tmp_path / 'bag2'}/"
    assert worker.run(["convert", inputs / "rec.txt", bag]).rc == 0
    before = digest(tmp_path / "bag2")
    line = one_error_line(worker.run(["convert", inputs / "rec.npy", bag]))
    assert "exists already (use --overwrite" in line and "overwrite=True" not in line
    assert digest(tmp_path / "bag2") == before
    assert worker.run(["convert", inputs / "rec.npy", bag, "--overwrite"]).rc == 0
    np.testing.assert_array_equal(read_events(tmp_path / "bag2").events,
                                  read_events(inputs / "rec.npy").events)
    assert sorted(os.listdir(tmp_path)) == ["bag2"]


def test_folder_outputs_are_checked_before_any_work(tmp_path, inputs, monkeypatch, capsys):
    """simulate, experiment and demo refuse existing files before simulating anything."""
    pytest.importorskip("mujoco", reason="the simulator needs the [sim] extra (mujoco)")
    from evslip.cli.main import main
    from evslip.experiments import protocols
    from evslip.sim import simulation

    def no_work(*a, **k):
        raise AssertionError("work started before the outputs were checked")

    monkeypatch.setattr(simulation.Simulation, "__init__", no_work)
    monkeypatch.setattr(protocols, "run_trials", no_work)
    (tmp_path / "sim").mkdir()
    (tmp_path / "sim" / "truth.json").write_text("old")
    (tmp_path / "exp" / "accuracy").mkdir(parents=True)
    (tmp_path / "exp" / "accuracy" / "results.json").write_text("old")
    (tmp_path / "demo").mkdir()
    (tmp_path / "demo" / "report.html").write_text("old")
    for argv in (["simulate", "noise", "--out", tmp_path / "sim", "--quiet"],
                 ["experiment", "accuracy", "--quick", "--out", tmp_path / "exp", "--quiet"],
                 ["demo", "--out", tmp_path / "demo"]):
        capsys.readouterr()
        assert main([str(a) for a in argv]) == 2
        err = capsys.readouterr().err
        assert err.startswith("error: ") and "already" in err and "--overwrite" in err, err


def test_one_spelling_per_concept_old_ones_warn(worker, inputs, tmp_path):
    # sampling seconds: --sampling-s (run, demo, simulate); simulate's --sampling still works
    new = worker.run(["simulate", "lift-slip", "--sampling-s", "99", "--out", tmp_path / "s"])
    old = worker.run(["simulate", "lift-slip", "--sampling", "99", "--out", tmp_path / "s"])
    assert one_error_line(new) == one_error_line(old) and "sampling" in one_error_line(new)
    assert "warning" not in new.err
    assert "warning: --sampling is deprecated" in old.err and "--sampling-s" in old.err
    both = worker.run(["simulate", "lift-slip", "--sampling", "1", "--sampling-s", "1",
                       "--out", tmp_path / "s"])
    assert "give --sampling-s only" in one_error_line(both)
    # no progress bar: --quiet (simulate, run, experiment); experiment's --no-progress warns
    target = "/dev/null"  # refused (not a folder) before any work, whatever the flag
    new = worker.run(["experiment", "accuracy", "--quiet", "--out", target])
    old = worker.run(["experiment", "accuracy", "--no-progress", "--out", target])
    assert one_error_line(new) == one_error_line(old) and "warning" not in new.err
    assert "warning: --no-progress is deprecated" in old.err and "--quiet" in old.err
    # every command that writes files takes --overwrite
    for command in ("convert", "detect", "features", "control", "run", "simulate",
                    "experiment", "demo"):
        help_text = worker.run([command, "--help"]).out
        assert "--overwrite" in help_text, command
    assert not (tmp_path / "s").exists()
