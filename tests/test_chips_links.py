"""Chip planning (intersections, corridors) and block-to-block links, in metres."""

from __future__ import annotations

import math

import geopandas as gpd
import networkx as nx
import numpy as np
import pyproj
import pytest
import shapely
from shapely.geometry import LineString, Point, box
from test_verify import _mt_blocks  # (the same UTM 31N frame, CRS and X0, Y0)

from zebra_gis.chips import corridor_chips, intersection_chips
from zebra_gis.export.graph import write_graphml
from zebra_gis.links import links_from_crossings, pedestrian_graph

CRS = "EPSG:32631"
X0, Y0 = 450_000.0, 5_411_000.0


def test_intersection_chips_centred_and_sized():
    inter = gpd.GeoDataFrame(
        {"intersection_id": [3, 9]}, geometry=[Point(X0, Y0), Point(X0 + 100, Y0 + 50)], crs=CRS
    )
    ch = intersection_chips(inter, size_m=72.0)
    assert list(ch.chip_id) == ["i3", "i9"]
    for r, p in zip(ch.itertuples(), inter.geometry, strict=True):
        minx, miny, maxx, maxy = r.geometry.bounds
        assert maxx - minx == pytest.approx(72.0) and maxy - miny == pytest.approx(72.0)
        assert r.geometry.centroid.distance(p) < 1e-9


def test_corridor_chips_cover_every_crossing_wholly():
    rng = np.random.default_rng(0)
    roads = gpd.GeoDataFrame(
        {"width_m": [10.0, 8.0, 6.0]},
        geometry=[
            LineString([(X0, Y0), (X0 + 400, Y0 + 30)]),
            LineString([(X0 + 200, Y0 - 150), (X0 + 180, Y0 + 250)]),
            LineString([(X0 - 50, Y0 + 200), (X0 + 300, Y0 + 320)]),
        ],
        crs=CRS,
    )
    size, overlap = 64.0, 16.0
    ch = corridor_chips(roads, size_m=size, overlap_m=overlap)
    assert len(ch) > 0
    # every chip touches a carriageway
    carriage = shapely.union_all(roads.buffer(roads.width_m / 2 + 2.0))
    assert all(g.intersects(carriage) for g in ch.geometry)
    # any 14 m crossing footprint centred on a road lies wholly inside at least one chip
    cells = ch.geometry.to_numpy()
    for _ in range(200):
        line = roads.geometry.iloc[rng.integers(len(roads))]
        p = line.interpolate(rng.uniform(0, line.length))
        fp = p.buffer(7.0)
        assert any(c.contains(fp) for c in cells)


def test_corridor_chips_respect_area():
    roads = gpd.GeoDataFrame({"width_m": [8.0]}, geometry=[LineString([(X0, Y0), (X0 + 1000, Y0)])], crs=CRS)
    full = corridor_chips(roads, size_m=64, overlap_m=16)
    part = corridor_chips(roads, size_m=64, overlap_m=16, area=box(X0, Y0 - 50, X0 + 200, Y0 + 50))
    assert 0 < len(part) < len(full)
    with pytest.raises(ValueError):
        corridor_chips(roads, size_m=10, overlap_m=10)
    # a stride under half the side reads every pixel more than four times: refused
    with pytest.raises(ValueError, match="at most half the chip side.*use chips of 32 m or more"):
        corridor_chips(roads, size_m=20, overlap_m=16)
    assert len(corridor_chips(roads, size_m=20, overlap_m=10)) == 1000 // 10 + 1


def _blocks():
    return gpd.GeoDataFrame(
        {"block_id": [1, 2], "area_m2": [1.0, 1.0]},
        geometry=[box(X0 - 100, Y0 + 5, X0 + 100, Y0 + 80), box(X0 - 100, Y0 - 80, X0 + 100, Y0 - 5)],
        crs=CRS,
    )


def test_link_goes_kerb_to_kerb_along_bearing():
    cr = gpd.GeoDataFrame(
        {"crossing_id": [1], "block_a": [1], "block_b": [2], "crossing_bearing_deg": [0.0]},
        geometry=[Point(X0 + 10, Y0 + 1)],
        crs=CRS,
    )
    links = links_from_crossings(cr, _blocks())
    assert len(links) == 1
    line = links.geometry.iloc[0]
    (xb, yb), (xc, yc), (xa, ya) = line.coords[0], line.coords[1], line.coords[2]
    assert (xc, yc) == pytest.approx((X0 + 10, Y0 + 1))
    # kerb of block_b (south, behind) → centre → kerb of block_a (north: ahead along the walking
    # bearing, due north), so the line runs along the bearing; true north: UTM grid convergence
    # near 2.3 E at this point is < 1 deg
    assert ya == pytest.approx(Y0 + 5, abs=1e-6) and yb == pytest.approx(Y0 - 5, abs=1e-6)
    assert abs(xa - xc) < 0.1 and abs(xb - xc) < 0.1
    assert links.length_m.iloc[0] == pytest.approx(10.0, abs=0.01)


def _beside_a_corner():
    """Blocks 1 (north) and 2 (south, its corner 2 m west of the walking line) and crossing 1
    walking due north from block 2 to block 1 at X0 + 10."""
    blocks = gpd.GeoDataFrame(
        {"block_id": [1, 2], "area_m2": [1.0, 1.0]},
        geometry=[box(X0 - 100, Y0 + 5, X0 + 100, Y0 + 80), box(X0 - 100, Y0 - 80, X0 + 8, Y0 - 5)],
        crs=CRS,
    )
    cr = gpd.GeoDataFrame({"crossing_id": [1], "block_a": [1], "block_b": [2], "crossing_bearing_deg": [0.0]},
                          geometry=[Point(X0 + 10, Y0 + 1)], crs=CRS)
    return blocks, cr


def test_link_beside_a_block_corner_stays_straight_along_the_bearing():
    # block_b ends 2 m west of the walking line: the line due south passes its corner; the end
    # lies on the line abreast of the corner (the kerb line, 6 m south), not bent to the corner
    blocks, cr = _beside_a_corner()
    link = links_from_crossings(cr, blocks).iloc[0]
    coords = np.array(link.geometry.coords)
    seg = np.diff(coords, axis=0)
    heading = np.degrees(np.arctan2(seg[:, 0], seg[:, 1]))
    assert heading[0] == pytest.approx(heading[1], abs=1e-6)  # one straight line
    assert link.ends_on_kerb == 1
    assert link.length_m == pytest.approx(10.0, abs=0.05)  # kerb to kerb (true north is 0.5 deg off grid north)
    assert coords[2][1] == pytest.approx(Y0 + 5, abs=1e-6)  # the kerb ahead (block_a) is reached
    assert links_from_crossings(cr, _blocks()).ends_on_kerb.tolist() == [2]
    # both blocks ahead (verify's two nearest when none is behind): block_b's end is its nearest
    # kerb point, never on the far side of the crossing where there is no block
    ahead = gpd.GeoDataFrame(
        {"block_id": [1, 2], "area_m2": [1.0, 1.0]},
        geometry=[box(X0 + 5, Y0 + 5, X0 + 50, Y0 + 50), box(X0 - 50, Y0 + 4, X0 - 5, Y0 + 50)], crs=CRS)
    cr2 = cr.assign(geometry=[Point(X0, Y0)])
    link2 = links_from_crossings(cr2, ahead).iloc[0]
    b_end = Point(link2.geometry.coords[0])
    assert b_end.distance(ahead.geometry.iloc[1]) < 1e-6 and link2.ends_on_kerb == 1


