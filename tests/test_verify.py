"""Location-wise verification (the paper's Algorithm 1) on hand-built blocks, in metres."""

from __future__ import annotations

import geopandas as gpd
import numpy as np
import pytest
from shapely.geometry import LineString, Point, box

from zebra_gis.verify import decide, direction_vector, verify_location

CRS = "EPSG:32631"  # UTM 31N (Paris)
X0, Y0 = 450_000.0, 5_411_000.0


def _scene():
    """A 10 m wide east-west street at y=Y0 between two blocks, and a north-south street at
    x=X0+150 bordered by block 1 only (the other side is the edge of the data)."""
    roads = gpd.GeoDataFrame(
        {
            "edge_id": [0, 1],
            "width_m": [10.0, 8.0],
            "bearing_deg": [90.0, 0.0],
        },
        geometry=[
            LineString([(X0 - 200, Y0), (X0 + 150, Y0)]),
            LineString([(X0 + 150, Y0 - 200), (X0 + 150, Y0 + 200)]),
        ],
        crs=CRS,
    )
    blocks = gpd.GeoDataFrame(
        {"block_id": [1, 2]},
        geometry=[
            box(X0 - 200, Y0 + 5, X0 + 146, Y0 + 100),  # north of the street, west of road 1
            box(X0 - 200, Y0 - 100, X0 + 146, Y0 - 5),  # south of the street
        ],
        crs=CRS,
    )
    return roads, blocks


def _pts(xy, bearings=None):
    data = {"crossing_bearing_deg": bearings} if bearings is not None else {}
    return gpd.GeoDataFrame(data, geometry=[Point(x, y) for x, y in xy], crs=CRS)


def test_crossing_between_two_blocks_passes():
    roads, blocks = _scene()
    res = verify_location(_pts([(X0, Y0 + 0.7)], [0.0]), blocks=blocks, roads=roads)
    r = res.iloc[0]
    assert bool(r.loc_valid) and bool(r.on_street)
    assert r.n_blocks_near == 2
    assert {r.block_a, r.block_b} == {1, 2}
    # walking north: block_a is the one ahead (north)
    assert r.block_a == 1 and r.block_b == 2
    assert r.road_width_m == pytest.approx(10.0)
    assert r.road_width_source == ""  # these roads do not say where their width comes from
    assert r.dist_to_road_m == pytest.approx(0.7, abs=1e-6)
    # asking for three blocks: the two are on both sides, and both stay (not block 1 twice)
    r3 = verify_location(_pts([(X0, Y0 + 0.7)], [0.0]), blocks=blocks, roads=roads, min_blocks=3).iloc[0]
    assert r3.loc_rule == "both_sides" and (r3.block_a, r3.block_b) == (1, 2)
    roads["width_source"] = ["lanes", "default"]
    roads.loc[0, "width_m"] = np.nan  # a road without a width: 7 m assumed, and said so
    r4 = verify_location(_pts([(X0, Y0 + 0.7)], [0.0]), blocks=blocks, roads=roads).iloc[0]
    assert (r4.road_width_m, r4.road_width_source) == (7.0, "assumed")
    r4 = verify_location(_pts([(X0 + 150.5, Y0 + 50)], [90.0]), blocks=blocks, roads=roads).iloc[0]
    assert (r4.road_width_m, r4.road_width_source) == (8.0, "default")


def test_both_sides_names_the_block_beyond_each_kerb():
    """A detection's centre just off the carriageway (within the on-street tolerance, 0.5 m into
    the north block) of a 10 m street: the south block is beyond the 10 m radius, so both_sides
    accepts it; its link joins the north and the south block (it was north to north), in walking
    order, and square to the road without a bearing."""
    roads, blocks = _scene()
    north = (X0, Y0 + 5.5)
    res = verify_location(_pts([north, north, north], [0.0, 180.0, np.nan]), blocks=blocks, roads=roads)
    assert (res.loc_rule == "both_sides").all() and res.loc_valid.all() and (res.n_blocks_near == 1).all()
    assert (res.block_a.iloc[0], res.block_b.iloc[0]) == (1, 2)  # walking north: block 1 ahead
    assert (res.block_a.iloc[1], res.block_b.iloc[1]) == (2, 1)  # walking south
    assert {res.block_a.iloc[2], res.block_b.iloc[2]} == {1, 2}


def test_verification_reports_progress_and_can_be_cancelled():
    from zebra_gis.errors import Cancelled

    roads, blocks = _scene()
    pts = _pts([(X0 + 10 * k, Y0 + 0.7) for k in range(5)], [0.0] * 5)
    calls = []
    res = verify_location(pts, blocks=blocks, roads=roads, progress=lambda d, t, m: calls.append((d, t)) or True)
    assert len(res) == 5 and calls == [(k, 5) for k in range(6)]
    with pytest.raises(Cancelled, match="verifying crossings"):
        verify_location(pts, blocks=blocks, roads=roads, progress=lambda d, t, m: d < 2)


