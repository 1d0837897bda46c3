"""Every file evslip writes: checked first, written aside, renamed into place when complete.

An :class:`Output` first checks its target (:func:`check_target`: never a symbolic link, a
device, a FIFO or a socket, which a write would follow, block on or replace), then makes a
fresh private folder next to it (``.NAME.part-XXXXXXXX``, by ``mkdtemp``: it did not exist, so
no input can be in it) and gives the writer a path inside it with the target's own name
(:attr:`Output.path`). A writer keyed on the extension (``np.save``, ``savefig``) behaves as on
the target, and whatever it creates (the file, its own temporaries, a SQLite journal, a whole
ROS 2 bag folder) lands in the private folder. :meth:`Output.commit` syncs it to disk, checks
the target again and renames it over the target; :meth:`Output.discard` (an error, Ctrl-C)
removes the private folder. So an output is complete or absent, the file it replaces stays
intact until the rename, and a writer never opens an input or anything but its own new file.

A full disk (``ENOSPC``, a quota, the file-size limit) is a :class:`~evslip.errors.ConfigError`
naming the target, with nothing left behind.

:func:`deferred_interrupts` turns a Ctrl-C into a flag that :func:`check_interrupt` raises as
``KeyboardInterrupt`` where the code is ready for it (between chunks, before a rename): a
``KeyboardInterrupt`` raised at a random bytecode can land in a weak-reference callback or a
``__del__`` (h5py has such callbacks), where Python prints it and carries on.

Example
-------
>>> import json, os, tempfile
>>> with tempfile.TemporaryDirectory() as folder:
...     target = os.path.join(folder, "result.json")
...     with atomic_open(target, "w", encoding="utf-8") as fh:
...         json.dump({"slip": True}, fh)
...         print(os.listdir(folder))   # only the private folder while writing
...     print(os.listdir(folder), open(target).read())
['.result.json.part-...']
['result.json'] {"slip": true}
"""

from __future__ import annotations

import errno
import os
import re
import shutil
import signal
import stat
import tempfile
import threading
from collections.abc import Iterator, Mapping
from contextlib import contextmanager
from typing import IO, Any

from evslip.errors import ConfigError

__all__ = ["FULL_ERRNOS", "Output", "atomic_files", "atomic_open", "atomic_outputs",
           "atomic_path", "check_interrupt", "check_target", "close_h5", "deferred_interrupts",
           "describe", "drop_h5", "file_id", "is_full", "output_error", "outputs_apart", "write_text_file"]

#: ``errno`` values meaning "the disk (or the quota, or the size limit) is full".
FULL_ERRNOS = frozenset({errno.ENOSPC, errno.EDQUOT, errno.EFBIG})

_KINDS = ("file", "folder", "any")


# --------------------------------------------------------------------------- checks
def describe(st: os.stat_result) -> str:
    """What a non-regular file is, in words."""
    mode = st.st_mode
    for test, name in ((stat.S_ISCHR, "a character device"), (stat.S_ISBLK, "a block device"),
                       (stat.S_ISFIFO, "a FIFO (named pipe)"), (stat.S_ISSOCK, "a socket"),
                       (stat.S_ISLNK, "a symbolic link"), (stat.S_ISDIR, "a folder")):
        if test(mode):
            return name
    return "not a regular file"


def check_target(target: str | os.PathLike[str], *, kind: str = "any") -> None:
    """Refuse a target a writer must not touch, without opening it (a FIFO would block).

    A symbolic link is refused (the write would follow it into its target, or the rename
    would replace it), as is anything that exists and is not a regular file or a folder (a
    device such as ``/dev/null``, a FIFO, a socket). ``kind`` says what the target may be:
    ``"file"``, ``"folder"`` (a symbolic link to a folder is then followed: files are written
    *into* it) or ``"any"`` (the format decides: a ROS 2 bag is a folder). A missing target,
    or one in a missing folder, passes: creating the file reports that.
    """
    if kind not in _KINDS:
        raise ValueError(f"kind={kind!r} is not one of {_KINDS}")
    target = os.fspath(target)
    try:
        st = os.lstat(target)
    except (FileNotFoundError, NotADirectoryError):
        return
    except OSError as exc:
        raise output_error(target, exc) from None
    if stat.S_ISLNK(st.st_mode):
        if kind == "folder" and os.path.isdir(target):
            return
        raise ConfigError(f"cannot write {target}: it is a symbolic link (to "
                          f"{os.readlink(target)}); write to a regular path")
    if stat.S_ISDIR(st.st_mode):
        if kind == "file":
            raise ConfigError(f"cannot write {target}: it is a folder")
        return
    if stat.S_ISREG(st.st_mode):
        if kind == "folder":
            raise ConfigError(f"cannot write into {target}: it is a file, not a folder")
        return
    raise ConfigError(f"cannot write {target}: it is {describe(st)}, not a regular file; "
                      "write to a regular path")