def test_diagonal_link_and_graph(tmp_path):
    cr = gpd.GeoDataFrame(
        {"crossing_id": [1, 2], "block_a": [1, 1], "block_b": [2, -1], "crossing_bearing_deg": [30.0, 0.0]},
        geometry=[Point(X0, Y0), Point(X0 + 50, Y0)],
        crs=CRS,
    )
    links = links_from_crossings(cr, _blocks())
    assert len(links) == 1  # the second has only one block
    # a 30-degree diagonal across a 10 m street is 10 / cos(30) long
    assert links.length_m.iloc[0] == pytest.approx(10.0 / np.cos(np.radians(30)), rel=0.02)
    (x0, y0), (x1, y1) = links.geometry.iloc[0].coords[0], links.geometry.iloc[0].coords[-1]
    assert np.degrees(np.arctan2(x1 - x0, y1 - y0)) % 360 == pytest.approx(30.0, abs=1.0)  # along the bearing
    G = pedestrian_graph(_blocks(), links)
    assert G.number_of_nodes() == 2 and G.number_of_edges() == 1
    p = write_graphml(G, tmp_path / "ped.graphml")
    H = nx.read_graphml(p)
    assert H.number_of_edges() == 1
    e = next(iter(H.edges(data=True)))[2]
    assert float(e["crossing_bearing_deg"]) == pytest.approx(30.0)
    assert e["crossing_id"] == 1 and isinstance(e["crossing_id"], int)   # joins the layers' INTEGER ids
    # the walking direction survives the undirected graph: from block_b to block_a
    assert (e["block_b"], e["block_a"]) == (2, 1) and e["ends_on_kerb"] == 2
    H = nx.read_graphml(p, node_type=int)
    assert sorted(H.nodes) == [1, 2]
    lon, lat = pyproj.Transformer.from_crs(CRS, 4326, always_xy=True).transform(H.nodes[1]["x"], H.nodes[1]["y"])
    assert (H.nodes[1]["lon"], H.nodes[1]["lat"]) == pytest.approx((lon, lat), abs=1e-9)
    assert 2.0 < lon < 3.0 and 48.0 < lat < 49.5


def test_chips_and_links_refuse_degrees_and_bad_sizes_and_reproject_crossings_aloud(caplog):
    """Distances in degrees made 72-degree chips and 10,000 km links without a word; a zero chip
    size divided by zero: each is now one error naming the problem."""
    from zebra_gis.errors import CRSError, InputTypeError, OptionError

    inter = gpd.GeoDataFrame({"intersection_id": [3]}, geometry=[Point(X0, Y0)], crs=CRS)
    with pytest.raises(CRSError, match="the intersections: WGS 84, in degrees; distances must be in ground metres"):
        intersection_chips(inter.to_crs(4326))
    with pytest.raises(CRSError, match="whose scale there is 1.52"):  # Web Mercator at Paris
        intersection_chips(inter.to_crs(3857))
    with pytest.raises(OptionError, match="size_m"):
        intersection_chips(inter, size_m=-1)
    roads = gpd.GeoDataFrame({"width_m": [8.0]}, geometry=[LineString([(X0, Y0), (X0 + 300, Y0)])], crs=CRS)
    for kw, name in (({"size_m": 0, "overlap_m": 0}, "size_m"), ({"size_m": -10, "overlap_m": -20}, "size_m"),
                     ({"overlap_m": -1}, "overlap_m"), ({"margin_m": -2}, "margin_m")):
        with pytest.raises(OptionError, match=name):
            corridor_chips(roads, **kw)
    with pytest.raises(CRSError, match="the roads: WGS 84"):
        corridor_chips(roads.to_crs(4326))
    with pytest.raises(InputTypeError, match="the roads must be a geopandas.GeoDataFrame"):
        corridor_chips(roads.drop(columns="geometry"))
    # a road without a width: 7 m, said once
    caplog.set_level("WARNING", logger="zebra_gis")
    no_width = corridor_chips(roads.assign(width_m=[np.nan]), size_m=64, overlap_m=16)
    assert len(no_width) == len(corridor_chips(roads.assign(width_m=[7.0]), size_m=64, overlap_m=16)) > 0
    assert "1 of 1 roads have no width_m; taken as 7 m wide for the corridor chips" in caplog.text
    # links: crossings in degrees are reprojected to the blocks' metres (with a warning), same link
    cr = gpd.GeoDataFrame({"crossing_id": [1], "block_a": [1], "block_b": [2], "crossing_bearing_deg": [0.0]},
                          geometry=[Point(X0 + 10, Y0 + 1)], crs=CRS)
    want = links_from_crossings(cr, _blocks())
    with pytest.warns(UserWarning, match="reprojecting the crossings"):
        got = links_from_crossings(cr.to_crs(4326), _blocks())
    assert got.length_m.iloc[0] == pytest.approx(want.length_m.iloc[0], abs=1e-6) == pytest.approx(10.0, abs=0.01)
    with pytest.raises(CRSError, match="the blocks: WGS 84, in degrees"):
        links_from_crossings(cr, _blocks().to_crs(4326))
    with pytest.raises(CRSError, match="the crossings has no CRS"):
        links_from_crossings(cr.set_crs(None, allow_override=True), _blocks())
    with pytest.raises(OptionError, match="max_len_m"):
        links_from_crossings(cr, _blocks(), max_len_m=0)
    with pytest.raises(CRSError, match="the blocks: WGS 84"):
        pedestrian_graph(_blocks().to_crs(4326), want)
    with pytest.warns(UserWarning, match="reprojecting the links"):
        G = pedestrian_graph(_blocks(), want.to_crs(4326))
    assert G.edges[2, 1, 1]["length_m"] == pytest.approx(10.0, abs=0.01)
    assert shapely.from_wkt(G.edges[2, 1, 1]["wkt"]).equals_exact(want.geometry.iloc[0], 1e-6)  # in the blocks' CRS


# --- cases found by mutation testing (thirty-third session): each fails on a plausible slip


def test_link_ends_on_the_near_kerb_of_a_shallow_block():
    """_ray_hit takes the first kerb the walk meets, not the far side of a block
    shallower than max_len_m."""
    from zebra_gis.links import links_from_crossings

    blocks = _mt_blocks(box(X0, Y0 + 5, X0 + 20, Y0 + 15), box(X0 - 100, Y0 - 80, X0 + 100, Y0 - 5))
    cr = gpd.GeoDataFrame({"crossing_id": [1], "block_a": [1], "block_b": [2], "crossing_bearing_deg": [0.0]},
                          geometry=[Point(X0 + 10, Y0 + 1)], crs=CRS)
    link = links_from_crossings(cr, blocks).iloc[0]
    coords = np.array(link.geometry.coords)
    assert coords[2][1] == pytest.approx(Y0 + 5, abs=1e-6) and coords[0][1] == pytest.approx(Y0 - 5, abs=1e-6)
    assert link.length_m == pytest.approx(10.0, abs=0.05)


def test_link_beside_a_corner_stays_straight_up_to_max_len():
    """The end abreast of a block's corner is kept for any distance up to max_len_m
    (15 m of 20 m here), the line staying straight along the bearing."""
    from zebra_gis.links import links_from_crossings

    blocks = _mt_blocks(box(X0 - 100, Y0 + 5, X0 + 100, Y0 + 80), box(X0 - 100, Y0 - 80, X0 + 8, Y0 - 14))
    cr = gpd.GeoDataFrame({"crossing_id": [1], "block_a": [1], "block_b": [2], "crossing_bearing_deg": [0.0]},
                          geometry=[Point(X0 + 10, Y0 + 1)], crs=CRS)
    link = links_from_crossings(cr, blocks, max_len_m=20.0).iloc[0]
    seg = np.diff(np.array(link.geometry.coords), axis=0)
    heading = np.degrees(np.arctan2(seg[:, 0], seg[:, 1]))
    assert heading[0] == pytest.approx(heading[1], abs=1e-6)
    assert link.ends_on_kerb == 1 and link.length_m == pytest.approx(19.0, abs=0.05)


# --- cases found by mutation testing, second round (thirty-third session)


