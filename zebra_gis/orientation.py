"""Orientation of zebra crossings: image-frame angle estimation and geographic bearings.

Two estimators are offered by :func:`estimate_orientation`:

``method="linescan"``
    The paper's method, implemented as described: grayscale → K-means (k = 2, solved exactly)
    binarisation, the bright cluster being paint → a line through the crossing centre rotated from
    0° to 179° in 1° steps; for each angle the number ``S`` of paint runs the line crosses and the
    paint length ``L`` on it; the lexicographic minimum of ``(S, L)`` is the fitted line, which
    runs along a stripe (the traffic direction); the walking direction is that line + 90°.
    Exact ties (several angles with the same minimal ``(S, L)``) are resolved by the centre of the
    longest circular run of tied angles (the paper does not say; this is the symmetric choice).

``method="default"``
    A sub-degree estimator: local contrast normalisation (divide by a local standard deviation,
    which removes fading, complete and partial shadow), a coarse angle from the energy of the 2-D
    Fourier spectrum in the band of zebra stripe periods, then a fine angle maximising the
    contrast (explained variance) of the projection profile across the stripes, with golden-section
    search and Tukey re-weighting of pixels the 1-D stripe model does not explain (vehicles,
    pedestrians, other markings). It also measures the stripe count, the stripe period (Fourier
    peak of the profile), the walking length and the stripe length.

Naming (see ``docs/orientation.md``): ``stripe_angle_deg`` is the direction of each stripe's long
axis, which is the traffic direction; ``crossing_angle_deg`` is the walking direction: the
direction of the painted band through the stripe centres, perpendicular to the stripes except on a
diagonal (skewed) crossing, where the default estimator measures the band (``skew_deg``; the
paper's line scan cannot see skew). Stripes are repeated side by side *along* the walking direction, so the
painted length along it is about ``stripe_count × period`` (the kerb-to-kerb distance is longer by
the unpainted margins at the kerbs: see the pipeline's ``crossing_links``) and the crossing's width
(of the walking band) is the stripe length.

Angles in the image frame are degrees clockwise from image-up in ``[0, 180)``; pixel coordinates
are ``(col, row)`` with the origin at the top-left corner of the top-left pixel.
:func:`image_angle_to_bearing` / :func:`bearing_to_image_angle` convert to and from geographic
bearings (clockwise from true north) for any affine transform and CRS, and
:func:`orient_crossings` adds orientation attributes to a crossing layer.
"""

from __future__ import annotations

import logging
import math
import os
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, TypeGuard

if TYPE_CHECKING:
    import geopandas as gpd

import cv2
import numpy as np
import shapely
from affine import Affine
from pyproj import CRS, Geod, Transformer

from zebra_gis.errors import (
    LINES,
    CRSError,
    EmptyAreaError,
    ImageryError,
    InputTypeError,
    OptionError,
    check_geodataframe,
    check_number,
)
from zebra_gis.geo import angle_diff_undirected, grid_to_true_bearing, road_bearing_at
from zebra_gis.imagery.chip import Chip
from zebra_gis.progress import ProgressCallback, report

log = logging.getLogger(__name__)

__all__ = [
    "OrientationResult",
    "estimate_orientation",
    "orient_in_chip",
    "OrientationWindow",
    "orientation_window",
    "orient_window",
    "image_angle_to_bearing",
    "bearing_to_image_angle",
    "orient_crossings",
    "METHODS",
]

METHODS = ("default", "linescan")


def check_method(method: object) -> str:
    """``method`` when it is one of :data:`METHODS`, else an :class:`OptionError` naming them."""
    if method not in METHODS:
        raise OptionError(f"unknown orientation method {method!r}; use one of {', '.join(METHODS)}")
    return str(method)


#: Plausible zebra stripe periods (stripe + gap) in metres, used to find the stripe spectrum.
PERIOD_BAND_M = (0.6, 2.4)

_GEOD = Geod(ellps="WGS84")


@dataclass(frozen=True)
class OrientationResult:
    """Orientation of one crossing in the image frame.

    Attributes
    ----------
    stripe_angle_deg : float
        Direction of the stripes' long axis (= traffic direction), degrees clockwise from
        image-up in ``[0, 180)``; NaN when nothing was found.
    crossing_angle_deg : float
        Walking direction in ``[0, 180)``: the direction of the painted band (the line through
        the stripe centres). Perpendicular to the stripes on an ordinary crossing; on a diagonal
        (skewed) crossing it differs from the perpendicular by ``skew_deg``.
    confidence : float
        ``0..1``; below ~0.3 the angle should not be trusted.
    stripe_count : int
        Number of stripes across the crossing: those found, and up to two hidden between two found
        ones (whole periods apart: under a shadow or a vehicle).
    stripe_period_m : float
        Stripe + gap repetition distance in metres.
    crossing_length_m : float
        Extent of the stripe pattern along the walking direction (the painted length; the
        unpainted margins at the kerbs are not in it).
    crossing_width_m : float
        Extent along the traffic direction (the stripe length, i.e. the width of the walking band).
    method : str
        ``"default"`` or ``"linescan"``.
    skew_deg : float
        Image-frame skew of the walking direction relative to the stripes' perpendicular,
        ``crossing_angle_deg − (stripe_angle_deg + 90)`` wrapped to ``(-90, 90]`` (positive =
        clockwise). Exactly 0 when the band direction is not measurably skewed (fewer than three
        stripes, a poor fit, or ``|skew| < 1.5°`` / within noise) and always 0 for
        ``"linescan"``, which cannot see skew; NaN when nothing was found.
    band_measured : bool
        True when the walking direction was checked against the painted band (the line through
        the stripe centres): a skew was measured, or the band was seen to be straight (a skew of
        8° or more ruled out). False when it could not be (too few whole stripes visible: ends
        hidden by a vehicle, a tree or the footprint edge, or fewer than three stripes; always
        for ``"linescan"``): ``crossing_angle_deg`` is then the stripes' perpendicular, which on a
        diagonal crossing is off by its skew, whatever ``confidence`` (the stripe angle's) says.
    """

    stripe_angle_deg: float
    crossing_angle_deg: float
    confidence: float
    stripe_count: int
    stripe_period_m: float
    crossing_length_m: float
    crossing_width_m: float
    method: str
    skew_deg: float = 0.0
    band_measured: bool = False

    @property
    def ok(self) -> bool:
        """True when an angle was found."""
        return bool(np.isfinite(self.stripe_angle_deg))


# --------------------------------------------------------------------------------------------
# small geometry helpers


def _direction(angle_deg: float) -> tuple[float, float]:
    """Unit vector (dcol, drow) of an image-frame angle (clockwise from image-up)."""
    t = math.radians(angle_deg)
    return math.sin(t), -math.cos(t)


def _angle_of(dcol: float, drow: float) -> float:
    """Image-frame undirected angle in [0, 180) of a (dcol, drow) vector."""
    return _undirected(math.degrees(math.atan2(dcol, -drow)))


def _undirected(a: float) -> float:
    a = float(a) % 180.0
    return 0.0 if a >= 180.0 - 1e-12 else a


def _signed_half(a: float) -> float:
    """Wrap an undirected angle difference into (-90, 90]."""
    a = (float(a) + 90.0) % 180.0 - 90.0
    return 90.0 if a <= -90.0 + 1e-12 else a


def skew_to_road_deg(walk_bearing_deg: float, road_bearing_deg: float) -> float:
    """Walking bearing relative to the road's perpendicular, in (-90, 90] (NaN if either is NaN).

    0 for a crossing straight across the road; the diagonal crossings of the paper's Fig. 6 are
    skewed by up to ±35°.
    """
    if not (np.isfinite(walk_bearing_deg) and np.isfinite(road_bearing_deg)):
        return float("nan")
    return _signed_half(walk_bearing_deg - (road_bearing_deg + 90.0))


def _nan_result(method: str) -> OrientationResult:
    nan = float("nan")
    return OrientationResult(nan, nan, 0.0, 0, nan, nan, nan, method, nan)


# --------------------------------------------------------------------------------------------
# input preparation


@dataclass
class _Prepared:
    gray: np.ndarray  # float32 (H, W)
    gsd: float
    cx: float
    cy: float
    mask: np.ndarray | None  # bool (H, W), None = whole crop
    footprint_given: bool
    valid: np.ndarray | None = None  # bool (H, W): pixels with data; None = all


#: Margin (metres) kept around a footprint's bounding box: the default estimator's window dilates
#: the footprint by 0.4 m and its contrast normalisation is confined to that window.
_FOOTPRINT_MARGIN_M = 1.5


def _rasterize(footprint: Any, shape: tuple[int, int]) -> np.ndarray:
    from rasterio.features import rasterize

    if footprint is None or footprint.is_empty:
        return np.zeros(shape, bool)
    m = rasterize([(footprint, 1)], out_shape=shape, transform=Affine.identity(), fill=0,
                  dtype="uint8")
    if not m.any():  # a sliver: take every pixel it touches
        m = rasterize([(footprint, 1)], out_shape=shape, transform=Affine.identity(), fill=0,
                      dtype="uint8", all_touched=True)
    return m.astype(bool)


#: Least standard deviation (grey levels) of the analysed pixels for any stripe to be measured:
#: below it the window is blank (white, black, flat grey) and the estimators would report the
#: angle of their own noise (the default one gave 79.5° on an all-white crop).
_MIN_CONTRAST = 2.0


def _has_contrast(p: _Prepared) -> bool:
    g = p.gray if p.mask is None else p.gray[p.mask]
    return g.size >= 16 and float(np.std(g)) >= _MIN_CONTRAST


@dataclass(frozen=True)
class OrientationWindow:
    """The pixels the orientation of one crossing is measured on, cut from its image.

    Made by :func:`orientation_window`; measured by :func:`orient_window`. A window holds only
    the footprint's box (plus the estimators' margin) in grey, so many can be kept while the
    duplicates among detections are merged, and only the kept ones measured.

    Attributes
    ----------
    gray : numpy.ndarray
        ``uint8`` ``(h, w)`` grey levels.
    valid : numpy.ndarray or None
        Boolean ``(h, w)``: pixels with data; ``None`` when all have.
    footprint : shapely geometry or None
        The footprint in window pixels.
    cx, cy : float
        The crossing's centre in window pixels.
    gsd : float
        Metres per pixel.
    origin : (int, int)
        ``(col, row)`` of the window's top-left pixel in the image it was cut from.
    """

    gray: np.ndarray
    valid: np.ndarray | None
    footprint: Any
    cx: float
    cy: float
    gsd: float
    origin: tuple[int, int]


def orientation_window(
    image: np.ndarray | Chip,
    *,
    gsd: float | None = None,
    center: tuple[float, float] | None = None,
    footprint: Any = None,
    crop_m: float | None = None,
) -> OrientationWindow:
    """Cut the window :func:`estimate_orientation` measures (same arguments); see :func:`orient_window`.

    The window is the image (or the ``crop_m`` square), narrowed to the footprint's bounding box
    plus a 1.5 m margin when a footprint is given, converted to grey.

    Parameters
    ----------
    image : numpy.ndarray or Chip
        ``uint8`` ``(H, W, 3)`` RGB or ``(H, W)`` grey array, or a :class:`Chip` (its ``gsd`` and
        ``valid`` mask are used); a fourth (alpha) channel is ignored. At least 4 × 4 px.
    gsd : float, optional, keyword-only
        Metres per pixel; required for arrays; for a chip, omit it or give the chip's own.
    center : (float, float), optional, keyword-only
        Crossing centre ``(col, row)`` in pixels, inside the image; default the footprint's
        centroid, else the image centre.
    footprint : shapely geometry, optional, keyword-only
        Polygon in pixel coordinates of ``image`` restricting the analysis (a detection box or
        mask outline); ``None`` or empty: no restriction.
    crop_m : float, optional, keyword-only
        Keep only a square of this side (metres) around ``center``; ``None``: the whole image.

    Returns
    -------
    OrientationWindow
        The grey pixels, valid mask, footprint and centre in window pixels, and the window's origin
        in ``image``.

    Raises
    ------
    OptionError
        ``gsd`` missing, not positive or disagreeing with the chip's; an image that is not a
        ``uint8`` ``(H, W)``, ``(H, W, 3)`` or ``(H, W, 4)`` array or is under 4 px a side; a footprint with a
        non-finite vertex; ``center`` outside the image; ``crop_m`` not positive or its square under
        4 px.
    """
    valid = None
    if isinstance(image, Chip):
        if gsd is not None and abs(float(gsd) - image.gsd) > 1e-9 * max(1.0, image.gsd):
            raise OptionError(f"gsd={gsd} disagrees with the chip's gsd={image.gsd}; omit gsd for chips")
        gsd = image.gsd
        valid = image.valid
        image = image.image
    if gsd is None or not np.isfinite(gsd) or gsd <= 0:
        raise OptionError(f"gsd must be a positive number of metres per pixel, got {gsd!r}")
    arr = np.asarray(image)
    if arr.ndim not in (2, 3) or (arr.ndim == 3 and arr.shape[2] not in (3, 4)):
        raise OptionError(f"image must be an (H, W), (H, W, 3) or (H, W, 4) uint8 array, got shape {arr.shape}")
    if arr.dtype != np.uint8:
        raise OptionError(f"image must be uint8, got {arr.dtype}; convert it with np.clip(..).astype(np.uint8)")
    H, W = arr.shape[:2]
    if H < 4 or W < 4:
        raise OptionError(f"image is too small ({W}x{H} px) to estimate an orientation")
    if footprint is not None and not isinstance(footprint, shapely.Geometry):  # (a TypeError inside shapely)
        raise InputTypeError(f"footprint must be a shapely geometry in pixel coordinates, got {type(footprint).__name__}")
    if footprint is not None and not np.isfinite(shapely.get_coordinates(footprint)).all():
        raise OptionError(f"the footprint has a non-finite vertex ({footprint.wkt[:80]}); give pixel coordinates")
    if footprint is not None and not footprint.is_empty:
        c = footprint.centroid
        cx, cy = float(c.x), float(c.y)
    else:
        cx, cy = W / 2.0, H / 2.0
    if center is not None:
        cx, cy = float(center[0]), float(center[1])
        if not (math.isfinite(cx) and math.isfinite(cy) and 0 <= cx <= W and 0 <= cy <= H):
            raise OptionError(f"the centre ({cx:g}, {cy:g}) lies outside the {W}x{H} px image; give pixel "
                              "coordinates inside it (x right, y down)")
    if crop_m is not None and not (math.isfinite(float(crop_m)) and float(crop_m) > 0):
        raise OptionError(f"crop_m must be a positive number of metres, got {crop_m!r}")
    fp = footprint if (footprint is not None and not footprint.is_empty) else None
    x0, x1, y0, y1 = 0, W, 0, H
    if crop_m is not None:
        half = float(crop_m) / (2.0 * gsd)
        x0, x1 = max(0, int(math.floor(cx - half))), min(W, int(math.ceil(cx + half)))
        y0, y1 = max(0, int(math.floor(cy - half))), min(H, int(math.ceil(cy + half)))
        if x1 - x0 < 4 or y1 - y0 < 4:
            raise OptionError(f"the crop of {float(crop_m):g} m around the centre is under 4 pixels at {gsd:g} m/px; "
                              "give a larger crop_m")
    if fp is not None:
        # nothing outside the footprint (+ the estimators' margins) is used: work on its box only
        m = _FOOTPRINT_MARGIN_M / gsd + 2.0
        fx0, fy0, fx1, fy1 = fp.bounds
        bx0, bx1 = max(x0, int(math.floor(fx0 - m))), min(x1, int(math.ceil(fx1 + m)))
        by0, by1 = max(y0, int(math.floor(fy0 - m))), min(y1, int(math.ceil(fy1 + m)))
        if bx1 - bx0 >= 4 and by1 - by0 >= 4:  # else: footprint outside, nothing will be found
            x0, x1, y0, y1 = bx0, bx1, by0, by1
    arr = arr[y0:y1, x0:x1]
    if arr.ndim == 3:
        gray = cv2.cvtColor(np.ascontiguousarray(arr[..., :3]), cv2.COLOR_RGB2GRAY)
    else:
        gray = np.array(arr)  # a copy: the window does not keep the whole image alive
    if valid is not None:
        valid = np.asarray(valid[y0:y1, x0:x1], bool)
        valid = None if np.all(valid) else valid.copy()
    cx, cy = cx - x0, cy - y0
    if fp is not None and (x0 or y0):
        from shapely import affinity

        fp = affinity.translate(fp, -x0, -y0)
    for a in (gray, valid):
        if a is not None:
            a.setflags(write=False)
    return OrientationWindow(gray, valid, fp, cx, cy, float(gsd), (x0, y0))


