"""The road model: street segments, intersections, city blocks and OSM crossings in a metric CRS.

Built from an OSM file (:func:`road_model_from_file`) or an osmnx graph
(:func:`road_model_from_graph`). All layers share the graph's local UTM CRS (osmnx's choice).
See ``docs/road_model.md`` for the width table and the conventions.

Bearings are *geographic*: degrees clockwise from true north, computed on the WGS84 ellipsoid
(:class:`pyproj.Geod`) from lon/lat end points, never from the UTM grid (grid north differs from
true north by the meridian convergence, up to ~2 degrees at a UTM zone edge in Paris).
"""

from __future__ import annotations

import ast
import json
import logging
import math
import os
import re
import time
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any, cast

import geopandas as gpd
import networkx as nx
import numpy as np
import pyproj
import shapely

from zebra_gis import osm
from zebra_gis.errors import CRSError, EmptyAreaError, check_number
from zebra_gis.progress import ProgressCallback, report

log = logging.getLogger(__name__)

__all__ = [
    "LANE_WIDTH_M",
    "DEFAULT_WIDTHS_M",
    "FALLBACK_WIDTH_M",
    "MAIN_ROAD_CLASSES",
    "ZEBRA_MARKINGS",
    "RoadModel",
    "parse_width_m",
    "parse_lanes",
    "parse_width_lanes",
    "estimate_width",
    "normalise_crossing",
    "geodesic_bearings",
    "roads_from_graph",
    "ways_at",
    "intersections_from_graph",
    "crossings_from_osm",
    "crossings_from_file",
    "road_model_from_graph",
    "road_model_from_file",
    "extent_polygon",
    "export_road_model",
    "output_crs",
]

#: Width of one traffic lane (m) used when a way has ``lanes`` but no ``width``.
LANE_WIDTH_M = 3.0
#: Carriageway width (m) per ``highway`` class when neither ``width`` nor ``lanes`` is mapped.
DEFAULT_WIDTHS_M: dict[str, float] = {
    "motorway": 14.0,
    "trunk": 12.0,
    "primary": 11.0,
    "secondary": 9.0,
    "tertiary": 8.0,
    "unclassified": 6.5,
    "residential": 6.0,
    "living_street": 5.0,
    "service": 4.0,
    "road": 6.0,
    "busway": 6.0,
    "motorway_link": 6.0,
    "trunk_link": 6.0,
    "primary_link": 6.0,
    "secondary_link": 6.0,
    "tertiary_link": 6.0,
}
#: Width (m) for classes missing from :data:`DEFAULT_WIDTHS_M`.
FALLBACK_WIDTH_M = 6.0
#: Default classes that count as "main roads" for ``touches_main_road``.
MAIN_ROAD_CLASSES: tuple[str, ...] = ("motorway", "trunk", "primary", "secondary")
#: ``crossing:markings`` values that mean zebra-like stripes (bars across the walking direction).
ZEBRA_MARKINGS: frozenset[str] = frozenset(
    {"zebra", "zebra:double", "zebra:paired", "zebra:bicolour", "zebra:bicolor", "ladder", "ladder:skewed", "ladder:paired"}
)
#: ``crossing_ref`` values of zebra-striped crossing types (UK tiger = zebra with a cycle lane).
_ZEBRA_REFS = frozenset({"zebra", "tiger"})
_SIGNAL_REFS = frozenset({"pelican", "toucan", "puffin", "pegasus"})
_CROSSING_VALUES = frozenset({"uncontrolled", "traffic_signals", "marked", "unmarked", "no"})

_GEOD = pyproj.Geod(ellps="WGS84")
_NUM = re.compile(r"^\s*([0-9]+(?:[.,][0-9]+)?)\s*(m|meters?|metres?|ft|feet|'|\")?\s*$", re.IGNORECASE)
_FEET_INCH = re.compile(r"^\s*([0-9]+)\s*'\s*([0-9]+(?:\.[0-9]+)?)\s*\"\s*$")


# --- the model ---------------------------------------------------------------------------------


@dataclass(frozen=True, eq=False)
class RoadModel:
    """Street network of an area with its derived layers, all in one metric CRS.

    Attributes
    ----------
    graph
        Projected osmnx MultiDiGraph (directed; two-way streets have two edges).
    roads
        One row per undirected street segment (see :func:`roads_from_graph`).
    intersections
        Consolidated intersections with >= 3 streets (see :func:`intersections_from_graph`).
    blocks
        City blocks: faces of the street network minus the carriageway (see
        :func:`zebra_gis.blocks.blocks_from_roads`).
    osm_crossings
        Crossings mapped in OSM (see :func:`crossings_from_osm`); empty when none were given.
    crs
        The metric CRS of every layer and the graph (local UTM).
    stats
        Counts, repair statistics, timings and parameters.
    """

    graph: nx.MultiDiGraph
    roads: gpd.GeoDataFrame
    intersections: gpd.GeoDataFrame
    blocks: gpd.GeoDataFrame
    osm_crossings: gpd.GeoDataFrame
    crs: pyproj.CRS
    stats: dict[str, Any] = field(default_factory=dict)

    def data_extent_polygon(self) -> shapely.Polygon | None:
        """The area the street data covers (``stats["data_extent"]``, set by
        :func:`road_model_from_file`) as a polygon in :attr:`crs`; None when the stats hold none.

        It is the polygon the blocks are closed by at the edge of the data; give it to
        :func:`zebra_gis.verify.verify_location` (``extent=``) so that a crossing on a street at
        that edge, whose far kerb lies beyond the data, can pass (``loc_rule = "data_edge"``).

        Returns
        -------
        shapely.Polygon or None
            The extent in the model's CRS.
        """
        de = self.stats.get("data_extent")
        if de is None or len(de) != 4:
            return None
        return extent_polygon(de, self.crs)

    def layers(self) -> dict[str, gpd.GeoDataFrame]:
        """The four layers by name (``roads``, ``intersections``, ``blocks``, ``osm_crossings``)."""
        return {
            "roads": self.roads,
            "intersections": self.intersections,
            "blocks": self.blocks,
            "osm_crossings": self.osm_crossings,
        }


# --- tag parsing -------------------------------------------------------------------------------


def _first(value: Any) -> Any:
    if isinstance(value, list | tuple):
        return value[0] if value else None
    return value


def _is_missing(value: Any) -> bool:
    if value is None:
        return True
    if isinstance(value, float) and math.isnan(value):
        return True
    return False


def _first_parsed(values: Sequence[Any], parse: Callable[[Any], float | None]) -> float | None:
    """The first of ``values`` (the tag values of merged ways) that ``parse`` reads, or None."""
    for v in values:
        w = parse(v)
        if w is not None:
            return w
    return None


def parse_width_m(value: Any) -> float | None:
    """Parse an OSM ``width`` value in metres: ``"7"``, ``"7.5"``, ``"7,5"``, ``"7 m"``, ``"20 ft"``, ``6'6\"``.

    Lists (osmnx merges ways) and ``"a;b"`` give the first parseable value. Implausible widths
    (< 1 m or > 60 m) and unparseable text give None.

    Parameters
    ----------
    value : str, number, list or None
        The tag value as osmnx gives it (a number is taken as metres; None / NaN is missing).

    Returns
    -------
    float or None
        Width in metres (feet and inches converted), or None when missing, unparseable or implausible.
    """
    if _is_missing(value):
        return None
    if isinstance(value, list | tuple):
        return _first_parsed(value, parse_width_m)
    if isinstance(value, int | float):
        w = float(value)
    else:
        text = str(value).strip()
        if ";" in text:
            return parse_width_m(text.split(";"))
        m = _FEET_INCH.match(text)
        if m:
            w = (float(m.group(1)) * 12 + float(m.group(2))) * 0.0254
        else:
            m = _NUM.match(text)
            if not m:
                return None
            w = float(m.group(1).replace(",", "."))
            unit = (m.group(2) or "m").lower()
            if unit in ("ft", "feet", "'"):
                w *= 0.3048
            elif unit == '"':
                w *= 0.0254
    if not (1.0 <= w <= 60.0) or math.isnan(w):
        return None
    return w


_LANES_NUMBER = re.compile(r"[0-9]+(?:[.,][0-9]+)?", re.ASCII)


