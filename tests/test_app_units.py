"""Unit tests of the debugger app without a browser: the worker's latest-wins behaviour, the
parameter-to-control mapping, the panels' markdown, the layers' arrays, the evaluation report
reader, and the app's state machine driven in-process."""

from __future__ import annotations

import dataclasses
import json
import random
import threading
import time
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import viser

from app import panels
from app.failures import report_files, resolve_file, wrong_title
from app.layers import (
    CLOUD_DEPS,
    DEFAULT_VISIBLE,
    LAYERS,
    SceneLayers,
    box_edges,
    palette,
    plane_surfaces,
    rotation_wxyz,
)
from app.main import AppHandle, main, resolve_source, serve
from app.markup import md_text
from app.sources import ASSETS_DIR, bundled_scans, default_scan, unique_labels
from app.worker import Worker
from rbcdd.errors import ReportError, ScanError, StageError
from rbcdd.eval import DecidingRule, EvalRecord, EvalReport, Truth, heatmap_figure, read_report
from rbcdd.io import load_scan
from rbcdd.params import STAGE_PARAMS, Params, field_specs, parse_params_toml
from rbcdd.pipeline import Cancelled, Pipeline, PipelineResult
from rbcdd.rules import Check

OFFICE = ASSETS_DIR / "real" / "office1.pcd"
NO_DOOR = ASSETS_DIR / "real" / "capture0001.pcd"


# --------------------------------------------------------------------------------------------
# fixtures


@pytest.fixture(scope="module")
def office_pipeline() -> Pipeline:
    return Pipeline(load_scan(OFFICE))


@pytest.fixture(scope="module")
def office_result(office_pipeline: Pipeline) -> PipelineResult:
    return office_pipeline.run(Params())


@pytest.fixture(scope="module")
def viser_server() -> Any:
    server = viser.ViserServer(host="127.0.0.1", port=0, verbose=False)
    yield server
    server.stop()


@pytest.fixture(scope="module")
def running_app() -> Any:
    handle = serve(None, port=0, block=False)
    assert handle.app.wait_idle(60)
    yield handle
    handle.stop()


def _drain(handle: AppHandle) -> None:
    assert handle.app.wait_idle(60), "worker did not finish"


# --------------------------------------------------------------------------------------------
# worker: latest wins


class _Recorder:
    """compute/apply pair that records what ran and checks that only the newest is applied."""

    def __init__(self, worker_ref: list[Worker[int, int]], stage_s: float = 0.004, stages: int = 5):
        self.worker_ref = worker_ref
        self.stage_s = stage_s
        self.stages = stages
        self.started: list[int] = []
        self.applied: list[tuple[int, int]] = []
        self.stale_applies = 0
        self.lock = threading.Lock()

    def compute(self, request: int, cancelled: Any) -> int:
        with self.lock:
            self.started.append(request)
        for _ in range(self.stages):  # like the pipeline: poll between stages
            if cancelled():
                raise Cancelled("test")
            time.sleep(self.stage_s)
        return request * 10

    def apply(self, result: int, generation: int) -> None:
        worker = self.worker_ref[0]
        with self.lock:
            if not worker.is_current(generation):
                self.stale_applies += 1
            self.applied.append((result, generation))


def test_worker_burst_applies_only_the_last_request() -> None:
    ref: list[Worker[int, int]] = []
    rec = _Recorder(ref)
    worker: Worker[int, int] = Worker(rec.compute, rec.apply, lambda *a: None)
    ref.append(worker)
    rng = random.Random(0)
    try:
        for i in range(1, 61):
            worker.submit(i)
            time.sleep(rng.uniform(0.0, 0.006))  # a slider dragged: changes faster than runs
        assert worker.wait_idle(10)
    finally:
        worker.stop()
    results = [r for r, _ in rec.applied]
    assert results[-1] == 600, "the last request must be the one shown"
    assert rec.stale_applies == 0, "a superseded result was applied"
    gens = [g for _, g in rec.applied]
    assert gens == sorted(gens), "results applied out of order"
    assert len(rec.applied) < 60, "every request was applied: nothing was superseded"
    stats = worker.stats
    assert stats.submitted == 60
    assert stats.applied == len(rec.applied)
    assert stats.superseded >= 60 - len(rec.applied) - stats.failed
    assert not worker.alive


