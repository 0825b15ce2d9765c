"""Reliability probes: the bad-input corpus and the hostile inputs, and how each ended.

Run with ``python -m benchmarks.reliability`` (a minute or two). It prints, as markdown:

- the bad-input corpus (``benchmarks/bad_inputs.py``) through ``rbcdd detect`` in one call,
  each file's outcome (the 20-million-point cloud and the decompression bomb included, with
  their time and the process's peak memory);
- the same corpus uploaded to the debugger (in this process), each upload's notification or
  verdict, and whether the previous scan stayed on screen;
- the hostile probes: a parameter file and a sidecar nested 100,000 deep, a 5,000-digit
  heading, a 300 MB sidecar, an upload that declares 10 bytes and sends 8 MB, a report whose
  record has the wrong shape, a report naming files it may not open, a symbolic link loop.

``docs/reliability.md`` shows its output.
"""

from __future__ import annotations

import contextlib
import io
import json
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from types import SimpleNamespace
from typing import Any

ROOT = Path(__file__).resolve().parent.parent
RBCDD = Path(sys.executable).parent / "rbcdd"
OFFICE = ROOT / "assets" / "real" / "office1.pcd"


def _timed(argv: list[str]) -> tuple[subprocess.CompletedProcess[str], float, float]:
    """Run a command; its result, wall time (s) and peak resident memory (MB)."""
    probe = (
        "import resource, subprocess, sys, time\n"
        "t0 = time.perf_counter()\n"
        "p = subprocess.run(sys.argv[1:], capture_output=True, text=True)\n"
        "dt = time.perf_counter() - t0\n"
        "peak = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss / 1024\n"
        "sys.stdout.write(f'{p.returncode} {dt:.3f} {peak:.0f}\\n' + p.stdout)\n"
        "sys.stderr.write(p.stderr)\n"
    )
    proc = subprocess.run([sys.executable, "-c", probe, *argv], capture_output=True, text=True)
    head, _, rest = proc.stdout.partition("\n")
    code, dt, peak = head.split()
    return subprocess.CompletedProcess(argv, int(code), rest, proc.stderr), float(dt), float(peak)


def _cell(text: str) -> str:
    return text.replace("|", "/").replace("\n", " ").strip()


def cli_table(folder: Path) -> list[str]:
    """The corpus (with the slow cases) through one ``rbcdd detect --json`` call."""
    from benchmarks.bad_inputs import make_corpus, write_decompression_bomb

    cases = make_corpus(folder, include_slow=True)
    paths = [str(c.path(folder)) for c in cases]
    proc, dt, peak = _timed([str(RBCDD), "detect", "--json", *paths, str(OFFICE)])
    lines = proc.stderr.splitlines()
    verdicts = {json.loads(v)["file"]: json.loads(v) for v in proc.stdout.splitlines()}
    rows = ["| file | what | how it ended |", "|---|---|---|"]
    for case, path in zip(cases, paths, strict=True):
        mine = [ln for ln in lines if ln.startswith(f"rbcdd: {path}: ")]
        if mine:
            ended = "refused: " + mine[0].split(": ", 2)[2]
        else:
            v = verdicts[path]
            ended = "verdict: " + ("closed door" if v["closed_door"] else "no closed door")
            notes = [n for n in v["notes"] if case.note and case.note in n]
            ended += f" ({notes[0]})" if notes else ""
        rows.append(f"| `{case.name}` | {_cell(case.what)} | {_cell(ended)} |")
    good = verdicts.get(str(OFFICE))
    rows.append(
        f"| `office1.pcd` | a good scan after them | verdict: "
        f"{'closed door' if good and good['closed_door'] else 'no closed door'} |"
    )
    out = [
        f"`rbcdd detect --json` on the {len(cases)} files and a good scan, in one call: exit "
        f"status {proc.returncode}, {len(lines)} lines on stderr, "
        f"{'a traceback' if 'Traceback' in proc.stderr else 'no traceback'}; "
        f"{dt:.1f} s, peak memory {peak:.0f} MB (the 20-million-point cloud's).",
        "",
        *rows,
    ]
    bomb = write_decompression_bomb(folder / "bomb.pcd")
    proc, dt, peak = _timed([str(RBCDD), "detect", str(bomb)])
    out += [
        "",
        f"The decompression bomb (`bomb.pcd`, {bomb.stat().st_size / 2**20:.1f} MB: 20 million "
        "points of 76 bytes, 1.52 GB decoded): exit status "
        f"{proc.returncode} in {dt:.2f} s, peak memory {peak:.0f} MB: "
        f"`{_cell(proc.stderr).replace(str(folder) + '/', '')}`",
    ]
    return out