def test_a_link_without_a_bearing_inside_one_block_reaches_its_far_kerb():
    """A crossing with no bearing (NaN) whose two sides are the same block (a street into a U-shaped
    block): one end is the nearest kerb, the other the kerb straight across, away from it; the link
    is not folded back onto the near kerb."""
    u = box(X0 - 50, Y0 - 50, X0 + 50, Y0 + 50).difference(box(X0 - 6, Y0 - 10, X0 + 6, Y0 + 60))
    cr = gpd.GeoDataFrame({"crossing_id": [1], "block_a": [1], "block_b": [1], "crossing_bearing_deg": [np.nan]},
                          geometry=[Point(X0 - 2, Y0 + 20)], crs=CRS)
    link = links_from_crossings(cr, _mt_blocks(u)).iloc[0]
    xs = sorted(x for x, _ in link.geometry.coords)
    assert xs[0] == pytest.approx(X0 - 6) and xs[-1] == pytest.approx(X0 + 6)
    assert link.length_m == pytest.approx(12.0)


def test_a_link_into_one_block_whose_far_side_is_a_corner_is_not_folded_back():
    """One block on both kerbs (verify's both_sides: it wraps round the dead end of the street) and,
    across the street, only a corner of it beside the walking line: the end ahead lies on the line
    abreast of that corner, not on the kerb behind (Monaco, crossing 8 of a render: kerb -> centre ->
    the same kerb point, 0.01 m apart, 5.9 m 'kerb to kerb')."""
    # a street along y = Y0 (kerbs at +-3 m) ending 60 m west; the block wraps round its end and,
    # south of it, reaches to 2 m west of the crossing (another road takes the rest)
    block = (box(X0 - 80, Y0 - 30, X0 + 50, Y0 + 50)
             .difference(box(X0 - 60, Y0 - 3, X0 + 60, Y0 + 3))
             .difference(box(X0 - 2, Y0 - 40, X0 + 60, Y0 - 3)))
    assert block.geom_type == "Polygon"
    cr = gpd.GeoDataFrame({"crossing_id": [8], "block_a": [1], "block_b": [1], "crossing_bearing_deg": [180.0]},
                          geometry=[Point(X0, Y0)], crs=CRS)
    link = links_from_crossings(cr, _mt_blocks(block)).iloc[0]
    (xb, yb), _centre, (xa, ya) = link.geometry.coords
    assert yb == pytest.approx(Y0 + 3, abs=0.01)  # behind: the north kerb
    assert ya == pytest.approx(Y0 - 3, abs=0.05)  # ahead: abreast of the corner 2 m west, 3 m south
    assert abs(xa - X0) < 0.1 and abs(xb - X0) < 0.1
    assert link.length_m == pytest.approx(6.0, abs=0.05) and link.ends_on_kerb == 1


# --- cases found by mutation testing (round 3) ---


def test_write_graphml_refuses_an_existing_file_and_creates_its_folder(tmp_path):
    """write_graphml keeps an existing file unless overwrite=True, and makes a missing folder."""
    from zebra_gis.errors import OutputExistsError

    G = nx.Graph()
    G.add_edge(1, 2, length_m=10.0)
    p = write_graphml(G, tmp_path / "new" / "sub" / "ped.graphml")
    assert p == tmp_path / "new" / "sub" / "ped.graphml" and nx.read_graphml(p).number_of_edges() == 1
    G.add_edge(2, 3, length_m=5.0)
    with pytest.raises(OutputExistsError, match="exists; pass --overwrite"):
        write_graphml(G, p)
    assert nx.read_graphml(p).number_of_edges() == 1  # left as it was
    write_graphml(G, p, overwrite=True)
    assert nx.read_graphml(p).number_of_edges() == 2
    assert [f.name for f in p.parent.iterdir()] == ["ped.graphml"]  # no temporary left


def test_links_and_graph_edges_name_the_street_crossed(tmp_path):
    """A route's instruction ("cross Rue du Temple") needs the street of each crossing link: the
    links and the GraphML edges carry the crossings' ``road_edge_id`` (the demo's 100 links had
    only crossing_id, blocks, bearing and length: the street was a join through the crossings away,
    and the GraphML had no way to it)."""
    cr = gpd.GeoDataFrame(
        {"crossing_id": [1, 2], "block_a": [1, 1], "block_b": [2, 2], "crossing_bearing_deg": [0.0, 0.0],
         "road_edge_id": [7, 12]},
        geometry=[Point(X0 + 10, Y0 + 1), Point(X0 + 40, Y0 + 1)],
        crs=CRS,
    )
    links = links_from_crossings(cr, _blocks())
    assert links.road_edge_id.tolist() == [7, 12] and links.road_edge_id.dtype == np.int64
    # crossings without the column: -1 ("none"), as in the crossings layer
    assert links_from_crossings(cr.drop(columns="road_edge_id"), _blocks()).road_edge_id.tolist() == [-1, -1]
    assert "road_edge_id" in links_from_crossings(cr.iloc[:0], _blocks()).columns
    p = write_graphml(pedestrian_graph(_blocks(), links), tmp_path / "ped.graphml")
    H = nx.read_graphml(p, node_type=int)
    assert sorted(int(d["road_edge_id"]) for _, _, d in H.edges(data=True)) == [7, 12]


def test_the_graph_refuses_links_to_blocks_it_is_not_given():
    """Links naming a block the blocks lack made a node without x, y, lon, lat, silently (24 of the
    44 nodes with the demo's blocks 0-19 and its 100 links): a router placing nodes by them failed
    far from the cause. Now the error names the blocks and the fix."""
    from zebra_gis.errors import OptionError

    cr = gpd.GeoDataFrame({"crossing_id": [1], "block_a": [1], "block_b": [2], "crossing_bearing_deg": [0.0]},
                          geometry=[Point(X0 + 10, Y0 + 1)], crs=CRS)
    links = links_from_crossings(cr, _blocks())
    with pytest.raises(OptionError, match=r"the links name 1 block\(s\) that the blocks do not have \(block_id 2\)"):
        pedestrian_graph(_blocks()[_blocks().block_id == 1], links)
    G = pedestrian_graph(_blocks(), links)
    assert all({"x", "y", "lon", "lat"} <= set(d) for _, d in G.nodes(data=True))
    assert pedestrian_graph(_blocks(), links.iloc[:0]).number_of_edges() == 0


def test_graph_nodes_say_which_blocks_the_data_edge_cuts(tmp_path):
    """A router must not take the kerb of a block cut by the edge of the data for a street: the
    nodes carry the blocks' ``at_data_edge`` (the demo's GraphML nodes had x, y, lon, lat and
    area_m2 only, though its blocks layer marks the partial ones)."""
    blocks = _blocks().assign(at_data_edge=[True, False])
    cr = gpd.GeoDataFrame({"crossing_id": [1], "block_a": [1], "block_b": [2], "crossing_bearing_deg": [0.0]},
                          geometry=[Point(X0 + 10, Y0 + 1)], crs=CRS)
    G = pedestrian_graph(blocks, links_from_crossings(cr, blocks))
    assert (G.nodes[1]["at_data_edge"], G.nodes[2]["at_data_edge"]) == (True, False)
    H = nx.read_graphml(write_graphml(G, tmp_path / "ped.graphml"), node_type=int)
    assert H.nodes[1]["at_data_edge"] is True and H.nodes[2]["at_data_edge"] is False
    assert pedestrian_graph(_blocks(), links_from_crossings(cr, _blocks())).nodes[1]["at_data_edge"] is False


def test_links_say_when_the_crossings_name_blocks_not_given(caplog):
    """A crossing naming a block the blocks lack lost its link without a word (the demo's crossings
    with its blocks 0-19 only: 34 links of 100, 66 dropped silently); now a warning names them."""
    cr = gpd.GeoDataFrame({"crossing_id": [1, 2], "block_a": [1, 1], "block_b": [2, 9],
                           "crossing_bearing_deg": [0.0, 0.0]},
                          geometry=[Point(X0 + 10, Y0 + 1), Point(X0 + 40, Y0 + 1)], crs=CRS)
    with caplog.at_level("WARNING", logger="zebra_gis.links"):
        links = links_from_crossings(cr, _blocks())
    assert links.crossing_id.tolist() == [1]
    assert "the crossings name 1 block(s) that the blocks do not have (block_id 9): no link" in caplog.text
    caplog.clear()
    with caplog.at_level("WARNING", logger="zebra_gis.links"):
        assert len(links_from_crossings(cr.iloc[:1], _blocks())) == 1
    assert caplog.text == ""


