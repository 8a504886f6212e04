"""XYZ / TMS / quadkey tile services (and local tile folders) as an :class:`ImagerySource`.

:class:`XYZSource` cuts the same north-up metric chips as
:class:`~zebra_gis.imagery.geotiff.GeoTiffSource`, from Web-Mercator (EPSG:3857) tiles:

1. the zoom is chosen from the chip's GSD at the chip's latitude (:func:`zoom_for_gsd`): the
   smallest zoom whose ground resolution is at most the GSD, clamped to ``[min_zoom, max_zoom]``;
2. the tiles under the chip footprint (plus a small margin for the resampling kernel) are listed
   with :func:`mercantile.tiles`; more than ``max_tiles`` raises :class:`ImageryError`;
3. missing tiles are fetched concurrently (at most ``max_concurrency`` at a time) with retries and
   exponential backoff on 429 / 5xx / timeouts / connection errors (``Retry-After`` respected),
   decoded with OpenCV, and kept in a per-source disk cache (``z/x/y``, atomic writes, survives
   restarts; a second run over the same area sends no request);
4. the tiles are mosaicked, georeferenced in EPSG:3857 from :func:`mercantile.xy_bounds`, and
   warped with :func:`rasterio.warp.reproject` onto the chip grid
   (:func:`~zebra_gis.imagery.geotiff.chip_transform`).

A tile that is missing (HTTP 404/410/204, absent file) or undecodable (e.g. a truncated PNG)
leaves its pixels 0 and ``False`` in :attr:`Chip.valid`; it is counted in :attr:`XYZSource.stats`
(``failures``). :class:`ServiceError` is raised only when the service looks *unreachable*: every
tile of a chip failed with a connection error / timeout / 5xx / 401 / 403 (after the retries)
and the source has never delivered a tile (from the network or its cache). Once a service has
answered, later transient failures only blank the affected tiles (and are logged), so one bad
tile never aborts a long run.

A tile body that is no image at all (an HTML/text/JSON error page served with HTTP 200, e.g.
"quota exceeded") is a ``not_image`` failure: while the source has never delivered a tile and no
tile of the chip is usable, it raises :class:`ServiceError` (:class:`ImageryError` for local
tiles) naming the URL, the content type and the first bytes; later it blanks the tile with a
warning. An image that stands for "no imagery here" (one colour, or the same bytes as another tile
address: a grey tile with a message) is a ``placeholder`` failure: blank, counted, named in the
run's summary (a repeated image is recognised from its second address on: its first one, read
for an earlier chip, stayed imagery there). A chip none of whose tiles could be used (e.g. every tile 404) stays a chip without
valid pixels, as documented, but the first such chip of a source logs a warning naming the
template and the zoom; ``stats["empty_chips"]`` counts them all.

Bad templates fail when the source is made: a template with ``{...}`` placeholders but without
``{z}``, ``{x}`` and ``{y}`` (or ``{-y}``, or ``{q}``), and the ``http(s)://`` URL of a single
PNG/JPEG, raise :class:`OptionError` (see :func:`template_problem`); a local template whose
folder does not exist raises :class:`InputFileNotFoundError`, and one that starts with a host
name but no scheme (``127.0.0.1:8080/{z}/{x}/{y}.png``) raises :class:`OptionError` asking for
``http(s)://``.

Helpers for the CLI / :func:`open_imagery`: :func:`is_xyz_template`, :func:`is_tile_folder`,
:func:`open_xyz`.
"""

from __future__ import annotations

import contextlib
import email.utils
import hashlib
import http.client
import logging
import math
import os
import re
import socket
import threading
import time
import urllib.error
import urllib.parse
import urllib.request
import uuid
from collections import Counter, OrderedDict
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import cv2
import mercantile
import numpy as np
import rasterio.warp
from affine import Affine
from pyproj import CRS
from rasterio.enums import Resampling

from zebra_gis.errors import (
    ImageryError,
    InputFileNotFoundError,
    OptionError,
    ServiceError,
    check_number,
    exception_summary,
)
from zebra_gis.geo import transformer
from zebra_gis.imagery.chip import Chip
from zebra_gis.imagery.geotiff import chip_footprint, chip_transform, resampling_from
from zebra_gis.limits import (
    BodyTooLarge,
    BodyTooSlow,
    declared_image_size,
    image_too_large,
    read_body,
)

__all__ = [
    "XYZSource",
    "TileFetchResult",
    "is_xyz_template",
    "is_tile_folder",
    "open_xyz",
    "subdomain_list",
    "template_problem",
    "ground_resolution",
    "zoom_for_gsd",
    "default_cache_dir",
    "prune_tile_cache",
    "default_user_agent",
    "redact_url",
    "EARTH_CIRCUMFERENCE_RES",
]

log = logging.getLogger(__name__)

#: Ground resolution (m/px) at the equator of a 256-px tile at zoom 0 (2πR / 256).
EARTH_CIRCUMFERENCE_RES = 156543.03392804097
_HALF_WORLD = 20037508.342789244  # half the Web-Mercator world width (m)
_MAX_LAT = 85.0511287798066
_WEB_MERCATOR = CRS.from_epsg(3857)
# Web Mercator centred on the antimeridian (x' = x - half world east of it, x + half world west):
# the frame of a mosaic of tiles on both sides of lon 180
_MERCATOR_180 = CRS.from_proj4(
    "+proj=merc +a=6378137 +b=6378137 +lat_ts=0 +lon_0=180 +x_0=0 +y_0=0 +k=1 +units=m +nadgrids=@null +no_defs"
)


#: Mosaic pixels kept between a chip's outline and the mosaic's edge for the mask warp's shortcut
#: in :meth:`XYZSource.read_chip` (the widest kernel, lanczos, reaches 3 pixels, plus one)
_KERNEL_MARGIN_PX = 4.0


def _warped_valid(mvalid: np.ndarray, src_t: Affine, src_crs: Any, dst_transform: Affine, dst_wkt: str,
                  size_px: int, rs: Resampling) -> np.ndarray:
    """The chip's validity: the mosaic's 0/1 mask warped as the image is, valid where it stays above 0.999.

    Parameters
    ----------
    mvalid : numpy.ndarray
        The mosaic's mask, float32 (1 where a tile delivered a valid pixel).
    src_t : affine.Affine
        The mosaic's transform.
    src_crs : CRS-like
        The mosaic's CRS (Web Mercator, or Mercator centred on lon 180 across the antimeridian).
    dst_transform : affine.Affine
        The chip's transform.
    dst_wkt : str
        The chip's CRS as WKT.
    size_px : int
        The chip's side in pixels.
    rs : rasterio.enums.Resampling
        The resampling the image was warped with.

    Returns
    -------
    numpy.ndarray
        ``(size_px, size_px)`` bool.
    """
    m = np.zeros((size_px, size_px), np.float32)
    rasterio.warp.reproject(
        source=mvalid, destination=m, src_transform=src_t, src_crs=src_crs,
        dst_transform=dst_transform, dst_crs=dst_wkt, resampling=rs, src_nodata=None, dst_nodata=None,
        init_dest_nodata=False,
    )
    return m > 0.999


def _unwrap(values: np.ndarray, period: float) -> tuple[np.ndarray, bool]:
    """A footprint's longitudes (or Mercator x) made continuous across the antimeridian.

    A footprint spanning more than half the world in ``values`` crosses it: its negative values
    get ``period`` added (lon -179.9 -> 180.1). Returns the values and whether it crossed.
    """
    values = np.asarray(values, float)
    if values.max() - values.min() > period / 2:
        return np.where(values < 0, values + period, values), True
    return values, False

_RETRY_STATUS = frozenset({408, 425, 429, 500, 502, 503, 504, 520, 521, 522, 523, 524})
_MISSING_STATUS = frozenset({204, 404, 410})
_DENIED_STATUS = frozenset({401, 403})
#: Query parameters whose values are credentials (searched in the name: subscription-key, api_token,
#: client_secret, X-Amz-Signature, app_code, connectId ... all match)
_SECRET_PARAMS = re.compile(r"(?i)(key|token|secret|sig|password|passwd|pwd|auth|credential|app[_-]?code|"
                            r"connect[_-]?id|session)")
_TILE_EXTS = (".png", ".jpg", ".jpeg", ".webp", ".tif", ".tiff")
_DEFAULT_MAX_ZOOM_URL = 19
#: A remembered 404 (``y.missing`` in the cache) is asked again after this many seconds (30 days):
#: services fill their holes, and a transient 404 must not stay a hole for ever.
MISSING_MAX_AGE_S = 30 * 24 * 3600.0
_MEMORY_TILES = 128  # decoded tiles kept in memory per source (adjacent chips share tiles)
#: Size bound (MB) of the per-user tile cache (all services together) when none is given; an
#: explicit cache folder has no bound unless one is given.
DEFAULT_CACHE_MAX_MB = 1024.0
#: Distinct tile images remembered for the repeated-placeholder check (oldest forgotten first):
#: placeholders repeat within a few chips, and the table stays a few MB on a city-wide run.
_DIGESTS_KEPT = 65_536
#: A decoded tile whose valid pixels span at most this many grey levels in every band is a
#: placeholder ("no imagery here" in one colour), not imagery: real photographs have sensor noise.
PLACEHOLDER_MAX_RANGE = 2


# --------------------------------------------------------------------------------------------
# small helpers


def is_xyz_template(s: Any) -> bool:
    """True when ``s`` is a tile URL / path template: ``{z}`` with ``{x}`` and ``{y}``/``{-y}``, or ``{q}``.

    Parameters
    ----------
    s : object
        The imagery argument; only a ``str`` can be a template (a ``Path`` is not).

    Returns
    -------
    bool
    """
    if not isinstance(s, str):
        return False
    if "{q}" in s:
        return True
    return "{z}" in s and "{x}" in s and ("{y}" in s or "{-y}" in s)


