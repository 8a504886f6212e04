"""Benchmark of the crossing-orientation estimators (the paper's line scan vs the default).

Synthetic crossings with exact angles spanning [0, 180), GSD 0.05–0.30 m, under the paper's five
conditions (faded, completely shaded, partly shaded, artificial shading patterns A and B) plus
vehicle occlusion and noise/blur/JPEG; optionally real crossings from the Poznań 2023 tiles with a
reference angle fitted to the painted stripes inside each label polygon.

Usage::

    nice python benchmarks/orientation.py --quick
    nice python benchmarks/orientation.py --n 60 --poznan /work/shared/data/poznan2023 \\
        --write-docs

Prints a table; with ``--write-docs`` writes ``docs/orientation.md`` and
``docs/orientation_errors.png``.
"""

from __future__ import annotations

import os

# "one core": keep BLAS from spreading the small matrix products over threads (slower here)
for _v in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_v, "1")

import argparse  # noqa: E402
import csv  # noqa: E402
import math  # noqa: E402
import sys  # noqa: E402
import tempfile  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

import cv2  # noqa: E402
import numpy as np  # noqa: E402
from shapely.geometry import Polygon  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from benchmarks._crossing_patterns import (  # noqa: E402
    BENCH_CONDITIONS,
    angle_error,
    random_skew,
    random_spec,
    render_crossing,
    with_skew,
)
from zebra_gis.orientation import estimate_orientation  # noqa: E402

METHODS = ("default", "linescan")
LABELS = {
    "faded": "(1) partly faded",
    "shaded": "(2) completely shaded",
    "partly_shaded": "(3) partly shaded",
    "pattern_a": "(4) artificial shading A (gradient + band)",
    "pattern_b": "(5) artificial shading B (checker + blotches)",
    "occluded": "(6) vehicle occlusion",
    "noisy": "(7) noise + blur + JPEG",
    "diagonal": "(8) diagonal (skew ±10–35°)",
}


def synthetic(n: int, seed: int, methods: tuple[str, ...] = METHODS) -> dict[str, dict[str, list[float]]]:
    """Stripe-angle errors per condition and method (``errs[method]``) and walking-direction
    errors (``errs[method + "_walk"]``)."""
    out: dict[str, dict[str, list[float]]] = {}
    times = {m: 0.0 for m in methods}
    calls = 0
    for ci, cond in enumerate(BENCH_CONDITIONS):
        rng = np.random.default_rng(seed + 1000 * ci)
        errs = {k: [] for m in methods for k in (m, m + "_walk")}
        errs["gsd"] = []
        for i in range(n):
            angle = (i + rng.uniform()) * 180.0 / n  # stratified over [0, 180)
            spec = random_spec(rng, angle=angle)
            if cond == "diagonal":
                spec = with_skew(spec, random_skew(rng))
            img, info = render_crossing(spec, cond, seed=seed + 7919 * ci + i)
            for m in methods:
                t0 = time.perf_counter()
                r = estimate_orientation(img, gsd=spec.gsd, footprint=info["bbox_px"], method=m)
                times[m] += time.perf_counter() - t0
                e = angle_error(r.stripe_angle_deg, spec.stripe_angle_deg)
                errs[m].append(e if np.isfinite(e) else 90.0)
                e = angle_error(r.crossing_angle_deg, spec.crossing_angle_deg)
                errs[m + "_walk"].append(e if np.isfinite(e) else 90.0)
            errs["gsd"].append(spec.gsd)
            calls += 1
        out[cond] = errs
    out["_time"] = {m: [times[m] / max(calls, 1)] for m in methods}
    return out


