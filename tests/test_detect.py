"""Inference API and the ``detect-image`` output format (pixel-coordinate GeoJSON)."""

from __future__ import annotations

import json
import math

import cv2
import numpy as np
import pytest
import rasterio
import rasterio.windows
from affine import Affine
from click.testing import CliRunner
from shapely.geometry import Polygon, box
from test_models import border_cut_crop, clean_crossings, rendered_chips

from zebra_gis.cli import main
from zebra_gis.detect import (
    Detector,
    detect_image,
    detections_to_geodataframe,
    mask_to_boxes,
    polygon_nms,
)


def _validate_fc(fc: dict, width: int, height: int) -> None:
    assert fc["type"] == "FeatureCollection"
    assert isinstance(fc["features"], list)
    for f in fc["features"]:
        assert f["type"] == "Feature"
        g = f["geometry"]
        assert g["type"] == "Polygon" and len(g["coordinates"]) == 1
        ring = g["coordinates"][0]
        assert len(ring) == 5 and ring[0] == ring[-1]
        for x, y in ring:
            assert isinstance(x, float) and isinstance(y, float)
            assert 0 <= x <= width and 0 <= y <= height
        assert Polygon(ring).is_valid and Polygon(ring).area > 0
        assert Polygon(ring).exterior.is_ccw  # positive signed area of the numbers (RFC 7946's right-hand rule)
        p = f["properties"]
        assert isinstance(p["score"], float) and 0 <= p["score"] <= 1
        assert isinstance(p["classifier_score"], float) and 0 <= p["classifier_score"] <= 1
        assert isinstance(p["verified"], bool)
        # cut_by_border: the footprint reaches within 0.25 m of the image border
        tol = 0.25 / fc["properties"]["gsd_m"]
        xs, ys = [x for x, _ in ring], [y for _, y in ring]
        assert p["cut_by_border"] == (min(min(xs), min(ys), width - max(xs), height - max(ys)) <= tol)
        judged = p["classifier_score"] >= fc["properties"]["cls_threshold"]
        if fc["properties"]["classify_border_cuts"]:
            assert p["verified"] == judged
        else:
            assert p["verified"] == (judged or p["cut_by_border"])
        for k in ("stripe_angle_deg", "crossing_angle_deg"):
            assert p[k] is None or (isinstance(p[k], float) and 0 <= p[k] < 180)
        # a walking direction taken as the stripes' perpendicular unless the band was measured
        assert isinstance(p["band_measured"], bool)
        if p["crossing_angle_deg"] is not None and not p["band_measured"]:
            assert abs((p["crossing_angle_deg"] - p["stripe_angle_deg"]) % 180 - 90) < 1e-3
        if p["stripe_angle_deg"] is not None:
            # the walking direction is the stripes' perpendicular turned by the measured skew
            assert -90 < p["skew_deg"] <= 90
            d = (p["crossing_angle_deg"] - p["skew_deg"] - p["stripe_angle_deg"]) % 180
            assert d == pytest.approx(90, abs=2e-3)
        else:
            assert p["skew_deg"] is None


def test_an_intersection_chip_runs_whole():
    """A 72 m chip (576 px at the shipped 0.125 m, 720 px for a 0.10 m model) is one forward pass, not
    four 512-px tiles, and finds the same crossings at the same places as the tiled run."""
    from zebra_gis.training.detector import single_tile_max_for

    det = Detector.from_package()
    assert det.gsd in (0.1, 0.125) and det.tile_size == 512
    side = round(72.0 / det.gsd)  # the 72 m chip in model pixels (a multiple of 16 at both GSDs)
    assert det.single_tile_max == single_tile_max_for(det.gsd) >= side
    assert single_tile_max_for(0.1) == 768 and single_tile_max_for(0.125) == 624
    tiled = Detector(det.model.path, tile_size=512)
    assert tiled.single_tile_max == 512
    patch, chip = rendered_chips()[2]
    big = cv2.resize(chip.image, (720, 720), interpolation=cv2.INTER_LINEAR)  # read as 0.1 m: a 72 m chip, crossings 1.4x larger
    seen = []
    for d in (det, tiled):
        run = d._run_tiles
        d._run_tiles = lambda tiles, run=run: (seen.append([t.shape[:2] for t in tiles]), run(tiles))[1]
    a = det.detect_chip(big, gsd=0.1)
    b = tiled.detect_chip(big, gsd=0.1)
    assert seen[0] == [(side, side)] and len(seen[1]) == 4
    assert len(a) == len(b) >= 1
    for x in a:
        y = min(b, key=lambda d: math.dist(d.center_px, x.center_px))
        assert math.dist(y.center_px, x.center_px) * 0.1 < 0.3


