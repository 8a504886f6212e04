"""Evaluation metrics on hand-made polygons (exact values) and the YOLO-folder pipeline."""

from __future__ import annotations

import csv
import json
from pathlib import Path

import numpy as np
import pytest
from shapely.geometry import Point, Polygon, box

from zebra_gis.evaluate import (
    angle_diff_deg,
    average_precision,
    axis_angle_deg,
    bootstrap_intervals,
    check_same_images,
    granularity_matches,
    imagery_fingerprint,
    match_detections,
    match_with_dont_care,
    paired_bootstrap,
    pr_curve,
    write_report,
)

ROOT = Path(__file__).resolve().parent.parent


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


def test_dont_care_drops_pairs_and_keeps_every_other_match():
    truth = [box(0, 0, 40, 20), box(100, 0, 140, 20), box(200, 0, 240, 20)]
    care = [True, False, True]                       # truth 1 is don't care (e.g. < 20 % visible)
    preds = [box(1, 0, 41, 20), box(101, 0, 141, 20), box(500, 0, 540, 20), box(300, 0, 340, 20)]
    scores = [0.9, 0.8, 0.7, 0.6]
    # detection 3 sits on a reviewed unlabelled crossing; detection 2 is a plain false positive
    m, on_dc, extra = match_with_dont_care(preds, scores, truth, care, gsd=0.1,
                                           also_drop=[False, True, False, True])
    assert on_dc.tolist() == [False, True, False, False]      # matched to the don't-care truth
    assert extra.tolist() == [False, False, False, True]      # also_drop only where unmatched
    assert m["n_pred"] == 2 and m["n_truth"] == 2 and m["n_tp"] == 1
    assert m["tp"].tolist() == [True, False] and m["missed"] == [1]   # truth 2 is still a miss
    # without don't care the same call is plain matching
    m0, d0, e0 = match_with_dont_care(preds, scores, truth, [True] * 3, gsd=0.1)
    ref = match_detections(preds, scores, truth, gsd=0.1)
    assert not d0.any() and not e0.any() and m0["tp"].tolist() == ref["tp"].tolist() == [True, True, False, False]


def test_a_piece_of_a_dont_care_crossing_is_ignored_not_a_false_positive():
    """An unmatched detection with at least half its area inside a don't-care truth (a worn crossing
    found only in part, too far from its centre to match it) is ignored, as COCO's crowd regions
    are; one with less inside, or inside a scored truth, stays a false positive."""
    truth = [box(0, 0, 60, 40), box(200, 0, 260, 40)]      # 6 m x 4 m at 0.1 m/px
    care = [False, True]
    piece = box(0, 0, 16, 40)          # wholly inside the don't-care crossing: IoU 0.27, centre 2.2 m off
    half_out = box(-20, 0, 12, 40)     # 12 of its 32 px inside (0.375): a false positive
    on_scored = box(200, 0, 216, 40)   # a piece of the scored crossing, beside its match
    preds = [box(201, 0, 261, 40), piece, half_out, on_scored]
    m, on_dc, extra = match_with_dont_care(preds, [0.9, 0.8, 0.7, 0.6], truth, care, gsd=0.1)
    assert on_dc.tolist() == [False, True, False, False] and not extra.any()
    assert m["n_pred"] == 3 and m["n_tp"] == 1 and m["tp"].tolist() == [True, False, False]
    # the cover is a parameter: at 0.3 the detection 37.5 % inside is ignored too
    _, on_dc3, _ = match_with_dont_care(preds, [0.9, 0.8, 0.7, 0.6], truth, care, gsd=0.1, dont_care_cover=0.3)
    assert on_dc3.tolist() == [False, True, True, False]
    # every truth scored: both pieces are false positives
    m1, d1, _ = match_with_dont_care(preds, [0.9, 0.8, 0.7, 0.6], truth, [True, True], gsd=0.1)
    assert not d1.any() and m1["n_tp"] == 1 and m1["n_pred"] == 4


def test_recall_by_distinct_crossing_resamples_the_crossings():
    """One crossing missed in all 4 patches that show it, 9 others found once each: label recall
    9/13; resampling crossings (each with all its labels) widens the interval well beyond what 13
    independent labels would give, and all-found crossings give [1, 1]."""
    from zebra_gis.evaluate import _distinct_crossings

    seen = {0: [False] * 4, **{k: [True] for k in range(1, 10)}}
    dc = _distinct_crossings(seen)
    assert (dc["n"], dc["labels"], dc["found_in_every_patch"], dc["missed_in_every_patch"]) == (10, 13, 9, 1)
    assert dc["recall_any_patch"] == pytest.approx(0.9)
    lo, hi = dc["recall_interval"]
    assert lo < 9 / 13 < hi == 1.0 and lo < 0.45       # resamples drawing the missed crossing several times
    assert _distinct_crossings(seen)["recall_interval"] == [lo, hi]              # seeded
    assert _distinct_crossings({1: [True, True], 2: [True]})["recall_interval"] == [1.0, 1.0]


def test_granularity_counts_split_parts_and_merged_truths():
    """Metric coordinates (gsd 1 m): the one-to-one match leaves split parts and merged truths,
    which granularity_matches finds, and leaves real errors alone."""
    kw = {"gsd": 1.0}

    def gm(preds, truths, scores=None):
        scores = scores or [0.9 - 0.1 * k for k in range(len(preds))]
        m = match_detections(preds, scores, truths, **kw)
        return m, granularity_matches(preds, truths, m)

    # one label over a zebra interrupted by an island, two detections (halves): one matches (IoU 0.5)
    m, g = gm([box(0, 0, 5, 3), box(5, 0, 10, 3)], [box(0, 0, 10, 3)])
    assert m["n_tp"] == 1 and (g["split_parts"], g["tp_pred"], g["found_truth"]) == (1, 2, 1)
    # two labels 4 m apart, one detection over both: IoU 9/44 = 0.20, centres 3.5 m away -> no match
    m, g = gm([box(-0.5, -0.5, 10.5, 3.5)], [box(0, 0, 3, 3), box(7, 0, 10, 3)])
    assert m["n_tp"] == 0
    assert (g["merged_truths"], g["merge_detections"], g["tp_pred"], g["found_truth"]) == (2, 1, 1, 2)
    # a matched detection that also holds a small neighbouring label
    m, g = gm([box(0, 0, 10, 3)], [box(0, 0, 8, 3), box(8.5, 0.5, 9.8, 2.5)])
    assert m["n_tp"] == 1 and (g["merged_truths"], g["merge_detections"], g["found_truth"]) == (1, 0, 2)
    # real errors stay errors: a far false positive, a detection half outside the matched truth,
    # and a loose box over one truth only (IoU 0.02, centre 6.7 m off)
    m, g = gm([box(0, 0, 10, 3), box(50, 50, 55, 53), box(8, 0, 14, 3)], [box(0, 0, 10, 3)])
    assert (m["n_tp"], g["split_parts"], g["merged_truths"], g["tp_pred"]) == (1, 0, 0, 1)
    m, g = gm([box(-2, -10, 18, 10)], [box(0, 0, 3, 3)])
    assert m["n_tp"] == 0 and (g["merged_truths"], g["merge_detections"], g["found_truth"]) == (0, 0, 0)
    # an overlapping duplicate of the matched detection is no split part
    m, g = gm([box(0, 0, 10, 3), box(0.5, 0, 9.5, 3)], [box(0, 0, 10, 3)])
    assert (m["n_tp"], g["split_parts"], g["tp_pred"]) == (1, 0, 1)
    m, g = gm([], [box(0, 0, 3, 3)])
    assert (g["tp_pred"], g["found_truth"]) == (0, 0)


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


def _rows(hits: np.ndarray, fp: np.ndarray | None = None) -> list[dict]:
    """Per-image rows from an (images, crossings) boolean array of found crossings."""
    fp = np.zeros(len(hits), int) if fp is None else fp
    return [{"image": f"t{i}.jpg", "tp": int(h.sum()), "fp": int(f), "fn": int((~h).sum())}
            for i, (h, f) in enumerate(zip(hits, fp, strict=True))]


def test_bootstrap_intervals_cover_the_true_rates():
    """Images of 3 independent crossings each, found with probability 0.9 and 0.5 false positives
    per image: the 95 % intervals of recall and precision hold the true rates in about 95 % of 300
    simulated evaluations, their width is the binomial one (n = 300 crossings), and the same rows and
    seed give the same interval."""
    rng = np.random.default_rng(7)
    covered_r = covered_p = 0
    widths = []
    for _ in range(300):
        hits = rng.random((100, 3)) < 0.9
        fp = rng.poisson(0.5, 100)
        ci = bootstrap_intervals(_rows(hits, fp), resamples=400, seed=1)
        covered_r += ci["recall"][0] <= 0.9 <= ci["recall"][1]
        p_true = 270 / (270 + 50)      # expected TP / expected detections
        covered_p += ci["precision"][0] <= p_true <= ci["precision"][1]
        widths.append(ci["recall"][1] - ci["recall"][0])
    assert 0.90 <= covered_r / 300 <= 0.99, covered_r
    assert 0.88 <= covered_p / 300 <= 0.99, covered_p
    binomial = 2 * 1.96 * np.sqrt(0.9 * 0.1 / 300)          # 0.068
    assert abs(np.median(widths) / binomial - 1) < 0.15, (np.median(widths), binomial)
    rows = _rows(hits, fp)
    assert bootstrap_intervals(rows, seed=3) == bootstrap_intervals(rows, seed=3)
    assert bootstrap_intervals([]) is None


def test_bootstrap_intervals_widen_when_the_misses_share_images():
    """The same 300 crossings and 30 misses: spread over 30 images, or 10 images missed whole. The
    image is the resampling unit, so the clustered misses give a wider recall interval."""
    spread = np.ones((100, 3), bool)
    spread[:30, 0] = False
    whole = np.ones((100, 3), bool)
    whole[:10] = False
    a = bootstrap_intervals(_rows(spread), seed=0)
    b = bootstrap_intervals(_rows(whole), seed=0)
    wa, wb = a["recall"][1] - a["recall"][0], b["recall"][1] - b["recall"][0]
    assert a["recall"][0] < 0.9 < a["recall"][1] and b["recall"][0] < 0.9 < b["recall"][1]
    assert wb > 1.5 * wa, (wa, wb)
    assert a["precision"] == [1.0, 1.0]


def test_paired_bootstrap_tells_a_real_gain_from_noise():
    """Detector B finds what A finds plus some: 2 more crossings of 300 are within the noise, 25 more
    are not; and as the two share their misses, the interval of the small difference is far narrower
    than the recall's own. Images are paired by name (order does not matter); different image sets are refused."""
    from zebra_gis.errors import OptionError

    rng = np.random.default_rng(3)
    a = rng.random((100, 3)) < 0.85
    missed = np.argwhere(~a)
    b2, b25 = a.copy(), a.copy()
    b2[tuple(missed[:2].T)] = True
    b25[tuple(missed[:25].T)] = True
    ra = _rows(a)
    small = paired_bootstrap(ra, _rows(b2)[::-1], seed=0)
    big = paired_bootstrap(ra, _rows(b25), seed=0)
    assert small["recall"]["difference"] == pytest.approx(2 / 300)
    assert small["recall"]["interval"][0] <= 0 < small["recall"]["interval"][1]
    assert big["recall"]["difference"] == pytest.approx(25 / 300)
    assert big["recall"]["interval"][0] > 0.04 and big["recall"]["share_b_better"] == 1.0
    assert big["counts"]["b"]["tp"] - big["counts"]["a"]["tp"] == 25
    own = bootstrap_intervals(ra, seed=0)["recall"]
    d = small["recall"]["interval"]
    assert d[1] - d[0] < 0.3 * (own[1] - own[0]), (d, own)
    assert big["precision"]["difference"] == 0.0
    with pytest.raises(OptionError, match="different images"):
        paired_bootstrap(ra, ra[:-1])
    with pytest.raises(OptionError, match="appears twice"):
        paired_bootstrap(ra + ra[:1], ra)
    with pytest.raises(OptionError, match="tp, fp and fn"):
        bootstrap_intervals([{"image": "x", "tp": 1}])
    with pytest.raises(OptionError, match="level"):
        bootstrap_intervals(ra, level=95)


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


