"""``rbcdd doors LOG`` end to end, through ``rbcdd.cli.main`` as users call it."""

from __future__ import annotations

import json
from pathlib import Path

from test_cli_detect import run

TRACK_KEYS = {
    "id", "frame_id", "position_m", "normal", "width_m", "width_spread_m", "height_m",
    "height_spread_m", "state", "frames_closed", "frames_in_view", "first_stamp_ns",
    "last_stamp_ns", "best_frame",
}  # fmt: skip


def test_doors_json_is_one_object_of_tracks_in_the_fixed_frame(door_drive_bag: Path) -> None:
    code, out, err = run(["doors", "--json", str(door_drive_bag), "--frame-id", "odom"])
    assert code == 0, err
    (line,) = out.splitlines()
    doc = json.loads(line)
    assert set(doc) == {"frame_id", "doors"} and doc["frame_id"] == "odom"
    assert [t["id"] for t in doc["doors"]] == list(range(len(doc["doors"])))
    for t in doc["doors"]:
        assert set(t) == TRACK_KEYS and t["frame_id"] == "odom"
        assert t["state"] in {"closed", "not_closed"}
        assert 0 <= t["best_frame"] < 26 and t["first_stamp_ns"] <= t["last_stamp_ns"]
    assert sum(t["state"] == "closed" for t in doc["doors"]) == 2


def test_doors_prints_a_table_without_json(door_drive_bag: Path) -> None:
    code, out, err = run(["doors", str(door_drive_bag), "--every", "2"])
    assert code == 0, err
    lines = out.splitlines()
    assert lines[0] == f"{door_drive_bag}: 13 frames"
    assert lines[1].endswith("door tracks in map") and "shut/in view" in lines[2]
    assert sum(" closed " in line for line in lines[3:]) == 2


def test_a_fixed_frame_the_log_lacks_is_status_2_with_the_frames_it_has(
    door_drive_bag: Path,
) -> None:
    code, out, err = run(["doors", str(door_drive_bag), "--frame-id", "world"])
    assert code == 2 and out == ""
    assert "no frame 'world'" in err and "map" in err and "odom" in err


def test_a_bad_tracks_table_is_refused_before_any_frame(
    door_drive_bag: Path, tmp_path: Path
) -> None:
    bad = tmp_path / "p.toml"
    bad.write_text("[tracks]\nalong_m = -1\n")
    code, out, err = run(["doors", str(door_drive_bag), "--params", str(bad)])
    assert code == 2 and out == "" and "tracks.along_m" in err
