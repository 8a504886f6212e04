"""Reading OpenStreetMap data: the only module of zebra_gis that parses OSM files or calls Overpass.

Every OSM format pyosmium reads is accepted (``.osm``, ``.osm.bz2``, ``.osm.gz``, ``.osm.pbf``,
``.pbf``). Files are read with pyosmium into memory, *repaired* (node references to nodes absent
from the file are removed: a way is trimmed to, or split into, its runs of present nodes; a way
left with fewer than two nodes is dropped), optionally clipped to a bounding box (keeping complete
ways: every way with a node inside the box is kept with all of its present nodes), filtered, and
written as a clean temporary OSM XML file that :func:`osmnx.graph_from_xml` /
:func:`osmnx.features_from_xml` read. This lets clipped extracts load, whose ways reference
nodes outside the clip (plain osmnx raises "Some edges missing nodes" on them).

Public entry points:

* :func:`read_osm` -> :class:`OsmData` (read once, then build several things from it);
* :func:`graph_from_file` (drivable street graph, unprojected, EPSG:4326);
* :func:`features_from_file` (any tagged features, e.g. ``{"building": True}``);
* :func:`elements_from_file` (raw tagged nodes/ways with their tags, e.g. crossings);
* :func:`graph_from_bbox` / :func:`graph_from_place` (online, through Overpass, only when asked);
* :func:`clip_osm_file` (write a bbox clip as OSM XML, used to make fixtures and samples).
"""

from __future__ import annotations

import bz2
import gzip
import logging
import math
import os
import re
import tempfile
from collections.abc import Callable, Iterator, Mapping
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, TextIO
from xml.sax.saxutils import quoteattr

import geopandas as gpd
import networkx as nx
import numpy as np
import shapely

from zebra_gis.errors import (
    CorruptFileError,
    EmptyAreaError,
    InputFileNotFoundError,
    OptionError,
    OSMError,
    ServiceError,
    UnsupportedFormatError,
    check_path,
    exception_summary,
)

log = logging.getLogger(__name__)

__all__ = [
    "SUPPORTED_SUFFIXES",
    "BBox",
    "WayFilter",
    "OsmData",
    "check_osm_path",
    "as_bbox",
    "read_osm",
    "drive_filter",
    "drive_service_filter",
    "resolve_way_filter",
    "hidden_way",
    "visible",
    "graph_from_file",
    "features_from_file",
    "elements_from_file",
    "simplify_streets",
    "graph_from_bbox",
    "graph_from_place",
    "clip_osm_file",
    "xml_text",
    "xml_attr",
]

#: File name endings accepted by :func:`read_osm` (case-insensitive).
SUPPORTED_SUFFIXES: tuple[str, ...] = (".osm", ".osm.bz2", ".osm.gz", ".osm.pbf", ".pbf")

#: ``(west, south, east, north)`` in degrees (EPSG:4326).
BBox = tuple[float, float, float, float]
#: A predicate on a way's tags deciding whether the way is part of the street network.
WayFilter = Callable[[Mapping[str, str]], bool]

#: Extra way/node tags osmnx should keep as graph attributes (besides its defaults).
EXTRA_WAY_TAGS: tuple[str, ...] = ("width:carriageway", "width:lanes", "embedded_rails", "railway")

#: Way tags whose change along a street ends a simplified segment (osmnx ``edge_attrs_differ``): a
#: segment's width is then that of each of its ways, not the widest of the ways merged into it (a
#: 2-lane way merged into a 3-lane street was 9 m wide, 12 m with a smaller clip's longer merge)
SEGMENT_TAGS: tuple[str, ...] = ("highway", "width", "width:carriageway", "width:lanes", "lanes")
EXTRA_NODE_TAGS: tuple[str, ...] = ("crossing", "traffic_signals")

# --- network filters (Python versions of osmnx's Overpass filters) ------------------------------

# osmnx's lists, plus ``trail`` (a path; Helsinki's botanic garden has 159 of them)
_DRIVE_HIGHWAY_EXCLUDE = re.compile(
    "abandoned|bridleway|bus_guideway|construction|corridor|cycleway|elevator|escalator|footway|"
    "no|path|pedestrian|planned|platform|proposed|raceway|razed|rest_area|service|services|steps|track|trail"
)
_DRIVE_SERVICE_HIGHWAY_EXCLUDE = re.compile(
    "abandoned|bridleway|bus_guideway|construction|corridor|cycleway|elevator|escalator|footway|"
    "no|path|pedestrian|planned|platform|proposed|raceway|razed|rest_area|services|steps|track|trail"
)
_DRIVE_SERVICE_SERVICE_VALUES = re.compile("emergency_access|parking|parking_aisle|private")


def _common_drive(tags: Mapping[str, str]) -> bool:
    if "highway" not in tags:
        return False
    for key, pattern in (("area", "yes"), ("access", "private"), ("motor_vehicle", "no"), ("motorcar", "no")):
        if key in tags and re.search(pattern, tags[key]):
            return False
    return True


def drive_filter(tags: Mapping[str, str]) -> bool:
    """osmnx's ``network_type="drive"``: public drivable streets, service roads excluded.

    osmnx's Overpass filter's rules (unanchored regular expressions on the values), with two
    differences: ``highway=trail`` is not a street, and a ``service=*`` tag does not exclude a
    street that is not ``highway=service`` (osmnx drops every way tagged ``service=alley``: in
    Paris 49 named residential streets, with about 11 % of its mapped crossings).

    Parameters
    ----------
    tags : Mapping of str to str
        The way's OSM tags.

    Returns
    -------
    bool
        Whether the way is part of the ``drive`` network.
    """
    if not _common_drive(tags):
        return False
    return not _DRIVE_HIGHWAY_EXCLUDE.search(tags["highway"])


def drive_service_filter(tags: Mapping[str, str]) -> bool:
    """osmnx's ``network_type="drive_service"``: like :func:`drive_filter` plus the service roads
    that are not emergency access, parking aisles or private (``service=*`` judged on
    ``highway=service`` ways only, as in :func:`drive_filter`).

    Parameters
    ----------
    tags : Mapping of str to str
        The way's OSM tags.

    Returns
    -------
    bool
        Whether the way is part of the ``drive_service`` network.
    """
    if not _common_drive(tags):
        return False
    if _DRIVE_SERVICE_HIGHWAY_EXCLUDE.search(tags["highway"]):
        return False
    return not (tags["highway"] == "service" and "service" in tags
                and _DRIVE_SERVICE_SERVICE_VALUES.search(tags["service"]))


_OVERPASS_COMMON = '["highway"]["area"!~"yes"]["access"!~"private"]["motor_vehicle"!~"no"]["motorcar"!~"no"]'

#: The filters above as Overpass QL (osmnx ``custom_filter``; a list is a union), so that a graph
#: downloaded for ``network_type`` holds the ways a file's filter keeps.
OVERPASS_FILTERS: dict[str, list[str]] = {
    "drive": [f'{_OVERPASS_COMMON}["highway"!~"{_DRIVE_HIGHWAY_EXCLUDE.pattern}"]'],
    "drive_service": [
        f'{_OVERPASS_COMMON}["highway"!="service"]["highway"!~"{_DRIVE_SERVICE_HIGHWAY_EXCLUDE.pattern}"]',
        f'{_OVERPASS_COMMON}["highway"="service"]["service"!~"{_DRIVE_SERVICE_SERVICE_VALUES.pattern}"]',
    ],
}


def hidden_way(tags: Mapping[str, str]) -> bool:
    """A way out of sight from above: ``tunnel=*`` (yes, building_passage, culvert...) or
    ``covered=*``. Its paint is in no orthophoto. A negative ``layer`` alone is not enough (a
    sunken road or a cutting is open to the sky).

    Parameters
    ----------
    tags : Mapping of str to str
        The way's OSM tags.

    Returns
    -------
    bool
        True when ``tunnel`` or ``covered`` is present with a value other than ``no``.
    """
    return tags.get("tunnel", "no") != "no" or tags.get("covered", "no") != "no"


def visible(way_filter: WayFilter | None, *, name: str | None = None) -> WayFilter:
    """``way_filter`` (None: any way with a ``highway``) without the ways :func:`hidden_way` says are
    out of sight; ``name`` (default the filter's) is what messages call it.

    Parameters
    ----------
    way_filter : WayFilter or None
        Predicate on a way's tags; None keeps every way with a ``highway`` tag.
    name : str, optional, keyword-only
        Name of the filter in messages; default ``way_filter.__name__`` (``"all"`` for None).

    Returns
    -------
    WayFilter
        The combined predicate, its ``__name__`` ``"<name> (tunnels and covered ways left out)"``.
    """
    def keep(tags: Mapping[str, str]) -> bool:
        return (way_filter(tags) if way_filter is not None else "highway" in tags) and not hidden_way(tags)

    keep.__name__ = f"{name or getattr(way_filter, '__name__', 'all')} (tunnels and covered ways left out)"
    return keep


def resolve_way_filter(network: str | WayFilter | None) -> WayFilter | None:
    """Turn ``"drive"``, ``"drive_service"``, ``"all"``/None or a callable into a way predicate.

    Parameters
    ----------
    network : str, WayFilter or None
        ``"drive"`` (:func:`drive_filter`), ``"drive_service"`` (:func:`drive_service_filter`),
        ``"all"`` or None (no filter), or a predicate on way tags (returned as it is).

    Returns
    -------
    WayFilter or None
        The predicate; None for ``"all"`` / None.

    Raises
    ------
    OptionError
        If ``network`` is another string (or any other non-callable).
    """
    if network is None or network == "all":
        return None
    if callable(network):
        return network
    if network == "drive":
        return drive_filter
    if network == "drive_service":
        return drive_service_filter
    raise OptionError(f"unknown network {network!r}; use 'drive', 'drive_service', 'all' or a callable on way tags")


