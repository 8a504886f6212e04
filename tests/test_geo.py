"""Tests of zebra_gis.geo: UTM choice, affine round trips, the paper's eq. 1–4, bearings."""

from __future__ import annotations

import math

import geopandas as gpd
import numpy as np
import osmnx as ox
import pytest
import rasterio.transform
import rasterio.warp
from affine import Affine
from hypothesis import given, settings
from hypothesis import strategies as st
from pyproj import CRS, Geod, Proj
from shapely.geometry import Point, box

from zebra_gis import geo

GEOD = Geod(ellps="WGS84")
PARIS = (2.35, 48.85)
POZNAN = (16.93, 52.41)


# -- utm_crs_for ----------------------------------------------------------------------------------
@settings(max_examples=40, deadline=None)
@given(st.floats(-179.99, 179.99), st.floats(-79.9, 83.9))
def test_utm_matches_geopandas_estimate(lon, lat):
    gs = gpd.GeoSeries([Point(lon, lat)], crs=4326)
    assert geo.utm_crs_for(lon, lat) == gs.estimate_utm_crs()


@pytest.mark.parametrize(
    ("lon", "lat", "epsg"),
    [(2.35, 48.85, 32631), (6.0, 48.0, 32631), (6.0001, 48.0, 32632), (3.0, 0.0, 32631),
     (3.0, -1e-4, 32731), (-180.0, 10.0, 32601), (180.0, 10.0, 32660), (24.94, 60.17, 32635),
     (103.85, 1.29, 32648), (0.0, 85.0, 32661), (0.0, -81.0, 32761)],
)
def test_utm_zone_edges(lon, lat, epsg):
    assert geo.utm_crs_for(lon, lat).to_epsg() == epsg


@pytest.mark.parametrize("lonlat", [PARIS, (24.94, 60.17), (7.42, 43.74), (103.85, 1.29), (-58.4, -34.6)])
def test_utm_matches_osmnx_project_gdf(lonlat):
    gdf = gpd.GeoDataFrame(geometry=[Point(*lonlat)], crs=4326)
    assert ox.projection.project_gdf(gdf).crs == geo.utm_crs_for(*lonlat)


# -- affine ---------------------------------------------------------------------------------------
transforms = st.builds(
    lambda x0, y0, sx, sy, theta, shear: (
        Affine.translation(x0, y0) @ Affine.rotation(theta) @ Affine.shear(shear, 0) @ Affine.scale(sx, -sy)
    ),
    st.floats(-1e6, 1e6), st.floats(-1e7, 1e7), st.floats(0.01, 100), st.floats(0.01, 100),
    st.one_of(st.just(0.0), st.floats(-180, 180)), st.one_of(st.just(0.0), st.floats(-20, 20)),
)


@settings(max_examples=200, deadline=None)
@given(transforms, st.lists(st.tuples(st.floats(-1e5, 1e5), st.floats(-1e5, 1e5)), min_size=1, max_size=20))
def test_pixel_world_round_trip(t, pts):
    col = np.array([p[0] for p in pts])
    row = np.array([p[1] for p in pts])
    x, y = geo.pixel_to_world_exact(col, row, t)
    c2, r2 = geo.world_to_pixel_exact(x, y, t)
    assert np.max(np.abs(c2 - col)) < 1e-6
    assert np.max(np.abs(r2 - row)) < 1e-6
    # agrees with affine's own multiplication
    xa, ya = t @ (float(col[0]), float(row[0]))
    assert math.isclose(float(x[0]), xa, rel_tol=0, abs_tol=1e-6 * max(1.0, abs(xa)))
    assert math.isclose(float(y[0]), ya, rel_tol=0, abs_tol=1e-6 * max(1.0, abs(ya)))


def test_the_declared_affine_floor_applies_transforms_with_matmul():
    """The package applies transforms with ``@`` (affine 3; ``*`` is deprecated there), which
    affine 2.4.0 lacks ("unsupported operand type(s) for @: 'Affine' and 'tuple'"; ground_pixel_size
    then returned NaN quietly): the dependency must not admit it (it said affine>=2.4, which a
    system affine 2.4 satisfies in the --system-site-packages venv of docs/qgis.md)."""
    import tomllib
    from pathlib import Path

    from packaging.requirements import Requirement

    meta = tomllib.loads((Path(__file__).resolve().parents[1] / "pyproject.toml").read_text(encoding="utf-8"))
    (req,) = [r for r in map(Requirement, meta["project"]["dependencies"]) if r.name == "affine"]
    assert not req.specifier.contains("2.4.0") and req.specifier.contains("3.0.1"), str(req)
    assert Affine.translation(1.0, 2.0) @ (3.0, 4.0) == (4.0, 6.0)  # the installed one has it


