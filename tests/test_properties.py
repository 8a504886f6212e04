"""Hypothesis property tests for zebra_gis's small pure functions (round trips, invariants,
equivariance, idempotence, parsers that never raise), by module. Derandomized: the same examples
on every run (a gate, not a fuzzer; run with ``--hypothesis-seed`` or without ``derandomize`` to
explore)."""
from __future__ import annotations

import io
import math
import sys
import xml.etree.ElementTree as ET
from pathlib import Path

import cv2
import geopandas as gpd
import numpy as np
import pandas as pd
import pytest
import shapely
from affine import Affine
from hypothesis import HealthCheck, assume, example, given, settings
from hypothesis import strategies as st
from pyproj import Geod
from shapely.affinity import rotate, scale, translate
from shapely.geometry import LineString, Point, Polygon, box

from zebra_gis import blocks, conflate, detect, evaluate, geo, limits, links, osm, roads, verify
from zebra_gis.errors import OptionError, OutputError
from zebra_gis.export import atomic
from zebra_gis.export import osm as export_osm
from zebra_gis.imagery import xyz
from zebra_gis.imagery.chip import Chip
from zebra_gis.imagery.geotiff import (
    chip_footprint,
    chip_transform,
    percentile_stretch,
    source_window,
    to_uint8,
)
from zebra_gis.orientation import (
    bearing_to_image_angle,
    estimate_orientation,
    image_angle_to_bearing,
    skew_to_road_deg,
)
from zebra_gis.synth.patches import _yolo_lines
from zebra_gis.training import augment
from zebra_gis.training import data as data_mod

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from benchmarks._crossing_patterns import random_spec, render_crossing  # noqa: E402

pytestmark = pytest.mark.filterwarnings("ignore:Use `@` matmul:PendingDeprecationWarning")  # (affine 2.x style)

FAST = settings(derandomize=True, deadline=None, max_examples=200, suppress_health_check=[HealthCheck.too_slow])
MED = settings(derandomize=True, deadline=None, max_examples=100, suppress_health_check=[HealthCheck.too_slow])
FEW = settings(derandomize=True, deadline=None, max_examples=50, suppress_health_check=[HealthCheck.too_slow])
SLOW = settings(derandomize=True, deadline=None, max_examples=40, suppress_health_check=[HealthCheck.too_slow])
TINY = settings(derandomize=True, deadline=None, max_examples=20, suppress_health_check=[HealthCheck.too_slow])
SCENE = settings(derandomize=True, deadline=None, max_examples=12, suppress_health_check=[HealthCheck.too_slow])

GEOD = Geod(ellps="WGS84")
lons = st.floats(-180, 180, allow_nan=False)
lats_utm = st.floats(-79.9, 83.9, allow_nan=False)
angles = st.floats(-720, 720, allow_nan=False, allow_infinity=False)

# ============================================================================================
# -> tests/test_geo.py
# ============================================================================================


def _cm(zone: int) -> float:
    return -183.0 + 6.0 * zone


@FAST
@given(lons, lats_utm)
def test_utm_zone_contains_the_point(lon, lat):
    epsg = geo.utm_crs_for(lon, lat).to_epsg()
    assert (32601 <= epsg <= 32660) if lat >= 0 else (32701 <= epsg <= 32760)
    zone = epsg % 100
    assert abs(lon - _cm(zone)) <= 3.0 or abs(abs(lon - _cm(zone)) - 360.0) <= 3.0


@FAST
@given(lons, lats_utm, st.integers(-3, 3))
def test_utm_zone_is_periodic_in_longitude(lon, lat, k):
    assume(-180 < lon < 180 and (lon + 360.0 * k) - 360.0 * k == lon)  # exact in floats
    assert geo.utm_crs_for(lon + 360.0 * k, lat) == geo.utm_crs_for(lon, lat)


@MED
@given(lons, lats_utm, st.floats(0, 360), st.floats(1, 500))
def test_utm_distances_true_to_a_tenth_of_a_percent(lon, lat, az, dist):
    """In the zone utm_crs_for chooses, a short distance differs from the geodesic by < 0.1 %."""
    crs = geo.utm_crs_for(lon, lat)
    lon2, lat2, _ = GEOD.fwd(lon, lat, az, dist)
    x, y = geo.transformer(geo.WGS84, crs).transform([lon, lon2], [lat, lat2])
    grid = math.hypot(x[1] - x[0], y[1] - y[0])
    assert abs(grid / dist - 1.0) < 1e-3


@MED
@given(lons, lats_utm, angles)
def test_grid_true_bearing_round_trip(lon, lat, b):
    crs = geo.utm_crs_for(lon, lat)
    x, y = geo.transformer(geo.WGS84, crs).transform(lon, lat)
    t = geo.grid_to_true_bearing(b, x, y, crs)
    assert 0 <= t < 360
    back = geo.true_to_grid_bearing(t, x, y, crs)
    d = abs((float(back) - b) % 360.0)
    assert min(d, 360 - d) < 1e-9
    u = geo.grid_to_true_bearing(b, x, y, crs, undirected_result=True)
    assert 0 <= u < 180


@FEW
@given(st.floats(-1e-13, 0, exclude_max=True), st.sampled_from(["grid_to_true_bearing", "true_to_grid_bearing"]))
def test_grid_true_bearing_stays_below_360(b, name):
    out = float(getattr(geo, name)(b, 500000.0, 0.0, "EPSG:32633"))  # gamma == 0 on the central meridian
    assert 0 <= out < 360


@FAST
@given(st.floats(-89, 89), st.floats(-179.99, 179.99), st.floats(0, 360), st.floats(1, 1000))
def test_bearing_deg_range_and_reverse(lat1, lon1, az, dist):
    lon2, lat2, _ = GEOD.fwd(lon1, lat1, az, dist)
    a = float(geo.bearing_deg(lon1, lat1, lon2, lat2))
    assert 0 <= a < 360
    assert float(geo.angle_diff_undirected(a, az)) < 1e-6
    r = float(geo.bearing_deg(lon2, lat2, lon1, lat1))  # short: the back azimuth is the forward one reversed
    assert 0 <= r < 360
    # the meridian convergence over the step: about dist / R * tan(lat) radians
    conv = math.degrees(dist / 6.3e6 * math.tan(math.radians(abs(lat1) + 0.01)))
    assert float(geo.angle_diff_undirected(a, r)) < 1.5 * conv + 1e-6


@MED
@given(st.floats(-179, 179), st.floats(-79, 83), st.tuples(st.floats(0.05, 2.0), st.floats(0, 360)),
       st.floats(-5000, 5000), st.floats(-5000, 5000))
def test_pixel_lonlat_exact_round_trip_utm(lon, lat, tr, col, row):
    crs = geo.utm_crs_for(lon, lat)
    x0, y0 = geo.transformer(geo.WGS84, crs).transform(lon, lat)
    t = Affine.translation(x0, y0) @ Affine.rotation(tr[1]) @ Affine.scale(tr[0], -tr[0])
    lo, la = geo.pixel_to_lonlat_exact(col, row, t, crs)
    c2, r2 = geo.lonlat_to_pixel_exact(lo, la, t, crs)
    # to a millimetre on the ground
    assert math.hypot(float(c2) - col, float(r2) - row) * tr[0] < 1e-3


@FAST
@given(angles, angles, angles)
def test_angle_diff_undirected_is_a_metric(a, b, c):
    d = geo.angle_diff_undirected
    ab, ba, ac, bc = (float(v) for v in (d(a, b), d(b, a), d(a, c), d(b, c)))
    assert 0 <= ab <= 90
    assert ab == pytest.approx(ba, abs=1e-9)
    assert float(d(a, a)) == 0.0
    assert ac <= ab + bc + 1e-9
    assert float(d(a + 180.0, b)) == pytest.approx(ab, abs=1e-9)


boxes_deg = st.tuples(st.floats(-179, 179), st.floats(-85, 85), st.floats(0, 1), st.floats(0, 1)).map(
    lambda t: (t[0], t[1], min(t[0] + t[2], 180.0), min(t[1] + t[3], 90.0)))


@FAST
@given(boxes_deg, boxes_deg)
def test_bbox_intersection_commutes_and_is_inside_both(a, b):
    i, j = geo.bbox_intersection(a, b), geo.bbox_intersection(b, a)
    assert i == j
    if i is not None:
        for bb in (a, b):
            assert bb[0] <= i[0] < i[2] <= bb[2] and bb[1] <= i[1] < i[3] <= bb[3]
        assert geo.bbox_intersection(i, a) == i  # idempotent


@FAST
@given(boxes_deg, st.floats(0, 5000), st.floats(0, 5000))
def test_bbox_buffered_m_contains_the_box_and_grows_monotonically(bb, m1, m2):
    lo, hi = sorted((m1, m2))
    g1, g2 = geo.bbox_buffered_m(bb, lo), geo.bbox_buffered_m(bb, hi)
    for g in (g1, g2):
        assert g[0] <= bb[0] and g[1] <= bb[1] and g[2] >= bb[2] and g[3] >= bb[3]
        assert -180 <= g[0] and g[2] <= 180 and -90 <= g[1] and g[3] <= 90
    assert g2[0] <= g1[0] and g2[1] <= g1[1] and g2[2] >= g1[2] and g2[3] >= g1[3]
    assert geo.bbox_buffered_m(bb, 0.0) == tuple(float(v) for v in bb)


small_polys = st.tuples(st.floats(-20, 20), st.floats(-20, 20), st.floats(0.5, 10), st.floats(0.5, 10),
                        st.floats(0, 180)).map(
    lambda t: rotate(box(t[0], t[1], t[0] + t[2], t[1] + t[3]), t[4], origin="centroid"))


