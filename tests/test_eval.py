"""Tests of rbcdd.eval: metrics on hand-labelled records, scoring of one run, executors.

The metric tests build :class:`EvalRecord` objects by hand, so every expected number below is
worked out in the test itself. The scoring tests build a pipeline result by hand (real
:class:`Candidate` and :class:`Check` objects at known centres). The end-to-end tests write a
few simulated scans with sidecars and check that every executor (this process, local
processes, a Dask cluster) gives the same records, and that the protocol evaluated on the fly
gives the same records as the same scans written to files.
"""

from __future__ import annotations

import json
import os
import re
import shutil
from pathlib import Path
from types import SimpleNamespace
from typing import Any

import numpy as np
import pytest

import rbcdd.eval as ev
import rbcdd.eval.executors as executors
from rbcdd.errors import ParamError, RbcddError, ReportError, ScanError
from rbcdd.eval import (
    NEGATIVE_STATES,
    Cell,
    DecidingRule,
    EvalRecord,
    EvalReport,
    EvalTask,
    SweepEntry,
    SweepResult,
    Truth,
)
from rbcdd.io import make_scan
from rbcdd.params import Params
from rbcdd.regions import BANDS, REGIONS
from rbcdd.rules import Candidate, Check

REAL = Path(__file__).resolve().parents[1] / "assets" / "real"


# --------------------------------------------------------------------------------------------
# Hand-labelled records


def _rec(
    i: int,
    label: str,
    predicted: bool | None,
    region: str | None = None,
    band: str | None = None,
    centre_err: float | None = None,
    width_err: float | None = None,
    height_err: float | None = None,
    total_ms: float = 100.0,
    error: str | None = None,
) -> EvalRecord:
    return EvalRecord(
        task_id=i,
        name=f"scan{i:02d}",
        file=None,
        truth=Truth(label, label == "closed", region=region, band=band),
        predicted_closed=predicted,
        center_error_m=centre_err,
        width_error_m=width_err,
        height_error_m=height_err,
        decided_by=None,
        timings_ms={"load": 10.0, "align": total_ms / 2, "total": total_ms},
        error=error,
    )


@pytest.fixture
def labelled() -> EvalReport:
    """12 scans: 6 closed doors (4 found), 5 negatives (2 false alarms), 1 failed."""
    records = [
        # closed doors: cell (0-30, 1.5-2) 2 of 2, (60-120, 2.5-3) 1 of 3, one outside the table
        _rec(0, "closed", True, "0-30", "1.5-2", 0.10, 0.02, -0.04, 100.0),
        _rec(1, "closed", True, "0-30", "1.5-2", 0.20, -0.04, 0.02, 200.0),
        _rec(2, "closed", True, "60-120", "2.5-3", 0.30, 0.06, 0.00, 300.0),
        _rec(3, "closed", False, "60-120", "2.5-3", total_ms=400.0),
        _rec(4, "closed", False, "60-120", "2.5-3", total_ms=500.0),
        _rec(5, "closed", True, None, None, 0.50, None, None, 600.0),
        # negatives
        _rec(6, "open", False, total_ms=700.0),
        _rec(7, "open", True, total_ms=800.0),
        _rec(8, "wall", False, total_ms=900.0),
        _rec(9, "niche", True, total_ms=1000.0),
        _rec(10, "none", False, total_ms=1100.0),
        # a scan that could not be read: not scored, its timings not counted
        _rec(11, "closed", None, "0-30", "1.5-2", error="PCD is truncated", total_ms=5000.0),
    ]
    return EvalReport(tuple(records), source={"kind": "files", "paths": ["d/"]})


def test_counts_and_rates(labelled: EvalReport) -> None:
    c = labelled.counts()
    assert c == {"scans": 12, "scored": 11, "failed": 1, "tp": 4, "fn": 2, "fp": 2, "tn": 3}
    assert labelled.accuracy == pytest.approx(7 / 11)
    assert labelled.precision == pytest.approx(4 / 6)
    assert labelled.recall == pytest.approx(4 / 6)
    assert labelled.detection() == Cell(6, 4)
    assert labelled.false_positives() == Cell(5, 2)
    assert [r.task_id for r in labelled.wrong] == [3, 4, 7, 9]
    assert [r.task_id for r in labelled.failed] == [11]


def test_table2_cells(labelled: EvalReport) -> None:
    t = labelled.table2()
    assert set(t) == {(r, b) for r in REGIONS for b in BANDS}
    assert t[("0-30", "1.5-2")] == Cell(2, 2)  # the failed third scan is not counted
    assert t[("60-120", "2.5-3")] == Cell(3, 1)
    assert t[("60-120", "2.5-3")].rate == pytest.approx(1 / 3)
    assert t[("150-180", "3-3.5")] == Cell(0, 0)
    assert t[("150-180", "3-3.5")].rate is None
    assert sum(c.n for c in t.values()) == 5  # scan 5 has no position: only in the total


def _ci(n: int, hits: int) -> tuple[float, float]:
    ci = Cell(n, hits).interval()
    assert ci is not None
    return ci


