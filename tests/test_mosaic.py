"""Orthophotos delivered as tiles (``zebra_gis.imagery.mosaic``), on real GeoTIFFs cut from the sample.

The sample orthophoto is cut into tiles with rasterio; chips read across the tiles must equal
chips read from the uncut raster pixel for pixel, and the whole pipeline run on the folder must
find the same crossings, at the same places, as on the single file.
"""

from __future__ import annotations

import logging
from pathlib import Path

import numpy as np
import pytest
import rasterio
from click.testing import CliRunner
from rasterio.enums import ColorInterp
from rasterio.warp import Resampling, calculate_default_transform, reproject, transform_bounds
from rasterio.windows import Window

from zebra_gis.cli import main
from zebra_gis.errors import ImageryError, InputFileNotFoundError, NoGeoreferenceError
from zebra_gis.imagery.geotiff import GeoTiffSource, open_imagery
from zebra_gis.imagery.mosaic import MosaicSource, is_mosaic_spec, mosaic_files, open_mosaic
from zebra_gis.pipeline import detect_crossings

ROOT = Path(__file__).resolve().parent.parent
SAMPLE = ROOT / "sample_data"
OSM = SAMPLE / "paris_sample.osm.bz2"
ORTHO = SAMPLE / "paris_sample_ortho.tif"
# as in test_pipeline: a ~180 m x 150 m part of the sample with several intersections and crossings
BBOX = (2.3622, 48.8609, 2.3649, 48.8623)


def _write(path: Path, data: np.ndarray, transform, crs, **kw) -> Path:
    prof = {"driver": "GTiff", "width": data.shape[2], "height": data.shape[1], "count": data.shape[0],
            "dtype": data.dtype, "crs": crs, "transform": transform, "compress": "deflate"} | kw
    with rasterio.open(path, "w", **prof) as dst:
        dst.write(data)
    return path


@pytest.fixture(scope="module")
def crop(tmp_path_factory):
    """The BBOX part of the sample ortho as one GeoTIFF: (path, pixels, transform, crs)."""
    d = tmp_path_factory.mktemp("crop")
    with rasterio.open(ORTHO) as src:
        win = rasterio.windows.from_bounds(*rasterio.warp.transform_bounds(4326, src.crs, *BBOX),
                                           transform=src.transform).round_offsets().round_lengths()
        data = src.read(window=win)
        tr = src.window_transform(win)
        crs = src.crs
    return _write(d / "whole.tif", data, tr, crs), data, tr, crs


def _cut(folder: Path, data, tr, crs, cols, rows, *, skip=()) -> list[Path]:
    """Cut ``data`` into tiles at pixel ``cols`` x ``rows`` (inner boundaries)."""
    folder.mkdir(parents=True, exist_ok=True)
    xs = [0, *cols, data.shape[2]]
    ys = [0, *rows, data.shape[1]]
    out = []
    for j in range(len(ys) - 1):
        for i in range(len(xs) - 1):
            if (j, i) in skip:
                continue
            w = Window(xs[i], ys[j], xs[i + 1] - xs[i], ys[j + 1] - ys[j])
            part = data[:, ys[j]:ys[j + 1], xs[i]:xs[i + 1]]
            out.append(_write(folder / f"ortho_{j}_{i}.tif", part, rasterio.windows.transform(w, tr), crs))
    return out


@pytest.fixture(scope="module")
def whole_result(crop):
    return detect_crossings(osm=OSM, imagery=crop[0], mode="corridors", bbox=BBOX, crs=None)


def _seams_through_crossings(result, tr) -> tuple[list[int], list[int]]:
    """A vertical and a horizontal tile boundary through the centres of two detected crossings."""
    c = result.layers["crossings"]
    c = c[c.verified].sort_values("score", ascending=False)
    inv = ~tr
    col, row = (int(round(v)) for v in inv @ (c.geometry.iloc[0].x, c.geometry.iloc[0].y))
    _, row2 = (int(round(v)) for v in inv @ (c.geometry.iloc[1].x, c.geometry.iloc[1].y))
    return [col], sorted({row2, row if abs(row - row2) > 50 else row2 + 400})


