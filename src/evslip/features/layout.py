"""What the detectors and their numba kernels agree on about the state they share: the
"never fired" sentinel, the two Bresenham circles and their flat offsets, and the packing of
e-Harris's gradient rows.

It sits at the bottom of ``evslip.features`` and imports nothing of it (NumPy only, no numba),
so that ``_kernels`` can use these constants without importing the detector modules, and the
detector modules can build their state without importing numba (which loads with the first
chunk, not with the package).
"""

from __future__ import annotations

import numpy as np

#: "This pixel never fired": older than every real timestamp or arrival counter.
NEVER = np.iinfo(np.int64).min

# Bresenham circles of radius 3 (16 pixels) and 4 (20 pixels), as (dx, dy), clockwise from
# straight below (+y), in the order used by e-FAST (Mueggler et al. 2017) and ARC*
# (Alzugaray & Chli 2018); the order matters for ARC*'s arc growth and e-FAST's arc starts.
CIRCLE3 = np.array(
    [[0, 3], [1, 3], [2, 2], [3, 1], [3, 0], [3, -1], [2, -2], [1, -3],
     [0, -3], [-1, -3], [-2, -2], [-3, -1], [-3, 0], [-3, 1], [-2, 2], [-1, 3]],
    dtype=np.int64,
)
CIRCLE4 = np.array(
    [[0, 4], [1, 4], [2, 3], [3, 2], [4, 1], [4, 0], [4, -1], [3, -2], [2, -3], [1, -4],
     [0, -4], [-1, -4], [-2, -3], [-3, -2], [-4, -1], [-4, 0], [-4, 1], [-3, 2], [-2, 3],
     [-1, 4]],
    dtype=np.int64,
)

#: Cells of the search-start memory of ``harris_kernel``: 2**3 = 8 pixels square.
GUESS_CELL_SHIFT = 3

#: Bias of one 8-bit field of the packed gradient rows (|gradient| <= 16 * 6 = 96 < 128),
#: shared by ``HarrisDetector`` (which packs) and ``harris_kernel`` (which unpacks).
FIELD_BIAS = 128


def circle_offsets(circle: np.ndarray, width: int) -> np.ndarray:
    """Flat offsets ``dy * width + dx`` of a circle in a row-major SAE plane ``width`` wide.

    >>> circle_offsets(CIRCLE3, 240)[:3].tolist()
    [720, 721, 482]
    """
    return np.ascontiguousarray(circle[:, 1] * width + circle[:, 0], dtype=np.int64)


def both_circle_offsets(width: int) -> tuple[np.ndarray, np.ndarray]:
    """The offsets of the radius-3 and radius-4 circles, the pair e-FAST and ARC* test."""
    return circle_offsets(CIRCLE3, width), circle_offsets(CIRCLE4, width)