def test_a_rates_wilson_interval_holds_it_and_widens_as_scans_get_fewer() -> None:
    assert _ci(352, 1) == pytest.approx((0.000502, 0.015915), abs=2e-6)
    assert _ci(352, 0) == pytest.approx((0.0, 0.010796), abs=2e-6)
    assert _ci(10, 10)[1] == 1.0
    assert Cell(0, 0).interval() is None
    for n, hits in ((352, 2), (100, 1), (3180, 3047), (5, 4)):
        lo, hi = _ci(n, hits)
        assert lo < hits / n < hi
    assert _ci(1056, 3)[1] - _ci(1056, 3)[0] < _ci(352, 1)[1] - _ci(352, 1)[0]


def test_false_positive_rates_by_state(labelled: EvalReport) -> None:
    fp = labelled.false_positive_rates()
    assert list(fp) == list(NEGATIVE_STATES)
    assert fp["open"] == Cell(2, 1)
    assert fp["half_open"] == Cell(0, 0) and fp["half_open"].rate is None
    assert fp["wall"] == Cell(1, 0) and fp["wall"].rate == 0.0
    assert fp["niche"] == Cell(1, 1) and fp["niche"].rate == 1.0
    assert fp["none"] == Cell(1, 0)


def test_unlabelled_negatives_get_their_own_row() -> None:
    rec = EvalRecord(0, "x", None, Truth(None, False), predicted_closed=True)
    assert EvalReport((rec,)).false_positive_rates()["unlabelled"] == Cell(1, 1)


def test_error_percentiles(labelled: EvalReport) -> None:
    ce = labelled.center_error()
    # errors 0.1, 0.2, 0.3, 0.5: median 0.25; p90 by linear interpolation 0.3 + 0.7 * 0.2
    assert ce["n"] == 4
    assert ce["median"] == pytest.approx(0.25)
    assert ce["p90"] == pytest.approx(0.44)
    se = labelled.size_error()
    assert se["width"]["n"] == 3
    assert se["width"]["median"] == pytest.approx(0.04)  # |0.02|, |-0.04|, |0.06|
    assert se["height"]["median"] == pytest.approx(0.02)  # |-0.04|, |0.02|, |0.00|


def test_timings_distribution(labelled: EvalReport) -> None:
    tm = labelled.timings()
    assert list(tm) == ["load", "align", "total"]
    assert tm["total"]["n"] == 11  # the failed scan is left out
    assert tm["total"]["median"] == pytest.approx(600.0)
    assert tm["total"]["p90"] == pytest.approx(1000.0)
    assert tm["align"]["median"] == pytest.approx(300.0)


def test_empty_report_has_no_rates() -> None:
    r = EvalReport(())
    assert r.accuracy is None and r.precision is None and r.recall is None
    assert r.center_error() == {"n": 0, "median": None, "p90": None}
    assert r.throughput is None
    json.dumps(r.to_json(), allow_nan=False)
    assert "Wrong verdicts: none" in ev.format_report(r)


def test_json_keys_and_round_trip(labelled: EvalReport) -> None:
    data = json.loads(json.dumps(labelled.to_json(), allow_nan=False))
    assert list(data) == [
        "format", "partial", "scans_planned", "source", "executor", "wall_time_s", "scans_per_s",
        "params", "counts",
        "accuracy", "precision", "recall", "detection", "table2", "detection_by_leaf_seen",
        "table2_leaf_seen", "detection_by_distance_band", "detection_by_sensor_height",
        "detection_by_heading_error", "detection_leaf_in_view", "false_positive",
        "false_positive_by_sensor_height", "false_positive_niches",
        "false_positive_rates", "center_error_m", "size_error_m", "timings_ms", "wrong",
        "failed", "records",
    ]  # fmt: skip
    assert data["format"] == "rbcdd-eval/1"
    assert len(data["table2"]) == 20
    assert data["detection_by_leaf_seen"] == [] and data["table2_leaf_seen"] is None
    assert data["table2"][0] == {"region": "0-30", "band": "1.5-2", "n": 2, "hits": 2, "rate": 1.0}
    assert data["false_positive_rates"]["open"] == {"n": 2, "hits": 1, "rate": 0.5}
    assert data["failed"] == [
        {"task_id": 11, "name": "scan11", "file": None, "error": "PCD is truncated"}
    ]
    assert [w["task_id"] for w in data["wrong"]] == [3, 4, 7, 9]
    assert data["records"][3]["outcome"] == "fn"
    again = EvalReport.from_json(data)
    assert again.to_json() == labelled.to_json()
    assert "records" not in labelled.to_json(include_records=False)


