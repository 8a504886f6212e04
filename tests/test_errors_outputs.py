"""Bad outputs and bad inputs of the writing commands: one-line errors, checked before the work,
and nothing already written lost or left half-written."""

from __future__ import annotations

import json
import os
import re
import stat
import sys
from pathlib import Path

import click
import geopandas as gpd
import numpy as np
import pytest
import rasterio
from click.testing import CliRunner
from shapely.geometry import Point, box

from zebra_gis.cli import command_errors, main
from zebra_gis.errors import (
    CorruptFileError,
    CRSError,
    EmptyAreaError,
    ImageryError,
    OptionError,
    OutputError,
    OutputExistsError,
)
from zebra_gis.export.atomic import check_output_path, write_atomically

SAMPLE = Path(__file__).resolve().parents[1] / "sample_data"
OSM = SAMPLE / "paris_sample.osm.bz2"
BBOX = (2.3590, 48.8622, 2.3615, 48.8638)


def _cli(*args):
    r = CliRunner().invoke(main, ["-q", *map(str, args)])
    assert "Traceback" not in r.output, r.output
    return r


def test_check_output_path_names_each_problem(tmp_path):
    f = tmp_path / "notes.txt"
    f.write_text("x")
    with pytest.raises(OutputError, match="is a folder"):
        check_output_path(tmp_path, option="--out")
    with pytest.raises(OutputError, match="notes.txt' is a file, not a folder"):
        check_output_path(f / "r.gpkg", option="--out")
    with pytest.raises(OutputError, match="does not exist; create"):
        check_output_path(tmp_path / "nodir" / "r.gpkg", option="--out")
    with pytest.raises(OutputExistsError, match="--overwrite"):
        check_output_path(f, overwrite=False, option="--out")
    assert check_output_path(f, overwrite=True) == f
    made = check_output_path(tmp_path / "a" / "b" / "x.graphml", create_parent=True)
    assert made.parent.is_dir() and not made.exists()
    # the writability probe leaves nothing behind
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a", "notes.txt"]


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="paths of 2,000+ bytes: Linux's PATH_MAX (4096)")
def test_a_geopackage_path_sqlite_cannot_open_is_refused_first(tmp_path):
    """Legal for the file system, but SQLite failed on it after all the work."""
    deep = tmp_path.joinpath(*["d" * 200] * 11)
    deep.mkdir(parents=True)
    with pytest.raises(OutputError, match=r"--out is \d+ bytes long with its folders; SQLite"):
        check_output_path(deep / "r.gpkg", option="--out")  # (by its extension, whatever the caller's suffixes)
    from zebra_gis.export.atomic import MAX_GPKG_PATH_BYTES
    from zebra_gis.export.gpkg import write_geopackage

    near = tmp_path
    while len(str(near)) + 201 < MAX_GPKG_PATH_BYTES - 8:
        near = near / ("e" * 200)
    near = near / ("f" * (MAX_GPKG_PATH_BYTES - len(str(near)) - 8))
    near.mkdir(parents=True)
    out = near / "r.gpkg"
    assert len(str(out)) == MAX_GPKG_PATH_BYTES and check_output_path(out, suffixes=(".gpkg",)) == out
    write_geopackage(out, {"x": gpd.GeoDataFrame({"a": [1]}, geometry=gpd.points_from_xy([0], [0]), crs=4326)})
    assert out.is_file()  # the longest accepted path is written


def test_write_atomically_writes_into_a_device_instead_of_replacing_it(tmp_path):
    # A FIFO of our own stands for /dev/null or /dev/stdout: a regression must not replace the
    # machine's real device node (a test run as root did, under a mutant of is_special_file).
    if not hasattr(os, "mkfifo"):
        pytest.skip("no FIFOs on this platform")
    fifo = tmp_path / "out.fifo"
    os.mkfifo(fifo)
    # A non-blocking reader, opened first: the writer's open() then never blocks, and nothing
    # waits on the other end. (A reader thread plus a "release" open(fifo, "w") hung the CI run:
    # when the thread had read and closed just before, that open waited for a reader forever.)
    rd = os.open(fifo, os.O_RDONLY | os.O_NONBLOCK)
    try:
        write_atomically(fifo, lambda t: Path(t).write_text("{}"))
        assert stat.S_ISFIFO(os.stat(fifo).st_mode)  # still the FIFO, not a regular file
        assert os.read(rd, 100) == b"{}"  # the reader received the text
    finally:
        os.close(rd)


def test_cli_backstop_turns_file_system_errors_into_one_line():
    @click.command()
    @click.pass_context
    @command_errors
    def boom(ctx):
        raise PermissionError(13, "Permission denied", "/somewhere/out.gpkg")

    r = CliRunner().invoke(boom, [])
    assert r.exit_code == 1
    assert r.output.strip().startswith("Error: Permission denied (/somewhere/out.gpkg); check the path"), r.output
    assert "Traceback" not in r.output


