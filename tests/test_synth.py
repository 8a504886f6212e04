"""Synthetic orthophotos (zebra_gis.synth): label alignment, orientation, degradations, I/O, patches.

Data: ``sample_data/paris_sample.osm.bz2`` (ODbL, © OpenStreetMap contributors), a small bbox of it.
"""

from __future__ import annotations

import json
import math
import sqlite3
from pathlib import Path

import cv2
import numpy as np
import pyogrio
import pytest
import rasterio
import shapely
from affine import Affine
from pyproj import CRS
from shapely.geometry import Point, Polygon

from zebra_gis.errors import OutputExistsError
from zebra_gis.geo import grid_convergence_deg
from zebra_gis.roads import road_model_from_file
from zebra_gis.synth import (
    SynthOptions,
    build_scene,
    render_scene,
    write_scene,
    write_training_patches,
)
from zebra_gis.synth.degrade import apply_camera, draw_camera
from zebra_gis.synth.inputs import scene_inputs
from zebra_gis.synth.paint import Canvas, render_window
from zebra_gis.synth.patches import image_angle_deg, patch_transform
from zebra_gis.synth.scene import rng_for

OSM = Path(__file__).resolve().parents[1] / "sample_data" / "paris_sample.osm.bz2"
BBOX = (2.3590, 48.8622, 2.3615, 48.8638)  # ≈ 185 m × 180 m of the Marais
LUM = np.array([0.299, 0.587, 0.114])


@pytest.fixture(scope="module")
def model():
    return road_model_from_file(OSM, bbox=BBOX)


@pytest.fixture(scope="module")
def clean(model):
    """A scene with every degradation off (paint fully visible): label alignment is checkable."""
    return render_scene(model, bbox=BBOX, gsd=0.1, seed=3, options=SynthOptions(negatives=False).clean())


def _apply(T: Affine, x, y):
    """Affine applied to arrays (explicit, no operator overloading)."""
    x, y = np.asarray(x, float), np.asarray(y, float)
    return T.a * x + T.b * y + T.c, T.d * x + T.e * y + T.f


def _pixel_centres_in(poly: Polygon, T: Affine, shape) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Rows, cols and world points of the pixel centres in the bounding box of ``poly``."""
    inv = ~T
    xs, ys = np.asarray(poly.exterior.coords).T
    cs, rs = _apply(inv, xs, ys)
    c0, c1 = max(0, int(np.floor(cs.min())) - 2), min(shape[1], int(np.ceil(cs.max())) + 2)
    r0, r1 = max(0, int(np.floor(rs.min())) - 2), min(shape[0], int(np.ceil(rs.max())) + 2)
    rr, cc = np.mgrid[r0:r1, c0:c1]
    wx, wy = _apply(T, cc + 0.5, rr + 0.5)
    return rr, cc, shapely.points(wx, wy)


def test_label_footprints_align_with_painted_stripes(clean):
    """Inside each footprint: pixels ≥ 0.5 px inside a stripe are paint, ≥ 0.5 px from every stripe are road."""
    img = clean.image.astype(float) @ LUM
    geom = clean.geometry
    assert len(clean.crossings) >= 4
    checked = 0
    for row in clean.crossings.itertuples():
        assert row.visible_fraction == 1.0 and row.shadow_fraction == 0.0
        assert row.faded_fraction == 0.0 and row.occluded_fraction == 0.0
        cs = geom.crossings[row.crossing_id]
        fp = row.geometry
        assert fp.equals_exact(Polygon(cs.footprint()), 1e-6)
        stripes = shapely.union_all([Polygon(p) for p in cs.stripe_polygons()])
        rr, cc, pts = _pixel_centres_in(fp, clean.transform, img.shape)
        inside_fp = shapely.contains(fp, pts)
        d_in = shapely.distance(stripes.boundary, pts)
        in_stripe = shapely.contains(stripes, pts)
        paint = inside_fp & in_stripe & (d_in >= 0.05)  # ≥ 0.5 px from a stripe edge
        gap = inside_fp & ~in_stripe & (d_in >= 0.05)
        if paint.sum() < 20 or gap.sum() < 20:
            continue
        p_vals, g_vals = img[rr[paint], cc[paint]], img[rr[gap], cc[gap]]
        assert p_vals.min() > g_vals.max(), f"crossing {row.crossing_id}: stripe and gap pixels overlap"
        assert np.median(p_vals) - np.median(g_vals) > 30
        # pixels just outside the footprint (≥ 1 px) along the road are not stripe paint
        ring = fp.buffer(0.25).difference(fp.buffer(0.1))
        out = shapely.contains(ring, pts)
        if out.sum():
            assert np.percentile(img[rr[out], cc[out]], 90) < np.median(p_vals) - 30
        checked += 1
    assert checked >= 4


def _stripe_angles(gray: np.ndarray, footprint_px: np.ndarray) -> tuple[list[float], np.ndarray]:
    """Independent orientation: intensity-weighted image moments of each stripe's connected component."""
    m = np.zeros(gray.shape, np.uint8)
    cv2.fillPoly(m, [np.round(footprint_px).astype(np.int32)], 1)
    m = cv2.dilate(m, np.ones((5, 5), np.uint8))
    vals = gray[m > 0]
    lo, hi = np.percentile(vals, 15), np.percentile(vals, 97)
    w = np.clip((gray - lo) / max(hi - lo, 1), 0, 1) * (m > 0)
    n, lab = cv2.connectedComponents((w > 0.5).astype(np.uint8), connectivity=4)
    angles, cents = [], []
    for k in range(1, n):
        comp = cv2.dilate((lab == k).astype(np.uint8), np.ones((3, 3), np.uint8)) > 0
        if (lab == k).sum() < 40:
            continue
        ys, xs = np.nonzero(comp)
        ww = w[ys, xs]
        x0, y0 = (ww * xs).sum() / ww.sum(), (ww * ys).sum() / ww.sum()
        mu20 = (ww * (xs - x0) ** 2).sum()
        mu02 = (ww * (ys - y0) ** 2).sum()
        mu11 = (ww * (xs - x0) * (ys - y0)).sum()
        theta = 0.5 * math.degrees(math.atan2(2 * mu11, mu20 - mu02))  # from +x, y down
        angles.append((90.0 + theta) % 180.0)  # clockwise from image-up
        cents.append((x0, y0))
    return angles, np.asarray(cents)


