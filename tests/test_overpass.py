"""Overpass (and Nominatim) through zebra_gis.osm against a loopback server with a recorded response.

The "recorded" Overpass ``[out:json]`` response is built from the OSM fixture
``tests/data/monaco_clip.osm.bz2`` (© OpenStreetMap contributors, ODbL): the ways that pass the
``drive`` filter (what osmnx's Overpass query selects) and their nodes, as Overpass JSON elements.
The road model built from it through osmnx's Overpass code must equal the one built from the
file. No network: the server listens on 127.0.0.1.
"""

from __future__ import annotations

import json
import socket
import time
from pathlib import Path
from urllib.parse import unquote_plus

import osmnx as ox
import pytest
from tileserver import TileServer

from zebra_gis import osm
from zebra_gis.errors import ServiceError
from zebra_gis.roads import road_model_from_file, road_model_from_graph

FIXTURE = Path(__file__).parent / "data" / "monaco_clip.osm.bz2"

# what overpass-api.de/api/status answers (osmnx reads line 5 for free slots)
STATUS = (
    "Connected as: 2130706433\nCurrent time: 2025-01-01T00:00:00Z\nAnnounced endpoint: none\n"
    "Rate limit: 2\n2 slots available now.\nCurrently running queries (pid, space limit, time limit, start time):\n"
)


def overpass_json(data: osm.OsmData, way_filter=osm.drive_filter) -> dict:
    """Overpass ``[out:json]`` response (``way[...];>;out;``) for the ways of ``data`` passing ``way_filter``."""
    elements = []
    used: set[int] = set()
    ways = []
    for wid, (refs, tags) in sorted(data.ways.items()):
        if way_filter(tags):
            ways.append({"type": "way", "id": wid, "nodes": list(refs), "tags": dict(tags)})
            used.update(refs)
    for nid in sorted(used):
        lon, lat = data.nodes[nid]
        el = {"type": "node", "id": nid, "lat": lat, "lon": lon}
        if nid in data.node_tags:
            el["tags"] = dict(data.node_tags[nid])
        elements.append(el)
    elements.extend(ways)
    return {
        "version": 0.6,
        "generator": "Overpass API 0.7.62 (loopback recording)",
        "osm3s": {"timestamp_osm_base": "2025-01-01T00:00:00Z",
                  "copyright": "The data included in this document is from www.openstreetmap.org. "
                               "The data is made available under ODbL."},
        "elements": elements,
    }


@pytest.fixture(scope="module")
def recorded():
    data = osm.read_osm(FIXTURE)
    w, s, e, n = data.bounds()
    pad = 1e-3
    return {"json": json.dumps(overpass_json(data)), "bbox": (w - pad, s - pad, e + pad, n + pad)}


@pytest.fixture(scope="module")
def file_model():
    # Overpass graphs carry no data extent; a graph given to road_model_from_graph is taken as it is,
    # tunnels included (road_model_from_file leaves them out of the network it builds)
    return road_model_from_file(FIXTURE, close_blocks_at_edge=False, hidden=True)


@pytest.fixture()
def overpass(recorded):
    with TileServer() as srv:
        srv.route("/api/interpreter", recorded["json"])
        srv.route("/api/status", STATUS, content_type="text/plain")
        yield srv


def _same_model(a, b):
    assert len(a.roads) == len(b.roads) > 100
    assert len(a.intersections) == len(b.intersections) > 50
    assert len(a.blocks) == len(b.blocks) > 50
    la, lb = float(a.roads["length_m"].sum()), float(b.roads["length_m"].sum())
    assert abs(la - lb) <= 1e-6 * lb
    assert a.crs == b.crs
    ba, bb = float(a.blocks.area.sum()), float(b.blocks.area.sum())
    assert abs(ba - bb) <= 1e-6 * bb


def test_graph_from_bbox_via_loopback_equals_file(overpass, recorded, file_model, tmp_path):
    G = osm.graph_from_bbox(recorded["bbox"], endpoint=overpass.url + "/api", timeout=10,
                            cache_folder=tmp_path / "ox", retain_all=True)
    posts = overpass.requests_for("/api/interpreter")
    assert len(posts) == 1 and posts[0][0] == "POST"
    query = unquote_plus(overpass.bodies[overpass.log.index(posts[0])].decode())
    assert "[out:json]" in query and '["highway"]' in query and "poly:" in query
    # the file's filter, not osmnx's: trails are not streets, a street tagged service=alley is one
    assert query.count('|trail"]') == 1 and "alley" not in query and '["motorcar"!~"no"]' in query
    assert posts[0][3]["User-Agent"].startswith("OSMnx")
    assert len(overpass.requests_for("/api/status")) == 1  # osmnx's rate-limit check
    _same_model(road_model_from_graph(G), file_model)

    # the osmnx cache folder answers the same query again: no request at all
    overpass.reset_log()
    G2 = osm.graph_from_bbox(recorded["bbox"], endpoint=overpass.url + "/api", timeout=10,
                             cache_folder=tmp_path / "ox", retain_all=True)
    assert overpass.log == [] and list((tmp_path / "ox").glob("*.json"))
    assert G2.number_of_edges() == G.number_of_edges()


