"""Tests of zebra_gis.osm on real (clipped) OSM fixtures, read by real pyosmium + osmnx."""

from __future__ import annotations

import bz2
import gzip
import xml.etree.ElementTree as ET
from pathlib import Path

import osmnx as ox
import pytest
import shapely

from zebra_gis import osm
from zebra_gis.errors import (
    CorruptFileError,
    EmptyAreaError,
    InputFileNotFoundError,
    ServiceError,
    UnsupportedFormatError,
    ZebraGisError,
)

DATA = Path(__file__).parent / "data"
PARIS = Path(__file__).parent.parent / "sample_data" / "paris_sample.osm.bz2"
HELSINKI = DATA / "helsinki_clip.osm.bz2"
MONACO = DATA / "monaco_clip.osm.bz2"
MONACO_PBF = DATA / "monaco_clip.osm.pbf"


def _xml_root(path: Path) -> ET.Element:
    with bz2.open(path, "rb") as fh:
        return ET.parse(fh).getroot()


@pytest.fixture(scope="module")
def helsinki_root() -> ET.Element:
    return _xml_root(HELSINKI)


@pytest.fixture(scope="module")
def monaco_root() -> ET.Element:
    return _xml_root(MONACO)


def test_fixtures_are_small() -> None:
    for p in (PARIS, HELSINKI, MONACO, MONACO_PBF):
        assert p.exists(), p
        assert p.stat().st_size < 300_000, p


def test_pbf_and_bz2_give_the_same_graph() -> None:
    g_xml = osm.graph_from_file(MONACO)
    g_pbf = osm.graph_from_file(MONACO_PBF)
    assert g_xml.number_of_edges() > 100
    assert set(g_xml.nodes) == set(g_pbf.nodes)
    assert g_xml.number_of_edges() == g_pbf.number_of_edges()


def test_plain_osm_and_gz(tmp_path: Path) -> None:
    raw = bz2.decompress(PARIS.read_bytes())
    plain = tmp_path / "paris.osm"
    plain.write_bytes(raw)
    gz = tmp_path / "paris.osm.gz"
    gz.write_bytes(gzip.compress(raw))
    ref = osm.read_osm(PARIS)
    for p in (plain, gz):
        d = osm.read_osm(p)
        assert len(d.nodes) == len(ref.nodes) > 500
        assert len(d.ways) == len(ref.ways)


def test_upper_case_extensions_are_read(tmp_path: Path) -> None:
    """check_osm_path takes the extension in any case, and so does the reader: PARIS.OSM,
    PARIS.OSM.GZ, Paris.Osm.Bz2 and MONACO.OSM.PBF (a Windows download) were refused as "corrupt
    or truncated" (pyosmium: "Could not detect file format") until the thirty-eighth session."""
    from zebra_gis.export.osm import read_road_ways

    raw = bz2.decompress(PARIS.read_bytes())
    (tmp_path / "PARIS.OSM").write_bytes(raw)
    (tmp_path / "PARIS.OSM.GZ").write_bytes(gzip.compress(raw))
    (tmp_path / "Paris.Osm.Bz2").write_bytes(PARIS.read_bytes())
    (tmp_path / "MONACO.OSM.PBF").write_bytes(MONACO_PBF.read_bytes())
    ref = osm.read_osm(PARIS)
    for name in ("PARIS.OSM", "PARIS.OSM.GZ", "Paris.Osm.Bz2"):
        d = osm.read_osm(tmp_path / name)
        assert (len(d.nodes), len(d.ways)) == (len(ref.nodes), len(ref.ways)), name
    g = osm.graph_from_file(tmp_path / "MONACO.OSM.PBF")
    assert g.number_of_edges() == osm.graph_from_file(MONACO_PBF).number_of_edges() > 100
    assert len(read_road_ways(tmp_path / "PARIS.OSM").ways) == len(read_road_ways(PARIS).ways) == 97


def test_clipped_extract_is_repaired(helsinki_root: ET.Element, tmp_path: Path) -> None:
    # independent count of references to nodes absent from the file
    node_ids = {int(n.get("id")) for n in helsinki_root.iter("node")}
    missing = sum(1 for w in helsinki_root.iter("way") for nd in w.iter("nd") if int(nd.get("ref")) not in node_ids)
    assert missing > 0  # the fixture does exercise the repair
    plain = tmp_path / "h.osm"
    plain.write_bytes(bz2.decompress(HELSINKI.read_bytes()))
    with pytest.raises(Exception, match="missing nodes"):
        ox.graph_from_xml(plain)  # plain osmnx cannot load it: the reason for the repair
    d = osm.read_osm(HELSINKI)
    s = d.stats
    assert s["missing_node_refs"] == missing
    assert s["ways_trimmed"] > 0 and s["ways_split"] > 0 and s["ways_dropped"] > 0
    # every kept way references only present nodes and has >= 2 of them
    for refs, _ in d.ways.values():
        assert len(refs) >= 2
        assert all(r in d.nodes for r in refs)
    # split pieces carry new negative ids mapped to their original way
    assert len(d.split_from) == s["split_pieces"] - s["ways_split"]
    assert all(k < 0 and v > 0 for k, v in d.split_from.items())
    G = d.graph()
    assert G.number_of_edges() > 50


def test_bbox_clip_keeps_complete_ways() -> None:
    full = osm.read_osm(MONACO)
    bbox = (7.420, 43.731, 7.423, 43.733)
    d = osm.read_osm(MONACO, bbox=bbox)
    inside = {i for i, (x, y) in full.nodes.items() if bbox[0] <= x <= bbox[2] and bbox[1] <= y <= bbox[3]}
    assert inside <= set(d.nodes)
    assert len(d.ways) < len(full.ways)
    import shapely

    box = shapely.box(*bbox)
    for wid, (refs, _) in d.ways.items():
        line = [full.nodes[r] for r in refs if r in full.nodes]
        assert any(r in inside for r in refs) or any(
            m[0] == "w" and m[1] == wid for members, _ in d.relations.values() for m in members
        ) or (len(line) >= 2 and shapely.LineString(line).intersects(box))
        assert refs == full.ways[wid][0]  # complete, not cut at the box


def test_bbox_clip_keeps_ways_passing_between_sparse_nodes(tmp_path: Path) -> None:
    """A 2.2 km straight road with nodes only at its ends crosses a 150 m box: it is kept (it was
    dropped: no node inside); a road beside the box is not."""
    p = tmp_path / "sparse.osm"
    p.write_text(
        '<?xml version="1.0"?><osm version="0.6">'
        '<node id="1" lat="48.0" lon="2.0"/><node id="2" lat="48.0" lon="2.03"/>'
        '<node id="3" lat="48.01" lon="2.0"/><node id="4" lat="48.01" lon="2.03"/>'
        '<node id="5" lat="48.0007" lon="2.0150"/>'
        '<way id="10"><nd ref="1"/><nd ref="2"/><tag k="highway" v="primary"/></way>'
        '<way id="11"><nd ref="3"/><nd ref="4"/><tag k="highway" v="primary"/></way>'
        "</osm>"
    )
    d = osm.read_osm(p, bbox=(2.0145, 47.9995, 2.0165, 48.0005))
    assert set(d.ways) == {10} and d.ways[10][0] == [1, 2] and set(d.nodes) == {1, 2}
    with pytest.raises(EmptyAreaError, match="holds no OSM data"):  # between the roads: nothing
        osm.read_osm(p, bbox=(2.0145, 48.004, 2.0165, 48.005))


