"""Data augmentation for detector and classifier training (numpy / OpenCV, seeded).

Geometric: random rotation (0–360°), horizontal flip, scale ±20 %, random crop position (biased
towards crossings). Photometric: colour jitter (brightness, contrast, saturation, hue), random
darkening (global, and shadow-like dark polygons as in the paper), blur, sensor noise, JPEG
re-compression. All randomness comes from the ``numpy.random.Generator`` passed in.
"""

from __future__ import annotations

import math

import cv2
import numpy as np

__all__ = ["geometric_matrix", "warp_sample", "photometric", "degrade_crossings", "AugmentConfig"]


class AugmentConfig:
    """Augmentation strengths (defaults used by the shipped models)."""

    def __init__(self, *, rotate: bool = True, flip: bool = True, scale: float = 0.2,
                 jitter: float = 1.0, darken_p: float = 0.35, shadow_p: float = 0.35,
                 blur_p: float = 0.2, noise_p: float = 0.3, jpeg_p: float = 0.5,
                 wear_p: float = 0.0, canopy_p: float = 0.0) -> None:
        self.rotate, self.flip, self.scale = rotate, flip, scale
        self.jitter, self.darken_p, self.shadow_p = jitter, darken_p, shadow_p
        self.blur_p, self.noise_p, self.jpeg_p = blur_p, noise_p, jpeg_p
        # degradations of the labelled crossings themselves (:func:`degrade_crossings`); off by
        # default, and when off they draw no random numbers (a seed's crops stay as they were)
        self.wear_p, self.canopy_p = wear_p, canopy_p


def geometric_matrix(rng: np.random.Generator, center: tuple[float, float], out_size: int,
                     cfg: AugmentConfig) -> np.ndarray:
    """2×3 matrix (corner-convention pixel coords) mapping source → output crop centred on ``center``.

    Parameters
    ----------
    rng : numpy.random.Generator
        Source of the random rotation (0–360° if ``cfg.rotate``), scale (within ±``cfg.scale``,
        log-uniform) and horizontal flip (probability 0.5 if ``cfg.flip``).
    center : tuple of float
        ``(x, y)`` of the source image (pixels) that lands on the centre of the output crop.
    out_size : int
        Side of the square output crop (pixels).
    cfg : AugmentConfig
        Augmentation strengths.

    Returns
    -------
    numpy.ndarray
        ``(2, 3)`` float64 affine matrix ``[A | t]`` with ``u = A x + t``.
    """
    ang = math.radians(rng.uniform(0, 360)) if cfg.rotate else 0.0
    s = float(np.exp(rng.uniform(math.log(1 - cfg.scale), math.log(1 + cfg.scale)))) if cfg.scale > 0 else 1.0
    flip = -1.0 if (cfg.flip and rng.random() < 0.5) else 1.0
    c, si = math.cos(ang) * s, math.sin(ang) * s
    a = np.array([[c * flip, -si * flip], [si, c]], np.float64)
    half = out_size / 2.0
    t = np.array([half, half]) - a @ np.asarray(center, float)
    return np.hstack([a, t[:, None]])


def _to_index_convention(m: np.ndarray) -> np.ndarray:
    # corner convention u = A x + t  →  index convention (u_i + .5) = A (x_i + .5) + t
    a = m[:, :2]
    t = m[:, 2] + a @ np.array([0.5, 0.5]) - 0.5
    return np.hstack([a, t[:, None]])


def warp_sample(image: np.ndarray, mask: np.ndarray | None, m: np.ndarray, out_size: int,
                ) -> tuple[np.ndarray, np.ndarray | None]:
    """Warp image (bilinear) and mask (bilinear → soft 0–255) by the corner-convention matrix ``m``.

    Parameters
    ----------
    image : numpy.ndarray
        Source image (H, W, 3).
    mask : numpy.ndarray or None
        Label mask of the same size (uint8, 255 = crossing); None when the sample has none.
    m : numpy.ndarray
        ``(2, 3)`` corner-convention matrix mapping source to output pixels
        (:func:`geometric_matrix`).
    out_size : int
        Side of the square output (pixels).

    Returns
    -------
    image : numpy.ndarray
        The warped image, ``(out_size, out_size, 3)``.
    mask : numpy.ndarray or None
        The warped mask, ``(out_size, out_size)``, or None when ``mask`` is None.
    """
    return warp_map(image, m, out_size), (warp_map(mask, m, out_size) if mask is not None else None)


