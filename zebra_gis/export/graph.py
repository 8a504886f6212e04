"""Pedestrian graph export (GraphML, via networkx): blocks as nodes, crossing links as edges."""

from __future__ import annotations

import os
from pathlib import Path

import networkx as nx

__all__ = ["write_graphml"]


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
    """
    from zebra_gis.export.atomic import check_output_path, write_atomically

    out = check_output_path(path, overwrite=overwrite, option="the GraphML file", create_parent=True)
    return write_atomically(out, lambda t: nx.write_graphml(G, t), fix="choose a writable path", overwrite=overwrite,
                            option="the GraphML file")
