"""End-to-end pipeline on the shipped sample (real OSM clip + its synthetic orthophoto).

Real components throughout: osmnx road model from the OSM file, rasterio chips from the COG, the
shipped ONNX models in onnxruntime, GeoPackage read back with pyogrio and sqlite3.
"""

from __future__ import annotations

import re
import sqlite3
import subprocess
import sys
import xml.etree.ElementTree as ET
from pathlib import Path

import geopandas as gpd
import networkx as nx
import numpy as np
import pandas as pd
import pyogrio
import pytest
import rasterio
import shapely
from rasterio.warp import Resampling, calculate_default_transform, reproject

from zebra_gis.errors import EmptyAreaError, ImageryError, NoGeoreferenceError, OptionError
from zebra_gis.pipeline import CROSSING_COLUMNS, LAYER_ORDER, detect_crossings, write_result
from zebra_gis.verification_report import score_against_truth

ROOT = Path(__file__).resolve().parent.parent
SAMPLE = ROOT / "sample_data"
OSM = SAMPLE / "paris_sample.osm.bz2"
ORTHO = SAMPLE / "paris_sample_ortho.tif"
LABELS = SAMPLE / "paris_sample_labels.gpkg"
# a ~180 m x 150 m part of the sample with several intersections and crossings
BBOX = (2.3622, 48.8609, 2.3649, 48.8623)


#: the (done, total, message) progress calls of the module's run
PROGRESS: list[tuple[int, int, str]] = []


@pytest.fixture(scope="module")
def result():
    return detect_crossings(osm=OSM, imagery=ORTHO, mode="corridors", bbox=BBOX, crs=None,
                            progress=lambda d, t, m: PROGRESS.append((d, t, m)))


@pytest.fixture(scope="module")
def truth(result):
    t = pyogrio.read_dataframe(LABELS, layer="crossings").to_crs(result.crs)
    w, s, e, n = BBOX
    area = gpd.GeoSeries.from_xy([w, e], [s, n], crs=4326).to_crs(result.crs).total_bounds
    c = t.geometry.centroid
    inside = (c.x > area[0] + 8) & (c.x < area[2] - 8) & (c.y > area[1] + 8) & (c.y < area[3] - 8)
    return t[inside.to_numpy()]


def test_finds_the_sample_crossings(result, truth):
    assert len(truth) >= 5
    fp = result.layers["crossing_footprints"]
    s = score_against_truth(fp, truth, crs=result.crs)
    # only truth well inside the bbox counts; detections near its edge may match truth outside
    w, s_, e, n = BBOX
    area = gpd.GeoSeries.from_xy([w, e], [s_, n], crs=4326).to_crs(result.crs).total_bounds
    c = fp.geometry.centroid
    inner = fp[((c.x > area[0] + 8) & (c.x < area[2] - 8) & (c.y > area[1] + 8) & (c.y < area[3] - 8)).to_numpy()]
    s_inner = score_against_truth(inner, truth, crs=result.crs)
    assert s["recall"] >= 0.9, s
    assert s_inner["precision"] >= 0.9, s_inner
    assert s["center_err_median_m"] <= 0.5
    assert s["bearing_err_median_deg"] <= 2.0


def test_crossing_attributes(result):
    c = result.layers["crossings"]
    assert list(c.columns) == [*CROSSING_COLUMNS, "geometry"]
    assert c.crossing_id.is_unique
    ver = c[c.verified]
    assert len(ver) > 0
    assert ver.loc_valid.all() and ver.cls_valid.all() and (ver.status == "verified").all()
    assert set(c.status) <= {"verified", "rejected_location", "rejected_classifier", "rejected_both"}
    assert ((ver.crossing_bearing_deg >= 0) & (ver.crossing_bearing_deg < 180)).all()
    # stripes run along the traffic, perpendicular to the walking direction except on diagonal
    # crossings (skewed up to 35 degrees, as in the paper's Fig. 6)
    d = np.abs(((ver.crossing_bearing_deg - ver.stripe_bearing_deg) % 180) - 90)
    assert (d <= 36.0).all() and (d < 1.0).mean() >= 0.6
    # the band was measured on most (11 of 14; the others are 48-63 % visible); a skew is only
    # ever reported where it was
    assert c.band_measured.dtype == bool and ver.band_measured.mean() >= 0.7
    assert (d[~ver.band_measured] < 1e-3).all()
    # the stripes follow the road they lie on
    along = np.abs(((ver.stripe_bearing_deg - ver.road_bearing_deg) + 90) % 180 - 90)
    assert np.nanmedian(along) < 5.0
    # verified crossings lie on streets and link two blocks: distinct ones, or one block on both
    # kerbs (both_sides); each has its link
    assert (ver.block_a >= 0).all() and (ver.block_b >= 0).all()
    assert ((ver.block_a != ver.block_b) | (ver.loc_rule == "both_sides")).all()
    assert sorted(result.layers["crossing_links"].crossing_id) == sorted(ver.crossing_id)
    assert (ver.dist_to_road_m <= ver.road_width_m / 2 + 1.0).all()
    # where each road width comes from (the sample's streets have no width tags: class defaults)
    assert set(c.road_width_source) <= {"osm_width", "osm_width_lanes", "lanes", "default"}
    assert (ver.road_width_source == "default").mean() >= 0.5
    assert set(c.orientation_method) <= {"default", "road"}
    assert (c.orientation_method == "road").equals(~(c.orientation_confidence > 0))
    assert set(c.osm_status) <= {"mapped", "new"}
    # the sample's crossings come from OSM nodes: most verified ones are already mapped
    assert (ver.osm_status == "mapped").mean() >= 0.7
    assert ver.stripe_period_m.between(0.6, 1.6).mean() >= 0.8


def test_no_duplicates_across_overlapping_chips(result):
    c = result.layers["crossings"]
    xy = np.column_stack([c.geometry.x, c.geometry.y])
    if len(xy) > 1:
        d = np.hypot(*(xy[:, None, :] - xy[None, :, :]).transpose(2, 0, 1))
        np.fill_diagonal(d, np.inf)
        assert d.min() > 1.5
    assert (c.n_chips >= 1).all()
    assert (result.layers["chips"].status.isin(["processed", "partial", "no_imagery"])).all()
    # each kept crossing is credited to one chip (its best view); raw detections count every view
    chips = result.layers["chips"]
    assert chips.n_crossings.sum() == len(c) and (chips.n_crossings <= chips.n_detections).all()
    assert chips.n_detections.sum() >= c.n_chips.sum() > len(c)  # overlapping corridor chips


def test_only_the_merged_detections_are_oriented_and_as_in_their_chip(result):
    """Orientation runs after the merge (the duplicates' cost is saved) on the window each
    detection kept of its chip: the bearings are those measured in the chip itself."""
    from zebra_gis.imagery.geotiff import open_imagery
    from zebra_gis.orientation import image_angle_to_bearing, orient_in_chip

    c = result.layers["crossings"]
    chips = result.layers["chips"]
    stage = [(d, t) for d, t, m in PROGRESS if m == "orienting crossings"]
    assert stage[0] == (0, len(c)) and stage[-1] == (len(c), len(c))
    assert chips.n_detections.sum() >= len(c) + 3  # duplicates of the overlapping chips: not oriented
    assert c.crossing_bearing_deg.notna().all() and (c.orientation_method == "default").all()
    src = open_imagery(ORTHO)
    fps = result.layers["crossing_footprints"].set_index("crossing_id").geometry
    for row in c.head(4).itertuples():
        ch = chips.set_index("chip_id").loc[row.chip_id]
        chip = src.read_chip((ch.cx, ch.cy), size_m=ch.size_m, gsd=result.run_info["gsd_m"], crs=result.crs)
        col, r = chip.world_to_pixel(*np.asarray(fps[row.crossing_id].exterior.coords).T)
        poly = shapely.Polygon(np.column_stack([col, r]))
        ori = orient_in_chip(chip, poly)
        at = (poly.centroid.x, poly.centroid.y)
        assert image_angle_to_bearing(ori.crossing_angle_deg, chip.transform, chip.crs, at=at) == \
            pytest.approx(row.crossing_bearing_deg, abs=1e-6)
        assert ori.stripe_count == row.stripe_count
        assert ori.crossing_length_m == pytest.approx(row.crossing_length_m, abs=1e-6)


