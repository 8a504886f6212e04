"""Write many named layers (+ run info + QGIS styles) into one GeoPackage, atomically.

The file is written to a temporary file next to ``path`` and moved into place with
:func:`os.replace` only when every layer, the ``run_info`` table and the ``layer_styles`` table
are complete; on any failure the temporary file is removed and an existing ``path`` is left
untouched.

GeoPackage version 1.2 is written by default (GDAL ≥ 3.9 would write 1.4, which QGIS 3.22 warns
about). QGIS styles are stored the way QGIS itself stores them (the ``layer_styles`` attribute
table, one default style per layer), so QGIS opens each layer with its style.
"""

from __future__ import annotations

import datetime as _dt
import importlib.metadata
import json
import logging
import math
import os
import platform
import re
import sqlite3
import sys
import urllib.parse
import uuid
from collections.abc import Iterable, Mapping
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from zebra_gis.errors import (
    CorruptFileError,
    CRSError,
    InputFileNotFoundError,
    OptionError,
    OutputError,
    ZebraGisError,
    exception_summary,
)
from zebra_gis.export.atomic import SEMICOLON_NAME

__all__ = [
    "write_geopackage",
    "gpkg_layers",
    "read_gpkg_layer",
    "collect_run_info",
    "default_style",
    "DEFAULT_GEOMETRY_TYPES",
    "STYLES_DIR",
]

log = logging.getLogger(__name__)

STYLES_DIR = Path(__file__).resolve().parent.parent / "styles"

#: Geometry type used for *empty* layers of these names (non-empty layers are inferred).
DEFAULT_GEOMETRY_TYPES: dict[str, str] = {
    "roads": "LineString",
    "crossing_links": "LineString",
    "intersections": "Point",
    "crossings": "Point",
    "crossings_truth": "Point",
    "labels": "Point",
    "osm_crossings": "Point",
    "blocks": "Polygon",
    "crossing_footprints": "Polygon",
    "chips": "Polygon",
    "negatives": "Polygon",
}
_SUFFIX_TYPES = (
    ("_points", "Point"), ("_pts", "Point"), ("_nodes", "Point"),
    ("_lines", "LineString"), ("_links", "LineString"), ("_edges", "LineString"),
    ("_polygons", "Polygon"), ("_footprints", "Polygon"), ("_blocks", "Polygon"),
    ("_areas", "Polygon"),
)

# Same schema as QGIS' QgsOgrProviderMetadata::saveStyle creates through OGR (GPKG driver DDL).
_LAYER_STYLES_DDL = """
CREATE TABLE "layer_styles" (
  "id" INTEGER PRIMARY KEY AUTOINCREMENT NOT NULL,
  "f_table_catalog" TEXT(256),
  "f_table_schema" TEXT(256),
  "f_table_name" TEXT(256),
  "f_geometry_column" TEXT(256),
  "styleName" TEXT(30),
  "styleQML" TEXT,
  "styleSLD" TEXT,
  "useAsDefault" BOOLEAN,
  "description" TEXT,
  "owner" TEXT(30),
  "ui" TEXT(30),
  "update_time" DATETIME DEFAULT (strftime('%Y-%m-%dT%H:%M:%fZ','now'))
)
"""

#: The attribution the ODbL asks of a database made from OpenStreetMap data.
OSM_ATTRIBUTION = "© OpenStreetMap contributors, ODbL 1.0 (https://www.openstreetmap.org/copyright)"
_OSM_LAYERS = {
    "roads": "Streets: OpenStreetMap highway ways as carriageways, with their widths",
    "intersections": "Street intersections (OpenStreetMap junctions, consolidated)",
    "blocks": "City blocks: polygonize of the street edges, minus the carriageways",
    "osm_crossings": "Pedestrian crossings already mapped in OpenStreetMap",
}
_IMAGERY_LAYERS = {
    "crossings": "Zebra crossings detected in the imagery, with orientation, verification and OSM conflation",
    "crossing_footprints": "Painted area of each detected crossing (oriented rectangle)",
    "crossing_links": "Block-to-block pedestrian links across the detected crossings",
    "chips": "Imagery windows read by the run, with their status",
}


