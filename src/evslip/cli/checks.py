"""Parameter types and checks the commands share, so that bad input is one ``error:`` line."""

from __future__ import annotations

import math
import os
from typing import Any

import click

from evslip.errors import ConfigError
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
    is read) or the same file as another output (one would silently replace the other)."""
    def same(a: str, b: str) -> bool:
        if os.path.exists(a) and os.path.exists(b):
            return os.path.samefile(a, b)
        return os.path.abspath(a) == os.path.abspath(b)

    given_in = [(k, v) for k, v in inputs.items() if v is not None]
    given_out = [(k, v) for k, v in outputs.items() if v is not None]
    for name, out in given_out:
        for in_name, src in given_in:
            if same(out, src):
                raise ConfigError(f"{name} {out} is the input file ({in_name}): it would be "
                                  "overwritten; write elsewhere")
    for i, (name, out) in enumerate(given_out):
        for other, out2 in given_out[i + 1:]:
            if same(out, out2):
                raise ConfigError(f"{name} and {other} are the same file ({out})")
