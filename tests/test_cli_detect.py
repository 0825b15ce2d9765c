"""End-to-end tests of ``rbcdd detect``: through :func:`rbcdd.cli.main` and the console script.

The real scans of ``assets/real`` are the known answers: ``office1`` shows a closed door, the
other three do not. Their sidecars say they are stored in the camera optical frame.
"""

from __future__ import annotations

import contextlib
import io
import json
import shutil
import subprocess
import sys
from pathlib import Path
from typing import Any

import pytest

from rbcdd.cli import main
from rbcdd.cli.detect import expand_paths
from rbcdd.params import Params

ROOT = Path(__file__).resolve().parents[1]
REAL = ROOT / "assets" / "real"
OFFICE = REAL / "office1.pcd"
NO_DOOR = ("capture0001", "capture0005", "five_people")
RBCDD = Path(sys.executable).parent / "rbcdd"  # the console script of this venv

REPORT_KEYS = {
    "file",
    "closed_door",
    "doors",
    "heading_deg",
    "heading_source",
    "rules",
    "timings_ms",
}
DOOR_KEYS = {"center_sensor", "width_m", "height_m", "clipped"}
SIDES = {"left", "right", "top", "bottom"}


def run(argv: list[str]) -> tuple[int, str, str]:
    """``rbcdd.cli.main(argv)``: exit status, stdout, stderr."""
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        code = main(argv)
    return code, out.getvalue(), err.getvalue()


def reports(stdout: str) -> list[dict[str, Any]]:
    """Every stdout line is one JSON object."""
    out = []
    for line in stdout.splitlines():
        obj = json.loads(line)
        assert isinstance(obj, dict), line[:80]
        out.append(obj)
    return out


@pytest.fixture(scope="module")
def folder_run() -> tuple[int, str, str]:
    """``rbcdd detect --json assets/real``: the four real scans, run once for this module."""
    return run(["detect", "--json", str(REAL)])


@pytest.fixture(scope="module")
def by_name(folder_run: tuple[int, str, str]) -> dict[str, dict[str, Any]]:
    return {Path(r["file"]).stem: r for r in reports(folder_run[1])}


# --------------------------------------------------------------------------------------------
# the known answers, and the JSON of docs/conventions.md


def test_folder_run_succeeds_with_one_line_per_scan(folder_run: tuple[int, str, str]) -> None:
    code, out, err = folder_run
    assert code == 0 and err == ""
    lines = out.splitlines()
    assert len(lines) == 4 and all(line.startswith("{") and line.endswith("}") for line in lines)
    # a folder expands to its scan files, sorted; the sidecars and licences are not inputs
    expected = [str(REAL / f"{name}.pcd") for name in sorted(("office1", *NO_DOOR))]
    assert [r["file"] for r in reports(out)] == expected


def test_office1_has_a_closed_door(by_name: dict[str, dict[str, Any]]) -> None:
    r = by_name["office1"]
    assert r["closed_door"] is True
    assert r["doors"], "a closed door is reported with its doors"
    rules = Params().rules
    for door in r["doors"]:
        assert set(door) >= DOOR_KEYS
        centre = door["center_sensor"]
        assert len(centre) == 3 and all(isinstance(v, float) for v in centre)
        # in the scan's own (optical) frame: z forward, so the door is metres ahead on z
        assert 1.0 < centre[2] < 10.0 and abs(centre[0]) < 3.0
        assert 0.0 < door["width_m"] <= rules.door_width_m + rules.width_tol_m
        assert 0.0 < door["height_m"] <= rules.door_height_m + rules.height_tol_m
        assert set(door["clipped"]) == SIDES
        assert all(isinstance(v, bool) for v in door["clipped"].values())


@pytest.mark.parametrize("name", NO_DOOR)
def test_no_closed_door_on_the_other_real_scans(
    by_name: dict[str, dict[str, Any]], name: str
) -> None:
    r = by_name[name]
    assert r["closed_door"] is False
    assert r["doors"] == []


@pytest.mark.parametrize("name", ("office1", *NO_DOOR))
def test_report_has_the_conventions_keys(by_name: dict[str, dict[str, Any]], name: str) -> None:
    r = by_name[name]
    assert set(r) >= REPORT_KEYS
    assert r["file"] == str(REAL / f"{name}.pcd")
    assert isinstance(r["closed_door"], bool)
    assert isinstance(r["heading_deg"], float) and -180.0 <= r["heading_deg"] <= 180.0
    assert r["heading_source"] == "estimated"  # their sidecars give no heading
    assert isinstance(r["rules"], list)
    timings = r["timings_ms"]
    assert "total" in timings and all(v >= 0 for v in timings.values())
    stages = [v for k, v in timings.items() if k != "total"]
    assert stages and timings["total"] >= max(stages)