def _adiff(a: float, b: float) -> float:
    d = abs(a - b) % 180.0
    return min(d, 180.0 - d)


def test_orientation_matches_raster_moments(clean):
    gray = clean.image.astype(float) @ LUM
    inv = ~clean.transform
    n_ok = 0
    for row in clean.crossings.itertuples():
        fp = np.asarray(row.geometry.exterior.coords)[:-1]
        cs, rs = _apply(inv, fp[:, 0], fp[:, 1])
        angles, cents = _stripe_angles(gray, np.stack([cs, rs], 1))
        assert len(angles) == row.stripe_count
        # north-up image: image angle == grid bearing; stored geographic bearing = grid + convergence
        conv = float(grid_convergence_deg(row.center_x, row.center_y, clean.crs))
        grid_stripe = (row.stripe_bearing_deg - conv) % 180.0
        assert _adiff(grid_stripe, row.stripe_grid_bearing_deg) < 1e-3
        mean_angle = math.degrees(np.angle(np.mean(np.exp(2j * np.radians(angles))))) / 2 % 180.0
        assert _adiff(mean_angle, grid_stripe) < 0.2, (row.crossing_id, mean_angle, grid_stripe)
        assert max(_adiff(a, grid_stripe) for a in angles) < 0.6
        # walking direction: the line through the stripe centroids
        c = cents - cents.mean(0)
        _, _, vt = np.linalg.svd(c, full_matrices=False)
        walk = math.degrees(math.atan2(vt[0, 0], -vt[0, 1])) % 180.0
        # stripe centroids jitter by up to 0.6 px across the band (rasterised edges): over a 5 m band
        # of 6 stripes that tilts the fitted line by up to ~1.2 degrees
        assert _adiff(walk, (row.crossing_bearing_deg - conv) % 180.0) < 1.5
        n_ok += 1
    assert n_ok >= 4


def test_skewed_crossings_geometry(model):
    """Diagonal crossings: stripes stay parallel to the road; the band runs at the skew angle."""
    opts = SynthOptions(diagonal_share=1.0, max_skew_deg=35.0, negatives=False).clean()
    geom = build_scene(scene_inputs(model, bbox=BBOX), seed=5, options=opts)
    skewed = [c for c in geom.crossings if c.skew_deg != 0]
    assert skewed and all(10.0 <= abs(c.skew_deg) <= 35.0 for c in skewed)
    for cs in skewed:
        between = math.degrees(math.acos(abs(np.dot(cs.u, cs.d))))
        assert abs(between - (90.0 - abs(cs.skew_deg))) < 1e-6
        st = cs.stripe_polygons()
        e = st[0][3] - st[0][0]  # long side
        assert abs(abs(np.dot(e / np.linalg.norm(e), cs.u)) - 1) < 1e-9
        assert cs.style == "diagonal"


def _window_for(geom, cs, size=360, gsd=0.1):
    return patch_transform(cs.center, 0.0, size, gsd), size


