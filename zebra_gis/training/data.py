"""Training data: YOLO-seg tile folders (Poznań 2023, synthetic patches) loaded at the model GSD.

Each :class:`Sample` holds the image resampled to the model GSD, the pedestrian-crossing polygons
(targets) and the other labelled polygons (bicycle crossings: negatives) in the resampled pixels,
and a rasterised target mask. Loading is deterministic (sorted file lists).
"""

from __future__ import annotations

import hashlib
import json
import logging
import math
import os
from dataclasses import dataclass, field
from pathlib import Path

import cv2
import numpy as np

from zebra_gis.errors import CorruptFileError, EmptyAreaError, InputFileNotFoundError

__all__ = ["Sample", "read_yolo_labels", "load_yolo_folder", "load_poznan", "load_synthetic",
           "rasterise", "poznan_images", "merge_touching", "scan_yolo_labels", "check_crossing_labels",
           "tile_split", "require_training_tiles", "TILE_SUFFIXES"]

log = logging.getLogger(__name__)


@dataclass
class Sample:
    """One training image at the model GSD."""

    image: np.ndarray                 # uint8 (H, W, 3) RGB
    pos: list[np.ndarray]             # crossing polygons (N, 2) px
    neg: list[np.ndarray]             # labelled non-crossings (bicycle crossings) px
    mask: np.ndarray                  # uint8 (H, W) 0/255 of pos
    source: str = ""
    domain: str = ""                  # "poznan" / "synthetic:<city>"
    info: dict = field(default_factory=dict)
    sep: np.ndarray | None = None     # uint8 (H, W) separation term × 255 (see separation_map), or None
    hard: np.ndarray | None = None    # uint8 (H, W) 255 on a detector's false positives (hard_negative_map)
    src_gsd: float | None = None      # GSD of the file ``source`` (before resampling to the model GSD)


def read_yolo_labels(path: Path, width: int, height: int) -> list[tuple[int, np.ndarray]]:
    """YOLO-seg lines ``class x1 y1 x2 y2 x3 y3 ...`` (normalised) → ``[(class, polygon px (N, 2))]``.

    A missing file is an image without labels (``[]``); blank lines are skipped.

    Parameters
    ----------
    path : Path
        The ``.txt`` label file.
    width, height : int
        Size (pixels) of the image the labels belong to; the normalised coordinates are scaled by them.

    Returns
    -------
    list of tuple
        ``(class id, (N, 2) float array of x, y pixel corner coordinates)`` per polygon, in file order;
        vertices up to 5 % past the image edge are clipped to it.

    Raises
    ------
    CorruptFileError
        A line that is not a YOLO-seg polygon (non-numeric values, a class that is not a
        non-negative integer, an odd number of coordinates, fewer than three points; coordinates
        outside 0..1 beyond a 1 % tolerance: pixels instead of fractions), naming the file and
        line. YOLO *box* lines (``class cx cy w h``, which Ultralytics allows among segments) are
        skipped with a warning.
    """
    from zebra_gis.errors import CorruptFileError

    out: list[tuple[int, np.ndarray]] = []
    path = Path(path)
    if not path.exists():
        return out
    try:
        text = path.read_text(encoding="utf-8-sig")  # a byte-order mark (Notepad) is not part of line 1
    except (OSError, UnicodeDecodeError) as exc:
        raise CorruptFileError(f"cannot read the label file {path}: {exc}; YOLO-seg labels are text files") from None
    boxes = clipped = 0
    for k, line in enumerate(text.splitlines(), 1):
        v = line.split()
        if not v:
            continue
        try:
            nums = [float(x) for x in v]
        except ValueError:
            raise CorruptFileError(f"{path}:{k}: {line.strip()[:60]!r} is not a YOLO-seg line (class x1 y1 x2 y2 "
                                   "... with numbers); fix or remove the line") from None
        if len(nums) == 5:  # a box (class cx cy w h): Ultralytics allows them among segments; no polygon here
            boxes += 1
            continue
        if len(nums) < 7 or (len(nums) - 1) % 2:
            raise CorruptFileError(f"{path}:{k}: {len(nums) - 1} coordinates; a YOLO-seg polygon needs an even "
                                   "number of them, at least 6 (three points)")
        if not (np.isfinite(nums[0]) and nums[0] >= 0 and float(nums[0]).is_integer()):
            raise CorruptFileError(f"{path}:{k}: class {v[0]!r} is not a class id (0, 1, 2 ...); fix or remove the line")
        cls = int(nums[0])
        xy = np.asarray(nums[1:], float).reshape(-1, 2)
        if not np.isfinite(xy).all() or xy.min() < -_LABEL_OVERSHOOT or xy.max() > 1 + _LABEL_OVERSHOOT:
            bad = next(v for v in nums[1:] if not (np.isfinite(v) and -_LABEL_OVERSHOOT <= v <= 1 + _LABEL_OVERSHOOT))
            raise CorruptFileError(f"{path}:{k}: coordinate {bad:g} outside 0..1; YOLO coordinates are fractions of "
                                   "the image width and height (divide pixel coordinates by them)")
        if xy.min() < 0 or xy.max() > 1:  # a vertex a little past the edge, as annotation tools export
            clipped += 1
            xy = np.clip(xy, 0.0, 1.0)
        xy[:, 0] *= width
        xy[:, 1] *= height
        out.append((cls, xy))
    if boxes:
        log.warning("%s: %d YOLO box line(s) (class cx cy w h) skipped; only polygons (YOLO-seg) are read",
                    path, boxes)
    if clipped:
        log.warning("%s: %d polygon(s) with vertices up to %g past the image edge, clipped to it", path, clipped,
                    _LABEL_OVERSHOOT)
    return out


