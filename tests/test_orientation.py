"""Tests of zebra_gis.orientation: both estimators, geographic conversion and orient_crossings."""

from __future__ import annotations

import math
import sys
from pathlib import Path

import cv2
import geopandas as gpd
import numpy as np
import pyogrio
import pytest
from affine import Affine
from hypothesis import given, settings
from hypothesis import strategies as st
from pyproj import CRS, Geod, Proj, Transformer
from shapely.geometry import LineString, Point, Polygon

from zebra_gis.imagery.chip import Chip
from zebra_gis.orientation import (
    ORIENTATION_COLUMNS,
    OrientationResult,
    bearing_to_image_angle,
    estimate_orientation,
    image_angle_to_bearing,
    linescan_scores,
    orient_crossings,
    orient_in_chip,
    orient_window,
    orientation_window,
)

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from benchmarks._crossing_patterns import (  # noqa: E402
    CrossingSpec,
    angle_error,
    random_skew,
    random_spec,
    render_area_integrated,
    render_crossing,
    with_skew,
)


def _err(res: OrientationResult, spec: CrossingSpec) -> float:
    return angle_error(res.stripe_angle_deg, spec.stripe_angle_deg)


# ---------------------------------------------------------------------------------------------
# default estimator on synthetic crossings


@settings(max_examples=25, deadline=None)
@given(
    angle=st.floats(0.0, 179.99),
    gsd=st.floats(0.05, 0.30),
    seed=st.integers(0, 10_000),
)
def test_default_estimator_error_is_bounded_for_any_angle_and_gsd(angle, gsd, seed):
    spec = random_spec(np.random.default_rng(seed), angle=angle, gsd=gsd)
    img, info = render_crossing(spec, "clean", seed=seed)
    res = estimate_orientation(img, gsd=gsd, footprint=info["bbox_px"])
    assert _err(res, spec) <= 1.0
    # naming: the walking direction is perpendicular to the stripes
    assert angle_error(res.crossing_angle_deg, spec.crossing_angle_deg) <= 1.0
    assert 0.0 <= res.stripe_angle_deg < 180.0 and 0.0 <= res.crossing_angle_deg < 180.0
    assert res.confidence > 0.5


# Bounds per condition in degrees: the bound (median <= 0.5°, max <= 2°) over GSD
# 0.05-0.30 m, checked separately on fine (0.05-0.15 m) and coarse (0.15-0.30 m, stripes 1.5-3 px
# wide, where the generative stripe model sets the final angle) crossings. The seeds (2024,
# renders 100+i / 200+i) differ from the benchmark's (7) and from the seed sweeps' (101-808,
# 11-44), so the estimator is not checked on the crossings it was measured on.
FINE_GSD, COARSE_GSD = (0.05, 0.15), (0.15, 0.30)
CONDITIONS = ("faded", "shaded", "partly_shaded", "pattern_a", "pattern_b", "occluded", "noisy")


def _condition_errors(condition, gsd_range, n, render_seed0):
    rng = np.random.default_rng(2024)
    errs = []
    for i in range(n):
        # angles stratified over [0, 180), GSD uniform over the range
        spec = random_spec(rng, angle=(i + rng.uniform()) * 180.0 / n,
                           gsd=float(rng.uniform(*gsd_range)))
        img, info = render_crossing(spec, condition, seed=render_seed0 + i)
        res = estimate_orientation(img, gsd=spec.gsd, footprint=info["bbox_px"])
        errs.append(_err(res, spec))
    return np.asarray(errs)


@pytest.mark.parametrize("condition", CONDITIONS)
def test_default_estimator_meets_bound_under_each_condition(condition):
    errs = _condition_errors(condition, FINE_GSD, 8, 100)
    assert np.median(errs) <= 0.5, errs
    assert errs.max() <= 2.0, errs


@pytest.mark.parametrize("condition", CONDITIONS)
def test_default_estimator_meets_bound_at_coarse_gsd(condition):
    errs = _condition_errors(condition, COARSE_GSD, 12, 200)
    assert np.median(errs) <= 0.5, errs
    assert errs.max() <= 2.0, errs


def test_pipeline_call_on_a_large_chip_with_a_detector_polygon():
    """The pipeline passes a whole chip and a detector's oriented polygon ~0.5 m off the paint."""
    from zebra_gis.imagery.chip import Chip

    spec = CrossingSpec(stripe_angle_deg=118.0, gsd=0.1, n_stripes=9, stripe_width_m=0.5,
                        gap_m=0.6, stripe_length_m=4.0, size_m=40.0)
    img, info = render_crossing(spec, "clean", seed=21, center_offset_m=(6.0, -4.0))
    chip = Chip(img, Affine(0.1, 0, 500000, 0, -0.1, 6650000), CRS.from_epsg(32631), 0.1,
                (500020.0, 6649980.0))
    fp = info["footprint_px"]
    for d_m in (-0.5, 0.5):  # a polygon inside the painted area, and one around it
        poly = fp.buffer(d_m / spec.gsd, join_style=2)
        res = orient_in_chip(chip, poly, method="default")
        assert _err(res, spec) < 0.5, d_m
        res_l = orient_in_chip(chip, poly, method="linescan")
        assert res_l.method == "linescan" and np.isfinite(res_l.stripe_angle_deg)


def test_the_window_the_pipeline_keeps_is_the_footprints_box_in_grey():
    """The pipeline cuts each detection's window while its chip is read and measures it after the
    merge: a read-only grey copy of the footprint's box + 1.5 m (not a view keeping the chip alive),
    the chip's validity mask cut alike, and the stripes measured on it."""
    from zebra_gis.imagery.chip import Chip

    spec = CrossingSpec(stripe_angle_deg=33.0, gsd=0.1, n_stripes=8, stripe_width_m=0.5,
                        gap_m=0.6, stripe_length_m=4.0, size_m=40.0)
    img, info = render_crossing(spec, "occluded", seed=5, center_offset_m=(-5.0, 3.0))
    valid = np.ones(img.shape[:2], bool)
    valid[:, :150] = False  # a chip at the imagery's edge: the crossing's left end has no data
    fp = info["footprint_px"]
    for v in (None, valid):
        chip = Chip(img, Affine(0.1, 0, 500000, 0, -0.1, 6650000), CRS.from_epsg(32631), 0.1,
                    (500020.0, 6649980.0), valid=v)
        w = orientation_window(chip, footprint=fp)
        x0, y0, x1, y1 = fp.bounds
        margin = 1.5 / spec.gsd + 2
        assert w.origin == (max(0, math.floor(x0 - margin)), max(0, math.floor(y0 - margin)))
        assert w.gray.shape == (math.ceil(y1 + margin) - w.origin[1], math.ceil(x1 + margin) - w.origin[0])
        assert w.gray.size < 0.25 * img.shape[0] * img.shape[1]
        assert w.gray.dtype == np.uint8 and w.gray.base is None and not w.gray.flags.writeable
        (c0, r0), (h, wd) = w.origin, w.gray.shape
        assert np.array_equal(w.gray, cv2.cvtColor(img[r0:r0 + h, c0:c0 + wd], cv2.COLOR_RGB2GRAY))
        if v is None:
            assert w.valid is None
        else:
            assert np.array_equal(w.valid, valid[r0:r0 + h, c0:c0 + wd])
        del chip
        for method in ("default", "linescan"):
            res = orient_window(w, method=method)
            assert np.isfinite(res.stripe_angle_deg)
            assert _err(res, spec) < (1.0 if method == "default" else 4.0), (method, v is None)
    with pytest.raises(ValueError, match="hough"):
        orient_window(w, method="hough")


def test_default_estimator_measures_stripes_and_extent():
    spec = CrossingSpec(stripe_angle_deg=63.0, gsd=0.08, n_stripes=8, stripe_width_m=0.5,
                        gap_m=0.6, stripe_length_m=4.0, size_m=14.0)
    img, info = render_crossing(spec, "clean", seed=3)
    res = estimate_orientation(img, gsd=spec.gsd, footprint=info["footprint_px"])
    assert _err(res, spec) < 0.3
    assert res.stripe_period_m == pytest.approx(1.1, abs=0.03)
    assert res.stripe_count == 8
    assert res.crossing_length_m == pytest.approx(spec.crossing_length_m, abs=0.5)
    assert res.crossing_width_m == pytest.approx(4.0, abs=0.5)
    assert res.confidence > 0.8


def test_default_estimator_works_without_footprint_and_on_occlusion():
    spec = CrossingSpec(stripe_angle_deg=141.0, gsd=0.1, n_stripes=7, stripe_width_m=0.5,
                        gap_m=0.5, stripe_length_m=3.5, size_m=14.0)
    for cond in ("clean", "occluded", "noisy"):
        img, _ = render_crossing(spec, cond, seed=11)
        res = estimate_orientation(img, gsd=spec.gsd, crop_m=10.0)
        assert _err(res, spec) < 1.0, cond


def test_confidence_is_low_on_plain_asphalt():
    rng = np.random.default_rng(0)
    g = 95 + cv2.GaussianBlur(rng.normal(0, 6, (120, 120)).astype(np.float32), (0, 0), 5) * 4
    g = g + rng.normal(0, 5, g.shape)
    img = np.clip(g, 0, 255).astype(np.uint8)
    res = estimate_orientation(img, gsd=0.1)
    assert res.confidence < 0.4


def test_chip_input_uses_its_gsd_and_rejects_a_conflicting_one():
    from zebra_gis.imagery.chip import Chip

    spec = CrossingSpec(20.0, 0.1, 6, 0.5, 0.5, 3.0, 10.0)
    img, _ = render_crossing(spec, "clean", seed=1)
    chip = Chip(img, Affine(0.1, 0, 500000, 0, -0.1, 6650000), CRS.from_epsg(32631), 0.1,
                (500005.0, 6649995.0))
    res = estimate_orientation(chip)
    assert _err(res, spec) < 0.5
    with pytest.raises(ValueError):
        estimate_orientation(chip, gsd=0.2)
    with pytest.raises(ValueError):
        estimate_orientation(img, gsd=0.1, method="hough")


