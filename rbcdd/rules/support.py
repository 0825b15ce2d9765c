"""What bears a door plane's vertical edges (rules 2 and 3 read it).

:func:`wall_support` finds, per side, a :class:`Support`: wall pieces chained outwards from the
edge (:func:`wall_pieces`; with :func:`wall_extensions`, the returns segmentation left out that
lie on a wall's plane), else a jamb facing the sensor, the returns of the jamb's reveal
(:func:`rbcdd.rules.reveals.jamb_reveal`), or the edge occluding the leaf at a frame's depth.
:func:`wall_behind` finds a wall that stands level with the plane or behind it. Furniture that
screens one side is recognised here too (:func:`_screened_side`, :func:`_hidden_by_furniture`)."""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np
from numba import njit

from rbcdd.exact import median_kernel, percentile_kernel
from rbcdd.extents import Extent
from rbcdd.params import RuleParams
from rbcdd.planes import Plane
from rbcdd.rules.geometry import (
    _CASING_PROUD_M,
    _EDGE_SLACK_M,
    _EXTENSION_BAND,
    _EXTENSION_MIN_POINTS,
    _EXTENSION_TOL_FACTOR,
    _EXTENSION_TOL_MIN_M,
    _FLOOR_BELOW_M,
    _JAMB_COS,
    _MAX_WALL_SAMPLES,
    _OCCLUDING_EDGE_ID,
    _RECESS_COS,
    _REVEAL_ID,
    _SCREENED_SHARE,
    _allowed_gap,
    _angle_from_x,
    _deep_occluder,
    _face_tol,
    _occluded_strip,
)
from rbcdd.rules.reveals import reveal_in, reveal_zone

_FACE_NOISE_RATIO = 1.25  # a wall face this many inlier distances in front bounds a foot


@dataclass(frozen=True)
class Surroundings:
    """What the rules look at around the candidate planes of one scan (:func:`decide`).

    Attributes
    ----------
    walls : the wall planes (vertical, within ``parallel_tol_deg`` of facing the robot).
    jambs : the vertical planes more than 45 degrees off facing it.
    members : plane id -> (M, 3) points of the plane, sampled down to about
        ``_MAX_WALL_SAMPLES``, metres, aligned frame.
    extension : wall id -> (M, 3) returns in no plane on the wall's plane
        (:func:`wall_extensions`).
    seen : (N, 3) every valid return, metres, aligned frame.
    ledges : the planes within ``_LEDGE_TILT_DEG`` of level (:func:`ledge_at_foot`).
    """

    walls: Sequence[Plane]
    jambs: Sequence[Plane]
    members: Mapping[int, np.ndarray]
    extension: Mapping[int, np.ndarray]
    seen: np.ndarray
    ledges: Sequence[Plane] = ()


class Support(NamedTuple):
    """What bears a door plane beside one of its vertical edges (rules 2 and 3).

    Attributes
    ----------
    recess_m : how far in front of the door plane its front (the wall face) stands, m.
    gap_m : how far beyond the edge it starts, m (an occluding edge: the strip it hides).
    support_m : how much of it there is, m: the wall's width beyond the edge (wall pieces), or
        the stretch of the edge it runs along (a jamb, a reveal, an occluding edge).
    plane_id : the plane bearing it; ``_REVEAL_ID`` (-2) for a jamb's reveal's returns,
        ``_OCCLUDING_EDGE_ID`` (-1) for the edge occluding the leaf's edge.
    """

    recess_m: float
    gap_m: float
    support_m: float
    plane_id: int

    @property
    def is_plane(self) -> bool:
        """Whether a plane bears it (neither a reveal's returns nor an occluding edge)."""
        return self.plane_id >= 0


class SideSupport(NamedTuple):
    """What bears a door plane beside its left (+width) and right vertical edges: a
    :class:`Support` each, None where nothing does."""

    left: Support | None
    right: Support | None


class WallPiece(NamedTuple):
    """A wall's points beyond one vertical edge of a door plane, at its height: from
    ``start_m`` to ``end_m`` beyond the edge (m), the wall ``recess_m`` in front of the plane,
    its plane id and ``n_points`` (the largest piece of a chain names it). Pieces sort as
    tuples, by their start first."""

    start_m: float
    end_m: float
    recess_m: float
    plane_id: int
    n_points: int