def _prepare(w: OrientationWindow) -> _Prepared:
    mask = None
    if w.footprint is not None:
        mask = _rasterize(w.footprint, w.gray.shape)
    if w.valid is not None:
        mask = w.valid if mask is None else (mask & w.valid)
    return _Prepared(np.ascontiguousarray(w.gray, dtype=np.float32), w.gsd, w.cx, w.cy, mask,
                     w.footprint is not None, w.valid)


# --------------------------------------------------------------------------------------------
# the paper's line scan


def _kmeans_paint(values: np.ndarray) -> tuple[float, np.ndarray]:
    """K-means (k = 2) on grey values, solved exactly; returns (centre split, labels == paint).

    In one dimension the two clusters of the optimum are the values below and above one
    threshold, so every threshold between two distinct sorted values is tried and the one of
    least within-cluster sum of squares kept (the global optimum that Lloyd's iterations reach
    from a good start, and Otsu's threshold on continuous values). Deterministic without a
    random seed: OpenCV's process-wide generator, which ``cv2.kmeans`` would need seeding, is
    left alone.
    """
    v = np.asarray(values, np.float64).ravel()
    n = v.size
    if n < 2 or float(v.max() - v.min()) < 1e-6:
        return float("nan"), np.zeros(n, bool)
    s = np.sort(v)
    c1 = np.cumsum(s)[:-1]  # sum of the k lowest, k = 1 … n-1
    k = np.arange(1, n, dtype=np.float64)
    # between-cluster sum of squares k(n-k)/n (m_hi - m_lo)^2: the larger, the smaller the
    # within-cluster sum (their total is fixed); written without dividing twice
    m_lo = c1 / k
    m_hi = (s.sum() - c1) / (n - k)
    between = k * (n - k) * (m_hi - m_lo) ** 2
    between[s[1:] <= s[:-1]] = -1.0  # equal values stay in one cluster
    i = int(np.argmax(between))
    cut = 0.5 * (s[i] + s[i + 1])
    return float(0.5 * (m_lo[i] + m_hi[i])), v > cut


def _line_samples(binary: np.ndarray, region: np.ndarray, cx: float, cy: float,
                  angles: np.ndarray, step: float = 1.0) -> np.ndarray:
    """Binary values (angles × samples) along lines through (cx, cy); outside region = 0."""
    H, W = binary.shape
    R = math.hypot(W, H) / 2.0 + math.hypot(cx - W / 2.0, cy - H / 2.0)
    s = np.arange(-R, R + step / 2, step)
    t = np.radians(angles)[:, None]
    cols = np.floor(cx + s[None, :] * np.sin(t)).astype(np.int64)
    rows = np.floor(cy - s[None, :] * np.cos(t)).astype(np.int64)
    inside = (cols >= 0) & (cols < W) & (rows >= 0) & (rows < H)
    cc = np.clip(cols, 0, W - 1)
    rr = np.clip(rows, 0, H - 1)
    vals = binary[rr, cc] & region[rr, cc] & inside
    return vals


def _close_gaps(vals: np.ndarray) -> np.ndarray:
    """Fill one-sample gaps along each line: where a line grazes a stripe edge the pixel
    staircase would otherwise split one stripe crossing into several."""
    out = vals.copy()
    out[..., 1:-1] |= vals[..., :-2] & vals[..., 2:]
    return out


def _runs(v: np.ndarray) -> np.ndarray:
    """(n, 2) array of [start, end) index pairs of True runs in a 1-D bool array."""
    d = np.diff(np.concatenate([[0], v.astype(np.int8), [0]]))
    return np.stack([np.flatnonzero(d == 1), np.flatnonzero(d == -1)], axis=1)


#: Widest arc (degrees) over the long runs of tied line angles that :func:`_tie_centre` takes
#: the centre of.
_TIE_ARC_DEG = 45.0


def _tie_centre(angles: np.ndarray, tied: np.ndarray) -> float:
    """Centre of the tied angles (1° grid over 180°): of the longest circular run of them, or,
    with other runs at least half as long, of the smallest arc holding all those runs when it is
    under :data:`_TIE_ARC_DEG` (else of the first longest run).

    Runs either side of the stripe direction: a line along the stripes through the middle gap
    that meets other paint beyond the stripe ends (a dashed centre line, which runs along the
    traffic through the crossing's centre) splits the tied ``S = 0`` lines in two, of equal
    length or one angle apart from the pixel grid, and the longest one alone was 4–5° off.
    A lone tied angle from pixel noise does not move the result.
    """
    n = len(tied)
    if tied.all():
        return float(angles[0])
    step = float(angles[1] - angles[0]) if n > 1 else 1.0
    # rotate so that index 0 is not tied, then find runs linearly
    first_false = int(np.flatnonzero(~tied)[0])
    order = (np.arange(n) + first_false) % n
    runs = _runs(tied[order])
    lengths = runs[:, 1] - runs[:, 0]
    best = int(np.argmax(lengths))
    centre_idx = first_false + (runs[best, 0] + runs[best, 1] - 1) / 2.0
    long_ = np.flatnonzero(2 * lengths >= lengths[best])
    if len(long_) > 1:
        # the smallest arc (of n indices, circular) holding those runs' first and last angles
        # leaves out the largest gap between neighbouring runs
        lo = (first_false + runs[long_, 0]) % n
        hi = lo + lengths[long_] - 1
        o = np.argsort(lo)
        lo, hi = lo[o], hi[o]
        gaps = np.concatenate([lo[1:] - hi[:-1], [lo[0] + n - hi[-1]]])
        k = int(np.argmax(gaps))
        start = float(lo[(k + 1) % len(lo)])
        span = float(n - gaps[k])  # from the arc's first tied angle to its last
        if span * step < _TIE_ARC_DEG:
            centre_idx = start + span / 2.0
    return _undirected(float(angles[0]) + centre_idx * step)


