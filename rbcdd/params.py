"""Frozen parameter dataclasses of every pipeline stage, with validation and TOML in and out.

Each field declares its unit, its valid range (or its choices) and a one-line description in
``field(metadata=...)``; validation, the TOML reader and the browser app's sliders are all
generated from that metadata, so a new threshold is one field.

Defaults are the method's values (neighbours 30, smoothness 3 degrees, curvature 1.0, RANSAC
distance 0.01 m, door 0.9 m x 2.0 m) where the paper gives them; the rest are documented
choices, each with its reason in ``docs/method.md`` (the evidence in ``docs/accuracy.md``).
"""

from __future__ import annotations

import dataclasses
import math
import tomllib
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, ClassVar

from rbcdd.errors import ParamError


def _num(
    default: float, lo: float, hi: float, unit: str, doc: str, step: float | None = None
) -> Any:
    return field(
        default=default,
        metadata={"range": (lo, hi), "unit": unit, "doc": doc, "step": step},
    )


def _opt_num(lo: float, hi: float, unit: str, doc: str) -> Any:
    return field(
        default=None,
        metadata={"range": (lo, hi), "unit": unit, "doc": doc, "optional": True, "step": None},
    )


def _choice(default: str, choices: tuple[str, ...], doc: str) -> Any:
    return field(default=default, metadata={"choices": choices, "doc": doc})


def _flag(default: bool, doc: str) -> Any:
    return field(default=default, metadata={"doc": doc})


def _shown(value: Any) -> str:
    """A value as a message shows it: its repr, cut to a readable length."""
    text = repr(value) if not isinstance(value, int) or abs(value) < 10**30 else "a huge number"
    return text if len(text) <= 60 else text[:57] + "..."


class _Validated:
    """Mixin: checks every field against its declared type, range or choices."""

    section: ClassVar[str] = ""

    def __post_init__(self) -> None:
        for f in dataclasses.fields(self):  # type: ignore[arg-type]
            value = getattr(self, f.name)
            name = f"{self.section}.{f.name}"
            meta = f.metadata
            if "choices" in meta:
                if not isinstance(value, str) or value not in meta["choices"]:
                    raise ParamError(
                        f"{name} must be one of {', '.join(meta['choices'])}; got {_shown(value)}"
                    )
            elif "range" in meta:
                if value is None and meta.get("optional"):
                    continue
                lo, hi = meta["range"]
                is_int = f.type in ("int", int)
                if isinstance(value, bool) or not isinstance(value, (int, float)):
                    raise ParamError(
                        f"{name} must be a number in [{lo}, {hi}]; got {_shown(value)}"
                    )
                if is_int and isinstance(value, float) and not value.is_integer():
                    raise ParamError(
                        f"{name} must be a whole number in [{lo}, {hi}]; got {_shown(value)}"
                    )
                # math.isfinite on a huge int overflows; the comparison alone refuses it
                if (isinstance(value, float) and not math.isfinite(value)) or not lo <= value <= hi:
                    raise ParamError(
                        f"{name} must be in [{lo}, {hi}]"
                        + (f" {meta['unit']}" if meta["unit"] else "")
                        + f"; got {_shown(value)}"
                    )
                if is_int and not isinstance(value, int):
                    object.__setattr__(self, f.name, int(value))
            elif not isinstance(value, bool):
                raise ParamError(f"{name} must be true or false; got {_shown(value)}")
        self._check_consistency()

    def _check_consistency(self) -> None:
        """Cross-field checks; overridden where fields depend on each other."""


