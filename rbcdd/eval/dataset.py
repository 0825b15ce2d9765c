"""Datasets and their ground truth: what an evaluation runs on.

A dataset is a list of :class:`EvalTask`: a scan file with a ground-truth sidecar
(``docs/conventions.md``, "Sidecar JSON"), or a :class:`rbcdd.synth.Sample` that the worker
simulates on the fly (so the 640x480 protocol never has to be written to disk).
:func:`truth_from_sidecar` reads a sidecar's ground-truth keys into a :class:`Truth`.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

from rbcdd.errors import ParamError, ScanError
from rbcdd.regions import BANDS, REGIONS, band_of, region_of

if TYPE_CHECKING:
    from rbcdd.synth import FieldOptions, Sample


NEGATIVE_STATES = ("open", "half_open", "wall", "niche", "none")
"""Labels without a closed door, in the order the false-positive table lists them."""


@dataclass(frozen=True)
class EvalTask:
    """One scan to evaluate: a file (with its sidecar) or a sample to simulate.

    Attributes
    ----------
    task_id : position in the dataset; results are sorted by it.
    path : the scan file, or None for a sample.
    sample : the :class:`rbcdd.synth.Sample` to simulate, or None for a file.
    """

    task_id: int
    path: str | None = None
    sample: Sample | None = None

    def __post_init__(self) -> None:
        if (self.path is None) == (self.sample is None):
            raise ValueError("an EvalTask has exactly one of path and sample")

    @property
    def name(self) -> str:
        """File stem (``office1``) or sample name (``closed_00012``)."""
        if self.sample is not None:
            return str(self.sample.name)
        return Path(str(self.path)).stem


def scan_files(paths: Iterable[str | Path]) -> list[Path]:
    """The scan files of a dataset: each file as given, the scan files in each folder (sorted).

    Raises
    ------
    ScanError : a path does not exist, or a folder holds no scan file.
    """
    from rbcdd.io import SCAN_SUFFIXES

    out: list[Path] = []
    for p in map(Path, paths):
        if p.is_dir():
            found = sorted(
                q for q in p.iterdir() if q.suffix.lower() in SCAN_SUFFIXES and q.is_file()
            )
            if not found:
                raise ScanError(f"{p}: no scan files ({' '.join(SCAN_SUFFIXES)}) in this folder")
            out.extend(found)
        elif p.exists():
            out.append(p)
        else:
            raise ScanError(f"{p}: no such file or folder")
    return out


def file_tasks(paths: Iterable[str | Path]) -> list[EvalTask]:
    """Tasks for scan files, numbered in the order given."""
    return [EvalTask(i, path=str(p)) for i, p in enumerate(paths)]


def sample_tasks(samples: Iterable[Sample]) -> list[EvalTask]:
    """Tasks for simulated samples, numbered in the order given."""
    return [EvalTask(i, sample=s) for i, s in enumerate(samples)]


def spread_subset(n: int, limit: int | None) -> list[int]:
    """Indices of at most ``limit`` items of ``n``, evenly spread and in order.

    Raises
    ------
    ParamError : ``limit`` is not a positive whole number.
    """
    if limit is None or limit >= n:
        return list(range(n))
    if isinstance(limit, bool) or not isinstance(limit, int) or limit < 1:
        raise ParamError(f"limit must be a positive whole number; got {limit!r}")
    return sorted({round(i * (n - 1) / max(1, limit - 1)) for i in range(limit)})


def protocol_subset(
    states: Sequence[str],
    seed: int = 0,
    heading_error_deg: float = 0.0,
    noise: str = "kinect",
    limit: int | None = None,
    per_negative: int | None = None,
    field: FieldOptions | None = None,
) -> list[Sample]:
    """The protocol's samples (:func:`rbcdd.synth.protocol_samples`), or a small subset of them.

    ``per_negative`` keeps every closed-door sample but only that many (the simulator's seeded
    subset) of each state without a closed door, so a dataset can hold all the paper's
    positions and as many negatives, without five times as many scans.

    With ``limit`` each state contributes ``ceil(limit / len(states))`` positions (the
    simulator's seeded subset, spread over the grid); the states are then taken in turn until
    ``limit`` samples are chosen, so a small limit still mixes states. The result is in
    protocol order (grouped by state). ``field`` is the extended protocol's options
    (:class:`rbcdd.synth.FieldOptions`; None: the protocol's).

    Raises
    ------
    ParamError : an unknown state, an empty list of states, or a bad limit or heading error.
    """
    from rbcdd import synth

    if not states:
        raise ParamError(f"states must name at least one of {', '.join(synth.STATES)}")
    if limit is not None and (isinstance(limit, bool) or not isinstance(limit, int) or limit < 1):
        raise ParamError(f"limit must be a positive whole number; got {limit!r}")
    if per_negative is not None:
        if isinstance(per_negative, bool) or not isinstance(per_negative, int) or per_negative < 1:
            raise ParamError(f"per_negative must be a positive whole number; got {per_negative!r}")
        out: list[Sample] = []
        for state in states:
            out.extend(
                protocol_subset(
                    [state],
                    seed,
                    heading_error_deg,
                    noise,
                    None if state == "closed" else per_negative,
                    field=field,
                )
            )
        if limit is not None and limit < len(out):
            out = [out[i] for i in spread_subset(len(out), limit)]
        return out
    per_state = None if limit is None else math.ceil(limit / len(states))
    samples = synth.protocol_samples(
        states=tuple(states),
        seed=seed,
        heading_error_deg=heading_error_deg,
        noise=noise,
        per_state=per_state,
        field=field,
    )
    if limit is None or limit >= len(samples):
        return samples
    by_state: dict[str, list[int]] = {}
    for i, s in enumerate(samples):
        by_state.setdefault(s.label, []).append(i)
    chosen: list[int] = []
    for group in itertools.zip_longest(*by_state.values()):
        chosen.extend(i for i in group if i is not None)
    return [samples[i] for i in sorted(chosen[:limit])]


@dataclass(frozen=True)
class Truth:
    """The ground truth of one scan, from its sidecar.

    Attributes
    ----------
    label : "closed", "open", "half_open", "wall", "niche", "none", or None when only
        ``closed_door`` was given.
    closed : whether the scan shows a closed door.
    door_center_sensor : (3,) centre of the closed door's face in the scan's own frame, metres.
    door_width_m, door_height_m : the door's size, metres.
    region, band : Table 2 cell, or None when unknown or outside the table.
    distance_m, angle_deg : the robot's position around the door centre.
    leaf_seen_m : how much of the leaf's width came back (simulated scans), metres, or None.
    leaf_seen_height_m : how much of its height came back (simulated scans), metres, or None.
    sensor_height_m : the sensor's height above the floor, metres, or None.
    heading_error_deg : the reported heading less the true one, degrees, or None (no heading
        reported, or not known).
    niche_width_m, niche_height_m : a niche's size, metres, or None.
    niche_shelves : how many shelf boards a niche holds (a shelf recess when any), or None.
    """

    label: str | None
    closed: bool
    door_center_sensor: tuple[float, float, float] | None = None
    door_width_m: float | None = None
    door_height_m: float | None = None
    region: str | None = None
    band: str | None = None
    distance_m: float | None = None
    angle_deg: float | None = None
    leaf_seen_m: float | None = None
    leaf_seen_height_m: float | None = None
    sensor_height_m: float | None = None
    heading_error_deg: float | None = None
    niche_width_m: float | None = None
    niche_height_m: float | None = None
    niche_shelves: int | None = None


def _finite(side: Mapping[str, Any], key: str) -> float | None:
    v = side.get(key)
    if v is None:
        return None
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
        raise ScanError(f"sidecar {key} must be a finite number; got {v!r}")
    return float(v)


def truth_from_sidecar(side: Mapping[str, Any]) -> Truth:
    """Read the ground-truth keys of a sidecar (``docs/conventions.md``).

    ``closed_door`` wins where given; otherwise the scan is closed when ``label`` is
    "closed". ``region`` and ``band`` are taken from the sidecar, or derived from
    ``angle_deg`` and ``distance_m``.

    Raises
    ------
    ScanError : no ground truth (neither ``label`` nor ``closed_door``), keys of the wrong type,
        or a ``label`` that contradicts ``closed_door``.
    """
    label = side.get("label")
    closed = side.get("closed_door")
    if not side:
        raise ScanError("no ground truth: no sidecar NAME.json beside the scan, or an empty one")
    if label is None and closed is None:
        raise ScanError("no ground truth: the sidecar has neither 'label' nor 'closed_door'")
    if label is not None and not isinstance(label, str):
        raise ScanError(f"sidecar label must be a string; got {label!r}")
    if closed is not None and not isinstance(closed, bool):
        raise ScanError(f"sidecar closed_door must be true or false; got {closed!r}")
    if closed is None:
        closed = label == "closed"
    elif label is not None and (label == "closed") != closed:
        raise ScanError(f"sidecar label {label!r} contradicts closed_door {closed}")
    centre = side.get("door_center_sensor")
    centre_t: tuple[float, float, float] | None = None
    if centre is not None:
        ok = isinstance(centre, list) and len(centre) == 3
        ok = ok and all(
            isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)
            for v in centre
        )
        if not ok:
            raise ScanError(
                f"sidecar door_center_sensor must be [x, y, z] in metres; got {centre!r}"
            )
        centre_t = (float(centre[0]), float(centre[1]), float(centre[2]))
    distance, angle = _finite(side, "distance_m"), _finite(side, "angle_deg")
    region, band = side.get("region"), side.get("band")
    if region is not None and region not in REGIONS:
        raise ScanError(f"sidecar region must be one of {', '.join(REGIONS)}; got {region!r}")
    if band is not None and band not in BANDS:
        raise ScanError(f"sidecar band must be one of {', '.join(BANDS)}; got {band!r}")
    return Truth(
        label=label,
        closed=closed,
        door_center_sensor=centre_t,
        door_width_m=_finite(side, "door_width_m"),
        door_height_m=_finite(side, "door_height_m"),
        region=region if region is not None else region_of(angle),
        band=band if band is not None else band_of(distance),
        distance_m=distance,
        angle_deg=angle,
        leaf_seen_m=_finite(side, "leaf_seen_width_m"),
        leaf_seen_height_m=_finite(side, "leaf_seen_height_m"),
        sensor_height_m=_finite(side, "sensor_height_m"),
        heading_error_deg=_finite(side, "heading_error_deg")
        if side.get("heading_deg") is not None
        else None,
        niche_width_m=_finite(side, "niche_width_m"),
        niche_height_m=_finite(side, "niche_height_m"),
        niche_shelves=_whole(side, "niche_shelves"),
    )


def _whole(side: Mapping[str, Any], key: str) -> int | None:
    v = side.get(key)
    if v is None:
        return None
    if isinstance(v, bool) or not isinstance(v, int):
        raise ScanError(f"sidecar {key} must be a whole number; got {v!r}")
    return v
