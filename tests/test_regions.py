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