# --- reading -----------------------------------------------------------------------------------


def check_osm_path(path: str | os.PathLike[str]) -> Path:
    """Check that ``path`` exists and has a supported OSM extension; return it as a Path.

    The file's first bytes are also checked against its extension (a ``.osm`` that holds PBF or
    gzip data, or JSON such as an Overpass ``[out:json]`` response, is refused with the fix).

    Parameters
    ----------
    path : str or os.PathLike
        The OSM file (:data:`SUPPORTED_SUFFIXES`, case-insensitive).

    Returns
    -------
    pathlib.Path
        ``path``.

    Raises
    ------
    InputTypeError
        If ``path`` is not a str or os.PathLike.
    InputFileNotFoundError
        If it does not exist or is a folder.
    UnsupportedFormatError
        If its extension is not supported or does not match its content.
    """
    check_path(path, "the OSM file")
    p = Path(path)
    if not p.exists():
        raise InputFileNotFoundError(
            f"OSM file not found: {p}; check the path (formats: {', '.join(SUPPORTED_SUFFIXES)})"
        )
    if p.is_dir():
        raise InputFileNotFoundError(f"{p} is a folder, not an OSM file; give the path of a .osm/.osm.pbf file")
    name = p.name.lower()
    head = _head(p)
    found = _sniff_osm(head)
    if found is None and head.lstrip(b"\xef\xbb\xbf \t\r\n").startswith((b"{", b"[")):
        raise UnsupportedFormatError(
            f"{p.name} holds JSON (an Overpass [out:json] response or GeoJSON), not OSM data; pass --osm overpass "
            "--bbox W,S,E,N to download the area as OSM XML, ask Overpass for [out:xml] with 'out meta;' and save "
            "it as .osm, or export the area as .osm/.osm.pbf"
        )
    if found in ("xml", "bz2", "gz") and _xml_root(p, found) == "osmChange":
        raise UnsupportedFormatError(osmchange_message(p.name))
    if not name.endswith(SUPPORTED_SUFFIXES):
        if found is not None:
            raise UnsupportedFormatError(f"{p.name} holds {_OSM_KINDS[found][0]} by its content; rename it to "
                                         f"{p.name.rsplit('.', 1)[0]}{_OSM_KINDS[found][1]} (the reader goes by the "
                                         "extension)")
        raise UnsupportedFormatError(
            f"unsupported OSM file format: {p.name}; convert it to one of {', '.join(SUPPORTED_SUFFIXES)}"
            " (e.g. with osmium cat)"
        )
    said = next(k for k, (_, sfx) in _OSM_KINDS.items() if name.endswith(sfx) or (k == "pbf" and name.endswith(".pbf")))
    if found is not None and found != said:
        stem = p.name[: -len(_OSM_KINDS[said][1])] if name.endswith(_OSM_KINDS[said][1]) else p.name.rsplit(".", 1)[0]
        raise UnsupportedFormatError(f"{p.name}: its name says {_OSM_KINDS[said][0]} but the file holds "
                                     f"{_OSM_KINDS[found][0]}; rename it to {stem}{_OSM_KINDS[found][1]}")
    return p


#: OSM file kinds: (what the messages call them, the extension they need)
_OSM_KINDS = {"xml": ("OSM XML", ".osm"), "bz2": ("bzip2-compressed data", ".osm.bz2"),
              "gz": ("gzip-compressed data", ".osm.gz"), "pbf": ("OSM PBF data", ".osm.pbf")}


def _head(p: Path) -> bytes:
    """The first 64 bytes of ``p`` (b"" when unreadable), which say what it holds."""
    try:
        with open(p, "rb") as fh:
            return fh.read(64)
    except OSError:
        return b""


def _xml_root(p: Path, kind: str) -> str:
    """The name of the root element of the OSM XML file ``p`` (``kind``: ``"xml"``, ``"bz2"`` or
    ``"gz"``, as :func:`_sniff_osm` found it), from its first 8 KiB; "" when unreadable or not found."""
    opener: Any = {"bz2": bz2.open, "gz": gzip.open}.get(kind, open)
    try:
        with opener(p, "rb") as fh:
            text = fh.read(8192)
    except (OSError, EOFError, ValueError):
        return ""
    # (after the XML declaration, comments, a DOCTYPE and processing instructions)
    text = re.sub(rb"<!--.*?-->|<\?.*?\?>|<!DOCTYPE[^>]*>", b"", text, flags=re.DOTALL)
    m = re.search(rb"<([A-Za-z_][\w.:-]*)", text)
    return m.group(1).decode("ascii", "replace") if m else ""


_ACTION_DELETE = re.compile(rb"""<(node|way|relation)\s[^>]*?\baction\s*=\s*["']delete["'][^>]*>""")
_ID_ATTR = re.compile(rb"""\bid\s*=\s*["'](-?\d+)["']""")
_EDITOR_ROOT = re.compile(rb"""<osm\s[^>]*\bgenerator\s*=\s*["'](?:JOSM|Vespucci)""")
_ACTION_ATTR = re.compile(rb"""\saction\s*=\s*["'](?:modify|delete)["']""")


def editor_deleted(path: str | os.PathLike[str]) -> dict[str, set[int]]:
    """The objects an OSM editor's saved layer marks ``action="delete"``, by kind.

    JOSM (and editors writing its file format, as Vespucci) save a layer's local deletions, not uploaded yet, as the objects with
    ``action="delete"`` (and ``visible="true"``); pyosmium does not read the attribute, so they
    were read as present. The file is searched when its root names JOSM or Vespucci as the
    generator, or its first 8 KiB hold an ``action="modify"`` or ``"delete"`` attribute (other OSM
    XML is not read twice), 16 MiB at a time.

    Parameters
    ----------
    path : str or Path
        An OSM file; other formats than OSM XML (plain, bz2, gzip) give no object.

    Returns
    -------
    dict of str to set of int
        ``{"node": {...}, "way": {...}, "relation": {...}}``; empty when the file is not searched.
    """
    p = Path(path)
    kind = _sniff_osm(_head(p))
    if kind not in ("xml", "bz2", "gz"):
        return {}
    opener: Any = {"bz2": bz2.open, "gz": gzip.open}.get(kind, open)
    out: dict[str, set[int]] = {"node": set(), "way": set(), "relation": set()}
    try:
        with opener(p, "rb") as fh:
            buf = fh.read(8192)
            if not _ACTION_ATTR.search(buf) and not _EDITOR_ROOT.search(buf):
                return {}
            while True:
                chunk = fh.read(1 << 24)
                buf += chunk
                # (every start tag before the last "<" is whole: "<" cannot be in an attribute)
                cut = max(buf.rfind(b"<"), 0) if chunk else len(buf)
                for m in _ACTION_DELETE.finditer(buf, 0, cut):
                    i = _ID_ATTR.search(m.group(0))
                    if i:
                        out[m.group(1).decode()].add(int(i.group(1)))
                if not chunk:
                    break
                buf = buf[cut:]
    except (OSError, EOFError, ValueError):
        return {}  # (the reader reports an unreadable file)
    return out


def osmchange_message(name: str, *, inside_osm: bool = False) -> str:
    """The message refusing an osmChange file (or ``<create>``/``<modify>``/``<delete>`` blocks
    inside ``<osm>``, ``inside_osm``): it names the problem and the fix.

    Parameters
    ----------
    name : str
        The file's name.
    inside_osm : bool, keyword-only
        The blocks are inside an ``<osm>`` root (libosmium: "only allowed in OSM change files").

    Returns
    -------
    str
        One line.
    """
    if inside_osm:
        return (f"{name} holds <create>/<modify>/<delete> blocks inside <osm>, which only an osmChange file has: it "
                "mixes OSM data with edits; give a snapshot extract (.osm, .osm.pbf), or an osmChange file (root "
                "<osmChange>) applied to one with osmium apply-changes")
    return (f"{name} is an osmChange file (<create>/<modify>/<delete>: a diff or a changeset's edits), not a "
            "snapshot of OSM data: it holds the edited objects only, not the roads around them; apply it to an "
            f"extract (osmium apply-changes EXTRACT.osm.pbf {name} -o NEW.osm.pbf) and give NEW.osm.pbf, or give "
            "a snapshot extract (.osm, .osm.pbf)")


def swapped_bbox_hint(bbox: BBox, bounds: BBox) -> str:
    """" (it looks like latitude first: ...)" when ``bbox`` read as S,W,N,E overlaps ``bounds``
    although it does not as W,S,E,N; "" otherwise."""
    w, s, e, n = bbox
    bw, bs, be, bn = bounds
    if w <= be and e >= bw and s <= bn and n >= bs:
        return ""
    if s <= be and n >= bw and w <= bn and e >= bs:
        return f" (it looks like latitude first: W,S,E,N is longitude first, here {s:g},{w:g},{n:g},{e:g})"
    return ""


def _sniff_osm(head: bytes) -> str | None:
    """The kind of OSM file a file's first bytes ``head`` (:func:`_head`) say it is (``"xml"``,
    ``"bz2"``, ``"gz"``, ``"pbf"``), or None when they say nothing (empty, unreadable or another
    format)."""
    if head.startswith(b"BZh"):
        return "bz2"
    if head.startswith(b"\x1f\x8b"):
        return "gz"
    if b"OSMHeader" in head[:32]:
        return "pbf"
    text = head.lstrip(b"\xef\xbb\xbf \t\r\n")
    if text.startswith((b"<?xml", b"<osm")):
        return "xml"
    return None


