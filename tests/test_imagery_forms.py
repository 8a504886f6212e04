"""Imagery in the forms providers deliver it, made from the sample ortho in ``tmp_path``.

A VRT mosaic that ``gdalbuildvrt`` writes of tiles without nodata or alpha declares no nodata:
where no tile lies GDAL reads 0 and called it valid, so chips there were black imagery to the
detector and ``chips_no_imagery`` said nothing. zebra_gis now masks the parts no source covers.
"""

from __future__ import annotations

import logging
from pathlib import Path

import numpy as np
import rasterio
from affine import Affine
from rasterio.windows import Window

from zebra_gis.imagery.geotiff import GeoTiffSource, has_valid_pixels

ROOT = Path(__file__).resolve().parent.parent
ORTHO = ROOT / "sample_data" / "paris_sample_ortho.tif"
TILE = 400  # px, 40 m at 0.1 m/px


def _tiles_and_vrt(folder: Path, *, layout: dict[str, tuple[int, int]], size: tuple[int, int]) -> Path:
    """Tiles ``TILE`` px square cut from the sample ortho at ``layout`` (name -> (col, row) pixel
    offsets in the mosaic) and the VRT ``gdalbuildvrt`` writes of them (relative paths, no
    nodata), ``size`` = (width, height) in px."""
    folder.mkdir()
    with rasterio.open(ORTHO) as src:
        crs, t0 = src.crs, src.transform * Affine.translation(2000, 2000)
        sources = []
        for name, (col, row) in layout.items():
            data = src.read(window=Window(2000 + col, 2000 + row, TILE, TILE))
            with rasterio.open(folder / f"{name}.tif", "w", driver="GTiff", width=TILE, height=TILE, count=3,
                               dtype="uint8", crs=crs, transform=t0 * Affine.translation(col, row),
                               photometric="RGB", compress="deflate") as dst:
                dst.write(data)
            sources.append((name, col, row))
    w, h = size
    bands = []
    for k, ci in enumerate(("Red", "Green", "Blue"), start=1):
        srcs = "".join(
            f'<SimpleSource><SourceFilename relativeToVRT="1">{n}.tif</SourceFilename><SourceBand>{k}</SourceBand>'
            f'<SrcRect xOff="0" yOff="0" xSize="{TILE}" ySize="{TILE}"/>'
            f'<DstRect xOff="{c}" yOff="{r}" xSize="{TILE}" ySize="{TILE}"/></SimpleSource>' for n, c, r in sources)
        bands.append(f'<VRTRasterBand dataType="Byte" band="{k}"><ColorInterp>{ci}</ColorInterp>{srcs}'
                     "</VRTRasterBand>")
    gt = ", ".join(repr(v) for v in (t0.c, t0.a, t0.b, t0.f, t0.d, t0.e))
    vrt = folder / "mosaic.vrt"
    vrt.write_text(f'<VRTDataset rasterXSize="{w}" rasterYSize="{h}"><SRS>{crs.to_wkt()}</SRS>'
                   f"<GeoTransform>{gt}</GeoTransform>{''.join(bands)}</VRTDataset>")
    return vrt


def test_vrt_gaps_are_no_data(tmp_path, caplog):
    """Two tiles side by side with a 200 px (20 m) gap between them: a 36 m chip centred on the
    gap has 20 / 36 of its width (its columns 80-280) without a source; it was read whole (all
    valid, the gap black)."""
    vrt = _tiles_and_vrt(tmp_path / "t", layout={"a": (0, 0), "b": (TILE + 200, 0)}, size=(2 * TILE + 200, TILE))
    with rasterio.open(vrt) as ds:  # what GDAL itself says: every pixel valid
        assert bool(ds.dataset_mask().all())
    caplog.set_level(logging.WARNING)
    with GeoTiffSource(vrt) as src:
        x0, y1 = src.transform.c, src.transform.f
        chip = src.read_chip((x0 + 50.0, y1 - 20.0), size_m=36.0, gsd=0.1, crs=src.crs)
        assert abs(chip.valid.mean() - 16 / 36) < 0.01  # the gap (20 m of 36) is not valid
        assert not chip.valid[:, 85:275].any() and chip.valid[:, :75].all() and chip.valid[:, -75:].all()
        inside = chip.image[chip.valid]
        assert inside.mean() > 60  # the imagery itself is read as before (not blanked)
        # a chip all in the gap has no valid pixel (it had 360 x 360)
        assert src.read_chip((x0 + 50.0, y1 - 20.0), size_m=10.0, gsd=0.1, crs=src.crs).valid.sum() == 0
        assert has_valid_pixels(src.dataset)
    assert "mosaic.vrt: 20.0 % of its extent has no source raster" in caplog.text


def test_vrt_without_gaps_is_opened_as_it_is(tmp_path):
    """Tiles that cover the VRT: no mask is added, the VRT is read directly, every pixel valid."""
    from zebra_gis.imagery.geotiff import vrt_gap_mask

    vrt = _tiles_and_vrt(tmp_path / "t", layout={"a": (0, 0), "b": (TILE, 0)}, size=(2 * TILE, TILE))
    with rasterio.open(vrt) as ds:
        assert vrt_gap_mask(vrt, ds) is None
    with GeoTiffSource(vrt) as src:
        assert Path(src.dataset.name) == vrt
        chip = src.read_chip((src.transform.c + 40.0, src.transform.f - 20.0), size_m=36.0, gsd=0.1, crs=src.crs)
        assert bool(chip.valid.all())


def test_vrt_gap_share_and_tile_masks(tmp_path):
    """A 2 x 2 layout with one tile missing: a quarter of the extent is a gap; the mask is the
    tiles' own masks (255) elsewhere."""
    from zebra_gis.imagery.geotiff import vrt_gap_mask

    vrt = _tiles_and_vrt(tmp_path / "t", layout={"a": (0, 0), "b": (TILE, 0), "c": (0, TILE)},
                         size=(2 * TILE, 2 * TILE))
    with rasterio.open(vrt) as ds:
        found = vrt_gap_mask(vrt, ds)
    assert found is not None and abs(found[1] - 0.25) < 1e-9
    with GeoTiffSource(vrt) as src:
        m = src.dataset.dataset_mask()
        assert m.shape == (2 * TILE, 2 * TILE)
        assert int((m[TILE:, TILE:] == 0).sum()) == TILE * TILE and bool((m[:TILE] == 255).all())
        assert np.array_equal(src.dataset.read(1, window=Window(0, 0, TILE, TILE)),
                              rasterio.open(tmp_path / "t" / "a.tif").read(1))