@FAST
@given(small_polys, small_polys)
def test_is_duplicate_is_symmetric_and_reflexive(a, b):
    assert geo.is_duplicate(a, a)
    assert geo.is_duplicate(a, b) == geo.is_duplicate(b, a)


# ============================================================================================
# -> tests/test_orientation.py
# ============================================================================================


def _udiff(a, b):
    d = abs(a - b) % 180.0
    return min(d, 180.0 - d)


@FAST
@given(angles, angles)
def test_skew_to_road_range_periodicity(walk, road):
    s = skew_to_road_deg(walk, road)
    assert -90 < s <= 90
    assert skew_to_road_deg(walk + 180, road) == pytest.approx(s, abs=1e-9) or abs(s) == pytest.approx(90)
    assert skew_to_road_deg(walk, road + 180) == pytest.approx(s, abs=1e-9) or abs(s) == pytest.approx(90)
    # skew is the walking bearing measured from the road's perpendicular
    assert _udiff(walk, road + 90 + s) < 1e-6


@FAST
@given(angles, st.floats(-89.9, 90))
def test_skew_of_a_known_offset(road, x):
    assert skew_to_road_deg(road + 90 + x, road) == pytest.approx(x, abs=1e-6)


transforms_utm = st.tuples(
    st.floats(0.05, 2.0),   # pixel size (m)
    st.floats(0, 360),      # rotation (deg)
    st.floats(-30, 30),     # shear (deg)
    st.floats(0.5, 2.0),    # aspect (y/x)
    st.booleans(),          # mirrored (north-up has e < 0)
)


def _affine(x0, y0, params):
    gsd, rot, shear, aspect, mirror = params
    t = Affine.translation(x0, y0) @ Affine.rotation(rot) @ Affine.shear(shear, 0) @ Affine.scale(gsd, -gsd * aspect
                                                                                                  if not mirror
                                                                                                  else gsd * aspect)
    return t


@MED
@given(st.floats(-179, 179), st.floats(-70, 70), transforms_utm, st.floats(0, 180))
def test_image_angle_bearing_round_trip_utm(lon, lat, params, angle):
    crs = geo.utm_crs_for(lon, lat)
    x0, y0 = geo.transformer(geo.WGS84, crs).transform(lon, lat)
    t = _affine(x0, y0, params)
    b = image_angle_to_bearing(angle, t, crs)
    assert 0 <= b < 180
    back = bearing_to_image_angle(b, t, crs)
    assert 0 <= back < 180
    assert _udiff(back, angle) < 1e-3
    assert _udiff(image_angle_to_bearing(back, t, crs), b) < 1e-3


@MED
@given(st.floats(-179, 179), st.floats(-70, 70), st.floats(1e-7, 1e-5), st.floats(0, 180))
def test_image_angle_bearing_round_trip_lonlat(lon, lat, step, angle):
    t = Affine(step, 0, lon, 0, -step, lat)
    b = image_angle_to_bearing(angle, t, "EPSG:4326")
    back = bearing_to_image_angle(b, t, "EPSG:4326")
    assert _udiff(back, angle) < 1e-3


@MED
@given(st.floats(-179, 179), st.floats(-70, 70), transforms_utm, st.floats(0, 180), st.floats(-360, 360))
def test_image_angle_rotation_equivariance(lon, lat, params, angle, theta):
    """Rotating the pixel grid by theta about the origin pixel turns image angles by theta."""
    crs = geo.utm_crs_for(lon, lat)
    x0, y0 = geo.transformer(geo.WGS84, crs).transform(lon, lat)
    t = _affine(x0, y0, params)
    assert _udiff(image_angle_to_bearing(angle, t @ Affine.rotation(theta), crs),
                  image_angle_to_bearing(angle + theta, t, crs)) < 1e-6


@MED
@given(st.floats(-179, 179), st.floats(-70, 70), st.floats(0.05, 2.0), st.floats(0, 180))
def test_north_up_utm_bearing_is_angle_plus_convergence(lon, lat, gsd, angle):
    crs = geo.utm_crs_for(lon, lat)
    x0, y0 = geo.transformer(geo.WGS84, crs).transform(lon, lat)
    t = Affine(gsd, 0, x0, 0, -gsd, y0)
    b = image_angle_to_bearing(angle, t, crs)
    expect = float(geo.grid_to_true_bearing(angle, x0, y0, crs))
    assert _udiff(b, expect) < 1e-3


# ============================================================================================
# -> tests/test_xyz.py
# ============================================================================================


@FAST
@given(st.floats(1e-3, 1e5), st.floats(-85, 85), st.sampled_from([256, 512]))
def test_zoom_for_gsd_is_the_smallest_fine_enough_zoom(gsd, lat, ts):
    z = xyz.zoom_for_gsd(gsd, lat, min_zoom=0, max_zoom=30, tile_size=ts)
    assert 0 <= z <= 30
    if z < 30:
        assert xyz.ground_resolution(z, lat, tile_size=ts) <= gsd * (1 + 1e-6)
    if z > 0:
        assert xyz.ground_resolution(z - 1, lat, tile_size=ts) > gsd


@FAST
@given(st.integers(0, 24), st.floats(-85, 85))
def test_zoom_for_gsd_inverts_ground_resolution(z, lat):
    for ts in (256, 512):
        g = xyz.ground_resolution(z, lat, tile_size=ts)
        assert xyz.zoom_for_gsd(g, lat, max_zoom=30, tile_size=ts) == z
    # a 512 px tile at zoom z has the resolution of a 256 px tile at zoom z + 1
    assert xyz.ground_resolution(z, lat, tile_size=512) == pytest.approx(xyz.ground_resolution(z + 1, lat))


@FAST
@given(st.floats(1e-3, 1e3), st.floats(-85, 85), st.floats(1e-3, 1e3))
def test_zoom_for_gsd_is_monotone(g1, lat, g2):
    lo, hi = sorted((g1, g2))
    assert xyz.zoom_for_gsd(lo, lat) >= xyz.zoom_for_gsd(hi, lat)


@FAST
@given(st.text())
def test_retry_after_never_raises(s):
    v = xyz.retry_after_s(s)
    assert v is None or v >= 0


@FAST
@given(st.text())
def test_redact_url_never_raises(s):
    assert isinstance(xyz.redact_url(s), str)


@FAST
@given(st.one_of(st.text(), st.text().map(lambda t: "https://h/" + t + "/{z}/{x}/{y}.png"), st.none(), st.integers()))
def test_template_checks_never_raise(s):
    p = xyz.template_problem(s)
    assert p is None or isinstance(p, str)
    assert isinstance(xyz.is_xyz_template(s), bool)


@MED
@given(st.floats(-179, 179), st.floats(-80, 80), st.floats(8, 200), st.floats(0.05, 1.0), st.sampled_from([256, 512]))
def test_plan_chip_tiles_cover_the_footprint(lon, lat, size_m, gsd, ts):
    import mercantile

    src = xyz.XYZSource("https://tiles.invalid/{z}/{x}/{y}.png", cache_dir=False, tile_size=ts, max_tiles=4096)
    crs = geo.utm_crs_for(lon, lat)
    c = geo.transformer(geo.WGS84, crs).transform(lon, lat)
    z, tiles = src.plan_chip(c, size_m=size_m, gsd=gsd, crs=crs)
    assert xyz.ground_resolution(z, lat, tile_size=ts) <= gsd * 1.02 or z == src.max_zoom
    have = set(tiles)
    assert len(have) == len(tiles) and all(t.z == z for t in tiles)
    xs, ys = chip_footprint(c, size_m)
    lo, la = geo.transformer(crs, geo.WGS84).transform(xs, ys)
    for a, b in zip(lo, la, strict=True):
        assert mercantile.tile(a, b, z) in have


near_180 = st.one_of(st.floats(179.99, 180.0), st.floats(-180.0, -179.99))


@MED
@given(near_180, st.floats(-80, 80), st.floats(8, 200), st.floats(0.1, 1.0))
def test_plan_chip_and_coverage_across_the_antimeridian(lon, lat, size_m, gsd):
    import mercantile

    src = xyz.XYZSource("https://tiles.invalid/{z}/{x}/{y}.png", cache_dir=False, max_tiles=4096)
    crs = geo.utm_crs_for(lon, lat)
    c = geo.transformer(geo.WGS84, crs).transform(lon, lat)
    z, tiles = src.plan_chip(c, size_m=size_m, gsd=gsd, crs=crs)
    have = set(tiles)
    xs, ys = chip_footprint(c, size_m)
    lo, la = geo.transformer(crs, geo.WGS84).transform(xs, ys)
    for a, b in zip(lo, la, strict=True):
        a = ((a + 180.0) % 360.0) - 180.0
        t = mercantile.tile(a, b, z)  # mercantile gives x == 2**z for a lon a hair below 180: wrap it
        assert mercantile.Tile(t.x % 2**z, t.y, z) in have
    # a source of the whole world covers every chip, across the antimeridian too
    assert src.coverage_fraction(c, size_m, crs) == pytest.approx(1.0, abs=1e-6)


# ============================================================================================
# -> tests/test_geotiff.py  (chip window / affine computations)
# ============================================================================================

centres = st.tuples(st.floats(-1e6, 1e6), st.floats(-1e7, 1e7))