def file_id(path: str | os.PathLike[str]) -> tuple[int, int] | None:
    """``(st_dev, st_ino)`` of what ``path`` names (symbolic links followed), ``None`` if
    nothing: two paths are the same file exactly when their ids are equal (hard links,
    ``./x`` and ``x``, a link and its target)."""
    try:
        st = os.stat(path)
    except (OSError, ValueError):
        return None
    return st.st_dev, st.st_ino


def _ancestor_ids(path: str) -> set[tuple[int, int]]:
    """The ids of every folder holding ``path`` (its real location, links resolved)."""
    ids = set()
    here = os.path.dirname(os.path.realpath(path))
    while True:
        fid = file_id(here)
        if fid is not None:
            ids.add(fid)
        parent = os.path.dirname(here)
        if parent == here:
            return ids
        here = parent


def outputs_apart(inputs: Mapping[str, str | None], outputs: Mapping[str, str | None]) -> None:
    """Refuse an output that is an input (compared by device and inode, so a hard link, a
    symbolic link or another spelling of it is caught), an output folder that holds an input
    (replacing the folder would delete it), and two outputs that are the same file.

    Keys name the option or argument in the message (``"--out"``, ``"SRC"``)."""
    given_in = [(k, os.fspath(v), file_id(v)) for k, v in inputs.items() if v is not None]
    given_out = [(k, os.fspath(v)) for k, v in outputs.items() if v is not None]
    for name, out in given_out:
        out_id = file_id(out)
        for in_name, src, src_id in given_in:
            same = (out_id is not None and out_id == src_id) or (
                os.path.abspath(out) == os.path.abspath(src))
            if same:
                raise ConfigError(f"{name} {out} is the input file ({in_name}): it would be "
                                  "overwritten; write elsewhere")
            if out_id is not None and os.path.isdir(out) and src_id is not None \
                    and out_id in _ancestor_ids(src):
                raise ConfigError(f"{name} {out} holds the input {src} ({in_name}): replacing "
                                  "it would delete the input; write elsewhere")
    for i, (name, out) in enumerate(given_out):
        for other, out2 in given_out[i + 1:]:
            a, b = file_id(out), file_id(out2)
            if (a is not None and a == b) or os.path.abspath(out) == os.path.abspath(out2):
                raise ConfigError(f"{name} and {other} are the same file ({out})")


def _errno(exc: BaseException) -> int | None:
    """The ``errno`` of an OS error, or the one quoted by h5py's text (its RuntimeError of a
    failed flush says ``errno = 28``)."""
    if isinstance(exc, OSError) and exc.errno:
        return exc.errno
    match = re.search(r"errno = (\d+)", str(exc))
    return int(match.group(1)) if match else None


def is_full(exc: BaseException) -> bool:
    """Whether ``exc`` says the disk, the quota or the file-size limit is full."""
    return isinstance(exc, (OSError, RuntimeError)) and _errno(exc) in FULL_ERRNOS


def output_error(target: str, exc: BaseException) -> ConfigError:
    """The error of an output that could not be written: it names ``target``, the path asked
    for, with the system's reason (not a temporary path, not h5py's long text)."""
    code = _errno(exc)
    if code:
        reason = os.strerror(code)
    else:  # numpy's short write has no errno: "13333 requested and 128 written"
        reason = (getattr(exc, "strerror", None) or str(exc)).splitlines()[0].strip("'\"")
        reason = f"{reason} (is the disk full?)"
    return ConfigError(f"cannot write {target}: {reason}")