# ---------------------------------------------------------------------------------------------
# the paper's line scan on crafted images


def _stripe_image(angle_deg, *, n=7, width=10, gap=10, length=80, size=201, offset=0.0):
    """Binary stripes (long axis along angle_deg) centred in the image; offset across, px."""
    yy, xx = np.mgrid[0:size, 0:size] + 0.5
    t = math.radians(angle_deg)
    ux, uy = math.sin(t), -math.cos(t)
    vx, vy = math.cos(t), math.sin(t)
    c = size / 2
    u = (xx - c) * ux + (yy - c) * uy
    v = (xx - c) * vx + (yy - c) * vy + offset
    period = width + gap
    total = n * period - gap
    k = np.floor((v + total / 2) / period)
    inside = (k >= 0) & (k < n) & (((v + total / 2) - k * period) < width) & (np.abs(u) <= length / 2)
    return inside


def test_stripes_hidden_between_seen_ones_are_counted_and_the_length_spans_them():
    """Eight stripes (0.5 m, period 1 m: 7.5 m kerb to kerb) of which two beside the centre are
    hidden (a shadow, a vehicle): the count and the walking length are those of the whole crossing
    (the chain of stripes stopped at the gap: 4 stripes, 3.5 m). The angle does not depend on it."""
    rng = np.random.default_rng(5)
    full = _stripe_image(30.0, n=8, size=241)
    yy, xx = np.mgrid[0:241, 0:241] + 0.5
    t = math.radians(30.0)
    v = (xx - 120.5) * math.cos(t) + (yy - 120.5) * math.sin(t)  # across the stripes, px
    k = np.floor((v + 75.0) / 20.0)
    seen = full & ~np.isin(k, (2, 3))
    noise = cv2.GaussianBlur(rng.normal(0, 6, full.shape).astype(np.float32), (0, 0), 1.5)
    for binary, n_seen in ((full, 8), (seen, 6)):
        img = np.clip(np.where(binary, 215, 85) + noise, 0, 255).astype(np.uint8)
        res = estimate_orientation(img, gsd=0.05)
        assert angle_error(res.stripe_angle_deg, 30.0) < 0.5, n_seen
        assert res.stripe_count == 8, (n_seen, res.stripe_count)
        assert res.crossing_length_m == pytest.approx(7.5, abs=0.3), n_seen


def test_hidden_stripe_rule_is_one_rule_for_chaining_and_counting():
    """Neighbours up to 1.6 periods apart hide nothing (a gap of 1.55 periods added a stripe);
    1.6-2.4 periods: one hidden; 2.6-3.4: two; between and beyond the chain ends."""
    from zebra_gis.orientation import _hidden_stripes

    got = {k: _hidden_stripes(k, 2) for k in (1.0, 1.55, 1.6, 1.65, 2.0, 2.4, 2.5, 2.7, 3.4, 3.5, 4.0)}
    assert got == {1.0: 0, 1.55: 0, 1.6: 0, 1.65: 1, 2.0: 1, 2.4: 1, 2.5: None, 2.7: 2, 3.4: 2, 3.5: None,
                   4.0: None}
    assert _hidden_stripes(2.0, 0) is None and _hidden_stripes(1.2, 0) == 0


def test_linescan_prefers_fewest_stripes_and_adds_90():
    # centre of the image in the gap between stripes: the line along the stripes crosses none
    binary = _stripe_image(30.0, n=6)  # even count: the centre lies in the middle gap
    angles, S, L = linescan_scores(binary, center=(100.5, 100.5))
    assert S[30] == 0 and L[30] == 0
    assert S[120] == 6  # across the stripes: all of them
    img = np.where(binary, 220, 70).astype(np.uint8)
    res = estimate_orientation(img, gsd=0.05, method="linescan")
    assert res.method == "linescan"
    assert angle_error(res.stripe_angle_deg, 30.0) <= 1.0
    assert angle_error(res.crossing_angle_deg, 120.0) <= 1.0
    assert res.stripe_count == 6
    assert res.stripe_period_m == pytest.approx(20 * 0.05, abs=0.06)


def test_linescan_breaks_stripe_ties_by_shortest_length():
    # one bar through the centre: every line crosses exactly one stripe (S == 1), so the
    # shortest intersected length decides: the line across the bar; orientation = line + 90
    binary = _stripe_image(60.0, n=1, width=20, length=120)
    angles, S, L = linescan_scores(binary, center=(100.5, 100.5))
    assert S.min() == 1 and (S == 1).mean() > 0.95  # grazing pixel-staircase lines may see 2
    one = S == 1
    assert angle_error(angles[one][np.argmin(L[one])], 150.0) <= 1.0
    img = np.where(binary, 230, 60).astype(np.uint8)
    res = estimate_orientation(img, gsd=0.1, method="linescan")
    assert angle_error(res.stripe_angle_deg, 150.0) <= 1.0  # the fitted line
    assert angle_error(res.crossing_angle_deg, 60.0) <= 1.0  # + 90°


@pytest.mark.parametrize("angle", [30.0, 75.0, 140.0])
def test_linescan_centre_line_beyond_the_stripe_ends_does_not_tilt_the_line(angle):
    """Six stripes, the centre in the middle gap, and the road's dashed centre line beyond both
    stripe ends (in an axis-aligned detector box): the line exactly along the stripes meets the
    dashes, so the tied S = 0 lines form two equal runs either side of the stripe direction. The
    first of them was taken (4° off: benchmark renders, even counts, median 3.8°); the centre of
    the tied angles is the stripe direction."""
    size = 241
    binary = _stripe_image(angle, n=6, size=size)
    yy, xx = np.mgrid[0:size, 0:size] + 0.5
    t = math.radians(angle)
    u = (xx - size / 2) * math.sin(t) - (yy - size / 2) * math.cos(t)  # along the stripes
    v = (xx - size / 2) * math.cos(t) + (yy - size / 2) * math.sin(t)  # across
    dashes = (np.abs(v) <= 1.5) & (np.abs(u) >= 50) & (np.abs(u) <= 80)  # 40 px stripes' ends + 10 px
    binary = binary | dashes
    angles, S, L = linescan_scores(binary, center=(size / 2, size / 2))
    i = int(round(angle))
    assert S[i] == 2 and S.min() == 0 and (S[(i - 6) % 180] == 0) and (S[(i + 6) % 180] == 0)
    img = np.where(binary, 220, 70).astype(np.uint8)
    res = estimate_orientation(img, gsd=0.05, method="linescan")
    assert angle_error(res.stripe_angle_deg, angle) <= 0.5
    assert angle_error(res.crossing_angle_deg, (angle + 90.0) % 180.0) <= 0.5


def test_linescan_tie_centre_takes_the_longest_run_or_the_arc_of_long_close_runs():
    from zebra_gis.orientation import _tie_centre

    a = np.arange(180.0)

    def centre(sel):
        t = np.zeros(180, bool)
        t[sel] = True
        return _tie_centre(a, t)

    assert centre([24, 25, 26, 27, 28, 32, 33, 34, 35, 36]) == 30.0  # two equal runs: their arc
    assert centre([170, 171, 172, 8, 9, 10]) == 0.0  # across 180°
    assert centre([177, 178, 179, 0, 1, 2, 3]) == 0.0
    assert centre([10]) == 10.0 and centre([10, 11]) == 10.5
    assert centre([150, 151, 152, 165]) == 151.0  # one longest run: its centre (a lone tie aside)
    assert centre([5, 6, 7, 100, 101, 102, 103]) == 101.5
    assert centre([5, 6, 7, 100, 101, 102]) == 6.0  # equal runs far apart: the first
    assert centre([68, 69, 70, 71, 72, 78, 79, 80, 81]) == 74.5  # 5 and 4 angles: the arc


def test_linescan_kmeans_follows_shading():
    # the same stripes darkened to a third: K-means still separates paint from asphalt
    binary = _stripe_image(100.0, n=6)
    img = (np.where(binary, 220, 80) / 3).astype(np.uint8)
    res = estimate_orientation(img, gsd=0.05, method="linescan")
    assert angle_error(res.stripe_angle_deg, 100.0) <= 1.0


# ---------------------------------------------------------------------------------------------
# image ↔ geographic conversion

_GEOD = Geod(ellps="WGS84")


def _pixel_dir(angle_deg):
    t = math.radians(angle_deg)
    return math.sin(t), -math.cos(t)


def _grid_bearing(transform, angle_deg):
    dc, dr = _pixel_dir(angle_deg)
    wx = transform.a * dc + transform.b * dr
    wy = transform.d * dc + transform.e * dr
    return math.degrees(math.atan2(wx, wy)) % 180.0


def test_north_up_utm_on_central_meridian_is_identity():
    # lon 3° is zone 31's central meridian: grid north == true north there
    x, y = Transformer.from_crs(4326, 32631, always_xy=True).transform(3.0, 50.0)
    t = Affine(0.1, 0, x, 0, -0.1, y)
    for a in (0.0, 17.5, 90.0, 133.0, 179.0):
        b = image_angle_to_bearing(a, t, "EPSG:32631", at=(0, 0))
        assert angle_error(b, a) < 0.01
        assert angle_error(bearing_to_image_angle(b, t, "EPSG:32631", at=(0, 0)), a) < 1e-4


def test_rotated_raster_bearing_follows_the_affine():
    x, y = Transformer.from_crs(4326, 32631, always_xy=True).transform(3.0, 45.0)
    t = Affine.translation(x, y) @ Affine.rotation(-25.0) @ Affine.scale(0.2, -0.2)
    for a in (0.0, 40.0, 95.0, 160.0):
        b = image_angle_to_bearing(a, t, CRS.from_epsg(32631), at=(10, 10))
        assert angle_error(b, _grid_bearing(t, a)) < 0.01
        assert angle_error(bearing_to_image_angle(b, t, CRS.from_epsg(32631), at=(10, 10)), a) < 1e-4
    # image-up is not north any more: the rotation shows
    assert angle_error(image_angle_to_bearing(0.0, t, "EPSG:32631"), 0.0) > 20.0


