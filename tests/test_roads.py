"""Tests of zebra_gis.roads: real osmnx graphs from real OSM fixtures and small generated OSM XML."""

from __future__ import annotations

import bz2
import itertools
import json
import math
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np
import pyproj
import pytest

from zebra_gis import roads as R
from zebra_gis.errors import EmptyAreaError

DATA = Path(__file__).parent / "data"
PARIS = Path(__file__).parent.parent / "sample_data" / "paris_sample.osm.bz2"
MONACO = DATA / "monaco_clip.osm.bz2"
HELSINKI = DATA / "helsinki_clip.osm.bz2"
GEOD = pyproj.Geod(ellps="WGS84")


def write_grid_osm(
    path: Path,
    *,
    n: int = 3,
    spacing_m: float = 100.0,
    lon0: float = 2.36,
    lat0: float = 48.86,
    way_tags: dict[tuple[str, int], dict[str, str]] | None = None,
    extra_xml: str = "",
    overhang_m: float = 0.0,
) -> dict[tuple[int, int], tuple[float, float]]:
    """Write an n x n street grid as OSM XML: ways ("h", row) west-east and ("v", col) south-north.

    Node (i, j) is i*spacing east and j*spacing north of (lon0, lat0), placed with pyproj.Geod.
    With ``overhang_m`` every street goes on that far beyond the grid (dead ends), so the corners
    become 4-way junctions. Returns the node coordinates.
    """
    coords = {}
    lo, hi = (-1, n) if overhang_m else (0, n - 1)
    for i in range(lo, hi + 1):
        for j in range(lo, hi + 1):
            if not (0 <= i < n or 0 <= j < n):  # overhang corners: no node
                continue
            di = i * spacing_m if 0 <= i < n else (-overhang_m if i < 0 else (n - 1) * spacing_m + overhang_m)
            dj = j * spacing_m if 0 <= j < n else (-overhang_m if j < 0 else (n - 1) * spacing_m + overhang_m)
            lon_i, _, _ = GEOD.fwd(lon0, lat0, 90.0, di)
            _, lat_j, _ = GEOD.fwd(lon0, lat0, 0.0, dj)
            coords[(i, j)] = (lon_i, lat_j)
    nid = {k: 1000 + 10 * k[0] + k[1] for k in coords}
    span = range(lo, hi + 1)
    parts = ['<?xml version="1.0" encoding="UTF-8"?>\n<osm version="0.6" generator="test">']
    for k, (lon, lat) in coords.items():
        parts.append(f'<node id="{nid[k]}" lat="{lat:.8f}" lon="{lon:.8f}"/>')
    way_tags = way_tags or {}
    wid = 1
    for j in range(n):  # west-east streets
        tags = {"highway": "residential", "name": f"H{j}"} | way_tags.get(("h", j), {})
        parts.append(f'<way id="{wid}">' + "".join(f'<nd ref="{nid[(i, j)]}"/>' for i in span))
        parts.extend(f'<tag k="{a}" v="{b}"/>' for a, b in tags.items())
        parts.append("</way>")
        wid += 1
    for i in range(n):  # south-north streets
        tags = {"highway": "residential", "name": f"V{i}"} | way_tags.get(("v", i), {})
        parts.append(f'<way id="{wid}">' + "".join(f'<nd ref="{nid[(i, j)]}"/>' for j in span))
        parts.extend(f'<tag k="{a}" v="{b}"/>' for a, b in tags.items())
        parts.append("</way>")
        wid += 1
    parts.append(extra_xml)
    parts.append("</osm>")
    path.write_text("\n".join(parts))
    return coords


@pytest.fixture(scope="module")
def paris() -> R.RoadModel:
    return R.road_model_from_file(PARIS)


@pytest.fixture(scope="module")
def monaco() -> R.RoadModel:
    return R.road_model_from_file(MONACO)


@pytest.fixture(scope="module")
def grid(tmp_path_factory: pytest.TempPathFactory) -> tuple[R.RoadModel, dict]:
    p = tmp_path_factory.mktemp("grid") / "grid.osm"
    # a traffic signal node 5 m east of the centre junction on street H1 (removed by simplification)
    c = write_grid_osm(
        p,
        way_tags={("h", 0): {"width": "7.5 m"}, ("h", 2): {"lanes": "3", "oneway": "yes"}, ("v", 0): {"highway": "primary"}},
    )
    lon, lat, _ = GEOD.fwd(*c[(1, 1)], 90.0, 5.0)
    txt = p.read_text().replace(
        '<way id="2">', f'<node id="5000" lat="{lat:.8f}" lon="{lon:.8f}"><tag k="highway" v="traffic_signals"/></node><way id="2">'
    )
    txt = txt.replace('<nd ref="1011"/><nd ref="1021"/>', '<nd ref="1011"/><nd ref="5000"/><nd ref="1021"/>')
    p.write_text(txt)
    return R.road_model_from_file(p), c


# --- tag parsing -------------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("value", "expected"),
    [("7", 7.0), ("7.5", 7.5), ("7,5", 7.5), ("7 m", 7.0), ("7m", 7.0), ("20 ft", 6.096), ("6'6\"", 1.9812),
     (["8", "9"], 8.0), ("5;6", 5.0), ("wide", None), ("0.2", None), ("300", None), (None, None), (float("nan"), None)],
)
def test_parse_width(value, expected) -> None:
    got = R.parse_width_m(value)
    if expected is None:
        assert got is None
    else:
        assert got == pytest.approx(expected, abs=1e-3)


def test_estimate_width_sources() -> None:
    assert R.estimate_width("residential", "7 m", "4") == (7.0, "osm_width")
    assert R.estimate_width("residential", None, "2") == (2 * R.LANE_WIDTH_M, "lanes")
    assert R.estimate_width("residential", "bad", "2;3") == (3 * R.LANE_WIDTH_M, "lanes")
    assert R.estimate_width("primary", None, None) == (R.DEFAULT_WIDTHS_M["primary"], "default")
    assert R.estimate_width("secondary_link", None, None) == (6.0, "default")
    assert R.estimate_width("weird_class", None, None) == (R.FALLBACK_WIDTH_M, "default")
    table = R.DEFAULT_WIDTHS_M
    assert table["motorway"] > table["primary"] > table["secondary"] > table["tertiary"] > table["residential"]


