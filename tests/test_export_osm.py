"""JOSM review export: crossings inserted into the nearest road way, re-parsed."""

from __future__ import annotations

import math
import re
import xml.etree.ElementTree as ET

import geopandas as gpd
import pandas as pd
import pyproj
import pytest
from shapely.geometry import Point

from zebra_gis.export.osm import osm_review_xml, read_road_ways

OSM = """<?xml version='1.0' encoding='UTF-8'?>
<osm version="0.6" generator="test">
  <node id="1" version="3" lat="48.8600000" lon="2.3500000"/>
  <node id="2" version="1" lat="48.8600000" lon="2.3510000"><tag k="highway" v="traffic_signals"/></node>
  <node id="3" version="2" lat="48.8600000" lon="2.3520000"/>
  <node id="4" version="1" lat="48.8610000" lon="2.3500000"/>
  <node id="5" version="1" lat="48.8620000" lon="2.3500000"/>
  <way id="10" version="7">
    <nd ref="1"/><nd ref="2"/><nd ref="3"/>
    <tag k="highway" v="residential"/><tag k="name" v="Rue Test"/>
  </way>
  <way id="11" version="1">
    <nd ref="4"/><nd ref="5"/><nd ref="999"/>
    <tag k="highway" v="primary"/>
  </way>
  <way id="12" version="1">
    <nd ref="4"/><nd ref="5"/>
    <tag k="highway" v="footway"/>
  </way>
</osm>
"""


def stamped(xml: str) -> str:
    """Objects with a timestamp, as an extract with metadata has (version 1 without one is a placeholder)."""
    return re.sub(r'(<(?:node|way) id="\d+") version=', r'\1 timestamp="2024-05-01T10:00:00Z" version=', xml)


@pytest.fixture()
def osm_file(tmp_path):
    p = tmp_path / "t.osm"
    p.write_text(stamped(OSM))
    return p


def test_read_road_ways_keeps_complete_road_ways_only(osm_file):
    w = read_road_ways(osm_file)
    assert set(w.ways) == {10}  # 11 is clipped (node 999 absent), 12 is a footway
    assert w.ways[10][2] == 7 and w.ways[10][1]["name"] == "Rue Test"
    # the clipped road is kept apart, never modified, with the nodes of it the file has
    assert w.clipped == {11: [4, 5, 999]}
    assert set(w.nodes) == {1, 2, 3, 4, 5}


def test_crossing_inserted_into_way(osm_file):
    g = pyproj.Geod(ellps="WGS84")
    # a crossing 3 m north of the road, 30 % along the first segment
    lon, lat, _ = g.fwd(2.3503, 48.86, 0.0, 3.0)
    cr = gpd.GeoDataFrame(
        {"score": [0.9], "cls_score": [0.95], "crossing_bearing_deg": [0.5], "traffic_signals": [False]},
        geometry=[Point(lon, lat)],
        crs=4326,
    )
    xml, stats = osm_review_xml(cr, read_road_ways(osm_file))
    assert stats == {"crossings": 1, "nodes_new": 1, "nodes_tagged": 0, "nodes_marked": 0, "nodes_flagged": 0,
                     "duplicates": 0, "skipped_far": 0, "ways_modified": 1, "carriageways": 0,
                     "skipped_mapped": 0, "skipped_motorway": 0, "mapped_far": 0, "crossing_ways": 0,
                     "crossing_ways_unmarked": 0, "skipped_clipped": 0}
    root = ET.fromstring(xml)
    # "false" (JOSM asks before an upload), not "never": JOSM gives a merged layer's stricter policy
    # to the layer it is merged into, so "never" blocked the upload of the downloaded data the
    # review steps merge it onto
    assert root.get("upload") == "false"
    new = [n for n in root.iter("node") if int(n.get("id")) < 0]
    assert len(new) == 1
    node = new[0]
    tags = {t.get("k"): t.get("v") for t in node.iter("tag")}
    assert tags["highway"] == "crossing"
    assert tags["crossing"] == "uncontrolled"
    assert tags["crossing:markings"] == "zebra"
    # the review aid is a fixme (JOSM's validator lists it; deleted after review), no source= on the node
    assert "source" not in tags and "note" not in tags
    assert "zebra markings detected" in tags["fixme"] and "crossing=uncontrolled guessed from nearby OSM crossings" in tags["fixme"]
    assert root.find("bounds") is not None
    # placed on the way: latitude of the road, longitude of the foot of the perpendicular
    assert float(node.get("lat")) == pytest.approx(48.86, abs=1e-7)
    _, _, d = g.inv(float(node.get("lon")), float(node.get("lat")), 2.3503, 48.86)
    assert d < 0.05
    way = next(root.iter("way"))
    assert way.get("action") == "modify" and way.get("version") == "7"
    refs = [int(nd.get("ref")) for nd in way.iter("nd")]
    assert refs == [1, int(node.get("id")), 2, 3]
    # every node the way references is in the file, and the way keeps its tags
    ids = {int(n.get("id")) for n in root.iter("node")}
    assert set(refs) <= ids
    assert {t.get("k"): t.get("v") for t in way.iter("tag")}["name"] == "Rue Test"


def test_signals_and_far_crossings(osm_file):
    g = pyproj.Geod(ellps="WGS84")
    lon, lat, _ = g.fwd(2.3515, 48.86, 180.0, 2.0)
    far_lon, far_lat, _ = g.fwd(2.3515, 48.86, 180.0, 200.0)
    cr = gpd.GeoDataFrame(
        {"traffic_signals": [True, False], "score": [0.9, 0.9]},
        geometry=[Point(lon, lat), Point(far_lon, far_lat)],
        crs=4326,
    )
    xml, stats = osm_review_xml(cr, read_road_ways(osm_file))
    assert stats["nodes_new"] == 1 and stats["skipped_far"] == 1
    root = ET.fromstring(xml)
    node = next(n for n in root.iter("node") if int(n.get("id")) < 0)
    assert {t.get("k"): t.get("v") for t in node.iter("tag")}["crossing"] == "traffic_signals"
    refs = [int(nd.get("ref")) for nd in next(root.iter("way")).iter("nd")]
    assert refs == [1, 2, int(node.get("id")), 3]


def test_two_crossings_same_segment_are_ordered(osm_file):
    cr = gpd.GeoDataFrame(
        geometry=[Point(2.3507, 48.86), Point(2.3502, 48.86)], crs=4326
    )
    xml, stats = osm_review_xml(cr, read_road_ways(osm_file))
    root = ET.fromstring(xml)
    lon = {int(n.get("id")): float(n.get("lon")) for n in root.iter("node")}
    refs = [int(nd.get("ref")) for nd in next(root.iter("way")).iter("nd")]
    assert stats["nodes_new"] == 2 and len(refs) == 5
    lons = [lon[r] for r in refs]
    assert lons == sorted(lons)  # inserted in order along the way


def test_existing_nodes_keep_their_tags(tmp_path):
    """A crossing on an untagged node of one way tags that node; on an existing crossing node the
    node's own tags win; on a signals node or a junction a new crossing node is inserted and the
    existing node is left exactly as it was."""
    osm = tmp_path / "n.osm"
    osm.write_text(stamped("""<?xml version='1.0' encoding='UTF-8'?>
<osm version="0.6" generator="test">
  <node id="1" version="1" lat="48.8600000" lon="2.3500000"/>
  <node id="2" version="1" lat="48.8600000" lon="2.3510000"><tag k="highway" v="traffic_signals"/></node>
  <node id="3" version="1" lat="48.8600000" lon="2.3520000"/>
  <node id="4" version="1" lat="48.8600000" lon="2.3530000"><tag k="highway" v="crossing"/><tag k="crossing" v="traffic_signals"/></node>
  <node id="5" version="1" lat="48.8600000" lon="2.3540000"/>
  <node id="6" version="1" lat="48.8610000" lon="2.3520000"/>
  <way id="10" version="1"><nd ref="1"/><nd ref="2"/><nd ref="3"/><nd ref="4"/><nd ref="5"/><tag k="highway" v="residential"/></way>
  <way id="11" version="1"><nd ref="3"/><nd ref="6"/><tag k="highway" v="residential"/></way>
</osm>
"""))
    # on node 1 (untagged, one way), node 2 (signals), node 3 (junction of 10 and 11), node 4 (a crossing)
    cr = gpd.GeoDataFrame({"traffic_signals": [False] * 4},
                          geometry=[Point(2.35, 48.86), Point(2.351, 48.86), Point(2.352, 48.86), Point(2.353, 48.86)],
                          crs=4326)
    xml, stats = osm_review_xml(cr, read_road_ways(osm))
    # (node 4 is a crossing already: mapped, given its markings, not counted as made a crossing)
    assert (stats["nodes_tagged"], stats["nodes_new"], stats["skipped_mapped"], stats["nodes_marked"]) == (1, 2, 1, 1)
    root = ET.fromstring(xml)
    nodes = {int(n.get("id")): n for n in root.iter("node")}
    tags = {i: {t.get("k"): t.get("v") for t in n.iter("tag")} for i, n in nodes.items()}
    assert tags[1]["highway"] == "crossing" and nodes[1].get("action") == "modify"
    assert tags[2] == {"highway": "traffic_signals"} and nodes[2].get("action") is None
    assert tags[3] == {} and nodes[3].get("action") is None
    assert tags[4]["crossing"] == "traffic_signals" and tags[4]["crossing:markings"] == "zebra"
    new = [i for i in nodes if i < 0]
    assert len(new) == 2 and all(tags[i]["highway"] == "crossing" for i in new)
    # the new nodes sit on the way 1 m from the signal / junction node, not on top of it
    g = pyproj.Geod(ellps="WGS84")
    ll = {i: (float(n.get("lon")), float(n.get("lat"))) for i, n in nodes.items()}
    gaps = sorted(min(g.inv(*ll[i], *ll[e])[2] for e in (2, 3)) for i in new)
    assert gaps == [pytest.approx(1.0, abs=0.02)] * 2
    assert all(ll[i][1] == pytest.approx(48.86, abs=1e-7) for i in new)


def test_a_band_painted_over_both_carriageways_gets_a_node_on_each(tmp_path):
    """A dual carriageway (two oneway ways 8.9 m apart): a crossing painted over both gets a node on
    each way where its walking line meets it (mappers cross both); a short one near one way, and
    the second view of the first, add none; a street meeting the band at a shallow angle none."""
    osm = tmp_path / "dual.osm"
    osm.write_text(stamped("""<?xml version='1.0' encoding='UTF-8'?>
<osm version="0.6" generator="test">
  <node id="1" version="1" lat="48.8600000" lon="2.3500000"/>
  <node id="2" version="1" lat="48.8600000" lon="2.3520000"/>
  <node id="3" version="1" lat="48.8600800" lon="2.3520000"/>
  <node id="4" version="1" lat="48.8600800" lon="2.3500000"/>
  <node id="5" version="1" lat="48.8601600" lon="2.3517000"/>
  <node id="6" version="1" lat="48.8599000" lon="2.3519500"/>
  <way id="20" version="2"><nd ref="1"/><nd ref="2"/><tag k="highway" v="primary"/><tag k="oneway" v="yes"/></way>
  <way id="21" version="2"><nd ref="3"/><nd ref="4"/><tag k="highway" v="primary"/><tag k="oneway" v="yes"/></way>
  <way id="22" version="1"><nd ref="5"/><nd ref="6"/><tag k="highway" v="service"/></way>
</osm>
"""))
    g = pyproj.Geod(ellps="WGS84")
    cr = gpd.GeoDataFrame(
        {"traffic_signals": [False] * 4, "crossing_bearing_deg": [0.0, 0.0, 0.0, 0.0],
         "crossing_length_m": [16.0, 16.0, 6.0, 16.0]},
        # the long band between the ways, its second view 3.5 m north, a short one 1 m north of way 20,
        # and one over way 20 whose band meets the diagonal service way 22 at 32 degrees, 3 m north
        geometry=[Point(2.3505, 48.86004), Point(2.3505, 48.860072), Point(2.3512, 48.860009),
                  Point(2.351823, 48.860005)],
        crs=4326,
    )
    xml, stats = osm_review_xml(cr, read_road_ways(osm))
    assert stats["nodes_new"] == 4 and stats["carriageways"] == 1 and stats["duplicates"] == 1
    root = ET.fromstring(xml)
    nodes = {int(n.get("id")): (float(n.get("lon")), float(n.get("lat"))) for n in root.iter("node")}
    ways = {int(w.get("id")): [int(nd.get("ref")) for nd in w.iter("nd")] for w in root.iter("way")}
    assert set(ways) == {20, 21}  # not the service way
    on = {w: [r for r in refs if r < 0] for w, refs in ways.items()}
    assert len(on[20]) == 3 and len(on[21]) == 1
    pair = [min(on[20], key=lambda r: abs(nodes[r][0] - 2.3505)), on[21][0]]
    for r, lat in zip(pair, (48.86, 48.86008), strict=True):  # on each way, where the walking line meets it
        assert nodes[r][1] == pytest.approx(lat, abs=1e-7)
        assert g.inv(*nodes[r], 2.3505, lat)[2] < 0.05


