"""zebra_gis: zebra crossings and their orientations from orthophotos and OpenStreetMap."""

from __future__ import annotations

import logging

from zebra_gis.errors import (  # noqa: F401
    Cancelled,
    CorruptFileError,
    CRSError,
    EmptyAreaError,
    ImageryError,
    InputFileNotFoundError,
    ModelError,
    NoGeoreferenceError,
    OptionError,
    OSMError,
    OutputError,
    OutputExistsError,
    ServiceError,
    UnsupportedFormatError,
    ZebraGisError,
)

__version__ = "0.1.0"

logging.getLogger(__name__).addHandler(logging.NullHandler())

# Public functions, imported lazily so `import zebra_gis` stays light (osmnx, onnxruntime and
# rasterio load on first use).
_LAZY = {
    "detect_crossings": "zebra_gis.pipeline",
    "write_result": "zebra_gis.pipeline",
    "DetectionResult": "zebra_gis.pipeline",
    "road_model_from_file": "zebra_gis.roads",
    "RoadModel": "zebra_gis.roads",
    "blocks_from_roads": "zebra_gis.blocks",
    "open_imagery": "zebra_gis.imagery.geotiff",
    "Chip": "zebra_gis.imagery.chip",
    "estimate_orientation": "zebra_gis.orientation",
    "orient_crossings": "zebra_gis.orientation",
    "verify_location": "zebra_gis.verify",
    "conflate_with_osm": "zebra_gis.conflate",
    "write_geopackage": "zebra_gis.export.gpkg",
}

__all__ = ["__version__", "ZebraGisError", *sorted(_LAZY)]


def __getattr__(name: str):
    if name in _LAZY:
        import importlib

        return getattr(importlib.import_module(_LAZY[name]), name)
    raise AttributeError(f"module 'zebra_gis' has no attribute {name!r}")