@pytest.mark.parametrize(
    ("tags", "crossing", "markings", "zebra"),
    [
        ({"crossing": "zebra"}, "uncontrolled", "zebra", True),
        ({"crossing": "uncontrolled", "crossing_ref": "zebra"}, "uncontrolled", "zebra", True),
        ({"crossing_ref": "zebra"}, "uncontrolled", "zebra", True),
        ({"crossing": "marked", "crossing:markings": "zebra"}, "marked", "zebra", True),
        ({"crossing": "traffic_signals", "crossing:markings": "ladder"}, "traffic_signals", "ladder", True),
        ({"crossing": "uncontrolled", "crossing:markings": "yes"}, "uncontrolled", "yes", False),
        ({"crossing": "uncontrolled"}, "uncontrolled", "yes", False),
        ({"crossing": "marked", "crossing:markings": "dashes"}, "marked", "dashes", False),
        ({"crossing": "unmarked"}, "unmarked", "no", False),
        ({"crossing": "traffic_signals"}, "traffic_signals", None, False),
        ({"crossing": "pelican"}, "traffic_signals", None, False),
        ({"crossing_ref": "toucan"}, "traffic_signals", None, False),
        ({"crossing": "island"}, "uncontrolled", None, False),  # an island says nothing of paint
        # an explicit unmarked overrules a zebra crossing_ref beside it
        ({"crossing": "unmarked", "crossing_ref": "zebra"}, "unmarked", "no", False),
        ({"crossing_ref": "zebra", "crossing:markings": "no"}, "uncontrolled", "no", False),
        ({"crossing": "no"}, "no", None, False),
        ({}, "unknown", None, False),
        # the newer scheme: control in crossing:signals
        ({"crossing": "marked", "crossing:signals": "yes", "crossing:markings": "zebra"}, "traffic_signals", "zebra", True),
        ({"crossing": "marked", "crossing:signals": "no"}, "marked", "yes", False),
        ({"crossing:signals": "yes"}, "traffic_signals", None, False),
        ({"crossing": "unmarked", "crossing:signals": "yes"}, "unmarked", "no", False),
    ],
)
def test_normalise_crossing(tags, crossing, markings, zebra) -> None:
    got = R.normalise_crossing({"highway": "crossing", **tags})
    assert got["crossing"] == crossing
    assert got["crossing_markings"] == markings
    assert got["zebra"] is zebra


# --- roads -------------------------------------------------------------------------------------


def test_roads_are_undirected_and_complete(paris: R.RoadModel) -> None:
    G = paris.graph
    roads = paris.roads
    assert roads.crs == paris.crs and not paris.crs.is_geographic
    assert "UTM zone 31N" in paris.crs.name
    # independent count: oneway edges once, two-way pairs (u->v and v->u of one way) once; two
    # oneway routes between the same nodes (Rue Réaumur one way, three streets back) are two roads
    directed = G.number_of_edges()
    pairs = sum(1 for u, v, k, d in G.edges(keys=True, data=True) if u != v and G.has_edge(v, u) and any(
        str(e.get("osmid")) == str(d.get("osmid")) and abs(e["length"] - d["length"]) < 0.5
        for e in G[v][u].values()))
    assert len(roads) == directed - pairs // 2
    keys = {(min(u, v), max(u, v), o, round(length, 1)) for u, v, o, length in zip(roads.u, roads.v, roads.osmid, roads.length_m, strict=True)}
    assert len(keys) == len(roads)
    assert roads["edge_id"].is_unique
    assert roads.geom_type.eq("LineString").all()
    # length is the WGS84 geodesic length; the UTM grid length differs by the scale factor (~0.9996)
    assert np.allclose(roads.length_m * 0.9996, roads.length, rtol=2e-4)
    lonlat = roads.to_crs(4326)
    assert np.allclose(roads.length_m, [GEOD.geometry_length(g) for g in lonlat.geometry], rtol=1e-9)
    assert roads["highway"].map(type).eq(str).all()
    assert roads["oneway"].map(type).eq(bool).all()
    assert roads["lanes"].dtype == float
    assert set(roads["width_source"]) <= {"osm_width", "osm_width_lanes", "lanes", "default"}


def test_road_bearings_match_geod(monaco: R.RoadModel) -> None:
    roads = monaco.roads.to_crs(4326)
    start = np.array([g.coords[0] for g in roads.geometry])
    end = np.array([g.coords[-1] for g in roads.geometry])
    az, _, _ = GEOD.inv(start[:, 0], start[:, 1], end[:, 0], end[:, 1])
    expected = np.mod(az, 180.0)
    got = monaco.roads["bearing_deg"].to_numpy()
    diff = np.abs(got - expected)
    diff = np.minimum(diff, 180 - diff)
    ok = ~np.isnan(got)
    assert ok.sum() > 0.95 * len(got)
    assert diff[ok].max() < 1e-6
    assert ((got[ok] >= 0) & (got[ok] < 180)).all()


def test_grid_widths_bearings_and_directions(grid) -> None:
    model, _ = grid
    # the four corners have 2 streets, but simplification keeps them apart: their class, width or
    # lanes differ (merged, H0's 7.5 m became the width of the primary V0's corner segment too)
    assert len(model.roads) == 12
    single = model.roads["osm_way_ids"].map(len) == 1
    assert single.all()
    roads = model.roads
    by_name = roads.groupby("name")
    # width from OSM "7.5 m", from lanes 3 x 3 m, from the class table
    h0 = model.roads[model.roads["osm_way_ids"].map(lambda ids: ids[0] == 1)]
    assert len(h0) == 2 and set(h0["width_m"]) == {7.5} and set(h0["width_source"]) == {"osm_width"}
    assert set(by_name.get_group("H2")["width_m"]) == {9.0}
    assert set(by_name.get_group("H2")["width_source"]) == {"lanes"}
    assert by_name.get_group("H2")["oneway"].all()
    assert not by_name.get_group("H1")["oneway"].any()
    assert set(by_name.get_group("V0")["width_m"]) == {R.DEFAULT_WIDTHS_M["primary"]}
    assert set(by_name.get_group("V1")["width_m"]) == {R.DEFAULT_WIDTHS_M["residential"]}
    # a north-south street has bearing ~0 (true north), an east-west one ~90
    ns = roads[roads["name"].str.startswith("V")]["bearing_deg"].to_numpy()
    ew = roads[roads["name"].str.startswith("H")]["bearing_deg"].to_numpy()
    assert np.all(np.minimum(ns, 180 - ns) < 0.01)
    assert np.all(np.abs(ew - 90) < 0.05)
    # single segments are 100 m (H1 was split by the signal node, simplification re-merged it)
    assert np.allclose(roads["length_m"], 100.0, atol=0.05)


