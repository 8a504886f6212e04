"""Mapper export: a JOSM-readable OSM XML file proposing the crossings OSM does not have yet.

Only verified crossings whose conflation status is ``new`` are exported. Each becomes a new node
(negative id) inserted into the nearest road way, which is written with ``action="modify"`` and
all of its nodes (JOSM needs a modified way complete). The file carries ``upload="never"`` so JOSM
refuses to upload it as it is: a mapper reviews each proposal against imagery, then copies what
is right into a real changeset. Nothing here talks to the network.

Tags written on each new node::

    highway=crossing
    crossing=uncontrolled        (or traffic_signals: the crossing_control column, from the OSM
                                 crossings around it; none where it is unknown)
    crossing:markings=zebra
    source=zebra_gis
    note=zebra_gis <version> detection: score 0.97, classifier 0.99, bearing 12.3 deg; please review
"""

from __future__ import annotations

import bz2
import gzip
import logging
import math
import os
from dataclasses import dataclass, field
from pathlib import Path
from xml.sax.saxutils import quoteattr

import geopandas as gpd
import numpy as np
import pyproj
import shapely
from shapely.geometry import LineString, Point

from zebra_gis.errors import (
    CRSError,
    EmptyAreaError,
    OSMError,
    exception_summary,
)

log = logging.getLogger(__name__)

__all__ = ["ROAD_CLASSES", "OsmWays", "read_road_ways", "osm_review_xml", "write_osm_review"]

#: Highway values whose ways may receive a crossing node.
ROAD_CLASSES = frozenset(
    {
        "motorway", "trunk", "primary", "secondary", "tertiary", "unclassified", "residential",
        "living_street", "service", "road", "busway",
        "motorway_link", "trunk_link", "primary_link", "secondary_link", "tertiary_link",
    }
)


@dataclass
class OsmWays:
    """Raw road ways of an OSM file with everything needed to write them back unchanged."""

    nodes: dict[int, tuple[float, float, int, dict[str, str]]] = field(default_factory=dict)
    ways: dict[int, tuple[list[int], dict[str, str], int]] = field(default_factory=dict)
    #: The file read (for messages).
    name: str = ""


def read_road_ways(path: str | os.PathLike[str]) -> OsmWays:
    """Read road ways (complete ones only) and their nodes, with versions and tags, via pyosmium.

    Ways of a clipped extract that reference absent nodes cannot be modified safely and are left
    out (a crossing near one goes to the nearest complete way).
    """
    import osmium

    from zebra_gis.osm import check_osm_path

    p = check_osm_path(path)
    out = OsmWays(name=p.name)
    node_all: dict[int, tuple[float, float, int, dict[str, str]]] = {}
    try:
        for obj in osmium.FileProcessor(str(p), osmium.osm.NODE | osmium.osm.WAY):
            if obj.is_node():
                if obj.location.valid():
                    node_all[obj.id] = (
                        obj.location.lon,
                        obj.location.lat,
                        int(obj.version),  # 0: the file has no versions
                        {t.k: t.v for t in obj.tags},
                    )
            elif obj.is_way():
                tags = {t.k: t.v for t in obj.tags}
                if tags.get("highway") in ROAD_CLASSES and tags.get("area") != "yes":
                    out.ways[obj.id] = ([n.ref for n in obj.nodes], tags, int(obj.version))
    except (RuntimeError, OSError, ValueError) as exc:
        raise OSMError(f"cannot read {p.name}: {exception_summary(exc)}; check the OSM file") from None
    complete = {}
    for wid, (refs, tags, ver) in out.ways.items():
        if len(refs) >= 2 and all(r in node_all for r in refs):
            complete[wid] = (refs, tags, ver)
    out.ways = complete
    used = {r for refs, _, _ in complete.values() for r in refs}
    out.nodes = {n: node_all[n] for n in used}
    return out


