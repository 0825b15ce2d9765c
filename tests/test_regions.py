"""Tests of rbcdd.regions: the one definition of the tables' cells, used by the simulator, the
evaluation and the debugger alike."""

from __future__ import annotations

import math

from hypothesis import given
from hypothesis import strategies as st

from rbcdd import synth
from rbcdd.regions import BAND_EDGES_M, BANDS, REGION_EDGES_DEG, REGIONS, band_of, region_of


def test_edges_belong_to_the_cell_above_and_the_ends_to_the_outer_cells() -> None:
    assert [region_of(a) for a in (0, 29.99, 30, 60, 119.9, 120, 150, 180)] == [
        "0-30", "0-30", "30-60", "60-120", "60-120", "120-150", "150-180", "150-180",
    ]  # fmt: skip
    assert [band_of(d) for d in (1.5, 1.99, 2.0, 2.5, 3.0, 3.5)] == [
        "1.5-2", "1.5-2", "2-2.5", "2.5-3", "3-3.5", "3-3.5",
    ]  # fmt: skip


def test_outside_the_table_is_no_cell() -> None:
    for value in (1.4, 3.6, None, math.nan, math.inf):
        assert band_of(value) is None, value
    for value in (-5.0, 180.5, None, math.nan):
        assert region_of(value) is None, value


@given(st.floats(0.0, 180.0))
def test_every_angle_in_range_has_the_region_its_edges_say(angle: float) -> None:
    name = region_of(angle)
    assert name is not None
    i = REGIONS.index(name)
    assert REGION_EDGES_DEG[i] - 1e-9 <= angle <= REGION_EDGES_DEG[i + 1] + 1e-9


@given(st.floats(1.5, 3.5))
def test_every_distance_in_range_has_the_band_its_edges_say(distance: float) -> None:
    name = band_of(distance)
    assert name is not None
    j = BANDS.index(name)
    assert BAND_EDGES_M[j] - 1e-9 <= distance <= BAND_EDGES_M[j + 1] + 1e-9


def test_the_simulator_labels_its_grid_with_the_same_cells() -> None:
    for pos in synth.protocol_positions()[::37]:
        assert pos.region == region_of(pos.angle_deg) and pos.band == band_of(pos.distance_m)
    assert synth.REGIONS is REGIONS and synth.BANDS is BANDS


def test_far_bands_continue_the_table() -> None:
    from rbcdd.regions import (
        DISTANCE_BANDS,
        FAR_BANDS,
        distance_band_of,
        heading_error_band_of,
        sensor_height_band_of,
    )

    assert DISTANCE_BANDS == (*BANDS, *FAR_BANDS)
    assert [distance_band_of(d) for d in (1.4, 1.5, 3.5, 3.51, 4.0, 4.5, 5.0, 5.1)] == [
        None, "1.5-2", "3-3.5", "3.5-4", "4-4.5", "4.5-5", "4.5-5", None,
    ]  # fmt: skip
    assert [distance_band_of(d) for d in (1.6, 2.2, 3.3)] == [band_of(d) for d in (1.6, 2.2, 3.3)]
    assert [sensor_height_band_of(h) for h in (0.29, 0.3, 0.6, 0.9, 1.3, 1.6, 1.61)] == [
        None, "0.3-0.6", "0.6-0.9", "0.9-1.3", "1.3-1.6", "1.3-1.6", None,
    ]  # fmt: skip
    assert [heading_error_band_of(e) for e in (None, 0.0, -1.9, 2.0, -8.0, 19.0, 45.0)] == [
        None, "0-2", "0-2", "2-5", "8-12", "12-20", "20+",
    ]  # fmt: skip
