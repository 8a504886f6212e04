"""The plugin in the real ``qgis_process`` executable (enabled through QGIS_PLUGINPATH)."""

import json
import os
import shutil
import site
import sqlite3
import subprocess
import sys

import pytest
from conftest import PLUGIN_DIR, ROOT

QGIS_PROCESS = shutil.which("qgis_process.bin") or "/usr/bin/qgis_process.bin"


@pytest.fixture(scope="module")
def qgis_env(tmp_path_factory):
    """Environment for qgis_process: the plugin folder, zebra_gis and its venv, a fresh profile."""
    if not os.path.exists(QGIS_PROCESS):
        pytest.skip("qgis_process.bin not installed")
    env = dict(os.environ)
    # qgis_process embeds Debian's Python: hand it this venv's packages and the repo (the
    # editable install's .pth file is only read for site directories, not PYTHONPATH entries)
    paths = [str(ROOT), *site.getsitepackages()]
    env.update(
        QT_QPA_PLATFORM="offscreen",
        QGIS_PLUGINPATH=str(PLUGIN_DIR),
        QGIS_CUSTOM_CONFIG_PATH=str(tmp_path_factory.mktemp("qgis_profile")),
        PYTHONPATH=os.pathsep.join(paths),
    )
    env.pop("ZEBRA_GIS_DEBUG", None)
    enable = subprocess.run(
        [QGIS_PROCESS, "plugins", "enable", "zebra_crossings"],
        env=env,
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert enable.returncode == 0, enable.stdout + enable.stderr
    return env


def qgis_process(env, *args, timeout=300, cwd=None):
    return subprocess.run(
        [QGIS_PROCESS, *args], env=env, capture_output=True, text=True, timeout=timeout, cwd=cwd
    )


def test_plugin_is_listed_and_loaded(qgis_env):
    res = qgis_process(qgis_env, "plugins")
    assert res.returncode == 0
    assert "* zebra_crossings" in res.stdout  # '*': loaded, with a Processing provider
    res = qgis_process(qgis_env, "list")
    for name in ("detect", "roads", "orientation", "verify", "export_osm"):
        assert f"zebra_crossings:{name}" in res.stdout


def test_help_shows_parameter_help(qgis_env):
    res = qgis_process(qgis_env, "help", "zebra_crossings:detect")
    assert res.returncode == 0, res.stderr
    for name in ("OSM", "IMAGERY", "MODE", "LOCATION_RULE", "ORIENTATION", "SCORE_THRESHOLD", "CLS_THRESHOLD",
                 "BBOX", "OSM_MARGIN", "OUTPUT"):
        assert f"{name}:" in res.stdout
    assert "Where to look" in res.stdout and "corridors" in res.stdout


def test_run_roads_writes_geopackage(qgis_env, sample_osm, tmp_path):
    out = tmp_path / "roads.gpkg"
    res = qgis_process(
        qgis_env,
        "--json",
        "run",
        "zebra_crossings:roads",
        "--",
        f"OSM={sample_osm}",
        "TOLERANCE=15",
        f"OUTPUT={out}",
    )
    assert res.returncode == 0, res.stdout[-2000:] + res.stderr[-2000:]
    results = json.loads(res.stdout)["results"]
    assert results["OUTPUT"] == str(out)
    with sqlite3.connect(out) as con:
        counts = {
            t: con.execute(f'SELECT COUNT(*) FROM "{t}"').fetchone()[0]
            for t in ("roads", "intersections", "blocks", "osm_crossings")
        }
        info = dict(con.execute("SELECT key, value FROM run_info"))
        styles = {
            r[0] for r in con.execute("SELECT f_table_name FROM layer_styles WHERE useAsDefault")
        }
    assert counts["roads"] == results["N_ROADS"] == 149
    assert counts["osm_crossings"] == results["N_OSM_CROSSINGS"] == 262  # 250 highway=crossing + 12 signal nodes with crossing=traffic_signals
    assert 0 < counts["intersections"] == results["N_INTERSECTIONS"] < 71  # merged at 15 m (71 at 10 m)
    assert counts["blocks"] == results["N_BLOCKS"] > 10
    assert json.loads(info["tolerance_m"]) == 15.0
    assert styles == {"roads", "intersections", "blocks", "osm_crossings"}


def test_run_with_bad_input_fails_cleanly(qgis_env, tmp_path):
    missing = tmp_path / "nowhere.osm.pbf"
    out = tmp_path / "x.gpkg"
    res = qgis_process(
        qgis_env, "run", "zebra_crossings:roads", "--", f"OSM={missing}", f"OUTPUT={out}"
    )
    assert res.returncode == 1  # an error exit, not a crash (134/139)
    assert "nowhere.osm.pbf" in res.stdout + res.stderr
    assert not out.exists()


def test_run_detect_writes_geopackage(qgis_env, sample_osm, sample_ortho, shipped_models, tmp_path):
    out = tmp_path / "detect.gpkg"
    # a detector given as a file (here a copy of the shipped one) is the one the pipeline runs
    mine = tmp_path / "my_detector.onnx"
    shutil.copy(shipped_models / "detector.onnx", mine)
    res = qgis_process(
        qgis_env,
        "--json",
        "run",
        "zebra_crossings:detect",
        "--",
        f"OSM={sample_osm}",
        f"IMAGERY={sample_ortho}",
        f"DETECTOR={mine}",
        f"OUTPUT={out}",
    )
    assert res.returncode == 0, res.stdout[-2000:] + res.stderr[-2000:]
    results = json.loads(res.stdout)["results"]
    with sqlite3.connect(out) as con:
        tables = {r[0] for r in con.execute("SELECT table_name FROM gpkg_contents")}
        n = con.execute('SELECT COUNT(*) FROM "crossings"').fetchone()[0]
        n_verified = con.execute('SELECT COUNT(*) FROM "crossings" WHERE verified').fetchone()[0]
        cols = {r[1] for r in con.execute('PRAGMA table_info("crossings")')}
        info = dict(con.execute("SELECT key, value FROM run_info").fetchall())
    assert info["detector_file"] == "my_detector.onnx"
    assert info["classifier_file"] == "classifier.onnx"
    assert {
        "crossings",
        "crossing_footprints",
        "crossing_links",
        "blocks",
        "roads",
        "intersections",
    } <= tables
    assert n == results["N_CROSSINGS"] > 0
    assert n_verified == results["N_VERIFIED"]
    assert {"cls_valid", "loc_valid", "verified", "crossing_bearing_deg"} <= cols


def test_detect_with_a_relative_imagery_path_records_the_absolute_one(qgis_env, sample_osm, sample_ortho,
                                                                     shipped_models, tmp_path):
    """IMAGERY typed relative to the working folder: source_image and run_info's imagery are the
    file's absolute path (source_image was 'paris_sample_ortho.tif', as typed)."""
    out = tmp_path / "rel.gpkg"
    res = qgis_process(
        qgis_env, "--json", "run", "zebra_crossings:detect", "--", f"OSM={sample_osm}",
        f"IMAGERY={os.path.basename(sample_ortho)}", "BBOX=2.3565,2.3572,48.8655,48.8660 [EPSG:4326]",
        f"OUTPUT={out}", cwd=os.path.dirname(sample_ortho),
    )
    assert res.returncode == 0, res.stdout[-2000:] + res.stderr[-2000:]
    with sqlite3.connect(out) as con:
        images = [r[0] for r in con.execute('SELECT source_image FROM "crossings"')]
        info = dict(con.execute("SELECT key, value FROM run_info").fetchall())
    assert images == [sample_ortho] * 4 == [info["imagery"]] * 4


if __name__ == "__main__":  # pragma: no cover
    sys.exit(pytest.main([__file__, "-q"]))