# --- intersections -----------------------------------------------------------------------------


def test_grid_intersections(grid) -> None:
    model, coords = grid
    inter = model.intersections
    assert len(inter) == 5  # centre (4 arms) + 4 T-junctions; corners have 2 streets
    assert sorted(inter["street_count"]) == [3, 3, 3, 3, 4]
    centre = inter[inter["street_count"] == 4].iloc[0]
    assert np.allclose(centre["approach_bearings_deg"], [0, 90, 180, 270], atol=0.1)
    assert centre["highway_classes"] == ["residential"]
    assert centre["traffic_signals"]  # signal node 5 m away, within 1.5 x tolerance
    assert inter["traffic_signals"].sum() == 1
    # V0 is primary: its T-junction only (H0's T-junction has no primary arm: its corner segment
    # is no longer merged with V0's)
    west = inter[[("primary" in h) for h in inter["highway_classes"]]]
    assert sorted(n for ids in west["osm_node_ids"] for n in ids) == [1001]
    assert all(h == ["primary", "residential"] for h in west["highway_classes"])
    # positions: the centre lies on node (1, 1)
    lon, lat = pyproj.Transformer.from_crs(model.crs, 4326, always_xy=True).transform(centre.geometry.x, centre.geometry.y)
    _, _, d = GEOD.inv(lon, lat, *coords[(1, 1)])
    assert d < 0.01


def test_intersections_on_real_data(paris: R.RoadModel, monaco: R.RoadModel) -> None:
    for model in (paris, monaco):
        inter = model.intersections
        assert len(inter) > 20
        assert (inter["street_count"] >= 3).all()
        assert (inter["approach_bearings_deg"].map(len) == inter["street_count"]).all()
        for b in inter["approach_bearings_deg"]:
            assert b == sorted(b) and all(0 <= x < 360 for x in b)
        assert inter["intersection_id"].is_unique
        assert inter["osm_node_ids"].map(len).min() >= 1
        assert inter.geom_type.eq("Point").all()
    # Paris has signalised junctions mapped
    assert paris.intersections["traffic_signals"].sum() > 5


def test_tolerance_merges_more(monaco: R.RoadModel) -> None:
    few = R.intersections_from_graph(monaco.graph, tolerance_m=20)
    many = R.intersections_from_graph(monaco.graph, tolerance_m=2)
    assert few["osm_node_ids"].map(len).mean() > many["osm_node_ids"].map(len).mean()


# --- crossings ---------------------------------------------------------------------------------


def _raw_crossings(path: Path) -> tuple[int, int, int]:
    with bz2.open(path, "rb") as fh:
        root = ET.parse(fh).getroot()
    nodes = ways = zebra = 0
    for n in root.iter("node"):
        tags = {t.get("k"): t.get("v") for t in n.iter("tag")}
        # highway=crossing, or crossing=* on another node (a signal node with crossing=traffic_signals)
        if tags.get("highway") == "crossing" or (
            tags.get("railway") not in ("crossing", "level_crossing")
            and (tags.get("crossing") not in (None, "no", "informal") or "crossing_ref" in tags)
        ):
            nodes += 1
            zebra += (
                tags.get("crossing") == "zebra"
                or tags.get("crossing_ref") in ("zebra", "tiger")
                or tags.get("crossing:markings", "").startswith(("zebra", "ladder"))
            )
    for w in root.iter("way"):
        tags = {t.get("k"): t.get("v") for t in w.iter("tag")}
        if any(tags.get(k) == "crossing" for k in ("footway", "cycleway", "path")):
            ways += 1
            zebra += (
                tags.get("crossing") == "zebra"
                or tags.get("crossing_ref") in ("zebra", "tiger")
                or tags.get("crossing:markings", "").startswith(("zebra", "ladder"))
            )
    return nodes, ways, zebra


@pytest.mark.parametrize("which", ["paris", "monaco"])
def test_crossing_counts_match_raw_xml(which, paris, monaco) -> None:
    model, path = (paris, PARIS) if which == "paris" else (monaco, MONACO)
    nodes, ways, zebra = _raw_crossings(path)
    cr = model.osm_crossings
    assert (cr["osm_type"] == "node").sum() == nodes > 100
    assert (cr["osm_type"] == "way").sum() == ways
    assert cr["zebra"].sum() == zebra > 50
    assert cr.crs == model.crs
    assert set(cr["crossing"]) <= {"uncontrolled", "traffic_signals", "marked", "unmarked", "no", "unknown"}
    tags = cr["tags"].map(json.loads)
    assert (tags.map(lambda t: t.get("highway") == "crossing" or "crossing" in t or "crossing_ref" in t)
            | (cr["osm_type"] == "way")).all()
    if which == "paris":  # the sample maps 12 crossings on its signal nodes (crossing=traffic_signals)
        on_signals = tags.map(lambda t: t.get("highway") == "traffic_signals")
        assert on_signals.sum() == 12 and (cr.loc[on_signals, "crossing"] == "traffic_signals").all()


def test_crossing_ways_walking_bearing(monaco: R.RoadModel) -> None:
    cr = monaco.osm_crossings
    ways = cr[cr["osm_type"] == "way"].to_crs(4326)
    assert len(ways) > 10 and ways.geom_type.eq("LineString").all()
    for geom, b in zip(ways.geometry, ways["bearing_deg"], strict=True):
        (x0, y0), (x1, y1) = geom.coords[0], geom.coords[-1]
        az, _, _ = GEOD.inv(x0, y0, x1, y1)
        assert math.isclose(b, az % 180, abs_tol=1e-6)
    assert cr.loc[cr["osm_type"] == "node", "bearing_deg"].isna().all()


def test_crossings_from_file_bbox_and_crs() -> None:
    allc = R.crossings_from_file(MONACO)
    assert allc.crs.to_epsg() == 4326
    some = R.crossings_from_file(MONACO, bbox=(7.420, 43.731, 7.423, 43.733), crs=32632)
    assert 0 < len(some) < len(allc)
    assert some.crs.to_epsg() == 32632


def test_model_stats_and_repair(paris: R.RoadModel) -> None:
    m = R.road_model_from_file(HELSINKI)
    s = m.stats
    assert s["osm_ways_trimmed"] > 0 and s["roads"] == len(m.roads)
    assert s["osm_ways_split"] > 0 and (m.roads["osmid"] > 0).all()  # split pieces map to their way id
    assert s["intersections"] == len(m.intersections) and s["blocks"] == len(m.blocks)
    assert s["tram_roads"] > 0  # Helsinki's trams run on separately mapped tracks along streets
    assert paris.stats["osm_crossings"] == len(paris.osm_crossings)