def test_geopackage_layers_fields_styles(result, tmp_path):
    out = write_result(result, tmp_path / "out.gpkg", graphml=tmp_path / "ped.graphml")
    layers = dict(pyogrio.list_layers(out))
    for name in (*LAYER_ORDER, "run_info"):
        assert name in layers
    cr = pyogrio.read_dataframe(out, layer="crossings")
    assert set(CROSSING_COLUMNS) <= set(cr.columns)
    assert len(cr) == len(result.layers["crossings"])
    assert cr.band_measured.tolist() == result.layers["crossings"].band_measured.tolist()
    links = pyogrio.read_dataframe(out, layer="crossing_links")
    assert {"crossing_id", "block_a", "block_b", "length_m"} <= set(links.columns)
    assert len(links) >= 1 and (links.length_m > 3).all()
    # each link names the street it crosses: its crossing's road_edge_id, an edge of the roads layer
    by_id = cr.set_index("crossing_id").road_edge_id
    assert links.road_edge_id.tolist() == by_id.loc[links.crossing_id].tolist()
    assert set(links.road_edge_id) <= set(pyogrio.read_dataframe(out, layer="roads").edge_id)
    # and every road line it crosses, in walking order (JSON text of the lists), its own among them
    import json

    crossed = links.road_edge_ids.map(json.loads)
    assert all(own in edges for own, edges in zip(links.road_edge_id, crossed, strict=True))
    assert (links.n_roads_crossed == crossed.map(len)).all() and links.road_names.map(json.loads).map(len).eq(crossed.map(len)).all()
    assert links.n_roads_crossed.tolist() == [1] * 14  # the sample's bbox: 14 links, each over one street
    with sqlite3.connect(out) as con:
        ver = con.execute("PRAGMA user_version").fetchone()[0]
        styled = {r[0] for r in con.execute("SELECT f_table_name FROM layer_styles")}
        info = dict(con.execute("SELECT key, value FROM run_info").fetchall())
        declared = dict(con.execute("SELECT table_name, geometry_type_name FROM gpkg_geometry_columns").fetchall())
    assert ver in (10200, 10300)
    assert {"crossings", "crossing_footprints", "roads", "blocks"} <= styled
    # the control of each crossing: its own OSM crossing's tag where it has one
    got = result.layers["crossings"]
    assert set(got.crossing_control) <= {"traffic_signals", "uncontrolled", "unknown"}
    own = got[got.osm_crossing.isin(["traffic_signals", "uncontrolled"])]
    assert len(own) >= 10 and (own.crossing_control == own.osm_crossing).all()
    assert (got.loc[got.osm_status == "new", "osm_crossing"] == "").all()
    # the sample's OSM crossings are all nodes: one POINT layer (GEOMETRY only where ways mix in)
    assert set(result.layers["osm_crossings"].geom_type) == {"Point"}
    assert declared == {"crossings": "POINT", "crossing_footprints": "POLYGON", "crossing_links": "LINESTRING",
                        "intersections": "POINT", "blocks": "POLYGON", "roads": "LINESTRING", "chips": "POLYGON",
                        "osm_crossings": "POINT"}
    assert info["mode"] == "corridors" and "zebra_gis" in info
    # the extent of the street data the location check knew (data_edge), W, S, E, N inside the clip
    import json

    w, s, e, n = json.loads(info["osm_data_extent"])
    assert json.loads(info["osm_data_extent"]) == result.run_info["osm_data_extent"] and w < e and s < n
    rules = set(result.layers["crossings"].loc_rule)
    assert rules <= {"", "two_blocks", "both_sides", "across_carriageways", "data_edge"}, rules
    # each layer says what it holds and whose data it is made from (the ODbL's attribution)
    from zebra_gis.export.gpkg import OSM_ATTRIBUTION

    with sqlite3.connect(out) as con:
        described = dict(con.execute("SELECT table_name, description FROM gpkg_contents").fetchall())
    for name in LAYER_ORDER:
        assert OSM_ATTRIBUTION in described[name], name
        assert (ORTHO.name in described[name]) == (name in ("crossings", "crossing_footprints", "crossing_links",
                                                             "chips")), name
    assert pyogrio.read_info(out, layer="blocks")["layer_metadata"]["DESCRIPTION"] == described["blocks"]
    assert str(ORTHO.parent) not in described["crossings"]  # the file's name, not where it lay
    assert info["osm_attribution"] == OSM_ATTRIBUTION
    G = nx.read_graphml(tmp_path / "ped.graphml")
    assert G.number_of_edges() == len(links)
    # an existing GraphML is refused before the GeoPackage is written: both outputs or neither
    from zebra_gis.errors import OutputExistsError

    with pytest.raises(OutputExistsError, match="ped.graphml"):
        write_result(result, tmp_path / "out2.gpkg", graphml=tmp_path / "ped.graphml")
    assert not (tmp_path / "out2.gpkg").exists()


def test_crossings_join_the_road_edge_they_lie_on(result, tmp_path):
    """``road_edge_id`` (crossings, footprints) is the roads layer's ``edge_id`` of the street each
    crossing lies on, also in the GeoPackage: crossing -> edge -> u, v, OSM way for a route planner."""
    c = result.layers["crossings"]
    roads = result.layers["roads"].set_index("edge_id")
    assert c.road_edge_id.dtype == np.int64
    ver = c[c.verified]
    assert len(ver) >= 5 and (ver.road_edge_id >= 0).all() and ver.road_edge_id.isin(roads.index).all()
    # the edge named is the road the distance was measured to (the nearest one)
    d = np.array([roads.geometry.loc[e].distance(p) for e, p in zip(ver.road_edge_id, ver.geometry, strict=True)])
    assert np.allclose(d, ver.dist_to_road_m, atol=0.01)
    assert (d <= ver.road_width_m / 2 + 1.0).all()
    # the stripes run along that edge (its end-to-end bearing)
    along = np.abs(((ver.stripe_bearing_deg.to_numpy() - roads.bearing_deg.loc[ver.road_edge_id].to_numpy())
                    + 90) % 180 - 90)
    assert np.median(along) < 5.0
    fp = result.layers["crossing_footprints"]
    assert fp.road_edge_id.tolist() == c.road_edge_id.tolist()
    out = write_result(result, tmp_path / "edges.gpkg")
    cr = pyogrio.read_dataframe(out, layer="crossings")
    rd = pyogrio.read_dataframe(out, layer="roads")
    joined = cr[cr.verified].merge(rd[["edge_id", "u", "v", "osmid"]], left_on="road_edge_id", right_on="edge_id",
                                   how="left", validate="many_to_one")
    assert len(joined) == len(ver) and joined[["u", "v", "osmid"]].notna().all().all()
    assert pyogrio.read_dataframe(out, layer="crossing_footprints").road_edge_id.tolist() == c.road_edge_id.tolist()


#: the part of the sample around segment 146 of the whole sample's road model (the demo's), one
#: segment of three OSM ways: Rue des Vertus, Rue au Maire, Rue Volta
RUE_AU_MAIRE_BBOX = (2.3564, 48.8642, 2.3574, 48.8654)


def test_crossings_name_the_osm_way_they_lie_on_not_their_segments_first(tmp_path):
    """A segment joining Rue des Vertus, Rue au Maire (way 4574306) and Rue Volta (26443114) has
    ``name`` "Rue Volta" and ``osmid`` Rue au Maire's (the demo's segment 146 and crossing 32):
    the crossing on Rue au Maire was announced as Rue Volta, those on Rue Volta by Rue au Maire's
    way. Each carries its own way and name, its link and footprint too, also in the GeoPackage,
    with ``road_edge_id`` still the segment."""
    res = detect_crossings(osm=OSM, imagery=ORTHO, mode="corridors", bbox=RUE_AU_MAIRE_BBOX, crs=None)
    roads = res.layers["roads"].set_index("edge_id")
    seg = roads[roads.osm_way_ids.map(lambda ids: 4574306 in ids)]
    assert len(seg) == 1
    e = seg.index[0]
    assert seg.name.iloc[0] == "Rue Volta" and seg.osmid.iloc[0] == 4574306
    assert seg.osm_way_pieces.iloc[0] == [[26443111, 0, 4, "Rue des Vertus"], [4574306, 4, 11, "Rue au Maire"],
                                          [26443114, 11, 16, "Rue Volta"]]
    c = res.layers["crossings"].set_index("crossing_id")
    on = c[c.road_edge_id == e]
    assert len(on) == 3 and on.verified.all()
    # the crossing on Rue au Maire lies on its way (0.0 m) and 6-9 m off Rue Volta's
    assert sorted(on.road_name) == ["Rue Volta", "Rue Volta", "Rue au Maire"]
    assert sorted(on.osm_way_id) == [4574306, 26443114, 26443114]
    assert (on.road_name == "Rue au Maire").equals(on.osm_way_id == 4574306)
    maire = int(on.index[on.osm_way_id == 4574306][0])
    # elsewhere (segments of one way) the way and name are the segment's
    rest = c[c.road_edge_id != e]
    assert len(rest) == 6
    assert (rest.osm_way_id.to_numpy() == roads.osmid.loc[rest.road_edge_id].to_numpy()).all()
    assert (rest.road_name.to_numpy() == roads.name.loc[rest.road_edge_id].fillna("").to_numpy()).all()
    links = res.layers["crossing_links"].set_index("crossing_id")
    assert links.loc[maire, "osm_way_id"] == 4574306 and links.loc[maire, "road_name"] == "Rue au Maire"
    fp = res.layers["crossing_footprints"]
    assert fp.road_name.tolist() == c.road_name.tolist() and fp.osm_way_id.tolist() == c.osm_way_id.tolist()
    out = write_result(res, tmp_path / "ways.gpkg")
    for layer in ("crossings", "crossing_links", "crossing_footprints"):
        df = pyogrio.read_dataframe(out, layer=layer).set_index("crossing_id")
        assert df.loc[maire, "osm_way_id"] == 4574306 and df.loc[maire, "road_name"] == "Rue au Maire", layer


