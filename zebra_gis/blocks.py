"""City blocks: the faces of the street network minus the carriageway.

Method (as in the paper's location-wise verification): node the road centre lines
(:func:`shapely.union_all`, so crossing lines are split), polygonize them (every enclosed face of
the network; dead-end streets form no face), subtract the carriageway (each road buffered by
``width_m / 2``), split multipart remnants and drop slivers.

Faces touching the data's outer boundary are *kept*: :func:`shapely.polygonize` never produces
the unbounded outer face, and every face it produces is closed by mapped streets, so faces at a
clipped edge are real (if partial) blocks. With ``extent`` (the area the data covers, e.g. the
extract's bounding box), the extent's boundary closes the network as well: the land between the
outermost streets and the edge of the data becomes blocks flagged ``at_data_edge``. Without it,
a crossing on a street at the edge of an extract has a block on one side only and fails the
location check although the other side is simply not in the data. Bridges/tunnels crossing other streets are noded like
at-grade crossings (OSM layers are not modelled), which can split a block in two.
"""

from __future__ import annotations

import logging
from collections.abc import Iterable

import geopandas as gpd
import numpy as np
import shapely

from zebra_gis.errors import LINES, CRSError, OptionError, check_number
from zebra_gis.geo import carriageway_widths_m, require_metric

log = logging.getLogger(__name__)

__all__ = ["blocks_from_roads", "carriageway"]

#: Extra distance (m) beyond half the road width within which a block "touches" a main road.
TOUCH_MARGIN_M = 1.0


def carriageway(roads: gpd.GeoDataFrame, *, cap_style: str = "round", quad_segs: int = 8) -> shapely.Geometry:
    """Union of the roads buffered by ``width_m / 2`` (metres; the roads' CRS must be metric).

    Round caps and joins (default) leave no wedge gaps where segments meet at an angle.

    Parameters
    ----------
    roads : geopandas.GeoDataFrame
        Road centre lines in a metric CRS with a ``width_m`` column (carriageway width in metres,
        e.g. :attr:`RoadModel.roads`); it is not checked here.
    cap_style : str, keyword-only
        Shapely buffer cap style at line ends: ``"round"``, ``"flat"`` or ``"square"``.
    quad_segs : int, keyword-only
        Segments per quarter circle of the round caps and joins.

    Returns
    -------
    shapely.Geometry
        The carriageway (Polygon or MultiPolygon) in the roads' CRS; an empty Polygon for no roads.
    """
    geoms = np.asarray(roads.geometry.values, dtype=object)
    if len(geoms) == 0:
        return shapely.Polygon()
    widths = carriageway_widths_m(roads, purpose="for the carriageway")  # a NaN width was a road left out
    bufs = shapely.buffer(geoms, widths / 2.0, cap_style=cap_style, quad_segs=quad_segs)
    return shapely.union_all(bufs)


def highway_classes(classes: Iterable[str]) -> tuple[str, ...]:
    """``classes`` as a tuple of highway values; a single string is an error (it would be read
    letter by letter)."""
    if isinstance(classes, str):
        raise OptionError(f"main_road_classes must be a collection of highway values, e.g. ({classes!r},), "
                          f"not the string {classes!r}")
    if not isinstance(classes, Iterable):
        raise OptionError(f"main_road_classes must be a collection of highway values, e.g. ('primary', "
                          f"'secondary'), or () for none; got {type(classes).__name__}")
    return tuple(str(c) for c in classes)


