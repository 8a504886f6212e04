"""Orthophotos delivered as many files: :class:`MosaicSource`, :func:`open_mosaic`.

National and municipal orthophotos usually come as a grid of GeoTIFF or JPEG 2000 tiles (1 or
2 km² each). :func:`open_mosaic` takes a folder, a glob pattern or a list of files, checks every
file (georeference, bands, pixel type) and joins the tiles of one CRS into one GDAL virtual raster
held in memory (what ``gdalbuildvrt -addalpha`` writes): a chip across a tile seam is read as from
one raster, so a crossing on a seam is seen whole. Each tile's own nodata, alpha or mask is
honoured, and where tiles overlap the one listed last wins (as in ``gdalbuildvrt``).

Tiles in several CRSs (a delivery across a UTM zone border) make one virtual raster per CRS; a
chip is then filled from them in turn, the finest first. Pixels within about a pixel of the line
where two CRSs meet can stay empty (``False`` in :attr:`~zebra_gis.imagery.chip.Chip.valid`).
"""

from __future__ import annotations

import glob
import logging
import math
import os
import uuid
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any, cast
from xml.sax.saxutils import escape, quoteattr

import numpy as np
from pyproj import CRS
from rasterio.io import MemoryFile
from shapely import STRtree
from shapely.geometry import Point, Polygon, box
from shapely.ops import unary_union

from zebra_gis.errors import ImageryError, InputFileNotFoundError, OptionError, ZebraGisError
from zebra_gis.geo import transformer
from zebra_gis.imagery.chip import Chip
from zebra_gis.imagery.geotiff import (
    GeoTiffSource,
    alpha_not_mask_share,
    chip_footprint,
    is_paletted,
    resampling_from,
    unused_alpha_band,
    with_crs_vrt,
)

__all__ = ["MosaicSource", "open_mosaic", "is_mosaic_spec", "mosaic_files", "imagery_files", "georeferenced_image",
           "RASTER_SUFFIXES"]

log = logging.getLogger(__name__)

#: File suffixes a folder's rasters are taken from (case-insensitive).
RASTER_SUFFIXES = (".tif", ".tiff", ".jp2", ".j2k", ".img", ".vrt")
#: Plain image suffixes taken only when a world file or an ``.aux.xml`` georeferences them.
_WORLD_IMAGE_SUFFIXES = {".jpg": (".jgw", ".jpgw", ".wld"), ".jpeg": (".jgw", ".jpegw", ".wld"),
                         ".png": (".pgw", ".pngw", ".wld")}
_GLOB_CHARS = "*?["
_EDGE_PTS = 16  # points per tile edge when a footprint changes CRS
_PIXEL_REL_TOL = 1e-6  # tiles whose pixel sizes differ by less are "the same resolution"
_GDAL_TYPES = {"uint8": "Byte", "uint16": "UInt16", "int16": "Int16", "uint32": "UInt32", "int32": "Int32",
               "float32": "Float32", "float64": "Float64"}


@dataclass(frozen=True)
class _Tile:
    path: str
    crs: CRS
    transform: Any
    width: int
    height: int
    bands: tuple[int, int, int]
    dtype: str
    pixel: float  # pixel width in CRS units
    synthetic: bool = False  # a zebra-gis synth render
    attribution: str | None = None  # its TIFFTAG_COPYRIGHT
    alpha: int | None = None  # an alpha band GDAL does not take as the mask (RGB + NIR + alpha, int16 / float)
    source: str | None = None  # what the virtual raster reads, when not ``path`` (an RGB view masked by it)
    gap_vrt_xml: str | None = None  # a VRT tile whose sources leave gaps: it with their mask (vrt_gap_mask)

    @property
    def bounds(self) -> tuple[float, float, float, float]:
        t = self.transform
        xs = (t.c, t.c + t.a * self.width)
        ys = (t.f, t.f + t.e * self.height)
        return min(xs), min(ys), max(xs), max(ys)