def linescan_scores(binary: np.ndarray, *, center: tuple[float, float], region: np.ndarray | None = None,
                    angles: np.ndarray | None = None, step: float = 1.0) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Stripe crossings ``S`` and paint length ``L`` (pixels) of the rotating line of the paper.

    Parameters
    ----------
    binary : numpy.ndarray
        Boolean paint mask ``(H, W)``.
    center : (float, float)
        ``(col, row)`` the line turns about.
    region : numpy.ndarray, optional
        Boolean mask limiting the line (the crop or the crossing's footprint).
    angles : numpy.ndarray, optional
        Line angles in degrees (image frame); default ``0, 1, ..., 179``.
    step : float
        Sampling step along the line, in pixels.

    Returns
    -------
    angles, S, L : numpy.ndarray
        ``S`` counts paint runs on the line (0→1 transitions, a run starting at the line's end
        included; one-sample gaps are closed first, see :func:`_close_gaps`); ``L`` is the number
        of paint samples × ``step`` (pixels).
    """
    binary = np.asarray(binary, bool)
    region = np.ones_like(binary) if region is None else np.asarray(region, bool)
    angles = np.arange(0.0, 180.0, 1.0) if angles is None else np.asarray(angles, float)
    vals = _line_samples(binary, region, float(center[0]), float(center[1]), angles, step)
    vals = _close_gaps(vals)
    starts = vals & ~np.concatenate([np.zeros((len(angles), 1), bool), vals[:, :-1]], axis=1)
    S = starts.sum(axis=1)
    L = vals.sum(axis=1) * step
    return angles, S, L


def _estimate_linescan(p: _Prepared) -> OrientationResult:
    gray, gsd = p.gray, p.gsd
    region = np.ones(gray.shape, bool) if p.mask is None else p.mask
    if region.sum() < 16:
        return _nan_result("linescan")
    _, is_paint = _kmeans_paint(gray[region])
    binary = np.zeros(gray.shape, bool)
    binary[region] = is_paint
    if not binary.any():
        return _nan_result("linescan")
    angles, S, L = linescan_scores(binary, center=(p.cx, p.cy), region=region)
    smin = S.min()
    cand = S == smin
    lmin = L[cand].min()
    tied = cand & (L == lmin)
    line_angle = _tie_centre(angles, tied)
    walk = _undirected(line_angle + 90.0)
    # statistics along the walking line and the fitted line
    vals = _close_gaps(_line_samples(binary, region, p.cx, p.cy, np.array([walk, line_angle])))
    runs_w = _runs(vals[0])
    count = len(runs_w)
    if count >= 1:
        length_m = float(runs_w[-1, 1] - runs_w[0, 0]) * gsd
    else:
        length_m = float("nan")
    period = float(np.median(np.diff(runs_w[:, 0]))) * gsd if count >= 2 else float("nan")
    runs_l = _runs(vals[1])
    width_m = float(np.max(runs_l[:, 1] - runs_l[:, 0])) * gsd if len(runs_l) else float("nan")
    s_perp = count
    conf = float(np.clip((s_perp - smin) / max(s_perp, 1), 0.0, 1.0)) if s_perp >= 2 else 0.0
    return OrientationResult(line_angle, walk, conf, int(count), period, length_m, width_m,
                             "linescan")


# --------------------------------------------------------------------------------------------
# the default estimator


def _gauss(img: np.ndarray, sigma_px: float) -> np.ndarray:
    sigma_px = max(float(sigma_px), 0.5)
    return cv2.GaussianBlur(img, (0, 0), sigmaX=sigma_px, sigmaY=sigma_px,
                            borderType=cv2.BORDER_REFLECT)


def _normalise(gray: np.ndarray, gsd: float, region: np.ndarray | None) -> np.ndarray:
    """Local contrast normalisation of log intensity: (log I - local mean) / local std, ±3.

    The logarithm turns shading (a multiplicative factor) into an additive offset that the local
    mean removes; dividing by the local standard deviation equalises faded and fresh paint. It is
    computed with normalised convolution inside ``region`` so that pixels outside the footprint
    or without data do not leak in.
    """
    sig = max(0.7 / gsd, 1.5)
    lg = np.log(gray.astype(np.float32) + 10.0)
    eps2 = np.float32(0.03 ** 2)  # ~3 grey levels at mid grey: noise floor of the local std
    if region is None:
        mu = _gauss(lg, sig)
        d = lg - mu
        var = _gauss(d * d, sig)
    else:
        m = region.astype(np.float32)
        wm = _gauss(m, sig) + 1e-6
        mu = _gauss(lg * m, sig) / wm
        d = (lg - mu) * m
        var = _gauss(d * d, sig) / wm
    n = d / np.sqrt(var + eps2)
    return np.clip(n, -3.0, 3.0).astype(np.float32)


def _window(p: _Prepared) -> np.ndarray:
    """Analysis weights: a soft footprint, or a centred radial taper over the crop."""
    H, W = p.gray.shape
    if p.mask is not None and p.footprint_given:
        r = max(int(round(0.4 / p.gsd)), 1)
        k = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * r + 1, 2 * r + 1))
        reg: np.ndarray = cv2.dilate(p.mask.astype(np.uint8), k)
        if p.valid is not None:  # the margin grows the footprint, not into pixels without data
            reg &= p.valid.astype(np.uint8)
        reg = reg.astype(np.float32)
        win = _gauss(reg, max(0.3 / p.gsd, 1.0)) * reg
    else:
        yy, xx = np.mgrid[0:H, 0:W].astype(np.float32)
        d = np.hypot(xx + 0.5 - p.cx, yy + 0.5 - p.cy)
        R = max(min(p.cx, p.cy, W - p.cx, H - p.cy), 4.0)
        x = np.clip((d - 0.55 * R) / (0.45 * R), 0.0, 1.0)
        win = (0.5 + 0.5 * np.cos(np.pi * x)).astype(np.float32)
        if p.mask is not None:
            win *= p.mask
    return win


def _spectrum_scores(a: np.ndarray, gsd: float, angles: np.ndarray):
    """Whitened energy of the 2-D spectrum of ``a`` in the stripe band per walking angle (image
    frame), the frequency (cycles/px) of the strongest component at each angle, and the
    background (median over directions) power per frequency, as ``(freqs, power)``."""
    H, W = a.shape
    N = cv2.getOptimalDFTSize(max(H, W, 64))
    pad = np.zeros((N, N), np.float32)
    pad[:H, :W] = a
    F = np.fft.fftshift(np.fft.fft2(pad))
    P = (F.real ** 2 + F.imag ** 2).astype(np.float64)
    fmin = gsd / PERIOD_BAND_M[1]
    fmax = min(gsd / PERIOD_BAND_M[0], 0.49)
    if fmax <= fmin:
        fmax = fmin * 1.01
    nf = max(12, int(math.ceil((fmax - fmin) * N * 2)))
    f = np.linspace(fmin, fmax, nf)
    t = np.radians(angles)[:, None]
    kx = f[None, :] * np.sin(t) * N + N // 2
    ky = -f[None, :] * np.cos(t) * N + N // 2
    x0 = np.floor(kx).astype(int)
    y0 = np.floor(ky).astype(int)
    fx = kx - x0
    fy = ky - y0
    x0 = np.clip(x0, 0, N - 2)
    y0 = np.clip(y0, 0, N - 2)
    v = (P[y0, x0] * (1 - fx) * (1 - fy) + P[y0, x0 + 1] * fx * (1 - fy)
         + P[y0 + 1, x0] * (1 - fx) * fy + P[y0 + 1, x0 + 1] * fx * fy)
    # whiten: each frequency relative to its median over directions, so that the 1/f spectrum of
    # texture and shading does not pull the peak to the long end of the band
    bg = np.median(v, axis=0) + 1e-12
    v = v / bg[None, :]
    return v.sum(axis=1), f[np.argmax(v, axis=1)], (f, bg)


class _Grating:
    """Power of the pixel values at one spatial frequency across the stripes (a single-bin DFT).

    ``power(phi, f)`` is ``|sum_i w_i v_i exp(-2πi f t_i)|² / (sum_i w_i)²`` where ``t_i`` is
    the pixel's coordinate across stripes of angle ``phi``. Unlike a binned projection profile it
    is a smooth function of the angle (no pixel-lattice artefacts), so it can be maximised to a
    small fraction of a degree. The exponential is separable in the pixel's column and row, so a
    batch of ``K`` (angle, frequency) pairs costs one ``(H, W) @ (W, K)`` matrix product.
    """

    def __init__(self, wv: np.ndarray, x: np.ndarray, y: np.ndarray, wsum: float):
        self.a = np.ascontiguousarray(wv, np.float64)  # (H, W) weighted values
        self.x, self.y = x, y  # column / row coordinates relative to the centre (px)
        self.norm = 1.0 / (wsum * wsum) if wsum > 0 else 0.0

    def powers(self, phis: np.ndarray, fs: np.ndarray) -> np.ndarray:
        phis, fs = np.broadcast_arrays(np.atleast_1d(np.asarray(phis, float)),
                                       np.atleast_1d(np.asarray(fs, float)))
        t = np.radians(phis + 90.0)
        kx = (2.0 * math.pi) * fs * np.sin(t)
        ky = (-2.0 * math.pi) * fs * np.cos(t)
        px = self.x[:, None] * kx[None, :]  # (W, K)
        py = self.y[:, None] * ky[None, :]  # (H, K)
        # sum a·exp(-i(px + py)) with real products only (mixed real/complex matmul is slow)
        mc = self.a @ np.cos(px)
        ms = self.a @ np.sin(px)
        cy, sy = np.cos(py), np.sin(py)
        re = (cy * mc - sy * ms).sum(axis=0)
        im = (cy * ms + sy * mc).sum(axis=0)
        return (re * re + im * im) * self.norm

    def power(self, phi: float, f: float) -> float:
        return float(self.powers(np.array([phi]), np.array([f]))[0])

    def harmonic_powers(self, phis: np.ndarray, f: float) -> np.ndarray:
        """Summed power of the fundamental and the harmonics below 0.45 cycles/px: the sharper
        angular response of the harmonics localises the stripe angle better."""
        phis = np.atleast_1d(np.asarray(phis, float))
        hs = [h for h in (1, 2, 3) if h == 1 or h * f < 0.45]
        p = self.powers(np.tile(phis, len(hs)), np.repeat([h * f for h in hs], len(phis)))
        return p.reshape(len(hs), len(phis)).sum(axis=0)

    def _grid_peak(self, vary: str, fixed: float, lo: float, hi: float,
                   n: int) -> tuple[float, float]:
        """Maximum over an ``n``-point grid (one batched evaluation), refined by the vertex of
        the parabola through the best point and its neighbours."""
        grid = np.linspace(lo, hi, n)
        if vary == "f":
            vals = self.powers(np.full(n, fixed), grid)
        else:
            vals = self.harmonic_powers(grid, fixed)
        k = int(np.argmax(vals))
        if 0 < k < n - 1:
            y0, y1, y2 = vals[k - 1], vals[k], vals[k + 1]
            den = y0 - 2.0 * y1 + y2
            off = 0.5 * (y0 - y2) / den if den < 0 else 0.0
            return float(grid[k] + np.clip(off, -0.5, 0.5) * (grid[1] - grid[0])), float(y1)
        return float(grid[k]), float(vals[k])

    def refine(self, phi0: float, f0: float, half_deg: float,
               rel_f: float) -> tuple[float, float, float]:
        """Coordinate ascent over (angle, frequency) from (phi0, f0): grids that shrink ×4."""
        phi, f, pw = phi0, f0, 0.0
        n_phi = int(2 * math.ceil(half_deg / 0.5)) + 1
        for _it in range(3):
            f, _ = self._grid_peak("f", phi, f * (1 - rel_f), f * (1 + rel_f), 13)
            phi, pw = self._grid_peak("phi", f, phi - half_deg, phi + half_deg, n_phi)
            half_deg, rel_f = max(half_deg / 4.0, 0.25), rel_f / 4.0
            n_phi = 11
        return phi, f, pw


#: Hidden stripes bridged between two seen ones when counting (see :func:`_stripe_columns`).
_BRIDGE = 2


def _stripe_stats(n: np.ndarray, win: np.ndarray, cx: float, cy: float, phi: float,
                  gsd: float, period_m: float, shear: float = 0.0):
    """Stripe count, walking length, stripe length and R² of the stripe model at angle ``phi``.

    The normalised image is resampled in the stripe frame (rows along the stripes, columns across
    them). Rows belonging to the crossing are those correlating with the mean across-stripe
    profile; stripes are the runs of that profile above its mid level, chained from the one
    nearest the centre while the spacing stays within 1.6 periods (or is a whole number of
    periods, up to ``_BRIDGE`` stripes hidden between two seen ones, which are counted: see
    :func:`_hidden_stripes`) and the
    width plausible. With ``shear`` (a diagonal crossing, see :func:`_band_fit`) the frame is sheared along the
    band; the walking length is then measured along the band.
    """
    bt, bu = 0.25, max(1.0, 0.1 / gsd)
    u, t = _frame_axes(win, cx, cy, phi, bu, bt, shear=shear)
    R = _rotated(n, cx, cy, phi, u, t, shear=shear)
    Wr = _rotated(win, cx, cy, phi, u, t, shear=shear)
    Wr = np.where(Wr > 0.2, Wr, 0.0)
    nan = float("nan")
    if Wr.sum() < 16:
        return 0, nan, nan, 0.0

    def prof_t(rows):
        Wt = Wr[rows].sum(axis=0)
        return np.where(Wt > 1e-9, (R[rows] * Wr[rows]).sum(axis=0) / np.maximum(Wt, 1e-9), 0.0), Wt

    rows_all = np.arange(len(u))
    p, Wt = prof_t(rows_all)
    urange = rows_all
    i_c = int(np.argmin(np.abs(u)))
    for _ in range(2):
        pc = p - (Wt * p).sum() / max(Wt.sum(), 1e-9)
        num = (Wr * R * pc[None, :]).sum(axis=1)
        den = np.sqrt((Wr * R * R).sum(axis=1) * (Wr * pc[None, :] ** 2).sum(axis=1)) + 1e-9
        corr = np.where(Wr.sum(axis=1) > 0, num / den, 0.0)
        k = max(1, int(round(0.3 / (bu * gsd))))
        corr_s = np.convolve(corr, np.ones(2 * k + 1) / (2 * k + 1), mode="same")
        good = corr_s > 0.5 * corr_s.max()
        ic = i_c if good[i_c] else int(np.argmax(corr_s))
        runs = _runs(good)
        r = runs[(runs[:, 0] <= ic) & (runs[:, 1] > ic)]
        if len(r) == 0:
            break
        urange = np.arange(r[0, 0], r[0, 1])
        p, Wt = prof_t(urange)
    width_m = len(urange) * bu * gsd
    has = Wt > 0.05 * max(Wt.max(), 1e-12)
    per_px = (period_m / gsd) if np.isfinite(period_m) else 1.2 / gsd
    runs = _stripe_columns(p, has, t, bt, gsd, per_px, bridge=_BRIDGE)
    if len(runs) == 0:
        return 0, nan, width_m, 0.0
    # stripes hidden between two seen ones (a shadow, a vehicle) are counted: whole periods apart
    centres = runs.mean(axis=1) * bt
    count = len(runs) + sum(_hidden_stripes(g / per_px, _BRIDGE) or 0 for g in np.diff(centres))
    j0, j1 = runs[0, 0], runs[-1, 1]
    length_m = float((j1 - j0) * bt * gsd) * math.hypot(1.0, shear)
    # R² of the 1-D stripe model inside the stripe box
    box = Wr[urange][:, j0:j1]
    v = R[urange][:, j0:j1]
    model = np.broadcast_to(p[j0:j1], v.shape)
    r2 = 0.0
    if box.sum() > 16:
        m = (box * v).sum() / box.sum()
        sst = (box * (v - m) ** 2).sum()
        sse = (box * (v - model) ** 2).sum()
        r2 = float(max(0.0, 1.0 - sse / sst)) if sst > 0 else 0.0
    return int(count), length_m, width_m, r2


#: The default estimator works at no finer than this GSD (finer images are area-averaged).
_WORK_GSD = 0.08


def _downsample(p: _Prepared, work_gsd: float = _WORK_GSD) -> _Prepared:
    """``p`` area-averaged to ``work_gsd`` (m/px) when finer; unchanged otherwise."""
    if p.gsd >= work_gsd * 0.999:
        return p
    s = p.gsd / work_gsd
    H, W = p.gray.shape
    w2, h2 = max(4, int(round(W * s))), max(4, int(round(H * s)))
    sx, sy = w2 / W, h2 / H
    gray = cv2.resize(p.gray, (w2, h2), interpolation=cv2.INTER_AREA)
    mask = None
    if p.mask is not None:
        mask = cv2.resize(p.mask.astype(np.float32), (w2, h2), interpolation=cv2.INTER_AREA) > 0.5
    valid = None
    if p.valid is not None:
        valid = cv2.resize(p.valid.astype(np.float32), (w2, h2), interpolation=cv2.INTER_AREA) > 0.999
        if mask is not None:  # a coarse pixel only partly with data mixes in what lies beyond
            mask &= valid
    # the pixel size of the image actually made (w2, h2 are rounded), not of the nominal factor
    return _Prepared(gray, p.gsd / sx, p.cx * sx, p.cy * sy, mask, p.footprint_given, valid)


def _rotated(img: np.ndarray, cx: float, cy: float, phi: float, u: np.ndarray, t: np.ndarray,
             interp: int = cv2.INTER_LINEAR, shear: float = 0.0) -> np.ndarray:
    """Sample ``img`` on a grid ``R[i, j]`` at ``centre + (u[i] + shear·t[j])·d(phi) +
    t[j]·d(phi+90)`` (px).

    ``u`` and ``t`` are evenly spaced; one ``cv2.warpAffine`` does the resampling. A non-zero
    ``shear`` makes the columns follow a diagonal crossing's band (stripe centres at
    ``u = shear·t``), so its stripes line up as on an ordinary crossing.
    """
    ux, uy = _direction(phi)
    vx, vy = _direction(phi + 90.0)
    vx, vy = vx + shear * ux, vy + shear * uy
    du = float(u[1] - u[0]) if len(u) > 1 else 1.0
    dt = float(t[1] - t[0]) if len(t) > 1 else 1.0
    u0, t0 = float(u[0]), float(t[0])
    M = np.array([[dt * vx, du * ux, cx - 0.5 + u0 * ux + t0 * vx],
                  [dt * vy, du * uy, cy - 0.5 + u0 * uy + t0 * vy]])
    return cv2.warpAffine(np.ascontiguousarray(img, np.float32), M, (len(t), len(u)),
                          flags=interp | cv2.WARP_INVERSE_MAP, borderMode=cv2.BORDER_CONSTANT,
                          borderValue=0.0)


def _frame_axes(win: np.ndarray, cx: float, cy: float, phi: float, du: float, dt: float,
                margin: float = 2.0, shear: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
    """Grid axes ``u`` (along the stripes) and ``t`` (across) covering the window's support.

    Multiples of the steps, so the centre is a grid node; ``margin`` pixels are added each side.
    """
    rows, cols = np.nonzero(win > 0)
    if len(rows) == 0:
        return np.zeros(1), np.zeros(1)
    # the support's bounding box corners (pixel corners) are enough for the extent
    xs = np.array([cols.min(), cols.max() + 1.0]) - cx
    ys = np.array([rows.min(), rows.max() + 1.0]) - cy
    X, Y = np.meshgrid(xs, ys)
    ux, uy = _direction(phi)
    vx, vy = _direction(phi + 90.0)
    pt = X * vx + Y * vy
    pu = X * ux + Y * uy - shear * pt
    ku0, ku1 = math.floor((pu.min() - margin) / du), math.ceil((pu.max() + margin) / du)
    kt0, kt1 = math.floor((pt.min() - margin) / dt), math.ceil((pt.max() + margin) / dt)
    return np.arange(ku0, ku1 + 1) * du, np.arange(kt0, kt1 + 1) * dt


def _local_maxima(a: np.ndarray, half: int) -> np.ndarray:
    """Indices ``j`` (not the ends) where ``a[j]`` is the maximum of ``a[j-half : j+half+1]``,
    ``a[j] >= a[j-1]`` and ``a[j] > a[j+1]``."""
    if len(a) < 3:
        return np.zeros(0, np.int64)
    pad = np.concatenate([np.full(half, -np.inf), a, np.full(half, -np.inf)])
    mx = np.lib.stride_tricks.sliding_window_view(pad, 2 * half + 1).max(axis=1)
    j = np.arange(1, len(a) - 1)
    ok = (a[j] >= a[j - 1]) & (a[j] > a[j + 1]) & (a[j] == mx[j])
    return j[ok]


_EDGE_ITERS = 20
#: Gaussian (px) applied before the edge fit's stripe-frame resampling, away from the pixel axes
#: and within _EDGE_AXIS_DEG[0] of one. Near an axis a stripe edge keeps one sub-pixel phase
#: along most of its length, so the phase's locking error does not average out: at 1.0 px,
#: 0.5/0.5 m stripes (every edge at one phase) 0.25-1 deg off the rows or columns were measured up
#: to 0.11 deg off at 0.10 m/px on area-integrated renders (0.01-0.04 deg at other angles), at
#: 1.25 px 0.03 deg. Elsewhere 1.25 px changed a 65 % dark-area crossing (10 deg off an axis)
#: from 0.6 deg to 38 deg (another spectral candidate won), so it is used near the axes only,
#: blended linearly between the two limits of _EDGE_AXIS_DEG.
_EDGE_PRESMOOTH_PX = (1.0, 1.25)
_EDGE_AXIS_DEG = (3.0, 5.0)


def _edge_presmooth(phi: float) -> float:
    """Pre-smoothing (px) of the edge fit for a stripe angle ``phi`` (degrees)."""
    d = abs(phi) % 90.0
    d = min(d, 90.0 - d)
    lo, hi = _EDGE_AXIS_DEG
    w = float(np.clip((hi - d) / (hi - lo), 0.0, 1.0))
    return _EDGE_PRESMOOTH_PX[0] + w * (_EDGE_PRESMOOTH_PX[1] - _EDGE_PRESMOOTH_PX[0])


def _paired(pos: np.ndarray, sign: np.ndarray, period_px: float) -> np.ndarray:
    """Edges (positions across the stripes, signs of the derivative) with an opposite-signed
    partner 0.15-0.85 periods away."""
    d = np.abs(pos[:, None] - pos[None, :])
    opp = sign[:, None] != sign[None, :]
    return ((d >= 0.15 * period_px) & (d <= 0.85 * period_px) & opp).any(axis=1)


def _edge_fit(n: np.ndarray, win: np.ndarray, cx: float, cy: float, phi: float,
              period_px: float, max_iter: int = 20) -> tuple[float, float]:
    """Refine the stripe angle by a joint least-squares fit of all stripe edges (at most
    ``max_iter`` iterations).

    The normalised image is resampled in the stripe frame (rows along the stripes, 1 px apart;
    columns across them, 1/4 px apart). Every stripe edge of the mean profile is tracked row by
    row as the sub-pixel extremum of the across-stripe derivative; one common slope (with one
    offset per edge) is fitted with Tukey re-weighting, so rows hidden by vehicles, shadow
    boundaries and other clutter drop out, as do whole edges whose own slope disagrees. Returns
    ``(angle, score)``, the score being the summed strength of the edge samples kept.
    """
    step_t = 0.25
    score = 0.0
    # a smooth image interpolates without locking edges to the pixel grid
    ns = _gauss(n, _edge_presmooth(phi))
    for _ in range(min(_EDGE_ITERS, max_iter)):
        u, t = _frame_axes(win, cx, cy, phi, 1.0, step_t)
        R = _rotated(ns, cx, cy, phi, u, t, cv2.INTER_CUBIC)
        Wr = _rotated(win, cx, cy, phi, u, t)
        R = cv2.GaussianBlur(R, (0, 0), sigmaX=max(0.5 / step_t, 1.0), sigmaY=0.01)
        D = np.zeros_like(R)
        D[:, 1:-1] = (R[:, 2:] - R[:, :-2]) / (2 * step_t)
        D *= Wr > 0.7
        wrow = Wr.sum(axis=1)
        keep_rows = wrow > 0.05 * max(wrow.max(), 1e-9)
        Wsum = Wr[keep_rows].sum(axis=0)
        dp = np.where(Wsum > 1e-6, (D[keep_rows] * Wr[keep_rows]).sum(axis=0) / np.maximum(Wsum, 1e-6), 0.0)
        # candidate edges: local extrema of the mean profile derivative
        a = np.abs(dp)
        half = max(2, int(0.2 * period_px / step_t))
        loc = _local_maxima(a, half)
        if len(loc) == 0:
            break
        amax = float(a[loc].max())
        edges = [int(j) for j in loc if a[j] >= 0.3 * amax]
        # a stripe edge has an edge of the opposite sign (the stripe's other side, or the next
        # stripe across the gap) 0.15-0.85 periods away; lone shadow or vehicle edges do not
        paired = _paired(t[edges], np.sign(dp[edges]), period_px)
        if paired.sum() >= 2:
            edges = [j for j, ok in zip(edges, paired, strict=True) if ok]
        if len(edges) < 2:
            break
        us_l, ts_l, ws_l, ks_l = [], [], [], []
        win_half = max(2, int(0.2 * period_px / step_t))
        for k, j in enumerate(edges):
            sgn = 1.0 if dp[j] > 0 else -1.0
            lo, hi = max(1, j - win_half), min(len(t) - 1, j + win_half + 1)
            seg = sgn * D[:, lo:hi]
            m = np.argmax(seg, axis=1)
            pk = seg[np.arange(len(u)), m]
            ok = (m > 0) & (m < seg.shape[1] - 1) & (pk > 0)
            rr = np.flatnonzero(ok)
            if len(rr) < 3:
                continue
            y0 = seg[rr, m[rr] - 1]
            y1 = seg[rr, m[rr]]
            y2 = seg[rr, m[rr] + 1]
            den = y0 - 2 * y1 + y2
            off = np.where(den < 0, 0.5 * (y0 - y2) / np.where(den < 0, den, -1.0), 0.0)
            off = np.clip(off, -0.5, 0.5)
            us_l.append(u[rr])
            ts_l.append(t[lo + m[rr]] + off * step_t)
            ws_l.append(pk[rr])
            ks_l.append(np.full(len(rr), k))
        if not us_l:
            break
        us, ts, ws, ks = (np.concatenate(v) for v in (us_l, ts_l, ws_l, ks_l))
        strong = ws >= 0.3 * np.percentile(ws, 75)
        us, ts, ws, ks = us[strong], ts[strong], ws[strong], ks[strong]
        if len(us) < 6:
            break
        wt = ws.copy()
        ne = len(edges)
        s = 0.0
        for _it in range(8):
            sw = np.bincount(ks, wt, ne) + 1e-12
            ub = np.bincount(ks, wt * us, ne) / sw
            tb = np.bincount(ks, wt * ts, ne) / sw
            du, dt = us - ub[ks], ts - tb[ks]
            den = float((wt * du * du).sum())
            if den <= 0:
                break
            s = float((wt * du * dt).sum()) / den
            r = dt - s * du
            sel = wt > 0
            sig = 1.4826 * float(np.median(np.abs(r[sel]))) if sel.any() else 1.0
            c = 4.685 * max(sig, 0.02)
            z = np.clip(np.abs(r) / c, 0, 1)
            wt = ws * (1 - z * z) ** 2
            if _it >= 2:
                # drop whole edges whose own slope disagrees (shadow / clutter edges)
                den_k = np.bincount(ks, wt * du * du, ne)
                s_k = np.where(den_k > 0, np.bincount(ks, wt * du * dt, ne) / np.maximum(den_k, 1e-12), s)
                tol = max(math.tan(math.radians(1.5)), 3.0 * 1.4826 * float(np.median(np.abs(s_k - s))))
                bad = np.abs(s_k - s) > tol
                wt = np.where(bad[ks], 0.0, wt)
        score = float(wt.sum())
        dphi = math.degrees(math.atan(s))
        phi = phi + dphi
        if abs(dphi) < 0.01:
            break
    return _undirected(phi), score


#: Skews below this (degrees) are reported as 0: ordinary crossings keep the exact perpendicular.
_MIN_SKEW_DEG = 1.5
#: A band whose fitted line rules out a skew of this much (degrees; ``atan(|b| + 3 se)`` below it)
#: is reported as measured straight (``band_measured``); diagonal crossings are skewed 10-35°.
_BAND_RULED_OUT_DEG = 8.0


def _stripe_columns(p: np.ndarray, has: np.ndarray, t: np.ndarray, bt: float, gsd: float,
                    per_px: float, *, bridge: int = 0) -> np.ndarray:
    """``[start, end)`` column runs of the stripes in an across-stripe profile ``p``: runs above
    its mid level of plausible width, chained from the one nearest the centre (``t = 0``) while
    the spacing stays within 1.6 periods — or, with ``bridge``, is a whole number of periods up to
    ``bridge + 1`` (that many stripes hidden between two seen ones, :func:`_hidden_stripes`)."""
    idx = np.flatnonzero(has)
    if len(idx) < 8:
        return np.zeros((0, 2), np.int64)
    seg = p[idx[0]:idx[-1] + 1]
    hi, lo = np.percentile(seg, 90), np.percentile(seg, 10)
    paint = np.zeros(len(p), bool)
    paint[idx[0]:idx[-1] + 1] = seg > (hi + lo) / 2.0
    paint &= has
    runs = _runs(paint)
    lens = (runs[:, 1] - runs[:, 0]) * bt
    runs = runs[(lens >= 0.12 / gsd) & (lens <= 0.9 * per_px)]
    if len(runs) == 0:
        return runs
    lens = (runs[:, 1] - runs[:, 0]) * bt
    centres = t[runs[:, 0]] + lens / 2.0
    k0 = int(np.argmin(np.abs(centres)))
    o = np.argsort(lens)
    cw = np.cumsum(lens[o])
    typical = float(lens[o][np.searchsorted(cw, cw[-1] / 2)])
    plausible = (lens >= 0.5 * typical) & (lens <= 1.8 * typical)

    def chained(gap: float) -> bool:
        return _hidden_stripes(gap / per_px, bridge) is not None

    lo_i = hi_i = k0
    while lo_i > 0 and chained(centres[lo_i] - centres[lo_i - 1]) and plausible[lo_i - 1]:
        lo_i -= 1
    while hi_i < len(runs) - 1 and chained(centres[hi_i + 1] - centres[hi_i]) and plausible[hi_i + 1]:
        hi_i += 1
    return runs[lo_i:hi_i + 1]


def _hidden_stripes(gap_periods: float, bridge: int) -> int | None:
    """Stripes hidden between two seen ones ``gap_periods`` apart (centre to centre): 0 up to 1.6
    periods (neighbours); with ``bridge``, ``n`` for ``n + 1`` periods ± 0.4, ``n <= bridge``;
    ``None`` otherwise (the chain of stripes ends there)."""
    if gap_periods <= 1.6:
        return 0
    n = round(gap_periods) - 1
    if 1 <= n <= bridge and abs(gap_periods - (n + 1)) <= 0.4:
        return int(n)
    return None


def _stripe_extent(q: np.ndarray, ok: np.ndarray, close: int) -> tuple[float, float] | None:
    """Sub-pixel ``(start, end)`` row positions of the longest run of ``q`` above half its high
    level among the valid rows ``ok`` (gaps up to ``close`` rows bridged); None when there is no
    contrast or the run touches the edge of the valid rows (a cut stripe: centre unknown)."""
    if ok.sum() < 4:
        return None
    hi = float(np.percentile(q[ok], 90))
    if hi < 0.3:  # normalised units: no paint-vs-gap contrast
        return None
    thr = 0.5 * hi
    runs = _runs((q > thr) & ok)
    if len(runs) == 0:
        return None
    merged = [list(runs[0])]
    for a, b in runs[1:]:  # bridge short gaps (wear, small occluders)
        if a - merged[-1][1] <= close and ok[merged[-1][1]:a].all():
            merged[-1][1] = b
        else:
            merged.append([a, b])
    lens = [b - a for a, b in merged]
    a, b = merged[int(np.argmax(lens))]
    if a == 0 or b >= len(q) or not ok[a - 1] or not ok[b]:
        return None
    d0 = q[a] - q[a - 1]
    s = (a - 1) + (float(np.clip((thr - q[a - 1]) / d0, 0.0, 1.0)) if d0 > 1e-9 else 0.5)
    d1 = q[b - 1] - q[b]
    e = (b - 1) + (float(np.clip((q[b - 1] - thr) / d1, 0.0, 1.0)) if d1 > 1e-9 else 0.5)
    return s, e


def _robust_line(x: np.ndarray, y: np.ndarray, floor: float):
    """Theil–Sen line ``y = a + b·x``, then least squares on the inliers (``|r| ≤ max(3σ,
    floor)``, σ from the MAD). Returns ``(b, se_b, rms, inliers)``."""
    i, j = np.triu_indices(len(x), 1)
    dx = x[j] - x[i]
    good = np.abs(dx) > 1e-9
    b = float(np.median((y[j] - y[i])[good] / dx[good]))
    a = float(np.median(y - b * x))
    r = y - a - b * x
    sig = 1.4826 * float(np.median(np.abs(r - np.median(r))))
    inl = np.abs(r) <= max(3.0 * sig, floor)
    if inl.sum() >= 3:
        xi, yi = x[inl], y[inl]
        xm = xi - xi.mean()
        sxx = float((xm * xm).sum())
        if sxx > 0:
            b = float((xm * (yi - yi.mean())).sum() / sxx)
            a = float(yi.mean() - b * xi.mean())
    r = y - a - b * x
    xi = x[inl]
    sxx = float(((xi - xi.mean()) ** 2).sum()) if inl.any() else 0.0
    dof = max(int(inl.sum()) - 2, 1)
    rms = math.sqrt(float((r[inl] ** 2).sum()) / dof) if inl.any() else float("inf")
    se = rms / math.sqrt(sxx) if sxx > 0 else float("inf")
    return b, se, rms, inl


def _band_fit(n: np.ndarray, win: np.ndarray, cx: float, cy: float, phi: float, gsd: float,
              period_px: float, valid: np.ndarray | None = None) -> tuple[float, bool]:
    """``(b, measured)``: the shear ``b`` of a diagonal crossing's band, stripe centres at
    ``u = a + b·t`` in the stripe frame (``u`` along the stripes, ``t`` across), so the walking
    direction is ``d(phi + 90) + b·d(phi)``; 0 when the evidence is weak. ``measured`` tells a
    band seen to be straight (or skewed) from one that could not be measured: True with a skew, or
    when the line through the stripe centres is well fitted (the tests below) and rules out a skew
    of ``_BAND_RULED_OUT_DEG`` or more (``atan(|b| + 3 se)`` below it); False when too few whole
    stripes are seen (hidden or cut ends, fewer than three stripes) or the band edges disagree.

    Each stripe's columns (runs of the across-stripe profile) minus the adjacent gaps' columns
    give a paint-contrast profile along the stripe (shading and the local background cancel);
    its half-level run gives the stripe's ends and centre. A Theil–Sen line through the centres,
    refitted on the inliers, gives ``b``. Reported only with ≥ 3 inlier stripes, a residual rms
    ≤ 0.25 m, ``|atan b| ≥ 1.5°``, ``|b| ≥ 3`` standard errors, stripes of one length and
    the lines through the stripe starts and through the stripe ends parallel (a parallelogram;
    a stripe set cut by an image edge, a tree or a footprint edge is not). ``valid`` (pixels
    with data) keeps stripe ends from being taken at the edge of the image data.
    """
    bt = 0.25
    u, t = _frame_axes(win, cx, cy, phi, 1.0, bt)
    if len(u) < 8 or len(t) < 8:
        return 0.0, False
    R = _rotated(n, cx, cy, phi, u, t)
    V = _rotated(win, cx, cy, phi, u, t) > 0.2
    if valid is not None:
        V &= _rotated(valid.astype(np.float32), cx, cy, phi, u, t) > 0.999
    cnt = V.sum(axis=0)
    p = np.where(cnt > 0, (R * V).sum(axis=0) / np.maximum(cnt, 1), 0.0)
    has = cnt >= max(3.0, 0.05 * float(cnt.max()))
    runs = _stripe_columns(p, has, t, bt, gsd, period_px)
    if len(runs) < 3:
        return 0.0, False
    close = max(1, int(round(0.4 / gsd)))
    sm = max(0.1 / gsd, 0.5)
    tc_l, uc_l, lens_l, st_l, en_l = [], [], [], [], []
    for k, (j0, j1) in enumerate(runs):
        w = j1 - j0
        c0, c1 = j0 + int(round(0.2 * w)), j1 - int(round(0.2 * w))
        if c1 <= c0:
            c0, c1 = j0, j1
        gaps = []
        if k > 0:
            g0, g1 = runs[k - 1][1], j0
            gaps.append((g0 + int(round(0.2 * (g1 - g0))), g1 - int(round(0.2 * (g1 - g0)))))
        if k < len(runs) - 1:
            g0, g1 = j1, runs[k + 1][0]
            gaps.append((g0 + int(round(0.2 * (g1 - g0))), g1 - int(round(0.2 * (g1 - g0)))))
        gaps = [(a, b) for a, b in gaps if b > a]
        if not gaps:
            continue
        vs = V[:, c0:c1]
        ns = vs.sum(axis=1)
        ms = (R[:, c0:c1] * vs).sum(axis=1) / np.maximum(ns, 1)
        gv = np.concatenate([V[:, a:b] for a, b in gaps], axis=1)
        gr = np.concatenate([R[:, a:b] for a, b in gaps], axis=1)
        ng = gv.sum(axis=1)
        mg = (gr * gv).sum(axis=1) / np.maximum(ng, 1)
        ok = (ns >= 0.5 * (c1 - c0)) & (ng >= 0.5 * gv.shape[1])
        q = np.where(ok, ms - mg, 0.0).astype(np.float32)
        wq = _gauss(ok.astype(np.float32)[:, None], sm)[:, 0]
        q = np.where(ok, _gauss(q[:, None], sm)[:, 0] / np.maximum(wq, 1e-6), 0.0)
        ext = _stripe_extent(q, ok, close)
        if ext is None:
            continue
        s, e = ext
        tc_l.append(float(t[j0] + t[j1 - 1]) / 2.0)
        uc_l.append(float(u[0]) + 0.5 * (s + e) * float(u[1] - u[0]))
        st_l.append(float(u[0]) + s * float(u[1] - u[0]))
        en_l.append(float(u[0]) + e * float(u[1] - u[0]))
        lens_l.append(e - s)
    if len(tc_l) < 3:
        return 0.0, False
    tc, uc, lens, st, en = (np.array(v) for v in (tc_l, uc_l, lens_l, st_l, en_l))
    ml = float(np.median(lens))
    keep = (lens >= 0.75 * ml) & (lens <= 1.33 * ml)  # shortened (occluded) or merged stripes
    if keep.sum() < 3:
        return 0.0, False
    tc, uc, st, en = tc[keep], uc[keep], st[keep], en[keep]
    b, se, rms, inl = _robust_line(tc, uc, floor=0.15 / gsd)
    if inl.sum() < 3 or rms > 0.25 / gsd or not np.isfinite(se):
        return 0.0, False
    if abs(math.degrees(math.atan(b))) < _MIN_SKEW_DEG or abs(b) < 3.0 * se:
        return 0.0, bool(math.degrees(math.atan(abs(b) + 3.0 * se)) < _BAND_RULED_OUT_DEG)
    # both band edges (stripe starts, stripe ends) must follow the band, a parallelogram: each
    # skewed alike (a stripe set cut by an image edge, a tree or a vehicle has one edge straight)
    bs, ses = _robust_line(tc[inl], st[inl], floor=0.15 / gsd)[:2]
    be, see = _robust_line(tc[inl], en[inl], floor=0.15 / gsd)[:2]
    ang = [math.degrees(math.atan(v)) for v in (b, bs, be)]
    if min(abs(a) for a in ang) < _MIN_SKEW_DEG or len({a > 0 for a in ang}) > 1:
        return 0.0, False
    tol = max(3.0, 2.0 * math.degrees(math.hypot(ses, see)) / (1.0 + b * b))
    if max(ang) - min(ang) > tol:
        return 0.0, False
    return float(b), True


def _run_length_ratio(n: np.ndarray, win: np.ndarray, cx: float, cy: float, phi: float) -> float:
    """Length-weighted mean run length of paint (normalised value > 0.5) along ``phi`` over
    that along ``phi + 90``: stripes are much longer than wide, so > 1 on the stripe direction
    and < 1 on the walking direction (a 90°-swapped estimate)."""
    u, t = _frame_axes(win, cx, cy, phi, 1.0, 1.0)
    if len(u) < 4 or len(t) < 4:
        return 1.0
    paint = (_rotated(n, cx, cy, phi, u, t) > 0.5) & (_rotated(win, cx, cy, phi, u, t) > 0.5)

    def mean_run(b: np.ndarray) -> float:  # runs along axis 1
        z = np.zeros((b.shape[0], 1), np.int8)
        d = np.diff(np.concatenate([z, b.astype(np.int8), z], axis=1), axis=1)
        lens = (np.flatnonzero(d.ravel() == -1) - np.flatnonzero(d.ravel() == 1)).astype(float)
        return float((lens * lens).sum() / lens.sum()) if lens.size else 0.0

    along, across = mean_run(paint.T), mean_run(paint)
    return along / across if across > 0 else 1.0


def _end_sharpness(n: np.ndarray, win: np.ndarray, cx: float, cy: float, phi: float) -> float:
    """Sharpness of the band's long sides (the stripe ends) in the stripe frame at ``phi``: the
    stripe-correlation profile along the stripes rises and falls steeply at the stripe ends when
    ``phi`` is the stripe direction of an ordinary (unskewed) crossing."""
    u, t = _frame_axes(win, cx, cy, phi, 1.0, 0.5)
    if len(u) < 8 or len(t) < 8:
        return 0.0
    R = _rotated(n, cx, cy, phi, u, t)
    W = _rotated(win, cx, cy, phi, u, t)
    wt = W.sum(axis=0)
    pt = np.where(wt > 1e-6, (R * W).sum(axis=0) / np.maximum(wt, 1e-6), 0.0)
    pc = (pt - (pt * wt).sum() / max(wt.sum(), 1e-9)) * (wt > 0.05 * wt.max())
    q = (R * W * pc[None, :]).sum(axis=1) / max(float((W * np.abs(pc)[None, :]).sum(axis=1).max()), 1e-9)
    q = _gauss(q.astype(np.float32)[:, None], 0.7)[:, 0]
    d = np.diff(q)
    hi = float(np.percentile(q, 90))
    if hi <= 0 or len(d) < 2:
        return 0.0
    return float((d.max() - d.min()) / hi)


# --------------------------------------------------------------------------------------------
# generative stripe model (final refinement at coarse GSD)


def _smooth_step(z: np.ndarray) -> np.ndarray:
    """Gaussian CDF (tanh approximation, error < 2e-4): a step blurred by the pixel and PSF.

    ``0.5 * (1 + tanh(0.7978846 * (z + 0.044715 * z * z * z)))`` evaluated in one buffer, the
    operations in the same order (the same bits as the expression, without its temporaries).
    """
    a = np.multiply(z, 0.044715)
    a *= z
    a *= z
    a += z
    a *= 0.7978846
    np.tanh(a, out=a)
    a += 1.0
    a *= 0.5
    return a


# parameter indices of the stripe model
_PHI, _T0, _PER, _WID, _U0, _U1, _LSIG, _SHEAR = range(8)
#: Finite-difference steps (degrees, px, px, px, px, px, log px, shear).
_MODEL_STEPS = np.array([0.03, 0.05, 0.03, 0.05, 0.1, 0.1, 0.03, 0.002])


#: Parts of the stripe model kept for reuse, by part (see :meth:`_StripeModel._memo`): the base
#: parameter set's, those of one Jacobian sweep (eight parameters) and of a trial step
_MODEL_PARTS_KEPT = {"t": 3, "u": 4, "eu": 8, "stripes": 8}


class _StripeModel:
    """Parametric zebra rendered at the image's pixel grid, fitted to the high-passed log image.

    Stripe ``k`` covers ``t ∈ [t0 + k·P, t0 + k·P + w]`` across and ``u − b·t ∈ [u0, u1]``
    along the stripes (``t``, ``u`` in px about the centre at angle ``phi``; ``b`` is the band
    shear of a diagonal crossing). Each edge is a step blurred by a Gaussian of σ px (the pixel's
    own area, σ² = 1/12, plus the PSF), so pixelation and blur are part of the model. The data
    are log intensity (shading is then additive and paint contrast shade-invariant) minus its
    local mean (the same masked Gaussian as :func:`_normalise`); every model column is filtered
    in the same way, so the smooth background drops out exactly. Linear parameters, solved by
    weighted least squares for every nonlinear parameter set (variable projection): one gain per
    stripe (fading, missing stripes), two gain gradients (along and across) and a constant.
    Tukey weights, re-estimated every iteration, drop vehicles, blotches and shadow edges.
    """

    def __init__(self, gray: np.ndarray, win: np.ndarray, cx: float, cy: float, gsd: float):
        rows, cols = np.nonzero(win > 1e-3)
        r0, r1, c0, c1 = rows.min(), rows.max() + 1, cols.min(), cols.max() + 1
        sl = (slice(r0, r1), slice(c0, c1))
        self.m = (win[sl] > 1e-3).astype(np.float32)
        self.sel = self.m > 0
        self.sig = max(0.7 / gsd, 1.5)
        self.wm = _gauss(self.m, self.sig) + 1e-6
        lg = np.log(gray[sl].astype(np.float32) + 10.0)
        self.data = self._hp(lg)[self.sel].astype(np.float64)
        yy, xx = np.mgrid[r0:r1, c0:c1]
        self.x = (xx + 0.5 - cx)[self.sel].astype(np.float32)
        self.y = (yy + 0.5 - cy)[self.sel].astype(np.float32)
        self.w0 = win[sl][self.sel].astype(np.float64)
        self._img = np.zeros(self.m.shape, np.float32)
        self._wm_sel = self.wm[self.sel]
        self._key: bytes | None = None
        self._cols = np.empty((0, 0))
        self._raw_key: bytes | None = None
        self._raw = np.empty((0, 0), np.float32)
        self._parts: dict[str, dict[tuple, Any]] = {}

    def _hp(self, img: np.ndarray) -> np.ndarray:
        return img - _gauss(img * self.m, self.sig) / self.wm

    def raw(self, th: np.ndarray, ks: np.ndarray) -> np.ndarray:
        """Unfiltered model columns at the footprint pixels: one per stripe, two gain gradients.

        The last parameter set's columns are kept (the fit asks for them again for the Jacobian's
        base model); the returned array is not to be written to.
        """
        key = np.asarray(th, float).tobytes() + np.asarray(ks).tobytes()
        if key != self._raw_key:
            self._raw = self._raw_columns(th, ks)
            self._raw_key = key
        return self._raw

    def _memo(self, key: tuple, make: Any) -> Any:
        """``make()``, kept under ``key`` (the part's name and the exact bits of the parameters it
        depends on) for the next calls.

        The Jacobian varies one parameter at a time, so most of a model's parts (the pixels'
        frame, the along-stripe envelope, the across-stripe profiles) recur bit for bit; of each
        part the :data:`_MODEL_PARTS_KEPT` last used are kept.
        """
        cache = self._parts.setdefault(key[0], {})
        v = cache.pop(key, None)
        if v is None:
            v = make()
        cache[key] = v
        while len(cache) > _MODEL_PARTS_KEPT[key[0]]:
            del cache[next(iter(cache))]
        return v

    def _raw_columns(self, th: np.ndarray, ks: np.ndarray) -> np.ndarray:
        f32 = np.float32
        th = np.asarray(th, float)
        phi, shear, lsig = float(th[_PHI]), float(th[_SHEAR]), float(th[_LSIG])

        def bits(*idx: int) -> bytes:  # the parameters' exact bits (0.0 and -0.0 differ)
            return th[list(idx)].tobytes()

        def frame_t() -> np.ndarray:
            vx, vy = _direction(phi + 90.0)
            return self.x * f32(vx) + self.y * f32(vy)

        t = self._memo(("t", bits(_PHI)), frame_t)

        def frame_u() -> np.ndarray:
            ux, uy = _direction(phi)
            return self.x * f32(ux) + self.y * f32(uy) - f32(shear) * t

        u = self._memo(("u", bits(_PHI, _SHEAR)), frame_u)
        s = f32(1.0 / math.exp(lsig))
        u0, u1 = float(th[_U0]), float(th[_U1])
        eu = self._memo(("eu", bits(_PHI, _SHEAR, _LSIG, _U0, _U1)),
                        lambda: _smooth_step((u - f32(u0)) * s) - _smooth_step((u - f32(u1)) * s))
        per, wid, sig = float(th[_PER]), float(th[_WID]), 1.0 / float(s)
        reach = int(math.ceil((wid + 8.0 * sig) / per)) + 1  # stripes within 4 σ of a pixel
        K = len(ks)
        t0 = float(th[_T0])
        key = ("stripes", bits(_PHI, _LSIG, _T0, _PER, _WID), np.asarray(ks).tobytes())
        if reach >= K:
            def dense() -> np.ndarray:
                ta = (t[:, None] - (th[_T0] + ks * th[_PER]).astype(f32)[None, :]) * s
                return _smooth_step(ta) - _smooth_step(ta - f32(wid) * s)

            S = self._memo(key, dense) * eu[:, None]
            tot = S.sum(axis=1)
            return np.concatenate([S, (tot * t / f32(50.0))[:, None], (tot * u / f32(50.0))[:, None]],
                                  axis=1)

        # only the stripes next to each pixel (the others contribute < 1e-4): per offset, the
        # flat indices into S, the pixels concerned and their across-stripe profile
        def sparse() -> list[tuple[np.ndarray, np.ndarray, np.ndarray]]:
            kmin = np.floor((t - f32(t0 + wid + 4.0 * sig)) / f32(per)).astype(np.int64)
            rows = np.arange(len(t))
            parts = []
            for o in range(reach + 1):
                k = kmin + o
                j = k - int(ks[0])
                ok = (j >= 0) & (j < K)
                ta = (t[ok] - (f32(t0) + k[ok].astype(f32) * f32(per))) * s
                parts.append((rows[ok] * (K + 2) + j[ok], ok,
                              _smooth_step(ta) - _smooth_step(ta - f32(wid) * s)))
            return parts

        S = np.zeros((len(t), K + 2), np.float32)
        flat_s = S.reshape(-1)
        for flat, ok, prof in self._memo(key, sparse):
            flat_s[flat] = prof * eu[ok]
        tot = S[:, :K].sum(axis=1)
        S[:, K] = tot * t / f32(50.0)
        S[:, K + 1] = tot * u / f32(50.0)
        return S

    def _hp_sel(self, v: np.ndarray) -> np.ndarray:
        """:meth:`_hp` of footprint values ``v``, at the footprint pixels.

        The image is 0 off the footprint and ``v`` on it, so ``img * m`` is ``img`` itself (to the
        bit), and only the footprint's pixels of ``img - blur / wm`` are computed.
        """
        self._img[self.sel] = v
        blur = _gauss(self._img, self.sig)
        return self._img[self.sel] - blur[self.sel] / self._wm_sel

    def columns(self, th: np.ndarray, ks: np.ndarray) -> np.ndarray:
        """High-passed model columns (one per stripe, two gain gradients) and a constant; the
        last parameter set's columns are cached (the fit asks for them up to three times)."""
        key = np.asarray(th, float).tobytes() + np.asarray(ks).tobytes()
        if key == self._key:
            return self._cols
        S = self.raw(th, ks)
        out = np.empty((S.shape[0], S.shape[1] + 1))
        for j in range(S.shape[1]):
            out[:, j] = self._hp_sel(S[:, j])
        out[:, -1] = 1.0
        self._key, self._cols = key, out
        return out

    def solve(self, th: np.ndarray, ks: np.ndarray, wt: np.ndarray):
        """Linear gains by weighted least squares: ``(residual, gains, columns, normal matrix)``."""
        A = self.columns(th, ks)
        Aw = A * wt[:, None]
        H = Aw.T @ A
        H[np.diag_indices_from(H)] += 1e-9 * (np.trace(H) + 1e-12)
        g = np.linalg.solve(H, Aw.T @ self.data)
        return self.data - A @ g, g, A, H

    def residual(self, th: np.ndarray, ks: np.ndarray, wt: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        r, g = self.solve(th, ks, wt)[:2]
        return r, g

    def tukey(self, r: np.ndarray) -> np.ndarray:
        sig = 1.4826 * float(np.median(np.abs(r[self.w0 > 0.05])))
        z = np.clip(np.abs(r) / (4.685 * max(sig, 1e-4)), 0.0, 1.0)
        return self.w0 * (1.0 - z * z) ** 2

    def _clamp(self, th: np.ndarray) -> np.ndarray:
        th[_PER] = max(th[_PER], 2.0)
        th[_WID] = float(np.clip(th[_WID], 0.15 * th[_PER], 0.85 * th[_PER]))
        th[_LSIG] = float(np.clip(th[_LSIG], math.log(0.3), math.log(2.5)))
        return th

    def fit(self, th: np.ndarray, ks: np.ndarray, free: list[int], n_iter: int,
            tol_deg: float = 0.005) -> tuple[np.ndarray, np.ndarray]:
        """Levenberg–Marquardt over the ``free`` parameters with Kaufman's variable-projection
        Jacobian (forward differences of the combined model at the current gains, filtered once
        per parameter), Tukey weights re-estimated after every step; stops when the angle step
        is below ``tol_deg``. Returns ``(params, weights)``."""
        th = np.array(th, float)
        wt = self.tukey(self.residual(th, ks, self.w0)[0])
        lam = 1e-3
        for _ in range(n_iter):
            sw = np.sqrt(wt)
            r0, g, A, Hl = self.solve(th, ks, wt)
            r0 = r0 * sw
            c0 = float(r0 @ r0)
            # Kaufman's variable-projection Jacobian: d(model)/d(param) at the current gains
            # (one filtered image per parameter), projected off the span of the linear columns
            m0 = self.raw(th, ks) @ g[:-1]
            V = np.empty((len(r0), len(free)))
            for j, k in enumerate(free):
                th2 = th.copy()
                th2[k] += _MODEL_STEPS[k]
                V[:, j] = self._hp_sel((self.raw(th2, ks) @ g[:-1] - m0) / _MODEL_STEPS[k])
            C = np.linalg.solve(Hl, (A * wt[:, None]).T @ V)
            J = -(V - A @ C) * sw[:, None]
            H, gr = J.T @ J, J.T @ r0
            step = None
            for _try in range(5):
                d = -np.linalg.solve(H + lam * np.diag(np.diag(H) + 1e-12), gr)
                th2 = th.copy()
                th2[free] += d
                th2 = self._clamp(th2)
                r2 = self.residual(th2, ks, wt)[0] * sw
                if float(r2 @ r2) < c0:
                    th, lam, step = th2, max(lam / 3.0, 1e-6), d
                    break
                lam *= 10.0
            wt = self.tukey(self.residual(th, ks, self.w0)[0])
            if step is None or (free[0] == _PHI and abs(step[0]) < tol_deg):
                break
        return th, wt


def _model_start(n: np.ndarray, win: np.ndarray, cx: float, cy: float, phi: float,
                 per_px: float, gsd: float, shear: float):
    """Starting stripe-model parameters from the stripe frame at ``phi``: stripe columns of the
    across-stripe profile (phase, period, width) and the paint-minus-gap profile along the
    stripes (extent). Returns ``(params, stripe indices)`` or None."""
    bt = 0.25
    u, t = _frame_axes(win, cx, cy, phi, 1.0, bt, shear=shear)
    if len(u) < 8 or len(t) < 8:
        return None
    R = _rotated(n, cx, cy, phi, u, t, shear=shear)
    V = _rotated(win, cx, cy, phi, u, t, shear=shear) > 0.2
    cnt = V.sum(axis=0)
    prof = np.where(cnt > 0, (R * V).sum(axis=0) / np.maximum(cnt, 1), 0.0)
    has = cnt >= max(3.0, 0.05 * float(cnt.max()))
    runs = _stripe_columns(prof, has, t, bt, gsd, per_px)
    if len(runs) >= 3:
        a = t[runs[:, 0]] - bt / 2
        e = t[runs[:, 1] - 1] + bt / 2
        k = np.round((a - a[0]) / per_px)
        t0, per = np.linalg.lstsq(np.stack([np.ones_like(k), k], 1), a, rcond=None)[0]
        wid = float(np.median(e - a))
        cols = np.zeros(len(t), bool)
        for j0, j1 in runs:
            cols[j0:j1] = True
        gaps = (t >= a[0]) & (t <= e[-1]) & ~cols
    else:  # no clean stripe runs (blur, clutter, a slightly wrong angle): the grating's phase
        if not has.any():
            return None
        ph = 2.0 * math.pi * t / per_px
        c = complex((prof * has * np.cos(ph)).sum(), (prof * has * np.sin(ph)).sum())
        tc = math.atan2(c.imag, c.real) / (2.0 * math.pi) * per_px  # a paint centre
        per, wid = per_px, 0.45 * per_px
        t_lo, t_hi = float(t[has].min()), float(t[has].max())
        k = np.arange(math.ceil((t_lo - tc) / per), math.floor((t_hi - tc) / per) + 1, dtype=float)
        if len(k) < 3:
            return None
        t0 = tc - wid / 2.0
        cols = has & (np.cos(ph - math.atan2(c.imag, c.real)) > 0.3)
        gaps = has & ~cols

    def mean_rows(c: np.ndarray) -> np.ndarray:
        nv = V[:, c].sum(axis=1)
        return np.where(nv > 0, (R[:, c] * V[:, c]).sum(axis=1) / np.maximum(nv, 1), 0.0)

    q = mean_rows(cols) - mean_rows(gaps)
    above = q > 0.5 * np.percentile(q, 95)
    # rows where the stripes have no data (a dark opaque area, a declared mask across them) do
    # not end the stripes: the extent spans them (a bus over the middle leaves two rows of stubs)
    hidden = V[:, cols].sum(axis=1) == 0
    seen = np.flatnonzero(above)
    if len(seen) == 0:
        return None
    rr = _runs(above | hidden)
    lo, hi = np.searchsorted(seen, rr[:, 0]), np.searchsorted(seen, rr[:, 1]) - 1
    keep = hi >= lo  # each run from its first to its last seen row (hidden ends trimmed)
    rr = np.stack([seen[lo[keep]], seen[hi[keep]] + 1], axis=1)
    j = int(np.argmax(rr[:, 1] - rr[:, 0]))
    th = np.array([phi, t0, per, wid, u[rr[j, 0]] - 0.5, u[rr[j, 1] - 1] + 0.5, math.log(0.6),
                   shear])
    return th, np.arange(int(k.min()) - 1, int(k.max()) + 2)


def _model_refine(p: _Prepared, n: np.ndarray, win: np.ndarray, phi: float, per_px: float,
                  shear: float, n_iter: int = 15, tol_deg: float = 0.005
                  ) -> tuple[float, float, dict] | None:
    """Fit :class:`_StripeModel` from the estimate ``(phi, shear)``; returns the fitted
    ``(phi, shear, info)`` or None when it cannot be set up."""
    start = _model_start(n, win, p.cx, p.cy, phi, per_px, p.gsd, shear)
    if start is None:
        return None
    th, ks = start
    model = _StripeModel(p.gray, win, p.cx, p.cy, p.gsd)
    shape = [_T0, _PER, _WID, _U0, _U1, _LSIG]
    th, _ = model.fit(th, ks, shape, 3)
    free = [_PHI, *shape] + ([_SHEAR] if shear != 0.0 else [])
    th, wt = model.fit(th, ks, free, n_iter, tol_deg)
    r, g = model.residual(th, ks, wt)
    r2 = 1.0 - float((wt * r * r).sum()) / max(float((wt * model.data ** 2).sum()), 1e-12)
    # a fit of inverted polarity (the gaps as dark stripes) is as good a grating: gains by sign
    inverted = float(np.median(g[:len(ks)])) < 0.0
    gains = g[:len(ks)] * (-1.0 if inverted else 1.0)
    strong = int((gains > 0.3 * max(float(np.percentile(gains, 75)), 1e-9)).sum())
    info = {"r2": r2, "stripes": strong, "sigma": math.exp(th[_LSIG]), "params": th, "ks": ks,
            "skew_gain": float("inf"), "inverted": inverted, "polarity_agree": False}
    c = (4.685 * 1.4826 * float(np.median(np.abs(r[model.w0 > 0.05])))) ** 2
    cost1 = float((model.w0 * np.minimum(r * r, c)).sum())
    d_inv = _signed_half(th[_PHI] - phi)
    if _MODEL_INV_MAX_DEG < abs(d_inv) <= _MODEL_MAX_DEG and inverted:
        # the other polarity hypothesis from the same grating: paint in the fitted gaps, refitted
        # with the angle free; the correction is confirmed when it also moves the angle the same
        # way by more than _MODEL_INV_MAX_DEG and ends within as many degrees of the inverted fit
        thn = th.copy()
        thn[_T0], thn[_WID] = th[_T0] + th[_WID], th[_PER] - th[_WID]
        thn = model._clamp(thn)
        ksn = np.arange(int(ks[0]) - 1, int(ks[-1]) + 1)
        thn, _ = model.fit(thn, ksn, shape, 3)
        thn, wtn = model.fit(thn, ksn, free, n_iter, tol_deg)
        gn = model.residual(thn, ksn, wtn)[1]
        d_n = _signed_half(thn[_PHI] - phi)
        info["polarity_agree"] = bool(
            float(np.median(gn[:len(ksn)])) > 0.0 and d_n * d_inv > 0.0
            and abs(d_n) > _MODEL_INV_MAX_DEG
            and abs(_signed_half(thn[_PHI] - th[_PHI])) <= _MODEL_INV_MAX_DEG)
    if shear != 0.0 and abs(math.degrees(math.atan(th[_SHEAR]))) < _MODEL_SKEW_TEST_DEG:
        # a small skew must clearly beat the unskewed model (same robust cost, common scale)
        th0 = th.copy()
        th0[_SHEAR] = 0.0
        th0, _ = model.fit(th0, ks, [_PHI, *shape], 8)
        r0 = model.residual(th0, ks, wt)[0]
        cost0 = float((model.w0 * np.minimum(r0 * r0, c)).sum())
        info["skew_gain"] = cost0 / max(cost1, 1e-12) - 1.0
        info["unskewed_phi"] = _undirected(th0[_PHI])
    return _undirected(th[_PHI]), float(th[_SHEAR]), info


def _model_take(fit: tuple[float, float, dict]) -> tuple[float, float]:
    """The accepted fit's ``(phi, shear)``; unskewed when a small skew does not clearly help."""
    if fit[2]["skew_gain"] < _MODEL_SKEW_GAIN:
        return fit[2]["unskewed_phi"], 0.0
    return fit[0], fit[1]


def _model_near(info: dict, dphi: float) -> bool:
    """Whether a fit's angle change ``dphi`` may be taken: ≤ ``_MODEL_MAX_DEG`` (≤
    ``_MODEL_FEW_MAX_DEG`` with only three strong stripes); for a fit of inverted polarity ≤
    ``_MODEL_INV_MAX_DEG``, or ≤ ``_MODEL_MAX_DEG`` when the normal-polarity refit confirms the
    correction (``polarity_agree``, see :func:`_model_refine`): two fits on complementary edge
    sets then make the same change, so the three-stripe limit does not apply."""
    d = abs(_signed_half(dphi))
    if info["inverted"] and info["polarity_agree"]:
        return d <= _MODEL_MAX_DEG
    if info["stripes"] < 4 and d > _MODEL_FEW_MAX_DEG:
        return False  # three stripes give little leverage for a large correction
    return d <= (_MODEL_INV_MAX_DEG if info["inverted"] else _MODEL_MAX_DEG)


def _model_ok(info: dict) -> bool:
    """A credible stripe-model fit: enough variance explained, at least three stripes."""
    return info["r2"] >= _MODEL_MIN_R2 and info["stripes"] >= 3


#: Half-width (degrees) of the grating search around each spectral peak.
_COARSE_HALF_DEG = 8.0
#: At or above this working GSD (m/px), a band skew of at most ``_BAND_CHECK_DEG`` is taken as
#: evidence of a biased stripe angle (see :func:`_estimate_default`).
_BAND_CHECK_GSD = 0.15
_BAND_CHECK_DEG = 6.0
_END_MARGIN = 1.15
#: A stripe-model skew below this (degrees) is kept only when it lowers the robust cost by
#: ``_MODEL_SKEW_GAIN`` (relative) against the model refitted without skew.
_MODEL_SKEW_TEST_DEG = 10.0
_MODEL_SKEW_GAIN = 0.1
#: The stripe model refines the angle at the working GSD at or above this GSD (m/px); finer
#: images are fitted on a copy at ``_MODEL_FINE_GSD`` (see ``_MODEL_FINE``).
_MODEL_GSD = 0.11
#: The stripe model's angle is taken when within this many degrees of the estimate, its fit
#: explains at least ``_MODEL_MIN_R2`` of the (weighted) high-passed image and ≥ 3 stripes have a
#: clear gain; below ``_MODEL_SWAP_R2`` the 90°-swapped direction is also tried, and taken when
#: its fit explains ≥ ``_MODEL_SWAP_MIN_R2`` and ≥ ``_MODEL_SWAP_GAIN`` × as much.
_MODEL_MAX_DEG = 7.0
#: ... or within this many degrees when the fit has inverted polarity (gaps as dark stripes),
#: unless the normal-polarity refit confirms the larger change (see :func:`_model_near`).
_MODEL_INV_MAX_DEG = 1.5
#: With fewer than four strong stripes the change may be at most this many degrees.
_MODEL_FEW_MAX_DEG = 2.5
_MODEL_MIN_R2 = 0.2
_MODEL_SWAP_R2 = 0.5
_MODEL_SWAP_MIN_R2 = 0.3
_MODEL_SWAP_GAIN = 1.5


#: Below ``_MODEL_GSD``: "all" runs the stripe model at every crossing, "skew" only where the
#: band fit found a skew (the lattice ambiguity of a sheared stripe set), "none" never.
_MODEL_FINE = "all"
#: ... and on a copy area-averaged to this GSD (m/px).
_MODEL_FINE_GSD = 0.15
#: Below ``_MODEL_GSD`` the stripe model only chooses the basin: when its angle is more than this
#: many degrees from the estimate, the edge fit is restarted there (its result is taken when it
#: stays within as many degrees of the model's).
_MODEL_FINE_SWITCH_DEG = 1.0
#: ... with at most this many full iterations (it needs only the basin, not the last 0.05°).
_MODEL_FINE_ITER = 6


def _model_fine(shear: float) -> bool:
    """Whether the stripe model runs on a crossing finer than ``_MODEL_GSD`` (band shear ``shear``)."""
    return _MODEL_FINE == "all" or (_MODEL_FINE == "skew" and shear != 0.0)


#: Dark, opaque areas (a black bus or truck roof, a building shadow deep enough to hide the
#: paint, an undeclared black no-data collar): the side (m) of the box in which the grey level
#: is nearly uniform, its largest standard deviation (grey levels), the largest level relative
#: to the road (the lower quartile of the other analysed pixels), the least area (m² and
#: fraction of the analysed pixels) and the rim (px) also set aside around it.
_OPAQUE_BOX_M = 1.0
_OPAQUE_MAX_STD = 5.0
_OPAQUE_MAX_REL = 0.3
_OPAQUE_MIN_M2 = 2.0
_OPAQUE_MIN_FRAC = 0.05
_OPAQUE_RIM_PX = 2


def _model_image(p: _Prepared, n: np.ndarray, win: np.ndarray) -> tuple[_Prepared, np.ndarray, np.ndarray]:
    """What the stripe model is fitted on: ``(p, n, win)`` as they are, or below ``_MODEL_GSD``
    an area-averaged copy at ``_MODEL_FINE_GSD`` (stripes stay >= 3 px wide) with its window and
    normalised image. Returns ``(prepared, window, normalised)``."""
    if p.gsd >= _MODEL_GSD:
        return p, win, n
    q = _downsample(p, _MODEL_FINE_GSD)
    wq = _window(q)
    return q, wq, _normalise(q.gray, q.gsd, None if q.mask is None else (wq > 0))


def _model_credible(fit: tuple | None, phi0: float) -> TypeGuard[tuple[float, float, dict]]:
    """A stripe-model fit (from :func:`_model_refine`, started at ``phi0``) that is good and stayed
    in its basin."""
    return fit is not None and _model_ok(fit[2]) and _model_near(fit[2], fit[0] - phi0)


#: Candidate choice by the stripe model (see :func:`_model_choice`): candidates scoring at least
#: this fraction of the best one are fitted ...
_CHOICE_RATIO = 0.35
#: ... and one is taken instead of the best-scoring one when its fit explains at least this
#: fraction (R²) of the high-passed image ...
_CHOICE_MIN_R2 = 0.75
#: ... and this much more than the best-scoring candidate's fit. Candidates within
#: ``_CHOICE_MIN_SEP_DEG`` of the best one (two spectral peaks refined to the same stripes) are
#: not fitted.
_CHOICE_GAIN = 0.05
_CHOICE_MIN_SEP_DEG = 3.0
#: A candidate's fit confirms it only when it ends within this many degrees of it (fits started
#: on a lattice direction through two rows of stubs move towards the stripes, 4-15°).
_CHOICE_STAY_DEG = 1.5


def _model_choice(p: _Prepared, n: np.ndarray, win: np.ndarray,
                  cands: list[tuple[float, float, float]]) -> tuple[float, float, float]:
    """The spectral candidate ``(phi, f, score)`` to refine: the best-scoring one, unless another
    scores at least ``_CHOICE_RATIO`` × as much and its stripe model (step 7's, unsheared, on the
    copy at ``_MODEL_FINE_GSD`` below ``_MODEL_GSD``) is credible, stays near it and explains
    ≥ ``_CHOICE_MIN_R2`` and ``_CHOICE_GAIN`` more of the image than the best one's (only
    candidates ≥ ``_CHOICE_MIN_SEP_DEG`` from the best one are considered).

    The score (edge evidence × grating power) can prefer a lattice direction through two rows of
    stripe stubs (a bus along the walking direction over the middle of the stripes) over the
    stripes themselves; the model of stripes with one pair of ends explains the stubs only along
    the true direction. Costs one model fit per close candidate (none when the others score
    below ``_CHOICE_RATIO`` × the best, as on most crossings).
    """
    best = max(cands, key=lambda c: c[2])
    close = [c for c in cands if c[1] > 0 and c[2] >= _CHOICE_RATIO * best[2]
             and abs(_signed_half(c[0] - best[0])) >= _CHOICE_MIN_SEP_DEG]
    if not close or best[1] <= 0:
        return best
    q, wq, nq = _model_image(p, n, win)
    s = q.gsd / p.gsd

    def fit_r2(c: tuple[float, float, float], *, strict: bool) -> float:
        fit = _model_refine(q, nq, wq, c[0], 1.0 / (c[1] * s), 0.0, _MODEL_FINE_ITER, 0.05)
        if fit is None or (strict and not (_model_credible(fit, c[0])
                                           and abs(_signed_half(fit[0] - c[0])) <= _CHOICE_STAY_DEG)):
            return 0.0
        return fit[2]["r2"]

    r_best = fit_r2(best, strict=False)
    chosen, r_chosen = best, max(r_best + _CHOICE_GAIN, _CHOICE_MIN_R2)
    for c in close:
        r = fit_r2(c, strict=True)
        if r >= r_chosen:
            chosen, r_chosen = c, r
    return chosen


def _opaque_dark(p: _Prepared) -> np.ndarray | None:
    """Pixels of large, nearly uniform areas far darker than the road, or None when there are none.

    Such an area shows no paint, but its straight edge is the strongest edge of the window: the
    spectrum offers it as a stripe candidate and the stripe model fits its stripe ends to it.
    An area counts when every box of ``_OPAQUE_BOX_M`` inside it has a grey standard deviation
    under ``_OPAQUE_MAX_STD`` and a mean under ``_OPAQUE_MAX_REL`` × the road's level (so shaded
    asphalt and paint, ×0.3–0.5, never count), and it covers ≥ ``_OPAQUE_MIN_M2`` and
    ≥ ``_OPAQUE_MIN_FRAC`` of the analysed pixels; it is returned grown back to its edge plus a
    rim of ``_OPAQUE_RIM_PX`` (the edge's anti-aliased and JPEG-ringing pixels).
    """
    g = p.gray
    H, W = g.shape
    k = max(3, int(round(_OPAQUE_BOX_M / p.gsd)) | 1)
    if H < k or W < k:
        return None
    mean = cv2.blur(g, (k, k), borderType=cv2.BORDER_REFLECT)
    var = cv2.blur(g * g, (k, k), borderType=cv2.BORDER_REFLECT) - mean * mean
    flat = var < _OPAQUE_MAX_STD ** 2
    region = np.ones((H, W), bool) if p.mask is None else p.mask
    if not (flat & region).any():
        return None
    ker = np.ones((k, k), np.uint8)
    near = cv2.dilate(flat.astype(np.uint8), ker).astype(bool)
    rest = g[region & ~near]
    if rest.size < max(16, 0.03 * int(region.sum())):
        return None  # (nearly) all flat: no road level to compare with
    road = float(np.percentile(rest, 25))
    core = flat & (mean < _OPAQUE_MAX_REL * road) & region
    if not core.any():
        return None
    grown: np.ndarray = cv2.dilate(core.astype(np.uint8), np.ones((k + 2 * _OPAQUE_RIM_PX,) * 2, np.uint8))
    near_core: np.ndarray = cv2.dilate(core.astype(np.uint8), ker)
    grown &= (g < 0.5 * road).astype(np.uint8) | near_core
    nl, labels, stats, _ = cv2.connectedComponentsWithStats(grown, connectivity=8)
    lab: np.ndarray = labels  # (cv2's hints: any Mat; it is the int32 label image)
    min_px = max(_OPAQUE_MIN_M2 / p.gsd ** 2, _OPAQUE_MIN_FRAC * float(region.sum()))
    keep = np.zeros(nl, bool)
    keep[1:] = stats[1:, cv2.CC_STAT_AREA] >= min_px
    if not keep.any():
        return None
    out = keep[lab]
    rim = 2 * _OPAQUE_RIM_PX + 1
    return cv2.dilate(out.astype(np.uint8), np.ones((rim, rim), np.uint8)).astype(bool)


def _without_opaque(p: _Prepared) -> _Prepared:
    """``p`` with its dark opaque areas (:func:`_opaque_dark`) taken out of ``mask`` and ``valid``."""
    dark = _opaque_dark(p)
    if dark is None:
        return p
    valid = ~dark if p.valid is None else (p.valid & ~dark)
    mask = valid if p.mask is None else (p.mask & valid)
    return _Prepared(p.gray, p.gsd, p.cx, p.cy, mask, p.footprint_given, valid)


def _estimate_default(p: _Prepared) -> OrientationResult:
    p = _without_opaque(_downsample(p))
    gsd = p.gsd
    win = _window(p)
    if float(win.sum()) < 16:
        return _nan_result("default")
    n = _normalise(p.gray, gsd, None if p.mask is None else (win > 0))
    # 1. coarse: stripe-band energy of the 2-D spectrum per walking direction
    angles = np.arange(0.0, 180.0, 0.5)
    sc, fpk, (bg_f, bg_p) = _spectrum_scores(n * win, gsd, angles)
    sc = np.convolve(np.concatenate([sc[-2:], sc, sc[:2]]), np.ones(5) / 5, mode="same")[2:-2]
    m = len(sc)
    peaks = [i for i in range(m) if sc[i] >= sc[i - 1] and sc[i] >= sc[(i + 1) % m]]
    peaks = sorted(peaks, key=lambda i: -sc[i])
    peaks = [i for i in peaks if sc[i] >= 0.25 * sc[peaks[0]]][:3] if peaks else [0]
    rows, cols = np.nonzero(win > 1e-3)
    r0, r1, c0, c1 = rows.min(), rows.max() + 1, cols.min(), cols.max() + 1
    wsub = win[r0:r1, c0:c1]
    grating = _Grating(wsub * n[r0:r1, c0:c1], np.arange(c0, c1) + 0.5 - p.cx,
                       np.arange(r0, r1) + 0.5 - p.cy, float(wsub.sum()))
    # 2. intermediate: the strongest stripe grating near each candidate, over angle and frequency
    # 3. fine: joint fit of all stripe edges; the candidate with the most stripe-edge evidence wins
    cands = []
    for i in peaks:
        phi0 = _undirected(angles[i] - 90.0)
        phi, f, _pw = grating.refine(phi0, float(fpk[i]), _COARSE_HALF_DEG, 0.15)
        phi, score = _edge_fit(n, win, p.cx, p.cy, phi, 1.0 / f if f > 0 else 1.1 / gsd)
        # stripe-edge evidence × grating power relative to the background at that frequency
        score *= grating.power(phi, f) * float(win.sum()) ** 2 / float(np.interp(f, bg_f, bg_p))
        cands.append((phi, f, score))
    # close scores: the candidate whose stripe model explains clearly more of the image
    best = _model_choice(p, n, win, cands)
    # a sanity check against the 90°-swapped gross error (the spectral candidates may hold the
    # walking direction only): along the stripes, paint runs are long
    ratio = _run_length_ratio(n, win, p.cx, p.cy, best[0])
    if ratio < 0.6:  # the true stripe direction gives 2.5-10 on the synthetic crossings
        phi0 = _undirected(best[0] + 90.0)
        f0 = grating._grid_peak("f", phi0, gsd / PERIOD_BAND_M[1], min(gsd / PERIOD_BAND_M[0], 0.49), 25)[0]
        phi2, f2, _pw = grating.refine(phi0, f0, _COARSE_HALF_DEG, 0.15)
        phi2, score2 = _edge_fit(n, win, p.cx, p.cy, phi2, 1.0 / f2 if f2 > 0 else 1.1 / gsd)
        ratio2 = _run_length_ratio(n, win, p.cx, p.cy, phi2)
        if ratio2 > 1.5 and ratio2 >= 3.0 * ratio:
            best = (phi2, f2, score2)
    phi, f, _ = best
    # the fundamental of a stripe pattern (duty 0.3-0.6) is stronger than its 2nd harmonic; on
    # pixel-aligned stripes the frequency search can settle on the harmonic (half the period)
    if f / 2.0 >= gsd / PERIOD_BAND_M[1] and grating.power(phi, f / 2.0) > grating.power(phi, f):
        f = grating._grid_peak("f", phi, 0.45 * f, 0.55 * f, 13)[0]
    period = gsd / f if f > 0 else float("nan")
    # 4. the walking direction: the band through the stripe centres (diagonal crossings); each
    # (angle, period) is fitted once: the last fit is asked again for band_measured below
    fits: dict[tuple[float, float], tuple[float, bool]] = {}

    def band(phi_: float, per_px: float) -> tuple[float, bool]:
        key = (float(phi_), float(per_px))
        if key not in fits:
            fits[key] = _band_fit(n, win, p.cx, p.cy, phi_, gsd, per_px, p.valid)
        return fits[key]

    shear = band(phi, 1.0 / f if f > 0 else 1.1 / gsd)[0]
    if shear != 0.0 and gsd >= _BAND_CHECK_GSD and abs(math.degrees(math.atan(shear))) <= _BAND_CHECK_DEG:
        # coarse GSD: a small "skew" is more likely a biased stripe angle than a skewed crossing
        # (those are skewed by 10-35°); the band's straight long sides are then perpendicular to
        # the stripes: accept the edge fit started there if it stays there
        ux, uy = _direction(phi)
        vx, vy = _direction(phi + 90.0)
        phi_b = _undirected(_angle_of(vx + shear * ux, vy + shear * uy) - 90.0)
        phi2, _ = _edge_fit(n, win, p.cx, p.cy, phi_b, 1.0 / f if f > 0 else 1.1 / gsd)
        if abs(_signed_half(phi2 - phi_b)) <= 0.75:
            shear2 = band(phi2, 1.0 / f if f > 0 else 1.1 / gsd)[0]
            if abs(shear2) < abs(shear):
                phi, shear = phi2, shear2
    if shear == 0.0 and gsd >= _BAND_CHECK_GSD:
        # coarse GSD: the edge fit has several fixed points; of those started 3° either side
        # take the one with the sharpest band sides (stripe ends) if clearly sharper
        per_px = 1.0 / f if f > 0 else 1.1 / gsd
        s0 = _end_sharpness(n, win, p.cx, p.cy, phi)
        best_c = (phi, s0)
        for dphi in (-3.0, 3.0):
            c = _edge_fit(n, win, p.cx, p.cy, phi + dphi, per_px, max_iter=5)[0]
            if abs(_signed_half(c - phi)) < 0.3 or abs(_signed_half(c - phi)) > 6.0:
                continue
            sc_c = _end_sharpness(n, win, p.cx, p.cy, c)
            if sc_c > best_c[1]:
                best_c = (c, sc_c)
        if best_c[1] > _END_MARGIN * s0:
            phi = _edge_fit(n, win, p.cx, p.cy, best_c[0], per_px)[0]
            shear = band(phi, per_px)[0]
    fine = gsd < _MODEL_GSD
    if f > 0 and (not fine or _model_fine(shear)):
        # 7. the generative stripe model (pixelation and blur modelled) takes the final angle
        # when its fit is good; a poor fit may be the 90°-swapped direction. Finer images are
        # fitted on an area-averaged copy at _MODEL_GSD (stripes stay >= 3 px wide)
        if fine:
            p7, win7, n7 = _model_image(p, n, win)
            s7 = p7.gsd / gsd
            fit = _model_refine(p7, n7, win7, phi, 1.0 / (f * s7), shear, _MODEL_FINE_ITER, 0.05)
            if _model_credible(fit, phi):
                phi7, shear7 = _model_take(fit)
                if abs(_signed_half(phi7 - phi)) > _MODEL_FINE_SWITCH_DEG:
                    # another basin: the native-resolution edge fit started there gives the angle
                    phi_e = _edge_fit(n, win, p.cx, p.cy, phi7, 1.0 / f)[0]
                    phi = phi_e if abs(_signed_half(phi_e - phi7)) <= _MODEL_FINE_SWITCH_DEG else phi7
                    shear = shear7
                elif shear7 == 0.0:
                    shear = 0.0
            fit = None
        else:
            fit = _model_refine(p, n, win, phi, 1.0 / f, shear)
        if fine:
            pass
        elif _model_credible(fit, phi):
            phi, shear = _model_take(fit)
        elif fit is None or fit[2]["r2"] < _MODEL_SWAP_R2:
            phi0 = _undirected(phi + 90.0)
            f0 = grating._grid_peak("f", phi0, gsd / PERIOD_BAND_M[1],
                                    min(gsd / PERIOD_BAND_M[0], 0.49), 25)[0]
            phi2, f2, _pw = grating.refine(phi0, f0, _COARSE_HALF_DEG, 0.15)
            fit2 = _model_refine(p, n, win, phi2, 1.0 / f2, 0.0) if f2 > 0 else None
            r2_1 = fit[2]["r2"] if fit is not None else 0.0
            if (fit2 is not None and _model_ok(fit2[2])
                    and fit2[2]["r2"] >= max(_MODEL_SWAP_MIN_R2, _MODEL_SWAP_GAIN * r2_1)
                    and _model_near(fit2[2], fit2[0] - phi2)):
                phi, f, shear = fit2[0], f2, 0.0
                period = gsd / f
                shear = band(phi, 1.0 / f)[0]
    count, length_m, width_m, r2 = _stripe_stats(n, win, p.cx, p.cy, phi, gsd, period, shear)
    conf = float(np.clip(r2 / 0.5, 0.0, 1.0) * np.clip((count - 1) / 3.0, 0.0, 1.0))
    if shear == 0.0:
        walk, skew = _undirected(phi + 90.0), 0.0
        # was the band seen straight, or not seen at all? (the fit at the final stripe angle; a
        # skew there that the steps above set aside counts as seen only when small, as they judge)
        b_f, seen = band(phi, 1.0 / f if f > 0 else 1.1 / gsd)
        measured = seen and (b_f == 0.0 or abs(math.degrees(math.atan(b_f))) <= _BAND_CHECK_DEG)
    else:
        measured = True
        ux, uy = _direction(phi)
        vx, vy = _direction(phi + 90.0)
        walk = _angle_of(vx + shear * ux, vy + shear * uy)
        skew = _signed_half(walk - (phi + 90.0))
    return OrientationResult(phi, walk, conf, count, period, length_m, width_m, "default", skew, bool(measured))


# --------------------------------------------------------------------------------------------
# public API


def estimate_orientation(
    image: np.ndarray | Chip,
    *,
    gsd: float | None = None,
    center: tuple[float, float] | None = None,
    footprint: Any = None,
    method: str = "default",
    crop_m: float | None = None,
) -> OrientationResult:
    """Estimate the orientation of the zebra crossing in an image.

    Parameters
    ----------
    image : numpy.ndarray or Chip
        ``uint8`` ``(H, W, 3)`` RGB or ``(H, W)`` grey array, or a :class:`Chip` (its ``gsd`` and
        ``valid`` mask are used).
    gsd : float, optional
        Metres per pixel; required for arrays, taken from the chip otherwise.
    center : (float, float), optional
        Crossing centre ``(col, row)`` in pixels; default the footprint's centroid, else the image
        centre.
    footprint : shapely geometry, optional
        Polygon in pixel coordinates restricting the analysis (a detection box or mask outline).
    method : {"default", "linescan"}
        ``"default"``: the sub-degree spectral/projection estimator; ``"linescan"``: the paper's
        K-means + rotating line method.
    crop_m : float, optional
        Analyse only a square of this side (metres) around ``center``.

    Returns
    -------
    OrientationResult
        NaN angles and ``confidence == 0`` when nothing could be measured.
    """
    return orient_window(orientation_window(image, gsd=gsd, center=center, footprint=footprint, crop_m=crop_m),
                         method=method)


def _check_method(method: str) -> None:
    check_method(method)


def orient_window(window: OrientationWindow, *, method: str = "default") -> OrientationResult:
    """Measure the orientation in a window cut by :func:`orientation_window`.

    ``orient_window(orientation_window(image, **kw), method=m)`` is
    ``estimate_orientation(image, **kw, method=m)``; the angles are in the frame of the image the
    window was cut from (a window is not rotated, only cropped).

    Parameters
    ----------
    window : OrientationWindow
        Made by :func:`orientation_window`.
    method : {"default", "linescan"}, keyword-only
        ``"default"``: the sub-degree spectral/projection estimator; ``"linescan"``: the paper's
        K-means + rotating line method.

    Returns
    -------
    OrientationResult
        NaN angles and ``confidence == 0`` when nothing could be measured (a window without
        contrast, say).

    Raises
    ------
    OptionError
        ``method`` is not one of :data:`METHODS`.
    """
    _check_method(method)
    p = _prepare(window)
    if not _has_contrast(p):  # a blank window (all white, black or grey): nothing to measure
        return _nan_result(method)
    if method == "linescan":
        return _estimate_linescan(p)
    with _one_blas_thread():
        return _estimate_default(p)


_BLAS: Any = None


def _one_blas_thread() -> Any:
    """A context in which BLAS runs on one thread.

    The default estimator solves thousands of small least-squares problems per crossing; a
    threaded OpenBLAS spreads each over every core and spends more in waking its threads than in
    the arithmetic (a crossing costs 100–150 ms of CPU on two cores, 55–65 ms on one).
    """
    global _BLAS
    if _BLAS is None:
        from threadpoolctl import ThreadpoolController

        _BLAS = ThreadpoolController()  # finds the loaded BLAS libraries once
    return _BLAS.limit(limits=1, user_api="blas")


def orient_in_chip(chip: Chip, footprint_px: Any = None, *, method: str = "default") -> OrientationResult:
    """Orientation of the crossing in ``chip`` inside ``footprint_px`` (pixel-coordinate polygon).

    The angles are in the chip's image frame; convert them with
    ``image_angle_to_bearing(angle, chip.transform, chip.crs, at=(col, row))``.

    Parameters
    ----------
    chip : Chip
        The chip (its image, ``gsd`` and ``valid`` mask are used).
    footprint_px : shapely geometry, optional
        Footprint in the chip's pixel coordinates; its centroid is the crossing centre. ``None``:
        the whole chip, centred on its centre.
    method : {"default", "linescan"}, keyword-only
        Estimator, as in :func:`estimate_orientation`.

    Returns
    -------
    OrientationResult
        NaN angles and ``confidence == 0`` when nothing could be measured.
    """
    return estimate_orientation(chip, footprint=footprint_px, method=method)


# --------------------------------------------------------------------------------------------
# geography


#: Side (metres) of the window a crossing given as a point is first measured on (see
#: :func:`_point_footprint`): small enough to hold little besides the crossing.
_POINT_WINDOW_M = 12.0
#: How far (metres) from the given point the located band's strongest stripes may lie.
_POINT_SEARCH_M = 3.5
#: Share of the strongest local stripe amplitude that bounds the located band.
_POINT_LEVEL = 0.5
#: Smoothing (stripe periods) of the local stripe amplitude.
_POINT_SMOOTH = 1.0
#: Margins (metres) added to the located band: across the stripes (the walking direction; the
#: band's amplitude edge lies about half a gap beyond the end stripes, so it is trimmed) and
#: along them.
_POINT_MARGIN_T_M = -0.3
_POINT_MARGIN_U_M = 0.8


def _point_footprint(chip: Chip, center: tuple[float, float]) -> Any:
    """The painted band around a crossing given as a point, as a footprint polygon (chip pixels).

    A point gives no extent: the default estimator on the whole crop mixes in the kerbs, lane
    markings and other crossings. Here the stripe angle and period are measured on a
    ``_POINT_WINDOW_M`` square around ``center`` first; the chip is then demodulated at that
    period across the stripes (the local amplitude of the stripe grating, smoothed over about a
    period), and the band is the connected region above ``_POINT_LEVEL`` of the strongest
    amplitude within ``_POINT_SEARCH_M`` of the point. Returns its rectangle in the stripe frame
    plus the margins, or ``None`` when no stripes were found.
    """
    import shapely.geometry as sg

    gsd = chip.gsd
    w = orientation_window(chip, center=center, crop_m=_POINT_WINDOW_M)
    p = _prepare(w)
    if not _has_contrast(p):
        return None
    with _one_blas_thread():
        r = _estimate_default(p)
    if not r.ok or r.stripe_count < 2 or not np.isfinite(r.stripe_period_m) or r.stripe_period_m <= 0:
        return None
    img = chip.image
    gray = cv2.cvtColor(np.ascontiguousarray(img[..., :3]), cv2.COLOR_RGB2GRAY) if img.ndim == 3 else img
    # the high-passed log intensity (not contrast-normalised: paint is the strongest contrast)
    lg = np.log(gray.astype(np.float32) + 10.0)
    n = lg - _gauss(lg, max(1.5 * r.stripe_period_m / gsd, 2.0))
    H, W = n.shape
    ux, uy = _direction(r.stripe_angle_deg)
    vx, vy = _direction(r.stripe_angle_deg + 90.0)
    yy, xx = np.mgrid[0:H, 0:W].astype(np.float32)
    xx += 0.5 - float(center[0])
    yy += 0.5 - float(center[1])
    tt = xx * vx + yy * vy  # px across the stripes
    uu = xx * ux + yy * uy  # px along them
    ph = (2.0 * np.pi * gsd / r.stripe_period_m) * tt
    sig = _POINT_SMOOTH * r.stripe_period_m / gsd
    amp = np.hypot(_gauss((n * np.cos(ph)).astype(np.float32), sig), _gauss((n * np.sin(ph)).astype(np.float32), sig))
    if chip.valid is not None:
        amp = np.where(chip.valid, amp, 0.0)
    near = np.hypot(xx, yy) <= _POINT_SEARCH_M / gsd
    if not near.any():
        return None
    a_near = np.where(near, amp, -1.0)
    k = int(np.argmax(a_near))
    peak = float(a_near.flat[k])
    if peak <= 0:
        return None
    _nl, lab = cv2.connectedComponents((amp >= _POINT_LEVEL * peak).astype(np.uint8), connectivity=8)
    sel = lab == lab.flat[k]
    us, ts = uu[sel], tt[sel]
    mu, mt = _POINT_MARGIN_U_M / gsd, _POINT_MARGIN_T_M / gsd
    u0, u1 = float(np.percentile(us, 1)) - mu, float(np.percentile(us, 99)) + mu
    t0, t1 = float(np.percentile(ts, 1)) - mt, float(np.percentile(ts, 99)) + mt
    cx, cy = float(center[0]), float(center[1])
    pts = [(cx + uu_ * ux + tt_ * vx, cy + uu_ * uy + tt_ * vy) for uu_, tt_ in ((u0, t0), (u1, t0), (u1, t1), (u0, t1))]
    return sg.Polygon(pts)


def _lonlat_transformers(crs: Any) -> tuple[Transformer, Transformer]:
    try:
        c = CRS.from_user_input(crs)
    except Exception as exc:  # pyproj raises CRSError of its own
        raise CRSError(f"cannot interpret CRS {crs!r}: {exc}; pass an EPSG code or WKT") from None
    if c is None:
        raise CRSError("no CRS given; pass the raster's CRS (e.g. chip.crs)")
    try:
        from zebra_gis.geo import transformer

        fwd = transformer(c, "EPSG:4326")
        inv = transformer("EPSG:4326", c)
    except Exception as exc:
        raise CRSError(f"CRS {c.name!r} cannot be related to WGS 84 ({exc}); use a geodetic CRS") from None
    return fwd, inv


def _check_transform(transform: Any) -> Affine:
    t = transform if isinstance(transform, Affine) else Affine(*tuple(transform)[:6])
    if abs(t.a * t.e - t.b * t.d) < 1e-30:
        raise OptionError("the affine transform is singular; pass the raster's geotransform")
    return t


def image_angle_to_bearing(angle_deg: float, transform: Any, crs: Any, *,
                           at: tuple[float, float] | None = None) -> float:
    """Convert an image-frame angle (clockwise from image-up) into a geographic bearing.

    Two pixel points half a pixel either side of ``at`` along the angle are mapped through the
    affine ``transform`` (any rotation or shear) into ``crs`` and then to longitude/latitude, and
    the geodesic azimuth between them is taken (``pyproj.Geod.inv``). This accounts for rasters
    that are not north-up, for the lon/lat scale difference of EPSG:4326 rasters and for the
    grid-north / true-north convergence of projected CRSs such as UTM.

    Parameters
    ----------
    angle_deg : float
        Image-frame angle in degrees.
    transform : affine.Affine
        Pixel ``(col, row)`` → world ``(x, y)``.
    crs : CRS-like
        CRS of ``transform``.
    at : (float, float), optional
        Pixel ``(col, row)`` where the angle is measured (default ``(0, 0)``); convergence varies
        with position.

    Returns
    -------
    float
        Undirected bearing in ``[0, 180)``, degrees clockwise from true north; NaN for NaN input.
    """
    if not np.isfinite(angle_deg):
        return float("nan")
    t = _check_transform(transform)
    fwd, _ = _lonlat_transformers(crs)
    col, row = (0.0, 0.0) if at is None else (float(at[0]), float(at[1]))
    dc, dr = _direction(float(angle_deg))
    h = 0.5
    x1, y1 = t @ (col - h * dc, row - h * dr)
    x2, y2 = t @ (col + h * dc, row + h * dr)
    lon, lat = fwd.transform(np.array([x1, x2]), np.array([y1, y2]))
    if not np.all(np.isfinite(lon)) or not np.all(np.isfinite(lat)):
        raise CRSError("pixel position maps outside the CRS's valid area; check transform and CRS")
    az, _, _ = _GEOD.inv(lon[0], lat[0], lon[1], lat[1])
    return _undirected(az)


def bearing_to_image_angle(bearing_deg: float, transform: Any, crs: Any, *,
                           at: tuple[float, float] | None = None) -> float:
    """Inverse of :func:`image_angle_to_bearing`: a geographic bearing → image-frame angle.

    Returns an undirected angle in ``[0, 180)`` (clockwise from image-up).

    Parameters
    ----------
    bearing_deg : float
        Geographic bearing in degrees clockwise from true north (direction, or either way for an
        undirected one).
    transform : affine.Affine
        Pixel ``(col, row)`` → world ``(x, y)`` (any rotation or shear; a 6-sequence is accepted).
    crs : CRS-like
        CRS of ``transform``.
    at : (float, float), optional, keyword-only
        Pixel ``(col, row)`` where the angle is measured (default ``(0, 0)``); convergence varies
        with position.

    Returns
    -------
    float
        Undirected image-frame angle in ``[0, 180)``, degrees clockwise from image-up; NaN for NaN
        input.

    Raises
    ------
    OptionError
        ``transform`` is singular.
    CRSError
        ``crs`` cannot be read or related to WGS 84, or the pixel maps outside its valid area.
    """
    if not np.isfinite(bearing_deg):
        return float("nan")
    t = _check_transform(transform)
    fwd, inv = _lonlat_transformers(crs)
    col, row = (0.0, 0.0) if at is None else (float(at[0]), float(at[1]))
    xs, ys = [], []
    for dc, dr in ((0.0, 0.0), (1.0, 0.0), (0.0, 1.0)):
        x, y = t @ (col + dc, row + dr)
        xs.append(x)
        ys.append(y)
    lon, lat = fwd.transform(np.array(xs), np.array(ys))
    if not np.all(np.isfinite(lon)):
        raise CRSError("pixel position maps outside the CRS's valid area; check transform and CRS")
    px_m = [
        _GEOD.inv(lon[0], lat[0], lon[1], lat[1])[2],
        _GEOD.inv(lon[0], lat[0], lon[2], lat[2])[2],
    ]
    d = 0.5 * min(px_m) if min(px_m) > 0 else 0.05
    lo1, la1, _ = _GEOD.fwd(lon[0], lat[0], bearing_deg, d)
    lo2, la2, _ = _GEOD.fwd(lon[0], lat[0], bearing_deg + 180.0, d)
    wx, wy = inv.transform(np.array([lo2, lo1]), np.array([la2, la1]))
    ti = ~t
    c1, r1 = ti @ (wx[0], wy[0])
    c2, r2 = ti @ (wx[1], wy[1])
    return _angle_of(c2 - c1, r2 - r1)


# --------------------------------------------------------------------------------------------
# attributes for a crossing layer

#: The orientation attributes :func:`orient_crossings` adds (the pipeline's crossings carry them too).
ORIENTATION_COLUMNS = (
    "crossing_bearing_deg",
    "stripe_bearing_deg",
    "road_bearing_deg",
    "skew_deg",
    "band_measured",
    "orientation_method",
    "orientation_confidence",
    "stripe_count",
    "stripe_period_m",
    "crossing_length_m",
    "crossing_width_m",
    "footprint_diff_deg",
)
_OUT_COLS = list(ORIENTATION_COLUMNS)


def _footprint_diff_deg(footprints: list[Any], bearings: np.ndarray, crs: Any) -> np.ndarray:
    """Angle (degrees, ``[0, 45]``) between each walking bearing and the nearer axis of its
    footprint's minimum-area rectangle (metric ``crs``; axes taken to true north at the
    footprint's centre); NaN where the bearing is NaN or the footprint is None, empty or
    degenerate. The detector draws the box round the paint, whatever the stripe analysis found:
    an independent check of the walking direction (a diagonal crossing's box follows its band).
    The one computation of ``footprint_diff_deg``: the pipeline's ``crossings`` and
    ``crossing_footprints`` layers and :func:`orient_crossings` (polygon input) call it."""
    out = np.full(len(footprints), np.nan)
    for i, (fp, b) in enumerate(zip(footprints, bearings, strict=True)):
        if fp is None or fp.is_empty or not np.isfinite(b):
            continue
        rect = fp.minimum_rotated_rectangle
        if rect.geom_type != "Polygon":
            continue
        x, y = np.asarray(rect.exterior.coords, dtype=float).T[:2]
        dx, dy = x[1] - x[0], y[1] - y[0]
        if not (np.hypot(dx, dy) > 0 and rect.area > 0):
            continue
        c = rect.centroid
        axis = float(grid_to_true_bearing(np.degrees(np.arctan2(dx, dy)), c.x, c.y, crs, undirected_result=True))
        d = float(angle_diff_undirected(b, axis))
        out[i] = min(d, 90.0 - d)
    return out


def _metric_crs(gdf) -> CRS:
    from zebra_gis.geo import metric_crs_for

    out = metric_crs_for(gdf)
    if out != CRS.from_user_input(gdf.crs):
        log.info("crossings are in %s; reading image chips in %s", CRS.from_user_input(gdf.crs).name, out.name)
    return out


def _none_on_imagery(crossings: gpd.GeoDataFrame, source: Any, n: int) -> str:
    """The message for crossings none of which lies where ``source`` has pixels: both extents in
    degrees (the imagery's where its source reports them), and the fix."""
    w, s, e, n_ = (float(v) for v in crossings.geometry.to_crs(4326).total_bounds)
    where = f"the crossings cover lon {w:.5f}..{e:.5f}, lat {s:.5f}..{n_:.5f}"
    try:
        iw, is_, ie, in_ = (float(v) for v in source.bounds_lonlat())
        where += f", the imagery lon {iw:.5f}..{ie:.5f}, lat {is_:.5f}..{in_:.5f}"
    except (AttributeError, TypeError, ValueError, CRSError):
        pass
    return (f"none of the {n} crossings lies where the imagery has pixels ({where}): no orientation; "
            "give the orthophoto of the crossings' area")


def orient_crossings(
    crossings: gpd.GeoDataFrame,
    imagery: Any,
    *,
    roads: gpd.GeoDataFrame | None = None,
    method: str = "default",
    crop_m: float = 24.0,
    gsd: float = 0.1,
    progress: ProgressCallback | None = None,
) -> gpd.GeoDataFrame:
    """Add orientation attributes to a crossing layer.

    Parameters
    ----------
    crossings : geopandas.GeoDataFrame
        Crossing points or footprint polygons, in any CRS (a CRS is required).
    imagery : ImagerySource or str or os.PathLike
        Anything with ``read_chip(center, *, size_m, gsd, crs, id="") -> Chip``, or a raster path
        opened with :func:`zebra_gis.imagery.geotiff.open_imagery` (and closed afterwards).
    roads : geopandas.GeoDataFrame, optional
        Road lines; ``road_bearing_deg`` is the local geodesic bearing (a ±1 m chord) of the
        nearest line at the crossing, which follows curved roads. A ``bearing_deg`` column
        (end-to-end bearing) is used only where that line's geometry is degenerate.
    method : {"default", "linescan"}
        Orientation estimator (see :func:`estimate_orientation`).
    crop_m : float
        Chip side in metres. For polygons the polygon limits the analysis. For points the
        crossing should lie within it: a point (an OSM node, often 1-3 m off the painted centre)
        is located first, its stripes measured on a 12 m square around it and the painted band
        found around it from the local stripe amplitude; the crossing is then measured inside
        that band as a footprint would be (the whole chip when no stripes are found).
    gsd : float
        Chip pixel size in metres.
    progress : ProgressCallback, optional
        Called after each crossing; returning ``False`` cancels.

    Returns
    -------
    geopandas.GeoDataFrame
        A copy of ``crossings`` (same CRS and index) with the columns ``crossing_bearing_deg``
        (walking direction, ``[0, 180)`` clockwise from true north), ``stripe_bearing_deg``,
        ``road_bearing_deg`` (NaN without roads), ``skew_deg`` (walking direction minus the road's
        perpendicular, in ``(-90, 90]``), ``band_measured`` (the walking direction checked
        against the painted band; see :class:`OrientationResult`), ``orientation_method``,
        ``orientation_confidence``,
        ``stripe_count``, ``stripe_period_m``, ``crossing_length_m``, ``crossing_width_m`` and
        ``footprint_diff_deg`` (polygons only, NaN for points: the angle in ``[0, 45]`` between
        ``crossing_bearing_deg`` and the nearer axis of the polygon's minimum-area rectangle, as
        the pipeline's ``crossings`` give it against the detector's box; see ``docs/pipeline.md``).
        Crossings whose chip cannot be read, or where the imagery has no pixel, get NaN values (a
        warning is logged).

    Raises
    ------
    EmptyAreaError
        Every crossing lies where the imagery has no pixel (another place's orthophoto, or
        crossings in a CRS other than the one they are labelled with): the message gives both
        extents in degrees.
    """
    import shapely

    check_method(method)
    check_geodataframe(crossings, "the crossings")
    if crossings.crs is None:
        raise CRSError("the crossings layer has no CRS; set one with gdf.set_crs(...)")
    gsd = check_number("gsd", gsd, low=0, low_open=True)
    crop_m = check_number("crop_m", crop_m, low=0, low_open=True)
    if crop_m < 4 * gsd:
        raise OptionError(f"crop_m and gsd must be finite, positive and crop_m at least 4 pixels, got crop_m={crop_m}, "
                          f"gsd={gsd}")
    if roads is not None:
        check_geodataframe(roads, "the roads", geom_types=LINES)
        if len(roads) and roads.crs is None:
            raise CRSError("the roads layer has no CRS; set one with gdf.set_crs(...)")
    owns = isinstance(imagery, (str, os.PathLike))
    if not owns and not hasattr(imagery, "read_chip"):
        raise InputTypeError(f"imagery must be a raster path or an imagery source (zebra_gis.imagery.open_imagery), "
                             f"got {type(imagery).__name__}")
    out = crossings.copy()
    n = len(out)
    cols = {c: np.full(n, np.nan) for c in _OUT_COLS if c != "orientation_method"}
    cols["stripe_count"] = np.zeros(n, dtype=np.int64)
    cols["band_measured"] = np.zeros(n, dtype=bool)
    methods = [method] * n
    if n == 0:
        for c, v in cols.items():
            out[c] = v
        out["orientation_method"] = methods
        return out[[c for c in out.columns if c not in _OUT_COLS] + _OUT_COLS]

    mcrs = _metric_crs(crossings)
    geoms = crossings.geometry.to_crs(mcrs)
    road_geoms = road_bear = None
    if roads is not None and len(roads):
        road_geoms = roads.geometry.to_crs(mcrs)
        road_bear = roads["bearing_deg"].to_numpy(float) if "bearing_deg" in roads.columns else None
    if owns:
        from zebra_gis.imagery.geotiff import open_imagery

        source = open_imagery(imagery)
    else:
        source = imagery
    outside: list = []  # crossings where the imagery has no pixel
    try:
        report(progress, 0, n, "orienting crossings")
        for i, g in enumerate(geoms):
            if g is None or g.is_empty:
                report(progress, i + 1, n, "orienting crossings")
                continue
            centre = g if g.geom_type == "Point" else g.centroid
            try:
                chip = source.read_chip((centre.x, centre.y), size_m=crop_m, gsd=gsd, crs=mcrs,
                                        id=str(out.index[i]))
            except ImageryError as exc:
                log.warning("crossing %s: no imagery chip (%s)", out.index[i], exc)
                report(progress, i + 1, n, "orienting crossings")
                continue
            if chip.valid is not None and not chip.valid.any():
                outside.append(out.index[i])
                report(progress, i + 1, n, "orienting crossings")
                continue
            fp = None
            if g.geom_type in ("Polygon", "MultiPolygon"):
                fp = shapely.transform(g, lambda xy, ch=chip: np.column_stack(ch.world_to_pixel(xy[:, 0], xy[:, 1])))
            at = chip.world_to_pixel(centre.x, centre.y)
            at = (float(at[0]), float(at[1]))
            if fp is None:  # a point: locate the painted band first, then measure inside it
                fp = _point_footprint(chip, at)
                res = (estimate_orientation(chip, footprint=fp, method=method) if fp is not None
                       else estimate_orientation(chip, center=at, method=method))
            else:
                res = estimate_orientation(chip, footprint=fp, center=at, method=method)
            if res.ok:
                cols["crossing_bearing_deg"][i] = image_angle_to_bearing(
                    res.crossing_angle_deg, chip.transform, chip.crs, at=at)
                cols["stripe_bearing_deg"][i] = image_angle_to_bearing(
                    res.stripe_angle_deg, chip.transform, chip.crs, at=at)
            cols["orientation_confidence"][i] = res.confidence
            cols["band_measured"][i] = res.band_measured
            cols["stripe_count"][i] = res.stripe_count
            cols["stripe_period_m"][i] = res.stripe_period_m
            cols["crossing_length_m"][i] = res.crossing_length_m
            cols["crossing_width_m"][i] = res.crossing_width_m
            if road_geoms is not None:
                j = int(road_geoms.sindex.nearest(centre, return_all=False)[1][0])
                # the local bearing of the nearest line at the crossing (curved roads!); the
                # layer's end-to-end bearing_deg only when the geometry is degenerate
                rb = road_bearing_at(road_geoms.iloc[j], centre, mcrs,
                                     fallback_deg=None if road_bear is None else road_bear[j])
                cols["road_bearing_deg"][i] = rb
                cols["skew_deg"][i] = skew_to_road_deg(cols["crossing_bearing_deg"][i], rb)
            report(progress, i + 1, n, "orienting crossings")
        if outside and len(outside) == sum(g is not None and not g.is_empty for g in geoms):
            # every crossing off the imagery: the wrong orthophoto (or crossings), not a result
            raise EmptyAreaError(_none_on_imagery(crossings, source, len(outside)))
    finally:
        if owns:
            source.close()
    # the walking bearing against the footprint polygon's axes (no footprint for a point: NaN)
    cols["footprint_diff_deg"] = _footprint_diff_deg(
        [g if g is not None and g.geom_type in ("Polygon", "MultiPolygon") else None for g in geoms],
        cols["crossing_bearing_deg"], mcrs)
    if outside:
        log.warning("%d of %d crossings lie where the imagery has no pixel (%s%s): no orientation",
                    len(outside), n, ", ".join(map(str, outside[:5])), ", ..." if len(outside) > 5 else "")
    for c, v in cols.items():
        out[c] = v
    out["orientation_method"] = methods
    return out[[c for c in out.columns if c not in _OUT_COLS] + _OUT_COLS]
