"""Plain-Python twin of ``evslip.io._kernels.parse_text``: slow, obviously correct, tests only.

Each event line is split on blanks / one comma or semicolon; the time is converted with
``fractions.Fraction`` (exact decimal arithmetic) and rounded to the nearest microsecond,
halves upward (``floor(t + 1/2)``); it must fit int64.
"""

from __future__ import annotations

import math
import re
from fractions import Fraction

import numpy as np

from evslip.core import EVENT_DTYPE

_UNIT = {"s": 10**6, "ms": 10**3, "us": 1, "ns": Fraction(1, 1000)}
_NUMBER = re.compile(r"^[+-]?(\d+\.?\d*|\.\d+)([eE][+-]?\d+)?$")


def naive_parse(text: str, *, time_unit: str = "s", columns: str = "txyp") -> np.ndarray:
    rows = []
    for raw in text.replace("\r", "\n").split("\n"):
        line = raw.strip()
        if not line or line[0] in "#%" or line[0].isalpha():
            continue
        fields = [f for f in re.split(r"[ \t]*[,;][ \t]*|[ \t]+", line.strip(" \t,;")) if f != ""]
        assert len(fields) == 4, line
        assert all(_NUMBER.match(f) for f in fields), line
        value = dict(zip(columns, fields, strict=True))
        t = math.floor(Fraction(value["t"]) * _UNIT[time_unit] + Fraction(1, 2))
        assert -(2**63) <= t < 2**63, line
        x = Fraction(value["x"])
        y = Fraction(value["y"])
        p = Fraction(value["p"])
        assert x.denominator == 1 and y.denominator == 1 and p in (-1, 0, 1), line
        rows.append((t, int(x), int(y), 1 if p == 1 else 0))
    out = np.empty(len(rows), dtype=EVENT_DTYPE)
    for i, row in enumerate(rows):
        out[i] = row
    return out
