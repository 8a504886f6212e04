"""The :class:`Chip` value type: a small north-up, metric, georeferenced RGB image.

A chip is what every image-consuming stage (detector, classifier, orientation) works on. It is
immutable: the pixel array is made read-only and the dataclass is frozen.

Pixel convention everywhere in zebra_gis: ``(col, row)`` = ``(x, y)`` with the origin at the
*top-left corner* of the top-left pixel; the centre of pixel ``(i, j)`` is ``(i + 0.5, j + 0.5)``.
This is rasterio's convention (``transform * (col, row)`` gives the world coordinate of that
pixel-space point).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from affine import Affine
from pyproj import CRS

from zebra_gis.errors import OptionError

__all__ = ["Chip"]


@dataclass(frozen=True, eq=False)
class Chip:
    """A georeferenced image chip.

    Parameters
    ----------
    image : numpy.ndarray
        ``uint8`` array of shape ``(H, W, 3)``, RGB. Stored read-only.
    transform : affine.Affine
        Pixel (col, row) → world (x, y) in ``crs``. North-up for chips made by
        :meth:`zebra_gis.imagery.geotiff.GeoTiffSource.read_chip` and the other sources'
        ``read_chip`` (``b == d == 0``, ``e < 0``).
    crs : pyproj.CRS
        A projected, metric CRS (a local UTM zone by default).
    gsd : float
        Ground sampling distance in metres per pixel.
    center : tuple of float
        Requested centre ``(x, y)`` in ``crs``.
    id : str
        Identifier, unique within a run (e.g. ``"i12"`` for intersection 12).
    source : str
        Where the pixels came from (a path or URL template), for provenance.
    valid : numpy.ndarray or None
        Optional boolean ``(H, W)`` mask: ``True`` where the source had data.
    """

    image: np.ndarray
    transform: Affine
    crs: CRS
    gsd: float
    center: tuple[float, float]
    id: str = ""
    source: str = ""
    valid: np.ndarray | None = field(default=None)

    def __post_init__(self) -> None:
        img = np.asarray(self.image)
        if img.ndim != 3 or img.shape[2] != 3 or img.dtype != np.uint8:
            raise OptionError(f"Chip.image must be uint8 (H, W, 3); got {img.dtype} {img.shape}")
        img = img.copy() if img.flags.writeable and img.base is not None else img
        img.setflags(write=False)
        object.__setattr__(self, "image", img)
        if self.valid is not None:
            v = np.asarray(self.valid, dtype=bool)
            v.setflags(write=False)
            object.__setattr__(self, "valid", v)
        object.__setattr__(self, "crs", CRS.from_user_input(self.crs))

    @property
    def height(self) -> int:
        """Number of rows."""
        return int(self.image.shape[0])

    @property
    def width(self) -> int:
        """Number of columns."""
        return int(self.image.shape[1])

    @property
    def bounds(self) -> tuple[float, float, float, float]:
        """``(minx, miny, maxx, maxy)`` of the chip in its CRS."""
        xs, ys = self.pixel_to_world(
            np.array([0, self.width, self.width, 0], dtype=float),
            np.array([0, 0, self.height, self.height], dtype=float),
        )
        return float(np.min(xs)), float(np.min(ys)), float(np.max(xs)), float(np.max(ys))

    def pixel_to_world(self, col, row):
        """Map pixel coordinates (scalars or arrays) to world ``(x, y)`` exactly (affine)."""
        col = np.asarray(col, dtype=float)
        row = np.asarray(row, dtype=float)
        t = self.transform
        return t.a * col + t.b * row + t.c, t.d * col + t.e * row + t.f

    def world_to_pixel(self, x, y):
        """Map world coordinates (scalars or arrays) to pixel ``(col, row)`` exactly (affine)."""
        x = np.asarray(x, dtype=float)
        y = np.asarray(y, dtype=float)
        t = ~self.transform
        return t.a * x + t.b * y + t.c, t.d * x + t.e * y + t.f

    def __repr__(self) -> str:
        return (
            f"Chip(id={self.id!r}, size={self.width}x{self.height}, gsd={self.gsd:g} m, "
            f"crs={self.crs.to_string()}, center=({self.center[0]:.2f}, {self.center[1]:.2f}))"
        )