def test_chips_across_tile_seams_equal_the_uncut_raster(crop, tmp_path):
    path, data, tr, crs = crop
    tiles = _cut(tmp_path / "t", data, tr, crs, cols=[517, 1100], rows=[433])
    whole = GeoTiffSource(path)
    with open_mosaic(tmp_path / "t") as m:
        assert isinstance(m, MosaicSource) and len(m.tiles) == 6 and m.crs_groups == 1
        assert np.allclose(m.bounds, whole.bounds, atol=1e-6)
        assert np.allclose(m.bounds_lonlat(), whole.bounds_lonlat(), atol=1e-9)
        assert m.native_gsd_m() == pytest.approx(whole.native_gsd_m(), rel=1e-9)
        seam = tr @ (517, 433)  # the corner of four tiles
        for center in (seam, (seam[0] + 7.31, seam[1] - 2.9), (tr.c + 3.0, tr.f - 3.0)):
            for gsd in (0.1, 0.137, 0.2):
                a = whole.read_chip(center, size_m=48, gsd=gsd, crs=whole.crs)
                b = m.read_chip(center, size_m=48, gsd=gsd, crs=whole.crs)
                both = a.valid & b.valid
                assert (a.valid == b.valid).mean() > 0.999
                diff = np.abs(a.image.astype(int) - b.image.astype(int))[both]
                # identical pixels; off the raster's outer edge a bilinear chip coarser than the
                # raster may differ by a few grey levels in its last row / column
                assert np.mean(diff == 0) > 0.995 and (gsd > 0.1 or diff.max() == 0), (center, gsd)
                assert m.coverage_fraction(center, 48, whole.crs) == pytest.approx(
                    whole.coverage_fraction(center, 48, whole.crs), abs=1e-6)
        # the chip's source is the tile holding its centre
        c = m.read_chip((seam[0] + 10, seam[1] + 10), size_m=20, gsd=0.1, crs=whole.crs)
        assert Path(c.source).name == "ortho_0_1.tif"
        assert Path(m.tile_at(seam[0] - 10, seam[1] - 10, whole.crs)).name == "ortho_1_0.tif"
        assert m.tile_at(tr.c - 100, tr.f + 100, whole.crs) is None
    # a glob and a list of the same tiles are the same mosaic
    assert is_mosaic_spec(str(tmp_path / "t" / "*.tif")) and is_mosaic_spec(tiles)
    assert not is_mosaic_spec(path) and not is_mosaic_spec("https://a.b/{z}/{x}/{y}.png")
    assert mosaic_files(str(tmp_path / "t" / "ortho_0_*.tif")) == sorted(tiles[:3])
    with open_imagery(tiles[::-1]) as m2:
        assert isinstance(m2, MosaicSource) and len(m2.tiles) == 6


