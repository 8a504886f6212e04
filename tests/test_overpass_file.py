"""``--osm overpass``: the OSM data of a bbox downloaded from Overpass (a loopback server here) into
a cached file, then read as any OSM file; errors name the problem and the fix."""

from __future__ import annotations

import bz2
import math
import re
import socket
from pathlib import Path
from urllib.parse import unquote_plus

import pyogrio
import pytest
from click.testing import CliRunner
from overpass_answer import overpass_answer
from tileserver import TileServer

from zebra_gis.cli import main
from zebra_gis.errors import EmptyAreaError, OptionError, ServiceError
from zebra_gis.overpass import osm_file_from_overpass, overpass_query
from zebra_gis.roads import road_model_from_file

SAMPLE = Path(__file__).parent.parent / "sample_data" / "paris_sample.osm.bz2"
MONACO = Path(__file__).parent / "data" / "monaco_clip.osm.bz2"
BBOX = (2.358, 48.861, 2.364, 48.865)


def _answer() -> str:
    """What Overpass answers with ``out meta``: the sample's objects with versions and timestamps."""
    xml = bz2.decompress(SAMPLE.read_bytes()).decode()
    xml = re.sub(r'(<(?:node|way|relation) id="\d+")', r'\1 timestamp="2024-05-01T10:00:00Z" uid="1" user="m"', xml)
    return xml.replace('generator="', 'generator="Overpass API 0.7.62 ', 1)


@pytest.fixture()
def overpass():
    with TileServer() as srv:
        srv.route("/api/interpreter", _answer(), content_type="application/osm3s+xml")
        yield srv


def test_the_query_asks_for_complete_streets_crossings_and_metadata():
    q = overpass_query(BBOX, timeout_s=90)
    box = "(48.8610000,2.3580000,48.8650000,2.3640000)"
    # the box on each query (a global [bbox:] would also restrict the ways beyond it, way(bn))
    assert q.startswith("[out:xml][timeout:90];") and "[bbox:" not in q
    for part in (f'way["highway"]{box};', f'node["crossing"]{box};',
                 f'node["highway"~"^(crossing|traffic_signals)$"]{box};', "(._;>;)->.streets;", ".streets out meta;",
                 '(way(bn.streets)["highway"]; - .streets;);'):
        assert part in q
    assert q.count("out meta;") == 2


def test_cli_roads_from_overpass_equals_the_file_and_is_cached(overpass, tmp_path, monkeypatch):
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "cache"))
    url = overpass.url + "/api/interpreter"
    args = ["-q", "roads", "--osm", "overpass", "--bbox", ",".join(map(str, BBOX)), "--overpass-url", url]
    r = CliRunner().invoke(main, [*args, "--out", str(tmp_path / "a.gpkg")])
    assert r.exit_code == 0, r.output
    posts = overpass.requests_for("/api/interpreter")
    assert len(posts) == 1 and posts[0][0] == "POST" and posts[0][3]["User-Agent"].startswith("zebra_gis/")
    query = unquote_plus(overpass.bodies[overpass.log.index(posts[0])].decode())
    assert query.startswith("data=[out:xml]") and "out meta;" in query
    (cached,) = (tmp_path / "cache" / "zebra_gis" / "overpass").glob("osm_*.osm")
    want = road_model_from_file(cached, bbox=BBOX)
    for name in ("roads", "intersections", "blocks", "osm_crossings"):
        assert pyogrio.read_info(tmp_path / "a.gpkg", layer=name)["features"] == len(getattr(want, name)) > 0, name
    # a second run over the same bbox sends nothing
    overpass.reset_log()
    again = CliRunner().invoke(main, [*args, "--out", str(tmp_path / "b.gpkg")])
    assert again.exit_code == 0, again.output
    assert overpass.requests_for("/api/interpreter") == []
    refreshed = CliRunner().invoke(main, [*args, "--overpass-refresh", "--out", str(tmp_path / "r.gpkg")])
    assert refreshed.exit_code == 0 and len(overpass.requests_for("/api/interpreter")) == 1
    # without a bbox there is no area to ask for
    nobox = CliRunner().invoke(main, ["-q", "roads", "--osm", "overpass", "--out", str(tmp_path / "c.gpkg")])
    assert nobox.exit_code == 2 and "--osm overpass needs --bbox" in nobox.output


