"""``evslip.io.atomic``: checked targets, private temporaries, commit or nothing, Ctrl-C."""

from __future__ import annotations

import errno
import os
import signal

import numpy as np
import pytest

from evslip.core import DAVIS240C, make_events
from evslip.errors import ConfigError
from evslip.io import read_events, write_events
from evslip.io.atomic import (
    Output,
    atomic_files,
    atomic_open,
    atomic_outputs,
    atomic_path,
    check_interrupt,
    check_target,
    deferred_interrupts,
    outputs_apart,
)

EV = make_events([1, 2, 5], [3, 4, 5], [5, 6, 7], [1, 0, 1])


def entries(d):
    return sorted(p.name for p in d.iterdir())


def test_a_committed_output_appears_at_once_and_nothing_else_stays(tmp_path):
    target = tmp_path / "a.json"
    with Output(target) as out:
        assert out.path.endswith("/a.json") and os.path.dirname(out.path) != str(tmp_path)
        assert not os.path.exists(out.path)  # the writer creates it (np.save, h5py, ...)
        with open(out.path, "x") as fh:
            fh.write("{}")
        assert not target.exists()
    assert target.read_text() == "{}" and entries(tmp_path) == ["a.json"]


def test_an_error_leaves_no_output_and_the_old_file_intact(tmp_path):
    target = tmp_path / "a.txt"
    target.write_text("old")
    with pytest.raises(ValueError), atomic_open(target) as fh:
        fh.write("half")
        raise ValueError
    assert target.read_text() == "old" and entries(tmp_path) == ["a.txt"]


def test_refused_targets_are_never_opened(tmp_path):
    outside = tmp_path / "outside"
    outside.write_text("keep")
    (tmp_path / "link").symlink_to(outside)
    os.mkfifo(tmp_path / "fifo")  # opening it for writing would block: never opened
    (tmp_path / "dir").mkdir()
    for target, kind, match in ((tmp_path / "link", "file", "symbolic link"),
                                (tmp_path / "fifo", "any", "FIFO"),
                                ("/dev/null", "file", "character device"),
                                ("/dev/full", "any", "character device"),
                                (tmp_path / "dir", "file", "is a folder"),
                                (outside, "folder", "not a folder")):
        with pytest.raises(ConfigError, match=match):
            check_target(target, kind=kind)
        with pytest.raises(ConfigError, match=match):
            Output(target, kind=kind)
    assert outside.read_text() == "keep" and (tmp_path / "link").is_symlink()
    check_target(tmp_path / "dir", kind="folder")
    (tmp_path / "dirlink").symlink_to(tmp_path / "dir")
    check_target(tmp_path / "dirlink", kind="folder")  # files are written *into* it
    check_target(tmp_path / "missing" / "x", kind="file")  # creating it says why not
    with pytest.raises(ConfigError, match="cannot create .*No such file"):
        Output(tmp_path / "missing" / "x")


def test_overwrite_false_refuses_an_existing_target(tmp_path):
    (tmp_path / "a").write_text("old")
    with pytest.raises(ConfigError, match="exists already"):
        Output(tmp_path / "a", overwrite=False)


def test_outputs_apart_compares_by_inode(tmp_path):
    src = tmp_path / "in.txt"
    src.write_text("x")
    os.link(src, tmp_path / "hard.txt")
    (tmp_path / "alias").symlink_to(tmp_path)
    for out in (src, tmp_path / "hard.txt", tmp_path / "alias" / "in.txt",
                f"{tmp_path}/sub/../in.txt"):
        with pytest.raises(ConfigError, match="is the input file"):
            outputs_apart({"IN": str(src)}, {"--out": str(out)})
    with pytest.raises(ConfigError, match="holds the input"):
        outputs_apart({"IN": str(src)}, {"--out": str(tmp_path)})
    with pytest.raises(ConfigError, match="same file"):
        outputs_apart({}, {"--a": str(tmp_path / "o"), "--b": f"{tmp_path}/./o"})
    outputs_apart({"IN": str(src)}, {"--out": str(tmp_path / "new.txt")})