@dataclass(frozen=True)
class AlignParams(_Validated):
    """Levelling and heading alignment (stage ``align``)."""

    section: ClassVar[str] = "align"
    heading_deg: float | None = _opt_num(
        -180.0,
        180.0,
        "deg",
        "heading override; empty uses the scan's own (CLI, sidecar, else estimated)",
    )
    level: bool = _flag(True, "level the cloud when the floor shows the sensor is tilted")
    max_tilt_deg: float = _num(15.0, 0.0, 45.0, "deg", "largest tilt the levelling will correct")
    refine_heading: bool = _flag(
        True, "refine a given heading on the scan's dominant vertical planes"
    )
    max_refine_deg: float = _num(
        8.0, 0.0, 45.0, "deg", "largest correction the refinement may apply"
    )
    prior_search_deg: float = _num(
        40.0,
        0.0,
        89.0,
        "deg",
        "walls this near a given heading but past max_refine_deg overrule it (it is a prior)",
        1.0,
    )


@dataclass(frozen=True)
class NormalParams(_Validated):
    """Normals and curvature (stage ``normals``)."""

    section: ClassVar[str] = "normals"
    k_neighbors: int = _num(
        30, 3, 200, "points", "neighbourhood size (kNN path; sets the grid window too)", 1
    )
    radius_m: float = _num(
        0.15, 0.0, 0.5, "m", "metric half-width the grid window reaches at its range", 0.01
    )
    max_window_px: int = _num(16, 1, 64, "px", "largest half-width of the grid window", 1)
    depth_change_factor: float = _num(
        0.012,
        0.0,
        0.2,
        "",
        "range step per full-resolution pixel (share of range) that is an edge",
        0.001,
    )
    grid_stride: int = _num(3, 1, 8, "px", "grid decimation before normals (1 = full 640x480)", 1)
    method: str = _choice(
        "auto", ("auto", "grid", "knn"), "grid path for organized scans, kNN otherwise"
    )


@dataclass(frozen=True)
class SegmentParams(_Validated):
    """Region-growing plane segmentation (stage ``segment``)."""

    section: ClassVar[str] = "segment"
    mode: str = _choice(
        "fast", ("fast", "classic"), "fast graph growing, or the classic seeded loop"
    )
    neighbors: int = _num(
        30, 2, 200, "points", "neighbours a point grows to (classic mode's kNN)", 1
    )
    smoothness_deg: float = _num(
        3.0, 0.1, 45.0, "deg", "largest angle between neighbouring normals", 0.1
    )
    curvature: float = _num(
        1.0, 0.0, 1.0, "", "largest curvature of a point that keeps growing", 0.01
    )
    min_region_size: int = _num(120, 1, 100000, "points", "smallest region kept", 10)
    edge_base_m: float = _num(
        0.015,
        0.0,
        0.5,
        "m",
        "point-to-tangent-plane distance that splits neighbours, near range",
        0.005,
    )
    edge_quad: float = _num(
        0.0035,
        0.0,
        0.05,
        "1/m",
        "growth of that distance with depth squared (depth quantization)",
        0.0005,
    )
    split_layers: bool = _flag(True, "split a region holding two parallel layers (a recess) in two")
    robust_layers: bool = _flag(
        False,
        "split layers along the dominant layer's plane, on robust spreads (finds leaves 3-5 cm "
        "deep in wide walls; about 5 ms slower)",
    )
    robust_beyond_m: float = _num(
        3.5,
        0.0,
        20.0,
        "m",
        "regions further away (median range) split on robust layers whatever robust_layers "
        "says: there the depth steps are as deep as a frame",
        0.1,
    )
    layer_gap_m: float = _num(
        0.02, 0.0, 0.5, "m", "least offset between layers that are split", 0.005
    )
    merge_coplanar: bool = _flag(True, "merge touching coplanar regions after growing")
    merge_angle_deg: float = _num(
        5.0, 0.0, 45.0, "deg", "largest angle between regions merged", 0.5
    )
    facing_layers: bool = _flag(
        True,
        "grow the points no region took into layers of constant depth along the aligned x "
        "axis (walls and leaves facing the robot seen too obliquely for their normals)",
    )