def test_a_changeset_in_the_file_is_skipped(tmp_path: Path) -> None:
    """A changeset element beside the data (as in a changeset dump) is no road data: skipped (it
    stopped the read with an AttributeError: pyosmium's Changeset has no is_node())."""
    p = tmp_path / "with_changeset.osm"
    p.write_text(
        '<?xml version="1.0"?><osm version="0.6">'
        '<node id="1" lat="48.0" lon="2.0"/><node id="2" lat="48.0" lon="2.001"/>'
        '<way id="10"><nd ref="1"/><nd ref="2"/><tag k="highway" v="residential"/></way>'
        '<changeset id="5" created_at="2020-01-01T00:00:00Z" open="false" min_lat="48" min_lon="2" '
        'max_lat="48.001" max_lon="2.001"/>'
        "</osm>"
    )
    d = osm.read_osm(p)
    assert set(d.ways) == {10} and d.ways[10][0] == [1, 2]
    assert d.nodes == {1: (2.0, 48.0), 2: (2.001, 48.0)}


_DELETED_XML = """<?xml version="1.0" encoding="UTF-8"?>
<osm version="0.6" generator="test">
  <node id="1" version="1" visible="true" lat="48.8600" lon="2.3500"/>
  <node id="2" version="1" visible="true" lat="48.8600" lon="2.3520"/>
  <node id="3" version="1" visible="true" lat="48.8600" lon="2.3540"/>
  <node id="4" version="1" visible="true" lat="48.8590" lon="2.3520"/>
  <node id="5" version="1" visible="true" lat="48.8610" lon="2.3520"/>
  <node id="6" version="1" visible="true" lat="48.8610" lon="2.3540"/>
  <node id="7" version="2" visible="false"/>
  <node id="8" version="1" visible="true" lat="48.8600" lon="2.3510"><tag k="highway" v="crossing"/></node>
  <node id="8" version="2" visible="false" lat="48.8600" lon="2.3510"><tag k="highway" v="crossing"/></node>
  <way id="1" version="1" visible="true"><nd ref="1"/><nd ref="2"/><nd ref="3"/><tag k="highway" v="residential"/></way>
  <way id="2" version="1" visible="true"><nd ref="4"/><nd ref="2"/><nd ref="5"/><tag k="highway" v="residential"/></way>
  <way id="3" version="3" visible="false"><nd ref="5"/><nd ref="6"/><nd ref="3"/><tag k="highway" v="residential"/></way>
  <way id="4" version="1" visible="true"><nd ref="1"/><nd ref="4"/><tag k="highway" v="service"/></way>
  <way id="4" version="2" visible="false"/>
</osm>
"""


def test_objects_marked_deleted_are_not_read(tmp_path: Path, caplog: pytest.LogCaptureFixture) -> None:
    """``visible="false"`` (a history file, one derived from an osmChange; PBF: the visible flag of
    DenseInfo / Info) is a deleted object: skipped and counted. They were read as roads (ways 1-4,
    a 3-node graph of 6 edges) and as a crossing (node 8)."""
    import logging

    import osmium

    from zebra_gis.export.osm import read_road_ways

    xml = tmp_path / "deleted.osm"
    xml.write_text(_DELETED_XML)
    bz = tmp_path / "deleted.osm.bz2"
    bz.write_bytes(bz2.compress(_DELETED_XML.encode()))
    pbf = tmp_path / "deleted.osm.pbf"
    f = osmium.io.File(str(pbf), "pbf,history=true")
    f.has_multiple_object_versions = True
    writer = osmium.SimpleWriter(f)
    for obj in osmium.FileProcessor(str(xml)):
        writer.add(obj)
    writer.close()
    assert sum(not o.visible for o in osmium.FileProcessor(str(pbf))) == 4  # the flag is in the PBF
    for p in (xml, bz, pbf):
        caplog.clear()
        with caplog.at_level(logging.INFO, logger="zebra_gis.osm"):
            d = osm.read_osm(p)
        assert sorted(d.ways) == [1, 2], p.name
        assert sorted(d.nodes) == [1, 2, 3, 4, 5, 6] and d.node_tags == {}, p.name
        assert d.stats["deleted_skipped"] == {"node": 2, "way": 2, "relation": 0}
        said = [r.getMessage() for r in caplog.records if "marked deleted" in r.getMessage()]
        assert said == [f"{p.name}: skipped 2 nodes, 2 ways and 0 relations marked deleted (visible=\"false\": a "
                        "history or osmChange-derived file)"]
        G = osm.graph_from_file(p, network="all")
        assert (G.number_of_nodes(), G.number_of_edges()) == (5, 8), p.name
        assert osm.elements_from_file(p, node_filter=lambda t: t.get("highway") == "crossing").empty
        ways = read_road_ways(p)  # export-osm's reader: no deleted road to tag, no deleted crossing
        assert sorted(ways.ways) == [1, 2] and sorted(ways.nodes) == [1, 2, 3, 4, 5], p.name
    out = tmp_path / "clip.osm"
    osm.clip_osm_file(xml, out, bbox=(2.349, 48.858, 2.355, 48.862))
    assert sorted(osm.read_osm(out).ways) == [1, 2] and '<way id="3"' not in out.read_text()



_RETAGGED_XML = """<?xml version="1.0" encoding="UTF-8"?>
<osm version="0.6" generator="test">
  <node id="1" version="1" visible="true" lat="48.8600" lon="2.3500"/>
  <node id="2" version="1" visible="true" lat="48.8600" lon="2.3520"/>
  <node id="3" version="1" visible="true" lat="48.8600" lon="2.3540"/>
  <way id="1" version="1" visible="true"><nd ref="1"/><nd ref="2"/><tag k="highway" v="residential"/></way>
  <way id="2" version="1" visible="true"><nd ref="2"/><nd ref="3"/><tag k="highway" v="residential"/></way>
  <way id="2" version="2" visible="true"><nd ref="2"/><nd ref="3"/><tag k="highway" v="footway"/><tag k="footway" v="crossing"/></way>
  <way id="3" version="1" visible="true"><nd ref="1"/><nd ref="3"/><tag k="highway" v="footway"/><tag k="footway" v="crossing"/></way>
  <way id="3" version="2" visible="true"><nd ref="1"/><nd ref="3"/><tag k="highway" v="residential"/></way>
</osm>
"""


def test_road_ways_of_a_history_file_take_the_last_version(tmp_path: Path) -> None:
    """export-osm's reader, on a history file: a way's later version replaces the earlier one.
    A road retagged as a crossing footway (way 2) stayed a road, and a crossing footway retagged
    as a road (way 3) stayed a crossing way (ways [1, 2, 3], crossing ways [2, 3], path nodes
    [1, 2, 3])."""
    from zebra_gis.export.osm import read_road_ways

    p = tmp_path / "retagged.osm"
    p.write_text(_RETAGGED_XML)
    ways = read_road_ways(p)
    assert sorted(ways.ways) == [1, 3]
    assert ways.ways[3][1] == {"highway": "residential"}
    assert sorted(ways.crossing_ways) == [2]
    assert sorted(ways.path_nodes) == [2, 3]



