"""Numba kernels of the marker renderer and the illumination field.

Plain twins: ``tests/sim/naive_render.py``.

Polygon coverage is exact (area of the polygon inside each pixel square). Each edge adds,
row strip by row strip, the signed area lying to its right into a delta buffer; a running sum
along each row then turns the deltas into the coverage of every pixel. This is the classic
accumulation rasteriser of scanline font renderers; the cost is proportional to the perimeter
plus the bounding-box area, with no per-pixel inside test.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit


@njit(cache=True)
def _area_right(c: float, u_lo: float, u_hi: float) -> float:
    """Mean over ``u`` in ``[u_lo, u_hi]`` of ``clamp(c + 1 - u, 0, 1)``.

    That is the fraction of the column ``[c, c+1)`` lying right of a line crossing the row
    strip between ``u_lo`` and ``u_hi`` (the line is straight, so its ``u`` is uniform in the
    strip height).
    """
    if u_hi - u_lo < 1e-9:
        w = c + 1.0 - u_lo
        return min(max(w, 0.0), 1.0)
    return (_antiderivative(c, u_hi) - _antiderivative(c, u_lo)) / (u_hi - u_lo)


@njit(cache=True)
def _antiderivative(c: float, u: float) -> float:
    # F(u) = integral_0^u clamp(c + 1 - s, 0, 1) ds, for u >= 0 in local coordinates
    if u <= c:
        return u
    if u >= c + 1.0:
        return c + 0.5
    d = u - c
    return c + d - 0.5 * d * d


@njit(cache=True)
def accumulate_edge(acc, ua, va, ub, vb, weight):
    """Add ``weight`` times the signed coverage deltas of the edge ``a -> b`` into ``acc``.

    The edge adds, in every row strip it crosses, ``weight * direction`` times the area of
    each pixel lying right of it (``direction`` +1 going down, -1 going up), as deltas along
    the row; coordinates are local to ``acc`` (``acc[0, 0]`` is pixel (0, 0)). A closed
    polygon's edges sum to its coverage (sign by orientation), with weights to any linear
    combination of polygons.
    """
    rows = acc.shape[0]
    cols = acc.shape[1]
    if va == vb:
        return
    if va < vb:
        direction = weight
        pu0, pv0, pu1, pv1 = ua, va, ub, vb
    else:
        direction = -weight
        pu0, pv0, pu1, pv1 = ub, vb, ua, va
    dudv = (pu1 - pu0) / (pv1 - pv0)
    r_first = max(int(math.floor(pv0)), 0)
    r_last = min(int(math.ceil(pv1)) - 1, rows - 1)
    for r in range(r_first, r_last + 1):
        top = max(float(r), pv0)
        bottom = min(float(r + 1), pv1)
        dy = bottom - top
        if dy <= 0.0:
            continue
        ut = pu0 + (top - pv0) * dudv
        ub_ = pu0 + (bottom - pv0) * dudv
        u_lo = min(ut, ub_)
        u_hi = max(ut, ub_)
        d = direction * dy
        c_lo = int(math.floor(u_lo))
        c_hi = int(math.floor(u_hi))
        if c_lo < 0:
            c_lo = 0
        if c_hi > cols - 2:
            c_hi = cols - 2
        prev = 0.0
        for c in range(c_lo, c_hi + 1):
            g = d * _area_right(float(c), u_lo, u_hi)
            acc[r, c] += g - prev
            prev = g
        acc[r, c_hi + 1] += d - prev


@njit(cache=True)
def accumulate_polygon(acc, us, vs, u0, v0):
    """Add the signed coverage deltas of the closed polygon ``(us, vs)`` into ``acc``.

    Parameters
    ----------
    acc : float64 array of shape (rows, cols)
        Delta buffer; row ``r``, column ``k`` is image pixel ``(u0 + k, v0 + r)``.
        ``cols`` must exceed the polygon's column span by 2 (deltas land one past the edge).
    us, vs : float64 arrays of shape (n,)
        Vertices in continuous image coordinates (any orientation).
    u0, v0 : int
        Image coordinates of ``acc[0, 0]``.
    """
    n = us.shape[0]
    for k in range(n):
        accumulate_edge(acc, us[k] - u0, vs[k] - v0, us[(k + 1) % n] - u0,
                        vs[(k + 1) % n] - v0, 1.0)


@njit(cache=True)
def blend_coverage(out, acc, u0, v0, face, marker):
    """Write ``face + (marker - face) * coverage`` for the part of ``acc`` inside ``out``.

    ``coverage`` is the running row sum of ``acc`` clipped to [0, 1]. Returns the written
    bounding box ``(y0, y1, x0, x1)`` (half-open, clipped to ``out``).
    """
    height, width = out.shape
    rows, cols = acc.shape
    y0 = max(v0, 0)
    y1 = min(v0 + rows, height)
    x0 = max(u0, 0)
    x1 = min(u0 + cols, width)
    delta = marker - face
    k0 = x0 - u0
    k1 = x1 - u0
    for y in range(y0, y1):
        r = y - v0
        s = 0.0
        for k in range(k0):
            s += acc[r, k]
        for k in range(k0, k1):
            s += acc[r, k]
            cov = min(abs(s), 1.0)
            out[y, u0 + k] = np.float32(face + delta * cov)
    return y0, y1, x0, x1


@njit(cache=True)
def draw_polygon(out, verts, x_mm, y_mm, cos_t, sin_t, cx, cy, inv_mm_per_px, face, marker):
    """Rotate/translate the marker polygon ``verts`` (mm, own frame), project and draw it.

    Returns the drawn bounding box ``(y0, y1, x0, x1)``, clipped to ``out`` (empty when the
    marker is out of view).
    """
    n = verts.shape[0]
    us = np.empty(n)
    vs = np.empty(n)
    for k in range(n):
        xm = x_mm + cos_t * verts[k, 0] - sin_t * verts[k, 1]
        ym = y_mm + sin_t * verts[k, 0] + cos_t * verts[k, 1]
        us[k] = cx + xm * inv_mm_per_px
        vs[k] = cy + ym * inv_mm_per_px
    umin = int(math.floor(us.min()))
    umax = int(math.ceil(us.max()))
    vmin = int(math.floor(vs.min()))
    vmax = int(math.ceil(vs.max()))
    height, width = out.shape
    if vmax <= 0 or vmin >= height or umax < 0 or umin >= width:
        return 0, 0, 0, 0
    # rows outside the sensor never influence visible rows: clip them from the buffer
    rv0 = max(vmin, 0)
    rv1 = min(vmax, height)
    acc = np.zeros((rv1 - rv0, umax - umin + 2))
    accumulate_polygon(acc, us, vs, umin, rv0)
    return blend_coverage(out, acc, umin, rv0, face, marker)


@njit(cache=True)
def draw_texture(out, texture, cu, cv, cos_t, sin_t, texel_px_u, texel_px_v, face):
    """Exact area-weighted rendering of a rotated texture of square texels into ``out``.

    ``texture`` (rows, cols) holds reflectances; its centre sits at image point ``(cu, cv)``,
    its columns run along the rotated u axis; ``texel_px_*`` is a texel's size in image
    pixels; outside the texture the face shows. Each pixel gets ``face + sum over texels of
    (texel - face) * (area of the texel inside the pixel)``, accumulated as weighted edges: a
    grid line between two texels carries the difference of their weights, so equal
    neighbours cost nothing. Returns the drawn box ``(y0, y1, x0, x1)``, clipped to ``out``.
    """
    trows, tcols = texture.shape
    height, width = out.shape
    hw = 0.5 * tcols
    hh = 0.5 * trows
    # texel grid point (a, b) -> image: p = centre + R(theta) ((a - hw) su, (b - hh) sv)
    au = cos_t * texel_px_u
    av = sin_t * texel_px_u
    bu = -sin_t * texel_px_v
    bv = cos_t * texel_px_v
    ou = cu - hw * au - hh * bu
    ov = cv - hw * av - hh * bv
    umin = math.inf
    umax = -math.inf
    vmin = math.inf
    vmax = -math.inf
    for corner in range(4):
        a = float(tcols) if corner == 1 or corner == 2 else 0.0
        b = float(trows) if corner >= 2 else 0.0
        u = ou + a * au + b * bu
        v = ov + a * av + b * bv
        umin = min(umin, u)
        umax = max(umax, u)
        vmin = min(vmin, v)
        vmax = max(vmax, v)
    iu0 = int(math.floor(umin))
    iu1 = int(math.ceil(umax))
    iv0 = int(math.floor(vmin))
    iv1 = int(math.ceil(vmax))
    if iv1 <= 0 or iv0 >= height or iu1 < 0 or iu0 >= width:
        return 0, 0, 0, 0
    rv0 = max(iv0, 0)
    rv1 = min(iv1, height)
    acc = np.zeros((rv1 - rv0, iu1 - iu0 + 2))
    # local coordinates of acc: subtract (iu0, rv0)
    ou -= iu0
    ov -= rv0
    # a texel (c, r), traversed (c, r) (c+1, r) (c+1, r+1) (c, r+1), has coverage -1 in the
    # accumulation convention (rotation and scaling keep the orientation): weights carry -1
    for r in range(trows):
        for k in range(tcols + 1):
            # vertical grid line k, from (k, r) to (k, r + 1): right edge of texel k - 1,
            # left edge (reversed) of texel k
            w = 0.0
            if k > 0:
                w += texture[r, k - 1] - face
            if k < tcols:
                w -= texture[r, k] - face
            if w != 0.0:
                accumulate_edge(acc, ou + k * au + r * bu, ov + k * av + r * bv,
                                ou + k * au + (r + 1) * bu, ov + k * av + (r + 1) * bv, -w)
    for k in range(trows + 1):
        for c in range(tcols):
            # horizontal grid line k, from (c, k) to (c + 1, k): top edge of texel row k,
            # bottom edge (reversed) of row k - 1
            w = 0.0
            if k < trows:
                w += texture[k, c] - face
            if k > 0:
                w -= texture[k - 1, c] - face
            if w != 0.0:
                accumulate_edge(acc, ou + c * au + k * bu, ov + c * av + k * bv,
                                ou + (c + 1) * au + k * bu, ov + (c + 1) * av + k * bv, -w)
    lo = face
    hi = face
    for r in range(trows):
        for c in range(tcols):
            lo = min(lo, texture[r, c])
            hi = max(hi, texture[r, c])
    y0 = rv0
    y1 = rv1
    x0 = max(iu0, 0)
    x1 = min(iu0 + acc.shape[1], width)
    k0 = x0 - iu0
    k1 = x1 - iu0
    for y in range(y0, y1):
        row = y - rv0
        s = 0.0
        for k in range(k0):
            s += acc[row, k]
        for k in range(k0, k1):
            s += acc[row, k]
            out[y, iu0 + k] = np.float32(min(max(face + s, lo), hi))
    return y0, y1, x0, x1


@njit(cache=True, fastmath=True)
def led_field(out, xs_mm, ys_mm, led_x_mm, led_y_mm, led_z_mm, intensity_cd, ambient_lux, gain):
    """Irradiance ``gain * (ambient + I z / r^3)`` on the face (a Lambertian point source).

    ``I z / r^3`` is the inverse-square law times the cosine of incidence ``z / r`` for a point
    source of luminous intensity ``I`` (cd) at height ``z`` (mm) above the face; distances are
    converted to metres so the result is in lux. Single precision (the field is smooth and
    only feeds a log-domain sensor with 0.2 thresholds); fastmath lets the row vectorise.
    """
    height, width = out.shape
    z = np.float32(led_z_mm * 1e-3)
    iz = np.float32(intensity_cd * led_z_mm * 1e-3)
    amb = np.float32(ambient_lux)
    g = np.float32(gain)
    dx = np.empty(width, dtype=np.float32)
    for x in range(width):
        dx[x] = np.float32((xs_mm[x] - led_x_mm) * 1e-3)
    for y in range(height):
        dy = np.float32((ys_mm[y] - led_y_mm) * 1e-3)
        c = dy * dy + z * z
        for x in range(width):
            r2 = dx[x] * dx[x] + c
            out[y, x] = g * (amb + iz / (r2 * np.sqrt(r2)))


@njit(cache=True, fastmath=True)
def lit_interp(out, refl, led_a, led_b, f, ambient_lux):
    """``out = refl * (ambient + led_a + f (led_b - led_a))``: a frame's luminance with the LED
    field interpolated linearly in time between two key frames (one fused pass)."""
    height, width = out.shape
    fa = np.float32(1.0 - f)
    fb = np.float32(f)
    amb = np.float32(ambient_lux)
    for y in range(height):
        for x in range(width):
            out[y, x] = refl[y, x] * (amb + fa * led_a[y, x] + fb * led_b[y, x])
