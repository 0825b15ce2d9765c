"""``rbcdd detect`` on the whole bad-input corpus (benchmarks/bad_inputs.py) plus a good scan,
at once.

Every bad file gives one line on stderr naming it and its problem, the odd-but-valid ones and the
good scan give their JSON report, nothing prints a traceback, the exit status is 2, and the run
ends (a subprocess with a timeout, so a hang fails the test).
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

from benchmarks.bad_inputs import HUGE_POINTS, Case, make_corpus, pcd_header
from rbcdd.errors import ScanError
from rbcdd.io import load_scan
from rbcdd.io.arrays import MAX_WORKING_POINTS

ROOT = Path(__file__).resolve().parents[1]
GOOD = ROOT / "assets" / "real" / "office1.pcd"
RBCDD = Path(sys.executable).parent / "rbcdd"


def detect_all(cases: list[Case], folder: Path, timeout: float) -> subprocess.CompletedProcess[str]:
    inputs = [str(c.path(folder)) for c in cases] + [str(GOOD)]  # the good scan comes last
    return subprocess.run(
        [str(RBCDD), "detect", "--json", *inputs],
        capture_output=True,
        text=True,
        timeout=timeout,
        cwd=folder,
    )


def check_outcomes(cases: list[Case], folder: Path, proc: subprocess.CompletedProcess[str]) -> None:
    assert proc.returncode == 2, proc.stderr[-2000:]
    assert "Traceback" not in proc.stderr, proc.stderr[-2000:]
    assert "Warning" not in proc.stderr, proc.stderr[-2000:]
    err_lines = proc.stderr.splitlines()
    reports = [json.loads(line) for line in proc.stdout.splitlines()]
    by_file = {r["file"]: r for r in reports}
    assert len(by_file) == len(reports), "one report per input"

    errors = [c for c in cases if c.expect == "error"]
    verdicts = [c for c in cases if c.expect == "verdict"]
    assert len(err_lines) == len(errors), "exactly one stderr line per bad file"
    for case in errors:
        path = str(case.path(folder))
        mine = [line for line in err_lines if line.startswith(f"rbcdd: {path}: ")]
        assert len(mine) == 1, (case.name, err_lines)
        assert case.message in mine[0], (case.name, mine[0])
        assert path not in by_file
    for case in verdicts:
        report = by_file[str(case.path(folder))]
        assert isinstance(report["closed_door"], bool)
        if case.closed_door is not None:
            assert report["closed_door"] is case.closed_door, case.name
        if case.note:
            assert any(case.note in n for n in report["notes"]), (case.name, report["notes"])
    # the good scan, given last, is still processed after every failure before it
    assert reports[-1]["file"] == str(GOOD)
    assert reports[-1]["closed_door"] is True
    assert [r["file"] for r in reports] == [str(c.path(folder)) for c in verdicts] + [str(GOOD)]


def test_corpus_cases_are_well_formed(tmp_path: Path) -> None:
    cases = make_corpus(tmp_path)
    names = [c.name for c in cases]
    assert len(names) == len(set(names))
    for case in cases:
        assert case.expect in ("error", "verdict"), case
        assert case.path(tmp_path).is_file() and case.what, case
        assert (case.message != "") == (case.expect == "error"), case
        assert not case.slow
        for extra in case.extra:
            assert (tmp_path / extra).is_file()
    # the corpus is made in code and is the same every time
    again = tmp_path / "again"
    make_corpus(again)
    for case in cases:
        assert case.path(again).read_bytes() == case.path(tmp_path).read_bytes(), case.name


def test_each_case_through_load_scan(tmp_path: Path) -> None:
    # the library gives the same outcome the CLI prints, for the app's upload path too
    for case in make_corpus(tmp_path):
        if case.expect == "error":
            with pytest.raises(ScanError) as err:
                load_scan(case.path(tmp_path))
            assert case.message in str(err.value), case.name
        else:
            scan = load_scan(case.path(tmp_path))
            if case.note:
                assert any(case.note in n for n in scan.notes), (case.name, scan.notes)


def test_detect_on_the_whole_corpus_in_one_call(tmp_path: Path) -> None:
    cases = make_corpus(tmp_path)
    check_outcomes(cases, tmp_path, detect_all(cases, tmp_path, timeout=120))


@pytest.mark.slow
def test_detect_on_the_whole_corpus_with_twenty_million_points(tmp_path: Path) -> None:
    cases = make_corpus(tmp_path, include_slow=True)
    (huge,) = [c for c in cases if c.slow]
    assert huge.path(tmp_path).stat().st_size == len(pcd_header(HUGE_POINTS)) + HUGE_POINTS * 12
    assert str(MAX_WORKING_POINTS) in huge.note  # the message names the working limit
    try:
        check_outcomes(cases, tmp_path, detect_all(cases, tmp_path, timeout=300))
    finally:
        huge.path(tmp_path).unlink()  # 240 MB: do not leave it among pytest's kept temp dirs


def test_script_makes_the_corpus(tmp_path: Path) -> None:
    proc = subprocess.run(
        [sys.executable, "-m", "benchmarks.bad_inputs", str(tmp_path / "corpus")],
        cwd=Path(__file__).resolve().parents[1],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert proc.returncode == 0, proc.stderr
    cases = make_corpus(tmp_path / "expected")
    listed = [line.split()[0] for line in proc.stdout.splitlines()]
    assert listed == [c.name for c in cases]
    for case in cases:
        assert (tmp_path / "corpus" / case.name).is_file()


def test_the_decompression_bomb_is_refused_in_bounded_memory(tmp_path: Path) -> None:
    """The 17 MB PCD that inflates to 1.52 GB: one line naming it, exit 2, and the process
    never holds anything near that (its peak resident memory stays under 1 GB)."""
    from benchmarks.bad_inputs import write_decompression_bomb

    bomb = write_decompression_bomb(tmp_path / "bomb.pcd")
    probe = (
        "import resource, subprocess, sys\n"
        "p = subprocess.run(sys.argv[1:], capture_output=True, text=True)\n"
        "peak_kb = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss\n"
        "print(p.returncode, peak_kb)\n"
        "sys.stderr.write(p.stderr)\n"
    )
    proc = subprocess.run(
        [sys.executable, "-c", probe, str(RBCDD), "detect", str(bomb)],
        capture_output=True,
        text=True,
        timeout=120,
    )
    code, peak_kb = (int(v) for v in proc.stdout.split())
    assert code == 2
    assert proc.stderr.count("\n") == 1 and "need 1450 MiB to decode" in proc.stderr
    assert "Traceback" not in proc.stderr
    assert peak_kb < 1024 * 1024, f"peak resident memory {peak_kb / 1024:.0f} MB"
