"""End-to-end pipeline benchmark: wall time per stage, Mpx/s, peak memory, overhead vs onnxruntime.

Usage::

    python benchmarks/pipeline.py                       # the sample scene, both modes
    python benchmarks/pipeline.py --large               # also render a larger Paris scene first
    python benchmarks/pipeline.py --osm city.osm.bz2 --ortho ortho.tif

Each measured run happens in its own subprocess so its peak RSS is its own. ``cpu s`` is the run's
process CPU time (all its threads): on a shared machine it moves less with the load than wall time
does; compare it, and the per-stage wall times, between runs made in the same minutes. Memory must
not grow with the area: the pipeline streams chips (one chip in memory at a time) and keeps only the
detections, so peak RSS of a 4x larger area should be about the same.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
SAMPLE_OSM = ROOT / "sample_data" / "paris_sample.osm.bz2"
SAMPLE_ORTHO = ROOT / "sample_data" / "paris_sample_ortho.tif"


def _child(args: argparse.Namespace) -> None:
    """Run once and print a JSON line of figures (called in a subprocess)."""
    import resource

    import numpy as np

    from zebra_gis.detect import Detector
    from zebra_gis.imagery.geotiff import open_imagery
    from zebra_gis.pipeline import detect_crossings

    bbox = tuple(float(v) for v in args.bbox.split(",")) if args.bbox else None
    t0 = time.perf_counter()
    c0 = time.process_time()
    res = detect_crossings(osm=args.osm, imagery=args.ortho, mode=args.mode, bbox=bbox, crs=None, threads=args.threads)
    cpu = time.process_time() - c0
    wall = time.perf_counter() - t0
    peak_mb = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    # raw onnxruntime time on the same chips (detector forward passes only)
    import rasterio

    det = Detector.from_package(threads=args.threads)
    stack = rasterio.Env(GDAL_CACHEMAX=64 * 1024 * 1024)  # bytes (rasterio: GDALSetCacheMax64), as the pipeline's
    stack.__enter__()
    src = open_imagery(args.ortho)
    chips = res.layers["chips"]
    gsd = res.run_info["gsd_m"]
    t_raw = 0.0
    n = 0
    from zebra_gis.detect import to_model_resolution

    for ch in chips[chips.status != "no_imagery"].itertuples():
        chip = src.read_chip((ch.cx, ch.cy), size_m=ch.size_m, gsd=gsd, crs=res.crs)
        small, _, _ = to_model_resolution(np.asarray(chip.image), chip.gsd, det.gsd)
        ta = time.perf_counter()
        det.probability(small)
        t_raw += time.perf_counter() - ta
        n += 1
    s = res.stats
    print(json.dumps({
        "mode": args.mode,
        "bbox": args.bbox,
        "chips": s["chips"],
        "megapixels": round(s["megapixels"], 2),
        "detections": s["detections"],
        "verified": s["verified"],
        "wall_s": round(wall, 2),
        "cpu_s": round(cpu, 2),
        "mpx_per_s": round(s["megapixels"] / wall, 2),
        "stage_s": {k[5:]: v for k, v in s.items() if k.startswith("time_")},
        "onnx_raw_s": round(t_raw, 2),
        "pipeline_over_onnx": round(wall / t_raw, 2) if t_raw else None,
        "peak_rss_mb": round(peak_mb, 1),
    }))


def _run(osm, ortho, mode, bbox=None, threads=2) -> dict:
    cmd = [sys.executable, __file__, "--child", "--osm", str(osm), "--ortho", str(ortho), "--mode", mode,
           "--threads", str(threads)]
    if bbox:
        cmd += ["--bbox", bbox]
    out = subprocess.run(cmd, capture_output=True, text=True, check=True, env=os.environ | {"OPENBLAS_NUM_THREADS": "1"})
    return json.loads(out.stdout.strip().splitlines()[-1])


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--child", action="store_true", help=argparse.SUPPRESS)
    ap.add_argument("--osm", default=str(SAMPLE_OSM))
    ap.add_argument("--ortho", default=str(SAMPLE_ORTHO))
    ap.add_argument("--mode", default=None, choices=["intersections", "corridors"])
    ap.add_argument("--bbox", default=None)
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--large", action="store_true", help="also render and run a larger Paris scene")
    ap.add_argument("--paris", default=str(ROOT.parent / "shared" / "data" / "osm" / "paris_bss_valhalla.osm.bz2"))
    args = ap.parse_args()
    if args.child:
        _child(args)
        return
    rows = []
    # the same scene at two sizes: a quarter of the sample, then all of it
    quarter = "2.3585,48.8610,2.3635,48.8635"
    for mode in ([args.mode] if args.mode else ["intersections", "corridors"]):
        if args.osm == str(SAMPLE_OSM):
            rows.append(_run(args.osm, args.ortho, mode, bbox=quarter, threads=args.threads))
        rows.append(_run(args.osm, args.ortho, mode, bbox=args.bbox, threads=args.threads))
    if args.large:
        import tempfile

        from zebra_gis.synth import render_scene, write_scene

        d = Path(tempfile.mkdtemp(prefix="zebra_bench_"))
        bbox = (2.3520, 48.8580, 2.3700, 48.8690)
        t0 = time.perf_counter()
        scene = render_scene(args.paris, bbox=bbox, gsd=0.1, seed=3)
        write_scene(scene, d / "large.tif", d / "large_labels.gpkg")
        print(f"rendered the large scene ({scene.image.shape[1]}x{scene.image.shape[0]} px) in "
              f"{time.perf_counter() - t0:.0f} s", flush=True)
        del scene
        rows.append(_run(args.paris, d / "large.tif", "corridors", bbox=",".join(map(str, bbox)), threads=args.threads))
    hdr = (f"{'mode':13s} {'area':10s} {'chips':>5s} {'Mpx':>7s} {'dets':>5s} {'wall s':>7s} {'cpu s':>7s} {'Mpx/s':>6s} "
           f"{'onnx s':>7s} {'x onnx':>6s} {'peak MB':>8s}")
    print(hdr)
    for r in rows:
        print(f"{r['mode']:13s} {(r['bbox'] or 'all')[:10]:10s} {r['chips']:5d} {r['megapixels']:7.1f} {r['detections']:5d} "
              f"{r['wall_s']:7.1f} {r['cpu_s']:7.1f} {r['mpx_per_s']:6.2f} {r['onnx_raw_s']:7.1f} {r['pipeline_over_onnx'] or 0:6.2f} {r['peak_rss_mb']:8.0f}")
    print("\nper-stage wall time (s):")
    for r in rows:
        print(f"  {r['mode']:13s} {(r['bbox'] or 'all')[:10]:10s} " + ", ".join(f"{k} {v:.2f}" for k, v in r["stage_s"].items()))


if __name__ == "__main__":
    main()