def test_graph_from_place_via_loopback_nominatim(overpass, recorded, file_model, tmp_path, monkeypatch):
    w, s, e, n = recorded["bbox"]
    result = [{
        "place_id": 1, "licence": "Data © OpenStreetMap contributors, ODbL 1.0.", "osm_type": "relation",
        "osm_id": 1124039, "lat": str((s + n) / 2), "lon": str((w + e) / 2), "class": "boundary",
        "type": "administrative", "place_rank": 8, "importance": 0.8, "addresstype": "country",
        "name": "Monaco", "display_name": "Monaco", "boundingbox": [str(s), str(n), str(w), str(e)],
        "geojson": {"type": "Polygon", "coordinates": [[[w, s], [e, s], [e, n], [w, n], [w, s]]]},
    }]
    overpass.route("/nominatim/search", json.dumps(result))
    # zebra_gis.osm has no Nominatim endpoint option (yet): point osmnx at the loopback server
    monkeypatch.setattr(ox.settings, "nominatim_url", overpass.url + "/nominatim")
    G = osm.graph_from_place("Monaco", endpoint=overpass.url + "/api", timeout=10,
                             cache_folder=tmp_path / "ox", retain_all=True)
    assert len(overpass.requests_for("/nominatim/search")) == 1
    _same_model(road_model_from_graph(G), file_model)


def test_offline_endpoint_raises_service_error(recorded, tmp_path, monkeypatch):
    with socket.socket() as sock:  # a port nobody listens on
        sock.bind(("127.0.0.1", 0))
        port = sock.getsockname()[1]
    # with rate limiting on, osmnx waits 60 s when /status is unreachable (see the report)
    monkeypatch.setattr(ox.settings, "overpass_rate_limit", False)
    t0 = time.monotonic()
    with pytest.raises(ServiceError) as ei:
        osm.graph_from_bbox(recorded["bbox"], endpoint=f"http://127.0.0.1:{port}/api", timeout=2,
                            cache_folder=tmp_path / "ox")
    msg = str(ei.value)
    assert "\n" not in msg and "cannot reach the Overpass API" in msg and "local OSM file" in msg
    assert time.monotonic() - t0 < 10
    assert isinstance(ei.value, ConnectionError)


def test_overpass_server_error_is_a_service_error(overpass, recorded, tmp_path):
    overpass.always("/api/interpreter", 400)
    with pytest.raises(ServiceError, match="Overpass request for bbox .* failed") as ei:
        osm.graph_from_bbox(recorded["bbox"], endpoint=overpass.url + "/api", timeout=5,
                            cache_folder=tmp_path / "ox")
    assert "\n" not in str(ei.value)


def test_graph_from_bbox_marks_the_streets_its_truncation_cut(overpass, file_model, tmp_path):
    """osmnx cuts its download to the bbox: a junction there lost arms, a street ended in a dead end
    that the consolidation merged into the junction beside it, and nothing said so (no cut nodes,
    ``at_data_edge`` never set; one junction of this bbox differed from the full data's unflagged).
    The nodes whose streets osmnx counted before cutting (``street_count``) above those left are
    the edge of the data now, as a clipped file's are."""
    bbox = (7.4185, 43.7305, 7.4225, 43.7335)
    G = osm.graph_from_bbox(bbox, endpoint=overpass.url + "/api", timeout=10, cache_folder=tmp_path / "ox",
                            retain_all=True)
    cut = G.graph.get("zebra_gis_cut_nodes", {})
    assert len(cut) == 19  # none before
    w, s, e, n = bbox
    assert all(w <= x <= e and s <= y <= n for x, y in cut.values())  # osmnx kept the nodes inside the box only
    model = road_model_from_graph(G)
    it = model.intersections
    assert (len(it), int(it["street_count"].sum()), int(it["at_data_edge"].sum()),
            int(model.roads["at_data_edge"].sum())) == (12, 41, 4, 19)
    full = {tuple(sorted(ids)): sorted(bb) for ids, bb in zip(file_model.intersections["osm_node_ids"],
                                                             file_model.intersections["approach_bearings_deg"],
                                                             strict=True)}

    def as_in_full(ids, bearings) -> bool:
        ref = full.get(tuple(sorted(ids)))
        return ref is not None and len(ref) == len(bearings) and all(
            abs((a - b + 180) % 360 - 180) <= 1.0 for a, b in zip(ref, sorted(bearings), strict=True))

    differ = [not as_in_full(ids, bb) for ids, bb in zip(it["osm_node_ids"], it["approach_bearings_deg"], strict=True)]
    assert sum(differ) == 1
    assert all(edge for d, edge in zip(differ, it["at_data_edge"], strict=True) if d)  # every one that differs is flagged
