"""The four decision rules (stage ``rules``), evaluated per candidate door plane.

The rules of ``docs/method.md``, in the aligned frame (walls facing the robot parallel to the
y-z plane):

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

Each check is a function of the candidate's box and what bears it, returning its
:class:`Check`: :func:`parallel`, :func:`between_walls`, :func:`recess`, :func:`width` and
:func:`height` (a :class:`SizeCheck`, with the interval judged), :func:`fill`, :func:`on_floor`.
:func:`wall_support` finds what bears each vertical edge (a :class:`SideSupport` of two
:class:`Support`: wall pieces chained outwards, :func:`wall_pieces`; else a jamb, a jamb's
reveal, :func:`jamb_reveal`, or the occluding edge), :func:`wall_behind` a wall level with the
plane or behind it; :func:`evaluate_candidate` composes them for one plane, :func:`decide` for a
scan. Their arguments mean the same throughout: ``door`` is the candidate plane, ``e`` its box
(:class:`~rbcdd.extents.Extent`), ``support`` what bears its edges, ``around`` what the rules
look at around it (:class:`Surroundings`, whose ``walls`` and ``members`` the checks take
alone), ``floor_z`` the floor's height under the box's centre (m; None for none, and a floor
the plane reaches more than ``max_floor_gap_m`` below is not the floor under it) and
``params`` the stage's :class:`~rbcdd.params.RuleParams`.
"""

from __future__ import annotations

from rbcdd.rules.checks import (
    between_walls,
    fill,
    height,
    on_floor,
    parallel,
    recess,
    width,
)
from rbcdd.rules.compose import (
    decide,
    evaluate_candidate,
)
from rbcdd.rules.results import (
    ROLES,
    Candidate,
    Check,
    Decision,
    SizeCheck,
)
from rbcdd.rules.reveals import jamb_reveal
from rbcdd.rules.support import (
    FaceBelow,
    SideSupport,
    Support,
    Surroundings,
    WallBehind,
    WallPiece,
    face_below,
    ledge_at_foot,
    wall_behind,
    wall_extensions,
    wall_pieces,
    wall_support,
)

__all__ = [
    "ROLES",
    "Candidate",
    "Check",
    "Decision",
    "FaceBelow",
    "SideSupport",
    "SizeCheck",
    "Support",
    "Surroundings",
    "WallBehind",
    "WallPiece",
    "between_walls",
    "decide",
    "evaluate_candidate",
    "face_below",
    "fill",
    "height",
    "jamb_reveal",
    "ledge_at_foot",
    "on_floor",
    "parallel",
    "recess",
    "wall_behind",
    "wall_extensions",
    "wall_pieces",
    "wall_support",
    "width",
]