def georeferenced_image(p: Path) -> bool:
    """A JPEG/PNG with a world file or a PAM ``.aux.xml`` beside it.

    Parameters
    ----------
    p : pathlib.Path
        The image; its world file has ``.jgw`` / ``.jpgw`` (``.jpegw``), or ``.pgw`` / ``.pngw``,
        or ``.wld`` (lower or upper case) in place of its suffix, its PAM file is ``<name>.aux.xml``.

    Returns
    -------
    bool
        False for any other suffix.
    """
    world = _WORLD_IMAGE_SUFFIXES.get(p.suffix.lower())
    if world is None:
        return False
    if p.with_name(p.name + ".aux.xml").exists():
        return True
    return any(p.with_suffix(s).exists() or p.with_suffix(s.upper()).exists() for s in world)


def _is_raster_file(p: Path) -> bool:
    return p.is_file() and (p.suffix.lower() in RASTER_SUFFIXES or georeferenced_image(p))


def is_mosaic_spec(spec: Any) -> bool:
    """True when ``spec`` names several rasters: a folder holding raster files, a glob pattern
    (``tiles/*.tif``) or a list / tuple of paths.

    A folder laid out as XYZ tiles (``{z}/{x}/{y}.png``) is not a mosaic; see
    :func:`zebra_gis.imagery.xyz.is_tile_folder`.

    Parameters
    ----------
    spec : object
        An imagery argument: a path, a pattern, a list / tuple of paths, or anything else (False).
        A URL (``://``) or a GDAL ``/vsi...`` path is never a mosaic; an existing file whose name
        holds glob characters is one raster.

    Returns
    -------
    bool
    """
    if isinstance(spec, (list, tuple)):
        return True
    if not isinstance(spec, (str, os.PathLike)):
        return False
    s = os.fspath(spec)
    if "://" in s or s.startswith("/vsi"):
        return False
    p = Path(s)
    if p.is_dir():
        return True
    return not p.exists() and any(c in s for c in _GLOB_CHARS)


def mosaic_files(spec: str | os.PathLike | Sequence[str | os.PathLike]) -> list[Path]:
    """The raster files ``spec`` names, sorted by name (a folder's or a glob's) or as listed.

    A folder gives its files with a suffix in :data:`RASTER_SUFFIXES` (not its sub-folders), and
    JPEG / PNG images that a world file or an ``.aux.xml`` georeferences.

    Parameters
    ----------
    spec : path or sequence of path
        A folder, a glob pattern (``tiles/*.tif``) or a list / tuple of raster files.

    Returns
    -------
    list of pathlib.Path

    Raises
    ------
    InputFileNotFoundError
        A listed file, the folder or the glob's folder does not exist.
    ImageryError
        Nothing to read: an empty folder, a glob matching no raster, an empty list.
    """
    if isinstance(spec, (list, tuple)):
        files = [Path(p) for p in spec]
        for f in files:
            if not f.is_file():
                raise InputFileNotFoundError(f"imagery file {str(f)!r} does not exist; check the list of tiles")
        if not files:
            raise ImageryError("the list of imagery tiles is empty; pass at least one GeoTIFF")
        return files
    s = os.fspath(cast("str | os.PathLike", spec))  # (a list or tuple is handled above)
    p = Path(s)
    if p.is_dir():
        files = sorted(f for f in p.iterdir() if _is_raster_file(f))
        if not files:
            raise ImageryError(
                f"the folder {s!r} holds no raster tiles ({', '.join(RASTER_SUFFIXES)}, or JPEG/PNG with a "
                "world file); point --imagery at the folder of the orthophoto's tiles or at one file")
        return files
    parent = Path(s).parent
    if not any(c in str(parent) for c in _GLOB_CHARS) and not parent.is_dir():
        raise InputFileNotFoundError(f"the folder of the imagery pattern {s!r} does not exist; check the path")
    files = sorted(Path(f) for f in glob.glob(s) if _is_raster_file(Path(f)))
    if not files:
        raise ImageryError(f"the pattern {s!r} matches no raster file; check it (quote it in a shell: "
                           "--imagery 'tiles/*.tif')")
    return files