def test_epsg4326_raster_accounts_for_the_longitude_scale():
    lat = 60.0
    t = Affine(1e-5, 0, 24.9, 0, -1e-5, lat)
    # on the ellipsoid a degree of longitude is N·cos(lat) and of latitude M long
    e2 = 0.00669437999014
    s2 = math.sin(math.radians(lat)) ** 2
    n_over_m = (1 - e2 * s2) / (1 - e2)
    for a in (30.0, 45.0, 120.0):
        dc, dr = _pixel_dir(a)
        expected = math.degrees(math.atan2(dc * math.cos(math.radians(lat)) * n_over_m, -dr)) % 180
        b = image_angle_to_bearing(a, t, "EPSG:4326")
        assert angle_error(b, expected) < 0.01
        assert abs(b - a) > 5.0  # naive degrees would be wrong by much more than a degree
        assert angle_error(bearing_to_image_angle(b, t, "EPSG:4326"), a) < 1e-4


def test_utm_convergence_far_from_the_central_meridian():
    # lon 5.9 in zone 31 (central meridian 3°) at lat 60: grid north is ~2.5° east of true north
    x, y = Transformer.from_crs(4326, 32631, always_xy=True).transform(5.9, 60.0)
    t = Affine(0.1, 0, x, 0, -0.1, y)
    conv = Proj("EPSG:32631").get_factors(5.9, 60.0).meridian_convergence
    assert conv > 2.4
    for a in (0.0, 30.0, 100.0):
        b = image_angle_to_bearing(a, t, "EPSG:32631")
        assert angle_error(b, (a + conv) % 180) < 0.02
        assert angle_error(b, a) > 2.4
        assert angle_error(bearing_to_image_angle(b, t, "EPSG:32631"), a) < 1e-4
    # and at lon 2.35 (Paris) in the same zone the correction is small
    x2, y2 = Transformer.from_crs(4326, 32631, always_xy=True).transform(2.35, 48.85)
    t2 = Affine(0.1, 0, x2, 0, -0.1, y2)
    assert angle_error(image_angle_to_bearing(0.0, t2, "EPSG:32631"), 0.0) < 0.6


def test_bad_crs_is_a_zebra_error():
    from zebra_gis.errors import CRSError

    with pytest.raises(CRSError):
        image_angle_to_bearing(10.0, Affine.identity(), "not a crs")


# ---------------------------------------------------------------------------------------------
# orient_crossings on a real GeoTIFF


@pytest.fixture(scope="module")
def crossing_tif(tmp_path_factory):
    from zebra_gis.imagery.geotiff import write_geotiff

    spec = CrossingSpec(stripe_angle_deg=35.0, gsd=0.1, n_stripes=8, stripe_width_m=0.5,
                        gap_m=0.6, stripe_length_m=4.0, size_m=40.0)
    img, info = render_crossing(spec, "clean", seed=5)
    x0, y0 = Transformer.from_crs(4326, 32631, always_xy=True).transform(5.9, 60.0)
    t = Affine(0.1, 0, x0, 0, -0.1, y0)
    path = tmp_path_factory.mktemp("ori") / "crossing.tif"
    write_geotiff(path, img, t, "EPSG:32631", cog=False, overviews=False)
    cx, cy = t @ info["center_px"]
    fp_world = Polygon([t @ xy for xy in info["footprint_px"].exterior.coords])
    return path, spec, (cx, cy), fp_world


def test_orient_crossings_returns_true_bearings(crossing_tif, tmp_path):
    path, spec, (cx, cy), fp_world = crossing_tif
    to_ll = Transformer.from_crs(32631, 4326, always_xy=True)
    lon, lat = to_ll.transform(cx, cy)
    conv = Proj("EPSG:32631").get_factors(lon, lat).meridian_convergence
    expected_walk = (spec.crossing_angle_deg + conv) % 180
    expected_stripe = (spec.stripe_angle_deg + conv) % 180
    # a road along the traffic direction (= stripes) through the crossing, a little skewed
    ux, uy = math.sin(math.radians(spec.stripe_angle_deg)), math.cos(math.radians(spec.stripe_angle_deg))
    road = LineString([(cx - 30 * ux, cy - 30 * uy), (cx + 30 * ux, cy + 30 * uy)])
    roads = gpd.GeoDataFrame({"bearing_deg": [expected_stripe - 4.0]}, geometry=[road], crs=32631)
    pts = gpd.GeoDataFrame({"name": ["a"]}, geometry=[Point(lon, lat)], crs=4326)
    out = orient_crossings(pts, str(path), roads=roads, crop_m=16.0, gsd=0.1)
    assert out.crs == pts.crs and list(out["name"]) == ["a"]
    row = out.iloc[0]
    assert angle_error(row.crossing_bearing_deg, expected_walk) < 0.5
    assert angle_error(row.stripe_bearing_deg, expected_stripe) < 0.5
    # the road line runs along the stripes: its local bearing is the stripe bearing, and the
    # layer's (deliberately wrong) bearing_deg column is not used
    assert angle_error(row.road_bearing_deg, expected_stripe) < 0.05
    assert abs(row.skew_deg) < 0.5
    assert row.stripe_count == 8 and row.orientation_method == "default"
    assert row.stripe_period_m == pytest.approx(1.1, abs=0.05)
    # polygons in the raster CRS, the paper's method, and a round trip through a GeoPackage
    polys = gpd.GeoDataFrame(geometry=[fp_world], crs=32631)
    out2 = orient_crossings(polys, path, method="linescan", crop_m=16.0)
    assert out2.iloc[0].orientation_method == "linescan"
    assert np.isnan(out2.iloc[0].road_bearing_deg) and np.isnan(out2.iloc[0].skew_deg)
    gpkg = tmp_path / "o.gpkg"
    out.to_file(gpkg, layer="crossings", driver="GPKG")
    back = pyogrio.read_dataframe(gpkg, layer="crossings")
    assert angle_error(float(back.crossing_bearing_deg[0]), expected_walk) < 0.5


def test_orient_crossings_outside_the_imagery_are_warned_about(crossing_tif, caplog):
    """A crossing 5 km off the raster gets NaN and a warning naming it (nothing was logged)."""
    import logging

    path, _spec, (cx, cy), _fp = crossing_tif
    pts = gpd.GeoDataFrame({"name": ["in", "far"]}, geometry=[Point(cx, cy), Point(cx + 5000, cy)], crs=32631)
    with caplog.at_level(logging.WARNING, logger="zebra_gis.orientation"):
        out = orient_crossings(pts, path, crop_m=16.0)
    assert np.isfinite(out.crossing_bearing_deg.iloc[0]) and np.isnan(out.crossing_bearing_deg.iloc[1])
    assert out.stripe_count.iloc[1] == 0 and np.isnan(out.orientation_confidence.iloc[1])
    msgs = [r.getMessage() for r in caplog.records]
    assert any("1 of 2 crossings lie where the imagery has no pixel (1)" in m for m in msgs), msgs


def test_orient_crossings_none_on_the_imagery_is_an_error(crossing_tif):
    """Crossings of another place (all 5 km off the raster) are refused, with both extents in
    degrees: the wrong orthophoto used to give a layer of NaN and a warning only."""
    from zebra_gis.errors import EmptyAreaError

    path, _spec, (cx, cy), _fp = crossing_tif
    pts = gpd.GeoDataFrame({"name": ["a", "b"]}, geometry=[Point(cx + 5000, cy), Point(cx + 5010, cy)], crs=32631)
    with pytest.raises(EmptyAreaError, match=r"^none of the 2 crossings lies where the imagery has pixels "
                       r"\(the crossings cover lon [\d.]+\.\.[\d.]+, lat [\d.]+\.\.[\d.]+, the imagery lon .*\): "
                       r"no orientation; give the orthophoto of the crossings' area$"):
        orient_crossings(pts, path, crop_m=16.0)


def test_orient_crossings_uses_the_local_bearing_of_a_curved_road(crossing_tif):
    path, spec, (cx, cy), fp_world = crossing_tif
    lon, lat = Transformer.from_crs(32631, 4326, always_xy=True).transform(cx, cy)
    conv = Proj("EPSG:32631").get_factors(lon, lat).meridian_convergence
    # an arc (radius 40 m) whose tangent at the crossing is the stripe direction turned by 6°;
    # its end-to-end chord is ~23° further round, and so is its bearing_deg column
    theta = math.radians(spec.stripe_angle_deg - 6.0)
    T = np.array([math.sin(theta), math.cos(theta)])
    N = np.array([math.cos(theta), -math.sin(theta)])
    a = np.radians(np.arange(-6.0, 52.0, 1.0))
    pts = np.array([cx, cy]) + 40.0 * (np.sin(a)[:, None] * T + (1 - np.cos(a))[:, None] * N)
    arc = LineString(pts)
    chord = math.degrees(math.atan2(pts[-1, 0] - pts[0, 0], pts[-1, 1] - pts[0, 1])) % 180
    tangent = (spec.stripe_angle_deg - 6.0 + conv) % 180
    assert angle_error(chord, tangent) > 15.0
    roads = gpd.GeoDataFrame({"bearing_deg": [chord]}, geometry=[arc], crs=32631)
    polys = gpd.GeoDataFrame(geometry=[fp_world], crs=32631)
    out = orient_crossings(polys, path, roads=roads, crop_m=16.0)
    row = out.iloc[0]
    assert angle_error(row.road_bearing_deg, tangent) < 0.1
    assert row.skew_deg == pytest.approx(6.0, abs=0.5)
    # a degenerate (zero-length) road line: the bearing_deg column is the fallback
    dot = LineString([(cx, cy), (cx, cy)])
    roads2 = gpd.GeoDataFrame({"bearing_deg": [33.0]}, geometry=[dot], crs=32631)
    out2 = orient_crossings(polys, path, roads=roads2, crop_m=16.0)
    assert out2.iloc[0].road_bearing_deg == pytest.approx(33.0)