# --------------------------------------------------------------------------- HDF5 files
def _sink_h5(f: Any) -> None:
    """Point an h5py file's descriptor at /dev/null: HDF5 crashes the process (a segfault,
    then or at exit) when a file whose flush failed is closed, or closed again; with its
    descriptor on /dev/null the close succeeds and writes nothing anywhere. Only for a file
    that is being dropped."""
    try:
        fd = int(f.id.get_vfd_handle())
    except Exception:  # not the default (sec2) driver, or already closed
        return
    nul = os.open(os.devnull, os.O_WRONLY)
    try:
        os.dup2(nul, fd)
    finally:
        os.close(nul)


def close_h5(f: Any, target: str) -> None:
    """Close an h5py file open for writing; a failed write (a full disk) is a
    :class:`ConfigError` naming ``target``, and the process survives it (:func:`_sink_h5`)."""
    try:
        f.flush()
    except Exception as exc:
        drop_h5(f)
        if is_full(exc) or isinstance(exc, OSError):
            raise output_error(target, exc) from None
        raise
    f.close()


def drop_h5(f: Any) -> None:
    """Close an h5py file that is being thrown away, writing nothing more to it."""
    _sink_h5(f)
    try:
        f.close()
    except Exception:
        pass


# --------------------------------------------------------------------------- Ctrl-C
class _Deferral:
    depth = 0
    pending = False
    previous: Any = None


def _on_sigint(signum: int, frame: Any) -> None:
    if _Deferral.pending:  # the second Ctrl-C: now (it may land anywhere)
        raise KeyboardInterrupt
    _Deferral.pending = True


class deferred_interrupts:
    """While inside, a Ctrl-C (SIGINT) only sets a flag: :func:`check_interrupt` raises it at a
    point ready for it, and leaving the block raises it if nobody did. A second Ctrl-C raises
    at once. Only in the main thread and only over Python's default handler (a program that
    handles SIGINT itself, or ignores it, keeps its way); nests."""

    def __enter__(self) -> deferred_interrupts:
        self._active = False
        if threading.current_thread() is not threading.main_thread():
            return self
        if _Deferral.depth == 0:
            previous = signal.getsignal(signal.SIGINT)
            if previous is not signal.default_int_handler:
                return self
            _Deferral.previous = previous
            _Deferral.pending = False
            signal.signal(signal.SIGINT, _on_sigint)
        _Deferral.depth += 1
        self._active = True
        return self

    def __exit__(self, exc_type: Any, exc: Any, tb: Any) -> bool:
        if not self._active:
            return False
        _Deferral.depth -= 1
        if _Deferral.depth == 0:
            signal.signal(signal.SIGINT, _Deferral.previous)
            pending, _Deferral.pending = _Deferral.pending, False
            if pending and exc_type is None:
                raise KeyboardInterrupt
        return False


def check_interrupt() -> None:
    """Raise ``KeyboardInterrupt`` if a Ctrl-C came inside :func:`deferred_interrupts`."""
    if _Deferral.pending:
        raise KeyboardInterrupt


# --------------------------------------------------------------------------- writing
def _fsync(path: str) -> None:
    """Sync a file, or a folder tree (every file, then every folder), to disk."""
    if os.path.isdir(path) and not os.path.islink(path):
        for root, _dirs, files in os.walk(path):
            for name in files:
                _fsync(os.path.join(root, name))
            _fsync_dir(root)
        return
    fd = os.open(path, os.O_RDONLY | getattr(os, "O_NOFOLLOW", 0))
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def _fsync_dir(path: str) -> None:
    try:
        fd = os.open(path, os.O_RDONLY | getattr(os, "O_DIRECTORY", 0))
    except OSError:
        return
    try:
        os.fsync(fd)
    except OSError:  # some file systems cannot sync a folder; the data is synced
        pass
    finally:
        os.close(fd)