def _read_tile(path: Path) -> _Tile:
    """Check one tile as :class:`GeoTiffSource` does, and keep what the virtual raster needs."""
    src = GeoTiffSource(path)  # raises a clear error on a missing georeference or bands
    try:
        t = src.transform
        if t.b != 0 or t.d != 0:
            raise ImageryError(
                f"the tile {str(path)!r} is rotated (not north-up), which a mosaic cannot join; warp it "
                "first (gdalwarp in.tif out.tif) or pass it alone as --imagery")
        if t.a <= 0 or t.e >= 0:
            raise ImageryError(f"the tile {str(path)!r} has a flipped geotransform; warp it first "
                               "(gdalwarp in.tif out.tif)")
        if is_paletted(src.dataset):
            raise ImageryError(f"the tile {str(path)!r} is paletted (a colour table over indices), which a mosaic "
                               "cannot join; expand it (gdal_translate -expand rgb in.tif out.tif) or pass it alone "
                               "as --imagery")
        dtype = str(src.dataset.dtypes[0])
        if dtype not in _GDAL_TYPES:
            raise ImageryError(f"the tile {str(path)!r} has {dtype} pixels, which a mosaic cannot join; "
                               "convert it (gdal_translate -ot Byte -scale)")
        b = tuple(src._bands)
        gap_vrt_xml = src.gap_vrt_xml
        if gap_vrt_xml is None and alpha_not_mask_share(src.dataset, Path(src.name).name) is not None:
            # an NIR band marked alpha: the tile read through a VRT that marks it a data band (no mask)
            gap_vrt_xml = with_crs_vrt(src.dataset, src.crs, alpha_as_data=True)
        return _Tile(path=str(path.resolve()), crs=src.crs, transform=t, width=src.width, height=src.height,
                     bands=(b[0], b[1], b[2]), dtype=dtype, pixel=float(t.a), synthetic=src.synthetic,
                     attribution=src.attribution, alpha=unused_alpha_band(src.dataset), gap_vrt_xml=gap_vrt_xml)
    finally:
        src.close()


def _rgba_vrt_xml(t: _Tile) -> str:
    """A virtual raster of a tile whose alpha band GDAL does not take as its mask (RGB + NIR +
    alpha, or an alpha of a type GDAL's masks do not take: int16, float): its red, green and
    blue, with a mask (``mask,1``) that is 0 where the alpha is not positive or the tile's own
    mask (its nodata) is 0."""
    gtype = _GDAL_TYPES[t.dtype]
    tr = t.transform
    src = f'<SourceFilename relativeToVRT="0">{escape(t.path)}</SourceFilename>'
    parts = [f'<VRTDataset rasterXSize="{t.width}" rasterYSize="{t.height}">',
             f"<SRS>{escape(t.crs.to_wkt())}</SRS>",
             f"<GeoTransform>{tr.c!r}, {tr.a!r}, {tr.b!r}, {tr.f!r}, {tr.d!r}, {tr.e!r}</GeoTransform>"]
    for k, (band, interp) in enumerate(zip(t.bands, ("Red", "Green", "Blue"), strict=True)):
        parts.append(f'<VRTRasterBand dataType="{gtype}" band="{k + 1}"><ColorInterp>{interp}</ColorInterp>'
                     f"<SimpleSource>{src}<SourceBand>{band}</SourceBand></SimpleSource></VRTRasterBand>")
    # 255 where the alpha is positive (a lookup table: any pixel type), then the tile's mask
    # written over it where it is 0 (its NODATA 255 leaves the rest): both must say "data"
    parts.append(f'<MaskBand><VRTRasterBand dataType="Byte"><ComplexSource>{src}<SourceBand>{t.alpha}'
                 f"</SourceBand><LUT>0:0,1e-30:255</LUT></ComplexSource><ComplexSource>{src}"
                 "<SourceBand>mask,1</SourceBand><NODATA>255</NODATA></ComplexSource></VRTRasterBand></MaskBand>")
    parts.append("</VRTDataset>")
    return "".join(parts)


