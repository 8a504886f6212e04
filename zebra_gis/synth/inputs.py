"""Vector inputs of the renderer: roads, crossings and context features in one metric CRS.

:func:`scene_inputs` accepts a road model (anything with ``.roads``, ``.intersections``,
``.blocks``, ``.osm_crossings`` and ``.crs``, as made by :func:`zebra_gis.roads.road_model_from_file`)
or a path to an OSM file. Context layers (buildings, trees, parks, tram lines, parking) come from
:func:`zebra_gis.osm.features_from_file`.
"""

from __future__ import annotations

import logging
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, cast

import geopandas as gpd
import numpy as np
import pandas as pd
import shapely
from pyproj import CRS, Transformer
from shapely.geometry import Point, box

from zebra_gis.errors import (
    CRSError,
    EmptyAreaError,
    InputFileNotFoundError,
    OSMError,
    UnsupportedFormatError,
)
from zebra_gis.geo import bbox_buffered_m, bbox_intersection, metric_problem

__all__ = ["SceneInputs", "scene_inputs", "DRIVABLE"]

log = logging.getLogger(__name__)

#: highway values drawn as carriageways (with their default widths in metres).
DRIVABLE = {
    "motorway": 11.0, "trunk": 10.5, "primary": 10.0, "secondary": 9.0, "tertiary": 8.0,
    "motorway_link": 6.0, "trunk_link": 6.0, "primary_link": 6.0, "secondary_link": 6.0,
    "tertiary_link": 6.0, "unclassified": 6.5, "residential": 6.5, "living_street": 5.0,
    "service": 4.5, "busway": 6.5, "road": 6.0,
}
#: highway values drawn as paved paths (pavement colour).
PATHS = {"footway": 2.5, "pedestrian": 6.0, "path": 2.0, "cycleway": 2.2, "steps": 2.0}

_FEATURE_TAGS: dict[str, dict[str, bool | str | list[str]]] = {
    "buildings": {"building": True},
    "green": {"natural": ["tree", "wood", "scrub"], "leisure": ["park", "garden"],
              "landuse": ["grass", "forest"]},
    "tram": {"railway": ["tram", "rail", "light_rail"]},
    "parking": {"amenity": "parking"},
}


@dataclass
class SceneInputs:
    """Everything the scene builder reads, in one projected metric CRS.

    Attributes
    ----------
    crs : pyproj.CRS
    extent : tuple of float
        ``(minx, miny, maxx, maxy)`` of the area to render, in ``crs``.
    roads : GeoDataFrame
        LineStrings with ``highway`` and ``width_m`` (carriageway width, metres), ``lanes``,
        ``oneway``, ``tram`` (bool).
    intersections : GeoDataFrame
        Points where three or more road ends meet.
    blocks : GeoDataFrame
        Polygons between the roads.
    crossings : GeoDataFrame
        OSM crossings: Points (nodes) and LineStrings (crossing ways) with ``osm_id``, ``zebra``.
    buildings, green, tram, parking : GeoDataFrame
        Context layers (may be empty).
    """

    crs: CRS
    extent: tuple[float, float, float, float]
    roads: gpd.GeoDataFrame
    intersections: gpd.GeoDataFrame
    blocks: gpd.GeoDataFrame
    crossings: gpd.GeoDataFrame
    buildings: gpd.GeoDataFrame
    green: gpd.GeoDataFrame
    tram: gpd.GeoDataFrame
    parking: gpd.GeoDataFrame
    source: str = ""
    notes: list[str] = field(default_factory=list)


def _empty(crs: CRS, **cols: Any) -> gpd.GeoDataFrame:
    return gpd.GeoDataFrame({k: pd.Series(dtype=v) for k, v in cols.items()},
                            geometry=gpd.GeoSeries([], crs=crs), crs=crs)


def _col(df: pd.DataFrame, name: str, default: Any) -> pd.Series:
    if name in df.columns:
        return df[name]
    return pd.Series([default] * len(df), index=df.index)


def _num(v: Any, default: float) -> float:
    try:
        if v is None or (isinstance(v, float) and np.isnan(v)):
            return default
        if isinstance(v, (list, tuple)):
            v = v[0]
        return float(str(v).split(";")[0].split()[0])
    except (TypeError, ValueError, IndexError):
        return default


def _first(v: Any) -> Any:
    return v[0] if isinstance(v, (list, tuple)) and v else v


