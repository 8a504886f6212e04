"""Benchmark: CPU per XYZ chip read (mosaic + warps) with and without the mask warp's shortcut.

Usage: python benchmarks/xyz_chip.py [--chips 40] [--size-m 72] [--gsd 0.1] [--rounds 3]

Tiles (zoom 20, RGBA PNG) are cut from a 200 m x 200 m part of the sample orthophoto into a temporary
folder and read from there (no server: the figure is the chip's decoding-free CPU, as the tiles
stay in the source's memory after the first round). Chips lie inside the data, so the shortcut
applies to those whose footprint lies inside the mosaic with a kernel's margin to spare. The
general path is the same read with the margin made infinite. Rounds are interleaved
(shortcut, general, shortcut, ...) and the median of the rounds is printed, in ms of process
CPU per chip; the chips of both paths are checked to be identical.
"""

from __future__ import annotations

import argparse
import statistics
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import rasterio
import rasterio.warp

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tests"))

import test_xyz as T  # noqa: E402

import zebra_gis.imagery.xyz as xyz  # noqa: E402

ORTHO = ROOT / "sample_data" / "paris_sample_ortho.tif"


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--chips", type=int, default=40)
    ap.add_argument("--size-m", type=float, default=72.0)
    ap.add_argument("--gsd", type=float, default=0.1)
    ap.add_argument("--rounds", type=int, default=3)
    a = ap.parse_args()
    d = Path(tempfile.mkdtemp(prefix="xyz_chip_bench_"))
    with rasterio.open(ORTHO) as src:
        cx, cy = (src.bounds.left + src.bounds.right) / 2, (src.bounds.bottom + src.bounds.top) / 2
        win = rasterio.windows.from_bounds(cx - 100, cy - 100, cx + 100, cy + 100, transform=src.transform)
        data = src.read(window=win)
        prof = src.profile | {"driver": "GTiff", "width": data.shape[2], "height": data.shape[1],
                              "transform": src.window_transform(win)}
        crs = src.crs
    with rasterio.open(d / "part.tif", "w", **prof) as dst:
        dst.write(data)
    n = T._cut_tiles(d / "part.tif", d / "tiles", 20)
    rng = np.random.default_rng(0)
    centers = [(cx + dx, cy + dy) for dx, dy in rng.uniform(-50, 50, (a.chips, 2))]
    print(f"{n} tiles at zoom 20; {a.chips} chips of {a.size_m:g} m at {a.gsd:g} m/px")
    times: dict[str, list[float]] = {"shortcut": [], "general": []}
    chips: dict[str, list] = {}
    with xyz.XYZSource(d / "tiles", max_zoom=20) as src:
        for c in centers:  # tiles decoded into the source's memory
            src.read_chip(c, size_m=a.size_m, gsd=a.gsd, crs=crs)
        for _ in range(a.rounds):
            for name, margin in (("shortcut", 4.0), ("general", float("inf"))):
                xyz._KERNEL_MARGIN_PX = margin
                c0 = time.process_time()
                chips[name] = [src.read_chip(c, size_m=a.size_m, gsd=a.gsd, crs=crs) for c in centers]
                times[name].append(1000 * (time.process_time() - c0) / a.chips)
    xyz._KERNEL_MARGIN_PX = 4.0
    same = all(np.array_equal(p.image, q.image) and np.array_equal(p.valid, q.valid)
               for p, q in zip(chips["shortcut"], chips["general"], strict=True))
    for name, v in times.items():
        print(f"{name:9s} {statistics.median(v):6.1f} ms/chip CPU (rounds: {', '.join(f'{x:.1f}' for x in v)})")
    print("chips identical:", same)


if __name__ == "__main__":
    main()
