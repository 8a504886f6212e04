"""Imagery in the forms providers deliver it, made from the sample ortho in ``tmp_path``.

A VRT mosaic that ``gdalbuildvrt`` writes of tiles without nodata or alpha declares no nodata:
where no tile lies GDAL reads 0 and called it valid, so chips there were black imagery to the
detector and ``chips_no_imagery`` said nothing. zebra_gis now masks the parts no source covers.
"""

from __future__ import annotations

import logging
from pathlib import Path
from xml.sax.saxutils import escape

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


def test_the_pipeline_reads_a_vrt_gap_as_no_imagery(tmp_path):
    """The pipeline on a ``gdalbuildvrt``-style VRT of two tiles with a 30 m gap between them (a
    part of the sample with several crossings) gives the chips and OSM crossing statuses that the
    same tiles given as a list (the folder mosaic, which masks the gap) give: the OSM crossings in
    the gap are ``not_imaged``. Before, the gap was black imagery: fewer chips without imagery and
    those crossings ``not_seen`` (12 chips processed whole, 15 ``not_seen`` for 10)."""
    from rasterio.warp import transform_bounds
    from rasterio.windows import from_bounds

    from zebra_gis.pipeline import detect_crossings

    bbox = (2.3622, 48.8609, 2.3649, 48.8623)  # as in test_alpha_band / test_pipeline
    osm = ROOT / "sample_data" / "paris_sample.osm.bz2"
    with rasterio.open(ORTHO) as src:
        win = from_bounds(*transform_bounds(4326, src.crs, *bbox), transform=src.transform)
        win = Window(int(win.col_off) - 300, int(win.row_off) - 300, int(win.width) + 600, int(win.height) + 600)
        data, t0, crs = src.read(window=win), src.window_transform(win), src.crs
    h, w = data.shape[1:]
    half, gap = w // 2 - 150, 300
    folder = tmp_path / "t"
    folder.mkdir()
    parts = {"west": (0, half), "east": (half + gap, w)}
    for name, (c0, c1) in parts.items():
        with rasterio.open(folder / f"{name}.tif", "w", driver="GTiff", width=c1 - c0, height=h, count=3,
                           dtype="uint8", crs=crs, transform=t0 * Affine.translation(c0, 0), photometric="RGB",
                           compress="deflate") as dst:
            dst.write(data[:, :, c0:c1])
    bands = "".join(
        f'<VRTRasterBand dataType="Byte" band="{k}"><ColorInterp>{ci}</ColorInterp>' + "".join(
            f'<SimpleSource><SourceFilename relativeToVRT="1">{n}.tif</SourceFilename><SourceBand>{k}</SourceBand>'
            f'<SrcRect xOff="0" yOff="0" xSize="{c1 - c0}" ySize="{h}"/>'
            f'<DstRect xOff="{c0}" yOff="0" xSize="{c1 - c0}" ySize="{h}"/></SimpleSource>'
            for n, (c0, c1) in parts.items()) + "</VRTRasterBand>"
        for k, ci in enumerate(("Red", "Green", "Blue"), start=1))
    gt = ", ".join(repr(v) for v in (t0.c, t0.a, t0.b, t0.f, t0.d, t0.e))
    vrt = folder / "mosaic.vrt"
    vrt.write_text(f'<VRTDataset rasterXSize="{w}" rasterYSize="{h}"><SRS>{crs.to_wkt()}</SRS>'
                   f"<GeoTransform>{gt}</GeoTransform>{bands}</VRTDataset>")
    rv = detect_crossings(osm=osm, imagery=vrt, mode="corridors", bbox=bbox, crs=None)
    rm = detect_crossings(osm=osm, imagery=[folder / "west.tif", folder / "east.tif"], mode="corridors",
                          bbox=bbox, crs=None)
    chips_v = rv.layers["chips"]["status"].value_counts().to_dict()
    chips_m = rm.layers["chips"]["status"].value_counts().to_dict()
    osm_v = rv.layers["osm_crossings"]["status"].value_counts().to_dict()
    osm_m = rm.layers["osm_crossings"]["status"].value_counts().to_dict()
    assert chips_v == chips_m and osm_v == osm_m
    # before: {"processed": 12}, and 15 not_seen (5 of them in the gap) for 10
    assert chips_v.get("partial") == 6 and osm_v.get("not_seen") == 10 and osm_v.get("not_imaged") == 166
    assert len(rv.layers["crossings"]) == len(rm.layers["crossings"])


