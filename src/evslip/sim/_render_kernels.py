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


#: Coverages within this of 0 or 1, and texture values within this of the value of the texel
#: under the pixel centre, are snapped to it: the running row sum carries rounding noise of
#: ~1e-16 that depends on where the edges to the left lie, and a pixel inside a texel of
#: reflectance 0 (or inside a black polygon) would otherwise flicker in float32 from pose to
#: pose although nothing covers it differently.
SNAP = 1e-12


@njit(cache=True)
def polygon_value(s, face, delta):
    """A pixel's reflectance from its running coverage sum ``s`` (either orientation)."""
    cov = min(abs(s), 1.0)
    if cov > 1.0 - SNAP:
        cov = 1.0
    elif cov < SNAP:
        cov = 0.0
    return face + delta * cov


@njit(cache=True)
def texture_value(s, face, lo, hi, texture, x, y, ou, ov, au, av, bu, bv):
    """A pixel's reflectance from its running sum ``s``; ``(x, y)`` local to the buffer whose
    texel grid starts at ``(ou, ov)`` (see :func:`texture_frame`)."""
    val = min(max(face + s, lo), hi)
    pu = x + 0.5 - ou
    pv = y + 0.5 - ov
    a = (pu * au + pv * av) / (au * au + av * av)
    b = (pu * bu + pv * bv) / (bu * bu + bv * bv)
    trows, tcols = texture.shape
    c = face
    if a >= 0.0 and b >= 0.0 and a < tcols and b < trows:
        c = texture[int(b), int(a)]
    if abs(val - c) < SNAP:
        val = c
    return val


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
            out[y, u0 + k] = np.float32(polygon_value(s, face, delta))
    return y0, y1, x0, x1


@njit(cache=True)
def polygon_image(verts, x_mm, y_mm, cos_t, sin_t, cx, cy, inv_mm_per_px):
    """Image coordinates ``(us, vs)`` of the marker polygon ``verts`` (mm, own frame) at a
    pose."""
    n = verts.shape[0]
    us = np.empty(n)
    vs = np.empty(n)
    for k in range(n):
        xm = x_mm + cos_t * verts[k, 0] - sin_t * verts[k, 1]
        ym = y_mm + sin_t * verts[k, 0] + cos_t * verts[k, 1]
        us[k] = cx + xm * inv_mm_per_px
        vs[k] = cy + ym * inv_mm_per_px
    return us, vs


@njit(cache=True)
def draw_polygon(out, verts, x_mm, y_mm, cos_t, sin_t, cx, cy, inv_mm_per_px, face, marker):
    """Rotate/translate the marker polygon ``verts`` (mm, own frame), project and draw it.

    Returns the drawn bounding box ``(y0, y1, x0, x1)``, clipped to ``out`` (empty when the
    marker is out of view).
    """
    us, vs = polygon_image(verts, x_mm, y_mm, cos_t, sin_t, cx, cy, inv_mm_per_px)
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
def texture_frame(tcols, trows, cu, cv, cos_t, sin_t, texel_px_u, texel_px_v):
    """Where the texel grid lands: grid point ``(a, b)`` is at ``o + a A + b B`` in the image.

    Returns ``(ou, ov, au, av, bu, bv, umin, umax, vmin, vmax)``, the last four the extent of
    the texture's outline.
    """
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
    return ou, ov, au, av, bu, bv, umin, umax, vmin, vmax


@njit(cache=True)
def texture_edges(texture, face, ou, ov, au, av, bu, bv):
    """The texture's grid-line edges with their weights: rows ``x0, y0, x1, y1, w`` (the
    texel grid mapped by ``(ou, ov) + c (au, av) + r (bu, bv)``), only those with ``w != 0``.

    A texel (c, r), traversed (c, r) (c+1, r) (c+1, r+1) (c, r+1), has coverage -1 in the
    accumulation convention (rotation and scaling keep the orientation): callers apply -w."""
    trows, tcols = texture.shape
    edges = np.empty((trows * (tcols + 1) + (trows + 1) * tcols, 5))
    n = 0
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
                edges[n, 0] = ou + k * au + r * bu
                edges[n, 1] = ov + k * av + r * bv
                edges[n, 2] = ou + k * au + (r + 1) * bu
                edges[n, 3] = ov + k * av + (r + 1) * bv
                edges[n, 4] = w
                n += 1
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
                edges[n, 0] = ou + c * au + k * bu
                edges[n, 1] = ov + c * av + k * bv
                edges[n, 2] = ou + (c + 1) * au + k * bu
                edges[n, 3] = ov + (c + 1) * av + k * bv
                edges[n, 4] = w
                n += 1
    return edges[:n]


