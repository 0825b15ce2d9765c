"""Where the app's scans come from: files (bundled, a served folder, uploads) and simulations.

A :class:`ScanSource` names a scan and loads it on demand, on the worker thread; the GUI only
ever handles sources, never arrays. Its ``key`` identifies the data, so the app can keep the
:class:`~rbcdd.pipeline.Pipeline` (and its stage cache) of recently shown scans.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass, field
from pathlib import Path

from rbcdd.errors import ScanError
from rbcdd.io import SCAN_SUFFIXES, load_scan, sidecar_path
from rbcdd.scan import Scan

ASSETS_DIR = Path(__file__).resolve().parent.parent / "assets"
"""The repository's ``assets/`` folder (bundled scans)."""

DEFAULT_SCAN = ASSETS_DIR / "real" / "office1.pcd"
"""The scan shown when the app starts without one (a closed door, optical frame per sidecar)."""


class OutsideFolderError(ScanError):
    """A path a client asked for leads outside the folders the app serves."""


def contained(path: str | Path, roots: Sequence[Path]) -> Path:
    """``path`` with every symlink and ``..`` resolved, if it lies inside one of ``roots``.

    This is the one check every path a client can choose goes through (scan list entries,
    the failures view's ``file`` entries, uploads written to the temporary folder).

    Parameters
    ----------
    path : the path asked for (relative paths resolve against the working directory).
    roots : the folders (or single files) the app may read.

    Raises
    ------
    OutsideFolderError : ``path`` resolves outside every root. The message names the path as
        asked, never where a symlink points.
    """
    try:
        resolved = Path(path).resolve()
    except (RuntimeError, OSError):  # a symbolic link loop
        raise OutsideFolderError(f"{path}: a symbolic link loop; refused") from None
    for root in roots:
        if resolved.is_relative_to(Path(root).resolve()):
            return resolved
    raise OutsideFolderError(f"{path}: outside the served folder; refused")


@dataclass(frozen=True)
class ScanSource:
    """A scan the app can show.

    Attributes
    ----------
    key : identifies the data (same key, same points).
    label : what the GUI calls it.
    loader : reads or simulates the scan; raises :class:`rbcdd.errors.ScanError` (or
        :class:`rbcdd.errors.ParamError` for a bad simulation setting).
    path : the file, for file sources.
    listed_as : the scan list's entry it belongs to when that is not its own label (a frame of
        a robot log is listed as the log); None: its label.
    """

    key: str
    label: str
    loader: Callable[[], Scan] = field(compare=False, repr=False)
    path: Path | None = None
    listed_as: str | None = None

    @property
    def entry(self) -> str:
        """Its entry in the scan list."""
        return self.listed_as or self.label

    def load(self) -> Scan:
        """Read (or simulate) the scan."""
        return self.loader()


def file_source(
    path: str | Path,
    label: str | None = None,
    frame: str | None = None,
    roots: Sequence[Path] | None = None,
) -> ScanSource:
    """A scan file; its sidecar (if any) gives the frame and heading unless ``frame`` is given.

    Parameters
    ----------
    path : a ``.pcd``, ``.ply``, ``.xyz`` or ``.npz`` file.
    label : GUI name; the file name by default.
    frame : "body" or "optical" to override the sidecar (uploads have no sidecar).
    roots : when given, loading refuses (:class:`OutsideFolderError`) a file or sidecar that
        resolves outside them; checked at load time, so a file swapped for a symlink after the
        listing is caught too.
    """
    p = Path(path)
    allowed = None if roots is None else tuple(roots)

    def load() -> Scan:
        if allowed is None:
            return load_scan(p, frame=frame)
        target = contained(p, allowed)
        side = sidecar_path(target)
        if side.exists():
            contained(side, allowed)
        return load_scan(target, frame=frame)

    try:
        stamp = p.stat().st_mtime_ns
    except OSError:
        stamp = 0
    return ScanSource(
        key=f"file:{p.resolve()}:{stamp}:{frame}",
        label=label or p.name,
        loader=load,
        path=p,
    )


def scan_files(folder: str | Path) -> list[Path]:
    """The scan files directly inside ``folder``, sorted by name; symlinks that lead outside
    the folder are left out."""
    root = Path(folder)
    found = []
    for q in root.iterdir():
        if not (q.is_file() and q.suffix.lower() in SCAN_SUFFIXES):
            continue
        try:
            contained(q, [root])
        except OutsideFolderError:
            continue
        found.append(q)
    return sorted(found)


def bundled_scans(assets: Path = ASSETS_DIR) -> list[Path]:
    """Every scan file under ``assets/`` (any depth), sorted by relative path."""
    if not assets.is_dir():
        return []
    return sorted(
        (q for q in assets.rglob("*") if q.is_file() and q.suffix.lower() in SCAN_SUFFIXES),
        key=lambda q: q.relative_to(assets).as_posix(),
    )


def default_scan(assets: Path = ASSETS_DIR) -> Path | None:
    """The scan to show without a command-line source: office1, else any bundled scan."""
    if (assets / "real" / "office1.pcd").is_file():
        return assets / "real" / "office1.pcd"
    found = bundled_scans(assets)
    synthetic = [q for q in found if "real" not in q.relative_to(assets).parts]
    chosen = synthetic or found
    return chosen[0] if chosen else None


def unique_labels(paths: Iterable[Path], root: Path | None = None) -> dict[str, Path]:
    """GUI labels (unique) for scan files: the name, with its parent folder where names clash."""
    items = list(dict.fromkeys(Path(p) for p in paths))
    names = [p.name for p in items]
    out: dict[str, Path] = {}
    for p in items:
        label = p.name
        if names.count(p.name) > 1:
            try:
                label = p.relative_to(root).as_posix() if root else f"{p.parent.name}/{p.name}"
            except ValueError:
                label = f"{p.parent.name}/{p.name}"
        while label in out:
            label = f"{label}'"
        out[label] = p
    return out