def imagery_label(imagery: str | os.PathLike) -> str:
    """How a layer description names imagery: a URL as given (already redacted), a file by its
    name (not where it lay on the machine that ran), a glob with its folder's name."""
    name = os.fspath(imagery)
    if "://" in name:
        return name
    p = Path(name)
    return p.name if p.name and "*" not in p.name else f"{p.parent.name}/{p.name}"


def layer_descriptions(
    names: Iterable[str], *, imagery: str | None = None, imagery_attribution: str | None = None
) -> dict[str, str]:
    """What each known layer of ``names`` holds and whose data it is made from, for
    ``gpkg_contents.description`` (QGIS shows it in the layer's Information; GDAL as the layer's
    ``DESCRIPTION``): the OpenStreetMap attribution on every layer made from OSM (the ODbL asks
    it of derived databases), the imagery and its attribution on the detected layers.

    Parameters
    ----------
    names : iterable of str
        Layer names; names zebra_gis does not write are left out.
    imagery : str, optional
        The imagery the detections come from (a path: its file name is written; or a redacted
        URL).
    imagery_attribution : str, optional
        The imagery's copyright / attribution line.

    Returns
    -------
    dict of str to str
    """
    out: dict[str, str] = {}
    from zebra_gis import __version__

    seen = ""
    if imagery:
        seen = f"; found by zebra_gis {__version__} in {imagery_label(imagery)}"
    if imagery_attribution:
        seen += f" (imagery {imagery_attribution})"
    for name in names:
        if name in _OSM_LAYERS:
            out[name] = f"{_OSM_LAYERS[name]}. Data {OSM_ATTRIBUTION}."
        elif name in _IMAGERY_LAYERS:
            out[name] = f"{_IMAGERY_LAYERS[name]}{seen}. Street data {OSM_ATTRIBUTION}."
    return out


_RESERVED = {"layer_styles", "run_info"}
_PACKAGES = (
    "zebra_gis", "osmnx", "geopandas", "rasterio", "shapely", "pyproj", "onnxruntime",
    "pyogrio", "numpy", "pandas", "opencv-python-headless",
)


def library_versions() -> dict[str, str | None]:
    """Installed versions of zebra_gis and the libraries its results depend on (None: not installed).

    Synthetic renders depend on them (OpenCV draws and resamples, shapely lays out), so the
    patch and scene writers record them beside the seed: the same seed gives the same images
    only with the same versions.
    """
    out: dict[str, str | None] = {}
    for name in _PACKAGES:
        try:
            out[name] = importlib.metadata.version(name)
        except importlib.metadata.PackageNotFoundError:
            out[name] = None
    return out


def _now_iso() -> str:
    return _dt.datetime.now(_dt.UTC).strftime("%Y-%m-%dT%H:%M:%S.%fZ")[:-4] + "Z"


def collect_run_info(**extra: Any) -> dict[str, Any]:
    """Provenance for a run: package versions, GDAL version, time (ISO UTC), platform, + ``extra``.

    Parameters
    ----------
    **extra
        Inputs, parameters... (any JSON-serialisable values); they override the defaults.

    Returns
    -------
    dict
        Keys like ``version.osmnx``, ``gdal``, ``time_utc``, ``platform``, ``python``.
    """
    info: dict[str, Any] = {"time_utc": _now_iso()}
    info.update({f"version.{name}": v for name, v in library_versions().items()})
    try:
        import rasterio

        info["gdal"] = rasterio.__gdal_version__
    except Exception:  # pragma: no cover - rasterio is a dependency
        info["gdal"] = None
    try:
        import pyogrio

        info["gdal.pyogrio"] = pyogrio.__gdal_version_string__
    except Exception:  # pragma: no cover
        pass
    info["platform"] = platform.platform()
    info["python"] = sys.version.split()[0]
    info.update(extra)
    return info


def default_style(layer: str) -> str | None:
    """The packaged QGIS style (QML text) for a layer name, or ``None`` when there is none.

    Parameters
    ----------
    layer : str
        The layer name; its style is ``<layer>.qml`` in :data:`STYLES_DIR`.

    Returns
    -------
    str or None
    """
    # only the packaged files, by name: a layer name of 300 characters made is_file() a raw
    # 'OSError: [Errno 36] File name too long'
    styles = {q.stem: q for q in STYLES_DIR.glob("*.qml")}
    return styles[layer].read_text(encoding="utf-8") if layer in styles else None