#: A label vertex up to this fraction past the image edge is clipped to it (annotation tools export
#: such vertices); farther is an error (pixel coordinates, not fractions).
_LABEL_OVERSHOOT = 0.05


@dataclass
class LabelScan:
    """What a set of YOLO label files holds: polygons per class, box lines, files read and missing."""

    polygons: dict[int, int] = field(default_factory=dict)
    boxes: int = 0
    files: int = 0
    missing: int = 0

    def describe(self) -> str:
        held = ", ".join(f"class {c}: {n}" for c, n in sorted(self.polygons.items())) or "no polygon"
        extra = f", {self.boxes} YOLO box lines (class cx cy w h, not read)" if self.boxes else ""
        return f"{self.files} label files ({held}{extra}; {self.missing} images without one)"


def scan_yolo_labels(paths: list[Path]) -> LabelScan:
    """Count the polygons per class and the box lines of YOLO label files, without checking them.

    Parameters
    ----------
    paths : list of Path
        Label files; one that does not exist counts as an image without labels (``missing``).

    Returns
    -------
    LabelScan
        Polygons (lines of 7 or more values) per class id, box lines (5 values), files read and missing.
    """
    scan = LabelScan()
    for p in paths:
        p = Path(p)
        if not p.is_file():
            scan.missing += 1
            continue
        scan.files += 1
        for line in p.read_text(encoding="utf-8-sig", errors="replace").splitlines():
            v = line.split()
            if len(v) == 5:
                scan.boxes += 1
            elif len(v) >= 7:
                try:
                    f = float(v[0])
                except ValueError:
                    continue
                if not (math.isfinite(f) and f.is_integer()):  # inf, 1.5: no class id (was 1, or OverflowError)
                    continue
                c = int(f)
                scan.polygons[c] = scan.polygons.get(c, 0) + 1
    return scan


def check_crossing_labels(label_paths: list[Path], crossing_class: int, *, where: str) -> LabelScan:
    """Raise when no label polygon of ``crossing_class`` is in ``label_paths`` but other labels are.

    Training or scoring then sees no crossing at all (another class id, or box labels) and its
    numbers mean nothing; a set without any label (negative tiles only) passes.

    Parameters
    ----------
    label_paths : list of Path
        YOLO label files (missing ones are images without labels).
    crossing_class : int
        Label id of the crossings.
    where : str, keyword-only
        How the message names the label set (the dataset folder).

    Returns
    -------
    LabelScan
        The scan of the files (:func:`scan_yolo_labels`).

    Raises
    ------
    EmptyAreaError
        If the files hold labels but no polygon of ``crossing_class``; the message lists the class
        ids found and the ``--crossing-class`` to pass.
    """
    from zebra_gis.errors import EmptyAreaError

    scan = scan_yolo_labels(label_paths)
    if scan.polygons.get(int(crossing_class), 0) == 0 and (scan.polygons or scan.boxes):
        other = sorted(scan.polygons)
        fix = (f"pass --crossing-class {other[0]} if that is the crossings' id" if len(other) == 1 else
               f"pass --crossing-class with the crossings' id (one of {', '.join(map(str, other))})" if other else
               "label the crossings as YOLO-seg polygons (class x1 y1 x2 y2 ...), not boxes")
        raise EmptyAreaError(f"{where} holds no crossing polygon of class {crossing_class}: {scan.describe()}; {fix}")
    return scan


