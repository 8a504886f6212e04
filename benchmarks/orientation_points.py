"""Orientation of crossings given as points against the same crossings given as footprints.

The labelled crossings of a scene (``sample_data/paris_sample_labels.gpkg`` by default, or a
``zebra-gis synth --labels`` GeoPackage with its ortho) are oriented by
:func:`zebra_gis.orientation.orient_crossings` four ways: as their label polygon, as their
centroid, and as the centroid moved 1–3 m (uniform, random sign, seeded) along the walking
direction ("across" the road) or along the road ("along"), as hand-mapped OSM nodes are. Prints,
per input, the walking-bearing error (median / p95 / max, degrees), the share of ``stripe_count``
exact and within one of the label's, failures (NaN) and the time per crossing.

Usage::

    nice python benchmarks/orientation_points.py
    nice python benchmarks/orientation_points.py --labels helsinki_labels.gpkg --image helsinki.tif

The figures of ``docs/orientation.md`` ("Crossings given as points") came from this protocol.
"""

from __future__ import annotations

import os

for _v in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_v, "1")

import argparse  # noqa: E402
import math  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

import geopandas as gpd  # noqa: E402
import numpy as np  # noqa: E402
from shapely.geometry import Point  # noqa: E402

from zebra_gis.orientation import orient_crossings  # noqa: E402

SAMPLE = Path(__file__).resolve().parent.parent / "sample_data"
VARIANTS = ("footprint", "centroid", "across", "along")


def inputs(labels: gpd.GeoDataFrame, variant: str, *, seed: int = 0) -> gpd.GeoDataFrame:
    """The labelled crossings as ``variant`` (see the module docstring)."""
    if variant == "footprint":
        return labels[["geometry"]].copy()
    rng = np.random.default_rng(seed)
    pts = []
    for p, bearing in zip(labels.geometry.centroid, labels["crossing_bearing_deg"], strict=True):
        walk = math.radians(float(bearing))
        d = rng.uniform(1.0, 3.0) * rng.choice([-1, 1])
        dx, dy = {"centroid": (0.0, 0.0), "across": (d * math.sin(walk), d * math.cos(walk)),
                  "along": (d * math.cos(walk), -d * math.sin(walk))}[variant]
        pts.append(Point(p.x + dx, p.y + dy))
    return gpd.GeoDataFrame(geometry=pts, crs=labels.crs)


def score(labels: gpd.GeoDataFrame, out: gpd.GeoDataFrame) -> dict[str, float]:
    """Bearing errors and stripe-count agreement of ``out`` against ``labels``."""
    e = np.abs((out["crossing_bearing_deg"].to_numpy(float) - labels["crossing_bearing_deg"].to_numpy(float)
                + 90.0) % 180.0 - 90.0)
    ok = np.isfinite(e)
    cnt, ref = out["stripe_count"].to_numpy(), labels["stripe_count"].to_numpy()
    q = (lambda f: float(f(e[ok]))) if ok.any() else (lambda f: float("nan"))
    return {"n": len(labels), "failed": int((~ok).sum()), "median": q(np.median),
            "p95": q(lambda a: np.percentile(a, 95)), "max": q(np.max),
            "exact": float(np.mean(cnt == ref)), "within1": float(np.mean(np.abs(cnt - ref) <= 1))}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--labels", default=str(SAMPLE / "paris_sample_labels.gpkg"))
    ap.add_argument("--image", default=str(SAMPLE / "paris_sample_ortho.tif"))
    ap.add_argument("--variants", default=",".join(VARIANTS))
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--limit", type=int, default=0, help="only the first N labels (0: all)")
    args = ap.parse_args()
    labels = gpd.read_file(args.labels, layer="crossings")
    if args.limit:
        labels = labels.iloc[: args.limit]
    print(f"{Path(args.labels).name}: {len(labels)} crossings")
    print("| input | n | failed | bearing error median / p95 / max (deg) | count exact / within 1 | s per crossing |")
    print("|---|---|---|---|---|---|")
    for v in args.variants.split(","):
        t = time.perf_counter()
        out = orient_crossings(inputs(labels, v, seed=args.seed), args.image)
        dt = (time.perf_counter() - t) / max(len(labels), 1)
        r = score(labels, out)
        print(f"| {v} | {r['n']} | {r['failed']} | {r['median']:.2f} / {r['p95']:.1f} / {r['max']:.1f} | "
              f"{r['exact']:.0%} / {r['within1']:.0%} | {dt:.2f} |", flush=True)


if __name__ == "__main__":
    main()