def _crossing_tags(row, version: str) -> dict[str, str]:
    control = row.get("crossing_control")
    if not isinstance(control, str):  # a GeoPackage written before the column: the junction's signals
        control = "traffic_signals" if bool(row.get("traffic_signals", False)) else "uncontrolled"
    score = row.get("score", math.nan)
    cls = row.get("cls_score", math.nan)
    bearing = row.get("crossing_bearing_deg", math.nan)
    note = (
        f"zebra_gis {version} detection: score {float(score):.2f}, classifier {float(cls):.2f}, "
        f"walking bearing {float(bearing):.1f} deg; please review against imagery"
    )
    tags = {"highway": "crossing"}
    if control in ("traffic_signals", "uncontrolled"):
        tags["crossing"] = control
    else:  # the imagery shows the paint, not the lights
        note += "; at a signalised junction: check for pedestrian signals (crossing=traffic_signals)"
    return tags | {"crossing:markings": "zebra", "source": "zebra_gis", "note": note}


def osm_review_xml(
    crossings: gpd.GeoDataFrame,
    ways: OsmWays,
    *,
    max_dist_m: float = 15.0,
    snap_m: float = 0.3,
) -> tuple[str, dict[str, int]]:
    """Build the JOSM review XML for ``crossings`` (already filtered to verified + new).

    Parameters
    ----------
    crossings : geopandas.GeoDataFrame
        Points (or footprints: the centroid is used) in any CRS with a set CRS.
    ways : OsmWays
        From :func:`read_road_ways`.
    max_dist_m : float, keyword-only
        A crossing farther than this from every road way is skipped (and counted).
    snap_m : float, keyword-only
        When the foot of the crossing on the way is this close to an existing node of the way that
        belongs to that way only and is untagged or already a crossing, that node is tagged instead
        of inserting a new one (its own tags are kept where they differ); a signal, stop or junction
        node gets a new crossing node beside it, 1 m along the way. No new node is put closer than
        1 m to an existing one.

    Returns
    -------
    (xml, stats)
    """
    from zebra_gis import __version__
    from zebra_gis.geo import utm_crs_for

    stats = {"crossings": len(crossings), "nodes_new": 0, "nodes_tagged": 0, "skipped_far": 0, "ways_modified": 0}
    if len(crossings) == 0:
        return _xml({}, {}, {}, set(), set()), stats
    if not ways.ways:
        raise EmptyAreaError("the OSM file has no complete road ways to insert crossings into")
    if crossings.crs is None:
        raise CRSError("the crossings have no CRS; set it (GeoDataFrame.set_crs) before exporting")
    # footprints → their centroid (a few metres across: lon/lat centroids are exact enough)
    pts_ll = gpd.GeoSeries([g if g is None or g.geom_type == "Point" else g.centroid
                            for g in crossings.geometry.to_crs(4326)], crs=4326)
    c = pts_ll.union_all().centroid
    crs = utm_crs_for(c.x, c.y)
    to_xy = pyproj.Transformer.from_crs(4326, crs, always_xy=True)
    to_ll = pyproj.Transformer.from_crs(crs, 4326, always_xy=True)
    node_xy = {n: to_xy.transform(v[0], v[1]) for n, v in ways.nodes.items()}
    seg_way, seg_idx, segs = [], [], []
    for wid, (refs, _tags, _v) in ways.ways.items():
        for k in range(len(refs) - 1):
            a, b = node_xy[refs[k]], node_xy[refs[k + 1]]
            if a != b:
                seg_way.append(wid)
                seg_idx.append(k)
                segs.append(LineString([a, b]))
    tree = shapely.STRtree(segs)
    n_ways: dict[int, int] = {}
    for refs, _tags, _v in ways.ways.values():
        for r in set(refs):
            n_ways[r] = n_ways.get(r, 0) + 1
    inserts: dict[int, list[tuple[int, float, int]]] = {}
    new_nodes: dict[int, tuple[float, float, dict[str, str]]] = {}
    tagged: dict[int, dict[str, str]] = {}
    next_id = -1
    for (_, row), p_ll in zip(crossings.iterrows(), pts_ll, strict=True):
        x, y = to_xy.transform(p_ll.x, p_ll.y)
        p = Point(x, y)
        j = tree.nearest(p)
        seg = segs[j]
        if seg.distance(p) > max_dist_m:
            stats["skipped_far"] += 1
            continue
        t = seg.project(p, normalized=True)
        foot = seg.interpolate(t, normalized=True)
        wid, k = seg_way[j], seg_idx[j]
        refs = ways.ways[wid][0]
        tags = _crossing_tags(row, __version__)
        ends = (refs[k], refs[k + 1])
        d_end = [foot.distance(Point(node_xy[e])) for e in ends]
        near = int(np.argmin(d_end))
        nid = ends[near]
        if d_end[near] < _MIN_GAP_M:
            if d_end[near] <= snap_m and _can_tag(ways.nodes[nid][3], n_ways.get(nid, 0)):
                # the node's own tags win: an existing crossing keeps its crossing=* etc.
                tagged[nid] = {**tags, **tagged.get(nid, {}), **ways.nodes[nid][3]}
                stats["nodes_tagged"] += 1
                continue
            # a new node beside the existing one, not on top of it (JOSM: "duplicated nodes")
            step = min(_MIN_GAP_M, 0.5 * seg.length) / seg.length
            t = step if near == 0 else 1.0 - step
            foot = seg.interpolate(t, normalized=True)
        lon, lat = to_ll.transform(foot.x, foot.y)
        new_nodes[next_id] = (lon, lat, tags)
        inserts.setdefault(wid, []).append((k, t, next_id))
        next_id -= 1
        stats["nodes_new"] += 1
    modified_ways: dict[int, list[int]] = {}
    for wid, ins in inserts.items():
        refs = list(ways.ways[wid][0])
        # insert from the end so indices stay valid; within a segment, by position along it
        for k, _t, nid in sorted(ins, key=lambda e: (e[0], e[1]), reverse=True):
            refs.insert(k + 1, nid)
        modified_ways[wid] = refs
    stats["ways_modified"] = len(modified_ways)
    needed = {r for refs in modified_ways.values() for r in refs if r > 0} | set(tagged)
    unversioned = [f"node {n}" for n in sorted(needed) if ways.nodes[n][2] <= 0]
    unversioned += [f"way {w}" for w in sorted(modified_ways) if ways.ways[w][2] <= 0]
    if unversioned:
        # JOSM refuses an existing object without its version, and a made-up one conflicts on upload
        raise OSMError(
            f"{ways.name or 'the OSM file'} carries no object versions ({unversioned[0]} has none), which a "
            "review file must repeat for the ways it modifies; pass an extract with metadata (osmium keeps "
            "it, Overpass gives it with 'out meta;') as --osm"
        )
    xml = _xml(ways_data=ways, new_nodes=new_nodes, modified_ways=modified_ways, needed=needed, tagged=tagged)
    return xml, stats


