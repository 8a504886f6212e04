"""XYZ tile imagery: chips through a loopback tile server agree with the GeoTIFF they were cut from.

Tiles are made by warping a synthetic UTM GeoTIFF (0.1 m/px, painted stripes and a marker at
known world coordinates) into each Web-Mercator tile's ``mercantile.xy_bounds``, and served by
``tests/tileserver.py`` on 127.0.0.1 (no network). Faults are injected at the server.
"""

from __future__ import annotations

import math
import time

import cv2
import mercantile
import numpy as np
import pytest
import rasterio
import rasterio.warp
from affine import Affine
from rasterio.enums import Resampling
from tileserver import TileServer

from zebra_gis.errors import ImageryError, OptionError, ServiceError
from zebra_gis.imagery.geotiff import GeoTiffSource, write_geotiff
from zebra_gis.imagery.xyz import (
    XYZSource,
    ground_resolution,
    is_tile_folder,
    is_xyz_template,
    open_xyz,
    redact_url,
    zoom_for_gsd,
)
from zebra_gis.limits import declared_image_size, image_too_large

UTM = "EPSG:32631"  # Paris
GSD = 0.1
SIZE_PX = 1000  # 100 m square
X0, Y0 = 452_000.0, 5_411_000.0  # top-left corner of the raster (UTM 31N, near lat 48.85)
CX, CY = X0 + 50.0, Y0 - 50.0  # raster centre
MARKER_X = CX + 12.34  # left edge of a bright block (world x, m)
MARKER_Y = CY - 8.76  # top edge of the block (world y, m)
STRIPE_ANGLE = 30.0  # stripes' long axis, degrees clockwise from grid north
STRIPE_C = (CX - 10.0, CY + 10.0)  # centre of the stripe pattern
ZOOM = 20


def _paint() -> np.ndarray:
    rng = np.random.default_rng(7)
    cols = np.arange(SIZE_PX) + 0.5
    xs = X0 + cols * GSD
    ys = Y0 - cols * GSD
    X, Y = np.meshgrid(xs, ys)
    # smooth "asphalt" texture
    noise = cv2.GaussianBlur(rng.normal(0, 1, (SIZE_PX, SIZE_PX)).astype(np.float32), (0, 0), 6)
    base = 90 + 40 * noise / noise.std()
    img = np.repeat(base[:, :, None], 3, axis=2)
    img[:, :, 2] += 15  # a bit bluish
    # zebra: 0.5 m stripes, 1.0 m period, 3 m long, 8 periods, long axis at STRIPE_ANGLE
    a = math.radians(STRIPE_ANGLE)
    u = (X - STRIPE_C[0]) * math.sin(a) + (Y - STRIPE_C[1]) * math.cos(a)  # along the stripes
    v = (X - STRIPE_C[0]) * math.cos(a) - (Y - STRIPE_C[1]) * math.sin(a)  # across
    stripes = (np.abs(u) <= 1.5) & (np.abs(v) <= 4.0) & (np.mod(v, 1.0) < 0.5)
    img[stripes] = 235
    # marker block: x in [MARKER_X, MARKER_X + 6], y in [MARKER_Y - 6, MARKER_Y]
    block = (X >= MARKER_X) & (X <= MARKER_X + 6) & (Y <= MARKER_Y) & (Y >= MARKER_Y - 6)
    img[block] = (250, 40, 40)
    return np.clip(img, 0, 255).astype(np.uint8)


def _cut_tiles(tif, out_dir, zoom: int) -> int:
    """Warp the GeoTIFF into every Web-Mercator tile it touches; RGBA PNGs (alpha = coverage)."""
    with rasterio.open(tif) as ds:
        src = ds.read()
        w, s, e, n = rasterio.warp.transform_bounds(ds.crs, "EPSG:4326", *ds.bounds)
        n_tiles = 0
        for t in mercantile.tiles(w, s, e, n, [zoom]):
            b = mercantile.xy_bounds(t)
            dst_t = Affine((b.right - b.left) / 256, 0, b.left, 0, -(b.top - b.bottom) / 256, b.top)
            rgb = np.zeros((3, 256, 256), np.uint8)
            rasterio.warp.reproject(src, rgb, src_transform=ds.transform, src_crs=ds.crs, dst_transform=dst_t,
                                    dst_crs="EPSG:3857", resampling=Resampling.bilinear)
            alpha = np.zeros((256, 256), np.float32)
            rasterio.warp.reproject(np.ones(src.shape[1:], np.float32), alpha, src_transform=ds.transform,
                                    src_crs=ds.crs, dst_transform=dst_t, dst_crs="EPSG:3857",
                                    resampling=Resampling.bilinear, init_dest_nodata=False)
            bgra = np.dstack([rgb[2], rgb[1], rgb[0], np.where(alpha > 0.999, 255, 0).astype(np.uint8)])
            f = out_dir / str(t.z) / str(t.x) / f"{t.y}.png"
            f.parent.mkdir(parents=True, exist_ok=True)
            cv2.imwrite(str(f), bgra)
            n_tiles += 1
    return n_tiles


@pytest.fixture(scope="module")
def ortho(tmp_path_factory):
    d = tmp_path_factory.mktemp("xyz")
    tif = d / "ortho.tif"
    write_geotiff(tif, _paint(), Affine(GSD, 0, X0, 0, -GSD, Y0), UTM, cog=False, overviews=False)
    tiles = d / "tiles"
    n = _cut_tiles(tif, tiles, ZOOM)
    return {"tif": tif, "tiles": tiles, "n_tiles": n, "dir": d}


@pytest.fixture()
def server(ortho):
    with TileServer(ortho["tiles"]) as srv:
        yield srv


def _src(server, tmp_path, **kw) -> XYZSource:
    opts = dict(cache_dir=tmp_path / "cache", max_zoom=ZOOM, timeout_s=2.0, retries=2, backoff_s=0.01)
    opts.update(kw)
    return XYZSource(server.template, **opts)


def _edge_x(chip, row_from: int, row_to: int) -> float:
    """World x of the dark→red rising edge (red minus green channel), averaged over rows, sub-pixel."""
    img = chip.image.astype(float)
    prof = (img[row_from:row_to, :, 0] - img[row_from:row_to, :, 1]).mean(axis=0)
    half = (prof.max() + np.median(prof)) / 2
    i = int(np.argmax(prof > half))
    col = (i - 1) + (half - prof[i - 1]) / (prof[i] - prof[i - 1]) + 0.5  # pixel centres
    x, _ = chip.pixel_to_world(col, 0)
    return float(x)


def _edge_y(chip, col_from: int, col_to: int) -> float:
    img = chip.image.astype(float)
    prof = (img[:, col_from:col_to, 0] - img[:, col_from:col_to, 1]).mean(axis=1)
    half = (prof.max() + np.median(prof)) / 2
    i = int(np.argmax(prof > half))
    row = (i - 1) + (half - prof[i - 1]) / (prof[i] - prof[i - 1]) + 0.5
    _, y = chip.pixel_to_world(0, row)
    return float(y)


def _tile_path(t: mercantile.Tile) -> str:
    return f"/tiles/{t.z}/{t.x}/{t.y}.png"


# --------------------------------------------------------------------------------------------
# helpers


def test_is_xyz_template_and_folder(ortho, tmp_path):
    assert is_xyz_template("https://a.tile.example.org/{z}/{x}/{y}.png")
    assert is_xyz_template("https://t.example.org/tms/{z}/{x}/{-y}.jpg")
    assert is_xyz_template("https://ecn.t0.tiles.virtualearth.net/tiles/a{q}.jpeg?g=1")
    assert not is_xyz_template("ortho.tif")
    assert not is_xyz_template("https://example.org/{z}/{x}.png")
    assert not is_xyz_template(None)
    assert is_tile_folder(ortho["tiles"])
    assert not is_tile_folder(tmp_path)
    assert not is_tile_folder(ortho["tif"])


