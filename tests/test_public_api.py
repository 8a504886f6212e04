"""The library's public surface as a downstream package sees it (typing marker, exports, checks)."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import pytest

import zebra_gis
from zebra_gis.errors import __all__ as ERRORS_ALL


def test_the_package_ships_a_typing_marker():
    assert (Path(zebra_gis.__file__).parent / "py.typed").is_file()


def test_every_error_class_is_exported_from_the_top():
    import inspect

    import zebra_gis.errors as errors

    classes = [n for n in ERRORS_ALL if inspect.isclass(getattr(errors, n))]
    ns: dict = {}
    exec("from zebra_gis import *", ns)
    assert [n for n in classes if n not in ns] == []
    assert set(zebra_gis._LAZY) <= set(dir(zebra_gis))


@pytest.mark.parametrize("threads", [-3, 0, 1.5, float("nan"), None, True])
def test_model_threads_are_checked(threads):
    from zebra_gis.detect import Detector

    with pytest.raises(zebra_gis.OptionError, match="threads"):
        Detector.from_package(threads=threads)


def test_result_objects_compare_and_hash_by_identity():
    # a field-wise == on GeoDataFrames raises ("truth value ... ambiguous"), and frozen dataclasses
    # with such fields are unhashable: both compare and hash by identity instead
    import geopandas as gpd
    from pyproj import CRS

    from zebra_gis.pipeline import DetectionResult
    from zebra_gis.roads import RoadModel

    crs = CRS.from_epsg(32631)
    empty = gpd.GeoDataFrame({"a": [1]}, geometry=gpd.points_from_xy([0], [0]), crs=crs)
    for obj in (RoadModel(graph=None, roads=empty, intersections=empty, blocks=empty, osm_crossings=empty,
                          crs=crs),
                DetectionResult(layers={"crossings": empty}, crs=crs)):
        twin = dataclasses.replace(obj)
        assert obj == obj and obj != twin and len({obj, obj, twin}) == 2


def _street():
    """A 10 m wide street between two blocks (UTM 31N) and one crossing on it, walking north."""
    import geopandas as gpd
    from shapely.geometry import LineString, Point, box

    crs, x0, y0 = "EPSG:32631", 450_000.0, 5_411_000.0
    roads = gpd.GeoDataFrame({"edge_id": [0], "width_m": [10.0], "bearing_deg": [90.0]},
                             geometry=[LineString([(x0 - 200, y0), (x0 + 200, y0)])], crs=crs)
    blocks = gpd.GeoDataFrame({"block_id": [1, 2]}, geometry=[box(x0 - 200, y0 + 5, x0 + 200, y0 + 100),
                                                              box(x0 - 200, y0 - 100, x0 + 200, y0 - 5)], crs=crs)
    crossings = gpd.GeoDataFrame({"crossing_bearing_deg": [0.0]}, geometry=[Point(x0, y0 + 0.7)], crs=crs)
    return roads, blocks, crossings


def test_layers_of_the_wrong_geometry_type_are_named():
    from zebra_gis.blocks import blocks_from_roads
    from zebra_gis.verify import verify_location

    roads, blocks, crossings = _street()
    assert bool(verify_location(crossings, blocks=blocks, roads=roads).iloc[0].loc_valid)
    # points as roads gave 0 blocks silently; polygons as roads 40 blocks of their outlines; points
    # as blocks no crossing valid; polygons as roads a GEOSException from shapely
    cases = [(lambda: blocks_from_roads(roads.set_geometry(roads.centroid)), "the roads must be LineString, "
              "MultiLineString or LinearRing geometries, found Point"),
             (lambda: blocks_from_roads(roads.set_geometry(roads.buffer(3))), "found Polygon"),
             (lambda: verify_location(crossings, blocks=blocks.set_geometry(blocks.centroid), roads=roads),
              "the blocks must be Polygon or MultiPolygon geometries, found Point"),
             (lambda: verify_location(crossings, blocks=blocks, roads=roads.set_geometry(roads.buffer(3))),
              "the roads must be LineString, MultiLineString or LinearRing geometries, found Polygon")]
    for call, said in cases:
        with pytest.raises(zebra_gis.InputTypeError, match=said):
            call()
    # multi-part geometries of the right kind, empty and missing ones are fine
    multi = roads.copy()
    multi["geometry"] = multi.geometry.apply(lambda g: __import__("shapely").MultiLineString([g]))
    assert bool(verify_location(crossings, blocks=blocks, roads=multi).iloc[0].loc_valid)


def test_columns_that_do_not_hold_numbers_are_named():
    import geopandas as gpd
    from shapely.geometry import Point

    from zebra_gis.conflate import conflate_with_osm
    from zebra_gis.verify import verify_location

    roads, blocks, crossings = _street()
    with pytest.raises(zebra_gis.OptionError, match="the crossings: column 'crossing_bearing_deg' must hold "
                                                     "numbers .*it holds 'x'"):
        verify_location(crossings.assign(crossing_bearing_deg="x"), blocks=blocks, roads=roads)
    # missing values are NaN, not an error: the crossing is still checked (its road's square)
    res = verify_location(crossings.assign(crossing_bearing_deg=[None]), blocks=blocks, roads=roads)
    assert bool(res.iloc[0].loc_valid)
    osm = gpd.GeoDataFrame({"osm_id": [101]}, geometry=[Point(crossings.geometry.iloc[0].x + 1,
                                                              crossings.geometry.iloc[0].y)], crs=crossings.crs)
    det, _ = conflate_with_osm(crossings, osm)
    assert (det.iloc[0].osm_status, det.iloc[0].osm_match_id) == ("mapped", 101)
    with pytest.raises(zebra_gis.OptionError, match="the OSM crossings: column 'osm_id' must hold integers.*'n1'"):
        conflate_with_osm(crossings, osm.assign(osm_id="n1"))
    with pytest.raises(zebra_gis.OptionError, match="the detections: column 'crossing_bearing_deg'"):
        conflate_with_osm(crossings.assign(crossing_bearing_deg="north"), osm)


def test_bad_progress_and_road_classes_are_named():
    from zebra_gis.blocks import blocks_from_roads
    from zebra_gis.verify import verify_location

    roads, blocks, crossings = _street()
    roads["highway"] = "residential"
    with pytest.raises(zebra_gis.InputTypeError, match="progress must be a callable .*got int"):
        verify_location(crossings, blocks=blocks, roads=roads, progress=5)
    with pytest.raises(zebra_gis.OptionError, match="main_road_classes must be a collection .*got NoneType"):
        blocks_from_roads(roads, main_road_classes=None)


def test_options_are_checked_before_the_imagery_is_opened(tmp_path):
    from zebra_gis.pipeline import detect_crossings

    # a wrong option is named even when the imagery is missing too (it said "not found" first)
    with pytest.raises(zebra_gis.OptionError, match="mode must be 'intersections' or 'corridors'"):
        detect_crossings(osm=tmp_path / "x.osm", imagery=tmp_path / "missing.tif", mode="everywhere")
    with pytest.raises(zebra_gis.InputFileNotFoundError):
        detect_crossings(osm=tmp_path / "x.osm", imagery=tmp_path / "missing.tif")


def test_type_checkers_see_every_lazily_imported_name_from_its_module():
    """The TYPE_CHECKING imports of __init__.py (what mypy and IDEs see) and the run-time table of
    lazy names must agree, name and module."""
    import ast
    import importlib

    tree = ast.parse(Path(zebra_gis.__file__).read_text())
    seen = {}
    for node in ast.walk(tree):
        if isinstance(node, ast.If) and getattr(node.test, "id", "") == "TYPE_CHECKING":
            for imp in node.body:
                seen.update({a.name: imp.module for a in imp.names})
    assert seen == zebra_gis._LAZY
    for name, module in seen.items():
        assert getattr(zebra_gis, name) is getattr(importlib.import_module(module), name)