@dataclass
class OsmData:
    """OSM data read from a file, repaired and (optionally) clipped; EPSG:4326 coordinates.

    Attributes
    ----------
    nodes
        ``{node_id: (lon, lat)}``.
    node_tags
        ``{node_id: {key: value}}`` for tagged nodes only.
    ways
        ``{way_id: (node_ids, tags)}``, every referenced node present in :attr:`nodes`.
        Pieces of split ways after the first get new negative ids (see :attr:`split_from`).
    relations
        ``{relation_id: (members, tags)}``, ``members`` a list of ``(type, ref, role)`` with
        type ``"n"``, ``"w"`` or ``"r"``, members absent from the data removed.
    split_from
        ``{new_way_id: original_way_id}`` for extra pieces of split ways.
    stats
        Counts: ``nodes``, ``ways``, ``relations``, ``ways_trimmed``, ``ways_split``,
        ``ways_dropped``, ``missing_node_refs``, ``source``, ``bbox``...
    cut
        ``{node_id: [tags, ...]}``: the nodes of the data where a way goes on beyond it, with the
        tags of each such way: a way the ``bbox`` clip left out (it shares the node with a kept
        way), or a way of a clipped file whose next node is absent. A street ending at such a node
        is a dead end of the data, not of the streets (see :meth:`graph`).
    """

    nodes: dict[int, tuple[float, float]]
    node_tags: dict[int, dict[str, str]]
    ways: dict[int, tuple[list[int], dict[str, str]]]
    relations: dict[int, tuple[list[tuple[str, int, str]], dict[str, str]]]
    split_from: dict[int, int] = field(default_factory=dict)
    stats: dict[str, Any] = field(default_factory=dict)
    cut: dict[int, list[dict[str, str]]] = field(default_factory=dict)

    # -- building blocks ----------------------------------------------------------------------

    def way_coords(self, way_id: int) -> list[tuple[float, float]]:
        """Coordinates ``[(lon, lat), ...]`` of a way."""
        return [self.nodes[n] for n in self.ways[way_id][0]]

    def bounds(self) -> BBox:
        """``(west, south, east, north)`` of all nodes."""
        if not self.nodes:
            raise EmptyAreaError("the OSM data holds no nodes; use a file (or bbox) that contains data")
        xy = np.array(list(self.nodes.values()))
        return (float(xy[:, 0].min()), float(xy[:, 1].min()), float(xy[:, 0].max()), float(xy[:, 1].max()))

    def write_xml(
        self,
        out: str | os.PathLike[str] | TextIO,
        *,
        way_filter: WayFilter | None = None,
        include_relations: bool = True,
        only_way_nodes: bool = False,
    ) -> int:
        """Write the data (ways passing ``way_filter``) as OSM XML; return the number of ways written.

        ``out`` is a path (``.bz2``/``.gz`` compressed by extension) or an open text stream.
        With a ``way_filter`` or ``only_way_nodes``, only nodes used by the written ways are written
        (and relations are left out when filtering). Objects are written without ``version`` or
        ``timestamp``: the data does not keep them, and a made-up version would pass for the
        object's history (``export-osm`` refuses such a file, asking for one with metadata).
        """
        if isinstance(out, str | os.PathLike):
            name = str(out).lower()
            opener: Any = bz2.open if name.endswith(".bz2") else gzip.open if name.endswith(".gz") else open
            with opener(out, "wt", encoding="utf-8") as fh:
                return self.write_xml(
                    fh, way_filter=way_filter, include_relations=include_relations, only_way_nodes=only_way_nodes
                )
        fh = out
        way_ids = [w for w, (_, tags) in self.ways.items() if way_filter is None or way_filter(tags)]
        if way_filter is not None or only_way_nodes:
            used: set[int] = set()
            for w in way_ids:
                used.update(self.ways[w][0])
            node_ids = sorted(used)
        else:
            node_ids = sorted(self.nodes)
        fh.write('<?xml version="1.0" encoding="UTF-8"?>\n<osm version="0.6" generator="zebra_gis">\n')
        for n in node_ids:
            lon, lat = self.nodes[n]
            tags = self.node_tags.get(n)
            head = f'  <node id="{n}" lat="{lat:.7f}" lon="{lon:.7f}"'
            if tags:
                fh.write(head + ">\n")
                _write_tags(fh, tags)
                fh.write("  </node>\n")
            else:
                fh.write(head + "/>\n")
        for w in sorted(way_ids, key=_id_order):
            refs, tags = self.ways[w]
            fh.write(f'  <way id="{w}">\n')
            for r in refs:
                fh.write(f'    <nd ref="{r}"/>\n')
            _write_tags(fh, tags)
            fh.write("  </way>\n")
        if include_relations and way_filter is None:
            kinds = {"n": "node", "w": "way", "r": "relation"}
            for r, (members, tags) in sorted(self.relations.items()):
                fh.write(f'  <relation id="{r}">\n')
                for t, ref, role in members:
                    fh.write(f'    <member type="{kinds[t]}" ref="{ref}" role={xml_attr(role)}/>\n')
                _write_tags(fh, tags)
                fh.write("  </relation>\n")
        fh.write("</osm>\n")
        return len(way_ids)

    @contextmanager
    def temporary_xml(self, **kwargs: Any) -> Iterator[tuple[Path, int]]:
        """Write :meth:`write_xml` output to a temporary ``.osm`` file; yield ``(path, n_ways)``."""
        fd, name = tempfile.mkstemp(suffix=".osm", prefix="zebra_gis_")
        try:
            with os.fdopen(fd, "w", encoding="utf-8") as fh:
                n = self.write_xml(fh, **kwargs)
            yield Path(name), n
        finally:
            try:
                os.remove(name)
            except OSError:  # pragma: no cover - best effort
                pass

    # -- products -----------------------------------------------------------------------------

    def graph(
        self,
        *,
        network: str | WayFilter | None = "drive",
        simplify: bool = True,
        retain_all: bool = False,
    ) -> nx.MultiDiGraph:
        """The street graph (osmnx MultiDiGraph, EPSG:4326) of the ways passing ``network``."""
        import osmnx as ox

        # None / "all": every highway way (buildings and other ways are no street graph)
        way_filter = resolve_way_filter(network) or _has_highway
        n_ways = sum(1 for _, tags in self.ways.values() if way_filter(tags))
        if n_ways == 0:
            src = self.stats.get("source")
            n_deleted = (self.stats.get("deleted_skipped") or {}).get("way", 0)
            if n_deleted and not any(_has_highway(t) for _, t in self.ways.values()):
                # (not "choose an area" nor "no street extract": its streets are deleted ones)
                raise EmptyAreaError(
                    f"no roads of network {getattr(network, '__name__', network)!r} in {src or 'the data'}: its "
                    f"{n_deleted} ways marked deleted (visible=\"false\": a history or osmChange-derived file) are not "
                    "read; give an extract of current OSM data, not of deleted objects"
                )
            if src and not self.stats.get("bbox") and not any(_has_highway(t) for _, t in self.ways.values()):
                # (not "choose an area": the whole file was read, and it holds no street at all)
                raise EmptyAreaError(
                    f"{src} holds no highway way{_bounds_note(Path(src))}: its {len(self.ways)} ways are other "
                    "features (buildings, land use...), it is no street extract; export the area with its "
                    "highway=* ways"
                )
            raise EmptyAreaError(
                f"no roads of network {getattr(network, '__name__', network)!r} in {self.stats.get('source', 'the data')}"
                f"{_bbox_note(self.stats.get('bbox'))}; choose an area (bbox) that contains streets"
            )
        with _osmnx_tags(), self.temporary_xml(way_filter=way_filter) as (tmp, _):
            try:
                G = ox.graph_from_xml(tmp, simplify=False, retain_all=retain_all)
                if simplify:
                    G = simplify_streets(G)
            except Exception as exc:  # osmnx has many failure types; report them as one
                raise OSMError(
                    f"osmnx could not build a street graph from {self.stats.get('source')}: {exc}; "
                    "check the file (e.g. osmium fileinfo -e) or choose another area"
                ) from exc
        if G.number_of_edges() == 0:
            raise EmptyAreaError(
                f"no street segments in {self.stats.get('source', 'the data')}{_bbox_note(self.stats.get('bbox'))};"
                " choose an area (bbox) that contains streets"
            )
        G.graph["zebra_gis_source"] = str(self.stats.get("source", ""))
        # pieces of split ways carry new negative way ids: remember their original ids
        G.graph["zebra_gis_split_from"] = dict(self.split_from)
        # the nodes of the network's ways where a street of the network goes on beyond the data (the
        # bbox or the extract cut it), {node: (lon, lat)}: graph nodes (a street cut there ends) and
        # nodes simplification removed (a side street cut off a street that goes on)
        on_network = {r for refs, tags in self.ways.values() if way_filter(tags) for r in refs}
        G.graph["zebra_gis_cut_nodes"] = {
            n: self.nodes[n] for n, cut_tags in sorted(self.cut.items())
            if n in on_network and any(way_filter(t) for t in cut_tags)
        }
        log.info("street graph: %d nodes, %d edges from %d ways", len(G), G.number_of_edges(), n_ways)
        return G

    def features(self, tags: dict[str, bool | str | list[str]], *, bbox: BBox | None = None) -> gpd.GeoDataFrame:
        """Features matching osmnx-style ``tags`` (EPSG:4326), columns ``osm_type``, ``osm_id`` + tags."""
        import osmnx as ox
        from osmnx._errors import InsufficientResponseError

        polygon = shapely.box(*bbox) if bbox is not None else None
        with self.temporary_xml() as (tmp, _):
            try:
                gdf = ox.features_from_xml(tmp, tags=tags, polygon=polygon)
            except InsufficientResponseError:
                gdf = gpd.GeoDataFrame({"osm_type": [], "osm_id": []}, geometry=[], crs="EPSG:4326")
                return gdf
            except Exception as exc:
                raise OSMError(
                    f"osmnx could not build features {tags} from {self.stats.get('source')}: {exc}; check the tags"
                ) from exc
        gdf = gdf.reset_index()
        gdf = gdf.rename(columns={"element": "osm_type", "id": "osm_id"})
        if gdf.crs is None:
            gdf = gdf.set_crs("EPSG:4326")
        return gdf

    def elements(
        self,
        *,
        node_filter: Callable[[Mapping[str, str]], bool] | None = None,
        way_filter: Callable[[Mapping[str, str]], bool] | None = None,
    ) -> gpd.GeoDataFrame:
        """Tagged nodes (Points) and ways (LineStrings) passing the filters, EPSG:4326.

        Columns: ``osm_type`` ("node"|"way"), ``osm_id`` (int), ``tags`` (dict), geometry.
        A filter left as None selects nothing of that type.
        """
        rows_type: list[str] = []
        rows_id: list[int] = []
        rows_tags: list[dict[str, str]] = []
        geoms: list[Any] = []
        if node_filter is not None:
            for n, tags in self.node_tags.items():
                if node_filter(tags):
                    rows_type.append("node")
                    rows_id.append(n)
                    rows_tags.append(dict(tags))
                    geoms.append(shapely.Point(self.nodes[n]))
        if way_filter is not None:
            for w, (refs, tags) in self.ways.items():
                if way_filter(tags):
                    rows_type.append("way")
                    rows_id.append(self.split_from.get(w, w))
                    rows_tags.append(dict(tags))
                    geoms.append(shapely.LineString([self.nodes[r] for r in refs]))
        return gpd.GeoDataFrame(
            {"osm_type": rows_type, "osm_id": np.array(rows_id, dtype="int64"), "tags": rows_tags},
            geometry=geoms,
            crs="EPSG:4326",
        )


