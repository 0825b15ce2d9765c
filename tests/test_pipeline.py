"""Tests of rbcdd.pipeline: the stage cache, cancellation, stage errors, JSON and invariances."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from scenes import heading_towards, render, robot_at, wall_with_door

from rbcdd import pipeline
from rbcdd.errors import StageError
from rbcdd.io import make_scan
from rbcdd.params import Params
from rbcdd.pipeline import STAGES, Cancelled, Pipeline, detect, to_json


@pytest.fixture(scope="module")
def door_scan():  # type: ignore[no-untyped-def]
    pts = render(wall_with_door(), robot_at(2.5, 90.0), 0.0, noise_m=0.003)
    return make_scan(pts, heading_deg=0.0, heading_source="cli")


def test_a_rerun_recomputes_from_the_first_changed_stage(door_scan) -> None:  # type: ignore[no-untyped-def]
    pipe = Pipeline(door_scan)
    first = pipe.run(Params())
    assert first.recomputed == STAGES
    assert set(first.timings_ms) == {*STAGES, "total"}
    assert first.timings_ms["total"] == pytest.approx(sum(first.timings_ms[s] for s in STAGES))
    again = pipe.run(Params())
    assert again.recomputed == ()
    rules = pipe.run(Params().replace("rules.width_tol_m", 0.1))
    assert rules.recomputed == ("rules",)
    assert rules.planes is first.planes
    seg = pipe.run(Params().replace("segment.smoothness_deg", 4.0))
    assert seg.recomputed == ("segment", "planes", "extents", "rules")
    assert seg.normals is first.normals


def test_cancelled_runs_stop_between_stages(door_scan) -> None:  # type: ignore[no-untyped-def]
    calls = []

    def cancelled() -> bool:
        calls.append(1)
        return len(calls) > 2

    pipe = Pipeline(door_scan)
    with pytest.raises(Cancelled):
        pipe.run(Params(), cancelled=cancelled)
    done = pipe.run(Params())
    assert done.recomputed == STAGES[2:], "the stages computed before the cancel are kept"


def test_a_failing_stage_is_named(door_scan, monkeypatch: pytest.MonkeyPatch) -> None:  # type: ignore[no-untyped-def]
    def boom(*_: object) -> None:
        raise FloatingPointError("injected")

    monkeypatch.setattr(pipeline, "fit_planes", boom)
    with pytest.raises(StageError) as info:
        Pipeline(door_scan).run(Params())
    assert info.value.stage == "planes"
    assert "injected" in str(info.value)


def test_json_follows_the_contract(door_scan) -> None:  # type: ignore[no-untyped-def]
    report = to_json(detect(door_scan), "door.pcd")
    text = json.dumps(report, allow_nan=False)  # strict JSON: no NaN or Infinity
    back = json.loads(text)
    assert back["file"] == "door.pcd"
    assert back["closed_door"] is True
    assert back["heading_source"] == "cli"
    assert back["heading_choice"] in ("given", "refined", "estimated")
    assert isinstance(back["heading_reason"], str) and back["heading_reason"]
    door = back["doors"][0]
    assert set(door) >= {"center_sensor", "width_m", "height_m", "clipped"}
    assert set(door["clipped"]) == {"left", "right", "top", "bottom"}
    np.testing.assert_allclose(door["center_sensor"], [2.6, 0.0, 0.0], atol=0.05)
    assert {"total", *STAGES} <= set(back["timings_ms"])
    assert all({"plane_id", "is_door", "checks"} <= set(c) for c in back["rules"])


def test_center_is_reported_in_the_optical_frame_for_optical_input() -> None:
    pts = render(wall_with_door(), robot_at(2.5, 90.0), 0.0)
    optical = np.stack([-pts[..., 1], -pts[..., 2], pts[..., 0]], axis=-1)
    report = to_json(
        detect(make_scan(optical, frame="optical", heading_deg=0.0, heading_source="cli"))
    )
    np.testing.assert_allclose(report["doors"][0]["center_sensor"], [0.0, 0.0, 2.6], atol=0.05)


@settings(max_examples=6, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.floats(45.0, 135.0), st.floats(2.0, 3.3))
def test_the_verdict_does_not_depend_on_the_heading(angle: float, distance: float) -> None:
    xy = robot_at(distance, angle)
    psi = heading_towards(xy)
    pts = render(wall_with_door(), xy, psi, noise_m=0.003)
    res = detect(make_scan(pts, heading_deg=psi, heading_source="cli"))
    assert res.decision.closed_door
    c = res.decision.doors[0].center_aligned - np.array([-xy[0], -xy[1], 0.0])
    # in the wall's frame the door is where it is, whatever the heading it was seen with
    assert math.hypot(c[1], c[0] - 0.1) < 0.08


@settings(max_examples=3, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.integers(0, 2**31 - 1))
def test_point_order_does_not_matter(seed: int) -> None:
    pts = render(
        wall_with_door(),
        robot_at(2.5, 80.0),
        heading_towards(robot_at(2.5, 80.0)),
        shape=(160, 213),
        f=175.0,
    ).reshape(-1, 3)
    pts = pts[np.isfinite(pts).all(axis=1)]
    psi = heading_towards(robot_at(2.5, 80.0))
    # kept unorganized (the kNN path), which a camera's cloud is not by default
    base = detect(make_scan(pts, heading_deg=psi, heading_source="cli", organize=False))
    shuffled = detect(
        make_scan(
            pts[np.random.default_rng(seed).permutation(len(pts))],
            heading_deg=psi,
            heading_source="cli",
            organize=False,
        )
    )
    assert base.decision.closed_door and shuffled.decision.closed_door
    np.testing.assert_allclose(
        base.decision.doors[0].center_aligned, shuffled.decision.doors[0].center_aligned, atol=0.03
    )