def test_pixel_lonlat_exact_round_trip():
    crs = geo.utm_crs_for(*PARIS)
    cx, cy = geo.transformer(4326, crs).transform(*PARIS)
    t = rasterio.transform.from_origin(cx - 32, cy + 32, 0.1, 0.1)
    lon, lat = geo.pixel_to_lonlat_exact(320, 320, t, crs)
    assert abs(lon - PARIS[0]) < 1e-9 and abs(lat - PARIS[1]) < 1e-9
    c, r = geo.lonlat_to_pixel_exact(lon, lat, t, crs)
    assert abs(c - 320) < 1e-6 and abs(r - 320) < 1e-6


# -- paper equations 1–4 --------------------------------------------------------------------------
@settings(max_examples=50, deadline=None)
@given(st.floats(0, 640), st.floats(0, 480))
def test_paper_equations_inverse(col, row):
    b = (2.34, 48.84, 2.36, 48.86)
    lon, lat = geo.pixel_to_lonlat_paper(col, row, width=640, height=480, bounds_lonlat=b)
    assert b[0] - 1e-12 <= lon <= b[2] + 1e-12 and b[1] - 1e-12 <= lat <= b[3] + 1e-12
    c, r = geo.lonlat_to_pixel_paper(lon, lat, width=640, height=480, bounds_lonlat=b)
    assert abs(c - col) < 1e-6 and abs(r - row) < 1e-6


def test_paper_equations_corners():
    b = (2.0, 48.0, 3.0, 49.0)
    lon, lat = geo.pixel_to_lonlat_paper([0, 100, 50], [0, 200, 100], width=100, height=200, bounds_lonlat=b)
    np.testing.assert_allclose(lon, [2.0, 3.0, 2.5])
    np.testing.assert_allclose(lat, [49.0, 48.0, 48.5])
    with pytest.raises(ValueError):
        geo.pixel_to_lonlat_paper(0, 0, width=0, height=10, bounds_lonlat=b)
    with pytest.raises(ValueError):
        geo.pixel_to_lonlat_paper(0, 0, width=10, height=10, bounds_lonlat=(3, 48, 2, 49))


def _paper_vs_exact(crs, n, gsd_m, lonlat):
    """Max / mean ground distance (m) between the paper's mapping and the exact one.

    The image is north-up in ``crs`` (``gsd_m`` metres, or the equivalent in degrees for
    EPSG:4326), centred on ``lonlat``; its lat/lon bounds are the envelope of its footprint.
    """
    crs = CRS.from_user_input(crs)
    lon0, lat0 = lonlat
    if crs.is_geographic:
        dlat = gsd_m / 111_320.0
        dlon = dlat / math.cos(math.radians(lat0))
        t = rasterio.transform.from_origin(lon0 - n * dlon / 2, lat0 + n * dlat / 2, dlon, dlat)
    else:
        cx, cy = geo.transformer(4326, crs).transform(lon0, lat0)
        t = rasterio.transform.from_origin(cx - n * gsd_m / 2, cy + n * gsd_m / 2, gsd_m, gsd_m)
    bounds = rasterio.warp.transform_bounds(
        crs.to_wkt(), "EPSG:4326", *rasterio.transform.array_bounds(n, n, t), densify_pts=51
    )
    c, r = np.meshgrid(np.linspace(0, n, 81), np.linspace(0, n, 81))
    lon_e, lat_e = geo.pixel_to_lonlat_exact(c, r, t, crs)
    lon_p, lat_p = geo.pixel_to_lonlat_paper(c, r, width=n, height=n, bounds_lonlat=bounds)
    _, _, d = GEOD.inv(lon_e, lat_e, lon_p, lat_p)
    # and the other way (eq. 3–4): exact lon/lat → paper pixel, error in pixels
    c_p, r_p = geo.lonlat_to_pixel_paper(lon_e, lat_e, width=n, height=n, bounds_lonlat=bounds)
    px = np.hypot(c_p - c, r_p - r)
    return float(d.max()), float(d.mean()), float(px.max())


