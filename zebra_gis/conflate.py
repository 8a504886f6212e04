"""Conflation of detected crossings with the crossings OpenStreetMap already has.

A detection is ``mapped`` when an OSM crossing (a ``highway=crossing`` node or a
``footway|cycleway|path=crossing`` way, *any* tagging scheme, legacy ``crossing=zebra`` /
``crossing_ref=zebra`` included) lies within ``near_m`` (5 m), or within ``far_m`` (15 m) with
bearings agreeing within ``bearing_tol_deg`` (30°); otherwise it is ``new``. Matching is one-to-one,
an optimal assignment: as many detections matched as the rule allows, then the least total
distance. Two detections 9 m either side of one OSM node do not both become ``mapped`` (the
farther one is ``new``: a crossing the map lacks), and a detection between two OSM crossings
leaves the nearer one to another detection that has no other. The one exception is a second detection
within ``near_m`` of an OSM crossing already matched: the other half of one crossing (split by a
median island, say), mapped once in OSM, is ``mapped`` too. One crossing mapped twice, as
``highway=crossing`` node on the road and a ``footway=crossing`` way through it (the usual way
where sidewalks are drawn), is one crossing and one object to hold, its node (the object a mapper
tags), and both are ``seen`` (the way was ``not_seen`` beside its node, or the node beside its
way: a false lead "mapped but not painted"). A detection within ``near_m`` of the node goes to the
node, never to the way, and a second one there is a part of that crossing, ``mapped`` to the node
the first holds; one off the way and farther than ``near_m`` from the node is matched by the
node's own rule (the way is no second object by the bearing rule), so it is another crossing,
``new``, when the node is taken. The way is matched only by a detection on it (within ``near_m``)
farther than ``near_m`` from its crossing nodes: the far half of a wide crossing, or where the way
meets another road; such a detection is the way's (or, the way taken, a part of it), never one of
its nodes' by the bearing rule (where the way meets another road 5.7 m from its node, it took that
node, and the road's crossing was left out). Until the thirty-ninth session the way was a second object beside its node:
a second detection beside the crossing took it (one crossing counted as two matches, the way given
a detection of its own, and by the 15 m bearing rule one 8 m down the road). OSM crossing nodes
carry no direction: their walking bearing is taken as perpendicular to the road they sit on, its
direction at the node (when ``roads`` are given), which is what a mapper means by a node on a street. That bearing is written to the OSM layer's
``bearing_deg`` (NaN where neither the way nor a road gives one).

Each OSM crossing is marked ``seen`` when some detection matched it, ``not_seen`` otherwise —
useful to find crossings that are mapped but no longer painted (or hidden in the imagery). A
crossing node under a matched detection's painted band (within :data:`BAND_NODE_M`, 1.5 m, beside
its walking line over ``crossing_length_m``, not beyond its ends: :func:`under_band`) is ``seen``
too: one band painted over both carriageways of a dual carriageway, mapped as a node on each (the
second was ``not_seen``, a false lead, while ``export-osm`` marks it by this rule; Monaco, a 12 m
band between the two nodes of each crossing way with two: 18 of 62 ``not_seen`` → 2). A node on
the matched node's own road way (by ``roads``: a line through both and the same OSM way of it) is
not: beside the matched node on its carriageway it is another crossing, such as a cycle crossing
beside the zebra, which ``export-osm`` leaves alone too (Helsinki, two nodes 1.4 m apart on one
road: seen through either's band before). A signalled crossing mapped as its ``highway=crossing``
node and a ``highway=traffic_signals`` + ``crossing=*`` node beside it at the stop line (within
``near_m``, on a road way of it; with ``roads`` only) is one crossing too, held by its crossing
node: a detection within ``near_m`` of that node is no candidate for the signal node, which is
``seen`` with it (it was ``not_seen``, and a detection nearer to it took it: Paris, 21 such pairs).

:func:`crossing_control` tells, for each detection, whether it is signal-controlled, which an
orthophoto cannot show: the matched OSM crossing's own ``crossing`` tag, else the tag most OSM
crossings within 40 m share (the junction's other arms).
"""

from __future__ import annotations

import json
import logging
from typing import Any

import geopandas as gpd
import numpy as np
import pyproj
import shapely

from zebra_gis.errors import (
    LINES,
    CRSError,
    check_geodataframe,
    check_number,
    column_values,
    has_column,
)
from zebra_gis.geo import angle_diff_undirected, require_metric

