"""Tests of zebra_gis.export.gpkg: real GeoPackages read back with pyogrio and sqlite3."""

from __future__ import annotations

import json
import os
import sqlite3
import xml.etree.ElementTree as ET

import geopandas as gpd
import numpy as np
import pandas as pd
import pyogrio
import pytest
from shapely.geometry import LineString, Point, box

from zebra_gis.errors import OutputError, OutputExistsError
from zebra_gis.export import collect_run_info, default_style, write_geopackage
from zebra_gis.export.gpkg import STYLES_DIR

CRS = "EPSG:32631"
X0, Y0 = 452_000.0, 5_411_000.0


def _layers():
    crossings = gpd.GeoDataFrame(
        {
            "crossing_id": [1, 2, 3],
            "status": ["verified", "rejected", "candidate"],
            "crossing_bearing_deg": [12.5, 101.0, 179.0],
            "verified": [True, False, True],
            "block_ids": [[3, 4], (5,), np.array([7, 8, 9])],
            "scores": [{"det": 0.9, "cls": np.float32(0.5)}, {"det": float("nan")}, None],
            "when": pd.to_datetime(["2024-05-01T10:00:00Z"] * 3),
        },
        geometry=[Point(X0, Y0), Point(X0 + 10, Y0), Point(X0, Y0 + 10)],
        crs=CRS,
    )
    roads = gpd.GeoDataFrame(
        {"u": [1], "v": [2], "width_m": [7.5], "name": ["Rue de Rivoli"]},
        geometry=[LineString([(X0, Y0), (X0 + 100, Y0)])],
        crs=CRS,
    )
    blocks = gpd.GeoDataFrame({"block_id": [1]}, geometry=[box(X0, Y0, X0 + 50, Y0 + 50)], crs=CRS)
    empty_links = gpd.GeoDataFrame(
        {"crossing_id": pd.Series([], dtype="int64"), "length_m": pd.Series([], dtype=float)},
        geometry=gpd.GeoSeries([], crs=CRS),
    )
    table = pd.DataFrame({"metric": ["precision", "recall"], "value": [0.9, 0.8]})
    return {"crossings": crossings, "roads": roads, "blocks": blocks, "crossing_links": empty_links,
            "metrics": table}


def test_layers_round_trip(tmp_path):
    p = write_geopackage(tmp_path / "out.gpkg", _layers(), run_info=collect_run_info(city="Paris", params={"gsd": 0.1}))
    assert p == tmp_path / "out.gpkg"
    layers = dict(pyogrio.list_layers(p))
    assert layers == {"crossings": "Point", "roads": "LineString", "blocks": "Polygon",
                      "crossing_links": "LineString", "metrics": None, "run_info": None,
                      "layer_styles": None}
    cr = pyogrio.read_dataframe(p, layer="crossings")
    assert cr.crs.to_epsg() == 32631
    assert len(cr) == 3 and cr["verified"].dtype == bool and cr["verified"].tolist() == [True, False, True]
    assert [json.loads(v) for v in cr["block_ids"]] == [[3, 4], [5], [7, 8, 9]]
    assert json.loads(cr["scores"][0]) == {"det": 0.9, "cls": 0.5}
    assert json.loads(cr["scores"][1]) == {"det": None}  # NaN → null (valid JSON)
    assert pd.isna(cr["scores"][2])  # None stays NULL
    assert cr["when"].dt.year.tolist() == [2024] * 3
    assert cr.geometry.x.tolist() == [X0, X0 + 10, X0]
    info = pyogrio.read_info(p, layer="crossing_links")
    assert info["features"] == 0 and info["geometry_type"] == "LineString"
    assert list(info["fields"]) == ["crossing_id", "length_m"]
    m = pyogrio.read_dataframe(p, layer="metrics")
    assert "geometry" not in m.columns and m["value"].tolist() == [0.9, 0.8]
    ri = pyogrio.read_dataframe(p, layer="run_info")
    kv = dict(zip(ri["key"], ri["value"], strict=True))
    assert kv["city"] == "Paris" and json.loads(kv["params"]) == {"gsd": 0.1}
    for k in ["version.zebra_gis", "version.osmnx", "version.geopandas", "version.rasterio",
              "version.shapely", "version.pyproj", "version.onnxruntime", "gdal", "time_utc", "platform"]:
        assert k in kv
    assert kv["time_utc"].endswith("Z") and kv["time_utc"][:2] == "20"


