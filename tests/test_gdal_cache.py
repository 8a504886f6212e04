"""GDAL's block cache while ``detect_crossings`` reads chips: ``gdal_cache_mb`` megabytes.

rasterio hands an integer ``GDAL_CACHEMAX`` to ``GDALSetCacheMax64``, which counts bytes: the
pipeline's ``GDAL_CACHEMAX=256`` was a 256-byte cache, in which no block stays, so every block
was decoded again for each band of a chip and for each row of the stretch's decimated read (a
12-bit 2000 x 2000 px orthophoto: 9.7 s for the stretch instead of 0.06 s; a float one 41 s).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import rasterio
from rasterio._env import get_gdal_config
from rasterio.warp import transform_bounds
from rasterio.windows import from_bounds

from zebra_gis.pipeline import detect_crossings

ROOT = Path(__file__).resolve().parent.parent
SAMPLE = ROOT / "sample_data"
OSM = SAMPLE / "paris_sample.osm.bz2"
ORTHO = SAMPLE / "paris_sample_ortho.tif"
BBOX = (2.3622, 48.8609, 2.3649, 48.8623)  # as in test_pipeline


def test_chips_are_read_with_the_block_cache_of_gdal_cache_mb(tmp_path):
    with rasterio.open(ORTHO) as src:
        win = from_bounds(*transform_bounds(4326, src.crs, *BBOX), transform=src.transform)
        win = win.round_offsets().round_lengths()
        data = src.read(window=win).astype(np.uint16) * 16  # 12-bit, as many aerial cameras
        tr, crs = src.window_transform(win), src.crs
    path = tmp_path / "ortho12.tif"
    with rasterio.open(path, "w", driver="GTiff", width=data.shape[2], height=data.shape[1], count=3,
                       dtype="uint16", crs=crs, transform=tr, compress="deflate", tiled=True) as dst:
        dst.write(data)
    before = get_gdal_config("GDAL_CACHEMAX")
    seen: list[int] = []

    def progress(done: int, total: int, message: str) -> bool:
        if message == "detecting crossings":
            seen.append(int(get_gdal_config("GDAL_CACHEMAX")))
        return True

    res = detect_crossings(osm=OSM, imagery=path, mode="corridors", bbox=BBOX, crs=None, max_chips=2,
                           gdal_cache_mb=64, progress=progress)
    assert res.stats["chips"] >= 2
    assert len(seen) >= 2 and set(seen) == {64 * 1024 * 1024}  # bytes (the old code: {64})
    assert get_gdal_config("GDAL_CACHEMAX") == before  # restored after the run