def _id_order(i: int) -> tuple[int, int]:
    return (0, i) if i >= 0 else (1, -i)


def _bbox_note(bbox: Any) -> str:
    return f" inside bbox {tuple(round(v, 6) for v in bbox)}" if bbox else ""


#: Characters XML 1.0 forbids (C0 controls but tab, LF and CR; lone surrogates; U+FFFE/FFFF).
_XML_FORBIDDEN = re.compile("[^\t\n\r\x20-\ud7ff\ue000-\ufffd\U00010000-\U0010ffff]")


def xml_text(value: str) -> str:
    """``value`` with every character XML 1.0 forbids replaced by U+FFFD (a control character in
    a tag of a ``.pbf``, a GeoTIFF's copyright text): written as is, the XML is not well formed.

    Parameters
    ----------
    value : str
        Any text.

    Returns
    -------
    str
        The text, safe to escape into an XML attribute or comment.
    """
    return _XML_FORBIDDEN.sub("\ufffd", value)


def xml_attr(value: str) -> str:
    """``value`` as a quoted, escaped XML attribute value (:func:`xml_text`, then ``quoteattr``).

    Parameters
    ----------
    value : str
        Any text.

    Returns
    -------
    str
        The attribute value with its quotes, e.g. ``'"a &amp; b"'``.
    """
    return quoteattr(xml_text(value))


def _write_tags(fh: TextIO, tags: Mapping[str, str]) -> None:
    for k, v in tags.items():
        fh.write(f"    <tag k={xml_attr(k)} v={xml_attr(v)}/>\n")


@contextmanager
def _osmnx_tags() -> Iterator[None]:
    """Temporarily make osmnx keep the extra tags zebra_gis uses."""
    import osmnx as ox

    old_w, old_n = list(ox.settings.useful_tags_way), list(ox.settings.useful_tags_node)
    ox.settings.useful_tags_way = old_w + [t for t in EXTRA_WAY_TAGS if t not in old_w]
    ox.settings.useful_tags_node = old_n + [t for t in EXTRA_NODE_TAGS if t not in old_n]
    try:
        yield
    finally:
        ox.settings.useful_tags_way, ox.settings.useful_tags_node = old_w, old_n


def _bounds_note(path: Path) -> str:
    """" (its header's bounds W,S,E,N hold none)" when the file declares a bounding box; "" else."""
    import osmium

    try:
        reader = osmium.io.Reader(osmium_file(path), osmium.osm.osm_entity_bits.NOTHING)
        try:
            box = reader.header().box()
        finally:
            reader.close()
        if not box.valid():
            return ""
        bl, tr = box.bottom_left, box.top_right
        return f" (its header's bounds {bl.lon:g},{bl.lat:g},{tr.lon:g},{tr.lat:g} hold none)"
    except Exception:  # an unreadable header says nothing more than the message already does
        return ""


def _varint(buf: bytes, i: int) -> tuple[int, int]:
    """The protobuf varint at ``buf[i]`` and the index after it."""
    value = shift = 0
    while True:
        b = buf[i]
        i += 1
        value |= (b & 0x7F) << shift
        shift += 7
        if b < 0x80:
            return value, i


def _pb_fields(buf: bytes) -> Iterator[tuple[int, int, Any]]:
    """``(field, wire type, value)`` of a protobuf message: an int, or for wire type 2 the bytes."""
    i = 0
    value: int | bytes | None
    while i < len(buf):
        key, i = _varint(buf, i)
        wire = key & 7
        if wire == 0:
            value, i = _varint(buf, i)
        elif wire == 2:
            n, i = _varint(buf, i)
            value, i = buf[i:i + n], i + n
        elif wire in (1, 5):
            value, i = None, i + (8 if wire == 1 else 4)
        else:
            raise ValueError(f"protobuf wire type {wire}")
        yield key >> 3, wire, value


def pbf_nul_string_block(path: str | os.PathLike[str]) -> int | None:
    """The number (from 1) of the first data block of a PBF file whose string table holds a string
    with a NUL byte, else None.

    pyosmium crashes the Python process (a segmentation fault, no exception) when it reads the tags
    of an object using such a string: a single zero byte in a tag of an uncompressed file, or a
    crafted but well-formed (checksummed) zlib file. Blobs compressed otherwise than zlib, lzma or
    not at all, and files not parsed here (truncated, corrupt), give None: pyosmium reports those.

    Parameters
    ----------
    path : str or Path
        The ``.osm.pbf`` file.

    Returns
    -------
    int or None
        The block's number in the file (the header block is not counted), or None.
    """
    import lzma
    import struct
    import zlib

    block = 0
    try:
        with open(path, "rb") as f:
            while True:
                head = f.read(4)
                if len(head) < 4:
                    return None
                n = struct.unpack(">I", head)[0]
                if n > 64 * 1024:  # over the format's BlobHeader limit: pyosmium refuses it (a read of
                    return None    # up to 4 GiB would be allocated first: a MemoryError under a limit)
                header = f.read(n)
                kind, size = b"", 0
                for fld, wire, value in _pb_fields(header):
                    if fld == 1 and wire == 2:
                        kind = value
                    elif fld == 3 and wire == 0:
                        size = value
                if size > 64 * 1024 * 1024:  # over the format's limit: pyosmium refuses it
                    return None
                blob = f.read(size)
                if kind != b"OSMData":
                    continue
                block += 1
                data = None
                for fld, wire, value in _pb_fields(blob):
                    if wire != 2:
                        continue
                    if fld == 1:
                        data = value
                    elif fld == 3:  # (at most the format's 32 MiB of a block: no decompression bomb)
                        data = zlib.decompressobj().decompress(value, 64 * 1024 * 1024)
                    elif fld == 4:
                        data = lzma.LZMADecompressor().decompress(value, max_length=64 * 1024 * 1024)
                if data is None:
                    continue
                for fld, wire, table in _pb_fields(data):
                    if fld != 1 or wire != 2:
                        continue
                    # fast path: the first string is the empty one (0a 00); any other zero byte is
                    # an empty string's length or a NUL inside a string: then look string by string
                    if table.find(b"\x00", 2) >= 0 and any(
                            b"\x00" in v for f2, w2, v in _pb_fields(table) if f2 == 1 and w2 == 2):
                        return block
                    break
    except (OSError, ValueError, IndexError, struct.error, zlib.error, lzma.LZMAError):
        return None


def osmium_file(path: str | os.PathLike[str]) -> Any:
    """An ``osmium.io.File`` of ``path`` whose format is taken from its name, case-insensitively.

    pyosmium goes by the extension and knows lower-case ones only: ``CITY.OSM.PBF`` (a Windows
    download, a camera-style upper-case name) failed with "Could not detect file format", reported
    as a corrupt file, although :func:`check_osm_path` accepts it.

    Parameters
    ----------
    path : str or Path
        An OSM file whose name ends with one of :data:`SUPPORTED_SUFFIXES` (any case).

    Returns
    -------
    osmium.io.File
        For ``osmium.FileProcessor`` and ``osmium.io.Reader``; the format is the one pyosmium would
        read from the lower-case name (``pbf``, ``osm.bz2``, ``osm.gz``, ``osm``), or its own
        detection for another name.
    """
    import osmium

    name = Path(path).name.lower()
    fmt = next((f for sfx, f in ((".pbf", "pbf"), (".osm.bz2", "osm.bz2"), (".osm.gz", "osm.gz"), (".osm", "osm"))
                if name.endswith(sfx)), "")
    return osmium.io.File(str(path), fmt)


def check_pbf_strings(path: str | os.PathLike[str]) -> None:
    """Refuse a ``.pbf`` file that would crash pyosmium (see :func:`pbf_nul_string_block`).

    Parameters
    ----------
    path : str or Path
        The OSM file; other formats than ``.pbf`` are not looked at.

    Raises
    ------
    CorruptFileError
        A data block's string table holds a string with a NUL byte.
    """
    path = Path(path)
    if not path.name.lower().endswith(".pbf"):
        return
    bad = pbf_nul_string_block(path)
    if bad is not None:
        raise CorruptFileError(
            f"cannot parse OSM file {path.name}: data block {bad} holds a tag string with a NUL byte, which "
            "no OSM data has (it would crash the reader); the file is corrupt or not made by an OSM tool, "
            "download or export it again"
        )