class WallBehind(NamedTuple):
    """A wall level with a door plane or behind it beside a vertical edge: the median depth of
    its points there in front of the plane (m, <= 0), their gap to the edge (m), its plane."""

    depth_m: float
    gap_m: float
    plane_id: int


def _unsupported_sides(
    e: Extent, support: SideSupport, walls: Sequence[Plane], params: RuleParams
) -> tuple[tuple[str, float] | None, list[str]]:
    """The side screened from view with its screen's depth (:func:`_screened_side`), or None,
    and the other sides ("left", "right") that have no support."""
    screened = _screened_side(e, support, walls, params)
    missing = [name for name, s in zip(("left", "right"), support, strict=True) if s is None]
    if screened is not None:
        # that side says nothing either way, nor is its depth asked for (rule 3)
        missing = [m for m in missing if m != screened[0]]
    return screened, missing


def _support_name(found: Support | None) -> str:
    if found is None:
        return "-"
    if found.plane_id == _REVEAL_ID:
        return "the jamb's reveal"
    return f"plane {found.plane_id}" if found.is_plane else "the occluding edge"


def _screened_side(
    e: Extent, support: SideSupport, walls: Sequence[Plane], params: RuleParams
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
    left, right = support
    for name, own, other in (("left", left, right), ("right", right, left)):
        depth = _deep_occluder(e, name, params)
        if (
            depth is not None
            and not e.clipped.get("right" if name == "left" else "left")
            and (own is None or own.support_m < params.min_support_m)
            and other is not None
            and any(w.id == other.plane_id for w in walls)
            and other.support_m >= params.min_support_m
            and e.occluded_length.get(name, 0.0) >= _SCREENED_SHARE * e.size[1]
        ):
            return name, depth
    return None


def _hidden_by_furniture(
    e: Extent, sides: list[tuple[str, Support]], params: RuleParams
) -> str | None:
    """The side ("left" or "right") whose frame something far in front hides, or None.

    A cabinet beside a door, seen from across it, hides the wall and the jamb on its side:
    the nearest "wall" there is the cabinet's front, further in front than any frame is deep,
    and it also occludes the leaf's edge. That side then says nothing about the frame depth;
    the other side's wall, at a frame's depth, alone measures it.
    """
    if len(sides) != 2:
        return None
    fits = [params.recess_min_m <= s.recess_m <= params.recess_max_m for _, s in sides]
    if fits[0] == fits[1]:
        return None
    name, found = sides[0] if not fits[0] else sides[1]
    depth = _deep_occluder(e, name, params)
    if (
        found.recess_m > params.recess_max_m
        and depth is not None
        and abs(depth - found.recess_m) <= _face_tol(found.recess_m)
    ):
        return name
    return None


def _wall_above(
    e: Extent, walls: list[tuple[float, np.ndarray]], sign: int = 1
) -> tuple[float, float] | None:
    """``(gap, recess)``: how far above the box's top edge (``sign`` -1: below its bottom
    edge) the nearest of ``walls`` (each its recess and points) has returns across the box's
    width (2nd percentile of their distances beyond the edge, m), and that wall's recess;
    None when none has ``_EXTENSION_MIN_POINTS`` there."""
    half = e.size / 2
    best: tuple[float, float] | None = None
    for recess_m, pts in walls:
        rel = (pts - e.center) @ e.axes[:, :2]
        up = rel[:, 1] * sign
        b = up[(np.abs(rel[:, 0]) <= half[0]) & (up >= half[1] - _EDGE_SLACK_M)]
        if len(b) < _EXTENSION_MIN_POINTS:
            continue
        gap = float(np.percentile(b, 2)) - half[1]
        if best is None or gap < best[0]:
            best = (gap, recess_m)
    return best


class FaceBelow(NamedTuple):
    """The wall face running on directly below a plane's bottom edge (:func:`face_below`):
    how far down it runs from the edge (m), how far in front of the plane it stands (m), and
    how far below the edge its returns start (m, + below)."""

    run_m: float
    recess_m: float
    gap_m: float


def face_below(
    door: Plane, e: Extent, around: Surroundings, params: RuleParams
) -> FaceBelow | None:
    """The wall face directly below a plane's bottom edge, across the middle of its width: a
    wall standing in front of the plane by at most a frame's depth (``recess_max_m``, a casing
    proud of it included) whose returns start within ``max_gap_m`` below the edge; how far
    down they run (98th percentile) and that wall's depth in front of the plane. None when no
    wall has ``_EXTENSION_MIN_POINTS`` there, nor one nearer the plane than
    ``_FACE_NOISE_RATIO`` times either plane's inlier distance (far away, the leaf's foot and
    its wall can fall into one plane).

    A door's opening reaches the floor; a niche, a shelf recess or a window has the wall face
    below it, and how far that runs down is how high above the floor the opening starts, at
    the least, even when the floor itself is out of view.
    """
    half = e.size / 2
    best: FaceBelow | None = None
    for w in around.walls:
        r = _recess_of(w, door, e)
        if r is None or not 0 < r <= params.recess_max_m + _CASING_PROUD_M:
            continue
        if r < _FACE_NOISE_RATIO * max(w.threshold, door.threshold):
            continue  # within the planes' noise (far away) the face may be the plane's own foot
        rel = (around.members[w.id] - e.center) @ e.axes[:, :2]
        below = -rel[(np.abs(rel[:, 0]) <= 0.8 * half[0]) & (rel[:, 1] < -half[1]), 1] - half[1]
        if len(below) < _EXTENSION_MIN_POINTS:
            continue
        gap = float(np.percentile(below, 2))
        if gap > params.max_gap_m:
            continue
        run = float(np.percentile(below, 98))
        if best is None or run > best.run_m:
            best = FaceBelow(run, r, gap)
    return best


def ledge_at_foot(
    door: Plane, e: Extent, around: Surroundings, recess_m: float, params: RuleParams
) -> float | None:
    """Height (m, median) of the level surface a plane's foot stands on inside its frame: the
    returns of a plane within ``_LEDGE_TILT_DEG`` of level (``around.ledges``) under the
    middle of the box's width, within ``max_floor_gap_m`` of its bottom edge's height, between
    the plane and the wall face ``recess_m`` in front of it, and ``_FLOOR_BELOW_M`` or more
    below the sensor. None when no such plane has ``_EXTENSION_MIN_POINTS`` returns there.

    With no floor plane in view, what the foot stands on can still be: a sensor looking down
    into a recess sees a strip of it a few returns deep, too narrow to fit level (a strip
    15 cm deep fits 10-20 degrees off), whose near edge the image's border may cut at the
    wall's line. Under a door it is the floor, under a niche its sill; either way the opening
    ends there, which bounds how far a clipped bottom edge can run on.
    """
    half = e.size / 2
    foot = -half[1]
    slack = max(door.threshold, _EDGE_SLACK_M)
    best: tuple[int, float] | None = None
    for p in around.ledges:
        if p.id == door.id:
            continue
        pts = around.members[p.id]
        rel = (pts - e.center) @ e.axes[:, :2]
        front = door.distance(pts)
        sel = (
            (np.abs(rel[:, 0]) <= 0.8 * half[0])
            & (np.abs(rel[:, 1] - foot) <= params.max_floor_gap_m)
            & (front >= -slack)
            & (front <= recess_m + slack)
            & (pts[:, 2] < -_FLOOR_BELOW_M)
        )
        n = int(sel.sum())
        if n >= _EXTENSION_MIN_POINTS and (best is None or n > best[0]):
            best = (n, float(np.median(pts[sel, 2])))
    return None if best is None else best[1]


def wall_support(door: Plane, e: Extent, around: Surroundings, params: RuleParams) -> SideSupport:
    """What bears the left (+width) and right vertical edges of a door plane.

    Rules 2 and 3 look for walls in front of the door plane, beside its vertical edges. On
    each side: a chain of wall pieces (:func:`wall_pieces`; a casing, then the wall beyond it)
    that starts at the edge and has no hole wider than ``max_gap_m``, of walls at a frame's
    depth if they make one; a jamb where it ranks before that (:func:`_with_jambs`); a jamb's
    reveal where neither bears ``min_support_m`` (:func:`_with_reveals`); the occluding edge
    where nothing does (:func:`_with_occluding_edges`).
    """
    best = _chained(wall_pieces(door, e, around, params), e, params)
    best = _with_jambs(best, door, e, around, params)
    best = _with_reveals(best, door, e, around.seen, params)
    best = _with_occluding_edges(best, e, params)
    return SideSupport(best[1], best[-1])


def wall_pieces(
    door: Plane, e: Extent, around: Surroundings, params: RuleParams
) -> dict[int, list[WallPiece]]:
    """Side (+1 beyond the left edge, -1 beyond the right one) -> the pieces beyond that edge
    of the walls in front of a door plane, in their order: a wall's own points, and
    the returns on its plane (``around.extension``) where its own points reach the other edge
    only.
    """
    pieces: dict[int, list[WallPiece]] = {1: [], -1: []}
    for w in around.walls:
        recess_m = _recess_of(w, door, e)
        if recess_m is None or recess_m <= 0:
            continue  # level with the plane or behind it: see wall_behind
        more = around.extension.get(w.id)
        for sign, piece in _pieces_of(w, recess_m, e, around.members[w.id], more, params):
            pieces[sign].append(piece)
    return pieces


def _recess_of(w: Plane, door: Plane, e: Extent) -> float | None:
    """How far (m) wall ``w`` stands in front of the door plane at the centre of its box ``e``,
    along the plane's normal; None for the door's own plane or a wall across it."""
    if w.id == door.id:
        return None
    denom = float(w.normal @ door.normal)
    if abs(denom) < _RECESS_COS:
        return None  # a depth along the plane's normal means nothing from a wall across it
    return -float(w.normal @ e.center + w.offset) / denom


def _pieces_of(
    w: Plane,
    recess_m: float,
    e: Extent,
    wall_pts: np.ndarray,
    more: np.ndarray | None,
    params: RuleParams,
) -> list[tuple[int, WallPiece]]:
    """``(side, piece)`` of wall ``w`` (``recess_m`` in front of the plane, its points
    ``wall_pts`` and the returns ``more`` on its plane) beyond each edge of box ``e``."""
    half = e.size / 2
    out: list[tuple[int, WallPiece]] = []
    own: dict[int, tuple[float, float] | None] = {}
    rel = (wall_pts - e.center) @ e.axes[:, :2]
    for sign in (1, -1):
        span = _side_span(rel, half[0] * sign, -half[1], half[1], sign)
        own[sign] = span
        if span is not None:
            out.append((sign, WallPiece(span[0], span[1], recess_m, w.id, len(wall_pts))))
    if more is None or len(more) < _EXTENSION_MIN_POINTS:
        return out
    rel_more: np.ndarray | None = None
    for sign in (1, -1):
        # the wall's own plane reaches the door on the other side: only then do returns on
        # that plane beyond this edge continue the same wall, rather than a far-flung
        # plane's extrapolation meeting some unrelated surface
        other = own[-sign]
        if (
            own[sign] is not None
            or other is None
            or other[0] > _allowed_gap(e, -sign, recess_m, params)
        ):
            continue
        # the floor and the head meet the wall's plane along lines: keep clear of them
        b_in = half[1] * (1.0 - 2.0 * _EXTENSION_BAND)
        if rel_more is None:
            rel_more = (more - e.center) @ e.axes[:, :2]
        span = _side_span(rel_more, half[0] * sign, -b_in, b_in, sign, True)
        if span is not None:
            out.append((sign, WallPiece(span[0], span[1], recess_m, w.id, len(wall_pts))))
    return out


def wall_behind(
    door: Plane, e: Extent, around: Surroundings, params: RuleParams
) -> WallBehind | None:
    """Of the walls level with a door plane or behind it, beside either vertical edge
    (:func:`_level_or_behind`), the one nearest the edge; None when there is none. Such a wall
    shows the plane standing in front of it (a bookcase's back), not recessed in it."""
    behind: WallBehind | None = None
    for w in around.walls:
        recess_m = _recess_of(w, door, e)
        # not "> 0": a depth that is not a number is no wall behind (wall_pieces takes it)
        if recess_m is None or not recess_m <= 0:
            continue
        level = _level_or_behind(around.members[w.id], e, params)
        if level is not None and (behind is None or level[1] < behind.gap_m):
            behind = WallBehind(level[0], level[1], w.id)
    return behind


def _chained(
    pieces: Mapping[int, list[WallPiece]], e: Extent, params: RuleParams
) -> dict[int, Support | None]:
    """Each side's chain of ``pieces`` (:func:`_chain`), of walls at a frame's depth first."""
    best: dict[int, Support | None] = {1: None, -1: None}
    for sign in (1, -1):
        fitting = [
            p for p in pieces[sign] if params.recess_min_m <= p.recess_m <= params.recess_max_m
        ]

        def allowed(recess_m: float, s: int = sign) -> float:
            return _allowed_gap(e, s, recess_m, params)

        for group in (fitting, pieces[sign]):
            chain = _chain(group, allowed, params.max_gap_m)
            if chain is not None:
                best[sign] = chain
                break
    return best


def _chain(
    pieces: list[WallPiece], allowed_first: Callable[[float], float], max_gap: float
) -> Support | None:
    """Join wall pieces outwards from a door edge.

    The chain starts with every piece starting within ``allowed_first(recess)`` of the edge
    and takes in every piece starting within ``max_gap`` of its end, in order of their start.

    Returns the joined support, its recess and id being the largest piece's, or None when no
    piece starts close enough to the edge.
    """
    todo = sorted(pieces)
    first = [p for p in todo if p.start_m <= allowed_first(p.recess_m)]
    if not first:
        return None
    chain = list(first)
    end = max(p.end_m for p in chain)
    for p in todo:
        if p not in chain and p.start_m <= end + max_gap:
            chain.append(p)
            end = max(end, p.end_m)
    start = max(0.0, min(p.start_m for p in chain))
    main = max(chain, key=lambda p: p.n_points)
    return Support(main.recess_m, start, max(0.0, end - start), main.plane_id)


def _rank(found: Support, params: RuleParams) -> tuple[int, int, float]:
    """Sort key of a side's support, best first: at a frame's depth, then bearing
    ``min_support_m``, then nearest the edge."""
    return (
        0 if params.recess_min_m <= found.recess_m <= params.recess_max_m else 1,
        0 if found.support_m >= params.min_support_m else 1,
        found.gap_m,
    )


def _with_jambs(
    best: Mapping[int, Support | None],
    door: Plane,
    e: Extent,
    around: Surroundings,
    params: RuleParams,
) -> dict[int, Support | None]:
    """``best`` with a side's support replaced by a jamb's where the jamb ranks before it
    (:func:`_rank`).

    At an oblique view the far wall is seen at grazing incidence and may give no plane, while
    the jamb on that side faces the sensor: a jamb standing in front of the door plane along
    the edge bounds the door there too, and its front edge gives the frame depth.
    """
    out = dict(best)
    half = e.size / 2
    for j in around.jambs:
        if j.id == door.id or abs(float(j.normal @ e.axes[:, 0])) < _JAMB_COS:
            continue
        rel = (around.members[j.id] - e.center) @ e.axes
        depth, a_mid, b_lo, b_hi = _jamb_stats_kernel(rel)
        if depth <= 0:
            continue
        overlap = float(min(b_hi, half[1]) - max(b_lo, -half[1]))
        for sign in (1, -1):
            gap = sign * a_mid - half[0]
            if not (-_EDGE_SLACK_M * 2 <= gap <= params.max_gap_m) or overlap <= 0:
                continue
            found = Support(depth, max(0.0, gap), overlap, j.id)
            cur = out[sign]
            if cur is None or _rank(found, params) < _rank(cur, params):
                out[sign] = found
    return out


@njit(cache=True)
def _jamb_stats_kernel(rel: np.ndarray) -> tuple[float, float, float, float]:
    """What :func:`_with_jambs` reads of a jamb's points in a door box's coordinates.

    Parameters
    ----------
    rel : (M, 3) the points' width, height and depth in front of the plane, m, M >= 1.

    Returns
    -------
    ``(depth, a_mid, b_lo, b_hi)``: the 95th percentile of their depth, the median of their
    width coordinate and the 5th and 95th percentiles of their height, m.
    """
    depth = percentile_kernel(rel[:, 2].copy(), 95.0)
    a_mid = median_kernel(rel[:, 0].copy())
    col = rel[:, 1].copy()
    b_lo = percentile_kernel(col, 5.0)
    b_hi = percentile_kernel(col, 95.0)
    return depth, a_mid, b_lo, b_hi


def _with_reveals(
    best: Mapping[int, Support | None],
    door: Plane,
    e: Extent,
    seen: np.ndarray,
    params: RuleParams,
) -> dict[int, Support | None]:
    """``best`` with the support of a jamb's reveal (:func:`rbcdd.rules.reveals.jamb_reveal`) on a
    side where nothing bears ``min_support_m``, if the reveal does or nothing bears the side at all.

    Seen along the wall, the far wall gives no return at all, and the jamb's reveal, which
    faces the sensor, holds too few pixels for a plane of its own (its returns join the planes
    around it): the returns themselves show it standing at the edge. Not looked for beyond an
    edge the image border cuts, nor beside a plane that fails rule 1 itself or is wider than
    any door (it fails whatever bears it).
    """
    out = dict(best)
    if (
        _angle_from_x(door.normal) > params.parallel_tol_deg
        or e.size[0] > params.door_width_m + params.width_tol_m
    ):
        return out
    zone: tuple[np.ndarray, float, float] | None = None  # both sides' returns, when needed
    for sign in (1, -1):
        cur = out[sign]
        if cur is not None and cur.support_m >= params.min_support_m:
            continue
        if e.clip_reason.get("left" if sign > 0 else "right") == "border":
            continue  # the image ends at that edge: whatever stands beyond it is not in view
        if zone is None:
            zone = reveal_zone(seen, e, params, door.threshold)
        reveal = reveal_in(zone, e, sign, params)
        if reveal is not None and (cur is None or reveal[2] >= params.min_support_m):
            out[sign] = Support(*reveal, _REVEAL_ID)
    return out


def _with_occluding_edges(
    best: Mapping[int, Support | None], e: Extent, params: RuleParams
) -> dict[int, Support | None]:
    """``best`` with the occluding edge's support on a side nothing bears, where the leaf's
    edge is occluded by something at a frame's depth in front of it.

    Seen along the wall, the near-side wall may be too oblique to give a plane at all; what
    the sensor does see there is that the leaf's edge is hidden by something standing in front
    of it at a frame's depth: the edge of the wall or of the casing.
    """
    out = dict(best)
    for sign, side_name in ((1, "left"), (-1, "right")):
        depth_occ = e.occluder_depth.get(side_name, math.nan)
        length_occ = e.occluded_length.get(side_name, 0.0)
        if (
            out[sign] is None
            and e.clip_reason.get(side_name) == "occluded"
            and math.isfinite(depth_occ)
        ):
            if params.recess_min_m <= depth_occ <= params.recess_max_m:
                hidden = _occluded_strip(e, sign, depth_occ)
                out[sign] = Support(depth_occ, hidden, length_occ, _OCCLUDING_EDGE_ID)
    return out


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
    rel: np.ndarray,
    a_edge: float,
    b_lo: float,
    b_hi: float,
    sign: int,
    robust: bool = False,
) -> tuple[float, float] | None:
    """Where a wall's points lie beyond one door edge: ``(start, end)`` in metres from the edge.

    ``rel`` holds the points in the door box's width and height coordinates, (M, 2) m, and
    ``a_edge`` is the edge's width coordinate. Only points at the door's height (``b_lo`` to
    ``b_hi``) count. ``sign`` +1 looks beyond the left (+width) edge, -1 beyond the right one.
    None when the wall has no point there (``robust``: fewer than ``_EXTENSION_MIN_POINTS``;
    the span is then that of the 2nd to 98th percentile, so a few stray returns do not make
    support).
    """
    found, lo, hi = _side_span_kernel(
        rel, a_edge, b_lo, b_hi, sign, robust, _EDGE_SLACK_M, _EXTENSION_MIN_POINTS
    )
    return (lo, hi) if found else None


