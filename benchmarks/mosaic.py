"""Benchmark: an orthophoto delivered as tiles (``zebra_gis.imagery.mosaic``) against one raster.

Usage: python benchmarks/mosaic.py [--tile 256] [--extent 5120] [--chips 30] [--size-m 64]

Cuts the sample orthophoto's top-left ``extent`` × ``extent`` px into ``tile`` × ``tile`` px
GeoTIFFs, opens the folder and reads random chips from it and from the uncut raster. Prints the
opening time, milliseconds per chip for both, and the largest pixel difference (0 expected).
"""

from __future__ import annotations

import argparse
import shutil
import tempfile
import time
from pathlib import Path

import numpy as np
import rasterio
from rasterio.windows import Window

from zebra_gis.imagery.geotiff import GeoTiffSource
from zebra_gis.imagery.mosaic import open_mosaic

ORTHO = Path(__file__).resolve().parents[1] / "sample_data" / "paris_sample_ortho.tif"


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--tile", type=int, default=256)
    ap.add_argument("--extent", type=int, default=5120)
    ap.add_argument("--chips", type=int, default=30)
    ap.add_argument("--size-m", type=float, default=64.0)
    a = ap.parse_args()
    d = Path(tempfile.mkdtemp(prefix="mosaic_bench_"))
    t0 = time.perf_counter()
    with rasterio.open(ORTHO) as src:
        n = 0
        for r in range(0, a.extent, a.tile):
            for c in range(0, a.extent, a.tile):
                w = Window(c, r, a.tile, a.tile)
                with rasterio.open(d / f"t_{r:05d}_{c:05d}.tif", "w", driver="GTiff", width=a.tile, height=a.tile,
                                   count=3, dtype="uint8", crs=src.crs, transform=src.window_transform(w),
                                   compress="deflate") as dst:
                    dst.write(src.read(window=w))
                n += 1
        transform = src.transform
    print(f"{n} tiles of {a.tile} px written in {time.perf_counter() - t0:.1f} s ({d})")
    t0 = time.perf_counter()
    mosaic = open_mosaic(d)
    print(f"open_mosaic: {time.perf_counter() - t0:.2f} s for {n} tiles")
    whole = GeoTiffSource(ORTHO)
    rng = np.random.default_rng(0)
    margin = a.size_m / 0.1 / 2 + 10
    t_single = t_mosaic = 0.0
    max_diff = 0
    for _ in range(a.chips):
        center = transform * tuple(rng.uniform(margin, a.extent - margin, 2))
        t0 = time.perf_counter()
        x = whole.read_chip(center, size_m=a.size_m, gsd=0.1, crs=whole.crs)
        t1 = time.perf_counter()
        y = mosaic.read_chip(center, size_m=a.size_m, gsd=0.1, crs=whole.crs)
        t2 = time.perf_counter()
        t_single += t1 - t0
        t_mosaic += t2 - t1
        max_diff = max(max_diff, int(np.abs(x.image.astype(int) - y.image.astype(int)).max()))
    print(f"chip {a.size_m:g} m at 0.1 m: single raster {1000 * t_single / a.chips:.1f} ms, "
          f"mosaic {1000 * t_mosaic / a.chips:.1f} ms; largest pixel difference {max_diff}")
    mosaic.close()
    whole.close()
    shutil.rmtree(d, ignore_errors=True)


if __name__ == "__main__":
    main()
