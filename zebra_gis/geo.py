"""Small geodetic helpers: UTM choice, pixel ↔ world mappings, bearings and angles.

All functions are pure and vectorised over numpy arrays (scalars work too and give numpy
scalars / 0-d results).

Conventions
-----------
* Pixel coordinates are ``(col, row)`` = ``(x, y)`` with the origin at the top-left corner of the
  top-left pixel (rasterio's convention).
* Geographic bearings are degrees clockwise from *true* north. Grid bearings are degrees clockwise
  from *grid* north (the +y axis of a projected CRS). Undirected angles live in ``[0, 180)``.
* Grid convergence ``γ`` (:func:`grid_convergence_deg`) is the angle, clockwise, from true north
  to grid north, so that ``true_bearing = grid_bearing + γ``. For UTM in the northern hemisphere
  ``γ > 0`` east of the central meridian.
"""

from __future__ import annotations

import functools
import logging
import threading
from collections.abc import Sequence
from typing import Any

import numpy as np
from affine import Affine
from pyproj import CRS, Geod, Transformer
from pyproj.exceptions import CRSError as PyprojCRSError
from pyproj.exceptions import ProjError

from zebra_gis.errors import CRSError, OptionError

__all__ = [
    "utm_crs_for",
    "utm_crs_for_lonlat",
    "utm_crs_of_data",
    "lon_range",
    "lon_mid",
    "crosses_antimeridian",
    "map_crs",
    "crs_area_warning",
    "transformer",
    "pixel_to_world_exact",
    "world_to_pixel_exact",
    "pixel_to_lonlat_exact",
    "lonlat_to_pixel_exact",
    "pixel_to_lonlat_paper",
    "lonlat_to_pixel_paper",
    "grid_convergence_deg",
    "grid_to_true_bearing",
    "true_to_grid_bearing",
    "bearing_deg",
    "undirected",
    "angle_diff_undirected",
    "road_bearing_at",
    "bbox_buffered_m",
    "largest_polygon",
    "is_duplicate",
    "WGS84",
]

log = logging.getLogger(__name__)

WGS84 = CRS.from_epsg(4326)
_GEOD = Geod(ellps="WGS84")

def map_crs(crs: Any) -> CRS:
    """The CRS ``crs`` names (EPSG code, WKT, ...), checked to be one a map layer can be written in.

    Parameters
    ----------
    crs : CRS-like
        Anything ``pyproj.CRS.from_user_input`` accepts: ``"EPSG:4326"``, an EPSG integer, WKT,
        a ``pyproj.CRS``.

    Returns
    -------
    pyproj.CRS
        The CRS, geographic or projected.

    Raises
    ------
    CRSError
        ``crs`` names no CRS, or one that is neither geographic nor projected (geocentric, local).
    """
    import pyproj

    try:
        out = CRS.from_user_input(crs)
    except pyproj.exceptions.CRSError:
        raise CRSError(f"cannot interpret the output CRS {crs!r}; pass an EPSG code (e.g. EPSG:4326 or a UTM zone "
                       "such as EPSG:32633) or WKT") from None
    if out.is_geocentric or not (out.is_geographic or out.is_projected):
        raise CRSError(f"the output CRS {out.name!r} is neither geographic nor projected (a map layer needs one); "
                       "pass e.g. EPSG:4326 or a UTM zone such as EPSG:32633")
    return out


def crs_area_warning(crs: Any, layer_bounds: Sequence[float], layer_crs: Any) -> str | None:
    """A warning when data lie outside the area a projected output CRS is defined for.

    A national or zone CRS far from its area (EPSG:6677, Japan zone IX, for Singapore; a UTM zone
    for another continent) writes coordinates whose grid lengths and angles are distorted (the
    Singapore extract's roads 24 % too long in EPSG:6677), with no error from the transformation.

    Parameters
    ----------
    crs : CRS-like
        The output CRS.
    layer_bounds : sequence of float
        ``(minx, miny, maxx, maxy)`` of the data in ``layer_crs``.
    layer_crs : CRS-like
        The CRS of ``layer_bounds``.

    Returns
    -------
    str or None
        The message (naming the CRS, its area and the data's centre), or None where the CRS is
        geographic, states no area of use (a compound CRS: its horizontal CRS's), the bounds are
        not finite, or the data's centre lies inside its area (0.5 degrees of slack, longitudes
        taken modulo 360 at the antimeridian).
    """
    out = CRS.from_user_input(crs)
    area = out.area_of_use
    if area is None and out.is_compound and out.sub_crs_list:  # EPSG:6677+6695: its horizontal CRS's area
        area = out.sub_crs_list[0].area_of_use
    b = [float(v) for v in layer_bounds]
    if out.is_geographic or area is None or len(b) != 4 or not np.all(np.isfinite(b)):
        return None
    cx, cy = (b[0] + b[2]) / 2.0, (b[1] + b[3]) / 2.0
    lon, lat = transformer(layer_crs, "EPSG:4326").transform(cx, cy)
    if not (np.isfinite(lon) and np.isfinite(lat)):
        return None
    slack = 0.5
    west, east = area.west, area.east
    # longitudes east of west, modulo 360: an area or data at the antimeridian (UTM 60 at lon -180)
    width = (east - west) % 360.0 if east - west < 360.0 else 360.0
    past_west = (lon - west) % 360.0
    inside_lon = width >= 360.0 - 2 * slack or past_west <= width + slack or past_west >= 360.0 - slack
    if inside_lon and area.south - slack <= lat <= area.north + slack:
        return None
    return (f"the output CRS {out.name} ({out.to_string()}) is defined for lon {west:g}..{east:g}, "
            f"lat {area.south:g}..{area.north:g}, but the data lie at lon {lon:.4f}, lat {lat:.4f}: their "
            "coordinates there are distorted (lengths and angles off); pass the CRS of the data's area, "
            "EPSG:4326 or 'utm'")