@FAST
@given(centres, st.integers(1, 2048), st.floats(0.01, 2.0))
def test_chip_transform_centre_and_corners(c, size, gsd):
    t = chip_transform(c, size_px=size, gsd=gsd)
    x, y = t @ (size / 2, size / 2)
    tol = 1e-9 * max(1.0, abs(c[0]), abs(c[1]))
    assert x == pytest.approx(c[0], abs=tol) and y == pytest.approx(c[1], abs=tol)
    chip = Chip(np.zeros((size, size, 3), np.uint8), t, "EPSG:32633", gsd, c)
    w, s, e, n = chip.bounds
    assert e - w == pytest.approx(size * gsd, rel=1e-9, abs=tol)
    assert n - s == pytest.approx(size * gsd, rel=1e-9, abs=tol)
    cols, rows = chip.world_to_pixel(*chip.pixel_to_world([0.0, size, 3.5], [0.0, size, 7.25]))
    np.testing.assert_allclose(cols, [0.0, size, 3.5], atol=1e-6)
    np.testing.assert_allclose(rows, [0.0, size, 7.25], atol=1e-6)


@FAST
@given(centres, st.floats(0.5, 500), st.integers(2, 32))
def test_chip_footprint_is_the_square(c, size_m, n):
    xs, ys = chip_footprint(c, size_m, n=n)
    assert len(xs) == len(ys) == 4 * n
    tol = 1e-9 * max(1.0, abs(c[0]), abs(c[1]))
    assert xs.min() == pytest.approx(c[0] - size_m / 2, abs=tol) and xs.max() == pytest.approx(c[0] + size_m / 2, abs=tol)
    assert ys.min() == pytest.approx(c[1] - size_m / 2, abs=tol) and ys.max() == pytest.approx(c[1] + size_m / 2, abs=tol)
    ring = Polygon(np.column_stack([xs, ys]))
    assert ring.is_valid and ring.area == pytest.approx(size_m ** 2, rel=1e-6)
    # clockwise (a negative signed area with y up)
    assert not ring.exterior.is_ccw


@FAST
@given(st.lists(st.tuples(st.floats(-1e4, 1e4), st.floats(-1e4, 1e4)), min_size=1, max_size=30),
       st.floats(0.05, 5), st.floats(0, 360), st.integers(0, 4))
def test_source_window_covers_every_point(pts, gsd, rot, margin):
    t = Affine.translation(1000.0, 5000.0) @ Affine.rotation(rot) @ Affine.scale(gsd, -gsd)
    xs, ys = np.array(pts).T
    win = source_window(xs, ys, t, margin_px=margin)
    inv = ~t
    cols, rows = inv @ (xs, ys)
    assert np.all(cols >= win.col_off + margin - 1e-6) and np.all(cols <= win.col_off + win.width - margin + 1e-6)
    assert np.all(rows >= win.row_off + margin - 1e-6) and np.all(rows <= win.row_off + win.height - margin + 1e-6)
    assert win.width >= 2 * margin and win.height >= 2 * margin


@FAST
@given(st.lists(st.floats(-1e6, 1e6), min_size=1, max_size=200))
def test_percentile_stretch_and_to_uint8(vals):
    a = np.array(vals)
    lo, hi = percentile_stretch(a)
    assert hi > lo
    u = to_uint8(a, (lo, hi))
    assert u.dtype == np.uint8 and u.shape == a.shape
    order = np.argsort(a, kind="stable")  # monotone
    assert np.all(np.diff(u[order].astype(int)) >= 0)


# ============================================================================================
# -> tests/test_roads.py
# ============================================================================================

anything = st.one_of(st.none(), st.text(), st.integers(), st.floats(), st.booleans(),
                     st.lists(st.one_of(st.text(), st.integers(), st.floats(), st.none()), max_size=4))


@FAST
@given(anything)
def test_parsers_never_raise(v):
    for parse in (roads.parse_width_m, roads.parse_lanes, roads.parse_width_lanes):
        out = parse(v)
        assert out is None or (isinstance(out, float) and math.isfinite(out))
    w = roads.parse_width_m(v)
    assert w is None or 1.0 <= w <= 60.0
    n = roads.parse_lanes(v)
    assert n is None or 0.5 <= n <= 20
    wl = roads.parse_width_lanes(v)
    assert wl is None or 0 < wl <= 60
    width, source = roads.estimate_width("residential", v, v, width_lanes=v)
    assert width > 0 and source in ("osm_width", "osm_width_lanes", "lanes", "default")


@FAST
@given(st.decimals(min_value="1", max_value="60", places=2, allow_nan=False),
       st.sampled_from(["", " ", "  "]), st.sampled_from(["", "m", "M", "meter", "meters", "metre", "metres"]))
def test_width_metre_spellings_agree(d, sp, unit):
    text = f"{d}{sp}{unit}" if unit else f"{d}{sp}"
    w = float(d)
    assert roads.parse_width_m(text) == pytest.approx(w)
    assert roads.parse_width_m(text.replace(".", ",")) == pytest.approx(w)
    assert roads.parse_width_m(f" {text} ") == pytest.approx(w)
    assert roads.parse_width_m(w) == pytest.approx(w)
    assert roads.parse_width_m(f"{text};99") == pytest.approx(w)
    assert roads.parse_width_m([text, "5"]) == pytest.approx(w)


@FAST
@given(st.integers(4, 196), st.integers(0, 11))
def test_width_feet_spellings_agree(ft, inch):
    m = (ft * 12 + inch) * 0.0254
    assume(1 <= m <= 60)
    assert roads.parse_width_m(f"{ft}'{inch}\"") == pytest.approx(m)
    assert roads.parse_width_m(f"{ft}' {inch}\"") == pytest.approx(m)
    if inch == 0:
        for s in (f"{ft} ft", f"{ft}ft", f"{ft} feet", f"{ft}'"):
            assert roads.parse_width_m(s) == pytest.approx(ft * 0.3048), s
    assert roads.parse_width_m(f"{ft * 12 + inch}\"") == pytest.approx(m)


@FAST
@given(st.lists(st.integers(1, 20), min_size=1, max_size=4), st.permutations(range(4)))
def test_lanes_max_is_order_independent(ns, perm):
    vals = [str(n) for n in ns]
    shuffled = [vals[i] for i in perm if i < len(vals)]
    assert roads.parse_lanes(";".join(vals)) == roads.parse_lanes(";".join(shuffled)) == max(ns)
    assert roads.parse_lanes(vals) == max(ns)


@FAST
@given(st.lists(st.decimals(min_value="1", max_value="5", places=1), min_size=1, max_size=8))
def test_width_lanes_is_the_sum(ws):
    text = "|".join(str(w) for w in ws)
    total = float(sum(ws))
    out = roads.parse_width_lanes(text)
    if total <= 60:
        assert out == pytest.approx(total)
    else:
        assert out is None


@FEW
@given(st.integers(1, 20))
def test_lanes_nan_entry_is_ignored_in_any_position(n):
    assert roads.parse_lanes(f"nan;{n}") == roads.parse_lanes(f"{n};nan") == n


# ============================================================================================
# -> tests/test_osm.py
# ============================================================================================


any_text = st.text(st.characters(codec=None, categories=None))  # surrogates and controls included


@FAST
@given(any_text)
def test_xml_attr_round_trips_through_a_parser(s):
    doc = f"<tag k={osm.xml_attr(s)} v={osm.xml_attr(s[::-1])}/>"
    el = ET.fromstring(doc)
    assert el.get("k") == osm.xml_text(s)
    assert el.get("v") == osm.xml_text(s[::-1])


@FAST
@given(any_text)
def test_xml_text_idempotent_and_identity_on_legal_text(s):
    t = osm.xml_text(s)
    assert osm.xml_text(t) == t
    assert len(t) == len(s)
    legal = "".join(c for c in s if c in "\t\n\r" or ("\x20" <= c <= "\ud7ff") or ("\ue000" <= c <= "\ufffd")
                    or c >= "\U00010000")
    assert osm.xml_text(legal) == legal


@FAST
@given(st.tuples(st.floats(-180, 180), st.floats(-90, 90), st.floats(-180, 180), st.floats(-90, 90)))
def test_as_bbox_accepts_exactly_the_ordered_boxes(b):
    from zebra_gis.errors import ZebraGisError

    w, s, e, n = b
    if w < e and s < n:
        assert osm.as_bbox(b) == b
        assert osm.as_bbox(list(b)) == b
    else:
        with pytest.raises(ZebraGisError):
            osm.as_bbox(b)


@FAST
@given(st.lists(st.integers(0, 6), max_size=20), st.sets(st.integers(0, 6)))
def test_split_runs_keeps_the_present_refs_in_order(refs, present):
    runs = osm._split_runs(refs, dict.fromkeys(present))
    flat = [r for run in runs for r in run]
    assert all(runs) and set(flat) == {r for r in refs if r in present}
    dedup = [r for k, r in enumerate(refs) if r in present and not (k and refs[k - 1] == r)]
    assert flat == dedup
    for run in runs:
        assert all(a != b for a, b in zip(run, run[1:], strict=False))


@FAST
@given(st.one_of(st.text(), st.integers(), st.floats(), st.none(), st.booleans()))
def test_option_parsers_raise_only_zebra_gis_errors(v):
    from zebra_gis.errors import ZebraGisError
    from zebra_gis.imagery.geotiff import resampling_from

    for f in (osm.resolve_way_filter, resampling_from, evaluate._check_level):
        try:
            f(v)
        except ZebraGisError:
            pass