@pytest.mark.parametrize("flag,region", [
    ("wear", ("markings",)),
    ("shadows", ("shadow",)),
    ("trees", ("canopy", "shadow_tree")),
    ("vehicles", ("vehicle", "shadow_vehicle")),
    ("patches", ("patch_all",)),
])
def test_degradation_flag_changes_only_its_region(model, flag, region):
    base = SynthOptions(wear=True, shadows=True, trees=True, vehicles=True, patches=True,
                        color_cast=False, blur=False, noise=False, jpeg=False, wear_share=1.0,
                        tree_on_crossing_share=1.0, vehicle_on_crossing_share=1.0, patch_on_crossing_share=1.0)
    inp = scene_inputs(model, bbox=BBOX)
    on = build_scene(inp, seed=11, options=base)
    off = build_scene(inp, seed=11, options=base.without(flag))
    assert [c.center for c in on.crossings] == [c.center for c in off.crossings]
    changed_total = 0
    for cs in on.crossings[:3]:
        T, size = _window_for(on, cs)
        a = render_window(on, T, size, size, want_masks=True)
        b = render_window(off, T, size, size, want_masks=True)
        diff = np.abs(a.image - b.image).max(axis=2) > 0.5
        mask = np.zeros(diff.shape, bool)
        for name in region:
            m = a.masks.get(name)
            if m is not None:
                mask |= m > 0.002
        if flag == "shadows":
            mask |= b.masks["shadow"] > 0.002
        mask = cv2.dilate(mask.astype(np.uint8), np.ones((5, 5), np.uint8)) > 0
        assert not (diff & ~mask).any(), f"{flag}: {(diff & ~mask).sum()} px changed outside its region"
        changed_total += int(diff.sum())
    assert changed_total > 200, f"{flag} changed almost nothing"
    # recorded per crossing
    if flag in ("trees", "vehicles", "patches"):
        name = {"trees": "tree", "vehicles": "vehicle", "patches": "patch"}[flag]
        assert all(name in c.degradations for c in on.crossings)
        assert not any(name in c.degradations for c in off.crossings)


@pytest.mark.parametrize("flag", ["color_cast", "blur", "noise", "jpeg"])
def test_camera_flags(flag):
    rng = np.random.default_rng(0)
    img = np.zeros((64, 64, 3), np.float32) + 120
    img[20:40, 10:50] = 220
    img += rng.normal(0, 3, img.shape).astype(np.float32)
    opts_on = SynthOptions()
    p_on = draw_camera(rng_for(1, "cam"), opts_on)
    p_off = draw_camera(rng_for(1, "cam"), opts_on.without(flag))
    changed = {k for k in p_on.to_dict() if p_on.to_dict()[k] != p_off.to_dict()[k]}
    expect = {"color_cast": {"gains", "offset", "gamma"}, "blur": {"blur_sigma_px"},
              "noise": {"noise_sigma"}, "jpeg": {"jpeg_quality"}}[flag]
    assert changed == expect
    a = apply_camera(img, p_on, np.random.default_rng(5))
    b = apply_camera(img, p_off, np.random.default_rng(5))
    assert (a != b).any()


def test_scene_files_round_trip(clean, tmp_path):
    tif, gpkg = tmp_path / "o.tif", tmp_path / "l.gpkg"
    write_scene(clean, tif, gpkg, compress="deflate")
    with rasterio.open(tif) as ds:
        assert ds.count == 3 and ds.crs is not None
        assert CRS.from_user_input(ds.crs.to_wkt()).equals(clean.crs)
        assert ds.crs.linear_units in ("metre", "meter", "m")
        assert ds.transform.almost_equals(clean.transform)
        assert ds.profile["tiled"] and ds.overviews(1)
        assert np.array_equal(np.moveaxis(ds.read(), 0, -1), clean.image)
        assert "ZEBRA_GIS_SYNTH" in ds.tags() and "© OpenStreetMap contributors" in ds.tags()["TIFFTAG_COPYRIGHT"]
    cr = pyogrio.read_dataframe(gpkg, layer="crossings")
    assert CRS.from_user_input(cr.crs).equals(clean.crs)
    assert len(cr) == len(clean.crossings)
    need = {"crossing_id", "crossing_bearing_deg", "stripe_bearing_deg", "stripe_count", "stripe_width_m",
            "gap_m", "stripe_length_m", "style", "visible_fraction", "shadow_fraction", "faded_fraction",
            "occluded_fraction", "osm_id", "skew_deg"}
    assert need <= set(cr.columns)
    assert set(cr.geom_type) == {"Polygon"}
    assert ((cr.crossing_bearing_deg >= 0) & (cr.crossing_bearing_deg < 180)).all()
    assert (cr.stripe_width_m.between(0.4, 0.6) & cr.gap_m.between(0.4, 0.8)
            & cr.stripe_length_m.between(2.5, 6.0)).all()
    sc = pyogrio.read_dataframe(gpkg, layer="scene")
    assert int(sc.seed[0]) == 3 and float(sc.gsd[0]) == 0.1
    assert 0 <= float(sc.sun_azimuth_deg[0]) < 360 and 0 < float(sc.sun_elevation_deg[0]) < 90
    assert pyogrio.list_layers(gpkg)[:, 0].tolist().count("negatives") == 1
    with sqlite3.connect(gpkg) as con:
        info = dict(con.execute("select key, value from run_info").fetchall())
    assert info["seed"] == "3" and info["version.opencv-python-headless"].startswith(cv2.__version__)
    with pytest.raises(OutputExistsError):
        write_scene(clean, tif, gpkg)
    # JPEG-in-TIFF (the sample's format) keeps georeferencing and is close to the pixels
    write_scene(clean, tmp_path / "j.tif", tmp_path / "j.gpkg", compress="jpeg", quality=90)
    with rasterio.open(tmp_path / "j.tif") as ds:
        assert ds.profile["compress"].lower() == "jpeg" and ds.transform.almost_equals(clean.transform)
        err = np.abs(np.moveaxis(ds.read(), 0, -1).astype(float) - clean.image).mean()
        assert err < 4.0