def test_footprints_in_lonlat_and_no_crs(osm_file):
    """Footprint polygons in EPSG:4326 are exported at their centroid; a layer without CRS is refused."""
    from shapely.geometry import box

    from zebra_gis.errors import CRSError

    fp = box(2.35028, 48.85998, 2.35032, 48.86002)   # ~3 x 4 m around (2.3503, 48.86)
    cr = gpd.GeoDataFrame({"traffic_signals": [False]}, geometry=[fp], crs=4326)
    xml, stats = osm_review_xml(cr, read_road_ways(osm_file))
    node = next(n for n in ET.fromstring(xml).iter("node") if int(n.get("id")) < 0)
    assert stats["nodes_new"] == 1 and float(node.get("lon")) == pytest.approx(2.3503, abs=2e-7)
    with pytest.raises(CRSError, match="no CRS"):
        osm_review_xml(gpd.GeoDataFrame(geometry=[fp]), read_road_ways(osm_file))


def test_an_extract_without_versions_is_refused_not_given_made_up_ones(osm_file, tmp_path):
    """An OSM file written without metadata (no version attributes): the review file would have
    to repeat each modified way's version, so the export says what to pass instead of writing
    ``version="1"`` (JOSM refuses a missing version; a made-up one conflicts on upload)."""
    from zebra_gis.errors import OSMError

    bare = tmp_path / "bare.osm"
    bare.write_text(re.sub(r' version="\d+"', "", osm_file.read_text()))  # the objects' (not the file's "0.6")
    w = read_road_ways(bare)
    assert w.ways[10][2] == 0 and w.nodes[1][2] == 0 and w.name == "bare.osm"
    cr = gpd.GeoDataFrame({"traffic_signals": [False]}, geometry=[Point(2.3503, 48.86003)], crs=4326)
    with pytest.raises(OSMError, match=r"bare.osm carries no object versions \(node 1 has none.*out meta") as ei:
        osm_review_xml(cr, w)
    assert "\n" not in str(ei.value)
    # with versions: the way's own version (7) is written back
    xml, _ = osm_review_xml(cr, read_road_ways(osm_file))
    way = ET.fromstring(xml).find("way")
    assert way.get("id") == "10" and way.get("version") == "7"


@pytest.mark.parametrize("name", ["review.osm.bz2", "review.osm.gz", "review.osm"])
def test_the_review_file_is_compressed_as_its_name_says(osm_file, tmp_path, name):
    """`export-osm --out review.osm.bz2` writes bzip2 data (it wrote plain XML, which zebra-gis and
    osmium then refused to read under that name); .gz gzip; .osm plain."""
    import bz2
    import gzip

    from zebra_gis.export.osm import write_osm_review
    from zebra_gis.osm import check_osm_path

    g = tmp_path / "det.gpkg"
    gpd.GeoDataFrame({"verified": [True], "osm_status": ["new"], "crossing_bearing_deg": [0.5]},
                     geometry=[Point(2.3503, 48.86003)], crs=4326).to_file(g, layer="crossings")
    out = tmp_path / name
    stats = write_osm_review(g, out, osm=osm_file)
    raw = out.read_bytes()
    magic, unpack = {".bz2": (b"BZh", bz2.decompress), ".gz": (b"\x1f\x8b\x08", gzip.decompress),
                     ".osm": (b"<?x", bytes)}[out.suffix]
    assert stats["nodes_new"] == 1 and raw[:3] == magic
    xml = unpack(raw)
    nodes = [n for n in ET.fromstring(xml).iter("node") if int(n.get("id")) < 0]
    assert len(nodes) == 1 and float(nodes[0].get("lat")) == pytest.approx(48.86, abs=1e-6)
    check_osm_path(out)  # its name and content agree
    back = read_road_ways(out)  # osmium reads it: the way with the new node
    assert len(back.ways[10][0]) == 4


@pytest.mark.parametrize(("control", "tag"), [("traffic_signals", "traffic_signals"), ("uncontrolled", "uncontrolled"),
                                              ("unknown", None)])
def test_the_crossing_tag_is_the_crossing_control(osm_file, control, tag):
    # crossing_control decides, not the junction's signals (True here for all three)
    cr = gpd.GeoDataFrame({"traffic_signals": [True], "crossing_control": [control], "score": [0.9]},
                          geometry=[Point(2.3505, 48.86)], crs=4326)
    xml, _ = osm_review_xml(cr, read_road_ways(osm_file))
    node = next(n for n in ET.fromstring(xml).iter("node") if int(n.get("id")) < 0)
    tags = {t.get("k"): t.get("v") for t in node.iter("tag")}
    assert tags.get("crossing") == tag and tags["crossing:markings"] == "zebra"
    assert ("signalised junction: check for crossing=traffic_signals" in tags["fixme"]) == (tag is None)


JUNCTIONS = """<?xml version='1.0' encoding='UTF-8'?>
<osm version="0.6" generator="test">
  <node id="1" version="2" lat="48.8600000" lon="2.3500000"/>
  <node id="2" version="2" lat="48.8600000" lon="2.3510000"/>
  <node id="3" version="2" lat="48.8600000" lon="2.3520000"/>
  <node id="4" version="2" lat="48.8600000" lon="2.3530000"/>
  <node id="5" version="2" lat="48.8605000" lon="2.3510000"/>
  <node id="6" version="2" lat="48.8595000" lon="2.3520000"/>
  <node id="7" version="2" lat="48.8610000" lon="2.3500000"/>
  <node id="8" version="2" lat="48.8610000" lon="2.3530000"/>
  <node id="9" version="2" lat="48.8610300" lon="2.3500000"/>
  <node id="10" version="2" lat="48.8610300" lon="2.3530000"/>
  <node id="40" version="4" lat="48.8600000" lon="2.3525000"><tag k="highway" v="crossing"/><tag k="crossing" v="zebra"/></node>
  <node id="41" version="4" lat="48.8600000" lon="2.3528000"><tag k="highway" v="crossing"/><tag k="crossing" v="unmarked"/></node>
  <node id="42" version="4" lat="48.8600000" lon="2.3526500"><tag k="highway" v="crossing"/><tag k="crossing:markings" v="zebra"/></node>
  <way id="10" version="3"><nd ref="1"/><nd ref="2"/><nd ref="3"/><tag k="highway" v="residential"/></way>
  <way id="11" version="3"><nd ref="3"/><nd ref="40"/><nd ref="42"/><nd ref="41"/><nd ref="4"/><tag k="highway" v="residential"/></way>
  <way id="20" version="1"><nd ref="2"/><nd ref="5"/><tag k="highway" v="footway"/></way>
  <way id="21" version="1"><nd ref="3"/><nd ref="6"/><tag k="highway" v="footway"/></way>
  <way id="30" version="5"><nd ref="7"/><nd ref="8"/><tag k="highway" v="primary"/><tag k="tunnel" v="yes"/><tag k="layer" v="-1"/></way>
  <way id="31" version="5"><nd ref="9"/><nd ref="10"/><tag k="highway" v="primary"/></way>
</osm>
"""


def _tags(node) -> dict[str, str]:
    return {t.get("k"): t.get("v") for t in node.iter("tag")}


def test_crossings_join_the_footway_never_a_tunnel_and_mapped_ones_get_their_markings(tmp_path):
    """As a mapper would place them: on the node where a footway meets the road (within 3 m; also
    where the road is split there), never in a tunnel way under the paint, one node for two views
    of one crossing; OSM crossings the zebras were matched to get crossing:markings=zebra, or a
    fixme where they are tagged unmarked, and keep every tag they had."""
    osm = tmp_path / "j.osm"
    osm.write_text(stamped(JUNCTIONS))
    ways = read_road_ways(osm)
    assert ways.hidden == {30} and ways.path_nodes == {2, 3} and ways.newest == "2024-05-01"
    m = 1.0 / (111_320 * 0.6582)  # degrees of longitude per metre at 48.86 deg
    new = gpd.GeoDataFrame(
        {"crossing_id": [1, 2, 3, 4, 5], "score": [0.9] * 5},
        geometry=[Point(2.3510 + 1.8 * m, 48.86001),   # 1.8 m from the footway's node 2
                  Point(2.3520 - 1.0 * m, 48.85999),   # 1 m from node 3: the road is split there
                  Point(2.3515, 48.8610),              # right above the tunnel: the street 3.3 m north
                  Point(2.3504, 48.86), Point(2.3504 + 2.0 * m, 48.86)],  # one crossing seen twice
        crs=4326)
    mapped = gpd.GeoDataFrame({"crossing_id": [6, 7, 8], "osm_match_id": [40, 41, 42],
                               "osm_match_type": ["node"] * 3, "score": [0.95] * 3},
                              geometry=[Point(2.3525, 48.86), Point(2.3528, 48.86), Point(2.35265, 48.86)], crs=4326)
    xml, stats = osm_review_xml(new, ways, mapped=mapped)
    assert {k: stats[k] for k in ("nodes_tagged", "nodes_new", "duplicates", "nodes_marked", "nodes_flagged")} == \
        {"nodes_tagged": 2, "nodes_new": 2, "duplicates": 1, "nodes_marked": 1, "nodes_flagged": 1}
    root = ET.fromstring(xml)
    nodes = {int(n.get("id")): n for n in root.iter("node")}
    for nid in (2, 3):
        assert _tags(nodes[nid])["highway"] == "crossing" and nodes[nid].get("action") == "modify"
        assert _tags(nodes[nid])["crossing:markings"] == "zebra" and nodes[nid].get("version") == "2"
    ways_out = {int(w.get("id")): [int(nd.get("ref")) for nd in w.iter("nd")] for w in root.iter("way")}
    assert set(ways_out) == {10, 31}  # the tunnel way 30 is untouched
    g = pyproj.Geod(ellps="WGS84")
    (on_31,) = [r for r in ways_out[31] if r < 0]
    assert g.inv(float(nodes[on_31].get("lon")), float(nodes[on_31].get("lat")), 2.3515, 48.86103)[2] < 0.05
    assert [r for r in ways_out[10] if r > 0] == [1, 2, 3] and len(ways_out[10]) == 4
    # the mapped crossings: markings added to the legacy zebra, a fixme on the unmarked one, 42 left
    assert _tags(nodes[40]) == {"highway": "crossing", "crossing": "zebra", "crossing:markings": "zebra",
                                "fixme": _tags(nodes[40])["fixme"]}
    assert "crossing:markings=zebra added" in _tags(nodes[40])["fixme"]
    assert _tags(nodes[41])["crossing"] == "unmarked" and "crossing:markings" not in _tags(nodes[41])
    assert "but the node says crossing=unmarked" in _tags(nodes[41])["fixme"]
    assert 42 not in nodes
    # the bounds hold every node written
    b = root.find("bounds")
    lats = [float(n.get("lat")) for n in nodes.values()]
    assert float(b.get("minlat")) <= min(lats) and float(b.get("maxlat")) >= max(lats)


def test_placeholder_versions_are_refused_like_none(tmp_path):
    """Version 1 without a timestamp (or at 1970-01-01), as some tools and old zebra_gis clips
    write, is not the object's version: refused as no version, not repeated into the file."""
    from zebra_gis.errors import OSMError

    # (the shared Paris extract stamps each of its 5904 objects version 1 at 1970-01-01T00:00:01Z:
    # its review file repeated version="1" for every way it modified)
    for stamp in ("", ' timestamp="1970-01-01T00:00:00Z"', ' timestamp="1970-01-01T00:00:01Z"',
                  ' timestamp="2004-08-08T23:59:59Z"'):
        p = tmp_path / "p.osm"
        p.write_text(OSM.replace(' version="7"', f' version="1"{stamp}'))
        w = read_road_ways(p)
        assert w.ways[10][2] == 0
        cr = gpd.GeoDataFrame({"score": [0.9]}, geometry=[Point(2.3503, 48.86003)], crs=4326)
        with pytest.raises(OSMError, match="placeholder version 1 stamped before OSM began, 2004-08-09"):
            osm_review_xml(cr, w)
    # a real first version, stamped after OSM began, is the object's version
    p.write_text(OSM.replace(' version="7"', ' version="1" timestamp="2004-08-09T00:00:01Z"'))
    assert read_road_ways(p).ways[10][2] == 1


def test_a_run_on_synthetic_imagery_is_refused_unless_allowed(tmp_path):
    from zebra_gis.errors import OSMError
    from zebra_gis.export.gpkg import write_geopackage
    from zebra_gis.export.osm import write_osm_review

    osm = tmp_path / "t.osm"
    osm.write_text(stamped(OSM))
    g = tmp_path / "det.gpkg"
    layer = gpd.GeoDataFrame({"verified": [True], "osm_status": ["new"], "crossing_bearing_deg": [0.5]},
                             geometry=[Point(2.3503, 48.86003)], crs=4326)
    write_geopackage(g, {"crossings": layer}, run_info={"imagery": "/x/scene.tif", "imagery_synthetic": True,
                                                        "osm": str(osm)})
    with pytest.raises(OSMError, match=r"scene.tif\) was rendered by zebra-gis synth.*--allow-synthetic"):
        write_osm_review(g, tmp_path / "r.osm")
    assert not (tmp_path / "r.osm").exists()
    from click.testing import CliRunner

    from zebra_gis.cli import main

    def cli(dist: str):  # the crossing is 3.3 m off the way
        return CliRunner().invoke(main, ["export-osm", str(g), "--out", str(tmp_path / f"d{dist}.osm"),
                                         "--allow-synthetic", "--max-dist", dist])

    far, near = cli("2"), cli("5")
    assert far.exit_code == 1 and "within 2 m of a road" in far.output, far.output
    assert near.exit_code == 0 and "1 new crossing nodes" in near.output, near.output
    stats = write_osm_review(g, tmp_path / "r.osm", allow_synthetic=True)
    text = (tmp_path / "r.osm").read_text()
    assert stats["nodes_new"] == 1 and "TEST ONLY" in text and "Merge layer" in text and "2024-05-01" in text
    ET.fromstring(text)  # the comment keeps it well-formed
    # an osmChange name for an OSM XML file: refused with the name to use (JOSM opens .osc as a change)
    from zebra_gis.errors import ZebraGisError

    with pytest.raises(ZebraGisError, match=r"osmChange.*name it r2.osm"):
        write_osm_review(g, tmp_path / "r2.osc", allow_synthetic=True)