def test_error_rows_list_false_positives_and_misses_with_distances():
    from zebra_gis.evaluate import error_rows

    sq = lambda cx, cy, h=10: [(cx - h, cy - h), (cx + h, cy - h), (cx + h, cy + h), (cx - h, cy + h)]  # noqa: E731
    preds = [sq(100, 100), sq(300, 100), sq(100, 140)]   # a hit, an isolated FP, a second part 40 px away
    truths = [sq(100, 100, 12), sq(500, 500)]             # the hit, and a miss 400 px from the FP
    m = match_detections(preds, [0.9, 0.8, 0.7], truths, gsd=0.1)
    rows = error_rows("a.jpg", preds, [0.9, 0.8, 0.7], [0.95, 0.6, None], truths, m, scale_m=0.1,
                      truth_info=[{"visible_fraction": 0.9}, {"visible_fraction": 0.3}])
    fp = {(r["x"], r["y"]): r for r in rows if r["kind"] == "false_positive"}
    assert set(fp) == {(300.0, 100.0), (100.0, 140.0)}
    assert fp[(300.0, 100.0)]["nearest_m"] == pytest.approx(20.0)      # 200 px to the hit truth at 0.1 m
    assert fp[(100.0, 140.0)]["nearest_m"] == pytest.approx(4.0)
    assert fp[(300.0, 100.0)]["classifier_score"] == 0.6 and fp[(100.0, 140.0)]["classifier_score"] is None
    (miss,) = [r for r in rows if r["kind"] == "missed"]
    assert (miss["x"], miss["y"], miss["visible_fraction"]) == (500.0, 500.0, 0.3)
    assert miss["nearest_m"] == pytest.approx(np.hypot(200, 400) * 0.1, abs=1e-3)
    assert error_rows("b", [], [], [], [], match_detections([], [], [], gsd=0.1), scale_m=1.0) == []


def test_scene_false_positives_name_the_synthetic_negative_they_lie_on(tmp_path):
    import geopandas as gpd
    from shapely.geometry import box as sbox

    from zebra_gis.evaluate import _label_false_positives

    neg = gpd.GeoDataFrame({"kind": ["railway", "striped_roof"]},
                           geometry=[sbox(0, 0, 100, 2), sbox(200, 200, 210, 210)], crs="EPSG:32634")
    gpkg = tmp_path / "labels.gpkg"
    neg.to_file(gpkg, layer="negatives", driver="GPKG")
    errs = [{"kind": "false_positive", "x": 50.0, "y": 2.5}, {"kind": "false_positive", "x": 205.0, "y": 205.0},
            {"kind": "false_positive", "x": 150.0, "y": 150.0}, {"kind": "missed", "x": 50.0, "y": 1.0}]
    _label_false_positives(errs, gpkg, neg.crs)
    assert [e.get("negative_kind") for e in errs] == ["railway", "striped_roof", None, None]
    # the same negatives stored in another CRS are reprojected; a truth without the layer adds nothing
    neg.to_crs(4326).to_file(tmp_path / "geo.gpkg", layer="negatives", driver="GPKG")
    errs2 = [{"kind": "false_positive", "x": 50.0, "y": 2.5}]
    _label_false_positives(errs2, tmp_path / "geo.gpkg", neg.crs)
    assert errs2[0]["negative_kind"] == "railway"
    neg.to_file(tmp_path / "other.gpkg", layer="crossings", driver="GPKG")
    errs3 = [{"kind": "false_positive", "x": 50.0, "y": 2.5}]
    _label_false_positives(errs3, tmp_path / "other.gpkg", neg.crs)
    assert "negative_kind" not in errs3[0]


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
    # a write that fails (here: a folder where the CSV goes) is a one-line OutputError, no temp file left
    from zebra_gis.errors import OutputError

    bad = tmp_path / "bad"
    (bad / "per_image.csv").mkdir(parents=True)
    with pytest.raises(OutputError, match="per_image.csv"):
        write_report(res, bad)
    assert sorted(p.name for p in bad.iterdir()) == ["per_image.csv"]  # nothing written beside it
    # Ctrl-C while the report is written (here: during the PR curve, the last file): the earlier
    # report stays whole, no mix of two evaluations, no temporary file
    import matplotlib.figure

    before = {p.name: p.read_bytes() for p in (tmp_path / "rep").iterdir()}
    res2 = {**res, "summary": {**res["summary"], "precision": 0.75}}

    def interrupted(*_a, **_k):
        raise KeyboardInterrupt

    monkey = pytest.MonkeyPatch()
    monkey.setattr(matplotlib.figure.Figure, "savefig", interrupted)
    try:
        with pytest.raises(KeyboardInterrupt):
            write_report(res2, tmp_path / "rep")
    finally:
        monkey.undo()
    assert {p.name: p.read_bytes() for p in (tmp_path / "rep").iterdir()} == before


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
    # the same crossing is scored in several overlapping patches: recall by distinct crossing
    dc = s["distinct_crossings"]
    care_ids = {c["crossing_id"] for c in labelled if c["visible_fraction"] * c["inside_fraction"] >= 0.2}
    assert dc["labels"] == s["n_truth"] and dc["n"] == len(care_ids) <= s["n_truth"]
    assert dc["labels"] > dc["n"]                                            # the patches overlap
    assert dc["found_in_every_patch"] <= dc["found_in_some_patch"] == dc["n"] - dc["missed_in_every_patch"]
    assert dc["n"] - dc["found_in_every_patch"] <= s["n_truth"] - s["n_tp"]   # each such crossing missed once at least
    assert f"{dc['labels']} labels of {dc['n']} distinct synthetic crossings" in res.output
    assert dc["recall_interval"][0] <= s["recall"] <= dc["recall_interval"][1] <= 1.0
    g = s["granularity_tolerant"]
    rows = (out / "per_image.csv").read_text().splitlines()
    assert "split_parts" in rows[0] and len(rows) == 13
    assert g["precision"] >= s["precision"] - 1e-9 and g["recall"] >= s["recall"] - 1e-9
    extra_tp = g["split_parts"] + g["merge_detections"]
    assert g["precision"] == pytest.approx((s["n_tp"] + extra_tp) / s["n_pred"])
    assert g["recall"] == pytest.approx((s["n_tp"] + g["merged_truths"]) / s["n_truth"])
    # every false positive and every scored miss is listed, inside its image, misses with their paint
    with open(out / "errors.csv", newline="") as f:
        errs = list(csv.DictReader(f))
    fps = [e for e in errs if e["kind"] == "false_positive"]
    misses = [e for e in errs if e["kind"] == "missed"]
    assert len(fps) == s["n_pred"] - s["n_tp"] and len(misses) == s["n_truth"] - s["n_tp"]
    assert all(0 <= float(e["x"]) <= 384 and 0 <= float(e["y"]) <= 384 for e in errs)
    assert all(float(e["visible_fraction"]) >= 0.2 for e in misses if e["visible_fraction"])
    assert all(int(e["crossing_id"]) in care_ids for e in misses)              # each miss names its crossing
    assert all(0 < float(e["score"]) <= 1 and 0 <= float(e["classifier_score"]) <= 1 for e in fps)
    assert f"{len(fps)} false positives and {len(misses)} misses" in res.output
    # every label scored: more truths, recall cannot rise
    out0 = tmp_path / "rep0"
    res = CliRunner().invoke(main, ["evaluate", "--images", str(d / "images"), "--labels", str(d / "labels"),
                                    "--gsd", "0.1", "--out", str(out0), "--min-visible", "0"])
    assert res.exit_code == 0, res.output
    s0 = json.loads((out0 / "metrics.json").read_text())["summary"]
    assert s0["dont_care_truth"] == 0 and s0["n_truth"] == s["n_truth"] + s["dont_care_truth"]
    assert s0["recall"] <= s["recall"] + 1e-9
    # the summary's bootstrap interval holds its own point estimate; the paired comparison of the two
    # runs (same images) reads their per_image.csv and gives their counts and the recall they differ by
    ci = s["confidence"]
    assert ci["images"] == 12 and ci["level"] == 0.95
    for k in ("precision", "recall", "f1"):
        assert ci[k][0] - 1e-9 <= s[k] <= ci[k][1] + 1e-9
    assert "95% intervals (images resampled" in res.output
    res = CliRunner().invoke(main, ["compare-evaluations", str(out), str(out0 / "per_image.csv"), "--json"])
    assert res.exit_code == 0, res.output
    cmp_ = json.loads(res.output)
    assert cmp_["images"] == 12
    assert cmp_["counts"]["a"] == {"tp": s["n_tp"], "fp": s["n_pred"] - s["n_tp"], "fn": s["n_truth"] - s["n_tp"]}
    assert cmp_["counts"]["b"]["fn"] == s0["n_truth"] - s0["n_tp"]
    assert cmp_["recall"]["difference"] == pytest.approx(s0["recall"] - s["recall"])
    assert cmp_["recall"]["interval"][0] <= cmp_["recall"]["difference"] <= cmp_["recall"]["interval"][1] + 1e-12
    res = CliRunner().invoke(main, ["compare-evaluations", str(out), str(out0), "--resamples", "500"])
    assert res.exit_code == 0, res.output
    lines = res.output.splitlines()
    assert lines[0].startswith(f"12 images; A: {s['n_tp']} TP / ") and len(lines) == 4
    rec_line = next(ln for ln in lines if ln.strip().startswith("recall"))
    assert f"B−A {s0['recall'] - s['recall']:+.4f}" in rec_line
    assert rec_line.endswith(("B higher", "B lower", "no clear difference"))
    res = CliRunner().invoke(main, ["compare-evaluations", str(out), str(tmp_path / "nowhere")])
    assert res.exit_code == 1 and "no such file" in res.output and "Traceback" not in res.output


