"""A uint8 RGB + NIR GeoTIFF written with GDAL's defaults: its NIR band is marked alpha.

GDAL writes four uint8 bands as ``PHOTOMETRIC=RGB`` with an extra sample, so band 4 gets the
colour interpretation alpha and becomes the dataset's mask: wherever the NIR is 0 (shadow, dark
asphalt, water) the imagery read as "no data" (3.1 % of the sample ortho, every chip of the test
area partial). Band 4 of many values other than 0 and 255 is not a transparency mask: it is read as
a data band, with a warning naming the fix (``gdal_edit.py -colorinterp_4 undefined``).
"""

from __future__ import annotations

import logging
from pathlib import Path

import numpy as np
import pytest
import rasterio
from rasterio.enums import ColorInterp
from sample_crop import read_sample_crop

from zebra_gis.detect import read_image
from zebra_gis.imagery.geotiff import (
    GeoTiffSource,
    alpha_not_mask_share,
    dataset_mask,
    valid_pixels,
)
from zebra_gis.imagery.mosaic import open_mosaic
from zebra_gis.pipeline import detect_crossings

ROOT = Path(__file__).resolve().parent.parent
SAMPLE = ROOT / "sample_data"
OSM = SAMPLE / "paris_sample.osm.bz2"
ORTHO = SAMPLE / "paris_sample_ortho.tif"
BBOX = (2.3622, 48.8609, 2.3649, 48.8623)  # as in test_pipeline and test_alpha_band


@pytest.fixture(scope="module")
def crop():
    return read_sample_crop(BBOX)


def _nir(rgb: np.ndarray) -> np.ndarray:
    """An 8-bit NIR from the colours: vegetation bright (150 + 5 x its green excess), the rest by
    brightness less a dark offset, so that shadow and dark asphalt are 0 (1.6 % of the crop)."""
    a = rgb.astype(float)
    veg = a[1] - np.maximum(a[0], a[2])
    return np.clip(np.round(np.where(veg > 6, 150 + 5 * veg, a.mean(axis=0) - 40)), 0, 255).astype(np.uint8)


def _write(path: Path, data: np.ndarray, tr, crs) -> Path:
    """``data`` as a GeoTIFF with GDAL's defaults (no photometric, no colour interpretation given)."""
    with rasterio.open(path, "w", driver="GTiff", width=data.shape[2], height=data.shape[1], count=len(data),
                       dtype=data.dtype, crs=crs, transform=tr, compress="deflate", tiled=True) as dst:
        dst.write(data)
    return path


@pytest.fixture(scope="module")
def pair(crop, tmp_path_factory):
    rgb, tr, crs = crop
    d = tmp_path_factory.mktemp("nir")
    return (_write(d / "rgb.tif", rgb, tr, crs),
            _write(d / "rgbn.tif", np.concatenate([rgb, _nir(rgb)[None]]), tr, crs))