def test_a_gappy_vrt_in_a_folder_mosaic_reads_its_gaps_as_no_data(tmp_path):
    """``gdalbuildvrt`` writes its VRT beside the tiles, and ``--imagery`` names the folder: the
    mosaic read the VRT as a tile by its own mask (all valid), so the gap was black imagery again
    (valid 1.0 for 16 / 36), and a gappy VRT listed after a tile under its gap covered that tile
    with black (mean 0 there)."""
    from zebra_gis.imagery.geotiff import open_imagery

    folder = tmp_path / "t"
    vrt = _tiles_and_vrt(folder, layout={"a": (0, 0), "b": (TILE + 200, 0)}, size=(2 * TILE + 200, TILE))
    with open_imagery(folder) as src:  # a.tif, b.tif, mosaic.vrt
        x0, y1 = src.bounds[0], src.bounds[3]
        chip = src.read_chip((x0 + 50.0, y1 - 20.0), size_m=36.0, gsd=0.1, crs=src.crs)
        assert abs(chip.valid.mean() - 16 / 36) < 0.01
        assert not chip.valid[:, 85:275].any() and chip.valid[:, :75].all()
    # a tile under the VRT's gap (columns 200-600), listed first: the VRT's gap leaves it visible
    with rasterio.open(ORTHO) as s:
        data = s.read(window=Window(2200, 2000, TILE, TILE))
        t = s.transform * Affine.translation(2200, 2000)
        with rasterio.open(tmp_path / "g.tif", "w", driver="GTiff", width=TILE, height=TILE, count=3, dtype="uint8",
                           crs=s.crs, transform=t, photometric="RGB") as dst:
            dst.write(data)
    with open_imagery([tmp_path / "g.tif", vrt]) as src, GeoTiffSource(tmp_path / "g.tif") as g:
        centre = (x0 + 40.0, y1 - 20.0)  # 25-55 m: a's pixels (the same as g's), then the gap over g
        chip = src.read_chip(centre, size_m=30.0, gsd=0.1, crs=src.crs)
        alone = g.read_chip(centre, size_m=30.0, gsd=0.1, crs=g.crs)
        assert bool(chip.valid.all()) and bool(alone.valid.all())
        assert chip.image[:, 160:].mean() > 60  # the gap's columns show g (they were 0)
        assert np.array_equal(chip.image, alone.image)


