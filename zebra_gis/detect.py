"""Crossing detection and verification with the shipped ONNX models (onnxruntime, CPU).

* :class:`Detector` — segmentation model → probability map → connected components →
  minimum-area rectangles: one oriented 4-corner footprint per crossing with a score.
  Works on a :class:`~zebra_gis.imagery.chip.Chip` or a plain array of any GSD (resampled to
  the model's), tiles large inputs with overlap (probabilities averaged where tiles overlap, then
  a polygon NMS), runs tiles in batches.
* :class:`Classifier` — the verification classifier (paper §3.2.2) on a crop centred on each
  detection; returns a probability per detection.
* :func:`detect_image` — the whole chain for one plain image (JPEG/PNG/any raster) with
  orientation per crossing, as a GeoJSON FeatureCollection in *pixel* coordinates (the format of
  ``zebra-gis detect-image``; keep it stable).

Pixel convention: ``(x, y) = (col, row)``, origin at the top-left corner of the top-left pixel.
"""

from __future__ import annotations

import json
import logging
import math
import numbers
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import cv2
import numpy as np
from shapely.geometry import Polygon

from zebra_gis.errors import (
    CorruptFileError,
    ImageryError,
    InputFileNotFoundError,
    OptionError,
    UnsupportedFormatError,
    check_number,
)
from zebra_gis.imagery.chip import Chip
from zebra_gis.models.runtime import OnnxModel, package_model_path

__all__ = [
    "Detection",
    "Detector",
    "Classifier",
    "classifier_verdicts",
    "cut_by_border",
    "detect_image",
    "load_models",
    "detections_to_geodataframe",
    "mask_to_boxes",
    "polygon_nms",
    "model_size",
    "read_image",
    "to_model_resolution",
    "DETECT_IMAGE_FORMAT",
]

log = logging.getLogger(__name__)

#: Identifier written into ``detect-image`` output (``properties`` of the FeatureCollection).
DETECT_IMAGE_FORMAT = "zebra_gis detect-image v1"

#: a footprint reaching this close (metres) to the image border is a crossing cut by the border
BORDER_CUT_M = 0.25


@dataclass
class Detection:
    """One detected crossing.

    Attributes
    ----------
    polygon_px : numpy.ndarray
        ``(4, 2)`` corners ``(x, y)`` of the oriented footprint in the input image's pixels.
    score : float
        Detector score (mean crossing probability inside the detected region), 0–1.
    center_px : tuple of float
        Footprint centre ``(x, y)`` in pixels.
    area_m2 : float
        Area of the detected region (not the rectangle) in square metres.
    polygon_world, center_world
        The same in the chip CRS when the input was a :class:`Chip`, else ``None``.
    """

    polygon_px: np.ndarray
    score: float
    center_px: tuple[float, float]
    area_m2: float = 0.0
    polygon_world: np.ndarray | None = None
    center_world: tuple[float, float] | None = None
    extra: dict = field(default_factory=dict)

    @property
    def polygon(self) -> Polygon:
        """Footprint as a shapely polygon in pixel coordinates."""
        return Polygon(self.polygon_px)

    @property
    def polygon_world_geom(self) -> Polygon | None:
        """Footprint as a shapely polygon in world coordinates (``None`` without a chip)."""
        return None if self.polygon_world is None else Polygon(self.polygon_world)


# ----------------------------------------------------------------------------------------------
# image helpers


def _as_rgb(image: Any) -> np.ndarray:
    img = np.asarray(image)
    if img.ndim == 2:
        img = np.repeat(img[..., None], 3, axis=2)
    if img.ndim != 3 or img.shape[2] < 3:
        raise OptionError(f"expected an (H, W, 3) RGB image, got shape {img.shape}")
    img = img[..., :3]
    if img.dtype != np.uint8:
        img = np.clip(img, 0, 255).astype(np.uint8)
    return img


def _image_and_gsd(image: Chip | np.ndarray, gsd: float | None) -> tuple[np.ndarray, float, Chip | None]:
    if isinstance(image, Chip):
        return image.image, float(gsd if gsd is not None else image.gsd), image
    if gsd is None:
        raise OptionError("gsd (metres per pixel) is required for a plain image array")
    if not (gsd > 0 and math.isfinite(gsd)):
        raise OptionError(f"gsd must be a positive number of metres per pixel, got {gsd}")
    return _as_rgb(image), float(gsd), None


#: Most pixels (width × height) an input may have once resampled to the model's GSD: beyond it
#: the probability maps alone take gigabytes (150 Mpx ≈ 12 000² px, 1.2 km square at 0.10 m).
MAX_MODEL_PIXELS = 150_000_000


def model_size(width: int, height: int, *, gsd: float, model_gsd: float) -> tuple[int, int]:
    """Size in pixels of a ``width`` × ``height`` image at ``gsd`` once resampled to ``model_gsd``.

    Parameters
    ----------
    width, height : int
        The image's size in pixels.
    gsd : float, keyword-only
        Its metres per pixel.
    model_gsd : float, keyword-only
        The model's metres per pixel.

    Returns
    -------
    (int, int)
        Width and height at ``model_gsd`` (at least 1 each).

    Raises
    ------
    OptionError
        When ``gsd`` is not a positive number, or the resampled image would exceed
        :data:`MAX_MODEL_PIXELS` (a wrong ``gsd``, e.g. metres for centimetres, or an image to be cut
        into chips first). :func:`read_image` asks before it decodes an image, from its header.
    """
    for what, v in (("the image's", gsd), ("the model's", model_gsd)):
        if isinstance(v, bool) or not isinstance(v, numbers.Real) or not (math.isfinite(v) and v > 0):
            raise OptionError(f"{what} metres per pixel must be a positive number, got {v!r}")
    s = gsd / model_gsd
    if not math.isfinite(s) or s * max(width, height) > 1e9:  # (1e300 / 1e-300: no image of that size)
        raise OptionError(f"at {gsd:g} m per pixel the {width}x{height} px image would be resampled {s:.3g} times a "
                          f"side for the model's {model_gsd:g} m; check the GSD (--gsd is metres per pixel)")
    if abs(s - 1.0) < 1e-6:
        if width * height > MAX_MODEL_PIXELS:
            raise OptionError(f"the image is {width}x{height} px, more than {MAX_MODEL_PIXELS / 1e6:.0f} Mpx at once; "
                              "cut it into tiles or run zebra-gis detect, which reads it in chips")
        return width, height
    nw, nh = max(1, round(width * s)), max(1, round(height * s))
    if nw * nh > MAX_MODEL_PIXELS:
        raise OptionError(f"at {gsd:g} m per pixel the {width}x{height} px image becomes {nw}x{nh} px at the "
                          f"model's {model_gsd:g} m, more than {MAX_MODEL_PIXELS / 1e6:.0f} Mpx; check the GSD "
                          "(--gsd is metres per pixel, e.g. 0.1 for 10 cm) or cut the image into tiles")
    return nw, nh


def to_model_resolution(image: np.ndarray, gsd: float, model_gsd: float) -> tuple[np.ndarray, float, float]:
    """Resample ``image`` (at ``gsd``) to ``model_gsd``; returns ``(image, sx, sy)`` where a pixel
    coordinate ``(x, y)`` (corner convention) of the result is ``(x / sx, y / sy)`` in the input.

    Parameters
    ----------
    image : numpy.ndarray
        ``(H, W)`` or ``(H, W, C)`` image.
    gsd : float
        Metres per pixel of ``image``; must be positive.
    model_gsd : float
        Metres per pixel the model expects. Shrinking uses area averaging, enlarging bilinear
        interpolation; within 1e-6 of ``gsd`` the image is returned as it is.

    Returns
    -------
    image : numpy.ndarray
        The resampled image (at least 1 × 1 px).
    sx, sy : float
        Scale factors from input to output pixels (new width / old width, new height / old height).

    Raises
    ------
    OptionError
        When the resampled image would exceed :data:`MAX_MODEL_PIXELS` (a wrong ``gsd``, e.g. metres
        for centimetres, or an image to be cut into chips first).
    """
    h, w = image.shape[:2]
    nw, nh = model_size(w, h, gsd=gsd, model_gsd=model_gsd)
    s = gsd / model_gsd
    if abs(s - 1.0) < 1e-6:
        return image, 1.0, 1.0
    interp = cv2.INTER_AREA if s < 1 else cv2.INTER_LINEAR
    out = cv2.resize(np.ascontiguousarray(image), (nw, nh), interpolation=interp)
    return out, nw / w, nh / h


