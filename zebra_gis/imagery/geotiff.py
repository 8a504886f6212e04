"""GeoTIFF / COG imagery: open any rasterio-readable raster, cut metric chips, write GeoTIFFs.

:func:`open_imagery` returns a :class:`GeoTiffSource` (an :class:`~zebra_gis.imagery.source.
ImagerySource`). :meth:`GeoTiffSource.read_chip` reads only the window of the file under the chip
(at a suitable overview level) and warps it into an exact north-up grid in the requested metric
CRS. :func:`write_geotiff` writes tiled Cloud-Optimised GeoTIFFs atomically.
"""

from __future__ import annotations

import functools
import logging
import math
import os
import re
import uuid
import warnings
import weakref
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any, cast

import numpy as np
import rasterio
import rasterio.errors
import rasterio.warp
from affine import Affine
from pyproj import CRS
from rasterio._err import CPLE_BaseError
from rasterio.enums import ColorInterp, Resampling
from rasterio.windows import Window

from zebra_gis.errors import (
    CRSError,
    ImageryError,
    InputFileNotFoundError,
    NoGeoreferenceError,
    OptionError,
    OutputError,
    ZebraGisError,
    exception_summary,
)
from zebra_gis.geo import datum_may_need_grid, datum_shift_problem, transformer
from zebra_gis.imagery.chip import Chip
from zebra_gis.imagery.source import ImagerySource

__all__ = [
    "GeoTiffSource",
    "open_imagery",
    "chip_transform",
    "chip_footprint",
    "source_window",
    "write_geotiff",
    "ground_pixel_size",
    "has_valid_pixels",
    "dataset_mask",
    "unused_alpha_band",
    "alpha_not_mask_share",
    "ALPHA_NOT_MASK_SHARE",
    "rgb_bands",
    "read_bands",
    "is_paletted",
    "sidecar_crs",
    "with_crs_vrt",
    "vrt_gap_mask",
    "uint8_stretch",
    "uint8_band_stretch",
    "percentile_stretch",
    "to_uint8",
    "pixel_or_ground_size",
    "GROUND_SCALE_TOLERANCE",
]

log = logging.getLogger(__name__)

_EDGE_PTS = 16  # points per chip edge when transforming footprints between CRSs
_COMPRESS = {"deflate", "jpeg", "lzw", "zstd", "webp", "packbits", "none"}


def chip_transform(center: tuple[float, float], *, size_px: int, gsd: float) -> Affine:
    """North-up affine transform of a square chip of ``size_px`` pixels centred on ``center``.

    The chip origin (top-left corner) is ``(cx - size_px*gsd/2, cy + size_px*gsd/2)``.

    Parameters
    ----------
    center : (float, float)
        Chip centre ``(x, y)`` in the chip's (metric) CRS.
    size_px : int, keyword-only
        Chip side in pixels.
    gsd : float, keyword-only
        Pixel size in CRS units (metres per pixel for a metric CRS).

    Returns
    -------
    affine.Affine
        Pixel -> CRS transform.
    """
    cx, cy = float(center[0]), float(center[1])
    half = size_px * gsd / 2.0
    return Affine(gsd, 0.0, cx - half, 0.0, -gsd, cy + half)


def chip_footprint(
    center: tuple[float, float], size_m: float, *, n: int = _EDGE_PTS
) -> tuple[np.ndarray, np.ndarray]:
    """Densified outline ``(xs, ys)`` of a square chip footprint (closed ring not repeated).

    Parameters
    ----------
    center : (float, float)
        Chip centre ``(x, y)`` in the chip's (metric) CRS.
    size_m : float
        Chip side in CRS units (metres).
    n : int, keyword-only
        Points per edge (default 16), so that the outline bends when transformed to another CRS.

    Returns
    -------
    (numpy.ndarray, numpy.ndarray)
        ``xs`` and ``ys``, ``4 * n`` points each, clockwise from the top-left corner.
    """
    cx, cy = float(center[0]), float(center[1])
    h = size_m / 2.0
    t = np.linspace(-h, h, n, endpoint=False)
    xs = np.concatenate([cx + t, np.full(n, cx + h), cx - t, np.full(n, cx - h)])
    ys = np.concatenate([np.full(n, cy + h), cy - t, np.full(n, cy - h), cy + t])
    return xs, ys


def source_window(
    xs: np.ndarray,
    ys: np.ndarray,
    src_transform: Affine,
    *,
    margin_px: int = 2,
) -> Window:
    """Pixel window (unclipped, integer) of a raster covering points ``xs, ys`` in its CRS.

    Works for rotated transforms too (the window is the pixel-space bounding box), and adds
    ``margin_px`` pixels on every side for the resampling kernel.

    Parameters
    ----------
    xs, ys : numpy.ndarray
        Point coordinates in the raster's CRS (e.g. a :func:`chip_footprint` transformed into it);
        NaNs are ignored.
    src_transform : affine.Affine
        The raster's pixel -> CRS transform.
    margin_px : int, keyword-only
        Pixels added on every side (default 2).

    Returns
    -------
    rasterio.windows.Window
        Integer offsets and size; it may extend past the raster (negative offsets included).
    """
    inv = ~src_transform
    cols = inv.a * xs + inv.b * ys + inv.c
    rows = inv.d * xs + inv.e * ys + inv.f
    c0 = math.floor(float(np.nanmin(cols))) - margin_px
    r0 = math.floor(float(np.nanmin(rows))) - margin_px
    c1 = math.ceil(float(np.nanmax(cols))) + margin_px
    r1 = math.ceil(float(np.nanmax(rows))) + margin_px
    return Window(c0, r0, c1 - c0, r1 - r0)


def _clip_window(win: Window, width: int, height: int) -> Window | None:
    c0 = max(int(win.col_off), 0)
    r0 = max(int(win.row_off), 0)
    c1 = min(int(win.col_off + win.width), width)
    r1 = min(int(win.row_off + win.height), height)
    if c1 <= c0 or r1 <= r0:
        return None
    return Window(c0, r0, c1 - c0, r1 - r0)


def _to_pyproj(crs: Any) -> CRS:
    if isinstance(crs, CRS):
        return crs
    if hasattr(crs, "to_wkt"):
        return CRS.from_wkt(crs.to_wkt())
    return CRS.from_user_input(crs)


#: Relative difference between a projected pixel size and its ground size above which the ground
#: size is used (:meth:`GeoTiffSource.native_gsd_m`, :func:`zebra_gis.detect.read_image`). 1 %:
#: UTM's scale factor (0.9996 at the central meridian, about 1.001 at a zone's edge) and other
#: national grids stay at their pixel size — the pipeline treats their metres as ground metres —
#: while Web Mercator (1/cos(lat): 1.52 at Paris) is corrected.
GROUND_SCALE_TOLERANCE = 0.01


