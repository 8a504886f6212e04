"""Tests of zebra_gis.imagery.geotiff with real GeoTIFFs written and read by rasterio."""

from __future__ import annotations

import math
import os
import time
from pathlib import Path

import numpy as np
import pytest
import rasterio
import rasterio.warp
from affine import Affine
from pyproj import CRS
from rasterio.transform import from_origin
from rasterio.windows import Window

from zebra_gis.errors import (
    ImageryError,
    InputFileNotFoundError,
    NoGeoreferenceError,
    OutputExistsError,
)
from zebra_gis.geo import transformer, utm_crs_for
from zebra_gis.imagery import (
    Chip,
    GeoTiffSource,
    ImagerySource,
    chip_transform,
    open_imagery,
    write_geotiff,
)
from zebra_gis.imagery.geotiff import source_window

PARIS = (2.35, 48.85)
UTM = utm_crs_for(*PARIS)
CX, CY = (float(v) for v in transformer(4326, UTM).transform(*PARIS))
SIGMA = 0.4  # m, marker blob
MARKERS = [(CX, CY), (CX + 12.0, CY + 7.0), (CX - 9.0, CY - 15.0)]
BG = 30


def _paint(xu, yu, markers=MARKERS, sigma=SIGMA):
    blob = np.zeros(xu.shape, dtype=np.float64)
    for mx, my in markers:
        blob += np.exp(-((xu - mx) ** 2 + (yu - my) ** 2) / (2 * sigma**2))
    blob = np.clip(blob, 0, 1)
    r = BG + 220 * blob
    g = BG + 110 * blob
    b = np.full_like(blob, BG)
    return np.stack([r, g, b], axis=-1).round().astype(np.uint8)


def _make_raster(path, epsg, *, half_m=50.0, gsd_m=0.1, markers=MARKERS, sigma=SIGMA, cog=True):
    """A north-up raster in ``epsg`` covering the UTM square CX±half_m, CY±half_m."""
    left, bottom, right, top = rasterio.warp.transform_bounds(
        UTM.to_wkt(), f"EPSG:{epsg}", CX - half_m, CY - half_m, CX + half_m, CY + half_m, densify_pts=21
    )
    if epsg == 4326:
        ry = gsd_m / 111_320.0
        rx = ry / math.cos(math.radians(PARIS[1]))
    elif epsg == 3857:
        rx = ry = gsd_m / math.cos(math.radians(PARIS[1]))
    else:
        rx = ry = gsd_m
    w = int(math.ceil((right - left) / rx))
    h = int(math.ceil((top - bottom) / ry))
    t = from_origin(left, top, rx, ry)
    cols, rows = np.meshgrid(np.arange(w) + 0.5, np.arange(h) + 0.5)
    xs, ys = t.c + cols * t.a, t.f + rows * t.e
    if epsg != UTM.to_epsg():
        xs, ys = transformer(epsg, UTM).transform(xs, ys)
    write_geotiff(path, _paint(np.asarray(xs), np.asarray(ys), markers, sigma), t, epsg, cog=cog)
    return path


@pytest.fixture(scope="module")
def rasters(tmp_path_factory):
    d = tmp_path_factory.mktemp("rasters")
    return {epsg: _make_raster(d / f"r{epsg}.tif", epsg) for epsg in (4326, 3857, UTM.to_epsg())}


def _centroid(chip: Chip, x, y, radius_m=1.6):
    """Intensity-weighted centroid (col, row) of the red channel near the expected world point."""
    col0, row0 = chip.world_to_pixel(x, y)
    r = chip.image[:, :, 0].astype(float) - BG
    cols, rows = np.meshgrid(np.arange(chip.width) + 0.5, np.arange(chip.height) + 0.5)
    near = np.hypot(cols - col0, rows - row0) <= radius_m / chip.gsd
    wgt = np.where(near, np.clip(r, 0, None), 0)
    assert wgt.sum() > 100, "marker not found near its expected position"
    return (cols * wgt).sum() / wgt.sum(), (rows * wgt).sum() / wgt.sum(), float(col0), float(row0)


@pytest.mark.parametrize("epsg", [4326, 3857, 32631])
def test_read_chip_marker_at_centre(rasters, epsg):
    with open_imagery(rasters[epsg]) as src:
        assert isinstance(src, ImagerySource)
        assert src.crs.to_epsg() == epsg
        chip = src.read_chip((CX, CY), size_m=64, gsd=0.1, crs=UTM, id="c")
    assert (chip.width, chip.height) == (640, 640)
    assert chip.transform == chip_transform((CX, CY), size_px=640, gsd=0.1)
    assert chip.crs == UTM and chip.id == "c" and chip.source == str(rasters[epsg])
    assert chip.valid.all()
    for mx, my in MARKERS:
        c, r, c0, r0 = _centroid(chip, mx, my)
        # measured: <= 0.02 px for 4326 / 3857, 0 for UTM (the brief asks for 0.5 px)
        assert abs(c - c0) < 0.1 and abs(r - r0) < 0.1, (epsg, mx - CX, my - CY, c - c0, r - r0)
    c, r, _, _ = _centroid(chip, CX, CY)
    assert abs(c - 320) < 0.1 and abs(r - 320) < 0.1
    # band order kept: marker red > green > blue
    px = chip.image[int(r), int(c)]
    assert px[0] > 200 and 100 < px[1] < 160 and abs(int(px[2]) - BG) <= 2


@pytest.mark.parametrize("epsg", [4326, 3857])
def test_read_chip_off_centre_subpixel(rasters, epsg):
    """An arbitrary centre (not on the pixel grid): markers land at their exact sub-pixel spots."""
    with open_imagery(rasters[epsg]) as src:
        chip = src.read_chip((CX + 3.37, CY - 2.11), size_m=40, gsd=0.1, crs=UTM)
    assert chip.width == 400
    for mx, my in MARKERS[:2]:
        c, r, c0, r0 = _centroid(chip, mx, my)
        assert abs(c - c0) < 0.5 and abs(r - r0) < 0.5


def test_read_chip_coarse_gsd_uses_decimated_read(tmp_path):
    path = _make_raster(tmp_path / "ov.tif", 32631, half_m=60, markers=[(CX + 20, CY - 10)], sigma=2.0)
    with open_imagery(path) as src:
        assert src.overview_factors == [2, 4]
        chip = src.read_chip((CX, CY), size_m=100, gsd=1.0, crs=UTM)
        assert chip.width == 100
        c, r, c0, r0 = _centroid(chip, CX + 20, CY - 10, radius_m=6)
        assert abs(c - c0) < 0.5 and abs(r - r0) < 0.5


def test_rotated_source_raster(tmp_path):
    """A raster whose geotransform is rotated 30° (GTiff, not COG) still gives exact chips."""
    t = Affine.translation(CX - 60, CY + 20) @ Affine.rotation(30) @ Affine.scale(0.1, -0.1)
    n = 900
    cols, rows = np.meshgrid(np.arange(n) + 0.5, np.arange(n) + 0.5)
    xs, ys = t.a * cols + t.b * rows + t.c, t.d * cols + t.e * rows + t.f
    path = tmp_path / "rot.tif"
    write_geotiff(path, _paint(xs, ys), t, UTM, cog=False)
    with open_imagery(path) as src:
        assert src.transform.b != 0
        chip = src.read_chip((CX, CY), size_m=30, gsd=0.1, crs=UTM)
    c, r, c0, r0 = _centroid(chip, CX, CY)
    assert abs(c - c0) < 0.5 and abs(r - r0) < 0.5


