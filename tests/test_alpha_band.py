"""Transparency in an alpha band that GDAL does not take as the mask: RGB + NIR + alpha (five bands).

GDAL reads transparency from an alpha band only when it is the last of two (gray + alpha) or four
(RGBA) bands; the alpha of a five-band RGB + NIR + alpha orthophoto (a multispectral camera's,
a photogrammetry export's) is an ordinary band to it, and its dataset mask says every pixel is
valid. zebra_gis reads it as the mask all the same. Each test builds, from the sample ortho, the
same pixels as a four-band RGBA file (which GDAL masks by its alpha) and as a five-band one, the
transparent part white (as many exports leave it), and expects them to read alike.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import rasterio
from rasterio.enums import ColorInterp
from sample_crop import read_sample_crop

from zebra_gis.detect import read_image
from zebra_gis.errors import ImageryError
from zebra_gis.imagery.geotiff import (
    GeoTiffSource,
    dataset_mask,
    has_valid_pixels,
    uint8_stretch,
    unused_alpha_band,
    valid_pixels,
)
from zebra_gis.imagery.mosaic import open_mosaic
from zebra_gis.pipeline import detect_crossings

ROOT = Path(__file__).resolve().parent.parent
SAMPLE = ROOT / "sample_data"
OSM = SAMPLE / "paris_sample.osm.bz2"
ORTHO = SAMPLE / "paris_sample_ortho.tif"
# as in test_pipeline: a ~180 m x 150 m part of the sample with several intersections and crossings
BBOX = (2.3622, 48.8609, 2.3649, 48.8623)
RGBA = [ColorInterp.red, ColorInterp.green, ColorInterp.blue, ColorInterp.alpha]
RGBNA = [ColorInterp.red, ColorInterp.green, ColorInterp.blue, ColorInterp.undefined, ColorInterp.alpha]


@pytest.fixture(scope="module")
def crop():
    """The BBOX part of the sample ortho: (pixels, transform, crs)."""
    return read_sample_crop(BBOX)


def _write(path: Path, rgb: np.ndarray, alpha: np.ndarray, transform, crs, *, nir: bool) -> Path:
    """``rgb`` (3, H, W) + ``alpha`` (H, W) as RGBA, or as RGB + NIR + alpha with ``nir``."""
    bands = [rgb, (rgb.mean(axis=0) / 2).astype(rgb.dtype)[None], alpha[None]] if nir else [rgb, alpha[None]]
    data = np.concatenate(bands)
    with rasterio.open(path, "w", driver="GTiff", width=data.shape[2], height=data.shape[1], count=len(data),
                       dtype=data.dtype, crs=crs, transform=transform, photometric="RGB", compress="deflate",
                       tiled=True) as dst:
        dst.colorinterp = RGBNA if nir else RGBA  # (before the pixels: GDAL drops it after compressed ones)
        dst.write(data)
    return path


def _pair(folder: Path, crop, *, cut: int, dtype=np.uint8, scale: int = 1) -> tuple[Path, Path]:
    """The crop with its columns from ``cut`` on transparent (white under the alpha), as RGBA and
    as RGB + NIR + alpha."""
    data, tr, crs = crop
    rgb = data.astype(dtype) * scale
    rgb[:, :, cut:] = np.iinfo(dtype).max
    top = np.iinfo(dtype).max
    alpha = np.full(data.shape[1:], top, dtype)
    alpha[:, cut:] = 0
    return (_write(folder / "rgba.tif", rgb, alpha, tr, crs, nir=False),
            _write(folder / "rgbna.tif", rgb, alpha, tr, crs, nir=True))


def test_an_alpha_band_gdal_ignores_masks_chips_images_and_the_stretch(crop, tmp_path):
    data, tr, crs = crop
    w = data.shape[2]
    rgba, rgbna = _pair(tmp_path, crop, cut=w // 2)
    with rasterio.open(rgba) as a, rasterio.open(rgbna) as b:
        assert (b.dataset_mask() == 255).all()  # GDAL: every pixel of the five-band file is valid
        assert unused_alpha_band(a) is None and unused_alpha_band(b) == 5
        va, vb = valid_pixels(a), valid_pixels(b)
        assert vb[:, : w // 2].all() and not vb[:, w // 2:].any() and np.array_equal(va, vb)
        assert np.array_equal(dataset_mask(b, out_shape=(50, 60)) > 0, dataset_mask(a, out_shape=(50, 60)) > 0)
    center = tr @ (w // 2, data.shape[1] // 2)
    with GeoTiffSource(rgba) as sa, GeoTiffSource(rgbna) as sb:
        ca = sa.read_chip(center, size_m=40, gsd=0.1, crs=sa.crs)
        cb = sb.read_chip(center, size_m=40, gsd=0.1, crs=sb.crs)
    assert cb.valid.mean() == pytest.approx(0.5, abs=0.01)
    assert np.array_equal(cb.valid, ca.valid) and np.array_equal(cb.image, ca.image)
    assert cb.image[~cb.valid].max() == 0  # the white under the alpha is blanked, as in RGBA
    # detect-image reads it as detect does
    ia, _ = read_image(rgba)
    ib, _ = read_image(rgbna)
    assert np.array_equal(ia, ib) and ib[:, w // 2:].max() == 0
    # 12-bit RGB + NIR + alpha: the stretch leaves the transparent pixels out, as for RGBA
    d16 = tmp_path / "u16"
    d16.mkdir()
    rgba16, rgbna16 = _pair(d16, crop, cut=w // 2, dtype=np.uint16, scale=16)
    with rasterio.open(rgba16) as a, rasterio.open(rgbna16) as b:
        lo_a, hi_a = uint8_stretch(a, [1, 2, 3])
        lo_b, hi_b = uint8_stretch(b, [1, 2, 3])
    assert hi_a < 4096 and (lo_b, hi_b) == pytest.approx((lo_a, hi_a), rel=1e-6)
    # a fully transparent one is refused as a fully masked one is
    dz = tmp_path / "zero"
    dz.mkdir()
    _, empty = _pair(dz, crop, cut=0)
    with rasterio.open(empty) as b:
        assert not has_valid_pixels(b)
    with pytest.raises(ImageryError, match="no valid pixel"):
        read_image(empty)


def test_the_pipeline_on_rgb_nir_alpha_reads_the_transparent_part_as_no_imagery(crop, tmp_path):
    data, tr, crs = crop
    rgba, rgbna = _pair(tmp_path, crop, cut=data.shape[2] // 2)
    ra = detect_crossings(osm=OSM, imagery=rgba, mode="corridors", bbox=BBOX, crs=None)
    rb = detect_crossings(osm=OSM, imagery=rgbna, mode="corridors", bbox=BBOX, crs=None)
    sa = ra.layers["chips"]["status"].value_counts().to_dict()
    sb = rb.layers["chips"]["status"].value_counts().to_dict()
    assert sa.get("no_imagery", 0) >= 2 and sb == sa
    ca, cb = ra.layers["crossings"], rb.layers["crossings"]
    assert len(ca) >= 3 and len(cb) == len(ca) and int(cb.verified.sum()) == int(ca.verified.sum())
    pa = np.c_[ca.geometry.x, ca.geometry.y]
    pb = np.c_[cb.geometry.x, cb.geometry.y]
    assert np.abs(np.sort(pa, axis=0) - np.sort(pb, axis=0)).max() < 0.01  # metres
    ba = np.sort(ca.crossing_bearing_deg.to_numpy())
    bb = np.sort(cb.crossing_bearing_deg.to_numpy())
    assert np.abs(ba - bb).max() < 0.01  # degrees


def test_a_mosaic_tile_with_rgb_nir_alpha_lets_the_tile_below_show_through(crop, tmp_path):
    """Where a later-listed five-band tile is transparent, the earlier tile's pixels stay (its white
    covered them, valid, before)."""
    data, tr, crs = crop
    h, w = data.shape[1:]
    half = w // 2
    whole = tmp_path / "whole.tif"
    with rasterio.open(whole, "w", driver="GTiff", width=w, height=h, count=3, dtype="uint8", crs=crs,
                       transform=tr, compress="deflate") as dst:
        dst.write(data)
    d = tmp_path / "tiles"
    d.mkdir()
    with rasterio.open(d / "a_right.tif", "w", driver="GTiff", width=w - half + 200, height=h, count=3,
                       dtype="uint8", crs=crs, transform=tr @ rasterio.Affine.translation(half - 200, 0),
                       compress="deflate") as dst:
        dst.write(data[:, :, half - 200:])
    left = data[:, :, :half].copy()
    left[:, :, half - 200:] = 255
    alpha = np.full((h, half), 255, np.uint8)
    alpha[:, half - 200:] = 0
    _write(d / "b_left.tif", left, alpha, tr, crs, nir=True)
    center = tr @ (half, h // 2)
    with GeoTiffSource(whole) as src, open_mosaic(d) as m:
        ref = src.read_chip(center, size_m=60, gsd=0.1, crs=src.crs)
        chip = m.read_chip(center, size_m=60, gsd=0.1, crs=src.crs)
        assert Path(m.tile_at(center[0] - 5, center[1], src.crs)).name == "b_left.tif"
    assert chip.valid.all() and np.array_equal(chip.image, ref.image)


@pytest.mark.parametrize(("dtype", "nir", "nodata"), [("int16", True, None), ("float32", False, None),
                                                      ("uint8", False, 0)])
def test_a_mosaic_tile_whose_alpha_gdal_cannot_take_lets_the_tile_below_show_through(crop, tmp_path, dtype, nir,
                                                                                    nodata):
    """An int16 or float alpha band (GDAL takes only a byte or uint16 alpha as the mask, even the
    last of four bands) and an RGBA tile with a nodata value (GDAL's mask is then the nodata's):
    the later tile's transparent part and its nodata part let the earlier tile show through, as
    they read as no data from the tile alone."""
    data, tr, crs = crop
    h, w = data.shape[1:]
    half = w // 2
    base = data.astype(dtype) * (8 if dtype != "uint8" else 1)
    d = tmp_path / "tiles"
    d.mkdir()
    with rasterio.open(d / "a_whole.tif", "w", driver="GTiff", width=w, height=h, count=3, dtype=dtype, crs=crs,
                       transform=tr) as dst:
        dst.write(base)
    left = base.copy()
    left[:, :, half:] = 2000 if dtype != "uint8" else 255  # white under the alpha
    if nodata is not None:
        left[:, :, half - 100:half] = nodata  # opaque, but nodata
    alpha = np.full((h, w), 255, dtype)
    alpha[:, half:] = 0
    b = _write(d / "b_left.tif", left, alpha, tr, crs, nir=nir)
    if nodata is not None:
        with rasterio.open(b, "r+") as dst:
            dst.nodata = nodata
    with rasterio.open(b) as ds:
        assert unused_alpha_band(ds) == (5 if nir else 4)
    center = tr @ (half, h // 2)
    with GeoTiffSource(d / "a_whole.tif") as src, open_mosaic(d) as m:
        ref = src.read_chip(center, size_m=40, gsd=0.1, crs=src.crs)
        chip = m.read_chip(center, size_m=40, gsd=0.1, crs=src.crs)
    with open_mosaic([b]) as m:  # the tile alone: its transparent half (and nodata strip) without data
        alone = m.read_chip(center, size_m=40, gsd=0.1, crs=src.crs)
    assert chip.valid.all() and np.array_equal(chip.image, ref.image)
    # 200 of the chip's 400 columns are transparent, 100 more nodata where the tile declares it
    assert alone.valid.mean() == pytest.approx(0.5 if nodata is None else 0.25, abs=0.01)
    assert alone.image[~alone.valid].max() == 0