def test_zoom_for_gsd_picks_smallest_sufficient_zoom():
    for lat in (0.0, 48.85, 60.17, -33.9):
        for gsd in (0.05, 0.1, 0.3, 1.0, 10.0):
            z = zoom_for_gsd(gsd, lat, max_zoom=30)
            assert ground_resolution(z, lat) <= gsd * (1 + 1e-9)
            assert z == 0 or ground_resolution(z - 1, lat) > gsd
    assert zoom_for_gsd(0.01, 48.85, max_zoom=19) == 19
    assert zoom_for_gsd(5000.0, 48.85) == 5 and zoom_for_gsd(50000.0, 48.85, min_zoom=3) == 3
    # 512-px tiles reach the same resolution one zoom earlier
    assert zoom_for_gsd(0.1, 48.85, tile_size=512, max_zoom=30) == zoom_for_gsd(0.1, 48.85, max_zoom=30) - 1
    # known value: Paris, 0.1 m/px -> zoom 20 (0.0982 m/px)
    assert zoom_for_gsd(0.1, 48.85) == 20
    assert ground_resolution(20, 48.85) == pytest.approx(0.0982, abs=1e-4)


def test_tile_url_placeholders(tmp_path):
    src = XYZSource("https://{s}.t.example.org/{z}/{x}/{y}.png?key=SECRET&style=x", cache_dir=False)
    t = mercantile.Tile(3, 5, 3)
    assert src.tile_url(t) in {f"https://{s}.t.example.org/3/3/5.png?key=SECRET&style=x" for s in "abc"}
    assert "SECRET" not in src.name and "style=x" in src.name
    assert XYZSource("https://t.example.org/{z}/{x}/{-y}.png", cache_dir=False).tile_url(t).endswith("/3/3/2.png")
    # Bing's documented example: tile (3, 5) at level 3 has quadkey "213"
    assert XYZSource("https://t.example.org/a{q}.jpeg", cache_dir=False).tile_url(t).endswith("/a213.jpeg")
    assert redact_url("http://h/{z}/{x}/{y}.png?access_token=abc") == "http://h/{z}/{x}/{y}.png?access_token=***"
    # the keys of real services (Azure Maps, Mapbox-like, S3 presigned, HERE, Maxar) and a password in the URL
    for name in ("subscription-key", "access_key", "api_token", "apiToken", "auth", "client_secret", "password",
                 "X-Amz-Signature", "X-Amz-Credential", "X-Amz-Security-Token", "app_code", "connectId"):
        red = redact_url(f"http://h/{{z}}/{{x}}/{{y}}.png?layer=ortho&{name}=SECRET1")
        assert "SECRET1" not in red and red.endswith(f"layer=ortho&{name}=***"), red
    assert redact_url("http://user:SECRET1@h/{z}/{x}/{y}.png") == "http://***@h/{z}/{x}/{y}.png"
    assert redact_url("http://h/{z}/{x}/{y}.png?key={key}") == "http://h/{z}/{x}/{y}.png?key={key}"
    # a new API key keeps the tile cache: the tiles are the same
    from zebra_gis.imagery.xyz import default_cache_dir

    assert default_cache_dir("http://h/{z}/{x}/{y}.png?key=OLD") == default_cache_dir("http://h/{z}/{x}/{y}.png?key=NEW")
    assert default_cache_dir("http://h/{z}/{x}/{y}.png?layer=a") != default_cache_dir("http://h/{z}/{x}/{y}.png?layer=b")
    assert XYZSource("https://t.example.org/{z}/{x}/{y}.png", cache_dir=False).max_zoom_assumed
    assert not XYZSource("https://t.example.org/{z}/{x}/{y}.png", cache_dir=False, max_zoom=20).max_zoom_assumed
    with pytest.raises(FileNotFoundError):
        XYZSource(tmp_path / "nope")


# --------------------------------------------------------------------------------------------
# agreement with the GeoTIFF


def test_chip_through_xyz_matches_geotiff(ortho, server, tmp_path):
    with GeoTiffSource(ortho["tif"]) as tif, _src(server, tmp_path) as xyz:
        kw = dict(size_m=40.0, gsd=GSD, crs=UTM)
        c_tif = tif.read_chip((CX, CY), **kw)
        c_xyz = xyz.read_chip((CX, CY), **kw)
        assert xyz.attribution is None and xyz.crs.to_epsg() == 3857
    assert c_xyz.image.shape == c_tif.image.shape == (400, 400, 3)
    assert c_xyz.valid.all() and c_tif.valid.all()
    assert c_xyz.transform == c_tif.transform and c_xyz.crs == c_tif.crs
    diff = np.abs(c_xyz.image.astype(int) - c_tif.image.astype(int))
    assert diff.mean() < 4.0, diff.mean()
    # marker edges at known world coordinates (rows/cols through the block's middle)
    col_l, row_t = c_tif.world_to_pixel(MARKER_X + 3, MARKER_Y - 3)
    r0, r1 = int(row_t) - 15, int(row_t) + 15
    c0, c1 = int(col_l) - 15, int(col_l) + 15
    for chip in (c_tif, c_xyz):
        assert abs(_edge_x(chip, r0, r1) - MARKER_X) < 0.1
        assert abs(_edge_y(chip, c0, c1) - MARKER_Y) < 0.1
    assert abs(_edge_x(c_xyz, r0, r1) - _edge_x(c_tif, r0, r1)) < 0.3
    assert abs(_edge_y(c_xyz, c0, c1) - _edge_y(c_tif, c0, c1)) < 0.3
    n_tiles = len(server.requests_for(prefix="/tiles/"))
    assert 4 <= n_tiles <= 9  # 40 m at zoom 20 (25.1 m tiles): 2x2..3x3 tiles


def test_orientation_through_both_paths_agrees(ortho, server, tmp_path):
    from zebra_gis.orientation import estimate_orientation

    with GeoTiffSource(ortho["tif"]) as tif, _src(server, tmp_path) as xyz:
        kw = dict(size_m=14.0, gsd=GSD, crs=UTM)
        c_tif = tif.read_chip(STRIPE_C, **kw)
        c_xyz = xyz.read_chip(STRIPE_C, **kw)
    a_tif = estimate_orientation(c_tif).stripe_angle_deg
    a_xyz = estimate_orientation(c_xyz).stripe_angle_deg

    def d(a, b):
        return abs((a - b + 90) % 180 - 90)

    assert d(a_tif, a_xyz) < 1.0, (a_tif, a_xyz)
    assert d(a_tif, STRIPE_ANGLE) < 1.0 and d(a_xyz, STRIPE_ANGLE) < 1.0

    # independent check with image moments of the bright stripe pixels
    def moments_angle(chip):
        g = chip.image[:, :, 1].astype(float)
        rr, cc = np.nonzero(g > 200)
        cov = np.cov(np.vstack([cc - cc.mean(), rr - rr.mean()]))
        w, v = np.linalg.eigh(cov)
        dc, dr = v[:, 1]  # major axis: across the stripe group (8 m) > along (3 m)
        across = math.degrees(math.atan2(dc, -dr)) % 180
        return (across + 90) % 180

    assert d(moments_angle(c_tif), moments_angle(c_xyz)) < 1.0