# -- value conversion -------------------------------------------------------------------------------
def _json_default(o: Any) -> Any:
    if isinstance(o, np.ndarray):
        return o.tolist()
    if isinstance(o, np.generic):
        return o.item()
    if isinstance(o, (set, frozenset)):
        return sorted(o, key=str)
    if isinstance(o, (_dt.datetime, _dt.date)):
        return o.isoformat()
    if hasattr(o, "__geo_interface__"):
        return o.__geo_interface__
    return str(o)


def _clean_nan(o: Any) -> Any:
    if isinstance(o, float) and not math.isfinite(o):
        return None
    if isinstance(o, dict):
        return {str(k): _clean_nan(v) for k, v in o.items()}
    if isinstance(o, (list, tuple)):
        return [_clean_nan(v) for v in o]
    return o


def _to_json(v: Any) -> Any:
    if v is None:
        return None
    if isinstance(v, np.ndarray):
        v = v.tolist()
    return json.dumps(_clean_nan(v), default=_json_default, ensure_ascii=False)


_CONTAINERS = (list, tuple, dict, set, frozenset, np.ndarray)


def _is_bool(v: Any) -> bool:
    return isinstance(v, (bool, np.bool_))


def _prepare_frame(name: str, df: pd.DataFrame) -> pd.DataFrame:
    """Copy of ``df`` with container columns as JSON text, flag columns with missing values as
    nullable booleans, and a plain index."""
    geom_name = getattr(df, "_geometry_column_name", None) if hasattr(df, "geometry") else None
    out = df
    if not isinstance(df.index, pd.RangeIndex) and any(n is not None for n in df.index.names):
        out = out.reset_index()
    changed = {}
    for col in out.columns:
        if col == geom_name:
            continue
        s = out[col]
        if s.dtype == object and s.map(lambda v: isinstance(v, _CONTAINERS)).any():
            changed[col] = s.map(lambda v: _to_json(v) if isinstance(v, _CONTAINERS) else v)
            log.debug("layer %s: column %s written as JSON text", name, col)
        elif s.dtype == object and s.notna().any() and s[s.notna()].map(_is_bool).all():
            # True / False with None or NaN (a concat of frames, a flag unknown for some rows):
            # GDAL would write TEXT 'True' / 'False'; a nullable boolean stays BOOLEAN with NULLs
            changed[col] = s.astype("boolean")
    if changed:
        out = out.copy()
        for col, s in changed.items():
            out[col] = s
    return out


def _geometry_type_for(name: str, hint: str | None) -> str:
    if hint:
        return hint
    if name in DEFAULT_GEOMETRY_TYPES:
        return DEFAULT_GEOMETRY_TYPES[name]
    for suffix, gt in _SUFFIX_TYPES:
        if name.endswith(suffix):
            return gt
    return "Unknown"


_GENERIC_TYPES = {"unknown", "geometry"}


def _check_declared_type(name: str, declared: str, frame: pd.DataFrame) -> bool:
    """Whether the geometries of ``frame`` go in promoted to multi (``declared`` a Multi type);
    raise when they do not fit the type ``declared`` for the layer ``name``.

    GDAL would write them anyway: a MultiPolygon block in a layer declared Polygon made every
    feature a MultiPolygon under a ``POLYGON`` ``gpkg_geometry_columns`` entry (the GeoPackage
    standard's requirement 32; QGIS and GDAL then read another type than declared)."""
    kinds = set(frame.geometry.dropna().geom_type)
    # (a Z / M / ZM type, "Point Z" or "Multi Polygon Z", holds what shapely calls Point, MultiPolygon)
    want = re.sub(r"\s+(zm|z|m)$", "", declared.strip(), flags=re.IGNORECASE).replace(" ", "").lower()
    if not kinds or want in _GENERIC_TYPES:
        return False
    multi = want.startswith("multi")
    fits = {want, want[5:]} if multi else {want}
    bad = sorted(k for k in kinds if k.lower() not in fits)
    if bad:
        raise OptionError(f"layer {name!r} is declared {declared} (geometry_types) but holds {', '.join(bad)} "
                          "geometries; declare their type (a Multi type for single and multi parts, "
                          "'Unknown' for a mix of kinds) or leave the layer out of geometry_types")
    return multi


