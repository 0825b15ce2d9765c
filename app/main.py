"""Starting the debugger: ``rbcdd app [SCAN | DIR]`` (or ``python -m app``).

:func:`serve` resolves what the command line names (:func:`resolve_source`), binds the viser
server (127.0.0.1 unless told otherwise, with a warning beyond loopback), builds the session
(:class:`app.server.DebuggerApp`) and returns an :class:`AppHandle`, or serves until Ctrl-C.
"""

from __future__ import annotations

import argparse
import ipaddress
import sys
import time
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import viser

from app.server import DEFAULT_MAX_UPLOAD_MB, DebuggerApp
from app.sources import (
    ASSETS_DIR,
    ScanSource,
    bundled_scans,
    default_scan,
    file_source,
    scan_files,
    unique_labels,
)
from app.timeline import LogSession, open_session
from rbcdd.errors import ParamError, ScanError
from rbcdd.io import SCAN_SUFFIXES


@dataclass
class AppHandle:
    """A running debugger.

    Attributes
    ----------
    server : the viser server.
    app : the session (state, worker, layers).
    port : the port actually bound (viser moves on when the asked one is taken).
    url : where to point a browser.
    """

    server: viser.ViserServer
    app: DebuggerApp
    port: int
    url: str
    _stopped: bool = False

    def stop(self) -> None:
        """Stop the worker and the server, and release their threads."""
        if self._stopped:
            return
        self._stopped = True
        self.app.close()
        self.server.stop()


def _is_loopback(host: str) -> bool:
    if host == "localhost":
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False


def exposure_warning(host: str, port: int, folder: Path | None) -> str | None:
    """The warning printed when the server listens beyond loopback (None on loopback)."""
    if _is_loopback(host):
        return None
    where = f"the scans in {folder}" if folder else "the scans it serves"
    return (
        f"warning: listening on {host}: anyone who can reach port {port} can read {where} "
        "and upload files to this machine"
    )


def resolve_source(
    source: str | Path | None,
) -> tuple[list[Path], ScanSource, Path | None, LogSession | None]:
    """The scan list, the first scan, the served folder and the log (if the source is one) for
    a command-line source.

    A folder is served with its scans; a file is served with its own folder (so its sidecar,
    and the scans beside it, can be read), first in the list; nothing above that folder. A
    robot log (a bag, a folder of depth images) opens in the Timeline tab on its first frame.
    With no source, the bundled scans are listed and only ``assets/`` is served.

    Raises
    ------
    ScanError : the path does not exist, a folder holds no scan, or a log cannot be read.
    """
    from rbcdd.io.logs import is_log

    bundled = bundled_scans()
    if source is None:
        first = default_scan()
        if first is None:
            raise ScanError(f"no bundled scan under {ASSETS_DIR}; give a scan file or folder")
        return bundled, file_source(first), None, None
    p = Path(source)
    if is_log(p):
        session = open_session(p)
        folder = p if p.is_dir() else p.parent
        return bundled, session.source(0), folder, session
    if p.is_dir():
        found = scan_files(p)
        if not found:
            raise ScanError(f"{p}: no scan files ({', '.join(SCAN_SUFFIXES)}) in this folder")
        labels = unique_labels(found)
        first_label = next(iter(labels))
        return found, file_source(labels[first_label], label=first_label), p, None
    if not p.is_file():
        raise ScanError(f"{p}: no such file or folder")
    folder = p.parent
    beside = [q for q in scan_files(folder) if q.name != p.name]
    return [p, *beside], file_source(p), folder, None


def serve(
    source: str | None,
    host: str = "127.0.0.1",
    port: int = 8080,
    block: bool = True,
    eval_report: str | None = None,
    max_upload_mb: float = DEFAULT_MAX_UPLOAD_MB,
) -> AppHandle:
    """Start the debugger.

    Parameters
    ----------
    source : a scan file, a folder of scans, or None for the bundled default scan.
    host : interface to bind; anything but loopback prints a warning.
    port : port to bind; 0 picks a free one (read ``handle.port``).
    block : serve until interrupted (Ctrl-C), then stop; otherwise return at once.
    eval_report : an ``rbcdd eval`` JSON file to show in the failures tab.
    max_upload_mb : largest upload accepted (scans, parameter files, reports), MB.

    Returns
    -------
    AppHandle

    Raises
    ------
    ScanError : ``source`` is missing or a folder without scans.
    ParamError : ``max_upload_mb`` is not positive.
    """
    if not max_upload_mb > 0:
        raise ParamError(f"max_upload_mb must be > 0; got {max_upload_mb}")
    scans, first, folder, session = resolve_source(source)
    report = Path(eval_report) if eval_report else None
    if report is not None and not report.is_file():
        raise ScanError(f"{report}: no such evaluation report")
    server = viser.ViserServer(host=host, port=port, label="rbcdd debugger", verbose=False)
    try:
        app = DebuggerApp(
            server,
            scans,
            first,
            folder,
            report,
            max_upload_mb=max_upload_mb,
            log_session=session,
        )
    except BaseException:
        server.stop()
        raise
    bound = server.get_port()
    shown_host = "localhost" if host in ("0.0.0.0", "::") else host
    url = f"http://{shown_host}:{bound}"
    print(f"rbcdd app: {first.label} at {url}", flush=True)
    warning = exposure_warning(host, bound, folder)
    if warning is not None:
        print(warning, file=sys.stderr, flush=True)
    handle = AppHandle(server, app, bound, url)
    if block:
        try:
            while True:
                time.sleep(3600)
        except KeyboardInterrupt:
            pass
        finally:
            handle.stop()
    return handle


def main(argv: Sequence[str] | None = None) -> int:
    """``rbcdd app [SCAN | DIR] [--host HOST] [--port PORT] [--eval REPORT] [--max-upload-mb N]``.

    ``--max-upload-mb`` is read here; ``rbcdd app`` (:mod:`rbcdd.cli.app`) must pass it through.
    """
    parser = argparse.ArgumentParser(
        prog="rbcdd app", description="Visual debugger of the closed-door detector (a browser app)."
    )
    parser.add_argument(
        "source", nargs="?", help="a scan file or a folder of scans (default: bundled sample)"
    )
    parser.add_argument("--host", default="127.0.0.1", help="interface to bind (default 127.0.0.1)")
    parser.add_argument(
        "--port", type=int, default=8080, help="port (default 8080; 0 picks a free one)"
    )
    parser.add_argument(
        "--eval", dest="eval_report", help="an `rbcdd eval` JSON report for the failures tab"
    )
    parser.add_argument(
        "--max-upload-mb",
        type=float,
        default=DEFAULT_MAX_UPLOAD_MB,
        help=f"largest upload accepted, MB (default {DEFAULT_MAX_UPLOAD_MB:g})",
    )
    args = parser.parse_args(argv)
    try:
        serve(
            args.source,
            host=args.host,
            port=args.port,
            block=True,
            eval_report=args.eval_report,
            max_upload_mb=args.max_upload_mb,
        )
    except (ScanError, ParamError) as exc:
        print(f"rbcdd app: {exc}", file=sys.stderr)
        return 2
    return 0