@FAST
@given(st.one_of(st.text(), st.lists(st.one_of(st.floats(), st.text(), st.integers()), max_size=6), st.none()))
def test_as_bbox_raises_only_zebra_gis_errors(v):
    from zebra_gis.errors import ZebraGisError

    try:
        osm.as_bbox(v)
    except ZebraGisError:
        pass


tag_text = st.text(st.characters(codec=None, categories=None), min_size=1, max_size=40)


@MED
@given(st.dictionaries(tag_text, st.text(st.characters(codec=None, categories=None), max_size=60), min_size=1, max_size=5))
def test_write_xml_tags_round_trip_through_pyosmium(tmp_path_factory, tags):
    data = osm.OsmData(nodes={1: (2.35, 48.86), 2: (2.3501, 48.8601)}, node_tags={1: tags},
                       ways={10: ([1, 2], {"highway": "residential", **tags})}, relations={})
    p = tmp_path_factory.mktemp("x") / "t.osm"
    data.write_xml(p)
    nodes, node_tags, ways, _ = osm._parse_raw(p)
    expect = {osm.xml_text(k): osm.xml_text(v) for k, v in tags.items()}
    assert node_tags[1] == expect
    assert ways[10][1] == {"highway": "residential", **expect} or "highway" in tags


# ============================================================================================
# -> tests/test_export_osm.py
# ============================================================================================


@MED
@given(st.dictionaries(tag_text, st.text(st.characters(codec=None, categories=None), max_size=60), min_size=1, max_size=5), any_text)
def test_review_file_tags_and_header_survive_any_text(tmp_path_factory, tags, header):
    assume(len({osm.xml_text(k) for k in tags}) == len(tags))  # keys that XML-clean to one key: one tag
    ways = export_osm.OsmWays(nodes={1: (2.35, 48.86, 3, {}), 2: (2.3501, 48.8601, 0, {})},
                              ways={10: ([1, 2], {"highway": "residential"}, 5)}, name="x.osm")
    new_nodes = {-1: (2.35005, 48.86005, tags)}
    text = export_osm._xml(ways, new_nodes, {10: [1, -1, 2]}, {1, 2}, {1: {"highway": "crossing", **tags}},
                           header=header)
    ET.fromstring(text.encode("utf-8"))  # well formed whatever the header and tags
    p = tmp_path_factory.mktemp("r") / "r.osm"
    p.write_text(text, encoding="utf-8")
    back = export_osm.read_road_ways(p)
    expect = {osm.xml_text(k): osm.xml_text(v) for k, v in tags.items()}
    assert back.nodes[1][3] == {"highway": "crossing", **expect}


_REVIEW_OSM = """<?xml version='1.0' encoding='UTF-8'?>
<osm version="0.6" generator="test">
  <node id="1" version="3" timestamp="2024-05-01T10:00:00Z" lat="48.8600000" lon="2.3500000"/>
  <node id="2" version="1" timestamp="2024-05-01T10:00:00Z" lat="48.8600000" lon="2.3510000"/>
  <way id="10" version="7" timestamp="2024-05-01T10:00:00Z"><nd ref="1"/><nd ref="2"/>
    <tag k="highway" v="residential"/></way>
</osm>
"""


@FEW
@given(st.floats(0, 1), st.floats(0, 1), st.floats(0, 180), st.sampled_from(["default", "road", "linescan"]),
       st.sampled_from(["uncontrolled", "traffic_signals", "signals_junction"]), st.integers(0, 10**9))
def test_review_file_tag_values_fit_osm_255_char_limit(tmp_path_factory, score, cls, bearing, method, control, cid):
    import geopandas as gpd
    from shapely.geometry import Point

    p = tmp_path_factory.mktemp("l") / "l.osm"
    p.write_text(_REVIEW_OSM, encoding="utf-8")
    lon, lat, _ = GEOD.fwd(2.3503, 48.86, 0.0, 3.0)
    cr = gpd.GeoDataFrame({"crossing_id": [cid], "score": [score], "cls_score": [cls],
                           "crossing_bearing_deg": [bearing], "orientation_method": [method],
                           "crossing_control": [control]}, geometry=[Point(lon, lat)], crs=4326)
    text, stats = export_osm.osm_review_xml(cr, export_osm.read_road_ways(p))
    assert stats["nodes_new"] + stats["nodes_tagged"] == 1
    for t in ET.fromstring(text.encode()).iter("tag"):
        assert len(t.get("k")) <= 255 and len(t.get("v")) <= 255, (t.get("k"), len(t.get("v")))


# ============================================================================================
# -> tests/test_errors_imagery.py  (limits.declared_image_size)
# ============================================================================================


@FAST
@given(st.binary(max_size=300))
def test_declared_image_size_never_raises_on_bytes(b):
    for prefix in (b"", b"\x89PNG\r\n\x1a\n", b"\xff\xd8", b"GIF89a", b"BM", b"RIFF\0\0\0\0WEBPVP8X",
                   b"RIFF\0\0\0\0WEBPVP8L", b"RIFF\0\0\0\0WEBPVP8 ", b"II*\x00", b"MM\x00*"):
        out = limits.declared_image_size(prefix + b)
        assert out is None or (len(out) == 2 and all(isinstance(v, int) and v >= 0 for v in out))


@MED
@given(st.integers(1, 300), st.integers(1, 300), st.sampled_from([".png", ".jpg", ".bmp", ".tif", ".webp"]),
       st.floats(0, 1), st.binary(max_size=64))
def test_declared_image_size_of_a_cut_or_padded_image_is_right_or_none(w, h, ext, cut, tail):
    import cv2

    img = np.random.default_rng(w * 7 + h).integers(0, 255, (h, w, 3), dtype=np.uint8)
    data = cv2.imencode(ext, img)[1].tobytes()
    assert limits.declared_image_size(data[:int(cut * len(data))]) in (None, (w, h))
    assert limits.declared_image_size(data + tail) == (w, h)


@FAST
@given(st.binary(max_size=200))
def test_jpeg_eoi_and_osm_sniff_never_raise(b):
    for prefix in (b"", b"\xff\xd8", b"\xff\xd8\xff\xe0"):
        assert isinstance(detect._jpeg_has_eoi(prefix + b), bool)
    sniffed = osm._sniff_osm(b)
    assert sniffed is None or isinstance(sniffed, str)


@SLOW
@given(st.integers(1, 300), st.integers(1, 300),
       st.sampled_from([".png", ".jpg", ".bmp", ".tif", ".webp"]), st.booleans())
def test_declared_image_size_matches_opencv(w, h, ext, gray):
    import cv2

    img = np.random.default_rng(w * 1000 + h).integers(0, 255, (h, w) if gray else (h, w, 3), dtype=np.uint8)
    ok, buf = cv2.imencode(ext, img)
    assert ok
    assert limits.declared_image_size(buf.tobytes()) == (w, h)


@SLOW
@given(st.integers(1, 300), st.integers(1, 300),
       st.sampled_from(["PNG", "JPEG", "GIF", "BMP", "TIFF", "WEBP", "JPEG-progressive", "WEBP-lossless"]),
       st.sampled_from(["RGB", "L", "RGBA", "P"]))
def test_declared_image_size_matches_pillow(w, h, fmt, mode):
    from PIL import Image

    if mode == "RGBA" and fmt.startswith("JPEG"):
        mode = "RGB"
    if mode == "P" and fmt.startswith(("JPEG", "WEBP")):
        mode = "L"
    img = Image.new(mode, (w, h))
    bio = io.BytesIO()
    kw = {}
    if fmt == "JPEG-progressive":
        fmt, kw = "JPEG", {"progressive": True}
    elif fmt == "WEBP-lossless":
        fmt, kw = "WEBP", {"lossless": True}
    img.save(bio, fmt, **kw)
    assert limits.declared_image_size(bio.getvalue()) == (w, h), fmt


# ============================================================================================
# -> tests/test_detect.py
# ============================================================================================


@FAST
@given(st.integers(1, 3000), st.integers(1, 3000), st.floats(0.02, 1.0), st.sampled_from([0.1, 0.125, 0.25]))
def test_model_size_rounds_to_the_nearest_pixel(w, h, gsd, mg):
    try:
        nw, nh = detect.model_size(w, h, gsd=gsd, model_gsd=mg)
    except Exception as exc:  # too large: an OptionError, never another
        from zebra_gis.errors import OptionError
        assert isinstance(exc, OptionError)
        return
    s = gsd / mg
    if abs(s - 1) < 1e-6:
        assert (nw, nh) == (w, h)
    else:
        assert nw >= 1 and nh >= 1
        assert abs(nw - w * s) <= 0.5 + 1e-9 or nw == 1
        assert abs(nh - h * s) <= 0.5 + 1e-9 or nh == 1


json_values = st.recursive(st.one_of(st.none(), st.booleans(), st.integers(), st.floats(), st.text()),
                           lambda c: st.lists(c, max_size=3) | st.dictionaries(st.text(max_size=3), c, max_size=3),
                           max_leaves=5)


@FEW
@example(float("inf"))
@example(10**400)
@given(json_values)
def test_model_metadata_checks_raise_only_zebra_gis_errors(v):
    from zebra_gis.errors import ZebraGisError

    for check in (detect._check_tta, lambda x: detect._md_number({"stride": x}, "stride", 16, "m.onnx", low=1.0,
                                                                   high=64.0)):
        try:
            check(v)
        except ZebraGisError:
            pass


@FAST
@given(st.floats(-1e6, 1e6))
def test_geojson_angle_is_in_0_180(v):
    a = detect._angle(v)
    assert 0.0 <= a < 180.0 and math.copysign(1.0, a) == 1.0
    assert _udiff(a, v) <= 0.0005 + 1e-9


