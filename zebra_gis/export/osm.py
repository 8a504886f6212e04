"""Mapper export: a JOSM-readable OSM XML file proposing what OSM does not have yet.

Verified crossings whose conflation status is ``new`` become crossing nodes on the nearest road
way that is not in a tunnel or covered: the node where a footway, path or cycleway meets the road
within 3 m when there is one (it joins the footway; its own tags are kept), else a node of the
way within 0.3 m that is nothing else (no other highway, barrier, railway; not mapped
``crossing=no``), else a new node (negative id) inserted into the way, which is written
with ``action="modify"`` and all of its nodes (JOSM needs a modified way complete). A crossing
whose painted band spans the centre lines of two ways (both carriageways of a dual carriageway)
gets a node on each, where its walking line meets them (a matched one, the crossing node of the
other carriageway its band covers gets the matched node's tags too). None goes on a motorway
(:data:`NO_PEDESTRIAN_CLASSES`), none is proposed where the OSM file given (a fresher extract
than the run's, say) has a crossing node within 5 m (that node is treated as a matched one), and
one beside a node mapped ``crossing=no`` names that node in its ``fixme``. Verified
crossings matched to an OSM crossing node that does not describe its markings get
``crossing:markings=zebra`` added; one tagged as unmarked, or with markings of another kind
(``crossing:markings=lines``, ``dots``...), gets only a ``fixme`` naming the contradiction. A
crossing OSM maps only as a crossing way gets its node on the road, the way's own junction node
where it has one within 3 m (on the other carriageway of a dual carriageway, that carriageway's
crossing way's, whose ``fixme`` names it); a node on no crossing way (a new one, or another
footway's junction) has a ``fixme`` saying to join it to the way. The file carries ``upload="false"``: JOSM asks before uploading it, and a layer it is
merged into asks too. Not ``upload="never"``: JOSM gives the stricter policy of a merged layer to the
layer it is merged into (``DataSetMerger``), so merging a "never" file onto freshly downloaded data,
as the review steps say, blocked the upload of that layer for good. A comment at the file's top says
how to review it: download current data, merge this layer onto it, check each ``fixme`` against
imagery and delete it, and name the imagery in the changeset's ``source``.
Nothing here talks to the network.

Tags written on each proposed crossing::

    highway=crossing
    crossing=uncontrolled        (or traffic_signals: the crossing_control column, inferred from
                                 the OSM crossings around it; none where it is unknown)
    crossing:markings=zebra
    fixme=zebra_gis <version>: zebra markings detected (crossing 12, score 0.97, classifier 0.99,
          walking bearing 12.3 deg); crossing=uncontrolled guessed from nearby OSM crossings;
          check imagery, delete this fixme       (at most 255 characters, the OSM API's limit:
                                                  longer ones take shorter wordings, _SHORTER)
"""

from __future__ import annotations

import bz2
import gzip
import logging
import math
import os
import re
from collections.abc import Callable
from dataclasses import dataclass, field
from functools import partial
from pathlib import Path

import geopandas as gpd
import numpy as np
import pandas as pd
import pyproj
import shapely
from shapely.geometry import LineString, Point

from zebra_gis.conflate import BAND_NODE_M, NEAR_M, under_band, walking_band
from zebra_gis.errors import (
    Cancelled,
    CorruptFileError,
    CRSError,
    EmptyAreaError,
    OSMError,
    exception_summary,
    flag_values,
)
from zebra_gis.geo import utm_crs_of_data
from zebra_gis.osm import xml_attr, xml_text
from zebra_gis.progress import ProgressCallback, check_progress, report, track
from zebra_gis.roads import NOT_A_CROSSING, is_crossing_node

log = logging.getLogger(__name__)

__all__ = ["ROAD_CLASSES", "PATH_CLASSES", "NO_PEDESTRIAN_CLASSES", "MAPPED_M", "MAX_TAG_CHARS", "OsmWays",
           "fit_tag_value", "read_road_ways", "osm_review_xml", "with_own_fixme", "write_osm_review", "review_summary"]

#: Highway values whose ways may receive a crossing node.
ROAD_CLASSES = frozenset(
    {
        "motorway", "trunk", "primary", "secondary", "tertiary", "unclassified", "residential",
        "living_street", "service", "road", "busway",
        "motorway_link", "trunk_link", "primary_link", "secondary_link", "tertiary_link",
    }
)


#: Road classes pedestrians may not use (no at-grade crossing): a crossing whose nearest road way is
#: one of these is skipped (``skipped_motorway``), never put on it, nor on it as a second carriageway.
NO_PEDESTRIAN_CLASSES = frozenset({"motorway", "motorway_link"})

#: A crossing to propose within this distance (m) of a crossing node of the OSM file given is mapped
#: there already (the conflation's ``near_m``): a fresher extract than the run's maps it since.
MAPPED_M = NEAR_M
_GEOD = pyproj.Geod(ellps="WGS84")


#: Highway values of the ways a pedestrian walks to a crossing on: where one meets a road is
#: the node a crossing belongs on.
PATH_CLASSES = frozenset({"footway", "path", "cycleway", "pedestrian", "steps", "bridleway"})


@dataclass
class OsmWays:
    """Raw road ways of an OSM file with everything needed to write them back unchanged.

    ``nodes`` maps an id to ``(lon, lat, version, tags)`` and ``ways`` to ``(node ids, tags,
    version)``; a version of 0 means the file has none (or a placeholder: version 1 at
    1970-01-01, which some tools write). ``nodes`` holds the road ways' nodes and every
    ``highway=crossing`` node.
    """

    nodes: dict[int, tuple[float, float, int, dict[str, str]]] = field(default_factory=dict)
    ways: dict[int, tuple[list[int], dict[str, str], int]] = field(default_factory=dict)
    #: The file read (for messages).
    name: str = ""
    #: Road nodes a footway, path or cycleway also uses.
    path_nodes: set[int] = field(default_factory=set)
    #: Node ids of each crossing way (``footway|cycleway|path=crossing``) of the file: where one
    #: meets a road is its crossing's node.
    crossing_ways: dict[int, list[int]] = field(default_factory=dict)
    #: Road ways in a tunnel or covered (:func:`zebra_gis.osm.hidden_way`): not seen from above, never given a crossing.
    hidden: set[int] = field(default_factory=set)
    #: The newest object timestamp of the file (ISO date), "" when it has none.
    newest: str = ""
    #: The file's node ids run 1, 2, ... N (an extract renumbered by ``osmium renumber``, as some
    #: routing test data is): its ids are not OSM's, so a modification would name other objects.
    renumbered: bool = False
    #: Road ways of the file that reference nodes it lacks (clipped at the extract's edge: never
    #: modified), id to their node ids; :attr:`nodes` holds the nodes of theirs the file has.
    clipped: dict[int, list[int]] = field(default_factory=dict)
    #: Ways of the file marked deleted (``visible="false"``: a history or osmChange-derived file), not read.
    deleted_ways: int = 0


#: OpenStreetMap's first day (2004-08-09, POSIX seconds): an object stamped earlier carries a
#: placeholder timestamp.
_OSM_STARTED = 1_092_009_600.0

#: Fewest nodes for ids 1..N to mark a file as renumbered (:attr:`OsmWays.renumbered`).
RENUMBERED_MIN_NODES = 100

#: OSM objects :func:`read_road_ways` reads between two calls of its progress callback (a chance
#: to cancel: a city extract holds millions).
PROGRESS_EVERY_OBJECTS = 50_000