def test_road_model_bbox_outside_and_from_graph(paris: R.RoadModel) -> None:
    with pytest.raises(EmptyAreaError):
        R.road_model_from_file(PARIS, bbox=(3.0, 49.0, 3.01, 49.01))
    again = R.road_model_from_graph(paris.graph, crossings=paris.osm_crossings.to_crs(4326))
    assert len(again.roads) == len(paris.roads)
    assert len(again.intersections) == len(paris.intersections)
    assert again.osm_crossings.crs == again.crs
    with pytest.raises(Exception):  # noqa: B017 - frozen dataclass
        paris.roads = None  # type: ignore[misc]


def test_progress_and_cancel() -> None:
    from zebra_gis.errors import Cancelled

    calls = []
    R.road_model_from_file(PARIS, progress=lambda d, t, m: calls.append((d, t, m)))
    assert len(calls) >= 4 and any("intersections" in m for *_, m in calls)
    with pytest.raises(Cancelled):
        R.road_model_from_file(PARIS, progress=lambda d, t, m: "blocks" not in m)


def test_a_graph_in_web_mercator_is_projected_to_utm_before_the_model_is_built():
    """osmnx's project_graph(G, to_crs="EPSG:3857") gave the model's intersections merged with the
    tolerance in inflated metres, then a CRSError from the blocks; now the graph goes to its UTM
    zone first and the model is the one of the lon/lat graph."""
    import osmnx as ox

    from zebra_gis.osm import read_osm

    sample = Path(__file__).resolve().parent.parent / "sample_data" / "paris_sample.osm.bz2"
    G = read_osm(sample, bbox=(2.3622, 48.8609, 2.3649, 48.8623)).graph(network="drive", retain_all=True)
    a = R.road_model_from_graph(G)
    b = R.road_model_from_graph(ox.project_graph(G, to_crs="EPSG:3857"))
    assert b.crs.to_epsg() == a.crs.to_epsg() == 32631
    assert (len(b.roads), len(b.intersections), len(b.blocks)) == (len(a.roads), len(a.intersections), len(a.blocks))
    assert abs(b.blocks.area.sum() - a.blocks.area.sum()) < 1.0


def test_tunnels_and_covered_ways_are_out_of_the_road_model() -> None:
    """Monaco's tunnels run under its blocks: left out (the default), they no longer cut the surface
    blocks apart (the clip: 61 blocks, 91 with them), get no intersections, and no road of the model
    is a tunnel way; hidden=True keeps them."""
    from zebra_gis.osm import hidden_way

    assert hidden_way({"highway": "primary", "tunnel": "yes"}) and hidden_way({"tunnel": "building_passage"})
    assert hidden_way({"covered": "yes"}) and not hidden_way({"layer": "-1"})  # a cutting is open to the sky
    assert not hidden_way({"highway": "primary", "tunnel": "no", "bridge": "yes"})
    out = R.road_model_from_file(MONACO)
    kept = R.road_model_from_file(MONACO, hidden=True)
    assert len(kept.roads) - len(out.roads) >= 20 and len(kept.blocks) - len(out.blocks) >= 20
    assert len(out.intersections) < len(kept.intersections)
    import osmium

    tunnels = {w.id for w in osmium.FileProcessor(str(MONACO), osmium.osm.WAY)
               if "highway" in w.tags and hidden_way({t.k: t.v for t in w.tags})}

    def way_ids(model) -> set[int]:
        return {int(i) for ids in model.roads["osm_way_ids"] for i in (json.loads(ids) if isinstance(ids, str) else ids)}

    assert tunnels & way_ids(kept) and not tunnels & way_ids(out)
    assert out.stats["hidden_ways"] == "left out" and kept.stats["hidden_ways"] == "kept"


# --- real-world shapes of OSM input (audit) -----------------------------------------------------


def test_other_ways_far_from_the_streets_do_not_make_the_data_edge(tmp_path: Path) -> None:
    """The blocks at the data edge close at the extent of the street data, not of every node: a
    maritime border 5 km out to sea (Monaco's reaches 20 km) made one block of 209 km² of sea."""
    p = tmp_path / "coast.osm"
    far = [GEOD.fwd(2.36, 48.86, az, 5000.0)[:2] for az in (150.0, 210.0)]
    border = "".join(f'<node id="{90 + k}" lat="{lat:.7f}" lon="{lon:.7f}"/>' for k, (lon, lat) in enumerate(far))
    border += ('<way id="900"><nd ref="90"/><nd ref="91"/><tag k="boundary" v="administrative"/>'
               '<tag k="maritime" v="yes"/></way>')
    write_grid_osm(p, extra_xml=border, overhang_m=40.0)
    coast = R.road_model_from_file(p)
    plain = tmp_path / "plain.osm"
    write_grid_osm(plain, overhang_m=40.0)
    streets = R.road_model_from_file(plain)
    assert len(coast.blocks) == len(streets.blocks) == 16  # 4 inner + 12 between the dead ends and the edge
    assert coast.blocks.area.sum() == pytest.approx(streets.blocks.area.sum(), rel=1e-6)
    assert coast.blocks.area.max() < 0.1e6  # within the streets' 280 m square, not kilometres of sea


def test_a_roundabout_alone_and_a_network_shorter_than_the_tolerance_load(tmp_path: Path) -> None:
    """osmnx's simplification drops a ring with no other street (a roundabout whose arms a clip cut
    off): it is kept. A network whose every street is within the consolidation tolerance has no
    intersection (it raised osmnx's "Graph contains no edges")."""
    ring = [GEOD.fwd(2.36, 48.86, az, 15.0)[:2] for az in range(0, 360, 45)]
    nodes = "".join(f'<node id="{k + 1}" lat="{lat:.7f}" lon="{lon:.7f}"/>' for k, (lon, lat) in enumerate(ring))
    refs = "".join(f'<nd ref="{k + 1}"/>' for k in range(8)) + '<nd ref="1"/>'
    p = tmp_path / "ring.osm"
    p.write_text(f'<?xml version="1.0" encoding="UTF-8"?>\n<osm version="0.6" generator="test">{nodes}'
                 f'<way id="10">{refs}<tag k="highway" v="primary"/><tag k="junction" v="roundabout"/></way></osm>')
    m = R.road_model_from_file(p)
    assert m.roads.length_m.sum() == pytest.approx(2 * math.pi * 15.0, rel=0.03)
    assert len(m.intersections) == 0
    short = tmp_path / "short.osm"
    short.write_text('<?xml version="1.0" encoding="UTF-8"?>\n<osm version="0.6" generator="test">'
                     '<node id="1" lat="48.86" lon="2.36"/><node id="2" lat="48.86" lon="2.36015"/>'
                     '<way id="10"><nd ref="1"/><nd ref="2"/><tag k="highway" v="residential"/></way></osm>')
    s = R.road_model_from_file(short)
    assert len(s.roads) == 1 and s.roads.length_m.iloc[0] == pytest.approx(11.0, abs=0.1)
    assert len(s.intersections) == 0 and list(s.intersections.columns)[:2] == ["intersection_id", "street_count"]