def test_a_long_file_name_is_written(tmp_path):
    """A 250-character name (the limit is 255): its temporary name was 28 characters longer, so the
    write failed after all the work with "sqlite3_open ... check the layer's column types"."""
    out = tmp_path / ("a" * 245 + ".gpkg")
    write_geopackage(out, _layers())
    assert len(pyogrio.read_dataframe(out, layer="crossings")) == 3
    assert [p.name for p in tmp_path.iterdir()] == [out.name]


@pytest.mark.parametrize(("version", "user_version"), [("1.2", 10200), ("1.3", 10300)])
def test_gpkg_version_and_application_id(tmp_path, version, user_version):
    p = write_geopackage(tmp_path / "v.gpkg", _layers(), gpkg_version=version)
    con = sqlite3.connect(p)
    try:
        assert con.execute("PRAGMA application_id").fetchone()[0] == 0x47504B47
        assert con.execute("PRAGMA user_version").fetchone()[0] == user_version
        assert con.execute("PRAGMA integrity_check").fetchone()[0] == "ok"
    finally:
        con.close()
    with pytest.raises(ValueError):
        write_geopackage(tmp_path / "w.gpkg", _layers(), gpkg_version="1.4")


def test_layer_styles_table(tmp_path):
    p = write_geopackage(tmp_path / "s.gpkg", _layers())
    con = sqlite3.connect(p)
    try:
        cols = [r[1] for r in con.execute("PRAGMA table_info(layer_styles)")]
        assert cols == ["id", "f_table_catalog", "f_table_schema", "f_table_name", "f_geometry_column",
                        "styleName", "styleQML", "styleSLD", "useAsDefault", "description", "owner",
                        "ui", "update_time"]
        rows = con.execute(
            "SELECT f_table_name, f_geometry_column, styleName, useAsDefault, styleQML FROM layer_styles"
        ).fetchall()
        contents = dict(con.execute("SELECT table_name, data_type FROM gpkg_contents").fetchall())
        ogr_count = con.execute(
            "SELECT feature_count FROM gpkg_ogr_contents WHERE table_name='layer_styles'"
        ).fetchone()
    finally:
        con.close()
    styled = {r[0]: r for r in rows}
    # metrics has no packaged style → no row; every other layer has one
    assert set(styled) == {"crossings", "roads", "blocks", "crossing_links"}
    assert all(r[1] == "geom" and r[3] == 1 and r[2] == r[0] for r in rows)
    assert contents["layer_styles"] == "attributes" and contents["crossings"] == "features"
    assert ogr_count == (4,)
    # OGR (what QGIS uses) reads the table
    ls = pyogrio.read_dataframe(p, layer="layer_styles")
    assert len(ls) == 4 and ls["useAsDefault"].all()
    # the crossings style rotates its arrow by the bearing field, turned to the map's screen angle
    root = ET.fromstring(styled["crossings"][4].split("\n", 1)[1])
    assert root.tag == "qgis" and root.get("version").startswith("3.22")
    angle = [o for o in root.iter("Option") if o.get("name") == "angle" and o.get("type") == "Map"]
    expr = [c.get("value") for c in angle[0] if c.get("name") == "expression"] if angle else []
    assert expr and '"crossing_bearing_deg"' in expr[0] and "@map_crs" in expr[0]
    assert [c.get("value") for c in angle[0] if c.get("name") == "type"] == ["3"]  # an expression


