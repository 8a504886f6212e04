"""Verification of detected crossings.

Two independent checks, as in the paper (§3.2):

* :func:`verify_location` — the paper's *location-wise* algorithm (Algorithm 1): a real crossing
  lies on a street, and within one road width of at least two distinct city blocks (the kerbs it
  connects). Blocks come from :func:`zebra_gis.blocks.blocks_from_roads`. We add an explicit
  on-street test (the footprint centre lies on the carriageway) and, when the crossing's walking
  bearing is known, pick the block on each side of the street (``block_a`` / ``block_b``), which
  is what the block-to-block links are drawn from.
* :func:`classifier_decision` — thresholding the classifier probability (``cls_score``).

:func:`decide` combines both into ``verified`` and ``status``.

Everything runs in the blocks' metric CRS with shapely 2 spatial indexes (STRtree via geopandas).
"""

from __future__ import annotations

import logging
import math
from typing import Any

import geopandas as gpd
import numpy as np
import pandas as pd
import pyproj
import shapely
from shapely.geometry import LineString, Point

from zebra_gis.errors import (
    LINES,
    POLYGONS,
    CRSError,
    EmptyAreaError,
    OptionError,
    check_geodataframe,
    check_number,
    column_values,
    has_column,
)
from zebra_gis.geo import (
    carriageway_widths_m,
    in_crs_of_blocks,
    require_metric,
    road_bearing_at,
    width_sources,
)
from zebra_gis.progress import ProgressCallback, report
from zebra_gis.roads import ways_at

log = logging.getLogger(__name__)

__all__ = [
    "verify_location",
    "classifier_decision",
    "decide",
    "check_rule",
    "RULES",
    "LOCATION_RULES",
    "check_location_rule",
    "STATUS_VALUES",
    "direction_vector",
]

#: Verification rules of :func:`decide`.
RULES = ("both", "classifier", "location", "either")


def check_rule(rule: str) -> None:
    """Raise :class:`~zebra_gis.errors.OptionError` unless ``rule`` is one of :data:`RULES`.

    Parameters
    ----------
    rule : str
        Verification rule of :func:`decide` to check.

    Raises
    ------
    OptionError
        ``rule`` is not one of :data:`RULES`.
    """
    if rule not in RULES:
        raise OptionError(f"unknown rule {rule!r}; use one of {', '.join(RULES)}")


#: Location rules of :func:`verify_location`: ``"sides"`` (this library's, the default) and
#: ``"paper"`` (the paper's Algorithm 1 alone: on the street and two distinct blocks near).
LOCATION_RULES = ("sides", "paper")


def check_location_rule(rule: str, *, option: str = "rule") -> None:
    """Raise :class:`~zebra_gis.errors.OptionError` unless ``rule`` is one of :data:`LOCATION_RULES`.

    Parameters
    ----------
    rule : str
        Location rule of :func:`verify_location` to check.
    option : str, keyword-only
        The option's name in the message (``location_rule`` for the pipeline).

    Raises
    ------
    OptionError
        ``rule`` is not one of :data:`LOCATION_RULES`.
    """
    if rule not in LOCATION_RULES:
        raise OptionError(f"{option} must be 'sides' or 'paper', not {rule!r}")


#: The values of the ``status`` column written by :func:`decide`.
STATUS_VALUES = ("verified", "rejected_location", "rejected_classifier", "rejected_both")


def direction_vector(x: float, y: float, bearing_deg: float, crs: pyproj.CRS) -> tuple[float, float]:
    """Unit vector in the grid of ``crs`` pointing along a true-north ``bearing_deg`` at (x, y).

    Accounts for grid convergence (UTM grid north is not true north away from the central
    meridian) by stepping 1 m along the geodesic and projecting back.

    Parameters
    ----------
    x, y : float
        The point, in coordinates of ``crs``.
    bearing_deg : float
        Direction in degrees clockwise from true north.
    crs : pyproj.CRS
        Projected CRS of ``(x, y)`` and of the returned vector (a metric one, e.g. UTM).

    Returns
    -------
    tuple of float
        ``(dx, dy)``: unit vector in ``crs`` grid coordinates.
    """
    from zebra_gis.geo import transformer

    to_ll = transformer(crs, 4326)
    to_xy = transformer(4326, crs)
    lon, lat = to_ll.transform(x, y)
    lon2, lat2, _ = pyproj.Geod(ellps="WGS84").fwd(lon, lat, bearing_deg, 1.0)
    x2, y2 = to_xy.transform(lon2, lat2)
    dx, dy = x2 - x, y2 - y
    n = math.hypot(dx, dy)
    return dx / n, dy / n


