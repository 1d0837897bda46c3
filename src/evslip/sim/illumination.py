"""Light on the box face: ambient light, the moving LED of the paper, mains flicker.

The paper varies the illumination with a white LED held by Baxter's other arm, 25 cm from the
grasped box, moved "in the x-z plane in the sequence of up, down, right and left moving back
and forth from center". Here the LED is a Lambertian point source of luminous intensity
``I`` (cd) at ``distance_mm`` from the face plane; its illuminance on a face point at distance
``r`` is ``I cos(theta) / r^2 = I z / r^3`` (lux, with lengths in metres). The ambient light
is uniform. Room lights on the mains flicker at twice the mains frequency (100 Hz in 50 Hz
countries, 120 Hz in 60 Hz ones); the flicker is a sinusoidal modulation of the *ambient*
component with the given depth ``(max - min) / (max + min)`` (IEEE 1789 "percent flicker");
the LED is taken as DC-driven. Everything reaching the face passes the acrylic finger plate,
which transmits about 92 % of visible light (PMMA).

Units: illuminance in lux. The DVS model takes ``reflectance * irradiance`` (a luminance
proxy in lux) as its input.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from evslip.errors import ConfigError
from evslip.sim import _render_kernels as rk
from evslip.sim.camera import PinholeCamera

__all__ = ["Illumination", "IlluminationConfig", "LedConfig", "ILLUMINATION_PRESETS"]

_DIRECTIONS = {"up": (0.0, -1.0), "down": (0.0, 1.0), "right": (1.0, 0.0), "left": (-1.0, 0.0)}


@dataclass(frozen=True)
class LedConfig:
    """The moving LED of the paper's illumination test.

    Parameters
    ----------
    luminous_intensity_cd:
        On-axis luminous intensity (default 100 cd: a small 1-3 W white LED spot; gives
        1600 lux at 25 cm, a few times the ambient level, as a desk lamp would).
    distance_mm:
        Distance of the LED from the face plane (paper: 25 cm).
    amplitude_mm:
        How far each excursion goes from the centre (default 150 mm).
    speed_mm_s:
        LED speed along its path (default 150 mm/s, a slow arm motion).
    sequence:
        Directions of the back-and-forth excursions from the centre, in image terms
        (``up`` = towards row 0); the sequence repeats.
    start_s:
        Time the motion starts; before, the LED rests at the centre.
    """

    luminous_intensity_cd: float = 100.0
    distance_mm: float = 250.0
    amplitude_mm: float = 150.0
    speed_mm_s: float = 150.0
    sequence: tuple[str, ...] = ("up", "down", "right", "left")
    start_s: float = 0.0

    def __post_init__(self) -> None:
        for name in ("luminous_intensity_cd", "amplitude_mm", "speed_mm_s", "start_s"):
            value = getattr(self, name)
            if not np.isfinite(value) or value < 0:
                raise ConfigError(f"LedConfig.{name} must be a finite number >= 0, got {value!r}")
        if not np.isfinite(self.distance_mm) or self.distance_mm <= 0:
            raise ConfigError(f"LedConfig.distance_mm must be positive, got {self.distance_mm!r}")
        if not self.sequence or any(d not in _DIRECTIONS for d in self.sequence):
            raise ConfigError(f"LedConfig.sequence must be a non-empty sequence of "
                              f"{sorted(_DIRECTIONS)}, got {self.sequence!r}")

    def corners_s(self, t0_s: float, t1_s: float) -> list[float]:
        """Times in ``(t0_s, t1_s)`` where the path turns (start, far ends, centre), sorted.

        Between them the LED moves on a straight line at constant speed, so its field is
        smooth in time there (what :class:`evslip.sim.vision.VisionPipeline` relies on
        when it interpolates the field between key frames).
        """
        if self.amplitude_mm == 0 or self.speed_mm_s == 0 or t1_s <= t0_s:
            return []
        half_s = self.amplitude_mm / self.speed_mm_s
        k = max(0, math.floor((t0_s - self.start_s) / half_s))
        out = []
        while True:
            t = self.start_s + k * half_s
            if t >= t1_s:
                return out
            if t > t0_s:
                out.append(t)
            k += 1

    def position_mm(self, t_s: float) -> tuple[float, float]:
        """LED position ``(x, y)`` parallel to the face, relative to the optical axis."""
        if self.amplitude_mm == 0 or self.speed_mm_s == 0 or t_s <= self.start_s:
            return (0.0, 0.0)
        leg_s = 2.0 * self.amplitude_mm / self.speed_mm_s  # out and back
        t = t_s - self.start_s
        k = int(t // leg_s)
        phase = (t - k * leg_s) / leg_s  # 0..1 over one out-and-back excursion
        reach = self.amplitude_mm * (1.0 - abs(1.0 - 2.0 * phase))
        dx, dy = _DIRECTIONS[self.sequence[k % len(self.sequence)]]
        return (dx * reach, dy * reach)


@dataclass(frozen=True)
class IlluminationConfig:
    """Illumination of the box face.

    Parameters
    ----------
    ambient_lux:
        Uniform ambient illuminance (default 300 lux, the lower end of what EN 12464-1 asks
        for laboratories and workshops).
    led:
        The moving LED, or ``None``.
    flicker_hz:
        Ambient flicker frequency: 0 (none), 100 (50 Hz mains) or 120 (60 Hz mains).
    flicker_depth:
        Modulation depth of the ambient light, ``(max - min) / (max + min)`` in [0, 1]
        (LED/fluorescent room lights: from a few % to 30 %+).
    transmission:
        Fraction of the light passing the acrylic plate (PMMA: 0.92).
    """

    ambient_lux: float = 300.0
    led: LedConfig | None = None
    flicker_hz: float = 0.0
    flicker_depth: float = 0.0
    transmission: float = 0.92

    def __post_init__(self) -> None:
        if not np.isfinite(self.ambient_lux) or self.ambient_lux < 0:
            raise ConfigError(f"ambient_lux must be >= 0, got {self.ambient_lux!r}")
        if self.led is not None and not isinstance(self.led, LedConfig):
            raise ConfigError("IlluminationConfig.led must be a LedConfig or None")
        if not np.isfinite(self.flicker_hz) or self.flicker_hz < 0:
            raise ConfigError(f"flicker_hz must be >= 0, got {self.flicker_hz!r}")
        if not (0.0 <= self.flicker_depth <= 1.0):
            raise ConfigError(f"flicker_depth must lie in [0, 1], got {self.flicker_depth!r}")
        if not (0.0 < self.transmission <= 1.0):
            raise ConfigError(f"transmission must lie in (0, 1], got {self.transmission!r}")


#: Named configurations: steady room light; the paper's moving LED; LED plus 100 Hz flicker.
ILLUMINATION_PRESETS = {
    "steady": IlluminationConfig(),
    "moving-led": IlluminationConfig(led=LedConfig()),
    "moving-led-flicker": IlluminationConfig(led=LedConfig(), flicker_hz=100.0,
                                             flicker_depth=0.1),
}


class Illumination:
    """Irradiance on the box face as a function of time.

    ``at(t_s)`` returns a Python float (lux) when the field is uniform (no LED) and a float32
    ``(H, W)`` array otherwise (pixel ``[y, x]`` sees the face point imaged there).

    Parameters
    ----------
    config:
        An :class:`IlluminationConfig` or the name of a preset in :data:`ILLUMINATION_PRESETS`.
    camera:
        Maps pixels to face points (default :class:`~evslip.sim.camera.PinholeCamera()`).

    Examples
    --------
    >>> Illumination(IlluminationConfig(ambient_lux=500.0)).at(0.0)
    460.0
    """

    def __init__(self, config: IlluminationConfig | str = "steady", *,
                 camera: PinholeCamera | None = None) -> None:
        if isinstance(config, str):
            if config not in ILLUMINATION_PRESETS:
                raise ConfigError(f"unknown illumination preset {config!r}; choose one of "
                                  f"{', '.join(ILLUMINATION_PRESETS)}")
            config = ILLUMINATION_PRESETS[config]
        if not isinstance(config, IlluminationConfig):
            raise ConfigError("Illumination needs an IlluminationConfig or a preset name")
        self.config = config
        self.camera = camera if camera is not None else PinholeCamera()
        self._xs_mm, self._ys_mm = self.camera.pixel_centres_mm()
        self._buffer: np.ndarray | None = None

    @property
    def is_uniform(self) -> bool:
        """True when ``at`` returns a scalar (no LED)."""
        return self.config.led is None

    def gain(self, t_s: float) -> float:
        """Flicker factor of the ambient light at ``t_s`` (1 without flicker)."""
        c = self.config
        if c.flicker_hz == 0 or c.flicker_depth == 0:
            return 1.0
        return 1.0 + c.flicker_depth * math.cos(2.0 * math.pi * c.flicker_hz * t_s)

    def at(self, t_s: float, out: np.ndarray | None = None):
        """Irradiance at time ``t_s`` (seconds): float (uniform) or float32 (H, W) lux.

        ``out`` (float32, (H, W)) is filled and returned when the field is not uniform;
        without it a buffer owned by this object is reused, so copy it to keep it.
        """
        if not np.isfinite(t_s):
            raise ConfigError(f"illumination time must be finite, got {t_s!r}")
        c = self.config
        ambient = c.ambient_lux * self.gain(t_s)
        if c.led is None:
            return float(c.transmission * ambient)
        if out is None:
            if self._buffer is None:
                self._buffer = np.empty(self.camera.geometry.shape, dtype=np.float32)
            out = self._buffer
        lx, ly = c.led.position_mm(t_s)
        rk.led_field(out, self._xs_mm, self._ys_mm, lx, ly, c.led.distance_mm,
                     c.led.luminous_intensity_cd, ambient, c.transmission)
        return out

    def ambient_lux_at(self, t_s: float) -> float:
        """The uniform part of the irradiance at ``t_s`` (ambient with flicker, after the plate)."""
        c = self.config
        return float(c.transmission * c.ambient_lux * self.gain(t_s))

    def led_at(self, t_s: float, out: np.ndarray) -> np.ndarray:
        """The LED's part of the irradiance at ``t_s`` (float32 (H, W) lux, after the plate)
        into ``out``; ``at(t_s) = ambient_lux_at(t_s) + led_at(t_s)`` up to float32 rounding."""
        c = self.config
        if c.led is None:
            out.fill(0.0)
            return out
        lx, ly = c.led.position_mm(t_s)
        rk.led_field(out, self._xs_mm, self._ys_mm, lx, ly, c.led.distance_mm,
                     c.led.luminous_intensity_cd, 0.0, c.transmission)
        return out

    def mean_lux(self, t_s: float) -> float:
        """Mean irradiance over the field of view at ``t_s``."""
        value = self.at(t_s)
        return float(value) if np.isscalar(value) else float(np.mean(value, dtype=np.float64))