def test_intersection_mode_finds_the_same_crossings(result):
    res = detect_crossings(osm=OSM, imagery=ORTHO, mode="intersections", bbox=BBOX, crs=None)
    ci = res.layers["crossings"]
    cc = result.layers["crossings"]
    assert len(ci) > 0
    assert (res.layers["chips"].kind == "intersection").all()
    # chips centred on intersections reach beyond the bbox; the crossings are those inside it
    area = gpd.GeoSeries([shapely.box(*BBOX)], crs=4326).to_crs(ci.crs).iloc[0]
    reach = res.layers["chips"].union_all().difference(area)
    assert reach.area > 1000.0 and ci.geometry.within(area).all()
    # crossings found at intersections, inside the area the corridors covered, are found by the
    # corridors too, at the same place
    from shapely import STRtree

    covered = result.layers["chips"].union_all().buffer(-8.0)
    inside = ci[ci.geometry.within(covered) & ci.verified]
    assert len(inside) >= 3
    tree = STRtree(cc.geometry.to_numpy())
    d = [cc.geometry.iloc[tree.nearest(p)].distance(p) for p in inside.geometry]
    assert max(d) < 0.5


#: a part of the sample with a crossing on a street whose blocks wrap round it (one block near)
ONE_BLOCK_BBOX = (2.3647, 48.8613, 2.3660, 48.8622)


def test_paper_pipeline_runs_the_papers_location_rule(tmp_path):
    """``--mode intersections --location-rule paper --orientation linescan`` is the paper's whole
    method: its Algorithm 1 alone rejects the crossing with one block near, which the default
    rule accepts (``both_sides``). Before the option every pipeline run used the extended rule."""
    from click.testing import CliRunner

    from zebra_gis.cli import main

    sides = detect_crossings(osm=OSM, imagery=ORTHO, mode="intersections", bbox=ONE_BLOCK_BBOX, crs=None)
    cs = sides.layers["crossings"]
    assert sides.run_info["location_rule"] == "sides"
    assert sorted(cs.loc_rule) == ["both_sides", "two_blocks", "two_blocks", "two_blocks"] and cs.verified.all()
    out = tmp_path / "paper.gpkg"
    r = CliRunner().invoke(main, ["detect", "--osm", str(OSM), "--imagery", str(ORTHO), "--mode", "intersections",
                                  "--bbox", ",".join(map(str, ONE_BLOCK_BBOX)), "--crs", "utm", "--location-rule",
                                  "paper", "--orientation", "linescan", "--out", str(out)])
    assert r.exit_code == 0, r.output
    cp = pyogrio.read_dataframe(out, layer="crossings")
    with sqlite3.connect(out) as con:
        info = dict(con.execute("SELECT key, value FROM run_info").fetchall())
    assert info["location_rule"] == "paper" and info["orientation_method"] == "linescan" and info["mode"] == "intersections"
    assert (cp.orientation_method == "linescan").all()
    # the same detections; the one-block crossing is rejected, the others pass by two blocks
    assert len(cp) == len(cs) == 4
    one = cs.loc_rule.to_numpy() == "both_sides"
    assert (cp.status.to_numpy()[one] == "rejected_location").all() and not cp.loc_valid.to_numpy()[one].any()
    assert (cp.loc_rule.to_numpy()[~one] == "two_blocks").all() and cp.verified.to_numpy()[~one].all()
    assert (cp.n_blocks_near.to_numpy()[cp.loc_valid.to_numpy()] >= 2).all()


def _crop(tmp_path, name, crs=None, drop_crs=False, shift=None):
    """Write part of the sample ortho: reprojected to ``crs``, without CRS, or moved away."""
    with rasterio.open(ORTHO) as src:
        win = rasterio.windows.from_bounds(
            *rasterio.warp.transform_bounds(4326, src.crs, *BBOX), transform=src.transform
        ).round_offsets().round_lengths()
        data = src.read(window=win)
        tr = src.window_transform(win)
        prof = src.profile | {"driver": "GTiff", "width": data.shape[2], "height": data.shape[1],
                              "transform": tr, "compress": "deflate", "photometric": "RGB"}
        prof.pop("blockxsize", None), prof.pop("blockysize", None), prof.pop("tiled", None)
        p = tmp_path / name
        if crs is not None:
            t2, w2, h2 = calculate_default_transform(src.crs, crs, data.shape[2], data.shape[1],
                                                     *rasterio.transform.array_bounds(data.shape[1], data.shape[2], tr))
            out = np.zeros((3, h2, w2), np.uint8)
            reproject(data, out, src_transform=tr, src_crs=src.crs, dst_transform=t2, dst_crs=crs,
                      resampling=Resampling.bilinear)
            prof |= {"crs": crs, "transform": t2, "width": w2, "height": h2}
            data = out
        if shift is not None:
            prof["transform"] = rasterio.Affine(tr.a, tr.b, tr.c + shift, tr.d, tr.e, tr.f)
        if drop_crs:
            prof.pop("crs", None)
            prof["transform"] = rasterio.Affine.identity()
        with rasterio.open(p, "w", **prof) as dst:
            dst.write(data)
    return p


def test_raster_in_degrees_gives_the_same_crossings(result, tmp_path):
    p = _crop(tmp_path, "deg.tif", crs="EPSG:4326")
    res = detect_crossings(osm=OSM, imagery=p, mode="corridors", bbox=BBOX, crs=None)
    a = result.layers["crossings"]
    b = res.layers["crossings"]
    a = a[a.verified]
    b = b[b.verified]
    assert len(b) >= 0.8 * len(a)
    from shapely import STRtree

    tree = STRtree(a.geometry.to_numpy())
    dist = []
    for p_, bb in zip(b.geometry, b.crossing_bearing_deg, strict=True):
        j = tree.nearest(p_)
        if a.geometry.iloc[j].distance(p_) < 2.0:
            dist.append(a.geometry.iloc[j].distance(p_))
            diff = abs(((bb - a.crossing_bearing_deg.iloc[j]) + 90) % 180 - 90)
            assert diff < 2.0
    # the same crossings at the same places: footprints are segmentations, and a weak detection
    # (score near the threshold) may shift a little after the warp to degrees; a georeferencing
    # error would move all of them
    dist = np.array(dist)
    assert len(dist) >= 0.8 * len(a)
    assert np.percentile(dist, 90) <= 0.3 and dist.max() <= 1.0, dist


def test_osm_clipped_to_the_imagery_by_default(result, tmp_path):
    """Without a bbox only the OSM data within osm_margin_m of a small raster is used: the same
    verified crossings as from the whole file, fewer roads, and the clip recorded in run_info."""
    from pyproj import Geod

    p = _crop(tmp_path, "part.tif")
    near = detect_crossings(osm=OSM, imagery=p, mode="corridors", crs=None, osm_margin_m=60.0)
    whole = detect_crossings(osm=OSM, imagery=p, mode="corridors", crs=None, osm_margin_m=None)
    assert whole.run_info["osm_bbox"] is None
    w, s, e, n = near.run_info["osm_bbox"]
    with rasterio.open(p) as src:
        iw, is_, ie, in_ = rasterio.warp.transform_bounds(src.crs, 4326, *src.bounds)
    g = Geod(ellps="WGS84")
    mid = (is_ + in_) / 2
    for d in (g.inv(w, mid, iw, mid)[2], g.inv(ie, mid, e, mid)[2], g.inv(iw, s, iw, is_)[2], g.inv(iw, in_, iw, n)[2]):
        assert 60.0 <= d <= 60.5, d   # at least the margin on every side, and hardly more
    assert len(near.layers["roads"]) < 0.8 * len(whole.layers["roads"])
    a = near.layers["crossings"][near.layers["crossings"].verified]
    b = whole.layers["crossings"][whole.layers["crossings"].verified]
    assert len(a) >= 5 and len(a) == len(b)
    d = [a.geometry.distance(pt).min() for pt in b.geometry]
    assert max(d) < 0.01, d
    # the default margin is 300 m
    dw = detect_crossings(osm=OSM, imagery=p, mode="corridors", crs=None, max_chips=1).run_info["osm_bbox"][0]
    assert 299.0 <= g.inv(dw, mid, iw, mid)[2] <= 301.0
    with pytest.raises(OptionError, match="osm_margin_m"):
        detect_crossings(osm=OSM, imagery=p, osm_margin_m=-5)


