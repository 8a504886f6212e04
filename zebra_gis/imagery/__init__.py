"""Imagery: georeferenced chips, imagery sources (GeoTIFF/COG, mosaics of tiles, XYZ tiles), GeoTIFF writing."""

from __future__ import annotations

from zebra_gis.imagery.chip import Chip
from zebra_gis.imagery.geotiff import (
    GeoTiffSource,
    chip_transform,
    open_imagery,
    write_geotiff,
)
from zebra_gis.imagery.mosaic import MosaicSource, open_mosaic
from zebra_gis.imagery.source import ImagerySource
from zebra_gis.imagery.xyz import XYZSource, is_xyz_template, open_xyz

__all__ = [
    "Chip",
    "GeoTiffSource",
    "ImagerySource",
    "MosaicSource",
    "open_mosaic",
    "chip_transform",
    "open_imagery",
    "write_geotiff",
    "XYZSource",
    "is_xyz_template",
    "open_xyz",
]
