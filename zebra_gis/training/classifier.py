"""Training of the verification classifier (paper §3.2.2) and its ONNX export.

Crops of ``crop_size_m`` metres (at the model GSD) centred on candidates:

* positives: centres of labelled pedestrian crossings (label polygons within 1 m merged) and
  the detector's true-positive detections (centred as at inference time);
* negatives: bicycle crossings (Poznań, synthetic), random points away from crossings (road
  crops at intersections dominate the Poznań tiles), and the detector's own false positives on
  the training images (hard negatives: stop lines, hatchings, bus lanes, cycle lanes...).

Augmentation: rotation, flip, scale ±20 %, centre jitter (σ 0.5 m), photometric (as the detector).
"""

from __future__ import annotations

import datetime as _dt
import logging
import math
import os
import time
from pathlib import Path
from typing import Any

import numpy as np
import shapely.affinity
from affine import Affine
from shapely.geometry import Point, Polygon

from zebra_gis.errors import EmptyAreaError, InputFileNotFoundError, ModelError, OptionError
from zebra_gis.progress import ProgressCallback, report
from zebra_gis.training.augment import AugmentConfig, geometric_matrix, photometric, warp_sample
from zebra_gis.training.data import (
    Sample,
    file_sha256_16,
    load_poznan,
    load_synthetic,
    merge_touching,
    require_crossings,
    require_training_tiles,
    summary_key,
    tile_split,
)
from zebra_gis.training.detector import (
    MEAN,
    STD,
    check_number,
    check_width,
    jsonl_emitter,
    seed_everything,
    training_license_note,
)

__all__ = ["train_classifier", "candidates", "auc"]

log = logging.getLogger(__name__)

#: written into the metadata of every classifier trained by this code; bump it with the shipped
#: weights (1.1.0: also trained on striped-roof renders). The shipped ``classifier.onnx`` carries it
CLASSIFIER_VERSION = "1.1.0"


def auc(scores, labels) -> float:
    """Area under the ROC curve (Mann–Whitney U), ties counted half.

    Parameters
    ----------
    scores : array_like of float
        Classifier scores (higher = more likely positive).
    labels : array_like of bool
        True for the positives, same length as ``scores``.

    Returns
    -------
    float
        The AUC in [0, 1]; NaN when there is no positive or no negative.
    """
    s = np.asarray(scores, float)
    y = np.asarray(labels, bool)
    pos, neg = s[y], s[~y]
    if len(pos) == 0 or len(neg) == 0:
        return float("nan")
    order = np.argsort(np.concatenate([pos, neg]), kind="mergesort")
    allv = np.concatenate([pos, neg])[order]
    ranks = np.empty(len(allv))
    i = 0
    while i < len(allv):  # average ranks of ties
        j = i
        while j + 1 < len(allv) and allv[j + 1] == allv[i]:
            j += 1
        ranks[i:j + 1] = (i + j) / 2.0 + 1
        i = j + 1
    r = np.empty(len(allv))
    r[order] = ranks
    rp = r[: len(pos)].sum()
    return float((rp - len(pos) * (len(pos) + 1) / 2) / (len(pos) * len(neg)))


#: candidate kinds (see :func:`candidates`) that ``hard_negative_weight`` applies to
HARD_NEGATIVE_CANDIDATES = ("det_fp", "synth_negative")
#: where :func:`candidates` runs the detector (see there)
MINE_AT = ("model", "source")


def _check_mine_at(mine_at: str) -> None:
    if mine_at not in MINE_AT:
        raise OptionError(f"mine_at must be 'source' or 'model', got {mine_at!r}")


