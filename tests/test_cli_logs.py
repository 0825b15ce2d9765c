"""End-to-end tests of robot logs on the command line: ``rbcdd detect LOG``, ``rbcdd info LOG``
and ``rbcdd generate drive``, through ``rbcdd.cli.main`` as users call it."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from logs import hand_bag, record
from test_cli_detect import REPORT_KEYS, run

from rbcdd.io.depth import write_depth_png


@pytest.fixture(scope="module")
def bag(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return record(tmp_path_factory.mktemp("cli_bag"), "ros1", "points", frames=5)[0]


def _lines(stdout: str) -> list[dict[str, object]]:
    return [json.loads(line) for line in stdout.splitlines()]


def test_detect_on_a_bag_gives_one_line_per_frame_in_order(bag: Path) -> None:
    code, out, err = run(["detect", "--json", str(bag), "--heading-frame", "map"])
    assert code == 0, err
    reports = _lines(out)
    assert [r["frame"] for r in reports] == [0, 1, 2, 3, 4]
    for r in reports:
        assert REPORT_KEYS <= set(r) and {"frame", "stamp_ns", "topic"} <= set(r)
        assert r["topic"] == "/camera/depth/points" and r["file"] == str(bag)
        assert r["heading_source"] == "tf"
    stamps = [r["stamp_ns"] for r in reports]
    assert stamps == sorted(stamps) and len(set(stamps)) == 5


def _without_timings(r: dict[str, object]) -> dict[str, object]:
    return {k: v for k, v in r.items() if k != "timings_ms"}


def test_two_workers_give_the_same_lines(bag: Path) -> None:
    _, one, _ = run(["detect", "--json", str(bag), "--every", "2"])
    code, two, err = run(["detect", "--json", str(bag), "--every", "2", "--workers", "2"])
    assert code == 0, err
    assert [_without_timings(r) for r in _lines(two)] == [_without_timings(r) for r in _lines(one)]
    assert [r["frame"] for r in _lines(two)] == [0, 2, 4]


def test_workers_read_large_frames_from_shared_memory_and_leave_none_behind(
    bag: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    import rbcdd.parallel

    def blocks() -> set[str]:
        return {p.name for p in Path("/dev/shm").glob("psm_*")}

    before = blocks()
    monkeypatch.setattr(rbcdd.parallel, "SHARED_MIN_BYTES", 0)  # every frame through it
    _, one, _ = run(["detect", "--json", str(bag)])
    code, two, err = run(["detect", "--json", str(bag), "--workers", "2"])
    assert code == 0 and err == ""
    assert [_without_timings(r) for r in _lines(two)] == [_without_timings(r) for r in _lines(one)]
    assert blocks() <= before


def test_a_cut_bag_reports_the_frames_before_then_one_error_line(bag: Path, tmp_path: Path) -> None:
    cut = tmp_path / "cut.bag"
    data = bag.read_bytes()
    cut.write_bytes(data[: int(len(data) * 0.85)])
    code, out, err = run(["detect", "--json", str(cut)])
    assert code == 2
    frames = [r["frame"] for r in _lines(out)]
    assert 0 < len(frames) < 5 and frames == list(range(len(frames)))
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith(f"rbcdd: {cut}: the bag is damaged after")
    # with workers, the frames in flight when the damage is met are reported too
    code, two, err_two = run(["detect", "--json", str(cut), "--workers", "2"])
    assert code == 2 and err_two == err
    assert [_without_timings(r) for r in _lines(two)] == [_without_timings(r) for r in _lines(out)]


def test_several_depth_topics_and_none_chosen_is_status_2_with_the_list(tmp_path: Path) -> None:
    two = hand_bag(tmp_path / "two", {"/a/points": "points", "/b/points": "points"})
    code, out, err = run(["detect", str(two)])
    assert code == 2 and not out
    assert "choose one with --topic: /a/points (PointCloud2, 3), /b/points (PointCloud2, 3)" in err
    code, out, err = run(["detect", "--json", str(two), "--topic", "/b/points"])
    assert code == 0 and {r["topic"] for r in _lines(out)} == {"/b/points"}


def test_info_lists_topics_types_counts_and_what_is_readable(bag: Path, tmp_path: Path) -> None:
    code, out, err = run(["info", str(bag)])
    assert code == 0, err
    assert "/camera/depth/points" in out and "depth, readable" in out and "/odom" in out
    assert "transform frames: base_link, camera_depth_optical_frame, camera_link, map, odom" in out
    code, out, _ = run(["info", "--json", str(bag)])
    data = json.loads(out)
    topics = {t["name"]: t for t in data["topics"]}
    assert (
        topics["/camera/depth/points"]["readable"] and topics["/camera/depth/points"]["count"] == 5
    )
    noinfo = hand_bag(tmp_path / "noinfo", {"/cam/depth/image_raw": "image"})
    code, out, err = run(["info", str(noinfo)])
    assert code == 2 and "no sensor_msgs/CameraInfo in /cam/depth" in out


def test_generate_drive_writes_a_bag_and_its_truth(tmp_path: Path) -> None:
    code, out, err = run(
        [
            "generate",
            "drive",
            str(tmp_path / "d"),
            "--format",
            "mcap",
            "--frames",
            "2",
            "--seed",
            "3",
        ]
    )
    assert code == 0, err
    assert "Wrote" in out and (tmp_path / "d" / "metadata.yaml").is_file()
    truth = json.loads((tmp_path / "d.json").read_text())
    assert truth["kind"] == "drive" and len(truth["frames"]) == 2 and truth["format"] == "mcap"
    assert {d["state"] for d in truth["doors"]} <= {"closed", "open", "half_open", "niche", "wall"}
    code, _, err = run(["generate", "drive", str(tmp_path / "d"), "--format", "mcap"])
    assert code == 2 and "exists already" in err


def _depth_folder(folder: Path, n: int = 3) -> Path:
    folder.mkdir()
    depth = np.full((60, 80), 2.0, dtype=np.float32)
    depth[:, 30:50] = 2.1
    for i in range(n):
        write_depth_png(folder / f"{i:04d}.png", depth)
    return folder


def test_a_folder_of_depth_pngs_needs_its_intrinsics(tmp_path: Path) -> None:
    folder = _depth_folder(tmp_path / "pngs")
    code, out, err = run(["detect", str(folder)])
    assert code == 2 and "give --intrinsics fx,fy,cx,cy or --camera-info" in err
    code, out, err = run(["detect", "--json", str(folder), "--intrinsics", "70,70,39.5,29.5"])
    assert code == 0, err
    reports = _lines(out)
    assert [r["frame"] for r in reports] == [0, 1, 2] and reports[0]["topic"] == "depth"


def test_a_depth_image_that_will_not_decode_in_a_worker_has_its_error_and_the_rest_go_on(
    tmp_path: Path,
) -> None:
    folder = _depth_folder(tmp_path / "pngs")
    (folder / "0001.png").write_bytes(b"\x89PNG\r\n\x1a\n" + b"cut short")
    args = ["detect", "--json", str(folder), "--intrinsics", "70,70,39.5,29.5"]
    code, one, err_one = run(args)
    code_two, two, err_two = run([*args, "--workers", "2"])
    assert code == code_two != 0
    assert [r["frame"] for r in _lines(two)] == [0, 2]
    assert [_without_timings(r) for r in _lines(two)] == [_without_timings(r) for r in _lines(one)]
    assert "frame 1 of depth: 0001.png:" in err_two and err_two == err_one


def test_a_tum_folder_is_recognised_with_its_colour(tmp_path: Path) -> None:
    from PIL import Image

    root = tmp_path / "tum"
    (root / "depth").mkdir(parents=True)
    (root / "rgb").mkdir()
    depth = np.full((480, 640), 2.0, dtype=np.float32)
    lines, rgb_lines = ["# depth maps"], ["# color images"]
    for i in range(2):
        t = 1305031102.0 + i / 30
        write_depth_png(root / "depth" / f"{t:.6f}.png", depth, scale=5000.0)
        Image.fromarray(np.full((480, 640, 3), 100, np.uint8)).save(root / "rgb" / f"{t:.6f}.png")
        lines.append(f"{t:.6f} depth/{t:.6f}.png")
        rgb_lines.append(f"{t + 0.004:.6f} rgb/{t:.6f}.png")
    (root / "depth.txt").write_text("\n".join(lines) + "\n")
    (root / "rgb.txt").write_text("\n".join(rgb_lines) + "\n")
    code, out, err = run(["detect", "--json", str(root)])
    assert code == 0, err
    reports = _lines(out)
    assert [r["frame"] for r in reports] == [0, 1]
    assert reports[1]["stamp_ns"] - reports[0]["stamp_ns"] == pytest.approx(33_333_333, abs=2_000)
