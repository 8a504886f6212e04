"""Tests of zebra_gis.blocks on real road models (OSM fixtures) and a generated grid."""

from __future__ import annotations

import math
from pathlib import Path

import geopandas as gpd
import numpy as np
import pytest
import shapely
from shapely.geometry import LineString
from test_roads import write_grid_osm

from zebra_gis import roads as R
from zebra_gis.blocks import blocks_from_roads
from zebra_gis.errors import CRSError

DATA = Path(__file__).parent / "data"
MONACO = DATA / "monaco_clip.osm.bz2"
HELSINKI = DATA / "helsinki_clip.osm.bz2"


@pytest.fixture(scope="module")
def models() -> list[R.RoadModel]:
    return [R.road_model_from_file(MONACO), R.road_model_from_file(HELSINKI)]


def test_blocks_do_not_overlap_carriageway(models) -> None:
    for m in models:
        blocks, roads = m.blocks, m.roads
        assert len(blocks) > 10
        cw = shapely.union_all(shapely.buffer(np.asarray(roads.geometry.values), roads["width_m"].to_numpy() / 2))
        overlap = shapely.area(shapely.intersection(np.asarray(blocks.geometry.values), cw))
        assert overlap.max() < 1e-6
        assert np.allclose(blocks["area_m2"], blocks.area)
        assert (blocks["area_m2"] >= 20).all()
        assert blocks.geom_type.eq("Polygon").all()
        assert blocks.crs == m.crs
        assert blocks["block_id"].tolist() == list(range(len(blocks)))
        # blocks are disjoint
        tree = shapely.STRtree(blocks.geometry.values)
        a, b = tree.query(blocks.geometry.values, predicate="overlaps")
        assert len(a) == 0


def test_min_area_and_touches(models) -> None:
    m = models[0]
    big = blocks_from_roads(m.roads, min_area_m2=2000)
    assert 0 < len(big) < len(m.blocks)
    assert (big["area_m2"] >= 2000).all()
    t = m.blocks["touches_main_road"]
    assert t.any() and not t.all()
    # independent check of touches_main_road
    main = m.roads[m.roads["highway"].isin(R.MAIN_ROAD_CLASSES)]
    for geom, flag in zip(m.blocks.geometry[:40], t[:40], strict=True):
        d = main.distance(geom) - main["width_m"] / 2
        assert flag == bool((d <= 1.0 + 1e-9).any())


def test_grid_blocks_exact(tmp_path: Path) -> None:
    p = tmp_path / "grid.osm"
    write_grid_osm(p, spacing_m=100.0, overhang_m=30.0, way_tags={("v", 0): {"highway": "primary"}})
    m = R.road_model_from_file(p, close_blocks_at_edge=False)
    b = m.blocks.sort_values("area_m2")
    assert len(b) == 4 and not b["at_data_edge"].any()
    # residential 6 m, primary 11 m: blocks are squares 100 m minus half widths on each side
    west = (100 - 11 / 2 - 6 / 2) * (100 - 6)
    east = (100 - 6) * (100 - 6)
    assert sorted(b["area_m2"]) == pytest.approx(sorted([west, west, east, east]), rel=2e-3)
    assert b["touches_main_road"].sum() == 2
    assert len(m.intersections) == 9 and (m.intersections["street_count"] == 4).all()
    coarse = blocks_from_roads(m.roads, include_all_ways=False)
    assert len(coarse) == 0  # a single main road encloses nothing
    # closed at the edge of the data, the 30 m overhangs add 4 x 2 side and 4 corner blocks
    closed = R.road_model_from_file(p).blocks
    assert len(closed) == 16 and int(closed["at_data_edge"].sum()) == 12
    inner = closed[~closed["at_data_edge"]]
    assert sorted(inner["area_m2"]) == pytest.approx(sorted([west, west, east, east]), rel=2e-3)
    corner = (30 - 11 / 2) * (30 - 6 / 2)  # overhang minus half the primary and half a residential road
    assert closed["area_m2"].min() == pytest.approx(corner, rel=5e-3)


def test_include_all_ways_false_makes_superblocks(models) -> None:
    m = models[0]
    fine = blocks_from_roads(m.roads)
    coarse = blocks_from_roads(m.roads, include_all_ways=False)
    assert len(coarse) < len(fine)
    assert coarse["area_m2"].max() >= fine["area_m2"].max()


def test_geographic_crs_rejected(models) -> None:
    with pytest.raises(CRSError):
        blocks_from_roads(models[0].roads.to_crs(4326))
    empty = blocks_from_roads(models[0].roads.iloc[:0])
    assert len(empty) == 0 and list(empty.columns[:3]) == ["block_id", "area_m2", "touches_main_road"]