def test_custom_styles_and_no_styles(tmp_path):
    qml = default_style("blocks")
    p = write_geopackage(tmp_path / "c.gpkg", _layers(),
                         styles={"metrics": qml, "roads": None}, default_styles=True)
    con = sqlite3.connect(p)
    names = {r[0]: r[1] for r in con.execute("SELECT f_table_name, f_geometry_column FROM layer_styles")}
    con.close()
    assert "roads" not in names and names["metrics"] == ""  # attribute table: no geometry column
    p2 = write_geopackage(tmp_path / "n.gpkg", _layers(), default_styles=False)
    assert "layer_styles" not in dict(pyogrio.list_layers(p2))
    with pytest.raises(ValueError, match="QML"):
        write_geopackage(tmp_path / "x.gpkg", _layers(), styles={"roads": "no/such/file.qml"})


def test_packaged_qml_files_are_valid():
    files = sorted(STYLES_DIR.glob("*.qml"))
    names = {f.stem for f in files}
    assert {"roads", "intersections", "blocks", "osm_crossings", "crossings", "crossing_footprints",
            "crossing_links", "chips", "negatives", "labels", "crossings_truth"} <= names
    for f in files:
        text = f.read_text(encoding="utf-8")
        root = ET.fromstring(text.split("\n", 1)[1])
        assert root.tag == "qgis" and root.get("version").startswith("3.22")
        r = root.find("renderer-v2")
        assert r is not None and r.find("symbols/symbol/layer") is not None, f.name
        assert root.findtext("layerGeometryType") in {"0", "1", "2"}
    roads = ET.fromstring(default_style("roads").split("\n", 1)[1])
    exprs = [o.get("value") for o in roads.iter("Option") if o.get("name") == "expression"]
    assert any("width_m" in e for e in exprs)
    assert default_style("no_such_layer") is None


def test_exists_and_overwrite(tmp_path):
    p = tmp_path / "e.gpkg"
    write_geopackage(p, _layers())
    with pytest.raises(OutputExistsError, match="overwrite") as ei:
        write_geopackage(p, _layers())
    assert isinstance(ei.value, FileExistsError)
    layers = _layers()
    layers["roads"] = layers["roads"].iloc[:0]
    write_geopackage(p, {"roads": layers["roads"]}, overwrite=True)
    assert dict(pyogrio.list_layers(p)).keys() == {"roads", "layer_styles"}


def test_atomic_on_failure(tmp_path):
    p = tmp_path / "keep.gpkg"
    write_geopackage(p, {"roads": _layers()["roads"]})
    before = p.read_bytes()
    bad = _layers()
    # a layer after the first ones fails to write (complex numbers are not a GeoPackage type)
    bad["zz_bad"] = pd.DataFrame({"c": np.array([1 + 2j, 3 - 1j])})
    with pytest.raises(OutputError, match="zz_bad"):
        write_geopackage(p, bad, overwrite=True, run_info={"a": 1})
    assert p.read_bytes() == before
    assert sorted(os.listdir(tmp_path)) == ["keep.gpkg"]
    # and when there was no file before, none is left
    with pytest.raises(OutputError):
        write_geopackage(tmp_path / "new.gpkg", bad)
    assert sorted(os.listdir(tmp_path)) == ["keep.gpkg"]


