"""The marker on the box face, rendered as the DAVIS sees it through the finger.

The box face is light (``face_reflectance``) with a dark marker (``marker_reflectance``): the
paper's box has a primitive shape carved on each side. Polygons (square, rectangle, triangle,
and the circle as an equal-area 256-gon) and textures (a grid of square texels, each a small
polygon) are rendered with *exact* area coverage per pixel, so there is no aliasing, the
image centroid of the marker equals its projected pose up to rounding, and a pixel's
brightness is a continuous function of the pose: a sub-pixel shift changes it by the area
swept over the pixel, however small (what lets the simulator render slow drifts as slow
brightness changes, ``docs/sim.md``, "Rendering schedule").

Only the bounding box that changes is redrawn: when ``render`` is given the array it filled
last time (``out=``), it restores the face in the previous bounding box and draws the new
one; :attr:`MarkerRenderer.dirty_bbox` then tells which pixels may have changed, so the DVS
pixel model can skip the rest of the frame.
"""

from __future__ import annotations

import math

import numpy as np

from evslip.errors import ConfigError
from evslip.sim import _render_kernels as rk
from evslip.sim.camera import PinholeCamera

__all__ = ["MarkerRenderer", "SHAPES", "checkerboard_texture", "shape_vertices_mm"]

SHAPES = ("square", "circle", "rectangle", "triangle", "texture")
CIRCLE_SEGMENTS = 256


def checkerboard_texture(squares: int = 6) -> np.ndarray:
    """A ``squares x squares`` black (0.05) / white (0.9) checkerboard, the default texture."""
    if squares < 1:
        raise ConfigError("checkerboard_texture needs at least one square")
    i = np.arange(squares)
    board = (i[:, None] + i[None, :]) % 2
    return np.where(board == 0, 0.05, 0.9).astype(np.float32)


def shape_vertices_mm(shape: str, size_mm: float, aspect: float = 0.5) -> np.ndarray:
    """Vertices (n, 2) of a polygonal marker in its own frame, centroid at the origin.

    ``square``: side ``size_mm``; ``rectangle``: ``size_mm`` x ``aspect * size_mm``;
    ``triangle``: equilateral with side ``size_mm``; ``circle``: diameter ``size_mm``, as a
    256-gon whose area equals the circle's.
    """
    h = 0.5 * size_mm
    if shape == "square":
        return np.array([[-h, -h], [h, -h], [h, h], [-h, h]], dtype=np.float64)
    if shape == "rectangle":
        hh = 0.5 * size_mm * aspect
        return np.array([[-h, -hh], [h, -hh], [h, hh], [-h, hh]], dtype=np.float64)
    if shape == "triangle":
        r = size_mm / math.sqrt(3.0)  # circumradius; the centroid is the circumcentre
        a = -0.5 * math.pi + np.arange(3) * (2.0 * math.pi / 3.0)
        return np.stack([r * np.cos(a), r * np.sin(a)], axis=1)
    if shape == "circle":
        n = CIRCLE_SEGMENTS
        # circumradius chosen so the polygon's area n r^2 sin(2 pi / n) / 2 equals pi h^2
        r = h * math.sqrt(2.0 * math.pi / (n * math.sin(2.0 * math.pi / n)))
        a = np.arange(n) * (2.0 * math.pi / n)
        return np.stack([r * np.cos(a), r * np.sin(a)], axis=1)
    raise ConfigError(f"no polygon for marker shape {shape!r}")