# Same limits as osmnx.projection.project_gdf (UPS beyond them).
_UTM_NORTH_LIMIT = 84.0
_UTM_SOUTH_LIMIT = -80.0


def utm_crs_for(lon: float, lat: float) -> CRS:
    """Return the WGS 84 / UTM zone CRS that osmnx would choose for a point.

    This mirrors :func:`osmnx.projection.project_gdf` (osmnx 2.x), which calls
    ``GeoDataFrame.estimate_utm_crs()`` on the data's centroid: the first UTM zone whose area of
    use contains the point, i.e. zone ``floor((lon + 180) / 6) + 1`` except that a longitude
    exactly on a zone boundary takes the *western* zone; north (EPSG:326xx) for ``lat >= 0``,
    south (EPSG:327xx) otherwise. Beyond 84°N / 80°S osmnx uses UPS (EPSG:32661 / 32761) and so
    does this function. The Norway/Svalbard zone exceptions are *not* applied (neither does
    pyproj's UTM query).

    Parameters
    ----------
    lon, lat : float
        Longitude and latitude in degrees (EPSG:4326). Pass the centroid of the study area.

    Returns
    -------
    pyproj.CRS
    """
    lon = float(lon)
    lat = float(lat)
    if not (np.isfinite(lon) and np.isfinite(lat)) or not (-90 <= lat <= 90):
        raise OptionError(f"utm_crs_for needs finite lon/lat in degrees, got ({lon}, {lat})")
    if lat < _UTM_SOUTH_LIMIT:
        return CRS.from_epsg(32761)
    if lat > _UTM_NORTH_LIMIT:
        return CRS.from_epsg(32661)
    lon = ((lon + 180.0) % 360.0) - 180.0 if not (-180.0 <= lon <= 180.0) else lon
    # zone index k with exact comparisons against the (exactly representable) zone edges
    k = int(np.floor((lon + 180.0) / 6.0))
    while k > 0 and -180.0 + 6.0 * k > lon:
        k -= 1
    while -180.0 + 6.0 * (k + 1) <= lon:
        k += 1
    if lon == -180.0 + 6.0 * k and lon > -180.0:  # on an edge: the western zone comes first
        k -= 1
    zone = min(max(k + 1, 1), 60)
    return CRS.from_epsg((32600 if lat >= 0 else 32700) + zone)


def lon_range(lon: Any) -> tuple[float, float]:
    """The narrowest range of longitudes ``(west, east)`` holding every one of ``lon``, in degrees
    in [-180, 180]: ``west > east`` when it crosses the antimeridian (lon 179.99 and -179.99 give
    ``(179.99, -179.99)``, 0.02° wide, not 359.98°), else ``(min, max)``.

    Parameters
    ----------
    lon : array-like of float
        Longitudes in degrees (any turn: wrapped to [-180, 180)); at least one, finite.

    Returns
    -------
    tuple of float
        ``(west, east)``.

    Raises
    ------
    OptionError
        No longitude, or one that is not finite.
    """
    a = np.asarray(lon, dtype=float).ravel()
    if a.size == 0 or not np.isfinite(a).all():
        raise OptionError(f"lon_range needs finite longitudes in degrees, got {a.size} values"
                          + (" with NaN or inf" if a.size else ""))
    inside = (a >= -180.0) & (a <= 180.0)
    a = np.sort(np.where(inside, a, np.mod(a + 180.0, 360.0) - 180.0))
    gaps = np.diff(a)
    across = a[0] + 360.0 - a[-1]  # the gap that holds the antimeridian
    if gaps.size and gaps.max() > across:  # the widest gap lies elsewhere: the range crosses 180
        k = int(np.argmax(gaps))
        return float(a[k + 1]), float(a[k])
    return float(a[0]), float(a[-1])


def lon_mid(west: float, east: float) -> float:
    """The longitude half-way from ``west`` eastwards to ``east`` (degrees): ``(west + east) / 2``,
    or across the antimeridian when ``west > east`` (179.9, -179.7 give -179.9), in [-180, 180).

    Parameters
    ----------
    west, east : float
        A range of longitudes in degrees, as :func:`lon_range` gives it.

    Returns
    -------
    float
    """
    w, e = float(west), float(east)
    if w <= e:
        return (w + e) / 2.0
    return float(np.mod((w + e + 360.0) / 2.0 + 180.0, 360.0) - 180.0)


def utm_crs_for_lonlat(lon: Any, lat: Any) -> CRS:
    """The UTM (or UPS) zone of points spread over an area, as :func:`utm_crs_for` chooses it for
    their centre: the middle of their bounds, whose longitude is that of :func:`lon_range` (points
    either side of the antimeridian, Fiji or Chukotka, get the zone there, 60 or 1, not the zone of
    longitude 0 that the mean of -180 and 180 gives).

    Parameters
    ----------
    lon, lat : array-like of float
        Longitudes and latitudes in degrees (EPSG:4326).

    Returns
    -------
    pyproj.CRS
    """
    la = np.asarray(lat, dtype=float).ravel()
    if la.size == 0 or not np.isfinite(la).all():
        raise OptionError("utm_crs_for_lonlat needs finite latitudes in degrees")
    return utm_crs_for(lon_mid(*lon_range(lon)), (float(la.min()) + float(la.max())) / 2.0)


