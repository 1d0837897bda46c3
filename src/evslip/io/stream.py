"""The streaming reader interface every format implements.

A reader is opened on a path, knows its sensor geometry and metadata before the first
event, and yields chunks (structured arrays of :data:`evslip.core.EVENT_DTYPE`) of at
most ``chunk_size`` events, globally sorted by ``t``. Memory stays bounded by the chunk
size whatever the file size. Decoder state that must survive chunk boundaries lives in the
reader, so the concatenated chunks never depend on ``chunk_size``.
"""

from __future__ import annotations

import os
from abc import ABC, abstractmethod
from collections.abc import Iterator
from typing import Any

import numpy as np

from evslip.core import EVENT_DTYPE, EventArray, SensorGeometry, empty_events
from evslip.errors import ConfigError

#: Default number of events per chunk (16 MiB of events).
DEFAULT_CHUNK_SIZE = 1 << 20
#: Largest chunk: 64 Mi events (~0.9 GB of buffers); a larger one only fails to allocate.
MAX_CHUNK_SIZE = 1 << 26


class EventStream(ABC):
    """Base class of every reader: iterate for chunks, or :meth:`read_all` for one array."""

    #: Short format name (``"text"``, ``"hdf5"``, ``"rosbag1"``, ``"evt3"``...).
    format_name: str = "?"

    def __init__(self, path: str | os.PathLike[str], *, chunk_size: int = DEFAULT_CHUNK_SIZE) -> None:
        if not isinstance(chunk_size, (int, np.integer)) or not 0 < chunk_size <= MAX_CHUNK_SIZE:
            # (ConfigError is a ValueError too)
            raise ConfigError(f"chunk_size must be an integer in 1..{MAX_CHUNK_SIZE}, got "
                              f"{chunk_size!r}")
        self.path = os.fspath(path)
        self.chunk_size = int(chunk_size)

    @property
    @abstractmethod
    def geometry(self) -> SensorGeometry:
        """Sensor size of the recording."""

    @property
    def metadata(self) -> dict[str, Any]:
        """Source description: at least ``path`` and ``format``."""
        return {"path": self.path, "format": self.format_name}

    @abstractmethod
    def _chunks(self) -> Iterator[np.ndarray]:
        """Yield event chunks in time order (each at most ``chunk_size`` long)."""

    def __iter__(self) -> Iterator[np.ndarray]:
        return self._chunks()

    def read_all(self) -> EventArray:
        """Read every event into one :class:`EventArray`."""
        parts = [c for c in self._chunks() if c.size]
        events = np.concatenate(parts) if parts else empty_events(0)
        return EventArray(events.astype(EVENT_DTYPE, copy=False), self.geometry, self.metadata,
                          validate=False)

    def close(self) -> None:  # noqa: B027 - readers holding handles override it
        """Release file handles."""

    def __enter__(self) -> EventStream:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
