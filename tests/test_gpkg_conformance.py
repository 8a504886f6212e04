"""The GeoPackages write_geopackage writes, checked against the OGC GeoPackage standard the way
other tools (GDAL / ogrinfo, QGIS, a plain SQLite reader) read them: sqlite3 and pyogrio."""

from __future__ import annotations

import os
import sqlite3
import struct

import geopandas as gpd
import numpy as np
import pandas as pd
import pyogrio
import pytest
from shapely.geometry import LineString, MultiPolygon, Point, Polygon, box

from zebra_gis.errors import OptionError
from zebra_gis.export import write_geopackage

CRS = "EPSG:32631"
X0, Y0 = 452_000.0, 5_411_000.0
_WKB_TYPES = {1: "POINT", 2: "LINESTRING", 3: "POLYGON", 4: "MULTIPOINT", 5: "MULTILINESTRING",
              6: "MULTIPOLYGON", 7: "GEOMETRYCOLLECTION"}


def _blob_types(con: sqlite3.Connection, table: str) -> list[str]:
    """The WKB geometry type of each feature's GeoPackage geometry blob (header, envelope, WKB)."""
    out = []
    for (blob,) in con.execute(f'SELECT geom FROM "{table}" WHERE geom IS NOT NULL'):
        env = (blob[3] >> 1) & 7
        off = 8 + {0: 0, 1: 32, 2: 48, 3: 48, 4: 64}[env]
        out.append(_WKB_TYPES[struct.unpack("<I" if blob[off] == 1 else ">I", blob[off + 1:off + 5])[0]])
    return out


def _count(con: sqlite3.Connection, table: str) -> tuple[int, int]:
    """(rows of ``table``, the count ``gpkg_ogr_contents`` states, which GDAL reports)."""
    return (con.execute(f'SELECT COUNT(*) FROM "{table}"').fetchone()[0],
            con.execute("SELECT feature_count FROM gpkg_ogr_contents WHERE table_name = ?", (table,)).fetchone()[0])


def test_feature_layers_state_their_extent_type_srs_count_and_index(tmp_path):
    pts = gpd.GeoDataFrame({"crossing_id": [1, 2, 3]}, geometry=[Point(X0, Y0), Point(X0 + 10, Y0 + 5),
                                                                  Point(X0 - 4, Y0 + 30)], crs=CRS)
    blocks = gpd.GeoDataFrame({"block_id": [1, 2]}, geometry=[
        box(X0, Y0, X0 + 50, Y0 + 50),
        MultiPolygon([box(X0 + 60, Y0, X0 + 70, Y0 + 10), box(X0 + 80, Y0, X0 + 90, Y0 + 20)])], crs=CRS)
    p = write_geopackage(tmp_path / "c.gpkg", {"crossings": pts, "blocks": blocks})
    con = sqlite3.connect(p)
    assert con.execute("PRAGMA application_id").fetchone()[0] == 0x47504B47  # "GPKG"
    assert con.execute("PRAGMA user_version").fetchone()[0] == 10200
    declared = dict(con.execute("SELECT table_name, geometry_type_name FROM gpkg_geometry_columns"))
    assert declared == {"crossings": "POINT", "blocks": "MULTIPOLYGON"}  # a mix is promoted, and declared so
    assert _blob_types(con, "blocks") == ["MULTIPOLYGON"] * 2
    for name, gdf in (("crossings", pts), ("blocks", blocks)):
        ext = con.execute("SELECT min_x, min_y, max_x, max_y, srs_id FROM gpkg_contents WHERE table_name = ?",
                          (name,)).fetchone()
        assert ext[:4] == pytest.approx(tuple(gdf.total_bounds), abs=1e-6) and ext[4] == 32631
        assert con.execute("SELECT srs_id FROM gpkg_geometry_columns WHERE table_name = ?", (name,)).fetchone()[0] == 32631
        assert _count(con, name) == (len(gdf), len(gdf))
        rtree = con.execute(f'SELECT COUNT(*), MIN(minx), MAX(maxx) FROM "rtree_{name}_geom"').fetchone()
        assert rtree[0] == len(gdf)  # every feature in the spatial index, float32 bounds around it
        assert rtree[1] <= gdf.total_bounds[0] and rtree[2] >= gdf.total_bounds[2]
    assert con.execute("SELECT organization, organization_coordsys_id FROM gpkg_spatial_ref_sys WHERE srs_id = 32631"
                       ).fetchone() == ("EPSG", 32631)