def test_output_problems_are_found_before_the_work(tmp_path):
    f = tmp_path / "notes.txt"
    f.write_text("x")
    # parent is a file: a one-line error (it was a NotADirectoryError from the temp-file cleanup)
    r = _cli("roads", "--osm", OSM, "--out", f / "r.gpkg")
    assert r.exit_code == 1 and "is a file, not a folder" in r.output, r.output
    # detect: a bad --graphml fails before the pipeline runs, and no GeoPackage is written
    out = tmp_path / "d.gpkg"
    r = _cli("detect", "--osm", OSM, "--imagery", SAMPLE / "paris_sample_ortho.tif", "--out", out,
             "--graphml", f / "g.graphml")
    assert r.exit_code == 1 and "is a file, not a folder" in r.output, r.output
    assert not out.exists()
    r = _cli("detect", "--osm", OSM, "--imagery", SAMPLE / "paris_sample_ortho.tif", "--out", out, "--graphml", out)
    assert r.exit_code == 2 and "must differ from --out" in r.output
    # synth: both paths are checked before the rendering, and must differ
    r = _cli("synth", "--osm", OSM, "--bbox", ",".join(map(str, BBOX)), "--out", tmp_path / "s.tif",
             "--labels", tmp_path / "nodir" / "s.gpkg")
    assert r.exit_code == 1 and "does not exist" in r.output, r.output
    assert not (tmp_path / "s.tif").exists()
    r = _cli("synth", "--osm", OSM, "--bbox", ",".join(map(str, BBOX)), "--out", tmp_path / "s.tif",
             "--labels", tmp_path / "s.tif")
    assert r.exit_code == 2 and "must differ from --out" in r.output
    # detect-image and demo check their --out too
    r = _cli("detect-image", SAMPLE / "paris_sample_ortho.tif", "--out", f / "x.geojson")
    assert r.exit_code == 1 and "is a file, not a folder" in r.output, r.output
    r = _cli("demo", "--out", tmp_path / "nodir" / "demo.gpkg")
    assert r.exit_code == 1 and "does not exist" in r.output, r.output


def test_demo_refuses_to_write_over_the_sample_s_ground_truth(tmp_path, monkeypatch):
    import hashlib
    import shutil

    for f in SAMPLE.glob("paris_sample*"):
        shutil.copy(f, tmp_path / f.name)
    monkeypatch.setenv("ZEBRA_GIS_SAMPLE_DATA", str(tmp_path))
    labels = tmp_path / "paris_sample_labels.gpkg"
    before = hashlib.md5(labels.read_bytes()).hexdigest()
    r = _cli("demo", "--mode", "intersections", "--out", labels)
    assert r.exit_code == 1 and "the sample's ground truth" in r.output, r.output
    assert hashlib.md5(labels.read_bytes()).hexdigest() == before


@pytest.mark.parametrize("args, hint", [
    (["roads", "--osm", OSM, "--out", "x.gpkg", "--tolerance", "0"], "--tolerance"),
    (["detect", "--osm", OSM, "--imagery", "x.tif", "--out", "x.gpkg", "--score-threshold", "5"], "--score-threshold"),
    (["detect", "--osm", OSM, "--imagery", "x.tif", "--out", "x.gpkg", "--threads", "0"], "--threads"),
    (["detect", "--osm", OSM, "--imagery", "x.tif", "--out", "x.gpkg", "--chip-size", "100000"], "--chip-size"),
    (["detect", "--osm", OSM, "--imagery", "x.tif", "--out", "x.gpkg", "--chip-size", "0"], "--chip-size"),
    (["evaluate", "--images", ".", "--labels", ".", "--out", "ev", "--crossing-class", "-1"], "--crossing-class"),
    # NaN passes every bound check of click.FloatRange: refused as not finite (FiniteRange)
    (["detect", "--osm", OSM, "--imagery", "x.tif", "--out", "x.gpkg", "--chip-size", "nan"], "--chip-size"),
    (["detect-image", str(SAMPLE / "paris_sample_ortho.tif"), "--threshold", "nan"], "--threshold"),
    (["evaluate", "--images", ".", "--labels", ".", "--out", "ev", "--min-visible", "nan"], "--min-visible"),
    (["roads", "--osm", OSM, "--out", "x.gpkg", "--tolerance", "nan"], "--tolerance"),
    (["synth", "--osm", OSM, "--out", "x.tif", "--labels", "x.gpkg", "--sun-azimuth", "inf"], "--sun-azimuth"),
    (["roads", "--osm", OSM, "--out", "x.gpkg", "--bbox", "2.36,48.86,2.35,48.87"], "W < E"),
    (["roads", "--osm", OSM, "--out", "x.gpkg", "--bbox", "200,48,201,49"], "not in degrees"),
    (["roads", "--osm", OSM, "--out", "x.gpkg", "--bbox", "2.35,48.86,2.36"], "four numbers"),
])
def test_out_of_range_options_are_usage_errors(args, hint):
    r = _cli(*args)
    assert r.exit_code == 2 and hint in r.output, r.output


@pytest.mark.parametrize("kw", [{"sun_azimuth_deg": float("nan")}, {"sun_elevation_deg": float("nan")},
                                {"sun_elevation_deg": 0.0}, {"wear_share": float("nan")}])
def test_synth_options_refuse_values_the_renderer_cannot_use(kw):
    from zebra_gis.synth.options import SynthOptions

    with pytest.raises(OptionError, match=next(iter(kw))):
        SynthOptions(**kw)


@pytest.mark.parametrize("kw, match", [
    ({"bbox": "2.3622,48.8609,2.3649,48.8623"}, "four numbers"),
    ({"bbox": (2.3622, 48.8609, 2.3649)}, "four numbers"),
    ({"bbox": (2.3622, float("nan"), 2.3649, 48.8623)}, "four numbers"),
    ({"bbox": (248.0, 48.86, 249.0, 48.87)}, "not in degrees"),
    ({"score_threshold": float("nan")}, "score_threshold"),
    ({"score_threshold": 2.0}, "score_threshold"),
])
def test_python_api_options_are_checked_with_one_line_errors(kw, match):
    """What the CLI's option types check, the Python API checks too (it gave a TypeError or
    IndexError from deep inside, or silently no detection)."""
    from zebra_gis.pipeline import detect_crossings
    from zebra_gis.roads import road_model_from_file

    with pytest.raises(OptionError, match=match):
        detect_crossings(osm=OSM, imagery=SAMPLE / "paris_sample_ortho.tif", **kw)
    if "bbox" in kw:
        with pytest.raises(OptionError, match=match):
            road_model_from_file(OSM, **kw)


