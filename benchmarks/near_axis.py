"""Near-axis benchmark of the default estimator: stripe-angle error per angle bucket.

``nice python benchmarks/near_axis.py --renderer exact`` (or ``bench``), run from the repository
root. Angles 0-3°, 43.5-46.5° and 87-90° in 0.25° steps, three sub-pixel offsets, two seeds.

bench : benchmarks/_crossing_patterns.render_crossing (clean; 2x supersampled at < 0.15 m/px)
exact : clean stripes whose pixel coverage is computed on a 16x16 sub-grid (near-analytic
        area coverage), asphalt grey 90 + sensor noise sigma 3, no JPEG.
"""
from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from benchmarks._crossing_patterns import (  # noqa: E402
    CrossingSpec,
    angle_error,
    render_area_integrated,
    render_crossing,
)
from zebra_gis.orientation import estimate_orientation  # noqa: E402


def angles_list():
    near0 = [i * 0.25 for i in range(13)]
    near90 = [87 + i * 0.25 for i in range(13)]
    near45 = [43.5 + i * 0.25 for i in range(13)]
    near180 = [177 + i * 0.25 for i in range(12)]
    return {"0-3": near0, "177-180": near180, "87-90": near90, "43.5-46.5": near45}


def bucket(a):
    d = min(a % 90, 90 - a % 90)
    return "0-0.75" if d <= 0.75 else "1-1.75" if d <= 1.75 else "2-3" if d <= 3.01 else "45±1.5"


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--renderer", default="bench")
    ap.add_argument("--gsd", type=float, default=0.10)
    ap.add_argument("--seeds", default="1,2")
    ap.add_argument("--offsets", default="0,0.3,0.55")  # sub-pixel centre shifts, px (both axes)
    ap.add_argument("--groups", default="0-3,87-90,43.5-46.5")
    ap.add_argument("--ss", type=int, default=16, help="sub-grid of the exact renderer")
    ap.add_argument("--fixed", action="store_true",
                    help="7 stripes 0.5/0.5 m x 4 m (every edge at one sub-pixel phase at 0.1 m/px)")
    a = ap.parse_args()
    seeds = [int(s) for s in a.seeds.split(",")]
    offs = [float(o) for o in a.offsets.split(",")]
    groups = angles_list()
    rows = []
    ts = []
    for gname in a.groups.split(","):
        for ang in groups[gname]:
            for s in seeds:
                for o in offs:
                    off = (o * a.gsd + 0.013 * s, o * a.gsd * 0.7 - 0.021 * s)
                    rng = np.random.default_rng(s)  # one stripe geometry per seed, either renderer
                    w, g = float(rng.uniform(0.4, 0.6)), float(rng.uniform(0.4, 0.8))
                    L, n = float(rng.uniform(2.5, 6.0)), int(rng.integers(5, 13))
                    if a.renderer == "bench":
                        cl = n * w + (n - 1) * g
                        spec = CrossingSpec(ang, a.gsd, n, w, g, L, max(cl, L) + 5.0)
                        img, info = render_crossing(spec, "clean", seed=s, center_offset_m=off)
                        fp = info["bbox_px"]
                    else:
                        if a.fixed:
                            w, g, L, n = 0.5, 0.5, 4.0, 7
                        img, fp = render_area_integrated(ang, a.gsd, n=n, w=w, g=g, length=L, off=off, seed=s, ss=a.ss)
                    t1 = time.perf_counter()
                    res = estimate_orientation(img, gsd=a.gsd, footprint=fp)
                    ts.append(time.perf_counter() - t1)
                    e = angle_error(res.stripe_angle_deg, ang)
                    sd = ((res.stripe_angle_deg - ang + 90) % 180) - 90
                    rows.append((ang, s, o, e, sd))
    rows = np.array(rows)
    print(f"renderer={a.renderer} gsd={a.gsd} n={len(rows)} median time {np.median(ts)*1e3:.1f} ms")
    bk = {}
    for r in rows:
        bk.setdefault(bucket(r[0]), []).append(r[3])
    for k in ("0-0.75", "1-1.75", "2-3", "45±1.5"):
        if k in bk:
            v = np.array(bk[k])
            print(f"  |d axis| {k:8s} n={len(v):3d} median {np.median(v):.3f}  p90 {np.quantile(v,.9):.3f}  max {v.max():.3f}  >0.3: {(v>0.3).sum()}")
    print("  per angle (max abs, mean signed):")
    for ang in sorted(set(rows[:, 0])):
        m = rows[rows[:, 0] == ang]
        print(f"    {ang:6.2f}: max {m[:,3].max():.3f} mean signed {m[:,4].mean():+.3f}")
    v = rows[:, 3]
    print(f"  ALL median {np.median(v):.3f} max {v.max():.3f}")


if __name__ == "__main__":
    main()