def test_links_of_crossings_appended_from_a_run_without_the_way_columns_say_none(tmp_path):
    """A crossings layer appended from an earlier run's (no ``osm_way_id``: NaN there once
    concatenated) gave links_from_crossings a raw ``ValueError: cannot convert float NaN to integer``
    (this session's demo crossings 3 after 3 of the thirty-eighth's); links appended likewise (no
    ``road_edge_id``) did the same in pedestrian_graph. A missing id is -1, as without the column."""
    import pandas as pd

    cr = gpd.GeoDataFrame(
        {"crossing_id": [1, 2], "block_a": [1, 1], "block_b": [2, 2], "crossing_bearing_deg": [0.0, 0.0],
         "road_edge_id": [7, 12], "osm_way_id": [np.nan, 4574306.0], "road_name": [np.nan, "Rue au Maire"]},
        geometry=[Point(X0 + 10, Y0 + 1), Point(X0 + 40, Y0 + 1)],
        crs=CRS,
    )
    links = links_from_crossings(cr, _blocks())
    assert links.osm_way_id.tolist() == [-1, 4574306] and links.road_name.tolist() == ["", "Rue au Maire"]
    older = links.drop(columns=["road_edge_id", "osm_way_id", "road_name"])
    both = pd.concat([older.iloc[:1], links.iloc[1:]], ignore_index=True)
    assert both.road_edge_id.isna().tolist() == [True, False]
    G = pedestrian_graph(_blocks(), both)
    edges = sorted((d["crossing_id"], d["road_edge_id"], d["osm_way_id"], d["road_name"]) for _, _, d in G.edges(data=True))
    assert edges == [(1, -1, -1, ""), (2, 12, 4574306, "Rue au Maire")]
    H = nx.read_graphml(write_graphml(G, tmp_path / "ped.graphml"), node_type=int)
    assert sorted(int(d["osm_way_id"]) for _, _, d in H.edges(data=True)) == [-1, 4574306]


def test_links_say_which_end_is_on_a_kerb(tmp_path):
    """A robot stops at a link's ends: ``ends_on_kerb`` 1 did not say which end lies beside a
    block's corner, possibly in a cross street (the demo's crossing 8: its end at block_a lies
    2.98 m from that block, 0.03 m from another street's centre line). Per-end flags, in the
    layer and on the GraphML edges; links of an earlier run (no flags) read as both False."""
    # walking due north from block 2 (its corner 2 m west of the line) to block 1 (its kerb crossed)
    blocks, cr = _beside_a_corner()
    link = links_from_crossings(cr, blocks).iloc[0]
    (xb, yb), _centre, (xa, ya) = link.geometry.coords
    assert Point(xa, ya).distance(blocks.geometry.iloc[0].boundary) < 1e-6  # block_a's end: on its kerb
    assert Point(xb, yb).distance(blocks.geometry.iloc[1]) == pytest.approx(2.0, abs=0.1)  # beside the corner (true north 0.5 deg off the grid's)
    assert (link.ends_on_kerb, link.end_a_on_kerb, link.end_b_on_kerb) == (1, True, False)
    # turned round (walking due south is 180, the link from block 1 to block 2 reversed): the flags follow
    flipped = links_from_crossings(cr.assign(block_a=[2], block_b=[1], crossing_bearing_deg=[180.0]), blocks).iloc[0]
    assert (flipped.end_a_on_kerb, flipped.end_b_on_kerb) == (False, True)
    both = links_from_crossings(cr, _blocks()).iloc[0]
    assert (both.ends_on_kerb, both.end_a_on_kerb, both.end_b_on_kerb) == (2, True, True)
    links = links_from_crossings(cr, blocks)
    assert links.end_a_on_kerb.dtype == bool and links.end_b_on_kerb.dtype == bool
    empty = links_from_crossings(cr.assign(block_b=[-1]), blocks)
    assert list(empty.columns) == list(links.columns) and empty.end_a_on_kerb.dtype == bool
    H = nx.read_graphml(write_graphml(pedestrian_graph(blocks, links), tmp_path / "ped.graphml"), node_type=int)
    e = next(iter(H.edges(data=True)))[2]
    assert (e["end_a_on_kerb"], e["end_b_on_kerb"]) == (True, False) and isinstance(e["end_a_on_kerb"], bool)
    old = pedestrian_graph(blocks, links.drop(columns=["end_a_on_kerb", "end_b_on_kerb"]))
    assert [(d["end_a_on_kerb"], d["end_b_on_kerb"]) for *_, d in old.edges(data=True)] == [(False, False)]
    old2 = pedestrian_graph(_blocks(), links_from_crossings(cr, _blocks()).drop(columns=["end_a_on_kerb", "end_b_on_kerb"]))
    assert [(d["end_a_on_kerb"], d["end_b_on_kerb"]) for *_, d in old2.edges(data=True)] == [(True, True)]


def test_a_missing_at_data_edge_is_unknown_not_partial(caplog):
    """``bool(NaN)`` is True: the demo's blocks with its last 20 appended from a run without
    ``at_data_edge`` (NaN there once concatenated) gave 24 of 45 graph nodes marked partial instead
    of 4, and a router distrusted 20 whole blocks' kerbs. A missing value is read as False, as
    without the column, with a warning counting the blocks."""
    import pandas as pd

    known = _blocks().assign(at_data_edge=[True, False])
    older = _blocks().iloc[1:].drop(columns="at_data_edge", errors="ignore").assign(block_id=3)
    blocks = gpd.GeoDataFrame(pd.concat([known, older], ignore_index=True), geometry="geometry", crs=CRS)
    assert blocks.at_data_edge.isna().tolist() == [False, False, True]
    cr = gpd.GeoDataFrame({"crossing_id": [1], "block_a": [1], "block_b": [2], "crossing_bearing_deg": [0.0]},
                          geometry=[Point(X0 + 10, Y0 + 1)], crs=CRS)
    with caplog.at_level("WARNING", logger="zebra_gis.links"):
        G = pedestrian_graph(blocks, links_from_crossings(cr, blocks))
    assert [G.nodes[i]["at_data_edge"] for i in (1, 2, 3)] == [True, False, False]
    assert "1 of 3 block(s) have no at_data_edge (NaN" in caplog.text and "read as False" in caplog.text
    caplog.clear()
    with caplog.at_level("WARNING", logger="zebra_gis.links"):
        # 0 / 1 floats (a layer read back as numbers) are read as they are, without a warning
        G = pedestrian_graph(known.assign(at_data_edge=[1.0, 0.0]), links_from_crossings(cr, known))
    assert [G.nodes[i]["at_data_edge"] for i in (1, 2)] == [True, False] and caplog.text == ""


def test_a_crossing_with_a_missing_block_gives_no_link_and_a_warning(caplog):
    """Crossings appended from a run without ``block_a`` / ``block_b`` (NaN there once
    concatenated; the demo's first 30 of 102) made links_from_crossings fail with a raw
    ``ValueError: cannot convert float NaN to integer``. Such a crossing gets no link, like one
    with ``-1`` ("no block"), and a warning counts them; the others keep theirs (72 on the demo)."""
    import pandas as pd

    cr = gpd.GeoDataFrame({"crossing_id": [1, 2, 3], "block_a": [1, 1, -1], "block_b": [2, 2, 2],
                           "crossing_bearing_deg": [0.0, 0.0, 0.0]},
                          geometry=[Point(X0 + 10, Y0 + 1), Point(X0 + 40, Y0 + 1), Point(X0 + 70, Y0 + 1)],
                          crs=CRS)
    older = cr.iloc[:1].drop(columns=["block_a", "block_b"]).assign(crossing_id=0)
    both = gpd.GeoDataFrame(pd.concat([older, cr], ignore_index=True), geometry="geometry", crs=CRS)
    assert both.block_a.isna().tolist() == [True, False, False, False]
    with caplog.at_level("WARNING", logger="zebra_gis.links"):
        links = links_from_crossings(both, _blocks())
    assert links.crossing_id.tolist() == [1, 2] and links.block_a.dtype == np.int64
    assert "1 of 4 crossing(s) have no block_a / block_b (NaN" in caplog.text and "no link for them" in caplog.text
    caplog.clear()
    with caplog.at_level("WARNING", logger="zebra_gis.links"):
        # crossings never verified (no such columns): no links, and a warning saying why
        assert len(links_from_crossings(cr.drop(columns=["block_a", "block_b"]), _blocks())) == 0
    assert "3 of 3 crossing(s) have no block_a / block_b" in caplog.text
    caplog.clear()
    with caplog.at_level("WARNING", logger="zebra_gis.links"):
        # -1 is the verification's own "no block": no link, as before, and nothing to warn of
        assert links_from_crossings(cr, _blocks()).crossing_id.tolist() == [1, 2]
    assert caplog.text == ""