def rasterise(polys: list[np.ndarray], shape: tuple[int, int]) -> np.ndarray:
    """Fill polygons (pixel corner coordinates) into a uint8 0/255 mask: the pixels whose centre
    lies inside (even-odd rule; a centre on a left or top edge is inside, on a right or bottom
    edge outside, so polygons sharing an edge fill each pixel once and an ``a × b`` pixel box on
    the grid fills ``a × b`` pixels).

    Parameters
    ----------
    polys : list of numpy.ndarray
        ``(N, 2)`` x, y polygons in pixel corner coordinates (0, 0 = the top-left corner of the first pixel).
    shape : tuple of int
        ``(height, width)`` of the mask (pixels).

    Returns
    -------
    numpy.ndarray
        uint8 mask of ``shape``, 255 inside any polygon, else 0.

    Notes
    -----
    ``cv2.fillPoly`` (used before) rounds the vertices to the nearest pixel and fills the
    boundary pixels too: every label grew by about half a pixel all round (a 2 × 2 pixel square
    filled 3 × 3 pixels; +15 % area for 5–30 pixel boxes).
    """
    h, w = shape
    m = np.zeros((h, w), np.uint8)
    for p in polys:
        p = np.asarray(p, float).reshape(-1, 2)
        if len(p) < 3 or not np.isfinite(p).all():
            continue
        r0 = max(int(math.floor(p[:, 1].min() - 0.5)), 0)
        r1 = min(int(math.ceil(p[:, 1].max() - 0.5)), h - 1)
        if r1 < r0:
            continue
        yc = np.arange(r0, r1 + 1, dtype=float)[:, None] + 0.5  # row centres
        a, b = p, np.roll(p, -1, axis=0)  # edges a -> b
        cross = (a[:, 1] <= yc) != (b[:, 1] <= yc)  # (rows, edges): half-open in y
        dy = np.where(b[:, 1] != a[:, 1], b[:, 1] - a[:, 1], 1.0)
        xi = np.where(cross, a[:, 0] + (yc - a[:, 1]) * (b[:, 0] - a[:, 0]) / dy, np.inf)
        xi.sort(axis=1)
        k = int(cross.sum(axis=1).max())
        q0 = max(int(math.floor(p[:, 0].min() - 0.5)), 0)  # the columns of the polygon's bounding box
        q1 = min(int(math.ceil(p[:, 0].max() + 0.5)), w)
        if q1 <= q0:
            continue
        diff = np.zeros((r1 - r0 + 1, q1 - q0 + 1), np.int32)
        for j in range(0, k - 1, 2):  # spans [x_j, x_j+1) of each row: pixel c when x_j <= c + 0.5 < x_j+1
            xa, xb = xi[:, j], xi[:, j + 1]
            rows = np.flatnonzero(np.isfinite(xb))
            c0 = np.clip(np.ceil(xa[rows] - 0.5), q0, q1).astype(np.int64) - q0
            c1 = np.clip(np.ceil(xb[rows] - 0.5), q0, q1).astype(np.int64) - q0
            np.add.at(diff, (rows, c0), 1)
            np.add.at(diff, (rows, c1), -1)
        m[r0:r1 + 1, q0:q1][np.cumsum(diff[:, :-1], axis=1) > 0] = 255
    return m


#: Crossing labels closer than this (metres) are merged (convex hull) before they are scored: 0 =
#: only overlapping or touching pieces, because separately drawn labels that close are distinct
#: crossings (a corner's two zebras, one per carriageway; see docs/model_card.md). Shared by
#: ``zebra-gis evaluate``, the validation of ``train-detector`` and :func:`separation_map`.
LABEL_MERGE_TOL_M = 0.0