def test_a_declared_geometry_type_must_fit_the_geometries(tmp_path):
    # GDAL wrote a layer declared Polygon holding a MultiPolygon anyway, every feature promoted to
    # MultiPolygon under a POLYGON entry (GeoPackage requirement 32; validate_gpkg.py: "found geometry
    # types {'MULTIPOLYGON'} whereas POLYGON was expected"); and a Point under POLYGON
    blocks = gpd.GeoDataFrame({"block_id": [1, 2]}, geometry=[
        box(0, 0, 1, 1), MultiPolygon([box(2, 2, 3, 3), box(4, 4, 5, 5)])], crs=CRS)
    pts = gpd.GeoDataFrame({"a": [1]}, geometry=[Point(1, 1)], crs=CRS)
    for layer, gdf, kind in (("blocks", blocks, "MultiPolygon"), ("pts", pts, "Point")):
        with pytest.raises(OptionError, match=rf"layer '{layer}' is declared Polygon \(geometry_types\) but holds "
                                              rf"{kind} geometries; declare their type"):
            write_geopackage(tmp_path / "t.gpkg", {layer: gdf}, geometry_types={layer: "Polygon"})
        assert os.listdir(tmp_path) == []  # nothing written, no temporary file left
    # a Multi type takes the single parts too (promoted), a generic one any mix
    lines = gpd.GeoDataFrame({"a": [1, 2]}, geometry=[Point(0, 0), LineString([(0, 0), (1, 1)])], crs=CRS)
    p = write_geopackage(tmp_path / "t.gpkg", {"blocks": blocks, "osm_crossings": lines},
                         geometry_types={"blocks": "MultiPolygon", "osm_crossings": "Unknown"})
    con = sqlite3.connect(p)
    assert dict(con.execute("SELECT table_name, geometry_type_name FROM gpkg_geometry_columns")) == {
        "blocks": "MULTIPOLYGON", "osm_crossings": "GEOMETRY"}
    assert _blob_types(con, "blocks") == ["MULTIPOLYGON"] * 2
    assert _blob_types(con, "osm_crossings") == ["POINT", "LINESTRING"]


def test_flags_with_missing_values_stay_boolean(tmp_path):
    # two runs' crossings put together, one without the flag: True / False / NaN in an object
    # column, which GDAL wrote as TEXT 'True' / 'False' (and astype(bool) of 'False' is True)
    a = gpd.GeoDataFrame({"crossing_id": [1, 2], "band_measured": [True, False]},
                         geometry=[Point(X0, Y0), Point(X0 + 1, Y0)], crs=CRS)
    b = gpd.GeoDataFrame({"crossing_id": [3]}, geometry=[Point(X0 + 2, Y0)], crs=CRS)
    both = pd.concat([a, b], ignore_index=True)
    assert both["band_measured"].dtype == object
    both["verified"] = pd.Series([np.True_, None, np.False_], dtype=object)
    p = write_geopackage(tmp_path / "f.gpkg", {"crossings": both})
    con = sqlite3.connect(p)
    types = dict(con.execute("SELECT name, type FROM pragma_table_info('crossings')").fetchall())
    assert types["band_measured"] == "BOOLEAN" and types["verified"] == "BOOLEAN"
    assert con.execute("SELECT band_measured, verified FROM crossings ORDER BY fid").fetchall() == [
        (1, 1), (0, None), (None, 0)]
    info = pyogrio.read_info(p, layer="crossings")
    assert dict(zip(info["fields"], info["dtypes"], strict=True))["band_measured"] == "bool"
    # text that only looks like a flag stays text
    t = gpd.GeoDataFrame({"s": ["True", None]}, geometry=[Point(X0, Y0), Point(X0, Y0)], crs=CRS)
    write_geopackage(tmp_path / "s.gpkg", {"x_points": t}, default_styles=False)
    con = sqlite3.connect(tmp_path / "s.gpkg")
    assert con.execute("SELECT type FROM pragma_table_info('x_points') WHERE name = 's'").fetchone() == ("TEXT",)


def test_layer_styles_count_stays_right_for_other_writers(tmp_path):
    # GDAL reports gpkg_ogr_contents' count; the layer_styles table had a row there but not GDAL's
    # triggers, so a style added by sqlite3 (a script, another program) left ogrinfo's count one short
    pts = gpd.GeoDataFrame({"a": [1]}, geometry=[Point(X0, Y0)], crs=CRS)
    roads = gpd.GeoDataFrame({"a": [1]}, geometry=[LineString([(X0, Y0), (X0 + 9, Y0)])], crs=CRS)
    p = write_geopackage(tmp_path / "s.gpkg", {"crossings": pts, "roads": roads})
    con = sqlite3.connect(p)
    assert _count(con, "layer_styles") == (2, 2)
    with con:
        con.execute("INSERT INTO layer_styles (f_table_name, styleName, useAsDefault) VALUES ('roads', 'mine', 0)")
    assert _count(con, "layer_styles") == (3, 3)
    with con:
        con.execute("DELETE FROM layer_styles WHERE styleName = 'crossings'")
    assert _count(con, "layer_styles") == (2, 2)
    con.close()
    assert pyogrio.read_info(p, layer="layer_styles")["features"] == 2
    # a file without the triggers (an earlier version's) gains them when layers are added to it
    con = sqlite3.connect(p)
    with con:
        con.execute('DROP TRIGGER "trigger_insert_feature_count_layer_styles"')
        con.execute('DROP TRIGGER "trigger_delete_feature_count_layer_styles"')
    con.close()
    write_geopackage(p, {"blocks": gpd.GeoDataFrame({"a": [1]}, geometry=[Polygon([(X0, Y0), (X0 + 1, Y0),
                                                                                     (X0, Y0 + 1)])], crs=CRS)},
                     update=True)
    con = sqlite3.connect(p)
    assert _count(con, "layer_styles") == (3, 3)  # roads' two, blocks'
    with con:
        con.execute("INSERT INTO layer_styles (f_table_name, styleName, useAsDefault) VALUES ('roads', 'x', 0)")
    assert _count(con, "layer_styles") == (4, 4)


