"""Windows (and other non-Linux) file-system behaviour, simulated on Linux.

* Without ``overwrite`` the move into place was ``os.link``; on Windows ``CreateHardLinkW``
  fails on FAT32/exFAT (USB sticks, SD cards) and many SMB shares with "Incorrect function"
  (errno EINVAL, not among the "no hard links" errnos), so every CLI output there (``--overwrite``
  not given) failed after all the work: "could not move the finished file onto 'a.gpkg':
  Incorrect function". Windows' ``os.rename`` never replaces a file: it is the move there.
* Windows refuses to replace a file that another program has open (QGIS holds a loaded
  GeoPackage open; the plugin's verify/orientation add a layer to the GeoPackage whose layers
  are loaded): "Access is denied; check the path, disk space and permissions". Now a few tries
  (virus scanners hold new files for a moment), then a message naming the fix.
* The GeoPackage check of ``update=True`` opened ``file:{path}?mode=ro``: a ``#``, ``?`` or
  ``%`` in the name is URI syntax (``run #1.gpkg`` opened ``run ``), so adding a layer to it was
  refused: "exists and is not a GeoPackage" (every platform).
* ``same_file`` compared ``st_ino``, which is 0 on Windows network drives without file ids:
  every existing output there was "the --osm input".
* A summary line naming "Poznań" into a cp1252 stdout (Windows, output redirected) failed with
  exit status 1 after the outputs had been written.
"""

from __future__ import annotations

import errno
import io
import ntpath
import os
import sqlite3
import subprocess
import sys
from pathlib import Path

import geopandas as gpd
import pyogrio
import pytest
from shapely.geometry import Point

from zebra_gis import cli
from zebra_gis.errors import OutputError, OutputExistsError
from zebra_gis.export import atomic
from zebra_gis.export.atomic import check_output_path, move_into_place, same_file, write_atomically
from zebra_gis.export.gpkg import _sqlite_uri, write_geopackage

ROOT = Path(__file__).resolve().parents[1]


def _layer(n: int) -> gpd.GeoDataFrame:
    return gpd.GeoDataFrame({"k": list(range(n))}, geometry=[Point(i, 0) for i in range(n)], crs=4326)


def _winerror(cls: type[OSError], code: int, winerror: int, text: str, src, dst) -> OSError:
    exc = cls(code, text, str(src), None, str(dst))
    exc.winerror = winerror  # type: ignore[attr-defined]
    return exc


@pytest.fixture
def windows(monkeypatch):
    """Windows semantics: no hard links (a FAT/exFAT drive), ``os.rename`` refuses an existing
    target; ``locked`` holds the names another program has open (``os.replace``/``os.rename``
    onto them: PermissionError, WinError 5)."""
    locked: set[str] = set()
    tries: list[str] = []
    real_replace = os.replace

    def link(src, dst, **kw):
        raise _winerror(OSError, errno.EINVAL, 1, "Incorrect function", src, dst)

    def replace(src, dst, **kw):
        tries.append(str(dst))
        if str(dst) in locked and os.path.exists(dst):
            raise _winerror(PermissionError, errno.EACCES, 5, "Access is denied", src, dst)
        real_replace(src, dst)

    def rename(src, dst, **kw):
        if os.path.lexists(dst):
            if str(dst) in locked:
                raise _winerror(PermissionError, errno.EACCES, 5, "Access is denied", src, dst)
            raise _winerror(FileExistsError, errno.EEXIST, 183, "Cannot create a file when that file already exists",
                            src, dst)
        real_replace(src, dst)

    monkeypatch.setattr(atomic, "_WINDOWS", True)
    monkeypatch.setattr(atomic, "_IN_USE_RETRIES_S", (0.0, 0.0, 0.0))
    monkeypatch.setattr(os, "link", link)
    monkeypatch.setattr(os, "replace", replace)
    monkeypatch.setattr(os, "rename", rename)
    return locked, tries


def test_without_overwrite_on_a_windows_fat_drive(tmp_path, windows):
    tmp, out = tmp_path / ".x.tmp", tmp_path / "x.txt"
    tmp.write_text("ours")
    move_into_place(tmp, out, overwrite=False)  # was: OSError [WinError 1] Incorrect function
    assert out.read_text() == "ours" and not tmp.exists()
    tmp.write_text("again")
    with pytest.raises(OutputExistsError, match="was created by another program"):
        move_into_place(tmp, out, overwrite=False)
    assert out.read_text() == "ours" and tmp.exists()  # left for the caller to remove