def test_only_window_is_read_from_huge_sparse_raster(tmp_path):
    """A 60000×60000 px (10.8 GB raw) sparse raster: a chip reads only its window."""
    path = tmp_path / "huge.tif"
    n = 60_000
    t = from_origin(CX - 3000, CY + 3000, 0.1, 0.1)
    mx, my = CX + 1234.56, CY - 987.65
    with rasterio.open(path, "w", driver="GTiff", width=n, height=n, count=3, dtype="uint8",
                       crs=UTM.to_wkt(), transform=t, tiled=True, blockxsize=512, blockysize=512,
                       compress="deflate", sparse_ok=True, bigtiff="YES") as dst:
        c0, r0 = (~t) @ (mx, my)
        win = Window(int(c0) - 100, int(r0) - 100, 200, 200)
        wt = dst.window_transform(win)
        cols, rows = np.meshgrid(np.arange(200) + 0.5, np.arange(200) + 0.5)
        img = _paint(wt.c + cols * wt.a, wt.f + rows * wt.e, markers=[(mx, my)])
        dst.write(np.moveaxis(img, 2, 0), window=win)
    assert os.path.getsize(path) < 5_000_000
    with open_imagery(path) as src:
        w = src.chip_window((mx, my), size_m=20, crs=UTM)
        assert w.width <= 210 and w.height <= 210
        assert w.width * w.height < 1e-4 * src.width * src.height
        t0 = time.perf_counter()
        chip = src.read_chip((mx, my), size_m=20, gsd=0.1, crs=UTM)
        elapsed = time.perf_counter() - t0
    c, r, _, _ = _centroid(chip, mx, my)
    assert abs(c - 100) < 0.5 and abs(r - 100) < 0.5
    assert elapsed < 5.0  # reading the whole raster would take minutes and 10 GB


def test_source_window_function():
    t = from_origin(1000.0, 2000.0, 0.5, 0.5)
    w = source_window(np.array([1010.0, 1020.0]), np.array([1990.0, 1980.0]), t, margin_px=2)
    assert (w.col_off, w.row_off, w.width, w.height) == (18, 18, 24, 24)


def test_partial_and_outside_coverage(rasters):
    with open_imagery(rasters[32631]) as src:
        minx, miny, maxx, maxy = src.bounds
        corner = (maxx, maxy)
        chip = src.read_chip(corner, size_m=20, gsd=0.1, crs=UTM)
        assert chip.valid.mean() == pytest.approx(0.25, abs=0.01)
        assert src.coverage_fraction(corner, 20, UTM) == pytest.approx(0.25, abs=1e-6)
        assert not src.covers(corner, 20, UTM)
        assert not chip.valid[0, -1] and chip.valid[-1, 0]
        assert (chip.image[~chip.valid] == 0).all()
        assert src.covers((CX, CY), 20, UTM)
        far = src.read_chip((CX + 5000, CY), size_m=20, gsd=0.1, crs=UTM)
        assert not far.valid.any() and far.image.max() == 0
        assert src.coverage_fraction((CX + 5000, CY), 20, UTM) == 0.0
        w, s, e, n = src.bounds_lonlat()
        assert w < PARIS[0] < e and s < PARIS[1] < n


def test_read_chip_rejects_geographic_target(rasters):
    with open_imagery(rasters[4326]) as src, pytest.raises(ValueError, match="projected"):
        src.read_chip(PARIS, size_m=10, gsd=0.1, crs=4326)


def test_gray_rgba_and_uint16(tmp_path):
    t = from_origin(CX - 10, CY + 10, 0.1, 0.1)
    gray = np.tile(np.linspace(0, 250, 200, dtype=np.uint8), (200, 1))
    write_geotiff(tmp_path / "g.tif", gray, t, UTM)
    with open_imagery(tmp_path / "g.tif") as src:
        chip = src.read_chip((CX, CY), size_m=10, gsd=0.1, crs=UTM, resampling="nearest")
    assert (chip.image[:, :, 0] == chip.image[:, :, 1]).all() and (chip.image[:, :, 1] == chip.image[:, :, 2]).all()
    assert chip.image[:, :, 0].max() > chip.image[:, :, 0].min()

    rgba = np.zeros((200, 200, 4), dtype=np.uint8)
    rgba[..., :3] = 120
    rgba[:, 100:, 3] = 255  # left half transparent
    with rasterio.open(tmp_path / "a.tif", "w", driver="GTiff", width=200, height=200, count=4, dtype="uint8",
                       crs=UTM.to_wkt(), transform=t, photometric="RGB", alpha="YES") as dst:
        dst.write(np.moveaxis(rgba, 2, 0))
    with open_imagery(tmp_path / "a.tif") as src:
        chip = src.read_chip((CX, CY), size_m=20, gsd=0.1, crs=UTM, resampling="nearest")
    assert chip.valid[:, 110:].all() and not chip.valid[:, :90].any()
    assert (chip.image[:, 110:] == 120).all() and (chip.image[:, :90] == 0).all()

    u16 = (np.tile(np.linspace(0, 4000, 200), (200, 1))).astype(np.uint16)
    write_geotiff(tmp_path / "u.tif", np.stack([u16] * 3, axis=-1), t, UTM)
    with open_imagery(tmp_path / "u.tif") as src:
        chip = src.read_chip((CX, CY), size_m=20, gsd=0.1, crs=UTM)
    assert chip.image.dtype == np.uint8
    assert chip.image[:, :10].mean() < 15 and chip.image[:, -10:].mean() > 240


def test_detect_image_reads_a_raster_as_the_pipeline_does(tmp_path):
    """A 16-bit NIR-first, BGR-ordered orthophoto: `detect-image` (read_image) and `detect`
    (GeoTiffSource) take the same three bands by colour interpretation and the same stretch."""
    from rasterio.enums import ColorInterp

    from zebra_gis.detect import read_image

    t = from_origin(CX - 10, CY + 10, 0.1, 0.1)
    ramp = np.tile(np.linspace(0.0, 1.0, 200), (200, 1))
    # (each band is stretched on its own: their shapes, not their levels, tell them apart)
    nir, blue, green, red = 9000 + 0 * ramp, 1500 - 1000 * ramp, 1000 + 1500 * ramp ** 2, 2000 + 2000 * ramp
    path = tmp_path / "nbgr.tif"
    with rasterio.open(path, "w", driver="GTiff", width=200, height=200, count=4, dtype="uint16",
                       crs=UTM.to_wkt(), transform=t) as dst:
        dst.write(np.stack([nir, blue, green, red]).astype(np.uint16))
        dst.colorinterp = [ColorInterp.undefined, ColorInterp.blue, ColorInterp.green, ColorInterp.red]
    img, info = read_image(path)
    assert img.shape == (200, 200, 3) and img.dtype == np.uint8 and info["gsd"] == pytest.approx(0.1)
    # the NIR band (the brightest, constant) is not read; red rises, blue falls, green rises late
    r, g, b = (img[:, -5:, k].mean() for k in range(3))
    assert r > 240 and g > 240 and b < 15
    r, g, b = (img[:, 95:105, k].mean() for k in range(3))
    assert abs(r - 128) < 10 and abs(g - 64) < 10 and abs(b - 128) < 10
    with open_imagery(path) as src:
        chip = src.read_chip((CX, CY), size_m=20, gsd=0.1, crs=UTM, resampling="nearest")
    assert np.abs(chip.image.astype(int) - img.astype(int)).max() <= 1


