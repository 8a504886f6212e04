"""Scoring pipeline output against ground truth, and the paper's Fig. 5-style verification report.

The paper (Fig. 5) compares its two verification approaches — the classifier and the
location-wise algorithm — by precision and recall. :func:`verification_sweep` does the same
across thresholds: the classifier probability threshold, and the location search radius (as a
multiple of the road width), plus the combined rule, against a synthetic scene's exact labels or
OSM crossings. :func:`write_verification_report` writes it as CSV + PNG.
"""

from __future__ import annotations

import logging
import os
from pathlib import Path

import geopandas as gpd
import numpy as np
import pandas as pd
import pyproj

from zebra_gis.conflate import NEAR_M
from zebra_gis.errors import flag_values
from zebra_gis.export.atomic import move_into_place
from zebra_gis.geo import angle_diff_undirected, utm_crs_of_data

log = logging.getLogger(__name__)

__all__ = ["OSM_MATCH_DISTANCE_M", "inside_fraction", "match_to_truth", "scene_extent", "score_against_truth",
           "verification_sweep", "write_verification_report"]

#: Centre distance (metres) within which a detection matches an OSM crossing when OSM is the truth
#: (:func:`evaluate_verification` without ``truth``): the conflation's ``near_m``
#: (:func:`zebra_gis.conflate.conflate_with_osm`). OSM crossing nodes are points placed by hand,
#: often 1–3 m off the painted centre (a node on the footway's meeting with the carriageway's centre
#: line, or at one kerb), so the 1.5 m of labelled footprints under-counts them; a point has no
#: area, so the IoU rule never applies to it.
OSM_MATCH_DISTANCE_M = NEAR_M

#: Centre distance (metres) of the matching against labelled footprints (with IoU ≥ 0.3): the
#: rule of :func:`zebra_gis.evaluate.match_detections`.
LABEL_MATCH_DISTANCE_M = 1.5


def match_to_truth(
    pred: gpd.GeoDataFrame,
    truth: gpd.GeoDataFrame,
    *,
    iou_threshold: float = 0.3,
    center_tol_m: float = 1.5,
    score_column: str = "score",
) -> np.ndarray:
    """One-to-one greedy matching by score of two GeoDataFrames in the same metric CRS.

    A prediction matches a truth crossing when their footprints' IoU ≥ ``iou_threshold`` or their
    centres are within ``center_tol_m`` (the rule of :func:`zebra_gis.evaluate.match_detections`,
    applied in metres). Returns, for each prediction (in ``pred`` order), the positional index
    of its truth match or ``-1``.

    Parameters
    ----------
    pred : geopandas.GeoDataFrame
        Predicted footprints (polygons or points), in the same metric CRS as ``truth``.
    truth : geopandas.GeoDataFrame
        Truth footprints or points (OSM crossings), in that CRS.
    iou_threshold : float, keyword-only
        Lowest footprint IoU that matches.
    center_tol_m : float, keyword-only
        Largest centre distance (metres) that matches.
    score_column : str, keyword-only
        Column of ``pred`` ranking the greedy matching (highest first); when the default column
        is absent every prediction scores 1. Another name must be a column.

    Returns
    -------
    numpy.ndarray of int64
        For each prediction, the positional index (``iloc``) of its truth match, or ``-1``.

    Raises
    ------
    OptionError
        ``score_column`` other than the default and not a column of ``pred``.
    """
    from zebra_gis.errors import has_column
    from zebra_gis.evaluate import match_detections

    # (a name given other than the default must be a column: a typo does not rank every prediction 1)
    ranked = has_column(pred, score_column, "the predictions", option="score_column", default="score")
    if len(pred) == 0 or len(truth) == 0:
        return np.full(len(pred), -1, dtype=np.int64)
    scores = pred[score_column].to_numpy(dtype=float) if ranked else np.ones(len(pred))
    res = match_detections(
        list(pred.geometry), scores, list(truth.geometry), gsd=1.0,
        iou_threshold=iou_threshold, center_tol_m=center_tol_m,
    )
    return np.asarray(res["match"], dtype=np.int64)