@dataclass(frozen=True)
class PlaneParams(_Validated):
    """Plane equations by RANSAC (stage ``planes``)."""

    section: ClassVar[str] = "planes"
    distance_m: float = _num(
        0.01, 0.001, 0.2, "m", "RANSAC inlier distance (the method's 0.01 m)", 0.001
    )
    adaptive: bool = _flag(True, "widen the inlier distance to the region's own measured noise")
    iterations: int = _num(100, 1, 10000, "", "RANSAC iterations per region", 10)
    use_normals: bool = _flag(
        True, "RANSAC hypotheses from one point and its normal, not three points"
    )
    max_planes_per_region: int = _num(
        4, 1, 20, "", "planes extracted from one region, one after another", 1
    )
    min_points: int = _num(120, 3, 100000, "points", "smallest set of inliers kept as a plane", 10)
    grow_back: bool = _flag(True, "re-attach unsegmented edge points that lie on a region's plane")
    grow_back_px: int = _num(12, 0, 64, "px", "how far from a plane the re-attachment reaches", 1)
    seed: int = _num(0, 0, 2**31 - 1, "", "random seed of RANSAC", 1)


@dataclass(frozen=True)
class ExtentParams(_Validated):
    """Extents of each plane (stage ``extents``)."""

    section: ClassVar[str] = "extents"
    method: str = _choice(
        "hull_rect",
        ("aabb", "obb", "hull_rect"),
        "axis-aligned box (the method's), oriented box, or min-area rectangle of the hull",
    )
    clip_fraction: float = _num(
        0.25,
        0.0,
        1.0,
        "",
        "share of a side's edge points that must be cut for it to count as clipped",
        0.05,
    )


@dataclass(frozen=True)
class RuleParams(_Validated):
    """The four decision rules (stage ``rules``)."""

    section: ClassVar[str] = "rules"
    parallel_tol_deg: float = _num(
        10.0,
        0.0,
        45.0,
        "deg",
        "rule 1: largest angle of a wall or door normal from the x axis",
        0.5,
    )
    min_support_m: float = _num(
        0.06,
        0.0,
        2.0,
        "m",
        "rule 2: least wall width needed on each side (a casing is 5-10 cm)",
        0.01,
    )
    max_gap_m: float = _num(
        0.35, 0.0, 2.0, "m", "rule 2: largest gap between door edge and wall", 0.01
    )
    recess_min_m: float = _num(
        0.02, 0.0, 1.0, "m", "rule 3: least depth of the door behind the wall", 0.005
    )
    recess_max_m: float = _num(
        0.35, 0.0, 2.0, "m", "rule 3: largest depth of the door behind the wall", 0.01
    )
    door_width_m: float = _num(0.9, 0.1, 5.0, "m", "rule 4: nominal door width (0.9 m)", 0.01)
    width_tol_m: float = _num(
        0.2, 0.0, 2.0, "m", "rule 4: tolerance on the width (below door_width_m)", 0.01
    )
    door_height_m: float = _num(2.0, 0.1, 5.0, "m", "rule 4: nominal door height (2.0 m)", 0.01)
    height_tol_m: float = _num(
        0.25,
        0.0,
        2.0,
        "m",
        "rule 4: tolerance on the height (leaves run 1.98 to 2.13 m; below door_height_m)",
        0.01,
    )
    min_door_points: int = _num(
        150, 1, 100000, "points", "smallest plane considered a candidate", 10
    )
    min_fill: float = _num(
        0.5, 0.0, 1.0, "", "rule 4: least share of its box a door plane must cover", 0.05
    )
    max_floor_gap_m: float = _num(
        0.15, 0.0, 2.0, "m", "rule 4: largest gap between a seen bottom edge and the floor", 0.01
    )
    min_seen_fraction: float = _num(
        0.5, 0.0, 1.0, "", "rule 4: least share of the smallest door size that must be seen", 0.05
    )

    def _check_consistency(self) -> None:
        if self.recess_min_m > self.recess_max_m:
            raise ParamError(
                f"rules.recess_min_m ({self.recess_min_m}) must not exceed "
                f"rules.recess_max_m ({self.recess_max_m})"
            )
        if self.width_tol_m >= self.door_width_m:
            raise ParamError(
                f"rules.width_tol_m must be in [0, {self.door_width_m}) "
                "(below rules.door_width_m); "
                f"got {self.width_tol_m}"
            )
        if self.height_tol_m >= self.door_height_m:
            raise ParamError(
                f"rules.height_tol_m must be in [0, {self.door_height_m}) "
                "(below rules.door_height_m); "
                f"got {self.height_tol_m}"
            )


