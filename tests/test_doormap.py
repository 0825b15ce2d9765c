"""Door tracks: association, edges fused over frames, frames in view, the carried heading."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from rbcdd.doormap import (
    COARSE,
    Detection,
    DoorMap,
    FrameView,
    HeadingPrior,
    TrackParams,
    confirmed,
    detections,
    frame_view,
)
from rbcdd.errors import ParamError
from rbcdd.params import load_params_and_tracks, parse_params_toml

WALL_NORMAL = np.array([-1.0, 0.0, 0.0])  # the wall x = 0 seen from x < 0


def door(frame: int, y: float, *, x: float = 0.1, width: float = 0.9, **kw: object) -> Detection:
    """A detection of a door centred at (x, y, 1.0) in the wall x = 0."""
    args: dict[str, object] = {
        "height_m": 2.0,
        "clipped_left": False,
        "clipped_right": False,
        "share": 1.0,
        "normal": WALL_NORMAL,
    }
    args.update(kw)
    return Detection(
        frame=frame,
        stamp_ns=frame * 100_000_000,
        centre=np.array([x, y, 1.0]),
        width_m=width,
        **args,  # type: ignore[arg-type]
    )


def view_from(
    index: int, x: float, y: float, yaw_deg: float, nearest: float = math.nan
) -> FrameView:
    """A camera at (x, y, 1) looking along ``yaw_deg``, 60° wide and 45° high, with its
    nearest returns everywhere at ``nearest`` metres (NaN: none)."""
    T = np.eye(4)
    c, s = math.cos(math.radians(yaw_deg)), math.sin(math.radians(yaw_deg))
    T[:3, :3] = [[c, -s, 0], [s, c, 0], [0, 0, 1]]
    T[:3, 3] = (x, y, 1.0)
    half_w, half_h = math.radians(30), math.radians(22.5)
    return FrameView(
        index,
        index * 100_000_000,
        T,
        (-half_w, half_w),
        (-half_h, half_h),
        np.full(COARSE, nearest),
    )


def test_two_passes_of_the_same_door_give_one_track() -> None:
    m = DoorMap("map")
    rng = np.random.default_rng(0)
    for f in range(10):  # the first pass
        m.add(None, [door(f, 3.0 + rng.normal(0, 0.02))])
    for _ in range(10, 30):  # elsewhere
        m.add(None, [])
    for f in range(30, 40):  # back again, from the other side
        m.add(None, [door(f, 3.0 + rng.normal(0, 0.02), x=0.1 + rng.normal(0, 0.01))])
    tracks = m.finish()
    assert len(tracks) == 1
    assert tracks[0].frames_closed == 20
    assert tracks[0].position[1] == pytest.approx(3.0, abs=0.02)


def test_two_doors_a_metre_apart_give_two_tracks() -> None:
    m = DoorMap("map")
    for f in range(12):
        m.add(None, [door(f, 3.0), door(f, 4.0)])
    tracks = m.finish()
    assert len(tracks) == 2
    assert sorted(round(float(t.position[1]), 3) for t in tracks) == [3.0, 4.0]
    assert all(t.frames_closed == 12 for t in tracks)


def test_a_door_in_a_parallel_wall_or_turned_away_is_another_track() -> None:
    m = DoorMap("map")
    m.add(None, [door(0, 3.0)])
    m.add(None, [door(1, 3.0, x=0.6)])  # 0.5 m deeper: across the wall beyond across_m
    m.add(None, [door(2, 3.0, normal=np.array([0.0, -1.0, 0.0]))])  # a perpendicular wall
    assert len(m.finish()) == 3


def test_one_frame_never_gives_one_track_two_of_its_doors() -> None:
    m = DoorMap("map", TrackParams(along_m=2.0))
    m.add(None, [door(0, 3.0)])
    m.add(None, [door(1, 3.0), door(1, 3.3)])
    assert [t.frames_closed for t in m.finish()] == [2, 1]


def test_the_hit_ratio_counts_the_frames_in_view_that_missed_the_door() -> None:
    m = DoorMap("map")
    for f in range(10):  # ten frames looking at the door at (0.1, 3) from (-2, 3)
        m.add(view_from(f, -2.0, 3.0, 0.0), [door(f, 3.0)] if f < 7 else [])
    m.add(view_from(10, -2.0, 3.0, 180.0), [])  # looking away: not in view
    m.add(view_from(11, -2.0, 3.0, 0.0, nearest=0.5), [])  # a person in front: hidden
    m.add(view_from(12, -8.0, 3.0, 0.0), [])  # beyond max_range_m
    (track,) = m.finish()
    assert (track.frames_closed, track.frames_in_view) == (7, 10)
    assert track.hit_ratio == pytest.approx(0.7)
    assert track.closed
    doc = track.to_json("map")
    assert (doc["frames_closed"], doc["frames_in_view"], doc["state"]) == (7, 10, "closed")


def test_a_door_seen_shut_in_fewer_than_half_its_frames_in_view_is_not_closed() -> None:
    m = DoorMap("map")
    for f in range(10):
        m.add(view_from(f, -2.0, 3.0, 0.0), [door(f, 3.0)] if f < 4 else [])
    (track,) = m.finish()
    assert track.to_json("map")["state"] == "not_closed"


def test_edges_are_fused_from_the_frames_that_saw_each() -> None:
    """The near edge hidden behind its jamb in the first frames, the far one in the last: the
    width comes from the edges seen, not from each frame's guess."""
    m = DoorMap("map")
    true_left, true_right = 3.41, 2.59  # a 0.82 m door centred at y = 3.0
    for f in range(5):  # right edge hidden: each frame places it a standard 0.9 m away
        m.add(None, [door(f, true_left - 0.45, width=0.9, clipped_right=True)])
    for f in range(5, 10):  # left edge hidden
        m.add(None, [door(f, true_right + 0.45, width=0.9, clipped_left=True)])
    (track,) = m.finish()
    assert track.measured
    assert track.width()[0] == pytest.approx(0.82, abs=1e-6)
    assert track.position[1] == pytest.approx(3.0, abs=1e-6)