def test_crossing_in_a_car_park_fails():
    roads, blocks = _scene()
    r = verify_location(_pts([(X0 - 50, Y0 + 40)]), blocks=blocks, roads=roads).iloc[0]
    assert not r.on_street
    assert r.n_blocks_near == 1
    assert not r.loc_valid


def test_off_street_detection_names_no_rule():
    # 8 m from the centre line of a 10 m street (on_street: within 6 m); with a 30 m search radius
    # both blocks are near, which alone would be the paper's rule: loc_rule names no accepting rule
    roads, blocks = _scene()
    r = verify_location(_pts([(X0, Y0 + 8)], [0.0]), blocks=blocks, roads=roads, width_factor=3.0).iloc[0]
    assert not r.on_street and r.n_blocks_near == 2
    assert not r.loc_valid and r.loc_rule == ""
    assert r.dist_to_road_m == pytest.approx(8.0)


def test_mid_block_crossing_with_one_block_fails():
    roads, blocks = _scene()
    # on road 1 (north-south, 8 m) where only block 1 borders it within the road width
    r = verify_location(_pts([(X0 + 150, Y0 + 60)], [90.0]), blocks=blocks, roads=roads).iloc[0]
    assert r.on_street
    assert r.n_blocks_near == 1
    assert r.block_a == 1 and r.block_b == -1
    assert not r.loc_valid


def test_off_street_detection_fails():
    roads, blocks = _scene()
    r = verify_location(_pts([(X0 + 400, Y0 + 300)]), blocks=blocks, roads=roads).iloc[0]
    assert not r.on_street
    assert r.n_blocks_near == 0
    assert r.dist_to_road_m == pytest.approx(np.hypot(250, 100), rel=1e-6)
    assert not r.loc_valid


def test_radius_scales_with_road_width():
    roads, blocks = _scene()
    # 10 m road: the blocks are 5 m from the centre line; with width_factor 0.4 (4 m) none is near
    r = verify_location(
        _pts([(X0, Y0)]), blocks=blocks, roads=roads, width_factor=0.4, min_radius_m=0.0
    ).iloc[0]
    assert r.search_radius_m == pytest.approx(4.0)
    assert r.n_blocks_near == 0
    # Algorithm 1 then rejects it; the walk across (rule "sides") still reaches the two kerbs
    paper = verify_location(_pts([(X0, Y0)]), blocks=blocks, roads=roads, width_factor=0.4, min_radius_m=0.0,
                            rule="paper").iloc[0]
    assert not paper.loc_valid
    assert r.loc_valid and r.loc_rule == "across_carriageways" and {r.block_a, r.block_b} == {1, 2}


def test_reprojection_is_announced_and_correct():
    roads, blocks = _scene()
    pts = _pts([(X0, Y0 + 0.7)]).to_crs(4326)
    with pytest.warns(UserWarning, match="reprojecting"):
        r = verify_location(pts, blocks=blocks, roads=roads)
    assert r.crs.to_epsg() == 4326  # the caller's CRS is kept
    assert bool(r.iloc[0].loc_valid)
    assert r.iloc[0].dist_to_road_m == pytest.approx(0.7, abs=1e-3)


def test_empty_input_gets_columns():
    roads, blocks = _scene()
    res = verify_location(_pts([]), blocks=blocks, roads=roads)
    assert len(res) == 0
    for c in ("loc_valid", "on_street", "block_a", "block_b", "n_blocks_near"):
        assert c in res.columns


def test_direction_vector_accounts_for_grid_convergence():
    # far east in zone 31 at 60 N, grid north differs from true north by ~2.6 degrees
    from pyproj import Transformer

    x, y = Transformer.from_crs(4326, CRS, always_xy=True).transform(5.9, 60.0)
    ux, uy = direction_vector(x, y, 0.0, CRS)
    grid_angle = np.degrees(np.arctan2(ux, uy))
    assert abs(grid_angle) > 2.0
    assert np.hypot(ux, uy) == pytest.approx(1.0)


def test_decide_statuses():
    df = gpd.GeoDataFrame(
        {
            "loc_valid": [True, True, False, False],
            "cls_valid": [True, False, True, False],
        },
        geometry=[Point(0, 0)] * 4,
        crs=CRS,
    )
    d = decide(df)
    assert list(d.status) == ["verified", "rejected_classifier", "rejected_location", "rejected_both"]
    assert list(d.verified) == [True, False, False, False]
    assert list(decide(df, rule="either").verified) == [True, True, True, False]
    with pytest.raises(ValueError):
        decide(df, rule="nope")