@njit(cache=True)
def _side_span_kernel(
    rel: np.ndarray,
    a_edge: float,
    b_lo: float,
    b_hi: float,
    sign: int,
    robust: bool,
    slack: float,
    min_points: int,
) -> tuple[bool, float, float]:
    """:func:`_side_span` in one pass over the points.

    Parameters
    ----------
    rel : (M, 2+) points in the box's width and height coordinates, m.
    a_edge, b_lo, b_hi, sign, robust : as :func:`_side_span` takes them.
    slack : how far (m) inside the edge a point still counts (``_EDGE_SLACK_M``).
    min_points : the fewest points a robust span needs.

    Returns
    -------
    ``(found, start, end)``, m beyond the edge; ``found`` False when there is none.
    """
    m = rel.shape[0]
    a = np.empty(m)
    n = 0
    lo = np.inf
    hi = -np.inf
    for i in range(m):
        ai = rel[i, 0] * sign - a_edge * sign
        b = rel[i, 1]
        if ai >= -slack and b >= b_lo and b <= b_hi:
            a[n] = ai
            n += 1
            lo = min(lo, ai)
            hi = max(hi, ai)
    if n == 0 or (robust and n < min_points):
        return False, 0.0, 0.0
    if robust:
        return True, percentile_kernel(a[:n], 2.0), percentile_kernel(a[:n], 98.0)
    return True, lo, hi