_JPEG_NO_LENGTH = frozenset({0x01, *range(0xD0, 0xD9)})  # TEM, RST0-7, SOI: markers without a length


def _jpeg_has_eoi(data: bytes) -> bool:
    """True when JPEG ``data`` reaches its end-of-image marker (FFD9), walking its segments.

    Segment lengths are followed (an EXIF thumbnail's own EOI does not count), entropy-coded data
    is scanned for the next marker (FF00 stuffing, fill bytes and RSTn skipped). Data after the EOI
    (e.g. a motion photo's video) is allowed.
    """
    i, n = 2, len(data)
    while i + 1 < n:
        if data[i] != 0xFF:
            i = data.find(b"\xff", i)
            if i < 0:
                return False
            continue
        m = data[i + 1]
        if m == 0xD9:
            return True
        if m == 0xFF:  # fill byte
            i += 1
        elif m == 0x00 or m in _JPEG_NO_LENGTH:
            i += 2
        elif i + 3 >= n:
            return False
        else:
            i += 2 + ((data[i + 2] << 8) | data[i + 3])
    return False


def _check_complete(p: Path) -> None:
    """Raise :class:`CorruptFileError` for a JPEG without end-of-image marker or a PNG without IEND.

    libjpeg decodes a truncated JPEG with a warning on stderr (the rest of the image grey), so it
    must be caught before decoding. Checked by content, whatever the file's extension.
    """
    size = p.stat().st_size
    with open(p, "rb") as fh:
        head = fh.read(8)
        fh.seek(max(0, size - 16))
        tail = fh.read()
    if head.startswith(b"\xff\xd8\xff"):
        if tail.endswith(b"\xff\xd9") or _jpeg_has_eoi(p.read_bytes()):
            return
        what = "JPEG (no end-of-image marker)"
    elif head.startswith(b"\x89PNG\r\n\x1a\n"):
        if b"IEND" in tail or b"IEND\xaeB`\x82" in p.read_bytes():
            return
        what = "PNG (no IEND chunk)"
    else:
        return
    raise CorruptFileError(f"{p} is a truncated or corrupt {what}; re-export it or copy it again")


def _georef_gsd(crs: Any, transform: Any, width: int, height: int, name: str) -> dict[str, Any]:
    """What a raster's georeference says about its ground resolution (for :func:`read_image`).

    Returns
    -------
    dict
        Empty for a raster without georeference. Otherwise ``crs`` and ``transform``, and either
        ``gsd`` (metres per pixel) with ``gsd_source`` (how it was obtained, for the log) or
        ``gsd_problem`` (a one-line message: why there is none, and the fix).

    Notes
    -----
    The ground size of one-pixel steps at the image centre is measured with geodesics
    (:func:`zebra_gis.imagery.geotiff.ground_pixel_size`). For a projected CRS the pixel size
    (in metres) is used when it agrees with the ground size within
    :data:`~zebra_gis.imagery.geotiff.GROUND_SCALE_TOLERANCE` (1 %: UTM's scale factor of 0.9996
    is ignored, as in the pipeline, which treats UTM metres as ground metres), else the ground size
    (Web Mercator: pixel size × cos(lat)). A geographic CRS gives the ground size when its pixels
    are square on the ground; pixels that are not (degrees at mid-latitudes), rotated or sheared
    grids and CRSs without a unit on the ground give ``gsd_problem``.
    """
    if crs is None or transform.is_identity:
        return {}
    from pyproj import CRS

    from zebra_gis.geo import linear_unit_m, transformer, utm_crs_for
    from zebra_gis.imagery.geotiff import (
        GROUND_SCALE_TOLERANCE,
        ground_pixel_size,
        pixel_or_ground_size,
    )

    c = CRS.from_wkt(crs.to_wkt()) if hasattr(crs, "to_wkt") else CRS.from_user_input(crs)
    label = c.to_string()
    if len(label) > 40:  # a CRS without an authority code: its name, not its WKT
        label = c.name
    info: dict[str, Any] = {"crs": label, "transform": list(transform)[:6]}
    a, b, d, e = (float(v) for v in (transform.a, transform.b, transform.d, transform.e))
    scale = max(abs(a), abs(b), abs(d), abs(e))
    if abs(b) > 1e-6 * scale or abs(d) > 1e-6 * scale:
        info["gsd_problem"] = (
            f"{name} is rotated or sheared (geotransform rotation terms {b:.4g}, {d:.4g}); warp it north-up "
            f"first (gdalwarp -r bilinear {name} north_up.tif) or pass --gsd (metres per pixel)"
        )
        return info
    gx, gy = ground_pixel_size(c, transform, width / 2, height / 2)
    measured = math.isfinite(gx) and math.isfinite(gy) and gx > 0 and gy > 0
    if c.is_projected:
        px = abs(a) * linear_unit_m(c)
        if not measured:  # no ellipsoid to measure on: trust the CRS's unit
            info.update(gsd=px, gsd_source=f"the pixel size {px:.4f} m of {label}")
            return info
    elif not (c.is_geographic and measured):
        info["gsd_problem"] = f"{name} has no metric georeference ({label}); pass --gsd (metres per pixel)"
        return info
    if abs(gx / gy - 1.0) > GROUND_SCALE_TOLERANCE:
        if c.is_geographic:
            lon, lat = transformer(c, "EPSG:4326").transform(*(transform @ (width / 2, height / 2)))
            try:
                utm = utm_crs_for(lon, lat).to_string()
            except ValueError:
                utm = "EPSG:326xx"
            info["gsd_problem"] = (
                f"{name} is in the geographic CRS {label} (degrees): its pixels are {gx:.3f} m x {gy:.3f} m on "
                f"the ground, not square; warp it to a metric CRS (gdalwarp -t_srs {utm} -r bilinear {name} "
                "metric.tif) or pass --gsd (metres per pixel)"
            )
        else:
            info["gsd_problem"] = (
                f"{name} has pixels of {gx:.3f} m x {gy:.3f} m on the ground ({label}), not square; resample "
                f"it to square pixels (gdalwarp -tr {min(gx, gy):.3g} {min(gx, gy):.3g} ...) or pass --gsd"
            )
        return info
    ground = math.sqrt(gx * gy)
    if c.is_projected and pixel_or_ground_size(px, ground) == px:
        info.update(gsd=px, gsd_source=f"the pixel size {px:.4f} m of {label}")
    elif c.is_projected:
        info.update(gsd=ground, gsd_source=(
            f"the ground resolution at the image centre, {ground:.4f} m/px ({label} pixels are {px:.4f} "
            f"projected metres, scale factor {px / ground:.3f})"))
    else:
        info.update(gsd=ground, gsd_source=(
            f"the ground resolution at the image centre, {ground:.4f} m/px ({label} pixels of "
            f"{abs(a):.3g} x {abs(e):.3g} degrees)"))
    return info


def _warn_exif_orientation(p: Path) -> None:
    """Warn when a JPEG's EXIF orientation asks viewers to turn it: the pixels are taken as stored."""
    import warnings

    import rasterio
    import rasterio.errors

    try:
        with warnings.catch_warnings():  # a plain photo: no georeference is expected
            warnings.simplefilter("ignore", rasterio.errors.NotGeoreferencedWarning)
            with rasterio.open(p) as ds:
                value = ds.tags().get("EXIF_Orientation", "1")
    except Exception:  # noqa: BLE001 - only a hint; the image itself was read
        return
    if value.strip() not in ("", "1"):
        log.warning("%s has EXIF orientation %s (viewers show it turned or mirrored); its pixels are taken as "
                    "stored, the frame of GDAL, QGIS and world files: the GeoJSON's x/y and angles are in that "
                    "frame", p.name, value.strip())


