"""The shipped ONNX models: metadata, size, and crossings found in freshly rendered synthetic chips.

The chips are rendered with :mod:`zebra_gis.synth` from ``tests/data/helsinki_clip.osm.bz2``
(Helsinki: a city whose renders were *not* used to train the shipped models).
"""

from __future__ import annotations

import functools
import math
from pathlib import Path

import numpy as np
import pytest
from affine import Affine
from shapely.geometry import Point, Polygon

from zebra_gis.detect import Classifier, Detector
from zebra_gis.errors import InputFileNotFoundError, ModelError
from zebra_gis.imagery.chip import Chip
from zebra_gis.models.runtime import OnnxModel, package_model_path

DATA = Path(__file__).parent / "data"
HELSINKI = DATA / "helsinki_clip.osm.bz2"
BBOX = (24.9360, 60.1665, 24.9420, 60.1695)  # © OpenStreetMap contributors (ODbL)


@functools.lru_cache(maxsize=1)
def synthetic_scene():
    """Scene geometry of a small Helsinki bbox (built once per test session)."""
    from zebra_gis.synth.inputs import scene_inputs
    from zebra_gis.synth.scene import build_scene

    return build_scene(scene_inputs(HELSINKI, bbox=BBOX), seed=3)


@functools.lru_cache(maxsize=4)
def rendered_chips(n: int = 6, size: int = 512, gsd: float = 0.1):
    """``n`` patches centred on scene crossings (random rotation), as (Patch, Chip) pairs."""
    from zebra_gis.synth.patches import render_patch

    g = synthetic_scene()
    rng = np.random.default_rng(7)
    ex = g.extent
    inside = [c for c in g.crossings if ex[0] + 30 < c.center[0] < ex[2] - 30 and ex[1] + 30 < c.center[1] < ex[3] - 30]
    picks = [inside[i] for i in rng.choice(len(inside), size=min(n, len(inside)), replace=False)]
    out = []
    for k, c in enumerate(picks):
        p = render_patch(g, (c.center[0] + rng.normal(0, 4), c.center[1] + rng.normal(0, 4)),
                         float(rng.uniform(0, 360)), size=size, gsd=gsd, index=100 + k)
        chip = Chip(image=p.image, transform=p.transform, crs=g.crs, gsd=gsd,
                    center=tuple(p.transform @ (size / 2, size / 2)), id=f"t{k}")
        out.append((p, chip))
    return tuple(out)


def border_cut_crop():
    """A rendered chip cropped through a clean crossing, 30 % of its width left at the left border:
    ``(crop, visible part of the footprint in crop pixels, whole chip, whole footprint)`` at 0.1 m."""
    from shapely.affinity import translate
    from shapely.geometry import Polygon

    patch, chip = rendered_chips()[0]
    c = next(c for c in clean_crossings(patch) if 100 < Polygon(c["footprint_px"]).centroid.x < 412)
    fp = Polygon(c["footprint_px"])
    x_cut = int(fp.bounds[0] + 0.7 * (fp.bounds[2] - fp.bounds[0]))
    crop = np.ascontiguousarray(chip.image[:, x_cut:])
    visible = fp.intersection(Polygon([(x_cut, 0), (chip.width, 0), (chip.width, chip.height), (x_cut, chip.height)]))
    return crop, translate(visible, -x_cut, 0), chip, fp


def clean_crossings(patch) -> list[dict]:
    """Crossings fully inside the patch and mostly visible (the ones a detector must find)."""
    return [c for c in patch.info["crossings"]
            if c["inside_fraction"] >= 0.999 and c["visible_fraction"] >= 0.8 and c["labelled"]]


# ----------------------------------------------------------------------------------------------