def test_detect_image_cli_format(tmp_path):
    patch, chip = rendered_chips()[1]
    path = tmp_path / "chip.jpg"
    cv2.imwrite(str(path), chip.image[..., ::-1], [cv2.IMWRITE_JPEG_QUALITY, 95])
    out = tmp_path / "out.geojson"
    res = CliRunner().invoke(main, ["detect-image", str(path), "--gsd", "0.10", "--out", str(out)])
    assert res.exit_code == 0, res.output
    fc = json.loads(out.read_text())
    _validate_fc(fc, chip.width, chip.height)
    clean = clean_crossings(patch)
    assert len(fc["features"]) >= len(clean) >= 1
    # each clean crossing: a verified detection near it with the right walking direction
    for c in clean:
        t = Polygon(c["footprint_px"]).centroid
        f = min(fc["features"], key=lambda f: math.dist((f["properties"]["center_x"], f["properties"]["center_y"]),
                                                        (t.x, t.y)))
        assert math.dist((f["properties"]["center_x"], f["properties"]["center_y"]), (t.x, t.y)) * 0.1 < 1.0
        assert f["properties"]["verified"]
        # stripes' long axis (traffic direction); the walking direction of a skewed crossing is not
        # perpendicular to it, so compare the stripe direction
        err = abs(f["properties"]["stripe_angle_deg"] - c["stripe_angle_deg"]) % 180
        assert min(err, 180 - err) < 5.0
    # stdout variant, with a threshold that removes everything
    res = CliRunner().invoke(main, ["detect-image", str(path), "--gsd", "0.10", "--threshold", "1.0"])
    assert res.exit_code == 0
    fc2 = json.loads(res.stdout)
    assert fc2["features"] == []
    # "--out -" is standard output, as for other tools (it wrote a file named "-")
    dash = CliRunner().invoke(main, ["detect-image", str(path), "--gsd", "0.10", "--out", "-"], catch_exceptions=False)
    assert dash.exit_code == 0 and json.loads(dash.stdout) == fc and not (tmp_path / "-").exists()
    help_text = CliRunner().invoke(main, ["detect-image", "--help"]).output
    for word in ("x to the", "y down", "top-left corner", "stripe_angle_deg", "crossing_angle_deg",
                 "clockwise from image-up in [0, 180)", "classifier_score", "verified"):
        assert word in help_text, word


def test_angles_round_inside_zero_to_180():
    """An axis-aligned crossing measured at 179.9996 degrees was written as 180.0."""
    from zebra_gis.detect import _angle, _skew

    assert [_angle(v) for v in (179.9996, -0.0001, 359.9999, 0.0, 90.0004, 179.9994)] == [
        0.0, 0.0, 0.0, 0.0, 90.0, 179.999]
    assert _angle(float("nan")) is None and _angle(None) is None
    assert _angle(-179.9) == 0.1 and str(_angle(-0.0)) == "0.0" and str(_skew(0.0, 90.0)) == "0.0"
    assert _skew(0.0, 115.0) == 25.0 and _skew(10.0, 95.0) == -5.0 and _skew(30.0, 120.0) == 0.0
    assert _skew(170.0, 79.0) == -1.0 and _skew(float("nan"), 3.0) is None


def test_a_crossing_cut_by_the_image_border_is_kept_whatever_the_classifier_says():
    """The classifier's crop of a crossing cut by the border mirrors the visible part: its score
    drops, so by default the border-cut detection stays verified; --classify-border-cuts lets the
    classifier veto it."""
    crop, visible, chip, fp = border_cut_crop()

    def at(fc, x, y):
        return min(fc["features"], key=lambda f: math.dist((f["properties"]["center_x"], f["properties"]["center_y"]),
                                                           (x, y)))

    whole = at(detect_image(chip.image, gsd=0.1), fp.centroid.x, fp.centroid.y)["properties"]
    assert not whole["cut_by_border"] and whole["classifier_score"] > 0.95
    # the threshold between the two scores makes the classifier's veto visible (the scores depend
    # on the render: 0.94 / 0.999 and 0.979 / 0.997 measured on two renders of the scene)
    first = at(detect_image(crop, gsd=0.1), visible.centroid.x, visible.centroid.y)["properties"]
    thr = (first["classifier_score"] + whole["classifier_score"]) / 2.0
    runs = {}
    for strict in (False, True):
        fc = detect_image(crop, gsd=0.1, cls_threshold=thr, classify_border_cuts=strict)
        _validate_fc(fc, crop.shape[1], crop.shape[0])
        assert fc["properties"]["classify_border_cuts"] is strict
        f = at(fc, visible.centroid.x, visible.centroid.y)["properties"]
        assert math.dist((f["center_x"], f["center_y"]), (visible.centroid.x, visible.centroid.y)) * 0.1 < 3.0
        runs[strict] = f
    cut = runs[False]
    # the mirrored crop scores lower (classifier 1.0.0: 0.997 -> 0.61; 1.1.0: 0.999 -> 0.94 and
    # 0.997 -> 0.979), under the threshold this test sets to make the classifier's veto visible
    assert cut["cut_by_border"] and cut["classifier_score"] < whole["classifier_score"] - 0.01
    assert cut["classifier_score"] < thr
    assert cut["verified"] and not runs[True]["verified"]
    assert runs[True]["classifier_score"] == cut["classifier_score"]