def test_the_road_model_does_not_depend_on_python_s_string_hashing() -> None:
    """A segment merged from two ways (unclassified + residential) took either class, and so a
    width of 6.5 or 6.0 m, by the process's hash seed (osmnx builds the lists from sets): synth
    renders and blocks differed from run to run. The widest class now wins, lists are sorted."""
    import os
    import subprocess
    import sys

    code = ("from zebra_gis.roads import road_model_from_file\n"
            f"m = road_model_from_file({str(MONACO)!r})\n"
            "r = m.roads\n"
            "print(list(r.highway), [round(w, 3) for w in r.width_m], list(r.name.fillna('')), "
            "round(float(m.blocks.area.sum()), 3))\n")
    outs = set()
    for seed in ("1", "2", "3", "4"):
        r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300,
                           env={**os.environ, "PYTHONHASHSEED": seed})
        assert r.returncode == 0, r.stderr
        outs.add(r.stdout)
    assert len(outs) == 1


def test_a_segment_has_the_width_of_its_own_ways_whatever_the_clip() -> None:
    """Simplification no longer merges ways whose class, width or lanes differ: on Mannerheimintie
    (Helsinki) a 2-lane way merged into a 3-lane street was 9 m wide with one clip and 12 m with a
    smaller one (the widest lanes of a longer merge); each way now has its own width in every clip,
    and ``width:lanes`` (3.5|3.5|2.5) counts when there is no ``width``."""
    assert R.parse_width_lanes("3.5|3.5|2.5") == pytest.approx(9.5)
    assert R.parse_width_lanes(["bad", "3|3"]) == pytest.approx(6.0)
    assert R.parse_width_lanes("3.5||3") is None and R.parse_width_lanes("none") is None
    assert R.parse_width_lanes("30|30|30") is None  # 90 m: implausible
    assert R.estimate_width("primary", None, "3", width_lanes="3.5|3.5|2.5") == (9.5, "osm_width_lanes")
    assert R.estimate_width("primary", "8", "3", width_lanes="3.5|3.5|2.5") == (8.0, "osm_width")

    def width_by_way(model: R.RoadModel) -> dict[int, set[float]]:
        out: dict[int, set[float]] = {}
        for ids, w in zip(model.roads.osm_way_ids, model.roads.width_m, strict=True):
            for i in ids:
                out.setdefault(int(i), set()).add(round(float(w), 3))
        return out

    whole = width_by_way(R.road_model_from_file(HELSINKI))
    small = width_by_way(R.road_model_from_file(HELSINKI, bbox=(24.9380, 60.1668, 24.9434, 60.1695)))
    shared = set(whole) & set(small)
    assert len(shared) > 20
    assert all(len(whole[i]) == 1 for i in whole)  # one width per way
    assert {i for i in shared if whole[i] != small[i]} == set()
    assert whole[81796302] == {6.0} and whole[217189185] == {9.5}  # lanes=2; width:lanes


# --- cases found by mutation testing (thirty-third session): each fails on a plausible slip


def test_parse_lanes_takes_the_most_of_merged_ways_and_keeps_its_range():
    """The largest of merged ways' values counts;
    the accepted range is [0.5, 20]."""
    from zebra_gis import roads as R

    assert R.parse_lanes(["2", "3"]) == 3.0 and R.parse_lanes(["bad", "2"]) == 2.0
    assert R.parse_lanes("0.5") == 0.5 and R.parse_lanes("0.4") is None
    assert R.parse_lanes("20") == 20.0 and R.parse_lanes("21") is None
    assert R.estimate_width("residential", None, ["2", "4"]) == (4 * R.LANE_WIDTH_M, "lanes")


@pytest.mark.parametrize(("value", "expected"),
                         [('240"', 6.096), ("60", 60.0), ("50 m", 50.0), ("60.5", None), ("1", 1.0), ("0.9", None)])
def test_parse_width_inches_and_the_plausible_range_edges(value, expected):
    """240 inches is 6.096 m; widths in
    [1, 60] m are kept."""
    from zebra_gis import roads as R

    got = R.parse_width_m(value)
    assert got is None if expected is None else got == pytest.approx(expected, abs=1e-3)


def test_width_lanes_total_up_to_60_m_is_kept():
    """A width:lanes total is implausible only above 60 m."""
    from zebra_gis import roads as R

    assert R.parse_width_lanes("12|12|12") == pytest.approx(36.0)
    assert R.parse_width_lanes("20|20|20") == pytest.approx(60.0)
    assert R.parse_width_lanes("20|20|20.5") is None