def test_negatives_recorded(model, tmp_path):
    sc = render_scene(model, bbox=BBOX, gsd=0.2, seed=4, options=SynthOptions(bicycle_crossing_share=1.0))
    kinds = set(sc.negatives.kind)
    assert {"dashed_lane", "bicycle_crossing"} <= kinds
    assert len(kinds) >= 3
    assert (sc.negatives.geometry.area > 0).all()
    bikes = sc.negatives[sc.negatives.kind == "bicycle_crossing"]
    assert (bikes.yolo_class == 1).all()
    # a bicycle crossing lies beside, not on, its zebra
    zebras = shapely.union_all(list(sc.crossings.geometry))
    assert all(g.intersection(zebras).area < 0.05 * g.area for g in bikes.geometry)


def test_deterministic_for_a_seed(model):
    inp = scene_inputs(model, bbox=BBOX)
    opts = SynthOptions()
    g1, g2, g3 = (build_scene(inp, seed=s, options=opts) for s in (8, 8, 9))
    cs = g1.crossings[0]
    T, size = _window_for(g1, cs, 256)
    a, b, c = (render_window(g, T, size, size, grain_seed=1).image for g in (g1, g2, g3))
    assert np.array_equal(a, b)
    assert np.abs(a - c).mean() > 1.0
    p = draw_camera(rng_for(8, "camera"), opts)
    assert np.array_equal(apply_camera(a, p, rng_for(8, "n")), apply_camera(b, p, rng_for(8, "n")))
    # end to end, camera degradations included
    s1, s2 = (render_scene(model, bbox=BBOX, gsd=0.3, seed=8) for _ in range(2))
    assert np.array_equal(s1.image, s2.image)
    assert s1.crossings.drop(columns="geometry").equals(s2.crossings.drop(columns="geometry"))


def test_coverage_is_area_exact():
    """The anti-aliased rasteriser returns pixel area fractions (sub-pixel geometry is exact)."""
    cv = Canvas(Affine(0.1, 0, 0, 0, -0.1, 10.0), 100, 100)
    rng = np.random.default_rng(1)
    errs = []
    for _ in range(30):
        c = rng.uniform(4, 6, 2)
        ang = rng.uniform(0, math.pi)
        u = np.array([math.cos(ang), math.sin(ang)])
        n = np.array([-u[1], u[0]])
        hl, hw = rng.uniform(1.25, 3), rng.uniform(0.2, 0.3)  # stripe-sized
        rect = np.array([c - hl * u - hw * n, c + hl * u - hw * n, c + hl * u + hw * n, c - hl * u + hw * n])
        r0, c0, cov = cv.coverage([[rect]], ss=4)
        area_px = 4 * hl * hw / 0.01
        errs.append((cov.sum() - area_px) / area_px)
        assert abs(errs[-1]) < 0.005
        # centroid exact to a few hundredths of a pixel
        rr, cc = np.mgrid[r0:r0 + cov.shape[0], c0:c0 + cov.shape[1]] + 0.5
        cx, cy = (cov * cc).sum() / cov.sum(), (cov * rr).sum() / cov.sum()
        px, py = (~cv.transform) @ tuple(c)
        assert math.hypot(cx - px, cy - py) < 0.03
    assert abs(np.mean(errs)) < 0.001  # unbiased: no systematic fattening


def test_geographic_bearing_uses_convergence(clean):
    for row in clean.crossings.itertuples():
        conv = float(grid_convergence_deg(row.center_x, row.center_y, clean.crs))
        assert _adiff(row.crossing_bearing_deg, row.crossing_grid_bearing_deg + conv) < 0.01
        assert _adiff(row.crossing_bearing_deg, row.stripe_bearing_deg + 90.0 + row.skew_deg) < 0.05