def test_detect_image_errors(tmp_path, monkeypatch):
    res = CliRunner().invoke(main, ["detect-image", str(tmp_path / "nope.jpg"), "--gsd", "0.1"])
    assert res.exit_code == 1 and "not found" in res.output
    bad = tmp_path / "bad.png"
    bad.write_bytes(b"garbage")
    res = CliRunner().invoke(main, ["detect-image", str(bad), "--gsd", "0.1"])
    assert res.exit_code == 1 and "Error" in res.output
    img = tmp_path / "plain.png"
    cv2.imwrite(str(img), np.zeros((64, 64, 3), np.uint8))
    res = CliRunner().invoke(main, ["detect-image", str(img)])  # no --gsd, no georeference
    assert res.exit_code == 1 and "--gsd" in res.output
    # a 600-byte JPEG whose header declares 30,000² px is refused from its header, not decoded
    # (a 150 kB PNG declaring 30,000² took 5.4 GB and 24 s before the size was checked)
    ok, enc = cv2.imencode(".jpg", np.full((16, 16, 3), 128, np.uint8))
    data = bytearray(enc.tobytes())
    i = data.index(b"\xff\xc0")
    data[i + 5:i + 9] = (30000).to_bytes(2, "big") * 2
    (tmp_path / "bomb.jpg").write_bytes(bytes(data))
    res = CliRunner().invoke(main, ["detect-image", str(tmp_path / "bomb.jpg"), "--gsd", "0.1"])
    assert res.exit_code == 1 and "bomb.jpg is 30000x30000 px, too large to detect in one piece" in res.output
    # under that bound but over the model's 150 Mpx at its GSD: refused from the header as well,
    # nothing decoded (a 180 Mpx JPEG was decoded, 1.7 GB and 27 s, before the resampled size was
    # checked)
    import zebra_gis.imagery.geotiff as geotiff

    decoded = []
    for mod, name in ((cv2, "imread"), (geotiff, "read_bands")):
        real = getattr(mod, name)
        monkeypatch.setattr(mod, name, lambda *a, _real=real, **k: decoded.append(a[0]) or _real(*a, **k))
    data[i + 5:i + 9] = (12000).to_bytes(2, "big") + (15000).to_bytes(2, "big")
    (tmp_path / "big.jpg").write_bytes(bytes(data))
    for gsd, said in (("0.1", "the image is 15000x12000 px, more than 150 Mpx at once"),
                      ("0.11", "the 15000x12000 px image becomes 16500x13200 px at the model's 0.1 m")):
        res = CliRunner().invoke(main, ["detect-image", str(tmp_path / "big.jpg"), "--gsd", gsd])
        assert res.exit_code == 1 and said in res.output, res.output
    # a GeoTIFF too (a sparse 13,000² file of a few kB: 507 MB once read), its own GSD taken
    with rasterio.open(tmp_path / "big.tif", "w", driver="GTiff", width=13000, height=13000, count=3,
                       dtype="uint8", crs="EPSG:32633", transform=Affine(0.1, 0, 500000, 0, -0.1, 5800000),
                       tiled=True, sparse_ok=True) as ds:
        ds.write(np.full((3, 16, 16), 90, np.uint8), window=rasterio.windows.Window(0, 0, 16, 16))
    res = CliRunner().invoke(main, ["detect-image", str(tmp_path / "big.tif")])
    assert res.exit_code == 1 and "the image is 13000x13000 px, more than 150 Mpx at once" in res.output, res.output
    assert decoded == []
    # OpenCV decodes by content: a Radiance HDR named .png is refused, not decoded
    (tmp_path / "hdr.png").write_bytes(cv2.imencode(".hdr", np.ones((64, 64, 3), np.float32))[1].tobytes())
    res = CliRunner().invoke(main, ["detect-image", str(tmp_path / "hdr.png"), "--gsd", "0.1"])
    assert res.exit_code == 1 and "hdr.png is neither a JPEG nor a PNG by its content" in res.output


