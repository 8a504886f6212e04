"""The part of the sample orthophoto that several imagery tests rewrite in other forms (alpha,
NIR, 12-bit): a ~180 m x 150 m area with several intersections and crossings, as in test_pipeline."""

from __future__ import annotations

from pathlib import Path

import rasterio
from rasterio.warp import transform_bounds
from rasterio.windows import from_bounds

ORTHO = Path(__file__).resolve().parent.parent / "sample_data" / "paris_sample_ortho.tif"
BBOX = (2.3622, 48.8609, 2.3649, 48.8623)


def read_sample_crop(bbox: tuple[float, float, float, float] = BBOX):
    """The ``bbox`` (lon/lat) part of the sample ortho: (pixels, transform, crs)."""
    with rasterio.open(ORTHO) as src:
        win = from_bounds(*transform_bounds(4326, src.crs, *bbox), transform=src.transform)
        win = win.round_offsets().round_lengths()
        return src.read(window=win), src.window_transform(win), src.crs