def read_road_ways(path: str | os.PathLike[str], *, progress: ProgressCallback | None = None) -> OsmWays:
    """Read road ways (complete ones only) and their nodes, with versions and tags, via pyosmium.

    Ways of a clipped extract that reference absent nodes cannot be modified safely: they are kept
    apart (``clipped``), with the nodes of theirs the file has, so that a crossing on one is
    skipped, not put on the next complete road (:func:`osm_review_xml`), and a complete way's node
    they join counts as the junction it is. A version 1 stamped before OSM
    began (2004-08-09; tools write 1970-01-01, at any second of it) is read as no version (a
    placeholder, not the object's history).

    Parameters
    ----------
    path : path
        An OSM file (``.osm``, ``.osm.pbf``...; checked by :func:`zebra_gis.osm.check_osm_path`).
    progress : ProgressCallback, optional, keyword-only
        Called as ``progress(0, 1, "reading the OSM file")`` before the first object and every
        :data:`PROGRESS_EVERY_OBJECTS` objects (the size of the file in objects is not known before
        it is read), and ``progress(1, 1, ...)`` once it is read; returning ``False`` cancels.

    Returns
    -------
    OsmWays
        The complete :data:`ROAD_CLASSES` ways (``area=yes`` left out), their nodes and the file's
        ``highway=crossing`` nodes, with the road nodes a :data:`PATH_CLASSES` way also uses
        (``path_nodes``), the node ids of its crossing ways (``crossing_ways``), the tunnel /
        covered ways (``hidden``), the clipped road ways outside tunnels (``clipped``: node ids,
        their present nodes in ``nodes``) and the newest timestamp.

    Raises
    ------
    OSMError
        The file cannot be read (pyosmium fails on it); and the errors of
        :func:`~zebra_gis.osm.check_osm_path` (a path that is not there, a folder, an unsupported
        format).
    Cancelled
        If ``progress`` returns ``False``.
    """
    import osmium

    from zebra_gis.osm import (
        NewestVersions,
        check_osm_path,
        check_pbf_strings,
        editor_deleted,
        hidden_way,
        osmchange_message,
        osmium_file,
    )

    check_progress(progress)
    what = "reading the OSM file"
    p = check_osm_path(path)
    check_pbf_strings(p)  # (a NUL byte in a string crashes pyosmium's reader)
    out = OsmWays(name=p.name)
    node_all: dict[int, tuple[float, float, int, dict[str, str]]] = {}
    path_ways: dict[int, list[int]] = {}  # (by way: a history file's higher version replaces a lower one)
    newest = 0.0
    # (of an object's versions the highest is read; the ids whose newest version is deleted)
    latest = NewestVersions()
    deleted: set[tuple[str, int]] = set()
    gone = editor_deleted(p)  # (JOSM's action="delete": deleted in the editor, not uploaded)

    def version(obj) -> int:  # 0: the file has no versions, or placeholders
        nonlocal newest
        stamp = obj.timestamp.timestamp() if obj.timestamp is not None else 0.0
        newest = max(newest, stamp)
        # a version 1 from before OSM existed is a placeholder: no timestamp (0) or 1970-01-01,
        # at 00:00:00 or, as the shared Paris extract's 5904 objects, at 00:00:01
        return 0 if stamp < _OSM_STARTED and int(obj.version) <= 1 else int(obj.version)

    report(progress, 0, 1, what)
    try:
        for k, obj in enumerate(osmium.FileProcessor(osmium_file(p), osmium.osm.NODE | osmium.osm.WAY), 1):
            if progress is not None and k % PROGRESS_EVERY_OBJECTS == 0:
                report(progress, 0, 1, what)
            if not isinstance(obj, osmium.osm.Node | osmium.osm.Way):
                continue
            kind = "node" if isinstance(obj, osmium.osm.Node) else "way"
            if (gone and obj.id in gone[kind]) or not latest.read(kind, obj.id, obj.version):
                continue  # (deleted in the editor, or a higher version of it came earlier in the file)
            # deleted (visible="false": a history or osmChange-derived file): skipped
            if not obj.visible:
                deleted.add((kind, obj.id))
                if isinstance(obj, osmium.osm.Node):
                    node_all.pop(obj.id, None)
                else:
                    out.ways.pop(obj.id, None)
                    out.crossing_ways.pop(obj.id, None)
                    path_ways.pop(obj.id, None)
                continue
            if deleted:
                deleted.discard((kind, obj.id))  # (a higher visible version: an undelete)
            if isinstance(obj, osmium.osm.Node):  # (isinstance, not is_node(): it narrows the type)
                if obj.location.valid():
                    node_all[obj.id] = (obj.location.lon, obj.location.lat, version(obj),
                                        {t.k: t.v for t in obj.tags})
                else:
                    node_all.pop(obj.id, None)  # (an earlier version's location)
            elif isinstance(obj, osmium.osm.Way):
                tags = {t.k: t.v for t in obj.tags}
                # a history file's higher version of a way replaces the lower one (a road retagged
                # as a footway is no longer a road)
                out.ways.pop(obj.id, None)
                out.crossing_ways.pop(obj.id, None)
                path_ways.pop(obj.id, None)
                if tags.get("highway") in ROAD_CLASSES and tags.get("area") != "yes":
                    out.ways[obj.id] = ([n.ref for n in obj.nodes], tags, version(obj))
                elif tags.get("highway") in PATH_CLASSES:
                    path_ways[obj.id] = [n.ref for n in obj.nodes]
                    if "crossing" in (tags.get("footway"), tags.get("cycleway"), tags.get("path")):
                        out.crossing_ways[obj.id] = [n.ref for n in obj.nodes]
    except Cancelled:
        raise  # (a RuntimeError too: not "cannot read" the file)
    except (RuntimeError, OSError, ValueError) as exc:
        if "only allowed in OSM change files" in str(exc):  # (libosmium: <delete> etc. inside <osm>)
            raise OSMError(osmchange_message(p.name, inside_osm=True)) from None
        raise OSMError(f"cannot read {p.name}: {exception_summary(exc)}; check the OSM file") from None
    if deleted:
        log.info("%s: skipped %d objects marked deleted (visible=\"false\")", p.name, len(deleted))
    out.deleted_ways = sum(1 for kind, _ in deleted if kind == "way")
    latest.log(p.name, log)
    complete = {}
    for wid, (refs, tags, ver) in out.ways.items():
        if len(refs) >= 2 and all(r in node_all for r in refs):
            complete[wid] = (refs, tags, ver)
        elif not hidden_way(tags):
            # clipped: not to be modified, but its road is there (a crossing on it is not another road's)
            out.clipped[wid] = refs
    out.ways = complete
    # (a hand-made file of a few nodes numbers them 1..N too: only a real extract's size counts)
    out.renumbered = len(node_all) >= RENUMBERED_MIN_NODES and min(node_all) == 1 and max(node_all) == len(node_all)
    out.hidden = {w for w, (_, tags, _) in complete.items() if hidden_way(tags)}
    used = {r for refs, _, _ in complete.values() for r in refs}
    used |= {r for refs in out.clipped.values() for r in refs}
    out.nodes = {n: v for n, v in node_all.items() if n in used or v[3].get("highway") == "crossing"}
    out.path_nodes = used & {r for refs in path_ways.values() for r in refs}
    if out.clipped:
        log.info("%s: %d road ways reference nodes the file lacks (clipped at its edge): not modified, and a "
                 "crossing on one is skipped", p.name, len(out.clipped))
    if newest > 0:
        import datetime as dt

        out.newest = dt.datetime.fromtimestamp(newest, dt.UTC).date().isoformat()
    report(progress, 1, 1, what)
    return out


def _row_text(row) -> str:
    def num(key: str) -> float:
        try:
            return float(row.get(key, math.nan))
        except (TypeError, ValueError):
            return math.nan

    cid = row.get("crossing_id")
    ident = f"crossing {int(cid)}, " if isinstance(cid, int | np.integer) else ""
    source = ", square to the road: no stripes seen" if row.get("orientation_method") == "road" else ""
    return (f"{ident}score {num('score'):.2f}, classifier {num('cls_score'):.2f}, "
            f"walking bearing {num('crossing_bearing_deg'):.1f} deg{source}")


#: JOSM's ``upload`` attribute of the review file: "false" (discouraged: JOSM asks before an upload),
#: not "never" (blocked), which JOSM passes on to the layer the file is merged into, whose upload it
#: then blocks.
_UPLOAD_POLICY = "false"

#: Longest tag value the OSM API accepts (characters); JOSM's validator flags longer ones.
MAX_TAG_CHARS = 255

_CHECK = "check imagery, delete this fixme"


def fit_tag_value(text: str, *, limit: int = MAX_TAG_CHARS) -> str:
    """``text`` cut to ``limit`` characters (the OSM API's), ending in "…" when it was longer.

    Parameters
    ----------
    text : str
        A tag value.
    limit : int, keyword-only
        Most characters (default :data:`MAX_TAG_CHARS`).

    Returns
    -------
    str
    """
    return text if len(text) <= limit else text[: limit - 1].rstrip(" ;,") + "…"