def test_evaluate_cli_on_a_synthetic_scene(tmp_path):
    """`zebra-gis evaluate --ortho/--truth` on a 205 m x 160 m window of the shipped sample ortho
    (a real OSM street network rendered to a COG) and its truth GeoPackage: counts, positions in
    metres, walking directions in degrees; a geographic-CRS copy gets a one-line CRS error."""
    import pyogrio
    import rasterio
    from click.testing import CliRunner
    from rasterio.windows import Window
    from shapely.geometry import box as sbox

    from zebra_gis.cli import main

    sample = ROOT / "sample_data"
    src = sample / "paris_sample_ortho.tif"
    clip = tmp_path / "clip.tif"
    with rasterio.open(src) as ds:
        win = Window(5000, 3800, 2048, 1600)
        prof = ds.profile | {"width": win.width, "height": win.height, "transform": ds.window_transform(win),
                             "driver": "GTiff"}
        prof.pop("blockxsize", None), prof.pop("blockysize", None), prof.pop("tiled", None)
        data = ds.read(window=win)
        bounds = rasterio.windows.bounds(win, ds.transform)
    with rasterio.open(clip, "w", **prof) as out:
        out.write(data)
    truth = pyogrio.read_dataframe(sample / "paris_sample_labels.gpkg", layer="crossings")
    inner = sbox(*bounds).buffer(-4)
    inside = truth[truth.geometry.within(inner) & (truth["visible_fraction"] >= 0.2)]
    assert len(inside) >= 8
    rep = tmp_path / "rep"
    res = CliRunner().invoke(main, ["evaluate", "--ortho", str(clip), "--truth", str(sample / "paris_sample_labels.gpkg"),
                                    "--out", str(rep)])
    assert res.exit_code == 0, res.output
    s = json.loads((rep / "metrics.json").read_text())["summary"]
    # truths cut by the window edge may be missed; every truth well inside must be counted
    assert s["n_truth"] >= len(inside)
    assert s["precision"] >= 0.9 and s["recall"] >= 0.85, s
    assert s["centroid_error_m"]["median"] < 0.2
    assert s["orientation_error_deg"]["n"] >= 0.8 * s["n_tp"] and s["orientation_error_deg"]["median"] < 0.5
    # don't-care truths (under 20 % of the paint visible) are those of this window, not of the file
    from zebra_gis.verification_report import inside_fraction

    shown = truth["visible_fraction"].to_numpy() * inside_fraction(truth, sbox(*bounds))
    in_window = truth.geometry.intersects(sbox(*bounds)).to_numpy()
    assert s["dont_care_truth"] == int((in_window & (shown < 0.2)).sum()) < len(truth) // 4
    assert s["granularity_tolerant"]["precision"] >= s["precision"] - 1e-9
    # the footprint rectangle's long axis against the truth footprint's (both in metres)
    assert s["box_axis_error_deg"]["n"] == s["n_tp"] and s["box_axis_error_deg"]["median"] < 3.0
    assert "P=" in res.output and (rep / "pr_curve.png").stat().st_size > 2000
    # the report names what it scored, and compare-evaluations refuses another scene's report: its
    # tiles have the same names (r0c0, ...) and were paired as one scene's (a Helsinki and a Monaco
    # render compared as "4 images; A: 11 TP, B: 22 TP", no error). By the ortho's content (its
    # SHA-256 in metrics.json), or, for a report without it (an earlier release), by its path.
    assert s["ortho"] == str(clip.resolve()) and s["truth"] == str((sample / "paris_sample_labels.gpkg").resolve())
    import hashlib
    import shutil

    fpr = s["imagery_fingerprint"]
    assert fpr["kind"] == "ortho" and fpr["sha256"] == hashlib.sha256(clip.read_bytes()).hexdigest()
    assert fpr["files"] == {"clip.tif": {"bytes": clip.stat().st_size, "sha256": fpr["sha256"]}}
    other = tmp_path / "rep_other_scene"
    shutil.copytree(rep, other)
    meta = json.loads((other / "metrics.json").read_text())
    meta["summary"]["imagery_fingerprint"]["files"] = {"monaco.tif": {"bytes": 123, "sha256": "ab" * 32}}
    meta["summary"]["imagery_fingerprint"]["sha256"] = "ab" * 32
    (other / "metrics.json").write_text(json.dumps(meta))
    cmp_ = CliRunner().invoke(main, ["compare-evaluations", str(rep), str(other), "--resamples", "100"])
    assert cmp_.exit_code == 1 and "scored different imagery" in cmp_.output and "clip.tif" in cmp_.output
    assert "monaco.tif" in cmp_.output and "contents differ" in cmp_.output and "Traceback" not in cmp_.output
    del meta["summary"]["imagery_fingerprint"]
    meta["summary"]["ortho"] = str(tmp_path / "monaco.tif")
    (other / "metrics.json").write_text(json.dumps(meta))
    cmp_ = CliRunner().invoke(main, ["compare-evaluations", str(rep), str(other), "--resamples", "100"])
    assert cmp_.exit_code == 1 and "scored different imagery" in cmp_.output and "clip.tif" in cmp_.output
    assert "monaco.tif" in cmp_.output and "compared by path" in cmp_.output and "Traceback" not in cmp_.output
    same = CliRunner().invoke(main, ["compare-evaluations", str(rep), str(rep), "--resamples", "100"])
    assert same.exit_code == 0 and "B−A +0.0000" in same.output
    bare = tmp_path / "bare"
    bare.mkdir()
    shutil.copy(other / "per_image.csv", bare / "per_image.csv")  # no metrics.json beside it: not checked
    assert CliRunner().invoke(main, ["compare-evaluations", str(rep), str(bare), "--resamples", "100"]).exit_code == 0
    # the errors as points in the ortho's CRS: each miss on the centroid of a truth of the window
    errs = pyogrio.read_dataframe(rep / "errors.gpkg", layer="errors")
    with rasterio.open(clip) as ds:
        assert errs.crs == ds.crs
    assert len(errs) == (s["n_pred"] - s["n_tp"]) + (s["n_truth"] - s["n_tp"])
    assert set(errs["kind"]) <= {"false_positive", "missed"}
    cen = truth.to_crs(errs.crs).geometry.centroid
    for row in errs[errs["kind"] == "missed"].itertuples():
        assert cen.distance(row.geometry).min() < 0.01 and sbox(*bounds).contains(row.geometry)
        assert row.visible_fraction >= 0.2 and row.crossing_id >= 0
    # the same pixels in a geographic CRS: refused with the fix, nothing written
    geo = tmp_path / "geo.tif"
    with rasterio.open(geo, "w", **(prof | {"crs": "EPSG:4326", "transform": rasterio.transform.from_bounds(
            2.36, 48.86, 2.363, 48.862, win.width, win.height)})) as out:
        out.write(data)
    res = CliRunner().invoke(main, ["evaluate", "--ortho", str(geo), "--truth", str(sample / "paris_sample_labels.gpkg"),
                                    "--out", str(tmp_path / "rep_geo")])
    assert res.exit_code != 0 and "projected" in res.output and "Traceback" not in res.output
    assert not (tmp_path / "rep_geo" / "metrics.json").exists()
    # feet, a truth file without the layer: one-line errors naming the fix
    feet = tmp_path / "feet.tif"
    with rasterio.open(feet, "w", **(prof | {"crs": "EPSG:2263"})) as out:
        out.write(data)
    other = tmp_path / "other.gpkg"
    truth.to_file(other, layer="roads", driver="GPKG")
    for ortho, gpkg, msg in ((feet, sample / "paris_sample_labels.gpkg", "not metres"),
                             (clip, other, "crossings layer")):
        res = CliRunner().invoke(main, ["evaluate", "--ortho", str(ortho), "--truth", str(gpkg),
                                        "--out", str(tmp_path / "rep_bad")])
        assert res.exit_code == 1 and msg in res.output and "Traceback" not in res.output, res.output
    assert not (tmp_path / "rep_bad").exists()


def test_a_detected_crossing_the_patch_does_not_label_is_no_false_positive(tmp_path):
    """A crossing that a synthetic patch shows too little of to label (mostly outside the patch;
    orientation.json records it, ``labelled`` false) is don't care: detecting it is no false
    positive. Made so here from a labelled crossing the shipped models find: its label removed and
    its record marked unlabelled, the score loses one truth and one true positive and gains no false
    positive; ``--min-visible 0`` (only the labels scored) counts the detection as one."""
    from test_models import BBOX, HELSINKI

    from zebra_gis.evaluate import evaluate_yolo_folder
    from zebra_gis.training.synthdata import render_patch_set

    d = tmp_path / "patches"
    render_patch_set(HELSINKI, d, n=4, bbox=BBOX, gsd=0.1, size=384, seed=5, crossing_share=1.0, negative_share=0.0)
    before = evaluate_yolo_folder(d / "images", d / "labels", gsd=0.1)
    s0 = before["summary"]
    assert s0["unlabelled_crossings"] == sum(1 for im in json.loads((d / "orientation.json").read_text())["images"].values()
                                             for c in im["crossings"] if not c["labelled"])
    # a found crossing, whole inside its patch: its label line is the one overlapping its footprint
    missed = {(e["image"], round(e["x"]), round(e["y"])) for e in before["errors"] if e["kind"] == "missed"}
    meta = json.loads((d / "orientation.json").read_text())
    name, rec = next((k, c) for k, im in sorted(meta["images"].items()) for c in im["crossings"]
                     if c["labelled"] and c["inside_fraction"] >= 0.999 and c["visible_fraction"] > 0.8
                     and not any(m[0] == f"{k}.jpg" and Polygon(c["footprint_px"]).distance(Point(m[1], m[2])) < 20
                                 for m in missed))
    lab = d / "labels" / f"{name}.txt"
    lines = lab.read_text().splitlines()
    fp_poly = Polygon(rec["footprint_px"])

    def overlap(line: str) -> float:
        v = np.array(line.split()[1:], float).reshape(-1, 2) * 384
        return Polygon(v).intersection(fp_poly).area

    k = max(range(len(lines)), key=lambda i: overlap(lines[i]))
    assert overlap(lines[k]) > 0.8 * fp_poly.area
    lab.write_text("\n".join(lines[:k] + lines[k + 1:]) + ("\n" if len(lines) > 1 else ""))
    rec["labelled"] = False
    (d / "orientation.json").write_text(json.dumps(meta))
    s1 = evaluate_yolo_folder(d / "images", d / "labels", gsd=0.1)["summary"]
    assert s1["unlabelled_crossings"] == s0["unlabelled_crossings"] + 1
    assert (s1["n_truth"], s1["n_tp"]) == (s0["n_truth"] - 1, s0["n_tp"] - 1)
    assert s1["n_pred"] - s1["n_tp"] == s0["n_pred"] - s0["n_tp"]            # no new false positive
    assert s1["detections_on_dont_care_truth"] == s0["detections_on_dont_care_truth"] + 1
    s2 = evaluate_yolo_folder(d / "images", d / "labels", gsd=0.1, min_visible=0)["summary"]
    assert s2["n_pred"] - s2["n_tp"] >= s1["n_pred"] - s1["n_tp"] + 1


def _clip_sample(tmp_path, win):
    import rasterio

    src = ROOT / "sample_data" / "paris_sample_ortho.tif"
    clip = tmp_path / "clip.tif"
    with rasterio.open(src) as ds:
        prof = ds.profile | {"width": win.width, "height": win.height, "transform": ds.window_transform(win),
                             "driver": "GTiff"}
        for k in ("blockxsize", "blockysize", "tiled"):
            prof.pop(k, None)
        data = ds.read(window=win)
        bounds = rasterio.windows.bounds(win, ds.transform)
    with rasterio.open(clip, "w", **prof) as out:
        out.write(data)
    return clip, bounds


def test_scene_crossings_on_a_tile_line_or_cut_by_the_ortho_edge_are_found_once(tmp_path):
    """A scene is scored as one: a crossing whose detection and truth centres lie in different
    evaluation tiles (a tile line between them, found by both tiles) is one true positive, not a
    false positive and a miss; a crossing cut by the ortho's edge, its centre outside, is scored by
    its part inside (a true positive, no false positive)."""
    import pyogrio
    from rasterio.windows import Window
    from shapely.geometry import box as sbox

    from zebra_gis.evaluate import evaluate_scene
    from zebra_gis.verification_report import inside_fraction

    # the sample ortho from column 5000, row 3800: crossing 82's truth centre is at column 1346.8,
    # the shipped detector's at 1344-1345 (a vertical tile line at 1345 px = 134.5 m between them);
    # the right edge at column 1724 leaves 27 % of crossing 80 (centred at 1733.9) inside
    clip, bounds = _clip_sample(tmp_path, Window(5000, 3800, 1724, 1600))
    labels = ROOT / "sample_data" / "paris_sample_labels.gpkg"
    truth = pyogrio.read_dataframe(labels, layer="crossings")
    frame = sbox(*bounds)
    inside = dict(zip(truth["crossing_id"], inside_fraction(truth, frame), strict=True))
    cen = dict(zip(truth["crossing_id"], truth.geometry.centroid, strict=True))
    assert 0.2 < inside[80] < 0.5 and not frame.contains(cen[80]) and inside[82] == 1.0
    r = evaluate_scene(clip, labels, tile_m=134.5)
    s = r["summary"]
    assert [row["image"] for row in r["per_image"]] == ["r0c0", "r0c1345", "r1345c0", "r1345c1345"]
    shown = truth["visible_fraction"].to_numpy() * inside_fraction(truth, frame)
    assert s["n_truth"] == int((shown >= 0.2).sum()) == 15          # crossing 80 counted
    for cid in (80, 82):
        near = [e for e in r["errors"] if cen[cid].distance(Point(e["x"], e["y"])) < 5.0]
        assert near == [], near                                       # found, and found once
    assert s["n_pred"] - s["n_tp"] == 0 and s["n_tp"] >= 14 and s["recall"] >= 14 / 15
    assert sum(row["tp"] for row in r["per_image"]) == s["n_tp"]
    assert sum(row["fn"] for row in r["per_image"]) == s["n_truth"] - s["n_tp"]
    # the same ortho in one tile: the same true positives
    one = evaluate_scene(clip, labels, tile_m=500.0)["summary"]
    assert (one["n_truth"], one["n_tp"], one["n_pred"]) == (s["n_truth"], s["n_tp"], s["n_pred"])