def test_orient_crossings_local_road_bearing_and_progress(crossing_tif):
    path, spec, (cx, cy), fp_world = crossing_tif
    from zebra_gis.errors import Cancelled
    from zebra_gis.imagery.geotiff import open_imagery

    ux, uy = math.sin(math.radians(spec.stripe_angle_deg)), math.cos(math.radians(spec.stripe_angle_deg))
    road = LineString([(cx - 30 * ux, cy - 30 * uy), (cx + 30 * ux, cy + 30 * uy)])
    roads = gpd.GeoDataFrame(geometry=[road], crs=32631)  # no bearing_deg: local bearing
    polys = gpd.GeoDataFrame(geometry=[fp_world, fp_world], crs=32631)
    calls = []
    with open_imagery(path) as src:
        out = orient_crossings(polys, src, roads=roads, crop_m=16.0,
                               progress=lambda d, t, m: calls.append((d, t)))
        assert calls[0] == (0, 2) and calls[-1] == (2, 2)
        assert np.all(np.abs(out.skew_deg.to_numpy()) < 0.5)
        with pytest.raises(Cancelled):
            orient_crossings(polys, src, crop_m=16.0, progress=lambda d, t, m: False)


# ---------------------------------------------------------------------------------------------
# diagonal (skewed) crossings: the walking direction follows the painted band


def _signed(a):
    return (a + 90.0) % 180.0 - 90.0


def test_diagonal_crossings_walking_direction_and_skew():
    rng = np.random.default_rng(4242)  # not the benchmark's seed
    walk, skew_err = [], []
    n = 12
    for i in range(n):
        gsd = float(rng.uniform(0.05, 0.15))
        spec = with_skew(random_spec(rng, angle=(i + rng.uniform()) * 180.0 / n, gsd=gsd),
                         random_skew(rng))
        img, info = render_crossing(spec, "diagonal", seed=300 + i)
        fp = info["bbox_px"] if i % 2 else info["footprint_px"]
        res = estimate_orientation(img, gsd=gsd, footprint=fp)
        assert _err(res, spec) <= 1.0  # the stripes are still found
        walk.append(angle_error(res.crossing_angle_deg, spec.crossing_angle_deg))
        skew_err.append(abs(res.skew_deg - spec.skew_deg))
        # skew_deg is the walking direction relative to the stripes' perpendicular
        assert abs(_signed(res.crossing_angle_deg - res.stripe_angle_deg - 90.0) - res.skew_deg) < 1e-6
    walk, skew_err = np.array(walk), np.array(skew_err)
    assert np.median(walk) <= 0.5 and walk.max() <= 2.0, walk
    assert np.median(skew_err) <= 0.5 and skew_err.max() <= 2.0, skew_err


def test_small_real_skews_are_kept():
    # a skew below 10° must beat the stripe model refitted without skew by 10 % of its robust
    # cost (false skews on faded or occluded crossings gained <= 5 %, real 4.5-10° ones >= 20 %)
    rng = np.random.default_rng(515)
    for i in range(4):
        gsd = (0.07, 0.14, 0.2, 0.27)[i]
        skew = float(rng.choice([-1.0, 1.0]) * rng.uniform(5.0, 9.0))
        spec = with_skew(random_spec(rng, angle=float(rng.uniform(0, 180)), gsd=gsd), skew)
        img, info = render_crossing(spec, "diagonal", seed=600 + i)
        res = estimate_orientation(img, gsd=gsd, footprint=info["bbox_px"])
        assert _err(res, spec) <= 1.0
        assert abs(res.skew_deg - spec.skew_deg) <= 1.0, (gsd, res.skew_deg, spec.skew_deg)


def test_ordinary_crossings_report_no_skew():
    rng = np.random.default_rng(77)
    conds = ("clean", "faded", "partly_shaded", "pattern_b", "occluded", "noisy")
    skews = []
    for i in range(12):
        spec = random_spec(rng, angle=float(rng.uniform(0, 180)), gsd=float(rng.uniform(0.05, 0.30)))
        img, info = render_crossing(spec, conds[i % len(conds)], seed=400 + i)
        res = estimate_orientation(img, gsd=spec.gsd, footprint=info["bbox_px"])
        skews.append(abs(res.skew_deg))
        assert angle_error(res.crossing_angle_deg, res.stripe_angle_deg + 90.0 + res.skew_deg) < 1e-6
    assert max(skews) <= 0.5, skews


def test_linescan_cannot_see_skew():
    rng = np.random.default_rng(9)
    spec = with_skew(random_spec(rng, angle=50.0, gsd=0.1), 25.0)
    img, info = render_crossing(spec, "diagonal", seed=1)
    ls = estimate_orientation(img, gsd=0.1, footprint=info["bbox_px"], method="linescan")
    assert ls.skew_deg == 0.0
    assert angle_error(ls.crossing_angle_deg, ls.stripe_angle_deg + 90.0) < 1e-9
    d = estimate_orientation(img, gsd=0.1, footprint=info["bbox_px"])
    assert abs(d.skew_deg - 25.0) <= 1.0


SAMPLE = Path(__file__).resolve().parents[1] / "sample_data"


@pytest.fixture(scope="module")
def sample_scene():
    from zebra_gis.imagery.geotiff import open_imagery

    labels = gpd.read_file(SAMPLE / "paris_sample_labels.gpkg", layer="crossings")
    src = open_imagery(SAMPLE / "paris_sample_ortho.tif")
    yield labels, src
    src.close()


def test_sample_scene_walking_bearings(sample_scene):
    import shapely

    labels, src = sample_scene
    vis = labels[labels.visible_fraction >= 0.5]
    assert len(vis) >= 10 and (vis["style"] == "diagonal").sum() >= 10
    errs, diag = [], []
    for _, r in vis.iterrows():
        c = r.geometry.centroid
        chip = src.read_chip((c.x, c.y), size_m=30, gsd=0.1, crs=labels.crs)
        fp = shapely.transform(r.geometry, lambda xy, ch=chip: np.column_stack(ch.world_to_pixel(xy[:, 0], xy[:, 1])))
        res = orient_in_chip(chip, fp)
        at = (fp.centroid.x, fp.centroid.y)
        b = image_angle_to_bearing(res.crossing_angle_deg, chip.transform, chip.crs, at=at)
        e = angle_error(b, r.crossing_bearing_deg) if np.isfinite(b) else 90.0
        errs.append(e)
        if r["style"] == "diagonal":
            diag.append(e)
    errs, diag = np.array(errs), np.array(diag)
    assert np.median(errs) <= 0.5 and np.percentile(errs, 90) <= 2.0, np.round(errs, 2)
    # the diagonal ones on their own (before the band fit they were 10-34° off: their skew)
    assert np.median(diag) <= 0.5 and (diag <= 2.0).mean() >= 0.8, np.round(diag, 2)


def test_orient_crossings_skew_of_diagonal_sample_crossings(sample_scene):
    labels, _src = sample_scene
    sel = labels[(labels["style"] == "diagonal") & (labels.visible_fraction >= 0.95)].head(5)
    assert len(sel) == 5
    roads = []
    for _, r in sel.iterrows():  # a straight road along the stripes through each crossing
        a = math.radians(r.stripe_grid_bearing_deg)
        c = r.geometry.centroid
        roads.append(LineString([(c.x - 20 * math.sin(a), c.y - 20 * math.cos(a)),
                                 (c.x + 20 * math.sin(a), c.y + 20 * math.cos(a))]))
    out = orient_crossings(sel, SAMPLE / "paris_sample_ortho.tif",
                           roads=gpd.GeoDataFrame(geometry=roads, crs=labels.crs), crop_m=30.0)
    for (_, r), (_, o) in zip(sel.iterrows(), out.iterrows(), strict=True):
        assert angle_error(o.crossing_bearing_deg, r.crossing_bearing_deg) <= 2.0
        assert angle_error(o.stripe_bearing_deg, r.stripe_bearing_deg) <= 1.0
        # skew_deg = walking bearing - (road bearing + 90): the painted skew (its magnitude; the
        # renderer's sign follows its own road normal)
        assert abs(abs(o.skew_deg) - abs(r.skew_deg)) <= 2.0, (o.skew_deg, r.skew_deg)
        expected = _signed(r.crossing_bearing_deg - (r.stripe_bearing_deg + 90.0))
        assert abs(o.skew_deg - expected) <= 2.0


def test_band_measured_tells_a_straight_band_from_a_hidden_one():
    """``band_measured``: True when the band was seen (skewed or straight), False when too few whole
    stripes are visible; a diagonal crossing whose footprint covers the middle of its paint only
    cannot be told from an ordinary one, and says so."""
    from shapely import affinity
    from shapely.geometry import Polygon

    rng = np.random.default_rng(4243)
    seen, errs = 0, []
    conds = ("clean", "partly_shaded", "noisy", "diagonal")
    for i in range(16):
        gsd = float(rng.uniform(0.05, 0.2))
        spec = random_spec(rng, angle=float(rng.uniform(0, 180)), gsd=gsd)
        if conds[i % 4] == "diagonal":
            spec = with_skew(spec, random_skew(rng))
        img, info = render_crossing(spec, conds[i % 4], seed=700 + i)
        res = estimate_orientation(img, gsd=gsd, footprint=info["bbox_px"])
        seen += res.band_measured
        errs.append(angle_error(res.crossing_angle_deg, spec.crossing_angle_deg))
    assert seen >= 14 and max(errs) <= 1.0, (seen, np.round(errs, 2))
    hidden = []
    for i in range(6):
        spec = with_skew(random_spec(rng, angle=float(rng.uniform(0, 180)), gsd=0.1), random_skew(rng))
        img, info = render_crossing(spec, "diagonal", seed=800 + i)
        fp = Polygon(info["footprint_px"])
        res = estimate_orientation(img, gsd=0.1, footprint=affinity.scale(fp, 0.5, 0.5, origin=fp.centroid))
        assert _err(res, spec) <= 1.0  # the stripes are still found ...
        hidden.append(res.band_measured)
        # ... but not the band: the walking direction falls back to their perpendicular
        assert res.skew_deg == 0.0 and angle_error(res.crossing_angle_deg, spec.crossing_angle_deg) >= 5.0
    assert not any(hidden), hidden
    ls = estimate_orientation(img, gsd=0.1, footprint=info["bbox_px"], method="linescan")
    assert not ls.band_measured