def _ways_roads(lines: dict, ways: dict[int, tuple[int, str]] | None = None) -> gpd.GeoDataFrame:
    """A roads layer of ``lines`` (edge_id: coordinates), each edge one OSM way: ``ways`` (edge_id:
    (way id, name)), by default way 1000 + its id named "road <id>"."""
    import json

    ways = ways or {e: (1000 + e, f"road {e}") for e in lines}
    return gpd.GeoDataFrame(
        {"edge_id": list(lines), "name": [ways[e][1] for e in lines],
         "osm_way_ids": [json.dumps([ways[e][0]]) for e in lines],
         "osm_way_pieces": [json.dumps([[ways[e][0], 0, len(c) - 1, ways[e][1]]]) for e, c in lines.items()]},
        geometry=[LineString(c) for c in lines.values()], crs=CRS,
    )


def _dual_carriageway():
    """Blocks 1 (north) and 2 (south) 24 m apart across a dual carriageway: edge 20 (way 1002) at
    y = -6 and the other carriageway at y = +6, split at x = 30 into edges 22 (west, way 1001) and
    21 (east, way 1001); a cross street, edge 30, runs north-south at x = 60, clear of the links."""

    blocks = gpd.GeoDataFrame(
        {"block_id": [1, 2], "area_m2": [1.0, 1.0]},
        geometry=[box(X0 - 100, Y0 + 12, X0 + 50, Y0 + 80), box(X0 - 100, Y0 - 80, X0 + 50, Y0 - 12)],
        crs=CRS,
    )
    name = "Boulevard Albert 1er"
    lines = {20: ((X0 - 100, Y0 - 6), (X0 + 100, Y0 - 6)), 22: ((X0 - 100, Y0 + 6), (X0 + 30, Y0 + 6)),
             21: ((X0 + 30, Y0 + 6), (X0 + 100, Y0 + 6)), 30: ((X0 + 60, Y0 - 80), (X0 + 60, Y0 + 80))}
    ways = {20: (1002, name), 21: (1001, name), 22: (1001, name), 30: (1003, "Rue Grimaldi")}
    roads = _ways_roads(lines, ways)
    # crossing 1 on edge 20 walking north (block 2 -> block 1); crossing 2 on edge 22 walking south,
    # over the node where edges 22 and 21 meet (x = 30): one road line, not two
    cr = gpd.GeoDataFrame(
        {"crossing_id": [1, 2], "block_a": [1, 2], "block_b": [2, 1], "crossing_bearing_deg": [0.0, 180.0],
         "road_edge_id": [20, 22], "osm_way_id": [1002, 1001], "road_name": [name, name]},
        geometry=[Point(X0 + 10, Y0 - 5.5), Point(X0 + 30, Y0 + 5.8)], crs=CRS,
    )
    return blocks, roads, cr


def test_links_list_every_road_line_they_cross_in_walking_order(tmp_path):
    """Each link named one road; on a Monaco render 5 of 19 links crossed 2-3 road lines (one
    28.1 m over a 6 m carriageway): a route's "cross X" or a robot's map missed the other
    carriageway. With the roads, each link lists every road line it meets, from block_b to block_a,
    in the layer and on the GraphML edges; the single-road fields stay the crossing's own."""
    import json

    blocks, roads, cr = _dual_carriageway()
    links = links_from_crossings(cr, blocks, roads=roads).set_index("crossing_id")
    assert links.length_m.tolist() == pytest.approx([24.0, 24.0], abs=0.01)
    # north from block 2: edge 20 (y = -6) first, then the other carriageway (y = +6)
    assert links.loc[1, "road_edge_ids"] == [20, 22] and links.loc[1, "osm_way_ids"] == [1002, 1001]
    assert links.loc[1, "road_names"] == ["Boulevard Albert 1er"] * 2
    # south from block 1 over the node of edges 22 and 21: the crossing's own edge, once; then edge 20
    assert links.loc[2, "road_edge_ids"] == [22, 20] and links.loc[2, "osm_way_ids"] == [1001, 1002]
    assert links.n_roads_crossed.tolist() == [2, 2] and links.n_roads_crossed.dtype == np.int64
    # the single-road fields unchanged: the crossing's own
    assert links.road_edge_id.tolist() == [20, 22] and links.osm_way_id.tolist() == [1002, 1001]
    # without the roads: the crossing's own road only, not counted
    plain = links_from_crossings(cr, blocks).set_index("crossing_id")
    assert plain.loc[1, "road_edge_ids"] == [20] and plain.n_roads_crossed.tolist() == [-1, -1]
    empty = links_from_crossings(cr.iloc[:0], blocks, roads=roads)
    assert list(empty.columns) == list(links.reset_index().columns) and empty.n_roads_crossed.dtype == np.int64
    # roads in degrees are reprojected, aloud; roads without edge_id are refused
    with pytest.warns(UserWarning, match="reprojecting the roads"):
        again = links_from_crossings(cr, blocks, roads=roads.to_crs(4326))
    assert again.road_edge_ids.tolist() == [[20, 22], [22, 20]]
    from zebra_gis.errors import OptionError
    with pytest.raises(OptionError, match="the roads have no edge_id column"):
        links_from_crossings(cr, blocks, roads=roads.drop(columns="edge_id"))
    # GraphML: JSON text, as in the GeoPackage
    H = nx.read_graphml(write_graphml(pedestrian_graph(blocks, links.reset_index()), tmp_path / "ped.graphml"),
                        node_type=int)
    e = {int(d["crossing_id"]): d for *_, d in H.edges(data=True)}
    assert json.loads(e[1]["road_edge_ids"]) == [20, 22] and json.loads(e[2]["osm_way_ids"]) == [1001, 1002]
    assert json.loads(e[1]["road_names"]) == ["Boulevard Albert 1er"] * 2
    assert (e[1]["n_roads_crossed"], e[2]["n_roads_crossed"]) == (2, 2)
    # links read back from a GeoPackage (JSON text) give the same edges; an earlier run's (no
    # lists) give the crossing's own road, not counted
    as_text = links.reset_index().assign(road_edge_ids=lambda d: d.road_edge_ids.map(json.dumps))
    G = pedestrian_graph(blocks, as_text)
    assert sorted(d["road_edge_ids"] for *_, d in G.edges(data=True)) == ["[20, 22]", "[22, 20]"]
    old = pedestrian_graph(blocks, links.reset_index().drop(columns=["road_edge_ids", "osm_way_ids", "road_names",
                                                                      "n_roads_crossed"]))
    assert sorted((d["road_edge_ids"], d["n_roads_crossed"]) for *_, d in old.edges(data=True)) == [
        ("[20]", -1), ("[22]", -1)]


def _with_far_roads(roads: gpd.GeoDataFrame, copies: int) -> gpd.GeoDataFrame:
    """``roads`` and ``copies`` copies of them 10 km east and beyond, with other edge ids: a city's
    road layer around the same links."""
    n = len(roads)
    j = np.repeat(np.arange(copies + 1), n)  # 0: the roads themselves
    far = roads.iloc[np.tile(np.arange(n), copies + 1)].reset_index(drop=True)
    shift = np.where(j > 0, 10_000.0 + 30.0 * j, 0.0)
    geoms = shapely.transform(far.geometry.to_numpy(), lambda xy: xy + np.repeat(
        np.column_stack([shift, np.zeros_like(shift)]), [len(g.coords) for g in far.geometry], axis=0))
    return far.assign(edge_id=far.edge_id + 1000 * j).set_geometry(gpd.GeoSeries(geoms, crs=roads.crs))