def separation_map(pos: list[np.ndarray], neg: list[np.ndarray], shape: tuple[int, int], *, gsd: float,
                   sigma_m: float = 1.5, merge_m: float = LABEL_MERGE_TOL_M) -> np.ndarray | None:
    """Where two labelled objects nearly touch: ``exp(-(d1 + d2)² / 2σ²)`` as uint8 × 255, or None.

    The border weight of U-Net (Ronneberger et al. 2015) for separating touching instances: ``d1``
    and ``d2`` are the distances (metres) to the nearest and second-nearest object, objects being the
    crossings (merged as the evaluation merges them, :data:`LABEL_MERGE_TOL_M`) and each labelled
    non-crossing (cycle crossing). It is set on background pixels only (outside every crossing), so
    weighting the loss with ``1 + w0 · map`` teaches the net to keep the gap between two crossings, or
    between a zebra and its cycle crossing, below the mask threshold. None when there are fewer than
    two objects (the map would be zero).
    """
    objs = list(merge_touching(pos, tol_px=merge_m / gsd)) + [p for p in neg if len(p) >= 3]
    if len(objs) < 2:
        return None
    h, w = shape
    masks = [rasterise([np.asarray(p, float)], (h, w)) for p in objs]
    masks = [m for m in masks if m.any()]  # an object outside the image (or sub-pixel) has no distance
    if len(masks) < 2:
        return None
    d = np.empty((len(masks), h, w), np.float32)
    for k, inside in enumerate(masks):
        d[k] = cv2.distanceTransform((inside == 0).astype(np.uint8), cv2.DIST_L2, 3)
    # the distance transform runs from pixel centre to the nearest inside pixel's centre: half a
    # pixel farther than the object's edge
    d = np.maximum(d - 0.5, 0.0)
    d.partition(1, axis=0)
    dd = (d[0] + d[1]) * float(gsd)
    term = np.exp(-(dd ** 2) / (2.0 * float(sigma_m) ** 2))
    term[rasterise(pos, (h, w)) > 0] = 0.0
    return np.round(term * 255.0).astype(np.uint8)


def hard_negative_map(prob: np.ndarray, pos: list[np.ndarray], *, gsd: float,
                      mask_threshold: float = 0.4, score_threshold: float = 0.3, min_area_m2: float = 2.0,
                      grow_m: float = 0.5, max_overlap: float = 0.1) -> tuple[np.ndarray | None, int]:
    """Where a detector's probability map ``prob`` finds a crossing that is not there, as uint8 × 255.

    The detector's own false positives on a training image (OHEM's hard negatives, Shrivastava et al.
    2016, mined once, offline): components of ``prob ≥ mask_threshold`` scoring ``score_threshold``
    or more (as :func:`zebra_gis.detect.mask_to_boxes` scores them) whose minimum-area rectangle has
    at most ``max_overlap`` of its area on a labelled crossing, grown by ``grow_m`` (a labelled cycle
    crossing under one counts too: it is a negative). Pixels of labelled crossings are never in the
    map. Returns ``(map or None, number of regions)``.
    """
    from zebra_gis.detect import mask_to_boxes

    h, w = prob.shape
    pos_mask = rasterise(pos, (h, w)) > 0 if pos else np.zeros((h, w), bool)
    boxes = mask_to_boxes(prob, threshold=mask_threshold, min_area_px=min_area_m2 / gsd**2)
    out: np.ndarray = np.zeros((h, w), np.uint8)
    n = 0
    for pts, score, _ in boxes:
        if score < score_threshold:
            continue
        region = rasterise([np.asarray(pts, float)], (h, w)) > 0
        area = int(region.sum())
        if area == 0 or (region & pos_mask).sum() > max_overlap * area:
            continue
        out[region] = 255
        n += 1
    if n == 0:
        return None, 0
    k = max(1, int(round(grow_m / gsd)))
    out = cv2.dilate(out, cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * k + 1, 2 * k + 1)))
    out[pos_mask] = 0
    return out, n


def _as_polygon(pts: np.ndarray):
    """A valid polygon from a label ring (self-intersecting rings → hull of their parts)."""
    from shapely.geometry import Polygon

    g = Polygon(pts)
    if not g.is_valid:
        g = g.buffer(0)
    if g.is_empty or g.area <= 0:
        return None
    if g.geom_type != "Polygon":
        g = g.convex_hull
    return g if g.geom_type == "Polygon" else None


