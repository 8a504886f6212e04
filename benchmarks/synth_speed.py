"""Rendering speed of the synthetic orthophoto generator (zebra_gis.synth).

Usage::

    python benchmarks/synth_speed.py [--osm sample_data/paris_sample.osm.bz2] [--tiles 6] [--patches 40]

Prints the scene layout time, the painting speed of north-up 1024² tiles at 0.10 m/px (Mpx/s,
without and with camera degradations), and the training-patch rate (512², random rotation, labels
included). CPU seconds (``time.process_time``, this process only) are printed next to wall
seconds, since the machine may be shared.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np

from zebra_gis.synth import SynthOptions, build_scene
from zebra_gis.synth.degrade import apply_camera, draw_camera
from zebra_gis.synth.inputs import scene_inputs
from zebra_gis.synth.paint import render_window
from zebra_gis.synth.patches import patch_transform, render_patch
from zebra_gis.synth.scene import rng_for

ROOT = Path(__file__).resolve().parents[1]


def _clock():
    return time.perf_counter(), time.process_time()


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--osm", default=str(ROOT / "sample_data" / "paris_sample.osm.bz2"))
    ap.add_argument("--bbox", default="2.356,48.860,2.366,48.866")
    ap.add_argument("--tiles", type=int, default=6)
    ap.add_argument("--patches", type=int, default=40)
    ap.add_argument("--seed", type=int, default=1)
    a = ap.parse_args()
    bbox = tuple(float(v) for v in a.bbox.split(",")) if a.bbox else None

    w0, c0 = _clock()
    inputs = scene_inputs(a.osm, bbox=bbox)
    w1, c1 = _clock()
    geom = build_scene(inputs, seed=a.seed, options=SynthOptions())
    w2, c2 = _clock()
    n_items = sum(len(v) for v in geom.layers.values())
    print(f"inputs: {w1 - w0:.2f} s wall / {c1 - c0:.2f} s CPU; layout: {w2 - w1:.2f} s wall / {c2 - c1:.2f} s CPU "
          f"({len(geom.crossings)} crossings, {len(geom.negatives)} negatives, {n_items} drawable items)")

    rng = np.random.default_rng(0)
    centres = [geom.crossings[int(i)].center for i in rng.integers(len(geom.crossings), size=a.tiles)]
    size = 1024
    cam = draw_camera(rng_for(a.seed, "bench"), SynthOptions(), gsd=0.1)
    for label, camera in (("paint only", False), ("paint + camera", True)):
        w0, c0 = _clock()
        for k, c in enumerate(centres):
            r = render_window(geom, patch_transform(c, 0.0, size, 0.1), size, size, grain_seed=k)
            if camera:
                apply_camera(r.image, cam, rng_for(a.seed, "n", k))
        w1, c1 = _clock()
        mpx = a.tiles * size * size / 1e6
        print(f"tiles {label:15s}: {mpx / (w1 - w0):.2f} Mpx/s wall, {mpx / max(c1 - c0, 1e-9):.2f} Mpx/s CPU "
              f"({a.tiles} x {size}² at 0.10 m/px)")

    w0, c0 = _clock()
    for k in range(a.patches):
        c = geom.crossings[int(rng.integers(len(geom.crossings)))].center
        render_patch(geom, (c[0] + rng.normal(0, 8), c[1] + rng.normal(0, 8)), float(rng.uniform(0, 360)),
                     size=512, gsd=0.1, index=k)
    w1, c1 = _clock()
    print(f"patches 512² (rotated, labels, camera): {a.patches / (w1 - w0):.2f} /s wall, "
          f"{a.patches / max(c1 - c0, 1e-9):.2f} /s CPU = {a.patches * 0.262144 / max(c1 - c0, 1e-9):.2f} Mpx/s CPU")


if __name__ == "__main__":
    main()