def test_segments_of_several_ways_say_which_part_is_which_way(paris):
    """A segment may join ways of different names (a name change ends no segment): its ``name`` is
    one of theirs, its ``osmid`` the first way id. ``osm_way_pieces`` says which vertices are which
    way, and :func:`ways_at` gives each point its own way: the sample's OSM crossing nodes on its
    one such segment (Rue des Vertus + Rue au Maire + Rue Volta) get the way that holds them, 5 of
    5, where the segment's ``osmid`` is that way for 1 and its ``name`` that way's name for 2."""
    import geopandas as gpd
    import osmnx as ox

    from zebra_gis.osm import read_osm

    rd = paris.roads
    for pieces, g, ids in zip(rd.osm_way_pieces, rd.geometry, rd.osm_way_ids, strict=True):  # contiguous, end to end
        assert pieces[0][1] == 0 and pieces[-1][2] == len(g.coords) - 1 and {p[0] for p in pieces} == set(ids)
        assert all(a[2] == b[1] for a, b in itertools.pairwise(pieces))
    multi = rd[rd.osm_way_ids.map(len) > 1]
    assert len(multi) == 1 and multi.name.iloc[0] == "Rue Volta" and multi.osmid.iloc[0] == 4574306
    assert multi.osm_way_pieces.iloc[0] == [[26443111, 0, 4, "Rue des Vertus"], [4574306, 4, 11, "Rue au Maire"],
                                            [26443114, 11, 16, "Rue Volta"]]
    e = int(multi.edge_id.iloc[0])
    data = read_osm(PARIS)
    holds: dict[int, set[int]] = {}
    for wid, (nodes, _) in data.ways.items():
        for n in nodes:
            holds.setdefault(n, set()).add(data.split_from.get(wid, wid))
    cr = paris.osm_crossings[paris.osm_crossings.osm_type == "node"]
    _, j = rd.sindex.nearest(cr.geometry.values, return_all=False)
    on = cr[(rd.edge_id.to_numpy()[j] == e) & [bool(holds.get(int(i), set()) & set(multi.osm_way_ids.iloc[0]))
                                               for i in cr.osm_id]]
    assert len(on) == 5
    truth = [holds[int(i)] for i in on.osm_id]
    names = {w: data.ways[w][1].get("name") for w in multi.osm_way_ids.iloc[0]}
    way, name = R.ways_at(rd, np.full(len(on), e), on.geometry)
    assert [w in t for w, t in zip(way, truth, strict=True)] == [True] * 5
    assert [nm == names[w] for w, nm in zip(way, name, strict=True)] == [True] * 5
    assert sum(4574306 in t for t in truth) == 1 and sum("Rue Volta" in {names[w] for w in t} for t in truth) == 2
    # as a GeoPackage gives the lists (JSON text), in another CRS: the same
    as_text = rd.assign(osm_way_pieces=rd.osm_way_pieces.map(json.dumps), osm_way_ids=rd.osm_way_ids.map(json.dumps))
    way2, name2 = R.ways_at(as_text, np.full(len(on), e), on.geometry.to_crs(4326))
    assert way2.tolist() == way.tolist() and name2.tolist() == name.tolist()
    # no segment: -1 and no name
    w3, n3 = R.ways_at(rd, np.array([-1]), gpd.GeoSeries(on.geometry.iloc[:1].values, crs=rd.crs))
    assert w3.tolist() == [-1] and n3.tolist() == [""]
    # a graph simplified by osmnx itself records no pieces: the way of a point on a segment of
    # several ways is not known (-1, no name), not the first way's
    G0 = data.graph(network="drive", simplify=False, retain_all=True)
    plain = R.roads_from_graph(ox.simplify_graph(G0, remove_rings=False, edge_attrs_differ=["highway", "lanes"]))
    several = plain.osm_way_ids.map(len) > 1
    assert several.any() and (plain.osm_way_pieces[several].map(len) == 0).all()
    p = plain[several & plain.osm_way_ids.map(lambda ids: 4574306 in ids)]
    w4, n4 = R.ways_at(p, p.edge_id.to_numpy(), p.geometry.interpolate(0.5, normalized=True))
    assert w4.tolist() == [-1] and n4.tolist() == [""]


# --- the edge of the data: bbox clips and clipped files ------------------------------------------

#: the QGIS user's bbox: it cuts Lönnrotinkatu 10.6 m west of its junction with Mannerheimintie's
#: two carriageways and Pohjoisesplanadi (Helsinki); the rest of the street (way 62212736) is left out
_HELSINKI_CUT = (24.9380, 60.1675, 24.9434, 60.1702)
_JUNCTION = [317703803, 317703805, 1372470119]


def _junction(model: R.RoadModel):
    rows = model.intersections[model.intersections["osm_node_ids"].map(lambda ids: 317703803 in ids)]
    assert len(rows) == 1
    return rows.iloc[0]


def test_a_street_the_bbox_cuts_next_to_a_junction_is_an_arm_of_it_not_a_node_merged_into_it() -> None:
    clip = R.road_model_from_file(HELSINKI, bbox=_HELSINKI_CUT)
    full = R.road_model_from_file(HELSINKI)
    c, f = _junction(clip), _junction(full)
    # before: the cut end 292725458 merged into the junction, moving it 5.4 m: 5 arms, the cut
    # street lost, and three arms at 67.0 degrees (the line from the moved centre to 317703803)
    assert c["osm_node_ids"] == f["osm_node_ids"] == _JUNCTION
    assert c["street_count"] == f["street_count"] == 6
    assert c.geometry.distance(f.geometry) < 0.01
    # each arm points the way its street goes from the node it leaves: Pohjoisesplanadi east,
    # both carriageways of Mannerheimintie south-east and north-west, Lönnrotinkatu south-west
    # (before, without a bbox too: 44.3, 70.8, 88.7, 227.0, 246.9, 267.2)
    assert np.allclose(f["approach_bearings_deg"], [76.2, 142.5, 143.0, 237.9, 322.2, 323.3], atol=0.1)
    # the cut street's arm is its 10.6 m stub (its end, not 15 m along): flagged
    assert np.allclose(c["approach_bearings_deg"], [76.2, 142.5, 143.0, 239.0, 322.2, 323.3], atol=0.1)
    assert c["at_data_edge"] and not f["at_data_edge"]
    assert R.intersections_from_graph(full.graph).columns[-2:].tolist() == ["at_data_edge", "geometry"]


def test_no_two_arms_of_an_intersection_share_a_bearing() -> None:
    # the arms of a junction merged from several nodes were measured from the cluster's centre
    # along osmnx's straight link to each node: where that link is longer than the 15 m sample,
    # every arm leaving that node had the link's bearing (Helsinki: Mannerheimintie / Bulevardi,
    # two arms at 61.8 degrees)
    for path in (HELSINKI, PARIS, MONACO):
        model = R.road_model_from_file(path)
        gaps = [np.diff(sorted(b) + [sorted(b)[0] + 360]).min() for b in model.intersections["approach_bearings_deg"]]
        assert min(gaps) > 0.2, path.name  # the closest: two parallel one-way carriageways
    # a stub cut within 15 m of the data edge still has its own bearing, not the link's
    clip = R.road_model_from_file(HELSINKI, bbox=_HELSINKI_CUT)
    assert all(len({round(x, 1) for x in b}) == len(b) for b in clip.intersections["approach_bearings_deg"])