class NewestVersions:
    """Which of an object's versions in an OSM file to read: the one with the highest ``version``.

    A history file (or one derived from an osmChange) holds several versions of an object. OSM's
    tools write them in version order, but a merged or hand-made file need not: a deleted version 2
    listed before a visible version 1 brought the object back when the last one read won.
    :meth:`read` says whether a version is to be read: not when a higher version of the same
    object came earlier in the file. Versions that are absent (0: the file has none) or equal are
    taken in the file's order, the later one winning.

    An object listed again with the same version (a file concatenated from overlapping extracts,
    or edited by hand) is read from its later copy too, and counted in :attr:`repeated`.

    Attributes
    ----------
    older : int
        Versions passed over: a higher version of their object came earlier in the file.
    repeated : int
        Copies of an object listed again with the version already read (the later copy is read).
    first_repeated : str
        The first of them, as ``"node 12"`` ("" when none).
    """

    def __init__(self) -> None:
        self._top: dict[str, dict[int, int]] = {"node": {}, "way": {}, "relation": {}}
        self.older = 0
        self.repeated = 0
        self.first_repeated = ""

    def read(self, kind: str, oid: int, version: int) -> bool:
        """Whether this version of an object is to be read (it replaces what was read of it).

        Parameters
        ----------
        kind : str
            ``"node"``, ``"way"`` or ``"relation"``.
        oid : int
            The object's id.
        version : int
            Its ``version`` attribute (0: none).

        Returns
        -------
        bool
            False when a higher version of the object was read already (the version is counted in
            :attr:`older`), True otherwise.
        """
        if version <= 0:  # (no version: the file's order)
            return True
        top = self._top[kind]
        prev = top.get(oid, 0)
        if version < prev:
            self.older += 1
            return False
        if version == prev:
            self.repeated += 1
            self.first_repeated = self.first_repeated or f"{kind} {oid}"
        top[oid] = version
        return True

    def log(self, name: str, logger: logging.Logger) -> None:
        """Log how many versions were passed over (INFO) and copies listed again (WARNING), if any.

        Parameters
        ----------
        name : str
            The file's name, for the message.
        logger : logging.Logger
            Where the messages go.
        """
        if self.older:
            logger.info("%s: %d versions of objects listed after a higher version of them were passed over (the "
                        "highest version wins, not the last one in the file)", name, self.older)
        if self.repeated:
            logger.warning("%s: %d objects are listed again with the same version (%s first); the later copy is "
                           "read. The file was concatenated from overlapping extracts or edited by hand: merge "
                           "extracts with osmium merge, or export the area again", name, self.repeated,
                           self.first_repeated)


def _parse_raw(path: Path, *, skipped: dict[str, int] | None = None,
               editor_skipped: dict[str, int] | None = None) -> tuple[dict, dict, dict, dict]:
    """Read every node/way/relation with pyosmium (no repair), without deleted ones.

    Of an object's versions, the one with the highest ``version`` is read (:class:`NewestVersions`;
    the file's order where versions are absent or equal). An object whose newest version has
    ``visible="false"`` (a history file, one derived from an osmChange; PBF: the ``visible`` flag of
    ``Info`` / ``DenseInfo``) is deleted from OSM and skipped, as pyosmium handlers do
    (``if not o.visible``); osmnx's XML reader does not look at the flag and would read a deleted
    road. An object an editor's saved layer marks ``action="delete"`` (:func:`editor_deleted`) is
    skipped too. ``skipped``, when given, receives their counts by kind (``node``, ``way``,
    ``relation``), as ``older_versions`` the versions passed over for a higher one, as ``repeated``
    the objects listed again with the same version; ``editor_skipped`` the counts by kind of the
    objects marked ``action="delete"``.
    """
    import osmium

    check_pbf_strings(path)
    nodes: dict[int, tuple[float, float]] = {}
    node_tags: dict[int, dict[str, str]] = {}
    ways: dict[int, tuple[list[int], dict[str, str]]] = {}
    relations: dict[int, tuple[list[tuple[str, int, str]], dict[str, str]]] = {}
    # ids whose newest version read so far is deleted (a higher visible one, an undelete, brings it
    # back; a lower one listed after it is passed over)
    deleted: dict[str, set[int]] = {"node": set(), "way": set(), "relation": set()}
    newest = NewestVersions()
    gone = editor_deleted(path)  # (JOSM's action="delete": deleted in the editor, not uploaded)
    gone_n, gone_w, gone_r = (gone.get(k, set()) for k in ("node", "way", "relation"))

    def current(kind: str, obj: Any, gone_ids: set[int], *stores: dict) -> bool:
        """Whether ``obj`` is to be read: not deleted in the editor, not passed over for a higher
        version, and visible (a deleted version takes what was read of it out of ``stores``)."""
        if obj.id in gone_ids or not newest.read(kind, obj.id, obj.version):
            return False
        if not obj.visible:
            for store in stores:
                store.pop(obj.id, None)
            deleted[kind].add(obj.id)
            return False
        deleted[kind].discard(obj.id)  # (a higher visible version: an undelete)
        return True

    try:
        for obj in osmium.FileProcessor(osmium_file(path)):
            # (isinstance, not obj.is_node() etc.: it narrows the type, and a file's changesets
            # have no is_node)
            if isinstance(obj, osmium.osm.Node):
                if not current("node", obj, gone_n, nodes, node_tags):
                    continue
                loc = obj.location
                if not loc.valid():
                    nodes.pop(obj.id, None)  # (an earlier version's location)
                    node_tags.pop(obj.id, None)
                    continue
                nodes[obj.id] = (loc.lon, loc.lat)
                if len(obj.tags):
                    node_tags[obj.id] = {t.k: t.v for t in obj.tags}
                else:
                    node_tags.pop(obj.id, None)  # (an earlier version's tags)
            elif isinstance(obj, osmium.osm.Way):
                if not current("way", obj, gone_w, ways):
                    continue
                ways[obj.id] = ([n.ref for n in obj.nodes], {t.k: t.v for t in obj.tags})
            elif isinstance(obj, osmium.osm.Relation):
                if not current("relation", obj, gone_r, relations):
                    continue
                relations[obj.id] = (
                    [(m.type, m.ref, m.role) for m in obj.members],
                    {t.k: t.v for t in obj.tags},
                )
    except (RuntimeError, OSError, ValueError, EOFError, osmium.InvalidLocationError) as exc:
        # InvalidLocationError: a node's lat/lon that is no number (lat="abc")
        # a cached Overpass answer (osm_<bbox>_<key>.osm): --overpass-refresh downloads it again
        again = ("it is a cached Overpass answer: run again with --overpass-refresh, or delete it"
                 if path.name.startswith("osm_") and path.suffix == ".osm" and _in_overpass_cache(path)
                 else "download or export it again")
        if "only allowed in OSM change files" in str(exc):  # (libosmium: <delete> etc. inside <osm>)
            raise UnsupportedFormatError(osmchange_message(path.name, inside_osm=True)) from None
        raise CorruptFileError(
            f"cannot parse OSM file {path.name}: {exception_summary(exc)}; the file is corrupt or truncated, {again}"
        ) from None
    counts = {k: len(v) for k, v in deleted.items()}
    if skipped is not None:
        skipped.update(counts, older_versions=newest.older, repeated=newest.repeated)
    if editor_skipped is not None:
        editor_skipped.update({k: len(gone.get(k, ())) for k in ("node", "way", "relation")})
    if any(gone.values()):
        log.info("%s: skipped %d nodes, %d ways and %d relations marked action=\"delete\" (deleted in the editor, "
                 "not uploaded)", path.name, len(gone_n), len(gone_w), len(gone_r))
    newest.log(path.name, log)
    if any(counts.values()):
        log.info("%s: skipped %d nodes, %d ways and %d relations marked deleted (visible=\"false\": a history or "
                 "osmChange-derived file)", path.name, counts["node"], counts["way"], counts["relation"])
    return nodes, node_tags, ways, relations


def _in_overpass_cache(path: Path) -> bool:
    """Whether ``path`` lies in the per-user Overpass cache (:func:`default_overpass_cache`)."""
    try:
        return default_overpass_cache().resolve() in path.resolve().parents
    except OSError:
        return False


def _split_runs(refs: list[int], present: Mapping[int, Any]) -> list[list[int]]:
    runs: list[list[int]] = []
    cur: list[int] = []
    for r in refs:
        if r in present:
            if not cur or cur[-1] != r:  # drop consecutive duplicates
                cur.append(r)
        else:
            if cur:
                runs.append(cur)
            cur = []
    if cur:
        runs.append(cur)
    return runs