def _is_spatial(df: pd.DataFrame) -> bool:
    try:
        import geopandas as gpd
    except ImportError:  # pragma: no cover
        return False
    return isinstance(df, gpd.GeoDataFrame) and df._geometry_column_name in df.columns


def gpkg_layers(path: str | os.PathLike, *, expected: str = "a GeoPackage") -> set[str]:
    """Names of the layers (and attribute tables) of a GeoPackage, with one-line errors.

    Parameters
    ----------
    path : path
        The ``.gpkg``.
    expected : str, keyword-only
        What the file should be, for the message (e.g. ``"a zebra-gis detect output"``).

    Raises
    ------
    InputFileNotFoundError
        ``path`` does not exist.
    CorruptFileError
        It is empty, truncated or not a GeoPackage.
    OptionError
        The file name holds ``;``, which GDAL cannot open (:data:`~zebra_gis.export.atomic.SEMICOLON_NAME`).
    """
    import pyogrio

    p = Path(path)
    if not p.exists():
        raise InputFileNotFoundError(f"{p} does not exist; give {expected}")
    if p.is_dir():
        raise CorruptFileError(f"{p} is a folder; give {expected} (a .gpkg file)")
    if ";" in p.name:  # (GDAL would open "run" for "run;1.gpkg": "No such file")
        raise OptionError(f"cannot read {str(p)!r}: {SEMICOLON_NAME}")
    try:
        return {str(n) for n, _ in pyogrio.list_layers(p)}
    except Exception as exc:  # pyogrio's DataSourceError, sqlite's errors
        raise CorruptFileError(f"cannot open {p.name} as a GeoPackage ({exception_summary(exc, limit=120)}); "
                               f"it is empty, truncated or another format: give {expected}") from None


def read_gpkg_layer(path: str | os.PathLike, layer: str, *, expected: str = "a GeoPackage") -> Any:
    """Read one layer of a GeoPackage (a GeoDataFrame, or a DataFrame for attribute tables).

    Parameters
    ----------
    path : path
        The ``.gpkg``.
    layer : str
        Name of the layer (or attribute table) to read.
    expected : str, keyword-only
        What the file should be, for the messages (e.g. ``"a zebra-gis detect output"``).

    Returns
    -------
    geopandas.GeoDataFrame or pandas.DataFrame

    Raises
    ------
    CorruptFileError
        Naming the layer, when it is missing or cannot be read (and the errors of
        :func:`gpkg_layers`: :class:`~zebra_gis.errors.InputFileNotFoundError`,
        :class:`~zebra_gis.errors.CorruptFileError`).
    CRSError
        A layer with geometries has no CRS, or none on the Earth (``srs_id`` -1, GeoPackage's
        "Undefined Cartesian SRS"): its features cannot be placed.
    """
    import pyogrio

    p = Path(path)
    if layer not in gpkg_layers(p, expected=expected):
        raise CorruptFileError(f"{p.name} has no layer {layer!r}; give {expected}")
    try:
        df = pyogrio.read_dataframe(p, layer=layer)
    except Exception as exc:
        raise CorruptFileError(f"cannot read layer {layer!r} of {p.name} ({exception_summary(exc, limit=120)}); "
                               f"the file may be damaged: give {expected}") from None
    # a layer without a CRS (written so, or its srs_id set to -1, "Undefined Cartesian SRS", by
    # hand) cannot be placed on the Earth: geopandas' 'Cannot transform naive geometries' or
    # pyproj's 'Error creating Transformer from CRS' were raw tracebacks of export-osm / evaluate
    placed = hasattr(df, "geometry") and "geometry" in df.columns  # (attribute tables have no CRS to have)
    crs: Any = getattr(df, "crs", None) if placed else None
    if placed and (crs is None or not (crs.is_geographic or crs.is_projected)):
        what = "no CRS" if crs is None else f"no CRS on the Earth ({crs.name})"
        raise CRSError(f"layer {layer!r} of {p.name} has {what}, so its features cannot be placed; set its CRS "
                       f"(QGIS: Layer CRS; ogr2ogr -a_srs EPSG:4326), or give {expected}")
    return df