def test_the_docs_sqlite3_snippet_edits_a_layer(tmp_path):
    # docs/pipeline.md, "Using the GeoPackage in other tools": plain sqlite3 cannot UPDATE a feature
    # table (its R-tree triggers call ST_IsEmpty...) until the snippet defines those functions
    import re
    from pathlib import Path

    doc = (Path(__file__).resolve().parent.parent / "docs" / "pipeline.md").read_text(encoding="utf-8")
    part = doc[doc.index("## Using the GeoPackage in other tools"):]
    code = re.findall(r"```python\n(.*?)```", part[:part.index("\n## ", 10)], flags=re.S)
    assert len(code) == 1
    code = re.sub(r"(?m)^  ", "", code[0])  # (indented under its list item)
    pts = gpd.GeoDataFrame({"crossing_id": [1, 2], "verified": [True, True]},
                           geometry=[Point(X0, Y0), Point(X0 + 5, Y0 + 2)], crs=CRS)
    p = write_geopackage(tmp_path / "crossings.gpkg", {"crossings": pts})
    plain = sqlite3.connect(p)
    with pytest.raises(sqlite3.OperationalError, match="no such function: ST_"):
        plain.execute("UPDATE crossings SET verified = 0 WHERE crossing_id = 2")
    plain.close()
    ns: dict = {}
    exec(compile(code.replace('"crossings.gpkg"', repr(str(p))), "pipeline.md", "exec"), ns)
    con = ns["con"]
    with con:
        assert con.execute("UPDATE crossings SET verified = 0 WHERE crossing_id = 2").rowcount == 1
        con.execute("UPDATE crossings SET geom = (SELECT geom FROM crossings WHERE crossing_id = 1) "
                    "WHERE crossing_id = 2")  # a moved point: its R-tree box follows
    box2 = con.execute("SELECT minx, maxx, miny, maxy FROM rtree_crossings_geom WHERE id = 2").fetchone()
    con.close()
    assert box2 == pytest.approx((X0, X0, Y0, Y0), abs=0.5)  # (float32 boxes)
    back = pyogrio.read_dataframe(p, layer="crossings")
    assert back["verified"].tolist() == [True, False] and back.geometry.x.tolist() == [X0, X0]


def test_a_declared_z_type_fits_its_3d_geometries(tmp_path):
    # 'Point Z' / 'MultiPolygon Z' (pyogrio's names of the 3D types) hold what shapely calls Point and
    # MultiPolygon: the check refused them (OptionError 'declared Point Z ... but holds Point'); the
    # old code wrote them, as GDAL does
    pts = gpd.GeoDataFrame({"a": [1, 2]}, geometry=[Point(X0, Y0, 35.0), Point(X0 + 1, Y0, 36.5)], crs=CRS)
    blocks = gpd.GeoDataFrame({"block_id": [1]}, geometry=[Polygon([(0, 0, 1), (1, 0, 1), (1, 1, 2)])], crs=CRS)
    p = write_geopackage(tmp_path / "z.gpkg", {"pts": pts, "blocks": blocks}, default_styles=False,
                         geometry_types={"pts": "Point Z", "blocks": "MultiPolygon Z"})
    con = sqlite3.connect(p)
    assert dict(con.execute("SELECT table_name, geometry_type_name FROM gpkg_geometry_columns")) == {
        "pts": "POINT", "blocks": "MULTIPOLYGON"}
    assert dict(con.execute("SELECT table_name, z FROM gpkg_geometry_columns")) == {"pts": 1, "blocks": 1}
    con.close()
    back = pyogrio.read_dataframe(p, layer="pts")
    assert back.geometry.has_z.all() and list(back.geometry.z) == [35.0, 36.5]
    with pytest.raises(OptionError, match=r"declared LineString Z \(geometry_types\) but holds Point"):
        write_geopackage(tmp_path / "bad.gpkg", {"pts": pts}, geometry_types={"pts": "LineString Z"})