def verify_location(
    crossings: gpd.GeoDataFrame,
    *,
    blocks: gpd.GeoDataFrame,
    roads: gpd.GeoDataFrame,
    width_factor: float = 1.0,
    min_radius_m: float = 4.0,
    on_street_tolerance_m: float = 1.0,
    min_blocks: int = 2,
    bearing_column: str = "crossing_bearing_deg",
    rule: str = "sides",
    extent: shapely.Geometry | None = None,
    progress: ProgressCallback | None = None,
) -> gpd.GeoDataFrame:
    """Location-wise verification (the paper's Algorithm 1) of crossing detections.

    For each crossing the nearest road edge gives the road width ``w`` (column ``width_m``). The
    blocks within ``r = max(width_factor * w, min_radius_m)`` of the crossing's centre are
    counted; the detection is location-valid when at least ``min_blocks`` distinct blocks are
    that close **and** the centre lies on the carriageway (within ``w / 2 +
    on_street_tolerance_m`` of the road centre line) — ``loc_rule = "two_blocks"``.

    With ``rule="sides"`` (default) a detection with one block near is also accepted when that
    block lies on *both* sides of the street (``loc_rule = "both_sides"``): one block wraps
    around a dead-end street, a street continuing as a footpath (outside the vehicle network the
    blocks are made from) or a street leaving the data (see ``at_data_edge`` in
    :func:`zebra_gis.blocks.blocks_from_roads`). Failing that, a detection (with a block near or
    none) is accepted when the walk across the street (along ``bearing_column``, else square to
    the road) reaches a block on each side over carriageway only (``loc_rule =
    "across_carriageways"``): a dual carriageway whose median is too narrow to be a block, a
    parallel service lane, a zebra inside a large junction whose ways OSM draws apart (its kerbs
    may both lie beyond the search radius). With ``extent`` (the area the street data covers),
    a walk that reaches a block on one side and, on the other, leaves the data over carriageway
    only before any block is accepted too (``loc_rule = "data_edge"``, the side beyond the data
    ``-1``): a street along the edge of the data, whose far kerb lies outside it.
    ``rule="paper"`` keeps Algorithm 1 alone.

    Parameters
    ----------
    crossings : geopandas.GeoDataFrame
        Points or footprint polygons (the centroid is used). Any CRS: it is reprojected to the
        blocks' CRS with a warning when it differs.
    blocks : geopandas.GeoDataFrame
        City blocks (polygons between kerbs) with a ``block_id`` column, in a metric CRS.
    roads : geopandas.GeoDataFrame
        Road centre lines with ``width_m`` (and ``edge_id``, ``bearing_deg`` when present), in
        the blocks' CRS.
    width_factor : float, keyword-only
        Search radius as a multiple of the road width (the paper uses the road width: 1.0).
    min_radius_m : float, keyword-only
        Lower bound of the search radius, for very narrow or untagged streets.
    on_street_tolerance_m : float, keyword-only
        Slack added to half the road width in the on-street test (mapping offsets).
    min_blocks : int, keyword-only
        Distinct blocks required (2 in the paper).
    bearing_column : str, keyword-only
        Column with the walking bearing (degrees from true north). ``block_a`` / ``block_b``
        are the nearest blocks ahead and behind along it, where it is present and finite, else
        along the direction square to the road at the crossing. The default column may be
        absent (every crossing then walks square to its road); another name must be a column.
    rule : {"sides", "paper"}, keyword-only
        ``"paper"``: at least ``min_blocks`` distinct blocks (Algorithm 1). ``"sides"``: that, or
        a block on both sides of the street, or blocks reached on both sides across carriageway.
    extent : shapely.Geometry, optional, keyword-only
        Polygon, in the blocks' CRS, of the area the street data covers
        (:meth:`zebra_gis.roads.RoadModel.data_extent_polygon`, the one the blocks are closed by).
        With it the walk across the street may end at its boundary on one side (``loc_rule =
        "data_edge"``), the boundary taken :data:`DATA_EDGE_TOLERANCE_M` (1 m) out (a street on
        the bounds of the data has its centre line on that boundary, and its crossings lie on
        both sides of it); None (default): the check knows no edge of the data. Used with
        ``rule="sides"`` only.
    progress : callable, optional
        ``progress(done, total, message) -> bool`` after each crossing; ``False`` cancels
        (:class:`~zebra_gis.errors.Cancelled`).

    Returns
    -------
    geopandas.GeoDataFrame
        A copy of ``crossings`` (in its original CRS) with columns ``road_edge_id``,
        ``osm_way_id`` and ``road_name`` (the OSM way of the road segment the crossing lies on, and
        its name, by :func:`zebra_gis.roads.ways_at`: ``-1`` / ``""`` when not known, as for roads
        without ``osm_way_pieces`` / ``osm_way_ids``), ``road_width_m``, ``road_width_source`` (the road's ``width_source``: ``osm_width``,
        ``osm_width_lanes``, ``lanes``, ``default``; ``assumed`` for a road without ``width_m``;
        empty when the roads have no such column), ``road_bearing_deg``, ``dist_to_road_m``,
        ``search_radius_m``,
        ``n_blocks_near``, ``block_a``, ``block_b`` (``-1`` when none, and for the side beyond
        the data of a ``data_edge`` crossing), ``on_street``, ``loc_rule`` (``two_blocks``,
        ``both_sides``, ``across_carriageways``, ``data_edge``; empty when rejected) and
        ``loc_valid``.

    Raises
    ------
    OptionError
        An option out of range, an unknown ``rule``, ``extent`` not a shapely polygon, or a
        ``bearing_column`` other than the default that the crossings do not have.
    CRSError
        The blocks are not in ground metres, or ``extent`` does not overlap the blocks (given in
        degrees, say).
    """
    check_geodataframe(crossings, "the crossings")  # the first argument named first
    crs = require_metric(blocks, "the blocks", geom_types=POLYGONS)  # the road model's UTM zone, say
    check_geodataframe(roads, "the roads", geom_types=LINES)
    width_factor = check_number("width_factor", width_factor, low=0, low_open=True)
    min_radius_m = check_number("min_radius_m", min_radius_m, low=0)
    on_street_tolerance_m = check_number("on_street_tolerance_m", on_street_tolerance_m, low=0)
    min_blocks = check_number("min_blocks", min_blocks, low=1, integer=True)
    check_location_rule(rule)
    edge = _checked_extent(extent, blocks)
    # (a name given other than the default must be a column: a typo does not walk square to the road)
    has_walk = has_column(crossings, bearing_column, "the crossings", option="bearing_column",
                          default="crossing_bearing_deg")
    out = crossings.copy()
    n = len(out)
    cols = {
        "road_edge_id": np.full(n, -1, dtype=np.int64),
        "osm_way_id": np.full(n, -1, dtype=np.int64),
        "road_name": np.full(n, "", dtype=object),
        "road_width_m": np.full(n, np.nan),
        "road_width_source": np.full(n, "", dtype=object),
        "road_bearing_deg": np.full(n, np.nan),
        "dist_to_road_m": np.full(n, np.nan),
        "search_radius_m": np.full(n, np.nan),
        "n_blocks_near": np.zeros(n, dtype=np.int64),
        "block_a": np.full(n, -1, dtype=np.int64),
        "block_b": np.full(n, -1, dtype=np.int64),
        "on_street": np.zeros(n, dtype=bool),
        "loc_rule": np.full(n, "", dtype=object),
        "loc_valid": np.zeros(n, dtype=bool),
    }
    if n == 0:
        for k, v in cols.items():
            out[k] = v
        return out
    if len(roads) == 0:
        raise EmptyAreaError("no roads to verify against; load a road model covering the crossings")
    roads_m = in_crs_of_blocks(roads, crs, "roads")
    pts = in_crs_of_blocks(crossings, crs, "crossings").geometry.centroid
    block_ids = (
        blocks["block_id"].to_numpy() if "block_id" in blocks.columns else np.arange(len(blocks))
    )
    block_geoms = blocks.geometry.to_numpy()
    # (read once: a GeoDataFrame's .geometry, .sindex and a row's .iloc cost 20-50 us each, about
    # 0.3 s of the 1.0 s of CPU of 952 Paris crossings)
    block_tree = blocks.sindex
    road_geoms = roads_m.geometry.to_numpy()
    pt_geoms = pts.to_numpy()
    sides = rule == "sides"
    widths = carriageway_widths_m(roads_m, purpose="for the location check")
    sources = width_sources(roads_m)
    edge_ids = roads_m["edge_id"].to_numpy() if "edge_id" in roads_m else np.arange(len(roads_m))
    bearings = (
        column_values(roads_m, "bearing_deg", "the roads")
        if "bearing_deg" in roads_m
        else np.full(len(roads_m), np.nan)
    )
    # nearest road edge of each crossing
    valid_pt = ~(pts.isna() | pts.is_empty).to_numpy()
    nearest = np.full(n, -1, dtype=np.int64)
    if valid_pt.any():
        in_idx, tree_idx = roads_m.sindex.nearest(pts.values[valid_pt], return_all=False)
        nearest[np.flatnonzero(valid_pt)[in_idx]] = tree_idx
    walk = (
        column_values(out, bearing_column, "the crossings")
        if has_walk
        else np.full(n, np.nan)
    )
    for i in range(n):
        report(progress, i, n, "verifying crossings against the blocks")
        p: Point = pt_geoms[i]
        j = nearest[i]
        if p is None or p.is_empty or j < 0:
            continue
        w = float(widths[j])
        road = road_geoms[j]
        d_road = float(shapely.distance(p, road))
        radius = max(width_factor * w, min_radius_m)
        cols["road_edge_id"][i] = int(edge_ids[j])
        cols["road_width_m"][i] = w
        cols["road_width_source"][i] = sources[j]
        # the road's direction at the crossing, not the end-to-end bearing of a (curved) edge
        cols["road_bearing_deg"][i] = road_bearing_at(road, p, crs, fallback_deg=bearings[j])
        cols["dist_to_road_m"][i] = d_road
        cols["search_radius_m"][i] = radius
        cols["on_street"][i] = d_road <= w / 2.0 + on_street_tolerance_m
        # the walking direction the blocks are ordered by: the crossing's, else square to the road
        # (the direction the pipeline then gives a crossing without a measured one)
        walk_i = float(walk[i]) if np.isfinite(walk[i]) else float((cols["road_bearing_deg"][i] + 90.0) % 180.0)
        cand = block_tree.query(p, predicate="dwithin", distance=radius)
        uniq: list[tuple[int, float, int]] = []
        if len(cand):
            dists = shapely.distance(p, block_geoms[cand])
            ids = block_ids[cand]
            seen: set = set()
            for k in np.argsort(dists, kind="stable"):
                if ids[k] in seen:
                    continue
                seen.add(ids[k])
                uniq.append((int(ids[k]), float(dists[k]), int(cand[k])))
        cols["n_blocks_near"][i] = len(uniq)
        a, b = _pick_sides(p, uniq, block_geoms, walk_i, crs)
        cols["block_a"][i] = a
        cols["block_b"][i] = b
        if len(uniq) >= min_blocks:
            cols["loc_rule"][i] = "two_blocks"
        elif sides and uniq and (kerbs := _both_sides(p, road, w, radius, block_tree,
                                                      block_geoms, block_ids, walk_i, crs)):
            cols["loc_rule"][i] = "both_sides"
            # the blocks beyond the two kerbs (one block wrapping round the street: its link leads
            # from the block to itself)
            cols["block_a"][i], cols["block_b"][i] = kerbs
        elif sides:
            # the walk across the street: along the crossing's own bearing when known, else
            # square to the road. Tried with no block within the radius too: inside a junction
            # whose ways OSM draws apart the kerbs lie beyond it (docs/pipeline.md, OSM's own
            # crossings)
            direction: tuple[float, float] | None
            if np.isfinite(walk_i):
                direction = direction_vector(p.x, p.y, walk_i, crs)
            else:
                direction = _road_normal(road, p)
            ends = (_walk_reaches_blocks(p, direction, roads_m, widths, blocks, block_ids, extent=edge)
                    if direction is not None else None)
            if ends is not None:
                # the blocks the walk reaches; -1 for a side beyond the edge of the data
                cols["loc_rule"][i] = "data_edge" if -1 in ends else "across_carriageways"
                cols["block_a"][i], cols["block_b"][i] = ends
    report(progress, n, n, "verifying crossings against the blocks")
    # the OSM way the crossing lies on, of its segment's ways (a segment may join several names)
    cols["osm_way_id"], cols["road_name"] = ways_at(roads_m, cols["road_edge_id"], pts)
    # loc_rule names the rule that accepted a detection: none for one off the carriageway
    cols["loc_rule"][~cols["on_street"]] = ""
    cols["loc_valid"] = cols["loc_rule"] != ""
    for k, v in cols.items():
        out[k] = v
    return out


