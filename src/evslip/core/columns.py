"""Checked conversion of other programs' columns to the fields of :data:`EVENT_DTYPE`.

Every reader that takes whole arrays from a container (HDF5, ``.npy`` / ``.npz``, AEDAT4)
turns them into event fields with these functions, never with a bare cast (which would
truncate ``1.7`` to 1, wrap ``x = 65636`` to 100, read ``p = 257`` as 1 and NaN as 0). The
rules, the same for every reader:

- ``t``: integers or floating point (not bool, strings, compounds, references); finite; in
  int64 microseconds after scaling by the unit. Without a unit, integers are microseconds and
  floats must be integral. Finer times are rounded to the nearest microsecond, halves upward
  (``floor(t + 1/2)``: monotonic, so sorted input stays sorted).
- ``x``, ``y``: integral values (``12.0`` is, ``12.5`` is not) in ``0..MAX_COORD``.
- ``p``: bool (a stored byte other than 0/1 is an error), or one of ``1`` (ON) and ``0`` /
  ``-1`` (OFF).

A violation is a :class:`ColumnError` naming the first bad element; readers turn it into an
``EventFormatError`` with the file and the dataset, field or column.
"""

from __future__ import annotations

import numpy as np

from evslip.core.geometry import MAX_COORD

INT64_MIN = -(1 << 63)
INT64_MAX = (1 << 63) - 1
#: Decimal exponent from a time unit to microseconds.
TIME_UNIT_EXP = {"s": 6, "ms": 3, "us": 0, "ns": -3}

_KINDS = {"t": "iuf", "x": "iuf", "y": "iuf", "p": "biuf"}
_NEED = {"t": "numbers (integer or floating point)", "x": "integral numbers",
         "y": "integral numbers", "p": "bool or the integers 1 / 0 / -1"}
_KIND_NAMES = {"b": "boolean", "i": "integer", "u": "unsigned integer", "f": "floating point",
               "c": "complex", "S": "byte string", "U": "string", "O": "object: reference or "
               "variable-length", "V": "compound, array or opaque", "M": "datetime",
               "m": "timedelta"}


class ColumnError(ValueError):
    """A column cannot be read as an event field.

    ``reason`` says why; ``index`` is the first bad element of the column (``None`` when the
    dtype itself is refused).
    """

    def __init__(self, reason: str, index: int | None = None) -> None:
        super().__init__(reason if index is None else f"element {index}: {reason}")
        self.reason = reason
        self.index = index


def column_dtype_problem(dtype: np.dtype, role: str) -> str | None:
    """Why a column of ``dtype`` cannot hold the event field ``role`` (``None`` if it can).

    >>> column_dtype_problem(np.dtype("S4"), "t")
    'has dtype |S4 (byte string); t must be numbers (integer or floating point)'
    """
    dtype = np.dtype(dtype)
    kind = "V" if dtype.names is not None or dtype.subdtype is not None else dtype.kind
    if kind in _KINDS[role]:
        return None
    return f"has dtype {dtype} ({_KIND_NAMES.get(kind, kind)}); {role} must be {_NEED[role]}"


def _checked(values: np.ndarray, role: str) -> np.ndarray:
    values = np.asarray(values)
    problem = column_dtype_problem(values.dtype, role)
    if problem is not None:
        raise ColumnError(problem)
    return values


def _first(bad: np.ndarray) -> int:
    return int(np.flatnonzero(bad)[0])


def _show(value: np.generic) -> str:
    return repr(value.item() if isinstance(value, np.generic) else value)