def test_worker_cancels_the_running_compute_for_a_newer_request() -> None:
    entered = threading.Event()
    release = threading.Event()
    applied: list[int] = []

    def compute(request: str, cancelled: Any) -> str:
        if request == "slow":
            entered.set()
            while not cancelled():
                time.sleep(0.001)
            release.set()
            raise Cancelled("slow")
        return request

    worker: Worker[str, str] = Worker(compute, lambda r, g: applied.append(g), lambda *a: None)
    try:
        worker.submit("slow")
        assert entered.wait(5)
        g2 = worker.submit("fast")
        assert release.wait(5), "the running compute was not told to stop"
        assert worker.wait_idle(5)
    finally:
        worker.stop()
    assert applied == [g2]
    assert worker.stats.superseded >= 1


def test_worker_reports_errors_of_the_newest_request_only() -> None:
    errors: list[tuple[str, int]] = []
    gate = threading.Event()

    def compute(request: str, cancelled: Any) -> str:
        if request == "old-bad":
            gate.wait(5)
            raise StageError("segment", "old failure")
        if request == "bad":
            raise StageError("planes", "boom")
        return request

    worker: Worker[str, str] = Worker(
        compute, lambda r, g: None, lambda exc, req, g: errors.append((req, g))
    )
    try:
        worker.submit("old-bad")
        time.sleep(0.05)
        worker.submit("good")  # supersedes old-bad while it runs
        gate.set()
        assert worker.wait_idle(5)
        g = worker.submit("bad")
        assert worker.wait_idle(5)
    finally:
        worker.stop()
    assert errors == [("bad", g)]


def test_worker_stop_joins_and_refuses_new_requests() -> None:
    worker: Worker[int, int] = Worker(lambda r, c: r, lambda r, g: None, lambda *a: None)
    worker.stop()
    assert not worker.alive
    with pytest.raises(RuntimeError, match="stopped"):
        worker.submit(1)


def test_worker_wait_superseded_returns_when_a_newer_request_arrives() -> None:
    worker: Worker[int, int] = Worker(lambda r, c: r, lambda r, g: None, lambda *a: None)
    try:
        gen = worker.submit(1)
        assert worker.wait_idle(5)
        assert not worker.wait_superseded(gen, 0.05), "nothing newer was requested"
        got: list[bool] = []
        waiter = threading.Thread(target=lambda: got.append(worker.wait_superseded(gen, 600)))
        waiter.start()
        worker.submit(2)
        waiter.join(60)  # a guard against a hang, far below the wait's own timeout
        assert got == [True], "the wait did not end with the newer request"
        assert worker.wait_idle(5)
    finally:
        worker.stop()
    assert worker.wait_superseded(gen, 10.0), "a stopped worker does not keep anyone waiting"


def test_worker_with_the_real_pipeline_shows_the_last_params(office_pipeline: Pipeline) -> None:
    shown: list[PipelineResult] = []
    ref: list[Worker[Params, PipelineResult]] = []

    def apply(result: PipelineResult, generation: int) -> None:
        assert ref[0].is_current(generation)
        shown.append(result)

    worker: Worker[Params, PipelineResult] = Worker(
        lambda p, cancelled: office_pipeline.run(p, cancelled=cancelled), apply, lambda *a: None
    )
    ref.append(worker)
    values = [round(0.05 + 0.01 * i, 2) for i in range(15)] + [0.02]
    try:
        for i, v in enumerate(values):
            # alternate a segmentation and a decision threshold, as two people would
            p = Params().replace("rules.width_tol_m", v)
            if i % 2:
                p = p.replace("segment.smoothness_deg", 3.0 + 0.1 * i)
            worker.submit(p)
        assert worker.wait_idle(60)
    finally:
        worker.stop()
    assert shown, "nothing was applied"
    assert shown[-1].params.rules.width_tol_m == 0.02
    assert len(shown) < len(values)


# --------------------------------------------------------------------------------------------
# parameters -> controls