def test_street_leaving_the_data_passes_with_a_block_on_both_sides():
    """A street running out of the extract: one partial block wraps around it (at_data_edge)."""
    import shapely

    from zebra_gis.blocks import blocks_from_roads

    # a closed square of streets plus a stub leaving it to the east, inside a data extent
    roads = gpd.GeoDataFrame(
        {"edge_id": range(5), "width_m": [8.0] * 5, "highway": ["residential"] * 5,
         "bearing_deg": [90.0, 0.0, 90.0, 0.0, 90.0]},
        geometry=[
            LineString([(X0, Y0), (X0 + 100, Y0)]),
            LineString([(X0 + 100, Y0), (X0 + 100, Y0 + 100)]),
            LineString([(X0 + 100, Y0 + 100), (X0, Y0 + 100)]),
            LineString([(X0, Y0 + 100), (X0, Y0)]),
            LineString([(X0 + 100, Y0 + 50), (X0 + 180, Y0 + 50)]),  # the stub leaving the data
        ],
        crs=CRS,
    )
    extent = shapely.box(X0 - 50, Y0 - 50, X0 + 200, Y0 + 150)
    closed = blocks_from_roads(roads, extent=extent)
    open_ = blocks_from_roads(roads)
    assert len(open_) == 1 and not open_.at_data_edge.any()
    assert closed.at_data_edge.sum() >= 1
    on_stub = _pts([(X0 + 150, Y0 + 50.5)], [0.0])
    r_open = verify_location(on_stub, blocks=open_, roads=roads).iloc[0]
    r_closed = verify_location(on_stub, blocks=closed, roads=roads).iloc[0]
    assert r_open.on_street and not r_open.loc_valid and r_open.loc_rule == ""
    assert r_closed.loc_valid and r_closed.loc_rule == "both_sides"
    # one block on both kerbs: the crossing links that block to itself (a link and a graph edge)
    assert r_closed.block_a >= 0 and r_closed.block_b == r_closed.block_a
    from zebra_gis.links import links_from_crossings

    link = links_from_crossings(verify_location(on_stub, blocks=closed, roads=roads), closed)
    assert len(link) == 1 and link.length_m.iloc[0] == pytest.approx(8.0, abs=0.5)   # kerb to kerb of the 8 m stub
    # without a walking bearing the far kerb is found away from the near one, not the same point twice
    no_bearing = verify_location(on_stub, blocks=closed, roads=roads).assign(crossing_bearing_deg=np.nan)
    link2 = links_from_crossings(no_bearing, closed)
    assert link2.length_m.iloc[0] == pytest.approx(8.0, abs=0.5)
    (_, y0), _, (_, y1) = link2.geometry.iloc[0].coords
    assert (y0 - (Y0 + 50)) * (y1 - (Y0 + 50)) < 0   # one end either side of the stub's centre line
    paper = verify_location(on_stub, blocks=closed, roads=roads, rule="paper").iloc[0]
    assert not paper.loc_valid
    # the paper's rule still applies inside the data: a crossing on the square's north street
    # has the inner block and the outer edge block: two distinct blocks
    r_in = verify_location(_pts([(X0 + 30, Y0 + 100)], [0.0]), blocks=closed, roads=roads).iloc[0]
    assert r_in.loc_valid and r_in.loc_rule == "two_blocks"
    # but a detection far off the street at the edge is still rejected
    off = verify_location(_pts([(X0 + 150, Y0 + 120)]), blocks=closed, roads=roads).iloc[0]
    assert not off.on_street and not off.loc_valid