def test_an_nir_band_marked_alpha_is_read_as_data_with_a_warning(pair, caplog):
    rgb, rgbn = pair
    with rasterio.open(rgbn) as ds:
        assert ds.colorinterp[3] == ColorInterp.alpha  # GDAL's default for four uint8 bands
        gdal_valid = float((ds.dataset_mask() > 0).mean())
        assert gdal_valid == pytest.approx(0.9838, abs=1e-3)  # GDAL: the NIR's zeros are no data
        with caplog.at_level(logging.WARNING, logger="zebra_gis.imagery.geotiff"):
            share = alpha_not_mask_share(ds)
        assert share == pytest.approx(0.9824, abs=1e-3)
        assert "gdal_edit.py -colorinterp_4 undefined rgbn.tif" in caplog.text
        v = valid_pixels(ds)
        assert v is not None and v.all()  # (old: 0.9838)
        assert (dataset_mask(ds, out_shape=(40, 50)) == 255).all()
    h, w = read_image(rgb)[0].shape[:2]
    ia, _ = read_image(rgb)
    ib, _ = read_image(rgbn)
    assert np.array_equal(ia, ib)  # (old: 1.6 % of the pixels black)
    with rasterio.open(rgb) as ds:
        center = ds.transform @ (w // 2, h // 2)
    for open_ in (GeoTiffSource, lambda p: open_mosaic([p])):
        with open_(rgb) as sa, open_(rgbn) as sb:
            ca = sa.read_chip(center, size_m=60, gsd=0.1, crs=sa.crs)
            cb = sb.read_chip(center, size_m=60, gsd=0.1, crs=sb.crs)
        assert cb.valid.all() and np.array_equal(ca.image, cb.image)  # (old: valid 0.97, mosaic 0.97)


def test_a_real_alpha_feathered_at_its_edge_is_still_transparency(crop, tmp_path):
    rgb, tr, crs = crop
    alpha = np.full(rgb.shape[1:], 255, np.uint8)
    w = rgb.shape[2]
    alpha[:, w // 2:] = 0
    alpha[:, w // 2 - 100: w // 2] = np.linspace(255, 0, 100).astype(np.uint8)  # a 10 m feather: 5 %
    p = _write(tmp_path / "rgba.tif", np.concatenate([rgb, alpha[None]]), tr, crs)
    with rasterio.open(p) as ds:
        assert alpha_not_mask_share(ds) is None
        v = valid_pixels(ds)
        assert v is not None and v.mean() == pytest.approx((w // 2) / w, abs=1e-3)


def test_the_pipeline_on_rgb_nir_reads_what_it_reads_on_rgb(pair):
    rgb, rgbn = pair
    ra = detect_crossings(osm=OSM, imagery=rgb, mode="corridors", bbox=BBOX, crs=None)
    rb = detect_crossings(osm=OSM, imagery=rgbn, mode="corridors", bbox=BBOX, crs=None)
    sa = ra.layers["chips"]["status"].value_counts().to_dict()
    sb = rb.layers["chips"]["status"].value_counts().to_dict()
    assert sa == {"partial": 10, "processed": 2} and sb == sa  # (old: 12 partial)
    ca, cb = ra.layers["crossings"], rb.layers["crossings"]
    assert len(ca) == len(cb) == 14 and int(cb.verified.sum()) == 14
    pa = np.sort(np.c_[ca.geometry.x, ca.geometry.y], axis=0)
    pb = np.sort(np.c_[cb.geometry.x, cb.geometry.y], axis=0)
    assert np.abs(pa - pb).max() < 0.01  # metres (old: one crossing 1.10 m off)


def test_the_alpha_check_of_a_large_raster_without_overviews_reads_a_sample_of_its_tiles(tmp_path):
    # A 6,144 px RGBA GeoTIFF (576 tiles, no overviews) whose band 4 is an NIR (random values):
    # the check read the band decimated to 1,024 px, which decompresses every tile (as long as a
    # read of the whole band decimated so: 3.2 s on a 16,384 px file); it reads 144 tiles now (0.16 s).
    from rasterio.windows import Window

    n, p = 6144, tmp_path / "big_rgbn.tif"
    tile = np.random.default_rng(0).integers(0, 256, (4, 512, 512), dtype=np.uint8)
    with rasterio.open(p, "w", driver="GTiff", width=n, height=n, count=4, dtype="uint8", tiled=True,
                       compress="deflate", zlevel=1, crs="EPSG:2154",
                       transform=rasterio.transform.from_origin(650000, 6860000, 0.2, 0.2)) as dst:
        for r in range(0, n, 512):
            for c in range(0, n, 512):
                dst.write(tile, window=Window(c, r, 512, 512))
    class Reads:
        """The dataset, with each ``read`` call's tiles counted (a window: the tiles it meets; a
        read without one: all of them, decimated or not)."""

        def __init__(self, ds):
            self._ds, self.tiles = ds, set()

        def __getattr__(self, name):
            return getattr(self._ds, name)

        def read(self, *args, window=None, **kw):
            w = window or Window(0, 0, self._ds.width, self._ds.height)
            bh, bw = self._ds.block_shapes[0]  # (256 px tiles)
            c0, r0 = int(w.col_off) // bw, int(w.row_off) // bh
            c1, r1 = (int(w.col_off + w.width) - 1) // bw, (int(w.row_off + w.height) - 1) // bh
            self.tiles |= {(r, c) for r in range(r0, r1 + 1) for c in range(c0, c1 + 1)}
            return self._ds.read(*args, window=window, **kw)

    with rasterio.open(p) as ds:
        spy = Reads(ds)
        share = alpha_not_mask_share(spy)
        assert ds.block_shapes[0] == (256, 256)
    assert share == pytest.approx(254 / 256, abs=0.01)  # still told from a mask
    # old: every one of the 576 tiles decompressed (a decimated read of the band); now 144 of them
    assert len(spy.tiles) <= 144, len(spy.tiles)


def test_the_alpha_check_of_a_large_striped_raster_samples_all_of_it(tmp_path):
    # GDAL's default GeoTIFF is striped (each block a row of the full width): moving each window to
    # the start of its block put all 144 on column 0, the sample one 32 px strip of the left edge.
    # An RGB + NIR file, 2,400 px, whose left quarter has band 4 at 255 and the rest an NIR: the
    # share was None there (the NIR became the mask of 75 % of the file); 0.75, as a decimated read.
    n, p = 2400, tmp_path / "striped_rgbn.tif"
    data = np.full((4, n, n), 120, np.uint8)
    data[3] = 255
    data[3][:, n // 4:] = np.random.default_rng(0).integers(1, 255, (n, n - n // 4), dtype=np.uint8)
    with rasterio.open(p, "w", driver="GTiff", width=n, height=n, count=4, dtype="uint8", compress="deflate",
                       crs="EPSG:2154", transform=rasterio.transform.from_origin(650000, 6860000, 0.2, 0.2)) as dst:
        dst.write(data)
    with rasterio.open(p) as ds:
        assert ds.block_shapes[0][1] == n and ds.colorinterp[3] == ColorInterp.alpha and not ds.overviews(4)
        share = alpha_not_mask_share(ds)
    assert share == pytest.approx(0.75, abs=0.03)
