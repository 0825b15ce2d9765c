"""The four decision rules (stage ``rules``), evaluated per candidate door plane.

METHOD.md's rules, in the aligned frame (walls facing the robot parallel to the y-z plane):

1. **parallel**: the door plane and its wall planes are parallel to the y-z plane (normal
   within ``parallel_tol_deg`` of the x axis);
2. **between_walls**: the door has wall support on both sides: wall points within
   ``max_gap_m`` of each vertical edge, at the door's height, over at least ``min_support_m``
   (one plane spanning the door above it, or two planes, alike; beyond the door, returns
   segmentation left out count when they lie on the plane of the wall that reaches the other
   edge; a jamb facing the sensor counts, as a plane or, when it gave none, as the returns of
   its reveal beside the edge, running from the leaf to a frame's depth);
3. **recess**: the door lies behind the wall face by a frame depth in
   [``recess_min_m``, ``recess_max_m``], on both sides (on one, when on the other something
   standing further in front than any frame, a cabinet, hides the leaf's edge and the frame
   there), and no wall beside it (within ``max_gap_m``, over ``min_support_m`` of its height)
   stands level with it or behind it: the back of an open bookcase, framed by its sides,
   stands in front of the wall behind;
4. **width** and **height**: within a tolerance of the nominal 0.9 m x 2.0 m. A side that the
   extents stage found clipped (image border, missing data, an occluding jamb) makes the
   measurement a lower bound: the rule then asks whether the interval of sizes consistent
   with what was seen (up to the wall's edge where a wall bounds it, unbounded otherwise)
   meets the tolerance band (a top edge lost in missing returns is bounded by the supporting
   wall where it runs on just above it), and at least ``min_seen_fraction`` of the smallest
   door must be in view, less the strip the wall's own edge must hide when the far edge is
   seen (down to ``_MIN_SEEN_M``). Two checks complete it: the plane must fill its box
   (*fill*), and a measured bottom edge must meet the floor (*on_floor*: a hinged door stands
   on it; niches, shelves and windows do not), as must one hidden by the wall face itself (a
   sill) once the strip such an edge can hide is allowed for.

Every check records its measured value, threshold, pass/fail and margin (positive when
passed, by how much), so every verdict can be explained, and a scan with no candidate says why.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from rbcdd.extents import Extent, ExtentsResult
from rbcdd.normals import NormalsResult
from rbcdd.params import RuleParams
from rbcdd.planes import Plane, PlanesResult

ROLES = ("door", "door_candidate", "wall", "frame", "floor", "rejected")
_EDGE_SLACK_M = 0.05
_MAX_WALL_SAMPLES = 4000
_JAMB_COS = math.cos(math.radians(30.0))
_RECESS_COS = math.cos(math.radians(45.0))  # walls this near parallel to a plane bound its depth
_FLOOR_BELOW_M = 0.3  # a horizontal plane this far below the sensor is floor, not a table top
_SCREENED_SHARE = 0.9  # of a door edge's length occluded by what screens that side
_FLOOR_ROLE_TOL_M = 0.1  # pieces of floor within this of the floor's height share its role
# returns in no plane that extend a wall's plane: within max(factor x its inlier distance, min)
_EXTENSION_TOL_FACTOR = 2.5
_EXTENSION_TOL_MIN_M = 0.02
_EXTENSION_MIN_POINTS = 20  # fewer returns on a wall's plane beyond an edge are not support
_EXTENSION_BAND = 0.1  # of the door's height kept clear at top and bottom (floor, head lines)
# an occluder under a bottom edge this close to the wall face's depth is the wall itself (a sill)
_SILL_TOL_M = 0.03
_SILL_TOL_FRACTION = 0.25
# the narrowest strip of leaf that counts as seen when a jamb must hide the rest (about 6 point
# columns on a leaf 3.5 m away seen at 75 degrees: enough for its plane and its far edge)
_MIN_SEEN_M = 0.15
_CASING_PROUD_M = 0.05  # how far a door casing (architrave) may stand proud of the wall face
# a jamb's reveal: returns within this of one width coordinate, whose depths fill this share of
# bins of this size from the leaf to the wall face
_REVEAL_HALF_M = 0.025
_REVEAL_BIN_M = 0.01
_REVEAL_COVER = 0.8
_REVEAL_NOISE_FACTOR = 2.0
_REVEAL_MIN_DEPTH_M = 0.03
_REVEAL_ID = -2  # the support's "plane id" when the reveal's returns bear it


@dataclass(frozen=True)
class Check:
    """One rule's outcome for one candidate."""

    rule: int
    name: str
    value: float | None
    threshold: float | tuple[float, float]
    passed: bool
    margin: float | None
    unit: str
    detail: str = ""

    def to_json(self) -> dict[str, object]:
        return {
            "rule": self.rule,
            "name": self.name,
            "value": _round(self.value),
            "threshold": list(self.threshold)
            if isinstance(self.threshold, tuple)
            else self.threshold,
            "passed": bool(self.passed),
            "margin": _round(self.margin),
            "unit": self.unit,
            "detail": self.detail,
        }


def _round(v: float | None) -> float | None:
    """JSON-safe: ``None`` for a missing or unbounded value (JSON has no infinity)."""
    if v is None or not math.isfinite(v):
        return None
    return round(float(v), 4)