@pytest.mark.parametrize(
    ("name", "crs", "lonlat"),
    [("UTM31N@Paris", 32631, PARIS), ("PL-1992@Poznan", 2180, POZNAN)],
)
def test_paper_vs_exact_projected_grid(name, crs, lonlat, capsys):
    """North-up imagery in a transverse-Mercator grid: the paper's eq. is off by ~L·|sin γ|."""
    x, y = geo.transformer(4326, crs).transform(*lonlat)
    gamma = float(geo.grid_convergence_deg(x, y, crs))
    for n, gsd_m in [(640, 0.1), (5000, 1.0)]:
        side = n * gsd_m
        dmax, dmean, pxmax = _paper_vs_exact(crs, n, gsd_m, lonlat)
        expected = side * abs(math.sin(math.radians(gamma)))
        with capsys.disabled():
            print(f"\n[paper eq.1-4 vs exact] {name} γ={gamma:+.3f}° {n}px@{gsd_m}m ({side:g} m): "
                  f"max {dmax:.3f} m, mean {dmean:.3f} m, inverse max {pxmax:.2f} px "
                  f"(L·|sin γ| = {expected:.3f} m)")
        assert 0.8 * expected < dmax < 1.5 * expected + 0.05
        assert pxmax == pytest.approx(dmax / gsd_m, rel=0.2)


@pytest.mark.parametrize("crs", [4326, 3857])
def test_paper_vs_exact_geographic_and_mercator(crs, capsys):
    """Imagery north-up in lon/lat or Web Mercator: the paper's eq. is (nearly) exact."""
    out = {}
    for n, gsd_m in [(640, 0.1), (5000, 1.0)]:
        dmax, dmean, _ = _paper_vs_exact(crs, n, gsd_m, PARIS)
        out[n] = dmax
        with capsys.disabled():
            print(f"\n[paper eq.1-4 vs exact] EPSG:{crs}@Paris {n}px@{gsd_m}m: "
                  f"max {dmax:.6f} m, mean {dmean:.6f} m")
    if crs == 4326:
        assert out[640] < 1e-6 and out[5000] < 1e-6
    else:  # Mercator y is non-linear in lat: error grows ~ quadratically with size
        assert out[640] < 1e-3
        assert 0.05 < out[5000] < 1.0


def test_paper_vs_exact_utm_on_central_meridian():
    """On the central meridian γ = 0 and only the scale non-linearity is left."""
    dmax_small, _, _ = _paper_vs_exact(32631, 640, 0.1, (3.0, 48.85))
    dmax_big, _, _ = _paper_vs_exact(32631, 5000, 1.0, (3.0, 48.85))
    assert dmax_small < 0.005
    assert dmax_big < 5.0


# -- bearings --------------------------------------------------------------------------------------
@pytest.mark.parametrize("lonlat", [PARIS, (4.2, 48.85), (3.0, 48.85), (2.5, -33.0), (5.9, 70.0)])
def test_grid_convergence_matches_proj_factors(lonlat):
    crs = geo.utm_crs_for(*lonlat)
    x, y = geo.transformer(4326, crs).transform(*lonlat)
    gamma = float(geo.grid_convergence_deg(x, y, crs))
    ref = Proj(crs).get_factors(*lonlat).meridian_convergence
    assert gamma == pytest.approx(ref, abs=1e-6)
    # sign convention: true = grid + γ. A segment pointing to grid north has true bearing γ.
    lon2, lat2 = geo.transformer(crs, 4326).transform(x, y + 100.0)
    assert float(geo.bearing_deg(*lonlat, lon2, lat2)) == pytest.approx(gamma % 360.0, abs=1e-3)


def test_grid_convergence_signs_and_vectorised():
    crs = geo.utm_crs_for(*PARIS)  # CM 3°E
    lons = np.array([1.0, 3.0, 4.9])
    x, y = geo.transformer(4326, crs).transform(lons, np.full(3, 48.85))
    g = geo.grid_convergence_deg(x, y, crs)
    assert g.shape == (3,)
    assert g[0] < -1.0 and abs(g[1]) < 1e-9 and g[2] > 1.0
    assert np.all(geo.grid_convergence_deg([0, 1e5], [0, 1e6], 3857) == pytest.approx(0, abs=1e-9))
    assert np.all(geo.grid_convergence_deg([2.0], [48.0], 4326) == 0)