def merge_touching(polys: list[np.ndarray], *, tol_px: float) -> list[np.ndarray]:
    """Merge label polygons of one crossing that touch or lie within ``tol_px`` of each other
    (a crossing split by a car is labelled as several polygons); returns the hull of each group.

    Parameters
    ----------
    polys : list of numpy.ndarray
        ``(N, 2)`` label polygons (pixels); those with fewer than three points, and empty ones, are
        dropped; self-intersecting ones are repaired first.
    tol_px : float, keyword-only
        Largest gap (pixels) between two polygons of one group; 0 = only overlapping or touching ones.

    Returns
    -------
    list of numpy.ndarray
        One ``(M, 2)`` ring per group (open: the first vertex is not repeated): a lone polygon as it
        is, a group as the convex hull of its polygons.
    """
    from shapely.geometry import MultiPoint

    geoms = [_as_polygon(p) for p in polys if len(p) >= 3]
    geoms = [g for g in geoms if g is not None]
    n = len(geoms)
    parent = list(range(n))

    def find(x: int) -> int:
        while parent[x] != x:
            parent[x] = parent[parent[x]]
            x = parent[x]
        return x

    for i in range(n):
        for j in range(i + 1, n):
            if geoms[i].distance(geoms[j]) <= tol_px:
                parent[find(j)] = find(i)
    groups: dict[int, list[int]] = {}
    for i in range(n):
        groups.setdefault(find(i), []).append(i)
    out = []
    for idx in groups.values():
        if len(idx) == 1:
            out.append(np.asarray(geoms[idx[0]].exterior.coords)[:-1])
        else:
            pts = np.concatenate([np.asarray(geoms[i].exterior.coords) for i in idx])
            hull = MultiPoint(pts).convex_hull
            out.append(np.asarray(hull.exterior.coords)[:-1])
    return out


def load_yolo_folder(images: list[Path], labels_of, *, src_gsd: float, model_gsd: float,
                     pos_class: int = 2, domain: str = "") -> list[Sample]:
    """Load images (resampled from ``src_gsd`` to ``model_gsd``) with their YOLO labels.

    ``labels_of`` maps an image path to its label path. Images are read as ``evaluate`` and
    ``detect-image`` read them (:func:`zebra_gis.detect.read_image`: 16-bit stretched, pixels
    without data 0); a truncated or undecodable one is an error naming it (a half-grey tile would
    be trained on).

    Parameters
    ----------
    images : list of Path
        Image files, loaded in the order given.
    labels_of : callable
        ``Path -> path`` of the YOLO-seg label file of an image (a missing file = no labels).
    src_gsd : float, keyword-only
        Metres per pixel of the image files.
    model_gsd : float, keyword-only
        Metres per pixel of the samples (images and polygons are scaled by ``src_gsd / model_gsd``).
    pos_class : int, keyword-only
        Label id of the crossings (the targets); polygons of every other id are negatives.
    domain : str, keyword-only
        ``Sample.domain`` of the samples (``"poznan"``, ``"synthetic:<city>"``).

    Returns
    -------
    list of Sample
        One per image, with its rasterised crossing mask.

    Raises
    ------
    InputFileNotFoundError, CorruptFileError, UnsupportedFormatError
        From :func:`zebra_gis.detect.read_image` (a missing, undecodable or unsupported image) and
        :func:`read_yolo_labels` (a malformed label line).
    """
    from zebra_gis.detect import read_image

    out = []
    s = src_gsd / model_gsd
    for p in images:
        img, _ = read_image(p)
        h, w = img.shape[:2]
        labels = read_yolo_labels(Path(labels_of(p)), w, h)
        nw, nh = max(1, round(w * s)), max(1, round(h * s))
        if (nw, nh) != (w, h):
            img = cv2.resize(img, (nw, nh), interpolation=cv2.INTER_AREA if s < 1 else cv2.INTER_LINEAR)
        sx, sy = nw / w, nh / h
        pos = [xy * [sx, sy] for c, xy in labels if c == pos_class]
        neg = [xy * [sx, sy] for c, xy in labels if c != pos_class]
        img = np.ascontiguousarray(img)
        out.append(Sample(image=img, pos=pos, neg=neg, mask=rasterise(pos, img.shape[:2]),
                          source=str(p), domain=domain, src_gsd=float(src_gsd)))
    return out


