"""The project's sample orthophoto: a deterministic synthetic render of ``sample_data/paris_sample.osm.bz2``.

:func:`make_sample` is what ``sample_data/make_sample.py`` runs and what :mod:`zebra_gis.demo` calls
when the sample orthophoto is missing.
"""

from __future__ import annotations

import logging
import os
from pathlib import Path

from zebra_gis.errors import InputFileNotFoundError
from zebra_gis.progress import ProgressCallback
from zebra_gis.synth.options import SynthOptions
from zebra_gis.synth.ortho import render_scene, write_scene

__all__ = ["make_sample", "SAMPLE_BBOX", "SAMPLE_SEED", "SAMPLE_GSD", "SAMPLE_QUALITY"]

log = logging.getLogger(__name__)

SAMPLE_BBOX = (2.356, 48.860, 2.366, 48.866)  # the clip bbox of paris_sample.osm.bz2
SAMPLE_SEED = 2024
SAMPLE_GSD = 0.10
SAMPLE_QUALITY = 80


def make_sample(sample_dir: str | os.PathLike, *, overwrite: bool = True,
                progress: ProgressCallback | None = None) -> dict:
    """Render ``paris_sample_ortho.tif`` + ``paris_sample_labels.gpkg`` into ``sample_dir``.

    Parameters
    ----------
    sample_dir : path
        Folder holding ``paris_sample.osm.bz2``; outputs are written next to it.
    overwrite : bool
        Replace existing outputs.
    progress : ProgressCallback, optional

    Returns
    -------
    dict
        The scene metadata (size, CRS, sun, counts of crossings and negatives).
    """
    d = Path(sample_dir)
    osm = d / "paris_sample.osm.bz2"
    if not osm.exists():
        raise InputFileNotFoundError(f"{osm} not found; run from a source checkout (sample_data/)")
    scene = render_scene(osm, bbox=SAMPLE_BBOX, gsd=SAMPLE_GSD, seed=SAMPLE_SEED, options=SynthOptions(),
                         progress=progress)
    write_scene(scene, d / "paris_sample_ortho.tif", d / "paris_sample_labels.gpkg", compress="jpeg",
                quality=SAMPLE_QUALITY, overwrite=overwrite)
    return scene.metadata
