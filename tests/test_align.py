"""Tests of rbcdd.align: the heading convention, refinement, estimation and levelling."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scenes import heading_towards, render, robot_at, wall_with_door

from rbcdd.align import align, rot_z, rotate_points, rotation_between
from rbcdd.params import AlignParams


def _wall_x_spread(points: np.ndarray, R: np.ndarray) -> float:
    """Spread of aligned x over the wall-face points of a frontal band of rows."""
    p = points[100:200].reshape(-1, 3)
    p = p[np.isfinite(p).all(axis=1)] @ R.T
    x = p[:, 0]
    wall = np.abs(x - np.median(x)) < 0.05
    return float(np.ptp(x[wall]))


def test_rot_z_is_counter_clockwise_about_z() -> None:
    np.testing.assert_allclose(rot_z(90.0) @ [1.0, 0.0, 0.0], [0.0, 1.0, 0.0], atol=1e-12)
    np.testing.assert_allclose(rot_z(-30.0) @ rot_z(30.0), np.eye(3), atol=1e-12)


def test_rotation_between_maps_a_onto_b() -> None:
    a = np.array([0.1, -0.2, 0.97])
    a /= np.linalg.norm(a)
    R = rotation_between(a, np.array([0.0, 0.0, 1.0]))
    np.testing.assert_allclose(R @ a, [0.0, 0.0, 1.0], atol=1e-12)
    np.testing.assert_allclose(R @ R.T, np.eye(3), atol=1e-12)


@pytest.mark.parametrize("angle", [50.0, 90.0, 125.0])
def test_given_heading_makes_the_wall_parallel_to_yz(angle: float) -> None:
    xy = robot_at(2.5, angle)
    psi = heading_towards(xy)
    pts = render(wall_with_door(), xy, psi)
    res = align(pts, psi, "sidecar", AlignParams(refine_heading=False))
    assert res.heading_source == "sidecar"
    assert res.heading_deg == pytest.approx(psi, abs=1e-9)
    wall = res.points[60:120, :].reshape(-1, 3)
    wall = wall[np.isfinite(wall).all(axis=1)]
    # the wall face (x = 2.5 sin(angle) in front of the sensor) dominates those rows
    expected = 2.5 * math.sin(math.radians(angle))
    assert np.median(wall[:, 0]) == pytest.approx(expected, abs=0.12)


def test_refinement_corrects_a_wrong_heading() -> None:
    xy = robot_at(2.5, 70.0)
    psi = heading_towards(xy)
    pts = render(wall_with_door(), xy, psi, noise_m=0.003)
    res = align(pts, psi + 4.0, "sidecar", AlignParams())
    assert res.heading_given_deg == pytest.approx(psi + 4.0)
    assert res.heading_deg == pytest.approx(psi, abs=0.5)
    assert res.heading_refinement_deg == pytest.approx(-4.0, abs=0.5)
    off = align(pts, psi + 4.0, "sidecar", AlignParams(refine_heading=False))
    assert _wall_x_spread(pts, res.R_aligned_sensor) < _wall_x_spread(pts, off.R_aligned_sensor)


def test_heading_is_estimated_when_missing() -> None:
    xy = robot_at(2.0, 80.0)
    psi = heading_towards(xy)
    res = align(render(wall_with_door(), xy, psi), None, None, AlignParams())
    assert res.heading_source == "estimated"
    assert res.heading_deg == pytest.approx(psi, abs=1.0)


def test_parameter_override_wins_and_is_reported_as_cli() -> None:
    pts = render(wall_with_door(), robot_at(2.0, 90.0), 0.0)
    res = align(pts, 10.0, "sidecar", AlignParams(heading_deg=0.0, refine_heading=False))
    assert res.heading_source == "cli"
    assert res.heading_deg == 0.0


def test_a_pitched_sensor_is_levelled_from_the_floor() -> None:
    pts = render(wall_with_door(), robot_at(2.0, 90.0), 0.0)
    pitch = np.radians(6.0)
    Ry = np.array(
        [
            [math.cos(pitch), 0.0, math.sin(pitch)],
            [0.0, 1.0, 0.0],
            [-math.sin(pitch), 0.0, math.cos(pitch)],
        ]
    )
    tilted = (pts.reshape(-1, 3) @ Ry.T).reshape(pts.shape).astype(np.float32)
    res = align(tilted, 0.0, "cli", AlignParams())
    assert res.tilt_deg == pytest.approx(6.0, abs=0.3)
    assert any("levelled" in n for n in res.notes)
    unlevelled = align(tilted, 0.0, "cli", AlignParams(level=False))
    assert unlevelled.tilt_deg == 0.0


def test_no_walls_means_heading_zero_with_a_note() -> None:
    floor_only = [r for r in wall_with_door(door="none") if r.axis == 2]
    pts = render(floor_only, (0.0, 0.0), 0.0)
    res = align(pts, None, None, AlignParams())
    assert res.heading_deg == 0.0
    assert any("no vertical planes" in n for n in res.notes)


def test_unorganized_clouds_are_aligned_too() -> None:
    xy = robot_at(2.0, 80.0)
    psi = heading_towards(xy)
    pts = render(wall_with_door(), xy, psi, shape=(240, 320), f=262.5).reshape(-1, 3)
    pts = pts[np.isfinite(pts).all(axis=1)]
    res = align(pts, None, None, AlignParams())
    assert res.points.shape == pts.shape
    assert res.heading_deg == pytest.approx(psi, abs=1.5)


def test_rotate_points_is_the_single_precision_product_with_fused_steps() -> None:
    rng = np.random.default_rng(3)
    pts = rng.uniform(-5, 5, size=(40, 50, 3)).astype(np.float32)
    pts[3, 4] = np.nan
    R = rot_z(33.0) @ rotation_between(np.array([0.05, -0.02, 1.0]), np.array([0.0, 0.0, 1.0]))
    got = rotate_points(pts, R)
    assert got.shape == pts.shape and got.dtype == np.float32
    assert (
        np.isnan(got[3, 4]).all()
        and np.isfinite(np.delete(got.reshape(-1, 3), 3 * 50 + 4, 0)).all()
    )
    # each coordinate is ((x r0) + y r1) + z r2 in float32, each step one rounding
    x, y, z = (pts[..., i].astype(np.float64) for i in range(3))
    R32 = R.astype(np.float32).astype(np.float64)
    for k in range(3):
        acc = (x * R32[k, 0]).astype(np.float32)
        acc = (y * R32[k, 1] + acc).astype(np.float32)
        acc = (z * R32[k, 2] + acc).astype(np.float32)
        np.testing.assert_array_equal(got[..., k], acc)
    np.testing.assert_allclose(got, pts @ R.T, rtol=0, atol=1e-5, equal_nan=True)
    quarter = rotate_points(np.array([1.0, 0.0, 0.0]), rot_z(90.0))
    np.testing.assert_allclose(quarter, [0.0, 1.0, 0.0], rtol=0, atol=1e-7)


# --------------------------------------------------------------------------------------------
# the given heading as a prior (choose_heading)


@pytest.mark.parametrize(
    ("error", "choice"),
    [(0.0, "refined"), (4.0, "refined"), (-15.0, "estimated"), (22.0, "estimated")],
)
def test_a_given_heading_is_a_prior_that_the_walls_can_overrule(error: float, choice: str) -> None:
    xy = robot_at(2.5, 70.0)
    psi = heading_towards(xy)
    pts = render(wall_with_door(), xy, psi, noise_m=0.003)
    res = align(pts, psi + error, "odometry", AlignParams())
    assert res.heading_choice == choice, res.heading_reason
    assert res.heading_deg == pytest.approx(psi, abs=0.6)
    assert res.heading_source == "odometry"  # any source is a prior; none is special
    assert res.heading_given_deg == pytest.approx(psi + error)
    assert res.heading_refinement_deg == pytest.approx(-error, abs=0.6)
    assert res.heading_reason and res.heading_reason in " ".join(res.notes)
    if choice == "estimated":
        assert "disagree with the given heading" in res.heading_reason


def test_choose_heading_keeps_a_prior_nothing_contradicts() -> None:
    from rbcdd.align import HEADING_CHOICES, choose_heading, coarse_normals

    xy = robot_at(2.5, 90.0)
    psi = heading_towards(xy)
    _, normals, weights = coarse_normals(render(wall_with_door(), xy, psi))
    choices = [
        choose_heading(psi + 3.0, normals, weights, AlignParams(refine_heading=False)),
        choose_heading(psi + 60.0, normals, weights, AlignParams()),  # past any wall's reach
        choose_heading(psi + 3.0, normals[:0], weights[:0], AlignParams()),  # no wall in view
        choose_heading(None, normals, weights, AlignParams()),
    ]
    assert [c.choice for c in choices] == ["given", "given", "given", "estimated"]
    assert choices[0].heading_deg == psi + 3.0 and choices[1].heading_deg == psi + 60.0
    assert choices[3].heading_deg == pytest.approx(psi, abs=1.0)
    assert all(c.choice in HEADING_CHOICES and c.reason for c in choices)
    # a wall 11 degrees off is past the refinement's 8 degrees, within its reach at 12
    wide = choose_heading(psi + 11.0, normals, weights, AlignParams(max_refine_deg=12.0))
    assert wide.choice == "refined" and wide.heading_deg == pytest.approx(psi, abs=0.6)
    past = choose_heading(psi + 11.0, normals, weights, AlignParams())
    assert past.choice == "estimated" and past.heading_deg == pytest.approx(psi, abs=0.6)
