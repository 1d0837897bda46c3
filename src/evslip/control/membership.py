"""Membership functions of fuzzy sets: triangular, trapezoidal and Gaussian.

Each shape is a small frozen dataclass that samples itself on a universe (a 1-D array of
grid points). The formulas are written exactly as scikit-fuzzy writes them
(``skfuzzy.membership.trimf``, ``trapmf``, ``gaussmf``), so a set sampled here and the same set
sampled by scikit-fuzzy are the same floating-point numbers; the engine then interpolates these
samples linearly, as scikit-fuzzy's ``ControlSystemSimulation`` does.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import ClassVar

import numpy as np

from evslip.errors import ConfigError


def _finite(name: str, values: tuple[float, ...]) -> tuple[float, ...]:
    out = []
    for v in values:
        if isinstance(v, bool) or not isinstance(v, (int, float, np.integer, np.floating)):
            raise ConfigError(f"{name}: parameters must be numbers, got {v!r}")
        if not math.isfinite(float(v)):
            raise ConfigError(f"{name}: parameters must be finite, got {v!r}")
        out.append(float(v))
    return tuple(out)


@dataclass(frozen=True)
class Triangular:
    """Triangle with feet ``a``, ``c`` and peak ``b`` (``a <= b <= c``); ``a == b`` or
    ``b == c`` gives a shoulder (membership 1 at the end point).

    Same formula as ``skfuzzy.membership.trimf``.
    """

    a: float
    b: float
    c: float
    shape: ClassVar[str] = "triangle"

    def __post_init__(self) -> None:
        a, b, c = _finite("triangle", (self.a, self.b, self.c))
        if not (a <= b <= c):
            raise ConfigError(f"triangle needs a <= b <= c, got {a}, {b}, {c}")
        object.__setattr__(self, "a", a)
        object.__setattr__(self, "b", b)
        object.__setattr__(self, "c", c)

    @property
    def params(self) -> tuple[float, ...]:
        return (self.a, self.b, self.c)

    def sample(self, x: np.ndarray) -> np.ndarray:
        """Membership at each point of ``x`` (1-D float array)."""
        x = np.asarray(x, dtype=np.float64)
        a, b, c = self.a, self.b, self.c
        y = np.zeros(len(x))
        if a != b:
            idx = np.nonzero((a < x) & (x < b))[0]
            y[idx] = (x[idx] - a) / float(b - a)
        if b != c:
            idx = np.nonzero((b < x) & (x < c))[0]
            y[idx] = (c - x[idx]) / float(c - b)
        y[x == b] = 1.0
        return y


@dataclass(frozen=True)
class Trapezoidal:
    """Trapezoid with feet ``a``, ``d`` and plateau ``[b, c]`` (``a <= b <= c <= d``).

    Same formula as ``skfuzzy.membership.trapmf``.
    """

    a: float
    b: float
    c: float
    d: float
    shape: ClassVar[str] = "trapezoid"

    def __post_init__(self) -> None:
        a, b, c, d = _finite("trapezoid", (self.a, self.b, self.c, self.d))
        if not (a <= b <= c <= d):
            raise ConfigError(f"trapezoid needs a <= b <= c <= d, got {a}, {b}, {c}, {d}")
        for name, v in zip("abcd", (a, b, c, d), strict=True):
            object.__setattr__(self, name, v)

    @property
    def params(self) -> tuple[float, ...]:
        return (self.a, self.b, self.c, self.d)

    def sample(self, x: np.ndarray) -> np.ndarray:
        """Membership at each point of ``x`` (1-D float array)."""
        x = np.asarray(x, dtype=np.float64)
        a, b, c, d = self.a, self.b, self.c, self.d
        y = np.ones(len(x))
        idx = np.nonzero(x <= b)[0]
        y[idx] = Triangular(a, b, b).sample(x[idx])
        idx = np.nonzero(x >= c)[0]
        y[idx] = Triangular(c, c, d).sample(x[idx])
        y[x < a] = 0.0
        y[x > d] = 0.0
        return y


#: Smallest Gaussian sigma: ``2 sigma^2`` stays a normal float (no underflow, no warning).
MIN_SIGMA = 1e-150


@dataclass(frozen=True)
class Gaussian:
    """Gaussian ``exp(-(x - mean)^2 / (2 sigma^2))``, ``sigma > 0``.

    Same formula as ``skfuzzy.membership.gaussmf``.
    """

    mean: float
    sigma: float
    shape: ClassVar[str] = "gaussian"

    def __post_init__(self) -> None:
        mean, sigma = _finite("gaussian", (self.mean, self.sigma))
        if not sigma > 0.0:
            raise ConfigError(f"gaussian needs sigma > 0, got {sigma}")
        if sigma < MIN_SIGMA:  # 2 sigma^2 would underflow to 0 (or lose its digits)
            raise ConfigError(f"gaussian needs sigma >= {MIN_SIGMA:g} (the square of a smaller "
                              f"sigma underflows), got {sigma:g}")
        object.__setattr__(self, "mean", mean)
        object.__setattr__(self, "sigma", sigma)

    @property
    def params(self) -> tuple[float, ...]:
        return (self.mean, self.sigma)

    def sample(self, x: np.ndarray) -> np.ndarray:
        """Membership at each point of ``x`` (1-D float array)."""
        x = np.asarray(x, dtype=np.float64)
        with np.errstate(over="ignore"):  # a huge distance is membership exp(-inf) = 0
            return np.exp(-((x - self.mean) ** 2.0) / (2 * self.sigma**2.0))


MembershipFunction = Triangular | Trapezoidal | Gaussian

#: shape name (as written in TOML files) -> (class, parameter names)
SHAPES: dict[str, tuple[type, tuple[str, ...]]] = {
    "triangle": (Triangular, ("a", "b", "c")),
    "trapezoid": (Trapezoidal, ("a", "b", "c", "d")),
    "gaussian": (Gaussian, ("mean", "sigma")),
}


def make_membership(shape: str, params) -> MembershipFunction:
    """Build a membership function from its shape name and parameter list.

    Raises
    ------
    ConfigError
        Unknown shape, wrong number of parameters, or invalid parameters.
    """
    if shape not in SHAPES:
        raise ConfigError(f"unknown shape {shape!r} (known: {', '.join(SHAPES)})")
    cls, names = SHAPES[shape]
    params = tuple(params)
    if len(params) != len(names):
        raise ConfigError(
            f"{shape} needs {len(names)} parameters ({', '.join(names)}), got {len(params)}"
        )
    return cls(*params)
