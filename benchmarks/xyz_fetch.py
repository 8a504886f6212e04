"""Benchmark: XYZ chip reads from a loopback tile server (cold network+cache, warm disk cache, memory).

Usage: python benchmarks/xyz_fetch.py [--chips 20] [--size-m 72] [--delay-ms 20]

Tiles are cut from a synthetic 0.1 m/px GeoTIFF (as in tests/test_xyz.py); ``--delay-ms`` adds
server latency per tile to show the effect of ``max_concurrency``. Prints seconds per chip.
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path

import mercantile
from affine import Affine

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))

import test_xyz as T  # noqa: E402
from tileserver import TileServer  # noqa: E402

from zebra_gis.imagery.geotiff import GeoTiffSource, write_geotiff  # noqa: E402
from zebra_gis.imagery.xyz import XYZSource  # noqa: E402


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--chips", type=int, default=20)
    ap.add_argument("--size-m", type=float, default=40.0)
    ap.add_argument("--delay-ms", type=float, default=20.0)
    a = ap.parse_args()
    d = Path(tempfile.mkdtemp(prefix="xyz_bench_"))
    write_geotiff(d / "o.tif", T._paint(), Affine(T.GSD, 0, T.X0, 0, -T.GSD, T.Y0), T.UTM, cog=False, overviews=False)
    n = T._cut_tiles(d / "o.tif", d / "tiles", T.ZOOM)
    rng = __import__("numpy").random.default_rng(0)
    centers = [(T.CX + dx, T.CY + dy) for dx, dy in rng.uniform(-25, 25, (a.chips, 2))]
    print(f"{n} tiles at zoom {T.ZOOM}; {a.chips} chips of {a.size_m:g} m at {T.GSD} m/px; server delay {a.delay_ms} ms")
    with TileServer(d / "tiles") as srv:
        w, s, e, nn = T._lonlat_box(200.0)
        for t in mercantile.tiles(w, s, e, nn, [T.ZOOM]):
            srv.always(T._tile_path(t), ("slow", a.delay_ms / 1000))
        with GeoTiffSource(d / "o.tif") as tif:
            t0 = time.perf_counter()
            for c in centers:
                tif.read_chip(c, size_m=a.size_m, gsd=T.GSD, crs=T.UTM)
            print(f"GeoTIFF                       {1000 * (time.perf_counter() - t0) / a.chips:7.1f} ms/chip")
        for conc in (1, 4):
            cache = d / f"cache{conc}"
            with XYZSource(srv.template, cache_dir=cache, max_zoom=T.ZOOM, max_concurrency=conc) as src:
                t0 = time.perf_counter()
                src.read_chip(centers[0], size_m=a.size_m, gsd=T.GSD, crs=T.UTM)
                print(f"XYZ first chip, cold, conc={conc}  {1000 * (time.perf_counter() - t0):7.1f} ms "
                      f"({src.stats['requests']} requests)")
                t0 = time.perf_counter()
                for c in centers:
                    src.read_chip(c, size_m=a.size_m, gsd=T.GSD, crs=T.UTM)
                print(f"XYZ all chips, memory+net      {1000 * (time.perf_counter() - t0) / a.chips:7.1f} ms/chip {src.stats}")
            with XYZSource(srv.template, cache_dir=cache, max_zoom=T.ZOOM) as src:
                t0 = time.perf_counter()
                for c in centers:
                    src.read_chip(c, size_m=a.size_m, gsd=T.GSD, crs=T.UTM)
                print(f"XYZ warm disk cache            {1000 * (time.perf_counter() - t0) / a.chips:7.1f} ms/chip "
                      f"(requests {src.stats['requests']})")


if __name__ == "__main__":
    main()