def _answering(srv: TileServer, extract: Path) -> None:
    """Let ``srv`` answer each query as Overpass would over the data of ``extract``."""
    srv.route("/api/interpreter", lambda body: overpass_answer(extract, unquote_plus(body.decode()).removeprefix("data=")),
              content_type="application/osm3s+xml")


def _junctions(model) -> dict:
    """Each intersection by its OSM nodes: position (cm), its arms' bearings (0.1°), at_data_edge."""
    it = model.intersections
    return {tuple(sorted(ids)): (round(p.x, 2), round(p.y, 2), tuple(round(b, 1) for b in bb), bool(edge))
            for ids, p, bb, edge in zip(it["osm_node_ids"], it.geometry, it["approach_bearings_deg"],
                                        it["at_data_edge"], strict=True)}


def _edge_counts(model) -> tuple[int, int, int, int]:
    """(intersections, their arms, intersections at_data_edge, roads at_data_edge)."""
    it = model.intersections
    return len(it), int(it["street_count"].sum()), int(it["at_data_edge"].sum()), int(model.roads["at_data_edge"].sum())


def test_junctions_at_the_edge_of_an_overpass_answer_equal_the_clipped_file(tmp_path):
    """Overpass leaves out every way that does not touch the box, so a street meeting a downloaded one
    just outside it was simply absent: nothing marked the edge of the data (no cut nodes), a junction
    near the edge merged with the dead end its lost arm left and lost arms, and ``at_data_edge``
    was never set. The answer now names those ways without their nodes, as a clipped file does: the
    same bbox gives the same junctions (position, bearings, flags) as the OSM file clipped to it
    (before: 9 intersections with 31 arms, none flagged, against the file's 10 with 34, 1 flagged)."""
    bbox = (7.4185, 43.7305, 7.4225, 43.7335)
    with TileServer() as srv:
        _answering(srv, MONACO)
        cached = osm_file_from_overpass(bbox, endpoint=srv.url + "/api/interpreter", cache_dir=tmp_path)
    want = road_model_from_file(MONACO, bbox=bbox)
    got = road_model_from_file(cached, bbox=bbox)
    assert _edge_counts(want) == (10, 34, 1, 10)
    assert _edge_counts(got) == (10, 34, 1, 10)
    assert _junctions(got) == _junctions(want)
    assert len(got.graph.graph["zebra_gis_cut_nodes"]) == 19
    assert got.graph.graph["zebra_gis_cut_nodes"] == want.graph.graph["zebra_gis_cut_nodes"]
    key = ["u", "v", "at_data_edge"]
    assert sorted(map(tuple, got.roads[key].to_numpy().tolist())) == sorted(map(tuple, want.roads[key].to_numpy().tolist()))


def test_cli_roads_from_overpass_flags_the_edge_as_the_clipped_file_does(tmp_path, monkeypatch):
    """``roads --osm overpass --bbox`` on the sample's data: the junction and the 22 roads the box cuts
    are flagged as from the file clipped to the bbox (none were before)."""
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "cache"))
    with TileServer() as srv:
        _answering(srv, SAMPLE)
        r = CliRunner().invoke(main, ["-q", "roads", "--osm", "overpass", "--bbox", ",".join(map(str, BBOX)),
                                      "--overpass-url", srv.url + "/api/interpreter", "--out", str(tmp_path / "a.gpkg")])
    assert r.exit_code == 0, r.output
    want = road_model_from_file(SAMPLE, bbox=BBOX)
    assert _edge_counts(want) == (32, 108, 1, 22)
    it = pyogrio.read_dataframe(tmp_path / "a.gpkg", layer="intersections")
    roads = pyogrio.read_dataframe(tmp_path / "a.gpkg", layer="roads")
    assert (len(it), int(it["street_count"].sum()), int(it["at_data_edge"].sum()),
            int(roads["at_data_edge"].sum())) == (32, 108, 1, 22)