def inside_fraction(truth: gpd.GeoDataFrame, extent) -> np.ndarray:
    """Fraction of each truth footprint's area inside ``extent`` (a polygon in the truth's CRS).

    Points (OSM crossings) and ``extent=None`` give 1. A synthetic scene's labels describe the
    paint inside the render grid (``visible_fraction``), so a crossing cut by the image edge
    reads as fully visible; multiplied by this fraction it scores like the patches' labels
    (``visible_fraction × inside_fraction``).

    Parameters
    ----------
    truth : geopandas.GeoDataFrame
        Truth footprints (or points).
    extent : shapely Polygon or None
        The image extent in the truth's CRS; ``None``: no extent, every fraction is 1.

    Returns
    -------
    numpy.ndarray of float
        For each truth feature (in order), the share of its area inside ``extent``, in [0, 1]
        (1 for points and other zero-area geometries).
    """
    if extent is None or len(truth) == 0:
        return np.ones(len(truth))
    geoms = truth.geometry
    area = geoms.area.to_numpy(dtype=float)
    inside = geoms.intersection(extent).area.to_numpy(dtype=float)
    return np.where(area > 0, inside / np.where(area > 0, area, 1.0), 1.0)


def clip_to_extent(truth: gpd.GeoDataFrame, extent) -> gpd.GeoDataFrame:
    """``truth`` with each footprint cut by ``extent`` (a polygon in the truth's CRS) reduced to its
    largest part inside, the part a detector can find (as the patches' labels are clipped to the
    patch); footprints wholly outside, points and ``extent=None`` are left as they are."""
    from zebra_gis.geo import largest_polygon

    if extent is None or len(truth) == 0:
        return truth
    geoms = list(truth.geometry)
    for k, g in enumerate(geoms):
        if g is not None and g.geom_type in ("Polygon", "MultiPolygon") and not extent.contains(g):
            geoms[k] = largest_polygon(g.intersection(extent)) or g
    return truth.set_geometry(gpd.GeoSeries(geoms, index=truth.index, crs=truth.crs), crs=truth.crs)


def scene_extent(truth_path: str | os.PathLike):
    """The render extent (a polygon in the labels' CRS) from a ``zebra-gis synth --labels``
    GeoPackage's ``scene`` layer, or ``None`` when it has none.

    Parameters
    ----------
    truth_path : str or os.PathLike
        The labels GeoPackage; its ``scene`` layer's ``extent`` holds ``[x0, y0, x1, y1]`` (a JSON
        string or a sequence).

    Returns
    -------
    shapely Polygon or None
        The extent as a box, or ``None`` when there is no ``scene`` layer or its ``extent`` is
        missing or unreadable.
    """
    import json

    import pyogrio
    import pyogrio.errors
    import shapely

    try:
        if "scene" not in {n for n, _ in pyogrio.list_layers(truth_path)}:
            return None
        sc = pyogrio.read_dataframe(truth_path, layer="scene")
        ext = sc["extent"].iloc[0]
        x0, y0, x1, y1 = (float(v) for v in (json.loads(ext) if isinstance(ext, str) else ext))
    except (KeyError, IndexError, TypeError, ValueError, OSError, pyogrio.errors.DataSourceError):
        return None  # no readable labels file: no scene extent (the caller reads the labels and says why)
    return shapely.box(x0, y0, x1, y1)


#: ``crossing_markings`` values of an OSM crossing that do not say whether it is a zebra: none, or
#: ``yes`` (marked, the stripes not described).
UNDESCRIBED_MARKINGS = ("", "yes")


def osm_truth(osm_crossings: gpd.GeoDataFrame) -> gpd.GeoDataFrame:
    """OSM crossings as the truth of an evaluation: the zebras, and the ones that may be (``maybe``).

    OSM's tags say a crossing is a zebra (``zebra`` True: ``crossing=zebra``, ``crossing_ref=zebra``,
    ``crossing:markings=zebra`` …), or that it has no zebra (``crossing=unmarked|no``, markings
    ``no``, ``lines``, ``dots``, ``surface`` …), or nothing of its paint: a crossing tagged
    ``crossing=traffic_signals`` or ``uncontrolled`` without ``crossing:markings`` (or with
    ``crossing:markings=yes``) is painted as a zebra in much of Europe and not in other places. A
    detection there is neither right nor wrong by OSM: such crossings get ``maybe`` True and are
    don't care (:func:`score_against_truth`, :func:`verification_sweep`); the ones with no zebra
    are left out, so a detection on one is a false positive.

    Parameters
    ----------
    osm_crossings : geopandas.GeoDataFrame
        The ``osm_crossings`` layer (``zebra``, ``crossing``, ``crossing_markings`` columns, as
        :func:`zebra_gis.roads.normalise_crossing` gives them).

    Returns
    -------
    geopandas.GeoDataFrame
        The zebras and the maybes, with a boolean ``maybe`` column.
    """
    zebra = osm_crossings["zebra"].fillna(False).to_numpy(dtype=bool)
    markings = (osm_crossings["crossing_markings"].fillna("").astype(str).str.strip().str.lower()
                if "crossing_markings" in osm_crossings.columns else None)
    kind = (osm_crossings["crossing"].fillna("").astype(str).str.strip().str.lower()
            if "crossing" in osm_crossings.columns else None)
    maybe = ~zebra
    if markings is not None:
        maybe &= markings.isin(UNDESCRIBED_MARKINGS).to_numpy()
    if kind is not None:
        maybe &= ~kind.isin(("no", "unmarked")).to_numpy()
    out = osm_crossings[zebra | maybe].copy()
    out["maybe"] = maybe[zebra | maybe]
    return out