def test_numeric_options_of_the_python_api_are_numbers_in_range():
    """pd.NA, NaN, a word or a value out of range in a numeric option is an OptionError naming
    it, from every public function (raw TypeErrors, or silently no blocks / everything rejected /
    everything "new" before), as is a string, a bool or an int beyond floats; main_road_classes as
    one string (read letter by letter) is refused."""
    import pandas as pd

    from zebra_gis.conflate import conflate_with_osm
    from zebra_gis.roads import road_model_from_file
    from zebra_gis.verify import verify_location

    bbox = (2.3622, 48.8609, 2.3649, 48.8623)
    for kw, match in (({"tolerance_m": pd.NA}, "tolerance_m=<NA> must be a number > 0"),
                      ({"tolerance_m": "10"}, "tolerance_m='10' must be a number > 0"),
                      ({"min_block_area_m2": float("nan")}, "min_block_area_m2=nan must be a number >= 0"),
                      ({"main_road_classes": "primary"}, r"e.g. \('primary',\), not the string")):
        with pytest.raises(OptionError, match=match):
            road_model_from_file(OSM, bbox=bbox, **kw)
    model = road_model_from_file(OSM, bbox=bbox, tolerance_m=np.float32(10))
    assert len(model.intersections) > 0
    cr = model.osm_crossings
    for kw, match in (({"width_factor": float("nan")}, "width_factor"), ({"min_blocks": pd.NA}, "min_blocks"),
                      ({"min_blocks": 2.5}, "min_blocks=2.5 must be a whole number"), ({"width_factor": True}, "width_factor"),
                      ({"rule": "bogus"}, "rule must be")):
        with pytest.raises(OptionError, match=match):
            verify_location(cr.iloc[:0] if "rule" in kw else cr, blocks=model.blocks, roads=model.roads, **kw)
    for kw, match in (({"near_m": float("nan")}, "near_m"), ({"far_m": -1.0}, "far_m"),
                      ({"near_m": 10**400}, "near_m"), ({"near_m": 20.0, "far_m": 15.0}, r"far_m=15 must be a number >= 20")):
        with pytest.raises(OptionError, match=match):
            conflate_with_osm(cr, cr, **kw)


def test_synth_patch_size_is_checked(tmp_path):
    from zebra_gis.synth import write_training_patches

    for bad in (0, 16):
        with pytest.raises(OptionError, match="size must be 64"):
            write_training_patches(OSM, tmp_path / "p", n=1, size=bad, gsd=0.1, bbox=BBOX)
    assert not (tmp_path / "p").exists()


def test_road_model_tolerance_is_checked():
    from zebra_gis.roads import road_model_from_file

    for bad in (-1.0, 0.0, float("nan")):
        with pytest.raises(OptionError, match="tolerance_m"):
            road_model_from_file(OSM, tolerance_m=bad)


def test_geocentric_output_crs_is_refused():
    from zebra_gis.pipeline import detect_crossings

    with pytest.raises(CRSError, match="neither geographic nor projected"):
        detect_crossings(osm=OSM, imagery=SAMPLE / "paris_sample_ortho.tif", crs="EPSG:4978")


def test_synth_writes_both_outputs_or_neither(tmp_path):
    from zebra_gis.synth import render_scene, write_scene

    scene = render_scene(OSM, bbox=(2.3595, 48.8625, 2.3605, 48.8631), gsd=0.3, seed=1)
    ortho, labels = tmp_path / "s.tif", tmp_path / "s.gpkg"
    write_scene(scene, ortho, labels)
    before = ortho.read_bytes()
    with pytest.raises(OptionError, match="two paths"):
        write_scene(scene, ortho, ortho, overwrite=True)
    # the labels cannot be written (their path is a folder): the existing ortho is kept as it was
    (tmp_path / "dir.gpkg").mkdir()
    with pytest.raises(OutputError, match="is a folder"):
        write_scene(scene, ortho, tmp_path / "dir.gpkg", overwrite=True)
    assert ortho.read_bytes() == before
    assert not [p for p in tmp_path.iterdir() if ".tmp" in p.name]
    with rasterio.open(ortho) as ds:
        assert ds.count == 3 and abs(ds.res[0] - 0.3) < 1e-9


def test_synth_patches_overwrite_leaves_no_stale_patches(tmp_path):
    from zebra_gis.synth import write_training_patches
    from zebra_gis.synth.options import SynthOptions

    out = tmp_path / "p"
    opts = SynthOptions(negatives=False)
    write_training_patches(OSM, out, n=3, size=64, gsd=0.1, seed=2, bbox=BBOX, options=opts)
    assert len(list((out / "images").glob("*.jpg"))) == 3
    write_training_patches(OSM, out, n=1, size=64, gsd=0.1, seed=2, bbox=BBOX, options=opts, overwrite=True)
    assert sorted(p.name for p in (out / "images").iterdir()) == ["p000000.jpg"]
    assert sorted(p.name for p in (out / "labels").iterdir()) == ["p000000.txt"]
    assert list(json.loads((out / "orientation.json").read_text())["images"]) == ["p000000"]
    # a run that fails half-way (here a label path that is a folder) leaves no orientation.json: the
    # folder does not pass for a finished set of either run
    write_training_patches(OSM, out, n=3, size=64, gsd=0.1, seed=2, bbox=BBOX, options=opts, overwrite=True)
    (out / "labels" / "p000001.txt").unlink()
    (out / "labels" / "p000001.txt").mkdir()
    with pytest.raises(OutputError, match="p000001"):
        write_training_patches(OSM, out, n=3, size=64, gsd=0.1, seed=3, bbox=BBOX, options=opts, overwrite=True)
    assert not (out / "orientation.json").exists()