def crosses_antimeridian(lon: Any) -> bool:
    """True when the narrowest range holding the longitudes ``lon`` crosses 180° (:func:`lon_range`).

    Parameters
    ----------
    lon : array-like of float
        Longitudes in degrees.

    Returns
    -------
    bool
    """
    w, e = lon_range(lon)
    return w > e


def linear_unit_m(crs: Any) -> float:
    """Metres per unit of a projected CRS's first axis (1 for metres, 0.3048 for international feet)."""
    info = CRS.from_user_input(crs.to_wkt() if hasattr(crs, "to_wkt") else crs).axis_info
    return float(info[0].unit_conversion_factor) if info else 1.0


#: Largest departure from true scale (at the data) a CRS may have for distances in metres.
METRIC_SCALE_TOLERANCE = 0.03  # LAEA Europe at the Canaries: 1.02; Web Mercator beyond 14° latitude


def metric_problem(crs: Any, at: Any = None) -> str | None:
    """Why distances in ``crs`` are not ground metres, or ``None`` when they are.

    A geographic CRS (degrees), a projected one in other units (US feet...), or one whose scale at
    ``at`` (a GeoDataFrame or geometry in ``crs``: its bounds' centre) departs from 1 by more than
    :data:`METRIC_SCALE_TOLERANCE` (Web Mercator away from the equator: 1.52 at Paris) is not.
    """
    if crs is None:
        return "no CRS"
    c = CRS.from_user_input(crs)
    if not c.is_projected:
        return f"{c.name}, in degrees"
    unit = linear_unit_m(c)
    if abs(unit - 1.0) > 1e-9:
        return f"{c.name}, whose unit is {unit:g} m"
    if at is not None:
        bounds = getattr(at, "total_bounds", None)
        b = bounds if bounds is not None else getattr(at, "bounds", None)
        if b is not None and len(b) == 4 and np.all(np.isfinite(b)):
            x, y = (b[0] + b[2]) / 2.0, (b[1] + b[3]) / 2.0
            try:
                lon, lat = transformer(c, "EPSG:4326").transform(x, y)
                f = _scale_factor(c, lon, lat)
            except (ProjError, PyprojCRSError, ValueError):  # no factors for this projection: taken as true scale
                f = None
            if f is not None and abs(f - 1.0) > METRIC_SCALE_TOLERANCE:
                return f"{c.name}, whose scale there is {f:.2f} (its metres are not ground metres)"
    return None


def _scale_factor(crs: CRS, lon: float, lat: float) -> float | None:
    """Of the meridional and parallel scale factors of ``crs`` at ``(lon, lat)``, the one further
    from 1 (``None`` when neither is finite)."""
    from pyproj import Proj

    f = Proj(crs).get_factors(lon, lat)
    vals = [v for v in (f.meridional_scale, f.parallel_scale) if np.isfinite(v)]
    return max(vals, key=lambda v: abs(v - 1.0)) if vals else None


def require_metric(gdf: Any, what: str, *, geom_types: tuple[str, ...] | None = None) -> CRS:
    """The CRS of ``gdf`` when its distances are ground metres, else a :class:`CRSError` naming the
    problem (:func:`metric_problem`) and the fix; ``gdf`` checked by
    :func:`~zebra_gis.errors.check_geodataframe` (with ``geom_types``) first."""
    from zebra_gis.errors import check_geodataframe

    check_geodataframe(gdf, what, geom_types=geom_types)
    problem = metric_problem(getattr(gdf, "crs", None), gdf)
    if problem is not None:
        fix = ("set it (.set_crs(...)), then project it" if problem == "no CRS" else "project it")
        raise CRSError(f"{what}: {problem}; distances must be in ground metres: {fix} to its UTM zone, e.g. "
                       "gdf.to_crs(gdf.estimate_utm_crs())")
    return CRS.from_user_input(gdf.crs)


def metric_crs_for(gdf: Any) -> CRS:
    """The CRS of ``gdf`` when its distances are ground metres, else the UTM zone of its centre
    (:func:`utm_crs_for`, as osmnx chooses it; for data either side of the antimeridian the centre
    of its narrowest range of longitudes, :func:`utm_crs_for_lonlat`)."""
    if metric_problem(gdf.crs, gdf) is None:
        return CRS.from_user_input(gdf.crs)
    return utm_crs_of_data(gdf)


def utm_crs_of_data(gdf: Any) -> CRS:
    """The UTM zone of the centre of ``gdf``'s data, whatever its CRS (:func:`utm_crs_for` of the
    middle of its lon/lat bounds; for data either side of the antimeridian, the centre of its
    narrowest range of longitudes, :func:`utm_crs_for_lonlat`: the mean of -180 and 180 would give
    the zone of longitude 0).

    Parameters
    ----------
    gdf : geopandas.GeoDataFrame or geopandas.GeoSeries
        Data with a CRS (missing geometries are left out).

    Returns
    -------
    pyproj.CRS
    """
    ll = gdf.to_crs(4326)
    w, s, e, n = ll.total_bounds
    if e - w > 180.0:  # perhaps either side of the antimeridian: the narrowest range of its points
        import shapely

        xy = shapely.get_coordinates(ll.geometry.to_numpy())
        if len(xy):
            return utm_crs_for_lonlat(xy[:, 0], xy[:, 1])
    return utm_crs_for((w + e) / 2.0, (s + n) / 2.0)


