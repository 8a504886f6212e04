"""Tests of ``zebra-gis roads`` (click runner, real files, GeoPackage read back with pyogrio)."""

from __future__ import annotations

import bz2
import sqlite3
from pathlib import Path

import pyogrio
import pytest
from click.testing import CliRunner

from zebra_gis.cli import main

PARIS = Path(__file__).parent.parent / "sample_data" / "paris_sample.osm.bz2"
MONACO_PBF = Path(__file__).parent / "data" / "monaco_clip.osm.pbf"


def _run(*args: str):
    return CliRunner().invoke(main, ["-q", "roads", *args], catch_exceptions=False)


def test_roads_writes_geopackage(tmp_path: Path) -> None:
    out = tmp_path / "paris.gpkg"
    res = _run("--osm", str(PARIS), "--out", str(out))
    assert res.exit_code == 0, res.output
    layers = dict(pyogrio.list_layers(out))
    assert {"roads", "intersections", "blocks", "osm_crossings", "run_info"} <= set(layers)
    assert layers["roads"] == "LineString" and layers["intersections"] == "Point" and layers["blocks"] == "Polygon"
    fields = {name: set(pyogrio.read_info(out, layer=name)["fields"]) for name in ("roads", "intersections", "blocks", "osm_crossings")}
    assert {"edge_id", "u", "v", "osmid", "highway", "name", "lanes", "oneway", "bearing_deg", "length_m", "width_m", "width_source", "tram"} <= fields["roads"]
    assert {"intersection_id", "street_count", "approach_bearings_deg", "highway_classes", "traffic_signals", "osm_node_ids"} <= fields["intersections"]
    assert {"block_id", "area_m2", "touches_main_road"} <= fields["blocks"]
    assert {"osm_type", "osm_id", "crossing", "crossing_markings", "crossing_ref", "zebra", "bearing_deg", "tags"} <= fields["osm_crossings"]
    for name in ("roads", "intersections", "blocks", "osm_crossings"):
        assert pyogrio.read_info(out, layer=name)["crs"] == "EPSG:4326"
    # counts in the summary equal the layers' feature counts
    n = {name: pyogrio.read_info(out, layer=name)["features"] for name in ("roads", "intersections", "blocks", "osm_crossings")}
    assert f"{n['roads']} roads, {n['intersections']} intersections, {n['blocks']} blocks, {n['osm_crossings']} OSM crossings" in res.output
    assert "EPSG:4326" in res.output and "UTM zone 31N" in res.output
    cr = pyogrio.read_dataframe(out, layer="osm_crossings")
    assert f"{int(cr['zebra'].sum())} zebra" in res.output
    with sqlite3.connect(out) as con:
        keys = dict(con.execute("select key, value from run_info").fetchall())
        described = dict(con.execute("select table_name, description from gpkg_contents").fetchall())
    assert keys["output_crs"] == "EPSG:4326"
    for name in ("roads", "intersections", "blocks", "osm_crossings"):  # the ODbL's attribution, on every layer
        assert described[name].endswith("Data © OpenStreetMap contributors, ODbL 1.0 "
                                        "(https://www.openstreetmap.org/copyright)."), described[name]


@pytest.mark.parametrize(("osm", "declared"), [(PARIS, "POINT"), (MONACO_PBF, "GEOMETRY")])
def test_osm_crossings_geometry_type_declared(osm: Path, declared: str, tmp_path: Path) -> None:
    # nodes only (the Paris sample: 250 points) is a POINT layer, which QGIS opens as one layer;
    # nodes and crossing ways together (Monaco: 241 points, 44 lines) need the generic GEOMETRY
    out = tmp_path / "r.gpkg"
    assert _run("--osm", str(osm), "--out", str(out)).exit_code == 0
    with sqlite3.connect(out) as con:
        got = dict(con.execute("select table_name, geometry_type_name from gpkg_geometry_columns").fetchall())
    assert got["osm_crossings"] == declared
    cr = pyogrio.read_dataframe(out, layer="osm_crossings")
    assert set(cr.geom_type) == ({"Point"} if declared == "POINT" else {"Point", "LineString"})
    # existing output without --overwrite: one-line error; with it: fine
    res2 = CliRunner().invoke(main, ["-q", "roads", "--osm", str(PARIS), "--out", str(out)])
    assert res2.exit_code == 1 and "--overwrite" in res2.output
    res3 = _run("--osm", str(PARIS), "--out", str(out), "--overwrite", "--crs", "utm", "--tolerance", "15")
    assert res3.exit_code == 0, res3.output
    assert pyogrio.read_info(out, layer="roads")["crs"] == "EPSG:32631"


