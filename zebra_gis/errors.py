"""Exception hierarchy of zebra_gis.

Every error raised on purpose by the library derives from :class:`ZebraGisError` and
also from the builtin exception that fits, so callers can catch either::

    try:
        roads = zebra_gis.road_model_from_file("city.osm.pbf")
    except FileNotFoundError:          # builtin
        ...
    except zebra_gis.ZebraGisError:    # everything of ours
        ...

Messages name the problem *and* the fix, in one line, so that the CLI and the QGIS plugin can
show them as they are.
"""

from __future__ import annotations

import math
from typing import Any

__all__ = [
    "LINES",
    "POINTS",
    "POLYGONS",
    "check_number",
    "check_geodataframe",
    "column_values",
    "flag_values",
    "has_column",
    "check_path",
    "InputTypeError",
    "ZebraGisError",
    "OptionError",
    "InputFileNotFoundError",
    "UnsupportedFormatError",
    "CorruptFileError",
    "OSMError",
    "EmptyAreaError",
    "CRSError",
    "ImageryError",
    "NoGeoreferenceError",
    "ServiceError",
    "exception_summary",
    "ModelError",
    "OutputExistsError",
    "OutputError",
    "Cancelled",
]


class ZebraGisError(Exception):
    """Root of all zebra_gis errors."""


class OptionError(ZebraGisError, ValueError):
    """An argument or option has a value the function cannot use (out of range, wrong type, unknown name)."""


class InputFileNotFoundError(ZebraGisError, FileNotFoundError):
    """An input path does not exist."""


class UnsupportedFormatError(ZebraGisError, ValueError):
    """A file has an extension / format the library cannot read."""


class CorruptFileError(ZebraGisError, ValueError):
    """A file exists but cannot be parsed."""


class OSMError(ZebraGisError, ValueError):
    """OpenStreetMap data could not be turned into a road model."""


class EmptyAreaError(ZebraGisError, ValueError):
    """The requested area holds no data (no roads, no overlap, empty bbox...)."""

    #: (west, south, east, north) of the data, set where a bbox misses an OSM file's data
    #: (only then: read it with ``getattr(exc, "data_bounds", None)``)
    data_bounds: tuple[float, float, float, float]


class CRSError(ZebraGisError, ValueError):
    """A coordinate reference system is missing, unsuitable or inconsistent."""


class ImageryError(ZebraGisError, OSError):
    """Imagery could not be read."""


class NoGeoreferenceError(ImageryError):
    """A raster carries no CRS or no geotransform."""


class ServiceError(ZebraGisError, ConnectionError):
    """A network service (Overpass, a tile server) failed or is unreachable."""


class ModelError(ZebraGisError, RuntimeError):
    """A model file is missing, corrupt or lacks the metadata the runtime needs."""


class OutputExistsError(ZebraGisError, FileExistsError):
    """An output path exists and overwriting was not asked for."""


class OutputError(ZebraGisError, OSError):
    """An output could not be written."""


class Cancelled(ZebraGisError, RuntimeError):
    """Work was cancelled through a progress callback."""


class InputTypeError(ZebraGisError, TypeError):
    """An argument of the wrong kind (a DataFrame where a GeoDataFrame is needed, None for a path)."""


LINES = ("LineString", "MultiLineString", "LinearRing")
POLYGONS = ("Polygon", "MultiPolygon")
POINTS = ("Point", "MultiPoint")


def check_geodataframe(obj: object, what: str, *, geom_types: tuple[str, ...] | None = None) -> None:
    """Raise :class:`InputTypeError` unless ``obj`` is a :class:`geopandas.GeoDataFrame`.

    Parameters
    ----------
    obj : object
        The argument to check (a subclass of GeoDataFrame passes).
    what : str
        What the message calls it, e.g. ``"the crossings"``.
    geom_types : tuple of str, optional, keyword-only
        The geometry types its (non-empty) geometries may have, e.g. :data:`LINES` for roads.

    Raises
    ------
    InputTypeError
        If ``obj`` is not a GeoDataFrame (a plain DataFrame, a path, None...), or has geometries of
        another type than ``geom_types`` (points given as roads: the road network would be empty).
    """
    import geopandas as gpd  # here: `import zebra_gis` stays light

    if not isinstance(obj, gpd.GeoDataFrame):
        raise InputTypeError(f"{what} must be a geopandas.GeoDataFrame, got {type(obj).__name__}; make one "
                             "with geopandas.GeoDataFrame(data, geometry=..., crs=...)")
    if geom_types is None or obj.empty or getattr(obj, "_geometry_column_name", None) not in obj:
        return
    geoms = obj.geometry
    found = set(geoms[~(geoms.isna() | geoms.is_empty)].geom_type) - set(geom_types)
    if found:
        kinds = " or ".join([", ".join(geom_types[:-1]), geom_types[-1]] if len(geom_types) > 1 else geom_types)
        raise InputTypeError(f"{what} must be {kinds} geometries, found {', '.join(sorted(found))}; "
                             "give the layer of that kind (e.g. the road centre lines, the block polygons)")