def test_a_split_road_a_node_mapped_no_crossing_and_dashes_in_the_header(tmp_path):
    """Review findings: two views of one crossing either side of the node where a split road meets a
    footway are one crossing (the second one was inserted 1 m beside it, on the other way); a
    footway node mapped crossing=no is not made a crossing (it became highway=crossing + crossing=no);
    a header with '---' keeps the file well-formed."""
    xml_in = stamped("""<?xml version='1.0' encoding='UTF-8'?>
<osm version="0.6" generator="test">
  <node id="1" version="2" lat="48.8600000" lon="2.3500000"/>
  <node id="2" version="2" lat="48.8600000" lon="2.3510000"/>
  <node id="3" version="2" lat="48.8600000" lon="2.3520000"/>
  <node id="4" version="2" lat="48.8605000" lon="2.3510000"/>
  <node id="5" version="2" lat="48.8610000" lon="2.3500000"/>
  <node id="6" version="2" lat="48.8610000" lon="2.3515000"><tag k="crossing" v="no"/></node>
  <node id="7" version="2" lat="48.8610000" lon="2.3530000"/>
  <node id="8" version="2" lat="48.8615000" lon="2.3515000"/>
  <way id="10" version="3"><nd ref="1"/><nd ref="2"/><tag k="highway" v="residential"/></way>
  <way id="11" version="3"><nd ref="2"/><nd ref="3"/><tag k="highway" v="residential"/></way>
  <way id="12" version="3"><nd ref="5"/><nd ref="6"/><nd ref="7"/><tag k="highway" v="residential"/></way>
  <way id="20" version="1"><nd ref="2"/><nd ref="4"/><tag k="highway" v="footway"/></way>
  <way id="21" version="1"><nd ref="6"/><nd ref="8"/><tag k="highway" v="footway"/></way>
</osm>
""")
    osm = tmp_path / "s.osm"
    osm.write_text(xml_in)
    m = 1.0 / (111_320 * 0.6582)
    cr = gpd.GeoDataFrame({"score": [0.9, 0.8, 0.9]},
                          geometry=[Point(2.3510 - m, 48.86), Point(2.3510 + m, 48.86), Point(2.3515, 48.861)],
                          crs=4326)
    xml, stats = osm_review_xml(cr, read_road_ways(osm), header="from run---7.gpkg --")
    assert (stats["nodes_tagged"], stats["nodes_new"], stats["duplicates"]) == (1, 1, 1)
    root = ET.fromstring(xml)  # well-formed despite the dashes
    nodes = {int(n.get("id")): n for n in root.iter("node")}
    assert _tags(nodes[2])["highway"] == "crossing"
    assert 6 not in nodes or _tags(nodes[6]) == {"crossing": "no"}  # left as the mapper said
    (new,) = [i for i in nodes if i < 0]
    g = pyproj.Geod(ellps="WGS84")
    gap = g.inv(float(nodes[new].get("lon")), float(nodes[new].get("lat")), 2.3515, 48.861)[2]
    assert gap == pytest.approx(1.0, abs=0.05)
    # the crossing proposed 1 m beside the node the mapper said crossing=no on says so (it said nothing)
    assert "but node 6, 0.0 m from the detection, says crossing=no; check imagery" in _tags(nodes[new])["fixme"]
    assert "crossing=no" not in _tags(nodes[2])["fixme"]


def test_both_nodes_of_a_skewed_band_lie_on_its_true_walking_line(tmp_path):
    """A crossing walked at 30 degrees (true) over two carriageways 20 m apart, at the edge of UTM
    zone 31 (lon 5.99, 60 N: 2.6 degrees of grid convergence): each node is where the walking line
    meets its way (the nearest way's too, not the foot of the perpendicular, 5.8 m away)."""
    g = pyproj.Geod(ellps="WGS84")
    lat0, lon0 = 60.0, 5.99
    north = g.fwd(lon0, lat0, 0.0, 20.0)[1]
    ends = [g.fwd(lon0, lat0, az, 60.0)[0] for az in (270.0, 90.0)]
    osm = tmp_path / "skew.osm"
    osm.write_text(stamped(f"""<?xml version='1.0' encoding='UTF-8'?>
<osm version="0.6" generator="test">
  <node id="1" version="1" lat="{lat0}" lon="{ends[0]:.7f}"/><node id="2" version="1" lat="{lat0}" lon="{ends[1]:.7f}"/>
  <node id="3" version="1" lat="{north:.7f}" lon="{ends[1]:.7f}"/><node id="4" version="1" lat="{north:.7f}" lon="{ends[0]:.7f}"/>
  <way id="20" version="1"><nd ref="1"/><nd ref="2"/><tag k="highway" v="primary"/><tag k="oneway" v="yes"/></way>
  <way id="21" version="1"><nd ref="3"/><nd ref="4"/><tag k="highway" v="primary"/><tag k="oneway" v="yes"/></way>
</osm>
"""))
    clon, clat, _ = g.fwd(lon0, lat0, 0.0, 9.0)  # 9 m north of way 20: it is the nearest
    cr = gpd.GeoDataFrame({"traffic_signals": [False], "crossing_bearing_deg": [30.0], "crossing_length_m": [26.0]},
                          geometry=[Point(clon, clat)], crs=4326)
    xml, stats = osm_review_xml(cr, read_road_ways(osm))
    assert stats["nodes_new"] == 2 and stats["carriageways"] == 1
    new = [(float(n.get("lon")), float(n.get("lat"))) for n in ET.fromstring(xml).iter("node") if int(n.get("id")) < 0]
    for lon, lat in new:
        az, _, dist = g.inv(clon, clat, lon, lat)
        assert min(abs((az - 30.0 + 180.0) % 360.0 - 180.0), abs((az - 210.0 + 180.0) % 360.0 - 180.0)) < 0.3, az
        assert dist == pytest.approx(9.0 / math.cos(math.radians(30.0)) if lat < clat else
                                     11.0 / math.cos(math.radians(30.0)), abs=0.1)


def test_characters_xml_forbids_are_replaced_not_written(tmp_path):
    """A control character in an OSM tag (a .pbf carries any) or in the header's attribution (a
    GeoTIFF's copyright tag): the review file was written malformed, and a .pbf's temporary XML
    failed in osmnx ("not well-formed ... line 694" of a file the user never sees). Replaced by
    U+FFFD: both parse, the rest of the text kept."""
    import osmium

    from zebra_gis.osm import xml_attr, xml_text
    from zebra_gis.roads import road_model_from_file

    assert xml_text("a\x01b\x0bc\td\ufffee") == "a\ufffdb\ufffdc\td\ufffde"
    assert xml_attr('x<"\x1f') == "'x&lt;\"\ufffd'"  # quoteattr: single quotes around a double quote
    pbf = tmp_path / "ctrl.osm.pbf"
    with osmium.SimpleWriter(str(pbf)) as w:
        for i, (lat, lon) in enumerate([(48.86, 2.35), (48.86, 2.352), (48.861, 2.351), (48.859, 2.351)], start=1):
            w.add_node(osmium.osm.mutable.Node(id=i, location=(lon, lat), version=1))
        w.add_way(osmium.osm.mutable.Way(id=10, nodes=[1, 2], tags={"highway": "residential", "name": "Rue\x01X"}))
        w.add_way(osmium.osm.mutable.Way(id=11, nodes=[3, 4], tags={"highway": "residential", "name": "B"}))
    roads = road_model_from_file(pbf).roads
    assert "Rue\ufffdX" in set(roads.name)
    osm = tmp_path / "s.osm"
    osm.write_text(stamped("""<?xml version='1.0' encoding='UTF-8'?>
<osm version="0.6" generator="test">
  <node id="1" version="2" lat="48.8600000" lon="2.3500000"/>
  <node id="2" version="2" lat="48.8600000" lon="2.3510000"/>
  <way id="10" version="3"><nd ref="1"/><nd ref="2"/><tag k="highway" v="residential"/></way>
</osm>
"""))
    cr = gpd.GeoDataFrame({"score": [0.9], "crossing_bearing_deg": [0.0], "orientation_method": ["road"]},
                          geometry=[Point(2.3505, 48.86)], crs=4326)
    xml, _ = osm_review_xml(cr, read_road_ways(osm), header="imagery \u00a9 Ville\x01de Paris\x1b[0m")
    root = ET.fromstring(xml)  # well formed
    assert "Ville\ufffdde Paris" in xml and len(root.findall("node")) >= 2
    # a bearing that is the road's (no stripes measured) says so to the mapper
    assert "walking bearing 0.0 deg, square to the road: no stripes seen" in xml


# --- cases found by mutation testing, second round (thirty-third session)


def _one_street(path, middle_tags: str, *, crossing_way: str | None = None, way_half_deg: float = 0.00005,
                extra: str = ""):
    """A three-node residential street (lon 2.350-2.352, lat 48.86), node 2 tagged ``middle_tags``;
    with ``crossing_way`` (its extra tags) also a footway=crossing way 20 through node 2 across the
    street (nodes 4 and 5, ``way_half_deg`` of latitude either side); ``extra``: more elements."""
    way = "" if crossing_way is None else f"""  <node id="4" version="1" lat="{48.86 - way_half_deg:.7f}" lon="2.3510000"/>
  <node id="5" version="1" lat="{48.86 + way_half_deg:.7f}" lon="2.3510000"/>
  <way id="20" version="1"><nd ref="4"/><nd ref="2"/><nd ref="5"/><tag k="highway" v="footway"/>
    <tag k="footway" v="crossing"/>{crossing_way}</way>
"""
    path.write_text(stamped(f"""<?xml version='1.0' encoding='UTF-8'?>
<osm version="0.6" generator="test">
  <node id="1" version="1" lat="48.8600000" lon="2.3500000"/>
  <node id="2" version="1" lat="48.8600000" lon="2.3510000">{middle_tags}</node>
  <node id="3" version="1" lat="48.8600000" lon="2.3520000"/>
  <way id="10" version="1"><nd ref="1"/><nd ref="2"/><nd ref="3"/><tag k="highway" v="residential"/></way>
{way}{extra}</osm>
"""))
    return path


def test_a_node_with_a_fixme_of_its_own_keeps_it_before_ours(tmp_path):
    """A crossing put on an existing node that has a ``fixme`` already: the mapper's note stays,
    first, and ours follows it after "; " (neither replaces the other); ours names the crossing,
    its detector score, its classifier score and its walking bearing, each under its own name."""
    osm = _one_street(tmp_path / "f.osm", '<tag k="fixme" v="survey the kerb"/>')
    cr = gpd.GeoDataFrame({"traffic_signals": [False], "crossing_id": [12], "score": [0.91], "cls_score": [0.55],
                           "crossing_bearing_deg": [90.0]}, geometry=[Point(2.351, 48.86)], crs=4326)
    xml, stats = osm_review_xml(cr, read_road_ways(osm))
    assert stats["nodes_tagged"] == 1 and stats["nodes_new"] == 0
    node = next(n for n in ET.fromstring(xml).iter("node") if n.get("id") == "2")
    fixme = {t.get("k"): t.get("v") for t in node.iter("tag")}["fixme"]
    assert fixme.startswith("survey the kerb; zebra_gis ")
    assert "zebra markings detected (crossing 12, score 0.91, classifier 0.55, walking bearing 90.0 deg)" in fixme


def test_a_mapped_crossing_keeps_the_mappers_fixme_and_a_long_one_whole(tmp_path):
    """A crossing OSM has, given crossing:markings=zebra: its own fixme was replaced by ours (an
    upload deleted the mapper's note). It is kept first; where both do not fit in 255
    characters, ours goes to fixme:zebra_gis and neither is cut."""
    for own, merged in (("survey the kerb", True), ("x" * 230, False)):
        osm = _one_street(tmp_path / "m.osm", f'<tag k="highway" v="crossing"/><tag k="fixme" v="{own}"/>')
        mapped = gpd.GeoDataFrame({"crossing_id": [7], "osm_match_id": [2], "osm_match_type": ["node"],
                                   "score": [0.95]}, geometry=[Point(2.351, 48.86)], crs=4326)
        xml, stats = osm_review_xml(mapped.iloc[:0], read_road_ways(osm), mapped=mapped)
        assert stats["nodes_marked"] == 1
        tags = _tags(next(n for n in ET.fromstring(xml).iter("node") if n.get("id") == "2"))
        assert tags["crossing:markings"] == "zebra"
        assert all(len(v) <= 255 for v in tags.values())
        if merged:
            assert tags["fixme"].startswith("survey the kerb; zebra_gis ") and "fixme:zebra_gis" not in tags
        else:
            assert tags["fixme"] == own and tags["fixme:zebra_gis"].startswith("zebra_gis ")
            assert tags["fixme:zebra_gis"].endswith("check imagery, delete this fixme")