log = logging.getLogger(__name__)

__all__ = ["BAND_NODE_M", "conflate_with_osm", "crossing_control", "mark_not_imaged", "under_band", "walking_band"]

#: The conflation's radius (m): a detection within it of an OSM crossing is that crossing, whatever
#: the bearings (``near_m`` of :func:`conflate_with_osm`). The export's "mapped already" distance
#: (:data:`zebra_gis.export.osm.MAPPED_M`) and the evaluation's match distance against OSM
#: (:data:`zebra_gis.verification_report.OSM_MATCH_DISTANCE_M`) are this value.
NEAR_M = 5.0

#: OSM ``crossing`` values by the control they state (others, e.g. ``unmarked``, state none usable).
_CONTROL = {"traffic_signals": "traffic_signals", "uncontrolled": "uncontrolled", "marked": "uncontrolled"}


def _osm_bearings(osm: gpd.GeoDataFrame, roads: gpd.GeoDataFrame | None, *, max_road_m: float = 25.0) -> np.ndarray:
    """Walking bearing of each OSM crossing: the way's own, else ⟂ the nearest road within
    ``max_road_m`` (a node on a street sits on its centreline; one farther is on no road we have),
    the road's direction *at the node* (a ±1 m chord, :func:`zebra_gis.geo.road_bearing_at`), not
    its edge's end-to-end ``bearing_deg``, which on a curved edge is tens of degrees off (that
    column is the fallback where the line gives none)."""
    from zebra_gis.geo import road_bearing_at

    n = len(osm)
    out = np.full(n, np.nan)
    if "bearing_deg" in osm.columns:
        out = column_values(osm, "bearing_deg", "the OSM crossings").copy()
    missing = ~np.isfinite(out)
    if roads is not None and len(roads) and missing.any():
        geoms = osm.geometry.to_numpy()[missing]
        in_idx, tree_idx = roads.sindex.nearest(geoms, return_all=False, max_distance=max_road_m)
        # where along the road: a node itself; a way without a bearing of its own (a closed or
        # zero-length way, a layer without bearing_deg) by its centroid (the chord needs a point)
        geoms = shapely.centroid(geoms)
        edge_b = (column_values(roads, "bearing_deg", "the roads") if "bearing_deg" in roads.columns
                  else np.full(len(roads), np.nan))
        lines = roads.geometry.to_numpy()
        crs = roads.crs  # (read once: a GeoDataFrame's .crs reads its geometry column, ~20 us)
        rb = np.array([road_bearing_at(lines[j], geoms[i], crs, fallback_deg=edge_b[j])
                       for i, j in zip(in_idx, tree_idx, strict=True)], dtype=float)
        sub = out[missing]
        sub[in_idx] = (rb + 90.0) % 180.0
        out[missing] = sub
    return out


#: A crossing node this close (m) to a crossing way lies on it: the two map one crossing.
_TWIN_M = 0.5

#: A crossing node this close (m) beside a detection's painted band, and not beyond its ends, is
#: under that paint (the other carriageway's node of a crossing over a dual carriageway): the
#: conflation's ``seen`` and the export's markings (:mod:`zebra_gis.export.osm`) use this one rule.
BAND_NODE_M = 1.5


def walking_band(x: float, y: float, bearing_deg: float, length_m: float, crs: Any) -> shapely.LineString | None:
    """A detection's painted band as a line along its walking direction.

    Parameters
    ----------
    x, y
        The detection's centre, in ``crs`` (projected, metres).
    bearing_deg
        Its walking bearing, degrees clockwise from true north (turned to ``crs``'s grid).
    length_m
        The band's length along the walking direction (``crossing_length_m``), metres.
    crs
        The CRS of ``x, y``.

    Returns
    -------
    shapely.LineString or None
        The line through ``(x, y)`` over ``length_m``; None where the bearing or the length is
        missing (NaN) or the length is not positive.
    """
    from zebra_gis.geo import true_to_grid_bearing

    try:
        bearing, length = float(bearing_deg), float(length_m)
    except (TypeError, ValueError):
        return None
    if not (np.isfinite(bearing) and np.isfinite(length)) or length <= 0:
        return None
    a = np.radians(float(true_to_grid_bearing(bearing, x, y, crs)))
    dx, dy = length / 2 * np.sin(a), length / 2 * np.cos(a)
    return shapely.LineString([(x - dx, y - dy), (x + dx, y + dy)])


