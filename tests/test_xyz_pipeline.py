"""Crossings found through an XYZ tile service agree with those found through the GeoTIFF.

The tiles are cut from (a part of) the sample orthophoto into Web-Mercator tiles at zoom 20 and
served by a loopback server started here; the whole pipeline (shipped models) runs on both.
"""

from __future__ import annotations

import json

import numpy as np
import rasterio
from shapely import STRtree
from test_pipeline import BBOX, OSM, _crop
from test_xyz import _cut_tiles
from tileserver import TileServer

from zebra_gis.imagery.xyz import XYZSource
from zebra_gis.pipeline import detect_crossings


def test_crossings_through_xyz_match_the_geotiff(tmp_path):
    tif = _crop(tmp_path, "part.tif")
    tiles = tmp_path / "tiles"
    n = _cut_tiles(tif, tiles, 20)
    assert n > 10
    with rasterio.open(tif) as ds:
        w, s, e, n_ = rasterio.warp.transform_bounds(ds.crs, 4326, *ds.bounds)
    ref = detect_crossings(osm=OSM, imagery=tif, mode="corridors", bbox=BBOX, crs=None)
    with TileServer(tiles) as srv:
        src = XYZSource(srv.template, cache_dir=tmp_path / "cache", max_zoom=20, bounds=(w, s, e, n_),
                        attribution="synthetic test tiles")
        res = detect_crossings(osm=OSM, imagery=src, mode="corridors", bbox=BBOX, crs=None)
        assert srv.requests_for(prefix="/tiles/")
    assert res.run_info["attribution"] == "synthetic test tiles"
    a = ref.layers["crossings"]
    b = res.layers["crossings"]
    a, b = a[a.verified], b[b.verified]
    assert len(a) >= 3 and abs(len(a) - len(b)) <= 1
    tree = STRtree(b.geometry.to_numpy())
    d, db = [], []
    for p, bearing in zip(a.geometry, a.crossing_bearing_deg, strict=True):
        j = tree.nearest(p)
        d.append(b.geometry.iloc[j].distance(p))
        db.append(abs(((b.crossing_bearing_deg.iloc[j] - bearing) + 90) % 180 - 90))
    d, db = np.array(d), np.array(db)
    print("XYZ vs GeoTIFF: distance m", np.round(d, 3), "bearing deg", np.round(db, 3))
    # every crossing is found through both paths; the footprint (a segmentation) may shift a
    # little after the double resampling UTM -> Web Mercator tiles -> UTM chip (most on a weak
    # detection near the score threshold)
    assert (d < 1.5).all()
    assert np.percentile(d, 90) <= 0.3 and d.max() <= 1.0, d
    assert db.max() <= 1.0, db


def test_cli_detect_with_a_tile_url_and_the_max_tiles_guard(tmp_path):
    import subprocess
    import sys

    tif = _crop(tmp_path, "part.tif")
    tiles = tmp_path / "tiles"
    _cut_tiles(tif, tiles, 20)
    with TileServer(tiles) as srv:
        base = [sys.executable, "-m", "zebra_gis.cli", "detect", "--osm", str(OSM), "--imagery", srv.template,
                "--bbox", ",".join(map(str, BBOX)), "--mode", "intersections", "--max-zoom", "20",
                "--tile-cache", str(tmp_path / "cache")]
        guard = subprocess.run([*base, "--max-tiles", "4", "--out", str(tmp_path / "g.gpkg")],
                               capture_output=True, text=True, timeout=300)
        assert guard.returncode == 1 and "tiles" in guard.stderr and "Traceback" not in guard.stderr
        assert not srv.requests_for(prefix="/tiles/")  # refused before any download
        assert not (tmp_path / "g.gpkg").exists()
        ok = subprocess.run([*base, "--attribution", "test tiles", "--tile-size", "256", "--subdomains", "a, b",
                             "--timeout", "20", "--tile-cache-max-mb", "500", "--out", str(tmp_path / "x.gpkg")],
                            capture_output=True, text=True, timeout=300)
        assert ok.returncode == 0, ok.stderr
        n_first = len(srv.requests_for(prefix="/tiles/"))
        assert n_first > 0
        again = subprocess.run([*base, "--out", str(tmp_path / "y.gpkg")], capture_output=True, text=True, timeout=300)
        assert again.returncode == 0, again.stderr
        assert len(srv.requests_for(prefix="/tiles/")) == n_first  # the cache answered everything
    import sqlite3

    with sqlite3.connect(tmp_path / "x.gpkg") as con:
        info = dict(con.execute("SELECT key, value FROM run_info").fetchall())
    assert info["attribution"] == "test tiles"
    with sqlite3.connect(tmp_path / "x.gpkg") as con:
        described = dict(con.execute("SELECT table_name, description FROM gpkg_contents").fetchall())
    assert "(imagery test tiles)" in described["crossings"] and "test tiles" not in described["roads"]
    stats = json.loads(info["imagery_stats"])  # the zoom and tile size the run read
    assert (stats["max_zoom"], stats["tile_size"]) == (20, 256) and stats["tiles"] > 0