#: A new crossing node is put at least this far (m) from an existing node of its way.
_MIN_GAP_M = 1.0


def _can_tag(node_tags: dict[str, str], n_ways: int) -> bool:
    """Whether a crossing may be put on this existing node rather than on a new one.

    Only a node of one way (not a junction) that is untagged or already ``highway=crossing``: a
    traffic signal, stop or give-way node, a barrier and the like keep their tags to themselves.
    """
    return n_ways <= 1 and (not node_tags or node_tags.get("highway") == "crossing")


def _tags_xml(tags: dict[str, str], indent: str = "    ") -> str:
    return "".join(f"{indent}<tag k={quoteattr(k)} v={quoteattr(v)}/>\n" for k, v in sorted(tags.items()))


def _xml(ways_data, new_nodes, modified_ways, needed, tagged) -> str:
    from zebra_gis import __version__

    parts = [
        '<?xml version="1.0" encoding="UTF-8"?>\n',
        f'<osm version="0.6" generator="zebra_gis {__version__}" upload="never">\n',
    ]
    if isinstance(ways_data, OsmWays):
        for nid in sorted(needed):
            lon, lat, ver, tags = ways_data.nodes[nid]
            action = ' action="modify"' if nid in tagged else ""
            t = tagged.get(nid, tags)
            parts.append(f'  <node id="{nid}" version="{ver}"{action} lat="{lat:.8f}" lon="{lon:.8f}"')
            parts.append(">\n" + _tags_xml(t) + "  </node>\n" if t else "/>\n")
    for nid in sorted(new_nodes, reverse=True):
        lon, lat, tags = new_nodes[nid]
        parts.append(f'  <node id="{nid}" action="modify" visible="true" lat="{lat:.8f}" lon="{lon:.8f}">\n')
        parts.append(_tags_xml(tags) + "  </node>\n")
    for wid in sorted(modified_ways):
        _refs, tags, ver = ways_data.ways[wid]
        parts.append(f'  <way id="{wid}" version="{ver}" action="modify" visible="true">\n')
        parts.extend(f'    <nd ref="{r}"/>\n' for r in modified_ways[wid])
        parts.append(_tags_xml(tags) + "  </way>\n")
    parts.append("</osm>\n")
    return "".join(parts)


