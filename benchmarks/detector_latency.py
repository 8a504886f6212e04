"""Latency of the shipped detector and classifier on CPU (onnxruntime).

Prints per-chip milliseconds for a 512×512 chip at 0.10 m/px (resampled to the model GSD inside
``Detector.detect_chip``), with the requested thread count, plus model sizes. Target: ≤ 150 ms
per chip at 2 threads, ONNX ≤ 20 MB.

    python benchmarks/detector_latency.py [--threads 2] [--repeat 30] [--image chip.jpg]
"""

from __future__ import annotations

import argparse
import statistics
import time

import cv2
import numpy as np

from zebra_gis.detect import Classifier, Detector


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--repeat", type=int, default=30)
    ap.add_argument("--image", default=None, help="RGB image to time on (default: a synthetic texture)")
    ap.add_argument("--gsd", type=float, default=0.10)
    ap.add_argument("--detector", default=None, help="detector ONNX (default: shipped)")
    ap.add_argument("--classifier", default=None, help="classifier ONNX (default: shipped)")
    ap.add_argument("--tta", type=int, default=None,
                    help="test-time augmentation views for both models (default: the models' metadata)")
    args = ap.parse_args()
    if args.image:
        img = cv2.imread(args.image)[..., ::-1]
        img = cv2.resize(img, (512, 512)) if img.shape[:2] != (512, 512) else img
    else:
        rng = np.random.default_rng(0)
        img = (rng.normal(110, 30, (512, 512, 3))).clip(0, 255).astype(np.uint8)
        img[200:260, 100:400] = 200  # a bright bar
    kw = {"threads": args.threads, "tta": args.tta}
    det = Detector(args.detector, **kw) if args.detector else Detector.from_package(**kw)
    cls = Classifier(args.classifier, **kw) if args.classifier else Classifier.from_package(**kw)
    for _ in range(3):
        dets = det.detect_chip(img, gsd=args.gsd)
    times, times_model, times_cls, times_both = [], [], [], []
    # one forward pass on the chip at the model GSD (padded to the stride, as the detector does)
    side = -(-round(512 * args.gsd / det.gsd) // det.stride) * det.stride
    small = cv2.resize(img, (side, side), interpolation=cv2.INTER_AREA)
    x = small.transpose(2, 0, 1)[None].astype(np.float32)
    centres = np.array([[256.0, 230.0]] * 4)

    def timed(fn, into):
        for _ in range(args.repeat):
            t = time.perf_counter()
            out = fn()
            into.append(time.perf_counter() - t)
        return out

    # each part on its own, then detector and classifier in turn on every chip, as detect-image,
    # evaluate and the pipeline call them (two onnxruntime sessions sharing the cores)
    dets = timed(lambda: det.detect_chip(img, gsd=args.gsd), times)
    timed(lambda: det.model.run(x), times_model)
    timed(lambda: cls.classify(img, centres, gsd=args.gsd), times_cls)
    timed(lambda: (det.detect_chip(img, gsd=args.gsd), cls.classify(img, centres, gsd=args.gsd)), times_both)

    def ms(v):
        return f"median {1000 * statistics.median(v):.1f} ms, p90 {1000 * sorted(v)[int(0.9 * len(v)) - 1]:.1f} ms"

    print(f"detector {det.model.path.name}: {det.model.path.stat().st_size / 1e6:.2f} MB, model GSD {det.gsd} m")
    print(f"classifier {cls.model.path.name}: {cls.model.path.stat().st_size / 1e6:.2f} MB, "
          f"{cls.input_size}px crops at {cls.gsd} m")
    print(f"test-time augmentation: detector {det.tta} views, classifier {cls.tta} views")
    print(f"threads={args.threads}, 512x512 chip at {args.gsd} m/px, {args.repeat} runs")
    print(f"  detect_chip (resample + ONNX + post-processing): {ms(times)}  ({len(dets)} detections)")
    print(f"  ONNX forward only ({side}x{side} at model GSD):          {ms(times_model)}")
    print(f"  classifier, 4 crops:                             {ms(times_cls)}")
    print(f"  detect_chip + classifier in turn, per chip:      {ms(times_both)}")


if __name__ == "__main__":
    main()