@njit(cache=True)
def texture_accumulate(acc, texture, face, ou, ov, au, av, bu, bv):
    """Add the texture's weighted grid-line edges into ``acc`` (``ou, ov`` local to ``acc``)."""
    edges = texture_edges(texture, face, ou, ov, au, av, bu, bv)
    for i in range(edges.shape[0]):
        accumulate_edge(acc, edges[i, 0], edges[i, 1], edges[i, 2], edges[i, 3], -edges[i, 4])


@njit(cache=True)
def texture_range(texture, face):
    """Darkest and lightest reflectance of texture and face (the clip of a blended pixel)."""
    lo = face
    hi = face
    trows, tcols = texture.shape
    for r in range(trows):
        for c in range(tcols):
            lo = min(lo, texture[r, c])
            hi = max(hi, texture[r, c])
    return lo, hi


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
    ou, ov, au, av, bu, bv, umin, umax, vmin, vmax = texture_frame(
        tcols, trows, cu, cv, cos_t, sin_t, texel_px_u, texel_px_v)
    iu0 = int(math.floor(umin))
    iu1 = int(math.ceil(umax))
    iv0 = int(math.floor(vmin))
    iv1 = int(math.ceil(vmax))
    if iv1 <= 0 or iv0 >= height or iu1 < 0 or iu0 >= width:
        return 0, 0, 0, 0
    rv0 = max(iv0, 0)
    rv1 = min(iv1, height)
    acc = np.zeros((rv1 - rv0, iu1 - iu0 + 2))
    lou = ou - iu0
    lov = ov - rv0
    texture_accumulate(acc, texture, face, lou, lov, au, av, bu, bv)
    lo, hi = texture_range(texture, face)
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
            out[y, iu0 + k] = np.float32(texture_value(s, face, lo, hi, texture, k, row, lou,
                                                       lov, au, av, bu, bv))
    return y0, y1, x0, x1


# -- sparse redraw of a sub-pixel move -------------------------------------------------------
# The image is the face plus regions of constant reflectance bounded by weighted edges (the
# polygon's outline; a texture's grid lines between texels of different reflectance). After a
# rigid move by less than half a pixel, a pixel whose value changed is touched by an edge of
# the old or of the new image: if no edge touched it, its closed square would lie in one
# region A before and in another region after, so every point of it would lie in A but not in
# A moved - within the move's displacement (< 0.5 px) of A's moved boundary - while its
# centre is 0.5 px or more from that boundary, which does not touch the square. So only the
# pixels along the old and new edges (row intervals, below: those within SPARSE_MAX_PX of a new
# edge, which holds the old one) are recomputed, with the running row sum over those
# intervals alone - they hold every non-zero delta - which gives the same values, bit for bit,
# as a full redraw.

#: Row intervals kept per row before neighbours are merged (more: the nearest is widened).
MAX_INTERVALS = 16
#: Largest vertex displacement (px) redrawn sparsely: the argument needs every point near the
#: outline to move less than 0.5 px; vertices bound the outline's points, and the margin
#: covers a rotation's extra displacement of the pixels just outside it.
SPARSE_MAX_PX = 0.4


@njit(cache=True)
def _add_interval(iv, niv, y, a, b):
    n = niv[y]
    if n < iv.shape[1]:
        iv[y, n, 0] = a
        iv[y, n, 1] = b
        niv[y] = n + 1
        return
    best = 0  # full: widen the interval starting nearest (a superset stays correct)
    for j in range(1, n):
        if abs(iv[y, j, 0] - a) < abs(iv[y, best, 0] - a):
            best = j
    iv[y, best, 0] = min(iv[y, best, 0], a)
    iv[y, best, 1] = max(iv[y, best, 1], b)