def test_training_patches_yolo_labels(tmp_path):
    out = tmp_path / "patches"
    opts = SynthOptions(negatives=True, bicycle_crossing_share=0.5).without(
        "blur", "noise", "jpeg", "color_cast", "wear", "trees", "vehicles", "patches", "shadows")
    s = write_training_patches(OSM, out, n=6, size=256, gsd=0.1, seed=2, bbox=BBOX, options=opts)
    assert s["patches"] == 6
    meta = json.loads((out / "orientation.json").read_text())
    assert len(meta["images"]) == 6
    # renders depend on the library versions (OpenCV draws and resamples): recorded beside the seed
    assert meta["library_versions"]["opencv-python-headless"].startswith(cv2.__version__)
    assert meta["library_versions"]["numpy"] == np.__version__
    n_checked = 0
    rots = []
    for name, info in meta["images"].items():
        img = cv2.imread(str(out / "images" / f"{name}.jpg"))[..., ::-1].astype(float) @ LUM
        lines = (out / "labels" / f"{name}.txt").read_text().splitlines()
        polys = []
        for line in lines:
            v = line.split()
            assert int(v[0]) in (1, 2) and len(v) >= 7 and len(v) % 2 == 1
            xy = np.array(v[1:], float).reshape(-1, 2)
            assert ((xy >= 0) & (xy <= 1)).all()
            polys.append((int(v[0]), Polygon(xy * 256)))
        rots.append(info["rotation_deg"])
        T = Affine(*info["transform"])
        labelled = [c for c in info["crossings"] if c["labelled"]]
        assert sum(1 for k, _ in polys if k == 2) == len(labelled)
        for c in labelled:
            fp = np.array(c["footprint_px"])
            assert any(k == 2 and p.buffer(0.01).contains(Polygon(fp).intersection(
                Polygon([(0, 0), (256, 0), (256, 256), (0, 256)]))) for k, p in polys)
            assert abs(_adiff(c["stripe_angle_deg"], c["crossing_angle_deg"]) - (90 - abs(c["skew_deg"]))) < 1e-6
            if c["inside_fraction"] < 0.999 or abs(c["skew_deg"]) > 1e-6:
                # a diagonal crossing's stripes are parallelograms, whose moment axis leans off their
                # long sides (~1 degree at 30 degrees of skew): its geometry is checked above
                continue
            angles, _ = _stripe_angles(img, fp)
            assert len(angles) == c["stripe_count"]
            mean_angle = math.degrees(np.angle(np.mean(np.exp(2j * np.radians(angles))))) / 2 % 180.0
            assert _adiff(mean_angle, c["stripe_angle_deg"]) < 0.5
            # the transform maps the footprint back onto the world geometry
            world = Point(T @ tuple(fp.mean(0)))
            assert world.distance(Point(info["center"])) < 256 * 0.1
            n_checked += 1
    assert n_checked >= 2
    with pytest.raises(OutputExistsError):
        write_training_patches(OSM, out, n=1, size=64, gsd=0.1, seed=2, bbox=BBOX, options=opts)


def test_patch_angles_follow_rotation():
    T0 = patch_transform((0.0, 0.0), 0.0, 100, 0.1)
    T30 = patch_transform((0.0, 0.0), 30.0, 100, 0.1)
    east = (1.0, 0.0)
    assert abs(image_angle_deg(T0, east) - 90.0) < 1e-9
    assert abs(image_angle_deg(T30, east) - 60.0) < 1e-9
    assert T30 @ (50, 50) == pytest.approx((0.0, 0.0))


def test_a_bbox_far_beyond_the_data_renders_the_data(caplog):
    # a world bbox (its UTM corners are nonsense) or a degree around a district: the scene covers
    # the extract's roads as with no bbox, not "no roads", not 250,000 x 370,000 px of empty land,
    # and not the roads grown by 500 m (the world bbox rendered 4127 x 4193 px at 0.5 m, no bbox 2097 x 2145)
    import logging

    from zebra_gis.roads import road_model_from_file
    from zebra_gis.synth.ortho import _grid

    m = road_model_from_file(OSM)
    rw, rs, re_, rn = m.roads.to_crs(4326).total_bounds
    whole = scene_inputs(m).extent
    assert _grid(whole, 0.5)[1:] == (2097, 2145)
    for bbox in ((-180.0, -90.0, 180.0, 90.0), (-179.0, -89.0, 179.0, 89.0), (2.0, 48.0, 3.0, 49.0)):
        caplog.clear()
        with caplog.at_level(logging.INFO, logger="zebra_gis"):
            inp = scene_inputs(m, bbox=bbox)
        assert inp.extent == pytest.approx(whole, abs=1e-6)
        assert _grid(inp.extent, 0.5)[1:] == (2097, 2145)
        assert "reaches beyond the data" in caplog.text
    inner = scene_inputs(m, bbox=BBOX)  # inside the data: the bbox itself, no message
    assert inner.extent[2] - inner.extent[0] < whole[2] - whole[0] - 100
    from zebra_gis.errors import EmptyAreaError

    with pytest.raises(EmptyAreaError, match="does not overlap the roads"):
        scene_inputs(m, bbox=(10.0, 50.0, 10.1, 50.1))
    assert rw < re_ and rs < rn


def test_renders_from_drone_to_satellite_resolution(model):
    """0.03 m (drone) to 0.50 m (satellite) renders, to see where the detector stops working; out of
    that range refused with it."""
    from zebra_gis.errors import OptionError
    from zebra_gis.synth.options import GSD_RANGE_M

    small = (2.3600, 48.8625, 2.3608, 48.8630)
    coarse = render_scene(model, bbox=small, gsd=0.5, seed=1, options=SynthOptions(negatives=False).clean())
    fine = render_scene(model, bbox=small, gsd=0.03, seed=1, options=SynthOptions(negatives=False).clean())
    assert GSD_RANGE_M == (0.03, 0.5)
    # the same ground at both resolutions: extents within a pixel, sizes in the ratio of the GSDs
    assert abs(coarse.image.shape[0] * 0.5 - fine.image.shape[0] * 0.03) <= 0.5
    assert abs(coarse.image.shape[1] * 0.5 - fine.image.shape[1] * 0.03) <= 0.5
    assert len(coarse.crossings) == len(fine.crossings)
    for bad in (0.02, 0.6):
        with pytest.raises(OptionError, match="gsd must be within 0.03–0.5 m/px"):
            render_scene(model, bbox=small, gsd=bad, seed=1)


