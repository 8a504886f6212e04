"""The :class:`ImagerySource` protocol: anything that can cut north-up metric chips.

Implemented by :class:`zebra_gis.imagery.geotiff.GeoTiffSource` (GeoTIFF / COG / any raster that
rasterio reads) and, later, by an XYZ tile source. Pipeline stages only depend on this protocol.
"""

from __future__ import annotations

from types import TracebackType
from typing import Any, Protocol, runtime_checkable

from pyproj import CRS

from zebra_gis.imagery.chip import Chip

__all__ = ["ImagerySource"]


@runtime_checkable
class ImagerySource(Protocol):
    """A source of georeferenced RGB imagery.

    Attributes
    ----------
    crs : pyproj.CRS
        The source's own CRS.
    bounds : tuple of float
        ``(minx, miny, maxx, maxy)`` in :attr:`crs`.
    name : str
        Provenance string (a path or URL template) copied into :attr:`Chip.source`.
    """

    crs: CRS
    bounds: tuple[float, float, float, float]
    name: str

    def bounds_lonlat(self) -> tuple[float, float, float, float]:
        """``(W, S, E, N)`` in degrees (EPSG:4326)."""
        ...

    def read_chip(
        self,
        center: tuple[float, float],
        *,
        size_m: float,
        gsd: float,
        crs: Any,
        id: str = "",
    ) -> Chip:
        """Cut a square north-up chip of ``round(size_m / gsd)`` pixels centred on ``center``.

        ``center`` is ``(x, y)`` in the metric target ``crs``; the chip's grid is in that CRS.
        Pixels outside the source are 0 and ``False`` in :attr:`Chip.valid`.
        """
        ...

    def coverage_fraction(self, center: tuple[float, float], size_m: float, crs: Any) -> float:
        """Fraction (0..1) of the chip footprint that lies inside the source's extent."""
        ...

    def covers(self, center: tuple[float, float], size_m: float, crs: Any) -> bool:
        """True when the whole chip footprint lies inside the source's extent."""
        ...

    def close(self) -> None:
        """Release files / connections."""
        ...

    def __enter__(self) -> ImagerySource: ...

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None,
                 tb: TracebackType | None, /) -> None: ...