def test_blocks_input_mistakes_are_named():
    """Roads without highway/width_m (a raw KeyError), an extent that is a GeoDataFrame (pandas'
    "truth value is ambiguous") or in degrees (0 blocks, silently): one-line errors."""
    import geopandas as gpd
    import shapely

    from zebra_gis.blocks import blocks_from_roads
    from zebra_gis.errors import CRSError, OptionError

    x0, y0 = 450_000.0, 5_411_000.0
    roads = gpd.GeoDataFrame({"highway": ["residential"] * 2, "width_m": [8.0, 8.0]},
                             geometry=[shapely.LineString([(x0, y0), (x0 + 100, y0)]),
                                       shapely.LineString([(x0, y0 + 50), (x0 + 100, y0 + 50)])],
                             crs="EPSG:32631")
    with pytest.raises(OptionError, match="no width_m column"):
        blocks_from_roads(roads.drop(columns="width_m"))
    with pytest.raises(OptionError, match="extent must be a shapely polygon .* got GeoDataFrame"):
        blocks_from_roads(roads, extent=gpd.GeoDataFrame(geometry=[shapely.box(x0, y0, x0 + 100, y0 + 50)],
                                                         crs=roads.crs))
    with pytest.raises(CRSError, match="not in degrees"):
        blocks_from_roads(roads, extent=shapely.box(2.0, 48.0, 2.1, 48.1))
    assert len(blocks_from_roads(roads, extent=shapely.box(x0, y0, x0 + 100, y0 + 50))) >= 1


def test_a_bbox_beyond_the_data_closes_the_blocks_at_the_data_edge() -> None:
    """The margin around a small extract (detect's --osm-margin) reaches beyond its data: the land
    between the outermost streets and that bbox holds no data and must not become one big block."""
    from zebra_gis import osm
    from zebra_gis.geo import bbox_buffered_m

    paris = Path(__file__).parent.parent / "sample_data" / "paris_sample.osm.bz2"
    whole = R.road_model_from_file(paris)
    around = R.road_model_from_file(paris, bbox=bbox_buffered_m(osm.read_osm(paris).bounds(), 300.0))
    assert len(whole.blocks) == len(around.blocks) == 45
    assert around.blocks.area.sum() == pytest.approx(whole.blocks.area.sum(), rel=1e-6)
    # the largest block: 27.8 ha; closed at the bbox, one of 133 ha held the empty land around the extract
    assert sorted(around.blocks.area) == pytest.approx(sorted(whole.blocks.area), rel=1e-6)
    # a bbox inside the data still closes the blocks at its own edge
    inner = R.road_model_from_file(paris, bbox=(2.359, 48.861, 2.362, 48.863))
    w, s, e, n = inner.blocks.to_crs(4326).total_bounds
    assert w == pytest.approx(2.359, abs=2e-5) and e == pytest.approx(2.362, abs=2e-5)
    assert s == pytest.approx(48.861, abs=2e-5) and n == pytest.approx(48.863, abs=2e-5)


def _ring(x0: float, y0: float, x1: float, y1: float) -> LineString:
    return LineString([(x0, y0), (x1, y0), (x1, y1), (x0, y1), (x0, y0)])


def test_block_ids_by_area_slivers_dead_end_caps_and_the_data_edge_in_metres() -> None:
    """A 100 x 60 m frame of 6 m streets split at x = 30, a dead end (6 m) into the west block and
    an 8 m ring of 4 m service road 100 m away: block 0 is the largest (64 x 54 = 3456 m2), block 1
    the west one (24 x 54 = 1296 m2 less the dead end's 6 x 27 m and its round end, 14.14 m2); the
    ring's 4 x 4 m face (16 m2) is a sliver under the default 20 m2. An extent 1 m beyond the frame
    street: no block lies within 0.5 m of its edge (the kerbs are 4 m from it), none is partial."""
    X0, Y0 = 450_000.0, 5_411_000.0
    lines = [_ring(X0, Y0, X0 + 100, Y0 + 60), LineString([(X0 + 30, Y0), (X0 + 30, Y0 + 60)]),
             LineString([(X0 + 15, Y0), (X0 + 15, Y0 + 30)]), _ring(X0 + 200, Y0, X0 + 208, Y0 + 8)]
    roads = gpd.GeoDataFrame({"highway": ["residential"] * 3 + ["service"], "width_m": [6.0, 6.0, 6.0, 4.0]},
                             geometry=lines, crs="EPSG:32631")
    west = 1296.0 - 6 * 27 - math.pi * 9 / 2
    b = blocks_from_roads(roads)
    assert b.block_id.tolist() == [0, 1]
    assert b.area_m2.tolist() == pytest.approx([3456.0, west], abs=0.2)  # (8 segments a quarter circle)
    assert b.geometry.iloc[0].centroid.x == pytest.approx(X0 + 65.0)
    assert blocks_from_roads(roads, min_area_m2=2.0).area_m2.tolist() == pytest.approx([3456.0, west, 16.0], abs=0.2)
    e = blocks_from_roads(roads, extent=shapely.box(X0 - 1, Y0 - 1, X0 + 101, Y0 + 61))
    assert e.area_m2.tolist() == pytest.approx([3456.0, west], abs=0.2)
    assert e.at_data_edge.tolist() == [False, False]
    # an extent 20 m out: the land between the frame street and its edge is a partial block, the largest
    wide = blocks_from_roads(roads, extent=shapely.box(X0 - 20, Y0 - 20, X0 + 120, Y0 + 80))
    assert wide.at_data_edge.tolist() == [True, False, False]
    # (the frame carriageway's 4 outer corners are round: 3 m radius)
    assert wide.area_m2.iloc[0] == pytest.approx(140 * 100 - 106 * 66 + 4 * (9 - math.pi * 9 / 4), abs=0.3)
