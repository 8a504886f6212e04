"""Bad imagery input: tile services that never deliver, bad tile templates, truncated images,
Web-Mercator / geographic / rotated GeoTIFFs in ``detect-image``.

Real components only: GeoTIFFs cropped from the sample orthophoto (0.1 m/px, EPSG:32631) and
written with rasterio under ``tmp_path``, a loopback tile server (``tests/tileserver.py``), the
shipped models, the ``zebra-gis`` CLI through click's runner.
"""

from __future__ import annotations

import io
import logging
import math
import re
from pathlib import Path

import cv2
import mercantile
import numpy as np
import pytest
import rasterio
import rasterio.warp
from affine import Affine
from click.testing import CliRunner
from rasterio.enums import Resampling
from rasterio.windows import Window
from tileserver import TileServer

from zebra_gis.cli import main
from zebra_gis.detect import detect_image, read_image
from zebra_gis.errors import (
    CorruptFileError,
    ImageryError,
    InputFileNotFoundError,
    OptionError,
    ServiceError,
    ZebraGisError,
)
from zebra_gis.imagery.geotiff import GeoTiffSource, open_imagery
from zebra_gis.imagery.xyz import XYZSource, template_problem

SAMPLE = Path(__file__).resolve().parents[1] / "sample_data"
ORTHO = SAMPLE / "paris_sample_ortho.tif"
OSM = SAMPLE / "paris_sample.osm.bz2"
BBOX = "2.3580,48.8620,2.3590,48.8626"  # one intersection chip of the sample
UTM = "EPSG:32631"
CX, CY = 453_000.0, 5_412_400.0  # inside the sample orthophoto (UTM 31N, lat ~48.86)
N = 384  # crop side (px)


# --------------------------------------------------------------------------------------------
# fixtures


