"""Block-to-block pedestrian links through crossings, and the pedestrian graph they form.

A link is a LineString from the kerb of ``block_b`` (behind) through the crossing's centre to the
kerb of ``block_a`` (ahead), so that its vertex order follows the crossing's walking bearing
``crossing_bearing_deg`` — the connection the paper asks for ("which block leads to which"). The
links and blocks together form a block-level graph (blocks as nodes, crossings as edges): where a
street can be crossed and towards which block, to join to a sidewalk network for routing.
"""

from __future__ import annotations

import json
import logging
import math

import geopandas as gpd
import networkx as nx
import numpy as np
import pandas as pd
import pyproj
import shapely
from shapely.geometry import LineString, Point, Polygon

from zebra_gis.errors import POLYGONS, OptionError, check_geodataframe, check_number, has_column
from zebra_gis.geo import in_crs_of_blocks, require_metric
from zebra_gis.roads import _WayTable
from zebra_gis.verify import direction_vector

log = logging.getLogger(__name__)

__all__ = ["links_from_crossings", "pedestrian_graph"]


def _id(value: object) -> int:
    """An integer id column's value, ``-1`` where it is missing (None, NaN: a crossings layer
    appended from a run that had no such column)."""
    if value is None:
        return -1
    try:
        f = float(value)  # type: ignore[arg-type]
    except (TypeError, ValueError):
        return -1
    return int(f) if math.isfinite(f) else -1


def _block(value: object) -> int | None:
    """A ``block_a`` / ``block_b`` value: the block id, ``-1`` for the crossings' own "none", and
    ``None`` where it is missing (None, NaN: a crossings layer appended from a run without the
    columns, or crossings never verified)."""
    if value is None:
        return None
    try:
        f = float(value)  # type: ignore[arg-type]
    except (TypeError, ValueError):
        return None
    return int(f) if math.isfinite(f) else None


def _flag(value: object, default: bool | None = None) -> bool | None:
    """A boolean column's value, ``default`` where it is missing (None, NaN: a layer appended
    from a run without the column)."""
    if value is None or value is pd.NA:
        return default
    if isinstance(value, (bool, np.bool_)):
        return bool(value)
    try:
        f = float(value)  # type: ignore[arg-type]
    except (TypeError, ValueError):
        return default
    return bool(f) if math.isfinite(f) else default


def _text(value: object) -> str:
    """A text column's value, ``""`` where it is missing (None, NaN)."""
    return value if isinstance(value, str) else ""


#: Road lines a link meets within this distance of each other along it are one road line crossed
#: (the segments meeting at a street-graph node the link passes over).
_SAME_CROSSING_M = 0.5


class _Roads:
    """The roads layer of :func:`links_from_crossings` as arrays, read once for all links: its
    ``edge_id`` values, lines, spatial index, the rows of each ``edge_id`` and the OSM ways
    (:class:`zebra_gis.roads._WayTable`). A link's look-ups by ``iloc`` and ``ways_at`` of the rows it
    meets took 3.1 of the 4.7 s of CPU of 947 Paris links."""

    def __init__(self, roads: gpd.GeoDataFrame) -> None:
        self.crs = roads.crs
        self.sindex = roads.sindex
        self.edge_values = roads["edge_id"].to_numpy()
        self.geoms = roads.geometry.to_numpy()
        self.rows_of: dict[int, list[int]] = {}
        for i, e in enumerate(roads["edge_id"].tolist()):
            self.rows_of.setdefault(_id(e), []).append(i)
        self.ways = _WayTable(roads)