def test_overpass_errors_are_one_line_with_the_fix(overpass, tmp_path):
    url = overpass.url + "/api/interpreter"
    with pytest.raises(OptionError, match=r"more than Overpass is asked for at once .*Geofabrik"):
        osm_file_from_overpass((2.0, 48.0, 2.5, 48.5), endpoint=url, cache_dir=tmp_path)
    overpass.route("/api/interpreter", '<?xml version="1.0"?><osm version="0.6"><remark> runtime error: Query timed '
                   "out in \"query\" at line 3 after 91 seconds. </remark></osm>", content_type="application/xml")
    with pytest.raises(ServiceError, match=r"could not answer: runtime error: Query timed out.*smaller bbox"):
        osm_file_from_overpass(BBOX, endpoint=url, cache_dir=tmp_path)
    overpass.route("/api/interpreter", "<html>rate limited</html>", content_type="text/html")
    with pytest.raises(ServiceError, match="something other than OSM XML"):
        osm_file_from_overpass(BBOX, endpoint=url, cache_dir=tmp_path)
    overpass.route("/api/interpreter", '<?xml version="1.0"?><osm version="0.6"><node id="1" lat="48.862" '
                   'lon="2.36"/><way id="2"><nd ref="1"/><tag k="railway" v="tram"/></way></osm>',
                   content_type="application/xml")
    with pytest.raises(EmptyAreaError, match="no streets in the bbox"):  # tram tracks are no streets
        osm_file_from_overpass(BBOX, endpoint=url, cache_dir=tmp_path)
    overpass.route("/api/interpreter", _answer(), content_type="application/osm3s+xml")
    overpass.inject("/api/interpreter", "truncate")  # a complete HTTP answer of half the file
    with pytest.raises(ServiceError, match=r"was cut off after \d+ bytes \(no closing </osm>\); nothing was kept"):
        osm_file_from_overpass(BBOX, endpoint=url, cache_dir=tmp_path)
    overpass.inject("/api/interpreter", "short_read")  # the connection drops mid-answer
    with pytest.raises(ServiceError, match="its answer broke off"):
        osm_file_from_overpass(BBOX, endpoint=url, cache_dir=tmp_path, retries=0)
    overpass.inject("/api/interpreter", 400)
    with pytest.raises(ServiceError, match=r"malformed \(HTTP 400\); is --overpass-url an Overpass interpreter"):
        osm_file_from_overpass(BBOX, endpoint=url, cache_dir=tmp_path)
    overpass.always("/api/interpreter", 429)
    with pytest.raises(ServiceError, match=r"refused the query \(rate limit"):
        osm_file_from_overpass(BBOX, endpoint=url, cache_dir=tmp_path, retries=0)
    # untrusted endpoints (a security review): an answer declaring 50 GB (a MemoryError), a DTD
    # declaring entities (kept in the cache, every rerun failed on it)
    overpass.always("/api/interpreter", None)
    overpass.inject("/api/interpreter", ("declare", 50_000_000_000))
    with pytest.raises(ServiceError, match=r"too large \(the answer declares 50000.0 MB.*smaller bbox"):
        osm_file_from_overpass(BBOX, endpoint=url, cache_dir=tmp_path, retries=0)
    overpass.route("/api/interpreter", _answer().replace('<osm version', '<!DOCTYPE osm [<!ENTITY x SYSTEM '
                                                          '"file:///etc/passwd">]>\n<osm version', 1),
                   content_type="application/osm3s+xml")
    with pytest.raises(ServiceError, match="declares a DTD, which Overpass never sends: refused, nothing was kept"):
        osm_file_from_overpass(BBOX, endpoint=url, cache_dir=tmp_path, retries=0)
    overpass.route("/api/interpreter", _answer(), content_type="application/osm3s+xml")
    assert not list(tmp_path.glob("*.osm"))  # nothing half-written, nothing cached
    # a refusal once, then the answer: asked again after the wait, and kept
    overpass.always("/api/interpreter", None)
    overpass.inject("/api/interpreter", ("status", 429, {"Retry-After": "1"}))
    overpass.reset_log()
    got = osm_file_from_overpass(BBOX, endpoint=url, cache_dir=tmp_path, retries=1)
    assert len(overpass.requests_for("/api/interpreter")) == 2 and got.read_bytes().rstrip().endswith(b"</osm>")
    with pytest.raises(OptionError, match=r"with the --osm-margin of 300 m\) covers 2[0-9.]+ km²"):
        osm_file_from_overpass((2.29, 48.84, 2.37, 48.88), endpoint=url, cache_dir=tmp_path,
                               margin_note="--osm-margin of 300 m")
    with socket.socket() as sock:  # a port nobody listens on
        sock.bind(("127.0.0.1", 0))
        port = sock.getsockname()[1]
    with pytest.raises(ServiceError, match="cannot reach Overpass at 127.0.0.1"):
        osm_file_from_overpass(BBOX, endpoint=f"http://127.0.0.1:{port}/api/interpreter", cache_dir=tmp_path,
                               retries=0)


