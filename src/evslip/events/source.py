"""Where a path given for events becomes events: :func:`as_events` (at the bottom of the
stage: :mod:`evslip.events.ops` and the stages to the right take paths through it)."""

from __future__ import annotations

import os
from typing import Any

import numpy as np

from evslip.core import EventArray


def as_events(source: EventArray | np.ndarray | str | os.PathLike[str],
              **reader_options: Any) -> EventArray | np.ndarray:
    r"""The events a function was given: a path (``str`` or ``os.PathLike``) to a recording is
    read whole with :func:`evslip.io.read_events` (``reader_options`` forwarded, e.g.
    ``on_unsorted``), anything else is returned as it is, for the caller to check.

    One helper so that every function that takes an :class:`EventArray` takes a path the
    same way, with the same reader and the same errors (``EventFormatError`` naming the file
    and byte offset, ``ConfigError`` for an unknown option).

    >>> import tempfile, pathlib
    >>> path = pathlib.Path(tempfile.mkdtemp()) / "two.txt"
    >>> _ = path.write_text("0.000001 10 20 1\n0.000002 11 20 0\n")
    >>> ea = as_events(path)
    >>> len(ea), ea.geometry, ea.events["t"].tolist()
    (2, SensorGeometry(width=240, height=180), [1, 2])
    >>> as_events(ea) is ea
    True
    """
    if isinstance(source, (str, os.PathLike)):
        from evslip.io import read_events  # (io's readers load only for a path)

        return read_events(source, **reader_options)
    if reader_options:
        from evslip.errors import ConfigError

        raise ConfigError(f"reader options {sorted(reader_options)} are for a path; "
                          f"got {type(source).__name__}")
    return source