def test_a_file_of_deleted_objects_only_says_so(tmp_path: Path) -> None:
    """A history file whose objects are all marked deleted was "holds no OSM nodes or ways; it is
    empty or not OSM data, export it again" (CorruptFileError): its nodes were skipped."""
    p = tmp_path / "all_deleted.osm"
    p.write_text('<?xml version="1.0" encoding="UTF-8"?><osm version="0.6" generator="test">'
                 '<node id="1" version="2" visible="false"/><node id="2" version="2" visible="false"/>'
                 '<way id="1" version="2" visible="false"/></osm>')
    with pytest.raises(EmptyAreaError, match=r'no node that is not marked deleted \(2 nodes and 1 ways with '
                                             r'visible="false"\)'):
        osm.read_osm(p)


_DELETED_WAYS_XML = """<?xml version="1.0" encoding="UTF-8"?>
<osm version="0.6" generator="test">
  <node id="1" version="1" visible="true" lat="48.8600" lon="2.3500"/>
  <node id="2" version="1" visible="true" lat="48.8610" lon="2.3500"/>
  <node id="3" version="1" visible="true" lat="48.8610" lon="2.3515"/>
  <way id="10" version="2" visible="false"><nd ref="1"/><nd ref="2"/><tag k="highway" v="residential"/></way>
  <way id="11" version="2" visible="false"><nd ref="2"/><nd ref="3"/><tag k="highway" v="residential"/></way>
</osm>
"""


def test_a_file_whose_ways_are_all_deleted_says_so(tmp_path: Path) -> None:
    """Visible nodes, every way marked deleted: the road model said "holds no highway way: its 0 ways
    are other features" (or "choose an area that contains streets"), synth the same, export-osm
    "no complete road ways"; now each says the 2 ways are marked deleted."""
    import geopandas as gpd
    from shapely.geometry import Point

    from zebra_gis.export.osm import osm_review_xml, read_road_ways
    from zebra_gis.roads import road_model_from_file
    from zebra_gis.synth.inputs import scene_inputs

    p = tmp_path / "deleted_ways.osm"
    p.write_text(_DELETED_WAYS_XML)
    said = r'2 ways marked deleted \(visible="false"'
    for bbox in (None, (2.349, 48.859, 2.352, 48.862)):
        with pytest.raises(EmptyAreaError, match=said):
            road_model_from_file(p, bbox=bbox)
        with pytest.raises(EmptyAreaError, match=said):
            scene_inputs(p, bbox=bbox)
    ways = read_road_ways(p)
    assert ways.deleted_ways == 2 and ways.ways == {}
    cr = gpd.GeoDataFrame({"score": [0.9]}, geometry=[Point(2.3501, 48.8605)], crs=4326)
    with pytest.raises(EmptyAreaError, match=r'no road way that is not marked deleted \(2 ways with visible="false"\)'):
        osm_review_xml(cr, ways)


# an object's versions out of order: node 8 and way 2 deleted in version 2, listed before their
# visible version 1; way 3 retagged from a road (v1) to a crossing footway (v2), v2 listed first;
# way 4 without versions, a footway then a road (the file's order: the road)
_OUT_OF_ORDER_XML = """<?xml version="1.0" encoding="UTF-8"?>
<osm version="0.6" generator="test">
  <node id="1" version="1" visible="true" lat="48.8600" lon="2.3500"/>
  <node id="2" version="1" visible="true" lat="48.8600" lon="2.3520"/>
  <node id="3" version="1" visible="true" lat="48.8600" lon="2.3540"/>
  <node id="4" version="1" visible="true" lat="48.8590" lon="2.3520"/>
  <node id="5" version="1" visible="true" lat="48.8610" lon="2.3520"/>
  <node id="8" version="2" visible="false"/>
  <node id="8" version="1" visible="true" lat="48.8600" lon="2.3510"><tag k="highway" v="crossing"/></node>
  <way id="1" version="1" visible="true"><nd ref="1"/><nd ref="2"/><nd ref="3"/><tag k="highway" v="residential"/></way>
  <way id="2" version="2" visible="false"/>
  <way id="2" version="1" visible="true"><nd ref="4"/><nd ref="2"/><nd ref="5"/><tag k="highway" v="residential"/></way>
  <way id="3" version="2" visible="true"><nd ref="1"/><nd ref="4"/><tag k="highway" v="footway"/><tag k="footway" v="crossing"/></way>
  <way id="3" version="1" visible="true"><nd ref="1"/><nd ref="4"/><tag k="highway" v="residential"/></way>
  <way id="4"><nd ref="3"/><nd ref="5"/><tag k="highway" v="footway"/></way>
  <way id="4"><nd ref="3"/><nd ref="5"/><tag k="highway" v="residential"/></way>
</osm>
"""


def _history_pbf(src: Path, dst: Path) -> Path:
    """``src`` written as a PBF history file, in the same order (versions and visible flags kept)."""
    import osmium

    f = osmium.io.File(str(dst), "pbf,history=true")
    f.has_multiple_object_versions = True
    writer = osmium.SimpleWriter(f)
    for obj in osmium.FileProcessor(str(src)):
        writer.add(obj)
    writer.close()
    return dst


def test_the_highest_version_wins_not_the_last_in_the_file(tmp_path: Path, caplog: pytest.LogCaptureFixture) -> None:
    """Versions out of order: the last one in the file won, so a deleted v2 listed before a visible
    v1 brought the object back (ways [1, 2, 3, 4] read, way 3 a residential road, crossing node
    8 read; export-osm's reader: roads [1, 2, 3, 4], crossing node 8, no crossing way; nothing
    counted as deleted). Now the highest version wins; without versions, the file's order."""
    import logging

    import osmium

    from zebra_gis.export.osm import read_road_ways

    xml = tmp_path / "ooo.osm"
    xml.write_text(_OUT_OF_ORDER_XML)
    bz = tmp_path / "ooo.osm.bz2"
    bz.write_bytes(bz2.compress(_OUT_OF_ORDER_XML.encode()))
    pbf = _history_pbf(xml, tmp_path / "ooo.osm.pbf")
    # the PBF keeps the order and the versions (Info / DenseInfo)
    assert [(o.id, o.version, o.visible) for o in osmium.FileProcessor(str(pbf), osmium.osm.WAY)] == [
        (1, 1, True), (2, 2, False), (2, 1, True), (3, 2, True), (3, 1, True), (4, 0, True), (4, 0, True)]
    for p in (xml, bz, pbf):
        caplog.clear()
        with caplog.at_level(logging.INFO, logger="zebra_gis"):
            d = osm.read_osm(p)
        assert sorted(d.ways) == [1, 3, 4], p.name
        assert d.ways[3][1] == {"highway": "footway", "footway": "crossing"}, p.name
        assert d.ways[4][1] == {"highway": "residential"}, p.name
        assert sorted(d.nodes) == [1, 2, 3, 4, 5] and d.node_tags == {}, p.name
        assert d.stats["deleted_skipped"] == {"node": 1, "way": 1, "relation": 0}, p.name
        assert d.stats["older_versions_skipped"] == 3 and d.stats["same_version_repeats"] == 0, p.name
        assert (f"{p.name}: 3 versions of objects listed after a higher version of them were passed over (the "
                "highest version wins, not the last one in the file)") in caplog.messages
        G = osm.graph_from_file(p, network="all", simplify=False)
        assert sorted(G.nodes) == [1, 2, 3, 4, 5] and G.number_of_edges() == 8, p.name  # ways 1, 3, 4
        assert osm.elements_from_file(p, node_filter=lambda t: t.get("highway") == "crossing").empty
        with caplog.at_level(logging.INFO, logger="zebra_gis"):
            ways = read_road_ways(p)  # export-osm's reader
        assert sorted(ways.ways) == [1, 4] and sorted(ways.crossing_ways) == [3], p.name
        assert sorted(ways.nodes) == [1, 2, 3, 5], p.name  # (no crossing node 8)
        assert f"{p.name}: skipped 2 objects marked deleted (visible=\"false\")" in caplog.messages
    out = tmp_path / "clip.osm"
    osm.clip_osm_file(xml, out, bbox=(2.349, 48.858, 2.355, 48.862))
    assert sorted(osm.read_osm(out).ways) == [1, 3, 4] and '<way id="2"' not in out.read_text()