def test_detect_from_overpass_then_export_osm_finds_the_downloaded_file(overpass, tmp_path, monkeypatch):
    """The whole mapper path without a local extract: detect on the downloaded data (the bbox grown by
    --osm-margin), then export-osm reads the same cached file, whose metadata (out meta) it needs."""
    import sqlite3

    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "cache"))
    _answering(overpass, SAMPLE)  # Overpass's answer to the query: the streets beyond the box without their nodes
    ortho = SAMPLE.parent / "paris_sample_ortho.tif"
    gpkg = tmp_path / "d.gpkg"
    r = CliRunner().invoke(main, ["-q", "detect", "--osm", "overpass", "--overpass-url", overpass.url + "/api/interpreter",
                                  "--bbox", "2.3600,48.8620,2.3625,48.8640", "--osm-margin", "100",
                                  "--imagery", str(ortho), "--out", str(gpkg)])
    assert r.exit_code == 0, r.output
    query = unquote_plus(overpass.bodies[0].decode())
    # the bbox grown by 100 m: about 0.0014 degrees of latitude each side
    s, w, n, e = (float(v) for v in re.search(r'way\["highway"\]\(([^)]+)\)', query).group(1).split(","))
    assert 48.8620 - s == pytest.approx(100 / 111_200, rel=0.02) and n - 48.8640 == pytest.approx(100 / 111_200, rel=0.02)
    with sqlite3.connect(gpkg) as con:
        info = dict(con.execute("SELECT key, value FROM run_info").fetchall())
    assert "zebra_gis/overpass/osm_" in info["osm"] and Path(info["osm"]).exists()
    n_found = pyogrio.read_info(gpkg, layer="crossings")["features"]
    assert n_found >= 3
    out = tmp_path / "review.osm"
    x = CliRunner().invoke(main, ["-q", "export-osm", str(gpkg), "--out", str(out), "--allow-synthetic"])
    assert x.exit_code == 0, x.output  # the answer carries versions and timestamps: a valid review file
    assert out.read_text().count("crossing:markings") >= 1
    assert len(overpass.requests_for("/api/interpreter")) == 1