@pytest.mark.parametrize("geom", [None, Point()], ids=["null", "empty"])
def test_a_crossing_without_a_point_is_a_clear_error_not_a_geos_traceback(tmp_path, geom):
    """A crossings layer edited in QGIS (a point cleared: a NULL or empty geometry) made the export
    fail deep in shapely ("GEOSException: getX called on empty Point"), a traceback on the CLI; it
    is a CorruptFileError naming the file and the crossing, and nothing is written."""
    from click.testing import CliRunner

    from zebra_gis.cli import main
    from zebra_gis.errors import CorruptFileError
    from zebra_gis.export.gpkg import write_geopackage
    from zebra_gis.export.osm import write_osm_review

    osm = tmp_path / "t.osm"
    osm.write_text(stamped(OSM))
    g = tmp_path / "det.gpkg"
    layer = gpd.GeoDataFrame({"crossing_id": [7, 8], "verified": [True, True], "osm_status": ["new", "new"],
                              "crossing_bearing_deg": [0.5, 0.5]},
                             geometry=[Point(2.3503, 48.86003), geom], crs=4326)
    write_geopackage(g, {"crossings": layer}, run_info={"osm": str(osm)})
    with pytest.raises(CorruptFileError, match=r"det.gpkg has 1 crossing\(s\) to export without a point geometry "
                                               r"\(crossing_id 8\)"):
        write_osm_review(g, tmp_path / "r.osm")
    res = CliRunner().invoke(main, ["export-osm", str(g), "--out", str(tmp_path / "r.osm")])
    assert res.exit_code == 1 and "without a point geometry" in res.output and "Traceback" not in res.output, res.output
    assert len(res.output.strip().splitlines()) == 1
    assert not (tmp_path / "r.osm").exists()


def test_a_null_or_text_verified_is_read_as_a_flag_not_as_true(tmp_path):
    """A NULL in the boolean ``verified`` column (a crossing added by hand in QGIS; read as NaN)
    and the text "false" were True to ``astype(bool)``: the unverified crossing was proposed to
    OSM (the demo's output with its one unverified new crossing NULLed: 7 new nodes became 9).
    NULL is not verified, the words true/false are read, any other value is a one-line error."""
    import xml.etree.ElementTree as ET

    import numpy as np
    from click.testing import CliRunner

    from zebra_gis.cli import main
    from zebra_gis.errors import OptionError, flag_values
    from zebra_gis.export.gpkg import write_geopackage
    from zebra_gis.export.osm import write_osm_review

    osm = tmp_path / "t.osm"
    osm.write_text(stamped(OSM))
    pts = [Point(2.3503, 48.86003), Point(2.3513, 48.86003), Point(2.3507, 48.85997)]

    def new_nodes(verified) -> int:
        g = tmp_path / "det.gpkg"
        layer = gpd.GeoDataFrame({"crossing_id": [1, 2, 3], "verified": verified, "osm_status": ["new"] * 3,
                                  "crossing_bearing_deg": [0.5] * 3}, geometry=pts, crs=4326)
        write_geopackage(g, {"crossings": layer}, run_info={"osm": str(osm)}, overwrite=True)
        write_osm_review(g, tmp_path / "r.osm", overwrite=True)
        return sum(int(n.get("id")) < 0 for n in ET.parse(tmp_path / "r.osm").getroot().iter("node"))

    assert new_nodes([True, False, False]) == 1
    assert new_nodes([1.0, np.nan, np.nan]) == 1  # a GeoPackage boolean with NULLs reads as float
    assert new_nodes(["true", "false", ""]) == 1
    with pytest.raises(OptionError, match="column 'verified' must hold true / false .*it holds 'maybe'"):
        new_nodes(["true", "maybe", "false"])
    res = CliRunner().invoke(main, ["export-osm", str(tmp_path / "det.gpkg"), "--out", str(tmp_path / "r2.osm")])
    assert res.exit_code == 1 and "'maybe'" in res.output and len(res.output.strip().splitlines()) == 1, res.output
    assert not (tmp_path / "r2.osm").exists()
    assert flag_values(gpd.GeoDataFrame({"v": [True, None, 0, "Yes"]}), "v", "t").tolist() == [True, False, False, True]


def _road_of(n_nodes: int, first_id: int) -> str:
    """A residential way of ``n_nodes`` nodes, 2 m apart eastwards from (2.35, 48.86), ids from
    ``first_id`` on, with versions and timestamps."""
    nodes = "".join(f'  <node id="{first_id + k}" version="2" timestamp="2024-05-01T10:00:00Z" lat="48.8600000" '
                    f'lon="{2.35 + k * 2.0 / 73_300:.7f}"/>\n' for k in range(n_nodes))
    refs = "".join(f'<nd ref="{first_id + k}"/>' for k in range(n_nodes))
    return ("<?xml version='1.0' encoding='UTF-8'?>\n<osm version=\"0.6\" generator=\"test\">\n" + nodes
            + f'  <way id="5" version="4" timestamp="2024-05-01T10:00:00Z">{refs}'
            '<tag k="highway" v="residential"/></way>\n</osm>\n')


def test_a_renumbered_extract_is_refused(tmp_path):
    """An extract whose node ids run 1..N (``osmium renumber``; the shared Singapore extract's
    2843 nodes are 1..2843, its ways 1..468) keeps versions, but its ids are not OSM's: a review
    file from it modified "way 271 version 5" and nodes 1.. of somewhere else. Refused with the
    fix; the same road with OSM-like ids, and a hand-made file of a few nodes, are exported."""
    from zebra_gis.errors import OSMError

    cr = gpd.GeoDataFrame({"traffic_signals": [False]}, geometry=[Point(2.35 + 101.0 / 73_300, 48.86002)], crs=4326)
    renumbered = tmp_path / "renumbered.osm"
    renumbered.write_text(_road_of(120, 1))
    w = read_road_ways(renumbered)
    assert w.renumbered and len(w.nodes) == 120
    with pytest.raises(OSMError, match=r"node ids of renumbered.osm run 1, 2, 3, \.\.\. one after another.*"
                                       r"not OpenStreetMap's") as ei:
        osm_review_xml(cr, w)
    assert "\n" not in str(ei.value)
    real = tmp_path / "real.osm"
    real.write_text(_road_of(120, 25_000_001))
    xml, stats = osm_review_xml(cr, read_road_ways(real))
    assert not read_road_ways(real).renumbered and stats["nodes_new"] == 1 and stats["ways_modified"] == 1
    small = tmp_path / "small.osm"
    small.write_text(_road_of(99, 1))
    assert not read_road_ways(small).renumbered


# --- mapper review (thirty-eighth session)


def test_a_crossing_mapped_in_a_fresher_extract_is_not_proposed_again(tmp_path):
    """export-osm --osm takes a fresher extract than the run's: a crossing OSM has mapped since (a
    highway=crossing node 2 m from the detection, in the way, on no footway) is skipped and counted,
    not given a second crossing node 2 m beside it; one 6 m away (beyond the conflation's 5 m) is not."""
    m = 1.0 / (111_320 * 0.6582)  # degrees of longitude per metre at 48.86 deg
    osm = _one_street(tmp_path / "fresh.osm", '<tag k="highway" v="crossing"/><tag k="crossing" v="uncontrolled"/>')
    ways = read_road_ways(osm)
    cr = gpd.GeoDataFrame({"traffic_signals": [False] * 2},
                          geometry=[Point(2.3510 + 2.0 * m, 48.86), Point(2.3510 - 6.0 * m, 48.86)], crs=4326)
    xml, stats = osm_review_xml(cr, ways)
    assert (stats["skipped_mapped"], stats["nodes_new"], stats["ways_modified"], stats["nodes_marked"]) == (1, 1, 1, 1)
    root = ET.fromstring(xml)
    lons = [float(n.get("lon")) for n in root.iter("node") if int(n.get("id")) < 0]
    assert lons == [pytest.approx(2.3510 - 6.0 * m, abs=1e-8)]
    # the mapped node is handled as a matched one: its markings proposed, its own tags kept
    node2 = next(n for n in root.iter("node") if n.get("id") == "2")
    assert node2.get("action") == "modify" and _tags(node2)["crossing"] == "uncontrolled"
    assert _tags(node2)["crossing:markings"] == "zebra" and "crossing:markings=zebra added" in _tags(node2)["fixme"]
    # --no-mapped: left as it is
    xml_n, stats_n = osm_review_xml(cr, ways, mark_mapped=False)
    assert stats_n["nodes_marked"] == 0 and stats_n["skipped_mapped"] == 1
    assert next(n for n in ET.fromstring(xml_n).iter("node") if n.get("id") == "2").get("action") is None
    assert xml == osm_review_xml(cr, ways, mapped_m=5.0)[0]
    # without the check by the detection (mapped_m 0) the one by where its node would go (path_m,
    # 3 m) still finds the mapped node 2 m away; with neither, the second crossing went in 2 m from it
    assert osm_review_xml(cr, ways, mapped_m=0.0)[1]["skipped_mapped"] == 1
    assert osm_review_xml(cr, ways, mapped_m=0.0, path_m=1.0)[1]["nodes_new"] == 2
    from zebra_gis.export.osm import review_summary

    assert "1 already mapped in the OSM file" in review_summary(stats, "r.osm")


def test_no_crossing_is_put_on_a_motorway(tmp_path):
    """Pedestrians do not cross a motorway at grade: a detection nearest a motorway (1 m off it,
    a residential street 20 m away) is skipped and counted, not made a crossing node of the
    motorway; a band painted over the street does not put a second node on a motorway beside it."""
    osm = tmp_path / "mw.osm"
    osm.write_text(stamped("""<?xml version='1.0' encoding='UTF-8'?>
<osm version="0.6" generator="test">
  <node id="1" version="2" lat="48.8600000" lon="2.3500000"/>
  <node id="2" version="2" lat="48.8600000" lon="2.3520000"/>
  <node id="3" version="2" lat="48.8601800" lon="2.3500000"/>
  <node id="4" version="2" lat="48.8601800" lon="2.3520000"/>
  <way id="10" version="3"><nd ref="1"/><nd ref="2"/><tag k="highway" v="motorway"/></way>
  <way id="11" version="3"><nd ref="3"/><nd ref="4"/><tag k="highway" v="residential"/></way>
</osm>
"""))
    ways = read_road_ways(osm)
    cr = gpd.GeoDataFrame({"traffic_signals": [False] * 2, "crossing_bearing_deg": [0.0, 0.0],
                           "crossing_length_m": [4.0, 45.0]},
                          geometry=[Point(2.3505, 48.860009), Point(2.3515, 48.86018)], crs=4326)
    xml, stats = osm_review_xml(cr, ways)
    assert (stats["skipped_motorway"], stats["nodes_new"], stats["carriageways"]) == (1, 1, 0)
    root = ET.fromstring(xml)
    assert [int(w.get("id")) for w in root.iter("way")] == [11]


def test_a_mapped_crossing_with_other_paint_is_flagged_zebra_like_ones_left_alone(tmp_path):
    """crossing:markings=lines (two lines across the road, no bars), dots or surface is not the
    zebra the imagery shows: a fixme names the contradiction (the node was left as it was, silently),
    its tags unchanged; zebra:double, ladder, "dots;zebra" and yes agree and are left alone."""
    values = ["lines", "dots", "surface", "zebra:double", "ladder", "dots;zebra", "yes"]
    nodes = "".join(f'  <node id="{2 + k}" version="1" lat="48.8600000" lon="{2.3505 + k * 0.0001:.7f}">'
                    f'<tag k="highway" v="crossing"/><tag k="crossing:markings" v="{v}"/></node>\n'
                    for k, v in enumerate(values))
    refs = "".join(f'<nd ref="{2 + k}"/>' for k in range(len(values)))
    osm = tmp_path / "m.osm"
    osm.write_text(stamped(f"""<?xml version='1.0' encoding='UTF-8'?>
<osm version="0.6" generator="test">
  <node id="1" version="1" lat="48.8600000" lon="2.3500000"/>
{nodes}  <node id="99" version="1" lat="48.8600000" lon="2.3520000"/>
  <way id="10" version="1"><nd ref="1"/>{refs}<nd ref="99"/><tag k="highway" v="residential"/></way>
</osm>
"""))
    mapped = gpd.GeoDataFrame({"crossing_id": range(len(values)), "osm_match_id": [2 + k for k in range(len(values))],
                               "osm_match_type": ["node"] * len(values), "score": [0.95] * len(values)},
                              geometry=[Point(2.3505 + k * 0.0001, 48.86) for k in range(len(values))], crs=4326)
    xml, stats = osm_review_xml(mapped.iloc[:0], read_road_ways(osm), mapped=mapped)
    assert (stats["nodes_flagged"], stats["nodes_marked"]) == (3, 0)
    out = {int(n.get("id")): _tags(n) for n in ET.fromstring(xml).iter("node")}
    assert sorted(out) == [2, 3, 4]
    for k, v in enumerate(values[:3]):
        assert out[2 + k]["crossing:markings"] == v  # theirs, unchanged
        assert f"zebra markings detected here (crossing {k}," in out[2 + k]["fixme"]
        assert f"but the node says crossing:markings={v}; check imagery" in out[2 + k]["fixme"]


