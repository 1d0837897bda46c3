"""Marker renderer: exact coverage, centroid = projected pose, incremental redraw."""

import math
import sys
from pathlib import Path

import numpy as np
import pytest

from evslip.core import SensorGeometry
from evslip.errors import ConfigError
from evslip.sim.camera import PinholeCamera
from evslip.sim.marker import MarkerRenderer, shape_vertices_mm

sys.path.insert(0, str(Path(__file__).resolve().parent))
import naive_render  # noqa: E402

CAM = PinholeCamera()


def _centroid(img, face):
    w = face - img.astype(np.float64)
    yy, xx = np.mgrid[0:img.shape[0], 0:img.shape[1]] + 0.5
    return (w * xx).sum() / w.sum(), (w * yy).sum() / w.sum(), w.sum()


@pytest.mark.parametrize("shape", ["square", "circle", "rectangle", "triangle", "texture"])
def test_image_centroid_matches_projected_pose(shape):
    r = MarkerRenderer(CAM, shape, size_mm=10.0)
    rng = np.random.default_rng(7)
    poses = [(0.0, 0.0, 0.0), (0.013, -0.021, 0.0)]  # axis aligned, sub-pixel offsets
    poses += [tuple(rng.uniform([-4, -3, -np.pi], [4, 3, np.pi])) for _ in range(8)]
    for x, y, th in poses:
        img = r.render(x, y, th)
        assert img.dtype == np.float32 and img.min() >= 0.0 and img.max() <= 1.0
        cu, cv, _ = _centroid(img, r.face_reflectance)
        pu, pv = CAM.project(x, y)
        assert abs(cu - pu) < 0.1 and abs(cv - pv) < 0.1, (shape, x, y, th, cu - pu, cv - pv)


@pytest.mark.parametrize("shape,area_mm2", [("square", 100.0), ("circle", math.pi * 25.0),
                                            ("rectangle", 50.0),
                                            ("triangle", math.sqrt(3) / 4 * 100.0)])
def test_coverage_integrates_to_the_shape_area(shape, area_mm2):
    r = MarkerRenderer(CAM, shape, size_mm=10.0)
    img = r.render(0.3, -0.7, 0.4)
    _, _, dark = _centroid(img, r.face_reflectance)
    area_px = dark / (r.face_reflectance - r.marker_reflectance)
    assert area_px * CAM.mm_per_pixel ** 2 == pytest.approx(area_mm2, rel=1e-4)


@pytest.mark.parametrize("shape", ["square", "triangle"])
def test_kernel_matches_naive_clipping(shape):
    cam = PinholeCamera(geometry=SensorGeometry(40, 30), distance_mm=120.0)
    r = MarkerRenderer(cam, shape, size_mm=10.0)
    x, y, th = 0.4, -0.3, 0.37
    img = r.render(x, y, th)
    poly = [tuple(p) for p in r.outline_px(x, y, th)]
    ref = naive_render.render_polygon(cam.geometry.shape, poly, r.face_reflectance,
                                      r.marker_reflectance)
    np.testing.assert_allclose(img, ref, atol=2e-6)


@pytest.mark.parametrize("texture", [None, "random"])
def test_texture_kernel_matches_naive_clipping(texture):
    cam = PinholeCamera(geometry=SensorGeometry(40, 30), distance_mm=120.0)
    tex = None if texture is None else np.random.default_rng(3).uniform(0, 1, (5, 7))
    r = MarkerRenderer(cam, "texture", size_mm=10.0, texture=tex)
    x, y, th = 0.4, -0.3, 0.37
    img = r.render(x, y, th)
    cu, cv = cam.project(x, y)
    texel = r.size_mm / r.texture.shape[1] / cam.mm_per_pixel
    ref = naive_render.render_texture(cam.geometry.shape, r.texture, cu, cv, th, texel,
                                      r.face_reflectance)
    np.testing.assert_allclose(img, ref, atol=2e-6)


@pytest.mark.parametrize("shape", ["square", "triangle", "texture"])
def test_brightness_changes_continuously_with_sub_pixel_shifts(shape):
    """Exact coverage: a shift of h px changes the image by h times its derivative, down to
    1e-5 px (float32 resolution), so a slow drift is rendered as a slow change."""
    r = MarkerRenderer(CAM, shape, size_mm=10.0)
    x, y, th = 0.31, -0.17, 0.23
    base = r.render(x, y, th).astype(np.float64)
    h0 = 1e-2
    slope = (r.render(x + h0 * CAM.mm_per_pixel, y, th) - base) / h0
    assert np.abs(slope).sum() > 50  # the edges move
    for h in (1e-3, 1e-4, 1e-5):
        diff = r.render(x + h * CAM.mm_per_pixel, y, th) - base
        # L1 over the image: linear in h up to the curvature (h / h0) and float32 rounding
        err = np.abs(diff - h * slope).sum() / (h * np.abs(slope).sum())
        assert err < 0.05, (shape, h, err)


def test_incremental_render_equals_fresh_render_and_reports_dirty_box():
    r = MarkerRenderer(CAM, "square", size_mm=8.0)
    buf = np.empty(CAM.geometry.shape, dtype=np.float32)
    r.render(0.0, 0.0, 0.0, out=buf)
    assert r.dirty_bbox == (0, 180, 0, 240)
    before = buf.copy()
    r.render(0.5, 0.2, 0.1, out=buf)
    y0, y1, x0, x1 = r.dirty_bbox
    assert (y1 - y0) < 180 and (x1 - x0) < 240
    changed = np.argwhere(buf != before)
    assert changed[:, 0].min() >= y0 and changed[:, 0].max() < y1
    assert changed[:, 1].min() >= x0 and changed[:, 1].max() < x1
    np.testing.assert_array_equal(buf, MarkerRenderer(CAM, "square", size_mm=8.0)
                                  .render(0.5, 0.2, 0.1))
    r.render(0.5, 0.2, 0.1, out=buf)
    assert r.dirty_bbox is None  # same pose, nothing redrawn