def column_values(df: Any, column: str, what: str, *, dtype: Any = float) -> Any:
    """``df[column]`` as a numpy array of ``dtype`` (floats: missing values NaN), else an
    :class:`OptionError` naming the column (not numpy's "could not convert string to float").

    Parameters
    ----------
    df : pandas.DataFrame
        The table (a GeoDataFrame).
    column : str
        The column; it must exist.
    what : str
        What the message calls the table, e.g. ``"the crossings"``.
    dtype : numpy dtype, optional, keyword-only
        ``float`` (default) or an integer type (no missing value allowed then).

    Returns
    -------
    numpy.ndarray
    """
    import numpy as np
    import pandas as pd

    col = df[column]
    floats = np.dtype(dtype).kind == "f"

    def numeric(v: Any) -> float:  # one value as a float, NaN where it is none (10**400: inf)
        try:
            return float(v)
        except (TypeError, ValueError):
            return math.nan
        except OverflowError:
            return math.inf

    if floats:
        try:
            return col.to_numpy(dtype=dtype, na_value=np.nan)
        except (TypeError, ValueError, OverflowError):
            ok = col.map(lambda v: math.isfinite(numeric(v))) | col.isna()
    else:
        info = np.iinfo(dtype)
        plain = pd.api.types.is_numeric_dtype(col) and not pd.api.types.is_bool_dtype(col)
        num = col if plain else col.map(numeric).astype(float)
        ok = pd.Series(np.isfinite(np.asarray(num, float)), index=col.index)
        ok &= (num == np.floor(num)) & (num >= info.min) & (num <= info.max)
        if ok.all():
            return (col if plain else col.map(lambda v: int(float(v)))).to_numpy(dtype=dtype)
    kind = "numbers (NaN where unknown)" if floats else "integers, none missing"
    bad = col[~ok].iloc[0]
    shown = (repr(bad) if isinstance(bad, str) else str(bad))[:40]
    raise OptionError(f"{what}: column {column!r} must hold {kind}, it holds {shown} "
                      f"({col.dtype}); convert it, e.g. with pandas.to_numeric")


def flag_values(df: Any, column: str, what: str) -> Any:
    """``df[column]`` as a numpy bool array, a missing value (NULL) False, else an
    :class:`OptionError` naming the column and the value.

    ``astype(bool)`` made a NULL of a GeoPackage boolean column (read as NaN: a feature added or
    cleared by hand in QGIS) and the text ``"false"`` True.

    Parameters
    ----------
    df : pandas.DataFrame
        The table (a GeoDataFrame).
    column : str
        The column; it must exist.
    what : str
        What the message calls the table, e.g. ``"the crossings layer of out.gpkg"``.

    Returns
    -------
    numpy.ndarray
        True where the value is true (True, 1, ``"true"``, ``"1"``, ``"yes"``), False where it is
        false (False, 0, ``"false"``, ``"0"``, ``"no"``, ``""``) or missing.
    """
    import numpy as np
    import pandas as pd

    col = df[column]
    if pd.api.types.is_bool_dtype(col) and not col.isna().any():
        return col.to_numpy(dtype=bool)
    words = {"true": True, "1": True, "yes": True, "false": False, "0": False, "no": False, "": False}

    def flag(v: Any) -> bool | None:
        if v is None or v is pd.NA or (isinstance(v, float) and math.isnan(v)):
            return False
        if isinstance(v, (bool, np.bool_)):
            return bool(v)
        if isinstance(v, (int, float, np.integer, np.floating)) and v in (0, 1):
            return bool(v)
        if isinstance(v, str):
            return words.get(v.strip().lower())
        return None

    out = [flag(v) for v in col]
    if None in out:
        bad = col.iloc[out.index(None)]
        raise OptionError(f"{what}: column {column!r} must hold true / false (or NULL), it holds "
                          f"{(repr(bad) if isinstance(bad, str) else str(bad))[:40]}; set it to true or false")
    return np.array(out, dtype=bool)


def has_column(df: Any, column: Any, what: str, *, option: str, default: str) -> bool:
    """Whether ``df`` has the column an option names; an absent one given explicitly is an error.

    The option's ``default`` column may be absent: the function then falls back as it documents
    (say, walking square to the road); any other name must be a column, so that a typo does not
    fall back silently.

    Parameters
    ----------
    df : pandas.DataFrame
        The table (a GeoDataFrame).
    column : str
        The column the option names.
    what : str
        What the message calls the table, e.g. ``"the crossings"``.
    option : str, keyword-only
        The option's name, e.g. ``"bearing_column"``.
    default : str, keyword-only
        The option's default column, which may be absent.

    Returns
    -------
    bool
        True when ``column`` is a column of ``df``; False when it is the absent ``default``.

    Raises
    ------
    OptionError
        ``column`` is not ``default`` and not a column of ``df``.
    """
    try:
        if column in df.columns:
            return True
    except TypeError:  # an unhashable name (a list)
        pass
    if isinstance(column, str) and column == default:
        return False
    names = [str(c) for c in df.columns if c != getattr(df, "_geometry_column_name", None)]
    shown = ", ".join(names[:20]) + (f", ... ({len(names)} in all)" if len(names) > 20 else "")
    raise OptionError(f"{option}={column!r} is not a column of {what} (columns: {shown or 'none'}); name one of "
                      f"them, or leave {option} out to use {default!r}")