def read_osm(path: str | os.PathLike[str], *, bbox: BBox | None = None) -> OsmData:
    """Read, repair and optionally clip an OSM file.

    Parameters
    ----------
    path
        ``.osm``, ``.osm.bz2``, ``.osm.gz``, ``.osm.pbf`` or ``.pbf`` file.
    bbox
        ``(west, south, east, north)`` in degrees. Keeps nodes inside it, every way with at least
        one node inside it or a segment crossing it (with all its present nodes: complete ways),
        and relations with a kept member.

    Returns
    -------
    OsmData
        With ``stats`` counting ``ways_trimmed`` (lost nodes at one or both ends), ``ways_split``
        (broken into several pieces), ``split_pieces``, ``ways_dropped`` (fewer than 2 present
        nodes) and ``missing_node_refs``; ``deleted_skipped`` counts the objects marked deleted
        (``visible="false"``, in history or osmChange-derived files), which are not read, by kind
        (``{"node": 1, "way": 2, "relation": 0}``), and ``older_versions_skipped`` the versions of
        objects passed over because a higher version of them came earlier in the file (of an
        object's versions the highest is read: :class:`NewestVersions`), ``same_version_repeats``
        the objects listed again with the same version (the later copy read; logged as a warning),
        ``editor_deleted_skipped`` the objects an editor's saved layer marks ``action="delete"``
        (:func:`editor_deleted`), which are not read, by kind.

    Raises
    ------
    InputFileNotFoundError, UnsupportedFormatError, CorruptFileError, EmptyAreaError
    """
    p = check_osm_path(path)
    deleted: dict[str, int] = {}
    by_editor: dict[str, int] = {}
    nodes, node_tags, raw_ways, relations = _parse_raw(p, skipped=deleted, editor_skipped=by_editor)
    older, repeated = deleted.pop("older_versions", 0), deleted.pop("repeated", 0)
    if not nodes:
        if deleted.get("node"):  # (not "empty or not OSM data": its nodes are marked deleted)
            raise EmptyAreaError(
                f"{p.name} holds no node that is not marked deleted ({deleted['node']} nodes and {deleted['way']} ways "
                "with visible=\"false\"); give an extract of current OSM data, not of deleted objects"
            )
        if not raw_ways:
            raise CorruptFileError(
                f"{p.name} holds no OSM nodes or ways{_bounds_note(p)}; it is empty or not OSM data, export it "
                "again"
            )
        raise EmptyAreaError(f"{p.name} holds ways but no node coordinates; export it with nodes (complete ways)")

    stats: dict[str, Any] = {
        "source": str(p),
        "bbox": list(bbox) if bbox is not None else None,
        "nodes_in_file": len(nodes),
        "ways_in_file": len(raw_ways),
        "relations_in_file": len(relations),
        "ways_trimmed": 0,
        "ways_split": 0,
        "split_pieces": 0,
        "ways_dropped": 0,
        "missing_node_refs": 0,
        "deleted_skipped": deleted,
        "older_versions_skipped": older,
        "same_version_repeats": repeated,
        "editor_deleted_skipped": by_editor,
    }
    ways: dict[int, tuple[list[int], dict[str, str]]] = {}
    split_from: dict[int, int] = {}
    cut: dict[int, list[dict[str, str]]] = {}
    next_id = -1
    for wid, (refs, tags) in raw_ways.items():
        missing = sum(1 for r in refs if r not in nodes)
        if missing == 0:
            if len(refs) >= 2:
                ways[wid] = (refs, tags)
            else:
                stats["ways_dropped"] += 1
            continue
        stats["missing_node_refs"] += missing
        for a, b in zip(refs[:-1], refs[1:], strict=True):  # the way goes on to an absent node
            if (a in nodes) != (b in nodes):
                cut.setdefault(a if a in nodes else b, []).append(tags)
        runs = [r for r in _split_runs(refs, nodes) if len(r) >= 2]
        if not runs:
            stats["ways_dropped"] += 1
        elif len(runs) == 1:
            stats["ways_trimmed"] += 1
            ways[wid] = (runs[0], tags)
        else:
            stats["ways_split"] += 1
            stats["split_pieces"] += len(runs)
            ways[wid] = (runs[0], tags)
            for run in runs[1:]:
                while next_id in raw_ways:
                    next_id -= 1
                ways[next_id] = (run, tags)
                split_from[next_id] = wid
                next_id -= 1
    if stats["missing_node_refs"]:
        log.info(
            "%s: repaired ways referencing %d absent nodes: %d trimmed, %d split (into %d pieces), %d dropped",
            p.name,
            stats["missing_node_refs"],
            stats["ways_trimmed"],
            stats["ways_split"],
            stats["split_pieces"],
            stats["ways_dropped"],
        )

    data = OsmData(nodes, node_tags, ways, {}, split_from, stats, cut)
    data.relations = _clean_relations(relations, data)
    if bbox is not None:
        data = _clip(data, bbox, p)
    stats["nodes"], stats["ways"], stats["relations"] = len(data.nodes), len(data.ways), len(data.relations)
    return data


def _clean_relations(relations: dict, data: OsmData) -> dict:
    out = {}
    for rid, (members, tags) in relations.items():
        kept = [
            (t, ref, role)
            for t, ref, role in members
            if (t == "n" and ref in data.nodes) or (t == "w" and ref in data.ways) or (t == "r" and ref in relations)
        ]
        if kept:
            out[rid] = (kept, tags)
    return out


def as_bbox(bbox: Any) -> BBox:
    """``bbox`` as four floats ``(W, S, E, N)`` in degrees, checked.

    Parameters
    ----------
    bbox : sequence of 4 numbers
        ``(west, south, east, north)`` in degrees (EPSG:4326), longitude first.

    Returns
    -------
    BBox
        The four values as a tuple of float.

    Raises
    ------
    OptionError
        Not four finite numbers (a string, three values, NaN), or outside lon [-180, 180] /
        lat [-90, 90].
    EmptyAreaError
        W ≥ E or S ≥ N.
    """
    bad = OptionError(f"bbox must be four numbers (W, S, E, N) in degrees, e.g. (2.35, 48.86, 2.36, 48.87); "
                      f"got {bbox!r}")
    if isinstance(bbox, (str, bytes)):
        raise bad
    try:
        vals = tuple(float(v) for v in bbox)
    except (TypeError, ValueError):
        raise bad from None
    if len(vals) != 4 or not all(math.isfinite(v) for v in vals):
        raise bad
    w, s, e, n = vals
    if not (-180 <= w <= 180 and -180 <= e <= 180 and -90 <= s <= 90 and -90 <= n <= 90):
        raise OptionError(f"bbox {vals} is not in degrees (EPSG:4326): lon in [-180, 180], lat in [-90, 90]")
    _check_bbox(vals)
    return vals


def _check_bbox(bbox: BBox) -> None:
    w, s, e, n = bbox
    if not all(math.isfinite(v) for v in bbox) or not (w < e and s < n):
        across = (all(math.isfinite(v) for v in bbox) and w > e and s < n and w > 0 > e
                  and w - e > 180)  # e.g. 179.9,-17,-179.9,-16: a box across 180°
        raise EmptyAreaError(f"invalid bbox {bbox}: need W < E and S < N in degrees (order W,S,E,N)"
                             + ("; a box across the antimeridian is not supported: give the part on each side "
                                f"of it in turn ({w:g},{s:g},180,{n:g} and -180,{s:g},{e:g},{n:g}) or leave the "
                                "bbox out (streets either side of 180° are computed in the UTM zone there)"
                                if across else ""))


def _relations_touching(relations: dict, inside: set[int], kept_ways: dict, source_ways: dict) -> dict:
    """The relations of a bbox clip: those with a member node in the box (``inside``) or a member
    way kept. A multipolygon's other member ways are added to ``kept_ways`` (in place) from
    ``source_ways``, since an area needs its whole ring; a route, a boundary, a street or site
    relation keeps the members inside the box only (completing them pulled a bus route's 1.5 km
    of streets, or a national border, into a 300 m clip).

    Parameters
    ----------
    relations : dict
        ``{id: (members, tags)}``, members ``(type, ref, role)``.
    inside : set of int
        The node ids inside the box.
    kept_ways : dict
        ``{id: (refs, tags)}`` of the ways kept so far; multipolygon members are added to it.
    source_ways : dict
        Every way of the data, to complete the multipolygons from.

    Returns
    -------
    dict
        The relations kept, ``{id: (members, tags)}`` with their members as in ``relations``.
    """
    keep = {rid: (members, tags) for rid, (members, tags) in relations.items()
            if any((t == "n" and ref in inside) or (t == "w" and ref in kept_ways) for t, ref, _ in members)}
    for members, tags in keep.values():
        if tags.get("type") == "multipolygon":
            for t, ref, _ in members:
                if t == "w" and ref in source_ways:
                    kept_ways.setdefault(ref, source_ways[ref])
    return keep


def _clip(data: OsmData, bbox: BBox, p: Path) -> OsmData:
    _check_bbox(bbox)
    w, s, e, n = bbox
    inside = {i for i, (x, y) in data.nodes.items() if w <= x <= e and s <= y <= n}
    # ways with a node in the box, and ways passing through it between two nodes outside it
    # (a long straight road with sparse nodes)
    area = shapely.box(w, s, e, n)
    ways = {}
    for wid, (refs, tags) in data.ways.items():
        if any(r in inside for r in refs):
            ways[wid] = (refs, tags)
            continue
        pts = [data.nodes[r] for r in refs if r in data.nodes]
        if len(pts) < 2:
            continue
        xs, ys = [q[0] for q in pts], [q[1] for q in pts]
        if max(xs) < w or min(xs) > e or max(ys) < s or min(ys) > n:
            continue
        if shapely.LineString(pts).intersects(area):
            ways[wid] = (refs, tags)
    if not inside and not ways:
        bw, bs, be, bn = data.bounds()
        overlaps = w <= be and e >= bw and s <= bn and n >= bs
        where = "holds no OSM data of" if overlaps else "lies outside the data of"
        fix = "choose a larger bbox" if overlaps else "choose a bbox inside it"
        err = EmptyAreaError(
            f"bbox {tuple(bbox)} {where} {p.name} "
            f"(which covers {bw:.5f},{bs:.5f},{be:.5f},{bn:.5f}){swapped_bbox_hint(bbox, (bw, bs, be, bn))}; {fix}"
        )
        err.data_bounds = (bw, bs, be, bn)  # for callers that phrase their own message
        raise err
    rel_keep = _relations_touching(data.relations, inside, ways, data.ways)  # (multipolygons completed)
    used = set(inside)
    for refs, _ in ways.values():
        used.update(refs)
    nodes = {i: data.nodes[i] for i in used}
    node_tags = {i: t for i, t in data.node_tags.items() if i in used}
    # the nodes where a way left out goes on from a kept one (and the file's own cuts)
    cut = {i: list(t) for i, t in data.cut.items() if i in used}
    for wid, (refs, tags) in data.ways.items():
        if wid not in ways:
            for r in set(refs) & used:
                cut.setdefault(r, []).append(tags)
    clipped = OsmData(nodes, node_tags, ways, {}, {k: v for k, v in data.split_from.items() if k in ways}, data.stats,
                      cut)
    clipped.relations = {
        rid: ([(t, ref, role) for t, ref, role in members if (t == "n" and ref in nodes) or (t == "w" and ref in ways) or (t == "r" and ref in rel_keep)], tags)
        for rid, (members, tags) in rel_keep.items()
    }
    return clipped