def test_listing_the_roads_crossed_does_not_visit_every_road_for_each_link(monkeypatch):
    """Each link compared its crossing's edge_id with every road and ways_at indexed every road:
    O(links x roads), 614 Helsinki links with its road layer copied to 48,640 roads took 11.2 s of
    CPU against 1.3 s with its own 304 (0.6 s without roads). The lists are the same with the far
    roads, and the ways are asked of the road lines a link meets only (100 links, 4 -> 40,004 roads:
    CPU 5.3-6.2x -> 1.2-1.4x; benchmarks/links_roads.py prints the figures). The roads' columns
    are read once for all links (a link's own look-ups by iloc and ways_at took 3.1 of the 4.7 s
    of CPU of 947 Paris links)."""
    import zebra_gis.links as links_module
    import zebra_gis.roads as roads_module

    real_way_at = roads_module._WayTable.way_at
    real_init = roads_module._WayTable.__init__
    asked: list[int] = []
    tables: list[int] = []

    def counted(self, i, p):
        asked.append(int(i))
        return real_way_at(self, i, p)

    def built(self, roads):
        tables.append(len(roads))
        real_init(self, roads)

    monkeypatch.setattr(roads_module._WayTable, "way_at", counted)
    monkeypatch.setattr(roads_module._WayTable, "__init__", built)
    assert links_module._WayTable is roads_module._WayTable
    blocks, roads, cr = _dual_carriageway()
    many = gpd.GeoDataFrame(
        __import__("pandas").concat([cr.assign(crossing_id=cr.crossing_id + 10 * k) for k in range(50)],
                                    ignore_index=True), crs=cr.crs)
    city = _with_far_roads(roads, 10_000)
    assert len(city) == 40_004
    assert city.sindex.size == len(city)  # (built once, as the road model's)
    own = links_from_crossings(many, blocks, roads=roads)
    asked.clear()
    tables.clear()
    city_links = links_from_crossings(many, blocks, roads=city)
    assert len(own) == 100 and city_links.road_edge_ids.tolist() == own.road_edge_ids.tolist()
    assert city_links.osm_way_ids.tolist() == own.osm_way_ids.tolist() == [[1002, 1001], [1001, 1002]] * 50
    # the roads read once for the 100 links; the ways asked of the two carriageways met (rows of the
    # 4 own roads), not of the 40,004 roads
    assert tables == [40_004]
    assert 0 < len(asked) <= 200 and set(asked) <= {0, 1, 2, 3}, (len(asked), sorted(set(asked)))


def test_links_appended_from_a_run_without_ends_on_kerb_read_as_without_the_column():
    """pedestrian_graph read a link without ends_on_kerb as 2 (both ends on kerbs) but one whose
    value is missing, NaN in a links layer appended from such a run, raised ValueError: cannot
    convert float NaN to integer. It reads as without the column now; the other links keep theirs."""
    import pandas as pd

    blocks, roads, cr = _dual_carriageway()
    links = links_from_crossings(cr, blocks, roads=roads)
    old = links.iloc[:1].drop(columns=["ends_on_kerb", "end_a_on_kerb", "end_b_on_kerb", "road_edge_ids",
                                       "osm_way_ids", "road_names", "n_roads_crossed"])
    alone = [(d["ends_on_kerb"], d["end_a_on_kerb"]) for *_, d in pedestrian_graph(blocks, old).edges(data=True)]
    assert alone == [(2, True)]
    mixed = gpd.GeoDataFrame(pd.concat([old, links.iloc[1:]], ignore_index=True), crs=links.crs)
    assert np.isnan(mixed.ends_on_kerb.iloc[0])
    edges = sorted((d["crossing_id"], d["ends_on_kerb"], d["end_a_on_kerb"], d["end_b_on_kerb"], d["n_roads_crossed"])
                   for *_, d in pedestrian_graph(blocks, mixed).edges(data=True))
    assert edges == [(1, 2, True, True, -1), (2, 2, True, True, 2)]


def test_links_always_list_the_crossings_own_road_in_walking_order():
    """``road_edge_ids`` listed only the road lines the link meets, and missed the crossing's own road
    where it does not: 7 of 420 links of Helsinki's OSM crossing nodes (walking square to the road),
    all one-block links 0.02-6 m long: a point off the carriageway, whose link stays in its block,
    or a link passing 0.035 m beside a dead end's last vertex. The own road is now always listed,
    in walking order, where the line passes nearest to it; the single fields are unchanged."""

    blocks = gpd.GeoDataFrame(
        {"block_id": [1, 2], "area_m2": [1.0, 1.0]},
        geometry=[box(X0 - 100, Y0 + 12, X0 + 50, Y0 + 80), box(X0 - 100, Y0 - 80, X0 + 50, Y0 - 12)], crs=CRS,
    )
    # edge 40 a dead end stopping 0.03 m west of the walking line (x ~ X0), edge 41 across at y = +6
    lines = {40: ((X0 - 100, Y0), (X0 - 0.03, Y0)), 41: ((X0 - 100, Y0 + 6), (X0 + 100, Y0 + 6))}
    ways = {40: (1040, "Impasse"), 41: (1041, "Rue Longue")}
    roads = _ways_roads(lines, ways)
    # 1 and 2: on the dead end's carriageway, 1.3 m beyond its last vertex, walking north and south;
    # 3: a point 0.5 m into block 1 (6.5 m from edge 41), its link 0.5 m long within the block
    cr = gpd.GeoDataFrame(
        {"crossing_id": [1, 2, 3], "block_a": [1, 2, 1], "block_b": [2, 1, 1],
         "crossing_bearing_deg": [0.0, 180.0, 0.0], "road_edge_id": [40, 40, 41],
         "osm_way_id": [1040, 1040, 1041], "road_name": ["Impasse", "Impasse", "Rue Longue"]},
        geometry=[Point(X0, Y0 + 1.3), Point(X0, Y0 + 1.3), Point(X0 + 20, Y0 + 12.5)], crs=CRS,
    )
    links = links_from_crossings(cr, blocks, roads=roads).set_index("crossing_id")
    assert links.length_m.tolist() == pytest.approx([24.0, 24.0, 0.5], abs=0.01)
    assert links.geometry.distance(roads.geometry.iloc[0]).iloc[:2].min() > 0.01  # (the lines miss edge 40)
    # before: [41], [41], []
    assert links.road_edge_ids.tolist() == [[40, 41], [41, 40], [41]]
    assert links.osm_way_ids.tolist() == [[1040, 1041], [1041, 1040], [1041]]
    assert links.road_names.tolist() == [["Impasse", "Rue Longue"], ["Rue Longue", "Impasse"], ["Rue Longue"]]
    assert links.n_roads_crossed.tolist() == [2, 2, 1]
    assert links.road_edge_id.tolist() == [40, 40, 41] and links.osm_way_id.tolist() == [1040, 1040, 1041]
    # a crossing whose road_edge_id the roads lack (another run's layer) lists none of it, as before
    other = links_from_crossings(cr.assign(road_edge_id=[99, 99, 41]), blocks, roads=roads).set_index("crossing_id")
    assert other.road_edge_ids.tolist() == [[41], [41], [41]]
    # its own road line without geometry (NULL: the roads layer edited by hand) is not listed; it was
    # an AttributeError ('NoneType' object has no attribute 'coords') from shapely.shortest_line
    for gone in (None, LineString()):
        bare = roads.assign(geometry=[gone, roads.geometry.iloc[1]])
        lone = links_from_crossings(cr, blocks, roads=bare).set_index("crossing_id")
        assert lone.road_edge_ids.tolist() == [[41], [41], [41]]
        assert lone.osm_way_ids.tolist() == [[1041], [1041], [1041]]
        assert lone.n_roads_crossed.tolist() == [1, 1, 1]
    # a road line met without edge_id (NULL: the layer edited by hand) is listed as -1, with its way;
    # it was a raw ValueError 'cannot convert float NaN to integer' (cc022f7 too)
    unnamed = links_from_crossings(cr, blocks, roads=roads.assign(edge_id=[40.0, np.nan])).set_index("crossing_id")
    # (crossing 3's link meets no line, and its own edge 41 is no edge_id of the roads now: none)
    assert unnamed.road_edge_ids.tolist() == [[40, -1], [-1, 40], []]
    assert unnamed.osm_way_ids.tolist() == [[1040, 1041], [1041, 1040], []]
    assert unnamed.road_names.tolist() == [["Impasse", "Rue Longue"], ["Rue Longue", "Impasse"], []]
    # a crossing off every road (road_edge_id -1) whose link meets that line: its way and name, not the
    # crossing's -1 and '' (the -1 of the line was taken for the crossing's own road)
    off = cr.assign(road_edge_id=-1, osm_way_id=-1, road_name="")
    unnamed = links_from_crossings(off, blocks, roads=roads.assign(edge_id=[40.0, np.nan])).set_index("crossing_id")
    assert unnamed.road_edge_ids.tolist() == [[-1], [-1], []]
    assert unnamed.osm_way_ids.tolist() == [[1041], [1041], []]
    assert unnamed.road_names.tolist() == [["Rue Longue"], ["Rue Longue"], []]