def test_grid_true_bearing_round_trip():
    crs = geo.utm_crs_for(*PARIS)
    x, y = geo.transformer(4326, crs).transform(*PARIS)
    for grid in [0.0, 45.0, 179.9, 270.0]:
        true = geo.grid_to_true_bearing(grid, x, y, crs)
        assert 0 <= true < 360
        assert float(geo.true_to_grid_bearing(true, x, y, crs)) == pytest.approx(grid, abs=1e-9)
    assert 0 <= float(geo.grid_to_true_bearing(0.1, x, y, crs, undirected_result=True)) < 180


def test_bearing_cardinal():
    lon, lat = PARIS
    b = geo.bearing_deg([lon] * 4, [lat] * 4, [lon, lon + 0.01, lon, lon - 0.01],
                        [lat + 0.01, lat, lat - 0.01, lat])
    np.testing.assert_allclose(b, [0.0, 90.0, 180.0, 270.0], atol=0.01)
    assert np.all((b >= 0) & (b < 360))


@settings(max_examples=200, deadline=None)
@given(st.floats(-1e4, 1e4), st.floats(-1e4, 1e4))
def test_undirected_properties(a, b):
    ua = float(geo.undirected(a))
    assert 0 <= ua < 180
    assert float(geo.undirected(a + 180.0)) == pytest.approx(ua, abs=1e-6) or abs(
        float(geo.undirected(a + 180.0)) - ua
    ) > 180 - 1e-6
    d = float(geo.angle_diff_undirected(a, b))
    assert 0 <= d <= 90
    assert d == pytest.approx(float(geo.angle_diff_undirected(b, a)), abs=1e-9)
    assert float(geo.angle_diff_undirected(a, a + 180.0)) == pytest.approx(0, abs=1e-6)


def test_angle_diff_examples():
    np.testing.assert_allclose(geo.angle_diff_undirected([179, 10, 0, 45], [1, 100, 90, 225]), [2, 90, 90, 0])
    np.testing.assert_allclose(geo.undirected([-10, 190, 180, 360]), [170, 10, 0, 0])


def test_transformer_cached():
    assert geo.transformer(4326, 32631) is geo.transformer("EPSG:4326", CRS.from_epsg(32631))


def test_linear_unit_and_pixel_size_of_a_feet_crs(tmp_path):
    """A raster in US-feet State Plane: its pixel size is converted to metres (0.328 ft = 0.1 m)."""
    import rasterio
    from rasterio.transform import from_origin

    from zebra_gis.detect import read_image
    from zebra_gis.geo import linear_unit_m

    assert linear_unit_m("EPSG:32631") == 1.0
    assert linear_unit_m("EPSG:2263") == pytest.approx(1200 / 3937, rel=1e-9)   # US survey foot
    p = tmp_path / "ft.tif"
    px_ft = 0.1 / linear_unit_m("EPSG:2263")
    with rasterio.open(p, "w", driver="GTiff", width=16, height=16, count=3, dtype="uint8", crs="EPSG:2263",
                       transform=from_origin(980000, 200000, px_ft, px_ft)) as dst:
        dst.write(np.zeros((3, 16, 16), np.uint8))
    _, info = read_image(p)
    assert info["gsd"] == pytest.approx(0.1, rel=1e-9)


def test_road_bearing_at_is_local_and_falls_back():
    """The local direction of an L-shaped road at a point on each leg; the fallback only for lines
    that give none."""
    from shapely.geometry import LineString

    crs = "EPSG:32633"  # UTM 33N; x = 500 km is its central meridian: grid north = true north there
    x0, y0 = 500_000.0, 5_800_000.0
    ell = LineString([(x0, y0), (x0 + 100, y0), (x0 + 100, y0 + 100)])
    assert geo.road_bearing_at(ell, Point(x0 + 40, y0 + 1), crs) == pytest.approx(90.0, abs=0.01)
    assert geo.road_bearing_at(ell, Point(x0 + 99, y0 + 60), crs) == pytest.approx(0.0, abs=0.01)
    # the fallback is not used when the line gives a bearing
    assert geo.road_bearing_at(ell, Point(x0 + 40, y0), crs, fallback_deg=45.0) == pytest.approx(90.0, abs=0.01)
    empty = LineString()
    assert math.isnan(geo.road_bearing_at(empty, Point(x0, y0), crs))
    assert geo.road_bearing_at(empty, Point(x0, y0), crs, fallback_deg=225.0) == 45.0  # folded to [0, 180)
    assert math.isnan(geo.road_bearing_at(empty, Point(x0, y0), crs, fallback_deg=float("nan")))