def test_local_tile_folder_gives_the_same_chip(ortho, server, tmp_path):
    with _src(server, tmp_path) as net, open_xyz(ortho["tiles"]) as local:
        assert local.max_zoom == ZOOM and local.cache_dir is None
        a = net.read_chip((CX, CY), size_m=20.0, gsd=GSD, crs=UTM)
        b = local.read_chip((CX, CY), size_m=20.0, gsd=GSD, crs=UTM)
        assert np.array_equal(a.image, b.image)
        assert local.stats["requests"] == 0 and local.stats["files"] > 0
        # folder extent = the tiles present: a chip 1 km away lies outside, no file read
        w, s, e, n = local.bounds_lonlat()
        assert e - w < 0.01 and n - s < 0.01
        files = local.stats["files"]
        far = local.read_chip((CX + 1000, CY), size_m=20.0, gsd=GSD, crs=UTM)
        assert not far.valid.any() and local.stats["files"] == files
        assert local.coverage_fraction((CX + 1000, CY), 20.0, UTM) == 0.0
        assert local.covers((CX, CY), 20.0, UTM)


def test_edge_of_imagery_alpha_is_invalid(ortho, server, tmp_path):
    with _src(server, tmp_path) as xyz, GeoTiffSource(ortho["tif"]) as tif:
        # a chip half outside the GeoTIFF: the tiles there have alpha 0
        c_x = xyz.read_chip((X0, CY), size_m=20.0, gsd=GSD, crs=UTM)
        c_t = tif.read_chip((X0, CY), size_m=20.0, gsd=GSD, crs=UTM)
    frac_x, frac_t = c_x.valid.mean(), c_t.valid.mean()
    assert 0.4 < frac_x < 0.5 and abs(frac_x - frac_t) < 0.02
    assert (c_x.image[~c_x.valid] == 0).all()


def _tiff_tiles(src_dir, out_dir, *, grey_alpha: bool) -> None:
    """Re-encode the RGBA PNG tiles as TIFFs (named .png: the server and the decoder go by the bytes):
    2 samples (grey + alpha) or 4 (RGBA)."""
    from rasterio.io import MemoryFile

    for f in src_dir.rglob("*.png"):
        bgra = cv2.imread(str(f), cv2.IMREAD_UNCHANGED)
        grey = cv2.cvtColor(bgra[:, :, :3], cv2.COLOR_BGR2GRAY)
        bands = [grey, bgra[:, :, 3]] if grey_alpha else [bgra[:, :, 2], bgra[:, :, 1], bgra[:, :, 0], bgra[:, :, 3]]
        with MemoryFile() as mem:
            with pytest.warns(rasterio.errors.NotGeoreferencedWarning), mem.open(
                    driver="GTiff", width=256, height=256, count=len(bands), dtype="uint8",
                    photometric="MINISBLACK" if grey_alpha else "RGB") as ds:
                ds.write(np.stack(bands))
            data = mem.read()
        out = out_dir / f.relative_to(src_dir)
        out.parent.mkdir(parents=True, exist_ok=True)
        out.write_bytes(data)


def test_grey_alpha_tiff_tiles_keep_their_alpha(ortho, tmp_path):
    """2-sample TIFF tiles (grey + alpha): OpenCV decodes them as one grey channel; the alpha was
    dropped and a chip half outside the imagery was 97.8 % valid (the RGBA TIFF tiles: 49.8 %)."""
    fracs = {}
    for grey_alpha in (True, False):
        tiles = tmp_path / f"tiff{int(grey_alpha)}"
        _tiff_tiles(ortho["tiles"], tiles, grey_alpha=grey_alpha)
        with TileServer(tiles) as srv, _src(srv, tmp_path / f"c{int(grey_alpha)}") as xyz:
            chip = xyz.read_chip((X0, CY), size_m=20.0, gsd=GSD, crs=UTM)
            st = xyz.stats
            assert (st["requests"], st["missing"], st["corrupt"]) == (4, 2, 0)  # 2 tiles lie beyond the imagery
        fracs[grey_alpha] = chip.valid.mean()
        if grey_alpha:
            assert (chip.image[~chip.valid] == 0).all()
            assert (chip.image[:, :, 0] == chip.image[:, :, 2]).all()  # grey
    assert 0.45 < fracs[True] < 0.52 and fracs[True] == fracs[False]  # 0.498 both; 0.978 before


# --------------------------------------------------------------------------------------------
# cache, guard, headers, concurrency


def test_cache_second_run_sends_no_request(server, tmp_path):
    with _src(server, tmp_path) as a:
        c1 = a.read_chip((CX, CY), size_m=30.0, gsd=GSD, crs=UTM)
        n = len(server.log)
        assert n > 0 and a.stats["requests"] == n and a.stats["cache_hits"] == 0 and a.stats["bytes"] > 0
    cached = sorted((tmp_path / "cache").rglob("*.tile"))
    assert len(cached) == n and not list((tmp_path / "cache").rglob("*.tmp"))
    server.reset_log()
    with _src(server, tmp_path) as b:  # a new source = a restart
        c2 = b.read_chip((CX, CY), size_m=30.0, gsd=GSD, crs=UTM)
        assert b.stats["requests"] == 0 and b.stats["cache_hits"] == n
    assert server.log == []
    assert np.array_equal(c1.image, c2.image)


def test_a_cache_that_cannot_be_written_leaves_no_temporary_file_and_warns_once(server, tmp_path, caplog):
    """Every tile's cache file blocked (here a folder in its place; a full disk fails the same way
    after the temporary file was begun): the run goes on uncached, one warning (one per tile before,
    thousands on a city) and no temporary file left (98 on a full 1 MB disk before)."""
    with _src(server, tmp_path) as a:
        c1 = a.read_chip((CX, CY), size_m=30.0, gsd=GSD, crs=UTM)
    tiles = sorted((tmp_path / "cache").rglob("*.tile"))
    assert len(tiles) > 3
    for f in tiles:
        f.unlink()
        f.mkdir()  # os.replace(temporary file, folder) fails: IsADirectoryError
    caplog.set_level("WARNING", logger="zebra_gis.imagery.xyz")
    with _src(server, tmp_path) as b:
        c2 = b.read_chip((CX, CY), size_m=30.0, gsd=GSD, crs=UTM)
        assert b.stats["requests"] == len(tiles)
    assert np.array_equal(c1.image, c2.image)
    said = [r.getMessage() for r in caplog.records if "cannot write tile cache" in r.getMessage()]
    assert len(said) == 1 and "going on without caching" in said[0], said
    assert [p.name for p in (tmp_path / "cache").rglob("*") if p.is_file()] == ["zebra_gis_tile_cache.json"]


