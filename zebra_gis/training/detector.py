"""Training of the crossing detector (segmentation net) and its ONNX export.

``train_detector`` loads the Poznań tiles (spatially separated train/val split, see
:mod:`zebra_gis.training.split`) and any synthetic patch folders, trains
:class:`~zebra_gis.training.nets.CrossingSegNet` on augmented crops at the model GSD, evaluates
on the validation tiles with the very post-processing of :mod:`zebra_gis.detect`, and exports
the ONNX model with metadata. Seeded and deterministic for a given seed and thread count.
"""

from __future__ import annotations

import datetime as _dt
import json
import logging
import math
import os
import pickle
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any, cast

import cv2
import numpy as np

from zebra_gis.detect import mask_to_boxes, polygon_nms
from zebra_gis.errors import (
    EmptyAreaError,
    InputFileNotFoundError,
    ModelError,
    OptionError,
    OutputError,
    _is_int,
    check_number,
    exception_summary,
)
from zebra_gis.evaluate import match_detections
from zebra_gis.progress import ProgressCallback, report
from zebra_gis.training.augment import (
    AugmentConfig,
    degrade_crossings,
    geometric_matrix,
    photometric,
    warp_map,
    warp_sample,
)
from zebra_gis.training.data import (
    LABEL_MERGE_TOL_M,
    Sample,
    file_sha256_16,
    load_poznan,
    load_synthetic,
    merge_touching,
    require_crossings,
    require_training_tiles,
    separation_map,
    summary_key,
    tile_split,
)

__all__ = ["train_detector", "average_detectors", "evaluate_samples", "make_batch", "MEAN", "STD", "seed_everything"]

log = logging.getLogger(__name__)

MEAN = [110.0, 112.0, 108.0]
STD = [55.0, 53.0, 52.0]
#: written into the metadata of every detector trained or averaged by this code; bump it with the
#: shipped weights (1.1.0: fine-tuned at 0.15 m/px instead of 0.20; 1.2.0: two more fine-tunes at 0.15 m;
#: 1.3.0: three generations of fine-tunes at 0.125 m; 1.3.1: 1.3.0's weights with the metadata key
#: ``score_threshold_verified`` added, which training does not write; 1.3.2: 1.3.1's weights with the
#: one-channel reshape of :func:`~zebra_gis.training.export.single_channel_head`, which exports now add;
#: 1.4.0: fine-tuned at 0.10 m; 1.5.0: the mean of 1.4.0 and a fine-tune with striped-roof renders;
#: 1.6.0: a fine-tune of 1.4.0 with roof and worn-paint renders and 1.5.0's false positives weighted up).
#: The shipped ``detector.onnx`` carries it (tested)
DETECTOR_VERSION = "1.6.0"
#: inputs up to this many metres a side run whole, untiled (512 px at 0.15 m): a 72 m intersection
#: chip is then one forward pass, not four overlapping 512-px tiles
SINGLE_TILE_M = 76.8
#: inference tile side (model pixels) and the net's total stride, as written into the metadata
TILE_SIZE = 512
NET_STRIDE = 16