def _checked_extent(extent: shapely.Geometry | None, blocks: gpd.GeoDataFrame) -> shapely.Geometry | None:
    """``extent`` checked (a shapely polygon within 1 km of the blocks) and grown by
    :data:`DATA_EDGE_TOLERANCE_M`, or None for none / empty."""
    if extent is None:
        return None
    if not isinstance(extent, shapely.Geometry) or shapely.get_type_id(extent) not in (3, 6):
        raise OptionError(f"extent must be a shapely Polygon in the blocks' CRS, got {type(extent).__name__} "
                          "(a road model's: model.data_extent_polygon())")
    if extent.is_empty:
        return None
    # (within 1 km: a narrow extent may hold a street and no block)
    if len(blocks) and not extent.intersects(shapely.box(*blocks.total_bounds).buffer(1000.0)):
        raise CRSError("the extent does not overlap the blocks; give it in the blocks' CRS "
                       f"({blocks.crs.name}), not in degrees")
    # grown by DATA_EDGE_TOLERANCE_M: the extent's edge runs along the centre line of a street on
    # the bounds of the data, and a crossing on it lies on either side
    grown = extent.buffer(DATA_EDGE_TOLERANCE_M)
    shapely.prepare(grown)
    return grown


def _both_sides(p: Point, road, width: float, radius: float, block_tree: Any, block_geoms: np.ndarray,
                block_ids: np.ndarray, walk_bearing: float, crs: pyproj.CRS) -> tuple[int, int] | None:
    """The nearest block just beyond each kerb of the road at ``p`` (``block_id`` ahead along
    ``walk_bearing`` and behind, as :func:`_pick_sides`; left and right of the road without a
    bearing), or None unless each side has one.

    The two may be one block: it wraps around a dead-end street, a street that continues as a
    footpath (not part of the vehicle network the blocks come from) or a street leaving the data;
    its two sides are still the two kerbs a crossing connects. They are two blocks where a
    detection's centre lies just off the carriageway (within the on-street tolerance), so that the
    far block is beyond the search radius from it.
    """
    normal = _road_normal(road, p)
    if normal is None:
        return None
    foot = road.interpolate(road.project(p))
    nx_, ny_ = normal
    off = width / 2.0 + 0.5
    reach = max(radius - off, 1.0)
    found = []
    for sign in (1.0, -1.0):
        q = Point(foot.x + sign * nx_ * off, foot.y + sign * ny_ * off)
        near = block_tree.query(q, predicate="dwithin", distance=reach)
        if len(near) == 0:
            return None
        found.append(int(block_ids[near[int(np.argmin(shapely.distance(q, block_geoms[near])))]]))
    if np.isfinite(walk_bearing):
        ux, uy = direction_vector(p.x, p.y, float(walk_bearing), crs)
        if nx_ * ux + ny_ * uy < 0:  # the walk goes towards the right-hand kerb first
            found.reverse()
    return found[0], found[1]