def write_osm_review(
    gpkg: str | os.PathLike[str],
    out: str | os.PathLike[str],
    *,
    osm: str | os.PathLike[str] | None = None,
    overwrite: bool = False,
    max_dist_m: float = 15.0,
) -> dict[str, int]:
    """Write ``out`` (.osm; .osm.bz2 and .osm.gz compressed) from the ``crossings`` layer of a zebra_gis GeoPackage.

    Parameters
    ----------
    gpkg : path
        A GeoPackage written by ``zebra-gis detect``.
    out : path
        The review file to write (atomically).
    osm : path, optional
        The OSM file the detection ran on; defaults to the ``osm`` input in the GeoPackage's
        ``run_info`` table.
    overwrite : bool, keyword-only
        Replace an existing ``out``.
    max_dist_m : float, keyword-only
        A crossing farther than this (metres) from every road way is skipped (counted in
        ``skipped_far``) instead of being joined to a way.

    Returns
    -------
    dict
        Counts: ``crossings`` exported, ``nodes_new``, ``nodes_tagged``, ``ways_modified``,
        ``skipped_far``.
    """
    from zebra_gis.errors import InputFileNotFoundError

    gpkg = Path(gpkg)
    out = Path(out)
    if not gpkg.exists():
        raise InputFileNotFoundError(f"{gpkg} does not exist; run `zebra-gis detect ... --out {gpkg.name}` first")
    from zebra_gis.export.atomic import check_output_path, write_atomically
    from zebra_gis.export.gpkg import gpkg_layers, read_gpkg_layer

    what = "a zebra-gis detect output (.gpkg)"
    layers = gpkg_layers(gpkg, expected=what)
    if "crossings" not in layers:
        raise OSMError(f"{gpkg.name} has no 'crossings' layer; is it a zebra-gis detect output?")
    if osm is None:
        if "run_info" not in layers:
            raise OSMError(f"{gpkg.name} has no run_info; pass the OSM file with --osm")
        info = read_gpkg_layer(gpkg, "run_info", expected=what)
        kv = dict(zip(info["key"], info["value"], strict=False))
        osm = kv.get("osm")
        if not osm:
            raise OSMError(f"{gpkg.name} does not record its OSM input; pass it with --osm FILE")
        if osm == "RoadModel":
            raise OSMError(f"{gpkg.name} was made from a road model in memory (detect_crossings(osm=RoadModel)), "
                           "not an OSM file; pass the OSM file it came from with --osm FILE")
    # before the layers and the OSM file are read; the review file must be neither of them
    check_output_path(out, overwrite=overwrite, option="the review file", create_parent=True,
                      suffixes=(".osm", ".osm.bz2", ".osm.gz"),
                      inputs=[("the GeoPackage it is made from", gpkg), ("the OSM file of the run", osm)])
    cr = read_gpkg_layer(gpkg, "crossings", expected=what)
    for col in ("verified", "osm_status"):
        if col not in cr.columns:
            raise OSMError(f"the crossings layer of {gpkg.name} has no {col!r} column; is it a zebra-gis detect output?")
    sel = cr[(cr["verified"].astype(bool)) & (cr["osm_status"] == "new")]
    ways = read_road_ways(osm)
    xml, stats = osm_review_xml(sel, ways, max_dist_m=max_dist_m)
    if len(sel) and stats.get("skipped_far", 0) == len(sel):
        raise EmptyAreaError(f"none of the {len(sel)} crossings to export lies within {max_dist_m:g} m of a road of "
                             f"{Path(osm).name}; give the OSM file the detection ran on (--osm)")
    data = xml.encode("utf-8")
    if out.name.lower().endswith(".bz2"):  # compressed as the name says (JOSM and osmium read both)
        data = bz2.compress(data)
    elif out.name.lower().endswith(".gz"):
        data = gzip.compress(data, mtime=0)
    write_atomically(out, lambda t: t.write_bytes(data), fix="choose a writable path")
    log.info("wrote %s: %s", out, stats)
    return stats