# -- main entry point -------------------------------------------------------------------------------
def write_geopackage(
    path: str | os.PathLike,
    layers: Mapping[str, pd.DataFrame],
    *,
    run_info: Mapping[str, Any] | None = None,
    overwrite: bool = False,
    styles: Mapping[str, str | None] | None = None,
    default_styles: bool = True,
    geometry_types: Mapping[str, str] | None = None,
    gpkg_version: str = "1.2",
    update: bool = False,
    descriptions: Mapping[str, str] | None = None,
) -> Path:
    """Write named layers into one GeoPackage (atomically), with run info and QGIS styles.

    Parameters
    ----------
    path : str or Path
        Output ``.gpkg``.
    layers : mapping of str to GeoDataFrame or DataFrame
        Layer name → data. GeoDataFrames become feature layers (their CRS is written);
        plain DataFrames become attribute tables. Empty GeoDataFrames still create the layer
        with its columns; the geometry type comes from ``geometry_types``, else
        :data:`DEFAULT_GEOMETRY_TYPES` / the name's suffix (``_points``, ``_lines``...), else
        "Unknown". Columns of lists / tuples / dicts / sets / numpy arrays are stored as JSON
        text; bool columns stay boolean, also with missing values (True / False with None or NaN:
        BOOLEAN with NULLs, not the text 'True' / 'False'). A *named* index (a MultiIndex with a named level) is written as
        columns; an unnamed one is not written (unlike ``GeoDataFrame.to_file``, which writes a
        non-default unnamed index as ``index``): name it (``df.rename_axis("id")``) or
        ``reset_index()`` first to keep it.
    run_info : mapping, optional
        Written as an attribute table ``run_info`` with text columns ``key`` and ``value``
        (non-string values JSON-encoded). See :func:`collect_run_info`.
    overwrite : bool
        Replace an existing file; otherwise :class:`~zebra_gis.errors.OutputExistsError`, also
        when another program creates ``path`` while the layers are written (it is left as it is).
    styles : mapping of str to str or None, optional
        Layer name → QML text or path of a ``.qml`` file; ``None`` / ``""`` means no style for that
        layer. Overrides the packaged defaults.
    default_styles : bool
        Use the packaged ``zebra_gis/styles/<layer>.qml`` for layers not in ``styles``.
    geometry_types : mapping of str to str, optional
        Geometry type for (empty) layers, e.g. ``{"crossings": "Point"}``. For a layer with
        geometries it must fit them (a Multi type also takes single parts, promoted; ``"Unknown"``
        any mix), else :class:`~zebra_gis.errors.OptionError`: GDAL would declare one type and
        store another, against the GeoPackage standard.
    gpkg_version : {"1.2", "1.3"}
        GeoPackage version (QGIS 3.22 warns about 1.4).
    update : bool
        Add the layers to an existing GeoPackage instead of replacing the file: a layer of the same
        name (and its style) is replaced, every other layer kept; ``run_info`` gains this write's
        rows with keys prefixed ``"<layer>:"``. A missing file is created. (What QGIS does when a
        Processing output names a layer of an existing GeoPackage.) Atomic as well: the file is
        copied, the copy updated and moved back.
    descriptions : mapping of str to str, optional
        Layer name → text for ``gpkg_contents.description`` (what the layer holds, whose data it
        is; see :func:`layer_descriptions`).

    Returns
    -------
    pathlib.Path
        ``path``.

    Raises
    ------
    OutputExistsError, OutputError, ValueError
    """
    import pyogrio

    path = Path(path)
    if gpkg_version not in ("1.2", "1.3"):
        raise OptionError(f"gpkg_version must be '1.2' or '1.3', got {gpkg_version!r}")
    from zebra_gis.export.atomic import check_output_path, move_into_place, remove_temporary

    # an existing file (without overwrite), a folder, a missing or unwritable folder, a device
    check_output_path(path, overwrite=overwrite or update, option="the GeoPackage", regular_file=True,
                      suffixes=(".gpkg",))
    if path.is_symlink():  # keep the link: replace the file it points to (as write_atomically)
        path = path.resolve()
    update = update and path.exists()
    if update and not _is_geopackage(path):
        raise OutputError(f"{str(path)!r} exists and is not a GeoPackage: layers cannot be added to it; "
                          "choose another path")
    if not isinstance(layers, Mapping):
        raise OptionError(f"layers must be a mapping of layer name to (Geo)DataFrame, got {type(layers).__name__}; "
                          "e.g. write_geopackage(path, {'crossings': gdf})")
    if not layers:
        raise OptionError("write_geopackage needs at least one layer")
    for name in layers:
        if not isinstance(name, str) or not name:
            raise OptionError(f"layer names must be non-empty strings, got {name!r}")
        if name in _RESERVED:
            raise OptionError(f"layer name {name!r} is reserved (used for run info / QGIS styles)")
        if name.lower() in {n.lower() for n in layers if n != name}:
            raise OptionError(f"layer names differ only by case ({name!r}); GeoPackage ignores case")
    geometry_types = dict(geometry_types or {})
    qml = _resolve_styles(layers, styles, default_styles)

    tmp = path.with_name(f".{path.name[:200]}.{uuid.uuid4().hex[:8]}.tmp.gpkg")  # NAME_MAX is 255
    dataset_options = {"VERSION": gpkg_version}
    first = not update
    try:
        if update:  # the layers go into a copy of the file, moved back when all is written
            _copy_geopackage(path, tmp)
            _drop_styles(tmp, list(layers))
        for name, df in layers.items():
            if not isinstance(df, pd.DataFrame):
                raise OptionError(f"layer {name!r} must be a (Geo)DataFrame, got {type(df).__name__}")
            folded = pd.Index([str(c).lower() for c in df.columns])
            if folded.has_duplicates:  # (pandas: an AttributeError; GDAL: "Error adding field", x beside X)
                twice = [str(c) for c, d in zip(df.columns, folded.duplicated(keep=False), strict=True) if d]
                raise OptionError(f"layer {name!r} has the columns {', '.join(map(repr, twice[:4]))}: GeoPackage field "
                                  "names must differ (ignoring case); rename or drop the duplicates")
            frame = _prepare_frame(name, df)
            kw: dict[str, Any] = {"layer": name, "driver": "GPKG"}
            if descriptions and descriptions.get(name):
                kw["layer_options"] = {"DESCRIPTION": str(descriptions[name])}
            if first:
                kw["dataset_options"] = dataset_options
            if _is_spatial(frame):
                if frame.crs is None:
                    log.warning("layer %s has no CRS; QGIS will ask for one", name)
                if name in geometry_types or len(frame) == 0 or frame.geometry.isna().all():
                    kw["geometry_type"] = _geometry_type_for(name, geometry_types.get(name))
                    kw["promote_to_multi"] = _check_declared_type(name, kw["geometry_type"], frame)
                else:
                    kw["promote_to_multi"] = None
            else:
                frame = pd.DataFrame(frame)
            try:
                pyogrio.write_dataframe(frame, tmp, **kw)
            except Exception as exc:
                raise OutputError(
                    f"could not write layer {name!r} to {str(path)!r}: "
                    f"{exception_summary(exc)}; "
                    "check the layer's column types (numbers, text, bool, datetime, JSON-able)"
                ) from None
            first = False
        step = "write the run_info table of"
        try:
            if run_info is not None:
                prefix = f"{'+'.join(layers)}:" if update else ""
                rows = [
                    (prefix + str(k), v if (v is None or isinstance(v, str)) else _to_json(v))
                    for k, v in run_info.items()
                ]
                table = pd.DataFrame(rows, columns=["key", "value"], dtype=object).astype({"key": str})
                if update and "run_info" in {str(n) for n in pyogrio.list_layers(tmp)[:, 0]}:
                    old_rows = pyogrio.read_dataframe(tmp, layer="run_info")
                    keep = ~old_rows["key"].astype(str).str.startswith(prefix)
                    table = pd.concat([pd.DataFrame(old_rows[keep]), table], ignore_index=True)
                pyogrio.write_dataframe(table, tmp, layer="run_info", driver="GPKG")
            step = "write the layer_styles table of"
            if qml:
                _write_layer_styles(tmp, qml)
            step = "move the finished file onto"
            # without overwrite, never onto a file another run wrote meanwhile (the check above was
            # before the work)
            move_into_place(tmp, path, overwrite=overwrite or update, option="the GeoPackage")
        except (OSError, RuntimeError, sqlite3.Error) as exc:  # pyogrio's errors are RuntimeErrors
            if isinstance(exc, ZebraGisError):
                raise
            raise OutputError(f"could not {step} {str(path)!r}: {exception_summary(exc)}; "
                              "check the path, disk space and permissions (an existing file is unchanged)") from None
    except BaseException:
        remove_temporary(tmp)
        raise
    log.info("wrote %s (%d layers%s)", path, len(layers), ", styled" if qml else "")
    return path