def test_the_newest_versions_rule() -> None:
    """:class:`NewestVersions`: the highest version wins, equal or absent ones go by the file's order."""
    v = osm.NewestVersions()
    assert [v.read("way", 7, 3), v.read("way", 7, 1), v.read("way", 7, 0), v.read("way", 7, 3), v.read("node", 7, 1),
            v.read("way", 7, 2), v.read("way", 7, 4)] == [True, False, True, True, True, False, True]
    assert (v.older, v.repeated, v.first_repeated) == (2, 1, "way 7")


_SAME_VERSION_XML = """<?xml version="1.0" encoding="UTF-8"?>
<osm version="0.6" generator="test">
  <node id="1" version="1" lat="48.8600" lon="2.3500"/>
  <node id="2" version="3" lat="48.8600" lon="2.3520"/>
  <node id="3" version="1" lat="48.8600" lon="2.3540"/>
  <node id="2" version="3" lat="48.8620" lon="2.3520"/>
  <node id="3" version="1" lat="48.8600" lon="2.3540"/>
  <way id="1" version="1"><nd ref="1"/><nd ref="2"/><nd ref="3"/><tag k="highway" v="residential"/></way>
</osm>
"""


def test_nodes_listed_twice_with_the_same_version_are_counted(tmp_path: Path,
                                                              caplog: pytest.LogCaptureFixture) -> None:
    """Node 2 listed twice with version 3 at two places, node 3 twice the same (a file concatenated
    from overlapping extracts): the later copy is read, as before, but it was silent; now counted
    and logged as a warning."""
    import logging

    p = tmp_path / "twice.osm"
    p.write_text(_SAME_VERSION_XML)
    with caplog.at_level(logging.WARNING, logger="zebra_gis.osm"):
        d = osm.read_osm(p)
    assert d.nodes[2] == (2.352, 48.862) and sorted(d.ways) == [1]
    assert d.stats["same_version_repeats"] == 2 and d.stats["older_versions_skipped"] == 0
    assert caplog.messages == [
        "twice.osm: 2 objects are listed again with the same version (node 2 first); the later copy is read. The "
        "file was concatenated from overlapping extracts or edited by hand: merge extracts with osmium merge, or "
        "export the area again"]


_OSMCHANGE_XML = """<?xml version="1.0" encoding="UTF-8"?>
<!-- a replication diff -->
<osmChange version="0.6" generator="test">
<create>
  <node id="1" version="1" lat="48.8600" lon="2.3500"/>
  <node id="2" version="1" lat="48.8600" lon="2.3520"/>
  <way id="1" version="1"><nd ref="1"/><nd ref="2"/><tag k="highway" v="residential"/></way>
</create>
<modify>
  <node id="8" version="2" lat="48.8600" lon="2.3510"><tag k="highway" v="crossing"/></node>
</modify>
<delete>
  <way id="2" version="3"/>
</delete>
</osmChange>
"""


def test_an_osmchange_file_is_refused_with_the_fix(tmp_path: Path) -> None:
    """An osmChange file (.osc, .osc.gz) was refused with "rename it to change.osm" (or
    change.osc.osm.gz), and read under that name it gave the edited objects only as the roads
    (way 1 and crossing node 8, silently). Now refused, naming osmium apply-changes."""
    from click.testing import CliRunner

    from zebra_gis.cli import main
    from zebra_gis.errors import OSMError
    from zebra_gis.export.osm import read_road_ways

    osc = tmp_path / "change.osc"
    osc.write_text(_OSMCHANGE_XML)
    (tmp_path / "change.osc.gz").write_bytes(gzip.compress(_OSMCHANGE_XML.encode()))
    (tmp_path / "change.osm").write_text(_OSMCHANGE_XML)
    (tmp_path / "change.osm.bz2").write_bytes(bz2.compress(_OSMCHANGE_XML.encode()))
    for name in ("change.osc", "change.osc.gz", "change.osm", "change.osm.bz2"):
        said = (f"{name} is an osmChange file (<create>/<modify>/<delete>: a diff or a changeset's edits), not a "
                "snapshot of OSM data: it holds the edited objects only, not the roads around them; apply it to "
                f"an extract (osmium apply-changes EXTRACT.osm.pbf {name} -o NEW.osm.pbf) and give NEW.osm.pbf, "
                "or give a snapshot extract (.osm, .osm.pbf)")
        for read in (osm.read_osm, osm.graph_from_file, read_road_ways):
            with pytest.raises(UnsupportedFormatError) as err:
                read(tmp_path / name)
            assert str(err.value) == said, (name, read)
    res = CliRunner().invoke(main, ["-q", "roads", "--osm", str(osc), "--out", str(tmp_path / "r.gpkg")])
    assert res.exit_code != 0 and "is an osmChange file" in res.output and "Traceback" not in res.output
    # <delete> etc. inside <osm>: libosmium's "<delete> only allowed in OSM change files", said as corrupt
    mixed = tmp_path / "mixed.osm"
    mixed.write_text(_DELETED_XML.replace("</osm>", '<delete><way id="1" version="2"/></delete></osm>'))
    said = ("mixed.osm holds <create>/<modify>/<delete> blocks inside <osm>, which only an osmChange file has: it "
            "mixes OSM data with edits; give a snapshot extract (.osm, .osm.pbf), or an osmChange file (root "
            "<osmChange>) applied to one with osmium apply-changes")
    with pytest.raises(UnsupportedFormatError) as err:
        osm.read_osm(mixed)
    assert str(err.value) == said
    with pytest.raises(OSMError) as err2:
        read_road_ways(mixed)
    assert str(err2.value) == said