def test_a_mapped_crossing_is_marked_only_when_its_own_node_is_within_5_m(tmp_path):
    """The conflation matches a detection to an OSM crossing within 5 m, or within 15 m when their
    bearings agree; the markings go only to a matched node within ``MAPPED_M`` (5 m) of its
    detection. Before, the filter read ``dist_to_osm_m``, the distance to the *nearest* OSM crossing,
    so a detection 2 m from another crossing marked its own matched node 8 m away."""
    from zebra_gis.export.osm import MAPPED_M

    g = pyproj.Geod(ellps="WGS84")
    osm = _one_street(tmp_path / "m.osm", '<tag k="highway" v="crossing"/>')
    for east_m, marked in ((3.0, 1), (8.0, 0)):
        lon, lat, _ = g.fwd(2.351, 48.86, 90.0, east_m)
        mapped = gpd.GeoDataFrame({"crossing_id": [7], "osm_match_id": [2], "osm_match_type": ["node"],
                                   "score": [0.95], "dist_to_osm_m": [2.0]},
                                  geometry=[Point(lon, lat)], crs=4326)
        xml, stats = osm_review_xml(mapped.iloc[:0], read_road_ways(osm), mapped=mapped)
        assert (stats["nodes_marked"], stats["mapped_far"]) == (marked, 1 - marked), east_m
        from zebra_gis.export.osm import review_summary

        assert ("1 matched farther than 5 m from their OSM node placed as new ones (a fixme names that node)"
                in review_summary(stats, "r.osm")) == (not marked)
        node2 = _tags(next(n for n in ET.fromstring(xml).iter("node") if n.get("id") == "2"))
        assert node2.get("crossing:markings") == ("zebra" if marked else None)  # 8 m: node 2 not marked
    from zebra_gis.conflate import NEAR_M
    from zebra_gis.verification_report import OSM_MATCH_DISTANCE_M

    assert MAPPED_M == NEAR_M == OSM_MATCH_DISTANCE_M == 5.0  # one radius: the conflation's near_m
    # in the layer's CRS (metres) as well: the distance is taken on the ellipsoid
    lon, lat, _ = g.fwd(2.351, 48.86, 90.0, 8.0)
    utm = gpd.GeoDataFrame({"crossing_id": [7], "osm_match_id": [2], "osm_match_type": ["node"], "score": [0.95]},
                           geometry=[Point(lon, lat)], crs=4326).to_crs(32631)
    assert osm_review_xml(utm.iloc[:0].to_crs(4326), read_road_ways(osm), mapped=utm)[1]["mapped_far"] == 1


def test_the_export_reports_the_placing_stage_with_nothing_to_place(osm_file, tmp_path):
    """With no crossing to place (none verified and new), "placing the crossings" is reported all
    the same (0 then 1 of 1): it was left out, so a bar giving each stage a third took "writing"
    for the second stage (the QGIS bar stopped at 2/3 and jumped to 100 %, its text from reading
    the OSM file to writing the review file)."""
    from zebra_gis.export.osm import write_osm_review

    g = tmp_path / "det.gpkg"
    gpd.GeoDataFrame({"verified": [False], "osm_status": ["new"], "crossing_bearing_deg": [0.5]},
                     geometry=[Point(2.3503, 48.86003)], crs=4326).to_file(g, layer="crossings")
    calls: list[tuple[int, int, str]] = []
    stats = write_osm_review(g, tmp_path / "review.osm", osm=osm_file,
                             progress=lambda d, t, m: calls.append((d, t, m)))
    assert stats["crossings"] == stats["nodes_new"] == stats["nodes_tagged"] == 0
    read, place, write = "reading the OSM file", "placing the crossings on the roads", "writing the review file"
    assert calls == [(0, 1, read), (1, 1, read), (0, 1, place), (1, 1, place), (0, 1, write), (1, 1, write)]


def test_the_export_reports_its_stages_and_a_cancel_writes_nothing(osm_file, tmp_path):
    """write_osm_review reports progress (reading the OSM file, placing the crossings, writing the
    file) and stops when the callback answers False: no review file, an existing one unchanged, no
    temporary file left (it had no progress hook: the QGIS algorithm could not be cancelled)."""
    from zebra_gis.errors import Cancelled
    from zebra_gis.export.osm import write_osm_review

    g = tmp_path / "det.gpkg"
    gpd.GeoDataFrame({"verified": [True, True], "osm_status": ["new", "new"], "crossing_bearing_deg": [0.5, 0.5]},
                     geometry=[Point(2.3503, 48.86003), Point(2.3514, 48.86003)], crs=4326).to_file(g, layer="crossings")
    calls: list[tuple[int, int, str]] = []
    out = tmp_path / "review.osm"
    stats = write_osm_review(g, out, osm=osm_file, progress=lambda d, t, m: calls.append((d, t, m)))
    assert stats["nodes_new"] + stats["nodes_tagged"] == 2
    read, place, write = "reading the OSM file", "placing the crossings on the roads", "writing the review file"
    assert calls == [(0, 1, read), (1, 1, read), (0, 2, place), (1, 2, place), (2, 2, place), (0, 1, write),
                     (1, 1, write)]
    done = out.read_bytes()
    for k, call in enumerate(calls[:-1]):  # every report until the file is written can cancel
        target = tmp_path / f"cancel{k}.osm"
        for existing in (None, b"<!-- the reviewer's own file -->"):
            if existing is not None:
                target.write_bytes(existing)
            seen: list = []

            def cancel_at(d, t, m, k=k, seen=seen):
                seen.append((d, t, m))
                return len(seen) <= k

            with pytest.raises(Cancelled, match=rf"^cancelled during: {call[2]}$"):
                write_osm_review(g, target, osm=osm_file, overwrite=True, progress=cancel_at)
            assert seen == calls[:k + 1]
            assert (target.read_bytes() == existing) if existing is not None else not target.exists()
            target.unlink(missing_ok=True)
    # the last call comes once the file is written: its answer cannot cancel it any more
    stats2 = write_osm_review(g, out, osm=osm_file, overwrite=True, progress=lambda d, t, m: (d, t) != (1, 1)
                              or m != write)
    assert stats2 == stats and out.read_bytes() == done
    assert sorted(p.name for p in tmp_path.iterdir()) == ["det.gpkg", "review.osm", "t.osm"]
    # read_road_ways alone: its stage, polled every PROGRESS_EVERY_OBJECTS objects (a cancel in the loop)
    import zebra_gis.export.osm as export_osm

    seen2: list = []
    big = tmp_path / "big.osm"
    nodes = "".join(f'  <node id="{i}" version="1" timestamp="2024-05-01T10:00:00Z" lat="48.86" lon="2.35"/>\n'
                    for i in range(100, 100 + 2 * export_osm.PROGRESS_EVERY_OBJECTS + 10))
    big.write_text(f"<?xml version='1.0' encoding='UTF-8'?>\n<osm version=\"0.6\">\n{nodes}</osm>\n")
    read_road_ways(big, progress=lambda d, t, m: seen2.append((d, t, m)))
    assert seen2 == [(0, 1, read)] * 3 + [(1, 1, read)]
    with pytest.raises(Cancelled, match=f"^cancelled during: {read}$"):
        read_road_ways(big, progress=lambda d, t, m: len(seen2) < 6 and not seen2.append(0))
    assert len(seen2) == 6  # stopped at the second poll inside the loop, not at the end


def test_a_crossing_mapped_only_as_a_crossing_way_gets_its_node_on_the_road(tmp_path):
    """A detection the conflation matched to a footway=crossing way (Helsinki maps most crossings
    so, 184 ways) was left out of the review file: routers and most mappers read the crossing
    node on the road, which was left untagged. Its node where the way meets the road is now
    proposed, with the way's own crossing=* value; a way tagged crossing=unmarked is left to the
    mapper (counted), and --no-mapped leaves them all alone."""
    from zebra_gis.export.osm import review_summary, write_osm_review

    def osm(crossing: str):
        return _one_street(tmp_path / f"w_{crossing}.osm", "", crossing_way=f'<tag k="crossing" v="{crossing}"/>')

    def run(crossing: str):  # the run's conflation recorded the matched way's crossing value
        g = tmp_path / f"det_{crossing}.gpkg"
        gpd.GeoDataFrame({"verified": [True], "osm_status": ["mapped"], "osm_match_id": [20],
                          "osm_match_type": ["way"], "osm_crossing": [crossing], "crossing_control": ["uncontrolled"],
                          "crossing_bearing_deg": [0.0], "score": [0.9]},
                         geometry=[Point(2.35101, 48.86)], crs=4326).to_file(g, layer="crossings")
        return g

    g = run("traffic_signals")
    out = tmp_path / "r.osm"
    stats = write_osm_review(g, out, osm=osm("traffic_signals"))
    assert (stats["crossing_ways"], stats["nodes_tagged"], stats["nodes_new"]) == (1, 1, 0)
    node2 = next(n for n in ET.parse(out).getroot().iter("node") if n.get("id") == "2")
    tags = _tags(node2)
    assert node2.get("action") == "modify"
    assert (tags["highway"], tags["crossing"], tags["crossing:markings"]) == ("crossing", "traffic_signals", "zebra")
    assert "crossing=traffic_signals as crossing way 20 says" in tags["fixme"]
    assert "OSM maps it as crossing way 20: this is its node on the road" in tags["fixme"]
    assert "1 on crossing ways" in review_summary(stats, out)
    # the way says no paint: nothing proposed, counted
    s2 = write_osm_review(run("unmarked"), tmp_path / "r2.osm", osm=osm("unmarked"))
    assert (s2["crossing_ways_unmarked"], s2["nodes_tagged"], s2["nodes_new"]) == (1, 0, 0)
    # --no-mapped: the mapped ones (way-matched too) are left alone
    s3 = write_osm_review(g, tmp_path / "r3.osm", osm=osm("traffic_signals"), mapped=False)
    assert (s3["crossing_ways"], s3["nodes_tagged"], s3["nodes_new"]) == (0, 0, 0)


def test_the_far_half_matched_to_a_crossing_way_gets_no_second_node_beside_the_mapped_one(tmp_path):
    """A crossing mapped as a highway=crossing node on the road and a footway=crossing way through
    it, seen as two detections (the near half 0.6 m from the node, the far half 6 m up the way):
    the conflation gives the node to the near half and the way to the far one. The way's row was
    proposed as "its node on the road", a second crossing node 1.0 m beside the mapped node (the
    walking line meets the road there); it is that node, handled as mapped."""
    from shapely.geometry import LineString

    from zebra_gis.conflate import conflate_with_osm
    from zebra_gis.export.osm import write_osm_review

    osm = _one_street(tmp_path / "twin.osm", '<tag k="highway" v="crossing"/><tag k="crossing" v="uncontrolled"/>',
                      crossing_way='<tag k="crossing" v="uncontrolled"/>', way_half_deg=0.00008)
    crossings = gpd.GeoDataFrame(
        {"osm_id": [2, 20], "osm_type": ["node", "way"], "crossing": ["uncontrolled"] * 2},
        geometry=[Point(2.351, 48.86), LineString([(2.351, 48.85992), (2.351, 48.86), (2.351, 48.86008)])],
        crs=4326).to_crs(32631)
    det = gpd.GeoDataFrame({"crossing_bearing_deg": [0.0, 0.0]},
                           geometry=[Point(2.351, 48.8600054), Point(2.351, 48.860054)], crs=4326).to_crs(32631)
    det = conflate_with_osm(det, crossings)[0]
    assert list(det["osm_match_type"]) == ["node", "way"] and list(det["osm_status"]) == ["mapped"] * 2
    det = det.to_crs(4326).assign(verified=True, score=0.9, crossing_control="uncontrolled")
    g = tmp_path / "det.gpkg"
    det.to_file(g, layer="crossings")
    out = tmp_path / "r.osm"
    stats = write_osm_review(g, out, osm=osm)
    assert (stats["nodes_new"], stats["ways_modified"], stats["crossing_ways"]) == (0, 0, 0)
    assert (stats["skipped_mapped"], stats["nodes_marked"]) == (1, 1)
    ids = sorted(int(n.get("id")) for n in ET.parse(out).getroot().iter("node") if n.get("action") == "modify")
    assert ids == [2]  # the mapped node given its markings once, no new node beside it


def test_a_mapped_crossing_tagged_informal_is_flagged_not_given_zebra_markings(tmp_path):
    """crossing=informal says the place is neither marked nor designated (normalise_crossing reads it
    as unmarked, and a crossing way so tagged is left alone): a zebra matched to such a node is a
    contradiction named in a fixme; crossing:markings=zebra was added beside crossing=informal."""
    osm = _one_street(tmp_path / "i.osm", '<tag k="highway" v="crossing"/><tag k="crossing" v="informal"/>')
    mapped = gpd.GeoDataFrame({"crossing_id": [3], "osm_match_id": [2], "osm_match_type": ["node"], "score": [0.95]},
                              geometry=[Point(2.351, 48.86)], crs=4326)
    xml, stats = osm_review_xml(mapped.iloc[:0], read_road_ways(osm), mapped=mapped)
    assert (stats["nodes_flagged"], stats["nodes_marked"]) == (1, 0)
    tags = _tags(next(n for n in ET.fromstring(xml).iter("node") if n.get("id") == "2"))
    assert "crossing:markings" not in tags and tags["crossing"] == "informal"
    assert "but the node says crossing=informal" in tags["fixme"]