def test_roads_pbf_with_bbox(tmp_path: Path) -> None:
    out = tmp_path / "m.gpkg"
    res = _run("--osm", str(MONACO_PBF), "--bbox", "7.420,43.731,7.424,43.734", "--out", str(out))
    assert res.exit_code == 0, res.output
    assert pyogrio.read_info(out, layer="roads")["features"] > 10


def test_roads_network_option_keeps_service_roads(tmp_path: Path) -> None:
    """--network drive_service: the service roads (a car park's entrance, a campus road) are in the
    model, recorded in run_info; the default leaves them out; an unknown network is a usage error."""
    runs = {}
    for net in ("drive", "drive_service"):
        out = tmp_path / f"{net}.gpkg"
        res = _run("--osm", str(MONACO_PBF), "--network", net, "--out", str(out))
        assert res.exit_code == 0, res.output
        runs[net] = pyogrio.read_dataframe(out, layer="roads")
    assert not (runs["drive"].highway == "service").any()
    # ~41 (a segment merged from a service and a street way takes either class: osmnx's set order)
    n_service = int((runs["drive_service"].highway == "service").sum())
    assert 36 <= n_service <= 46 and len(runs["drive_service"]) > len(runs["drive"]) + 30
    bad = CliRunner().invoke(main, ["-q", "roads", "--osm", str(MONACO_PBF), "--network", "walk",
                                    "--out", str(tmp_path / "w.gpkg")])
    assert bad.exit_code == 2 and "drive_service" in bad.output


def _bad_inputs(tmp_path: Path) -> dict[str, list[str]]:
    shp = tmp_path / "roads.shp"
    shp.write_text("x")
    corrupt = tmp_path / "corrupt.osm.bz2"
    corrupt.write_bytes(PARIS.read_bytes()[:4000])
    noroads = tmp_path / "noroads.osm"
    noroads.write_text(
        '<?xml version="1.0"?><osm version="0.6"><node id="1" lat="48.0" lon="2.0"/>'
        '<node id="2" lat="48.0" lon="2.001"/><way id="5"><nd ref="1"/><nd ref="2"/>'
        '<tag k="highway" v="footway"/></way></osm>'
    )
    assert bz2.decompress(PARIS.read_bytes())  # the source itself is fine
    overpass = tmp_path / "overpass.osm"  # an [out:json] answer saved under an OSM name
    overpass.write_text('{"version": 0.6, "generator": "Overpass API", "elements": []}')
    bounds = tmp_path / "bounds.osm"
    bounds.write_text('<?xml version="1.0"?><osm version="0.6">'
                      '<bounds minlat="48.85" minlon="2.30" maxlat="48.86" maxlon="2.31"/></osm>')
    return {
        "not OSM data; pass --osm overpass --bbox": ["--osm", str(overpass)],
        "header's bounds 2.3,48.85,2.31,48.86 hold none": ["--osm", str(bounds)],
        "looks like latitude first: W,S,E,N is longitude first, here 2.36,48.86,2.37,48.866":
            ["--osm", str(PARIS), "--bbox", "48.860,2.360,48.866,2.370"],
        "not found": ["--osm", str(tmp_path / "missing.osm.pbf")],
        "unsupported": ["--osm", str(shp)],
        "corrupt": ["--osm", str(corrupt)],
        "outside the data": ["--osm", str(PARIS), "--bbox", "10,10,10.1,10.1"],
        "no roads": ["--osm", str(noroads)],
    }


@pytest.mark.parametrize("case", ["not found", "unsupported", "corrupt", "outside the data", "no roads",
                                  "not OSM data; pass --osm overpass --bbox",
                                  "header's bounds 2.3,48.85,2.31,48.86 hold none",
                                  "looks like latitude first: W,S,E,N is longitude first, here 2.36,48.86,2.37,48.866"])
