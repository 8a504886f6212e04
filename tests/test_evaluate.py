"""Evaluation metrics on hand-made polygons (exact values) and the YOLO-folder pipeline."""

from __future__ import annotations

import json

import numpy as np
import pytest
from shapely.geometry import box

from zebra_gis.evaluate import (
    angle_diff_deg,
    average_precision,
    axis_angle_deg,
    match_detections,
    pr_curve,
    write_report,
)


def test_match_iou_and_centre_rule():
    truth = [box(0, 0, 40, 20), box(100, 0, 140, 20), box(200, 0, 240, 20)]
    preds = [
        box(2, 0, 42, 20),        # IoU 38/42 with truth 0 -> match
        box(100, 0, 104, 20),     # IoU 0.1 with truth 1, centre 18 px = 1.8 m away -> no match at 0.1 m/px
        box(210, 5, 230, 15),     # IoU 0.25, centre identical -> match by centre rule
        box(500, 500, 520, 520),  # far away -> false positive
    ]
    scores = [0.9, 0.8, 0.7, 0.6]
    m = match_detections(preds, scores, truth, gsd=0.1)
    assert m["tp"].tolist() == [True, False, True, False]
    assert m["match"].tolist() == [0, -1, 2, -1]
    assert m["n_tp"] == 2 and m["n_pred"] == 4 and m["n_truth"] == 3
    assert m["precision"] == pytest.approx(0.5)
    assert m["recall"] == pytest.approx(2 / 3)
    assert m["f1"] == pytest.approx(2 * 0.5 * (2 / 3) / (0.5 + 2 / 3))
    assert m["iou"][0] == pytest.approx(38 * 20 / (42 * 20))
    assert m["center_error_m"][0] == pytest.approx(0.2)
    assert m["center_error_m"][2] == pytest.approx(0.0)
    assert m["missed"] == [1]
    # with a 2 m centre tolerance the second detection matches too (centre 1.8 m away)
    m2 = match_detections(preds, scores, truth, gsd=0.1, center_tol_m=2.0)
    assert m2["tp"].tolist() == [True, True, True, False]


def test_match_is_one_to_one_greedy_by_score():
    truth = [box(0, 0, 10, 10)]
    preds = [box(1, 0, 11, 10), box(0, 0, 10, 10)]
    m = match_detections(preds, [0.4, 0.9], truth, gsd=1.0)
    # the higher score (second) takes the truth; the first becomes a false positive
    assert m["tp"].tolist() == [False, True]
    assert m["n_tp"] == 1


def test_match_empty_cases():
    m = match_detections([], [], [box(0, 0, 1, 1)], gsd=1.0)
    assert m["recall"] == 0.0 and m["precision"] == 1.0
    m = match_detections([box(0, 0, 1, 1)], [0.5], [], gsd=1.0)
    assert m["precision"] == 0.0 and m["recall"] == 1.0
    with pytest.raises(ValueError):
        match_detections([box(0, 0, 1, 1)], [0.5, 0.1], [], gsd=1.0)


def test_average_precision_exact():
    # ranked: TP, FP, TP, FP with 3 truths -> precision 1, .5, .667, .5; recall 1/3, 1/3, 2/3, 2/3
    scores = [0.9, 0.8, 0.7, 0.6]
    tp = [True, False, True, False]
    ap = average_precision(scores, tp, 3)
    assert ap == pytest.approx(1 / 3 * 1.0 + 1 / 3 * (2 / 3))
    prec, rec, thr = pr_curve(scores, tp, 3)
    assert prec.tolist() == pytest.approx([1.0, 0.5, 2 / 3, 0.5])
    assert rec.tolist() == pytest.approx([1 / 3, 1 / 3, 2 / 3, 2 / 3])
    assert thr.tolist() == scores
    assert average_precision([0.5, 0.4], [True, True], 2) == pytest.approx(1.0)
    assert average_precision([], [], 0) == 1.0
    assert average_precision([0.3], [False], 0) == 0.0
    assert average_precision([], [], 4) == 0.0
    # order of the inputs does not matter
    assert average_precision(scores[::-1], tp[::-1], 3) == pytest.approx(ap)