@pytest.fixture(scope="module")
def rasters(tmp_path_factory) -> dict[str, Path]:
    """A 38.4 m crop of the sample (UTM), the same warped to EPSG:3857 and EPSG:4326, rotated, truncated."""
    d = tmp_path_factory.mktemp("errors_imagery")
    with rasterio.open(ORTHO) as ds:
        c, r = ~ds.transform @ (CX, CY)
        win = Window(int(c) - N // 2, int(r) - N // 2, N, N)
        arr = ds.read(window=win)
        t = ds.window_transform(win)
    prof = dict(driver="GTiff", count=3, dtype="uint8")
    out = {"utm": d / "utm.tif", "rot": d / "rot.tif"}
    with rasterio.open(out["utm"], "w", width=N, height=N, crs=UTM, transform=t, **prof) as dst:
        dst.write(arr)
    with rasterio.open(out["rot"], "w", width=N, height=N, crs=UTM, transform=t @ Affine.rotation(20), **prof) as dst:
        dst.write(arr)
    bounds = rasterio.transform.array_bounds(N, N, t)
    for key, crs in (("3857", "EPSG:3857"), ("4326", "EPSG:4326")):
        tt, w, h = rasterio.warp.calculate_default_transform(UTM, crs, N, N, *bounds)
        dst_arr = np.zeros((3, h, w), np.uint8)
        rasterio.warp.reproject(arr, dst_arr, src_transform=t, src_crs=UTM, dst_transform=tt, dst_crs=crs,
                                resampling=Resampling.bilinear)
        out[key] = d / f"{key}.tif"
        with rasterio.open(out[key], "w", width=w, height=h, crs=crs, transform=tt, **prof) as dst:
            dst.write(dst_arr)
    # EPSG:4326 with pixels square on the ground: 0.1 m in latitude, 0.1 m / cos(lat) in longitude
    lon0, lat0 = rasterio.warp.transform(UTM, "EPSG:4326", [CX], [CY])
    dlat = 0.1 / 111_200.0
    t_sq = Affine(dlat / math.cos(math.radians(lat0[0])), 0, lon0[0], 0, -dlat, lat0[0])
    out["4326sq"] = d / "4326sq.tif"
    with rasterio.open(out["4326sq"], "w", width=64, height=64, crs="EPSG:4326", transform=t_sq, **prof) as dst:
        dst.write(arr[:, :64, :64])
    # a GeoTIFF whose pixel data is cut off (strips beyond the end of the file)
    out["cut_tif"] = d / "cut.tif"
    with rasterio.open(out["cut_tif"], "w", width=N, height=N, crs=UTM, transform=t, **prof) as dst:
        dst.write(arr)
    data = out["cut_tif"].read_bytes()
    out["cut_tif"].write_bytes(data[: len(data) // 2])
    out["rgb"] = arr.transpose(1, 2, 0)
    return out


def _plain_tile(seed: int = 0) -> bytes:
    rng = np.random.default_rng(seed)
    ok, buf = cv2.imencode(".png", rng.integers(0, 255, (256, 256, 3), dtype=np.uint8))
    assert ok
    return buf.tobytes()


def _tile_paths(src: XYZSource, center, size_m: float) -> list[str]:
    _, tiles = src.plan_chip(center, size_m=size_m, gsd=0.1, crs=UTM)
    return [f"/tiles/{t.z}/{t.x}/{t.y}.png" for t in tiles]


def _xyz(server: TileServer, tmp_path: Path, **kw) -> XYZSource:
    opts = dict(cache_dir=tmp_path / "cache", max_zoom=20, timeout_s=2.0, retries=1, backoff_s=0.01)
    opts.update(kw)
    return XYZSource(server.template, **opts)


# --------------------------------------------------------------------------------------------
# 1. tile services that never deliver


def test_html_body_on_first_contact_is_a_service_error_naming_url_and_content(tmp_path):
    with TileServer(tmp_path / "none") as srv:
        src = _xyz(srv, tmp_path)
        paths = _tile_paths(src, (CX, CY), 20.0)
        for p in paths:
            srv.route(p, "<html>quota exceeded</html>", content_type="text/html")
        with src, pytest.raises(ServiceError) as ei:
            src.read_chip((CX, CY), size_m=20.0, gsd=0.1, crs=UTM)
        assert src.stats["not_image"] == len(paths) and src.stats["failures"] == len(paths)
    msg = str(ei.value)
    assert isinstance(ei.value, ConnectionError) and "\n" not in msg
    assert "http://127.0.0.1:" in msg and "/tiles/20/" in msg  # the tile's URL
    assert "text/html" in msg and "quota exceeded" in msg  # what came back
    assert "quota" in msg.split(";", 1)[1]  # and the fix
    assert not list((tmp_path / "cache").rglob("*.tile"))  # nothing cached: fetched again next run


def test_html_tile_after_delivery_only_blanks_that_tile_with_a_warning(tmp_path, caplog):
    tiles = tmp_path / "tiles"
    with TileServer(tiles) as srv:
        src = _xyz(srv, tmp_path)
        good = _tile_paths(src, (CX, CY), 10.0)
        far = (CX + 300.0, CY)
        bad = _tile_paths(src, far, 10.0)
        assert not set(good) & set(bad)
        for p in good:
            f = tiles / p[len("/tiles/"):]
            f.parent.mkdir(parents=True, exist_ok=True)
            f.write_bytes(_plain_tile())
        srv.route(bad[0], b"<!DOCTYPE html><html>Error 500</html>", content_type="text/html")
        with src:
            assert src.read_chip((CX, CY), size_m=10.0, gsd=0.1, crs=UTM).valid.all()
            with caplog.at_level(logging.WARNING, logger="zebra_gis.imagery.xyz"):
                chip = src.read_chip(far, size_m=10.0, gsd=0.1, crs=UTM)  # no exception now
    assert not chip.valid.any()
    warned = [r.getMessage() for r in caplog.records if "not images" in r.getMessage()]
    assert len(warned) == 1 and bad[0] in warned[0] and "text/html" in warned[0]


def test_every_tile_404_is_no_imagery_with_one_warning_naming_the_template(tmp_path, caplog):
    with TileServer(tmp_path / "none") as srv, _xyz(srv, tmp_path) as src:
        with caplog.at_level(logging.WARNING, logger="zebra_gis.imagery.xyz"):
            a = src.read_chip((CX, CY), size_m=20.0, gsd=0.1, crs=UTM)
            b = src.read_chip((CX + 100, CY), size_m=20.0, gsd=0.1, crs=UTM)
        assert src.stats["empty_chips"] == 2 and src.stats["chips"] == 2
        assert src.stats["missing"] == src.stats["tiles"] > 0
    assert not a.valid.any() and not b.valid.any()  # the documented behaviour stays
    warned = [r.getMessage() for r in caplog.records]
    assert len(warned) == 1  # once per source, not once per chip
    assert srv.template in warned[0] and "zoom 20" in warned[0] and "missing" in warned[0]


def test_cli_detect_all_404_and_all_html_fail(tmp_path, caplog):
    """The audit's two runs: every tile 404 -> exit 1 ("none of the 1 chips has imagery", the tile
    counts) after a warning naming the template, no GeoPackage; every tile an HTML page -> exit 1
    with the URL and what came back."""
    runner = CliRunner()
    base = ["detect", "--osm", str(OSM), "--bbox", BBOX, "--max-zoom", "19"]
    with TileServer(tmp_path / "none") as srv:
        with caplog.at_level(logging.WARNING, logger="zebra_gis.imagery.xyz"):
            res = runner.invoke(main, [*base, "--imagery", srv.template, "--tile-cache", str(tmp_path / "c1"),
                                       "--out", str(tmp_path / "a.gpkg")])
        assert res.exit_code == 1, res.output
        assert "none of the 1 chips has imagery" in res.output and "missing" in res.output, res.output
        assert not (tmp_path / "a.gpkg").exists()
        assert any(srv.template in r.getMessage() for r in caplog.records)
        w, s, e, n = (float(v) for v in BBOX.split(","))
        for t in mercantile.tiles(w - 0.002, s - 0.0015, e + 0.002, n + 0.0015, [19]):
            srv.route(f"/html/{t.z}/{t.x}/{t.y}.png", "<html>quota exceeded</html>", content_type="text/html")
        res = runner.invoke(main, [*base, "--imagery", f"{srv.url}/html/{{z}}/{{x}}/{{y}}.png",
                                   "--tile-cache", str(tmp_path / "c2"), "--out", str(tmp_path / "b.gpkg")])
    assert res.exit_code == 1
    assert "sends something other than PNG/JPEG/WebP/TIFF tiles" in res.output
    assert "text/html" in res.output and "quota exceeded" in res.output
    assert not (tmp_path / "b.gpkg").exists()


def test_missing_local_tile_folder_fails_at_open(tmp_path):
    for s in (str(tmp_path / "nodir_tiles" / "{z}" / "{x}" / "{y}.png"), "nodir_tiles/{z}/{x}/{y}.png",
              f"file://{tmp_path}/nodir_tiles/{{z}}/{{x}}/{{y}}.png"):
        with pytest.raises(InputFileNotFoundError, match=r"tile folder .*nodir_tiles' of the template .* does not exist"):
            XYZSource(s)
        with pytest.raises(FileNotFoundError):
            open_imagery(s)
    # an existing folder is fine (its tiles may be missing: no imagery, as documented)
    (tmp_path / "tiles").mkdir()
    with XYZSource(str(tmp_path / "tiles" / "{z}" / "{x}" / "{y}.png"), max_zoom=19) as src:
        assert not src.read_chip((CX, CY), size_m=5.0, gsd=0.1, crs=UTM).valid.any()


def test_host_without_scheme_is_an_option_error(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    for s in ("127.0.0.1:9/{z}/{x}/{y}.png", "localhost:8080/{z}/{x}/{y}.png", "tile.example.org/{z}/{x}/{y}.jpg",
              "tile.example.org:8080/{z}/{x}/{y}.png"):
        with pytest.raises(OptionError, match=r"no URL scheme.*add http:// or https://") as ei:
            open_imagery(s)
        assert f"'http://{s}'" in str(ei.value)


def test_urls_and_headers_urllib_and_http_client_reject_are_option_errors(tmp_path):
    """An unclosed IPv6 bracket (urllib: "ValueError: Invalid IPv6 URL") and a User-Agent with a line
    break (http.client: "Invalid header value", at the first tile) were tracebacks on the CLI; they
    are OptionErrors before any request, naming the URL or the header."""
    from zebra_gis.overpass import osm_file_from_overpass

    with pytest.raises(OptionError, match=r"tile URL template 'http://\[::1/\{z\}/\{x\}/\{y\}.png' is not a valid URL"):
        open_imagery("http://[::1/{z}/{x}/{y}.png")
    with pytest.raises(OptionError, match=r"invalid Overpass endpoint 'http://\[::1/api'"):
        osm_file_from_overpass((2.358, 48.861, 2.364, 48.865), endpoint="http://[::1/api", cache_dir=tmp_path)
    for kw in ({"user_agent": "zebra\r\nX-Evil: 1"}, {"headers": {"Referer": "a\nb"}}):
        with pytest.raises(OptionError, match="has a line break or NUL in its name or value"):
            XYZSource("http://127.0.0.1:9/{z}/{x}/{y}.png", **kw)
    r = CliRunner().invoke(main, ["-q", "detect", "--osm", str(OSM), "--imagery", "http://127.0.0.1:9/{z}/{x}/{y}.png",
                                  "--bbox", "2.3590,48.8622,2.3615,48.8638", "--user-agent", "a\r\nb",
                                  "--out", str(tmp_path / "o.gpkg")])
    assert r.exit_code == 1 and "line break" in r.output and "Traceback" not in r.output, r.output
    assert list(tmp_path.glob("o.gpkg*")) == []


def test_empty_subdomains_are_option_errors_not_a_silent_a(tmp_path):
    """``--subdomains ",,"`` was read as no value and the source fell back to ``{s}="a"``; the library
    took ``subdomains=""`` as ``["a"]``, ``["a", ""]`` as is and ``"a,b"`` as ``["a", ",", "b"]``."""
    url = "http://{s}.tile.example.org/{z}/{x}/{y}.png"
    assert XYZSource(url, cache_dir=False).subdomains == ["a", "b", "c"]  # the default, "abc"
    assert XYZSource(url, subdomains="a,b", cache_dir=False).subdomains == ["a", "b"]
    assert XYZSource(url, subdomains=[" mt0", "mt1 "], cache_dir=False).subdomains == ["mt0", "mt1"]
    for bad, why in (("", "gives no {s} value"), ([], "gives no {s} value"), (",,", "has an empty {s} value"),
                     (["a", " "], "has an empty {s} value"), ([1, 2], "is not a string")):
        with pytest.raises(OptionError, match=re.escape(why) + r'.*e\.g\. subdomains="abc"'):
            XYZSource(url, subdomains=bad, cache_dir=False)
    for value in (",,", "", "a,,b", "a,b,"):
        r = CliRunner().invoke(main, ["-q", "detect", "--osm", str(OSM), "--imagery", "http://127.0.0.1:9/{s}/{z}/{x}/{y}.png",
                                      "--bbox", BBOX, "--subdomains", value, "--out", str(tmp_path / "o.gpkg")])
        assert r.exit_code == 1 and "Traceback" not in r.output, r.output
        lines = [ln for ln in r.output.splitlines() if ln.strip()]
        assert lines == [f"Error: --subdomains {value!r} has an empty {{s}} value; give non-empty values, "
                         "comma-separated, e.g. --subdomains a,b,c"], r.output
    assert list(tmp_path.glob("o.gpkg*")) == []


def test_local_tile_that_is_not_an_image_names_the_file(tmp_path):
    root = tmp_path / "tiles"
    root.mkdir()
    src = XYZSource(str(root / "{z}" / "{x}" / "{y}.png"), max_zoom=20)
    _, tiles = src.plan_chip((CX, CY), size_m=5.0, gsd=0.1, crs=UTM)
    for t in tiles:
        f = root / str(t.z) / str(t.x) / f"{t.y}.png"
        f.parent.mkdir(parents=True, exist_ok=True)
        f.write_text("<html>saved error page</html>")
    with src, pytest.raises(ImageryError, match=r"tile file .*\.png holds .*saved error page.*not an image"):
        src.read_chip((CX, CY), size_m=5.0, gsd=0.1, crs=UTM)


# --------------------------------------------------------------------------------------------
# 2. templates without placeholders


@pytest.mark.parametrize("s, lacks", [
    ("http://host/{z}/{x}.png", "lacks {y}"),
    ("https://host/{zoom}/{x}/{y}.png", "lacks {z}"),
    ("https://host/{TileMatrix}/{TileCol}/{TileRow}.png", "lacks {z}, {x}, {y}"),
    ("http://127.0.0.1:9/tiles.png", "single image"),
    ("https://host/ortho.jpg?key=SECRET", "single image"),
])
def test_template_without_placeholders_is_an_option_error(s, lacks):
    for opener in (open_imagery, XYZSource):
        with pytest.raises(OptionError) as ei:
            opener(s)
        msg = str(ei.value)
        assert lacks in msg and "needs {z}, {x} and {y}" in msg and "{-y}" in msg and "{q}" in msg
        assert "SECRET" not in msg and "\n" not in msg and "re-export" not in msg


@pytest.mark.parametrize("s, unknown", [
    ("https://{s}.tiles.example/{z}/{x}/{y}{r}.png", "{r}"),      # Leaflet's retina suffix
    ("https://host/{z}/{x}/{y}.png?style={style}", "{style}"),
])
def test_template_with_a_placeholder_it_cannot_fill_is_an_option_error(s, unknown):
    """It was sent as literal text in every tile URL (every tile a 404: a run of no_imagery chips)."""
    for opener in (open_imagery, XYZSource):
        with pytest.raises(OptionError, match=re.escape(unknown)) as ei:
            opener(s)
        assert "does not fill in" in str(ei.value) and "{s}" in str(ei.value)


def test_josm_server_switch_is_an_option_error_naming_subdomains():
    """JOSM's {switch:a,b,c} (its imagery entries are copied as they are) passed the template checks
    and was sent as the host name of every tile ('https://{switch:a,b,c}.tile.example/3/1/2.png'):
    a run of unreachable tiles. Now it says to write {s} and --subdomains a,b,c."""
    s = "https://{switch:a,b,c}.tile.example/{z}/{x}/{y}.png"
    for opener in (open_imagery, XYZSource):
        with pytest.raises(OptionError, match=re.escape("has {switch:a,b,c}, JOSM's list of servers, which zebra_gis "
                                                        "writes as {s}: put {s} in its place and pass --subdomains "
                                                        "a,b,c")):
            opener(s)


def test_remote_tif_and_files_with_braces_are_not_templates(tmp_path):
    assert template_problem("https://host/ortho.tif") is None  # a COG URL goes to GDAL
    assert template_problem("https://host/{z}/{x}/{y}.png") is None
    odd = tmp_path / "ortho_{x}.tif"
    odd.write_bytes(b"")
    assert template_problem(str(odd)) is None  # an existing file, whatever its name
    with pytest.raises(ImageryError, match=r"cannot open the remote raster .*check the URL"):
        open_imagery("http://127.0.0.1:9/ortho.tif")


def test_cli_detect_template_without_y(tmp_path):
    res = CliRunner().invoke(main, ["detect", "--osm", str(OSM), "--imagery", "http://127.0.0.1:9/{z}/{x}.png",
                                    "--bbox", BBOX, "--out", str(tmp_path / "x.gpkg")])
    assert res.exit_code == 1
    assert "lacks {y}" in res.output and "not a readable raster" not in res.output


# --------------------------------------------------------------------------------------------
# 3. truncated images


def _jpeg(rgb: np.ndarray) -> bytes:
    ok, buf = cv2.imencode(".jpg", np.ascontiguousarray(rgb[..., ::-1]), [cv2.IMWRITE_JPEG_QUALITY, 90])
    assert ok
    return buf.tobytes()


def test_truncated_jpeg_is_a_corrupt_file_error(rasters, tmp_path):
    full = _jpeg(rasters["rgb"])
    # an EXIF-like APP1 segment holding a thumbnail with its own end-of-image marker
    thumb = _jpeg(rasters["rgb"][::8, ::8])
    app1 = b"Exif\x00\x00" + thumb
    with_thumb = full[:2] + b"\xff\xe1" + (len(app1) + 2).to_bytes(2, "big") + app1 + full[2:]
    cut = tmp_path / "trunc.jpg"
    cut.write_bytes(with_thumb[: len(with_thumb) - len(full) // 2])
    assert cv2.imread(str(cut)) is not None  # libjpeg would decode it (grey bottom half)
    with pytest.raises(CorruptFileError, match=r"trunc\.jpg is a truncated or corrupt JPEG.*re-export") as ei:
        read_image(cut)
    assert isinstance(ei.value, ValueError) and isinstance(ei.value, ZebraGisError)
    res = CliRunner().invoke(main, ["detect-image", str(cut), "--gsd", "0.1"])
    assert res.exit_code == 1 and "trunc.jpg is a truncated or corrupt JPEG" in res.output
    # the same bytes under another extension are checked too (by content)
    other = tmp_path / "trunc.jfif"
    other.write_bytes(cut.read_bytes())
    with pytest.raises(CorruptFileError, match="trunc.jfif"):
        read_image(other)


def test_complete_jpegs_still_read(rasters, tmp_path):
    full = _jpeg(rasters["rgb"])
    ok = tmp_path / "ok.jpg"
    ok.write_bytes(full)
    img, info = read_image(ok)
    assert img.shape == (N, N, 3) and info == {}
    trailer = tmp_path / "trailer.jpg"  # data after the EOI (e.g. a motion photo's video)
    trailer.write_bytes(full + b"\x00\x00\x00\x18ftypmp42" + bytes(range(256)) * 40)
    assert np.array_equal(read_image(trailer)[0], img)


def test_a_jpeg_is_read_as_stored_whatever_its_exif_orientation(rasters, tmp_path, caplog):
    """detect-image's pixels are the stored ones, as GDAL, QGIS, world files and `detect` use: a
    JPEG whose EXIF orientation turns it in viewers (tag 6: 90 degrees) was read turned, so its
    crossings came out at other pixels and their angles 90 degrees off. Now a warning says so."""
    from PIL import Image

    rgb = np.asarray(Image.open(io.BytesIO(_jpeg(rasters["rgb"]))).convert("RGB"))
    rgb = np.ascontiguousarray(rgb[: N // 2])  # not square: a turn changes the shape
    exif = Image.Exif()
    exif[0x0112] = 6
    plain, turned = tmp_path / "plain.jpg", tmp_path / "turned.jpg"
    Image.fromarray(rgb).save(plain, quality=95)
    Image.fromarray(rgb).save(turned, quality=95, exif=exif.tobytes())
    a, _ = read_image(plain)
    with caplog.at_level("WARNING", logger="zebra_gis.detect"):
        b, _ = read_image(turned)
    assert a.shape == b.shape == (N // 2, N, 3) and np.array_equal(a, b)
    assert "EXIF orientation 6" in caplog.text and "as stored" in caplog.text


def test_truncated_png_and_geotiff(rasters, tmp_path):
    ok, buf = cv2.imencode(".png", rasters["rgb"])
    cut = tmp_path / "trunc.png"
    cut.write_bytes(buf.tobytes()[: len(buf) // 2])
    with pytest.raises(CorruptFileError, match=r"trunc\.png is a truncated or corrupt PNG"):
        read_image(cut)
    with pytest.raises(CorruptFileError, match=r"cut\.tif .*truncated or corrupt image; re-export it"):
        read_image(rasters["cut_tif"])


# --------------------------------------------------------------------------------------------
# 4. / 5. ground resolution of georeferenced images


def test_utm_keeps_its_pixel_size_exactly(rasters):
    _, info = read_image(rasters["utm"])
    with rasterio.open(rasters["utm"]) as ds:
        assert info["gsd"] == abs(ds.transform.a) == pytest.approx(0.1)
    assert "pixel size" in info["gsd_source"] and info["crs"] == UTM
    with GeoTiffSource(rasters["utm"]) as src:
        assert src.native_gsd_m() == pytest.approx(0.1, rel=1e-9)


def test_web_mercator_gives_the_ground_resolution(rasters, caplog):
    with rasterio.open(rasters["3857"]) as ds:
        assert abs(ds.transform.a) == pytest.approx(0.152, abs=0.001)  # projected metres at 48.86°N
    _, info = read_image(rasters["3857"])
    assert info["gsd"] == pytest.approx(0.10, rel=0.01)
    assert "ground resolution" in info["gsd_source"] and "scale factor 1.5" in info["gsd_source"]
    with GeoTiffSource(rasters["3857"]) as src:
        assert src.native_gsd_m() == pytest.approx(0.10, rel=0.01)
    with caplog.at_level(logging.INFO, logger="zebra_gis.detect"):
        fc = detect_image(rasters["3857"])
    assert fc["properties"]["gsd_m"] == pytest.approx(0.10, rel=0.01)
    assert any("ground resolution" in r.getMessage() and "EPSG:3857" in r.getMessage() for r in caplog.records)


def test_geographic_crs(rasters):
    # pixels square on the ground: accepted, ground resolution
    _, info = read_image(rasters["4326sq"])
    assert info["gsd"] == pytest.approx(0.10, rel=0.01) and "degrees" in info["gsd_source"]
    # equal degrees at 48.86°N: 0.66:1 on the ground -> told it is geographic and how to warp it
    _, info = read_image(rasters["4326"])
    assert "gsd" not in info and "geographic CRS EPSG:4326" in info["gsd_problem"]
    with pytest.raises(ImageryError, match=r"4326\.tif is in the geographic CRS EPSG:4326 .*not square; "
                                           r"warp it to a metric CRS \(gdalwarp -t_srs EPSG:32631"):
        detect_image(rasters["4326"])


def test_rotated_geotiff_is_told_to_warp_north_up(rasters):
    _, info = read_image(rasters["rot"])
    assert "gsd" not in info
    with pytest.raises(ImageryError, match=r"rot\.tif is rotated or sheared .*warp it north-up .*gdalwarp.*--gsd") as ei:
        detect_image(rasters["rot"])
    assert "no metric georeference" not in str(ei.value)
    res = CliRunner().invoke(main, ["detect-image", str(rasters["rot"])])
    assert res.exit_code == 1 and "rotated or sheared" in res.output


def test_plain_image_still_asks_for_gsd(rasters, tmp_path):
    p = tmp_path / "plain.png"
    cv2.imwrite(str(p), rasters["rgb"][:64, :64])
    with pytest.raises(ImageryError, match="no metric georeference; pass --gsd"):
        detect_image(p)


def test_an_explicit_tile_cache_serves_one_service_only(tmp_path):
    from zebra_gis.imagery.xyz import CACHE_MARKER

    cache = tmp_path / "cache"
    with XYZSource("https://a.example.org/{z}/{x}/{y}.png?apikey=SECRET1", cache_dir=cache):
        pass
    assert "SECRET1" not in (cache / CACHE_MARKER).read_text()
    # the same service with another key keeps its cache; another service is refused
    with XYZSource("https://a.example.org/{z}/{x}/{y}.png?apikey=SECRET2", cache_dir=cache):
        pass
    with pytest.raises(OptionError, match="holds the tiles of .*a.example.org.*own --tile-cache"):
        XYZSource("https://b.example.org/{z}/{x}/{y}.png", cache_dir=cache)


@pytest.mark.parametrize("crs, name", [('LOCAL_CS["site grid",UNIT["metre",1]]', "site grid"),
                                       ("ESRI:104971", "Mars")])
def test_imagery_in_a_crs_without_a_way_to_lon_lat_is_a_crs_error(tmp_path, crs, name):
    """A local (engineering) grid or another planet's CRS: one line naming the CRS and the fix, not
    PROJ's "cannot find coordinate operations" from deep inside rasterio."""
    from rasterio.transform import from_origin

    path = tmp_path / "odd.tif"
    with rasterio.open(path, "w", driver="GTiff", width=64, height=64, count=3, dtype="uint8", crs=crs,
                       transform=from_origin(1000, 2000, 0.1, 0.1)) as ds:
        ds.write(np.full((3, 64, 64), 120, np.uint8))
    r = CliRunner().invoke(main, ["detect", "--osm", str(OSM), "--imagery", str(path), "--out", str(tmp_path / "o.gpkg")])
    assert r.exit_code == 1 and name in r.output and "Earth CRS" in r.output, r.output
    assert not (tmp_path / "o.gpkg").exists()
    from zebra_gis.errors import CRSError

    with open_imagery(path) as src, pytest.raises(CRSError, match="longitude and latitude"):
        src.bounds_lonlat()


@pytest.mark.parametrize("crs", ["EPSG:4978", 'LOCAL_CS["site grid",UNIT["metre",1]]'])
def test_roads_refuses_an_output_crs_without_map_coordinates_before_reading_osm(tmp_path, crs):
    r = CliRunner().invoke(main, ["roads", "--osm", str(tmp_path / "not_read.osm"), "--crs", crs,
                                  "--out", str(tmp_path / "r.gpkg")])
    assert r.exit_code == 1 and "neither geographic nor projected" in r.output, r.output


def test_detect_image_reads_a_world_file_and_a_16_bit_png_as_detect_does(tmp_path):
    """A JPEG georeferenced by a world file and an .aux.xml gives detect-image its GSD (it asked for
    --gsd); a 16-bit PNG is stretched as a 16-bit GeoTIFF is (OpenCV dropped its low byte)."""
    from pyproj import CRS

    with rasterio.open(ORTHO) as ds:
        win = Window(5000, 3800, 400, 400)
        rgb = np.moveaxis(ds.read([1, 2, 3], window=win), 0, -1)
        t = ds.window_transform(win)
        wkt = CRS.from_user_input(ds.crs).to_wkt()
    jpg = tmp_path / "geo.jpg"
    cv2.imwrite(str(jpg), rgb[..., ::-1], [cv2.IMWRITE_JPEG_QUALITY, 95])
    # world file: pixel size x, rotations, pixel size y, centre of the top-left pixel
    (tmp_path / "geo.jgw").write_text(f"{t.a}\n{t.d}\n{t.b}\n{t.e}\n{t.c + t.a / 2}\n{t.f + t.e / 2}\n")
    (tmp_path / "geo.jpg.aux.xml").write_text(f"<PAMDataset><SRS>{wkt}</SRS></PAMDataset>")
    img, info = read_image(jpg)
    assert img.shape == (400, 400, 3) and info["gsd"] == pytest.approx(0.1, rel=1e-3)
    plain = tmp_path / "plain.jpg"
    cv2.imwrite(str(plain), rgb[..., ::-1], [cv2.IMWRITE_JPEG_QUALITY, 95])
    assert "gsd" not in read_image(plain)[1] and np.array_equal(read_image(plain)[0], img)
    fc = detect_image(jpg)                      # no --gsd needed
    assert fc["properties"]["gsd_m"] == pytest.approx(0.1, rel=1e-3) and len(fc["features"]) >= 1

    u16 = rgb.astype(np.uint16) * 16 + 7        # 12-bit data in a 16-bit PNG
    png = tmp_path / "c16.png"
    cv2.imwrite(str(png), u16[..., ::-1])
    tif = tmp_path / "c16.tif"
    with rasterio.open(tif, "w", driver="GTiff", width=400, height=400, count=3, dtype="uint16") as out:
        out.write(np.moveaxis(u16, -1, 0))
    a, b = read_image(png)[0], read_image(tif)[0]
    assert a.dtype == np.uint8 and np.abs(a.astype(int) - b.astype(int)).max() <= 1
    assert a.std() > 40                         # stretched, not shifted down to 0-16


def test_a_fully_transparent_png_is_an_error_as_a_fully_masked_tiff_is(tmp_path):
    rgba = np.zeros((64, 64, 4), np.uint8)
    rgba[..., :3] = 200
    rgba[::8, :, :3] = 40
    cv2.imwrite(str(tmp_path / "t.png"), rgba)
    with pytest.raises(ImageryError, match="fully transparent"):
        read_image(tmp_path / "t.png")
    rgba[10:20, 10:20, 3] = 255                 # partly visible: read
    cv2.imwrite(str(tmp_path / "p.png"), rgba)
    assert read_image(tmp_path / "p.png")[0].shape == (64, 64, 3)


def test_detect_image_warns_about_a_gsd_too_coarse_for_stripes(caplog):
    img = np.full((40, 40, 3), 120, np.uint8)
    with caplog.at_level(logging.WARNING, logger="zebra_gis.detect"):
        detect_image(img, gsd=1.0)
        coarse = [r.getMessage() for r in caplog.records if "m per pixel" in r.getMessage()]
        caplog.clear()
        detect_image(img, gsd=0.1)
        fine = [r.getMessage() for r in caplog.records if "m per pixel" in r.getMessage()]
    assert len(coarse) == 1 and "1.00 m per pixel" in coarse[0] and "10x" in coarse[0] and not fine


def test_the_coarse_imagery_warning_is_graded_by_the_measured_recall():
    """0.05-0.25 m is where the detector was measured to work (no warning); 0.30-0.40 m (Pleiades
    Neo) loses crossings (a warning with the measured recall); from 0.45 m hardly any is found."""
    from zebra_gis.pipeline import SUPPORTED_GSD_M, coarse_imagery_warning

    assert SUPPORTED_GSD_M == (0.05, 0.25)
    assert coarse_imagery_warning(0.05) is None and coarse_imagery_warning(0.25) is None
    for gsd in (0.30, 0.35, 0.40):
        text = coarse_imagery_warning(gsd)
        assert f"{gsd:.2f} m per pixel" in text and "crossings will be missed" in text and "0.87 at 0.30 m" in text
        assert "not resolved" not in text and text.endswith("use imagery of 0.05-0.25 m (aerial orthophotos, "
                                                           "XYZ zoom 19-20)")
    for gsd in (0.45, 0.5, 1.6):
        assert "not resolved, so few or no crossings will be found" in coarse_imagery_warning(gsd, what="image")


def test_a_truncated_orthophoto_s_chips_are_unreadable_not_holes(tmp_path, caplog):
    # the last 40 % of the sample ortho's bytes cut off: chips there cannot be read. They are
    # read_error (named in the warnings and the summary), not "without imagery" (a hole in coverage)
    from zebra_gis.pipeline import detect_crossings

    src = Path(__file__).parent.parent / "sample_data" / "paris_sample_ortho.tif"
    cut = tmp_path / "cut.tif"
    data = src.read_bytes()
    cut.write_bytes(data[: int(len(data) * 0.6)])
    osm = src.parent / "paris_sample.osm.bz2"
    with caplog.at_level(logging.WARNING, logger="zebra_gis.pipeline"):
        res = detect_crossings(osm=osm, imagery=cut, mode="intersections")
    status = res.layers["chips"]["status"].value_counts().to_dict()
    assert status.get("read_error", 0) >= 3 and status.get("processed", 0) >= 3
    # the first three named, then one count (a line per chip flooded the log: 68 on a corrupt file)
    said = [r.getMessage() for r in caplog.records]
    assert sum("failed there" in m for m in said) == 3
    assert f"{status['read_error']} of {len(res.layers['chips'])} chips could not be read" in " ".join(said)
    assert res.stats["chips_read_error"] == status["read_error"]
    assert f"{status['read_error']} unreadable" in res.summary()


def test_an_empty_imagery_path_is_an_option_error(tmp_path, monkeypatch):
    """open_imagery("") (--imagery "" from a script whose variable was unset) read the current
    folder as a mosaic of its rasters (Path("") is "."): a run on whatever lay there."""
    from zebra_gis.imagery.geotiff import write_geotiff

    write_geotiff(tmp_path / "other.tif", np.full((64, 64, 3), 90, np.uint8), Affine(0.1, 0, 452800, 0, -0.1, 5412700),
                  "EPSG:32631", cog=False, overviews=False)
    assert type(open_imagery(str(tmp_path))).__name__ == "MosaicSource"  # (what "" opened)
    monkeypatch.chdir(tmp_path)
    for s in ("", "  "):
        with pytest.raises(OptionError, match=r"the imagery path is empty \('\s*'\); give a raster file"):
            open_imagery(s)


def test_a_josm_imagery_entry_as_copied_says_the_template_to_give():
    """A JOSM imagery entry copied as it is, 'tms[20]:https://{switch:a,b,c}.../{zoom}/{x}/{y}.png':
    the old code said it lacks {z}, then (with {z}) that it has {switch:...}, then (with {s}) that the
    tile folder 'tms[20]:https:' does not exist, 'add http:// or https://'. Now one message gives
    the template and the options in one go."""
    josm = "tms[20]:https://{switch:a,b,c}.tile.example/{zoom}/{x}/{y}.png"
    want = ("lacks {z} (it has JOSM's {zoom}), starts with JOSM's 'tms[20]:', has JOSM's {switch:a,b,c}: "
            "give 'https://{s}.tile.example/{z}/{x}/{y}.png' with --subdomains a,b,c --max-zoom 20")
    for s, end in ((josm, want), ("tms[2,19]:https://{s}.t.example/{z}/{x}/{-y}.png",
                                  "starts with JOSM's 'tms[2,19]:': give 'https://{s}.t.example/{z}/{x}/{-y}.png' "
                                  "with --max-zoom 19")):
        for opener in (open_imagery, XYZSource):
            with pytest.raises(OptionError, match=re.escape(end)):
                opener(s)


def test_a_josm_imagery_entry_keeps_its_password_out_and_names_what_the_template_still_lacks():
    """'tms[20]:https://user:secret@host/...': the entry was echoed with its password (redact_url
    parses no 'tms[20]:https://' as a URL); a suggested template with JOSM's {apikey}, {quadkey}
    or no {y} was given as the one to use, then refused."""
    cases = {
        "tms[20]:https://user:secret@t.example/{zoom}/{x}/{y}.png":
            "'tms[20]:https://***@t.example/{zoom}/{x}/{y}.png' lacks {z} (it has JOSM's {zoom}), starts with "
            "JOSM's 'tms[20]:': give 'https://***@t.example/{z}/{x}/{y}.png' with --max-zoom 20",
        "tms[19]:https://t.example/{zoom}/{x}/{y}.png?key={apikey}":
            "give 'https://t.example/{z}/{x}/{y}.png?key={apikey}' with --max-zoom 19; zebra_gis does not fill in "
            "its {apikey}: write the value(s) in its place",
        "tms:https://ecn.t{switch:0,1}.t.example/tiles/a{quadkey}.jpeg":
            "has {quadkey} (zebra_gis's Bing quadkey is {q}): give 'https://ecn.t{s}.t.example/tiles/a{q}.jpeg' "
            "with --subdomains 0,1",
        "tms[22]:https://t.example/{zoom}/{x}.png":
            "give 'https://t.example/{z}/{x}.png' with --max-zoom 22; it lacks {y} too",
    }
    for s, want in cases.items():
        for opener in (open_imagery, XYZSource):
            with pytest.raises(OptionError) as exc:
                opener(s)
            assert want in str(exc.value) and "secret" not in str(exc.value), str(exc.value)
    with pytest.raises(OptionError) as exc:  # a quadkey template lacks no {z}/{x}/{y}
        XYZSource("tms[20]:https://t.example/tiles/{q}.jpeg")
    assert str(exc.value).endswith("give 'https://t.example/tiles/{q}.jpeg' with --max-zoom 20")
