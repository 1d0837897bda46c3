"""The ATI Nano17 force/torque sensor under the F/T finger's plate.

The sensor reports the wrench the grasped object exerts on the F/T finger's plate, taken about
the centre of the plate's contact face (the contact), in the *sensor frame*:

- ``z`` along the grip axis, pointing from the object into the finger (world +y): the grip's
  normal force is ``+fz``;
- ``x`` along world x (the finger's width);
- ``y = z x x``, pointing down (world -z): the object's weight carried by this finger is
  ``+fy``.

Sensor model (:class:`FTParams`, defaults for the SI-12-0.12 calibration, whose force
resolution is the paper's "0.318 gram-force" (Sec. IV-A: 1/320 N = 3.125e-3 N = 0.319 gf)):
additive Gaussian noise of one count rms (``noise_counts``, an assumption: ATI quotes the
resolution as the smallest detectable change), quantisation to the resolution, saturation at the
calibrated range, sampling at ``sample_rate_hz`` (the Net F/T box streams at up to 7 kHz;
1 kHz by default).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from evslip.errors import ConfigError
from evslip.io.rosbag import WRENCH_DTYPE  # noqa: F401  (the F/T rows' dtype, re-exported)

#: F/T samples: ``t`` int64 us, forces (N) and torques (N m) in the sensor frame. The same

#: Rows are the sensor axes in world coordinates (see the module docstring).
SENSOR_FROM_WORLD = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]])


@dataclass(frozen=True)
class FTParams:
    """ATI Nano17 model (SI-12-0.12 calibration).

    Parameters
    ----------
    sample_rate_hz:
        Output rate.
    force_resolution_n:
        1/320 N (ATI Nano17 SI-12-0.12), the paper's 0.318 gf.
    torque_resolution_nm:
        1/64 N mm.
    noise_counts:
        Gaussian noise, in counts (resolutions) rms.
    force_range_n:
        Saturation of ``fx, fy, fz`` (SI-12-0.12: 12, 12, 17 N).
    torque_range_nm:
        Saturation of ``tx, ty, tz`` (SI-12-0.12: 120 N mm each).
    """

    sample_rate_hz: float = 1000.0
    force_resolution_n: float = 1.0 / 320.0
    torque_resolution_nm: float = 1.0 / 64000.0
    noise_counts: float = 1.0
    force_range_n: tuple[float, float, float] = (12.0, 12.0, 17.0)
    torque_range_nm: tuple[float, float, float] = (0.12, 0.12, 0.12)

    def __post_init__(self) -> None:
        for name in ("sample_rate_hz", "force_resolution_n", "torque_resolution_nm"):
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and math.isfinite(value) and value > 0):
                raise ConfigError(f"FTParams.{name} must be a positive number, got {value!r}")
        if not (self.noise_counts >= 0):
            raise ConfigError(f"FTParams.noise_counts must be >= 0, got {self.noise_counts!r}")
        for name in ("force_range_n", "torque_range_nm"):
            value = getattr(self, name)
            if len(value) != 3 or any(not (v > 0) for v in value):
                raise ConfigError(f"FTParams.{name} must be three positive numbers, got {value!r}")

    @property
    def period_us(self) -> int:
        """Sampling period, rounded to whole microseconds."""
        return max(1, round(1e6 / self.sample_rate_hz))


#: Presets: the paper's sensor, and an ideal one (no noise, no quantisation effect visible).
FT_PRESETS = {
    "nano17": FTParams(),
    "ideal": FTParams(noise_counts=0.0, force_resolution_n=1e-9, torque_resolution_nm=1e-12,
                      force_range_n=(1e6, 1e6, 1e6), torque_range_nm=(1e6, 1e6, 1e6)),
}


class FTSensor:
    """Turns the true contact wrench into Nano17 readings.

    Parameters
    ----------
    params:
        Sensor model.
    seed:
        Seed of the sensor's own noise generator.
    """

    def __init__(self, params: FTParams = FTParams(), seed: int = 0) -> None:
        self.params = params
        self._rng = np.random.default_rng(seed)
        self._res = np.array([params.force_resolution_n] * 3 + [params.torque_resolution_nm] * 3)
        self._range = np.array(list(params.force_range_n) + list(params.torque_range_nm))

    def measure(self, force_world: np.ndarray, torque_world: np.ndarray) -> np.ndarray:
        """One reading ``[fx, fy, fz, tx, ty, tz]`` (sensor frame) of a true world wrench."""
        true = np.concatenate([SENSOR_FROM_WORLD @ force_world, SENSOR_FROM_WORLD @ torque_world])
        noisy = true + self._rng.standard_normal(6) * (self.params.noise_counts * self._res)
        quantised = np.round(noisy / self._res) * self._res
        return np.clip(quantised, -self._range, self._range)