def test_the_json_keys_of_a_track() -> None:
    m = DoorMap("odom")
    for f in range(3):
        m.add(None, [door(f, 3.0, share=0.5 + 0.2 * (f == 1))])
    doc = m.to_json()
    assert set(doc) == {"frame_id", "doors"}
    (t,) = doc["doors"]
    assert set(t) == {
        "id", "frame_id", "position_m", "normal", "width_m", "width_spread_m", "height_m",
        "height_spread_m", "state", "frames_closed", "frames_in_view", "first_stamp_ns",
        "last_stamp_ns", "best_frame",
    }  # fmt: skip
    assert t["frame_id"] == "odom" and t["best_frame"] == 1
    assert (t["first_stamp_ns"], t["last_stamp_ns"]) == (0, 200_000_000)
    assert np.linalg.norm(t["normal"]) == pytest.approx(1.0) and t["normal"][2] == 0.0


def test_detections_are_moved_into_the_fixed_frame_facing_their_camera() -> None:
    T = np.eye(4)
    T[:3, :3] = [[0, -1, 0], [1, 0, 0], [0, 0, 1]]  # yaw 90°
    T[:3, 3] = (1.0, 2.0, 0.0)
    report = {
        "frame": 4,
        "stamp_ns": 7,
        "doors": [
            {
                "center_sensor": [2.0, 0.0, 1.0],
                "normal_sensor": [1.0, 0.0, 0.0],  # away from the camera: turned round
                "width_m": 0.9,
                "height_m": 2.0,
                "clipped": {"left": True, "right": False, "top": False, "bottom": False},
                "width_interval_m": [0.45, None],
            }
        ],
    }
    (d,) = detections(report, T)
    assert np.allclose(d.centre, [1.0, 4.0, 1.0])
    assert np.allclose(d.normal, [0.0, -1.0, 0.0])
    assert (d.frame, d.stamp_ns, d.clipped_left, d.clipped_right) == (4, 7, True, False)
    assert d.share == pytest.approx(0.5)
    assert np.allclose(d.left, [-1.0, 0.0, 0.0])  # the camera looks along +y: its left is -x