def test_street_along_the_edge_of_the_data_passes_with_the_extent():
    """The scene's north-south street (8 m, at x = X0 + 150) has block 1 to the west and the edge
    of the data 1 m east of its centre line: its far kerb is not in the data. Without the extent
    the check rejects a crossing there (one block near, no block beyond the east kerb); with it
    the walk across reaches block 1 one way and leaves the data over carriageway the other."""
    import shapely

    from zebra_gis.errors import CRSError, OptionError
    from zebra_gis.links import links_from_crossings

    roads, blocks = _scene()
    extent = shapely.box(X0 - 200, Y0 - 100, X0 + 151, Y0 + 100)
    east = _pts([(X0 + 150, Y0 + 50)], [90.0])
    r0 = verify_location(east, blocks=blocks, roads=roads).iloc[0]
    assert r0.on_street and r0.n_blocks_near == 1 and not r0.loc_valid and r0.loc_rule == ""
    r = verify_location(east, blocks=blocks, roads=roads, extent=extent).iloc[0]
    assert r.loc_valid and r.loc_rule == "data_edge"
    assert (r.block_a, r.block_b) == (-1, 1)   # ahead (east): beyond the data; behind: block 1
    # square to the road without a bearing: the same two sides, in the normal's order
    r_nb = verify_location(_pts([(X0 + 150, Y0 + 50)]), blocks=blocks, roads=roads, extent=extent).iloc[0]
    assert r_nb.loc_rule == "data_edge" and {r_nb.block_a, r_nb.block_b} == {-1, 1}
    # no link: the other side is not in the data
    assert len(links_from_crossings(verify_location(east, blocks=blocks, roads=roads, extent=extent), blocks)) == 0
    # the edge 10 m beyond the centre line: 5 m of land in the data, neither road nor block
    wide = shapely.box(X0 - 200, Y0 - 100, X0 + 160, Y0 + 100)
    assert not verify_location(east, blocks=blocks, roads=roads, extent=wide).iloc[0].loc_valid
    # a crossing beyond the data (the edge 2 m west of it, beyond DATA_EDGE_TOLERANCE_M) is not at its edge
    short = shapely.box(X0 - 200, Y0 - 100, X0 + 148, Y0 + 100)
    assert not verify_location(east, blocks=blocks, roads=roads, extent=short).iloc[0].loc_valid
    # the edge on the street's centre line (a street on the bounds of the street nodes): its
    # crossings lie on both sides of it and pass alike (on it or 0.1 / 0.5 m beyond: rejected
    # before the tolerance, 0.1 m inside accepted), not 1.5 m beyond
    on_line = shapely.box(X0 - 200, Y0 - 100, X0 + 150, Y0 + 100)
    dx = [-0.1, 0.0, 0.1, 0.5, 1.5]
    at = verify_location(_pts([(X0 + 150 + d, Y0 + 50) for d in dx], [90.0] * len(dx)), blocks=blocks,
                         roads=roads, extent=on_line)
    assert list(at.loc_rule) == ["data_edge"] * 4 + [""] and list(at.block_b[:4]) == [1] * 4
    # the data leaving on both sides before any block: nothing says it is a street crossing
    strip = shapely.box(X0 + 149, Y0 - 100, X0 + 151, Y0 + 100)
    assert not verify_location(east, blocks=blocks, roads=roads, extent=strip).iloc[0].loc_valid
    # Algorithm 1 alone knows no edge; a point off the street stays rejected
    assert not verify_location(east, blocks=blocks, roads=roads, extent=extent, rule="paper").iloc[0].loc_valid
    off = verify_location(_pts([(X0 + 140, Y0 + 50)], [90.0]), blocks=blocks, roads=roads, extent=extent).iloc[0]
    assert not off.on_street and not off.loc_valid
    # the other crossings of the scene are as without the extent
    inner = _pts([(X0, Y0), (X0 + 50, Y0 + 0.7), (X0 + 100, Y0 + 30)], [0.0, 0.0, 0.0])
    a = verify_location(inner, blocks=blocks, roads=roads)
    b = verify_location(inner, blocks=blocks, roads=roads, extent=extent)
    assert a.drop(columns="geometry").equals(b.drop(columns="geometry"))
    with pytest.raises(OptionError, match="extent must be a shapely Polygon"):
        verify_location(east, blocks=blocks, roads=roads, extent=gpd.GeoSeries([extent], crs=CRS))
    with pytest.raises(CRSError, match="does not overlap the blocks"):
        verify_location(east, blocks=blocks, roads=roads, extent=shapely.box(2.3, 48.8, 2.4, 48.9))


def test_road_bearing_is_the_local_direction_of_a_curved_edge():
    """One osmnx edge can bend (simplified graph): 100 m east, then 100 m north. A crossing on the
    east-west part gets the road bearing there (90°), not the edge's end-to-end bearing (≈ 45°)."""
    roads = gpd.GeoDataFrame({"edge_id": [0], "width_m": [10.0], "bearing_deg": [45.0]},
                             geometry=[LineString([(X0, Y0), (X0 + 100, Y0), (X0 + 100, Y0 + 100)])], crs=CRS)
    blocks = gpd.GeoDataFrame({"block_id": [1, 2]},
                              geometry=[box(X0, Y0 + 5, X0 + 95, Y0 + 100), box(X0, Y0 - 100, X0 + 200, Y0 - 5)],
                              crs=CRS)
    r = verify_location(_pts([(X0 + 40, Y0 + 1), (X0 + 101, Y0 + 60)], [0.0, 90.0]), blocks=blocks, roads=roads)
    # UTM grid north is ~1.3° off true north here (grid convergence): bearings within 2°
    assert r.road_bearing_deg.iloc[0] == pytest.approx(90.0, abs=2.0)
    assert r.road_bearing_deg.iloc[1] == pytest.approx(0.0, abs=2.0) or r.road_bearing_deg.iloc[1] > 178.0