def test_the_graph_leaves_out_links_and_blocks_edited_to_null(tmp_path, caplog):
    """A links or blocks layer edited by hand (a value cleared in QGIS: NULL, read back as NaN or
    None) gave raw tracebacks: ``ValueError: cannot convert float NaN to integer`` (block_a,
    block_b, crossing_id, block_id), ``AttributeError: 'NoneType' object has no attribute 'wkt'``
    (a link's geometry) or ``... 'representative_point'`` (a block's), and a links table without
    ``crossing_bearing_deg`` ``AttributeError: 'Pandas' object has no attribute ...``. Now the rows
    are left out with a warning counting them (a link without geometry keeps its edge), and a
    missing column is an OptionError naming it."""
    import logging

    from zebra_gis.errors import OptionError

    cr = gpd.GeoDataFrame({"crossing_id": [1, 2, 3], "block_a": [1, 1, 1], "block_b": [2, 2, 2],
                           "crossing_bearing_deg": [0.0, 0.0, 0.0]},
                          geometry=[Point(X0 + 10, Y0 + 1), Point(X0 + 40, Y0 + 1), Point(X0 + 25, Y0 + 1)], crs=CRS)
    links = links_from_crossings(cr, _blocks())
    assert len(links) == 3
    edited = links.astype({"block_a": float, "crossing_id": float})
    edited.loc[0, "block_a"] = np.nan        # a cleared block_a
    edited.loc[1, "crossing_id"] = np.nan    # a cleared crossing_id
    edited.loc[2, "geometry"] = None         # a cleared geometry
    with caplog.at_level(logging.WARNING, logger="zebra_gis.links"):
        G = pedestrian_graph(_blocks(), edited)
    assert G.number_of_edges() == 1 and G.number_of_nodes() == 2
    (_, _, d), = G.edges(data=True)
    assert (d["crossing_id"], d["wkt"]) == (3, "")
    assert "2 of 3 link(s) have no crossing_id, block_a or block_b" in caplog.text
    assert "crossing_id 1" in caplog.text
    # the GraphML of it is written and read back
    H = nx.read_graphml(write_graphml(G, tmp_path / "ped.graphml"), node_type=int)
    assert H.number_of_edges() == 1
    blocks = _blocks().astype({"block_id": float})
    blocks.loc[0, "block_id"] = np.nan
    caplog.clear()
    with caplog.at_level(logging.WARNING, logger="zebra_gis.links"):
        G = pedestrian_graph(blocks, links.iloc[:0])
    assert list(G.nodes) == [2] and "1 of 2 block(s) have no block_id or no geometry" in caplog.text
    blocks = _blocks()
    blocks.loc[1, "geometry"] = None
    assert list(pedestrian_graph(blocks, links.iloc[:0]).nodes) == [1]
    with pytest.raises(OptionError, match=r"the links have no column 'crossing_bearing_deg'"):
        pedestrian_graph(_blocks(), links.drop(columns="crossing_bearing_deg"))


def test_graphml_with_a_control_character_in_a_name_reads_back(tmp_path, caplog):
    """A road name with a control character (U+0001: a PBF's name, a layer edited by hand) was
    written into the GraphML as it was, and the file could not be read back (``ParseError: not
    well-formed (invalid token)``: the demo's graph with one link's road_name so edited). Now the
    character is U+FFFD, with a warning; the graph given is unchanged; not a graph is an
    InputTypeError."""
    import logging

    from zebra_gis.errors import InputTypeError

    cr = gpd.GeoDataFrame({"crossing_id": [1, 2], "block_a": [1, 1], "block_b": [2, 2],
                           "crossing_bearing_deg": [0.0, 0.0], "road_name": ["Rue\x01 du Temple", "Rue d'Ülm\t道"]},
                          geometry=[Point(X0 + 10, Y0 + 1), Point(X0 + 40, Y0 + 1)], crs=CRS)
    G = pedestrian_graph(_blocks(), links_from_crossings(cr, _blocks()))
    with caplog.at_level(logging.WARNING, logger="zebra_gis.export.graph"):
        p = write_graphml(G, tmp_path / "ped.graphml")
    H = nx.read_graphml(p, node_type=int)
    assert sorted(d["road_name"] for _, _, d in H.edges(data=True)) == ["Rue d'Ülm\t道", "Rue\ufffd du Temple"]
    assert "1 text attribute(s) of the graph hold characters XML cannot hold" in caplog.text
    assert G.edges[2, 1, 1]["road_name"] == "Rue\x01 du Temple"
    with pytest.raises(InputTypeError, match="must be a networkx graph, got dict"):
        write_graphml({"a": 1}, tmp_path / "x.graphml")


def test_road_lists_edited_into_no_list_are_read_as_the_own_road_with_a_warning(caplog):
    """A link's road_edge_ids edited by hand into text that is no JSON list ('[1,', '5') or lists of
    other lengths were read as an earlier run's links (their own road only, n_roads_crossed -1)
    without a word (the demo's links, one link's road_edge_ids set to '[1,'). Now a warning names
    the links; NULL (an earlier run's) stays silent."""
    import logging

    cr = gpd.GeoDataFrame({"crossing_id": [1, 2, 3, 4], "block_a": [1, 1, 1, 1], "block_b": [2, 2, 2, 2],
                           "crossing_bearing_deg": [0.0] * 4, "road_edge_id": [7, 7, 7, 7]},
                          geometry=[Point(X0 + x, Y0 + 1) for x in (10, 20, 30, 40)], crs=CRS)
    links = links_from_crossings(cr, _blocks())
    links["road_edge_ids"] = ["[1,", "5", "[7, 8]", None]   # bad JSON, no list, 2 edges for 1 way / name
    links["osm_way_ids"] = ["[70]", "[70]", "[70]", None]
    links["road_names"] = ['["A"]', '["A"]', '["A"]', None]
    links["n_roads_crossed"] = [1, 1, 2, -1]
    with caplog.at_level(logging.WARNING, logger="zebra_gis.links"):
        G = pedestrian_graph(_blocks(), links)
    got = {d["crossing_id"]: (d["road_edge_ids"], d["n_roads_crossed"]) for _, _, d in G.edges(data=True)}
    assert got == {1: ("[7]", -1), 2: ("[7]", -1), 3: ("[7]", -1), 4: ("[7]", -1)}
    assert "3 link(s) have road_edge_ids / osm_way_ids / road_names that are not JSON lists of one length" in caplog.text
    assert "crossing_id 1, 2, 3" in caplog.text
    caplog.clear()
    with caplog.at_level(logging.WARNING, logger="zebra_gis.links"):
        pedestrian_graph(_blocks(), links.iloc[3:])
    assert "not JSON lists" not in caplog.text