STAGE_PARAMS: dict[str, type[_Validated]] = {
    "align": AlignParams,
    "normals": NormalParams,
    "segment": SegmentParams,
    "planes": PlaneParams,
    "extents": ExtentParams,
    "rules": RuleParams,
}
"""Stage name to its parameter class, in pipeline order."""


@dataclass(frozen=True)
class TrackParams(_Validated):
    """How detections are associated into door tracks, and when a track is in a frame's view."""

    section: ClassVar[str] = "tracks"
    along_m: float = _num(
        0.35,
        0.05,
        2.0,
        "m",
        "largest distance along the wall between a detection and a track",
        0.05,
    )
    across_m: float = _num(
        0.25, 0.02, 1.0, "m", "largest distance across the wall (along its normal)", 0.01
    )
    angle_deg: float = _num(
        20.0, 1.0, 90.0, "deg", "largest angle between a detection's normal and a track's", 1.0
    )
    max_range_m: float = _num(
        5.0, 0.5, 20.0, "m", "a track further than this from the camera is not in its view", 0.1
    )
    occlusion_m: float = _num(
        0.4, 0.05, 5.0, "m", "returns this much nearer than a track hide it from a frame", 0.05
    )


DOOR_PARAMS: dict[str, type[_Validated]] = {"tracks": TrackParams}
"""The sections a parameter file may hold beside the pipeline's: ``rbcdd doors`` (and ``rbcdd
eval`` on drives) reads them; the pipeline ignores them, once checked."""


@dataclass(frozen=True)
class Params:
    """All parameters of the pipeline, one frozen section per stage."""

    align: AlignParams = field(default_factory=AlignParams)
    normals: NormalParams = field(default_factory=NormalParams)
    segment: SegmentParams = field(default_factory=SegmentParams)
    planes: PlaneParams = field(default_factory=PlaneParams)
    extents: ExtentParams = field(default_factory=ExtentParams)
    rules: RuleParams = field(default_factory=RuleParams)

    def __post_init__(self) -> None:
        for section, klass in STAGE_PARAMS.items():
            value = getattr(self, section)
            if not isinstance(value, klass):
                raise ParamError(
                    f"Params.{section} must be a {klass.__name__}; got {_shown(value)}"
                )

    def replace(self, dotted: str, value: Any) -> Params:
        """Return a copy with one field changed, e.g. ``replace("segment.smoothness_deg", 4.0)``."""
        section, _, name = dotted.partition(".")
        if section not in STAGE_PARAMS or not name:
            raise ParamError(f"unknown parameter {dotted!r}; sections: {', '.join(STAGE_PARAMS)}")
        current = getattr(self, section)
        if name not in {f.name for f in dataclasses.fields(current)}:
            raise ParamError(f"unknown parameter {dotted!r}")
        return dataclasses.replace(self, **{section: dataclasses.replace(current, **{name: value})})

    def to_dict(self) -> dict[str, dict[str, Any]]:
        """Nested plain dict (``None`` fields left out, as TOML has no null)."""
        return {
            s: {k: v for k, v in dataclasses.asdict(getattr(self, s)).items() if v is not None}
            for s in STAGE_PARAMS
        }

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> Params:
        """Build from a nested dict; unknown sections or keys are refused by name."""
        if not isinstance(data, dict):
            raise ParamError("parameters must be a table of sections")
        sections: dict[str, Any] = {}
        for section, values in data.items():
            if section not in STAGE_PARAMS:
                owners = [
                    name
                    for name, klass in STAGE_PARAMS.items()
                    if section in {f.name for f in dataclasses.fields(klass)}  # type: ignore[arg-type]
                ]
                if owners and not isinstance(values, dict):
                    raise ParamError(
                        f"{section} = ... must sit under its section: [{owners[0]}] "
                        f"(as {owners[0]}.{section})"
                    )
                raise ParamError(f"unknown section [{section}]; known: {', '.join(STAGE_PARAMS)}")
            if not isinstance(values, dict):
                raise ParamError(f"[{section}] must be a table of key = value")
            klass = STAGE_PARAMS[section]
            known = {f.name for f in dataclasses.fields(klass)}  # type: ignore[arg-type]
            for key in values:
                if key not in known:
                    raise ParamError(
                        f"unknown parameter {section}.{key}; known: {', '.join(sorted(known))}"
                    )
            sections[section] = klass(**values)
        return cls(**sections)

    def to_toml(self) -> str:
        """TOML text that :func:`load_params` reads back to an equal object."""
        return tables_toml(self.to_dict())