def test_control_specs_cover_every_field_of_every_section() -> None:
    specs = panels.control_specs()
    by_name = {s.dotted: s for s in specs}
    expected = [f"{sec}.{f.name}" for sec in STAGE_PARAMS for f in field_specs(sec)]
    assert [s.dotted for s in specs] == expected, "one control per field, in pipeline order"
    for section in STAGE_PARAMS:
        for f in field_specs(section):
            spec = by_name[f"{section}.{f.name}"]
            meta = f.metadata
            if "choices" in meta:
                assert spec.kind == "dropdown" and spec.choices == tuple(meta["choices"])
            elif "range" not in meta:
                assert spec.kind == "checkbox"
            elif meta.get("optional"):
                assert spec.kind == "optional"
            else:
                assert spec.kind in ("slider", "number")
                assert spec.lo == meta["range"][0] and spec.hi == meta["range"][1]
                assert spec.step is not None and spec.step > 0
                assert spec.lo <= f.default <= spec.hi
            assert meta.get("doc", "") in spec.hint
            # a control shows the default and reads it back unchanged
            assert panels.coerce(spec, panels.gui_value(spec, f.default)) == f.default


def test_a_new_field_gets_a_control(monkeypatch: pytest.MonkeyPatch) -> None:
    @dataclasses.dataclass(frozen=True)
    class Extra:
        gain_m: float = dataclasses.field(
            default=0.5,
            metadata={"range": (0.0, 1.0), "unit": "m", "doc": "a new threshold", "step": 0.05},
        )
        big: int = dataclasses.field(
            default=10, metadata={"range": (0, 10**6), "unit": "", "doc": "wide", "step": 1}
        )

    monkeypatch.setitem(STAGE_PARAMS, "extra", Extra)  # type: ignore[arg-type]
    specs = {s.dotted: s for s in panels.control_specs(["extra"])}
    assert specs["extra.gain_m"].kind == "slider"
    assert specs["extra.big"].kind == "number" and specs["extra.big"].is_int


def test_coerce_rounds_float_noise_and_parses_optional_text() -> None:
    specs = {s.dotted: s for s in panels.control_specs()}
    assert panels.coerce(specs["rules.width_tol_m"], 0.30000000000000004) == 0.3
    assert panels.coerce(specs["normals.k_neighbors"], 30.0) == 30
    heading = specs["align.heading_deg"]
    assert panels.coerce(heading, "  ") is None
    assert panels.coerce(heading, "12.5") == 12.5
    with pytest.raises(panels.ParamError, match=r"align\.heading_deg"):
        panels.coerce(heading, "north")
    assert panels.gui_value(heading, None) == ""


def test_param_controls_in_a_gui(viser_server: Any) -> None:
    changes: list[tuple[str, Any]] = []
    errors: list[str] = []
    controls = panels.ParamControls(
        viser_server.gui,
        Params(),
        lambda d, v: changes.append((d, v)),
        lambda s, m: errors.append(m),
    )
    expected = {f"{sec}.{f.name}" for sec in STAGE_PARAMS for f in field_specs(sec)}
    assert set(controls.handles) == expected
    assert set(controls.folders) == set(STAGE_PARAMS)
    controls.show(Params())
    assert changes == [], "showing the current values must not count as a change"
    panels.set_value(controls.handles["rules.width_tol_m"], 0.05)
    panels.set_value(controls.handles["extents.method"], "aabb")
    panels.set_value(controls.handles["align.heading_deg"], "oops")
    assert changes == [("rules.width_tol_m", 0.05), ("extents.method", "aabb")]
    assert errors and "align.heading_deg" in errors[0]
    p = Params().replace("segment.smoothness_deg", 7.5)
    controls.show(p)
    assert controls.handles["segment.smoothness_deg"].value == 7.5


# --------------------------------------------------------------------------------------------
# panels' markdown


def test_slider_keys_script_is_queued_for_every_browser(viser_server: Any) -> None:
    from viser._messages import RunJavascriptMessage

    assert panels.keep_slider_keys_off_camera(viser_server)
    buffer = viser_server._websock_server.get_message_buffer()
    sources = [
        m.source for m in buffer.message_from_id.values() if isinstance(m, RunJavascriptMessage)
    ]
    assert panels.SLIDER_KEYS_JS in sources, "the script is not kept for later connections"
    assert "__rbcddSliderKeys" in panels.SLIDER_KEYS_JS, "a replay must not add a second listener"


