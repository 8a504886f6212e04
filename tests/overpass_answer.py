"""What Overpass answers to :func:`zebra_gis.overpass.overpass_query`, computed from a local OSM
extract: a stand-in for the Overpass server behind the loopback :class:`tileserver.TileServer`.

Overpass's semantics, as the query asks (https://wiki.openstreetmap.org/wiki/Overpass_API/Overpass_QL):

* ``way[...](S,W,N,E)`` (or a global ``[bbox:S,W,N,E]``) selects the ways with a node in the
  box or a segment crossing it: every other way is left out, also one meeting a selected way
  just outside the box;
* ``node[...](S,W,N,E)`` the tagged nodes inside it;
* ``(._;>;);`` adds every node of the selected ways, also outside the box (complete ways);
* ``way(bn.set)["highway"]`` (only when the query has it) the highway ways at a node of the set;
  printed alone (no recursion) they reference nodes the answer does not hold;
* ``out meta`` prints versions and timestamps.

Not a mock: the query text the client sent decides the answer.
"""

from __future__ import annotations

import re
from pathlib import Path
from xml.sax.saxutils import quoteattr

import shapely

from zebra_gis.osm import _parse_raw


def _bbox(query: str) -> tuple[float, float, float, float]:
    """(W, S, E, N) of the query: its global ``[bbox:S,W,N,E]`` or its first ``(S,W,N,E)`` filter."""
    num = r"(-?\d+(?:\.\d+)?)"
    m = re.search(rf"\[bbox:{num},{num},{num},{num}\]", query) or re.search(rf"\({num},{num},{num},{num}\)", query)
    if m is None:
        raise ValueError(f"no bbox in the query {query[:200]!r}")
    s, w, n, e = (float(v) for v in m.groups())
    return w, s, e, n


def overpass_answer(extract: str | Path, query: str) -> str:
    """The OSM XML Overpass answers to ``query`` (an :func:`~zebra_gis.overpass.overpass_query`
    text) over the data of ``extract``.

    Parameters
    ----------
    extract : str or Path
        A local OSM file holding (at least) the area of the query.
    query : str
        The Overpass QL text sent.

    Returns
    -------
    str
        The answer (``<osm>`` with ``version`` / ``timestamp`` on every object).
    """
    nodes, node_tags, ways, _ = _parse_raw(Path(extract))
    w, s, e, n = _bbox(query)
    box = shapely.box(w, s, e, n)
    inside = {i for i, (x, y) in nodes.items() if w <= x <= e and s <= y <= n}

    def wanted(tags: dict[str, str]) -> bool:
        return "highway" in tags or tags.get("railway") in ("tram", "light_rail")

    kept: dict[int, list[int]] = {}
    for wid, (refs, tags) in ways.items():
        if not wanted(tags):
            continue
        pts = [nodes[r] for r in refs if r in nodes]
        if any(r in inside for r in refs) or (len(pts) >= 2 and shapely.LineString(pts).intersects(box)):
            kept[wid] = refs
    out_nodes = {i for i in inside if node_tags.get(i, {}).get("highway") in ("crossing", "traffic_signals")
                 or "crossing" in node_tags.get(i, {})}
    for refs in kept.values():
        out_nodes.update(r for r in refs if r in nodes)
    beyond: list[int] = []
    if "way(bn." in query:
        beyond = sorted(wid for wid, (refs, tags) in ways.items()
                        if wid not in kept and "highway" in tags and any(r in out_nodes for r in refs))
    meta = 'version="1" timestamp="2024-05-01T10:00:00Z" uid="1" user="m"'
    lines = ['<?xml version="1.0" encoding="UTF-8"?>', '<osm version="0.6" generator="Overpass API 0.7.62 (answer)">']
    for i in sorted(out_nodes):
        x, y = nodes[i]
        tags = node_tags.get(i)
        head = f'  <node id="{i}" {meta} lat="{y:.7f}" lon="{x:.7f}"'
        if not tags:
            lines.append(head + "/>")
            continue
        lines.append(head + ">")
        lines += [f"    <tag k={quoteattr(k)} v={quoteattr(v)}/>" for k, v in tags.items()]
        lines.append("  </node>")
    for wid in [*sorted(kept), *beyond]:
        refs, tags = ways[wid]
        lines.append(f'  <way id="{wid}" {meta}>')
        lines += [f'    <nd ref="{r}"/>' for r in refs]
        lines += [f"    <tag k={quoteattr(k)} v={quoteattr(v)}/>" for k, v in tags.items()]
        lines.append("  </way>")
    lines.append("</osm>")
    return "\n".join(lines) + "\n"