def test_tiling_merges_duplicates():
    """A large mosaic (tiled with overlap) gives each crossing once, at the same place as the chip."""
    det = Detector.from_package()
    det_small_tiles = Detector(det.model.path, tile_size=192, overlap=64)
    patch, chip = rendered_chips()[2]
    ref = det.detect_chip(chip.image, gsd=0.1)
    tiled = det_small_tiles.detect_chip(chip.image, gsd=0.1)  # 512 model px → 9 tiles of 192
    # each crossing once: no two detections of the tiled run on one crossing, none it adds; the
    # clear ones (score ≥ 0.7) all found (a faint one, 63 % visible at 0.61, may fall below the
    # 0.55 threshold with the tiles' smaller context)
    assert all(math.dist(a.center_px, b.center_px) * 0.1 > 3.0 for i, a in enumerate(tiled) for b in tiled[i + 1:])
    assert all(min(math.dist(t.center_px, r.center_px) for r in ref) * 0.1 < 0.5 for t in tiled)
    strong = [d for d in ref if d.score >= 0.7]
    assert strong and all(min(math.dist(t.center_px, r.center_px) for t in tiled) * 0.1 < 0.5 for r in strong)
    # crossings cut by the image border may shift a little (less context); compare the others
    inner_ref = [d for d in strong if all(5 < v < 507 for v in np.asarray(d.polygon_px).ravel())]
    assert inner_ref
    for a in inner_ref:
        b = min(tiled, key=lambda d: math.dist(d.center_px, a.center_px))
        assert math.dist(b.center_px, a.center_px) * 0.1 < 0.3
    # a 2×2 mosaic of the chip: four times the crossings, none duplicated on the seams
    big = np.concatenate([np.concatenate([chip.image, chip.image], axis=1)] * 2, axis=0)
    mos = det_small_tiles.detect_chip(big, gsd=0.1)
    assert len(mos) >= 4 * len(inner_ref)
    assert len(mos) <= 4 * len(ref) + 2


def test_geodataframe_and_world_coords():
    patch, chip = rendered_chips()[0]
    det = Detector.from_package()
    dets = det.detect_chip(chip)
    gdf = detections_to_geodataframe(dets, chip, classifier_scores=np.linspace(0, 1, len(dets)))
    assert len(gdf) == len(dets) and gdf.crs == chip.crs
    for d, (_, row) in zip(dets, gdf.iterrows(), strict=True):
        assert row.geometry.area == pytest.approx(d.polygon.area * chip.gsd ** 2, rel=1e-6)
        assert row.geometry.centroid.distance(Polygon(d.polygon_world).centroid) < 1e-6
    empty = detections_to_geodataframe([], chip)
    assert len(empty) == 0 and "score" in empty.columns


def test_mask_to_boxes_and_nms():
    prob = np.zeros((100, 100), np.float32)
    prob[20:30, 10:60] = 0.9            # 50 × 10 px bar
    prob[70:72, 70:72] = 0.9            # too small
    boxes = mask_to_boxes(prob, threshold=0.5, min_area_px=20)
    assert len(boxes) == 1
    corners, score, area = boxes[0]
    poly = Polygon(corners)
    assert area == 500 and score == pytest.approx(0.9)
    assert poly.area == pytest.approx(500, rel=0.02)
    assert poly.centroid.x == pytest.approx(35.0, abs=0.01) and poly.centroid.y == pytest.approx(25.0, abs=0.01)
    a, b, c = Polygon([(0, 0), (10, 0), (10, 10), (0, 10)]), Polygon([(1, 0), (11, 0), (11, 10), (1, 10)]), \
        Polygon([(20, 0), (30, 0), (30, 10), (20, 10)])
    assert polygon_nms([a, b, c], np.array([0.5, 0.9, 0.4])) == [1, 2]


def test_detect_image_array_without_crossings():
    img = np.full((300, 400, 3), 90, np.uint8)
    fc = detect_image(img, gsd=0.1)
    assert fc["features"] == [] and fc["properties"]["width"] == 400 and fc["properties"]["height"] == 300
    with pytest.raises(ValueError):
        detect_image(img)