@functools.lru_cache(maxsize=256)
def _transformer_cached(src_wkt: str, dst_wkt: str, _thread: int) -> Transformer:
    return Transformer.from_crs(CRS.from_wkt(src_wkt), CRS.from_wkt(dst_wkt), always_xy=True)


def transformer(src_crs: Any, dst_crs: Any) -> Transformer:
    """A cached ``pyproj.Transformer`` (``always_xy=True``: x/lon first) from ``src_crs`` to ``dst_crs``.

    Cached per thread (pyproj transformers must not be shared between threads).

    Parameters
    ----------
    src_crs, dst_crs : CRS-like
        Source and target CRS, anything ``pyproj.CRS.from_user_input`` accepts.

    Returns
    -------
    pyproj.Transformer
        Its ``transform(x, y)`` takes x/lon first and returns x/lon first.
    """
    key = (id(src_crs), id(dst_crs), threading.get_ident())
    hit = _BY_OBJECT.get(key)
    if hit is not None and hit[0] is src_crs and hit[1] is dst_crs:
        return hit[2]
    src = CRS.from_user_input(src_crs)
    dst = CRS.from_user_input(dst_crs)
    t = _transformer_cached(src.to_wkt(), dst.to_wkt(), threading.get_ident())
    if isinstance(src_crs, _IMMUTABLE_CRS) and isinstance(dst_crs, _IMMUTABLE_CRS):
        if len(_BY_OBJECT) >= 512:
            _BY_OBJECT.clear()
        # (the objects are kept: their ids are not reused while they are in the dict)
        _BY_OBJECT[key] = (src_crs, dst_crs, t)
    return t


#: The CRS inputs :func:`transformer` looks up by identity: objects that cannot change. The
#: look-up by WKT costs two ``CRS.to_wkt`` (about 50 us a call: 7,600 calls, 0.4 s, in the location
#: check and links of a Paris extract), the look-up by identity 0.3 us.
_IMMUTABLE_CRS = (CRS, int, str)
#: ``(id(src), id(dst), thread)``: ``(src, dst, transformer)``, for CRS objects passed again and again.
_BY_OBJECT: dict[tuple[int, int, int], tuple[Any, Any, Transformer]] = {}


def _f(a) -> np.ndarray:
    return np.asarray(a, dtype=float)


def _mod360(a):
    """``a`` modulo 360 in ``[0, 360)`` (``np.mod(-1e-14, 360)`` is 360.0); scalars stay scalars."""
    out = np.mod(a, 360.0)
    return out - 360.0 * (out >= 360.0)


def pixel_to_world_exact(col, row, transform: Affine):
    """Map pixel ``(col, row)`` to world ``(x, y)`` with the affine ``transform`` (exact).

    Parameters
    ----------
    col, row : array_like
        Pixel coordinates (fractional allowed; origin at the top-left corner of the top-left
        pixel, so a pixel centre is ``col + 0.5``).
    transform : affine.Affine
        The raster's pixel → world transform (rasterio's ``dataset.transform``).

    Returns
    -------
    x, y : numpy.ndarray
        World coordinates in the raster's CRS units.
    """
    col, row = _f(col), _f(row)
    t = transform
    return t.a * col + t.b * row + t.c, t.d * col + t.e * row + t.f


def world_to_pixel_exact(x, y, transform: Affine):
    """Map world ``(x, y)`` to pixel ``(col, row)`` with the inverse of ``transform`` (exact).

    Parameters
    ----------
    x, y : array_like
        World coordinates in the raster's CRS units.
    transform : affine.Affine
        The raster's pixel → world transform (it is inverted here).

    Returns
    -------
    col, row : numpy.ndarray
        Fractional pixel coordinates (origin at the top-left corner of the top-left pixel).
    """
    x, y = _f(x), _f(y)
    t = ~transform
    return t.a * x + t.b * y + t.c, t.d * x + t.e * y + t.f


def pixel_to_lonlat_exact(col, row, transform: Affine, crs: Any):
    """Map pixel ``(col, row)`` of a raster in ``crs`` to ``(lon, lat)`` degrees (affine + pyproj).

    Parameters
    ----------
    col, row : array_like
        Pixel coordinates (origin at the top-left corner of the top-left pixel).
    transform : affine.Affine
        The raster's pixel → world transform.
    crs : CRS-like
        The raster's CRS (the CRS of ``transform``'s world coordinates).

    Returns
    -------
    lon, lat : numpy.ndarray
        Degrees, EPSG:4326.
    """
    x, y = pixel_to_world_exact(col, row, transform)
    lon, lat = transformer(crs, WGS84).transform(x, y)
    return np.asarray(lon, dtype=float), np.asarray(lat, dtype=float)


def lonlat_to_pixel_exact(lon, lat, transform: Affine, crs: Any):
    """Inverse of :func:`pixel_to_lonlat_exact`.

    Parameters
    ----------
    lon, lat : array_like
        Degrees, EPSG:4326.
    transform : affine.Affine
        The raster's pixel → world transform.
    crs : CRS-like
        The raster's CRS.

    Returns
    -------
    col, row : numpy.ndarray
        Fractional pixel coordinates (origin at the top-left corner of the top-left pixel).
    """
    x, y = transformer(WGS84, crs).transform(_f(lon), _f(lat))
    return world_to_pixel_exact(x, y, transform)