#: Image files of a tile folder (``images/<split>/*``).
TILE_SUFFIXES = (".jpg", ".jpeg", ".png", ".tif", ".tiff")


def poznan_images(root: str | os.PathLike) -> list[Path]:
    """All tile images of a folder in the Poznań 2023 layout (``images/<split>/*``, JPEG, PNG or
    TIFF; every split), sorted.

    Parameters
    ----------
    root : str or os.PathLike
        The dataset folder (``images/<split>/``, ``labels/<split>/``).

    Returns
    -------
    list of Path
        The images with a suffix of :data:`TILE_SUFFIXES` (any case), sorted by path.

    Raises
    ------
    InputFileNotFoundError
        If ``root`` has no ``images/`` folder, or no tile image in its split folders.
    """
    root = Path(root)
    if not root.is_dir():
        raise InputFileNotFoundError(f"the dataset folder {root} does not exist; check the --poznan path (a folder "
                                     "laid out as images/{train,val}/ + labels/{train,val}/, YOLO-seg)")
    if not (root / "images").is_dir():
        hint = " (this is an images/ folder itself: pass the folder above it)" if root.name.lower() == "images" else ""
        raise InputFileNotFoundError(f"{root} has no images/ folder{hint}; pass a dataset folder laid out as "
                                     "images/{train,val}/ + labels/{train,val}/ (YOLO-seg)")
    imgs = sorted(p for p in root.glob("images/*/*") if p.suffix.lower() in TILE_SUFFIXES)
    if not imgs:
        raise InputFileNotFoundError(f"{root}/images has no tile images (.jpg, .png, .tif) in split folders; "
                                     "lay them out as images/train/*.jpg, images/val/*.jpg")
    return imgs


def _poznan_label(p: Path) -> Path:
    return p.parents[2] / "labels" / p.parent.name / (p.stem + ".txt")


def file_sha256_16(path: str | os.PathLike) -> str:
    """The first 16 hex digits of a file's SHA-256: how training metadata name a model file (an
    ``--init`` start, a detector mining hard negatives or averaged), whatever its name."""
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()[:16]


def tile_split(root: str | os.PathLike, *, keep_split: bool, val_fraction: float, seed: int,
               cache: Path | None, max_images: int | None, crossing_class: int) -> dict:
    """Train/validation tiles of a dataset folder, after checking its labels hold crossings.

    ``keep_split``: the folder's own ``images/train`` and ``images/val``; else every split pooled
    and split spatially (:func:`zebra_gis.training.split.spatial_split`: the published Poznań
    split is random, tiles of one street fall in both).

    Parameters
    ----------
    root : str or os.PathLike
        The dataset folder (Poznań layout, :func:`poznan_images`).
    keep_split : bool, keyword-only
        Use the folder's own ``images/train`` and ``images/val`` (then ``val_fraction``, ``seed``
        and ``cache`` are unused) instead of a spatial split of all tiles.
    val_fraction : float, keyword-only
        Share of the tiles (whole spatial groups) kept for validation.
    seed : int, keyword-only
        Seed of the spatial split.
    cache : Path or None, keyword-only
        JSON file caching the spatial split; None = computed anew.
    max_images : int or None, keyword-only
        Use only the first this many tiles (sorted), before the split; None or 0 = all.
    crossing_class : int, keyword-only
        Label id of the crossings, checked with :func:`check_crossing_labels`.

    Returns
    -------
    dict
        ``train`` and ``val`` (lists of image paths as str) and ``summary`` (how the split was made).

    Raises
    ------
    InputFileNotFoundError
        If ``root`` holds no tiles (:func:`poznan_images`), or with ``keep_split`` no
        ``images/train`` or no ``images/val`` tiles.
    EmptyAreaError
        If its labels hold no polygon of ``crossing_class`` but other labels.
    """
    from zebra_gis.training.split import spatial_split

    imgs = poznan_images(root)
    if not (Path(root) / "labels").is_dir():  # before the split: on 990 tiles it takes minutes
        first = _poznan_label(imgs[0]).relative_to(Path(root))
        raise InputFileNotFoundError(f"{root} has no labels/ folder (YOLO-seg, e.g. {first.as_posix()} for "
                                     f"{imgs[0].relative_to(Path(root)).as_posix()}); add the labels (an empty "
                                     "labels/<split>/ folder for negative tiles only) or check the --poznan path")
    if max_images:
        imgs = imgs[:max_images]
    check_crossing_labels([_poznan_label(p) for p in imgs], crossing_class, where=str(root))
    if not keep_split:
        split = spatial_split(imgs, val_fraction=val_fraction, seed=seed, cache=cache)
        split["summary"] = {**split["summary"], "seed": seed, "val_fraction": val_fraction}
    else:
        split = {name: [str(p) for p in imgs if p.parent.name == name] for name in ("train", "val")}
        if not split["train"] or not split["val"]:
            raise InputFileNotFoundError(f"{root} has no images/{'train' if not split['train'] else 'val'}/ tiles "
                                         "for --keep-split; put the validation tiles in images/val/ or leave the "
                                         "split to the spatial grouping")
        split["summary"] = {"method": "folders", "train": len(split["train"]), "val": len(split["val"])}
    # which tiles were held out (split/name, as benchmarks/data/poznan_val_tiles.txt lists them), checkable
    # against another run's
    names = "\n".join(sorted(f"{Path(v).parent.name}/{Path(v).name}" for v in split["val"]))
    split["summary"]["val_sha256_16"] = hashlib.sha256(names.encode()).hexdigest()[:16]
    return split