def test_a_tiles_nodata_collar_over_another_tile_stays_transparent_in_the_gap_mask(tmp_path):
    """``gdalbuildvrt -hidenodata`` of tiles with nodata collars (nodata 0, overlapping tiles, a gap
    to the third): the image shows tile a where b's collar lies over it (b's nodata is transparent,
    ``<NODATA>``), so the gap mask must too. b's mask (0 in its collar) covered a's: a 15 m chip
    over the overlap was all invalid (valid 0.0) for the 10 m of it that a images (0.667, as the
    same tiles given as a list read)."""
    from zebra_gis.imagery.geotiff import open_imagery

    folder = tmp_path / "o"
    folder.mkdir()
    cols = {"a": 0, "b": 300, "c": 900}
    with rasterio.open(ORTHO) as s:
        crs, t0 = s.crs, s.transform * Affine.translation(2000, 2000)
        for name, c in cols.items():
            d = s.read(window=Window(2000 + c, 2000, TILE, TILE))
            d[d == 0] = 1
            if name == "b":
                d[:, :, :150] = 0  # its collar: a's columns 300-450
            with rasterio.open(folder / f"{name}.tif", "w", driver="GTiff", width=TILE, height=TILE, count=3,
                               dtype="uint8", crs=crs, transform=t0 * Affine.translation(c, 0), photometric="RGB",
                               nodata=0) as dst:
                dst.write(d)
    bands = "".join(
        f'<VRTRasterBand dataType="Byte" band="{k}"><NoDataValue>0</NoDataValue><HideNoDataValue>1</HideNoDataValue>'
        f"<ColorInterp>{ci}</ColorInterp>" + "".join(
            f'<ComplexSource><SourceFilename relativeToVRT="1">{n}.tif</SourceFilename><SourceBand>{k}</SourceBand>'
            f'<SrcRect xOff="0" yOff="0" xSize="{TILE}" ySize="{TILE}"/>'
            f'<DstRect xOff="{c}" yOff="0" xSize="{TILE}" ySize="{TILE}"/><NODATA>0</NODATA></ComplexSource>'
            for n, c in cols.items()) + "</VRTRasterBand>"
        for k, ci in enumerate(("Red", "Green", "Blue"), start=1))
    gt = ", ".join(repr(v) for v in (t0.c, t0.a, t0.b, t0.f, t0.d, t0.e))
    vrt = folder / "hide.vrt"
    vrt.write_text(f'<VRTDataset rasterXSize="{900 + TILE}" rasterYSize="{TILE}"><SRS>{crs.to_wkt()}</SRS>'
                   f"<GeoTransform>{gt}</GeoTransform>{bands}</VRTDataset>")
    centre = (t0.c + 37.5, t0.f - 20.0)
    with GeoTiffSource(vrt) as src, open_imagery([folder / f"{n}.tif" for n in cols]) as tiles:
        assert src.gap_vrt_xml is not None  # 200 of 1300 columns have no source
        chip = src.read_chip(centre, size_m=15.0, gsd=0.1, crs=src.crs)
        listed = tiles.read_chip(centre, size_m=15.0, gsd=0.1, crs=src.crs)
        assert abs(chip.valid.mean() - 10 / 15) < 0.01
        assert bool(chip.valid[:, :95].all()) and not chip.valid[:, 105:].any()
        assert np.array_equal(chip.valid, listed.valid) and np.array_equal(chip.image, listed.image)


def test_a_vrt_of_a_gappy_vrt_reads_the_inner_gaps_as_no_data(tmp_path):
    """A VRT whose one source is the gappy VRT (``gdalbuildvrt all.vrt blocks/mosaic.vrt``): its
    own sources cover it, and the inner VRT's mask is all valid to GDAL, so the gap was black
    imagery (valid 1.0 for 16 / 36); now the inner VRT's gap mask is its source's mask."""
    from zebra_gis.imagery.geotiff import vrt_gap_mask

    inner = _tiles_and_vrt(tmp_path / "blocks", layout={"a": (0, 0), "b": (TILE + 200, 0)},
                           size=(2 * TILE + 200, TILE))
    w, h = 2 * TILE + 200, TILE
    with rasterio.open(inner) as ds:
        gt = ", ".join(repr(v) for v in (ds.transform.c, ds.transform.a, 0.0, ds.transform.f, 0.0, ds.transform.e))
        wkt = ds.crs.to_wkt()
    bands = "".join(
        f'<VRTRasterBand dataType="Byte" band="{k}"><ColorInterp>{ci}</ColorInterp><SimpleSource>'
        f'<SourceFilename relativeToVRT="1">blocks/mosaic.vrt</SourceFilename><SourceBand>{k}</SourceBand>'
        f'<SrcRect xOff="0" yOff="0" xSize="{w}" ySize="{h}"/><DstRect xOff="0" yOff="0" xSize="{w}" ySize="{h}"/>'
        "</SimpleSource></VRTRasterBand>" for k, ci in enumerate(("Red", "Green", "Blue"), start=1))
    outer = tmp_path / "all.vrt"
    outer.write_text(f'<VRTDataset rasterXSize="{w}" rasterYSize="{h}"><SRS>{wkt}</SRS>'
                     f"<GeoTransform>{gt}</GeoTransform>{bands}</VRTDataset>")
    with rasterio.open(outer) as ds:
        found = vrt_gap_mask(outer, ds)
    assert found is not None and abs(found[1] - 0.2) < 1e-9  # 200 of 1000 columns
    with GeoTiffSource(outer) as src:
        x0, y1 = src.transform.c, src.transform.f
        chip = src.read_chip((x0 + 50.0, y1 - 20.0), size_m=36.0, gsd=0.1, crs=src.crs)
        assert abs(chip.valid.mean() - 16 / 36) < 0.01
        assert not chip.valid[:, 85:275].any() and chip.valid[:, :75].all() and chip.valid[:, -75:].all()
        assert chip.image[chip.valid].mean() > 60