def test_a_frame_view_from_points_covers_what_it_saw_and_not_behind_an_occluder() -> None:
    # a wall 3 m ahead, 2 m wide, with a box 1 m ahead covering its left half
    ys, zs = np.meshgrid(np.linspace(-1, 1, 80), np.linspace(-0.75, 0.75, 60))
    depth = np.where(ys > 0, 1.0, 3.0)
    pts = np.stack([depth, ys * depth / 3.0, zs * depth / 3.0], axis=-1)
    v = frame_view(0, 0, np.eye(4), pts.astype(np.float32))
    assert v is not None
    params = TrackParams()
    assert v.covers(np.array([3.0, -0.5, 0.0]), params)
    assert not v.covers(np.array([3.0, 0.5, 0.0]), params)  # behind the box
    assert not v.covers(np.array([3.0, -3.0, 0.0]), params)  # outside the view
    assert not v.covers(np.array([-3.0, 0.0, 0.0]), params)  # behind the camera
    assert frame_view(0, 0, np.eye(4), np.full((10, 10, 3), np.nan, np.float32)) is None


def test_the_heading_prior_waits_for_agreement_and_ignores_one_misled_frame() -> None:
    prior = HeadingPrior()
    assert prior.prior(30.0) is None
    prior.observe(12.0, 30.0)  # walls at -18° in the odometry frame
    prior.observe(12.2, 30.0)
    assert prior.prior(30.0) is None  # two are not yet agreement
    prior.observe(-30.0, 30.0)  # a frame misled by a half-open leaf
    prior.observe(11.9, 30.0)
    walls = prior.orientation()
    assert walls is not None and walls == pytest.approx(-18.0, abs=0.2)
    # the robot turns by 50°: the heading turns with it, reduced to the walls' ±45°
    assert prior.prior(80.0) == pytest.approx(-18.0 + 80.0 - 90.0, abs=0.2)


def test_the_heading_prior_follows_drift_and_wraps_at_45_degrees() -> None:
    prior = HeadingPrior()
    for k in range(40):  # the walls seen at 44.5° ... drifting past 45° to -44.5°
        prior.observe(44.5 + 0.05 * k, 0.0)
    walls = prior.orientation()
    assert walls is not None
    assert abs((walls - (44.5 + 0.05 * 32) + 45) % 90 - 45) < 0.5


def test_a_heading_is_confirmed_only_on_a_wall_of_the_scan() -> None:
    assert confirmed(
        {
            "heading_source": "estimated",
            "notes": ["heading estimated from the dominant wall: 3.00°"],
        }
    )
    assert not confirmed(
        {
            "heading_source": "estimated",
            "notes": ["heading estimated as 0°: no vertical planes in view"],
        }
    )
    assert confirmed({"heading_source": "odometry", "heading_refinement_deg": 0.4})
    assert not confirmed({"heading_source": "odometry", "heading_refinement_deg": 0.0})
    # the detector's own word on it, when its report has one
    assert confirmed({"heading_choice": "refined", "heading_source": "odometry"})
    assert confirmed({"heading_choice": "estimated", "heading_source": "odometry"})
    assert not confirmed({"heading_choice": "given", "heading_refinement_deg": 0.0})
    assert not confirmed(
        {
            "heading_choice": "estimated",
            "heading_reason": "no heading given and no vertical planes in view: 0°",
        }
    )


def test_door_params_come_from_the_tracks_table_of_the_parameter_file(tmp_path: Path) -> None:
    f = tmp_path / "p.toml"
    f.write_text("[rules]\ndoor_width_m = 0.8\n[tracks]\nalong_m = 0.5\n")
    params, tracks = load_params_and_tracks(f)
    assert params.rules.door_width_m == 0.8 and tracks.along_m == 0.5
    f.write_text("[tracks]\nalong = 0.5\n")
    with pytest.raises(ParamError, match=r"unknown parameter tracks\.along; known: across_m"):
        load_params_and_tracks(f)
    f.write_text("[tracks]\nangle_deg = 400\n")
    with pytest.raises(ParamError, match=r"tracks\.angle_deg"):
        load_params_and_tracks(f)
    assert load_params_and_tracks(None)[1] == TrackParams()
    # the pipeline reads the same file, its [tracks] checked and left to the tracker
    assert parse_params_toml("[tracks]\nalong_m = 0.5\n") == load_params_and_tracks(None)[0]
    with pytest.raises(ParamError, match=r"tracks\.along_m"):
        parse_params_toml("[tracks]\nalong_m = -1\n")