def _twin_ways_dont_care(truth: gpd.GeoDataFrame) -> gpd.GeoDataFrame:
    """``truth`` (OSM crossings from :func:`osm_truth`, in metres) with each crossing way that has
    a zebra crossing node on it made don't care (``maybe``): the two map one crossing (a
    ``highway=crossing`` node on the road and the ``footway=crossing`` way through it, as the
    conflation takes them: :func:`zebra_gis.conflate.conflate_with_osm`), which one detection
    finds once; scored as two, the other was a miss. A zebra way whose node is a maybe (its tags
    say nothing of paint) stays the truth."""
    from zebra_gis.conflate import _twins

    if "osm_type" not in truth.columns or "maybe" not in truth.columns or not len(truth):
        return truth
    twins = _twins(truth)
    maybe = truth["maybe"].fillna(False).to_numpy(dtype=bool).copy()
    is_way = truth["osm_type"].astype(str).to_numpy() == "way"
    for i in np.flatnonzero(is_way & ~maybe):
        if any(not maybe[t] and not is_way[t] for t in twins[i]):
            maybe[i] = True
    out = truth.copy()
    out["maybe"] = maybe
    return out


def _care(truth: gpd.GeoDataFrame, pred: gpd.GeoDataFrame, match: np.ndarray, min_visible: float,
          inside: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Which truth crossings count (visible enough, by their share ``inside`` the image, see
    :func:`inside_fraction`), and which predictions matched one that does not or, unmatched, lie
    mostly inside one (:func:`zebra_gis.evaluate.pieces_of_dont_care`)."""
    from zebra_gis.evaluate import pieces_of_dont_care

    vis = (truth["visible_fraction"].to_numpy(dtype=float) if "visible_fraction" in truth.columns
           else np.ones(len(truth)))
    care = vis * inside >= min_visible
    dont_care = np.array([mi >= 0 and not care[mi] for mi in match], dtype=bool)
    if len(pred) and not care.all():
        dont_care |= pieces_of_dont_care(list(pred.geometry), list(truth.geometry), care, unmatched=match < 0)
    return care, dont_care


def _match_scored(pred: gpd.GeoDataFrame, truth: gpd.GeoDataFrame, *, extent, min_visible: float,
                  iou_threshold: float, center_tol_m: float):
    """Truth cut to ``extent`` (:func:`clip_to_extent`), the :func:`match_to_truth` of ``pred`` to it,
    and :func:`_care`'s masks, visibility scaled by the share inside ``extent``.

    Truth rows with a true ``maybe`` column (OSM crossings whose tags neither say zebra nor rule
    paint out, see :func:`osm_truth`) are not scored: they are left out of the truth returned, and
    a prediction the others leave unmatched that matches one of them is don't care."""
    maybe = None
    if "maybe" in truth.columns:
        is_maybe = truth["maybe"].fillna(False).to_numpy(dtype=bool)
        maybe, truth = truth[is_maybe], truth[~is_maybe]
    inside = inside_fraction(truth, extent)
    truth = clip_to_extent(truth, extent)
    m = match_to_truth(pred, truth, iou_threshold=iou_threshold, center_tol_m=center_tol_m)
    care, dont_care = _care(truth, pred, m, min_visible, inside)
    if maybe is not None and len(maybe) and len(pred):
        free = np.flatnonzero(m < 0)
        mm = match_to_truth(pred.iloc[free], maybe, iou_threshold=iou_threshold, center_tol_m=center_tol_m)
        dont_care[free[mm >= 0]] = True
    return truth, m, care, dont_care


def _metric(gdf: gpd.GeoDataFrame, crs, what: str) -> gpd.GeoDataFrame:
    """``gdf`` in the metric ``crs`` the scores are measured in (a reprojection is logged).

    Raises
    ------
    InputTypeError
        ``gdf`` is not a GeoDataFrame.
    CRSError
        ``gdf`` has no CRS, or ``crs`` is not in ground metres there (degrees, feet, Web
        Mercator away from the equator): a 1.5 m tolerance would be taken in its units.
    """
    from zebra_gis.errors import CRSError, check_geodataframe
    from zebra_gis.geo import metric_problem

    check_geodataframe(gdf, what)
    if gdf.crs is None:
        raise CRSError(f"{what} has no CRS; set one (gdf.set_crs(...)) before scoring")
    crs = pyproj.CRS.from_user_input(crs)
    out = gdf
    if pyproj.CRS.from_user_input(gdf.crs) != crs:
        log.info("scoring %s in %s (reprojected from %s)", what, crs.name, gdf.crs.name)
        out = gdf.to_crs(crs)
    problem = metric_problem(crs, out if len(out) else None)
    if problem is not None:
        raise CRSError(f"cannot score in {problem}: distances must be ground metres; pass the UTM zone of the "
                       "area as crs (e.g. gdf.estimate_utm_crs())")
    return out


def score_against_truth(
    footprints: gpd.GeoDataFrame,
    truth: gpd.GeoDataFrame,
    *,
    crs,
    verified_only: bool = True,
    iou_threshold: float = 0.3,
    center_tol_m: float = 1.5,
    min_visible: float = 0.2,
    extent=None,
) -> dict[str, float]:
    """Precision/recall/F1, centre and bearing errors of (verified) detections vs truth.

    Truth crossings with less than ``min_visible`` of their paint visible (column
    ``visible_fraction`` of synthetic labels: worn away, hidden under vehicles or trees) are
    *don't care*: finding one is not a false positive, missing one is not a false negative.

    Parameters
    ----------
    footprints : geopandas.GeoDataFrame
        The ``crossing_footprints`` layer (``verified``, ``score``, ``crossing_bearing_deg``).
        With a ``band_measured`` column (the ``crossings`` layer's), the largest bearing error
        is also given apart for the detections whose walking direction was checked against the
        painted band and for the others (``n_band_measured``, ``n_band_not_measured``,
        ``bearing_err_max_band_measured_deg``, ``bearing_err_max_band_not_measured_deg``);
        with ``footprint_diff_deg`` too, how many of the others it flags (over
        :data:`zebra_gis.pipeline.FOOTPRINT_DIFF_FLAG_DEG`: likely off,
        ``n_band_not_measured_flagged``) and the largest error of those it does not
        (``bearing_err_max_band_not_measured_unflagged_deg``).
    truth : geopandas.GeoDataFrame
        Truth footprints with ``crossing_bearing_deg`` (a synthetic scene's ``crossings`` layer).
    crs : CRS-like
        The metric CRS to compare in (both inputs are reprojected to it).
    verified_only : bool
        Score only the detections with ``verified`` true (default); False scores all of them
        (the detector and classifier before the decision).
    iou_threshold, center_tol_m : float
        Matching rule of :func:`zebra_gis.evaluate.match_detections`: polygon IoU ≥
        ``iou_threshold`` or centres within ``center_tol_m`` metres, one to one.
    min_visible : float
        Truth less visible than this is don't care. 0.2 by default, as ``zebra-gis evaluate``
        (``--min-visible``) and ``zebra-gis demo`` (until the thirty-seventh session 0.3 here and
        in the demo, which scored 94 of the sample's truths where ``evaluate --detections`` on
        its output scored 101).
    extent : shapely Polygon, optional
        The image extent in ``crs``: a truth footprint's visible fraction is scaled by the share
        of it inside (see :func:`inside_fraction`).
    """
    fp = _metric(footprints, crs, "the detections")
    tr = _metric(truth, crs, "the truth")
    if verified_only and "verified" in fp:
        fp = fp[flag_values(fp, "verified", "the detections")]  # (astype(bool) took a NULL for True)
    tr, m, care, ignored = _match_scored(fp, tr, extent=extent, min_visible=min_visible,
                                         iou_threshold=iou_threshold, center_tol_m=center_tol_m)
    m = np.where(ignored, -2, m)  # -2: matched a don't-care crossing
    tp = int((m >= 0).sum())
    n_pred, n_truth = len(fp) - int(ignored.sum()), int(care.sum())
    prec = tp / n_pred if n_pred else float("nan")
    rec = tp / n_truth if n_truth else float("nan")
    f1 = 2 * prec * rec / (prec + rec) if tp else 0.0
    ce = be = np.array([])
    measured = np.zeros(0, dtype=bool)
    flagged = None  # band not measured and far from the detector box's axis: likely off
    if tp:
        sel = np.flatnonzero(m >= 0)
        ce = np.array(
            [fp.geometry.iloc[i].centroid.distance(tr.geometry.iloc[m[i]].centroid) for i in sel]
        )
        if "crossing_bearing_deg" in fp and "crossing_bearing_deg" in tr:
            be = angle_diff_undirected(
                fp["crossing_bearing_deg"].to_numpy(dtype=float)[sel],
                tr["crossing_bearing_deg"].to_numpy(dtype=float)[m[sel]],
            )
            if "band_measured" in fp:
                measured = fp["band_measured"].fillna(False).to_numpy(dtype=bool)[sel][np.isfinite(be)]
            if "footprint_diff_deg" in fp:  # the walking bearing against the detector box's axis
                from zebra_gis.pipeline import FOOTPRINT_DIFF_FLAG_DEG

                diff = fp["footprint_diff_deg"].to_numpy(dtype=float)[sel][np.isfinite(be)]
                flagged = diff > FOOTPRINT_DIFF_FLAG_DEG
            be = be[np.isfinite(be)]
    def _q(a, f):
        return float(f(a)) if len(a) else float("nan")

    band = {}
    if "band_measured" in fp:  # the walking direction checked against the painted band, or not
        band = {"n_band_measured": int(measured.sum()), "n_band_not_measured": int((~measured).sum()),
                "bearing_err_max_band_measured_deg": _q(be[measured], np.max),
                "bearing_err_max_band_not_measured_deg": _q(be[~measured], np.max)}
        if "footprint_diff_deg" in fp:
            f = (~measured & flagged) if flagged is not None else np.zeros(0, dtype=bool)
            band.update({"n_band_not_measured_flagged": int(f.sum()),
                         "bearing_err_max_band_not_measured_unflagged_deg": _q(be[~measured & ~f], np.max)})
    return {
        "n_pred": n_pred,
        "n_truth": n_truth,
        "n_dont_care": int((~care).sum()),
        "tp": tp,
        "fp": n_pred - tp,
        "fn": n_truth - tp,
        "precision": prec,
        "recall": rec,
        "f1": f1,
        "center_err_median_m": _q(ce, np.median),
        "center_err_p95_m": _q(ce, lambda a: np.percentile(a, 95)),
        "bearing_err_median_deg": _q(be, np.median),
        "bearing_err_p95_deg": _q(be, lambda a: np.percentile(a, 95)),
        "bearing_err_max_deg": _q(be, np.max),
        **band,
    }


def verification_sweep(
    detections: gpd.GeoDataFrame,
    truth: gpd.GeoDataFrame,
    *,
    blocks: gpd.GeoDataFrame,
    roads: gpd.GeoDataFrame,
    cls_thresholds=None,
    width_factors=(0.25, 0.5, 0.75, 1.0, 1.25, 1.5, 2.0, 3.0),
    iou_threshold: float = 0.3,
    center_tol_m: float = 1.5,
    min_visible: float = 0.2,
    extent=None,
    data_extent=None,
) -> pd.DataFrame:
    """Precision and recall of each verification approach across its threshold.

    Parameters
    ----------
    detections : geopandas.GeoDataFrame
        *All* detections (the ``crossing_footprints`` or ``crossings`` layer, rejected ones
        included) with ``score`` and ``cls_score``.
    truth : geopandas.GeoDataFrame
        Ground-truth crossings (synthetic labels, or OSM crossings as points).
    blocks, roads : geopandas.GeoDataFrame
        The road model's layers (metric CRS) for the location check.
    cls_thresholds : sequence of float, optional
        Classifier probability thresholds swept for the ``classifier`` and ``both`` rows
        (default: 0.05 to 0.95 in steps of 0.05).
    width_factors : sequence of float
        Values of :func:`zebra_gis.verify.verify_location`'s ``width_factor`` swept for the
        ``location`` and ``location_paper`` rows; the ``both`` rows use 1.0.
    iou_threshold, center_tol_m : float
        Matching rule (see :func:`score_against_truth`).
    min_visible : float
        Truth crossings less visible than this are don't care (see :func:`score_against_truth`).
    extent : shapely Polygon, optional
        The image extent in the blocks' CRS (see :func:`inside_fraction`).
    data_extent : shapely Polygon, optional
        The area the street data covers, in the blocks' CRS, for the location check
        (``verify_location``'s ``extent``: ``data_edge``); the run's ``osm_data_extent``.

    Returns
    -------
    pandas.DataFrame
        Rows ``method`` ∈ {none, classifier, location, location_paper, both}, ``threshold``,
        ``accepted``, ``tp``,
        ``precision``, ``recall``, ``f1`` and ``n_truth`` (the truth crossings scored: those visible
        enough).
    """
    from zebra_gis.verify import verify_location

    crs = blocks.crs
    det = _metric(detections, crs, "the detections").reset_index(drop=True)
    tr = _metric(truth, crs, "the truth")
    tr, m, care, dont_care = _match_scored(det, tr, extent=extent, min_visible=min_visible,
                                           iou_threshold=iou_threshold, center_tol_m=center_tol_m)
    is_tp = (m >= 0) & ~dont_care
    n_truth = int(care.sum())
    cls = det["cls_score"].to_numpy(dtype=float)
    rows = []

    def add(method, thr, acc):
        acc = acc & ~dont_care
        a = int(acc.sum())
        tp = int((acc & is_tp).sum())
        p = tp / a if a else float("nan")
        r = tp / n_truth if n_truth else float("nan")
        f1 = 2 * p * r / (p + r) if tp else 0.0
        rows.append({"method": method, "threshold": float(thr), "accepted": a, "tp": tp,
                     "precision": p, "recall": r, "f1": f1, "n_truth": n_truth})

    add("none", 0.0, np.ones(len(det), dtype=bool))
    if cls_thresholds is None:
        cls_thresholds = np.round(np.linspace(0.05, 0.95, 19), 3)
    for t in cls_thresholds:
        add("classifier", t, cls >= t)
    loc_default = None
    for wf in width_factors:
        loc = verify_location(det, blocks=blocks, roads=roads, width_factor=float(wf),
                              extent=data_extent)["loc_valid"].to_numpy(dtype=bool)
        add("location", wf, loc)
        paper = verify_location(det, blocks=blocks, roads=roads, width_factor=float(wf), rule="paper")
        add("location_paper", wf, paper["loc_valid"].to_numpy(dtype=bool))
        if wf == 1.0:
            loc_default = loc
    if loc_default is None:
        loc_default = verify_location(det, blocks=blocks, roads=roads,
                                      extent=data_extent)["loc_valid"].to_numpy(dtype=bool)
    for t in cls_thresholds:
        add("both", t, (cls >= t) & loc_default)
    return pd.DataFrame(rows)


def write_verification_report(sweep: pd.DataFrame, out_dir: str | os.PathLike, *, title: str = "") -> dict[str, Path]:
    """Write ``verification.csv`` and ``verification.png`` (P and R vs threshold, like Fig. 5).

    Parameters
    ----------
    sweep : pandas.DataFrame
        The table of :func:`verification_sweep` (``method``, ``threshold``, ``precision``,
        ``recall``, ...).
    out_dir : str or os.PathLike
        Folder to write into (created when missing); existing files are replaced.
    title : str, keyword-only
        Figure title; empty: none.

    Returns
    -------
    dict of str to pathlib.Path
        ``csv`` and ``png``: the files written.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    csv = out / "verification.csv"
    tmp = csv.with_suffix(".csv.tmp")
    sweep.to_csv(tmp, index=False)
    move_into_place(tmp, csv, option="the verification CSV")  # (Windows: a clear error while it is open)
    fig, axes = plt.subplots(1, 3, figsize=(13, 4), constrained_layout=True)
    base = sweep[sweep.method == "none"].iloc[0] if (sweep.method == "none").any() else None
    for ax, method, xlabel in (
        (axes[0], "classifier", "classifier probability threshold"),
        (axes[1], "location", "search radius / road width"),
        (axes[2], "both", "classifier threshold (with location check)"),
    ):
        d = sweep[sweep.method == method]
        ax.plot(d.threshold, d.precision, "o-", label="precision")
        ax.plot(d.threshold, d.recall, "s-", label="recall")
        if method == "location" and (sweep.method == "location_paper").any():
            d2 = sweep[sweep.method == "location_paper"]
            ax.plot(d2.threshold, d2.precision, "o--", color="C0", alpha=0.6, label="precision, Algorithm 1 only")
            ax.plot(d2.threshold, d2.recall, "s--", color="C1", alpha=0.6, label="recall, Algorithm 1 only")
            ax.legend(loc="lower right", fontsize=7)
        if base is not None:
            ax.axhline(base.precision, color="grey", ls=":", label="precision, no verification")
        ax.set_xlabel(xlabel)
        ax.set_ylim(0, 1.02)
        ax.grid(alpha=0.3)
        ax.set_title(method)
    axes[0].set_ylabel("precision / recall")
    axes[0].legend(loc="lower left")
    if title:
        fig.suptitle(title)
    png = out / "verification.png"
    tmp_png = out / "verification.tmp.png"
    fig.savefig(tmp_png, dpi=110)
    plt.close(fig)
    move_into_place(tmp_png, png, option="the verification plot")
    return {"csv": csv, "png": png}


def evaluate_verification(
    detections_gpkg: str | os.PathLike,
    out_dir: str | os.PathLike,
    *,
    truth: str | os.PathLike | None = None,
    truth_layer: str = "crossings",
    min_visible: float = 0.2,
    match_distance_m: float | None = None,
) -> dict:
    """The Fig. 5-style report for a ``zebra-gis detect`` GeoPackage.

    Labelled footprints (``truth``) match a detection at IoU ≥ 0.3 or centres within 1.5 m
    (:data:`LABEL_MATCH_DISTANCE_M`, the rule of ``zebra-gis evaluate``); OSM crossings (no
    ``truth``), hand-placed points, at centres within ``match_distance_m`` (default
    :data:`OSM_MATCH_DISTANCE_M`, 5 m: the conflation's radius; until the thirty-eighth session
    1.5 m). The sample scene paints its crossings on the OSM nodes, so there it changes nothing
    (the demo's output: 64 of the 100 verified detections within 1 m of an OSM zebra node, none
    between 1 and 10 m); a node mapped by hand 1–3 m off the paint was a false positive and a miss.

    Parameters
    ----------
    detections_gpkg : path
        Output of ``zebra-gis detect`` (layers ``crossing_footprints``, ``blocks``, ``roads``,
        ``osm_crossings``, ``run_info``).
    out_dir : path
        Folder for ``verification.csv``, ``verification.png`` and ``metrics.json``.
    truth : path, optional
        A labels GeoPackage (a synthetic scene's ``crossings`` footprints; the render extent in
        its ``scene`` layer scales each visible fraction by the share inside the image, see
        :func:`inside_fraction`). Without it, the OSM crossings of the detection GeoPackage
        that a chip looked at (``status`` not ``not_imaged``; ``zebra=True`` when any, else all)
        are the truth.
    truth_layer : str, keyword-only
        Layer of ``truth`` holding the footprints (default ``crossings``).
    min_visible : float, keyword-only
        Synthetic truth crossings showing less of their paint (``visible_fraction``) are don't
        care (see :func:`score_against_truth`); truth without that column counts whole. 0.2 by
        default, as ``zebra-gis evaluate --detections`` (until the thirty-seventh session 0.3:
        the sample scored 94 truths here and 101 on the command line).
    match_distance_m : float, optional, keyword-only
        Centre distance (metres, 0.1 to 50: :data:`zebra_gis.ranges.MATCH_DISTANCE_M`) within which
        a detection matches an OSM crossing; ``None``:
        :data:`OSM_MATCH_DISTANCE_M`. Only for OSM truth: labelled footprints keep the 1.5 m rule.

    Returns
    -------
    dict
        ``csv``, ``png``, ``json`` paths and ``truth`` (what was used), ``match_distance_m`` (the
        centre distance matched within), ``n_truth`` (all truth
        features), ``osm_not_imaged`` (OSM crossings left out of an OSM truth as ``not_imaged``;
        0 with ``truth``), ``n_detections``, ``min_visible``, the ``sweep`` table and ``as_run``: the run's
        own ``verified`` decision scored by :func:`score_against_truth` (counts, precision,
        recall, F1, centre and bearing errors; also in ``metrics.json``).

    Raises
    ------
    OptionError
        ``match_distance_m`` is given with ``truth``, or is not a number from 0.1 to 50
        (:data:`zebra_gis.ranges.MATCH_DISTANCE_M`, the command line's range).
    """
    from zebra_gis.errors import InputFileNotFoundError, OptionError
    from zebra_gis.ranges import MATCH_DISTANCE_M

    if match_distance_m is not None:
        if truth is not None:
            raise OptionError(f"match_distance_m={match_distance_m!r} (--match-distance) applies to OSM truth only: "
                              f"labelled footprints (--truth) match at IoU >= 0.3 or centres within "
                              f"{LABEL_MATCH_DISTANCE_M:g} m; leave it out, or leave out --truth")
        match_distance_m = MATCH_DISTANCE_M.check(match_distance_m, option="--match-distance")
    from zebra_gis.export.gpkg import gpkg_layers, read_gpkg_layer

    p = Path(detections_gpkg)
    if not p.exists():
        raise InputFileNotFoundError(f"{p} does not exist; run `zebra-gis detect ... --out {p.name}` first")
    what = "a zebra-gis detect output (.gpkg)"
    layers = gpkg_layers(p, expected=what)
    missing = {"crossing_footprints", "blocks", "roads"} - layers
    if missing:
        from zebra_gis.errors import CorruptFileError

        raise CorruptFileError(f"{p.name} lacks layers {sorted(missing)}; is it a zebra-gis detect output?")
    info = {}
    if "run_info" in layers:
        ri = read_gpkg_layer(p, "run_info", expected=what)
        info = dict(zip(ri["key"], ri["value"], strict=False))
    det = read_gpkg_layer(p, "crossing_footprints", expected=what)
    blocks = read_gpkg_layer(p, "blocks", expected=what)
    metric = info.get("metric_crs")
    if not metric:
        where = det if len(det) else blocks  # an output without detections still has blocks
        if not len(where):
            from zebra_gis.errors import EmptyAreaError

            raise EmptyAreaError(f"{p.name} has neither detections nor blocks: nothing to score")
        metric = utm_crs_of_data(where)  # (across the antimeridian too)
    blocks = blocks.to_crs(metric)
    roads = read_gpkg_layer(p, "roads", expected=what).to_crs(metric)
    extent = None
    not_imaged = n_maybe = 0
    if truth is not None:
        tr = read_gpkg_layer(truth, truth_layer, expected="a labels GeoPackage (zebra-gis synth --labels)")
        used = f"{Path(truth).name}:{truth_layer}"
        ext = scene_extent(truth)
        if ext is not None and tr.crs is not None:
            # the render extent is in the labels' CRS: take it to the metric CRS with them
            extent = gpd.GeoSeries([ext], crs=tr.crs).to_crs(metric).iloc[0]
    else:
        tr = read_gpkg_layer(p, "osm_crossings", expected=what)
        if "status" in tr.columns:
            # the layer covers the OSM clip (the imagery grown by the OSM margin): what no chip
            # looked at cannot be found, and as misses it made the recall of a district's
            # orthophoto that of the whole clip (0.067 instead of 0.45 on a corner of the sample)
            imaged = tr["status"].astype(str) != "not_imaged"
            not_imaged = int((~imaged).sum())
            tr = tr[imaged.to_numpy()]
        if "zebra" in tr.columns and tr["zebra"].astype(bool).any():
            tr = osm_truth(tr)
            used = "OSM zebra crossings"
        else:
            # no crossing says zebra (Helsinki tags none): every crossing that may be painted is
            # the truth, those whose tags rule paint out (unmarked, other markings) are left out
            if "zebra" in tr.columns:
                tr = osm_truth(tr)
                tr = tr.assign(maybe=False)
            used = "OSM crossings"
    # OSM crossings are hand-placed points: matched by the centre distance, the conflation's radius
    tol = (LABEL_MATCH_DISTANCE_M if truth is not None
           else OSM_MATCH_DISTANCE_M if match_distance_m is None else float(match_distance_m))
    tr = tr.to_crs(metric)
    if truth is None and "maybe" in tr.columns:
        tr = _twin_ways_dont_care(tr)  # a node and a crossing way through it: one crossing
        n_maybe = int(tr["maybe"].sum())  # (osm_truth's maybes and these ways)
    data_extent = None
    de = info.get("osm_data_extent")  # JSON text in the GeoPackage; NULL (None / NaN) when none
    if isinstance(de, str) and de.strip() not in ("", "null"):
        import json

        de = json.loads(de)
    if isinstance(de, list | tuple) and len(de) == 4:
        from zebra_gis.roads import extent_polygon

        # the extent the run's location check knew (its data_edge crossings)
        data_extent = extent_polygon(de, metric)
    sweep = verification_sweep(det.to_crs(metric), tr, blocks=blocks, roads=roads, min_visible=float(min_visible),
                               extent=extent, data_extent=data_extent, center_tol_m=tol)
    if int(len(tr)) - n_maybe == 0:
        from zebra_gis.evaluate import _warn_without_truth

        _warn_without_truth(used, n_pred=int(len(det)), empty="an empty truth layer: a scene without crossings; "
                            "the run's verified decision is not scored (as_run empty)" if truth is not None
                            else "no OSM crossing a chip looked at", zeros="precision 0, F1 0 at every threshold")
    files = write_verification_report(sweep, out_dir, title=f"verification vs {used}")
    # the run's own decision (its `verified` column): counts, centre and bearing errors
    as_run = score_against_truth(det, tr, crs=metric, verified_only=True, min_visible=float(min_visible),
                                 extent=extent, center_tol_m=tol) if len(tr) else {}
    import json

    from zebra_gis.export.atomic import write_atomically

    report = {"detections": str(p), "truth": used, "match_distance_m": tol, "n_truth": int(len(tr)) - n_maybe,
              "osm_maybe": n_maybe, "n_detections": int(len(det)),
              "min_visible": float(min_visible), "osm_not_imaged": not_imaged, "as_run": {k: (None if isinstance(v, float) and not np.isfinite(v)
                                                                else v) for k, v in as_run.items()}}
    files["json"] = write_atomically(Path(out_dir) / "metrics.json",
                                     lambda t: t.write_text(json.dumps(report, indent=2), encoding="utf-8"))
    return {**files, "truth": used, "match_distance_m": tol, "n_truth": int(len(tr)) - n_maybe, "osm_maybe": n_maybe,
            "n_detections": int(len(det)),
            "min_visible": float(min_visible), "osm_not_imaged": not_imaged, "sweep": sweep, "as_run": as_run}