@pytest.mark.parametrize("method", ["default", "linescan"])
@pytest.mark.parametrize("level", [0, 128, 255])
def test_a_blank_crop_has_no_orientation(method, level):
    """All white, black or grey: NaN angles and no stripes (the default estimator gave 79.5° with
    a stripe width of 28.5 m on white, and orient_crossings wrote bearings from it)."""
    r = estimate_orientation(np.full((240, 240, 3), level, np.uint8), gsd=0.1, method=method)
    assert math.isnan(r.stripe_angle_deg) and math.isnan(r.crossing_angle_deg) and r.stripe_count == 0
    assert r.confidence == 0.0


def test_orientation_inputs_are_checked():
    from zebra_gis.errors import OptionError

    img = np.full((242, 400, 3), 90, np.uint8)
    img[:, ::10] = 230
    for c in [(3609, 646), (-500, -500), (float("nan"), 10)]:
        with pytest.raises(OptionError, match="centre"):
            estimate_orientation(img, gsd=0.1, center=c, method="linescan")
    with pytest.raises(OptionError, match="crop_m"):
        estimate_orientation(img, gsd=0.1, crop_m=float("nan"))
    with pytest.raises(OptionError, match="non-finite vertex"):
        estimate_orientation(img, gsd=0.1, footprint=Polygon([(10, 10), (50, 10), (float("nan"), 40), (10, 40)]))


def test_the_default_estimator_runs_blas_on_one_thread(monkeypatch):
    # thousands of tiny least-squares solves per crossing: a threaded BLAS spends more in waking its
    # threads than in the arithmetic (with another process on the second core, ~10x slower per call)
    from threadpoolctl import threadpool_info

    import zebra_gis.orientation as O

    def blas_threads():
        return [lib["num_threads"] for lib in threadpool_info() if lib["user_api"] == "blas"]

    from threadpoolctl import threadpool_limits

    limits = threadpool_limits(limits=2, user_api="blas")  # as numpy's OpenBLAS on a 2-core machine
    before = blas_threads()
    seen = []
    real = O._estimate_default
    monkeypatch.setattr(O, "_estimate_default", lambda p: seen.append(blas_threads()) or real(p))
    spec = CrossingSpec(30.0, 0.1, 7, 0.5, 0.5, 3.0, 16.0)
    img, info = render_crossing(spec, "clean", seed=3)
    res = O.estimate_orientation(img, gsd=0.1, footprint=info["footprint_px"])
    assert before and seen == [[1] * len(before)]
    assert angle_error(res.stripe_angle_deg, 30.0) < 1.0
    assert blas_threads() == before  # restored after the call
    limits.restore_original_limits()
    assert before == [2] * len(before)


def test_linescan_kmeans_is_the_exact_two_means_and_leaves_opencvs_generator_alone():
    from zebra_gis.orientation import _kmeans_paint

    rng = np.random.default_rng(3)
    v = np.concatenate([rng.normal(90, 12, 300), rng.normal(200, 20, 120)]).clip(0, 255)
    v = v.astype(np.uint8)
    centre, paint = _kmeans_paint(v)
    # brute force over every threshold: the least within-cluster sum of squares
    best = min(((np.var(v[v <= t]) * (v <= t).sum() + np.var(v[v > t]) * (v > t).sum()), t)
               for t in np.unique(v)[:-1])
    assert np.array_equal(paint, v > best[1])
    assert abs(centre - 0.5 * (v[~paint].mean() + v[paint].mean())) < 1e-9
    assert 0.27 < paint.mean() < 0.30  # the 120 bright of 420
    # a caller's OpenCV random sequence is not reseeded by the line scan
    img = np.where(_stripe_image(30.0, n=6), 220, 80).astype(np.uint8)
    draws = []
    for scan in (False, True):
        cv2.setRNGSeed(99)
        if scan:
            estimate_orientation(img, gsd=0.05, method="linescan")
        out = np.zeros(4, np.float32)
        cv2.randu(out, 0.0, 1.0)
        draws.append(out)
    assert np.array_equal(draws[0], draws[1])


# ---------------------------------------------------------------------------------------------
# a dark, opaque, straight-edged area over the footprint (a black bus or truck roof, a deep
# building shadow, an undeclared black no-data collar): 7 stripes at 0.10 m/px, 18 angles, grey 10
# over the top of the footprint's box. Before step 0b: 35 % of the box max 50°, 50 % median 43°
# (35-40° with the benchmark's random stripe geometry); declared in Chip.valid, 50 % still had a
# 59.9° crossing (the window's 0.4 m margin grew back into the mask).

_OCC_GSD = 0.10
_OCC_ANGLES = [float(a) for a in range(0, 180, 10)]


def _occluder_spec(angle: float, seed: int, random_geometry: bool) -> CrossingSpec:
    w, g, length = 0.5, 0.5, 4.0
    if random_geometry:  # the benchmark's ranges, 7 stripes
        rng = np.random.default_rng(seed + 5000)
        w, g, length = (float(rng.uniform(0.4, 0.6)), float(rng.uniform(0.4, 0.8)),
                        float(rng.uniform(2.5, 6.0)))
    cl = 7 * w + 6 * g
    return CrossingSpec(angle, _OCC_GSD, 7, w, g, length, max(cl, length) + 5.0)


def _occluded_errors(frac: float, *, random_geometry: bool, declare: bool):
    errs, confs = [], []
    for i, angle in enumerate(_OCC_ANGLES):
        spec = _occluder_spec(angle, 100 + i, random_geometry)
        img, info = render_crossing(spec, "clean", seed=100 + i)
        img = img.copy()
        x0, y0, x1, y1 = info["bbox_px"].bounds
        rows = np.arange(img.shape[0]) + 0.5
        cols = np.arange(img.shape[1]) + 0.5
        area = ((rows >= y0) & (rows <= y0 + frac * (y1 - y0)))[:, None] & ((cols >= x0) & (cols <= x1))[None, :]
        img[area] = 10
        chip = Chip(img, Affine(_OCC_GSD, 0, 500000, 0, -_OCC_GSD, 6650000), CRS.from_epsg(32631), _OCC_GSD,
                    (500000.0, 6650000.0), valid=~area if declare else None)
        res = orient_in_chip(chip, info["bbox_px"], method="default")
        errs.append(angle_error(res.stripe_angle_deg, spec.stripe_angle_deg)
                    if np.isfinite(res.stripe_angle_deg) else 90.0)
        confs.append(res.confidence)
    return np.asarray(errs), np.asarray(confs)


@pytest.mark.parametrize("random_geometry", [False, True])
@pytest.mark.parametrize("frac", [0.35, 0.5])
def test_dark_opaque_area_over_the_footprint(frac, random_geometry):
    errs, confs = _occluded_errors(frac, random_geometry=random_geometry, declare=False)
    assert np.median(errs) <= 0.2, errs  # the same as without the area (0.01-0.06°)
    assert errs.max() <= 1.0, errs  # was 50-90°
    assert np.median(confs) >= 0.9, confs


def test_dark_area_declared_as_no_data():
    errs, _ = _occluded_errors(0.5, random_geometry=True, declare=True)
    assert errs.max() <= 1.0, errs  # was 59.9° (the window's margin reached past the mask)


def test_dark_area_over_two_thirds_of_the_footprint():
    errs, confs = _occluded_errors(0.65, random_geometry=True, declare=False)
    assert np.median(errs) <= 0.3, errs  # was median 45°, 16 of 18 over 2°
    assert errs.max() <= 2.0, errs


# a 2.5 x 10 m black bus (grey 10) lying along the walking direction over the middle of the
# stripes (the occluder tests' fixed geometry: 7 stripes 0.5/0.5 m x 4 m, 0.10 m/px, 18 angles):
# two rows of 0.75 m stubs are left. Before the stripe model chose among close spectral
# candidates (and its extent spanned the rows without data), centred: 10 of 18 over 2°, max
# 49.8° (a lattice direction through both rows of stubs won); turned 7° off the walking
# direction: 3 and 5 of 18 over 2°, max 26.3°.


def _bus_image(spec: CrossingSpec, seed: int, *, bus_deg: float = 0.0):
    img, info = render_crossing(spec, "clean", seed=seed)
    img = img.copy()
    cx, cy = info["center_px"]
    a = math.radians(spec.stripe_angle_deg + bus_deg)
    yy, xx = np.mgrid[0:img.shape[0], 0:img.shape[1]]
    x, y = (xx + 0.5 - cx) * spec.gsd, (yy + 0.5 - cy) * spec.gsd
    along = x * math.cos(a) + y * math.sin(a)  # the bus's long axis: the walking direction
    across = x * math.sin(a) - y * math.cos(a)
    img[(np.abs(along) <= 5.0) & (np.abs(across) <= 1.25)] = 10
    return img, info


def _bus_errors(bus_deg: float = 0.0) -> np.ndarray:
    errs = []
    for i, angle in enumerate(_OCC_ANGLES):
        spec = _occluder_spec(angle, 100 + i, False)
        img, info = _bus_image(spec, 100 + i, bus_deg=bus_deg)
        res = estimate_orientation(img, gsd=_OCC_GSD, footprint=info["bbox_px"])
        errs.append(_err(res, spec) if np.isfinite(res.stripe_angle_deg) else 90.0)
    return np.asarray(errs)