# --------------------------------------------------------------------------------------------
# inputs: several paths, folders, bad files among good ones


def test_expand_paths_keeps_order_and_expands_folders(tmp_path: Path) -> None:
    for name in ("b.pcd", "a.PLY", "c.npz", "d.xyz", "a.json", "notes.txt"):
        (tmp_path / name).write_bytes(b"")
    (tmp_path / "sub.pcd").mkdir()  # a folder named like a scan is not a scan
    given = [str(tmp_path / "zz.pcd"), str(tmp_path)]
    assert expand_paths(given) == [
        tmp_path / "zz.pcd",  # a file is passed on as given, even a missing one
        tmp_path / "a.PLY",
        tmp_path / "b.pcd",
        tmp_path / "c.npz",
        tmp_path / "d.xyz",
    ]


def test_bad_inputs_among_good_ones(tmp_path: Path) -> None:
    empty = tmp_path / "empty.pcd"
    empty.write_bytes(b"")
    text = tmp_path / "readme.txt"
    text.write_text("hello\n", encoding="utf-8")
    missing = tmp_path / "missing.pcd"
    noise = tmp_path / "noise.pcd"
    noise.write_bytes(bytes(range(256)) * 8)
    argv = [
        str(empty),
        str(REAL / "capture0001.pcd"),
        str(text),
        str(missing),
        str(noise),
        str(OFFICE),
    ]
    code, out, err = run(["detect", "--json", *argv])
    assert code == 2
    assert "Traceback" not in err
    # several paths in one call: the good ones are processed, in the order given
    assert [(r["file"], r["closed_door"]) for r in reports(out)] == [
        (str(REAL / "capture0001.pcd"), False),
        (str(OFFICE), True),
    ]
    assert err.splitlines() == [
        f"rbcdd: {empty}: file is empty",
        f"rbcdd: {text}: unsupported file type .txt; use .pcd, .ply, .xyz, .npz",
        f"rbcdd: {missing}: no such file",
        f"rbcdd: {noise}: not a PCD file",
    ]


def test_human_output(tmp_path: Path) -> None:
    code, out, err = run(["detect", str(OFFICE)])
    assert code == 0 and err == ""
    lines = out.splitlines()
    assert lines[0] == f"{OFFICE}: CLOSED DOOR"
    assert any(line.strip().startswith("door at (") and " m x " in line for line in lines)
    assert "(estimated)" in lines[-1] and lines[-1].rstrip().endswith(" ms")
    # what loading and alignment did, as in the JSON's notes
    (r,) = reports(run(["detect", "--json", str(OFFICE)])[1])
    assert r["notes"] and [f"  note: {n}" for n in r["notes"]] == [
        line for line in lines if line.startswith("  note: ")
    ]
    assert "estimated: width" in out  # the size is the nominal one within what was seen


def test_an_optical_capture_read_as_body_frame_gets_a_note(tmp_path: Path) -> None:
    shutil.copy(OFFICE, tmp_path / "office.pcd")  # without its sidecar's "frame": "optical"
    _, out, _ = run(["detect", "--json", str(tmp_path / "office.pcd")])
    (r,) = reports(out)
    assert any("optical frame" in n for n in r["notes"])
    _, out, _ = run(["detect", "--json", "--frame", "optical", str(tmp_path / "office.pcd")])
    (r,) = reports(out)
    assert r["closed_door"] and not any("optical frame" in n for n in r["notes"])


# --------------------------------------------------------------------------------------------
# options


def test_cli_heading_is_reported_as_cli() -> None:
    code, out, _ = run(["detect", "--json", "--heading", "20", str(REAL / "capture0001.pcd")])
    assert code == 0
    (r,) = reports(out)
    assert r["heading_source"] == "cli"


def test_sidecar_heading_is_reported_as_sidecar(tmp_path: Path) -> None:
    shutil.copy(REAL / "capture0005.pcd", tmp_path / "c.pcd")
    (tmp_path / "c.json").write_text('{"frame": "optical", "heading_deg": 22.0}', encoding="utf-8")
    code, out, _ = run(["detect", "--json", str(tmp_path / "c.pcd")])
    assert code == 0
    (r,) = reports(out)
    assert r["heading_source"] == "sidecar"