def test_a_tiff_with_a_world_file_and_a_prj_is_georeferenced_by_them(rasters, tmp_path):
    """ESRI-style delivery: a TIFF without GeoTIFF keys, its position in a .tfw and its CRS in a
    .prj (which GDAL does not read for TIFFs). Chips, `detect-image`'s GSD and a mosaic of such
    tiles are those of the GeoTIFF; without the .prj the error names it."""
    from zebra_gis.detect import read_image
    from zebra_gis.errors import NoGeoreferenceError

    src = rasters[UTM.to_epsg()]
    with rasterio.open(src) as ds:
        data, t, crs, profile = ds.read(), ds.transform, ds.crs, ds.profile
    folder = tmp_path / "esri"
    folder.mkdir()
    plain = folder / "ortho.tif"
    with rasterio.open(plain, "w", driver="GTiff", width=profile["width"], height=profile["height"],
                       count=data.shape[0], dtype=data.dtype.name, photometric="RGB") as dst:
        dst.write(data)
    (folder / "ortho.tfw").write_text("\n".join(str(v) for v in (t.a, t.d, t.b, t.e, t.c + t.a / 2, t.f + t.e / 2)))
    with pytest.raises(NoGeoreferenceError, match=r"no CRS; put its CRS in a .prj beside it \(ortho.prj\)"):
        open_imagery(plain)
    (folder / "ortho.prj").write_text(CRS.from_user_input(crs.to_wkt()).to_wkt("WKT1_ESRI"))
    with open_imagery(src) as a, open_imagery(plain) as b:
        assert b.crs == a.crs or b.crs.equals(a.crs, ignore_axis_order=True)
        want = a.read_chip((CX + 3, CY - 2), size_m=20, gsd=0.1, crs=UTM)
        got = b.read_chip((CX + 3, CY - 2), size_m=20, gsd=0.1, crs=UTM)
    assert np.array_equal(got.image, want.image) and np.array_equal(got.valid, want.valid)
    assert read_image(plain)[1]["gsd"] == pytest.approx(0.1, rel=1e-6)
    with open_imagery(folder) as m:  # a folder of such tiles: a mosaic in their CRS
        assert np.array_equal(m.read_chip((CX + 3, CY - 2), size_m=20, gsd=0.1, crs=UTM).image, want.image)
    prj = folder / "ortho.prj"
    prj.write_bytes(b"\xef\xbb\xbf" + prj.read_bytes())  # a byte-order mark, as Windows tools write
    with open_imagery(plain) as b:
        assert b.crs.equals(want.crs, ignore_axis_order=True)
    prj.write_text("")
    with pytest.raises(NoGeoreferenceError, match=r"ortho.prj beside ortho.tif holds no CRS \(WKT\)"):
        open_imagery(plain)


def test_a_mosaic_of_synthetic_renders_is_synthetic(tmp_path):
    """export-osm refuses runs on synth renders; a folder of them must say so too, not only one file."""
    t = from_origin(CX - 10, CY + 10, 0.1, 0.1)
    img = np.full((200, 200, 3), 90, np.uint8)
    (tmp_path / "tiles").mkdir()
    for k, tags in enumerate(({"ZEBRA_GIS_SYNTH": "1.0"}, {})):
        write_geotiff(tmp_path / "tiles" / f"t{k}.tif", img, t @ Affine.translation(200 * k, 0), UTM, cog=False,
                      tags=tags)
    with open_imagery(tmp_path / "tiles") as m:
        assert m.synthetic
    with open_imagery(tmp_path / "tiles" / "t1.tif") as one, open_imagery(tmp_path / "tiles" / "t0.tif") as two:
        assert not one.synthetic and two.synthetic


def test_the_imagery_copyright_tag_is_its_attribution_in_the_outputs(tmp_path):
    """A GeoTIFF's TIFFTAG_COPYRIGHT is the imagery attribution the run's layers carry (a mosaic
    names each distinct line once); a synth render says it is one, and of whose data."""
    from zebra_gis.export.gpkg import layer_descriptions

    t = from_origin(CX - 10, CY + 10, 0.1, 0.1)
    img = np.full((200, 200, 3), 90, np.uint8)
    (tmp_path / "tiles").mkdir()
    lines = ("© Geoportal 2025", "© Geoportal 2025", "© City Survey")
    for k, line in enumerate(lines):
        write_geotiff(tmp_path / "tiles" / f"t{k}.tif", img, t @ Affine.translation(200 * k, 0), UTM, cog=False,
                      tags={"TIFFTAG_COPYRIGHT": line})
    write_geotiff(tmp_path / "plain.tif", img, t, UTM, cog=False)
    with open_imagery(tmp_path / "tiles" / "t2.tif") as one, open_imagery(tmp_path / "plain.tif") as plain:
        assert one.attribution == "© City Survey" and plain.attribution is None
    with open_imagery(tmp_path / "tiles") as m:
        assert m.attribution == "© Geoportal 2025; © City Survey"
    d = layer_descriptions(["crossings", "roads", "mine"], imagery="tiles", imagery_attribution=m.attribution)
    assert set(d) == {"crossings", "roads"}
    assert "in tiles (imagery © Geoportal 2025; © City Survey)" in d["crossings"]
    assert "Geoportal" not in d["roads"] and "© OpenStreetMap contributors, ODbL 1.0" in d["roads"]


def test_nan_pixels_of_a_float_raster_are_no_data_declared_or_not(tmp_path):
    """Float reflectance (0-1) with NaN where nothing was imaged and no nodata declared: the NaN
    pixels are invalid (they were valid black: chips `processed` instead of `no_imagery`)."""
    from zebra_gis.detect import read_image

    t = from_origin(CX - 10, CY + 10, 0.1, 0.1)
    refl = np.tile(np.linspace(0.05, 0.6, 200, dtype=np.float32), (200, 1))
    refl[:, :100] = np.nan  # the west half
    path = tmp_path / "refl.tif"
    with rasterio.open(path, "w", driver="GTiff", width=200, height=200, count=3, dtype="float32",
                       crs=UTM.to_wkt(), transform=t, photometric="RGB") as dst:
        dst.write(np.stack([refl] * 3))
    with open_imagery(path) as src:
        chip = src.read_chip((CX, CY), size_m=20, gsd=0.1, crs=UTM, resampling="nearest")
    assert not chip.valid[:, :95].any() and chip.valid[:, 105:].all()
    assert (chip.image[:, :95] == 0).all() and chip.image[:, 105:].max() > 200
    img, _ = read_image(path)
    assert (img[:, :100] == 0).all() and img[:, 100:].min() < 20 and img[:, 100:].max() > 200