#: Shorter wordings of a fixme's parts, tried in turn (the least telling first) where the whole
#: does not fit in :data:`MAX_TAG_CHARS`: what each note asks of the mapper, the node and way ids
#: it names and the crossing's own description (its id, score, classifier) are kept. A note cut
#: at the end lost its instruction, and the description was cut first: the demo's crossing 71,
#: 13.2 m from crossing node 3924345459, had "zebra markings detected (cros…".
_SHORTER: tuple[tuple[re.Pattern[str], str], ...] = (
    (re.compile(r" guessed from nearby OSM crossings"), " guessed"),
    (re.compile(r"but node (\d+), ([\d.]+) m from the detection, says"), r"but node \1 \2 m off says"),
    (re.compile(r"OSM maps it as crossing way (\d+): this is its node on the road"), r"node of OSM crossing way \1"),
    (re.compile(r"this node is not on OSM's crossing way (\d+): join the two"), r"join it to OSM crossing way \1"),
    (re.compile(r"signalised junction: check for crossing=traffic_signals"), "crossing=traffic_signals?"),
    (re.compile(r"\(move (\d+) here if off the paint\)"), r"(or move \1 here)"),
    (re.compile(r"if the same crossing, delete this node"), "if the same, delete this node"),
    (re.compile(r"walking bearing ([\d.]+) deg"), r"bearing \1"),
    (re.compile(r", square to the road: no stripes seen"), ", no stripes seen"),
    (re.compile(r"classifier "), "cls "),
    # (the crossing tag's value is the node's crossing=*: the note says where it comes from)
    (re.compile(r"crossing=\w+ guessed"), "crossing tag guessed"),
    (re.compile(r"crossing=\w+ as crossing way (\d+) says"), r"crossing tag as way \1 says"),
    (re.compile(r", bearing [\d.]+"), ""),
    (re.compile(r" \(or move \d+ here\)"), ""),
    (re.compile(r", no stripes seen"), ""),
    (re.compile(r", cls [\d.]+"), ""),
)


def _fixme(version: str, what: str, *, then: str = "") -> str:
    """A review fixme within :data:`MAX_TAG_CHARS`: ``zebra_gis <version>: <what>; [<then>; ]check...``.

    Where it is longer, the wordings of :data:`_SHORTER` are tried in turn; where it still is, the
    notes ``then`` are cut ("…"), then ``what`` (the crossing's description, kept whole before
    them); the instruction to delete it is always kept."""
    head, tail = f"zebra_gis {version}: ", f"; {_CHECK}"

    def whole(w: str, t: str) -> str:
        return head + w + (f"; {t}" if t else "") + tail

    text = whole(what, then)
    for pattern, short in _SHORTER:
        if len(text) <= MAX_TAG_CHARS:
            return text
        what, then = pattern.sub(short, what), pattern.sub(short, then)
        text = whole(what, then)
    if len(text) <= MAX_TAG_CHARS:
        return text
    room = MAX_TAG_CHARS - len(head) - len(what) - len(tail) - 2
    if then and room >= 8:  # the notes cut, the description whole
        return head + what + "; " + fit_tag_value(then, limit=room) + tail
    return head + fit_tag_value(what, limit=max(MAX_TAG_CHARS - len(head) - len(tail), 1)) + tail


def with_own_fixme(own: dict[str, str], ours: dict[str, str]) -> dict[str, str]:
    """``own`` (a node's tags) with ``ours`` added, the node's own values kept; a ``fixme`` of its
    own stays first and ours follows after "; ", or, where both do not fit in
    :data:`MAX_TAG_CHARS`, ours goes into ``fixme:zebra_gis`` (neither is cut: the mapper's note is
    theirs, and ours says to delete it after checking).

    Parameters
    ----------
    own : dict of str to str
        The OSM node's tags.
    ours : dict of str to str
        The tags zebra_gis proposes (with its review ``fixme``).

    Returns
    -------
    dict of str to str
    """
    tags = {**ours, **own}
    if "fixme" in own and "fixme" in ours and own["fixme"] != ours["fixme"]:
        both = f"{own['fixme']}; {ours['fixme']}"
        if len(both) <= MAX_TAG_CHARS:
            tags["fixme"] = both
        else:
            tags["fixme:zebra_gis"] = ours["fixme"]
    return tags


def _crossing_tags(row, version: str, *, but: str = "", control: str | None = None, said_by: str = "") -> dict[str, str]:
    if control is None:
        control = row.get("crossing_control")
    if not isinstance(control, str):  # a GeoPackage written before the column: the junction's signals
        control = "traffic_signals" if bool(row.get("traffic_signals", False)) else "uncontrolled"
    tags = {"highway": "crossing"}
    if control in ("traffic_signals", "uncontrolled") or (said_by and control):
        tags["crossing"] = control
        then = f"crossing={control} " + (said_by or "guessed from nearby OSM crossings")
    else:  # the imagery shows the paint, not the lights
        then = "signalised junction: check for crossing=traffic_signals"
    if but:  # a mapper's statement nearby that the zebra contradicts
        then = f"{then}; {but}"
    fixme = _fixme(version, f"zebra markings detected ({_row_text(row)})", then=then)
    return tags | {"crossing:markings": "zebra", "fixme": fixme}


#: ``crossing`` / ``crossing:markings`` values that say there is no paint: a zebra seen there is
#: a contradiction for the mapper to resolve, not a tag to add (``crossing=informal``: a place
#: people cross, neither marked nor designated; :func:`zebra_gis.roads.normalise_crossing` reads it
#: as unmarked).
_UNMARKED = frozenset({"unmarked", "no", "none", "informal"})


#: ``crossing:markings`` values (each ``;``-separated part, before any ``:`` variant) that a zebra
#: seen from above agrees with: ``zebra`` (``zebra:double``, ``zebra:paired``...), ``ladder`` (zebra
#: bars between two lines) and ``yes`` (marked, kind unsaid). Others (``lines``, ``dashes``,
#: ``dots``, ``surface``, ``pictograms``...) describe other paint: a contradiction to flag.
_ZEBRA_LIKE = frozenset({"zebra", "ladder", "yes"})


def _other_paint(markings: str) -> bool:
    """Whether a ``crossing:markings`` value describes paint that is not a zebra (``lines``...)."""
    parts = [v.strip().split(":")[0] for v in markings.split(";") if v.strip()]
    return bool(parts) and not any(v in _ZEBRA_LIKE for v in parts)


def _mark_node(tagged: dict[int, dict[str, str]], stats: dict[str, int], nid: int, node_tags: dict[str, str], row,
               version: str) -> None:
    """Give OSM crossing node ``nid``, which a verified zebra ``row`` is, what :func:`_marking_tags`
    adds (into ``tagged``, once; counted as ``nodes_marked`` or ``nodes_flagged``). The added tags
    hold ``crossing:markings`` only where the node has none, and a ``fixme`` of its own is kept
    beside ours (:func:`with_own_fixme`)."""
    add = _marking_tags(row, node_tags, version)
    if add is not None and nid not in tagged:
        tagged[nid] = with_own_fixme(node_tags, add)
        stats["nodes_marked" if "crossing:markings" in add else "nodes_flagged"] += 1


def _marking_tags(row, node_tags: dict[str, str], version: str) -> dict[str, str] | None:
    """Tags to add to an OSM crossing node a verified zebra was matched to, or None for none."""
    markings = node_tags.get("crossing:markings")
    if node_tags.get("crossing") in _UNMARKED or markings in _UNMARKED or (markings and _other_paint(markings)):
        what = (f"crossing={node_tags['crossing']}" if node_tags.get("crossing") in _UNMARKED
                else f"crossing:markings={markings}")
        return {"fixme": _fixme(version, f"zebra markings detected here ({_row_text(row)})",
                                then=f"but the node says {what}")}
    if markings is not None:
        return None  # described already (zebra, ladder, yes): nothing to add
    return {"crossing:markings": "zebra",
            "fixme": _fixme(version, f"crossing:markings=zebra added, zebra markings detected ({_row_text(row)})")}