def test_scene_evaluation_reads_the_ortho_as_detect_does(tmp_path):
    """A 16-bit ortho with a NIR band first and its bands labelled: the scene evaluation takes red,
    green and blue by colour interpretation and stretches them as `zebra-gis detect` does (it
    read bands 1-3, NIR/red/green, and found nothing)."""
    import rasterio
    from rasterio.enums import ColorInterp
    from rasterio.windows import Window

    from zebra_gis.evaluate import evaluate_scene

    clip, _ = _clip_sample(tmp_path, Window(5000, 3800, 1724, 1600))
    labels = ROOT / "sample_data" / "paris_sample_labels.gpkg"
    ref = evaluate_scene(clip, labels, orientation=False)["summary"]
    with rasterio.open(clip) as ds:
        rgb, prof = ds.read().astype(np.uint16) * 16 + 100, ds.profile
    nir = np.full_like(rgb[:1], 4000)
    prof |= {"count": 4, "dtype": "uint16", "compress": "deflate", "photometric": "MINISBLACK"}
    prof.pop("jpeg_quality", None)
    nbgr = tmp_path / "nrgb16.tif"
    with rasterio.open(nbgr, "w", **prof) as out:
        out.write(np.concatenate([nir, rgb]))
        out.colorinterp = [ColorInterp.undefined, ColorInterp.red, ColorInterp.green, ColorInterp.blue]
    got = evaluate_scene(nbgr, labels, orientation=False)["summary"]
    assert ref["n_truth"] >= 10 and ref["recall"] >= 0.9
    assert got["n_truth"] == ref["n_truth"] and abs(got["n_tp"] - ref["n_tp"]) <= 1 and got["n_pred"] - got["n_tp"] <= 1
    # a TIFF georeferenced by a world file and a .prj (read exactly by detect) was refused as "not
    # projected"; a raster without CRS was told to reproject, which it cannot
    with rasterio.open(clip) as ds:
        data, prof, t, crs = ds.read(), ds.profile, ds.transform, ds.crs
    plain = tmp_path / "plain.tif"
    with rasterio.open(plain, "w", driver="GTiff", width=prof["width"], height=prof["height"], count=data.shape[0],
                       dtype=data.dtype.name, photometric="RGB") as out:  # no GeoTIFF keys at all
        out.write(data)
    plain.with_suffix(".tfw").write_text("\n".join(f"{v!r}" for v in (t.a, t.d, t.b, t.e, t.c + t.a / 2, t.f + t.e / 2)))
    plain.with_suffix(".prj").write_text(crs.to_wkt())
    wf = evaluate_scene(plain, labels, orientation=False)["summary"]
    assert (wf["n_truth"], wf["n_tp"], wf["n_pred"]) == (ref["n_truth"], ref["n_tp"], ref["n_pred"])
    plain.with_suffix(".prj").unlink()
    from zebra_gis.errors import NoGeoreferenceError

    with pytest.raises(NoGeoreferenceError, match=r"has a position \(a world file\?\) but no CRS; put its CRS in a .prj"):
        evaluate_scene(plain, labels, orientation=False)
    from zebra_gis.errors import CorruptFileError

    junk = tmp_path / "junk.tif"
    junk.write_bytes(b"II*\0 not a tiff at all")
    with pytest.raises(CorruptFileError, match=r"cannot open junk.tif as a raster"):  # a ValueError, as before
        evaluate_scene(junk, labels, orientation=False)


def test_scene_evaluation_leaves_out_what_the_ortho_masks(tmp_path):
    """An ortho whose left part is masked (an internal mask over pixels that still show crossings):
    the scene evaluation blanks those pixels as `zebra-gis detect` does, and a truth under the mask
    is scored by its share with data, as one cut by the ortho's edge (it evaluated the hidden
    pixels: every crossing there found and counted)."""
    import pyogrio
    import rasterio
    from rasterio.windows import Window
    from shapely.geometry import box as sbox

    from zebra_gis.evaluate import evaluate_scene
    from zebra_gis.verification_report import inside_fraction

    clip, bounds = _clip_sample(tmp_path, Window(5000, 3800, 1724, 1600))
    labels = ROOT / "sample_data" / "paris_sample_labels.gpkg"
    ref = evaluate_scene(clip, labels, orientation=False)
    masked = tmp_path / "masked.tif"
    cut = 900  # columns 0-899 (90 m) without data
    with rasterio.open(clip) as ds:
        data, prof = ds.read(), ds.profile
    mask = np.full(data.shape[1:], 255, np.uint8)
    mask[:, :cut] = 0
    with rasterio.Env(GDAL_TIFF_INTERNAL_MASK=True), rasterio.open(masked, "w", **prof) as out:
        out.write(data)
        out.write_mask(mask)
    got = evaluate_scene(masked, labels, orientation=False)
    truth = pyogrio.read_dataframe(labels, layer="crossings")
    frame = sbox(*bounds)
    shown = truth["visible_fraction"].to_numpy() * inside_fraction(truth, frame)
    x_cut = bounds[0] + cut * 0.1
    with_data = inside_fraction(truth, sbox(x_cut, bounds[1], bounds[2], bounds[3])) / np.maximum(
        inside_fraction(truth, frame), 1e-9)
    n_left = int(((shown >= 0.2) & (shown * with_data < 0.2)).sum())
    assert n_left >= 5  # crossings the mask hides
    s, r0 = got["summary"], ref["summary"]
    assert s["n_truth"] == int((shown * with_data >= 0.2).sum()) == r0["n_truth"] - n_left
    assert s["n_tp"] >= s["n_truth"] - 1 and s["n_pred"] - s["n_tp"] <= r0["n_pred"] - r0["n_tp"]
    # nothing is found in the blank part
    assert all(e["x"] > x_cut - 2.0 for e in got["errors"])
    assert r0["n_tp"] - s["n_tp"] >= n_left - 1  # the unmasked ortho: those found


def test_evaluate_out_is_checked_first_and_holds_only_this_evaluations_files(tmp_path):
    """``evaluate --out`` under a file fails before any work; a report written into the folder of
    an earlier scene evaluation leaves no ``errors.gpkg`` of that one behind."""
    from click.testing import CliRunner
    from rasterio.windows import Window

    from zebra_gis.cli import main
    from zebra_gis.evaluate import evaluate_scene, write_report

    (tmp_path / "text.tif").write_text("x")
    res = CliRunner().invoke(main, ["evaluate", "--ortho", str(tmp_path / "missing.tif"), "--truth", "x.gpkg",
                                    "--out", str(tmp_path / "text.tif" / "rep")])
    assert res.exit_code == 1 and "is a file, not a folder" in res.output, res.output   # not "missing.tif"
    clip, _ = _clip_sample(tmp_path, Window(5000, 3800, 600, 600))
    r = evaluate_scene(clip, ROOT / "sample_data" / "paris_sample_labels.gpkg", orientation=False)
    out = tmp_path / "rep"
    assert "errors_gpkg" in write_report(r, out) and (out / "errors.gpkg").is_file()
    paths = write_report({k: v for k, v in r.items() if k != "crs"}, out)   # as an --images run writes
    assert "errors_gpkg" not in paths and not (out / "errors.gpkg").exists() and (out / "errors.csv").is_file()


def test_yolo_folder_of_georeferenced_images_is_evaluated_at_their_own_gsd(tmp_path):
    """A folder of GeoTIFFs at 0.20 m/px: without --gsd each is evaluated at its georeference's
    GSD (as detect-image reads it); it was taken as 0.10 m and nothing was found."""
    import pyogrio
    import rasterio
    from rasterio.enums import Resampling
    from rasterio.windows import Window

    from zebra_gis.evaluate import evaluate_yolo_folder

    src = ROOT / "sample_data" / "paris_sample_ortho.tif"
    truth = pyogrio.read_dataframe(ROOT / "sample_data" / "paris_sample_labels.gpkg", layer="crossings")
    (tmp_path / "images").mkdir()
    (tmp_path / "labels").mkdir()
    with rasterio.open(src) as ds:
        truth = truth.to_crs(ds.crs)
        win = Window(5000, 3800, 1600, 1600)
        data = ds.read([1, 2, 3], window=win, out_shape=(3, 800, 800), resampling=Resampling.average)
        t = ds.window_transform(win) @ rasterio.Affine.scale(2.0)
        crs = ds.crs
    with rasterio.open(tmp_path / "images" / "t.tif", "w", driver="GTiff", width=800, height=800, count=3,
                       dtype="uint8", crs=crs, transform=t) as out:
        out.write(data)
    inv, lines = ~t, []
    frame = rasterio.windows.bounds(Window(0, 0, 800, 800), t)
    from shapely.geometry import box as sbox

    for g in truth.geometry:
        if sbox(*frame).buffer(-3).contains(g):
            xy = [inv * c for c in g.exterior.coords[:-1]]
            lines.append("2 " + " ".join(f"{x / 800:.6f} {y / 800:.6f}" for x, y in xy))
    (tmp_path / "labels" / "t.txt").write_text("\n".join(lines) + "\n")
    assert len(lines) >= 8
    own = evaluate_yolo_folder(tmp_path / "images", tmp_path / "labels", orientation=False)["summary"]
    # 13 of 17 at 0.20 m (the detector at 0.10 m; 4 of these labels are mostly hidden), none false
    assert own["gsd_m"] == pytest.approx(0.2) and own["recall"] >= 0.7 and own["precision"] >= 0.9
    forced = evaluate_yolo_folder(tmp_path / "images", tmp_path / "labels", gsd=0.1, orientation=False)["summary"]
    assert forced["gsd_m"] == 0.1 and forced["recall"] <= 0.2          # 1 of 17 at the wrong scale


def _yolo_square(cx, cy, half, w, h, cls=2):
    pts = [(cx - half, cy - half), (cx + half, cy - half), (cx + half, cy + half), (cx - half, cy + half)]
    return f"{cls} " + " ".join(f"{x / w:.6f} {y / h:.6f}" for x, y in pts)