# --- convenience wrappers ----------------------------------------------------------------------


def graph_from_file(
    path: str | os.PathLike[str],
    *,
    bbox: BBox | None = None,
    network: str | WayFilter | None = "drive",
    simplify: bool = True,
    retain_all: bool = False,
) -> nx.MultiDiGraph:
    """Street graph (osmnx MultiDiGraph, EPSG:4326) from an OSM file; clipped files are repaired.

    ``network`` is ``"drive"`` (default: drivable, no service roads), ``"drive_service"``,
    ``"all"`` (every way with a highway tag) or a predicate on way tags. The repair counts are in
    ``G.graph["zebra_gis_osm_stats"]``.

    Parameters
    ----------
    path : str or os.PathLike
        OSM file (any supported format; clipped extracts are repaired first).
    bbox : BBox, optional, keyword-only
        ``(W, S, E, N)`` in degrees: clip to it first (complete ways, see :func:`read_osm`).
    network : str, WayFilter or None, keyword-only
        Which ways make the graph (see above; :func:`resolve_way_filter`).
    simplify : bool, keyword-only
        Simplify the graph topology (osmnx ``simplify_graph``, rings kept).
    retain_all : bool, keyword-only
        Keep every connected component, not only the largest (osmnx ``retain_all``).

    Returns
    -------
    networkx.MultiDiGraph
        Unprojected (EPSG:4326); ``G.graph`` also holds ``zebra_gis_source`` and
        ``zebra_gis_split_from`` (``{new_way_id: original_way_id}`` of split ways).

    Raises
    ------
    InputFileNotFoundError, UnsupportedFormatError, CorruptFileError
        The file is missing, of an unsupported format or unreadable.
    EmptyAreaError
        No roads of ``network`` in the file or ``bbox``.
    OptionError
        ``network`` is an unknown name.
    OSMError
        osmnx cannot build a graph from the data.
    """
    data = read_osm(path, bbox=bbox)
    G = data.graph(network=network, simplify=simplify, retain_all=retain_all)
    G.graph["zebra_gis_osm_stats"] = dict(data.stats)
    return G


def _has_highway(tags: Mapping[str, str]) -> bool:
    return "highway" in tags


def features_from_file(
    path: str | os.PathLike[str],
    tags: dict[str, bool | str | list[str]],
    *,
    bbox: BBox | None = None,
) -> gpd.GeoDataFrame:
    """OSM features matching ``tags`` from a file, as a GeoDataFrame in EPSG:4326.

    Parameters
    ----------
    path
        OSM file (any supported format; clipped extracts are repaired first).
    tags
        osmnx-style tag query, e.g. ``{"building": True}``, ``{"railway": "tram"}``,
        ``{"landuse": ["grass", "forest"], "natural": "tree"}`` (a feature matching any is kept).
    bbox
        Optional ``(W, S, E, N)``: only features intersecting it.

    Returns
    -------
    geopandas.GeoDataFrame
        Columns ``osm_type`` ("node"|"way"|"relation"), ``osm_id``, one column per tag key seen,
        geometry (Point/LineString/Polygon/MultiPolygon). Empty (with a geometry column) when
        nothing matches.
    """
    return read_osm(path, bbox=bbox).features(tags, bbox=bbox)


def elements_from_file(
    path: str | os.PathLike[str],
    *,
    bbox: BBox | None = None,
    node_filter: Callable[[Mapping[str, str]], bool] | None = None,
    way_filter: Callable[[Mapping[str, str]], bool] | None = None,
) -> gpd.GeoDataFrame:
    """Raw tagged nodes/ways with their tags (see :meth:`OsmData.elements`), EPSG:4326.

    Parameters
    ----------
    path : str or os.PathLike
        OSM file (any supported format; clipped extracts are repaired first).
    bbox : BBox, optional, keyword-only
        ``(W, S, E, N)`` in degrees: clip to it first (complete ways, see :func:`read_osm`).
    node_filter : callable, optional, keyword-only
        Predicate on a tagged node's tags; None selects no nodes.
    way_filter : callable, optional, keyword-only
        Predicate on a way's tags; None selects no ways.

    Returns
    -------
    geopandas.GeoDataFrame
        Columns ``osm_type`` ("node"|"way"), ``osm_id`` (a split way's pieces keep its original id),
        ``tags`` (dict) and geometry (Point / LineString), EPSG:4326.

    Raises
    ------
    InputFileNotFoundError, UnsupportedFormatError, CorruptFileError, EmptyAreaError
        As :func:`read_osm`.
    """
    return read_osm(path, bbox=bbox).elements(node_filter=node_filter, way_filter=way_filter)


def clip_osm_file(
    src: str | os.PathLike[str],
    dst: str | os.PathLike[str],
    *,
    bbox: BBox,
    repair: bool = False,
) -> dict[str, int]:
    """Write the bbox clip of ``src`` as OSM XML (``dst`` ending ``.bz2``/``.gz`` is compressed).

    Keeps every node inside ``bbox``, every way touching it with all its nodes present in the
    source, and relations with a kept member (multipolygons with all their member ways, see
    :func:`_relations_touching`). With ``repair=False`` way node lists
    are kept as in the source, so references to nodes absent from the *source* stay (useful for
    test fixtures of clipped data); with ``repair=True`` they are removed.

    Parameters
    ----------
    src : str or os.PathLike
        The OSM file to clip (any supported format).
    dst : str or os.PathLike
        The OSM XML file to write (atomically); ``.bz2`` / ``.gz`` compress it.
    bbox : BBox, keyword-only
        ``(W, S, E, N)`` in degrees.
    repair : bool, keyword-only
        Repair the ways as :func:`read_osm` does (and clip as it does) instead of keeping the
        source's node lists.

    Returns
    -------
    dict of str to int
        Counts ``nodes``, ``ways``, ``relations`` written.

    Raises
    ------
    InputFileNotFoundError, UnsupportedFormatError, CorruptFileError
        ``src`` is missing, of an unsupported format or unreadable.
    EmptyAreaError
        ``bbox`` has W ≥ E or S ≥ N, or holds no node of ``src``.
    OutputError
        ``dst`` is ``src`` (the extract would be replaced by its clip) or cannot be written.
    """
    p = check_osm_path(src)
    _check_bbox(bbox)
    from zebra_gis.export.atomic import check_output_path

    # (clip_osm_file(a, a, ...) replaced the extract with its clip)
    check_output_path(dst, option="the clipped file", inputs=[("the OSM file it is clipped from", p)])
    nodes, node_tags, ways, relations = _parse_raw(p)
    w, s, e, n = bbox
    inside = {i for i, (x, y) in nodes.items() if w <= x <= e and s <= y <= n}
    if not inside:
        raise EmptyAreaError(f"bbox {tuple(bbox)} lies outside the data of {p.name}; choose a bbox inside it")
    if repair:
        data = read_osm(p, bbox=bbox)
    else:
        kept_ways = {wid: v for wid, v in ways.items() if any(r in inside for r in v[0])}
        rels = _relations_touching(relations, inside, kept_ways, ways)  # as read_osm's clip
        used = set(inside)
        for refs, _ in kept_ways.values():
            used.update(r for r in refs if r in nodes)
        data = OsmData(
            {i: nodes[i] for i in used}, {i: t for i, t in node_tags.items() if i in used}, kept_ways, {}
        )
        data.relations = {
            rid: ([(t, ref, role) for t, ref, role in members if (t == "n" and ref in data.nodes) or (t == "w" and ref in kept_ways) or (t == "r" and ref in rels)], tags)
            for rid, (members, tags) in rels.items()
        }
        data.relations = {k: v for k, v in data.relations.items() if v[0]}
    from zebra_gis.export.atomic import write_atomically

    # the temp name keeps the compression extension, so write_xml picks the right opener
    write_atomically(dst, data.write_xml)
    return {"nodes": len(data.nodes), "ways": len(data.ways), "relations": len(data.relations)}


# --- online (Overpass) -------------------------------------------------------------------------


def default_overpass_cache() -> Path:
    """Per-user cache folder for Overpass responses (``$XDG_CACHE_HOME/zebra_gis/overpass``)."""
    base = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    return Path(base) / "zebra_gis" / "overpass"


def _reachable(url: str, timeout: float) -> bool:
    """Whether the endpoint's host accepts TCP connections (a quick check, no request sent)."""
    import socket
    from urllib.parse import urlparse

    u = urlparse(url)
    if not u.hostname:
        raise ServiceError(f"invalid Overpass endpoint {url!r}; give a URL like https://overpass-api.de/api")
    port = u.port or (443 if u.scheme == "https" else 80)
    try:
        with socket.create_connection((u.hostname, port), timeout=min(timeout, 10.0)):
            return True
    except OSError:
        return False