def coordinate_column(values: np.ndarray, role: str = "x") -> np.ndarray:
    """``values`` as uint16 coordinates, each an integral value in ``0..MAX_COORD``.

    >>> coordinate_column(np.array([3.0, 65535])).tolist()
    [3, 65535]
    >>> coordinate_column(np.array([1, 65636]), "x")
    Traceback (most recent call last):
    ...
    evslip.core.columns.ColumnError: element 1: x=65636 is not an integer in 0..65535
    """
    values = _checked(values, role)
    if values.dtype.kind == "f":
        with np.errstate(invalid="ignore"):
            bad = ~((values >= 0) & (values <= MAX_COORD) & (values == np.floor(values)))
    else:
        bad = (values < 0) | (values > MAX_COORD)
    if bad.any():
        i = _first(bad)
        raise ColumnError(f"{role}={_show(values[i])} is not an integer in 0..{MAX_COORD}", i)
    return values.astype(np.uint16)


def polarity_column(values: np.ndarray) -> np.ndarray:
    """``values`` as int8 polarities (1 ON, 0 OFF) from bool, or 1 / 0 / -1.

    >>> polarity_column(np.array([1, -1, 0])).tolist()
    [1, 0, 0]
    """
    values = _checked(values, "p")
    if values.dtype.kind == "b":
        raw = np.ascontiguousarray(values).view(np.uint8)  # a bool stored as byte 2 is corrupt
        bad = raw > 1
        if bad.any():
            i = _first(bad)
            raise ColumnError(f"boolean polarity stored as byte {int(raw[i])}, not 0 or 1", i)
        return values.astype(np.int8)
    bad = ~((values == 1) | (values == 0) | (values == -1))
    if bad.any():
        i = _first(bad)
        raise ColumnError(f"polarity {_show(values[i])} is not 1 (ON) or 0 / -1 (OFF)", i)
    return (values > 0).astype(np.int8)


def time_column_us(values: np.ndarray, unit: str | None = None) -> np.ndarray:
    """``values`` as int64 microseconds.

    ``unit``: ``"s"``, ``"ms"``, ``"us"``, ``"ns"``, or ``None`` (integers are microseconds;
    floats too, and must then be integral). Rounded to the nearest microsecond, halves upward.

    >>> time_column_us(np.array([1499, 1500, -1500]), "ns").tolist()
    [1, 2, -1]
    >>> time_column_us(np.array([49.007117999]), "s").tolist()
    [49007118]
    """
    values = _checked(values, "t")
    if unit is not None and unit not in TIME_UNIT_EXP:
        raise ValueError(f"unit={unit!r} is not one of {', '.join(TIME_UNIT_EXP)}")
    exp = TIME_UNIT_EXP[unit or "us"]
    if values.dtype.kind == "f":
        finite = np.isfinite(values)
        if not finite.all():
            i = _first(~finite)
            raise ColumnError(f"t={_show(values[i])} is not a finite time", i)
        values = values.astype(np.float64)
        if unit is None:
            frac = values != np.floor(values)
            if frac.any():
                i = _first(frac)
                raise ColumnError(f"t={_show(values[i])} is not an integral number of "
                                  "microseconds (floating-point times without a unit must be)", i)
        scaled = np.floor(values * 10.0**exp + 0.5)
        bad = (scaled < -(2.0**63)) | (scaled >= 2.0**63)
        if bad.any():
            i = _first(bad)
            raise ColumnError(f"t={_show(values[i])} does not fit int64 microseconds", i)
        return scaled.astype(np.int64)
    if values.dtype.kind == "u" and values.dtype.itemsize == 8:
        bad = values > INT64_MAX
        if bad.any():
            i = _first(bad)
            raise ColumnError(f"t={_show(values[i])} does not fit int64 microseconds", i)
    tt = values.astype(np.int64)
    if exp > 0:
        limit = INT64_MAX // 10**exp
        bad = (tt > limit) | (tt < -limit)
        if bad.any():
            i = _first(bad)
            raise ColumnError(f"t={_show(values[i])} does not fit int64 microseconds", i)
        return tt * np.int64(10**exp)
    if exp < 0:
        div = np.int64(10**-exp)
        q, r = np.divmod(tt, div)
        return q + (2 * r >= div)
    return tt
