"""End-to-end tests of ``rbcdd generate | eval | sweep | app`` through ``rbcdd.cli.main``.

A module fixture writes a tiny protocol with the CLI itself; the other tests evaluate it,
sweep over it, and check that every mistake of the user ends in one line on stderr and exit
status 2, without a traceback.
"""

from __future__ import annotations

import io
import json
import sys
import types
from pathlib import Path
from typing import Any

import pytest

import rbcdd.eval as ev
import rbcdd.eval.executors as executors
from rbcdd.cli import main
from rbcdd.cli.progress import ProgressBar


def _one_line_error(capsys: pytest.CaptureFixture[str], argv: list[str]) -> str:
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert "Traceback" not in err
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert len(lines) == 1, err
    assert lines[0].startswith("rbcdd: ")
    return lines[0]


@pytest.fixture(scope="module")
def protocol_dir(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("cli") / "protocol"
    assert main(["generate", "protocol", str(out), "--limit", "3", "--seed", "5"]) == 0
    return out


def test_generate_protocol_writes_scans_and_prints_table1(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "gen"
    argv = ["generate", "protocol", str(out), "--states", "closed,wall", "--limit", "2"]
    assert main([*argv, "--seed", "2", "--format", "npz", "--noise", "gaussian"]) == 0
    captured = capsys.readouterr()
    assert sorted(p.suffix for p in out.iterdir()) == [".json", ".json", ".npz", ".npz"]
    side = json.loads(next(out.glob("closed_*.json")).read_text())
    assert side["label"] == "closed" and side["noise"] == "gaussian"
    assert "Wrote 2 scans to" in captured.out and "1 closed, 1 wall" in captured.out
    assert "Angle    1.5-2m  2-2.5m  2.5-3m  3-3.5m  Total" in captured.out
    assert captured.out.rstrip().endswith("1")  # one closed-door sample in the total
    # not a terminal: one progress line per 5% (here one per scan)
    assert captured.err.splitlines() == [
        ln for ln in captured.err.splitlines() if ln.startswith("generate: ")
    ]
    assert captured.err.splitlines()[-1].startswith("generate: 2/2 (100%)")


def test_eval_folder_prints_tables_and_writes_json_and_plot(
    protocol_dir: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out, plot = tmp_path / "results.json", tmp_path / "map.png"
    assert main(["eval", str(protocol_dir), "--out", str(out), "--plot", str(plot)]) == 0
    captured = capsys.readouterr()
    assert "Closed-door detection rate by angle region and distance band (Table 2)" in captured.out
    assert "False positives by negative state" in captured.out
    assert "Time per scan (ms)" in captured.out
    assert captured.err.splitlines()[-1].startswith("eval: 3/3 (100%)")
    data = json.loads(out.read_text())
    assert list(data) == [
        "format", "partial", "scans_planned", "source", "executor", "wall_time_s", "scans_per_s",
        "params", "counts",
        "accuracy", "precision", "recall", "detection", "table2", "detection_by_leaf_seen",
        "table2_leaf_seen", "detection_by_distance_band", "detection_by_sensor_height",
        "detection_by_heading_error", "detection_leaf_in_view", "false_positive",
        "false_positive_by_sensor_height", "false_positive_niches",
        "false_positive_rates", "center_error_m",
        "size_error_m", "timings_ms", "wrong", "failed", "records",
    ]  # fmt: skip
    # the written sidecars carry how much leaf came back, and the report uses it
    closed = [r for r in data["records"] if r["label"] == "closed"]
    assert closed and all(r["leaf_seen_width_m"] > 0 for r in closed)
    assert sum(b["n"] for b in data["detection_by_leaf_seen"]) == len(closed)
    assert "Closed-door detection by the width of leaf that came back" in captured.out
    assert data["source"] == {
        "kind": "files",
        "paths": [str(protocol_dir)],
        "files": 3,
        "limit": None,
    }
    assert data["counts"]["scans"] == 3 and data["counts"]["failed"] == 0
    assert [r["name"] for r in data["records"]] == sorted(
        p.stem for p in protocol_dir.glob("*.pcd")
    )
    record = data["records"][0]
    assert set(record) >= {"outcome", "label", "predicted_closed_door", "decided_by", "timings_ms"}
    assert plot.read_bytes()[:4] == b"\x89PNG"
    assert ev.EvalReport.from_json(data).counts() == data["counts"]


def test_eval_protocol_on_two_workers_equals_the_files(
    protocol_dir: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    files, fly = tmp_path / "files.json", tmp_path / "fly.json"
    assert main(["eval", str(protocol_dir), "--out", str(files)]) == 0
    argv = [
        "eval",
        "--protocol",
        "--limit",
        "3",
        "--seed",
        "5",
        "--workers",
        "2",
        "--out",
        str(fly),
    ]
    assert main(argv) == 0
    capsys.readouterr()
    a, b = json.loads(files.read_text()), json.loads(fly.read_text())
    assert b["source"]["kind"] == "protocol" and b["executor"]["kind"] == "processes"

    def strip(d: dict[str, Any]) -> dict[str, Any]:
        return {k: v for k, v in d.items() if k not in ("timings_ms", "file", "task_id")}

    assert {r["name"]: strip(r) for r in a["records"]} == {
        r["name"]: strip(r) for r in b["records"]
    }


def test_eval_params_file_is_used(
    protocol_dir: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    toml = tmp_path / "p.toml"
    toml.write_text("[rules]\nmin_door_points = 100000\n")
    out = tmp_path / "r.json"
    assert (
        main(["eval", str(protocol_dir), "--params", str(toml), "--out", str(out), "--limit", "2"])
        == 0
    )
    capsys.readouterr()
    data = json.loads(out.read_text())
    assert data["params"]["rules"]["min_door_points"] == 100000
    assert data["counts"]["scans"] == 2
    assert data["counts"]["tp"] + data["counts"]["fp"] == 0  # no plane is big enough


def test_eval_failed_scan_is_reported_and_exits_2(
    protocol_dir: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    (tmp_path / "broken.pcd").write_bytes(b"not a pcd at all")
    first = sorted(protocol_dir.glob("*.pcd"))[0]
    (tmp_path / first.name).write_bytes(first.read_bytes())
    (tmp_path / first.with_suffix(".json").name).write_bytes(
        first.with_suffix(".json").read_bytes()
    )
    out = tmp_path / "r.json"
    assert main(["eval", str(tmp_path), "--out", str(out)]) == 2
    captured = capsys.readouterr()
    assert "Failed scans (1)" in captured.out
    err = [ln for ln in captured.err.splitlines() if ln.startswith("rbcdd: ")]
    assert len(err) == 1 and "broken.pcd" in err[0]
    data = json.loads(out.read_text())
    assert data["failed"][0]["name"] == "broken" and data["counts"]["scored"] == 1


def test_sweep_ranks_combinations(
    protocol_dir: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "sweep.json"
    argv = ["sweep", str(protocol_dir), "--grid", "rules.min_door_points=150,100000"]
    assert main([*argv, "--grid", "rules.width_tol_m=0.1,0.2", "--out", str(out)]) == 0
    captured = capsys.readouterr()
    lines = captured.out.splitlines()
    assert lines[0].startswith("Sweep of 4 combinations over 3 scans")
    assert lines[1].split()[:3] == ["#", "rules.min_door_points", "rules.width_tol_m"]
    data = json.loads(out.read_text())
    assert data["format"] == "rbcdd-sweep/1"
    assert data["grid"] == {"rules.min_door_points": [150, 100000], "rules.width_tol_m": [0.1, 0.2]}
    accs = [r["accuracy"] for r in data["ranking"]]
    assert accs == sorted(accs, reverse=True)
    assert [int(ln.split()[0]) for ln in lines[2:6]] == [1, 2, 3, 4]
    assert sorted(tuple(r["params"].values()) for r in data["ranking"]) == [
        (150, 0.1), (150, 0.2), (100000, 0.1), (100000, 0.2),
    ]  # fmt: skip


@pytest.mark.parametrize(
    ("grid", "message"),
    [
        ("rules.width_tol=0.1,0.2", "unknown parameter 'rules.width_tol'"),
        ("segment.smoothness_deg=2,x", "segment.smoothness_deg must be a number; got 'x'"),
        ("segment.smoothness_deg", "must look like section.field=v1,v2"),
        ("rules.width_tol_m=3", "rules.width_tol_m must be in"),
    ],
)
def test_sweep_bad_grid_exits_2_naming_the_field(
    protocol_dir: Path, capsys: pytest.CaptureFixture[str], grid: str, message: str
) -> None:
    line = _one_line_error(capsys, ["sweep", str(protocol_dir), "--grid", grid])
    assert message in line


def test_sweep_without_grid(protocol_dir: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert "at least one grid axis" in _one_line_error(capsys, ["sweep", str(protocol_dir)])


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["eval"], "nothing to evaluate"),
        (["eval", "DIR", "--protocol"], "not both"),
        (["eval", "/nonexistent/folder"], "/nonexistent/folder: no such file or folder"),
        (["eval", "EMPTY"], "no scan files"),
        (["eval", "DIR", "--workers", "0"], "--workers must be at least 1"),
        (["eval", "DIR", "--limit", "0"], "--limit must be at least 1"),
        (["eval", "--protocol", "--states", "closed,ajar"], "unknown state 'ajar'"),
        (["eval", "--protocol", "--states", "wall,wall"], "repeats a state"),
        (["eval", "--protocol", "--heading-error", "120"], "--heading-error must be in [0, 90]"),
        (["eval", "DIR", "--out", "/nonexistent/r.json"], "its folder does not exist"),
        (["eval", "DIR", "--plot", "/nonexistent/r.png"], "its folder does not exist"),
        (["eval", "DIR", "--params", "/nonexistent/p.toml"], "cannot read parameters"),
        (["eval", "DIR", "--plot", "OUT.xyz"], "cannot draw a .xyz image; use .png"),
        (["eval", "DIR", "--plot", "OUT"], "cannot draw a .(none) image"),
        (["eval", "--protocol", "--states", ","], "unknown state (none given)"),
        (["generate", "protocol", "FILE"], "exists and is not a folder"),
        (["generate", "protocol", "FILE/sub", "--limit", "1"], "cannot write"),
        (["generate", "protocol", "OUT", "--limit", "-1"], "--limit must be at least 1"),
    ],
)
def test_user_errors_are_one_line(
    protocol_dir: Path,
    tmp_path: Path,
    capsys: pytest.CaptureFixture[str],
    argv: list[str],
    message: str,
) -> None:
    (tmp_path / "empty").mkdir()
    (tmp_path / "file").write_text("x")
    subst = {
        "DIR": str(protocol_dir),
        "EMPTY": str(tmp_path / "empty"),
        "FILE": str(tmp_path / "file"),
        "OUT": str(tmp_path / "out"),
        "OUT.xyz": str(tmp_path / "out.xyz"),
        "FILE/sub": str(tmp_path / "file" / "sub"),
    }
    line = _one_line_error(capsys, [subst.get(a, a) for a in argv])
    assert message in line


@pytest.mark.parametrize("option", ["--out", "--plot"])
def test_eval_unwritable_output_is_one_line(
    protocol_dir: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str], option: str
) -> None:
    target = tmp_path / "taken.png"
    target.mkdir()  # a folder where the file should go
    argv = ["eval", str(protocol_dir), "--limit", "1", option, str(target)]
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert "Traceback" not in err
    assert err.splitlines()[-1].startswith(f"rbcdd: {target}: cannot write")


def test_eval_dask_unreachable(
    protocol_dir: Path, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    pytest.importorskip("distributed")
    monkeypatch.setattr(executors, "DASK_CONNECT_TIMEOUT_S", 0.5)
    line = _one_line_error(capsys, ["eval", str(protocol_dir), "--dask", "tcp://127.0.0.1:9"])
    assert "cannot connect to the Dask scheduler at tcp://127.0.0.1:9" in line


def test_eval_dask_not_installed(
    protocol_dir: Path, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setitem(sys.modules, "distributed", None)
    line = _one_line_error(capsys, ["eval", str(protocol_dir), "--dask", "tcp://127.0.0.1:8786"])
    assert "--dask needs dask.distributed" in line


def test_workers_and_dask_are_exclusive(capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit) as exc:
        main(["eval", "--protocol", "--workers", "2", "--dask", "tcp://x:1"])
    assert exc.value.code == 2
    assert "not allowed with argument" in capsys.readouterr().err


def test_app_hands_over_to_the_server(
    monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    seen: list[list[str]] = []
    fake = types.ModuleType("app.main")
    fake.main = lambda argv: seen.append(argv) or 0  # type: ignore[attr-defined]
    monkeypatch.setitem(sys.modules, "app.main", fake)
    assert main(["app", "scan.pcd", "--port", "9000"]) == 0
    assert main(["app", "--host", "0.0.0.0", "--eval", "r.json", "--max-upload-mb", "8"]) == 0
    assert main(["app", "--port", "0"]) == 0  # the server picks a free port
    assert seen == [
        ["scan.pcd", "--host", "127.0.0.1", "--port", "9000", "--max-upload-mb", "64.0"],
        ["--host", "0.0.0.0", "--port", "8080", "--eval", "r.json", "--max-upload-mb", "8.0"],
        ["--host", "127.0.0.1", "--port", "0", "--max-upload-mb", "64.0"],
    ]
    for bad in ("-1", "65536"):
        assert "--port must be in [0, 65535]" in _one_line_error(capsys, ["app", "--port", bad])


def test_app_missing_is_a_clear_error(
    monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    monkeypatch.setitem(sys.modules, "app.main", None)
    assert "the browser app is not available" in _one_line_error(capsys, ["app"])


def test_app_missing_dependency_is_named(
    monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    import importlib

    def fail(name: str) -> Any:
        raise ModuleNotFoundError("No module named 'viser'", name="viser")

    monkeypatch.setattr(importlib, "import_module", fail)
    assert "pip install viser" in _one_line_error(capsys, ["app"])


# --------------------------------------------------------------------------------------------
# The progress bar


class _Tty(io.StringIO):
    def isatty(self) -> bool:
        return True


def test_progress_bar_not_a_terminal_writes_every_5_percent() -> None:
    buf = io.StringIO()
    bar = ProgressBar("eval", stream=buf)
    for i in range(1, 1001):
        bar(i, 1000)
    lines = buf.getvalue().splitlines()
    assert len(lines) == 21  # the first scan (so a log shows the start), then every 5%
    assert lines[0].startswith("eval: 1/1000 (0%)")
    assert lines[1].startswith("eval: 50/1000 (5%)")
    assert lines[-1].startswith("eval: 1000/1000 (100%)") and "ETA" not in lines[-1]
    bar(1000, 1000)  # finished: nothing more
    assert len(buf.getvalue().splitlines()) == 21


def test_progress_bar_small_totals_write_each_step() -> None:
    buf = io.StringIO()
    bar = ProgressBar("eval", stream=buf)
    for i in range(1, 4):
        bar(i, 3)
    assert [ln.split(" (")[0] for ln in buf.getvalue().splitlines()] == [
        "eval: 1/3", "eval: 2/3", "eval: 3/3",
    ]  # fmt: skip
    ProgressBar("eval", stream=buf)(0, 0)  # nothing to count: nothing written


def test_progress_bar_on_a_terminal_redraws_in_place() -> None:
    buf = _Tty()
    bar = ProgressBar("eval", stream=buf, min_interval_s=3600.0)
    for i in range(1, 101):
        bar(i, 100)
    text = buf.getvalue()
    # the first update draws, the rest are throttled until the last, which ends the line
    assert text.count("\r") == 2 and text.endswith("\n")
    assert "[##############################] 100/100 (100%)" in text


def test_generate_dry_run_prints_table1_and_writes_nothing(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "proto"
    assert main(["generate", "protocol", str(out), "--per-negative", "5", "--dry-run"]) == 0
    text = capsys.readouterr().out
    assert "Would write 1427 scans" in text and "1407 closed" in text and "5 niche" in text
    assert "Total       245     309     387     466   1407" in text
    assert not out.exists()


@pytest.mark.parametrize("command", ["detect", "eval"])
def test_a_deeply_nested_params_file_is_one_line_and_status_2(
    command: str, capsys: pytest.CaptureFixture[str], tmp_path: Path
) -> None:
    deep = tmp_path / "deep.toml"
    deep.write_text("[rules]\nwidth_tol_m = " + "[" * 100_000 + "]" * 100_000)
    scan = str(Path(__file__).resolve().parents[1] / "assets" / "sim" / "plain_wall.pcd")
    argv = ["detect", scan] if command == "detect" else ["eval", "--protocol", "--limit", "1"]
    line = _one_line_error(capsys, [*argv, "--params", str(deep)])
    assert line.endswith("deep.toml: not valid TOML: nested too deeply"), line


def test_ctrl_c_during_eval_keeps_what_finished(tmp_path: Path) -> None:
    """SIGINT in the middle of ``rbcdd eval --workers 2``: exit 130, and --out holds the
    scans that had finished, marked partial."""
    import signal
    import subprocess
    import time

    out = tmp_path / "partial.json"
    rbcdd = Path(sys.executable).parent / "rbcdd"
    proc = subprocess.Popen(
        [str(rbcdd), "eval", "--protocol", "--limit", "400", "--workers", "2", "--out", str(out)],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        # a shell that starts the tests in the background hands them SIGINT ignored, and
        # Python keeps it so: the command gets it as a terminal would give it
        preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL),
    )
    assert proc.stderr is not None
    for line in proc.stderr:  # the progress lines come every 5% when stderr is not a terminal
        # well under way (10%): the workers are up and every kernel is loaded
        if line.startswith("eval: ") and int(line.split()[1].split("/")[0]) >= 40:
            break
    time.sleep(0.5)
    proc.send_signal(signal.SIGINT)
    stdout, stderr = proc.communicate(timeout=120)
    assert proc.returncode == 130, stderr
    assert "Traceback" not in stderr
    assert "rbcdd: interrupted: " in stderr and "marked partial" in stderr
    data = json.loads(out.read_text())
    assert data["partial"] is True and data["scans_planned"] == 400
    assert 0 < len(data["records"]) < 400
    assert "interrupted" in stdout
    report = ev.EvalReport.from_json(data)
    assert report.partial and report.planned == 400


def test_generate_and_eval_take_the_field_options(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    field = ["--distance", "1.5,5", "--sensor-height", "0.3,1.6", "--pitch-sd", "3"]
    field += ["--handles", "--niche-sizes", "every", "--heading-error-sd", "8"]
    assert main(["generate", "protocol", str(tmp_path / "g"), "--dry-run", *field]) == 0
    out = capsys.readouterr().out
    assert "Beyond the table: 1773 closed-door samples (516 at 3.5-4 m" in out
    report = tmp_path / "r.json"
    argv = ["eval", "--protocol", "--states", "closed,niche", "--limit", "4", *field]
    assert main([*argv, "--out", str(report)]) == 0
    out = capsys.readouterr().out
    assert "distance 1.5-5.0 m, sensor height 0.3-1.6 m, pitch s.d. 3°" in out
    assert "heading error s.d. 8°, handles, niches of every size" in out
    data = json.loads(report.read_text())
    assert data["source"]["field"]["distance_m"] == [1.5, 5.0]
    assert all(r["sensor_height_m"] is not None for r in data["records"])
    assert main(["eval", "--protocol", "--heading-error", "2", "--heading-error-sd", "2"]) == 2
    assert "not both" in capsys.readouterr().err
    assert main(["eval", "--protocol", "--distance", "5,1"]) == 2
    assert "--distance" in capsys.readouterr().err