def test_a_vrt_with_a_source_kind_not_known_or_bands_laid_out_apart_gets_no_gap_mask(tmp_path):
    """The gap mask counts only the source elements it knows: a band holding another kind (a newer
    GDAL's ``ArraySource``, say) would have its area counted as gap and its imagery dropped; and a
    VRT whose bands' sources lie in different places (``gdalbuildvrt -separate`` of files of other
    extents) would give every band band 1's gaps. Either VRT is read as GDAL reads it (no mask)."""
    from zebra_gis.imagery.geotiff import vrt_gap_mask

    vrt = _tiles_and_vrt(tmp_path / "t", layout={"a": (0, 0), "b": (TILE + 200, 0)}, size=(2 * TILE + 200, TILE))
    with rasterio.open(vrt) as ds:
        assert abs(vrt_gap_mask(vrt, ds)[1] - 0.2) < 1e-9  # the plain case: 200 of 1000 columns masked
    text = vrt.read_text()
    # an unknown source element beside the known ones (GDAL 3.6 ignores it when opening)
    odd = tmp_path / "t" / "odd.vrt"
    odd.write_text(text.replace("</VRTRasterBand>", "<FutureSource/></VRTRasterBand>", 1))
    # band 3 reads only tile a: its sources lie elsewhere than band 1's
    head, sep, band3 = text.rpartition('<VRTRasterBand dataType="Byte" band="3">')
    first = band3.index("</SimpleSource>") + len("</SimpleSource>")
    apart = tmp_path / "t" / "apart.vrt"
    apart.write_text(head + sep + band3[:first] + band3[band3.index("</VRTRasterBand>"):])
    # a DstRect offset that is no number (GDAL reads xOff="abc" as 0 and opens the VRT): it was a raw
    # 'ValueError: could not convert string to float' from open_imagery
    nan_rect = tmp_path / "t" / "nan_rect.vrt"
    nan_rect.write_text(text.replace(f'<DstRect xOff="{TILE + 200}"', '<DstRect xOff="abc"'))
    for path in (odd, apart, nan_rect):
        with rasterio.open(path) as ds:
            assert vrt_gap_mask(path, ds) is None, path.name


def test_a_vrt_whose_source_files_are_missing_names_them(tmp_path, caplog):
    """A VRT of tiles one of which was deleted opened without a word, and each chip over the tile
    failed with 'Read failed: a corrupt or truncated file or tile' (detect on a gdalbuildvrt VRT of
    two tiles, one renamed away: a warning per chip, the file never named); with every tile gone
    'no chip could be read'. Now the missing files are named as the VRT opens."""
    import logging

    import pytest

    from zebra_gis.errors import ImageryError
    from zebra_gis.imagery.geotiff import open_imagery, vrt_missing_sources

    vrt = _tiles_and_vrt(tmp_path / "t", layout={"a": (0, 0), "b": (TILE + 200, 0)}, size=(2 * TILE + 200, TILE))
    assert vrt_missing_sources(vrt) == ([], 2)
    (tmp_path / "t" / "b.tif").rename(tmp_path / "b.tif")
    assert vrt_missing_sources(vrt) == (["b.tif"], 2)
    with caplog.at_level(logging.WARNING, logger="zebra_gis.imagery.geotiff"):
        src = open_imagery(vrt)
    assert "mosaic.vrt: 1 of its 2 source files do not exist (b.tif): chips over them cannot be read" in caplog.text
    src.close()
    (tmp_path / "t" / "a.tif").rename(tmp_path / "a.tif")
    with pytest.raises(ImageryError, match=r"mosaic.vrt: none of its 2 source file\(s\) exists \(a.tif, b.tif\); "
                                           r"restore them"):
        open_imagery(vrt)
    # a GDAL connection string names no file: not counted as missing
    conn = tmp_path / "t" / "conn.vrt"
    conn.write_text(vrt.read_text().replace(">a.tif<", '>GPKG:/data/o.gpkg:tiles<'))
    assert vrt_missing_sources(conn) == (["b.tif"], 1)