def test_a_damaged_cache_file_is_fetched_again_in_the_same_run(server, tmp_path):
    """A cached tile cut in half (a crash mid-write by another tool, a bad disk): fetched again at
    once, not reported corrupt until the next run."""
    with _src(server, tmp_path) as a:
        c1 = a.read_chip((CX, CY), size_m=30.0, gsd=GSD, crs=UTM)
    t = _center_tile()
    f = tmp_path / "cache" / str(t.z) / str(t.x) / f"{t.y}.tile"
    f.write_bytes(f.read_bytes()[: len(f.read_bytes()) // 2])
    server.reset_log()
    with _src(server, tmp_path) as b:
        c2 = b.read_chip((CX, CY), size_m=30.0, gsd=GSD, crs=UTM)
        assert b.stats["corrupt"] == 0 and b.stats["failures"] == 0 and b.stats["requests"] == 1
    assert [r[1] for r in server.log] == [_tile_path(t)]
    assert c2.valid.all() and np.array_equal(c1.image, c2.image)


def _tile_files(folder) -> dict[str, int]:
    return {str(p.relative_to(folder)): p.stat().st_size for p in folder.rglob("*.tile")}


def test_the_cache_bound_removes_the_least_recently_used_tiles(server, tmp_path):
    """Three areas cached, the first read again (used): a bound below the total removes the
    tiles of the area not used since, keeps those used and those just written."""
    import os

    from zebra_gis.imagery.xyz import CACHE_MARKER

    cache = tmp_path / "cache"
    west, east, north = (CX - 30.0, CY), (CX + 30.0, CY), (CX, CY + 30.0)
    with _src(server, tmp_path) as a:
        a.read_chip(west, size_m=20.0, gsd=GSD, crs=UTM)
    t_west = _tile_files(cache)
    with _src(server, tmp_path) as b:
        b.read_chip(east, size_m=20.0, gsd=GSD, crs=UTM)
    t_east = {k: v for k, v in _tile_files(cache).items() if k not in t_west}
    assert t_east  # tiles only the east chip needs
    # what else lives in the folder is never the cache's to remove: a user's file, an empty folder,
    # a remembered 404 (no bytes; it expires by its age)
    foreign = cache / "ortho.tif"
    foreign.write_bytes(b"\0" * 300_000)
    (cache / "notes").mkdir()
    marker_404 = next(iter(t_east)).rsplit("/", 1)[0]
    missing = cache / marker_404 / "999.missing"
    missing.write_bytes(b"")
    old = time.time() - 3600
    for p in [*cache.rglob("*.tile"), foreign, missing]:
        os.utime(p, (old - 86400, old - 86400) if p in (foreign, missing) else (old, old))
    with _src(server, tmp_path) as c:  # reads the west tiles from the cache: used now
        c.read_chip(west, size_m=20.0, gsd=GSD, crs=UTM)
        assert c.stats["requests"] == 0 and c.stats["cache_pruned"] == 0
    before = _tile_files(cache)
    t_north = None
    kept_mb = None
    with _src(server, tmp_path) as d:
        d.read_chip(north, size_m=20.0, gsd=GSD, crs=UTM)
        t_north = {k: v for k, v in _tile_files(cache).items() if k not in before}
        assert t_north and d.stats["requests"] == len(t_north)
        keep = {**t_west, **t_north}
        kept_mb = sum(keep.values()) / 1e6
        d.cache_max_mb = kept_mb / 0.9  # the bound that fits the used and new tiles exactly
        total = sum(_tile_files(cache).values()) / 1e6
        assert total > d.cache_max_mb  # over it: the close prunes
    after = _tile_files(cache)
    assert set(keep) <= set(after)  # used recently or just written: kept
    assert not set(t_east) & set(after)  # not used since: removed
    assert d.stats["cache_pruned"] == len(t_east) and sum(after.values()) / 1e6 <= kept_mb + 1e-9
    assert (cache / CACHE_MARKER).exists() and foreign.exists() and (cache / "notes").is_dir() and missing.exists()
    # through the option: a run under its bound prunes nothing
    with _src(server, tmp_path, cache_max_mb=1000.0) as e:
        e.read_chip(east, size_m=20.0, gsd=GSD, crs=UTM)
        assert e.stats["requests"] == len(t_east)
    assert e.stats["cache_pruned"] == 0 and set(t_east) <= set(_tile_files(cache))


def test_the_per_user_cache_is_bounded_over_all_its_services(server, tmp_path, monkeypatch):
    import os

    from zebra_gis.imagery.xyz import DEFAULT_CACHE_MAX_MB, default_cache_dir, prune_tile_cache

    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "xdg"))
    root = tmp_path / "xdg" / "zebra_gis" / "tiles"
    other = root / "0123456789abcdef" / "19" / "1" / "2.tile"  # an old tile of another service
    other.parent.mkdir(parents=True)
    other.write_bytes(b"x" * 200_000)
    stale = root / "0123456789abcdef" / "19" / "1" / ".3.tile.abcd1234.tmp"  # an interrupted write
    stale.write_bytes(b"y" * 10)
    old = time.time() - 7200
    for p in (other, stale):
        os.utime(p, (old, old))
    assert XYZSource(server.template).cache_max_mb == DEFAULT_CACHE_MAX_MB
    assert _src(server, tmp_path).cache_max_mb is None  # an explicit folder: no bound unless given
    with XYZSource(server.template, max_zoom=ZOOM, cache_max_mb=0.6) as src:
        src.read_chip((CX, CY), size_m=20.0, gsd=GSD, crs=UTM)
        mine = default_cache_dir(server.template)
        assert mine.parent == root and sum(_tile_files(mine).values()) < 0.54e6  # the bound fits this run
    assert not other.exists() and not stale.exists() and not other.parent.exists()
    assert src.stats["cache_pruned"] == 2 and _tile_files(mine)
    with pytest.raises(OptionError, match="max_mb=0 must be a number > 0"):
        prune_tile_cache(root, max_mb=0)
    with pytest.raises(OptionError, match="max_mb"):
        prune_tile_cache(root, max_mb="1")
    for bad in (-1, "500", float("nan")):
        with pytest.raises(OptionError, match="cache_max_mb"):
            XYZSource(server.template, cache_max_mb=bad)


def test_the_repeated_image_table_is_bounded(server, tmp_path, monkeypatch):
    import zebra_gis.imagery.xyz as xyz_mod

    monkeypatch.setattr(xyz_mod, "_DIGESTS_KEPT", 3)
    with _src(server, tmp_path, cache_dir=False) as src:
        chip = src.read_chip((CX, CY), size_m=40.0, gsd=GSD, crs=UTM)
        assert src.stats["tiles"] > 3 and len(src._first_address) == 3
        assert src.stats["placeholder"] == 0 and chip.valid.mean() > 0.99


def test_zoom_for_gsd_refuses_nan():
    for bad in (float("nan"), 0.0, -0.1):
        with pytest.raises(OptionError, match="gsd must be positive"):
            zoom_for_gsd(bad, 48.0)


def test_max_tiles_guard(server, tmp_path):
    with _src(server, tmp_path, max_tiles=16) as xyz:
        with pytest.raises(ImageryError, match=r"needs \d+ tiles at zoom 20.*max_tiles=16") as ei:
            xyz.read_chip((CX, CY), size_m=200.0, gsd=GSD, crs=UTM)
        n = int(str(ei.value).split("needs ")[1].split()[0])
        assert n > 16 and "\n" not in str(ei.value) and f"max_tiles={n}" in str(ei.value)
        z, tiles = xyz.plan_chip((CX, CY), size_m=200.0, gsd=1.0, crs=UTM)  # coarser: fits
        assert z == 17 and len(tiles) <= 16
    assert server.log == []  # nothing downloaded


# UTM 60S at lat -16.8 (Fiji): the antimeridian runs through this raster's middle (x = 819 789 m)
DL_CRS = "EPSG:32760"
DL_X0, DL_Y0 = 819_740.0, 8_140_200.0