def _starts_with(p: Path, signatures: tuple[bytes, ...]) -> bool:
    with open(p, "rb") as fh:
        return fh.read(8).startswith(signatures)


def _existing_image(path: str | os.PathLike) -> Path:
    """``path`` as a Path, or :class:`InputFileNotFoundError` when it does not exist."""
    p = Path(path)
    if not p.exists():
        raise InputFileNotFoundError(f"image not found: {p}; check the path")
    return p


def _too_large(p: Path, width: int, height: int) -> OptionError:
    return OptionError(f"{p.name} is {width}x{height} px, too large to detect in one piece; run zebra-gis detect on "
                       "it (it reads the raster in chips), or cut it into tiles")


def _check_model_size(width: int, height: int, gsd: float | None, model_gsd: float | None) -> None:
    """:func:`model_size`'s refusal, where the image's and the model's GSD are both known."""
    if gsd is not None and model_gsd is not None and math.isfinite(gsd) and gsd > 0:
        model_size(width, height, gsd=gsd, model_gsd=model_gsd)


def read_image(path: str | os.PathLike, *, gsd: float | None = None,
               model_gsd: float | None = None) -> tuple[np.ndarray, dict]:
    """Read an RGB uint8 image (JPEG/PNG via OpenCV, any other raster via rasterio).

    A raster is read as ``zebra-gis detect`` reads it (:func:`zebra_gis.imagery.geotiff.rgb_bands`,
    :func:`~zebra_gis.imagery.geotiff.uint8_band_stretch`): the red, green and blue bands by their colour
    interpretation (a BGR or NIR-first file, an alpha band: the right three), gray for one or two
    bands, other pixel types than uint8 stretched from their 2nd–99.8th percentile to 0–255. Pixels
    without data (a raster's nodata value or mask, a PNG's alpha 0) are 0, as in the pipeline's chips.
    Pixels are as stored: a JPEG's EXIF orientation is not applied (a warning says so).

    Parameters
    ----------
    path : str or Path
        The image.
    gsd : float, optional
        Its metres per pixel, when known (else a georeferenced raster's own).
    model_gsd : float, optional
        The detector's metres per pixel: when given, an image that would exceed
        :data:`MAX_MODEL_PIXELS` at it (:func:`model_size`) is refused from its header, before
        its pixels are decoded.

    Returns
    -------
    (numpy.ndarray, dict)
        The ``(H, W, 3)`` array and what is known: for a georeferenced raster ``crs`` and
        ``transform``, and either ``gsd`` (ground metres per pixel at the image centre) with
        ``gsd_source`` (how it was obtained) or ``gsd_problem`` (why there is none, and the fix);
        see :func:`_georef_gsd`.

    Raises
    ------
    InputFileNotFoundError
        The file does not exist.
    CorruptFileError
        A truncated JPEG/PNG (checked by content: a JPEG without end-of-image marker, a PNG without
        IEND chunk), an undecodable JPEG/PNG, or a raster whose pixels cannot be read.
    UnsupportedFormatError
        Neither OpenCV nor rasterio can open it.
    OptionError
        Too large to read in one piece, or at ``model_gsd`` (:func:`model_size`).
    """
    p = _existing_image(path)
    if p.is_file():
        _check_complete(p)
    info: dict[str, Any] = {}
    import rasterio
    import rasterio.errors

    if p.suffix.lower() in (".jpg", ".jpeg", ".png"):
        from zebra_gis.imagery.mosaic import georeferenced_image

        png = p.suffix.lower() == ".png"
        from zebra_gis.limits import declared_image_size

        size = declared_image_size(p)  # from the header: a 150 kB file may declare 30,000² px (5.4 GB decoded)
        if size is not None and size[0] * size[1] > 4 * MAX_MODEL_PIXELS:
            raise _too_large(p, *size)
        if size is None and not _starts_with(p, (b"\xff\xd8", b"\x89PNG")):
            # OpenCV decodes by content: a Radiance HDR named .png was decoded, unbounded
            raise CorruptFileError(f"{p.name} is neither a JPEG nor a PNG by its content; re-export it as one, or "
                                   "give it the name of its format")
        if georeferenced_image(p):  # a world file or .aux.xml beside it: its georeference and GSD
            try:
                from zebra_gis.imagery.geotiff import sidecar_crs

                with rasterio.open(p) as ds:
                    crs = ds.crs if ds.crs is not None else sidecar_crs(p)  # a .jgw + .prj: GDAL reads the first
                    if crs is not None and not ds.transform.is_identity:
                        info.update(_georef_gsd(crs, ds.transform, ds.width, ds.height, p.name))
            except rasterio.errors.RasterioIOError as exc:
                log.warning("%s: its georeference cannot be read (%s); taken as a plain image", p.name,
                            str(exc)[:120])
        if size is not None:
            _check_model_size(*size, gsd if gsd is not None else info.get("gsd"), model_gsd)
        # as stored (a PNG's 16 bits kept, to be stretched as a 16-bit GeoTIFF is), EXIF orientation
        # not applied: the frame of GDAL, QGIS, world files and `zebra-gis detect`
        img = cv2.imread(str(p), cv2.IMREAD_UNCHANGED if png else cv2.IMREAD_COLOR | cv2.IMREAD_IGNORE_ORIENTATION)
        if not png:
            _warn_exif_orientation(p)
        if img is None:
            raise CorruptFileError(f"cannot decode image {p.name} (truncated or corrupt JPEG/PNG?); re-export it")
        if img.ndim == 3 and img.shape[2] in (2, 4) and not img[..., -1].any():
            raise ImageryError(f"{p.name} has no valid pixel (its alpha channel is fully transparent); give an "
                               "image with content")
        transparent = (img[..., -1] == 0) if img.ndim == 3 and img.shape[2] in (2, 4) else None
        if img.ndim == 2:
            img = np.repeat(img[..., None], 3, axis=2)
        elif img.shape[2] < 3:  # gray + alpha
            img = np.repeat(img[..., :1], 3, axis=2)
        img = np.ascontiguousarray(img[..., 2::-1])
        if img.dtype != np.uint8:
            from zebra_gis.imagery.geotiff import percentile_stretch, to_uint8

            # per band, of the pixels with data, as for a GeoTIFF (uint8_band_stretch: a copy at
            # most about 512 px a side)
            f = max(1, -(-max(img.shape[:2]) // 512))
            sample = img[::f, ::f] if transparent is None else img[::f, ::f][~transparent[::f, ::f]]
            scale = [percentile_stretch(sample[..., k]) for k in range(3)]
            log.warning("%s has %s pixels; stretching %s to 0..255", p.name, img.dtype,
                        ", ".join(f"{lo:g}..{hi:g}" for lo, hi in scale))
            img = np.ascontiguousarray(np.moveaxis(to_uint8(np.moveaxis(img, -1, 0), scale), 0, -1))
        if transparent is not None:  # blank, as `zebra-gis detect` blanks pixels without data
            img[transparent] = 0
        return img, info

    import warnings

    try:
        with warnings.catch_warnings():  # a plain image needs no georeference (--gsd gives its scale)
            warnings.simplefilter("ignore", rasterio.errors.NotGeoreferencedWarning)
            ds = rasterio.open(p)
    except rasterio.errors.RasterioIOError as exc:
        raise UnsupportedFormatError(f"cannot read {p.name} as an image ({str(exc)[:120]}); use JPEG, PNG or GeoTIFF") from None
    with ds, warnings.catch_warnings():
        warnings.simplefilter("ignore", rasterio.errors.NotGeoreferencedWarning)
        if ds.width * ds.height > 4 * MAX_MODEL_PIXELS:
            raise _too_large(p, ds.width, ds.height)
        from zebra_gis.imagery.geotiff import (
            has_valid_pixels,
            read_bands,
            rgb_bands,
            sidecar_crs,
            to_uint8,
            uint8_band_stretch,
            valid_pixels,
        )

        crs = ds.crs if ds.crs is not None or ds.transform.is_identity else sidecar_crs(p)  # a .tfw + .prj
        info.update(_georef_gsd(crs, ds.transform, ds.width, ds.height, p.name))
        _check_model_size(ds.width, ds.height, gsd if gsd is not None else info.get("gsd"), model_gsd)
        try:
            # the bands and the stretch of `zebra-gis detect` (GeoTiffSource): one file, the same pixels
            bands = rgb_bands(ds, p.name)
            arr = read_bands(ds, bands)
            valid = valid_pixels(ds)
            if arr.dtype.kind == "f" and not np.isfinite(arr).all():  # NaN is no data, declared or not
                valid = np.isfinite(arr).all(axis=0) & (True if valid is None else valid)
            if arr.dtype != np.uint8:
                arr = to_uint8(arr, uint8_band_stretch(ds, bands, p.name))
            if valid is not None:  # nodata / masked pixels blank, as in the pipeline's chips
                arr[:, ~valid] = 0
        except rasterio.errors.RasterioIOError as exc:
            raise CorruptFileError(
                f"cannot read the pixels of {p.name} ({str(exc)[:120]}): truncated or corrupt image; re-export it"
            ) from None
        if not has_valid_pixels(ds) or (valid is not None and not valid.any()):  # (all NaN: no data too)
            raise ImageryError(f"{p.name} has no valid pixel (every pixel is nodata, masked or NaN); give an image "
                               "with content")
    return np.ascontiguousarray(np.moveaxis(arr, 0, -1)), info


# ----------------------------------------------------------------------------------------------
# post-processing (pure numpy / OpenCV; shared with the training code)


def mask_to_boxes(prob: np.ndarray, *, threshold: float = 0.5, min_area_px: float = 20.0,
                  ) -> list[tuple[np.ndarray, float, float]]:
    """Probability map → oriented boxes of its connected components.

    Parameters
    ----------
    prob : numpy.ndarray
        ``(H, W)`` crossing probability.
    threshold : float
        Mask threshold.
    min_area_px : float
        Smallest component kept (pixels).

    Returns
    -------
    list of (corners (4, 2), score, area_px)
        Corners in pixel coordinates of ``prob`` (corner convention), score = mean probability of
        the component.
    """
    binary = (prob >= threshold).astype(np.uint8)
    n, lab, stats, _ = cv2.connectedComponentsWithStats(binary, connectivity=8)
    out = []
    for k in range(1, n):
        area = float(stats[k, cv2.CC_STAT_AREA])
        if area < min_area_px:
            continue
        x0, y0, w, h = (int(stats[k, i]) for i in (cv2.CC_STAT_LEFT, cv2.CC_STAT_TOP,
                                                   cv2.CC_STAT_WIDTH, cv2.CC_STAT_HEIGHT))
        sub = lab[y0:y0 + h, x0:x0 + w] == k
        score = float(prob[y0:y0 + h, x0:x0 + w][sub].mean())
        contours, _ = cv2.findContours(sub.astype(np.uint8), cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_SIMPLE)
        pts = np.concatenate([c.reshape(-1, 2) for c in contours]).astype(np.float32)
        (cx, cy), (rw, rh), ang = cv2.minAreaRect(pts)
        # contour points are pixel indices: centre +0.5, and the outer pixel edges add 1 px
        box = cv2.boxPoints(((cx + x0 + 0.5, cy + y0 + 0.5), (rw + 1.0, rh + 1.0), ang))
        out.append((box.astype(np.float64), score, area))
    return out


def polygon_nms(polys: list[Polygon], scores: np.ndarray, *, iou_threshold: float = 0.3,
                containment: float = 0.7) -> list[int]:
    """Greedy polygon NMS: keep indices, dropping polygons overlapping a better one by IoU ≥
    ``iou_threshold`` or covered by it (intersection / own area ≥ ``containment``).

    Parameters
    ----------
    polys : list of shapely.geometry.Polygon
        Candidate footprints, all in the same coordinates (pixels, say).
    scores : array_like of float
        Score per polygon; higher is better (ties keep input order).
    iou_threshold : float, keyword-only
        IoU at or above which the lower-scored polygon is dropped.
    containment : float, keyword-only
        Share of the smaller polygon's area inside the other at or above which the lower-scored
        one is dropped.

    Returns
    -------
    list of int
        Indices into ``polys`` of the polygons kept, best score first.
    """
    order = np.argsort(-np.asarray(scores, dtype=float), kind="stable")
    keep: list[int] = []
    for i in order:
        pi = polys[i]
        ok = True
        for j in keep:
            pj = polys[j]
            if not pi.intersects(pj):
                continue
            inter = pi.intersection(pj).area
            union = pi.area + pj.area - inter
            if union > 0 and (inter / union >= iou_threshold or inter / max(min(pi.area, pj.area), 1e-9) >= containment):
                ok = False
                break
        if ok:
            keep.append(int(i))
    return keep


# ----------------------------------------------------------------------------------------------
# models


class Detector:
    """The crossing detector (ONNX segmentation model + oriented-box post-processing).

    Parameters
    ----------
    path : path
        ONNX model with zebra_gis metadata.
    threads : int
        onnxruntime intra-op threads.
    tile_size : int, optional
        Tile side in model pixels for large inputs (default from metadata, else 512). An input no
        larger than the metadata's ``single_tile_max`` (default: the tile size; 624 px = 78 m for the
        0.125 m detector, so a 72 m intersection chip is one forward pass, not four) runs whole;
        passing ``tile_size`` sets both.
    overlap : int
        Tile overlap in model pixels, at least 0 and less than the tile size.
    batch_size : int
        Tiles per onnxruntime call.
    tta : int, optional
        Test-time augmentation: average the probability maps of the tile and its flips
        (1 = off, 2 = + left-right flip, 4 = + up-down flips, 8 = + transposes). Default: the
        model's ``tta`` metadata, else 1. Cost grows linearly with it.

    Raises
    ------
    InputFileNotFoundError
        If ``path`` does not exist.
    ModelError
        If it is not a loadable ONNX model, not a detector (a crossing classifier, say: told by its
        metadata ``task``, ``architecture``, ``classes`` and by its graph's fixed input size), or
        its metadata lacks keys or holds values the post-processing cannot use.
    OptionError
        If ``tile_size`` is smaller than the model's stride, or ``overlap`` is negative or not less
        than the tile size.
    """

    def __init__(self, path: str | os.PathLike, *, threads: int = 2, tile_size: int | None = None,
                 overlap: int = 64, batch_size: int = 4, tta: int | None = None) -> None:
        self.model = OnnxModel(path, threads=threads, kind="detector")
        md = self.model.metadata
        self.metadata = md
        self.gsd = self.model.gsd
        name = self.model.path.name
        self.score_threshold = _md_number(md, "score_threshold", 0.5, name, low=0.0, high=1.0)
        #: the score threshold for detections that both verifications (classifier and location
        #: check) follow, as in the pipeline's rule "both"; the plain threshold when not in the metadata
        self.score_threshold_verified = _md_number(md, "score_threshold_verified", self.score_threshold, name,
                                                   low=0.0, high=1.0)
        self.mask_threshold = _md_number(md, "mask_threshold", 0.5, name, low=0.0, high=1.0)
        self.min_area_m2 = _md_number(md, "min_area_m2", 1.0, name, low=0.0)
        self.stride = int(_md_number(md, "stride", 16, name, low=1.0, high=64.0))
        self.tile_size = int(tile_size or _md_number(md, "tile_size", 512, name, low=float(self.stride), high=8192.0))
        self.tile_size -= self.tile_size % self.stride
        if self.tile_size < self.stride:
            raise OptionError(f"tile_size={tile_size} is smaller than the model's stride {self.stride}; give at least "
                              f"{self.stride} (a multiple of it)")
        single = self.tile_size if tile_size else int(_md_number(md, "single_tile_max", self.tile_size, name, low=1.0,
                                                                 high=16384.0))
        self.single_tile_max = max(self.tile_size, single - single % self.stride)
        # 0 <= overlap < tile: a negative one left gaps between the tiles with negative blending weights
        # (a probability map of -2.8e7 where a red image should give 1), one of a tile or more a raw
        # ValueError / IndexError in the tiling
        self.overlap = check_number("overlap", overlap, low=0, high=self.tile_size, high_open=True, integer=True)
        self.batch_size = max(1, int(batch_size))
        self.tta = _check_tta(md.get("tta", 1), model=name) if tta is None else _check_tta(tta)

    @classmethod
    def from_package(cls, *, threads: int = 2, **kw: Any) -> Detector:
        """The detector shipped with zebra_gis (``zebra_gis/models/detector.onnx``)."""
        return cls(package_model_path("detector.onnx"), threads=threads, **kw)

    def __repr__(self) -> str:
        return f"Detector({self.model!r})"

    @property
    def version(self) -> str:
        """Model version from the metadata."""
        return str(self.metadata.get("version", ""))

    # -- probability map --------------------------------------------------------------------
    def _run_tiles(self, tiles: list[np.ndarray]) -> list[np.ndarray]:
        if self.tta == 1:
            return self._run_plain(tiles)
        ops = _FLIPS[:self.tta]
        # flipped views of the tiles themselves: _run_plain converts each into its float32 batch in
        # one copy (uint8 to float32 is exact, so the batch is the one a float copy's views give)
        res = self._run_plain([fwd(t) for t in tiles for fwd, _ in ops])
        n = len(ops)
        out = []
        for i in range(len(tiles)):
            acc = np.array(ops[0][1](res[i * n]), dtype=np.float32)
            for j in range(1, n):
                acc += ops[j][1](res[i * n + j])
            acc /= n
            out.append(acc)
        return out

    def _run_plain(self, tiles: list[np.ndarray]) -> list[np.ndarray]:
        out: list[np.ndarray] = []
        for k in range(0, len(tiles), self.batch_size):
            group = tiles[k:k + self.batch_size]
            same = all(t.shape == group[0].shape for t in group)
            if same:
                # one C-contiguous float32 NCHW batch, filled in place (np.stack of the transposed
                # views was not C-contiguous: onnxruntime's input copied it once more)
                h, w, c = group[0].shape
                batch = np.empty((len(group), c, h, w), np.float32)
                for i, t in enumerate(group):
                    batch[i] = t.transpose(2, 0, 1)
                res = self.model.run(batch)
                out.extend(res[i, 0] for i in range(len(group)))
            else:
                for t in group:
                    out.append(self.model.run(t.transpose(2, 0, 1)[None].astype(np.float32))[0, 0])
        return out

    def _pad(self, img: np.ndarray, h: int, w: int) -> np.ndarray:
        ph, pw = h - img.shape[0], w - img.shape[1]
        if ph <= 0 and pw <= 0:
            return img
        mode = cv2.BORDER_REFLECT_101 if min(img.shape[:2]) > 1 else cv2.BORDER_REPLICATE
        return cv2.copyMakeBorder(img, 0, max(ph, 0), 0, max(pw, 0), mode)

    def probability(self, image_model: np.ndarray) -> np.ndarray:
        """Crossing probability map of an image already at the model GSD (same size as it)."""
        img = _as_rgb(image_model)
        h, w = img.shape[:2]
        s, t = self.stride, self.tile_size
        if h <= self.single_tile_max and w <= self.single_tile_max:
            hp, wp = -(-h // s) * s, -(-w // s) * s
            return self._run_tiles([self._pad(img, hp, wp)])[0][:h, :w]
        step = t - self.overlap
        ys = list(range(0, max(h - t, 0) + 1, step))
        xs = list(range(0, max(w - t, 0) + 1, step))
        if ys[-1] + t < h:
            ys.append(h - t)
        if xs[-1] + t < w:
            xs.append(w - t)
        ys = [max(0, y) for y in ys]
        xs = [max(0, x) for x in xs]
        th, tw = min(t, -(-h // s) * s), min(t, -(-w // s) * s)
        ramp_y = np.minimum(np.arange(th) + 1, np.arange(th)[::-1] + 1).astype(np.float32)
        ramp_x = np.minimum(np.arange(tw) + 1, np.arange(tw)[::-1] + 1).astype(np.float32)
        weight = np.minimum(np.minimum.outer(ramp_y, ramp_x), self.overlap / 2 + 1)
        acc = np.zeros((h, w), np.float32)
        wsum = np.zeros((h, w), np.float32)
        origins = [(y, x) for y in ys for x in xs]
        tiles = [self._pad(img[y:y + th, x:x + tw], th, tw) for y, x in origins]
        probs = self._run_tiles(tiles)
        for (y, x), p in zip(origins, probs, strict=True):
            hh, ww = min(th, h - y), min(tw, w - x)
            acc[y:y + hh, x:x + ww] += p[:hh, :ww] * weight[:hh, :ww]
            wsum[y:y + hh, x:x + ww] += weight[:hh, :ww]
        return acc / np.maximum(wsum, 1e-6)

    # -- detections -------------------------------------------------------------------------
    def detect_chip(self, chip: Chip | np.ndarray, *, gsd: float | None = None,
                    score_threshold: float | None = None) -> list[Detection]:
        """Detect crossings in a chip or an RGB array.

        Parameters
        ----------
        chip : Chip or numpy.ndarray
            Input image; a plain array needs ``gsd``.
        gsd : float, optional
            Metres per pixel of the input (default: the chip's).
        score_threshold : float, optional
            Minimum detection score (default: the model's ``score_threshold``).

        Returns
        -------
        list of Detection
            Sorted by decreasing score; ``polygon_world`` filled for a Chip.
        """
        img, gsd_in, chip_obj = _image_and_gsd(chip, gsd)
        thr = self.score_threshold if score_threshold is None else float(score_threshold)
        small, sx, sy = to_model_resolution(img, gsd_in, self.gsd)
        prob = self.probability(small)
        return self._boxes(prob, sx, sy, gsd_in, thr, chip_obj)

    def _boxes(self, prob: np.ndarray, sx: float, sy: float, gsd_in: float, thr: float,
               chip: Chip | None) -> list[Detection]:
        min_px = self.min_area_m2 / (self.gsd ** 2)
        raw = mask_to_boxes(prob, threshold=self.mask_threshold, min_area_px=min_px)
        raw = [r for r in raw if r[1] >= thr]
        if not raw:
            return []
        polys_m = [Polygon(r[0]) for r in raw]
        keep = polygon_nms(polys_m, np.array([r[1] for r in raw]))
        dets = []
        for i in keep:
            box, score, area = raw[i]
            poly = np.column_stack([box[:, 0] / sx, box[:, 1] / sy])
            c = poly.mean(axis=0)
            d = Detection(polygon_px=poly, score=float(score), center_px=(float(c[0]), float(c[1])),
                          area_m2=float(area * self.gsd ** 2))
            if chip is not None:
                wx, wy = chip.pixel_to_world(poly[:, 0], poly[:, 1])
                d.polygon_world = np.column_stack([wx, wy])
                cx, cy = chip.pixel_to_world(c[0], c[1])
                d.center_world = (float(cx), float(cy))
            dets.append(d)
        dets.sort(key=lambda d: -d.score)
        return dets


def _md_number(md: dict[str, Any], key: str, default: float, name: str, *, low: float | None = None,
               high: float | None = None) -> float:
    """``md[key]`` as a finite float (``default`` when absent); a :class:`ModelError` naming the
    model and the key when it is not a number, or outside [``low``, ``high``] (a model from a
    stranger declaring a stride of 1e9 raised IndexError deep in the tiling; the probability
    thresholds are bounded to [0, 1]: a mask_threshold of 7 gave no detection at all, silently)."""
    from zebra_gis.errors import ModelError

    value = md.get(key, default)
    try:
        v = float(value)
    except (TypeError, ValueError, OverflowError):  # (a 400-digit integer of JSON: OverflowError)
        v = math.nan
    if not math.isfinite(v) or (low is not None and v < low) or (high is not None and v > high):
        bounds = (f" (from {low:g} to {high:g})" if low is not None and high is not None
                  else f" (at least {low:g})" if low is not None else f" (at most {high:g})" if high is not None else "")
        raise ModelError(f"model {name} has metadata {key}={repr(value)[:40]}, not a usable number{bounds}; fix or remove the key "
                         "(zebra_gis.training.export.set_metadata), or re-export the model")
    return v


def _check_tta(value: Any, *, model: str | None = None) -> int:
    """``value`` as a number of test-time augmentation views (1, 2, 4 or 8): an :class:`OptionError`,
    or, for the metadata of ``model``, a :class:`~zebra_gis.errors.ModelError` naming it."""
    try:
        v = int(value)
    except (TypeError, ValueError, OverflowError):  # (int(inf): OverflowError)
        v = -1
    if v not in (1, 2, 4, 8) or (isinstance(value, numbers.Real) and v != value):  # (2.5 was taken as 2)
        if model is not None:
            from zebra_gis.errors import ModelError

            raise ModelError(f"model {model} has metadata tta={repr(value)[:40]}, not 1, 2, 4 or 8; fix or remove the "
                             "key (zebra_gis.training.export.set_metadata), or pass tta=")
        raise OptionError(f"tta={repr(value)[:40]} is not supported; use one of 1, 2, 4, 8")
    return v


# (view, inverse view) pairs of an (H, W[, C]) array for test-time augmentation: the identity,
# the flips, the transposes and the two 90° rotations (the eight symmetries of the square).
_FLIPS = (
    (lambda a: a, lambda a: a),
    (lambda a: a[:, ::-1], lambda a: a[:, ::-1]),
    (lambda a: a[::-1, :], lambda a: a[::-1, :]),
    (lambda a: a[::-1, ::-1], lambda a: a[::-1, ::-1]),
    (lambda a: a.swapaxes(0, 1), lambda a: a.swapaxes(0, 1)),
    (lambda a: a.swapaxes(0, 1)[::-1, ::-1], lambda a: a.swapaxes(0, 1)[::-1, ::-1]),
    (lambda a: a[:, ::-1].swapaxes(0, 1), lambda a: a.swapaxes(0, 1)[:, ::-1]),
    (lambda a: a[::-1, :].swapaxes(0, 1), lambda a: a.swapaxes(0, 1)[::-1, :]),
)


class Classifier:
    """The verification classifier: probability that a detection is a pedestrian crossing.

    Parameters
    ----------
    path : path
        ONNX model with zebra_gis metadata (``crop_size_m``, ``input_size``, ``gsd_m``).
    threads : int
        onnxruntime intra-op threads.
    batch_size : int
        Crops per onnxruntime call.
    tta : int, optional
        Test-time augmentation: mean probability over the crop and its symmetries
        (1 = off, 2, 4 or 8 of the square's symmetries). Default: the model's ``tta`` metadata, else 1.

    Raises
    ------
    InputFileNotFoundError
        If ``path`` does not exist.
    ModelError
        If it is not a loadable ONNX model, not a crossing classifier (a detector, say: told by its
        metadata ``task``, ``architecture``, ``classes`` and by its graph's output shape), or its
        metadata lacks keys or holds values it cannot use.
    """

    def __init__(self, path: str | os.PathLike, *, threads: int = 2, batch_size: int = 32,
                 tta: int | None = None) -> None:
        self.model = OnnxModel(path, threads=threads, required=(*_CLS_REQUIRED,), kind="classifier")
        md = self.model.metadata
        self.metadata = md
        self.gsd = self.model.gsd
        self.input_size = self.model.input_size
        name = self.model.path.name
        if md.get("crop_size_m") is None:  # (a detector's metadata carries crop_size_m: null)
            self.crop_size_m = self.input_size * self.gsd
        else:
            self.crop_size_m = _md_number(md, "crop_size_m", 0.0, name, low=0.0)
        self.threshold = _md_number(md, "score_threshold", 0.5, name, low=0.0, high=1.0)
        self.batch_size = max(1, int(batch_size))
        self.tta = _check_tta(md.get("tta", 1), model=name) if tta is None else _check_tta(tta)

    @classmethod
    def from_package(cls, *, threads: int = 2, **kw: Any) -> Classifier:
        """The classifier shipped with zebra_gis (``zebra_gis/models/classifier.onnx``)."""
        return cls(package_model_path("classifier.onnx"), threads=threads, **kw)

    def __repr__(self) -> str:
        return f"Classifier({self.model!r})"

    @property
    def version(self) -> str:
        """Model version from the metadata."""
        return str(self.metadata.get("version", ""))

    def crops(self, image: Chip | np.ndarray, centers_px: np.ndarray, *, gsd: float | None = None) -> np.ndarray:
        """Crops (``(N, S, S, 3)`` uint8 at the model GSD) centred on ``centers_px`` (input pixels)."""
        img, gsd_in, _ = _image_and_gsd(image, gsd)
        small, sx, sy = to_model_resolution(img, gsd_in, self.gsd)
        return extract_crops(small, np.asarray(centers_px, float).reshape(-1, 2) * [sx, sy], self.input_size)

    def predict_crops(self, crops: np.ndarray) -> np.ndarray:
        """Probabilities of ``(N, S, S, 3)`` uint8 crops at the model GSD."""
        crops = np.asarray(crops)
        if len(crops) == 0:
            return np.zeros(0, float)
        if self.tta > 1:
            hwn = np.moveaxis(crops, 0, 2)  # (S, S, N, 3): the views act on the first two axes
            views = [self._predict(np.ascontiguousarray(np.moveaxis(fwd(hwn), 2, 0)))
                     for fwd, _ in _FLIPS[:self.tta]]
            return np.mean(views, axis=0)
        return self._predict(crops)

    def _predict(self, crops: np.ndarray) -> np.ndarray:
        out = []
        for k in range(0, len(crops), self.batch_size):
            b = crops[k:k + self.batch_size].transpose(0, 3, 1, 2).astype(np.float32)
            out.append(np.asarray(self.model.run(b)).reshape(-1))
        return np.concatenate(out).astype(float)

    def classify(self, image: Chip | np.ndarray, detections: list[Detection] | np.ndarray, *,
                 gsd: float | None = None) -> np.ndarray:
        """Probability (0–1) per detection (or per ``(x, y)`` centre) that it is a crossing."""
        if len(detections) == 0:
            return np.zeros(0, float)
        if isinstance(detections[0], Detection):
            centers = np.array([d.center_px for d in detections], float)
        else:
            centers = np.asarray(detections, float).reshape(-1, 2)
        return self.predict_crops(self.crops(image, centers, gsd=gsd))


_CLS_REQUIRED = ("input_size", "gsd_m", "normalisation", "classes", "version", "architecture", "crop_size_m")


def extract_crops(image: np.ndarray, centers: np.ndarray, size: int) -> np.ndarray:
    """``(N, size, size, 3)`` crops of ``image`` centred on ``centers`` (corner-convention pixel
    coordinates, sub-pixel; borders reflected)."""
    out = np.empty((len(centers), size, size, 3), np.uint8)
    half = size / 2.0
    for i, (cx, cy) in enumerate(centers):
        m = np.array([[1.0, 0.0, half - cx], [0.0, 1.0, half - cy]], np.float64)
        out[i] = cv2.warpAffine(image, m, (size, size), flags=cv2.INTER_LINEAR,
                                borderMode=cv2.BORDER_REFLECT_101)
    return out


# ----------------------------------------------------------------------------------------------
# GeoDataFrame / GeoJSON outputs


def load_models(detector: Detector | str | os.PathLike | None = None,
                classifier: Classifier | str | os.PathLike | bool | None = None, *,
                threads: int = 2, tta: int | None = None) -> tuple[Detector, Classifier | None]:
    """The detector and classifier to run: given objects as they are, paths loaded, ``None`` = shipped.

    ``classifier=False`` gives ``None`` (no classifier), ``classifier=True`` the shipped one. ``tta``
    (1, 2, 4 or 8) sets the test-time augmentation views of the models loaded here (default: their
    metadata); objects keep theirs.

    Parameters
    ----------
    detector : Detector or str or os.PathLike, optional
        A loaded :class:`Detector` (used as it is), a path to a detector ``.onnx``, or ``None`` for
        the shipped ``detector.onnx``.
    classifier : Classifier or str or os.PathLike or bool, optional
        A loaded :class:`Classifier` (used as it is), a path to a classifier ``.onnx``, ``None`` or
        ``True`` for the shipped ``classifier.onnx``, ``False`` for no classifier.
    threads : int, keyword-only
        onnxruntime intra-op threads of the models loaded here.
    tta : int, optional, keyword-only
        Test-time augmentation views (1, 2, 4 or 8) of the models loaded here; ``None``: each
        model's ``tta`` metadata, else 1.

    Returns
    -------
    detector : Detector
        The detector.
    classifier : Classifier or None
        The classifier, or ``None`` with ``classifier=False``.

    Raises
    ------
    ModelError
        If a path is not a model of its kind (a classifier .onnx as ``detector``, or the reverse),
        or a :class:`Classifier` object is given as ``detector`` (or a :class:`Detector` as
        ``classifier``).
    OptionError
        If an argument is neither a model object, a path, nor None (or a bool for ``classifier``).
    """
    from zebra_gis.errors import ModelError

    if isinstance(detector, Classifier):
        raise ModelError(f"{detector!r} is a crossing classifier, not a detector; pass it as classifier= "
                         "(--classifier) and a Detector or detector .onnx as detector=")
    if isinstance(classifier, Detector):
        raise ModelError(f"{classifier!r} is a crossing detector, not a classifier; pass it as detector= "
                         "(--detector) and a Classifier or classifier .onnx as classifier=")
    for arg, value in (("detector", detector), ("classifier", classifier)):
        ok = (value is None or isinstance(value, (str, os.PathLike, Detector, Classifier))
              or (arg == "classifier" and isinstance(value, bool)))
        if not ok:
            raise OptionError(f"{arg}={value!r} is not a model: give a path to an .onnx file, a "
                              f"{arg.capitalize()} object, or None for the shipped one")
    if classifier is True:
        classifier = None
    kw: dict[str, Any] = {"threads": threads, "tta": tta}
    det = detector if isinstance(detector, Detector) else (
        Detector(detector, **kw) if detector is not None else Detector.from_package(**kw))
    if classifier is False:
        return det, None
    cls = classifier if isinstance(classifier, Classifier) else (
        Classifier(classifier, **kw) if classifier is not None else Classifier.from_package(**kw))
    return det, cls


def detections_to_geodataframe(dets: list[Detection], chip: Chip, *, classifier_scores: Any = None):
    """Detections of one chip as a GeoDataFrame (footprints in ``chip.crs``).

    Columns: ``chip_id``, ``score``, ``cls_score`` (when given), ``center_x``, ``center_y``,
    ``area_m2``, ``geometry``.

    Parameters
    ----------
    dets : list of Detection
        Detections in pixel coordinates of ``chip``; a detection's ``polygon_world``, when set,
        is used as its footprint, else ``polygon_px`` is mapped through ``chip``'s transform.
    chip : Chip
        The chip the detections were made on (``id``, ``crs``, pixel-to-world transform).
    classifier_scores : array_like of float, optional, keyword-only
        Classifier probability per detection (same order as ``dets``), written as ``cls_score``;
        ``None``: no ``cls_score`` column.

    Returns
    -------
    geopandas.GeoDataFrame
        One row per detection (empty, with the same columns, when there are none), CRS
        ``chip.crs``; ``center_x`` / ``center_y`` are the footprint centre in that CRS.
    """
    import geopandas as gpd

    rows = []
    for k, d in enumerate(dets):
        pw = d.polygon_world
        if pw is None:
            wx, wy = chip.pixel_to_world(d.polygon_px[:, 0], d.polygon_px[:, 1])
            pw = np.column_stack([wx, wy])
        cx, cy = chip.pixel_to_world(*d.center_px)
        row = {"chip_id": chip.id, "score": float(d.score), "center_x": float(cx), "center_y": float(cy),
               "area_m2": float(d.area_m2), "geometry": Polygon(pw)}
        if classifier_scores is not None:
            row["cls_score"] = float(np.asarray(classifier_scores)[k])
        rows.append(row)
    cols = ["chip_id", "score", "center_x", "center_y", "area_m2", "geometry"]
    if classifier_scores is not None:
        cols.insert(2, "cls_score")
    if not rows:
        return gpd.GeoDataFrame({c: [] for c in cols}, geometry="geometry", crs=chip.crs)
    return gpd.GeoDataFrame(rows, columns=cols, geometry="geometry", crs=chip.crs)


def cut_by_border(detections: list[Detection], width: int, height: int, *, gsd: float,
                  tol_m: float = BORDER_CUT_M, offset_px: tuple[float, float] = (0.0, 0.0)) -> np.ndarray:
    """Which detections the image border cuts: footprint within ``tol_m`` of an image edge.

    The verification classifier judges a crop centred on the detection with the border
    mirrored (``BORDER_REFLECT_101``); for a crossing cut by the border that crop shows a
    mirror image of the visible part, not the crossing's surroundings, and the classifier
    rejects true crossings there (on every third Poznań training tile it vetoed 3 crossings
    and no false positive). Callers keep such detections whatever the classifier says, unless
    asked otherwise (``classify_border_cuts``).

    Parameters
    ----------
    detections : list of Detection
        Detections in pixel coordinates of the image.
    width, height : int
        Image size in pixels (of the whole raster when ``offset_px`` is given).
    gsd : float
        Metres per pixel of the image.
    tol_m : float
        Distance to the border, in metres, at which a footprint counts as cut.
    offset_px : tuple of float
        Column and row of the detections' image inside a larger raster of ``width × height``
        (a window read from it): only that raster's border cuts.

    Returns
    -------
    numpy.ndarray
        Boolean, one per detection.
    """
    tol = float(tol_m) / float(gsd)
    out = np.zeros(len(detections), bool)
    for i, d in enumerate(detections):
        x, y = d.polygon_px[:, 0] + offset_px[0], d.polygon_px[:, 1] + offset_px[1]
        out[i] = min(x.min(), y.min(), width - x.max(), height - y.max()) <= tol
    return out


def classifier_verdicts(probs: np.ndarray, detections: list[Detection], width: int, height: int, *,
                        gsd: float, threshold: float, classify_border_cuts: bool = False,
                        offset_px: tuple[float, float] = (0.0, 0.0)) -> tuple[np.ndarray, np.ndarray]:
    """Which detections pass the classifier check, and which the image border cuts.

    A detection passes when its classifier probability is ≥ ``threshold``, or when the border
    cuts it (:func:`cut_by_border`; the classifier cannot judge those) unless
    ``classify_border_cuts``. The one rule of ``detect-image`` and ``evaluate``.

    Parameters
    ----------
    probs : numpy.ndarray
        Classifier probability per detection.
    detections : list of Detection
        The detections, in pixel coordinates of the image.
    width, height, gsd, offset_px
        As in :func:`cut_by_border`.
    threshold : float
        Classifier probability needed.
    classify_border_cuts : bool
        Let the classifier reject border-cut detections too.

    Returns
    -------
    (numpy.ndarray, numpy.ndarray)
        Boolean ``passed`` and ``cut``, one per detection.
    """
    cut = cut_by_border(detections, width, height, gsd=gsd, offset_px=offset_px)
    passed = np.asarray(probs, float).reshape(-1) >= threshold
    if not classify_border_cuts:
        passed |= cut
    return passed, cut


def _angle(v: float) -> float | None:
    # rounded first: 179.9996 rounds to 180.0, which the modulo then makes 0.0 (inside [0, 180))
    return None if v is None or not math.isfinite(v) else float(round(round(v, 3) % 180.0, 3)) + 0.0


def _skew(stripe: float, crossing: float) -> float | None:
    """The walking direction minus the stripes' perpendicular, degrees in ``(-90, 90]`` (image frame)."""
    if stripe is None or crossing is None or not (math.isfinite(stripe) and math.isfinite(crossing)):
        return None
    # rounded first, as _angle: -89.9996 rounded after folding was -90.0, outside the range
    d = round((crossing - stripe - 90.0) % 180.0, 3) % 180.0
    return float(round(d - 180.0 if d > 90.0 else d, 3)) + 0.0  # (+ 0.0: never -0.0)


def detect_image(
    path_or_array: str | os.PathLike | np.ndarray,
    *,
    gsd: float | None = None,
    detector: Detector | str | os.PathLike | None = None,
    classifier: Classifier | str | os.PathLike | None = None,
    score_threshold: float | None = None,
    cls_threshold: float | None = None,
    threads: int = 2,
    tta: int | None = None,
    orientation_method: str = "default",
    classify_border_cuts: bool = False,
) -> dict:
    """Detect, verify and orient crossings in one image; GeoJSON FeatureCollection in pixels.

    Parameters
    ----------
    path_or_array : path or numpy.ndarray
        JPEG/PNG (OpenCV) or any raster rasterio reads, or an RGB ``uint8`` array.
    gsd : float, optional
        Metres per pixel; required unless the raster is georeferenced north-up (then its ground
        resolution at the image centre is used, see :func:`read_image`).
    detector, classifier : model object or path, optional
        Default: the shipped models.
    score_threshold : float, optional
        Detector score threshold (the model's by default).
    cls_threshold : float, optional
        ``verified`` = classifier probability ≥ this (the classifier model's by default, 0.5).
    threads : int
        onnxruntime threads.
    tta : int, optional
        Test-time augmentation views (1, 2, 4, 8) of the models loaded here (default: metadata).
    orientation_method : {"default", "linescan"}
        Passed to :func:`zebra_gis.orientation.estimate_orientation`; another name raises
        :class:`~zebra_gis.errors.OptionError` before the models load.
    classify_border_cuts : bool
        Let the classifier reject crossings cut by the image border too. By default those are
        ``verified`` whatever their ``classifier_score`` (see :func:`cut_by_border`).

    Returns
    -------
    dict
        ``{"type": "FeatureCollection", "features": [...], "properties": {...}}``: one Polygon
        per crossing, coordinates in pixels of the input image (x right, y down, origin at the
        image's top-left corner), closed ring of four corners with a positive signed area
        (counter-clockwise by the numbers), corners beyond the border moved onto it; properties
        ``score``, ``classifier_score``, ``verified``, ``stripe_angle_deg``, ``crossing_angle_deg``
        (image frame, degrees clockwise from image-up in [0, 180), ``null`` when not measurable;
        the walking direction is the stripes' perpendicular, or the painted band's direction where
        a diagonal crossing's skew was measured), ``skew_deg`` (``crossing_angle_deg`` minus the
        stripes' perpendicular, in (-90, 90]; 0 on an ordinary crossing),
        ``orientation_confidence``, ``band_measured`` (the walking direction checked against the
        painted band, see :class:`~zebra_gis.orientation.OrientationResult`), ``center_x``,
        ``center_y``, ``area_m2`` and ``cut_by_border``; ``verified`` = ``classifier_score ≥ cls_threshold``, or
        ``cut_by_border`` unless ``classify_border_cuts``.
    """
    from zebra_gis.orientation import check_method, estimate_orientation

    source = None
    if classifier is False:  # load_models' "no classifier": this format has classifier_score and verified
        raise OptionError("detect_image needs a classifier (each feature has classifier_score and verified); give "
                          "classifier=None for the shipped one, or a classifier .onnx")
    # the cheap checks before the models load
    check_method(orientation_method)  # (the loop below turns an orientation's errors into no angle)
    if gsd is not None:
        gsd = float(check_number("gsd", gsd, low=0, low_open=True, example="0.1 (10 cm per pixel)"))
    if isinstance(path_or_array, str | os.PathLike):
        _existing_image(path_or_array)
    elif gsd is None:
        raise OptionError("gsd (metres per pixel) is required for an array")
    det, cls = load_models(detector, classifier, threads=threads, tta=tta)
    assert cls is not None
    if isinstance(path_or_array, str | os.PathLike):
        # the models first: an image too large at the detector's GSD is refused before it is decoded
        img, info = read_image(path_or_array, gsd=gsd, model_gsd=det.gsd)
        source = str(path_or_array)
        if gsd is None:
            gsd = info.get("gsd")
            if gsd is not None:
                log.info("using the raster's own GSD: %s", info.get("gsd_source", f"{gsd:.4f} m/px"))
        if gsd is None:
            raise ImageryError(info.get("gsd_problem") or (
                f"{Path(path_or_array).name} has no metric georeference; pass --gsd (metres per pixel)"))
    else:
        img = _as_rgb(path_or_array)
    assert gsd is not None  # an array's is required above; a file's is its own or raised on
    from zebra_gis.pipeline import coarse_imagery_warning

    coarse = coarse_imagery_warning(gsd, what="image")
    if coarse:  # as `zebra-gis detect` warns (and the image is upsampled for the model)
        log.warning("%s (the image is upsampled %.0fx a side for the detector)", coarse, gsd / det.gsd)
    cthr = cls.threshold if cls_threshold is None else float(cls_threshold)
    dets = det.detect_chip(img, gsd=gsd, score_threshold=score_threshold)
    probs = cls.classify(img, dets, gsd=gsd) if dets else np.zeros(0)
    h, w = img.shape[:2]
    verified, cut = classifier_verdicts(probs, dets, w, h, gsd=gsd, threshold=cthr,
                                        classify_border_cuts=classify_border_cuts)
    feats = []
    for k, (d, p) in enumerate(zip(dets, probs, strict=True)):
        poly = d.polygon_px.copy()
        poly[:, 0] = np.clip(poly[:, 0], 0, w)
        poly[:, 1] = np.clip(poly[:, 1], 0, h)
        try:
            o = estimate_orientation(img, gsd=gsd, center=d.center_px, footprint=Polygon(d.polygon_px),
                                     method=orientation_method)
            sa, ca, oc = o.stripe_angle_deg, o.crossing_angle_deg, float(o.confidence)
            bm = bool(o.band_measured)
        except (ValueError, RuntimeError) as exc:  # orientation could not be measured
            log.debug("orientation failed for detection %d: %s", k, exc)
            sa = ca = float("nan")
            oc = 0.0
            bm = False
        ring = [[round(float(x), 3), round(float(y), 3)] for x, y in poly]
        if not Polygon(ring).exterior.is_ccw:
            ring = ring[::-1]  # positive signed area of the coordinates (the right-hand rule of RFC 7946)
        ring.append(ring[0])
        feats.append({
            "type": "Feature",
            "id": k,
            "geometry": {"type": "Polygon", "coordinates": [ring]},
            "properties": {
                "score": round(float(d.score), 4),
                "classifier_score": round(float(p), 4),
                "verified": bool(verified[k]),
                "stripe_angle_deg": _angle(sa),
                "crossing_angle_deg": _angle(ca),
                "skew_deg": _skew(sa, ca),
                "orientation_confidence": round(oc, 3) if math.isfinite(oc) else 0.0,
                "band_measured": bm,
                "center_x": round(float(d.center_px[0]), 3),
                "center_y": round(float(d.center_px[1]), 3),
                "area_m2": round(float(d.area_m2), 2),
                "cut_by_border": bool(cut[k]),
            },
        })
    return {
        "type": "FeatureCollection",
        "properties": {
            "format": DETECT_IMAGE_FORMAT,
            "coordinates": "pixels of the input image: x right, y down, origin at the top-left corner",
            "angles": "image frame, degrees clockwise from image-up, [0, 180)",
            "image": source,
            "width": int(w),
            "height": int(h),
            "gsd_m": float(gsd),
            "score_threshold": float(det.score_threshold if score_threshold is None else score_threshold),
            "cls_threshold": cthr,
            "classify_border_cuts": bool(classify_border_cuts),
            "detector_version": str(det.metadata.get("version", "")),
            "classifier_version": str(cls.metadata.get("version", "")),
        },
        "features": feats,
    }


def write_geojson(fc: dict, path: str | os.PathLike) -> None:
    """Write a FeatureCollection atomically."""
    from zebra_gis.export.atomic import write_atomically

    write_atomically(path, lambda t: t.write_text(json.dumps(fc, indent=1)))