def _roads_crossed(line: LineString, roads: _Roads, named: tuple[int, int, str]) -> tuple[list[int], list[int], list[str]]:
    """The road lines of ``roads`` that ``line`` meets, in its vertex order: their ``edge_id``, OSM
    way and name (``named``, the crossing's own edge, way and name, for its edge). The crossing's own
    edge, when among ``roads``, is always listed: where the line does not meet it, at the point of the
    line nearest to it."""
    hits: dict[int, tuple[float, tuple[float, float]]] = {}  # edge_id: first (along, point) on the line
    met = roads.sindex.query(line, predicate="intersects")
    for i in met:
        edge = _id(roads.edge_values[i])
        for x, y in shapely.get_coordinates(line.intersection(roads.geoms[i])):
            along = float(line.project(Point(x, y)))
            if edge not in hits or along < hits[edge][0]:
                hits[edge] = (along, (float(x), float(y)))
    order = sorted(hits, key=lambda e: (hits[e][0], e))
    groups: list[list[int]] = []  # the segments meeting at one point of the line are one road line
    for e in order:
        if groups and hits[e][0] - hits[groups[-1][0]][0] < _SAME_CROSSING_M:
            groups[-1].append(e)
        else:
            groups.append([e])
    # the crossing's own segment (looked up, not compared with every road: a city has 10^5 of them)
    own = roads.geoms[roads.rows_of.get(named[0], []) if named[0] >= 0 else []]
    # (a line of it without geometry, NULL in a layer edited by hand, is not there: its nearest
    # point to the link is none, and shortest_line gave None, an AttributeError)
    own = own[~(shapely.is_missing(own) | shapely.is_empty(own))]

    own_met = any(named[0] in g for g in groups)
    crossed: list[tuple[float, int, tuple[float, float]]] = []  # (along, edge_id, point) of each road line
    for g in groups:
        # the crossing's own where the line meets it, also just beside the node it ends at (the
        # line passing 1 mm off the node meets only the segment beyond it), once
        if not own_met and len(own) > 0:
            near = float(shapely.distance(own, Point(hits[g[0]][1])).min()) < _SAME_CROSSING_M
        else:
            near = False
        own_met = own_met or near
        crossed.append((hits[g[0]][0], named[0] if named[0] in g or near else min(g), hits[g[0]][1]))
    if not own_met and len(own) > 0:
        # the line does not meet the crossing's own road: a link within one block (a crossing point
        # off the carriageway, 0.02-5.6 m links in Helsinki) or one passing a dead end's last vertex
        # (0.035 m beside it). Listed all the same, in walking order where the line is nearest to it
        at = shapely.shortest_line(line, shapely.union_all(own)).coords[0]
        crossed.append((float(line.project(Point(at))), named[0], (float(at[0]), float(at[1]))))
        crossed.sort(key=lambda c: c[0])
    edges = [e for _, e, _ in crossed]
    # of the road lines met only (as ways_at given those rows: the last row met of an edge_id); the
    # crossing's own takes ``named``
    # (a line without edge_id, NULL in a layer edited by hand, is -1 as in ``hits``: int(NaN) raised)
    pos = {_id(roads.edge_values[i]): int(i) for i in met}
    way_ids: list[int] = []
    road_names: list[str] = []
    for _, e, q in crossed:
        if e == named[0] and e >= 0:  # (-1: a line without edge_id, not a crossing's lack of a road)
            way_ids.append(named[1])
            road_names.append(named[2])
            continue
        i = pos.get(int(float(e)))  # (ways_at's float ids)
        found = roads.ways.way_at(i, Point(q)) if i is not None else None
        way, name = found if found is not None else (-1, "")
        way_ids.append(way)
        road_names.append(name)
    return edges, way_ids, road_names


def _present(value: object) -> bool:
    """Whether a column's value is there: not None, NaN or blank text."""
    if value is None or value is pd.NA or (isinstance(value, float) and math.isnan(value)):
        return False
    return not (isinstance(value, str) and not value.strip())


def _listed(value: object) -> list | None:
    """A list column's value as a list: a list or array, or JSON text of one (a GeoPackage's);
    None where it is missing (None, NaN: a layer from a run without the column)."""
    if isinstance(value, str):
        try:
            value = json.loads(value)
        except ValueError:
            return None
    if isinstance(value, (list, tuple, np.ndarray)):
        return list(value)
    return None