def test_only_intersections_at_the_data_edge_differ_from_the_unclipped_ones() -> None:
    bbox = (2.3578, 48.8587, 2.3668, 48.8619)  # Paris sample: cuts the streets around the Rue au Maire
    clip = R.road_model_from_file(PARIS, bbox=bbox)
    full = R.road_model_from_file(PARIS)
    ref = {tuple(r.osm_node_ids): r for r in full.intersections.itertuples()}
    inter = clip.intersections
    assert len(inter) == 21 and inter["street_count"].sum() == 73
    flagged = inter[inter["at_data_edge"]]
    # 26401983: a street leaving it is left out (3 arms of 4); 178888999 lies on
    # the run-on of a complete way, its cross street left out (no such junction in the full data)
    assert sorted(n for ids in flagged["osm_node_ids"] for n in ids) == [26401983, 178888999]
    assert ref[(26401983,)].street_count == 4 and (178888999,) not in ref
    box = R.extent_polygon(bbox, clip.crs)
    assert not flagged.within(box).any()
    for r in inter[~inter["at_data_edge"]].itertuples():  # the rest: as without the bbox
        f = ref[tuple(r.osm_node_ids)]
        assert r.street_count == f.street_count
        assert np.allclose(r.approach_bearings_deg, f.approach_bearings_deg, atol=0.01)
        assert r.geometry.distance(f.geometry) < 0.01
    assert not full.intersections["at_data_edge"].any() and not full.roads["at_data_edge"].any()
    # roads: the 13 ending where the bbox cut a street; every segment that differs from the
    # unclipped model's (a complete way ending beyond the box) is among them
    roads = clip.roads
    assert int(roads["at_data_edge"].sum()) == 13
    seg = {(min(r.u, r.v), max(r.u, r.v), r.osmid): r.length_m for r in full.roads.itertuples()}
    differ = [abs(seg.get((min(r.u, r.v), max(r.u, r.v), r.osmid), -1.0) - r.length_m) > 0.01 for r in roads.itertuples()]
    assert sum(differ) == 4 and roads["at_data_edge"][differ].all()


def test_a_segment_through_a_junction_whose_cross_street_the_bbox_left_out_is_at_the_data_edge() -> None:
    """A street running on beyond the bbox through a junction whose cross street touches the bbox
    nowhere: the junction node is cut (the cross street left out) but simplification removed it,
    so the segment runs through it (Rue Vieille du Temple, 227.6 m, where the full data has
    segments ending at that junction). Only its ends were checked: 3 such segments were not flagged."""
    bbox = (2.358, 48.861, 2.364, 48.865)
    clip = R.road_model_from_file(PARIS, bbox=bbox)
    full = R.road_model_from_file(PARIS)
    roads = clip.roads
    assert len(roads) == 68 and int(roads["at_data_edge"].sum()) == 22  # 19 before
    through = {frozenset(p) for p in ((26401951, 26401067), (26401935, 26401946), (338481508, 26401959))}
    picked = roads[[frozenset((u, v)) in through for u, v in zip(roads["u"], roads["v"], strict=True)]]
    assert len(picked) == 3 and picked["at_data_edge"].all()
    assert round(float(picked[picked["name"] == "Rue Vieille du Temple"]["length_m"].max()), 1) == 227.6
    cut = clip.graph.graph["zebra_gis_cut_nodes"]
    assert all(n in cut for n in (26401071, 26402043, 178888999))  # the junctions inside them
    pairs = {frozenset((u, v)) for u, v in zip(full.roads["u"], full.roads["v"], strict=True)}
    assert not any(p in pairs for p in through)  # the full data's segments end at those junctions
    # every segment the full data does not have (other ends) is flagged
    absent = [frozenset((u, v)) not in pairs for u, v in zip(roads["u"], roads["v"], strict=True)]
    assert sum(absent) > 3 and roads["at_data_edge"][absent].all()


def test_ways_at_takes_a_missing_edge_id_for_none(paris):
    """A missing ``road_edge_id`` (NaN: a crossings layer appended from another run's, read back as
    float) raised ``ValueError: cannot convert float NaN to integer``; it is no segment: -1, no name."""
    rd = paris.roads
    one = rd[rd.osm_way_pieces.map(len) == 1].iloc[:2]
    pts = one.geometry.interpolate(0.5, normalized=True)
    way, name = R.ways_at(rd, np.array([np.nan, float(one.edge_id.iloc[1])]), pts)
    assert way.tolist() == [-1, one.osm_way_pieces.iloc[1][0][0]]
    assert name.tolist() == ["", one.osm_way_pieces.iloc[1][0][3] or ""]


def test_a_graph_saved_to_graphml_and_read_back_keeps_its_data_edge(tmp_path: Path) -> None:
    # osmnx writes the graph's dicts (zebra_gis_cut_nodes, zebra_gis_split_from) as their str:
    # read back, the cut nodes were ignored (the cut end 292725458 of Lönnrotinkatu merged into
    # the junction again: 20 arms instead of 21, no intersection at_data_edge) and
    # roads_from_graph failed ('str' object has no attribute 'get')
    import osmnx as ox

    clip = R.road_model_from_file(HELSINKI, bbox=_HELSINKI_CUT)
    path = tmp_path / "streets.graphml"
    ox.save_graphml(clip.graph, path)
    G = ox.load_graphml(path)
    assert isinstance(G.graph["zebra_gis_cut_nodes"], str)
    a, b = R.intersections_from_graph(clip.graph), R.intersections_from_graph(G)
    assert (len(b), int(b["street_count"].sum()), int(b["at_data_edge"].sum())) == (len(a), 21, 1) == (4, 21, 1)
    assert b["osm_node_ids"].tolist() == a["osm_node_ids"].tolist()
    assert [317703803, 317703805, 1372470119] in b["osm_node_ids"].tolist()
    ra, rb = R.roads_from_graph(clip.graph), R.roads_from_graph(G)
    assert int(rb["at_data_edge"].sum()) == int(ra["at_data_edge"].sum()) == 13
    assert rb["osm_way_ids"].tolist() == ra["osm_way_ids"].tolist()


@pytest.mark.parametrize(("value", "metres"), [("20'", 6.096), ("20 ft", 6.096), ("20 feet", 6.096), ('6\'6"', 1.9812)])
def test_parse_width_in_feet_with_the_foot_mark(value, metres):
    """``20'`` (the foot mark, as US mappers write it) is 20 feet, 6.096 m, not 20 m."""
    assert R.parse_width_m(value) == pytest.approx(metres)


