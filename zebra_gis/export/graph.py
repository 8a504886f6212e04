"""Pedestrian graph export (GraphML, via networkx): blocks as nodes, crossing links as edges."""

from __future__ import annotations

import logging
import os
from pathlib import Path
from typing import Any

import networkx as nx

__all__ = ["write_graphml", "xml_safe_graph"]

log = logging.getLogger(__name__)

def xml_safe_graph(G: nx.Graph, *, name: str = "the GraphML file") -> nx.Graph:
    """``G``, or a copy of it whose text attributes have each character XML cannot hold replaced
    by U+FFFD (with a warning counting them), for :func:`networkx.write_graphml`.

    networkx writes a control character (U+0001 in a road name: a PBF's, a layer edited by hand)
    as it is, and the file cannot be read back (``ParseError: not well-formed (invalid token)``).

    Parameters
    ----------
    G : networkx.Graph
        The graph; it is not changed.
    name : str, keyword-only
        The file it is written to, for the warning.

    Returns
    -------
    networkx.Graph
        ``G`` itself when no text needs it, else the copy.
    """
    # (the characters XML 1.0 cannot hold, as the OSM review file's text: zebra_gis.osm.xml_text)
    from zebra_gis.osm import xml_text

    def bad(d: dict[Any, Any]) -> list[Any]:
        return [k for k, v in d.items() if isinstance(v, str) and xml_text(v) != v]

    if not (bad(G.graph) or any(bad(d) for _, d in G.nodes(data=True))
            or any(bad(e[-1]) for e in G.edges(data=True))):
        return G
    H = G.copy()
    n = 0
    for d in [H.graph, *(d for _, d in H.nodes(data=True)), *(e[-1] for e in H.edges(data=True))]:
        for k in bad(d):
            d[k] = xml_text(d[k])
            n += 1
    log.warning("%d text attribute(s) of the graph hold characters XML cannot hold (control characters): written "
                "to %s with U+FFFD in their place", n, name)
    return H


def write_graphml(G: nx.Graph, path: str | os.PathLike, *, overwrite: bool = False) -> Path:
    """Write ``G`` as GraphML atomically (temp file, then rename).

    A missing parent folder is created.

    Parameters
    ----------
    G : networkx.Graph
        The graph (e.g. an OSMnx road graph); its attributes must be GraphML-serialisable.
    path : path
        The ``.graphml`` file to write.
    overwrite : bool, keyword-only
        Replace an existing ``path`` (otherwise it is an error).

    Returns
    -------
    pathlib.Path
        The file written.

    Raises
    ------
    OutputExistsError
        When ``path`` exists and ``overwrite`` is false.
    OutputError
        When ``path`` cannot be written (a folder, an unwritable folder...); an existing file is
        left as it was.
    InputTypeError
        When ``G`` is not a networkx graph.

    Notes
    -----
    A text attribute holding a character XML cannot hold (a control character such as U+0001,
    in an OSM name of a PBF file or a layer edited by hand) is written with U+FFFD in its place,
    with a warning counting them: networkx wrote it as it was, and the file could not be read
    back (``ParseError: not well-formed (invalid token)``). The graph given is not changed.
    """
    from zebra_gis.errors import InputTypeError
    from zebra_gis.export.atomic import check_output_path, write_atomically

    if not isinstance(G, nx.Graph):
        raise InputTypeError(f"the graph to write as GraphML must be a networkx graph, got {type(G).__name__}; give "
                             "the graph of zebra_gis.links.pedestrian_graph or an osmnx graph")
    out = check_output_path(path, overwrite=overwrite, option="the GraphML file", create_parent=True)
    H = xml_safe_graph(G, name=out.name)
    return write_atomically(out, lambda t: nx.write_graphml(H, t), fix="choose a writable path", overwrite=overwrite,
                            option="the GraphML file")