@settings(max_examples=60, deadline=None)
@given(st.floats(-170, 170), st.floats(-80, 80), st.floats(0, 0.3), st.floats(0, 0.3), st.floats(0, 5000))
def test_bbox_buffered_m_holds_the_margin_on_every_side(w, s, dw, dh, margin):
    g = Geod(ellps="WGS84")
    e, n = w + dw, min(s + dh, 85.0)
    W, S, E, N = geo.bbox_buffered_m((w, s, e, n), margin)
    assert all(isinstance(v, float) for v in (W, S, E, N))
    assert g.inv(w, s, w, S)[2] >= margin - 1e-6 and g.inv(w, n, w, N)[2] >= margin - 1e-6
    for lat in (s, n):  # at either edge latitude the longitude margin is at least the margin
        assert g.inv(W, lat, w, lat)[2] >= margin * (1 - 1e-6) - 1e-6
        assert g.inv(e, lat, E, lat)[2] >= margin * (1 - 1e-6) - 1e-6
    # and not much more at the box's most poleward edge (where it is converted)
    lat = max(abs(s), abs(N if abs(N) > abs(S) else S))
    assert g.inv(0.0, lat, 0.0 + (w - W), lat)[2] <= margin * 1.2 + 1.0


def test_bbox_buffered_m_poles_and_bad_boxes():
    assert geo.bbox_buffered_m((10.0, 89.5, 10.1, 89.6), 300.0)[0::2] == (-180.0, 180.0)
    assert geo.bbox_buffered_m((10.0, 89.999, 10.1, 90.0), 300.0)[3] == 90.0
    with pytest.raises(geo.OptionError, match="antimeridian"):
        geo.bbox_buffered_m((179.99, 60.0, -179.99, 60.01), 300.0)
    with pytest.raises(geo.OptionError, match="margin_m"):
        geo.bbox_buffered_m((0.0, 0.0, 1.0, 1.0), float("nan"))


def test_bearings_of_coincident_points_and_scalars_and_zero_area_duplicates():
    """Coincident points: bearing_deg gave 180 or 0 by latitude (documented 0); geodesic_bearings
    refused scalars; two zero-area footprints far apart were duplicates (0 >= 0)."""
    from shapely.geometry import LineString, Point, box

    from zebra_gis.geo import bearing_deg, is_duplicate
    from zebra_gis.roads import geodesic_bearings

    assert [float(bearing_deg(2.0, lat, 2.0, lat)) for lat in (50.0, 0.0, -50.0)] == [0.0, 0.0, 0.0]
    assert float(bearing_deg(2.0, 48.0, 2.0, 48.001)) == pytest.approx(0.0, abs=1e-9)
    assert float(bearing_deg(2.0, 48.0, 2.001, 48.0)) == pytest.approx(90.0, abs=0.01)
    east = geodesic_bearings(2.0, 48.0, 2.001, 48.0)
    assert east.shape == (1,) and east[0] == pytest.approx(90.0, abs=0.01)
    assert np.isnan(geodesic_bearings(2.0, 48.0, 2.0, 48.0)[0])
    a, b = LineString([(0, 0), (4, 0)]), LineString([(100, 0), (104, 0)])
    assert not is_duplicate(a, b) and is_duplicate(a, LineString([(1, 0), (5, 0)]))  # centres 1 m apart
    assert is_duplicate(box(0, 0, 4, 8), box(1, 1, 3, 7)) and not is_duplicate(box(0, 0, 4, 8), box(20, 0, 24, 8))
    assert not is_duplicate(Point(0, 0), Point(50, 0))