def osm_review_xml(
    crossings: gpd.GeoDataFrame,
    ways: OsmWays,
    *,
    mapped: gpd.GeoDataFrame | None = None,
    max_dist_m: float = 15.0,
    snap_m: float = 0.3,
    path_m: float = 3.0,
    mapped_m: float = MAPPED_M,
    mark_mapped: bool = True,
    header: str = "",
    progress: ProgressCallback | None = None,
) -> tuple[str, dict[str, int]]:
    """Build the JOSM review XML for ``crossings`` (already filtered to verified + new).

    Parameters
    ----------
    crossings : geopandas.GeoDataFrame
        Points (or footprints: the centroid is used) in any CRS with a set CRS.
    ways : OsmWays
        From :func:`read_road_ways`.
    mapped : geopandas.GeoDataFrame, optional, keyword-only
        Verified crossings matched to OSM (``osm_match_id``, ``osm_match_type``), with a CRS: each
        matched OSM crossing node within ``mapped_m`` of its detection and without
        ``crossing:markings`` gets ``crossing:markings=zebra``; one tagged unmarked gets a ``fixme``
        only. One matched to a crossing node farther away (by the conflation's bearing rule, up to
        its ``far_m``) is placed as a new crossing is (on the node where its walking line meets
        the road: its own node, for the far half of that crossing), with a ``fixme`` naming that
        node and its distance: if the same crossing, delete the new node (and move the mapped one
        onto the paint if it is off it). It was left out (a crossing 12 m down the carriageway from
        the node it was matched to was dropped).
    max_dist_m : float, keyword-only
        A crossing farther than this from every visible road way is skipped (and counted). One
        nearer to a road way the file clipped (:attr:`OsmWays.clipped`: it references nodes the
        file lacks, and is never modified) than to every complete one is skipped too
        (``skipped_clipped``): it was put on the next complete road, up to ``max_dist_m`` off;
        one within ``mapped_m`` of a crossing node the file maps there is mapped (see
        ``mapped_m``), its node marked as ``mark_mapped`` says (its tags change, no way does).
    snap_m : float, keyword-only
        A crossing whose foot on the way is this close to a node of the way that is nothing else
        (see ``path_m``; not a junction of three or more road segments) goes on that node.
    path_m : float, keyword-only
        A crossing goes on the node where a footway, path or cycleway meets its way within this
        distance of its foot (the footway then leads onto it), unless that node is a road junction,
        carries another ``highway``, a barrier or a railway tag, or is mapped ``crossing=no``.
        Otherwise a new node is inserted, at least 1 m from the way's existing nodes; a crossing
        within ``path_m`` of one already proposed (on any way) is the same crossing (counted in
        ``duplicates``). A new crossing within ``path_m`` of a node mapped ``crossing=no`` /
        ``informal`` is proposed with a ``fixme`` naming that node (the mapper decides which holds).
    mapped_m : float, keyword-only
        A crossing within this distance of a crossing node of ``ways`` (``highway=crossing``, or
        ``crossing=*`` on a signal node) is mapped already and skipped (``skipped_mapped``): the
        run's conflation found none there, so the OSM file given is fresher than the run's; so is
        one whose node would go within ``path_m`` of such a node (where its walking line meets the
        road: the far half of a crossing matched to the crossing way through that node). A
        crossing whose nearest road way is a motorway (:data:`NO_PEDESTRIAN_CLASSES`) is skipped
        (``skipped_motorway``).
    mark_mapped : bool, keyword-only
        A crossing skipped as mapped in ``ways`` gives the crossing node it lies on the tags a
        matched one gets (see ``mapped``: ``crossing:markings=zebra``, or a ``fixme`` where the node
        says unmarked); False: the node is left as it is.
    header : str, keyword-only
        Text of the comment written at the top of the file.
    progress : ProgressCallback, optional, keyword-only
        Called as ``progress(i, len(crossings), "placing the crossings on the roads")`` before
        the first crossing and after each one (with no crossing to place, ``0, 1`` then ``1, 1``:
        the stage is reported all the same); returning ``False`` cancels.

    Returns
    -------
    (xml, stats)
        ``stats``: ``crossings``, ``nodes_new``, ``nodes_tagged`` (existing nodes made crossings),
        ``nodes_marked`` (mapped crossings given ``crossing:markings``), ``nodes_flagged``
        (mapped crossings tagged unmarked, given a ``fixme``), ``duplicates``, ``skipped_far``,
        ``ways_modified``, ``carriageways`` (nodes on a second carriageway under the band of a
        crossing painted over both carriageways of a dual carriageway, counted among the nodes too:
        a new or tagged node on the second way, or, of a matched crossing, the other crossing node
        its band covers, within 1.5 m beside it, marked),
        ``skipped_mapped`` (a crossing node of ``ways`` within ``mapped_m``), ``skipped_motorway``,
        ``mapped_far`` (matched crossings farther than ``mapped_m`` from their OSM node: a match by
        bearing reaches the conflation's ``far_m``; placed as new ones, see ``mapped``, and counted
        in the placing counts too), ``crossing_ways``
        (crossings among ``crossings`` with a ``_crossing_way`` id: OSM maps them only as a crossing
        way, and their node on the road is proposed, with the way's ``crossing`` value from the
        ``osm_crossing`` column unless it is ``unknown``) and
        ``crossing_ways_unmarked`` (such a way tagged unmarked / no / informal: nothing proposed);
        ``skipped_clipped`` (nearest to a road way the OSM file clipped, see ``max_dist_m``).

    Raises
    ------
    OSMError
        An object to write back has no version (an extract without metadata), or the file's node
        ids run 1..N (:attr:`OsmWays.renumbered`: not OpenStreetMap's ids).
    Cancelled
        If ``progress`` returns ``False``.
    """
    from zebra_gis import __version__

    check_progress(progress)
    stats = {"crossings": len(crossings), "nodes_new": 0, "nodes_tagged": 0, "nodes_marked": 0, "nodes_flagged": 0,
             "duplicates": 0, "skipped_far": 0, "ways_modified": 0, "carriageways": 0,
             "skipped_mapped": 0, "skipped_motorway": 0, "mapped_far": 0, "crossing_ways": 0,
             "crossing_ways_unmarked": 0, "skipped_clipped": 0}
    tagged: dict[int, dict[str, str]] = {}
    crossing_ll = _crossing_nodes_ll(ways)
    if mapped is not None and len(mapped):
        if mapped.crs is None:
            raise CRSError("the mapped crossings have no CRS; set it (GeoDataFrame.set_crs) before exporting")
        mapped = mapped.to_crs(4326)
    far: list[int] = []  # rows of mapped matched to a crossing node farther than mapped_m: placed as new
    far_node: list[tuple[int, float]] = []
    for k, row in enumerate([] if mapped is None else (r for _, r in mapped.iterrows())):
        nid = row.get("osm_match_id")
        if row.get("osm_match_type", "node") != "node" or nid is None or int(nid) not in ways.nodes:
            continue
        lon, lat, _, node_tags = ways.nodes[int(nid)]
        g = row.geometry
        if g is not None and not g.is_empty:
            c = g.centroid
            # the matched node itself within mapped_m (a match by bearing reaches 15 m: the
            # detection may be another crossing beside the mapped one)
            d = abs(_GEOD.inv(c.x, c.y, lon, lat)[2])
            if d > mapped_m:
                stats["mapped_far"] += 1
                if is_crossing_node(node_tags):
                    # no silent drop: placed as a new crossing is (on its road where its walking
                    # line meets it: the node itself, where the detection is the far half of
                    # that crossing), its fixme naming the node (a crossing down the road, say)
                    far.append(k)
                    far_node.append((int(nid), d))
                continue
        if not is_crossing_node(node_tags):  # an id shared with a crossing way (an old GeoPackage)
            continue
        _mark_node(tagged, stats, int(nid), node_tags, row, __version__)
        if g is not None and not g.is_empty:
            _mark_band_nodes(tagged, stats, ways, crossing_ll, int(nid), row, g.centroid, __version__)
    new_nodes: dict[int, tuple[float, float, dict[str, str]]] = {}
    inserts: dict[int, list[tuple[int, float, int]]] = {}
    if len(crossings) and crossings.crs is None:
        raise CRSError("the crossings have no CRS; set it (GeoDataFrame.set_crs) before exporting")
    if far and mapped is not None:
        extra = mapped.iloc[far].copy()
        extra["_near_node"] = [n for n, _d in far_node]
        extra["_near_node_m"] = [d for _n, d in far_node]
        crossings = (extra if not len(crossings)
                     else gpd.GeoDataFrame(pd.concat([crossings.to_crs(4326), extra]), crs=4326))
    if len(crossings):
        visible = {w: v for w, v in ways.ways.items() if w not in ways.hidden}
        if not visible and not ways.ways and ways.deleted_ways:
            raise EmptyAreaError(
                f"{ways.name or 'the OSM file'} has no road way that is not marked deleted ({ways.deleted_ways} ways "
                "with visible=\"false\"); give an extract of current OSM data, not of deleted objects")
        if not visible:
            raise EmptyAreaError("the OSM file has no complete road ways (outside tunnels) to insert crossings into")
        _place(crossings, ways, visible, tagged, new_nodes, inserts, stats,
               max_dist_m=max_dist_m, snap_m=snap_m, path_m=path_m, mapped_m=mapped_m, mark_mapped=mark_mapped,
               version=__version__, crossing_ll=crossing_ll, progress=progress)
    else:
        # nothing to place: the stage is still reported (done at once), so that a bar giving each
        # stage its share reaches "writing the review file" in its own share (the QGIS bar took
        # writing for placing, and its text jumped from reading to writing)
        report(progress, 0, 1, _PLACING)
        report(progress, 1, 1, _PLACING)
    modified_ways: dict[int, list[int]] = {}
    for wid, ins in inserts.items():
        refs = list(ways.ways[wid][0])
        # insert from the end so indices stay valid; within a segment, by position along it
        for k, _t, nid in sorted(ins, key=lambda e: (e[0], e[1]), reverse=True):
            refs.insert(k + 1, nid)
        modified_ways[wid] = refs
    stats["ways_modified"] = len(modified_ways)
    needed = {r for refs in modified_ways.values() for r in refs if r > 0} | set(tagged)
    if ways.renumbered and needed:
        # node 1 of such a file is not OSM's node 1: a merge and upload would modify unrelated objects
        raise OSMError(
            f"the node ids of {ways.name or 'the OSM file'} run 1, 2, 3, ... one after another: it was "
            "renumbered (osmium renumber), so its ids are not OpenStreetMap's and a review file would modify "
            "other objects; pass an extract with OSM's own ids and metadata as --osm (osmium extract, "
            "Overpass 'out meta;', JOSM)"
        )
    unversioned = [f"node {n}" for n in sorted(needed) if ways.nodes[n][2] <= 0]
    unversioned += [f"way {w}" for w in sorted(modified_ways) if ways.ways[w][2] <= 0]
    if unversioned:
        # JOSM refuses an existing object without its version, and a made-up one conflicts on upload
        raise OSMError(
            f"{ways.name or 'the OSM file'} carries no object versions ({unversioned[0]} has none, or the "
            "placeholder version 1 stamped before OSM began, 2004-08-09), which a review file must repeat for "
            "the objects it "
            "modifies; pass an extract with metadata (osmium keeps it, Overpass gives it with 'out meta;', "
            "JOSM saves it) as --osm"
        )
    xml = _xml(ways, new_nodes, modified_ways, needed, tagged, header=header)
    return xml, stats