def test_update_adds_a_layer_and_keeps_the_others(tmp_path):
    """``update=True`` (a QGIS output naming a layer of an existing GeoPackage): the layer is added
    or replaced with its style, every other layer, its style and the earlier run_info stay; a
    file that is not a GeoPackage is refused; a failure leaves the file as it was."""
    p = tmp_path / "shared.gpkg"
    lay = _layers()
    write_geopackage(p, {"crossings": lay["crossings"], "roads": lay["roads"], "blocks": lay["blocks"]},
                     run_info={"tool": "roads"})
    verified = lay["crossings"].iloc[:2].assign(loc_valid=[True, False])
    write_geopackage(p, {"verified": verified}, run_info={"tool": "verify"}, update=True,
                     styles={"verified": default_style("crossings")})
    names = sorted(str(n) for n in pyogrio.list_layers(p)[:, 0])
    assert names == ["blocks", "crossings", "layer_styles", "roads", "run_info", "verified"]
    assert len(pyogrio.read_dataframe(p, layer="crossings")) == 3
    assert pyogrio.read_dataframe(p, layer="verified")["loc_valid"].tolist() == [True, False]
    info = dict(pyogrio.read_dataframe(p, layer="run_info")[["key", "value"]].to_numpy())
    assert info["tool"] == "roads" and info["verified:tool"] == "verify"
    with sqlite3.connect(p) as con:
        styled = sorted(r[0] for r in con.execute("SELECT f_table_name FROM layer_styles"))
        count = con.execute("SELECT feature_count FROM gpkg_ogr_contents WHERE table_name='layer_styles'").fetchone()
    assert styled == ["blocks", "crossings", "roads", "verified"] and count == (4,)
    # the same layer again: replaced (one row, one style), the others untouched
    write_geopackage(p, {"verified": verified.iloc[:1]}, run_info={"tool": "verify 2"}, update=True,
                     styles={"verified": default_style("crossings")})
    assert len(pyogrio.read_dataframe(p, layer="verified")) == 1 and len(pyogrio.read_dataframe(p, layer="roads")) == 1
    info = dict(pyogrio.read_dataframe(p, layer="run_info")[["key", "value"]].to_numpy())
    assert info["verified:tool"] == "verify 2" and info["tool"] == "roads"
    with sqlite3.connect(p) as con:
        assert con.execute("SELECT COUNT(*) FROM layer_styles WHERE f_table_name='verified'").fetchone() == (1,)
    # a failing update leaves the file byte for byte
    before = p.read_bytes()
    with pytest.raises(OutputError, match="zz_bad"):
        write_geopackage(p, {"zz_bad": pd.DataFrame({"c": np.array([1 + 2j])})}, update=True)
    assert p.read_bytes() == before and sorted(os.listdir(tmp_path)) == ["shared.gpkg"]
    # not a GeoPackage (an OSM file under a .gpkg name, say): refused, unchanged
    osm = tmp_path / "city.gpkg"
    osm.write_text("<osm/>")
    with pytest.raises(OutputError, match="is not a GeoPackage: layers cannot be added"):
        write_geopackage(osm, {"verified": verified}, update=True)
    assert osm.read_text() == "<osm/>"
    # a missing file is created
    write_geopackage(tmp_path / "new.gpkg", {"verified": verified}, update=True)
    assert len(pyogrio.read_dataframe(tmp_path / "new.gpkg", layer="verified")) == 2


def test_update_keeps_what_another_program_committed_to_the_wal(tmp_path):
    """QGIS opens GeoPackages in WAL mode: an edit committed there but not yet written back into
    the file is kept, and the file stays readable (a copy of the main file alone lost the edit
    and left a -wal that made the file "malformed")."""
    p = tmp_path / "open.gpkg"
    lay = _layers()
    write_geopackage(p, {"crossings": lay["crossings"], "metrics": lay["metrics"]})
    other = sqlite3.connect(p)  # another program, left open
    other.execute("PRAGMA journal_mode=WAL")
    other.execute("PRAGMA wal_autocheckpoint=0")
    with other:
        other.execute("UPDATE metrics SET value = 0.5 WHERE metric = 'precision'")
    assert (tmp_path / "open.gpkg-wal").stat().st_size > 0
    write_geopackage(p, {"verified": lay["crossings"].iloc[:1]}, update=True)
    other.close()
    with sqlite3.connect(p) as con:
        assert con.execute("PRAGMA integrity_check").fetchone() == ("ok",)
    assert pyogrio.read_dataframe(p, layer="metrics")["value"].tolist() == [0.5, 0.8]
    assert len(pyogrio.read_dataframe(p, layer="verified")) == 1