def require_training_tiles(split: dict, root: str | os.PathLike, *, others: bool) -> None:
    """Refuse a :func:`tile_split` that leaves no training tile when no other training data are given.

    A small folder whose tiles overlap forms one spatial group, which the split puts in validation
    whole; the run then stopped on "no training images ... check the paths", naming neither.

    Parameters
    ----------
    split : dict
        The result of :func:`tile_split`.
    root : str or os.PathLike
        The dataset folder (for the message).
    others : bool, keyword-only
        Other training images are given (``--synthetic``): an all-validation split is then allowed.

    Raises
    ------
    EmptyAreaError
        If ``split`` has no training tile and ``others`` is False.
    """
    from zebra_gis.errors import EmptyAreaError

    if split["train"] or others:
        return
    summ = split.get("summary") or {}
    groups = f" in {summ['groups']} spatial group(s)" if "groups" in summ else ""
    raise EmptyAreaError(f"the split of --poznan {root} leaves no training tile: its {len(split['val'])} tile(s)"
                         f"{groups} all went to validation; add tiles (overlapping ones count as one group), "
                         "pass --synthetic folders, or --keep-split with tiles in images/train/")


def load_poznan(root: str | os.PathLike, *, model_gsd: float, images: list[Path] | None = None,
                pos_class: int = 2, tile_gsd: float = 0.10) -> list[Sample]:
    """Load tiles of a folder in the Poznań layout (``tile_gsd`` m/px, 0.10 for Poznań) at
    ``model_gsd``; ``pos_class`` is the crossings' label id (2 in Poznań; the others are negatives).

    Parameters
    ----------
    root : str or os.PathLike
        The dataset folder (``images/<split>/``, ``labels/<split>/`` YOLO-seg).
    model_gsd : float, keyword-only
        Metres per pixel of the samples.
    images : list of Path, optional, keyword-only
        The tiles to load (e.g. one side of :func:`tile_split`); None = every tile of every split.
    pos_class : int, keyword-only
        Label id of the crossings.
    tile_gsd : float, keyword-only
        Metres per pixel of the tiles.

    Returns
    -------
    list of Sample
        One per tile, ``domain`` ``"poznan"``.

    Raises
    ------
    InputFileNotFoundError
        If ``images`` is None and ``root`` holds no tiles, or an image does not exist.
    CorruptFileError
        An undecodable image or a malformed label line (:func:`load_yolo_folder`).
    """
    imgs = images if images is not None else poznan_images(root)
    return load_yolo_folder([Path(p) for p in imgs], _poznan_label, src_gsd=float(tile_gsd), model_gsd=model_gsd,
                            pos_class=int(pos_class), domain="poznan")