def _check_paper_args(width: float, height: float, bounds_lonlat) -> tuple[float, float, float, float]:
    if width <= 0 or height <= 0:
        raise OptionError(f"width and height must be positive, got {width} x {height}")
    w, s, e, n = (float(v) for v in bounds_lonlat)
    if not (w < e and s < n):
        raise OptionError(f"bounds_lonlat must be (W, S, E, N) with W < E and S < N, got {bounds_lonlat}")
    return w, s, e, n


def pixel_to_lonlat_paper(col, row, *, width: float, height: float, bounds_lonlat):
    """The paper's linear pixel → lon/lat approximation (equations 1–2).

    ``lon = lon_min + (x / W) * (lon_max - lon_min)`` and
    ``lat = lat_max - (y / H) * (lat_max - lat_min)``, where ``(x, y) = (col, row)``.

    Parameters
    ----------
    col, row : array_like
        Pixel coordinates (origin at the top-left corner of the image).
    width, height : float
        Image size ``W``, ``H`` in pixels.
    bounds_lonlat : tuple of float
        ``(lon_min, lat_min, lon_max, lat_max)`` = ``(W, S, E, N)`` of the image in degrees.

    Returns
    -------
    lon, lat : numpy.ndarray
        Degrees.

    Raises
    ------
    OptionError
        If ``width`` or ``height`` is not positive, or ``bounds_lonlat`` has W ≥ E or S ≥ N.
    """
    w, s, e, n = _check_paper_args(width, height, bounds_lonlat)
    col, row = _f(col), _f(row)
    return w + (col / width) * (e - w), n - (row / height) * (n - s)


def lonlat_to_pixel_paper(lon, lat, *, width: float, height: float, bounds_lonlat):
    """Inverse of :func:`pixel_to_lonlat_paper` (equations 3–4).

    ``x = (lon - lon_min) / (lon_max - lon_min) * W`` and ``y = (lat_max - lat) / (lat_max - lat_min) * H``.

    Parameters
    ----------
    lon, lat : array_like
        Degrees.
    width, height : float, keyword-only
        Image size ``W``, ``H`` in pixels.
    bounds_lonlat : tuple of float, keyword-only
        ``(lon_min, lat_min, lon_max, lat_max)`` = ``(W, S, E, N)`` of the image in degrees.

    Returns
    -------
    col, row : numpy.ndarray
        Pixel coordinates ``(x, y)`` (origin at the top-left corner of the image).

    Raises
    ------
    OptionError
        If ``width`` or ``height`` is not positive, or ``bounds_lonlat`` has W ≥ E or S ≥ N.
    """
    w, s, e, n = _check_paper_args(width, height, bounds_lonlat)
    lon, lat = _f(lon), _f(lat)
    return (lon - w) / (e - w) * width, (n - lat) / (n - s) * height


def grid_convergence_deg(x, y, crs: Any, *, step_deg: float = 1e-5):
    """Grid convergence ``γ`` in degrees at projected points ``(x, y)`` of ``crs``.

    ``γ`` is the angle, clockwise, from true north to grid north: ``true = grid + γ``
    (see :func:`grid_to_true_bearing`). Computed numerically: each point is taken to lon/lat,
    moved ``step_deg`` north along its meridian and projected back; the direction of that step
    in the grid is true north. Agrees with ``pyproj.Proj.get_factors().meridian_convergence``
    for UTM (checked in the tests). For a geographic ``crs`` the result is 0.

    Parameters
    ----------
    x, y : array_like
        Coordinates in ``crs`` (broadcast against each other).
    crs : CRS-like
        The CRS of ``x``, ``y``.
    step_deg : float, keyword-only
        Half-length, in degrees of latitude, of the north-south step used for the numerical
        derivative (latitudes are clamped to ±90°).

    Returns
    -------
    numpy.ndarray
        ``γ`` in degrees at each point, in the broadcast shape of ``x`` and ``y``.
    """
    crs = CRS.from_user_input(crs)
    x, y = np.broadcast_arrays(_f(x), _f(y))
    if crs.is_geographic:
        return np.zeros_like(x)
    to_ll = transformer(crs, WGS84)
    from_ll = transformer(WGS84, crs)
    lon, lat = to_ll.transform(x, y)
    lon, lat = np.asarray(lon, float), np.asarray(lat, float)
    # central difference along the meridian (stay away from the poles)
    lat1 = np.clip(lat - step_deg, -90.0, 90.0)
    lat2 = np.clip(lat + step_deg, -90.0, 90.0)
    x1, y1 = from_ll.transform(lon, lat1)
    x2, y2 = from_ll.transform(lon, lat2)
    dx = np.asarray(x2, float) - np.asarray(x1, float)
    dy = np.asarray(y2, float) - np.asarray(y1, float)
    # direction of true north, clockwise from grid north, is atan2(dx, dy); γ is its negative
    return -np.degrees(np.arctan2(dx, dy))


def grid_to_true_bearing(grid_bearing_deg, x, y, crs: Any, *, undirected_result: bool = False):
    """Convert a bearing clockwise from grid north at ``(x, y)`` to one clockwise from true north.

    Parameters
    ----------
    grid_bearing_deg : array_like
        Bearing in degrees clockwise from grid north (the +y axis of ``crs``).
    x, y : array_like
        Where the bearing is taken, in ``crs``.
    crs : CRS-like
        The projected CRS the grid bearing refers to (for a geographic one ``γ`` is 0).
    undirected_result : bool, keyword-only
        Fold the result to ``[0, 180)`` (:func:`undirected`).

    Returns
    -------
    numpy.ndarray
        ``grid_bearing_deg + γ`` (:func:`grid_convergence_deg`), in ``[0, 360)``, or in ``[0, 180)``
        with ``undirected_result=True``.
    """
    out = _mod360(_f(grid_bearing_deg) + grid_convergence_deg(x, y, crs))
    return undirected(out) if undirected_result else out