def test_dual_carriageway_crossing_walks_across_to_the_block_beyond():
    """A zebra on one carriageway of a dual carriageway: the median (2 m) is too narrow to be a
    block, so one block is near; walking across, the other block lies beyond the second
    carriageway, over carriageway only."""
    def roads_with(*lines):
        return gpd.GeoDataFrame({"edge_id": range(len(lines)), "width_m": [8.0] * len(lines),
                                 "bearing_deg": [90.0] * len(lines)}, geometry=list(lines), crs=CRS)

    def blocks_of(*geoms):
        return gpd.GeoDataFrame({"block_id": range(1, len(geoms) + 1)}, geometry=list(geoms), crs=CRS)

    north_cw = LineString([(X0 - 200, Y0), (X0 + 200, Y0)])
    south_cw = LineString([(X0 + 200, Y0 - 10), (X0 - 200, Y0 - 10)])  # one-way, drawn the other way
    north_block = box(X0 - 200, Y0 + 4, X0 + 200, Y0 + 80)
    south_block = box(X0 - 200, Y0 - 86, X0 + 200, Y0 - 14)
    blocks = blocks_of(north_block, south_block)
    zebra = _pts([(X0, Y0 + 0.5)], [0.0])
    r = verify_location(zebra, blocks=blocks, roads=roads_with(north_cw, south_cw)).iloc[0]
    assert r.on_street and r.n_blocks_near == 1
    assert r.loc_valid and r.loc_rule == "across_carriageways"
    # the blocks the walk reaches are the two the crossing links: north ahead (bearing 0), south behind
    assert (r.block_a, r.block_b) == (1, 2)
    # blocks without a block_id column are numbered by row, the walk included
    unnamed = blocks.drop(columns="block_id")
    r_u = verify_location(zebra, blocks=unnamed, roads=roads_with(north_cw, south_cw)).iloc[0]
    assert r_u.loc_rule == "across_carriageways" and (r_u.block_a, r_u.block_b) == (0, 1)
    # without a walking bearing the walk goes square to the road: the same here
    r_nb = verify_location(_pts([(X0, Y0 + 0.5)]), blocks=blocks, roads=roads_with(north_cw, south_cw)).iloc[0]
    assert r_nb.loc_valid and r_nb.loc_rule == "across_carriageways"
    # Algorithm 1 alone rejects it, as before
    assert not verify_location(zebra, blocks=blocks, roads=roads_with(north_cw, south_cw), rule="paper").iloc[0].loc_valid
    # without the second carriageway the walk crosses 9 m of land that is neither road nor block
    assert not verify_location(zebra, blocks=blocks, roads=roads_with(north_cw)).iloc[0].loc_valid
    # nor with no block beyond the second carriageway
    assert not verify_location(zebra, blocks=blocks_of(north_block), roads=roads_with(north_cw, south_cw)).iloc[0].loc_valid
    # a 10 m median without a block of its own (8 m off road) is not crossed either
    far_cw = LineString([(X0 - 200, Y0 - 18), (X0 + 200, Y0 - 18)])
    far_block = box(X0 - 200, Y0 - 90, X0 + 200, Y0 - 22)
    assert not verify_location(zebra, blocks=blocks_of(north_block, far_block),
                               roads=roads_with(north_cw, far_cw)).iloc[0].loc_valid
    # three carriageways side by side (a service lane beside the two): the walk crosses them all
    lane = LineString([(X0 - 200, Y0 - 18), (X0 + 200, Y0 - 18)])
    r3 = verify_location(zebra, blocks=blocks_of(north_block, far_block),
                         roads=roads_with(north_cw, south_cw, lane)).iloc[0]
    assert r3.loc_valid and r3.loc_rule == "across_carriageways"
    # the walk follows the crossing's bearing: walking along the street (90°) reaches no block
    along = verify_location(_pts([(X0, Y0 + 0.5)], [90.0]), blocks=blocks, roads=roads_with(north_cw, south_cw)).iloc[0]
    assert not along.loc_valid


def test_walk_across_a_junction_whose_kerbs_lie_beyond_the_search_radius():
    """A zebra inside a junction whose two ways OSM draws 10 m apart (8 m carriageways): its
    centre is 4.5 m from the nearest centre line, both kerbs 8.5 m and 9.5 m away, beyond the
    8 m radius, so no block is near. The walk across reaches a block each way over carriageway
    only (before, no block near was a rejection: 3 mapped crossings of Paris, 1 of Monaco)."""
    roads = gpd.GeoDataFrame({"edge_id": [0, 1], "width_m": [8.0, 8.0], "bearing_deg": [90.0, 90.0]},
                             geometry=[LineString([(X0 - 200, Y0), (X0 + 200, Y0)]),
                                       LineString([(X0 - 200, Y0 - 10), (X0 + 200, Y0 - 10)])], crs=CRS)
    blocks = gpd.GeoDataFrame({"block_id": [1, 2]}, geometry=[box(X0 - 200, Y0 + 4, X0 + 200, Y0 + 80),
                                                              box(X0 - 200, Y0 - 90, X0 + 200, Y0 - 14)], crs=CRS)
    for bearing in ([0.0], None):  # along the crossing's bearing, and square to the road without one
        r = verify_location(_pts([(X0, Y0 - 4.5)], bearing), blocks=blocks, roads=roads).iloc[0]
        assert r.on_street and r.n_blocks_near == 0 and r.search_radius_m == pytest.approx(8.0)
        assert r.loc_valid and r.loc_rule == "across_carriageways"
        assert {r.block_a, r.block_b} == {1, 2}
    r = verify_location(_pts([(X0, Y0 - 4.5)], [0.0]), blocks=blocks, roads=roads).iloc[0]
    assert (r.block_a, r.block_b) == (1, 2)  # walking north: block 1 ahead
    # Algorithm 1 alone rejects it
    assert not verify_location(_pts([(X0, Y0 - 4.5)], [0.0]), blocks=blocks, roads=roads, rule="paper").iloc[0].loc_valid
    # with one block only (the other side is a river, say) the walk finds no kerb beyond: rejected
    one = blocks[blocks["block_id"] == 1]
    assert not verify_location(_pts([(X0, Y0 - 4.5)], [0.0]), blocks=one, roads=roads).iloc[0].loc_valid
    # a point off the carriageway stays rejected however the blocks lie
    off = verify_location(_pts([(X0, Y0 + 7.0)]), blocks=blocks, roads=roads).iloc[0]
    assert not off.on_street and not off.loc_valid and off.loc_rule == ""


