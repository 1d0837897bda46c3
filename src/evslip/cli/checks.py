"""Parameter types and checks the commands share, so that bad input is one ``error:`` line."""

from __future__ import annotations

import errno
import math
import os
import stat
from typing import Any

import click

from evslip.errors import ConfigError
from evslip.io import atomic
from evslip.io.stream import MAX_CHUNK_SIZE

#: Seeds are those of ``numpy.random.default_rng`` (non-negative).
SEED = click.IntRange(0, 2**63 - 1)
CHUNK_SIZE = click.IntRange(1, MAX_CHUNK_SIZE)
#: Window lengths in microseconds: up to 10 s.
WINDOW_US = click.IntRange(1, 10_000_000)
#: The formats figures are written in (matplotlib takes others, some of them raw bitmaps).
FIGURE_SUFFIXES = (".png", ".pdf", ".svg")


class Seconds(click.ParamType):
    """A finite number of seconds in ``[0, max_s]`` (no NaN, no infinity)."""

    name = "seconds"

    def __init__(self, max_s: float = 86_400.0, *, positive: bool = False) -> None:
        self.max_s = max_s
        self.positive = positive

    def convert(self, value: Any, param: Any, ctx: Any) -> float:
        try:
            v = float(value)
        except (TypeError, ValueError):
            self.fail(f"{value!r} is not a number of seconds", param, ctx)
        low_ok = v > 0 if self.positive else v >= 0
        if not math.isfinite(v) or not low_ok or v > self.max_s:
            bound = "> 0" if self.positive else ">= 0"
            self.fail(f"{value!r} must be a finite number of seconds {bound} and <= "
                      f"{self.max_s:g}", param, ctx)
        return v


def figure_path(path: str | None, option: str) -> None:
    """Refuse a figure path whose extension is not PNG, PDF or SVG (before any work)."""
    if path is not None and os.path.splitext(path)[1].lower() not in FIGURE_SUFFIXES:
        raise ConfigError(f"{option} {path}: write a figure as {', '.join(FIGURE_SUFFIXES)}")


def outputs_apart(inputs: dict[str, str | None], outputs: dict[str, str | None]) -> None:
    """Refuse an output that is one of the inputs (it would be overwritten before or while it
    is read), a folder holding one, or the same file as another output (one would silently
    replace the other); files are compared by device and inode, not by spelling
    (:func:`evslip.io.atomic.outputs_apart`)."""
    atomic.outputs_apart(inputs, outputs)


# --------------------------------------------------------------------------- outputs
#: The one convention of every command writing files (``--overwrite``).
OVERWRITE_HELP = ("Replace outputs that exist already (without it an existing output is an "
                  "error, reported before any work).")


def overwrite_option(command: Any) -> Any:
    """``--overwrite``: the flag every command writing files takes."""
    return click.option("--overwrite", is_flag=True, help=OVERWRITE_HELP)(command)


def _exists_error(path: str) -> ConfigError:
    return ConfigError(f"{path} exists already (use --overwrite to replace it)")


def _parent_ok(path: str) -> None:
    parent = os.path.dirname(os.path.abspath(path.rstrip("/" + os.sep) or path))
    try:
        st = os.stat(parent)
    except OSError as exc:
        raise ConfigError(f"cannot create {path}: {os.strerror(exc.errno)}") from None
    if not stat.S_ISDIR(st.st_mode):
        raise ConfigError(f"cannot create {path}: {os.strerror(errno.ENOTDIR)}")


def check_outputs(outputs: dict[str, str | None], *, overwrite: bool,
                  inputs: dict[str, str | None] | None = None,
                  kinds: dict[str, str] | None = None) -> None:
    """Check file outputs before any work: none is an input or another output (by device and
    inode), a symbolic link, a device, a FIFO or a socket (never opened: a FIFO would block),
    none is in a missing folder, and none exists unless ``overwrite`` (``--overwrite``).

    ``kinds`` maps an option to ``"any"`` when it may be a folder (a ROS 2 bag)."""
    outputs_apart(inputs or {}, outputs)
    for name, path in outputs.items():
        if path is None:
            continue
        atomic.check_target(path, kind=(kinds or {}).get(name, "file"))
        _parent_ok(path)
        if not overwrite and os.path.lexists(path.rstrip("/" + os.sep) or path):
            raise _exists_error(path)


def check_folder_outputs(option: str, folder: str, names: list[str] | None, *, overwrite: bool,
                         inputs: dict[str, str | None] | None = None) -> None:
    """Check a folder output before any work: ``folder`` is a folder (or a link to one) or
    absent, and of the files the command writes in it (``names``; ``None``: any file, as for
    an experiment's folder) none is an input, a link, a device or a FIFO, and none exists
    unless ``overwrite``."""
    atomic.check_target(folder, kind="folder")
    if not os.path.isdir(folder):
        return
    if names is None:
        names = sorted(os.listdir(folder))
        if names and not overwrite:
            raise ConfigError(f"{option} {folder} holds files already (use --overwrite to "
                              "replace them)")
    paths = {f"{option} {name}": os.path.join(folder, name) for name in names}
    outputs_apart(inputs or {}, paths)
    for path in paths.values():
        atomic.check_target(path, kind="file")
        if not overwrite and os.path.lexists(path):
            raise _exists_error(path)


# --------------------------------------------------------------------------- old spellings
def deprecated(old: str, new: str) -> None:
    """Say on stderr that option ``old`` is now spelled ``new`` (still accepted for a release)."""
    click.echo(f"warning: {old} is deprecated and goes in the next release; use {new}", err=True)


def alias_value(new_value: Any, old_value: Any, new: str, old: str, *, unset: Any = None) -> Any:
    """The value of an option given under its new or its deprecated name (a warning for the
    old one; both at once is an error)."""
    if old_value is unset:
        return new_value
    deprecated(old, new)
    if new_value is not unset:
        raise ConfigError(f"give {new} only ({old} is its deprecated spelling)")
    return old_value
