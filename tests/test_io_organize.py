"""Tests of :mod:`rbcdd.io.organize`: an unorganized camera cloud back on its grid, and refusals."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from scenes import heading_towards, render, robot_at, wall_with_door

from rbcdd.io import load_scan, make_scan, write_scan
from rbcdd.io.organize import Organized, organize
from rbcdd.pipeline import detect


def pinhole(
    h: int, w: int, fx: float, fy: float, cx: float, cy: float, seed: int = 0
) -> np.ndarray:
    """(h, w, 3) body-frame points of a camera looking at a bumpy surface 2-4 m ahead, a tenth
    of the pixels without a return."""
    rng = np.random.default_rng(seed)
    v, u = np.mgrid[0:h, 0:w].astype(np.float64)
    depth = 3.0 + 0.5 * np.sin(u / 37.0) + 0.3 * np.cos(v / 23.0) + rng.normal(0, 0.01, (h, w))
    pts = np.stack([depth, -(u - cx) / fx * depth, -(v - cy) / fy * depth], axis=-1)
    pts[rng.random((h, w)) < 0.1] = np.nan
    return pts.astype(np.float32)


def flat(grid: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The finite points of ``grid`` in row-major order, and their flat pixel indices."""
    f = grid.reshape(-1, 3)
    keep = np.flatnonzero(np.isfinite(f).all(axis=1))
    return f[keep], keep


def found(result: Organized | str) -> Organized:
    assert not isinstance(result, str), result
    return result


@pytest.mark.parametrize(
    ("h", "w", "fx", "fy", "cx", "cy"),
    [
        (480, 640, 525.0, 525.0, 319.5, 239.5),  # the method's Kinect
        (240, 320, 262.5, 262.5, 159.5, 119.5),  # its QVGA mode
        (480, 640, 570.3, 570.3, 314.5, 235.5),  # a Kinect's own calibration, off centre
        (360, 480, 600.0, 580.0, 250.0, 170.0),  # unequal focal lengths
        (240, 640, 525.0, 262.5, 319.5, 119.5),  # rows twice as far apart as columns
    ],
)
def test_a_camera_cloud_gets_its_pixels_back(
    h: int, w: int, fx: float, fy: float, cx: float, cy: float
) -> None:
    grid = pinhole(h, w, fx, fy, cx, cy)
    pts, idx = flat(grid)
    order = np.random.default_rng(1).permutation(len(pts))  # the file's order is no help
    res = found(organize(pts[order]))
    lat = res.lattice
    assert lat.fx == pytest.approx(fx, rel=1e-5) and lat.fy == pytest.approx(fy, rel=1e-5)
    assert lat.on_node == 1.0
    rows, cols = np.divmod(idx[order], w)
    # every point in its own pixel, the grid shifted by one constant offset at most
    dr, dc = np.unique(res.rows - rows), np.unique(res.cols - cols)
    assert len(dr) == 1 and len(dc) == 1
    np.testing.assert_array_equal(res.points[res.rows, res.cols], pts[order])
    assert np.isfinite(res.points).all(axis=2).sum() == len(pts)
    # the grid spans the returns, and the principal point is found where it lies in it
    assert (lat.width, lat.height) == (cols.max() - cols.min() + 1, rows.max() - rows.min() + 1)
    assert lat.cx == pytest.approx(cx - cols.min(), abs=1e-3)
    assert lat.cy == pytest.approx(cy - rows.min(), abs=1e-3)


def test_a_centred_frame_comes_back_as_it_was() -> None:
    grid = pinhole(480, 640, 525.0, 525.0, 319.5, 239.5)
    h, w = grid.shape[:2]
    v, u = np.mgrid[0:h, 0:w].astype(np.float64)
    edge = (u == 0) | (u == w - 1) | (v == 0) | (v == h - 1)  # returns all round the image
    grid[edge] = np.stack([np.full_like(u, 2.0), -(u - 319.5) / 262.5, -(v - 239.5) / 262.5], -1)[
        edge
    ]
    res = found(organize(flat(grid)[0]))
    np.testing.assert_array_equal(res.points, grid)


def test_a_hole_in_the_middle_of_the_view_does_not_hide_the_grid() -> None:
    # row-major, as PCL and PLY exports keep them, and nothing returned round the image's
    # centre (a corridor running on out of range)
    xy = robot_at(2.5, 70.0)
    grid = render(wall_with_door(), xy, heading_towards(xy), noise_m=0.003)
    grid[:, 224:416] = np.nan  # the middle 30% of the columns
    pts, idx = flat(grid)
    res = found(organize(pts))
    rows, cols = np.divmod(idx, 640)
    assert len(np.unique(res.rows - rows)) == 1 and len(np.unique(res.cols - cols)) == 1