def tables_toml(tables: dict[str, dict[str, Any]]) -> str:
    """TOML text of ``{section: {key: value}}``."""
    lines: list[str] = []
    for section, values in tables.items():
        lines.append(f"[{section}]")
        for key, value in values.items():
            if isinstance(value, bool):
                text = "true" if value else "false"
            elif isinstance(value, str):
                text = f'"{value}"'
            else:
                text = repr(value)
            lines.append(f"{key} = {text}")
        lines.append("")
    return "\n".join(lines)


def field_specs(section: str) -> list[dataclasses.Field[Any]]:
    """The dataclass fields of one section, in declaration order (the app's controls)."""
    return list(dataclasses.fields(STAGE_PARAMS[section]))  # type: ignore[arg-type]


MAX_PARAMS_BYTES = 1024 * 1024
"""Largest parameter file read (a complete one is about 1.5 kB)."""


def parse_params_toml(text: str, source: str = "<toml>") -> Params:
    """Parse TOML text into :class:`Params`; errors name the source and the field.

    Raises
    ------
    ParamError : not TOML, larger than :data:`MAX_PARAMS_BYTES`, nested deeper than a TOML
        parser can follow, a number too long to read, or a field that is unknown, of the
        wrong type or out of range.
    """
    return params_and_tracks(toml_tables(text, source), source)[0]


def toml_tables(text: str, source: str = "<toml>") -> dict[str, Any]:
    """The tables of a parameter file's TOML text.

    Raises
    ------
    ParamError : as :func:`parse_params_toml` says, for the text itself.
    """
    if len(text) > MAX_PARAMS_BYTES:
        raise ParamError(
            f"{source}: {len(text)} characters; a parameter file is at most "
            f"{MAX_PARAMS_BYTES // 1024} kB"
        )
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ParamError(f"{source}: not valid TOML: {exc}") from None
    except RecursionError:
        raise ParamError(f"{source}: not valid TOML: nested too deeply") from None
    except ValueError:  # an integer of thousands of digits, beyond Python's conversion limit
        raise ParamError(f"{source}: holds a number too long to read") from None


def params_and_tracks(data: dict[str, Any], source: str = "<toml>") -> tuple[Params, TrackParams]:
    """The pipeline's parameters and the door tracks' (its ``[tracks]`` table, or the
    defaults) from a parameter file's tables, the errors naming ``source``.

    Raises
    ------
    ParamError : a section, key, type or value the parameters do not have or allow.
    """
    data = dict(data)
    table = data.pop(TrackParams.section, {})
    if not isinstance(table, dict):
        raise ParamError(f"{source}: [tracks] must be a table of key = value")
    known = {f.name for f in dataclasses.fields(TrackParams)}
    unknown = sorted(set(table) - known)
    if unknown:
        raise ParamError(
            f"{source}: unknown parameter tracks.{unknown[0]}; known: {', '.join(sorted(known))}"
        )
    try:
        tracks = TrackParams(**table)
    except (TypeError, ParamError) as exc:
        raise ParamError(f"{source}: {exc}") from None
    return params_from_dict(data, source), tracks


