"""Detection evaluation: matching, precision/recall/F1, AP@0.5, centroid and orientation errors.

Pure functions (reused by the pipeline on GeoDataFrames in metres — pass ``gsd=1.0`` there):

* :func:`match_detections` — one-to-one greedy matching by score: a detection matches a truth
  polygon when polygon IoU ≥ ``iou_threshold`` (0.3) or the centres are within ``center_tol_m``
  (1.5 m);
* :func:`average_precision` — VOC-style all-point interpolated AP (and the PR curve);
* :func:`axis_angle_deg`, :func:`angle_diff_deg` — undirected image-frame angles;
* :func:`bootstrap_intervals`, :func:`paired_bootstrap` — confidence intervals of precision, recall
  and F1, and of the difference between two evaluations of the same images (images resampled:
  the crossings of one image are not independent).

Pipelines: :func:`evaluate_yolo_folder` (images + YOLO-seg labels) and :func:`evaluate_scene`
(a synthetic ortho GeoTIFF + its ``labels.gpkg``), each writing a JSON summary, a per-image CSV and
a PR-curve PNG with :func:`write_report`.
"""

from __future__ import annotations

import csv
import hashlib
import json
import logging
import math
import os
import re
import time
from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
from shapely.geometry import Polygon, box

from zebra_gis.errors import (
    CorruptFileError,
    CRSError,
    EmptyAreaError,
    ImageryError,
    InputFileNotFoundError,
    InputTypeError,
    OptionError,
    OutputError,
    exception_summary,
)
from zebra_gis.geo import angle_diff_undirected, is_duplicate, largest_polygon, linear_unit_m
from zebra_gis.progress import ProgressCallback, report
from zebra_gis.training.data import LABEL_MERGE_TOL_M

if TYPE_CHECKING:
    from affine import Affine

__all__ = [
    "match_detections",
    "match_with_dont_care",
    "pieces_of_dont_care",
    "granularity_matches",
    "average_precision",
    "pr_curve",
    "axis_angle_deg",
    "angle_diff_deg",
    "summarise",
    "bootstrap_intervals",
    "paired_bootstrap",
    "check_same_images",
    "imagery_fingerprint",
    "read_per_image_csv",
    "evaluate_yolo_folder",
    "evaluate_scene",
    "error_rows",
    "write_report",
    "read_label_review",
    "read_image_list",
]

log = logging.getLogger(__name__)


#: Resamples of :func:`bootstrap_intervals` in every summary (``summary["confidence"]``).
BOOTSTRAP_RESAMPLES = 2000

#: Fraction of an unmatched detection's area that must lie inside a don't-care truth for it to be
#: ignored, see :func:`match_with_dont_care`.
DONT_CARE_COVER = 0.5

#: Fraction of a split part's (merged truth's) area that must lie inside the whole, see
#: :func:`granularity_matches`.
GRANULARITY_COVER = 0.7


def _poly(p: Any) -> Polygon:
    if isinstance(p, Polygon):
        g = p
    elif hasattr(p, "geom_type"):  # MultiPolygon etc.: use the convex hull
        g = p.convex_hull
    else:
        g = Polygon(np.asarray(p, float))
    if not g.is_valid:
        g = g.buffer(0)
    if g.geom_type != "Polygon":
        g = g.convex_hull
    return g


def match_detections(pred_polys, scores, truth_polys, *, gsd: float, iou_threshold: float = 0.3,
                     center_tol_m: float = 1.5) -> dict:
    """Match detections to truth one-to-one, greedily in decreasing score.

    Parameters
    ----------
    pred_polys, truth_polys : sequence of polygons
        Shapely polygons or ``(N, 2)`` arrays, in pixels (or any unit; see ``gsd``).
    scores : sequence of float
        Detection scores.
    gsd : float
        Size of one coordinate unit in metres (pixels → metres; 1.0 for metric coordinates).
    iou_threshold : float
        Minimum polygon IoU for a match.
    center_tol_m : float
        Alternatively, maximum centre distance (metres) for a match.

    Returns
    -------
    dict
        ``tp`` (bool per detection, in the input order), ``match`` (truth index or -1 per
        detection), ``iou`` and ``center_error_m`` (per detection, NaN when unmatched),
        ``n_truth``, ``n_pred``, ``n_tp``, ``precision``, ``recall``, ``f1``, ``missed`` (truth indices).
    """
    preds = [_poly(p) for p in pred_polys]
    truths = [_poly(t) for t in truth_polys]
    scores = np.asarray(scores, float).reshape(-1)
    if len(scores) != len(preds):
        raise OptionError(f"{len(preds)} polygons but {len(scores)} scores")
    n_p, n_t = len(preds), len(truths)
    tp = np.zeros(n_p, bool)
    match = np.full(n_p, -1, int)
    ious = np.full(n_p, np.nan)
    cerr = np.full(n_p, np.nan)
    taken = np.zeros(n_t, bool)
    tc = np.array([[t.centroid.x, t.centroid.y] for t in truths]) if n_t else np.zeros((0, 2))
    tol = center_tol_m / gsd
    for i in np.argsort(-scores, kind="stable"):
        p = preds[i]
        if p.is_empty:
            continue
        pc = np.array([p.centroid.x, p.centroid.y])
        best, best_iou = -1, iou_threshold
        near, near_d = -1, tol
        for j in range(n_t):
            if taken[j]:
                continue
            t = truths[j]
            d = float(np.hypot(*(tc[j] - pc)))
            iou = 0.0
            if p.intersects(t):
                inter = p.intersection(t).area
                union = p.area + t.area - inter
                iou = inter / union if union > 0 else 0.0
            if iou >= best_iou:
                best, best_iou = j, iou
            if d <= near_d:
                near, near_d = j, d
        j = best if best >= 0 else near
        if j < 0:
            continue
        taken[j] = True
        tp[i] = True
        match[i] = j
        t = truths[j]
        inter = p.intersection(t).area if p.intersects(t) else 0.0
        union = p.area + t.area - inter
        ious[i] = inter / union if union > 0 else 0.0
        cerr[i] = float(np.hypot(*(tc[j] - pc))) * gsd
    n_tp = int(tp.sum())
    prec = n_tp / n_p if n_p else 1.0
    rec = n_tp / n_t if n_t else 1.0
    f1 = 2 * prec * rec / (prec + rec) if (prec + rec) > 0 else 0.0
    return {"tp": tp, "match": match, "iou": ious, "center_error_m": cerr, "n_truth": n_t,
            "n_pred": n_p, "n_tp": n_tp, "precision": prec, "recall": rec, "f1": f1,
            "missed": [int(j) for j in np.nonzero(~taken)[0]]}


def match_with_dont_care(pred_polys, scores, truth_polys, care, *, gsd: float, also_drop=None,
                         iou_threshold: float = 0.3, center_tol_m: float = 1.5,
                         dont_care_cover: float = DONT_CARE_COVER) -> tuple[dict, np.ndarray, np.ndarray]:
    """:func:`match_detections` with *don't care* truths (``care`` False) and detections.

    A detection matched to a don't-care truth, or left unmatched with at least ``dont_care_cover`` of
    its area inside one (a piece of a crossing that shows too little paint to be scored, as COCO's
    crowd regions and the Caltech benchmark's ignore regions are scored), or flagged in
    ``also_drop`` while unmatched (e.g. one on a reviewed unlabelled crossing), is neither a true
    nor a false positive; a don't-care truth is never a miss. Greedy matching in score order makes
    dropping such pairs leave every other match as it was, so the kept detections are matched once
    more against the kept truths.

    Parameters
    ----------
    pred_polys, truth_polys : sequence of polygons
        As given to :func:`match_detections` (pixels, or metres with ``gsd=1.0``).
    scores : sequence of float
        Detection scores.
    care : sequence of bool
        Per truth: scored (True) or don't care (False).
    gsd : float, keyword-only
        Size of one coordinate unit in metres (as in :func:`match_detections`).
    also_drop : sequence of bool, optional, keyword-only
        Per detection: drop it when it stays unmatched (and is not on a don't-care truth);
        ``None``: none.
    iou_threshold, center_tol_m : float, keyword-only
        Matching rule of :func:`match_detections` (IoU, centre distance in metres).
    dont_care_cover : float, keyword-only
        Fraction of an unmatched detection's area inside a don't-care truth for it to be dropped
        (:func:`pieces_of_dont_care`).

    Returns
    -------
    (dict, numpy.ndarray, numpy.ndarray)
        The :func:`match_detections` result on the kept detections and truths; boolean masks (in
        the input order) of the detections dropped for matching (or lying in) a don't-care truth
        and of those dropped by ``also_drop``.
    """
    care = np.asarray(care, bool).reshape(-1)
    kw = {"gsd": gsd, "iou_threshold": iou_threshold, "center_tol_m": center_tol_m}
    m = match_detections(pred_polys, scores, truth_polys, **kw)
    tp = np.asarray(m["tp"], bool)
    on_dc = np.zeros(len(tp), bool)
    on_dc[tp] = ~care[np.asarray(m["match"])[tp]]
    on_dc |= pieces_of_dont_care(pred_polys, truth_polys, care, unmatched=~tp, cover=dont_care_cover)
    extra = (np.asarray(also_drop, bool) & ~tp & ~on_dc) if also_drop is not None else np.zeros(len(tp), bool)
    drop = on_dc | extra
    if drop.any() or not care.all():
        m = match_detections([p for p, x in zip(pred_polys, drop, strict=True) if not x],
                             np.asarray(scores, float)[~drop],
                             [t for t, c in zip(truth_polys, care, strict=True) if c], **kw)
    return m, on_dc, extra


def pieces_of_dont_care(pred_polys, truth_polys, care, *, unmatched=None,
                        cover: float = DONT_CARE_COVER) -> np.ndarray:
    """Which detections lie at least ``cover`` of their area inside a don't-care truth (``care``
    False): pieces of a crossing that shows too little paint to be scored.

    Parameters
    ----------
    pred_polys, truth_polys : sequence of polygons
        As given to :func:`match_detections`.
    care : sequence of bool
        Per truth: scored (True) or don't care.
    unmatched : sequence of bool, optional
        Per detection: only these are tested (default: all).
    cover : float
        Fraction of the detection's area inside the don't-care truth.

    Returns
    -------
    numpy.ndarray
        Boolean mask, per detection.
    """
    care = np.asarray(care, bool).reshape(-1)
    out = np.zeros(len(pred_polys), bool)
    test = np.ones(len(pred_polys), bool) if unmatched is None else np.asarray(unmatched, bool).reshape(-1)
    ignore = [_poly(t) for t, c in zip(truth_polys, care, strict=True) if not c]
    if not ignore:
        return out
    for i in np.flatnonzero(test):
        p = _poly(pred_polys[i])
        if p.is_empty or p.area <= 0:
            continue
        out[i] = any(p.intersects(g) and p.intersection(g).area >= cover * p.area for g in ignore)
    return out


def granularity_matches(pred_polys, truth_polys, m: dict, *, cover: float = GRANULARITY_COVER) -> dict:
    """Split and merged crossings left unmatched by the one-to-one :func:`match_detections`.

    Labels and detectors disagree on granularity: a zebra interrupted by a refuge island may be
    one label and two detections, or two labels and one detection. The official metrics count the
    extra part as a false positive (or miss); these counts, in the spirit of DetEval's one-to-many
    and many-to-one matches (Wolf & Jolion 2006), say how many of them are only that:

    * a **split part** is an unmatched detection with at least ``cover`` of its area inside a truth
      that another detection matched, and less than half of it inside that detection (a duplicate
      stays a false positive);
    * a **merged truth** is an unmatched truth with at least ``cover`` of its area inside a
      detection that matched another truth, or inside an unmatched detection that covers two or
      more truths that way (that detection then counts as a **merge detection**).

    Parameters
    ----------
    pred_polys, truth_polys : sequence of polygons
        As given to :func:`match_detections`.
    m : dict
        Its result.
    cover : float
        Fraction of the part's area that must lie inside the whole.

    Returns
    -------
    dict
        ``split_parts``, ``merged_truths``, ``merge_detections`` (ints), ``tp_pred`` (detections that
        are true positives, split parts or merge detections) and ``found_truth`` (truths matched or
        merged).
    """
    preds = [_poly(p) for p in pred_polys]
    truths = [_poly(t) for t in truth_polys]
    tp = np.asarray(m["tp"], bool).reshape(-1)
    if len(tp) != len(preds) or m.get("n_truth", len(truths)) != len(truths):
        raise OptionError(f"the match result is for {len(tp)} detections / {m.get('n_truth')} truths, "
                          f"not {len(preds)} / {len(truths)}")
    match = np.asarray(m["match"], int)
    matcher = {int(match[k]): int(k) for k in np.nonzero(tp)[0]}   # truth → the detection that matched it

    def inside(a: Polygon, b: Polygon) -> float:
        if a.is_empty or a.area <= 0 or not a.intersects(b):
            return 0.0
        return a.intersection(b).area / a.area

    # a split part lies in the matched truth but mostly outside the detection that matched it
    # (a duplicate of that detection is a false positive, not a part)
    split_idx = {int(i) for i in np.nonzero(~tp)[0]
                 if any(inside(preds[i], truths[j]) >= cover and inside(preds[i], preds[k]) < 0.5
                        for j, k in matcher.items())}
    matched_truth = np.zeros(len(truths), bool)
    matched_truth[list(matcher)] = True
    split = len(split_idx)
    merged, merge_dets = set(), set()
    for i in range(len(preds)):
        if i in split_idx:
            continue
        held = [j for j in range(len(truths)) if inside(truths[j], preds[i]) >= cover]
        free = [j for j in held if not matched_truth[j]]
        if not free:
            continue
        if tp[i] or len(held) >= 2:
            merged.update(free)
            if not tp[i]:
                merge_dets.add(i)
    return {"split_parts": int(split), "merged_truths": len(merged), "merge_detections": len(merge_dets),
            "tp_pred": int(tp.sum()) + int(split) + len(merge_dets),
            "found_truth": int(matched_truth.sum()) + len(merged)}