def timing(n: int = 20, seed: int = 11) -> dict[str, dict[str, float]]:
    """Median time per call (ms) on 24 m chips at 0.1 m/px: with a detector-like polygon (the
    crossing's rectangle grown by 0.5 m, as the pipeline passes it) and without a footprint
    (a point crossing, the whole chip analysed)."""
    rng = np.random.default_rng(seed)
    out = {m: {"polygon": [], "point": []} for m in METHODS}
    for i in range(n):
        spec = random_spec(rng, gsd=0.1)
        spec = type(spec)(spec.stripe_angle_deg, 0.1, spec.n_stripes, spec.stripe_width_m,
                          spec.gap_m, spec.stripe_length_m, 24.0)
        img, info = render_crossing(spec, "clean", seed=seed + i)
        poly = info["footprint_px"].buffer(0.5 / spec.gsd, join_style=2)
        for m in METHODS:
            for kind, fp in (("polygon", poly), ("point", None)):
                estimate_orientation(img, gsd=0.1, footprint=fp, method=m)  # warm caches
                t0 = time.perf_counter()
                estimate_orientation(img, gsd=0.1, footprint=fp, method=m)
                out[m][kind].append((time.perf_counter() - t0) * 1000.0)
    return {m: {k: float(np.median(v)) for k, v in d.items()} for m, d in out.items()}


# ---------------------------------------------------------------------------------------------
# real crossings: reference angle from the stripes inside the label polygon


def _pca_axis(xs: np.ndarray, ys: np.ndarray) -> tuple[float, float, float]:
    """(axis angle in the image frame, length, width) of a pixel set from its second moments."""
    C = np.cov(np.vstack([xs, ys]))
    w, v = np.linalg.eigh(C)
    d = v[:, 1]
    ang = math.degrees(math.atan2(d[0], -d[1])) % 180.0
    return ang, math.sqrt(12 * max(w[1], 0)), math.sqrt(12 * max(w[0], 0))


def reference_angle(img: np.ndarray, poly: Polygon, gsd: float = 0.1, up: int = 4):
    """Stripe-axis reference for one labelled crossing, or None when it is not reliable.

    1. the label polygon's minimum-area rectangle gives the two candidate axes;
    2. the tile is cropped around the polygon (+1.5 m), up-sampled ×4 (bicubic) and binarised
       with Otsu's threshold computed inside the polygon dilated by 0.5 m;
    3. every paint component in that region that does not touch its border and looks like a
       stripe (0.25–0.9 m wide, ≥ 1.2 m long, elongation ≥ 2.5) gives its long-axis direction from
       its second moments;
    4. the reference is the length-weighted median of those directions; it is kept when ≥ 3
       stripes agree (robust spread ≤ 2°) and lie within 12° of a rectangle axis. Its standard
       error is 1.25 × spread / √n.
    """
    rect = cv2.minAreaRect(np.asarray(poly.exterior.coords, np.float32))
    box_pts = cv2.boxPoints(rect)
    e1 = box_pts[1] - box_pts[0]
    ax1 = math.degrees(math.atan2(e1[0], -e1[1])) % 180.0
    axes = (ax1, (ax1 + 90.0) % 180.0)
    m = int(round(1.5 / gsd))
    x0, y0, x1, y1 = poly.bounds
    H, W = img.shape[:2]
    c0, r0 = max(0, int(x0) - m), max(0, int(y0) - m)
    c1, r1 = min(W, int(math.ceil(x1)) + m), min(H, int(math.ceil(y1)) + m)
    crop = cv2.cvtColor(np.ascontiguousarray(img[r0:r1, c0:c1]), cv2.COLOR_RGB2GRAY)
    big = cv2.resize(crop, None, fx=up, fy=up, interpolation=cv2.INTER_CUBIC)
    pts = ((np.asarray(poly.exterior.coords) - [c0, r0]) * up).astype(np.float64)
    reg = np.zeros(big.shape, np.uint8)
    cv2.fillPoly(reg, [np.round(pts - 0.5 * up + 0.5).astype(np.int32)], 1)
    r = int(round(0.5 / gsd * up))
    reg = cv2.dilate(reg, cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * r + 1, 2 * r + 1)))
    vals = big[reg > 0]
    if vals.size < 100:
        return None
    thr, _ = cv2.threshold(vals.reshape(-1, 1), 0, 255, cv2.THRESH_BINARY + cv2.THRESH_OTSU)
    paint = ((big > thr) & (reg > 0)).astype(np.uint8)
    border = (reg > 0) & ~(cv2.erode(reg, np.ones((3, 3), np.uint8)) > 0)
    n, lab = cv2.connectedComponents(paint, connectivity=8)
    g = gsd / up
    angs, lens = [], []
    for k in range(1, n):
        ys, xs = np.nonzero(lab == k)
        if xs.size < 50 or border[ys, xs].any():
            continue
        ang, length, width = _pca_axis(xs + 0.5, ys + 0.5)
        length_m, width_m = length * g, width * g
        if 0.25 <= width_m <= 0.9 and length_m >= 1.2 and length_m / max(width_m, 1e-9) >= 2.5:
            angs.append(ang)
            lens.append(length_m)
    if len(angs) < 3:
        return None
    angs = np.asarray(angs)
    lens = np.asarray(lens)
    # deviations from the nearest rectangle axis, in (-90, 90]
    base = min(axes, key=lambda a: np.median([angle_error(x, a) for x in angs]))
    dev = (angs - base + 90.0) % 180.0 - 90.0
    order = np.argsort(dev)
    cw = np.cumsum(lens[order])
    med = float(dev[order][np.searchsorted(cw, cw[-1] / 2)])
    spread = 1.4826 * float(np.median(np.abs(dev - med)))
    keep = np.abs(dev - med) <= max(3 * spread, 1.0)
    if keep.sum() < 3 or spread > 2.0 or abs(med) > 12.0:
        return None
    dev, lens = dev[keep], lens[keep]
    order = np.argsort(dev)
    cw = np.cumsum(lens[order])
    med = float(dev[order][np.searchsorted(cw, cw[-1] / 2)])
    se = 1.2533 * max(spread, 0.05) / math.sqrt(keep.sum())
    return {"angle": (base + med) % 180.0, "se": se, "n": int(keep.sum()),
            "rect_dev": abs(med), "spread": spread}