def test_a_crossing_way_without_a_crossing_value_gets_no_crossing_nan(tmp_path):
    """A way-matched crossing whose osm_crossing is NULL in the GeoPackage (read back as NaN in a
    string column beside a row that has one) got ``crossing=nan`` from the way, "as crossing way 20
    says"; it gets the crossing_control guess, as a new crossing does."""
    from zebra_gis.export.osm import write_osm_review

    osm = _one_street(tmp_path / "w.osm", "", crossing_way="", extra="""\
  <node id="6" version="1" lat="48.8599500" lon="2.3500500"/>
  <node id="7" version="1" lat="48.8600500" lon="2.3500500"/>
  <way id="21" version="1"><nd ref="6"/><nd ref="7"/><tag k="highway" v="footway"/>
    <tag k="footway" v="crossing"/><tag k="crossing" v="traffic_signals"/></way>
""")
    g = tmp_path / "det.gpkg"
    gpd.GeoDataFrame({"verified": [True, True], "osm_status": ["mapped"] * 2, "osm_match_id": [20, 21],
                      "osm_match_type": ["way"] * 2, "osm_crossing": [None, "traffic_signals"],
                      "crossing_control": ["uncontrolled"] * 2, "crossing_bearing_deg": [0.0, 0.0],
                      "score": [0.9, 0.9]},
                     geometry=[Point(2.35101, 48.86), Point(2.35051, 48.86)], crs=4326).to_file(g, layer="crossings")
    out = tmp_path / "r.osm"
    stats = write_osm_review(g, out, osm=osm)
    assert stats["crossing_ways"] == 2
    values = sorted(_tags(n)["crossing"] for n in ET.parse(out).getroot().iter("node") if n.get("action"))
    assert values == ["traffic_signals", "uncontrolled"]


def test_a_crossing_ways_node_that_is_new_says_it_is_not_on_the_way(tmp_path):
    """A crossing OSM maps only as a crossing way that crosses the road without a node there (or
    ends on a road junction, no place for a crossing node): its node on the road is a new one, on
    no footway, and its fixme said "this is its node on the road" (Monaco, a detection on each of
    the 15 crossing ways without a crossing node: 3 new nodes so, one 1.0 m beside the junction of
    way 446542425). It names the way to join it to; the way's own node, tagged, keeps the note."""
    from zebra_gis.export.osm import write_osm_review

    osm = _one_street(tmp_path / "w.osm", "", crossing_way="", extra="""\
  <node id="6" version="1" lat="48.8599500" lon="2.3505000"/>
  <node id="7" version="1" lat="48.8600500" lon="2.3505000"/>
  <way id="21" version="1"><nd ref="6"/><nd ref="7"/><tag k="highway" v="footway"/>
    <tag k="footway" v="crossing"/></way>
""")
    g = tmp_path / "det.gpkg"
    gpd.GeoDataFrame({"verified": [True, True], "osm_status": ["mapped"] * 2, "osm_match_id": [20, 21],
                      "osm_match_type": ["way"] * 2, "osm_crossing": ["", ""], "crossing_control": ["uncontrolled"] * 2,
                      "crossing_bearing_deg": [0.0, 0.0], "score": [0.9, 0.9]},
                     geometry=[Point(2.35101, 48.86), Point(2.35051, 48.86)], crs=4326).to_file(g, layer="crossings")
    out = tmp_path / "r.osm"
    stats = write_osm_review(g, out, osm=osm)
    assert (stats["crossing_ways"], stats["nodes_tagged"], stats["nodes_new"]) == (2, 1, 1)
    fixme = {int(n.get("id")): _tags(n)["fixme"] for n in ET.parse(out).getroot().iter("node") if n.get("action")}
    assert sorted(fixme) == [-1, 2]
    assert "OSM maps it as crossing way 20: this is its node on the road" in fixme[2]
    assert "this node is not on OSM's crossing way 21: join the two" in fixme[-1]
    assert "this is its node on the road" not in fixme[-1] and len(fixme[-1]) <= 255


def test_a_crossing_way_gets_its_own_junction_node_not_another_footways(tmp_path):
    """A crossing OSM maps only as crossing way 20, which meets the road at node 9; another footway
    meets the road at node 2, 0.7 m from where the detection's walking line meets the road (node 9
    1.5 m). The export tagged node 2, the nearer footway junction, and its fixme called it the
    crossing way's node on the road (Monaco, a detection on each of the 15 crossing ways without a
    crossing node: 1 such node, 25191478 for way 834313097). The crossing way's own junction is
    taken; a junction of another footway, where it is the only one, says it is not on the way."""
    from zebra_gis.export.osm import write_osm_review

    def osm(name: str, crossing_refs: str):
        path = tmp_path / name
        path.write_text(stamped(f"""<?xml version='1.0' encoding='UTF-8'?>
<osm version="0.6" generator="test">
  <node id="1" version="1" lat="48.8600000" lon="2.3500000"/>
  <node id="2" version="1" lat="48.8600000" lon="2.3510000"/>
  <node id="9" version="1" lat="48.8600000" lon="2.3510300"/>
  <node id="3" version="1" lat="48.8600000" lon="2.3520000"/>
  <node id="4" version="1" lat="48.8599500" lon="2.3510300"/>
  <node id="5" version="1" lat="48.8600500" lon="2.3510300"/>
  <node id="31" version="1" lat="48.8601000" lon="2.3510000"/>
  <way id="10" version="1"><nd ref="1"/><nd ref="2"/><nd ref="9"/><nd ref="3"/><tag k="highway" v="residential"/></way>
  <way id="30" version="1"><nd ref="2"/><nd ref="31"/><tag k="highway" v="footway"/></way>
  <way id="20" version="1">{crossing_refs}<tag k="highway" v="footway"/><tag k="footway" v="crossing"/></way>
</osm>
"""))
        return path

    g = tmp_path / "det.gpkg"
    gpd.GeoDataFrame({"verified": [True], "osm_status": ["mapped"], "osm_match_id": [20], "osm_match_type": ["way"],
                      "osm_crossing": [""], "crossing_control": ["uncontrolled"], "crossing_bearing_deg": [0.0],
                      "score": [0.9]}, geometry=[Point(2.35101, 48.86)], crs=4326).to_file(g, layer="crossings")
    out = tmp_path / "r.osm"
    stats = write_osm_review(g, out, osm=osm("joined.osm", '<nd ref="4"/><nd ref="9"/><nd ref="5"/>'))
    assert (stats["crossing_ways"], stats["nodes_tagged"], stats["nodes_new"]) == (1, 1, 0)
    fixme = {int(n.get("id")): _tags(n)["fixme"] for n in ET.parse(out).getroot().iter("node") if n.get("action")}
    assert list(fixme) == [9] and "OSM maps it as crossing way 20: this is its node on the road" in fixme[9]
    # the crossing way crosses the road without a node: node 2 (another footway's junction) is
    # tagged, and says the crossing way is not on it
    stats = write_osm_review(g, out, osm=osm("unjoined.osm", '<nd ref="4"/><nd ref="5"/>'), overwrite=True)
    fixme = {int(n.get("id")): _tags(n)["fixme"] for n in ET.parse(out).getroot().iter("node") if n.get("action")}
    assert list(fixme) == [2] and "this node is not on OSM's crossing way 20: join the two" in fixme[2]
    assert "this is its node on the road" not in fixme[2]


def test_one_band_over_both_carriageways_marks_the_crossing_node_on_each(tmp_path):
    """A crossing way over a dual carriageway with a crossing node on each (nodes 2 and 12, 10 m
    apart), seen as one band painted over both (12 m long), matched to node 2: node 12, under the
    same paint, got no crossing:markings (Monaco, a detection between the two nodes of each of the
    18 crossing ways whose nodes a 12 m band covers: 0 of 18 had both nodes marked, now 17). A
    shorter band (8 m) does not reach node 12 and leaves it alone, nor does one ending 1 m short."""
    path = tmp_path / "dual.osm"
    path.write_text(stamped("""<?xml version='1.0' encoding='UTF-8'?>
<osm version="0.6" generator="test">
  <node id="1" version="1" lat="48.8600000" lon="2.3500000"/>
  <node id="2" version="1" lat="48.8600000" lon="2.3510000"><tag k="highway" v="crossing"/></node>
  <node id="3" version="1" lat="48.8600000" lon="2.3520000"/>
  <node id="11" version="1" lat="48.8600900" lon="2.3520000"/>
  <node id="12" version="1" lat="48.8600900" lon="2.3510000"><tag k="highway" v="crossing"/></node>
  <node id="13" version="1" lat="48.8600900" lon="2.3500000"/>
  <way id="10" version="1"><nd ref="1"/><nd ref="2"/><nd ref="3"/><tag k="highway" v="primary"/><tag k="oneway" v="yes"/></way>
  <way id="14" version="1"><nd ref="11"/><nd ref="12"/><nd ref="13"/><tag k="highway" v="primary"/><tag k="oneway" v="yes"/></way>
  <node id="4" version="1" lat="48.8599500" lon="2.3510000"/>
  <node id="5" version="1" lat="48.8601400" lon="2.3510000"/>
  <way id="20" version="1"><nd ref="4"/><nd ref="2"/><nd ref="12"/><nd ref="5"/><tag k="highway" v="footway"/>
    <tag k="footway" v="crossing"/></way>
</osm>
"""))
    ways = read_road_ways(path)

    def marked(length_m: float) -> tuple[list[int], dict[str, int]]:
        mapped = gpd.GeoDataFrame({"crossing_id": [3], "osm_match_id": [2], "osm_match_type": ["node"], "score": [0.95],
                                   "crossing_bearing_deg": [0.0], "crossing_length_m": [length_m]},
                                  geometry=[Point(2.351, 48.86004)], crs=4326)
        xml, stats = osm_review_xml(mapped.iloc[:0], ways, mapped=mapped)
        nodes = sorted(int(n.get("id")) for n in ET.fromstring(xml).iter("node")
                       if n.get("action") == "modify" and _tags(n).get("crossing:markings") == "zebra")
        return nodes, stats

    nodes, stats = marked(12.0)
    assert nodes == [2, 12] and (stats["nodes_marked"], stats["carriageways"]) == (2, 1)
    assert marked(8.0)[0] == [2] and marked(9.0)[0] == [2]  # node 12 5.6 m off: beyond a 4.5 m half
    # a cycle crossing mapped on the same carriageway 1.5 m beside the zebra's node, under its band:
    # another crossing, not the zebra's second node (it was given crossing:markings=zebra)
    cycle = '<node id="6" version="1" lat="48.8600000" lon="2.3510200"><tag k="highway" v="crossing"/></node>'
    path.write_text(path.read_text().replace('<nd ref="2"/><nd ref="3"/>', '<nd ref="2"/><nd ref="6"/><nd ref="3"/>')
                    .replace("</osm>", stamped(cycle) + "\n</osm>"))
    ways = read_road_ways(path)
    assert 6 in ways.nodes and marked(12.0)[0] == [2, 12]


def test_a_crossing_matched_to_a_node_down_the_road_is_proposed_naming_it_not_dropped(tmp_path):
    """The conflation's 15 m bearing rule matches a detection 12.2 m along the carriageway from OSM
    crossing node 25177986 (Monaco, a synth render of a 300 m block: a crossing of its own, on a
    junction arm) to that node; the export counted it in ``mapped_far`` and wrote nothing, a real
    crossing dropped silently. Now it is placed as a new crossing is, its fixme naming the node and
    its distance and saying what to do if it is the same crossing (the /work/shared Monaco extract,
    a detection 8 m along the road from each of its 434 crossing nodes: 429 ``mapped_far``, 3 nodes
    proposed before, 408 now, 405 naming the node). The far half of a crossing, 8 m along its
    walking line over a wide road (matched by bearing too), lands on that node: marked, no new one."""
    from zebra_gis.export.osm import review_summary

    g = pyproj.Geod(ellps="WGS84")
    osm = _one_street(tmp_path / "m.osm", '<tag k="highway" v="crossing"/>')
    ways = read_road_ways(osm)
    lon, lat, _ = g.fwd(2.351, 48.86, 90.0, 12.2)  # 12.2 m east along the street of node 2
    mapped = gpd.GeoDataFrame({"crossing_id": [7], "osm_match_id": [2], "osm_match_type": ["node"], "score": [0.95],
                               "crossing_bearing_deg": [0.0], "crossing_length_m": [4.0],
                               "crossing_control": ["uncontrolled"]}, geometry=[Point(lon, lat)], crs=4326)
    xml, stats = osm_review_xml(mapped.iloc[:0], ways, mapped=mapped)
    assert (stats["mapped_far"], stats["nodes_new"], stats["nodes_marked"], stats["ways_modified"]) == (1, 1, 0, 1)
    new = [n for n in ET.fromstring(xml).iter("node") if int(n.get("id")) < 0]
    assert len(new) == 1
    tags = _tags(new[0])
    assert (tags["highway"], tags["crossing:markings"]) == ("crossing", "zebra")
    # (the whole wording would be 260 characters: the shorter one of each part, every part kept)
    assert "crossing node 2 12.2 m off: if the same, delete this node (or move 2 here)" in tags["fixme"]
    assert "(crossing 7, score 0.95, classifier nan, walking bearing 0.0 deg)" in tags["fixme"]
    assert len(tags["fixme"]) <= 255 and tags["fixme"].endswith("check imagery, delete this fixme")
    assert abs(g.inv(float(new[0].get("lon")), float(new[0].get("lat")), lon, 48.86)[2]) < 0.05  # on the street
    assert "1 matched farther than 5 m from their OSM node placed as new ones" in review_summary(stats, "r.osm")
    # the far half of node 2's crossing, 8 m north along its walking line: its foot on the street is node 2
    lon8, lat8, _ = g.fwd(2.351, 48.86, 0.0, 8.0)
    half = mapped.assign(geometry=[Point(lon8, lat8)])
    xml, stats = osm_review_xml(half.iloc[:0], ways, mapped=half)
    assert (stats["mapped_far"], stats["nodes_new"], stats["nodes_marked"], stats["skipped_mapped"]) == (1, 0, 1, 1)
    assert _tags(next(n for n in ET.fromstring(xml).iter("node") if n.get("id") == "2"))["crossing:markings"] == "zebra"