def test_test_time_augmentation():
    """TTA averages the probability maps of the flipped views, mapped back to the input frame."""
    from zebra_gis.detect import Classifier

    det = Detector.from_package(tta=1)
    patch, chip = rendered_chips()[1]
    # a 256² window of the chip at the model's GSD around its surest crossing (a chip shrunk to
    # 256² would show the crossings at twice the model's GSD, which 1.6.0 no longer fires on)
    cx, cy = max(det.detect_chip(chip), key=lambda d: d.score).center_px
    x0 = int(np.clip(cx - 128, 0, chip.image.shape[1] - 256))
    y0 = int(np.clip(cy - 128, 0, chip.image.shape[0] - 256))
    small = np.ascontiguousarray(chip.image[y0:y0 + 256, x0:x0 + 256])
    p1 = det.probability(small)
    p_lr = det.probability(np.ascontiguousarray(small[:, ::-1]))[:, ::-1]
    p_rot = det.probability(np.ascontiguousarray(np.rot90(small)))  # counter-clockwise view
    p2 = Detector(det.model.path, tta=2).probability(small)
    np.testing.assert_allclose(p2, (p1 + p_lr) / 2, atol=1e-5)
    p8 = Detector(det.model.path, tta=8).probability(small)
    assert p8.shape == p1.shape
    # the rotated view, mapped back, agrees with the plain map where the crossing is
    back = np.rot90(p_rot, -1)
    core = p1 > 0.7
    assert core.sum() > 50 and np.mean(np.abs(back[core] - p1[core])) < 0.15
    # detections with TTA: the same clean crossings, within 0.3 m
    clean = clean_crossings(patch)
    ref = det.detect_chip(chip)
    aug = Detector(det.model.path, tta=8).detect_chip(chip)
    assert len(aug) >= len(clean) >= 1
    for a in ref:
        if a.score < 0.85:
            continue
        b = min(aug, key=lambda d: math.dist(d.center_px, a.center_px))
        assert math.dist(b.center_px, a.center_px) * chip.gsd < 0.3
    # classifier TTA: mean over the symmetries of the crop; a square crop's views are exact
    cls = Classifier.from_package(tta=1)
    crops = cls.crops(chip, np.array([d.center_px for d in ref]))
    views = [crops, crops[:, :, ::-1], crops[:, ::-1], crops[:, ::-1, ::-1]]
    want = np.mean([cls.predict_crops(np.ascontiguousarray(v)) for v in views], axis=0)
    got = Classifier(cls.model.path, tta=4).predict_crops(crops)
    np.testing.assert_allclose(got, want, atol=1e-5)
    with pytest.raises(ValueError, match="tta"):
        Detector(det.model.path, tta=3)


def test_tta_option_reaches_the_models(tmp_path):
    """--tta on detect-image (and detect_image / load_models) sets the views of the models it loads;
    one view is the plain map: same crossings, footprints equal to Detector(tta=1)'s."""
    from zebra_gis.detect import load_models

    det, cls = load_models(threads=1, tta=1)
    assert det.tta == 1 and cls.tta == 1
    dm, cm = load_models(threads=1)   # the shipped detector's own views (1.6.0: the four flips)
    assert dm.tta == dm.metadata["tta"] == 4 and cm.tta == cm.metadata.get("tta", 1)
    assert load_models(det, False)[1] is None and load_models(det, cls)[0] is det
    patch, chip = rendered_chips()[1]
    path = tmp_path / "chip.png"
    cv2.imwrite(str(path), chip.image[..., ::-1])
    res = CliRunner().invoke(main, ["detect-image", str(path), "--gsd", "0.10", "--tta", "1"])
    assert res.exit_code == 0, res.output
    fc = json.loads(res.stdout)
    ref = det.detect_chip(chip.image, gsd=0.1)   # detect-image keeps every detection (verified or not)
    got = sorted((f["properties"]["center_x"], f["properties"]["center_y"]) for f in fc["features"])
    want = sorted(d.center_px for d in ref)
    assert len(got) == len(want) >= len(clean_crossings(patch)) >= 1
    assert max(math.dist(a, b) for a, b in zip(got, want, strict=True)) < 1e-3
    res = CliRunner().invoke(main, ["detect-image", str(path), "--gsd", "0.10", "--tta", "3"])
    assert res.exit_code == 2 and "3" in res.output


def test_threads_caps_opencv_too(tmp_path):
    """--threads sized onnxruntime only; OpenCV took every core the machine shows (a container
    limited to one CPU of a large host oversubscribed it)."""
    img = tmp_path / "x.png"
    cv2.imwrite(str(img), np.full((96, 96, 3), 90, np.uint8))
    before = cv2.getNumThreads()
    try:
        cv2.setNumThreads(3)
        res = CliRunner().invoke(main, ["detect-image", str(img), "--gsd", "0.1"])
        assert res.exit_code == 0 and cv2.getNumThreads() == 3  # left out: OpenCV's own
        res = CliRunner().invoke(main, ["detect-image", str(img), "--gsd", "0.1", "--threads", "1"])
        assert res.exit_code == 0, res.output
        assert cv2.getNumThreads() == 1
    finally:
        cv2.setNumThreads(before)


# --- cases found by mutation testing (thirty-third session): each fails on a plausible slip