def poznan(root: Path, limit: int | None):
    """Errors of both methods on real labelled crossings (class 2)."""
    verdict = {}
    with open(root / "alignment_check.csv") as f:
        for row in csv.DictReader(f):
            verdict[(row["split"], row["image"])] = row["verdict"]
    res = {m: [] for m in METHODS}
    ses, rect_devs, skipped, total = [], [], 0, 0
    for split in ("train", "val", "test"):
        for lab in sorted((root / "labels" / split).glob("*.txt")):
            if verdict.get((split, lab.stem)) not in ("ok", "probably_ok"):
                continue
            img_path = root / "images" / split / f"{lab.stem}.jpg"
            img = None
            for line in lab.read_text().splitlines():
                p = line.split()
                if not p or p[0] != "2" or len(p) < 8:
                    continue
                if img is None:
                    bgr = cv2.imread(str(img_path))
                    if bgr is None:
                        break
                    img = bgr[..., ::-1].copy()
                H, W = img.shape[:2]
                xy = np.asarray(p[1:], float).reshape(-1, 2) * [W, H]
                poly = Polygon(xy).buffer(0)
                if poly.geom_type != "Polygon" or poly.area * 0.01 < 8.0:  # < 8 m²: skip
                    continue
                total += 1
                ref = reference_angle(img, poly)
                if ref is None:
                    skipped += 1
                    continue
                ses.append(ref["se"])
                rect_devs.append(ref["rect_dev"])
                for m in METHODS:
                    r = estimate_orientation(img, gsd=0.1, footprint=poly, method=m)
                    e = angle_error(r.stripe_angle_deg, ref["angle"])
                    res[m].append(e if np.isfinite(e) else 90.0)
                if limit and len(ses) >= limit:
                    return res, ses, rect_devs, skipped, total
    return res, ses, rect_devs, skipped, total


# ---------------------------------------------------------------------------------------------
# reporting


def _stats(e) -> tuple[float, float, float]:
    e = np.asarray(e, float)
    return float(np.median(e)), float(np.percentile(e, 95)), float(np.max(e))