def test_a_chip_across_the_antimeridian_matches_the_geotiff(tmp_path):
    """Tiles x = 2**z - 1 (lon < 180) and x = 0 (lon > -180) make one chip; the tiles beside it only."""
    tif_path = tmp_path / "dateline.tif"
    write_geotiff(tif_path, _paint(), Affine(GSD, 0, DL_X0, 0, -GSD, DL_Y0), DL_CRS, cog=False, overviews=False)
    _cut_tiles(tif_path, tmp_path / "tiles", ZOOM)
    cols = {int(p.name) for p in (tmp_path / "tiles" / str(ZOOM)).iterdir()}
    assert {0, 2**ZOOM - 1} <= cols  # imagery on both sides of the antimeridian
    dx, dy = DL_X0 - X0, DL_Y0 - Y0  # the same painting, moved
    centre = (CX + dx, CY + dy)
    kw = dict(size_m=40.0, gsd=GSD, crs=DL_CRS)
    with TileServer(tmp_path / "tiles") as srv, GeoTiffSource(tif_path) as tif, _src(srv, tmp_path) as xyz:
        z, tiles = xyz.plan_chip(centre, **kw)
        assert z == ZOOM and 4 <= len(tiles) <= 9, len(tiles)  # not the tiles around the world
        assert {t.x for t in tiles} & {0, 2**ZOOM - 1} == {0, 2**ZOOM - 1}
        assert xyz.coverage_fraction(centre, 40.0, DL_CRS) == pytest.approx(1.0)
        c_xyz = xyz.read_chip(centre, **kw)
        c_tif = tif.read_chip(centre, **kw)
        assert len(srv.requests_for(prefix="/tiles/")) == len(tiles)
    assert c_xyz.valid.all() and c_xyz.transform == c_tif.transform
    diff = np.abs(c_xyz.image.astype(int) - c_tif.image.astype(int))
    assert diff.mean() < 4.0, diff.mean()
    # the marker lies east of the antimeridian (lon -179.9998), its edges where the GeoTIFF has them
    col_l, row_t = c_tif.world_to_pixel(MARKER_X + dx + 3, MARKER_Y + dy - 3)
    r0, r1 = int(row_t) - 15, int(row_t) + 15
    c0, c1 = int(col_l) - 15, int(col_l) + 15
    assert abs(_edge_x(c_xyz, r0, r1) - (MARKER_X + dx)) < 0.1
    assert abs(_edge_y(c_xyz, c0, c1) - (MARKER_Y + dy)) < 0.1
    # and the stripes west of it (lon 179.9997): the same pixels
    sc, sr = (int(v) for v in c_tif.world_to_pixel(STRIPE_C[0] + dx, STRIPE_C[1] + dy))
    win = (slice(sr - 30, sr + 30), slice(sc - 30, sc + 30))
    a, b = (c.image[win].astype(float).mean(axis=2).ravel() for c in (c_xyz, c_tif))
    assert np.corrcoef(a, b)[0, 1] > 0.9  # the GeoTIFF chip against itself 1 px (0.1 m) off: 0.74


def test_user_agent_headers_and_bounded_concurrency(ortho, server, tmp_path):
    for t in mercantile.tiles(*_lonlat_box(40.0), [ZOOM]):
        server.always(_tile_path(t), ("slow", 0.15))
    with _src(server, tmp_path, user_agent="zebra-test/1.0", headers={"X-Api": "k"}, max_concurrency=2) as xyz:
        xyz.read_chip((CX, CY), size_m=40.0, gsd=GSD, crs=UTM)
    assert 4 <= len(server.log)
    assert all(h.get("User-Agent") == "zebra-test/1.0" and h.get("X-Api") == "k" for *_, h in server.log)
    assert server.max_inflight == 2


def _lonlat_box(size_m: float, center=(CX, CY)):
    from pyproj import Transformer

    tr = Transformer.from_crs(UTM, 4326, always_xy=True)
    h = size_m / 2 + 1.0
    lon, lat = tr.transform([center[0] - h, center[0] + h], [center[1] - h, center[1] + h])
    return min(lon), min(lat), max(lon), max(lat)


# --------------------------------------------------------------------------------------------
# faults


def _center_tile(center=(CX, CY)) -> mercantile.Tile:
    from pyproj import Transformer

    lon, lat = Transformer.from_crs(UTM, 4326, always_xy=True).transform(*center)
    return mercantile.tile(lon, lat, ZOOM)


def _tile_mask_in_chip(chip, t: mercantile.Tile) -> np.ndarray:
    """Chip pixels whose centres lie well inside tile ``t`` (1 px margin)."""
    from pyproj import Transformer

    cols, rows = np.meshgrid(np.arange(chip.width) + 0.5, np.arange(chip.height) + 0.5)
    x, y = chip.pixel_to_world(cols, rows)
    mx, my = Transformer.from_crs(UTM, 3857, always_xy=True).transform(x, y)
    b = mercantile.xy_bounds(t)
    m = 0.2
    return (mx > b.left + m) & (mx < b.right - m) & (my > b.bottom + m) & (my < b.top - m)


def test_404_tile_becomes_no_imagery(server, tmp_path):
    t = _center_tile()
    server.always(_tile_path(t), 404)
    with _src(server, tmp_path) as xyz:
        chip = xyz.read_chip((CX, CY), size_m=30.0, gsd=GSD, crs=UTM)
        assert xyz.stats["failures"] == 1 and xyz.stats["missing"] == 1 and xyz.stats["retries"] == 0
    inside = _tile_mask_in_chip(chip, t)
    assert inside.sum() > 1000
    assert not chip.valid[inside].any() and (chip.image[inside] == 0).all()
    assert chip.valid[~inside].mean() > 0.95
    # the 404 is remembered in the cache: a second run asks for nothing
    server.reset_log()
    with _src(server, tmp_path) as again:
        chip2 = again.read_chip((CX, CY), size_m=30.0, gsd=GSD, crs=UTM)
        assert again.stats["requests"] == 0 and again.stats["missing"] == 1
    assert server.log == [] and np.array_equal(chip2.valid, chip.valid)
    # ... for 30 days: an older marker is asked again, and the service has the tile by now
    import os
    import time

    from zebra_gis.imagery.xyz import MISSING_MAX_AGE_S

    (marker,) = (tmp_path / "cache").rglob("*.missing")
    old = time.time() - MISSING_MAX_AGE_S - 60
    os.utime(marker, (old, old))
    server.always(_tile_path(t), None)
    with _src(server, tmp_path) as later:
        chip3 = later.read_chip((CX, CY), size_m=30.0, gsd=GSD, crs=UTM)
        assert later.stats["requests"] == 1 and later.stats["missing"] == 0
    assert chip3.valid[inside].all() and not marker.exists()


def test_placeholder_tiles_are_no_imagery(server, tmp_path):
    """A service answering "no imagery here" with HTTP 200 and an image: one colour, or one picture
    (grey with a message) for many addresses. Those pixels are no data, counted, and the summary
    says so; real tiles around them stay imagery."""
    from zebra_gis.pipeline import tile_losses

    with _src(server, tmp_path) as probe:
        _, tiles = probe.plan_chip((CX, CY), size_m=30.0, gsd=GSD, crs=UTM)
    assert len(tiles) >= 4
    grey, msg_a, msg_b = tiles[0], tiles[1], tiles[2]
    ok, png = cv2.imencode(".png", np.full((256, 256, 3), 205, np.uint8))
    server.route(_tile_path(grey), png.tobytes(), content_type="image/png")
    notice = np.full((256, 256, 3), 230, np.uint8)
    cv2.putText(notice, "Map data not yet available", (8, 128), cv2.FONT_HERSHEY_SIMPLEX, 0.45, (90, 90, 90), 1)
    ok, jpg = cv2.imencode(".jpg", notice)
    for t in (msg_a, msg_b):
        server.route(_tile_path(t), jpg.tobytes(), content_type="image/jpeg")
    with _src(server, tmp_path) as xyz:
        chip = xyz.read_chip((CX, CY), size_m=30.0, gsd=GSD, crs=UTM)
        kinds = {r.tile: r.kind for r in xyz.fetch_tiles(tiles)}
        stats = dict(xyz.stats)
    assert kinds[grey] == kinds[msg_a] == kinds[msg_b] == "placeholder"
    assert all(kinds[t] == "ok" for t in tiles[3:])
    assert stats["placeholder"] == 6 and stats["failures"] == 6  # two reads of three tiles
    for t in (grey, msg_a, msg_b):
        inside = _tile_mask_in_chip(chip, t)
        if inside.any():
            assert not chip.valid[inside].any()
    real = np.zeros(chip.valid.shape, bool)
    for t in tiles[3:]:
        real |= _tile_mask_in_chip(chip, t)
    assert real.sum() > 1000 and chip.valid[real].all()
    assert "(6 placeholder)" in tile_losses(stats)
    # the cached placeholders are judged again from the cache: still no imagery, nothing asked
    server.log.clear()
    with _src(server, tmp_path) as again:
        assert {r.tile: r.kind for r in again.fetch_tiles([grey, msg_a, msg_b])} == {
            grey: "placeholder", msg_a: "placeholder", msg_b: "placeholder"}
    assert server.log == []