def test_a_tile_service_too_coarse_for_stripes_is_warned_about(tmp_path, caplog):
    """Tiles to zoom 16 only (1.6 m/px at Paris): the same warning as a coarse GeoTIFF (there was
    none: a tile source had no resolution of its own and passed for 0.1 m)."""
    import logging

    tif = _crop(tmp_path, "part.tif")
    for z, coarse in ((16, True), (20, False)):
        tiles = tmp_path / f"tiles{z}"
        _cut_tiles(tif, tiles, z)
        src = XYZSource(str(tiles), cache_dir=tmp_path / f"cache{z}")
        assert src.max_zoom == z
        caplog.clear()
        with caplog.at_level(logging.WARNING, logger="zebra_gis.pipeline"):
            detect_crossings(osm=OSM, imagery=src, mode="intersections", bbox=BBOX, max_chips=1)
        warned = [r for r in caplog.records if "m per pixel" in r.getMessage()]
        assert bool(warned) == coarse, [r.getMessage() for r in caplog.records]
        if coarse:
            assert "1.57 m per pixel" in warned[0].getMessage()   # zoom 16 at 48.86° N
    # a URL without --max-zoom is read at zoom 19 (0.20 m/px here): said, with the option to pass
    _cut_tiles(tif, tmp_path / "tiles19", 19)
    with TileServer(tmp_path / "tiles19") as srv:
        caplog.clear()
        with caplog.at_level(logging.WARNING, logger="zebra_gis.pipeline"), \
                XYZSource(srv.template, cache_dir=tmp_path / "c19") as src:
            detect_crossings(osm=OSM, imagery=src, mode="intersections", bbox=BBOX, max_chips=1)
        assert any("read at zoom 19 (0.20 m/px here), the default for a URL" in r.getMessage()
                   and "--max-zoom" in r.getMessage() for r in caplog.records), caplog.text


def test_tiles_the_service_lacks_are_warned_about_and_summarised(tmp_path, caplog):
    """A third of the tiles answer 404: the run said nothing (0 warnings, '0 without imagery')."""
    import logging

    tif = _crop(tmp_path, "part.tif")
    tiles = tmp_path / "tiles"
    _cut_tiles(tif, tiles, 20)
    files = sorted(tiles.rglob("*.png"))
    for f in files[::3]:
        f.unlink()
    with TileServer(tiles) as srv, XYZSource(srv.template, cache_dir=tmp_path / "c", max_zoom=20) as src:
        with caplog.at_level(logging.WARNING, logger="zebra_gis.pipeline"):
            res = detect_crossings(osm=OSM, imagery=src, mode="intersections", bbox=BBOX, max_chips=3)
    stats = res.run_info["imagery_stats"]
    lost = f"{stats['missing']} of {stats['tiles']} tiles left blank ({stats['missing']} missing)"
    assert stats["missing"] > 0 and stats["failures"] == stats["missing"]
    assert any(lost in r.getMessage() and "partial" in r.getMessage() for r in caplog.records), caplog.text
    assert lost in res.summary()