def test_verdict_markdown_has_a_rule_table_per_candidate(office_result: PipelineResult) -> None:
    d = office_result.decision
    md = panels.verdict_markdown(office_result)
    assert md_text(d.reason) in md
    shown = d.candidates[: panels.MAX_CANDIDATE_TABLES]
    assert md.count("| rule | value | threshold | result | margin |") == len(shown)
    for c in shown:
        assert f"**Plane {c.plane_id}**" in md
        for check in c.checks:
            assert f"| {check.rule} {check.name} |" in md
    head = panels.headline_markdown(office_result, "office1.pcd", "run 1")
    assert f"Verdict: {panels.verdict_word(office_result)}" in head and "run 1" in head
    timings = panels.timings_markdown(office_result)
    for stage in ("align", "normals", "segment", "planes", "extents", "rules"):
        assert f"| {stage} |" in timings
    # the scan panel says how the heading was chosen, and why
    a = office_result.align
    scan = panels.scan_markdown(office_result, "office1.pcd")
    assert f"({a.heading_source}, {a.heading_choice}): {md_text(a.heading_reason)}" in scan


def test_plane_details_name_every_fact(office_result: PipelineResult) -> None:
    plane = office_result.planes.planes[0]
    md = panels.plane_details_markdown(office_result, plane.id)
    assert f"Plane {plane.id}: {office_result.decision.roles[plane.id]}" in md
    assert f"{plane.n_points} points" in md and "offset" in md and "clipped sides" in md
    cand = office_result.decision.candidates[0]
    md = panels.plane_details_markdown(office_result, cand.plane_id)
    assert "| rule | value | threshold | result | margin | detail |" in md
    assert "not in this result" in panels.plane_details_markdown(office_result, 10_000)
    choices = panels.plane_choices(office_result)
    assert len(choices) == len(office_result.planes.planes)
    assert {panels.plane_from_choice(c) for c in choices} == {
        p.id for p in office_result.planes.planes
    }


def test_threshold_sense_is_read_off_the_margin() -> None:
    below = Check(1, "parallel", 2.0, 10.0, True, 8.0, "deg")
    above = Check(2, "between_walls", 0.3, 0.1, True, 0.2, "m")
    band = Check(4, "width", 0.9, (0.7, 1.1), True, 0.2, "m")
    missing = Check(3, "recess", None, (0.02, 0.35), False, -float("inf"), "m")
    assert panels.fmt_threshold(below) == "≤ 10 deg"
    assert panels.fmt_threshold(above) == "≥ 0.1 m"
    assert panels.fmt_threshold(band) == "0.7–1.1 m"
    assert (
        panels.fmt_num(missing.value) == "–" and panels.fmt_num(missing.margin, signed=True) == "-∞"
    )


# --------------------------------------------------------------------------------------------
# layers


def test_plane_surfaces_follow_the_grid_labels() -> None:
    pts = np.zeros((3, 4, 3), np.float32)
    pts[..., 0], pts[..., 1] = np.meshgrid(np.arange(4), np.arange(3))
    labels = np.array([[0, 0, 1, 1], [0, 0, 1, 1], [0, 0, -1, 1]])
    pts[2, 3] = np.nan  # an invalid point breaks the triangles that use it
    surfaces = plane_surfaces(pts, labels, 2)
    v0, f0 = surfaces[0]
    assert len(f0) == 4 and len(v0) == 6  # two full cells
    v1, f1 = surfaces[1]
    assert len(f1) == 2 and len(v1) == 4  # the top cell only: below it a corner is missing
    assert f0.dtype == np.uint32 and v0.dtype == np.float32


def test_box_geometry(office_result: PipelineResult) -> None:
    ext = office_result.extents.extents
    edges = box_edges(ext)
    assert edges.shape == (12 * len(ext), 2, 3)
    lengths = np.linalg.norm(edges[:, 1] - edges[:, 0], axis=1).reshape(len(ext), 12)
    for e, ls in zip(ext, lengths, strict=True):
        np.testing.assert_allclose(np.sort(ls), np.sort(np.repeat(e.size, 4)), atol=1e-4)
    q = rotation_wxyz(np.array([[0.0, 1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]]))  # left-handed
    assert np.isclose(np.linalg.norm(q), 1.0)
    colors = palette(np.array([-1, 0, 1, 2]))
    assert tuple(colors[0]) == (110, 110, 110) and len({tuple(c) for c in colors}) == 4