@dataclass(frozen=True)
class Candidate:
    """A plane evaluated as a door, with every rule's check."""

    plane_id: int
    checks: tuple[Check, ...]
    wall_left: int | None
    wall_right: int | None
    width_interval: tuple[float, float]
    height_interval: tuple[float, float]
    width_m: float
    height_m: float
    center_aligned: np.ndarray
    clipped: dict[str, bool] = field(default_factory=dict)

    @property
    def is_door(self) -> bool:
        return all(c.passed for c in self.checks)

    @property
    def n_passed(self) -> int:
        return sum(c.passed for c in self.checks)

    def first_failure(self) -> Check | None:
        return next((c for c in self.checks if not c.passed), None)

    def size_text(self, brief: bool = False, times: str = "x") -> str:
        """``0.92 m x 2.00 m``; a size whose edge was clipped is the nominal one brought into
        the interval of sizes consistent with what was seen, and says so:
        ``0.90 m x 2.00 m (estimated: width in 0.86-1.22 m, height 1.56 m or more)``, or
        ``brief``, ``0.90 m x 2.00 m (estimated)``. ``times`` is the sign between the two."""
        est = []
        for name, (lo, hi) in (("width", self.width_interval), ("height", self.height_interval)):
            if not math.isfinite(hi):
                est.append(f"{name} {lo:.2f} m or more")
            elif hi - lo > 0.005:
                est.append(f"{name} in {lo:.2f}-{hi:.2f} m")
        text = f"{self.width_m:.2f} m {times} {self.height_m:.2f} m"
        if not est:
            return text
        return f"{text} (estimated)" if brief else f"{text} (estimated: {', '.join(est)})"


@dataclass(frozen=True)
class Decision:
    """The verdict.

    Attributes
    ----------
    closed_door : whether any candidate passed every rule.
    doors : the candidates that did.
    candidates : every candidate, best first.
    roles : plane id -> one of :data:`ROLES`.
    reason : one sentence saying why the verdict is what it is.
    """

    closed_door: bool
    doors: tuple[Candidate, ...]
    candidates: tuple[Candidate, ...]
    roles: dict[int, str]
    reason: str


def _angle_from_x(n: np.ndarray) -> float:
    return math.degrees(math.acos(min(1.0, abs(float(n[0])))))


def _angle_between(a: np.ndarray, b: np.ndarray) -> float:
    return math.degrees(math.acos(min(1.0, abs(float(a @ b)))))


def _interval_check(
    rule: int,
    name: str,
    lo: float,
    hi: float,
    nominal: float,
    tol: float,
    seen_fraction: float,
    hidden: float = 0.0,
) -> Check:
    """Does ``[lo, hi]`` (what is consistent with what was seen) meet ``nominal ± tol``?

    A clipped measurement must still show ``seen_fraction`` of the smallest size allowed that
    the sensor could see: a sliver whose sides are all cut says nothing about the size of what
    it belongs to. ``hidden`` (m) is what an occluding edge in front of the plane must hide
    whatever the plane's size (the jamb seen along the wall): it cannot be seen, so it is not
    asked for, down to ``_MIN_SEEN_M``.
    """
    band = (nominal - tol, nominal + tol)
    least = seen_fraction * band[0]
    if hidden > 0:
        least = max(min(least, seen_fraction * (band[0] - hidden)), _MIN_SEEN_M)
    margin = min(hi - band[0], band[1] - lo, lo - least)
    if hi - lo < 1e-9:
        detail = f"measured {lo:.3f} m"
    else:
        detail = (
            f"seen {lo:.3f} m, up to {'unbounded' if math.isinf(hi) else f'{hi:.3f} m'} (clipped)"
        )
        if lo < least:
            detail += f"; less than {least:.2f} m seen"
    return Check(
        rule,
        name,
        float(lo),
        (round(band[0], 4), round(band[1], 4)),
        bool(margin >= 0),
        float(margin),
        "m",
        detail,
    )


def _floor_under(floor: Plane | None, e: Extent) -> float | None:
    """Height (m) of the floor plane under the centre of box ``e``: a floor fitted a few
    degrees off level (a tilt the levelling missed) is not at one height everywhere."""
    if floor is None:
        return None
    n = floor.normal
    return float(-(floor.offset + n[0] * e.center[0] + n[1] * e.center[1]) / n[2])


def _face_tol(recess: float) -> float:
    """How far (m) an occluder's depth may be from ``recess`` for it to be the wall face."""
    return max(_SILL_TOL_M, _SILL_TOL_FRACTION * recess)


def _is_wall_face(occluder_depth: float, recess: float, params: RuleParams) -> bool:
    """Is an occluder ``occluder_depth`` (m) in front of the plane the edge of a wall that
    stands ``recess`` (m) in front of it, at a frame's depth (or of a casing proud of it)?"""
    tol = _face_tol(recess)
    return (
        math.isfinite(occluder_depth)
        and params.recess_min_m <= recess <= params.recess_max_m
        and recess - tol <= occluder_depth <= recess + tol + _CASING_PROUD_M
    )


def _clamp(x: float, lo: float, hi: float) -> float:
    return min(max(x, lo), hi)


