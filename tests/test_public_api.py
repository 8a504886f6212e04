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


# --- cases found by mutation testing (round 3) ---


def test_check_number_bounds_types_and_messages():
    """The one-line option check: open and closed bounds, whole numbers returned as int, bools and
    None refused unless allowed, and the message naming the bound and the fix."""
    import numpy as np

    from zebra_gis.errors import OptionError, check_number

    assert check_number("x", 0, low=0) == 0.0 and check_number("x", 1, high=1) == 1.0
    with pytest.raises(OptionError, match=r"^x=0 must be a number > 0$"):
        check_number("x", 0, low=0, low_open=True)
    with pytest.raises(OptionError, match=r"^x=1 must be a number >= 0 and < 1; fix --x$"):
        check_number("x", 1, low=0, high=1, high_open=True, option="--x")
    with pytest.raises(OptionError, match=r"^n=2\.5 must be a whole number >= 1; use e\.g\. --n 3$"):
        check_number("n", 2.5, low=1, integer=True, option="--n", example="3")
    v = check_number("n", 3.0, integer=True)
    assert v == 3 and type(v) is int
    assert type(check_number("x", np.float32(0.5))) is float
    for bad in (True, np.bool_(False)):
        with pytest.raises(OptionError, match=r"^flag=(True|np.False_) must be a number$"):
            check_number("flag", bad)
        with pytest.raises(OptionError, match="must be a whole number"):
            check_number("flag", bad, integer=True)
    assert check_number("x", None, none_ok=True) is None
    with pytest.raises(OptionError, match=r"^x=None must be a number$"):
        check_number("x", None)


def test_exception_summary_keeps_the_limit_the_lines_and_the_os_reason():
    from zebra_gis.errors import exception_summary

    assert exception_summary(OSError(28, "No space left on device")) == "No space left on device"
    assert exception_summary(ValueError("a" * 200)) == "a" * 200  # exactly the limit: whole
    assert exception_summary(ValueError("first\n\n  second \nthird"), lines=2) == "first second"
    s = exception_summary(ValueError(" ".join(["word"] * 60)))  # 299 characters
    assert s == " ".join(["word"] * 39) + "…" and len(s) == 195


def test_integer_columns_refuse_fractions_and_overflows_and_empty_geometries_pass():
    import geopandas as gpd
    import numpy as np
    import pandas as pd
    from shapely.geometry import LineString, Point

    from zebra_gis.errors import (
        LINES,
        InputTypeError,
        OptionError,
        check_geodataframe,
        column_values,
    )

    df = pd.DataFrame({"n": [1.0, 2.5], "big": [1.0, 1e20], "ok": [1.0, 2.0]})
    with pytest.raises(OptionError, match=r"the crossings: column 'n' must hold integers, none missing, it holds 2\.5"):
        column_values(df, "n", "the crossings", dtype=np.int64)
    with pytest.raises(OptionError, match=r"column 'big' must hold integers, none missing, it holds 1e\+20"):
        column_values(df, "big", "the crossings", dtype=np.int64)
    assert column_values(df, "ok", "the crossings", dtype=np.int64).tolist() == [1, 2]
    roads = gpd.GeoDataFrame(geometry=[LineString([(0, 0), (1, 0)]), Point()], crs=32631)
    check_geodataframe(roads, "the roads", geom_types=LINES)  # an empty geometry is of no type
    with pytest.raises(InputTypeError, match="found Point"):
        check_geodataframe(gpd.GeoDataFrame(geometry=[Point(0, 0)], crs=32631), "the roads", geom_types=LINES)


def test_progress_calls_and_only_false_cancels():
    from zebra_gis.errors import Cancelled, InputTypeError
    from zebra_gis.progress import report, track

    calls: list = []
    got = list(track("abc", total=3, progress=lambda d, t, m: calls.append((d, t, m)), message="chips"))
    assert got == ["a", "b", "c"] and calls == [(0, 3, "chips"), (1, 3, "chips"), (2, 3, "chips"), (3, 3, "chips")]
    report(lambda d, t, m: 0, 1, 2, "x")  # None, 0, "": go on
    with pytest.raises(Cancelled, match=r"^cancelled during: reading chips$"):
        report(lambda d, t, m: False, 1, 2, "reading chips")
    with pytest.raises(InputTypeError, match=r"progress must be a callable progress\(done, total, message\), got int"):
        report(5, 0, 1)


def test_a_column_option_naming_an_absent_column_is_refused():
    """``bearing_column="nope"`` walked square to the road, silently; the default column may still
    be absent (the documented fallback), any other name must be a column."""
    import geopandas as gpd
    from shapely.geometry import Point

    from zebra_gis.conflate import conflate_with_osm
    from zebra_gis.links import links_from_crossings
    from zebra_gis.verification_report import match_to_truth
    from zebra_gis.verify import verify_location

    roads, blocks, crossings = _street()
    said = r"bearing_column='nope' is not a column of the crossings \(columns: crossing_bearing_deg\); name one"
    with pytest.raises(zebra_gis.OptionError, match=said):
        verify_location(crossings, blocks=blocks, roads=roads, bearing_column="nope")
    with pytest.raises(zebra_gis.OptionError, match="bearing_column='nope'"):  # no crossing: still checked
        verify_location(crossings.iloc[:0], blocks=blocks, roads=roads, bearing_column="nope")
    # a column of another name is used; the default's absence walks square to the road
    walked = crossings.rename(columns={"crossing_bearing_deg": "walk"}).assign(walk=[30.0])
    r = verify_location(walked, blocks=blocks, roads=roads, bearing_column="walk").iloc[0]
    assert bool(r.loc_valid) and (r.block_a, r.block_b) == (1, 2)
    square = verify_location(crossings.drop(columns="crossing_bearing_deg"), blocks=blocks, roads=roads).iloc[0]
    assert bool(square.loc_valid) and square.road_edge_id == 0

    checked = verify_location(crossings, blocks=blocks, roads=roads).assign(crossing_id=[7])
    with pytest.raises(zebra_gis.OptionError, match="bearing_column='nope' is not a column of the crossings"):
        links_from_crossings(checked, blocks, bearing_column="nope")
    with pytest.raises(zebra_gis.OptionError, match="id_column='id' is not a column of the crossings"):
        links_from_crossings(checked, blocks, id_column="id")
    assert links_from_crossings(checked, blocks).crossing_id.tolist() == [7]
    assert links_from_crossings(checked.drop(columns="crossing_id"), blocks).crossing_id.tolist() == [0]

    osm = gpd.GeoDataFrame({"osm_id": [101]}, geometry=[Point(crossings.geometry.iloc[0].x + 8,
                                                              crossings.geometry.iloc[0].y)], crs=crossings.crs)
    with pytest.raises(zebra_gis.OptionError, match="bearing_column='nope' is not a column of the detections"):
        conflate_with_osm(crossings, osm, bearing_column="nope")
    det, _ = conflate_with_osm(crossings.drop(columns="crossing_bearing_deg"), osm)
    assert det.iloc[0].osm_status == "new"  # 8 m away and no bearing: beyond near_m

    pred = crossings.assign(geometry=crossings.buffer(1.0))
    with pytest.raises(zebra_gis.OptionError, match="score_column='conf' is not a column of the predictions"):
        match_to_truth(pred, pred, score_column="conf")
    assert match_to_truth(pred, pred).tolist() == [0]