def test_detection_by_how_much_leaf_came_back() -> None:
    def closed(i: int, seen: float | None, found: bool) -> EvalRecord:
        t = Truth("closed", True, region="0-30", band="2-2.5", leaf_seen_m=seen)
        return EvalRecord(i, f"scan{i:02d}", None, t, predicted_closed=found)

    records = [
        closed(0, 0.03, False),  # 0-0.1: 0 of 2
        closed(1, 0.08, False),
        closed(2, 0.15, True),  # 0.1-0.2: 1 of 1
        closed(3, 0.2, True),  # 0.2-0.35: 2 of 3 (0.2 belongs to the bin it starts)
        closed(4, 0.3, False),
        closed(5, 0.34, True),
        closed(6, 0.85, True),  # 0.7 and more: 1 of 1
        closed(7, None, False),  # unknown: in no bin, nor in the filtered Table 2
        EvalRecord(8, "scan08", None, Truth("open", False), predicted_closed=False),
    ]
    report = EvalReport(tuple(records))
    bins = report.detection_by_leaf_seen()
    assert [(lo, hi) for lo, hi, _ in bins] == [
        (0.0, 0.1), (0.1, 0.2), (0.2, 0.35), (0.35, 0.5), (0.5, 0.7), (0.7, float("inf"))
    ]  # fmt: skip
    assert [(c.n, c.hits) for _, _, c in bins] == [(2, 0), (1, 1), (3, 2), (0, 0), (0, 0), (1, 1)]
    # Table 2 over doors with at least 0.2 m of leaf seen: scans 3 to 6
    assert report.table2(0.2)[("0-30", "2-2.5")] == Cell(4, 3)
    assert report.table2()[("0-30", "2-2.5")] == Cell(8, 4)
    data = json.loads(json.dumps(report.to_json(), allow_nan=False))
    assert data["detection_by_leaf_seen"][2] == {
        "from_m": 0.2, "to_m": 0.35, "n": 3, "hits": 2, "rate": 0.666667
    }  # fmt: skip
    assert data["detection_by_leaf_seen"][-1]["to_m"] is None
    cells = data["table2_leaf_seen"]["cells"]
    assert data["table2_leaf_seen"]["min_leaf_seen_m"] == 0.2
    assert next(c for c in cells if c["region"] == "0-30" and c["band"] == "2-2.5")["n"] == 4
    assert EvalReport.from_json(data).to_json() == report.to_json()
    text = ev.format_report(report)
    assert "0.20-0.35        3         2   66.67%" in text
    assert "0.70+            1         1  100.00%" in text
    assert "Table 2 over the closed doors with at least 0.20 m of leaf in view" in text
    assert "width of leaf" not in ev.format_report(EvalReport(tuple(records[-2:])))


def test_from_json_refuses_other_data() -> None:
    with pytest.raises(ReportError, match="not an rbcdd evaluation report"):
        EvalReport.from_json({"format": "something else"})
    with pytest.raises(ReportError, match="no records"):
        EvalReport.from_json(EvalReport(()).to_json(include_records=False))


def test_format_report_shows_the_tables(labelled: EvalReport) -> None:
    text = ev.format_report(labelled)
    assert "Angle    Distance  NOS  Detected    RBCDD" in text
    assert "60-120   1.5-2       0         0        —" in text
    assert "         2.5-3       3         1   33.33%" in text
    assert "Total                6         4   66.67%" in text
    assert "60-120            —      —  33% (3)      —" in text
    assert "open         2             1   50.00%" in text
    assert "Accuracy  63.64%  (7 of 11)" in text
    assert "median 0.250 m, 90th percentile 0.440 m (n=4)" in text
    assert "Wrong verdicts (4)\n  scan03  [closed, 60-120 deg, 2.5-3 m]  fn\n" in text
    assert "  scan07  [open, position unknown]  fp" in text
    assert "Failed scans (1)\n  scan11: PCD is truncated" in text
    assert "files in d/" in text


def test_plot_heatmap_writes_an_image(labelled: EvalReport, tmp_path: Path) -> None:
    out = ev.plot_heatmap(labelled, tmp_path / "map.png")
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    ev.plot_heatmap(EvalReport(()), tmp_path / "empty.svg")  # no scans at all still draws
    assert (tmp_path / "empty.svg").stat().st_size > 1000


# --------------------------------------------------------------------------------------------
# Ground truth from sidecars


def test_truth_from_sidecar_derives_cells() -> None:
    t = ev.truth_from_sidecar(
        {"label": "closed", "distance_m": 2.5, "angle_deg": 30.0, "door_center_sensor": [1, 2, 3]}
    )
    assert (t.closed, t.region, t.band) == (True, "30-60", "2.5-3")
    assert t.door_center_sensor == (1.0, 2.0, 3.0)
    t = ev.truth_from_sidecar({"closed_door": False, "region": "0-30", "band": "3-3.5"})
    assert (t.label, t.closed, t.region, t.band) == (None, False, "0-30", "3-3.5")
    t = ev.truth_from_sidecar({"label": "wall", "distance_m": 4.2, "angle_deg": 181.0})
    assert (t.closed, t.region, t.band) == (False, None, None)  # outside the table


@pytest.mark.parametrize(
    ("side", "message"),
    [
        ({}, "no ground truth: no sidecar"),
        ({"heading_deg": 3.0}, "no ground truth: the sidecar has neither"),
        ({"label": 3}, "label must be a string"),
        ({"closed_door": "yes"}, "closed_door must be true or false"),
        ({"label": "wall", "closed_door": True}, "contradicts"),
        ({"label": "closed", "door_center_sensor": [1, 2]}, "door_center_sensor"),
        ({"label": "closed", "door_width_m": "wide"}, "door_width_m must be a finite number"),
        ({"label": "closed", "region": "0-45"}, "region must be one of"),
        ({"label": "closed", "band": "9-10"}, "band must be one of"),
    ],
)
def test_truth_from_sidecar_refuses(side: dict[str, Any], message: str) -> None:
    with pytest.raises(ScanError, match=message):
        ev.truth_from_sidecar(side)


# --------------------------------------------------------------------------------------------
# Scoring one run (a pipeline result built by hand)


def _check(rule: int, name: str, passed: bool, detail: str = "") -> Check:
    return Check(rule, name, 1.0, 0.5, passed, 0.5 if passed else -0.5, "m", detail)