@pytest.mark.parametrize("name", ["detector.onnx", "classifier.onnx"])
def test_shipped_model_metadata(name):
    path = package_model_path(name)
    assert path.stat().st_size <= 20e6
    m = OnnxModel(path)
    md = m.metadata
    for key in ("input_size", "gsd_m", "normalisation", "classes", "score_threshold", "version",
                "training_data", "architecture", "trained_at", "seed", "val_metrics"):
        assert key in md, key
    assert isinstance(md["normalisation"], dict) and len(md["normalisation"]["mean"]) == 3
    assert len(md["normalisation"]["std"]) == 3 and all(s > 0 for s in md["normalisation"]["std"])
    assert 0.05 <= m.gsd <= 0.5
    assert isinstance(md["classes"], dict) and "pedestrian_crossing" in md["classes"].values()
    assert isinstance(md["seed"], int)
    assert isinstance(md["val_metrics"], dict) and md["val_metrics"]
    assert "poznan" in md["training_data"] and any(k.startswith("synthetic") for k in md["training_data"])
    # the training code's version constants follow the shipped weights (bumped with each release;
    # importing the training modules needs neither torch nor onnx)
    from zebra_gis.training.classifier import CLASSIFIER_VERSION
    from zebra_gis.training.detector import DETECTOR_VERSION
    assert md["version"] == (CLASSIFIER_VERSION if name == "classifier.onnx" else DETECTOR_VERSION)
    if name == "classifier.onnx":
        assert md["crop_size_m"] == pytest.approx(md["input_size"][0] * md["gsd_m"])
    else:
        # the pipeline's threshold when both verifications follow is at most the plain one
        det = Detector(path)
        assert det.score_threshold == pytest.approx(0.55)
        assert det.score_threshold_verified == pytest.approx(0.50) == md["score_threshold_verified"]
        assert "score_threshold_verified" in md["changes"]


def test_detector_input_axes_are_dynamic():
    det = Detector.from_package()
    shape = det.model.session.get_inputs()[0].shape
    assert len(shape) == 4 and not isinstance(shape[2], int) and not isinstance(shape[3], int)
    # any multiple of 16 runs and gives a same-size probability map
    for h, w in ((64, 96), (128, 320)):
        out = det.model.run(np.full((2, 3, h, w), 120, np.float32))
        assert out.shape == (2, 1, h, w)
        assert np.all((out >= 0) & (out <= 1))


def test_sessions_do_not_busy_wait():
    """Both shipped models' sessions run without spinning pool threads: the tools call the detector
    and the classifier in turn, and on 2 cores one session's spinning threads took the cores from the
    other (detector + classifier per 512×512 chip: 163 ms with spinning, 104 ms without; see
    ``benchmarks/detector_latency.py``)."""
    for model in (Detector.from_package().model, Classifier.from_package().model):
        opts = model.session.get_session_options()
        assert opts.get_session_config_entry("session.intra_op.allow_spinning") == "0"
        assert opts.intra_op_num_threads == 2


def test_model_errors(tmp_path):
    with pytest.raises(InputFileNotFoundError):
        Detector(tmp_path / "missing.onnx")
    bad = tmp_path / "bad.onnx"
    bad.write_bytes(b"not an onnx file")
    with pytest.raises(ModelError):
        Detector(bad)
    with pytest.raises(ModelError, match="is a folder"):
        Detector(tmp_path)
    with pytest.raises(ModelError, match="path is empty"):
        Classifier("")


def test_detector_finds_rendered_crossings():
    """Clean crossings (fully inside, ≥ 80 % visible) of a held-out city are found.

    Measured with the shipped model: the footprints come out ~0.3–0.5 m larger per side than the
    painted area (the Poznań labels it also learned from are loose outlines), so single small
    crossings can fall below IoU 0.5; hence the bounds on the median plus a per-crossing match
    with the evaluation rule (IoU ≥ 0.3 or centres within 1.5 m, see zebra_gis.evaluate).
    """
    det = Detector.from_package(threads=2)
    cls = Classifier.from_package(threads=2)
    n_clean = n_found = 0
    ious, errs = [], []
    false_pos = 0
    for patch, chip in rendered_chips():
        dets = det.detect_chip(chip)
        probs = cls.classify(chip, dets)
        all_fp = [Polygon(c["footprint_px"]) for c in patch.info["crossings"]]
        for c in clean_crossings(patch):
            n_clean += 1
            truth = Polygon(c["footprint_px"])
            best = max(dets, key=lambda d: d.polygon.intersection(truth).area / d.polygon.union(truth).area,
                       default=None)
            if best is None:
                ious.append(0.0)
                errs.append(np.inf)
                continue
            iou = best.polygon.intersection(truth).area / best.polygon.union(truth).area
            err_m = math.dist(best.center_px, (truth.centroid.x, truth.centroid.y)) * chip.gsd
            if iou >= 0.3 or err_m <= 1.5:
                n_found += 1
            ious.append(iou)
            errs.append(err_m)
        for d, p in zip(dets, probs, strict=True):
            # every verified detection lies on some crossing of the scene (the detector alone also
            # fires on hard negatives such as striped roofs; the classifier removes those)
            if p >= cls.threshold and not any(f.distance(Point(d.center_px)) * chip.gsd < 1.5 for f in all_fp):
                false_pos += 1
            # world coordinates follow the chip transform
            wx, wy = chip.pixel_to_world(*d.center_px)
            assert d.center_world == pytest.approx((float(wx), float(wy)))
    assert n_clean >= 6
    assert n_found >= 0.75 * n_clean, (ious, errs)
    assert np.median(ious) >= 0.5, ious
    assert np.median(errs) <= 0.5, errs
    assert false_pos <= 1