def _upload(name: str, content: bytes) -> Any:
    import viser

    return SimpleNamespace(target=SimpleNamespace(value=viser.UploadedFile(name, content)))


def upload_table(folder: Path) -> list[str]:
    """The corpus (without the slow cases) uploaded to the debugger, one file after another."""
    from app.main import serve
    from benchmarks.bad_inputs import make_corpus

    cases = make_corpus(folder / "uploads")
    with contextlib.redirect_stdout(io.StringIO()):
        handle = serve(str(OFFICE), port=0, block=False)
    app = handle.app
    rows = ["| file | how it ended | previous scan kept |", "|---|---|---|"]
    try:
        app.wait_idle(60)
        for case in cases:
            before, n = app.shown, len(app.notices)
            app._scan_uploaded(_upload(case.name, case.path(folder / "uploads").read_bytes()))
            app.wait_idle(60)
            new = app.notices[n:]
            if app.shown is before:
                ended = "refused: " + (_cell(new[-1].body) if new else "(no notification)")
            else:
                ended = "verdict: " + (
                    "closed door" if app.shown and app.shown.result.decision.closed_door else
                    "no closed door"
                )  # fmt: skip
                app.load_source(app._sources["office1.pcd"])
                app.wait_idle(60)
            rows.append(f"| `{case.name}` | {ended} | {'yes' if ended[0] == 'r' else '–'} |")
    finally:
        with contextlib.redirect_stdout(io.StringIO()):
            handle.stop()
    refused = sum(1 for r in rows[2:] if "| refused" in r)
    return [
        f"The same {len(cases)} files uploaded to the debugger: {refused} refused with a "
        "notification naming the file and the problem while the previous scan stayed on "
        f"screen, {len(cases) - refused} given a verdict (an upload carries no sidecar).",
        "",
        *rows,
    ]


def probe_table(folder: Path) -> list[str]:
    """The hostile probes, each with how it ended."""
    rows = ["| probe | how it ended |", "|---|---|"]
    deep = folder / "deep.toml"
    deep.write_text("[rules]\nwidth_tol_m = " + "[" * 100_000 + "]" * 100_000)
    scan = folder / "scan.pcd"
    scan.write_bytes(OFFICE.read_bytes())
    proc, dt, _ = _timed([str(RBCDD), "detect", "--params", str(deep), str(scan)])
    rows.append(
        f"| `rbcdd detect --params deep.toml` (nested 100,000 deep) | exit {proc.returncode}: "
        f"`{_cell(proc.stderr).replace(str(folder) + '/', '')}` |"
    )
    for what, text in (
        ("a sidecar nested 100,000 deep", '{"a": ' + "[" * 100_000 + "]" * 100_000 + "}"),
        ("a sidecar whose `heading_deg` has 5,000 digits", '{"heading_deg": ' + "1" * 5000 + "}"),
    ):
        (folder / "scan.json").write_text(text)
        proc, _, _ = _timed([str(RBCDD), "detect", str(scan)])
        rows.append(
            f"| {what} | exit {proc.returncode}: "
            f"`{_cell(proc.stderr).replace(str(folder) + '/', '')}` |"
        )
    with (folder / "scan.json").open("wb") as fh:
        fh.truncate(300 * 2**20)
    proc, dt, peak = _timed([str(RBCDD), "detect", str(scan)])
    rows.append(
        f"| a 300 MB sidecar | exit {proc.returncode} in {dt:.2f} s, peak {peak:.0f} MB: "
        f"`{_cell(proc.stderr).replace(str(folder) + '/', '')}` |"
    )
    (folder / "scan.json").unlink()
    loop = folder / "loop.pcd"
    loop.symlink_to(loop)
    proc, _, _ = _timed([str(RBCDD), "detect", str(loop)])
    rows.append(
        f"| a symbolic link loop | exit {proc.returncode}: "
        f"`{_cell(proc.stderr).replace(str(folder) + '/', '')}` |"
    )
    rows += _app_probes(folder)
    return rows