def _ray_hit(p: Point, ux: float, uy: float, block, max_len: float) -> tuple[float, float] | None:
    """First point where the ray p + t*u (t > 0) meets ``block``, else None."""
    ray = LineString([(p.x, p.y), (p.x + ux * max_len, p.y + uy * max_len)])
    inter = ray.intersection(block.boundary)
    if inter.is_empty:
        return None
    pts = [g for g in getattr(inter, "geoms", [inter])]
    coords = [c for g in pts for c in g.coords]
    if not coords:
        return None
    best = min(coords, key=lambda c: (c[0] - p.x) ** 2 + (c[1] - p.y) ** 2)
    return float(best[0]), float(best[1])


def _along_nearest_ahead(p: Point, ux: float, uy: float, block, max_len: float) -> float:
    """Distance along the unit direction ``u`` from ``p`` of the point of ``block`` nearest to
    ``p`` among those ahead of it (``u`` · (q − p) > 0) within ``max_len``; NaN where none is."""
    vx, vy = -uy, ux
    ahead = Polygon([(p.x - vx * max_len, p.y - vy * max_len), (p.x + vx * max_len, p.y + vy * max_len),
                     (p.x + vx * max_len + ux * max_len, p.y + vy * max_len + uy * max_len),
                     (p.x - vx * max_len + ux * max_len, p.y - vy * max_len + uy * max_len)])
    part = block.intersection(ahead)
    if part.is_empty:
        return math.nan
    qx, qy = shapely.shortest_line(p, part).coords[-1]
    return (qx - p.x) * ux + (qy - p.y) * uy