def test_the_area_to_download_is_the_bbox_or_the_imagery_extent_grown_by_the_margin(tmp_path):
    """detect --osm overpass without --bbox downloads the GeoTIFF's extent (and the margin); tile
    imagery has no extent: the message says to give --bbox."""
    import rasterio
    import rasterio.warp

    from zebra_gis.overpass import overpass_area

    ortho = SAMPLE.parent / "paris_sample_ortho.tif"
    with rasterio.open(ortho) as ds:
        w, s, e, n = rasterio.warp.transform_bounds(ds.crs, "EPSG:4326", *ds.bounds)
    assert overpass_area(None, imagery=ortho) == pytest.approx((w, s, e, n), abs=2e-6)
    gw, gs, ge, gn = overpass_area(None, imagery=ortho, margin_m=100.0)
    assert (s - gs) * 111_200 == pytest.approx(100, rel=0.02) and (gn - n) * 111_200 == pytest.approx(100, rel=0.02)
    assert (w - gw) * 111_200 * math.cos(math.radians(48.86)) == pytest.approx(100, rel=0.02)
    assert overpass_area(BBOX, imagery=ortho) == BBOX  # a bbox wins over the imagery
    for imagery in (None, "https://tiles.example/{z}/{x}/{y}.png"):
        with pytest.raises(OptionError, match="needs --bbox W,S,E,N"):
            overpass_area(None, imagery=imagery)
    r = CliRunner().invoke(main, ["-q", "detect", "--osm", "overpass", "--imagery", "https://tiles.example/{z}/{x}/{y}.png",
                                  "--out", str(tmp_path / "x.gpkg")])
    assert r.exit_code == 2 and "needs --bbox W,S,E,N" in r.output and "no extent of its own" in r.output


def test_a_cached_answer_that_does_not_parse_names_the_refresh(tmp_path, monkeypatch):
    """A cached Overpass answer that cannot be parsed said "download or export it again", which
    the user never did: it names --overpass-refresh. A file elsewhere keeps the general advice."""
    from zebra_gis.errors import CorruptFileError
    from zebra_gis.osm import default_overpass_cache

    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "cache"))
    folder = default_overpass_cache()
    folder.mkdir(parents=True)
    broken = '<?xml version="1.0"?><osm version="0.6"><node id="1" lat="48.86" lon="2.36"><tag k="a" v="b"'
    cached = folder / "osm_2.3580_48.8610_2.3640_48.8650_0123456789abcdef.osm"
    cached.write_text(broken)
    with pytest.raises(CorruptFileError, match="it is a cached Overpass answer: run again with --overpass-refresh"):
        road_model_from_file(cached)
    other = tmp_path / "osm_mine.osm"
    other.write_text(broken)
    with pytest.raises(CorruptFileError, match="download or export it again"):
        road_model_from_file(other)


# --- cases found by mutation testing (round 3) ---


def test_the_cache_is_kept_per_endpoint_and_refuses_empty_bboxes_and_hostless_urls(overpass, tmp_path):
    """The cached answer is the endpoint's own: a second --overpass-url over the same bbox asks that
    server (a cache keyed by the query alone served the first server's data); a bbox of zero width
    and an endpoint without a host are refused before anything is sent."""
    with TileServer() as other:
        other.route("/api/interpreter", _answer(), content_type="application/osm3s+xml")
        a = osm_file_from_overpass(BBOX, endpoint=overpass.url + "/api/interpreter", cache_dir=tmp_path)
        b = osm_file_from_overpass(BBOX, endpoint=other.url + "/api/interpreter", cache_dir=tmp_path)
        assert a != b and len(list(tmp_path.glob("osm_*.osm"))) == 2
        assert len(overpass.requests_for("/api/interpreter")) == 1 == len(other.requests_for("/api/interpreter"))
    for bad in ((2.36, 48.861, 2.36, 48.865), (2.358, 48.863, 2.364, 48.863)):
        with pytest.raises(OptionError, match=r"invalid bbox .*need W < E and S < N"):
            osm_file_from_overpass(bad, endpoint=overpass.url + "/api/interpreter", cache_dir=tmp_path)
    with pytest.raises(OptionError, match=r"invalid Overpass endpoint 'http:///api/interpreter'"):
        osm_file_from_overpass(BBOX, endpoint="http:///api/interpreter", cache_dir=tmp_path)
    assert len(overpass.requests_for("/api/interpreter")) == 1