#: ``{name}`` placeholders of tile URL templates (ours and other conventions, e.g. WMTS's ``{TileCol}``).
_PLACEHOLDER = re.compile(r"\{-?[A-Za-z_]+\}")
_KNOWN_PLACEHOLDERS = ("{z}", "{x}", "{y}", "{-y}", "{q}", "{s}")
_JOSM_SWITCH = re.compile(r"\{switch:([^}]*)\}")
_ANY_PLACEHOLDER = re.compile(r"\{[^{}]*\}")  # also JOSM's {!y}, {19-zoom}, {apikey}
#: JOSM's ``tms:`` / ``tms[max]:`` / ``tms[min,max]:`` before the URL of its imagery entries
_JOSM_PREFIX = re.compile(r"tms(?:\[(\d+)(?:,(\d+))?\])?:(?=[A-Za-z][A-Za-z0-9+.-]*://)", re.IGNORECASE)
_HOST_LIKE = re.compile(
    r"^(localhost|\d{1,3}(\.\d{1,3}){3}|\[[0-9A-Fa-f:.]+\]|([A-Za-z0-9-]+\.)+[A-Za-z]{2,})(:\d+)?$"
)
_IMAGE_MAGIC = (b"\x89PNG", b"\xff\xd8\xff", b"GIF8", b"II*\x00", b"MM\x00*", b"BM", b"\x00\x00\x00\x0cjP")
TEMPLATE_HELP = "{z}, {x} and {y} (or {-y} for TMS row order, or {q} for a Bing quadkey)"


def _josm_problem(s: str) -> str | None:
    """The message for a tile URL template as JOSM writes it (a ``tms[20]:`` prefix, ``{zoom}``),
    with the template zebra_gis takes and its options; None for another string."""
    prefix = _JOSM_PREFIX.match(s)
    zoom = "{zoom}" in s and "{x}" in s and ("{y}" in s or "{-y}" in s)
    if not (prefix or (zoom and _JOSM_SWITCH.search(s))):  # ({zoom} alone: template_problem's 'lacks {z}')
        return None
    fixed = (s[prefix.end():] if prefix else s).replace("{zoom}", "{z}")
    what, opts = [], []
    if zoom:
        what.append("lacks {z} (it has JOSM's {zoom})")
    if prefix:
        what.append(f"starts with JOSM's {prefix.group(0)!r}")
        if prefix.group(2) or prefix.group(1):
            opts.append(f"--max-zoom {prefix.group(2) or prefix.group(1)}")
    switch = _JOSM_SWITCH.search(fixed)
    if switch:
        what.append(f"has JOSM's {switch.group(0)}")
        fixed = fixed.replace(switch.group(0), "{s}")
        opts.insert(0, f"--subdomains {switch.group(1)}")
    # (redact_url parses no 'tms[20]:https://user:pw@host' as a URL: the prefix goes around it)
    shown = prefix.group(0) + redact_url(s[prefix.end():]) if prefix else redact_url(s)
    still = [p for p in dict.fromkeys(_ANY_PLACEHOLDER.findall(fixed)) if p not in _KNOWN_PLACEHOLDERS]
    if "{quadkey}" in still:  # a Bing quadkey: zebra_gis's {q}
        fixed = fixed.replace("{quadkey}", "{q}")
        still.remove("{quadkey}")
        what.append("has {quadkey} (zebra_gis's Bing quadkey is {q})")
    missing = [] if "{q}" in fixed else [p for p in ("{z}", "{x}", "{y}")  # ({q} names z, x and y)
                                         if p not in fixed and not (p == "{y}" and "{-y}" in fixed)]
    after = f"; zebra_gis does not fill in its {', '.join(still)}: write the value(s) in its place" if still else ""
    after += (f"; it lacks {', '.join(missing)} too: a tile URL template needs {TEMPLATE_HELP}" if missing else "")
    return (f"the tile URL template {shown!r} {', '.join(what)}: give {redact_url(fixed)!r}"
            + (f" with {' '.join(opts)}" if opts else "") + after)


def template_problem(s: Any) -> str | None:
    """Why ``s`` looks like a tile URL template but cannot be one; None when it is fine or no template.

    Parameters
    ----------
    s : str or path-like
        An ``--imagery`` value.

    Returns
    -------
    str or None
        A one-line message (problem and fix) when ``s`` has ``{...}`` placeholders but lacks
        ``{z}``/``{x}``/``{y}`` (e.g. ``https://host/{z}/{x}.png``), or is an ``http(s)://`` URL
        of a single PNG/JPEG/WebP image without placeholders, or is a template with a placeholder it
        does not fill in (Leaflet's ``{r}``, JOSM's ``{switch:a,b,c}``), or is written as JOSM writes
        it (``tms[20]:https://.../{zoom}/{x}/{y}.png``: the template to give instead);
        None otherwise (also for an existing file, whatever its name).
    """
    if not isinstance(s, str | os.PathLike):
        return None
    s = os.fspath(s)
    if not isinstance(s, str):
        return None
    if "://" not in s and Path(s).exists():
        return None
    found = _PLACEHOLDER.findall(s)
    josm = _josm_problem(s)
    if josm:
        return josm
    if is_xyz_template(s):
        switch = _JOSM_SWITCH.search(s)
        if switch:  # (left in the URL: a request to the host '{switch:a,b,c}.tile.example')
            values = switch.group(1)
            return (f"the tile URL template {redact_url(s)!r} has {switch.group(0)}, JOSM's list of servers, which "
                    f"zebra_gis writes as {{s}}: put {{s}} in its place and pass --subdomains {values} "
                    f"(subdomains={values!r})")
        unknown = [p for p in dict.fromkeys(found) if p not in _KNOWN_PLACEHOLDERS]
        if not unknown:
            return None
        hint = " ({r} is Leaflet's retina suffix: write '' or '@2x' in its place)" if "{r}" in unknown else ""
        return (f"the tile URL template {redact_url(s)!r} has {', '.join(unknown)}, which zebra_gis does not fill "
                f"in{hint}; it knows {', '.join(_KNOWN_PLACEHOLDERS)}")
    if found:
        missing = [p for p in ("{z}", "{x}", "{y}") if p not in s and not (p == "{y}" and "{-y}" in s)]
        return (
            f"the tile URL template {redact_url(s)!r} lacks {', '.join(missing) or '{z}/{x}/{y}'} "
            f"(it has {', '.join(dict.fromkeys(found))}); a tile URL template needs {TEMPLATE_HELP}, "
            "e.g. https://host/{z}/{x}/{y}.png"
        )
    parts = urllib.parse.urlsplit(s)
    if parts.scheme.lower() in ("http", "https") and Path(parts.path).suffix.lower() in (".png", ".jpg", ".jpeg", ".webp"):
        return (
            f"{redact_url(s)!r} is the URL of a single image, not a tile URL template; a tile URL template needs "
            f"{TEMPLATE_HELP}, e.g. https://host/{{z}}/{{x}}/{{y}}.png (a remote GeoTIFF/COG is given by its .tif URL)"
        )
    return None


def _missing_scheme(src: str, first: str) -> OptionError:
    return OptionError(
        f"the tile template {redact_url(src)!r} has no URL scheme and {first!r} is not a local folder; add "
        f"http:// or https:// (e.g. 'http://{redact_url(src)}'), or give an existing tile folder"
    )


def _looks_like_image(data: bytes) -> bool:
    """True when ``data`` starts like an image file (PNG, JPEG, GIF, TIFF, BMP, JPEG 2000, WebP)."""
    return data.startswith(_IMAGE_MAGIC) or (data[:4] == b"RIFF" and data[8:12] == b"WEBP")


def _what_came(data: bytes, ctype: str) -> str:
    """``text/html body b'<html>quota exceeded</html>'`` — a short description of a non-image body."""
    head = data[:48]
    more = "..." if len(data) > len(head) else ""
    return f"{ctype or 'no Content-Type'}, {len(data)} bytes: {head!r}{more}"


def is_tile_folder(path: Any) -> bool:
    """True when ``path`` is a directory laid out as ``{z}/{x}/{y}.png|jpg`` (numeric sub-folders).

    Parameters
    ----------
    path : object
        The imagery argument; anything that is not a path gives False. A numeric folder holding a
        numeric folder is enough (the tile files are not looked for).

    Returns
    -------
    bool
    """
    try:
        p = Path(path)
    except TypeError:
        return False
    if not p.is_dir():
        return False
    for z in p.iterdir():
        if z.is_dir() and z.name.isdigit():
            for x in z.iterdir():
                if x.is_dir() and x.name.isdigit():
                    return True
    return False


def subdomain_list(value: Any, *, option: str | None = None) -> list[str]:
    """The ``{s}`` values of a tile URL template, checked: a one-line :class:`OptionError` for an
    empty list or an empty value (``",,"`` was read as ``["a"]`` and an empty entry as ``""``).

    Parameters
    ----------
    value : str or sequence of str or None
        A string with commas is split at them (``"a,b,c"``, ``"mt0, mt1"``); one without is one
        value per character (``"abc"``, as Leaflet reads it); a sequence gives the values
        themselves. Each is stripped of spaces. None: the default ``"abc"``.
    option : str, optional
        The CLI option whose value this is (``--subdomains``): a string is then always split at
        commas (``mt0`` is one value) and the message names the option; default ``subdomains=``.

    Returns
    -------
    list of str
        The values, in order.

    Raises
    ------
    OptionError
        If there is no value, a value is empty, or one is not a string.
    """
    if value is None:
        value = "abc"
    if isinstance(value, str):
        values: list[Any] = value.split(",") if "," in value or option else list(value.strip())
    else:
        try:
            values = list(value)
        except TypeError:
            values = [value]
    example = f"{option} a,b,c" if option else 'subdomains="abc" or subdomains=["mt0", "mt1"]'
    shown = f"{option} {value!r}" if option else f"subdomains={value!r}"
    if not values:
        raise OptionError(f"{shown} gives no {{s}} value; give at least one, e.g. {example}")
    for v in values:
        if not isinstance(v, str):
            raise OptionError(f"{shown}: the {{s}} value {v!r} is not a string; give strings, e.g. {example}")
    out = [v.strip() for v in values]
    if not all(out):
        raise OptionError(f"{shown} has an empty {{s}} value; give non-empty values, comma-separated, e.g. {example}")
    return out