def test_bad_inputs_one_line_errors(tmp_path):
    far = _crop(tmp_path, "far.tif", shift=50_000.0)
    with pytest.raises(EmptyAreaError, match="does not overlap|no OSM data") as ei:
        detect_crossings(osm=OSM, imagery=far)
    # one whole message: where the imagery is, where the data is, and the fix (not cut mid-word)
    assert str(ei.value).endswith("use imagery and OSM data of the same place"), str(ei.value)
    assert "the file covers lon" in str(ei.value) or "OSM roads (lon" in str(ei.value), str(ei.value)
    nocrs = _crop(tmp_path, "nocrs.tif", drop_crs=True)
    with pytest.raises(NoGeoreferenceError, match="georeference"):
        detect_crossings(osm=OSM, imagery=nocrs)
    # bad options fail at once (before the road model and the detector run), with the fix
    from zebra_gis.errors import CRSError, OptionError

    for kw, err, msg in (({"crs": "EPSG:99999"}, CRSError, "EPSG code"), ({"rule": "any"}, OptionError, "either"),
                         ({"orientation_method": "hough"}, OptionError, "linescan"),
                         ({"location_rule": "strict"}, OptionError, "location_rule must be 'sides' or 'paper', not 'strict'"),
                         ({"cls_threshold": 1.5}, OptionError, r"cls_threshold=1.5 must be a number >= 0 and <= 1")):
        seen: list[str] = []
        with pytest.raises(err, match=msg):
            detect_crossings(osm=OSM, imagery=ORTHO, bbox=BBOX, progress=lambda d, t, m, s=seen: s.append(m), **kw)
        assert seen == [], seen   # nothing was loaded or detected
    # a bbox beside the imagery: the bbox is named (the OSM file has streets there), before any work
    seen = []
    east = (BBOX[0] + 0.05, BBOX[1], BBOX[2] + 0.05, BBOX[3])
    with pytest.raises(EmptyAreaError, match=r"the bbox 2\.41220,.* does not overlap the imagery \(lon 2\.3"):
        detect_crossings(osm=OSM, imagery=ORTHO, bbox=east, progress=lambda d, t, m, s=seen: s.append(m))
    assert seen == []
    # latitude first (lat, lon: GPS's order, a robot's waypoint files): the message says so and gives
    # the bbox the right way round; it said only "does not overlap" and named both extents
    lat_first = (BBOX[1], BBOX[0], BBOX[3], BBOX[2])
    with pytest.raises(EmptyAreaError, match=r"does not overlap the imagery .*latitude before longitude: the bbox is "
                       r"W,S,E,N, longitude first \(" + ",".join(f"{v:.5f}" for v in BBOX).replace(".", r"\.") + r"\)$"):
        detect_crossings(osm=OSM, imagery=ORTHO, bbox=lat_first)
    bad = tmp_path / "corrupt.tif"
    bad.write_bytes(ORTHO.read_bytes()[:5000])
    with pytest.raises(ImageryError):
        detect_crossings(osm=OSM, imagery=bad)
    # a bbox on the middle of a long street (Rue des Archives), 96 m from the nearest intersection
    mid_block = (2.35885, 48.86182, 2.35915, 48.86202)
    with pytest.raises(EmptyAreaError, match="no intersections"):
        detect_crossings(osm=OSM, imagery=ORTHO, mode="intersections", bbox=mid_block)
    # ...which corridor mode handles
    res = detect_crossings(osm=OSM, imagery=ORTHO, mode="corridors", bbox=mid_block, crs=None)
    assert len(res.layers["chips"]) >= 1