def _level_or_behind(
    wall_pts: np.ndarray, e: Extent, params: RuleParams
) -> tuple[float, float] | None:
    """``(depth, gap)`` of a wall's points beside either vertical edge of the box ``e`` when
    they stand level with its plane or behind it (median depth in front of it <= 0, m) and
    bear at least ``min_support_m`` of its height within ``max_gap_m`` of the edge; else None.

    Measured on the points beside the edge, not by extending the wall's plane to the box, as
    a small wall piece's fitted tilt carries far.
    """
    rel = (wall_pts - e.center) @ e.axes
    half = e.size / 2
    found, depth, gap = _level_or_behind_kernel(
        rel,
        float(half[0]),
        float(half[1]),
        params.max_gap_m,
        params.min_support_m,
        _EDGE_SLACK_M,
        _EXTENSION_MIN_POINTS,
    )
    return (depth, gap) if found else None


@njit(cache=True)
def _level_or_behind_kernel(
    rel: np.ndarray,
    half_w: float,
    half_h: float,
    max_gap: float,
    min_support: float,
    slack: float,
    min_points: int,
) -> tuple[bool, float, float]:
    """:func:`_level_or_behind` on a wall's points in the box's coordinates.

    Parameters
    ----------
    rel : (M, 3) the points' width, height and depth in front of the plane, m.
    half_w, half_h : the box's half width and half height, m.
    max_gap, min_support : ``max_gap_m`` and ``min_support_m``.
    slack : how far (m) inside the edge a point still counts (``_EDGE_SLACK_M``).
    min_points : the fewest points beside an edge that count.

    Returns
    -------
    ``(found, depth, gap)``, m; ``found`` False when neither edge has such a wall.
    """
    m = rel.shape[0]
    depths = np.empty(m)
    found = False
    best_depth = 0.0
    best_gap = 0.0
    for sign in (1, -1):
        n = 0
        b_lo = np.inf
        b_hi = -np.inf
        a_lo = np.inf
        for i in range(m):
            a = rel[i, 0] * sign - half_w
            if abs(rel[i, 1]) <= half_h and a >= -slack and a <= max_gap:
                depths[n] = rel[i, 2]
                n += 1
                b_lo = min(b_lo, rel[i, 1])
                b_hi = max(b_hi, rel[i, 1])
                a_lo = min(a_lo, a)
        if n < min_points:
            continue
        depth = median_kernel(depths[:n])
        if depth > 0 or b_hi - b_lo < min_support:
            continue
        gap = max(0.0, a_lo)
        if not found or gap < best_gap:
            found, best_depth, best_gap = True, depth, gap
    return found, best_depth, best_gap
