"""16-bit imagery is stretched to 0–255 band by band (2nd–99.8th percentile of each band's valid pixels).

A raw 12-bit sensor's bands have gains of their own; one stretch common to the three kept their
colour cast, which the classifier rejects: on a 450 m crop of the sample with gains 16, 13, 9 the
common stretch verified 1 of the 28 crossings the uint8 original verifies, the per-band one 28.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import rasterio
from rasterio.enums import ColorInterp
from sample_crop import read_sample_crop

from zebra_gis.detect import read_image
from zebra_gis.imagery.geotiff import (
    GeoTiffSource,
    percentile_stretch,
    to_uint8,
    uint8_band_stretch,
)
from zebra_gis.pipeline import detect_crossings

ROOT = Path(__file__).resolve().parent.parent
OSM = ROOT / "sample_data" / "paris_sample.osm.bz2"
ORTHO = ROOT / "sample_data" / "paris_sample_ortho.tif"
BBOX = (2.3622, 48.8609, 2.3649, 48.8623)  # as in test_pipeline


@pytest.fixture(scope="module")
def crop():
    return read_sample_crop(BBOX)


def _u12(path: Path, rgb: np.ndarray, tr, crs, gains) -> Path:
    """The crop as 12-bit R, G, B (+ an NIR band) with a gain per band and an offset of 8."""
    data = np.stack([np.round(rgb[k].astype(float) * g + 8) for k, g in enumerate(gains)]
                    + [np.round(rgb.mean(axis=0) * 12)]).astype(np.uint16)
    with rasterio.open(path, "w", driver="GTiff", width=data.shape[2], height=data.shape[1], count=4,
                       dtype="uint16", crs=crs, transform=tr, compress="deflate", tiled=True) as dst:
        dst.colorinterp = [ColorInterp.red, ColorInterp.green, ColorInterp.blue, ColorInterp.undefined]
        dst.write(data)
    return path


def test_each_band_gets_its_own_stretch_so_band_gains_do_not_tint_the_chips(crop, tmp_path):
    rgb, tr, crs = crop
    even = _u12(tmp_path / "even.tif", rgb, tr, crs, (16, 16, 16))
    tinted = _u12(tmp_path / "tinted.tif", rgb, tr, crs, (16, 13, 9))
    with rasterio.open(tinted) as ds:
        scale = uint8_band_stretch(ds, [1, 2, 3], "tinted")
        for k, (lo, hi) in enumerate(scale):
            # (of a copy 1/4 the size: within 3 % of the whole band's percentiles)
            assert (lo, hi) == pytest.approx(percentile_stretch(ds.read(k + 1)), rel=0.03)
        assert scale[2][1] < 0.6 * scale[0][1]  # blue's top is 9/16 of red's
    h, w = rgb.shape[1:]
    center = tr @ (w // 2, h // 2)
    with GeoTiffSource(even) as se, GeoTiffSource(tinted) as st:
        ce = se.read_chip(center, size_m=60, gsd=0.1, crs=se.crs)
        ct = st.read_chip(center, size_m=60, gsd=0.1, crs=st.crs)
    diff = np.abs(ce.image.astype(int) - ct.image.astype(int))
    # the same picture whatever the gains (rounding of the 12-bit values: 2 levels); the common
    # stretch tinted it: blue 80 levels darker
    assert diff.max() <= 2 and diff.mean() < 0.6
    ie, _ = read_image(even)
    it, _ = read_image(tinted)
    assert np.abs(ie.astype(int) - it.astype(int)).max() <= 2  # detect-image reads it as detect does
    # a pair per band, bands first; a single pair as before
    arr = np.array([[[100, 200]], [[100, 200]]], dtype=np.uint16)
    assert to_uint8(arr, [(100, 200), (0, 400)]).tolist() == [[[0, 255]], [[63, 127]]]
    assert to_uint8(arr, (100, 200)).tolist() == [[[0, 255]], [[0, 255]]]


def test_the_pipeline_on_a_tinted_12_bit_copy_verifies_what_it_verifies_on_the_original(crop, tmp_path):
    rgb, tr, crs = crop
    tinted = _u12(tmp_path / "tinted.tif", rgb, tr, crs, (16, 13, 9))
    r8 = detect_crossings(osm=OSM, imagery=ORTHO, mode="corridors", bbox=BBOX, crs=None)
    r12 = detect_crossings(osm=OSM, imagery=tinted, mode="corridors", bbox=BBOX, crs=None)
    c8, c12 = r8.layers["crossings"], r12.layers["crossings"]
    v8 = c8[c8.verified.astype(bool)]
    v12 = c12[c12.verified.astype(bool)]
    assert len(v8) >= 10 and len(v12) == len(v8)
    p8 = np.c_[v8.geometry.x, v8.geometry.y]
    p12 = np.c_[v12.geometry.x, v12.geometry.y]
    d = np.sqrt(((p8[:, None] - p12[None]) ** 2).sum(-1))
    assert d.min(axis=1).max() < 1.0  # metres: each verified crossing of the original found again