def links_from_crossings(
    crossings: gpd.GeoDataFrame,
    blocks: gpd.GeoDataFrame,
    *,
    bearing_column: str = "crossing_bearing_deg",
    id_column: str = "crossing_id",
    max_len_m: float = 60.0,
    roads: gpd.GeoDataFrame | None = None,
) -> gpd.GeoDataFrame:
    """Block-to-block links through each crossing that has both ``block_a`` and ``block_b``.

    Parameters
    ----------
    crossings : geopandas.GeoDataFrame
        Crossings in the blocks' metric CRS with ``block_a``, ``block_b`` (from
        :func:`zebra_gis.verify.verify_location`) and a walking bearing column.
    blocks : geopandas.GeoDataFrame
        City blocks with ``block_id``.
    bearing_column : str, keyword-only
        Column of the walking bearing (degrees from true north, ``[0, 180)``); each half-link is
        cast along it to the first kerb of its block. Where the line passes the block (a
        corner beside it), the end lies on the line abreast of the block's nearest kerb point
        (the link stays straight; see ``ends_on_kerb``); where the block is not on that side at
        all, and for a crossing without a bearing (NaN, or no column of the default name), the end
        is the block's nearest kerb point. Another name must be a column.
    id_column : str, keyword-only
        Column copied into the links' ``crossing_id`` (default ``crossing_id``; the row index when
        the default column is absent). Another name must be a column.
    max_len_m : float, keyword-only
        Longest half-link searched along the bearing.
    roads : geopandas.GeoDataFrame, optional, keyword-only
        The road model's ``roads`` layer (``edge_id``; ``osm_way_pieces`` / ``osm_way_ids`` and
        ``name`` for the ways and names), reprojected to the blocks' CRS when in another: every
        road line each link crosses is listed (``road_edge_ids``, ...). Without it, the lists hold
        the crossing's own road only and ``n_roads_crossed`` is ``-1``.

    Returns
    -------
    geopandas.GeoDataFrame
        One link per crossing whose ``block_a`` and ``block_b`` are among the blocks (a crossing
        naming another block gets none, with a warning naming the blocks; one with ``-1``, the
        verification's "no block", gets none; one whose ``block_a`` or ``block_b`` is missing, NaN
        in a layer appended from a run without them or no such column, gets none, with a warning
        counting them).
        ``crossing_id``, ``block_a``, ``block_b``, ``road_edge_id`` (the street crossed: the
        crossings' ``road_edge_id``, the ``roads`` layer's ``edge_id``; ``-1`` when the crossings
        have no such column), ``osm_way_id`` and ``road_name`` (the OSM way crossed and its name:
        the crossings'; ``-1`` / ``""`` when they have none), ``crossing_bearing_deg``, ``length_m`` (along
        the line: kerb to kerb when ``ends_on_kerb`` is 2), ``ends_on_kerb`` (0–2: link ends on a
        kerb of their block; the others lie on the walking line beside their block's corner, which
        may be in a carriageway: a cross street at a junction), ``end_a_on_kerb`` /
        ``end_b_on_kerb`` (which ends: the last vertex, at ``block_a``, and the first, at
        ``block_b``), ``road_edge_ids``, ``osm_way_ids``, ``road_names`` (lists: every road line of
        ``roads`` the link meets, in walking order, from ``block_b`` to ``block_a``, with its OSM way
        and name, of the crossing's own road the single fields above; the crossing's own road, when
        among ``roads``, always: where the link does not meet it, a one-block link of a point off
        the carriageway, at the link's point nearest to it; a dual carriageway or a cross
        street at a junction is more than one; road lines meeting within 0.5 m of
        each other along the link, the segments at a node it passes over, are one, the crossing's
        own or else the lowest ``edge_id``; -1 a road line without ``edge_id``, NULL in a layer edited by hand; the GeoPackage holds them as JSON text),
        ``n_roads_crossed`` (their number; ``-1`` without ``roads``, when the lists hold the
        crossing's own road only, none when its ``road_edge_id`` is ``-1``) and a LineString kerb
        of ``block_b`` → centre → kerb of ``block_a``, in the blocks' CRS.

    Raises
    ------
    InputTypeError
        ``crossings`` or ``blocks`` is not a GeoDataFrame.
    CRSError
        The blocks are not in ground metres, or the crossings have no CRS (crossings in
        another CRS are reprojected to the blocks', with a warning).
    OptionError
        ``max_len_m`` not a positive number, a ``bearing_column`` / ``id_column`` other than
        the default that the crossings do not have, or ``roads`` without an ``edge_id`` column.
    """
    crs = require_metric(blocks, "the blocks", geom_types=POLYGONS)
    check_geodataframe(crossings, "the crossings")
    # (names given other than the defaults must be columns: a typo does not fall back silently)
    has_column(crossings, bearing_column, "the crossings", option="bearing_column", default="crossing_bearing_deg")
    has_column(crossings, id_column, "the crossings", option="id_column", default="crossing_id")
    crossings = in_crs_of_blocks(crossings, crs, "the crossings")
    max_len_m = check_number("max_len_m", max_len_m, low=0, low_open=True)
    if roads is not None:
        check_geodataframe(roads, "the roads")
        if "edge_id" not in roads.columns:
            raise OptionError("the roads have no edge_id column; give the road model's roads layer "
                              "(zebra_gis.roads.build_road_model(...).roads, or the roads layer of a run)")
        roads = in_crs_of_blocks(roads, crs, "the roads")
        # read once: each link takes the rows it meets
        table = _Roads(roads)
    by_id = dict(zip(blocks["block_id"].to_numpy(), blocks.geometry.to_numpy(), strict=False))
    rows = []
    unknown: set[int] = set()  # blocks the crossings name that the blocks lack (another run's, a part)
    no_blocks = 0  # crossings whose block_a / block_b is missing (NaN, no column), not -1 "none"
    for idx, r in crossings.iterrows():
        a_or_none, b_or_none = _block(r.get("block_a")), _block(r.get("block_b"))
        if a_or_none is None or b_or_none is None:
            no_blocks += 1
            continue
        a, b = a_or_none, b_or_none
        if a < 0 or b < 0:
            continue
        if a not in by_id or b not in by_id:
            unknown.update(x for x in (a, b) if x not in by_id)
            continue
        p = r.geometry.centroid
        bearing = float(r.get(bearing_column, math.nan))
        ends: list[tuple[float, float]] = []
        kerb: list[bool] = []  # per end (block_a's, then block_b's): on a kerb of its block
        for sign, bid in ((1.0, a), (-1.0, b)):
            hit = None
            if math.isfinite(bearing):
                ux, uy = direction_vector(p.x, p.y, bearing, crs)
                hit = _ray_hit(p, sign * ux, sign * uy, by_id[bid], max_len_m)
                if hit is None:
                    # the walking line passes the block (a corner beside it): the end lies on the
                    # line abreast of the block's nearest kerb point, so the link stays straight
                    # along the bearing; a block behind that side keeps the nearest kerb point
                    qx, qy = shapely.shortest_line(p, by_id[bid]).coords[-1]
                    along = (qx - p.x) * sign * ux + (qy - p.y) * sign * uy
                    if not 0 < along <= max_len_m:
                        # the block's nearest kerb is behind (one block on both kerbs whose
                        # part ahead is a corner beside the line): abreast of its nearest point
                        # ahead, not back to the kerb behind (a link out and back to one point)
                        along = _along_nearest_ahead(p, sign * ux, sign * uy, by_id[bid], max_len_m)
                    if 0 < along <= max_len_m:
                        ends.append((p.x + sign * ux * along, p.y + sign * uy * along))
                        kerb.append(False)
                        continue
            elif ends and bid == a:
                # one block on both kerbs, no bearing: the far kerb lies away from the near one
                dx, dy = p.x - ends[0][0], p.y - ends[0][1]
                norm = math.hypot(dx, dy)
                if norm > 0:
                    hit = _ray_hit(p, dx / norm, dy / norm, by_id[bid], max_len_m)
            if hit is None:
                q = shapely.shortest_line(p, by_id[bid]).coords[-1]
                hit = (float(q[0]), float(q[1]))
            ends.append(hit)
            kerb.append(True)
        # kerb of block_b → centre → kerb of block_a: from the block behind to the one ahead, along the bearing
        line = LineString([ends[1], (p.x, p.y), ends[0]])
        named = (_id(r.get("road_edge_id", -1)), _id(r.get("osm_way_id", -1)), _text(r.get("road_name")))
        if roads is not None:
            edges, way_ids, names = _roads_crossed(line, table, named)
        else:  # not counted: the crossing's own road only
            edges, way_ids, names = ([named[0]], [named[1]], [named[2]]) if named[0] >= 0 else ([], [], [])
        rows.append(
            {
                "crossing_id": r.get(id_column, idx),
                "block_a": a,
                "block_b": b,
                # the street crossed, for a route's instructions ("cross <name>") through the roads layer
                "road_edge_id": _id(r.get("road_edge_id", -1)),
                # the OSM way crossed and its name (the segment may join several ways and names)
                "osm_way_id": _id(r.get("osm_way_id", -1)),
                "road_name": _text(r.get("road_name")),
                "crossing_bearing_deg": bearing,
                "length_m": float(line.length),
                "ends_on_kerb": int(sum(kerb)),
                # which end: the one beside a block's corner may lie in a carriageway (a cross street)
                "end_a_on_kerb": kerb[0],
                "end_b_on_kerb": kerb[1],
                # every road line crossed, in walking order: a dual carriageway, a cross street
                "road_edge_ids": edges,
                "osm_way_ids": way_ids,
                "road_names": names,
                "n_roads_crossed": len(edges) if roads is not None else -1,
                "geometry": line,
            }
        )
    if unknown:
        ids = sorted(unknown)
        log.warning("the crossings name %d block(s) that the blocks do not have (block_id %s): no link for "
                    "them; give the whole blocks layer of the run the crossings come from", len(ids),
                    ", ".join(map(str, ids[:5])) + (", ..." if len(ids) > 5 else ""))
    if no_blocks:
        log.warning("%d of %d crossing(s) have no block_a / block_b (NaN or no such column: a layer appended "
                    "from a run without them, or crossings never verified): no link for them; verify them "
                    "against these blocks first (zebra_gis.verify.verify_location)", no_blocks, len(crossings))
    if not rows:
        return gpd.GeoDataFrame(
            {
                "crossing_id": np.array([], dtype=np.int64),
                "block_a": np.array([], dtype=np.int64),
                "block_b": np.array([], dtype=np.int64),
                "road_edge_id": np.array([], dtype=np.int64),
                "osm_way_id": np.array([], dtype=np.int64),
                "road_name": np.array([], dtype=object),
                "crossing_bearing_deg": np.array([], dtype=float),
                "length_m": np.array([], dtype=float),
                "ends_on_kerb": np.array([], dtype=np.int64),
                "end_a_on_kerb": np.array([], dtype=bool),
                "end_b_on_kerb": np.array([], dtype=bool),
                "road_edge_ids": np.array([], dtype=object),
                "osm_way_ids": np.array([], dtype=object),
                "road_names": np.array([], dtype=object),
                "n_roads_crossed": np.array([], dtype=np.int64),
            },
            geometry=gpd.GeoSeries([], crs=crs),
            crs=crs,
        )
    return gpd.GeoDataFrame(rows, geometry="geometry", crs=crs)