def test_layers_reuse_nodes_and_send_only_what_changed(
    viser_server: Any, office_pipeline: Pipeline
) -> None:
    picked: list[int] = []
    layers = SceneLayers(viser_server.scene, picked.append)
    assert layers.visible == DEFAULT_VISIBLE
    first = office_pipeline.run(Params())
    plan = layers.plan(first, "office1.pcd")
    shown = {n for n, v in DEFAULT_VISIBLE.items() if v and n in CLOUD_DEPS}
    assert set(plan.clouds) == shown, "only visible point layers are built"
    assert set(plan.pending) == set(CLOUD_DEPS) - shown
    assert plan.boxes.geometry_changed and plan.camera is not None
    for cloud in plan.clouds.values():
        assert cloud.points.dtype == np.float32 and cloud.colors.dtype == np.uint8
    layers.commit(plan)
    for name in LAYERS:
        assert viser_server.scene.get_handle_by_name(f"/layers/{name}") is not None
    # showing a hidden layer builds it from the result on screen
    layers.set_visible("planes", True)
    assert layers.frames["planes"].visible
    assert layers.point_counts()["planes"] == int((first.planes.labels >= 0).sum())
    handles = dict(layers._clouds)
    # a decision threshold: nothing but colours and labels
    rules_only = office_pipeline.run(Params().replace("rules.width_tol_m", 0.02))
    plan = layers.plan(rules_only, "office1.pcd")
    assert plan.clouds == {} and not plan.boxes.geometry_changed and plan.camera is None
    layers.commit(plan)
    # a segmentation threshold: the shown planes layer, not the clouds before it
    seg = office_pipeline.run(Params().replace("segment.smoothness_deg", 5.0))
    plan = layers.plan(seg, "office1.pcd")
    assert set(plan.clouds) == {"planes"} and "segments" in plan.pending
    assert plan.boxes.geometry_changed
    layers.commit(plan)
    assert all(layers._clouds[n] is h for n, h in handles.items()), "a layer node was re-added"
    assert layers._clouds["planes"].points.dtype == np.float16
    assert layers.point_counts()["planes"] == int((seg.planes.labels >= 0).sum())
    layers._clicked(0)
    assert picked == [layers._surface_plane[0]]


# --------------------------------------------------------------------------------------------
# evaluation report


def _record(
    task_id: int,
    name: str,
    label: str,
    predicted: bool,
    file: str | None = None,
    region: str = "60-120",
    band: str = "2-2.5",
) -> EvalRecord:
    closed = label == "closed"
    decided = None
    if closed and not predicted:
        decided = DecidingRule("missed", 1, 2, "between_walls", "no wall on the left")
    elif predicted and not closed:
        decided = DecidingRule("false_alarm", 2, None, "passed all rules", "0.90 m x 2.00 m")
    return EvalRecord(
        task_id,
        name,
        file,
        Truth(label, closed, region=region, band=band),
        predicted_closed=predicted,
        decided_by=decided,
        reason="test",
    )


def _report_bytes(*records: EvalRecord, source: dict[str, Any] | None = None) -> bytes:
    report = EvalReport(records=records, source=source or {"kind": "files"})
    return json.dumps(report.to_json()).encode()


def test_a_report_is_read_in_the_format_eval_writes() -> None:
    content = _report_bytes(
        _record(0, "closed_00001", "closed", True),
        _record(1, "closed_00128", "closed", False),
        _record(2, "wall_00003", "wall", True, file="data/wall_00003.pcd", band="1.5-2"),
        source={"kind": "protocol", "seed": 3, "heading_error_deg": 5.0, "noise": "kinect"},
    )
    r = read_report(content, "eval.json")
    assert r.detection().n == 2 and r.detection().hits == 1
    missed, alarm = r.wrong
    assert wrong_title(missed) == "closed_00128: closed → no closed door (rule 2, between_walls)"
    assert wrong_title(alarm) == "wall_00003: wall → closed door"
    assert alarm.file == "data/wall_00003.pcd" and r.source["seed"] == 3
    z = heatmap_figure(r).data[0].z
    assert z[2][1] == 0.5, "60-120 at 2-2.5 m: one of two found"
    assert z[0][0] is None, "a cell without scans has no rate"
    assert np.array(z, dtype=float).shape == (5, 4)


