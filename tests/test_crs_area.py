"""Output CRS of another region: a warning, and a national CRS of the data's own area equal to UTM.

Data: a crossroads of two-way streets written by the test at Singapore's Bayfront (103.85 E,
1.29 N): SVY21 (EPSG:3414) is Singapore's national CRS, JGD2011 plane IX (EPSG:6677) Tsukuba's.
"""

from __future__ import annotations

import logging

import numpy as np
import pyogrio
import pytest
from crossroads import write_crossroads_osm

from zebra_gis.geo import crs_area_warning
from zebra_gis.roads import export_road_model, road_model_from_file


@pytest.fixture(scope="module")
def model(tmp_path_factory):
    path = write_crossroads_osm(tmp_path_factory.mktemp("crs") / "crossroads.osm")
    return road_model_from_file(path)


def test_crs_of_another_region_warns(model, tmp_path, caplog):
    with caplog.at_level(logging.WARNING, logger="zebra_gis"):
        export_road_model(model, tmp_path / "jgd.gpkg", crs="EPSG:6677")
    msgs = [r.getMessage() for r in caplog.records if r.levelno == logging.WARNING]
    assert len(msgs) == 1
    assert "EPSG:6677" in msgs[0] and "lon 103.8500, lat 1.2900" in msgs[0] and "distorted" in msgs[0]
    # what it warns of: the grid lengths there are 24 % longer than the geodesic lengths_m
    roads = pyogrio.read_dataframe(tmp_path / "jgd.gpkg", layer="roads")
    ratio = float(roads.geometry.length.sum() / roads["length_m"].sum())
    assert 1.23 < ratio < 1.25


def test_crs_of_the_data_area_is_silent_and_equal_to_utm(model, tmp_path, caplog):
    with caplog.at_level(logging.WARNING, logger="zebra_gis"):
        export_road_model(model, tmp_path / "svy21.gpkg", crs="EPSG:3414")
        export_road_model(model, tmp_path / "utm.gpkg", crs="utm")
    assert [r for r in caplog.records if r.levelno >= logging.WARNING] == []
    a = pyogrio.read_dataframe(tmp_path / "svy21.gpkg", layer="roads")
    b = pyogrio.read_dataframe(tmp_path / "utm.gpkg", layer="roads")
    assert a.crs.to_epsg() == 3414 and b.crs.to_epsg() == 32648
    d = max(g1.hausdorff_distance(g2) for g1, g2 in zip(a.to_crs(b.crs).geometry, b.geometry, strict=True))
    assert d < 1e-6
    # SVY21's scale is ≈ 1 here, UTM zone 48N's 0.9998 (1.2° from its meridian): length_m is geodesic
    assert a.geometry.length.sum() / a["length_m"].sum() == pytest.approx(1.0, abs=2e-5)
    assert np.allclose(a["bearing_deg"], b["bearing_deg"])


def test_crs_area_warning_cases():
    bounds_utm = (372000.0, 142500.0, 372100.0, 142600.0)  # Singapore in UTM 48N
    assert crs_area_warning("EPSG:3414", bounds_utm, "EPSG:32648") is None
    assert crs_area_warning("EPSG:4326", bounds_utm, "EPSG:32648") is None  # geographic: no distortion
    assert crs_area_warning("EPSG:3857", bounds_utm, "EPSG:32648") is None  # world-wide
    assert "EPSG:32654" in crs_area_warning("EPSG:32654", bounds_utm, "EPSG:32648")
    assert crs_area_warning("EPSG:32648", (np.nan,) * 4, "EPSG:32648") is None


def test_crs_area_warning_at_the_antimeridian():
    """Data at lon ±180 (Fiji, Taveuni): UTM 60S (174..180) and 1S (-180..-174) both fit them."""
    from zebra_gis.geo import transformer

    t = transformer("EPSG:4326", "EPSG:32760")
    (x1, x2), (y1, y2) = t.transform([179.9, -179.9], [-17.0, -16.9])
    fiji = (min(x1, x2), min(y1, y2), max(x1, x2), max(y1, y2))  # centre: lon -180.0000
    assert crs_area_warning("EPSG:32760", fiji, "EPSG:32760") is None  # (warned: 'lon -180.0000')
    assert crs_area_warning("EPSG:32701", fiji, "EPSG:32760") is None
    assert crs_area_warning("EPSG:3460", fiji, "EPSG:32760") is None  # Fiji 1986 map grid, 176.81..-178.15
    assert crs_area_warning("EPSG:32701", (*t.transform(179.8, -17.0),) * 2, "EPSG:32760") is None  # 0.2° west
    assert "EPSG:32660" in crs_area_warning("EPSG:32660", fiji, "EPSG:32760")  # the northern zone
    assert "EPSG:32758" in crs_area_warning("EPSG:32758", fiji, "EPSG:32760")  # 162..168 E: 12° away
    bounds_utm = (372000.0, 142500.0, 372100.0, 142600.0)  # Singapore: outside PDC Mercator's 98.69..-68
    assert crs_area_warning("EPSG:3832", bounds_utm, "EPSG:32648") is None  # (103.85 E: inside)
    assert "EPSG:3832" in crs_area_warning("EPSG:3832", (448000.0, 5410000.0, 449000.0, 5411000.0), "EPSG:32631")


def test_crs_area_warning_compound_crs():
    """A compound CRS (plane IX + JGD2011 height) states no area: its horizontal CRS's is used."""
    bounds_utm = (372000.0, 142500.0, 372100.0, 142600.0)  # Singapore in UTM 48N
    msg = crs_area_warning("EPSG:6677+6695", bounds_utm, "EPSG:32648")
    assert msg is not None and "lon 138.4..141.11" in msg and "lon 103.8499, lat 1.2894" in msg
    assert crs_area_warning("EPSG:3414+5773", bounds_utm, "EPSG:32648") is None  # SVY21 + EGM96 height