def _cand(pid: int, centre: tuple[float, float, float], fail: str | None) -> Candidate:
    names = [(1, "parallel"), (2, "between_walls"), (3, "recess"), (4, "width"), (4, "height")]
    checks = tuple(_check(r, n, n != fail, f"{n} detail") for r, n in names)
    return Candidate(pid, checks, 1, 2, (0.9, 0.9), (2.0, 2.0), 0.92, 1.97, np.array(centre))


def _result(cands: list[Candidate], frame: str = "body") -> Any:
    doors = tuple(c for c in cands if c.is_door)
    scan = make_scan(np.random.default_rng(0).uniform(1, 3, (200, 3)), frame=frame)
    decision = SimpleNamespace(
        closed_door=bool(doors), doors=doors, candidates=tuple(cands), reason="because"
    )
    align = SimpleNamespace(R_aligned_sensor=np.eye(3), heading_deg=5.0, heading_source="cli")
    return SimpleNamespace(
        scan=scan,
        decision=decision,
        align=align,
        planes=SimpleNamespace(planes=(1, 2, 3)),
        timings_ms={"align": 1.0, "total": 2.0},
    )


def test_missed_door_is_blamed_on_the_candidate_nearest_the_door() -> None:
    far = _cand(7, (3.0, 2.0, 0.0), "between_walls")
    near = _cand(4, (2.0, 0.1, 0.0), "width")
    truth = Truth("closed", True, door_center_sensor=(2.0, 0.0, 0.0))
    rec = ev.record_from_result(_result([far, near]), truth, task_id=3, name="n", load_ms=5.0)
    assert rec.outcome == "fn"
    assert rec.decided_by == DecidingRule(
        "missed", 4, 4, "width", "width detail", pytest.approx(0.1)
    )
    assert rec.center_error_m is None and rec.predicted_center_sensor is None
    assert rec.timings_ms == {"load": 5.0, "align": 1.0, "total": 2.0}
    assert "missed: rule 4 (width) of plane 4, 0.10 m from the door" in rec.decided_by.describe()


def test_missed_door_without_a_known_centre_blames_the_best_candidate() -> None:
    best = _cand(7, (3.0, 2.0, 0.0), "recess")
    rec = ev.record_from_result(
        _result([best, _cand(4, (2, 0, 0), "width")]), Truth("closed", True)
    )
    assert rec.decided_by == DecidingRule("missed", 7, 3, "recess", "recess detail", None)


def test_missed_door_with_no_candidate() -> None:
    rec = ev.record_from_result(_result([]), Truth("closed", True, door_center_sensor=(1, 0, 0)))
    assert rec.decided_by is not None
    assert (rec.decided_by.plane_id, rec.decided_by.check) == (None, "no candidate")
    assert rec.decided_by.describe() == "missed: no candidate (because)"


def test_false_alarm_names_the_plane_that_passed() -> None:
    rec = ev.record_from_result(_result([_cand(9, (2.0, 0.5, 0.0), None)]), Truth("wall", False))
    assert rec.outcome == "fp"
    assert rec.decided_by is not None
    assert (rec.decided_by.kind, rec.decided_by.plane_id, rec.decided_by.rule) == (
        "false_alarm",
        9,
        None,
    )
    assert rec.decided_by.describe().startswith(
        "false alarm: plane 9 passed all rules: 0.92 m x 1.97 m"
    )


def test_true_positive_errors_in_the_scans_own_frame() -> None:
    # body (2, 0.5, 0) is optical (-0.5, 0, 2); the sidecar's centre is in the optical frame
    truth = Truth(
        "closed", True, door_center_sensor=(-0.5, 0.3, 2.4), door_width_m=0.9, door_height_m=2.0
    )
    rec = ev.record_from_result(_result([_cand(9, (2.0, 0.5, 0.0), None)], "optical"), truth)
    assert rec.outcome == "tp" and rec.decided_by is None
    assert rec.predicted_center_sensor == pytest.approx((-0.5, 0.0, 2.0))
    assert rec.center_error_m == pytest.approx(0.5)
    assert rec.width_error_m == pytest.approx(0.02)
    assert rec.height_error_m == pytest.approx(-0.03)
    assert rec.heading_source == "cli" and rec.n_planes == 3


def test_true_negative_has_no_blame() -> None:
    rec = ev.record_from_result(_result([_cand(1, (2, 0, 0), "width")]), Truth("open", False))
    assert rec.outcome == "tn" and rec.correct and rec.decided_by is None


# --------------------------------------------------------------------------------------------
# Sweeps: grid specs and ranking


def test_parse_grid() -> None:
    grid = ev.parse_grid(
        [
            "segment.smoothness_deg=2,3.5",
            "normals.k_neighbors=20,30",
            " segment.merge_coplanar = true,false",
            "extents.method=aabb,obb",
            "align.heading_deg=none,10",
        ]
    )
    assert grid == {
        "segment.smoothness_deg": (2.0, 3.5),
        "normals.k_neighbors": (20, 30),
        "segment.merge_coplanar": (True, False),
        "extents.method": ("aabb", "obb"),
        "align.heading_deg": (None, 10.0),
    }
    combos = ev.grid_combinations({"rules.width_tol_m": (0.1, 0.2), "rules.height_tol_m": (0.3,)})
    assert [a for a, _ in combos] == [
        {"rules.width_tol_m": 0.1, "rules.height_tol_m": 0.3},
        {"rules.width_tol_m": 0.2, "rules.height_tol_m": 0.3},
    ]
    assert combos[1][1].rules.width_tol_m == 0.2 and combos[1][1].rules.height_tol_m == 0.3


