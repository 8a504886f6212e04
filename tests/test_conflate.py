"""Conflation of detections with OSM crossings (5 m / 15 m + bearing rule)."""

from __future__ import annotations

import geopandas as gpd
import numpy as np
import pytest
from shapely.geometry import LineString, Point

from zebra_gis.conflate import conflate_with_osm
from zebra_gis.geo import angle_diff_undirected as undirected_diff_deg

CRS = "EPSG:32631"
X0, Y0 = 450_000.0, 5_411_000.0


def _det(xy, bearings):
    return gpd.GeoDataFrame(
        {"crossing_bearing_deg": bearings}, geometry=[Point(x, y) for x, y in xy], crs=CRS
    )


def _osm_way(x, y, bearing_deg, osm_id=7):
    a = np.radians(bearing_deg)
    dx, dy = 6 * np.sin(a), 6 * np.cos(a)
    return gpd.GeoDataFrame(
        {"osm_id": [osm_id], "osm_type": ["way"], "bearing_deg": [bearing_deg]},
        geometry=[LineString([(x - dx, y - dy), (x + dx, y + dy)])],
        crs=CRS,
    )


def test_within_5m_is_mapped_whatever_the_bearing():
    osm = gpd.GeoDataFrame(
        {"osm_id": [42], "osm_type": ["node"]}, geometry=[Point(X0 + 3, Y0 + 4)], crs=CRS
    )
    det, osm2 = conflate_with_osm(_det([(X0, Y0)], [77.0]), osm)
    assert det.osm_status.iloc[0] == "mapped"
    assert det.osm_match_id.iloc[0] == 42
    assert det.dist_to_osm_m.iloc[0] == pytest.approx(5.0)
    assert bool(osm2.seen.iloc[0]) and osm2.status.iloc[0] == "seen"


def test_12m_with_agreeing_bearing_is_mapped():
    osm = _osm_way(X0 + 12, Y0, 10.0)  # a way 12 m east, walking bearing 10 deg
    det, _ = conflate_with_osm(_det([(X0, Y0)], [25.0]), osm)  # 15 deg apart
    assert det.osm_status.iloc[0] == "mapped"
    assert det.dist_to_osm_m.iloc[0] == pytest.approx(12.0 * np.cos(np.radians(10)), abs=1e-6)  # ⟂ distance to the way


def test_12m_with_crossing_bearing_is_new():
    osm = _osm_way(X0 + 12, Y0, 10.0)
    det, osm2 = conflate_with_osm(_det([(X0, Y0)], [100.0]), osm)  # perpendicular
    assert det.osm_status.iloc[0] == "new"
    assert det.osm_match_id.iloc[0] == -1
    assert not bool(osm2.seen.iloc[0]) and osm2.status.iloc[0] == "not_seen"


def test_beyond_15m_is_new():
    osm = _osm_way(X0 + 30, Y0, 0.0)
    det, _ = conflate_with_osm(_det([(X0, Y0)], [0.0]), osm)
    assert det.osm_status.iloc[0] == "new"
    assert np.isnan(det.dist_to_osm_m.iloc[0])


def test_node_bearing_from_road():
    # a crossing node 10 m away on an east-west road: its walking bearing is 0 (north-south)
    osm = gpd.GeoDataFrame(
        {"osm_id": [5], "osm_type": ["node"]}, geometry=[Point(X0 + 10, Y0)], crs=CRS
    )
    roads = gpd.GeoDataFrame(
        {"bearing_deg": [90.0]}, geometry=[LineString([(X0 - 100, Y0), (X0 + 100, Y0)])], crs=CRS
    )
    agree, _ = conflate_with_osm(_det([(X0, Y0)], [175.0]), osm, roads=roads)
    cross, _ = conflate_with_osm(_det([(X0, Y0)], [90.0]), osm, roads=roads)
    nobear, _ = conflate_with_osm(_det([(X0, Y0)], [175.0]), osm)
    assert agree.osm_status.iloc[0] == "mapped"
    assert cross.osm_status.iloc[0] == "new"
    assert nobear.osm_status.iloc[0] == "new"  # node without a bearing: only the 5 m rule


def test_undirected_diff():
    assert undirected_diff_deg(179.0, 1.0) == pytest.approx(2.0)
    assert undirected_diff_deg(0.0, 90.0) == pytest.approx(90.0)
    assert undirected_diff_deg(350.0, 10.0) == pytest.approx(20.0)