def _vrt_of(path: Path, inner: str, w: int, h: int, gt: str, wkt: str) -> Path:
    """A VRT of one source, the VRT ``inner`` (relative to ``path``), covering it whole."""
    bands = "".join(
        f'<VRTRasterBand dataType="Byte" band="{k}"><ColorInterp>{ci}</ColorInterp><SimpleSource>'
        f'<SourceFilename relativeToVRT="1">{inner}</SourceFilename><SourceBand>{k}</SourceBand>'
        f'<SrcRect xOff="0" yOff="0" xSize="{w}" ySize="{h}"/><DstRect xOff="0" yOff="0" xSize="{w}" ySize="{h}"/>'
        "</SimpleSource></VRTRasterBand>" for k, ci in enumerate(("Red", "Green", "Blue"), start=1))
    path.write_text(f'<VRTDataset rasterXSize="{w}" rasterYSize="{h}"><SRS>{wkt}</SRS>'
                    f"<GeoTransform>{gt}</GeoTransform>{bands}</VRTDataset>")
    return path


def test_a_vrt_of_a_vrt_of_a_gappy_vrt_three_levels_deep_reads_the_gap_as_no_data(tmp_path):
    """all.vrt -> mid.vrt -> blocks/mosaic.vrt (two tiles, a 200 px gap): the gap is found three
    levels down (the documented depth), 200 of 1000 columns, and a 36 m chip over it is 16 / 36 valid."""
    from zebra_gis.imagery.geotiff import vrt_gap_mask

    _tiles_and_vrt(tmp_path / "blocks", layout={"a": (0, 0), "b": (TILE + 200, 0)}, size=(2 * TILE + 200, TILE))
    w, h = 2 * TILE + 200, TILE
    with rasterio.open(tmp_path / "blocks" / "mosaic.vrt") as ds:
        gt = ", ".join(repr(v) for v in (ds.transform.c, ds.transform.a, 0.0, ds.transform.f, 0.0, ds.transform.e))
        wkt = ds.crs.to_wkt()
    _vrt_of(tmp_path / "mid.vrt", "blocks/mosaic.vrt", w, h, gt, wkt)
    outer = _vrt_of(tmp_path / "all.vrt", "mid.vrt", w, h, gt, wkt)
    with rasterio.open(outer) as ds:
        found = vrt_gap_mask(outer, ds)
    assert found is not None and abs(found[1] - 0.2) < 1e-9
    with GeoTiffSource(outer) as src:
        x0, y1 = src.transform.c, src.transform.f
        chip = src.read_chip((x0 + 50.0, y1 - 20.0), size_m=36.0, gsd=0.1, crs=src.crs)
        assert abs(chip.valid.mean() - 16 / 36) < 0.01 and not chip.valid[:, 85:275].any()



def test_a_vrt_of_a_vrt_url_source_is_not_missing_it(tmp_path):
    """GDAL's ``vrt://f.tif?bands=1`` (a source file with options) names a file that exists: it was
    counted missing and a readable VRT whose only source it is was an ImageryError ('none of its
    1 source file(s) exists (vrt://...)'); the code before vrt_missing_sources opened it."""
    from zebra_gis.imagery.geotiff import open_imagery, vrt_missing_sources

    ortho = ROOT / "sample_data" / "paris_sample_ortho.tif"
    with rasterio.open(ortho) as ds:
        t, wkt = ds.transform, ds.crs.to_wkt()
    bands = "".join(
        f'<VRTRasterBand dataType="Byte" band="{k}"><SimpleSource><SourceFilename relativeToVRT="0">'
        f"vrt://{ortho}?bands={k}</SourceFilename><SourceBand>1</SourceBand></SimpleSource></VRTRasterBand>"
        for k in (1, 2, 3))
    vrt = tmp_path / "url.vrt"
    vrt.write_text(f'<VRTDataset rasterXSize="300" rasterYSize="200"><SRS>{escape(wkt)}</SRS>'
                   f"<GeoTransform>{t.c}, {t.a}, 0, {t.f}, 0, {t.e}</GeoTransform>{bands}</VRTDataset>")
    assert vrt_missing_sources(vrt) == ([], 0)
    with open_imagery(vrt) as src:
        assert (src.width, src.height) == (300, 200)
    with rasterio.open(vrt) as ds, rasterio.open(ortho) as o:
        assert np.array_equal(ds.read(), o.read(window=((0, 200), (0, 300))))