def candidates(samples: list[Sample], *, gsd: float, rng: np.random.Generator, detector=None,
               n_random: int = 3, min_dist_m: float = 3.0,
               mine_at: str = "model") -> list[tuple[int, float, float, int, str]]:
    """Candidate crop centres ``(sample index, x, y, label, kind)`` at the model GSD.

    With a ``detector``, its detections become positives (``det_tp``) or hard negatives
    (``det_fp``). ``mine_at="model"`` (the shipped classifiers' recipe) runs it on the image
    already resampled to ``gsd``, the classifier's; ``"source"`` runs it on each image file as
    stored (a Poznań tile at 0.10 m, a render at its own GSD), resampled to the detector's GSD by
    the detector itself, as at inference on an orthophoto. Samples without a readable source
    fall back to ``"model"``.

    Per sample: the centroid of each labelled crossing (label pieces within 1 m merged; ``label``,
    positive), of each labelled non-crossing at least 1 m from a crossing (``bicycle``), the
    recorded hard negative of a synthetic patch centred on one (``synth_negative``, see
    :func:`~zebra_gis.training.synthdata.render_patch_set`), ``n_random`` random points
    (``random``) and the detector's detections at score ≥ 0.3: a detection within 1.5 m of a
    crossing, or overlapping it by more than 30 % of the smaller area, is ``det_tp``; one farther
    than 4 m from every crossing is ``det_fp``; those in between are dropped. Centres outside the
    image are dropped.

    Parameters
    ----------
    samples : list of Sample
        Training images at the model GSD.
    gsd : float, keyword-only
        Model GSD (m/px) of the samples: converts the metre distances to pixels.
    rng : numpy.random.Generator, keyword-only
        Source of the random points.
    detector : zebra_gis.detect.Detector, optional, keyword-only
        Detector whose detections are mined; None = no ``det_tp`` / ``det_fp`` candidates.
    n_random : int, keyword-only
        Random negatives per sample (at most 50 points are tried for them).
    min_dist_m : float, keyword-only
        Least distance (metres) of a random or ``synth_negative`` centre from every labelled crossing.
    mine_at : {"model", "source"}, keyword-only
        Where the detector runs (see above).

    Returns
    -------
    list of tuple
        ``(sample index, x, y, label, kind)``: ``x, y`` in model pixels of the sample, ``label``
        1 (crossing) or 0, ``kind`` one of ``label``, ``bicycle``, ``synth_negative``,
        ``random``, ``det_tp``, ``det_fp``.

    Raises
    ------
    OptionError
        If ``mine_at`` is neither ``"model"`` nor ``"source"``.
    """
    _check_mine_at(mine_at)
    out: list[tuple[int, float, float, int, str]] = []
    for k, s in enumerate(samples):
        h, w = s.image.shape[:2]
        # 1 m, not LABEL_MERGE_TOL_M: the shipped classifier was trained so (a centre between two
        # close crossings still shows both in the 16 m crop)
        truth = merge_touching(s.pos, tol_px=1.0 / gsd)
        tpolys = [Polygon(t).buffer(0) for t in truth if len(t) >= 3]
        for t in tpolys:
            c = t.centroid
            if 0 <= c.x < w and 0 <= c.y < h:
                out.append((k, c.x, c.y, 1, "label"))
        for nb in s.neg:
            c = Polygon(nb).buffer(0).centroid
            if 0 <= c.x < w and 0 <= c.y < h and not any(t.distance(c) < 1.0 / gsd for t in tpolys):
                out.append((k, c.x, c.y, 0, "bicycle"))
        px = _target_px(s, gsd) if str(s.info.get("kind", "")).startswith("negative:") else None
        if px is not None:
            x, y = px
            if 0 <= x < w and 0 <= y < h and all(t.distance(Point(x, y)) > min_dist_m / gsd for t in tpolys):
                out.append((k, x, y, 0, "synth_negative"))
        tries = 0
        got = 0
        while got < n_random and tries < 50:
            tries += 1
            x, y = rng.uniform(0, w), rng.uniform(0, h)
            if all(t.distance(Point(x, y)) > min_dist_m / gsd for t in tpolys):
                out.append((k, x, y, 0, "random"))
                got += 1
        if detector is not None:
            img, img_gsd = _mining_image(s, gsd, mine_at)
            k_px = img_gsd / gsd   # mining-image px -> model px
            dets = detector.detect_chip(img, gsd=img_gsd, score_threshold=0.3)
            for d in dets:
                c = Point(d.center_px[0] * k_px, d.center_px[1] * k_px)
                p = shapely.affinity.scale(d.polygon, k_px, k_px, origin=(0, 0)) if k_px != 1 else d.polygon
                hit = any(t.distance(c) < 1.5 / gsd or (p.intersects(t) and p.intersection(t).area > 0.3 * min(p.area, t.area))
                          for t in tpolys)
                near = any(t.distance(c) < 4.0 / gsd for t in tpolys)
                if hit:
                    out.append((k, c.x, c.y, 1, "det_tp"))
                elif not near:
                    out.append((k, c.x, c.y, 0, "det_fp"))
    return out