def test_a_remark_after_partial_data_is_an_error_not_a_cached_answer(overpass, tmp_path):
    """Overpass writes a runtime error's <remark> at the end of an answer it has already started
    (the data so far, then the remark, then </osm>): that half answer must not be kept."""
    url = overpass.url + "/api/interpreter"
    body = _answer()
    assert len(body) > 8000
    cut = body.rindex("</osm>")
    overpass.route("/api/interpreter", body[:cut] + "  <remark> runtime error: Query run out of memory using about "
                   "2048 MB of RAM. </remark>\n</osm>\n", content_type="application/osm3s+xml")
    with pytest.raises(ServiceError, match=r"could not answer: runtime error: Query run out of memory using about "
                                           r"2048 MB of RAM\.; retry later"):
        osm_file_from_overpass(BBOX, endpoint=url, cache_dir=tmp_path)
    assert not list(tmp_path.glob("*.osm"))


def test_retry_after_is_waited_for_up_to_a_minute(overpass, tmp_path, monkeypatch):
    """A 429 asking for 5 s is retried after 5 s (not the 2 s back-off); one asking for an hour is
    reported at once, not slept through."""
    import zebra_gis.overpass as op

    waits: list[float] = []
    monkeypatch.setattr(op.time, "sleep", waits.append)
    url = overpass.url + "/api/interpreter"
    overpass.inject("/api/interpreter", ("status", 429, {"Retry-After": "5"}))
    got = osm_file_from_overpass(BBOX, endpoint=url, cache_dir=tmp_path / "a", retries=1)
    assert got.exists() and waits == [5.0]
    waits.clear()
    overpass.inject("/api/interpreter", ("status", 429, {"Retry-After": "3600"}))
    with pytest.raises(ServiceError, match=r"refused the query \(rate limit: too many requests\)"):
        osm_file_from_overpass(BBOX, endpoint=url, cache_dir=tmp_path / "b", retries=2)
    assert waits == [] and len(overpass.requests_for("/api/interpreter")) == 3  # 2 above, then 1


def test_answers_with_single_quotes_or_a_bom_and_tile_folders_without_bbox(overpass, tmp_path):
    """OSM XML written with single-quoted attributes (or after a UTF-8 BOM) is OSM XML with streets;
    a local tile folder, like a URL template, has no extent to download."""
    from zebra_gis.overpass import overpass_area

    url = overpass.url + "/api/interpreter"
    body = ("<?xml version='1.0'?><osm version='0.6'><node id='1' lat='48.862' lon='2.36' version='1'/>"
            "<node id='2' lat='48.863' lon='2.361' version='1'/><way id='3' version='1'><nd ref='1'/><nd ref='2'/>"
            "<tag k='highway' v='residential'/></way></osm>")
    overpass.route("/api/interpreter", body, content_type="application/osm3s+xml")
    assert osm_file_from_overpass(BBOX, endpoint=url, cache_dir=tmp_path / "q").read_text() == body
    overpass.route("/api/interpreter", "\ufeff" + _answer(), content_type="application/osm3s+xml")
    assert osm_file_from_overpass(BBOX, endpoint=url, cache_dir=tmp_path / "bom").stat().st_size > 8000
    tiles = tmp_path / "tiles"
    (tiles / "18" / "132700").mkdir(parents=True)
    with pytest.raises(OptionError, match=r"needs --bbox W,S,E,N.*\(tile imagery has no extent of its own\)"):
        overpass_area(None, imagery=tiles)
