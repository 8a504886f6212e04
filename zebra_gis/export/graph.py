"""Pedestrian graph export (GraphML, via networkx): blocks as nodes, crossing links as edges."""

from __future__ import annotations

import os
import tempfile
from pathlib import Path

import networkx as nx

from zebra_gis.errors import OutputExistsError

__all__ = ["write_graphml"]


def write_graphml(G: nx.Graph, path: str | os.PathLike, *, overwrite: bool = False) -> Path:
    """Write ``G`` as GraphML atomically (temp file, then rename).

    Raises
    ------
    OutputExistsError
        When ``path`` exists and ``overwrite`` is false.
    """
    out = Path(path)
    if out.exists() and not overwrite:
        raise OutputExistsError(f"{out} exists; pass --overwrite or choose another path")
    out.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{out.name}.", suffix=".tmp", dir=out.parent)
    os.close(fd)
    try:
        nx.write_graphml(G, tmp)
        os.replace(tmp, out)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    return out