#: The columns :func:`pedestrian_graph` needs of each layer (the others have defaults).
_GRAPH_COLUMNS = {"the blocks": ("block_id",),
                  "the links": ("crossing_id", "block_a", "block_b", "crossing_bearing_deg", "length_m")}


def _usable_rows(blocks: gpd.GeoDataFrame, links: gpd.GeoDataFrame) -> tuple[gpd.GeoDataFrame, gpd.GeoDataFrame]:
    """``blocks`` and ``links`` without the rows a graph cannot hold, with a warning counting them.

    A layer edited by hand (a value cleared in QGIS: NULL, read as NaN / None) gave a raw
    ``ValueError: cannot convert float NaN to integer`` or ``AttributeError: 'NoneType' object has
    no attribute 'wkt'``. A block without ``block_id`` or geometry has no node; a link without
    ``crossing_id``, ``block_a`` or ``block_b`` has no edge (its key or ends are unknown); a link
    without geometry keeps its edge, with ``wkt`` ``""``. A missing column is an
    :class:`OptionError` naming it.
    """
    for what, df in (("the blocks", blocks), ("the links", links)):
        gone = [c for c in _GRAPH_COLUMNS[what] if c not in df.columns]
        if gone:
            raise OptionError(f"{what} have no column {', '.join(map(repr, gone))}; give the {what[4:]} layer of a "
                              "zebra-gis run (crossing_links and blocks of its GeoPackage), not another table")

    def no_id(col: pd.Series) -> np.ndarray:
        return np.array([_block(v) is None for v in col], dtype=bool)

    bad_block = no_id(blocks["block_id"]) | blocks.geometry.isna().to_numpy() | blocks.geometry.is_empty.to_numpy()
    if bad_block.any():
        log.warning("%d of %d block(s) have no block_id or no geometry (NULL: the layer edited by hand): left out of "
                    "the graph; rebuild the blocks (zebra-gis roads) to have them", int(bad_block.sum()), len(blocks))
        blocks = blocks[~bad_block]
    bad_link = no_id(links["crossing_id"]) | no_id(links["block_a"]) | no_id(links["block_b"])
    if bad_link.any():
        ids = [str(_id(v)) for v in links["crossing_id"][bad_link] if _id(v) >= 0][:5]
        log.warning("%d of %d link(s) have no crossing_id, block_a or block_b (NULL: the layer edited by hand%s): no "
                    "edge for them; set the value again or run the detection again", int(bad_link.sum()), len(links),
                    f"; crossing_id {', '.join(ids)}" if ids else "")
        links = links[~bad_link]
    return blocks, links