@FEW
@example(0.0, 180.0004)
@given(st.floats(0, 180), st.floats(0, 180))
def test_geojson_skew_is_in_its_documented_range(stripe, crossing):
    k = detect._skew(stripe, crossing)
    assert -90.0 < k <= 90.0


@FAST
@given(st.floats(0, 180), st.floats(-89.9, 89.9))
def test_geojson_skew_of_a_known_offset(stripe, x):
    assert detect._skew(stripe, stripe + 90.0 + x) == pytest.approx(x, abs=1.5e-3)


@FAST
@given(st.integers(1, 400), st.integers(1, 400), st.floats(1.0001, 4.0))
def test_model_size_upsample_round_trip(w, h, s):
    mg = 0.125
    nw, nh = detect.model_size(w, h, gsd=mg * s, model_gsd=mg)
    assert detect.model_size(nw, nh, gsd=mg, model_gsd=mg * s) == (w, h)


@MED
@given(st.integers(1, 200), st.integers(1, 200), st.floats(0.03, 0.5), st.sampled_from([1, 3]))
def test_to_model_resolution_scale_factors(w, h, gsd, c):
    img = np.zeros((h, w, c) if c == 3 else (h, w), np.uint8)
    out, sx, sy = detect.to_model_resolution(img, gsd, 0.125)
    nh, nw = out.shape[:2]
    assert (nw, nh) == detect.model_size(w, h, gsd=gsd, model_gsd=0.125)
    assert sx == pytest.approx(nw / w) and sy == pytest.approx(nh / h)
    assert out.ndim == img.ndim and out.dtype == img.dtype
    # the corners map onto the corners
    assert nw / sx == pytest.approx(w) and nh / sy == pytest.approx(h)


masks = st.integers(0, 2**31 - 1).map(lambda seed: np.random.default_rng(seed))


@MED
@given(masks, st.integers(8, 40), st.integers(8, 40), st.floats(0.2, 0.8))
def test_mask_to_boxes_cover_their_components(rng, h, w, thr):
    import cv2

    prob = rng.random((h, w))
    prob = cv2.GaussianBlur(prob, (0, 0), 1.5)
    prob = (prob - prob.min()) / max(np.ptp(prob), 1e-9)
    out = detect.mask_to_boxes(prob, threshold=thr, min_area_px=3)
    n, lab, stats, _ = cv2.connectedComponentsWithStats((prob >= thr).astype(np.uint8), connectivity=8)
    assert len(out) == sum(1 for k in range(1, n) if stats[k, cv2.CC_STAT_AREA] >= 3)
    for corners, score, area in out:
        assert corners.shape == (4, 2)
        assert thr <= score <= 1.0 + 1e-12
        poly = Polygon(corners)
        assert poly.is_valid and poly.area >= area - 1e-6
        # every pixel centre of the component lies in its box (the box's component: the one of that area
        # whose centre is inside it)
        ys, xs = np.nonzero(prob >= thr)
        from shapely import contains_xy
        inside = contains_xy(poly.buffer(1e-3), xs + 0.5, ys + 0.5)
        assert inside.sum() >= area


rect_polys = st.tuples(st.integers(0, 60), st.integers(0, 60), st.integers(1, 20), st.integers(1, 20),
                       st.sampled_from([0, 15, 30, 45, 90])).map(
    lambda t: rotate(box(t[0], t[1], t[0] + t[2], t[1] + t[3]), t[4], origin="centroid"))


@MED
@given(st.lists(rect_polys, max_size=12), st.data())
def test_polygon_nms_invariants(polys, data):
    scores = np.array(data.draw(st.lists(st.floats(0, 1), min_size=len(polys), max_size=len(polys))))
    keep = detect.polygon_nms(polys, scores)
    assert len(set(keep)) == len(keep) and all(0 <= i < len(polys) for i in keep)
    assert list(scores[keep]) == sorted(scores[keep], reverse=True)
    # idempotent: NMS of the survivors keeps them all
    sub = [polys[i] for i in keep]
    assert detect.polygon_nms(sub, scores[keep]) == list(range(len(keep)))
    # every dropped polygon is suppressed by a kept one at least as good
    for i in set(range(len(polys))) - set(keep):
        assert any(scores[j] >= scores[i] and detect.polygon_nms([polys[j], polys[i]], np.array([1.0, 0.0])) == [0]
                   for j in keep)
    # translation invariance
    moved = [translate(p, 1000.0, -500.0) for p in polys]
    assert detect.polygon_nms(moved, scores) == keep


@MED
@given(st.lists(rect_polys, max_size=10), st.randoms())
def test_polygon_nms_equal_scores_keep_a_maximal_set(polys, r):
    perm = list(range(len(polys)))
    r.shuffle(perm)
    shuffled = [polys[i] for i in perm]
    keep = detect.polygon_nms(shuffled, np.ones(len(polys)))
    assert keep == sorted(keep)  # ties: input order
    kept = [shuffled[i] for i in keep]
    for i in set(range(len(polys))) - set(keep):  # maximal: each dropped one clashes with a kept one
        assert any(detect.polygon_nms([k, shuffled[i]], np.ones(2)) == [0] for k in kept)


# ============================================================================================
# -> tests/test_evaluate.py
# ============================================================================================


@MED
@given(st.lists(rect_polys, max_size=8), st.lists(rect_polys, max_size=8), st.data())
def test_match_detections_invariants(preds, truths, data):
    scores = data.draw(st.lists(st.floats(0, 1), min_size=len(preds), max_size=len(preds)))
    # gsd 0.0937: the 1.5 m centre tolerance (16.008 px) is no distance of this integer grid, so float
    # rounding at the boundary cannot flip a match
    m = evaluate.match_detections(preds, scores, truths, gsd=0.0937)
    matched = [j for j in m["match"] if j >= 0]
    assert len(matched) == len(set(matched)) == m["n_tp"] <= min(len(preds), len(truths))
    assert list(m["tp"]) == [j >= 0 for j in m["match"]]
    assert sorted(matched + m["missed"]) == list(range(len(truths)))
    for k in ("precision", "recall", "f1"):
        assert 0.0 <= m[k] <= 1.0
    ok = ~np.isnan(m["iou"])
    assert np.all((m["iou"][ok] >= 0) & (m["iou"][ok] <= 1 + 1e-12))
    assert np.array_equal(ok, m["tp"])
    assert np.all(m["center_error_m"][ok] >= 0)
    # translation and (coordinates x2, gsd /2) scale invariance
    moved = evaluate.match_detections([translate(p, 512, 256) for p in preds], scores,
                                      [translate(t, 512, 256) for t in truths], gsd=0.0937)
    assert np.array_equal(moved["match"], m["match"])
    big = evaluate.match_detections([scale(p, 2, 2, origin=(0, 0)) for p in preds], scores,
                                    [scale(t, 2, 2, origin=(0, 0)) for t in truths], gsd=0.04685)
    assert np.array_equal(big["match"], m["match"])


@MED
@given(st.lists(rect_polys, min_size=1, max_size=8, unique_by=lambda p: p.wkt))
def test_match_detections_self_match_is_perfect(polys):
    # distinct polygons matched against themselves: every one is a TP
    m = evaluate.match_detections(polys, np.linspace(1, 0.5, len(polys)), polys, gsd=0.1)
    assert m["n_tp"] == len(polys) and m["precision"] == m["recall"] == 1.0


tp_lists = st.lists(st.tuples(st.floats(0, 1), st.booleans()), max_size=30)


@FAST
@given(tp_lists, st.integers(0, 5))
def test_average_precision_bounds_and_monotone_in_a_top_tp(dets, extra_truth):
    scores = [s for s, _ in dets]
    tp = [t for _, t in dets]
    n_truth = sum(tp) + extra_truth
    assume(n_truth > 0)  # no truth: 1.0 without detections, else 0.0 (documented)
    ap = evaluate.average_precision(scores, tp, n_truth)
    assert 0.0 <= ap <= 1.0 + 1e-12
    # one more true positive, scored above all others (and its truth counted): AP does not fall
    ap2 = evaluate.average_precision([2.0] + scores, [True] + tp, n_truth + 1)
    assert ap2 >= ap - 1e-12
    # turning the truth an FP missed into a detected one does not lower AP either
    if extra_truth:
        ap3 = evaluate.average_precision([2.0] + scores, [True] + tp, n_truth)
        assert ap3 >= ap - 1e-12
    # a false positive at the bottom changes nothing; one at the top does not raise AP
    assert evaluate.average_precision(scores + [-1.0], tp + [False], n_truth) == pytest.approx(ap)
    assert evaluate.average_precision([2.0] + scores, [False] + tp, n_truth) <= ap + 1e-12
    if n_truth and tp and all(tp) and sum(tp) == n_truth:
        assert ap == pytest.approx(1.0)


@FAST
@given(st.lists(st.tuples(st.floats(0, 1), st.booleans()), max_size=30, unique_by=lambda t: t[0]), st.randoms())
def test_average_precision_ignores_input_order_for_distinct_scores(dets, r):
    n_truth = sum(t for _, t in dets) + 1
    shuffled = list(dets)
    r.shuffle(shuffled)
    a = evaluate.average_precision([s for s, _ in dets], [t for _, t in dets], n_truth)
    b = evaluate.average_precision([s for s, _ in shuffled], [t for _, t in shuffled], n_truth)
    assert a == pytest.approx(b)