def test_a_geopackage_on_a_windows_fat_drive_without_overwrite(tmp_path, windows):
    out = tmp_path / "a.gpkg"
    write_geopackage(out, {"crossings": _layer(3)})
    assert len(gpd.read_file(out, layer="crossings")) == 3
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a.gpkg"]


def test_replacing_a_geopackage_open_in_qgis_names_the_fix(tmp_path, windows):
    locked, tries = windows
    out = tmp_path / "a.gpkg"
    write_geopackage(out, {"crossings": _layer(3)})
    before = out.read_bytes()
    locked.add(str(out))
    tries.clear()
    with pytest.raises(OutputError, match=r"^cannot replace the GeoPackage '.*a.gpkg': Windows refused \(Access is "
                                          r"denied\) because another program has it open \(QGIS: remove its layers"):
        write_geopackage(out, {"crossings": _layer(5)}, overwrite=True)
    assert len(tries) == 4  # the first try and 3 more
    assert out.read_bytes() == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a.gpkg"]  # no temporary left
    # the plugin's verify / orientation: a layer added to the GeoPackage whose layers are loaded
    with pytest.raises(OutputError, match=r"^cannot replace the GeoPackage .*close it there and run again"):
        write_geopackage(out, {"verified": _layer(2)}, update=True)
    assert out.read_bytes() == before


def test_replacing_a_file_open_elsewhere_is_one_message(tmp_path, windows):
    locked, _ = windows
    out = tmp_path / "review.osm"
    out.write_text("old")
    locked.add(str(out))
    with pytest.raises(OutputError) as info:
        write_atomically(out, lambda t: t.write_text("new"), option="--out")
    assert str(info.value).startswith(f"cannot replace --out {str(out)!r}: Windows refused")
    assert "choose a writable path" not in str(info.value)  # not wrapped in write_atomically's message
    assert out.read_text() == "old" and [p.name for p in tmp_path.iterdir()] == ["review.osm"]


def test_a_file_held_for_a_moment_is_replaced(tmp_path, windows, monkeypatch):
    tries: list[str] = []
    out = tmp_path / "x.txt"
    out.write_text("old")
    real = os.replace  # (the fixture's, which replaces)

    def busy_twice(src, dst, **kw):  # a virus scanner that has the file open for a moment
        tries.append(str(dst))
        if len(tries) <= 2:
            raise _winerror(PermissionError, errno.EACCES, 32, "The process cannot access the file", src, dst)
        real(src, dst)

    monkeypatch.setattr(os, "replace", busy_twice)
    write_atomically(out, lambda t: t.write_text("new"))
    assert out.read_text() == "new" and len(tries) == 3


def test_a_permission_error_elsewhere_is_tried_once(tmp_path, monkeypatch):
    tries = []

    def denied(src, dst, **kw):
        tries.append(dst)
        raise PermissionError(errno.EACCES, "Permission denied")

    monkeypatch.setattr(os, "replace", denied)
    out = tmp_path / "x.txt"
    out.write_text("old")
    with pytest.raises(OutputError, match="^cannot write .*x.txt: Permission denied; choose a writable path"):
        write_atomically(out, lambda t: t.write_text("new"))
    assert len(tries) == 1


def test_write_together_says_what_was_replaced(tmp_path, windows):
    locked, _ = windows
    for name in ("a.json", "b.csv"):
        (tmp_path / name).write_text("old")
    locked.add(str(tmp_path / "b.csv"))  # open in a spreadsheet
    outputs = [(tmp_path / n, (lambda t: t.write_text("new")), (OSError,)) for n in ("a.json", "b.csv")]
    with pytest.raises(OutputError, match=r"cannot replace the file '.*b.csv': .* \(a.json replaced already\)$"):
        atomic.write_together(outputs, folder=tmp_path)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a.json", "b.csv"]


@pytest.mark.parametrize("name", ["run #1.gpkg", "tile%20x.gpkg", "100% done.gpkg", "a?b.gpkg", "Poznań 2023.gpkg"])
def test_adding_a_layer_to_a_geopackage_whose_name_has_uri_syntax(tmp_path, name):
    out = tmp_path / name
    write_geopackage(out, {"crossings": _layer(3)})
    write_geopackage(out, {"verified": _layer(2)}, update=True)  # was: "exists and is not a GeoPackage"
    assert {"crossings", "verified"} <= {str(n) for n in pyogrio.list_layers(out)[:, 0]}
    con = sqlite3.connect(_sqlite_uri(out), uri=True)
    try:
        assert con.execute("SELECT count(*) FROM verified").fetchone() == (2,)
    finally:
        con.close()