def test_sigterm_during_slow_downloads_stops_within_one_timeout(tmp_path):
    """A hung tile server: SIGTERM (or Ctrl-C) closes the source, so the downloads in flight end at
    their timeout instead of running every retry (38 s measured with a 10 s timeout)."""
    import signal
    import subprocess
    import sys
    import threading
    import time

    tif = _crop(tmp_path, "part.tif")
    tiles = tmp_path / "tiles"
    _cut_tiles(tif, tiles, 20)
    with TileServer(tiles) as srv:
        for f in tiles.rglob("*.png"):
            srv.always("/tiles/" + f.relative_to(tiles).as_posix(), ("slow", 4))
        proc = subprocess.Popen(
            [sys.executable, "-m", "zebra_gis.cli", "-q", "detect", "--osm", str(OSM), "--imagery", srv.template,
             "--bbox", ",".join(map(str, BBOX)), "--mode", "intersections", "--max-zoom", "20", "--timeout", "1.5",
             "--tile-cache", str(tmp_path / "cache"), "--out", str(tmp_path / "x.gpkg")],
            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
        # each line of stderr with the time it came: the one-line message is written once the
        # downloads have stopped; what follows (the interpreter's exit with torch and GDAL loaded)
        # took 0.7 s idle and up to 2.6 s on a loaded machine, and is no download
        lines: list[tuple[float, str]] = []
        reader = threading.Thread(target=lambda: lines.extend((time.monotonic(), ln) for ln in proc.stderr),
                                  daemon=True)
        reader.start()
        deadline = time.monotonic() + 60
        while not srv.requests_for(prefix="/tiles/") and time.monotonic() < deadline:
            time.sleep(0.2)
        time.sleep(0.5)  # the first attempts in flight; their retries (1.5 s each + backoff) ahead
        assert proc.poll() is None
        t0 = time.monotonic()
        proc.send_signal(signal.SIGTERM)
        proc.wait(timeout=60)
        reader.join(10)
    err = "".join(ln for _, ln in lines)
    said = [t - t0 for t, ln in lines if "interrupted" in ln]
    assert proc.returncode == 143 and said, err
    # the attempts in flight (<= 1.5 s) and the clean-up, not 4 attempts + backoff (9.5 s)
    assert said[0] < 4.0, said
    assert not (tmp_path / "x.gpkg").exists()


def test_a_tile_folder_in_tms_row_order_gets_the_template_hint(tmp_path):
    """gdal2tiles without --xyz writes TMS rows: read as XYZ the imagery lands mirrored across the
    equator, and the error about the OSM data there (the default margin) lacked the {-y} fix."""
    import shutil

    import pytest

    from zebra_gis.errors import EmptyAreaError

    tif = _crop(tmp_path, "part.tif")
    xyz = tmp_path / "xyz"
    _cut_tiles(tif, xyz, 20)
    tms = tmp_path / "tms"
    for f in xyz.rglob("*.png"):
        y = 2**20 - 1 - int(f.stem)
        dst = tms / f.parent.relative_to(xyz) / f"{y}.png"
        dst.parent.mkdir(parents=True, exist_ok=True)
        shutil.copy(f, dst)
    for margin in (300.0, None):  # the margin's error, and the whole file's "does not overlap"
        with pytest.raises(EmptyAreaError, match=r"FOLDER/\{z\}/\{x\}/\{-y\}\.png"):
            detect_crossings(osm=OSM, imagery=str(tms), mode="intersections", osm_margin_m=margin)
    src = XYZSource(str(tms / "{z}" / "{x}" / "{-y}.png"))
    assert src.bounds_lonlat()[1] > 48  # read the right way up


def test_a_world_wide_tile_service_is_not_said_to_reach_beyond_the_osm_data(tmp_path, caplog):
    """Its chips are cut where the roads are; the share beyond the OSM data was measured on the
    roads' bounds plus a 0.01 degree pad (86 % "beyond the OSM data" on every XYZ run)."""
    tif = _crop(tmp_path, "part.tif")
    tiles = tmp_path / "tiles"
    _cut_tiles(tif, tiles, 20)
    caplog.set_level("WARNING", logger="zebra_gis")
    with TileServer(tiles) as srv:
        src = XYZSource(srv.template, cache_dir=tmp_path / "cache", max_zoom=20)  # no bounds: the whole world
        res = detect_crossings(osm=OSM, imagery=src, mode="intersections")  # no bbox either
    assert res.run_info["stat_imagery_beyond_osm_share"] == 0.0 and "beyond the OSM data" not in caplog.text
    assert len(res.layers["crossings"]) >= 1