def test_label_review_turns_reviewed_label_errors_into_dont_care(tmp_path):
    """A review file (as benchmarks/data/poznan_val_review.json) makes a label on empty ground and a
    detected but unlabelled crossing don't care, and nothing else: through the CLI, with a dataset
    laid out as images/<split>/ + labels/<split>/ and an --image-list."""
    import shutil

    from click.testing import CliRunner
    from test_models import BBOX, HELSINKI

    from zebra_gis.cli import main
    from zebra_gis.detect import Detector, read_image
    from zebra_gis.evaluate import match_detections
    from zebra_gis.training.data import read_yolo_labels
    from zebra_gis.training.synthdata import render_patch_set

    src = tmp_path / "render"
    render_patch_set(HELSINKI, src, n=8, bbox=BBOX, gsd=0.1, size=384, seed=6, crossing_share=1.0,
                     negative_share=0.0)
    root = tmp_path / "ds"
    (root / "images" / "val").mkdir(parents=True)
    (root / "labels" / "val").mkdir(parents=True)
    names = sorted(p.name for p in (src / "images").iterdir())
    for n in names:  # no orientation.json beside: every label is scored, as for real tiles
        shutil.copy(src / "images" / n, root / "images" / "val" / n)
        shutil.copy(src / "labels" / (n[:-4] + ".txt"), root / "labels" / "val" / (n[:-4] + ".txt"))
    (tmp_path / "list.txt").write_text("# the tiles\n" + "\n".join(f"val/{n}" for n in names) + "\n")

    def run(out, *extra):
        res = CliRunner().invoke(main, ["evaluate", "--images", str(root / "images"), "--labels",
                                        str(root / "labels"), "--image-list", str(tmp_path / "list.txt"),
                                        "--gsd", "0.1", "--no-classifier", "--out", str(tmp_path / out), *extra])
        assert res.exit_code == 0, res.output
        return json.loads((tmp_path / out / "metrics.json").read_text())["summary"]

    base = run("base")
    assert base["n_truth"] >= 8 and base["review"] is None
    # find a detected, labelled crossing and an empty spot far from any label or detection
    det = Detector.from_package(threads=2)
    removed = bogus = None
    for n in names:
        img, _ = read_image(root / "images" / "val" / n)
        lab_file = root / "labels" / "val" / (n[:-4] + ".txt")
        lab = read_yolo_labels(lab_file, 384, 384)
        dets = det.detect_chip(img, gsd=0.1)
        truth = [xy for c, xy in lab if c == 2]
        m = match_detections([d.polygon_px for d in dets], [d.score for d in dets], truth, gsd=0.1)
        if removed is None and len(truth) >= 1 and m["n_tp"] >= 1:
            d = dets[int(np.nonzero(m["tp"])[0][0])]
            c = Polygon(d.polygon_px).centroid
            lines = lab_file.read_text().splitlines()
            keep = [ln for ln, (cl, xy) in zip(lines, lab, strict=True)
                    if not (cl == 2 and Polygon(xy).buffer(15).contains(c))]
            if len(keep) < len(lines) and not any(
                    Polygon(xy).distance(c) < 40 for ln, (cl, xy) in zip(lines, lab, strict=True) if ln in keep):
                lab_file.write_text("\n".join(keep) + "\n")
                removed = (f"val/{n}", c.x, c.y)
                continue
        if bogus is None:
            prob = det.probability(img[::2, ::2])  # model GSD 0.2 m
            occupied = [Polygon(xy) for _, xy in lab] + [Polygon(d.polygon_px) for d in dets]
            for y in range(40, 345, 20):
                for x in range(40, 345, 20):
                    if prob[y // 2 - 10:y // 2 + 10, x // 2 - 10:x // 2 + 10].max() < 0.05 and all(
                            q.distance(Polygon([(x, y), (x + 1, y), (x, y + 1)])) > 60 for q in occupied):
                        bogus = (f"val/{n}", x, y)
                        lab_file.write_text(lab_file.read_text() + _yolo_square(x, y, 15, 384, 384) + "\n")
                        break
                if bogus:
                    break
    assert removed and bogus, (removed, bogus)
    noisy = run("noisy")
    assert noisy["n_truth"] == base["n_truth"]                    # one label gone, one added
    assert noisy["n_tp"] == base["n_tp"] - 1 and noisy["n_pred"] == base["n_pred"]
    review = {"format": "zebra_gis label review v1", "items": [
        {"image": removed[0], "x": removed[1], "y": removed[2], "kind": "unlabelled_crossing"},
        {"image": bogus[0], "x": bogus[1], "y": bogus[2], "kind": "label_without_crossing"}]}
    (tmp_path / "review.json").write_text(json.dumps(review))
    rev = run("rev", "--review", str(tmp_path / "review.json"))
    assert rev["review"] == {"labels_without_crossing": 1, "detections_on_unlabelled": 1}
    assert rev["n_truth"] == base["n_truth"] - 1                  # the bogus label and the removed one
    assert rev["n_pred"] == base["n_pred"] - 1 and rev["n_tp"] == base["n_tp"] - 1
    assert rev["n_pred"] - rev["n_tp"] == base["n_pred"] - base["n_tp"]   # no false positive added or hidden
    assert rev["precision"] >= noisy["precision"] and rev["recall"] >= noisy["recall"]


def test_rows_name_the_folder_when_an_image_list_repeats_a_file_name(tmp_path):
    """Poznań's train/ and val/ each hold an image29.jpg: an image list mixing the two names the
    rows folder/name (as the label review does), so two evaluations pair up image by image; a list
    of distinct names keeps the plain file names."""
    import shutil

    from test_models import BBOX, HELSINKI

    from zebra_gis.evaluate import evaluate_yolo_folder
    from zebra_gis.training.synthdata import render_patch_set

    src = tmp_path / "render"
    render_patch_set(HELSINKI, src, n=2, bbox=BBOX, gsd=0.1, size=256, seed=8, crossing_share=1.0,
                     negative_share=0.0)
    a, b = sorted((src / "images").iterdir())
    root = tmp_path / "ds"
    for split, img in (("train", a), ("val", b)):
        (root / "images" / split).mkdir(parents=True)
        (root / "labels" / split).mkdir(parents=True)
        shutil.copy(img, root / "images" / split / "tile.png")
        shutil.copy(src / "labels" / (img.stem + ".txt"), root / "labels" / split / "tile.txt")
    both = [root / "images" / "train" / "tile.png", root / "images" / "val" / "tile.png"]
    res = evaluate_yolo_folder(root / "images", root / "labels", gsd=0.1, image_list=both, classifier=False,
                               orientation=False)
    assert [r["image"] for r in res["per_image"]] == ["train/tile.png", "val/tile.png"]
    assert {e["image"] for e in res["errors"]} <= {"train/tile.png", "val/tile.png"}
    cmp_ = paired_bootstrap(res["per_image"], res["per_image"][::-1], resamples=200)
    assert cmp_["images"] == 2 and cmp_["f1"]["difference"] == 0.0 and cmp_["f1"]["interval"] == [0.0, 0.0]
    one = evaluate_yolo_folder(root / "images", root / "labels", gsd=0.1, image_list=both[1:], classifier=False,
                               orientation=False)
    assert [r["image"] for r in one["per_image"]] == ["tile.png"]
    assert one["per_image"][0]["tp"] == res["per_image"][1]["tp"]


def test_review_and_image_list_errors(tmp_path, monkeypatch):
    from zebra_gis.errors import CorruptFileError, InputFileNotFoundError
    from zebra_gis.evaluate import read_image_list, read_label_review

    with pytest.raises(InputFileNotFoundError, match="--review"):
        read_label_review(tmp_path / "nope.json")
    (tmp_path / "r.json").write_text('{"format": "something else", "items": []}')
    with pytest.raises(CorruptFileError, match="label review"):
        read_label_review(tmp_path / "r.json")
    with pytest.raises(CorruptFileError, match="kind"):
        read_label_review({"format": "zebra_gis label review v1",
                           "items": [{"image": "a.jpg", "x": 1, "y": 2, "kind": "maybe"}]})
    with pytest.raises(CorruptFileError, match="bad review item"):
        read_label_review({"format": "zebra_gis label review v1",
                           "items": [{"image": "a.jpg", "y": 2, "kind": "unlabelled_crossing"}]})
    (tmp_path / "l.json").write_text("[1, 2]")
    with pytest.raises(CorruptFileError, match="not a zebra_gis label review"):
        read_label_review(tmp_path / "l.json")
    r = read_label_review({"format": "zebra_gis label review v1", "items": [
        {"image": "val/a.jpg", "x": 1, "y": 2, "kind": "unlabelled_crossing"},
        {"image": "val/a.jpg", "x": 3, "y": 4, "kind": "label_without_crossing"}]})
    assert r == {"val/a.jpg": ([(3.0, 4.0)], [(1.0, 2.0)])}
    (tmp_path / "a.jpg").write_bytes(b"x")
    (tmp_path / "split.json").write_text(json.dumps({"train": [], "val": [str(tmp_path / "a.jpg")]}))
    assert read_image_list(tmp_path / "split.json") == [tmp_path / "a.jpg"]
    (tmp_path / "l.txt").write_text("a.jpg\nb.jpg\n")
    with pytest.raises(InputFileNotFoundError, match="1 listed image"):
        read_image_list(tmp_path / "l.txt", tmp_path)
    # a wrong --labels folder: every label file missing is an error before any detection runs, even
    # with an image list of a shallow folder (the dataset-layout fallback has no parents[2] there)
    import cv2

    from zebra_gis.evaluate import evaluate_yolo_folder

    flat = tmp_path / "flat"
    flat.mkdir()
    cv2.imwrite(str(flat / "a.jpg"), np.zeros((64, 64, 3), np.uint8))
    (tmp_path / "one.txt").write_text("a.jpg\n")
    with pytest.raises(InputFileNotFoundError, match="label folder not found.*--labels"):
        evaluate_yolo_folder(flat, tmp_path / "no_labels", gsd=0.1)
    with pytest.raises(InputFileNotFoundError, match="none of the 1 images has a label file.*--labels"):
        evaluate_yolo_folder(flat, flat, gsd=0.1, image_list=read_image_list(tmp_path / "one.txt", flat))
    # relative paths one folder deep (no parents[2] for the dataset-layout fallback)
    monkeypatch.chdir(tmp_path)
    with pytest.raises(InputFileNotFoundError, match="none of the 1 images"):
        evaluate_yolo_folder("flat", "flat", gsd=0.1, image_list=[Path("flat/a.jpg")])


def test_scene_tiles_are_half_open():
    """Each point of the raster belongs to exactly one evaluation tile, also on the line between
    two tiles (it was in neither) and on the far raster edge; points off the raster (a truth
    crossing centred just outside the ortho) to the nearest tile."""
    from affine import Affine

    from zebra_gis.evaluate import _tile_of

    T = Affine(0.1, 0, 500_000.0, 0, -0.1, 5_800_000.0)  # 0.1 m pixels, north up
    inv = ~T
    # 250 × 130 px raster in 100 px tiles: tile origins r in {0, 100}, c in {0, 100, 200}
    pts = {  # (x, y) -> expected (row, col) origin
        (500_005.0, 5_799_995.0): (0, 0),       # inside the first tile
        (500_010.0, 5_799_995.0): (0, 100),     # on the vertical tile line x = 100 px: the right tile
        (500_005.0, 5_799_990.0): (100, 0),     # on the horizontal line y = 100 px: the tile below
        (500_020.0, 5_799_990.0): (100, 200),   # on both lines
        (500_025.0, 5_799_987.0): (100, 200),   # the far corner of the raster: the last tile
        (500_025.1, 5_799_995.0): (0, 200),     # off the raster: the nearest tile
        (499_999.0, 5_799_995.0): (0, 0),
        (500_012.0, 5_800_003.0): (0, 100),
        (500_012.0, 5_799_900.0): (100, 100),
    }
    got = _tile_of(inv, np.array([p[0] for p in pts]), np.array([p[1] for p in pts]), 100, 130, 250)
    assert [tuple(map(int, g)) for g in got] == list(pts.values())


def test_labels_merge_only_when_they_overlap_unless_a_tolerance_is_given(tmp_path):
    """Crossing labels drawn apart are distinct crossings (two zebras at a corner, one per carriageway
    across a median): by default only overlapping pieces merge; ``--merge-tol 1`` restores the 1 m
    merge of releases <= 1.3.1. Through the CLI, on an image without crossings (every label a miss)."""
    import cv2
    from click.testing import CliRunner

    from zebra_gis.cli import main
    from zebra_gis.evaluate import evaluate_yolo_folder

    (tmp_path / "img").mkdir()
    (tmp_path / "lab").mkdir()
    cv2.imwrite(str(tmp_path / "img" / "a.jpg"), np.full((256, 256, 3), 110, np.uint8))
    # two 3 m squares 0.6 m apart (6 px at 0.1 m), a third overlapping the second by 1 m, a fourth far off
    lines = [_yolo_square(40, 60, 15, 256, 256), _yolo_square(76, 60, 15, 256, 256),
             _yolo_square(96, 60, 15, 256, 256), _yolo_square(200, 200, 15, 256, 256)]
    (tmp_path / "lab" / "a.txt").write_text("\n".join(lines) + "\n")

    def n_truth(*extra):
        out = tmp_path / f"out{len(extra)}"
        res = CliRunner().invoke(main, ["evaluate", "--images", str(tmp_path / "img"), "--labels",
                                        str(tmp_path / "lab"), "--gsd", "0.1", "--no-classifier",
                                        "--out", str(out), *extra])
        assert res.exit_code == 0, res.output
        s = json.loads((out / "metrics.json").read_text())["summary"]
        assert s["n_tp"] == 0 and s["recall"] == 0.0
        return s["n_truth"], s["merge_tol_m"]

    assert n_truth() == (3, 0.0)                        # the overlapping pair is one label
    assert n_truth("--merge-tol", "0.5") == (3, 0.5)    # 0.6 m apart: still two
    assert n_truth("--merge-tol", "1") == (2, 1.0)      # the old protocol joins them
    r = evaluate_yolo_folder(tmp_path / "img", tmp_path / "lab", gsd=0.1, classifier=False, merge_tol_m=20)
    assert r["summary"]["n_truth"] == 1                 # 20 m joins all four