def _damaged(tmp_path):
    empty = tmp_path / "empty.gpkg"
    empty.write_bytes(b"")
    good = tmp_path / "good.gpkg"
    gpd.GeoDataFrame({"a": [1]}, geometry=[Point(2.36, 48.86)], crs=4326).to_file(good, layer="other")
    trunc = tmp_path / "trunc.gpkg"
    trunc.write_bytes(good.read_bytes()[:3000])
    return empty, trunc, good


def test_export_osm_and_verification_report_refuse_damaged_geopackages(tmp_path):
    from zebra_gis.export.osm import write_osm_review
    from zebra_gis.verification_report import evaluate_verification

    empty, trunc, good = _damaged(tmp_path)
    for bad in (empty, trunc):
        with pytest.raises(CorruptFileError, match="cannot open .* as a GeoPackage"):
            write_osm_review(bad, tmp_path / "e.osm", osm=OSM)
        with pytest.raises(CorruptFileError, match="cannot open .* as a GeoPackage"):
            evaluate_verification(bad, tmp_path / "ev")
        r = _cli("export-osm", bad, "--out", tmp_path / "e.osm", "--osm", OSM)
        assert r.exit_code == 1 and r.output.startswith("Error: cannot open"), r.output
    with pytest.raises(CorruptFileError, match="lacks layers"):
        evaluate_verification(good, tmp_path / "ev")
    assert not (tmp_path / "e.osm").exists()


def test_export_osm_with_an_osm_file_of_another_place_is_an_error(tmp_path):
    from zebra_gis.export.osm import write_osm_review

    g = tmp_path / "det.gpkg"
    gpd.GeoDataFrame({"verified": [True, True], "osm_status": ["new", "new"], "crossing_bearing_deg": [10.0, 20.0]},
                     geometry=[Point(7.42, 43.73), Point(7.421, 43.731)], crs=4326).to_file(g, layer="crossings")
    with pytest.raises(EmptyAreaError, match="none of the 2 crossings .* within 15 m"):
        write_osm_review(g, tmp_path / "e.osm", osm=OSM)
    assert not (tmp_path / "e.osm").exists()


def _ortho(tmp_path, name="o.tif"):
    p = tmp_path / name
    arr = np.random.default_rng(0).integers(0, 255, (3, 256, 256), dtype=np.uint8)
    with rasterio.open(p, "w", driver="GTiff", width=256, height=256, count=3, dtype="uint8", crs="EPSG:32631",
                       transform=rasterio.Affine(0.1, 0, 452000, 0, -0.1, 5412000), tiled=True,
                       blockxsize=64, blockysize=64, compress="deflate") as ds:
        ds.write(arr)
    return p


