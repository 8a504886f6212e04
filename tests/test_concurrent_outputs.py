"""Two writers of one output at once (batch jobs given the same --out, threads of one process).

* Without ``overwrite``, a file that another run creates while this one works is never replaced
  silently: the existence check is before the work, so the final move must not clobber either
  (before: both runs reported success, the first run's file was gone).
* Threads of one process writing the same path each have their own temporary file (before: the
  name was per process, so one thread moved the other's file away and failed with "No such file
  or directory; choose a writable path").

Deterministic: the second writer runs at a fixed point inside the first's write.
"""

from __future__ import annotations

import errno
import os
import threading

import geopandas as gpd
import networkx as nx
import pytest
from shapely.geometry import Point

from zebra_gis.errors import OutputExistsError
from zebra_gis.export import gpkg as gpkg_mod
from zebra_gis.export.atomic import write_atomically
from zebra_gis.export.gpkg import write_geopackage
from zebra_gis.export.graph import write_graphml


def _layer(n: int) -> gpd.GeoDataFrame:
    return gpd.GeoDataFrame({"k": list(range(n))}, geometry=[Point(i, 0) for i in range(n)], crs=4326)


def test_a_geopackage_created_by_another_run_meanwhile_is_not_replaced(tmp_path, monkeypatch):
    out = tmp_path / "c.gpkg"
    write_geopackage(tmp_path / "other.gpkg", {"crossings": _layer(3)})
    theirs = (tmp_path / "other.gpkg").read_bytes()
    real = gpkg_mod._write_layer_styles

    def other_run_finishes_first(gpkg, qml):  # the last step before the move
        out.write_bytes(theirs)
        real(gpkg, qml)

    monkeypatch.setattr(gpkg_mod, "_write_layer_styles", other_run_finishes_first)
    with pytest.raises(OutputExistsError, match=r"was created by another program while this run was writing it"):
        write_geopackage(out, {"crossings": _layer(5)})
    assert out.read_bytes() == theirs  # the other run's file, whole
    assert sorted(p.name for p in tmp_path.iterdir()) == ["c.gpkg", "other.gpkg"]  # no temporary left
    # asked to overwrite, the last writer wins
    write_geopackage(out, {"crossings": _layer(5)}, overwrite=True)
    assert len(gpd.read_file(out, layer="crossings")) == 5


def test_a_graphml_file_created_meanwhile_is_not_replaced(tmp_path, monkeypatch):
    out = tmp_path / "g.graphml"
    real = nx.write_graphml

    def other_run_finishes_first(G, path, **kw):
        out.write_text("theirs")
        real(G, path, **kw)

    monkeypatch.setattr(nx, "write_graphml", other_run_finishes_first)
    with pytest.raises(OutputExistsError, match="the GraphML file .*g.graphml' was created by another program"):
        write_graphml(nx.path_graph(3), out)
    assert out.read_text() == "theirs" and [p.name for p in tmp_path.iterdir()] == ["g.graphml"]


def test_two_threads_writing_one_path_each_have_their_own_temporary_file(tmp_path):
    out = tmp_path / "review.osm"
    first_wrote, second_done = threading.Event(), threading.Event()
    errors: list[BaseException] = []

    def first(t):
        t.write_bytes(b"A" * 1000)
        first_wrote.set()
        second_done.wait(10)

    def run_first():
        try:
            write_atomically(out, first)
        except BaseException as exc:  # noqa: BLE001 - reported below
            errors.append(exc)

    th = threading.Thread(target=run_first)
    th.start()
    assert first_wrote.wait(10)
    write_atomically(out, lambda t: t.write_bytes(b"B" * 10))  # a second thread, while the first writes
    assert out.read_bytes() == b"B" * 10
    second_done.set()
    th.join(10)
    assert errors == []
    assert out.read_bytes() == b"A" * 1000  # the last writer wins, its file whole
    assert [p.name for p in tmp_path.iterdir()] == ["review.osm"]


@pytest.mark.parametrize("code", [errno.EPERM, errno.EOPNOTSUPP])
def test_without_hard_links_the_move_checks_just_before(tmp_path, monkeypatch, code):
    from zebra_gis.export.atomic import move_into_place

    def no_links(src, dst, **kw):
        raise OSError(code, os.strerror(code))

    monkeypatch.setattr(os, "link", no_links)
    tmp, out = tmp_path / ".x.tmp", tmp_path / "x.txt"
    tmp.write_text("ours")
    move_into_place(tmp, out, overwrite=False)
    assert out.read_text() == "ours" and not tmp.exists()
    tmp.write_text("again")
    with pytest.raises(OutputExistsError):
        move_into_place(tmp, out, overwrite=False)
    assert out.read_text() == "ours" and tmp.exists()  # left for the caller to remove