# a JOSM layer saved with local edits (JOSM's own quoting): way 2 and its end node 4 deleted in the
# editor, way 1 modified, node -1 new
_JOSM_XML = """<?xml version='1.0' encoding='UTF-8'?>
<osm version='0.6' upload='false' generator='JOSM'>
  <bounds minlat='48.8590' minlon='2.3500' maxlat='48.8610' maxlon='2.3560' origin='OpenStreetMap server' />
  <node id='-1' action='modify' visible='true' lat='48.8600' lon='2.3510'>
    <tag k='highway' v='crossing' />
  </node>
  <node id='1' timestamp='2020-01-01T00:00:00Z' visible='true' version='1' lat='48.8600' lon='2.3500' />
  <node id='2' timestamp='2020-01-01T00:00:00Z' visible='true' version='1' lat='48.8600' lon='2.3520' />
  <node id='3' timestamp='2020-01-01T00:00:00Z' visible='true' version='1' lat='48.8600' lon='2.3540' />
  <node id='4' action='delete' timestamp='2020-01-01T00:00:00Z' visible='true' version='1' lat='48.8600' lon='2.3560'>
    <tag k='highway' v='crossing' />
  </node>
  <way id='1' action='modify' timestamp='2020-01-01T00:00:00Z' visible='true' version='1'>
    <nd ref='1' /><nd ref='-1' /><nd ref='2' /><nd ref='3' />
    <tag k='highway' v='residential' />
  </way>
  <way id='2' action='delete' timestamp='2020-01-01T00:00:00Z' visible='true' version='1'>
    <nd ref='3' /><nd ref='4' />
    <tag k='highway' v='residential' />
  </way>
</osm>
"""


def test_objects_deleted_in_a_josm_layer_are_not_read(tmp_path: Path, caplog: pytest.LogCaptureFixture) -> None:
    """JOSM saves a layer's deletions not uploaded yet as action='delete' (visible='true'), which
    pyosmium does not read: way 2 and crossing node 4 were read as a road and a crossing (ways
    [1, 2], nodes [-1, 1, 2, 3, 4], 2 crossing nodes; export-osm's reader roads [1, 2])."""
    import logging

    from zebra_gis.export.osm import read_road_ways

    xml = tmp_path / "layer.osm"
    xml.write_text(_JOSM_XML)
    gz = tmp_path / "layer.osm.gz"
    gz.write_bytes(gzip.compress(_JOSM_XML.encode()))
    for p in (xml, gz):
        caplog.clear()
        with caplog.at_level(logging.INFO, logger="zebra_gis.osm"):
            d = osm.read_osm(p)
        assert sorted(d.ways) == [1] and d.ways[1][0] == [1, -1, 2, 3], p.name
        assert sorted(d.nodes) == [-1, 1, 2, 3] and d.node_tags == {-1: {"highway": "crossing"}}, p.name
        assert d.stats["editor_deleted_skipped"] == {"node": 1, "way": 1, "relation": 0}, p.name
        assert d.stats["deleted_skipped"] == {"node": 0, "way": 0, "relation": 0}, p.name
        assert caplog.messages == [f'{p.name}: skipped 1 nodes, 1 ways and 0 relations marked action="delete" '
                                   "(deleted in the editor, not uploaded)"]
        G = osm.graph_from_file(p, network="all", simplify=False)
        assert sorted(G.nodes) == [-1, 1, 2, 3], p.name
        ways = read_road_ways(p)
        assert sorted(ways.ways) == [1] and sorted(ways.nodes) == [-1, 1, 2, 3], p.name
    assert osm.editor_deleted(xml) == {"node": {4}, "way": {2}, "relation": set()}
    # an extract without editor attributes is not searched (nor read twice)
    assert osm.editor_deleted(MONACO) == {} and osm.editor_deleted(MONACO_PBF) == {}
    assert osm.read_osm(MONACO).stats["editor_deleted_skipped"] == {"node": 0, "way": 0, "relation": 0}


def test_a_file_with_bounds_and_no_highway_way_says_so(tmp_path: Path) -> None:
    """A file with a <bounds> and a building, no highway way (a crossing node only): "no roads of
    network 'drive' in ...; choose an area (bbox) that contains streets", although no bbox was
    given. Now it says the file holds no highway way, with its bounds."""
    p = tmp_path / "buildings.osm"
    p.write_text(
        '<?xml version="1.0"?><osm version="0.6">'
        '<bounds minlat="48.8590" minlon="2.3500" maxlat="48.8610" maxlon="2.3540"/>'
        '<node id="1" lat="48.86" lon="2.35"/><node id="2" lat="48.86" lon="2.352"/>'
        '<node id="3" lat="48.861" lon="2.352"/>'
        '<node id="8" lat="48.86" lon="2.351"><tag k="highway" v="crossing"/></node>'
        '<way id="10"><nd ref="1"/><nd ref="2"/><nd ref="3"/><nd ref="1"/><tag k="building" v="yes"/></way>'
        "</osm>"
    )
    said = (f"{p} holds no highway way (its header's bounds 2.35,48.859,2.354,48.861 hold none): its 1 ways are "
            "other features (buildings, land use...), it is no street extract; export the area with its highway=* "
            "ways")
    for network in ("drive", "all"):
        with pytest.raises(EmptyAreaError) as err:
            osm.graph_from_file(p, network=network)
        assert str(err.value) == said
    with pytest.raises(EmptyAreaError, match="no roads of network 'drive' in .* inside bbox"):  # (a bbox: as before)
        osm.graph_from_file(p, bbox=(2.349, 48.858, 2.355, 48.862))


def test_bbox_outside_data_is_empty_area() -> None:
    with pytest.raises(EmptyAreaError, match="outside the data"):
        osm.read_osm(MONACO, bbox=(10.0, 10.0, 10.1, 10.1))


def test_no_roads_is_empty_area(tmp_path: Path) -> None:
    p = tmp_path / "building.osm"
    p.write_text(
        '<?xml version="1.0"?><osm version="0.6">'
        '<node id="1" lat="48.0" lon="2.0"/><node id="2" lat="48.0" lon="2.001"/>'
        '<node id="3" lat="48.001" lon="2.001"/>'
        '<way id="10"><nd ref="1"/><nd ref="2"/><nd ref="3"/><nd ref="1"/><tag k="building" v="yes"/></way>'
        "</osm>"
    )
    with pytest.raises(EmptyAreaError, match=r"building.osm holds no highway way: its 1 ways are other features"):
        osm.graph_from_file(p)