def test_all_tiles_404_gives_a_chip_without_valid_pixels(server, tmp_path):
    with _src(server, tmp_path) as xyz:
        chip = xyz.read_chip((CX + 5000, CY), size_m=30.0, gsd=GSD, crs=UTM)  # no tiles there
    assert not chip.valid.any() and chip.image.max() == 0
    assert xyz.stats["missing"] == xyz.stats["failures"] == xyz.stats["tiles"] > 0


def test_500_then_success_is_retried(server, tmp_path):
    t = _center_tile()
    with _src(server, tmp_path / "ref") as ref:
        good = ref.read_chip((CX, CY), size_m=30.0, gsd=GSD, crs=UTM)
    server.reset_log()
    server.inject(_tile_path(t), 500, 503)
    with _src(server, tmp_path, backoff_s=0.05) as xyz:
        chip = xyz.read_chip((CX, CY), size_m=30.0, gsd=GSD, crs=UTM)
        assert xyz.stats["retries"] == 2 and xyz.stats["failures"] == 0
    assert len(server.requests_for(_tile_path(t))) == 3
    times = [r[2] for r in server.requests_for(_tile_path(t))]
    assert times[1] - times[0] >= 0.045 and times[2] - times[1] >= 0.095  # exponential backoff
    assert np.array_equal(chip.image, good.image) and chip.valid.all()


def test_429_retry_after_is_respected(server, tmp_path):
    t = _center_tile()
    server.inject(_tile_path(t), ("status", 429, {"Retry-After": "1"}))
    with _src(server, tmp_path, backoff_s=0.01) as xyz:
        chip = xyz.read_chip((CX, CY), size_m=10.0, gsd=GSD, crs=UTM)
        assert xyz.stats["retries"] == 1 and xyz.stats["failures"] == 0
    times = [r[2] for r in server.requests_for(_tile_path(t))]
    assert len(times) == 2 and times[1] - times[0] >= 0.95
    assert chip.valid.all()


def test_a_long_retry_after_fails_at_once_and_close_ends_the_waits(server, tmp_path):
    import threading

    t = _center_tile()
    # Retry-After: 3600 (beyond max_retry_after_s 60): a rate limit reported at once, not 4 waits of 60 s
    server.always(_tile_path(t), ("status", 429, {"Retry-After": "3600"}))
    with _src(server, tmp_path) as xyz:
        t0 = time.monotonic()
        res = xyz.fetch_tile(t)
        assert time.monotonic() - t0 < 2.0
        assert res.kind == "unreachable" and "rate-limited" in res.detail and "3600 s" in res.detail
    assert len(server.requests_for(_tile_path(t))) == 1
    # a 503 retried with 30 s backoff: closing the source (Ctrl-C in the CLI) ends the wait at once
    server.always(_tile_path(t), 503)
    xyz = _src(server, tmp_path / "b", backoff_s=30.0, retries=3)
    out = []
    worker = threading.Thread(target=lambda: out.append(xyz.fetch_tile(t)))
    t0 = time.monotonic()
    worker.start()
    time.sleep(0.5)
    xyz.close()
    worker.join(timeout=10)
    assert not worker.is_alive() and time.monotonic() - t0 < 3.0
    assert out[0].kind == "unreachable" and "closed" in out[0].detail
    server.always(_tile_path(t), None)


def test_slow_tile_is_retried_then_fails_cleanly(server, tmp_path):
    t = _center_tile()
    server.inject(_tile_path(t), ("slow", 1.0))  # once: the retry succeeds
    with _src(server, tmp_path, timeout_s=0.3) as xyz:
        t0 = time.monotonic()
        chip = xyz.read_chip((CX, CY), size_m=30.0, gsd=GSD, crs=UTM)
        assert time.monotonic() - t0 < 5.0
        assert xyz.stats["retries"] == 1 and xyz.stats["failures"] == 0 and chip.valid.all()
    # permanently slow: gives up after retries, the tile is blank, the rest is fine
    server.always(_tile_path(t), ("slow", 1.0))
    with _src(server, tmp_path / "other", timeout_s=0.3, retries=1) as xyz:
        t0 = time.monotonic()
        chip = xyz.read_chip((CX, CY), size_m=30.0, gsd=GSD, crs=UTM)
        elapsed = time.monotonic() - t0
        assert xyz.stats["failures"] == 1 and xyz.stats["retries"] == 1
    assert elapsed < 3.0
    inside = _tile_mask_in_chip(chip, t)
    assert not chip.valid[inside].any() and chip.valid[~inside].mean() > 0.95


def test_truncated_png_is_no_imagery_and_not_cached(server, tmp_path):
    t = _center_tile()
    server.inject(_tile_path(t), "truncate")
    with _src(server, tmp_path) as xyz:
        chip = xyz.read_chip((CX, CY), size_m=30.0, gsd=GSD, crs=UTM)
        assert xyz.stats["corrupt"] == 1 and xyz.stats["failures"] == 1
    inside = _tile_mask_in_chip(chip, t)
    assert not chip.valid[inside].any()
    assert not (tmp_path / "cache" / str(t.z) / str(t.x) / f"{t.y}.tile").exists()
    server.reset_log()
    with _src(server, tmp_path) as again:  # fetched again (and now fine)
        chip2 = again.read_chip((CX, CY), size_m=30.0, gsd=GSD, crs=UTM)
    assert [r[1] for r in server.log] == [_tile_path(t)] and chip2.valid.all()


def test_unreachable_service_raises_service_error(tmp_path):
    import socket

    with socket.socket() as s:  # a free port nobody listens on
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    src = XYZSource(f"http://127.0.0.1:{port}/{{z}}/{{x}}/{{y}}.png", cache_dir=tmp_path / "c",
                    retries=1, backoff_s=0.01, timeout_s=1.0)
    t0 = time.monotonic()
    with src, pytest.raises(ServiceError, match=r"cannot reach 127\.0\.0\.1: .*use a local GeoTIFF") as ei:
        src.read_chip((CX, CY), size_m=20.0, gsd=GSD, crs=UTM)
    assert "\n" not in str(ei.value) and time.monotonic() - t0 < 5.0
    assert isinstance(ei.value, ConnectionError)


def test_server_errors_after_first_success_blank_tiles_only(server, tmp_path):
    with _src(server, tmp_path, retries=0) as xyz:
        assert xyz.read_chip((CX, CY), size_m=10.0, gsd=GSD, crs=UTM).valid.all()
        for t in mercantile.tiles(*_lonlat_box(20.0, (CX - 30, CY)), [ZOOM]):
            server.always(_tile_path(t), 500)
        chip = xyz.read_chip((CX - 30, CY), size_m=20.0, gsd=GSD, crs=UTM)  # no exception
        assert not chip.valid.any() and xyz.stats["failures"] > 0


def test_403_on_first_contact_is_a_service_error(server, tmp_path):
    for t in mercantile.tiles(*_lonlat_box(20.0), [ZOOM]):
        server.always(_tile_path(t), 403)
    with _src(server, tmp_path) as xyz, pytest.raises(ServiceError, match="refused the tiles .HTTP 403"):
        xyz.read_chip((CX, CY), size_m=20.0, gsd=GSD, crs=UTM)