def _resolve_styles(
    layers: Mapping[str, Any], styles: Mapping[str, str | None] | None, default_styles: bool
) -> dict[str, str]:
    styles = dict(styles or {})
    unknown = set(styles) - set(layers)
    if unknown:
        log.warning("styles given for layers that are not written: %s", sorted(unknown))
    out: dict[str, str] = {}
    for name in layers:
        if name in styles:
            s = styles[name]
            if not s:
                continue
            text = str(s)
            if not text.lstrip().startswith("<"):
                p = Path(text)
                if not p.is_file():
                    raise OptionError(f"style for layer {name!r} is neither QML text nor a .qml file: {text!r}")
                text = p.read_text(encoding="utf-8")
            out[name] = text
        elif default_styles:
            s = default_style(name)
            if s is not None:
                out[name] = s
    return out


def _sqlite_uri(path: str | os.PathLike, *, mode: str = "ro", pathmod: Any = os.path) -> str:
    """The SQLite ``file:`` URI of ``path``, with ``?mode=``.

    The path is made absolute and percent-encoded (a ``#``, ``?`` or ``%`` in a file name is
    no URI syntax: ``file:run#1.gpkg`` opened ``run``), with forward slashes and one more
    leading slash than it has: ``file:///home/x.gpkg``, ``file:///C:/x.gpkg`` and, for a
    Windows share, ``file:////server/share/x.gpkg`` (``file://server/...`` would name a host,
    which SQLite refuses).

    Parameters
    ----------
    path : path
        The database file.
    mode : str, keyword-only
        SQLite's ``mode`` (``ro``, ``rw``, ``rwc``).
    pathmod : module, keyword-only
        :mod:`os.path`, or :mod:`ntpath` to build the Windows form elsewhere (tests).

    Returns
    -------
    str
    """
    p = pathmod.abspath(os.fspath(path)).replace(pathmod.sep, "/")
    return "file://" + ("" if p.startswith("/") else "/") + urllib.parse.quote(os.fsencode(p), safe="/:") + f"?mode={mode}"