def test_an_output_path_that_is_a_folder_is_refused_before_writing(tmp_path):
    """An output path that is a directory (the final move onto it would fail): a one-line OutputError
    before anything is written, the directory untouched, no temp file left."""
    p = tmp_path / "x.gpkg"
    p.mkdir()
    (p / "keep.txt").write_text("1")
    with pytest.raises(OutputError, match=r"x\.gpkg' is a folder; give a file name"):
        write_geopackage(p, {"roads": _layers()["roads"]}, overwrite=True, run_info={"a": 1})
    assert sorted(os.listdir(tmp_path)) == ["x.gpkg"] and (p / "keep.txt").read_text() == "1"


def test_bad_arguments(tmp_path):
    with pytest.raises(ValueError, match="reserved"):
        write_geopackage(tmp_path / "r.gpkg", {"run_info": pd.DataFrame({"a": [1]})})
    with pytest.raises(ValueError, match="at least one"):
        write_geopackage(tmp_path / "r.gpkg", {})
    with pytest.raises(OutputError, match="does not exist"):
        write_geopackage(tmp_path / "no" / "dir.gpkg", _layers())
    assert os.listdir(tmp_path) == []


def test_geometry_type_hints_for_empty_layers(tmp_path):
    e = gpd.GeoDataFrame({"a": pd.Series([], dtype="int64")}, geometry=gpd.GeoSeries([], crs=CRS))
    p = write_geopackage(tmp_path / "h.gpkg", {"intersections": e, "my_points": e, "whatever": e,
                                                "custom": e}, geometry_types={"custom": "Polygon"}, default_styles=False)
    assert dict(pyogrio.list_layers(p)) == {"intersections": "Point", "my_points": "Point",
                                            "whatever": "Unknown", "custom": "Polygon"}


def test_a_symlinked_output_stays_a_link(tmp_path):
    # --out link.gpkg --overwrite: the file the link points to is replaced, the link kept
    target = tmp_path / "data" / "real.gpkg"
    target.parent.mkdir()
    layers = _layers()
    write_geopackage(target, {"roads": layers["roads"]})
    link = tmp_path / "link.gpkg"
    link.symlink_to(target)
    write_geopackage(link, {"blocks": layers["blocks"]}, overwrite=True)
    assert link.is_symlink() and link.resolve() == target
    assert [n for n, _ in pyogrio.list_layers(target)][0] == "blocks"
    assert sorted(p.name for p in target.parent.iterdir()) == ["real.gpkg"]  # no temporary left


# --- cases found by mutation testing, second round (thirty-third session)


def test_a_set_column_is_written_as_sorted_json(tmp_path):
    """A column of sets (block ids, tags seen) is written as a JSON array in sorted order, so that two
    runs write the same text whatever order the set iterates in."""
    layer = gpd.GeoDataFrame({"ids": [{9, 3, 5}, frozenset({"b", "a", "c"})]},
                             geometry=[Point(X0, Y0), Point(X0 + 1, Y0)], crs=CRS)
    p = write_geopackage(tmp_path / "s.gpkg", {"things": layer})
    back = pyogrio.read_dataframe(p, layer="things")
    assert [json.loads(v) for v in back["ids"]] == [[3, 5, 9], ["a", "b", "c"]]


def test_a_semicolon_in_a_geopackage_name_is_named_before_the_work(tmp_path):
    """GDAL's vector drivers cut a file name at ';' ('run;1.gpkg' was written as 'run', then the
    move failed with "No such file or directory" and left '.run' behind; a file of that name was
    unreadable, "run: No such file"): refused up front, output and input; a ';' in a folder works."""
    import geopandas as gpd
    from shapely.geometry import Point

    from zebra_gis.errors import OptionError, OutputError
    from zebra_gis.export.atomic import check_output_path
    from zebra_gis.export.gpkg import read_gpkg_layer, write_geopackage

    g = gpd.GeoDataFrame({"a": [1]}, geometry=[Point(2.35, 48.86)], crs=4326)
    with pytest.raises(OutputError, match=r"cuts file names at ';'.*rename the file without ';'"):
        check_output_path(tmp_path / "run;1.gpkg", option="--out")
    with pytest.raises(OutputError, match="cuts file names at ';'"):
        write_geopackage(tmp_path / "run;1.gpkg", {"pts": g})
    assert sorted(p.name for p in tmp_path.iterdir()) == []  # nothing written, no '.run' left
    folder = tmp_path / "a;b"
    folder.mkdir()
    write_geopackage(folder / "run.gpkg", {"pts": g})
    assert len(read_gpkg_layer(folder / "run.gpkg", "pts")) == 1
    (folder / "run.gpkg").rename(tmp_path / "x;1.gpkg")  # made by another program
    with pytest.raises(OptionError, match=r"cannot read .*x;1\.gpkg.*rename the file without ';'"):
        read_gpkg_layer(tmp_path / "x;1.gpkg", "pts")