@FAST
@given(rect_polys, st.floats(0, 360))
def test_axis_angle_rotation_equivariance(p, theta):
    a, long, short = evaluate.axis_angle_deg(p)
    assert 0 <= a < 180 and long >= short >= 0
    # shapely rotates counter-clockwise in x-right/y-up, i.e. clockwise in the image frame (y down)
    a2, long2, short2 = evaluate.axis_angle_deg(rotate(p, theta, origin="centroid"))
    assert long2 == pytest.approx(long, rel=1e-6) and short2 == pytest.approx(short, rel=1e-6, abs=1e-9)
    if long > short * (1 + 1e-6):
        assert _udiff(a2, a + theta) < 1e-4 or _udiff(a2, a - theta) < 1e-4


# ============================================================================================
# -> tests/test_orientation.py  (continued: needs benchmarks/_crossing_patterns, which that file imports already)
# ============================================================================================



@settings(deadline=None, max_examples=15)
@given(st.floats(0.0, 179.99), st.floats(0.05, 0.30), st.integers(0, 10_000), st.sampled_from(["flip", "rot90"]))
def test_orientation_is_equivariant_under_flips_and_quarter_turns(angle, gsd, seed, op):
    spec = random_spec(np.random.default_rng(seed), angle=angle, gsd=gsd)
    img, info = render_crossing(spec, "clean", seed=seed)
    h, w = img.shape[:2]
    fp = np.asarray(info["bbox_px"].exterior.coords, float)[:-1]
    a = estimate_orientation(img, gsd=gsd, footprint=Polygon(fp)).stripe_angle_deg
    if op == "flip":  # mirror left-right: (c, r) -> (w - c, r); angles a -> 180 - a
        img2, fp2, expect = np.ascontiguousarray(img[:, ::-1]), np.column_stack([w - fp[:, 0], fp[:, 1]]), 180.0 - a
    else:  # np.rot90 (a quarter turn anticlockwise): (c, r) -> (r, w - c); angles a -> a - 90
        img2, fp2, expect = np.ascontiguousarray(np.rot90(img)), np.column_stack([fp[:, 1], w - fp[:, 0]]), a - 90.0
    b = estimate_orientation(img2, gsd=gsd, footprint=Polygon(fp2)).stripe_angle_deg
    assert _udiff(b, expect) < 0.5


# ============================================================================================
# -> tests/test_evaluate.py  (continued: matching under reordering, extra false positives, AP of matches)
# ============================================================================================

# float rectangles (no integer-grid ties between IoUs or centre distances), pixel coordinates
float_rects = st.tuples(st.floats(0, 80), st.floats(0, 80), st.floats(2, 25), st.floats(2, 25),
                        st.floats(0, 180)).map(
    lambda t: rotate(box(t[0], t[1], t[0] + t[2], t[1] + t[3]), t[4], origin="centroid"))


def _distinct_scores(data, n: int) -> list[float]:
    return data.draw(st.lists(st.floats(0, 1), min_size=n, max_size=n, unique=True))


@settings(FEW, max_examples=30)
@given(st.lists(float_rects, max_size=8), st.lists(float_rects, max_size=8, unique_by=lambda p: p.wkt), st.data())
def test_match_detections_ignores_input_order_for_distinct_scores(preds, truths, data):
    # distinct truths: two identical ones tie on IoU and centre distance, and either is the match
    scores = _distinct_scores(data, len(preds))
    m = evaluate.match_detections(preds, scores, truths, gsd=0.1)
    pp = data.draw(st.permutations(range(len(preds))))
    tt = data.draw(st.permutations(range(len(truths))))
    m2 = evaluate.match_detections([preds[i] for i in pp], [scores[i] for i in pp], [truths[j] for j in tt], gsd=0.1)
    # detection pp[k] is detection k of m2; truth tt[j] is truth j of m2
    back = [tt[j] if j >= 0 else -1 for j in m2["match"]]
    assert [back[pp.index(i)] for i in range(len(preds))] == list(m["match"])
    assert (m2["n_tp"], m2["precision"], m2["recall"]) == (m["n_tp"], m["precision"], m["recall"])


@FEW
@given(st.lists(float_rects, max_size=8), st.lists(float_rects, max_size=8), st.data(), st.floats(-1, 2))
def test_a_far_false_positive_never_raises_precision_or_recall(preds, truths, data, s):
    scores = data.draw(st.lists(st.floats(0, 1), min_size=len(preds), max_size=len(preds)))
    m = evaluate.match_detections(preds, scores, truths, gsd=0.1)
    far = translate(box(0, 0, 10, 10), 5000, 5000)  # 500 m from every truth
    k = data.draw(st.integers(0, len(preds)))
    m2 = evaluate.match_detections(preds[:k] + [far] + preds[k:], scores[:k] + [s] + scores[k:], truths, gsd=0.1)
    assert m2["recall"] == m["recall"] and m2["n_tp"] == m["n_tp"]
    assert m2["precision"] <= m["precision"]
    assert not m2["tp"][k] and list(np.delete(m2["match"], k)) == list(m["match"])


@FEW
@given(st.lists(float_rects, min_size=1, max_size=8), st.data())
def test_average_precision_of_matched_detections(truths, data):
    # perfect detections (the truths themselves, any distinct scores): AP@0.5 is 1
    scores = _distinct_scores(data, len(truths))
    iou05 = evaluate.match_detections(truths, scores, truths, gsd=0.1, iou_threshold=0.5, center_tol_m=0.0)
    # self-matching can still pair a truth with an overlapping twin of IoU >= 0.5; all are TPs anyway
    assert iou05["n_tp"] == len(truths)
    assert evaluate.average_precision(scores, iou05["tp"], len(truths)) == pytest.approx(1.0)
    # add false positives far away; AP in [0, 1], and removing the lowest-scored FP never lowers it
    n_fp = data.draw(st.integers(1, 5))
    fps = [translate(box(0, 0, 5, 5), 3000 + 20 * i, 3000) for i in range(n_fp)]
    fs = data.draw(st.lists(st.floats(0, 1), min_size=n_fp, max_size=n_fp))
    allp, alls = list(truths) + fps, list(scores) + fs
    m = evaluate.match_detections(allp, alls, truths, gsd=0.1, iou_threshold=0.5, center_tol_m=0.0)
    ap = evaluate.average_precision(alls, m["tp"], len(truths))
    assert 0.0 <= ap <= 1.0 + 1e-12
    fp_idx = [i for i in range(len(allp)) if not m["tp"][i]]
    low = min(fp_idx, key=lambda i: (alls[i], -i))  # the last among equal lowest scores (ties: input order)
    keep = [i for i in range(len(allp)) if i != low]
    ap2 = evaluate.average_precision([alls[i] for i in keep], m["tp"][keep], len(truths))
    assert ap2 >= ap - 1e-12


# ============================================================================================
# -> tests/test_detect.py  (continued: NMS overlap bound and order invariance; tiled probability)
# ============================================================================================


@FEW
@given(st.lists(float_rects, max_size=12), st.data(), st.floats(0.05, 0.9), st.floats(0.3, 1.0))
def test_polygon_nms_survivors_never_clash_and_ignore_input_order(polys, data, thr, cont):
    scores = np.array(_distinct_scores(data, len(polys)))
    keep = detect.polygon_nms(polys, scores, iou_threshold=thr, containment=cont)
    for a in range(len(keep)):
        for b in range(a + 1, len(keep)):
            pa, pb = polys[keep[a]], polys[keep[b]]
            inter = pa.intersection(pb).area
            assert inter / (pa.area + pb.area - inter) < thr
            assert inter / min(pa.area, pb.area) < cont
    perm = data.draw(st.permutations(range(len(polys))))
    keep2 = detect.polygon_nms([polys[i] for i in perm], scores[perm], iou_threshold=thr, containment=cont)
    assert [perm[i] for i in keep2] == keep


class _RedModel:
    """A stand-in for the ONNX detector: probability = red channel / 255, pixel by pixel."""

    def run(self, batch: np.ndarray) -> np.ndarray:
        return (batch[:, :1] / 255.0).astype(np.float32)


def _fake_detector(*, tile: int, single: int, overlap: int, tta: int = 1) -> detect.Detector:
    d = object.__new__(detect.Detector)
    d.model, d.metadata, d.gsd = _RedModel(), {}, 0.125
    d.score_threshold = d.score_threshold_verified = d.mask_threshold = 0.5
    d.min_area_m2, d.stride = 0.25, 16
    d.tile_size, d.single_tile_max, d.overlap, d.batch_size, d.tta = tile, single, overlap, 3, tta
    return d


@TINY
@given(st.integers(100, 700), st.integers(100, 700),
       st.lists(st.tuples(st.floats(0, 1), st.floats(0, 1), st.integers(6, 40), st.integers(6, 40),
                          st.floats(0, 180)), min_size=1, max_size=6),
       st.sampled_from([(128, 32), (160, 64), (256, 64), (256, 0)]), st.sampled_from([1, 8]))
def test_tiled_detection_finds_the_footprints_of_one_pass(w, h, shapes, tiling, tta):
    img = np.zeros((h, w, 3), np.uint8)
    for fx, fy, bw, bh, ang in shapes:
        cx, cy = 20 + fx * (w - 40), 20 + fy * (h - 40)
        pts = cv2.boxPoints(((cx, cy), (bw, bh), ang)).astype(np.int32)
        cv2.fillPoly(img, [pts], (255, 0, 0))
    one = _fake_detector(tile=1024, single=1024, overlap=64).detect_chip(img, gsd=0.125)
    tile, overlap = tiling
    tiled = _fake_detector(tile=tile, single=tile, overlap=overlap, tta=tta).detect_chip(img, gsd=0.125)
    assert len(tiled) == len(one) >= 1
    key = lambda d: (round(d.center_px[0], 3), round(d.center_px[1], 3))  # noqa: E731
    for a, b in zip(sorted(one, key=key), sorted(tiled, key=key), strict=True):
        assert Polygon(a.polygon_px).symmetric_difference(Polygon(b.polygon_px)).area < 1e-3
        assert a.score == pytest.approx(b.score, abs=1e-5) and a.area_m2 == b.area_m2