def test_evaluate_keeps_crossings_cut_by_the_image_border_unless_asked(tmp_path):
    """YOLO mode drops detections the classifier rejects, but not a crossing cut by the image
    border (as detect-image keeps it), unless --classify-border-cuts; through the CLI, on a rendered
    chip cut through a crossing (its visible part labelled)."""
    import math

    import cv2
    from click.testing import CliRunner
    from test_models import border_cut_crop

    from zebra_gis.cli import main
    from zebra_gis.detect import detect_image

    crop, visible, chip, fp = border_cut_crop()
    h, w = crop.shape[:2]

    def score_at(fc, x, y):
        return min(fc["features"], key=lambda f: math.dist((f["properties"]["center_x"], f["properties"]["center_y"]),
                                                           (x, y)))["properties"]["classifier_score"]

    # a classifier threshold between the cut crossing's score and the whole one's (render-dependent)
    thr = (score_at(detect_image(crop, gsd=0.1), visible.centroid.x, visible.centroid.y)
           + score_at(detect_image(chip.image, gsd=0.1), fp.centroid.x, fp.centroid.y)) / 2.0
    (tmp_path / "img").mkdir()
    (tmp_path / "lab").mkdir()
    cv2.imwrite(str(tmp_path / "img" / "cut.png"), crop[..., ::-1])
    ring = list(visible.exterior.coords)[:-1]
    (tmp_path / "lab" / "cut.txt").write_text("2 " + " ".join(f"{x / w:.6f} {y / h:.6f}" for x, y in ring) + "\n")

    def summary(*extra):
        out = tmp_path / f"out{len(extra)}"
        res = CliRunner().invoke(main, ["evaluate", "--images", str(tmp_path / "img"), "--labels",
                                        str(tmp_path / "lab"), "--gsd", "0.1", "--cls-threshold", f"{thr:.4f}",
                                        "--out", str(out), *extra])
        assert res.exit_code == 0, res.output
        return json.loads((out / "metrics.json").read_text())["summary"]

    kept, vetoed = summary(), summary("--classify-border-cuts")
    assert kept["n_truth"] == vetoed["n_truth"] == 1
    assert kept["classify_border_cuts"] is False and vetoed["classify_border_cuts"] is True
    assert kept["n_tp"] == 1 and kept["recall"] == 1.0
    assert vetoed["n_tp"] == 0 and vetoed["n_pred"] == kept["n_pred"] - 1


def test_labels_without_the_crossing_class_are_an_error_not_a_score(tmp_path):
    """Crossings labelled 0, or as YOLO boxes, with the default --crossing-class 2: 'P 0.000 R 1.000'
    over no truth was reported; now one line names the classes found and the fix."""
    import cv2
    from click.testing import CliRunner

    from zebra_gis.cli import main
    from zebra_gis.errors import EmptyAreaError
    from zebra_gis.evaluate import evaluate_yolo_folder

    (tmp_path / "images").mkdir()
    (tmp_path / "labels").mkdir()
    cv2.imwrite(str(tmp_path / "images" / "a.jpg"), np.full((64, 64, 3), 90, np.uint8))
    (tmp_path / "labels" / "a.txt").write_text("0 0.1 0.1 0.5 0.1 0.5 0.4 0.1 0.4\n1 0.6 0.6 0.9 0.6 0.9 0.9\n")
    with pytest.raises(EmptyAreaError, match=r"no crossing polygon of class 2: 1 label files \(class 0: 1, class 1: 1"):
        evaluate_yolo_folder(tmp_path / "images", tmp_path / "labels", gsd=0.1)
    (tmp_path / "labels" / "a.txt").write_text("2 0.3 0.3 0.4 0.2\n")
    r = CliRunner().invoke(main, ["evaluate", "--images", str(tmp_path / "images"), "--labels",
                                  str(tmp_path / "labels"), "--gsd", "0.1", "--out", str(tmp_path / "out")])
    assert r.exit_code == 1 and "1 YOLO box lines" in r.output and "YOLO-seg polygons" in r.output, r.output
    assert not (tmp_path / "out").exists()


# --- cases found by mutation testing (thirty-third session): each fails on a plausible slip


def test_match_at_exactly_the_iou_threshold():
    """IoU >= 0.3 matches (here exactly 3/10, centres 3.5 m apart: the IoU rule alone)."""
    from zebra_gis.evaluate import match_detections

    truth, pred = box(0, 0, 6.5, 1), box(3.5, 0, 10, 1)
    m = match_detections([pred], [0.9], [truth], gsd=1.0)
    assert m["tp"].tolist() == [True] and m["iou"][0] == pytest.approx(0.3)
    assert match_detections([pred], [0.9], [truth], gsd=1.0, iou_threshold=0.31)["n_tp"] == 0


def test_match_prefers_the_best_iou_over_the_nearest_centre():
    """A detection overlapping truth 0 well (IoU 0.78) is matched to it, not to the
    small truth 1 lying at its centre (IoU 0.06, centre distance 0)."""
    from zebra_gis.evaluate import match_detections

    pred = box(0, 0, 4, 4)
    truths = [box(0.5, 0, 4.5, 4), box(1.5, 1.5, 2.5, 2.5)]
    m = match_detections([pred], [0.9], truths, gsd=1.0)
    assert m["match"].tolist() == [0] and m["iou"][0] == pytest.approx(14 / 18)
    assert m["missed"] == [1]


def test_match_takes_the_best_iou_not_the_first_truth_over_the_threshold():
    """Of two truths over the IoU threshold the detection takes the better (0.82), not
    the first listed (0.33)."""
    from zebra_gis.evaluate import match_detections

    pred = box(0, 0, 10, 1)
    truths = [box(5, 0, 15, 1), box(1, 0, 11, 1)]   # IoU 5/15 and 9/11
    m = match_detections([pred], [0.9], truths, gsd=1.0)
    assert m["match"].tolist() == [1] and m["iou"][0] == pytest.approx(9 / 11)


def test_average_precision_uses_the_precision_envelope():
    """All-point interpolated AP takes, at each recall step, the best precision at that
    recall or beyond (VOC): TP FP TP TP of 4 truths -> 0.25 * (1 + 0.75 + 0.75) = 0.625, not
    0.25 * (1 + 2/3 + 0.75)."""
    from zebra_gis.evaluate import average_precision

    assert average_precision([0.9, 0.8, 0.7, 0.6], [True, False, True, True], 4) == pytest.approx(0.625)


def test_an_unmatched_detection_mostly_inside_a_dont_care_truth_is_dropped():
    """DONT_CARE_COVER is one half: a detection 60 % inside a don't-care truth (IoU 0.11,
    centres 4.8 m apart, so unmatched) is neither TP nor FP; 40 % inside, it is a false positive."""
    from zebra_gis.evaluate import DONT_CARE_COVER, match_with_dont_care

    assert DONT_CARE_COVER == 0.5
    dc = box(0, 0, 10, 2)
    m, on_dc, extra = match_with_dont_care([box(8.8, 0, 10.8, 2)], [0.9], [dc], [False], gsd=1.0)
    assert on_dc.tolist() == [True] and not extra.any() and m["n_pred"] == 0 and m["n_truth"] == 0
    m2, on_dc2, _ = match_with_dont_care([box(9.2, 0, 11.2, 2)], [0.9], [dc], [False], gsd=1.0)
    assert on_dc2.tolist() == [False] and m2["n_pred"] == 1 and m2["n_tp"] == 0


def test_a_patch_crossing_longer_across_than_along_is_scored_by_its_recorded_walking_direction(tmp_path):
    """A zebra over a narrow lane: 6 stripes, 0.5 m apart, band 5.5 m along the walk but stripes
    6.3 m long. Its label's long axis is the stripes', square to the walk: against it a walking
    direction measured to 0.01 deg was scored 90 deg off (a Monaco patch's 4.8 m x 4.7 m crossing:
    83 deg). A synthetic patch folder records the walking direction (orientation.json): that is the
    reference."""
    import cv2

    from zebra_gis.evaluate import evaluate_yolo_folder

    (tmp_path / "images").mkdir()
    (tmp_path / "labels").mkdir()
    rng = np.random.default_rng(0)
    img = np.full((384, 384, 3), 72, np.uint8) + rng.integers(0, 12, (384, 384, 3), dtype=np.uint8)
    x0, half = 192 - 55 // 2, 63 // 2
    img[:, : x0 - 12] = 130  # pavements either side of the north-south lane
    img[:, x0 + 67:] = 130
    for k in range(6):
        img[192 - half: 192 + half, x0 + 10 * k: x0 + 10 * k + 5] = 235
    cv2.imwrite(str(tmp_path / "images" / "p0.png"), img)
    poly = [(x0, 192 - half), (x0 + 55, 192 - half), (x0 + 55, 192 + half), (x0, 192 + half)]
    (tmp_path / "labels" / "p0.txt").write_text(
        "2 " + " ".join(f"{x / 384:.6f} {y / 384:.6f}" for x, y in poly) + "\n")
    record = {"crossing_id": 1, "class": 2, "labelled": True, "crossing_angle_deg": 90.0, "stripe_angle_deg": 0.0,
              "footprint_px": poly, "visible_fraction": 1.0, "inside_fraction": 1.0}
    (tmp_path / "orientation.json").write_text(json.dumps({"images": {"p0": {"crossings": [record]}}}))
    s = evaluate_yolo_folder(tmp_path / "images", tmp_path / "labels", gsd=0.1)["summary"]
    assert s["n_tp"] == 1 and s["orientation_error_deg"]["n"] == 1
    assert s["orientation_error_deg"]["median"] < 0.5
    assert s["box_axis_error_deg"]["n"] == 1  # (the rectangles' long axes, label against detection)
    # without the record, the label's long axis (the stripes') is all there is
    (tmp_path / "orientation.json").unlink()
    s2 = evaluate_yolo_folder(tmp_path / "images", tmp_path / "labels", gsd=0.1)["summary"]
    assert s2["orientation_error_deg"]["median"] > 89.0


def _four_image_folder(root: Path) -> tuple[Path, Path]:
    """A YOLO folder of 4 images at 0.1 m: ``empty`` (grey, no label: nothing to find, nothing
    found), ``missed`` (grey, one label: truth but no detection), ``unlabelled`` (a crop of the
    sample ortho over crossings, no label: detections but no truth) and ``hit`` (the same crop,
    labelled from the sample's truth)."""
    import cv2
    import pyogrio
    import rasterio
    from rasterio.windows import Window
    from shapely.geometry import box as sbox

    img, lab = root / "images", root / "labels"
    img.mkdir(parents=True)
    lab.mkdir(parents=True)
    grey = np.full((256, 256, 3), 110, np.uint8)
    cv2.imwrite(str(img / "empty.png"), grey)
    (lab / "empty.txt").write_text("")
    cv2.imwrite(str(img / "missed.png"), grey)
    (lab / "missed.txt").write_text(_yolo_square(128, 128, 15, 256, 256) + "\n")
    with rasterio.open(ROOT / "sample_data" / "paris_sample_ortho.tif") as ds:
        win = Window(829 - 160, 925 - 160, 320, 320)     # around truth crossing 3 (15.7 m², fully visible)
        crop = np.moveaxis(ds.read([1, 2, 3], window=win), 0, -1)
        t = ds.window_transform(win)
        truth = pyogrio.read_dataframe(ROOT / "sample_data" / "paris_sample_labels.gpkg",
                                       layer="crossings").to_crs(ds.crs)
    cv2.imwrite(str(img / "unlabelled.png"), crop[..., ::-1])
    (lab / "unlabelled.txt").write_text("")
    cv2.imwrite(str(img / "hit.png"), crop[..., ::-1])
    inv, frame = ~t, sbox(*rasterio.windows.bounds(Window(0, 0, 320, 320), t))
    lines = ["2 " + " ".join(f"{x / 320:.6f} {y / 320:.6f}" for x, y in (inv * c for c in g.exterior.coords[:-1]))
             for g in truth.geometry if frame.buffer(-1).contains(g)]
    assert lines
    (lab / "hit.txt").write_text("\n".join(lines) + "\n")
    return img, lab