def _is_geopackage(path: Path) -> bool:
    """Whether ``path`` is an SQLite file with the GeoPackage tables."""
    try:
        with open(path, "rb") as f:
            if f.read(16) != b"SQLite format 3\x00":
                return False
        con = sqlite3.connect(_sqlite_uri(path, mode="ro"), uri=True)
        try:
            return con.execute("SELECT 1 FROM sqlite_master WHERE type='table' AND name='gpkg_contents'"
                               ).fetchone() is not None
        finally:
            con.close()
    except (OSError, sqlite3.Error):
        return False


def _copy_geopackage(path: Path, tmp: Path) -> None:
    """Copy the GeoPackage ``path`` to ``tmp`` as SQLite sees it, with what another program (QGIS
    opens GeoPackages in WAL mode) has committed to its ``-wal`` file, which is first written back
    into the file (a checkpoint), so that the copy moved over ``path`` leaves no stale ``-wal``."""
    try:
        con = sqlite3.connect(path, timeout=10)
        try:
            busy = con.execute("PRAGMA wal_checkpoint(TRUNCATE)").fetchone()[0]
            if busy:
                raise OutputError(f"{str(path)!r} is being written by another program; close its layers "
                                  "there (QGIS: remove them or stop editing) or choose another file")
            out = sqlite3.connect(tmp)
            try:
                con.backup(out)
            finally:
                out.close()
        finally:
            con.close()
    except sqlite3.Error as exc:
        raise OutputError(f"could not copy {str(path)!r} to add layers to it: {exception_summary(exc)}; "
                          "check disk space and permissions (the file is unchanged)") from None