class MarkerRenderer:
    """Renders the reflectance of the box face, marker included, on the sensor grid.

    Parameters
    ----------
    camera:
        The :class:`~evslip.sim.camera.PinholeCamera` looking at the face.
    shape:
        ``"square"``, ``"circle"``, ``"rectangle"``, ``"triangle"`` or ``"texture"``.
    size_mm:
        Side (square, triangle), long side (rectangle), diameter (circle) or texture width.
    supersample:
        Unused (kept for compatibility): textures used to be point-sampled
        ``supersample^2`` times per pixel, which made their brightness jump when a sample
        crossed a texel edge; they are now rendered with exact area coverage too.
    face_reflectance, marker_reflectance:
        Reflectances in [0, 1] of the face (white card: 0.9) and the marker (black: 0.05).
    aspect:
        Short over long side of the rectangle; texture height over width is taken from the
        texture's shape.
    texture:
        2-D array of reflectances in [0, 1] (rows along the face's y). Default for
        ``shape="texture"``: :func:`checkerboard_texture`.

    Examples
    --------
    >>> r = MarkerRenderer(PinholeCamera(), "square", size_mm=10.0)
    >>> img = r.render(0.0, 0.0, 0.0)
    >>> img.shape, img.dtype.name, float(img.min()) >= 0.0
    ((180, 240), 'float32', True)
    """

    def __init__(self, camera: PinholeCamera | None = None, shape: str = "square", *,
                 size_mm: float = 10.0, supersample: int = 4, face_reflectance: float = 0.9,
                 marker_reflectance: float = 0.05, aspect: float = 0.5,
                 texture: np.ndarray | None = None) -> None:
        self.camera = camera if camera is not None else PinholeCamera()
        if not isinstance(self.camera, PinholeCamera):
            raise ConfigError("MarkerRenderer needs a PinholeCamera")
        if shape not in SHAPES:
            raise ConfigError(f"unknown marker shape {shape!r}; choose one of {', '.join(SHAPES)}")
        if not (np.isfinite(size_mm) and size_mm > 0):
            raise ConfigError(f"marker size_mm must be positive, got {size_mm!r}")
        if int(supersample) != supersample or supersample < 1:
            raise ConfigError(f"supersample must be a positive integer, got {supersample!r}")
        for name, value in (("face_reflectance", face_reflectance),
                            ("marker_reflectance", marker_reflectance)):
            if not (0.0 <= value <= 1.0):
                raise ConfigError(f"{name} must lie in [0, 1], got {value!r}")
        if not (0.0 < aspect <= 1.0):
            raise ConfigError(f"rectangle aspect must lie in (0, 1], got {aspect!r}")
        self.shape = shape
        self.size_mm = float(size_mm)
        self.supersample = int(supersample)
        self.face_reflectance = float(face_reflectance)
        self.marker_reflectance = float(marker_reflectance)
        self.aspect = float(aspect)
        if shape == "texture":
            tex = checkerboard_texture() if texture is None else np.asarray(texture)
            if tex.ndim != 2 or tex.size == 0:
                raise ConfigError("texture must be a non-empty 2-D array")
            if not np.all(np.isfinite(tex)) or tex.min() < 0 or tex.max() > 1:
                raise ConfigError("texture reflectances must lie in [0, 1]")
            self.texture = np.ascontiguousarray(tex, dtype=np.float64)
            self._vertices = None
        else:
            if texture is not None:
                raise ConfigError("texture= is only used with shape='texture'")
            self.texture = None
            self._vertices = shape_vertices_mm(shape, self.size_mm, self.aspect)
        self._cx, self._cy = self.camera.principal_point
        self._inv_mmpp = 1.0 / self.camera.mm_per_pixel
        self._last_out_id: int | None = None
        self._last_bbox: tuple[int, int, int, int] | None = None
        self._last_pose: tuple[float, float, float] | None = None
        #: ``(y0, y1, x0, x1)`` half-open box of pixels the last ``render`` may have changed
        #: in ``out`` (``None``: nothing changed; the whole frame after a fresh fill).
        self.dirty_bbox: tuple[int, int, int, int] | None = None
        #: After a sub-pixel move (redrawn sparsely): ``(row_ptr, x0, x1)``, the pixels the
        #: last ``render`` recomputed (all that may have changed) as runs: row ``y`` holds
        #: ``[x0[j], x1[j])`` for ``j`` in ``row_ptr[y]:row_ptr[y + 1]``. Views, valid until
        #: the next ``render``. ``None`` otherwise (see ``dirty_bbox``).
        self.dirty_runs: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None
        height = self.camera.geometry.height
        self._iv = np.empty((height, rk.MAX_INTERVALS, 2), dtype=np.int64)
        self._niv = np.zeros(height, dtype=np.int64)
        self._row_ptr = np.zeros(height + 1, dtype=np.int64)
        self._run_x0 = np.empty(height * rk.MAX_INTERVALS, dtype=np.int64)
        self._run_x1 = np.empty(height * rk.MAX_INTERVALS, dtype=np.int64)

    # -- geometry -------------------------------------------------------------------------
    def outline_px(self, x_mm: float, y_mm: float, theta_rad: float) -> np.ndarray:
        """Image coordinates (n, 2) of the marker outline (texture: its rectangle)."""
        if self._vertices is None:
            rows, cols = self.texture.shape
            hw = 0.5 * self.size_mm
            hh = hw * rows / cols
            verts = np.array([[-hw, -hh], [hw, -hh], [hw, hh], [-hw, hh]])
        else:
            verts = self._vertices
        c, s = math.cos(theta_rad), math.sin(theta_rad)
        xm = x_mm + c * verts[:, 0] - s * verts[:, 1]
        ym = y_mm + s * verts[:, 0] + c * verts[:, 1]
        u, v = self.camera.project(xm, ym)
        return np.stack([u, v], axis=1)

    def projected_centre_px(self, x_mm: float, y_mm: float) -> tuple[float, float]:
        """Where the marker's centroid (its pose origin) lands in the image."""
        return self.camera.project(x_mm, y_mm)

    # -- rendering ------------------------------------------------------------------------
    def render(self, x_mm: float, y_mm: float, theta_rad: float,
               out: np.ndarray | None = None) -> np.ndarray:
        """Reflectance image (float32, (H, W), values in [0, 1]) for the object pose.

        Parameters
        ----------
        x_mm, y_mm:
            Marker centroid on the face relative to the optical axis, along the sensor
            columns and rows.
        theta_rad:
            Rotation of the marker, from the +u axis towards the +v axis.
        out:
            Array to draw into. If it is the array this renderer filled last time, only the
            old and new bounding boxes are redrawn; any other array is filled completely.
        """
        pose = (float(x_mm), float(y_mm), float(theta_rad))
        if not (math.isfinite(pose[0]) and math.isfinite(pose[1]) and math.isfinite(pose[2])):
            for name, value in zip(("x_mm", "y_mm", "theta_rad"), pose, strict=True):
                if not math.isfinite(value):
                    raise ConfigError(f"marker pose {name} must be finite, got {value!r}")
        shape = self.camera.geometry.shape
        if out is None:
            out = np.empty(shape, dtype=np.float32)
            incremental = False
        else:
            if out.shape != shape or out.dtype != np.float32 or not out.flags.c_contiguous:
                raise ConfigError(f"out must be a C-contiguous float32 array of shape {shape}")
            incremental = (id(out) == self._last_out_id and self._last_bbox is not None)
        self.dirty_runs = None
        if incremental and pose == self._last_pose:
            self.dirty_bbox = None
            return out
        height, width = shape
        if incremental:
            old = self._last_bbox
            bbox = self._redraw_sparse(out, self._last_pose, pose)
            if bbox is None:
                # the drawing rewrites its whole box; the face comes back where the old box
                # lay outside it
                bbox = self._draw(out, *pose)
                _fill_outside(out, old, bbox, self.face_reflectance)
            self.dirty_bbox = _union(old, bbox) if old[1] > old[0] and old[3] > old[2] else bbox
        else:
            out.fill(self.face_reflectance)
            bbox = self._draw(out, *pose)
            self.dirty_bbox = (0, height, 0, width)
        self._last_out_id = id(out)
        self._last_bbox = bbox
        self._last_pose = pose
        return out

    def _redraw_sparse(self, out: np.ndarray, old, new):
        """Recompute only the pixels along the old and new edges (a move of less than
        ``_render_kernels.SPARSE_MAX_PX``); the new box, or ``None`` if not done."""
        c0, s0 = math.cos(old[2]), math.sin(old[2])
        c1, s1 = math.cos(new[2]), math.sin(new[2])
        if self._vertices is not None:
            res = rk.redraw_polygon(out, self._vertices, (old[0], old[1], c0, s0),
                                    (new[0], new[1], c1, s1), self._cx, self._cy,
                                    self._inv_mmpp, self.face_reflectance,
                                    self.marker_reflectance, self._iv, self._niv,
                                    self._row_ptr, self._run_x0, self._run_x1)
        else:
            u0, v0 = self.camera.project(old[0], old[1])
            u1, v1 = self.camera.project(new[0], new[1])
            texel = self.size_mm / self.texture.shape[1] / self.camera.mm_per_pixel
            res = rk.redraw_texture(out, self.texture, (float(u0), float(v0), c0, s0),
                                    (float(u1), float(v1), c1, s1), texel, texel,
                                    self.face_reflectance, self._iv, self._niv,
                                    self._row_ptr, self._run_x0, self._run_x1)
        done, y0, y1, x0, x1, n = res
        if not done:
            return None
        self.dirty_runs = (self._row_ptr, self._run_x0[:n], self._run_x1[:n])
        return (int(y0), int(y1), int(x0), int(x1))

    def _draw(self, out: np.ndarray, x_mm: float, y_mm: float, theta: float):
        if self._vertices is not None:
            return tuple(int(b) for b in rk.draw_polygon(
                out, self._vertices, x_mm, y_mm, math.cos(theta), math.sin(theta), self._cx,
                self._cy, self._inv_mmpp, self.face_reflectance, self.marker_reflectance))
        cu, cv = self.camera.project(x_mm, y_mm)
        texel = self.size_mm / self.texture.shape[1] / self.camera.mm_per_pixel
        return tuple(int(b) for b in rk.draw_texture(
            out, self.texture, cu, cv, math.cos(theta), math.sin(theta), texel, texel,
            self.face_reflectance))


def _fill_outside(out, old, new, value) -> None:
    """Set the pixels of box ``old`` that lie outside box ``new`` to ``value``."""
    oy0, oy1, ox0, ox1 = old
    if oy1 <= oy0 or ox1 <= ox0:
        return
    ny0, ny1, nx0, nx1 = new
    if ny1 <= ny0 or nx1 <= nx0 or ny0 >= oy1 or ny1 <= oy0 or nx0 >= ox1 or nx1 <= ox0:
        out[oy0:oy1, ox0:ox1] = value
        return
    if ny0 > oy0:
        out[oy0:ny0, ox0:ox1] = value
    if ny1 < oy1:
        out[ny1:oy1, ox0:ox1] = value
    my0, my1 = max(oy0, ny0), min(oy1, ny1)
    if nx0 > ox0:
        out[my0:my1, ox0:nx0] = value
    if nx1 < ox1:
        out[my0:my1, nx1:ox1] = value


def _union(a, b):
    if b[1] <= b[0] or b[3] <= b[2]:
        return a
    return (min(a[0], b[0]), max(a[1], b[1]), min(a[2], b[2]), max(a[3], b[3]))