@TINY
@given(st.sampled_from([64, 128, 192]), st.integers(-80, 260), st.integers(130, 300), st.integers(130, 300))
@example(128, -16, 300, 300)  # a probability map of -2.8e7 (gaps between tiles, negative weights) before
@example(128, 128, 300, 300)  # ValueError: range() arg 3 must not be zero before
def test_tile_overlap_is_checked_and_every_pixel_is_covered(tile, overlap, w, h):
    if not 0 <= overlap < tile:
        with pytest.raises(OptionError, match="overlap"):
            detect.Detector.from_package(threads=1, tile_size=tile, overlap=overlap)
        return
    assert detect.Detector.from_package(threads=1, tile_size=tile, overlap=overlap).overlap == overlap
    red = np.full((h, w, 3), 255, np.uint8)
    p = _fake_detector(tile=tile, single=tile, overlap=overlap).probability(red)
    assert p.shape == (h, w) and np.allclose(p, 1.0, atol=1e-5)


# ============================================================================================
# -> tests/test_conflate.py
# ============================================================================================

UTM = "EPSG:32633"
UX, UY = 500_000.0, 5_800_000.0
scene_pts = st.lists(st.tuples(st.floats(0, 60), st.floats(0, 60), st.floats(0, 179.9)), max_size=8)


def _points(rows, column: str) -> gpd.GeoDataFrame:
    return gpd.GeoDataFrame({column: [b for _, _, b in rows]}, geometry=[Point(UX + x, UY + y) for x, y, _ in rows],
                            crs=UTM)


@TINY
@given(scene_pts, scene_pts, st.floats(0, 8), st.floats(0, 10), st.floats(0, 90), st.data())
def test_conflation_rule_and_row_order(dets, osms, near, extra, tol, data):
    det = _points(dets, "crossing_bearing_deg")
    osm = _points(osms, "bearing_deg").assign(osm_id=np.arange(100, 100 + len(osms)))
    far = near + extra
    d, o = conflate.conflate_with_osm(det, osm, near_m=near, far_m=far, bearing_tol_deg=tol)
    dist = np.array([[math.hypot(a[0] - b[0], a[1] - b[1]) for b in osms] for a in dets]).reshape(len(dets), len(osms))
    for i in range(len(dets)):
        mapped = d["osm_status"].iloc[i] == "mapped"
        j = int(d["osm_match_id"].iloc[i]) - 100
        assert mapped == (j >= 0)
        if mapped:  # the rule: within near_m, or within far_m with agreeing bearings
            agree = geo.angle_diff_undirected(dets[i][2], osms[j][2]) <= tol
            assert dist[i, j] <= near + 1e-9 or (dist[i, j] <= far + 1e-9 and agree)
        if len(osms) and dist[i].min() < near - 1e-9:  # a crossing within near_m: never "new"
            assert mapped
    counts = np.bincount([int(v) - 100 for v in d["osm_match_id"] if v >= 0], minlength=len(osms))
    assert list(o["match_count"]) == list(counts) and list(o["seen"]) == list(counts > 0)
    # row order of either input changes nothing but the order (no ties: with two pairs at the same
    # distance, either optimal assignment may come out)
    ds = np.sort(dist.ravel())
    assume(len(ds) < 2 or np.diff(ds).min() > 1e-6)
    pd_, po = data.draw(st.permutations(range(len(dets)))), data.draw(st.permutations(range(len(osms))))
    d2, o2 = conflate.conflate_with_osm(det.iloc[pd_], osm.iloc[po], near_m=near, far_m=far, bearing_tol_deg=tol)
    assert (d2.sort_index()["osm_match_id"] == d["osm_match_id"]).all()
    assert (o2.sort_index()["match_count"] == o["match_count"]).all()


# ============================================================================================
# -> tests/test_blocks.py and tests/test_verify.py  (a jittered street grid in UTM metres)
# ============================================================================================


def _grid_roads(nx_: int, ny: int, jit: list[float], widths: list[float], rev: bool = False) -> gpd.GeoDataFrame:
    """A street grid: nx_ north-south and ny east-west streets ~50 m apart, ends jittered."""
    lines, ws = [], []
    for k in range(nx_):
        x = UX + 50.0 * k + jit[k % len(jit)]
        lines.append(LineString([(x, UY - 20), (x + jit[(k + 1) % len(jit)], UY + 50.0 * (ny - 1) + 20)]))
    for k in range(ny):
        y = UY + 50.0 * k + jit[(k + 2) % len(jit)]
        lines.append(LineString([(UX - 20, y), (UX + 50.0 * (nx_ - 1) + 20, y + jit[(k + 3) % len(jit)])]))
    ws = [widths[k % len(widths)] for k in range(len(lines))]
    if rev:
        lines = [LineString(list(g.coords)[::-1]) for g in lines]
    return gpd.GeoDataFrame({"highway": ["residential"] * len(lines), "width_m": ws, "edge_id": range(len(lines))},
                            geometry=lines, crs=UTM)


grids = st.tuples(st.integers(2, 4), st.integers(2, 4), st.lists(st.floats(-6, 6), min_size=1, max_size=5),
                  st.lists(st.floats(3, 14), min_size=1, max_size=3))


@SCENE
@given(grids, st.data())
def test_blocks_are_disjoint_off_the_carriageway_and_ignore_road_order(g, data):
    roads = _grid_roads(*g)
    b = blocks.blocks_from_roads(roads)
    geoms = list(b.geometry)
    assert len(geoms) == (g[0] - 1) * (g[1] - 1)
    for i in range(len(geoms)):
        for j in range(i + 1, len(geoms)):
            assert geoms[i].intersection(geoms[j]).area < 1e-6
    hull = roads.geometry.union_all().convex_hull
    assert b.area.sum() <= hull.area + 1e-6
    assert shapely.union_all(geoms).intersection(blocks.carriageway(roads)).area < 1e-6
    perm = data.draw(st.permutations(range(len(roads))))
    b2 = blocks.blocks_from_roads(roads.iloc[perm])
    assert np.allclose(sorted(b2["area_m2"]), sorted(b["area_m2"]))


def _verified(roads, blks, pts, **kw):
    res = verify.verify_location(pts, blocks=blks, roads=roads, **kw)
    return res[["loc_valid", "loc_rule", "n_blocks_near", "on_street"]].reset_index(drop=True)


def _transform_gdf(gdf, f):
    return gdf.set_geometry(gdf.geometry.apply(f))


@SCENE
@given(grids, st.lists(st.tuples(st.floats(-15, 165), st.floats(-15, 165)), min_size=1, max_size=6),
       st.floats(-300, 300), st.floats(-300, 300), st.floats(0, 360), st.data())
def test_location_check_invariances(g, xy, dx, dy, theta, data):
    roads = _grid_roads(*g)
    blks = blocks.blocks_from_roads(roads)
    pts = gpd.GeoDataFrame(geometry=[Point(UX + x, UY + y) for x, y in xy], crs=UTM)
    base = _verified(roads, blks, pts)
    # block order
    perm = data.draw(st.permutations(range(len(blks))))
    pd.testing.assert_frame_equal(_verified(roads, blks.iloc[perm], pts), base)
    # line directions
    pd.testing.assert_frame_equal(_verified(_grid_roads(*g, rev=True), blks, pts), base)
    # the whole scene moved and turned (metres in the same UTM zone)
    c = (UX + 75.0, UY + 75.0)

    def f(geom):
        return translate(rotate(geom, theta, origin=c), dx, dy)

    moved = _verified(_transform_gdf(roads, f), _transform_gdf(blks, f), _transform_gdf(pts, f))
    pd.testing.assert_frame_equal(moved, base)


# ============================================================================================
# -> tests/test_training.py  (augmentation moves image and labels together; YOLO-seg labels round trip)
# ============================================================================================


def _turn(theta_deg: float, flip: bool, center: tuple[float, float], out: int) -> np.ndarray:
    """The matrix of geometric_matrix for a given rotation, flip and scale 1."""
    cfg = augment.AugmentConfig(rotate=True, flip=True, scale=0.0)

    class _Fixed:  # what geometric_matrix draws: the angle (0-360), then the flip coin
        def uniform(self, lo, hi):
            return theta_deg

        def random(self):
            return 0.0 if flip else 1.0

    return augment.geometric_matrix(_Fixed(), center, out, cfg)


@FEW
@given(st.integers(0, 3), st.booleans(), st.integers(8, 40), st.integers(8, 40), st.data())
def test_quarter_turns_and_flips_move_labels_with_their_pixels(k, flip, w, h, data):
    # a quarter turn or a flip about the image centre maps pixels exactly: image and labels
    # transformed together still agree pixel for pixel
    n = max(w, h)
    img = np.zeros((n, n, 3), np.uint8)
    x0, y0 = data.draw(st.integers(0, n - 4)), data.draw(st.integers(0, n - 4))
    x1, y1 = data.draw(st.integers(x0 + 2, n)), data.draw(st.integers(y0 + 2, n))
    poly = np.array([[x0, y0], [x1, y0], [x1, y1], [x0, y1]], float)
    mask = data_mod.rasterise([poly], (n, n))
    img[mask > 0] = 255
    m = _turn(90.0 * k, flip, (n / 2, n / 2), n)
    out_img, out_mask = augment.warp_sample(img, mask, m, n)
    moved = data_mod.rasterise([augment.transform_points(poly, m)], (n, n))
    assert np.array_equal(out_mask, moved) and np.array_equal(out_img[..., 0], moved)