def under_band(band: shapely.LineString, q: shapely.Point) -> bool:
    """Whether a point lies under a painted band.

    Parameters
    ----------
    band
        The band as a line (:func:`walking_band`).
    q
        The point, in the band's CRS.

    Returns
    -------
    bool
        True when ``q`` lies within :data:`BAND_NODE_M` beside ``band`` and not beyond its ends
        (the paint does not reach a node past them).
    """
    return bool(band.distance(q) <= BAND_NODE_M and 0.0 < band.project(q) < band.length)


#: A crossing node this close (m) to a road centre line lies on that road (crossing nodes are
#: vertices of their road ways; the lines of the road model run through them, apart from the ends
#: moved to a consolidated junction). Dual carriageways lie farther apart than this.
_ON_ROAD_M = 0.05


def _band_nodes(det: gpd.GeoDataFrame, osm: gpd.GeoDataFrame, rows: np.ndarray, *, bearing_column: str,
                has_bearing: bool, roads: gpd.GeoDataFrame | None = None) -> list[int]:
    """Rows of the OSM crossing nodes under the painted band (:func:`under_band`) of the detections
    at ``rows`` (their ``bearing_column`` and ``crossing_length_m``), other than the one each matched
    and, with ``roads``, other than those on a road way of the matched node (on a road line through
    it, within :data:`_ON_ROAD_M`, and on the same OSM way of that line's: the same carriageway, where
    a node beside the matched one is another crossing, such as a cycle crossing beside the zebra,
    as ``export-osm`` reads it)."""
    if not has_bearing or "crossing_length_m" not in det.columns or "osm_type" not in osm.columns or not len(rows):
        return []
    is_node = osm["osm_type"].astype(str).to_numpy() == "node"
    nodes = np.flatnonzero(is_node)
    if not len(nodes):
        return []
    geoms = osm.geometry.to_numpy()
    bearing = column_values(det, bearing_column, "the detections")
    length = column_values(det, "crossing_length_m", "the detections")
    pts = det.geometry.centroid.to_numpy()
    tree = shapely.STRtree(geoms[nodes])
    road_tree = shapely.STRtree(roads.geometry.to_numpy()) if roads is not None and len(roads) else None

    def on_roads(j: int) -> set[tuple[int, int]]:
        return _road_ways_at(geoms[j], roads, road_tree)

    out: set[int] = set()
    for i, own in rows.tolist():
        band = walking_band(pts[i].x, pts[i].y, bearing[i], length[i], det.crs)
        if band is None:
            continue
        own_roads: set[tuple[int, int]] | None = None  # (read once a node lies under the band)
        for k in tree.query(band, predicate="dwithin", distance=BAND_NODE_M).tolist():
            j = int(nodes[k])
            if j == own or not under_band(band, geoms[j]):
                continue
            if own_roads is None:
                own_roads = on_roads(own) if is_node[own] else set()
            if not (own_roads & on_roads(j)):
                out.add(j)
    return sorted(out)


def _road_ways_at(q: Any, roads: gpd.GeoDataFrame | None, road_tree: Any) -> set[tuple[int, int]]:
    """The road lines within :data:`_ON_ROAD_M` of the point ``q``, each with the OSM way of its own
    there (:func:`zebra_gis.roads.ways_at`; ``-1`` not known): a segment may join ways, the two
    carriageways of a one-way pair meeting at a U-turn among them (Monaco's Avenue des Guelfes, one
    segment of three ways). Empty without ``roads`` (and ``road_tree``, their STRtree)."""
    if road_tree is None or roads is None:
        return set()
    from zebra_gis.roads import ways_at

    lines = road_tree.query(q, predicate="dwithin", distance=_ON_ROAD_M).tolist()
    if not lines:
        return set()
    # of the lines near only: ways_at indexes the roads it is given (all of them for each node
    # took 5 ms a node with 48,640 roads); without edge_id, by their rows there
    near = roads.iloc[lines]
    ids = near["edge_id"].to_numpy() if "edge_id" in near.columns else np.arange(len(lines))
    way, _name = ways_at(near, ids, gpd.GeoSeries([q] * len(lines), crs=roads.crs))
    return {(int(k), int(w)) for k, w in zip(lines, way.tolist(), strict=True)}