def test_the_summary_says_the_second_carriageway_nodes_are_new_or_marked():
    """``carriageways`` counts new nodes on a second carriageway and existing crossing nodes there
    only given markings; the line said "crossings painted over both carriageways given a node on
    each", untrue of the marked ones."""
    from zebra_gis.export.osm import review_summary

    stats = {"nodes_new": 0, "ways_modified": 0, "nodes_tagged": 0, "nodes_marked": 2, "nodes_flagged": 0,
             "duplicates": 0, "skipped_far": 0, "carriageways": 1}
    line = review_summary(stats, "r.osm")
    assert "2 OSM crossings given crossing:markings=zebra, 1 of these nodes (new or marked) on a second " \
           "carriageway under the band of a crossing painted over both, " in line
    assert "given a node on each" not in line


def test_a_crossing_way_over_one_carriageway_names_the_other_carriageways_crossing_way(tmp_path):
    """A crossing over a dual carriageway mapped as two crossing ways, one per carriageway, meeting
    on the median (way 20 over way 10 through node 2, way 21 over way 14 through node 12), no
    crossing node; one band painted over both, matched to way 20. Its node on the other carriageway
    is way 21's junction, and its fixme said "this node is not on OSM's crossing way 20: join the
    two" (a wrong edit: way 20 ends on the median). It names way 21; where a plain footway meets
    that carriageway nearer the walking line (node 15, 0.4 m; node 12 1.5 m), the crossing way's
    junction is still taken (node 15 was, with the "join" fixme)."""

    def review(lon12: str, footway: str = "") -> dict[int, str]:
        path = tmp_path / f"dual{lon12}.osm"
        path.write_text(stamped(f"""<?xml version='1.0' encoding='UTF-8'?>
<osm version="0.6" generator="test">
  <node id="1" version="1" lat="48.8600000" lon="2.3500000"/>
  <node id="2" version="1" lat="48.8600000" lon="2.3510000"/>
  <node id="3" version="1" lat="48.8600000" lon="2.3520000"/>
  <node id="11" version="1" lat="48.8600900" lon="2.3520000"/>
  <node id="12" version="1" lat="48.8600900" lon="{lon12}"/>
  <node id="15" version="1" lat="48.8600900" lon="2.3510050"/>
  <node id="13" version="1" lat="48.8600900" lon="2.3500000"/>
  <node id="16" version="1" lat="48.8601400" lon="2.3510050"/>
  <way id="10" version="1"><nd ref="1"/><nd ref="2"/><nd ref="3"/><tag k="highway" v="primary"/><tag k="oneway" v="yes"/></way>
  <way id="14" version="1"><nd ref="11"/><nd ref="12"/>{footway and '<nd ref="15"/>'}<nd ref="13"/><tag k="highway" v="primary"/>
    <tag k="oneway" v="yes"/></way>
  <node id="4" version="1" lat="48.8599500" lon="2.3510000"/>
  <node id="6" version="1" lat="48.8600450" lon="2.3510000"/>
  <node id="5" version="1" lat="48.8601400" lon="2.3510000"/>
  <way id="20" version="1"><nd ref="4"/><nd ref="2"/><nd ref="6"/><tag k="highway" v="footway"/><tag k="footway" v="crossing"/></way>
  <way id="21" version="1"><nd ref="6"/><nd ref="12"/><nd ref="5"/><tag k="highway" v="footway"/><tag k="footway" v="crossing"/></way>
  {footway}
</osm>
"""))
        cr = gpd.GeoDataFrame({"verified": [True], "osm_status": ["mapped"], "osm_match_id": [20],
                               "osm_match_type": ["way"], "_crossing_way": [20], "osm_crossing": [""],
                               "crossing_control": ["uncontrolled"], "crossing_bearing_deg": [0.0],
                               "crossing_length_m": [12.0], "score": [0.9]},
                              geometry=[Point(2.351, 48.860045)], crs=4326)
        xml, stats = osm_review_xml(cr, read_road_ways(path))
        assert (stats["crossing_ways"], stats["nodes_tagged"], stats["nodes_new"], stats["carriageways"]) == (1, 2, 0, 1)
        return {int(n.get("id")): _tags(n)["fixme"] for n in ET.fromstring(xml).iter("node") if n.get("action")}

    fixme = review("2.3510000")
    assert sorted(fixme) == [2, 12]
    assert "OSM maps it as crossing way 20: this is its node on the road" in fixme[2]
    assert "OSM maps it as crossing way 21: this is its node on the road" in fixme[12]
    assert "join the two" not in fixme[12]
    fixme = review("2.3510200", footway='<way id="30" version="1"><nd ref="15"/><nd ref="16"/><tag k="highway" v="footway"/></way>')
    assert sorted(fixme) == [2, 12] and "OSM maps it as crossing way 21: this is its node on the road" in fixme[12]


def test_a_fixme_of_many_notes_keeps_to_the_255_characters_of_the_osm_api(tmp_path):
    """A crossing matched 12.2 m from crossing node 11000000002 (mapped_far: placed, its fixme
    naming the node) 1 m from a node of the street mapped ``crossing=no`` (node ids of today's
    length, 11 digits): the fixme was 294 characters (the notes were not shortened, only the
    detection's description, to "…"), which the OSM API refuses on upload; now it keeps to 255 in
    the shorter wordings, both node ids and the instruction to delete it kept, and the crossing's own
    description (once cut to "z…")."""
    g = pyproj.Geod(ellps="WGS84")
    lon, lat, _ = g.fwd(2.351, 48.86, 90.0, 12.2)  # 12.2 m east along the street of the crossing node
    lon_no, _, _ = g.fwd(2.351, 48.86, 90.0, 13.2)  # a node of the street 1 m on: crossing=no
    osm = tmp_path / "m.osm"
    osm.write_text(stamped(f"""<?xml version='1.0' encoding='UTF-8'?>
<osm version="0.6" generator="test">
  <node id="11000000001" version="1" lat="48.8600000" lon="2.3500000"/>
  <node id="11000000002" version="1" lat="48.8600000" lon="2.3510000"><tag k="highway" v="crossing"/></node>
  <node id="11000000004" version="1" lat="48.8600000" lon="{lon_no:.7f}"><tag k="crossing" v="no"/></node>
  <node id="11000000003" version="1" lat="48.8600000" lon="2.3520000"/>
  <way id="10" version="1"><nd ref="11000000001"/><nd ref="11000000002"/><nd ref="11000000004"/>
    <nd ref="11000000003"/><tag k="highway" v="residential"/></way>
</osm>
"""))
    ways = read_road_ways(osm)
    mapped = gpd.GeoDataFrame({"crossing_id": [7], "osm_match_id": [11000000002], "osm_match_type": ["node"],
                               "score": [0.95], "crossing_bearing_deg": [0.0], "crossing_length_m": [4.0],
                               "crossing_control": ["uncontrolled"]}, geometry=[Point(lon, lat)], crs=4326)
    xml, stats = osm_review_xml(mapped.iloc[:0], ways, mapped=mapped)
    assert (stats["mapped_far"], stats["nodes_new"]) == (1, 1)
    new = [n for n in ET.fromstring(xml).iter("node") if int(n.get("id")) < 0]
    fixme = _tags(new[0])["fixme"]
    assert len(fixme) <= 255 and fixme.endswith("; check imagery, delete this fixme") and "…" not in fixme
    assert "but node 11000000004 1.0 m off says crossing=no; crossing node 11000000002 12.2 m " \
           "off: if the same, delete this node" in fixme and "(crossing 7, score 0.95" in fixme


def test_a_fixme_keeps_the_crossings_own_description_and_each_notes_instruction():
    """The notes (a crossing node far off, a crossing=no node nearby, a crossing way) took the
    fixme's 255 characters first and the crossing's own description was cut: the demo's crossing 71,
    13.2 m from crossing node 3924345459, read "zebra markings detected (cros…", and with a
    crossing=no node beside it too (11-digit ids) "z…", a crossing way's "…". Now the parts take
    shorter wordings in turn: the crossing's id and score, each node and way named and what the
    mapper is to do are kept, nothing cut, in the longest cases the export writes (255 at most)."""
    from zebra_gis.export.osm import _crossing_tags, _off_way_tags

    row = pd.Series({"crossing_id": 12345, "score": 0.951, "cls_score": 0.998, "crossing_bearing_deg": 161.04,
                     "orientation_method": "road", "crossing_control": "uncontrolled"})
    no = "but node 11000000004, 1.0 m from the detection, says crossing=no"
    far = ("crossing node 11000000002 12.2 m off: if the same crossing, delete this node "
           "(move 11000000002 here if off the paint)")
    way = "OSM maps it as crossing way 1100000000: this is its node on the road"
    said = "as crossing way 1100000000 says"
    cases = {
        "far": (_crossing_tags(row, "0.1.0", but=far), ["crossing node 11000000002 12.2 m off: if the same, "
                                                        "delete this node (or move 11000000002 here)"]),
        "far, no": (_crossing_tags(row, "0.1.0", but=f"{no}; {far}"),
                    ["but node 11000000004 1.0 m off says crossing=no",
                     "crossing node 11000000002 12.2 m off: if the same, delete this node"]),
        "far, no, signals": (_crossing_tags(row.drop("crossing_control"), "0.1.0", but=f"{no}; {far}", control="x"),
                             ["crossing=traffic_signals?", "but node 11000000004 1.0 m off says crossing=no",
                              "crossing node 11000000002 12.2 m off: if the same, delete this node"]),
        "way, no": (_crossing_tags(row, "0.1.0", but=f"{no}; {way}", control="traffic_signals", said_by=said),
                    ["crossing tag as way 1100000000 says", "but node 11000000004 1.0 m off says crossing=no",
                     "node of OSM crossing way 1100000000"]),
        "way, no, join": (_off_way_tags(row, "0.1.0", None, but=no, way_id=1100000000, crossing_at={},
                                        control="traffic_signals", said_by=said),
                          ["but node 11000000004 1.0 m off says crossing=no", "join it to OSM crossing way 1100000000"]),
        "way, no, other way": (_off_way_tags(row, "0.1.0", 11000000009, but=no, way_id=1100000000,
                                             crossing_at={11000000009: {1100000001}}, control="traffic_signals",
                                             said_by=said),
                               ["but node 11000000004 1.0 m off says crossing=no", "node of OSM crossing way 1100000001"]),
    }
    lengths = {}
    for name, (tags, notes) in cases.items():
        fixme = tags["fixme"]
        lengths[name] = len(fixme)
        assert fixme.startswith("zebra_gis 0.1.0: zebra markings detected (crossing 12345, score 0.95"), (name, fixme)
        assert fixme.endswith("; check imagery, delete this fixme") and "…" not in fixme, (name, fixme)
        assert all(n in fixme for n in notes), (name, fixme)
    assert lengths == {"far": 248, "far, no": 253, "far, no, signals": 248, "way, no": 253, "way, no, join": 239,
                       "way, no, other way": 253}
    # a fixme that fits keeps its whole wording
    short = _crossing_tags(row.drop(["orientation_method"]), "0.1.0")["fixme"]
    assert short == ("zebra_gis 0.1.0: zebra markings detected (crossing 12345, score 0.95, classifier 1.00, walking "
                     "bearing 161.0 deg); crossing=uncontrolled guessed from nearby OSM crossings; check imagery, "
                     "delete this fixme")


