"""Compare simple image statistics of synthetic patches with real labelled orthophoto tiles.

Usage::

    python benchmarks/synth_realism.py REAL_DIR SYNTH_DIR [--n 200] [--json out.json]

Both folders hold ``images/`` and ``labels/`` (YOLO-seg, class 2 = pedestrian crossing); REAL_DIR
may have split sub-folders (``images/val`` …), searched recursively. Per crossing polygon the pixels
are split into paint and road by Otsu's threshold on luminance; the script prints

* paint and road mean RGB, paint−road luminance contrast,
* edge sharpness: mean Sobel gradient magnitude on the paint/road boundary (and divided by contrast),
* noise: std of the high-pass residual ``L − GaussianBlur(L, 1 px)`` on road pixels away from edges,
* whole-image mean RGB, mean saturation and per-channel histogram intersection with the real set.

Nothing from REAL_DIR is written anywhere; only numbers are printed.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import cv2
import numpy as np


def _pairs(root: Path, n: int, seed: int = 0) -> list[tuple[Path, Path]]:
    imgs = sorted(p for p in (root / "images").rglob("*") if p.suffix.lower() in (".jpg", ".jpeg", ".png"))
    out = []
    for p in imgs:
        rel = p.relative_to(root / "images").with_suffix(".txt")
        lab = root / "labels" / rel
        if lab.exists():
            out.append((p, lab))
    rng = np.random.default_rng(seed)
    if len(out) > n:
        out = [out[i] for i in sorted(rng.choice(len(out), n, replace=False))]
    return out


def image_stats(pairs: list[tuple[Path, Path]]) -> dict:
    paint, road, contrast, grad, sharp, noise = [], [], [], [], [], []
    means, sats = [], []
    hist = np.zeros((3, 32))
    for ip, lp in pairs:
        bgr = cv2.imread(str(ip), cv2.IMREAD_COLOR)
        if bgr is None:
            continue
        rgb = bgr[..., ::-1].astype(np.float32)
        h, w = rgb.shape[:2]
        L = rgb @ np.array([0.299, 0.587, 0.114], np.float32)
        means.append(rgb.reshape(-1, 3).mean(0))
        hsv = cv2.cvtColor(bgr, cv2.COLOR_BGR2HSV)
        sats.append(hsv[..., 1].mean())
        for c in range(3):
            hist[c] += np.histogram(rgb[..., c], bins=32, range=(0, 256))[0]
        gx = cv2.Sobel(L, cv2.CV_32F, 1, 0, ksize=3) / 8.0
        gy = cv2.Sobel(L, cv2.CV_32F, 0, 1, ksize=3) / 8.0
        gm = np.hypot(gx, gy)
        resid = L - cv2.GaussianBlur(L, (0, 0), 1.0)
        for line in lp.read_text().splitlines():
            v = line.split()
            if len(v) < 7 or int(float(v[0])) != 2:
                continue
            pts = (np.array(v[1:], float).reshape(-1, 2) * [w, h]).astype(np.int32)
            m = np.zeros((h, w), np.uint8)
            cv2.fillPoly(m, [pts], 1)
            m = cv2.erode(m, np.ones((3, 3), np.uint8))
            if m.sum() < 200:
                continue
            vals = L[m > 0].astype(np.uint8)
            thr, _ = cv2.threshold(vals.reshape(-1, 1), 0, 255, cv2.THRESH_BINARY + cv2.THRESH_OTSU)
            pm = (L > thr) & (m > 0)
            rm = (L <= thr) & (m > 0)
            if pm.sum() < 50 or rm.sum() < 50:
                continue
            paint.append(rgb[pm].mean(0))
            road.append(rgb[rm].mean(0))
            con = float(np.median(L[pm]) - np.median(L[rm]))
            contrast.append(con)
            pm8 = pm.astype(np.uint8)
            edge = (cv2.dilate(pm8, np.ones((3, 3), np.uint8)) - cv2.erode(pm8, np.ones((3, 3), np.uint8))) > 0
            edge &= m > 0
            if edge.sum() > 20:
                g = float(gm[edge].mean())
                grad.append(g)
                sharp.append(g / max(con, 1.0))
            far = cv2.erode(rm.astype(np.uint8), np.ones((5, 5), np.uint8)) > 0
            if far.sum() > 50:
                noise.append(float(resid[far].std()))

    def ms(a):
        a = np.asarray(a, float)
        if a.size == 0:
            return None
        return [round(float(x), 2) for x in np.atleast_1d(a.mean(0))] + [round(float(np.std(a, axis=0).mean()), 2)]

    hist /= hist.sum(axis=1, keepdims=True)
    return {
        "images": len(pairs), "crossings": len(contrast),
        "paint_rgb_mean_sd": ms(paint), "road_rgb_mean_sd": ms(road),
        "contrast_L_mean_sd": ms(contrast), "edge_gradient_mean_sd": ms(grad),
        "edge_gradient_per_contrast_mean_sd": ms(sharp), "road_noise_std_mean_sd": ms(noise),
        "image_rgb_mean": ms(means), "saturation_mean": ms(sats), "_hist": hist.tolist(),
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("real")
    ap.add_argument("synth")
    ap.add_argument("--n", type=int, default=200)
    ap.add_argument("--json", default=None)
    a = ap.parse_args()
    real = image_stats(_pairs(Path(a.real), a.n))
    syn = image_stats(_pairs(Path(a.synth), a.n))
    hr, hs = np.asarray(real.pop("_hist")), np.asarray(syn.pop("_hist"))
    inter = [round(float(np.minimum(hr[c], hs[c]).sum()), 3) for c in range(3)]
    print(f"{'statistic':40s} {'real':>34s} {'synthetic':>34s}")
    for k in real:
        print(f"{k:40s} {str(real[k]):>34s} {str(syn[k]):>34s}")
    print(f"{'histogram intersection R,G,B':40s} {str(inter):>34s}")
    if a.json:
        Path(a.json).write_text(json.dumps({"real": real, "synthetic": syn, "hist_intersection_rgb": inter,
                                            "hist": {"real": hr.tolist(), "synthetic": hs.tolist()}}, indent=1))


if __name__ == "__main__":
    main()