def test_short_read_is_retried(server, tmp_path):
    t = _center_tile()
    server.inject(_tile_path(t), "short_read")  # connection closed mid-body: transient
    with _src(server, tmp_path) as xyz:
        chip = xyz.read_chip((CX, CY), size_m=10.0, gsd=GSD, crs=UTM)
        assert xyz.stats["retries"] == 1 and xyz.stats["failures"] == 0
    assert len(server.requests_for(_tile_path(t))) == 2 and chip.valid.all()


def _bomb_png(side: int) -> bytes:
    """A PNG of a few kB declaring ``side``² pixels (one colour, 1 bit per pixel)."""
    import io

    from PIL import Image

    buf = io.BytesIO()
    Image.new("1", (side, side)).save(buf, "PNG")
    return buf.getvalue()


def _jpeg_declaring(width: int, height: int) -> bytes:
    """A valid small JPEG whose frame header (SOF0) is rewritten to declare ``width`` × ``height``."""
    ok, enc = cv2.imencode(".jpg", np.full((16, 16, 3), 128, np.uint8))
    data = bytearray(enc.tobytes())
    i = data.index(b"\xff\xc0")
    data[i + 5:i + 9] = height.to_bytes(2, "big") + width.to_bytes(2, "big")
    return bytes(data)