def open_xyz(s: str | os.PathLike, **options: Any) -> XYZSource:
    """Open a tile URL template or a local tile folder as an :class:`XYZSource` (see its options).

    Parameters
    ----------
    s : str or Path
        A tile URL / path template or a tile folder (``url_or_folder`` of :class:`XYZSource`).
    **options
        Keyword arguments of :class:`XYZSource` (``max_zoom``, ``cache_dir``, ``user_agent``...).

    Returns
    -------
    XYZSource
        A bad template or a missing folder raises as :class:`XYZSource` does
        (:class:`~zebra_gis.errors.OptionError`, :class:`~zebra_gis.errors.InputFileNotFoundError`).
    """
    return XYZSource(s, **options)


def ground_resolution(zoom: int, lat: float, *, tile_size: int = 256) -> float:
    """Web-Mercator ground resolution (m/px) at ``lat`` degrees for tiles of ``tile_size`` px.

    Parameters
    ----------
    zoom : int
        Tile zoom level.
    lat : float
        Latitude in degrees.
    tile_size : int, keyword-only
        Tile side in pixels (256; 512 for "retina" services).

    Returns
    -------
    float
        Metres per pixel on the ground.
    """
    return EARTH_CIRCUMFERENCE_RES * math.cos(math.radians(lat)) / 2.0**zoom * (256.0 / tile_size)


def zoom_for_gsd(gsd: float, lat: float, *, min_zoom: int = 0, max_zoom: int = 22, tile_size: int = 256) -> int:
    """Smallest zoom whose ground resolution at ``lat`` is ≤ ``gsd``, clamped to ``[min_zoom, max_zoom]``.

    Parameters
    ----------
    gsd : float
        Wanted ground resolution in metres per pixel; must be positive.
    lat : float
        Latitude in degrees (of the chip centre).
    min_zoom, max_zoom : int, keyword-only
        Bounds of the zoom returned (default 0 and 22).
    tile_size : int, keyword-only
        Tile side in pixels (256; 512 for "retina" services).

    Returns
    -------
    int

    Raises
    ------
    OptionError
        ``gsd`` not positive.
    """
    if not (gsd > 0 and math.isfinite(gsd)):  # NaN passed a `gsd <= 0` test: min_zoom, silently
        raise OptionError(f"gsd must be positive, got {gsd}")
    base = EARTH_CIRCUMFERENCE_RES * math.cos(math.radians(lat)) * (256.0 / tile_size)
    z = math.ceil(math.log2(base / gsd) - 1e-9) if base > gsd else 0
    return int(min(max(z, min_zoom), max_zoom))


def _default_cache_root() -> Path:
    """Per-user tile cache of all services: ``$XDG_CACHE_HOME/zebra_gis/tiles``."""
    root = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    return Path(root) / "zebra_gis" / "tiles"


def default_cache_dir(template: str) -> Path:
    """Per-user tile cache of a template: ``$XDG_CACHE_HOME/zebra_gis/tiles/<sha1(redacted template)[:16]>``.

    Parameters
    ----------
    template : str
        The tile URL template. It is hashed after :func:`redact_url`, so a new API key keeps the
        cache.

    Returns
    -------
    pathlib.Path
        Under ``~/.cache`` when ``XDG_CACHE_HOME`` is unset or empty; not created here.
    """
    # of the template with its keys redacted: a new API key keeps the cache (the tiles are the same)
    return _default_cache_root() / hashlib.sha1(redact_url(template).encode("utf-8")).hexdigest()[:16]


def prune_tile_cache(folder: str | os.PathLike, *, max_mb: float, keep_fraction: float = 0.9) -> dict[str, int]:
    """Delete the least recently used tiles of a cache folder until it holds at most ``max_mb``.

    A tile read from the cache is marked used (its modification time), so the tiles of the areas
    worked on stay and those of old runs go first. When the folder is over ``max_mb`` it is cut to
    ``keep_fraction * max_mb`` (not pruned again at the next tile). Leftover temporary files of an
    interrupted write (older than an hour) always go. Only the cache's own files are touched
    (``<z>/<x>/<y>.tile``, under a service folder for the per-user root, and their temporary
    files): anything else in the folder, the marker file and the remembered 404s (``y.missing``,
    empty; they expire by age) stay.

    Parameters
    ----------
    folder : str or Path
        A tile cache folder (``z/x/y.tile``; or the per-user root holding one folder per service).
    max_mb : float
        Size bound in megabytes (10**6 bytes); must be positive.
    keep_fraction : float
        Fraction of ``max_mb`` left after a prune, in (0, 1].

    Returns
    -------
    dict
        ``files`` and ``bytes`` kept, ``removed`` files and ``freed`` bytes.

    Raises
    ------
    OptionError
        ``max_mb`` not positive or ``keep_fraction`` out of range.
    """
    max_mb = check_number("max_mb", max_mb, low=0, low_open=True, option="--tile-cache-max-mb")
    keep_fraction = check_number("keep_fraction", keep_fraction, low=0, low_open=True, high=1)
    entries: list[tuple[float, int, str]] = []
    removed = freed = 0
    now = time.time()
    zoom_dirs = _cache_zoom_dirs(Path(folder))
    for x_dir in _cache_x_dirs(zoom_dirs):  # only z/x/ holds tiles
        try:
            names = os.listdir(x_dir)
        except OSError:  # removed meanwhile (another run's prune)
            continue
        for name in names:
            path = os.path.join(x_dir, name)
            tmp = _CACHE_TMP.match(name) is not None
            if not (tmp or _CACHE_FILE.match(name)):
                continue  # not ours: never touched
            try:
                st = os.stat(path)
            except OSError:
                continue
            if tmp:
                if now - st.st_mtime > 3600:  # an interrupted write's leftover
                    with contextlib.suppress(OSError):
                        os.unlink(path)
                        removed, freed = removed + 1, freed + st.st_size
                continue
            if st.st_size == 0:  # a remembered 404: no space, and its age is its expiry
                continue
            entries.append((st.st_mtime, st.st_size, path))
    total = sum(e[1] for e in entries)
    kept = len(entries)
    if total > max_mb * 1e6:
        target = keep_fraction * max_mb * 1e6
        entries.sort()
        for _mtime, size, path in entries:
            if total <= target:
                break
            try:
                os.unlink(path)
            except OSError:
                continue
            removed, freed, total, kept = removed + 1, freed + size, total - size, kept - 1
        for d in [*_cache_x_dirs(zoom_dirs), *zoom_dirs]:  # the x folders emptied, then the z folders
            with contextlib.suppress(OSError):
                d.rmdir()  # fails unless empty
    return {"files": kept, "bytes": int(total), "removed": removed, "freed": int(freed)}


#: The files of a tile cache: ``y.tile`` (the bytes served), ``y.missing`` (a remembered 404), and
#: the temporary files of writes (``.y.tile.<hex>.tmp``); nothing else in a folder is touched.
_CACHE_FILE = re.compile(r"^\d+\.(tile|missing)$")
_CACHE_TMP = re.compile(r"^\.\d+\.(tile|missing)\.[0-9a-f]{8}\.tmp$")
_SERVICE_DIR = re.compile(r"^[0-9a-f]{16}$")


def _cache_x_dirs(zoom_dirs: list[Path]) -> list[Path]:
    """The ``z/x`` folders (digits) of the cache's ``z`` folders."""
    out: list[Path] = []
    for z_dir in zoom_dirs:
        with contextlib.suppress(OSError):
            out.extend(d for d in z_dir.iterdir() if d.is_dir() and d.name.isdigit())
    return out


def _cache_zoom_dirs(folder: Path) -> list[Path]:
    """The ``z`` folders of a tile cache: ``folder/<z>``, or for the per-user root
    ``folder/<service hash>/<z>``."""
    out: list[Path] = []
    try:
        children = list(folder.iterdir())
    except OSError:
        return out
    for d in children:
        if not d.is_dir():
            continue
        if d.name.isdigit():
            out.append(d)
        elif _SERVICE_DIR.match(d.name):
            with contextlib.suppress(OSError):
                out.extend(z for z in d.iterdir() if z.is_dir() and z.name.isdigit())
    return out


#: Marker file of an explicit tile cache folder: which template (redacted) its tiles belong to.
CACHE_MARKER = "zebra_gis_tile_cache.json"


def _claim_cache_dir(folder: Path, template: str) -> None:
    """Refuse a tile cache folder that holds the tiles of another template; mark it as ours.

    The cache layout is ``z/x/y`` without the service in it, so one folder given to two services
    would serve the tiles (and the "missing" markers) of one for the other. API keys are redacted
    before the comparison: a new key for the same service keeps its cache.
    """
    import json

    key = redact_url(template)
    marker = folder / CACHE_MARKER
    try:
        if marker.is_file():
            have = json.loads(marker.read_text(encoding="utf-8")).get("template")
            if have != key:
                raise OptionError(f"the tile cache folder {str(folder)!r} holds the tiles of {have!r}, not of "
                                  f"{key!r}; give each tile service its own --tile-cache folder")
            return
        if folder.exists() and not folder.is_dir():
            raise OptionError(f"the tile cache {str(folder)!r} is a file, not a folder; choose another --tile-cache")
        if folder.is_dir() and any(q.name.isdigit() and q.is_dir() for q in folder.iterdir()):
            log.warning("the tile cache folder %s holds tiles but no record of their service; it is now marked "
                        "as the cache of %s: if the tiles came from another service, delete the folder", folder, key)
        folder.mkdir(parents=True, exist_ok=True)
        marker.write_text(json.dumps({"template": key}), encoding="utf-8")
    except (OSError, ValueError, AttributeError) as exc:
        if isinstance(exc, OptionError):
            raise
        log.warning("cannot check or mark the tile cache folder %s (%s); tiles are still cached there", folder,
                    exception_summary(exc))