#: The message of :func:`osm_review_xml`'s stage (its progress).
_PLACING = "placing the crossings on the roads"


def _place(crossings, ways, visible, tagged, new_nodes, inserts, stats, *, max_dist_m, snap_m, path_m,
           mapped_m, mark_mapped, version, crossing_ll, progress: ProgressCallback | None = None) -> None:
    """Put each crossing on a node of its road way (see :func:`osm_review_xml`), in place."""
    # footprints → their centroid (a few metres across: lon/lat centroids are exact enough)
    pts_ll = gpd.GeoSeries([g if g is None or g.geom_type == "Point" else g.centroid
                            for g in crossings.geometry.to_crs(4326)], crs=4326)
    # (the centroid of points at lon 179.99 and -179.99 is at lon 0, zone 30 or 31)
    crs = utm_crs_of_data(pts_ll)
    to_xy = pyproj.Transformer.from_crs(4326, crs, always_xy=True)
    to_ll = pyproj.Transformer.from_crs(crs, 4326, always_xy=True)
    node_xy = {n: to_xy.transform(v[0], v[1]) for n, v in ways.nodes.items()}
    seg_way, seg_idx, segs = [], [], []
    for wid, (refs, _tags, _v) in visible.items():
        for k in range(len(refs) - 1):
            a, b = node_xy[refs[k]], node_xy[refs[k + 1]]
            if a != b:
                seg_way.append(wid)
                seg_idx.append(k)
                segs.append(LineString([a, b]))
    tree = shapely.STRtree(segs)
    # the clipped road ways' segments the file has both nodes of: a crossing nearer to one than to
    # every complete way is on a road that cannot be modified, not on the next road along
    clipped_segs = [LineString([node_xy[a], node_xy[b]]) for refs in ways.clipped.values()
                    for a, b in zip(refs[:-1], refs[1:], strict=True)
                    if a in node_xy and b in node_xy and node_xy[a] != node_xy[b]]
    clipped_tree = shapely.STRtree(clipped_segs)
    no_foot = {w for w in visible if visible[w][1].get("highway") in NO_PEDESTRIAN_CLASSES}
    # the OSM file's crossing nodes (mapped since the run when it is fresher), and its nodes that
    # say "no crossing here" (a zebra beside one contradicts it: the fixme says so)
    known = [n for n, v in ways.nodes.items() if is_crossing_node(v[3])]
    known_tree = shapely.STRtree([Point(node_xy[n]) for n in known])
    refused = [n for n, v in ways.nodes.items() if v[3].get("crossing") in NOT_A_CROSSING]
    refused_tree = shapely.STRtree([Point(node_xy[n]) for n in refused])
    neighbours: dict[int, set[int]] = {}  # road segments at each node: 3 or more is a junction
    # (a clipped way's segments count: its junction with a complete way is a junction all the same)
    for refs in [r for r, _tags, _v in ways.ways.values()] + list(ways.clipped.values()):
        for a, b in zip(refs[:-1], refs[1:], strict=True):
            neighbours.setdefault(a, set()).add(b)
            neighbours.setdefault(b, set()).add(a)
    proposed: list[Point] = []  # where crossings are already proposed (on any way: a split road has two)
    crossing_at: dict[int, set[int]] = {}  # the crossing ways through each node
    for cw, cw_refs in ways.crossing_ways.items():
        for n in cw_refs:
            crossing_at.setdefault(n, set()).add(cw)

    def taggable(n: int) -> bool:
        return n not in tagged and _can_tag(ways.nodes[n][3], len(neighbours.get(n, ())))

    next_id = -1

    def put(j: int, foot: Point, tags: dict[str, str],
            off_way: Callable[[int | None], dict[str, str]] | None = None,
            own: frozenset[int] | None = None, prefer: frozenset[int] | None = None) -> None:
        """Put a crossing whose walking line meets road segment ``j`` at ``foot`` on that way;
        with ``own`` (the node ids of the crossing way OSM maps it as) and ``prefer`` (those and
        the nodes of the crossing ways joined to it: the other carriageway's piece of the crossing)
        on a node of ``prefer`` where it meets the road within ``path_m``, and ``off_way(node)``
        instead of ``tags`` on a node not on the way (``None``: a new node)."""
        nonlocal next_id
        seg, wid, k = segs[j], seg_way[j], seg_idx[j]
        refs = ways.ways[wid][0]
        on_path = sorted((foot.distance(Point(node_xy[n])), n) for n in set(refs)
                         if n in ways.path_nodes and taggable(n))
        if prefer:  # the crossing way's own junction first (another footway's may be nearer)
            on_path.sort(key=lambda e: (e[1] not in prefer or e[0] > path_m, e[0], e[1]))
        ends = (refs[k], refs[k + 1])
        d_end = [foot.distance(Point(node_xy[e])) for e in ends]
        near = int(np.argmin(d_end))
        if on_path and on_path[0][0] <= path_m:
            nid = on_path[0][1]
        elif d_end[near] <= snap_m and taggable(ends[near]):
            nid = ends[near]
        else:
            nid = None
        if nid is not None:
            # the node's own tags win: an existing crossing=* or kerb=* stays as it is (a fixme of its
            # own is kept beside ours)
            off = off_way is not None and own is not None and nid not in own
            tagged[nid] = with_own_fixme(ways.nodes[nid][3], off_way(nid) if off and off_way is not None else tags)
            proposed.append(Point(node_xy[nid]))
            stats["nodes_tagged"] += 1
            return
        t = seg.project(foot, normalized=True)
        if d_end[near] < _MIN_GAP_M:
            # a new node beside the existing one, not on top of it (JOSM: "duplicated nodes")
            step = min(_MIN_GAP_M, 0.5 * seg.length) / seg.length
            t = step if near == 0 else 1.0 - step
            foot = seg.interpolate(t, normalized=True)
        lon, lat = to_ll.transform(foot.x, foot.y)
        new_nodes[next_id] = (lon, lat, tags if off_way is None else off_way(None))
        inserts.setdefault(wid, []).append((k, t, next_id))
        proposed.append(foot)
        next_id -= 1
        stats["nodes_new"] += 1

    def mapped_at(q: Point, within: float) -> int | None:
        """The crossing node of the OSM file nearest ``q`` within ``within`` metres, or None."""
        hits = known_tree.query(q, predicate="dwithin", distance=within)
        if not len(hits):
            return None
        return min((known[k] for k in hits), key=lambda n: (q.distance(Point(node_xy[n])), n))

    def as_mapped(row, nid: int, at: Point) -> None:
        """``row`` is OSM's crossing node ``nid``: handled as a matched one, nothing proposed."""
        stats["skipped_mapped"] += 1
        if mark_mapped:
            _mark_node(tagged, stats, nid, ways.nodes[nid][3], row, version)
            _mark_band_nodes(tagged, stats, ways, crossing_ll, nid, row, at, version)
        proposed.append(Point(node_xy[nid]))

    rows = zip(crossings.iterrows(), pts_ll, strict=True)
    for (_, row), p_ll in track(rows, total=len(crossings), progress=progress,
                                message=_PLACING):
        x, y = to_xy.transform(p_ll.x, p_ll.y)
        p = Point(x, y)
        j = tree.nearest(p)
        if clipped_segs and clipped_segs[int(clipped_tree.nearest(p))].distance(p) < segs[j].distance(p):
            # nearest to a road the extract clipped: it was put on the next complete road instead (a
            # crossing of a clipped Aleksanterinkatu became a node of a service way 14.9 m off). A
            # crossing node the file maps there is still marked (its tags change, no way does)
            nid = mapped_at(p, mapped_m)
            if nid is not None:
                as_mapped(row, nid, p_ll)
            else:
                stats["skipped_clipped"] += 1
            continue
        if segs[j].distance(p) > max_dist_m:
            stats["skipped_far"] += 1
            continue
        if seg_way[j] in no_foot:
            stats["skipped_motorway"] += 1  # pedestrians do not cross a motorway at grade
            continue
        nid = mapped_at(p, mapped_m)
        if nid is not None:
            # the OSM file given maps it (mapped since the run): its node is handled as a matched one
            as_mapped(row, nid, p_ll)
            continue
        # where the walking line meets each way it crosses (nearest first); the nearest way's node
        # goes there too when the line meets it, else at the foot of the perpendicular
        meets = {w: m for w, m in _band_meetings(_walking_band(p, row, crs), p, segs, seg_way, tree).items()
                 if w not in no_foot}
        j, foot = meets.pop(seg_way[j], (j, segs[j].interpolate(segs[j].project(p))))
        if any(foot.distance(q) <= path_m for q in proposed):
            stats["duplicates"] += 1  # the other half of a crossing already proposed, or a second view
            continue
        nid = mapped_at(foot, path_m)
        if nid is not None:
            # OSM has a crossing node where this one would go (a detection more than mapped_m from it:
            # the far half of a wide crossing, matched to the crossing way through that node while
            # the near half took the node): not a second crossing node beside it
            as_mapped(row, nid, p_ll)
            continue
        near_no = sorted((foot.distance(Point(node_xy[refused[k]])), refused[k])
                         for k in refused_tree.query(foot, predicate="dwithin", distance=path_m))
        but = (f"but node {near_no[0][1]}, {near_no[0][0]:.1f} m from the detection, says "
               f"crossing={ways.nodes[near_no[0][1]][3]['crossing']}" if near_no else "")
        way_id = row.get("_crossing_way")
        control, said_by, off_way, own, prefer = None, "", None, None, None
        if way_id is not None and not (isinstance(way_id, float) and math.isnan(way_id)):
            said = row.get("osm_crossing")  # (NaN where the GeoPackage has NULL: a string column's missing value)
            said = said.strip().lower() if isinstance(said, str) else ""
            if said in _UNMARKED:
                stats["crossing_ways_unmarked"] += 1  # the mapper says no paint: theirs to resolve on the way
                continue
            if said and said != "unknown":
                # the way's own statement (node and way agree), not a guess from its neighbours
                control, said_by = said, f"as crossing way {int(way_id)} says"
            note = f"OSM maps it as crossing way {int(way_id)}: this is its node on the road"
            own = frozenset(ways.crossing_ways[int(way_id)]) if int(way_id) in ways.crossing_ways else None
            # with the crossing ways joined to it (one per carriageway of a dual carriageway, meeting
            # on the median): the crossing's junctions with the other carriageway
            prefer = None if own is None else own.union(
                *(ways.crossing_ways[w] for n in own for w in crossing_at.get(n, ())))
            # a node not on the way: on another crossing way (the other carriageway's piece of the
            # crossing) it names that way; on none (a new node, another footway's junction) it says
            # to join it to the way
            off_way = partial(_off_way_tags, row, version, but=but, way_id=int(way_id), crossing_at=crossing_at,
                              control=control, said_by=said_by)
            but = f"{but}; {note}" if but else note
            stats["crossing_ways"] += 1
        near_node = row.get("_near_node")
        if near_node is not None and not (isinstance(near_node, float) and math.isnan(near_node)):
            # matched to a crossing node farther than mapped_m (by the bearing rule), and its node on
            # the road is not that one: another crossing, or that one mapped off its paint
            note = (f"crossing node {int(near_node)} {float(row.get('_near_node_m')):.1f} m off: if the same "
                    f"crossing, delete this node (move {int(near_node)} here if off the paint)")
            but = f"{but}; {note}" if but else note
        tags = _crossing_tags(row, version, but=but, control=control, said_by=said_by)
        put(j, foot, tags, off_way, own, prefer)
        # one painted band over both carriageways of a dual carriageway: a node on each (none where
        # OSM has a crossing node already)
        for j2, foot2 in meets.values():
            if not any(foot2.distance(q) <= path_m for q in proposed) and mapped_at(foot2, path_m) is None:
                put(j2, foot2, tags, off_way, own, prefer)
                stats["carriageways"] += 1