def test_atomic_outputs_commit_all_or_none(tmp_path):
    (tmp_path / "b").write_text("old b")
    with pytest.raises(RuntimeError), atomic_outputs({"a": tmp_path / "a", "b": tmp_path / "b",
                                                      "c": None}) as part:
        assert part["c"] is None
        with open(part["a"], "x") as fh:
            fh.write("new a")
        raise RuntimeError
    assert entries(tmp_path) == ["b"] and (tmp_path / "b").read_text() == "old b"
    with atomic_outputs({"a": tmp_path / "a", "b": tmp_path / "b"}) as part:
        for key in "ab":
            with open(part[key], "x") as fh:
                fh.write(f"new {key}")
    assert [(tmp_path / k).read_text() for k in "ab"] == ["new a", "new b"]
    assert entries(tmp_path) == ["a", "b"]


def test_a_full_disk_is_a_config_error_naming_the_target(tmp_path):
    target = tmp_path / "x.npy"
    with pytest.raises(ConfigError, match=f"cannot write {target}: No space left on device"), \
            atomic_path(target):
        raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))
    with pytest.raises(ConfigError, match=f"cannot write {target}: 5 requested"), \
            atomic_path(target):
        raise OSError("5 requested and 2 written")  # numpy's short write: no errno
    assert entries(tmp_path) == []


def test_a_folder_replaces_a_folder_only_when_complete(tmp_path):
    old = tmp_path / "bag"
    old.mkdir()
    (old / "metadata.yaml").write_text("old")
    with Output(old, kind="any") as out:
        os.mkdir(out.path)
        with open(os.path.join(out.path, "metadata.yaml"), "x") as fh:
            fh.write("new")
        assert (old / "metadata.yaml").read_text() == "old"
    assert (old / "metadata.yaml").read_text() == "new" and entries(tmp_path) == ["bag"]


def test_atomic_files_moves_the_named_files_in_only_at_the_end(tmp_path):
    out = tmp_path / "out"
    with pytest.raises(KeyError), atomic_files(out, ["a.json", "b.png"]) as stage:
        (tmp_path / "out" / "x").write_text("someone else's")
        open(os.path.join(stage, "a.json"), "x").close()
        raise KeyError
    assert entries(out) == ["x"]
    with atomic_files(out, ["a.json", "b.png"]) as stage:
        for name in ("a.json", "b.png", "scratch"):
            open(os.path.join(stage, name), "x").close()
    assert entries(out) == ["a.json", "b.png", "x"]
    (out / "link.json").symlink_to(tmp_path / "elsewhere")
    with pytest.raises(ConfigError, match="symbolic link"), atomic_files(out, ["link.json"]):
        pass
    assert entries(out) == ["a.json", "b.png", "link.json", "x"]


def test_a_deferred_ctrl_c_is_raised_where_the_code_is_ready(tmp_path):
    with pytest.raises(KeyboardInterrupt), deferred_interrupts():
        os.kill(os.getpid(), signal.SIGINT)
        reached = True  # not interrupted at a random point...
        with pytest.raises(KeyboardInterrupt):
            check_interrupt()  # ...but here
        # and once more when the block ends, if nobody took it
    assert reached
    assert signal.getsignal(signal.SIGINT) is signal.default_int_handler
    check_interrupt()  # nothing pending any more


@pytest.mark.parametrize("name", ["e.h5", "e.npy", "e.npz", "e.txt", "e.bag"])
def test_ctrl_c_inside_write_events_leaves_nothing(tmp_path, name):
    target = tmp_path / name
    target.write_bytes(b"the old file")

    def chunks():
        yield EV[:2]
        os.kill(os.getpid(), signal.SIGINT)  # as a user's Ctrl-C, mid-stream
        yield EV[2:]

    with pytest.raises(KeyboardInterrupt):
        write_events(target, chunks(), geometry=DAVIS240C,
                     **({"overwrite": True} if name.endswith(".bag") else {}))
    assert target.read_bytes() == b"the old file" and entries(tmp_path) == [name]
    write_events(target, [EV], geometry=DAVIS240C,
                 **({"overwrite": True} if name.endswith(".bag") else {}))
    np.testing.assert_array_equal(read_events(target).events, EV)