def params_from_dict(data: dict[str, Any], source: str = "<toml>") -> Params:
    """:meth:`Params.from_dict`, its errors naming ``source``."""
    try:
        return Params.from_dict(data)
    except TypeError as exc:  # a wrong-typed value that dataclass construction rejects
        raise ParamError(f"{source}: {str(exc)[:200]}") from None
    except ParamError as exc:
        raise ParamError(f"{source}: {exc}") from None


def load_params(path: str | Path) -> Params:
    """Read a parameter file written by :meth:`Params.to_toml` (or by hand).

    Raises
    ------
    ParamError : the file cannot be read, is too large, or is not a valid parameter file.
    """
    return parse_params_toml(read_params_file(path), str(path))


def load_params_and_tracks(path: str | Path | None) -> tuple[Params, TrackParams]:
    """The pipeline's parameters and the door tracks' from one parameter file (or the
    defaults of both, for None).

    Raises
    ------
    ParamError : as :func:`load_params` says, for either part.
    """
    if path is None:
        return Params(), TrackParams()
    return params_and_tracks(toml_tables(read_params_file(path), str(path)), str(path))


def read_params_file(path: str | Path) -> str:
    """A parameter file's text.

    Raises
    ------
    ParamError : the file cannot be read, is too large or is not UTF-8 text.
    """
    p = Path(path)
    try:
        size = p.stat().st_size
        if size > MAX_PARAMS_BYTES:
            raise ParamError(
                f"{p}: {size} bytes; a parameter file is at most {MAX_PARAMS_BYTES // 1024} kB"
            )
        text = p.read_text(encoding="utf-8")
    except OSError as exc:
        raise ParamError(f"{p}: cannot read parameters: {exc.strerror or exc}") from None
    except UnicodeDecodeError:
        raise ParamError(f"{p}: not a UTF-8 text file") from None
    return text


def reference_markdown(sections: Mapping[str, type[_Validated]] | None = None) -> str:
    """Every parameter as markdown, a table per section: the key, its default, unit, range or
    choices, and what it does (``rbcdd params --markdown``; ``docs/method.md`` holds it).
    ``sections``: which (the pipeline's, :data:`STAGE_PARAMS`, by default)."""
    out: list[str] = []
    for section, klass in (STAGE_PARAMS if sections is None else sections).items():
        doc = (klass.__doc__ or "").strip().replace("``", "`")
        out += [f"### `[{section}]`", "", doc, ""]
        out += ["| key | default | unit | range | what it does |", "|---|---|---|---|---|"]
        for f in dataclasses.fields(klass):  # type: ignore[arg-type]
            meta = f.metadata
            default = f.default
            shown = (
                "(none)"
                if default is None
                else ("true" if default is True else "false" if default is False else f"{default}")
            )
            if "choices" in meta:
                allowed = ", ".join(f"`{c}`" for c in meta["choices"])
            elif "range" in meta:
                lo, hi = meta["range"]
                allowed = f"{lo:g} to {hi:g}" + (", or empty" if meta.get("optional") else "")
            else:
                allowed = "true, false"
            unit = meta.get("unit", "") or ""
            out.append(f"| `{f.name}` | {shown} | {unit} | {allowed} | {meta['doc']} |")
        out.append("")
    return "\n".join(out).rstrip() + "\n"


def save_params(params: Params, path: str | Path) -> None:
    """Write ``params`` as TOML."""
    Path(path).write_text(params.to_toml(), encoding="utf-8")