def test_polygon_nms_thresholds():
    """IoU 0.4 >= 0.3 drops the lower-scored box,
    IoU 0.25 (40 % covered) keeps it, 80 % containment drops it."""
    from zebra_gis.detect import polygon_nms

    a = box(0, 0, 10, 1)
    assert polygon_nms([a, box(4.3, 0, 14.3, 1)], np.array([0.9, 0.8])) == [0]      # IoU 5.7/14.3 = 0.40
    assert polygon_nms([a, box(6, 0, 16, 1)], np.array([0.9, 0.8])) == [0, 1]        # IoU 0.25, 40 % inside
    big, small = box(0, 0, 10, 4), box(8, 0, 10.5, 2)                                 # 4 of 5 m2 inside, IoU 0.10
    assert polygon_nms([big, small], np.array([0.9, 0.8])) == [0]
    assert polygon_nms([big, small], np.array([0.9, 0.8]), containment=0.85) == [0, 1]


def test_cut_by_border_tolerance_is_in_metres():
    """A footprint within BORDER_CUT_M (0.25 m = 2.5 px at 0.1 m/px) of an edge is cut;
    2 px off it is cut, 3 px off it is not."""
    from zebra_gis.detect import BORDER_CUT_M, Detection, cut_by_border

    assert BORDER_CUT_M == 0.25

    def det(x0):
        poly = np.array([[x0, 40.0], [x0 + 20, 40.0], [x0 + 20, 50.0], [x0, 50.0]])
        return Detection(polygon_px=poly, score=0.9, center_px=(x0 + 10, 45.0), area_m2=2.0)

    assert cut_by_border([det(2.0), det(3.0), det(78.0)], 100, 100, gsd=0.1).tolist() == [True, False, True]


def test_skew_of_a_square_pair_is_plus_90_not_minus_90():
    """_skew is in (-90, 90]: a walking direction along the stripes gives +90."""
    from zebra_gis.detect import _skew

    assert _skew(0.0, 0.0) == 90.0 and _skew(10.0, 100.0) == 0.0 and _skew(0.0, 179.0) == 89.0


def test_tiles_step_by_tile_size_minus_overlap():
    """A 192 x 448 image with 192-px tiles overlapping by 64 px is read as tiles at
    columns 0, 128 and 256 (steps of 192 - 64): columns 192-255 lie in the middle tile alone, and
    the map there is that tile's own map."""
    from zebra_gis.detect import to_model_resolution

    det = Detector(Detector.from_package().model.path, tile_size=192, overlap=64)
    _, chip = rendered_chips()[4]   # crossings in rows 160-351: the tiles' maps differ
    small, _, _ = to_model_resolution(chip.image, 0.1, det.gsd)
    img = np.ascontiguousarray(small[160:352, :448])
    assert img.shape[:2] == (192, 448)
    p = det.probability(img)
    tile = lambda x: det.probability(np.ascontiguousarray(img[:, x:x + 192]))  # noqa: E731
    p0, p128, p256 = tile(0), tile(128), tile(256)
    assert np.allclose(p[:, :128], p0[:, :128], atol=1e-5)
    assert np.allclose(p[:, 192:256], p128[:, 64:128], atol=1e-5)
    assert np.allclose(p[:, 320:], p256[:, 64:], atol=1e-5)
    lo, hi = np.minimum(p0[:, 128:], p128[:, :64]), np.maximum(p0[:, 128:], p128[:, :64])
    assert ((p[:, 128:192] >= lo - 1e-5) & (p[:, 128:192] <= hi + 1e-5)).all()   # an average of the two


def test_detect_image_checks_its_arguments_before_loading_the_models(tmp_path, monkeypatch):
    """A missing file, a bad gsd or an array without one are named before the two models load."""
    import zebra_gis.detect as D
    from zebra_gis.errors import InputFileNotFoundError, OptionError

    def no_models(*a, **k):
        raise AssertionError("the models were loaded first")

    monkeypatch.setattr(D, "load_models", no_models)
    with pytest.raises(InputFileNotFoundError, match="image not found"):
        D.detect_image(tmp_path / "nope.jpg", gsd=0.1)
    with pytest.raises(OptionError, match="gsd=-1 must be a number > 0"):
        D.detect_image(np.zeros((8, 8, 3), np.uint8), gsd=-1)
    with pytest.raises(OptionError, match="required for an array"):
        D.detect_image(np.zeros((8, 8, 3), np.uint8))


def test_detect_image_without_a_classifier_is_refused_with_a_reason():
    """load_models' classifier=False (no classifier) reached detect_image as None: an
    AttributeError ('NoneType' object has no attribute 'threshold') after the detector ran."""
    from zebra_gis.errors import OptionError

    with pytest.raises(OptionError, match="detect_image needs a classifier"):
        detect_image(np.zeros((64, 64, 3), np.uint8), gsd=0.1, classifier=False)