def parse_lanes(value: Any) -> float | None:
    """Parse an OSM ``lanes`` value (``"2"``, ``"2;3"``, list) into a float; None if absent/invalid.

    Parameters
    ----------
    value : str, number, list or None
        The tag value as osmnx gives it; of several values (``"2;3"``, a list of merged ways) the
        largest counts. A decimal comma is accepted.

    Returns
    -------
    float or None
        The number of lanes (not rounded), or None when missing, unparseable or outside [0.5, 20].
    """
    if _is_missing(value):
        return None
    if isinstance(value, list | tuple):
        vals = [v for v in (parse_lanes(x) for x in value) if v is not None]
        return max(vals) if vals else None
    if isinstance(value, int | float):
        n = float(value)
    else:
        # plain decimals only, as OSM writes them (Python's float() also took "nan", "1e1", "1_0"
        # and other scripts' digits, and a NaN first made max() ignore the rest)
        nums = [float(p.replace(",", ".")) for p in (q.strip() for q in str(value).split(";"))
                if _LANES_NUMBER.fullmatch(p)]
        if not nums:
            return None
        n = max(nums)
    if not (0.5 <= n <= 20) or math.isnan(n):
        return None
    return n


def parse_width_lanes(value: Any) -> float | None:
    """Total width (m) of an OSM ``width:lanes`` value, the lanes' widths separated by ``|``
    (``"3.5|3.5|2.5"``: 9.5).

    Parameters
    ----------
    value : str, list or None
        The tag value as osmnx gives it; of a list (merged ways) the first that parses.

    Returns
    -------
    float or None
        The sum of the lanes' widths (each parsed by :func:`parse_width_m`), or None when the value
        is missing, a lane's width does not parse (``"3.5||3"``, ``"none"``), or the total is
        implausible (> 60 m).
    """
    if _is_missing(value):
        return None
    if isinstance(value, list | tuple):
        return _first_parsed(value, parse_width_lanes)
    lanes = [parse_width_m(v) for v in str(value).split("|")]
    if not lanes or any(w is None for w in lanes):
        return None
    total = float(sum(w for w in lanes if w is not None))  # (there is no None: checked above)
    return total if total <= 60.0 else None


def estimate_width(highway: str | None, width: Any = None, lanes: Any = None, *,
                   width_lanes: Any = None) -> tuple[float, str]:
    """Carriageway width (m) and its source: ``"osm_width"``, ``"osm_width_lanes"``, ``"lanes"`` or
    ``"default"``.

    ``width`` (parsed by :func:`parse_width_m`) wins; else the sum of ``width_lanes``
    (:func:`parse_width_lanes`); else ``lanes`` x :data:`LANE_WIDTH_M`; else
    :data:`DEFAULT_WIDTHS_M` for the class (:data:`FALLBACK_WIDTH_M` for unknown classes).

    Parameters
    ----------
    highway : str or None
        The way's ``highway`` class (``"residential"``...); None or an unknown class takes
        :data:`FALLBACK_WIDTH_M`.
    width : str, number, list or None, optional
        The ``width`` tag value (:func:`parse_width_m`).
    lanes : str, number, list or None, optional
        The ``lanes`` tag value (:func:`parse_lanes`).
    width_lanes : str, list or None, optional, keyword-only
        The ``width:lanes`` tag value (:func:`parse_width_lanes`).

    Returns
    -------
    width_m : float
        Carriageway width in metres.
    source : str
        ``"osm_width"``, ``"osm_width_lanes"``, ``"lanes"`` or ``"default"``.
    """
    w = parse_width_m(width)
    if w is not None:
        return w, "osm_width"
    w = parse_width_lanes(width_lanes)
    if w is not None:
        return w, "osm_width_lanes"
    n = parse_lanes(lanes)
    if n is not None:
        return n * LANE_WIDTH_M, "lanes"
    return DEFAULT_WIDTHS_M.get(str(highway), FALLBACK_WIDTH_M), "default"


def normalise_crossing(tags: Mapping[str, str]) -> dict[str, Any]:
    """Normalise OSM crossing tags (current and legacy schemes).

    Returns a dict with ``crossing`` ("uncontrolled"|"traffic_signals"|"marked"|"unmarked"|"no"|
    "unknown"), ``crossing_markings`` (str or None), ``crossing_ref`` (raw or None) and ``zebra``
    (bool).

    Rules: legacy ``crossing=zebra`` -> "uncontrolled" with markings "zebra"; ``crossing=island``
    -> "uncontrolled"; ``crossing=informal`` -> "unmarked"; ``crossing=pelican|toucan|puffin|
    pegasus`` or ``crossing_ref`` of those, or ``crossing:signals=yes`` on a marked, uncontrolled
    or untyped crossing -> "traffic_signals"; missing/other values ->
    "unknown" (or what ``crossing_ref`` implies). ``crossing_markings`` is the
    ``crossing:markings`` tag, else "zebra" for legacy zebra tagging, else "yes" for
    ``crossing=marked|uncontrolled`` (marked by definition; not for ``crossing=island``, which says
    nothing of paint), else "no" for ``crossing=unmarked``, else None; ``crossing=unmarked|no|
    informal`` or ``crossing:markings=no`` overrules a ``crossing_ref=zebra`` beside it. ``zebra`` is True when the markings are zebra-like (:data:`ZEBRA_MARKINGS`), or
    ``crossing=zebra``, or ``crossing_ref=zebra|tiger``; markings "yes" (stripes not described),
    "lines", "dashes", "dots", "surface" are *not* zebra.

    Parameters
    ----------
    tags : Mapping of str to str
        The OSM tags of a crossing node or way (``crossing``, ``crossing_ref``, ``crossing:markings``,
        ``crossing:signals`` are read; values are compared case-insensitively).

    Returns
    -------
    dict
        ``crossing``, ``crossing_markings``, ``crossing_ref`` and ``zebra``, as above.
    """
    raw = (tags.get("crossing") or "").strip().lower()
    ref = tags.get("crossing_ref")
    ref_l = (ref or "").strip().lower()
    markings = tags.get("crossing:markings")
    markings = markings.strip().lower() if markings else None
    # crossing_ref=zebra beside crossing=unmarked (or markings=no) contradicts it: the explicit tag wins
    legacy_zebra = raw == "zebra" or (ref_l in _ZEBRA_REFS and raw not in ("unmarked", "no", "informal")
                                      and markings != "no")
    if raw == "zebra":
        kind = "uncontrolled"
    elif raw in _CROSSING_VALUES:
        kind = raw
    elif raw in _SIGNAL_REFS or raw in ("traffic_lights", "signals"):
        kind = "traffic_signals"
    elif raw == "island":
        kind = "uncontrolled"
    elif raw == "informal":
        kind = "unmarked"
    elif ref_l in _SIGNAL_REFS:
        kind = "traffic_signals"
    elif ref_l in _ZEBRA_REFS:
        kind = "uncontrolled"
    else:
        kind = "unknown"
    if markings is None:
        if legacy_zebra:
            markings = "zebra"
        elif raw in ("marked", "uncontrolled"):  # not island (says nothing of paint) nor a signal ref
            markings = "yes"
        elif kind == "unmarked":
            markings = "no"
    zebra = legacy_zebra or (markings is not None and markings in ZEBRA_MARKINGS)
    signals = (tags.get("crossing:signals") or "").strip().lower()
    if signals == "yes" and kind in ("marked", "uncontrolled", "unknown"):
        kind = "traffic_signals"  # the newer scheme: crossing=marked + crossing:signals=yes
    return {"crossing": kind, "crossing_markings": markings, "crossing_ref": ref, "zebra": bool(zebra)}


# --- geometry helpers --------------------------------------------------------------------------