def table(syn, real) -> str:
    """Two Markdown tables: the stripe-angle error and the walking-direction error."""
    out = []
    for key, title in (("", "**Stripe angle** (traffic direction) error:"),
                       ("_walk", "**Walking direction** (the band through the stripe centres) "
                                 "error:")):
        lines = [
            title, "",
            "| condition | n | default median | default p95 | default max | linescan median | linescan p95 | linescan max |",
            "|---|---|---|---|---|---|---|---|",
        ]
        rows = [(LABELS[c], syn[c]) for c in BENCH_CONDITIONS]
        if real is not None and not key:  # real crossings: no walking-direction reference
            rows.append(("real crossings (Poznań 2023, 10 cm)", real))
        for name, errs in rows:
            d, ls = _stats(errs["default" + key]), _stats(errs["linescan" + key])
            lines.append(f"| {name} | {len(errs['default'])} | {d[0]:.2f}° | {d[1]:.2f}° | {d[2]:.2f}° "
                         f"| {ls[0]:.2f}° | {ls[1]:.2f}° | {ls[2]:.2f}° |")
        out.append("\n".join(lines))
    return "\n\n".join(out)


def plot(syn, real, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    names = [c for c in BENCH_CONDITIONS] + (["real"] if real is not None else [])
    data = [syn[c] for c in BENCH_CONDITIONS] + ([real] if real is not None else [])
    fig, ax = plt.subplots(figsize=(10, 4.5))
    pos = np.arange(len(names))
    for k, (m, col) in enumerate((("default", "tab:blue"), ("linescan", "tab:orange"))):
        vals = [np.maximum(np.asarray(d[m]), 1e-3) for d in data]
        bp = ax.boxplot(vals, positions=pos + (k - 0.5) * 0.35, widths=0.3, whis=(5, 95),
                        patch_artist=True, showfliers=True, flierprops={"markersize": 2})
        for b in bp["boxes"]:
            b.set_facecolor(col)
            b.set_alpha(0.6)
        ax.plot([], [], color=col, lw=6, alpha=0.6, label=m)
    ax.set_yscale("log")
    ax.axhline(0.5, color="grey", ls=":", lw=1)
    ax.axhline(2.0, color="grey", ls="--", lw=1)
    ax.set_xticks(pos)
    ax.set_xticklabels(names, rotation=20)
    ax.set_ylabel("absolute angle error (°, log)")
    ax.set_title("Crossing orientation error: default estimator vs the paper's line scan")
    ax.legend()
    fig.tight_layout()
    fd, tmp = tempfile.mkstemp(suffix=".png", dir=path.parent)
    os.close(fd)
    fig.savefig(tmp, dpi=110)
    os.chmod(tmp, 0o644)
    os.replace(tmp, path)


def write_docs(md_path: Path, tab: str, syn, real_info, args) -> None:
    text = md_path.read_text() if md_path.exists() else ""
    begin, end = "<!-- BENCHMARK-TABLE -->", "<!-- /BENCHMARK-TABLE -->"
    n = len(syn[BENCH_CONDITIONS[0]]["default"])
    tm = syn["_timing"]
    extra = (f"\n\nSynthetic: {n} crossings per condition, angles stratified over [0, 180), GSD "
             f"uniform in 0.05–0.30 m, seed {args.seed}; mean time per call over that sample: "
             f"default {syn['_time']['default'][0] * 1000:.0f} ms, linescan "
             f"{syn['_time']['linescan'][0] * 1000:.0f} ms.")
    if real_info:
        extra += (f" Real: {real_info['n']} of {real_info['total']} class-2 polygons ≥ 8 m² in "
                  f"`ok`/`probably_ok` tiles had a reliable stripe reference ({real_info['skipped']} "
                  f"rejected); the reference's own standard error is median "
                  f"{real_info['se_med']:.2f}° (p95 {real_info['se_p95']:.2f}°), and it deviates from "
                  f"the label polygon's minimum-area rectangle by median {real_info['rect_med']:.1f}°.")
    timing_md = ("\n\n**Time per crossing** (median over 20 crossings on 24 m × 24 m chips at 0.1 m/px, "
             "BLAS limited to one thread, on the shared 2-core machine, 1-min load average "
             f"{os.getloadavg()[0]:.1f} when written):\n\n"
             "| method | with a detector polygon (pipeline) | without a footprint (whole chip) |\n"
             "|---|---|---|\n"
             + "".join(f"| {m} | {tm[m]['polygon']:.1f} ms | {tm[m]['point']:.1f} ms |\n"
                       for m in METHODS))
    block = f"{begin}\n{tab}{extra}{timing_md}\n{end}"
    if begin in text and end in text:
        text = text[: text.index(begin)] + block + text[text.index(end) + len(end):]
    else:
        text = text + "\n" + block + "\n"
    fd, tmp = tempfile.mkstemp(suffix=".md", dir=md_path.parent)
    with os.fdopen(fd, "w") as f:
        f.write(text)
    os.chmod(tmp, 0o644)
    os.replace(tmp, md_path)


def seed_sweep(n: int, seeds: list[int]) -> str:
    """Default-method errors over several seeds (``n`` crossings per condition and seed), overall
    and per GSD band, as a Markdown table (stripe angle; for the diagonal crossings also the
    walking direction)."""
    runs = [synthetic(n, s, ("default",)) for s in seeds]
    bands = ((0.05, 0.15), (0.15, 0.20), (0.20, 0.301))
    lines = ["| condition | n | median | p95 | max | > 2° | max at 0.05–0.15 m | max at 0.15–0.2 m "
             "| max at 0.2–0.3 m | walking direction max |", "|---|---|---|---|---|---|---|---|---|---|"]
    rows = [(c, "default", LABELS[c]) for c in BENCH_CONDITIONS]
    if "diagonal" in BENCH_CONDITIONS:
        rows.append(("diagonal", "default_walk", LABELS["diagonal"] + ", walking direction"))
    for c, key, label in rows:
        e = np.concatenate([r[c][key] for r in runs])
        g = np.concatenate([r[c]["gsd"] for r in runs])
        med, p95, mx = _stats(e)
        cells = [f"{e[(g >= lo) & (g < hi)].max():.2f}°" if ((g >= lo) & (g < hi)).any() else "–"
                 for lo, hi in bands]
        walk = (f"{np.concatenate([r[c]['default_walk'] for r in runs]).max():.2f}°"
                if key == "default" else "–")
        lines.append(f"| {label} | {len(e)} | {med:.2f}° | {p95:.2f}° | {mx:.2f}° "
                     f"| {int((e > 2.0).sum())} | " + " | ".join(cells) + f" | {walk} |")
    return "\n".join(lines)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--n", type=int, default=40, help="synthetic crossings per condition")
    ap.add_argument("--quick", action="store_true", help="small sample (8 per condition, 40 real)")
    ap.add_argument("--seed", type=int, default=7)
    ap.add_argument("--poznan", type=Path, default=None, help="path of the poznan2023 data set")
    ap.add_argument("--real-limit", type=int, default=0, help="stop after this many real crossings")
    ap.add_argument("--write-docs", action="store_true",
                    help="write docs/orientation.md's table and docs/orientation_errors.png")
    ap.add_argument("--seeds", type=str, default=None,
                    help="comma-separated seeds: only print the default method's seed sweep "
                         "(--n crossings per condition and seed), e.g. 101,202,303,404")
    args = ap.parse_args(argv)
    n = 8 if args.quick else args.n
    if args.seeds:
        print(seed_sweep(n, [int(x) for x in args.seeds.split(",") if x.strip()]))
        return 0
    t0 = time.time()
    syn = synthetic(n, args.seed)
    print(f"synthetic done in {time.time() - t0:.0f} s", file=sys.stderr)
    syn["_timing"] = timing(8 if args.quick else 20)
    for m, d in syn["_timing"].items():
        print(f"time per crossing, {m}: {d['polygon']:.1f} ms with a detector polygon, "
              f"{d['point']:.1f} ms without a footprint (median, 24 m chip at 0.1 m/px)")
    real = real_info = None
    if args.poznan is not None:
        limit = 40 if args.quick and not args.real_limit else args.real_limit or None
        res, ses, rect_devs, skipped, total = poznan(args.poznan, limit)
        if ses:
            real = res
            real_info = {"n": len(ses), "total": total, "skipped": skipped,
                         "se_med": float(np.median(ses)), "se_p95": float(np.percentile(ses, 95)),
                         "rect_med": float(np.median(rect_devs))}
        print(f"real done in {time.time() - t0:.0f} s: {real_info}", file=sys.stderr)
    tab = table(syn, real)
    print(tab)
    if args.write_docs:
        docs = ROOT / "docs"
        docs.mkdir(exist_ok=True)
        plot(syn, real, docs / "orientation_errors.png")
        write_docs(docs / "orientation.md", tab, syn, real_info, args)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