@pytest.mark.parametrize("heading", ["nan", "inf", "-inf", "NaN", "north"])
def test_non_finite_heading_is_refused(capsys: pytest.CaptureFixture[str], heading: str) -> None:
    with pytest.raises(SystemExit) as exc:
        main(["detect", f"--heading={heading}", str(OFFICE)])  # "=": "-inf" is not an option
    assert exc.value.code == 2
    out, err = capsys.readouterr()
    assert out == "" and "Traceback" not in err
    expected = (
        "not a number" if heading == "north" else "heading must be a finite number of degrees"
    )
    assert f"argument --heading: {expected}" in err


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ("[rules\ndoor_width_m = 1.0\n", "not valid TOML"),
        ("[rules]\ndoor_widht_m = 1.0\n", "unknown parameter rules.door_widht_m"),
        ("[rules]\ndoor_width_m = 'wide'\n", "rules.door_width_m must be a number in [0.1, 5.0]"),
        ("[segmentation]\n", "unknown section [segmentation]"),
    ],
)
def test_bad_params_file(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], text: str, message: str
) -> None:
    path = tmp_path / "bad.toml"
    path.write_text(text, encoding="utf-8")
    code = main(["detect", "--json", "--params", str(path), str(OFFICE)])
    out, err = capsys.readouterr()
    assert code == 2 and out == ""
    lines = err.splitlines()
    assert len(lines) == 1 and lines[0].startswith(f"rbcdd: {path}: ") and message in lines[0]


def test_missing_params_file(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    code = main(["detect", "--params", str(tmp_path / "none.toml"), str(OFFICE)])
    out, err = capsys.readouterr()
    assert code == 2 and out == ""
    assert (
        err
        == f"rbcdd: {tmp_path / 'none.toml'}: cannot read parameters: No such file or directory\n"
    )


def test_params_file_is_applied(tmp_path: Path) -> None:
    # no plane of office1 has 100000 points: with that as the least a door may have, none is one
    path = tmp_path / "strict.toml"
    path.write_text(Params().replace("rules.min_door_points", 100000).to_toml(), encoding="utf-8")
    code, out, _ = run(["detect", "--json", "--params", str(path), str(OFFICE)])
    assert code == 0
    (r,) = reports(out)
    assert r["closed_door"] is False and r["doors"] == []


def test_frame_option_against_the_sidecar(
    tmp_path: Path, by_name: dict[str, dict[str, Any]]
) -> None:
    bare = tmp_path / "office_no_sidecar.pcd"
    shutil.copy(OFFICE, bare)
    code, out, _ = run(["detect", "--json", "--frame", "optical", str(bare)])
    assert code == 0
    (given,) = reports(out)
    from_sidecar = by_name["office1"]
    # --frame optical on a bare copy is the same as the sidecar's frame: the same doors, reported
    # in the same (optical) coordinates
    assert given["closed_door"] is True
    assert given["doors"] == from_sidecar["doors"]
    assert given["heading_deg"] == from_sidecar["heading_deg"]
    # read as body frame (the default without a sidecar, or --frame body over the sidecar's
    # word) the walls are the floor and ceiling: no door
    code, out, _ = run(["detect", "--json", str(bare)])
    code_b, out_b, _ = run(["detect", "--json", "--frame", "body", str(OFFICE)])
    assert code == code_b == 0
    (bare_body,) = reports(out)
    (forced_body,) = reports(out_b)
    assert bare_body["closed_door"] is False and forced_body["closed_door"] is False
    assert bare_body["doors"] == forced_body["doors"] == []


def test_bad_frame_option(capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit) as exc:
        main(["detect", "--frame", "camera", str(OFFICE)])
    assert exc.value.code == 2
    assert "argument --frame: invalid choice: 'camera'" in capsys.readouterr().err


# --------------------------------------------------------------------------------------------
# the real console script


def test_console_script_end_to_end(tmp_path: Path) -> None:
    assert RBCDD.is_file(), f"console script not installed at {RBCDD}"
    bad = tmp_path / "bad.pcd"
    bad.write_text("VERSION 0.7\nFIELDS x y z\n", encoding="ascii")
    proc = subprocess.run(
        [str(RBCDD), "detect", "--json", str(OFFICE), str(bad)],
        capture_output=True,
        text=True,
        timeout=120,
        cwd=tmp_path,
    )
    assert proc.returncode == 2
    assert "Traceback" not in proc.stderr
    assert proc.stderr.splitlines() == [f"rbcdd: {bad}: PCD header is incomplete (no DATA line)"]
    (r,) = reports(proc.stdout)
    assert r["file"] == str(OFFICE) and r["closed_door"] is True
    assert set(r) >= REPORT_KEYS and r["doors"] and set(r["doors"][0]) >= DOOR_KEYS