def warp_map(arr: np.ndarray, m: np.ndarray, out_size: int) -> np.ndarray:
    """Warp one image or per-pixel map (bilinear, reflected border) by the corner-convention matrix ``m``."""
    return cv2.warpAffine(arr, _to_index_convention(m), (out_size, out_size), flags=cv2.INTER_LINEAR,
                          borderMode=cv2.BORDER_REFLECT_101)


def transform_points(pts: np.ndarray, m: np.ndarray) -> np.ndarray:
    """Apply a 2×3 matrix to ``(N, 2)`` points."""
    return pts @ m[:, :2].T + m[:, 2]


def photometric(rng: np.random.Generator, img: np.ndarray, cfg: AugmentConfig) -> np.ndarray:
    """Colour jitter, darkening, shadows, blur, noise and JPEG re-compression of a uint8 RGB image.

    Parameters
    ----------
    rng : numpy.random.Generator
        Source of all the random choices.
    img : numpy.ndarray
        uint8 RGB image (H, W, 3).
    cfg : AugmentConfig
        Strengths: ``jitter`` scales the colour jitter (0 = none); ``darken_p``, ``shadow_p``,
        ``blur_p``, ``noise_p`` and ``jpeg_p`` are the probabilities of each other step.

    Returns
    -------
    numpy.ndarray
        The augmented uint8 RGB image, same shape.
    """
    x: np.ndarray = img.astype(np.float32)
    j = cfg.jitter
    if j > 0:
        # brightness / contrast
        x = (x - 128.0) * rng.uniform(1 - 0.3 * j, 1 + 0.3 * j) + 128.0 + rng.uniform(-25, 25) * j
        # per-channel gain (white balance) and saturation
        x *= rng.uniform(1 - 0.08 * j, 1 + 0.08 * j, size=3).astype(np.float32)
        grey = x.mean(axis=2, keepdims=True)
        x = grey + (x - grey) * rng.uniform(1 - 0.4 * j, 1 + 0.3 * j)
    if rng.random() < cfg.darken_p:  # global darkening (under-exposure / overcast)
        x *= rng.uniform(0.45, 0.85)
    if rng.random() < cfg.shadow_p:  # building/tree shadow: a dark random polygon
        h, w = x.shape[:2]
        k = int(rng.integers(3, 7))
        cx, cy = rng.uniform(0, w), rng.uniform(0, h)
        r = rng.uniform(0.15, 0.6) * max(h, w)
        angs = np.sort(rng.uniform(0, 2 * np.pi, k))
        pts = np.column_stack([cx + r * np.cos(angs) * rng.uniform(0.5, 1.5, k),
                               cy + r * np.sin(angs) * rng.uniform(0.5, 1.5, k)]).astype(np.int32)
        sm: np.ndarray = np.zeros((h, w), np.float32)
        cv2.fillPoly(sm, [pts], 1.0)
        sm = cv2.GaussianBlur(sm, (0, 0), rng.uniform(0.5, 3.0))
        f = rng.uniform(0.35, 0.7)
        x *= (1 - sm * (1 - f))[..., None]
        x[..., 2] += sm * rng.uniform(0, 12)  # shadows are bluish
    x = np.clip(x, 0, 255)
    if rng.random() < cfg.blur_p:
        x = cv2.GaussianBlur(x, (0, 0), rng.uniform(0.3, 1.0))
    if rng.random() < cfg.noise_p:
        x += rng.normal(0, rng.uniform(2, 7), x.shape).astype(np.float32)
    out = np.clip(x + 0.5, 0, 255).astype(np.uint8)
    if rng.random() < cfg.jpeg_p:
        q = int(rng.integers(35, 95))
        ok, buf = cv2.imencode(".jpg", out[..., ::-1], [cv2.IMWRITE_JPEG_QUALITY, q])
        if ok:
            decoded = cv2.imdecode(buf, cv2.IMREAD_COLOR)
            assert decoded is not None  # the JPEG just encoded
            out = np.ascontiguousarray(decoded[..., ::-1])
    return out