@njit(cache=True)
def _edge_intervals(iv, niv, y_lo, y_hi, ua, va, ub, vb, m):
    """Add, per sensor row in ``[y_lo, y_hi)``, the columns whose closed pixel squares come
    within ``m`` px of the edge (plus a column of margin each side; image coordinates): all
    the pixels this edge touches, and those its position before a move of less than ``m``
    touched."""
    if va > vb:
        ua, va, ub, vb = ub, vb, ua, va
    flat = vb - va < 1e-12
    dudv = 0.0 if flat else (ub - ua) / (vb - va)
    r_first = max(int(math.floor(va - m)), y_lo)
    r_last = min(int(math.floor(vb + m)), y_hi - 1)
    for r in range(r_first, r_last + 1):
        # the part of the edge within m of the row strip [r, r + 1]
        top = min(max(r - m, va), vb)
        bottom = max(min(r + 1 + m, vb), va)
        if flat:
            ut, ub_ = ua, ub
        else:
            ut = ua + (top - va) * dudv
            ub_ = ua + (bottom - va) * dudv
        _add_interval(iv, niv, r, int(math.floor(min(ut, ub_) - m)) - 1,
                      int(math.floor(max(ut, ub_) + m)) + 2)


@njit(cache=True)
def _chain_intervals(iv, niv, y_lo, y_hi, us, vs, start, step, length, m):
    """:func:`_edge_intervals` for a chain of a convex polygon running down in ``v`` (the
    vertices ``start, start + step, ...``, ``length`` of them, modulo n), in one sweep: per
    row, the chain's extent within ``m`` of the row strip, one interval."""
    n = us.shape[0]
    v_first = vs[start]
    v_last = vs[(start + step * (length - 1)) % n]
    r_first = max(int(math.floor(v_first - m)), y_lo)
    r_last = min(int(math.floor(v_last + m)), y_hi - 1)
    seg = 0
    for r in range(r_first, r_last + 1):
        wt = min(max(r - m, v_first), v_last)
        wb = max(min(r + 1 + m, v_last), v_first)
        while seg < length - 2 and vs[(start + step * (seg + 1)) % n] < wt:
            seg += 1
        ka = (start + step * seg) % n
        kb = (start + step * (seg + 1)) % n if length > 1 else ka
        if vs[kb] > vs[ka]:
            u = us[ka] + (wt - vs[ka]) * (us[kb] - us[ka]) / (vs[kb] - vs[ka])
        else:
            u = us[ka]
        lo = u
        hi = u
        t = seg + 1
        while t < length:
            kt = (start + step * t) % n
            if vs[kt] > wb:
                kp = (start + step * (t - 1)) % n
                u = us[kp] + (wb - vs[kp]) * (us[kt] - us[kp]) / (vs[kt] - vs[kp])
                lo = min(lo, u)
                hi = max(hi, u)
                break
            lo = min(lo, us[kt])
            hi = max(hi, us[kt])
            t += 1
        _add_interval(iv, niv, r, int(math.floor(lo - m)) - 1, int(math.floor(hi + m)) + 2)


@njit(cache=True)
def _merge_intervals(iv, niv, y):
    """Sort row ``y``'s intervals and merge those that overlap or are 2 px apart or less."""
    n = niv[y]
    for j in range(1, n):  # insertion sort by start (a handful per row)
        a = iv[y, j, 0]
        b = iv[y, j, 1]
        m = j - 1
        while m >= 0 and iv[y, m, 0] > a:
            iv[y, m + 1, 0] = iv[y, m, 0]
            iv[y, m + 1, 1] = iv[y, m, 1]
            m -= 1
        iv[y, m + 1, 0] = a
        iv[y, m + 1, 1] = b
    if n == 0:
        return 0
    w = 0
    for j in range(1, n):
        if iv[y, j, 0] <= iv[y, w, 1] + 2:
            iv[y, w, 1] = max(iv[y, w, 1], iv[y, j, 1])
        else:
            w += 1
            iv[y, w, 0] = iv[y, j, 0]
            iv[y, w, 1] = iv[y, j, 1]
    niv[y] = w + 1
    return w + 1


