"""zebra_gis: zebra crossings and their orientations from orthophotos and OpenStreetMap."""

from __future__ import annotations

import logging
from typing import TYPE_CHECKING, Any

from zebra_gis.errors import (  # noqa: F401
    Cancelled,
    CorruptFileError,
    CRSError,
    EmptyAreaError,
    ImageryError,
    InputFileNotFoundError,
    InputTypeError,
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

# the error classes (every public one is imported above; the test of the public API checks it)
_ERRORS = sorted(n for n, v in list(globals().items()) if isinstance(v, type) and issubclass(v, ZebraGisError))

__all__ = ["__version__", *_ERRORS, *sorted(_LAZY)]

if TYPE_CHECKING:  # type checkers and IDEs see the real objects; at run time they load lazily
    from zebra_gis.blocks import blocks_from_roads  # noqa: F401
    from zebra_gis.conflate import conflate_with_osm  # noqa: F401
    from zebra_gis.export.gpkg import write_geopackage  # noqa: F401
    from zebra_gis.imagery.chip import Chip  # noqa: F401
    from zebra_gis.imagery.geotiff import open_imagery  # noqa: F401
    from zebra_gis.orientation import estimate_orientation, orient_crossings  # noqa: F401
    from zebra_gis.pipeline import DetectionResult, detect_crossings, write_result  # noqa: F401
    from zebra_gis.roads import RoadModel, road_model_from_file  # noqa: F401
    from zebra_gis.verify import verify_location  # noqa: F401


def __dir__() -> list[str]:
    return sorted(set(__all__))


def __getattr__(name: str) -> Any:
    if name in _LAZY:
        import importlib

        return getattr(importlib.import_module(_LAZY[name]), name)
    raise AttributeError(f"module 'zebra_gis' has no attribute {name!r}")