@pytest.mark.parametrize(
    ("content", "why"),
    [
        (b"[1, 2]", "not an rbcdd evaluation report"),
        (b"{not json", "not a JSON file"),
        (b'{"table2": {"0-30": {"1.5-2": 0.9}}}', "not an rbcdd evaluation report"),
        (b"\xff\xfe", "not a JSON file"),
        (b'{"format": "rbcdd-eval/1"}', "no records"),
        (b'{"format": "rbcdd-eval/1", "records": [{"name": 1}]}', "record 0 is malformed"),
        (b'{"format": "rbcdd-eval/1", "records": [], "source": 3}', "must be objects"),
    ],
)
def test_unreadable_reports_say_why(content: bytes, why: str) -> None:
    with pytest.raises(ReportError, match=why) as info:
        read_report(content, "eval.json")
    assert str(info.value).startswith("eval.json: ")


def test_a_report_serves_only_the_files_it_names(tmp_path: Path) -> None:
    (tmp_path / "named.pcd").write_bytes(b"x")
    (tmp_path / "named.json").write_text("{}")
    (tmp_path / "other.pcd").write_bytes(b"x")
    report = read_report(
        _report_bytes(
            _record(0, "named", "wall", True, file="somewhere/named.pcd"),
            _record(1, "gone", "wall", True, file="gone.pcd"),
            _record(2, "up", "wall", True, file="../outside.pcd"),
        )
    )
    (tmp_path.parent / "outside.pcd").write_bytes(b"x")
    root = tmp_path.resolve()
    assert report_files(report, tmp_path) == (root / "named.pcd", root / "named.json")


def test_resolve_file_looks_under_the_roots(tmp_path: Path) -> None:
    (tmp_path / "scan.pcd").write_bytes(b"x")
    assert (
        resolve_file("elsewhere/scan.pcd", [tmp_path / "nope", tmp_path]) == tmp_path / "scan.pcd"
    )
    assert resolve_file("missing.pcd", [tmp_path]) is None


# --------------------------------------------------------------------------------------------
# sources and the command line


def test_sources_and_labels(tmp_path: Path) -> None:
    assert OFFICE in bundled_scans() and default_scan() == OFFICE
    a, b = tmp_path / "a" / "x.pcd", tmp_path / "b" / "x.pcd"
    labels = unique_labels([a, b, a])
    assert list(labels) == ["a/x.pcd", "b/x.pcd"]
    scans, first, folder, _ = resolve_source(str(OFFICE.parent))
    assert folder == OFFICE.parent and first.path in scans and len(scans) >= 2
    scans, first, folder, _ = resolve_source(str(NO_DOOR))
    assert first.path == NO_DOOR and folder == NO_DOOR.parent and scans[0] == NO_DOOR
    assert set(scans) == set(OFFICE.parent.glob("*.pcd")), "a file serves its own folder"
    with pytest.raises(ScanError, match="no such file"):
        resolve_source(str(tmp_path / "missing.pcd"))
    with pytest.raises(ScanError, match="no scan files"):
        resolve_source(str(tmp_path))


def test_main_reports_a_missing_source(capsys: pytest.CaptureFixture[str], tmp_path: Path) -> None:
    assert main([str(tmp_path / "missing.pcd"), "--port", "0"]) == 2
    assert "no such file" in capsys.readouterr().err
    with pytest.raises(SystemExit) as exc:
        main(["--help"])
    assert exc.value.code == 0


# --------------------------------------------------------------------------------------------
# the app, in-process


def test_app_starts_on_the_default_closed_door(running_app: AppHandle) -> None:
    app = running_app.app
    shown = app.shown
    assert shown is not None and shown.request.source.path == OFFICE
    assert shown.result.scan.source_frame == "optical", "the sidecar's frame was not used"
    assert shown.result.decision.closed_door
    assert "Verdict: CLOSED DOOR" in app.headline.content
    assert (
        running_app.port == running_app.server.get_port()
        and str(running_app.port) in running_app.url
    )