@pytest.mark.parametrize(
    ("specs", "message"),
    [
        ([], "at least one grid axis"),
        (["rules.width_tol_m"], "must look like section.field=v1,v2"),
        (["=1,2"], "must look like"),
        (["nosuch.field=1"], "unknown parameter 'nosuch.field'"),
        (["rules=1"], "unknown parameter 'rules'"),
        (["rules.nosuch=1"], "unknown parameter 'rules.nosuch'"),
        (["rules.width_tol_m="], "rules.width_tol_m has no values"),
        (["rules.width_tol_m=0.1,,0.2"], "rules.width_tol_m: empty value"),
        (["rules.width_tol_m=abc"], "rules.width_tol_m must be a number; got 'abc'"),
        (["rules.width_tol_m=nan"], "rules.width_tol_m must be a finite number"),
        (["rules.width_tol_m=5"], "rules.width_tol_m must be in"),
        (["rules.width_tol_m=0.1,0.1"], "repeats a value"),
        (["normals.k_neighbors=2.5"], "normals.k_neighbors must be a whole number"),
        (["segment.merge_coplanar=maybe"], "segment.merge_coplanar must be true or false"),
        (["extents.method=circle"], "extents.method must be one of"),
        (["rules.width_tol_m=0.1", "rules.width_tol_m=0.2"], "given twice"),
    ],
)
def test_parse_grid_refuses(specs: list[str], message: str) -> None:
    with pytest.raises(ParamError, match=message):
        ev.parse_grid(specs)


def test_inconsistent_combination_is_refused_by_name() -> None:
    grid = {"rules.door_width_m": (0.5, 1.0), "rules.width_tol_m": (0.6,)}
    with pytest.raises(
        ParamError,
        match=re.escape("grid combination rules.door_width_m=0.5, rules.width_tol_m=0.6"),
    ):
        ev.grid_combinations(grid)


def _report_with(accuracy_hits: int, recall_hits: int, fps: int) -> EvalReport:
    """10 closed (``recall_hits`` found) and 10 negatives (``fps`` false alarms)."""
    recs = [_rec(i, "closed", i < recall_hits) for i in range(10)]
    recs += [_rec(10 + i, "wall", i < fps) for i in range(10)]
    return EvalReport(tuple(recs))


def test_sweep_ranks_by_accuracy_then_recall_then_false_alarms() -> None:
    entries = (
        SweepEntry({"x": 0}, _report_with(0, 6, 2)),  # accuracy 14/20, recall 0.6
        SweepEntry({"x": 1}, _report_with(0, 8, 0)),  # 18/20
        SweepEntry({"x": 2}, _report_with(0, 9, 3)),  # 16/20, recall 0.9
        SweepEntry({"x": 3}, _report_with(0, 7, 1)),  # 16/20, recall 0.7
        SweepEntry({"x": 4}, _report_with(0, 8, 0)),  # 18/20, tie with x=1: grid order
    )
    result = SweepResult({"x": (0, 1, 2, 3, 4)}, entries)
    assert [e.assignment["x"] for e in result.ranked()] == [1, 4, 2, 3, 0]
    data = json.loads(json.dumps(result.to_json(), allow_nan=False))
    assert [r["rank"] for r in data["ranking"]] == [1, 2, 3, 4, 5]
    assert data["ranking"][0]["params"] == {"x": 1}
    assert data["ranking"][0]["accuracy"] == 0.9
    assert "records" not in data["ranking"][0]["report"]
    text = ev.format_sweep(result)
    assert text.splitlines()[2].split()[:3] == ["1", "1", "90.00%"]


# --------------------------------------------------------------------------------------------
# Subsets


def test_spread_subset() -> None:
    assert ev.spread_subset(10, None) == list(range(10))
    assert ev.spread_subset(10, 20) == list(range(10))
    assert ev.spread_subset(10, 3) == [0, 4, 9]  # round(4.5) is 4: banker's rounding
    assert ev.spread_subset(10, 1) == [0]
    with pytest.raises(ParamError, match="limit must be a positive whole number"):
        ev.spread_subset(10, 0)


def test_protocol_subset_mixes_states() -> None:
    samples = ev.protocol_subset(("closed", "wall", "niche"), seed=3, limit=4)
    assert [s.label for s in samples] == ["closed", "closed", "wall", "niche"]
    again = ev.protocol_subset(("closed", "wall", "niche"), seed=3, limit=4)
    assert [s.name for s in samples] == [s.name for s in again]
    with pytest.raises(ParamError, match="at least one"):
        ev.protocol_subset((), limit=2)
    with pytest.raises(ParamError, match="limit must be a positive"):
        ev.protocol_subset(("closed",), limit=0)
    with pytest.raises(ParamError, match="state must be one of"):
        ev.protocol_subset(("ajar",), limit=1)


def test_scan_files(tmp_path: Path) -> None:
    (tmp_path / "b.pcd").write_text("x")
    (tmp_path / "a.npz").write_text("x")
    (tmp_path / "a.json").write_text("{}")
    (tmp_path / "empty").mkdir()
    assert ev.scan_files([tmp_path]) == [tmp_path / "a.npz", tmp_path / "b.pcd"]
    assert ev.scan_files([tmp_path / "b.pcd"]) == [tmp_path / "b.pcd"]
    with pytest.raises(ScanError, match="no scan files"):
        ev.scan_files([tmp_path, tmp_path / "empty"])
    with pytest.raises(ScanError, match="no such file or folder"):
        ev.scan_files([tmp_path / "nothing.pcd"])