def test_roads_errors_are_one_line(tmp_path: Path, case: str) -> None:
    out = tmp_path / "out.gpkg"
    args = _bad_inputs(tmp_path)[case]
    res = CliRunner().invoke(main, ["-q", "roads", *args, "--out", str(out)])
    assert res.exit_code == 1
    text = res.output.strip()
    assert "Traceback" not in text and len(text.splitlines()) == 1
    assert text.startswith("Error:") and case in text
    assert not out.exists()


def test_progress_without_a_terminal_is_logged_with_verbose(tmp_path: Path, caplog) -> None:
    # no terminal (CliRunner, like cron or a pipe): no bars; with -v one line per tenth of each stage
    import logging

    caplog.set_level(logging.INFO, logger="zebra_gis.cli")
    res = CliRunner().invoke(main, ["-v", "roads", "--osm", str(PARIS), "--out", str(tmp_path / "r.gpkg")],
                             catch_exceptions=False)
    assert res.exit_code == 0, res.output
    lines = [r.getMessage() for r in caplog.records if r.name == "zebra_gis.cli"]
    assert "reading OSM: 0 of 3 (0 %)" in lines
    assert any(m.endswith("(100 %)") for m in lines)
    stages = {m.split(":")[0] for m in lines}
    assert {"reading OSM", "blocks"} <= stages
    assert len(lines) == len(set(lines)) < 80  # each stage's tenths once, not every call
    caplog.clear()
    res = CliRunner().invoke(main, ["roads", "--osm", str(PARIS), "--out", str(tmp_path / "r2.gpkg")],
                             catch_exceptions=False)
    assert res.exit_code == 0 and not [r for r in caplog.records if r.name == "zebra_gis.cli"]


# --- cases found by mutation testing (round 3) ---


def test_debug_shows_the_library_error_itself(tmp_path: Path) -> None:
    """--debug hands the error on (a traceback for the bug report) instead of the one-line message."""
    from zebra_gis.errors import InputFileNotFoundError

    args = ["roads", "--osm", str(tmp_path / "missing.osm"), "--out", str(tmp_path / "out.gpkg")]
    plain = CliRunner().invoke(main, ["-q", *args])
    assert plain.exit_code == 1 and plain.output.startswith("Error: ") and isinstance(plain.exception, SystemExit)
    debug = CliRunner().invoke(main, ["-q", "--debug", *args])
    assert isinstance(debug.exception, InputFileNotFoundError) and "missing.osm" in str(debug.exception)
    assert "Error: " not in debug.output


def test_progress_lines_are_logged_once_per_tenth_of_a_stage(caplog) -> None:
    """Without a terminal the progress is a log line per tenth of each stage, not one per chip."""
    import logging

    from zebra_gis.cli import TqdmProgress

    p = TqdmProgress(lines=True)
    with caplog.at_level(logging.INFO, logger="zebra_gis.cli"):
        for d in range(101):
            assert p(d, 100, "detecting crossings") is True
        p(0, 0, "writing")
        assert TqdmProgress(enabled=False, lines=True)(5, 10, "off") is True
    msgs = [r.getMessage() for r in caplog.records if r.name == "zebra_gis.cli"]
    assert len(msgs) == 12, msgs
    assert msgs[0] == "detecting crossings: 0 of 100 (0 %)" and msgs[1] == "detecting crossings: 10 of 100 (10 %)"
    assert msgs[10] == "detecting crossings: 100 of 100 (100 %)" and msgs[11] == "writing: 0 of 0 (100 %)"


def test_overpass_options_without_osm_overpass_are_usage_errors(tmp_path: Path) -> None:
    for opt in (["--overpass-refresh"], ["--overpass-url", "http://127.0.0.1:9/api/interpreter"]):
        res = CliRunner().invoke(main, ["-q", "roads", "--osm", str(tmp_path / "city.osm"), *opt,
                                        "--out", str(tmp_path / "o.gpkg")])
        assert res.exit_code == 2 and "--overpass-url and --overpass-refresh go with --osm overpass" in res.output