def test_bad_parameters_are_refused_with_a_notice(running_app: AppHandle) -> None:
    app = running_app.app
    before = app.params
    app._param_changed("rules.width_tol_m", 1.5)  # not below rules.door_width_m
    assert app.params == before
    assert app.notices[-1].title == "Invalid parameter" and "width_tol_m" in app.notices[-1].body
    assert app.controls.handles["rules.width_tol_m"].value == before.rules.width_tol_m


def test_parameter_file_round_trip_and_bad_toml(running_app: AppHandle) -> None:
    app = running_app.app
    good = Params().replace("rules.door_width_m", 1.0)

    class _Upload:
        def __init__(self, name: str, content: bytes) -> None:
            self.target = type("T", (), {"value": viser.UploadedFile(name, content)})()

    app._load_params(_Upload("p.toml", good.to_toml().encode()))  # type: ignore[arg-type]
    _drain(running_app)
    assert app.params == good and app.shown is not None and app.shown.result.params == good
    assert app.controls.handles["rules.door_width_m"].value == 1.0
    app._load_params(_Upload("bad.toml", b"[rules]\ndoor_width_m = 99.0\n"))  # type: ignore[arg-type]
    assert (
        app.notices[-1].title == "Cannot load parameters" and "door_width_m" in app.notices[-1].body
    )
    assert app.params == good
    app._reset_params()
    _drain(running_app)
    assert app.params == Params() == parse_params_toml(Params().to_toml())


def test_stage_error_keeps_the_last_good_result(
    running_app: AppHandle, monkeypatch: pytest.MonkeyPatch
) -> None:
    app = running_app.app
    _drain(running_app)
    good = app.shown
    assert good is not None

    def failing_run(self: Pipeline, params: Any = None, cancelled: Any = None) -> Any:
        raise StageError("segment", "simulated failure")

    monkeypatch.setattr(Pipeline, "run", failing_run)
    app._param_changed("segment.smoothness_deg", 6.0)
    _drain(running_app)
    monkeypatch.undo()
    assert app.shown is good
    assert app.notices[-1].title == "Stage 'segment' failed"
    assert "segment" in app.status.content and "last good result" in app.status.content
    app._reset_params()
    _drain(running_app)


def test_a_scene_superseded_within_the_grace_waits_and_is_drawn_if_the_newer_run_fails(
    running_app: AppHandle, monkeypatch: pytest.MonkeyPatch
) -> None:
    app = running_app.app
    _drain(running_app)
    committed: list[Any] = []
    commit = app.layers.commit
    monkeypatch.setattr(app.layers, "commit", lambda plan: (committed.append(plan), commit(plan)))
    # a newer request within the grace period: the panels show the result, the scene waits
    monkeypatch.setattr(app.worker, "wait_superseded", lambda generation, timeout: True)
    app._param_changed("rules.width_tol_m", 0.3)
    _drain(running_app)
    shown = app.shown
    assert shown is not None and shown.request.params.rules.width_tol_m == 0.3
    assert md_text("rules.width_tol_m = 0.3") in app.headline.content
    assert committed == [], "the scene of a superseded result was drawn"
    assert app._scene_behind is not None and app._scene_behind[0] is shown
    monkeypatch.undo()
    monkeypatch.setattr(app.layers, "commit", lambda plan: (committed.append(plan), commit(plan)))

    # ... and that newer run fails: nothing else will draw the scene, so the failure does
    def failing_run(self: Pipeline, params: Any = None, cancelled: Any = None) -> Any:
        raise StageError("segment", "simulated failure")

    monkeypatch.setattr(Pipeline, "run", failing_run)
    app._param_changed("segment.smoothness_deg", 6.0)
    _drain(running_app)
    assert app.notices[-1].title == "Stage 'segment' failed"
    assert committed == [shown.plan] and app._scene_behind is None
    monkeypatch.undo()
    app._reset_params()
    _drain(running_app)
    assert app._scene_behind is None, "an undisturbed result draws its scene"