def test_task_needs_exactly_one_source() -> None:
    with pytest.raises(ValueError, match="exactly one"):
        EvalTask(0)
    assert EvalTask(0, path="/x/office1.pcd").name == "office1"


def test_run_tasks_refuses_bad_arguments() -> None:
    tasks = [EvalTask(0, path="a.pcd"), EvalTask(0, path="b.pcd")]
    with pytest.raises(ParamError, match="workers must be"):
        ev.run_tasks(tasks[:1], [Params()], workers=0)
    with pytest.raises(ParamError, match="at least one parameter set"):
        ev.run_tasks(tasks[:1], [])
    with pytest.raises(ParamError, match="unique"):
        ev.run_tasks(tasks, [Params()])


# --------------------------------------------------------------------------------------------
# End to end on scans in files, on every executor


@pytest.fixture(scope="module")
def dataset(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, list[Any]]:
    """Five simulated scans (one per state) with sidecars, a corrupt file and an unlabelled scan."""
    from rbcdd import synth

    root = tmp_path_factory.mktemp("dataset")
    samples = ev.protocol_subset(synth.STATES, seed=7, limit=5)
    synth.write_protocol(root, samples, fmt="npz")
    (root / "zz_corrupt.pcd").write_bytes(b"# .PCD v0.7\nVERSION 0.7\nFIELDS x y z\n")
    shutil.copy(REAL / "capture0001.pcd", root / "zz_unlabelled.pcd")
    (root / "zz_unlabelled.json").write_text('{"frame": "optical"}')
    return root, samples


def _files(root: Path) -> list[Path]:
    return sorted(p for p in root.iterdir() if p.suffix in (".npz", ".pcd"))


def _verdicts(report: EvalReport) -> list[dict[str, Any]]:
    """Records without timings (the only thing allowed to differ between executors)."""
    out = []
    for r in report.records:
        d = r.to_json()
        del d["timings_ms"]
        out.append(d)
    return out


@pytest.fixture(scope="module")
def serial_report(dataset: tuple[Path, list[Any]]) -> EvalReport:
    return ev.evaluate(ev.file_tasks(_files(dataset[0])), Params())


def test_folder_evaluation_end_to_end(
    dataset: tuple[Path, list[Any]], serial_report: EvalReport
) -> None:
    report = serial_report
    assert len(report.records) == 7
    assert [r.task_id for r in report.records] == list(range(7))
    by_name = {r.name: r for r in report.records}
    assert "no ground truth" in str(by_name["zz_unlabelled"].error)
    assert by_name["zz_corrupt"].error and by_name["zz_corrupt"].outcome == "failed"
    assert report.counts()["failed"] == 2 and report.counts()["scored"] == 5
    labels = sorted(r.truth.label for r in report.scored if r.truth)
    assert labels == sorted(["closed", "open", "half_open", "wall", "niche"])
    for r in report.scored:
        assert r.outcome in ("tp", "fn", "fp", "tn")
        assert set(r.timings_ms) >= {"load", "align", "rules", "total"}
        assert r.truth is not None and r.truth.region in REGIONS and r.truth.band in BANDS
        assert (r.decided_by is None) == r.correct
        if r.outcome == "tp":
            assert r.center_error_m is not None and r.center_error_m < 0.5
    assert report.executor == {"kind": "serial", "workers": 1, "address": None}
    assert report.throughput is not None and report.throughput > 0
    json.dumps(report.to_json(), allow_nan=False)


def test_real_captures_in_the_optical_frame(tmp_path: Path) -> None:
    for name, label in [("office1", "closed"), ("capture0005", "none"), ("five_people", "none")]:
        shutil.copy(REAL / f"{name}.pcd", tmp_path)
        (tmp_path / f"{name}.json").write_text(json.dumps({"frame": "optical", "label": label}))
    report = ev.evaluate(ev.file_tasks(_files(tmp_path)))
    assert report.counts()["failed"] == 0
    assert report.false_positive_rates()["none"].n == 2
    assert report.detection().n == 1
    assert report.table2()[("60-120", "2-2.5")].n == 0  # no position given: total only


def test_processes_give_the_same_records(
    dataset: tuple[Path, list[Any]], serial_report: EvalReport
) -> None:
    seen: list[tuple[int, int]] = []
    report = ev.evaluate(
        ev.file_tasks(_files(dataset[0])),
        Params(),
        workers=2,
        chunk_size=2,
        progress=lambda done, total: seen.append((done, total)),
    )
    assert _verdicts(report) == _verdicts(serial_report)
    assert report.executor == {"kind": "processes", "workers": 2, "address": None}
    assert seen[-1] == (7, 7) and [d for d, _ in seen] == sorted(d for d, _ in seen)