def _mining_image(s: Sample, gsd: float, mine_at: str) -> tuple[np.ndarray, float]:
    """The image the detector mines ``s`` on, and its GSD (see :func:`candidates`)."""
    if mine_at == "source" and s.src_gsd and s.source and abs(s.src_gsd - gsd) > 1e-9:
        from zebra_gis.detect import read_image
        from zebra_gis.errors import ZebraGisError

        try:  # read as training and inference read it (a 16-bit tile stretched, no-data blank)
            img, _ = read_image(s.source)
        except (ZebraGisError, OSError) as exc:
            log.debug("mining %s at the model's resolution: %s", s.source, exc)
        else:
            return img, float(s.src_gsd)
    return s.image, gsd


def _target_px(s: Sample, gsd: float) -> tuple[float, float] | None:
    """Pixel (at ``gsd``) of the crossing / hard negative a synthetic patch was centred near, or None.

    :func:`~zebra_gis.training.synthdata.render_patch_set` records it as ``target_xy`` (world) with
    the patch's ``transform`` (pixels of the rendered ``gsd``).
    """
    info = s.info or {}
    if "target_xy" not in info or "transform" not in info:
        return None
    t = Affine(*(float(v) for v in info["transform"][:6]))
    if t.is_degenerate:
        return None
    col, row = ~t @ (float(info["target_xy"][0]), float(info["target_xy"][1]))
    k = float(info.get("gsd", gsd)) / gsd
    return col * k, row * k


def _crops(rng, samples, cands, size: int, cfg: AugmentConfig | None, jitter_px: float) -> np.ndarray:
    x = np.empty((len(cands), 3, size, size), np.float32)
    for i, (k, cx, cy, _lab, _kind) in enumerate(cands):
        s = samples[k]
        if cfg is not None:
            c = (cx + rng.normal(0, jitter_px), cy + rng.normal(0, jitter_px))
            m = geometric_matrix(rng, c, size, cfg)
        else:
            m = np.array([[1.0, 0.0, size / 2 - cx], [0.0, 1.0, size / 2 - cy]])
        img, _ = warp_sample(s.image, None, m, size)
        if cfg is not None:
            img = photometric(rng, img, cfg)
        x[i] = img.transpose(2, 0, 1)
    return x


#: Settings of a classifier trained from scratch (an ``init`` gives its own).
_SETTING_DEFAULTS = {"model_gsd": 0.2, "crop_size_m": 16.0, "width": (16, 32, 48, 64)}


def _read_init(init: str | os.PathLike) -> dict[str, Any]:
    """The state, width, settings and provenance of a classifier ONNX to start from."""

    from zebra_gis.models.runtime import OnnxModel
    from zebra_gis.training.nets import classifier_state_from_onnx

    path = Path(init)
    if not path.is_file():
        raise InputFileNotFoundError(f"--init {path}: no such file (give a classifier .onnx written by "
                                     "train-classifier, e.g. the shipped zebra_gis/models/classifier.onnx)")
    state, width = classifier_state_from_onnx(path)  # names the problem: not ONNX, a detector, no CropClassifier
    md = OnnxModel(path, threads=1).metadata
    settings = {}
    for key, get in (("model_gsd", lambda: float(md["gsd_m"])), ("crop_size_m", lambda: float(md["crop_size_m"]))):
        try:  # each on its own: one missing key does not drop the other
            settings[key] = get()
        except (KeyError, TypeError, ValueError):
            pass
    info = {"init": path.name, "sha256_16": file_sha256_16(path),
            "version": md.get("version")}
    return {"state": state, "width": width, "settings": settings, "info": info}