def test_a_corrupt_scan_keeps_the_previous_one(running_app: AppHandle, tmp_path: Path) -> None:
    from app.sources import file_source

    app = running_app.app
    _drain(running_app)
    before = app.shown
    bad = tmp_path / "broken.pcd"
    bad.write_bytes(b"# .PCD v0.7\nVERSION 0.7\nFIELDS x y z\nnonsense\n")
    app.load_source(file_source(bad))
    _drain(running_app)
    assert app.shown is before
    assert app.notices[-1].title == "Cannot load scan" and "broken.pcd" in app.notices[-1].body
    app._param_changed("rules.door_width_m", 0.95)  # later changes run on the previous scan
    _drain(running_app)
    assert app.shown is not None and app.shown.request.source.key == before.request.source.key  # type: ignore[union-attr]
    app._reset_params()
    _drain(running_app)


def test_snapshots(running_app: AppHandle) -> None:
    name, data = running_app.app.snapshot("viser")
    assert name.endswith(".viser") and name.startswith("office1") and len(data) > 10_000
    name, data = running_app.app.snapshot("html")
    assert name.endswith(".html") and b"__VISER_EMBED_DATA__" in data


def test_failures_view_loads_a_wrong_verdict(running_app: AppHandle, tmp_path: Path) -> None:
    app = running_app.app
    content = _report_bytes(
        _record(0, NO_DOOR.stem, "closed", False, file=NO_DOOR.name),
        _record(1, "closed_00002", "closed", True),
    )
    app.failures.load_report(content, "eval.json", NO_DOOR.parent)
    assert app.failures.plotly is not None and len(app.failures.buttons) == 1
    assert "1 wrong verdicts" in app.failures.summary_md.content
    app.failures.open_wrong(app.failures.report.wrong[0])  # type: ignore[union-attr]
    _drain(running_app)
    assert app.shown is not None and app.shown.request.source.path == NO_DOOR
    app.failures.load_report(b"{}", "empty.json", None)
    assert app.notices[-1].title == "Cannot read evaluation report"
    app.load_source(app._sources["office1.pcd"])
    _drain(running_app)


def test_scenario_simulates_a_scan() -> None:
    from app.scenario import Scenario, scenario_scan

    scan = scenario_scan(Scenario("closed", 2.0, 90.0, 3.0, "kinect", 1))
    assert scan.points.shape == (480, 640, 3) and scan.heading_source == "sidecar"
    side = scan.sidecar
    assert side["label"] == "closed"
    assert side["heading_deg"] - side["true_heading_deg"] == pytest.approx(3.0, abs=1e-4)


def test_scenario_tab_and_protocol_samples_load_in_the_app(running_app: AppHandle) -> None:
    app = running_app.app
    panels.set_value(app.scenario.state, "wall")
    panels.set_value(app.scenario.heading_error, 2.0)
    app.scenario.simulate()
    _drain(running_app)
    shown = app.shown
    assert shown is not None and shown.request.source.label.startswith("sim wall 2.0 m 90°")
    assert shown.result.scan.sidecar["label"] == "wall"
    assert shown.request.source.label in app.scan_pick.options, "a shown simulation joins the list"
    content = _report_bytes(
        _record(0, "closed_00128", "closed", False), source={"kind": "protocol", "seed": 0}
    )
    app.failures.load_report(content, "eval.json", None)
    app.failures.open_wrong(app.failures.report.wrong[0])  # type: ignore[union-attr]
    _drain(running_app)
    assert app.shown is not None and app.shown.result.scan.sidecar["name"] == "closed_00128"
    app.load_source(app._sources["office1.pcd"])
    _drain(running_app)


def test_a_new_scan_is_framed_whole_near_or_far() -> None:
    from app.layers import Cloud, _camera_for

    def wall(x: float) -> Cloud:
        y, z = np.meshgrid(np.linspace(-2.0, 2.0, 60), np.linspace(-1.0, 2.0, 60))
        pts = np.stack([np.full(y.size, x), y.ravel(), z.ravel()], axis=1).astype(np.float32)
        return Cloud(pts, np.zeros((len(pts), 3), np.uint8))

    pos, look = _camera_for(wall(2.0))  # 3 m tall, 2 m ahead: the camera backs away
    assert np.linalg.norm(look - pos) == pytest.approx(1.1 * 3.0, rel=0.05)
    assert pos[0] < -0.4
    pos, look = _camera_for(wall(6.0))  # far enough already: just behind the sensor
    np.testing.assert_allclose(pos[:2], [-0.4, 0.0])