def _vrt_xml(tiles: Sequence[_Tile], *, resampling: str) -> str:
    """A virtual raster (RGB + alpha) of same-CRS tiles at the finest tile's pixel size."""
    px = min(t.pixel for t in tiles)
    py = min(-t.transform.e for t in tiles)
    x0 = min(t.bounds[0] for t in tiles)
    y1 = max(t.bounds[3] for t in tiles)
    w = int(math.ceil((max(t.bounds[2] for t in tiles) - x0) / px - 1e-6))
    h = int(math.ceil((y1 - min(t.bounds[1] for t in tiles)) / py - 1e-6))
    gtype = _GDAL_TYPES[tiles[0].dtype]

    def rect(t: _Tile) -> str:
        dx = (t.transform.c - x0) / px
        dy = (y1 - t.transform.f) / py
        return (f'<SrcRect xOff="0" yOff="0" xSize="{t.width}" ySize="{t.height}"/>'
                f'<DstRect xOff="{dx:.10g}" yOff="{dy:.10g}" xSize="{t.width * t.pixel / px:.10g}" '
                f'ySize="{t.height * -t.transform.e / py:.10g}"/>')

    def rs(t: _Tile) -> str:
        # a tile at the virtual raster's pixel size takes the read's own resampling (average when a
        # chip is decimated, as from a single file); a coarser one is upsampled with ``resampling``
        same = abs(t.pixel - px) <= px * _PIXEL_REL_TOL and abs(-t.transform.e - py) <= py * _PIXEL_REL_TOL
        return "" if same else f" resampling={quoteattr(resampling)}"

    parts = [f'<VRTDataset rasterXSize="{w}" rasterYSize="{h}">',
             f"<SRS>{escape(tiles[0].crs.to_wkt())}</SRS>",
             f"<GeoTransform>{x0!r}, {px!r}, 0, {y1!r}, 0, {-py!r}</GeoTransform>"]
    for k, interp in enumerate(("Red", "Green", "Blue")):
        parts.append(f'<VRTRasterBand dataType="{gtype}" band="{k + 1}"><ColorInterp>{interp}</ColorInterp>')
        for t in tiles:
            parts.append(f"<ComplexSource{rs(t)}><SourceFilename relativeToVRT=\"0\">{escape(t.source or t.path)}"
                         f"</SourceFilename><SourceBand>{t.bands[k]}</SourceBand>{rect(t)}<UseMaskBand>true</UseMaskBand>"
                         "</ComplexSource>")
        parts.append("</VRTRasterBand>")
    parts.append('<VRTRasterBand dataType="Byte" band="4"><ColorInterp>Alpha</ColorInterp>')
    for t in tiles:  # the tile's mask (its nodata, alpha or all valid); 0 never overwrites
        parts.append(f"<ComplexSource{rs(t)}><SourceFilename relativeToVRT=\"0\">{escape(t.source or t.path)}"
                     f"</SourceFilename><SourceBand>mask,1</SourceBand>{rect(t)}<NODATA>0</NODATA></ComplexSource>")
    parts.append("</VRTRasterBand></VRTDataset>")
    return "".join(parts)


def _footprint(t: _Tile) -> Polygon:
    return box(*t.bounds)