# --- cases found by mutation testing (round 3) ---


@pytest.fixture(scope="module")
def skewed_and_ordinary(model):
    """The crossings of the sample bbox laid out skewed (10-35 degrees) and unskewed (no pixels)."""
    inp = scene_inputs(model, bbox=BBOX)
    skewed = build_scene(inp, seed=5, options=SynthOptions(diagonal_share=1.0, max_skew_deg=35.0,
                                                           negatives=False).clean())
    ordinary = build_scene(inp, seed=5, options=SynthOptions(diagonal_share=0.0, negatives=False).clean())
    return skewed, ordinary


def test_stripe_geometry_matches_the_label_parameters(skewed_and_ordinary):
    """Each stripe is ``stripe_width_m`` across (along ``n``) by ``stripe_length_m``, ``gap_m`` from
    the next; the footprint holds exactly the stripes and is centred on ``center``; the stripe
    centres lie on the line through ``center`` along ``d``, at ``skew_deg`` from ``n`` towards ``u``."""
    skewed, ordinary = skewed_and_ordinary
    assert sum(abs(c.skew_deg) >= 10 for c in skewed.crossings) >= 3
    assert ordinary.crossings and all(c.skew_deg == 0.0 for c in ordinary.crossings)
    # each crossing draws its own stripe width and gap (one generator per crossing, not one for all)
    assert len({round(c.stripe_width_m, 9) for c in skewed.crossings}) >= 3
    for cs in skewed.crossings + ordinary.crossings:
        c0 = np.array(cs.center)
        n, u, d = np.array(cs.n), np.array(cs.u), np.array(cs.d)
        w, L, gap, k = cs.stripe_width_m, cs.stripe_length_m, cs.gap_m, cs.stripe_count
        polys = [Polygon(p) for p in cs.stripe_polygons()]
        for p in polys:
            assert p.area == pytest.approx(w * L, rel=1e-6)
            a = (np.asarray(p.exterior.coords) - c0) @ n
            assert a.max() - a.min() == pytest.approx(w, abs=1e-6)
        cents = np.array([p.centroid.coords[0] for p in polys]) - c0
        np.testing.assert_allclose(np.diff(cents @ n), w + gap, atol=1e-6)
        fp = Polygon(cs.footprint())
        assert fp.area == pytest.approx((k * w + (k - 1) * gap) * L, rel=1e-6)
        assert shapely.union_all(polys).symmetric_difference(fp).area == pytest.approx((k - 1) * gap * L, rel=1e-6)
        assert math.dist(fp.centroid.coords[0], cs.center) < 1e-6
        # the stripe centres: on the line through the centre along d (the band), symmetric about it
        assert np.abs(cents[:, 0] * d[1] - cents[:, 1] * d[0]).max() < 1e-6
        assert np.linalg.norm(cents.mean(axis=0)) < 1e-6
        assert math.degrees(math.atan2(d @ u, d @ n)) == pytest.approx(cs.skew_deg, abs=1e-6)


def test_label_rows_are_centred_on_the_footprint(clean):
    """``center_x`` / ``center_y`` are the painted footprint's centre (metres, the scene CRS)."""
    for row in clean.crossings.itertuples():
        c = row.geometry.centroid
        assert math.hypot(row.center_x - c.x, row.center_y - c.y) < 1e-6


def test_scene_metadata_extent_is_the_rendered_grid(clean):
    """``extent`` (scene CRS) and ``bbox_wgs84`` describe the rendered pixels, south below north."""
    from pyproj import Transformer

    md, T = clean.metadata, clean.transform
    H, W = clean.image.shape[:2]
    assert (md["width"], md["height"]) == (W, H)
    np.testing.assert_allclose(md["extent"], [T.c, T.f - 0.1 * H, T.c + 0.1 * W, T.f], atol=1e-6)
    lo, la = Transformer.from_crs(clean.crs, 4326, always_xy=True).transform(
        [md["extent"][0], md["extent"][2]], [md["extent"][1], md["extent"][3]])
    np.testing.assert_allclose(md["bbox_wgs84"], [lo[0], la[0], lo[1], la[1]], atol=1e-9)
    w, s, e, n = md["bbox_wgs84"]
    # the grid covers the asked bbox, grown by at most a few metres (grid alignment, UTM envelope)
    assert w <= BBOX[0] and s <= BBOX[1] and e >= BBOX[2] and n >= BBOX[3]
    assert max(BBOX[0] - w, e - BBOX[2]) < 2e-4 and max(BBOX[1] - s, n - BBOX[3]) < 2e-4