def decide(
    normals: NormalsResult, planes: PlanesResult, extents: ExtentsResult, params: RuleParams
) -> Decision:
    """Apply the four rules to every candidate plane.

    Parameters
    ----------
    normals : the normals stage's result (its points, aligned frame).
    planes : the planes and their point labels.
    extents : the planes' boxes and clipped sides.
    params : the stage's parameters.
    """
    if not planes.planes:
        return Decision(False, (), (), {}, f"no closed door: {planes.reason or 'no planes found'}")
    pts = normals.points.reshape(-1, 3).astype(np.float64)
    flat = planes.labels.ravel()
    order = np.argsort(flat, kind="stable")
    bounds = np.searchsorted(flat[order], np.arange(len(planes.planes) + 1))
    members = {p.id: pts[order[bounds[p.id] : bounds[p.id + 1]]] for p in planes.planes}
    for pid, m in members.items():
        if len(m) > _MAX_WALL_SAMPLES:
            members[pid] = m[:: len(m) // _MAX_WALL_SAMPLES + 1]
    ext = {e.plane_id: e for e in extents.extents}
    cos_h = math.cos(math.radians(params.parallel_tol_deg))
    horizontal = {p.id for p in planes.planes if abs(p.normal[2]) > cos_h}
    vertical = [p for p in planes.planes if abs(p.normal[2]) < math.sin(math.radians(45.0))]
    walls = [p for p in vertical if _angle_from_x(p.normal) <= params.parallel_tol_deg]
    extension = wall_extensions(pts[(flat < 0) & normals.valid.ravel()], walls)
    cands = [p for p in vertical if p.n_points >= params.min_door_points]
    jambs = [p for p in vertical if _angle_from_x(p.normal) > 45.0]
    floors = [p for p in planes.planes if p.id in horizontal and p.centroid[2] < -_FLOOR_BELOW_M]
    # the floor is the lowest of them: a table or a cabinet top below the sensor can hold more
    # points than the floor beyond it
    floors = [p for p in floors if p.n_points >= params.min_door_points] or floors
    floor = min(floors, key=lambda p: p.centroid[2]) if floors else None
    seen = pts[normals.valid.ravel()]
    results = [
        _evaluate(
            p,
            ext[p.id],
            walls,
            jambs,
            members,
            extension,
            seen,
            params,
            _floor_under(floor, ext[p.id]),
        )
        for p in cands
    ]
    results.sort(key=lambda c: (-c.n_passed, -planes.planes[c.plane_id].n_points))
    doors = tuple(c for c in results if c.is_door)
    floor_z = None if floor is None else float(floor.centroid[2])
    roles = _roles(planes.planes, results, walls, horizontal, ext, floor_z)
    if doors:
        d = doors[0]
        reason = f"closed door: plane {d.plane_id} passes all four rules: {d.size_text()}"
    elif not vertical:
        reason = "no closed door: no vertical plane in view"
    elif not results:
        reason = (
            f"no closed door: no vertical plane has {params.min_door_points} points "
            "(rules.min_door_points)"
        )
    else:
        best = results[0]
        fail = best.first_failure()
        assert fail is not None
        reason = (
            f"no closed door: best candidate plane {best.plane_id} fails rule {fail.rule} "
            f"({fail.name}: {fail.detail or fail.value})"
        )
    return Decision(bool(doors), doors, tuple(results), roles, reason)


def wall_extensions(free: np.ndarray, walls: list[Plane]) -> dict[int, np.ndarray]:
    """Returns in no plane that lie on a wall plane: the wall beyond what segmentation kept.

    Seen along the wall, the stretch beyond the door meets the rays at 70-80 degrees: its
    depth steps between quantization levels every pixel or two, the normals there are a blend,
    and region growing leaves it out, while the same wall's nearer stretch gives a plane. Its
    returns still lie on that plane (the axial noise, projected on the wall's normal, shrinks
    with the cosine of the incidence), so "wall support in one plane or two" can count them.

    Parameters
    ----------
    free : (N, 3) valid points in no plane, metres, aligned frame.
    walls : the wall planes.

    Returns
    -------
    wall id -> (M, 3) of ``free`` within the wall's inlier band
    (``max(2.5 x threshold, 2 cm)``), at most ``_MAX_WALL_SAMPLES`` of them.
    """
    if len(free) > 4 * _MAX_WALL_SAMPLES:
        free = free[:: len(free) // (4 * _MAX_WALL_SAMPLES) + 1]
    out: dict[int, np.ndarray] = {}
    for w in walls:
        tol = max(_EXTENSION_TOL_FACTOR * w.threshold, _EXTENSION_TOL_MIN_M)
        on = free[np.abs(free @ w.normal + w.offset) < tol]
        if len(on) > _MAX_WALL_SAMPLES:
            on = on[:: len(on) // _MAX_WALL_SAMPLES + 1]
        out[w.id] = on.astype(np.float64)
    return out


def _side_span(
    wall_pts: np.ndarray,
    center: np.ndarray,
    axes: np.ndarray,
    a_edge: float,
    b_lo: float,
    b_hi: float,
    sign: int,
    robust: bool = False,
) -> tuple[float, float] | None:
    """Where a wall's points lie beyond one door edge: ``(start, end)`` in metres from the edge.

    Only points at the door's height count. ``sign`` +1 looks beyond the left (+width) edge,
    -1 beyond the right one. None when the wall has no point there (``robust``: fewer than
    ``_EXTENSION_MIN_POINTS``; the span is then that of the 2nd to 98th percentile, so a few
    stray returns do not make support).
    """
    rel = (wall_pts - center) @ axes[:, :2]
    a, b = rel[:, 0] * sign - a_edge * sign, rel[:, 1]
    sel = (a >= -_EDGE_SLACK_M) & (b >= b_lo) & (b <= b_hi)
    if not sel.any() or (robust and sel.sum() < _EXTENSION_MIN_POINTS):
        return None
    av = a[sel]
    if robust:
        lo, hi = np.percentile(av, [2, 98])
        return float(lo), float(hi)
    return float(av.min()), float(av.max())


def _wall_behind(wall_pts: np.ndarray, e: Extent, params: RuleParams) -> tuple[float, float] | None:
    """``(depth, gap)`` of a wall's points beside either vertical edge of the box ``e`` when
    they stand level with its plane or behind it (median depth in front of it <= 0, m) and
    bear at least ``min_support_m`` of its height within ``max_gap_m`` of the edge; else None.

    Measured on the points beside the edge, not by extending the wall's plane to the box, as
    a small wall piece's fitted tilt carries far.
    """
    rel = (wall_pts - e.center) @ e.axes
    half = e.size / 2
    in_height = np.abs(rel[:, 1]) <= half[1]
    out: tuple[float, float] | None = None
    for sign in (1, -1):
        a = rel[:, 0] * sign - half[0]
        sel = in_height & (a >= -_EDGE_SLACK_M) & (a <= params.max_gap_m)
        if sel.sum() < _EXTENSION_MIN_POINTS:
            continue
        depth = float(np.median(rel[sel, 2]))
        b = rel[sel, 1]
        if depth > 0 or float(b.max() - b.min()) < params.min_support_m:
            continue
        gap = max(0.0, float(a[sel].min()))
        if out is None or gap < out[1]:
            out = (depth, gap)
    return out


def _wall_above(e: Extent, walls: list[tuple[float, np.ndarray]]) -> tuple[float, float] | None:
    """``(gap, recess)``: how far above the box's top edge the nearest of ``walls`` (each its
    recess and points) has returns across the box's width (2nd percentile of their heights
    over the edge, m), and that wall's recess; None when none has ``_EXTENSION_MIN_POINTS``
    there."""
    half = e.size / 2
    best: tuple[float, float] | None = None
    for recess, pts in walls:
        rel = (pts - e.center) @ e.axes[:, :2]
        b = rel[(np.abs(rel[:, 0]) <= half[0]) & (rel[:, 1] >= half[1] - _EDGE_SLACK_M), 1]
        if len(b) < _EXTENSION_MIN_POINTS:
            continue
        gap = float(np.percentile(b, 2)) - half[1]
        if best is None or gap < best[0]:
            best = (gap, recess)
    return best


def _hidden_by_furniture(
    e: Extent, sides: list[tuple[str, tuple[float, float, float, int]]], params: RuleParams
) -> str | None:
    """The side ("left" or "right") whose frame something far in front hides, or None.

    A cabinet beside a door, seen from across it, hides the wall and the jamb on its side:
    the nearest "wall" there is the cabinet's front, further in front than any frame is deep,
    and it also occludes the leaf's edge. That side then says nothing about the frame depth;
    the other side's wall, at a frame's depth, alone measures it.
    """
    if len(sides) != 2:
        return None
    fits = [params.recess_min_m <= s[0] <= params.recess_max_m for _, s in sides]
    if fits[0] == fits[1]:
        return None
    name, (recess, _, _, _) = sides[0] if not fits[0] else sides[1]
    depth = _deep_occluder(e, name, params)
    if (
        recess > params.recess_max_m
        and depth is not None
        and abs(depth - recess) <= _face_tol(recess)
    ):
        return name
    return None


def _deep_occluder(e: Extent, name: str, params: RuleParams) -> float | None:
    """Depth in front of the plane of what occludes its ``name`` edge, when that stands
    further in front than any frame is deep (``recess_max_m``: furniture, not a jamb)."""
    depth = e.occluder_depth.get(name, math.nan)
    if (
        e.clip_reason.get(name) == "occluded"
        and math.isfinite(depth)
        and depth > params.recess_max_m
    ):
        return depth
    return None


def _screened_side(
    e: Extent,
    left: tuple[float, float, float, int] | None,
    right: tuple[float, float, float, int] | None,
    walls: list[Plane],
    params: RuleParams,
) -> tuple[str, float] | None:
    """The side ("left" or "right") and the depth in front of the plane of something that
    screens that side's frame from view, when a wall bears the other side; else None.

    A cabinet or a bookcase beside a door, seen from across it, hides the wall and the jamb on
    its side along the whole edge: the leaf's edge there is occluded over its height by
    something further in front than any frame is deep (``recess_max_m``). That side can show
    no support, and shows no absence of it either (as rule 3 takes it, see
    :func:`_hidden_by_furniture`); the other side must show its edge, seen whole, and a
    wall's plane (parallel to it, not a jamb's) bearing ``min_support_m`` beside it, not the
    weaker evidence of a reveal or an occluding edge.
    """
    for name, own, other in (("left", left, right), ("right", right, left)):
        depth = _deep_occluder(e, name, params)
        if (
            depth is not None
            and not e.clipped.get("right" if name == "left" else "left")
            and (own is None or own[2] < params.min_support_m)
            and other is not None
            and any(w.id == other[3] for w in walls)
            and other[2] >= params.min_support_m
            and e.occluded_length.get(name, 0.0) >= _SCREENED_SHARE * e.size[1]
        ):
            return name, depth
    return None


def _chain(
    pieces: list[tuple[float, float, float, int, int]],
    allowed_first: Callable[[float], float],
    max_gap: float,
) -> tuple[float, float, float, int] | None:
    """Join wall pieces ``(start, end, recess, id, n_points)`` outwards from a door edge.

    Returns ``(recess, gap, support, id)`` of the joined support, the recess and id being the
    largest piece's, or None when no piece starts close enough to the edge.
    """
    todo = sorted(pieces)
    first = [p for p in todo if p[0] <= allowed_first(p[2])]
    if not first:
        return None
    chain = list(first)
    end = max(p[1] for p in chain)
    for p in todo:
        if p not in chain and p[0] <= end + max_gap:
            chain.append(p)
            end = max(end, p[1])
    start = max(0.0, min(p[0] for p in chain))
    main = max(chain, key=lambda p: p[4])
    return main[2], start, max(0.0, end - start), main[3]


def _support_name(found: tuple[float, float, float, int] | None) -> str:
    if found is None:
        return "-"
    if found[3] == _REVEAL_ID:
        return "the jamb's reveal"
    return f"plane {found[3]}" if found[3] >= 0 else "the occluding edge"


def jamb_reveal(
    points: np.ndarray, e: Extent, sign: int, params: RuleParams, noise_m: float = 0.01
) -> tuple[float, float, float] | None:
    """The reveal of the jamb beside one vertical edge of a door plane, from the returns alone.

    The reveal is the surface across the frame's depth, from the leaf's edge to the wall
    face, perpendicular to both. It is taken to be there when the returns in front of the plane,
    just beyond the edge and at the door's height, hold a strip at one width coordinate whose
    depths run without a hole from the leaf up to a frame's depth.

    Parameters
    ----------
    points : (N, 3) valid returns, metres, aligned frame.
    e : the door plane's box.
    sign : +1 for the left (+width) edge, -1 for the right one.
    params : the rules' parameters.
    noise_m : the door plane's inlier distance: returns nearer the plane than
        ``_REVEAL_NOISE_FACTOR`` times it may be the plane's own, and the reveal must run at least
        ``_REVEAL_MIN_DEPTH_M`` beyond that.

    Returns
    -------
    ``(depth, gap, span)``: the reveal's front (the wall face) in front of the plane, its
    distance beyond the edge and its height span, metres; None when there is no such strip.
    """
    return _reveal_in(_reveal_zone(points, e, params, noise_m), e, sign, params)


def _reveal_zone(
    points: np.ndarray, e: Extent, params: RuleParams, noise_m: float
) -> tuple[np.ndarray, float, float]:
    """The returns where either edge's reveal can be, in the box's coordinates (width, height,
    depth in front): beside the plane at its height, at a frame's depth in front of it; with the
    depth band's limits."""
    half = e.size / 2
    d_lo = max(0.5 * params.recess_min_m, _REVEAL_NOISE_FACTOR * noise_m, _REVEAL_BIN_M)
    d_hi = params.recess_max_m + _CASING_PROUD_M
    depth = points @ e.axes[:, 2]
    base = float(e.center @ e.axes[:, 2])
    near = points[(depth >= base + d_lo) & (depth <= base + d_hi)]
    rel = (near - e.center) @ e.axes
    keep = (
        (np.abs(rel[:, 1]) <= half[1])
        & (np.abs(rel[:, 0]) >= half[0] - 2 * _EDGE_SLACK_M)
        & (np.abs(rel[:, 0]) <= half[0] + params.max_gap_m)
    )
    return rel[keep], d_lo, d_hi


def _reveal_in(
    zone: tuple[np.ndarray, float, float], e: Extent, sign: int, params: RuleParams
) -> tuple[float, float, float] | None:
    """:func:`jamb_reveal` from the returns of :func:`_reveal_zone`."""
    rel, d_lo, d_hi = zone
    a = rel[:, 0] * sign - e.size[0] / 2
    sel = (a >= -2 * _EDGE_SLACK_M) & (a <= params.max_gap_m)
    if int(sel.sum()) < _EXTENSION_MIN_POINTS:
        return None
    a_sel, b_sel, d_sel = a[sel], rel[sel, 1], rel[sel, 2]
    a0 = float(np.median(a_sel))
    on = np.abs(a_sel - a0) <= _REVEAL_HALF_M
    if int(on.sum()) < _EXTENSION_MIN_POINTS:
        return None
    depth, height = d_sel[on], b_sel[on]
    front = float(np.percentile(depth, 95))
    if not max(params.recess_min_m, d_lo + _REVEAL_MIN_DEPTH_M) <= front <= d_hi:
        return None
    n_bins = max(1, int((front - d_lo) / _REVEAL_BIN_M))
    counts, _ = np.histogram(depth, bins=n_bins, range=(d_lo, front))
    if float(np.mean(counts > 0)) < _REVEAL_COVER:
        return None
    b_lo, b_hi = np.percentile(height, [5, 95])
    return front, max(0.0, a0), float(b_hi - b_lo)


def _hidden_strip(e: Extent, axis: int, sign: int, depth: float) -> float:
    """Width (m) of the strip of plane an edge at ``depth`` in front of it hides from the sensor.

    The edge of the box along ``axis`` (0 width, 1 height) on side ``sign``; the strip is the
    depth times the tangent of the angle between the ray to that edge and the plane's normal,
    in the plane of the normal and that axis.
    """
    edge = e.center + e.axes[:, axis] * sign * e.size[axis] / 2
    ray = edge / max(float(np.linalg.norm(edge)), 1e-9)
    along = abs(float(ray @ e.axes[:, axis]))
    across = max(abs(float(ray @ e.axes[:, 2])), 1e-3)
    return max(0.0, depth) * min(along / across, 5.0)


def _occluded_strip(e: Extent, sign: int, recess: float) -> float:
    """Width (m) of leaf hidden on a side the jamb occludes (:func:`_hidden_strip` of that
    vertical edge at the recess); 0 on a side that is not occluded."""
    side = "left" if sign > 0 else "right"
    if not e.clipped.get(side) or e.clip_reason.get(side) != "occluded":
        return 0.0
    return _hidden_strip(e, 0, sign, recess)


def _allowed_gap(e: Extent, sign: int, recess: float, params: RuleParams) -> float:
    """Largest gap between a door edge and its wall: ``max_gap_m``, plus the strip of leaf
    the jamb hides on that side (:func:`_occluded_strip`)."""
    return params.max_gap_m + _occluded_strip(e, sign, recess)


def _evaluate(
    door: Plane,
    e: Extent,
    walls: list[Plane],
    jambs: list[Plane],
    members: dict[int, np.ndarray],
    extension: dict[int, np.ndarray],
    seen: np.ndarray,
    params: RuleParams,
    floor_z: float | None,
) -> Candidate:
    half = e.size / 2
    bottom = float((e.center - e.axes[:, 1] * half[1])[2])
    # a plane that reaches further below "the floor" than a door's foot may stand off it shows
    # that the horizontal plane is not the floor under it: with the floor out of view (a
    # narrow field, a sensor looking up) the lowest horizontal plane can be a table top
    floor_above = (
        floor_z if floor_z is not None and bottom < floor_z - params.max_floor_gap_m else None
    )
    if floor_above is not None:
        floor_z = None
    # rules 2 and 3 look for walls in front of the door plane, beside its vertical edges; the
    # support on a side is a chain of wall pieces (a casing, then the wall beyond it) that
    # starts at the edge and has no hole wider than max_gap_m
    best: dict[int, tuple[float, float, float, int] | None] = {1: None, -1: None}
    pieces: dict[int, list[tuple[float, float, float, int, int]]] = {1: [], -1: []}
    behind: tuple[float, float, int] | None = None  # (depth <= 0, gap, id) of a wall behind
    for w in walls:
        if w.id == door.id:
            continue
        denom = float(w.normal @ door.normal)
        if abs(denom) < _RECESS_COS:
            continue  # a depth along the plane's normal means nothing from a wall across it
        recess = -float(w.normal @ e.center + w.offset) / denom
        if recess <= 0:
            # a wall level with the plane or behind it, beside an edge: the plane stands in
            # front of that wall (the back of a bookcase against it), not recessed in it
            level = _wall_behind(members[w.id], e, params)
            if level is not None and (behind is None or level[1] < behind[1]):
                behind = (level[0], level[1], w.id)
            continue
        own: dict[int, tuple[float, float] | None] = {}
        for sign in (1, -1):
            span = _side_span(
                members[w.id], e.center, e.axes, half[0] * sign, -half[1], half[1], sign
            )
            own[sign] = span
            if span is not None:
                pieces[sign].append((span[0], span[1], recess, w.id, len(members[w.id])))
        more = extension.get(w.id)
        if more is None or len(more) < _EXTENSION_MIN_POINTS:
            continue
        for sign in (1, -1):
            # the wall's own plane reaches the door on the other side: only then do returns on
            # that plane beyond this edge continue the same wall, rather than a far-flung
            # plane's extrapolation meeting some unrelated surface
            other = own[-sign]
            if (
                own[sign] is not None
                or other is None
                or other[0] > _allowed_gap(e, -sign, recess, params)
            ):
                continue
            # the floor and the head meet the wall's plane along lines: keep clear of them
            b_in = half[1] * (1.0 - 2.0 * _EXTENSION_BAND)
            span = _side_span(more, e.center, e.axes, half[0] * sign, -b_in, b_in, sign, True)
            if span is not None:
                pieces[sign].append((span[0], span[1], recess, w.id, len(members[w.id])))
    for sign in (1, -1):
        fitting = [p for p in pieces[sign] if params.recess_min_m <= p[2] <= params.recess_max_m]

        def allowed(recess: float, s: int = sign) -> float:
            return _allowed_gap(e, s, recess, params)

        for group in (fitting, pieces[sign]):
            chain = _chain(group, allowed, params.max_gap_m)
            if chain is not None:
                best[sign] = chain
                break
    # at an oblique view the far wall is seen at grazing incidence and may give no plane, while
    # the jamb on that side faces the sensor: a jamb standing in front of the door plane along
    # the edge bounds the door there too, and its front edge gives the frame depth
    for j in jambs:
        if j.id == door.id or abs(float(j.normal @ e.axes[:, 0])) < _JAMB_COS:
            continue
        rel = (members[j.id] - e.center) @ e.axes
        depth = float(np.percentile(rel[:, 2], 95))
        if depth <= 0:
            continue
        a_mid = float(np.median(rel[:, 0]))
        b_lo, b_hi = np.percentile(rel[:, 1], [5, 95])
        overlap = float(min(b_hi, half[1]) - max(b_lo, -half[1]))
        for sign in (1, -1):
            gap = sign * a_mid - half[0]
            if not (-_EDGE_SLACK_M * 2 <= gap <= params.max_gap_m) or overlap <= 0:
                continue
            gap = max(0.0, gap)
            in_range = params.recess_min_m <= depth <= params.recess_max_m
            key = (0 if in_range else 1, 0 if overlap >= params.min_support_m else 1, gap)
            cur = best[sign]
            if cur is None or key < (
                0 if params.recess_min_m <= cur[0] <= params.recess_max_m else 1,
                0 if cur[2] >= params.min_support_m else 1,
                cur[1],
            ):
                best[sign] = (depth, gap, overlap, j.id)
    # seen along the wall, the far wall gives no return at all, and the jamb's reveal, which
    # faces the sensor, holds too few pixels for a plane of its own (its returns join the
    # planes around it): the returns themselves show it standing at the edge
    # (not looked for beside a plane that fails rule 1 itself or is wider than any door: it
    # fails whatever bears it)
    zone: tuple[np.ndarray, float, float] | None = None
    hopeless = (
        _angle_from_x(door.normal) > params.parallel_tol_deg
        or e.size[0] > params.door_width_m + params.width_tol_m
    )
    for sign in (1, -1):
        cur = best[sign]
        if hopeless or (cur is not None and cur[2] >= params.min_support_m):
            continue
        if e.clip_reason.get("left" if sign > 0 else "right") == "border":
            continue  # the image ends at that edge: whatever stands beyond it is not in view
        if zone is None:
            zone = _reveal_zone(seen, e, params, door.threshold)
        reveal = _reveal_in(zone, e, sign, params)
        if reveal is not None and (cur is None or reveal[2] >= params.min_support_m):
            best[sign] = (*reveal, _REVEAL_ID)
    # seen along the wall, the near-side wall may be too oblique to give a plane at all; what
    # the sensor does see there is that the leaf's edge is hidden by something standing in front
    # of it at a frame's depth: the edge of the wall or of the casing
    for sign, side_name in ((1, "left"), (-1, "right")):
        depth_occ = e.occluder_depth.get(side_name, math.nan)
        length_occ = e.occluded_length.get(side_name, 0.0)
        if (
            best[sign] is None
            and e.clip_reason.get(side_name) == "occluded"
            and math.isfinite(depth_occ)
        ):
            if params.recess_min_m <= depth_occ <= params.recess_max_m:
                hidden = _occluded_strip(e, sign, depth_occ)
                best[sign] = (depth_occ, hidden, length_occ, -1)
    left, right = best[1], best[-1]
    checks: list[Check] = []
    # rule 1
    angles = [_angle_from_x(door.normal)]
    for support_side in (left, right):
        if support_side is not None:
            wall_plane = next((w for w in walls if w.id == support_side[3]), None)
            if wall_plane is not None:  # a jamb's normal is perpendicular by nature
                angles.append(_angle_from_x(wall_plane.normal))
    ang = max(angles)
    worst = "the door plane's" if ang == angles[0] else "a wall's beside it"
    checks.append(
        Check(
            1,
            "parallel",
            ang,
            params.parallel_tol_deg,
            ang <= params.parallel_tol_deg,
            params.parallel_tol_deg - ang,
            "deg",
            f"normal {ang:.1f}° from the x axis, {worst} the furthest "
            f"({'within' if ang <= params.parallel_tol_deg else 'over'} "
            f"{params.parallel_tol_deg:g}°)",
        )
    )
    # rule 2
    sup_l = left[2] if left else 0.0
    sup_r = right[2] if right else 0.0
    screened = _screened_side(e, left, right, walls, params)
    missing = [name for name, s in (("left", left), ("right", right)) if s is None]
    if screened is not None:
        # that side says nothing either way: the other side's support alone is measured
        name, depth = screened
        missing = [m for m in missing if m != name]  # nor is its depth asked for (rule 3)
        support, found = (sup_r, right) if name == "left" else (sup_l, left)
        passed2 = True
        detail2 = (
            f"support {support:.2f} m {'right' if name == 'left' else 'left'} "
            f"({_support_name(found)}); the {name} side hidden by something "
            f"{depth:.2f} m in front"
        )
    else:
        support = min(sup_l, sup_r)
        passed2 = support >= params.min_support_m and not missing
        detail2 = (
            f"no wall or jamb within {params.max_gap_m} m on the {' and '.join(missing)}"
            if missing
            else f"support {sup_l:.2f} m left ({_support_name(left)}), "
            f"{sup_r:.2f} m right ({_support_name(right)})"
        )
    checks.append(
        Check(
            2,
            "between_walls",
            support,
            params.min_support_m,
            passed2,
            support - params.min_support_m,
            "m",
            detail2,
        )
    )
    # rule 3
    sides = [(name, s) for name, s in (("left", left), ("right", right)) if s is not None]
    # a side screened from view (rule 2) says nothing of the frame's depth either
    hidden_by = screened[0] if screened is not None else _hidden_by_furniture(e, sides, params)
    recesses = [s[0] for name, s in sides if name != hidden_by]
    if recesses:
        r_lo, r_hi = min(recesses), max(recesses)
        margin3 = min(r_lo - params.recess_min_m, params.recess_max_m - r_hi)
        value3: float | None = float(np.mean(recesses))
        detail3 = f"door {r_lo:.3f}-{r_hi:.3f} m behind the wall"
        if hidden_by is not None:
            depth = e.occluder_depth[hidden_by]
            detail3 += f" on the {'right' if hidden_by == 'left' else 'left'}; its {hidden_by} "
            detail3 += f"edge hidden by something {depth:.2f} m in front"
    else:
        margin3, value3, detail3 = (
            -math.inf,
            None,
            "no wall in front of the door plane to measure from",
        )
    if behind is not None:
        margin3 = min(margin3, behind[0] - params.recess_min_m)
        detail3 += f"; plane {behind[2]} beside it stands {-behind[0]:.3f} m behind it"
    if missing and recesses:
        # both sides are needed: the depth measured on one says nothing of the other
        margin3 = -math.inf
        detail3 += f"; nothing on the {' and '.join(missing)} to measure it from"
    checks.append(
        Check(
            3,
            "recess",
            value3,
            (params.recess_min_m, params.recess_max_m),
            margin3 >= 0 and not missing,
            margin3,
            "m",
            detail3,
        )
    )
    # rule 4: intervals of sizes consistent with what was seen
    w_lo = float(e.size[0])
    w_hi = w_lo
    w_hidden = 0.0  # what the occluding edges must hide, at the least
    for sign, side_name, found in ((1, "left", left), (-1, "right", right)):
        if not e.clipped.get(side_name):
            continue
        if found is None:
            w_hi = math.inf
            continue
        # an occluding edge hides a strip of leaf as wide as the frame depth times the tangent
        # of the view angle, behind the wall's edge, whatever the gap to that wall
        # (furniture standing in front of the wall hides as much as its own depth allows)
        occ = e.occluder_depth.get(side_name, math.nan)
        hidden = _occluded_strip(e, sign, max(found[0], occ) if math.isfinite(occ) else found[0])
        w_hi += max(found[1], hidden) + _EDGE_SLACK_M
        if _is_wall_face(occ, found[0], params):  # the wall's own edge hides the strip
            w_hidden += _occluded_strip(e, sign, found[0])
    if e.clipped.get("left") and e.clipped.get("right"):
        # a strip cut on both sides is bounded by nothing seen: what it belongs to could be
        # anything (the face of a swung leaf seen along the wall gives such strips); only the
        # far edge in view, where the jamb stands, says the near one is the door's, hidden
        w_hidden = 0.0
    h_lo = float(e.size[1])
    h_hi = h_lo
    if e.clipped.get("top"):
        # hidden behind a head jamb or lintel in front: a strip of the frame's depth times the
        # tangent of the view angle; cut by the image border or missing data: unknown
        depth_top = e.occluder_depth.get("top", math.nan)
        supports = [(s[0], members[s[3]]) for s in (left, right) if s and s[3] >= 0]
        above = _wall_above(e, supports) if e.clip_reason.get("top") == "missing" else None
        if e.clip_reason.get("top") == "occluded" and math.isfinite(depth_top):
            h_hi += _hidden_strip(e, 1, 1, depth_top)
        elif above is not None and above[0] <= params.max_gap_m:
            # missing returns at the top, but the supporting wall runs on just above it: the
            # plane ends there, less what the wall's edge hides
            h_hi += max(above[0], 0.0) + _hidden_strip(e, 1, 1, above[1]) + _EDGE_SLACK_M
        else:
            h_hi = math.inf
    if e.clipped.get("bottom"):
        bottom_z = float((e.center - e.axes[:, 1] * half[1])[2])
        if floor_z is not None:  # a hidden bottom edge is at most down at the floor
            h_hi += max(0.0, bottom_z - floor_z) + _EDGE_SLACK_M
        else:
            h_hi = math.inf
    frac = params.min_seen_fraction
    checks.append(
        _interval_check(
            4, "width", w_lo, w_hi, params.door_width_m, params.width_tol_m, frac, w_hidden
        )
    )
    checks.append(
        _interval_check(4, "height", h_lo, h_hi, params.door_height_m, params.height_tol_m, frac)
    )
    # a size is only a door's size when the plane fills its box (not a sliver spanning it)
    checks.append(
        Check(
            4,
            "fill",
            e.fill,
            params.min_fill,
            e.fill >= params.min_fill,
            e.fill - params.min_fill,
            "",
            f"{100 * e.fill:.0f}% of the box holds points",
        )
    )
    # a hinged door stands on the floor: a measured bottom edge must be at floor height
    # a bottom edge hidden by the wall's own face (the occluder stands at the frame depth) is
    # a sill: the wall runs on below the opening, which can then hide only a strip of the
    # frame depth times the tangent of the view angle; a door's foot is not hidden that way
    depth_bottom = e.occluder_depth.get("bottom", math.nan)
    sill = (
        e.clipped.get("bottom")
        and e.clip_reason.get("bottom") == "occluded"
        and floor_z is not None
        and value3 is not None
        and math.isfinite(depth_bottom)
        and abs(depth_bottom - value3) <= _face_tol(value3)
    )
    if sill:
        assert floor_z is not None
        hidden = _hidden_strip(e, 1, -1, depth_bottom)
        gap = bottom - floor_z - hidden
        checks.append(
            Check(
                4,
                "on_floor",
                gap,
                params.max_floor_gap_m,
                gap <= params.max_floor_gap_m,
                params.max_floor_gap_m - gap,
                "m",
                f"bottom edge hidden by the wall face (a sill): {gap:+.2f} m above the floor "
                f"once the {hidden:.2f} m such an edge can hide is allowed for",
            )
        )
    elif e.clipped.get("bottom") or floor_z is None:
        why = "bottom edge not seen" if e.clipped.get("bottom") else "no floor in view"
        if floor_above is not None:
            why += (
                f" (the lowest horizontal plane, {floor_above - bottom:.2f} m above the "
                "plane's foot, is not the floor under it)"
            )
        checks.append(Check(4, "on_floor", None, params.max_floor_gap_m, True, None, "m", why))
    else:
        gap = bottom - floor_z
        checks.append(
            Check(
                4,
                "on_floor",
                gap,
                params.max_floor_gap_m,
                abs(gap) <= params.max_floor_gap_m,
                params.max_floor_gap_m - abs(gap),
                "m",
                f"bottom edge {gap:+.2f} m from the floor (±{params.max_floor_gap_m:g} m allowed)",
            )
        )
    # best estimates of size and centre: the nominal size, clamped to what was seen (the
    # measured size where both edges were seen)
    width = _clamp(params.door_width_m, w_lo, w_hi)
    height = _clamp(params.door_height_m, h_lo, h_hi)
    a_l, a_r = half[0], -half[0]
    if e.clipped.get("left") and not e.clipped.get("right"):
        a_l = a_r + width
    elif e.clipped.get("right") and not e.clipped.get("left"):
        a_r = a_l - width
    elif e.clipped.get("left") and e.clipped.get("right") and left and right:
        a_l, a_r = half[0] + left[1], -half[0] - right[1]
    b_t, b_b = half[1], -half[1]
    if e.clipped.get("bottom") and floor_z is not None:
        # the door stands on the floor: its hidden bottom edge is at floor height
        rise = float(e.axes[2, 1]) if abs(float(e.axes[2, 1])) > 0.5 else 1.0
        b_b = min(b_b, (floor_z - float(e.center[2])) / rise)
        height = _clamp(params.door_height_m, max(h_lo, b_t - b_b), h_hi)
        if e.clipped.get("top"):
            b_t = b_b + height
    elif e.clipped.get("top") and not e.clipped.get("bottom"):
        b_t = b_b + height
    elif e.clipped.get("bottom") and not e.clipped.get("top"):
        b_b = b_t - height
    center = e.center + e.axes[:, 0] * (a_l + a_r) / 2 + e.axes[:, 1] * (b_t + b_b) / 2
    return Candidate(
        door.id,
        tuple(checks),
        left[3] if left and left[3] >= 0 else None,
        right[3] if right and right[3] >= 0 else None,
        (w_lo, w_hi),
        (h_lo, h_hi),
        float(width),
        float(height),
        center,
        dict(e.clipped),
    )


def _roles(
    planes: tuple[Plane, ...],
    cands: list[Candidate],
    walls: list[Plane],
    horizontal: set[int],
    ext: dict[int, Extent],
    floor_z: float | None,
) -> dict[int, str]:
    """Each plane's role for people; a horizontal plane is "floor" when level with the floor
    the rules stood doors on (within ``_FLOOR_ROLE_TOL_M``), not a table top above it."""
    roles: dict[int, str] = {}
    wall_ids = {w.id for w in walls}
    support = {i for c in cands for i in (c.wall_left, c.wall_right) if i is not None}
    door_ids = {c.plane_id for c in cands if c.is_door}
    near_door = [ext[i] for i in door_ids]
    for p in planes:
        if p.id in door_ids:
            roles[p.id] = "door"
        elif p.id in horizontal:
            level = floor_z is not None and abs(p.centroid[2] - floor_z) < _FLOOR_ROLE_TOL_M
            roles[p.id] = "floor" if level else "rejected"
        elif p.id in support or (
            p.id in wall_ids and not any(c.plane_id == p.id and c.n_passed >= 3 for c in cands)
        ):
            roles[p.id] = "wall"
        elif any(c.plane_id == p.id and c.checks[0].passed for c in cands):
            roles[p.id] = "door_candidate"
        elif abs(p.normal[1]) > 0.8 and any(
            float(np.linalg.norm((ext[p.id].center - d.center)[:2])) < 0.5 * d.width + 0.4
            for d in near_door
        ):
            roles[p.id] = "frame"
        else:
            roles[p.id] = "rejected"
    return roles
