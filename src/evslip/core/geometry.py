"""Sensor geometry: the pixel array an event stream lives on."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

#: Largest pixel coordinate ``x`` or ``y``: the event dtype stores them as uint16, and every
#: reader accepts exactly 0..MAX_COORD.
MAX_COORD = 65535
#: Largest sensor width or height: a sensor of MAX_SENSOR_SIZE columns holds x = MAX_COORD.
MAX_SENSOR_SIZE = MAX_COORD + 1


@dataclass(frozen=True)
class SensorGeometry:
    """Width (columns, x) and height (rows, y) of a sensor in pixels, 1..:data:`MAX_SENSOR_SIZE`
    (so that every uint16 coordinate fits some sensor).

    >>> SensorGeometry(240, 180).shape
    (180, 240)
    """

    width: int
    height: int

    def __post_init__(self) -> None:
        for name in ("width", "height"):
            value = getattr(self, name)
            if not isinstance(value, (int, np.integer)) or isinstance(value, bool) or value <= 0:
                raise ValueError(f"SensorGeometry.{name} must be a positive integer, got {value!r}")
            if value > MAX_SENSOR_SIZE:
                raise ValueError(f"SensorGeometry.{name}={value} is more than {MAX_SENSOR_SIZE}: "
                                 f"coordinates are uint16, 0..{MAX_COORD}")
        object.__setattr__(self, "width", int(self.width))
        object.__setattr__(self, "height", int(self.height))

    @property
    def shape(self) -> tuple[int, int]:
        """``(height, width)``: the shape of per-pixel arrays, indexed ``[y, x]``."""
        return (self.height, self.width)

    @property
    def num_pixels(self) -> int:
        return self.width * self.height

    def contains(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        """Boolean mask of coordinates inside the sensor."""
        return (np.asarray(x) < self.width) & (np.asarray(y) < self.height)

    def __str__(self) -> str:
        return f"{self.width}x{self.height}"


#: iniVation DAVIS 240C, the camera of the paper.
DAVIS240C = SensorGeometry(240, 180)
#: iniVation DAVIS 346.
DAVIS346 = SensorGeometry(346, 260)


def geometry_from_values(width: object, height: object) -> SensorGeometry:
    """A :class:`SensorGeometry` from values read out of a file (attributes, 0-d arrays):
    each must be one integral number (``240``, ``240.0`` or the text ``"240"``; not ``240.5``,
    ``True`` or ``"240 px"``).

    Raises :class:`ValueError` saying which value is wrong.

    >>> geometry_from_values(np.array(240), np.float64(180.0))
    SensorGeometry(width=240, height=180)
    """
    sizes = []
    for name, value in (("width", width), ("height", height)):
        arr = np.asarray(value)
        if arr.size == 1 and arr.dtype.kind in "SU":
            text = arr.reshape(-1)[0].item()
            text = (text.decode("ascii", "replace") if isinstance(text, bytes) else text).strip()
            if text.isascii() and text.isdigit():
                arr = np.asarray(int(text))
        if arr.size != 1 or arr.dtype.kind not in "iuf":
            raise ValueError(f"{name}={value!r} is not one number")
        v = arr.reshape(-1)[0]
        if arr.dtype.kind == "f" and not (np.isfinite(v) and v == np.floor(v)):
            raise ValueError(f"{name}={v.item()!r} is not an integer")
        if not 1 <= v <= MAX_SENSOR_SIZE:
            raise ValueError(f"{name}={v.item()!r} is not in 1..{MAX_SENSOR_SIZE}")
        sizes.append(int(v))
    return SensorGeometry(*sizes)