def test_a_road_without_width_is_in_the_carriageway_at_7_m(caplog):
    import geopandas as gpd
    from shapely.geometry import LineString

    from zebra_gis.blocks import carriageway

    roads = gpd.GeoDataFrame({"width_m": [10.0, np.nan]}, crs="EPSG:32631",
                             geometry=[LineString([(0, 0), (100, 0)]), LineString([(0, 50), (100, 50)])])
    caplog.set_level("WARNING", logger="zebra_gis")
    area = carriageway(roads).area
    want = 100 * 10 + math.pi * 5**2 + 100 * 7 + math.pi * 3.5**2  # round caps; the NaN road was left out
    assert area == pytest.approx(want, rel=0.005)
    assert "1 of 2 roads have no width_m; taken as 7 m wide for the carriageway" in caplog.text
    from zebra_gis.geo import carriageway_widths_m

    texts = roads.assign(width_m=["wide", "12"])  # text read from a file: a number or no width (was ValueError)
    assert carriageway_widths_m(texts, purpose="here").tolist() == [7.0, 12.0]


# --- cases found by mutation testing (thirty-third session): each fails on a plausible slip


def test_is_duplicate_containment_rule_alone():
    from zebra_gis.geo import is_duplicate

    a = box(0, 0, 10, 4)                 # 40 m2, centroid (5, 2)
    b = box(7.6, 0, 10.8, 2)             # 6.4 m2, 4.8 m2 (75 %) inside a; IoU 0.11, centroids 5.1 m apart
    assert is_duplicate(a, b) and is_duplicate(b, a)
    c = box(9, 0, 12, 2)                 # 6 m2, a third inside a: not the same crossing
    assert not is_duplicate(a, c)
    assert not is_duplicate(a, b, contain_share=0.8)   # 75 % < 80 %
    assert is_duplicate(a, c, contain_share=1 / 3)


# --- cases found by mutation testing (fortieth session): each fails on a plausible slip


def test_utm_zone_at_exactly_the_ups_limits():
    """osmnx (geopandas' estimate_utm_crs) keeps UTM at exactly 84° N and 80° S; UPS only beyond."""
    for lat, utm in ((84.0, 32631), (-80.0, 32731)):
        want = gpd.GeoSeries([Point(3.0, lat)], crs=4326).estimate_utm_crs().to_epsg()
        assert want == utm and geo.utm_crs_for(3.0, lat).to_epsg() == utm
    assert geo.utm_crs_for(3.0, 84.0001).to_epsg() == 32661
    assert geo.utm_crs_for(3.0, -80.0001).to_epsg() == 32761


def test_bearings_just_below_zero_fold_to_zero_not_360():
    """np.mod(-1e-14, 360) is 360.0: the documented range is [0, 360) (a geographic CRS has γ = 0)."""
    out = geo.grid_to_true_bearing(np.array([-1e-14, -90.0, 360.0]), 2.0, 48.0, "EPSG:4326")
    assert out.tolist() == [0.0, 270.0, 0.0]
    assert float(geo.true_to_grid_bearing(-1e-14, 2.0, 48.0, "EPSG:4326")) == 0.0
    assert float(geo.grid_to_true_bearing(-1e-14, 2.0, 48.0, "EPSG:4326", undirected_result=True)) == 0.0


def test_boxes_that_only_touch_do_not_overlap():
    """A shared edge or corner is no overlap (a zero-area box would be a bbox of nothing)."""
    assert geo.bbox_intersection((0.0, 0.0, 1.0, 1.0), (1.0, 0.0, 2.0, 1.0)) is None
    assert geo.bbox_intersection((0.0, 0.0, 1.0, 1.0), (0.0, 1.0, 1.0, 2.0)) is None
    assert geo.bbox_intersection((0.0, 0.0, 1.0, 1.0), (0.5, 0.25, 2.0, 0.75)) == (0.5, 0.25, 1.0, 0.75)


def test_bbox_buffered_m_holds_the_margin_at_its_own_poleward_edge():
    """The grown box reaches dlat further poleward, where a degree of longitude is shorter: the
    longitude margin holds there too (converted at the box's latitude alone it is 47.9 km of 50)."""
    g = Geod(ellps="WGS84")
    for box_ in ((10.0, 80.0, 10.1, 80.1), (10.0, -80.1, 10.1, -80.0)):
        W, S, E, N = geo.bbox_buffered_m(box_, 50_000.0)
        lat = N if abs(N) > abs(S) else S
        assert abs(lat) == pytest.approx(80.1 + 50_000.0 / 110_574.0)
        for a, b in ((W, box_[0]), (box_[2], E)):
            assert 50_000.0 <= g.inv(a, lat, b, lat)[2] <= 50_500.0   # 50,159 m