class Output:
    """One output in the making (see the module docstring).

    Parameters
    ----------
    target:
        The path asked for.
    kind:
        ``"file"``, ``"folder"`` or ``"any"`` (see :func:`check_target`).
    overwrite:
        Whether an existing target may be replaced; without, it is a :class:`ConfigError`
        (``hint`` says how to allow it).

    Attributes
    ----------
    path:
        Where the writer writes: a path that does not exist yet, in a fresh private folder
        next to the target, with the target's name.

    Used as a context manager, a clean exit commits and an exception discards (a full disk
    becomes one :class:`ConfigError` naming the target).
    """

    def __init__(self, target: str | os.PathLike[str], *, kind: str = "file",
                 overwrite: bool = True, hint: str = "pass overwrite=True to replace it"
                 ) -> None:
        given = os.fspath(target)
        self.target = given.rstrip("/" + os.sep) or given
        self.kind = kind
        check_target(self.target, kind=kind)
        if not overwrite and os.path.lexists(self.target):
            raise ConfigError(f"{self.target} exists already ({hint})")
        parent = os.path.dirname(os.path.abspath(self.target))
        base = os.path.basename(self.target)
        try:
            self._dir: str | None = tempfile.mkdtemp(prefix=f".{base[:80]}.part-", dir=parent)
        except OSError as exc:
            raise ConfigError(f"cannot create {self.target}: "
                              f"{os.strerror(exc.errno) if exc.errno else exc}") from None
        self.path = os.path.join(self._dir, base)
        self.committed = False

    @property
    def active(self) -> bool:
        """Neither committed nor discarded yet."""
        return self._dir is not None

    def open(self, mode: str = "wb", **kwargs: Any) -> IO[Any]:
        """Create :attr:`path` (never an existing file: ``x`` mode) and open it."""
        return open(self.path, mode.replace("w", "x"), **kwargs)

    def error(self, exc: OSError) -> ConfigError:
        """:func:`output_error` for this output."""
        return output_error(self.target, exc)

    def commit(self) -> None:
        """Sync the written file (or folder) to disk and rename it over the target.

        A Ctrl-C that came inside :func:`deferred_interrupts` is raised here, before the
        rename: the target is then untouched."""
        if self._dir is None:
            if self.committed:
                return
            raise RuntimeError(f"{self.target}: commit after discard")
        try:
            check_interrupt()
            if not os.path.lexists(self.path):
                raise RuntimeError(f"the writer of {self.target} created no file")
            _fsync(self.path)
            check_target(self.target, kind=self.kind)  # nothing swapped in meanwhile
            self._rename()
            _fsync_dir(os.path.dirname(os.path.abspath(self.target)))
        except OSError as exc:
            self.discard()
            raise self.error(exc) from None
        except BaseException:
            self.discard()
            raise
        self.committed = True
        self.discard()

    def _rename(self) -> None:
        if os.path.isdir(self.path) and not os.path.islink(self.path) \
                and os.path.lexists(self.target):
            # a folder (ROS 2 bag) over an existing one: set the old aside (it goes with the
            # private folder), then move the new one in
            old = os.path.join(self._dir, ".replaced")
            os.rename(self.target, old)
            try:
                os.rename(self.path, self.target)
            except OSError:
                os.rename(old, self.target)
                raise
            return
        os.replace(self.path, self.target)

    def discard(self) -> None:
        """Remove the private folder and whatever the writer put in it (idempotent)."""
        if self._dir is not None:
            shutil.rmtree(self._dir, ignore_errors=True)
            self._dir = None

    def __enter__(self) -> Output:
        return self

    def __exit__(self, exc_type: Any, exc: Any, tb: Any) -> bool:
        if exc_type is None:
            self.commit()
            return False
        private = self._dir
        self.discard()
        if _writing_failed(exc, private):
            raise self.error(exc) from None
        renamed = _renamed(exc, {private: self.target} if private else {})
        if renamed is not None:
            raise renamed from None
        return False


def _writing_failed(exc: BaseException, private: str | None) -> bool:
    """Whether ``exc``, raised while an output was written to ``private``, is that write
    failing: a full disk, or an OS error on no file or on the temporary (numpy says only
    "N requested and M written" when the disk fills)."""
    if is_full(exc):
        return True
    if not isinstance(exc, OSError):
        return False
    name = exc.filename
    return name is None or (private is not None and os.fspath(name).startswith(private))