def default_user_agent() -> str:
    """``zebra_gis/<version> (+https://github.com/zebra-gis/zebra_gis)`` (tile policies want one)."""
    from zebra_gis import __version__

    return f"zebra_gis/{__version__} (+https://github.com/zebra-gis/zebra_gis)"


def redact_url(url: str) -> str:
    """``url`` with the values of key/token-like query parameters replaced by ``***``.

    A ``user:password@`` in the host part becomes ``***@`` too; a value that is a template
    placeholder (``{key}``) is kept.

    Parameters
    ----------
    url : str
        A URL or URL template; one that cannot be parsed is returned unchanged.

    Returns
    -------
    str
    """
    try:
        parts = urllib.parse.urlsplit(url)
    except ValueError:
        return url
    if "@" in parts.netloc:  # user:password@host
        parts = parts._replace(netloc="***@" + parts.netloc.rsplit("@", 1)[1])
    if not parts.query:
        return urllib.parse.urlunsplit(parts)
    q = []
    for item in parts.query.split("&"):
        k, sep, v = item.partition("=")
        q.append(f"{k}{sep}***" if sep and _SECRET_PARAMS.search(k) and not v.startswith("{") else item)
    return urllib.parse.urlunsplit(parts._replace(query="&".join(q)))


def _to_pyproj(crs: Any) -> CRS:
    if isinstance(crs, CRS):
        return crs
    if hasattr(crs, "to_wkt"):
        return CRS.from_wkt(crs.to_wkt())
    return CRS.from_user_input(crs)


def retry_after_s(value: str | None) -> float | None:
    """Seconds an HTTP ``Retry-After`` header asks to wait (a number or an HTTP date); None when
    absent or unreadable."""
    if not value:
        return None
    value = value.strip()
    try:
        return max(0.0, float(value))
    except ValueError:
        pass
    try:
        when = email.utils.parsedate_to_datetime(value)
    except (TypeError, ValueError):
        return None
    return max(0.0, when.timestamp() - time.time())


def _complete(data: bytes) -> bool:
    """Cheap truncation check for PNG (IEND chunk) and JPEG (EOI marker); other formats pass."""
    if data.startswith(b"\x89PNG\r\n\x1a\n"):
        return b"IEND" in data[-32:]
    if data.startswith(b"\xff\xd8"):
        return b"\xff\xd9" in data[-32:]
    return True


def _uniform(rgb: np.ndarray, valid: np.ndarray) -> bool:
    """True when the valid pixels of a tile are one colour (within :data:`PLACEHOLDER_MAX_RANGE`)."""
    if valid.mean() < 0.25:
        return False  # (mostly) transparent: the tile says "no data" itself where it is
    px = rgb[valid] if not valid.all() else rgb.reshape(-1, rgb.shape[-1])
    return bool((px.max(axis=0).astype(int) - px.min(axis=0) <= PLACEHOLDER_MAX_RANGE).all())


#: Largest tile answer read (bytes): a 512² PNG with alpha is under 1.1 MB uncompressed.
MAX_TILE_BYTES = 16 * 1024 * 1024
#: Largest side a tile may declare, in tile sides (a 256 px service sending 512 px @2x tiles is
#: fine; a 76 kB PNG declaring 20,000² px, which decodes to 1.2 GB, is not).
MAX_TILE_SIDES = 4


def _tiff_grey_alpha(data: bytes, grey: np.ndarray) -> np.ndarray:
    """Grey + alpha of a 2-sample TIFF tile as ``(H, W, 2)``; ``grey`` unchanged for any other TIFF.

    OpenCV decodes a 2-sample (grey + alpha) TIFF as one grey channel and drops the alpha (an 8x8
    tile with alpha on 32 pixels gave 64 valid pixels); GDAL reads both samples."""
    import warnings

    from rasterio.errors import NotGeoreferencedWarning, RasterioError
    from rasterio.io import MemoryFile

    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", NotGeoreferencedWarning)
            with MemoryFile(data) as mem, mem.open() as ds:
                if ds.count != 2 or (ds.height, ds.width) != grey.shape:
                    return grey
                bands = ds.read()
    except RasterioError:
        return grey
    return np.ascontiguousarray(np.moveaxis(bands, 0, -1))


def _decode(data: bytes, *, max_pixels: int) -> tuple[np.ndarray, np.ndarray] | None:
    """Decode tile bytes to ``(rgb uint8 (H, W, 3), valid (H, W))``; None when undecodable, of a
    format whose header :func:`~zebra_gis.limits.declared_image_size` does not read (OpenCV would
    decode a 3,000² Radiance HDR of 588 kB), or declaring more than ``max_pixels`` (a
    decompression bomb): those are never decoded."""
    size = declared_image_size(data) if data else None
    if size is None or size[0] * size[1] > max_pixels or not _complete(data):
        return None
    try:
        arr: np.ndarray | None = cv2.imdecode(np.frombuffer(data, np.uint8), cv2.IMREAD_UNCHANGED)
    except cv2.error:  # OpenCV's own limits (a header of 65,500² px it refuses to allocate)
        return None
    if arr is None or arr.size == 0:
        return None
    if arr.ndim == 2 and data[:4] in (b"II*\x00", b"MM\x00*"):
        arr = _tiff_grey_alpha(data, arr)
    if arr.dtype != np.uint8:
        arr = (arr.astype(np.float32) * (255.0 / float(np.iinfo(arr.dtype).max if arr.dtype.kind in "ui" else 1.0)))
        arr = np.clip(arr, 0, 255).astype(np.uint8)
    if arr.ndim == 2:
        rgb = np.repeat(arr[:, :, None], 3, axis=2)
        valid = np.ones(arr.shape, bool)
    elif arr.shape[2] == 4:
        rgb = cv2.cvtColor(arr, cv2.COLOR_BGRA2RGB)
        valid = arr[:, :, 3] > 0
    elif arr.shape[2] == 3:
        rgb = cv2.cvtColor(arr, cv2.COLOR_BGR2RGB)
        valid = np.ones(arr.shape[:2], bool)
    elif arr.shape[2] == 2:  # grey + alpha
        rgb = np.repeat(arr[:, :, :1], 3, axis=2)
        valid = arr[:, :, 1] > 0
    else:
        return None
    return np.ascontiguousarray(rgb), valid


@dataclass(frozen=True)
class TileFetchResult:
    """Outcome of fetching one tile.

    ``kind`` is ``"ok"``, ``"missing"`` (404/410/204 or absent file), ``"corrupt"``
    (undecodable image, e.g. truncated), ``"not_image"`` (a body that is no image at all, e.g. an
    HTML error page served with HTTP 200; ``detail`` names the URL, the content type and the
    first bytes), ``"placeholder"`` (an image that stands for "no imagery here": one colour, or
    the very bytes another tile address was answered with), ``"unreachable"`` (connection error
    / timeout / 5xx after retries) or ``"denied"`` (401/403).
    """

    tile: mercantile.Tile
    kind: str
    rgb: np.ndarray | None = None
    valid: np.ndarray | None = None
    detail: str = ""
    from_cache: bool = False
    digest: bytes = b""


class _Unreachable(Exception):
    pass


# --------------------------------------------------------------------------------------------
# the source