def single_tile_max_for(gsd: float) -> int:
    """``single_tile_max`` of a detector's metadata: the largest input side (model pixels) run as one
    tile, at least :data:`TILE_SIZE` and :data:`SINGLE_TILE_M` metres, a multiple of
    :data:`NET_STRIDE` (0.125 m → 624 px)."""
    return max(TILE_SIZE, -(-math.ceil(SINGLE_TILE_M / gsd - 1e-9) // NET_STRIDE) * NET_STRIDE)


def jsonl_emitter(log_file: str | os.PathLike | None, logger: logging.Logger):
    """A function that logs a record and appends it as one JSON line to ``log_file`` (if given).

    The file is checked (created) now, so a bad path fails before minutes of data loading, and is
    opened per record, so nothing is left open when training fails.

    Raises
    ------
    OutputError
        When ``log_file`` cannot be written.
    """
    def write(text: str) -> None:
        assert log_file is not None  # (called only with one)
        try:
            with open(log_file, "a", encoding="utf-8") as f:
                f.write(text)
        except OSError as exc:
            raise OutputError(f"cannot write the training log {log_file}: {exc.strerror or exc}; "
                              "choose a writable --log-file") from None

    if log_file:
        write("")

    def emit(rec: dict) -> None:
        logger.info("%s", rec)
        if log_file:
            write(json.dumps(rec) + "\n")

    return emit


def seed_everything(seed: int, threads: int) -> None:
    """Seed python, numpy and torch; fix the torch thread count; deterministic algorithms.

    Parameters
    ----------
    seed : int
        Seed of python's ``random``, numpy's legacy global generator and torch.
    threads : int
        torch intra-op threads (at least 1); results are reproducible for a given seed *and*
        thread count.
    """
    import random

    import torch

    random.seed(seed)
    np.random.seed(seed)  # noqa: NPY002 (legacy global RNG of third-party code)
    torch.manual_seed(seed)
    torch.set_num_threads(max(1, int(threads)))
    torch.use_deterministic_algorithms(True, warn_only=True)


def check_width(width: Any) -> tuple[int, int, int, int]:
    """``width`` as four positive channel counts (the net's channels at strides 2, 4, 8, 16).

    Raises
    ------
    OptionError
        If it is not four positive integers (a zero width died inside torch).
    """
    try:
        values = list(width)
        ok = len(values) == 4 and all(_is_int(v) and int(v) >= 1 for v in values)
    except TypeError:
        values, ok = width, False
    if not ok:
        raise OptionError(f"width={values!r} must be four positive channel counts (at strides 2, 4, 8, 16); "
                          "use e.g. --width 16,32,48,64")
    return cast("tuple[int, int, int, int]", tuple(int(v) for v in values))  # (four: checked above)


def _crop_center(rng: np.random.Generator, s: Sample, crop: int, pos_p: float) -> tuple[float, float]:
    h, w = s.image.shape[:2]
    if s.pos and rng.random() < pos_p:
        p = s.pos[int(rng.integers(len(s.pos)))]
        c = p.mean(axis=0) + rng.normal(0, crop * 0.2, 2)
    elif s.neg and rng.random() < 0.3:
        p = s.neg[int(rng.integers(len(s.neg)))]
        c = p.mean(axis=0) + rng.normal(0, crop * 0.2, 2)
    else:
        c = np.array([rng.uniform(0, w), rng.uniform(0, h)])
    return float(np.clip(c[0], 0, w)), float(np.clip(c[1], 0, h))


def make_batch(rng: np.random.Generator, samples: list[Sample], crop: int, cfg: AugmentConfig,
               *, pos_p: float = 0.6, stride: int = 4, sep_weight: float = 0.0, hard_weight: float = 0.0,
               ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Augmented crops (N, 3, crop, crop) float32 0–255, soft targets (N, 1, crop/stride, crop/stride)
    and per-pixel loss weights of the same shape: ``1 + sep_weight · separation map + hard_weight ·
    hard-negative map`` (all ones when the weights are 0 or a sample has no map; see
    :func:`zebra_gis.training.data.separation_map` and :func:`~zebra_gis.training.data.hard_negative_map`).
    The weights draw no random numbers, so they leave the crops of a seed unchanged.

    Parameters
    ----------
    rng : numpy.random.Generator
        Source of the crop centres and of every augmentation.
    samples : list of Sample
        One crop is made of each, in order.
    crop : int
        Crop side (model pixels); :func:`train_detector` uses multiples of 4.
    cfg : AugmentConfig
        Augmentation strengths (geometric, crossing degradations, photometric).
    pos_p : float, keyword-only
        Probability that a crop of a sample with crossings is centred near one (σ 0.2 ``crop``);
        else near a labelled non-crossing with probability 0.3, else anywhere in the image.
    stride : int, keyword-only
        Output stride of the net: the targets and weights are ``crop // stride`` a side
        (area-averaged mask).
    sep_weight : float, keyword-only
        Weight of the separation map (``Sample.sep``); 0 = unused.
    hard_weight : float, keyword-only
        Weight of the hard-negative map (``Sample.hard``); 0 = unused.

    Returns
    -------
    x : numpy.ndarray
        float32 ``(N, 3, crop, crop)`` RGB 0–255, not normalised.
    y : numpy.ndarray
        float32 ``(N, 1, crop // stride, crop // stride)`` soft targets in [0, 1].
    w : numpy.ndarray
        float32 per-pixel loss weights, shaped as ``y``.
    """
    xs = np.empty((len(samples), 3, crop, crop), np.float32)
    t = crop // stride
    ys = np.empty((len(samples), 1, t, t), np.float32)
    ws = np.ones((len(samples), 1, t, t), np.float32)
    for i, s in enumerate(samples):
        m = geometric_matrix(rng, _crop_center(rng, s, crop, pos_p), crop, cfg)
        img, msk = warp_sample(s.image, s.mask, m, crop)
        assert msk is not None  # (warped from s.mask, which every sample has)
        img = degrade_crossings(rng, img, msk, cfg)
        img = photometric(rng, img, cfg)
        xs[i] = img.transpose(2, 0, 1)
        ys[i, 0] = cv2.resize(msk.astype(np.float32) / 255.0, (t, t), interpolation=cv2.INTER_AREA)
        if sep_weight > 0 and s.sep is not None:
            sep = warp_map(s.sep, m, crop)
            ws[i, 0] += sep_weight * cv2.resize(sep.astype(np.float32) / 255.0, (t, t), interpolation=cv2.INTER_AREA)
        if hard_weight > 0 and s.hard is not None:
            hard = warp_map(s.hard, m, crop)
            ws[i, 0] += hard_weight * cv2.resize(hard.astype(np.float32) / 255.0, (t, t), interpolation=cv2.INTER_AREA)
    return xs, ys, ws


def _predict_prob(net, img: np.ndarray) -> np.ndarray:
    """Probability map (input resolution) of one image with the torch net (eval mode)."""
    import torch
    from torch.nn import functional as F  # noqa: N812

    h, w = img.shape[:2]
    hp, wp = -(-h // 16) * 16, -(-w // 16) * 16
    if (hp, wp) != (h, w):
        img = cv2.copyMakeBorder(img, 0, hp - h, 0, wp - w, cv2.BORDER_REFLECT_101)
    x = torch.from_numpy(img.transpose(2, 0, 1)[None].astype(np.float32))
    mean = torch.tensor(MEAN).view(1, 3, 1, 1)
    std = torch.tensor(STD).view(1, 3, 1, 1)
    with torch.no_grad():
        y = net((x - mean) / std)
        y = torch.sigmoid(F.interpolate(y, scale_factor=float(net.out_stride), mode="bilinear", align_corners=False))
    return y[0, 0, :h, :w].numpy()


def evaluate_samples(prob_fn, samples: list[Sample], *, gsd: float, mask_threshold: float = 0.5,
                     score_threshold: float = 0.5, min_area_m2: float = 1.0, merge_tol_m: float = LABEL_MERGE_TOL_M,
                     ) -> dict:
    """P/R/F1/centroid error of a probability function on samples (overlapping label pieces merged).

    The post-processing is :mod:`zebra_gis.detect`'s (components of the mask, minimum-area
    rectangles, polygon NMS); matching is :func:`zebra_gis.evaluate.match_detections`.

    Parameters
    ----------
    prob_fn : callable
        ``image (H, W, 3) uint8 -> probability map (H, W)`` at the image's resolution.
    samples : list of Sample
        Evaluation images at the model GSD, their crossing labels the truth.
    gsd : float, keyword-only
        Metres per pixel of the samples.
    mask_threshold : float, keyword-only
        Probability threshold of the mask.
    score_threshold : float, keyword-only
        Minimum mean probability of a component to count as a detection.
    min_area_m2 : float, keyword-only
        Minimum component area (m²).
    merge_tol_m : float, keyword-only
        Label pieces within this distance (metres) are merged into one truth crossing
        (:func:`~zebra_gis.training.data.merge_touching`).

    Returns
    -------
    dict
        ``images``, ``n_truth``, ``n_pred``, ``n_tp``, ``precision`` and ``recall`` (1.0 when
        there is nothing to divide by), ``f1``, ``ap50`` and ``centroid_error_median_m`` (metres,
        None without a match), summed over the samples.
    """
    n_truth = n_pred = n_tp = 0
    cerr: list[float] = []
    scores: list[float] = []
    tps: list[bool] = []
    for s in samples:
        prob = prob_fn(s.image)
        raw = mask_to_boxes(prob, threshold=mask_threshold, min_area_px=min_area_m2 / gsd ** 2)
        raw = [r for r in raw if r[1] >= score_threshold]
        from shapely.geometry import Polygon

        polys = [Polygon(r[0]) for r in raw]
        keep = polygon_nms(polys, np.array([r[1] for r in raw])) if raw else []
        raw = [raw[i] for i in keep]
        truth = merge_touching(s.pos, tol_px=merge_tol_m / gsd)
        m = match_detections([r[0] for r in raw], [r[1] for r in raw], truth, gsd=gsd)
        n_truth += m["n_truth"]
        n_pred += m["n_pred"]
        n_tp += m["n_tp"]
        cerr += [float(e) for e in m["center_error_m"] if np.isfinite(e)]
        scores += [r[1] for r in raw]
        tps += list(m["tp"])
    p = n_tp / n_pred if n_pred else 1.0
    r = n_tp / n_truth if n_truth else 1.0
    from zebra_gis.evaluate import average_precision

    return {"images": len(samples), "n_truth": n_truth, "n_pred": n_pred, "n_tp": n_tp,
            "precision": round(p, 4), "recall": round(r, 4),
            "f1": round(2 * p * r / (p + r), 4) if p + r else 0.0,
            "ap50": round(average_precision(scores, tps, n_truth), 4),
            "centroid_error_median_m": round(float(np.median(cerr)), 3) if cerr else None}


def train_detector(
    *,
    out: str | os.PathLike,
    poznan: str | os.PathLike | None = None,
    synthetic: list[str | os.PathLike] | tuple = (),
    synthetic_val: list[str | os.PathLike] | tuple = (),
    epochs: int = 12,
    seed: int = 0,
    model_gsd: float | None = None,
    crop: int | None = None,
    batch_size: int = 16,
    lr: float = 3e-3,
    width: tuple[int, int, int, int] = (16, 32, 48, 64),
    val_fraction: float = 0.2,
    split_seed: int = 0,
    split_cache: str | os.PathLike | None = None,
    max_steps: int | None = None,
    max_images: int | None = None,
    mask_threshold: float = 0.4,
    score_threshold: float | None = None,
    min_area_m2: float = 2.0,
    threads: int = 2,
    val_every: int = 3,
    tta: int | None = None,
    init: str | os.PathLike | None = None,
    save_state: bool = False,
    poznan_repeat: int = 1,
    separation_weight: float = 0.0,
    separation_sigma_m: float = 1.5,
    out_stride: int = 4,
    wear_p: float = 0.0,
    canopy_p: float = 0.0,
    hard_negatives_from: str | os.PathLike | Sequence[str | os.PathLike] | None = None,
    hard_negative_weight: float = 3.0,
    hard_negative_score: float = 0.3,
    hard_negatives_on: str = "poznan",
    log_file: str | os.PathLike | None = None,
    crossing_class: int = 2,
    tile_gsd: float = 0.10,
    keep_split: bool = False,
    model_version: str | None = None,
    progress: ProgressCallback | None = None,
) -> dict[str, Any]:
    """Train the detector and export ``out`` (ONNX with metadata).

    Parameters
    ----------
    out : path
        ONNX file to write.
    poznan : path, optional
        A folder of real tiles in the ``poznan2023`` layout (``images/<split>/``,
        ``labels/<split>/`` YOLO-seg; JPEG, PNG or TIFF): the Poznań set or one's own city's;
        split spatially into train/val (every split pooled) unless ``keep_split``.
    crossing_class : int
        Label id of the crossings in ``poznan``'s labels (2 in Poznań); the other classes are
        negatives. No polygon of it (another id, box labels) is an error naming the ids found.
    tile_gsd : float
        Metres per pixel of ``poznan``'s tiles (0.10 for Poznań); they are resampled to ``model_gsd``.
    keep_split : bool
        Validate on the folder's own ``images/val`` tiles and train on ``images/train`` (instead of
        pooling them and splitting spatially).
    model_version : str, optional
        ``version`` written into the metadata (default the code's, :data:`DETECTOR_VERSION`; give
        your own model a version of its own, as ``detect`` records it in ``run_info``).
    synthetic : list of path
        ``synth-patches`` folders used for training.
    synthetic_val : list of path
        ``synth-patches`` folders (other cities) only evaluated, never trained on.
    epochs : int
        Passes over the training images (one augmented crop per image and epoch).
    seed : int
        Seed of everything (data order, augmentation, initialisation).
    model_gsd : float, optional
        Model ground sampling distance (m/px). Default: an ``.onnx`` ``init``'s, else 0.2 (so are
        ``crop``, ``score_threshold`` and ``tta``: a fine-tune keeps the settings of the model it
        starts from unless told otherwise).
    crop : int, optional
        Training crop side (model pixels); default the ``init``'s, else 128.
    batch_size, lr : int, float
        Optimiser settings (AdamW, one-cycle schedule).
    width : tuple of int
        Channels of the net at strides 2, 4, 8, 16.
    val_fraction : float
        Share of Poznań tiles (whole spatial groups) kept for validation.
    split_seed : int
        Seed of the spatial split, independent of ``seed`` so that runs with other training seeds
        keep the same validation tiles.
    split_cache : path, optional
        JSON file caching the spatial split (its computation takes minutes).
    max_steps : int, optional
        Stop after this many optimiser steps (smoke tests).
    max_images : int, optional
        Use at most this many images per source (smoke tests).
    mask_threshold, score_threshold, min_area_m2 : float
        Post-processing written into the metadata (probability threshold of the mask, minimum
        mean probability of a component, minimum component area). The defaults were chosen by a
        grid search of F1 on every third Poznań *training* tile (not on the validation split);
        ``score_threshold`` defaults to an ONNX ``init``'s, else 0.7.
    threads : int
        torch threads.
    val_every : int
        Evaluate on the Poznań validation tiles every this many epochs (and after the last).
    tta : int, optional
        Test-time augmentation views (1, 2, 4 or 8 flips/transposes; default the ``init``'s, else 1)
        written into the metadata as the inference default (:class:`zebra_gis.detect.Detector`); training is unaffected.
    init : path, optional
        Warm start: a state dict (``.pt``, written with ``save_state``) or a detector ``.onnx``
        (such as the shipped model; :func:`~zebra_gis.training.nets.state_from_onnx`) of a net of
        the same ``width`` or a narrower one (then widened so that the start computes exactly the
        old function, see :meth:`~zebra_gis.training.nets.CrossingSegNet.load_widened`); training
        then fine-tunes it with the given schedule (use a lower ``lr``). Folded weights (an ONNX
        file stores its batch norms inside the convolutions) get batch-norm statistics from
        8 batches of augmented training crops first
        (:func:`~zebra_gis.training.nets.calibrate_batchnorm`; the eval-mode start is unchanged).
    save_state : bool
        Also write the trained weights as ``out`` with suffix ``.pt`` (for a later ``init``).
    poznan_repeat : int
        Each Poznań training tile counts this many times per epoch (weights real imagery against
        the synthetic patches).
    separation_weight, separation_sigma_m : float
        U-Net-style loss weight on the background between two nearby labelled objects (crossings,
        and cycle crossings): ``1 + separation_weight · exp(-(d1 + d2)² / 2σ²)`` with σ =
        ``separation_sigma_m`` (:func:`~zebra_gis.training.data.separation_map`), so that adjacent
        crossings come out as separate components. 0 (default) = plain BCE.
    out_stride : int
        Stride of the net's logits: 4 (default) or 2 (one more decoder stage on the stem's
        features, finer masks; about 25 % more compute). A stride-4 ``init`` of the same width
        starts a stride-2 net at exactly its upsampled logits
        (:meth:`~zebra_gis.training.nets.CrossingSegNet.load_stride4`).
    wear_p, canopy_p : float
        Probabilities of wearing the paint of the labelled crossings in a crop, and of casting a
        tree canopy's shadow on them (:func:`~zebra_gis.training.augment.degrade_crossings`);
        0 (default) = off, and the crops of a seed are then those of earlier versions.
    hard_negatives_from : path or sequence of paths, optional
        A detector (ONNX) run once on every training image before training (one view, at the model
        GSD); where it finds a crossing that is not labelled (score ≥ ``hard_negative_score``; see
        :func:`~zebra_gis.training.data.hard_negative_map`) the background loss is weighted
        ``1 + hard_negative_weight``: the detector's own false positives, e.g. the real textures a
        fine-tune on worn-paint renders starts to take for paint. Several detectors: the union of
        their false positives (e.g. two rounds of mining, so that the first round's errors are not
        learnt back). None or empty (default) = off.
    hard_negative_weight, hard_negative_score : float
        See ``hard_negatives_from``.
    hard_negatives_on : {"poznan", "synthetic", "all"}
        The training images mined (default the real tiles: their paint-like textures are what
        renders do not teach; on renders, the worn crossings drawn too faint to be labelled would
        be weighted as background, against what the worn renders are for).
    log_file : path, optional
        JSON-lines training log.
    progress : ProgressCallback, optional

    Returns
    -------
    dict
        Summary with data counts, timings, validation metrics and the output path.

    Raises
    ------
    OptionError
        An option out of range, checked before any data is loaded: ``width`` not four positive
        integers, ``lr`` not > 0, ``epochs``, ``batch_size``, ``threads``, ``val_every``,
        ``max_steps`` or ``max_images`` not whole numbers >= 1, ``model_gsd`` outside
        [0.01, 5] m/px, ``crop`` not a multiple of 4 >= 32, thresholds outside (0, 1), ``tta``
        not 1, 2, 4 or 8, and the others named below.
    InputFileNotFoundError
        A data folder or ``init`` does not exist.
    ModelError
        ``init`` is not a detector state file (``.pt`` of ``save_state``) or detector ``.onnx``,
        or does not fit the net.
    """
    import onnx  # noqa: F401  (the export needs it: a partial [train] install fails now, not after training)
    import torch

    from zebra_gis.export.atomic import check_output_path
    from zebra_gis.training.export import export_onnx
    from zebra_gis.training.nets import (
        CrossingSegNet,
        SegExportWrapper,
        calibrate_warm_start,
        count_params,
        has_folded_batchnorm,
    )

    # check the output and the options before minutes of data loading (bad values died inside torch:
    # a zero width in a convolution, a negative lr in the optimiser, a zero batch size in a division)
    check_output_path(out, overwrite=True, option="--out", create_parent=True, suffixes=(".onnx",))
    model_gsd, crop, score_threshold, tta = _settings_from_init(init, model_gsd=model_gsd, crop=crop,
                                                                score_threshold=score_threshold, tta=tta)
    crossing_class = check_number("crossing_class", crossing_class, option="--crossing-class", low=0, integer=True,
                                  example="2")
    tile_gsd = check_number("tile_gsd", tile_gsd, option="--tile-gsd", low=0.01, high=5, example="0.10")
    width = check_width(width)
    lr = check_number("lr", lr, option="--lr", low=0, low_open=True, example="3e-3 (1e-4 for a fine-tune)")
    epochs = check_number("epochs", epochs, option="--epochs", low=1, integer=True, example="12")
    batch_size = check_number("batch_size", batch_size, option="--batch-size", low=1, integer=True, example="16")
    model_gsd = check_number("model_gsd", model_gsd, option="--gsd", low=0.01, high=5, example="0.2")
    from zebra_gis.models.runtime import MAX_INPUT_SIZE

    # (a larger crop is written as the model's input_size, which loading refuses)
    crop = check_number("crop", crop, option="--crop", low=1, high=MAX_INPUT_SIZE, integer=True, example="128")
    max_steps = check_number("max_steps", max_steps, option="--max-steps", low=1, integer=True, none_ok=True,
                             example="10")
    max_images = check_number("max_images", max_images, low=1, integer=True, none_ok=True, example="20")
    threads = check_number("threads", threads, option="--threads", low=1, integer=True, example="2")
    val_every = check_number("val_every", val_every, option="--val-every", low=1, integer=True, example="3")
    val_fraction = check_number("val_fraction", val_fraction, low=0, high=1, high_open=True, example="0.2")
    check_number("mask_threshold", mask_threshold, low=0, high=1, low_open=True, high_open=True, example="0.4")
    check_number("score_threshold", score_threshold, option="--threshold", low=0, high=1, low_open=True,
                 high_open=True, example="0.7")
    check_number("min_area_m2", min_area_m2, low=0, example="2.0")
    if tta not in (1, 2, 4, 8) or isinstance(tta, bool):
        raise OptionError(f"tta={tta!r} is not supported; use one of 1, 2, 4, 8 (--tta)")
    if int(crop) % 4 or int(crop) < 32:
        lo = max(32, int(crop) - int(crop) % 4)
        raise OptionError(f"crop={crop} must be a multiple of 4 px, at least 32 (the net predicts at stride 4); "
                          f"use e.g. --crop {lo} or --crop {lo + 4}")
    if not _is_int(poznan_repeat) or int(poznan_repeat) < 1:
        raise OptionError(f"poznan_repeat must be >= 1, got {poznan_repeat}")
    if int(out_stride) not in (2, 4):
        raise OptionError(f"out_stride must be 2 or 4, got {out_stride}")
    if poznan is None and not synthetic:
        raise OptionError("no training data: pass --poznan and/or --synthetic folders")
    if not (0 <= float(separation_weight) <= 100) or not (0 < float(separation_sigma_m) <= 20):
        raise OptionError(f"separation_weight must be in [0, 100] and separation_sigma_m in (0, 20] m, got "
                          f"{separation_weight} and {separation_sigma_m}")
    if not (0 <= float(wear_p) <= 1) or not (0 <= float(canopy_p) <= 1):
        raise OptionError(f"wear_p and canopy_p are probabilities in [0, 1], got {wear_p} and {canopy_p}")
    if not (0 < float(hard_negative_weight) <= 100) or not (0 < float(hard_negative_score) < 1):
        raise OptionError(f"hard_negative_weight must be in (0, 100] and hard_negative_score in (0, 1), got "
                          f"{hard_negative_weight} and {hard_negative_score}")
    if hard_negatives_on not in ("poznan", "synthetic", "all"):
        raise OptionError(f"hard_negatives_on must be 'poznan', 'synthetic' or 'all', got {hard_negatives_on!r}")
    if hard_negatives_from is None:
        hard_paths: list[Path] = []
    elif isinstance(hard_negatives_from, (str, os.PathLike)):
        hard_paths = [Path(hard_negatives_from)]
    else:
        hard_paths = [Path(h) for h in hard_negatives_from]
    hard_dets = []
    for hp in hard_paths:
        if not hp.is_file():
            raise InputFileNotFoundError(f"--hard-negatives-from {str(hp)!r} does not exist; give a "
                                         "detector ONNX (e.g. zebra_gis/models/detector.onnx)")
        from zebra_gis.detect import Detector

        try:  # a classifier or a corrupt file fails now, not after the data are loaded
            hard_dets.append(Detector(hp, threads=threads, tta=1))
        except ModelError as exc:
            raise ModelError(f"--hard-negatives-from: {exc}") from None
    if init is not None:  # a text file or a classifier as --init fails now, not after the data are loaded
        _read_state(Path(init), label=f"--init {init}", fix=_INIT_FIX)
    t_start = time.perf_counter()
    seed_everything(seed, threads)
    pp = {"mask_threshold": mask_threshold, "score_threshold": score_threshold, "min_area_m2": min_area_m2}
    emit = jsonl_emitter(log_file, log)

    train: list[Sample] = []
    val: list[Sample] = []
    data_summary: dict[str, Any] = {}
    if poznan is not None:
        split = tile_split(poznan, keep_split=keep_split, val_fraction=val_fraction, seed=split_seed,
                           cache=Path(split_cache) if split_cache else None, max_images=max_images,
                           crossing_class=int(crossing_class))
        require_training_tiles(split, poznan, others=bool(synthetic))
        kw = {"model_gsd": model_gsd, "pos_class": int(crossing_class), "tile_gsd": tile_gsd}
        tr = load_poznan(poznan, images=[Path(p) for p in split["train"]], **kw)
        va = load_poznan(poznan, images=[Path(p) for p in split["val"]], **kw)
        train += tr * int(poznan_repeat)
        val += va
        data_summary["poznan"] = {"folder": Path(poznan).name, "crossing_class": int(crossing_class),
                                  "tile_gsd_m": tile_gsd, "train_tiles": len(tr), "val_tiles": len(va),
                                  "repeat": int(poznan_repeat),
                                  "train_crossings": sum(len(s.pos) for s in tr),
                                  "val_crossings": sum(len(s.pos) for s in va),
                                  "split": split["summary"]}
    for d in synthetic:
        ss = load_synthetic(d, model_gsd=model_gsd, limit=max_images)
        train += ss
        data_summary[summary_key(data_summary, d, prefix="synthetic:")] = {"train_patches": len(ss),
                                                                   "crossings": sum(len(s.pos) for s in ss)}
    sval = _heldout_sets(synthetic_val, model_gsd=model_gsd, limit=max_images)
    if not train:
        raise EmptyAreaError("no training images in the given --poznan/--synthetic folders; check the paths")
    if not hard_dets:  # negatives only is deliberate with mined hard negatives, else labels gone missing
        require_crossings(train, "--poznan/--synthetic")
    if separation_weight > 0:
        t_sep = time.perf_counter()
        unique = list({id(smp): smp for smp in train}.values())  # Poznań tiles repeat by reference
        for smp in unique:
            smp.sep = separation_map(smp.pos, smp.neg, smp.image.shape[:2], gsd=model_gsd,
                                     sigma_m=separation_sigma_m)
        data_summary["separation"] = {"weight": float(separation_weight), "sigma_m": float(separation_sigma_m),
                                      "images_with_map": sum(smp.sep is not None for smp in unique),
                                      "seconds": round(time.perf_counter() - t_sep, 1)}
    if hard_dets:
        data_summary["hard_negatives"] = _mine_hard_negatives(
            train, hard_dets, gsd=model_gsd, score=float(hard_negative_score),
            weight=float(hard_negative_weight), on=hard_negatives_on, pp=pp, progress=progress)
    emit({"event": "data", **data_summary, "load_s": round(time.perf_counter() - t_start, 1)})

    net = CrossingSegNet(width=width, out_stride=int(out_stride))
    n_params = count_params(net)
    mean = torch.tensor(MEAN).view(1, 3, 1, 1)
    std = torch.tensor(STD).view(1, 3, 1, 1)
    cfg = AugmentConfig(wear_p=float(wear_p), canopy_p=float(canopy_p))
    init_info = None
    if init is not None:
        init_info = _load_init(net, init, widen=True)
        if Path(init).suffix.lower() == ".onnx" or has_folded_batchnorm(net):
            # folded weights (an ONNX file, or a .pt of an average of them): batch norms are identities
            # (a widened net's extra channels are not, hence the suffix test); give them the statistics of
            # augmented training crops, keeping the eval-mode function
            def batch(rng, idx):
                xs = make_batch(rng, [train[i] for i in idx], crop, cfg, stride=net.out_stride)[0]
                return (torch.from_numpy(xs) - mean) / std

            init_info["batchnorm_calibration"] = calibrate_warm_start(net, batch, n_samples=len(train),
                                                                      batch_size=batch_size, seed=seed)
        emit({"event": "init", **init_info})
    steps_per_epoch = math.ceil(len(train) / batch_size)
    total = steps_per_epoch * epochs if max_steps is None else min(max_steps, steps_per_epoch * epochs)
    opt = torch.optim.AdamW(net.parameters(), lr=lr, weight_decay=1e-4)
    sched = torch.optim.lr_scheduler.OneCycleLR(opt, max_lr=lr, total_steps=max(total, 1), pct_start=0.15,
                                                div_factor=10.0, final_div_factor=100.0)
    step = 0
    hard_w = float(hard_negative_weight) if hard_dets else 0.0
    t_train = time.perf_counter()
    history = []
    for ep in range(epochs):
        net.train()
        rng = np.random.default_rng([seed, ep])
        order = rng.permutation(len(train))
        losses = []
        for b in range(steps_per_epoch):
            if step >= total:
                break
            idx = order[b * batch_size:(b + 1) * batch_size]
            xs, ys, ws = make_batch(rng, [train[i] for i in idx], crop, cfg, stride=net.out_stride,
                                    sep_weight=separation_weight, hard_weight=hard_w)
            x = (torch.from_numpy(xs) - mean) / std
            y = torch.from_numpy(ys)
            logit = net(x)
            if separation_weight > 0 or hard_w > 0:
                bce = torch.nn.functional.binary_cross_entropy_with_logits(logit, y, weight=torch.from_numpy(ws))
            else:
                bce = torch.nn.functional.binary_cross_entropy_with_logits(logit, y)
            p = torch.sigmoid(logit)
            inter = (p * y).sum(dim=(1, 2, 3))
            den = p.sum(dim=(1, 2, 3)) + y.sum(dim=(1, 2, 3))
            dice = 1 - (2 * inter + 1) / (den + 1)
            loss = bce + 0.5 * dice.mean()
            opt.zero_grad(set_to_none=True)
            loss.backward()
            opt.step()
            sched.step()
            step += 1
            losses.append(loss.item())
            report(progress, step, total, "training detector")
        rec = {"event": "epoch", "epoch": ep + 1, "step": step, "loss": round(float(np.mean(losses)), 4) if losses else None,
               "lr": round(float(sched.get_last_lr()[0]), 6), "elapsed_s": round(time.perf_counter() - t_train, 1)}
        if val and (ep == epochs - 1 or (ep + 1) % max(1, val_every) == 0) and max_steps is None:
            net.eval()
            try:
                rec["val_poznan"] = evaluate_samples(lambda im: _predict_prob(net, im), val, gsd=model_gsd, **pp)
            except Exception as exc:  # never lose a training run to a metrics bug
                log.warning("validation failed: %r", exc)
        history.append(rec)
        emit(rec)
        if step >= total:
            break
    train_s = time.perf_counter() - t_train
    net.eval()
    val_metrics = _val_metrics(net, val, sval, gsd=model_gsd, pp=pp)
    if not model_version:
        log.warning("%s carries the code's version %s, that of the shipped detector: pass --model-version to tell "
                    "your model apart (detect records it in run_info)", Path(out).name, DETECTOR_VERSION)
    metadata = {
        "model": "zebra_gis crossing detector",
        "version": str(model_version) if model_version else DETECTOR_VERSION,
        "architecture": f"CrossingSegNet(width={list(width)}, out_stride={net.out_stride}) plain-conv U-Net, "
                        f"logits at stride {net.out_stride}, x{net.out_stride} bilinear + sigmoid in graph; "
                        f"{n_params} params",
        "out_stride": net.out_stride,
        "task": "segmentation of painted pedestrian-crossing areas; output = probability map (N,1,H,W)",
        "input_size": [crop, crop],
        "input": "float32 NCHW RGB 0-255 (normalisation inside the graph), H and W multiples of 16",
        "gsd_m": model_gsd,
        "normalisation": {"mean": MEAN, "std": STD, "applied": "inside the graph"},
        "classes": {"0": "background", "1": "pedestrian_crossing"},
        "mask_threshold": mask_threshold,
        "score_threshold": score_threshold,
        "min_area_m2": min_area_m2,
        "stride": NET_STRIDE,
        "tile_size": TILE_SIZE,
        "single_tile_max": single_tile_max_for(model_gsd),
        "tta": int(tta),
        "training_data": data_summary,
        "training": {"epochs": epochs, "steps": step, "batch_size": batch_size, "crop": crop, "lr": lr,
                     "augmentation": "rotation 0-360, flip, scale +-20%, colour jitter, darkening, shadows, "
                                     "blur, noise, JPEG 35-95"
                                     + (f"; crossings worn p={cfg.wear_p:g}, under canopy shadow "
                                        f"p={cfg.canopy_p:g}" if cfg.wear_p or cfg.canopy_p else ""),
                     "train_seconds": round(train_s, 1),
                     "threads": threads, "init": init_info},
        "trained_at": _dt.datetime.now(_dt.UTC).isoformat(timespec="seconds"),
        "seed": seed,
        "val_metrics": val_metrics,
        "license_note": training_license_note(poznan, synthetic),
    }
    wrapper = SegExportWrapper(net, MEAN, STD)
    export_onnx(wrapper, torch.zeros(1, 3, 256, 256), out, metadata)
    summary = {"out": str(out), "params": n_params, "steps": step, "train_s": round(train_s, 1),
               "total_s": round(time.perf_counter() - t_start, 1), "val_metrics": val_metrics,
               "data": data_summary, "size_mb": round(Path(out).stat().st_size / 1e6, 3)}
    emit({"event": "done", **summary})
    if save_state or os.environ.get("ZEBRA_SAVE_PT"):
        _save_state(net, Path(out).with_suffix(".pt"))
    return summary


def training_license_note(real: Any, synthetic: Sequence[Any]) -> str:
    """What the model was trained on, for its metadata (the Poznań tiles' reuse terms are not stated)."""
    parts = []
    if real is not None:
        name = Path(real).name
        parts.append("Poznan 2023 orthophoto tiles (reuse terms not stated; research use)" if "poznan" in name.lower()
                     else f"the real tiles of {name!r} (their terms are the data owner's)")
    if synthetic:
        parts.append("zebra_gis synthetic renders of OpenStreetMap data (ODbL)")
    return "trained on " + " and ".join(parts)


#: Defaults of the settings an ONNX ``init`` gives a fine-tune (model GSD, crop, score threshold, TTA).
_SETTING_DEFAULTS = {"model_gsd": 0.2, "crop": 128, "score_threshold": 0.7, "tta": 1}


def _settings_from_init(init: Any, **given: Any) -> tuple[Any, Any, Any, Any]:
    """``model_gsd, crop, score_threshold, tta``: each as given, else the ONNX ``init``'s metadata,
    else :data:`_SETTING_DEFAULTS` (a fine-tune at another GSD than its start's lost its recall:
    0.867 to 0.200 on an audit's tiles after 3 steps at the defaults)."""
    meta: dict[str, Any] = {}
    source = Path(init) if init is not None else None
    if source is not None and source.suffix.lower() == ".pt" and source.with_suffix(".onnx").is_file():
        # a --save-state .pt sits beside the ONNX of its run (OUT and OUT.pt): its settings are there
        source = source.with_suffix(".onnx")
    if source is not None and source.suffix.lower() == ".onnx" and source.is_file():
        from zebra_gis.detect import Detector

        try:
            md = Detector(source, tta=1).metadata
        except ModelError:  # not a detector: _read_state names the problem
            md = {}
        read = {"model_gsd": lambda: float(md["gsd_m"]), "crop": lambda: int(md["training"]["crop"]),
                "score_threshold": lambda: float(md["score_threshold"]), "tta": lambda: int(md["tta"])}
        for key, get in read.items():  # each on its own: one missing key does not drop the others
            try:
                meta[key] = get()
            except (KeyError, TypeError, ValueError):
                pass
    out = []
    defaulted = []
    for key in ("model_gsd", "crop", "score_threshold", "tta"):
        value = given[key]
        if value is None:
            value = meta.get(key, _SETTING_DEFAULTS[key])
            if key in meta:
                assert source is not None  # (meta is read from it)
                log.info("%s %s from --init %s", key, value, source.name)
            elif init is not None:
                defaulted.append(f"{key} {value}")
        out.append(value)
    if defaulted:  # a start whose settings are unknown here: the from-scratch defaults may not be its own
        log.warning("--init %s: no ONNX beside it to read its settings from, so %s (the from-scratch defaults); "
                    "give --gsd/--crop/--threshold/--tta as the start was trained (a fine-tune at another GSD lost "
                    "its recall)", Path(init).name, ", ".join(defaulted))
    return tuple(out)


def _mine_hard_negatives(train: list[Sample], dets: list[Any], *, gsd: float, score: float, weight: float,
                         on: str, pp: dict[str, float], progress: ProgressCallback | None) -> dict[str, Any]:
    """Set ``hard`` (:func:`~zebra_gis.training.data.hard_negative_map`) on the training samples of
    the domains ``on`` from the probability maps of ``dets`` (one-view
    :class:`~zebra_gis.detect.Detector` objects; the images as they are: at the model GSD); with
    several detectors, the union of their maps."""
    from zebra_gis.training.data import hard_negative_map

    def domain(smp: Sample) -> str:
        return smp.domain.split(":")[0] or "other"

    t0 = time.perf_counter()
    names = [Path(det.model.path).name for det in dets]
    digests = [file_sha256_16(det.model.path) for det in dets]
    for det, name in zip(dets, names, strict=True):
        if abs(float(det.gsd) - gsd) > 1e-6:
            log.warning("--hard-negatives-from %s runs at %g m/px; training at %g m/px: its maps are made on the "
                        "training images as they are", name, det.gsd, gsd)
    unique = list({id(smp): smp for smp in train}.values())  # Poznań tiles repeat by reference
    if on != "all":
        unique = [smp for smp in unique if domain(smp) == on]
    by_domain: dict[str, list[int]] = {}
    per_det = [0] * len(dets)
    for k, smp in enumerate(unique):
        union = None
        n_img = 0
        for d, det in enumerate(dets):
            hard, n = hard_negative_map(det.probability(smp.image), smp.pos, gsd=gsd,
                                        mask_threshold=pp["mask_threshold"], score_threshold=score,
                                        min_area_m2=pp["min_area_m2"])
            per_det[d] += n
            n_img += n
            if hard is not None:
                union = hard if union is None else np.maximum(union, hard)
        smp.hard = union
        c = by_domain.setdefault(domain(smp), [0, 0, 0])
        c[0] += 1
        c[1] += smp.hard is not None
        c[2] += n_img
        report(progress, k + 1, len(unique), "mining the detector's false positives")
    out: dict[str, Any] = {
        "from": names[0] if len(dets) == 1 else names,
        "version": dets[0].version if len(dets) == 1 else [det.version for det in dets],
        "sha256_16": digests[0] if len(dets) == 1 else digests,  # which file, whatever its name and version
        "weight": weight, "score": score, "on": on,
        "by_domain": {d: {"images": c[0], "images_with_fp": c[1], "fp_regions": c[2]} for d, c in by_domain.items()},
        "seconds": round(time.perf_counter() - t0, 1)}
    if len(dets) > 1:
        out["fp_regions_by_detector"] = per_det  # in the order of "from"
    return out


def _heldout_sets(folders: Sequence[str | os.PathLike], *, model_gsd: float,
                  limit: int | None = None) -> dict[str, list[Sample]]:
    """The held-out synthetic folders' samples by folder name (``name#2``... for a second folder
    of one name: two ``patches`` folders shared one record)."""
    sets: dict[str, list[Sample]] = {}
    for d in folders:
        sets[summary_key(sets, d)] = load_synthetic(d, model_gsd=model_gsd, limit=limit)
    return sets


def _val_metrics(net, val: list[Sample], sval: dict[str, list[Sample]], *, gsd: float,
                 pp: dict[str, float]) -> dict[str, Any]:
    """Validation metrics of ``net`` on the Poznań validation tiles and held-out synthetic folders."""
    out: dict[str, Any] = {}
    if val:
        out["poznan_spatial_val"] = evaluate_samples(lambda im: _predict_prob(net, im), val, gsd=gsd, **pp)
    for name, ss in sval.items():
        out[f"synthetic_heldout:{name}"] = evaluate_samples(lambda im: _predict_prob(net, im), ss, gsd=gsd, **pp)
    return out


def _save_state(net, path: Path) -> None:
    """Write the weights for a later ``init`` atomically (a temporary file moved into place)."""
    import torch

    from zebra_gis.export.atomic import write_atomically

    def write(tmp: Path) -> None:
        # through a file object: torch names the records of the zip archive after a path it is given
        # (the temporary file's random name), so two runs of identical weights wrote different bytes
        # and a --init .pt's recorded sha256 could not be matched by a rerun
        with open(tmp, "wb") as fh:
            torch.save(net.state_dict(), fh)

    # torch reports write errors as RuntimeError
    write_atomically(path, write, errors=(OSError, RuntimeError))




def _read_state(path: Path, *, label: str, fix: str) -> dict[str, Any]:
    """The :class:`~zebra_gis.training.nets.CrossingSegNet` state dict in a ``.pt`` or detector
    ``.onnx`` file.

    Parameters
    ----------
    path : Path
        The file.
    label : str
        How messages name it (``"--init a.pt"``, or the file alone for ``average-detectors``).
    fix : str
        What to give instead, the end of each message.

    Raises
    ------
    InputFileNotFoundError
        If the file does not exist.
    ModelError
        If it is neither a state dict of a CrossingSegNet (``train-detector --save-state``) nor a
        detector ``.onnx``: a text file, a classifier, a pickle of something else. PyTorch's own
        message (about ``weights_only``, suggesting to load untrusted pickles) is not repeated.
    """
    import torch

    from zebra_gis.training.nets import state_from_onnx

    if not path.is_file():
        raise InputFileNotFoundError(f"{label}: no such file ({fix})")
    if path.suffix.lower() == ".onnx":
        # its ModelError names the problem itself (not ONNX, a classifier, another architecture)
        return state_from_onnx(path)[0]
    what = f"{label} is not a detector state file (.pt from --save-state) or detector .onnx"
    try:
        state = torch.load(str(path), map_location="cpu", weights_only=True)
    except OSError as exc:
        raise ModelError(f"cannot read {label}: {exc.strerror or exception_summary(exc)}; {fix}") from None
    except Exception:  # noqa: BLE001 - any unpickling failure (UnpicklingError, KeyError, EOFError...)
        raise ModelError(f"{what}; {fix}") from None
    if not isinstance(state, dict) or not state or not all(isinstance(v, torch.Tensor) for v in state.values()):
        raise ModelError(f"{what} (it holds a {type(state).__name__}, not a state dict of tensors); {fix}")
    return state


_INIT_FIX = "give the .pt written by a training run with --save-state, or a detector .onnx"
_AVERAGE_FIX = "give .pt files of train-detector --save-state or detector .onnx files to average"


def _load_init(net, init: str | os.PathLike, *, widen: bool = False, option: str | None = "--init") -> dict[str, Any]:
    """Load warm-start weights into ``net``; a clear error when the file or the widths do not fit.

    ``init`` is a ``.pt`` state dict (``save_state``) or a detector ``.onnx`` (read back with
    :func:`~zebra_gis.training.nets.state_from_onnx`: folded weights, identity batch norms).
    With ``widen`` a narrower net's weights are widened into ``net``
    (:meth:`~zebra_gis.training.nets.CrossingSegNet.load_widened`); without it the widths must match.
    A stride-4 state of the same width also loads into a stride-2 net
    (:meth:`~zebra_gis.training.nets.CrossingSegNet.load_stride4`). ``option`` is the CLI option
    messages name the file by (``--init``); None names the file alone (``average-detectors``'
    arguments).
    """

    from zebra_gis.training.nets import stride_of_state, width_of_state

    path = Path(init)
    label = f"{option} {path}" if option else str(path)
    fix = _INIT_FIX if option == "--init" else _AVERAGE_FIX
    state = _read_state(path, label=label, fix=fix)
    widened = None
    try:
        old_w = width_of_state(state)
        old_stride = stride_of_state(state)
        # a stride-4 state of the same width starts a stride-2 net; any other stride change is refused
        # below (outside this try: a ModelError is a RuntimeError)
        stride4_start = old_stride == 4 and net.out_stride == 2 and old_w == tuple(net.width)
        if old_stride != net.out_stride:
            if stride4_start:
                net.load_stride4(state)
        elif widen and old_w != tuple(net.width):
            widened = list(net.load_widened(state))
        else:
            net.load_state_dict(state)
    except (RuntimeError, KeyError, ValueError, OSError, pickle.UnpicklingError) as exc:
        if widen:
            fits = (f"a CrossingSegNet .pt of --save-state, at most as wide as --width "
                    f"{','.join(map(str, net.width))}")
        else:
            fits = (f"a CrossingSegNet .pt of --save-state or detector .onnx of --width "
                    f"{','.join(map(str, net.width))}; average runs of one width from one start")
        raise ModelError(f"{label} does not fit this net ({fits}): "
                         f"{exception_summary(exc, limit=300, lines=2)}") from None
    if old_stride != net.out_stride and not stride4_start:
        raise ModelError(f"{label} is a stride-{old_stride} net of width {list(old_w)}; this net is stride "
                         f"{net.out_stride}, width {list(net.width)} (only a stride-4 net of the same width can "
                         "start a stride-2 one)")
    info: dict[str, Any] = {"init": path.name, "sha256_16": file_sha256_16(path)}
    if path.suffix.lower() == ".onnx":  # which release (the classifier's init records it too)
        import onnx

        info["version"] = {p.key: p.value for p in onnx.load(str(path)).metadata_props}.get("version")
    if widened is not None:
        info["widened_from"] = widened
    if old_stride != net.out_stride:
        info["from_stride"] = old_stride
    return info


def average_detectors(states: list[str | os.PathLike], *, out: str | os.PathLike,
                      like: str | os.PathLike, width: tuple[int, int, int, int] = (16, 32, 48, 64),
                      poznan: str | os.PathLike | None = None,
                      synthetic_val: list[str | os.PathLike] | tuple = (),
                      split_cache: str | os.PathLike | None = None, split_seed: int = 0,
                      val_fraction: float = 0.2, save_state: bool = False,
                      score_threshold: float | None = None) -> dict[str, Any]:
    """Average the weights of detectors fine-tuned from one start ("model soup") and export ONNX.

    Parameters
    ----------
    states : list of path
        ``.pt`` state dicts (``train_detector(save_state=True)``) or detector ``.onnx`` files of
        nets of the same ``width`` that were fine-tuned from the same ``init`` (one of them may be
        that init): only then is their mean a good model. When any is an ONNX file, all are
        averaged in folded form (:func:`~zebra_gis.training.nets.fold_batchnorm`, the form an ONNX
        file stores).
    out : path
        ONNX file to write.
    like : path
        ONNX detector whose metadata (post-processing, GSD, training data...) the result takes;
        ``training.averaged_from`` lists the state files and their hashes.
    width : tuple of int
        Net channels (as in :func:`train_detector`).
    poznan, synthetic_val, split_cache, split_seed, val_fraction
        As in :func:`train_detector`: the averaged net is validated on the same Poznań split and
        held-out synthetic folders, and ``val_metrics`` in its metadata are *its own* (those of
        ``like`` are dropped). The tiles are read as ``like``'s training recorded them: its
        ``crossing_class``, ``tile_gsd_m`` and, for a ``keep_split`` run, the folders' split.
    save_state : bool
        Also write the averaged weights as ``out`` with suffix ``.pt``.
    score_threshold : float, optional
        Operating score threshold written into the metadata (default: that of ``like``); choose it
        on training tiles, not on the validation split.

    Returns
    -------
    dict
        ``out``, ``averaged_from``, ``val_metrics``, ``size_mb``. The metadata ``version`` is
        ``like``'s (:data:`DETECTOR_VERSION` for the runs of this code, a ``model_version`` given them).

    Raises
    ------
    OptionError
        Fewer than two ``states``, a ``width`` that is not four positive integers, a
        ``score_threshold`` outside (0, 1) or a ``val_fraction`` outside [0, 1).
    InputFileNotFoundError
        A state file or ``like`` does not exist.
    ModelError
        A state file is neither a CrossingSegNet ``.pt`` nor a detector ``.onnx`` (a text file, a
        classifier), or does not fit ``width`` or the stride of the first; ``like`` is not a
        detector (a crossing classifier, say) or names another width or stride. All checked
        before anything is written.
    """
    import onnx  # noqa: F401  (the export needs it: a partial [train] install fails now, not after training)
    import torch

    from zebra_gis.training.export import export_onnx
    from zebra_gis.training.nets import (
        CrossingSegNet,
        SegExportWrapper,
        fold_batchnorm,
        has_folded_batchnorm,
        stride_of_state,
    )

    states = list(states)
    if len(states) < 2:
        raise OptionError(f"average_detectors needs at least two detectors to average, got {len(states)}; "
                          f"{_AVERAGE_FIX}")
    from zebra_gis.export.atomic import check_output_path

    check_output_path(out, overwrite=True, option="--out", create_parent=True, suffixes=(".onnx",))  # before hours of work
    width = check_width(width)
    val_fraction = check_number("val_fraction", val_fraction, low=0, high=1, high_open=True, example="0.2")
    if score_threshold is not None:
        check_number("score_threshold", score_threshold, option="--threshold", low=0, high=1, low_open=True,
                     high_open=True, example="0.7")
    # before any averaging: --like must be a detector (its metadata becomes the average's)
    md = _like_metadata(like)
    first = Path(states[0])
    stride = stride_of_state(_read_state(first, label=str(first), fix=_AVERAGE_FIX))
    net = CrossingSegNet(width=width, out_stride=stride)
    infos, loaded = [], []
    folded = False
    for p in states:
        info = _load_init(net, p, option=None)  # checks existence and fit (same width: no widening), one by one
        if "from_stride" in info:
            raise ModelError(f"{Path(p).name} is a stride-{info['from_stride']} net, {first.name} a stride-"
                             f"{stride} one; average runs of one stride (and one width) from one start")
        folded = folded or has_folded_batchnorm(net)  # an ONNX file always loads folded (no widening here)
        infos.append(info)
        loaded.append({k: v.detach().clone() for k, v in net.state_dict().items()})
    _check_like_architecture(like, md, width=width, stride=stride)
    if folded:
        # weights read back from an ONNX file (or a .pt of such an average) are folded, batch norms inside
        # the convolutions: average every run in that form, so that like is averaged with like
        for i, state in enumerate(loaded):
            net.load_state_dict(state)
            fold_batchnorm(net)
            loaded[i] = {k: v.detach().clone() for k, v in net.state_dict().items()}
    mean = {k: (torch.stack([s[k].double() for s in loaded]).mean(0).to(loaded[0][k].dtype)
                if loaded[0][k].is_floating_point() else loaded[0][k]) for k in loaded[0]}
    net.load_state_dict(mean)
    net.eval()
    # keys that describe --like's own release, not this average: its pipeline threshold was chosen
    # for its weights (a model without the key uses score_threshold everywhere)
    for key in ("score_threshold_verified", "changes"):
        md.pop(key, None)
    training = dict(md.get("training") or {})
    training["averaged_from"] = infos
    md["training"] = training
    md["trained_at"] = _dt.datetime.now(_dt.UTC).isoformat(timespec="seconds")
    md["version"] = str(md.get("version") or DETECTOR_VERSION)  # the runs' (a --model-version of one's own)
    if score_threshold is not None:
        md["score_threshold"] = float(score_threshold)
    pp: dict[str, float] = {k: float(md[k]) for k in ("mask_threshold", "score_threshold", "min_area_m2") if k in md}
    model_gsd = float(md.get("gsd_m", 0.2))
    va: list[Sample] = []
    if poznan is not None:
        # the tiles as the averaged runs read them: their class id, tile GSD and split (--like's record)
        real = (md.get("training_data") or {}).get("poznan") or {}
        cls_id, tile_gsd = int(real.get("crossing_class", 2)), float(real.get("tile_gsd_m", 0.10))
        split = tile_split(poznan, keep_split=(real.get("split") or {}).get("method") == "folders",
                           val_fraction=val_fraction, seed=split_seed,
                           cache=Path(split_cache) if split_cache else None, max_images=None, crossing_class=cls_id)
        va = load_poznan(poznan, model_gsd=model_gsd, images=[Path(p) for p in split["val"]], pos_class=cls_id,
                         tile_gsd=tile_gsd)
    sval = _heldout_sets(synthetic_val, model_gsd=model_gsd)
    val_metrics = _val_metrics(net, va, sval, gsd=model_gsd, pp=pp)
    md["val_metrics"] = val_metrics or {"note": "not validated (no poznan / synthetic_val given)"}
    export_onnx(SegExportWrapper(net, MEAN, STD), torch.zeros(1, 3, 256, 256), out, md)
    if save_state:
        _save_state(net, Path(out).with_suffix(".pt"))
    return {"out": str(out), "averaged_from": infos, "val_metrics": val_metrics,
            "size_mb": round(Path(out).stat().st_size / 1e6, 3)}


_LIKE_FIX = "give the detector .onnx of one of the averaged runs as --like"


def _like_metadata(like: str | os.PathLike) -> dict[str, Any]:
    """The metadata of ``average_detectors``' ``like``: a detector, else a one-line error."""
    from zebra_gis.models.runtime import OnnxModel

    try:
        return dict(OnnxModel(like, threads=1, kind="detector", kind_fix=_LIKE_FIX).metadata)
    except InputFileNotFoundError:
        raise InputFileNotFoundError(f"--like {like}: no such file; {_LIKE_FIX}") from None
    except ModelError as exc:
        raise ModelError(f"--like: {exc}") from None


def _check_like_architecture(like: str | os.PathLike, md: dict[str, Any], *, width: tuple[int, ...],
                             stride: int) -> None:
    """Refuse a ``like`` whose metadata names another CrossingSegNet width or stride than the
    averaged runs (its ``architecture`` would describe another net)."""
    from zebra_gis.training.nets import width_stride_of_architecture

    found = width_stride_of_architecture(md.get("architecture"))
    if not found:
        return
    like_w, like_s = list(found[0]), found[1]
    if like_w != list(width) or like_s != stride:
        raise ModelError(f"--like {Path(like).name} is a detector of width {like_w}, stride {like_s}; the averaged "
                         f"runs are width {list(width)}, stride {stride} (--width); {_LIKE_FIX}")