def test_blocks_in_feet_or_web_mercator_are_refused():
    """verify_location and blocks_from_roads took any projected CRS as metres: in US feet every
    crossing failed (122 of 122 on the sample); now a CRSError naming the unit and the fix."""
    from zebra_gis.blocks import blocks_from_roads
    from zebra_gis.errors import CRSError

    roads, blocks = _scene()
    pts = _pts([(X0, Y0 + 0.7)], [0.0])
    for crs, problem in (("EPSG:2263", "unit is 0.3048"), ("EPSG:3857", "scale there is")):
        with pytest.raises(CRSError, match=f"the blocks: .*{problem}.*distances must be in ground metres"):
            verify_location(pts.to_crs(crs), blocks=blocks.to_crs(crs), roads=roads.to_crs(crs))
        with pytest.raises(CRSError, match=f"the roads: .*{problem}"):
            blocks_from_roads(roads.assign(highway="residential").to_crs(crs))


def test_a_detection_without_stripe_evidence_walks_square_to_the_road():
    """Orientation confidence 0 (fewer than two stripes measured: a verified Monaco crossing
    pointed 70° off its walking direction, its link 9.3 m across a 6 m street): the pipeline
    drops its bearings before the location check (which then walks square to the road, not along
    the wrong bearing) and gives it the road's direction after it, flagged ``"road"``. A measured
    one keeps its own."""
    from zebra_gis.pipeline import _bearings_from_road, _drop_unmeasured_bearings

    roads, blocks = _scene()
    pts = _pts([(X0, Y0 + 0.7), (X0 + 20, Y0 + 0.7)], [45.0, 10.0])
    pts["stripe_bearing_deg"] = [135.0, 100.0]
    pts["orientation_confidence"] = [0.0, 0.9]
    pts["orientation_method"] = "default"
    pts["band_measured"] = True
    unmeasured = _drop_unmeasured_bearings(pts)
    assert unmeasured.tolist() == [True, False]
    out = verify_location(pts, blocks=blocks, roads=roads)
    _bearings_from_road(out, unmeasured)
    r0, r1 = out.iloc[0], out.iloc[1]
    # the street runs east-west on the UTM grid: 89.5° true (grid convergence); walking square to it
    assert r0.road_bearing_deg == pytest.approx(90.0, abs=1.0)
    assert r0.crossing_bearing_deg == pytest.approx((r0.road_bearing_deg + 90.0) % 180.0, abs=1e-9)
    assert r0.stripe_bearing_deg == pytest.approx(r0.road_bearing_deg, abs=1e-9)
    assert r0.orientation_method == "road" and not r0.band_measured and r0.loc_valid
    # its blocks in the order of the direction it was given: walking (almost) south, block 1 (north)
    # behind, block 2 ahead
    assert r0.crossing_bearing_deg > 170 and (r0.block_a, r0.block_b) == (2, 1)
    assert (r1.crossing_bearing_deg, r1.orientation_method, bool(r1.band_measured)) == (10.0, "default", True)


# --- cases found by mutation testing (thirty-third session): each fails on a plausible slip


def _mt_roads(*lines, width=10.0, bearing=90.0):
    return gpd.GeoDataFrame({"edge_id": range(len(lines)), "width_m": [width] * len(lines),
                             "bearing_deg": [bearing] * len(lines)}, geometry=list(lines), crs=CRS)


def _mt_blocks(*geoms, ids=None):
    return gpd.GeoDataFrame({"block_id": list(ids) if ids is not None else list(range(1, len(geoms) + 1))},
                            geometry=list(geoms), crs=CRS)


def test_two_parts_of_one_block_are_one_block_not_two():
    """Blocks are counted by distinct block_id (a block given as two rows, e.g. a
    MultiPolygon exploded, on both kerbs of a street is one block, not the paper's two)."""
    from zebra_gis.verify import verify_location

    roads = _mt_roads(LineString([(X0 - 200, Y0), (X0 + 200, Y0)]))
    blocks = _mt_blocks(box(X0 - 200, Y0 + 5, X0 + 200, Y0 + 100), box(X0 - 200, Y0 - 100, X0 + 200, Y0 - 5), ids=[7, 7])
    r = verify_location(_pts([(X0, Y0 + 0.7)], [0.0]), blocks=blocks, roads=roads, rule="paper").iloc[0]
    assert r.on_street and r.n_blocks_near == 1
    assert not r.loc_valid and r.loc_rule == ""


def test_both_sides_looks_just_beyond_each_kerb():
    """The both-sides test probes 0.5 m beyond each kerb (w/2 + 0.5), not a road width
    away: a 2 m deep block (a strip between two streets) just beyond the south kerb counts."""
    from zebra_gis.verify import verify_location

    roads = _mt_roads(LineString([(X0 - 200, Y0), (X0 + 200, Y0)]))
    blocks = _mt_blocks(box(X0 - 200, Y0 + 5, X0 + 200, Y0 + 100), box(X0 - 200, Y0 - 7, X0 + 200, Y0 - 5))
    r = verify_location(_pts([(X0, Y0 + 5.5)], [0.0]), blocks=blocks, roads=roads).iloc[0]
    assert r.on_street and r.n_blocks_near == 1
    assert r.loc_valid and r.loc_rule == "both_sides" and (r.block_a, r.block_b) == (1, 2)