def test_bus_along_the_walking_direction_over_the_middle_of_the_stripes():
    errs = _bus_errors()
    assert np.median(errs) <= 0.2, errs  # was 15.5°
    assert errs.max() <= 1.0, errs  # was 49.8° (10 of 18 over 2°)


@pytest.mark.parametrize("bus_deg", [-7.0, 7.0])
def test_bus_turned_off_the_walking_direction(bus_deg):
    errs = _bus_errors(bus_deg)
    assert (errs > 2.0).sum() <= 1, errs  # was 5 (-7°) and 3 (+7°) of 18, max 15.9° and 26.3°


def test_the_stripe_model_spans_the_rows_hidden_by_a_bus():
    """The model's stripe ends are the outer ends of both rows of stubs (4 m apart), not those
    of one row: rows without data do not end the stripes' extent."""
    from zebra_gis.orientation import (
        _U0,
        _U1,
        _downsample,
        _model_refine,
        _normalise,
        _prepare,
        _window,
        _without_opaque,
    )

    spec = _occluder_spec(50.0, 105, False)
    img, info = _bus_image(spec, 105)
    p = _without_opaque(_prepare(orientation_window(img, gsd=_OCC_GSD, footprint=info["bbox_px"])))
    p = _downsample(p, 0.15)
    win = _window(p)
    n = _normalise(p.gray, p.gsd, win > 0)
    phi, _, fit = _model_refine(p, n, win, 50.0, 1.0 / p.gsd, 0.0)
    assert abs(phi - 50.0) <= 0.3  # was 0.52°
    assert (fit["params"][_U1] - fit["params"][_U0]) * p.gsd == pytest.approx(4.0, abs=0.3)  # was 1.05 m
    assert fit["r2"] >= 0.8  # was 0.46


# --- cases found by mutation testing (thirty-third session): each fails on a plausible slip


def test_skew_to_road_is_in_the_half_open_range():
    """Skew_to_road_deg is in (-90, 90]: a walk along the road is +90, never -90."""
    from zebra_gis.orientation import skew_to_road_deg

    assert skew_to_road_deg(0.0, 0.0) == 90.0 and skew_to_road_deg(90.0, 0.0) == 0.0
    assert skew_to_road_deg(100.0, 0.0) == pytest.approx(10.0) and skew_to_road_deg(80.0, 0.0) == pytest.approx(-10.0)
    assert np.isnan(skew_to_road_deg(np.nan, 0.0))


def test_image_angles_and_bearings_come_back_in_0_180_for_any_input_angle():
    """The tests above compare undirected errors, which hide
    a result outside [0, 180); on a north-up raster on the central meridian an image angle of 190
    is the bearing 10, and a bearing of 350 the image angle 170."""
    from affine import Affine
    from pyproj import Transformer

    from zebra_gis.orientation import bearing_to_image_angle, image_angle_to_bearing

    x, y = Transformer.from_crs(4326, 32631, always_xy=True).transform(3.0, 50.0)
    t = Affine(0.1, 0, x, 0, -0.1, y)
    for a in range(0, 360, 15):
        b = image_angle_to_bearing(float(a) + 0.5, t, "EPSG:32631")
        assert 0.0 <= b < 180.0 and b == pytest.approx((a + 0.5) % 180.0, abs=0.01)
        c = bearing_to_image_angle(float(a) + 0.5, t, "EPSG:32631")
        assert 0.0 <= c < 180.0 and c == pytest.approx((a + 0.5) % 180.0, abs=0.01)


def test_image_angle_to_bearing_uses_the_convergence_where_it_is_measured():
    """A 10 m/px raster from zone 31's central meridian at 60 N; the
    image-up direction 200 km east (at=(20000, 0)) is grid north there, ~2.9 deg east of true
    north, and at the origin it is true north."""
    from affine import Affine
    from pyproj import Proj, Transformer

    from zebra_gis.orientation import image_angle_to_bearing

    x, y = Transformer.from_crs(4326, 32631, always_xy=True).transform(3.0, 60.0)
    t = Affine(10.0, 0, x, 0, -10.0, y)
    lon, lat = Transformer.from_crs(32631, 4326, always_xy=True).transform(*(t @ (20000, 0)))
    conv = Proj("EPSG:32631").get_factors(lon, lat).meridian_convergence
    assert conv > 2.5
    assert image_angle_to_bearing(0.0, t, "EPSG:32631", at=(0, 0)) == pytest.approx(0.0, abs=0.01)
    assert image_angle_to_bearing(30.0, t, "EPSG:32631", at=(20000, 0)) == pytest.approx(30.0 + conv, abs=0.02)


@pytest.mark.parametrize("gamma", [3.0, 5.0])
def test_underexposed_imagery_is_not_taken_for_a_dark_opaque_area(gamma):
    """Very dark asphalt (gamma 3-5: asphalt ~12 or less of 255, paint ~150) is partly set aside
    by step 0b as flat and dark; what is left still measures the stripes as on the original."""
    errs = []
    for i, angle in enumerate(range(0, 180, 20)):
        spec = CrossingSpec(float(angle), 0.10, 7, 0.5, 0.5, 4.0, 14.0)
        img, info = render_crossing(spec, "clean", seed=i)
        dark = np.clip(255 * (img / 255.0) ** gamma, 0, 255).astype(np.uint8)
        chip = Chip(dark, Affine(0.1, 0, 500000, 0, -0.1, 6650000), CRS.from_epsg(32631), 0.1, (500000.0, 6650000.0))
        res = orient_in_chip(chip, info["bbox_px"], method="default")
        errs.append(angle_error(res.stripe_angle_deg, spec.stripe_angle_deg))
    assert max(errs) <= 0.3, errs


# --- stripes almost parallel to the pixel rows or columns (north-up grids)
# The benchmark renderer rasterises the stripes on a 2 x 2 (< 0.15 m/px) or 4 x 4 grid of point
# samples per pixel, so a stripe edge moves in steps of 1/2 (1/4) px: a 4 m stripe turned
# 0.25-0.5 deg off an axis (0.17-0.35 px end to end at 0.10 m/px) is drawn with one step or
# none, and the estimator measured 0.2-0.5 deg off there (thirty-fourth session). With each
# pixel's coverage computed on a 16 x 16 sub-grid (what a camera integrates) the same crossings
# were within 0.11 deg, now 0.03 deg: most of that bias was the renderer's, not the estimator's.


def _area_stripes(angle_deg: float, *, gsd: float = 0.10, shift_px: float = 0.0,
                  ss: int = 16, seed: int = 0) -> tuple[np.ndarray, Polygon]:
    """Seven 0.5/0.5 m x 4 m stripes (long axis along ``angle_deg``) with each pixel's paint
    coverage averaged over an ``ss x ss`` grid of sub-samples, shifted ``shift_px`` right and
    0.7 x that down (see ``render_area_integrated``)."""
    off = shift_px * gsd
    return render_area_integrated(angle_deg, gsd, off=(off, 0.7 * off), seed=seed, ss=ss)


_NEAR_AXIS = (0.25, 0.5, 89.5, 89.75, 179.5)


def _near_axis_errors(ss: int) -> np.ndarray:
    errs = []
    for i, a in enumerate(_NEAR_AXIS):
        for shift in (0.0, 0.55):
            img, fp = _area_stripes(a, shift_px=shift, ss=ss, seed=i)
            res = estimate_orientation(img, gsd=0.10, footprint=fp)
            errs.append(angle_error(res.stripe_angle_deg, a))
    return np.asarray(errs)


def test_stripes_near_the_pixel_axes_are_measured_to_a_few_hundredths_of_a_degree():
    """0.25-0.5 deg off the rows or columns at 0.10 m/px, two sub-pixel shifts, pixel coverage
    integrated: max 0.034 deg (was 0.094 deg with the edge fit's 1-px pre-smoothing, which left
    the edges' sub-pixel phase in the slope where it stays the same along the whole stripe)."""
    errs = _near_axis_errors(16)
    assert errs.max() <= 0.05, errs


def test_near_axis_check_sees_the_renderers_half_pixel_steps():
    """The check above is sensitive: the same crossings with a 2 x 2 sub-grid (the benchmark
    renderer's at < 0.15 m/px, edges in steps of 1/2 px) are off by 0.24-0.52 deg."""
    errs = _near_axis_errors(2)
    assert errs.min() >= 0.2 and errs.max() >= 0.45, errs


# --- cases found by mutation testing (round 3) ---


def test_default_estimator_measures_the_band_along_and_across():
    """Width (along the stripes) and length (along the band: the kerb-to-kerb length over
    cos(skew) on a diagonal crossing) within 0.15 m; the period within 1 cm."""
    spec = CrossingSpec(stripe_angle_deg=63.0, gsd=0.08, n_stripes=8, stripe_width_m=0.5,
                        gap_m=0.6, stripe_length_m=4.0, size_m=14.0)
    img, info = render_crossing(spec, "clean", seed=3)
    res = estimate_orientation(img, gsd=spec.gsd, footprint=info["footprint_px"])
    assert res.crossing_width_m == pytest.approx(4.0, abs=0.15)
    assert res.crossing_length_m == pytest.approx(8.2, abs=0.1)
    assert res.stripe_period_m == pytest.approx(1.1, abs=0.01)
    for skew, gsd in ((25.0, 0.1), (-20.0, 0.08)):
        sp = with_skew(CrossingSpec(70.0, gsd, 7, 0.5, 0.6, 4.0, 12.0), skew)
        img, info = render_crossing(sp, "diagonal", seed=7)
        res = estimate_orientation(img, gsd=gsd, footprint=info["footprint_px"])
        assert res.skew_deg == pytest.approx(skew, abs=0.5) and res.band_measured
        assert res.crossing_length_m == pytest.approx(sp.crossing_length_m / math.cos(math.radians(skew)), abs=0.15)
        assert res.crossing_width_m == pytest.approx(4.0, abs=0.15)