def test_a_layer_without_a_crs_on_the_earth_is_a_crs_error(tmp_path):
    """A detect output whose crossings layer has srs_id -1 (GeoPackage's "Undefined Cartesian SRS",
    set by hand) or a truth layer written without a CRS gave raw tracebacks: export-osm pyproj's
    'ProjError: Error creating Transformer from CRS', evaluate --truth geopandas' 'ValueError: Cannot
    transform naive geometries'. read_gpkg_layer now says which layer lacks what."""
    import sqlite3

    import geopandas as gpd
    from shapely.geometry import Point

    from zebra_gis.errors import CRSError
    from zebra_gis.export.gpkg import read_gpkg_layer, write_geopackage
    from zebra_gis.export.osm import write_osm_review

    layer = gpd.GeoDataFrame({"verified": [True], "osm_status": ["new"], "crossing_bearing_deg": [0.5]},
                             geometry=[Point(2.3503, 48.86003)], crs=4326)
    g = write_geopackage(tmp_path / "det.gpkg", {"crossings": layer}, run_info={"imagery": "/x/a.tif"})
    assert read_gpkg_layer(g, "crossings").crs.to_epsg() == 4326
    with sqlite3.connect(g) as con:  # (no trigger on this table)
        con.execute("UPDATE gpkg_geometry_columns SET srs_id = -1 WHERE table_name = 'crossings'")
    with pytest.raises(CRSError, match=r"layer 'crossings' of det.gpkg has no CRS on the Earth \(Undefined "
                                       r"Cartesian SRS\), so its features cannot be placed; set its CRS"):
        read_gpkg_layer(g, "crossings")
    osm = tmp_path / "t.osm"
    osm.write_text('<?xml version="1.0"?>\n<osm version="0.6"/>\n')
    with pytest.raises(CRSError, match="layer 'crossings' of det.gpkg has no CRS on the Earth"):
        write_osm_review(g, tmp_path / "r.osm", osm=osm)
    bare = tmp_path / "bare.gpkg"
    gpd.GeoDataFrame({"a": [1]}, geometry=[Point(0, 0)]).to_file(bare, layer="crossings")
    with pytest.raises(CRSError, match=r"layer 'crossings' of bare.gpkg has no CRS, so"):
        read_gpkg_layer(bare, "crossings")
    # attribute tables have no CRS to have
    assert read_gpkg_layer(g, "run_info").shape[0] == 1


def test_a_long_layer_name_is_written_and_only_packaged_styles_are_read(tmp_path):
    """write_geopackage of a layer named with 300 characters failed with a raw 'OSError: [Errno 36]
    File name too long' (its default style was looked up as <name>.qml). Only the packaged styles
    are read, by their names."""
    import geopandas as gpd
    import pyogrio
    from shapely.geometry import Point

    from zebra_gis.export.gpkg import default_style, write_geopackage

    name = "x" * 300
    p = write_geopackage(tmp_path / "o.gpkg", {name: gpd.GeoDataFrame({"a": [1]}, geometry=[Point(0, 0)], crs=32631)})
    assert [str(n) for n, _ in pyogrio.list_layers(p)] == [name]
    assert default_style("../styles/crossings") is None and default_style(name) is None
    assert default_style("crossings").lstrip().startswith("<")