class MosaicSource:
    """An :class:`~zebra_gis.imagery.source.ImagerySource` over many georeferenced rasters.

    Use :func:`open_mosaic` (or :func:`zebra_gis.imagery.geotiff.open_imagery` with a folder, a
    glob pattern or a list) to make one. Not thread-safe: open one per thread.

    Parameters
    ----------
    files : sequence of path
        The tiles, north-up, of one pixel type; where they overlap the one listed last wins.
    name : str, optional
        Provenance of the mosaic (the folder or the pattern); default: the first file's folder.
    resampling : str or rasterio.enums.Resampling
        Resampling of the chips (and of tiles coarser than the finest of their CRS).

    Attributes
    ----------
    crs : pyproj.CRS
        The CRS of most tiles; :attr:`bounds` are in it.
    tiles : list of str
        The tiles' paths.
    crs_groups : int
        The number of CRSs (one virtual raster each).
    """

    def __init__(self, files: Sequence[str | os.PathLike], *, name: str | None = None,
                 resampling: Any = "bilinear"):
        rs = resampling_from(resampling)
        paths = [Path(f) for f in files]
        if not paths:
            raise ImageryError("the list of imagery tiles is empty; pass at least one GeoTIFF")
        tiles = [_read_tile(p) for p in paths]
        dtypes = sorted({t.dtype for t in tiles})
        if len(dtypes) > 1:
            a = next(t for t in tiles if t.dtype == dtypes[0])
            b = next(t for t in tiles if t.dtype == dtypes[1])
            raise ImageryError(f"the tiles mix pixel types ({Path(a.path).name}: {a.dtype}, "
                               f"{Path(b.path).name}: {b.dtype}); convert them to one (gdal_translate -ot Byte)")
        self.name = name if name is not None else str(paths[0].parent)
        self.tiles = [t.path for t in tiles]
        self._tiles = tiles
        groups: dict[str, list[_Tile]] = {}
        for t in tiles:
            groups.setdefault(t.crs.to_wkt(), []).append(t)
        self._memfiles: list[MemoryFile] = []
        self._tile_memfiles: list[MemoryFile] = []  # masked RGB views of tiles with an alpha GDAL does not use
        self._sources: list[GeoTiffSource] = []
        self._groups: list[list[_Tile]] = []
        try:
            for g in groups.values():
                for k, t in enumerate(g):
                    if t.alpha is not None:  # else its transparent pixels would cover the tiles below
                        mem = MemoryFile(_rgba_vrt_xml(t).encode("utf-8"),
                                         filename=f"zebra_tile_{uuid.uuid4().hex[:8]}.vrt")
                        self._tile_memfiles.append(mem)
                        g[k] = replace(t, source=mem.name, bands=(1, 2, 3))
                    elif t.gap_vrt_xml is not None:  # else its gaps (read as 0, valid) would cover the tiles below
                        mem = MemoryFile(t.gap_vrt_xml.encode("utf-8"), filename=f"zebra_tile_{uuid.uuid4().hex[:8]}.vrt")
                        self._tile_memfiles.append(mem)
                        g[k] = replace(t, source=mem.name)
            built = []
            for g in groups.values():
                xml = _vrt_xml(g, resampling=rs.name)
                mem = MemoryFile(xml.encode("utf-8"), filename=f"zebra_mosaic_{uuid.uuid4().hex[:8]}.vrt")
                self._memfiles.append(mem)  # (closed by close() if a later group fails)
                src = GeoTiffSource(mem.name, resampling=rs)
                src.name = self.name  # messages (a stretch, a read error) name the mosaic, not /vsimem
                self._sources.append(src)
                built.append((mem, src, g))
            # the finest first by ground size: pixel sizes in CRS units ranked a 0.4 m tile in degrees
            # (4e-6) before a 0.1 m UTM one, and 0.3 m before 0.328 US feet (0.1 m)
            built.sort(key=lambda b: (self._group_gsd_m(b[1]), -len(b[2])))
            self._memfiles = [mem for mem, _, _ in built]
            self._sources = [src for _, src, _ in built]
            self._groups = [g for _, _, g in built]
        except Exception:
            self.close()
            raise
        pixels = sorted(t.pixel for t in tiles if t.crs == self._sources[0].crs)
        if pixels[-1] > pixels[0] * (1 + _PIXEL_REL_TOL) * 1.5:
            log.warning("the tiles of %s have pixel sizes from %g to %g; the mosaic is read at the finest",
                        self.name, pixels[0], pixels[-1])
        main = max(range(len(self._groups)), key=lambda k: len(self._groups[k]))
        self.crs: CRS = self._sources[main].crs
        self.bounds: tuple[float, float, float, float] = self._sources[main].bounds
        self.crs_groups = len(self._groups)
        #: some tile is a zebra-gis synth render (not a picture of the ground)
        self.synthetic = any(t.synthetic for t in tiles)
        #: the first CRS's missing datum-shift grid (see :attr:`GeoTiffSource.datum_note`), or None
        self.datum_note = next((src.datum_note for src in self._sources if src.datum_note), None)
        #: the tiles' copyright lines (``TIFFTAG_COPYRIGHT``), each once
        self.attribution = "; ".join(dict.fromkeys(t.attribution for t in tiles if t.attribution)) or None
        self._in_crs: dict[str, tuple[Any, STRtree, list[tuple[int, int]]]] = {}
        log.info("mosaic %s: %d tiles, %d CRS(s), %s", self.name, len(tiles), self.crs_groups,
                 ", ".join(f"{len(g)} in {g[0].crs.to_string()}" for g in self._groups))

    @staticmethod
    def _group_gsd_m(src: GeoTiffSource) -> float:
        """Ground pixel size (m) of one CRS's virtual raster; infinite (last) when it cannot be
        measured (a CRS without a transformation to degrees)."""
        try:
            return float(src.native_gsd_m())
        except ZebraGisError:  # no ground size: after every group that has one (CRS units are no metres)
            return math.inf

    # -- metadata -------------------------------------------------------------------------------
    def bounds_lonlat(self) -> tuple[float, float, float, float]:
        """``(W, S, E, N)`` in degrees: the union of the tiles' extents."""
        bb = np.array([s.bounds_lonlat() for s in self._sources])
        return float(bb[:, 0].min()), float(bb[:, 1].min()), float(bb[:, 2].max()), float(bb[:, 3].max())

    def native_gsd_m(self) -> float:
        """The finest pixel size in metres of the tiles' virtual rasters (see
        :meth:`GeoTiffSource.native_gsd_m`)."""
        return min(s.native_gsd_m() for s in self._sources)

    @property
    def overview_factors(self) -> list[int]:
        """Overviews are the tiles' own (GDAL reads them through the virtual raster)."""
        return []

    # -- footprints ------------------------------------------------------------------------------
    def _tiles_in(self, crs: Any) -> tuple[Any, STRtree, list[tuple[int, int]]]:
        """Every tile's footprint in ``crs`` (densified), their union and an index; cached per CRS."""
        dst = CRS.from_user_input(crs)
        key = dst.to_wkt()
        if key not in self._in_crs:
            polys, ids = [], []
            for gi, g in enumerate(self._groups):
                tr = None if g[0].crs == dst else transformer(g[0].crs, dst)
                for ti, t in enumerate(g):
                    poly = _footprint(t)
                    if tr is not None:
                        x0, y0, x1, y1 = t.bounds
                        s = np.linspace(0.0, 1.0, _EDGE_PTS, endpoint=False)
                        xs = np.concatenate([x0 + (x1 - x0) * s, np.full_like(s, x1),
                                             x1 - (x1 - x0) * s, np.full_like(s, x0)])
                        ys = np.concatenate([np.full_like(s, y0), y0 + (y1 - y0) * s,
                                             np.full_like(s, y1), y1 - (y1 - y0) * s])
                        tx, ty = tr.transform(xs, ys)
                        if not (np.all(np.isfinite(tx)) and np.all(np.isfinite(ty))):
                            continue
                        poly = Polygon(np.column_stack([tx, ty])).buffer(0)
                    polys.append(poly)
                    ids.append((gi, ti))
            self._in_crs[key] = (unary_union(polys), STRtree(polys), ids)
        return self._in_crs[key]

    def coverage_fraction(self, center: tuple[float, float], size_m: float, crs: Any) -> float:
        """Fraction (0..1) of the chip footprint inside the tiles (ignores nodata within them)."""
        xs, ys = chip_footprint(center, size_m)
        chip = Polygon(np.column_stack([xs, ys]))
        if chip.area <= 0:
            return 0.0
        union, _, _ = self._tiles_in(crs)
        return float(min(1.0, union.intersection(chip).area / chip.area))

    def covers(self, center: tuple[float, float], size_m: float, crs: Any) -> bool:
        """True when the chip footprint lies (to 1e-6) wholly inside the tiles."""
        return self.coverage_fraction(center, size_m, crs) >= 1.0 - 1e-6

    def tile_at(self, x: float, y: float, crs: Any) -> str | None:
        """The path of the tile holding the point ``(x, y)`` of ``crs`` (the last listed where
        tiles overlap), or None outside every tile."""
        _, tree, ids = self._tiles_in(crs)
        hits = [ids[i] for i in tree.query(Point(x, y), predicate="intersects")]
        if not hits:
            return None
        order = {t.path: k for k, t in enumerate(self._tiles)}
        paths = [self._groups[g][t].path for g, t in hits]
        return max(paths, key=order.__getitem__)

    # -- pixels -----------------------------------------------------------------------------------
    def read_chip(self, center: tuple[float, float], *, size_m: float, gsd: float, crs: Any, id: str = "",
                  resampling: Any = None) -> Chip:
        """Cut a square north-up chip in the metric ``crs`` centred on ``center``, across tiles.

        As :meth:`GeoTiffSource.read_chip`; pixels outside every tile (or nodata in them) are 0
        and ``False`` in :attr:`Chip.valid`. :attr:`Chip.source` is the tile holding the chip's
        centre (the mosaic's name when the centre lies outside every tile).
        """
        _, tree, ids = self._tiles_in(crs)
        xs, ys = chip_footprint(center, size_m)
        hit_groups = sorted({ids[i][0] for i in tree.query(Polygon(np.column_stack([xs, ys])),
                                                            predicate="intersects")})
        chip: Chip | None = None
        for gi in hit_groups or [0]:
            part = self._sources[gi].read_chip(center, size_m=size_m, gsd=gsd, crs=crs, id=id,
                                               resampling=resampling)
            if chip is None:
                chip = part
            else:
                assert part.valid is not None and chip.valid is not None  # GeoTiffSource chips carry one
                take = part.valid & ~chip.valid
                if take.any():
                    image = chip.image.copy()
                    image[take] = part.image[take]
                    chip = replace(chip, image=image, valid=chip.valid | take)
            assert chip.valid is not None  # (as above)
            if chip.valid.all():
                break
        assert chip is not None
        tile = self.tile_at(float(center[0]), float(center[1]), crs)
        return replace(chip, source=tile if tile is not None else self.name)

    # -- lifecycle --------------------------------------------------------------------------------
    def close(self) -> None:
        """Close the virtual rasters."""
        for s in self._sources:
            s.close()
        for m in (*self._memfiles, *self._tile_memfiles):
            m.close()
        self._sources, self._memfiles, self._tile_memfiles = [], [], []

    def __enter__(self) -> MosaicSource:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def __repr__(self) -> str:
        return f"MosaicSource({self.name!r}, {len(self.tiles)} tiles, {self.crs_groups} CRS)"