def test_per_image_precision_and_recall_are_empty_where_undefined(tmp_path):
    """An image without detections has no precision and one without labels no recall: per_image.csv
    leaves them empty (it wrote 1.0 for both on an image with neither, as if perfect), keeps the
    tp / fp / fn counts, and what reads the rows (the bootstrap, compare-evaluations, the printout,
    the PR curve) still works."""
    from click.testing import CliRunner

    from zebra_gis.cli import main
    from zebra_gis.evaluate import read_per_image_csv

    img, lab = _four_image_folder(tmp_path / "data")
    out = tmp_path / "rep"
    res = CliRunner().invoke(main, ["evaluate", "--images", str(img), "--labels", str(lab), "--gsd", "0.1",
                                    "--no-classifier", "--out", str(out)])
    assert res.exit_code == 0, res.output
    rows = {r["image"]: r for r in read_per_image_csv(out)}
    assert set(rows) == {"empty.png", "missed.png", "unlabelled.png", "hit.png"}
    e, m, u, h = rows["empty.png"], rows["missed.png"], rows["unlabelled.png"], rows["hit.png"]
    assert (e["tp"], e["fp"], e["fn"], e["precision"], e["recall"]) == ("0", "0", "0", "", "")
    assert (m["tp"], m["fp"], m["fn"], m["precision"], m["recall"]) == ("0", "0", "1", "", "0.0")
    assert int(u["fp"]) >= 1 and (u["tp"], u["fn"], u["precision"], u["recall"]) == ("0", "0", "0.0", "")
    tp, fp, fn = int(h["tp"]), int(h["fp"]), int(h["fn"])
    assert tp >= 1 and float(h["precision"]) == round(tp / (tp + fp), 4) and float(h["recall"]) == round(tp / (tp + fn), 4)
    s = json.loads((out / "metrics.json").read_text())["summary"]
    assert s["n_tp"] == tp and s["n_pred"] == tp + fp + int(u["fp"]) and s["n_truth"] == tp + fn + 1
    assert s["precision"] == pytest.approx(tp / s["n_pred"]) and s["recall"] == pytest.approx(tp / s["n_truth"])
    assert f"P={s['precision']:.3f} R={s['recall']:.3f}" in res.output
    assert (out / "pr_curve.png").stat().st_size > 2000
    cmp_ = CliRunner().invoke(main, ["compare-evaluations", str(out), str(out), "--json", "--resamples", "200"])
    assert cmp_.exit_code == 0, cmp_.output
    assert json.loads(cmp_.output)["counts"]["a"] == {"tp": tp, "fp": s["n_pred"] - tp, "fn": s["n_truth"] - tp}


def test_an_empty_folder_scores_no_ratio_as_perfect(tmp_path):
    """Nothing to find and nothing found: precision, recall, F1 and AP@0.5 are 0 / 0, null in
    metrics.json and n/a in the printout (they were all 1.0); the run and compare-evaluations still
    finish."""
    import cv2
    from click.testing import CliRunner

    from zebra_gis.cli import main

    (tmp_path / "img").mkdir()
    (tmp_path / "lab").mkdir()
    for k in range(3):
        cv2.imwrite(str(tmp_path / "img" / f"g{k}.png"), np.full((256, 256, 3), 100 + 10 * k, np.uint8))
        (tmp_path / "lab" / f"g{k}.txt").write_text("")
    out = tmp_path / "rep"
    res = CliRunner().invoke(main, ["evaluate", "--images", str(tmp_path / "img"), "--labels", str(tmp_path / "lab"),
                                    "--gsd", "0.1", "--no-classifier", "--out", str(out)])
    assert res.exit_code == 0, res.output
    s = json.loads((out / "metrics.json").read_text())["summary"]
    assert (s["images"], s["n_truth"], s["n_pred"], s["n_tp"]) == (3, 0, 0, 0)
    assert (s["precision"], s["recall"], s["f1"], s["ap50"]) == (None, None, None, None)
    assert s["granularity_tolerant"]["precision"] is None and s["granularity_tolerant"]["f1"] is None
    assert s["confidence"]["precision"] is None and s["confidence"]["f1"] is None
    assert "P=n/a R=n/a F1=n/a AP50=n/a" in res.output and "P n/a, R n/a, F1 n/a" in res.output
    assert (out / "pr_curve.png").stat().st_size > 2000
    cmp_ = CliRunner().invoke(main, ["compare-evaluations", str(out), str(out), "--resamples", "200"])
    assert cmp_.exit_code == 0, cmp_.output
    assert "precision A n/a  B n/a  B−A n/a (undefined: no detection)" in cmp_.output


def test_undefined_ratios_are_none_in_the_summary_and_left_out_of_the_intervals():
    """Pooled metrics and their intervals with the 0 / 0 cases: F1 = 2 TP / (2 TP + FP + FN) is 0
    with only truth or only detections, None with neither; a resample drawing no detection has no
    precision and is left out of its interval (it counted as precision 1)."""
    from zebra_gis.evaluate import summarise

    no_det = [{"image": f"i{k}", "tp": 0, "fp": 0, "fn": 2} for k in range(4)]
    s = summarise(no_det, [], [], 8, [], [], [])
    assert (s["precision"], s["recall"], s["f1"], s["ap50"]) == (None, 0.0, 0.0, 0.0)
    assert s["confidence"]["precision"] is None and s["confidence"]["recall"] == [0.0, 0.0]
    no_truth = [{"image": "a", "tp": 0, "fp": 3, "fn": 0}, {"image": "b", "tp": 0, "fp": 0, "fn": 0}]
    s = summarise(no_truth, [0.9, 0.8, 0.7], [False] * 3, 0, [], [], [])
    assert (s["precision"], s["recall"], s["f1"], s["ap50"]) == (0.0, None, 0.0, 0.0)
    # one image of ten holds the only detections (one true, one false): about a third of the
    # resamples (0.9 ** 10) draw none, which counted as precision 1 and stretched [0.5, 0.5] to [0.5, 1]
    rows = [{"image": "hit", "tp": 1, "fp": 1, "fn": 0}] + [{"image": f"m{k}", "tp": 0, "fp": 0, "fn": 1}
                                                            for k in range(9)]
    ci = bootstrap_intervals(rows, resamples=500)
    assert ci["precision"] == [0.5, 0.5] and ci["recall"][0] < 0.1 < ci["recall"][1]
    better = [{**r, "fp": 0} for r in rows]   # B: the false positive gone
    pb = paired_bootstrap(rows, better, resamples=500)
    assert (pb["precision"]["a"], pb["precision"]["b"], pb["precision"]["difference"]) == (0.5, 1.0, 0.5)
    # B is better in every resample that draws a detection (old code: interval [0, 0.5], share 0.606)
    assert pb["precision"]["interval"] == [0.5, 0.5] and pb["precision"]["share_b_better"] == 1.0
    none = paired_bootstrap(no_det, no_det, resamples=200)
    assert none["precision"] == {"a": None, "b": None, "difference": None, "interval": None, "share_b_better": None}
    assert none["recall"]["difference"] == 0.0 and none["f1"]["a"] == 0.0


def test_compare_evaluations_checks_the_images_by_content_not_by_path(tmp_path):
    """compare-evaluations compared the images' folder paths recorded in metrics.json: a copy of
    the same images in another folder was refused, and other images written to the same folder
    were accepted. metrics.json now records each image's size and SHA-256, and those are compared;
    a metrics.json without them (an earlier release) is compared by path, with a note."""
    import hashlib
    import shutil

    from click.testing import CliRunner

    from zebra_gis.cli import main
    from zebra_gis.evaluate import check_same_images

    img, lab = _four_image_folder(tmp_path / "data")

    def evaluate(images: Path, out: Path) -> dict:
        res = CliRunner().invoke(main, ["evaluate", "--images", str(images), "--labels", str(lab), "--gsd", "0.1",
                                        "--no-classifier", "--out", str(out)])
        assert res.exit_code == 0, res.output
        return json.loads((out / "metrics.json").read_text())["summary"]

    def compare(a: Path, b: Path):
        return CliRunner().invoke(main, ["compare-evaluations", str(a), str(b), "--resamples", "200"])

    s = evaluate(img, tmp_path / "a")
    # the same images copied to another folder: the same imagery (refused before: another path)
    copy = tmp_path / "copy" / "images"
    shutil.copytree(img, copy)
    s_copy = evaluate(copy, tmp_path / "b")
    assert s_copy["images_folder"] != s["images_folder"]
    r = compare(tmp_path / "a", tmp_path / "b")
    assert r.exit_code == 0 and r.output.startswith("4 images;") and "B−A +0.0000" in r.output, r.output
    # other pixels written over one image at the same path: other imagery (accepted before)
    shutil.copy(img / "empty.png", copy / "hit.png")
    evaluate(copy, tmp_path / "c")
    r = compare(tmp_path / "b", tmp_path / "c")
    assert r.exit_code == 1 and "scored different imagery" in r.output, r.output
    assert "1 of the images of the same name differ in content, e.g. hit.png" in r.output and "Traceback" not in r.output
    # what metrics.json records: each image's size and SHA-256, by its per_image.csv name
    f = s["imagery_fingerprint"]
    assert f["kind"] == "images" and f["n_files"] == 4 and sorted(f["files"]) == sorted(p.name for p in img.iterdir())
    assert f["files"]["hit.png"] == {"bytes": (img / "hit.png").stat().st_size,
                                     "sha256": hashlib.sha256((img / "hit.png").read_bytes()).hexdigest()}
    assert s_copy["imagery_fingerprint"] == f
    assert check_same_images(tmp_path / "a", tmp_path / "b") == "fingerprint"
    # a metrics.json of an earlier release (no fingerprint): compared by path, and said so
    for name in ("b", "c"):
        meta = json.loads((tmp_path / name / "metrics.json").read_text())
        del meta["summary"]["imagery_fingerprint"]
        (tmp_path / name / "metrics.json").write_text(json.dumps(meta))
    assert check_same_images(tmp_path / "b", tmp_path / "c") == "path"
    r = compare(tmp_path / "b", tmp_path / "c")
    assert r.exit_code == 0 and "compared by its path only" in r.output, r.output
    r = compare(tmp_path / "a", tmp_path / "c")
    assert r.exit_code == 1 and "compared by path: B records no imagery fingerprint" in r.output, r.output
    # a bare per_image.csv (no metrics.json beside it) is not checked
    bare = tmp_path / "bare"
    bare.mkdir()
    shutil.copy(tmp_path / "c" / "per_image.csv", bare / "per_image.csv")
    assert check_same_images(tmp_path / "a", bare) == "unchecked"