def test_cli_detect_errors_and_export(tmp_path, result):
    out = tmp_path / "d.gpkg"
    cmd = [sys.executable, "-m", "zebra_gis.cli", "detect", "--osm", str(OSM), "--imagery", str(ORTHO),
           "--bbox", ",".join(map(str, BBOX)), "--mode", "corridors", "--tta", "2", "--out", str(out)]
    r = subprocess.run(cmd, capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stderr
    assert out.exists() and "verified" in r.stdout
    with sqlite3.connect(out) as con:   # the models ran with the --tta asked for, recorded in run_info
        info = dict(con.execute("SELECT key, value FROM run_info").fetchall())
    assert info["detector_tta"] == "2" and info["model_version"] == "1.6.0"
    # rule both: the model's threshold for doubly verified detections; other rules its plain one
    assert float(info["score_threshold"]) == pytest.approx(0.50)
    single = detect_crossings(osm=OSM, imagery=ORTHO, mode="corridors", bbox=BBOX, rule="classifier", max_chips=1)
    assert single.run_info["score_threshold"] == pytest.approx(0.55)
    before = out.stat().st_mtime_ns
    r2 = subprocess.run(cmd, capture_output=True, text=True, timeout=600)
    assert r2.returncode == 1 and "exists" in r2.stderr and "Traceback" not in r2.stderr
    assert len(r2.stderr.strip().splitlines()) == 1
    assert out.stat().st_mtime_ns == before  # nothing lost
    missing = subprocess.run(
        [sys.executable, "-m", "zebra_gis.cli", "detect", "--osm", str(OSM), "--imagery", "nope.tif",
         "--out", str(tmp_path / "x.gpkg")],
        capture_output=True, text=True, timeout=300,
    )
    assert missing.returncode == 1 and "Traceback" not in missing.stderr and "nope.tif" in missing.stderr
    assert not (tmp_path / "x.gpkg").exists()
    for bad in ("-5", "lots"):  # a bad --osm-margin names the option, before any work
        r4 = subprocess.run([sys.executable, "-m", "zebra_gis.cli", "detect", "--osm", str(OSM), "--imagery",
                             str(ORTHO), "--osm-margin", bad, "--out", str(tmp_path / "m.gpkg")],
                            capture_output=True, text=True, timeout=300)
        assert r4.returncode == 2 and "--osm-margin" in r4.stderr and "Traceback" not in r4.stderr
    assert not (tmp_path / "m.gpkg").exists()
    # mapper export: only verified crossings that OSM lacks; never from a synthetic render by default
    osm_out = tmp_path / "review.osm"
    export = [sys.executable, "-m", "zebra_gis.cli", "export-osm", str(out), "--out", str(osm_out)]
    r3 = subprocess.run(export, capture_output=True, text=True, timeout=300)
    assert r3.returncode == 1 and "rendered by zebra-gis synth" in r3.stderr and not osm_out.exists()
    # the sample's objects carry the placeholder version 1: an extract with metadata is needed
    r3 = subprocess.run([*export, "--allow-synthetic"], capture_output=True, text=True, timeout=300)
    assert r3.returncode == 1 and "placeholder version 1" in r3.stderr and not osm_out.exists()
    import bz2

    meta = tmp_path / "paris_meta.osm"
    meta.write_text(re.sub(r'(<(?:node|way|relation) id="-?\d+") version="1"',
                           r'\1 version="3" timestamp="2020-08-01T00:00:00Z"',
                           bz2.decompress(OSM.read_bytes()).decode()))
    r3 = subprocess.run([*export, "--allow-synthetic", "--osm", str(meta)], capture_output=True, text=True, timeout=300)
    assert r3.returncode == 0, r3.stderr
    root = ET.parse(osm_out).getroot()
    assert root.get("upload") == "false"
    cr = pyogrio.read_dataframe(out, layer="crossings")
    n_new = int((cr.verified & (cr.osm_status == "new")).sum())
    new_nodes = [n for n in root.iter("node") if int(n.get("id")) < 0]
    fixmes = [{t.get("k"): t.get("v") for t in n.iter("tag")}.get("fixme", "") for n in root.iter("node")]
    proposed = [f for f in fixmes if ": zebra markings detected (" in f]
    assert len(new_nodes) <= len(proposed) <= n_new
    # the OSM crossings found that lack crossing:markings (the legacy crossing=zebra ones here) get it
    assert sum("crossing:markings=zebra added" in f for f in fixmes) >= 10
    for n in new_nodes:
        tags = {t.get("k"): t.get("v") for t in n.iter("tag")}
        assert tags["highway"] == "crossing" and tags["crossing:markings"] == "zebra"
        assert any(int(nd.get("ref")) == int(n.get("id")) for w in root.iter("way") for nd in w.iter("nd"))


def test_verification_report_from_a_detection_geopackage(result, tmp_path):
    from zebra_gis.verification_report import evaluate_verification

    gpkg = write_result(result, tmp_path / "d.gpkg")
    r = evaluate_verification(gpkg, tmp_path / "report", truth=LABELS)
    sw = r["sweep"]
    assert set(sw.method) == {"none", "classifier", "location", "location_paper", "both"}
    assert r["png"].stat().st_size > 10_000 and r["csv"].exists()
    none = sw[sw.method == "none"].iloc[0]
    both = sw[(sw.method == "both") & (sw.threshold.round(3) == 0.5)].iloc[0]
    loc = sw[(sw.method == "location") & (sw.threshold == 1.0)].iloc[0]
    # verification removes false positives without losing true ones
    assert both.precision >= none.precision and loc.precision >= none.precision
    assert both.recall >= none.recall - 0.1
    # the sample labels hold 21 crossings under 20 % visible (28 under 30 %): don't care by min_visible,
    # 0.2 by default as on the command line (which scores the same 101 below)
    assert r["min_visible"] == 0.2 and (sw.n_truth == 122 - 21).all()
    r0 = evaluate_verification(gpkg, tmp_path / "report_all", truth=LABELS, min_visible=0.0)
    n0 = r0["sweep"][r0["sweep"].method == "none"].iloc[0]
    assert n0.n_truth == 122 and n0.recall < none.recall
    cli = subprocess.run([sys.executable, "-m", "zebra_gis.cli", "evaluate", "--detections", str(gpkg), "--truth",
                          str(LABELS), "--min-visible", "0.2", "--out", str(tmp_path / "report_cli")],
                         capture_output=True, text=True, timeout=300)
    assert cli.returncode == 0, cli.stderr
    assert "122 truth" in cli.stdout and "101 scored, min visible 0.2" in cli.stdout
    assert pd.read_csv(tmp_path / "report_cli" / "verification.csv").n_truth.eq(101).all()
    # the run's own decision with its centre and bearing errors (the whole-pipeline table's columns)
    import json

    from zebra_gis.verification_report import scene_extent

    run = json.loads((tmp_path / "report_cli" / "metrics.json").read_text())["as_run"]
    labels = gpd.read_file(LABELS, layer="crossings")
    want = score_against_truth(result.layers["crossing_footprints"], labels, crs=result.crs, min_visible=0.2,
                               extent=gpd.GeoSeries([scene_extent(LABELS)], crs=labels.crs).to_crs(result.crs).iloc[0])
    assert run["tp"] == want["tp"] >= 10 and run["precision"] == pytest.approx(want["precision"])
    assert run["center_err_median_m"] == pytest.approx(want["center_err_median_m"]) and run["center_err_median_m"] < 0.3
    assert run["bearing_err_median_deg"] == pytest.approx(want["bearing_err_median_deg"])
    assert run["bearing_err_median_deg"] < 0.5
    assert f"as run (verified): P={want['precision']:.3f} R={want['recall']:.3f}" in cli.stdout
    # zebra-gis demo scores its result as evaluate scores the written file (it scored at 30 %
    # without the render extent: fewer truths, another recall than `evaluate` on its output)
    from zebra_gis.demo import score_on_labels

    demo = score_on_labels(result, LABELS)
    assert (demo["n_truth"], demo["tp"], demo["n_pred"]) == (run["n_truth"], run["tp"], run["n_pred"]), (demo, run)
    assert demo["recall"] == pytest.approx(run["recall"]) and demo["n_dont_care"] >= 21
    # against OSM crossings instead of labels (points): the report still runs
    r2 = evaluate_verification(gpkg, tmp_path / "report_osm")
    assert r2["truth"].startswith("OSM") and r2["n_truth"] > 0 and r2["json"].exists()


def test_streets_on_the_bbox_edge_keep_blocks_on_both_sides():
    """The OSM clip is the bbox grown by osm_margin_m: a crossing on a street bounding the bbox
    has the block beyond it for the location check. With the bbox itself as the clip (a 0 m
    margin) such crossings have a block on one side only and the edge of the data on the other:
    they pass by the data's extent (``data_edge``; rejected before the thirty-seventh session)."""
    # east edge 2.5 m east of a crossing on a north-south street
    edge = (2.3625, 48.8605, 2.364625, 48.8625)
    grown = detect_crossings(osm=OSM, imagery=ORTHO, mode="corridors", bbox=edge, crs=None)
    clipped = detect_crossings(osm=OSM, imagery=ORTHO, mode="corridors", bbox=edge, crs=None, osm_margin_m=0.0)
    g, c = grown.layers["crossings"], clipped.layers["crossings"]
    assert len(g) >= 8
    # the same detections either way (detection stays inside the bbox) ...
    xy_g, xy_c = np.column_stack([g.geometry.x, g.geometry.y]), np.column_stack([c.geometry.x, c.geometry.y])
    d = np.hypot(*(xy_g[:, None, :] - xy_c[None, :, :]).transpose(2, 0, 1))
    assert len(g) == len(c) and (d.min(axis=1) < 0.5).all()
    # ... all location-valid: with the margin by the blocks beyond the bounding streets, without it
    # (the data ends at the bbox) by the edge of the data
    assert g.loc_valid.all() and g.verified.all(), g[["loc_rule", "n_blocks_near"]]
    assert "data_edge" not in set(g.loc_rule)
    assert c.loc_valid.all(), c[["loc_rule", "n_blocks_near"]]
    at_edge = c[c.loc_rule == "data_edge"]
    assert len(at_edge) >= 2 and (at_edge.n_blocks_near <= 1).all()
    assert ((at_edge.block_a == -1) | (at_edge.block_b == -1)).all()
    # without the extent the location check rejects them (the blocks beyond are not in the data)
    from zebra_gis.verify import verify_location

    plain = verify_location(at_edge, blocks=clipped.layers["blocks"], roads=clipped.layers["roads"])
    assert not plain.loc_valid.any()
    # corridor chips reach past the bbox too (two detections 2.9 and 10.9 m outside it were kept
    # until stop 32): none is outside now
    area = gpd.GeoSeries([shapely.box(*edge)], crs=4326).to_crs(g.crs).iloc[0]
    assert g.geometry.within(area).all() and c.geometry.within(area).all()
    # the crossing 2.5 m inside the east edge: two blocks or one on both sides with the margin
    east = np.argmin(np.hypot(*(xy_g - xy_g[np.argmax(xy_g[:, 0])]).T))
    assert g.iloc[east].loc_rule in ("two_blocks", "both_sides")
    w, s, e, n = grown.run_info["osm_bbox"]
    lon_m = 111_320 * np.cos(np.radians(48.8625))
    assert (edge[0] - w) * lon_m >= 299 and (e - edge[2]) * lon_m >= 299 and (s - edge[1]) * -111_320 >= 299
    assert np.allclose(clipped.run_info["osm_bbox"], edge, atol=1e-7)
    assert len(grown.layers["blocks"]) > len(clipped.layers["blocks"])
    # chips stay inside the bbox (grown by half a chip at most)
    cb = grown.layers["chips"].to_crs(4326).total_bounds
    assert cb[2] <= edge[2] + 40 / lon_m and cb[0] >= edge[0] - 40 / lon_m


def test_no_detections_still_writes_every_layer(tmp_path):
    res = detect_crossings(osm=OSM, imagery=ORTHO, mode="intersections", bbox=BBOX, score_threshold=1.0)  # nothing scores 1
    assert len(res.layers["crossings"]) == 0 and len(res.layers["crossing_links"]) == 0
    assert len(res.layers["chips"]) > 0 and (res.layers["chips"].n_detections == 0).all()
    out = write_result(res, tmp_path / "empty.gpkg")
    layers = dict(pyogrio.list_layers(out))
    assert {"crossings", "crossing_footprints", "crossing_links"} <= set(layers)
    cr = pyogrio.read_dataframe(out, layer="crossings")
    assert len(cr) == 0 and set(CROSSING_COLUMNS) <= set(cr.columns)
    assert layers["crossings"] == "Point" and layers["crossing_footprints"] == "Polygon"


def test_cli_detect_runs_the_models_it_is_given(tmp_path, result):
    """``detect --detector/--classifier``: the pipeline runs those files (run_info names them) with
    their own metadata thresholds; a missing model fails at once with a one-line error."""
    pytest.importorskip("onnx")
    import shutil

    from zebra_gis.models.runtime import OnnxModel, package_model_path
    from zebra_gis.training.export import set_metadata

    det, cls = tmp_path / "my_detector.onnx", tmp_path / "my_classifier.onnx"
    shutil.copy(package_model_path("detector.onnx"), det)
    shutil.copy(package_model_path("classifier.onnx"), cls)
    md = dict(OnnxModel(det).metadata)
    md.update(version="9.9.9-test", score_threshold_verified=0.9)
    set_metadata(det, md)
    cmd_ = dict(OnnxModel(cls).metadata)
    cmd_.update(score_threshold=0.999)        # the given classifier's own threshold is used too
    set_metadata(cls, cmd_)
    out = tmp_path / "mine.gpkg"
    base = [sys.executable, "-m", "zebra_gis.cli", "-q", "detect", "--osm", str(OSM), "--imagery", str(ORTHO),
            "--bbox", ",".join(map(str, BBOX)), "--mode", "corridors", "--crs", "utm"]
    cmd = [*base, "--detector", str(det), "--classifier", str(cls), "--out", str(out)]
    r = subprocess.run(cmd, capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stderr
    with sqlite3.connect(out) as con:
        info = dict(con.execute("SELECT key, value FROM run_info").fetchall())
    assert info["model_version"] == "9.9.9-test" and info["detector_file"] == "my_detector.onnx"
    assert info["classifier_file"] == "my_classifier.onnx"
    assert float(info["score_threshold"]) == pytest.approx(0.9)  # the given model's rule-both threshold
    assert float(info["cls_threshold"]) == pytest.approx(0.999) and float(result.run_info["cls_threshold"]) == 0.5
    mine = pyogrio.read_dataframe(out, layer="crossings")
    assert len(mine) and (mine["cls_valid"] == (mine["cls_score"] >= 0.999)).all()
    assert 0 < int(mine["cls_valid"].sum()) < len(mine)
    ref = result.layers["crossings"]
    assert result.run_info["detector_file"] == "detector.onnx" and result.run_info["score_threshold"] == 0.5
    # the same weights at a higher threshold: exactly the default run's detections scoring >= 0.9
    assert len(mine) == int((ref["score"] >= 0.9).sum()) < len(ref)
    assert mine["score"].min() >= 0.9
    # at the same places: a crossing seen in two chips keeps its most complete view, and the group's
    # best score, so the default run can hold a view scoring < 0.9 where this one keeps another
    # chip's (1.5.0: one crossing 0.14 m apart); never farther than a footprint's few decimetres
    d = mine.geometry.distance(ref[ref["score"] >= 0.9].geometry.union_all()) if len(mine) else []
    assert len(mine) == 0 or float(np.max(d)) < 0.5
    assert len(mine) == 0 or float(np.median(d)) < 0.01
    # a wrong path: one line naming the file, before any road model is built, nothing written
    bad = subprocess.run([*base, "--detector", str(tmp_path / "missing.onnx"), "--out", str(tmp_path / "x.gpkg")],
                         capture_output=True, text=True, timeout=600)
    assert bad.returncode != 0 and "missing.onnx" in bad.stderr and "Traceback" not in bad.stderr
    assert not (tmp_path / "x.gpkg").exists()


def test_a_piece_half_inside_another_detection_of_the_crossing_is_merged():
    """A chip-edge piece of a crossing (here 56 % of it inside the full detection from the next
    chip, askew, so the two do not fill one rectangle) is the same crossing: merged. (At the
    earlier 0.6 share it stayed a second, false detection: Helsinki small scene, detector 1.4.0.)
    A neighbouring crossing 2 m away is not merged."""
    from shapely import affinity
    from shapely.geometry import box

    from zebra_gis.pipeline import _nms

    full = box(0, 0, 10, 3)
    piece = affinity.rotate(box(7.0, 0.3, 12.0, 2.6), 25, origin="centroid")
    inside = full.intersection(piece).area / piece.area
    union = full.union(piece)
    assert 0.5 < inside < 0.6 and union.area / union.minimum_rotated_rectangle.area < 0.75
    neighbour = box(0, 5.0, 10, 8.0)

    def row(fp, chip, score, margin):
        return {"footprint": fp, "chip_id": chip, "score": score, "cls_score": 0.9, "edge_margin_m": margin}

    rows = [row(full, 1, 0.8, 10.0), row(piece, 2, 0.9, 0.0), row(neighbour, 1, 0.7, 10.0)]
    kept = _nms(rows)
    assert len(kept) == 2 and kept[0]["footprint"].equals(full)   # the complete one, not the edge piece
    assert kept[0]["n_chips"] == 2 and kept[0]["score"] == pytest.approx(0.9)
    assert len(_nms(rows, contain_share=0.6)) == 3


def test_a_run_without_crossings_writes_the_same_schema(tmp_path, result):
    """Every layer of a run that finds nothing has the column types of one that finds crossings
    (they were all REAL: crossing_id, stripe_count, band_measured, chip_id ...), so the layers of
    several runs append and QGIS filters on them keep working."""
    from zebra_gis.pipeline import write_result

    empty = detect_crossings(osm=OSM, imagery=ORTHO, mode="corridors", bbox=BBOX, crs=None, score_threshold=0.99999)
    assert len(empty.layers["crossings"]) == 0 and len(result.layers["crossings"]) > 0
    a, b = tmp_path / "full.gpkg", tmp_path / "empty.gpkg"
    write_result(result, a)
    write_result(empty, b)

    def schema(path, layer):
        with sqlite3.connect(path) as con:
            return [(r[1], r[2]) for r in con.execute(f'pragma table_info("{layer}")')]

    for layer in ("crossings", "crossing_footprints", "crossing_links", "chips"):
        assert schema(b, layer) == schema(a, layer), layer


def test_osm_crossings_outside_what_was_imaged_are_not_imaged_not_not_seen(result):
    """The road model reaches 300 m beyond the bbox; its OSM crossings there were never looked at:
    ``not_imaged``, not ``not_seen`` (a mapper's lead that a mapped crossing is not painted)."""
    import shapely

    osm = result.layers["osm_crossings"]
    chips = result.layers["chips"]
    counts = osm["status"].value_counts().to_dict()
    assert set(counts) <= {"seen", "not_seen", "not_imaged"}
    assert counts.get("not_imaged", 0) > 100 and counts.get("seen", 0) >= 10       # 155 / 14 on the sample
    w, s, e, n = BBOX
    area = gpd.GeoSeries([shapely.box(w, s, e, n)], crs=4326).to_crs(osm.crs).iloc[0]
    seen_area = shapely.union_all(chips.geometry[chips["status"].isin(["processed", "partial"])].to_numpy())
    inside = osm.geometry.representative_point().within(seen_area.intersection(area))
    assert (osm.loc[~inside & ~osm["seen"], "status"] == "not_imaged").all()
    assert (osm.loc[inside & ~osm["seen"], "status"] == "not_seen").all() and (inside & ~osm["seen"]).any()
    assert (osm.loc[osm["seen"], "status"] == "seen").all()


def test_osm_crossings_where_a_partial_chip_has_no_pixels_are_not_imaged(tmp_path):
    """A nodata hole (or collar, or the orthophoto's edge) inside a partial chip was never seen:
    its OSM crossings are ``not_imaged``. Until the thirty-eighth session the whole chip counted as
    seen: on this crop with its western 70 m without data, 3 of the 7 OSM crossings in the hole
    (0.1, 3.5 and 3.9 m inside it) were ``not_seen``, a mapper's lead that they are not painted."""
    src = _crop(tmp_path, "part.tif")
    with rasterio.open(src) as ds:
        data, prof, tr = ds.read(), ds.profile, ds.transform
    cut = 700  # columns: the western 70 m at 0.10 m/px
    data[:, :, :cut] = 0
    p = tmp_path / "hole.tif"
    with rasterio.open(p, "w", **(prof | {"nodata": 0})) as dst:
        dst.write(data)
    res = detect_crossings(osm=OSM, imagery=p, mode="corridors", bbox=BBOX, crs=None)
    osm, chips = res.layers["osm_crossings"], res.layers["chips"]
    assert (chips["status"] == "partial").any()
    hole = shapely.box(tr.c, tr.f + tr.e * data.shape[1], tr.c + tr.a * cut, tr.f)
    deep = osm.geometry.within(hole.buffer(-2.0)) & ~osm["seen"]
    assert deep.sum() >= 5, deep.sum()  # 6 more than 2 m inside the hole (2 of them not_seen before)
    assert (osm.loc[deep, "status"] == "not_imaged").all(), osm.loc[deep, "status"].value_counts().to_dict()
    # where the crop has pixels nothing changes: imaged and not found stays a lead
    w, s, e, n = BBOX
    area = gpd.GeoSeries([shapely.box(w, s, e, n)], crs=4326).to_crs(osm.crs).iloc[0]
    seen_chips = shapely.union_all(chips.geometry[chips["status"] == "processed"].to_numpy()).intersection(area)
    lit = osm.geometry.within(seen_chips.difference(hole.buffer(2.0))) & ~osm["seen"]
    assert lit.any() and (osm.loc[lit, "status"] == "not_seen").all()


def test_the_share_of_imagery_beyond_the_osm_data_is_never_negative():
    """Imagery inside the OSM data: a share of 0 (to rounding), never below. The areas' rounding gave
    -2.2e-16 for a corner of the sample warped to EPSG:3857, which run_info recorded as -0.0
    (stat_imagery_beyond_osm_share, rounded to 4 places)."""
    import math

    import pyproj

    from zebra_gis.pipeline import _lonlat_box_in, _share_outside_osm

    to_m = pyproj.Transformer.from_crs(4326, 32631, always_xy=True)
    extent = (2.3569939, 48.8603477, 2.3677434, 48.8673141)  # the sample's data extent (run_info)
    corner = (2.3610909317723228, 48.863060829329676, 2.366037225205382, 48.86605604766359)  # its bounds
    for box in (extent, corner):
        share = _share_outside_osm(_lonlat_box_in(to_m, box), extent, to_m)
        assert 0.0 <= share < 1e-12 and math.copysign(1.0, round(share, 4)) == 1.0, share


def test_run_info_names_inputs_so_export_osm_finds_them_from_anywhere(tmp_path, monkeypatch):
    """Relative input paths are recorded absolute (export-osm from another folder found no OSM
    file), in run_info and in the crossings' source_image; a run on a road model in memory says to pass --osm rather than "RoadModel not found"."""
    from click.testing import CliRunner

    from zebra_gis.cli import main
    from zebra_gis.pipeline import write_result
    from zebra_gis.roads import road_model_from_file

    monkeypatch.chdir(ROOT)
    rel = detect_crossings(osm="sample_data/paris_sample.osm.bz2", imagery="sample_data/paris_sample_ortho.tif",
                           bbox=BBOX, max_chips=1, attribution="© Ville de Paris", network="drive_service")
    assert rel.run_info["osm"] == str(OSM.resolve()) and rel.run_info["imagery"] == str(ORTHO.resolve())
    assert rel.run_info["attribution"] == "© Ville de Paris"  # a GeoTIFF's too (the sample has no tag)
    found = rel.layers["crossings"]  # each crossing names its image as run_info does (it kept the relative path)
    assert len(found) >= 1 and set(found.source_image) == {str(ORTHO.resolve())}, set(found.source_image)
    assert rel.run_info["network"] == "drive_service" and (rel.layers["roads"].highway == "service").sum() >= 3
    assert detect_crossings(osm=road_model_from_file(OSM, bbox=BBOX, network="drive_service"), imagery=ORTHO,
                            bbox=BBOX, max_chips=1).run_info["network"] == "drive_service"  # the model's own
    model = road_model_from_file(OSM, bbox=BBOX)
    mem = detect_crossings(osm=model, imagery=ORTHO, bbox=BBOX, max_chips=1)
    g = write_result(mem, tmp_path / "mem.gpkg")
    monkeypatch.chdir(tmp_path)
    r = CliRunner().invoke(main, ["export-osm", str(g), "--out", str(tmp_path / "r.osm"), "--allow-synthetic"])
    assert r.exit_code == 1 and "road model in memory" in r.output and "--osm" in r.output, r.output


def test_python_api_edges_a_scripting_user_hits(tmp_path):
    """classifier=False runs (it crashed on None.classify): cls_score NaN, the location check
    decides; bad chip_size_m / max_chips / read_gsd are refused up front (0 and -1 were taken as
    the default and "all but the last"); a road model whose layers are not in its crs is a
    CRSError (it said the imagery did not overlap); the result's layers are copies of the model's;
    a GeoPackage named .shp is refused; OptionError is public; crs="UTM" keeps the metric CRS, as
    the command line's --crs utm (it was a CRSError in Python)."""
    import dataclasses

    import zebra_gis
    from zebra_gis.errors import CRSError, OutputError
    from zebra_gis.roads import road_model_from_file

    model = road_model_from_file(OSM, bbox=BBOX)
    res = detect_crossings(osm=model, imagery=ORTHO, bbox=BBOX, classifier=False, crs="UTM")
    assert res.crs.to_epsg() == 32631 and res.run_info["output_crs"] == res.run_info["metric_crs"] == "EPSG:32631"
    assert all(layer.crs == res.crs for layer in res.layers.values())
    cr = res.layers["crossings"]
    assert len(cr) >= 3 and cr["cls_score"].isna().all() and cr["cls_valid"].all()
    assert (cr["verified"] == cr["loc_valid"]).all()
    assert res.layers["roads"] is not model.roads and res.layers["blocks"] is not model.blocks
    for kw in ({"chip_size_m": 0}, {"max_chips": -1}, {"read_gsd": float("nan")}, {"read_gsd": -0.1}):
        with pytest.raises(zebra_gis.OptionError, match=next(iter(kw))):
            detect_crossings(osm=model, imagery=ORTHO, bbox=BBOX, **kw)
    moved = dataclasses.replace(model, roads=model.roads.to_crs(4326))
    with pytest.raises(CRSError, match="the road model's roads are in WGS 84, not in its crs"):
        detect_crossings(osm=moved, imagery=ORTHO, bbox=BBOX)
    with pytest.raises(OutputError, match="name it a.gpkg"):
        write_result(res, tmp_path / "a.shp")
    assert not (tmp_path / "a.shp").exists()


def test_corridor_chips_under_twice_the_overlap_are_refused():
    # 24 m chips overlapping by 16 m would step 8 m (9x the pixels of the default chips; 20 m chips
    # 77x the chips on a 1.6 km2 scene): refused before any work, naming the smallest size
    with pytest.raises(OptionError, match="use chips of 32 m or more"):
        detect_crossings(osm=OSM, imagery=ORTHO, mode="corridors", bbox=(2.3595, 48.8615, 2.3615, 48.8630),
                         chip_size_m=24)
    res = detect_crossings(osm=OSM, imagery=ORTHO, mode="corridors", bbox=(2.3595, 48.8615, 2.3615, 48.8630),
                           chip_size_m=32, crs=None)
    chips = res.layers["chips"]
    assert np.allclose(np.sqrt(chips.area), 32.0, atol=0.01)
    c = np.column_stack([chips.centroid.x, chips.centroid.y])
    d = np.hypot(*(c[:, None, :] - c[None, :, :]).transpose(2, 0, 1))
    np.fill_diagonal(d, np.inf)
    assert d.min(axis=1).min() == pytest.approx(16.0, abs=0.01)  # the stride: 32 - 16
    assert res.run_info["chip_overlap_m"] == 16.0


def test_imagery_reaching_beyond_the_osm_data_is_warned_about(tmp_path, caplog):
    """The sample's streets end at lon 2.36774; imagery moved 310 m east reaches beyond them:
    crossings there were never looked for, those near the edge rejected by the location check,
    and the run said nothing."""
    tif = _crop(tmp_path, "east.tif", shift=310.0)
    caplog.set_level("WARNING", logger="zebra_gis")
    res = detect_crossings(osm=OSM, imagery=tif, mode="corridors")
    share = res.run_info["stat_imagery_beyond_osm_share"]
    assert 0.3 < share < 0.7, share  # about half of the 200 m wide image
    assert "of the imagery lies beyond the OSM data" in caplog.text and "use OSM data covering the imagery" in caplog.text
    caplog.clear()
    full = detect_crossings(osm=OSM, imagery=_crop(tmp_path, "part.tif"), mode="intersections")
    assert full.run_info["stat_imagery_beyond_osm_share"] == 0.0 and "beyond the OSM data" not in caplog.text


# --- cases found by mutation testing (round 3) ---


def test_summary_counts_verified_new_crossings_and_names_tile_losses():
    """The one-line summary: "not in OSM" counts verified new crossings only; the tile losses
    name each cause, the rest "failed to download"."""
    from zebra_gis.pipeline import DetectionResult, tile_losses

    assert tile_losses({"failures": 5, "tiles": 44, "missing": 2}) == \
        "5 of 44 tiles left blank (2 missing, 3 failed to download)"
    assert tile_losses({"failures": 0, "tiles": 44}) == ""
    crossings = gpd.GeoDataFrame({"verified": [True, False, True], "osm_status": ["new", "new", "matched"]},
                                 geometry=gpd.points_from_xy([0, 1, 2], [0, 0, 0]), crs=32631)
    links = gpd.GeoDataFrame(geometry=[], crs=32631)
    res = DetectionResult(layers={"crossings": crossings, "crossing_links": links}, crs=crossings.crs,
                          stats={"chips": 7, "chips_no_imagery": 1, "time_total_s": 2.0},
                          run_info={"imagery_stats": {"failures": 5, "tiles": 44, "missing": 2}})
    assert res.summary() == ("7 chips (1 without imagery), 3 detections, 2 verified (1 not in OSM), 0 block links; "
                             "5 of 44 tiles left blank (2 missing, 3 failed to download); 2.0 s")


def test_threshold_and_margin_bounds_are_refused_up_front():
    """score_threshold 0 (every pixel a crossing) and an OSM margin of 100 km or more are refused
    before the imagery is opened."""
    for kw, match in (({"score_threshold": 0}, r"score_threshold=0 must be a number > 0 and <= 1"),
                      ({"osm_margin_m": 100_000}, r"osm_margin_m=100000 must be a number >= 0 and < 100000"),
                      ({"max_chips": 2.5}, r"max_chips=2\.5 must be a whole number >= 1")):
        with pytest.raises(OptionError, match=match):
            detect_crossings(osm=OSM, imagery="missing.tif", **kw)


# --- cases found by mutation testing (round 3c) ---


def test_crossings_the_classifier_rejects_get_no_block_link():
    """With a classifier threshold no score reaches, the 14 detections of the sample bbox pass the
    location check (two blocks each) but none is verified, so none links two blocks."""
    res = detect_crossings(osm=OSM, imagery=ORTHO, mode="corridors", bbox=BBOX, crs=None, cls_threshold=0.99999)
    c = res.layers["crossings"]
    assert len(c) == 14 and not c.verified.any()
    assert c.loc_valid.all() and (c.block_a >= 0).all() and (c.block_b >= 0).all()
    assert len(res.layers["crossing_links"]) == 0
    assert "14 detections, 0 verified (0 not in OSM), 0 block links" in res.summary()


def test_merged_duplicates_count_the_chips_that_saw_them():
    """Three detections of one crossing, two of them pieces from the same chip: ``n_chips`` is 2
    (distinct chips), the score and classifier score the highest of the three."""
    from shapely.geometry import box

    from zebra_gis.pipeline import _nms

    def row(fp, chip, score, cls):
        return {"footprint": fp, "chip_id": chip, "score": score, "cls_score": cls, "edge_margin_m": 5.0}

    rows = [row(box(0, 0, 10, 4), 1, 0.8, 0.7), row(box(0.3, 0, 10.3, 4), 1, 0.9, 0.6),
            row(box(0.1, 0.1, 10.1, 4.1), 2, 0.7, 0.95), row(box(40, 0, 50, 4), 2, 0.6, 0.5)]
    merged = _nms(rows)
    assert len(merged) == 2
    one, other = sorted(merged, key=lambda r: r["footprint"].bounds[0])
    assert one["n_chips"] == 2 and one["score"] == 0.9 and one["cls_score"] == 0.95
    assert other["n_chips"] == 1 and other["score"] == 0.6


#: around the sample's label 40, a diagonal crossing (skew 33°) under a vehicle: the demo's crossing 87
DIAGONAL_HIDDEN_BBOX = (2.3586, 48.8598, 2.3611, 48.8611)


def test_footprint_diff_flags_a_walking_direction_off_by_the_skew():
    """``orientation_confidence`` rates the stripe angle only: on label 40 (a diagonal crossing
    whose band is hidden) the walking direction is the stripes' perpendicular, 32.8° off, at
    confidence 0.96. ``footprint_diff_deg``, the angle to the detector footprint's axis, shows
    it; on crossings whose band was measured it stays small."""
    from zebra_gis.geo import angle_diff_undirected
    from zebra_gis.pipeline import FOOTPRINT_DIFF_FLAG_DEG

    res = detect_crossings(osm=OSM, imagery=ORTHO, mode="corridors", bbox=DIAGONAL_HIDDEN_BBOX, crs=None)
    cr = res.layers["crossings"].to_crs(32631)
    truth = gpd.read_file(LABELS, layer="crossings").to_crs(32631)
    t40 = truth[truth["crossing_id"] == 40].iloc[0]
    near = cr[cr.distance(t40.geometry.centroid) < 2.0]
    assert len(near) == 1
    c = near.iloc[0]
    err = float(angle_diff_undirected(c["crossing_bearing_deg"], t40["crossing_bearing_deg"]))
    assert not c["band_measured"] and c["orientation_confidence"] > 0.9 and err > 30.0
    assert c["footprint_diff_deg"] > 30.0 > FOOTPRINT_DIFF_FLAG_DEG
    # the footprint's axis itself is within 6° of the true walking direction
    assert abs(c["footprint_diff_deg"] - err) < 6.0
    measured = cr[cr["band_measured"].astype(bool)]
    assert (measured["footprint_diff_deg"] < 7.0).all()
    assert ((cr["footprint_diff_deg"] >= 0) & (cr["footprint_diff_deg"] <= 45)).all()


def test_footprint_diff_is_on_the_footprints_layer_and_equal_to_the_crossings(result, tmp_path):
    """``footprint_diff_deg`` is written on ``crossing_footprints`` too (it was on ``crossings``
    only), the same number for the same crossing, in memory and in the GeoPackage; and
    ``orient_crossings`` on those footprint polygons gives it against their axes, as the library's
    one computation does for its own bearings."""
    res = result
    cr = res.layers["crossings"].set_index("crossing_id")
    fp = res.layers["crossing_footprints"].set_index("crossing_id")
    assert len(cr) >= 10 and list(fp.index) == list(cr.index)
    np.testing.assert_array_equal(fp["footprint_diff_deg"].to_numpy(), cr["footprint_diff_deg"].to_numpy())
    assert np.isfinite(fp["footprint_diff_deg"]).all()
    assert fp["footprint_diff_deg"].max() < 5.0  # (0.04-3.68 on these 14: none flagged)
    out = write_result(res, tmp_path / "d.gpkg")
    back = pyogrio.read_dataframe(out, layer="crossing_footprints")
    np.testing.assert_allclose(back["footprint_diff_deg"], cr["footprint_diff_deg"].to_numpy(), atol=1e-9)
    # orient_crossings on the written footprints: its own bearings against the same boxes
    from zebra_gis.orientation import _footprint_diff_deg, orient_crossings

    lib = orient_crossings(back[["crossing_id", "geometry"]], ORTHO)
    metric = fp.to_crs(32631)
    want = _footprint_diff_deg(list(metric.geometry), lib["crossing_bearing_deg"].to_numpy(float), metric.crs)
    np.testing.assert_allclose(lib["footprint_diff_deg"], want, atol=1e-6)
    # where both measured the band the two bearings agree, and so do the two differences
    both = (cr["band_measured"].to_numpy(bool) & lib["band_measured"].to_numpy(bool))
    assert both.sum() >= 2
    np.testing.assert_allclose(lib["footprint_diff_deg"].to_numpy()[both],
                               cr["footprint_diff_deg"].to_numpy()[both], atol=1.0)


def test_graphml_of_a_road_name_with_a_control_character_reads_back(result, tmp_path):
    """write_result's GraphML (detect --graphml) wrote a control character of a road name as it
    was (networkx), and the file could not be read back (ParseError: not well-formed): it is U+FFFD
    there now, the GeoPackage keeps the name."""
    import copy

    edited = copy.copy(result)
    edited.layers = dict(result.layers)
    links = result.layers["crossing_links"].copy()
    assert len(links)
    links["road_name"] = "Rue\x01 du Temple"
    edited.layers["crossing_links"] = links
    out = write_result(edited, tmp_path / "out.gpkg", graphml=tmp_path / "ped.graphml")
    G = nx.read_graphml(tmp_path / "ped.graphml")
    assert {d["road_name"] for _, _, d in G.edges(data=True)} == {"Rue\ufffd du Temple"}
    assert set(pyogrio.read_dataframe(out, layer="crossing_links").road_name) == {"Rue\x01 du Temple"}