def geodesic_bearings(lon1: Any, lat1: Any, lon2: Any, lat2: Any, *, undirected: bool = True) -> np.ndarray:
    """Forward azimuths (degrees clockwise from true north) from point 1 to point 2 on WGS84.

    ``undirected=True`` folds into [0, 180); else [0, 360). Zero-length pairs give NaN.

    Parameters
    ----------
    lon1, lat1 : array_like
        Start points, degrees (EPSG:4326).
    lon2, lat2 : array_like
        End points, degrees (EPSG:4326), of the same shape.
    undirected : bool, keyword-only
        Fold the azimuths into [0, 180).

    Returns
    -------
    numpy.ndarray
        Azimuths in degrees (float64), NaN for coincident points; empty for empty input.
    """
    lon1, lat1, lon2, lat2 = (np.asarray(a, dtype="float64") for a in (lon1, lat1, lon2, lat2))
    if lon1.size == 0:
        return np.zeros(0)
    az, _, dist = _GEOD.inv(lon1, lat1, lon2, lat2)
    az = np.atleast_1d(np.asarray(az, dtype="float64"))  # scalars too (item assignment below)
    mod = 180.0 if undirected else 360.0
    out = np.mod(az, mod)
    out[np.isclose(out, mod)] = 0.0
    out[np.atleast_1d(np.asarray(dist)) == 0] = np.nan
    return out


def _to_lonlat(crs: pyproj.CRS) -> pyproj.Transformer:
    return pyproj.Transformer.from_crs(crs, "EPSG:4326", always_xy=True)