def _settings(start: dict[str, Any] | None, **given: Any) -> tuple[Any, Any, Any]:
    """``model_gsd, crop_size_m, width``: each as given, else the ``init``'s, else the defaults."""
    known = {} if start is None else {**start["settings"], "width": start["width"]}
    out = []
    for key in ("model_gsd", "crop_size_m", "width"):
        value = given[key]
        if value is None:
            value = known.get(key, _SETTING_DEFAULTS[key])
            if start is not None:
                log.info("%s %s from --init %s", key, value, start["info"]["init"])
        out.append(value)
    return tuple(out)


def train_classifier(
    *,
    out: str | os.PathLike,
    poznan: str | os.PathLike | None = None,
    synthetic: list[str | os.PathLike] | tuple = (),
    synthetic_val: list[str | os.PathLike] | tuple = (),
    detector: str | os.PathLike | None = None,
    epochs: int = 8,
    seed: int = 0,
    model_gsd: float | None = None,
    crop_size_m: float | None = None,
    batch_size: int = 64,
    lr: float = 3e-3,
    width: tuple[int, int, int, int] | None = None,
    init: str | os.PathLike | None = None,
    val_fraction: float = 0.2,
    split_seed: int = 0,
    split_cache: str | os.PathLike | None = None,
    max_steps: int | None = None,
    max_images: int | None = None,
    threads: int = 2,
    log_file: str | os.PathLike | None = None,
    mine_at: str = "model",
    hard_negative_weight: float = 1.0,
    crossing_class: int = 2,
    tile_gsd: float = 0.10,
    keep_split: bool = False,
    model_version: str | None = None,
    progress: ProgressCallback | None = None,
) -> dict[str, Any]:
    """Train the verification classifier and export ``out`` (ONNX with metadata).

    ``detector`` (an ONNX detector path) adds its true/false positives on the training images
    as positives / hard negatives, mined on the images at the classifier's GSD or at their stored
    resolution (``mine_at``, see :func:`candidates`). ``hard_negative_weight`` multiplies the loss of the hard
    negatives (the detector's false positives and the synthetic patches' recorded hard negatives),
    which are few beside the random crops. The Poznań split is the same spatial split as the detector's
    (same ``split_seed``, ``val_fraction`` and ``split_cache``). Other parameters as
    :func:`~zebra_gis.training.detector.train_detector` (``crossing_class``, ``tile_gsd``,
    ``keep_split`` and ``model_version`` too).

    Parameters
    ----------
    out : path, keyword-only
        ONNX file to write.
    poznan : path, optional, keyword-only
        A folder of real tiles in the ``poznan2023`` layout (``images/<split>/``,
        ``labels/<split>/`` YOLO-seg): the Poznań set or one's own city's; split spatially into
        train/val (every split pooled) unless ``keep_split``.
    synthetic : list of path, keyword-only
        ``synth-patches`` folders used for training.
    synthetic_val : list of path, keyword-only
        ``synth-patches`` folders (other cities) only evaluated, never trained on (their
        candidates pooled into one ``synthetic_heldout`` metric).
    detector : path, optional, keyword-only
        Detector ONNX whose detections on the training (and validation) images become positives
        (true positives) and hard negatives (false positives); run with its own TTA default.
        None = no mined candidates.
    epochs : int, keyword-only
        Passes over the training candidates (one augmented crop per candidate and epoch).
    seed : int, keyword-only
        Seed of everything (candidates, data order, augmentation, initialisation).
    model_gsd : float, optional, keyword-only
        Model ground sampling distance (m/px) of the crops; default ``init``'s, else 0.2.
    crop_size_m : float, optional, keyword-only
        Crop side (metres); the crop is ``crop_size_m / model_gsd`` px, rounded up to an even
        number (16 m at 0.2 m/px: 80 px), and the metadata records the side actually used;
        default ``init``'s, else 16.
    batch_size, lr : int, float, keyword-only
        Optimiser settings (AdamW, one-cycle schedule); a fine-tune from ``init`` wants a lower
        ``lr`` (e.g. 1e-3).
    width : tuple of int, optional, keyword-only
        Channels of the :class:`~zebra_gis.training.nets.CropClassifier` stages; default
        ``init``'s, else (16, 32, 48, 64).
    init : path, optional, keyword-only
        Classifier ONNX to start from instead of random weights (fine-tuning, e.g. the shipped
        ``zebra_gis/models/classifier.onnx`` on one's own city's tiles): its weights are read back
        (:func:`~zebra_gis.training.nets.classifier_state_from_onnx`), its batch norms calibrated
        on training crops (the function it computes kept), and its GSD, crop and width are the
        defaults of this run. ``training.init`` in the metadata names it (file, hash, version).
    val_fraction : float, keyword-only
        Share of Poznań tiles (whole spatial groups) kept for validation.
    split_seed : int, keyword-only
        Seed of the spatial split, independent of ``seed`` so that runs with other training seeds
        keep the same validation tiles.
    split_cache : path, optional, keyword-only
        JSON file caching the spatial split (its computation takes minutes).
    max_steps : int, optional, keyword-only
        Stop after this many optimiser steps (smoke tests; the per-epoch validation is then skipped).
    max_images : int, optional, keyword-only
        Use at most this many images per source (smoke tests).
    threads : int, keyword-only
        torch threads (and the detector's onnxruntime threads).
    log_file : path, optional, keyword-only
        JSON-lines training log.
    mine_at : {"model", "source"}, keyword-only
        Run ``detector`` on the images after resampling to ``model_gsd``, or at their stored
        resolution (as on an orthophoto); see :func:`candidates`.
    hard_negative_weight : float, keyword-only
        Loss weight of the hard negatives (the detector's false positives, the synthetic patches'
        recorded hard negatives); 1 = as every other crop.
    crossing_class : int, keyword-only
        Label id of the crossings in ``poznan``'s labels (2 in Poznań); the other classes are
        negatives.
    tile_gsd : float, keyword-only
        Metres per pixel of ``poznan``'s tiles (0.10 for Poznań); they are resampled to ``model_gsd``.
    keep_split : bool, keyword-only
        Validate on the folder's own ``images/val`` tiles and train on ``images/train`` (instead of
        pooling them and splitting spatially).
    model_version : str, optional, keyword-only
        ``version`` written into the metadata (default the code's, :data:`CLASSIFIER_VERSION`).
    progress : ProgressCallback, optional, keyword-only
        Called with the training steps done and their total.

    Returns
    -------
    dict
        Summary: ``out``, ``params``, ``steps``, ``train_s``, ``total_s``, ``val_metrics`` (AUC,
        accuracy at 0.5 and accuracy per candidate kind on the Poznań validation tiles and the
        held-out synthetic folders), ``data`` (counts of images and candidates) and ``size_mb``.

    Raises
    ------
    OptionError
        An option out of range, checked before any data is loaded: ``width`` not four positive
        integers, ``lr`` or ``hard_negative_weight`` not > 0, ``epochs``, ``batch_size``,
        ``threads``, ``max_steps`` or ``max_images`` not whole numbers >= 1, ``model_gsd`` outside
        [0.01, 5] m/px, a ``crop_size_m`` under 8 model pixels, an unknown ``mine_at``; also no
        ``poznan`` and no ``synthetic``, ``val_fraction`` outside [0, 1), ``crossing_class`` < 0,
        ``tile_gsd`` outside [0.01, 5].
    ModelError
        ``detector`` is not a detector (a crossing classifier, say), or ``init`` not a classifier
        ONNX (or not of ``width``), checked before any data is loaded too.
    InputFileNotFoundError
        ``detector``, ``init`` or a data folder does not exist.
    EmptyAreaError
        The folders hold no training image, or ``poznan``'s labels no polygon of ``crossing_class``.
    """
    import onnx  # noqa: F401  (the export needs it: a partial [train] install fails now, not after training)
    import torch

    from zebra_gis.detect import Detector
    from zebra_gis.training.export import export_onnx
    from zebra_gis.training.nets import (
        ClsExportWrapper,
        CropClassifier,
        calibrate_warm_start,
        count_params,
    )

    if poznan is None and not synthetic:
        raise OptionError("no training data: pass --poznan and/or --synthetic folders")
    _check_mine_at(mine_at)
    check_number("hard_negative_weight", hard_negative_weight, option="--hard-negative-weight", low=0,
                 low_open=True, example="1")  # (a hand-written `> 0` here raised TypeError for a string)
    # the other options before minutes of data loading (bad values died inside torch)
    from zebra_gis.export.atomic import check_output_path

    check_output_path(out, overwrite=True, option="--out", create_parent=True, suffixes=(".onnx",))  # before hours of work
    start = _read_init(init) if init is not None else None  # a detector or text file fails now
    model_gsd, crop_size_m, width = _settings(start, model_gsd=model_gsd, crop_size_m=crop_size_m, width=width)
    width = check_width(width)
    if start is not None and tuple(width) != tuple(start["width"]):
        raise ModelError(f"--init {init} is a CropClassifier of width {list(start['width'])}, not {list(width)}: "
                         "leave width out to fine-tune it")
    lr = check_number("lr", lr, low=0, low_open=True, example="3e-3")
    epochs = check_number("epochs", epochs, option="--epochs", low=1, integer=True, example="8")
    batch_size = check_number("batch_size", batch_size, low=1, integer=True, example="64")
    model_gsd = check_number("model_gsd", model_gsd, option="--gsd", low=0.01, high=5, example="0.2")
    crop_size_m = check_number("crop_size_m", crop_size_m, option="--crop-m", low=0, low_open=True, example="16")
    from zebra_gis.models.runtime import MAX_INPUT_SIZE

    if crop_size_m / model_gsd > MAX_INPUT_SIZE:  # the input_size a loaded model may have
        raise OptionError(f"crop_size_m={crop_size_m:g} m is {crop_size_m / model_gsd:.0f} px at {model_gsd:g} m/px, "
                          f"more than the {MAX_INPUT_SIZE} px a model may take; use a smaller --crop-m or a coarser --gsd")
    if crop_size_m / model_gsd < 8:
        raise OptionError(f"crop_size_m={crop_size_m:g} m is {crop_size_m / model_gsd:.1f} px at {model_gsd:g} m/px; "
                          f"the classifier needs crops of at least 8 px: use e.g. --crop-m {8 * model_gsd:g} or more")
    max_steps = check_number("max_steps", max_steps, option="--max-steps", low=1, integer=True, none_ok=True,
                             example="10")
    max_images = check_number("max_images", max_images, low=1, integer=True, none_ok=True, example="20")
    threads = check_number("threads", threads, option="--threads", low=1, integer=True, example="2")
    val_fraction = check_number("val_fraction", val_fraction, low=0, high=1, high_open=True, example="0.2")
    crossing_class = check_number("crossing_class", crossing_class, option="--crossing-class", low=0, integer=True,
                                  example="2")
    tile_gsd = check_number("tile_gsd", tile_gsd, option="--tile-gsd", low=0.01, high=5, example="0.10")
    # a classifier (or any non-detector) as --detector fails now, not after the data are loaded
    det = Detector(detector, threads=threads) if detector else None
    t_start = time.perf_counter()
    seed_everything(seed, threads)
    emit = jsonl_emitter(log_file, log)

    size = int(round(crop_size_m / model_gsd))
    size += size % 2
    train: list[Sample] = []
    val: list[Sample] = []
    data_summary: dict[str, Any] = {}
    if poznan is not None:
        split = tile_split(poznan, keep_split=keep_split, val_fraction=val_fraction, seed=split_seed,
                           cache=Path(split_cache) if split_cache else None, max_images=max_images,
                           crossing_class=int(crossing_class))
        require_training_tiles(split, poznan, others=bool(synthetic))
        kw = {"model_gsd": model_gsd, "pos_class": int(crossing_class), "tile_gsd": tile_gsd}
        train += load_poznan(poznan, images=[Path(p) for p in split["train"]], **kw)
        val += load_poznan(poznan, images=[Path(p) for p in split["val"]], **kw)
        data_summary["poznan"] = {"folder": Path(poznan).name, "crossing_class": int(crossing_class),
                                  "tile_gsd_m": tile_gsd, "train_tiles": len(train), "val_tiles": len(val),
                                  "train_crossings": sum(len(s.pos) for s in train),
                                  "val_crossings": sum(len(s.pos) for s in val),
                                  "split": split["summary"]}
    for d in synthetic:
        ss = load_synthetic(d, model_gsd=model_gsd, limit=max_images)
        train += ss
        data_summary[summary_key(data_summary, d, prefix="synthetic:")] = {"train_patches": len(ss),
                                                                   "crossings": sum(len(s.pos) for s in ss)}
    sval = [s for d in synthetic_val for s in load_synthetic(d, model_gsd=model_gsd, limit=max_images)]
    if not train:
        raise EmptyAreaError("no training images in the given --poznan/--synthetic folders; check the paths")
    require_crossings(train, "--poznan/--synthetic")
    rng = np.random.default_rng([seed, 999])
    tr_c = candidates(train, gsd=model_gsd, rng=rng, detector=det, mine_at=mine_at)
    va_c = candidates(val, gsd=model_gsd, rng=np.random.default_rng([seed, 998]), detector=det,
                      mine_at=mine_at) if val else []
    sv_c = candidates(sval, gsd=model_gsd, rng=np.random.default_rng([seed, 997]), detector=det,
                      mine_at=mine_at) if sval else []

    def kinds(c: list[tuple]) -> dict[str, int]:
        out: dict[str, int] = {}
        for *_, lab, kind in c:
            out[f"{kind}:{lab}"] = out.get(f"{kind}:{lab}", 0) + 1
        return out

    data_summary["candidates_train"] = kinds(tr_c)
    data_summary["candidates_val"] = kinds(va_c)
    emit({"event": "data", **data_summary, "load_s": round(time.perf_counter() - t_start, 1)})
    labels = np.array([c[3] for c in tr_c], np.float32)
    weights = np.array([hard_negative_weight if c[4] in HARD_NEGATIVE_CANDIDATES else 1.0 for c in tr_c], np.float32)
    n_pos = float(labels.sum())
    n_neg = float(len(labels) - n_pos)
    pos_weight = torch.tensor(n_neg / max(n_pos, 1.0))

    net = CropClassifier(width=width)
    n_params = count_params(net)
    init_info = None
    if start is not None:
        net.load_state_dict(start["state"])
        # folded weights: the batch norms are identities; give them the statistics of augmented
        # training crops, keeping the eval-mode function (as train_detector does for an ONNX init)
        mean_t, std_t = torch.tensor(MEAN).view(1, 3, 1, 1), torch.tensor(STD).view(1, 3, 1, 1)

        def batch(rng, idx):
            xs = _crops(rng, train, [tr_c[i] for i in idx], size, AugmentConfig(), 0.5 / model_gsd)
            return (torch.from_numpy(xs) - mean_t) / std_t

        init_info = {**start["info"], "batchnorm_calibration": calibrate_warm_start(
            net, batch, n_samples=len(tr_c), batch_size=batch_size, seed=seed)}
        emit({"event": "init", **init_info})
    steps_per_epoch = math.ceil(len(tr_c) / batch_size)
    total = steps_per_epoch * epochs if max_steps is None else min(max_steps, steps_per_epoch * epochs)
    opt = torch.optim.AdamW(net.parameters(), lr=lr, weight_decay=1e-4)
    sched = torch.optim.lr_scheduler.OneCycleLR(opt, max_lr=lr, total_steps=max(total, 1), pct_start=0.15,
                                                div_factor=10.0, final_div_factor=100.0)
    mean = torch.tensor(MEAN).view(1, 3, 1, 1)
    std = torch.tensor(STD).view(1, 3, 1, 1)
    cfg = AugmentConfig()
    step = 0
    t_train = time.perf_counter()

    def predict(samples, cands) -> np.ndarray:
        net.eval()
        outp = []
        with torch.no_grad():
            for b in range(0, len(cands), 256):
                x = _crops(None, samples, cands[b:b + 256], size, None, 0.0)
                outp.append(torch.sigmoid(net((torch.from_numpy(x) - mean) / std)).numpy())
        return np.concatenate(outp) if outp else np.zeros(0)

    def metrics(samples, cands) -> dict:
        if not cands:
            return {}
        p = predict(samples, cands)
        y = np.array([c[3] for c in cands], bool)
        kinds_acc = {}
        for kind in sorted({c[4] for c in cands}):
            sel = np.array([c[4] == kind for c in cands])
            kinds_acc[kind] = round(float(((p[sel] >= 0.5) == y[sel]).mean()), 4)
        return {"n": len(cands), "auc": round(auc(p, y), 4), "accuracy": round(float(((p >= 0.5) == y).mean()), 4),
                "accuracy_by_kind": kinds_acc}

    for ep in range(epochs):
        net.train()
        erng = np.random.default_rng([seed, ep, 7])
        order = erng.permutation(len(tr_c))
        losses = []
        for b in range(steps_per_epoch):
            if step >= total:
                break
            idx = order[b * batch_size:(b + 1) * batch_size]
            xs = _crops(erng, train, [tr_c[i] for i in idx], size, cfg, 0.5 / model_gsd)
            x = (torch.from_numpy(xs) - mean) / std
            y = torch.from_numpy(labels[idx])
            loss = torch.nn.functional.binary_cross_entropy_with_logits(net(x), y, pos_weight=pos_weight,
                                                                        weight=torch.from_numpy(weights[idx]))
            opt.zero_grad(set_to_none=True)
            loss.backward()
            opt.step()
            sched.step()
            step += 1
            losses.append(loss.item())
            report(progress, step, total, "training classifier")
        rec = {"event": "epoch", "epoch": ep + 1, "step": step, "loss": round(float(np.mean(losses)), 4) if losses else None,
               "elapsed_s": round(time.perf_counter() - t_train, 1)}
        if va_c and (ep == epochs - 1 or (ep + 1) % 3 == 0) and max_steps is None:
            rec["val_poznan"] = metrics(val, va_c)
        emit(rec)
        if step >= total:
            break
    train_s = time.perf_counter() - t_train
    val_metrics: dict[str, Any] = {}
    if va_c:
        val_metrics["poznan_spatial_val"] = metrics(val, va_c)
    if sv_c:
        val_metrics["synthetic_heldout"] = metrics(sval, sv_c)
    if not model_version:
        log.warning("%s carries the code's version %s, that of the shipped classifier: pass --model-version to tell "
                    "your model apart (detect records it in run_info)", Path(out).name, CLASSIFIER_VERSION)
    metadata = {
        "model": "zebra_gis crossing verification classifier",
        "version": str(model_version) if model_version else CLASSIFIER_VERSION,
        "architecture": f"CropClassifier(width={list(width)}) CNN + global average pooling; {n_params} params",
        "task": "probability that the crop centre holds a painted pedestrian crossing; output (N,)",
        "input_size": [size, size],
        "input": "float32 NCHW RGB 0-255 (normalisation inside the graph), crop centred on the detection",
        "crop_size_m": size * model_gsd,
        "gsd_m": model_gsd,
        "normalisation": {"mean": MEAN, "std": STD, "applied": "inside the graph"},
        "classes": {"0": "not_crossing", "1": "pedestrian_crossing"},
        "score_threshold": 0.5,
        "training_data": data_summary,
        "training": {"epochs": epochs, "steps": step, "batch_size": batch_size, "lr": lr,
                     "pos_weight": round(float(pos_weight), 3), "train_seconds": round(train_s, 1),
                     "hard_negatives_from": Path(detector).name if detector else None,
                     # which detector: its name alone ("detector.onnx") did not tell the shipped releases apart
                     "hard_negatives_from_version": det.version if det is not None else None,
                     "hard_negatives_from_sha256_16": file_sha256_16(detector) if detector else None,
                     "hard_negatives_mined_at": mine_at if detector else None,
                     "hard_negative_weight": hard_negative_weight, "threads": threads, "init": init_info},
        "trained_at": _dt.datetime.now(_dt.UTC).isoformat(timespec="seconds"),
        "seed": seed,
        "val_metrics": val_metrics,
        "license_note": training_license_note(poznan, synthetic),
    }
    net.eval()
    export_onnx(ClsExportWrapper(net, MEAN, STD), torch.zeros(1, 3, size, size), out, metadata, spatial_dynamic=False)
    summary = {"out": str(out), "params": n_params, "steps": step, "train_s": round(train_s, 1),
               "total_s": round(time.perf_counter() - t_start, 1), "val_metrics": val_metrics,
               "data": data_summary, "size_mb": round(Path(out).stat().st_size / 1e6, 3)}
    emit({"event": "done", **summary})
    return summary
