"""The checks, one function each: :func:`parallel` (rule 1), :func:`between_walls` (rule 2),
:func:`recess` (rule 3), and rule 4's :func:`width` and :func:`height` (a :class:`SizeCheck`:
the check and the interval of sizes judged), :func:`fill` and :func:`on_floor`."""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping, Sequence

import numpy as np

from rbcdd.extents import Extent
from rbcdd.params import RuleParams
from rbcdd.planes import Plane
from rbcdd.rules.geometry import (
    _EDGE_SLACK_M,
    _MIN_SEEN_M,
    _angle_from_x,
    _face_tol,
    _floor_at_foot,
    _foot_z,
    _hidden_strip,
    _is_wall_face,
    _occluded_strip,
)
from rbcdd.rules.results import (
    Check,
    SizeCheck,
)
from rbcdd.rules.support import (
    FaceBelow,
    SideSupport,
    WallBehind,
    _hidden_by_furniture,
    _support_name,
    _unsupported_sides,
    _wall_above,
)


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


def parallel(
    door: Plane, support: SideSupport, walls: Sequence[Plane], params: RuleParams
) -> Check:
    """Rule 1: the door plane's normal, and those of the walls bearing it (not a jamb's,
    perpendicular by nature, nor a reveal's or an edge's), within ``parallel_tol_deg`` of the
    x axis; the value is the furthest of them (degrees)."""
    angles = [_angle_from_x(door.normal)]
    for found in support:
        if found is not None:
            wall_plane = next((w for w in walls if w.id == found.plane_id), None)
            if wall_plane is not None:  # a jamb's normal is perpendicular by nature
                angles.append(_angle_from_x(wall_plane.normal))
    ang = max(angles)
    worst = "the door plane's" if ang == angles[0] else "a wall's beside it"
    return Check(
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


def between_walls(
    e: Extent, support: SideSupport, walls: Sequence[Plane], params: RuleParams
) -> Check:
    """Rule 2: support on both sides, of at least ``min_support_m``; the value is the lesser.

    A side that something further in front than any frame screens along the whole edge
    (:func:`_screened_side`) says nothing either way: the other side's alone is measured.
    """
    left, right = support
    sup_l = left.support_m if left is not None else 0.0
    sup_r = right.support_m if right is not None else 0.0
    screened, missing = _unsupported_sides(e, support, walls, params)
    if screened is not None:
        name, depth = screened
        value, found = (sup_r, right) if name == "left" else (sup_l, left)
        passed = True
        detail = (
            f"support {value:.2f} m {'right' if name == 'left' else 'left'} "
            f"({_support_name(found)}); the {name} side hidden by something "
            f"{depth:.2f} m in front"
        )
    else:
        value = min(sup_l, sup_r)
        passed = value >= params.min_support_m and not missing
        detail = (
            f"no wall or jamb within {params.max_gap_m} m on the {' and '.join(missing)}"
            if missing
            else f"support {sup_l:.2f} m left ({_support_name(left)}), "
            f"{sup_r:.2f} m right ({_support_name(right)})"
        )
    return Check(
        2,
        "between_walls",
        value,
        params.min_support_m,
        passed,
        value - params.min_support_m,
        "m",
        detail,
    )


def recess(
    e: Extent,
    support: SideSupport,
    behind: WallBehind | None,
    walls: Sequence[Plane],
    params: RuleParams,
) -> Check:
    """Rule 3: the door plane ``recess_min_m`` to ``recess_max_m`` behind the wall face on
    both sides, and no wall beside it (``behind``, :func:`wall_behind`) level with it or
    behind it; the value is the mean depth of the sides that measure it (m; None for none).

    A side screened from view (:func:`between_walls`) or hidden by furniture
    (:func:`_hidden_by_furniture`) measures nothing; a side with no support fails the rule.
    """
    screened, missing = _unsupported_sides(e, support, walls, params)
    sides = [(name, s) for name, s in zip(("left", "right"), support, strict=True) if s is not None]
    # a side screened from view (rule 2) says nothing of the frame's depth either
    hidden_by = screened[0] if screened is not None else _hidden_by_furniture(e, sides, params)
    recesses = [s.recess_m for name, s in sides if name != hidden_by]
    if recesses:
        r_lo, r_hi = min(recesses), max(recesses)
        margin = min(r_lo - params.recess_min_m, params.recess_max_m - r_hi)
        value: float | None = float(np.mean(recesses))
        detail = f"door {r_lo:.3f}-{r_hi:.3f} m behind the wall"
        if hidden_by is not None:
            depth = e.occluder_depth[hidden_by]
            detail += f" on the {'right' if hidden_by == 'left' else 'left'}; its {hidden_by} "
            detail += f"edge hidden by something {depth:.2f} m in front"
    else:
        margin, value, detail = (
            -math.inf,
            None,
            "no wall in front of the door plane to measure from",
        )
    if behind is not None:
        margin = min(margin, behind.depth_m - params.recess_min_m)
        detail += f"; plane {behind.plane_id} beside it stands {-behind.depth_m:.3f} m behind it"
    if missing and recesses:
        # both sides are needed: the depth measured on one says nothing of the other
        margin = -math.inf
        detail += f"; nothing on the {' and '.join(missing)} to measure it from"
    return Check(
        3,
        "recess",
        value,
        (params.recess_min_m, params.recess_max_m),
        margin >= 0 and not missing,
        margin,
        "m",
        detail,
    )


def width(e: Extent, support: SideSupport, params: RuleParams) -> SizeCheck:
    """Rule 4's width: does the interval of widths consistent with what was seen meet
    ``door_width_m`` ± ``width_tol_m`` (:func:`_interval_check`)?

    A clipped vertical edge extends it by the support's gap on that side (or the strip the
    occluder hides, if more), without bound where nothing bears that side; the strip the
    wall's own edge must hide need not be seen, unless both edges are clipped.
    """
    w_lo = float(e.size[0])
    w_hi = w_lo
    w_hidden = 0.0  # what the occluding edges must hide, at the least
    for sign, side_name, found in ((1, "left", support.left), (-1, "right", support.right)):
        if not e.clipped.get(side_name):
            continue
        if found is None:
            w_hi = math.inf
            continue
        # an occluding edge hides a strip of leaf as wide as the frame depth times the tangent
        # of the view angle, behind the wall's edge, whatever the gap to that wall
        # (furniture standing in front of the wall hides as much as its own depth allows)
        occ = e.occluder_depth.get(side_name, math.nan)
        hidden = _occluded_strip(
            e, sign, max(found.recess_m, occ) if math.isfinite(occ) else found.recess_m
        )
        w_hi += max(found.gap_m, hidden) + _EDGE_SLACK_M
        if _is_wall_face(occ, found.recess_m, params):  # the wall's own edge hides the strip
            w_hidden += _occluded_strip(e, sign, found.recess_m)
    if e.clipped.get("left") and e.clipped.get("right"):
        # a strip cut on both sides is bounded by nothing seen: what it belongs to could be
        # anything (the face of a swung leaf seen along the wall gives such strips); only the
        # far edge in view, where the jamb stands, says the near one is the door's, hidden
        w_hidden = 0.0
    check = _interval_check(
        4,
        "width",
        w_lo,
        w_hi,
        params.door_width_m,
        params.width_tol_m,
        params.min_seen_fraction,
        w_hidden,
    )
    return SizeCheck(check, (w_lo, w_hi))


def height(
    e: Extent,
    support: SideSupport,
    members: Mapping[int, np.ndarray],
    floor_z: float | None,
    params: RuleParams,
    recess_m: float | None = None,
    below: FaceBelow | None = None,
) -> SizeCheck:
    """Rule 4's height: does the interval of heights consistent with what was seen meet
    ``door_height_m`` ± ``height_tol_m`` (:func:`_interval_check`)?

    A clipped edge extends it by what can hide there (:func:`_hidden_beyond`): the strip a
    head jamb or the wall face below the opening (a sill, at the frame depth ``recess_m``,
    rule 3's value, or that of the face seen running on below it, ``below``) hides, or the
    stretch up to a supporting wall running on just beyond an
    edge lost in missing returns; a clipped bottom edge reaches at most down to the floor,
    and at most to where the wall face seen running on directly below it starts (``below``:
    whatever cut the edge, the sill's own returns included, the opening ends there);
    otherwise without bound. The wall face seen directly above and below bounds an opening
    as the walls beside it do.
    """
    floor_z = _floor_at_foot(e, floor_z, params)[0]
    h_lo = float(e.size[1])
    supports = [(s.recess_m, members[s.plane_id]) for s in support if s is not None and s.is_plane]
    h_hi = h_lo
    note = ""
    if e.clipped.get("top"):
        h_hi += _hidden_beyond(e, "top", supports, None, params)
    if e.clipped.get("bottom"):
        extra = _hidden_beyond(e, "bottom", supports, _sill_depth(e, recess_m, below), params)
        if floor_z is not None:  # a hidden bottom edge is at most down at the floor
            extra = min(extra, max(0.0, _foot_z(e) - floor_z) + _EDGE_SLACK_M)
        if below is not None and max(0.0, below.gap_m) + _EDGE_SLACK_M < extra:
            # the opening ends where the wall face below it starts
            extra = max(0.0, below.gap_m) + _EDGE_SLACK_M
            note = f"; the wall face below starts {below.gap_m:.2f} m under its foot"
        h_hi += extra
    check = _interval_check(
        4,
        "height",
        h_lo,
        h_hi,
        params.door_height_m,
        params.height_tol_m,
        params.min_seen_fraction,
    )
    if note:
        check = dataclasses.replace(check, detail=check.detail + note)
    return SizeCheck(check, (h_lo, h_hi))


def _sill_depth(e: Extent, recess_m: float | None, below: FaceBelow | None) -> float | None:
    """The depth in front of the plane of the wall face occluding its bottom edge (a sill), or
    None: the edge is occluded at the frame depth ``recess_m`` or at the depth of the face
    seen running on below it (``below``)."""
    depth = e.occluder_depth.get("bottom", math.nan)
    if not (e.clipped.get("bottom") and e.clip_reason.get("bottom") == "occluded"):
        return None
    for face in (recess_m, None if below is None else below.recess_m):
        if face is not None and math.isfinite(depth) and abs(depth - face) <= _face_tol(face):
            return depth
    return None


def _hidden_beyond(
    e: Extent,
    side: str,
    supports: list[tuple[float, np.ndarray]],
    sill_m: float | None,
    params: RuleParams,
) -> float:
    """How far (m) the plane can run on beyond its clipped ``side`` ("top" or "bottom"),
    infinite when nothing seen bounds it.

    Occluded: by the strip its occluder hides (a head jamb, a lintel; at the bottom only the
    wall face itself, a sill ``sill_m`` in front (:func:`_sill_depth`): a door's foot is not
    hidden by the wall, and furniture in front of it bounds nothing). Lost in missing returns:
    up to a supporting wall whose points run on just beyond the edge (within ``max_gap_m``),
    plus what that wall's edge hides.
    """
    sign = 1 if side == "top" else -1
    reason = e.clip_reason.get(side)
    depth = e.occluder_depth.get(side, math.nan)
    if reason == "occluded" and math.isfinite(depth) and (sign > 0 or sill_m is not None):
        # a sill hides the bottom only from below; the top keeps the head jamb's strip
        return _hidden_strip(e, 1, sign, depth, outward_only=sign < 0)
    if reason == "missing":
        beyond = _wall_above(e, supports, sign)
        if beyond is not None and beyond[0] <= params.max_gap_m:
            # the supporting wall runs on just beyond the edge: the plane ends there, less
            # what the wall's edge hides
            hidden = _hidden_strip(e, 1, sign, beyond[1], outward_only=sign < 0)
            return max(beyond[0], 0.0) + hidden + _EDGE_SLACK_M
    return math.inf


def fill(e: Extent, params: RuleParams) -> Check:
    """Rule 4's fill: a size is only a door's size when the plane fills at least
    ``min_fill`` of its box, not a sliver spanning it; the value is the share filled."""
    return Check(
        4,
        "fill",
        e.fill,
        params.min_fill,
        e.fill >= params.min_fill,
        e.fill - params.min_fill,
        "",
        f"{100 * e.fill:.0f}% of the box holds points",
    )


def _floor_gap(gap: float, params: RuleParams, detail: str) -> Check:
    """on_floor's check of a measured ``gap`` (m, + above the floor) against
    ``max_floor_gap_m``."""
    m = params.max_floor_gap_m
    return Check(4, "on_floor", gap, m, gap <= m, m - gap, "m", detail)


def on_floor(
    e: Extent,
    floor_z: float | None,
    recess_m: float | None,
    params: RuleParams,
    below: FaceBelow | None = None,
) -> Check:
    """Rule 4's on_floor: a hinged door stands on the floor, so a measured bottom edge must be
    within ``max_floor_gap_m`` of it; the value is the gap (m, + above the floor).

    A bottom edge hidden by the wall's own face (its occluder at the frame depth ``recess_m``,
    rule 3's value) is a sill: the wall runs on below the opening, which can then hide only a
    strip of the frame depth times the tangent of the view angle; a door's foot is not hidden
    that way. With the floor in view the gap is measured to it; without, the wall face seen
    running on directly below (``below``, :func:`~rbcdd.rules.support.face_below`) bounds it
    from below, as the floor under that face can be no higher; so it does for a bottom edge
    that was seen. With the floor in view, a bottom edge cut otherwise (the image border,
    missing returns, a shallower occluder) but with that face below it, at the depth of the
    wall beside the plane (``recess_m``), is measured to the floor less the strip the face's
    edge can hide: the opening ends where the face starts.
    An edge cut with no face below it, or no floor and no face below, asks nothing (no value).
    """
    bottom = _foot_z(e)
    floor_z, floor_above = _floor_at_foot(e, floor_z, params)
    sill = _sill_depth(e, recess_m, below)
    if sill is not None and floor_z is not None:
        hidden = _hidden_strip(e, 1, -1, sill, outward_only=True)
        gap = bottom - floor_z - hidden
        return _floor_gap(
            gap,
            params,
            f"bottom edge hidden by the wall face (a sill): {gap:+.2f} m above the floor "
            f"once the {hidden:.2f} m such an edge can hide is allowed for",
        )
    if floor_z is None and below is not None:
        # whatever hides the bottom edge stands no further in front than the face does
        depth = below.recess_m if sill is None else max(sill, below.recess_m)
        hidden = (
            _hidden_strip(e, 1, -1, depth, outward_only=True) if e.clipped.get("bottom") else 0.0
        )
        gap = below.run_m - hidden
        return _floor_gap(
            gap,
            params,
            f"the wall face runs on {below.run_m:.2f} m below the bottom edge, so it stands at "
            f"least {gap:+.2f} m above the floor (not in view) once the {hidden:.2f} m the "
            f"face's edge can hide is allowed for (±{params.max_floor_gap_m:g} m allowed)",
        )
    if (
        floor_z is not None
        and below is not None
        and e.clipped.get("bottom")
        and recess_m is not None
        and abs(below.recess_m - recess_m) <= _face_tol(recess_m)
    ):
        # the wall face the sides stand in runs on directly below the cut edge: whatever cut
        # it, the opening in that face ends where the face starts, so the edge can hide only
        # the face's strip (a face at another depth, a cabinet front, may hide a door's foot)
        hidden = _hidden_strip(e, 1, -1, below.recess_m, outward_only=True)
        gap = bottom - floor_z - hidden
        return _floor_gap(
            gap,
            params,
            f"bottom edge not seen, but the wall face runs on {below.run_m:.2f} m below it: "
            f"{gap:+.2f} m above the floor once the {hidden:.2f} m the face's edge can hide "
            "is allowed for",
        )
    if e.clipped.get("bottom") or floor_z is None:
        why = "bottom edge not seen" if e.clipped.get("bottom") else "no floor in view"
        if floor_above is not None:
            why += (
                f" (the lowest horizontal plane, {floor_above - bottom:.2f} m above the "
                "plane's foot, is not the floor under it)"
            )
        return Check(4, "on_floor", None, params.max_floor_gap_m, True, None, "m", why)
    gap = bottom - floor_z
    return Check(
        4,
        "on_floor",
        gap,
        params.max_floor_gap_m,
        abs(gap) <= params.max_floor_gap_m,
        params.max_floor_gap_m - abs(gap),
        "m",
        f"bottom edge {gap:+.2f} m from the floor (±{params.max_floor_gap_m:g} m allowed)",
    )