def _signal_pairs(osm: gpd.GeoDataFrame, *, roads: gpd.GeoDataFrame | None, near_m: float) -> dict[int, list[int]]:
    """Rows of the signal nodes among the OSM crossings (``highway=traffic_signals`` with a
    ``crossing=*`` tag, :func:`_signal_nodes`), each with the rows of the other crossing nodes
    within ``near_m`` of it on a road way of it: a signalled crossing mapped as its node on the
    paint and the signal node at the stop line beside it (Paris maps 19 of its extract's 31 so,
    2.1-5.0 m from the crossing node), one crossing. Without ``roads`` none (which road each is on
    is not known)."""
    if roads is None or not len(roads) or "osm_type" not in osm.columns or not len(osm):
        return {}
    is_node = osm["osm_type"].astype(str).to_numpy() == "node"
    signals = _signal_nodes(osm) & is_node
    others = np.flatnonzero(is_node & ~signals)
    if not signals.any() or not len(others):
        return {}
    geoms = osm.geometry.to_numpy()
    tree = shapely.STRtree(geoms[others])
    road_tree = shapely.STRtree(roads.geometry.to_numpy())
    out: dict[int, list[int]] = {}
    for j in np.flatnonzero(signals).tolist():
        near = [int(others[k]) for k in tree.query(geoms[j], predicate="dwithin", distance=near_m).tolist()]
        if not near:
            continue
        own = _road_ways_at(geoms[j], roads, road_tree)
        pair = [h for h in near if own & _road_ways_at(geoms[h], roads, road_tree)]
        if pair:
            out[j] = sorted(pair)
    return out


def _twins(osm: gpd.GeoDataFrame) -> list[list[int]]:
    """Rows of the OSM crossings that map the same crossing as each row: the crossing nodes on a
    crossing way (within :data:`_TWIN_M`) for the way, the ways through it for a node."""
    out: list[list[int]] = [[] for _ in range(len(osm))]
    if "osm_type" not in osm.columns or not len(osm):
        return out
    kind = osm["osm_type"].astype(str).to_numpy()
    nodes, ways = np.flatnonzero(kind == "node"), np.flatnonzero(kind == "way")
    if not len(nodes) or not len(ways):
        return out
    geoms = osm.geometry.to_numpy()
    tree = shapely.STRtree(geoms[ways])
    n_idx, w_idx = tree.query(geoms[nodes], predicate="dwithin", distance=_TWIN_M)
    for a, b in zip(nodes[n_idx].tolist(), ways[w_idx].tolist(), strict=True):
        out[a].append(b)
        out[b].append(a)
    return out


def _assignment(det_idx: np.ndarray, osm_idx: np.ndarray, dist: np.ndarray, *, far_m: float) -> list[tuple[int, int]]:
    """One-to-one pairs ``(detection, OSM crossing)`` among the acceptable candidate pairs: the
    most pairs, then the least total distance (maximum-cardinality matching of weight
    ``far_m + 1 - distance``), solved per connected cluster of candidates."""
    import networkx as nx

    G = nx.Graph()
    for i, j, d in zip(det_idx.tolist(), osm_idx.tolist(), dist.tolist(), strict=True):
        w = far_m + 1.0 - d
        if not G.has_edge(("d", i), ("o", j)) or G[("d", i)][("o", j)]["weight"] < w:
            G.add_edge(("d", i), ("o", j), weight=w)
    pairs = []
    for comp in nx.connected_components(G):
        for u, v in nx.max_weight_matching(G.subgraph(comp), maxcardinality=True):
            dnode, onode = (u, v) if u[0] == "d" else (v, u)
            pairs.append((dnode[1], onode[1]))
    return sorted(pairs)


def mark_not_imaged(osm_crossings: gpd.GeoDataFrame, searched: Any) -> gpd.GeoDataFrame:
    """OSM crossings that no detector chip looked at: ``status`` ``not_imaged`` instead of ``not_seen``.

    ``not_seen`` says "imaged, and no painted crossing found there" (a mapper's lead: unpainted,
    faded or mis-mapped); a crossing outside every processed chip (in the OSM margin beyond the
    bbox, or where the imagery has no pixels) says nothing of the kind.

    Parameters
    ----------
    osm_crossings : geopandas.GeoDataFrame
        Output of :func:`conflate_with_osm` (``seen``, ``status``).
    searched : shapely geometry or None
        The area the detector saw (processed chips, within the bbox), in the same CRS; None:
        nothing changes.

    Returns
    -------
    geopandas.GeoDataFrame
        A copy; ``seen`` unchanged.
    """
    out = osm_crossings.copy()
    if searched is None or not len(out):
        return out
    shapely.prepare(searched)
    inside = shapely.contains(searched, out.geometry.representative_point().to_numpy())
    out.loc[(~out["seen"].to_numpy(bool)) & ~inside, "status"] = "not_imaged"
    return out