def test_detect_image_unknown_orientation_method_is_refused():
    """An unknown orientation_method reached estimate_orientation inside the per-detection
    ``except (ValueError, RuntimeError)``: its OptionError became a null angle on every feature."""
    from zebra_gis.errors import OptionError

    with pytest.raises(OptionError, match="unknown orientation method 'bogus'; use one of default, linescan"):
        detect_image(np.zeros((64, 64, 3), np.uint8), gsd=0.1, orientation_method="bogus")


# --- cases found by mutation testing (round 3) ---


def test_boxes_map_back_per_axis_and_measure_at_the_model_gsd():
    """Model-pixel boxes go back to input pixels by ``x / sx`` and ``y / sy`` (the two differ when
    the resampled sides round differently); the area is measured, and the least area applied, at
    the model's GSD (0.1 m), whatever the input's."""
    det = Detector.from_package()
    assert det.gsd == 0.1 and det.min_area_m2 == 2.0
    prob = np.zeros((80, 120), np.float32)
    prob[20:40, 30:90] = 0.9  # 20 x 60 model px = 12 m²
    prob[50:60, 0:30] = 0.8  # 10 x 30 model px = 3 m²: above the 2 m² least area
    prob[62:70, 100:110] = 0.8  # 0.8 m²: below it
    dets = det._boxes(prob, 0.5, 0.25, 0.05, 0.0, None)
    assert len(dets) == 2
    big, small = dets
    np.testing.assert_allclose(big.polygon_px.min(axis=0), [60.0, 80.0], atol=1e-6)
    np.testing.assert_allclose(big.polygon_px.max(axis=0), [180.0, 160.0], atol=1e-6)
    assert big.center_px == pytest.approx((120.0, 120.0))
    assert big.area_m2 == pytest.approx(12.0) and small.area_m2 == pytest.approx(3.0)
    assert big.score == pytest.approx(0.9) and small.score == pytest.approx(0.8)


def test_tta_views_are_the_eight_symmetries_each_undone_by_its_inverse():
    """Each TTA view (forward on the ``(H, W, 3)`` tile, inverse on the ``(H, W)`` map) maps the
    map back onto the tile's pixels; the eight views are the eight distinct symmetries of the square."""
    from zebra_gis.detect import _FLIPS

    img = np.arange(5 * 7 * 3, dtype=np.float32).reshape(5, 7, 3)
    assert len(_FLIPS) == 8
    seen = set()
    for fwd, inv in _FLIPS:
        view = fwd(img)
        np.testing.assert_array_equal(inv(view[..., 0]), img[..., 0])
        seen.add(view[..., 0].tobytes() + bytes(view.shape[:2]))
    assert len(seen) == 8


def test_classifier_batches_keep_the_crops_in_order():
    """Scores of crops run in batches of two are those of each crop run alone, in the input order."""
    from zebra_gis.detect import Classifier

    cls = Classifier.from_package(tta=1, batch_size=2)
    rng = np.random.default_rng(3)
    s = cls.input_size
    crops = np.stack([np.clip(rng.normal(60 + 40 * i, 25, (s, s, 3)), 0, 255).astype(np.uint8) for i in range(5)])
    alone = np.array([cls.predict_crops(crops[i:i + 1])[0] for i in range(5)])
    assert np.ptp(alone) > 1e-4  # distinct crops, distinct scores
    np.testing.assert_allclose(cls.predict_crops(crops), alone, atol=1e-6)


# --- cases found by mutation testing (round 3c) ---


@pytest.mark.parametrize(("shape", "corners", "ring", "centre"), [
    # wider than high: x is clipped to the width (400), not to the height (200)
    ((200, 400), [(330, 80), (410, 80), (410, 120), (330, 120)],
     [[330.0, 80.0], [400.0, 80.0], [400.0, 120.0], [330.0, 120.0], [330.0, 80.0]], (370.0, 100.0)),
    # higher than wide: x beyond the width (200) is clipped to it, y to the height (400)
    ((400, 200), [(150, 380), (230, 380), (230, 420), (150, 420)],
     [[150.0, 380.0], [200.0, 380.0], [200.0, 400.0], [150.0, 400.0], [150.0, 380.0]], (190.0, 400.0)),
])
def test_detect_image_clips_corners_to_each_side_of_a_non_square_image(monkeypatch, shape, corners, ring, centre):
    """Corners beyond the border move onto it, x to the width and y to the height; ``center_x`` and
    ``center_y`` stay the detection's own centre (not the clipped ring's)."""
    from zebra_gis.detect import Classifier, Detection

    det, cls = Detector.from_package(), Classifier.from_package(tta=1)
    poly = np.array(corners, float)
    found = [Detection(poly, 0.9, tuple(poly.mean(axis=0)), 3.2)]
    monkeypatch.setattr(det, "detect_chip", lambda *a, **k: [Detection(d.polygon_px.copy(), d.score, d.center_px,
                                                                      d.area_m2) for d in found])
    img = np.clip(np.random.default_rng(0).normal(90, 10, (*shape, 3)), 0, 255).astype(np.uint8)
    fc = detect_image(img, gsd=0.1, detector=det, classifier=cls)
    _validate_fc(fc, shape[1], shape[0])
    (f,) = fc["features"]
    assert f["geometry"]["coordinates"] == [ring]
    p = f["properties"]
    assert (p["center_x"], p["center_y"]) == centre
    assert p["cut_by_border"] and p["verified"] and p["area_m2"] == 3.2