def test_nodata_alpha_holes_and_overlaps(crop, tmp_path):
    path, data, tr, crs = crop
    whole = GeoTiffSource(path)
    h, w = data.shape[1:]
    half = w // 2
    center = tr @ (half, h // 2)
    right = data[:, :, half - 200:]
    # the left tile's last 200 columns are nodata (0) and overlap the right tile; it is listed
    # last, so where it has data it wins, and where it has none the right tile shows through
    left = data[:, :, :half].copy()
    left[:, :, half - 200:] = 0
    d = tmp_path / "nodata"
    d.mkdir()
    _write(d / "a_right.tif", right, tr @ rasterio.Affine.translation(half - 200, 0), crs)
    _write(d / "b_left.tif", left, tr, crs, nodata=0)
    ref = whole.read_chip(center, size_m=60, gsd=0.1, crs=whole.crs)
    with open_mosaic(d) as m:
        chip = m.read_chip(center, size_m=60, gsd=0.1, crs=whole.crs)
        assert chip.valid.all() and np.array_equal(chip.image, ref.image)
    # the same with an alpha band instead of nodata
    d = tmp_path / "alpha"
    d.mkdir()
    alpha = np.full((1, h, half), 255, np.uint8)
    alpha[:, :, half - 200:] = 0
    _write(d / "a_right.tif", right, tr @ rasterio.Affine.translation(half - 200, 0), crs)
    with rasterio.open(d / "b_left.tif", "w", driver="GTiff", width=half, height=h, count=4, dtype="uint8",
                       crs=crs, transform=tr, photometric="RGB") as dst:
        dst.write(np.concatenate([data[:, :, :half], alpha]))
        dst.colorinterp = [ColorInterp.red, ColorInterp.green, ColorInterp.blue, ColorInterp.alpha]
    with open_mosaic(d) as m:
        chip = m.read_chip(center, size_m=60, gsd=0.1, crs=whole.crs)
        assert chip.valid.all() and np.array_equal(chip.image, ref.image)
    # a missing tile is a hole: no coverage, no valid pixel, zeros
    _cut(tmp_path / "hole", data, tr, crs, cols=[half], rows=[h // 2], skip={(1, 1)})
    with open_mosaic(tmp_path / "hole") as m:
        assert m.coverage_fraction(center, 40, whole.crs) == pytest.approx(0.75, abs=1e-3)
        inside_hole = tr @ (half + 200, h // 2 + 200)
        assert m.coverage_fraction(inside_hole, 20, whole.crs) == 0.0
        assert not m.covers(center, 40, whole.crs) and m.covers(tr @ (200, 200), 20, whole.crs)
        chip = m.read_chip(center, size_m=40, gsd=0.1, crs=whole.crs)
        assert chip.valid.mean() == pytest.approx(0.75, abs=0.01)
        assert chip.image[~chip.valid].max() == 0
        assert np.array_equal(chip.image[chip.valid],
                              whole.read_chip(center, size_m=40, gsd=0.1, crs=whole.crs).image[chip.valid])


def test_tiles_in_two_crs_and_two_resolutions(crop, tmp_path, caplog):
    """A delivery across a CRS border: one virtual raster per CRS, a chip filled from both."""
    path, data, tr, crs = crop
    whole = GeoTiffSource(path)
    h, w = data.shape[1:]
    half = w // 2
    d = tmp_path / "crs"
    d.mkdir()
    _write(d / "utm.tif", data[:, :, :half], tr, crs)
    right = data[:, :, half:]
    rtr = tr @ rasterio.Affine.translation(half, 0)
    bounds = rasterio.transform.array_bounds(h, w - half, rtr)
    t2, w2, h2 = calculate_default_transform(crs, "EPSG:2154", w - half, h, *bounds, resolution=0.1)
    out = np.zeros((3, h2, w2), np.uint8)
    reproject(right, out, src_transform=rtr, src_crs=crs, dst_transform=t2, dst_crs="EPSG:2154",
              resampling=Resampling.bilinear)
    _write(d / "lambert.tif", out, t2, "EPSG:2154", nodata=0)
    center = tr @ (half, h // 2)
    ref = whole.read_chip(center, size_m=40, gsd=0.1, crs=whole.crs)
    with open_mosaic(d) as m:
        assert m.crs_groups == 2
        chip = m.read_chip(center, size_m=40, gsd=0.1, crs=whole.crs)
        assert chip.valid.mean() > 0.995
        diff = np.abs(chip.image.astype(int) - ref.image.astype(int))[chip.valid & ref.valid]
        assert np.median(diff) <= 1 and np.mean(diff) < 2.0  # a second bilinear resampling
        assert m.coverage_fraction(center, 40, whole.crs) == pytest.approx(1.0, abs=1e-3)
    # a tile at twice the pixel size: read at the finest, with a warning
    d = tmp_path / "res"
    d.mkdir()
    _write(d / "fine.tif", data[:, :, :half], tr, crs)
    coarse = np.zeros((3, h // 2, (w - half) // 2), np.uint8)
    ctr = rtr @ rasterio.Affine.scale(2)
    reproject(right[:, :coarse.shape[1] * 2, :coarse.shape[2] * 2], coarse, src_transform=rtr, src_crs=crs,
              dst_transform=ctr, dst_crs=crs, resampling=Resampling.average)
    _write(d / "coarse.tif", coarse, ctr, crs)
    with caplog.at_level(logging.WARNING, logger="zebra_gis.imagery.mosaic"), open_mosaic(d) as m:
        assert m.native_gsd_m() == pytest.approx(0.1, rel=1e-6)
        chip = m.read_chip(center, size_m=40, gsd=0.1, crs=whole.crs)
        assert chip.valid.mean() > 0.99
        assert np.array_equal(chip.image[:, :199], ref.image[:, :199])  # the fine tile, untouched
    assert "pixel sizes from 0.1 to 0.2" in caplog.text


def test_overlapping_tiles_in_two_crs_are_read_finest_on_the_ground_first(crop, tmp_path):
    """A 0.40 m tile in degrees over a 0.10 m UTM one: ranked by pixel size in CRS units (4e-6
    degrees < 0.1 m) the coarse tile filled every chip (11 crossings instead of 16 in an audit)."""
    path, data, tr, crs = crop
    whole = GeoTiffSource(path)
    h, w = data.shape[1:]
    d = tmp_path / "two"
    d.mkdir()
    _write(d / "a_fine_utm.tif", data, tr, crs)
    bounds = rasterio.transform.array_bounds(h, w, tr)
    t2, w2, h2 = calculate_default_transform(crs, "EPSG:4326", w, h, *bounds)
    t2 = t2 @ rasterio.Affine.scale(4)  # a quarter of the pixels each way: about 0.4 m
    w2, h2 = w2 // 4, h2 // 4
    coarse = np.zeros((3, h2, w2), np.uint8)
    reproject(data, coarse, src_transform=tr, src_crs=crs, dst_transform=t2, dst_crs="EPSG:4326",
              resampling=Resampling.average)
    _write(d / "b_coarse_4326.tif", coarse, t2, "EPSG:4326", nodata=0)
    center = tr @ (w // 2, h // 2)
    ref = whole.read_chip(center, size_m=30, gsd=0.1, crs=whole.crs)
    with open_mosaic(d) as m:
        assert m.crs_groups == 2 and m.native_gsd_m() == pytest.approx(0.1, rel=1e-3)
        assert m._sources[0].crs == whole.crs  # the UTM group first
        chip = m.read_chip(center, size_m=30, gsd=0.1, crs=whole.crs)
    assert np.array_equal(chip.image, ref.image)  # the fine tile's pixels, not the coarse one's


def test_bad_tiles_get_one_clear_error(crop, tmp_path):
    path, data, tr, crs = crop
    (tmp_path / "empty").mkdir()
    (tmp_path / "empty" / "notes.txt").write_text("tiles come later")
    with pytest.raises(ImageryError, match="holds no raster tiles"):
        open_imagery(tmp_path / "empty")
    with pytest.raises(ImageryError, match="matches no raster file"):
        open_imagery(str(tmp_path / "empty" / "*.tif"))
    with pytest.raises(InputFileNotFoundError, match="does not exist"):
        open_imagery(str(tmp_path / "nowhere" / "*.tif"))
    with pytest.raises(InputFileNotFoundError, match="does not exist"):
        open_imagery([path, tmp_path / "missing.tif"])
    # one tile without georeference: named, with the fix
    d = tmp_path / "nogeo"
    _cut(d, data, tr, crs, cols=[600], rows=[])
    with rasterio.open(d / "plain.tif", "w", driver="GTiff", width=50, height=50, count=3, dtype="uint8") as dst:
        dst.write(np.zeros((3, 50, 50), np.uint8))
    with pytest.raises(NoGeoreferenceError, match="plain.tif.*no georeference"):
        open_imagery(d)
    # a rotated tile, and mixed pixel types
    d = tmp_path / "rot"
    _cut(d, data, tr, crs, cols=[600], rows=[])
    _write(d / "rot.tif", data[:, :50, :50], tr @ rasterio.Affine.rotation(20), crs)
    with pytest.raises(ImageryError, match="rot.tif.*rotated"):
        open_imagery(d)
    d = tmp_path / "types"
    _cut(d, data, tr, crs, cols=[600], rows=[])
    _write(d / "wide.tif", data[:, :50, :50].astype(np.uint16) * 200, tr, crs)
    with pytest.raises(ImageryError, match="mix pixel types.*uint16"):
        open_imagery(d)
    # a JPEG without world file in the folder is not a tile; with one it is
    d = tmp_path / "jpg"
    _cut(d, data, tr, crs, cols=[], rows=[])
    (d / "preview.jpg").write_bytes(b"\xff\xd8\xff")
    assert [p.name for p in mosaic_files(d)] == ["ortho_0_0.tif"]


def test_pipeline_on_tiles_finds_what_it_finds_on_the_single_raster(crop, whole_result, tmp_path):
    """Tile boundaries through two crossings: the same crossings, the same places, the same scores."""
    path, data, tr, crs = crop
    cols, rows = _seams_through_crossings(whole_result, tr)
    tiles = _cut(tmp_path / "tiles", data, tr, crs, cols=cols, rows=rows)
    assert len(tiles) == 2 * (len(rows) + 1)
    res = detect_crossings(osm=OSM, imagery=tmp_path / "tiles", mode="corridors", bbox=BBOX, crs=None)
    a = whole_result.layers["crossings"].sort_values("score").reset_index(drop=True)
    b = res.layers["crossings"].sort_values("score").reset_index(drop=True)
    assert int(a.verified.sum()) >= 5
    assert len(a) == len(b) and list(a.verified) == list(b.verified)
    dist = a.geometry.distance(b.geometry)
    assert dist.max() < 0.01, dist.max()
    assert np.allclose(a.score, b.score, atol=1e-4)
    bearing = np.abs((a.crossing_bearing_deg - b.crossing_bearing_deg + 90) % 180 - 90)
    assert bearing.max() < 0.05
    # provenance: each crossing names its tile
    names = {Path(s).name for s in b.source_image}
    assert names <= {t.name for t in tiles} and len(names) >= 2
    assert res.run_info["imagery"] == str((tmp_path / "tiles").resolve())


def test_cli_detect_on_a_glob_of_tiles(crop, whole_result, tmp_path):
    path, data, tr, crs = crop
    _cut(tmp_path / "tiles", data, tr, crs, cols=[700], rows=[500])
    out = tmp_path / "c.gpkg"
    r = CliRunner().invoke(main, ["detect", "--osm", str(OSM), "--imagery", str(tmp_path / "tiles" / "ortho_*.tif"),
                                  "--bbox", ",".join(map(str, BBOX)), "--mode", "corridors", "--crs", "utm",
                                  "--out", str(out)])
    assert r.exit_code == 0, r.output
    import pyogrio

    got = pyogrio.read_dataframe(out, layer="crossings")
    ref = whole_result.layers["crossings"]
    assert len(got) == len(ref) and int(got.verified.sum()) == int(ref.verified.sum())
    r = CliRunner().invoke(main, ["detect", "--osm", str(OSM), "--imagery", str(tmp_path / "none_*.tif"),
                                  "--out", str(tmp_path / "d.gpkg")])
    assert r.exit_code != 0 and "matches no raster file" in r.output and "Traceback" not in r.output
    assert not (tmp_path / "d.gpkg").exists()


# --- cases found by mutation testing, second round (thirty-third session)


UTM = "EPSG:32631"
X0, Y0 = 452_000.0, 5_411_000.0


def test_a_coarser_crs_group_fills_only_what_the_finer_one_leaves(tmp_path):
    """A 0.1 m UTM tile under the west half of a chip and a coarse tile in degrees under all of it:
    the chip takes the fine tile's pixels where it has them and the coarse tile's only in the rest
    (the coarse tile never paints over the fine one)."""
    fine = _write(tmp_path / "fine.tif", np.full((3, 400, 200), 200, np.uint8),
                  rasterio.transform.from_origin(X0, Y0, 0.1, 0.1), UTM)
    w, s, e, n = transform_bounds(UTM, "EPSG:4326", X0 - 20, Y0 - 60, X0 + 60, Y0 + 20)
    coarse = _write(tmp_path / "coarse.tif", np.full((3, 200, 200), 50, np.uint8),
                    rasterio.transform.from_bounds(w, s, e, n, 200, 200), "EPSG:4326")
    with MosaicSource([coarse, fine]) as m:
        assert m.crs_groups == 2
        chip = m.read_chip((X0 + 20, Y0 - 20), size_m=30, gsd=0.1, crs=UTM)
    assert chip.valid.all()
    assert (chip.image[:, :140] == 200).all() and (chip.image[:, 160:] == 50).all()


def test_the_chip_source_is_the_last_listed_tile_under_its_centre(tmp_path):
    """Where two tiles of one CRS overlap the one listed last wins, and the chip names it as its
    source (in either listing order)."""
    a = _write(tmp_path / "a.tif", np.full((3, 200, 200), 100, np.uint8),
               rasterio.transform.from_origin(X0, Y0, 0.1, 0.1), UTM)
    b = _write(tmp_path / "b.tif", np.full((3, 200, 200), 180, np.uint8),
               rasterio.transform.from_origin(X0 + 10, Y0, 0.1, 0.1), UTM)
    for order, last, value in (([a, b], b, 180), ([b, a], a, 100)):
        with MosaicSource(order) as m:
            chip = m.read_chip((X0 + 15, Y0 - 10), size_m=4, gsd=0.1, crs=UTM)
        assert chip.source == str(last.resolve()) and (chip.image == value).all()


def test_a_coarser_tile_of_a_mosaic_is_upsampled_with_the_chips_resampling(tmp_path):
    """A 0.2 m tile beside a 0.1 m one (one CRS, read at 0.1 m): the coarse tile is upsampled
    bilinearly (the mosaic's resampling), so a ramp of 5 grey levels per coarse pixel stays a ramp
    of about 2.5 per chip pixel, not steps of 5 repeated twice (nearest)."""
    ramp = np.tile((np.arange(50) * 5).astype(np.uint8), (100, 1))
    coarse = _write(tmp_path / "coarse.tif", np.stack([ramp] * 3), rasterio.transform.from_origin(X0, Y0, 0.2, 0.2), UTM)
    fine = _write(tmp_path / "fine.tif", np.full((3, 200, 200), 90, np.uint8),
                  rasterio.transform.from_origin(X0 + 10, Y0, 0.1, 0.1), UTM)
    with MosaicSource([coarse, fine]) as m:
        chip = m.read_chip((X0 + 5, Y0 - 10), size_m=6, gsd=0.1, crs=UTM)
    steps = np.diff(chip.image[30, :, 0].astype(int))
    assert chip.valid.all() and steps.min() >= 2 and steps.max() <= 3


def test_a_chip_reaching_a_fifth_of_a_metre_past_the_mosaic_is_not_covered(crop, tmp_path):
    """covers() is "wholly inside" (to 1e-6): a 48 m chip whose west 0.2 m lies beyond the tiles
    (99.58 % inside) is not covered; one 0.2 m inside the edge is."""
    path, data, tr, crs = crop
    with MosaicSource(_cut(tmp_path / "t", data, tr, crs, [300], [250])) as m:
        y = tr.f - 60.0
        out = (tr.c + 24.0 - 0.2, y)
        assert m.coverage_fraction(out, 48, m.crs) == pytest.approx(1 - 0.2 / 48, abs=1e-6)
        assert not m.covers(out, 48, m.crs)
        assert m.covers((tr.c + 24.0 + 0.2, y), 48, m.crs)