@njit(cache=True)
def _sparse_walk(out, acc, u0, rv0, iv, niv, y_lo, y_hi, mode, face, p1, p2, row_ptr,
                 run_x0, run_x1, texture, grid):
    """Recompute the pixels of the merged row intervals from ``acc`` (origin ``(u0, rv0)``:
    the new outline's own buffer, as a full redraw has it); record them as runs.

    ``mode`` 0: polygon, :func:`polygon_value` (``p1`` = marker - face); 1: texture,
    :func:`texture_value` (``p1, p2`` = its range, ``grid`` = the local ``(ou, ov, au, av,
    bu, bv)``). Pixels outside ``acc`` get the face. Returns the run count;
    ``row_ptr`` (H + 1) indexes ``run_x0``, ``run_x1`` per sensor row.
    """
    height, width = out.shape
    rows, cols = acc.shape
    n_runs = 0
    for y in range(y_lo):
        row_ptr[y] = 0
    for y in range(y_lo, y_hi):
        row_ptr[y] = n_runs
        n = _merge_intervals(iv, niv, y)
        r = y - rv0
        has_acc = r >= 0 and r < rows
        s = 0.0
        for j in range(n):
            a = iv[y, j, 0]
            b = iv[y, j, 1]
            for x in range(a, b):
                k = x - u0
                if has_acc and k >= 0 and k < cols:
                    s += acc[r, k]
                    if mode == 0:
                        val = polygon_value(s, face, p1)
                    else:
                        val = texture_value(s, face, p1, p2, texture, k, r, grid[0], grid[1],
                                            grid[2], grid[3], grid[4], grid[5])
                else:
                    val = face
                if x >= 0 and x < width:
                    out[y, x] = np.float32(val)
            a = max(a, 0)
            b = min(b, width)
            if b > a:
                run_x0[n_runs] = a
                run_x1[n_runs] = b
                n_runs += 1
        niv[y] = 0
    for y in range(y_hi, height + 1):
        row_ptr[y] = n_runs
    return n_runs


@njit(cache=True)
def redraw_polygon(out, verts, old_pose, new_pose, cx, cy, inv_mm_per_px, face, marker, iv,
                   niv, row_ptr, run_x0, run_x1):
    """Redraw the polygon moved from ``old_pose`` to ``new_pose`` (``(x_mm, y_mm, cos, sin)``)
    in ``out``, which holds its rendering at ``old_pose``, if it moved less than
    ``SPARSE_MAX_PX``: only the pixels along the old and new edges are recomputed.

    Returns ``(done, y0, y1, x0, x1, n_runs)``: ``done`` False (nothing touched) for a larger
    move or an outline out of view; else the new drawn box (as :func:`draw_polygon`) and the
    recomputed pixels as ``n_runs`` runs (``row_ptr``, ``run_x0``, ``run_x1``). ``iv``
    (int64, (H, MAX_INTERVALS, 2)) and ``niv`` (int64, (H,), zeros) are scratch; ``niv`` is
    left zero.
    """
    height, width = out.shape
    ou_s, ov_s = polygon_image(verts, old_pose[0], old_pose[1], old_pose[2], old_pose[3], cx,
                               cy, inv_mm_per_px)
    us, vs = polygon_image(verts, new_pose[0], new_pose[1], new_pose[2], new_pose[3], cx, cy,
                           inv_mm_per_px)
    n = us.shape[0]
    for k in range(n):
        if math.hypot(us[k] - ou_s[k], vs[k] - ov_s[k]) >= SPARSE_MAX_PX:
            return False, 0, 0, 0, 0, 0
    umin = int(math.floor(us.min()))
    umax = int(math.ceil(us.max()))
    vmin = int(math.floor(vs.min()))
    vmax = int(math.ceil(vs.max()))
    if vmax <= 0 or vmin >= height or umax < 0 or umin >= width:
        return False, 0, 0, 0, 0, 0
    if (int(math.ceil(ov_s.max())) <= 0 or int(math.floor(ov_s.min())) >= height
            or int(math.ceil(ou_s.max())) < 0 or int(math.floor(ou_s.min())) >= width):
        return False, 0, 0, 0, 0, 0
    rv0 = max(vmin, 0)
    rv1 = min(vmax, height)
    acc = np.zeros((rv1 - rv0, umax - umin + 2))
    accumulate_polygon(acc, us, vs, umin, rv0)
    y_lo = max(min(vmin, int(math.floor(ov_s.min()))) - 1, 0)
    y_hi = min(max(vmax, int(math.ceil(ov_s.max()))) + 1, height)
    # the old edges lie within SPARSE_MAX_PX of the new ones (their points moved less); the
    # outline is convex: two chains from its top vertex down to its bottom one
    top = 0
    bot = 0
    for k in range(n):
        if vs[k] < vs[top]:
            top = k
        if vs[k] > vs[bot]:
            bot = k
    _chain_intervals(iv, niv, y_lo, y_hi, us, vs, top, 1, (bot - top) % n + 1, SPARSE_MAX_PX)
    _chain_intervals(iv, niv, y_lo, y_hi, us, vs, top, -1, (top - bot) % n + 1, SPARSE_MAX_PX)
    n_runs = _sparse_walk(out, acc, umin, rv0, iv, niv, y_lo, y_hi, 0, face, marker - face,
                          0.0, row_ptr, run_x0, run_x1, np.zeros((1, 1)),
                          (0.0, 0.0, 1.0, 0.0, 0.0, 1.0))
    return True, rv0, rv1, max(umin, 0), min(umin + acc.shape[1], width), n_runs