def test_scene_evaluation_of_a_truncated_ortho_or_far_truth(tmp_path):
    from zebra_gis.evaluate import evaluate_scene

    o = _ortho(tmp_path)
    truth = tmp_path / "t.gpkg"
    gpd.GeoDataFrame({"crossing_bearing_deg": [0.0]}, geometry=[box(452010, 5411980, 452014, 5411984)],
                     crs="EPSG:32631").to_file(truth, layer="crossings")
    far = tmp_path / "far.gpkg"
    gpd.GeoDataFrame({"crossing_bearing_deg": [0.0]}, geometry=[box(462010, 5411980, 462014, 5411984)],
                     crs="EPSG:32631").to_file(far, layer="crossings")
    with pytest.raises(EmptyAreaError, match="none of the 1 truth crossings .* lies inside"):
        evaluate_scene(o, far, orientation=False)
    t = tmp_path / "trunc.tif"
    data = o.read_bytes()
    t.write_bytes(data[: len(data) // 2])
    with pytest.raises(CorruptFileError) as ei:
        evaluate_scene(t, truth, orientation=False)
    assert "truncated or damaged" in str(ei.value) or "cannot open" in str(ei.value), str(ei.value)


def test_a_scene_truth_of_points_is_refused_not_scored_as_misses(tmp_path):
    """Crossing centroids as the truth (a Point layer) were each a miss (IoU 0): on the sample's
    ortho, recall 0.0099 (101 truths, 1 found) with exit status 0. Refused, naming the geometries."""
    from zebra_gis.errors import InputTypeError
    from zebra_gis.evaluate import evaluate_scene

    o = _ortho(tmp_path)
    pts = tmp_path / "pts.gpkg"
    gpd.GeoDataFrame({"crossing_bearing_deg": [0.0, 90.0]}, geometry=[Point(452012, 5411982), Point(452015, 5411990)],
                     crs="EPSG:32631").to_file(pts, layer="crossings")
    with pytest.raises(InputTypeError, match="layer 'crossings' holds Point geometries; the truth must be crossing "
                                             "polygons"):
        evaluate_scene(o, pts, orientation=False)
    r = _cli("evaluate", "--ortho", o, "--truth", pts, "--out", tmp_path / "ev")
    assert r.exit_code == 1 and "holds Point geometries" in r.output, r.output
    assert not (tmp_path / "ev" / "metrics.json").exists()


def test_scene_evaluation_refuses_grids_it_would_mis_measure(tmp_path):
    """A rotated, non-square or Web Mercator ortho would give tiles, tolerances and errors in the
    wrong metres (a 30° rotation scored 3 truths outside the image as misses, Web Mercator at
    Paris 1.52 map metres per ground metre, a 90° rotation divided by zero): each is refused with
    the warp that fixes it, and the CLI says so in one line."""
    from zebra_gis.evaluate import evaluate_scene

    truth = tmp_path / "t.gpkg"
    gpd.GeoDataFrame({"crossing_bearing_deg": [0.0]}, geometry=[box(452010, 5411980, 452014, 5411984)],
                     crs="EPSG:32631").to_file(truth, layer="crossings")
    arr = np.random.default_rng(0).integers(0, 255, (3, 256, 256), dtype=np.uint8)

    def ortho(name, transform, crs="EPSG:32631"):
        p = tmp_path / name
        with rasterio.open(p, "w", driver="GTiff", width=256, height=256, count=3, dtype="uint8", crs=crs,
                           transform=transform) as ds:
            ds.write(arr)
        return p

    base = rasterio.Affine(0.1, 0, 452000, 0, -0.1, 5412000)
    for deg in (30, 90):
        p = ortho(f"rot{deg}.tif", base @ rasterio.Affine.rotation(deg))
        with pytest.raises(ImageryError, match=f"rot{deg}.tif is rotated.*gdalwarp"):
            evaluate_scene(p, truth, orientation=False)
    p = ortho("rect.tif", rasterio.Affine(0.1, 0, 452000, 0, -0.2, 5412000))
    with pytest.raises(ImageryError, match=r"non-square pixels \(0.1 x 0.2 m\)"):
        evaluate_scene(p, truth, orientation=False)
    merc = ortho("merc.tif", rasterio.Affine(0.152, 0, 262300, 0, -0.152, 6250600), crs="EPSG:3857")
    with pytest.raises(CRSError, match=r"0.152 map metres but 0.1 m on the ground.*EPSG:32631"):
        evaluate_scene(merc, truth, orientation=False)
    out = tmp_path / "rep"
    r = _cli("evaluate", "--ortho", tmp_path / "rot90.tif", "--truth", truth, "--out", out)
    assert r.exit_code != 0 and "is rotated" in r.output and len(r.output.strip().splitlines()) == 1, r.output
    assert not out.exists()


def test_evaluation_file_mistakes(tmp_path):
    from zebra_gis.evaluate import read_image_list, read_per_image_csv

    j = tmp_path / "m.json"
    j.write_text(json.dumps({"summary": {}}))
    with pytest.raises(CorruptFileError, match="no image / tp / fp / fn columns"):
        read_per_image_csv(j)
    e = tmp_path / "per_image.csv"
    e.write_text("image,tp,fp,fn\n")
    with pytest.raises(CorruptFileError, match="no image rows"):
        read_per_image_csv(tmp_path)
    lst = tmp_path / "l.json"
    lst.write_text("[1, 2, 3]")
    with pytest.raises(CorruptFileError, match="must list image paths"):
        read_image_list(lst, tmp_path)
    r = _cli("compare-evaluations", j, tmp_path)
    assert r.exit_code == 1 and "per_image.csv" in r.output, r.output


def test_a_bbox_outside_the_data_says_where_the_data_is(tmp_path):
    from zebra_gis.roads import road_model_from_file

    with pytest.raises(EmptyAreaError, match=r"lies outside the data of .*covers 2\.35.*choose a bbox inside it"):
        road_model_from_file(OSM, bbox=(7.41, 43.72, 7.42, 43.73))


def test_yolo_label_lines_that_are_not_polygons_are_named(tmp_path):
    from zebra_gis.training.data import read_yolo_labels

    p = tmp_path / "a.txt"
    p.write_text("2 0.1 0.1 0.2 0.1 0.2 0.2\n\n")
    (cls, xy), = read_yolo_labels(p, 200, 100)
    assert cls == 2 and np.allclose(xy, [[20, 10], [40, 10], [40, 20]])
    for text, msg in (("garbage line here with seven words\n", "is not a YOLO-seg line"),
                      ("nan 0.1 0.1 0.2 0.1 0.2 0.2\n", "is not a class id"),
                      ("2 0.1 0.1 0.2 0.1 0.2\n", "5 coordinates")):
        p.write_text("2 0.1 0.1 0.2 0.1 0.2 0.2\n" + text)
        with pytest.raises(CorruptFileError, match=rf"a\.txt:2: .*{msg}"):
            read_yolo_labels(p, 200, 100)
    # box lines (Ultralytics allows them among segments) are skipped; a byte-order mark is no problem
    p.write_bytes("\ufeff2 0.1 0.1 0.2 0.1 0.2 0.2\n1 0.5 0.5 0.1 0.1\n".encode())
    assert [c for c, _ in read_yolo_labels(p, 200, 100)] == [2]


def test_evaluate_refuses_two_kinds_of_input(tmp_path):
    r = _cli("evaluate", "--ortho", "o.tif", "--truth", "t.gpkg", "--images", ".", "--labels", ".", "--out", tmp_path)
    assert r.exit_code == 2 and "give one kind of input, not --ortho and --images/--labels" in r.output, r.output


def test_a_gsd_that_would_blow_up_the_image_is_refused_before_resampling(tmp_path):
    import cv2

    from zebra_gis.detect import MAX_MODEL_PIXELS, to_model_resolution

    img = np.zeros((900, 900, 3), np.uint8)
    with pytest.raises(OptionError, match=r"at 5 m per pixel the 900x900 px image becomes 45000x45000 px"):
        to_model_resolution(img, 5.0, 0.1)
    out, sx, sy = to_model_resolution(img, 0.2, 0.1)
    assert out.shape == (1800, 1800, 3) and sx == sy == 2.0 and 1800 ** 2 < MAX_MODEL_PIXELS
    p = tmp_path / "i.png"
    cv2.imwrite(str(p), img)
    r = _cli("detect-image", p, "--gsd", "5")  # it took all memory (24 GB) before
    assert r.exit_code == 1 and "check the GSD" in r.output, r.output


def test_training_checks_its_output_before_loading_data(tmp_path):
    from zebra_gis.training.classifier import train_classifier
    from zebra_gis.training.detector import train_detector

    notes = tmp_path / "notes.txt"
    notes.write_text("x")
    # the data folder does not exist either: the output is what is reported, before any loading
    for fn in (train_detector, train_classifier):
        with pytest.raises(OutputError, match="notes.txt' is a file, not a folder"):
            fn(out=notes / "m.onnx", synthetic=[tmp_path / "nothing"], max_steps=1)


def test_osm_files_named_for_another_format_say_how_to_rename(tmp_path):
    import shutil

    from zebra_gis.errors import UnsupportedFormatError
    from zebra_gis.osm import check_osm_path

    for name, says in (("p.osm", "holds bzip2-compressed data; rename it to p.osm.bz2"),
                       ("p.osm.pbf", "holds bzip2-compressed data; rename it to p.osm.bz2"),
                       ("p.xml", "p.xml holds bzip2-compressed data by its content; rename it to p.osm.bz2")):
        shutil.copy(OSM, tmp_path / name)
        with pytest.raises(UnsupportedFormatError, match=says):
            check_osm_path(tmp_path / name)
    shutil.copy(OSM, tmp_path / "ok.osm.bz2")
    assert check_osm_path(tmp_path / "ok.osm.bz2").name == "ok.osm.bz2"


def test_yolo_only_options_are_refused_in_scene_mode(tmp_path):
    r = _cli("evaluate", "--ortho", "o.tif", "--truth", "t.gpkg", "--review", "r.json", "--out", tmp_path)
    assert r.exit_code == 2 and "--review applies to --images/--labels folders only" in r.output, r.output
    r = _cli("evaluate", "--ortho", "o.tif", "--truth", "t.gpkg", "--review", "r.json", "--merge-tol", "0.5",
             "--image-list", "l.txt", "--out", tmp_path)
    assert r.exit_code == 2, r.output
    assert "--image-list, --review and --merge-tol apply to --images/--labels folders only" in r.output, r.output


def test_yolo_coordinates_in_pixels_are_named(tmp_path):
    from zebra_gis.training.data import read_yolo_labels

    p = tmp_path / "b.txt"
    p.write_text("2 0.1 0.1 5.5 0.1 0.5 0.5\n")
    with pytest.raises(CorruptFileError, match=r"b\.txt:1: coordinate 5.5 outside 0..1"):
        read_yolo_labels(p, 100, 100)
    p.write_text("2 0.0 0.0 1.004 0.0 1.0 1.0\n")  # a rounding overshoot is fine
    assert len(read_yolo_labels(p, 100, 100)) == 1


def test_an_image_that_is_all_nodata_is_an_error_not_zero_crossings(tmp_path):
    from zebra_gis.detect import read_image
    from zebra_gis.errors import ImageryError
    from zebra_gis.evaluate import evaluate_scene

    p = tmp_path / "nodata.tif"
    with rasterio.open(p, "w", driver="GTiff", width=64, height=64, count=3, dtype="uint8", crs="EPSG:32631",
                       transform=rasterio.Affine(0.1, 0, 452000, 0, -0.1, 5412000), nodata=0) as ds:
        ds.write(np.zeros((3, 64, 64), np.uint8))
    with pytest.raises(ImageryError, match="has no valid pixel"):
        read_image(p)
    truth = tmp_path / "t.gpkg"
    gpd.GeoDataFrame({"crossing_bearing_deg": [0.0]}, geometry=[box(452001, 5411995, 452003, 5411997)],
                     crs="EPSG:32631").to_file(truth, layer="crossings")
    with pytest.raises(EmptyAreaError, match="has no valid pixel"):
        evaluate_scene(p, truth, orientation=False)
    # real content with nodata declared is fine
    with rasterio.open(p, "r+") as ds:
        ds.write(np.full((3, 64, 64), 90, np.uint8))
    assert read_image(p)[0].shape == (64, 64, 3)


def test_a_float_image_that_is_all_nan_is_an_error_not_zero_crossings(tmp_path):
    """NaN is no data, declared or not: a float raster of NaN only has no valid pixel (detect-image
    wrote a GeoJSON of 0 crossings and exited 0; `detect` said the chips had no imagery)."""
    from zebra_gis.detect import read_image
    from zebra_gis.errors import ImageryError

    p = tmp_path / "nan.tif"
    with rasterio.open(p, "w", driver="GTiff", width=64, height=64, count=1, dtype="float32") as ds:
        ds.write(np.full((1, 64, 64), np.nan, np.float32))
    with pytest.raises(ImageryError, match="has no valid pixel"):
        read_image(p, gsd=0.1)
    out = tmp_path / "out.geojson"
    r = CliRunner().invoke(main, ["-q", "detect-image", str(p), "--gsd", "0.1", "--out", str(out)])
    assert r.exit_code == 1 and "has no valid pixel" in r.output and "Traceback" not in r.output, r.output
    assert not out.exists()
    # a float image with some NaN still reads, its NaN pixels blank
    with rasterio.open(p, "r+") as ds:
        a = np.tile(np.linspace(0.0, 1.0, 64, dtype=np.float32), (1, 64, 1))
        a[0, :8] = np.nan
        ds.write(a)
    img = read_image(p, gsd=0.1)[0]
    assert img.shape == (64, 64, 3) and int(img[:8].max()) == 0 and int(img[8:, -1].min()) == 255


def test_pipes_and_links_as_outputs(tmp_path):
    from zebra_gis.export.gpkg import write_geopackage

    fifo = tmp_path / "out.gpkg"
    os.mkfifo(fifo)
    layer = gpd.GeoDataFrame({"a": [1]}, geometry=[Point(2.36, 48.86)], crs=4326)
    # a GeoPackage cannot go into a pipe: refused, and the pipe stays a pipe
    with pytest.raises(OutputError, match="device or pipe; this output must be a regular file"):
        write_geopackage(fifo, {"pts": layer}, overwrite=True)
    assert stat.S_ISFIFO(os.stat(fifo).st_mode)
    # a text output through a symlink replaces the file it points to and keeps the link
    target = tmp_path / "real.json"
    target.write_text("old")
    link = tmp_path / "link.json"
    link.symlink_to(target)
    write_atomically(link, lambda t: Path(t).write_text("new"))
    assert link.is_symlink() and target.read_text() == "new"
    assert not [p for p in tmp_path.iterdir() if ".tmp" in p.name]


def test_write_result_refuses_one_path_for_both_outputs(tmp_path):
    from zebra_gis.pipeline import DetectionResult, write_result

    res = DetectionResult(layers={}, crs="EPSG:32631")  # the paths are checked before the layers are used
    with pytest.raises(OptionError, match="need two paths"):
        write_result(res, tmp_path / "x.gpkg", graphml=tmp_path / "x.gpkg")
    assert not (tmp_path / "x.gpkg").exists()


def test_an_output_named_for_another_format_is_refused_an_unknown_name_warned(tmp_path, caplog):
    """`detect --out x.shp` wrote a GeoPackage named .shp (other tools go by the name); now an
    error naming the fix; an unknown extension or none draws a warning; case does not matter."""
    import logging

    from click.testing import CliRunner

    from zebra_gis.cli import main

    with caplog.at_level(logging.WARNING, logger="zebra_gis.export.atomic"):
        check_output_path(tmp_path / "x.out", option="--out", suffixes=(".gpkg",))
        check_output_path(tmp_path / "x.GPKG", option="--out", suffixes=(".gpkg",))
        check_output_path(tmp_path / "r.osm.bz2", option="--out", suffixes=(".osm", ".osm.bz2"))
    msgs = [r.getMessage() for r in caplog.records]
    assert len(msgs) == 1 and "x.out does not end in .gpkg" in msgs[0], msgs
    for name, kind in (("x.tif", "GeoTIFF"), ("x.shp", "Shapefile"), ("x.osm.gz", "gzip"), ("x.gpkg.zip", "ZIP")):
        with pytest.raises(OutputError, match=rf"has the extension of {kind} files, but the output is GeoPackage; "
                                              r"name it x\.gpkg "):
            check_output_path(tmp_path / name, option="--out", suffixes=(".gpkg",))
    with pytest.raises(OutputError, match=r"OSM PBF files, but the output is OSM XML; name it review\.osm "):
        check_output_path(tmp_path / "review.osm.pbf", option="--out", suffixes=(".osm", ".osm.bz2"))
    r = CliRunner().invoke(main, ["roads", "--osm", str(OSM), "--out", str(tmp_path / "r.shp")])
    assert r.exit_code != 0 and "name it r.gpkg" in r.output and not (tmp_path / "r.shp").exists()


def test_an_output_that_names_an_input_is_refused_before_it_is_read(tmp_path):
    """`--out` naming the OSM file, the orthophoto (or one of its tiles), the image or the
    GeoPackage a command reads is an error naming both, --overwrite or not; the input is intact."""
    import shutil

    from zebra_gis.export.osm import write_osm_review
    from zebra_gis.pipeline import DetectionResult, write_result

    osm = tmp_path / "city.osm.bz2"
    shutil.copy(OSM, osm)
    ortho = _ortho(tmp_path)
    tiles = tmp_path / "tiles"
    tiles.mkdir()
    shutil.copy(ortho, tiles / "a.tif")
    g = tmp_path / "det.gpkg"
    gpd.GeoDataFrame({"verified": [True], "osm_status": ["new"], "crossing_bearing_deg": [10.0]},
                     geometry=[Point(2.36, 48.863)], crs=4326).to_file(g, layer="crossings")
    sums = {p: p.read_bytes() for p in (osm, ortho, tiles / "a.tif", g)}
    with pytest.raises(OutputError, match="is the OSM file of the run: writing it would destroy the input"):
        write_osm_review(g, osm, osm=osm, overwrite=True)
    with pytest.raises(OutputError, match="is the GeoPackage it is made from"):
        write_osm_review(g, tmp_path / "." / "det.gpkg", osm=osm, overwrite=True)
    res = DetectionResult(layers={}, crs="EPSG:32631", run_info={"osm": str(osm), "imagery": str(ortho)})
    for out in (osm, ortho):
        with pytest.raises(OutputError, match="of the run"):
            write_result(res, out, overwrite=True)
    with pytest.raises(OutputError, match="the GraphML file .* is the OSM input of the run"):
        write_result(res, tmp_path / "r.gpkg", overwrite=True, graphml=osm)
    # a mosaic's tiles, one by one (run_info names the folder)
    res_tiles = DetectionResult(layers={}, crs="EPSG:32631", run_info={"osm": str(osm), "imagery": str(tiles)})
    with pytest.raises(OutputError, match="a.tif' is the imagery of the run"):
        write_result(res_tiles, tiles / "a.tif", overwrite=True)
    # without --overwrite the error is still that it is an input (not "pass --overwrite")
    with pytest.raises(OutputError, match="is the OSM file of the run"):
        write_osm_review(g, osm, osm=osm)
    runs = [
        (("roads", "--osm", osm, "--out", osm, "--overwrite"), "--out .* is the --osm input"),
        (("detect", "--osm", osm, "--imagery", ortho, "--out", ortho, "--overwrite"), "is the --imagery input"),
        (("detect", "--osm", osm, "--imagery", tiles, "--out", tiles / "a.tif", "--overwrite"),
         "is a tile of the --imagery"),
        (("detect", "--osm", osm, "--imagery", ortho, "--out", tmp_path / "r.gpkg", "--graphml", osm),
         "--graphml .* is the --osm input"),
        (("detect-image", ortho, "--out", ortho), "--out .* is IMAGE"),
        (("export-osm", g, "--out", osm, "--osm", osm, "--overwrite"), "is the OSM file of the run"),
        (("synth", "--osm", osm, "--out", osm, "--labels", tmp_path / "l.gpkg", "--overwrite"),
         "is the --osm input"),
    ]
    for args, msg in runs:
        r = _cli(*args)
        assert r.exit_code == 1 and len(r.output.strip().splitlines()) == 1, (args, r.output)
        assert re.search(msg, r.output), (args, r.output)
    assert all(p.read_bytes() == b for p, b in sums.items())
    assert not (tmp_path / "r.gpkg").exists() and not (tmp_path / "l.gpkg").exists()


def test_a_ctrl_c_as_a_pair_is_moved_into_place_completes_the_pair(tmp_path):
    """Ctrl-C after the first output was moved into place (its writer had not returned): the
    second is moved too, the exception names both, and the command line says they are complete;
    a Ctrl-C before that leaves both as they were and says nothing was replaced."""
    from zebra_gis.export.atomic import write_both

    a, b = tmp_path / "a.gpkg", tmp_path / "b.graphml"
    a.write_text("old a")
    b.write_text("old b")

    def first_then_ctrl_c():
        write_atomically(a, lambda t: Path(t).write_text("new a"))
        raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt) as info:
        write_both(a, first_then_ctrl_c, b, lambda t: Path(t).write_text("new b"))
    assert (a.read_text(), b.read_text()) == ("new a", "new b")
    assert info.value.zebra_written == [str(a), str(b)]

    def ctrl_c_while_writing_first():
        raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt) as info:
        write_both(a, ctrl_c_while_writing_first, b, lambda t: Path(t).write_text("newer b"))
    assert (a.read_text(), b.read_text()) == ("new a", "new b")
    assert not hasattr(info.value, "zebra_written")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a.gpkg", "b.graphml"]   # no temporary left

    @click.command()
    @click.option("--late", is_flag=True)
    @click.pass_context
    @command_errors
    def job(ctx, late):
        write_both(a, first_then_ctrl_c if late else ctrl_c_while_writing_first, b,
                   lambda t: Path(t).write_text("b again"))

    r = CliRunner().invoke(job, ["--late"])
    assert r.exit_code == 130 and r.output.strip() == f"Error: interrupted after {a} and {b} had been written in full."
    r = CliRunner().invoke(job, [])
    assert r.exit_code == 130 and r.output.strip() == "Error: interrupted; no output file was replaced."