def imagery_files(spec: Any) -> list[str]:
    """The files an imagery argument reads, for refusing to write an output over one of them: a
    mosaic's tiles (none when the spec lists no raster: that is reported when it is opened), else
    the spec itself (a raster path, or a URL, which names no file).

    Parameters
    ----------
    spec : object
        The imagery argument (see :func:`is_mosaic_spec`); None gives no file.

    Returns
    -------
    list of str
    """
    if spec is None:
        return []
    if is_mosaic_spec(spec):
        try:
            return [str(p) for p in mosaic_files(spec)]
        except ZebraGisError:
            return []
    return [os.fspath(spec)] if isinstance(spec, (str, os.PathLike)) else []


def open_mosaic(spec: str | os.PathLike | Iterable[str | os.PathLike], *,
                resampling: Any = "bilinear") -> MosaicSource:
    """Open the rasters of a folder, a glob pattern or a list as one :class:`MosaicSource`.

    Parameters
    ----------
    spec : str, Path or list of paths
        A folder of tiles (its :data:`RASTER_SUFFIXES` files, and JPEG/PNG with world files), a glob
        pattern (``"ortho/*.tif"``) or the tiles' paths.
    resampling : str or Resampling
        Warp resampling for chips.

    Raises
    ------
    InputFileNotFoundError, ImageryError, NoGeoreferenceError
        A missing path, nothing to read, a tile without georeference, rotated tiles, mixed pixel types.
    OptionError
        ``spec`` of another type.
    """
    if isinstance(spec, (str, os.PathLike)):
        name = os.fspath(spec)
        files = mosaic_files(spec)
    elif isinstance(spec, Iterable):
        items = list(spec)
        files = mosaic_files(items)
        name = str(Path(items[0]).parent)
    else:
        raise OptionError(f"imagery tiles must be a folder, a glob pattern or a list of paths, got {type(spec).__name__}")
    return MosaicSource(files, name=name, resampling=resampling)