def _road_normal(road, p: Point) -> tuple[float, float] | None:
    """Unit normal of ``road`` at the point nearest to ``p`` (``None`` on a degenerate edge)."""
    t = road.project(p)
    a = road.interpolate(max(t - 1.0, 0.0))
    b = road.interpolate(min(t + 1.0, road.length))
    dx, dy = b.x - a.x, b.y - a.y
    nrm = math.hypot(dx, dy)
    return None if nrm == 0 else (-dy / nrm, dx / nrm)


#: Farthest (m) the walk from a crossing's centre looks for a block on each side (see :func:`_walk_reaches_blocks`).
#: 40 m: OSM's crossings in large Paris junctions have far kerbs 30.4 m and 35.9 m away (30 m
#: rejected them); at 45 m a walk along a street starts to pass (docs/pipeline.md, OSM's own crossings).
WALK_MAX_M = 40.0
#: Most walk length (m) per side allowed off every carriageway before the block (kerb, mapping offsets).
WALK_OFF_ROAD_M = 1.0
#: Slack (m) added to half of each road's width for the carriageway the walk may cross.
WALK_KERB_SLACK_M = 1.0
#: How far (m) beyond the street data's extent a crossing's centre may lie and still be at its
#: edge (``data_edge``): the extent is the bounds of the street nodes, so its edge runs along the
#: centre line of a street on the bounds, and the crossings on that street lie on both sides of it
#: (one 0.1 m outside was rejected, one 0.1 m inside accepted).
DATA_EDGE_TOLERANCE_M = 1.0