def blocks_from_roads(
    roads: gpd.GeoDataFrame,
    *,
    main_road_classes: Iterable[str] = ("motorway", "trunk", "primary", "secondary"),
    min_area_m2: float = 20.0,
    include_all_ways: bool = True,
    extent: shapely.Geometry | None = None,
) -> gpd.GeoDataFrame:
    """City blocks from road centre lines (with ``width_m`` and ``highway`` columns).

    Parameters
    ----------
    roads
        Road segments in a metric CRS (e.g. :attr:`RoadModel.roads`).
    main_road_classes
        ``highway`` classes that count as main roads for ``touches_main_road``.
    min_area_m2
        Remnants smaller than this (m²) are dropped as slivers.
    include_all_ways
        True (default): every road bounds faces. False: only roads of ``main_road_classes`` bound
        faces (coarse "super-blocks"), minor streets inside are still subtracted as carriageway.
    extent
        Optional polygon (roads' CRS) of the area the data covers; its boundary closes the
        network at the edge of the data (see the module docstring) and blocks are clipped to it.

    Returns
    -------
    geopandas.GeoDataFrame
        Columns ``block_id`` (int), ``area_m2``, ``touches_main_road`` (bool: the block lies within
        ``width_m / 2 + 1`` m of a main-road centre line), ``at_data_edge`` (bool: the block
        is closed by the ``extent`` boundary, so it is partial), Polygon geometry; the roads' CRS.
    """
    require_metric(roads, "the roads", geom_types=LINES)  # RoadModel.roads are in the local UTM zone
    crs = roads.crs
    cols = {
        "block_id": np.zeros(0, "int64"),
        "area_m2": np.zeros(0),
        "touches_main_road": np.zeros(0, bool),
        "at_data_edge": np.zeros(0, bool),
    }
    missing = [c for c in ("highway", "width_m") if c not in roads.columns]
    if missing:
        raise OptionError(f"the roads have no {' and no '.join(missing)} column; give road segments with highway "
                          "and width_m (RoadModel.roads, zebra_gis.roads.roads_from_graph)")
    main_road_classes = highway_classes(main_road_classes)
    min_area_m2 = check_number("min_area_m2", min_area_m2, low=0)
    if extent is not None:
        if not isinstance(extent, shapely.Geometry):
            raise OptionError(f"extent must be a shapely polygon in the roads' CRS, got {type(extent).__name__} "
                              "(for a GeoDataFrame: gdf.to_crs(roads.crs).union_all())")
        if len(roads) and not extent.is_empty and not extent.intersects(shapely.box(*roads.total_bounds)):
            raise CRSError("the extent does not overlap the roads; give it in the roads' CRS "
                           f"({roads.crs.name}), not in degrees")
    if len(roads) == 0:
        return gpd.GeoDataFrame(cols, geometry=[], crs=crs)
    is_main = roads["highway"].isin(main_road_classes).to_numpy()
    lines = np.asarray(roads.geometry.values, dtype=object)
    face_lines = lines if include_all_ways else lines[is_main]
    if len(face_lines) == 0:
        return gpd.GeoDataFrame(cols, geometry=[], crs=crs)
    edge_line = None
    if extent is not None and not extent.is_empty:
        edge_line = extent.boundary
        face_lines = np.concatenate([face_lines, [edge_line]])
    noded = shapely.union_all(face_lines)
    if extent is not None and not extent.is_empty:
        noded = shapely.intersection(noded, extent.buffer(1e-6))
    faces = shapely.get_parts(shapely.polygonize(shapely.get_parts(noded)))
    if len(faces) == 0:
        return gpd.GeoDataFrame(cols, geometry=[], crs=crs)
    area = shapely.union_all(faces)
    remnant = shapely.difference(area, carriageway(roads))
    parts = shapely.get_parts(remnant)
    parts = parts[shapely.get_type_id(parts) == 3]  # polygons only
    areas = shapely.area(parts)
    keep = areas >= min_area_m2
    parts, areas = parts[keep], areas[keep]
    order = np.lexsort((shapely.get_coordinates(shapely.centroid(parts))[:, 0], -areas)) if len(parts) else np.zeros(0, int)
    parts, areas = parts[order], areas[order]
    touches = np.zeros(len(parts), dtype=bool)
    if is_main.any() and len(parts):
        main_lines = lines[is_main]
        reach = roads["width_m"].to_numpy(dtype=float)[is_main] / 2.0 + TOUCH_MARGIN_M
        tree = shapely.STRtree(parts)
        for line, r in zip(main_lines, reach, strict=True):
            hit = tree.query(line, predicate="dwithin", distance=r)
            touches[hit] = True
    at_edge = np.zeros(len(parts), dtype=bool)
    if edge_line is not None and len(parts):
        at_edge = shapely.dwithin(parts, edge_line, 0.5)
    log.info("blocks: %d faces -> %d blocks (>= %.0f m2)", len(faces), len(parts), min_area_m2)
    return gpd.GeoDataFrame(
        {
            "block_id": np.arange(len(parts), dtype="int64"),
            "area_m2": areas,
            "touches_main_road": touches,
            "at_data_edge": at_edge,
        },
        geometry=list(parts),
        crs=crs,
    )