def has_valid_pixels(ds: Any) -> bool:
    """False when an open rasterio dataset with a nodata value, a dataset mask or an alpha band has
    no valid pixel at all; True otherwise (also without any of those). The mask is looked at on a
    copy of at most about 2048 px a side: enough to see "all nodata", cheap on large rasters.

    Parameters
    ----------
    ds : rasterio.io.DatasetReader
        An open dataset.

    Returns
    -------
    bool
    """
    if not declares_mask(ds):
        return True
    step = max(1, max(ds.width, ds.height) // 2048)
    return bool(dataset_mask(ds, out_shape=(max(1, ds.height // step), max(1, ds.width // step))).any())


def declares_mask(ds: Any) -> bool:
    """True when an open rasterio dataset has a nodata value, a dataset mask or an alpha band."""
    from rasterio.enums import MaskFlags

    return (ds.nodata is not None or ds.count == 4 or ColorInterp.alpha in ds.colorinterp
            or any(f & MaskFlags.per_dataset for f in ds.mask_flag_enums[0]))


def unused_alpha_band(ds: Any) -> int | None:
    """The 1-based number of an alpha band that GDAL does not use as the dataset's mask, or None.

    GDAL takes transparency from an alpha band only when it is the last of two (gray + alpha) or
    of four (RGBA) bands; the alpha of RGB + NIR + alpha (five bands) or of any other layout is
    an ordinary band to it, and ``dataset_mask`` says every pixel is valid.

    Parameters
    ----------
    ds : rasterio.io.DatasetReader
        An open dataset.

    Returns
    -------
    int or None
        The band whose colour interpretation is alpha, when GDAL's mask of band 1 is not an alpha.
    """
    from rasterio.enums import MaskFlags

    ci = list(ds.colorinterp)
    if ColorInterp.alpha not in ci or any(f & MaskFlags.alpha for f in ds.mask_flag_enums[0]):
        return None
    return ci.index(ColorInterp.alpha) + 1


#: Share of an RGBA raster's alpha pixels that are neither 0 nor the full value above which the
#: alpha is read as a data band, not as transparency (:func:`alpha_not_mask_share`): an NIR band
#: that GDAL's defaults marked alpha has 98 % such pixels on the sample; a feathered or
#: anti-aliased alpha a few per cent, on its edges.
ALPHA_NOT_MASK_SHARE = 0.5

_ALPHA_SHARE_CACHE: weakref.WeakKeyDictionary[Any, float | None] = weakref.WeakKeyDictionary()
_ALPHA_WARNED: set[str] = set()


def alpha_not_mask_share(ds: Any, name: str = "") -> float | None:
    """Of an RGBA raster whose fourth band GDAL takes as its alpha mask, the share of that band's
    pixels that are neither 0 nor full (255 for uint8) when it is over :data:`ALPHA_NOT_MASK_SHARE`
    (then it is no transparency mask but a data band: a uint8 RGB + NIR GeoTIFF written with GDAL's
    defaults, ``PHOTOMETRIC=RGB`` with an extra sample, has its NIR marked alpha), else None.

    Such a band is read as data: every pixel is valid (:func:`dataset_mask`), with a warning once per
    raster naming the fix. Looked at on a copy of at most about 1024 px a side (from its overviews;
    a raster over :data:`STRETCH_WHOLE_MAX_PX` px without them: 144 windows of 32 px spread over
    it, each in one tile); cached per dataset.

    Parameters
    ----------
    ds : rasterio.io.DatasetReader
        An open dataset.
    name : str
        How the warning names the raster (its file name by default).

    Returns
    -------
    float or None
        The share, or None for an alpha that is a mask (or no alpha GDAL uses).
    """
    from rasterio.enums import MaskFlags

    try:
        return _ALPHA_SHARE_CACHE[ds]
    except (KeyError, TypeError):
        pass
    share: float | None = None
    ci = list(ds.colorinterp)
    if (ds.count == 4 and ci[3] == ColorInterp.alpha and np.dtype(ds.dtypes[3]).kind == "u"
            and any(f & MaskFlags.alpha for f in ds.mask_flag_enums[0])):
        if max(ds.width, ds.height) > STRETCH_WHOLE_MAX_PX and not ds.overviews(4):
            # (a decimated read of a file without overviews decompresses every tile: 3.2 s for a
            # 16,384 px RGBA GeoTIFF) 144 windows of 32 px, each in one tile
            a = np.concatenate([ds.read(4, window=w).ravel() for w in _sample_windows(ds, n=12, in_blocks=True)])
        else:
            step = max(1, max(ds.width, ds.height) // 1024)
            a = ds.read(4, out_shape=(max(1, ds.height // step), max(1, ds.width // step)),
                        resampling=Resampling.nearest)
        full = np.iinfo(a.dtype).max
        s = float(((a > 0) & (a < full) & (a != 255)).mean())
        if s > ALPHA_NOT_MASK_SHARE:
            share = s
            label = name or Path(str(ds.name)).name
            if str(ds.name) not in _ALPHA_WARNED:  # once per file
                _ALPHA_WARNED.add(str(ds.name))
                log.warning("%s: band 4 is marked alpha, but %.0f %% of its pixels are neither 0 nor %d, so it is not "
                            "a transparency mask (an NIR band written with GDAL's defaults, PHOTOMETRIC=RGB?): it is "
                            "read as a data band and every pixel as valid; mark it so (gdal_edit.py -colorinterp_4 "
                            "undefined %s), or make a real alpha of 0 and %d", label, 100 * s, full,
                            Path(str(ds.name)).name, full)
    try:
        _ALPHA_SHARE_CACHE[ds] = share
    except TypeError:
        pass
    return share


def dataset_mask(ds: Any, *, window: Any = None, out_shape: tuple[int, ...] | None = None,
                 resampling: Resampling = Resampling.nearest) -> np.ndarray:
    """``uint8`` ``(H, W)`` mask of an open dataset, 0 where there is no data: ``ds.dataset_mask``
    (nodata, a mask band, an alpha GDAL uses), and 0 also where an alpha band GDAL does not use
    (:func:`unused_alpha_band`: RGB + NIR + alpha) is 0.

    Parameters
    ----------
    ds : rasterio.io.DatasetReader
        An open dataset.
    window : rasterio.windows.Window, optional
        The part to read (the whole dataset by default).
    out_shape : tuple of int, optional
        Decimated ``(H, W)`` (its last two items) to read it at.
    resampling : rasterio.enums.Resampling
        Resampling of a decimated read (nearest by default).

    Returns
    -------
    numpy.ndarray
        ``uint8``, 0 (no data) or positive (data).
    """
    kw: dict[str, Any] = {"window": window, "resampling": resampling}
    if out_shape is not None:
        kw["out_shape"] = tuple(out_shape[-2:])
    mask = ds.dataset_mask(**kw)
    if alpha_not_mask_share(ds) is not None:  # an NIR band marked alpha: no mask
        return np.full_like(mask, 255)
    keep = _unused_alpha_keep(ds, **kw)
    return mask if keep is None else np.where(keep, mask, 0).astype(np.uint8)


def _unused_alpha_keep(ds: Any, **read_kw: Any) -> np.ndarray | None:
    """Boolean ``(H, W)``: True where the alpha band GDAL does not use (:func:`unused_alpha_band`)
    is positive, read as ``ds.read(band, **read_kw)`` (of an ``out_shape``, its last two items);
    None without such a band."""
    alpha = unused_alpha_band(ds)
    if alpha is None:
        return None
    if read_kw.get("out_shape") is not None:
        read_kw["out_shape"] = tuple(read_kw["out_shape"][-2:])
    return ds.read(alpha, **read_kw) > 0


def _valid_values(ds: Any, bands: list[int], **read_kw: Any) -> np.ndarray:
    """The values of ``bands`` (``ds.read(bands, **read_kw)``) at pixels with data, flattened:
    GDAL's per-band masks and an alpha band it does not use (:func:`unused_alpha_band`)."""
    arr = ds.read(bands, masked=alpha_not_mask_share(ds) is None, **read_kw)
    keep = _unused_alpha_keep(ds, **read_kw)
    if keep is not None:
        arr = np.ma.masked_array(arr, mask=np.ma.getmaskarray(arr) | ~keep[None])
    return arr.compressed() if np.ma.isMaskedArray(arr) else arr.ravel()


def valid_pixels(ds: Any, window: Any = None) -> np.ndarray | None:
    """Boolean ``(H, W)`` mask of the valid pixels of ``window`` (the whole dataset by default): not
    nodata, not masked, not transparent (an alpha band wherever it is, :func:`dataset_mask`);
    ``None`` when the dataset declares none of those (every pixel valid). :class:`GeoTiffSource`
    chips, ``read_image`` and the scene evaluation blank the invalid ones (0)."""
    if not declares_mask(ds):
        return None
    return dataset_mask(ds, window=window) > 0


def rgb_bands(ds: Any, name: str = "") -> list[int]:
    """The 1-based band numbers read as red, green and blue from an open rasterio dataset.

    The bands whose colour interpretation is red, green and blue (in that order, wherever they
    are: a BGR or an NIR-first file), else bands 1–3 (with a warning when a raster of four or more
    bands says nothing: its first three may not be red, green, blue); a one- or two-band raster is
    band 1 three times: gray, or a paletted raster's colours (:func:`read_bands` expands them).

    Parameters
    ----------
    ds : rasterio.io.DatasetReader
        An open dataset.
    name : str
        How the messages name the raster (e.g. its file name).

    Returns
    -------
    list of int
        Three band numbers ``[red, green, blue]``.

    Raises
    ------
    ImageryError
        The dataset has no band.
    """
    if ds.count == 0:
        raise ImageryError(f"{name!r} has no raster bands; re-export it as an RGB GeoTIFF")
    ci = list(ds.colorinterp)
    if ds.count >= 3:
        try:
            return [ci.index(ColorInterp.red) + 1, ci.index(ColorInterp.green) + 1,
                    ci.index(ColorInterp.blue) + 1]
        except ValueError:
            if ds.count >= 4 and ColorInterp.alpha not in ci:
                log.warning("%s has %d bands and none is marked red, green or blue: bands 1-3 are read as "
                            "red, green, blue (an NIR band first would spoil the colours); set the colour "
                            "interpretation (gdal_edit.py -colorinterp_1 red ...) if they are not",
                            name, ds.count)
            return [1, 2, 3]
    if is_paletted(ds):
        log.info("%s is a paletted raster: its colour table gives red, green and blue", name)
    return [1, 1, 1]


def sidecar_crs(path: str | os.PathLike) -> CRS | None:
    """The CRS in a ``.prj`` file beside a raster (ESRI's companion of a world file), or None.

    GDAL takes a TIFF's or JPEG's georeference from a world file (``.tfw``, ``.jgw``) but not its
    CRS from the ``.prj`` beside it; an orthophoto delivered as TIFF + TFW + PRJ then has a
    geotransform and no CRS.

    Parameters
    ----------
    path : path
        The raster; ``x.prj``, ``x.PRJ`` and ``x.tif.prj`` beside ``x.tif`` are looked for, in
        that order.

    Returns
    -------
    pyproj.CRS or None
        None when there is no such file.

    Raises
    ------
    NoGeoreferenceError
        The ``.prj`` is empty or holds no CRS that pyproj can read.
    """
    p = Path(path)
    for prj in (p.with_suffix(".prj"), p.with_suffix(".PRJ"), p.with_name(p.name + ".prj")):
        if prj.is_file():
            text = prj.read_text(encoding="utf-8-sig", errors="replace").strip()  # a BOM (Windows tools)
            try:
                if not text:
                    raise ValueError("empty")
                return CRS.from_user_input(text)
            except Exception:  # pyproj's CRSError
                raise NoGeoreferenceError(
                    f"{prj.name} beside {p.name} holds no CRS (WKT) that can be read; fix it, or give the raster "
                    "its CRS (gdal_translate -a_srs EPSG:XXXX in.tif out.tif)"
                ) from None
    return None


_CONNECTION_PREFIX = re.compile(r"^([A-Za-z][A-Za-z0-9_]+):(?!//)")


def is_gdal_connection(path: str | os.PathLike) -> bool:
    """Whether ``path`` is a GDAL connection string naming one of its drivers, e.g.
    ``GPKG:/data/ortho.gpkg:tiles`` (a raster table of a GeoPackage, as QGIS hands it over) or
    ``NETCDF:"f.nc":band``; not a Windows drive (``C:``) nor a file name holding a colon."""
    m = _CONNECTION_PREFIX.match(str(path))
    return m is not None and m.group(1).upper() in _gdal_driver_names()


@functools.lru_cache(maxsize=1)
def _gdal_driver_names() -> frozenset[str]:
    with rasterio.Env() as env:
        return frozenset(name.upper() for name in env.drivers())


#: Source names in a VRT that GDAL reads over the network.
_REMOTE_SOURCE = re.compile(r"(?:/vsi(?:curl|curl_streaming|s3|gs|az|adls|oss|swift|webhdfs|hdfs)(?:_streaming)?/"
                            r"[^<\"'\s]*|(?:https?|ftp)://[^<\"'\s]+)", re.IGNORECASE)


def _vrt_source_names(path: str | os.PathLike) -> list[tuple[str, Path]] | None:
    """The ``SourceFilename`` elements of a VRT file (its first 16 MB): each name as given
    (unescaped) and the path GDAL reads it from (beside the VRT when ``relativeToVRT="1"``, else
    from the current folder); None for an unreadable file."""
    import html

    try:
        with open(path, "rb") as fh:
            text = fh.read(16 * 1024 * 1024).decode("utf-8", "replace")
    except OSError:
        return None
    out: list[tuple[str, Path]] = []
    for m in re.finditer(r"<SourceFilename([^>]*)>([^<]*)</SourceFilename>", text):
        ref = html.unescape(m.group(2).strip())
        relative = 'relativeToVRT="1"' in m.group(1).replace("'", '"')
        out.append((ref, Path(path).parent / ref if relative else Path(ref)))
    return out


def vrt_remote_sources(path: str | os.PathLike, *, _depth: int = 0) -> list[str]:
    """The network sources a VRT file reads (its ``SourceFilename`` elements naming
    ``/vsicurl/``, ``/vsis3/``..., ``http(s)://`` or ``ftp://``; a local VRT it reads is looked
    into too, three levels deep), each as its scheme and host only, in order, once each.

    Parameters
    ----------
    path : str or os.PathLike
        A ``.vrt`` file (its first 16 MB are read).

    Returns
    -------
    list of str
        E.g. ``["https://tiles.example.org"]``; empty for a VRT of local files or an unreadable
        file. A URL elsewhere in the file (a licence in its metadata) is no source.
    """
    import urllib.parse

    found: list[str] = []
    for ref, where in _vrt_source_names(path) or []:
        if _REMOTE_SOURCE.match(ref):
            prefix = re.match(r"/vsi[a-z0-9_]+/", ref, re.IGNORECASE)
            rest = ref[prefix.end():] if prefix else ref
            parts = urllib.parse.urlsplit(rest)
            if parts.scheme and parts.hostname:
                names = [f"{parts.scheme}://{parts.hostname}"]
            else:  # a cloud store: /vsis3/bucket/key
                names = [f"{prefix.group(0) if prefix else ''}{rest.split('/')[0]}"]
        elif ref.lower().endswith(".vrt") and _depth < 3:  # a VRT of VRTs
            names = vrt_remote_sources(where, _depth=_depth + 1)
        else:
            names = []
        found.extend(n for n in names if n not in found)
    return found


#: A source named by a URL (GDAL's ``vrt://f.tif?bands=1``...): no file name to look for.
_URL_SCHEME = re.compile(r"[A-Za-z][A-Za-z0-9+.-]+://")


def vrt_missing_sources(path: str | os.PathLike) -> tuple[list[str], int]:
    """The local source files a VRT names that do not exist, and how many it names.

    Parameters
    ----------
    path : str or os.PathLike
        A ``.vrt`` file (its first 16 MB are read).

    Returns
    -------
    (list of str, int)
        The missing files' names as the VRT gives them, once each, in order (a name not marked
        ``relativeToVRT="1"`` is relative to the current folder, as GDAL reads it), and the number
        of distinct local files it names; ``([], 0)`` for an unreadable file. Network and
        ``/vsi...`` sources, GDAL connection strings (``NETCDF:"f.nc":band``) and ``vrt://``
        URLs are not checked.
    """
    sources = _vrt_source_names(path)
    if sources is None:
        return [], 0
    named: dict[str, bool] = {}
    for ref, where in sources:
        if (not ref or _REMOTE_SOURCE.match(ref) or ref.lower().startswith("/vsi") or "<" in ref
                or _URL_SCHEME.match(ref) or is_gdal_connection(ref)):
            # (NETCDF:"f.nc":band, MEM:::..., vrt://f.tif?bands=1, a VRT's inline XML: no file name)
            continue
        named.setdefault(ref, where.exists())
    return [n for n, there in named.items() if not there], len(named)


def with_crs_vrt(ds: Any, crs: CRS, *, alpha_as_data: bool = False) -> str:
    """A virtual raster of an open dataset with ``crs`` added: the same pixels, geotransform,
    bands (type, colour interpretation, nodata, colour table) and mask.

    Parameters
    ----------
    ds : rasterio.io.DatasetReader
        An open dataset on a file (the VRT refers to ``ds.name``, resolved to an absolute path).
    crs : pyproj.CRS
        The CRS to give it (e.g. from :func:`sidecar_crs`).
    alpha_as_data : bool, keyword-only
        Mark an alpha band undefined, a data band (:func:`alpha_not_mask_share`): the VRT then has
        no mask.

    Returns
    -------
    str
        The VRT XML (open it with :class:`rasterio.io.MemoryFile`).

    Raises
    ------
    ImageryError
        A band's pixel type has no GDAL VRT name here (e.g. complex numbers).
    """
    from xml.sax.saxutils import escape

    src = escape(str(Path(ds.name).resolve()))
    t = ds.transform
    gdal_types = {"uint8": "Byte", "int8": "Int8", "uint16": "UInt16", "int16": "Int16", "uint32": "UInt32",
                  "int32": "Int32", "uint64": "UInt64", "int64": "Int64", "float32": "Float32",
                  "float64": "Float64"}
    odd = sorted({d for d in ds.dtypes if d not in gdal_types})
    if odd:
        raise ImageryError(f"{Path(ds.name).name} has {odd[0]} pixels, which cannot carry the CRS of its .prj; "
                           "convert it (gdal_translate -ot Byte -scale -a_srs x.prj in.tif out.tif)")
    parts = [f'<VRTDataset rasterXSize="{ds.width}" rasterYSize="{ds.height}">',
             f"<SRS>{escape(crs.to_wkt())}</SRS>",
             f"<GeoTransform>{t.c!r}, {t.a!r}, {t.b!r}, {t.f!r}, {t.d!r}, {t.e!r}</GeoTransform>"]
    for k in range(1, ds.count + 1):
        interp = ds.colorinterp[k - 1]
        interp = ColorInterp.undefined if alpha_as_data and interp == ColorInterp.alpha else interp
        parts.append(f'<VRTRasterBand dataType="{gdal_types[ds.dtypes[k - 1]]}" band="{k}">'
                     f"<ColorInterp>{interp.name.capitalize()}</ColorInterp>")
        if ds.nodatavals[k - 1] is not None:
            parts.append(f"<NoDataValue>{ds.nodatavals[k - 1]!r}</NoDataValue>")
        if k == 1 and is_paletted(ds):
            parts.append("<ColorTable>" + "".join(
                f'<Entry c1="{r}" c2="{g}" c3="{b}" c4="{a}"/>' for _, (r, g, b, a) in sorted(ds.colormap(1).items()))
                + "</ColorTable>")
        parts.append(f'<SimpleSource><SourceFilename relativeToVRT="0">{src}</SourceFilename>'
                     f"<SourceBand>{k}</SourceBand></SimpleSource></VRTRasterBand>")
    if ds.nodata is None and declares_mask(ds) and ColorInterp.alpha not in ds.colorinterp:
        parts.append(f'<MaskBand><VRTRasterBand dataType="Byte"><SimpleSource><SourceFilename relativeToVRT="0">'
                     f"{src}</SourceFilename><SourceBand>mask,1</SourceBand></SimpleSource></VRTRasterBand></MaskBand>")
    parts.append("</VRTDataset>")
    return "".join(parts)


#: The source elements of a VRT band.
_VRT_SOURCES = ("SimpleSource", "ComplexSource", "AveragedSource", "KernelFilteredSource")


def vrt_gap_mask(path: str | os.PathLike, ds: Any, *, _depth: int = 0) -> tuple[str, float] | None:
    """A virtual raster of a VRT mosaic whose tiles leave gaps, with a mask that is 0 in the gaps.

    ``gdalbuildvrt`` of tiles without nodata or alpha writes a VRT without either: where no tile
    lies (a tile missing from a delivery, the space between two blocks of tiles) GDAL reads 0 and
    calls it valid, and chips there were read as black imagery. The mask made here is each tile's
    own mask (``mask,1``: 255 for a tile without one) where its ``DstRect`` lies, 0 elsewhere; a
    source that is itself such a VRT (a VRT of VRTs, three levels deep) gives its own gap mask.

    Parameters
    ----------
    path : str or os.PathLike
        The ``.vrt`` file.
    ds : rasterio.io.DatasetReader
        It, open; it should declare no mask (:func:`declares_mask`) and have a CRS.
    _depth : int, keyword-only
        Internal: how many VRTs above this one read it (inner VRTs are looked into to 3 levels).

    Returns
    -------
    (str, float) or None
        The XML of the masked virtual raster (open it with :class:`rasterio.io.MemoryFile`) and
        the share of its extent that no source covers (of an inner VRT's gaps, as far as its
        ``DstRect`` shows of it); None when its sources cover it all or the file cannot be parsed
        as a VRT of sources.
    """
    import xml.etree.ElementTree as ET
    from xml.sax.saxutils import escape

    from shapely.geometry import box
    from shapely.ops import unary_union

    try:
        root = ET.parse(path).getroot()
        band = next(b for b in root.iter("VRTRasterBand") if b.get("band", "1") == "1")
    except (ET.ParseError, OSError, StopIteration):
        return None
    # a source element this reading does not know (a newer GDAL's ArraySource, ...) would count
    # as gap and drop its imagery; bands whose sources lie elsewhere (gdalbuildvrt -separate of
    # files of other extents) would take band 1's gaps: no mask then, the VRT read as GDAL does
    layouts = set()
    for b in root.iter("VRTRasterBand"):
        if any(el.tag.endswith("Source") and el.tag not in _VRT_SOURCES for el in b):
            return None
        layouts.add(tuple(sorted(
            (el.findtext("SourceFilename") or "",
             "" if (rect := el.find("DstRect")) is None else ET.tostring(rect, encoding="unicode").strip())
            for el in b if el.tag in _VRT_SOURCES)))
    if len(layouts) > 1:
        return None
    width, height = int(ds.width), int(ds.height)
    full = box(0, 0, width, height)
    rects, parts = [], []
    inner_gaps = 0.0  # the gaps of inner VRTs, in pixels of this one
    for el in band:
        if el.tag not in _VRT_SOURCES:
            continue
        fn = el.find("SourceFilename")
        name = (fn.text or "").strip() if fn is not None else ""
        if fn is None or not name:
            return None
        if fn.get("relativeToVRT") == "1":
            name = str((Path(path).parent / name).resolve())
        dst = el.find("DstRect")
        if dst is None:  # the whole raster
            rects.append(box(0, 0, width, height))
        else:
            try:
                x, y = float(dst.get("xOff", 0)), float(dst.get("yOff", 0))
                x1, y1 = x + float(dst.get("xSize", width)), y + float(dst.get("ySize", height))
            except ValueError:  # (xOff="abc": GDAL reads it as 0 and opens the VRT) read as GDAL does
                return None
            rects.append(box(x, y, x1, y1))
        sb = (el.findtext("SourceBand") or "1").strip()
        inner = _inner_vrt_gaps(name, _depth) if name.lower().endswith(".vrt") else None
        if inner is not None:  # its gap mask is the source of this part (GDAL opens VRT XML text)
            name = inner[0]
            inner_gaps += inner[1] * rects[-1].intersection(full).area
        rect_xml = "".join(ET.tostring(r, encoding="unicode").strip() for r in (el.find("SrcRect"), dst)
                           if r is not None)
        # a source whose no-data pixels are transparent in the image (NODATA, UseMaskBand: what
        # gdalbuildvrt -hidenodata writes) leaves the sources below visible there: its mask's 0
        # must not cover their 255 either (it made the overlap of a tile's nodata collar invalid)
        clear = el.find("NODATA") is not None or (el.findtext("UseMaskBand") or "").strip().lower() in ("true", "1")
        tag = "ComplexSource" if clear else "SimpleSource"
        parts.append(f'<{tag}><SourceFilename relativeToVRT="0">{escape(name)}</SourceFilename>'
                     f"<SourceBand>mask,{escape(sb)}</SourceBand>{rect_xml}"
                     f"{'<NODATA>0</NODATA>' if clear else ''}</{tag}>")
    if not rects:
        return None
    covered = unary_union(rects).intersection(full).area
    gap = 1.0 - (covered - inner_gaps) / float(width * height)
    if gap <= 1e-9:
        return None
    try:
        xml = with_crs_vrt(ds, _to_pyproj(ds.crs))
    except ImageryError:
        return None
    mask = '<MaskBand><VRTRasterBand dataType="Byte">' + "".join(parts) + "</VRTRasterBand></MaskBand>"
    return xml.replace("</VRTDataset>", mask + "</VRTDataset>"), gap


def _inner_vrt_gaps(name: str, depth: int) -> tuple[str, float] | None:
    """:func:`vrt_gap_mask` of a VRT file that a VRT reads (``depth`` levels down; None at 3, or
    when it declares a mask, has no CRS or cannot be opened)."""
    if depth >= 2 or not Path(name).is_file():
        return None
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", rasterio.errors.NotGeoreferencedWarning)
            with rasterio.open(name) as ids:
                if ids.crs is None or declares_mask(ids):
                    return None
                return vrt_gap_mask(name, ids, _depth=depth + 1)
    except rasterio.errors.RasterioIOError:
        return None


def is_paletted(ds: Any) -> bool:
    """True when band 1 of an open rasterio dataset holds indices into a colour table.

    Parameters
    ----------
    ds : rasterio.io.DatasetReader
        An open dataset.

    Returns
    -------
    bool
    """
    try:
        return bool(ds.count) and ds.colorinterp[0] == ColorInterp.palette and bool(ds.colormap(1))
    except ValueError:  # "NULL color table"
        return False


def read_bands(ds: Any, bands: list[int], **read_kw: Any) -> np.ndarray:
    """``(3, H, W)``: the ``bands`` of :func:`rgb_bands` (a band may repeat: gray), each read once
    (``read_kw`` as for ``ds.read``: ``window``, ``out_shape``, ``resampling``).

    A paletted band is read with nearest resampling (an average of indices is no colour) and
    expanded through its colour table to ``uint8`` red, green and blue.

    Parameters
    ----------
    ds : rasterio.io.DatasetReader
        An open dataset.
    bands : list of int
        Three 1-based band numbers, as :func:`rgb_bands` gives them (``[1, 1, 1]`` on a paletted
        raster expands its colour table).
    **read_kw
        Passed to ``ds.read``; an ``out_shape`` needs only its last two items ``(H, W)``.

    Returns
    -------
    numpy.ndarray
        ``(3, H, W)`` in the raster's pixel type (``uint8`` for a paletted raster).
    """
    if bands == [1, 1, 1] and is_paletted(ds):
        kw = dict(read_kw)
        if "resampling" in kw:
            kw["resampling"] = Resampling.nearest
        if "out_shape" in kw:
            kw["out_shape"] = (1, *kw["out_shape"][-2:])
        idx = ds.read([1], **kw)[0]
        table = ds.colormap(1)
        lut = np.zeros((max(int(idx.max(initial=0)), max(table)) + 1, 3), dtype=np.uint8)
        for k, rgba in table.items():
            lut[k] = rgba[:3]
        return np.ascontiguousarray(np.moveaxis(lut[idx], -1, 0))
    uniq = sorted(set(bands))
    if "out_shape" in read_kw:
        read_kw = {**read_kw, "out_shape": (len(uniq), *read_kw["out_shape"][-2:])}
    data = ds.read(uniq, **read_kw)
    return np.stack([data[uniq.index(b)] for b in bands])


#: Rasters up to this many pixels a side without overviews are read whole (decimated) for the stretch.
STRETCH_WHOLE_MAX_PX = 2048
#: Fewer valid pixels than this in the stretch's sample windows: the raster is read whole instead.
STRETCH_MIN_SAMPLES = 10_000


def uint8_band_stretch(ds: Any, bands: list[int], name: str = "") -> tuple[tuple[float, float], ...]:
    """Linear stretch to 0–255 of each band of a non-uint8 raster: per band, its 2nd and 99.8th
    percentiles over its valid pixels (:data:`STRETCH_PERCENTILES`), from the sample
    :func:`uint8_stretch` reads. What ``zebra-gis detect``, ``detect-image`` and ``evaluate`` use.

    A stretch common to the three bands keeps a raw sensor's colour cast: on a 12-bit copy of a
    450 m crop of the sample with band gains 16, 13, 9 it verified 1 of the 28 crossings the
    uint8 original verifies, this stretch 28 (the same 28); with equal gains 27 and 28.

    Parameters
    ----------
    ds : rasterio.io.DatasetReader
        An open dataset.
    bands : list of int
        1-based band numbers (:func:`rgb_bands`): one ``(lo, hi)`` each, in their order.
    name : str
        How the warning that reports the stretch names the raster.

    Returns
    -------
    tuple of (float, float)
        ``(lo, hi)`` per band, ``hi > lo``, for :func:`to_uint8`.
    """
    uniq = sorted(set(bands))
    per = {b: percentile_stretch(v) for b, v in zip(uniq, _stretch_sample(ds, uniq), strict=True)}
    scale = tuple(per[b] for b in bands)
    log.warning("%s has %s pixels; stretching %s to 0..255", name, ds.dtypes[0],
                ", ".join(f"band {b} {lo:g}..{hi:g}" for b, (lo, hi) in zip(bands, scale, strict=True)))
    return scale


def _sample_windows(ds: Any, *, n: int = 16, side: int = 32, in_blocks: bool = False) -> list[Window]:
    """``n`` x ``n`` windows of ``side`` px, one at the centre of each cell of an ``n`` x ``n`` grid
    over the raster (no edge weighs more): a sample of a large raster without overviews that reads
    a few hundred of its tiles, not all of them. ``in_blocks``: each moved to the start of the
    block (tile) it starts in, so that it reads that one block (not along a strip's full width: a
    striped file's windows would all be moved to column 0)."""
    side = min(side, ds.width, ds.height)
    bh, bw = ds.block_shapes[0] if in_blocks and ds.block_shapes else (1, 1)

    def starts(size: int, block: int) -> np.ndarray:
        at = np.clip((np.arange(n) + 0.5) * size / n - side / 2, 0, size - side).astype(int)
        return at // block * block if side <= block < size else at

    return [Window(int(col), int(row), side, side)
            for row in starts(ds.height, bh) for col in starts(ds.width, bw)]


def _stretch_sample(ds: Any, uniq: list[int]) -> list[np.ndarray]:
    """The valid values of each of the bands ``uniq`` that :func:`uint8_stretch` takes its
    percentiles from, one flat array per band."""
    kw: dict[str, Any]
    if max(ds.width, ds.height) > STRETCH_WHOLE_MAX_PX and not ds.overviews(uniq[0]):
        parts = [[_valid_values(ds, [b], window=w) for b in uniq] for w in _sample_windows(ds)]
        values = [np.concatenate([p[k] for p in parts]) for k in range(len(uniq))]
        if sum(v.size for v in values) >= STRETCH_MIN_SAMPLES:
            return values
    f = max(1, int(math.ceil(max(ds.width, ds.height) / 512)))
    kw = {"out_shape": (1, max(1, ds.height // f), max(1, ds.width // f))}
    return [_valid_values(ds, [b], **kw) for b in uniq]


def uint8_stretch(ds: Any, bands: list[int], name: str = "") -> tuple[float, float]:
    """Linear stretch ``(lo, hi)`` to 0–255 of a non-uint8 raster: its 2nd and 99.8th percentiles
    over ``bands`` (valid pixels of a copy at most about 512 px a side from its overviews or, for a
    small raster, from the raster itself; of 16 × 16 windows of 32 px spread over a large raster
    without overviews, whose decimated read would decode every block: 39 s of CPU for 164 Mpx;
    read whole after all when the windows hold under :data:`STRETCH_MIN_SAMPLES` valid pixels).

    Parameters
    ----------
    ds : rasterio.io.DatasetReader
        An open dataset.
    bands : list of int
        1-based band numbers (:func:`rgb_bands`); their values are pooled.
    name : str
        How the warning that reports the stretch names the raster.

    Returns
    -------
    (float, float)
        ``(lo, hi)`` with ``hi > lo``, for :func:`to_uint8` (see :func:`percentile_stretch`).

    Notes
    -----
    One stretch for the bands pooled; the commands read each band with its own
    (:func:`uint8_band_stretch`).
    """
    values = np.concatenate(_stretch_sample(ds, sorted(set(bands))))
    scale = percentile_stretch(values)
    log.warning("%s has %s pixels; stretching %g..%g to 0..255", name, ds.dtypes[0], *scale)
    return scale


#: Percentiles of :func:`percentile_stretch`. The top one is high: zebra paint is the brightest
#: thing on a street and a few per cent of a scene; at the 98th (a common display stretch) it
#: saturated, and its stripes were measured 28.8 degrees off on a diagonal crossing.
STRETCH_PERCENTILES = (2.0, 99.8)


def percentile_stretch(values: np.ndarray) -> tuple[float, float]:
    """``(lo, hi)``: the :data:`STRETCH_PERCENTILES` (2nd and 99.8th) of the finite ``values``
    (``hi > lo``; 0..255 when there is none), the stretch of :func:`uint8_stretch`.

    Parameters
    ----------
    values : numpy.ndarray
        Pixel values of any shape and numeric type; NaN and infinite values are left out.

    Returns
    -------
    (float, float)
        ``(lo, hi)``; ``hi`` is ``lo + 1`` when the two percentiles are equal.
    """
    data = np.asarray(values).ravel()
    data = data[np.isfinite(data)] if data.size else data
    if data.size == 0:
        return (0.0, 255.0)
    lo, hi = np.percentile(data, STRETCH_PERCENTILES)
    return (float(lo), float(hi) if hi > lo else float(lo) + 1.0)


def to_uint8(arr: np.ndarray, scale: tuple[float, float] | Sequence[tuple[float, float]]) -> np.ndarray:
    """``arr`` stretched linearly from ``scale`` = ``(lo, hi)`` to 0–255, clipped, as uint8.

    Parameters
    ----------
    arr : numpy.ndarray
        Pixel values of any shape and numeric type; NaN becomes 0.
    scale : (float, float) or sequence of (float, float)
        ``(lo, hi)`` with ``hi > lo`` (:func:`uint8_stretch`, :func:`percentile_stretch`):
        ``lo`` maps to 0 and ``hi`` to 255; or one such pair per band of ``arr``, whose first
        axis is its bands (:func:`uint8_band_stretch`).

    Returns
    -------
    numpy.ndarray
        ``uint8``, the shape of ``arr``.
    """
    sc = np.asarray(scale, dtype=np.float64)
    # (values beyond float32's range become +-inf, then 0 or 255: quietly, as the clip would)
    with np.errstate(over="ignore", invalid="ignore"):
        if sc.ndim == 2:  # one (lo, hi) per band, bands first
            shape = (-1,) + (1,) * (np.ndim(arr) - 1)
            lo_b = sc[:, 0].reshape(shape).astype(np.float32)
            f_b = (255.0 / (sc[:, 1] - sc[:, 0])).reshape(shape).astype(np.float32)
            out = (arr.astype(np.float32) - lo_b) * f_b
        else:
            lo, hi = float(sc[0]), float(sc[1])
            out = (arr.astype(np.float32) - lo) * (255.0 / (hi - lo))
    return np.clip(np.nan_to_num(out), 0, 255).astype(np.uint8)


def pixel_or_ground_size(pixel_m: float, ground_m: float) -> float:
    """The GSD of a projected raster: its pixel size in metres ``pixel_m``, or its ground size
    ``ground_m`` (:func:`ground_pixel_size`) when the two differ by more than
    :data:`GROUND_SCALE_TOLERANCE` (Web Mercator away from the equator); ``pixel_m`` when
    ``ground_m`` could not be measured (NaN).

    Parameters
    ----------
    pixel_m : float
        The pixel size converted to metres from the CRS's units (the transform's step times the
        units' factor).
    ground_m : float
        The measured ground size of a pixel in metres; NaN (or not positive) when unknown.

    Returns
    -------
    float
        The GSD in metres per pixel.
    """
    if math.isfinite(ground_m) and ground_m > 0 and abs(ground_m / pixel_m - 1.0) > GROUND_SCALE_TOLERANCE:
        return ground_m
    return pixel_m


def ground_pixel_size(crs: Any, transform: Affine, col: float, row: float) -> tuple[float, float]:
    """Ground length in metres of one-pixel steps along a row and along a column at a pixel.

    Geodesic distances (:meth:`pyproj.CRS.get_geod`, the CRS's own ellipsoid) between the points
    half a pixel before and after ``(col, row)``, so they include the projection's scale factor
    (e.g. ``1 / cos(lat)`` for Web Mercator) and, for a geographic CRS, the degrees-to-metres
    conversion.

    Parameters
    ----------
    crs : CRS-like
        CRS of ``transform`` (projected or geographic).
    transform : affine.Affine
        Pixel -> CRS transform (may be rotated).
    col, row : float
        The pixel position (e.g. the image centre ``(width / 2, height / 2)``).

    Returns
    -------
    (float, float)
        ``(along_row_m, along_column_m)``; ``(nan, nan)`` when the CRS has no ellipsoid or the
        points cannot be transformed to longitude/latitude.
    """
    nan = (float("nan"), float("nan"))
    try:
        c = _to_pyproj(crs)
        geo = c.geodetic_crs
        geod = c.get_geod()
        if geo is None or geod is None:
            return nan
        cols = np.array([col - 0.5, col + 0.5, col, col], float)
        rows = np.array([row, row, row - 0.5, row + 0.5], float)
        xs, ys = transform @ (cols, rows)  # type: ignore[operator]  # (affine's hints: floats; it maps arrays alike)
        lon, lat = transformer(c, geo).transform(np.asarray(xs, float), np.asarray(ys, float))
        lon, lat = np.asarray(lon, float), np.asarray(lat, float)
        if not (np.all(np.isfinite(lon)) and np.all(np.isfinite(lat))):
            return nan
        _, _, d = geod.inv(lon[[0, 2]], lat[[0, 2]], lon[[1, 3]], lat[[1, 3]])
    except Exception as exc:  # pyproj raises several types; this is a best-effort measurement
        log.debug("no ground pixel size for %s: %s", crs, exc)
        return nan
    return float(d[0]), float(d[1])


#: Resampling methods that rasterio's reprojection accepts (``gauss`` is overview-only).
RESAMPLING_NAMES = tuple(r.name for r in Resampling if r.name != "gauss")


def resampling_from(value: Any) -> Resampling:
    """The :class:`rasterio.enums.Resampling` named (or numbered) by ``value``.

    Parameters
    ----------
    value : str, int or Resampling
        ``"bilinear"``, ``Resampling.bilinear`` or its number.

    Returns
    -------
    Resampling

    Raises
    ------
    OptionError
        For an unknown name or a method reprojection does not support.
    """
    try:
        r = value if isinstance(value, Resampling) else (
            Resampling(int(value)) if isinstance(value, int) else Resampling[str(value)])
    except (KeyError, ValueError):
        r = None
    if r is None or r.name not in RESAMPLING_NAMES:
        raise OptionError(f"unknown resampling {value!r}; use one of {', '.join(RESAMPLING_NAMES)}")
    return r

#: the datum notes already warned about in this process
_DATUM_WARNED: set[str] = set()


class GeoTiffSource:
    """An :class:`ImagerySource` over a GeoTIFF / COG / any georeferenced raster rasterio reads.

    Use :func:`open_imagery` to make one. Not thread-safe: open one per thread.

    Parameters
    ----------
    path : str or Path
        The raster.
    resampling : rasterio.enums.Resampling or str
        Resampling used when warping into chips (bilinear by default).
    """

    def __init__(self, path: str | os.PathLike, *, resampling: Resampling | str = "bilinear"):
        self.path = Path(path)
        self.name = str(path)
        self.resampling = resampling_from(resampling)
        if (not self.path.exists() and "://" not in str(path) and not str(path).startswith("/vsi")
                and not is_gdal_connection(path)):
            raise InputFileNotFoundError(
                f"imagery file {str(path)!r} does not exist; check the path (GeoTIFF/COG expected)"
            )
        if self.path.suffix.lower() == ".vrt" and self.path.is_file():
            remote = vrt_remote_sources(self.path)
            if remote:  # GDAL asks for them as the VRT opens: say so (a stranger's VRT may name any host)
                log.warning("%s reads %d source(s) over the network (%s%s): GDAL requests them while reading it; "
                            "if that is not meant, use a VRT of local files (gdalbuildvrt)", self.path.name,
                            len(remote), ", ".join(remote[:3]), ", ..." if len(remote) > 3 else "")
            missing, n_local = vrt_missing_sources(self.path)
            if missing:  # (each chip over them failed with 'Read failed: a corrupt or truncated file')
                shown = ", ".join(missing[:3]) + (", ..." if len(missing) > 3 else "")
                if len(missing) == n_local:
                    raise ImageryError(f"{self.path.name}: none of its {n_local} source file(s) exists ({shown}); "
                                       "restore them beside it, or rebuild the VRT (gdalbuildvrt) from the tiles")
                log.warning("%s: %d of its %d source files do not exist (%s): chips over them cannot be read; restore "
                            "them or rebuild the VRT (gdalbuildvrt)", self.path.name, len(missing), n_local, shown)
        try:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore", rasterio.errors.NotGeoreferencedWarning)
                self._ds = rasterio.open(path)
        except rasterio.errors.RasterioIOError as exc:
            msg = exception_summary(exc)
            if "://" in str(path) or str(path).startswith("/vsicurl"):
                raise ImageryError(
                    f"cannot open the remote raster {str(path)!r}: {msg}; check the URL and your connection "
                    "(a tile service needs a URL template with {z}/{x}/{y})"
                ) from None
            raise ImageryError(
                f"{str(path)!r} is not a readable raster (corrupt or unsupported): {msg}; "
                "check the file or re-export it as GeoTIFF"
            ) from None
        ds = self._ds
        #: the masked virtual raster (XML) of a VRT whose sources leave gaps (:func:`vrt_gap_mask`), or None
        self.gap_vrt_xml: str | None = None
        try:
            # GCP-only rasters report crs None (their CRS is the GCPs'): check them first
            if ds.transform.is_identity and ds.gcps[0]:
                raise NoGeoreferenceError(
                    f"{str(path)!r} is georeferenced by GCPs only; warp it first "
                    "(gdalwarp -r bilinear in.tif out.tif) and open the result"
                )
            if not ds.transform.is_identity and ds.transform.determinant == 0:
                # (an all-zero geotransform was reported as imagery not overlapping the roads)
                raise NoGeoreferenceError(
                    f"{str(path)!r} has a geotransform with a zero pixel size ({', '.join(f'{v:g}' for v in ds.transform[:6])}); "
                    "fix its georeference (gdal_edit.py -a_ullr ULX ULY LRX LRY, or a world file)"
                )
            if ds.transform.is_identity and ds.crs is None and getattr(ds, "rpcs", None):
                raise NoGeoreferenceError(
                    f"{str(path)!r} is a raw scene located by RPCs only (rational polynomial coefficients); "
                    "orthorectify it first (gdalwarp -rpc [-to RPC_DEM=dem.tif] -t_srs EPSG:XXXX in.tif ortho.tif) "
                    "and open the result"
                )
            prj = sidecar_crs(self.path) if ds.crs is None and not ds.transform.is_identity else None
            if prj is not None:  # TIFF + world file + .prj: the CRS GDAL does not read, added in a VRT
                ds = self._reopen_as_vrt(ds, with_crs_vrt(ds, prj), "zebra_crs")
                log.info("%s: CRS %s from its .prj file", self.name, prj.name)
            elif (self.path.suffix.lower() == ".vrt" and self.path.is_file() and ds.crs is not None
                  and not declares_mask(ds)):
                gaps = vrt_gap_mask(self.path, ds)
                if gaps is not None:  # a VRT of tiles with gaps and no nodata: the gaps are no data
                    self.gap_vrt_xml = gaps[0]
                    ds = self._reopen_as_vrt(ds, gaps[0], "zebra_gaps")
                    log.warning("%s: %.1f %% of its extent has no source raster and it declares no nodata; those "
                                "parts are read as no data, not as black imagery", self.path.name, 100 * gaps[1])
            if ds.crs is None and not ds.transform.is_identity:
                raise NoGeoreferenceError(
                    f"{str(path)!r} has a position (a world file?) but no CRS; put its CRS in a .prj beside it "
                    f"({self.path.with_suffix('.prj').name}) or add it (gdal_translate -a_srs EPSG:XXXX in.tif "
                    "out.tif)"
                )
            if ds.crs is None or ds.transform.is_identity:
                raise NoGeoreferenceError(
                    f"{str(path)!r} has no georeference; add one (e.g. gdal_translate -a_srs / "
                    "-a_ullr, or a world file) or use `zebra-gis detect-image` for plain images"
                )
            self.crs: CRS = _to_pyproj(ds.crs)
            self.bounds: tuple[float, float, float, float] = cast(
                "tuple[float, float, float, float]", tuple(float(v) for v in ds.bounds))
            ell = getattr(self.crs, "ellipsoid", None)
            earth = ell is not None and 6.3e6 < float(getattr(ell, "semi_major_metre", 0.0) or 0.0) < 6.4e6
            if (self.crs.is_geographic and earth and min(self.bounds[0], self.bounds[2]) >= 180.0
                    and max(self.bounds[0], self.bounds[2]) <= 540.0):
                # longitudes 0..360 (a global dataset's convention): chips would be sought at -180..180
                w, s_, e, n = self.bounds
                raise CRSError(
                    f"{Path(self.name).name}: its longitudes {w:.5f}..{e:.5f} lie beyond 180 (the 0-360 "
                    f"convention, or shifted by a turn); shift them by -360 first (gdal_translate -a_ullr {w - 360:.7f} {n:.7f} "
                    f"{e - 360:.7f} {s_:.7f} in.tif out.tif)")
            self.transform: Affine = ds.transform
            self.width = int(ds.width)
            self.height = int(ds.height)
            self._bands = rgb_bands(ds, self.name)
            self._scale: tuple[tuple[float, float], ...] | None = None
            self._overview_factors = sorted(ds.overviews(1)) if ds.count else []
            #: Rendered by ``zebra-gis synth`` (its ``ZEBRA_GIS_SYNTH`` tag): not a picture of the ground
            self.synthetic: bool = "ZEBRA_GIS_SYNTH" in ds.tags()
            #: The file's copyright line (its ``TIFFTAG_COPYRIGHT``), for the outputs' descriptions
            self.attribution: str | None = (ds.tags().get("TIFFTAG_COPYRIGHT") or "").strip() or None
        except Exception:
            ds.close()
            if getattr(self, "_crs_vrt", None) is not None:
                self._crs_vrt.close()
            raise
        log.debug(
            "opened %s: %dx%d, %d bands, %s, overviews %s",
            self.name, self.width, self.height, ds.count, self.crs.to_string(), self._overview_factors,
        )
        #: why positions from this raster's CRS are less accurate than they could be (a missing
        #: datum-shift grid), or None; warned once per CRS and place, recorded in run_info
        self.datum_note: str | None = None
        if datum_may_need_grid(self.crs):  # (no bounds to transform for a UTM raster: most of them)
            try:
                area = self.bounds_lonlat()
            except ZebraGisError:
                area = None
            self.datum_note = datum_shift_problem(self.crs, area=area)
        if self.datum_note and self.datum_note not in _DATUM_WARNED:
            _DATUM_WARNED.add(self.datum_note)  # once: a mosaic's tiles, a second opening say it no more
            log.warning("%s: %s", Path(self.name).name if not self.name.startswith("/vsimem/") else "the imagery",
                        self.datum_note)

    # -- metadata -----------------------------------------------------------------------------
    @property
    def dataset(self) -> rasterio.DatasetReader:
        """The underlying open rasterio dataset."""
        return self._ds

    @property
    def overview_factors(self) -> list[int]:
        """Decimation factors of the raster's overviews (e.g. ``[2, 4, 8]``)."""
        return list(self._overview_factors)

    def bounds_lonlat(self) -> tuple[float, float, float, float]:
        """``(W, S, E, N)`` in degrees.

        Raises
        ------
        CRSError
            The raster's CRS has no transformation to longitude and latitude (a local or
            engineering CRS, another planet's).
        """
        try:
            b = rasterio.warp.transform_bounds(self._ds.crs, "EPSG:4326", *self.bounds, densify_pts=21)
        except (CPLE_BaseError, rasterio.errors.CRSError) as exc:
            log.debug("transform_bounds failed: %s", exc)
            raise CRSError(f"{self.name!r} is in a CRS ({self.crs.name}) that cannot be transformed to longitude and "
                           "latitude (a local or engineering CRS, or another planet's); georeference it in an Earth "
                           "CRS, e.g. its UTM zone") from None
        if not all(math.isfinite(v) for v in b):
            raise CRSError(f"{self.name!r}: its bounds in {self.crs.name} do not transform to longitude and latitude; "
                           "check its georeference")
        return cast("tuple[float, float, float, float]", tuple(float(v) for v in b))

    def native_gsd_m(self) -> float:
        """Approximate native pixel size in metres at the raster centre.

        For a projected CRS the pixel size in metres, unless its ground size (see
        :func:`ground_pixel_size`) differs by more than :data:`GROUND_SCALE_TOLERANCE` (Web
        Mercator away from the equator): then the ground size. For a geographic CRS the coarser
        of a pixel's two ground sizes (along a row and along a column): pixels square in degrees
        are narrower east–west than north–south away from the equator (by cos(lat)), and the
        coarser one is the detail the imagery resolves.
        """
        cx = (self.bounds[0] + self.bounds[2]) / 2
        cy = (self.bounds[1] + self.bounds[3]) / 2
        t = self.transform
        px = math.hypot(t.a, t.d)
        if self.crs.is_geographic:
            gx, gy = ground_pixel_size(self.crs, t, self.width / 2, self.height / 2)
            if math.isfinite(gx) and math.isfinite(gy):
                return float(max(gx, gy))
            from pyproj import Geod

            _, _, d = Geod(ellps="WGS84").inv(cx, cy, cx + px, cy)
            return float(d)
        units = self.crs.axis_info[0].unit_conversion_factor if self.crs.axis_info else 1.0
        gx, gy = ground_pixel_size(self.crs, t, self.width / 2, self.height / 2)
        return pixel_or_ground_size(float(px * units), math.sqrt(gx * gy))

    # -- footprints -----------------------------------------------------------------------------
    def _footprint_in_src(self, center, size_m: float, crs: Any) -> tuple[np.ndarray, np.ndarray]:
        xs, ys = chip_footprint(center, size_m)
        dst = _to_pyproj(crs)
        if dst == self.crs:
            return xs, ys
        sx, sy = transformer(dst, self.crs).transform(xs, ys)
        return np.asarray(sx, float), np.asarray(sy, float)

    def chip_window(self, center, *, size_m: float, crs: Any, margin_px: int = 2) -> Window:
        """The (unclipped) full-resolution pixel window of the raster under a chip footprint."""
        xs, ys = self._footprint_in_src(center, size_m, crs)
        if not (np.all(np.isfinite(xs)) and np.all(np.isfinite(ys))):
            raise ImageryError(
                f"chip at {tuple(center)} cannot be transformed into the raster CRS "
                f"{self.crs.to_string()}; check the chip CRS and coordinates"
            )
        return source_window(xs, ys, self.transform, margin_px=margin_px)

    def coverage_fraction(self, center, size_m: float, crs: Any) -> float:
        """Fraction (0..1) of the chip footprint inside the raster's extent (ignores nodata)."""
        from shapely.geometry import Polygon

        xs, ys = self._footprint_in_src(center, size_m, crs)
        inv = ~self.transform
        cols = inv.a * xs + inv.b * ys + inv.c
        rows = inv.d * xs + inv.e * ys + inv.f
        fp = Polygon(np.column_stack([cols, rows]))
        if not fp.is_valid or fp.area <= 0:
            return 0.0
        from shapely.geometry import box

        return float(fp.intersection(box(0, 0, self.width, self.height)).area / fp.area)

    def covers(self, center, size_m: float, crs: Any) -> bool:
        """True when the chip footprint lies (to 1e-6) completely inside the raster's extent."""
        return self.coverage_fraction(center, size_m, crs) >= 1.0 - 1e-6

    # -- pixels -----------------------------------------------------------------------------------
    def _uint8_scale(self) -> tuple[tuple[float, float], ...]:
        if self._scale is None:
            self._scale = uint8_band_stretch(self._ds, self._bands, self.name)
        return self._scale

    def _as_uint8(self, arr: np.ndarray) -> np.ndarray:
        return arr if arr.dtype == np.uint8 else to_uint8(arr, self._uint8_scale())

    def _decimation(self, win: Window, size_m: float, size_px: int) -> float:
        """Source pixels per chip pixel along the window's longer side (≥ 1 means downsampling)."""
        src_px = max(win.width, win.height)
        return float(src_px) / max(size_px, 1) if size_m > 0 else 1.0

    def read_chip(
        self,
        center: tuple[float, float],
        *,
        size_m: float,
        gsd: float,
        crs: Any,
        id: str = "",
        resampling: Resampling | str | None = None,
    ) -> Chip:
        """Cut a square north-up chip in the metric ``crs`` centred on ``center`` (x, y in ``crs``).

        Only the window of the file under the chip footprint (plus a margin) is read; when the
        raster has overviews and the chip's ``gsd`` is much coarser than the raster's, GDAL reads
        from the matching overview. Pixels outside the raster (or nodata / alpha = 0) are 0 and
        ``False`` in :attr:`Chip.valid`.

        Parameters
        ----------
        center : (float, float)
            Chip centre ``(x, y)`` in ``crs``.
        size_m : float
            Side of the chip in metres (``crs`` units).
        gsd : float
            Chip pixel size in metres; the chip has ``round(size_m / gsd)`` pixels per side.
        crs : CRS-like
            Target projected metric CRS (e.g. the local UTM zone).
        id : str
            Chip identifier.
        resampling : Resampling or str, optional
            Override the source's resampling for this chip.
        """
        if size_m <= 0 or gsd <= 0:
            raise OptionError(f"size_m and gsd must be positive, got size_m={size_m}, gsd={gsd}")
        dst_crs = _to_pyproj(crs)
        if dst_crs.is_geographic:
            raise OptionError(
                f"read_chip needs a projected metric CRS, got {dst_crs.to_string()}; "
                "use zebra_gis.geo.utm_crs_for(lon, lat)"
            )
        rs = self.resampling if resampling is None else (
            resampling_from(resampling)
        )
        size_px = max(1, int(round(size_m / gsd)))
        dst_transform = chip_transform(center, size_px=size_px, gsd=gsd)
        image = np.zeros((3, size_px, size_px), dtype=np.uint8)
        valid = np.zeros((size_px, size_px), dtype=bool)
        chip_kw: dict[str, Any] = dict(
            transform=dst_transform, crs=dst_crs, gsd=float(gsd),
            center=(float(center[0]), float(center[1])), id=id, source=self.name,
        )
        full_win = self.chip_window(center, size_m=size_m, crs=dst_crs)
        win = _clip_window(full_win, self.width, self.height)
        if win is None:
            log.debug("chip %s at %s lies outside %s", id, tuple(center), self.name)
            return Chip(image=image.transpose(1, 2, 0), valid=valid, **chip_kw)

        # decimate the read (GDAL then uses overviews) when the chip is much coarser
        dec = self._decimation(full_win, size_m, size_px)
        factor = 1.0
        if dec >= 2.0:
            factor = dec / 1.5  # keep ≥ 1.5 source px per chip px for a smooth bilinear warp
        out_h = max(1, int(math.ceil(win.height / factor)))
        out_w = max(1, int(math.ceil(win.width / factor)))
        read_rs = Resampling.average if factor > 1.0 else Resampling.nearest
        ds = self._ds
        try:
            # the mask first: a window without a valid pixel (a reprojected or rotated raster's
            # nodata border) gives a chip with none, so its bands' read and both warps are skipped
            mask = dataset_mask(ds, window=win, out_shape=(out_h, out_w))
            if not mask.any():  # (a raster without nodata, mask or alpha has a mask of 255 everywhere)
                log.debug("chip %s at %s has no valid pixel in %s", id, tuple(center), self.name)
                return Chip(image=np.ascontiguousarray(image.transpose(1, 2, 0)), valid=valid, **chip_kw)
            bands = read_bands(ds, self._bands, window=win, out_shape=(out_h, out_w), resampling=read_rs)
        except rasterio.errors.RasterioIOError as exc:
            raise ImageryError(
                f"reading {self.name!r} failed there ({exception_summary(exc).rstrip('.')}): a corrupt or "
                "truncated file or tile; check it (gdalinfo -checksum) or re-export it as GeoTIFF"
            ) from None
        if bands.dtype.kind == "f":  # NaN is no data, declared as nodata or not (float rasters often leave it)
            mask = np.where(np.isfinite(bands).all(axis=0), mask, 0).astype(mask.dtype)
        bands = self._as_uint8(bands)
        win_t = ds.window_transform(win) @ Affine.scale(win.width / out_w, win.height / out_h)

        src_crs = ds.crs
        dst_wkt = dst_crs.to_wkt()
        rasterio.warp.reproject(
            source=bands, destination=image, src_transform=win_t, src_crs=src_crs,
            dst_transform=dst_transform, dst_crs=dst_wkt, resampling=rs,
            src_nodata=None, dst_nodata=None,
        )
        if win == full_win and bool(mask.min() > 0):
            # the footprint and its margin lie inside the raster and every pixel read has data:
            # the warped mask would be 1 on every chip pixel, so its warp (a third of the chip's
            # read time) is skipped
            valid = np.ones((size_px, size_px), dtype=bool)
        else:
            m = np.zeros((size_px, size_px), dtype=np.float32)
            rasterio.warp.reproject(
                source=(mask > 0).astype(np.float32), destination=m, src_transform=win_t,
                src_crs=src_crs, dst_transform=dst_transform, dst_crs=dst_wkt,
                resampling=rs, src_nodata=None, dst_nodata=None, init_dest_nodata=False,
            )
            valid = m > 0.999
            image[:, ~valid] = 0
        return Chip(image=np.ascontiguousarray(image.transpose(1, 2, 0)), valid=valid, **chip_kw)

    # -- lifecycle --------------------------------------------------------------------------------
    def _reopen_as_vrt(self, ds: Any, xml: str, prefix: str) -> Any:
        """Close ``ds`` and open the virtual raster ``xml`` in its place (kept in memory as
        ``self._crs_vrt``, closed with the source); returns the new dataset."""
        from rasterio.io import MemoryFile

        self._crs_vrt = MemoryFile(xml.encode("utf-8"), filename=f"{prefix}_{uuid.uuid4().hex[:8]}.vrt")
        ds.close()
        try:
            ds = self._ds = self._crs_vrt.open()
        except Exception:
            self._crs_vrt.close()
            raise
        return ds

    def close(self) -> None:
        """Close the dataset."""
        self._ds.close()
        if getattr(self, "_crs_vrt", None) is not None:
            self._crs_vrt.close()

    def __enter__(self) -> GeoTiffSource:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def __repr__(self) -> str:
        return f"GeoTiffSource({self.name!r}, {self.width}x{self.height}, {self.crs.to_string()})"


def open_imagery(
    path_or_source: str | os.PathLike | Sequence[str | os.PathLike] | ImagerySource, *, resampling: Resampling | str = "bilinear"
) -> ImagerySource:
    """Open imagery for chip cutting.

    Parameters
    ----------
    path_or_source : str, Path, list of paths or ImagerySource
        A GeoTIFF / COG / any georeferenced raster rasterio can read (``/vsicurl/`` URLs work);
        an orthophoto delivered as tiles: their folder, a glob pattern (``"ortho/*.tif"``) or a
        list of their paths, joined seamlessly (see :mod:`zebra_gis.imagery.mosaic`); an XYZ tile
        URL template (``https://host/{z}/{x}/{y}.png``, ``{-y}``, ``{q}``) or a local ``z/x/y``
        tile folder (see :mod:`zebra_gis.imagery.xyz`); or an existing :class:`ImagerySource`,
        which is returned unchanged.
    resampling : str or Resampling
        Warp resampling for chips (``"bilinear"``, ``"nearest"``, ``"cubic"``...).

    Raises
    ------
    OptionError
        A tile URL template without ``{z}``/``{x}``/``{y}`` (e.g. ``https://host/{z}/{x}.png``), or
        the ``http(s)://`` URL of a single PNG/JPEG (see :func:`zebra_gis.imagery.xyz.template_problem`).
    InputFileNotFoundError, ImageryError, NoGeoreferenceError
    """
    if isinstance(path_or_source, ImagerySource) and not isinstance(path_or_source, (str, os.PathLike)):
        return path_or_source
    if not isinstance(path_or_source, str | os.PathLike) and not (
            isinstance(path_or_source, list | tuple) and path_or_source
            and all(isinstance(p, str | os.PathLike) for p in path_or_source)):
        from zebra_gis.errors import InputTypeError

        raise InputTypeError(f"the imagery must be a raster path, a folder or list of tiles, an XYZ URL template "
                             f"or an ImagerySource, got {type(path_or_source).__name__}")
    if isinstance(path_or_source, (str, os.PathLike)):
        from zebra_gis.imagery.xyz import (
            is_tile_folder,
            is_xyz_template,
            open_xyz,
            template_problem,
        )

        s = os.fspath(path_or_source)
        if isinstance(s, str) and not s.strip():  # (Path("") is ".": the current folder was read as a mosaic)
            raise OptionError(f"the imagery path is empty ({s!r}); give a raster file, a folder of tiles or a tile "
                              "URL template, e.g. --imagery ortho.tif")
        if is_xyz_template(s) or is_tile_folder(s):
            return open_xyz(s, resampling=resampling)
        problem = template_problem(s)
        if problem is not None:
            raise OptionError(problem)
    from zebra_gis.imagery.mosaic import is_mosaic_spec, open_mosaic

    if is_mosaic_spec(path_or_source):
        if isinstance(path_or_source, (str, os.PathLike)) and Path(path_or_source).is_dir():
            try:
                return open_mosaic(path_or_source, resampling=resampling)
            except ImageryError as exc:
                # a folder that is itself a raster (an ArcInfo grid) and holds no tiles
                try:
                    return GeoTiffSource(path_or_source, resampling=resampling)
                except ImageryError:
                    raise exc from None
        return open_mosaic(path_or_source, resampling=resampling)
    assert isinstance(path_or_source, str | os.PathLike)  # a list or tuple is a mosaic spec
    return GeoTiffSource(path_or_source, resampling=resampling)


def write_geotiff(
    path: str | os.PathLike,
    image: np.ndarray,
    transform: Affine,
    crs: Any,
    *,
    cog: bool = True,
    overviews: bool = True,
    compress: str = "deflate",
    quality: int = 90,
    nodata: float | None = None,
    tags: Mapping[str, Any] | None = None,
    overwrite: bool = True,
    blocksize: int = 512,
) -> Path:
    """Write an image as a tiled (Cloud-Optimised) GeoTIFF, atomically.

    Parameters
    ----------
    path : str or Path
        Output ``.tif``.
    image : numpy.ndarray
        ``(H, W, bands)`` or ``(H, W)``; ``uint8`` for ``compress="jpeg"``.
    transform : affine.Affine
        Pixel → world transform.
    crs : CRS-like
        CRS of ``transform``.
    cog : bool
        Use GDAL's COG driver (when available) — tiled, overviews inside, COG layout.
        Otherwise (or if the driver is missing) a tiled GTiff with internal overviews.
    overviews : bool
        Build internal overviews (2, 4, 8... down to one tile).
    compress : {"deflate", "jpeg", "lzw", "zstd", "none"}
        JPEG uses YCbCr for 3-band uint8 images (small files for orthophotos).
    quality : int
        JPEG quality.
    nodata : float, optional
        Nodata value recorded in the file.
    tags : mapping, optional
        Dataset metadata tags.
    overwrite : bool
        Replace an existing file (default) or raise :class:`OutputExistsError`.
    blocksize : int
        Tile size.

    Returns
    -------
    pathlib.Path
    """
    path = Path(path)
    from zebra_gis.errors import OutputExistsError
    from zebra_gis.export.atomic import check_output_path, move_into_place

    # an existing file (without overwrite), a folder, a missing or unwritable folder, a device
    check_output_path(path, overwrite=overwrite, option="the GeoTIFF", regular_file=True)
    arr = np.asarray(image)
    if arr.ndim == 2:
        arr = arr[:, :, None]
    if arr.ndim != 3:
        raise OptionError(f"image must be (H, W) or (H, W, bands), got shape {arr.shape}")
    h, w, count = arr.shape
    comp = (compress or "none").lower()
    if comp not in _COMPRESS:
        raise OptionError(f"compress must be one of {sorted(_COMPRESS)}, got {compress!r}")
    if comp == "jpeg" and arr.dtype != np.uint8:
        raise OptionError("compress='jpeg' needs a uint8 image; use 'deflate' for other dtypes")
    crs_wkt = _to_pyproj(crs).to_wkt()

    with rasterio.Env() as env:
        have_cog = "COG" in env.drivers()
    use_cog = cog and have_cog
    if cog and not have_cog:
        log.warning("GDAL has no COG driver; writing a tiled GTiff with overviews instead")

    profile: dict[str, Any] = dict(
        width=w, height=h, count=count, dtype=arr.dtype.name, crs=crs_wkt, transform=transform,
        nodata=nodata,
    )
    if comp != "none":
        profile["compress"] = comp.upper()
    if comp == "jpeg":
        profile["quality"] = int(quality)
    if use_cog:
        profile.update(driver="COG", blocksize=blocksize, bigtiff="IF_SAFER")
        if not overviews:
            profile["overviews"] = "NONE"
        else:
            profile["overview_resampling"] = "AVERAGE"
    else:
        profile.update(driver="GTiff", tiled=True, blockxsize=blocksize, blockysize=blocksize,
                       bigtiff="IF_SAFER")
        if comp == "jpeg" and count == 3:
            profile["photometric"] = "YCBCR"
        if count > 1:
            profile["interleave"] = "pixel"

    tmp = path.with_name(f".{path.name}.{uuid.uuid4().hex[:8]}.tmp.tif")
    try:
        with rasterio.open(tmp, "w", **profile) as dst:
            dst.write(np.moveaxis(arr, 2, 0))
            if tags:
                dst.update_tags(**{str(k): str(v) for k, v in tags.items()})
            if count == 3 and arr.dtype == np.uint8:
                dst.colorinterp = [ColorInterp.red, ColorInterp.green, ColorInterp.blue]
            if not use_cog and overviews:
                factors: list[int] = []
                f = 2
                while max(w, h) / f >= blocksize / 2 or not factors:
                    factors.append(f)
                    f *= 2
                    if max(w, h) / f < 1:
                        break
                dst.build_overviews(factors, Resampling.average)
                dst.update_tags(ns="rio_overview", resampling="average")
        move_into_place(tmp, path, overwrite=overwrite, option="the GeoTIFF")
    except (OutputExistsError, OutputError):  # (OutputError: open in another program, on Windows)
        _unlink(tmp)
        raise
    except (rasterio.errors.RasterioError, CPLE_BaseError, OSError) as exc:  # GDAL's create errors are CPLE_*
        _unlink(tmp)
        raise OutputError(f"could not write {str(path)!r}: {exception_summary(exc)}; check disk space and permissions") from None
    except BaseException:
        _unlink(tmp)
        raise
    for aux in tmp.parent.glob(tmp.name + ".*"):  # e.g. .aux.xml from tags on a COG
        _unlink(aux)
    return path


def _unlink(p: Path) -> None:
    try:
        p.unlink()
    except FileNotFoundError:
        pass
