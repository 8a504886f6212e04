"""The location check against the real world: the crossings OSM maps on the sample's drivable
streets pass it, and points off the street (inside the blocks) do not.

Measured on ``sample_data/paris_sample.osm.bz2`` (OSM © OpenStreetMap contributors, ODbL); the
same measurement on four whole extracts is in docs/pipeline.md ("Verification and the decision
rule").
"""

from __future__ import annotations

from pathlib import Path

import geopandas as gpd
import numpy as np
import pytest
import shapely

from zebra_gis.geo import carriageway_widths_m
from zebra_gis.roads import road_model_from_file
from zebra_gis.verify import verify_location

SAMPLE = Path(__file__).parent.parent / "sample_data" / "paris_sample.osm.bz2"


@pytest.fixture(scope="module")
def model():
    return road_model_from_file(SAMPLE)


def _mapped_crossings_on_streets(model) -> tuple[gpd.GeoDataFrame, int]:
    """The crossing nodes within half the carriageway width of a drivable road's centre line (what
    a detector reports), and how many crossing nodes lie farther off."""
    cr = model.osm_crossings.to_crs(model.crs)
    nodes = cr[cr["kind"] == "node"].reset_index(drop=True)
    roads = model.roads
    _, nearest = roads.sindex.nearest(nodes.geometry.values, return_all=False)
    half_w = carriageway_widths_m(roads, purpose="for the test")[nearest] / 2.0
    on_road = shapely.distance(nodes.geometry.values, roads.geometry.values[nearest]) <= half_w
    return nodes[on_road].reset_index(drop=True), int((~on_road).sum())


def test_mapped_crossings_on_drivable_streets_pass_the_location_check(model):
    """262 crossing nodes; 14 are off the drivable streets (9 on service roads, 5 on footways and
    pedestrian areas); all 248 others pass (204 two blocks, 41 a block on both sides, 3 the walk
    across). Node 3924345459 on Rue de Bretagne lies in a junction whose far kerb is 35.9 m away
    along the road's normal: the walk of WALK_MAX_M = 40 m reaches it (the 30 m one rejected it)."""
    from zebra_gis.verify import WALK_MAX_M

    tested, left_out = _mapped_crossings_on_streets(model)
    assert len(tested) + left_out == 262
    assert 244 <= len(tested) <= 252 and 10 <= left_out <= 18
    res = verify_location(tested, blocks=model.blocks, roads=model.roads, extent=model.data_extent_polygon())
    assert res["on_street"].all()
    assert WALK_MAX_M == 40.0
    assert int(res["loc_valid"].sum()) == len(tested)  # 248 / 248 measured (247 with the 30 m walk)
    rules = res.loc[res["loc_valid"], "loc_rule"].value_counts()
    assert rules.get("two_blocks", 0) >= 195 and rules.get("both_sides", 0) >= 35
    far = res[res["osm_id"] == 3924345459].iloc[0]
    assert far.loc_rule == "across_carriageways" and far.block_a >= 0 and far.block_b >= 0
    # the paper's Algorithm 1 alone rejects a sixth of them: dead ends, streets at the data's edge
    paper = verify_location(tested, blocks=model.blocks, roads=model.roads, rule="paper")
    assert 0.78 <= paper["loc_valid"].mean() <= 0.86  # 204 / 248 = 0.823 measured


def test_points_five_metres_inside_blocks_are_rejected(model):
    """Points every 25 m along each block's boundary moved 5 m inside it (1123 points): none is
    on the street, none passes."""
    pts = []
    for g in model.blocks.geometry:
        ring = g.buffer(-5.0).boundary
        pts += [ring.interpolate(t) for t in np.arange(0.0, ring.length, 25.0)]
    assert 1000 <= len(pts) <= 1200
    res = verify_location(gpd.GeoDataFrame(geometry=pts, crs=model.crs), blocks=model.blocks, roads=model.roads)
    assert not res["on_street"].any()
    assert res["loc_valid"].mean() <= 0.005  # 0 of 1123 measured


#: The sample clipped 1 m or so east of the centre line of its north-south street at lon 2.3646
#: (Boulevard du Temple / Rue des Filles du Calvaire): the street runs along the edge of the data.
EDGE_BBOX = (2.3535, 48.8577, 2.36463, 48.8673)


@pytest.fixture(scope="module")
def clipped():
    return road_model_from_file(SAMPLE, bbox=EDGE_BBOX)


def test_crossings_on_a_street_along_the_edge_of_the_data_pass_with_its_extent(clipped):
    """Clipped so that the street's far kerb lies beyond the data (the blocks are closed by the
    extent; none is left beyond the street), the crossings on it had one block near and no block
    beyond the far kerb: rejected. With the model's extent the walk across reaches the block on
    one side and leaves the data over carriageway on the other (``data_edge``): 3 crossings
    gained; the 17 still rejected lie outside the extent (the street's crossings north and south
    of the cut, where it leaves the box, and the side streets east of it)."""
    tested, _ = _mapped_crossings_on_streets(clipped)
    assert len(tested) == 233
    extent = clipped.data_extent_polygon()
    # the polygon the blocks were closed by: their edge blocks touch its boundary
    edge = clipped.blocks[clipped.blocks["at_data_edge"]]
    assert len(edge) and shapely.dwithin(edge.geometry.values, extent.boundary, 0.5).all()
    before = verify_location(tested, blocks=clipped.blocks, roads=clipped.roads)
    after = verify_location(tested, blocks=clipped.blocks, roads=clipped.roads, extent=extent)
    assert int((~before["loc_valid"]).sum()) == 20
    gained = after[after["loc_valid"] & ~before["loc_valid"]]
    assert sorted(gained["osm_id"]) == [5528716723, 5528716726, 5528716730]
    assert (gained["loc_rule"] == "data_edge").all()
    # east (ahead, bearing square to the road: 90°) beyond the data; west the block behind
    assert (gained["block_a"] == -1).all() and (gained["block_b"] >= 0).all()
    # nothing else changes
    same = ~(after["loc_valid"] & ~before["loc_valid"])
    cols = ["loc_valid", "loc_rule", "block_a", "block_b", "n_blocks_near"]
    assert after.loc[same, cols].equals(before.loc[same, cols])
    still = after[~after["loc_valid"]]
    assert len(still) == 17 and not extent.contains(still.geometry.values).any()


def test_points_inside_blocks_at_the_edge_of_the_data_stay_rejected(clipped):
    """Points every 25 m along each block's boundary 3 and 5 m inside it, with the extent: none
    passes (the blocks beside the cut included)."""
    extent = clipped.data_extent_polygon()
    pts = []
    for g in clipped.blocks.geometry:
        for depth in (3.0, 5.0):
            ring = g.buffer(-depth).boundary
            pts += [ring.interpolate(t) for t in np.arange(0.0, ring.length, 25.0)]
    assert len(pts) >= 1500
    res = verify_location(gpd.GeoDataFrame(geometry=pts, crs=clipped.crs), blocks=clipped.blocks,
                          roads=clipped.roads, extent=extent)
    assert not res["on_street"].any() and not res["loc_valid"].any()


def test_a_model_without_its_data_extent_has_no_extent_polygon(model):
    import dataclasses

    assert model.data_extent_polygon() is not None
    bare = dataclasses.replace(model, stats={k: v for k, v in model.stats.items() if k != "data_extent"})
    assert bare.data_extent_polygon() is None