def _run_mask(runs, shape):
    row_ptr, x0, x1 = runs
    mask = np.zeros(shape, dtype=bool)
    for y in range(shape[0]):
        for j in range(row_ptr[y], row_ptr[y + 1]):
            mask[y, x0[j]:x1[j]] = True
    return mask


_BLACK_AND_GREY = np.where(np.random.default_rng(5).random((4, 7)) < 0.5, 0.0,
                           np.random.default_rng(6).uniform(0, 1, (4, 7)))


@pytest.mark.parametrize("shape,kwargs", [
    ("square", {}), ("circle", {}), ("triangle", {}), ("texture", {}),
    ("square", dict(marker_reflectance=0.0)),      # black: no rounding flicker inside
    ("texture", dict(texture=_BLACK_AND_GREY)),    # texels of 0 and equal neighbours
])
def test_incremental_renders_of_any_pose_sequence_equal_fresh_renders(shape, kwargs):
    """Sub-pixel steps (redrawn sparsely, along the edges), at the border too, jumps that
    overlap the old box partly or not at all, out of view and back: always bit-identical to
    a fresh render, and the reported runs / box hold every changed pixel."""
    r = MarkerRenderer(CAM, shape, size_mm=8.0, **kwargs)
    fresh = MarkerRenderer(CAM, shape, size_mm=8.0, **kwargs)
    buf = np.empty(CAM.geometry.shape, dtype=np.float32)
    rng = np.random.default_rng(11)
    pose = np.array([0.0, 0.0, 0.1])
    r.render(*pose, out=buf)
    sparse = 0
    for k in range(120):
        kind = k % 12
        if kind < 8:
            scale = (1e-6, 1e-4, 1e-2)[kind % 3]
            pose = pose + rng.normal(0, scale, 3) * [1, 1, 0.1]   # sub-pixel creep
        elif kind == 8:
            pose = pose + rng.uniform(-3, 3, 3)             # jump, boxes overlap or not
        elif kind == 9:
            pose = np.array([rng.choice([-1, 1]) * 30.0, 0.0, 0.0])  # out of view
        elif kind == 10:
            pose = np.array([13.5 * rng.choice([-1, 1]), rng.uniform(-9, 9), 0.3])  # border
        else:
            pose = rng.uniform([-8, -6, -3], [8, 6, 3])     # back, maybe at the border
        before = buf.copy()
        r.render(*pose, out=buf)
        np.testing.assert_array_equal(buf, fresh.render(*pose))
        changed = buf != before
        if r.dirty_runs is not None:
            sparse += 1
            assert not np.any(changed & ~_run_mask(r.dirty_runs, buf.shape))
        if changed.any():
            y0, y1, x0, x1 = r.dirty_bbox
            idx = np.argwhere(changed)
            assert idx[:, 0].min() >= y0 and idx[:, 0].max() < y1
            assert idx[:, 1].min() >= x0 and idx[:, 1].max() < x1
    assert sparse >= 60


def test_sparse_redraw_recomputes_only_the_edges():
    r = MarkerRenderer(CAM, "square", size_mm=12.0)
    buf = np.empty(CAM.geometry.shape, dtype=np.float32)
    r.render(0.3, -0.2, 0.0, out=buf)
    r.render(0.3 + 1e-5, -0.2 + 1e-5, 0.0, out=buf)  # 1e-4 px
    assert r.dirty_runs is not None
    n = _run_mask(r.dirty_runs, buf.shape).sum()
    y0, y1, x0, x1 = r.dirty_bbox
    assert n < 0.15 * (y1 - y0) * (x1 - x0)  # a ring a few pixels wide, not the box


def test_marker_out_of_view_leaves_the_face():
    r = MarkerRenderer(CAM, "circle", size_mm=5.0)
    img = r.render(100.0, 0.0, 0.0)
    assert np.all(img == np.float32(r.face_reflectance))
    half = r.render(CAM.field_of_view_mm[0] / 2, 0.0, 0.0)  # centred on the right border
    _, _, dark = _centroid(half, r.face_reflectance)
    full = (r.face_reflectance - r.marker_reflectance) * math.pi * 6.25 / CAM.mm_per_pixel ** 2
    assert dark == pytest.approx(full / 2, rel=1e-3)


def test_triangle_vertices_have_centroid_at_origin():
    v = shape_vertices_mm("triangle", 12.0)
    assert np.allclose(v.mean(axis=0), 0.0)
    assert np.linalg.norm(v[0] - v[1]) == pytest.approx(12.0)


@pytest.mark.parametrize("kwargs", [dict(shape="star"), dict(size_mm=0.0),
                                    dict(marker_reflectance=1.5), dict(supersample=0),
                                    dict(shape="texture", texture=np.full((3, 3), 2.0)),
                                    dict(shape="square", texture=np.zeros((2, 2)))])
def test_bad_parameters_raise_config_error(kwargs):
    with pytest.raises(ConfigError):
        MarkerRenderer(CAM, **kwargs)


def test_bad_pose_and_buffer_raise_config_error():
    r = MarkerRenderer(CAM)
    with pytest.raises(ConfigError):
        r.render(float("nan"), 0.0, 0.0)
    with pytest.raises(ConfigError):
        r.render(0.0, 0.0, 0.0, out=np.empty((10, 10), np.float32))