def test_scene_geotiff_tags_carry_seed_and_gsd(clean, tmp_path):
    tif, gpkg = tmp_path / "o.tif", tmp_path / "l.gpkg"
    write_scene(clean, tif, gpkg, compress="deflate")
    with rasterio.open(tif) as ds:
        tags = ds.tags()
    assert tags["SEED"] == "3" and tags["GSD"] == "0.1"
    assert float(tags["SUN_AZIMUTH"]) == pytest.approx(clean.metadata["sun_azimuth_deg"], abs=0.005)


def test_negatives_frame_classes_and_frame():
    """Only bicycle crossings are YOLO class 1; other hard negatives class 0; lines are buffered;
    negatives outside the grid are left out."""
    from types import SimpleNamespace

    from zebra_gis.synth.ortho import negatives_frame

    box_ = Polygon([(1, 1), (3, 1), (3, 2), (1, 2)])
    geom = SimpleNamespace(crs=CRS.from_epsg(32631), negatives=[
        {"kind": "dashed_lane", "geometry": box_},
        {"kind": "bicycle_crossing", "geometry": box_, "yolo_class": 1},
        {"kind": "stop_line", "geometry": shapely.LineString([(0.5, 5), (4, 5)]), "yolo_class": None},
        {"kind": "far", "geometry": Polygon([(50, 50), (51, 50), (51, 51)])},
    ])
    gdf = negatives_frame(geom, Affine(0.1, 0, 0, 0, -0.1, 10.0), 100, 100)
    assert gdf.kind.tolist() == ["dashed_lane", "bicycle_crossing", "stop_line"]
    assert gdf.yolo_class.tolist() == [0, 1, 0]
    assert set(gdf.geom_type) == {"MultiPolygon"}
    assert gdf.geometry.iloc[2].area == pytest.approx(3.5 * 0.1 + math.pi * 0.05 ** 2, rel=0.01)  # 5 cm buffer


def test_patch_fractions_count_faded_shadowed_and_occluded_paint_apart():
    from zebra_gis.synth.patches import _fractions

    st = np.ones((4, 10), np.float32)  # 40 px of stripe
    occ = np.zeros_like(st)
    occ[:, :2] = 1  # 8 px under a vehicle or tree
    wear = np.zeros_like(st)
    wear[:, 2:5] = 1  # 12 px worn off
    shadow = np.zeros_like(st)
    shadow[:, :4] = 1  # 16 px shadowed, 8 of them occluded
    fr = _fractions({"stripes": st, "occlusion": occ, "wear": wear, "shadow": shadow})
    assert fr["visible_fraction"] == pytest.approx(0.5)
    assert fr["faded_fraction"] == pytest.approx(0.3)
    assert fr["occluded_fraction"] == pytest.approx(0.2)
    assert fr["shadow_fraction"] == pytest.approx(0.2)
    assert fr["stripe_area_px"] == pytest.approx(40.0)


@pytest.mark.parametrize("rotation", [0.0, 30.0, 117.0])
def test_render_patch_records_pixel_sizes_angles_and_its_centre(skewed_and_ordinary, rotation):
    """A patch's transform puts its centre pixel on the asked point; its crossing records give the
    sizes in pixels (metres / gsd), the footprint in patch pixels and the angles from image-up."""
    from zebra_gis.synth.patches import render_patch

    geom = skewed_and_ordinary[0]
    cs = max(geom.crossings, key=lambda c: abs(c.skew_deg))
    gsd, size = 0.08, 160
    p = render_patch(geom, cs.center, rotation, size=size, gsd=gsd, index=1, camera=False)
    assert p.image.shape == (size, size, 3)
    assert p.transform @ (size / 2, size / 2) == pytest.approx(cs.center, abs=1e-6)
    assert math.hypot(p.transform.a, p.transform.d) == pytest.approx(gsd)
    c = next(r for r in p.info["crossings"] if r["crossing_id"] == cs.crossing_id)
    assert c["stripe_width_px"] == pytest.approx(cs.stripe_width_m / gsd)
    assert c["gap_px"] == pytest.approx(cs.gap_m / gsd)
    assert c["stripe_length_px"] == pytest.approx(cs.stripe_length_m / gsd)
    world = np.array([p.transform @ tuple(v) for v in c["footprint_px"]])
    np.testing.assert_allclose(world, cs.footprint(), atol=1e-3 * gsd)
    # image-up points along grid bearing `rotation`: a world direction at grid bearing b shows at b - rotation
    for key, v in (("stripe_angle_deg", cs.u), ("crossing_angle_deg", cs.d)):
        want = (math.degrees(math.atan2(v[0], v[1])) - rotation) % 180.0
        assert _adiff(c[key], want) < 1e-6, (key, c[key], want)
    assert c["labelled"] and c["visible_fraction"] == pytest.approx(1.0)


# --- cases found by mutation testing (round 3c) ---