def _blotches(rng: np.random.Generator, h: int, w: int, cell: float) -> np.ndarray:
    """Smooth random field in [0, 1] with blobs about ``cell`` px across (bicubic up-sampled noise)."""
    gh, gw = max(2, int(round(h / cell)) + 1), max(2, int(round(w / cell)) + 1)
    f = cv2.resize(rng.random((gh, gw), dtype=np.float32), (w, h), interpolation=cv2.INTER_CUBIC)
    f -= f.min()
    return f / max(float(f.max()), 1e-6)


def degrade_crossings(rng: np.random.Generator, img: np.ndarray, mask: np.ndarray | None,
                      cfg: AugmentConfig) -> np.ndarray:
    """Wear the paint of the labelled crossings in a crop, or cast a tree canopy's shadow on them.

    The two failure modes behind most missed real crossings (worn paint, deep tree shadow over the
    stripes), applied where ``mask`` (uint8, 255 = crossing, same size as ``img``) says a crossing
    is; the label is left as it is.

    * **wear** (probability ``cfg.wear_p``): in blotches covering part of the crossing, the paint is
      blended towards the asphalt around it (a grey-level opening of the crop, 9 px, which removes
      the bright stripes) by 40–90 %;
    * **canopy** (``cfg.canopy_p``): one to three ragged tree crowns (4–10 m across at the model's
      0.125 m/px) near a crossing pixel cast a shadow that darkens to 25–55 %, a little blue,
      with light through the leaves.

    Crops without a crossing pixel (or without a mask, ``None``) are returned unchanged, and
    neither step draws a random number when its probability is 0.

    Parameters
    ----------
    rng : numpy.random.Generator
        Source of the random choices.
    img : numpy.ndarray
        uint8 RGB crop (H, W, 3).
    mask : numpy.ndarray or None
        Crossing mask of the crop (uint8, 255 = crossing, same size as ``img``); None = no label.
    cfg : AugmentConfig
        ``wear_p`` and ``canopy_p`` are the probabilities of the two steps.

    Returns
    -------
    numpy.ndarray
        The degraded uint8 RGB crop (``img`` itself when nothing applies).
    """
    if (cfg.wear_p <= 0 and cfg.canopy_p <= 0) or mask is None:
        return img
    inside = mask > 127
    if not inside.any():
        return img
    h, w = img.shape[:2]
    x = img.astype(np.float32)
    if cfg.wear_p > 0 and rng.random() < cfg.wear_p:
        region = cv2.dilate(inside.astype(np.uint8), np.ones((5, 5), np.uint8)).astype(np.float32)
        bg = cv2.morphologyEx(img, cv2.MORPH_OPEN, cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (9, 9)))
        bg = cv2.GaussianBlur(bg.astype(np.float32), (0, 0), 1.5)
        blot = _blotches(rng, h, w, rng.uniform(6, 20))
        cut = rng.uniform(0.2, 0.6)  # the share of the blotch field left untouched
        wgt = np.clip((blot - cut) / max(1 - cut, 1e-3) * 2.0, 0, 1) * rng.uniform(0.4, 0.9)
        wgt = cv2.GaussianBlur(wgt * region, (0, 0), 1.0)[..., None]
        x = x * (1 - wgt) + bg * wgt
    if cfg.canopy_p > 0 and rng.random() < cfg.canopy_p:
        ys, xs = np.nonzero(inside)
        k = int(rng.integers(len(ys)))
        anchor = np.array([xs[k], ys[k]], np.float64)
        gy, gx = np.mgrid[0:h, 0:w].astype(np.float32)
        ragged = _blotches(rng, h, w, 6.0) - 0.5
        crown = np.zeros((h, w), bool)
        for _ in range(int(rng.integers(1, 4))):  # one to three tree crowns, 4-10 m across at 0.125 m
            cx, cy = anchor + rng.normal(0, 12, 2)
            r = rng.uniform(16, 40)
            crown |= np.hypot(gx - cx, gy - cy) < r * (1 + 0.5 * ragged)
        sm = cv2.GaussianBlur(crown.astype(np.float32), (0, 0), rng.uniform(0.7, 2.0))
        sm *= 1 - rng.uniform(0, 0.5) * _blotches(rng, h, w, 3.0)  # light through the leaves
        f = rng.uniform(0.25, 0.55)
        x *= (1 - sm * (1 - f))[..., None]
        x[..., 2] += sm * rng.uniform(0, 10)
    return np.clip(x + 0.5, 0, 255).astype(np.uint8)