class XYZSource:
    """An :class:`~zebra_gis.imagery.source.ImagerySource` over XYZ tiles (URL template or folder).

    Parameters
    ----------
    url_or_folder : str or Path
        A template with ``{z}``, ``{x}``, ``{y}`` (``{-y}`` for TMS row order, ``{q}`` for a Bing
        quadkey, ``{s}`` for a subdomain), e.g. ``https://tile.example.org/{z}/{x}/{y}.png``; a
        local template without scheme (``tiles/{z}/{x}/{y}.png``) or ``file://`` URL; or a folder
        laid out as ``{z}/{x}/{y}.png|jpg``.
    max_zoom : int, optional
        Highest zoom to use (finer chips are upsampled from it). Default: the deepest zoom folder
        for folders, 19 for URLs.
    min_zoom : int
        Lowest zoom to use.
    tile_size : int
        Tile side in pixels (256; 512 for "retina" services). Decoded tiles of another size are
        resized to it.
    cache_dir : str, Path, False or None
        Disk cache folder; None: :func:`default_cache_dir` of the template; False: no disk cache.
        Not used for local tiles. Tiles do not expire: delete the folder to refresh it.
    cache_max_mb : float, optional
        Size bound of the disk cache in MB, kept by :func:`prune_tile_cache` (least recently used
        tiles first) when the source closes after writing to it. Default: ``DEFAULT_CACHE_MAX_MB``
        (1024) for the per-user cache, counted over all its services; no bound for an explicit
        ``cache_dir`` (a bound given applies to that folder). 0: no bound.
    user_agent : str, optional
        HTTP User-Agent (default :func:`default_user_agent`). Many services (e.g. OSM's) block
        anonymous clients: set one that identifies your application.
    timeout_s : float
        Socket timeout of one request (connect / each read).
    retries : int
        Extra attempts after a 429 / 5xx / timeout / connection error.
    backoff_s : float
        First retry delay; doubled at each retry. A ``Retry-After`` header (seconds or HTTP date)
        replaces it when longer; one beyond ``max_retry_after_s`` fails the tile at once.
    max_concurrency : int
        Parallel downloads.
    max_tiles : int
        Largest number of tiles one chip may need (a guard against huge downloads from a wrong
        ``gsd`` / ``size_m``); more raises :class:`ImageryError`.
    attribution : str, optional
        Attribution text to show with results (recorded in the pipeline's ``run_info``). Default:
        ``attribution.txt`` of a folder, "© OpenStreetMap contributors" for openstreetmap.org
        tiles, else None.
    headers : mapping, optional
        Extra HTTP headers (e.g. ``{"Referer": ...}`` or an API key header).
    subdomains : str or sequence of str
        Values of ``{s}`` used in turn (default ``"abc"``; ``"a,b,c"`` is split at the commas,
        ``"abc"`` gives one value per character): an empty one raises :class:`OptionError`
        (:func:`subdomain_list`).
    bounds : (W, S, E, N), optional
        Extent of the imagery in degrees, if known (URLs default to the whole Web-Mercator world,
        folders to the extent of their deepest zoom).
    resampling : str or Resampling
        Warp resampling into chips (bilinear by default, as :class:`GeoTiffSource`).
    max_retry_after_s : float
        Longest ``Retry-After`` wait honoured; a longer one is a rate limit reported at once
        (waiting less and asking again only repeats the refusal).

    Attributes
    ----------
    stats : dict
        ``requests`` (HTTP requests sent, retries included), ``cache_hits`` (tiles from the disk
        cache), ``memory_hits``, ``files`` (local tile files read), ``retries``, ``failures``
        (tiles left blank), ``missing`` (404-like), ``corrupt`` (undecodable), ``not_image`` (a body
        that is no image, e.g. an HTML error page), ``placeholder`` (an image standing for "no
        imagery": one colour, or the same bytes as another tile), ``bytes`` (downloaded), ``tiles`` (tiles used in
        chips), ``chips`` (chips that needed tiles), ``empty_chips`` (of those, chips none of whose
        tiles could be used), ``cache_pruned`` (files removed from the disk cache to keep
        ``cache_max_mb``).

    Raises
    ------
    OptionError
        A template with placeholders but without ``{z}``/``{x}``/``{y}`` (or ``{-y}``/``{q}``), a
        single-image URL, a host name without ``http(s)://``, or an option out of range.
    InputFileNotFoundError
        A tile folder, or the folder of a local template, that does not exist.
    ImageryError
        A folder without tiles, or an unsupported URL scheme.
    """

    def __init__(
        self,
        url_or_folder: str | os.PathLike,
        *,
        max_zoom: int | None = None,
        min_zoom: int = 0,
        tile_size: int = 256,
        cache_dir: str | os.PathLike | bool | None = None,
        cache_max_mb: float | None = None,
        user_agent: str | None = None,
        timeout_s: float = 10.0,
        retries: int = 3,
        backoff_s: float = 0.5,
        max_concurrency: int = 4,
        max_tiles: int = 256,
        attribution: str | None = None,
        headers: dict[str, str] | None = None,
        subdomains: str | list[str] | tuple[str, ...] = "abc",
        bounds: tuple[float, float, float, float] | None = None,
        resampling: Resampling | str = "bilinear",
        max_retry_after_s: float = 60.0,
    ):
        src = os.fspath(url_or_folder)
        self._local = False
        problem = template_problem(src)
        if problem is not None:
            raise OptionError(problem)
        if is_xyz_template(src):
            template = src
            try:
                parts = urllib.parse.urlsplit(src)
                parts.hostname  # noqa: B018  (raises on a bad host, e.g. an unclosed IPv6 bracket)
            except ValueError as exc:  # ("Invalid IPv6 URL": a traceback from urllib)
                raise OptionError(f"the tile URL template {redact_url(src)!r} is not a valid URL ({exc}); give one "
                                  "like https://host/{z}/{x}/{y}.png (an IPv6 host in brackets: http://[::1]:8080/...)"
                                  ) from None
            scheme = parts.scheme.lower()
            if scheme == "file":
                template = urllib.parse.unquote(parts.path)
                self._local = True
            elif scheme in ("http", "https"):
                pass
            elif len(scheme) > 1:
                first = src.split("/", 1)[0]
                if _HOST_LIKE.match(first):  # "localhost:8080/{z}/..." parses as scheme "localhost"
                    raise _missing_scheme(src, first)
                raise ImageryError(f"unsupported tile URL scheme {scheme!r} in {src!r}; use http(s):// or a local folder")
            else:
                self._local = True
            if self._local:
                self._check_local_template(src, template)
        else:
            p = Path(src)
            if not p.exists():
                raise InputFileNotFoundError(
                    f"tile folder {src!r} does not exist and is not a tile URL template; give a folder laid out as "
                    "{z}/{x}/{y}.png or a URL with {z}/{x}/{y}"
                )
            if not is_tile_folder(p):
                raise ImageryError(
                    f"{src!r} is not a tile folder (no {{z}}/{{x}}/{{y}}.png|jpg inside); give a GeoTIFF or a tile folder"
                )
            template = str(p / "{z}" / "{x}" / ("{y}" + self._folder_ext(p)))
            self._local = True
        if tile_size <= 0 or max_tiles <= 0 or max_concurrency <= 0 or retries < 0 or timeout_s <= 0:
            raise OptionError("tile_size, max_tiles, max_concurrency and timeout_s must be positive and retries >= 0")
        cache_max_mb = check_number("cache_max_mb", cache_max_mb, low=0, none_ok=True, option="--tile-cache-max-mb",
                                    example="1024 (0: no bound)")
        self.template = template
        self.name = redact_url(src if not self._local else template)
        self.crs: CRS = _WEB_MERCATOR
        self.tile_size = int(tile_size)
        self.min_zoom = int(min_zoom)
        folder_zooms = self._folder_zooms() if self._local else []
        #: the service's max zoom was not given: the URL default (19) is used
        self.max_zoom_assumed = max_zoom is None and not folder_zooms
        if max_zoom is None:
            max_zoom = max(folder_zooms) if folder_zooms else _DEFAULT_MAX_ZOOM_URL
        if max_zoom < min_zoom:
            raise OptionError(f"max_zoom ({max_zoom}) is below min_zoom ({min_zoom})")
        self.max_zoom = int(max_zoom)
        self.timeout_s = float(timeout_s)
        self.retries = int(retries)
        self.backoff_s = float(backoff_s)
        self.max_retry_after_s = float(max_retry_after_s)
        self.max_concurrency = int(max_concurrency)
        self.max_tiles = int(max_tiles)
        self.resampling = resampling_from(resampling)
        self.user_agent = user_agent or default_user_agent()
        self.headers = {"User-Agent": self.user_agent, **(headers or {})}
        for key, value in self.headers.items():  # (http.client: a ValueError traceback at the first tile)
            if any(c in f"{key}{value}" for c in "\r\n\0"):
                raise OptionError(f"the HTTP header {key!r} has a line break or NUL in its name or value "
                                  f"({str(value)[:60]!r}); give it on one line")
        self.subdomains = subdomain_list(subdomains)
        self.host = "" if self._local else (urllib.parse.urlsplit(template).hostname or "")
        #: folder whose size ``cache_max_mb`` bounds, and the bound in MB (None: no bound)
        self._prune_root: Path | None = None
        self.cache_max_mb: float | None = None
        if cache_dir is False or self._local:
            self.cache_dir: Path | None = None
        elif cache_dir is None or cache_dir is True:
            self.cache_dir = default_cache_dir(template)
            self.cache_max_mb = DEFAULT_CACHE_MAX_MB if cache_max_mb is None else float(cache_max_mb)
            self._prune_root = _default_cache_root()
        else:
            self.cache_dir = Path(cache_dir)
            _claim_cache_dir(self.cache_dir, template)
            self.cache_max_mb = None if cache_max_mb is None else float(cache_max_mb)
            self._prune_root = self.cache_dir
        if not self.cache_max_mb:
            self.cache_max_mb = None
        self._cache_written = 0  # bytes written to the disk cache by this source
        self._cache_warned = False  # a failed cache write warned about once
        self.attribution = attribution if attribution is not None else self._default_attribution()
        if bounds is None and self._local and folder_zooms:
            bounds = self._folder_bounds(max(folder_zooms))
        if bounds is None:
            bounds = (-180.0, -_MAX_LAT, 180.0, _MAX_LAT)
        w, s, e, n = (float(v) for v in bounds)
        s, n = max(s, -_MAX_LAT), min(n, _MAX_LAT)
        self._bounds_ll = (w, s, e, n)
        x0, y0 = mercantile.xy(w, s)
        x1, y1 = mercantile.xy(e, n)
        self.bounds: tuple[float, float, float, float] = (float(x0), float(y0), float(x1), float(y1))
        self.stats: dict[str, int] = dict(
            requests=0, cache_hits=0, memory_hits=0, files=0, retries=0, failures=0, missing=0, corrupt=0,
            not_image=0, placeholder=0, bytes=0, tiles=0, chips=0, empty_chips=0, max_zoom=self.max_zoom, tile_size=self.tile_size,
            cache_pruned=0,
        )
        self._warned_empty = False
        self._lock = threading.Lock()
        # tile bytes' digest -> first tile address (the newest _DIGESTS_KEPT)
        self._first_address: OrderedDict[bytes, tuple[int, int, int]] = OrderedDict()
        self._placeholders: set[bytes] = set()  # digests of images served for several tile addresses
        self._mem: OrderedDict[tuple[int, int, int], tuple[np.ndarray, np.ndarray, bytes]] = OrderedDict()
        self._pool: ThreadPoolExecutor | None = None
        self._ever_ok = False
        self._closed = False
        self._stop = threading.Event()  # set by close(): the retry waits end at once (Ctrl-C)
        self._max_tile_pixels = (MAX_TILE_SIDES * self.tile_size) ** 2
        self._tile_deadline_s = 3.0 * self.timeout_s  # a whole tile's answer: three socket timeouts
        log.debug("XYZ source %s (zoom %d..%d, cache %s)", self.name, self.min_zoom, self.max_zoom, self.cache_dir)

    # -- folder helpers ---------------------------------------------------------------------------
    @staticmethod
    def _check_local_template(src: str, template: str) -> None:
        """Raise when the folder part of a local tile template does not exist.

        Raises
        ------
        OptionError
            The template has no scheme and starts with a host name (``127.0.0.1:9/{z}/...``).
        InputFileNotFoundError
            The folder before the first placeholder does not exist.
        """
        prefix = template[: template.index("{")]
        root = prefix if prefix.endswith(("/", os.sep)) else os.path.dirname(prefix)
        if not root or Path(root).is_dir():
            return
        first = src.split("/", 1)[0]
        if "://" not in src and _HOST_LIKE.match(first):
            raise _missing_scheme(src, first)
        raise InputFileNotFoundError(
            f"tile folder {root.rstrip('/' + os.sep) or root!r} of the template {redact_url(src)!r} does not exist; "
            "check the path "
            "(or add http:// or https:// for a tile service)"
        )

    @staticmethod
    def _folder_ext(p: Path) -> str:
        for z in sorted((d for d in p.iterdir() if d.is_dir() and d.name.isdigit()), key=lambda d: -int(d.name)):
            for x in z.iterdir():
                if x.is_dir():
                    for f in x.iterdir():
                        if f.suffix.lower() in _TILE_EXTS and f.stem.isdigit():
                            return f.suffix
        raise ImageryError(f"tile folder {str(p)!r} holds no .png/.jpg tiles; check the folder")

    def _folder_root(self) -> Path | None:
        if "{z}" not in self.template:
            return None
        return Path(self.template.split("{z}")[0])

    def _folder_zooms(self) -> list[int]:
        root = self._folder_root()
        if root is None or not root.is_dir():
            return []
        return sorted(int(d.name) for d in root.iterdir() if d.is_dir() and d.name.isdigit())

    def _folder_bounds(self, z: int) -> tuple[float, float, float, float] | None:
        root = self._folder_root()
        assert root is not None  # called with one of _folder_zooms(), which a folder has
        tms = "{-y}" in self.template
        xs, ys = [], []
        for xd in (root / str(z)).iterdir():
            if xd.is_dir() and xd.name.isdigit():
                for f in xd.iterdir():
                    if f.stem.isdigit():
                        xs.append(int(xd.name))
                        y = int(f.stem)
                        ys.append((2**z - 1 - y) if tms else y)
        if not xs:
            return None
        ul = mercantile.bounds(min(xs), min(ys), z)
        lr = mercantile.bounds(max(xs), max(ys), z)
        return (ul.west, lr.south, lr.east, ul.north)

    def _default_attribution(self) -> str | None:
        if self._local:
            root = self._folder_root()
            f = root / "attribution.txt" if root is not None else None
            if f is not None and f.is_file():
                return f.read_text(encoding="utf-8").strip() or None
            return None
        if self.host.endswith("openstreetmap.org"):
            return "© OpenStreetMap contributors"
        return None

    # -- metadata ----------------------------------------------------------------------------------
    @property
    def local(self) -> bool:
        """True for a folder of tiles on disk (no requests, no cache)."""
        return self._local

    def finest_gsd_m(self, lat: float) -> float:
        """Ground resolution (m/px) of the finest zoom served (``max_zoom``) at ``lat`` degrees."""
        return ground_resolution(self.max_zoom, float(lat), tile_size=self.tile_size)

    def bounds_lonlat(self) -> tuple[float, float, float, float]:
        """``(W, S, E, N)`` in degrees (the whole Web-Mercator world for URLs without ``bounds``)."""
        return self._bounds_ll

    def tile_url(self, tile: mercantile.Tile) -> str:
        """The URL (or path) of one tile."""
        x, y, z = tile.x, tile.y, tile.z
        s = self.subdomains[(x + y) % len(self.subdomains)]
        out = self.template.replace("{z}", str(z)).replace("{x}", str(x)).replace("{y}", str(y))
        out = out.replace("{-y}", str(2**z - 1 - y)).replace("{s}", s)
        if "{q}" in out:
            out = out.replace("{q}", mercantile.quadkey(x, y, z))
        return out

    def _footprint_lonlat(self, center, size_m: float, crs: CRS) -> tuple[np.ndarray, np.ndarray]:
        xs, ys = chip_footprint(center, size_m)
        lon, lat = transformer(crs, "EPSG:4326").transform(xs, ys)
        lon, lat = np.asarray(lon, float), np.asarray(lat, float)
        if not (np.all(np.isfinite(lon)) and np.all(np.isfinite(lat))):
            raise ImageryError(
                f"chip at {tuple(center)} cannot be transformed to lon/lat from {crs.to_string()}; "
                "check the chip CRS and coordinates"
            )
        return lon, lat

    def plan_chip(self, center, *, size_m: float, gsd: float, crs: Any) -> tuple[int, list[mercantile.Tile]]:
        """The zoom and the tiles a chip needs (no download). Raises :class:`ImageryError` over ``max_tiles``."""
        dst = _to_pyproj(crs)
        lon, lat = self._footprint_lonlat(center, size_m, dst)
        if np.max(np.abs(lat)) > _MAX_LAT:
            raise ImageryError(
                f"chip at lat {float(np.mean(lat)):.3f} lies beyond Web Mercator's ±85.05°; use a GeoTIFF there"
            )
        clat = float(np.mean(lat))
        z = zoom_for_gsd(gsd, clat, min_zoom=self.min_zoom, max_zoom=self.max_zoom, tile_size=self.tile_size)
        # margin: 2 tile pixels for the resampling kernel
        m_deg = 2 * ground_resolution(z, clat, tile_size=self.tile_size) / 111_320.0
        m_lon = m_deg / max(math.cos(math.radians(clat)), 1e-6)
        lon, _ = _unwrap(lon, 360.0)
        w, e = float(lon.min()) - m_lon, float(lon.max()) + m_lon
        s, n = max(float(lat.min()) - m_deg, -_MAX_LAT), min(float(lat.max()) + m_deg, _MAX_LAT)
        # across the antimeridian: west > east, which mercantile splits into the tiles either side
        w, e = (w + 360.0 if w < -180.0 else w), (e - 360.0 if e > 180.0 else e)
        tiles = list(mercantile.tiles(w, s, e, n, [z]))
        if len(tiles) > self.max_tiles:
            raise ImageryError(
                f"a {size_m:g} m chip at {gsd:g} m/px needs {len(tiles)} tiles at zoom {z}, more than "
                f"max_tiles={self.max_tiles}; use a coarser gsd or a smaller chip, or raise max_tiles "
                f"(XYZSource(..., max_tiles={len(tiles)}))"
            )
        return z, tiles

    def _footprint_merc(self, center, size_m: float, crs: Any) -> tuple[np.ndarray, np.ndarray]:
        dst = _to_pyproj(crs)
        xs, ys = chip_footprint(center, size_m)
        mx, my = transformer(dst, _WEB_MERCATOR).transform(xs, ys)
        return np.asarray(mx, float), np.asarray(my, float)

    def coverage_fraction(self, center, size_m: float, crs: Any) -> float:
        """Fraction (0..1) of the chip footprint inside :attr:`bounds` (missing tiles not counted)."""
        from shapely.geometry import Polygon, box

        mx, my = self._footprint_merc(center, size_m, crs)
        if not (np.all(np.isfinite(mx)) and np.all(np.isfinite(my))):
            return 0.0
        mx, crossed = _unwrap(mx, 2 * _HALF_WORLD)
        fp = Polygon(np.column_stack([mx, my]))
        if not fp.is_valid or fp.area <= 0:
            return 0.0
        x0, y0, x1, y1 = self.bounds
        inside = fp.intersection(box(x0, y0, x1, y1)).area
        if crossed:  # the part east of the antimeridian, against the bounds moved one world east
            inside += fp.intersection(box(x0 + 2 * _HALF_WORLD, y0, x1 + 2 * _HALF_WORLD, y1)).area
        return float(inside / fp.area)

    def covers(self, center, size_m: float, crs: Any) -> bool:
        """True when the chip footprint lies (to 1e-6) inside :attr:`bounds`."""
        return self.coverage_fraction(center, size_m, crs) >= 1.0 - 1e-6

    # -- fetching ----------------------------------------------------------------------------------
    def _count(self, key: str, n: int = 1) -> None:
        with self._lock:
            self.stats[key] += n

    def _cache_path(self, t: mercantile.Tile) -> Path | None:
        if self.cache_dir is None:
            return None
        return self.cache_dir / str(t.z) / str(t.x) / f"{t.y}.tile"

    def _cache_put(self, path: Path, data: bytes) -> None:
        tmp = path.with_name(f".{path.name}.{uuid.uuid4().hex[:8]}.tmp")
        try:
            path.parent.mkdir(parents=True, exist_ok=True)
            with open(tmp, "wb") as fh:
                fh.write(data)
            os.replace(tmp, path)
            with self._lock:
                self._cache_written += len(data)
        except OSError as exc:  # a read-only / full cache must not break the run
            try:
                tmp.unlink(missing_ok=True)  # a full disk leaves a partial temporary file
            except OSError:
                pass
            with self._lock:
                first, self._cache_warned = not self._cache_warned, True
            (log.warning if first else log.debug)(
                "cannot write tile cache %s: %s%s", path, exc,
                "; going on without caching (further failures at debug level)" if first else "")

    def _download(self, url: str) -> tuple[str, bytes, str]:
        """GET with retries; returns ``(kind, bytes, content type)``; raises :class:`_Unreachable`."""
        attempt = 0
        while True:
            delay = self.backoff_s * (2**attempt)
            req = urllib.request.Request(url, headers=self.headers)
            self._count("requests")
            try:
                with urllib.request.urlopen(req, timeout=self.timeout_s) as resp:
                    status = resp.status
                    ctype = resp.headers.get("Content-Type", "") if resp.headers else ""
                    # the socket timeout bounds each read, not the tile: a server dripping it byte by
                    # byte, or declaring gigabytes, is cut off
                    data = read_body(resp, max_bytes=MAX_TILE_BYTES, deadline_s=self._tile_deadline_s,
                                     stop=self._stop)
                if status in _MISSING_STATUS:
                    return "missing", b"", ctype
                self._count("bytes", len(data))
                return "ok", data, ctype
            except urllib.error.HTTPError as exc:
                status = exc.code
                exc.close()  # its body unread: a 503 dripping one hung the tile past its deadline
                if status in _MISSING_STATUS:
                    return "missing", b"", ""
                if status in _DENIED_STATUS:
                    return "denied", f"HTTP {status}".encode(), ""
                if status not in _RETRY_STATUS and not 500 <= status < 600:
                    return "missing", f"HTTP {status}".encode(), ""
                ra = retry_after_s(exc.headers.get("Retry-After") if exc.headers else None)
                if ra is not None and ra > self.max_retry_after_s:
                    # waiting capped at max_retry_after_s and asking again only repeats the refusal
                    raise _Unreachable(f"HTTP {status}: rate-limited, the service asks to wait {ra:.0f} s "
                                       "(retry later)") from None
                if ra is not None:
                    delay = max(delay, ra)
                why = f"HTTP {status}"
            except BodyTooLarge as exc:
                return "corrupt", f"{redact_url(url)}: {exc}".encode(), ""
            except BodyTooSlow as exc:
                why = str(exc)
            except TimeoutError as exc:
                why = f"timeout after {self.timeout_s:g} s ({exc})"
            except (urllib.error.URLError, ConnectionError, http.client.HTTPException, OSError) as exc:
                reason = getattr(exc, "reason", exc)
                if isinstance(reason, TimeoutError | socket.timeout):
                    why = f"timeout after {self.timeout_s:g} s"
                else:
                    why = f"{type(reason).__name__}: {reason}"
            if attempt >= self.retries or self._closed:
                raise _Unreachable(why)
            attempt += 1
            self._count("retries")
            log.debug("tile %s: %s; retry %d/%d in %.2f s", redact_url(url), why, attempt, self.retries, delay)
            if self._stop.wait(delay):
                raise _Unreachable(f"{why} (stopped: the source was closed)")

    def fetch_tile(self, tile: mercantile.Tile) -> TileFetchResult:
        """Get one decoded tile (memory, disk cache, file or network), never raising for a bad tile."""
        key = (tile.z, tile.x, tile.y)
        with self._lock:
            hit = self._mem.get(key)
            if hit is not None:
                self._mem.move_to_end(key)
                self.stats["memory_hits"] += 1
        if hit is not None:
            if hit[2] in self._placeholders:  # its bytes have since come for another address too
                return self._fail(tile, "placeholder", "the same image as other tiles", digest=hit[2])
            return TileFetchResult(tile, "ok", hit[0], hit[1], from_cache=True, digest=hit[2])
        url = self.tile_url(tile)
        cpath = self._cache_path(tile)
        data: bytes | None = None
        dec = None
        ctype = ""
        from_cache = False
        if self._local:
            self._count("files")
            try:
                data = Path(url).read_bytes()
            except FileNotFoundError:
                return self._fail(tile, "missing", "no tile file")
            except OSError as exc:
                return self._fail(tile, "corrupt", str(exc))
        else:
            if cpath is not None:
                marker = cpath.with_suffix(".missing")
                if marker.exists():
                    if time.time() - marker.stat().st_mtime < MISSING_MAX_AGE_S:
                        self._count("cache_hits")
                        return self._fail(tile, "missing", "404 (cached)")
                    with contextlib.suppress(OSError):  # an old 404: the service may have the tile now
                        marker.unlink()
                if cpath.exists():
                    try:
                        data = cpath.read_bytes()
                        from_cache = True
                        with contextlib.suppress(OSError):  # used now: the last a prune removes
                            os.utime(cpath)
                    except OSError:
                        data = None
                    dec = _decode(data, max_pixels=self._max_tile_pixels) if data is not None else None
                    if data is not None and dec is None:  # a damaged cache file: dropped, fetched again
                        log.info("tile %d/%d/%d: damaged cache file dropped; fetching it again", *key)
                        with contextlib.suppress(OSError):
                            cpath.unlink()
                        data, from_cache = None, False
            if data is None:
                try:
                    kind, data, ctype = self._download(url)
                except _Unreachable as exc:
                    return self._fail(tile, "unreachable", str(exc))
                if kind == "missing":
                    if cpath is not None and not data:  # a real 404/410/204: remember it
                        self._cache_put(cpath.with_suffix(".missing"), b"")
                    return self._fail(tile, "missing", data.decode() or "404")
                if kind == "denied":
                    return self._fail(tile, "denied", data.decode())
                if kind == "corrupt":
                    return self._fail(tile, "corrupt", data.decode())
        if dec is None:
            dec = _decode(data, max_pixels=self._max_tile_pixels)
        if dec is None:
            if data and not _looks_like_image(data):  # an error page, a quota message...
                return self._fail(tile, "not_image", f"{redact_url(url)} answered {_what_came(data, ctype)}")
            bomb = image_too_large(data, max_pixels=self._max_tile_pixels)
            if bomb:  # not decoded, not cached
                return self._fail(tile, "corrupt", f"the tile {bomb} ({len(data)} bytes): refused undecoded")
            if declared_image_size(data) is None:
                return self._fail(tile, "corrupt", f"a tile of no format read here ({len(data)} bytes; PNG, JPEG, "
                                  "WebP, GIF, BMP and TIFF are)")
            return self._fail(tile, "corrupt", f"undecodable tile ({len(data)} bytes)")
        rgb, valid = dec
        digest = hashlib.blake2b(data, digest_size=16).digest()
        placeholder = self._placeholder(key, digest, rgb, valid)
        if placeholder:
            if not from_cache and cpath is not None:
                self._cache_put(cpath, data)  # asked once: the next run reads it (and judges it) from the cache
            return self._fail(tile, "placeholder", placeholder, digest=digest)
        T = self.tile_size
        if rgb.shape[:2] != (T, T):
            rgb = cv2.resize(rgb, (T, T), interpolation=cv2.INTER_AREA if rgb.shape[0] > T else cv2.INTER_LINEAR)
            valid = cv2.resize(valid.astype(np.uint8), (T, T), interpolation=cv2.INTER_NEAREST) > 0
        if from_cache:
            self._count("cache_hits")
        elif cpath is not None:
            self._cache_put(cpath, data)
        with self._lock:
            self._ever_ok = True
            self._mem[key] = (rgb, valid, digest)
            while len(self._mem) > _MEMORY_TILES:
                self._mem.popitem(last=False)
        return TileFetchResult(tile, "ok", rgb, valid, from_cache=from_cache, digest=digest)

    def _placeholder(self, key: tuple[int, int, int], digest: bytes, rgb: np.ndarray, valid: np.ndarray) -> str:
        """Why a decoded tile is a "no imagery" placeholder ("" when it is imagery).

        One colour (:func:`_uniform`), or bytes identical to those of another tile address: a
        service answering "no imagery here" with one image (a grey tile with a message, a logo)
        over HTTP 200. Photographs of different ground never repeat byte for byte.
        """
        if _uniform(rgb, valid):
            return "a tile of one colour"
        if not valid.any():
            return ""
        with self._lock:
            if digest in self._placeholders:
                return "the same image as other tiles"
            first = self._first_address.setdefault(digest, key)
            if len(self._first_address) > _DIGESTS_KEPT:
                self._first_address.popitem(last=False)
            if first != key:
                self._placeholders.add(digest)
                return f"the same image as tile {first[0]}/{first[1]}/{first[2]}"
        return ""

    def _fail(self, tile: mercantile.Tile, kind: str, detail: str, *, digest: bytes = b"") -> TileFetchResult:
        self._count("failures")
        if kind in ("missing", "corrupt", "not_image", "placeholder"):
            self._count(kind)
        log.debug("tile %d/%d/%d %s: %s", tile.z, tile.x, tile.y, kind, detail)
        return TileFetchResult(tile, kind, detail=detail, digest=digest)

    def fetch_tiles(self, tiles: list[mercantile.Tile]) -> list[TileFetchResult]:
        """Fetch tiles concurrently (at most ``max_concurrency`` at a time), in input order."""
        if self._closed:
            raise ImageryError(f"the XYZ source {self.name!r} is closed; open a new one")
        if len(tiles) <= 1 or self.max_concurrency == 1:
            results = [self.fetch_tile(t) for t in tiles]
        else:
            with self._lock:
                if self._pool is None:
                    self._pool = ThreadPoolExecutor(max_workers=self.max_concurrency,
                                                    thread_name_prefix="zebra_gis_xyz")
                pool = self._pool
            results = list(pool.map(self.fetch_tile, tiles))
        # the first tile of a repeated image was taken as imagery before the repeat came
        return [self._fail(r.tile, "placeholder", "the same image as other tiles", digest=r.digest)
                if r.kind == "ok" and r.digest in self._placeholders else r for r in results]

    # -- chips -------------------------------------------------------------------------------------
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
        """Cut a square north-up chip of ``round(size_m / gsd)`` pixels centred on ``center`` (in ``crs``).

        Pixels of missing / undecodable tiles (and outside :attr:`bounds`) are 0 and ``False`` in
        :attr:`Chip.valid`.

        Raises
        ------
        ImageryError
            The chip needs more than ``max_tiles`` tiles, or lies beyond ±85.05° latitude, or
            local tiles are not images (before any tile was delivered).
        ServiceError
            The service is unreachable, refuses the tiles, or answers with something that is not an
            image (an HTML error page...) before it ever delivered a tile (see the module docstring).
        """
        if size_m <= 0 or gsd <= 0:
            raise OptionError(f"size_m and gsd must be positive, got size_m={size_m}, gsd={gsd}")
        dst_crs = _to_pyproj(crs)
        if dst_crs.is_geographic:
            raise OptionError(
                f"read_chip needs a projected metric CRS, got {dst_crs.to_string()}; use zebra_gis.geo.utm_crs_for(lon, lat)"
            )
        rs = self.resampling if resampling is None else (
            resampling_from(resampling)
        )
        size_px = max(1, int(round(size_m / gsd)))
        dst_transform = chip_transform(center, size_px=size_px, gsd=gsd)
        chip_kw: dict[str, Any] = dict(
            transform=dst_transform, crs=dst_crs, gsd=float(gsd),
            center=(float(center[0]), float(center[1])), id=id, source=self.name,
        )
        image = np.zeros((3, size_px, size_px), dtype=np.uint8)
        if self.coverage_fraction(center, size_m, dst_crs) <= 0.0:
            return Chip(image=image.transpose(1, 2, 0), valid=np.zeros((size_px, size_px), bool), **chip_kw)
        z, tiles = self.plan_chip(center, size_m=size_m, gsd=gsd, crs=dst_crs)
        # keep tiles inside the source bounds only (no requests outside a known extent)
        bx0, by0, bx1, by1 = self.bounds
        inside = []
        for t in tiles:
            xb = mercantile.xy_bounds(t)
            if xb.right > bx0 and xb.left < bx1 and xb.top > by0 and xb.bottom < by1:
                inside.append(t)
        results = self.fetch_tiles(inside)
        self._count("tiles", len(inside))
        self._count("chips")
        delivered = any(r.kind == "ok" for r in results)
        junk = [r for r in results if r.kind == "not_image"]
        if junk and not delivered and not self._ever_ok:
            if self._local:
                raise ImageryError(
                    f"tile file {junk[0].detail.replace(' answered ', ' holds ', 1)}, not an image; check the tile "
                    f"folder {self.name!r}"
                )
            raise ServiceError(
                f"{self.host or self.name} sends something other than PNG/JPEG/WebP/TIFF tiles: {junk[0].detail}; "
                "check the URL template, its API key and the service's quota, or use a local GeoTIFF"
            )
        if junk:
            log.warning(
                "chip %s: %d of %d tiles are not images (%s); their pixels are marked invalid",
                id, len(junk), len(results), junk[0].detail,
            )
        hard = [r for r in results if r.kind in ("unreachable", "denied")]
        if results and len(hard) == len(results) and not self._ever_ok:
            r = hard[0]
            target = self.host or self.name
            if r.kind == "denied":
                raise ServiceError(
                    f"{target} refused the tiles ({r.detail}); check the URL's API key and the service's "
                    "terms (zebra-gis detect --user-agent; user_agent=/headers= in Python), or use a local GeoTIFF"
                )
            raise ServiceError(
                f"cannot reach {target}: {r.detail}; check the URL or your connection, or use a local GeoTIFF"
            )
        if hard:
            log.warning(
                "chip %s: %d of %d tiles failed (%s); their pixels are marked invalid",
                id, len(hard), len(results), hard[0].detail,
            )
        if not delivered:
            self._report_empty_chip(id, z, results)
        T = self.tile_size
        # tile columns made continuous across the antimeridian (x = 0 follows x = 2**z - 1)
        xs = [t.x for t in tiles]
        crossed = max(xs) - min(xs) > 2 ** (z - 1)
        col_of = {x: x + 2**z if crossed and x < 2 ** (z - 1) else x for x in xs}
        ys = [t.y for t in tiles]
        x0, y0 = min(col_of.values()), min(ys)
        nx, ny = max(col_of.values()) - x0 + 1, max(ys) - y0 + 1
        mosaic = np.zeros((3, ny * T, nx * T), np.uint8)
        mvalid = np.zeros((ny * T, nx * T), np.float32)
        for r in results:
            if r.kind != "ok":
                continue
            i, j = col_of[r.tile.x] - x0, r.tile.y - y0
            assert r.rgb is not None  # an "ok" tile has its pixels
            mosaic[:, j * T:(j + 1) * T, i * T:(i + 1) * T] = np.moveaxis(r.rgb, 2, 0)
            mvalid[j * T:(j + 1) * T, i * T:(i + 1) * T] = r.valid
        res = 2 * _HALF_WORLD / (2**z * T)
        top = mercantile.xy_bounds(mercantile.Tile(0, y0, z)).top
        left = -_HALF_WORLD + x0 * T * res
        src_crs: Any = "EPSG:3857"
        if crossed:  # one mosaic across lon 180: Mercator centred there
            left, src_crs = left - _HALF_WORLD, _MERCATOR_180.to_wkt()
        src_t = Affine(res, 0.0, left, 0.0, -res, top)
        dst_wkt = dst_crs.to_wkt()
        rasterio.warp.reproject(
            source=mosaic, destination=image, src_transform=src_t, src_crs=src_crs,
            dst_transform=dst_transform, dst_crs=dst_wkt, resampling=rs, src_nodata=None, dst_nodata=None,
        )
        if bool(mvalid.min() >= 1.0) and not crossed and self._inside_mosaic(
                center, size_px * gsd, dst_crs, size_px, left=left, top=top, res=res, width=nx * T, height=ny * T):
            # every mosaic pixel has data and the chip lies inside the mosaic (a kernel's margin to
            # spare): the warped mask would be 1 on every chip pixel, so its warp is skipped (as
            # GeoTiffSource.read_chip does for a chip inside its raster)
            valid = np.ones((size_px, size_px), dtype=bool)
        else:
            valid = _warped_valid(mvalid, src_t, src_crs, dst_transform, dst_wkt, size_px, rs)
            image[:, ~valid] = 0
        return Chip(image=np.ascontiguousarray(image.transpose(1, 2, 0)), valid=valid, **chip_kw)

    def _inside_mosaic(self, center: tuple[float, float], size_m: float, crs: CRS, size_px: int, *, left: float,
                       top: float, res: float, width: int, height: int) -> bool:
        """True when the chip's outline lies inside a Web-Mercator mosaic with a resampling kernel to spare.

        ``size_m`` is the chip's side as its grid has it (``size_px * gsd``, not the side asked for,
        which rounding to whole pixels may make half a pixel shorter).

        The margin is :data:`_KERNEL_MARGIN_PX` mosaic pixels, times the chip pixel's size in mosaic
        pixels where the chip is coarser (GDAL widens the kernel when it downsamples).
        """
        mx, my = self._footprint_merc(center, size_m, crs)
        if not (np.all(np.isfinite(mx)) and np.all(np.isfinite(my))):
            return False
        col, row = (mx - left) / res, (top - my) / res
        scale = max(float(col.max() - col.min()), float(row.max() - row.min())) / size_px
        margin = _KERNEL_MARGIN_PX * max(1.0, scale)
        return bool(col.min() >= margin and row.min() >= margin
                    and col.max() <= width - margin and row.max() <= height - margin)

    def _report_empty_chip(self, id: str, z: int, results: list[TileFetchResult]) -> None:
        """Count a chip none of whose tiles could be used; warn (once per source) naming the template."""
        self._count("empty_chips")
        kinds = ", ".join(f"{n} {k}" for k, n in sorted(Counter(r.kind for r in results).items()))
        with self._lock:
            first, self._warned_empty = not self._warned_empty, True
        if not first:
            log.debug("chip %s: no tile at zoom %d from %s (%s)", id, z, self.name, kinds or "no tile inside bounds")
            return
        where = "max_zoom (--max-zoom) and the imagery's coverage"
        zooms = self._folder_zooms() if self._local else []
        if zooms and z not in zooms:
            where = f"max_zoom (--max-zoom; the folder has zoom {', '.join(map(str, zooms))})"
        log.warning(
            "chip %s: none of its %d tiles at zoom %d could be read from %s (%s); check the template, %s "
            "(further chips without tiles are counted in stats['empty_chips'])",
            id, len(results), z, self.name, kinds or "no tile inside bounds", where,
        )

    # -- lifecycle ---------------------------------------------------------------------------------
    def close(self, *, prune: bool = True) -> None:
        """Stop the download threads and drop the in-memory tiles; the disk cache stays, cut to
        ``cache_max_mb`` when this source wrote to it (``prune=False``: not now, e.g. on Ctrl-C).

        A source used without ``close()`` (or a ``with`` block) never prunes its cache.
        """
        self._closed = True
        self._stop.set()
        pool, self._pool = self._pool, None
        if pool is not None:
            pool.shutdown(wait=True, cancel_futures=True)
        self._mem.clear()
        self._first_address.clear()
        if prune and self._prune_root is not None and self._cache_written and self.cache_max_mb:
            self._cache_written = 0
            try:
                kept = prune_tile_cache(self._prune_root, max_mb=self.cache_max_mb)
            except OSError as exc:  # a cache that cannot be pruned must not fail the run
                log.warning("cannot prune the tile cache %s: %s", self._prune_root, exc)
                return
            self.stats["cache_pruned"] += kept["removed"]
            if kept["removed"]:
                log.info("tile cache %s over %g MB: %d least recently used files removed (%.1f MB); %.1f MB kept",
                         self._prune_root, self.cache_max_mb, kept["removed"], kept["freed"] / 1e6, kept["bytes"] / 1e6)

    def __enter__(self) -> XYZSource:
        return self

    def __exit__(self, exc_type: type[BaseException] | None, *exc: object) -> None:
        # interrupted (Ctrl-C, SIGTERM): stop at once, the cache is cut at the next normal end
        self.close(prune=exc_type is None or not issubclass(exc_type, (KeyboardInterrupt, SystemExit)))

    def __repr__(self) -> str:
        return f"XYZSource({self.name!r}, zoom {self.min_zoom}..{self.max_zoom})"