def pr_curve(scores, tp, n_truth: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Precision, recall and score threshold at each detection, in decreasing-score order.

    Parameters
    ----------
    scores : sequence of float
        Detection scores (pooled over images).
    tp : sequence of bool
        Per detection (same order): a true positive (``match_detections(...)["tp"]``).
    n_truth : int
        Total number of truth objects; 0 gives recall 1 throughout.

    Returns
    -------
    precision : numpy.ndarray
        Cumulative precision after each detection (sorted by score, highest first, ties in input
        order).
    recall : numpy.ndarray
        Cumulative recall after each detection.
    threshold : numpy.ndarray
        The detections' scores in that order.
    """
    scores = np.asarray(scores, float).reshape(-1)
    tp = np.asarray(tp, bool).reshape(-1)
    order = np.argsort(-scores, kind="stable")
    ctp = np.cumsum(tp[order])
    cfp = np.cumsum(~tp[order])
    prec = ctp / np.maximum(ctp + cfp, 1)
    rec = ctp / max(n_truth, 1) if n_truth else np.ones_like(ctp, float)
    return prec.astype(float), rec.astype(float), scores[order]


def average_precision(scores, tp, n_truth: int) -> float:
    """All-point interpolated average precision (VOC 2010+ style).

    ``tp`` flags come from :func:`match_detections` (pooled over images); ``n_truth`` is the total
    number of truth objects. No truth: 1.0 without detections, else 0.0.

    Parameters
    ----------
    scores : sequence of float
        Detection scores (pooled over images).
    tp : sequence of bool
        Per detection (same order): a true positive.
    n_truth : int
        Total number of truth objects.

    Returns
    -------
    float
        Average precision in [0, 1].
    """
    scores = np.asarray(scores, float).reshape(-1)
    if n_truth == 0:
        return 1.0 if len(scores) == 0 else 0.0
    if len(scores) == 0:
        return 0.0
    prec, rec, _ = pr_curve(scores, tp, n_truth)
    mrec = np.concatenate([[0.0], rec, [rec[-1]]])
    mpre = np.concatenate([[1.0], prec, [0.0]])
    for i in range(len(mpre) - 2, -1, -1):
        mpre[i] = max(mpre[i], mpre[i + 1])
    idx = np.nonzero(mrec[1:] != mrec[:-1])[0]
    return float(np.sum((mrec[idx + 1] - mrec[idx]) * mpre[idx + 1]))


def axis_angle_deg(poly: Any) -> tuple[float, float, float]:
    """Long-axis angle of a polygon's minimum-area rectangle in the image frame (degrees clockwise
    from image-up, [0, 180)), with the rectangle's long and short sides (polygon units).

    Parameters
    ----------
    poly : shapely geometry or array_like
        A polygon, or ``(N, 2)`` vertices, in pixel coordinates (x right, y down); another geometry
        (a MultiPolygon, say) is taken by its convex hull.

    Returns
    -------
    angle_deg : float
        The long axis' angle (0 for a degenerate polygon). For map coordinates (y up) it is
        mirrored (180° − the bearing), which cancels out when two such angles are compared.
    long : float
        The rectangle's long side (0 for a degenerate polygon).
    short : float
        Its short side.
    """
    g = _poly(poly)
    rect = g.minimum_rotated_rectangle
    pts = np.asarray(rect.exterior.coords)[:4] if rect.geom_type == "Polygon" else np.zeros((4, 2))
    e1, e2 = pts[1] - pts[0], pts[2] - pts[1]
    l1, l2 = float(np.hypot(*e1)), float(np.hypot(*e2))
    v = e1 if l1 >= l2 else e2
    ang = math.degrees(math.atan2(v[0], -v[1])) % 180.0
    return ang, max(l1, l2), min(l1, l2)


#: Undirected angle difference in [0, 90] (angles defined modulo 180°).
angle_diff_deg = angle_diff_undirected


def _warn_without_truth(what: str, *, n_pred: int, n_dont_care: int = 0,
                        empty: str = "an empty truth layer: a scene without crossings",
                        zeros: str = "precision 0, F1 0, AP50 0") -> None:
    """Log, at WARNING, that ``what`` gave no truth crossing to score (allowed: a scene without
    crossings), and what the metrics then are (the conventions of :func:`summarise`)."""
    why = (f"its {n_dont_care} crossings are all don't care (too little paint visible, see min_visible)"
           if n_dont_care else empty)
    if n_pred:
        each = "the 1 detection is a false positive" if n_pred == 1 else f"all {n_pred} detections are false positives"
        then = f"recall is n/a (0 / 0: null in metrics.json) and {each} ({zeros})"
    else:
        then = "nothing was detected either: precision, recall, F1 (and AP50) are n/a (0 / 0: null in metrics.json)"
    log.warning("%s: no truth crossing to score against (%s); %s", what, why, then)


def summarise(per_image: list[dict], all_scores: list[float], all_tp: list[bool], n_truth: int,
              center_errors: list[float], orient_errors: list[float], axis_errors: list[float]) -> dict:
    """Pool per-image matches into the summary metrics.

    ``granularity_tolerant`` (when the rows carry :func:`granularity_matches` counts) repeats
    precision, recall and F1 with split parts and merge detections as true positives and merged
    truths as found; the official metrics above stay one-to-one. ``confidence`` holds the 95 %
    image-bootstrap intervals of precision, recall and F1 (:func:`bootstrap_intervals`, seed 0),
    or None when the rows carry no tp / fp / fn counts.

    Parameters
    ----------
    per_image : list of dict
        One row per image (``tp``, ``fp``, ``fn`` and, when present, the ``split_parts``,
        ``merged_truths``, ``merge_detections`` counts of :func:`granularity_matches`).
    all_scores : list of float
        Scores of every scored detection, pooled over the images.
    all_tp : list of bool
        Per detection (same order): a true positive.
    n_truth : int
        Total number of scored truth objects.
    center_errors : list of float
        Centre error (metres) of each true positive.
    orient_errors : list of float
        Orientation error (degrees) of each true positive whose orientation was measured; NaNs
        are skipped.
    axis_errors : list of float
        Error (degrees) of each true positive's detected box long axis; NaNs are skipped.

    Returns
    -------
    dict
        ``images``, ``n_truth``, ``n_pred``, ``n_tp``, ``precision``, ``recall``, ``f1``, ``ap50``
        (:func:`average_precision`), ``centroid_error_m``, ``orientation_error_deg`` and
        ``box_axis_error_deg`` (each ``n``, ``median``, ``mean``, ``p90``; None values when empty),
        ``granularity_tolerant`` and ``confidence``. A ratio that is 0 / 0 is None, never a perfect
        1: precision without a detection, recall without a truth, F1 (2 TP / (2 TP + FP + FN)) and
        AP@0.5 with neither (nothing to find and nothing found); with detections but no truth,
        F1 and AP@0.5 are 0 (every detection a false positive), with truth but no detection F1
        is 0.
    """
    n_pred = len(all_scores)
    n_tp = int(np.sum(all_tp))
    prec, rec, f1 = (_defined(v) for v in _prf(np.float64(n_tp), np.float64(n_pred - n_tp),
                                                np.float64(n_truth - n_tp)))
    ce = np.asarray([e for e in center_errors if np.isfinite(e)], float)
    oe = np.asarray([e for e in orient_errors if np.isfinite(e)], float)
    ae = np.asarray([e for e in axis_errors if np.isfinite(e)], float)

    def stats(a: np.ndarray) -> dict:
        if len(a) == 0:
            return {"n": 0, "median": None, "mean": None, "p90": None}
        return {"n": int(len(a)), "median": float(np.median(a)), "mean": float(np.mean(a)),
                "p90": float(np.percentile(a, 90))}

    gran = None
    if per_image and all("split_parts" in r for r in per_image):
        sp = sum(int(r["split_parts"]) for r in per_image)
        mt = sum(int(r["merged_truths"]) for r in per_image)
        md = sum(int(r["merge_detections"]) for r in per_image)
        gp = (n_tp + sp + md) / n_pred if n_pred else None
        gr = (n_tp + mt) / n_truth if n_truth else None
        if gp is not None and gr is not None:
            gf: float | None = 2 * gp * gr / (gp + gr) if gp + gr > 0 else 0.0
        else:  # no detection (no truth): nothing found (every detection false); neither: undefined
            gf = None if (gp is None and gr is None) else 0.0
        gran = {"split_parts": sp, "merged_truths": mt, "merge_detections": md, "cover": GRANULARITY_COVER,
                "precision": None if gp is None else float(gp), "recall": None if gr is None else float(gr),
                "f1": None if gf is None else float(gf)}
    conf = bootstrap_intervals(per_image) if per_image and all(
        k in r for r in per_image for k in ("tp", "fp", "fn")) else None
    return {
        "images": len(per_image), "n_truth": int(n_truth), "n_pred": int(n_pred), "n_tp": n_tp,
        "precision": prec, "recall": rec, "f1": f1,
        "ap50": average_precision(all_scores, all_tp, n_truth) if n_truth or n_pred else None,
        "centroid_error_m": stats(ce), "orientation_error_deg": stats(oe), "box_axis_error_deg": stats(ae),
        "granularity_tolerant": gran, "confidence": conf,
    }


def _counts(per_image: list[dict]) -> np.ndarray:
    """(n_images, 3) array of the rows' true positives, false positives and misses."""
    try:
        c = np.array([[float(r["tp"]), float(r["fp"]), float(r["fn"])] for r in per_image], float)
    except (KeyError, TypeError, ValueError) as exc:
        raise OptionError(f"per-image rows need numeric tp, fp and fn counts ({exc!s}); give the "
                          "per_image rows of an evaluation (or its per_image.csv)") from None
    if len(c) and (not np.isfinite(c).all() or (c < 0).any()):
        raise OptionError("per-image tp, fp and fn counts must be finite and ≥ 0")
    return c.reshape(-1, 3)


