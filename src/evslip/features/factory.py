"""``make_detector``: build a feature detector by name, preset and overrides."""

from __future__ import annotations

import dataclasses

from evslip.core import DAVIS240C, SensorGeometry
from evslip.errors import ConfigError
from evslip.features.arcstar import ARCSTAR_PRESETS, ArcStarDetector
from evslip.features.base import FeatureDetector
from evslip.features.fast import FAST_PRESETS, FastDetector
from evslip.features.harris import HARRIS_PRESETS, HarrisDetector

#: name -> (detector class, presets, default preset)
DETECTORS = {
    "harris": (HarrisDetector, HARRIS_PRESETS, "paper"),
    "fast": (FastDetector, FAST_PRESETS, "rpg"),
    "arcstar": (ArcStarDetector, ARCSTAR_PRESETS, "reference"),
}


def make_detector(name: str, *, preset: str | None = None,
                  geometry: SensorGeometry = DAVIS240C, threads: int = 1,
                  **overrides) -> FeatureDetector:
    """Build the detector ``name`` ("harris", "fast", "arcstar") from a preset.

    Parameters
    ----------
    name:
        Detector name.
    preset:
        Preset name; ``None`` picks the detector's default (``paper`` for harris, ``rpg`` for
        fast, ``reference`` for arcstar). Every detector has ``paper`` (what the paper used).
    geometry:
        Sensor size.
    threads:
        1, or 2 for e-Harris on two threads (:mod:`evslip.features.threads`).
    **overrides:
        Config fields to change, e.g. ``corner_threshold=12.0``.

    Raises
    ------
    ConfigError
        Unknown name, preset or field, or an invalid value.

    Examples
    --------
    >>> make_detector("harris", preset="rpg", queue_size=30).config.queue_size
    30
    """
    if name not in DETECTORS:
        raise ConfigError(f"unknown feature detector {name!r}; choose one of {sorted(DETECTORS)}")
    cls, presets, default = DETECTORS[name]
    preset = default if preset is None else preset
    if preset not in presets:
        raise ConfigError(f"detector {name!r} has no preset {preset!r}; choose one of "
                          f"{sorted(presets)}")
    config = presets[preset]
    if overrides:
        fields = {f.name for f in dataclasses.fields(config)}
        unknown = sorted(set(overrides) - fields)
        if unknown:
            raise ConfigError(f"{type(config).__name__} has no parameter {', '.join(unknown)}; "
                              f"parameters: {sorted(fields)}")
        config = dataclasses.replace(config, **overrides)
    if threads == 1:
        return cls(config, geometry)
    if cls is not HarrisDetector:
        raise ConfigError(f"threads={threads!r}: only the harris detector runs on more than "
                          f"one thread ({name} takes 1)")
    return cls(config, geometry, threads=threads)
