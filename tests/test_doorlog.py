"""The detector over a drive: door tracks against the simulator's truth, and the heading
carried by odometry against the heading estimated frame by frame."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from rbcdd.doorlog import DoorRun, fixed_frame, run_doors
from rbcdd.io.logs import FrameQuery, LogError, open_log
from rbcdd.params import Params


@pytest.fixture(scope="module")
def drive(door_drive_bag: Path) -> Path:
    return door_drive_bag


@pytest.fixture(scope="module")
def runs(drive: Path) -> dict[bool, DoorRun]:
    out = {}
    for carry in (True, False):
        log = open_log(drive)
        out[carry] = run_doors(log, FrameQuery(), Params(), carry_heading=carry)
        log.close()
    return out


def _truth(drive: Path) -> dict:
    return json.loads(drive.with_suffix(".json").read_text())


def _wall_error(a: float, b: float) -> float:
    return abs((a - b + 45.0) % 90.0 - 45.0)


def test_each_closed_door_is_one_closed_track_at_its_place(drive: Path, runs: dict) -> None:
    truth = _truth(drive)
    doc = runs[True].door_map.to_json()
    assert doc["frame_id"] == "map"  # the log has map: it is preferred to odom
    closed = [t for t in doc["doors"] if t["state"] == "closed"]
    doors = [d for d in truth["doors"] if d["state"] == "closed"]
    assert len(closed) == len(doors) == 2
    for d in doors:
        near = min(
            closed, key=lambda t: np.linalg.norm(np.subtract(t["position_m"], d["center_map_m"]))
        )
        assert np.linalg.norm(np.subtract(near["position_m"], d["center_map_m"])) < 0.05
        assert np.allclose(near["normal"], [-1.0, 0.0, 0.0], atol=0.02)
        assert near["frames_in_view"] >= near["frames_closed"] >= 5
    half_open = next(d for d in truth["doors"] if d["state"] == "half_open")
    y0, y1 = half_open["module_y_range_m"]
    assert not [t for t in closed if y0 <= t["position_m"][1] < y1]


def test_the_carried_heading_is_never_worse_than_none_on_a_drifting_drive(
    drive: Path, runs: dict
) -> None:
    """Odometry drifts 5° over the drive; the walls' orientation carried through it still
    gives each frame a heading no worse than its own estimate, and verdicts no worse."""
    truth = {f["stamp_ns"]: f for f in _truth(drive)["frames"]}
    carried = {r.frame.stamp_ns: r.report for r in runs[True].results}
    alone = {r.frame.stamp_ns: r.report for r in runs[False].results}
    assert carried.keys() == alone.keys() == truth.keys()
    sources = {r["heading_source"] for r in carried.values()}
    assert "odometry" in sources  # the prior was given, once frames agreed on the walls
    for stamp, f in truth.items():
        with_prior = _wall_error(carried[stamp]["heading_deg"], f["heading_deg"])
        without = _wall_error(alone[stamp]["heading_deg"], f["heading_deg"])
        assert with_prior <= max(without, 1.0) + 0.25, stamp
    found = sum(r["closed_door"] for r in carried.values())
    assert found >= sum(r["closed_door"] for r in alone.values())


def test_a_fixed_frame_the_log_lacks_is_refused_with_those_it_has(drive: Path) -> None:
    log = open_log(drive)
    assert fixed_frame(log, None) == "map"
    assert fixed_frame(log, "odom") == "odom"
    with pytest.raises(LogError, match=r"no frame 'world' \(they have: .*map.*odom"):
        fixed_frame(log, "world")
    log.close()


def test_a_cut_drive_gives_the_tracks_of_the_frames_before_the_damage(
    drive: Path, tmp_path: Path
) -> None:
    cut = tmp_path / "cut.bag"
    data = drive.read_bytes()
    cut.write_bytes(data[: int(len(data) * 0.6)])
    log = open_log(cut)
    run = run_doors(log, FrameQuery(), Params(), fixed="odom")
    log.close()
    assert run.damage is not None and "damaged" in str(run.damage)
    assert 0 < len(run.results) < 26
    assert run.door_map.to_json()["frame_id"] == "odom"
    assert run.door_map.tracks  # the first closed door was passed before the cut


def test_two_workers_give_the_same_tracks(drive: Path, runs: dict) -> None:
    log = open_log(drive)
    two = run_doors(log, FrameQuery(), Params(), workers=2)
    log.close()
    assert two.door_map.to_json() == runs[True].door_map.to_json()