def test_block_ahead_is_the_one_straight_ahead_not_the_one_beside():
    """_pick_sides prefers the block straight ahead (lateral offset weighs 2x) over a
    block beside the walking line whose kerb is 0.5 m nearer along it (a side street's corner)."""
    from zebra_gis.verify import verify_location

    roads = _mt_roads(LineString([(X0 - 200, Y0), (X0 + 200, Y0)]))
    blocks = _mt_blocks(box(X0 - 200, Y0 + 5, X0 + 1, Y0 + 100),      # 1: straight ahead (north), kerb 5 m
                     box(X0 - 200, Y0 - 100, X0 + 200, Y0 - 5),    # 2: south
                     box(X0 + 3, Y0 + 4.5, X0 + 200, Y0 + 100))    # 3: 3 m east of the line, kerb 4.5 m
    r = verify_location(_pts([(X0, Y0)], [0.0]), blocks=blocks, roads=roads).iloc[0]
    assert r.n_blocks_near == 3 and r.loc_rule == "two_blocks"
    assert (r.block_a, r.block_b) == (1, 2)


def test_walk_across_refuses_three_metres_of_land_between_carriageways():
    """The walk across carriageways allows at most WALK_OFF_ROAD_M (1 m) off the
    carriageways; a 3 m strip that is neither road nor block between two carriageways is refused
    (the 2 m median of the existing test has no off-road length at all)."""
    from zebra_gis.verify import WALK_OFF_ROAD_M, verify_location

    assert WALK_OFF_ROAD_M == 1.0
    north_cw = LineString([(X0 - 200, Y0), (X0 + 200, Y0)])           # 8 m: carriageway to Y0-5 with slack
    south_cw = LineString([(X0 - 200, Y0 - 13), (X0 + 200, Y0 - 13)])  # from Y0-8: 3 m of land between
    blocks = _mt_blocks(box(X0 - 200, Y0 + 4, X0 + 200, Y0 + 80), box(X0 - 200, Y0 - 90, X0 + 200, Y0 - 17))
    zebra = _pts([(X0, Y0 + 0.5)], [0.0])
    r = verify_location(zebra, blocks=blocks, roads=_mt_roads(north_cw, south_cw, width=8.0)).iloc[0]
    assert r.on_street and r.n_blocks_near == 1 and not r.loc_valid and r.loc_rule == ""
    # with only 0.5 m of land (carriageway from Y0-5.5) it is crossed
    south_cw2 = LineString([(X0 - 200, Y0 - 10.5), (X0 + 200, Y0 - 10.5)])
    blocks2 = _mt_blocks(box(X0 - 200, Y0 + 4, X0 + 200, Y0 + 80), box(X0 - 200, Y0 - 90, X0 + 200, Y0 - 14.5))
    r2 = verify_location(zebra, blocks=blocks2, roads=_mt_roads(north_cw, south_cw2, width=8.0)).iloc[0]
    assert r2.loc_valid and r2.loc_rule == "across_carriageways" and (r2.block_a, r2.block_b) == (1, 2)


def test_classifier_decision_accepts_the_threshold_itself():
    """Cls_valid is probability >= threshold (documented "at or above"); NaN is 0."""
    from zebra_gis.verify import classifier_decision

    got = classifier_decision([0.5, 0.4999, 0.51, np.nan, 1.0], threshold=0.5)
    assert got.tolist() == [True, False, True, False, True]
    assert classifier_decision([0.0, np.nan], threshold=0.0).tolist() == [True, True]


# --- cases found by mutation testing (fortieth session): each fails on a plausible slip


def test_both_sides_reaches_at_least_a_metre_beyond_each_kerb_with_a_small_radius():
    """With width_factor 0.5 a 10 m road has a 5 m radius, which ends at the kerbs; the both-sides
    probe 0.5 m beyond each kerb still looks 1 m around it (radius - 5.5 m would be -0.5 m)."""
    roads = _mt_roads(LineString([(X0 - 200, Y0), (X0 + 200, Y0)]))
    blocks = _mt_blocks(box(X0 - 200, Y0 + 5, X0 + 200, Y0 + 100), box(X0 - 200, Y0 - 100, X0 + 200, Y0 - 5),
                        ids=[4, 4])   # one block wrapping round (two rows of one block_id)
    r = verify_location(_pts([(X0, Y0 + 0.5)], [0.0]), blocks=blocks, roads=roads, width_factor=0.5).iloc[0]
    assert r.search_radius_m == 5.0 and r.n_blocks_near == 1
    assert r.loc_rule == "both_sides" and (r.block_a, r.block_b) == (4, 4)


