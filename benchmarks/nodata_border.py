"""Benchmark: a reprojected raster's nodata border (chips with no valid pixel skip the read).

Usage: python benchmarks/nodata_border.py [--epsg 2180] [--size-m 450] [--runs 3]

Crops ``size-m`` × ``size-m`` metres at the centre-west of the sample orthophoto, warps it
(bilinear, nodata 0, tiled deflate) to ``epsg`` in a temporary folder and runs
``python -m zebra_gis detect`` on it with the sample OSM ``runs`` times; prints the median wall
time and the chip summary line. Chips are cut from the raster's bounding box, so the warped
raster's nodata collar gets chips without a valid pixel (``no_imagery``); ``read_chip`` reads
their window's mask first and returns at once, without the bands' read and the two warps.

Measured (2-core shared machine, GDAL 3.6, a gdalwarp of the same crop: 64 chips, 30 without
imagery, 29 crossings; before / after, 3 runs each, alternated): CLI wall time median 24.5 /
22.5 s (noisy: 23.6–26.8 / 22.3–27.5), the read stage (``stat_time_read_s``) 9.0 / 7.9 s;
``read_chip`` alone on the 30 chips without imagery 72 / 41 ms a chip (nodata 0), 82 / 52 ms
(``gdalwarp -dstalpha``), the 34 others unchanged (160–207 ms). What stays is the mask read of
the window. The outputs are identical, every layer attribute by attribute, apart from the timings.
"""

from __future__ import annotations

import argparse
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import rasterio
import rasterio.warp
from rasterio.windows import from_bounds

ROOT = Path(__file__).resolve().parents[1]
ORTHO = ROOT / "sample_data" / "paris_sample_ortho.tif"
OSM = ROOT / "sample_data" / "paris_sample.osm.bz2"


def warped_crop(out: Path, *, epsg: int, size_m: float) -> Path:
    """Write the sample's ``size_m`` crop at (452909, 5412648) (its top-left, UTM 31N) warped to ``epsg``.

    Parameters
    ----------
    out : Path
        Output GeoTIFF.
    epsg : int
        Target CRS.
    size_m : float
        Side of the crop in metres.

    Returns
    -------
    Path
        ``out``.
    """
    left, top = 452909.0, 5412648.0
    with rasterio.open(ORTHO) as src:
        win = from_bounds(left, top - size_m, left + size_m, top, src.transform).round_offsets().round_lengths()
        data = src.read(window=win)
        t = src.window_transform(win)
        dst_crs = f"EPSG:{epsg}"
        dt, w, h = rasterio.warp.calculate_default_transform(
            src.crs, dst_crs, data.shape[2], data.shape[1], *rasterio.windows.bounds(win, src.transform))
        dst = np.zeros((3, h, w), np.uint8)
        rasterio.warp.reproject(data, dst, src_transform=t, src_crs=src.crs, dst_transform=dt, dst_crs=dst_crs,
                                resampling=rasterio.warp.Resampling.bilinear, src_nodata=None, dst_nodata=0)
    with rasterio.open(out, "w", driver="GTiff", width=w, height=h, count=3, dtype="uint8", crs=dst_crs,
                       transform=dt, nodata=0, tiled=True, compress="deflate") as f:
        f.write(dst)
    return out


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--epsg", type=int, default=2180)
    ap.add_argument("--size-m", type=float, default=450.0)
    ap.add_argument("--runs", type=int, default=3)
    a = ap.parse_args()
    d = Path(tempfile.mkdtemp(prefix="nodata_border_"))
    tif = warped_crop(d / "crop.tif", epsg=a.epsg, size_m=a.size_m)
    times, line = [], ""
    for i in range(a.runs):
        t0 = time.perf_counter()
        r = subprocess.run([sys.executable, "-m", "zebra_gis", "detect", "--osm", str(OSM), "--imagery", str(tif),
                            "--out", str(d / f"out{i}.gpkg")], capture_output=True, text=True, check=True, cwd=ROOT)
        times.append(time.perf_counter() - t0)
        line = (r.stdout.strip().splitlines() or [""])[-1]
    print(f"EPSG:{a.epsg}, {a.size_m:g} m: median {statistics.median(times):.1f} s of {a.runs} "
          f"({', '.join(f'{t:.1f}' for t in times)}); {line}")
    shutil.rmtree(d, ignore_errors=True)


if __name__ == "__main__":
    main()