def _normalise_roads(roads: gpd.GeoDataFrame, crs: CRS) -> gpd.GeoDataFrame:
    roads = roads[roads.geometry.notna() & ~roads.geometry.is_empty].copy()
    roads = roads.explode(index_parts=False, ignore_index=True)
    roads = roads[roads.geom_type == "LineString"]
    hw = _col(roads, "highway", "residential").map(lambda v: str(_first(v)))
    width = _col(roads, "width_m", np.nan)
    lanes = _col(roads, "lanes", np.nan)
    defaults = hw.map(lambda h: DRIVABLE.get(h, PATHS.get(h, 5.0)))
    w = [_num(a, d) for a, d in zip(width, defaults, strict=True)]
    lanes_n = [int(max(1, round(_num(v, 0)))) if _num(v, 0) > 0 else 0 for v in lanes]
    oneway = [str(_first(v)).lower() in ("true", "yes", "1", "-1") for v in _col(roads, "oneway", False)]
    tram = [bool(v) if not isinstance(v, float) or not np.isnan(v) else False
            for v in _col(roads, "tram", False)]
    names = [("" if v is None or (isinstance(v, float) and np.isnan(v)) else str(_first(v)))
             for v in _col(roads, "name", "")]
    out = gpd.GeoDataFrame(
        {"highway": hw.to_numpy(), "width_m": np.clip(np.asarray(w, float), 1.5, 40.0),
         "lanes": lanes_n, "oneway": oneway, "tram": tram, "name": names},
        geometry=roads.geometry.to_numpy(), crs=crs,
    )
    return out.reset_index(drop=True)


def _normalise_crossings(cr: gpd.GeoDataFrame | None, crs: CRS) -> gpd.GeoDataFrame:
    if cr is None or len(cr) == 0:
        return _empty(crs, osm_id="int64", zebra="bool", crossing="object")
    cr = cr[cr.geometry.notna()].copy()
    zebra = _col(cr, "zebra", None)
    crossing = _col(cr, "crossing", None).map(lambda v: None if v is None else str(_first(v)))
    markings = _col(cr, "crossing_markings", None)
    if "crossing:markings" in cr.columns and "crossing_markings" not in cr.columns:
        markings = cr["crossing:markings"]
    ref = _col(cr, "crossing_ref", None)
    painted = []
    for z, c, m, r in zip(zebra, crossing, markings, ref, strict=True):
        if isinstance(z, (bool, np.bool_)) and z:
            painted.append(True)
            continue
        m = None if m is None or (isinstance(m, float) and np.isnan(m)) else str(m)
        c = None if c is None or c == "nan" else c
        if m is not None:
            painted.append(m not in ("no", "none", "surface", "unmarked"))
        elif str(r) == "zebra":
            painted.append(True)
        else:
            painted.append(c in ("zebra", "marked", "uncontrolled", "traffic_signals"))
    osm_id = [int(_num(v, -1)) for v in _col(cr, "osm_id", -1)]
    return gpd.GeoDataFrame({"osm_id": osm_id, "zebra": painted, "crossing": crossing.to_numpy()},
                            geometry=cr.geometry.to_numpy(), crs=crs)


def _intersections_from_roads(roads: gpd.GeoDataFrame) -> gpd.GeoDataFrame:
    ends: dict[tuple[float, float], int] = {}
    for g in roads.geometry:
        c = np.asarray(g.coords)
        for p in (c[0], c[-1]):
            k = (round(float(p[0]), 1), round(float(p[1]), 1))
            ends[k] = ends.get(k, 0) + 1
    pts = [Point(k) for k, n in ends.items() if n >= 3]
    return gpd.GeoDataFrame({"degree": [ends[(p.x, p.y)] for p in pts]}, geometry=pts, crs=roads.crs)


def _blocks_from_roads(roads: gpd.GeoDataFrame, extent) -> gpd.GeoDataFrame:
    lines = list(roads.geometry) + [box(*extent).exterior]
    merged = shapely.union_all(lines)
    polys = [p for p in shapely.get_parts(shapely.polygonize(shapely.get_parts(merged))) if p.area > 50]
    return gpd.GeoDataFrame({"block_id": np.arange(len(polys))}, geometry=polys, crs=roads.crs)


def _to_crs(gdf: gpd.GeoDataFrame | None, crs: CRS) -> gpd.GeoDataFrame:
    if gdf is None or len(gdf) == 0:
        return _empty(crs)
    if gdf.crs is None:
        raise CRSError("a feature layer has no CRS; set it (EPSG:4326 for OSM) and retry")
    return gdf.to_crs(crs)