def require_crossings(samples: list, what: str) -> None:
    """Refuse training data without a single crossing label (a run trained on no crossing: its
    label files missing, empty, or boxes instead of polygons)."""
    if not any(len(s.pos) for s in samples):
        raise EmptyAreaError(f"the {what} training data hold {len(samples)} images but no crossing label (polygons of "
                             "the crossing class in labels/<image>.txt); check the label folder and --crossing-class")


def summary_key(summary: dict, folder: str | os.PathLike, *, prefix: str = "") -> str:
    """``prefix + name`` of a training folder, a new key of ``summary``: ``name#2``... when two
    folders share a name (``a/patches`` and ``b/patches`` overwrote each other's record)."""
    base = f"{prefix}{Path(folder).name}"
    key, k = base, 2
    while key in summary:
        key, k = f"{base}#{k}", k + 1
    return key


def load_synthetic(folder: str | os.PathLike, *, model_gsd: float, limit: int | None = None) -> list[Sample]:
    """Load a ``synth-patches`` folder (``images/``, ``labels/``, ``orientation.json``) at ``model_gsd``.

    The patches' GSD is ``orientation.json``'s ``gsd`` (0.10 m/px, with a warning, when the file is
    missing: an unfinished run); label class 2 is the crossings, every other class a negative.

    Parameters
    ----------
    folder : str or os.PathLike
        The patch folder.
    model_gsd : float, keyword-only
        Metres per pixel of the samples.
    limit : int, optional, keyword-only
        Load only the first this many patches (sorted by name); None = all.

    Returns
    -------
    list of Sample
        One per ``images/*.jpg``, ``domain`` ``"synthetic:<source name>"``, ``info`` the patch's
        record in ``orientation.json`` (``{}`` if none).

    Raises
    ------
    InputFileNotFoundError
        If ``folder`` has no ``images/`` folder.
    CorruptFileError
        An undecodable patch or a malformed label line (:func:`load_yolo_folder`).
    """
    folder = Path(folder)
    if not (folder / "images").is_dir():
        raise InputFileNotFoundError(f"{folder} has no images/ folder; render patches with zebra-gis synth-patches")
    meta = {}
    if (folder / "orientation.json").exists():
        try:
            meta = json.loads((folder / "orientation.json").read_text(encoding="utf-8"))
        except (json.JSONDecodeError, UnicodeDecodeError) as exc:
            raise CorruptFileError(f"{folder / 'orientation.json'} is not valid JSON ({exc}); render the patches again "
                                   "(zebra-gis synth-patches) or delete the file") from None
    else:
        log.warning("%s has no orientation.json (written when a synth-patches run completes): an unfinished "
                    "run? Its patches are read at 0.10 m/px; render the set again to be sure", folder)
    if not isinstance(meta, dict):
        raise CorruptFileError(f"{folder / 'orientation.json'} is not a synth-patches record (a JSON object with "
                               "gsd and images); render the patches again with zebra-gis synth-patches")
    try:
        gsd = float(meta.get("gsd", 0.1))
    except (TypeError, ValueError):
        gsd = math.nan
    if not (math.isfinite(gsd) and gsd > 0):
        raise CorruptFileError(f"{folder / 'orientation.json'}: gsd {meta.get('gsd')!r} is not a number of metres per "
                               "pixel; render the patches again with zebra-gis synth-patches")
    imgs = sorted((folder / "images").glob("*.jpg"))
    if not imgs:
        others = sorted(p.suffix for p in (folder / "images").iterdir() if p.is_file())[:1]
        raise InputFileNotFoundError(
            f"{folder / 'images'} holds no .jpg patch" + (f" (only {others[0]} files: patches are JPEGs)" if others else "")
            + "; render patches with zebra-gis synth-patches, or check the path")
    if limit is not None:
        imgs = imgs[:limit]
    name = Path(str(meta.get("source", folder.name))).name.split(".")[0] or folder.name
    samples = load_yolo_folder(imgs, lambda p: folder / "labels" / (p.stem + ".txt"), src_gsd=gsd,
                               model_gsd=model_gsd, domain=f"synthetic:{name}")
    for s in samples:
        s.info = (meta.get("images") or {}).get(Path(s.source).stem, {})
    return samples