@pytest.mark.parametrize("skew", [20.0, -15.0])
def test_a_crossing_mapped_as_a_way_is_painted_along_the_way(model, skew):
    """An OSM crossing way 20° (or -15°) off the road's normal: the crossing is painted at that
    skew (``skew_deg`` from the road normal ``n`` towards ``u``), centred where the way meets the
    road, its band ``d`` along the way, its stripes along the road (the sample maps no such way)."""
    import geopandas as gpd
    import pandas as pd
    from shapely.geometry import LineString

    inp = scene_inputs(model, bbox=BBOX)
    cr = inp.crossings
    p = cr.geometry.iloc[0]
    line = inp.roads.geometry.loc[inp.roads.distance(p).idxmin()]
    s = line.project(p)
    a, b = line.interpolate(s - 1.0), line.interpolate(s + 1.0)
    u = np.array([b.x - a.x, b.y - a.y]) / a.distance(b)
    n = np.array([-u[1], u[0]])
    q = line.interpolate(s)
    dv = n + math.tan(math.radians(skew)) * u
    dv /= np.linalg.norm(dv)
    way = LineString([(q.x - 8 * dv[0], q.y - 8 * dv[1]), (q.x + 8 * dv[0], q.y + 8 * dv[1])])
    extra = gpd.GeoDataFrame({"osm_id": [77], "zebra": [True], "crossing": ["uncontrolled"]}, geometry=[way],
                             crs=cr.crs)
    inp.crossings = gpd.GeoDataFrame(pd.concat([cr.iloc[1:], extra], ignore_index=True), geometry="geometry",
                                     crs=cr.crs)
    geom = build_scene(inp, seed=5, options=SynthOptions(negatives=False).clean())
    (cs,) = [c for c in geom.crossings if c.osm_id == 77]
    assert cs.source == "osm_way" and cs.style == "diagonal"
    assert cs.skew_deg == pytest.approx(skew, abs=1e-6)
    assert math.dist(cs.center, (q.x, q.y)) < 1e-6
    assert abs(np.dot(cs.u, u)) == pytest.approx(1.0, abs=1e-9)
    assert abs(np.dot(cs.d, dv)) == pytest.approx(1.0, abs=1e-9)  # the band along the way


def test_unmapped_diagonal_crossings_are_skewed_both_ways(skewed_and_ordinary):
    """Crossings without a mapped skew draw its sign at random: of the ten sample crossings laid
    out diagonal (seed 5), six lean one way and four the other, all by 10-35°."""
    skewed, _ = skewed_and_ordinary
    skews = [c.skew_deg for c in skewed.crossings]
    assert len(skews) == 10 and all(c.source == "osm_node" for c in skewed.crossings)
    assert sum(s > 0 for s in skews) == 6 and sum(s < 0 for s in skews) == 4
    assert all(10.0 <= abs(s) <= 35.0 for s in skews)


def test_label_fractions_are_those_of_the_whole_crossing(model):
    """With a vehicle on every crossing, each label row's fractions are those of the whole
    crossing's masks (a window 20 px beyond its footprint): occluded exactly, visible / shadow /
    faded within half a point;
    crossing 0 (a vehicle and a patch) is 56.43 % visible, 43.27 % occluded."""
    from zebra_gis.synth.ortho import crossing_records
    from zebra_gis.synth.patches import _fractions

    geom = build_scene(scene_inputs(model, bbox=BBOX), seed=3,
                       options=SynthOptions(negatives=False, vehicle_on_crossing_share=1.0))
    x0, _y0, x1, y1 = geom.extent
    T = Affine(0.1, 0, x0, 0, -0.1, y1)
    W, H = int(round((x1 - x0) / 0.1)), int(round((y1 - _y0) / 0.1))
    rows = {r["crossing_id"]: r for r in crossing_records(geom, T, W, H)}
    assert len(rows) == 10
    assert (rows[0]["visible_fraction"], rows[0]["occluded_fraction"]) == (0.5643, 0.4327)
    for cs in geom.crossings:
        if cs.crossing_id not in rows:
            continue
        minx, miny, maxx, maxy = Polygon(cs.footprint()).bounds
        c0, r0 = int(math.floor((minx - x0) / 0.1)) - 20, int(math.floor((y1 - maxy) / 0.1)) - 20
        c1, r1 = int(math.ceil((maxx - x0) / 0.1)) + 20, int(math.ceil((y1 - miny) / 0.1)) + 20
        c0, r0, c1, r1 = max(c0, 0), max(r0, 0), min(c1, W), min(r1, H)
        win = render_window(geom, T @ Affine.translation(c0, r0), c1 - c0, r1 - r0, want_masks=False)
        want = _fractions(win.crossing_masks[cs.crossing_id])
        row = rows[cs.crossing_id]
        assert row["occluded_fraction"] == pytest.approx(want["occluded_fraction"], abs=6e-5), cs.crossing_id
        # (the label's window reaches 4 px beyond the footprint: its soft shadow and wear edges
        # differ by up to 0.3 points from a larger window's)
        for k in ("visible_fraction", "shadow_fraction", "faded_fraction"):
            assert row[k] == pytest.approx(want[k], abs=5e-3), (cs.crossing_id, k)
    # a grid whose right edge cuts crossing 2 through its centre still labels it
    cs = next(c for c in geom.crossings if c.crossing_id == 2)
    cut = int((cs.center[0] - x0) / 0.1)
    assert 2 in {r["crossing_id"] for r in crossing_records(geom, T, cut, H)}