def _walk_reaches_blocks(p: Point, direction: tuple[float, float], roads_m: gpd.GeoDataFrame, widths: np.ndarray,
                         blocks: gpd.GeoDataFrame, block_ids: np.ndarray, *,
                         extent: shapely.Geometry | None = None) -> tuple[int, int] | None:
    """The blocks reached walking from ``p`` both ways along ``direction`` (``block_id`` ahead,
    behind), or None unless each side reaches one within :data:`WALK_MAX_M` over carriageway
    only (at most :data:`WALK_OFF_ROAD_M` off the roads' carriageways, each ``width / 2 +
    WALK_KERB_SLACK_M`` wide, before the block).

    With ``extent`` (containing ``p``; :func:`verify_location` gives the data's extent grown by
    :data:`DATA_EDGE_TOLERANCE_M`), a side whose walk leaves it before any block, over
    carriageway only, counts as reached beyond the data: ``-1``. One side at least must reach a
    block."""
    ux, uy = direction
    exits = extent.boundary if extent is not None and extent.contains(p) else None
    near_roads = roads_m.sindex.query(p, predicate="dwithin", distance=WALK_MAX_M + 15.0)
    near_blocks = blocks.sindex.query(p, predicate="dwithin", distance=WALK_MAX_M)
    if len(near_roads) == 0 or len(near_blocks) == 0:
        return None
    carriage = shapely.union_all(shapely.buffer(roads_m.geometry.to_numpy()[near_roads],
                                                widths[near_roads] / 2.0 + WALK_KERB_SLACK_M))
    geoms = blocks.geometry.to_numpy()[near_blocks]
    ids = block_ids[near_blocks]
    reached = []
    for sign in (1.0, -1.0):
        ray = LineString([(p.x, p.y), (p.x + sign * ux * WALK_MAX_M, p.y + sign * uy * WALK_MAX_M)])
        first, first_id = math.inf, -1
        for g, bid in zip(geoms, ids, strict=True):
            d = _first_along(ray, g)
            if d < first:
                first, first_id = d, int(bid)
        if exits is not None and (d_out := _first_along(ray, exits)) < first:
            first, first_id = d_out, -1   # the walk leaves the data before any block
        if not math.isfinite(first) or first <= 0.0:
            return None  # no block that way, or the centre is inside a block: not on a street
        walk = LineString([(p.x, p.y), (p.x + sign * ux * first, p.y + sign * uy * first)])
        if walk.difference(carriage).length > WALK_OFF_ROAD_M:
            return None
        reached.append(first_id)
    if reached == [-1, -1]:
        return None  # no block on either side: nothing in the data says this is a street crossing
    return reached[0], reached[1]