def _prf(tp: np.ndarray | np.float64, fp: np.ndarray | np.float64,
         fn: np.ndarray | np.float64) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Precision, recall and F1 of pooled counts (arrays), with the conventions of :func:`summarise`:
    a ratio that is 0 / 0 is NaN (precision without a detection, recall without a truth, F1 =
    2 TP / (2 TP + FP + FN) with neither)."""
    npred, ntruth, nf = tp + fp, tp + fn, 2 * tp + fp + fn
    with np.errstate(divide="ignore", invalid="ignore"):
        p = np.where(npred > 0, tp / np.where(npred > 0, npred, 1), np.nan)
        r = np.where(ntruth > 0, tp / np.where(ntruth > 0, ntruth, 1), np.nan)
        f = np.where(nf > 0, 2 * tp / np.where(nf > 0, nf, 1), np.nan)
    return p, r, f


def _defined(v: Any) -> float | None:
    """``float(v)``, or None for NaN (a 0 / 0 ratio)."""
    v = float(v)
    return v if math.isfinite(v) else None


def _ratio(num: int, den: int) -> float | None:
    """``num / den`` rounded to 4 decimals (a per-image row's precision or recall), None when ``den`` is 0."""
    return round(num / den, 4) if den else None


def _resample_weights(n: int, resamples: int, seed: int) -> np.ndarray:
    """(resamples, n) counts of how often each image is drawn (n draws with replacement)."""
    if int(resamples) < 1:
        raise OptionError(f"resamples={resamples!r}: give at least 1 (1000 or more for a 95 % interval)")
    rng = np.random.default_rng(seed)
    return rng.multinomial(n, np.full(n, 1.0 / n), size=int(resamples)).astype(float)


def _percentile_interval(v: np.ndarray, level: float) -> list[float] | None:
    """[low, high] percentile interval of bootstrap values ``v`` with coverage ``level``; NaNs (a
    resample in which the ratio is 0 / 0) are left out, None when every value is NaN."""
    v = np.asarray(v, float)
    v = v[np.isfinite(v)]
    if not len(v):
        return None
    a = (1.0 - level) / 2.0
    return [float(np.quantile(v, a)), float(np.quantile(v, 1.0 - a))]


def _check_level(level: float) -> float:
    if not (isinstance(level, (int, float)) and 0.0 < float(level) < 1.0):
        raise OptionError(f"level={level!r}: give the interval's coverage as a fraction in (0, 1), e.g. 0.95")
    return float(level)


def bootstrap_intervals(per_image: list[dict], *, resamples: int = BOOTSTRAP_RESAMPLES, level: float = 0.95,
                        seed: int = 0) -> dict | None:
    """Percentile bootstrap confidence intervals of pooled precision, recall and F1.

    The images are resampled with replacement (a cluster bootstrap): the crossings of one image,
    and one street's errors, are not independent, so resampling crossings would give intervals
    that are too narrow.

    Parameters
    ----------
    per_image : list of dict
        Rows with ``tp``, ``fp`` and ``fn`` counts (``result["per_image"]`` of
        :func:`evaluate_yolo_folder` or :func:`evaluate_scene`, or :func:`read_per_image_csv`).
    resamples : int
        Bootstrap resamples (default 2000).
    level : float
        Coverage of the interval (default 0.95).
    seed : int
        Seed of the resampling: the same rows give the same intervals.

    Returns
    -------
    dict or None
        ``precision``, ``recall``, ``f1`` (each ``[low, high]``), ``level``, ``resamples``,
        ``seed``, ``unit`` ("image") and ``images``; None for no rows. A resample in which a ratio
        is 0 / 0 (no detection drawn, for precision; no truth, for recall) is left out of that
        ratio's interval, which is None when every resample is (no detection at all, say).
    """
    level = _check_level(level)
    c = _counts(per_image)
    if len(c) == 0:
        return None
    w = _resample_weights(len(c), resamples, seed)
    tp, fp, fn = (w @ c).T
    out: dict[str, Any] = {"level": level, "resamples": int(resamples), "seed": int(seed), "unit": "image",
                           "images": int(len(c))}
    for k, v in zip(("precision", "recall", "f1"), _prf(tp, fp, fn), strict=True):
        out[k] = _percentile_interval(v, level)
    return out


def paired_bootstrap(per_image_a: list[dict], per_image_b: list[dict], *,
                     resamples: int = BOOTSTRAP_RESAMPLES, level: float = 0.95, seed: int = 0) -> dict:
    """How much evaluation ``b`` differs from ``a`` on the same images, with confidence intervals.

    Both evaluations are resampled with the *same* draws of images (a paired bootstrap), so the
    difference is measured against the variation between images that both share: two detectors
    that miss the same hard crossings differ far less than their separate intervals suggest.

    Parameters
    ----------
    per_image_a, per_image_b : list of dict
        Per-image rows (``image``, ``tp``, ``fp``, ``fn``) of two evaluations of the same images,
        e.g. two detectors on one split; the rows are paired by ``image``.
    resamples, level, seed
        As in :func:`bootstrap_intervals`.

    Returns
    -------
    dict
        For ``precision``, ``recall`` and ``f1``: ``a``, ``b``, ``difference`` (b − a),
        ``interval`` ([low, high] of the difference) and ``share_b_better`` (fraction of resamples
        in which b is higher); ``tp`` / ``fp`` / ``fn`` totals of both; ``images``, ``level``,
        ``resamples``, ``seed``. A ratio that is 0 / 0 (:func:`summarise`) is None, and so is a
        difference with it; resamples in which it is 0 / 0 for either are left out of the interval
        and the share (both None when every one is).

    Raises
    ------
    OptionError
        When the two evaluations do not cover the same images, or an image appears twice.
    """
    level = _check_level(level)

    def by_image(rows: list[dict], which: str) -> dict[str, dict]:
        out: dict[str, dict] = {}
        for r in rows:
            name = str(r.get("image", ""))
            if not name or name in out:
                raise OptionError(f"evaluation {which}: image {name!r} is missing or appears twice; give the "
                                  "per_image rows of one evaluation")
            out[name] = r
        return out

    ra, rb = by_image(per_image_a, "a"), by_image(per_image_b, "b")
    if set(ra) != set(rb):
        only_a, only_b = sorted(set(ra) - set(rb)), sorted(set(rb) - set(ra))
        raise OptionError(f"the two evaluations cover different images ({len(only_a)} only in a, e.g. "
                          f"{only_a[:2]}; {len(only_b)} only in b, e.g. {only_b[:2]}); evaluate both on "
                          "the same image list")
    if not ra:
        raise OptionError("no images to compare: both evaluations are empty")
    names = sorted(ra)
    ca, cb = _counts([ra[n] for n in names]), _counts([rb[n] for n in names])
    w = _resample_weights(len(names), resamples, seed)
    va, vb = _prf(*(w @ ca).T), _prf(*(w @ cb).T)
    pa, pb = _prf(*ca.sum(0)), _prf(*cb.sum(0))
    out: dict[str, Any] = {"images": len(names), "level": level, "resamples": int(resamples), "seed": int(seed),
                           "counts": {"a": dict(zip(("tp", "fp", "fn"), map(int, ca.sum(0)), strict=True)),
                                      "b": dict(zip(("tp", "fp", "fn"), map(int, cb.sum(0)), strict=True))}}
    for k, xa, xb, sa, sb in zip(("precision", "recall", "f1"), va, vb, pa, pb, strict=True):
        d = xb - xa
        d = d[np.isfinite(d)]
        a_, b_ = _defined(sa), _defined(sb)
        out[k] = {"a": a_, "b": b_, "difference": None if a_ is None or b_ is None else b_ - a_,
                  "interval": _percentile_interval(d, level),
                  "share_b_better": float(np.mean(d > 0)) if len(d) else None}
    return out


def read_per_image_csv(path: str | os.PathLike) -> list[dict]:
    """The per-image rows of an evaluation from the ``per_image.csv`` that :func:`write_report` wrote
    (or from its folder), for :func:`paired_bootstrap` and :func:`bootstrap_intervals`.

    Parameters
    ----------
    path : str or os.PathLike
        The ``per_image.csv``, or the folder holding it.

    Returns
    -------
    list of dict
        One row per image, values as the CSV's strings (``image``, ``tp``, ``fp``, ``fn``, ...).

    Raises
    ------
    InputFileNotFoundError
        No such file.
    CorruptFileError
        It cannot be read as a CSV, lacks the ``image`` / ``tp`` / ``fp`` / ``fn`` columns, or holds
        no rows.
    """
    p = Path(path)
    if p.is_dir():
        p = p / "per_image.csv"
    if not p.is_file():
        raise InputFileNotFoundError(f"{p}: no such file; give an evaluation's output folder (zebra-gis "
                                     "evaluate --out) or its per_image.csv")
    try:
        with open(p, newline="", encoding="utf-8-sig") as f:  # (re-saved by a spreadsheet: a BOM)
            reader = csv.DictReader(f)
            rows = list(reader)
            header = set(reader.fieldnames or [])
    except (OSError, UnicodeDecodeError, csv.Error) as exc:
        raise CorruptFileError(f"{p}: cannot read it as a CSV ({exc!s}); give the per_image.csv written by "
                               "zebra-gis evaluate") from None
    if not {"image", "tp", "fp", "fn"} <= header:
        raise CorruptFileError(f"{p}: no image / tp / fp / fn columns (is it a per_image.csv?); give the "
                               "per_image.csv written by zebra-gis evaluate, or its folder")
    if not rows:
        raise CorruptFileError(f"{p}: holds no image rows; give the per_image.csv of an evaluation that scored images")
    return rows


def _sha256(path: Path) -> str:
    """SHA-256 of a file's bytes (read in 1 MiB blocks)."""
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def _vrt_sources(vrt: Path, *, _depth: int = 0) -> list[tuple[str, Path | None]]:
    """The files a VRT reads, in order, once each: its ``SourceFilename`` elements (relative ones
    resolved against the VRT's folder), a local VRT among them looked into too (three levels deep).

    Each is ``(name, path)``: ``name`` as the VRT spells it (for a nested VRT, prefixed with that
    VRT's name), ``path`` the resolved file, ``None`` for a network or ``/vsi`` source, which is
    not hashed.
    """
    import html

    try:
        text = vrt.read_text(encoding="utf-8", errors="replace")
    except OSError:
        return []
    found: list[tuple[str, Path | None]] = []
    for m in re.finditer(r"<SourceFilename([^>]*)>([^<]*)</SourceFilename>", text):
        ref = html.unescape(m.group(2).strip())
        if not ref:
            continue
        remote = ref.lower().startswith("/vsi") or re.match(r"[a-z][a-z0-9+.-]*://", ref, re.IGNORECASE)
        relative = re.search(r"relativeToVRT\s*=\s*[\"']1[\"']", m.group(1)) is not None
        path = None if remote else (vrt.parent / ref if relative else Path(ref)).resolve()
        if any(n == ref for n, _ in found):
            continue
        found.append((ref, path))
        if path is not None and ref.lower().endswith(".vrt") and _depth < 3:
            found.extend((f"{ref}:{n}", q) for n, q in _vrt_sources(path, _depth=_depth + 1)
                         if not any(f"{ref}:{n}" == x for x, _ in found))
    return found


def imagery_fingerprint(files: dict[str, str | os.PathLike], *, kind: str = "images") -> dict:
    """What an evaluation scored, by content: each file's size and SHA-256.

    :func:`evaluate_yolo_folder` records it as ``summary["imagery_fingerprint"]`` (``kind``
    "images", one entry per ``per_image.csv`` row, keyed by its ``image`` name), and
    :func:`evaluate_scene` (``kind`` "ortho", the ortho's entry keyed by its file name);
    :func:`check_same_images` compares them. Hashing reads every byte once (990 Poznań tiles of
    about 1 MB: see ``docs/model_card.md`` for the time). A ``.vrt`` ortho is only XML naming
    other files, so its fingerprint also hashes the files it reads (``sources``, each by the name
    the VRT gives it, a VRT among them looked into too): two VRTs of the same text over tiles of
    other pixels differ. A source that is missing is recorded as ``{"missing": True}`` (and
    logged), one read over the network or from a ``/vsi`` path as ``{"not_hashed": True}``.

    Parameters
    ----------
    files : dict of str to path
        Name → file.
    kind : str, keyword-only
        "images" (a folder of images: names and contents compared) or "ortho" (one scene: its
        content only, the file name being no part of what was scored).

    Returns
    -------
    dict
        ``kind``, ``sha256`` (of the sorted ``name, bytes, sha256`` lines for "images"; for
        "ortho", of the file, or for a VRT of its ``sha256`` line followed by each source's
        ``name, bytes, sha256`` line in the VRT's order), ``n_files`` and ``files``
        (``{name: {"bytes": ..., "sha256": ...}}``); for a VRT ortho also ``sources`` (name →
        ``{"bytes", "sha256"}``, ``{"missing": True}`` or ``{"not_hashed": True}``).

    Raises
    ------
    OptionError
        An "ortho" fingerprint of other than one file.
    """
    per = {str(n): {"bytes": int(Path(f).stat().st_size), "sha256": _sha256(Path(f))} for n, f in files.items()}
    out: dict[str, Any] = {"kind": kind}
    if kind == "ortho":
        if len(per) != 1:
            raise OptionError(f"an ortho fingerprint is of one file, not {len(per)}")
        digest = next(iter(per.values()))["sha256"]
        vrt = Path(next(iter(files.values())))
        if vrt.suffix.lower() == ".vrt":
            sources: dict[str, dict] = {}
            for name, path in _vrt_sources(vrt):
                if path is None:
                    sources[name] = {"not_hashed": True}
                elif not path.is_file():
                    log.warning("%s: its source %s is missing (%s); the imagery fingerprint records it as "
                                "missing, so this evaluation's pixels cannot be told apart from another's "
                                "by that source", vrt, name, path)
                    sources[name] = {"missing": True}
                else:
                    sources[name] = {"bytes": int(path.stat().st_size), "sha256": _sha256(path)}
            lines = f"{digest}\n" + "".join(
                f"{n}\t{v.get('bytes', '')}\t{v.get('sha256', 'missing' if v.get('missing') else 'not hashed')}\n"
                for n, v in sources.items())
            digest = hashlib.sha256(lines.encode("utf-8")).hexdigest()
            out["sources"] = sources
    else:
        lines = "".join(f"{n}\t{v['bytes']}\t{v['sha256']}\n" for n, v in sorted(per.items()))
        digest = hashlib.sha256(lines.encode("utf-8")).hexdigest()
    out.update({"sha256": digest, "n_files": len(per), "files": per})
    return out


def _fingerprint_difference(a: dict, b: dict) -> str:
    """What differs between two :func:`imagery_fingerprint` results, in a few words."""
    if a.get("kind") != b.get("kind"):
        return f"A scored {a.get('kind')}, B {b.get('kind')}"
    if a.get("kind") == "ortho":
        (na, fa), (nb, fb) = next(iter(a["files"].items())), next(iter(b["files"].items()))
        sa, sb = a.get("sources") or {}, b.get("sources") or {}
        if fa == fb and (sa or sb):  # the same VRT text over other tiles
            changed = [n for n in sa if n in sb and sa[n] != sb[n]]
            only = sorted(set(sa) ^ set(sb))
            what = (f"{len(changed)} of its {len(sa)} sources differ in content, e.g. {changed[0]}" if changed
                    else f"{len(only)} sources are in one only, e.g. {only[0]}" if only else "its sources differ")
            return f"the same VRT {na} reads other pixels: {what}"
        return (f"the orthos' contents differ (A: {na}, {fa['bytes']} bytes, sha256 {fa['sha256'][:12]}…; "
                f"B: {nb}, {fb['bytes']} bytes, sha256 {fb['sha256'][:12]}…)")
    fa, fb = a.get("files", {}), b.get("files", {})
    only_a, only_b = sorted(set(fa) - set(fb)), sorted(set(fb) - set(fa))
    changed = sorted(n for n in set(fa) & set(fb) if fa[n] != fb[n])
    parts = []
    if changed:
        parts.append(f"{len(changed)} of the images of the same name differ in content, e.g. {changed[0]}")
    if only_a or only_b:
        parts.append(f"{len(only_a)} images only in A, {len(only_b)} only in B, e.g. {(only_a or only_b)[0]}")
    return "; ".join(parts) or "their fingerprints differ"


def check_same_images(eval_a: str | os.PathLike, eval_b: str | os.PathLike) -> str:
    """Refuse two evaluations that did not score the same imagery.

    Each ``metrics.json`` records ``imagery_fingerprint`` (:func:`imagery_fingerprint`: every
    image's name, size and SHA-256, or the ortho's SHA-256), and two evaluations are the same
    imagery when those agree: a copy of the images in another folder is, a different set of images
    written to the same path is not. A scene's tiles are named by their place in it (``r0c0``,
    ``r0c2048``...): two scenes' rows pair by name, and :func:`paired_bootstrap` alone would compare
    them as one. A ``metrics.json`` without a fingerprint (written before the thirty-eighth session),
    or whose VRT ortho's fingerprint hashed the VRT's XML only (before the thirty-ninth: not the
    tiles it reads), falls back to the earlier rule: the imagery's resolved path (``ortho`` of :func:`evaluate_scene`,
    ``images_folder`` of :func:`evaluate_yolo_folder`) must be the same. Evaluations whose
    ``metrics.json`` is absent or names no imagery (a bare ``per_image.csv``) are not checked.

    Parameters
    ----------
    eval_a, eval_b : str or os.PathLike
        ``zebra-gis evaluate --out`` folders, or their ``per_image.csv``.

    Returns
    -------
    str
        How they were compared: ``"fingerprint"`` (by content), ``"path"`` (one or both lack a
        fingerprint: by the recorded path only) or ``"unchecked"`` (one or both record no imagery).

    Raises
    ------
    OptionError
        They scored different imagery.
    """

    def summary_of(path: str | os.PathLike) -> dict | None:
        p = Path(path)
        meta = (p if p.is_dir() else p.parent) / "metrics.json"
        try:
            summary = json.loads(meta.read_text(encoding="utf-8")).get("summary", {})
        except (OSError, ValueError, AttributeError):
            return None
        return summary if isinstance(summary, dict) else None

    def fingerprint(summary: dict | None) -> dict | None:
        f = (summary or {}).get("imagery_fingerprint")
        if not (isinstance(f, dict) and isinstance(f.get("sha256"), str) and isinstance(f.get("files"), dict)):
            return None
        # a VRT ortho's fingerprint before the thirty-ninth session hashed its XML only, not the
        # tiles it reads: no fingerprint of what was scored (compared by path, as one without)
        old_vrt = f.get("kind") == "ortho" and "sources" not in f and any(
            str(n).lower().endswith(".vrt") for n in f["files"])
        return None if old_vrt else f

    def source(summary: dict | None) -> tuple[str, str] | None:
        for key in ("ortho", "images_folder"):
            if summary is not None and isinstance(summary.get(key), str):
                return key, summary[key]
        return None

    sa, sb = summary_of(eval_a), summary_of(eval_b)
    fa, fb = fingerprint(sa), fingerprint(sb)
    if fa is not None and fb is not None:
        if fa.get("kind") != fb.get("kind") or fa["sha256"] != fb["sha256"]:
            raise OptionError(f"the two evaluations scored different imagery ({_fingerprint_difference(fa, fb)}); "
                              "compare two evaluations of the same images")
        return "fingerprint"
    a, b = source(sa), source(sb)
    if a is None or b is None:
        return "unchecked"
    if a != b:
        raise OptionError(f"the two evaluations scored different imagery (A: {a[0]} {a[1]}; B: {b[0]} {b[1]}; "
                          "compared by path: "
                          f"{' and '.join(w for w, f in (('A', fa), ('B', fb)) if f is None)} records no imagery "
                          "fingerprint, or for a VRT none of its sources), whose tiles only share their names; "
                          "compare two evaluations of the same "
                          "images (evaluate again with this release to compare by content)")
    return "path"


# ----------------------------------------------------------------------------------------------
# pipelines


def _valid_share(ds: Any, geoms: Any) -> np.ndarray:
    """Share of each footprint's pixels inside the open raster ``ds`` that hold data (not nodata,
    masked or transparent): 1 for a raster without a mask, and for points or footprints outside."""
    import rasterio.errors
    import rasterio.features
    import rasterio.windows

    from zebra_gis.imagery.geotiff import declares_mask, valid_pixels

    out = np.ones(len(geoms))
    if not declares_mask(ds):
        return out
    full = rasterio.windows.Window(0, 0, ds.width, ds.height)
    for k, g in enumerate(geoms):
        if g is None or g.is_empty or g.area <= 0:
            continue
        w = rasterio.windows.from_bounds(*g.bounds, transform=ds.transform)
        c0, r0 = math.floor(w.col_off), math.floor(w.row_off)  # every pixel the footprint touches
        c1, r1 = math.ceil(w.col_off + w.width), math.ceil(w.row_off + w.height)
        try:
            win = rasterio.windows.Window(c0, r0, c1 - c0, r1 - r0).intersection(full)
        except rasterio.errors.WindowError:  # outside the raster
            continue
        inside = rasterio.features.geometry_mask([g], out_shape=(int(win.height), int(win.width)),
                                                 transform=ds.window_transform(win), invert=True, all_touched=False)
        if inside.any():
            valid = valid_pixels(ds, win)
            assert valid is not None  # declares_mask(ds) above
            out[k] = float(valid[inside].mean())
    return out


def _orient(img: np.ndarray, gsd: float, det) -> float:
    from zebra_gis.orientation import estimate_orientation

    try:
        o = estimate_orientation(img, gsd=gsd, center=det.center_px, footprint=Polygon(det.polygon_px))
        return float(o.crossing_angle_deg)
    except (ValueError, RuntimeError):
        return float("nan")


#: Metres per pixel of YOLO-folder images without a georeference when no ``gsd`` is given.
DEFAULT_YOLO_GSD = 0.10


def _image_gsd(given: float | None, info: dict, name: str) -> float:
    """The GSD an image is evaluated at: ``given``, else its georeference's, else the default."""
    own = info.get("gsd")
    if given is None:
        return float(own) if own else DEFAULT_YOLO_GSD
    if own and abs(float(own) / float(given) - 1.0) > 0.05:
        log.warning("%s: its georeference says %.4f m/px, evaluated at the given %.4f m/px", name, own, given)
    return float(given)


def evaluate_yolo_folder(
    images: str | os.PathLike,
    labels: str | os.PathLike,
    *,
    gsd: float | None = None,
    crossing_class: int = 2,
    detector: Any = None,
    classifier: Any = None,
    score_threshold: float | None = None,
    cls_threshold: float | None = None,
    merge_tol_m: float = LABEL_MERGE_TOL_M,
    iou_threshold: float = 0.3,
    center_tol_m: float = 1.5,
    orientation: bool = True,
    image_list: Sequence[str | os.PathLike] | None = None,
    min_visible: float = 0.2,
    review: str | os.PathLike | dict | None = None,
    threads: int = 2,
    tta: int | None = None,
    progress: ProgressCallback | None = None,
    classify_border_cuts: bool = False,
) -> dict:
    """Evaluate the detector (optionally + classifier) on images with YOLO-seg labels.

    Label polygons of class ``crossing_class`` that overlap or touch are merged (convex hull) first
    (duplicate pieces of one label); ``merge_tol_m`` > 0 also merges polygons lying within that
    distance of each other. It is 0 by default because separately drawn polygons that close are
    almost always distinct crossings: of the 51 Poznań label pairs within 1 m, looked at one by
    one, 47 are two crossings at a corner or one per carriageway across a median, tram track or
    cycle lane, and 3 are one crossing in pieces (see ``docs/model_card.md``; the evaluation of
    releases up to 1.3.1 merged them all, ``merge_tol_m=1``).

    ``gsd`` is the images' metres per pixel. Left None, each image's own is used where its
    georeference gives one (a GeoTIFF, a JPEG with a world file, as ``detect-image`` reads it), else
    :data:`DEFAULT_YOLO_GSD` (0.10 m, the Poznań tiles'); given, it is used for every image, with a
    warning for an image whose georeference says otherwise (by more than 5 %).
    ``summary["gsd_m"]`` is the one GSD used, or None when the images differed.

    The orientation reference is the long axis of the label polygon's minimum-area rectangle (the
    walking direction of a typical crossing), or, for a synthetic patch folder, the walking
    direction its ``orientation.json`` records (``crossing_angle_deg``: exact, where a crossing
    about as long as wide has no long axis to speak of); ``orientation_error_deg`` compares
    :func:`~zebra_gis.orientation.estimate_orientation`'s ``crossing_angle_deg`` with it,
    ``box_axis_error_deg`` the detected rectangle's long axis with the label's.

    With a classifier (default: the shipped one; ``classifier=False`` for none), detections with
    a classifier probability below ``cls_threshold`` are dropped before matching, except those cut
    by the image border (:func:`~zebra_gis.detect.classifier_verdicts`, as ``detect-image`` keeps them)
    unless ``classify_border_cuts``. ``tta`` sets the test-time augmentation views of the models
    loaded here (default: their metadata).

    For a synthetic patch folder (``zebra-gis synth-patches``: an ``orientation.json`` beside
    ``labels`` records every crossing's ``visible_fraction`` and ``inside_fraction``), labels whose
    visible paint inside the image (``visible_fraction × inside_fraction``) is below
    ``min_visible`` are *don't care*, as in :func:`evaluate_scene`: crossings mostly outside the
    patch or almost entirely worn, shadowed or covered count neither as misses nor, when
    detected (or a piece of them: :func:`match_with_dont_care`), as false positives.
    ``summary["dont_care_truth"]`` counts them. The crossings that file records without a label
    (too little of them inside the patch, or visible) are don't care in the same way (counted in
    ``summary["unlabelled_crossings"]``): a detection of the part of a crossing the patch shows is
    no false positive. Pass ``min_visible=0`` to score every label and only the labels. Folders
    without that file (e.g. Poznań) score every label.

    ``review`` (a label-review JSON, see :func:`read_label_review`; e.g. the shipped
    ``benchmarks/data/poznan_val_review.json``) marks reviewed label errors: a
    ``label_without_crossing`` point makes the label containing it (or centred within
    ``center_tol_m``) don't care, an ``unlabelled_crossing`` point makes an otherwise unmatched
    detection on it don't care. Counted in ``summary["review"]``; no truth is added.

    Parameters
    ----------
    images : str or os.PathLike
        Folder of the images (``.jpg``, ``.jpeg``, ``.png``, ``.tif``, ``.tiff``); not searched when
        ``image_list`` is given.
    labels : str or os.PathLike
        Folder of the YOLO-seg label files, ``<image stem>.txt``. With ``image_list``, an image
        without one there takes ``labels/<split>/<stem>.txt`` beside its ``images/<split>/`` folder.
        An image without a label file is scored as one without crossings.
    gsd : float, optional, keyword-only
        Metres per pixel of every image; ``None``: each image's georeference, else
        :data:`DEFAULT_YOLO_GSD`.
    crossing_class : int, keyword-only
        YOLO class id of the crossing labels; other classes are ignored.
    detector : Detector or str or os.PathLike, optional, keyword-only
        The detector, as in :func:`zebra_gis.detect.load_models` (``None``: the shipped one).
    classifier : Classifier or str or os.PathLike or bool, optional, keyword-only
        The classifier, as in :func:`zebra_gis.detect.load_models` (``None``: the shipped one,
        ``False``: none).
    score_threshold : float, optional, keyword-only
        Lowest detector score kept; ``None``: the detector's ``score_threshold`` metadata.
    cls_threshold : float, optional, keyword-only
        Lowest classifier probability kept; ``None``: the classifier's ``score_threshold``
        metadata (0.5 without).
    merge_tol_m : float, keyword-only
        Distance (metres) within which separate label polygons are merged into one.
    iou_threshold, center_tol_m : float, keyword-only
        Matching rule of :func:`match_detections`: IoU, or centre distance in metres.
    orientation : bool, keyword-only
        Estimate each true positive's orientation for ``orientation_error_deg``; False skips it.
    image_list : sequence of str or os.PathLike, optional, keyword-only
        The images to score (e.g. from :func:`read_image_list`) instead of every image in
        ``images``; rows are named ``folder/name`` when file names repeat in it. The synthetic
        patch metadata (``orientation.json``) is then not read.
    min_visible : float, keyword-only
        Visible share (``visible_fraction × inside_fraction``) below which a synthetic label is
        don't care; 0 scores every label.
    review : str or os.PathLike or dict, optional, keyword-only
        A label review (:func:`read_label_review`); ``None``: none.
    threads : int, keyword-only
        onnxruntime intra-op threads of the models loaded here.
    tta : int, optional, keyword-only
        Test-time augmentation views (1, 2, 4 or 8) of the models loaded here; ``None``: their
        metadata.
    progress : callable, optional, keyword-only
        ``progress(done, total, message) -> bool`` per image; ``False`` cancels
        (:class:`~zebra_gis.errors.Cancelled`).
    classify_border_cuts : bool, keyword-only
        Let the classifier reject detections cut by the image border too.

    Returns
    -------
    dict
        ``summary`` (see :func:`summarise`, plus timings), ``per_image`` rows, ``pr`` curve and the
        pooled ``scores`` / ``tp`` lists, and ``errors`` (:func:`error_rows` of every image).

    Raises
    ------
    InputFileNotFoundError
        The image or label folder does not exist, holds no image, or no image has a label file.
    OptionError
        ``gsd`` is not a positive number.
    """
    from zebra_gis.detect import classifier_verdicts, load_models, read_image
    from zebra_gis.training.data import check_crossing_labels, merge_touching, read_yolo_labels

    images, labels = Path(images), Path(labels)
    if image_list is not None:
        paths = [Path(p) for p in image_list]
    else:
        if not images.is_dir():
            raise InputFileNotFoundError(f"image folder not found: {images}; check --images")
        paths = sorted(p for p in images.iterdir() if p.suffix.lower() in (".jpg", ".jpeg", ".png", ".tif", ".tiff"))
    if not paths:
        raise InputFileNotFoundError(f"no images (.jpg/.png/.tif) in {images}; check --images")
    if image_list is None and not labels.is_dir():
        raise InputFileNotFoundError(f"label folder not found: {labels}; check --labels")
    lab_paths = [(labels / (p.stem + ".txt")) if image_list is None else _label_for(p, labels) for p in paths]
    n_missing = sum(not q.exists() for q in lab_paths)
    if n_missing == len(paths):
        raise InputFileNotFoundError(f"none of the {len(paths)} images has a label file (e.g. {lab_paths[0]}); "
                                     "check --labels")
    if n_missing:
        log.warning("%d of %d images have no label file (scored as images without crossings), e.g. %s",
                    n_missing, len(paths), next(q for q in lab_paths if not q.exists()))
    # labels of another class id, or boxes: no crossing to score, every detection a false positive
    check_crossing_labels(lab_paths, crossing_class, where=f"the labels of {labels}")
    det, cls = load_models(detector, classifier, threads=threads, tta=tta)
    cthr = (cls.threshold if cls is not None else 0.5) if cls_threshold is None else float(cls_threshold)
    per_image, all_scores, all_tp = [], [], []
    errors: list[dict] = []
    cerrs, oerrs, aerrs = [], [], []
    n_truth = n_dont_care = n_ignored = n_unlabelled = 0
    seen_in: dict[int, list[bool]] = {}   # synthetic crossing id -> found, per patch showing it
    t_det = 0.0
    patch_info = _patch_metadata(labels) if image_list is None else {}
    rev = read_label_review(review) if review is not None else {}
    n_rev_labels = n_rev_dets = 0
    # the rows' image names: the file name, or folder/name when an image list mixes folders holding
    # equal names (Poznań's train/val/test each have an image29.jpg), as the label review names them
    unique = len({p.name for p in paths}) == len(paths)
    if gsd is not None and not (math.isfinite(float(gsd)) and float(gsd) > 0):
        raise OptionError(f"gsd must be a positive number of metres per pixel, got {gsd}")
    given_gsd, gsds, defaulted = gsd, set(), False
    for k, p in enumerate(paths):
        name = p.name if unique else f"{p.parent.name}/{p.name}"
        report(progress, k, len(paths), "evaluating")
        img, img_info = read_image(p)
        gsd = _image_gsd(given_gsd, img_info, p.name)
        if given_gsd is None and not img_info.get("gsd") and not defaulted:
            defaulted = True
            log.warning("%s has no georeference: evaluated at %.2f m/px (the Poznań tiles'); pass --gsd with "
                        "your tiles' resolution if it differs", p.name, DEFAULT_YOLO_GSD)
        gsds.add(round(gsd, 6))
        h, w = img.shape[:2]
        lab = read_yolo_labels(lab_paths[k], w, h)
        truth = merge_touching([xy for c, xy in lab if c == crossing_class], tol_px=merge_tol_m / gsd)
        t0 = time.perf_counter()
        dets = det.detect_chip(img, gsd=gsd, score_threshold=score_threshold)
        cls_p = cls.classify(img, dets, gsd=gsd) if (cls is not None and dets) else np.ones(len(dets))
        t_det += time.perf_counter() - t0
        keep, _ = classifier_verdicts(cls_p, dets, w, h, gsd=gsd, threshold=cthr,
                                      classify_border_cuts=classify_border_cuts)
        kept = [(d, q) for d, q, k in zip(dets, cls_p, keep, strict=True) if k]
        dets = [d for d, _ in kept]
        det_q = [float(q) if cls is not None else None for _, q in kept]
        recs = _patch_records(patch_info.get(p.stem))
        care = _care_mask(truth, recs, min_visible)
        r_bad, r_unl = rev.get(f"{p.parent.name}/{p.name}", rev.get(p.name, ([], [])))
        if r_bad:
            flagged = _near_points(truth, r_bad, center_tol_m / gsd)
            n_rev_labels += int((flagged & care).sum())
            care &= ~flagged
        on_unl = (_near_points([d.polygon_px for d in dets], r_unl, center_tol_m / gsd)
                  if (r_unl and dets) else None)
        # a synthetic crossing the patch shows too little of to be labelled (mostly outside it, or
        # almost entirely worn or covered) is don't care too, as in evaluate_scene
        unl = _unlabelled_footprints(patch_info.get(p.stem), w, h) if min_visible > 0 else []
        n_unlabelled += len(unl)
        m, on_dc, on_rev = match_with_dont_care([d.polygon_px for d in dets], [d.score for d in dets], truth + unl,
                                                np.concatenate([care, np.zeros(len(unl), bool)]), gsd=gsd,
                                                also_drop=on_unl, iou_threshold=iou_threshold,
                                                center_tol_m=center_tol_m)
        n_ignored += int(on_dc.sum())
        n_rev_dets += int(on_rev.sum())
        n_dont_care += int((~care).sum())
        dropped = on_dc | on_rev
        dets = [d for d, x in zip(dets, dropped, strict=True) if not x]
        det_q = [q for q, x in zip(det_q, dropped, strict=True) if not x]
        truth = [t for t, c in zip(truth, care, strict=True) if c]
        n_truth += len(truth)
        info = _patch_truth_info(truth, recs)
        errors += error_rows(name, [d.polygon_px for d in dets], [d.score for d in dets], det_q, truth, m,
                             scale_m=gsd, truth_info=info)
        if info is not None:
            missed = set(m["missed"])
            for j, t in enumerate(info):
                if t.get("crossing_id") is not None:
                    seen_in.setdefault(int(t["crossing_id"]), []).append(j not in missed)
        all_scores += [d.score for d in dets]
        all_tp += list(m["tp"])
        oe_img = []
        for i, d in enumerate(dets):
            if not m["tp"][i]:
                continue
            cerrs.append(float(m["center_error_m"][i]))
            ref = axis_angle_deg(truth[m["match"][i]])[0]
            aerrs.append(float(angle_diff_deg(axis_angle_deg(d.polygon_px)[0], ref)))
            if orientation:
                # a synthetic patch records the walking direction it drew: the reference, not the
                # label's long axis, which a crossing about as long as wide leaves to chance (a
                # Monaco patch's 4.8 m x 4.7 m crossing: 83 deg "error" on a 0.1 deg measurement)
                walk = _walking_reference(info, int(m["match"][i]))
                e = float(angle_diff_deg(_orient(img, gsd, d), ref if walk is None else walk))
                oerrs.append(e)
                oe_img.append(e)
        g = granularity_matches([d.polygon_px for d in dets], truth, m)
        per_image.append({
            "image": name, "n_truth": len(truth), "n_pred": len(dets), "tp": m["n_tp"],
            "fp": len(dets) - m["n_tp"], "fn": len(truth) - m["n_tp"],
            "split_parts": g["split_parts"], "merged_truths": g["merged_truths"],
            "merge_detections": g["merge_detections"],
            # an image without detections has no precision, one without labels no recall: empty
            # in per_image.csv (until the thirty-eighth session 1.0, which read as perfect)
            "precision": _ratio(m["n_tp"], len(dets)), "recall": _ratio(m["n_tp"], len(truth)),
            "mean_iou": _nanmean(m["iou"]), "median_center_error_m": _nanmedian(m["center_error_m"]),
            "median_orientation_error_deg": _nanmedian(np.asarray(oe_img)) if oe_img else None,
        })
    report(progress, len(paths), len(paths), "evaluating")
    t0 = time.perf_counter()
    fingerprint = imagery_fingerprint({(p.name if unique else f"{p.parent.name}/{p.name}"): p for p in paths})
    log.debug("imagery fingerprint of %d images in %.2f s", len(paths), time.perf_counter() - t0)
    summary = summarise(per_image, all_scores, all_tp, n_truth, cerrs, oerrs, aerrs)
    if n_truth == 0:
        _warn_without_truth(f"{Path(labels).name}/ (crossing class {crossing_class})", n_pred=len(all_scores),
                            n_dont_care=n_dont_care, empty="no crossing label: images without crossings")
    summary.update({"gsd_m": next(iter(gsds)) if len(gsds) == 1 else None, "crossing_class": crossing_class,
                    "merge_tol_m": merge_tol_m,
                    "iou_threshold": iou_threshold, "center_tol_m": center_tol_m,
                    "classifier": cls is not None, "cls_threshold": cthr if cls is not None else None,
                    "classify_border_cuts": bool(classify_border_cuts) if cls is not None else None,
                    "min_visible": min_visible if patch_info else None, "dont_care_truth": n_dont_care,
                    "unlabelled_crossings": n_unlabelled if patch_info else None,
                    "distinct_crossings": _distinct_crossings(seen_in) if seen_in else None,
                    "detections_on_dont_care_truth": n_ignored,
                    "review": ({"labels_without_crossing": n_rev_labels, "detections_on_unlabelled": n_rev_dets}
                               if review is not None else None),
                    "seconds_per_image": t_det / len(paths),
                    "detector_version": str(det.metadata.get("version", "")),
                    "images_folder": str(images.resolve()), "labels_folder": str(labels.resolve()),
                    "imagery_fingerprint": fingerprint})
    prec, rec, thr = pr_curve(all_scores, all_tp, n_truth)
    return {"summary": summary, "per_image": per_image, "scores": all_scores, "tp": [bool(x) for x in all_tp],
            "pr": {"precision": prec.tolist(), "recall": rec.tolist(), "threshold": thr.tolist()}, "errors": errors}


def _patch_metadata(labels: Path) -> dict:
    """Per-image crossing records of a synthetic patch folder (``orientation.json``), else {}."""
    meta = labels.parent / "orientation.json"
    if not meta.is_file():
        return {}
    try:
        return dict(json.loads(meta.read_text(encoding="utf-8")).get("images", {}))
    except (OSError, ValueError, AttributeError):
        log.warning("unreadable %s: every label is scored", meta)
        return {}


def read_label_review(review: str | os.PathLike | dict) -> dict[str, tuple[list, list]]:
    """Read a label-review file into ``{image key: (label_without_crossing xy, unlabelled_crossing xy)}``.

    The file (``"format": "zebra_gis label review v1"``) lists ``items`` with ``image`` (``split/name``
    or ``name``), pixel ``x``, ``y`` and ``kind`` (``label_without_crossing`` or
    ``unlabelled_crossing``); see ``benchmarks/data/poznan_val_review.json``.

    Parameters
    ----------
    review : str or os.PathLike or dict
        Path of the review JSON, or its already decoded content.

    Returns
    -------
    dict
        ``{image: (bad, unlabelled)}``, keyed by the items' ``image`` as written; ``bad`` and
        ``unlabelled`` are lists of ``(x, y)`` pixel points.

    Raises
    ------
    InputFileNotFoundError
        The file does not exist.
    CorruptFileError
        It is not JSON, not of that format, or holds an item without a valid ``kind``, ``image``,
        ``x`` or ``y``.
    """
    if isinstance(review, dict):
        doc, name = review, "review"
    else:
        path = Path(review)
        if not path.is_file():
            raise InputFileNotFoundError(f"label review file not found: {path}; check --review")
        try:
            doc = json.loads(path.read_text(encoding="utf-8"))
        except (OSError, ValueError) as exc:
            raise CorruptFileError(f"{path} is not a readable JSON label review: {exc}") from None
        name = str(path)
    if (not isinstance(doc, dict) or doc.get("format") != "zebra_gis label review v1"
            or not isinstance(doc.get("items"), list)):
        raise CorruptFileError(f"{name}: not a zebra_gis label review (needs format "
                               "'zebra_gis label review v1' and an items list)")
    out: dict[str, tuple[list, list]] = {}
    for it in doc["items"]:
        kind = it.get("kind") if isinstance(it, dict) else None
        try:
            xy = (float(it["x"]), float(it["y"]))
        except (KeyError, TypeError, ValueError):
            xy = None
        if kind not in ("label_without_crossing", "unlabelled_crossing") or "image" not in it or xy is None:
            raise CorruptFileError(f"{name}: bad review item {it!r} (kind must be label_without_crossing "
                                   "or unlabelled_crossing, with image, x, y)")
        bad, unl = out.setdefault(str(it["image"]), ([], []))
        (bad if kind == "label_without_crossing" else unl).append(xy)
    return out


def read_image_list(path: str | os.PathLike, images: str | os.PathLike | None = None) -> list[Path]:
    """Image paths from a text file (one per line, ``#`` comments) or a split JSON (its ``val`` list).

    Relative paths are taken relative to ``images`` (when given). Missing images raise
    :class:`~zebra_gis.errors.InputFileNotFoundError` naming the first one.

    Parameters
    ----------
    path : str or os.PathLike
        The list: a ``.json`` file (a list of paths, or an object with a ``val`` list), else a text
        file.
    images : str or os.PathLike, optional
        Folder the relative paths are relative to; ``None``: the current directory.

    Returns
    -------
    list of pathlib.Path
        The listed images, in order; each exists.

    Raises
    ------
    InputFileNotFoundError
        The list does not exist, lists no image, or a listed image does not exist.
    CorruptFileError
        A JSON list that is not valid JSON, has no list, or holds something other than non-empty
        strings.
    """
    path = Path(path)
    if not path.is_file():
        raise InputFileNotFoundError(f"image list not found: {path}; check --image-list")
    try:
        text = path.read_text(encoding="utf-8-sig")  # (a BOM from Windows editors is dropped)
    except UnicodeDecodeError as exc:
        raise CorruptFileError(f"{path} is not UTF-8 text ({exc.reason} at byte {exc.start}); save the image "
                               "list as UTF-8") from None
    if path.suffix.lower() == ".json":
        try:
            doc = json.loads(text)
        except ValueError as exc:
            raise CorruptFileError(f"{path} is not valid JSON: {exc}") from None
        items = doc.get("val") if isinstance(doc, dict) else doc
        if not isinstance(items, list):
            raise CorruptFileError(f"{path}: expected a JSON list or a split file with a 'val' list")
        bad = next((x for x in items if not isinstance(x, str) or not x.strip()), None)
        if bad is not None or any(not isinstance(x, str) for x in items):
            raise CorruptFileError(f"{path}: the image list holds {bad!r}; it must list image paths (strings), "
                                   "e.g. [\"val/image1.jpg\", ...]")
    else:
        items = [ln.strip() for ln in text.splitlines() if ln.strip() and not ln.strip().startswith("#")]
    base = Path(images) if images is not None else None
    out = [Path(p) if (Path(p).is_absolute() or base is None) else base / p for p in items]
    if not out:
        raise InputFileNotFoundError(f"{path} lists no images; check --image-list")
    missing = [p for p in out if not p.is_file()]
    if missing:
        raise InputFileNotFoundError(f"{len(missing)} listed image(s) not found, e.g. {missing[0]}; "
                                     "check --image-list and --images")
    return out


def _near_points(polys, points, tol_px: float) -> np.ndarray:
    """True for each polygon that contains one of ``points`` or has its centroid within ``tol_px``."""
    from shapely.geometry import Point

    flags = np.zeros(len(polys), bool)
    for i, q in enumerate(polys):
        g = _poly(q)
        if g.is_empty:
            continue
        c = g.centroid
        flags[i] = any(g.contains(Point(x, y)) or math.hypot(c.x - x, c.y - y) <= tol_px for x, y in points)
    return flags


def _patch_records(info: dict | None) -> list[tuple[Polygon, dict]] | None:
    """(footprint polygon, record) of each labelled crossing of one synthetic patch's metadata."""
    if not info:
        return None
    return [(Polygon(c["footprint_px"]).buffer(0), c) for c in info.get("crossings", [])
            if c.get("labelled") and c.get("footprint_px")]


def _unlabelled_footprints(info: dict | None, width: int, height: int) -> list[np.ndarray]:
    """Footprints (clipped to the image, ``(N, 2)`` pixel arrays) of the crossings of one synthetic
    patch's metadata that have no label: too little of them inside the patch, or visible."""
    if not info:
        return []
    frame = box(0, 0, width, height)
    out = []
    for c in info.get("crossings", []):
        if c.get("labelled") or not c.get("footprint_px"):
            continue
        g = largest_polygon(Polygon(c["footprint_px"]).buffer(0).intersection(frame))
        if g is not None:
            out.append(np.asarray(g.exterior.coords)[:-1])
    return out


def _care_mask(truth: list[np.ndarray], recs: list[tuple[Polygon, dict]] | None, min_visible: float) -> np.ndarray:
    """True for the labels to score: those whose crossing (``recs``, :func:`_patch_records`) shows
    ≥ ``min_visible`` of its paint."""
    care = np.ones(len(truth), bool)
    if not recs or min_visible <= 0 or not truth:
        return care

    for j, t in enumerate(truth):
        tp = Polygon(t).buffer(0)
        shown = [float(c.get("visible_fraction", 1.0)) * float(c.get("inside_fraction", 1.0))
                 for poly, c in recs if poly.intersects(tp)]
        if shown:
            care[j] = max(shown) >= min_visible
    return care


def _label_for(img: Path, labels: Path) -> Path:
    cand = labels / (img.stem + ".txt")
    if cand.exists() or len(img.parents) < 3:
        return cand
    # dataset layout images/<split>/x.jpg ↔ labels/<split>/x.txt
    return img.parents[2] / "labels" / img.parent.name / (img.stem + ".txt")


def error_rows(image: str, det_polys: list, det_scores: list, det_cls: list, truth_polys: list, m: dict, *,
               scale_m: float, truth_info: list[dict] | None = None) -> list[dict]:
    """One row per false positive and per missed truth of one image, for review.

    Parameters
    ----------
    image : str
        Image (or scene tile) name.
    det_polys, det_scores, det_cls : list
        The scored detections (after the don't-care filter): polygons, detector scores and
        classifier probabilities (``None`` without a classifier).
    truth_polys : list
        The scored truths (don't-care ones removed).
    m : dict
        :func:`match_detections` result for them.
    scale_m : float
        Metres per coordinate unit (the GSD for pixel polygons, 1 for map coordinates).
    truth_info : list of dict, optional
        Extra columns for each truth (e.g. the synthetic ``visible_fraction``).

    Returns
    -------
    list of dict
        ``image``, ``kind`` (``false_positive`` or ``missed``), ``x``, ``y`` (the polygon centroid in
        the polygons' coordinates), ``score``, ``classifier_score`` (false positives), ``nearest_m``
        (distance to the nearest truth centre for a false positive, to the nearest detection centre
        for a miss: a short one is typically a crossing split or merged differently from its label),
        then the ``truth_info`` columns of a miss.
    """
    def centre(poly) -> tuple[float, float]:
        c = _poly(poly).centroid  # as match_detections reads the polygon
        return (float(c.x), float(c.y)) if not c.is_empty else (float("nan"), float("nan"))

    dc = np.array([centre(p) for p in det_polys], float).reshape(-1, 2)
    tc = np.array([centre(p) for p in truth_polys], float).reshape(-1, 2)

    def nearest(pt: np.ndarray, others: np.ndarray) -> float | None:
        if not len(others):
            return None
        return round(float(np.min(np.hypot(*(others - pt).T))) * scale_m, 3)

    rows = []
    tp = np.asarray(m["tp"], bool).reshape(-1)
    for i in np.flatnonzero(~tp):
        q = det_cls[i]
        rows.append({"image": image, "kind": "false_positive", "x": round(dc[i, 0], 3), "y": round(dc[i, 1], 3),
                     "score": round(float(det_scores[i]), 4),
                     "classifier_score": None if q is None else round(float(q), 4),
                     "nearest_m": nearest(dc[i], tc)})
    for j in m["missed"]:
        row = {"image": image, "kind": "missed", "x": round(tc[j, 0], 3), "y": round(tc[j, 1], 3),
               "score": None, "classifier_score": None, "nearest_m": nearest(tc[j], dc)}
        if truth_info is not None:
            row.update(truth_info[j])
        rows.append(row)
    return rows


def _plain(v: Any) -> Any:
    """A JSON/CSV-friendly Python scalar (numpy scalars unwrapped, NaN as None)."""
    if isinstance(v, np.generic):
        v = v.item()
    if isinstance(v, float) and not math.isfinite(v):
        return None
    return v


def _label_false_positives(errors: list[dict], truth: Path, crs: Any, *, within_m: float = 1.0) -> None:
    """Add ``negative_kind`` to scene false positives: the kind of the synthetic hard negative
    (``negatives`` layer of the truth GeoPackage: railway, striped roof, hatching...) within
    ``within_m`` of the detection centre, the nearest one; nothing when the truth has no such layer."""
    fps = [e for e in errors if e["kind"] == "false_positive"]
    if not fps:
        return
    import geopandas as gpd
    import pyogrio
    from shapely import STRtree
    from shapely.geometry import Point

    try:
        if "negatives" not in set(pyogrio.list_layers(truth)[:, 0]):
            return
        neg = gpd.read_file(truth, layer="negatives")
    except Exception as exc:  # an unreadable extra layer only loses the annotation
        log.warning("cannot read the negatives layer of %s (%s)", truth.name, exception_summary(exc, limit=120))
        return
    if neg.empty or "kind" not in neg.columns or neg.crs is None:
        return
    if neg.crs != crs:
        neg = neg.to_crs(crs)
    geoms = list(neg.geometry)
    tree = STRtree(geoms)
    kinds = neg["kind"].astype(str).to_numpy()
    for e in fps:
        pt = Point(e["x"], e["y"])
        idx = tree.query(pt, predicate="dwithin", distance=within_m)
        e["negative_kind"] = (str(kinds[min(idx, key=lambda i: geoms[i].distance(pt))]) if len(idx) else None)


def _patch_truth_info(truth: list[np.ndarray], recs: list[tuple[Polygon, dict]] | None) -> list[dict] | None:
    """Synthetic attributes (visibility, degradations) of each truth, from the patch records
    (:func:`_patch_records`): those of the crossing overlapping it most."""
    if recs is None:
        return None
    out = []
    for t in truth:
        tp = Polygon(t).buffer(0)
        hits = [(poly, c) for poly, c in recs if poly.intersects(tp)]
        c = max(hits, key=lambda pc: pc[0].intersection(tp).area)[1] if hits else {}
        out.append({"crossing_id": c.get("crossing_id"), "visible_fraction": c.get("visible_fraction"),
                    "degradations": ",".join(c.get("degradations", [])) if c else None,
                    "crossing_angle_deg": c.get("crossing_angle_deg")})
    return out


def _walking_reference(info: list[dict] | None, j: int) -> float | None:
    """The recorded walking direction (image frame, degrees) of truth ``j`` of a synthetic patch
    (:func:`_patch_truth_info`), or None without one."""
    if info is None or not 0 <= j < len(info):
        return None
    a = info[j].get("crossing_angle_deg")
    return float(a) if isinstance(a, int | float) and math.isfinite(a) else None


def _distinct_crossings(seen_in: dict[int, list[bool]], *, resamples: int = BOOTSTRAP_RESAMPLES,
                        level: float = 0.95, seed: int = 0) -> dict:
    """Recall by distinct synthetic crossing: patches overlap, so one crossing is often scored in
    several of them and its misses are not independent. ``recall_interval`` is the percentile
    bootstrap interval of the label recall with the crossings resampled (each with all its labels),
    the clusters the image bootstrap of ``summary["confidence"]`` does not see."""
    found = np.array([sum(v) for v in seen_in.values()], float)
    shown = np.array([len(v) for v in seen_in.values()], float)
    n = len(seen_in)
    w = _resample_weights(n, resamples, seed)
    return {"n": n, "labels": int(shown.sum()),
            "found_in_every_patch": int((found == shown).sum()),
            "found_in_some_patch": int((found > 0).sum()),
            "missed_in_every_patch": int((found == 0).sum()),
            "recall_any_patch": float((found > 0).sum() / n),
            "recall_interval": _percentile_interval((w @ found) / np.maximum(w @ shown, 1.0), level),
            "level": level, "resamples": int(resamples), "seed": int(seed)}


def _nanmean(a) -> float | None:
    a = np.asarray(a, float)
    a = a[np.isfinite(a)]
    return round(float(a.mean()), 4) if len(a) else None


def _nanmedian(a) -> float | None:
    a = np.asarray(a, float)
    a = a[np.isfinite(a)]
    return round(float(np.median(a)), 4) if len(a) else None


def _tile_of(inv: Affine, x: np.ndarray, y: np.ndarray, tile: int, height: int, width: int) -> np.ndarray:
    """(row, col) pixel origin of the evaluation tile holding each map point, half-open
    (``[r, r + tile)``); points on the far raster edge belong to the last tile, points outside
    the raster to the nearest tile."""
    # affine's hints take a pair of floats; it maps a pair of arrays alike
    c_, r_ = inv @ (np.asarray(x, float), np.asarray(y, float))  # type: ignore[operator]
    col, row = np.asarray(c_, float), np.asarray(r_, float)
    ci = np.clip(np.floor(np.nan_to_num(col) / tile), 0, (width - 1) // tile) * tile
    ri = np.clip(np.floor(np.nan_to_num(row) / tile), 0, (height - 1) // tile) * tile
    return np.stack([ri, ci], axis=1).astype(np.int64).reshape(-1, 2)


#: Detections centred up to this far outside an evaluation tile's core are kept from that tile,
#: then merged with the neighbouring tile's (:func:`_tile_duplicates`).
_TILE_REACH_M = 5.0


def _tile_duplicates(polys: list, scores: list, tile_idx: list, *, iou_threshold: float = 0.3,
                     center_tol_m: float = 1.5, contain_share: float = 0.5) -> np.ndarray:
    """Mask of the detections that duplicate a higher-scoring one of another evaluation tile
    (:func:`zebra_gis.geo.is_duplicate`, the pipeline's rule across chips; map units: metres)."""
    from shapely import STRtree

    polys = [_poly(p) for p in polys]
    drop = np.zeros(len(polys), bool)
    if len(polys) < 2:
        return drop
    tree = STRtree(polys)
    is_kept = np.zeros(len(polys), bool)
    for i in np.argsort(-np.asarray(scores, float), kind="stable"):
        drop[i] = any(is_kept[j] and tile_idx[j] != tile_idx[i]
                      and is_duplicate(polys[i], polys[j], iou_threshold=iou_threshold, center_tol_m=center_tol_m,
                                       contain_share=contain_share)
                      for j in tree.query(polys[i].buffer(center_tol_m)))
        is_kept[i] = not drop[i]
    return drop


def _check_scene_grid(ds: Any, name: str) -> None:
    """Refuse an ortho whose pixels are not north-up squares of one ground size in map metres.

    The scene evaluation cuts north-up tiles and measures tolerances, centre errors and tile sizes in
    map units, which must then be ground metres: a rotated geotransform, non-square pixels or a CRS
    whose metre is not a ground metre here (Web Mercator away from the equator) would mis-size all of
    them. ``zebra-gis synth`` writes north-up UTM; other orthos need a warp first.
    """
    from zebra_gis.geo import utm_crs_for
    from zebra_gis.imagery.geotiff import GROUND_SCALE_TOLERANCE, ground_pixel_size

    t = ds.transform
    if t.b != 0 or t.d != 0:
        raise ImageryError(f"{name} is rotated (its geotransform is not north-up); the scene evaluation cuts "
                           f"north-up tiles: warp it first (gdalwarp -r bilinear {name} north_up.tif)")
    if abs(abs(t.e) / abs(t.a) - 1.0) > GROUND_SCALE_TOLERANCE:
        raise ImageryError(f"{name} has non-square pixels ({abs(t.a):g} x {abs(t.e):g} m); resample it to "
                           f"square ones first (gdalwarp -tr {abs(t.a):g} {abs(t.a):g} {name} square.tif)")
    gx, gy = ground_pixel_size(ds.crs, t, ds.width / 2, ds.height / 2)
    ground = math.sqrt(gx * gy)
    if math.isfinite(ground) and abs(ground / abs(t.a) - 1.0) > GROUND_SCALE_TOLERANCE:
        from pyproj import Transformer

        lon, lat = Transformer.from_crs(ds.crs, 4326, always_xy=True).transform(
            *(t @ (ds.width / 2, ds.height / 2)))
        utm = utm_crs_for(lon, lat).to_epsg()
        raise CRSError(f"{name}'s pixels are {abs(t.a):g} map metres but {ground:.3g} m on the ground here (a CRS "
                       f"such as Web Mercator): the scene evaluation measures in map units, so reproject it to its "
                       f"UTM zone first (gdalwarp -t_srs EPSG:{utm} {name} utm.tif)")


def _sub_match(m: dict, det_idx: np.ndarray, truth_idx: np.ndarray) -> dict:
    """The part of a :func:`match_detections` result ``m`` for some of its detections and truths
    (every truth matched by one of ``det_idx`` must be in ``truth_idx``), reindexed."""
    local = {int(j): k for k, j in enumerate(truth_idx)}
    tp = np.asarray(m["tp"], bool)[det_idx]
    match = np.array([local[int(j)] if t else -1 for j, t in zip(np.asarray(m["match"])[det_idx], tp, strict=True)],
                     int)
    n_p, n_t, n_tp = len(det_idx), len(truth_idx), int(tp.sum())
    prec = n_tp / n_p if n_p else 1.0
    rec = n_tp / n_t if n_t else 1.0
    found = set(match[tp].tolist())
    return {"tp": tp, "match": match, "iou": np.asarray(m["iou"], float)[det_idx],
            "center_error_m": np.asarray(m["center_error_m"], float)[det_idx], "n_truth": n_t, "n_pred": n_p,
            "n_tp": n_tp, "precision": prec, "recall": rec,
            "f1": 2 * prec * rec / (prec + rec) if (prec + rec) > 0 else 0.0,
            "missed": [k for k in range(n_t) if k not in found]}


def evaluate_scene(
    ortho: str | os.PathLike,
    truth: str | os.PathLike,
    *,
    layer: str = "crossings",
    detector: Any = None,
    classifier: Any = None,
    score_threshold: float | None = None,
    cls_threshold: float | None = None,
    tile_m: float = 204.8,
    margin_m: float = 20.0,
    iou_threshold: float = 0.3,
    center_tol_m: float = 1.5,
    min_visible: float = 0.2,
    orientation: bool = True,
    threads: int = 2,
    tta: int | None = None,
    progress: ProgressCallback | None = None,
    classify_border_cuts: bool = False,
) -> dict:
    """Evaluate on a synthetic scene: an ortho GeoTIFF and the GeoPackage of its true crossings.

    The ortho is cut into tiles of ``tile_m`` metres (each an "image" row of the table), each read
    with a ``margin_m`` border. A crossing on the line between two tiles may be found by both, its
    two detections centred on either side of the line: each tile keeps the detections centred in
    it or within 5 m of it, and of two such detections of one crossing from neighbouring tiles
    (the pipeline's duplicate rule) the higher-scoring one is kept. Detections and truths are then
    matched over the whole scene, so that a detection matches its truth whichever tile holds each
    centre; a detection is counted in the tile holding its centre, a truth in that of the
    detection matching it (else of its own centre, or the nearest tile for one centred just
    outside the ortho). The truth layer's footprint polygons (with ``crossing_bearing_deg``, the
    exact walking direction as a geographic bearing) are compared in map coordinates (metres); a
    footprint cut by the ortho's edge by its part inside.

    Truth crossings with ``visible_fraction`` (times the share of the footprint inside the
    ortho) below ``min_visible`` (almost entirely faded, shadowed, covered or outside the image —
    the synthetic patch labels omit them too) are *don't care*: they are not counted as misses,
    and a detection matched to one, or lying at least half inside one (a piece of it), is neither
    a true nor a false positive (:func:`match_with_dont_care`).
    ``tta`` sets the test-time augmentation views of the models loaded here (default: their metadata).
    Detections the classifier rejects are dropped, except those cut by the ortho's border (not a
    tile's: tiles are read with a margin) unless ``classify_border_cuts``, as in
    :func:`evaluate_yolo_folder`.

    Parameters
    ----------
    ortho : str or os.PathLike
        The ortho GeoTIFF: north-up square pixels in a projected CRS in metres (``zebra-gis synth``
        writes UTM).
    truth : str or os.PathLike
        The GeoPackage of its true crossings (``zebra-gis synth --labels``); reprojected to the
        ortho's CRS when it differs.
    layer : str, keyword-only
        Layer of ``truth`` with the footprint polygons.
    detector : Detector or str or os.PathLike, optional, keyword-only
        The detector, as in :func:`zebra_gis.detect.load_models` (``None``: the shipped one).
    classifier : Classifier or str or os.PathLike or bool, optional, keyword-only
        The classifier, as in :func:`zebra_gis.detect.load_models` (``None``: the shipped one,
        ``False``: none).
    score_threshold : float, optional, keyword-only
        Lowest detector score kept; ``None``: the detector's ``score_threshold`` metadata.
    cls_threshold : float, optional, keyword-only
        Lowest classifier probability kept; ``None``: the classifier's ``score_threshold``
        metadata (0.5 without).
    tile_m : float, keyword-only
        Side of the evaluation tiles in metres (at least 64 px).
    margin_m : float, keyword-only
        Border (metres) read around each tile.
    iou_threshold, center_tol_m : float, keyword-only
        Matching rule of :func:`match_detections`: IoU, or centre distance in metres.
    min_visible : float, keyword-only
        Visible share (``visible_fraction`` times the share of the footprint on valid pixels of
        the ortho) below which a truth crossing is don't care.
    orientation : bool, keyword-only
        Estimate each detection's walking bearing for ``orientation_error_deg`` (against
        ``crossing_bearing_deg``); False skips it.
    threads : int, keyword-only
        onnxruntime intra-op threads of the models loaded here.
    tta : int, optional, keyword-only
        Test-time augmentation views (1, 2, 4 or 8) of the models loaded here; ``None``: their
        metadata.
    progress : callable, optional, keyword-only
        ``progress(done, total, message) -> bool`` per tile; ``False`` cancels
        (:class:`~zebra_gis.errors.Cancelled`).
    classify_border_cuts : bool, keyword-only
        Let the classifier reject detections cut by the ortho's border too.

    Returns
    -------
    dict
        As :func:`evaluate_yolo_folder` (``summary``, ``per_image`` rows, one per tile, ``pr``,
        ``scores``, ``tp``, ``errors`` with ``x``, ``y`` in the ortho's CRS) plus ``crs``: the
        ortho's CRS as WKT.

    Raises
    ------
    InputFileNotFoundError
        ``ortho`` or ``truth`` does not exist.
    CorruptFileError
        The truth layer cannot be read, or the ortho cannot be opened or read.
    CRSError
        The truth has no CRS, or the ortho's CRS is not projected in ground metres.
    InputTypeError
        The truth layer holds other geometries than polygons (points, lines).
    ImageryError
        The ortho is rotated or has non-square pixels.
    EmptyAreaError
        The ortho has no valid pixel, or no truth crossing lies inside it.
    """
    import geopandas as gpd

    from zebra_gis.orientation import image_angle_to_bearing

    ortho, truth = Path(ortho), Path(truth)
    for p in (ortho, truth):
        if not p.exists():
            raise InputFileNotFoundError(f"file not found: {p}; check --ortho / --truth")
    import rasterio
    import rasterio.errors
    from affine import Affine

    from zebra_gis.detect import classifier_verdicts, load_models
    from zebra_gis.imagery.chip import Chip

    try:
        gt = gpd.read_file(truth, layer=layer)
    except Exception as exc:  # pyogrio raises several types (no such layer, not a dataset)
        raise CorruptFileError(f"cannot read layer '{layer}' of {truth.name} ({exception_summary(exc, limit=120)}); the truth "
                               "must be a GeoPackage with a crossings layer, as zebra-gis synth --labels writes") from None
    if gt.crs is None:
        raise CRSError(f"{truth.name} layer '{layer}' has no CRS; assign one (e.g. ogr2ogr -a_srs) first")
    kinds = set(gt.geometry[~(gt.geometry.isna() | gt.geometry.is_empty)].geom_type) - {"Polygon", "MultiPolygon"}
    if kinds:  # points were each a miss (the IoU of a point is 0): recall 0.01 on a truth of centroids
        raise InputTypeError(f"{truth.name} layer '{layer}' holds {', '.join(sorted(kinds))} geometries; the truth "
                             "must be crossing polygons (their painted footprints), as zebra-gis synth --labels writes")
    from zebra_gis.imagery.geotiff import GeoTiffSource

    try:
        # georeferenced as `detect` reads it (a world file + .prj; GCPs, RPCs or no CRS refused with the fix)
        source = GeoTiffSource(ortho)
    except ImageryError as exc:
        if type(exc) is not ImageryError:  # NoGeoreferenceError, CRSError...: the reader's own message
            raise
        raise CorruptFileError(f"cannot open {ortho.name} as a raster ({exception_summary(exc, limit=160)}); pass "
                               "a GeoTIFF") from None
    with source:
        ds = source.dataset
        crs = ds.crs
        if crs is None or not crs.is_projected:
            raise CRSError(f"{ortho.name} is in {source.crs.name}, not a projected (metric) "
                           "CRS: the scene evaluation measures in map metres; reproject it to its UTM zone first "
                           f"(gdalwarp -t_srs EPSG:XXXX {ortho.name} utm.tif)")
        unit = linear_unit_m(crs)
        if abs(unit - 1.0) > 1e-9:
            raise CRSError(f"{ortho.name} is in a CRS whose unit is {unit:g} m, not metres; reproject it to a "
                           "metric CRS (e.g. its UTM zone) first")
        _check_scene_grid(ds, ortho.name)
        from zebra_gis.imagery.geotiff import has_valid_pixels

        if not has_valid_pixels(ds):
            raise EmptyAreaError(f"{ortho.name} has no valid pixel (every pixel is nodata or masked); give the "
                                 "ortho the labels were rendered with")
        if gt.crs != crs:
            log.warning("reprojecting the truth of %s from %s to the ortho's CRS %s", truth.name,
                        gt.crs.to_string(), crs.to_string())
            gt = gt.to_crs(crs)
        det, cls = load_models(detector, classifier, threads=threads, tta=tta)
        cthr = (cls.threshold if cls is not None else 0.5) if cls_threshold is None else float(cls_threshold)
        gsd = float(abs(ds.transform.a))
        tile = max(64, int(round(tile_m / gsd)))
        T = ds.transform
        windows = [(r, c) for r in range(0, ds.height, tile) for c in range(0, ds.width, tile)]
        per_image, all_scores, all_tp = [], [], []
        errors: list[dict] = []
        cerrs, oerrs, aerrs = [], [], []
        n_truth = 0
        t_det = 0.0
        tiles: list[tuple] = []   # per tile: id, kept detections, classifier scores, bearings
        tile_no = {rc: k for k, rc in enumerate(windows)}
        height, width = ds.height, ds.width
        margin = int(round(margin_m / gsd))
        reach = min(margin, int(round(_TILE_REACH_M / gsd)))
        inv = ~T
        # the labels' visible fractions describe the paint inside the render grid: a crossing cut
        # by the image edge counts by the share of it inside, and is matched by that part, as the
        # patches' labels are
        from zebra_gis.verification_report import clip_to_extent, inside_fraction

        frame = box(*ds.bounds)
        gt_inside = inside_fraction(gt, frame) * _valid_share(ds, gt.geometry)
        if len(gt) and not (gt_inside > 0).any():
            raise EmptyAreaError(f"none of the {len(gt)} truth crossings of {truth.name} lies inside {ortho.name} "
                                 f"(bounds {tuple(round(v) for v in ds.bounds)} in {crs.to_string()}); give the labels "
                                 "written with this ortho (zebra-gis synth --labels)")
        seen = np.flatnonzero(gt_inside > 0)  # truths wholly outside the ortho (or masked) are no part of it
        shown = clip_to_extent(gt, frame).geometry
        cen = shown.centroid
        gt_tile = _tile_of(inv, cen.x.to_numpy(float), cen.y.to_numpy(float), tile, ds.height, ds.width)
        from zebra_gis.imagery.geotiff import (
            read_bands,
            rgb_bands,
            to_uint8,
            uint8_band_stretch,
            valid_pixels,
        )

        bands = rgb_bands(ds, ortho.name)          # the bands and stretch `zebra-gis detect` reads
        stretch = uint8_band_stretch(ds, bands, ortho.name) if ds.dtypes[0] != "uint8" else None
        for k, (r, c) in enumerate(windows):
            report(progress, k, len(windows), "evaluating scene")
            h, w = min(tile, ds.height - r), min(tile, ds.width - c)
            # read the core tile plus a margin so crossings on the core edge are seen whole
            r0, c0 = max(0, r - margin), max(0, c - margin)
            r1, c1 = min(ds.height, r + h + margin), min(ds.width, c + w + margin)
            win = rasterio.windows.Window(c0, r0, c1 - c0, r1 - r0)
            try:
                arr = read_bands(ds, bands, window=win)
                valid = valid_pixels(ds, win)
            except rasterio.errors.RasterioError as exc:
                raise CorruptFileError(f"cannot read rows {r0}-{r1}, columns {c0}-{c1} of {ortho.name} "
                                       f"({exception_summary(exc, limit=120)}); the file is truncated or damaged: "
                                       "render or copy it again") from None
            if stretch is not None:
                arr = to_uint8(arr, stretch)
            if valid is not None:  # nodata / masked pixels blank, as in `zebra-gis detect`'s chips
                arr[:, ~valid] = 0
            img = np.ascontiguousarray(np.moveaxis(arr, 0, -1))
            tr = T @ Affine.translation(c0, r0)
            chip = Chip(image=img, transform=tr, crs=crs.to_wkt(), gsd=gsd, valid=valid,
                        center=tr @ ((c1 - c0) / 2, (r1 - r0) / 2), id=f"r{r}c{c}", source=str(ortho))
            t0 = time.perf_counter()
            dets = det.detect_chip(chip, score_threshold=score_threshold)
            cls_p = cls.classify(chip, dets) if (cls is not None and dets) else np.ones(len(dets))
            t_det += time.perf_counter() - t0
            det_q: list = []
            if dets:
                # those centred in the core tile or near it: a crossing on a tile line, found by
                # both tiles with its centres on either side, is kept from both, then once
                cw = [d.center_world for d in dets if d.center_world is not None]
                assert len(cw) == len(dets)  # a georeferenced chip's detections have one each
                dc, dr = inv @ (np.array([v[0] for v in cw]), np.array([v[1] for v in cw]))
                near = ((np.asarray(dc) >= c - reach) & (np.asarray(dc) < c + w + reach)
                        & (np.asarray(dr) >= r - reach) & (np.asarray(dr) < r + h + reach))
                ok, _ = classifier_verdicts(cls_p, dets, ds.width, ds.height, gsd=gsd, threshold=cthr,
                                            classify_border_cuts=classify_border_cuts, offset_px=(c0, r0))
                kept = [(d, q) for d, q, k_, n_ in zip(dets, cls_p, ok, near, strict=True) if k_ and n_]
                dets = [d for d, _ in kept]
                det_q = [float(q) if cls is not None else None for _, q in kept]
            # the walking direction of every kept detection, while its tile is in memory
            bearings = []
            for d in dets:
                a = _orient(img, gsd, d) if orientation else float("nan")
                bearings.append(image_angle_to_bearing(a, tr, crs.to_wkt(), at=d.center_px)
                                if math.isfinite(a) else float("nan"))
            tiles.append((chip.id, dets, det_q, bearings))
    # one matching over the whole scene: a crossing on a tile line is found from either tile, and
    # a detection of one tile may match a truth centred in the next (or just outside the ortho)
    flat = [(t, d, q, b) for t, (_, dets, qs, bs) in enumerate(tiles) for d, q, b in zip(dets, qs, bs, strict=True)]
    dup = _tile_duplicates([f[1].polygon_world for f in flat], [f[1].score for f in flat], [f[0] for f in flat],
                           iou_threshold=iou_threshold, center_tol_m=center_tol_m)
    flat = [f for f, x in zip(flat, dup, strict=True) if not x]
    # each detection then belongs to the tile holding its centre
    d_home = _tile_of(inv, np.array([f[1].center_world[0] for f in flat]),
                      np.array([f[1].center_world[1] for f in flat]), tile, height, width)
    flat = [(tile_no[int(rc[0]), int(rc[1])], d, q, b) for (_, d, q, b), rc in zip(flat, d_home, strict=True)]
    vis_all = (gt["visible_fraction"].to_numpy(float) if "visible_fraction" in gt.columns
               else np.ones(len(gt))) * gt_inside
    care_all = vis_all[seen] >= min_visible
    m_all, on_dc, _ = match_with_dont_care([f[1].polygon_world for f in flat], [f[1].score for f in flat],
                                           list(shown.iloc[seen]), care_all, gsd=1.0,
                                           iou_threshold=iou_threshold, center_tol_m=center_tol_m)
    n_ignored = int(on_dc.sum())
    flat = [f for f, x in zip(flat, on_dc, strict=True) if not x]
    care_idx = seen[care_all]                      # gt row of each truth m_all scores
    # the tile a truth is scored in: that of the detection matching it, else the one holding its
    # centre (the nearest tile for a centre just outside the ortho)
    match_all = np.asarray(m_all["match"], int)
    truth_tile = np.array([tile_no[int(gt_tile[j, 0]), int(gt_tile[j, 1])] for j in care_idx], int)
    for q in np.flatnonzero(m_all["tp"]):
        truth_tile[match_all[q]] = flat[q][0]
    dc_tile = np.array([tile_no[int(gt_tile[j, 0]), int(gt_tile[j, 1])] for j in seen[~care_all]], int)
    det_tile = np.array([f[0] for f in flat], int)
    info_cols = [k for k in ("crossing_id", "visible_fraction", "degradations") if k in gt.columns]
    for t, (tile_id, _, _, _) in enumerate(tiles):
        di = np.flatnonzero(det_tile == t)
        ti = np.flatnonzero(truth_tile == t)
        m = _sub_match(m_all, di, ti)
        dets = [flat[i][1] for i in di]
        det_q = [flat[i][2] for i in di]
        truth_rows = gt.iloc[care_idx[ti]]
        truth_geoms = list(shown.iloc[care_idx[ti]])
        errors += error_rows(tile_id, [d.polygon_world for d in dets], [d.score for d in dets], det_q,
                             truth_geoms, m, scale_m=1.0,
                             truth_info=[{k: _plain(row[k]) for k in info_cols} for _, row in truth_rows.iterrows()])
        n_care, n_tp_img, n_kept = len(ti), m["n_tp"], len(dets)
        n_truth += n_care
        all_scores += [d.score for d in dets]
        all_tp += [bool(x) for x in m["tp"]]
        for i, d in enumerate(dets):
            if not m["tp"][i]:
                continue
            cerrs.append(float(m["center_error_m"][i]))
            row = truth_rows.iloc[m["match"][i]]
            # both rectangles in map coordinates: the y flip of the image frame cancels out
            aerrs.append(float(angle_diff_deg(axis_angle_deg(d.polygon_world)[0],
                                              axis_angle_deg(truth_geoms[m["match"][i]])[0])))
            ref = float(row["crossing_bearing_deg"]) if "crossing_bearing_deg" in gt.columns else float("nan")
            b = flat[di[i]][3]
            if orientation and math.isfinite(ref) and math.isfinite(b):
                oerrs.append(float(angle_diff_deg(b, ref)))
        g = granularity_matches([d.polygon_world for d in dets], truth_geoms, m)
        n_dc = int((dc_tile == t).sum())
        per_image.append({"image": tile_id, "n_truth": n_care, "n_pred": n_kept,
                          "tp": n_tp_img, "fp": n_kept - n_tp_img, "fn": n_care - n_tp_img,
                          "split_parts": g["split_parts"], "merged_truths": g["merged_truths"],
                          "merge_detections": g["merge_detections"],
                          "dont_care_truth": n_dc,
                          "precision": _ratio(n_tp_img, n_kept), "recall": _ratio(n_tp_img, n_care),
                          "mean_iou": _nanmean(m["iou"]) if n_kept else None,
                          "median_center_error_m": _nanmedian(m["center_error_m"]) if n_kept else None})
    report(progress, len(windows), len(windows), "evaluating scene")
    _label_false_positives(errors, truth, crs)
    summary = summarise(per_image, all_scores, all_tp, n_truth, cerrs, oerrs, aerrs)
    if n_truth == 0:
        _warn_without_truth(truth.name, n_pred=len(all_scores),
                            n_dont_care=sum(int(r["dont_care_truth"]) for r in per_image))
    summary.update({"gsd_m": gsd, "classifier": cls is not None, "cls_threshold": cthr if cls is not None else None,
                    "classify_border_cuts": bool(classify_border_cuts) if cls is not None else None,
                    "seconds_per_tile": t_det / max(len(windows), 1), "tile_m": tile_m,
                    "min_visible": min_visible, "detections_on_dont_care_truth": n_ignored,
                    "dont_care_truth": sum(int(r["dont_care_truth"]) for r in per_image),
                    "iou_threshold": iou_threshold, "center_tol_m": center_tol_m,
                    "ortho": str(ortho.resolve()), "truth": str(truth.resolve()),
                    "imagery_fingerprint": imagery_fingerprint({ortho.name: ortho}, kind="ortho")})
    prec, rec, thr = pr_curve(all_scores, all_tp, n_truth)
    return {"summary": summary, "per_image": per_image, "scores": all_scores, "tp": [bool(x) for x in all_tp],
            "pr": {"precision": prec.tolist(), "recall": rec.tolist(), "threshold": thr.tolist()}, "errors": errors,
            "crs": crs.to_wkt()}


def write_report(result: dict, out_dir: str | os.PathLike, *, title: str = "crossing detection") -> dict:
    """Write ``metrics.json``, ``per_image.csv``, ``errors.csv`` and ``pr_curve.png`` into ``out_dir``.

    ``errors.csv`` lists every false positive and missed crossing (:func:`error_rows`; x, y in image
    pixels, or in the ortho's CRS for a scene, where a false positive on a synthetic hard negative of
    the truth file also names its ``negative_kind``); a scene evaluation also writes them as the point layer
    ``errors`` of ``errors.gpkg``, to review over the ortho in QGIS. Returns the paths written.

    Every file is first written to a temporary name beside it; only when all are written are they
    moved into place, so a failed write (full disk, read-only folder) or a Ctrl-C leaves the
    folder's earlier report as it was (no mix of two evaluations) and no temporary file, and a
    failure raises :class:`~zebra_gis.errors.OutputError`.

    Parameters
    ----------
    result : dict
        The result of :func:`evaluate_yolo_folder` or :func:`evaluate_scene` (``summary``, ``pr``,
        ``per_image``, and ``errors`` / ``crs`` when present).
    out_dir : str or os.PathLike
        Folder to write into (created when missing); ``errors.csv`` / ``errors.gpkg`` of an earlier
        evaluation are removed when this one has none.
    title : str, keyword-only
        Title of the PR-curve plot.

    Returns
    -------
    dict of str to str
        Paths written: ``json``, ``csv``, ``png``, and ``errors_csv`` / ``errors_gpkg`` when
        written.

    Raises
    ------
    OutputError
        The folder cannot be created, or a file cannot be written.
    """
    out = Path(out_dir)
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise OutputError(f"cannot create {out}: {exc.strerror}; choose a writable folder") from None
    paths = {"json": out / "metrics.json", "csv": out / "per_image.csv", "png": out / "pr_curve.png"}
    from zebra_gis.export.atomic import write_together

    write_together(_report_files(result, out, paths, title), folder=out)
    # an earlier evaluation's error files in this folder would pass for this one's
    for key, name in (("errors_csv", "errors.csv"), ("errors_gpkg", "errors.gpkg")):
        if key not in paths and (out / name).is_file():
            (out / name).unlink()
            log.info("removed %s of an earlier evaluation (this one has none)", out / name)
    return {k: str(v) for k, v in paths.items()}


def _report_files(result: dict, out: Path, paths: dict, title: str):
    """:func:`write_report`'s files as ``(path, write, errors)`` for
    :func:`~zebra_gis.export.atomic.write_together` (``paths`` gains the error files' entries)."""
    yield paths["json"], lambda t: t.write_text(json.dumps({"summary": result["summary"], "pr": result["pr"]},
                                                           indent=1)), (OSError,)
    rows = result["per_image"]

    def write_csv(t: Path) -> None:
        with open(t, "w", newline="", encoding="utf-8") as f:
            if rows:
                wr = csv.DictWriter(f, fieldnames=list(rows[0].keys()))
                wr.writeheader()
                wr.writerows(rows)

    yield paths["csv"], write_csv, (OSError,)
    errors = result.get("errors")
    if errors is not None:
        paths["errors_csv"] = out / "errors.csv"
        cols = ["image", "kind", "x", "y", "score", "classifier_score", "nearest_m"]
        cols += sorted({k for e in errors for k in e} - set(cols))

        def write_errors(t: Path) -> None:
            with open(t, "w", newline="", encoding="utf-8") as f:
                wr = csv.DictWriter(f, fieldnames=cols)
                wr.writeheader()
                wr.writerows(errors)

        yield paths["errors_csv"], write_errors, (OSError,)
        if result.get("crs"):
            import geopandas as gpd

            paths["errors_gpkg"] = out / "errors.gpkg"
            gdf = gpd.GeoDataFrame([{k: e.get(k) for k in cols if k not in ("x", "y")} for e in errors],
                                   columns=[k for k in cols if k not in ("x", "y")],
                                   geometry=gpd.points_from_xy([e["x"] for e in errors], [e["y"] for e in errors]),
                                   crs=result["crs"])
            yield paths["errors_gpkg"], lambda t: gdf.to_file(t, layer="errors", driver="GPKG"), (OSError, RuntimeError)
    yield paths["png"], lambda t: _write_pr_curve(t, result, title), (OSError,)


def _write_pr_curve(path: Path, result: dict, title: str) -> None:
    """The precision-recall curve of an evaluation as a PNG."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(5, 4), dpi=100)
    pr = result["pr"]
    s = result["summary"]
    ax.plot(pr["recall"], pr["precision"], lw=1.5)
    if s.get("precision") is not None and s.get("recall") is not None:  # (None: 0 / 0, see summarise)
        ax.scatter([s["recall"]], [s["precision"]], color="red", zorder=3, label="operating point")
    ax.set_xlim(0, 1.01)
    ax.set_ylim(0, 1.01)
    ax.set_xlabel("recall")
    ax.set_ylabel("precision")
    ap = s.get("ap50")
    ax.set_title(f"{title}: AP@0.5 = {'n/a' if ap is None else f'{ap:.3f}'}")
    ax.grid(alpha=0.3)
    if ax.get_legend_handles_labels()[0]:
        ax.legend(loc="lower left")
    fig.tight_layout()
    try:
        fig.savefig(path, format="png")
    finally:
        plt.close(fig)