def test_axis_angles():
    # a rectangle long along image-x: angle 90 (clockwise from image-up)
    a, long_, short = axis_angle_deg(box(0, 0, 40, 10))
    assert a == pytest.approx(90.0) and long_ == pytest.approx(40) and short == pytest.approx(10)
    a, *_ = axis_angle_deg(box(0, 0, 10, 40))
    assert a == pytest.approx(0.0) or a == pytest.approx(180.0)
    # rotated 30° clockwise from up: direction (sin30, -cos30)
    v = np.array([np.sin(np.radians(30)), -np.cos(np.radians(30))])
    n = np.array([v[1], -v[0]])
    pts = np.array([[0, 0], 50 * v, 50 * v + 10 * n, 10 * n]) + 100
    assert axis_angle_deg(pts)[0] == pytest.approx(30.0, abs=1e-6)
    assert angle_diff_deg(179.0, 1.0) == pytest.approx(2.0)
    assert angle_diff_deg(10.0, 100.0) == pytest.approx(90.0)


def test_write_report(tmp_path):
    res = {"summary": {"precision": 0.5, "recall": 0.25, "ap50": 0.2, "images": 1},
           "per_image": [{"image": "a.jpg", "tp": 1, "fp": 1}],
           "pr": {"precision": [1.0, 0.5], "recall": [0.25, 0.25], "threshold": [0.9, 0.8]}}
    paths = write_report(res, tmp_path / "rep")
    data = json.loads(open(paths["json"]).read())
    assert data["summary"]["precision"] == 0.5
    assert open(paths["csv"]).read().splitlines()[0] == "image,tp,fp"
    png = open(paths["png"], "rb").read()
    assert png[:8] == b"\x89PNG\r\n\x1a\n" and len(png) > 2000


def test_evaluate_cli_on_synthetic_patches(tmp_path):
    """`zebra-gis evaluate --images/--labels` on freshly rendered patches of a real OSM street
    network: the shipped models find the crossings, and don't-care labels (little paint in the
    image) are excluded from the score but counted."""
    from click.testing import CliRunner
    from test_models import BBOX, HELSINKI

    from zebra_gis.cli import main
    from zebra_gis.training.synthdata import render_patch_set

    d = tmp_path / "patches"
    render_patch_set(HELSINKI, d, n=12, bbox=BBOX, gsd=0.1, size=384, seed=5, crossing_share=0.9,
                     negative_share=0.1)
    meta = json.loads((d / "orientation.json").read_text())["images"]
    labelled = [c for im in meta.values() for c in im["crossings"] if c["labelled"] and c["class"] == 2]
    low = [c for c in labelled if c["visible_fraction"] * c["inside_fraction"] < 0.2]
    assert len(labelled) >= 10
    out = tmp_path / "rep"
    res = CliRunner().invoke(main, ["evaluate", "--images", str(d / "images"), "--labels", str(d / "labels"),
                                    "--gsd", "0.1", "--out", str(out)])
    assert res.exit_code == 0, res.output
    s = json.loads((out / "metrics.json").read_text())["summary"]
    assert s["images"] == 12 and s["min_visible"] == 0.2
    assert s["dont_care_truth"] >= len(low) - 1          # labels may merge, never more missing
    assert s["precision"] >= 0.8 and s["recall"] >= 0.8, s
    assert s["centroid_error_m"]["median"] < 0.6
    # every label scored: more truths, recall cannot rise
    out0 = tmp_path / "rep0"
    res = CliRunner().invoke(main, ["evaluate", "--images", str(d / "images"), "--labels", str(d / "labels"),
                                    "--gsd", "0.1", "--out", str(out0), "--min-visible", "0"])
    assert res.exit_code == 0, res.output
    s0 = json.loads((out0 / "metrics.json").read_text())["summary"]
    assert s0["dont_care_truth"] == 0 and s0["n_truth"] == s["n_truth"] + s["dont_care_truth"]
    assert s0["recall"] <= s["recall"] + 1e-9
