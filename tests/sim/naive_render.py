"""Plain twins of ``evslip.sim._render_kernels`` (used only by tests).

Coverage: clip the polygon against each pixel square (Sutherland-Hodgman) and take the
shoelace area; a texture is the sum of its texels, each a square polygon. Illumination: the
point-source formula in float64 NumPy.
"""

from __future__ import annotations

import math

import numpy as np


def _clip(poly, inside, intersect):
    out = []
    for k in range(len(poly)):
        cur, prev = poly[k], poly[k - 1]
        if inside(cur):
            if not inside(prev):
                out.append(intersect(prev, cur))
            out.append(cur)
        elif inside(prev):
            out.append(intersect(prev, cur))
    return out


def _cut(a, b, axis, value):
    t = (value - a[axis]) / (b[axis] - a[axis])
    return (a[0] + t * (b[0] - a[0]), a[1] + t * (b[1] - a[1]))


def polygon_pixel_area(poly, x, y):
    """Area of the convex polygon ``poly`` [(u, v), ...] inside the square [x, x+1) x [y, y+1)."""
    p = list(poly)
    for axis, value, keep_above in ((0, x, True), (0, x + 1, False), (1, y, True), (1, y + 1, False)):
        if not p:
            return 0.0
        if keep_above:
            p = _clip(p, lambda q, a=axis, v=value: q[a] >= v,
                      lambda s, e, a=axis, v=value: _cut(s, e, a, v))
        else:
            p = _clip(p, lambda q, a=axis, v=value: q[a] <= v,
                      lambda s, e, a=axis, v=value: _cut(s, e, a, v))
    if len(p) < 3:
        return 0.0
    area = 0.0
    for k in range(len(p)):
        (u0, v0), (u1, v1) = p[k - 1], p[k]
        area += u0 * v1 - u1 * v0
    return abs(area) / 2.0


def render_polygon(shape, poly, face, marker):
    """Reflectance image of a convex polygon (image coordinates) on the face."""
    height, width = shape
    img = np.full(shape, face, dtype=np.float64)
    us = [q[0] for q in poly]
    vs = [q[1] for q in poly]
    for y in range(max(0, math.floor(min(vs))), min(height, math.ceil(max(vs)))):
        for x in range(max(0, math.floor(min(us))), min(width, math.ceil(max(us)))):
            img[y, x] = face + (marker - face) * polygon_pixel_area(poly, x, y)
    return img


def render_texture(shape, texture, cu, cv, theta, texel_px, face):
    """Reflectance image of a rotated texture (texel ``(r, c)`` a square polygon of side
    ``texel_px``, the texture's centre at ``(cu, cv)``) on the face: each pixel is the face
    plus, for every texel, ``(texel - face)`` times the texel's area inside the pixel."""
    rows, cols = texture.shape
    c, s = math.cos(theta), math.sin(theta)

    def to_image(a, b):
        lu, lv = (a - cols / 2) * texel_px, (b - rows / 2) * texel_px
        return (cu + c * lu - s * lv, cv + s * lu + c * lv)

    height, width = shape
    img = np.full(shape, face, dtype=np.float64)
    for r in range(rows):
        for k in range(cols):
            poly = [to_image(k, r), to_image(k + 1, r), to_image(k + 1, r + 1),
                    to_image(k, r + 1)]
            us = [q[0] for q in poly]
            vs = [q[1] for q in poly]
            for y in range(max(0, math.floor(min(vs))), min(height, math.ceil(max(vs)))):
                for x in range(max(0, math.floor(min(us))), min(width, math.ceil(max(us)))):
                    img[y, x] += (texture[r, k] - face) * polygon_pixel_area(poly, x, y)
    return img


def led_field(xs_mm, ys_mm, led_x_mm, led_y_mm, led_z_mm, intensity_cd, ambient_lux, gain):
    dx = (np.asarray(xs_mm)[None, :] - led_x_mm) * 1e-3
    dy = (np.asarray(ys_mm)[:, None] - led_y_mm) * 1e-3
    z = led_z_mm * 1e-3
    r = np.sqrt(dx ** 2 + dy ** 2 + z ** 2)
    return gain * (ambient_lux + intensity_cd * (z / r) / r ** 2)
