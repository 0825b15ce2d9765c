"""Tests of rbcdd.normals: closed-form eigenvectors, grid and kNN normals, edge-aware windows."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scenes import render, robot_at, wall_with_door
from scipy import ndimage

from rbcdd.normals import (
    depth_edges,
    estimate_normals,
    grid_normals,
    knn_normals,
    median3x3,
    smallest_eigvecs,
    window_half_widths,
)
from rbcdd.params import NormalParams


@settings(max_examples=50, deadline=None)
@given(st.integers(0, 2**31 - 1))
def test_closed_form_eigen_matches_numpy(seed: int) -> None:
    rng = np.random.default_rng(seed)
    a = rng.normal(size=(64, 3, 3))
    cov = a @ a.transpose(0, 2, 1)
    evals, normal = smallest_eigvecs(cov)
    ref_vals, ref_vecs = np.linalg.eigh(cov)
    np.testing.assert_allclose(evals, ref_vals, rtol=1e-7, atol=1e-9)
    dots = np.abs(np.einsum("ij,ij->i", normal, ref_vecs[:, :, 0]))
    separated = (ref_vals[:, 1] - ref_vals[:, 0]) > 1e-6 * ref_vals[:, 2]
    np.testing.assert_allclose(dots[separated], 1.0, atol=1e-6)


def test_grid_normals_of_a_noisy_wall_face_the_sensor() -> None:
    pts = render(wall_with_door(door="none"), robot_at(2.0, 90.0), 0.0, noise_m=0.004)
    res = estimate_normals(pts, NormalParams(grid_stride=2))
    assert res.method == "grid" and res.stride == 2
    assert res.points.shape == (240, 320, 3)
    wall = res.normals[20:100, 40:280].reshape(-1, 3)
    wall = wall[np.isfinite(wall).all(axis=1)]
    angle = np.degrees(np.arccos(np.clip(-wall[:, 0], -1, 1)))
    assert np.median(angle) < 1.0
    assert np.percentile(angle, 95) < 3.0
    assert np.nanmedian(res.curvature[20:100, 40:280]) < 0.01


def test_knn_normals_on_an_unorganized_plane() -> None:
    rng = np.random.default_rng(1)
    xy = rng.uniform(-1, 1, size=(3000, 2))
    pts = np.column_stack([np.full(3000, 2.0), xy]) + rng.normal(0, 0.002, (3000, 3)) * [1, 0, 0]
    normals, curvature, nbrs = knn_normals(pts, 30)
    assert nbrs.shape == (3000, 30)
    assert (nbrs[:, 0] == np.arange(3000)).all()
    np.testing.assert_allclose(np.median(normals, axis=0), [-1.0, 0.0, 0.0], atol=1e-3)
    assert np.median(curvature) < 0.01
    res = estimate_normals(pts.astype(np.float32), NormalParams())
    assert res.method == "knn" and not res.organized


def test_depth_edges_find_a_recess_but_not_a_grazing_plane() -> None:
    v, u = np.mgrid[-30:30, -20:20].astype(float) * 2.0 / 525.0
    rays = np.stack([np.ones_like(u), -u, -v], axis=-1)
    step = rays * np.where(u < 0, 2.0, 2.15)[..., None]  # a 15 cm recess at 2 m
    edges = depth_edges(step.astype(np.float32), 0.024)
    assert edges[:, 19:21].all() and not edges[:, :17].any() and not edges[:, 23:].any()
    # a plane met at 66-74° of incidence: the range grows fast from pixel to pixel, smoothly
    n = np.array([-np.cos(np.radians(70.0)), -np.sin(np.radians(70.0)), 0.0])
    t = 2.0 / -(rays @ n)
    assert not depth_edges((rays * t[..., None]).astype(np.float32), 0.024).any()


def test_windows_narrow_next_to_an_edge() -> None:
    v, u = np.mgrid[-30:30, -40:40].astype(float) * 2.0 / 525.0
    rays = np.stack([np.ones_like(u), -u, -v], axis=-1)
    step = (rays * np.where(u < 0, 2.0, 2.15)[..., None]).astype(np.float32)
    params = NormalParams()
    half = window_half_widths(step, 2.0 / 525.0, params, stride=2)
    edges = depth_edges(step, params.depth_change_factor * 2)
    assert edges.any()
    assert half[edges].max() <= 1
    assert half[:, 0].max() > 5, "far from the edge the window is wide"
    flat = window_half_widths(step, 2.0 / 525.0, NormalParams(depth_change_factor=0.0), stride=2)
    assert (flat >= half).all() and (flat > half).any()


@pytest.mark.parametrize("stride", [1, 3])
def test_stride_decimates_the_grid(stride: int) -> None:
    pts = render(wall_with_door(), robot_at(2.0, 90.0), 0.0)
    res = estimate_normals(pts, NormalParams(grid_stride=stride))
    assert res.points.shape[:2] == pts[::stride, ::stride].shape[:2]


@settings(max_examples=60, deadline=None)
@given(
    st.integers(1, 9),
    st.integers(1, 9),
    st.integers(0, 2**31 - 1),
)
def test_median3x3_is_ndimage_median_filter(h: int, w: int, seed: int) -> None:
    rng = np.random.default_rng(seed)
    image = rng.normal(size=(h, w)).round(1)  # ties too
    image[rng.random((h, w)) < 0.2] = np.inf
    expected = ndimage.median_filter(image, size=3, mode="nearest")
    np.testing.assert_array_equal(median3x3(image), expected)


def _grid_normals_vectorised(
    points: np.ndarray, half_window: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The integral-image normals written with numpy alone (the pre-compiled implementation)."""
    h, w, _ = points.shape
    valid = np.isfinite(points).all(axis=2)
    centre = np.nanmean(points[valid], axis=0)
    p = np.where(valid[..., None], points - centre, 0.0).astype(np.float64)
    x, y, z = p[..., 0], p[..., 1], p[..., 2]
    chans = np.stack([valid, x, y, z, x * x, x * y, x * z, y * y, y * z, z * z], axis=-1)
    integral = np.zeros((h + 1, w + 1, 10))
    integral[1:, 1:] = np.cumsum(np.cumsum(chans, axis=0), axis=1)
    rows, cols = np.nonzero(valid)
    r = half_window[rows, cols]
    r0, r1 = np.clip(rows - r, 0, h), np.clip(rows + r + 1, 0, h)
    c0, c1 = np.clip(cols - r, 0, w), np.clip(cols + r + 1, 0, w)
    s = integral[r1, c1] - integral[r0, c1] - integral[r1, c0] + integral[r0, c0]
    n = s[:, 0]
    mean = s[:, 1:4] / n[:, None]
    second = s[:, 4:] / n[:, None]
    cov = np.empty((len(n), 3, 3))
    cov[:, 0, 0] = second[:, 0] - mean[:, 0] ** 2
    cov[:, 0, 1] = cov[:, 1, 0] = second[:, 1] - mean[:, 0] * mean[:, 1]
    cov[:, 0, 2] = cov[:, 2, 0] = second[:, 2] - mean[:, 0] * mean[:, 2]
    cov[:, 1, 1] = second[:, 3] - mean[:, 1] ** 2
    cov[:, 1, 2] = cov[:, 2, 1] = second[:, 4] - mean[:, 1] * mean[:, 2]
    cov[:, 2, 2] = second[:, 5] - mean[:, 2] ** 2
    evals, normal = smallest_eigvecs(cov)
    evals = np.clip(evals, 0.0, None)
    total = evals.sum(axis=1)
    curv = np.where(total > 0, evals[:, 0] / np.where(total > 0, total, 1.0), 0.0)
    normal[np.einsum("ij,ij->i", normal, points[rows, cols]) > 0] *= -1.0
    enough = n >= 3
    normals = np.full((h, w, 3), np.nan, dtype=np.float32)
    curvature = np.full((h, w), np.nan, dtype=np.float32)
    normals[rows[enough], cols[enough]] = normal[enough]
    curvature[rows[enough], cols[enough]] = curv[enough]
    ok = np.zeros((h, w), dtype=bool)
    ok[rows[enough], cols[enough]] = True
    return normals, curvature, ok


def test_grid_normals_are_the_vectorised_formula_to_the_last_bit() -> None:
    pts = render(wall_with_door(recess=0.1), robot_at(2.5, 60.0), 30.0, noise_m=0.004)
    sub = np.ascontiguousarray(pts[::3, ::3])
    sub[40:44, 50:60] = np.nan  # a hole, and isolated points whose windows hold too few
    sub[100, ::7] = np.nan
    half = window_half_widths(sub, 3.0 / 525.0, NormalParams(), stride=3)
    half[::5, ::5] = 0  # single-point windows: no normal
    got = grid_normals(sub, half)
    want = _grid_normals_vectorised(sub, half)
    assert want[2].sum() > 0.9 * np.isfinite(sub).all(axis=2).sum()
    assert not want[2][::5, ::5].any()
    for g, e in zip(got, want, strict=True):
        assert g.dtype == e.dtype
        np.testing.assert_array_equal(g, e)