def test_a_vrt_orthos_fingerprint_hashes_the_tiles_it_reads(tmp_path, caplog):
    """A ``.vrt`` ortho is XML naming its tiles: its fingerprint hashed that text only, so two
    reports of the same VRT over tiles of other pixels compared as the same imagery. The tiles are
    hashed too (relative names resolved against the VRT); a missing one is said so; a report of an
    earlier release (the XML only) is compared by path, as one without a fingerprint."""
    import hashlib
    import logging

    from affine import Affine
    from pyproj import CRS

    from zebra_gis.errors import OptionError
    from zebra_gis.imagery.geotiff import write_geotiff

    utm = CRS.from_epsg(32635)

    def scene(folder: Path, value: int) -> Path:
        folder.mkdir()
        for i in range(2):
            write_geotiff(folder / f"t{i}.tif", np.full((32, 32, 3), value + i, np.uint8),
                          Affine(0.1, 0, 385000 + 3.2 * i, 0, -0.1, 6672000), utm)
        band = ('<VRTRasterBand dataType="Byte" band="{b}">' + "".join(
            f'<SimpleSource><SourceFilename relativeToVRT="1">t{i}.tif</SourceFilename><SourceBand>{{b}}</SourceBand>'
            f'<DstRect xOff="{32 * i}" yOff="0" xSize="32" ySize="32"/></SimpleSource>' for i in range(2))
            + "</VRTRasterBand>")
        vrt = folder / "ortho.vrt"
        vrt.write_text(f'<VRTDataset rasterXSize="64" rasterYSize="32"><SRS>{utm.to_wkt()}</SRS>'
                       "<GeoTransform>385000, 0.1, 0, 6672000, 0, -0.1</GeoTransform>"
                       + "".join(band.format(b=b) for b in (1, 2, 3)) + "</VRTDataset>")
        return vrt

    a, b = scene(tmp_path / "a", 100), scene(tmp_path / "b", 200)
    assert a.read_bytes() == b.read_bytes()  # the same XML, other pixels
    fa, fb = imagery_fingerprint({a.name: a}, kind="ortho"), imagery_fingerprint({b.name: b}, kind="ortho")
    assert fa["files"] == fb["files"]  # the XML alone: what was compared before
    assert sorted(fa["sources"]) == ["t0.tif", "t1.tif"]
    assert fa["sources"]["t1.tif"] == {"bytes": (a.parent / "t1.tif").stat().st_size,
                                       "sha256": hashlib.sha256((a.parent / "t1.tif").read_bytes()).hexdigest()}
    assert fa["sha256"] != fb["sha256"] and fa["sha256"] != fa["files"]["ortho.vrt"]["sha256"]
    # a copy of the VRT and its tiles elsewhere is the same imagery
    import shutil

    shutil.copytree(a.parent, tmp_path / "a_copy")
    assert imagery_fingerprint({a.name: tmp_path / "a_copy" / "ortho.vrt"}, kind="ortho") == fa

    def report(name: str, fp: dict, ortho: Path) -> Path:
        out = tmp_path / name
        out.mkdir()
        (out / "metrics.json").write_text(json.dumps({"summary": {"ortho": str(ortho), "imagery_fingerprint": fp}}))
        return out

    ra, rb = report("rep_a", fa, a), report("rep_b", fb, b)
    with pytest.raises(OptionError, match=r"the same VRT ortho\.vrt reads other pixels: 2 of its 2 sources differ "
                                          r"in content, e.g. t0\.tif"):
        check_same_images(ra, rb)
    assert check_same_images(ra, report("rep_a2", fa, a)) == "fingerprint"
    # a report of an earlier release fingerprinted the XML only: compared by path, not as the same
    old = {k: v for k, v in fb.items() if k != "sources"}
    old["sha256"] = fa["sha256"]
    with pytest.raises(OptionError, match="compared by path"):
        check_same_images(ra, report("rep_old_b", old, b))
    assert check_same_images(ra, report("rep_old_a", old, a)) == "path"
    # a missing tile is recorded and said so
    (b.parent / "t1.tif").unlink()
    with caplog.at_level(logging.WARNING, logger="zebra_gis.evaluate"):
        fm = imagery_fingerprint({b.name: b}, kind="ortho")
    assert fm["sources"]["t1.tif"] == {"missing": True} and fm["sources"]["t0.tif"] == fb["sources"]["t0.tif"]
    assert "ortho.vrt: its source t1.tif is missing" in caplog.text and fm["sha256"] != fb["sha256"]
    # a GeoTIFF's fingerprint is its SHA-256, as before (old reports stay comparable)
    tif = a.parent / "t0.tif"
    ft = imagery_fingerprint({tif.name: tif}, kind="ortho")
    assert ft["sha256"] == hashlib.sha256(tif.read_bytes()).hexdigest() and "sources" not in ft


# --- cases found by mutation testing (fortieth session)


def test_match_at_exactly_the_centre_tolerance():
    """Centres within center_tol_m match, the bound included: 1 m boxes 1.5 m apart (IoU 0)
    match with the default 1.5 m, and 1.5 m at 0.1 m per pixel is 15 px."""
    from zebra_gis.evaluate import match_detections

    truth, pred = box(0, 0, 1, 1), box(1.5, 0, 2.5, 1)
    m = match_detections([pred], [0.9], [truth], gsd=1.0)
    assert m["tp"].tolist() == [True] and m["iou"][0] == 0.0 and m["center_error_m"][0] == pytest.approx(1.5)
    assert match_detections([pred], [0.9], [truth], gsd=1.0, center_tol_m=1.49)["n_tp"] == 0
    px = match_detections([box(15, 0, 25, 10)], [0.9], [box(0, 0, 10, 10)], gsd=0.1)
    assert px["n_tp"] == 1 and px["center_error_m"][0] == pytest.approx(1.5)


def test_pr_curve_keeps_tied_scores_in_input_order():
    """Ties are taken in input order (documented), which decides AP: a true positive listed before
    an equal-scored false positive gives AP 1.0, after it 0.5."""
    from zebra_gis.evaluate import average_precision, pr_curve

    prec, rec, thr = pr_curve([0.5, 0.5, 0.9], [True, False, True], 2)
    assert thr.tolist() == [0.9, 0.5, 0.5]
    assert prec.tolist() == pytest.approx([1.0, 1.0, 2 / 3]) and rec.tolist() == [0.5, 1.0, 1.0]
    assert average_precision([0.5, 0.5], [True, False], 1) == 1.0
    assert average_precision([0.5, 0.5], [False, True], 1) == 0.5


def test_a_detection_exactly_half_inside_a_dont_care_truth_is_a_piece_of_it():
    """DONT_CARE_COVER (0.5) is "at least": a 2 x 1 detection with 1 m² of its 2 m² inside a
    don't-care truth is dropped; with 0.9 m² inside it is kept."""
    from zebra_gis.evaluate import DONT_CARE_COVER, pieces_of_dont_care

    assert DONT_CARE_COVER == 0.5
    dont_care = box(0, 0, 4, 4)
    half, less = box(3, 0, 5, 1), box(3.1, 0, 5.1, 1)
    assert pieces_of_dont_care([half, less], [dont_care], [False]).tolist() == [True, False]
    assert pieces_of_dont_care([half, less], [dont_care], [True]).tolist() == [False, False]


def test_a_detection_60_percent_inside_the_matched_one_is_a_duplicate_not_a_split_part():
    """A split part lies less than half inside the detection that matched its truth; one 60 %
    inside it is a duplicate (a false positive), one outside it a split part."""
    from zebra_gis.evaluate import granularity_matches, match_detections

    truth = [box(0, 0, 10, 2)]
    a = box(0, 0, 6, 2)            # matched: IoU 0.6
    dup = box(3.6, 0, 7.6, 2)      # all inside the truth, 4.8 of its 8 m² inside a
    part = box(6.5, 0, 10, 2)      # inside the truth, none of it inside a
    for preds, split in (([a, dup], 0), ([a, part], 1)):
        m = match_detections(preds, [0.9, 0.5], truth, gsd=1.0)
        assert m["tp"].tolist() == [True, False]
        g = granularity_matches(preds, truth, m)
        assert (g["split_parts"], g["tp_pred"], g["found_truth"]) == (split, 1 + split, 1)


def test_bootstrap_intervals_of_one_image_are_its_own_rates():
    """One image is drawn every time: the intervals collapse to its P = 8/10, R = 8/12 and
    F1 = 2·8 / (2·8 + 2 + 4) = 0.727."""
    from zebra_gis.evaluate import bootstrap_intervals

    ci = bootstrap_intervals([{"tp": 8, "fp": 2, "fn": 4}], resamples=50)
    assert ci["precision"] == pytest.approx([0.8, 0.8])
    assert ci["recall"] == pytest.approx([8 / 12, 8 / 12])
    assert ci["f1"] == pytest.approx([16 / 22, 16 / 22])


def test_an_empty_truth_is_scored_with_a_warning_and_no_recall(tmp_path, caplog):
    """A truth without crossings (a scene without any: allowed) is scored with exit status 0, but a
    WARNING line says so and what the figures mean: recall n/a (null), every detection a false
    positive (P 0, F1 0, AP50 0). Until the fortieth session nothing said so (the same figures).
    Scene mode on a 102 m window of the sample ortho (1 detection), and YOLO label files without a
    crossing (an empty grey image and a crop over crossings)."""
    import logging

    import pyogrio
    import rasterio
    from click.testing import CliRunner
    from rasterio.windows import Window

    from zebra_gis.cli import main
    from zebra_gis.evaluate import evaluate_yolo_folder

    clip = tmp_path / "clip.tif"
    with rasterio.open(ROOT / "sample_data" / "paris_sample_ortho.tif") as ds:
        win = Window(5000, 3800, 1024, 1024)
        prof = ds.profile | {"width": win.width, "height": win.height, "transform": ds.window_transform(win),
                             "driver": "GTiff"}
        for k in ("blockxsize", "blockysize", "tiled"):
            prof.pop(k, None)
        data = ds.read(window=win)
    with rasterio.open(clip, "w", **prof) as out:
        out.write(data)
    truth = pyogrio.read_dataframe(ROOT / "sample_data" / "paris_sample_labels.gpkg", layer="crossings")
    empty = tmp_path / "empty_truth.gpkg"
    pyogrio.write_dataframe(truth.iloc[:0], empty, layer="crossings")
    with caplog.at_level(logging.WARNING, logger="zebra_gis.evaluate"):
        res = CliRunner().invoke(main, ["evaluate", "--ortho", str(clip), "--truth", str(empty), "--out",
                                        str(tmp_path / "rep")])
    assert res.exit_code == 0, res.output
    s = json.loads((tmp_path / "rep" / "metrics.json").read_text())["summary"]
    assert (s["n_truth"], s["n_pred"], s["n_tp"]) == (0, 1, 0)
    assert (s["precision"], s["recall"], s["f1"], s["ap50"]) == (0.0, None, 0.0, 0.0)
    assert "0 crossings: P=0.000 R=n/a F1=0.000 AP50=0.000" in res.output
    said = [r.getMessage() for r in caplog.records if "no truth crossing" in r.getMessage()]
    assert said == ["empty_truth.gpkg: no truth crossing to score against (an empty truth layer: a scene without "
                    "crossings); recall is n/a (0 / 0: null in metrics.json) and the 1 detection is a false "
                    "positive (precision 0, F1 0, AP50 0)"]

    img, lab = _four_image_folder(tmp_path / "data")
    for name in ("missed", "hit"):
        (img / f"{name}.png").unlink()
        (lab / f"{name}.txt").unlink()
    caplog.clear()
    with caplog.at_level(logging.WARNING, logger="zebra_gis.evaluate"):
        r = evaluate_yolo_folder(img, lab, gsd=0.1, classifier=False)
    s = r["summary"]
    assert s["n_truth"] == 0 and s["n_pred"] >= 1 and (s["precision"], s["recall"], s["f1"]) == (0.0, None, 0.0)
    said = [r.getMessage() for r in caplog.records if "no truth crossing" in r.getMessage()]
    assert said == [f"labels/ (crossing class 2): no truth crossing to score against (no crossing label: images "
                    f"without crossings); recall is n/a (0 / 0: null in metrics.json) and all {s['n_pred']} "
                    "detections are false positives (precision 0, F1 0, AP50 0)"]