@njit(cache=True)
def _texture_edge_intervals(iv, niv, y_lo, y_hi, texture, face, ou, ov, au, av, bu, bv):
    edges = texture_edges(texture, face, ou, ov, au, av, bu, bv)
    for i in range(edges.shape[0]):
        _edge_intervals(iv, niv, y_lo, y_hi, edges[i, 0], edges[i, 1], edges[i, 2],
                        edges[i, 3], SPARSE_MAX_PX)


@njit(cache=True)
def redraw_texture(out, texture, old_frame, new_frame, texel_px_u, texel_px_v, face, iv, niv,
                   row_ptr, run_x0, run_x1):
    """:func:`redraw_polygon` for a texture; ``*_frame`` = ``(cu, cv, cos, sin)``."""
    trows, tcols = texture.shape
    height, width = out.shape
    o_ou, o_ov, o_au, o_av, o_bu, o_bv, o_umin, o_umax, o_vmin, o_vmax = texture_frame(
        tcols, trows, old_frame[0], old_frame[1], old_frame[2], old_frame[3], texel_px_u,
        texel_px_v)
    ou, ov, au, av, bu, bv, umin_f, umax_f, vmin_f, vmax_f = texture_frame(
        tcols, trows, new_frame[0], new_frame[1], new_frame[2], new_frame[3], texel_px_u,
        texel_px_v)
    for corner in range(4):
        a = float(tcols) if corner == 1 or corner == 2 else 0.0
        b = float(trows) if corner >= 2 else 0.0
        du = (ou + a * au + b * bu) - (o_ou + a * o_au + b * o_bu)
        dv = (ov + a * av + b * bv) - (o_ov + a * o_av + b * o_bv)
        if math.hypot(du, dv) >= SPARSE_MAX_PX:
            return False, 0, 0, 0, 0, 0
    iu0 = int(math.floor(umin_f))
    iu1 = int(math.ceil(umax_f))
    iv0 = int(math.floor(vmin_f))
    iv1 = int(math.ceil(vmax_f))
    if iv1 <= 0 or iv0 >= height or iu1 < 0 or iu0 >= width:
        return False, 0, 0, 0, 0, 0
    if (int(math.ceil(o_vmax)) <= 0 or int(math.floor(o_vmin)) >= height
            or int(math.ceil(o_umax)) < 0 or int(math.floor(o_umin)) >= width):
        return False, 0, 0, 0, 0, 0
    rv0 = max(iv0, 0)
    rv1 = min(iv1, height)
    acc = np.zeros((rv1 - rv0, iu1 - iu0 + 2))
    lou = ou - iu0
    lov = ov - rv0
    texture_accumulate(acc, texture, face, lou, lov, au, av, bu, bv)
    lo, hi = texture_range(texture, face)
    y_lo = max(min(iv0, int(math.floor(o_vmin))) - 1, 0)
    y_hi = min(max(iv1, int(math.ceil(o_vmax))) + 1, height)
    # the old grid lines lie within SPARSE_MAX_PX of the new ones (their points moved less)
    _texture_edge_intervals(iv, niv, y_lo, y_hi, texture, face, ou, ov, au, av, bu, bv)
    n_runs = _sparse_walk(out, acc, iu0, rv0, iv, niv, y_lo, y_hi, 1, face, lo, hi, row_ptr,
                          run_x0, run_x1, texture, (lou, lov, au, av, bu, bv))
    return True, rv0, rv1, max(iu0, 0), min(iu0 + acc.shape[1], width), n_runs


@njit(cache=True)
def relight_runs(lum, refl, light, field, row_ptr, run_x0, run_x1):
    """``lum = refl * light`` on the runs (``field``: ``light`` is an (H, W) irradiance;
    else its ``[0, 0]`` is the uniform value)."""
    height = lum.shape[0]
    e = light[0, 0]
    for y in range(height):
        for j in range(row_ptr[y], row_ptr[y + 1]):
            for x in range(run_x0[j], run_x1[j]):
                if field:
                    e = light[y, x]
                lum[y, x] = refl[y, x] * e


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
