"""Scoring drives: door tracks and frame verdicts against the simulator's truth."""

from __future__ import annotations

import json
from pathlib import Path
from types import SimpleNamespace
from typing import Any

import pytest
from test_cli_detect import run

from rbcdd.eval.drives import door_outcomes, find_drives, frame_counts, summarize

TRUTH: dict[str, Any] = {
    "path_length_m": 20.0,
    "doors": [
        {"index": 0, "state": "closed", "center_map_m": [0.1, 1.5, 1.0], "module_y_range_m": [0, 3],
         "width_m": 0.9},
        {"index": 1, "state": "half_open", "center_map_m": [0.1, 4.5, 1.0],
         "module_y_range_m": [3, 6], "width_m": 0.9},
        {"index": 2, "state": "closed", "center_map_m": [0.1, 7.5, 1.0], "module_y_range_m": [6, 9],
         "width_m": 0.8},
    ],
    "frames": [
        {"stamp_ns": 0, "heading_deg": 10.0, "leaf_seen_m": {"0": 0.9}},  # positive
        {"stamp_ns": 1, "heading_deg": 10.0, "leaf_seen_m": {"0": 0.2}},  # a sliver: neither
        {"stamp_ns": 2, "heading_deg": 10.0, "leaf_seen_m": {"1": 0.5}},  # negative
        {"stamp_ns": 3, "heading_deg": 10.0, "leaf_seen_m": {}},  # negative
        {"stamp_ns": 4, "heading_deg": 10.0, "leaf_seen_m": {"2": 0.4}},  # positive (0.4/0.8)
    ],
}  # fmt: skip


def result(stamp: int, closed: bool | None, heading: float = 10.0) -> SimpleNamespace:
    report = None if closed is None else {"closed_door": closed, "heading_deg": heading}
    return SimpleNamespace(frame=SimpleNamespace(stamp_ns=stamp), report=report)


def track(y: float, state: str = "closed", x: float = 0.1, width: float = 0.9) -> dict[str, Any]:
    return {"position_m": [x, y, 1.0], "state": state, "width_m": width}


def test_frame_counts_score_positives_negatives_and_leave_slivers_out() -> None:
    results = [result(0, True), result(1, True), result(2, True), result(3, False, 98.0),
               result(4, None)]  # fmt: skip
    c = frame_counts(TRUTH, results)
    assert (c.positives, c.detected, c.negatives, c.false_alarms, c.failed) == (1, 1, 2, 1, 1)
    assert c.heading_errors_deg == (
        0.0,
        0.0,
        0.0,
        2.0,
    )  # walls repeat every 90°: 98° is 2° from 10°


def test_door_outcomes_find_false_duplicate_and_stray_closed_tracks() -> None:
    tracks = [
        track(1.52),  # door 0, 2 cm off
        track(1.9, width=0.8),  # a second closed track on door 0: false
        track(4.4),  # the half-open door called closed: false
        track(7.5, state="not_closed"),  # door 2 tracked but not called closed
        track(12.0),  # beyond every module: stray
        track(1.5, x=1.5),  # 1.4 m behind the wall face: not door 0's
    ]
    out = door_outcomes(TRUTH, tracks)
    m = {e["index"]: e for e in out["modules"]}
    assert (m[0]["tracks"], m[0]["closed_tracks"]) == (2, 2)
    assert m[0]["centre_error_m"] == pytest.approx(0.02)
    assert (m[2]["tracks"], m[2]["closed_tracks"]) == (1, 0)
    assert m[1]["closed_tracks"] == 1
    assert out["stray_closed_tracks"] == 2
    assert out["false_closed_tracks"] == 1 + 1 + 2


def test_summarize_counts_only_doors_in_view_often_enough() -> None:
    frames = [
        {"stamp_ns": i, "heading_deg": 0.0, "leaf_seen_m": {"0": 0.9, "2": 0.1}} for i in range(6)
    ]
    truth = {**TRUTH, "frames": frames}  # door 2 barely seen: not required
    drive = {
        "path_length_m": 20.0,
        "doors": door_outcomes(truth, [track(1.5)]),
        "frames": {mode: frame_counts(truth, []).to_json() for mode in ("carried", "estimated")},
    }
    s = summarize([drive])
    assert (s["closed_doors_in_view"], s["closed_doors_tracked_closed"]) == (1, 1)
    assert s["closed_door_rate"] == 1.0 and s["false_closed_per_100m"] == 0.0
    assert s["not_doors_called_closed"] == {"half_open": {"modules": 1, "called_closed": 0}}


def test_eval_on_a_folder_of_drives_reports_door_and_frame_levels(
    door_drive_bag: Path, tmp_path: Path
) -> None:
    folder = door_drive_bag.parent
    assert find_drives([folder]) == [door_drive_bag]
    out_json = tmp_path / "drives.json"
    code, out, err = run(["eval", str(folder), "--out", str(out_json)])
    assert code == 0, err
    assert "Door level" in out and "Frame level" in out
    assert "tracked and called closed: 2/2 (100.00%)" in out
    report = json.loads(out_json.read_text())
    assert report["kind"] == "drives" and len(report["drives"]) == 1
    s = report["summary"]
    assert s["centre_error_median_m"] < 0.05 and s["false_closed_tracks"] == 0
    carried, estimated = s["frames"]["carried"], s["frames"]["estimated"]
    assert carried["positives"] == estimated["positives"] > 0
    assert carried["detected"] >= estimated["detected"]
    assert carried["false_alarms"] <= estimated["false_alarms"]