def _app_probes(folder: Path) -> list[str]:
    from raw_client import PART, RawClient, start_upload, until, upload_part

    from app.main import serve
    from rbcdd.eval import EvalRecord, EvalReport, Truth

    with contextlib.redirect_stdout(io.StringIO()), contextlib.redirect_stderr(io.StringIO()):
        handle = serve(str(OFFICE), port=0, block=False, max_upload_mb=1.0)
    app, rows = handle.app, []
    try:
        app.wait_idle(60)
        states = handle.server.gui._current_file_upload_states
        client = RawClient(handle.server)
        before = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
        t0 = time.perf_counter()
        client.send(start_upload(app.upload._impl.uuid, "liar", 10, 2000, "small.pcd"))
        until(lambda: "liar" in states)
        for i in range(16):
            client.send(upload_part(app.upload._impl.uuid, "liar", i, b"\0" * PART))
        until(lambda: "liar" not in states)
        dt = time.perf_counter() - t0
        client.close()
        after = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
        rows.append(
            "| an upload declaring 10 bytes that sends 8 MB (a raw websocket client, "
            f"`--max-upload-mb 1`) | stopped at its first part ({dt:.2f} s), its parts freed; "
            f"peak memory {before:.0f} MB before, {after:.0f} MB after: "
            f"`{_cell(app.notices[-1].body)}` |"
        )
        record = EvalRecord(0, "x", None, Truth("closed", True), predicted_closed=False)
        data = EvalReport(records=(record,)).to_json()
        data["records"][0]["name"] = {"state": "closed", "index": 3}
        app.failures.load_report(json.dumps(data).encode(), "odd.json", None)
        rows.append(f"| a report whose record's name is an object | `{app.notices[-1].title}: "
                    f"{_cell(app.notices[-1].body)}` |")  # fmt: skip
        for file in ("/etc/hostname", "missing.pcd"):
            rec = EvalRecord(0, "x", file, Truth("closed", True), predicted_closed=False)
            content = json.dumps(EvalReport(records=(rec,)).to_json()).encode()
            app.failures.load_report(content, "paths.json", None)
            app.failures.open_wrong(app.failures.report.wrong[0])  # type: ignore[union-attr]
            app.wait_idle(60)
            rows.append(
                f"| a report naming `{file}` | `{app.notices[-1].title}: "
                f"{_cell(app.notices[-1].body)}` |"
            )
    finally:
        with contextlib.redirect_stdout(io.StringIO()):
            handle.stop()
    return rows


def main(argv: list[str] | None = None) -> int:
    del argv
    sys.path.insert(0, str(ROOT))
    sys.path.insert(0, str(ROOT / "tests"))  # the raw websocket client
    with tempfile.TemporaryDirectory(prefix="rbcdd-reliability-") as tmp:
        folder = Path(tmp)
        print("\n".join(cli_table(folder / "cli")))
        print()
        print("\n".join(upload_table(folder)))
        print()
        (folder / "probes").mkdir()
        print("\n".join(probe_table(folder / "probes")))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