def _end_points(geoms: Sequence[Any] | np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    geoms = np.asarray(geoms, dtype=object)
    if len(geoms) == 0:
        return np.zeros((0, 2)), np.zeros((0, 2))
    start = shapely.get_coordinates(shapely.get_point(geoms, 0))
    end = shapely.get_coordinates(shapely.get_point(geoms, -1))
    return start, end


def _line_bearings(geoms: Sequence[Any] | np.ndarray, crs: pyproj.CRS) -> np.ndarray:
    start, end = _end_points(geoms)
    if len(start) == 0:
        return np.zeros(0)
    if crs.is_geographic:
        lon1, lat1, lon2, lat2 = start[:, 0], start[:, 1], end[:, 0], end[:, 1]
    else:
        tr = _to_lonlat(crs)
        lon1, lat1 = tr.transform(start[:, 0], start[:, 1])
        lon2, lat2 = tr.transform(end[:, 0], end[:, 1])
    return geodesic_bearings(lon1, lat1, lon2, lat2)


def _geodesic_lengths(geoms: Sequence[Any] | np.ndarray, crs: pyproj.CRS) -> np.ndarray:
    """Lengths (m) of lines on the WGS84 ellipsoid (osmnx's ``length`` uses a sphere: ~0.2 % off)."""
    geoms = np.asarray(geoms, dtype=object)
    if len(geoms) == 0:
        return np.zeros(0)
    xy, idx = shapely.get_coordinates(geoms, return_index=True)
    if not crs.is_geographic:
        lon, lat = _to_lonlat(crs).transform(xy[:, 0], xy[:, 1])
    else:
        lon, lat = xy[:, 0], xy[:, 1]
    lon, lat = np.asarray(lon), np.asarray(lat)
    same = idx[1:] == idx[:-1]
    _, _, d = _GEOD.inv(lon[:-1][same], lat[:-1][same], lon[1:][same], lat[1:][same])
    return np.bincount(idx[1:][same], weights=np.asarray(d), minlength=len(geoms))


def _graph_crs(G: nx.MultiDiGraph) -> pyproj.CRS:
    crs = G.graph.get("crs")
    if crs is None:
        raise CRSError("the graph has no 'crs' attribute; build it with osmnx (e.g. osm.graph_from_file)")
    return pyproj.CRS.from_user_input(crs)


def _projected(G: nx.MultiDiGraph) -> nx.MultiDiGraph:
    """``G`` in a CRS of ground metres: a graph in degrees (or in feet, or Web Mercator away from
    the equator) is projected to its UTM zone, as osmnx chooses it, except for streets either side
    of the antimeridian: the zone there (:func:`zebra_gis.geo.utm_crs_for_lonlat`), not lon 0's."""
    import osmnx as ox

    from zebra_gis.geo import crosses_antimeridian, metric_problem, utm_crs_for_lonlat

    crs = _graph_crs(G)
    xs = [d["x"] for _, d in G.nodes(data=True)]
    ys = [d["y"] for _, d in G.nodes(data=True)]
    at = shapely.box(min(xs), min(ys), max(xs), max(ys)) if xs else None
    if crs.is_geographic and xs and crosses_antimeridian(xs):
        # osmnx takes the zone of the bounds' middle, lon 0 for streets either side of 180°
        G = ox.project_graph(G, to_crs=utm_crs_for_lonlat(xs, ys))
    elif crs.is_geographic:
        G = ox.project_graph(G)
    elif metric_problem(crs, at) is not None:
        G = ox.project_graph(ox.project_graph(G, to_latlong=True))
    else:
        return G
    log.info("projected the street graph to %s", pyproj.CRS.from_user_input(G.graph["crs"]).name)
    return G


def _to_bool(value: Any) -> bool:
    value = _first(value)
    if isinstance(value, bool | np.bool_):
        return bool(value)
    if _is_missing(value):
        return False
    return str(value).lower() in ("yes", "true", "1", "-1")


def _str_or_none(value: Any) -> str | None:
    if isinstance(value, list | tuple):
        vals = [str(v) for v in value if not _is_missing(v)]
        return vals[0] if vals else None
    return None if _is_missing(value) else str(value)


# --- roads -------------------------------------------------------------------------------------


def roads_from_graph(G: nx.MultiDiGraph, *, tram_lines: gpd.GeoSeries | gpd.GeoDataFrame | None = None) -> gpd.GeoDataFrame:
    """One row per undirected street segment of an osmnx graph, in the graph's (metric) CRS.

    A geographic graph is projected to UTM first. The two directions of a two-way street become
    one row (:func:`osmnx.convert.to_undirected`).

    Parameters
    ----------
    G
        osmnx MultiDiGraph.
    tram_lines
        Optional tram tracks (``railway=tram`` ways, any CRS): a road is ``tram`` when at least half
        of its length lies within ``width_m / 2 + 1`` m of a track. The tags ``railway=tram`` and
        ``embedded_rails=*tram*`` on the street way also set it.

    Returns
    -------
    geopandas.GeoDataFrame
        Columns ``edge_id``, ``u``, ``v``, ``osmid`` (first OSM way id), ``osm_way_ids`` (list),
        ``highway``, ``name``, ``lanes`` (float/NaN), ``oneway`` (bool), ``bearing_deg``
        ([0, 180) geographic, end to end), ``length_m``, ``width_m``, ``width_source``, ``tram``,
        ``osm_way_pieces`` (list of ``[way_id, first_vertex, last_vertex, name]``: which part of
        the geometry, by vertex index, is which OSM way; empty for a segment of several ways whose
        graph was not simplified by :func:`zebra_gis.osm.simplify_streets`, which records them),
        ``at_data_edge`` (bool: an end of the segment, or a point of it, is a node where the edge
        of the data, the bbox or a clipped file, cut a street off, this one or one meeting it
        there, so the segment or its junction is partial, or the full data's segment ends at a
        junction there; ``G.graph["zebra_gis_cut_nodes"]``, set by
        :meth:`zebra_gis.osm.OsmData.graph`), geometry (LineString).
    """
    import osmnx as ox

    G = _projected(G)
    crs = _graph_crs(G)
    cols = [
        "edge_id", "u", "v", "osmid", "osm_way_ids", "highway", "name", "lanes", "oneway",
        "bearing_deg", "length_m", "width_m", "width_source", "tram", "osm_way_pieces", "at_data_edge",
    ]
    if G.number_of_edges() == 0:
        return gpd.GeoDataFrame({c: [] for c in cols}, geometry=[], crs=crs)
    Gu = ox.convert.to_undirected(G)
    edges = ox.graph_to_gdfs(Gu, nodes=False, fill_edge_geometry=True)
    edges = edges.reset_index()
    n = len(edges)

    def col(name: str) -> list[Any]:
        # a segment merged from several ways holds lists, which osmnx builds from sets: their order
        # follows Python's string hashing and changed from run to run (a width of 6.5 or 6.0 m)
        vals = list(edges[name]) if name in edges.columns else [None] * n
        return [sorted(v, key=str) if isinstance(v, list) and name not in ("osmid", osm.WAY_PIECES_ATTR) else v for v in vals]

    # of a merged segment's classes the widest (unclassified + residential: unclassified)
    highway = [max(h, key=lambda c: (DEFAULT_WIDTHS_M.get(str(c), 0.0), str(c))) if isinstance(h, list) and h
               else _str_or_none(h) or "road" for h in col("highway")]
    widths, sources = [], []
    for hw, w, wc, ln, wl in zip(highway, col("width"), col("width:carriageway"), col("lanes"), col("width:lanes"),
                                 strict=True):
        wv, src = estimate_width(hw, wc if parse_width_m(wc) is not None else w, ln, width_lanes=wl)
        widths.append(wv)
        sources.append(src)
    split_from = {int(k): int(v) for k, v in _graph_mapping(G, "zebra_gis_split_from").items()}
    osm_ids = []
    for o in col("osmid"):
        ids = [int(x) for x in (o if isinstance(o, list | tuple) else [o]) if not _is_missing(x)]
        ids = list(dict.fromkeys(int(split_from.get(x, x)) for x in ids))  # pieces of split ways -> original id
        osm_ids.append(ids)
    names = [_str_or_none(x) for x in col("name")]
    geoms = np.asarray(edges.geometry.values, dtype=object)
    pieces: list[list[list[Any]]] = []
    for ids, name, tracked, g in zip(osm_ids, names, col(osm.WAY_PIECES_ATTR), geoms, strict=True):
        if isinstance(tracked, list):  # [way_id, first_vertex, last_vertex, name] in geometry order
            merged: list[list[Any]] = []
            for w, a, b, nm in tracked:
                w = int(split_from.get(w, w))  # pieces of a split way: the original way, one piece
                if merged and merged[-1][0] == w:
                    merged[-1][2] = int(b)
                else:
                    merged.append([w, int(a), int(b), nm])
            pieces.append(merged)
        elif len(ids) == 1:
            pieces.append([[ids[0], 0, len(g.coords) - 1, name]])
        else:  # several ways, simplified elsewhere: which part is which is not known
            pieces.append([])
    lanes = [parse_lanes(x) for x in col("lanes")]
    u = edges["from"] if "from" in edges.columns else edges["u"]
    v = edges["to"] if "to" in edges.columns else edges["v"]
    tram_tag = [
        any(str(r) == "tram" for r in (rw if isinstance(rw, list) else [rw]) if not _is_missing(r))
        or any("tram" in str(e) for e in (er if isinstance(er, list) else [er]) if not _is_missing(e))
        for rw, er in zip(col("railway"), col("embedded_rails"), strict=True)
    ]
    length = _geodesic_lengths(geoms, crs)
    cut_lonlat = _cut_nodes(G)
    cut = np.fromiter(cut_lonlat, dtype="int64")
    on_cut = np.zeros(n, dtype=bool)
    if cut_lonlat:
        # a cut node inside the segment (simplification removed it: a street through a junction
        # whose cross street the edge of the data left out): in the full data the segment ends there
        lon_c, lat_c = np.asarray(list(cut_lonlat.values()), dtype="float64").T
        cx, cy = pyproj.Transformer.from_crs(4326, crs, always_xy=True).transform(lon_c, lat_c)
        hit = shapely.STRtree(shapely.points(np.column_stack([cx, cy]))).query(
            geoms, predicate="dwithin", distance=0.01)
        on_cut[np.unique(hit[0])] = True
    roads = gpd.GeoDataFrame(
        {
            "edge_id": np.arange(n, dtype="int64"),
            "u": np.asarray(u, dtype="int64"),
            "v": np.asarray(v, dtype="int64"),
            "osmid": np.array([ids[0] if ids else -1 for ids in osm_ids], dtype="int64"),
            "osm_way_ids": osm_ids,
            "highway": highway,
            "name": names,
            "lanes": np.array([np.nan if x is None else x for x in lanes], dtype="float64"),
            "oneway": [_to_bool(x) for x in col("oneway")],
            "bearing_deg": _line_bearings(geoms, crs),
            "length_m": np.asarray(length, dtype="float64"),
            "width_m": np.asarray(widths, dtype="float64"),
            "width_source": sources,
            "tram": tram_tag,
            "osm_way_pieces": pieces,
            "at_data_edge": np.isin(np.asarray(u, dtype="int64"), cut) | np.isin(np.asarray(v, dtype="int64"), cut)
            | on_cut,
        },
        geometry=list(geoms),
        crs=crs,
    )
    if tram_lines is not None and len(tram_lines):
        roads["tram"] = roads["tram"].to_numpy() | _near_tram(roads, tram_lines)
    return roads


def ways_at(roads: gpd.GeoDataFrame, edge_ids: Sequence[int] | np.ndarray,
            points: gpd.GeoSeries) -> tuple[np.ndarray, np.ndarray]:
    """The OSM way each point lies on, of the road segment given for it, and that way's name.

    A segment (a row of :func:`roads_from_graph`) may join several OSM ways, with different names:
    its ``name`` is one of theirs, its ``osmid`` the first. The way of a point is the one of the
    segment's ``osm_way_pieces`` with the nearest part of the segment's line.

    Parameters
    ----------
    roads : geopandas.GeoDataFrame
        The roads layer (``edge_id``, ``osm_way_pieces``, ``osm_way_ids``, ``name``; a GeoPackage's
        JSON text of the lists is read too).
    edge_ids : array-like of int
        The ``edge_id`` of each point's segment (``-1`` or NaN: none).
    points : geopandas.GeoSeries
        The points (reprojected to the roads' CRS when in another).

    Returns
    -------
    osm_way_id : numpy.ndarray of int64
        The way's id; ``-1`` without a segment, and on a segment of several ways that does not say
        which part is which (an empty ``osm_way_pieces``).
    name : numpy.ndarray of object
        The way's ``name``; ``""`` when it has none or the way is not known.
    """
    n = len(points)
    way_ids = np.full(n, -1, dtype=np.int64)
    names = np.full(n, "", dtype=object)
    if n == 0 or len(roads) == 0:
        return way_ids, names
    if points.crs is not None and roads.crs is not None and points.crs != roads.crs:
        points = points.to_crs(roads.crs)
    pos = {int(e): i for i, e in enumerate(roads["edge_id"] if "edge_id" in roads else range(len(roads)))}
    table = _WayTable(roads)
    edges = np.asarray(edge_ids, dtype=float)  # a missing id (NaN: a layer appended from another run) is none
    for k, (e, p) in enumerate(zip(edges, points.values, strict=True)):
        i = pos.get(int(e)) if np.isfinite(e) else None
        if i is None or p is None or p.is_empty:
            continue
        found = table.way_at(i, p)
        if found is not None:
            way_ids[k], names[k] = found
    return way_ids, names


class _WayTable:
    """The columns :func:`ways_at` reads of a roads layer, taken once (a row's values by
    ``Series.iloc`` cost about 20 us each; a link's or a crossing's look-up reads several), and
    the look-up of one row."""

    def __init__(self, roads: gpd.GeoDataFrame) -> None:
        def column(name: str) -> list[Any] | None:
            return roads[name].tolist() if name in roads else None

        self.pieces = column("osm_way_pieces")
        self.ids = column("osm_way_ids")
        self.names = column("name")
        self.geoms = roads.geometry.to_numpy()

    @staticmethod
    def _listed(values: list[Any] | None, i: int) -> list[Any]:
        v = values[i] if values is not None else None
        if isinstance(v, str):
            v = json.loads(v)
        return list(v) if isinstance(v, list | tuple | np.ndarray) else []

    def way_at(self, i: int, p: shapely.Geometry) -> tuple[int, str] | None:
        """``(way id, name)`` of the road at row ``i`` where point ``p`` lies on it; None where not
        known (a segment of several ways that does not say which part is which)."""
        pieces = self._listed(self.pieces, i)
        if not pieces:
            ids = self._listed(self.ids, i)
            if len(ids) != 1:
                return None
            way, name = ids[0], self.names[i] if self.names is not None else None
        elif len(pieces) == 1:
            way, name = pieces[0][0], pieces[0][3]
        else:
            xy = np.asarray(self.geoms[i].coords)[:, :2]
            steps = shapely.linestrings(np.stack([xy[:-1], xy[1:]], axis=1))
            s_ = int(np.argmin(shapely.distance(steps, p)))  # step s_ joins vertices s_ and s_ + 1
            way, name = next(((pc[0], pc[3]) for pc in pieces if pc[1] <= s_ < pc[2]), (-1, None))
        return int(way), "" if _is_missing(name) else str(name)


def _near_tram(roads: gpd.GeoDataFrame, tram_lines: gpd.GeoSeries | gpd.GeoDataFrame) -> np.ndarray:
    tracks = tram_lines.geometry if isinstance(tram_lines, gpd.GeoDataFrame) else tram_lines
    tracks = tracks.to_crs(roads.crs)
    tracks_u = shapely.union_all(np.asarray(tracks.values, dtype=object))
    if tracks_u.is_empty:
        return np.zeros(len(roads), dtype=bool)
    tree = shapely.STRtree(np.asarray(tracks.values, dtype=object))
    out = np.zeros(len(roads), dtype=bool)
    geoms = np.asarray(roads.geometry.values, dtype=object)
    radius = roads["width_m"].to_numpy() / 2 + 1.0
    cand_road, cand_track = tree.query(geoms, predicate="dwithin", distance=radius.max())
    for i in np.unique(cand_road):
        near = shapely.union_all(shapely.buffer(tree.geometries[cand_track[cand_road == i]], radius[i]))
        inside = shapely.length(shapely.intersection(geoms[i], near))
        out[i] = inside >= 0.5 * shapely.length(geoms[i])
    return out


# --- intersections -----------------------------------------------------------------------------


def intersections_from_graph(
    G: nx.MultiDiGraph,
    *,
    tolerance_m: float = 10.0,
    signals: gpd.GeoDataFrame | gpd.GeoSeries | None = None,
    signal_radius_m: float | None = None,
    arm_sample_m: float | None = None,
) -> gpd.GeoDataFrame:
    """Street intersections: nodes consolidated within ``tolerance_m`` with >= 3 streets.

    Uses :func:`osmnx.consolidate_intersections` (``rebuild_graph=True``, ``dead_ends=True`` so
    that dead-end arms still count) for the clusters of nodes; each cluster's arms are the
    undirected street segments that leave its nodes for a node outside it (a self-loop gives
    two arms). A street that ends at the edge of the data (a node of the graph's
    ``zebra_gis_cut_nodes``, set by :meth:`zebra_gis.osm.OsmData.graph`: the bbox or a clipped
    file cut it there) takes no part in the clusters: a stub cut a few metres from a junction
    is an arm of it, not a node merged into it.

    Parameters
    ----------
    G
        osmnx MultiDiGraph (projected to UTM first if geographic).
    tolerance_m
        Consolidation tolerance (metres): osmnx's buffer radius around each node; nodes whose
        buffers overlap merge.
    signals
        Optional traffic-signal points (OSM nodes with ``highway=traffic_signals`` or
        ``crossing=traffic_signals``, any CRS).
    signal_radius_m
        An intersection has ``traffic_signals`` when a merged graph node carries the tag or a
        point of ``signals`` lies within this radius. Default ``1.5 * tolerance_m`` (signals are
        often mapped at stop lines a few metres before the junction node).
    arm_sample_m
        Each arm's bearing points from the node the arm leaves (one of the nodes merged into the
        intersection) to the point this far along the arm (or its end if shorter). Default
        ``max(15, 1.5 * tolerance_m)``.

    Returns
    -------
    geopandas.GeoDataFrame
        Columns ``intersection_id``, ``street_count``, ``approach_bearings_deg`` (sorted list of
        [0, 360) bearings of the arms leaving the intersection), ``highway_classes`` (sorted list),
        ``traffic_signals`` (bool), ``osm_node_ids`` (list of int), ``at_data_edge`` (bool: the
        edge of the data cut a street of the network at one of its nodes or within
        ``2 * tolerance_m`` of one, or on an arm within ``arm_sample_m`` of the intersection, or
        on a segment between two of its nodes; its arms or their bearings may then differ from
        the full data's), Point geometry (the cluster's centroid).
    """
    import osmnx as ox

    G = _projected(G)
    crs = _graph_crs(G)
    cols = ["intersection_id", "street_count", "approach_bearings_deg", "highway_classes", "traffic_signals",
            "osm_node_ids", "at_data_edge"]
    if G.number_of_edges() == 0:
        return gpd.GeoDataFrame({c: [] for c in cols}, geometry=[], crs=crs)
    radius = 1.5 * tolerance_m if signal_radius_m is None else signal_radius_m
    sample = max(15.0, 1.5 * tolerance_m) if arm_sample_m is None else arm_sample_m
    Gu = ox.convert.to_undirected(G)
    cut_lonlat = _cut_nodes(G)
    cut = {n for n in cut_lonlat if n in Gu.nodes}
    # the dead ends the edge of the data made are no junction nodes: left out of the clusters
    # (a street cut 10 m from a junction merged into it: its arm was lost, the centroid moved)
    cut_ends = [n for n in cut if Gu.degree(n) == 1]
    Gk = G
    if cut_ends:
        Gk = G.copy()
        Gk.remove_nodes_from(cut_ends)
    if Gk.number_of_nodes() == 0:
        return gpd.GeoDataFrame({c: [] for c in cols}, geometry=[], crs=crs)
    Gc = ox.consolidate_intersections(
        Gk, tolerance=tolerance_m, rebuild_graph=True, dead_ends=True, reconnect_edges=False
    )
    cluster_of: dict[Any, Any] = {}
    members_of: dict[Any, list[int]] = {}
    for c, data in Gc.nodes(data=True):
        orig = data.get("osmid_original", c)
        if isinstance(orig, str):  # osmnx may stringify lists when saving
            orig = json.loads(orig) if orig.startswith("[") else int(orig)
        members = [int(o) for o in (orig if isinstance(orig, list | tuple) else [orig])]
        members_of[c] = members
        for o in members:
            cluster_of[o] = c
    ids: list[int] = []
    pts: list[Any] = []  # shapely Points
    counts: list[int] = []
    bearings: list[list[float]] = []
    classes: list[list[str]] = []
    sig_tag: list[bool] = []
    node_ids: list[list[int]] = []
    edge_flags: list[bool] = []
    tr = _to_lonlat(crs)
    cut_tree = None
    cut_pts = np.zeros(0, dtype=object)
    if cut_lonlat:
        lon_c, lat_c = np.asarray(list(cut_lonlat.values()), dtype="float64").T
        cx, cy = pyproj.Transformer.from_crs(4326, crs, always_xy=True).transform(lon_c, lat_c)
        cut_pts = shapely.points(np.column_stack([cx, cy]))
        cut_tree = shapely.STRtree(cut_pts)
    for c, data in Gc.nodes(data=True):
        members = members_of[c]
        starts: list[tuple[float, float]] = []  # the node each arm leaves
        arm_pts: list[tuple[float, float]] = []  # the point `sample` along it
        hw: set[str] = set()
        stub = False
        for m in members:
            mx, my = Gu.nodes[m]["x"], Gu.nodes[m]["y"]
            pm = shapely.Point(mx, my)
            for _, nbr, d in Gu.edges(m, data=True):
                geom = d.get("geometry")
                if geom is None:
                    geom = shapely.LineString([(mx, my), (Gu.nodes[nbr]["x"], Gu.nodes[nbr]["y"])])
                # the edge of the data on the segment: a street cut off at a node simplification
                # removed (where the full data has a junction), or at the segment's end
                on_cut = cut_tree.query(geom, predicate="dwithin", distance=0.01) if cut_tree is not None else []
                if nbr != m and cluster_of.get(nbr) == c:
                    stub = stub or len(on_cut) > 0  # inside the intersection: its junctions are lost
                    continue
                ends = [geom, shapely.reverse(geom)] if nbr == m else [_oriented_from(geom, pm)]
                for g in ends:
                    length = g.length
                    if length == 0:
                        continue
                    q = g.interpolate(min(sample, length))
                    starts.append((mx, my))
                    arm_pts.append((q.x, q.y))
                    stub = stub or any(g.project(cut_pts[i]) <= sample for i in on_cut)
                for h in d.get("highway") if isinstance(d.get("highway"), list) else [d.get("highway")]:
                    if not _is_missing(h):
                        hw.add(str(h))
        if len(arm_pts) < 3:
            continue
        a0, a1 = np.asarray(starts), np.asarray(arm_pts)
        lon0, lat0 = tr.transform(a0[:, 0], a0[:, 1])
        lon1, lat1 = tr.transform(a1[:, 0], a1[:, 1])
        b = geodesic_bearings(lon0, lat0, lon1, lat1, undirected=False)
        arms = sorted(float(x) for x in b if not math.isnan(x))
        tagged = False
        for o in members:
            nd = G.nodes[o] if o in G.nodes else {}
            vals: list[Any] = []
            for key in ("highway", "crossing"):
                v = nd.get(key)
                vals.extend(v if isinstance(v, list) else [v])
            if any(str(v) == "traffic_signals" for v in vals if not _is_missing(v)):
                tagged = True
        ids.append(len(ids))
        pts.append(shapely.Point(data["x"], data["y"]))
        counts.append(len(arms))
        bearings.append(arms)
        classes.append(sorted(hw))
        sig_tag.append(tagged)
        node_ids.append(sorted(members))
        near_cut = False  # a street cut off at (or within osmnx's merging distance of) one of its nodes
        if cut_tree is not None:
            mp = shapely.points([(Gu.nodes[m]["x"], Gu.nodes[m]["y"]) for m in members])
            near_cut = len(cut_tree.query(mp, predicate="dwithin", distance=2 * tolerance_m)[0]) > 0
        edge_flags.append(stub or near_cut)
    out = gpd.GeoDataFrame(
        {
            "intersection_id": np.asarray(ids, dtype="int64"),
            "street_count": np.asarray(counts, dtype="int64"),
            "approach_bearings_deg": bearings,
            "highway_classes": classes,
            "traffic_signals": np.asarray(sig_tag, dtype=bool),
            "osm_node_ids": node_ids,
            "at_data_edge": np.asarray(edge_flags, dtype=bool),
        },
        geometry=pts,
        crs=crs,
    )
    if signals is not None and len(signals) and len(out):
        sg = signals.geometry if isinstance(signals, gpd.GeoDataFrame) else signals
        sg = sg.to_crs(crs)
        tree = shapely.STRtree(np.asarray(sg.values, dtype=object))
        hit, _ = tree.query(np.asarray(out.geometry.values, dtype=object), predicate="dwithin", distance=radius)
        flags = out["traffic_signals"].to_numpy().copy()
        flags[np.unique(hit)] = True
        out["traffic_signals"] = flags
    return out


def _graph_mapping(G: nx.MultiDiGraph, key: str) -> Mapping[Any, Any]:
    """The dict ``G.graph[key]``, also where :func:`osmnx.save_graphml` wrote it as its ``str``
    and :func:`osmnx.load_graphml` read that string back; ``{}`` if absent or not a dict."""
    value = G.graph.get(key) or {}
    if isinstance(value, str):  # a graph saved to GraphML and read back: the dict's repr
        try:
            value = ast.literal_eval(value)
        except (ValueError, SyntaxError, MemoryError, RecursionError):
            return {}
    return value if isinstance(value, Mapping) else {}


def _cut_nodes(G: nx.MultiDiGraph) -> dict[int, tuple[float, float]]:
    """``G.graph["zebra_gis_cut_nodes"]``: ``{node: (lon, lat)}`` of the nodes where a street goes on
    beyond the data (:meth:`zebra_gis.osm.OsmData.graph`), also of a graph saved to GraphML by
    osmnx and read back; empty for a graph from elsewhere."""
    cut = _graph_mapping(G, "zebra_gis_cut_nodes")
    return {int(n): (float(xy[0]), float(xy[1])) for n, xy in cut.items()}


def _oriented_from(geom: Any, p: Any) -> Any:
    start = shapely.get_point(geom, 0)
    end = shapely.get_point(geom, -1)
    return geom if start.distance(p) <= end.distance(p) else shapely.reverse(geom)


# --- crossings ---------------------------------------------------------------------------------

_CROSSING_WAY_KEYS = ("footway", "cycleway", "path")


#: ``crossing`` values that do not make a node a crossing when it is not ``highway=crossing``
NOT_A_CROSSING = frozenset({"no", "informal"})


def is_crossing_node(tags: Mapping[str, str]) -> bool:
    """``highway=crossing``, or a node that carries ``crossing=*`` / ``crossing_ref=*`` otherwise:
    a signal node also tagged ``crossing=traffic_signals`` (a usual way to map the crossing at
    the signals), a footway's junction node tagged ``crossing=uncontrolled`` only. Railway
    crossings are not road crossings."""
    if tags.get("highway") == "crossing":
        return True
    if tags.get("railway") in ("crossing", "level_crossing"):
        return False
    return ((tags.get("crossing") is not None and tags.get("crossing") not in NOT_A_CROSSING)
            or tags.get("crossing_ref") is not None)


def _is_crossing_way(tags: Mapping[str, str]) -> bool:
    return any(tags.get(k) == "crossing" for k in _CROSSING_WAY_KEYS)


def _is_signal_node(tags: Mapping[str, str]) -> bool:
    return tags.get("highway") == "traffic_signals" or tags.get("crossing") == "traffic_signals"


def _is_tram_way(tags: Mapping[str, str]) -> bool:
    return tags.get("railway") == "tram"


def crossings_from_osm(data: osm.OsmData, *, crs: Any = None) -> gpd.GeoDataFrame:
    """OSM crossings of loaded data: crossing nodes and ``footway|cycleway|path=crossing`` ways.

    Crossing nodes are ``highway=crossing`` ones and the nodes tagged ``crossing=*`` (or
    ``crossing_ref=*``) without it, such as ``highway=traffic_signals`` + ``crossing=traffic_signals``.

    Parameters
    ----------
    data
        From :func:`zebra_gis.osm.read_osm`.
    crs
        Output CRS (default EPSG:4326).

    Returns
    -------
    geopandas.GeoDataFrame
        Columns ``kind``/``osm_type`` ("node"|"way"), ``osm_id``, ``crossing``,
        ``crossing_markings``, ``crossing_ref``, ``zebra`` (see :func:`normalise_crossing`),
        ``bearing_deg`` (ways: walking direction end to end in [0, 180); nodes: NaN), ``tags``
        (JSON text of all tags), geometry (Point for nodes, LineString for ways).
    """
    el = data.elements(node_filter=is_crossing_node, way_filter=_is_crossing_way)
    return _crossings_from_elements(el, crs=crs)


def _crossings_from_elements(el: gpd.GeoDataFrame, *, crs: Any = None) -> gpd.GeoDataFrame:
    norm = [normalise_crossing(t) for t in el["tags"]]
    bearing = np.full(len(el), np.nan)
    is_way = (el["osm_type"] == "way").to_numpy()
    if is_way.any():
        bearing[is_way] = _line_bearings(np.asarray(el.geometry.values, dtype=object)[is_way], pyproj.CRS("EPSG:4326"))
    out = gpd.GeoDataFrame(
        {
            "kind": list(el["osm_type"]),
            "osm_type": list(el["osm_type"]),
            "osm_id": el["osm_id"].to_numpy(dtype="int64"),
            "crossing": [n["crossing"] for n in norm],
            "crossing_markings": [n["crossing_markings"] for n in norm],
            "crossing_ref": [n["crossing_ref"] for n in norm],
            "zebra": np.array([n["zebra"] for n in norm], dtype=bool),
            "bearing_deg": bearing,
            "tags": [json.dumps(dict(t), sort_keys=True, ensure_ascii=False) for t in el["tags"]],
        },
        geometry=list(el.geometry.values),
        crs="EPSG:4326",
    )
    if crs is not None:
        out = out.to_crs(crs)
    return out


def crossings_from_file(
    path: str | os.PathLike[str], *, bbox: osm.BBox | None = None, crs: Any = None
) -> gpd.GeoDataFrame:
    """OSM crossings of a file (see :func:`crossings_from_osm`); EPSG:4326 unless ``crs`` is given.

    Parameters
    ----------
    path : str or os.PathLike
        OSM file (any format :func:`zebra_gis.osm.read_osm` reads; clipped extracts are repaired).
    bbox : BBox, optional, keyword-only
        ``(W, S, E, N)`` in degrees: read only the data of this box (complete ways).
    crs : CRS-like, optional, keyword-only
        Output CRS (any ``GeoDataFrame.to_crs`` input); None keeps EPSG:4326.

    Returns
    -------
    geopandas.GeoDataFrame
        The crossings, columns as :func:`crossings_from_osm`.

    Raises
    ------
    InputFileNotFoundError, UnsupportedFormatError, CorruptFileError, EmptyAreaError
        As :func:`zebra_gis.osm.read_osm`.
    """
    return crossings_from_osm(osm.read_osm(path, bbox=bbox), crs=crs)


# --- the whole model ---------------------------------------------------------------------------


def road_model_from_graph(
    G: nx.MultiDiGraph,
    *,
    crossings: gpd.GeoDataFrame | None = None,
    signals: gpd.GeoDataFrame | gpd.GeoSeries | None = None,
    tram_lines: gpd.GeoDataFrame | gpd.GeoSeries | None = None,
    tolerance_m: float = 10.0,
    main_road_classes: Iterable[str] = MAIN_ROAD_CLASSES,
    min_block_area_m2: float = 20.0,
    extent_lonlat: osm.BBox | None = None,
    progress: ProgressCallback | None = None,
) -> RoadModel:
    """Build a :class:`RoadModel` from an osmnx graph (projected to local UTM if geographic).

    Parameters
    ----------
    G
        osmnx MultiDiGraph of the streets.
    crossings
        OSM crossings (e.g. from :func:`crossings_from_file`, any CRS); reprojected to the model's
        CRS. None gives an empty layer.
    signals, tram_lines
        See :func:`intersections_from_graph` and :func:`roads_from_graph`.
    tolerance_m
        Intersection consolidation tolerance (m).
    main_road_classes
        ``highway`` classes counted as main roads for the blocks' ``touches_main_road``.
    min_block_area_m2
        Blocks smaller than this are dropped as slivers.
    extent_lonlat
        ``(W, S, E, N)`` in degrees of the area the data covers; closes the blocks at the edge of
        the data (see :func:`zebra_gis.blocks.blocks_from_roads`). None: blocks only where
        streets enclose them.
    progress
        Progress callback (may cancel).
    """
    from zebra_gis.blocks import blocks_from_roads, highway_classes

    tolerance_m = check_number("tolerance_m", tolerance_m, low=0, low_open=True)
    min_block_area_m2 = check_number("min_block_area_m2", min_block_area_m2, low=0)
    main_road_classes = highway_classes(main_road_classes)
    t0 = time.perf_counter()
    total = 4
    report(progress, 0, total, "projecting graph")
    G = _projected(G)
    crs = _graph_crs(G)
    report(progress, 1, total, "roads")
    roads = roads_from_graph(G, tram_lines=tram_lines)
    if roads.empty:
        raise EmptyAreaError("the street graph has no road segments; choose an area that contains streets")
    t_roads = time.perf_counter()
    report(progress, 2, total, "intersections")
    inter = intersections_from_graph(G, tolerance_m=tolerance_m, signals=signals)
    t_inter = time.perf_counter()
    report(progress, 3, total, "blocks")
    extent = extent_polygon(extent_lonlat, crs) if extent_lonlat is not None else None
    blocks = blocks_from_roads(
        roads, main_road_classes=tuple(main_road_classes), min_area_m2=min_block_area_m2, extent=extent
    )
    t_blocks = time.perf_counter()
    if crossings is None:
        cr = _crossings_from_elements(
            gpd.GeoDataFrame({"osm_type": [], "osm_id": np.zeros(0, "int64"), "tags": []}, geometry=[], crs="EPSG:4326"),
            crs=crs,
        )
    else:
        if crossings.crs is None:
            raise CRSError("the given crossings have no CRS; set it (GeoDataFrame.set_crs) first")
        cr = crossings.to_crs(crs)
    report(progress, 4, total, "done")
    stats: dict[str, Any] = {
        "crs": crs.to_string(),
        "tolerance_m": tolerance_m,
        "main_road_classes": list(main_road_classes),
        "min_block_area_m2": min_block_area_m2,
        "graph_nodes": G.number_of_nodes(),
        "graph_edges": G.number_of_edges(),
        "roads": len(roads),
        "road_length_km": float(roads["length_m"].sum() / 1000),
        "width_sources": {k: int(v) for k, v in roads["width_source"].value_counts().items()},
        "intersections": len(inter),
        "intersections_with_signals": int(inter["traffic_signals"].sum()) if len(inter) else 0,
        "blocks": len(blocks),
        "osm_crossings": len(cr),
        "osm_crossing_nodes": int((cr["osm_type"] == "node").sum()) if len(cr) else 0,
        "osm_crossing_ways": int((cr["osm_type"] == "way").sum()) if len(cr) else 0,
        "zebra_crossings": int(cr["zebra"].sum()) if len(cr) else 0,
        "seconds_roads": round(t_roads - t0, 3),
        "seconds_intersections": round(t_inter - t_roads, 3),
        "seconds_blocks": round(t_blocks - t_inter, 3),
    }
    return RoadModel(graph=G, roads=roads, intersections=inter, blocks=blocks, osm_crossings=cr, crs=crs, stats=stats)


def extent_polygon(extent_lonlat: Sequence[float], crs: Any) -> shapely.Polygon:
    """The ``(W, S, E, N)`` box in degrees as a polygon in ``crs`` (each side densified to 20
    segments, so that it follows the box's edges in a projected CRS).

    The polygon :func:`road_model_from_graph` closes the blocks with (``extent_lonlat``), and
    :meth:`RoadModel.data_extent_polygon` gives to :func:`zebra_gis.verify.verify_location`.

    Parameters
    ----------
    extent_lonlat : sequence of float
        ``(W, S, E, N)`` in degrees (WGS 84); ``W > E`` is a box across the antimeridian (as
        :func:`_data_extent` gives for streets either side of it).
    crs : CRS-like
        The CRS of the polygon (the model's metric CRS).

    Returns
    -------
    shapely.Polygon
        The box in ``crs``.
    """
    w, s_, e, n = (float(v) for v in extent_lonlat)
    if w > e:  # across the antimeridian: east one turn further, so that the box runs east from w to e
        e += 360.0
    tr = pyproj.Transformer.from_crs(4326, crs, always_xy=True)
    lon = np.concatenate([np.linspace(w, e, 21), np.full(21, e), np.linspace(e, w, 21), np.full(21, w)])
    lat = np.concatenate([np.full(21, s_), np.linspace(s_, n, 21), np.full(21, n), np.linspace(n, s_, 21)])
    return shapely.Polygon(np.column_stack(tr.transform(lon, lat)))


def _data_extent(data: osm.OsmData, bbox: osm.BBox | None) -> osm.BBox:
    """The area the loaded street data covers: the bounds of the nodes of its ``highway`` ways
    (all of them, footways too), within ``bbox`` if given.

    A bbox reaching beyond the file's data (the margin around a small extract) must not close
    the blocks at its own edge: the land between the outermost streets and that edge holds no
    data, and closing it there makes one large block of it around the extract. Nor must other
    ways far from the streets (a maritime border, a ferry route, a coastline): Monaco's national
    border reaches 20 km into the sea, which became a 209 km² block of sea.
    """
    from zebra_gis.geo import bbox_intersection, lon_range

    refs = {n for nodes, tags in data.ways.values() if "highway" in tags for n in nodes}
    if refs:
        xy = np.array([data.nodes[n] for n in refs if n in data.nodes])
    else:
        data.bounds()  # (no node: its EmptyAreaError)
        xy = np.array(list(data.nodes.values()))
    # across the antimeridian (streets at lon 179.99 and -179.99): W > E, the narrow box there,
    # not the band round the world that min and max give
    w, e = lon_range(xy[:, 0])
    bounds = (w, float(xy[:, 1].min()), e, float(xy[:, 1].max()))
    if bbox is None or w > e:  # (a bbox is W < E: it cannot hold such streets)
        return bounds
    return bbox_intersection(bounds, bbox) or cast(osm.BBox, tuple(bbox))


def road_model_from_file(
    path: str | os.PathLike[str],
    *,
    bbox: Sequence[float] | None = None,
    tolerance_m: float = 10.0,
    main_road_classes: Iterable[str] = MAIN_ROAD_CLASSES,
    network: str | osm.WayFilter = "drive",
    retain_all: bool = True,
    min_block_area_m2: float = 20.0,
    close_blocks_at_edge: bool = True,
    hidden: bool = False,
    progress: ProgressCallback | None = None,
) -> RoadModel:
    """Build a :class:`RoadModel` from an OSM file (read once, repaired if clipped).

    Parameters
    ----------
    path
        ``.osm``, ``.osm.bz2``, ``.osm.gz``, ``.osm.pbf`` file.
    bbox
        Optional ``(W, S, E, N)`` in degrees: complete ways touching it are used.
    tolerance_m
        Intersection consolidation tolerance (m).
    main_road_classes
        Classes counted as main roads for blocks.
    network
        ``"drive"`` (default; no service roads), ``"drive_service"``, ``"all"`` or a predicate on
        way tags.
    hidden
        Keep the ways out of sight from above (:func:`zebra_gis.osm.hidden_way`: tunnels, covered
        ways). False (default): they are left out of the network, so a tunnel neither splits the
        blocks above it nor gets chips or crossings, and a detection above one is checked against
        the streets on the surface. (:func:`road_model_from_graph` takes a graph as it is given.)
    retain_all
        Keep every connected component (default True: clipped extracts fall apart into several
        components and each still has real intersections and blocks).
    min_block_area_m2
        Sliver threshold for blocks.
    close_blocks_at_edge
        True (default): the edge of the data (the bounds of the file's nodes, within ``bbox``
        when given) closes the blocks there, so streets at the edge of an extract have blocks on
        both sides (flagged ``at_data_edge``).
    progress
        Progress callback (may cancel).

    Raises
    ------
    InputFileNotFoundError, UnsupportedFormatError, CorruptFileError, EmptyAreaError, OSMError
    """
    t0 = time.perf_counter()
    if bbox is not None:
        bbox = osm.as_bbox(bbox)
    # before the file is read (road_model_from_graph checks them again)
    tolerance_m = check_number("tolerance_m", tolerance_m, low=0, low_open=True)
    check_number("min_block_area_m2", min_block_area_m2, low=0)
    from zebra_gis.blocks import highway_classes

    highway_classes(main_road_classes)
    report(progress, 0, 3, "reading OSM")
    data = osm.read_osm(path, bbox=bbox)
    report(progress, 1, 3, "building street graph")
    if network == "all":
        network = osm._has_highway
    network_name = getattr(network, "__name__", str(network))
    if not hidden:
        network = osm.visible(osm.resolve_way_filter(network), name=network_name)
    G = data.graph(network=network, retain_all=retain_all)
    t_graph = time.perf_counter()
    report(progress, 2, 3, "crossings")
    extras = data.elements(node_filter=lambda t: is_crossing_node(t) or _is_signal_node(t), way_filter=lambda t: _is_crossing_way(t) or _is_tram_way(t))
    crossing_mask = [
        (ty == "node" and is_crossing_node(t)) or (ty == "way" and _is_crossing_way(t))
        for ty, t in zip(extras["osm_type"], extras["tags"], strict=True)
    ]
    signal_mask = [ty == "node" and _is_signal_node(t) for ty, t in zip(extras["osm_type"], extras["tags"], strict=True)]
    tram_mask = [ty == "way" and _is_tram_way(t) for ty, t in zip(extras["osm_type"], extras["tags"], strict=True)]
    crossings = _crossings_from_elements(extras[np.asarray(crossing_mask, dtype=bool)].reset_index(drop=True))
    signals = extras[np.asarray(signal_mask, dtype=bool)]
    trams = extras[np.asarray(tram_mask, dtype=bool)]
    report(progress, 3, 3, "crossings")
    extent = _data_extent(data, bbox)
    model = road_model_from_graph(
        G,
        crossings=crossings,
        signals=signals,
        tram_lines=trams,
        tolerance_m=tolerance_m,
        main_road_classes=main_road_classes,
        min_block_area_m2=min_block_area_m2,
        extent_lonlat=extent if close_blocks_at_edge else None,
        progress=progress,
    )
    osm_stats = {f"osm_{k}": v for k, v in data.stats.items()}
    model.stats.update(osm_stats)
    #: (W, S, E, N) the street data read covers (the file's streets within the bbox)
    model.stats["data_extent"] = [round(v, 7) for v in extent]
    model.stats["network"] = network_name
    model.stats["hidden_ways"] = "kept" if hidden else "left out"
    model.stats["tram_roads"] = int(model.roads["tram"].sum())
    model.stats["seconds_read_and_graph"] = round(t_graph - t0, 3)
    model.stats["seconds_total"] = round(time.perf_counter() - t0, 3)
    return model


def output_crs(crs: Any) -> pyproj.CRS | None:
    """The output CRS that ``crs`` names (:func:`zebra_gis.geo.map_crs`); None for the model's own
    (``None``, "model", "utm", "metric").

    Parameters
    ----------
    crs : CRS-like, str or None
        None or ``"model"`` / ``"utm"`` / ``"metric"`` (any case) for the model's CRS; else anything
        :func:`zebra_gis.geo.map_crs` accepts (``"EPSG:4326"``, an EPSG code, WKT...).

    Returns
    -------
    pyproj.CRS or None
        The CRS, or None meaning the model's own.

    Raises
    ------
    CRSError
        ``crs`` names no CRS, or one that is neither geographic nor projected (geocentric, local).
    """
    from zebra_gis.geo import map_crs

    if crs is None or (isinstance(crs, str) and crs.lower() in ("model", "utm", "metric")):
        return None
    return map_crs(crs)


def osm_crossing_geometry_types(osm_crossings: gpd.GeoDataFrame) -> dict[str, str]:
    """The GeoPackage geometry type to declare for an ``osm_crossings`` layer.

    Parameters
    ----------
    osm_crossings : geopandas.GeoDataFrame
        OSM crossing nodes (points) and crossing ways (lines).

    Returns
    -------
    dict of str to str
        ``{"osm_crossings": "Unknown"}`` (generic ``GEOMETRY``) when points and lines mix, else
        ``{}``: one kind is declared as itself (an empty layer as ``Point``), so QGIS opens it as
        one layer instead of one per geometry type.
    """
    if len(osm_crossings) and osm_crossings.geom_type.dropna().nunique() > 1:
        return {"osm_crossings": "Unknown"}
    return {}


def export_road_model(
    model: RoadModel,
    path: str | os.PathLike[str],
    *,
    crs: Any = "EPSG:4326",
    overwrite: bool = False,
    run_info: Mapping[str, Any] | None = None,
) -> Any:
    """Write the model's layers (``roads``, ``intersections``, ``blocks``, ``osm_crossings``) to a GeoPackage.

    Parameters
    ----------
    model
        The road model.
    path
        Output ``.gpkg`` (written atomically by :func:`zebra_gis.export.gpkg.write_geopackage`).
    crs
        Output CRS: ``"EPSG:4326"`` (default; layers are reprojected from the model's metric
        CRS, which the run info records), ``None``/``"model"``/``"utm"`` to keep the model CRS, or
        any pyproj CRS input.
    overwrite
        Replace an existing file.
    run_info
        Extra run-info entries (merged over the model's stats).

    Returns
    -------
    pathlib.Path
    """
    from zebra_gis.export.gpkg import collect_run_info, layer_descriptions, write_geopackage
    from zebra_gis.geo import crs_area_warning

    out_crs = output_crs(crs) or model.crs
    if out_crs != model.crs and len(model.roads):
        warning = crs_area_warning(out_crs, model.roads.total_bounds, model.crs)
        if warning:
            log.warning("%s", warning)
    try:
        layers = {name: gdf.to_crs(out_crs) for name, gdf in model.layers().items()}
    except pyproj.exceptions.ProjError as exc:
        raise CRSError(f"the road model cannot be transformed to the output CRS {out_crs.name!r} "
                       f"({str(exc)[:100]}); use e.g. EPSG:4326, EPSG:2180 or 'utm'") from None
    types = osm_crossing_geometry_types(layers["osm_crossings"])
    info = collect_run_info(**{f"road_model.{k}": v for k, v in model.stats.items()})
    info["output_crs"] = model.stats["output_crs"] = out_crs.to_string()
    info["model_crs"] = model.crs.to_string()
    if run_info:
        info.update(run_info)
    if out_crs != model.crs:
        log.info("writing layers reprojected from %s to %s", model.crs.name, out_crs.name)
    return write_geopackage(path, layers, run_info=info, overwrite=overwrite, geometry_types=types,
                            descriptions=layer_descriptions(layers))