def test_road_bearing_at_takes_the_part_of_a_multilinestring_nearest_the_point():
    from shapely.geometry import LineString, MultiLineString

    crs = "EPSG:32633"
    x0, y0 = 500_000.0, 5_800_000.0   # UTM 33N central meridian: grid north = true north
    multi = MultiLineString([LineString([(x0, y0), (x0 + 100, y0)]),                  # east-west
                             LineString([(x0 + 300, y0), (x0 + 300, y0 + 100)])])    # north-south
    assert geo.road_bearing_at(multi, Point(x0 + 299, y0 + 50), crs) == pytest.approx(0.0, abs=0.01)
    assert geo.road_bearing_at(multi, Point(x0 + 50, y0 + 1), crs) == pytest.approx(90.0, abs=0.01)


def test_metric_problem_names_a_non_conformal_crs_by_its_worse_scale_and_other_units():
    """Plate Carrée in metres (EPSG:4087) has true scale along the meridians and 1 / cos(lat) =
    1.52 along the parallels at Paris: its distances are not ground metres; nor are yards."""
    at = gpd.GeoSeries([Point(*PARIS)], crs=4326).to_crs(4087)
    f = Proj("EPSG:4087").get_factors(*PARIS)
    assert f.meridional_scale == pytest.approx(1.0) and f.parallel_scale == pytest.approx(1.5197, abs=1e-4)
    assert geo.metric_problem("EPSG:4087", at) == ("WGS 84 / World Equidistant Cylindrical, whose scale there "
                                                   "is 1.52 (its metres are not ground metres)")
    assert geo.metric_problem("EPSG:4087", gpd.GeoSeries([Point(2.35, 0.0)], crs=4326).to_crs(4087)) is None
    assert geo.metric_problem("+proj=tmerc +lon_0=15 +units=yd +ellps=WGS84") == "unknown, whose unit is 0.9144 m"


def test_a_road_of_width_zero_takes_the_unknown_width():
    roads = gpd.GeoDataFrame({"width_m": [0.0, -3.0, 5.0]}, geometry=[Point(0, 0)] * 3, crs="EPSG:32631")
    assert geo.carriageway_widths_m(roads, purpose="here").tolist() == [7.0, 7.0, 5.0]
    assert geo.width_sources(roads).tolist() == ["assumed", "assumed", ""]


def test_transformer_looks_up_a_crs_object_given_again_by_identity(monkeypatch):
    """The location check and the links ask ``transformer(crs, 4326)`` for every crossing with
    one CRS object: each call parsed both CRSs and wrote their WKT (about 50 us; 7,600 calls, 0.4 s
    of a Paris extract's location check and links). Given again, the same objects are found by
    identity: no CRS is parsed, and the transformer is the WKT-cached one."""
    crs, twin = CRS.from_epsg(32631), CRS.from_epsg(32631)
    first = geo.transformer(crs, 4326)
    parsed: list[object] = []
    real = CRS.from_user_input

    def counted(value, **kwargs):
        parsed.append(value)
        return real(value, **kwargs)

    monkeypatch.setattr(geo.CRS, "from_user_input", staticmethod(counted))
    for _ in range(5):
        assert geo.transformer(crs, 4326) is first
    assert parsed == []
    # another object of the same CRS: parsed, and the same transformer (by its WKT)
    assert geo.transformer(twin, 4326) is first
    assert len(parsed) == 2


def test_transformer_does_not_keep_a_mutable_crs_by_identity():
    """A dict (PROJ parameters) may change between calls: it is parsed each time."""
    d = {"proj": "utm", "zone": 31, "ellps": "WGS84"}
    x31, _ = geo.transformer(d, 4326).transform(500000.0, 5400000.0)
    d["zone"] = 32
    x32, _ = geo.transformer(d, 4326).transform(500000.0, 5400000.0)
    assert round(x31, 6) == 3.0 and round(x32, 6) == 9.0