def _off_way_tags(row, version: str, nid: int | None, *, but: str, way_id: int,
                  crossing_at: dict[int, set[int]], control: str | None, said_by: str) -> dict[str, str]:
    """Tags of the node ``nid`` (``None``: a new node) that is not on ``row``'s crossing way
    ``way_id``: on another crossing way (``crossing_at``: the crossing ways through each node), the
    other carriageway's piece of the crossing, it names that way as the crossing's; on none it says
    to join it to ``way_id``."""
    others = sorted(crossing_at.get(nid, set()) - {way_id}) if nid is not None else []
    text = (f"OSM maps it as crossing way {others[0]}: this is its node on the road" if others
            else f"this node is not on OSM's crossing way {way_id}: join the two")
    return _crossing_tags(row, version, but=f"{but}; {text}" if but else text, control=control, said_by=said_by)


def _crossing_nodes_ll(ways: OsmWays) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Ids, longitudes and latitudes of the crossing nodes of ``ways`` (:func:`is_crossing_node`)."""
    ids = [n for n, v in ways.nodes.items() if is_crossing_node(v[3])]
    ll = np.array([ways.nodes[n][:2] for n in ids], dtype=float).reshape(-1, 2)
    return np.array(ids, dtype=np.int64), ll[:, 0], ll[:, 1]


def _mark_band_nodes(tagged: dict[int, dict[str, str]], stats: dict[str, int], ways: OsmWays,
                     crossing_ll: tuple[np.ndarray, np.ndarray, np.ndarray], nid: int, row, at: Point,
                     version: str) -> None:
    """Give the other crossing nodes of ``ways`` (``crossing_ll``: :func:`_crossing_nodes_ll`) under
    the painted band of ``row`` (at ``at``, lon/lat, matched to node ``nid``; within
    :data:`~zebra_gis.conflate.BAND_NODE_M` beside its walking line over ``crossing_length_m``) what a matched node gets
    (:func:`_mark_node`; counted in ``carriageways`` too): one band painted over both carriageways
    of a dual carriageway, mapped as a crossing node on each (the other was left unmarked). A node
    on a road way of ``nid`` (the same carriageway) is left alone: beside the matched node there it
    is another crossing, such as a cycle crossing painted next to the zebra."""
    from zebra_gis.geo import utm_crs_for

    try:
        half = float(row.get("crossing_length_m")) / 2 + BAND_NODE_M
    except (TypeError, ValueError):
        return
    ids, lon, lat = crossing_ll
    if not math.isfinite(half) or not len(ids):
        return
    lat_m = 111_320.0
    lon_m = lat_m * max(math.cos(math.radians(at.y)), 0.01)
    box = (np.abs(lat - at.y) * lat_m <= half) & (np.abs(lon - at.x) * lon_m <= half)
    near = [n for n in ids[box].tolist() if n != nid and n not in tagged]
    if near:  # not on the matched node's own carriageway: a node beside it there is another crossing
        # (a cycle crossing painted beside the zebra), the other carriageway is another road way
        same = set()
        for refs, _tags, _v in ways.ways.values():
            if nid in refs:
                same.update(refs)
        near = [n for n in near if n not in same]
    if not near:
        return
    crs = utm_crs_for(at.x, at.y)
    to_xy = pyproj.Transformer.from_crs(4326, crs, always_xy=True)
    band = _walking_band(Point(to_xy.transform(at.x, at.y)), row, crs)
    if band is None:
        return
    for n in sorted(near):
        q = Point(to_xy.transform(*ways.nodes[n][:2]))
        # beside the band, not beyond its ends: the paint does not reach a node past them
        if under_band(band, q):
            before = stats["nodes_marked"] + stats["nodes_flagged"]
            _mark_node(tagged, stats, n, ways.nodes[n][3], row, version)
            stats["carriageways"] += stats["nodes_marked"] + stats["nodes_flagged"] - before


def _walking_band(p: Point, row, crs) -> LineString | None:
    """The crossing's painted band as a line (:func:`zebra_gis.conflate.walking_band`): through
    ``p`` along its walking direction (``crossing_bearing_deg``, true north, turned to ``crs``'s
    grid) over ``crossing_length_m``; None without both columns."""
    return walking_band(p.x, p.y, row.get("crossing_bearing_deg"), row.get("crossing_length_m"), crs)


def _band_meetings(band: LineString | None, p: Point, segs, seg_way, tree) -> dict[int, tuple[int, Point]]:
    """Way id → (segment index, point) where ``band`` meets that way's centre line, at 45° or
    more to it (a diagonal crossing skewed up to 45°; a street running along the crossing beside a
    junction does not count), the
    meeting nearest ``p`` per way, nearest ways first; {} without a band."""
    if band is None:
        return {}
    (bx0, by0), (bx1, by1) = band.coords
    ux, uy = (bx1 - bx0) / band.length, (by1 - by0) / band.length
    best: dict[int, tuple[float, int, Point]] = {}
    for i in tree.query(band, predicate="intersects"):
        (ax, ay), (cx, cy) = segs[i].coords
        sx, sy = cx - ax, cy - ay
        if abs(sx * uy - sy * ux) / math.hypot(sx, sy) < math.sin(math.radians(45.0)):
            continue
        hit = band.intersection(segs[i])
        if hit.geom_type != "Point":
            continue
        wid, d = seg_way[i], hit.distance(p)
        if wid not in best or d < best[wid][0]:
            best[wid] = (d, int(i), hit)
    return {w: (i, hit) for w, (_d, i, hit) in sorted(best.items(), key=lambda e: e[1][0])}


#: A new crossing node is put at least this far (m) from an existing node of its way.
_MIN_GAP_M = 1.0

#: Keys of a node that is something else than a place to cross (it keeps its tags to itself).
_OTHER_USE = ("barrier", "railway", "public_transport", "entrance", "ford")


def _can_tag(node_tags: dict[str, str], n_segments: int) -> bool:
    """Whether a crossing may be put on this existing node rather than on a new one.

    Not a road junction (three or more road segments meet there; two is the middle of a way or
    the point where it is split), no other ``highway`` (a traffic signal, stop or give-way node
    keeps its tags to itself), no barrier, railway, stop or entrance, and not a node mapped as no
    crossing (``crossing=no`` / ``informal``: a mapper's statement, not to be contradicted here).
    """
    return (n_segments <= 2 and node_tags.get("highway", "crossing") == "crossing"
            and node_tags.get("crossing") not in NOT_A_CROSSING
            and not any(k in node_tags for k in _OTHER_USE))


def _tags_xml(tags: dict[str, str], indent: str = "    ") -> str:
    return "".join(f"{indent}<tag k={xml_attr(k)} v={xml_attr(v)}/>\n" for k, v in sorted(tags.items()))


def _xml(ways_data: OsmWays, new_nodes, modified_ways, needed, tagged, *, header: str = "") -> str:
    from zebra_gis import __version__

    parts = [
        '<?xml version="1.0" encoding="UTF-8"?>\n',
        f'<osm version="0.6" generator="zebra_gis {__version__}" upload="{_UPLOAD_POLICY}">\n',
    ]
    if header:  # no "--" in an XML comment: "a---b" -> "a- - -b"
        text = xml_text(header.rstrip())
        while "--" in text:
            text = text.replace("--", "- -")
        parts.append("<!--\n" + text + ("\n" if not text.endswith("-") else " \n") + "-->\n")
    ll = [ways_data.nodes[n][:2] for n in needed] + [v[:2] for v in new_nodes.values()]
    if ll:
        lon, lat = np.asarray(ll, float).T
        lo = np.floor(np.array([lat.min(), lon.min()]) * 1e7) / 1e7  # outwards: every node inside
        hi = np.ceil(np.array([lat.max(), lon.max()]) * 1e7) / 1e7
        parts.append(f'  <bounds minlat="{lo[0]:.7f}" minlon="{lo[1]:.7f}" maxlat="{hi[0]:.7f}" maxlon="{hi[1]:.7f}"/>\n')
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
    mapped: bool = True,
    allow_synthetic: bool = False,
    progress: ProgressCallback | None = None,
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
    mapped : bool, keyword-only
        Also propose ``crossing:markings=zebra`` on the OSM crossing nodes verified crossings
        were matched to (within 5 m) that do not describe their markings.
    allow_synthetic : bool, keyword-only
        Export a run on imagery rendered by ``zebra-gis synth`` (refused by default: its crossings
        are not on the ground; the demo's sample is one).
    progress : ProgressCallback, optional, keyword-only
        ``progress(done, total, message)`` through the stages "reading the OSM file"
        (:func:`read_road_ways`), "placing the crossings on the roads" (:func:`osm_review_xml`;
        reported with nothing to place too, 0 then 1 of 1) and "writing the review file" (0 of 1 before, 1 of 1 once written); returning ``False``
        cancels (raises :class:`~zebra_gis.errors.Cancelled`) before ``out`` is written: no file
        is left, and an existing ``out`` is left as it was. Its answer once the file is written
        is not asked (too late to cancel).

    Returns
    -------
    dict
        Counts (see :func:`osm_review_xml`): ``crossings`` exported, ``nodes_new``,
        ``nodes_tagged``, ``nodes_marked``, ``nodes_flagged``, ``duplicates``, ``ways_modified``,
        ``skipped_far``, ``carriageways`` (nodes on a second carriageway under the band of a
        crossing painted over both, new or marked), ``skipped_mapped`` (a crossing node of the OSM
        file within 5 m: mapped since the run), ``skipped_motorway`` (the nearest road a motorway)
        and ``mapped_far`` (matched crossings farther than 5 m from their node, placed as new ones
        with a ``fixme`` naming it).

    Raises
    ------
    Cancelled
        If ``progress`` returns ``False``.
    """
    from zebra_gis.errors import InputFileNotFoundError
    from zebra_gis.ranges import MAX_DIST_M

    check_progress(progress)
    max_dist_m = MAX_DIST_M.check(max_dist_m)  # (NaN kept every crossing out; the CLI's and QGIS's range)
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
    kv: dict[str, str] = {}
    if "run_info" in layers:
        info = read_gpkg_layer(gpkg, "run_info", expected=what)
        kv = dict(zip(info["key"], info["value"], strict=False))
    synthetic = str(kv.get("imagery_synthetic", "")).lower() in ("true", "1")
    if synthetic and not allow_synthetic:
        raise OSMError(f"the imagery of {gpkg.name} ({Path(str(kv.get('imagery', ''))).name}) was rendered by "
                       "zebra-gis synth: its crossings are not on the ground (the renderer invents some), so they "
                       "must not reach OSM; run detect on real imagery, or pass --allow-synthetic to test the export")
    if osm is None:
        if "run_info" not in layers:
            raise OSMError(f"{gpkg.name} has no run_info; pass the OSM file with --osm")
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
    # (a NULL, read as NaN, was True: an unverified crossing added by hand went to OSM)
    verified = pd.Series(flag_values(cr, "verified", f"the crossings layer of {gpkg.name}"), index=cr.index)
    sel = cr[verified & (cr["osm_status"] == "new")]
    if mapped and "osm_match_type" in cr.columns and "osm_match_id" in cr.columns:
        # a crossing OSM maps only as a crossing way (footway=crossing): its node on the road is
        # proposed too (routers read the node; conflation gave the detection to the node where
        # there is one, so these have none within the conflation's radius)
        on_way = cr[verified & (cr["osm_status"] == "mapped") & (cr["osm_match_type"].astype(str) == "way")].copy()
        if len(on_way):
            on_way["_crossing_way"] = on_way["osm_match_id"].astype(np.int64)
            sel = pd.concat([sel, on_way])
    # (osm_review_xml marks the matched nodes within MAPPED_M of their detection)
    matched = cr[verified & (cr["osm_status"] == "mapped")] if mapped and "osm_match_id" in cr.columns else None
    for part in (sel, matched):
        if part is not None:
            _check_points(gpkg, part)
    ways = read_road_ways(osm, progress=progress)
    header = _header(gpkg, kv, ways, synthetic=synthetic)
    xml, stats = osm_review_xml(sel, ways, mapped=matched, max_dist_m=max_dist_m, mark_mapped=mapped, header=header,
                                progress=progress)
    # (the crossings matched farther than 5 m from their node are placed too: mapped_far)
    if len(sel) and stats.get("skipped_far", 0) >= len(sel) + stats.get("mapped_far", 0):
        raise EmptyAreaError(f"none of the {len(sel)} crossings to export lies within {max_dist_m:g} m of a road of "
                             f"{Path(osm).name}; give the OSM file the detection ran on (--osm)")
    data = xml.encode("utf-8")
    if out.name.lower().endswith(".bz2"):  # compressed as the name says (JOSM and osmium read both)
        data = bz2.compress(data)
    elif out.name.lower().endswith(".gz"):
        data = gzip.compress(data, mtime=0)
    report(progress, 0, 1, "writing the review file")  # the last chance to cancel: nothing written yet
    write_atomically(out, lambda t: t.write_bytes(data), fix="choose a writable path", overwrite=overwrite,
                     option="the review file")
    if progress is not None:
        progress(1, 1, "writing the review file")  # written: its answer cannot undo that
    log.info("wrote %s: %s", out, stats)
    return stats


def _check_points(gpkg: Path, crossings: gpd.GeoDataFrame) -> None:
    """Raise :class:`CorruptFileError` when a crossing to export has no point (a NULL or empty geometry).

    Parameters
    ----------
    gpkg : Path
        The GeoPackage the crossings come from (named in the message).
    crossings : geopandas.GeoDataFrame
        The crossings to export (new ones, and mapped ones to mark).

    Raises
    ------
    CorruptFileError
        If any has a missing or empty geometry: a ``zebra-gis detect`` output has a point for every
        crossing, so the layer was edited or damaged (shapely failed deep inside the export on it).
    """
    geoms = crossings.geometry
    bad = crossings[geoms.isna() | geoms.is_empty]
    if len(bad):
        ids = ", ".join(str(v) for v in (bad["crossing_id"] if "crossing_id" in bad.columns else bad.index)[:5])
        raise CorruptFileError(
            f"the crossings layer of {gpkg.name} has {len(bad)} crossing(s) to export without a point geometry "
            f"(crossing_id {ids}{', ...' if len(bad) > 5 else ''}); the layer was edited or is damaged: draw their "
            "points again or delete those features, or run zebra-gis detect again"
        )


def review_summary(stats: dict[str, int], out: str | os.PathLike[str]) -> str:
    """One line saying what :func:`write_osm_review` wrote into ``out`` (the CLI and QGIS print it).

    Parameters
    ----------
    stats : dict of str to int
        The counts :func:`write_osm_review` returned (``nodes_new``, ``ways_modified``,
        ``nodes_tagged``, ``nodes_marked``, ``nodes_flagged``, ``duplicates``, ``skipped_far``;
        ``carriageways``, ``skipped_mapped``, ``skipped_motorway``, ``crossing_ways``,
        ``crossing_ways_unmarked`` and ``skipped_clipped`` optional).
    out : path
        The review file written, as the line names it.

    Returns
    -------
    str
    """
    return (
        f"{out}: {stats['nodes_new']} new crossing nodes in {stats['ways_modified']} ways, {stats['nodes_tagged']} "
        f"existing nodes made crossings, {stats['nodes_marked']} OSM crossings given crossing:markings=zebra, "
        + (f"{stats['carriageways']} of these nodes (new or marked) on a second carriageway under the band of "
           "a crossing painted over both, " if stats.get("carriageways") else "")
        + f"{stats['nodes_flagged']} tagged unmarked flagged (fixme), {stats['duplicates']} duplicates"
        + (f", {stats['skipped_mapped']} already mapped in the OSM file" if stats.get("skipped_mapped") else "")
        + (f", {stats['skipped_motorway']} on a motorway" if stats.get("skipped_motorway") else "")
        + (f", {stats['mapped_far']} matched farther than {MAPPED_M:g} m from their OSM node placed as new ones "
           "(a fixme names that node)" if stats.get("mapped_far") else "")
        + (f", {stats['crossing_ways']} on crossing ways OSM maps given their node on the road"
           if stats.get("crossing_ways") else "")
        + (f", {stats['crossing_ways_unmarked']} on crossing ways tagged unmarked left alone"
           if stats.get("crossing_ways_unmarked") else "")
        + (f", {stats['skipped_clipped']} on road ways the OSM file clipped skipped (pass an extract of "
           "complete ways)" if stats.get("skipped_clipped") else "")
        + f" and {stats['skipped_far']} far from a road skipped; open it in JOSM and read the comment at its top"
    )


def _header(gpkg: Path, run_info: dict[str, str], ways: OsmWays, *, synthetic: bool) -> str:
    """The comment at the top of a review file: its provenance and how to review and upload it."""
    from zebra_gis import __version__

    imagery = str(run_info.get("imagery") or "")
    attribution = str(run_info.get("attribution") or "")
    named = attribution if attribution and attribution.lower() not in ("none", "nan") else Path(imagery).name
    lines = [
        f"zebra_gis {__version__} review file, from {gpkg.name} (imagery: {named or 'not recorded'}; "
        f"OSM data: {ways.name}{', newest object ' + ways.newest if ways.newest else ''}).",
    ]
    if synthetic:
        lines.append("TEST ONLY: the imagery is a zebra-gis synth render; these crossings are not on the ground.")
    lines += [
        "Proposals, not edits: every new or changed node has a fixme saying what was detected.",
        "1. In JOSM, download the current data of the area and merge this layer onto it (Merge layer),",
        "   so the proposals join today's ways; resolve any conflict in favour of the current data.",
        "2. Check each fixme against current imagery, fix or delete the proposal, then delete the fixme.",
        "3. Upload with changeset tags naming what you used, e.g. source=<the imagery>, and a comment",
        "   (the file is marked upload=false: JOSM asks before uploading it or the layer it was merged into).",
        "Adding many crossings at once is an automated edit or an import: follow the OSM Automated Edits",
        "code of conduct and Import guidelines, and check that the imagery's licence allows tracing for OSM.",
    ]
    return "\n".join(lines)