def test_classifier_crops_scale_x_and_y_apart():
    """A 21 x 1000 px image at 0.15 m/px is 16 x 750 px at the classifier's 0.2 m/px: sx = 16/21,
    sy = 0.75. The crop centred on input row 800 is centred on model row 600 (the bright rows),
    not on 800 * sx = 609.5."""
    from zebra_gis.detect import Classifier, to_model_resolution

    cls = Classifier.from_package(tta=1)
    img = np.full((1000, 21, 3), 40, np.uint8)
    img[798:802] = 230
    small, sx, sy = to_model_resolution(img, 0.15, cls.gsd)
    assert small.shape == (750, 16, 3) and sx == pytest.approx(16 / 21) and sy == 0.75
    (crop,) = cls.crops(img, np.array([[10.5, 800.0]]), gsd=0.15)
    h = cls.input_size // 2
    assert crop[h - 3:h + 3, 0, 0].tolist() == [40, 135, 230, 230, 135, 40]


def test_crops_are_centred_in_corner_convention_and_components_join_at_corners():
    """``extract_crops`` centred on (10, 12) in corner convention: a 4-px crop of a ramp of 10 per
    column covers columns 8-11 (80-110), sub-pixel centres interpolate; two squares touching at a
    corner are one component (8-connectivity): one box of 200 px, mean score 0.8."""
    from zebra_gis.detect import extract_crops

    ramp = np.repeat(np.repeat((10 * np.arange(25)).astype(np.uint8)[None, :, None], 25, axis=0), 3, axis=2)
    crops = extract_crops(ramp, np.array([[10.0, 12.0], [10.25, 12.0]]), 4)
    assert crops.shape == (2, 4, 4, 3)
    assert crops[:, 0, :, 0].tolist() == [[80, 90, 100, 110], [82, 92, 102, 112]]
    prob = np.zeros((40, 40), np.float32)
    prob[5:15, 5:15] = 0.9
    prob[15:25, 15:25] = 0.7
    (box,) = mask_to_boxes(prob, threshold=0.5, min_area_px=20)
    corners, score, area = box
    assert area == 200.0 and score == pytest.approx(0.8)
    assert Polygon(corners).centroid.x == pytest.approx(15.0, abs=0.01)


def test_a_single_tile_is_padded_to_the_stride_by_reflection(monkeypatch):
    """A 70 x 90 px image at the model GSD runs as one 80 x 96 tile (the next multiples of the
    16-px stride), padded by reflection (row 70 is row 68, column 90 is column 88), not zeros;
    the map is cut back to 70 x 90."""
    det = Detector.from_package(tta=1)
    assert det.stride == 16 and det.single_tile_max >= 96
    seen = []
    run = det.model.run
    monkeypatch.setattr(det.model, "run", lambda x: (seen.append(np.array(x)), run(x))[1])
    img = np.random.default_rng(1).integers(0, 255, (70, 90, 3), dtype=np.uint8)
    assert det.probability(img).shape == (70, 90)
    (batch,) = seen
    assert batch.shape == (1, 3, 80, 96)
    tile = batch[0].transpose(1, 2, 0)
    np.testing.assert_array_equal(tile[:70, :90], img)
    np.testing.assert_array_equal(tile[70:, :90], img[68:58:-1])
    np.testing.assert_array_equal(tile[:70, 90:], img[:, 88:82:-1])


def test_shrinking_to_the_model_gsd_averages_areas():
    """Columns 0, 255, 0 repeated at 1/30 m/px shrink 3x to 0.1 m/px as their mean, 85 everywhere
    (bilinear sampling would pick the middle column: 255)."""
    from zebra_gis.detect import to_model_resolution

    img = np.zeros((9, 30, 3), np.uint8)
    img[:, 1::3] = 255
    small, sx, sy = to_model_resolution(img, 0.1 / 3, 0.1)
    assert small.shape == (3, 10, 3) and sx == sy == pytest.approx(1 / 3)
    assert np.unique(small).tolist() == [85]
