"""The camera side of the simulator: marker renderer, illumination and DVS pixels over time.

:class:`VisionPipeline` turns the marker's pose relative to the camera finger, sampled at the
physics steps, into DVS events.

Rendering schedule (``docs/sim.md``, "Rendering schedule"): every physics step whose end pose
differs from the rendered one is rendered, however small the change; nothing accumulates
below a threshold. The renderer's exact area coverage makes a pixel's brightness a
continuous, piecewise-smooth function of the pose, so a slow drift reaches the pixels as a
slow brightness change and the pixel model answers with a slow event rate, not with a burst
when an accumulated error is released. Inside a step the pose is interpolated linearly over
``n`` frames: consecutive frames at most ``max_px_per_frame`` of motion apart, and, down to
``render_period_us`` between frames, close enough that motion times duration per frame stays
within :attr:`VisionPipeline.FRAME_PX_US` (the pixel model interpolates ``ln L`` linearly
between frames; against a moving edge that misplaces a crossing by at most ``d dt |f''/f'| /
8``, about 2.1 us per px us here). A pose exactly unchanged costs one call of the pixel model
with an empty dirty box (its noise keeps running); a changed pose redraws, relights and passes
to the pixel model only the renderer's dirty box (the union of the marker's old and new
bounding boxes), unless the light itself changes.
"""

from __future__ import annotations

import math

import numpy as np

from evslip.core.dtype import EVENT_DTYPE
from evslip.sim.scenarios import Scenario