def test_confidence_of_two_and_three_stripes():
    """Confidence is the stripe model's fit times (count - 1) / 3: a third for two clean stripes,
    two thirds for three."""
    for n, want in ((2, 1 / 3), (3, 2 / 3)):
        sp = CrossingSpec(40.0, 0.1, n, 0.5, 0.6, 4.0, 10.0)
        img, info = render_crossing(sp, "clean", seed=2)
        res = estimate_orientation(img, gsd=sp.gsd, footprint=info["footprint_px"])
        assert res.stripe_count == n
        assert res.confidence == pytest.approx(want, abs=0.01)


def test_linescan_statistics_on_a_clean_crossing():
    """The line scan's count, period (start to start), length (first start to last end) and
    confidence ((S across - S along) / S across) on eight clean stripes of period 1.1 m."""
    spec = CrossingSpec(stripe_angle_deg=63.0, gsd=0.08, n_stripes=8, stripe_width_m=0.5,
                        gap_m=0.6, stripe_length_m=4.0, size_m=14.0)
    img, info = render_crossing(spec, "clean", seed=3)
    res = estimate_orientation(img, gsd=spec.gsd, footprint=info["footprint_px"], method="linescan")
    assert angle_error(res.stripe_angle_deg, 63.0) < 1.0
    assert res.stripe_count == 8
    assert res.stripe_period_m == pytest.approx(1.1, abs=0.05)
    assert res.crossing_length_m == pytest.approx(8.2, abs=0.1)
    assert res.confidence == pytest.approx(1.0)


def test_confidence_on_plain_asphalt_is_near_zero():
    """The stripe model explains ~3 % of plain asphalt (R² / 0.5 scales it): 0.04, not merely < 0.4."""
    rng = np.random.default_rng(0)
    g = 95 + cv2.GaussianBlur(rng.normal(0, 6, (120, 120)).astype(np.float32), (0, 0), 5) * 4
    g = g + rng.normal(0, 5, g.shape)
    res = estimate_orientation(np.clip(g, 0, 255).astype(np.uint8), gsd=0.1)
    assert res.confidence < 0.06


# --- cases found by mutation testing (round 3c) ---


def test_a_skew_set_aside_at_a_coarse_gsd_is_not_reported_as_a_measured_band():
    """At 0.155 m/px the band of this -7.9° diagonal crossing (pattern B) is seen skewed by more
    than ``_BAND_CHECK_DEG`` (6°) at the final stripe angle, but the skew is set aside: the walking
    direction is the stripes' perpendicular (7.4° off), and ``band_measured`` says it was not
    checked against the band (it said True when any band was seen)."""
    sp = CrossingSpec(67.23291454430733, 0.1546435131373603, 8, 0.4119994972720205, 0.5109274437229913,
                      3.3031804424049604, 11.872488084237103, -7.874117768716606)
    img, info = render_crossing(sp, "pattern_b", seed=932)
    res = estimate_orientation(img, gsd=sp.gsd, footprint=info["bbox_px"])
    assert res.skew_deg == 0.0 and not res.band_measured
    assert _err(res, sp) == pytest.approx(0.43, abs=0.05)
    assert angle_error(res.crossing_angle_deg, sp.crossing_angle_deg) == pytest.approx(7.45, abs=0.05)


def test_stripe_extent_is_sub_pixel_and_needs_contrast():
    """The run above half the high level starts 0.375 px into row 2 (0.2 -> 1.0 crossing 0.5) and
    ends 0.43 px into row 11 (0.8 -> 0.1); a dip of two rows is bridged with ``close=2``, not with
    ``close=0``; a quarter of the contrast (90th percentile 0.25 < 0.3) or a run touching an
    invalid row gives None."""
    from zebra_gis.orientation import _stripe_extent

    q = np.array([0, 0, 0.2, 1, 1, 1, 1, 1, 1, 1, 1, 0.8, 0.1, 0, 0], float)
    ok = np.ones(len(q), bool)
    assert _stripe_extent(q, ok, 2) == pytest.approx((2.375, 11 + 0.3 / 0.7))
    dip = q.copy()
    dip[6] = 0.3
    assert _stripe_extent(dip, ok, 2) == pytest.approx((2.375, 11 + 0.3 / 0.7))
    assert _stripe_extent(dip, ok, 0) == pytest.approx((6 + 0.2 / 0.7, 11 + 0.3 / 0.7))
    assert _stripe_extent(0.25 * q, ok, 2) is None
    cut = ok.copy()
    cut[2] = False
    assert _stripe_extent(q, cut, 2) is None


def test_close_gaps_and_the_robust_line_through_the_stripe_centres():
    """``_close_gaps`` fills one-sample gaps only; ``_robust_line`` sets aside a 10-px outlier,
    keeps the nine points within 3 sigma (±0.1 px noise) and fits them by least squares: slope
    0.4951, rms 0.0829 over 9 - 2 degrees of freedom, standard error 0.0091."""
    from zebra_gis.orientation import _close_gaps, _robust_line

    v = np.array([[1, 0, 1, 0, 0, 1, 1, 0, 1]], bool)
    assert _close_gaps(v).astype(int).tolist() == [[1, 1, 1, 0, 0, 1, 1, 1, 1]]
    x = np.arange(10.0)
    y = 2 + 0.5 * x + np.array([0.1, -0.1, 0.05, -0.05, 0.1, 0, -0.1, 0.05, -0.05, 0.0])
    y[5] += 10.0
    b, se, rms, inl = _robust_line(x, y, floor=0.05)
    assert inl.astype(int).tolist() == [1, 1, 1, 1, 1, 0, 1, 1, 1, 1]
    assert b == pytest.approx(0.495135, abs=1e-6)
    assert rms == pytest.approx(0.082854, abs=1e-6) and se == pytest.approx(0.009137, abs=1e-6)


def test_a_diagonal_crossing_with_a_painted_pattern_keeps_its_band():
    """Pattern A (a shade gradient and a dark band across the paint) on a 34.4° diagonal crossing
    at 0.169 m/px: stripes measured far shorter or longer than the median are left out of the band
    fit, and the skew is measured (34.34°; the walking direction within 0.1°). Fitted with them,
    the band was not seen: skew 0, walking direction 34.4° off."""
    sp = CrossingSpec(124.71022434995764, 0.16872853161850498, 11, 0.40828902991163774, 0.6556177899088318,
                      5.725687394695173, 18.284419453390456, 34.380394022247486)
    img, info = render_crossing(sp, "pattern_a", seed=968)
    res = estimate_orientation(img, gsd=sp.gsd, footprint=info["footprint_px"])
    assert res.band_measured and res.skew_deg == pytest.approx(34.34, abs=0.1)
    assert angle_error(res.crossing_angle_deg, sp.crossing_angle_deg) <= 0.1



def _marked_street_tif(tmp_path):
    """An 8-stripe crossing (stripes at 35°) on a street with other paint: lane edge lines along
    the road 0.4 m beyond the stripe ends, stop lines 2.5 m before and after the crossing, and a
    row of seven bars 9 m down the road."""
    from zebra_gis.imagery.geotiff import write_geotiff

    spec = CrossingSpec(stripe_angle_deg=35.0, gsd=0.1, n_stripes=8, stripe_width_m=0.5,
                        gap_m=0.6, stripe_length_m=4.0, size_m=40.0)
    img, info = render_crossing(spec, "clean", seed=11)
    img = np.ascontiguousarray(img)
    c = np.array(info["center_px"], float)
    u = np.array([math.sin(math.radians(35.0)), -math.cos(math.radians(35.0))])  # along the road
    v = np.array([math.sin(math.radians(125.0)), -math.cos(math.radians(125.0))])  # walking
    px = 1.0 / spec.gsd

    def line(a, b, w_m):
        cv2.line(img, (int(round(a[0])), int(round(a[1]))), (int(round(b[0])), int(round(b[1]))),
                 (235, 235, 235), max(1, int(round(w_m * px))), cv2.LINE_AA)

    for s in (-1, 1):
        a = c + s * 2.4 * px * u  # lane edge lines
        line(a - 18 * px * v, a + 18 * px * v, 0.15)
        a = c + s * 6.5 * px * v  # stop lines
        line(a - 2.2 * px * u, a + 2.2 * px * u, 0.3)
    for k in range(-3, 4):  # bars 9 m down the road
        a = c + 9.0 * px * u + k * 1.0 * px * v
        line(a - 0.6 * px * u, a + 0.6 * px * u, 0.5)
    x0, y0 = Transformer.from_crs(4326, 32631, always_xy=True).transform(5.9, 60.0)
    t = Affine(0.1, 0, x0, 0, -0.1, y0)
    path = tmp_path / "street.tif"
    write_geotiff(path, img, t, "EPSG:32631", cog=False, overviews=False)
    fp = Polygon([t @ xy for xy in info["footprint_px"].exterior.coords])
    return path, spec, t, c, u * px, v * px, fp