def test_error_messages(tmp_path: Path) -> None:
    with pytest.raises(InputFileNotFoundError, match="not found"):
        osm.read_osm(tmp_path / "nope.osm.pbf")
    txt = tmp_path / "roads.shp"
    txt.write_text("x")
    with pytest.raises(UnsupportedFormatError, match="unsupported"):
        osm.read_osm(txt)
    bad = tmp_path / "bad.osm.bz2"
    bad.write_bytes(PARIS.read_bytes()[: PARIS.stat().st_size // 2])  # truncated bz2
    with pytest.raises(CorruptFileError) as ei:
        osm.read_osm(bad)
    assert "\n" not in str(ei.value) and "again" in str(ei.value)
    xml = tmp_path / "cut.osm"
    xml.write_bytes(bz2.decompress(PARIS.read_bytes())[:5000])  # truncated XML
    with pytest.raises(CorruptFileError):
        osm.read_osm(xml)
    text = bz2.decompress(PARIS.read_bytes()).decode()
    i = text.index(' lat="') + 6
    nan = tmp_path / "nan.osm"
    nan.write_text(text[:i] + "abc" + text[text.index('"', i):])  # one node's lat="abc"
    with pytest.raises(CorruptFileError, match="coordinate"):
        osm.read_osm(nan)
    junk = tmp_path / "junk.osm.pbf"
    junk.write_bytes(b"\x00\x01garbage" * 100)
    with pytest.raises(CorruptFileError):
        osm.read_osm(junk)
    # all are ZebraGisError and builtin errors
    assert issubclass(CorruptFileError, ValueError) and issubclass(CorruptFileError, ZebraGisError)


def test_drive_filter() -> None:
    assert osm.drive_filter({"highway": "residential"})
    assert osm.drive_filter({"highway": "primary_link"})
    assert not osm.drive_filter({"highway": "service"})
    assert osm.drive_service_filter({"highway": "service"})
    assert not osm.drive_service_filter({"highway": "service", "service": "parking_aisle"})
    assert not osm.drive_filter({"highway": "footway"})
    assert not osm.drive_filter({"highway": "residential", "access": "private"})
    assert not osm.drive_filter({"highway": "residential", "area": "yes"})
    assert not osm.drive_filter({"building": "yes"})
    # not osmnx's: a street is a street whatever its service= says (Paris: 49 named residential
    # streets tagged service=alley), and highway=trail is a path
    for net in (osm.drive_filter, osm.drive_service_filter):
        assert net({"highway": "residential", "service": "alley", "name": "Rue Quincampoix"})
        assert not net({"highway": "trail"})
    assert osm.drive_service_filter({"highway": "service", "service": "alley"})
    assert not osm.drive_service_filter({"highway": "service", "service": "emergency_access"})


def test_custom_network_filter() -> None:
    n_drive = osm.graph_from_file(MONACO).number_of_edges()
    n_service = osm.graph_from_file(MONACO, network="drive_service").number_of_edges()
    only_primary = osm.graph_from_file(MONACO, network=lambda t: t.get("highway") in ("primary", "secondary"))
    assert n_service > n_drive
    hw = {d["highway"] if isinstance(d["highway"], str) else d["highway"][0] for *_, d in only_primary.edges(data=True)}
    assert hw <= {"primary", "secondary"}
    # network None or "all": every highway way, never a building (None made buildings street edges)
    for network in (None, "all"):
        G = osm.graph_from_file(MONACO, network=network)
        assert G.number_of_edges() > n_service
        assert all("highway" in d for *_, d in G.edges(data=True)), network


def test_features_buildings_match_raw_count(monaco_root: ET.Element) -> None:
    node_ids = {n.get("id") for n in monaco_root.iter("node")}
    closed_buildings = set()
    for w in monaco_root.iter("way"):
        tags = {t.get("k"): t.get("v") for t in w.iter("tag")}
        refs = [nd.get("ref") for nd in w.iter("nd")]
        if "building" in tags and len(refs) >= 4 and refs[0] == refs[-1] and all(r in node_ids for r in refs):
            closed_buildings.add(int(w.get("id")))
    gdf = osm.features_from_file(MONACO, {"building": True})
    assert gdf.crs.to_epsg() == 4326
    ways = set(gdf.loc[gdf["osm_type"] == "way", "osm_id"].astype(int))
    assert ways == closed_buildings
    assert len(closed_buildings) > 100
    assert gdf.loc[gdf["osm_type"] == "way"].geom_type.isin(["Polygon", "MultiPolygon"]).all()


def test_features_bbox_and_nothing_found(helsinki_root: ET.Element) -> None:
    trams = osm.features_from_file(HELSINKI, {"railway": "tram"})
    assert len(trams) > 0 and set(trams["railway"]) == {"tram"}
    bbox = (24.9360, 60.1665, 24.9400, 60.1690)
    small = osm.features_from_file(HELSINKI, {"building": True}, bbox=bbox)
    assert len(small) > 0
    assert small.intersects(shapely.box(*bbox)).all()
    none = osm.features_from_file(HELSINKI, {"aeroway": "runway"})
    assert len(none) == 0 and none.crs.to_epsg() == 4326


def test_elements_crossings_match_raw(monaco_root: ET.Element) -> None:
    n_nodes = sum(
        1 for n in monaco_root.iter("node") if any(t.get("k") == "highway" and t.get("v") == "crossing" for t in n.iter("tag"))
    )
    n_ways = sum(
        1
        for w in monaco_root.iter("way")
        if any(t.get("k") in ("footway", "cycleway", "path") and t.get("v") == "crossing" for t in w.iter("tag"))
    )
    el = osm.elements_from_file(
        MONACO,
        node_filter=lambda t: t.get("highway") == "crossing",
        way_filter=lambda t: any(t.get(k) == "crossing" for k in ("footway", "cycleway", "path")),
    )
    assert (el["osm_type"] == "node").sum() == n_nodes > 100
    assert (el["osm_type"] == "way").sum() == n_ways > 10


def test_clip_osm_file_roundtrip(tmp_path: Path) -> None:
    out = tmp_path / "clip.osm.bz2"
    counts = osm.clip_osm_file(MONACO, out, bbox=(7.420, 43.731, 7.423, 43.733))
    d = osm.read_osm(out)
    assert len(d.nodes) == counts["nodes"] and len(d.ways) == counts["ways"]
    assert osm.graph_from_file(out).number_of_edges() > 0

def test_a_clip_claims_no_object_versions(tmp_path: Path) -> None:
    """The clip keeps no metadata: it writes none, rather than version 1 (which export-osm would
    have repeated into a review file as the way's version, conflicting on upload)."""
    from zebra_gis.export.osm import read_road_ways

    src = tmp_path / "v.osm"
    src.write_text(
        '<?xml version="1.0" encoding="UTF-8"?>\n<osm version="0.6" generator="test">\n'
        '  <node id="1" version="9" timestamp="2024-05-01T10:00:00Z" lat="43.7310" lon="7.4210"/>\n'
        '  <node id="2" version="4" timestamp="2024-05-01T10:00:00Z" lat="43.7320" lon="7.4220"/>\n'
        '  <way id="5" version="12" timestamp="2024-05-01T10:00:00Z"><nd ref="1"/><nd ref="2"/>'
        '<tag k="highway" v="residential"/></way>\n</osm>\n')
    out = tmp_path / "clip.osm"
    osm.clip_osm_file(src, out, bbox=(7.420, 43.730, 7.423, 43.733))
    assert read_road_ways(src).ways[5][2] == 12
    assert read_road_ways(out).ways[5][2] == 0 and ' version="' not in out.read_text().split("\n", 2)[2]


def test_online_offline_is_service_error(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    # osmnx would first wait up to 60 s for the (unreachable) server's rate-limit status
    monkeypatch.setattr(ox.settings, "overpass_rate_limit", False)
    # an endpoint nobody listens on (local port 9): connection refused, no real network used
    with pytest.raises(ServiceError, match="local OSM file"):
        osm.graph_from_bbox((7.42, 43.73, 7.43, 43.74), endpoint="http://127.0.0.1:9/api", timeout=2, cache_folder=tmp_path)


# --- cases found by mutation testing, second round (thirty-third session)


def _osm(p: Path, body: str) -> Path:
    p.write_text('<?xml version="1.0"?><osm version="0.6">' + body + "</osm>")
    return p


def test_a_repaired_way_loses_its_repeated_nodes(tmp_path: Path) -> None:
    """A way referencing an absent node is cut at it; a node listed twice in a row in what is kept
    appears once (a zero-length segment is no street)."""
    p = _osm(tmp_path / "dup.osm",
             '<node id="1" lat="48.0" lon="2.0"/><node id="2" lat="48.0" lon="2.001"/>'
             '<node id="3" lat="48.0" lon="2.002"/>'
             '<way id="10"><nd ref="1"/><nd ref="2"/><nd ref="2"/><nd ref="3"/><nd ref="99"/>'
             '<tag k="highway" v="residential"/></way>')
    d = osm.read_osm(p)
    assert d.stats["ways_trimmed"] == 1
    assert d.ways[10][0] == [1, 2, 3]


def test_a_bbox_keeps_every_member_way_of_a_relation_it_touches(tmp_path: Path) -> None:
    """A multipolygon with one member way in the box and one outside it: both ways are kept (with
    their nodes), so the relation stays complete; a way of no relation outside the box is not."""
    p = _osm(tmp_path / "rel.osm",
             '<node id="1" lat="48.0" lon="2.0"/><node id="2" lat="48.0" lon="2.001"/>'
             '<node id="3" lat="48.0" lon="2.01"/><node id="4" lat="48.0" lon="2.011"/>'
             '<node id="5" lat="48.001" lon="2.01"/><node id="6" lat="48.001" lon="2.011"/>'
             '<way id="10"><nd ref="1"/><nd ref="2"/><tag k="highway" v="residential"/></way>'
             '<way id="11"><nd ref="3"/><nd ref="4"/></way>'
             '<way id="12"><nd ref="5"/><nd ref="6"/><tag k="highway" v="residential"/></way>'
             '<relation id="20"><member type="way" ref="10" role="outer"/><member type="way" ref="11" role="outer"/>'
             '<tag k="type" v="multipolygon"/></relation>')
    d = osm.read_osm(p, bbox=(1.9995, 47.9995, 2.0015, 48.0005))
    assert set(d.ways) == {10, 11}
    assert {3, 4} <= set(d.nodes) and not {5, 6} & set(d.nodes)
    assert [m[1] for m in d.relations[20][0]] == [10, 11]


def test_a_bbox_does_not_complete_a_route_or_a_boundary(tmp_path: Path) -> None:
    """A bus route and a boundary touching the box keep their members inside it only: completed,
    they pulled the route's far streets in (a 300 m clip of the shared Monaco extract gave 235 road
    segments reaching 1.5 km beyond it, 32 without). The multipolygon beside them stays whole."""
    far = "".join(f'<node id="{100 + k}" lat="48.0" lon="{2.05 + 0.001 * k:.3f}"/>' for k in range(3))
    p = _osm(tmp_path / "route.osm",
             '<node id="1" lat="48.0" lon="2.0"/><node id="2" lat="48.0" lon="2.001"/>' + far
             + '<node id="3" lat="48.0" lon="2.01"/><node id="4" lat="48.0" lon="2.011"/>'
             '<way id="10"><nd ref="1"/><nd ref="2"/><tag k="highway" v="residential"/></way>'
             '<way id="13"><nd ref="100"/><nd ref="101"/><nd ref="102"/><tag k="highway" v="primary"/></way>'
             '<way id="11"><nd ref="3"/><nd ref="4"/></way>'
             '<relation id="30"><member type="way" ref="10" role=""/><member type="way" ref="13" role=""/>'
             '<tag k="type" v="route"/><tag k="route" v="bus"/></relation>'
             '<relation id="31"><member type="way" ref="13" role="outer"/><member type="way" ref="10" role="outer"/>'
             '<tag k="type" v="boundary"/><tag k="boundary" v="administrative"/></relation>'
             '<relation id="20"><member type="way" ref="10" role="outer"/><member type="way" ref="11" role="outer"/>'
             '<tag k="type" v="multipolygon"/></relation>')
    d = osm.read_osm(p, bbox=(1.9995, 47.9995, 2.0015, 48.0005))
    assert set(d.ways) == {10, 11}                      # the route's and the border's far way left out
    assert not {100, 101, 102} & set(d.nodes)
    assert [m[1] for m in d.relations[30][0]] == [10] and [m[1] for m in d.relations[31][0]] == [10]
    out = tmp_path / "clip.osm"
    osm.clip_osm_file(p, out, bbox=(1.9995, 47.9995, 2.0015, 48.0005))
    text = out.read_text()
    assert 'id="13"' not in text and 'id="11"' in text and 'id="30"' in text


def test_service_values_exclude_only_service_roads() -> None:
    """``service=parking_aisle`` (or ``parking``, ``private``, ``emergency_access``) leaves a
    ``highway=service`` way out of the drive_service network, not a residential street that also
    carries the tag."""
    for value in ("parking_aisle", "parking", "private", "emergency_access"):
        assert not osm.drive_service_filter({"highway": "service", "service": value})
        assert osm.drive_service_filter({"highway": "residential", "service": value})


def test_covered_ways_are_hidden_like_tunnels() -> None:
    """A way with ``covered=*`` (not ``no``) is out of sight, as one with ``tunnel=*``; ``covered=no``
    and a negative layer alone are not."""
    assert osm.hidden_way({"highway": "residential", "covered": "yes"})
    assert osm.hidden_way({"highway": "residential", "tunnel": "building_passage"})
    assert not osm.hidden_way({"highway": "residential", "covered": "no", "layer": "-1"})
    keep = osm.visible(osm.drive_filter)
    assert not keep({"highway": "residential", "covered": "arcade"})
    assert keep({"highway": "residential"})


def test_a_node_on_the_bbox_edge_is_inside_it(tmp_path: Path) -> None:
    """The bbox is closed: a node exactly on its west and south edges (its corner) is kept."""
    p = _osm(tmp_path / "edge.osm",
             '<node id="1" lat="48.0" lon="2.0"><tag k="highway" v="crossing"/></node>'
             '<node id="2" lat="48.1" lon="2.1"/>')
    d = osm.read_osm(p, bbox=(2.0, 48.0, 2.001, 48.001))
    assert set(d.nodes) == {1}


def _uncompressed_pbf(tmp_path: Path, name_value: str) -> Path:
    """A two-node street written by osmium as an uncompressed PBF (its strings stored verbatim)."""
    import osmium

    src = tmp_path / "street.osm"
    src.write_text(f"""<?xml version='1.0' encoding='UTF-8'?>
<osm version="0.6" generator="test">
  <node id="1" version="1" lat="48.86" lon="2.35"><tag k="name" v="{name_value}"/></node>
  <node id="2" version="1" lat="48.86" lon="2.351"/>
  <way id="10" version="1"><nd ref="1"/><nd ref="2"/><tag k="highway" v="residential"/></way>
</osm>
""")
    dst = tmp_path / "street.osm.pbf"
    writer = osmium.SimpleWriter(osmium.io.File(str(dst), "pbf,pbf_compression=none"))
    for obj in osmium.FileProcessor(str(src)):
        if obj.is_node():
            writer.add_node(obj)
        elif obj.is_way():
            writer.add_way(obj)
    writer.close()
    return dst


def test_a_nul_byte_in_a_pbf_string_is_a_corrupt_file_not_a_segfault(tmp_path: Path) -> None:
    """Found by mutation fuzzing: one byte of a tag string set to zero (an uncompressed PBF, or a
    crafted zlib one: its checksum is right) made pyosmium crash the interpreter with a
    segmentation fault (exit -11, no message) as read_osm read the node's tags; the file is
    checked first and is a CorruptFileError naming the data block."""
    import subprocess
    import sys

    good = _uncompressed_pbf(tmp_path, "Rue Xavier")
    assert len(osm.read_osm(good).nodes) == 2
    data = good.read_bytes()
    assert data.count(b"Rue Xavier") == 1
    bad = tmp_path / "bad.osm.pbf"
    bad.write_bytes(data.replace(b"Rue Xavier", b"Rue \x00avier"))
    code = ("import sys; from zebra_gis.osm import read_osm\n"
            "try:\n    read_osm(sys.argv[1])\nexcept Exception as e:\n    print(type(e).__name__, e); sys.exit(3)")
    res = subprocess.run([sys.executable, "-c", code, str(bad)], capture_output=True, text=True, timeout=300)
    assert res.returncode == 3, (res.returncode, res.stdout, res.stderr)  # was -11 (SIGSEGV)
    assert res.stdout.startswith("CorruptFileError cannot parse OSM file bad.osm.pbf: data block 1 holds a tag "
                                 "string with a NUL byte"), res.stdout
    assert osm.pbf_nul_string_block(bad) == 1 and osm.pbf_nul_string_block(good) is None


def test_export_osm_reader_refuses_a_nul_byte_pbf_too(tmp_path: Path) -> None:
    """export-osm reads the OSM file with its own pyosmium pass (versions, tags): the same NUL byte
    crashed the interpreter there; it is the same CorruptFileError."""
    import subprocess
    import sys

    good = _uncompressed_pbf(tmp_path, "Rue Xavier")
    bad = tmp_path / "bad.osm.pbf"
    bad.write_bytes(good.read_bytes().replace(b"Rue Xavier", b"Rue \x00avier"))
    code = ("import sys; from zebra_gis.export.osm import read_road_ways\n"
            "print(len(read_road_ways(sys.argv[2]).ways))\n"
            "try:\n    read_road_ways(sys.argv[1])\nexcept Exception as e:\n    print(type(e).__name__, e); sys.exit(3)")
    res = subprocess.run([sys.executable, "-c", code, str(bad), str(good)], capture_output=True, text=True,
                         timeout=300)
    assert res.returncode == 3, (res.returncode, res.stdout, res.stderr)  # was -11 (SIGSEGV)
    first, second = res.stdout.splitlines()[:2]
    assert first == "1"  # the good file's street
    assert second.startswith("CorruptFileError cannot parse OSM file bad.osm.pbf: data block 1 holds a tag string "
                             "with a NUL byte"), res.stdout


def test_the_pbf_scan_reads_no_oversized_blob_header(tmp_path, monkeypatch):
    """A corrupt length prefix (0xFFFFFFF0) made the NUL-byte scan ask for a 4 GiB read, which
    Python allocates first: a MemoryError traceback under a memory limit, where pyosmium says
    "invalid BlobHeader size". A header over the format's 64 KiB is left to pyosmium."""
    import builtins

    bad = tmp_path / "huge.osm.pbf"
    bad.write_bytes(b"\xff\xff\xff\xf0abcdef")
    asked: list[int] = []

    class Recording:
        def __init__(self, f):
            self.f = f

        def __enter__(self):
            return self

        def __exit__(self, *exc):
            self.f.close()

        def read(self, n=-1):
            asked.append(n)
            return self.f.read(n)

    monkeypatch.setattr(osm, "open", lambda *a, **k: Recording(builtins.open(*a, **k)), raising=False)
    assert osm.pbf_nul_string_block(bad) is None
    assert asked == [4], asked  # the length prefix only, no read of 4,294,967,280 bytes


def test_the_nodes_where_the_data_cuts_a_street_are_kept(helsinki_root: ET.Element) -> None:
    # a clipped file: each node next to an absent one (an independent count from the XML)
    node_ids = {int(n.get("id")) for n in helsinki_root.iter("node")}
    expect: set[int] = set()
    for w in helsinki_root.iter("way"):
        refs = [int(nd.get("ref")) for nd in w.iter("nd")]
        for a, b in zip(refs[:-1], refs[1:], strict=True):
            if (a in node_ids) != (b in node_ids):
                expect.add(a if a in node_ids else b)
    d = osm.read_osm(HELSINKI)
    assert set(d.cut) == expect and len(expect) == 117
    G = d.graph()
    cut = G.graph["zebra_gis_cut_nodes"]  # of the drive network: 15, with their lon/lat
    assert len(cut) == 15 and all(cut[n] == d.nodes[n] for n in cut)
    # a bbox clip adds the nodes a way it leaves out shares with a kept way: Lönnrotinkatu goes on
    # from 292725458, beyond the box (a way the clip leaves out)
    clip = osm.read_osm(HELSINKI, bbox=(24.9380, 60.1675, 24.9434, 60.1702))
    assert [t.get("name") for t in clip.cut[292725458]] == ["Lönnrotinkatu"]
    assert len([w for w, (refs, _) in d.ways.items() if 292725458 in refs and w not in clip.ways]) == 1
    assert set(clip.cut) >= {n for n in expect if n in clip.nodes}
    for n in clip.cut:
        assert any(n in refs for wid, (refs, _) in d.ways.items() if wid not in clip.ways) or n in d.cut
    Gc = clip.graph()
    assert 292725458 in Gc.graph["zebra_gis_cut_nodes"] and len(Gc.graph["zebra_gis_cut_nodes"]) == 13


def test_a_clip_onto_its_own_extract_is_refused(tmp_path: Path) -> None:
    """clip_osm_file(a, a, bbox) replaced the extract with its clip (the Paris sample, 850 nodes,
    clipped onto itself to a 200 m box: the file then held the clip alone, 103 nodes)."""
    import shutil

    from zebra_gis.errors import OutputError
    from zebra_gis.osm import clip_osm_file

    src = tmp_path / "p.osm.bz2"
    shutil.copy(PARIS, src)
    before = src.read_bytes()
    with pytest.raises(OutputError, match="is the OSM file it is clipped from"):
        clip_osm_file(src, src, bbox=(2.359, 48.862, 2.362, 48.864))
    assert src.read_bytes() == before
    assert clip_osm_file(src, tmp_path / "c.osm", bbox=(2.359, 48.862, 2.362, 48.864))["nodes"] > 0


def test_visible_without_a_filter_keeps_highway_ways_in_sight_only() -> None:
    """visible(None): every way with a highway tag that is not hidden; a building (no highway)
    is no street, a tunnel is out of sight."""
    keep = osm.visible(None)
    assert keep({"highway": "residential"}) and keep({"highway": "footway", "covered": "no"})
    assert not keep({"building": "yes"}) and not keep({"highway": "residential", "tunnel": "yes"})
    assert keep.__name__ == "all (tunnels and covered ways left out)"