def pedestrian_graph(blocks: gpd.GeoDataFrame, links: gpd.GeoDataFrame) -> nx.MultiGraph:
    """A networkx graph with one node per block and one edge per crossing link.

    A block-level graph: which block leads to which, through which crossing, and in which
    walking direction. It holds no sidewalks (no distances within a block); join it to a
    sidewalk network by ``block_id`` / ``crossing_id`` for turn-by-turn routing. A crossing
    with one block on both kerbs (a dead end, a street leaving the data) is a self-loop.

    Parameters
    ----------
    blocks : geopandas.GeoDataFrame
        City blocks with ``block_id`` (and ``area_m2``), in a projected CRS.
    links : geopandas.GeoDataFrame
        Links from :func:`links_from_crossings`, in the blocks' CRS.

    Returns
    -------
    networkx.MultiGraph
        Node ids are the ``block_id`` values; node attributes ``x``, ``y`` (the block's
        representative point in the blocks' CRS, the graph's ``crs`` attribute), ``lon``,
        ``lat`` (the same point in degrees, WGS 84), ``area_m2`` and ``at_data_edge`` (the block is
        closed by the edge of the data, so partial; False when the blocks have no such column, and
        where its value is missing, NaN in a layer appended from a run without it, with a warning
        counting those blocks: unknown is read as "not known to be partial", as without the column).
        One edge per link, keyed by
        ``crossing_id``, with ``crossing_id``, ``block_a``, ``block_b`` (walking along
        ``crossing_bearing_deg``, degrees from true north, leads from ``block_b`` to ``block_a``:
        the edge's direction, which an undirected graph's end order does not keep),
        ``road_edge_id`` (the street crossed, the ``roads`` layer's ``edge_id``; ``-1`` none),
        ``osm_way_id``, ``road_name`` (the OSM way crossed and its name; ``-1`` / ``""`` none),
        ``length_m`` (the link's length: kerb to kerb when ``ends_on_kerb`` is 2),
        ``ends_on_kerb`` (2 for links without it, an earlier run's, also where its value is
        missing, NaN in a layer appended from such a run), ``end_a_on_kerb``, ``end_b_on_kerb``
        (booleans; for links without them, an earlier run's, both True when ``ends_on_kerb`` is 2,
        else both False),
        ``road_edge_ids``, ``osm_way_ids``, ``road_names`` (JSON text of the lists: every road line
        crossed, in walking order; for links without them, an earlier run's, the crossing's own
        road only), ``n_roads_crossed`` (``-1``: not counted) and ``wkt`` (the link's LineString,
        in the blocks' CRS like ``x``, ``y``).
        Attributes are typed in the GraphML file (``int``, ``double``): read it with
        ``networkx.read_graphml(path, node_type=int)``; ``osmnx.load_graphml`` expects osmnx's
        own all-string files.

    Raises
    ------
    InputTypeError
        ``blocks`` or ``links`` is not a GeoDataFrame.
    CRSError
        The blocks are not in ground metres, or the links have no CRS (links in another CRS are
        reprojected to the blocks', with a warning).
    OptionError
        A link names a ``block_a`` / ``block_b`` that is not among the blocks (blocks of another
        run, or a part of them): its node would have no position; or a layer lacks a column the
        graph needs (``block_id``; ``crossing_id``, ``block_a``, ``block_b``,
        ``crossing_bearing_deg``, ``length_m``).

    Notes
    -----
    Rows a graph cannot hold, NULLs of a layer edited by hand, are left out with a warning
    counting them: a block without ``block_id`` or geometry, a link without ``crossing_id``,
    ``block_a`` or ``block_b``. A link without geometry keeps its edge, with ``wkt`` ``""``.
    """
    G = nx.MultiGraph()
    crs = require_metric(blocks, "the blocks")
    check_geodataframe(links, "the links")
    links = in_crs_of_blocks(links, crs, "the links")
    G.graph["crs"] = crs.to_string()
    G.graph["description"] = ("zebra_gis pedestrian graph: blocks as nodes, crossings as edges; walking along "
                              "crossing_bearing_deg leads from block_b to block_a")
    blocks, links = _usable_rows(blocks, links)
    # every block a link names must be a node with its position: networkx would add the missing
    # ones bare (no x, y, lon, lat: 24 of 44 nodes with the demo's blocks 0-19 and all its links)
    named = {int(v) for col in ("block_a", "block_b") for v in links[col]} if len(links) else set()
    missing = sorted(named - {int(v) for v in blocks["block_id"]})
    if missing:
        raise OptionError(f"the links name {len(missing)} block(s) that the blocks do not have (block_id "
                          f"{', '.join(map(str, missing[:5]))}{', ...' if len(missing) > 5 else ''}); give the "
                          "whole blocks layer of the run the links come from, or only the links between the "
                          "blocks given")
    to_lonlat = pyproj.Transformer.from_crs(crs, 4326, always_xy=True)
    unknown_edge = 0  # blocks whose at_data_edge is missing (NaN): read as False, with a warning
    for r in blocks.itertuples(index=False):
        edge = _flag(getattr(r, "at_data_edge", False))
        if edge is None:
            unknown_edge += 1
        rp = r.geometry.representative_point()
        lon, lat = to_lonlat.transform(rp.x, rp.y)
        G.add_node(
            int(r.block_id),
            x=float(rp.x),
            y=float(rp.y),
            lon=float(lon),
            lat=float(lat),
            area_m2=float(getattr(r, "area_m2", r.geometry.area)),
            # a block closed by the edge of the data is partial: its kerb there is no street
            # (bool(NaN) is True: a missing value, a layer appended from a run without the column,
            # marked 20 of the demo's 45 blocks partial instead of 4)
            at_data_edge=bool(edge),
        )
    if unknown_edge:
        log.warning("%d of %d block(s) have no at_data_edge (NaN: a layer appended from a run without it): read "
                    "as False, not known to be partial; rebuild the blocks (zebra-gis roads) to know which the "
                    "edge of the data closes", unknown_edge, len(blocks))
    unreadable: list[int] = []  # links whose road lists are there but not lists of one length
    for r in links.itertuples(index=False):
        # missing (NaN: links appended from a run before the column) as without the column: int(NaN) raised
        on_kerb = _id(getattr(r, "ends_on_kerb", 2))
        on_kerb = 2 if on_kerb < 0 else on_kerb
        own = _id(getattr(r, "road_edge_id", -1))
        given = [getattr(r, c, None) for c in ("road_edge_ids", "osm_way_ids", "road_names")]
        edges, way_ids, names = (_listed(v) for v in given)
        if ((edges is None or way_ids is None or names is None or not len(edges) == len(way_ids) == len(names))
                and any(_present(v) for v in given)):
            # a value there but no list (bad JSON, a number: the layer edited by hand) or lists of
            # other lengths: read as an earlier run's, with a warning (it was silent)
            unreadable.append(_id(getattr(r, "crossing_id", -1)))
            edges = None
        if edges is None or way_ids is None or names is None:  # an earlier run's links: their own road only
            edges, way_ids, names = (([own], [_id(getattr(r, "osm_way_id", -1))], [_text(getattr(r, "road_name", ""))])
                                     if own >= 0 else ([], [], []))
            n_crossed = -1
        else:
            n_crossed = _id(getattr(r, "n_roads_crossed", -1))
        crossed = {  # GraphML holds no lists: JSON text, as in the GeoPackage
            "road_edge_ids": [_id(v) for v in edges],
            "osm_way_ids": [_id(v) for v in way_ids],
            "road_names": [_text(v) for v in names],
        }
        G.add_edge(
            int(r.block_b),
            int(r.block_a),
            key=int(r.crossing_id),
            crossing_id=int(r.crossing_id),  # an integer, as in the GeoPackage layers (a join key)
            block_a=int(r.block_a),
            block_b=int(r.block_b),
            road_edge_id=_id(getattr(r, "road_edge_id", -1)),
            osm_way_id=_id(getattr(r, "osm_way_id", -1)),
            road_name=_text(getattr(r, "road_name", "")),
            crossing_bearing_deg=float(r.crossing_bearing_deg),
            length_m=float(r.length_m),
            ends_on_kerb=on_kerb,
            # links of an earlier run lack the per-end flags: both ends on kerbs only when both are
            end_a_on_kerb=_flag(getattr(r, "end_a_on_kerb", None), on_kerb == 2),
            end_b_on_kerb=_flag(getattr(r, "end_b_on_kerb", None), on_kerb == 2),
            **{k: json.dumps(v, ensure_ascii=False) for k, v in crossed.items()},
            n_roads_crossed=n_crossed,
            wkt=r.geometry.wkt if r.geometry is not None else "",
        )
    if unreadable:
        log.warning("%d link(s) have road_edge_ids / osm_way_ids / road_names that are not JSON lists of one length "
                    "(the layer edited by hand; crossing_id %s): read as their own road only (n_roads_crossed -1); "
                    "write them as [118, 119], [4574306, 4574311], [\"Rue A\", \"Rue B\"] or clear all three",
                    len(unreadable), ", ".join(map(str, unreadable[:5])) + (", ..." if len(unreadable) > 5 else ""))
    return G