def test_a_point_off_centre_beside_other_markings_is_measured_like_a_footprint(tmp_path):
    """A crossing given as a point 1-3 m off the painted centre (a hand-mapped OSM node), on a
    street with lane lines, stop lines and other bars in the 24 m crop, gets the footprint's
    stripe count (8) and bearing within 0.5°; the whole-crop analysis of points took the other
    paint for the crossing on two of the six (bearing errors of 90°)."""
    path, spec, t, c, u, v, fp = _marked_street_tif(tmp_path)
    to_ll = Transformer.from_crs(32631, 4326, always_xy=True)
    conv = Proj("EPSG:32631").get_factors(*to_ll.transform(*(t @ tuple(c)))).meridian_convergence
    expected = (spec.crossing_angle_deg + conv) % 180
    # (across the road, along it) in metres
    offsets = [(0.0, 0.0), (2.0, 0.0), (-3.0, 0.0), (0.0, 1.5), (0.0, -2.0), (1.5, 1.5)]
    pts = [Point(t @ tuple(c + da * v + du * u)) for da, du in offsets]
    out = orient_crossings(gpd.GeoDataFrame(geometry=pts, crs=32631), path)
    errs = [angle_error(b, expected) for b in out.crossing_bearing_deg]
    assert max(errs) < 0.5, errs
    assert list(out.stripe_count) == [8] * len(offsets)
    out_fp = orient_crossings(gpd.GeoDataFrame(geometry=[fp], crs=32631), path)
    assert out_fp.stripe_count.iloc[0] == 8
    assert angle_error(out_fp.crossing_bearing_deg.iloc[0], expected) < 0.5


# --- cases found by mutation testing (fortieth session)


def test_linescan_tie_arc_must_be_under_45_degrees():
    """_TIE_ARC_DEG is a strict bound: two equal runs whose arc spans 44° give its centre, 45°
    the first run's."""
    from zebra_gis.orientation import _TIE_ARC_DEG, _tie_centre

    assert _TIE_ARC_DEG == 45.0
    a = np.arange(180.0)
    t44, t45 = np.zeros(180, bool), np.zeros(180, bool)
    t44[[10, 11, 12, 52, 53, 54]] = True    # from 10° to 54°
    t45[[10, 11, 12, 53, 54, 55]] = True    # from 10° to 55°
    assert _tie_centre(a, t44) == 32.0
    assert _tie_centre(a, t45) == 11.0


def test_linescan_period_is_the_median_step_over_a_missing_stripe():
    """Eight stripes of period 1 m (20 px at 0.05 m) with the third worn away: the steps between
    stripe starts are 1, 2, 1, 1, 1, 1 m; the period is their median, 1 m (the mean is 1.33 m)."""
    binary = _stripe_image(0.0, n=8, width=10, gap=10, length=80)
    binary[:, 60:80] = False      # the third stripe (columns 65-74)
    img = np.where(binary, 220, 80).astype(np.uint8)
    res = estimate_orientation(img, gsd=0.05, method="linescan")
    assert angle_error(res.stripe_angle_deg, 0.0) <= 1.0
    assert res.stripe_count == 7
    assert res.stripe_period_m == pytest.approx(1.0, abs=0.05)
    assert res.crossing_length_m == pytest.approx(7.5, abs=0.1)


def _stripe_model_raw_reference(model, th, ks):
    """The stripe model's columns as computed before its parts were kept (the formula verbatim)."""
    import zebra_gis.orientation as O

    f32 = np.float32

    def step(z):
        return 0.5 * (1.0 + np.tanh(0.7978846 * (z + 0.044715 * z * z * z)))

    ux, uy = O._direction(th[O._PHI])
    vx, vy = O._direction(th[O._PHI] + 90.0)
    t = model.x * f32(vx) + model.y * f32(vy)
    u = model.x * f32(ux) + model.y * f32(uy) - f32(th[O._SHEAR]) * t
    s = f32(1.0 / math.exp(th[O._LSIG]))
    eu = step((u - f32(th[O._U0])) * s) - step((u - f32(th[O._U1])) * s)
    per, wid, sig = float(th[O._PER]), float(th[O._WID]), 1.0 / float(s)
    reach = int(math.ceil((wid + 8.0 * sig) / per)) + 1
    K = len(ks)
    if reach >= K:
        ta = (t[:, None] - (th[O._T0] + ks * th[O._PER]).astype(f32)[None, :]) * s
        S = (step(ta) - step(ta - f32(wid) * s)) * eu[:, None]
        tot = S.sum(axis=1)
        return np.concatenate([S, (tot * t / f32(50.0))[:, None], (tot * u / f32(50.0))[:, None]], axis=1)
    S = np.zeros((len(t), K + 2), np.float32)
    kmin = np.floor((t - f32(th[O._T0] + wid + 4.0 * sig)) / f32(per)).astype(np.int64)
    rows = np.arange(len(t))
    for o in range(reach + 1):
        k = kmin + o
        j = k - int(ks[0])
        ok = (j >= 0) & (j < K)
        ta = (t[ok] - (f32(th[O._T0]) + k[ok].astype(f32) * f32(per))) * s
        S[rows[ok], j[ok]] = (step(ta) - step(ta - f32(wid) * s)) * eu[ok]
    tot = S[:, :K].sum(axis=1)
    S[:, K] = tot * t / f32(50.0)
    S[:, K + 1] = tot * u / f32(50.0)
    return S


def test_stripe_model_parts_are_reused_and_its_columns_equal_the_formula_bit_for_bit(monkeypatch):
    """The stripe model keeps the parts a Jacobian sweep repeats (frame, envelope, stripe
    profiles): on 600 parameter sets (40 random bases, each with a sweep of its eight parameters
    and a repeat, shear 0.0 / -0.0 / skewed, few and many stripes: both the dense and the
    per-pixel branch) its columns, the high-passed columns and the smooth step equal the formula
    computed afresh, bit for bit; a sweep evaluates the smooth step at most 2/3 as often."""
    import zebra_gis.orientation as O

    rng = np.random.default_rng(40)
    h, w = 90, 120
    gray = np.clip(rng.normal(110, 25, (h, w)), 0, 255).astype(np.uint8)
    yy, xx = np.mgrid[0:h, 0:w]
    win = np.clip(1.2 - np.hypot((xx - 60) / 50, (yy - 45) / 36), 0, 1).astype(np.float32)
    model = O._StripeModel(gray, win, 60.0, 45.0, 0.1)
    steps = []
    real = O._smooth_step
    monkeypatch.setattr(O, "_smooth_step", lambda z: steps.append(1) or real(z))
    n_dense = n_sparse = 0
    ratios = []
    for b in range(40):
        per = float(rng.uniform(6, 14))
        th = np.array([rng.uniform(0, 180), rng.uniform(-per, 0), per, per * rng.uniform(0.3, 0.7),
                       rng.uniform(-40, -10), rng.uniform(10, 40), math.log(rng.uniform(0.4, 2.0)),
                       [0.0, -0.0, float(rng.uniform(-0.5, 0.5))][b % 3]])
        ks = np.arange(-int(rng.integers(1, 7)), int(rng.integers(1, 7))) if b % 2 else np.arange(int(rng.integers(1, 3)))
        steps.clear()
        afresh = 0  # the smooth steps the formula evaluates for these sets
        sets = [th] + [th + O._MODEL_STEPS * (np.arange(8) == k) for k in range(8)] + [th.copy()]
        for th_k in sets:
            got = model.raw(th_k, ks)
            ref = _stripe_model_raw_reference(model, th_k, ks)
            assert got.dtype == ref.dtype and np.array_equal(got.view(np.uint32), ref.view(np.uint32)), (b, th_k)
            reach = int(math.ceil((th_k[O._WID] + 8.0 * math.exp(th_k[O._LSIG])) / th_k[O._PER])) + 1
            n_dense += reach >= len(ks)
            n_sparse += reach < len(ks)
            afresh += 4 if reach >= len(ks) else 2 + 2 * (reach + 1)
        ratios.append(len(steps) / afresh)
        for j in range(0, got.shape[1], 3):
            model._img[:] = 0.0
            model._img[model.sel] = got[:, j]
            assert np.array_equal(model._hp_sel(got[:, j]), model._hp(model._img * model.m)[model.sel])
    assert n_dense >= 60 and n_sparse >= 60, (n_dense, n_sparse)
    z = rng.normal(0, 3, 10_001).astype(np.float32)
    assert np.array_equal(real(z), 0.5 * (1.0 + np.tanh(0.7978846 * (z + 0.044715 * z * z * z))))
    # a sweep (base, eight parameters, a repeat) evaluates the step at most 2/3 as often as afresh
    assert max(ratios) <= 0.67, ratios


def test_orient_crossings_gives_footprint_diff_against_the_polygon_axis(crossing_tif):
    """``footprint_diff_deg`` from ``orient_crossings`` (it was the pipeline's only): for the
    painted footprint about 0°; for the same footprint turned 12° about its centre about 12°
    (the walking bearing is the paint's, the polygon's axis 12° away, both true bearings: the
    grid convergence, 2.5° here, taken off); NaN for a point, which has no footprint."""
    from shapely import affinity

    path, spec, (cx, cy), fp_world = crossing_tif
    lon, lat = Transformer.from_crs(32631, 4326, always_xy=True).transform(cx, cy)
    conv = Proj("EPSG:32631").get_factors(lon, lat).meridian_convergence
    expected_walk = (spec.crossing_angle_deg + conv) % 180
    turned = affinity.rotate(fp_world, -12.0, origin=fp_world.centroid)  # clockwise, as bearings run
    gdf = gpd.GeoDataFrame(geometry=[fp_world, turned, Point(cx, cy)], crs=32631)
    out = orient_crossings(gdf, path, crop_m=16.0)
    b = out["crossing_bearing_deg"].to_numpy()
    assert angle_error(b[0], expected_walk) < 0.5 and angle_error(b[1], expected_walk) < 1.0
    diff = out["footprint_diff_deg"].to_numpy()
    assert diff[0] < 0.5 and abs(diff[1] - 12.0) < 1.0 and np.isnan(diff[2])
    # the number itself: the bearing against the turned rectangle's true axis, worked out here
    x, y = np.asarray(turned.minimum_rotated_rectangle.exterior.coords).T
    axis = (math.degrees(math.atan2(x[1] - x[0], y[1] - y[0])) + conv) % 180
    d = angle_error(b[1], axis)
    assert diff[1] == pytest.approx(min(d, 90.0 - d), abs=0.05)
    assert list(out.columns[-len(ORIENTATION_COLUMNS):]) == list(ORIENTATION_COLUMNS)