def test_decompression_bombs_and_huge_answers_are_refused_undecoded(server, tmp_path, monkeypatch):
    """Untrusted tile servers (a security review): a 5,000² PNG of a few kB (a decompression
    bomb: 75 MB decoded; 20,000² ones took 9.4 GB), a 600-byte JPEG declaring 65,500² px (an
    OpenCV traceback), an answer declaring 50 GB (a MemoryError) and one streamed without a length
    beyond the cap: each is a corrupt tile, decoded never, cached never; the rest of the chip is
    read as usual."""
    import zebra_gis.imagery.xyz as xyz_module

    monkeypatch.setattr(xyz_module, "MAX_TILE_BYTES", 1024 * 1024)  # 16 MB in use: 1 MB here
    t = _center_tile()
    bomb = _bomb_png(5000)
    assert len(bomb) < 20_000
    cases = [("bomb", bomb, None, "declares 5000×5000 px"), ("sof", _jpeg_declaring(65500, 65500), None,
                                                             "declares 65500×65500 px"),
             ("declared", b"x" * 100, ("declare", 50_000_000_000), "declares 50000.0 MB"),
             ("streamed", b"x" * 3_000_000, "no_length", "more than the 1.04858 MB accepted"),
             # a format OpenCV decodes but whose header is not read here: a 3,000² Radiance HDR was decoded
             ("hdr", cv2.imencode(".hdr", np.ones((3000, 3000, 3), np.float32))[1].tobytes(), None,
              "#?RADIANCE")]
    for name, body, fault, detail in cases:
        server.route(_tile_path(t), body, content_type="image/png")
        if fault is not None:
            server.inject(_tile_path(t), fault)
        with _src(server, tmp_path / name, retries=0) as xyz:
            res = xyz.fetch_tile(t)
            chip = xyz.read_chip((CX, CY), size_m=30.0, gsd=GSD, crs=UTM)
        assert res.kind == ("not_image" if name == "hdr" else "corrupt") and detail in res.detail, (name, res)
        assert not (tmp_path / name / "cache" / str(t.z) / str(t.x) / f"{t.y}.tile").exists()
        inside = _tile_mask_in_chip(chip, t)
        assert not chip.valid[inside].any() and chip.valid[~inside].mean() > 0.95
    # a 512 px (@2x) tile on a 256 px service is no bomb: decoded and resampled
    ok, two_x = cv2.imencode(".png", np.full((512, 512, 3), 90, np.uint8) + np.arange(512, dtype=np.uint8)[:, None, None] // 4)
    server.route(_tile_path(t), two_x.tobytes(), content_type="image/png")
    with _src(server, tmp_path / "2x", retries=0) as xyz:
        res = xyz.fetch_tile(t)
    assert res.kind == "ok" and res.rgb.shape == (256, 256, 3)


def test_a_tile_dripping_in_is_cut_off_at_its_deadline(server, tmp_path):
    """The socket timeout bounds each read, not the answer: a server sending one byte every
    0.05 s never timed out (the run hung, Ctrl-C too). Now a tile has three timeouts in all."""
    t = _center_tile()
    server.always(_tile_path(t), ("drip", 0.05))
    with _src(server, tmp_path, timeout_s=0.5, retries=0) as xyz:
        t0 = time.monotonic()
        res = xyz.fetch_tile(t)
        elapsed = time.monotonic() - t0
    assert res.kind == "unreachable" and "not complete after 1.5 s" in res.detail
    assert 1.4 < elapsed < 6.0  # the deadline plus at most one read (0.5 s), with room for a loaded machine


# --- cases found by mutation testing, second round (thirty-third session)


def test_a_tile_of_one_colour_is_a_placeholder_give_or_take_a_grey_level_and_half_transparent(server, tmp_path):
    """One colour within PLACEHOLDER_MAX_RANGE grey levels (a PNG of 204..206 noise) is a "no
    imagery" placeholder, and so is one colour over half a tile whose other half is transparent;
    a tile mostly transparent (a 10 % sliver of one colour) says where it has no data itself and
    is imagery."""
    with _src(server, tmp_path) as probe:
        _, tiles = probe.plan_chip((CX, CY), size_m=30.0, gsd=GSD, crs=UTM)
    noisy, half, sliver = tiles[:3]
    rng = np.random.default_rng(3)
    server.route(_tile_path(noisy), cv2.imencode(".png", (204 + rng.integers(0, 3, (256, 256, 3))).astype(np.uint8))[1]
                 .tobytes(), content_type="image/png")
    for t, cols in ((half, 128), (sliver, 25)):
        bgra = np.zeros((256, 256, 4), np.uint8)
        bgra[..., :3] = 180
        bgra[:, :cols, 3] = 255
        server.route(_tile_path(t), cv2.imencode(".png", bgra)[1].tobytes(), content_type="image/png")
    with _src(server, tmp_path) as xyz:
        kinds = {r.tile: r.kind for r in xyz.fetch_tiles([noisy, half, sliver])}
    assert kinds == {noisy: "placeholder", half: "placeholder", sliver: "ok"}


def _header_size(ext: str, img: np.ndarray, params=()) -> tuple[int, int] | None:
    ok, buf = cv2.imencode(ext, img, list(params))
    assert ok
    return declared_image_size(buf.tobytes())


def test_image_headers_declare_width_then_height_in_every_format(tmp_path):
    """The header parsers read a 70 x 30 px image (not square: width and height not swapped) in
    each format a tile may come in: PNG, JPEG, GIF (little-endian), BMP (bottom-up and top-down,
    whose height is negative), WebP lossy (VP8), lossless (VP8L) and with alpha (VP8X), and TIFF
    in both byte orders."""
    img = np.random.default_rng(0).integers(0, 255, (30, 70, 3)).astype(np.uint8)
    assert _header_size(".png", img) == (70, 30)
    assert _header_size(".jpg", img) == (70, 30)
    assert _header_size(".gif", img) == (70, 30)
    ok, bmp = cv2.imencode(".bmp", img)
    bmp = bytearray(bmp.tobytes())
    assert declared_image_size(bytes(bmp)) == (70, 30)
    bmp[22:26] = (-30).to_bytes(4, "little", signed=True)  # top-down rows
    assert declared_image_size(bytes(bmp)) == (70, 30)
    assert _header_size(".webp", img, (cv2.IMWRITE_WEBP_QUALITY, 80)) == (70, 30)
    assert _header_size(".webp", img, (cv2.IMWRITE_WEBP_QUALITY, 101)) == (70, 30)  # lossless
    assert _header_size(".webp", np.dstack([img, np.full((30, 70), 128, np.uint8)]),
                        (cv2.IMWRITE_WEBP_QUALITY, 80)) == (70, 30)
    for order in ("LITTLE", "BIG"):
        p = tmp_path / f"{order}.tif"
        with rasterio.open(p, "w", driver="GTiff", width=70, height=30, count=3, dtype="uint8",
                           ENDIANNESS=order) as dst:
            dst.write(np.moveaxis(img, 2, 0))
        assert p.read_bytes()[:2] == (b"II" if order == "LITTLE" else b"MM")
        assert declared_image_size(p) == (70, 30), order


def test_an_image_of_exactly_the_pixel_bound_may_be_decoded():
    """``image_too_large`` refuses more than ``max_pixels`` (width x height), not as many."""
    img = np.zeros((30, 70, 3), np.uint8)
    png = cv2.imencode(".png", img)[1].tobytes()
    assert image_too_large(png, max_pixels=2100) is None
    assert image_too_large(png, max_pixels=2099) == "declares 70×30 px (0 Mpx), more than 0.002099 Mpx"


def test_prune_cuts_the_cache_to_its_keep_fraction_oldest_first(tmp_path):
    """Over ``max_mb`` the cache is cut to ``keep_fraction * max_mb`` (not just under the bound, to be
    pruned again at the next tile), the least recently used tiles first; 404 markers and foreign
    files stay."""
    import os
    import time

    from zebra_gis.imagery.xyz import prune_tile_cache

    now = time.time()
    for k in range(20):  # 20 tiles of 100 kB, tile k last used 20 - k minutes ago
        f = tmp_path / "18" / str(k) / "7.tile"
        f.parent.mkdir(parents=True)
        f.write_bytes(b"x" * 100_000)
        os.utime(f, (now - 60 * (20 - k), now - 60 * (20 - k)))
    (tmp_path / "18" / "0" / "8.missing").write_bytes(b"")
    (tmp_path / "notes.txt").write_text("mine")
    out = prune_tile_cache(tmp_path, max_mb=1.5, keep_fraction=0.5)
    assert out == {"files": 7, "bytes": 700_000, "removed": 13, "freed": 1_300_000}
    left = sorted(int(p.parent.name) for p in tmp_path.rglob("*.tile"))
    assert left == list(range(13, 20))  # the most recently used
    assert (tmp_path / "18" / "0" / "8.missing").exists() and (tmp_path / "notes.txt").exists()


def test_a_chip_edge_just_inside_a_tile_reads_the_tile_beyond_for_its_kernel(ortho):
    """A 2 m chip at 0.05 m/px whose west edge lies 1-2 cm inside a tile's west boundary: the
    bilinear kernel of its first column reaches into the next tile west, which is read too (a
    margin of tile pixels), so the chip equals the same pixels of a 4 m chip around it."""
    import mercantile

    from zebra_gis.geo import transformer

    lon, lat = transformer(UTM, 4326).transform(CX, CY)
    west = mercantile.bounds(mercantile.tile(lon, lat, 20)).west
    bx, by = transformer(4326, UTM).transform(west, lat)
    with open_xyz(ortho["tiles"]) as src:
        for off in (0.01, 0.02):
            c = (bx + off + 1.0, by)
            small = src.read_chip(c, size_m=2.0, gsd=0.05, crs=UTM)
            big = src.read_chip((c[0] - 1.0, c[1]), size_m=4.0, gsd=0.05, crs=UTM)
            assert small.valid.all()
            assert np.array_equal(small.image, big.image[20:60, 40:80]), off


def test_read_body_takes_max_bytes_and_refuses_one_more_declared_or_streamed(server):
    """``read_body``'s cap is inclusive: an answer of exactly ``max_bytes`` is read, one declaring a
    byte more is refused before reading, and one streamed without a length is cut off as soon as
    it passes the cap (not at some multiple of it)."""
    import urllib.request

    import pytest

    from zebra_gis.limits import BodyTooLarge, read_body

    body = b"x" * 150_000
    server.route("/blob", body, content_type="application/octet-stream")
    url = server.url + "/blob"
    with urllib.request.urlopen(url, timeout=5) as r:
        assert read_body(r, max_bytes=150_000, deadline_s=10) == body
    with urllib.request.urlopen(url, timeout=5) as r, pytest.raises(BodyTooLarge, match="declares 0.1 MB"):
        read_body(r, max_bytes=149_999, deadline_s=10)
    server.inject("/blob", "no_length")
    with urllib.request.urlopen(url, timeout=5) as r, pytest.raises(BodyTooLarge, match="is more than the 0.1 MB"):
        read_body(r, max_bytes=100_000, deadline_s=10)


def test_a_jpeg_header_with_fill_bytes_before_its_frame_is_read():
    """JPEG allows any number of 0xFF fill bytes before a marker: the frame header after them is
    still found."""
    img = np.zeros((30, 70, 3), np.uint8)
    jpg = cv2.imencode(".jpg", img)[1].tobytes()
    at = jpg.index(b"\xff\xc0")
    padded = jpg[:at] + b"\xff\xff\xff" + jpg[at:]
    assert cv2.imdecode(np.frombuffer(padded, np.uint8), cv2.IMREAD_COLOR).shape == (30, 70, 3)
    assert declared_image_size(padded) == (70, 30)


def test_a_chip_inside_the_mosaic_skips_the_mask_warp_and_reads_as_the_general_path(ortho, monkeypatch):
    """A chip whose tiles all came with data everywhere, lying inside their mosaic (a kernel's margin
    to spare), skips the mask's warp: on 256 random chips (8-40 m, 0.05-0.6 m/px, four resamplings,
    three CRSs incl. a UTM zone 3 deg off, forced zoom 20 so coarse chips downsample) image and valid
    equal the general path's bit for bit (the shortcut disabled by an infinite margin); chips over
    the raster's edge (tiles with alpha 0) or over missing tiles still warp their mask."""
    import zebra_gis.imagery.xyz as xyz

    calls = []
    real = xyz._warped_valid

    def counted(*a, **k):
        calls.append(1)
        return real(*a, **k)

    monkeypatch.setattr(xyz, "_warped_valid", counted)
    rng = np.random.default_rng(510)
    to = {c: rasterio.warp.transform(UTM, c, [CX], [CY]) for c in ("EPSG:32631", "EPSG:2154", "EPSG:32630")}
    cases = []
    for _ in range(64):
        crs = str(rng.choice(list(to)))
        size_m, gsd = float(rng.uniform(8, 40)), float(rng.uniform(0.05, 0.6))
        dx, dy = rng.uniform(-40, 40, 2)
        cases.append((crs, (to[crs][0][0] + dx, to[crs][1][0] + dy), size_m, gsd))
    shortcut = 0
    with XYZSource(ortho["tiles"], max_zoom=ZOOM, min_zoom=ZOOM, max_tiles=4096) as src:
        for crs, c, size_m, gsd in cases:
            for rs in ("bilinear", "nearest", "cubic", "lanczos"):
                calls.clear()
                fast = src.read_chip(c, size_m=size_m, gsd=gsd, crs=crs, resampling=rs)
                skipped = not calls
                monkeypatch.setattr(xyz, "_KERNEL_MARGIN_PX", float("inf"))
                ref = src.read_chip(c, size_m=size_m, gsd=gsd, crs=crs, resampling=rs)
                monkeypatch.setattr(xyz, "_KERNEL_MARGIN_PX", 4.0)
                assert calls, "the general path warps the mask"
                assert np.array_equal(fast.valid, ref.valid) and np.array_equal(fast.image, ref.image), (crs, c, rs)
                if skipped:
                    shortcut += 1
                    assert ref.valid.all()
    # both paths are exercised: chips inside the data and chips over its edge
    assert 60 <= shortcut <= 256 - 40, shortcut