def _has_table(con: sqlite3.Connection, name: str) -> bool:
    return con.execute("SELECT 1 FROM sqlite_master WHERE type='table' AND name=?", (name,)).fetchone() is not None


# GDAL's own triggers on a table it creates, which keep ``gpkg_ogr_contents`` right whoever adds
# or deletes rows (GDAL trusts that count: ogrinfo, QGIS' feature count)
_COUNT_TRIGGERS = (
    'CREATE TRIGGER IF NOT EXISTS "trigger_insert_feature_count_layer_styles" AFTER INSERT ON "layer_styles" '
    "BEGIN UPDATE gpkg_ogr_contents SET feature_count = feature_count + 1 "
    "WHERE lower(table_name) = lower('layer_styles'); END",
    'CREATE TRIGGER IF NOT EXISTS "trigger_delete_feature_count_layer_styles" AFTER DELETE ON "layer_styles" '
    "BEGIN UPDATE gpkg_ogr_contents SET feature_count = feature_count - 1 "
    "WHERE lower(table_name) = lower('layer_styles'); END",
)


def _count_layer_styles(con: sqlite3.Connection) -> None:
    """Set ``layer_styles``' row of ``gpkg_ogr_contents`` (when the file has that table) to its
    row count and add GDAL's triggers that keep it so: without them a style added by another
    program than GDAL (sqlite3, a script) left the count GDAL reports one short."""
    if not _has_table(con, "gpkg_ogr_contents"):
        return
    n = con.execute("SELECT COUNT(*) FROM layer_styles").fetchone()[0]
    con.execute("DELETE FROM gpkg_ogr_contents WHERE lower(table_name) = 'layer_styles'")
    con.execute("INSERT INTO gpkg_ogr_contents (table_name, feature_count) VALUES ('layer_styles', ?)", (n,))
    for ddl in _COUNT_TRIGGERS:
        con.execute(ddl)


def _drop_styles(gpkg: Path, names: list[str]) -> None:
    """Remove the stored styles of layers ``names`` (about to be replaced) from ``gpkg``."""
    con = sqlite3.connect(gpkg)
    try:
        with con:
            if _has_table(con, "layer_styles"):
                _count_layer_styles(con)  # (a file of an earlier version has no triggers yet)
                con.executemany("DELETE FROM layer_styles WHERE f_table_name = ?", [(n,) for n in names])
    finally:
        con.close()


def _write_layer_styles(gpkg: Path, qml: Mapping[str, str]) -> None:
    """Create QGIS' ``layer_styles`` table in ``gpkg`` (unless it has one) and add one default
    style per layer."""
    now = _now_iso()
    con = sqlite3.connect(gpkg)
    try:
        with con:
            geom_cols = dict(
                con.execute("SELECT table_name, column_name FROM gpkg_geometry_columns").fetchall()
            )
            if not _has_table(con, "layer_styles"):
                con.execute(_LAYER_STYLES_DDL)
                con.execute(
                    "INSERT INTO gpkg_contents (table_name, data_type, identifier, description, "
                    "last_change, srs_id) VALUES ('layer_styles', 'attributes', 'layer_styles', '', ?, 0)",
                    (now,),
                )
            for name, text in qml.items():
                con.execute(
                    'INSERT INTO layer_styles (f_table_catalog, f_table_schema, f_table_name, '
                    'f_geometry_column, styleName, styleQML, styleSLD, useAsDefault, description, '
                    'owner, ui, update_time) VALUES (?, ?, ?, ?, ?, ?, ?, 1, ?, ?, NULL, ?)',
                    ("", "", name, geom_cols.get(name, ""), name, text, "",
                     "zebra_gis default style", "", now),
                )
            _count_layer_styles(con)
    finally:
        con.close()