CLIPPED = """<?xml version='1.0' encoding='UTF-8'?>
<osm version="0.6" generator="test">
  <node id="1" version="2" lat="48.8600000" lon="2.3500000"/>
  <node id="2" version="2" lat="48.8600000" lon="2.3510000"/>
  <node id="3" version="2" lat="48.8600000" lon="2.3520000"/>
  <node id="4" version="2" lat="48.8601200" lon="2.3500000"/>
  <node id="5" version="2" lat="48.8601200" lon="2.3520000"/>
  <node id="6" version="2" lat="48.8599000" lon="2.3510000"/>
  <way id="10" version="4"><nd ref="1"/><nd ref="2"/><nd ref="3"/><tag k="highway" v="service"/></way>
  <way id="11" version="9"><nd ref="998"/><nd ref="4"/><nd ref="5"/><nd ref="999"/>
    <tag k="highway" v="secondary"/><tag k="name" v="Rue Coupée"/></way>
  <way id="12" version="3"><nd ref="2"/><nd ref="997"/><tag k="highway" v="residential"/></way>
  <way id="13" version="1"><nd ref="2"/><nd ref="6"/><tag k="highway" v="footway"/></way>
</osm>
"""


def test_a_crossing_on_a_road_the_extract_clipped_is_skipped_not_put_on_the_next_road(tmp_path):
    """A road way of a clipped extract that references nodes the file lacks is never modified; a
    crossing on it went to the nearest complete way instead: in the /work/shared Helsinki extract
    (60 such road ways), a detection on each of 16 of them gave 2 new nodes and 2 tagged ones on
    other roads 4.3-14.9 m off (Aleksanterinkatu's crossing a node of a service way 14.9 m away).
    Here the secondary way 11 is clipped at both ends, 13.3 m north of a complete service way: a
    crossing 1.1 m from it was inserted into the service way 12.2 m off. It is now skipped
    (``skipped_clipped``) and no way is modified."""
    from zebra_gis.export.gpkg import write_geopackage
    from zebra_gis.export.osm import review_summary, write_osm_review

    osm = tmp_path / "clipped.osm"
    osm.write_text(stamped(CLIPPED))
    g = tmp_path / "det.gpkg"
    on_clipped = Point(2.3515, 48.86011)  # 1.1 m south of the clipped way 11, 12.2 m north of way 10
    layer = gpd.GeoDataFrame({"crossing_id": [1], "verified": [True], "osm_status": ["new"],
                              "crossing_bearing_deg": [0.5]}, geometry=[on_clipped], crs=4326)
    write_geopackage(g, {"crossings": layer}, run_info={"osm": str(osm)})
    stats = write_osm_review(g, tmp_path / "r.osm")
    assert stats["nodes_new"] == 0 and stats["ways_modified"] == 0 and stats["skipped_clipped"] == 1
    ways = read_road_ways(osm)
    assert set(ways.ways) == {10} and set(ways.clipped) == {11, 12}
    root = ET.parse(tmp_path / "r.osm").getroot()
    assert root.get("upload") == "false"
    assert not list(root.iter("way")) and not [n for n in root.iter("node") if n.get("action")]
    assert "1 on road ways the OSM file clipped skipped" in review_summary(stats, "r.osm")
    # the same crossing on the complete way is proposed on it, as before
    layer.geometry = [Point(2.3515, 48.860005)]
    write_geopackage(g, {"crossings": layer}, run_info={"osm": str(osm)}, overwrite=True)
    stats = write_osm_review(g, tmp_path / "r.osm", overwrite=True)
    assert stats["skipped_clipped"] == 0 and stats["nodes_new"] == 1
    way = next(ET.parse(tmp_path / "r.osm").getroot().iter("way"))
    assert way.get("id") == "10" and way.get("version") == "4" and way.get("action") == "modify"


def test_a_crossing_node_mapped_on_a_clipped_road_is_still_marked(tmp_path):
    """A crossing on a crossing node the file maps on a clipped road way is mapped: the node gets
    crossing:markings=zebra (only its tags change, no way). The clipped-way skip of 23c5ada came
    first and counted it skipped_clipped, the node left unmarked (cc022f7: marked)."""
    xml = CLIPPED.replace('  <node id="5"', '  <node id="7" version="2" lat="48.8601200" lon="2.3515000">'
                          '<tag k="highway" v="crossing"/></node>\n  <node id="5"')
    xml = xml.replace('<nd ref="4"/><nd ref="5"/>', '<nd ref="4"/><nd ref="7"/><nd ref="5"/>')
    osm = tmp_path / "clipped7.osm"
    osm.write_text(stamped(xml))
    ways = read_road_ways(osm)
    assert set(ways.clipped) == {11, 12} and ways.clipped[11] == [998, 4, 7, 5, 999]
    cr = gpd.GeoDataFrame({"score": [0.9], "cls_score": [0.95], "crossing_bearing_deg": [0.5]},
                          geometry=[Point(2.3515, 48.860115)], crs=4326)  # 0.6 m south of node 7
    out, stats = osm_review_xml(cr, ways)
    assert (stats["skipped_mapped"], stats["nodes_marked"], stats["skipped_clipped"]) == (1, 1, 0)
    assert stats["nodes_new"] == 0 and stats["ways_modified"] == 0
    root = ET.fromstring(out)
    node7 = next(n for n in root.iter("node") if n.get("id") == "7")
    assert node7.get("action") == "modify"
    assert {t.get("k"): t.get("v") for t in node7.iter("tag")}["crossing:markings"] == "zebra"
    assert not list(root.iter("way"))
    # not marking: still mapped, nothing changed
    out, stats = osm_review_xml(cr, ways, mark_mapped=False)
    assert (stats["skipped_mapped"], stats["nodes_marked"], stats["skipped_clipped"]) == (1, 0, 0)


def test_a_junction_with_a_clipped_road_is_a_junction(tmp_path):
    """Node 2 joins the complete service way 10, the footway 13 and the residential way 12, which
    the extract clipped (node 997 absent): three road segments, a junction, where no crossing node
    goes (JOSM's validator, and a crossing of which road?). Counted from the complete ways only, it
    had two, and a crossing 1 m beside it was put on it, as on a footway's node. Now a new node is
    inserted into way 10 beside it, 1 m from the junction."""
    osm = tmp_path / "clipped.osm"
    osm.write_text(stamped(CLIPPED))
    g = pyproj.Geod(ellps="WGS84")
    lon, lat, _ = g.fwd(2.3510, 48.86, 90.0, 1.0)  # 1 m east of node 2, on way 10
    cr = gpd.GeoDataFrame({"score": [0.9], "cls_score": [0.95], "crossing_bearing_deg": [0.5]},
                          geometry=[Point(lon, lat)], crs=4326)
    xml, stats = osm_review_xml(cr, read_road_ways(osm))
    assert stats["nodes_tagged"] == 0 and stats["nodes_new"] == 1 and stats["ways_modified"] == 1
    root = ET.fromstring(xml)
    node2 = next(n for n in root.iter("node") if n.get("id") == "2")
    assert node2.get("action") is None and not list(node2.iter("tag"))
    new = next(n for n in root.iter("node") if int(n.get("id")) < 0)
    d = g.inv(float(new.get("lon")), float(new.get("lat")), 2.3510, 48.86)[2]
    assert d == pytest.approx(1.0, abs=0.05)
    way = next(root.iter("way"))
    assert [int(nd.get("ref")) for nd in way.iter("nd")] == [1, 2, int(new.get("id")), 3]


def test_tag_values_cut_at_255_characters_and_a_mappers_fixme_joined_up_to_exactly_255():
    """fit_tag_value keeps 255 characters (the OSM API's limit), the last "…", separators before
    it dropped; with_own_fixme joins the node's fixme and ours with "; " up to 255 characters
    exactly, puts ours in fixme:zebra_gis at 256, keeps the node's own other values and does not
    repeat a fixme that is already the node's."""
    from zebra_gis.export.osm import MAX_TAG_CHARS, fit_tag_value, with_own_fixme

    assert MAX_TAG_CHARS == 255
    assert fit_tag_value("a" * 255) == "a" * 255
    cut = fit_tag_value("a" * 300)
    assert len(cut) == 255 and cut == "a" * 254 + "…"
    assert fit_tag_value("ab; cdef", limit=5) == "ab…"
    ours = {"highway": "crossing", "crossing": "uncontrolled", "fixme": "z" * 100}
    own = {"crossing": "traffic_signals", "fixme": "m" * 153}  # 153 + 2 + 100 = 255
    tags = with_own_fixme(own, ours)
    assert tags["fixme"] == "m" * 153 + "; " + "z" * 100 and "fixme:zebra_gis" not in tags
    assert tags["crossing"] == "traffic_signals" and tags["highway"] == "crossing"
    longer = with_own_fixme({"fixme": "m" * 154}, ours)
    assert longer["fixme"] == "m" * 154 and longer["fixme:zebra_gis"] == "z" * 100
    assert with_own_fixme({"fixme": "z" * 100}, ours)["fixme"] == "z" * 100


def test_a_fixme_too_long_keeps_the_description_whole_and_cuts_the_notes_to_exactly_255():
    """A 150-character description and 200 characters of notes no shorter wording applies to:
    the notes are cut to the 54 characters left (53 and "…"), the whole 255 characters long,
    the description and the instruction to delete it whole; with 7 characters left the notes go."""
    from zebra_gis.export.osm import _fixme

    text = _fixme("1.0", "w" * 150, then="x" * 200)
    assert text == "zebra_gis 1.0: " + "w" * 150 + "; " + "x" * 53 + "…" + "; check imagery, delete this fixme"
    assert len(text) == 255
    tight = _fixme("1.0", "w" * 197, then="x" * 200)  # 7 left: no room for a telling part of the notes
    assert tight == "zebra_gis 1.0: " + "w" * 197 + "; check imagery, delete this fixme"


def test_a_crossing_way_tagged_crossing_marked_gives_its_node_that_value_as_the_way_says(tmp_path):
    """A zebra matched to crossing way 20 tagged crossing=marked: its node on the road gets
    crossing=marked, "as crossing way 20 says" (the way's own statement, any value but unmarked),
    not the guess for a signalised junction."""
    from zebra_gis.export.osm import write_osm_review

    g = tmp_path / "det.gpkg"
    gpd.GeoDataFrame({"verified": [True], "osm_status": ["mapped"], "osm_match_id": [20], "osm_match_type": ["way"],
                      "osm_crossing": ["marked"], "crossing_control": ["unknown"], "crossing_bearing_deg": [0.0],
                      "score": [0.9]}, geometry=[Point(2.35101, 48.86)], crs=4326).to_file(g, layer="crossings")
    src = _one_street(tmp_path / "w.osm", "", crossing_way='<tag k="crossing" v="marked"/>')
    stats = write_osm_review(g, tmp_path / "r.osm", osm=src)
    assert (stats["crossing_ways"], stats["nodes_tagged"], stats["nodes_new"]) == (1, 1, 0)
    node2 = next(n for n in ET.parse(tmp_path / "r.osm").getroot().iter("node") if n.get("id") == "2")
    tags = _tags(node2)
    assert (tags["highway"], tags["crossing"], tags["crossing:markings"]) == ("crossing", "marked", "zebra")
    assert "crossing=marked as crossing way 20 says" in tags["fixme"] and "signalised" not in tags["fixme"]


def test_the_metric_zone_of_crossings_across_the_antimeridian(tmp_path):
    """Crossings either side of 180° (Fiji): _place measured in the zone of their centroid, lon 0
    (EPSG:32730, zone 30S, for points at lat -17); now that of their middle, 180° (zone 1 there, EPSG:32701; 60 would do). Both place the 2
    crossings on their roads (the transverse Mercator of zone 31 is still about right there)."""
    from zebra_gis.geo import utm_crs_of_data as _metric_crs  # (the zone _place measures in)

    g = pyproj.Geod(ellps="WGS84")
    pts = [Point(*g.fwd(lon, -17.0, 0.0, 3.0)[:2]) for lon in (179.99, -179.99)]
    assert _metric_crs(gpd.GeoSeries(pts, crs=4326)).to_epsg() in (32760, 32701)  # 180°: zone 60 or 1
    assert _metric_crs(gpd.GeoSeries([Point(-179.99, 65.0), Point(-179.98, 65.0)], crs=4326)).to_epsg() == 32601
    assert _metric_crs(gpd.GeoSeries([Point(2.35, 48.86), None, Point(2.36, 48.87)], crs=4326)).to_epsg() == 32631
    nodes = "".join(f'<node id="{i}" version="3" timestamp="2020-01-01T00:00:00Z" lat="-17.0" lon="{lon}"/>'
                    for i, lon in enumerate((179.985, 179.995, -179.995, -179.985), 1))
    ways = "".join(f'<way id="{w}" version="3" timestamp="2020-01-01T00:00:00Z"><nd ref="{a}"/><nd ref="{b}"/>'
                   '<tag k="highway" v="residential"/></way>' for w, a, b in ((1, 1, 2), (2, 3, 4)))
    p = tmp_path / "fiji.osm"
    p.write_text(f'<?xml version="1.0" encoding="UTF-8"?><osm version="0.6" generator="test">{nodes}{ways}</osm>')
    cr = gpd.GeoDataFrame({"score": [0.9] * 2, "cls_score": [0.95] * 2, "crossing_bearing_deg": [0.5] * 2,
                           "traffic_signals": [False] * 2}, geometry=pts, crs=4326)
    _xml, stats = osm_review_xml(cr, read_road_ways(p))
    assert (stats["nodes_new"], stats["ways_modified"], stats["skipped_far"]) == (2, 2, 0)