def scene_inputs(
    source: Any,
    *,
    bbox: tuple[float, float, float, float] | None = None,
    features: dict[str, gpd.GeoDataFrame] | None = None,
) -> SceneInputs:
    """Collect renderer inputs from a road model or an OSM file.

    Parameters
    ----------
    source : road model, SceneInputs or path
        A road model (``.roads``, ``.intersections``, ``.blocks``, ``.osm_crossings``, ``.crs``)
        or a path to ``.osm``, ``.osm.bz2``, ``.osm.pbf``.
    bbox : tuple of float, optional
        ``(W, S, E, N)`` in degrees; limits the rendered extent.
    features : dict, optional
        Context layers ``{"buildings", "green", "tram", "parking"}`` (any CRS). Read from the OSM
        file when ``source`` is a path and this is not given.

    Returns
    -------
    SceneInputs
    """
    if isinstance(source, SceneInputs):
        return source
    path = None
    if isinstance(source, (str, os.PathLike)):
        path = Path(source)
        if not path.exists():
            raise InputFileNotFoundError(f"OSM file not found: {path}; check the path")
        name = path.name.lower()
        if not name.endswith((".osm", ".osm.bz2", ".osm.pbf", ".pbf", ".xml", ".osm.gz")):
            raise UnsupportedFormatError(
                f"{path.name} is not an OSM file; give a .osm, .osm.bz2 or .osm.pbf extract")
        model = _road_model(path, bbox)
        if features is None:
            features = _features(path, bbox)
    else:
        model = source
    for attr in ("roads", "crs"):
        if not hasattr(model, attr):
            raise OSMError(f"road model lacks .{attr}; pass a RoadModel or an OSM file path")
    crs = CRS.from_user_input(model.crs)
    problem = metric_problem(crs, model.roads.to_crs(crs) if len(model.roads) else None)
    if problem is not None:
        raise CRSError(f"the road model's CRS: {problem}; use its metric UTM zone (road_model_from_file gives it)")
    roads = _normalise_roads(model.roads.to_crs(crs), crs)
    if len(roads) == 0:
        raise EmptyAreaError("no roads in the area; choose a bbox inside the OSM extract")
    data_extent = cast("tuple[float, float, float, float]", tuple(float(v) for v in roads.total_bounds))
    if bbox is not None:
        # the bbox within the data: a bbox far larger than the extract (a world one, a degree
        # around a district) renders the district as with no bbox, not empty land or nothing.
        # First in degrees, against the roads grown by 500 m (a world bbox's UTM corners are
        # nonsense), then in metres against the roads' own extent (the extent without a bbox)
        rw, rs, re_, rn = (float(v) for v in roads.to_crs(4326).total_bounds)
        clipped = bbox_intersection(bbox, bbox_buffered_m((rw, rs, re_, rn), 500.0))
        if clipped is None:
            raise EmptyAreaError(f"the bbox does not overlap the roads (lon {rw:.5f}..{re_:.5f}, lat {rs:.5f}.."
                                 f"{rn:.5f}); check W,S,E,N order and that it overlaps the data")
        w, s, e, n = clipped
        tr = Transformer.from_crs(4326, crs, always_xy=True)
        xs, ys = tr.transform([w, e, e, w], [s, s, n, n])
        asked = (min(xs), min(ys), max(xs), max(ys))
        extent = (max(asked[0], data_extent[0]), max(asked[1], data_extent[1]),
                  min(asked[2], data_extent[2]), min(asked[3], data_extent[3]))
        if extent[0] >= extent[2] or extent[1] >= extent[3]:
            raise EmptyAreaError(f"the bbox does not overlap the roads (lon {rw:.5f}..{re_:.5f}, lat {rs:.5f}.."
                                 f"{rn:.5f}); check W,S,E,N order and that it overlaps the data")
        if extent != asked:
            log.info("the bbox reaches beyond the data: rendering its overlap with the roads' extent, "
                     "%.0f x %.0f m (the bbox: %.0f x %.0f m)", extent[2] - extent[0], extent[3] - extent[1],
                     asked[2] - asked[0], asked[3] - asked[1])
    else:
        extent = data_extent
    ext_poly = box(*extent)
    keep = roads.intersects(ext_poly.buffer(60))
    roads = roads[keep].reset_index(drop=True)
    if len(roads) == 0:
        raise EmptyAreaError("the bbox holds no roads; check W,S,E,N order and that it overlaps the data")
    inter = getattr(model, "intersections", None)
    inter = _to_crs(inter, crs) if inter is not None and len(inter) else _intersections_from_roads(roads)
    inter = inter[inter.geom_type == "Point"]
    blocks = getattr(model, "blocks", None)
    blocks = _to_crs(blocks, crs) if blocks is not None and len(blocks) else _blocks_from_roads(roads, extent)
    blocks = blocks[blocks.geom_type.isin(["Polygon", "MultiPolygon"])]
    crossings = _normalise_crossings(
        _to_crs(getattr(model, "osm_crossings", None), crs) if getattr(model, "osm_crossings", None)
        is not None else None, crs)
    features = features or {}
    layers = {}
    for key in ("buildings", "green", "tram", "parking"):
        layers[key] = _to_crs(features.get(key), crs)
        g = layers[key]
        if len(g):
            layers[key] = g[g.intersects(ext_poly.buffer(80))].reset_index(drop=True)
    return SceneInputs(
        crs=crs, extent=extent, roads=roads,
        intersections=inter[inter.intersects(ext_poly.buffer(60))].reset_index(drop=True),
        blocks=blocks[blocks.intersects(ext_poly.buffer(60))].reset_index(drop=True),
        crossings=crossings[crossings.intersects(ext_poly.buffer(20))].reset_index(drop=True),
        source=str(path) if path is not None else str(getattr(model, "source", "")), **layers,
    )


# ------------------------------------------------------------------ OSM readers


def _road_model(path: Path, bbox):
    from zebra_gis.roads import road_model_from_file

    return road_model_from_file(path, bbox=bbox)


def _features(path: Path, bbox) -> dict[str, gpd.GeoDataFrame]:
    from zebra_gis.osm import features_from_file

    out = {}
    for key, tags in _FEATURE_TAGS.items():
        try:
            out[key] = features_from_file(path, tags, bbox=bbox)
        except EmptyAreaError:
            out[key] = None
    return out
