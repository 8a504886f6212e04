"""Exports: GeoPackage with many layers, run info and QGIS styles."""

from __future__ import annotations

from zebra_gis.export.gpkg import collect_run_info, default_style, write_geopackage

__all__ = ["collect_run_info", "default_style", "write_geopackage"]