def test_a_stray_point_does_not_stretch_the_grid() -> None:
    grid = pinhole(240, 320, 262.5, 262.5, 159.5, 119.5)
    grid[0, 0] = grid[-1, -1] = (2.0, 2.0 * 159.5 / 262.5, 2.0 * 119.5 / 262.5)  # the corners
    grid[-1, -1] *= np.array([1.0, -1.0, -1.0], np.float32)
    pts, _ = flat(grid)
    stray = np.array([[0.1, 2.0, 0.0]], np.float32)  # off the lattice, far to the left
    res = found(organize(np.concatenate([pts, stray])))
    assert res.points.shape == (240, 320, 3) and res.dropped == 1
    assert res.rows[-1] == -1 and res.cols[-1] == -1


def test_colours_follow_their_points() -> None:
    pts, idx = flat(pinhole(240, 320, 262.5, 262.5, 159.5, 119.5))
    rgb = np.stack([idx % 256, (idx // 256) % 256, idx // 65536], axis=1).astype(np.uint8)
    res = found(organize(pts, rgb))
    assert res.rgb is not None and res.rgb.shape == (*res.points.shape[:2], 3)
    back = res.rgb[res.rows, res.cols].astype(np.int64)
    np.testing.assert_array_equal(back[:, 0] + 256 * back[:, 1] + 65536 * back[:, 2], idx)


def test_two_points_on_one_pixel_keep_the_nearer() -> None:
    pts, _ = flat(pinhole(240, 320, 262.5, 262.5, 159.5, 119.5))
    behind = pts[:5] * np.float32(1.5)  # further along the same rays
    res = found(organize(np.concatenate([behind, pts])))
    np.testing.assert_array_equal(res.points[res.rows[5:10], res.cols[5:10]], pts[:5])


def test_clouds_no_one_camera_took_stay_unorganized() -> None:
    pts, _ = flat(pinhole(240, 320, 262.5, 262.5, 159.5, 119.5))
    rng = np.random.default_rng(2)
    # jittered off their rays (isotropic noise): no lattice to read pixels from
    jitter = pts + rng.normal(0, 0.004, pts.shape).astype(np.float32)
    assert "pinhole camera's grid" in str(organize(jitter))
    # a lidar's sweep all round
    around = np.concatenate([pts, pts * np.array([-1.0, 1.0, 1.0], np.float32)])
    assert "behind the sensor" in str(organize(around))
    # two views merged: the second camera a few centimetres aside
    other = pts[::2] + np.array([0.0, 0.031, 0.0], np.float32)
    assert isinstance(organize(np.concatenate([pts, other])), str)
    # thinned by a 2 cm voxel filter: each voxel's mean, off every ray
    keys, inverse = np.unique(np.floor(pts / 0.02).astype(np.int64), axis=0, return_inverse=True)
    sums = np.zeros((len(keys), 3))
    np.add.at(sums, inverse.ravel(), pts)
    voxels = (sums / np.bincount(inverse.ravel())[:, None]).astype(np.float32)
    assert "pinhole camera's grid" in str(organize(voxels))
    # a handful of points
    assert "too few" in str(organize(pts[:500]))


def test_a_ply_export_of_a_scan_is_read_organized_and_decided_alike(tmp_path: Path) -> None:
    xy = robot_at(2.5, 70.0)
    psi = heading_towards(xy)
    grid = render(wall_with_door(), xy, psi, noise_m=0.003)
    ply = write_scan(tmp_path / "door.ply", grid, sidecar={"heading_deg": psi})
    scan = load_scan(ply)
    assert scan.organized and scan.points.shape[:2] == grid.shape[:2]
    assert any(
        "put back on its camera's 640x480 grid (fx 525.0, fy 525.0 px)" in n for n in scan.notes
    )
    organized = detect(make_scan(grid, heading_deg=psi, heading_source="cli"))
    read = detect(scan)
    assert organized.decision.closed_door and read.decision.closed_door
    np.testing.assert_allclose(
        read.decision.doors[0].center_aligned, organized.decision.doors[0].center_aligned, atol=1e-3
    )
    # asked not to, the loader leaves it as the file has it
    kept = make_scan(flat(grid)[0], organize=False)
    assert not kept.organized and kept.notes == ()
