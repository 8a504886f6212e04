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

__all__ = ["geometric_matrix", "warp_sample", "photometric", "AugmentConfig"]


class AugmentConfig:
    """Augmentation strengths (defaults used by the shipped models)."""

    def __init__(self, *, rotate: bool = True, flip: bool = True, scale: float = 0.2,
                 jitter: float = 1.0, darken_p: float = 0.35, shadow_p: float = 0.35,
                 blur_p: float = 0.2, noise_p: float = 0.3, jpeg_p: float = 0.5) -> None:
        self.rotate, self.flip, self.scale = rotate, flip, scale
        self.jitter, self.darken_p, self.shadow_p = jitter, darken_p, shadow_p
        self.blur_p, self.noise_p, self.jpeg_p = blur_p, noise_p, jpeg_p


def geometric_matrix(rng: np.random.Generator, center: tuple[float, float], out_size: int,
                     cfg: AugmentConfig) -> np.ndarray:
    """2×3 matrix (corner-convention pixel coords) mapping source → output crop centred on ``center``."""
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
    """Warp image (bilinear) and mask (bilinear → soft 0–255) by the corner-convention matrix ``m``."""
    return warp_map(image, m, out_size), (warp_map(mask, m, out_size) if mask is not None else None)


def warp_map(arr: np.ndarray, m: np.ndarray, out_size: int) -> np.ndarray:
    """Warp one image or per-pixel map (bilinear, reflected border) by the corner-convention matrix ``m``."""
    return cv2.warpAffine(arr, _to_index_convention(m), (out_size, out_size), flags=cv2.INTER_LINEAR,
                          borderMode=cv2.BORDER_REFLECT_101)


def transform_points(pts: np.ndarray, m: np.ndarray) -> np.ndarray:
    """Apply a 2×3 matrix to ``(N, 2)`` points."""
    return pts @ m[:, :2].T + m[:, 2]


def photometric(rng: np.random.Generator, img: np.ndarray, cfg: AugmentConfig) -> np.ndarray:
    """Colour jitter, darkening, shadows, blur, noise and JPEG re-compression of a uint8 RGB image."""
    x = img.astype(np.float32)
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
        sm = np.zeros((h, w), np.float32)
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
            out = np.ascontiguousarray(cv2.imdecode(buf, cv2.IMREAD_COLOR)[..., ::-1])
    return out
