"""Synthetic orthophotos rendered from real OSM streets, with exact zebra-crossing ground truth.

* :func:`render_scene` / :func:`write_scene` — a georeferenced orthophoto (COG) + labels GeoPackage.
* :func:`write_training_patches` — rotated training patches in YOLO-seg format + orientation.json.
* :class:`SynthOptions` — what to draw and which degradations to apply.

Modules: :mod:`~zebra_gis.synth.inputs` (road model / OSM → inputs), :mod:`~zebra_gis.synth.scene`
(object layout), :mod:`~zebra_gis.synth.paint` (anti-aliased rasteriser), :mod:`~zebra_gis.synth.degrade`
(camera degradations), :mod:`~zebra_gis.synth.ortho` (whole scenes), :mod:`~zebra_gis.synth.patches`.
"""

from zebra_gis.synth.options import DEGRADATION_FLAGS, SynthOptions
from zebra_gis.synth.ortho import Scene, geographic_bearing_deg, render_scene, write_scene
from zebra_gis.synth.patches import render_patch, write_training_patches
from zebra_gis.synth.scene import SceneGeometry, build_scene

__all__ = [
    "DEGRADATION_FLAGS",
    "Scene",
    "SceneGeometry",
    "SynthOptions",
    "build_scene",
    "geographic_bearing_deg",
    "render_patch",
    "render_scene",
    "write_scene",
    "write_training_patches",
]