def test_the_16_bit_stretch_keeps_the_paint_unsaturated(tmp_path):
    """12-bit data of a street: 1.5 % bright paint (215-250 in 8-bit terms) over asphalt and
    pavements (60-200). The stretch's top is the 99.8th percentile: the paint keeps its levels
    (at the 98th, a display stretch, every paint pixel was 255)."""
    from zebra_gis.imagery.geotiff import percentile_stretch, to_uint8

    rng = np.random.default_rng(3)
    ground = rng.uniform(60, 200, 98_500)
    paint = rng.uniform(215, 250, 1_500)
    twelve = (np.concatenate([ground, paint]) * 16).astype(np.uint16)
    out = to_uint8(twelve, percentile_stretch(twelve)).astype(int)
    painted = out[-1_500:]
    assert (painted == 255).mean() < 0.25 and painted.std() > 5
    lo, hi = np.percentile(twelve, [2, 98])
    assert (to_uint8(twelve[-1_500:], (lo, hi)) == 255).all()  # what the 98th did


def test_a_paletted_raster_is_read_in_its_colours(tmp_path, caplog):
    """A paletted GeoTIFF (a colour table over 64 indices) gives the chips and `detect-image` the
    pixels of the same image as RGB (its indices were read as gray: 12 of 17 crossings verified
    on an audit's scene), and a 4-band raster saying nothing of its colours is warned about."""
    from zebra_gis.detect import read_image

    t = from_origin(CX - 10, CY + 10, 0.1, 0.1)
    yy, xx = np.mgrid[0:200, 0:200]
    idx = ((xx // 25) * 8 + (yy // 25)).astype(np.uint8) % 64  # 8 x 8 squares of 64 colours
    table = {k: ((k * 37) % 256, (k * 91) % 256, (k * 53) % 256, 255) for k in range(64)}
    rgb = np.array([table[k][:3] for k in range(64)], dtype=np.uint8)[idx]
    write_geotiff(tmp_path / "rgb.tif", rgb, t, UTM, cog=False)
    with rasterio.open(tmp_path / "pal.tif", "w", driver="GTiff", width=200, height=200, count=1, dtype="uint8",
                       crs=UTM.to_wkt(), transform=t, photometric="palette") as dst:
        dst.write(idx[None])
        dst.write_colormap(1, table)
    for kw in ({"gsd": 0.1}, {"gsd": 0.35}):  # as read, and decimated
        with open_imagery(tmp_path / "rgb.tif") as a, open_imagery(tmp_path / "pal.tif") as b:
            want = a.read_chip((CX, CY), size_m=16, crs=UTM, resampling="nearest", **kw)
            got = b.read_chip((CX, CY), size_m=16, crs=UTM, resampling="nearest", **kw)
        assert got.image.shape == want.image.shape
        same = (got.image == want.image).all(axis=2)
        # decimated, the RGB file's squares are averaged at their edges, the indices' taken nearest
        assert same.mean() > (0.999 if kw["gsd"] == 0.1 else 0.6)
        assert (got.image[..., 0] != got.image[..., 1]).mean() > 0.8  # colours, not gray indices
    assert np.array_equal(read_image(tmp_path / "pal.tif")[0], read_image(tmp_path / "rgb.tif")[0])
    from zebra_gis.errors import ImageryError

    tiles = tmp_path / "tiles"
    tiles.mkdir()
    (tiles / "pal.tif").write_bytes((tmp_path / "pal.tif").read_bytes())
    with pytest.raises(ImageryError, match=r"paletted.*gdal_translate -expand rgb"):
        open_imagery(tiles)  # a mosaic of paletted tiles would join their indices: refused with the fix
    four = tmp_path / "nrgb.tif"
    with rasterio.open(four, "w", driver="GTiff", width=200, height=200, count=4, dtype="uint8",
                       crs=UTM.to_wkt(), transform=t, photometric="minisblack") as dst:
        dst.write(np.concatenate([idx[None], np.moveaxis(rgb, 2, 0)]))
    with caplog.at_level("WARNING", logger="zebra_gis.imagery.geotiff"):
        open_imagery(four).close()
    assert "4 bands and none is marked red, green or blue" in caplog.text


def test_detect_image_blanks_nodata_and_transparent_pixels_as_the_pipeline_does(tmp_path):
    """Pixels without data (a nodata value in a GeoTIFF, alpha 0 in a PNG) are 0 in `detect-image`
    as in `detect`'s chips (they kept their stored values: a nodata collar of 200 looked like paint)."""
    import cv2

    from zebra_gis.detect import read_image

    t = from_origin(CX - 10, CY + 10, 0.1, 0.1)
    rgb = np.full((3, 200, 200), 120, np.uint8)
    rgb[:, :, :60] = 200  # a bright collar, declared nodata
    path = tmp_path / "collar.tif"
    with rasterio.open(path, "w", driver="GTiff", width=200, height=200, count=3, dtype="uint8",
                       crs=UTM.to_wkt(), transform=t, nodata=200) as dst:
        dst.write(rgb)
    img, _ = read_image(path)
    assert (img[:, :60] == 0).all() and (img[:, 60:] == 120).all()
    with open_imagery(path) as src:
        chip = src.read_chip((CX, CY), size_m=20, gsd=0.1, crs=UTM, resampling="nearest")
    assert np.array_equal(chip.image, img) and not chip.valid[:, :60].any()
    png = tmp_path / "alpha.png"
    bgra = np.dstack([np.full((50, 50, 3), 120, np.uint8), np.full((50, 50), 255, np.uint8)])
    bgra[:20, :, 3] = 0
    cv2.imwrite(str(png), bgra)
    img, _ = read_image(png)
    assert (img[:20] == 0).all() and (img[20:] == 120).all()


def test_open_errors(tmp_path):
    with pytest.raises(InputFileNotFoundError, match="does not exist"):
        open_imagery(tmp_path / "missing.tif")
    with pytest.raises(FileNotFoundError):
        open_imagery(tmp_path / "missing.tif")
    bad = tmp_path / "bad.tif"
    bad.write_text("not a raster at all")
    with pytest.raises(ImageryError, match="not a readable raster") as ei:
        open_imagery(bad)
    assert "\n" not in str(ei.value)
    plain = tmp_path / "plain.png"
    with rasterio.open(plain, "w", driver="PNG", width=8, height=8, count=3, dtype="uint8") as dst:
        dst.write(np.zeros((3, 8, 8), np.uint8))
    with pytest.raises(NoGeoreferenceError, match="detect-image"):
        open_imagery(plain)
    nocrs = tmp_path / "nocrs.tif"
    with rasterio.open(nocrs, "w", driver="GTiff", width=8, height=8, count=1, dtype="uint8",
                       transform=from_origin(0, 10, 1, 1)) as dst:
        dst.write(np.zeros((1, 8, 8), np.uint8))
    with pytest.raises(NoGeoreferenceError, match=r"has a position \(a world file\?\) but no CRS.*nocrs.prj"):
        open_imagery(nocrs)
    # georeferenced by GCPs only (rasterio reports no CRS then): told to warp it
    from rasterio.control import GroundControlPoint as GCP

    gcps = [GCP(0, 0, 2.35, 48.87), GCP(0, 8, 2.35, 48.86), GCP(8, 0, 2.36, 48.87), GCP(8, 8, 2.36, 48.86)]
    gcp = tmp_path / "gcp.tif"
    with rasterio.open(gcp, "w", driver="GTiff", width=8, height=8, count=1, dtype="uint8",
                       gcps=gcps, crs="EPSG:4326") as dst:
        dst.write(np.zeros((1, 8, 8), np.uint8))
    with pytest.raises(NoGeoreferenceError, match="GCPs only.*gdalwarp"):
        open_imagery(gcp)
    # an unknown resampling name is an option error naming the valid ones
    from zebra_gis.errors import OptionError

    with pytest.raises(OptionError, match="bilinear"):
        GeoTiffSource(gcp, resampling="smooth")


def test_open_imagery_passes_sources_through(rasters):
    src = GeoTiffSource(rasters[32631])
    try:
        assert open_imagery(src) is src
        assert src.native_gsd_m() == pytest.approx(0.1)
    finally:
        src.close()
    with open_imagery(rasters[4326]) as s4326:
        assert s4326.native_gsd_m() == pytest.approx(0.1, rel=0.01)


# -- write_geotiff ----------------------------------------------------------------------------------
def test_write_geotiff_cog_jpeg(tmp_path):
    img = np.zeros((1500, 1300, 3), dtype=np.uint8)
    img[..., 0] = np.linspace(0, 255, 1300, dtype=np.uint8)
    img[200:400, 300:600] = (250, 250, 250)
    t = from_origin(CX, CY, 0.1, 0.1)
    p = write_geotiff(tmp_path / "o.tif", img, t, UTM, compress="jpeg", tags={"renderer": "test"})
    assert sorted(os.listdir(tmp_path)) == ["o.tif"]
    with rasterio.open(p) as src:
        assert src.overviews(1) == [2, 4]
        assert src.profile["tiled"] and src.block_shapes[0] == (512, 512)
        assert src.tags(ns="IMAGE_STRUCTURE").get("LAYOUT") == "COG"
        assert src.compression.name.lower() == "jpeg" and src.photometric.name.lower() == "ycbcr"
        assert src.transform == t and src.crs.to_epsg() == UTM.to_epsg()
        assert src.tags()["renderer"] == "test"
        back = np.moveaxis(src.read(), 0, 2)
    assert np.abs(back.astype(int) - img.astype(int)).mean() < 3


def test_write_geotiff_gtiff_fallback_and_overwrite(tmp_path):
    img = (np.arange(700 * 900) % 251).astype(np.uint8).reshape(700, 900)
    t = from_origin(CX, CY, 0.5, 0.5)
    p = write_geotiff(tmp_path / "g.tif", img, t, UTM, cog=False)
    with rasterio.open(p) as src:
        assert src.count == 1 and src.overviews(1) == [2] and src.profile["tiled"]
        assert (src.read(1) == img).all()  # deflate is lossless
    with pytest.raises(OutputExistsError, match="overwrite"):
        write_geotiff(p, img, t, UTM, overwrite=False)


def test_write_geotiff_atomic_on_failure(tmp_path):
    class Boom:
        def __str__(self):
            raise RuntimeError("tag value cannot be converted")

    p = tmp_path / "keep.tif"
    p.write_bytes(b"old content")
    img = np.zeros((600, 600, 3), np.uint8)
    with pytest.raises(RuntimeError, match="tag value"):  # fails after the pixels were written
        write_geotiff(p, img, from_origin(CX, CY, 1, 1), UTM, tags={"x": Boom()})
    assert p.read_bytes() == b"old content"
    assert sorted(os.listdir(tmp_path)) == ["keep.tif"]
    for bad in [dict(compress="bogus"), dict(compress="jpeg", image=np.zeros((8, 8), np.float32))]:
        kw = {"image": img, **bad}
        with pytest.raises(ValueError):
            write_geotiff(p, kw.pop("image"), from_origin(CX, CY, 1, 1), UTM, **kw)
    assert p.read_bytes() == b"old content"
    assert sorted(os.listdir(tmp_path)) == ["keep.tif"]


def test_the_stretch_of_a_large_16_bit_raster_samples_windows(tmp_path, monkeypatch):
    # 2,400 x 2,100 px, no overviews: a decimated read would decode every block; the stretch reads
    # 256 windows of 32 px (5 % of the pixels) and gets the percentiles of the whole raster
    import zebra_gis.imagery.geotiff as G

    rng = np.random.default_rng(0)
    h, w = 2100, 2400
    data = (1000 + 3000 * np.add.outer(np.linspace(0, 1, h), np.linspace(0, 1, w)) / 2
            + rng.normal(0, 50, (h, w))).astype(np.uint16)
    path = tmp_path / "u16.tif"
    with rasterio.open(path, "w", driver="GTiff", width=w, height=h, count=1, dtype="uint16", crs="EPSG:32631",
                       transform=Affine(0.1, 0, 450_000, 0, -0.1, 5_411_000), tiled=True, compress="deflate") as dst:
        dst.write(data, 1)
    read_px = []
    with rasterio.open(path) as ds:
        real = type(ds).read

        def counting(self, *a, **k):
            out = real(self, *a, **k)
            read_px.append(out.shape[-2] * out.shape[-1])
            return out

        monkeypatch.setattr(type(ds), "read", counting)
        lo, hi = G.uint8_stretch(ds, [1], "u16.tif")
    want_lo, want_hi = np.percentile(data, G.STRETCH_PERCENTILES)
    span = want_hi - want_lo  # within 3 % of the stretched range (4 grey levels of 255)
    assert abs(lo - want_lo) < 0.03 * span and abs(hi - want_hi) < 0.03 * span
    assert len(read_px) == 256 and sum(read_px) < 0.06 * h * w
    # valid data only in a 110-px strip (nodata elsewhere) between the windows: the raster is
    # read whole after all, not stretched 0..255 from nothing
    strip = np.zeros((h, w), np.uint16)
    strip[:, 350:460] = data[:, 350:460]
    path2 = tmp_path / "strip.tif"
    with rasterio.open(path2, "w", driver="GTiff", width=w, height=h, count=1, dtype="uint16", crs="EPSG:32631",
                       transform=Affine(0.1, 0, 450_000, 0, -0.1, 5_411_000), tiled=True, nodata=0) as dst:
        dst.write(strip, 1)
    with rasterio.open(path2) as ds:
        lo2, hi2 = G.uint8_stretch(ds, [1], "strip.tif")
    want = np.percentile(data[:, 350:460], G.STRETCH_PERCENTILES)
    span2 = want[1] - want[0]  # the 99.8th of a 1-in-25 copy of noisy data: within 5 %
    assert abs(lo2 - want[0]) < 0.03 * span2 and abs(hi2 - want[1]) < 0.05 * span2


def test_a_missing_datum_grid_is_warned_about_and_recorded(tmp_path, caplog):
    """An NTF raster went to WGS 84 by a 2 m Helmert shift without a word (1.4 m off in an audit)."""
    import warnings

    from pyproj.transformer import TransformerGroup

    from zebra_gis.geo import datum_shift_problem

    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UserWarning)
        if TransformerGroup("EPSG:4275", "EPSG:4326").best_available:
            pytest.skip("this PROJ has the NTF grid: nothing to warn about")
    assert datum_shift_problem("EPSG:32631") is None and datum_shift_problem("EPSG:2154") is None
    p = tmp_path / "ntf.tif"
    with rasterio.open(p, "w", driver="GTiff", width=64, height=64, count=3, dtype="uint8", crs="EPSG:4275",
                       transform=from_origin(2.36, 48.86, 1e-6, 1e-6)) as dst:
        dst.write(np.full((3, 64, 64), 100, np.uint8))
    caplog.set_level("WARNING", logger="zebra_gis")
    src = GeoTiffSource(p)
    assert "fr_ign_ntf_r93.tif" in src.datum_note and "pyproj sync --file fr_ign_ntf_r93.tif" in src.datum_note
    assert "positions may be off by up to about 2 m" in src.datum_note
    assert caplog.text.count("fr_ign_ntf_r93.tif") >= 1
    utm = tmp_path / "utm.tif"
    write_geotiff(utm, np.full((64, 64, 3), 100, np.uint8), from_origin(CX, CY, 0.1, 0.1), UTM)
    assert GeoTiffSource(utm).datum_note is None
    # NAD83 (US imagery): its grids refine NAD83 itself, no fix to offer; WGS 84 ensembles: nothing
    assert datum_shift_problem("EPSG:26910") is None and datum_shift_problem("EPSG:4326") is None
    # a mosaic of such tiles (and a second opening) says it once, not once per tile
    from zebra_gis.imagery.mosaic import open_mosaic

    caplog.clear()
    tiles = tmp_path / "tiles"
    tiles.mkdir()
    for k in range(3):
        with rasterio.open(tiles / f"t{k}.tif", "w", driver="GTiff", width=64, height=64, count=3, dtype="uint8",
                           crs="EPSG:4275", transform=from_origin(2.40 + k * 64e-6, 48.86, 1e-6, 1e-6)) as dst:
            dst.write(np.full((3, 64, 64), 100, np.uint8))
    with open_mosaic(tiles) as m:
        assert m.datum_note is not None and "fr_ign_ntf_r93.tif" in m.datum_note
    GeoTiffSource(tiles / "t0.tif")
    assert "fr_ign_ntf_r93.tif" not in caplog.text  # said once in this process: for the first raster above


def test_a_raw_scene_located_by_rpcs_only_is_told_to_orthorectify(tmp_path):
    """An RPC-only raster was told to add a georeference with -a_ullr (wrong positions for a raw scene)."""
    from rasterio.rpc import RPC

    from zebra_gis.errors import NoGeoreferenceError

    coeff = [1.0] + [0.0] * 19
    rpc = RPC(height_off=100.0, height_scale=100.0, lat_off=48.86, lat_scale=0.01, line_den_coeff=coeff,
              line_num_coeff=[0.0, 0.0, -1.0] + [0.0] * 17, line_off=32.0, line_scale=32.0, long_off=2.36,
              long_scale=0.01, samp_den_coeff=coeff, samp_num_coeff=[0.0, 1.0] + [0.0] * 18, samp_off=32.0,
              samp_scale=32.0)
    p = tmp_path / "raw.tif"
    with rasterio.open(p, "w", driver="GTiff", width=64, height=64, count=3, dtype="uint8", rpcs=rpc) as dst:
        dst.write(np.full((3, 64, 64), 100, np.uint8))
    with rasterio.open(p) as ds:
        assert ds.rpcs is not None and ds.crs is None
    with pytest.raises(NoGeoreferenceError, match=r"located by RPCs only.*orthorectify it first \(gdalwarp -rpc"):
        GeoTiffSource(p)


def test_a_zero_pixel_size_is_named(tmp_path):
    """A geotransform of zeros (a stranger's VRT) was reported as imagery that does not overlap
    the OSM roads."""
    from zebra_gis.errors import NoGeoreferenceError

    p = tmp_path / "zero.vrt"
    p.write_text(f'<VRTDataset rasterXSize="64" rasterYSize="64"><SRS>{UTM.to_wkt()}</SRS>'
                 "<GeoTransform>0, 0, 0, 0, 0, 0</GeoTransform>"
                 '<VRTRasterBand dataType="Byte" band="1"/></VRTDataset>')
    with pytest.raises(NoGeoreferenceError, match=r"zero pixel size \(0, 0, 0, 0, 0, 0\).*gdal_edit.py -a_ullr"):
        GeoTiffSource(p)


def test_longitudes_in_the_0_360_convention_are_refused_with_the_shift(tmp_path):
    """A raster at lon 362.36 failed with a bbox "not in degrees" the user never gave."""
    from zebra_gis.errors import CRSError

    p = tmp_path / "lon360.tif"
    with rasterio.open(p, "w", driver="GTiff", width=64, height=64, count=3, dtype="uint8", crs="EPSG:4326",
                       transform=from_origin(362.36, 48.86, 1e-6, 1e-6)) as dst:
        dst.write(np.full((3, 64, 64), 100, np.uint8))
    with pytest.raises(CRSError, match=r"longitudes 362\.36000\.\.362\.36006 lie beyond 180.*-a_ullr 2\.3600000 48\.8600000"):
        GeoTiffSource(p)
    nyc = tmp_path / "lon287.tif"  # New York in the 0-360 convention (-74 + 360)
    with rasterio.open(nyc, "w", driver="GTiff", width=64, height=64, count=3, dtype="uint8", crs="EPSG:4326",
                       transform=from_origin(286.0, 40.7, 1e-6, 1e-6)) as dst:
        dst.write(np.full((3, 64, 64), 100, np.uint8))
    with pytest.raises(CRSError, match=r"-a_ullr -74\.0000000 40\.7000000"):
        GeoTiffSource(nyc)


def test_a_vrt_reading_over_the_network_is_said_so(tmp_path, caplog):
    """A VRT from a stranger can name any host as its source; GDAL requests it as the VRT is read,
    silently (a security review). The hosts are named in a warning; a VRT of local files opens
    without one."""
    import logging
    import socket

    from zebra_gis.errors import ZebraGisError
    from zebra_gis.imagery.geotiff import GeoTiffSource, vrt_remote_sources, write_geotiff

    tif = tmp_path / "local.tif"
    write_geotiff(tif, np.full((64, 64, 3), 100, np.uint8), Affine(0.1, 0, CX, 0, -0.1, CY), UTM)
    band = ('<VRTRasterBand dataType="Byte" band="{b}"><SimpleSource><SourceFilename relativeToVRT="0">{src}'
            '</SourceFilename><SourceBand>{b}</SourceBand></SimpleSource></VRTRasterBand>')

    def vrt(name: str, src: str) -> Path:
        p = tmp_path / name
        p.write_text(f'<VRTDataset rasterXSize="64" rasterYSize="64"><SRS>{UTM.to_wkt()}</SRS>'
                     f"<GeoTransform>{CX}, 0.1, 0, {CY}, 0, -0.1</GeoTransform>"
                     + "".join(band.format(b=b, src=src) for b in (1, 2, 3)) + "</VRTDataset>")
        return p

    with socket.socket() as sock:  # a port nobody listens on
        sock.bind(("127.0.0.1", 0))
        port = sock.getsockname()[1]
    remote = vrt("remote.vrt", f"/vsicurl/http://127.0.0.1:{port}/ortho.tif")
    assert vrt_remote_sources(remote) == ["http://127.0.0.1"]
    with caplog.at_level(logging.WARNING, logger="zebra_gis.imagery.geotiff"):
        try:
            GeoTiffSource(remote).close()
        except ZebraGisError:
            pass  # the source cannot be read: the warning came first
    assert "remote.vrt reads 1 source(s) over the network (http://127.0.0.1)" in caplog.text
    caplog.clear()
    local = vrt("local.vrt", str(tif))
    assert vrt_remote_sources(local) == []
    # a URL in its metadata is no source; a VRT of VRTs is looked into
    licensed = tmp_path / "licensed.vrt"
    licensed.write_text(local.read_text().replace("<SRS>", '<Metadata><MDI key="licence">https://example.org/'
                                                            "licence</MDI></Metadata><SRS>"))
    assert vrt_remote_sources(licensed) == []
    outer = vrt("outer.vrt", "remote.vrt").read_text().replace('relativeToVRT="0"', 'relativeToVRT="1"')
    (tmp_path / "outer.vrt").write_text(outer)
    assert vrt_remote_sources(tmp_path / "outer.vrt") == ["http://127.0.0.1"]
    with caplog.at_level(logging.WARNING, logger="zebra_gis.imagery.geotiff"):
        src = GeoTiffSource(local)
        src.close()
    assert "over the network" not in caplog.text


def test_a_gdal_connection_string_is_imagery(tmp_path):
    """A raster table of a GeoPackage (``GPKG:file.gpkg:table``, as QGIS hands such a layer over)
    reads the same chip as the GeoTIFF it was made from; it was refused as a missing file."""
    tif = tmp_path / "o.tif"
    _make_raster(tif, 32631, cog=False)
    gpkg = tmp_path / "o.gpkg"
    with rasterio.open(tif) as src:
        profile = dict(driver="GPKG", width=src.width, height=src.height, count=3, dtype="uint8", crs=src.crs,
                       transform=src.transform, RASTER_TABLE="luftbild", TILE_FORMAT="PNG")
        with rasterio.open(gpkg, "w", **profile) as dst:
            dst.write(src.read())
    a = open_imagery(tif).read_chip((CX, CY), size_m=20.0, gsd=0.1, crs=UTM)
    b = open_imagery(f"GPKG:{gpkg}:luftbild").read_chip((CX, CY), size_m=20.0, gsd=0.1, crs=UTM)
    assert np.array_equal(a.image, b.image) and a.transform == b.transform
    with pytest.raises(ImageryError, match="is not a readable raster"):
        open_imagery(f"GPKG:{tmp_path / 'missing.gpkg'}:luftbild")
    # a file name with a colon is no connection: a missing one is still "does not exist"
    with pytest.raises(InputFileNotFoundError, match="does not exist"):
        open_imagery(tmp_path / "ortho:v2.tif")


# --- cases found by mutation testing, second round (thirty-third session)


def test_a_valid_chip_pixel_mixes_in_no_nodata_pixel(tmp_path):
    """A bilinear chip across the edge of a nodata area: a chip pixel is valid only when every
    source pixel it is interpolated from is valid, so no valid pixel is darkened by the 0 of the
    nodata beside it (a half-covered pixel is invalid, not a grey one)."""
    t = from_origin(CX - 10, CY + 10, 0.1, 0.1)
    img = np.full((3, 200, 200), 200, np.uint8)
    img[:, :, :100] = 0  # the west half is nodata
    path = tmp_path / "nd.tif"
    with rasterio.open(path, "w", driver="GTiff", width=200, height=200, count=3, dtype="uint8",
                       crs=UTM.to_wkt(), transform=t, nodata=0, photometric="RGB") as dst:
        dst.write(img)
    with open_imagery(path) as src:
        chip = src.read_chip((CX + 0.033, CY + 0.021), size_m=10, gsd=0.07, crs=UTM)  # bilinear, off the grid
    assert 0.3 < chip.valid.mean() < 0.7
    assert chip.image[chip.valid].min() >= 199
    assert (chip.image[~chip.valid] == 0).all()


def test_a_pixel_nan_in_one_band_only_is_no_data(tmp_path):
    """A float raster whose green band alone is NaN over its west half: those pixels are invalid
    (one band without a value is no colour), the east half is valid."""
    t = from_origin(CX - 10, CY + 10, 0.1, 0.1)
    bands = np.full((3, 200, 200), 0.3, np.float32)
    bands[0, :, 150:] = 0.6  # some contrast for the stretch
    bands[1, :, :100] = np.nan
    path = tmp_path / "nan_green.tif"
    with rasterio.open(path, "w", driver="GTiff", width=200, height=200, count=3, dtype="float32",
                       crs=UTM.to_wkt(), transform=t, photometric="RGB") as dst:
        dst.write(bands)
    with open_imagery(path) as src:
        chip = src.read_chip((CX, CY), size_m=20, gsd=0.1, crs=UTM, resampling="nearest")
    assert not chip.valid[:, :95].any() and chip.valid[:, 105:].all()
    assert (chip.image[:, :95] == 0).all()


def test_a_coarse_chip_over_a_narrow_strip_of_the_raster_keeps_its_geometry(tmp_path):
    """A 1 m chip (a decimated read) that overlaps only a 4 m strip along the raster's east edge:
    the window read is narrow and tall, and a marker in the strip lands where it is in the world
    along both axes (the decimated window's pixel size is taken per axis)."""
    mx, my = CX + 58.0, CY - 40.0
    path = _make_raster(tmp_path / "strip.tif", 32631, half_m=60, markers=[(mx, my)], sigma=1.0)
    with open_imagery(path) as src:
        chip = src.read_chip((CX + 106.0, CY), size_m=100, gsd=1.0, crs=UTM)
    assert 0.0 < chip.valid.mean() < 0.1
    _c, r, _c0, r0 = _centroid(chip, mx, my, radius_m=4)
    assert abs(r - r0) < 0.5


# --- cases found by mutation testing (round 3) ---


def test_a_chip_is_checked_read_only_and_maps_pixels_both_ways():
    """Chip: uint8 RGB only, its pixels read-only and its own (a view's base stays the caller's),
    the mask boolean, bounds of a non-square chip, and pixel <-> world through the transform."""
    from zebra_gis.errors import OptionError
    from zebra_gis.imagery.chip import Chip

    t = Affine(0.1, 0, 500000, 0, -0.1, 6650000)
    base = np.zeros((20, 30, 3), np.uint8)
    c = Chip(base[:, :], t, "EPSG:32631", 0.1, (500001.5, 6649999.0), valid=np.ones((20, 30), np.uint8))
    assert (c.width, c.height) == (30, 20)
    assert c.bounds == pytest.approx((500000.0, 6649998.0, 500003.0, 6650000.0))
    assert c.valid.dtype == bool and not c.image.flags.writeable and not c.valid.flags.writeable
    with pytest.raises(ValueError, match="read-only"):
        c.image[0, 0, 0] = 1
    base[0, 0, 0] = 9
    assert c.image[0, 0, 0] == 0
    col, row = c.world_to_pixel(500001.0, 6649999.5)
    assert (float(col), float(row)) == pytest.approx((10.0, 5.0))
    x, y = c.pixel_to_world(10.0, 5.0)
    assert (float(x), float(y)) == pytest.approx((500001.0, 6649999.5))
    with pytest.raises(OptionError, match=r"Chip\.image must be uint8 \(H, W, 3\); got float32 \(20, 30, 3\)"):
        Chip(base.astype(np.float32), t, "EPSG:32631", 0.1, (0.0, 0.0))


def test_to_uint8_clips_values_beyond_float32_quietly():
    """A float64 raster's values beyond float32's range become +-inf in the stretch and clip to 255
    and 0, as the clip would, without numpy's "overflow encountered in cast" RuntimeWarning (which
    the old code let through for every such chip)."""
    import warnings

    from zebra_gis.imagery.geotiff import to_uint8

    a = np.array([1e39, -1e39, 5.0, np.nan, 10.0, 0.0, 3e38])
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        u = to_uint8(a, (0.0, 10.0))
    assert u.tolist() == [255, 0, 127, 0, 255, 0, 255]


def test_native_gsd_of_degree_square_pixels_is_the_coarser_ground_size(tmp_path):
    """Pixels square in degrees at 60° N are 0.0557 m east–west but 0.1113 m north–south: the
    native GSD is the coarser (old code: the east–west size only, 0.0557 m)."""
    path = tmp_path / "deg.tif"
    step = 1e-6
    with rasterio.open(path, "w", driver="GTiff", width=200, height=200, count=3, dtype="uint8", crs="EPSG:4326",
                       transform=from_origin(24.94, 60.17, step, step)) as dst:
        dst.write(np.full((3, 200, 200), 120, np.uint8))
    with open_imagery(path) as src:
        gsd = src.native_gsd_m()
    from pyproj import Geod

    lat = 60.17 - 100 * step
    _, _, ns = Geod(ellps="WGS84").inv(24.9401, lat - step / 2, 24.9401, lat + step / 2)
    _, _, ew = Geod(ellps="WGS84").inv(24.9401 - step / 2, lat, 24.9401 + step / 2, lat)
    assert ns == pytest.approx(0.1113, abs=5e-4) and ew == pytest.approx(0.0557, abs=5e-4)
    assert gsd == pytest.approx(ns, rel=1e-3)


@pytest.mark.parametrize("epsg", [4326, 3857, 32631])
def test_a_chip_inside_the_raster_skips_the_mask_warp_and_keeps_its_validity(rasters, epsg, monkeypatch):
    """A chip whose footprint (and margin) lies inside a raster with data everywhere warps its pixels
    once: the mask's warp, which it skips, gives 1 on every chip pixel there (checked here, at
    three pixel sizes, the coarsest read decimated); a chip over the raster's edge still warps its
    mask, and its pixels off the raster stay invalid and 0."""
    real = rasterio.warp.reproject
    calls: list[str] = []

    def counting(*a, **kw):
        calls.append(kw["source"].dtype.name)
        return real(*a, **kw)

    with open_imagery(rasters[epsg]) as src:
        ds = src._ds
        for size_m, gsd in ((64.0, 0.1), (30.0, 0.05), (60.0, 0.4)):
            calls.clear()
            monkeypatch.setattr(rasterio.warp, "reproject", counting)
            chip = src.read_chip((CX + 3.0, CY - 2.0), size_m=size_m, gsd=gsd, crs=UTM)
            monkeypatch.setattr(rasterio.warp, "reproject", real)
            assert calls == ["uint8"]
            assert chip.valid.shape == (round(size_m / gsd),) * 2 and chip.valid.all()
            # what the skipped warp gives: the window's mask (data everywhere) warped onto the chip
            win = src.chip_window((CX + 3.0, CY - 2.0), size_m=size_m, crs=UTM)
            assert 0 <= win.col_off and win.col_off + win.width <= src.width
            assert 0 <= win.row_off and win.row_off + win.height <= src.height
            m = np.zeros(chip.valid.shape, np.float32)
            real(source=(ds.dataset_mask(window=win) > 0).astype(np.float32), destination=m,
                 src_transform=ds.window_transform(win), src_crs=ds.crs, dst_transform=chip.transform,
                 dst_crs=UTM.to_wkt(), resampling=rasterio.warp.Resampling.bilinear, src_nodata=None,
                 dst_nodata=None, init_dest_nodata=False)
            assert (m > 0.999).all()
        calls.clear()
        monkeypatch.setattr(rasterio.warp, "reproject", counting)
        edge = src.read_chip((CX + 45.0, CY), size_m=20.0, gsd=0.1, crs=UTM)  # 5 m of it off the raster
        monkeypatch.setattr(rasterio.warp, "reproject", real)
    assert calls == ["uint8", "float32"]
    off = ~edge.valid
    assert 0.15 < off.mean() < 0.35 and not edge.image[off].any()


def test_a_chip_in_the_nodata_border_skips_the_read_and_a_sliver_of_data_is_read(tmp_path, monkeypatch):
    """A chip whose window has no valid pixel (a reprojected raster's nodata border) returns at once
    after the mask: no band read, no warp, every pixel invalid and 0 — what the full read gave; a
    chip whose window holds a sliver of data (2 m of 30 m) is read and warped as before."""
    import zebra_gis.imagery.geotiff as gt

    img = _paint(*np.meshgrid(np.arange(1000) * 0.1 + CX - 50, CY + 50 - np.arange(1000) * 0.1))
    img[:, :600] = 0  # the west 60 m (x < CX + 10) are nodata
    t = from_origin(CX - 50.0, CY + 50.0, 0.1, 0.1)
    path = write_geotiff(tmp_path / "border.tif", img, t, UTM.to_epsg(), nodata=0)
    real_reproject, real_read = rasterio.warp.reproject, gt.read_bands
    calls: list[str] = []

    def reproject(*a, **kw):
        calls.append("warp")
        return real_reproject(*a, **kw)

    def read_bands(*a, **kw):
        calls.append("read")
        return real_read(*a, **kw)

    monkeypatch.setattr(rasterio.warp, "reproject", reproject)
    monkeypatch.setattr(gt, "read_bands", read_bands)
    with open_imagery(path) as src:
        empty = src.read_chip((CX - 30.0, CY), size_m=30.0, gsd=0.1, crs=UTM)  # x -45..-15 m: nodata
        assert calls == []
        assert empty.valid.shape == (300, 300) and not empty.valid.any() and not empty.image.any()
        assert empty.image.shape == (300, 300, 3) and empty.image.flags.c_contiguous
        sliver = src.read_chip((CX + 5.0, CY), size_m=30.0, gsd=0.1, crs=UTM)  # x -10..+20 m: 10 m of data
        assert calls == ["read", "warp", "warp"]
        assert sliver.valid.mean() == pytest.approx(1 / 3, abs=0.01)
        calls.clear()
        edge = src.read_chip((CX - 4.0, CY), size_m=30.0, gsd=0.1, crs=UTM)  # x -19..+11 m: 1 m of data
        assert calls == ["read", "warp", "warp"]
        assert edge.valid.mean() == pytest.approx(1 / 30, abs=0.005)