def _first_along(ray: LineString, geom: shapely.Geometry) -> float:
    """Distance along ``ray`` from its start to where it first meets ``geom``; inf when it does not."""
    hit = ray.intersection(geom)
    if hit.is_empty:
        return math.inf
    return min(ray.project(Point(c)) for c in shapely.get_coordinates(hit))


def _pick_sides(
    p: Point,
    uniq: list[tuple[int, float, int]],
    block_geoms: np.ndarray,
    walk_bearing: float,
    crs: pyproj.CRS,
) -> tuple[int, int]:
    """Choose the block on each side of the street along the walking direction."""
    if not uniq:
        return -1, -1
    if len(uniq) == 1:
        return uniq[0][0], -1
    if not np.isfinite(walk_bearing):
        return uniq[0][0], uniq[1][0]
    ux, uy = direction_vector(p.x, p.y, float(walk_bearing), crs)
    best = {+1: (math.inf, -1), -1: (math.inf, -1)}
    for bid, _dist, k in uniq:
        near = shapely.shortest_line(p, block_geoms[k])
        qx, qy = near.coords[-1]
        along = (qx - p.x) * ux + (qy - p.y) * uy
        across = abs(-(qx - p.x) * uy + (qy - p.y) * ux)
        side = 1 if along >= 0 else -1
        # prefer blocks straight ahead (small lateral offset), then near ones
        cost = abs(along) + 2.0 * across
        if cost < best[side][0]:
            best[side] = (cost, bid)
    a, b = best[1][1], best[-1][1]
    if a < 0 or b < 0:
        # all near blocks on one side: fall back to the two nearest
        return uniq[0][0], uniq[1][0]
    return a, b


