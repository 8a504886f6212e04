"""Camera degradations applied to a rendered window: colour cast, blur, sensor noise, JPEG.

Per-object degradations (worn paint, shadows, canopies, vehicles, patches) belong to the scene
(:mod:`zebra_gis.synth.scene`); the ones here act on the whole image and are drawn once per scene
(orthophoto) or once per training patch.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from typing import cast

import cv2
import numpy as np

from zebra_gis.errors import OptionError
from zebra_gis.synth.options import SynthOptions

__all__ = ["CameraParams", "draw_camera", "apply_camera"]


@dataclass(frozen=True)
class CameraParams:
    """Global degradation parameters (identity values mean "off")."""

    gains: tuple[float, float, float] = (1.0, 1.0, 1.0)
    offset: tuple[float, float, float] = (0.0, 0.0, 0.0)
    gamma: float = 1.0
    blur_sigma_px: float = 0.0
    noise_sigma: float = 0.0
    jpeg_quality: int = 0  # 0: no JPEG round trip

    def to_dict(self) -> dict:
        return asdict(self)


def draw_camera(rng: np.random.Generator, options: SynthOptions, *, gsd: float = 0.1) -> CameraParams:
    """Draw camera degradations for one image (each one only when its option is on).

    Every parameter is drawn from ``rng`` whether or not its option is on, so switching one
    degradation off leaves the others unchanged.

    Parameters
    ----------
    rng : numpy.random.Generator
        Source of the draws (e.g. :func:`~zebra_gis.synth.scene.rng_for` of the image).
    options : SynthOptions
        Its ``color_cast``, ``blur``, ``noise`` and ``jpeg`` switch the degradations on; one off
        gets its identity value.
    gsd : float, keyword-only
        Metres per pixel of the image: the blur sigma in pixels scales with
        ``sqrt(0.1 / max(gsd, 0.03))`` (finer pixels, a wider blur in pixels).

    Returns
    -------
    CameraParams
    """
    # (three values: one a channel)
    gains = cast("tuple[float, float, float]", tuple(float(v) for v in rng.normal(1.0, 0.022, 3) * rng.uniform(0.9, 1.1)))
    offset = cast("tuple[float, float, float]", tuple(float(v) for v in rng.normal(0, 2.0, 3) + rng.uniform(0, 8)))  # haze
    gamma = float(rng.uniform(0.9, 1.12))
    blur = float(rng.uniform(0.3, 0.85) * (0.1 / max(gsd, 0.03)) ** 0.5)
    noise = float(rng.uniform(1.5, 4.0))
    q = int(rng.integers(55, 92))
    return CameraParams(
        gains=gains if options.color_cast else (1.0, 1.0, 1.0),
        offset=offset if options.color_cast else (0.0, 0.0, 0.0),
        gamma=gamma if options.color_cast else 1.0,
        blur_sigma_px=blur if options.blur else 0.0,
        noise_sigma=noise if options.noise else 0.0,
        jpeg_quality=q if options.jpeg else 0,
    )


def apply_camera(image: np.ndarray, params: CameraParams, rng: np.random.Generator | None = None,
                 *, crop: tuple[int, int, int, int] | None = None) -> np.ndarray:
    """Apply ``params`` to a float RGB image (0–255) and return ``uint8``.

    Parameters
    ----------
    image : numpy.ndarray
        ``(H, W, 3)`` float32, values 0–255 (not modified).
    params : CameraParams
    rng : numpy.random.Generator, optional
        Source of sensor noise (required when ``noise_sigma > 0``).
    crop : tuple of int, optional
        ``(row0, col0, height, width)`` kept after blurring (pads let blur see neighbours);
        noise and JPEG are applied after the crop.
    """
    img: np.ndarray = image.astype(np.float32, copy=True)
    if params.gains != (1.0, 1.0, 1.0) or params.offset != (0.0, 0.0, 0.0) or params.gamma != 1.0:
        # per-channel tone curve as a lookup table on a 1/8-level grid (fast, smooth)
        x = np.arange(0, 256 * 8, dtype=np.float32) / 8.0
        np.clip(img, 0, 255.875, out=img)
        idx = (img * 8.0).astype(np.int32)
        out = np.empty_like(img)
        for ch in range(3):
            y = np.clip(x * np.float32(params.gains[ch]) / 255.0, 0, 1)
            y = 255.0 * np.power(y, np.float32(params.gamma))
            y = y + np.float32(params.offset[ch]) * (1 - y / 300.0)
            out[..., ch] = y.astype(np.float32)[idx[..., ch]]
        img = out
    if params.blur_sigma_px > 0:
        img = cv2.GaussianBlur(img, (0, 0), params.blur_sigma_px)
    if crop is not None:
        r0, c0, h, w = crop
        img = img[r0:r0 + h, c0:c0 + w]
    if params.noise_sigma > 0:
        if rng is None:
            raise OptionError("apply_camera needs rng when noise_sigma > 0")
        lum = rng.standard_normal(img.shape[:2], dtype=np.float32)[..., None]
        chroma = rng.standard_normal(img.shape, dtype=np.float32) * np.float32(0.35)
        img = img + np.float32(params.noise_sigma) * (lum + chroma)
    out = np.clip(np.rint(img), 0, 255).astype(np.uint8)
    if params.jpeg_quality > 0:
        ok, buf = cv2.imencode(".jpg", out[..., ::-1], [cv2.IMWRITE_JPEG_QUALITY, int(params.jpeg_quality)])
        if ok:
            decoded = cv2.imdecode(buf, cv2.IMREAD_COLOR)
            assert decoded is not None  # the JPEG just encoded
            out = np.ascontiguousarray(decoded[..., ::-1])
    return out