def test_widths_of_classes_without_a_table_entry_are_the_documented_6_m():
    """docs/road_model.md's table: other classes (and no class) 6 m, a lane 3 m."""
    assert R.estimate_width("weird_class", None, None) == (6.0, "default")
    assert R.estimate_width(None) == (6.0, "default")
    assert R.estimate_width("residential", None, "3") == (9.0, "lanes")


def test_crossing_informal_overrules_a_zebra_crossing_ref_beside_it():
    """crossing=informal (a place people cross, no paint) with crossing_ref=zebra: the explicit
    tag wins, as for unmarked and no: unmarked, markings "no", not a zebra."""
    got = R.normalise_crossing({"crossing": "informal", "crossing_ref": "zebra"})
    assert got == {"crossing": "unmarked", "crossing_markings": "no", "crossing_ref": "zebra", "zebra": False}


def test_bearings_a_hair_west_of_north_fold_to_0_not_180_or_360():
    """A line 1e-12 deg of longitude west of due north has an azimuth of -3.8e-11 deg: folded it
    is 0 (in [0, 180) / [0, 360)), not 180 or 360; one a hair east of due south is 0 undirected."""
    und = R.geodesic_bearings([2.0, 2.0], [48.0, 49.0], [2.0 - 1e-12, 2.0 + 1e-12], [49.0, 48.0])
    assert und.tolist() == [0.0, 0.0]
    directed = R.geodesic_bearings(2.0, 48.0, 2.0 - 1e-12, 49.0, undirected=False)
    assert directed.tolist() == [0.0]


def test_crossing_no_or_informal_alone_does_not_make_a_node_a_crossing():
    """crossing=no / informal without highway=crossing is a mapper's "no crossing here", not a
    crossing node; with highway=crossing the node is one (its value read by normalise_crossing)."""
    assert not R.is_crossing_node({"crossing": "informal"}) and not R.is_crossing_node({"crossing": "no"})
    assert R.is_crossing_node({"crossing": "uncontrolled"}) and R.is_crossing_node({"crossing_ref": "zebra"})
    assert R.is_crossing_node({"highway": "crossing", "crossing": "informal"})
    assert not R.is_crossing_node({"railway": "level_crossing", "crossing": "uncontrolled"})


def _plus_junction_osm(path: Path, *, clipped: bool = False) -> None:
    """A + junction of four 100 m residential streets at (2.36, 48.86): the east one has a node
    17 m from the junction, the north one bends 45 deg east 12 m north of it. ``clipped``: the
    east street's end node (100 m) is not in the file (an extract cut it after the 17 m node)."""
    lon0, lat0 = 2.36, 48.86

    def at(east: float, north: float) -> tuple[float, float]:
        lon, _, _ = GEOD.fwd(lon0, lat0, 90.0, east)
        _, lat, _ = GEOD.fwd(lon0, lat0, 0.0, north)
        return lon, lat

    nodes = {1: at(0, 0), 2: at(100, 0), 3: at(17, 0), 4: at(-100, 0), 5: at(0, -100), 6: at(0, 12),
             7: at(50 * math.sin(math.radians(45)), 12 + 50 * math.cos(math.radians(45)))}
    ways = {10: [1, 3, 2], 11: [1, 4], 12: [1, 5], 13: [1, 6, 7]}
    xml = ['<?xml version="1.0" encoding="UTF-8"?>\n<osm version="0.6" generator="test">']
    xml += [f'<node id="{k}" lat="{lat:.9f}" lon="{lon:.9f}"/>' for k, (lon, lat) in nodes.items()
            if not (clipped and k == 2)]
    xml += [f'<way id="{w}">' + "".join(f'<nd ref="{r}"/>' for r in refs) + '<tag k="highway" v="residential"/></way>'
            for w, refs in ways.items()]
    path.write_text("\n".join(xml) + "\n</osm>\n")


def test_an_intersection_is_at_the_data_edge_with_a_cut_node_within_twice_the_tolerance(tmp_path):
    """An extract cuts the east street at its node 17 m from the junction: beyond the 15 m arm
    sample, but within 2 x 10 m (osmnx's merging distance twice) of the junction node: flagged.
    Its four arms stay; the north arm's bearing is taken 15 m along (3 m past the bend: 8.56 deg),
    also with a 5 m tolerance (the sample is max(15, 1.5 x tolerance), not 10 m: 0 deg)."""
    _plus_junction_osm(tmp_path / "clip.osm", clipped=True)
    _plus_junction_osm(tmp_path / "full.osm")
    clip, full = R.road_model_from_file(tmp_path / "clip.osm"), R.road_model_from_file(tmp_path / "full.osm")
    (c,), (f,) = clip.intersections.itertuples(), full.intersections.itertuples()
    assert c.osm_node_ids == f.osm_node_ids == [1] and c.street_count == f.street_count == 4
    assert c.at_data_edge and not f.at_data_edge
    for inter in (full.intersections, R.intersections_from_graph(full.graph, tolerance_m=5.0)):
        assert np.allclose(inter.approach_bearings_deg.iloc[0], [8.56, 90.0, 180.0, 270.0], atol=0.01)


def test_footway_cycleway_and_path_crossing_ways_are_crossings(tmp_path):
    """A crossing mapped as a way: footway=crossing, cycleway=crossing and path=crossing (a
    highway=path across the road) are each a crossing; a plain footway beside them is not."""
    xml = ['<?xml version="1.0" encoding="UTF-8"?>\n<osm version="0.6" generator="test">']
    for k in range(8):
        xml.append(f'<node id="{k + 1}" lat="48.86" lon="{2.36 + 0.0005 * k:.4f}"/>')
        xml.append(f'<node id="{k + 101}" lat="48.8601" lon="{2.36 + 0.0005 * k:.4f}"/>')
    kinds = [("footway", "footway", "crossing"), ("cycleway", "cycleway", "crossing"), ("path", "path", "crossing"),
             ("footway", "footway", "sidewalk")]
    for w, (hw, key, value) in enumerate(kinds):
        xml.append(f'<way id="{w + 10}"><nd ref="{w + 1}"/><nd ref="{w + 101}"/><tag k="highway" v="{hw}"/>'
                   f'<tag k="{key}" v="{value}"/></way>')
    (tmp_path / "ways.osm").write_text("\n".join(xml) + "\n</osm>\n")
    got = R.crossings_from_file(tmp_path / "ways.osm")
    assert sorted(got.osm_id.tolist()) == [10, 11, 12]