# --- cases found by mutation testing (round 3) ---


def test_cli_refuses_a_margin_too_large_a_fifth_width_and_a_latin1_name_in_a_list(tmp_path):
    """Usage errors before any work: --osm-margin up to 100 km (exit 2, the option named), --width of
    four numbers only, and a name that is not UTF-8 among several (nargs / multiple options)."""
    r = _cli("detect", "--osm", OSM, "--imagery", SAMPLE / "paris_sample_ortho.tif", "--osm-margin", "100000",
             "--out", tmp_path / "m.gpkg")
    assert r.exit_code == 2 and "'100000' is neither metres (0 to 100000) nor 'all'" in r.output, r.output
    r = _cli("train-detector", "--out", tmp_path / "d.onnx", "--width", "16,32,48,64,80")
    assert r.exit_code == 2 and "--width needs four integers, e.g. 16,32,48,64" in r.output, r.output
    latin = os.fsdecode(os.fsencode(str(tmp_path)) + b"/caf\xe9.pt")
    r = _cli("average-detectors", tmp_path / "a.pt", latin, "--like", tmp_path / "l.onnx", "--out", tmp_path / "o.onnx")
    assert r.exit_code == 1 and f"Error: STATES {tmp_path}/caf\\xe9.pt is not valid UTF-8" in r.output, r.output
    assert not (tmp_path / "m.gpkg").exists() and not (tmp_path / "o.onnx").exists()