class VisionPipeline:
    """Marker renderer, illumination and DVS pixels, driven by the marker pose over time.

    Built on :class:`evslip.sim.marker.MarkerRenderer`, :class:`evslip.sim.illumination.
    Illumination` and :class:`evslip.sim.dvs.DvsPixelModel`; see the module docstring for
    the scheduling. ``render_period_us`` is the shortest frame interval of the
    timestamp-accuracy rule, ``max_px_per_frame`` the most motion between two frames.
    """

    MAX_SUBFRAMES = 50
    #: Motion (px) times duration (us) allowed per frame: with ``|f''/f'| <= 17 / px`` (face
    #: 0.9, marker 0.05) the pixel model's linear interpolation of ``ln L`` misplaces an edge
    #: crossing by at most ``17 * 5 / 8`` = 10.6 us, the bound of the moving-edge test in
    #: ``tests/sim/test_dvs.py`` (500 px/s at 10 kHz: 0.05 px x 100 us).
    FRAME_PX_US = 5.0

    def __init__(self, scenario: Scenario, *, camera=None, noise="davis240c", seed: int = 0,
                 render_period_us: int = 100, max_px_per_frame: float = 0.25,
                 light_period_us: int = 2000) -> None:
        from evslip.sim.camera import PinholeCamera
        from evslip.sim.dvs import DvsPixelModel
        from evslip.sim.illumination import Illumination
        from evslip.sim.marker import MarkerRenderer

        self.camera = camera if camera is not None else PinholeCamera()
        self.geometry = self.camera.geometry
        self.renderer = MarkerRenderer(self.camera, scenario.marker_shape,
                                       size_mm=scenario.marker_size_mm)
        self.illumination = Illumination(scenario.lighting, camera=self.camera)
        self.dvs = DvsPixelModel(noise, self.geometry, seed)
        self.render_period_us = int(render_period_us)
        self.max_px_per_frame = float(max_px_per_frame)
        self._px_per_mm = 1.0 / self.camera.mm_per_pixel
        # Rotation moves the marker's outline by up to its circumradius times the angle.
        self._radius_px = 0.75 * scenario.marker_size_mm * self._px_per_mm
        light = scenario.lighting
        self._light_static_until_s = (math.inf if light.led is None else light.led.start_s)
        if light.flicker_hz > 0 and light.flicker_depth > 0:
            self._light_static_until_s = -math.inf
        shape = self.geometry.shape
        # The moving LED's field is evaluated at key frames light_period_us apart (and at the
        # corners of its path) and interpolated linearly in between; 0: every frame.
        self.light_period_us = int(light_period_us)
        self._led_keys = None
        if light.led is not None and self.light_period_us > 0:
            self._led_keys = [-math.inf, np.zeros(shape, np.float32), -math.inf,
                              np.zeros(shape, np.float32)]
        self._refl = np.empty(shape, dtype=np.float32)
        self._lum = np.empty(shape, dtype=np.float32)
        self._light = None
        self._light11 = np.zeros((1, 1), dtype=np.float32)
        self._rendered_pose: tuple[float, float, float] | None = None
        self.frames_rendered = 0
        self.frames_processed = 0
        self._preview_reflectance: np.ndarray | None = None

    def _distance_px(self, a, b) -> float:
        return ((abs(a[0] - b[0]) + abs(a[1] - b[1])) * self._px_per_mm
                + abs(a[2] - b[2]) * self._radius_px)

    def _lit(self, t_us: int, bbox, runs=None) -> tuple[np.ndarray, tuple | None]:
        """Luminance for the current reflectance at ``t_us``; returns it and the dirty box
        (``None``: the whole frame). Under steady light only the box is relit - only the
        renderer's ``runs`` if given (the pixel model then reads only those)."""
        t_s = t_us * 1e-6
        if t_s <= self._light_static_until_s and self._light is not None:
            if bbox is None:
                return self._lum, (0, 0, 0, 0)
            if runs is not None:
                from evslip.sim import _render_kernels as rk

                if np.isscalar(self._light):
                    self._light11[0, 0] = self._light
                    rk.relight_runs(self._lum, self._refl, self._light11, False, *runs)
                else:
                    rk.relight_runs(self._lum, self._refl, self._light, True, *runs)
                return self._lum, bbox
            y0, y1, x0, x1 = bbox
            np.multiply(self._refl[y0:y1, x0:x1], self._light if np.isscalar(self._light)
                        else self._light[y0:y1, x0:x1], out=self._lum[y0:y1, x0:x1])
            return self._lum, bbox
        if self._led_keys is not None:
            from evslip.sim import _render_kernels as rk

            keys = self._led_keys
            if not keys[0] <= t_us <= keys[2]:
                self._next_led_key(t_us)
            ta, led_a, tb, led_b = keys
            f = 0.0 if tb <= ta else (t_us - ta) / (tb - ta)
            rk.lit_interp(self._lum, self._refl, led_a, led_b, f,
                          self.illumination.ambient_lux_at(t_s))
            self._light = led_b  # marks the light as set (only read before the LED starts)
            return self._lum, None
        light = self.illumination.at(t_s)
        self._light = (float(light) if np.isscalar(light)
                       else np.array(light, dtype=np.float32, copy=True))
        np.multiply(self._refl, self._light, out=self._lum)
        return self._lum, None

    def _next_led_key(self, t_us: int) -> None:
        """Move the LED key frames on so that ``ta < t_us <= tb``, no path corner between."""
        keys = self._led_keys
        led = self.illumination.config.led
        il = self.illumination
        if keys[2] < t_us <= keys[2] + self.light_period_us:
            keys[0], keys[1], keys[3] = keys[2], keys[3], keys[1]  # the old b becomes a
        else:
            keys[0] = float(t_us)
            il.led_at(t_us * 1e-6, keys[1])
        while True:
            tb = keys[0] + self.light_period_us
            corners = led.corners_s(keys[0] * 1e-6, tb * 1e-6)
            if corners:
                tb = max(corners[0] * 1e6, keys[0] + 1.0)
            if tb >= t_us:
                break
            keys[0] = tb  # t_us lies beyond a corner: start again from the corner
            il.led_at(tb * 1e-6, keys[1])
        keys[2] = tb
        il.led_at(tb * 1e-6, keys[3])

    def start(self, pose: tuple[float, float, float], t_us: int) -> None:
        pose = (float(pose[0]), float(pose[1]), float(pose[2]))
        self.renderer.render(*pose, out=self._refl)
        self._rendered_pose = pose
        self._preview_reflectance = self._refl.copy()
        self.frames_rendered += 1
        self._light = None
        light = self.illumination.at(t_us * 1e-6)
        self._light = (float(light) if np.isscalar(light)
                       else np.array(light, dtype=np.float32, copy=True))
        np.multiply(self._refl, self._light, out=self._lum)
        self.dvs.process(self._lum, t_us)
        self.frames_processed += 1

    def frames_per_step(self, d_px: float, dt_us: int) -> int:
        """Frames rendered for a step of ``dt_us`` in which the marker moves ``d_px``."""
        if d_px <= 0.0:
            return 1
        n = math.ceil(d_px / self.max_px_per_frame)
        n_fine = min(math.ceil(dt_us / self.render_period_us),
                     math.ceil(math.sqrt(d_px * dt_us / self.FRAME_PX_US)))
        return max(1, min(max(n, n_fine), self.MAX_SUBFRAMES, dt_us))

    def step(self, t0: int, pose0, t1: int, pose1) -> np.ndarray:
        """Frames for the physics step ``(t0, t1]``; returns the events they produced.

        ``pose0`` is the pose at ``t0`` (the one the last step ended at), ``pose1`` at ``t1``.
        """
        pose1 = (float(pose1[0]), float(pose1[1]), float(pose1[2]))
        if pose1 == self._rendered_pose and pose0 == pose1:
            # exactly static: no render; relit only if the light changes
            lum, dirty = self._lit(t1, None)
            self.frames_processed += 1
            return self.dvs.process(lum, t1, dirty=dirty)
        n = self.frames_per_step(self._distance_px(pose0, pose1), t1 - t0)
        out = []
        for j in range(1, n + 1):
            f = j / n
            if j == n:
                t, pose = t1, pose1
            else:
                t = t0 + round(f * (t1 - t0))
                pose = (pose0[0] + f * (pose1[0] - pose0[0]),
                        pose0[1] + f * (pose1[1] - pose0[1]),
                        pose0[2] + f * (pose1[2] - pose0[2]))
            renderer = self.renderer
            renderer.render(*pose, out=self._refl)
            if renderer.dirty_bbox is not None:
                self.frames_rendered += 1
            # after a sub-pixel move only the pixels along the marker's edges were redrawn
            runs = renderer.dirty_runs
            lum, dirty = self._lit(t, renderer.dirty_bbox, runs)
            read_due = False
            if dirty is None and j < n and self._led_keys is not None:
                # sub-frame under the keyed LED: outside the marker's box the light only
                # drifts, so read the box and the pixels due; the step's last frame reads all
                dirty, read_due = renderer.dirty_bbox or (0, 0, 0, 0), True
            if dirty is None:
                runs = None
            ev = self.dvs.process(lum, t, dirty=dirty, read_due=read_due, dirty_runs=runs)
            self.frames_processed += 1
            if ev.size:
                out.append(ev)
        self._rendered_pose = pose1
        if not out:
            return np.zeros(0, EVENT_DTYPE)
        return out[0] if len(out) == 1 else np.concatenate(out)

    def preview(self) -> dict:
        """The first rendered reflectance image (for the PNG preview)."""
        return {"reflectance": self._preview_reflectance}