@contextmanager
def _overpass_settings(
    endpoint: str | None,
    timeout: float | None,
    cache_folder: str | os.PathLike[str] | None,
    nominatim_endpoint: str | None = None,
    check: bool = True,
):
    import osmnx as ox

    saved = (
        ox.settings.overpass_url,
        ox.settings.requests_timeout,
        ox.settings.cache_folder,
        ox.settings.nominatim_url,
        ox.settings.overpass_rate_limit,
    )
    if endpoint:
        ox.settings.overpass_url = endpoint.rstrip("/")
    if timeout is not None:
        ox.settings.requests_timeout = float(timeout)
    ox.settings.cache_folder = str(cache_folder if cache_folder is not None else default_overpass_cache())
    if nominatim_endpoint:
        ox.settings.nominatim_url = nominatim_endpoint.rstrip("/")
    try:
        if check and not _reachable(ox.settings.overpass_url, float(ox.settings.requests_timeout)):
            # offline: skip osmnx's rate-limit status check (it would pause a minute before
            # failing) so a cached response can still answer, and a miss fails at once
            log.warning("Overpass endpoint %s unreachable; only cached responses can be used", ox.settings.overpass_url)
            ox.settings.overpass_rate_limit = False
        with _osmnx_tags():
            yield ox
    finally:
        (
            ox.settings.overpass_url,
            ox.settings.requests_timeout,
            ox.settings.cache_folder,
            ox.settings.nominatim_url,
            ox.settings.overpass_rate_limit,
        ) = saved


def _online_error(exc: Exception, what: str) -> Exception:
    import requests

    if isinstance(exc, requests.exceptions.ConnectionError | requests.exceptions.Timeout):
        return ServiceError(
            f"cannot reach the Overpass API for {what} (offline or server down: {type(exc).__name__}); "
            "use a local OSM file (--osm FILE) instead"
        )
    from osmnx._errors import InsufficientResponseError

    if isinstance(exc, InsufficientResponseError):
        return EmptyAreaError(f"Overpass returned no streets for {what}; choose an area that contains streets")
    return ServiceError(f"Overpass request for {what} failed: {exc}; retry later or use a local OSM file")


def _network_query(network_type: str) -> dict[str, Any]:
    """osmnx keywords selecting ``network_type``'s ways: our filters (:data:`OVERPASS_FILTERS`)
    for ``drive`` / ``drive_service``, osmnx's own for its other types (``walk``, ``all``...)."""
    if network_type in OVERPASS_FILTERS:
        return {"custom_filter": OVERPASS_FILTERS[network_type]}
    return {"network_type": network_type}


def simplify_streets(G: nx.MultiDiGraph) -> nx.MultiDiGraph:
    """osmnx's topological simplification as zebra_gis makes it: rings kept (a roundabout alone,
    its arms clipped off, is a street; osmnx drops such rings) and segments ended where a way's
    :data:`SEGMENT_TAGS` change (each segment has its own ways' width). A name change ends no
    segment: a segment of several ways gets :data:`WAY_PIECES_ATTR`, which part of it is which way.

    Parameters
    ----------
    G : networkx.MultiDiGraph
        An unsimplified osmnx street graph.

    Returns
    -------
    networkx.MultiDiGraph
        The simplified graph.
    """
    import osmnx as ox

    Gs = ox.simplify_graph(G, remove_rings=False, edge_attrs_differ=list(SEGMENT_TAGS), track_merged=True)
    for _, _, d in Gs.edges(data=True):
        merged = d.pop("merged_edges", None)
        if merged and isinstance(d.get("osmid"), list):  # a segment of several ways: where each lies
            d[WAY_PIECES_ATTR] = _way_pieces(G, merged)
    return Gs


#: Edge attribute :func:`simplify_streets` gives a segment merged from several OSM ways: the ways'
#: pieces in the order of its geometry, each ``[way_id, first_vertex, last_vertex, name]`` (vertex
#: indices of the segment's LineString; ``name`` None when the way has none). osmnx keeps only the
#: set of the merged ways' ids and names, which does not say which part of the segment is which.
WAY_PIECES_ATTR = "zebra_gis_way_pieces"


def _way_pieces(G: nx.MultiDiGraph, merged: list[tuple[Any, Any]]) -> list[list[Any]]:
    pieces: list[list[Any]] = []
    for i, (a, b) in enumerate(merged):
        # the edge osmnx took for this step (the first of parallel ones)
        e = next(iter(G.get_edge_data(a, b).values()))
        way, name = e.get("osmid"), e.get("name")
        way = int(way[0] if isinstance(way, list) else way)
        name = name[0] if isinstance(name, list) else name
        name = None if name is None or (isinstance(name, float) and name != name) else str(name)
        if pieces and pieces[-1][0] == way:
            pieces[-1][2] = i + 1
        else:
            pieces.append([way, i, i + 1, name])
    return pieces


def graph_from_bbox(
    bbox: BBox,
    *,
    network_type: str = "drive",
    endpoint: str | None = None,
    timeout: float | None = 180,
    cache_folder: str | os.PathLike[str] | None = None,
    retain_all: bool = False,
) -> nx.MultiDiGraph:
    """Download the street graph of ``bbox`` (W, S, E, N) through osmnx's Overpass support.

    Uses the network. ``endpoint`` is an Overpass interpreter base URL (osmnx's
    ``settings.overpass_url``, e.g. ``https://overpass-api.de/api``); ``cache_folder`` holds
    osmnx's response cache (default: :func:`default_overpass_cache`, never ``./cache``). Raises
    :class:`ServiceError` when offline and the response is not cached.

    Parameters
    ----------
    bbox : BBox
        ``(W, S, E, N)`` in degrees.
    network_type : str, keyword-only
        ``"drive"`` or ``"drive_service"`` (the same ways as :func:`drive_filter` /
        :func:`drive_service_filter`, :data:`OVERPASS_FILTERS`), or another osmnx network type
        (``"walk"``, ``"all"``...).
    endpoint : str, optional, keyword-only
        Overpass base URL; None keeps osmnx's ``settings.overpass_url``.
    timeout : float or None, keyword-only
        Request timeout in seconds; None keeps osmnx's ``settings.requests_timeout``.
    cache_folder : str or os.PathLike, optional, keyword-only
        Folder of osmnx's response cache; None: :func:`default_overpass_cache`.
    retain_all : bool, keyword-only
        Keep every connected component, not only the largest.

    Returns
    -------
    networkx.MultiDiGraph
        osmnx's street graph, unprojected (EPSG:4326), cut to the area; ``G.graph["zebra_gis_cut_nodes"]``
        names the nodes where the cut took streets off (as for a clipped file, see
        :meth:`OsmData.graph`).

    Raises
    ------
    EmptyAreaError
        ``bbox`` has W ≥ E or S ≥ N, or Overpass returned no streets for it.
    ServiceError
        Overpass is unreachable (and the response not cached) or the request failed.
    """
    _check_bbox(bbox)
    with _overpass_settings(endpoint, timeout, cache_folder) as ox:
        try:
            G = ox.graph_from_bbox(tuple(bbox), retain_all=retain_all, simplify=False, **_network_query(network_type))
        except Exception as exc:
            raise _online_error(exc, f"bbox {tuple(bbox)}") from exc
    return simplify_streets(_mark_truncated(G))


def graph_from_place(
    place: str,
    *,
    network_type: str = "drive",
    endpoint: str | None = None,
    timeout: float | None = 180,
    cache_folder: str | os.PathLike[str] | None = None,
    retain_all: bool = False,
    nominatim_endpoint: str | None = None,
) -> nx.MultiDiGraph:
    """Download the street graph of a named place (geocoded by Nominatim) through osmnx/Overpass.

    Uses the network; raises :class:`ServiceError` when offline. ``nominatim_endpoint`` is the
    geocoder's base URL (osmnx's ``settings.nominatim_url``).

    Parameters
    ----------
    place : str
        Place name for Nominatim, e.g. ``"Piedmont, California, USA"``.
    network_type : str, keyword-only
        ``"drive"``, ``"drive_service"`` or another osmnx network type (see :func:`graph_from_bbox`).
    endpoint : str, optional, keyword-only
        Overpass base URL; None keeps osmnx's ``settings.overpass_url``.
    timeout : float or None, keyword-only
        Request timeout in seconds; None keeps osmnx's ``settings.requests_timeout``.
    cache_folder : str or os.PathLike, optional, keyword-only
        Folder of osmnx's response cache; None: :func:`default_overpass_cache`.
    retain_all : bool, keyword-only
        Keep every connected component, not only the largest.
    nominatim_endpoint : str, optional, keyword-only
        Nominatim base URL; None keeps osmnx's ``settings.nominatim_url``.

    Returns
    -------
    networkx.MultiDiGraph
        osmnx's street graph, unprojected (EPSG:4326), cut to the area; ``G.graph["zebra_gis_cut_nodes"]``
        names the nodes where the cut took streets off (as for a clipped file, see
        :meth:`OsmData.graph`).

    Raises
    ------
    EmptyAreaError
        Overpass returned no streets for the place (osmnx's "insufficient response", which is
        also what a place Nominatim does not find gives).
    ServiceError
        Overpass (or Nominatim) is unreachable or the request failed.
    """
    with _overpass_settings(endpoint, timeout, cache_folder, nominatim_endpoint) as ox:
        try:
            G = ox.graph_from_place(place, retain_all=retain_all, simplify=False, **_network_query(network_type))
        except Exception as exc:
            raise _online_error(exc, f"place {place!r}") from exc
    return simplify_streets(_mark_truncated(G))


def _mark_truncated(G: nx.MultiDiGraph) -> nx.MultiDiGraph:
    """Set ``G.graph["zebra_gis_cut_nodes"]`` of an unsimplified osmnx download: the nodes where its
    truncation to the bbox or place cut a street off. osmnx counts each node's streets
    (``street_count``) in the graph of the area grown by 500 m, before cutting it to the area; a
    node with fewer streets left is the edge of the data, as a clipped file's cut nodes are (a dead
    end there takes no part in the consolidation; ``at_data_edge``)."""
    import osmnx as ox

    left = ox.stats.count_streets_per_node(G)
    G.graph["zebra_gis_cut_nodes"] = {
        int(n): (float(d["x"]), float(d["y"])) for n, d in G.nodes(data=True)
        if int(d.get("street_count", 0)) > int(left.get(n, 0))
    }
    return G