def conflate_with_osm(
    detections: gpd.GeoDataFrame,
    osm_crossings: gpd.GeoDataFrame,
    *,
    roads: gpd.GeoDataFrame | None = None,
    near_m: float = NEAR_M,
    far_m: float = 15.0,
    bearing_tol_deg: float = 30.0,
    bearing_column: str = "crossing_bearing_deg",
) -> tuple[gpd.GeoDataFrame, gpd.GeoDataFrame]:
    """Match detections to OSM crossings.

    Parameters
    ----------
    detections : geopandas.GeoDataFrame
        Detected crossings (points or footprints) in a projected metric CRS, with an optional
        walking-bearing column ``bearing_column`` (degrees from true north, [0, 180)).
    osm_crossings : geopandas.GeoDataFrame
        OSM crossings (points and lines) from :func:`zebra_gis.roads.crossings_from_file`, in the
        same CRS; ``osm_id`` and, for ways, ``bearing_deg`` are used.
    roads : geopandas.GeoDataFrame, optional
        Road centre lines, same CRS: give crossing *nodes* a bearing, ⟂ the nearest road's
        direction at the node (its ``bearing_deg``, end to end, only where the line gives none),
        and tell a node under a matched band on the matched node's own road way (not seen through
        the band) from the other carriageway's (seen; its ``osm_way_pieces`` / ``osm_way_ids``
        name the OSM way of each part of a line).
    near_m, far_m, bearing_tol_deg : float, keyword-only
        The matching rule (see the module docstring).
    bearing_column : str, keyword-only
        The detections' column holding their walking bearing; when the default column is absent
        the bearings are unknown (NaN) and only the ``near_m`` rule matches. Another name must be
        a column.

    Returns
    -------
    (detections, osm_crossings) : tuple of geopandas.GeoDataFrame
        Copies with ``osm_status`` ∈ {mapped, new}, ``osm_match_id`` (``-1`` when new),
        ``osm_match_type`` (``node`` or ``way``: node and way ids may be equal; ``""`` when new),
        ``osm_crossing`` (the matched OSM crossing's own ``crossing`` value, e.g.
        ``traffic_signals`` or ``uncontrolled``; ``""`` when new) and
        ``dist_to_osm_m`` (distance to the nearest OSM crossing, NaN when there is none within
        ``far_m``) added to the detections, and ``seen`` (bool), ``status`` ∈ {seen, not_seen}
        (see :func:`mark_not_imaged` for ``not_imaged``),
        ``match_count`` (detections matched to it) and ``bearing_deg`` (the walking bearing used)
        added to the OSM crossings.

    Raises
    ------
    InputTypeError
        An input is not a GeoDataFrame.
    CRSError
        The detections' CRS is not in ground metres, or the OSM crossings / roads have no CRS or
        another one.
    OptionError
        ``near_m`` < 0, ``far_m`` < ``near_m``, ``bearing_tol_deg`` outside [0, 90], or a
        ``bearing_column`` other than the default that the detections do not have.
    """
    crs = require_metric(detections, "the detections")
    check_geodataframe(osm_crossings, "the OSM crossings")
    if roads is not None:
        check_geodataframe(roads, "the roads", geom_types=LINES)
    near_m = check_number("near_m", near_m, low=0)
    far_m = check_number("far_m", far_m, low=near_m)
    bearing_tol_deg = check_number("bearing_tol_deg", bearing_tol_deg, low=0, high=90)
    for what, other in (("the OSM crossings", osm_crossings), ("the roads", roads)):
        if other is None or len(other) == 0:
            continue
        if other.crs is None:
            raise CRSError(f"{what} have no CRS; set it (.set_crs(...)) and give them in the detections' "
                           f"{crs.name}")
        if pyproj.CRS.from_user_input(other.crs) != crs:
            raise CRSError(f"{what} are in {other.crs.to_string()} but the detections in {crs.to_string()}; "
                           f"reproject them with .to_crs(detections.crs) first")
    # (a name given other than the default must be a column: a typo does not match by distance alone)
    has_bearing = has_column(detections, bearing_column, "the detections", option="bearing_column",
                             default="crossing_bearing_deg")
    det = detections.copy()
    osm = osm_crossings.copy()
    n = len(det)
    status = np.array(["new"] * n, dtype=object)
    match_id = np.full(n, -1, dtype=np.int64)
    match_row = np.full(n, -1, dtype=np.int64)  # the matched OSM crossing's row (ids of nodes and ways may clash)
    dist = np.full(n, np.nan)
    osm_seen = np.zeros(len(osm), dtype=bool)
    osm_count = np.zeros(len(osm), dtype=np.int64)
    osm_b = _osm_bearings(osm, roads) if len(osm) else np.empty(0)
    if n and len(osm):
        osm_ids = (column_values(osm, "osm_id", "the OSM crossings", dtype=np.int64) if "osm_id" in osm.columns
                   else np.arange(len(osm)))
        det_b = (
            column_values(det, bearing_column, "the detections")
            if has_bearing
            else np.full(n, np.nan)
        )
        pts = det.geometry.centroid.to_numpy()
        geoms = osm.geometry.to_numpy()
        in_idx, tree_idx = osm.sindex.query(pts, predicate="dwithin", distance=far_m)
        d_all = shapely.distance(pts[in_idx], geoms[tree_idx])
        nearest = np.full(n, np.inf)
        np.minimum.at(nearest, in_idx, d_all)
        dist = np.where(np.isfinite(nearest), nearest, np.nan)
        agree = angle_diff_undirected(det_b[in_idx], osm_b[tree_idx]) <= bearing_tol_deg
        ok = (d_all <= near_m) | ((d_all <= far_m) & agree)
        # one-to-one: as many detections matched as the rule allows, then the least total
        # distance (an optimal assignment, per cluster of candidate pairs). A crossing mapped as a
        # node and a crossing way through it is one crossing, one object to hold: its node (the
        # object a mapper tags). A detection within near_m of a crossing node is no candidate for
        # a way through a crossing node (the node's, or a neighbour's); such a way is one's where
        # it lies on the way (within near_m) farther than near_m from every crossing node (the
        # far half of a wide crossing, or where the way meets another road: its own crossing), and
        # nobody's by the bearing rule alone (its node has the rule of its own). The way was a second object to match beside its
        # node: a second detection beside the crossing took it (two matches for one crossing,
        # the way given a detection of its own).
        twins = _twins(osm)
        is_way = (osm["osm_type"].astype(str).to_numpy() == "way" if "osm_type" in osm.columns
                  else np.zeros(len(osm), dtype=bool))
        at_node = np.zeros(n, dtype=bool)  # within near_m of a crossing node
        at_node[in_idx[(d_all <= near_m) & ~is_way[tree_idx]]] = True
        with_node = is_way & np.array([bool(t) for t in twins], dtype=bool)  # a way through a crossing node
        # a detection on such a way (within near_m) away from its nodes is the way's, or a part of it:
        # where the way meets another road, not its nodes' crossing by the bearing rule (it took a
        # node 5.7 m off on another road, and export-osm left that road's crossing out as mapped_far)
        on_way = {(i, j) for i, j, d in zip(in_idx.tolist(), tree_idx.tolist(), d_all.tolist(), strict=True)
                  if with_node[j] and d <= near_m}
        # a signal node beside a crossing node of its road is that crossing's (at its stop line): a
        # detection within near_m of the crossing node is no candidate for it (it took the signal
        # node, nearer, and export-osm gave the traffic_signals node the markings, not the crossing's)
        signal_pairs = _signal_pairs(osm, roads=roads, near_m=near_m)
        near_pairs = {(i, j) for i, j, d in zip(in_idx.tolist(), tree_idx.tolist(), d_all.tolist(), strict=True)
                      if d <= near_m}
        cand: dict[tuple[int, int], float] = {}
        for i, j, d in zip(in_idx[ok].tolist(), tree_idx[ok].tolist(), d_all[ok].tolist(), strict=True):
            if with_node[j] and (d > near_m or at_node[i]):
                continue
            if j in signal_pairs and any((i, h) in near_pairs for h in signal_pairs[j]):
                continue
            if d > near_m and not at_node[i] and any((i, w) in on_way for w in twins[j]):
                continue  # on a way through this node, farther than near_m from every crossing node
            cand[(i, j)] = float(d)
        keys = np.array(list(cand), dtype=np.int64).reshape(-1, 2)
        holder: dict[int, int] = {}  # OSM row -> the detection holding it
        for i, j in _assignment(keys[:, 0], keys[:, 1], np.array(list(cand.values())), far_m=far_m):
            holder[j] = i
            status[i], match_id[i], match_row[i], osm_seen[j] = "mapped", int(osm_ids[j]), j, True
            osm_count[j] += 1
        for j in np.flatnonzero(osm_seen).tolist():
            osm_seen[twins[j]] = True  # the other object mapping the same crossing
        pairs = np.flatnonzero(ok)[np.argsort(d_all[ok], kind="stable")]
        # a second detection within near_m of a claimed crossing is a part of it (the two halves
        # of a crossing split by a median island, one OSM node or way for both): mapped too, to
        # the object its crossing's detection holds (beside a way: the way's node it holds, the
        # nearest one)
        for p in pairs:
            i, j = int(in_idx[p]), int(tree_idx[p])
            if with_node[j] and at_node[i]:
                continue  # at a crossing node: a part of that node's crossing (its own pair)
            if status[i] != "mapped" and osm_seen[j] and d_all[p] <= near_m:
                if j not in holder:
                    j = min((t for t in twins[j] if t in holder),
                            key=lambda t: (float(shapely.distance(pts[i], geoms[t])), t), default=j)
                status[i], match_id[i], match_row[i] = "mapped", int(osm_ids[j]), j
                osm_count[j] += 1
        # one band painted over both carriageways of a dual carriageway, mapped as a crossing node on
        # each: the other carriageway's node under a matched detection's band is seen too, and the
        # way through it (it was not_seen, a false lead "mapped but not painted", while export-osm
        # gives it the matched node's markings); not a node on the matched node's own road (another
        # crossing beside it on the same carriageway, which export-osm leaves alone: Helsinki's
        # crossing nodes 1.4 m apart on one road were seen by a detection of either)
        matched = np.flatnonzero(match_row >= 0)
        rows = np.column_stack([matched, match_row[matched]]).astype(np.int64)
        for j in _band_nodes(det, osm, rows, bearing_column=bearing_column, has_bearing=has_bearing, roads=roads):
            osm_seen[j] = True
            osm_seen[twins[j]] = True
        # the signal node of a matched crossing node, beside it on its road (at the stop line, its
        # crossing=traffic_signals describing that crossing): seen too. It was not_seen, a false lead
        # "mapped but not painted" (the demo: 7 of its 120 not_seen, 2.8-4.4 m from the node)
        held = set(match_row[matched].tolist())
        for j, pair in signal_pairs.items():
            if held.intersection(pair):
                osm_seen[j] = True
    osm["bearing_deg"] = osm_b
    det["osm_status"] = status
    det["osm_match_id"] = match_id
    det["osm_match_type"] = _matched_value(osm, match_row, "osm_type")
    det["osm_crossing"] = _matched_value(osm, match_row, "crossing")
    det["dist_to_osm_m"] = dist
    osm["seen"] = osm_seen
    osm["status"] = np.where(osm_seen, "seen", "not_seen")
    osm["match_count"] = osm_count
    log.info(
        "conflation: %d mapped, %d new; %d of %d OSM crossings seen",
        int((status == "mapped").sum()),
        int((status == "new").sum()),
        int(osm_seen.sum()),
        len(osm),
    )
    return det, osm