@FEW
@given(st.floats(0, 360), st.booleans(), st.floats(0.8, 1.25), st.integers(12, 40), st.integers(12, 40),
       st.floats(0, 180))
def test_any_rotation_keeps_each_label_on_its_painted_pixels(theta, flip, s, bw, bh, ang):
    n, out = 128, 96
    cx, cy = 64.0, 64.0
    poly = cv2.boxPoints(((cx, cy), (bw, bh), ang)).astype(float)
    mask = data_mod.rasterise([poly], (n, n))
    img = np.zeros((n, n, 3), np.uint8)
    img[mask > 0] = (255, 255, 255)
    m = _turn(theta, flip, (cx, cy), out)
    m[:, :2] *= s
    m[:, 2] = out / 2 - m[:, :2] @ np.array([cx, cy])
    out_img, _ = augment.warp_sample(img, None, m, out)
    lab = augment.transform_points(poly, m)
    inside = data_mod.rasterise([lab], (out, out)) > 0
    painted = out_img[..., 0] > 127
    # they differ at most along the label's outline (bilinear edges), by under a pixel per outline pixel
    assert (inside ^ painted).sum() <= Polygon(lab).length + 4
    # the label's centre lands on painted pixels
    c = lab.mean(axis=0)
    assert painted[int(c[1]), int(c[0])]


@settings(FEW, max_examples=30)
@given(st.lists(st.tuples(st.floats(-8, 40), st.floats(-8, 40)), min_size=3, max_size=7),
       st.integers(0, 30), st.integers(0, 30), st.integers(1, 12), st.integers(1, 12))
@example([(0.0, 0.0), (2.0, 0.0), (2.0, 2.0), (0.0, 2.0)], 0, 0, 2, 2)  # filled 9 pixels before (cv2.fillPoly)
def test_rasterise_fills_the_pixels_whose_centre_is_inside(pts, x0, y0, bw, bh):
    # a box on the pixel grid fills exactly its pixels (a 2 x 2 square filled 3 x 3 with cv2.fillPoly)
    grid_box = np.array([[x0, y0], [x0 + bw, y0], [x0 + bw, y0 + bh], [x0, y0 + bh]], float)
    assert (data_mod.rasterise([grid_box], (32, 32)) > 0).sum() == min(bw, 32 - x0) * min(bh, 32 - y0)
    # any polygon: the pixels whose centre it contains (away from its outline, where the rule decides)
    p = np.array(pts)
    poly = Polygon(p)
    assume(poly.is_valid and poly.area > 1)
    m = data_mod.rasterise([p], (32, 32)) > 0
    yy, xx = np.mgrid[0:32, 0:32] + 0.5
    inside = shapely.contains_xy(poly, xx, yy)
    far = shapely.distance(poly.boundary, shapely.points(xx, yy)) > 1e-9
    assert np.array_equal(m[far], inside[far])


yolo_polys = st.lists(st.tuples(st.integers(0, 3), st.lists(st.tuples(st.floats(0, 256), st.floats(0, 256)),
                                                             min_size=3, max_size=8)), max_size=6)


@FEW
@given(yolo_polys, st.sampled_from([64, 256, 1000]))
def test_yolo_seg_labels_round_trip(tmp_path_factory, labels, size):
    labels = [(c, np.array(p) * size / 256.0) for c, p in labels]
    path = tmp_path_factory.mktemp("yolo") / "a.txt"
    path.write_text("\n".join(_yolo_lines(labels, size)) + "\n", encoding="utf-8")
    back = data_mod.read_yolo_labels(path, size, size)
    assert [c for c, _ in back] == [c for c, _ in labels]
    for (_, a), (_, b) in zip(labels, back, strict=True):
        assert np.abs(a - b).max() <= 5e-7 * size + 1e-9


# ============================================================================================
# -> tests/test_atomic.py  (a failing writer never leaves the target half-written)
# ============================================================================================

_FAILURES = [OSError("disk full"), RuntimeError("torch"), ValueError("bug"), KeyboardInterrupt()]


def _files(folder: Path) -> dict[str, bytes]:
    return {p.name: p.read_bytes() for p in folder.iterdir()}


@FEW
@given(st.one_of(st.none(), st.binary(max_size=64)), st.binary(max_size=64), st.integers(0, 64),
       st.sampled_from(range(len(_FAILURES))), st.booleans())
def test_write_atomically_never_leaves_a_half_written_target(tmp_path_factory, old, new, cut, fail, fails):
    folder = tmp_path_factory.mktemp("atomic")
    target = folder / "out.json"
    if old is not None:
        target.write_bytes(old)
    before = _files(folder)
    exc = _FAILURES[fail]

    def write(tmp: Path) -> None:
        tmp.write_bytes(new[:cut])
        if fails:
            raise exc
        tmp.write_bytes(new)

    if not fails:
        atomic.write_atomically(target, write)
        assert _files(folder) == {"out.json": new}
        return
    with pytest.raises(OutputError if isinstance(exc, OSError) else type(exc)):
        atomic.write_atomically(target, write, errors=(OSError,))
    assert _files(folder) == before


@FEW
@given(st.lists(st.tuples(st.one_of(st.none(), st.binary(max_size=16)), st.binary(max_size=16)), min_size=1,
                max_size=4), st.integers(0, 4), st.sampled_from(range(len(_FAILURES))), st.booleans())
def test_write_together_and_write_both_are_all_or_nothing(tmp_path_factory, files, at, fail, sidecar):
    # file ``at`` fails (none when at == len(files)); its writer may leave a -journal beside its temporary
    folder = tmp_path_factory.mktemp("together")
    paths = [folder / f"f{k}.gpkg" for k in range(len(files))]
    for p, (old, _) in zip(paths, files, strict=True):
        if old is not None:
            p.write_bytes(old)
    before = _files(folder)
    exc = _FAILURES[fail]

    def writer(k: int):
        def write(tmp: Path) -> None:
            tmp.write_bytes(files[k][1][:3])
            if sidecar:
                Path(str(tmp) + "-journal").write_bytes(b"j")
            if k == at:
                raise exc
            tmp.write_bytes(files[k][1])
            if sidecar:
                Path(str(tmp) + "-journal").unlink()
        return write

    outputs = [(p, writer(k), (OSError,)) for k, p in enumerate(paths)]
    if at >= len(files):
        atomic.write_together(outputs, folder=folder)
        assert _files(folder) == {p.name: new for p, (_, new) in zip(paths, files, strict=True)}
    else:
        with pytest.raises(OutputError if isinstance(exc, OSError) else type(exc)):
            atomic.write_together(outputs, folder=folder)
        assert _files(folder) == before
    if len(files) >= 2:  # the pair: second staged, then first written (atomically), then second moved
        folder2 = tmp_path_factory.mktemp("both")
        first, second = folder2 / "a.gpkg", folder2 / "b.graphml"
        first.write_bytes(b"old a")
        second.write_bytes(b"old b")
        fail_first = at == 0

        def write_first() -> str:
            if fail_first:
                raise exc
            first.write_bytes(b"new a")
            return "done"

        def write_second(tmp: Path) -> None:
            tmp.write_bytes(b"half")
            if at == 1:
                raise exc
            tmp.write_bytes(b"new b")

        if at not in (0, 1):
            assert atomic.write_both(first, write_first, second, write_second) == "done"
            assert _files(folder2) == {"a.gpkg": b"new a", "b.graphml": b"new b"}
        else:
            with pytest.raises(OutputError if (isinstance(exc, OSError) and at == 1) else type(exc)):
                atomic.write_both(first, write_first, second, write_second)
            assert _files(folder2) == {"a.gpkg": b"old a", "b.graphml": b"old b"}


@SCENE
@given(grids, st.lists(st.tuples(st.floats(0, 150), st.floats(0, 150)), min_size=1, max_size=6),
       st.floats(-300, 300), st.floats(-300, 300), st.data())
def test_links_ignore_block_order_and_move_with_the_scene(g, xy, dx, dy, data):
    roads = _grid_roads(*g)
    blks = blocks.blocks_from_roads(roads)
    pts = gpd.GeoDataFrame(geometry=[Point(UX + x, UY + y) for x, y in xy], crs=UTM)
    res = verify.verify_location(pts, blocks=blks, roads=roads)
    res["crossing_bearing_deg"] = np.nan  # no bearing: each end is its block's nearest kerb point

    def lengths(crossings, b):
        ln = links.links_from_crossings(crossings, b)
        return ln[["crossing_id", "block_a", "block_b", "ends_on_kerb"]].reset_index(drop=True), ln.length_m.to_numpy()

    base, base_len = lengths(res, blks)
    perm = data.draw(st.permutations(range(len(blks))))
    t, t_len = lengths(res, blks.iloc[perm])
    pd.testing.assert_frame_equal(t, base)
    assert np.allclose(t_len, base_len)

    def f(geom):
        return translate(geom, dx, dy)

    t, t_len = lengths(_transform_gdf(res, f), _transform_gdf(blks, f))
    pd.testing.assert_frame_equal(t, base)
    assert np.allclose(t_len, base_len, atol=1e-6)
    assert np.all(base_len >= 0)