def classifier_decision(scores, *, threshold: float = 0.5) -> np.ndarray:
    """``cls_valid``: classifier probability at or above ``threshold``.

    Parameters
    ----------
    scores : array_like of float
        Classifier probabilities (``cls_score``), in [0, 1]; NaN (not classified) counts as 0.
    threshold : float, keyword-only
        Lowest probability accepted.

    Returns
    -------
    numpy.ndarray of bool
        ``True`` where the classifier accepts the detection.
    """
    s = np.asarray(scores, dtype=float)
    return np.nan_to_num(s, nan=0.0) >= threshold


def decide(
    crossings: pd.DataFrame,
    *,
    rule: str = "both",
) -> pd.DataFrame:
    """Add ``verified`` and ``status`` from ``loc_valid`` and ``cls_valid``.

    ``status`` is ``verified`` when the rule accepts the detection (so with ``rule="classifier"``
    or ``"either"`` a detection failing the location check may be ``verified``); otherwise it
    names the checks that failed: ``rejected_location``, ``rejected_classifier`` or
    ``rejected_both`` (``loc_valid`` and ``cls_valid`` keep each check's own verdict).

    Parameters
    ----------
    crossings : pandas.DataFrame
        Detections with boolean columns ``loc_valid`` (from :func:`verify_location`) and
        ``cls_valid`` (from :func:`classifier_decision`).
    rule : {"both", "classifier", "location", "either"}, keyword-only
        How the two checks combine into ``verified``:

        ``"both"`` (default)
            verified = classifier accepts **and** location check passes (highest precision).
        ``"classifier"``
            verified = classifier accepts (location recorded but not required).
        ``"location"``
            verified = location check passes.
        ``"either"``
            verified = any of the two passes (highest recall).

    Returns
    -------
    pandas.DataFrame
        A copy of ``crossings`` with columns ``verified`` (bool) and ``status`` (one of
        :data:`STATUS_VALUES`).

    Raises
    ------
    OptionError
        ``rule`` is not one of :data:`RULES`.
    """
    check_rule(rule)
    loc = crossings["loc_valid"].to_numpy(dtype=bool)
    cls = crossings["cls_valid"].to_numpy(dtype=bool)
    if rule == "both":
        ver = loc & cls
    elif rule == "classifier":
        ver = cls
    elif rule == "location":
        ver = loc
    else:  # "either"
        ver = loc | cls
    status = np.where(
        ver,
        "verified",
        np.where(~loc & ~cls, "rejected_both", np.where(~loc, "rejected_location", "rejected_classifier")),
    )
    out = crossings.copy()
    out["verified"] = ver
    out["status"] = status
    return out