def true_to_grid_bearing(true_bearing_deg, x, y, crs: Any, *, undirected_result: bool = False):
    """Inverse of :func:`grid_to_true_bearing`.

    Parameters
    ----------
    true_bearing_deg : array_like
        Bearing in degrees clockwise from true north.
    x, y : array_like
        Where the bearing is taken, in ``crs``.
    crs : CRS-like
        The projected CRS whose grid north the result refers to (for a geographic one ``γ`` is 0).
    undirected_result : bool, keyword-only
        Fold the result to ``[0, 180)`` (:func:`undirected`).

    Returns
    -------
    numpy.ndarray
        ``true_bearing_deg - γ`` (:func:`grid_convergence_deg`), in ``[0, 360)``, or in ``[0, 180)``
        with ``undirected_result=True``.
    """
    out = _mod360(_f(true_bearing_deg) - grid_convergence_deg(x, y, crs))
    return undirected(out) if undirected_result else out


def bearing_deg(lon1, lat1, lon2, lat2):
    """Forward azimuth (degrees clockwise from true north, in ``[0, 360)``) from point 1 to point 2.

    Uses the WGS84 ellipsoid (``pyproj.Geod.inv``). Coincident points give 0.

    Parameters
    ----------
    lon1, lat1 : array_like
        Start point(s), degrees (EPSG:4326).
    lon2, lat2 : array_like
        End point(s), degrees (EPSG:4326).

    Returns
    -------
    numpy.ndarray
        Azimuth in degrees, in ``[0, 360)``.
    """
    az, _, dist = _GEOD.inv(_f(lon1), _f(lat1), _f(lon2), _f(lat2))
    az = np.mod(np.asarray(az, dtype=float), 360.0)
    # coincident points: Geod gives 180 or 0 by latitude; no direction is 0, as documented
    return np.where((az >= 360.0) | (np.asarray(dist) == 0), 0.0, az)


def undirected(angle):
    """Fold an angle in degrees to the undirected range ``[0, 180)``.

    Parameters
    ----------
    angle : array_like
        Degrees, any range (``190`` folds to ``10``, ``-10`` to ``170``).

    Returns
    -------
    numpy.ndarray
        ``angle`` modulo 180, in ``[0, 180)``.
    """
    a = np.mod(_f(angle), 180.0)
    return np.where(a >= 180.0, 0.0, a)


def angle_diff_undirected(a, b):
    """Smallest difference between two undirected angles (degrees), in ``[0, 90]``.

    Parameters
    ----------
    a, b : array_like
        Angles in degrees, any range (each is folded with :func:`undirected` first).

    Returns
    -------
    numpy.ndarray
        The difference in degrees, in ``[0, 90]`` (``1`` and ``179`` differ by 2).
    """
    d = np.abs(undirected(a) - undirected(b))
    return np.minimum(d, 180.0 - d)


def bbox_intersection(a, b) -> tuple[float, float, float, float] | None:
    """The overlap of two ``(W, S, E, N)`` boxes in degrees, or None when they do not overlap."""
    w, s, e, n = max(a[0], b[0]), max(a[1], b[1]), min(a[2], b[2]), min(a[3], b[3])
    return (float(w), float(s), float(e), float(n)) if w < e and s < n else None


def bbox_buffered_m(bbox, margin_m: float) -> tuple[float, float, float, float]:
    """A ``(W, S, E, N)`` box in degrees grown by ``margin_m`` metres on every side.

    The margin is converted at the box's most poleward latitude (where a degree of longitude is
    shortest), so the grown box holds at least ``margin_m`` on each side; latitudes are clamped
    to ±90°, and a box reaching beyond ±89° spans every longitude.

    Parameters
    ----------
    bbox : (W, S, E, N)
        Degrees.
    margin_m : float
        Metres, ≥ 0.

    Returns
    -------
    tuple of float
        The grown ``(W, S, E, N)``.

    Raises
    ------
    OptionError
        If ``margin_m`` is negative or not a number, or the box has W > E (one crossing the
        antimeridian) or S > N.
    """
    w, s, e, n = (float(v) for v in bbox)
    if not margin_m >= 0:
        raise OptionError(f"margin_m must be >= 0, got {margin_m}")
    if not (w <= e and s <= n):
        raise OptionError(f"bbox {tuple(bbox)} needs W <= E and S <= N (boxes across the antimeridian are "
                          "not supported)")
    dlat = margin_m / 110_574.0  # metres per degree of latitude at the equator (the fewest)
    lat = max(abs(s), abs(n)) + dlat
    if lat >= 89.0:
        return (-180.0, max(-90.0, s - dlat), 180.0, min(90.0, n + dlat))
    dlon = margin_m / (111_319.0 * float(np.cos(np.radians(lat))))  # ≤ a degree of longitude there
    return (max(-180.0, w - dlon), max(-90.0, s - dlat), min(180.0, e + dlon), min(90.0, n + dlat))


