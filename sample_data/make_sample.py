"""Render the synthetic sample orthophoto + labels of ``paris_sample.osm.bz2`` (deterministic).

Run from the repository root::

    python sample_data/make_sample.py

Writes ``sample_data/paris_sample_ortho.tif`` (0.10 m/px, JPEG-in-TIFF COG, UTM 31N) and
``sample_data/paris_sample_labels.gpkg`` (layers ``crossings``, ``negatives``, table ``scene``)
with :func:`zebra_gis.synth.sample.make_sample` (seed 2024). Same code and inputs → same pixels.
"""

from __future__ import annotations

import sys
import time
from pathlib import Path

from zebra_gis.synth.sample import make_sample

HERE = Path(__file__).resolve().parent


def main() -> int:
    t0 = time.perf_counter()
    md = make_sample(HERE)
    ortho = HERE / "paris_sample_ortho.tif"
    print(f"{ortho.name}: {md['width']}x{md['height']} px ({md['width'] * md['height'] / 1e6:.1f} Mpx), "
          f"{ortho.stat().st_size / 1e6:.1f} MB, {time.perf_counter() - t0:.1f} s; paris_sample_labels.gpkg: "
          f"{md['n_crossings']} crossings, {md['n_negatives']} negatives; sun azimuth "
          f"{md['sun_azimuth_deg']:.1f} deg, elevation {md['sun_elevation_deg']:.1f} deg")
    return 0


if __name__ == "__main__":
    sys.exit(main())