def check_path(obj: object, what: str) -> None:
    """Raise :class:`InputTypeError` unless ``obj`` is a path (``str`` or :class:`os.PathLike`).

    Only the type is checked, not that the path exists.

    Parameters
    ----------
    obj : object
        The argument to check.
    what : str
        What the message calls it, e.g. ``"the OSM file"``.

    Raises
    ------
    InputTypeError
        If ``obj`` is neither a ``str`` nor an ``os.PathLike`` (bytes, None, an open file...).
    """
    import os

    if not isinstance(obj, str | os.PathLike):
        raise InputTypeError(f"{what} must be a file path (str or pathlib.Path), got {type(obj).__name__}")


def exception_summary(exc: BaseException, *, limit: int = 200, lines: int = 1) -> str:
    """The part of a library's exception that goes into one of our one-line messages.

    Parameters
    ----------
    exc : BaseException
        The exception; its ``strerror`` is used when it has one (OS errors).
    limit : int
        At most this many characters.
    lines : int
        Join this many non-blank lines of the message (some libraries put the useful part on the
        second line).

    Returns
    -------
    str
        One line: the first ``lines`` non-blank lines of the message, or the exception's type
        name when the message is empty or blank; a longer one is cut at a word and ends in "…".
    """
    text = str(getattr(exc, "strerror", None) or exc)
    # rasterio points at a GDAL error it does not show: nothing our reader could look up
    text = text.replace(" See previous exception for details.", "")
    found = [ln.strip() for ln in text.splitlines() if ln.strip()]
    out = " ".join(found[:max(1, lines)]) if found else type(exc).__name__
    if len(out) <= limit:
        return out
    cut = out[:max(1, limit - 1)]
    if " " in cut[limit // 2:]:  # end at a word, not inside one
        cut = cut[:cut.rindex(" ")]
    return cut.rstrip(" ,;:(") + "…"


def _is_int(v: object) -> bool:
    """A whole number: an int (not a bool) or a finite float without fraction."""
    import numpy as np  # here: `import zebra_gis` stays light

    return isinstance(v, (int, np.integer)) and not isinstance(v, (bool, np.bool_)) or (
        isinstance(v, (float, np.floating)) and math.isfinite(v) and float(v).is_integer())


def check_number(name: str, value: Any, *, option: str | None = None, low: float | None = None,
                 high: float | None = None, low_open: bool = False, high_open: bool = False,
                 integer: bool = False, none_ok: bool = False, example: str = "") -> Any:
    """Check one numeric option before any work: a finite number (not a bool, a string or
    ``pd.NA``) within the bounds, else a one-line :class:`OptionError` naming it.

    Parameters
    ----------
    name : str
        Parameter name in the message (``tolerance_m``).
    value : Any
        Its value.
    option : str, optional
        The CLI option (``--lr``), named as the fix.
    low, high : float, optional
        Bounds; ``low_open`` / ``high_open`` exclude them.
    low_open : bool, keyword-only
        ``low`` itself is not allowed (``value > low`` rather than ``>=``).
    high_open : bool, keyword-only
        ``high`` itself is not allowed (``value < high`` rather than ``<=``).
    integer : bool
        The value must be a whole number.
    none_ok : bool
        ``None`` is allowed (and returned as it is).
    example : str
        A value to suggest, e.g. ``"3e-3"``.

    Returns
    -------
    int, float or None
        The value (an int when ``integer``).

    Raises
    ------
    OptionError
        If it is not a finite number within the bounds.
    """
    import numpy as np

    if value is None and none_ok:
        return None
    number = isinstance(value, (int, float, np.integer, np.floating)) and not isinstance(value, (bool, np.bool_))
    try:
        ok = _is_int(value) if integer else number and math.isfinite(float(value))
        v = float(value) if ok else math.nan
    except OverflowError:  # an int beyond floats
        ok, v = False, math.nan
    if ok:
        ok = ((low is None or (v > low if low_open else v >= low))
              and (high is None or (v < high if high_open else v <= high)))
    if not ok:
        bounds = []
        if low is not None:
            bounds.append(f"{'>' if low_open else '>='} {low:g}")
        if high is not None:
            bounds.append(f"{'<' if high_open else '<='} {high:g}")
        what = "a whole number" if integer else "a number"
        fix = f"; use e.g. {option + ' ' if option else name + '='}{example}" if example else (
            f"; fix {option}" if option else "")
        try:
            shown = f"{float(value):g}" if number else repr(value)
        except OverflowError:
            shown = repr(value)[:40]
        raise OptionError(f"{name}={shown} must be {what}{' ' if bounds else ''}{' and '.join(bounds)}{fix}")
    return int(value) if integer else float(value)