def road_bearing_at(line, pt, crs: Any, *, half_m: float = 1.0, fallback_deg: float | None = None) -> float:
    """Direction of a road line where it passes a point, as a geodesic bearing.

    Parameters
    ----------
    line : shapely LineString or MultiLineString
        The road centreline (a MultiLineString: its part nearest ``pt``), in the metric ``crs``.
    pt : shapely Point
        The point (e.g. a crossing), in ``crs``.
    crs : CRS-like
        A projected CRS.
    half_m : float, keyword-only
        Half-length of the chord along the line around the point nearest ``pt``.
    fallback_deg : float, optional, keyword-only
        Bearing to return (folded to ``[0, 180)``) when the line gives none, e.g. the layer's
        end-to-end ``bearing_deg`` of the edge.

    Returns
    -------
    float
        Undirected bearing in degrees clockwise from true north, in ``[0, 180)``; for an empty
        or degenerate line ``fallback_deg`` folded, or NaN without one (or with a NaN one).
    """
    local = _road_bearing_at(line, pt, crs, half_m)
    if np.isfinite(local) or fallback_deg is None:
        return local
    fb = float(fallback_deg)
    return float(undirected(fb)) if np.isfinite(fb) else float("nan")


def _road_bearing_at(line, pt, crs: Any, half_m: float) -> float:
    if line is None or line.is_empty or line.geom_type not in ("LineString", "MultiLineString"):
        return float("nan")
    if line.geom_type == "MultiLineString":
        line = min(line.geoms, key=lambda g: g.distance(pt))
    if not np.isfinite(line.length) or line.length <= 0:
        return float("nan")
    s = line.project(pt)
    h = min(half_m, 0.5 * line.length)
    s = min(max(s, h), line.length - h)  # keep the ±h chord on the line near its ends
    a, b = line.interpolate(s - h), line.interpolate(s + h)
    if a.distance(b) <= 1e-6:
        return float("nan")
    lon, lat = transformer(crs, "EPSG:4326").transform(np.array([a.x, b.x]), np.array([a.y, b.y]))
    return float(undirected(_GEOD.inv(lon[0], lat[0], lon[1], lat[1])[0]))


def datum_may_need_grid(crs: Any) -> bool:
    """False for a CRS whose datum has no grid to miss on the way to WGS 84: WGS 84 itself (its
    ensemble; UTM, Web Mercator), and NAD83, whose grids (HPGN/HARN) refine NAD83 itself, not its
    offset to WGS 84 (about 1-2 m). A cheap test before :func:`datum_shift_problem`."""
    datum = getattr(CRS.from_user_input(crs), "datum", None)
    name = (datum.name or "") if datum is not None else ""
    return not name.startswith(("World Geodetic System 1984", "WGS 84", "North American Datum 1983", "NAD83"))


def datum_shift_problem(crs: Any, *, area: tuple[float, float, float, float] | None = None) -> str | None:
    """Why positions taken from ``crs`` to WGS 84 are less accurate than PROJ could make them, or
    ``None``: the most accurate transformation needs a datum-shift grid PROJ does not have.

    pyproj and rasterio's wheels ship no grids and the network is off by default, so PROJ falls
    back to a coarser Helmert shift: a geographic NTF (France), OSGB36 (Great Britain), DHDN
    (Germany) or NAD27 raster lands 1 to 20 m off, silently, where the grid gives decimetres.
    WGS 84 itself and NAD83 (whose grids refine NAD83, not its offset to WGS 84) give None.

    Parameters
    ----------
    crs : CRS-like
        The imagery's CRS.
    area : (W, S, E, N), optional
        Its extent in degrees: only the transformations valid there count.

    Returns
    -------
    str or None
        One sentence naming the transformation used, its accuracy, the missing grid with the
        accuracy it gives, and the fix; ``None`` when the best transformation is available (or
        the CRS is on WGS 84 already).
    """
    c = CRS.from_user_input(crs)
    if not datum_may_need_grid(c):
        return None
    key = None if area is None else tuple(round(float(v)) for v in area)  # neighbouring tiles share it
    return _datum_shift_problem(c.to_wkt(), key)


@functools.lru_cache(maxsize=64)
def _datum_shift_problem(wkt: str, area: tuple[int, int, int, int] | None) -> str | None:
    import warnings

    # (pyproj.transformer's AreaOfInterest is pyproj.aoi's; pyproj's hints know it by that name)
    from pyproj.transformer import AreaOfInterest, TransformerGroup

    around: tuple[float, float, float, float] | None = None
    if area is not None:  # the degrees around the place (rounded: tiles of one delivery share a key)
        w, s_, e, n = area
        around = (max(-180.0, w - 1.0), max(-90.0, s_ - 1.0), min(180.0, e + 1.0), min(90.0, n + 1.0))
        if not (around[0] < around[2] and around[1] < around[3]):  # across the antimeridian: every operation counts
            around = None
    try:
        c = CRS.from_wkt(wkt)
        with warnings.catch_warnings():  # pyproj's own "Best transformation is not available"
            warnings.simplefilter("ignore", UserWarning)
            aoi = AreaOfInterest(*around) if around is not None else None
            group = TransformerGroup(c, "EPSG:4326", always_xy=True, area_of_interest=aoi)
    except (ProjError, PyprojCRSError, ValueError, TypeError) as exc:
        log.debug("no transformation group for this CRS: %s", exc)
        return None
    if group.best_available or not group.unavailable_operations:
        return None
    better = group.unavailable_operations[0]
    grids = [g.short_name for g in better.grids if not g.available]
    if not grids:
        return None
    used = group.transformers[0] if group.transformers else None
    off = ""
    if used is not None:
        steps = [p.strip() for p in used.description.split(" + ") if "axis order change" not in p]
        acc = f", accuracy {used.accuracy:g} m" if used.accuracy is not None and used.accuracy >= 0 else ""
        off = f" ({' + '.join(steps) or used.description}{acc})"
        if used.accuracy is not None and used.accuracy > 0:
            off += f": positions may be off by up to about {used.accuracy:g} m"
    gain = f" (accuracy {better.accuracy:g} m)" if better.accuracy is not None and better.accuracy >= 0 else ""
    return (f"{c.name} is taken to WGS 84 without the datum-shift grid {', '.join(grids)}{gain}, which PROJ "
            f"lacks{off}; install it with `pyproj sync --file {grids[0]}` (or set PROJ_NETWORK=ON to let PROJ "
            "fetch it)")