def test_walk_across_refuses_two_metres_of_land_between_carriageways():
    """WALK_OFF_ROAD_M is 1 m: 2 m of land between two carriageways is refused as well as 3 m."""
    north_cw = LineString([(X0 - 200, Y0), (X0 + 200, Y0)])            # carriageway with slack to Y0-5
    south_cw = LineString([(X0 - 200, Y0 - 12), (X0 + 200, Y0 - 12)])  # from Y0-7: 2 m of land between
    blocks = _mt_blocks(box(X0 - 200, Y0 + 4, X0 + 200, Y0 + 80), box(X0 - 200, Y0 - 90, X0 + 200, Y0 - 16))
    r = verify_location(_pts([(X0, Y0 + 0.5)], [0.0]), blocks=blocks,
                        roads=_mt_roads(north_cw, south_cw, width=8.0)).iloc[0]
    assert r.on_street and r.n_blocks_near == 1 and not r.loc_valid and r.loc_rule == ""


def test_walk_across_from_a_centre_inside_a_block_is_refused():
    """A centre inside a block (a block drawn over the carriageway) is not on a street: the walk
    from it does not count the block as reached at 0 m (with it, a second carriageway leading to a
    block 12 m south made it across_carriageways)."""
    roads = _mt_roads(LineString([(X0 - 200, Y0), (X0 + 200, Y0)]),
                      LineString([(X0 - 200, Y0 - 8), (X0 + 200, Y0 - 8)]), width=6.0)
    blocks = _mt_blocks(box(X0 - 200, Y0 - 0.5, X0 + 200, Y0 + 100), box(X0 - 200, Y0 - 100, X0 + 200, Y0 - 12))
    r = verify_location(_pts([(X0, Y0)], [0.0]), blocks=blocks, roads=roads, min_radius_m=4.0).iloc[0]
    assert r.on_street and r.n_blocks_near == 1 and not r.loc_valid and r.loc_rule == ""
    # the same crossing 1.5 m south, 1 m out of the block: across the carriageways
    r2 = verify_location(_pts([(X0, Y0 - 1.5)], [0.0]), blocks=blocks, roads=roads, min_radius_m=4.0).iloc[0]
    assert r2.loc_rule == "across_carriageways" and (r2.block_a, r2.block_b) == (1, 2)


def test_a_crossing_outside_the_data_is_not_at_its_edge():
    """The data's extent lies east of the scene's north-south street, its grown edge 1 m east of the
    crossing: the walk east meets that edge first, but a crossing outside the data is at no edge of it."""
    import shapely

    roads, blocks = _scene()
    east_of_street = shapely.box(X0 + 152, Y0 - 100, X0 + 400, Y0 + 100)
    r = verify_location(_pts([(X0 + 150, Y0 + 50)], [90.0]), blocks=blocks, roads=roads,
                        extent=east_of_street).iloc[0]
    assert r.on_street and r.n_blocks_near == 1 and not r.loc_valid and r.loc_rule == ""


def test_the_location_check_reads_the_layers_once_not_per_crossing(monkeypatch):
    """Each crossing read its point, its road's line (up to three times) and the blocks' index
    through ``iloc`` / ``.geometry`` / ``.sindex`` (20-50 us each: 0.3 s of the 1.0 s of CPU of 952
    Paris crossings), and ``ways_at`` its road's columns by ``iloc``. Now no row is taken by
    ``iloc`` and the blocks' index is read once, for 1 crossing as for 200; the results are the
    same as one crossing at a time."""
    import pandas as pd

    roads, blocks = _scene()
    roads["osm_way_ids"] = [[11], [12]]
    roads["name"] = ["Rue A", "Rue B"]
    xs = X0 - 150 + np.arange(200) * 1.5
    pts = _pts([(x, Y0 + 0.7) for x in xs], [0.0] * 200)
    counts = {"iloc": 0, "sindex": 0}
    real_iloc = pd.core.indexing._iLocIndexer.__getitem__
    real_sindex = gpd.GeoDataFrame.sindex.fget

    def iloc(self, key):
        counts["iloc"] += 1
        return real_iloc(self, key)

    def sindex(self):
        counts["sindex"] += 1 if self is blocks else 0
        return real_sindex(self)

    monkeypatch.setattr(pd.core.indexing._iLocIndexer, "__getitem__", iloc)
    monkeypatch.setattr(gpd.GeoDataFrame, "sindex", property(sindex))
    res = verify_location(pts, blocks=blocks, roads=roads)
    assert counts == {"iloc": 0, "sindex": 1}, counts
    monkeypatch.undo()
    assert res.loc_valid.all() and res.osm_way_id.tolist() == [11] * 200 and set(res.road_name) == {"Rue A"}
    one = pd.concat([verify_location(pts.iloc[[i]], blocks=blocks, roads=roads) for i in (0, 99, 199)])
    cols = ["road_edge_id", "osm_way_id", "road_name", "road_bearing_deg", "dist_to_road_m", "block_a", "block_b",
            "loc_rule"]
    assert one[cols].to_dict("records") == res.iloc[[0, 99, 199]][cols].to_dict("records")
