"""Imagery: georeferenced chips, imagery sources (GeoTIFF/COG, later XYZ tiles), GeoTIFF writing."""

from __future__ import annotations

from zebra_gis.imagery.chip import Chip
from zebra_gis.imagery.geotiff import (
    GeoTiffSource,
    chip_transform,
    open_imagery,
    write_geotiff,
)
from zebra_gis.imagery.source import ImagerySource

__all__ = [
    "Chip",
    "GeoTiffSource",
    "ImagerySource",
    "chip_transform",
    "open_imagery",
    "write_geotiff",
]