def _renamed(exc: BaseException, parts: Mapping[str, str]) -> ConfigError | None:
    """``exc`` (an error of a writer writing an :class:`Output`'s temporary, as a nested
    :func:`atomic_path`) naming the temporary: the same error naming the target instead."""
    if not isinstance(exc, ConfigError):
        return None
    text = str(exc)
    for private, target in parts.items():
        if private in text:
            path = os.path.join(private, os.path.basename(target))
            return ConfigError(text.replace(path, target).replace(private, target))
    return None


@contextmanager
def atomic_path(target: str | os.PathLike[str], **options: Any) -> Iterator[str]:
    """A path to write ``target`` to (see :class:`Output`; ``options`` go to it): committed
    when the block ends cleanly, removed when it raises. A Ctrl-C inside the block is
    deferred to its end (:func:`deferred_interrupts`)."""
    with deferred_interrupts(), Output(target, **options) as out:
        yield out.path


@contextmanager
def atomic_open(target: str | os.PathLike[str], mode: str = "w", *, kind: str = "file",
                overwrite: bool = True, **open_kwargs: Any) -> Iterator[IO[Any]]:
    """:func:`open` for writing ``target`` atomically (``mode`` ``"w"`` or ``"wb"``)."""
    with deferred_interrupts(), Output(target, kind=kind, overwrite=overwrite) as out:
        with out.open(mode, **open_kwargs) as fh:
            yield fh


@contextmanager
def atomic_outputs(targets: Mapping[str, str | os.PathLike[str] | None], **options: Any
                   ) -> Iterator[dict[str, str | None]]:
    """Several outputs written together: ``{key: path to write}`` (``None`` stays ``None``);
    all are committed when the block ends cleanly (in order), none when it raises."""
    outs: dict[str, Output] = {}
    with deferred_interrupts():
        try:
            for key, target in targets.items():
                if target is not None:
                    outs[key] = Output(target, **options)
            yield {key: (outs[key].path if key in outs else None) for key in targets}
            for out in outs.values():
                out.commit()
        except BaseException as exc:
            privates = {o._dir: o.target for o in outs.values() if o._dir is not None}
            for out in outs.values():
                out.discard()
            renamed = _renamed(exc, privates)
            if renamed is not None:
                raise renamed from None
            if outs and any(_writing_failed(exc, p) for p in privates):
                raise ConfigError(f"cannot write {', '.join(o.target for o in outs.values())}: "
                                  f"{os.strerror(exc.errno)}") from None
            raise


@contextmanager
def atomic_files(folder: str | os.PathLike[str], names: list[str], *,
                 overwrite: bool = True) -> Iterator[str]:
    """A fresh private folder inside ``folder`` (created if missing) for a writer that writes
    the files ``names`` into one folder; when the block ends cleanly each of them is synced
    and renamed into ``folder`` (checked first, like :class:`Output`), when it raises nothing
    is. Whatever else the writer left there goes with the private folder."""
    folder = os.fspath(folder)
    check_target(folder, kind="folder")
    for name in names:
        check_target(os.path.join(folder, name), kind="file")
    try:
        os.makedirs(folder, exist_ok=True)
        stage = tempfile.mkdtemp(prefix=".evslip.part-", dir=folder)
    except OSError as exc:
        raise output_error(folder, exc) from None
    try:
        with deferred_interrupts():
            yield stage
            check_interrupt()
            for name in names:
                target = os.path.join(folder, name)
                check_target(target, kind="file")
                if not overwrite and os.path.lexists(target):
                    raise ConfigError(f"{target} exists already")
                _fsync(os.path.join(stage, name))
            for name in names:
                os.replace(os.path.join(stage, name), os.path.join(folder, name))
            _fsync_dir(folder)
    except OSError as exc:
        raise output_error(folder, exc) from None
    finally:
        shutil.rmtree(stage, ignore_errors=True)


def write_text_file(target: str | os.PathLike[str], text: str, *,
                    encoding: str = "utf-8") -> None:
    """Write ``text`` to ``target`` atomically."""
    with atomic_open(target, "w", encoding=encoding) as fh:
        fh.write(text)
