"""Synthetic orthophotos rendered from real OSM streets, with exact zebra-crossing ground truth.

* :func:`render_scene` / :func:`write_scene` — a georeferenced orthophoto (COG) + labels GeoPackage.
* :func:`write_training_patches` — rotated training patches in YOLO-seg format + orientation.json.
* :class:`SynthOptions` — what to draw and which degradations to apply.

Modules: :mod:`~zebra_gis.synth.inputs` (road model / OSM → inputs), :mod:`~zebra_gis.synth.scene`
(object layout), :mod:`~zebra_gis.synth.paint` (anti-aliased rasteriser), :mod:`~zebra_gis.synth.degrade`
(camera degradations), :mod:`~zebra_gis.synth.ortho` (whole scenes), :mod:`~zebra_gis.synth.patches`.
"""

from zebra_gis.synth.options import DEGRADATION_FLAGS, SynthOptions

# the renderers load geopandas, rasterio and OpenCV: imported on first use, so that the options
# (which the command line reads to build its flags) stay light
_LAZY = {
    "Scene": "zebra_gis.synth.ortho",
    "geographic_bearing_deg": "zebra_gis.synth.ortho",
    "render_scene": "zebra_gis.synth.ortho",
    "write_scene": "zebra_gis.synth.ortho",
    "render_patch": "zebra_gis.synth.patches",
    "write_training_patches": "zebra_gis.synth.patches",
    "SceneGeometry": "zebra_gis.synth.scene",
    "build_scene": "zebra_gis.synth.scene",
}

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


def __getattr__(name: str):
    if name in _LAZY:
        import importlib

        return getattr(importlib.import_module(_LAZY[name]), name)
    raise AttributeError(f"module 'zebra_gis.synth' has no attribute {name!r}")