def test_a_link_passing_inside_a_road_corner_crosses_one_road_line_not_two():
    """A link walking NE passes 0.14 m inside the corner where edge 40 (from the west) turns north
    as edge 41: it meets both segments 0.28 m apart along it, one road line (within 0.5 m). The
    crossing on edge 40 lists its own edge; one without a road_edge_id lists the lowest, 40."""
    blocks = gpd.GeoDataFrame(
        {"block_id": [1, 2], "area_m2": [1.0, 1.0]},
        geometry=[box(X0 + 8, Y0 + 8, X0 + 40, Y0 + 40), box(X0 - 40, Y0 - 40, X0 - 8, Y0 - 8)], crs=CRS)
    roads = _ways_roads({40: [(X0 - 50, Y0), (X0, Y0)], 41: [(X0, Y0), (X0, Y0 + 50)]})
    p = Point(X0 - 0.1, Y0 + 0.1)
    cr = gpd.GeoDataFrame({"crossing_id": [1, 2], "block_a": [1, 1], "block_b": [2, 2],
                           "crossing_bearing_deg": [45.0, 45.0], "road_edge_id": [40, -1],
                           "osm_way_id": [1040, -1]},
                          geometry=[p, p], crs=CRS)
    links = links_from_crossings(cr, blocks, roads=roads).set_index("crossing_id")
    line = links.loc[1, "geometry"]
    a, b = line.intersection(roads.geometry.iloc[0]), line.intersection(roads.geometry.iloc[1])
    assert 0.2 < abs(line.project(a) - line.project(b)) < 0.4  # two points 0.28 m apart: one road line
    assert links.loc[1, "road_edge_ids"] == [40] and links.loc[1, "osm_way_ids"] == [1040]
    assert links.loc[2, "road_edge_ids"] == [40] and links.loc[2, "osm_way_ids"] == [1040]
    assert links.n_roads_crossed.tolist() == [1, 1]


def test_a_road_line_met_twice_is_listed_at_its_first_meeting_in_walking_order():
    """A U-shaped edge 50 crosses a northward link at y = -10 and y = +10, the crossing's own edge
    51 at y = 0: walking from block_b (south), 50 comes first (its first meeting), then 51."""
    blocks = gpd.GeoDataFrame(
        {"block_id": [1, 2], "area_m2": [1.0, 1.0]},
        geometry=[box(X0 - 20, Y0 + 15, X0 + 20, Y0 + 40), box(X0 - 20, Y0 - 40, X0 + 20, Y0 - 15)], crs=CRS)
    roads = _ways_roads({50: [(X0 - 30, Y0 - 10), (X0 + 10, Y0 - 10), (X0 + 10, Y0 + 10), (X0 - 30, Y0 + 10)],
                         51: [(X0 - 30, Y0), (X0 + 30, Y0)]})
    cr = gpd.GeoDataFrame({"crossing_id": [1], "block_a": [1], "block_b": [2], "crossing_bearing_deg": [0.0],
                           "road_edge_id": [51], "osm_way_id": [1051]}, geometry=[Point(X0, Y0)], crs=CRS)
    links = links_from_crossings(cr, blocks, roads=roads)
    assert links.road_edge_ids.tolist() == [[50, 51]] and links.osm_way_ids.tolist() == [[1050, 1051]]
    assert links.n_roads_crossed.tolist() == [2]


def test_a_link_without_a_bearing_ends_on_the_nearest_kerb_of_each_of_two_blocks():
    """No bearing: each end is its block's nearest kerb point. Block 2's kerb slopes (y = -5 at
    x = -20 to -9 at x = 20): its nearest point is (-0.69, -6.93), not (0, -7) straight across
    from block 1's nearest point (the far-kerb rule is for one block on both kerbs only)."""
    a = box(X0 - 20, Y0 + 5, X0 + 20, Y0 + 50)
    b = shapely.Polygon([(X0 - 20, Y0 - 5), (X0 + 20, Y0 - 9), (X0 + 20, Y0 - 50), (X0 - 20, Y0 - 50)])
    blocks = gpd.GeoDataFrame({"block_id": [1, 2], "area_m2": [1.0, 1.0]}, geometry=[a, b], crs=CRS)
    p = Point(X0, Y0)
    cr = gpd.GeoDataFrame({"crossing_id": [1], "block_a": [1], "block_b": [2],
                           "crossing_bearing_deg": [np.nan]}, geometry=[p], crs=CRS)
    line = links_from_crossings(cr, blocks).geometry.iloc[0]
    (bx, by), _, (ax, ay) = line.coords
    assert (ax - X0, ay - Y0) == pytest.approx((0.0, 5.0), abs=1e-6)
    assert (bx - X0, by - Y0) == pytest.approx((-0.693, -6.931), abs=1e-3)
    assert line.length == pytest.approx(5.0 + 6.966, abs=1e-3)


def test_chip_defaults_and_the_corridor_grid_in_metres():
    """Defaults: 72 m intersection chips; corridor chips of 64 m every 48 m (16 m overlap) over
    the carriageway buffered 2 m. An L of 6 m streets, 200 m east and 100 m north from (X0, Y0):
    the buffered corridor spans 210 x 110 m, so 5 x 2 grid cells centred on it (x0 + 4, 52 ... 196;
    y0 + 74, 26), of which the 5 of the southern row and the north-west one touch it."""
    inter = gpd.GeoDataFrame({"intersection_id": [1]}, geometry=[Point(X0, Y0)], crs=CRS)
    minx, miny, maxx, maxy = intersection_chips(inter).geometry.iloc[0].bounds
    assert (maxx - minx, maxy - miny) == pytest.approx((72.0, 72.0))
    roads = gpd.GeoDataFrame({"width_m": [6.0, 6.0]},
                             geometry=[LineString([(X0, Y0), (X0 + 200, Y0)]), LineString([(X0, Y0), (X0, Y0 + 100)])],
                             crs=CRS)
    ch = corridor_chips(roads)
    got = sorted(zip((ch["cx"] - X0).round(6), (ch["cy"] - Y0).round(6), strict=True))
    assert got == [(4.0, 26.0), (4.0, 74.0), (52.0, 26.0), (100.0, 26.0), (148.0, 26.0), (196.0, 26.0)]
    assert ch.size_m.tolist() == [64.0] * 6
    # without the 2 m margin the corridor is 206 m wide: 4 columns
    assert len(corridor_chips(roads, margin_m=0.0)) == 5


def test_a_half_link_beside_a_block_corner_is_no_longer_than_max_len_m():
    """Walking north with ``max_len_m=10``: block 1 is a sliver north-east whose nearest kerb point
    (1.72, 10.30) lies 10.3 m along the line, beyond the 10 m searched, and the line passes it.
    The end lies on the line abreast of its nearest point within the 10 m, 10.0 m from the
    crossing and off a kerb; it was not the kerb point beyond the search."""
    tri = shapely.Polygon([(X0 + 0.5, Y0 + 10.5), (X0 + 9.5, Y0 + 9), (X0 + 9.5, Y0 + 10.5)])
    blocks = gpd.GeoDataFrame({"block_id": [1, 2], "area_m2": [1.0, 1.0]},
                              geometry=[tri, box(X0 - 5, Y0 - 8, X0 + 5, Y0 - 3)], crs=CRS)
    cr = gpd.GeoDataFrame({"crossing_id": [1], "block_a": [1], "block_b": [2], "crossing_bearing_deg": [0.0]},
                          geometry=[Point(X0, Y0)], crs=CRS)
    link = links_from_crossings(cr, blocks, max_len_m=10.0).iloc[0]
    (bx, by), _, (ax, ay) = link.geometry.coords
    assert math.hypot(ax - X0, ay - Y0) == pytest.approx(10.0, abs=1e-3)
    assert abs(ax - X0) < 0.1 and not link.end_a_on_kerb and link.end_b_on_kerb
    assert link.length_m == pytest.approx(13.0, abs=1e-3)