def in_crs_of_blocks(gdf: Any, crs: Any, name: str) -> Any:
    """``gdf`` in the blocks' ``crs``; a reprojection is never silent (a warning names it).

    Raises
    ------
    CRSError
        ``gdf`` has no CRS.
    """
    import warnings

    if gdf.crs is None:
        raise CRSError(
            f"{name} has no CRS; set one first (e.g. gdf.set_crs('EPSG:4326')) so it can be "
            "compared with the city blocks"
        )
    crs = CRS.from_user_input(crs)
    if CRS.from_user_input(gdf.crs) == crs:
        return gdf
    warnings.warn(
        f"{name} is in {gdf.crs.to_string()} but the blocks are in {crs.to_string()}; "
        f"reprojecting {name} to {crs.to_string()} (pass it in that CRS to avoid this)",
        stacklevel=3,
    )
    return gdf.to_crs(crs)


#: Carriageway width (m) taken for a road without a usable ``width_m`` (two lanes and parking).
UNKNOWN_WIDTH_M = 7.0


def _widths_or_nan(roads: Any) -> np.ndarray:
    """The ``width_m`` of each road as floats; NaN where it is missing, not a number or not positive."""
    import pandas as pd

    n = len(roads)
    widths = (pd.to_numeric(pd.Series(np.asarray(roads["width_m"], dtype=object)), errors="coerce")
              .to_numpy(dtype=float) if "width_m" in getattr(roads, "columns", ()) else np.full(n, np.nan))
    return np.where(np.isfinite(widths) & (widths > 0), widths, np.nan)


def width_sources(roads: Any) -> np.ndarray:
    """Where each road's carriageway width comes from: its ``width_source`` (``osm_width``,
    ``osm_width_lanes``, ``lanes``, ``default`` in a road model), empty without that column, and
    ``assumed`` where :func:`carriageway_widths_m` stands in for a missing width."""
    n = len(roads)
    out = (np.asarray(roads["width_source"], dtype=object).copy() if "width_source" in getattr(roads, "columns", ())
           else np.full(n, "", dtype=object))
    out[np.isnan(_widths_or_nan(roads))] = "assumed"
    return out


def carriageway_widths_m(roads: Any, *, purpose: str) -> np.ndarray:
    """The ``width_m`` of each road as an array, :data:`UNKNOWN_WIDTH_M` where it is missing, not
    a number or not positive; a warning says how many roads took it (``purpose``: what for)."""
    n = len(roads)
    widths = _widths_or_nan(roads)
    unknown = np.isnan(widths)
    if unknown.any():
        log.warning("%d of %d roads have no width_m; taken as %g m wide %s (a road model from zebra_gis.roads "
                    "gives every road one)", int(unknown.sum()), n, UNKNOWN_WIDTH_M, purpose)
        widths = np.where(unknown, UNKNOWN_WIDTH_M, widths)
    return widths


def largest_polygon(geom: Any) -> Any:
    """The largest polygon of a (multi)geometry, e.g. of a footprint clipped to an image; ``None``
    when it has no polygon of positive area.

    Parameters
    ----------
    geom : shapely geometry or None
        Any geometry (Polygon, MultiPolygon, GeometryCollection...); its non-polygon parts are ignored.

    Returns
    -------
    shapely.Polygon or None
        The part of largest area; ``None`` for ``None``, an empty geometry or one without a polygon
        of positive area.
    """
    import shapely

    if geom is None or geom.is_empty:
        return None
    parts = [p for p in shapely.get_parts(geom) if p.geom_type == "Polygon" and p.area > 0]
    return max(parts, key=lambda p: p.area) if parts else None


def is_duplicate(a: Any, b: Any, *, iou_threshold: float = 0.3, center_tol_m: float = 1.5,
                 contain_share: float = 0.5) -> bool:
    """Whether two footprints (metric polygons) are one crossing seen twice: IoU ≥ ``iou_threshold``,
    centroids within ``center_tol_m``, or at least ``contain_share`` of the smaller inside the other
    (the pipeline's rule for detections from overlapping chips).

    Parameters
    ----------
    a, b : shapely Polygon
        The two footprints, in the same metric CRS.
    iou_threshold : float, keyword-only
        Intersection over union at or above which they are one crossing.
    center_tol_m : float, keyword-only
        Distance between centroids, in metres (CRS units), at or below which they are one crossing.
    contain_share : float, keyword-only
        Share of the smaller footprint's area that, lying inside the other, makes them one crossing.

    Returns
    -------
    bool
        True when any of the three tests holds.
    """
    inter = a.intersection(b).area
    union = a.union(b).area
    return ((union > 0 and inter / union >= iou_threshold) or a.centroid.distance(b.centroid) <= center_tol_m
            or (min(a.area, b.area) > 0 and inter >= contain_share * min(a.area, b.area)))