def _matched_value(osm: gpd.GeoDataFrame, rows: np.ndarray, column: str) -> np.ndarray:
    """``column`` of each detection's matched OSM crossing (``""`` when unmatched or absent)."""
    out = np.full(len(rows), "", dtype=object)
    if column in osm.columns and (rows >= 0).any():
        values = osm[column].fillna("").astype(str).to_numpy()
        out[rows >= 0] = values[rows[rows >= 0]]
    return out


def crossing_control(
    detections: gpd.GeoDataFrame,
    osm_crossings: gpd.GeoDataFrame,
    *,
    radius_m: float = 40.0,
) -> np.ndarray:
    """Whether each detected crossing has pedestrian signals, from OpenStreetMap.

    An orthophoto shows the paint, not the lights. In order: the matched OSM crossing's own
    ``crossing`` tag (``osm_crossing`` from :func:`conflate_with_osm`: ``traffic_signals``, or
    ``uncontrolled`` / ``marked`` = ``uncontrolled``); else the value most OSM crossings within
    ``radius_m`` share (the other arms of the same junction: crossings of one junction are
    signalled together or not at all; ``unknown`` when they are split evenly); else
    ``uncontrolled`` away from traffic signals and ``unknown`` where the nearest intersection has
    signals (column ``traffic_signals``: its pedestrian crossings may or may not have their own).

    Signal nodes tagged as crossings (``highway=traffic_signals`` + ``crossing=traffic_signals``,
    told by the ``tags`` column) mark the signalled arm of a junction, often the main road's only:
    they vote only where no crossing mapped as such (a ``highway=crossing`` node or a crossing
    way) is within ``radius_m``. Each OSM crossing with a control predicted from the others,
    Paris extract (863; 31 such signal nodes): 804 right, 18 unknown, 9 signals claimed that OSM
    does not map, 32 missed (with the signal nodes voting everywhere: 788, 24, 19, 32; Helsinki's
    515, Monaco's 553 and Singapore's 12 have no such nodes: 492, 541 and 12 right). On the demo's
    93 crossings that OSM maps with a control, each predicted with its own OSM crossing left out:
    84 right, 5 unknown, 1 claimed, 3 missed (80, 4, 6, 3 with the signal nodes voting
    everywhere); the nearest junction's signals alone: 64 right, 28 claiming signals OSM does not
    have.

    Parameters
    ----------
    detections : geopandas.GeoDataFrame
        Detected crossings in a metric CRS, optionally with ``osm_crossing`` and
        ``traffic_signals`` columns (as the pipeline's ``crossings``).
    osm_crossings : geopandas.GeoDataFrame
        OSM crossings with a ``crossing`` column (:func:`zebra_gis.roads.crossings_from_file`),
        in the detections' CRS.
    radius_m : float, keyword-only
        How far the neighbouring OSM crossings are looked for (metres).

    Returns
    -------
    numpy.ndarray of str
        ``traffic_signals``, ``uncontrolled`` or ``unknown`` per detection.
    """
    crs = require_metric(detections, "the detections")
    check_geodataframe(osm_crossings, "the OSM crossings")
    radius_m = check_number("radius_m", radius_m, low=0)
    n = len(detections)
    own = (detections["osm_crossing"].fillna("").astype(str).map(_CONTROL).fillna("").to_numpy(dtype=object)
           if "osm_crossing" in detections.columns else np.full(n, "", dtype=object))
    junction = (detections["traffic_signals"].to_numpy(dtype=bool) if "traffic_signals" in detections.columns
                else np.zeros(n, dtype=bool))
    out = np.where(junction, "unknown", "uncontrolled").astype(object)
    known = (osm_crossings[osm_crossings["crossing"].isin(list(_CONTROL))]
             if n and len(osm_crossings) and "crossing" in osm_crossings.columns else osm_crossings.iloc[:0])
    if len(known):
        if osm_crossings.crs is None or pyproj.CRS.from_user_input(osm_crossings.crs) != crs:
            raise CRSError("the OSM crossings must be in the detections' CRS "
                           f"({crs.to_string()}); reproject them with .to_crs(detections.crs) first")
        signals = (known["crossing"] == "traffic_signals").to_numpy()
        in_idx, tree_idx = known.sindex.query(detections.geometry.centroid.to_numpy(), predicate="dwithin",
                                              distance=radius_m)
        node = _signal_nodes(known)[tree_idx]
        mapped = np.bincount(in_idx, weights=~node, minlength=n) > 0  # crossings mapped as such nearby
        vote = ~node | ~mapped[in_idx]  # signal nodes only where there are none
        n_sig = np.bincount(in_idx[vote], weights=signals[tree_idx[vote]], minlength=n)
        n_all = np.bincount(in_idx[vote], minlength=n)
        out[n_sig > n_all - n_sig] = "traffic_signals"
        out[n_sig < n_all - n_sig] = "uncontrolled"
        out[(n_all > 0) & (n_sig == n_all - n_sig)] = "unknown"  # neighbours disagree
    out[own != ""] = own[own != ""]
    return out


def _signal_nodes(crossings: gpd.GeoDataFrame) -> np.ndarray:
    """True for the ``highway=traffic_signals`` nodes among OSM crossings (from their ``tags``)."""
    out = np.zeros(len(crossings), dtype=bool)
    for i, text in enumerate(crossings["tags"].to_numpy() if "tags" in crossings.columns else ()):
        if isinstance(text, str) and '"traffic_signals"' in text:
            try:
                tags = json.loads(text)
            except ValueError:
                continue
            out[i] = isinstance(tags, dict) and tags.get("highway") == "traffic_signals"
    return out
