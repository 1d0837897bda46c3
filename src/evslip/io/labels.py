"""Per-event labels written as a ``.npy`` file while they are produced (``evslip features
--out``): the bytes ``np.save`` of the whole array writes, without holding the array."""

from __future__ import annotations

from typing import BinaryIO

import numpy as np

from evslip.errors import ConfigError


class LabelsFile:
    """int8 labels appended to an open ``.npy`` file as they are produced: what ``np.save``
    of the whole array writes, without holding it.

    The header is written first for 0 labels and rewritten with the count by :meth:`finish`.
    numpy pads a version 1.0 header to a multiple of 64 bytes (128 here for any count below
    10**19), so the rewritten header has the same length and the data stays where it is; a
    header that would not fit is refused rather than written over the data.
    """

    _DESCR = np.lib.format.dtype_to_descr(np.dtype(np.int8))

    def __init__(self, fh: BinaryIO) -> None:
        self._fh = fh
        self.n_labels = 0
        self._header_bytes = self._write_header(0)

    def _write_header(self, n: int) -> int:
        self._fh.seek(0)
        np.lib.format.write_array_header_1_0(
            self._fh, {"descr": self._DESCR, "fortran_order": False, "shape": (n,)})
        return self._fh.tell()

    def append(self, labels: np.ndarray) -> None:
        """Write a chunk's labels after the previous ones."""
        self._fh.write(np.ascontiguousarray(labels, dtype=np.int8).tobytes())
        self.n_labels += int(labels.shape[0])

    def finish(self) -> None:
        """Rewrite the header with the number of labels written."""
        end = self._fh.tell()
        if self._write_header(self.n_labels) != self._header_bytes:  # never below 10**19
            raise ConfigError(f"{self.n_labels} labels do not fit the .npy header written")
        self._fh.seek(end)