def test_detector_resamples_other_gsd():
    """The same chip at 0.15 m/px gives the same crossings in world coordinates."""
    import cv2

    det = Detector.from_package()
    patch, chip = rendered_chips()[0]
    d1 = det.detect_chip(chip)
    s = 0.10 / 0.15
    small = cv2.resize(chip.image, (round(chip.width * s), round(chip.height * s)), interpolation=cv2.INTER_AREA)
    chip2 = Chip(image=small, transform=chip.transform @ Affine.scale(1 / s), crs=chip.crs, gsd=0.15,
                 center=chip.center)
    d2 = det.detect_chip(chip2)
    assert len(d1) >= 1 and len(d2) >= 1
    # confident detections of either version are found by the other (loose threshold) nearby
    for a_set, b_chip in ((d1, chip2), (d2, chip)):
        b_set = det.detect_chip(b_chip, score_threshold=0.4)
        for a in a_set:
            if a.score < 0.8:
                continue
            b = min(b_set, key=lambda d: math.dist(d.center_world, a.center_world))
            assert math.dist(a.center_world, b.center_world) < 0.5


def test_classifier_separates_crossings_from_hard_negatives():
    from zebra_gis.synth.patches import render_patch
    from zebra_gis.training.classifier import auc

    cls = Classifier.from_package()
    g = synthetic_scene()
    rng = np.random.default_rng(11)
    kinds = {"stop_line", "hatched", "bicycle_crossing", "arrow", "parking_bay", "striped_roof", "railing_shadow"}
    negs = [n for n in g.negatives if n["kind"] in kinds]
    crossings = list(g.crossings)
    pos_c = [crossings[i] for i in rng.choice(len(crossings), size=min(16, len(crossings)), replace=False)]
    neg_c = [negs[i] for i in rng.choice(len(negs), size=min(16, len(negs)), replace=False)]
    scores, labels = [], []
    for k, item in enumerate(pos_c + neg_c):
        is_pos = k < len(pos_c)
        if is_pos:
            ctr = item.center
        else:
            c = item["geometry"].centroid
            ctr = (c.x, c.y)
            # skip negatives lying on a crossing (a bicycle crossing beside a zebra)
            if any(Point(ctr).distance(Polygon(cr.footprint())) < 4.0 for cr in crossings):
                continue
        p = render_patch(g, ctr, float(rng.uniform(0, 360)), size=192, gsd=0.1, index=500 + k)
        if is_pos:
            # a crossing worn off or covered entirely is no visible crossing: score visible ones
            here = [c for c in p.info["crossings"] if c["inside_fraction"] > 0.9]
            if max((c["visible_fraction"] for c in here), default=0.0) < 0.5:
                continue
        prob = cls.classify(p.image, np.array([[96.0, 96.0]]), gsd=0.1)[0]
        scores.append(prob)
        labels.append(is_pos)
    labels = np.array(labels)
    assert labels.sum() >= 8 and (~labels).sum() >= 6
    assert auc(scores, labels) >= 0.95
    acc = np.mean((np.array(scores) >= cls.threshold) == labels)
    assert acc >= 0.9


def test_loading_the_models_writes_nothing_and_sends_nothing(tmp_path):
    """onnxruntime (1.29+) keeps a telemetry device id under ~/.cache/Microsoft and a file in the
    temporary folder, and uploads usage events; zebra_gis turns that off (ORT_DISABLE_TELEMETRY)
    unless the user set the variable. Checked in a fresh process with an empty HOME and TMPDIR."""
    import os
    import subprocess
    import sys

    code = ("from zebra_gis.detect import load_models\n"
            "import numpy as np\n"
            "det, cls = load_models(threads=1)\n"
            "det.detect_chip(np.zeros((256, 256, 3), np.uint8), gsd=0.1)\n")
    env = {k: v for k, v in os.environ.items() if k not in ("ORT_DISABLE_TELEMETRY", "XDG_CACHE_HOME")}
    (tmp_path / "home").mkdir()
    (tmp_path / "tmp").mkdir()
    env.update(HOME=str(tmp_path / "home"), TMPDIR=str(tmp_path / "tmp"))
    r = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    # without it: home/.cache/Microsoft/DeveloperTools/.onnxruntime/{deviceid,onnxruntime.db}, tmp/.ses
    assert sorted(str(p.relative_to(tmp_path)) for p in tmp_path.rglob("*") if p.is_file()) == []