def test_dask_cluster_gives_the_same_records(
    dataset: tuple[Path, list[Any]], serial_report: EvalReport
) -> None:
    distributed = pytest.importorskip("distributed")
    with (
        distributed.LocalCluster(
            n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None
        ) as cluster,
    ):
        seen: list[int] = []
        report = ev.evaluate(
            ev.file_tasks(_files(dataset[0])),
            Params(),
            dask_address=cluster.scheduler_address,
            chunk_size=1,
            progress=lambda done, total: seen.append(done),
        )
        bad = [EvalTask(0, sample=_CannotBeUnpickled())]  # type: ignore[arg-type]
        with pytest.raises(RbcddError, match="a Dask worker failed: ") as exc:
            ev.evaluate(bad, dask_address=cluster.scheduler_address)
        assert "\n" not in str(exc.value) and "installed on the workers" in str(exc.value)
    assert _verdicts(report) == _verdicts(serial_report)
    assert report.executor["kind"] == "dask"
    assert seen[-1] == 7


class _KillsTheWorker:
    """Unpickling this in a worker process ends that process at once."""

    def __reduce__(self) -> tuple[Any, ...]:
        return (os._exit, (3,))


class _CannotBeUnpickled:
    """Unpickling this raises, as a worker without a module rbcdd needs would."""

    def __reduce__(self) -> tuple[Any, ...]:
        return (int, ("not a number",))


def test_a_dead_worker_process_is_a_clear_error() -> None:
    tasks = [EvalTask(i, sample=_KillsTheWorker()) for i in range(2)]  # type: ignore[arg-type]
    with pytest.raises(RbcddError, match="a worker process died"):
        ev.evaluate(tasks, workers=2)


def test_dask_unreachable_is_a_clear_error(monkeypatch: pytest.MonkeyPatch) -> None:
    pytest.importorskip("distributed")
    monkeypatch.setattr(executors, "DASK_CONNECT_TIMEOUT_S", 0.5)
    with pytest.raises(
        RbcddError, match=re.escape("cannot connect to the Dask scheduler at tcp://127.0.0.1:9")
    ):
        ev.evaluate([EvalTask(0, path="x.pcd")], dask_address="tcp://127.0.0.1:9")


