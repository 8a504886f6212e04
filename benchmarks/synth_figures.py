"""Make the figures of docs/realism.md from synthetic renders only (no real imagery is drawn).

Usage::

    python benchmarks/synth_figures.py [--osm sample_data/paris_sample.osm.bz2] [--out docs/img]
        [--stats stats.json]

Writes ``synth_patches.png`` (rotated training patches), ``synth_labels.png`` (patches with their
YOLO polygons and stripe angles), ``synth_degradations.png`` (one crossing, each degradation
alone), ``synth_sample_overview.png`` (the sample orthophoto, reduced) and, given the JSON of
``benchmarks/synth_realism.py``, ``synth_histograms.png`` (colour histograms, real as curves).
"""

from __future__ import annotations

import argparse
import json
import math
from pathlib import Path

import cv2
import numpy as np

from zebra_gis.synth import SynthOptions, build_scene, render_patch
from zebra_gis.synth.degrade import apply_camera, draw_camera
from zebra_gis.synth.inputs import scene_inputs
from zebra_gis.synth.paint import render_window
from zebra_gis.synth.patches import patch_transform
from zebra_gis.synth.scene import rng_for

ROOT = Path(__file__).resolve().parents[1]
BBOX = (2.356, 48.860, 2.366, 48.866)


def _label(img: np.ndarray, text: str) -> np.ndarray:
    out = img.copy()
    cv2.rectangle(out, (0, 0), (8 + 9 * len(text), 22), (0, 0, 0), -1)
    cv2.putText(out, text, (4, 16), cv2.FONT_HERSHEY_SIMPLEX, 0.5, (255, 255, 255), 1, cv2.LINE_AA)
    return out


def _save(path: Path, rgb: np.ndarray) -> None:
    cv2.imwrite(str(path), np.ascontiguousarray(rgb[..., ::-1]), [cv2.IMWRITE_PNG_COMPRESSION, 9])
    print(path, rgb.shape)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--osm", default=str(ROOT / "sample_data" / "paris_sample.osm.bz2"))
    ap.add_argument("--out", default=str(ROOT / "docs" / "img"))
    ap.add_argument("--stats", default=None)
    ap.add_argument("--ortho", default=str(ROOT / "sample_data" / "paris_sample_ortho.tif"))
    a = ap.parse_args()
    out = Path(a.out)
    out.mkdir(parents=True, exist_ok=True)
    inputs = scene_inputs(a.osm, bbox=BBOX)

    # 1. patches (several scene variants), 2. the same with labels
    tiles, labelled = [], []
    rng = np.random.default_rng(3)
    for v in range(4):
        geom = build_scene(inputs, seed=100 + v, options=SynthOptions())
        for k in range(2):
            cs = geom.crossings[int(rng.integers(len(geom.crossings)))]
            c = (cs.center[0] + rng.normal(0, 6), cs.center[1] + rng.normal(0, 6))
            p = render_patch(geom, c, float(rng.uniform(0, 360)), size=384, gsd=0.1, index=10 * v + k)
            tiles.append(p.image)
            im = p.image.copy()
            for cls, pts in p.labels:
                cv2.polylines(im, [np.round(pts).astype(np.int32)], True,
                              (255, 40, 40) if cls == 2 else (40, 120, 255), 1, cv2.LINE_AA)
            for c_ in p.info["crossings"]:
                if not c_["labelled"]:
                    continue
                fp = np.asarray(c_["footprint_px"]).mean(0)
                ang = math.radians(c_["crossing_angle_deg"])
                d = np.array([math.sin(ang), -math.cos(ang)]) * 30
                cv2.arrowedLine(im, tuple(np.round(fp - d).astype(int)), tuple(np.round(fp + d).astype(int)),
                                (255, 230, 0), 1, cv2.LINE_AA, tipLength=0.2)
            labelled.append(_label(im, f"rot {p.info['rotation_deg']:.0f} deg"))
    _save(out / "synth_patches.png", np.vstack([np.hstack(tiles[:4]), np.hstack(tiles[4:8])]))
    _save(out / "synth_labels.png", np.vstack([np.hstack(labelled[:4]), np.hstack(labelled[4:8])]))

    # 3. degradations, one at a time, on one crossing
    clean = SynthOptions(negatives=False, wear_share=1.0, tree_on_crossing_share=1.0, vehicle_on_crossing_share=1.0,
                         patch_on_crossing_share=1.0, sun_azimuth_deg=200.0, sun_elevation_deg=35.0).clean()
    panels = []
    g0 = build_scene(inputs, seed=21, options=clean)
    cs = max(g0.crossings, key=lambda c: c.road_width_m)
    T = patch_transform(cs.center, 0.0, 256, 0.1)
    for name, flags in (("clean", ()), ("worn paint", ("wear",)), ("shadows", ("shadows",)),
                        ("tree canopy", ("trees", "shadows")), ("vehicle", ("vehicles", "shadows")),
                        ("patch / crack", ("patches",)), ("camera", ("color_cast", "blur", "noise", "jpeg"))):
        from dataclasses import replace

        opts = replace(clean, **{f: True for f in flags if f not in ("color_cast", "blur", "noise", "jpeg")})
        geom = build_scene(inputs, seed=21, options=opts)
        img = render_window(geom, T, 256, 256, grain_seed=1).image
        cam_opts = replace(clean, **{f: True for f in flags if f in ("color_cast", "blur", "noise", "jpeg")})
        img = apply_camera(img, draw_camera(rng_for(21, "fig"), cam_opts, gsd=0.1), rng_for(21, "n"))
        panels.append(_label(img, name))
    panels.append(np.zeros_like(panels[0]))
    _save(out / "synth_degradations.png", np.vstack([np.hstack(panels[:4]), np.hstack(panels[4:8])]))

    # 4. sample orthophoto overview + a 1:1 crop
    if Path(a.ortho).exists():
        import rasterio

        with rasterio.open(a.ortho) as ds:
            ov = np.moveaxis(ds.read(out_shape=(3, ds.height // 8, ds.width // 8)), 0, -1)
            r, c = ds.height // 2, ds.width // 2
            crop = np.moveaxis(ds.read(window=((r - 384, r + 384), (c - 512, c + 512))), 0, -1)
        _save(out / "synth_sample_overview.png", ov)
        _save(out / "synth_sample_crop.png", crop)

    # 5. histograms
    if a.stats:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt

        st = json.loads(Path(a.stats).read_text())
        if "hist" in st:
            fig, ax = plt.subplots(1, 3, figsize=(11, 3))
            x = np.arange(32) * 8 + 4
            for ch, col in enumerate("RGB"):
                ax[ch].plot(x, st["hist"]["real"][ch], "k-", label="real (Poznań, numbers only)")
                ax[ch].plot(x, st["hist"]["synthetic"][ch], "-", color=col.lower() if col != "G" else "green",
                            label="synthetic")
                ax[ch].set_title(f"{col} histogram")
                ax[ch].set_xlabel("value")
            ax[0].legend(fontsize=7)
            fig.tight_layout()
            fig.savefig(out / "synth_histograms.png", dpi=90)
            print(out / "synth_histograms.png")


if __name__ == "__main__":
    main()
