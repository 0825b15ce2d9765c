"""Angle regions and distance bands: the cells of the method's Tables 1 and 2.

A robot position around a door is described by its distance from the door's centre on the wall
face and its angle from the wall line (0-180 degrees, 90 straight in front; see
``docs/conventions.md``). The protocol's positions lie between 1.5 m and 3.5 m; the tables count
them in five angle regions and four distance bands. This module is the one place those cells
are defined: the simulator labels its samples with it, the evaluation counts with it, and the
debugger draws its heatmap with it.

A value on an inner edge belongs to the cell above it (30 degrees is in "30-60"); the outer
edges belong to the outermost cells (180 degrees is in "150-180", 3.5 m in "3-3.5"). Values
outside the table give None.
"""

from __future__ import annotations

import math

REGIONS = ("0-30", "30-60", "60-120", "120-150", "150-180")
"""Angle regions, degrees from the wall line."""

REGION_EDGES_DEG = (0.0, 30.0, 60.0, 120.0, 150.0, 180.0)
"""The regions' edges, degrees: region ``i`` spans ``[edges[i], edges[i + 1])``."""

BANDS = ("1.5-2", "2-2.5", "2.5-3", "3-3.5")
"""Distance bands, metres from the door centre."""

BAND_EDGES_M = (1.5, 2.0, 2.5, 3.0, 3.5)
"""The bands' edges, metres: band ``j`` spans ``[edges[j], edges[j + 1])``."""

_EPS = 1e-9  # grid positions computed in floating point land a hair off their nominal edge


def _cell(value: float | None, names: tuple[str, ...], edges: tuple[float, ...]) -> str | None:
    if value is None or not math.isfinite(value):
        return None
    if not edges[0] - _EPS <= value <= edges[-1] + _EPS:
        return None
    for name, upper in zip(names, edges[1:-1], strict=False):
        if value < upper - _EPS:
            return name
    return names[-1]


def region_of(angle_deg: float | None) -> str | None:
    """The angle region of ``angle_deg`` (degrees from the wall line), None outside 0-180."""
    return _cell(angle_deg, REGIONS, REGION_EDGES_DEG)


def band_of(distance_m: float | None) -> str | None:
    """The distance band of ``distance_m`` (metres), None outside 1.5-3.5 m."""
    return _cell(distance_m, BANDS, BAND_EDGES_M)


FAR_BANDS = ("3.5-4", "4-4.5", "4.5-5")
"""Distance bands beyond the protocol's ring, metres from the door centre (the extended
protocol's ``--distance``)."""

FAR_BAND_EDGES_M = (3.5, 4.0, 4.5, 5.0)
"""The far bands' edges, metres. 3.5 m itself stays in the protocol's "3-3.5"."""

DISTANCE_BANDS = (*BANDS, *FAR_BANDS)
"""Every distance band, near to far: the protocol's, then the far ones."""

SENSOR_HEIGHT_BANDS = ("0.3-0.6", "0.6-0.9", "0.9-1.3", "1.3-1.6")
"""Sensor heights above the floor, metres: a low robot's (a TurtleBot-class base), the
protocol's range in two, a mast's."""

SENSOR_HEIGHT_EDGES_M = (0.3, 0.6, 0.9, 1.3, 1.6)
"""The sensor-height bands' edges, metres."""

HEADING_ERROR_BANDS = ("0-2", "2-5", "5-8", "8-12", "12-20", "20+")
"""How far the reported heading is off the true one (its absolute value), degrees."""

HEADING_ERROR_EDGES_DEG = (0.0, 2.0, 5.0, 8.0, 12.0, 20.0, math.inf)
"""The heading-error bands' edges, degrees (the last open above)."""


def distance_band_of(distance_m: float | None) -> str | None:
    """The distance band of ``distance_m`` among :data:`DISTANCE_BANDS`: the protocol's band
    (:func:`band_of`, 3.5 m included) up to 3.5 m, a far band beyond; None outside 1.5-5 m."""
    near = band_of(distance_m)
    if near is not None or distance_m is None or distance_m <= BAND_EDGES_M[-1]:
        return near
    return _cell(distance_m, FAR_BANDS, FAR_BAND_EDGES_M)


def sensor_height_band_of(height_m: float | None) -> str | None:
    """The band of :data:`SENSOR_HEIGHT_BANDS` of a sensor height (m), None outside 0.3-1.6."""
    return _cell(height_m, SENSOR_HEIGHT_BANDS, SENSOR_HEIGHT_EDGES_M)


def heading_error_band_of(error_deg: float | None) -> str | None:
    """The band of :data:`HEADING_ERROR_BANDS` of a heading error's size (deg), None for none."""
    if error_deg is None or not math.isfinite(error_deg):
        return None
    size = abs(error_deg)
    for name, upper in zip(HEADING_ERROR_BANDS, HEADING_ERROR_EDGES_DEG[1:], strict=True):
        if size < upper:
            return name
    return HEADING_ERROR_BANDS[-1]