def test_dask_missing_is_a_clear_error(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setitem(__import__("sys").modules, "distributed", None)
    with pytest.raises(RbcddError, match=r"pip install 'dask\[distributed\]'"):
        ev.evaluate([EvalTask(0, path="x.pcd")], dask_address="tcp://127.0.0.1:8786")


def test_protocol_on_the_fly_equals_the_written_files(
    dataset: tuple[Path, list[Any]], serial_report: EvalReport
) -> None:
    _, samples = dataset
    report = ev.evaluate(ev.sample_tasks(samples))
    on_the_fly = {d["name"]: d for d in _verdicts(report)}
    from_files = {d["name"]: d for d in _verdicts(serial_report) if d["outcome"] != "failed"}
    assert set(on_the_fly) == set(from_files) == {s.name for s in samples}
    for name, d in on_the_fly.items():
        f = dict(from_files[name])
        assert f.pop("file").endswith(f"{name}.npz") and d.pop("file") is None
        f.pop("task_id"), d.pop("task_id")
        assert d == f


def test_sweep_equals_separate_evaluations(
    dataset: tuple[Path, list[Any]], serial_report: EvalReport
) -> None:
    tasks = ev.file_tasks(_files(dataset[0])[:5])
    grid = {"rules.width_tol_m": (0.05, 0.2), "rules.min_door_points": (150, 100000)}
    result = ev.sweep(tasks, grid)
    assert len(result.entries) == 4
    accs = [e.report.accuracy for e in result.ranked()]
    assert accs == sorted(accs, reverse=True)
    # the stage cache shared by the combinations changes nothing
    tight = result.entries[0]
    assert tight.assignment == {"rules.width_tol_m": 0.05, "rules.min_door_points": 150}
    params = Params().replace("rules.width_tol_m", 0.05)
    assert _verdicts(tight.report) == _verdicts(ev.evaluate(tasks, params))
    no_candidates = [e for e in result.entries if e.assignment["rules.min_door_points"] == 100000]
    for entry in no_candidates:
        assert entry.report.counts()["tp"] + entry.report.counts()["fp"] == 0
        for r in entry.report.wrong:
            assert r.decided_by is not None and r.decided_by.check == "no candidate"
    default = result.entries[2]
    assert default.assignment == {"rules.width_tol_m": 0.2, "rules.min_door_points": 150}
    assert _verdicts(default.report) == _verdicts(serial_report)[:5]


def test_stage_failure_is_a_failed_record(monkeypatch: pytest.MonkeyPatch) -> None:
    import rbcdd.pipeline

    def broken(*args: Any) -> Any:
        raise FloatingPointError("boom")

    monkeypatch.setattr(rbcdd.pipeline, "_run_stage", broken)
    task = EvalTask(0, path=str(REAL / "capture0005.pcd"))
    monkeypatch.setattr(
        executors,
        "_load",
        lambda t: make_scan(
            np.random.default_rng(0).uniform(1, 3, (200, 3)), sidecar={"label": "none"}
        ),
    )
    [rec] = ev.run_task(task, [Params()])
    assert rec.outcome == "failed"
    assert rec.error == "stage 'align' failed: FloatingPointError: boom"
    assert rec.truth is not None and rec.truth.label == "none" and "load" in rec.timings_ms


def test_simulator_failure_is_a_failed_record(monkeypatch: pytest.MonkeyPatch) -> None:
    def broken(task: EvalTask) -> Any:
        raise RuntimeError("no such mesh")

    monkeypatch.setattr(executors, "_load", broken)
    recs = ev.run_task(EvalTask(4, path="x.pcd"), [Params(), Params()])
    assert [r.error for r in recs] == ["RuntimeError: no such mesh"] * 2
    assert recs[0].task_id == 4 and recs[0].name == "x"


def test_the_report_header_says_what_was_evaluated() -> None:
    source = {
        "kind": "protocol",
        "seed": 0,
        "states": ["closed", "wall"],
        "heading_error_deg": 3.0,
        "noise": "kinect",
        "limit": None,
        "per_negative": 352,
    }
    assert ev.describe_source(source) == (
        "protocol seed 0, closed,wall, 352 per negative state, kinect noise, heading error ±3°"
    )
    assert ev.describe_source({**source, "per_negative": None, "limit": 40}) == (
        "protocol seed 0, closed,wall, kinect noise, heading error ±3°, limit 40"
    )
    assert ev.describe_source({"kind": "files", "paths": ["a", "b"], "limit": None}) == (
        "files in a, b"
    )
    # a normal draw of the heading error, or no heading at all, replaces the uniform one
    sd = {**source, "field": {"heading_error_sd_deg": 8.0}}
    assert ev.describe_source(sd) == (
        "protocol seed 0, closed,wall, 352 per negative state, kinect noise, heading error s.d. 8°"
    )
    none = {**source, "field": {"report_heading": False}}
    assert ev.describe_source(none).endswith("kinect noise, no heading given")


def test_field_tables_count_by_band_height_error_and_leaf_in_view() -> None:
    def closed(
        i: int, d: float, h: float, err: float | None, seen: tuple[float, float], found: bool
    ) -> EvalRecord:
        t = Truth(
            "closed", True, distance_m=d, sensor_height_m=h, heading_error_deg=err,
            leaf_seen_m=seen[0], leaf_seen_height_m=seen[1],
        )  # fmt: skip
        return EvalRecord(i, f"c{i}", None, t, predicted_closed=found)

    def niche(i: int, h: float, width: float, shelves: int, alarm: bool) -> EvalRecord:
        t = Truth("niche", False, sensor_height_m=h, niche_width_m=width, niche_shelves=shelves)
        return EvalRecord(i, f"n{i}", None, t, predicted_closed=alarm)

    records = [
        closed(0, 1.8, 0.4, 1.0, (0.8, 1.9), True),
        closed(1, 3.7, 0.4, -9.0, (0.8, 1.1), False),  # too little height in view
        closed(2, 4.6, 1.5, None, (0.7, 1.5), True),  # no heading reported
        closed(3, 4.9, 1.5, 13.0, (0.5, 1.9), False),  # too little width in view
        niche(4, 0.4, 0.9, 2, True),
        niche(5, 1.0, 0.4, 0, False),
        EvalRecord(6, "w", None, Truth("wall", False, sensor_height_m=1.4), predicted_closed=False),
    ]
    report = EvalReport(tuple(records))
    bands = report.detection_by_distance_band()
    assert (bands["1.5-2"], bands["3.5-4"], bands["4.5-5"]) == (Cell(1, 1), Cell(1, 0), Cell(2, 1))
    heights = report.detection_by_sensor_height()
    assert heights["0.3-0.6"] == Cell(2, 1) and heights["1.3-1.6"] == Cell(2, 1)
    errors = report.detection_by_heading_error()
    assert errors["0-2"] == Cell(1, 1) and errors["8-12"] == Cell(1, 0)
    assert sum(c.n for c in errors.values()) == 3
    assert report.detection_leaf_in_view() == Cell(2, 2)
    in_view = report.detection_by_distance_band((0.6, 1.2))
    assert (in_view["1.5-2"], in_view["3.5-4"], in_view["4.5-5"]) == (
        Cell(1, 1),
        Cell(0, 0),
        Cell(1, 1),
    )
    by_height = report.false_positive_by_sensor_height()
    assert by_height["niche"]["0.3-0.6"] == Cell(1, 1) and by_height["wall"]["1.3-1.6"] == Cell(
        1, 0
    )
    assert report.false_positive_niches() == {
        "niche, narrow": Cell(1, 0),
        "shelf recess, door-wide": Cell(1, 1),
    }
    data = json.loads(json.dumps(report.to_json(), allow_nan=False))
    assert data["detection_leaf_in_view"] == {
        "min_width_m": 0.6, "min_height_m": 1.2, "n": 2, "hits": 2, "rate": 1.0
    }  # fmt: skip
    assert data["detection_by_distance_band"][4] == {
        "band": "3.5-4",
        "n": 1,
        "hits": 0,
        "rate": 0.0,
    }
    assert data["false_positive_niches"][1]["kind"] == "shelf recess, door-wide"
    assert EvalReport.from_json(data).to_json() == report.to_json()
    text = ev.format_report(report)
    for line in (
        "Closed-door detection by distance band (m)",
        "4.5-5    2         1   50.00%",
        "Closed-door detection by distance band (m), 0.6 x 1.2 m of leaf seen",
        "4.5-5    1         1  100.00%",
        "Closed-door detection by sensor height (m)",
        "Closed-door detection by reported heading error (|deg|)",
        "Closed doors with at least 0.6 m x 1.2 m of leaf in view: 2 of 2 detected (100.00%)",
        "False alarms on niches by kind and width",
    ):
        assert line in text, line
    # the protocol's own scans do not reach beyond 3.5 m: no far table
    assert "by distance band" not in ev.format_report(EvalReport(tuple(records[:1])))