def test_sqlite_uri_forms():
    assert _sqlite_uri("/data/run #1/100%.gpkg") == "file:///data/run%20%231/100%25.gpkg?mode=ro"
    assert _sqlite_uri("C:\\Users\\Zoë\\a?.gpkg", pathmod=ntpath) == "file:///C:/Users/Zo%C3%AB/a%3F.gpkg?mode=ro"
    assert _sqlite_uri("\\\\server\\share\\x.gpkg", pathmod=ntpath, mode="rw") == "file:////server/share/x.gpkg?mode=rw"


def test_same_file_where_the_file_system_has_no_file_ids(tmp_path, monkeypatch):
    src, out = tmp_path / "in.osm", tmp_path / "old.gpkg"
    src.write_text("<osm/>")
    out.write_text("x")
    os.link(src, tmp_path / "hard.osm")
    assert same_file(src, tmp_path / "hard.osm")  # a hard link of the input is the input
    real = os.stat

    def no_ids(p, *a, **kw):  # st_ino 0 (a Windows network drive without file ids)
        st = list(real(p, *a, **kw))
        st[1] = 0
        return os.stat_result(st)

    monkeypatch.setattr(os, "stat", no_ids)
    assert not same_file(out, src)  # was True: every file was "the --osm input"
    assert same_file(tmp_path / "x" / ".." / "in.osm", src)
    assert check_output_path(out, overwrite=True, option="--out", inputs=[("the --osm input", src)]) == out


def test_stdout_without_utf8_escapes_what_it_cannot_write(monkeypatch):
    buf = io.BytesIO()
    out = io.TextIOWrapper(buf, encoding="cp1252")
    monkeypatch.setattr(sys, "stdout", out)
    cli._tolerant_stdout()
    print("Poznań B−A")
    out.flush()
    assert buf.getvalue() == b"Pozna\\u0144 B\\u2212A\n"
    utf8 = io.TextIOWrapper(io.BytesIO(), encoding="utf-8")
    monkeypatch.setattr(sys, "stdout", utf8)
    cli._tolerant_stdout()
    assert utf8.errors == "strict"  # (a UTF-8 stdout is left as it is)


def test_cli_summary_into_a_cp1252_file_is_no_failure(tmp_path):
    folder = tmp_path / "Poznań"
    folder.mkdir()
    env = {**os.environ, "PYTHONIOENCODING": "cp1252", "PYTHONPATH": str(ROOT), "OMP_NUM_THREADS": "1"}
    r = subprocess.run([sys.executable, "-m", "zebra_gis", "roads", "--osm", str(ROOT / "sample_data" / "paris_sample.osm.bz2"),
                        "--out", str(folder / "a.gpkg")], env=env, capture_output=True, timeout=300)
    assert r.returncode == 0, r.stderr.decode("utf-8", "replace")[-2000:]  # was 1: "cannot write 'ń' in charmap"
    assert b"Pozna\\u0144" in r.stdout and b"149 roads" in r.stdout
    assert (folder / "a.gpkg").is_file()


def _plugin_deps():
    import importlib.util

    spec = importlib.util.spec_from_file_location("_zebra_plugin_deps", ROOT / "qgis_plugin" / "zebra_crossings" / "deps.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)  # (stdlib only: no QGIS needed)
    return mod


@pytest.mark.parametrize("system", ["Windows", "Darwin"])
def test_plugin_install_command_keeps_qgis_numpy(monkeypatch, system):
    """``pip install zebra_gis`` alone: the newest opencv-python-headless requires numpy >= 2, so
    pip replaced QGIS's numpy 1.x (its GDAL bindings, scipy, matplotlib are built against it)."""
    import numpy

    deps = _plugin_deps()
    monkeypatch.setattr(deps.platform, "system", lambda: system)
    text = deps.install_instructions()
    command = next(ln for ln in text.splitlines() if "-m pip install zebra_gis" in ln)
    assert command.endswith(f'-m pip install zebra_gis "numpy=={numpy.__version__}"')


def test_a_dangling_symlink_on_windows_is_replaced_without_overwrite(tmp_path, windows):
    """os.rename refuses the name of a dangling symlink (FileExistsError) as it refuses a file;
    check_output_path took it for no file, so it is replaced, not "created by another program"."""
    tmp, out = tmp_path / ".x.tmp", tmp_path / "x.txt"
    out.symlink_to(tmp_path / "gone.txt")
    tmp.write_text("ours")
    move_into_place(tmp, out, overwrite=False)
    assert not out.is_symlink() and out.read_text() == "ours" and not tmp.exists()
